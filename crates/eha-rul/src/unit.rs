//! A unit's remaining useful life: the earliest, draw by draw, over its faults' trends.

use crate::trend::{quantile, FaultLife, Observation, Trend, TrendConfig};
use crate::RulError;
use serde::{Deserialize, Serialize};

/// Settings of the unit-level prediction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UnitConfig {
    /// Complete checks needed before a remaining life is given.
    pub min_reports: usize,
    /// Flight cycles the history must span before a remaining life is given.
    pub min_span_cycles: f64,
    /// The trend fit.
    pub trend: TrendConfig,
}

impl Default for UnitConfig {
    fn default() -> Self {
        UnitConfig { min_reports: 6, min_span_cycles: 5.0, trend: TrendConfig::default() }
    }
}

impl UnitConfig {
    /// Checks every field, naming the bad one.
    pub fn validate(&self) -> Result<(), RulError> {
        if self.min_reports < 3 {
            return Err(RulError::Config {
                field: "min_reports",
                reason: format!("{} must be >= 3", self.min_reports),
            });
        }
        if !(self.min_span_cycles >= 1.0 && self.min_span_cycles.is_finite()) {
            return Err(RulError::Config {
                field: "min_span_cycles",
                reason: format!("{} must be >= 1", self.min_span_cycles),
            });
        }
        self.trend.validate()
    }
}

/// One fault's estimates over the checks of the unit's current life.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultSeries {
    /// Fault name.
    pub name: String,
    /// Its estimates, one per complete check.
    pub obs: Vec<Observation>,
}

/// One fault's fitted trend and remaining life.
#[derive(Debug, Clone)]
pub struct FaultOutcome {
    /// Fault name.
    pub name: String,
    /// Remaining-life summary.
    pub life: FaultLife,
    /// The fitted trend (for plots: fitted level and cone).
    pub trend: Trend,
}

/// The unit's remaining life in flight cycles from its last check.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Life {
    /// Median.
    pub median: f64,
    /// 5 % quantile.
    pub low: f64,
    /// 95 % quantile; +∞ when beyond the horizon.
    pub high: f64,
    /// The fault with the earliest median.
    pub driver: String,
}

/// The outcome for a unit.
#[derive(Debug, Clone)]
pub struct UnitLife {
    /// The remaining life, or None (then `reason` says why).
    pub life: Option<Life>,
    /// Why `life` is None.
    pub reason: Option<String>,
    /// Each fault's trend (empty before there is enough history).
    pub faults: Vec<FaultOutcome>,
    /// Sorted draws of the unit's remaining life (+∞ beyond the horizon); empty before there is enough history.
    pub draws: Vec<f64>,
}

/// Index where the unit's current life starts in a check-ordered list of flight cycles: after the last decrease
/// (a replaced or reset unit starts a new trend).
pub fn current_life_start(cycles: &[u64]) -> usize {
    cycles.windows(2).rposition(|w| w[1] < w[0]).map_or(0, |i| i + 1)
}

/// Predicts the unit's remaining life from its faults' series.
pub fn assess(series: &[FaultSeries], cfg: &UnitConfig) -> Result<UnitLife, RulError> {
    cfg.validate()?;
    let n = series.iter().map(|s| s.obs.len()).max().unwrap_or(0);
    let span = series
        .iter()
        .filter(|s| !s.obs.is_empty())
        .map(|s| {
            let (lo, hi) =
                s.obs.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), o| (l.min(o.cycle), h.max(o.cycle)));
            hi - lo
        })
        .fold(0.0, f64::max);
    if series.is_empty() {
        return Ok(not_yet("no fault the checks resolve to trend".into()));
    }
    if n < cfg.min_reports {
        return Ok(not_yet(format!("{n} complete checks in this life, {} needed for a trend", cfg.min_reports)));
    }
    if span < cfg.min_span_cycles {
        return Ok(not_yet(format!("history spans {span} flight cycles, {} needed", cfg.min_span_cycles)));
    }
    let mut faults = Vec::with_capacity(series.len());
    for s in series {
        let trend = Trend::fit(&s.obs, &cfg.trend)?;
        faults.push(FaultOutcome { name: s.name.clone(), life: trend.life(), trend });
    }
    let mut draws: Vec<f64> = vec![f64::INFINITY; cfg.trend.draws];
    for f in &faults {
        for (d, c) in draws.iter_mut().zip(f.trend.crossings()) {
            *d = d.min(c);
        }
    }
    draws.sort_by(f64::total_cmp);
    let median = quantile(&draws, 0.5);
    let driver = faults
        .iter()
        .min_by(|a, b| a.life.median.total_cmp(&b.life.median))
        .map(|f| f.name.clone())
        .unwrap_or_default();
    if median.is_infinite() {
        return Ok(UnitLife {
            life: None,
            reason: Some(format!(
                "no resolvable fault trends toward its limit within {} flight cycles",
                cfg.trend.horizon_cycles
            )),
            faults,
            draws,
        });
    }
    let life = Life { median, low: quantile(&draws, 0.05), high: quantile(&draws, 0.95), driver };
    Ok(UnitLife { life: Some(life), reason: None, faults, draws })
}

fn not_yet(reason: String) -> UnitLife {
    UnitLife { life: None, reason: Some(reason), faults: Vec::new(), draws: Vec::new() }
}
