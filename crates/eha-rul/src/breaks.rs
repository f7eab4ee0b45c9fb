//! Changes of level in one fault's estimates: a contamination event, a bent spool, a chipped land, a sensor or
//! unit swap nobody recorded. A jump is not wear: a trend fitted across it reads the step and the wear after it as
//! one accelerating curve, and forecasts from that curve. [`segment`] finds the jumps so that the trend can restart
//! at the latest one and forecast from the wear after it.
//!
//! Check `i` is a **break** when its estimate is further from the line of the estimates before it (the latest
//! [`BreakConfig::window`] of the current piece, least squares, extrapolated to check `i`) than their check-to-check
//! scatter allows: more than `max(min_jump, scatter_multiple · scatter)`, the scatter being the spread of the piece's
//! first differences (at least `scatter_floor`). The estimator's error on one unit is mostly systematic and smooth
//! (it cancels between consecutive checks), so the scatter between checks, not the width of each interval, is what
//! a change of level must stand out of. Two later observations can take a candidate back:
//!
//! - **an outlier** (one disturbed check): the next estimate is back on the line before: check `i` is left out of
//!   the series, and nothing breaks;
//! - **a change of rate** (a ramp, not a step): the line of the estimates from `i` on, extrapolated back to the
//!   check before `i`, meets that check's estimate: the trend's own `rate_change` model is the right reading.
//!
//! A break at the latest check has no later estimate to confirm it: it is reported `provisional`, and the trend
//! restarts there all the same (the fault's level changed as far as anything can tell; the next check says whether
//! it stays). Everything is recomputed from the estimates at every check: no state is kept between calls.

use crate::trend::Observation;
use crate::RulError;
use serde::{Deserialize, Serialize};

/// Settings of the change-of-level detection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BreakConfig {
    /// Whether breaks are looked for (false: each fault's estimates over the segment are one trend).
    pub enabled: bool,
    /// Smallest change of level that counts as a break, severity. Above the check-to-check change of the fastest
    /// smooth wear the trend is meant to follow (a fault going from 0 to 1 over 15 checks changes by 0.07 a check).
    pub min_jump: f64,
    /// A break also exceeds this many times the check-to-check scatter of the estimates before it.
    pub scatter_multiple: f64,
    /// Smallest check-to-check scatter assumed, severity (a piece of a few checks says little about it).
    pub scatter_floor: f64,
    /// Estimates of the line a check is compared with, on either side (the latest before it; the first from it on).
    pub window: usize,
    /// Estimates from the latest break on before the fault's trend gives a remaining life again.
    pub min_after: usize,
}

impl Default for BreakConfig {
    fn default() -> Self {
        BreakConfig {
            enabled: true,
            min_jump: 0.08,
            scatter_multiple: 4.0,
            scatter_floor: 0.015,
            window: 4,
            min_after: 3,
        }
    }
}

impl BreakConfig {
    /// Checks every field, naming the bad one.
    pub fn validate(&self) -> Result<(), RulError> {
        let bad = |field: &'static str, reason: String| Err(RulError::Config { field, reason });
        if !(self.min_jump > 0.0 && self.min_jump < 1.0) {
            return bad("breaks.min_jump", format!("{} must be in (0, 1)", self.min_jump));
        }
        if !(self.scatter_multiple >= 0.0 && self.scatter_multiple.is_finite()) {
            return bad("breaks.scatter_multiple", format!("{} must be >= 0 and finite", self.scatter_multiple));
        }
        if !(self.scatter_floor >= 0.0 && self.scatter_floor < 1.0) {
            return bad("breaks.scatter_floor", format!("{} must be in [0, 1)", self.scatter_floor));
        }
        if self.window < 2 {
            return bad("breaks.window", format!("{} must be >= 2", self.window));
        }
        if self.min_after < 3 {
            return bad("breaks.min_after", format!("{} must be >= 3 (a trend needs three estimates)", self.min_after));
        }
        Ok(())
    }
}

/// A change of level in a fault's estimates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LevelBreak {
    /// Index, in the observations given to [`segment`] (sorted by cycle), of the first estimate at the new level.
    pub index: usize,
    /// Its flight cycle.
    pub cycle: f64,
    /// The change of level, severity: that estimate less the line of the estimates before it, at its cycle
    /// (negative: the level fell).
    pub jump: f64,
    /// The line before, at the break's cycle, severity.
    pub before: f64,
    /// The estimate at the break, severity.
    pub after: f64,
    /// No later estimate confirms it yet (it is the latest).
    pub provisional: bool,
}

