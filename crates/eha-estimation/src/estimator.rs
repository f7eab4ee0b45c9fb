//! Beyond the paper: a six-fault estimator that is not told which faults are present.
//!
//! 1. **Surrogate.** Each precursor, transformed to a smooth scale (logs of ratios, `ln(1 - rho)`), is fitted by a
//!    full cubic polynomial in the six levels (84 terms, ridge least squares) on detailed-model preflights of units
//!    with random faults (each level 0 with probability 0.4, else uniform), healthy-unit variability and sensor
//!    noise. The residual covariance (healthy scatter plus surrogate error, all precursors jointly) is the noise
//!    model of the likelihood.
//! 2. **Bayesian inversion.** Uniform prior on [0,1]^6, Gaussian likelihood with that covariance. The posterior is
//!    explored by population Monte Carlo: a Halton design, then two rounds of importance sampling from Gaussian
//!    mixtures centred on resampled particles. Each level is reported as the posterior median with the 95 %
//!    credible interval. Where the precursors cannot tell two faults apart the posterior is wide along them, and so
//!    are the intervals: the estimator does not guess.

use crate::error::EstimationError;
use crate::precursors::{self, Precursors};
use crate::preflight::{self, PreflightTraces};
use eha_model::{Fault, FaultLevels, Params, Preflight, Tolerances};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Current [`Surrogate::format`].
pub const SURROGATE_FORMAT: u32 = 2;

/// Smooth, bounded scale on which precursor `name` is modelled.
///
/// Amplitude, E(tau) and spool-opening ratios are clipped to a physical range and taken on a log scale; correlations
/// close to 1 and spectral distances are resolved on a log scale.
pub fn transform(name: &str, v: f64) -> f64 {
    if name.starts_with("rho_") {
        ((1.0 - v).max(0.0) + 1e-4).ln()
    } else if name.ends_with("_distance") {
        (v + 1e-3).ln()
    } else if name.starts_with("a_") || name.starts_with("e_") || name.starts_with("ramp_xs_") {
        // Positive ratios of products of gains: additive on a log scale, which a polynomial follows.
        v.clamp(0.02, 50.0).ln()
    } else if name.starts_with("ramp_") {
        v.clamp(-10.0, 30.0)
    } else {
        v
    }
}

/// Exponents of the monomials of total degree <= `degree` in 6 variables.
fn monomials(degree: u32) -> Vec<[u8; 6]> {
    let mut out = Vec::new();
    let d = degree as u8;
    for a in 0..=d {
        for b in 0..=d - a {
            for c in 0..=d - a - b {
                for e in 0..=d - a - b - c {
                    for f in 0..=d - a - b - c - e {
                        for g in 0..=d - a - b - c - e - f {
                            out.push([a, b, c, e, f, g]);
                        }
                    }
                }
            }
        }
    }
    out
}

/// A fitted surrogate of the precursors as functions of the six fault levels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Surrogate {
    /// Format version.
    pub format: u32,
    /// Hash of the inputs it was trained on.
    pub key: String,
    /// Precursor names.
    pub precursors: Vec<String>,
    /// Polynomial degree.
    pub degree: u32,
    /// Monomial exponents, one per term.
    pub terms: Vec<[u8; 6]>,
    /// Scale of each transformed precursor (its healthy standard deviation): residuals are in these units.
    pub scale: Vec<f64>,
    /// Coefficients, `[precursor][term]`, in scaled units.
    pub coef: Vec<Vec<f64>>,
    /// Residual covariance of the scaled precursors, row-major `k x k`.
    pub residual_cov: Vec<f64>,
    /// Coefficient of determination of each precursor's fit.
    pub r2: Vec<f64>,
    /// Number of training preflights.
    pub training_cases: usize,
    /// Split-conformal widening of each fault's interval, calibrated on held-out cases ([`Estimator::calibrate`]):
    /// the reported interval is the median +/- `interval_scale * (posterior half-width + INTERVAL_FLOOR)`, clipped
    /// to [0, 1]. 1 until calibrated.
    pub interval_scale: [f64; 6],
    /// Median calibrated interval width of each fault on the calibration cases, severity: a fault whose median
    /// width exceeds [`IDENTIFIABLE_WIDTH`] is one the preflight signals cannot resolve.
    pub median_width: [f64; 6],
}

/// Largest median interval width of a fault the estimator calls identifiable, severity.
pub const IDENTIFIABLE_WIDTH: f64 = 0.4;

