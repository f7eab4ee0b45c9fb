//! One fault's degradation trend: a Bayesian mixture of four models of the level over flight cycles, fitted to the
//! successive estimates with their intervals, and the flight cycles until the level reaches the maintenance limit.
//!
//! Every model is linear in its parameters once its shape parameter is fixed, written at the last observation
//! (`τ = t − t_last`, flight cycles) so that `a` is the level now and `b` its rate now (severity per cycle):
//!
//! | model | mean level | shape parameter, marginalised on a grid |
//! |---|---|---|
//! | `stationary` | `a` | — |
//! | `linear` | `a + b·τ` | — |
//! | `exponential` | `a + b·(e^{βτ} − 1)/β` | `β·span` in [0.3, `exp_shape_max` = 8], log-spaced |
//! | `rate_change` | `a + b·τ + d·min(0, τ − τc)` (slope `b + d` before `τc`, `b` after) | `τc` in [15 %, 90 %] of the span, with at least 6 observations after its latest point (`change_latest`, `change_min_obs`) |
//!
//! The exponential basis tends to the linear one as β → 0, so the two nest smoothly; its `a` is MATLAB's φ + θ and
//! its `b` is θβ. Observation `i` has noise `s·σ_i`, with `σ_i` from its 95 % interval (`(high − low)/3.92`, at least
//! `sigma_floor`) and an unknown common scale `s² ~ InvGamma(a0, b0)`: the estimator's intervals set the relative
//! weights, the data the absolute noise. With the conjugate normal-inverse-gamma prior
//! (`w | s² ~ N(m0, s²·V0)`), each model's posterior is a Student-t in closed form and its evidence (marginal
//! likelihood) is exact; models and grid points are weighted by evidence (equal prior mass per model, shared
//! uniformly over its grid; `rate_change_prior` scales that of `rate_change`).
//!
//! The remaining life is sampled: a model by its weight, `s²`, the parameters, then the first `τ > 0` where the mean
//! level reaches the limit (the future of `rate_change` continues at the latest rate `b`). Draws that never reach it
//! within `horizon_cycles` are +∞. Seeded: the same history gives the same answer.
//!
//! The estimator's errors on one unit are mostly systematic, not independent from check to check (measured by
//! `eha evaluate-rul --trace`: check-to-check scatter 0.005–0.014, unit-to-unit bias 0.035–0.08 severity): a level
//! the estimates put at 1 may be a true 0.93 or 1.07. The fit cannot average that away, so each draw also takes its
//! own limit, `limit + systematic_scale · σ_last · z` with `σ_last` the latest estimate's standard deviation and
//! `z ~ N(0, 1)`: the crossing of the estimated level is read with the uncertainty of what the estimate means.
//!
//! The same errors are smooth along the history: the estimate of a growing fault wanders around the truth as a slow
//! function of the level (±0.02 over a few tenths of severity for the frictions), not as independent noise; on
//! `eha evaluate-rul --trace` (seed 4), independent check-to-check scatter is 7–62 % of an estimate's error variance
//! about its unit's mean, by fault. A fit that takes the errors as independent reads the slow wiggles as changes of
//! rate. The errors' correlation is therefore `(1 − c)·δ_ij + c·exp(−|t_i − t_j| / ℓ)` (`error_correlation` c = 0.5,
//! `error_correlation_length` ℓ = 0.5 of the span), and every model is fitted to the whitened history (`L⁻¹S⁻¹y`
//! against `L⁻¹S⁻¹X`, `C = LLᵀ`), which keeps the posteriors and evidences exact.
//!
//! The estimates cannot exceed [`LEVEL_CAP`] (1, the top of the severity scale), so they approach a limit of 1 from
//! below and a fitted trend of a fault already there stays a hair under it (some draws then never cross); near the
//! top of the scale they also read low (a fault truly at 1 can read 0.85). A fault whose latest estimate cannot
//! exclude its limit, the upper end of its 95 % interval within [`AT_LIMIT_MARGIN`] of `min(limit, LEVEL_CAP)` or
//! above, is at its limit ([`at_limit`]): its remaining life's median and lower end are 0, never a forecast of many
//! cycles from an estimate known to read low there, and the upper end is what the trend still allows
//! ([`Trend::limit_crossings`]).

use crate::RulError;
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Gamma, StandardNormal};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

/// Earliest change time of `rate_change`, fraction of the history's span from its first check (the first point
/// of the change-time grid).
pub const CHANGE_EARLIEST: f64 = 0.15;

/// Smallest `β·span` of the exponential-rate grid (the grid's first point).
pub const EXP_SHAPE_MIN: f64 = 0.3;

/// Highest level an estimate can take (the top of the severity scale).
pub const LEVEL_CAP: f64 = 1.0;

