//! Cross-talk of the estimates on one unit: where the precursors trade two faults (a ridge of the likelihood), the
//! estimator's error on one unit slides along that ridge as the unit wears, and the reading of a fault that truly
//! stays put drifts with it. On `eha evaluate-rul --trace`, while jack friction grows beside a constant land-corner
//! rounding, the change of jack friction's error from its start of life follows the drift of the rounding's estimate
//! closely, in the same direction (rounding takes off the seals' signature that more friction puts on, so the two
//! read low together); the figures are in docs/validation/identification.md.
//!
//! [`CrossTalkSlope::measure`] measures that slope on simulated units, each estimated against its own baseline at an
//! early check (the fault low) and a later one (the fault higher, every other fault the same): the regression of
//! the change of the fault's error on the drift of the other's estimate, with the change of the fault's true level
//! beside it (the estimator's mean error moves with the level too). The remaining-life trend subtracts
//! `slope × drift` from the fault's estimates while the other fault's own trend says it is not moving
//! (`eha_rul::CrossTalk`). Pure: no I/O.

use crate::error::EstimationError;
use crate::estimator::{quiescent_levels, Case, Estimator, Simulation};
use crate::preflight::PreflightTraces;
use eha_model::{Fault, FaultLevels, Params, Preflight, Tolerances};
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The pairs measured: (the fault whose error is carried, the fault whose drift carries it). Jack friction beside
/// the land corners' rounding: the one pair the precursors trade (`corner_jack_probe`, README).
pub const CROSS_TALK_PAIRS: [(Fault, Fault); 1] = [(Fault::JackFriction, Fault::CornerRadius)];

/// Fewest units for a slope.
pub const CROSS_TALK_MIN_CASES: usize = 20;

/// One simulated unit for [`CrossTalkSlope::measure`]: its baseline, an early and a later check.
#[derive(Debug, Clone)]
pub struct DriftCase {
    /// The pair's index in [`CROSS_TALK_PAIRS`].
    pub pair: usize,
    /// The early check (levels, precursors, the unit's baseline).
    pub early: Case,
    /// The later check of the same unit against the same baseline: only the pair's first fault has moved.
    pub late: Case,
}

/// Simulates `n` units on all cores, cycling through [`CROSS_TALK_PAIRS`]: every fault absent or, with probability
/// 1/2, uniform under 0.15 (a monitored unit's quiescent faults, as in `simulate_monitored_cases`), the pair's first
/// fault uniform on [0, 0.2] at the early check (a life's start in `eha evaluate-rul`) and on [that, 1] at the later
/// one. Unit variability and each preflight's noise from `seed`. `progress` is called once per unit.
pub fn simulate_drift_cases(
    nominal: &Params,
    tol: &Tolerances,
    preflight: &Preflight,
    expected: &PreflightTraces,
    n: usize,
    seed: u64,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<DriftCase>, EstimationError> {
    let sim = Simulation { nominal, tol, preflight, expected };
    (0..n as u64)
        .into_par_iter()
        .map(|i| {
            let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed.wrapping_mul(9_000_011).wrapping_add(i));
            let pair = i as usize % CROSS_TALK_PAIRS.len();
            let d = CROSS_TALK_PAIRS[pair].0.index();
            let mut early = quiescent_levels(&mut rng, 0.15);
            early[d] = rng.gen_range(0.0..0.2);
            let mut late = early;
            late[d] = rng.gen_range(early[d]..1.0);
            let unit = nominal.with_variability(tol, rng.gen());
            let run = |levels: [f64; 6], noise: u64| sim.precursors(&unit, &FaultLevels::from_array(levels)?, noise);
            let baseline = run([0.0; 6], rng.gen())?;
            let (p_early, p_late) = (run(early, rng.gen())?, run(late, rng.gen())?);
            progress();
            Ok(DriftCase {
                pair,
                early: Case { levels: early, precursors: p_early, baseline: baseline.clone() },
                late: Case { levels: late, precursors: p_late, baseline },
            })
        })
        .collect()
}

/// The measured cross-talk of one pair.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CrossTalkSlope {
    /// The fault whose error is carried (its name, `Fault::as_str`).
    pub fault: String,
    /// The fault whose estimate's drift carries it (its name).
    pub other: String,
    /// Change of `fault`'s error per unit of `other`'s drift (severity per severity).
    pub slope: f64,
    /// Correlation of the change of `fault`'s error with `other`'s drift.
    pub correlation: f64,
    /// Units measured.
    pub cases: usize,
}

