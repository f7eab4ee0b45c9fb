//! Beyond the paper: a six-fault estimator that is not told which faults are present.
//!
//! 1. **Surrogate.** Each precursor, transformed to a smooth scale (logs of ratios, `ln(1 - rho)`), is fitted by a
//!    full polynomial in the six levels (degree 1 to 4, chosen by the caller: degree 3 has 84 terms, degree 4 210;
//!    ridge least squares; the `eha` commands default to degree 4), plus *hinges* in the corner rounding
//!    (`w ln(1 + e^{(x − knot)/w})` at five knots, alone and times each other level: 30 terms), whose ramp
//!    precursors follow it linearly and then stop, a kink no polynomial follows, on detailed-model preflights of units
//!    with random faults (each level 0 with probability 0.4, else uniform), healthy-unit variability and sensor
//!    noise. The residuals (healthy scatter plus surrogate error) are the noise model of the likelihood: each
//!    precursor's spread follows the levels (a quadratic in its log, [`NoiseModel`]: a precursor weighs where it fits),
//!    all precursors jointly correlated.
//! 2. **Bayesian inversion.** Uniform prior on [0, 1.1]^6 ([`LEVEL_BOX_HIGH`]: a little past the limit, so that a
//!    fault at its limit is not read low by the box's edge; reports are clipped to [0, 1]), Student-t likelihood
//!    (nu = 4) with that noise model. The posterior is explored by adaptive Metropolis chains started from the best
//!    points of a Halton design. Each level is reported as the posterior median with the 95 % credible interval.
//!    Where the precursors cannot tell two faults apart the posterior is wide along them, and so are the intervals:
//!    the estimator does not guess.
//! 3. **The unit's own reference (beyond the paper).** Most of a healthy unit's precursor scatter is the unit's
//!    build (manufacturing tolerances), not sensor noise: a repeat preflight of the same healthy unit scatters far
//!    less than the population (`cargo run --release -p eha-lab --example baseline_probe`; see
//!    docs/validation/identification.md). When the unit's acceptance preflight (its *baseline*, taken healthy) is
//!    known, a second surrogate models the change of the precursors from that baseline,
//!    `y - y_base = D(levels) + sum_k z_k H_k(levels)`, where `z` are the whitened principal components of the
//!    baseline (how this unit differs from the fleet) and `H_k` quadratic polynomials: the same fault moves a
//!    precursor more or less depending on the unit. Its residual covariance is that of the changes, far tighter at
//!    small levels, so small faults are seen earlier and the unit-specific bias of the population estimate goes away.
//!    Where the seals' friction meets a little rounding of the valve's corners, the model's mean misses a kink along
//!    a moving line and reads the seals low; a grid of simulated units in that plane measures the reading's error,
//!    and the model is evaluated at the level it reads ([`PlaneCorrection`]).
//!
//! The code is split along those concerns:
//!
//! - `surrogate`: the precursors' scale, the design matrix (monomials and hinges) and the fit of [`Surrogate`];
//! - `noise`: the level-dependent residual model of the likelihood ([`NoiseModel`]);
//! - `relative`: the baseline-relative model ([`RelativeModel`]);
//! - `corrections`: the jack-friction / corner-rounding plane correction ([`PlaneCorrection`]) and the mean error by
//!   level ([`LevelBias`]);
//! - `training`: the simulated cases the estimator is trained and calibrated on ([`simulate_cases`] and its kin);
//! - `sampler`: the likelihood and the posterior's Metropolis sampler;
//! - `calibration`: the conformal calibration of the intervals, and the measured tables kept in the surrogate;
//! - [`file`]: the estimator file (format, header, input digests, reference unit) and its check against this build's
//!   inputs, bytes in and out.
//!
//! This module holds what an estimate is ([`LevelEstimate`], [`Reference`]) and the [`Estimator`] that makes one;
//! every public item of the sub-modules but [`file`]'s (its own namespace) is re-exported here, so
//! `eha_estimation::estimator::X` names all of them.

mod calibration;
mod conditions;
mod corrections;
pub mod file;
mod noise;
mod plan;
mod relative;
mod sampler;
mod surrogate;
mod training;