/// Floor added to posterior half-widths before the conformal scaling, severity: keeps a minimum interval where the
/// posterior is (over)confident.
pub const INTERVAL_FLOOR: f64 = 0.02;

/// Target coverage of the calibrated intervals.
pub const COVERAGE: f64 = 0.95;

/// The training set: fault levels and transformed precursors of each case.
pub struct TrainingSet {
    /// Levels, canonical order.
    pub levels: Vec<[f64; 6]>,
    /// Transformed precursors.
    pub values: Vec<Vec<f64>>,
    /// Precursor names.
    pub names: Vec<String>,
}

/// Random fault levels as used for training and evaluation: each fault absent with probability `p_zero`, else
/// uniform on [0, 1].
pub fn random_levels(rng: &mut impl Rng, p_zero: f64) -> [f64; 6] {
    let mut l = [0.0; 6];
    for v in &mut l {
        if rng.gen::<f64>() >= p_zero {
            *v = rng.gen::<f64>();
        }
    }
    l
}

/// Simulates `n` preflights of random units on all cores: fault levels from [`random_levels`] (absent with
/// probability `p_zero`), unit variability and noise all drawn from `seed`. `progress` is called once per case.
#[allow(clippy::too_many_arguments)]
pub fn simulate_cases(
    nominal: &Params,
    tol: &Tolerances,
    preflight: &Preflight,
    expected: &PreflightTraces,
    n: usize,
    seed: u64,
    p_zero: f64,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<([f64; 6], Precursors)>, EstimationError> {
    (0..n as u64)
        .into_par_iter()
        .map(|i| {
            let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed.wrapping_mul(1_000_003).wrapping_add(i));
            let levels = random_levels(&mut rng, p_zero);
            let unit = nominal.with_variability(tol, rng.gen());
            let tr = preflight::run_unit(&unit, &FaultLevels::from_array(levels)?, rng.gen(), preflight)?;
            let p = precursors::compute(&tr, expected)?;
            progress();
            Ok((levels, p))
        })
        .collect()
}

impl TrainingSet {
    /// The training set of simulated cases.
    pub fn from_cases(cases: &[([f64; 6], Precursors)]) -> Self {
        let names = transformed(&cases[0].1).0;
        let values = cases.iter().map(|(_, p)| transformed(p).1).collect();
        TrainingSet { levels: cases.iter().map(|c| c.0).collect(), values, names }
    }
}

/// Whether the estimator uses precursor `name`. The paper's C and the ratios normalised by the actual response
/// (`ol_flow_gain`, `e_norm_*`) are left to the maps: they diverge when the actual response vanishes (a seized
/// spool), which a smooth surrogate cannot follow; their bounded counterparts (`a_*`, `e_ratio_*`) carry the same
/// information.
pub fn uses(name: &str) -> bool {
    !(name.starts_with("c_") || name.starts_with("e_norm_") || name == "ol_flow_gain")
}

/// The precursors the estimator uses, on the surrogate's scale, with their names.
pub fn transformed(p: &Precursors) -> (Vec<String>, Vec<f64>) {
    p.names.iter().zip(&p.values).filter(|(n, _)| uses(n)).map(|(n, v)| (n.clone(), transform(n, *v))).unzip()
}

fn design_row(terms: &[[u8; 6]], l: &[f64; 6], row: &mut [f64]) {
    let mut pow = [[1.0f64; 4]; 6];
    for d in 0..6 {
        for e in 1..4 {
            pow[d][e] = pow[d][e - 1] * l[d];
        }
    }
    for (t, ex) in terms.iter().enumerate() {
        let mut v = 1.0;
        for d in 0..6 {
            v *= pow[d][ex[d] as usize];
        }
        row[t] = v;
    }
}

