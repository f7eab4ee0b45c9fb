//! The surrogate (module docs, point 1): the precursors' modelling scale, the design matrix of the six levels
//! (monomials and hinges) and the ridge fit of [`Surrogate`], the estimator's serialised form.
//!
//! The detailed model is far too slow to run inside a posterior sampler; the surrogate is the smooth, cheap stand-in
//! the likelihood evaluates at every step, fitted once on simulated preflights.

use super::conditions::ConditionModel;
use super::noise::NoiseModel;
use super::relative::{RelativeModel, MAX_COMPONENTS};
use super::training::TrainingSet;
use super::LevelBias;
#[cfg(doc)]
use super::{Estimator, IDENTIFIABLE_WIDTH};
use crate::cross_talk::CrossTalkSlope;
use crate::error::EstimationError;
use crate::precursors::Precursors;
use eha_model::Fault;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// Current [`Surrogate::format`].
pub const SURROGATE_FORMAT: u32 = 23;

/// Smooth, bounded scale on which precursor `name` is modelled.
///
/// Amplitude, E(tau) and spool-opening ratios are clipped to a physical range and taken on a log scale; correlations
/// close to 1 and spectral distances are resolved on a log scale.
pub fn transform(name: &str, v: f64) -> f64 {
    if name.starts_with("rho_") {
        ((1.0 - v).max(0.0) + 1e-4).ln()
    } else if name.ends_with("_distance") {
        (v + 1e-3).ln()
    } else if name.starts_with("a_")
        || name.starts_with("e_")
        || name.starts_with("ramp_xs_")
        || name.starts_with("hyst_xs_")
        || name.starts_with("load_xs_")
    {
        // Positive ratios of products of gains: additive on a log scale, which a polynomial follows.
        v.clamp(0.02, 50.0).ln()
    } else if name.starts_with("ramp_") || name.starts_with("hyst_") {
        v.clamp(-10.0, 30.0)
    } else if name.starts_with("lap_") {
        // The corners' underlap over the nominal opening: 0 to ~0.3 over the corner rounding's range, a little
        // negative where heavy clearance and filter clogging meet sticky seals, far off where the spool cannot
        // follow at the reduced supply.
        v.clamp(-0.1, 0.5)
    } else {
        v
    }
}

/// Highest polynomial degree of the surrogate.
pub const MAX_DEGREE: u32 = 4;