pub use calibration::{COVERAGE, MIN_BIAS_CASES, MIN_CALIBRATION_CASES};
pub use conditions::{
    same_conditions, ConditionModel, ConditionSpec, CONDITION_DEGREE, DEFAULT_CONDITION_CASES, KNOT_SPACING_K,
    SAME_SUPPLY, SAME_TEMPERATURE_K,
};
pub use corrections::{
    correct_by_curve, curve_at, LevelBias, PlaneCorrection, BIAS_BINS, BIAS_MIN_CASES, PLANE_AXES, PLANE_FADE,
    PLANE_FAULTS,
};
pub use noise::{NoiseModel, NOISE_CASES_PER_TERM, NOISE_DEGREE};
pub use plan::{
    train, PlanSeeds, TrainingError, TrainingPlan, TrainingProgress, ABSENT_SHARE, DEFAULT_BIAS_CASES,
    DEFAULT_CALIBRATION, DEFAULT_CROSS_TALK_CASES, DEFAULT_DEGREE, DEFAULT_PLANE_UNITS, DEFAULT_TRAINING,
    HEALTHY_ACROSS_THE_ENVELOPE, SEEDS, SIMULATING,
};
pub use relative::{RelativeModel, INTERACTION_DEGREE, MAX_COMPONENTS};
pub use surrogate::{
    hinge, hinged, min_training_cases, transform, transformed, uses, Surrogate, HINGE_KNOTS, HINGE_WIDTH, MAX_DEGREE,
    SURROGATE_FORMAT,
};
pub use training::{
    check_at_conditions, random_levels, simulate_cases, simulate_condition_cases, simulate_monitored_cases,
    simulate_plane_cases, Case, ConditionCase, MonitoredCase, TrainingSet,
};
pub(crate) use training::{quiescent_levels, Simulation};

use crate::error::EstimationError;
use crate::precursors::Precursors;
use conditions::PreparedConditions;
use eha_model::Conditions;
use eha_model::Fault;
use nalgebra::{DMatrix, DVector};
use noise::PreparedNoise;
use relative::PreparedRelative;
use sampler::{posterior, Likelihood};
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
use surrogate::HINGE_CODE;

/// What an estimate is relative to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reference {
    /// The fleet: the unit is compared with the population of healthy units.
    Population,
    /// The unit's own healthy baseline (its acceptance preflight).
    Baseline,
}

impl Reference {
    /// The public name (`population`, `baseline`).
    pub fn as_str(self) -> &'static str {
        match self {
            Reference::Population => "population",
            Reference::Baseline => "baseline",
        }
    }
}

/// Largest median interval width of a fault the estimator calls identifiable, severity.
pub const IDENTIFIABLE_WIDTH: f64 = 0.4;

/// Floor added to posterior half-widths before the conformal scaling, severity: keeps a minimum interval where the
/// posterior is (over)confident.
pub const INTERVAL_FLOOR: f64 = 0.02;

/// Upper edge of the box the posterior is sampled on, severity: the prior is uniform on `[0, LEVEL_BOX_HIGH]^6`, the
/// surrogate extrapolated a little past the maintenance limit, and the reported median and interval are clipped to
/// [0, 1]. A box that ended at 1 would read a fault at its limit low: where a posterior is as wide as spool or jack
/// friction's near the limit, the median of a posterior cut at 1 sits under a truth just below 1, just where the
/// trend must see the level cross 1 (see docs/validation/identification.md).
pub const LEVEL_BOX_HIGH: f64 = 1.1;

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

/// Where a check and its baseline were measured: the conditions an estimate corrects for.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct At {
    /// The check's measured conditions.
    pub check: Conditions,
    /// The baseline's measured conditions; None: the reference conditions.
    pub baseline: Option<Conditions>,
}

/// The estimator ready to run: surrogate plus the factorised noise models.
pub struct Estimator {
    s: Surrogate,
    noise: PreparedNoise,
    coef: DMatrix<f64>,
    relative: Option<PreparedRelative>,
    conditions: Option<PreparedConditions>,
}

impl Estimator {
    /// Prepares `s` for estimation.
    pub fn new(s: Surrogate) -> Result<Self, EstimationError> {
        let k = s.precursors.len();
        let t = s.terms.len();
        if s.residual_cov.len() != k * k
            || s.coef.len() != k
            || s.scale.len() != k
            || s.coef.iter().any(|c| c.len() != t)
        {
            return Err(EstimationError::Incompatible { what: "surrogate", reason: "inconsistent dimensions".into() });
        }
        // A term's code is a power up to MAX_DEGREE, or a hinge, and hinges only on the hinged faults.
        if let Some(bad) = s.terms.iter().find(|ex| {
            ex.iter()
                .enumerate()
                .any(|(d, &e)| e as usize >= HINGE_CODE as usize + HINGE_KNOTS.len() || (e >= HINGE_CODE && !hinged(d)))
        }) {
            return Err(EstimationError::Incompatible {
                what: "surrogate",
                reason: format!("term {bad:?} is neither a power up to {MAX_DEGREE} nor a hinge of a hinged fault"),
            });
        }
        let noise = PreparedNoise::new(&s.noise, &s.terms, k)?;
        let coef = DMatrix::from_fn(k, t, |j, c| s.coef[j][c]);
        let relative = s.relative.as_ref().map(|r| PreparedRelative::new(r, &s.terms, k)).transpose()?;
        let conditions = s.conditions.as_ref().map(|c| PreparedConditions::new(c, &s.terms, k)).transpose()?;
        Ok(Estimator { s, noise, coef, relative, conditions })
    }

