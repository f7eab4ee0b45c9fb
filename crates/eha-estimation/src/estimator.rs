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
//!    build (manufacturing tolerances), not sensor noise: a repeat preflight of the same healthy unit scatters about
//!    20 times less than the population (`cargo run --release -p eha-estimation --example baseline_probe`). When
//!    the unit's acceptance preflight (its *baseline*, taken healthy) is known, a second surrogate models the change
//!    of the precursors from that baseline, `y - y_base = D(levels) + sum_k z_k H_k(levels)`, where `z` are the
//!    whitened principal components of the baseline (how this unit differs from the fleet) and `H_k` quadratic
//!    polynomials: the same fault moves a precursor more or less depending on the unit. Its residual covariance
//!    is that of the changes, far tighter at small levels, so small faults are seen earlier and the unit-specific
//!    bias of the population estimate goes away. Where the seals' friction meets a little rounding of the valve's
//!    corners, the model's mean misses a kink along a moving line and reads the seals low; a grid of simulated units
//!    in that plane measures the reading's error, and the model is evaluated at the level it reads ([`PlaneCorrection`]).

use crate::cross_talk::{CrossTalkSlope, DriftCase};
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
pub const SURROGATE_FORMAT: u32 = 22;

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
}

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

/// The fault pair of [`PlaneCorrection`]: the seals' friction beside the land corners' rounding.
pub const PLANE_FAULTS: [Fault; 2] = [Fault::JackFriction, Fault::CornerRadius];

