//! The predictors a practitioner tries first, for scoring the chain against them at the same checks on the same
//! estimates (`eha evaluate-rul`): what the chain's mixture, corrections and breaks add is the difference.
//!
//! Each gives a point remaining life in flight cycles from the latest observation (+∞ when its fit never reaches the
//! limit, 0 when it is already there), per fault; a unit's is the earliest over its faults ([`unit_rul`]).
//!
//! - [`Peer::LineAll`]: the least-squares line through every estimate of the series (the unit's current life),
//!   extrapolated to the limit;
//! - [`Peer::LineLast`]: the same through the latest [`LINE_LAST`] estimates only (a line that forgets);
//! - [`Peer::Exponential`]: MATLAB Predictive Maintenance Toolbox's `exponentialDegradationModel`,
//!   `S(t) = φ + θ·exp(βt + ε − σ²/2)`, with the priors of MathWorks' own example ("Wind Turbine High-Speed
//!   Bearing Prognosis": `Theta = 1`, `ThetaVariance = 1e6`, `Beta = 1`, `BetaVariance = 1e6`,
//!   `NoiseVariance = (0.1·(threshold − φ)/(threshold − φ + 1))²`), updated with every estimate of the series
//!   (`update(mdl, [t y])`: the conjugate normal update of `(ln θ, β)` on `ln(S − φ) = ln θ + βt + ε`), and the
//!   remaining life where its median path `φ + θ·e^{βt}` reaches the threshold (`predictRUL`'s point estimate).
//!   The example sets the offset `φ` by hand below its signal; here it is the one of a grid below the lowest
//!   estimate that fits the estimates best.

use crate::metrics::Prediction;
use crate::trend::Observation;
use crate::unit::FaultSeries;
use nalgebra::{Matrix2, Vector2};

/// Estimates the [`Peer::LineLast`] line goes through.
pub const LINE_LAST: usize = 8;

/// A peer predictor (module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Peer {
    /// Least-squares line through every estimate.
    LineAll,
    /// Least-squares line through the latest [`LINE_LAST`].
    LineLast,
    /// MATLAB's exponential degradation model with its example's settings.
    Exponential,
}

impl Peer {
    /// Every peer, in the order they are reported.
    pub const ALL: [Peer; 3] = [Peer::LineAll, Peer::LineLast, Peer::Exponential];

    /// The peer's name in reports (`line_all`, `line_last_8`, `matlab_exponential`).
    pub fn as_str(self) -> &'static str {
        match self {
            Peer::LineAll => "line_all",
            Peer::LineLast => "line_last_8",
            Peer::Exponential => "matlab_exponential",
        }
    }

    /// The peer's remaining life from `obs` (any order; at least two at different cycles, else None) to `limit`
    /// (severity), flight cycles from the latest observation.
    pub fn rul(self, obs: &[Observation], limit: f64) -> Option<f64> {
        let mut pts: Vec<(f64, f64)> = obs.iter().map(|o| (o.cycle, o.level)).collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let t_now = pts.last()?.0;
        match self {
            Peer::LineAll => line_rul(&pts, t_now, limit),
            Peer::LineLast => line_rul(&pts[pts.len().saturating_sub(LINE_LAST)..], t_now, limit),
            Peer::Exponential => exponential_rul(&pts, t_now, limit),
        }
    }
}

/// The earliest of the peer's remaining lives over a unit's fault series (+∞ when none reaches the limit); None
/// when no series has two estimates at different cycles.
pub fn unit_rul(peer: Peer, series: &[FaultSeries], limit: f64) -> Option<f64> {
    series.iter().filter_map(|s| peer.rul(&s.obs, limit)).reduce(f64::min)
}

/// Every peer's prediction at flight cycle `t` from a unit's fault series, in [`Peer::ALL`] order: its remaining
/// life as the single draw (none: no prediction, which the Saxena metrics score as +∞).
pub fn predictions(series: &[FaultSeries], limit: f64, t: f64) -> [Prediction; 3] {
    Peer::ALL.map(|p| Prediction { t, draws: unit_rul(p, series, limit).map_or(Vec::new(), |r| vec![r]) })
}

