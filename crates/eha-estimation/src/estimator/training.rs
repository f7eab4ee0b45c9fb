//! The simulated cases the estimator is trained, corrected and calibrated on: detailed-model preflights of random
//! units (each with its healthy baseline), of monitored units whose faults grow, and of units on the plane grid of
//! [`PlaneCorrection`](super::PlaneCorrection); and the training set the surrogate is fitted on.
//!
//! Every simulation draws a unit from the nominal parameters and their tolerances and runs the preflight on it; the
//! setup they share is one borrowed [`Simulation`]. Each case's draws come from its own generator, seeded from the
//! caller's seed and the case's index, so the cases do not depend on how the pool schedules them.

use super::corrections::plane_axes;
use super::surrogate::transformed;
#[cfg(doc)]
use super::{Estimator, PLANE_AXES};
use super::{PLANE_FADE, PLANE_FAULTS};
use crate::error::EstimationError;
use crate::precursors::{self, Precursors};
use crate::preflight::{self, PreflightTraces};
use eha_model::{Conditions, FaultLevels, Operating, Params, Preflight, Tolerances};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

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

impl TrainingSet {
    /// The training set of simulated cases.
    pub fn from_cases(cases: &[Case]) -> Self {
        let names = transformed(&cases[0].precursors).0;
        let values = cases.iter().map(|c| transformed(&c.precursors).1).collect();
        let baselines = cases.iter().map(|c| transformed(&c.baseline).1).collect();
        TrainingSet { levels: cases.iter().map(|c| c.levels).collect(), values, baselines, names }
    }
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

/// One simulated preflight of a monitored unit ([`simulate_monitored_cases`]): the case and which faults grow.
#[derive(Debug, Clone)]
pub struct MonitoredCase {
    /// The preflight, its levels and the unit's healthy baseline.
    pub case: Case,
    /// The faults drawn over their whole range (the others are absent or small).
    pub growing: [bool; 6],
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

/// What every simulated preflight shares: the nominal unit and its tolerances (units are drawn from them), the
/// preflight sequence, and the monitoring model's expected traces of it (the precursors compare against them).
pub(crate) struct Simulation<'a> {
    /// Nominal parameters of the unit.
    pub(crate) nominal: &'a Params,
    /// Manufacturing tolerances the units' variability is drawn from.
    pub(crate) tol: &'a Tolerances,
    /// The preflight sequence run on each unit.
    pub(crate) preflight: &'a Preflight,
    /// The monitoring model's traces of that preflight.
    pub(crate) expected: &'a PreflightTraces,
}

impl Simulation<'_> {
    /// The precursors of `unit`'s preflight at `levels`, with the sensor noise of seed `noise`.
    pub(crate) fn precursors(
        &self,
        unit: &Params,
        levels: &FaultLevels,
        noise: u64,
    ) -> Result<Precursors, EstimationError> {
        let tr = preflight::run_unit(unit, levels, noise, self.preflight)?;
        precursors::compute(&tr, self.expected)
    }

    /// A unit drawn from `rng` (its variability), its healthy baseline preflight, then its check at `levels`, each
    /// with its own noise from `rng`. The baseline's noise is drawn before the check's (the other order from
    /// [`simulate_cases`]: the stored tables were measured so).
    fn baseline_then_check(&self, levels: [f64; 6], rng: &mut impl Rng) -> Result<Case, EstimationError> {
        let unit = self.nominal.with_variability(self.tol, rng.gen());
        let baseline = self.precursors(&unit, &FaultLevels::default(), rng.gen())?;
        let precursors = self.precursors(&unit, &FaultLevels::from_array(levels)?, rng.gen())?;
        Ok(Case { levels, precursors, baseline })
    }

    /// [`simulate_cases`] with this setup.
    fn cases(
        &self,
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
                let unit = self.nominal.with_variability(self.tol, rng.gen());
                let precursors = self.precursors(&unit, &FaultLevels::from_array(levels)?, rng.gen())?;
                let baseline = self.precursors(&unit, &FaultLevels::default(), rng.gen())?;
                progress();
                Ok(Case { levels, precursors, baseline })
            })
            .collect()
    }

    /// [`simulate_monitored_cases`] with this setup.
    fn monitored_cases(
        &self,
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
                let case = self.baseline_then_check(levels, &mut rng)?;
                progress();
                Ok(MonitoredCase { case, growing })
            })
            .collect()
    }

    /// [`simulate_plane_cases`] with this setup.
    fn plane_cases(
        &self,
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
                let case = self.baseline_then_check(levels, &mut rng)?;
                progress();
                Ok((node, case))
            })
            .collect()
    }
}

/// Simulates `n` preflights of random units on all cores: fault levels from [`random_levels`] (absent with
/// probability `p_zero`), unit variability and noise all drawn from `seed`, plus each unit's healthy baseline
/// preflight. `progress` is called once per case.
#[allow(
    clippy::too_many_arguments,
    reason = "a public signature other crates call; the setup is one `Simulation` inside"
)]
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
    Simulation { nominal, tol, preflight, expected }.cases(n, seed, p_zero, progress)
}

