//! Corrections measured on simulated units after the fit: the warp of jack friction's level in the jack-friction /
//! corner-rounding plane ([`PlaneCorrection`], applied inside the relative model's likelihood) and the estimates'
//! mean error by true level ([`LevelBias`], applied by a trend to the reported estimates).
//!
//! Both exist because some of the estimator's error is systematic rather than noise: where the surrogate's mean
//! misses a kink, or where a posterior's median leans one way, the error can be measured once on simulated units
//! and taken out, instead of being read by a trend as a change of the wear's growth.

use super::sampler::posterior_raw;
#[cfg(doc)]
use super::training::{simulate_monitored_cases, simulate_plane_cases};
use super::training::{Case, MonitoredCase};
use super::{Estimator, LevelEstimate, Reference, LEVEL_BOX_HIGH};
use crate::error::EstimationError;
use eha_model::Fault;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The fault pair of [`PlaneCorrection`]: the seals' friction beside the land corners' rounding.
pub const PLANE_FAULTS: [Fault; 2] = [Fault::JackFriction, Fault::CornerRadius];

/// The grid of [`PlaneCorrection`], severity: jack-friction levels, then corner-rounding levels, the latter dense
/// near 0 where the slow ramps' response to the seals turns fastest with the rounding.
/// The jack axis stops at 0.9: nearer the box's edge ([`LEVEL_BOX_HIGH`]) the posterior's median is pulled down by
/// the edge, not by the model (a shift measured there would correct the edge's pull, which is no misfit of the
/// model; see docs/validation/identification.md); past 0.9 the shift stays 0.9's.
pub const PLANE_AXES: ([f64; 7], [f64; 9]) =
    ([0.0, 0.15, 0.3, 0.45, 0.6, 0.75, 0.9], [0.0, 0.03, 0.06, 0.1, 0.15, 0.25, 0.4, 0.6, 1.0]);

/// Levels of the faults outside the plane under which [`PlaneCorrection`] applies in full and over which it is gone,
/// severity (linear between): the grid's units have them absent or under the first, as a monitored unit whose seals
/// wear has.
pub const PLANE_FADE: [f64; 2] = [0.15, 0.3];

/// A warp of the first fault's level in the relative model, on a grid in the plane of two faults (the others absent
/// or small): at each node, the mean error of the uncorrected estimator's median of the first fault over simulated
/// units (each against its own baseline), interpolated bilinearly between the nodes (flat past the grid's edges) and
/// faded out as the other faults exceed [`PLANE_FADE`]. The likelihood evaluates the model at the first fault's level
/// plus that shift: where the model's precursors at `t + shift(t)` are what a unit at `t` shows, the warped model reads
/// `t`. The errors are of the posterior's unclipped median (on the box to [`LEVEL_BOX_HIGH`]; a report's stops at 1),
/// and the nodes where the first fault is at its grid's lowest level (0) keep no shift: the estimates there are above
/// 0 because a posterior cannot reach below it, which is not the model's error.
///
/// Why: the seals' friction moves the slow ramps' openings at a reduced rate, then at the full rate, and the turn
/// moves with the corners' rounding (`jack_probe 300 hyst_lag_0.8mmps`: the more rounded the corners, the higher the
/// seal friction at which the turn comes). Neither the polynomials nor hinges in one level follow a kink along a
/// moving line, and the likelihood's maximum, not only the posterior median, lies at a lower seal friction than the
/// truth wherever the corners are a little rounded (`corner_jack_probe`; right at a sharp corner), which a trend
/// reads as a slowing wear. The misfit is small in the precursors' space (within the noise of the mean residual at
/// the truth) but along the direction jack friction moves them with the corners rounded, where the precursors resolve
/// the seals least; so it is measured where it is sharp, on the estimates (which scatter little from unit to unit),
/// not on the residuals. A grid in this one plane is the regime of a unit whose seals wear with the rest nearly new;
/// elsewhere the model is as fitted. The probes' figures are in docs/validation/identification.md.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlaneCorrection {
    /// The two faults' indices (canonical order): the first is warped.
    pub faults: [usize; 2],
    /// The grid's levels on each fault, increasing, severity.
    pub axes: [Vec<f64>; 2],
    /// As [`PLANE_FADE`], severity.
    pub fade: [f64; 2],
    /// Units simulated per node.
    pub units: usize,
    /// The first fault's shift at each node, severity, node-major: node `(i, j)` is `shift[i * axes[1].len() + j]`.
    pub shift: Vec<f64>,
}