/// Least-squares line through `pts` (cycle, level), extrapolated from `t_now` to `limit`.
fn line_rul(pts: &[(f64, f64)], t_now: f64, limit: f64) -> Option<f64> {
    let n = pts.len() as f64;
    let tm = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let ym = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - tm).powi(2)).sum();
    if pts.len() < 2 || sxx <= 0.0 {
        return None;
    }
    let slope = pts.iter().map(|p| (p.0 - tm) * (p.1 - ym)).sum::<f64>() / sxx;
    let now = ym + slope * (t_now - tm);
    Some(crossing(now, slope, limit))
}

/// Cycles until a level `now` growing at `slope` per cycle reaches `limit`.
fn crossing(now: f64, slope: f64, limit: f64) -> f64 {
    if now >= limit {
        0.0
    } else if slope <= 0.0 {
        f64::INFINITY
    } else {
        (limit - now) / slope
    }
}

/// MATLAB's example's priors (module documentation): wide enough that the unit's checks decide.
const THETA: f64 = 1.0;
const THETA_VARIANCE: f64 = 1e6;
const BETA: f64 = 1.0;
const BETA_VARIANCE: f64 = 1e6;

/// Offsets `φ` tried below the lowest estimate, severity: log-spaced from the first to the second.
const PHI_BELOW: (f64, f64) = (0.005, 2.0);
/// Points of the `φ` grid.
const PHI_GRID: usize = 40;

/// The exponential model's update with `pts` (cycle, level) at offset `phi`: `(ln θ, β)` and the sum of squared
/// residuals of its median path in levels.
fn exponential_update(pts: &[(f64, f64)], phi: f64, limit: f64) -> Option<(f64, f64, f64)> {
    let noise = (0.1 * (limit - phi) / (limit - phi + 1.0)).powi(2);
    // MATLAB's prior on θ is lognormal with the given mean and variance: ln θ ~ N(μ, s²).
    let s2 = (1.0 + THETA_VARIANCE / (THETA * THETA)).ln();
    let mu = THETA.ln() - s2 / 2.0;
    let prior_prec = Matrix2::new(1.0 / s2, 0.0, 0.0, 1.0 / BETA_VARIANCE);
    let mut prec = prior_prec;
    let mut rhs = prior_prec * Vector2::new(mu, BETA);
    for &(t, y) in pts {
        let x = Vector2::new(1.0, t);
        prec += x * x.transpose() / noise;
        rhs += x * (y - phi).ln() / noise;
    }
    let w = prec.cholesky()?.solve(&rhs);
    let sse = pts.iter().map(|&(t, y)| (y - phi - (w[0] + w[1] * t).exp()).powi(2)).sum();
    Some((w[0], w[1], sse))
}