/// How close to `min(limit, LEVEL_CAP)` the latest estimate must be for the fault to count as at its limit, severity.
pub const AT_LIMIT_MARGIN: f64 = 0.01;

/// Whether estimate `o` cannot exclude the limit (severity): the upper end of its 95 % interval, or the estimate
/// itself, within [`AT_LIMIT_MARGIN`] of `min(limit, LEVEL_CAP)` or above (module documentation).
pub fn at_limit(o: &Observation, limit: f64) -> bool {
    let top = limit.min(LEVEL_CAP) - AT_LIMIT_MARGIN;
    o.high >= top || o.level >= top
}

/// One estimate of a fault's level at a check.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Flight cycle of the check.
    pub cycle: f64,
    /// Estimated level (median), severity in [0, 1].
    pub level: f64,
    /// Lower end of its 95 % interval.
    pub low: f64,
    /// Upper end of its 95 % interval.
    pub high: f64,
}

/// The degradation models.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// The level does not change.
    Stationary,
    /// Constant rate.
    Linear,
    /// Rate growing exponentially.
    Exponential,
    /// Linear with one change of rate in the past.
    RateChange,
}

impl ModelKind {
    /// Every model, in a fixed order.
    pub const ALL: [ModelKind; 4] =
        [ModelKind::Stationary, ModelKind::Linear, ModelKind::Exponential, ModelKind::RateChange];

    /// Public name.
    pub fn as_str(self) -> &'static str {
        match self {
            ModelKind::Stationary => "stationary",
            ModelKind::Linear => "linear",
            ModelKind::Exponential => "exponential",
            ModelKind::RateChange => "rate_change",
        }
    }
}

/// Settings of the trend fit and the remaining-life prediction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrendConfig {
    /// Level at which the fault reaches its maintenance limit (severity).
    pub limit: f64,
    /// Prior mean of the level now (severity).
    pub level_prior_mean: f64,
    /// Prior standard deviation of the level now (severity, times the noise scale `s`).
    pub level_prior_sd: f64,
    /// Prior standard deviation of a rate and of a change of rate, severity per flight cycle.
    pub rate_prior_sd: f64,
    /// Shape of the inverse-gamma prior on the noise scale `s²`.
    pub noise_shape: f64,
    /// Scale of the inverse-gamma prior on `s²` (prior mean `noise_scale / (noise_shape − 1)`).
    pub noise_scale: f64,
    /// Smallest observation standard deviation, severity (the estimator's intervals can be optimistic near 0 and 1).
    pub sigma_floor: f64,
    /// Points of the exponential-rate grid.
    pub exp_grid: usize,
    /// Largest `β·span` of the exponential-rate grid (the grid is log-spaced from [`EXP_SHAPE_MIN`] to this).
    /// Default 8. Lower bounds shorten the exponential's reach, not its hold after a rate increase: `rul_replay` of
    /// `eha evaluate-rul --trace` (seed 4) gives α-λ at λ = 0.5 / 0.75 of 0.790 / 0.860 at 4 and 0.800 / 0.865
    /// at 3, against 0.805 / 0.860 at 8.
    pub exp_shape_max: f64,
    /// Points of the change-time grid.
    pub change_grid: usize,
    /// Latest change time of `rate_change`, fraction of the history's span from its first check (the grid runs
    /// from [`CHANGE_EARLIEST`] to this). Default 0.9: a fault whose rate changes at 70 % of its life is seen at λ = 0.75 of
    /// `eha evaluate-rul` with its latest rate on only the last 10–15 % of the span. With near-perfect estimates
    /// (`--oracle-noise 0.01`, seed 4) 0.9 against 0.7 raises α-λ at λ = 0.75 from 0.94 to 0.97.
    pub change_latest: f64,
    /// Prior mass of `rate_change` relative to each other model's (1: all four models equally likely a priori).
    /// After a rate increase the exponential fits nearly as well as a change of rate, and the mixture's median
    /// falls between their extrapolations; favouring either one moves it within the scatter of 200 trajectories
    /// (`rul_replay`, α-λ at λ = 0.5 / 0.75: at 2, seed 4 0.810 / 0.870 and seed 5 0.795 / 0.875, against
    /// 0.805 / 0.860 and 0.805 / 0.875 at 1), so the default stays 1.
    pub rate_change_prior: f64,
    /// Fewest observations after the latest change time of `rate_change` (the grid ends earlier when the span's
    /// last `1 − change_latest` holds fewer): a rate fitted on fewer follows the noise.
    pub change_min_obs: usize,
    /// Draws of the remaining-life distribution.
    pub draws: usize,
    /// Draws beyond this many flight cycles count as "not within the horizon" (+∞).
    pub horizon_cycles: f64,
    /// The models weighed (default all four; `stationary` is always kept: "no trend" must stay a possible answer).
    pub models: Vec<ModelKind>,
    /// Scale of the per-draw limit uncertainty, in standard deviations of the latest estimate (0: a sharp limit).
    pub systematic_scale: f64,
    /// Half-life of an observation's weight, as a fraction of the history's span: an observation that old counts
    /// half (its standard deviation times sqrt 2). The estimator's errors drift with the level, so recent checks
    /// say more about the path to the limit than old ones. +∞: all observations weigh by their intervals only.
    /// Default 1.0, chosen with the error correlation below on `rul_replay` of three `eha evaluate-rul --trace`
    /// runs (seeds 4, 5, 6): mean α-λ 0.785 / 0.870 at λ = 0.5 / 0.75, against 0.773 / 0.853 with the former
    /// half-life 0.5 and independent errors.
    pub memory: f64,
    /// Fraction of an observation's variance that is correlated from check to check (0: independent errors). The
    /// estimator's error on one unit is mostly a smooth function of the level, not independent noise: a trend
    /// that treats it as independent reads its slow wiggles as changes of rate. With `c` this fraction and `ℓ` the
    /// correlation length, the errors' correlation is `(1 − c)·δ_ij + c·exp(−|t_i − t_j| / ℓ)`.
    pub error_correlation: f64,
    /// Correlation length `ℓ` of the correlated part of the errors, fraction of the history's span.
    pub error_correlation_length: f64,
    /// At the limit, the upper end of the remaining life's interval is this quantile of the trend's own
    /// crossings ([`Trend::limit_crossings`]; the median and the lower end are 0). Calibrated with the interval
    /// widening on simulated trajectories: near the top of the scale the estimates read low, so the fault has less
    /// life left than its trend's 95 % quantile says.
    pub at_limit_high_quantile: f64,
    /// Seed of the sampler.
    pub seed: u64,
}

