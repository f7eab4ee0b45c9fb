//! Alert levels per fault and per unit, from a fault's estimate, its interval, and how high a healthy unit's
//! interval of that fault reaches (its *healthy reach*, [`crate::estimator::Estimator::healthy_reach`]).
//!
//! | alert | rule (on the 95 % interval [low, high] and the median) |
//! |---|---|
//! | `warning` | low >= `warning_low` (default 0.7): the fault is certainly near its maintenance limit |
//! | `caution` | low >= `caution_low` (default 0.35): the fault is certainly well developed |
//! | `advisory` | low >= `advisory_low` (default 0.15): the fault is developing; or high >= max(`advisory_high` (0.5), healthy reach + `advisory_margin` (0.1)): a level of 0.5 is not excluded where a healthy unit's interval would exclude it |
//! | `nominal` | otherwise |
//!
//! Every rule uses the ends of the interval, so that a fault the signals cannot resolve (a wide interval) never
//! escalates on a guess. The median raises nothing: an earlier rule (median >= 0.3 with an interval no wider than
//! 0.6) detected no fault at 0.5 or more that the lower bound did not (`eha evaluate`, 600 cases, both references)
//! and raised the advisories of 9 (against the population) and 20 (against their baseline) of 1000 healthy
//! units, whose jack-friction interval [0, 0.6] has its median at
//! 0.3 (a little land-corner rounding and a little seal friction move the ramp pairs' openings the opposite ways).
//! The second advisory rule is for a fault the preflight resolves on a healthy unit (its interval stays low) but not
//! on this one, because other faults mask it: it is reported as possibly developed, with its wide interval, rather
//! than as nominal; a fault whose healthy intervals reach high never takes that rule. The defaults were set so that
//! healthy units (variability and noise) raise nothing above advisory; `eha evaluate` measures both the
//! false-alarm and the missed-detection rates they give.

use crate::estimator::LevelEstimate;
use serde::{Deserialize, Serialize};

/// An alert level, ordered by severity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Alert {
    /// Nothing to report.
    Nominal,
    /// A fault is developing: watch the trend.
    Advisory,
    /// A fault is well developed: plan maintenance.
    Caution,
    /// A fault is near its maintenance limit: replace.
    Warning,
}

impl Alert {
    /// Every alert, from the least to the most severe.
    pub const ALL: [Alert; 4] = [Alert::Nominal, Alert::Advisory, Alert::Caution, Alert::Warning];

    /// The alert of public name `name`, if it is one.
    pub fn from_name(name: &str) -> Option<Alert> {
        Alert::ALL.into_iter().find(|a| a.as_str() == name)
    }

    /// The public name (`nominal`, `advisory`, `caution`, `warning`).
    pub fn as_str(self) -> &'static str {
        match self {
            Alert::Nominal => "nominal",
            Alert::Advisory => "advisory",
            Alert::Caution => "caution",
            Alert::Warning => "warning",
        }
    }
}

/// Thresholds of the alert rules, severity units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AlertThresholds {
    /// Lower interval bound at or above which a fault is `advisory` whatever the interval's width.
    pub advisory_low: f64,
    /// Upper interval bound at or above which a fault is `advisory` when it passes the fault's healthy reach by
    /// `advisory_margin`.
    pub advisory_high: f64,
    /// How far above its healthy reach a fault's upper interval bound must be for the `advisory_high` rule.
    pub advisory_margin: f64,
    /// Lower interval bound at or above which a fault is `caution`.
    pub caution_low: f64,
    /// Lower interval bound at or above which a fault is `warning`.
    pub warning_low: f64,
}

impl Default for AlertThresholds {
    fn default() -> Self {
        AlertThresholds {
            advisory_low: 0.15,
            advisory_high: 0.5,
            advisory_margin: 0.1,
            caution_low: 0.35,
            warning_low: 0.7,
        }
    }
}

impl AlertThresholds {
    /// The alert for one fault's estimate, given how high a healthy unit's interval of that fault reaches
    /// (`healthy_reach`, severity; 1 when unknown, which disables the rule on the upper bound).
    pub fn classify(&self, e: &LevelEstimate, healthy_reach: f64) -> Alert {
        if e.low >= self.warning_low {
            Alert::Warning
        } else if e.low >= self.caution_low {
            Alert::Caution
        } else if e.low >= self.advisory_low || e.high >= self.advisory_high.max(healthy_reach + self.advisory_margin) {
            Alert::Advisory
        } else {
            Alert::Nominal
        }
    }

    /// The unit's alert: the most severe of its faults'.
    pub fn unit(alerts: &[Alert]) -> Alert {
        alerts.iter().copied().max().unwrap_or(Alert::Nominal)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rules_escalate_on_the_interval_not_on_a_guess() {
        let t = AlertThresholds::default();
        let e = |level, low, high| LevelEstimate { level, low, high };
        let c = |x: LevelEstimate| t.classify(&x, 1.0);
        assert_eq!(c(e(0.05, 0.0, 0.15)), Alert::Nominal);
        assert_eq!(c(e(0.4, 0.2, 0.6)), Alert::Advisory);
        assert_eq!(c(e(0.35, 0.0, 0.6)), Alert::Nominal, "a median with an interval down to 0 is no evidence");
        assert_eq!(c(e(0.6, 0.3, 0.85)), Alert::Advisory, "not yet certain: no escalation beyond advisory");
        assert_eq!(c(e(0.6, 0.0, 1.0)), Alert::Nominal, "unresolved on every unit: the median means nothing");
        assert_eq!(c(e(0.7, 0.3, 0.99)), Alert::Advisory, "wide but certainly above 0.15");
        assert_eq!(c(e(0.5, 0.4, 0.6)), Alert::Caution);
        assert_eq!(c(e(0.9, 0.8, 1.0)), Alert::Warning);
        assert_eq!(AlertThresholds::unit(&[Alert::Nominal, Alert::Caution, Alert::Advisory]), Alert::Caution);
        assert_eq!(AlertThresholds::unit(&[]), Alert::Nominal);
        assert!(Alert::ALL.iter().all(|a| Alert::from_name(a.as_str()) == Some(*a)));
        assert_eq!(Alert::from_name("alarm"), None);
    }

    #[test]
    fn a_fault_resolved_on_healthy_units_but_not_excluded_on_this_one_is_an_advisory() {
        let t = AlertThresholds::default();
        let wide = LevelEstimate { level: 0.3, low: 0.0, high: 0.9 };
        assert_eq!(t.classify(&wide, 1.0), Alert::Nominal, "healthy units reach 1: the interval says nothing");
        assert_eq!(t.classify(&wide, 0.85), Alert::Nominal, "within the margin of the healthy reach");
        assert_eq!(t.classify(&wide, 0.75), Alert::Advisory, "above healthy reach + margin");
        assert_eq!(t.classify(&wide, 0.3), Alert::Advisory);
        let low = LevelEstimate { level: 0.1, low: 0.0, high: 0.45 };
        assert_eq!(t.classify(&low, 0.05), Alert::Nominal, "under advisory_high whatever the reach");
        let edge = LevelEstimate { level: 0.1, low: 0.0, high: 0.5 };
        assert_eq!(t.classify(&edge, 0.05), Alert::Advisory, "at advisory_high");
    }
}
