//! Beyond the paper: the check's operating conditions as covariates of the estimator.
//!
//! Cold oil stiffens the valve's null and thickens the seals' friction, hot oil softens the null as clearance wear
//! does; the monitoring model runs at the measured conditions and takes out what it models (damping, leakage, the
//! flow gains), but not the faults' interplay with the conditions nor what it leaves out (the dry friction). So the
//! surrogate's mean at reference conditions is corrected by a model of what the conditions add, fitted on units
//! checked across the envelope:
//!
//! `y(levels, c) = surrogate(levels) + sum_j b_j(c) C_j terms(levels)`, `b(c) = basis(c) - basis(reference)`,
//!
//! with `terms` the monomials up to [`CONDITION_DEGREE`] in the levels and `basis` the powers up to
//! [`TEMPERATURE_POWERS`] of the oil's viscosity (its log ratio to the reference, scaled to [-1, 1] over the
//! envelope), the supply and their product. The correction is in the surrogate's own terms, so an estimate at
//! conditions `c` is the same posterior with the coefficients `coef + sum_j b_j(c) C_j`: no cost per step.
//! What the correction misses widens the noise model: each precursor's log spread is shifted by a polynomial in the
//! same basis (never below its spread at the reference conditions), one for the population and one for estimates
//! relative to a baseline taken at other conditions. A baseline's precursors are brought to the reference
//! conditions (its zero-level correction taken out) before the relative model reads the unit's build from them.

use super::noise::PreparedNoise;
use super::surrogate::{design_row, monomials, ridge, term_positions};
use crate::error::EstimationError;
use eha_model::conditions::Fluid;
use eha_model::{Conditions, Envelope, Operating};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Highest total degree in the levels of the conditions' correction of the mean.
pub const CONDITION_DEGREE: u32 = 2;
/// Powers of the scaled log viscosity in the conditions' basis.
pub const TEMPERATURE_POWERS: usize = 4;
/// Functions of the conditions' basis: the viscosity's powers, the supply, the supply times the viscosity.
pub const BASIS: usize = TEMPERATURE_POWERS + 2;
/// Cases of the conditions' model in the shipped plan.
pub const DEFAULT_CONDITION_CASES: usize = 4000;

/// What the conditions add to the surrogate (module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConditionModel {
    /// The fluid the viscosity is computed with.
    pub fluid: Fluid,
    /// The envelope the model was fitted over.
    pub envelope: Envelope,
    /// Log viscosity ratio at the envelope's centre and its half span, for the scaling to [-1, 1].
    pub log_viscosity: [f64; 2],
    /// Level terms of the mean's correction (monomials up to [`CONDITION_DEGREE`]).
    pub terms: Vec<[u8; 6]>,
    /// The mean's correction, `[precursor][basis function * terms + term]`, in scaled units.
    pub mean: Vec<Vec<f64>>,
    /// Shift of each precursor's log spread against the population: `[precursor][1 + BASIS]` (constant, basis).
    pub log_sd: Vec<Vec<f64>>,
    /// The same relative to a baseline: `[precursor][1 + 2 BASIS]` (constant, the check's basis, the baseline's).
    pub relative_log_sd: Vec<Vec<f64>>,
    /// Cases it was fitted on.
    pub cases: usize,
}

impl ConditionModel {
    /// The reference conditions: the fluid's reference temperature, the nominal supply.
    pub fn reference(&self) -> Conditions {
        Conditions { oil_temperature_c: self.fluid.reference_temperature_c, supply_ratio: 1.0 }
    }

    /// The conditions' basis at `c`, relative to the reference (zero there).
    pub fn basis(&self, c: &Conditions) -> [f64; BASIS] {
        let raw = |c: &Conditions| {
            let th = self.fluid.viscosity_ratio(c.oil_temperature_c).ln();
            let u = (th - self.log_viscosity[0]) / self.log_viscosity[1];
            let s = (c.supply_ratio - 1.0) / 0.1;
            let mut b = [0.0; BASIS];
            let mut p = 1.0;
            for v in b.iter_mut().take(TEMPERATURE_POWERS) {
                p *= u;
                *v = p;
            }
            b[TEMPERATURE_POWERS] = s;
            b[TEMPERATURE_POWERS + 1] = s * u;
            b
        };
        let (x, r) = (raw(c), raw(&self.reference()));
        std::array::from_fn(|j| x[j] - r[j])
    }