/// A fault's estimates split at their changes of level.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Segmentation {
    /// The breaks, in cycle order.
    pub breaks: Vec<LevelBreak>,
    /// Indices of the estimates left out as outliers (a disturbed check whose next estimate is back on the line).
    pub outliers: Vec<usize>,
}

impl Segmentation {
    /// The latest break, if any.
    pub fn latest(&self) -> Option<&LevelBreak> {
        self.breaks.last()
    }

    /// The estimates the trend takes: from the latest break on, outliers left out.
    pub fn current(&self, obs: &[Observation]) -> Vec<Observation> {
        let start = self.latest().map_or(0, |b| b.index);
        (start..obs.len()).filter(|i| !self.outliers.contains(i)).map(|i| obs[i]).collect()
    }
}

/// Least-squares line through `pts` (cycle, level), as (mean cycle, mean level, slope); slope 0 for one point or
/// no spread in cycles.
fn line(pts: &[(f64, f64)]) -> (f64, f64, f64) {
    let n = pts.len() as f64;
    let (tm, ym) = (pts.iter().map(|p| p.0).sum::<f64>() / n, pts.iter().map(|p| p.1).sum::<f64>() / n);
    let sxx: f64 = pts.iter().map(|p| (p.0 - tm).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - tm) * (p.1 - ym)).sum();
    (tm, ym, if sxx > 0.0 { sxy / sxx } else { 0.0 })
}

fn at((tm, ym, slope): (f64, f64, f64), t: f64) -> f64 {
    ym + slope * (t - tm)
}

/// The spread of the first differences of `pts` about their mean (the check-to-check scatter of a level: the
/// difference of two has √2 times it), at least `floor`.
fn scatter(pts: &[(f64, f64)], floor: f64) -> f64 {
    if pts.len() < 3 {
        return floor;
    }
    let d: Vec<f64> = pts.windows(2).map(|w| w[1].1 - w[0].1).collect();
    let m = d.iter().sum::<f64>() / d.len() as f64;
    let var = d.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (d.len() - 1) as f64;
    (var.sqrt() / std::f64::consts::SQRT_2).max(floor)
}

/// The changes of level in `obs` (sorted by cycle; module documentation). With `cfg.enabled` false, none.
pub fn segment(obs: &[Observation], cfg: &BreakConfig) -> Segmentation {
    let mut out = Segmentation::default();
    if !cfg.enabled || obs.len() < 2 {
        return out;
    }
    let pt = |i: usize| (obs[i].cycle, obs[i].level);
    // The current piece's kept indices (from the latest break on, outliers left out).
    let mut piece: Vec<usize> = vec![0];
    for i in 1..obs.len() {
        let before: Vec<(f64, f64)> = piece[piece.len().saturating_sub(cfg.window)..].iter().map(|&k| pt(k)).collect();
        let fit = line(&before);
        let spread: Vec<(f64, f64)> =
            piece[piece.len().saturating_sub(2 * cfg.window)..].iter().map(|&k| pt(k)).collect();
        let threshold = cfg.min_jump.max(cfg.scatter_multiple * scatter(&spread, cfg.scatter_floor));
        let jump = obs[i].level - at(fit, obs[i].cycle);
        if jump.abs() <= threshold {
            piece.push(i);
            continue;
        }
        if i + 1 < obs.len() {
            // One disturbed check: the next estimate is back on the line before.
            let next = i + 1;
            if (obs[next].level - at(fit, obs[next].cycle)).abs() <= threshold {
                out.outliers.push(i);
                continue;
            }
            // A change of rate: the line from this check on meets the estimate before it.
            let prev = *piece.last().expect("a piece is never empty");
            let after: Vec<(f64, f64)> = (i..obs.len().min(i + cfg.window)).map(pt).collect();
            if (at(line(&after), obs[prev].cycle) - obs[prev].level).abs() <= threshold {
                piece.push(i);
                continue;
            }
        }
        out.breaks.push(LevelBreak {
            index: i,
            cycle: obs[i].cycle,
            jump,
            before: at(fit, obs[i].cycle),
            after: obs[i].level,
            provisional: i + 1 == obs.len(),
        });
        piece = vec![i];
    }
    out
}