impl Surrogate {
    /// Fits the surrogate on `set` with `scale` (healthy sd of each transformed precursor).
    pub fn fit(set: &TrainingSet, degree: u32, key: String) -> Result<Self, EstimationError> {
        if !(1..=3).contains(&degree) {
            return Err(EstimationError::OutOfRange {
                field: "degree".into(),
                value: degree as f64,
                reason: "1..=3".into(),
            });
        }
        let terms = monomials(degree);
        let (n, t, k) = (set.levels.len(), terms.len(), set.names.len());
        if n < 2 * t {
            return Err(EstimationError::OutOfRange {
                field: "training cases".into(),
                value: n as f64,
                reason: format!("at least {} for degree {degree}", 2 * t),
            });
        }
        // Scale: the spread of each transformed precursor over the training set's near-healthy cases.
        let healthy: Vec<&Vec<f64>> =
            set.levels.iter().zip(&set.values).filter(|(l, _)| l.iter().all(|v| *v < 0.05)).map(|(_, v)| v).collect();
        let scale: Vec<f64> = (0..k)
            .map(|j| {
                let col: Vec<f64> = if healthy.len() >= 10 {
                    healthy.iter().map(|v| v[j]).collect()
                } else {
                    set.values.iter().map(|v| v[j]).collect()
                };
                let m = col.iter().sum::<f64>() / col.len() as f64;
                (col.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (col.len() as f64 - 1.0)).sqrt().max(1e-9)
            })
            .collect();
        let mut x = DMatrix::<f64>::zeros(n, t);
        let mut row = vec![0.0; t];
        for (i, l) in set.levels.iter().enumerate() {
            design_row(&terms, l, &mut row);
            for (c, v) in row.iter().enumerate() {
                x[(i, c)] = *v;
            }
        }
        let y = DMatrix::<f64>::from_fn(n, k, |i, j| set.values[i][j] / scale[j]);
        let mut xtx = x.transpose() * &x;
        for d in 0..t {
            xtx[(d, d)] += 1e-8 * n as f64;
        }
        let chol = xtx
            .cholesky()
            .ok_or(EstimationError::Incompatible { what: "surrogate", reason: "singular normal equations".into() })?;
        let b = chol.solve(&(x.transpose() * &y));
        let resid = &y - &x * &b;
        let dof = (n - t) as f64;
        let cov = resid.transpose() * &resid / dof;
        let r2 = (0..k)
            .map(|j| {
                let col = y.column(j);
                let m = col.mean();
                let tot: f64 = col.iter().map(|v| (v - m).powi(2)).sum();
                1.0 - resid.column(j).norm_squared() / tot.max(1e-300)
            })
            .collect();
        Ok(Surrogate {
            format: SURROGATE_FORMAT,
            key,
            precursors: set.names.clone(),
            degree,
            terms,
            scale,
            coef: (0..k).map(|j| b.column(j).iter().cloned().collect()).collect(),
            residual_cov: cov.iter().cloned().collect::<Vec<f64>>(),
            r2,
            training_cases: n,
            interval_scale: [1.0; 6],
            median_width: [1.0; 6],
        })
    }
}

/// One fault's estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LevelEstimate {
    /// Posterior median, severity.
    pub level: f64,
    /// Lower end of the 95 % credible interval.
    pub low: f64,
    /// Upper end of the 95 % credible interval.
    pub high: f64,
}

/// The estimator ready to run: surrogate plus the factorised noise model.
pub struct Estimator {
    s: Surrogate,
    /// Inverse Cholesky factor of the residual covariance (whitening), `k x k`.
    whiten: DMatrix<f64>,
    coef: DMatrix<f64>,
}

/// Halton radical inverse in base `b`.
fn halton(i: u64, b: u64) -> f64 {
    let (mut f, mut r, mut i) = (1.0, 0.0, i);
    while i > 0 {
        f /= b as f64;
        r += f * (i % b) as f64;
        i /= b;
    }
    r
}

impl Estimator {
    /// Prepares `s` for estimation.
    pub fn new(s: Surrogate) -> Result<Self, EstimationError> {
        let k = s.precursors.len();
        if s.residual_cov.len() != k * k || s.coef.len() != k || s.scale.len() != k {
            return Err(EstimationError::Incompatible { what: "surrogate", reason: "inconsistent dimensions".into() });
        }
        let cov = DMatrix::from_row_slice(k, k, &s.residual_cov);
        let chol = cov.cholesky().ok_or(EstimationError::Incompatible {
            what: "surrogate",
            reason: "residual covariance not positive definite".into(),
        })?;
        let l = chol.l();
        let whiten = l.try_inverse().ok_or(EstimationError::Incompatible {
            what: "surrogate",
            reason: "singular residual covariance".into(),
        })?;
        let t = s.terms.len();
        let coef = DMatrix::from_fn(k, t, |j, c| s.coef[j][c]);
        Ok(Estimator { s, whiten, coef })
    }

    /// The surrogate in use.
    pub fn surrogate(&self) -> &Surrogate {
        &self.s
    }

    /// Whether the preflight signals resolve `fault` (from the calibration, see [`Surrogate::median_width`]).
    pub fn identifiable(&self, fault: Fault) -> bool {
        self.s.median_width[fault.index()] <= IDENTIFIABLE_WIDTH
    }

