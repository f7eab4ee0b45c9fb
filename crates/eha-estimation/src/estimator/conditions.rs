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
//! with `terms` the monomials up to a degree ([`ConditionSpec`]) in the levels and `basis` piecewise linear in the
//! oil temperature (hat functions at the spec's knots: the viscosity's effects are far from linear in it), the
//! supply and the supply times the temperature. The correction is in the surrogate's own terms, so an estimate at
//! conditions `c` is the same posterior with the coefficients `coef + sum_j b_j(c) C_j`: no cost per step.
//! What the correction misses widens the noise model: each precursor's log spread is shifted by a polynomial in the
//! same basis (never below its spread at the reference conditions), and how high a healthy unit's intervals reach is
//! measured per band of temperature, for the alerts.
//!
//! Against a unit's own baseline the conditions are not corrected: the relative model's noise is far below the
//! fleet's, under what a correction fitted through the fleet's scatter, or fitted on pairs at other conditions, can
//! reach (both were measured, docs/validation/conditions.md). So an estimate is relative to the baseline only for a
//! check at the baseline's conditions ([`SAME_TEMPERATURE_K`], [`SAME_SUPPLY`]); any other is against the
//! population, corrected.

use super::noise::PreparedNoise;
use super::surrogate::{design_row, monomials, ridge, term_positions};
use crate::error::EstimationError;
use eha_model::conditions::Fluid;
use eha_model::{Conditions, Envelope, Operating};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Highest total degree in the levels of the conditions' correction of the mean, by default.
pub const CONDITION_DEGREE: u32 = 2;
/// Spacing of the temperature knots of the conditions' basis, by default, K.
pub const KNOT_SPACING_K: f64 = 20.0;
/// Cases of the conditions' model in the shipped plan.
pub const DEFAULT_CONDITION_CASES: usize = 4000;
/// Largest difference of oil temperature between a check and its baseline for an estimate relative to it, K.
pub const SAME_TEMPERATURE_K: f64 = 10.0;
/// Largest difference of supply (a fraction of the nominal) between a check and its baseline for the same.
pub const SAME_SUPPLY: f64 = 0.05;

/// Whether a check at `c` may be estimated relative to a baseline measured at `cb` (None: at the reference).
pub fn same_conditions(c: &Conditions, cb: &Conditions) -> bool {
    (c.oil_temperature_c - cb.oil_temperature_c).abs() <= SAME_TEMPERATURE_K
        && (c.supply_ratio - cb.supply_ratio).abs() <= SAME_SUPPLY
}

/// The shape of a conditions' model: the levels' degree of its mean correction and its temperature knots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConditionSpec {
    /// Highest total degree in the levels.
    pub degree: u32,
    /// Knots of the piecewise linear temperature basis, °C, increasing.
    pub knots_c: Vec<f64>,
}

impl ConditionSpec {
    /// The default over `envelope`: degree [`CONDITION_DEGREE`], a knot every [`KNOT_SPACING_K`] from the coldest
    /// temperature, and one at the hottest.
    pub fn over(envelope: &Envelope) -> Self {
        let (lo, hi) = (envelope.oil_temperature_min_c, envelope.oil_temperature_max_c);
        let mut knots: Vec<f64> = (0..).map(|i| lo + KNOT_SPACING_K * i as f64).take_while(|t| *t < hi).collect();
        knots.push(hi);
        ConditionSpec { degree: CONDITION_DEGREE, knots_c: knots }
    }

    /// Functions of the basis: a hat per knot but the one nearest the reference, the supply, the supply times the
    /// temperature.
    pub fn basis_len(&self) -> usize {
        self.knots_c.len() - 1 + 2
    }
}

/// The hat functions' weights at `t` (piecewise linear interpolation between the knots, constant past the ends).
fn hats(knots: &[f64], t: f64) -> Vec<f64> {
    let mut w = vec![0.0; knots.len()];
    let n = knots.len();
    if t <= knots[0] {
        w[0] = 1.0;
    } else if t >= knots[n - 1] {
        w[n - 1] = 1.0;
    } else {
        let i = knots.windows(2).position(|k| t < k[1]).unwrap_or(n - 2);
        let f = (t - knots[i]) / (knots[i + 1] - knots[i]);
        w[i] = 1.0 - f;
        w[i + 1] = f;
    }
    w
}