/// Exponents of the monomials of total degree <= `degree` in 6 variables.
pub(super) fn monomials(degree: u32) -> Vec<[u8; 6]> {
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
    /// Exponents of each term's levels: a power up to [`MAX_DEGREE`], or above it a hinge (`MAX_DEGREE + 1 + j` is
    /// hinge `j` of [`HINGE_KNOTS`], on a [`hinged`] fault only).
    pub terms: Vec<[u8; 6]>,
    /// Scale of each transformed precursor (its healthy standard deviation): residuals are in these units.
    pub scale: Vec<f64>,
    /// Coefficients, `[precursor][term]`, in scaled units.
    pub coef: Vec<Vec<f64>>,
    /// Residual covariance of the scaled precursors, row-major `k x k`, pooled over the training set.
    pub residual_cov: Vec<f64>,
    /// The likelihood's noise model: the residuals' spread as it depends on the levels.
    pub noise: NoiseModel,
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
    /// Highest upper bound of each fault's interval against the population over the calibration units' healthy
    /// preflights, severity: how high a new unit's interval reaches (1 until calibrated). The highest, not a
    /// percentile: a unit's build, not its noise, sets how high it reaches, so a healthy unit over a percentile
    /// would be over it at every check.
    pub healthy_high: [f64; 6],
    /// The baseline-relative model, when the training set was large enough to fit it.
    pub relative: Option<RelativeModel>,
    /// The estimates' mean error by true level on monitored units ([`Estimator::calibrate_bias`]); None until
    /// measured.
    pub level_bias: Option<LevelBias>,
    /// The estimates' cross-talk on one unit ([`crate::cross_talk`], [`Estimator::calibrate_cross_talk`]); None
    /// until measured, or for a surrogate without a relative model.
    #[serde(default)]
    pub cross_talk: Option<Vec<CrossTalkSlope>>,
    /// What the check's operating conditions add to the mean and the spread ([`ConditionModel`]); None until
    /// fitted: the estimates are then of checks at the reference conditions.
    #[serde(default)]
    pub conditions: Option<ConditionModel>,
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

/// Knots of the hinge basis, severity: spread over the range where the slow ramp pairs' openings stop following the
/// corner rounding (the underlap outgrows the spool opening of the ramp, later for a faster ramp; the place moves
/// with the unit and with the other faults, so one knot would not do).
pub const HINGE_KNOTS: [f64; 5] = [0.2, 0.35, 0.5, 0.65, 0.8];

/// Width of the hinges' rounding, severity.
pub const HINGE_WIDTH: f64 = 0.05;

/// Exponent code of hinge `j` in a term: `HINGE_CODE + j` stands for `h_j(level)`, not a power.
pub(super) const HINGE_CODE: u8 = MAX_DEGREE as u8 + 1;

/// `h_j(x) = w ln(1 + e^{(x - knot_j)/w})`: 0 below the knot, `x - knot_j` above it, rounded over `w`.
pub fn hinge(j: usize, level: f64) -> f64 {
    let z = (level - HINGE_KNOTS[j]) / HINGE_WIDTH;
    HINGE_WIDTH * if z > 30.0 { z } else { z.exp().ln_1p() }
}

/// The faults whose precursors turn at a kink a polynomial cannot follow, so their terms include hinges.
pub fn hinged(d: usize) -> bool {
    d == Fault::CornerRadius.index()
}

/// Fewest training cases [`Surrogate::fit`] takes at polynomial `degree` (two per term of the surrogate, hinges
/// included): 228 at degree 3, 480 at degree 4. A tool can refuse a smaller training set before simulating it.
pub fn min_training_cases(degree: u32) -> usize {
    2 * surrogate_terms(degree).len()
}

/// The surrogate's terms: the monomials of total degree <= `degree`, then for each hinged fault every hinge alone
/// and times each other level (the kink moves with the other faults).
fn surrogate_terms(degree: u32) -> Vec<[u8; 6]> {
    let mut terms = monomials(degree);
    for d in (0..6).filter(|d| hinged(*d)) {
        for j in 0..HINGE_KNOTS.len() {
            let mut t = [0u8; 6];
            t[d] = HINGE_CODE + j as u8;
            terms.push(t);
            for o in (0..6).filter(|o| *o != d) {
                let mut u = t;
                u[o] = 1;
                terms.push(u);
            }
        }
    }
    terms
}

/// The surrogate's design row at levels `l`: each term's monomial (or hinge) of the levels.
///
/// The polynomials take every level as it is. The corner rounding's used to be taken in `sqrt(level)`, to resolve
/// its first tenths; but the detailed model's precursors follow a small rounding with a finite slope (`jack_probe`),
/// and a polynomial in the square root, whose slope is infinite at 0, overshoots there: a little rounding read as
/// markedly less seal friction. Taking the level as it is reads the seals better beside a rounded corner; see
/// docs/validation/identification.md for the comparison.
pub(super) fn design_row(terms: &[[u8; 6]], l: &[f64; 6], row: &mut [f64]) {
    const W: usize = MAX_DEGREE as usize + 1 + HINGE_KNOTS.len();
    let mut pow = [[1.0f64; W]; 6];
    for d in 0..6 {
        let x = l[d];
        for e in 1..=MAX_DEGREE as usize {
            pow[d][e] = pow[d][e - 1] * x;
        }
        // Only the hinged faults' terms use hinges: the others' would cost an exp and a log each for nothing (the
        // design row is computed at every step of the estimator's chains).
        if hinged(d) {
            for j in 0..HINGE_KNOTS.len() {
                pow[d][HINGE_CODE as usize + j] = hinge(j, l[d]);
            }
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
        Self::fit_with_components(set, degree, key, MAX_COMPONENTS)
    }

    /// As [`Surrogate::fit`], with at most `max_components` baseline components in the relative model (the training
    /// budget of four cases per coefficient still applies): to compare component counts on one training set.
    pub fn fit_with_components(
        set: &TrainingSet,
        degree: u32,
        key: String,
        max_components: usize,
    ) -> Result<Self, EstimationError> {
        if !(1..=MAX_DEGREE).contains(&degree) {
            return Err(EstimationError::OutOfRange {
                field: "degree".into(),
                value: degree as f64,
                reason: format!("1..={MAX_DEGREE}"),
            });
        }
        let terms = surrogate_terms(degree);
        let (n, t, k) = (set.levels.len(), terms.len(), set.names.len());
        if n < min_training_cases(degree) {
            return Err(EstimationError::OutOfRange {
                field: "training cases".into(),
                value: n as f64,
                reason: format!("at least {} for degree {degree}", min_training_cases(degree)),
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
        let (b, cov, r2) = ridge(&x, &y)?;
        let noise = NoiseModel::fit(&set.levels, &(&y - &x * &b), (n - t) as f64, degree)?;
        let relative = RelativeModel::fit(set, &terms, &scale, max_components, degree)?;
        Ok(Surrogate {
            format: SURROGATE_FORMAT,
            key,
            precursors: set.names.clone(),
            degree,
            terms,
            scale,
            coef: (0..k).map(|j| b.column(j).iter().cloned().collect()).collect(),
            residual_cov: cov.iter().cloned().collect::<Vec<f64>>(),
            noise,
            r2,
            training_cases: n,
            interval_scale: [1.0; 6],
            median_width: [1.0; 6],
            healthy_high: [1.0; 6],
            relative,
            level_bias: None,
            cross_talk: None,
            conditions: None,
        })
    }
}

/// A least-squares fit: coefficients (`terms x k`), residual covariance (`k x k`) and R^2 per column.
pub(super) type Fit = (DMatrix<f64>, DMatrix<f64>, Vec<f64>);

/// Ridge least squares of `y` on `x`.
pub(super) fn ridge(x: &DMatrix<f64>, y: &DMatrix<f64>) -> Result<Fit, EstimationError> {
    let (n, t) = (x.nrows(), x.ncols());
    let mut xtx = x.transpose() * x;
    for d in 0..t {
        xtx[(d, d)] += 1e-8 * n as f64;
    }
    let chol = xtx
        .cholesky()
        .ok_or(EstimationError::Incompatible { what: "surrogate", reason: "singular normal equations".into() })?;
    let b = chol.solve(&(x.transpose() * y));
    let resid = y - x * &b;
    let dof = (n - t) as f64;
    let cov = resid.transpose() * &resid / dof;
    let r2 = (0..y.ncols())
        .map(|j| {
            let col = y.column(j);
            let m = col.mean();
            let tot: f64 = col.iter().map(|v| (v - m).powi(2)).sum();
            1.0 - resid.column(j).norm_squared() / tot.max(1e-300)
        })
        .collect();
    Ok((b, cov, r2))
}

/// The column of `terms` that each of `sub` is; `missing` is the error's reason when one is not there.
pub(super) fn term_positions(sub: &[[u8; 6]], terms: &[[u8; 6]], missing: &str) -> Result<Vec<usize>, EstimationError> {
    sub.iter()
        .map(|x| terms.iter().position(|t| t == x))
        .collect::<Option<Vec<usize>>>()
        .ok_or_else(|| EstimationError::Incompatible { what: "surrogate", reason: missing.into() })
}
