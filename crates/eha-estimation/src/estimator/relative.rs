//! The baseline-relative model (module docs, point 3): the change of the precursors from the unit's own healthy
//! baseline as a function of the levels and of how that unit's build differs from the fleet's.
//!
//! Most of a healthy unit's scatter is its build, which a population model can only treat as noise; modelling the
//! change from the unit's baseline takes that scatter out of the likelihood, so small faults show earlier. Here are
//! the model's serialised form ([`RelativeModel`]), its fit, and the matrices the estimator prepares from it.

use super::noise::{NoiseModel, PreparedNoise};
use super::surrogate::{design_row, monomials, ridge, term_positions};
use super::training::TrainingSet;
use super::PlaneCorrection;
#[cfg(doc)]
use super::{Estimator, Surrogate};
use crate::error::EstimationError;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Largest number of baseline components of the relative model: enough to keep every component that carries the
/// build (at least 1e-3 of the largest variance) on the default training set. A fault's effect scales with parts of
/// the unit's build that the leading components do not all carry, so dropping components leaves a unit-dependent
/// error in the estimates; the training budget (four cases per coefficient, [`RelativeModel`]'s fit) caps the count
/// on smaller training sets. The comparison of component counts behind this choice is in
/// docs/validation/identification.md.
pub const MAX_COMPONENTS: usize = 24;

/// Degree of the monomials multiplied by the baseline components (at most the surrogate's own degree): quadratic.
/// A cubic interaction fits the changes a little better but does not improve the growing faults' estimates or the
/// remaining-life accuracy, for many more columns and a larger training set; see docs/validation/identification.md.
pub const INTERACTION_DEGREE: u32 = 2;

/// The model of the change of the precursors from the unit's healthy baseline (module docs, point 3).
///
/// All in the surrogate's scaled units. Terms of the design: the surrogate's monomials of the levels, then
/// for each of `interaction_terms` (monomials of the levels) its product with each baseline component
/// `z_1..z_K` (term-major).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelativeModel {
    /// Number of baseline components `K`.
    pub components: usize,
    /// Mean scaled baseline over the training units, length `k`.
    pub mean: Vec<f64>,
    /// Whitened principal directions of the baselines, row-major `K x k`: `z = basis (y_base - mean)`.
    pub basis: Vec<f64>,
    /// Monomials multiplied by the baseline components.
    pub interaction_terms: Vec<[u8; 6]>,
    /// Coefficients, `[precursor][term]`.
    pub coef: Vec<Vec<f64>>,
    /// Residual covariance of the scaled changes, row-major `k x k`, pooled over the training set.
    pub residual_cov: Vec<f64>,
    /// As [`Surrogate::noise`], for the changes.
    pub noise: NoiseModel,
    /// Coefficient of determination of each precursor's change.
    pub r2: Vec<f64>,
    /// As [`Surrogate::interval_scale`], for estimates relative to a baseline.
    pub interval_scale: [f64; 6],
    /// As [`Surrogate::median_width`], for estimates relative to a baseline.
    pub median_width: [f64; 6],
    /// As [`Surrogate::healthy_high`], for estimates relative to a baseline: the highest upper bound over healthy
    /// units' checks estimated against their own baselines (1 until calibrated with healthy checks).
    pub healthy_high: [f64; 6],
    /// The warp of jack friction's level in the jack-friction / corner-rounding plane ([`Estimator::correct_plane`]);
    /// None until measured.
    #[serde(default)]
    pub plane: Option<PlaneCorrection>,
}