/// The grid of [`PlaneCorrection`], severity: jack-friction levels, then corner-rounding levels, the latter dense
/// near 0 where the slow ramps' response to the seals turns fastest with the rounding.
/// The jack axis stops at 0.9: nearer the box's edge ([`LEVEL_BOX_HIGH`]) the posterior's median is pulled down by
/// the edge, not by the model (-0.04 at 1.0 beside a sharp corner, where 0.9 reads right); past 0.9 the shift stays
/// 0.9's.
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
/// moves with the corners' rounding (`jack_probe 300 hyst_lag_0.8mmps`: near jack 0.2 at corner 0.05, past 0.9 at
/// 0.35). Neither the polynomials nor hinges in one level follow a kink along a moving line, and the likelihood's
/// maximum, not only the posterior median, lies at a lower seal friction than the truth wherever the corners are a
/// little rounded (`corner_jack_probe`: -0.07 to -0.12 at jack 0.6-0.9 beside any rounding from 0.03 to 0.25, right at
/// a sharp corner), which a trend reads as a slowing wear. The misfit is small in the precursors' space (the mean
/// residual at the truth over 24 units is within twice its noise) but along the direction jack friction moves them
/// with the corners rounded, where the precursors resolve the seals least; so it is measured where it is sharp, on
/// the estimates (sd ~0.03 from unit to unit), not on the residuals. A grid in this one plane is the regime of a unit
/// whose seals wear with the rest nearly new; elsewhere the model is as fitted.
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
    fn check(&self) -> Result<(), EstimationError> {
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

/// Largest number of baseline components of the relative model: 24, more than the 21 that carry the build (at least
/// 1e-3 of the largest variance) on the default training set, so every one of them is in. A fault's effect scales
/// with parts of the unit's build that the leading components do not all carry. Measured when the seals' friction
/// fault still multiplied the unit's own friction (before its limit became one force for every unit, cb3738d),
/// whose spread moved the loaded pair's response to a jack-friction level of 0.5 from 0.12 to 0.17 across ten units,
/// 20 times its noise: on 40 units with jack friction alone (levels 0.7 / 0.8 / 0.9),
/// the error's rms was 0.096 / 0.108 / 0.079 with 12 components, 0.071 / 0.078 / 0.054 with 21, and its slope
/// against the unit's own seal friction fell from 0.46-0.49 to 0.29-0.31 (per unit of the friction's ratio to
/// nominal; what remains is beyond these linear interactions). With 21 (6000 training units, 828 columns: seven
/// cases per coefficient), `eha evaluate-rul`: α-λ 0.68 / 0.775 (12 components: 0.645 / 0.75; 6: 0.65 / 0.705; all
/// with the posterior's box ending at 1).
pub const MAX_COMPONENTS: usize = 24;

/// Degree of the monomials multiplied by the baseline components (at most the surrogate's own degree).
/// Cubic (84 monomials, 2004 columns; `--training 8100` to keep 21 components) was measured with
/// `eha evaluate-rul --seed 11`: the changes' R² rise (0.867 to 0.892 on the weakest precursor) but the growing
/// faults' estimates are no better (rms error: jack friction 0.0347 to 0.0373, spool friction 0.0247 to 0.0255) and
/// α-λ is 0.79 / 0.91 against 0.785 / 0.915 at λ = 0.5 / 0.75, so it stays quadratic.
pub const INTERACTION_DEGREE: u32 = 2;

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

/// Target coverage of the calibrated intervals.
pub const COVERAGE: f64 = 0.95;

/// Upper edge of the box the posterior is sampled on, severity: the prior is uniform on `[0, LEVEL_BOX_HIGH]^6`, the
/// surrogate extrapolated a little past the maintenance limit, and the reported median and interval are clipped to
/// [0, 1]. A box that ended at 1 would read a fault at its limit low: with a posterior as wide as spool or jack
/// friction's near the limit (sd ~0.06-0.1), the median of a posterior cut at 1 sits 0.02-0.07 under a truth of
/// 0.95-1, just where the trend must see the level cross 1.
pub const LEVEL_BOX_HIGH: f64 = 1.1;

/// The training set: fault levels and transformed precursors of each case.
pub struct TrainingSet {
    /// Levels, canonical order.
    pub levels: Vec<[f64; 6]>,
    /// Transformed precursors.
    pub values: Vec<Vec<f64>>,
    /// Transformed precursors of each case's unit when healthy (its baseline, another noise draw).
    pub baselines: Vec<Vec<f64>>,
    /// Precursor names.
    pub names: Vec<String>,
}

/// One simulated preflight: the unit's fault levels, its precursors, and the precursors of the same unit healthy
/// (its baseline, with its own sensor noise).
#[derive(Debug, Clone)]
pub struct Case {
    /// Fault levels, canonical order.
    pub levels: [f64; 6],
    /// Precursors of the preflight.
    pub precursors: Precursors,
    /// Precursors of the same unit's healthy preflight.
    pub baseline: Precursors,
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
/// probability `p_zero`), unit variability and noise all drawn from `seed`, plus each unit's healthy baseline
/// preflight. `progress` is called once per case.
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
) -> Result<Vec<Case>, EstimationError> {
    (0..n as u64)
        .into_par_iter()
        .map(|i| {
            let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed.wrapping_mul(1_000_003).wrapping_add(i));
            let levels = random_levels(&mut rng, p_zero);
            let unit = nominal.with_variability(tol, rng.gen());
            let precursors = unit_precursors(&unit, &FaultLevels::from_array(levels)?, rng.gen(), preflight, expected)?;
            let baseline = unit_precursors(&unit, &FaultLevels::default(), rng.gen(), preflight, expected)?;
            progress();
            Ok(Case { levels, precursors, baseline })
        })
        .collect()
}

impl TrainingSet {
    /// The training set of simulated cases.
    pub fn from_cases(cases: &[Case]) -> Self {
        let names = transformed(&cases[0].precursors).0;
        let values = cases.iter().map(|c| transformed(&c.precursors).1).collect();
        let baselines = cases.iter().map(|c| transformed(&c.baseline).1).collect();
        TrainingSet { levels: cases.iter().map(|c| c.levels).collect(), values, baselines, names }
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

/// Knots of the hinge basis, severity: where the slow ramp pairs' openings stop following the corner rounding (the
/// underlap outgrows the spool opening of the ramp, about 0.4 for the 0.3 and 0.8 mm/s pairs, 0.7 for the 5 mm/s
/// pair; the place moves with the unit and with the other faults).
pub const HINGE_KNOTS: [f64; 5] = [0.2, 0.35, 0.5, 0.65, 0.8];

/// Width of the hinges' rounding, severity.
pub const HINGE_WIDTH: f64 = 0.05;

/// Exponent code of hinge `j` in a term: `HINGE_CODE + j` stands for `h_j(level)`, not a power.
const HINGE_CODE: u8 = MAX_DEGREE as u8 + 1;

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
/// its first tenths; but the detailed model's precursors follow a small rounding with a finite slope
/// (`jack_probe`: with the seals at their limit, the 0.8 mm/s ramp pair's lag goes from 2.02-2.22 with no rounding
/// to 1.78-1.99 at 0.05, units 300, 301, 305 and 310), and the fitted polynomial in the square root, whose slope is
/// infinite at 0, fell there from 2.31 to 1.37: 0.05 of rounding read as a fifth less seal friction. Measured on
/// `eha identify --fault jack_friction=0.95 --fault corner_radius=C --baseline` over units 300-314, the jack error at
/// C = 0.05 / 0.1 / 0.2: -0.145 / -0.128 / -0.089 in the square root, -0.049 / -0.065 / -0.091 in the level (both
/// with the pooled residual covariance); `eha evaluate-rul` (200 trajectories, seed 4) α-λ 0.715 / 0.78 in the square
/// root, 0.70 / 0.83 in the level, 0.765 / 0.84 in the level with the level-dependent spreads ([`NoiseModel`]).
fn design_row(terms: &[[u8; 6]], l: &[f64; 6], row: &mut [f64]) {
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
        })
    }
}

