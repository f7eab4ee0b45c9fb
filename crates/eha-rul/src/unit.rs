//! A unit's remaining useful life: the earliest, draw by draw, over its faults' trends.

use crate::breaks::{self, BreakConfig, LevelBreak};
pub use crate::trend::widen;
use crate::trend::{at_limit, quantile, FaultLife, Observation, Trend, TrendConfig};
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
    /// The changes of level the trend restarts at ([`crate::breaks`]).
    pub breaks: BreakConfig,
    /// Corrections of one fault's estimates by another's drift ([`CrossTalk`]), applied before the trends.
    pub cross_talk: Vec<CrossTalk>,
    /// Widening of the remaining life's distribution about its median, in log cycles ([`widen`]): 1 leaves the
    /// trend's draws as they are, above 1 spreads them. The trend's posterior takes the estimator's errors as
    /// partly random; what is left systematic on one unit makes its intervals too narrow, and this factor,
    /// calibrated on simulated trajectories, makes a 90 % interval hold the true life 90 % of the time.
    pub interval_scale: f64,
}

impl Default for UnitConfig {
    fn default() -> Self {
        UnitConfig {
            min_reports: 6,
            min_span_cycles: 5.0,
            trend: TrendConfig::default(),
            breaks: BreakConfig::default(),
            cross_talk: Vec::new(),
            interval_scale: 1.0,
        }
    }
}

/// One fault's estimate error carried by another fault's estimate: where the precursors trade two faults (a
/// ridge of the likelihood), the estimator's error on one unit moves along it, so while `other` truly stays put,
/// the drift of its estimate from its start of life says how far `fault`'s estimate has slid. `fault`'s estimate
/// at a check is moved by `−slope · w · (other − other₀)`: `other₀` the mean of `other`'s first `min_reports`
/// estimates of the life, `w` the posterior weight of `other`'s stationary trend (a fault that truly grows moves
/// its estimate for real, and its drift then says nothing of the cross-talk).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CrossTalk {
    /// The corrected fault.
    pub fault: String,
    /// The fault whose drift carries the error.
    pub other: String,
    /// Error of `fault` per unit of `other`'s drift (severity per severity).
    pub slope: f64,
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
        for (i, c) in self.cross_talk.iter().enumerate() {
            if c.fault == c.other || !c.slope.is_finite() {
                return Err(RulError::Config {
                    field: "cross_talk",
                    reason: format!("entry {i} ({c:?}): two different faults and a finite slope needed"),
                });
            }
        }
        if !(self.interval_scale >= 1.0 && self.interval_scale <= 10.0) {
            return Err(RulError::Config {
                field: "interval_scale",
                reason: format!("{} must be in [1, 10]", self.interval_scale),
            });
        }
        self.breaks.validate()?;
        self.trend.validate()
    }
}

/// `series` with the [`CrossTalk`] corrections of `cfg` applied (the others as they are): the trend's input.
pub fn correct_cross_talk(series: &[FaultSeries], cfg: &UnitConfig) -> Result<Vec<FaultSeries>, RulError> {
    cfg.validate()?;
    let mut out = series.to_vec();
    for ct in &cfg.cross_talk {
        let Some(other) = series.iter().find(|s| s.name == ct.other) else { continue };
        let Some(target) = out.iter_mut().find(|s| s.name == ct.fault) else { continue };
        let mut obs = other.obs.clone();
        obs.sort_by(|a, b| a.cycle.total_cmp(&b.cycle));
        if obs.len() < cfg.min_reports {
            continue;
        }
        let start = obs[..cfg.min_reports].iter().map(|o| o.level).sum::<f64>() / cfg.min_reports as f64;
        // A history the trend cannot fit (under a cycle of span) says nothing of the drift yet.
        let Ok(trend) = Trend::fit(&obs, &cfg.trend) else { continue };
        let stationary =
            trend.model_weights().iter().find(|(k, _)| *k == crate::ModelKind::Stationary).map_or(0.0, |(_, w)| *w);
        for o in &mut target.obs {
            let Some(d) = obs.iter().find(|p| p.cycle == o.cycle).map(|p| p.level - start) else { continue };
            let shift = ct.slope * stationary * d;
            let c = |v: f64| (v - shift).clamp(0.0, 1.0);
            *o = Observation { cycle: o.cycle, level: c(o.level), low: c(o.low), high: c(o.high) };
        }
    }
    Ok(out)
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
    /// Flight cycle of the first estimate the trend took: the latest change of level, or the segment's start.
    pub since_cycle: f64,
    /// Estimates left out as outliers (a disturbed check, [`crate::breaks`]).
    pub outliers: usize,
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
    /// Each fault's latest change of level in the series (its trend restarts there): fault name and break.
    pub breaks: Vec<(String, LevelBreak)>,
    /// The faults at their limit: the latest estimate's 95 % interval reaches the limit ([`at_limit`]), so their
    /// remaining life, and the unit's, is 0 whatever the history says.
    pub at_limit: Vec<String>,
}

