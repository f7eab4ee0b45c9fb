//! Calibration of a fitted estimator on held-out simulated units: split-conformal widening of the intervals and how
//! high healthy units' intervals reach, for both references ([`Estimator::calibrate`]), and the measured tables the
//! surrogate keeps beside them (the mean error by level, the cross-talk).
//!
//! A posterior's credible interval is only as honest as the surrogate and its noise model; the conformal scale makes
//! the reported intervals cover the truth as often as they claim to on units the fit has not seen.

use super::training::{Case, MonitoredCase};
#[cfg(doc)]
use super::Surrogate;
use super::{Estimator, LevelBias, LevelEstimate, Reference};
use crate::cross_talk::{CrossTalkSlope, DriftCase};
use crate::error::EstimationError;
use crate::precursors::Precursors;
use rayon::prelude::*;

/// Target coverage of the calibrated intervals.
pub const COVERAGE: f64 = 0.95;

/// Fewest held-out cases [`Estimator::calibrate`] takes.
pub const MIN_CALIBRATION_CASES: usize = 20;

/// Fewest monitored units [`Estimator::calibrate_bias`] takes.
pub const MIN_BIAS_CASES: usize = 20;

impl Estimator {
    /// Measures the estimates' mean error by level on monitored units ([`LevelBias::measure`]) and keeps it in the
    /// surrogate ([`Surrogate::level_bias`]). Call it after [`Estimator::calibrate`]: the table is of the calibrated
    /// estimator's medians. At least 20 cases.
    pub fn calibrate_bias(self, cases: &[MonitoredCase]) -> Result<Self, EstimationError> {
        if cases.len() < MIN_BIAS_CASES {
            return Err(EstimationError::OutOfRange {
                field: "bias cases".into(),
                value: cases.len() as f64,
                reason: format!("at least {MIN_BIAS_CASES}"),
            });
        }
        let bias = LevelBias::measure(&self, cases)?;
        let mut me = self;
        me.s.level_bias = Some(bias);
        Ok(me)
    }

    /// Measures the estimates' cross-talk on `cases` ([`CrossTalkSlope::measure`]) and keeps it in the surrogate
    /// ([`Surrogate::cross_talk`]). Call it after [`Estimator::calibrate`]. Without a relative model the estimates
    /// have no baseline to drift from: the surrogate keeps none.
    pub fn calibrate_cross_talk(self, cases: &[DriftCase]) -> Result<Self, EstimationError> {
        if !self.has_relative() {
            return Ok(self);
        }
        let slopes = CrossTalkSlope::measure(&self, cases)?;
        let mut me = self;
        me.s.cross_talk = Some(slopes);
        Ok(me)
    }

    /// The estimates' measured cross-talk, when measured.
    pub fn cross_talk(&self) -> Option<&[CrossTalkSlope]> {
        self.s.cross_talk.as_deref()
    }

    /// The estimates' mean error table, when measured.
    pub fn level_bias(&self) -> Option<&LevelBias> {
        self.s.level_bias.as_ref()
    }

