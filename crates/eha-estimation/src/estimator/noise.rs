//! The likelihood's noise model: how the residuals of a fit (healthy scatter plus surrogate error) spread and
//! correlate as functions of the levels ([`NoiseModel`]), its fit, and its form prepared for the sampler.
//!
//! A precursor that a polynomial follows well where its fault acts and badly elsewhere should weigh in the
//! likelihood where it fits; a spread pooled over the whole box would let its misfit elsewhere pull the estimate.

use super::surrogate::{design_row, monomials, ridge, term_positions};
use crate::error::EstimationError;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// Degree of the polynomial in the levels that the log of each precursor's residual sd follows
/// ([`NoiseModel`]): 2, so that a pair of faults that together spoil a fit (heavy clearance with clogging) gets its
/// own spread, with 28 terms, each resolved by the training set's thousands of residuals. Level-dependent spreads
/// improve both the remaining-life accuracy and the estimates (against the population and against the unit's
/// baseline) over a pooled covariance; see docs/validation/identification.md.
pub const NOISE_DEGREE: u32 = 2;

/// Training cases per coefficient of a precursor's `ln sd` below which the spreads are pooled (one per precursor, as
/// a level-independent residual covariance): `ln e^2` of one residual scatters by about 2.2, so that `ln sd` is
/// resolved to about `1.1 sqrt(terms / n)`, under 0.1 (10 % of the sd) from 121 cases per term: 3388 for degree 2.
pub const NOISE_CASES_PER_TERM: usize = 121;

/// A residual model whose spreads depend on the levels (heteroscedastic): precursor `j`'s residual at levels `l` is
/// `sd_j(l) u_j`, with `ln sd_j(l)` a polynomial of degree [`NOISE_DEGREE`] in the levels and
/// the standardised residuals `u` jointly correlated. A precursor that fits well where its fault acts and badly
/// elsewhere is then weighed where it fits, not by a spread pooled over the whole box. The polynomials sum to a
/// constant over the precursors: the levels move the precursors' weights relative to each other, not the
/// likelihood's overall scale (see `NoiseModel::fit`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NoiseModel {
    /// Monomials of the levels of `ln sd`.
    pub terms: Vec<[u8; 6]>,
    /// Coefficients of `ln sd_j`, `[precursor][term]`, in the surrogate's scaled units.
    pub log_sd: Vec<Vec<f64>>,
    /// Range of each precursor's fitted `ln sd` over the training set: outside it (extrapolation to the box's edge)
    /// the polynomial is clamped.
    pub log_sd_range: Vec<[f64; 2]>,
    /// Covariance of the standardised residuals `u`, row-major `k x k` (unit diagonal up to sampling).
    pub standardised_cov: Vec<f64>,
}

impl NoiseModel {
    /// Fits the model on the residuals `resid` (`n x k`) of a fit at `levels`.
    pub(super) fn fit(
        levels: &[[f64; 6]],
        resid: &DMatrix<f64>,
        dof: f64,
        degree: u32,
    ) -> Result<Self, EstimationError> {
        let n = resid.nrows();
        let mut terms = monomials(degree.min(NOISE_DEGREE));
        if n < NOISE_CASES_PER_TERM * terms.len() {
            // Too few residuals to resolve how the spreads move: one spread per precursor, pooled.
            terms = monomials(0);
        }
        let (k, q) = (resid.ncols(), terms.len());
        let mut v = DMatrix::<f64>::zeros(n, q);
        let mut row = vec![0.0; q];
        for (i, l) in levels.iter().enumerate() {
            design_row(&terms, l, &mut row);
            for (c, x) in row.iter().enumerate() {
                v[(i, c)] = *x;
            }
        }
        // ln e^2 against the levels; a floor keeps an exact zero residual finite.
        let floor: Vec<f64> = (0..k).map(|j| (1e-6 * resid.column(j).norm_squared() / n as f64).max(1e-300)).collect();
        let target = DMatrix::<f64>::from_fn(n, k, |i, j| (resid[(i, j)].powi(2) + floor[j]).ln());
        let (mut h, _, _) = ridge(&v, &target)?;
        // Only the precursors' spreads relative to each other follow the levels; their common part is taken out, so
        // that the scale's determinant does not depend on the levels. A multivariate Student-t barely penalises a
        // scale too small for its residual (the likelihood falls only as `scale^nu` once the residual dominates),
        // so a determinant that shrank toward the healthy corner would draw the posterior there, whatever the data.
        for m in 0..q {
            let common = h.row(m).mean();
            for j in 0..k {
                h[(m, j)] -= common;
            }
        }
        let fitted = &v * &h;
        let mut log_sd = Vec::with_capacity(k);
        let mut log_sd_range = Vec::with_capacity(k);
        let mut u = DMatrix::<f64>::zeros(n, k);
        for j in 0..k {
            // Normalised so that the standardised residuals have unit mean square: with a constant spread the model
            // is the pooled residual variance, as before it depended on the levels.
            let ms = (0..n).map(|i| resid[(i, j)].powi(2) / fitted[(i, j)].exp()).sum::<f64>() / dof;
            let shift = ms.max(1e-300).ln();
            let mut coef: Vec<f64> = h.column(j).iter().map(|c| 0.5 * c).collect();
            coef[0] += 0.5 * shift;
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for i in 0..n {
                let s = 0.5 * (fitted[(i, j)] + shift);
                lo = lo.min(s);
                hi = hi.max(s);
                u[(i, j)] = resid[(i, j)] / s.exp();
            }
            log_sd.push(coef);
            log_sd_range.push([lo, hi]);
        }
        let cov = u.transpose() * &u / dof;
        Ok(NoiseModel { terms, log_sd, log_sd_range, standardised_cov: cov.iter().cloned().collect() })
    }
}