impl PlaneCorrection {
    /// The nodes and weights of the correction at levels `l`: the bilinear weights of the cell holding the plane's
    /// levels (clamped to the grid), times the fade of the other faults; None where it is faded out.
    fn weights(&self, l: &[f64; 6]) -> Option<[(usize, f64); 4]> {
        let mut fade = 1.0;
        for (d, v) in l.iter().enumerate() {
            if d != self.faults[0] && d != self.faults[1] && *v > self.fade[0] {
                fade *= ((self.fade[1] - v) / (self.fade[1] - self.fade[0])).clamp(0.0, 1.0);
            }
        }
        if fade == 0.0 {
            return None;
        }
        let cell = |axis: &[f64], x: f64| -> (usize, f64) {
            let x = x.clamp(axis[0], axis[axis.len() - 1]);
            let i = axis.partition_point(|a| *a <= x).clamp(1, axis.len() - 1) - 1;
            (i, (x - axis[i]) / (axis[i + 1] - axis[i]))
        };
        let (i, u) = cell(&self.axes[0], l[self.faults[0]]);
        let (j, v) = cell(&self.axes[1], l[self.faults[1]]);
        let n1 = self.axes[1].len();
        Some([
            (i * n1 + j, fade * (1.0 - u) * (1.0 - v)),
            (i * n1 + j + 1, fade * (1.0 - u) * v),
            ((i + 1) * n1 + j, fade * u * (1.0 - v)),
            ((i + 1) * n1 + j + 1, fade * u * v),
        ])
    }

    /// The first fault's shift at levels `l`, severity.
    pub fn shift_at(&self, l: &[f64; 6]) -> f64 {
        self.weights(l).map_or(0.0, |w| w.iter().map(|(node, wt)| wt * self.shift[*node]).sum())
    }

    /// The levels at which the model is evaluated for levels `l`: the first fault shifted, kept in the posterior's box.
    pub fn warp(&self, l: &[f64; 6]) -> [f64; 6] {
        let mut w = *l;
        let d = self.faults[0];
        w[d] = (l[d] + self.shift_at(l)).clamp(0.0, LEVEL_BOX_HIGH);
        w
    }

    /// Checks the grid's shape.
    pub(super) fn check(&self) -> Result<(), EstimationError> {
        let bad = |reason: String| Err(EstimationError::Incompatible { what: "surrogate's plane correction", reason });
        let nodes = self.axes[0].len() * self.axes[1].len();
        if self.faults[0] == self.faults[1] || self.faults.iter().any(|d| *d >= 6) {
            return bad(format!("faults {:?} are not two distinct fault indices", self.faults));
        }
        if self
            .axes
            .iter()
            .any(|a| a.len() < 2 || a.windows(2).any(|w| w[0].partial_cmp(&w[1]) != Some(std::cmp::Ordering::Less)))
        {
            return bad("each axis needs at least two increasing levels".into());
        }
        if self.fade[0].partial_cmp(&self.fade[1]) != Some(std::cmp::Ordering::Less) {
            return bad(format!("fade {:?} does not increase", self.fade));
        }
        if self.shift.len() != nodes || self.shift.iter().any(|v| !v.is_finite() || v.abs() > 0.5) {
            return bad(format!("{nodes} finite shifts within 0.5 expected, {} given", self.shift.len()));
        }
        Ok(())
    }
}

/// The grid of [`PLANE_AXES`] as vectors, and its number of nodes.
pub(super) fn plane_axes() -> ([Vec<f64>; 2], usize) {
    let axes = [PLANE_AXES.0.to_vec(), PLANE_AXES.1.to_vec()];
    let nodes = axes[0].len() * axes[1].len();
    (axes, nodes)
}