impl RelativeModel {
    /// Fits the change from the baseline on `set` (see the module docs), with the surrogate's `terms` and `scale`.
    /// `None` when the training set is too small for even one baseline component.
    pub(super) fn fit(
        set: &TrainingSet,
        terms: &[[u8; 6]],
        scale: &[f64],
        max_components: usize,
        degree: u32,
    ) -> Result<Option<Self>, EstimationError> {
        let (n, k, t) = (set.levels.len(), set.names.len(), terms.len());
        // Interaction terms must be terms of the surrogate (the estimator folds them into its columns): a surrogate
        // of degree 1 gets linear ones.
        let inter = monomials(INTERACTION_DEGREE.min(degree));
        // At least four cases per coefficient: the interactions must not overfit a small training set.
        let budget = (n / 4).saturating_sub(t) / inter.len();
        let kmax = budget.min(max_components).min(k);
        if kmax == 0 || set.baselines.len() != n {
            return Ok(None);
        }
        let base = DMatrix::<f64>::from_fn(n, k, |i, j| set.baselines[i][j] / scale[j]);
        let mean: Vec<f64> = (0..k).map(|j| base.column(j).mean()).collect();
        let centred = DMatrix::<f64>::from_fn(n, k, |i, j| base[(i, j)] - mean[j]);
        let cov = centred.transpose() * &centred / (n as f64 - 1.0);
        let eig = nalgebra::SymmetricEigen::new(cov);
        let mut order: Vec<usize> = (0..k).collect();
        order.sort_by(|a, b| eig.eigenvalues[*b].total_cmp(&eig.eigenvalues[*a]));
        let top = eig.eigenvalues[order[0]].max(1e-300);
        // Components that carry the unit's build, not round-off: at least 1e-3 of the largest variance.
        let chosen: Vec<usize> = order.into_iter().take(kmax).filter(|c| eig.eigenvalues[*c] >= 1e-3 * top).collect();
        let kc = chosen.len();
        let mut basis = vec![0.0; kc * k];
        for (r, c) in chosen.iter().enumerate() {
            let s = eig.eigenvalues[*c].sqrt();
            for j in 0..k {
                basis[r * k + j] = eig.eigenvectors[(j, *c)] / s;
            }
        }
        let width = t + inter.len() * kc;
        let mut x = DMatrix::<f64>::zeros(n, width);
        let mut row = vec![0.0; t];
        let mut irow = vec![0.0; inter.len()];
        for (i, l) in set.levels.iter().enumerate() {
            design_row(terms, l, &mut row);
            design_row(&inter, l, &mut irow);
            let z: Vec<f64> =
                (0..kc).map(|r| (0..k).map(|j| basis[r * k + j] * (base[(i, j)] - mean[j])).sum()).collect();
            for (c, v) in row.iter().enumerate() {
                x[(i, c)] = *v;
            }
            for (m, v) in irow.iter().enumerate() {
                for (r, zr) in z.iter().enumerate() {
                    x[(i, t + m * kc + r)] = v * zr;
                }
            }
        }
        let y = DMatrix::<f64>::from_fn(n, k, |i, j| set.values[i][j] / scale[j] - base[(i, j)]);
        let (b, cov, r2) = ridge(&x, &y)?;
        let noise = NoiseModel::fit(&set.levels, &(&y - &x * &b), (n - width) as f64, degree)?;
        Ok(Some(RelativeModel {
            components: kc,
            mean,
            basis,
            interaction_terms: inter,
            coef: (0..k).map(|j| b.column(j).iter().cloned().collect()).collect(),
            residual_cov: cov.iter().cloned().collect(),
            noise,
            r2,
            interval_scale: [1.0; 6],
            median_width: [1.0; 6],
            healthy_high: [1.0; 6],
            plane: None,
        }))
    }
}

/// The relative model's matrices.
pub(super) struct PreparedRelative {
    /// The changes' noise model, prepared.
    pub(super) noise: PreparedNoise,
    coef: DMatrix<f64>,
    basis: DMatrix<f64>,
    mean: DVector<f64>,
    /// Column of the surrogate's terms that each interaction term is.
    position: Vec<usize>,
}

impl PreparedRelative {
    /// Checks `r` against the surrogate's `terms` and `k` precursors and prepares its matrices.
    pub(super) fn new(r: &RelativeModel, terms: &[[u8; 6]], k: usize) -> Result<Self, EstimationError> {
        let t = terms.len();
        let kc = r.components;
        let width = t + r.interaction_terms.len() * kc;
        if r.residual_cov.len() != k * k
            || r.coef.len() != k
            || r.coef.iter().any(|c| c.len() != width)
            || r.mean.len() != k
            || r.basis.len() != kc * k
        {
            return Err(EstimationError::Incompatible {
                what: "surrogate",
                reason: "inconsistent dimensions of the relative model".into(),
            });
        }
        if let Some(p) = &r.plane {
            p.check()?;
        }
        let position =
            term_positions(&r.interaction_terms, terms, "an interaction term is not a term of the surrogate")?;
        Ok(PreparedRelative {
            noise: PreparedNoise::new(&r.noise, terms, k)?,
            coef: DMatrix::from_fn(k, width, |j, c| r.coef[j][c]),
            basis: DMatrix::from_row_slice(kc, k, &r.basis),
            mean: DVector::from_column_slice(&r.mean),
            position,
        })
    }

    /// The coefficients of the change's mean for the unit of scaled baseline `yb`: the `t` surrogate terms' columns,
    /// each interaction term's products with the unit's `kc` baseline components folded into its column.
    pub(super) fn unit_coef(&self, yb: &DVector<f64>, t: usize, kc: usize) -> DMatrix<f64> {
        let z = &self.basis * (yb - &self.mean);
        let mut coef = self.coef.columns(0, t).into_owned();
        for (m, pos) in self.position.iter().enumerate() {
            for r in 0..kc {
                let col = self.coef.column(t + m * kc + r) * z[r];
                let mut target = coef.column_mut(*pos);
                target += col;
            }
        }
        coef
    }
}