/// What the conditions add to the surrogate (module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConditionModel {
    /// The fluid the viscosity is computed with.
    pub fluid: Fluid,
    /// The envelope the model was fitted over.
    pub envelope: Envelope,
    /// Its shape.
    pub spec: ConditionSpec,
    /// Level terms of the mean's correction (monomials up to the spec's degree).
    pub terms: Vec<[u8; 6]>,
    /// The mean's correction, `[precursor][basis function * terms + term]`, in scaled units.
    pub mean: Vec<Vec<f64>>,
    /// Shift of each precursor's log spread against the population: `[precursor][1 + basis]` (constant, basis).
    pub log_sd: Vec<Vec<f64>>,
    /// Cases it was fitted on.
    pub cases: usize,
    /// How high healthy units' intervals reach against the population, per band between two knots (checked at
    /// conditions inside it), per fault: the checks are less precise in cold oil, and a healthy unit's upper bound
    /// higher ([`super::Estimator::healthy_reach_at`]). Empty until measured.
    pub healthy_high: Vec<[f64; 6]>,
}

impl ConditionModel {
    /// The reference conditions: the fluid's reference temperature, the nominal supply.
    pub fn reference(&self) -> Conditions {
        Conditions { oil_temperature_c: self.fluid.reference_temperature_c, supply_ratio: 1.0 }
    }

    /// The conditions' basis at `c`, relative to the reference (zero there).
    pub fn basis(&self, c: &Conditions) -> Vec<f64> {
        let knots = &self.spec.knots_c;
        let r = self.reference();
        let skip = (0..knots.len())
            .min_by(|a, b| (knots[*a] - r.oil_temperature_c).abs().total_cmp(&(knots[*b] - r.oil_temperature_c).abs()))
            .unwrap_or(0);
        let (h, h0) = (hats(knots, c.oil_temperature_c), hats(knots, r.oil_temperature_c));
        let mut b: Vec<f64> = (0..knots.len()).filter(|k| *k != skip).map(|k| h[k] - h0[k]).collect();
        let s = (c.supply_ratio - 1.0) / 0.1;
        b.push(s);
        b.push(s * (c.oil_temperature_c - r.oil_temperature_c) / 50.0);
        b
    }

    /// Fits the model on cases at measured conditions `at`: `levels`, the scaled precursors' residuals from the
    /// surrogate's mean `resid` (`n x k`), the population noise model's log spread at each case's levels
    /// `base_log_sd` (`n x k`).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn fit(
        operating: &Operating,
        spec: &ConditionSpec,
        levels: &[[f64; 6]],
        at: &[Conditions],
        resid: &DMatrix<f64>,
        base_log_sd: &DMatrix<f64>,
    ) -> Result<Self, EstimationError> {
        let (n, k) = (resid.nrows(), resid.ncols());
        let nb = spec.basis_len();
        if spec.knots_c.len() < 2
            || spec.knots_c.windows(2).any(|w| w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater))
        {
            return Err(EstimationError::OutOfRange {
                field: "condition knots".into(),
                value: spec.knots_c.len() as f64,
                reason: "at least two, increasing".into(),
            });
        }
        let mut m = ConditionModel {
            fluid: operating.fluid.clone(),
            envelope: operating.envelope,
            spec: spec.clone(),
            terms: monomials(spec.degree),
            mean: Vec::new(),
            log_sd: Vec::new(),
            cases: n,
            healthy_high: Vec::new(),
        };
        let q = m.terms.len();
        if n < 4 * nb * q {
            return Err(EstimationError::OutOfRange {
                field: "condition cases".into(),
                value: n as f64,
                reason: format!("at least {}", 4 * nb * q),
            });
        }
        let mut x = DMatrix::<f64>::zeros(n, nb * q);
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
        let mut z = DMatrix::<f64>::zeros(n, 1 + nb);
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

    /// The band between two knots that `c`'s temperature is in (the first or the last outside them).
    pub fn band(&self, c: &Conditions) -> usize {
        let k = &self.spec.knots_c;
        k.windows(2).position(|w| c.oil_temperature_c < w[1]).unwrap_or(k.len() - 2)
    }

    /// Checks the model's shapes against a surrogate of `k` precursors.
    pub(super) fn check(&self, k: usize) -> Result<(), EstimationError> {
        let q = self.terms.len();
        let nb = self.spec.basis_len();
        let ok = self.spec.knots_c.len() >= 2
            && self.spec.knots_c.windows(2).all(|w| w[1] > w[0])
            && self.mean.len() == k
            && self.mean.iter().all(|c| c.len() == nb * q)
            && self.log_sd.len() == k
            && self.log_sd.iter().all(|c| c.len() == 1 + nb)
            && (self.healthy_high.is_empty() || self.healthy_high.len() == self.spec.knots_c.len() - 1);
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
}