/// Index where the unit's current life starts in a check-ordered list of flight cycles: after the last decrease
/// (a replaced or reset unit starts a new trend).
pub fn current_life_start(cycles: &[u64]) -> usize {
    cycles.windows(2).rposition(|w| w[1] < w[0]).map_or(0, |i| i + 1)
}

/// Predicts the unit's remaining life from its faults' series: each fault's estimates, corrected for cross-talk,
/// split at their latest change of level ([`crate::breaks`]) and fitted from it on; the unit's life is the earliest,
/// draw by draw. A fault at its limit ([`at_limit`]) makes it 0, before any history is needed. While a fault's trend
/// restarts after a change of level (fewer than `breaks.min_after` estimates since), no remaining life is given: the
/// others' would ignore the fault that just changed.
pub fn assess(series: &[FaultSeries], cfg: &UnitConfig) -> Result<UnitLife, RulError> {
    cfg.validate()?;
    if series.is_empty() {
        return Ok(not_yet("no fault the checks resolve to trend".into()));
    }
    let mut corrected = correct_cross_talk(series, cfg)?;
    for s in &mut corrected {
        s.obs.sort_by(|a, b| a.cycle.total_cmp(&b.cycle));
    }
    let segments: Vec<breaks::Segmentation> = corrected.iter().map(|s| breaks::segment(&s.obs, &cfg.breaks)).collect();
    let latest_breaks: Vec<(String, LevelBreak)> =
        corrected.iter().zip(&segments).filter_map(|(s, g)| g.latest().map(|b| (s.name.clone(), *b))).collect();
    let limits: Vec<String> = corrected
        .iter()
        .filter(|s| s.obs.last().is_some_and(|o| at_limit(o, cfg.trend.limit)))
        .map(|s| s.name.clone())
        .collect();
    let dressed = |mut u: UnitLife| {
        u.breaks = latest_breaks.clone();
        u.at_limit = limits.clone();
        u
    };
    let n = corrected.iter().map(|s| s.obs.len()).max().unwrap_or(0);
    let span = corrected.iter().map(|s| span_of(&s.obs)).fold(0.0, f64::max);
    let not_enough = if n < cfg.min_reports {
        Some(format!("{n} complete checks in this life, {} needed for a trend", cfg.min_reports))
    } else if span < cfg.min_span_cycles {
        Some(format!("history spans {span} flight cycles, {} needed", cfg.min_span_cycles))
    } else {
        None
    };
    // A fault whose trend restarts after a change of level is said whatever else holds the remaining life back:
    // it is the news of the check that sees the change.
    let restarting_now = |obs: &[Observation], g: &breaks::Segmentation, name: &str| {
        let current = g.current(obs);
        g.latest().filter(|_| current.len() < cfg.breaks.min_after || span_of(&current) < 1.0).map(|b| {
            format!(
                "`{name}` changed level by {:+.2} at flight cycle {}{}: its trend restarts there ({} of {} estimates since)",
                b.jump,
                b.cycle,
                if b.provisional { " (not yet confirmed)" } else { "" },
                current.len(),
                cfg.breaks.min_after
            )
        })
    };
    if let Some(reason) = not_enough {
        let restarting: Vec<String> =
            corrected.iter().zip(&segments).filter_map(|(s, g)| restarting_now(&s.obs, g, &s.name)).collect();
        let reason = std::iter::once(reason).chain(restarting).collect::<Vec<_>>().join("; ");
        return Ok(dressed(match limits.first() {
            Some(f) => zero_life(f, Vec::new(), &[], cfg),
            None => not_yet(reason),
        }));
    }
    let mut faults = Vec::with_capacity(series.len());
    // Each fault's remaining-life draws, widened, in draw order (the unit's is their earliest, draw by draw).
    let mut fault_draws = Vec::with_capacity(series.len());
    let mut restarting = Vec::new();
    for (s, g) in corrected.iter().zip(&segments) {
        if let Some(why) = restarting_now(&s.obs, g, &s.name) {
            restarting.push(why);
            continue;
        }
        let obs = g.current(&s.obs);
        let trend = Trend::fit(&obs, &cfg.trend)?;
        let since_cycle = obs.first().map_or(f64::NAN, |o| o.cycle);
        let draws = trend.life_draws(cfg.interval_scale);
        faults.push(FaultOutcome {
            name: s.name.clone(),
            life: trend.summarise(&draws),
            trend,
            since_cycle,
            outliers: g.outliers.len(),
        });
        fault_draws.push(draws);
    }
    let mut draws: Vec<f64> = vec![f64::INFINITY; cfg.trend.draws];
    for fd in &fault_draws {
        for (d, c) in draws.iter_mut().zip(fd) {
            *d = d.min(*c);
        }
    }
    draws.sort_by(f64::total_cmp);
    if let Some(f) = limits.first() {
        return Ok(dressed(zero_life(f, faults, &draws, cfg)));
    }
    if !restarting.is_empty() {
        return Ok(dressed(UnitLife { reason: Some(restarting.join("; ")), faults, ..not_yet(String::new()) }));
    }
    let median = quantile(&draws, 0.5);
    let driver = faults
        .iter()
        .min_by(|a, b| a.life.median.total_cmp(&b.life.median))
        .map(|f| f.name.clone())
        .unwrap_or_default();
    if median.is_infinite() {
        return Ok(dressed(UnitLife {
            life: None,
            reason: Some(format!(
                "no resolvable fault trends toward its limit within {} flight cycles",
                cfg.trend.horizon_cycles
            )),
            faults,
            draws,
            breaks: Vec::new(),
            at_limit: Vec::new(),
        }));
    }
    let life = Life { median, low: quantile(&draws, 0.05), high: quantile(&draws, 0.95), driver };
    Ok(dressed(UnitLife { life: Some(life), reason: None, faults, draws, breaks: Vec::new(), at_limit: Vec::new() }))
}

