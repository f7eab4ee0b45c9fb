//! The settings of the chain a fleet file gives (`baseline`, `[rul]`), with their validation.

use eha_estimation::alerts::Alert;
use eha_model::Fault;
use serde::Deserialize;

/// A setting out of its range, naming it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct SettingsError {
    /// The setting, as the fleet file names it (`rul.caution_cycles`, `rul.bias_corrected[1]`).
    pub field: String,
    /// Why.
    pub reason: String,
}

/// When the chain takes a unit's baseline, the check later estimates are relative to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BaselinePolicy {
    /// The unit's first complete check that looks healthy (`eha_estimation::qualifies_as_baseline`): for units
    /// first monitored new or just overhauled. A unit already slightly worn then would have that wear hidden.
    #[default]
    FirstHealthyCheck,
    /// The unit's first complete check (of each life, and after a replacement), whatever it reads: for units the
    /// operator knows were new or just overhauled when first monitored. The baseline is trusted, not cross-checked
    /// against the population (`eha_estimation::BaselineTrust::Asserted`), so a new unit whose own build reads as a
    /// little wear against the population keeps its reference. Wrong for a unit already worn then: its wear is hidden.
    FirstCheck,
    /// Never: every estimate against the population of healthy units (units of unknown history).
    None,
}

/// Remaining-useful-life settings (a fleet file's `[rul]`), flight cycles.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RulSettings {
    /// Complete checks in the unit's current life before a remaining life is given.
    pub min_reports: usize,
    /// Flight cycles the history must span before a remaining life is given.
    pub min_span_cycles: f64,
    /// `caution` when the lower end of the remaining life's 90 % interval is at or under this many flight cycles.
    pub caution_cycles: f64,
    /// `warning` when the lower end is at or under this many flight cycles.
    pub warning_cycles: f64,
    /// Remaining lives beyond this many flight cycles are "not within the horizon".
    pub horizon_cycles: f64,
    /// Faults whose estimates the trend takes with the estimator's fleet-wide mean error at their level subtracted
    /// (the table measured beside the estimator, `eha_estimation::estimator::LevelBias`); fault names. The
    /// reports keep the estimator's own estimates. Default: spool friction, whose error curve is the same from
    /// unit to unit, while jack friction's depends on the unit's build (docs/validation/rul.md).
    pub bias_corrected: Vec<String>,
    /// Whether the trend takes the estimates corrected by the estimator's measured cross-talk
    /// (`eha_estimation::cross_talk`): jack friction's estimate less the measured slope times the drift of the corner
    /// rounding's estimate from its start of life, while the rounding's own trend says it stays put
    /// (docs/validation/rul.md, cross-talk).
    pub cross_talk: bool,
    /// Whether a change of level in a fault's estimates (a jump between two checks larger than their
    /// check-to-check scatter allows, `eha_rul::breaks`) restarts its trend, reported in each report's
    /// `level_breaks`. Off: the trend runs across jumps and reads a jump and the wear after it as one curve.
    pub level_breaks: bool,
    /// Smallest change of level that counts as a break, severity.
    pub break_min_jump: f64,
    /// Widening of the remaining life's distribution about its median for estimates against a baseline
    /// (`eha_rul::unit::widen`; 1: the trend's own), calibrated so that the 90 % interval holds the true life
    /// 90 % of the time on simulated trajectories (docs/validation/rul.md).
    pub interval_scale: f64,
    /// The same for estimates against the population (units of unknown history): their error is mostly a
    /// per-unit offset the trend cannot see, so their intervals need more widening.
    pub interval_scale_population: f64,
}

impl Default for RulSettings {
    fn default() -> Self {
        let u = eha_rul::UnitConfig::default();
        RulSettings {
            min_reports: u.min_reports,
            min_span_cycles: u.min_span_cycles,
            caution_cycles: 30.0,
            warning_cycles: 10.0,
            horizon_cycles: u.trend.horizon_cycles,
            bias_corrected: vec![Fault::SpoolFriction.as_str().to_owned()],
            cross_talk: true,
            level_breaks: u.breaks.enabled,
            break_min_jump: u.breaks.min_jump,
            interval_scale: 1.0,
            interval_scale_population: 1.3,
        }
    }
}

impl RulSettings {
    /// The trend's settings (without cross-talk: [`crate::Prognosis`] adds the estimator's).
    pub fn unit_config(&self) -> eha_rul::UnitConfig {
        let mut u = eha_rul::UnitConfig {
            min_reports: self.min_reports,
            min_span_cycles: self.min_span_cycles,
            ..Default::default()
        };
        u.trend.horizon_cycles = self.horizon_cycles;
        u.breaks.enabled = self.level_breaks;
        u.breaks.min_jump = self.break_min_jump;
        u.interval_scale = self.interval_scale;
        u
    }

    /// The faults of `bias_corrected` (names that are no fault are skipped: [`RulSettings::validate`] rejects
    /// them).
    pub fn bias_corrected_faults(&self) -> Vec<Fault> {
        self.bias_corrected.iter().filter_map(|n| n.parse().ok()).collect()
    }

    /// Checks every field, naming the bad one as the fleet file does (`rul.…`).
    pub fn validate(&self) -> Result<(), SettingsError> {
        self.unit_config().validate().map_err(|e| SettingsError { field: "rul".into(), reason: e.to_string() })?;
        let v = self.interval_scale_population;
        if !(1.0..=10.0).contains(&v) {
            return Err(SettingsError {
                field: "rul.interval_scale_population".into(),
                reason: format!("{v} must be in [1, 10]"),
            });
        }
        for (name, v) in [("rul.caution_cycles", self.caution_cycles), ("rul.warning_cycles", self.warning_cycles)] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(SettingsError { field: name.into(), reason: format!("{v} must be >= 0") });
            }
        }
        for (i, name) in self.bias_corrected.iter().enumerate() {
            if name.parse::<Fault>().is_err() {
                let names: Vec<&str> = Fault::ALL.iter().map(|f| f.as_str()).collect();
                return Err(SettingsError {
                    field: format!("rul.bias_corrected[{i}]"),
                    reason: format!("`{name}` is not a fault (one of {})", names.join(", ")),
                });
            }
        }
        if self.warning_cycles > self.caution_cycles {
            return Err(SettingsError {
                field: "rul.warning_cycles".into(),
                reason: format!("{} must not exceed rul.caution_cycles = {}", self.warning_cycles, self.caution_cycles),
            });
        }
        Ok(())
    }
}

/// The alert a remaining life with a 90 % interval down to `low_cycles` raises for a fault whose own estimate
/// raises `fault_alert` (for the unit's life: the driving fault's): `warning` / `caution` when `low_cycles` is at or
/// under `warning_cycles` / `caution_cycles` and the fault already shows wear (`advisory` or above). The trend of a
/// fault whose estimates are all `nominal` extrapolates their scatter, which is no reason to plan a replacement
/// (docs/validation/rul.md, false alarms).
pub fn rul_alert(low_cycles: f64, fault_alert: Alert, caution_cycles: f64, warning_cycles: f64) -> Option<Alert> {
    if fault_alert == Alert::Nominal {
        None
    } else if low_cycles <= warning_cycles {
        Some(Alert::Warning)
    } else if low_cycles <= caution_cycles {
        Some(Alert::Caution)
    } else {
        None
    }
}