    /// Split-conformal calibration of the intervals on held-out cases, for both references: for each fault the
    /// score `|truth - median| / (half-width + floor)` (half-width on the side of the truth), and the scale is its
    /// [`COVERAGE`] quantile. Then how high healthy units' intervals reach ([`Estimator::healthy_reach`]): against
    /// the population over the cases' baselines and the `healthy` cases' checks, against a baseline over the
    /// `healthy` cases' checks relative to their own baselines (cases whose levels are all zero; without them the
    /// relative reach stays 1). Returns the calibrated estimator.
    pub fn calibrate(self, cases: &[Case], healthy: &[Case]) -> Result<Self, EstimationError> {
        if cases.len() < MIN_CALIBRATION_CASES {
            return Err(EstimationError::OutOfRange {
                field: "calibration cases".into(),
                value: cases.len() as f64,
                reason: format!("at least {MIN_CALIBRATION_CASES}"),
            });
        }
        if let Some(i) = healthy.iter().position(|c| c.levels.iter().any(|l| *l != 0.0)) {
            return Err(EstimationError::OutOfRange {
                field: format!("healthy calibration case {i}"),
                value: healthy[i].levels.iter().cloned().fold(0.0, f64::max),
                reason: "a healthy case has every fault level at 0".into(),
            });
        }
        let mut me = self;
        let (scale, width) = me.calibrate_one(cases, Reference::Population)?;
        me.s.interval_scale = scale;
        me.s.median_width = width;
        // Healthy preflights estimated against the population with the calibrated intervals: how high a new unit's
        // upper bounds reach.
        let reach = |me: &Self, checks: Vec<(&Precursors, Option<&Precursors>)>| -> Result<[f64; 6], EstimationError> {
            let est: Vec<[LevelEstimate; 6]> = checks
                .par_iter()
                .map(|(p, b)| Ok(me.estimate_with(p, *b)?.0))
                .collect::<Result<_, EstimationError>>()?;
            Ok(std::array::from_fn(|d| est.iter().map(|e| e[d].high).fold(0.0, f64::max)))
        };
        let population = cases.iter().map(|c| &c.baseline).chain(healthy.iter().map(|c| &c.precursors));
        me.s.healthy_high = reach(&me, population.map(|p| (p, None)).collect())?;
        if me.s.relative.is_some() {
            // calibrate_one leaves the relative intervals calibrated.
            let (scale, width) = me.calibrate_one(cases, Reference::Baseline)?;
            let high = if healthy.is_empty() {
                [1.0; 6]
            } else {
                reach(&me, healthy.iter().map(|c| (&c.precursors, Some(&c.baseline))).collect())?
            };
            let r = me.s.relative.as_mut().expect("checked above");
            r.interval_scale = scale;
            r.median_width = width;
            r.healthy_high = high;
        }
        Ok(me)
    }

    /// The interval scales and the calibrated median widths of one `reference`: each case estimated against the
    /// population, or against its own baseline (with the relative model's intervals).
    fn calibrate_one(&mut self, cases: &[Case], reference: Reference) -> Result<([f64; 6], [f64; 6]), EstimationError> {
        let against_baseline = reference == Reference::Baseline;
        let set_scale = |me: &mut Self, s: [f64; 6]| match (reference, me.s.relative.as_mut()) {
            (Reference::Baseline, Some(r)) => r.interval_scale = s,
            _ => me.s.interval_scale = s,
        };
        let run = |me: &Self| -> Result<Vec<[LevelEstimate; 6]>, EstimationError> {
            cases
                .par_iter()
                .map(|c| Ok(me.estimate_with(&c.precursors, against_baseline.then_some(&c.baseline))?.0))
                .collect()
        };
        set_scale(self, [1.0; 6]);
        // Raw posterior intervals (scale 1, floor included) of every case.
        let raws = run(self)?;
        let mut scale = [1.0; 6];
        for (d, sc) in scale.iter_mut().enumerate() {
            let mut scores: Vec<f64> = cases
                .iter()
                .zip(&raws)
                .map(|(c, e)| {
                    let (truth, e) = (c.levels[d], e[d]);
                    let half = if truth >= e.level { e.high - e.level } else { e.level - e.low };
                    (truth - e.level).abs() / half.max(1e-6)
                })
                .collect();
            scores.sort_by(|a, b| a.total_cmp(b));
            let n = scores.len();
            // Finite-sample conformal quantile: the ceil((n+1)*coverage)-th smallest score.
            let idx = (((n + 1) as f64 * COVERAGE).ceil() as usize).clamp(1, n) - 1;
            *sc = scores[idx].max(1.0);
        }
        set_scale(self, scale);
        let calibrated = run(self)?;
        let mut width = [1.0; 6];
        for (d, w) in width.iter_mut().enumerate() {
            let mut v: Vec<f64> = calibrated.iter().map(|e| e[d].high - e[d].low).collect();
            v.sort_by(|a, b| a.total_cmp(b));
            *w = v[v.len() / 2];
        }
        Ok((scale, width))
    }
}
