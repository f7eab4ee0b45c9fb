//! Saxena et al. offline prognostic metrics ("Metrics for Offline Evaluation of Prognostic Performance",
//! IJPHM 1(1), 2010), over one run-to-failure prediction profile. Times are flight cycles from the start of the
//! unit's life; `r*(t) = t_EoL − t` is the true remaining life.
//!
//! - **α-λ accuracy**: at `t_λ = t_P + λ(t_EoL − t_P)` (the first prediction at or after it), the prediction is
//!   accurate when its median lies in `[(1−α)r*, (1+α)r*]` (the NASA PrognosticsMetricsLibrary criterion); the
//!   stricter probability-mass criterion (mass inside the cone ≥ β) is reported beside it.
//! - **Prognostic horizon**: `PH = t_EoL − t_i`, `i` the first prediction whose median lies in `r* ± α·t_EoL`; the
//!   *stable* horizon takes the first prediction after which every prediction does. 0 when none does.
//! - **Relative accuracy** at `t_λ`: `1 − |r* − median| / r*`.
//! - **Convergence** of the absolute error `M_i = |median_i − r*_i|`: the distance from `(t_P, 0)` to the centroid of
//!   the area under `M(t)`; smaller is faster. Reported divided by the life `t_EoL`.
//! - **Wilson score interval** of a pass fraction over `n` trajectories ([`wilson_interval`]): how far a
//!   fraction measured on a finite set of trajectories can be from the chain's own; over 200 trajectories a
//!   measured 0.80 is [0.74, 0.85] at 95 %.
//!
//! A check with no prediction (the model saw no trend) counts as a prediction at +∞: it fails every criterion, and
//! its error counts as the whole life in the convergence.

use crate::trend::quantile;
use serde::Serialize;

/// One prediction of the remaining life.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// Flight cycle of the prediction.
    pub t: f64,
    /// Sorted draws of the remaining life, flight cycles (+∞ allowed); empty when no prediction was made.
    pub draws: Vec<f64>,
}

impl Prediction {
    /// Median remaining life (+∞ when none).
    pub fn median(&self) -> f64 {
        if self.draws.is_empty() {
            f64::INFINITY
        } else {
            quantile(&self.draws, 0.5)
        }
    }

    /// Fraction of the draws inside `[lo, hi]`.
    pub fn mass(&self, lo: f64, hi: f64) -> f64 {
        if self.draws.is_empty() {
            return 0.0;
        }
        self.draws.iter().filter(|&&d| d >= lo && d <= hi).count() as f64 / self.draws.len() as f64
    }
}

/// A run-to-failure profile: the predictions from the first one (`t_P`) until the end of life.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    /// True end of life (flight cycle where the level reaches the limit).
    pub t_eol: f64,
    /// Predictions in time order, all before `t_eol`; the first is `t_P`.
    pub predictions: Vec<Prediction>,
}

/// The α-λ test at one λ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AlphaLambda {
    /// λ.
    pub lambda: f64,
    /// Time of the prediction tested.
    pub t: f64,
    /// True remaining life there.
    pub true_rul: f64,
    /// Median predicted remaining life (+∞ when none).
    pub median: f64,
    /// Median inside the α cone.
    pub pass_median: bool,
    /// Probability mass inside the α cone.
    pub mass: f64,
    /// Mass ≥ β.
    pub pass_mass: bool,
    /// Relative accuracy `1 − |r* − median| / r*` (−∞ when no prediction).
    pub relative_accuracy: f64,
}

/// Prognostic horizons, flight cycles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Horizon {
    /// First prediction inside the band.
    pub first: f64,
    /// First prediction after which all are inside the band.
    pub stable: f64,
}

impl Profile {
    fn t_p(&self) -> Option<f64> {
        self.predictions.first().map(|p| p.t)
    }

    /// The α-λ test; None when the profile has no prediction at or after `t_λ`.
    pub fn alpha_lambda(&self, lambda: f64, alpha: f64, beta: f64) -> Option<AlphaLambda> {
        let t_p = self.t_p()?;
        let t_l = t_p + lambda * (self.t_eol - t_p);
        let p = self.predictions.iter().find(|p| p.t >= t_l - 1e-9)?;
        let r = self.t_eol - p.t;
        let median = p.median();
        let mass = p.mass((1.0 - alpha) * r, (1.0 + alpha) * r);
        let relative_accuracy = if median.is_finite() { 1.0 - (r - median).abs() / r } else { f64::NEG_INFINITY };
        Some(AlphaLambda {
            lambda,
            t: p.t,
            true_rul: r,
            median,
            pass_median: (median - r).abs() <= alpha * r,
            mass,
            pass_mass: mass >= beta,
            relative_accuracy,
        })
    }

    /// The prognostic horizon with the band `r* ± α·t_EoL`.
    pub fn horizon(&self, alpha: f64) -> Horizon {
        let ok: Vec<bool> =
            self.predictions.iter().map(|p| ((p.median() - (self.t_eol - p.t)).abs()) <= alpha * self.t_eol).collect();
        let first = ok.iter().position(|&b| b).map_or(0.0, |i| self.t_eol - self.predictions[i].t);
        let stable = match ok.iter().rposition(|&b| !b) {
            None if !ok.is_empty() => self.t_eol - self.predictions[0].t,
            Some(i) if i + 1 < ok.len() => self.t_eol - self.predictions[i + 1].t,
            _ => 0.0,
        };
        Horizon { first, stable }
    }

    /// Convergence of the absolute error, divided by the life; None with fewer than two predictions.
    pub fn convergence(&self) -> Option<f64> {
        let t_p = self.t_p()?;
        if self.predictions.len() < 2 {
            return None;
        }
        let m: Vec<f64> = self
            .predictions
            .iter()
            .map(|p| {
                let e = (p.median() - (self.t_eol - p.t)).abs();
                if e.is_finite() {
                    e.min(self.t_eol)
                } else {
                    self.t_eol
                }
            })
            .collect();
        let (mut sx, mut sy, mut s) = (0.0, 0.0, 0.0);
        for (w, &mi) in self.predictions.windows(2).zip(&m) {
            let (t0, t1) = (w[0].t, w[1].t);
            sx += 0.5 * (t1 * t1 - t0 * t0) * mi;
            sy += 0.5 * (t1 - t0) * mi * mi;
            s += (t1 - t0) * mi;
        }
        if s <= 0.0 {
            return Some(0.0);
        }
        let (xc, yc) = (sx / s, sy / s);
        Some(((xc - t_p).powi(2) + yc * yc).sqrt() / self.t_eol)
    }
}

/// Wilson score interval of a binomial proportion: `passed` successes in `n` trials, at the two-sided normal
/// quantile `z` (1.96 for 95 %). Returns `(low, high)`, inside [0, 1]; `(0, 1)` when `n` is 0.
pub fn wilson_interval(passed: usize, n: usize, z: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let n_f = n as f64;
    let p = passed.min(n) as f64 / n_f;
    let z2 = z * z;
    let denom = 1.0 + z2 / n_f;
    let center = (p + z2 / (2.0 * n_f)) / denom;
    let half = z / denom * (p * (1.0 - p) / n_f + z2 / (4.0 * n_f * n_f)).sqrt();
    ((center - half).max(0.0), (center + half).min(1.0))
}