    /// The surrogate in use.
    pub fn surrogate(&self) -> &Surrogate {
        &self.s
    }

    /// Whether the estimates correct for the check's operating conditions (the surrogate has a conditions' model).
    pub fn knows_conditions(&self) -> bool {
        self.conditions.is_some()
    }

    /// The operating envelope the conditions' model was fitted over, when the estimator has one: a check measured
    /// outside it is extrapolated.
    pub fn envelope(&self) -> Option<eha_model::Envelope> {
        self.s.conditions.as_ref().map(|c| c.envelope)
    }

    /// Whether estimates relative to a unit's baseline are available (the surrogate has a relative model).
    pub fn has_relative(&self) -> bool {
        self.relative.is_some()
    }

    /// How high a healthy unit's interval of `fault` reaches when estimated against `reference`, severity:
    /// [`Surrogate::healthy_high`] or [`RelativeModel::healthy_high`] (1 for a reference without a relative model).
    pub fn healthy_reach(&self, fault: Fault, reference: Reference) -> f64 {
        match (reference, &self.s.relative) {
            (Reference::Population, _) => self.s.healthy_high[fault.index()],
            (Reference::Baseline, Some(r)) => r.healthy_high[fault.index()],
            (Reference::Baseline, None) => 1.0,
        }
    }

    /// [`Estimator::healthy_reach`] for a check measured at `at`: with a conditions' model whose reach is measured,
    /// the highest of healthy units checked in the band of the check's temperature.
    pub fn healthy_reach_at(&self, fault: Fault, reference: Reference, at: Option<&At>) -> f64 {
        let base = self.healthy_reach(fault, reference);
        let (Some(m), Some(at)) = (self.s.conditions.as_ref(), at) else { return base };
        // Against a baseline the check is at the baseline's conditions: the reach measured there holds.
        if reference == Reference::Baseline {
            return base;
        }
        m.healthy_high.get(m.band(&at.check)).map_or(base, |h| h[fault.index()].max(base))
    }

    /// Whether the preflight signals resolve `fault` against the population (see [`Surrogate::median_width`]).
    pub fn identifiable(&self, fault: Fault) -> bool {
        self.identifiable_with(fault, Reference::Population)
    }

    /// Whether the preflight signals resolve `fault` when estimating against `reference`.
    pub fn identifiable_with(&self, fault: Fault, reference: Reference) -> bool {
        let w = match (reference, &self.s.relative) {
            (Reference::Baseline, Some(r)) => r.median_width[fault.index()],
            _ => self.s.median_width[fault.index()],
        };
        w <= IDENTIFIABLE_WIDTH
    }

    /// The scaled, transformed precursors of `p` in the surrogate's order, looked up by name (other precursors in
    /// `p` are ignored; a missing one is an error naming it).
    fn scaled(&self, p: &Precursors, what: &'static str) -> Result<DVector<f64>, EstimationError> {
        let mut y = DVector::zeros(self.s.precursors.len());
        for (j, name) in self.s.precursors.iter().enumerate() {
            let v = p.get(name).ok_or_else(|| EstimationError::Incompatible {
                what,
                reason: format!("no precursor {name} (different preflight definition?)"),
            })?;
            let z = transform(name, v);
            if !z.is_finite() {
                return Err(EstimationError::OutOfRange {
                    field: format!("{what}: {name}"),
                    value: v,
                    reason: "non-finite precursor".into(),
                });
            }
            y[j] = z / self.s.scale[j];
        }
        Ok(y)
    }

    /// Estimates the six levels from measured precursors `p` (they must include the surrogate's), against the
    /// population of healthy units.
    pub fn estimate(&self, p: &Precursors) -> Result<[LevelEstimate; 6], EstimationError> {
        Ok(self.estimate_with(p, None)?.0)
    }