impl Default for TrendConfig {
    fn default() -> Self {
        TrendConfig {
            limit: 1.0,
            level_prior_mean: 0.3,
            level_prior_sd: 0.5,
            rate_prior_sd: 0.02,
            noise_shape: 3.0,
            noise_scale: 2.0,
            sigma_floor: 0.02,
            exp_grid: 12,
            exp_shape_max: 8.0,
            change_grid: 10,
            change_latest: 0.9,
            change_min_obs: 6,
            rate_change_prior: 1.0,
            draws: 1000,
            horizon_cycles: 100_000.0,
            models: ModelKind::ALL.to_vec(),
            systematic_scale: 1.0,
            memory: 1.0,
            error_correlation: 0.5,
            error_correlation_length: 0.5,
            at_limit_high_quantile: 0.75,
            seed: 0x5eed,
        }
    }
}

impl TrendConfig {
    /// Checks every field, naming the bad one.
    pub fn validate(&self) -> Result<(), RulError> {
        let pos = |name: &'static str, v: f64| {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(RulError::Config { field: name, reason: format!("{v} must be > 0 and finite") })
            }
        };
        pos("limit", self.limit)?;
        pos("level_prior_sd", self.level_prior_sd)?;
        pos("rate_prior_sd", self.rate_prior_sd)?;
        pos("noise_scale", self.noise_scale)?;
        pos("sigma_floor", self.sigma_floor)?;
        pos("horizon_cycles", self.horizon_cycles)?;
        pos("rate_change_prior", self.rate_change_prior)?;
        if !(self.noise_shape > 1.0 && self.noise_shape.is_finite()) {
            return Err(RulError::Config { field: "noise_shape", reason: format!("{} must be > 1", self.noise_shape) });
        }
        if !(self.systematic_scale >= 0.0 && self.systematic_scale.is_finite()) {
            return Err(RulError::Config {
                field: "systematic_scale",
                reason: format!("{} must be >= 0", self.systematic_scale),
            });
        }
        if !(0.0..1.0).contains(&self.error_correlation) {
            return Err(RulError::Config {
                field: "error_correlation",
                reason: format!("{} must be in [0, 1)", self.error_correlation),
            });
        }
        pos("error_correlation_length", self.error_correlation_length)?;
        if !(0.0..=1.0).contains(&self.at_limit_high_quantile) {
            return Err(RulError::Config {
                field: "at_limit_high_quantile",
                reason: format!("{} must be in [0, 1]", self.at_limit_high_quantile),
            });
        }
        if self.memory.is_nan() || self.memory <= 0.0 {
            return Err(RulError::Config { field: "memory", reason: format!("{} must be > 0", self.memory) });
        }
        if !(self.exp_shape_max > EXP_SHAPE_MIN && self.exp_shape_max.is_finite()) {
            return Err(RulError::Config {
                field: "exp_shape_max",
                reason: format!("{} must be finite and > {EXP_SHAPE_MIN}", self.exp_shape_max),
            });
        }
        if !(self.change_latest > CHANGE_EARLIEST && self.change_latest < 1.0) {
            return Err(RulError::Config {
                field: "change_latest",
                reason: format!("{} must be in ({CHANGE_EARLIEST}, 1)", self.change_latest),
            });
        }
        if !self.level_prior_mean.is_finite() {
            return Err(RulError::Config { field: "level_prior_mean", reason: "must be finite".into() });
        }
        for (name, v) in [("exp_grid", self.exp_grid), ("change_grid", self.change_grid), ("draws", self.draws)] {
            if v == 0 {
                return Err(RulError::Config { field: name, reason: "must be > 0".into() });
            }
        }
        Ok(())
    }
}