    /// Surrogate prediction of the scaled precursors at `l`.
    fn predict(&self, l: &[f64; 6], row: &mut [f64]) -> DVector<f64> {
        design_row(&self.s.terms, l, row);
        &self.coef * DVector::from_column_slice(row)
    }

    /// Multivariate Student-t log-likelihood (nu = 4): the surrogate's misfit is heavier-tailed than Gaussian where
    /// the physics turns sharply (a spool that starts to seize), and a Gaussian would be overconfident there.
    fn log_lik(&self, l: &[f64; 6], y: &DVector<f64>, row: &mut [f64]) -> f64 {
        const NU: f64 = 4.0;
        let r = y - self.predict(l, row);
        let m2 = (&self.whiten * r).norm_squared();
        -0.5 * (NU + y.len() as f64) * (1.0 + m2 / NU).ln()
    }

    /// Estimates the six levels from measured precursors `p` (names must match the surrogate's).
    pub fn estimate(&self, p: &Precursors) -> Result<[LevelEstimate; 6], EstimationError> {
        let (names, z) = transformed(p);
        if names != self.s.precursors {
            return Err(EstimationError::Incompatible {
                what: "precursors",
                reason: "names differ from the surrogate's (different preflight definition?)".into(),
            });
        }
        if z.iter().any(|v| !v.is_finite()) {
            return Err(EstimationError::OutOfRange {
                field: "precursors".into(),
                value: f64::NAN,
                reason: "non-finite precursor".into(),
            });
        }
        let y = DVector::from_iterator(z.len(), z.iter().zip(&self.s.scale).map(|(v, s)| v / s));
        let mut row = vec![0.0; self.s.terms.len()];
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0xE57_1A7E);

        // Stage 1: a Halton design over the prior, plus the healthy corner.
        const PRIMES: [u64; 6] = [2, 3, 5, 7, 11, 13];
        let mut particles: Vec<([f64; 6], f64)> = (1..=2048u64)
            .map(|i| {
                let mut l = [0.0; 6];
                for d in 0..6 {
                    l[d] = halton(i, PRIMES[d]);
                }
                l
            })
            .chain(std::iter::once([0.0; 6]))
            .map(|l| {
                let ll = self.log_lik(&l, &y, &mut row);
                (l, ll)
            })
            .collect();
        // Stage 2: adaptive random-walk Metropolis chains from the best distinct design points.
        particles.sort_by(|a, b| b.1.total_cmp(&a.1));
        let mut starts: Vec<[f64; 6]> = Vec::new();
        for (l, _) in &particles {
            if starts.iter().all(|s| (0..6).map(|d| (s[d] - l[d]).abs()).fold(0.0, f64::max) > 0.2) {
                starts.push(*l);
                if starts.len() == CHAINS {
                    break;
                }
            }
        }
        let mut samples: Vec<[f64; 6]> = Vec::with_capacity(CHAINS * KEEP);
        for start in starts {
            self.chain(start, &y, &mut row, &mut rng, &mut samples);
        }
        tracing::debug!(samples = samples.len(), "posterior sample");
        let raw = posterior_summary(&samples);
        let mut out = raw;
        for (d, o) in out.iter_mut().enumerate() {
            let c = self.s.interval_scale[d];
            let lo = o.level - c * (raw[d].level - raw[d].low + INTERVAL_FLOOR);
            let hi = o.level + c * (raw[d].high - raw[d].level + INTERVAL_FLOOR);
            o.low = lo.clamp(0.0, 1.0);
            o.high = hi.clamp(0.0, 1.0);
        }
        Ok(out)
    }

    /// Split-conformal calibration of the intervals on held-out `(truth, precursors)` cases: for each fault the
    /// score `|truth - median| / (half-width + floor)` (half-width on the side of the truth), and the scale is its
    /// [`COVERAGE`] quantile. Returns the calibrated estimator.
    pub fn calibrate(self, cases: &[([f64; 6], Precursors)]) -> Result<Self, EstimationError> {
        if cases.len() < 20 {
            return Err(EstimationError::OutOfRange {
                field: "calibration cases".into(),
                value: cases.len() as f64,
                reason: "at least 20".into(),
            });
        }
        let mut me = self;
        me.s.interval_scale = [1.0; 6];
        // Raw posterior intervals (scale 1, floor included) of every case.
        let raws: Vec<[LevelEstimate; 6]> =
            cases.par_iter().map(|(_, p)| me.estimate(p)).collect::<Result<_, EstimationError>>()?;
        let mut scale = [1.0; 6];
        for (d, sc) in scale.iter_mut().enumerate() {
            let mut scores: Vec<f64> = cases
                .iter()
                .zip(&raws)
                .map(|((truth, _), e)| {
                    let e = e[d];
                    let half = if truth[d] >= e.level { e.high - e.level } else { e.level - e.low };
                    (truth[d] - e.level).abs() / half.max(1e-6)
                })
                .collect();
            scores.sort_by(|a, b| a.total_cmp(b));
            let n = scores.len();
            // Finite-sample conformal quantile: the ceil((n+1)*coverage)-th smallest score.
            let idx = (((n + 1) as f64 * COVERAGE).ceil() as usize).clamp(1, n) - 1;
            *sc = scores[idx].max(1.0);
        }
        me.s.interval_scale = scale;
        let calibrated: Vec<[LevelEstimate; 6]> =
            cases.par_iter().map(|(_, p)| me.estimate(p)).collect::<Result<_, EstimationError>>()?;
        for d in 0..6 {
            let mut w: Vec<f64> = calibrated.iter().map(|e| e[d].high - e[d].low).collect();
            w.sort_by(|a, b| a.total_cmp(b));
            me.s.median_width[d] = w[w.len() / 2];
        }
        Ok(me)
    }
}