/// Bins of [`LevelBias`]: tenths of the true level.
pub const BIAS_BINS: usize = 10;

/// Fewest scored cases for a bin of [`LevelBias`] to count: a bin with fewer is skipped by [`LevelBias::at`].
pub const BIAS_MIN_CASES: usize = 10;

/// The estimator's mean error (estimate minus truth) by true level, per fault, on simulated monitored units
/// ([`simulate_monitored_cases`]), against the reference a monitored unit is estimated against (its baseline when
/// the surrogate has a relative model). A trend over successive checks reads this curve as a change of the growth's
/// shape: a fault growing linearly, read through a curve that bends down near the limit, looks like it accelerates. The curve is the fleet's, not the unit's: where a fault's error depends on the unit's build, as jack
/// friction's does, subtracting the fleet's mean does not remove it (see `rul.bias_corrected` in the prognostics
/// node's settings for which faults the trend corrects).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LevelBias {
    /// What the estimates were relative to.
    pub reference: Reference,
    /// Per fault (canonical order), per bin ([`BIAS_BINS`] over [0, 1] of the true level): mean error, severity.
    pub mean: Vec<Vec<f64>>,
    /// Per fault, per bin: root-mean-square error, severity.
    pub rms: Vec<Vec<f64>>,
    /// Per fault, per bin: scored cases.
    pub count: Vec<Vec<usize>>,
}

impl LevelBias {
    /// Measures the mean error of `est` on `cases`, each estimated against its baseline when `est` has a relative
    /// model (else against the population); only each case's growing faults are scored.
    pub fn measure(est: &Estimator, cases: &[MonitoredCase]) -> Result<Self, EstimationError> {
        let with_baseline = est.has_relative();
        let out: Vec<[LevelEstimate; 6]> = cases
            .par_iter()
            .map(|m| Ok(est.estimate_with(&m.case.precursors, with_baseline.then_some(&m.case.baseline))?.0))
            .collect::<Result<_, EstimationError>>()?;
        let (mut sum, mut sq, mut count) =
            (vec![vec![0.0; BIAS_BINS]; 6], vec![vec![0.0; BIAS_BINS]; 6], vec![vec![0usize; BIAS_BINS]; 6]);
        for (m, e) in cases.iter().zip(&out) {
            for d in (0..6).filter(|d| m.growing[*d]) {
                let b = ((m.case.levels[d] * BIAS_BINS as f64) as usize).min(BIAS_BINS - 1);
                let err = e[d].level - m.case.levels[d];
                sum[d][b] += err;
                sq[d][b] += err * err;
                count[d][b] += 1;
            }
        }
        let per = |v: &[Vec<f64>], f: fn(f64) -> f64| -> Vec<Vec<f64>> {
            v.iter()
                .zip(&count)
                .map(|(r, c)| r.iter().zip(c).map(|(x, n)| f(x / (*n).max(1) as f64)).collect())
                .collect()
        };
        let reference = if with_baseline { Reference::Baseline } else { Reference::Population };
        Ok(LevelBias { reference, mean: per(&sum, |x| x), rms: per(&sq, f64::sqrt), count })
    }

    /// The mean error of `fault` at level `level`, severity: linear between the centres of the bins with at least
    /// [`BIAS_MIN_CASES`] cases, flat beyond the first and the last; 0 when no bin has enough.
    pub fn at(&self, fault: Fault, level: f64) -> f64 {
        curve_at(&self.curve(fault), level)
    }

    /// The points [`LevelBias::at`] interpolates: (bin centre, mean error) of each bin of `fault` with at least
    /// [`BIAS_MIN_CASES`] cases, severity.
    pub fn curve(&self, fault: Fault) -> Vec<(f64, f64)> {
        let d = fault.index();
        let (Some(mean), Some(count)) = (self.mean.get(d), self.count.get(d)) else { return Vec::new() };
        mean.iter()
            .zip(count)
            .enumerate()
            .filter(|(_, (_, n))| **n >= BIAS_MIN_CASES)
            .map(|(b, (m, _))| ((b as f64 + 0.5) / mean.len() as f64, *m))
            .collect()
    }