    /// Estimates the six levels from `p`, relative to the unit's healthy `baseline` preflight when one is given
    /// and the surrogate has a relative model, else against the population. Returns the reference used.
    pub fn estimate_with(
        &self,
        p: &Precursors,
        baseline: Option<&Precursors>,
    ) -> Result<([LevelEstimate; 6], Reference), EstimationError> {
        self.estimate_at(p, baseline, None)
    }

    /// As [`Estimator::estimate_with`], for a check (and a baseline) measured at the conditions `at` (None: the
    /// reference conditions). An estimator without a conditions' model takes every check as at the reference.
    pub fn estimate_at(
        &self,
        p: &Precursors,
        baseline: Option<&Precursors>,
        at: Option<&At>,
    ) -> Result<([LevelEstimate; 6], Reference), EstimationError> {
        let (lik, reference) = self.likelihood(p, baseline, at)?;
        let interval_scale = match (reference, &self.s.relative) {
            (Reference::Baseline, Some(model)) => &model.interval_scale,
            _ => &self.s.interval_scale,
        };
        Ok((posterior(&lik, interval_scale), reference))
    }

    /// Diagnostics of an estimate: at `levels`, each precursor's residual (measured minus the surrogate's
    /// prediction, against `baseline` as in [`Estimator::estimate_with`]) in standard deviations of its noise model
    /// there, in the surrogate's precursor order, and the log-likelihood. Comparing the truth's residuals with the
    /// estimate's shows which precursors pull a reading where.
    pub fn residuals_at(
        &self,
        p: &Precursors,
        baseline: Option<&Precursors>,
        levels: &[f64; 6],
    ) -> Result<(Vec<f64>, f64, Reference), EstimationError> {
        let (lik, reference) = self.likelihood(p, baseline, None)?;
        let mut scratch = lik.scratch();
        let ll = lik.log_lik(levels, &mut scratch);
        let (t, k) = (self.s.terms.len(), self.s.precursors.len());
        Ok((scratch[t..t + k].to_vec(), ll, reference))
    }

    /// The likelihood of `p`'s levels, relative to `baseline` when one is given and the surrogate has a relative
    /// model (with its plane correction, if any).
    fn likelihood(
        &self,
        p: &Precursors,
        baseline: Option<&Precursors>,
        at: Option<&At>,
    ) -> Result<(Likelihood<'_>, Reference), EstimationError> {
        let (mut lik, reference) = self.uncorrected_likelihood(p, baseline, at)?;
        if reference == Reference::Baseline {
            lik.plane = self.s.relative.as_ref().and_then(|m| m.plane.as_ref());
        }
        Ok((lik, reference))
    }

    /// As [`Estimator::likelihood`], without the relative model's plane correction.
    fn uncorrected_likelihood(
        &self,
        p: &Precursors,
        baseline: Option<&Precursors>,
        at: Option<&At>,
    ) -> Result<(Likelihood<'_>, Reference), EstimationError> {
        let y = self.scaled(p, "precursors")?;
        let cond = self.conditions.as_ref().zip(at);
        // Relative to the baseline only at its conditions (the conditions' module docs); else the population's,
        // corrected for the check's.
        let at_baseline = |at: &At, pc: &PreparedConditions| {
            conditions::same_conditions(&at.check, &at.baseline.unwrap_or_else(|| pc.model().reference()))
        };
        let use_baseline = cond.is_none_or(|(pc, at)| at_baseline(at, pc));
        match (baseline.filter(|_| use_baseline), &self.relative, &self.s.relative) {
            (Some(b), Some(rel), Some(model)) => {
                let yb = self.scaled(b, "baseline precursors")?;
                let coef = rel.unit_coef(&yb, self.s.terms.len(), model.components);
                Ok((Likelihood::new(&self.s.terms, &coef, Cow::Borrowed(&rel.noise), &(y - yb)), Reference::Baseline))
            }
            _ => match cond {
                Some((pc, at)) => {
                    let mut coef = self.coef.clone();
                    pc.add_mean(&at.check, &mut coef);
                    let noise = Cow::Owned(pc.widen(&self.noise, &at.check));
                    Ok((Likelihood::new(&self.s.terms, &coef, noise, &y), Reference::Population))
                }
                None => {
                    let noise = Cow::Borrowed(&self.noise);
                    Ok((Likelihood::new(&self.s.terms, &self.coef, noise, &y), Reference::Population))
                }
            },
        }
    }
}