/// One posterior draw of a model's mean path.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Draw {
    kind: ModelKind,
    beta: f64,
    a: f64,
    b: f64,
    /// This draw's limit (severity).
    limit: f64,
}

impl Draw {
    /// Mean level `tau` cycles after the last observation (tau >= 0).
    fn level(&self, tau: f64) -> f64 {
        match self.kind {
            ModelKind::Stationary => self.a,
            ModelKind::Linear | ModelKind::RateChange => self.a + self.b * tau,
            ModelKind::Exponential => self.a + self.b * g_exp(self.beta, tau),
        }
    }

    /// Cycles after the last observation until the mean level reaches the draw's limit (+∞ if never).
    fn crossing(&self) -> f64 {
        let limit = self.limit;
        if self.a >= limit {
            return 0.0;
        }
        if self.kind == ModelKind::Stationary || self.b <= 0.0 {
            return f64::INFINITY;
        }
        let gap = limit - self.a;
        match self.kind {
            ModelKind::Exponential => (1.0 + self.beta * gap / self.b).ln() / self.beta,
            _ => gap / self.b,
        }
    }
}

/// Spreads remaining-life draws (flight cycles, in draw order) about their median by `scale` in log cycles:
/// `d → m·(d/m)^scale`. A monotone map of each draw, so quantiles map to quantiles and a draw-by-draw minimum over
/// faults stays one; the median, 0 and +∞ stay where they are (a median of 0 or +∞ leaves every draw as it is).
pub fn widen(draws: &mut [f64], scale: f64) {
    if scale == 1.0 || draws.is_empty() {
        return;
    }
    let mut sorted = draws.to_vec();
    sorted.sort_by(f64::total_cmp);
    let m = quantile(&sorted, 0.5);
    if !(m.is_finite() && m > 0.0) {
        return;
    }
    for d in draws.iter_mut().filter(|d| d.is_finite() && **d > 0.0) {
        *d = m * (*d / m).powf(scale);
    }
}

/// `(e^{βτ} − 1)/β`, → τ as β → 0.
fn g_exp(beta: f64, tau: f64) -> f64 {
    let x = beta * tau;
    if x.abs() < 1e-8 {
        tau
    } else {
        x.exp_m1() / beta
    }
}

/// A conjugate normal-inverse-gamma posterior.
#[derive(Debug, Clone)]
struct Posterior {
    mean: DVector<f64>,
    chol: DMatrix<f64>,
    an: f64,
    bn: f64,
    log_evidence: f64,
}