/// Simulates `n` preflights of monitored units on all cores, with the levels a unit goes through in its life (close
/// to `eha evaluate-rul`'s trajectories, which grow one, two or three faults with probabilities 0.5 / 0.3 / 0.2): one
/// to three faults growing (uniform on [0, 1]; one with probability 1/2, two 1/3, three 1/6), each other fault absent
/// or, with probability 1/2, uniform under 0.15. Unit variability and noise are drawn
/// from `seed`; each unit's healthy baseline is its own noise draw. `progress` is called once per case.
pub fn simulate_monitored_cases(
    nominal: &Params,
    tol: &Tolerances,
    preflight: &Preflight,
    expected: &PreflightTraces,
    n: usize,
    seed: u64,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<MonitoredCase>, EstimationError> {
    Simulation { nominal, tol, preflight, expected }.monitored_cases(n, seed, progress)
}

/// Simulates `units` units at each node of the plane grid ([`PLANE_AXES`] on [`PLANE_FAULTS`]) on all cores, for
/// [`Estimator::correct_plane`]: node index and case, the other faults each absent or, with probability 1/2, uniform
/// under `PLANE_FADE[0]`; unit variability and noise drawn from `seed`, each unit's healthy baseline its own noise
/// draw (before the check's, as in [`simulate_monitored_cases`]). `progress` is called once per case.
pub fn simulate_plane_cases(
    nominal: &Params,
    tol: &Tolerances,
    preflight: &Preflight,
    expected: &PreflightTraces,
    units: usize,
    seed: u64,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<(usize, Case)>, EstimationError> {
    Simulation { nominal, tol, preflight, expected }.plane_cases(units, seed, progress)
}

/// One simulated check across the operating envelope ([`simulate_condition_cases`]): the case (its check and its
/// unit's healthy baseline, each against the monitoring model at what the conditions' sensors read) and the
/// conditions both were measured at.
#[derive(Debug, Clone)]
pub struct ConditionCase {
    /// The check, its levels and the unit's baseline.
    pub case: Case,
    /// The check's measured conditions.
    pub at: Conditions,
    /// The baseline's measured conditions.
    pub baseline_at: Conditions,
}

/// The precursors of `unit` with `levels` checked at the true conditions `truth`: the plant at the truth, the
/// monitoring model at what the conditions' sensors read (seeded by `noise`, as the sensor noise), which it returns.
#[allow(clippy::too_many_arguments)]
pub fn check_at_conditions(
    operating: &Operating,
    nominal: &Params,
    unit: &Params,
    levels: &FaultLevels,
    truth: &Conditions,
    noise: u64,
    pf: &Preflight,
) -> Result<(Precursors, Conditions), EstimationError> {
    let traces = preflight::run_unit(&operating.params_at(unit, truth)?, levels, noise, pf)?;
    let read = operating.measure(truth, noise);
    let expected = preflight::run_monitor(&operating.params_at(nominal, &read)?, pf)?;
    Ok((precursors::compute(&traces, &expected)?, read))
}

/// Simulates `n` checks of random units across the envelope of `operating` on all cores: levels from
/// [`random_levels`] (absent with probability `p_zero`), the check's true conditions uniform over the envelope, the
/// baseline's over the temperatures a baseline may be taken at (and the envelope's supplies), unit variability and noise drawn from `seed`. `progress` is called once per case.
#[allow(clippy::too_many_arguments)]
pub fn simulate_condition_cases(
    nominal: &Params,
    tol: &Tolerances,
    preflight: &Preflight,
    operating: &Operating,
    n: usize,
    seed: u64,
    p_zero: f64,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<ConditionCase>, EstimationError> {
    let env = operating.envelope;
    (0..n as u64)
        .into_par_iter()
        .map(|i| {
            let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed.wrapping_mul(11_000_027).wrapping_add(i));
            let levels = random_levels(&mut rng, p_zero);
            let unit = nominal.with_variability(tol, rng.gen());
            let mut draw = |(lo, hi): (f64, f64)| Conditions {
                oil_temperature_c: rng.gen_range(lo..=hi),
                supply_ratio: rng.gen_range(env.supply_min..=env.supply_max),
            };
            let c = draw((env.oil_temperature_min_c, env.oil_temperature_max_c));
            let cb = draw((env.baseline_temperature_min_c, env.baseline_temperature_max_c));
            let (n1, n2) = (rng.gen(), rng.gen());
            let faults = FaultLevels::from_array(levels)?;
            let (precursors, at) = check_at_conditions(operating, nominal, &unit, &faults, &c, n1, preflight)?;
            let (baseline, baseline_at) =
                check_at_conditions(operating, nominal, &unit, &FaultLevels::default(), &cb, n2, preflight)?;
            progress();
            Ok(ConditionCase { case: Case { levels, precursors, baseline }, at, baseline_at })
        })
        .collect()
}