/// The inverse of the Cholesky factor of the `k x k` covariance `cov` (row-major): what whitens residuals.
fn whitening(k: usize, cov: &[f64]) -> Result<DMatrix<f64>, EstimationError> {
    let cov = DMatrix::from_row_slice(k, k, cov);
    let chol = cov.cholesky().ok_or(EstimationError::Incompatible {
        what: "surrogate",
        reason: "residual covariance not positive definite".into(),
    })?;
    chol.l()
        .try_inverse()
        .ok_or(EstimationError::Incompatible { what: "surrogate", reason: "singular residual covariance".into() })
}

/// A [`NoiseModel`] ready for the likelihood.
#[derive(Debug, Clone)]
pub(super) struct PreparedNoise {
    /// Column of the surrogate's terms that each of the noise model's terms is.
    pub(super) position: Vec<usize>,
    /// `ln sd` coefficients, column-major: term `m`'s column is `g[m * k..(m + 1) * k]`.
    pub(super) g: Vec<f64>,
    /// Clamp of each precursor's `ln sd`.
    pub(super) range: Vec<[f64; 2]>,
    /// Inverse Cholesky factor of the standardised residuals' covariance, row-major `k x k`, lower triangular.
    pub(super) whiten: Vec<f64>,
    /// The noise model's index of its constant term (every noise model has one).
    constant: usize,
}

impl PreparedNoise {
    /// Checks `m` against the surrogate's `terms` and `k` precursors and prepares it.
    pub(super) fn new(m: &NoiseModel, terms: &[[u8; 6]], k: usize) -> Result<Self, EstimationError> {
        let q = m.terms.len();
        if m.log_sd.len() != k
            || m.log_sd.iter().any(|c| c.len() != q)
            || m.log_sd_range.len() != k
            || m.standardised_cov.len() != k * k
        {
            return Err(EstimationError::Incompatible {
                what: "surrogate",
                reason: "inconsistent dimensions of the noise model".into(),
            });
        }
        let position = term_positions(&m.terms, terms, "a term of the noise model is not a term of the surrogate")?;
        let mut g = vec![0.0; q * k];
        for (j, c) in m.log_sd.iter().enumerate() {
            for (t, v) in c.iter().enumerate() {
                g[t * k + j] = *v;
            }
        }
        let w = whitening(k, &m.standardised_cov)?;
        let whiten = (0..k * k).map(|i| w[(i / k, i % k)]).collect();
        let constant = m.terms.iter().position(|t| *t == [0; 6]).ok_or(EstimationError::Incompatible {
            what: "surrogate",
            reason: "the noise model has no constant term".into(),
        })?;
        Ok(PreparedNoise { position, g, range: m.log_sd_range.clone(), whiten, constant })
    }

    /// Each precursor's `ln sd` at the levels whose surrogate design row is `row`, into `out`.
    pub(super) fn log_sd(&self, row: &[f64], out: &mut [f64]) {
        let k = out.len();
        out.fill(0.0);
        for (&pos, col) in self.position.iter().zip(self.g.chunks_exact(k)) {
            for (o, gj) in out.iter_mut().zip(col) {
                *o += gj * row[pos];
            }
        }
        for (o, [lo, hi]) in out.iter_mut().zip(&self.range) {
            *o = o.clamp(*lo, *hi);
        }
    }

    /// The same noise with each precursor's `ln sd` shifted by `shift` (its clamp too).
    pub(super) fn shifted(&self, shift: &[f64]) -> PreparedNoise {
        let k = shift.len();
        let mut n = self.clone();
        for (j, d) in shift.iter().enumerate() {
            n.g[self.constant * k + j] += d;
            n.range[j][0] += d;
            n.range[j][1] += d;
        }
        n
    }
}
