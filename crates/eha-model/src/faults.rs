//! The six progressive faults and their severity levels.
//!
//! A level is a number in [0, 1]: 0 is a new actuator, 1 the maintenance limit. How a level maps onto the
//! physics is in [`crate::params::FaultMapping`] and `configs/faults.toml`.

use crate::error::ModelError;
use std::fmt;
use std::str::FromStr;

/// One of the six progressive faults. The `as_str` names are the public names used everywhere.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Fault {
    /// Dry friction between spool and sleeve.
    SpoolFriction,
    /// Dry friction of the jack seals and guides.
    JackFriction,
    /// Spool-sleeve radial clearance.
    RadialClearance,
    /// Shape (rounding) of the spool land corners.
    CornerRadius,
    /// Loss of torque-motor sensitivity.
    TorqueMotor,
    /// Clogging of the first-stage filter.
    FilterClogging,
}

impl Fault {
    /// All six faults, in their canonical order (the order of [`FaultLevels::as_array`]).
    pub const ALL: [Fault; 6] = [
        Fault::SpoolFriction,
        Fault::JackFriction,
        Fault::RadialClearance,
        Fault::CornerRadius,
        Fault::TorqueMotor,
        Fault::FilterClogging,
    ];

    /// The public name (`spool_friction`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            Fault::SpoolFriction => "spool_friction",
            Fault::JackFriction => "jack_friction",
            Fault::RadialClearance => "radial_clearance",
            Fault::CornerRadius => "corner_radius",
            Fault::TorqueMotor => "torque_motor",
            Fault::FilterClogging => "filter_clogging",
        }
    }

    /// Index in the canonical order.
    pub fn index(self) -> usize {
        self as usize
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Fault {
    type Err = ModelError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Fault::ALL.into_iter().find(|f| f.as_str() == s).ok_or_else(|| ModelError::UnknownFault { name: s.to_owned() })
    }
}

/// Severity levels of the six faults, each in [0, 1]. Construct through [`FaultLevels::set`] or
/// [`FaultLevels::from_array`], which validate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FaultLevels([f64; 6]);

impl FaultLevels {
    /// A new actuator: every level 0.
    pub const NONE: FaultLevels = FaultLevels([0.0; 6]);

    /// Levels from an array in canonical order, each checked to be finite and in [0, 1].
    pub fn from_array(levels: [f64; 6]) -> Result<Self, ModelError> {
        let mut out = FaultLevels::NONE;
        for (fault, level) in Fault::ALL.into_iter().zip(levels) {
            out.set(fault, level)?;
        }
        Ok(out)
    }

    /// Sets one level, rejecting values outside [0, 1] (and NaN) without changing anything.
    pub fn set(&mut self, fault: Fault, level: f64) -> Result<(), ModelError> {
        if !(0.0..=1.0).contains(&level) {
            return Err(ModelError::FaultLevelOutOfRange { name: fault.as_str().to_owned(), level });
        }
        self.0[fault.index()] = level;
        Ok(())
    }

    /// Builder form of [`FaultLevels::set`].
    pub fn with(mut self, fault: Fault, level: f64) -> Result<Self, ModelError> {
        self.set(fault, level)?;
        Ok(self)
    }

    /// The level of one fault.
    pub fn get(&self, fault: Fault) -> f64 {
        self.0[fault.index()]
    }

    /// All six levels in canonical order.
    pub fn as_array(&self) -> [f64; 6] {
        self.0
    }

    /// Parses `NAME=LEVEL` (the CLI and operator syntax) and applies it.
    pub fn apply_assignment(&mut self, text: &str) -> Result<(), ModelError> {
        let (name, level) = text.split_once('=').ok_or_else(|| ModelError::MalformedField {
            field: "fault".into(),
            reason: format!("`{text}` is not NAME=LEVEL"),
        })?;
        let fault: Fault = name.trim().parse()?;
        let level: f64 = level.trim().parse().map_err(|_| ModelError::MalformedField {
            field: format!("fault {}", fault.as_str()),
            reason: format!("level `{}` is not a number", level.trim()),
        })?;
        self.set(fault, level)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_is_rejected() {
        for f in Fault::ALL {
            assert_eq!(f.as_str().parse::<Fault>().unwrap(), f);
        }
        let err = "spool_frction".parse::<Fault>().unwrap_err();
        assert!(err.to_string().contains("spool_frction"));
    }

    #[test]
    fn out_of_range_level_changes_nothing() {
        let mut l = FaultLevels::NONE.with(Fault::TorqueMotor, 0.3).unwrap();
        assert!(l.set(Fault::TorqueMotor, 1.5).is_err());
        assert!(l.set(Fault::TorqueMotor, f64::NAN).is_err());
        assert!(l.set(Fault::TorqueMotor, -0.1).is_err());
        assert_eq!(l.get(Fault::TorqueMotor), 0.3);
    }

    #[test]
    fn assignment_syntax() {
        let mut l = FaultLevels::NONE;
        l.apply_assignment("jack_friction=0.25").unwrap();
        assert_eq!(l.get(Fault::JackFriction), 0.25);
        assert!(l.apply_assignment("jack_friction").is_err());
        assert!(l.apply_assignment("jack_friction=abc").is_err());
        assert!(matches!(l.apply_assignment("foo=0.1"), Err(ModelError::UnknownFault { .. })));
    }
}