impl PreparedConditions {
    pub(super) fn new(model: &ConditionModel, terms: &[[u8; 6]], k: usize) -> Result<Self, EstimationError> {
        model.check(k)?;
        let position = term_positions(&model.terms, terms, "a term of the conditions' model is not a surrogate's")?;
        Ok(PreparedConditions { model: model.clone(), position })
    }

    /// The model.
    pub(super) fn model(&self) -> &ConditionModel {
        &self.model
    }

    /// Adds the mean's correction at `c` to `coef` (`k x t`, the surrogate's terms).
    pub(super) fn add_mean(&self, c: &Conditions, coef: &mut DMatrix<f64>) {
        let (b, q) = (self.model.basis(c), self.model.terms.len());
        for (j, row) in self.model.mean.iter().enumerate() {
            for (f, bf) in b.iter().enumerate() {
                for (t, pos) in self.position.iter().enumerate() {
                    coef[(j, *pos)] += bf * row[f * q + t];
                }
            }
        }
    }

    /// The population's noise `noise` widened for a check at `c`: each precursor's log spread shifted by the
    /// model's polynomial, never below the reference's.
    pub(super) fn widen(&self, noise: &PreparedNoise, c: &Conditions) -> PreparedNoise {
        let b = self.model.basis(c);
        let shift: Vec<f64> = self
            .model
            .log_sd
            .iter()
            .map(|g| b.iter().zip(&g[1..]).map(|(x, gi)| x * gi).sum::<f64>().max(0.0))
            .collect();
        noise.shifted(&shift)
    }
}

impl super::Estimator {
    /// This estimator with a conditions' model fitted on `cases` (checks across the envelope of `operating`): the
    /// correction of the mean, the widening of the spread by what the correction leaves, then how high the
    /// intervals of the `healthy` units (checked across the envelope) reach, per band.
    pub fn fit_conditions(
        self,
        operating: &Operating,
        cases: &[super::ConditionCase],
        healthy: &[super::ConditionCase],
    ) -> Result<Self, EstimationError> {
        let spec = ConditionSpec::over(&operating.envelope);
        self.fit_conditions_with(operating, &spec, cases, healthy)
    }

    /// [`Estimator::fit_conditions`] with the model's shape `spec` (to compare shapes on the same cases).
    pub fn fit_conditions_with(
        self,
        operating: &Operating,
        spec: &ConditionSpec,
        cases: &[super::ConditionCase],
        healthy: &[super::ConditionCase],
    ) -> Result<Self, EstimationError> {
        let (k, t) = (self.s.precursors.len(), self.s.terms.len());
        let n = cases.len();
        let mut resid = DMatrix::<f64>::zeros(n, k);
        let mut base = DMatrix::<f64>::zeros(n, k);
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
        }
        let levels: Vec<[f64; 6]> = cases.iter().map(|c| c.case.levels).collect();
        let at: Vec<Conditions> = cases.iter().map(|c| c.at).collect();
        let model = ConditionModel::fit(operating, spec, &levels, &at, &resid, &base)?;
        let mut s = self.s;
        s.conditions = Some(model);
        let est = super::Estimator::new(s)?;
        est.measure_healthy_reach(healthy)
    }

    /// This estimator with its conditions' model's healthy reach measured on `healthy` (healthy units checked
    /// across the envelope): the highest upper bound against the population per band and fault, never below the
    /// reach at the reference conditions.
    fn measure_healthy_reach(self, healthy: &[super::ConditionCase]) -> Result<Self, EstimationError> {
        use rayon::prelude::*;
        let Some(model) = self.s.conditions.as_ref() else { return Ok(self) };
        if healthy.is_empty() {
            return Ok(self);
        }
        let highs: Vec<(usize, [f64; 6])> = healthy
            .par_iter()
            .map(|c| {
                let at = super::At { check: c.at, baseline: None };
                let (p, _) = self.estimate_at(&c.case.precursors, None, Some(&at))?;
                Ok((model.band(&c.at), std::array::from_fn(|d| p[d].high)))
            })
            .collect::<Result<_, EstimationError>>()?;
        let base: [f64; 6] =
            std::array::from_fn(|d| self.healthy_reach(eha_model::Fault::ALL[d], super::Reference::Population));
        let mut reach = vec![base; model.spec.knots_c.len() - 1];
        for (b, h) in &highs {
            for d in 0..6 {
                reach[*b][d] = reach[*b][d].max(h[d]);
            }
        }
        let mut s = self.s;
        if let Some(m) = s.conditions.as_mut() {
            m.healthy_high = reach;
        }
        super::Estimator::new(s)
    }
}
