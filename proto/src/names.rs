//! The named values of the wire: faults, alert levels and estimate references, each an enum with its public name.
//!
//! The JSON carries the names (`"spool_friction"`, `"caution"`, `"baseline"`); services handle the enums, so a
//! misspelt name is a compile error, not a silently different report. The model and estimation crates have their
//! own enums for these (the pure cores know no wire); the services convert between the two by index and a test
//! ties the names together.

use crate::ProtoError;
use serde::{Deserialize, Serialize};
use std::fmt;

/// One of the six faults.
///
/// Ordered by name, so that a map keyed by faults serialises in the order of its names (the JSON of a report is
/// the same as when its keys were strings).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultName {
    /// Servovalve spool dry friction.
    SpoolFriction,
    /// Jack dry friction.
    JackFriction,
    /// Spool-sleeve radial clearance (internal leakage).
    RadialClearance,
    /// Spool land corner shape (rounded metering edges).
    CornerRadius,
    /// Torque-motor sensitivity loss.
    TorqueMotor,
    /// First-stage filter clogging.
    FilterClogging,
}

impl FaultName {
    /// Every fault, in the canonical order (the model's).
    pub const ALL: [FaultName; 6] = [
        FaultName::SpoolFriction,
        FaultName::JackFriction,
        FaultName::RadialClearance,
        FaultName::CornerRadius,
        FaultName::TorqueMotor,
        FaultName::FilterClogging,
    ];

    /// The public name (`spool_friction`, ...).
    pub const fn as_str(self) -> &'static str {
        match self {
            FaultName::SpoolFriction => "spool_friction",
            FaultName::JackFriction => "jack_friction",
            FaultName::RadialClearance => "radial_clearance",
            FaultName::CornerRadius => "corner_radius",
            FaultName::TorqueMotor => "torque_motor",
            FaultName::FilterClogging => "filter_clogging",
        }
    }

    /// Index in the canonical order.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The fault named `name`, if any.
    pub fn from_name(name: &str) -> Option<FaultName> {
        FaultName::ALL.into_iter().find(|f| f.as_str() == name)
    }
}

impl Ord for FaultName {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.as_str().cmp(other.as_str())
    }
}

impl PartialOrd for FaultName {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

/// The six public fault names, in canonical order.
pub const FAULT_NAMES: [&str; 6] = {
    let mut names = [""; 6];
    let mut i = 0;
    while i < 6 {
        names[i] = FaultName::ALL[i].as_str();
        i += 1;
    }
    names
};

/// A report's or a fault's alert level, from the least to the most severe.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AlertLevel {
    /// Nothing to report.
    #[default]
    Nominal,
    /// A fault is developing: watch the trend.
    Advisory,
    /// A fault is well developed: plan maintenance.
    Caution,
    /// A fault is near its maintenance limit: replace.
    Warning,
}

impl AlertLevel {
    /// Every level, from the least to the most severe.
    pub const ALL: [AlertLevel; 4] =
        [AlertLevel::Nominal, AlertLevel::Advisory, AlertLevel::Caution, AlertLevel::Warning];

    /// The public name (`nominal`, `advisory`, `caution`, `warning`).
    pub const fn as_str(self) -> &'static str {
        match self {
            AlertLevel::Nominal => "nominal",
            AlertLevel::Advisory => "advisory",
            AlertLevel::Caution => "caution",
            AlertLevel::Warning => "warning",
        }
    }

    /// The level as a number, 0 (nominal) to 3 (warning): for plots and metrics.
    pub fn code(self) -> u8 {
        self as u8
    }
}

/// What a report's estimates are relative to.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Reference {
    /// The population of healthy units (the fleet); what reports stored before the field existed read as.
    #[default]
    Population,
    /// The unit's own healthy baseline check.
    Baseline,
}

impl Reference {
    /// The public name (`population`, `baseline`).
    pub const fn as_str(self) -> &'static str {
        match self {
            Reference::Population => "population",
            Reference::Baseline => "baseline",
        }
    }
}

macro_rules! named {
    ($($t:ty: $what:literal, $all:expr;)*) => {$(
        impl fmt::Display for $t {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.pad(self.as_str())
            }
        }

        impl std::str::FromStr for $t {
            type Err = ProtoError;

            fn from_str(s: &str) -> Result<Self, ProtoError> {
                $all.into_iter().find(|x| x.as_str() == s).ok_or_else(|| ProtoError::Invalid {
                    field: $what.into(),
                    reason: format!(
                        "`{s}` is not one of {}",
                        $all.iter().map(|x| x.as_str()).collect::<Vec<_>>().join(", ")
                    ),
                })
            }
        }
    )*};
}

named! {
    FaultName: "fault", FaultName::ALL;
    AlertLevel: "alert", AlertLevel::ALL;
    Reference: "reference", [Reference::Population, Reference::Baseline];
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The serde names are the public names, and parse back.
    #[test]
    fn serde_names_are_the_public_names() {
        for f in FaultName::ALL {
            assert_eq!(serde_json::to_string(&f).unwrap(), format!("\"{f}\""));
            assert_eq!(f.as_str().parse::<FaultName>().unwrap(), f);
            assert_eq!(FaultName::from_name(f.as_str()), Some(f));
            assert_eq!(FAULT_NAMES[f.index()], f.as_str());
        }
        for a in AlertLevel::ALL {
            assert_eq!(serde_json::to_string(&a).unwrap(), format!("\"{a}\""));
            assert_eq!(a.as_str().parse::<AlertLevel>().unwrap(), a);
        }
        for r in [Reference::Population, Reference::Baseline] {
            assert_eq!(serde_json::to_string(&r).unwrap(), format!("\"{r}\""));
            assert_eq!(r.as_str().parse::<Reference>().unwrap(), r);
        }
        let e = "spool".parse::<FaultName>().unwrap_err().to_string();
        assert!(e.contains("fault") && e.contains("spool_friction"), "{e}");
    }

    /// A map keyed by faults serialises in the order of the names.
    #[test]
    fn fault_maps_are_ordered_by_name() {
        let m: std::collections::BTreeMap<FaultName, u8> = FaultName::ALL.into_iter().map(|f| (f, 0)).collect();
        let names: Vec<&str> = m.keys().map(|f| f.as_str()).collect();
        let mut sorted = FAULT_NAMES.to_vec();
        sorted.sort_unstable();
        assert_eq!(names, sorted);
    }
}
