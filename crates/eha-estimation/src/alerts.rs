//! Alert levels per fault and per unit, from a fault's estimate and its interval.
//!
//! | alert | rule (on the 95 % interval [low, high] and the median) |
//! |---|---|
//! | `warning` | low >= `warning_low` (default 0.7): the fault is certainly near its maintenance limit |
//! | `caution` | low >= `caution_low` (default 0.35): the fault is certainly well developed |
//! | `advisory` | low >= `advisory_low` (default 0.15), or median >= `advisory_level` (default 0.3) with an interval no wider than `advisory_max_width` (0.6): the fault is developing |
//! | `nominal` | otherwise |
//!
//! The caution and warning rules use the lower end of the interval, so that a fault the signals cannot resolve
//! (a wide interval) never escalates on a guess; the advisory rule uses the median so that a growing fault is
//! reported early, unless the interval is so wide that the signals do not resolve the fault at all (then its
//! median is only the middle of the prior and means nothing). The defaults were set so that healthy units (variability and noise) raise nothing above
//! advisory; `eha evaluate` measures both the false-alarm and the missed-detection rates they give.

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
    /// Median at or above which a fault is `advisory`.
    pub advisory_level: f64,
    /// Widest interval for which the advisory rule on the median applies.
    pub advisory_max_width: f64,
    /// Lower interval bound at or above which a fault is `advisory` whatever the interval's width.
    pub advisory_low: f64,
    /// Lower interval bound at or above which a fault is `caution`.
    pub caution_low: f64,
    /// Lower interval bound at or above which a fault is `warning`.
    pub warning_low: f64,
}

impl Default for AlertThresholds {
    fn default() -> Self {
        AlertThresholds {
            advisory_level: 0.3,
            advisory_max_width: 0.6,
            advisory_low: 0.15,
            caution_low: 0.35,
            warning_low: 0.7,
        }
    }
}

impl AlertThresholds {
    /// The alert for one fault's estimate.
    pub fn classify(&self, e: &LevelEstimate) -> Alert {
        if e.low >= self.warning_low {
            Alert::Warning
        } else if e.low >= self.caution_low {
            Alert::Caution
        } else if e.low >= self.advisory_low
            || (e.level >= self.advisory_level && e.high - e.low <= self.advisory_max_width)
        {
            Alert::Advisory
        } else {
            Alert::Nominal
        }
    }

    /// The unit's alert: the most severe of its faults'.
    pub fn unit(&self, estimates: &[LevelEstimate]) -> Alert {
        estimates.iter().map(|e| self.classify(e)).max().unwrap_or(Alert::Nominal)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rules_escalate_on_the_interval_not_on_a_guess() {
        let t = AlertThresholds::default();
        let e = |level, low, high| LevelEstimate { level, low, high };
        assert_eq!(t.classify(&e(0.05, 0.0, 0.15)), Alert::Nominal);
        assert_eq!(t.classify(&e(0.4, 0.1, 0.6)), Alert::Advisory);
        assert_eq!(t.classify(&e(0.6, 0.3, 0.85)), Alert::Advisory, "not yet certain: no escalation beyond advisory");
        assert_eq!(t.classify(&e(0.6, 0.0, 1.0)), Alert::Nominal, "unresolved: the median means nothing");
        assert_eq!(t.classify(&e(0.7, 0.3, 0.99)), Alert::Advisory, "wide but certainly above 0.15");
        assert_eq!(t.classify(&e(0.5, 0.4, 0.6)), Alert::Caution);
        assert_eq!(t.classify(&e(0.9, 0.8, 1.0)), Alert::Warning);
        assert_eq!(t.unit(&[e(0.0, 0.0, 0.1), e(0.5, 0.4, 0.6)]), Alert::Caution);
    }
}