/// Flight cycles between the first and the last of `obs`.
fn span_of(obs: &[Observation]) -> f64 {
    let (lo, hi) = obs.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), o| (l.min(o.cycle), h.max(o.cycle)));
    if obs.is_empty() {
        0.0
    } else {
        hi - lo
    }
}

/// No life left: `fault` is at its limit. The upper end of the interval is what the fitted trends give: the
/// `at_limit_high_quantile` of `earliest`, their widened draws' earliest draw by draw, sorted (0 when the fault at
/// its limit has no trend yet).
fn zero_life(fault: &str, faults: Vec<FaultOutcome>, earliest: &[f64], cfg: &UnitConfig) -> UnitLife {
    let high =
        if faults.iter().any(|f| f.name == fault) { quantile(earliest, cfg.trend.at_limit_high_quantile) } else { 0.0 };
    UnitLife {
        life: Some(Life { median: 0.0, low: 0.0, high, driver: fault.to_owned() }),
        reason: None,
        faults,
        draws: vec![0.0; cfg.trend.draws],
        breaks: Vec::new(),
        at_limit: Vec::new(),
    }
}

fn not_yet(reason: String) -> UnitLife {
    UnitLife {
        life: None,
        reason: Some(reason),
        faults: Vec::new(),
        draws: Vec::new(),
        breaks: Vec::new(),
        at_limit: Vec::new(),
    }
}