impl CrossTalkSlope {
    /// Measures every pair of [`CROSS_TALK_PAIRS`] on `cases`, each unit's two checks estimated against its
    /// baseline: the least-squares fit of `Δerror = a + b·Δtruth + slope·drift`. A pair with fewer than
    /// [`CROSS_TALK_MIN_CASES`] units is an error.
    pub fn measure(est: &Estimator, cases: &[DriftCase]) -> Result<Vec<CrossTalkSlope>, EstimationError> {
        let rows: Vec<(usize, f64, f64, f64)> = cases
            .par_iter()
            .map(|c| {
                let (f, o) = CROSS_TALK_PAIRS[c.pair];
                let (e1, _) = est.estimate_with(&c.early.precursors, Some(&c.early.baseline))?;
                let (e2, _) = est.estimate_with(&c.late.precursors, Some(&c.late.baseline))?;
                let (f, o) = (f.index(), o.index());
                let d_err = (e2[f].level - c.late.levels[f]) - (e1[f].level - c.early.levels[f]);
                Ok((c.pair, c.late.levels[f] - c.early.levels[f], e2[o].level - e1[o].level, d_err))
            })
            .collect::<Result<_, EstimationError>>()?;
        CROSS_TALK_PAIRS
            .iter()
            .enumerate()
            .map(|(p, &(fault, other))| {
                let mine: Vec<_> = rows.iter().filter(|r| r.0 == p).collect();
                if mine.len() < CROSS_TALK_MIN_CASES {
                    return Err(EstimationError::OutOfRange {
                        field: format!("cross-talk units of {} / {}", fault.as_str(), other.as_str()),
                        value: mine.len() as f64,
                        reason: format!("at least {CROSS_TALK_MIN_CASES}"),
                    });
                }
                let points: Vec<[f64; 3]> = mine.iter().map(|r| [r.1, r.2, r.3]).collect();
                let (slope, correlation) = fit_slope(&points).ok_or_else(|| EstimationError::OutOfRange {
                    field: format!("cross-talk of {} / {}", fault.as_str(), other.as_str()),
                    value: mine.len() as f64,
                    reason: "the drifts do not vary: no slope to fit".into(),
                })?;
                Ok(CrossTalkSlope {
                    fault: fault.as_str().to_owned(),
                    other: other.as_str().to_owned(),
                    slope,
                    correlation,
                    cases: mine.len(),
                })
            })
            .collect()
    }
}

/// The least-squares fit of `Δerror = a + b·Δtruth + slope·drift` over `points` (`[Δtruth, drift, Δerror]`): the
/// slope, and the plain correlation of `Δerror` with `drift`. None when the design is singular (the drifts or the
/// true changes do not vary).
pub fn fit_slope(points: &[[f64; 3]]) -> Option<(f64, f64)> {
    let (mut a, mut b) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
    for p in points {
        let x = Vector3::new(1.0, p[0], p[1]);
        a += x * x.transpose();
        b += x * p[2];
    }
    // A singular design has a zero (or round-off) pivot: refuse it rather than return a huge slope.
    if a.determinant().abs() <= 1e-12 * a.norm().powi(3) {
        return None;
    }
    let w = a.lu().solve(&b)?;
    let n = points.len() as f64;
    let (mx, my) = (points.iter().map(|p| p[1]).sum::<f64>() / n, points.iter().map(|p| p[2]).sum::<f64>() / n);
    let (sxy, sxx, syy) = points.iter().fold((0.0, 0.0, 0.0), |(sxy, sxx, syy), p| {
        (sxy + (p[1] - mx) * (p[2] - my), sxx + (p[1] - mx).powi(2), syy + (p[2] - my).powi(2))
    });
    let correlation = if sxx > 0.0 && syy > 0.0 { sxy / (sxx * syy).sqrt() } else { 0.0 };
    Some((w[2], correlation))
}

#[cfg(test)]
mod tests {
    use super::fit_slope;
    use rand::{Rng, SeedableRng};

    /// A change of error made of a level effect, a cross-talk of slope 3 and noise: the fit finds the slope (not the
    /// plain regression on the drift alone, which the level effect, correlated with the drift here, would bias).
    #[test]
    fn the_fit_separates_the_cross_talk_from_the_level_effect() {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
        let points: Vec<[f64; 3]> = (0..400)
            .map(|_| {
                let dt: f64 = rng.gen_range(0.0..0.9);
                let drift = -0.01 * dt + rng.gen_range(-0.01..0.01);
                [dt, drift, -0.05 * dt + 3.0 * drift + rng.gen_range(-0.003..0.003)]
            })
            .collect();
        let (slope, corr) = fit_slope(&points).expect("a regular design");
        assert!((slope - 3.0).abs() < 0.1, "slope {slope}");
        assert!(corr > 0.8, "correlation {corr}");
    }

    #[test]
    fn drifts_that_do_not_vary_give_no_slope() {
        let points: Vec<[f64; 3]> = (0..50).map(|i| [i as f64 / 50.0, 0.0, 0.01 * i as f64]).collect();
        assert_eq!(fit_slope(&points), None);
    }
}