/// Natural log of the gamma function (Lanczos, g = 7, |error| < 1e-13 for x > 0.5).
fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        return (std::f64::consts::PI / (std::f64::consts::PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut s = C[0];
    for (i, c) in C.iter().enumerate().skip(1) {
        s += c / (x + i as f64);
    }
    let t = x + 7.5;
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + s.ln()
}

/// Fits `y_i ~ N(x_i·w, s²σ_i²)` with `w | s² ~ N(m0, s² diag(v0))`, `s² ~ IG(a0, b0)`.
fn fit_nig(rows: &[Vec<f64>], y: &[f64], sigma: &[f64], m0: &[f64], v0: &[f64], a0: f64, b0: f64) -> Option<Posterior> {
    let n = y.len();
    let p = m0.len();
    let mut lam = DMatrix::<f64>::zeros(p, p);
    let mut rhs = DVector::<f64>::zeros(p);
    let mut yy = 0.0;
    let mut log_sigma = 0.0;
    for i in 0..n {
        let w = 1.0 / (sigma[i] * sigma[i]);
        for r in 0..p {
            rhs[r] += w * rows[i][r] * y[i];
            for c in 0..p {
                lam[(r, c)] += w * rows[i][r] * rows[i][c];
            }
        }
        yy += w * y[i] * y[i];
        log_sigma += sigma[i].ln();
    }
    let mut m0v0 = 0.0;
    let mut log_det_v0 = 0.0;
    for r in 0..p {
        lam[(r, r)] += 1.0 / v0[r];
        rhs[r] += m0[r] / v0[r];
        m0v0 += m0[r] * m0[r] / v0[r];
        log_det_v0 += v0[r].ln();
    }
    let ch = lam.clone().cholesky()?;
    let mean = ch.solve(&rhs);
    let quad = mean.dot(&(&lam * &mean));
    let an = a0 + n as f64 / 2.0;
    let bn = b0 + 0.5 * (yy + m0v0 - quad).max(1e-300);
    // log|Vn| = −log|Λn| = −2 Σ log L_ii.
    let l = ch.l();
    let log_det_lam: f64 = (0..p).map(|i| 2.0 * l[(i, i)].ln()).sum();
    let log_evidence = -0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln() - log_sigma
        + 0.5 * (-log_det_lam - log_det_v0)
        + a0 * b0.ln()
        - an * bn.ln()
        + ln_gamma(an)
        - ln_gamma(a0);
    // Cholesky factor of Vn = Λn⁻¹ for sampling: Vn = (L Lᵀ)⁻¹ = L⁻ᵀ L⁻¹, so x = L⁻ᵀ z has covariance Vn.
    let linv = l.clone().try_inverse()?;
    let chol = linv.transpose();
    if !(log_evidence.is_finite() && mean.iter().all(|v| v.is_finite())) {
        return None;
    }
    Some(Posterior { mean, chol, an, bn, log_evidence })
}

/// One fitted component: a model at one grid point.
#[derive(Debug, Clone)]
struct Component {
    kind: ModelKind,
    /// Exponential rate β (per cycle), 0 otherwise.
    beta: f64,
    /// Change time τc (cycles from the last observation, < 0) of `rate_change`, 0 otherwise.
    tc: f64,
    /// Log of prior mass times evidence.
    log_weight: f64,
    post: Posterior,
}

/// One fitted component of a trend, for diagnostics ([`Trend::components`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ComponentSummary {
    /// The model.
    pub kind: ModelKind,
    /// Exponential rate β, per flight cycle (0 for the other models).
    pub beta_per_cycle: f64,
    /// Flight cycle of the change of rate (`rate_change`; NaN for the other models).
    pub change_cycle: f64,
    /// Normalised posterior weight.
    pub weight: f64,
    /// Log marginal likelihood (evidence), before the prior mass.
    pub log_evidence: f64,
    /// Posterior mean of the parameters at the last observation: level (severity), rate (severity per cycle) and,
    /// for `rate_change`, the change of rate before the change time (severity per cycle).
    pub mean: Vec<f64>,
}

/// A fault's fitted trend.
#[derive(Debug, Clone)]
pub struct Trend {
    components: Vec<Component>,
    /// Normalised posterior weight of each component.
    weights: Vec<f64>,
    draws: Vec<Draw>,
    /// Cycle of the last observation.
    pub last_cycle: f64,
    /// Observations used.
    pub n: usize,
    limit: f64,
    /// Standard deviation of the per-draw limit.
    limit_sd: f64,
    horizon: f64,
    /// The latest estimate is at the limit ([`at_limit`]): no life left.
    at_limit: bool,
    /// [`TrendConfig::at_limit_high_quantile`].
    at_limit_high_quantile: f64,
}

/// Summary of a fault's remaining life.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultLife {
    /// Median flight cycles from the last observation until the limit (+∞ when not reached within the horizon).
    pub median: f64,
    /// 5 % quantile (+∞ as `median`).
    pub low: f64,
    /// 95 % quantile (+∞ when beyond the horizon).
    pub high: f64,
    /// Posterior weight of each model.
    pub models: Vec<(ModelKind, f64)>,
}

/// The `q` quantile of sorted values (nearest rank, interpolated), +∞ allowed.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let i = pos.floor() as usize;
    let j = (i + 1).min(sorted.len() - 1);
    let f = pos - i as f64;
    if f == 0.0 || sorted[i] == sorted[j] {
        sorted[i]
    } else if sorted[j].is_infinite() {
        if f < 0.5 {
            sorted[i]
        } else {
            sorted[j]
        }
    } else {
        sorted[i] + f * (sorted[j] - sorted[i])
    }
}