    /// Fits the model on cases at measured conditions `at`: `levels`, the scaled precursors' residuals from the
    /// surrogate's mean `resid` (`n x k`), the population noise model's log spread at each case's levels
    /// `base_log_sd` (`n x k`); and the same for the relative model, `rel` = (the baselines' conditions, residuals of
    /// the change from the baseline after the mean's correction of both, the relative noise's log spread).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn fit(
        operating: &Operating,
        levels: &[[f64; 6]],
        at: &[Conditions],
        resid: &DMatrix<f64>,
        base_log_sd: &DMatrix<f64>,
    ) -> Result<Self, EstimationError> {
        let (n, k) = (resid.nrows(), resid.ncols());
        let env = operating.envelope;
        let th = |t: f64| operating.fluid.viscosity_ratio(t).ln();
        let (a, b) = (th(env.oil_temperature_min_c), th(env.oil_temperature_max_c));
        let mut m = ConditionModel {
            fluid: operating.fluid.clone(),
            envelope: env,
            log_viscosity: [0.5 * (a + b), (0.5 * (a - b)).abs().max(1e-9)],
            terms: monomials(CONDITION_DEGREE),
            mean: Vec::new(),
            log_sd: Vec::new(),
            relative_log_sd: vec![vec![0.0; 1 + 2 * BASIS]; k],
            cases: n,
        };
        let q = m.terms.len();
        if n < 4 * BASIS * q {
            return Err(EstimationError::OutOfRange {
                field: "condition cases".into(),
                value: n as f64,
                reason: format!("at least {}", 4 * BASIS * q),
            });
        }
        let mut x = DMatrix::<f64>::zeros(n, BASIS * q);
        let mut row = vec![0.0; q];
        for (i, (l, c)) in levels.iter().zip(at).enumerate() {
            design_row(&m.terms, l, &mut row);
            for (j, bj) in m.basis(c).iter().enumerate() {
                for (t, v) in row.iter().enumerate() {
                    x[(i, j * q + t)] = bj * v;
                }
            }
        }
        let (coef, _, _) = ridge(&x, resid)?;
        m.mean = (0..k).map(|j| coef.column(j).iter().cloned().collect()).collect();
        // The spread: log of the squared standardised residual after the correction, on [1, basis].
        let left = resid - &x * &coef;
        let mut z = DMatrix::<f64>::zeros(n, 1 + BASIS);
        for (i, c) in at.iter().enumerate() {
            z[(i, 0)] = 1.0;
            for (j, bj) in m.basis(c).iter().enumerate() {
                z[(i, 1 + j)] = *bj;
            }
        }
        let target = DMatrix::from_fn(n, k, |i, j| {
            let u = left[(i, j)] / base_log_sd[(i, j)].exp();
            (u * u + 1e-6).ln()
        });
        let (g, _, _) = ridge(&z, &target)?;
        m.log_sd = (0..k).map(|j| g.column(j).iter().map(|v| 0.5 * v).collect()).collect();
        Ok(m)
    }

    /// Fits the relative spread's shift on pairs: the check's and the baseline's conditions, the residuals of the
    /// change from the baseline (both corrected), the relative noise's log spread at the check's levels.
    pub(super) fn fit_relative(
        &mut self,
        at: &[(Conditions, Conditions)],
        resid: &DMatrix<f64>,
        base_log_sd: &DMatrix<f64>,
    ) -> Result<(), EstimationError> {
        let (n, k) = (resid.nrows(), resid.ncols());
        let mut z = DMatrix::<f64>::zeros(n, 1 + 2 * BASIS);
        for (i, (c, cb)) in at.iter().enumerate() {
            z[(i, 0)] = 1.0;
            for (j, (x, xb)) in self.basis(c).iter().zip(self.basis(cb)).enumerate() {
                z[(i, 1 + j)] = *x;
                z[(i, 1 + BASIS + j)] = xb;
            }
        }
        let target = DMatrix::from_fn(n, k, |i, j| {
            let u = resid[(i, j)] / base_log_sd[(i, j)].exp();
            (u * u + 1e-6).ln()
        });
        let (g, _, _) = ridge(&z, &target)?;
        self.relative_log_sd = (0..k).map(|j| g.column(j).iter().map(|v| 0.5 * v).collect()).collect();
        Ok(())
    }

    /// Checks the model's shapes against a surrogate of `k` precursors.
    pub(super) fn check(&self, k: usize) -> Result<(), EstimationError> {
        let q = self.terms.len();
        let ok = self.mean.len() == k
            && self.mean.iter().all(|c| c.len() == BASIS * q)
            && self.log_sd.len() == k
            && self.log_sd.iter().all(|c| c.len() == 1 + BASIS)
            && self.relative_log_sd.len() == k
            && self.relative_log_sd.iter().all(|c| c.len() == 1 + 2 * BASIS)
            && self.log_viscosity.iter().all(|v| v.is_finite())
            && self.log_viscosity[1] > 0.0;
        if ok {
            Ok(())
        } else {
            Err(EstimationError::Incompatible { what: "surrogate", reason: "inconsistent conditions' model".into() })
        }
    }
}

/// A [`ConditionModel`] placed on a surrogate's terms.
#[derive(Debug, Clone)]
pub(super) struct PreparedConditions {
    model: ConditionModel,
    /// The surrogate's column of each of the model's level terms.
    position: Vec<usize>,
    /// The model's index of the constant term.
    constant: usize,
}

impl PreparedConditions {
    pub(super) fn new(model: &ConditionModel, terms: &[[u8; 6]], k: usize) -> Result<Self, EstimationError> {
        model.check(k)?;
        let position = term_positions(&model.terms, terms, "a term of the conditions' model is not a surrogate's")?;
        let constant = model.terms.iter().position(|t| *t == [0; 6]).ok_or(EstimationError::Incompatible {
            what: "surrogate",
            reason: "the conditions' model has no constant term".into(),
        })?;
        Ok(PreparedConditions { model: model.clone(), position, constant })
    }