    /// `e` with the mean error at its level subtracted from its median and both ends, clipped to [0, 1].
    pub fn correct(&self, fault: Fault, e: LevelEstimate) -> LevelEstimate {
        correct_by_curve(&self.curve(fault), e)
    }
}

/// A mean-error curve's value at `level`: linear between its points (bin centre, mean error; in level order), flat
/// beyond the first and the last, 0 for no point. What [`LevelBias::at`] reads, and what a replay of a stored
/// curve must read.
pub fn curve_at(curve: &[(f64, f64)], level: f64) -> f64 {
    match curve.iter().position(|&(x, _)| x >= level) {
        _ if curve.is_empty() => 0.0,
        Some(0) => curve[0].1,
        None => curve[curve.len() - 1].1,
        Some(i) => {
            let ((x0, y0), (x1, y1)) = (curve[i - 1], curve[i]);
            y0 + (y1 - y0) * (level - x0) / (x1 - x0)
        }
    }
}

/// `e` with `curve` at its level ([`curve_at`]) subtracted from its median and both ends, clipped to [0, 1]: what
/// [`LevelBias::correct`] does with the fault's curve.
pub fn correct_by_curve(curve: &[(f64, f64)], e: LevelEstimate) -> LevelEstimate {
    let b = curve_at(curve, e.level);
    let c = |v: f64| (v - b).clamp(0.0, 1.0);
    LevelEstimate { level: c(e.level), low: c(e.low), high: c(e.high) }
}

impl Estimator {
    /// Measures the relative model's mean error on the first plane fault's median at each node of the plane grid on
    /// `cases` ([`simulate_plane_cases`]: node index and case), each estimated against its baseline without any plane
    /// correction, and keeps it as the model's [`PlaneCorrection`], replacing any before. Call it before
    /// [`Estimator::calibrate`], whose intervals are then those of the corrected model. Every node needs at least two
    /// cases; without a relative model this is an error.
    pub fn correct_plane(self, cases: &[(usize, Case)]) -> Result<Self, EstimationError> {
        let (axes, nodes) = plane_axes();
        let d = PLANE_FAULTS[0].index();
        if let Some((node, _)) = cases.iter().find(|(node, _)| *node >= nodes) {
            return Err(EstimationError::OutOfRange {
                field: "plane case node".into(),
                value: *node as f64,
                reason: format!("under {nodes}"),
            });
        }
        let errors: Vec<f64> = cases
            .par_iter()
            .map(|(_, c)| {
                let (lik, reference) = self.uncorrected_likelihood(&c.precursors, Some(&c.baseline), None)?;
                if reference != Reference::Baseline {
                    return Err(EstimationError::Incompatible {
                        what: "surrogate",
                        reason: "the plane correction needs a relative model".into(),
                    });
                }
                // The unclipped median: a report's median stops at 1, which at the grid's top would read as the
                // model's error.
                Ok(posterior_raw(&lik)[d].level - c.levels[d])
            })
            .collect::<Result<_, EstimationError>>()?;
        let mut count = vec![0usize; nodes];
        let mut shift = vec![0.0; nodes];
        for ((node, _), e) in cases.iter().zip(&errors) {
            count[*node] += 1;
            shift[*node] += e;
        }
        if let Some(node) = count.iter().position(|c| *c < 2) {
            return Err(EstimationError::OutOfRange {
                field: format!("plane cases at node {node}"),
                value: count[node] as f64,
                reason: "at least 2 per node".into(),
            });
        }
        let n1 = axes[1].len();
        for (node, v) in shift.iter_mut().enumerate() {
            // At the grid's lowest level the error is the posterior's floor at 0, not the model's.
            *v = if axes[0][node / n1] <= 0.0 { 0.0 } else { *v / count[node] as f64 };
        }
        let plane = PlaneCorrection {
            faults: [d, PLANE_FAULTS[1].index()],
            axes,
            fade: PLANE_FADE,
            units: count.iter().copied().min().unwrap_or(0),
            shift,
        };
        plane.check()?;
        let mut me = self;
        me.s.relative.as_mut().expect("a relative likelihood was built").plane = Some(plane);
        Ok(me)
    }
}