impl Trend {
    /// Fits the four models to `obs` (any order; at least 3 observations spanning at least one cycle).
    pub fn fit(obs: &[Observation], cfg: &TrendConfig) -> Result<Trend, RulError> {
        cfg.validate()?;
        for (i, o) in obs.iter().enumerate() {
            if !(o.cycle.is_finite() && o.level.is_finite() && o.low.is_finite() && o.high.is_finite())
                || o.low > o.high
            {
                return Err(RulError::Observation { index: i, reason: format!("{o:?} is not finite or low > high") });
            }
        }
        let mut obs = obs.to_vec();
        obs.sort_by(|a, b| a.cycle.total_cmp(&b.cycle));
        let n = obs.len();
        if n < 3 {
            return Err(RulError::NotEnough { have: n, need: 3, what: "observations" });
        }
        let t_last = obs[n - 1].cycle;
        let span = t_last - obs[0].cycle;
        if span < 1.0 {
            return Err(RulError::NotEnough { have: span as usize, need: 1, what: "cycles of history" });
        }
        let tau: Vec<f64> = obs.iter().map(|o| o.cycle - t_last).collect();
        let y: Vec<f64> = obs.iter().map(|o| o.level).collect();
        let sigma: Vec<f64> = obs
            .iter()
            .map(|o| {
                let age = (t_last - o.cycle) / (cfg.memory * span);
                ((o.high - o.low) / 3.92).max(cfg.sigma_floor) * 2f64.powf(0.5 * age)
            })
            .collect();
        // Whitening of the errors `s·S·C^{1/2}` (S = diag σ, C their correlation): with C = L Lᵀ, the models are
        // fitted to L⁻¹ S⁻¹ y against L⁻¹ S⁻¹ X with unit noise, and the evidence takes log|S L| back.
        let whiten =
            if cfg.error_correlation > 0.0 {
                let ell = cfg.error_correlation_length * span;
                let c = cfg.error_correlation;
                let corr = DMatrix::<f64>::from_fn(n, n, |i, j| {
                    if i == j {
                        1.0
                    } else {
                        c * (-(tau[i] - tau[j]).abs() / ell).exp()
                    }
                });
                let l =
                    corr.cholesky().ok_or_else(|| RulError::Numerical("error correlation not positive".into()))?.l();
                Some(l)
            } else {
                None
            };
        let transform = |rows: Vec<Vec<f64>>| -> Vec<Vec<f64>> {
            let Some(l) = &whiten else { return rows };
            let p = rows.first().map_or(0, |r| r.len());
            let x = DMatrix::<f64>::from_fn(n, p, |i, j| rows[i][j] / sigma[i]);
            let w = l.solve_lower_triangular(&x).expect("a Cholesky factor has a non-zero diagonal");
            (0..n).map(|i| (0..p).map(|j| w[(i, j)]).collect()).collect()
        };
        let (y_fit, sigma_fit): (Vec<f64>, Vec<f64>) = if whiten.is_some() {
            let yv = transform(y.iter().map(|&v| vec![v]).collect());
            (yv.into_iter().map(|r| r[0]).collect(), vec![1.0; n])
        } else {
            (y.clone(), sigma.clone())
        };
        // fit_nig takes log|S| from the σ it is given (all 1 when whitened): log|S L| is then added to every evidence.
        let log_det_fix = whiten
            .as_ref()
            .map_or(0.0, |l| sigma.iter().map(|s| s.ln()).sum::<f64>() + (0..n).map(|i| l[(i, i)].ln()).sum::<f64>());
        let (a0, b0) = (cfg.noise_shape, cfg.noise_scale);
        let lv = cfg.level_prior_sd.powi(2);
        let rv = cfg.rate_prior_sd.powi(2);
        let m = cfg.level_prior_mean;
        let mut comps = Vec::new();
        let on = |k: ModelKind| k == ModelKind::Stationary || cfg.models.contains(&k);
        let mut push =
            |kind: ModelKind, (beta, tc): (f64, f64), log_prior: f64, rows: Vec<Vec<f64>>, m0: &[f64], v0: &[f64]| {
                if !on(kind) {
                    return;
                }
                if let Some(mut post) = fit_nig(&transform(rows), &y_fit, &sigma_fit, m0, v0, a0, b0) {
                    post.log_evidence -= log_det_fix;
                    comps.push(Component { kind, beta, tc, log_weight: log_prior + post.log_evidence, post });
                }
            };
        push(ModelKind::Stationary, (0.0, 0.0), 0.0, tau.iter().map(|_| vec![1.0]).collect(), &[m], &[lv]);
        push(ModelKind::Linear, (0.0, 0.0), 0.0, tau.iter().map(|&t| vec![1.0, t]).collect(), &[m, 0.0], &[lv, rv]);
        let ne = cfg.exp_grid;
        for k in 0..ne {
            let f = if ne == 1 { 0.5 } else { k as f64 / (ne - 1) as f64 };
            let beta = (EXP_SHAPE_MIN.ln() + f * (cfg.exp_shape_max / EXP_SHAPE_MIN).ln()).exp() / span;
            let rows = tau.iter().map(|&t| vec![1.0, g_exp(beta, t)]).collect();
            push(ModelKind::Exponential, (beta, 0.0), -(ne as f64).ln(), rows, &[m, 0.0], &[lv, rv]);
        }
        let nc = cfg.change_grid;
        // The latest change time, fraction of the span: at most `change_latest`, and `change_min_obs` observations
        // after it (never before the grid's start).
        let latest = obs.len().checked_sub(cfg.change_min_obs + 1).map_or(CHANGE_EARLIEST, |i| {
            ((obs[i].cycle - obs[0].cycle) / span).clamp(CHANGE_EARLIEST, cfg.change_latest)
        });
        for k in 0..nc {
            let f =
                if nc == 1 { 0.5 } else { CHANGE_EARLIEST + (latest - CHANGE_EARLIEST) * k as f64 / (nc - 1) as f64 };
            let tc = -span * (1.0 - f);
            let rows = tau.iter().map(|&t| vec![1.0, t, (t - tc).min(0.0)]).collect();
            push(
                ModelKind::RateChange,
                (0.0, tc),
                cfg.rate_change_prior.ln() - (nc as f64).ln(),
                rows,
                &[m, 0.0, 0.0],
                &[lv, rv, rv],
            );
        }
        if comps.is_empty() {
            return Err(RulError::Numerical("no model could be fitted".into()));
        }
        let max = comps.iter().map(|c| c.log_weight).fold(f64::NEG_INFINITY, f64::max);
        let mut weights: Vec<f64> = comps.iter().map(|c| (c.log_weight - max).exp()).collect();
        let total: f64 = weights.iter().sum();
        weights.iter_mut().for_each(|w| *w /= total);
        let limit_sd = cfg.systematic_scale * sigma[n - 1];
        let mut trend = Trend {
            components: comps,
            weights,
            draws: Vec::new(),
            last_cycle: t_last,
            n,
            limit: cfg.limit,
            limit_sd,
            at_limit: at_limit(&obs[n - 1], cfg.limit),
            at_limit_high_quantile: cfg.at_limit_high_quantile,
            horizon: cfg.horizon_cycles,
        };
        trend.draws = trend.sample(cfg.draws, cfg.seed ^ (n as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
        Ok(trend)
    }

    fn sample(&self, count: usize, seed: u64) -> Vec<Draw> {
        let mut rng = Pcg64::seed_from_u64(seed);
        // Systematic resampling of components: draw counts proportional to the weights, low variance.
        let mut draws = Vec::with_capacity(count);
        let u0: f64 = rng.gen::<f64>() / count as f64;
        let mut cum = 0.0;
        let mut next = u0;
        for (c, w) in self.components.iter().zip(&self.weights) {
            cum += w;
            while next < cum && draws.len() < count {
                let s2 = 1.0 / Gamma::new(c.post.an, 1.0 / c.post.bn).expect("positive shape").sample(&mut rng);
                let p = c.post.mean.len();
                let z = DVector::<f64>::from_fn(p, |_, _| StandardNormal.sample(&mut rng));
                let w = &c.post.mean + (&c.post.chol * z) * s2.sqrt();
                let b = if p > 1 { w[1] } else { 0.0 };
                let z: f64 = StandardNormal.sample(&mut rng);
                draws.push(Draw { kind: c.kind, beta: c.beta, a: w[0], b, limit: self.limit + self.limit_sd * z });
                next += 1.0 / count as f64;
            }
        }
        draws
    }

    /// Every fitted component (a model at one grid point) with its posterior weight and log evidence, in fit order:
    /// what the model weights are made of.
    pub fn components(&self) -> Vec<ComponentSummary> {
        self.components
            .iter()
            .zip(&self.weights)
            .map(|(c, &weight)| ComponentSummary {
                kind: c.kind,
                beta_per_cycle: c.beta,
                change_cycle: if c.kind == ModelKind::RateChange { self.last_cycle + c.tc } else { f64::NAN },
                weight,
                log_evidence: c.post.log_evidence,
                mean: c.post.mean.iter().copied().collect(),
            })
            .collect()
    }

    /// Posterior weight of each model.
    pub fn model_weights(&self) -> Vec<(ModelKind, f64)> {
        ModelKind::ALL
            .iter()
            .map(|&k| (k, self.components.iter().zip(&self.weights).filter(|(c, _)| c.kind == k).map(|(_, w)| w).sum()))
            .collect()
    }

    /// Sampled flight cycles from the last observation until the limit, in draw order (+∞ beyond the horizon),
    /// whether or not the latest estimate is at the limit.
    fn free_crossings(&self) -> Vec<f64> {
        self.draws
            .iter()
            .map(|d| {
                let c = d.crossing();
                if c > self.horizon {
                    f64::INFINITY
                } else {
                    c
                }
            })
            .collect()
    }

    /// The remaining-life summary (median and 90 % interval): [`Trend::summarise`] of [`Trend::life_draws`]
    /// unwidened.
    pub fn life(&self) -> FaultLife {
        self.summarise(&self.life_draws(1.0))
    }

    /// The draws a remaining-life summary is made of, in draw order, spread about their median by `scale`
    /// ([`widen`]): the trend's sampled crossings of the limit (+∞ beyond the horizon), or at the limit what the
    /// trend still allows ([`Trend::limit_crossings`]). Draw `j` of two trends fitted with the same settings are
    /// independent, so a draw-by-draw minimum samples the earliest of two faults.
    pub fn life_draws(&self, scale: f64) -> Vec<f64> {
        let mut c = if self.at_limit { self.limit_crossings() } else { self.free_crossings() };
        widen(&mut c, scale);
        c
    }

    /// The remaining-life summary of `draws` (from [`Trend::life_draws`]). At the limit the median and the lower
    /// end are 0, the upper end their `at_limit_high_quantile`: the estimates there may read low, so the fault may
    /// have a few cycles left, no more than its trend gives.
    pub fn summarise(&self, draws: &[f64]) -> FaultLife {
        let mut c = draws.to_vec();
        c.sort_by(f64::total_cmp);
        let models = self.model_weights();
        if self.at_limit {
            return FaultLife { median: 0.0, low: 0.0, high: quantile(&c, self.at_limit_high_quantile), models };
        }
        FaultLife { median: quantile(&c, 0.5), low: quantile(&c, 0.05), high: quantile(&c, 0.95), models }
    }

    /// What the trend says of the remaining life of a fault at its limit, in draw order: its own crossings of the
    /// limit, a draw that never reaches the limit taken as already there (a trend that does
    /// not move at the top of the scale is a fault sitting at its limit, its estimates reading low).
    pub fn limit_crossings(&self) -> Vec<f64> {
        self.free_crossings().into_iter().map(|c| if c.is_finite() { c } else { 0.0 }).collect()
    }

    /// Quantiles `qs` of the mean level `tau` cycles after the last observation, clamped to [0, limit·1.2]: the
    /// fitted trend and its cone.
    pub fn level_quantiles(&self, tau: f64, qs: &[f64]) -> Vec<f64> {
        let mut v: Vec<f64> = self.draws.iter().map(|d| d.level(tau.max(0.0)).clamp(0.0, self.limit * 1.2)).collect();
        v.sort_by(f64::total_cmp);
        qs.iter().map(|&q| quantile(&v, q)).collect()
    }

    /// Posterior mean level at `tau` cycles after the last observation (may be negative: the past is fitted too).
    pub fn mean_level(&self, tau: f64) -> f64 {
        self.components
            .iter()
            .zip(&self.weights)
            .map(|(c, w)| {
                let m = &c.post.mean;
                let v = match c.kind {
                    ModelKind::Stationary => m[0],
                    ModelKind::Linear => m[0] + m[1] * tau,
                    ModelKind::Exponential => m[0] + m[1] * g_exp(c.beta, tau),
                    ModelKind::RateChange => m[0] + m[1] * tau + m[2] * (tau - c.tc).min(0.0),
                };
                w * v
            })
            .sum()
    }
}

#[cfg(test)]
pub(crate) fn stationary_log_evidence_for_tests(obs: &[Observation], cfg: &TrendConfig) -> f64 {
    let y: Vec<f64> = obs.iter().map(|o| o.level).collect();
    let sigma: Vec<f64> = obs.iter().map(|o| ((o.high - o.low) / 3.92).max(cfg.sigma_floor)).collect();
    let rows: Vec<Vec<f64>> = obs.iter().map(|_| vec![1.0]).collect();
    fit_nig(&rows, &y, &sigma, &[cfg.level_prior_mean], &[cfg.level_prior_sd.powi(2)], cfg.noise_shape, cfg.noise_scale)
        .expect("fit")
        .log_evidence
}

#[cfg(test)]
impl Trend {
    /// Log evidence of the first fitted component of `kind` (the only one for `stationary` and `linear`).
    pub(crate) fn log_evidence_for_tests(&self, kind: ModelKind) -> f64 {
        self.components.iter().find(|c| c.kind == kind).expect("a fitted component").post.log_evidence
    }
}

#[cfg(test)]
pub(crate) fn ln_gamma_for_tests(x: f64) -> f64 {
    ln_gamma(x)
}
