//! Between the pure cores' enums and the wire's: the model's [`Fault`], the estimation's [`Alert`] and
//! [`Reference`] and their counterparts in `eha-proto`, which carry the same names (a test ties them).

use eha_estimation::alerts::Alert;
use eha_estimation::estimator::LevelEstimate;
use eha_estimation::estimator::Reference;
use eha_estimation::precursors::Precursors;
use eha_model::Fault;
use eha_prognostics::{Baseline, CheckRecord};
use eha_proto::{AlertLevel, FaultName, HealthReport};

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

/// What the prognostics chain keeps of a complete report: its check, cycle, life, reference, baseline, estimates
/// and alerts. None for an incomplete report, or one that lacks a fault's estimate (the chain needs all six).
pub fn record(r: &HealthReport) -> Option<CheckRecord> {
    if !r.complete {
        return None;
    }
    let mut estimates = [LevelEstimate { level: 0.0, low: 0.0, high: 0.0 }; 6];
    let mut alerts = [Alert::Nominal; 6];
    for f in Fault::ALL {
        let e = r.faults.get(&fault_name(f))?;
        estimates[f.index()] = LevelEstimate { level: e.level, low: e.low, high: e.high };
        alerts[f.index()] = r.alerts.get(&fault_name(f)).map_or(Alert::Nominal, |a| alert(*a));
    }
    Some(CheckRecord {
        check: r.check,
        cycle: r.cycle,
        life: r.life,
        reference: reference(r.reference),
        baseline_check: r.baseline_check,
        estimates,
        alerts,
        alert: alert(r.alert),
        outside_envelope: r.conditions.as_ref().is_some_and(|c| c.outside_envelope.is_some()),
    })
}

/// The model's conditions of their wire form.
pub fn conditions(c: eha_proto::Conditions) -> eha_model::Conditions {
    eha_model::Conditions { oil_temperature_c: c.oil_temperature_c, supply_ratio: c.supply_ratio }
}

/// The wire form of the model's conditions.
pub fn conditions_wire(c: eha_model::Conditions) -> eha_proto::Conditions {
    eha_proto::Conditions { oil_temperature_c: c.oil_temperature_c, supply_ratio: c.supply_ratio }
}

/// The reference conditions (configs/conditions.toml), on the wire: what a check of a unit whose conditions are
/// not set runs at.
pub fn reference_conditions() -> eha_proto::Conditions {
    conditions_wire(eha_model::Operating::default().reference())
}

/// The baseline a stored report holds (its precursors, by name).
pub fn baseline(r: &HealthReport) -> Baseline {
    Baseline {
        check: r.check,
        cycle: r.cycle,
        precursors: Precursors {
            names: r.precursors.keys().cloned().collect(),
            values: r.precursors.values().cloned().collect(),
            e_raw: Vec::new(),
        },
        conditions: r
            .conditions
            .as_ref()
            .map(|c| eha_model::Conditions { oil_temperature_c: c.oil_temperature_c, supply_ratio: c.supply_ratio }),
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