/// Degree of the polynomial in the levels that the log of each precursor's residual sd follows
/// ([`NoiseModel`]): 2, so that a pair of faults that together spoil a fit (heavy clearance with clogging) gets its
/// own spread, with 28 terms, each resolved by the training set's thousands of residuals. Measured on the default
/// training set (levels in the design as they are), against the pooled covariance: `eha evaluate-rul` (200
/// trajectories, seed 4) α-λ 0.765 / 0.84 (pooled 0.70 / 0.83); `eha evaluate`, estimates against the population,
/// pairs within 0.1 93.2 % (90.2 %), against the unit's baseline 99.5 % (98.7 %).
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
/// likelihood's overall scale (see [`NoiseModel::fit`]).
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
    fn fit(levels: &[[f64; 6]], resid: &DMatrix<f64>, dof: f64, degree: u32) -> Result<Self, EstimationError> {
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

/// A least-squares fit: coefficients (`terms x k`), residual covariance (`k x k`) and R^2 per column.
type Fit = (DMatrix<f64>, DMatrix<f64>, Vec<f64>);

/// Ridge least squares of `y` on `x`.
fn ridge(x: &DMatrix<f64>, y: &DMatrix<f64>) -> Result<Fit, EstimationError> {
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

impl RelativeModel {
    /// Fits the change from the baseline on `set` (see the module docs), with the surrogate's `terms` and `scale`.
    /// `None` when the training set is too small for even one baseline component.
    fn fit(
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

/// Bins of [`LevelBias`]: tenths of the true level.
pub const BIAS_BINS: usize = 10;

/// Fewest scored cases for a bin of [`LevelBias`] to count: a bin with fewer is skipped by [`LevelBias::at`].
pub const BIAS_MIN_CASES: usize = 10;

/// Fewest held-out cases [`Estimator::calibrate`] takes.
pub const MIN_CALIBRATION_CASES: usize = 20;

/// Fewest monitored units [`Estimator::calibrate_bias`] takes.
pub const MIN_BIAS_CASES: usize = 20;

/// The estimator's mean error (estimate minus truth) by true level, per fault, on simulated monitored units
/// ([`simulate_monitored_cases`]), against the reference a monitored unit is estimated against (its baseline when
/// the surrogate has a relative model). A trend over successive checks reads this curve as a change of the growth's
/// shape: a fault growing linearly, read through a curve that bends down by 0.03 near the limit, looks like it
/// accelerates. The curve is the fleet's, not the unit's: where a fault's error depends on the unit's build, as jack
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

/// One simulated preflight of a monitored unit ([`simulate_monitored_cases`]): the case and which faults grow.
#[derive(Debug, Clone)]
pub struct MonitoredCase {
    /// The preflight, its levels and the unit's healthy baseline.
    pub case: Case,
    /// The faults drawn over their whole range (the others are absent or small).
    pub growing: [bool; 6],
}

/// Simulates `n` preflights of monitored units on all cores, with the levels a unit goes through in its life (close
/// to `eha evaluate-rul`'s trajectories, which grow one, two or three faults with probabilities 0.5 / 0.3 / 0.2): one
/// to three faults growing (uniform on [0, 1]; one with probability 1/2, two 1/3, three 1/6), each other fault absent
/// or, with probability 1/2, uniform under 0.15. Unit variability and noise are drawn
/// from `seed`; each unit's healthy baseline is its own noise draw. `progress` is called once per case.
#[allow(clippy::too_many_arguments)]
pub fn simulate_monitored_cases(
    nominal: &Params,
    tol: &Tolerances,
    preflight: &Preflight,
    expected: &PreflightTraces,
    n: usize,
    seed: u64,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<MonitoredCase>, EstimationError> {
    (0..n as u64)
        .into_par_iter()
        .map(|i| {
            let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed.wrapping_mul(7_000_003).wrapping_add(i));
            let mut levels = quiescent_levels(&mut rng, 0.15);
            let k = [1, 1, 1, 2, 2, 3][rng.gen_range(0..6)];
            let mut pool: Vec<usize> = (0..6).collect();
            let mut growing = [false; 6];
            for _ in 0..k {
                let d = pool.remove(rng.gen_range(0..pool.len()));
                levels[d] = rng.gen();
                growing[d] = true;
            }
            let case = baseline_then_check(nominal, tol, preflight, expected, levels, &mut rng)?;
            progress();
            Ok(MonitoredCase { case, growing })
        })
        .collect()
}

/// A unit drawn from `rng` (its variability), its healthy baseline preflight, then its check at `levels`, each with
/// its own noise from `rng`. The baseline's noise is drawn before the check's (the other order from
/// [`simulate_cases`]: the stored tables were measured so).
fn baseline_then_check(
    nominal: &Params,
    tol: &Tolerances,
    preflight: &Preflight,
    expected: &PreflightTraces,
    levels: [f64; 6],
    rng: &mut impl Rng,
) -> Result<Case, EstimationError> {
    let unit = nominal.with_variability(tol, rng.gen());
    let baseline = unit_precursors(&unit, &FaultLevels::default(), rng.gen(), preflight, expected)?;
    let precursors = unit_precursors(&unit, &FaultLevels::from_array(levels)?, rng.gen(), preflight, expected)?;
    Ok(Case { levels, precursors, baseline })
}

/// The precursors of `unit`'s preflight at `levels`, with the sensor noise of seed `noise`.
pub(crate) fn unit_precursors(
    unit: &Params,
    levels: &FaultLevels,
    noise: u64,
    preflight: &Preflight,
    expected: &PreflightTraces,
) -> Result<Precursors, EstimationError> {
    let tr = preflight::run_unit(unit, levels, noise, preflight)?;
    precursors::compute(&tr, expected)
}

/// A monitored unit's quiescent faults: each absent or, with probability 1/2, uniform under `high` (severity).
pub(crate) fn quiescent_levels(rng: &mut impl Rng, high: f64) -> [f64; 6] {
    let mut levels = [0.0; 6];
    for v in &mut levels {
        if rng.gen_bool(0.5) {
            *v = rng.gen_range(0.0..high);
        }
    }
    levels
}

/// The grid of [`PLANE_AXES`] as vectors, and its number of nodes.
fn plane_axes() -> ([Vec<f64>; 2], usize) {
    let axes = [PLANE_AXES.0.to_vec(), PLANE_AXES.1.to_vec()];
    let nodes = axes[0].len() * axes[1].len();
    (axes, nodes)
}

/// Simulates `units` units at each node of the plane grid ([`PLANE_AXES`] on [`PLANE_FAULTS`]) on all cores, for
/// [`Estimator::correct_plane`]: node index and case, the other faults each absent or, with probability 1/2, uniform
/// under `PLANE_FADE[0]`; unit variability and noise drawn from `seed`, each unit's healthy baseline its own noise
/// draw (before the check's, as in [`simulate_monitored_cases`]). `progress` is called once per case.
#[allow(clippy::too_many_arguments)]
pub fn simulate_plane_cases(
    nominal: &Params,
    tol: &Tolerances,
    preflight: &Preflight,
    expected: &PreflightTraces,
    units: usize,
    seed: u64,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<(usize, Case)>, EstimationError> {
    let (axes, nodes) = plane_axes();
    let n1 = axes[1].len();
    (0..(nodes * units) as u64)
        .into_par_iter()
        .map(|i| {
            let node = i as usize / units;
            let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed.wrapping_mul(9_000_011).wrapping_add(i));
            let mut levels = quiescent_levels(&mut rng, PLANE_FADE[0]);
            levels[PLANE_FAULTS[0].index()] = axes[0][node / n1];
            levels[PLANE_FAULTS[1].index()] = axes[1][node % n1];
            let case = baseline_then_check(nominal, tol, preflight, expected, levels, &mut rng)?;
            progress();
            Ok((node, case))
        })
        .collect()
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

/// The estimator ready to run: surrogate plus the factorised noise models.
pub struct Estimator {
    s: Surrogate,
    noise: PreparedNoise,
    coef: DMatrix<f64>,
    relative: Option<PreparedRelative>,
}

/// The relative model's matrices.
struct PreparedRelative {
    noise: PreparedNoise,
    coef: DMatrix<f64>,
    basis: DMatrix<f64>,
    mean: DVector<f64>,
    /// Column of the surrogate's terms that each interaction term is.
    position: Vec<usize>,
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

/// The column of `terms` that each of `sub` is; `missing` is the error's reason when one is not there.
fn term_positions(sub: &[[u8; 6]], terms: &[[u8; 6]], missing: &str) -> Result<Vec<usize>, EstimationError> {
    sub.iter()
        .map(|x| terms.iter().position(|t| t == x))
        .collect::<Option<Vec<usize>>>()
        .ok_or_else(|| EstimationError::Incompatible { what: "surrogate", reason: missing.into() })
}

/// A [`NoiseModel`] ready for the likelihood.
struct PreparedNoise {
    /// Column of the surrogate's terms that each of the noise model's terms is.
    position: Vec<usize>,
    /// `ln sd` coefficients, column-major: term `m`'s column is `g[m * k..(m + 1) * k]`.
    g: Vec<f64>,
    /// Clamp of each precursor's `ln sd`.
    range: Vec<[f64; 2]>,
    /// Inverse Cholesky factor of the standardised residuals' covariance, row-major `k x k`, lower triangular.
    whiten: Vec<f64>,
}

impl PreparedNoise {
    fn new(m: &NoiseModel, terms: &[[u8; 6]], k: usize) -> Result<Self, EstimationError> {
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
        Ok(PreparedNoise { position, g, range: m.log_sd_range.clone(), whiten })
    }
}

/// One posterior: the surrogate's prediction `coef * monomials(levels)` of the target `y`, residuals scaled by the
/// noise model's spread at the levels, then whitened.
///
/// Each of the ~10 000 evaluations of a chain is a few passes of multiply-adds into a scratch buffer, with no
/// allocation (see [`Likelihood::scratch`]).
struct Likelihood<'a> {
    terms: &'a [[u8; 6]],
    /// `coef`, column-major: term `c`'s column is `a[c * k..(c + 1) * k]` (`k` precursors).
    a: Vec<f64>,
    y: Vec<f64>,
    noise: &'a PreparedNoise,
    /// The relative model's grid correction of its mean, if any.
    plane: Option<&'a PlaneCorrection>,
}

impl<'a> Likelihood<'a> {
    fn new(terms: &'a [[u8; 6]], coef: &DMatrix<f64>, noise: &'a PreparedNoise, y: &DVector<f64>) -> Self {
        Likelihood { terms, a: coef.as_slice().to_vec(), y: y.as_slice().to_vec(), noise, plane: None }
    }

    /// The residuals `y - prediction(l)` into `r`, the design row into `row`.
    fn residual(&self, l: &[f64; 6], row: &mut [f64], r: &mut [f64]) {
        let k = self.y.len();
        let warped = self.plane.map(|p| p.warp(l));
        design_row(self.terms, warped.as_ref().unwrap_or(l), row);
        r.copy_from_slice(&self.y);
        // Column by column: the inner loop runs over independent residuals, so it vectorises.
        for (&x, col) in row.iter().zip(self.a.chunks_exact(k)) {
            for (rj, aj) in r.iter_mut().zip(col) {
                *rj -= aj * x;
            }
        }
    }

    /// A buffer for [`Likelihood::log_lik`]: the design row, the residual, the log spreads.
    fn scratch(&self) -> Vec<f64> {
        vec![0.0; self.terms.len() + 2 * self.y.len()]
    }

    /// Multivariate Student-t log-likelihood (nu = 4), scale `D(l) R D(l)` with `D(l)` the noise model's spreads:
    /// the surrogate's misfit is heavier-tailed than Gaussian where the physics turns sharply (a spool that starts to
    /// seize), and a Gaussian would be overconfident there.
    fn log_lik(&self, l: &[f64; 6], scratch: &mut [f64]) -> f64 {
        const NU: f64 = 4.0;
        let k = self.y.len();
        let (row, rest) = scratch.split_at_mut(self.terms.len());
        let (r, ls) = rest.split_at_mut(k);
        self.residual(l, row, r);
        ls.fill(0.0);
        for (&pos, col) in self.noise.position.iter().zip(self.noise.g.chunks_exact(k)) {
            let x = row[pos];
            for (sj, gj) in ls.iter_mut().zip(col) {
                *sj += gj * x;
            }
        }
        let mut log_det = 0.0;
        for ((rj, sj), [lo, hi]) in r.iter_mut().zip(ls.iter()).zip(&self.noise.range) {
            let s = sj.clamp(*lo, *hi);
            log_det += s;
            *rj *= (-s).exp();
        }
        let mut m2 = 0.0;
        for (i, w) in self.noise.whiten.chunks_exact(k).enumerate() {
            let wi: f64 = w[..=i].iter().zip(&r[..=i]).map(|(a, b)| a * b).sum();
            m2 += wi * wi;
        }
        -0.5 * (NU + k as f64) * (1.0 + m2 / NU).ln() - log_det
    }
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
        let relative = match &s.relative {
            None => None,
            Some(r) => {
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
                let position = term_positions(
                    &r.interaction_terms,
                    &s.terms,
                    "an interaction term is not a term of the surrogate",
                )?;
                Some(PreparedRelative {
                    noise: PreparedNoise::new(&r.noise, &s.terms, k)?,
                    coef: DMatrix::from_fn(k, width, |j, c| r.coef[j][c]),
                    basis: DMatrix::from_row_slice(kc, k, &r.basis),
                    mean: DVector::from_column_slice(&r.mean),
                    position,
                })
            }
        };
        Ok(Estimator { s, noise, coef, relative })
    }

    /// The surrogate in use.
    pub fn surrogate(&self) -> &Surrogate {
        &self.s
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
        let (lik, reference) = self.likelihood(p, baseline)?;
        let interval_scale = match (reference, &self.s.relative) {
            (Reference::Baseline, Some(model)) => &model.interval_scale,
            _ => &self.s.interval_scale,
        };
        Ok((self.posterior(&lik, interval_scale), reference))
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
        let (lik, reference) = self.likelihood(p, baseline)?;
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
    ) -> Result<(Likelihood<'_>, Reference), EstimationError> {
        let (mut lik, reference) = self.uncorrected_likelihood(p, baseline)?;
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
    ) -> Result<(Likelihood<'_>, Reference), EstimationError> {
        let y = self.scaled(p, "precursors")?;
        match (baseline, &self.relative, &self.s.relative) {
            (Some(b), Some(rel), Some(model)) => {
                let yb = self.scaled(b, "baseline precursors")?;
                let z = &rel.basis * (&yb - &rel.mean);
                let t = self.s.terms.len();
                let mut coef = rel.coef.columns(0, t).into_owned();
                let kc = model.components;
                for (m, pos) in rel.position.iter().enumerate() {
                    for r in 0..kc {
                        let col = rel.coef.column(t + m * kc + r) * z[r];
                        let mut target = coef.column_mut(*pos);
                        target += col;
                    }
                }
                Ok((Likelihood::new(&self.s.terms, &coef, &rel.noise, &(y - yb)), Reference::Baseline))
            }
            _ => Ok((Likelihood::new(&self.s.terms, &self.coef, &self.noise, &y), Reference::Population)),
        }
    }

    /// Samples the posterior of `lik` and summarises it, intervals widened by `interval_scale`, the median clipped to 1
    /// and the interval to [0, 1].
    fn posterior(&self, lik: &Likelihood, interval_scale: &[f64; 6]) -> [LevelEstimate; 6] {
        let raw = self.posterior_raw(lik);
        let mut out = raw;
        for (d, o) in out.iter_mut().enumerate() {
            let c = interval_scale[d];
            let lo = o.level - c * (raw[d].level - raw[d].low + INTERVAL_FLOOR);
            let hi = o.level + c * (raw[d].high - raw[d].level + INTERVAL_FLOOR);
            o.level = o.level.min(1.0);
            o.low = lo.clamp(0.0, 1.0);
            o.high = hi.clamp(0.0, 1.0);
        }
        out
    }

    /// The posterior's median and 95 % credible interval, on the box [0, `LEVEL_BOX_HIGH`], neither widened nor
    /// clipped.
    fn posterior_raw(&self, lik: &Likelihood) -> [LevelEstimate; 6] {
        let mut scratch = lik.scratch();
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0xE57_1A7E);

        // Stage 1: a Halton design over the prior, plus the healthy corner.
        const PRIMES: [u64; 6] = [2, 3, 5, 7, 11, 13];
        let mut particles: Vec<([f64; 6], f64)> = (1..=2048u64)
            .map(|i| {
                let mut l = [0.0; 6];
                for d in 0..6 {
                    l[d] = halton(i, PRIMES[d]) * LEVEL_BOX_HIGH;
                }
                l
            })
            .chain(std::iter::once([0.0; 6]))
            .map(|l| {
                let ll = lik.log_lik(&l, &mut scratch);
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
            chain(lik, start, &mut scratch, &mut rng, &mut samples);
        }
        tracing::debug!(samples = samples.len(), "posterior sample");
        posterior_summary(&samples)
    }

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
                let (lik, reference) = self.uncorrected_likelihood(&c.precursors, Some(&c.baseline))?;
                if reference != Reference::Baseline {
                    return Err(EstimationError::Incompatible {
                        what: "surrogate",
                        reason: "the plane correction needs a relative model".into(),
                    });
                }
                // The unclipped median: a report's median stops at 1, which at the grid's top would read as the
                // model's error.
                Ok(self.posterior_raw(&lik)[d].level - c.levels[d])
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
        let (scale, width) = me.calibrate_one(cases, None)?;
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
            let (scale, width) = me.calibrate_one(cases, Some(()))?;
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

    /// The interval scales and the calibrated median widths of one reference (`relative` = against baselines).
    fn calibrate_one(&mut self, cases: &[Case], relative: Option<()>) -> Result<([f64; 6], [f64; 6]), EstimationError> {
        let set_scale = |me: &mut Self, s: [f64; 6]| match (relative, me.s.relative.as_mut()) {
            (Some(()), Some(r)) => r.interval_scale = s,
            _ => me.s.interval_scale = s,
        };
        let run = |me: &Self| -> Result<Vec<[LevelEstimate; 6]>, EstimationError> {
            cases.par_iter().map(|c| Ok(me.estimate_with(&c.precursors, relative.map(|_| &c.baseline))?.0)).collect()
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

/// One adaptive Metropolis chain on the box [0, LEVEL_BOX_HIGH]^6 (reflecting proposals keep the proposal symmetric):
/// per-dimension step sizes follow the chain's own spread during burn-in, then stay fixed.
fn chain(lik: &Likelihood, start: [f64; 6], scratch: &mut [f64], rng: &mut impl Rng, out: &mut Vec<[f64; 6]>) {
    let mut x = start;
    let mut ll = lik.log_lik(&x, scratch);
    let mut sd = [0.05; 6];
    let mut scale = 1.0;
    let mut accepted = 0usize;
    let mut history: Vec<[f64; 6]> = Vec::with_capacity(BURN_IN);
    for it in 0..BURN_IN + KEEP * THIN {
        let mut prop = x;
        for d in 0..6 {
            let z: f64 = StandardNormal.sample(rng);
            let mut v = x[d] + scale * sd[d] * z;
            // Reflect into [0, LEVEL_BOX_HIGH].
            for _ in 0..4 {
                if v < 0.0 {
                    v = -v;
                } else if v > LEVEL_BOX_HIGH {
                    v = 2.0 * LEVEL_BOX_HIGH - v;
                } else {
                    break;
                }
            }
            prop[d] = v.clamp(0.0, LEVEL_BOX_HIGH);
        }
        let llp = lik.log_lik(&prop, scratch);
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
        } else if (it - BURN_IN).is_multiple_of(THIN) {
            out.push(x);
        }
    }
}

/// Posterior sampling budget: chains, burn-in and kept samples per chain, thinning.
const CHAINS: usize = 3;
const BURN_IN: usize = 1200;
const KEEP: usize = 800;
const THIN: usize = 2;