/// The exponential model updated with `pts` (cycle, level), its median path extrapolated from `t_now` to `limit`.
/// `φ`, which MATLAB takes as given, is the one of a grid below the lowest estimate whose fitted path is nearest
/// the estimates (least squares in levels): a practitioner sets it from the data's floor, and a fixed value would
/// make this peer a straw man on series that start worn.
fn exponential_rul(pts: &[(f64, f64)], t_now: f64, limit: f64) -> Option<f64> {
    if pts.len() < 2 || pts.iter().all(|p| p.0 == pts[0].0) {
        return None;
    }
    let floor = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let (lo, hi) = (PHI_BELOW.0.ln(), PHI_BELOW.1.ln());
    let (phi, (ln_theta, beta, _)) = (0..PHI_GRID)
        .map(|k| floor - (lo + (hi - lo) * k as f64 / (PHI_GRID - 1) as f64).exp())
        .filter_map(|phi| exponential_update(pts, phi, limit).map(|f| (phi, f)))
        .min_by(|a, b| a.1 .2.total_cmp(&b.1 .2))?;
    let now = phi + (ln_theta + beta * t_now).exp();
    if now >= limit {
        return Some(0.0);
    }
    if beta <= 0.0 {
        return Some(f64::INFINITY);
    }
    let t_cross = (((limit - phi).ln() - ln_theta) / beta).max(t_now);
    Some(t_cross - t_now)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(levels: impl Fn(f64) -> f64, cycles: &[f64]) -> Vec<Observation> {
        cycles.iter().map(|&c| Observation { cycle: c, level: levels(c), low: levels(c), high: levels(c) }).collect()
    }

    /// On an exact straight line both lines give the cycles to the limit exactly; the last-8 line follows a rate
    /// that changed, the all-checks line does not.
    #[test]
    fn the_lines_extrapolate_the_rate_they_see() {
        let cycles: Vec<f64> = (0..20).map(|k| k as f64 * 5.0).collect();
        let obs = series(|c| 0.1 + 0.004 * c, &cycles);
        // At cycle 95 the level is 0.48: 0.52 to go at 0.004 a cycle.
        for p in [Peer::LineAll, Peer::LineLast] {
            let r = p.rul(&obs, 1.0).unwrap();
            assert!((r - 130.0).abs() < 1e-9, "{p:?}: {r}");
        }
        let bent = series(|c| if c < 50.0 { 0.1 + 0.002 * c } else { 0.2 + 0.006 * (c - 50.0) }, &cycles);
        let (all, last) = (Peer::LineAll.rul(&bent, 1.0).unwrap(), Peer::LineLast.rul(&bent, 1.0).unwrap());
        // The new rate: 0.47 at 95, 0.53 to go at 0.006 a cycle.
        assert!((last - 0.53 / 0.006).abs() < 1e-6, "{last}");
        assert!(all > last + 10.0, "the all-checks line averages the old rate in: {all} vs {last}");
    }

    /// A falling or flat series never reaches the limit; one above it has none left; a single cycle says nothing.
    #[test]
    fn the_lines_give_infinity_zero_or_nothing_where_they_should() {
        let cycles: Vec<f64> = (0..10).map(|k| k as f64).collect();
        assert_eq!(Peer::LineAll.rul(&series(|c| 0.5 - 0.01 * c, &cycles), 1.0), Some(f64::INFINITY));
        assert_eq!(Peer::LineAll.rul(&series(|_| 1.2, &cycles), 1.0), Some(0.0));
        assert_eq!(Peer::LineAll.rul(&series(|c| c, &[3.0, 3.0]), 1.0), None);
        assert_eq!(Peer::Exponential.rul(&series(|c| c, &[3.0]), 1.0), None);
    }

    /// On an exact exponential `φ + θe^{βt}` the update, at the grid's best offset, follows the path (its weak
    /// prior barely pulls), so the remaining life is near the cycles to the threshold.
    #[test]
    fn the_exponential_model_recovers_an_exact_exponential() {
        let (phi, theta, beta) = (-0.05f64, 0.1f64, 0.02f64);
        let cycles: Vec<f64> = (0..25).map(|k| k as f64 * 4.0).collect();
        let obs = series(|c| phi + theta * (beta * c).exp(), &cycles);
        let truth = (((1.0 - phi) / theta).ln()) / beta - 96.0;
        let r = Peer::Exponential.rul(&obs, 1.0).unwrap();
        assert!((r - truth).abs() < 0.1 * truth, "{r} vs {truth}");
        // A straight line is no exponential: the peer reads its late checks as an acceleration or not, but it
        // gives a finite life.
        let line = series(|c| 0.1 + 0.004 * c, &cycles);
        assert!(Peer::Exponential.rul(&line, 1.0).unwrap().is_finite());
        // The unit's is the earliest of its faults'.
        let slow = series(|c| 0.01 * c / 4.0, &cycles);
        let fs = |obs: &[Observation]| FaultSeries { name: String::new(), obs: obs.to_vec() };
        let both = unit_rul(Peer::LineAll, &[fs(&obs), fs(&slow)], 1.0).unwrap();
        let each = [Peer::LineAll.rul(&obs, 1.0).unwrap(), Peer::LineAll.rul(&slow, 1.0).unwrap()];
        assert_eq!(both, each[0].min(each[1]));
    }
}