    /// The model.
    pub(super) fn model(&self) -> &ConditionModel {
        &self.model
    }

    /// Adds the mean's correction at `c` to `coef` (`k x t`, the surrogate's terms).
    pub(super) fn add_mean(&self, c: &Conditions, coef: &mut DMatrix<f64>) {
        let b = self.model.basis(c);
        let q = self.model.terms.len();
        for (j, row) in self.model.mean.iter().enumerate() {
            for (f, bf) in b.iter().enumerate() {
                for (t, pos) in self.position.iter().enumerate() {
                    coef[(j, *pos)] += bf * row[f * q + t];
                }
            }
        }
    }

    /// The mean's correction at `c` of a healthy unit (zero levels), per precursor.
    pub(super) fn healthy_shift(&self, c: &Conditions) -> DVector<f64> {
        let b = self.model.basis(c);
        let q = self.model.terms.len();
        DVector::from_iterator(
            self.model.mean.len(),
            self.model.mean.iter().map(|row| b.iter().enumerate().map(|(f, bf)| bf * row[f * q + self.constant]).sum()),
        )
    }

    /// The noise `noise` widened for a check at `c` (against a baseline at `baseline`, if any): each precursor's
    /// log spread shifted by the model's polynomial, never below the reference's.
    pub(super) fn widen(&self, noise: &PreparedNoise, c: &Conditions, baseline: Option<&Conditions>) -> PreparedNoise {
        let b = self.model.basis(c);
        let shift: Vec<f64> = match baseline {
            None => self
                .model
                .log_sd
                .iter()
                .map(|g| b.iter().zip(&g[1..]).map(|(x, gi)| x * gi).sum::<f64>().max(0.0))
                .collect(),
            Some(cb) => {
                let bb = self.model.basis(cb);
                self.model
                    .relative_log_sd
                    .iter()
                    .map(|g| {
                        let s: f64 = b.iter().zip(&g[1..=BASIS]).map(|(x, gi)| x * gi).sum::<f64>()
                            + bb.iter().zip(&g[1 + BASIS..]).map(|(x, gi)| x * gi).sum::<f64>();
                        s.max(0.0)
                    })
                    .collect()
            }
        };
        noise.shifted(&shift)
    }
}

impl super::Estimator {
    /// This estimator with a conditions' model fitted on `cases` (checks across the envelope of `operating`, each
    /// with its baseline at other conditions): the correction of the mean, then the widening of each reference's
    /// spread by what the correction leaves.
    pub fn fit_conditions(
        self,
        operating: &Operating,
        cases: &[super::ConditionCase],
    ) -> Result<Self, EstimationError> {
        let (k, t) = (self.s.precursors.len(), self.s.terms.len());
        let n = cases.len();
        let mut resid = DMatrix::<f64>::zeros(n, k);
        let mut base = DMatrix::<f64>::zeros(n, k);
        let mut rows = Vec::with_capacity(n);
        let mut row = vec![0.0; t];
        let mut ls = vec![0.0; k];
        for (i, c) in cases.iter().enumerate() {
            let y = self.scaled(&c.case.precursors, "precursors")?;
            design_row(&self.s.terms, &c.case.levels, &mut row);
            let mean = &self.coef * DVector::from_column_slice(&row);
            self.noise.log_sd(&row, &mut ls);
            for j in 0..k {
                resid[(i, j)] = y[j] - mean[j];
                base[(i, j)] = ls[j];
            }
            rows.push(row.clone());
        }
        let levels: Vec<[f64; 6]> = cases.iter().map(|c| c.case.levels).collect();
        let at: Vec<Conditions> = cases.iter().map(|c| c.at).collect();
        let mut model = ConditionModel::fit(operating, &levels, &at, &resid, &base)?;
        if let (Some(rel), Some(rm)) = (&self.relative, &self.s.relative) {
            let prepared = PreparedConditions::new(&model, &self.s.terms, k)?;
            for (i, c) in cases.iter().enumerate() {
                let y = self.scaled(&c.case.precursors, "precursors")?;
                let yb = self.scaled(&c.case.baseline, "baseline precursors")? - prepared.healthy_shift(&c.baseline_at);
                let mut coef = rel.unit_coef(&yb, t, rm.components);
                prepared.add_mean(&c.at, &mut coef);
                let mean = &coef * DVector::from_column_slice(&rows[i]);
                rel.noise.log_sd(&rows[i], &mut ls);
                for j in 0..k {
                    resid[(i, j)] = y[j] - yb[j] - mean[j];
                    base[(i, j)] = ls[j];
                }
            }
            let pairs: Vec<(Conditions, Conditions)> = cases.iter().map(|c| (c.at, c.baseline_at)).collect();
            model.fit_relative(&pairs, &resid, &base)?;
        }
        let mut s = self.s;
        s.conditions = Some(model);
        super::Estimator::new(s)
    }
}