/// Median and 2.5-97.5 % quantiles of posterior samples, per fault.
fn posterior_summary(samples: &[[f64; 6]]) -> [LevelEstimate; 6] {
    let mut out = [LevelEstimate { level: 0.0, low: 0.0, high: 1.0 }; 6];
    for (d, o) in out.iter_mut().enumerate() {
        let mut v: Vec<f64> = samples.iter().map(|l| l[d]).collect();
        v.sort_by(|a, b| a.total_cmp(b));
        let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        *o = LevelEstimate { level: q(0.5), low: q(0.025), high: q(0.975) };
    }
    out
}

impl Estimator {
    /// One adaptive Metropolis chain on the box [0,1]^6 (reflecting proposals keep the proposal symmetric):
    /// per-dimension step sizes follow the chain's own spread during burn-in, then stay fixed.
    fn chain(&self, start: [f64; 6], y: &DVector<f64>, row: &mut [f64], rng: &mut impl Rng, out: &mut Vec<[f64; 6]>) {
        let mut x = start;
        let mut ll = self.log_lik(&x, y, row);
        let mut sd = [0.05; 6];
        let mut scale = 1.0;
        let mut accepted = 0usize;
        let mut history: Vec<[f64; 6]> = Vec::with_capacity(BURN_IN);
        for it in 0..BURN_IN + KEEP * THIN {
            let mut prop = x;
            for d in 0..6 {
                let z: f64 = StandardNormal.sample(rng);
                let mut v = x[d] + scale * sd[d] * z;
                // Reflect into [0, 1].
                for _ in 0..4 {
                    if v < 0.0 {
                        v = -v;
                    } else if v > 1.0 {
                        v = 2.0 - v;
                    } else {
                        break;
                    }
                }
                prop[d] = v.clamp(0.0, 1.0);
            }
            let llp = self.log_lik(&prop, y, row);
            if (rng.gen::<f64>()).ln() < llp - ll {
                x = prop;
                ll = llp;
                accepted += 1;
            }
            if it < BURN_IN {
                history.push(x);
                if (it + 1) % 100 == 0 {
                    let rate = accepted as f64 / 100.0;
                    accepted = 0;
                    scale *= (rate - 0.25).exp();
                    if it + 1 >= 300 {
                        let h = &history[history.len() / 2..];
                        for (d, s) in sd.iter_mut().enumerate() {
                            let m = h.iter().map(|p| p[d]).sum::<f64>() / h.len() as f64;
                            let v = h.iter().map(|p| (p[d] - m).powi(2)).sum::<f64>() / h.len() as f64;
                            *s = (2.4 / 6f64.sqrt() * v.sqrt()).clamp(0.003, 0.5);
                        }
                    }
                }
            } else if (it - BURN_IN) % THIN == 0 {
                out.push(x);
            }
        }
    }
}

/// Posterior sampling budget: chains, burn-in and kept samples per chain, thinning.
const CHAINS: usize = 3;
const BURN_IN: usize = 1200;
const KEEP: usize = 800;
const THIN: usize = 2;
