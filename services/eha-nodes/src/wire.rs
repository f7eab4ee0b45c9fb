//! Between the pure cores' enums and the wire's: the model's [`Fault`], the estimation's [`Alert`] and
//! [`Reference`] and their counterparts in `eha-proto`, which carry the same names (a test ties them).

use eha_estimation::alerts::Alert;
use eha_estimation::estimator::Reference;
use eha_model::Fault;
use eha_proto::{AlertLevel, FaultName};

/// The wire name of a model fault.
pub fn fault_name(f: Fault) -> FaultName {
    FaultName::ALL[f.index()]
}

/// The model fault of a wire name.
pub fn fault(f: FaultName) -> Fault {
    Fault::ALL[f.index()]
}

/// The wire level of an alert.
pub fn alert_level(a: Alert) -> AlertLevel {
    match a {
        Alert::Nominal => AlertLevel::Nominal,
        Alert::Advisory => AlertLevel::Advisory,
        Alert::Caution => AlertLevel::Caution,
        Alert::Warning => AlertLevel::Warning,
    }
}

/// The alert of a wire level.
pub fn alert(a: AlertLevel) -> Alert {
    match a {
        AlertLevel::Nominal => Alert::Nominal,
        AlertLevel::Advisory => Alert::Advisory,
        AlertLevel::Caution => Alert::Caution,
        AlertLevel::Warning => Alert::Warning,
    }
}

/// The wire form of an estimate's reference.
pub fn reference_name(r: Reference) -> eha_proto::Reference {
    match r {
        Reference::Population => eha_proto::Reference::Population,
        Reference::Baseline => eha_proto::Reference::Baseline,
    }
}

/// The estimate reference of its wire form.
pub fn reference(r: eha_proto::Reference) -> Reference {
    match r {
        eha_proto::Reference::Population => Reference::Population,
        eha_proto::Reference::Baseline => Reference::Baseline,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fault names are defined once, in the model: the wire's are the same, in the same order.
    #[test]
    fn the_wire_names_are_the_cores_names() {
        for f in Fault::ALL {
            assert_eq!(fault_name(f).as_str(), f.as_str());
            assert_eq!(fault(fault_name(f)), f);
        }
        assert_eq!(FaultName::ALL.len(), Fault::ALL.len());
        for a in Alert::ALL {
            assert_eq!(alert_level(a).as_str(), a.as_str());
            assert_eq!(alert(alert_level(a)), a);
        }
        assert_eq!(AlertLevel::ALL.len(), Alert::ALL.len());
        for r in [Reference::Population, Reference::Baseline] {
            assert_eq!(reference_name(r).as_str(), r.as_str());
            assert_eq!(reference(reference_name(r)), r);
        }
    }
}
