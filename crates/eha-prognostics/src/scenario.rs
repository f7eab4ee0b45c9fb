//! Simulated run-to-failure trajectories, what `eha evaluate-rul` scores the chain on.
//!
//! A trajectory is one unit (its own manufacturing variability) with one to three of the faults the checks resolve
//! growing, each by its own [`Law`], until the first of them reaches 1 (the true end of life):
//! - `linear`: constant rate from a random initial level in [0, 0.2];
//! - `exponential`: `L0 + (1 − L0)(e^{k t/T} − 1)/(e^k − 1)`, curvature `k` in [1, 3];
//! - `rate_change`: linear, the rate multiplied by a factor in [0.5, 3] at 30–70 % of the fault's life.
//!
//! Each fault's life is drawn in [100, 400] flight cycles; the other faults stay at constant random levels (the two
//! the checks do not resolve up to 0.3, the others up to 0.15 or 0). A check every `life / checks` cycles. Healthy
//! trajectories (nothing grows) measure false alarms. Everything comes from the caller's seeded generator.
//!
//! Besides these smooth runs to failure, [`draw_scenario`] draws what operation brings ([`Class`]): damage that
//! jumps then wears, a recorded repair mid-life, a unit first seen already worn (under each baseline policy), a
//! check disturbed once, a fault that stops growing.

use eha_estimation::estimator::Estimator;
use eha_model::Fault;
use eha_rul::metrics::{wilson_interval, Profile};
use eha_rul::peers::Peer;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A growing fault's law, written in the trace as data: `{"kind": "linear"}`, `{"kind": "exponential", "k": 3.0}`,
/// `{"kind": "rate_change", "at": 0.4, "factor": 2.5}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Law {
    /// Constant rate.
    Linear,
    /// Exponential of curvature `k` over the fault's life.
    Exponential {
        /// Curvature.
        k: f64,
    },
    /// Linear, the rate multiplied by `factor` at the fraction `at` of the fault's life.
    RateChange {
        /// Fraction of the life where the rate changes.
        at: f64,
        /// Factor of the rate after the change.
        factor: f64,
    },
    /// Steady at the initial level, a jump of `size` at the fraction `at` of the life (a contamination event, a
    /// chipped land), then linear wear to 1.
    Jump {
        /// Fraction of the life where the level jumps.
        at: f64,
        /// The jump, severity.
        size: f64,
    },
    /// Linear up to `before` at the fraction `at` of the life, where a recorded repair clears the fault; then linear
    /// from 0 to 1 at the end of the life.
    Repaired {
        /// Fraction of the life of the repair.
        at: f64,
        /// The level just before the repair, severity.
        before: f64,
    },
    /// Linear as toward 1 at the end of the life, but stopping at the fraction `at` of it and staying there: the
    /// fault never reaches its limit.
    Stops {
        /// Fraction of the life where the growth stops.
        at: f64,
    },
}

impl Law {
    /// The law's name (`linear`, `exponential`, `rate_change`).
    pub fn name(&self) -> &'static str {
        match self {
            Law::Linear => "linear",
            Law::Exponential { .. } => "exponential",
            Law::RateChange { .. } => "rate_change",
            Law::Jump { .. } => "jump",
            Law::Repaired { .. } => "repaired",
            Law::Stops { .. } => "stops",
        }
    }

    /// Level at cycle `t` of a fault starting at `l0` and reaching 1 at `life`.
    pub fn level(&self, l0: f64, life: f64, t: f64) -> f64 {
        let x = (t / life).max(0.0);
        let v = match *self {
            Law::Linear => l0 + (1.0 - l0) * x,
            Law::Exponential { k } => l0 + (1.0 - l0) * (k * x).exp_m1() / k.exp_m1(),
            Law::RateChange { at, factor } => {
                // r1·at + r2·(1 − at) = 1 − l0 with r2 = factor·r1 (in units of the life).
                let r1 = (1.0 - l0) / (at + factor * (1.0 - at));
                l0 + if x <= at { r1 * x } else { r1 * at + factor * r1 * (x - at) }
            }
            Law::Jump { at, .. } if x < at => l0,
            Law::Jump { at, size } => l0 + size + (1.0 - l0 - size) * (x - at) / (1.0 - at),
            Law::Repaired { at, before } if x < at => l0 + (before - l0) * x / at,
            Law::Repaired { at, .. } => (x - at) / (1.0 - at),
            Law::Stops { at } => l0 + (1.0 - l0) * x.min(at),
        };
        v.clamp(0.0, 1.0)
    }
}

/// One growing fault of a trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Growth {
    /// The fault.
    pub fault: Fault,
    /// Its law.
    pub law: Law,
    /// Its level at cycle 0, severity.
    pub l0: f64,
    /// Flight cycles until it reaches 1.
    pub life: f64,
}

impl Growth {
    /// The cycle where the fault would reach 1 if the law as it stands at cycle `t` went on: its true life, except
    /// for a change of rate still to come, which is unknowable at `t` (the rate before it continues).
    pub fn foreseeable_life(&self, t: f64) -> f64 {
        match self.law {
            // The rate before the change, r1 = (1 − l0) / (at + factor·(1 − at)) per life, reaches 1 after
            // (at + factor·(1 − at)) lives.
            Law::RateChange { at, factor } if at * self.life > t => self.life * (at + factor * (1.0 - at)),
            // Before a jump the fault is steady: nothing says it will ever reach its limit.
            Law::Jump { at, .. } if at * self.life > t => f64::INFINITY,
            // Before a repair, the rate that brings it to `before` at the repair continues.
            Law::Repaired { at, before } if at * self.life > t => {
                self.life * at * (1.0 - self.l0) / (before - self.l0).max(1e-9)
            }
            Law::Stops { at } if at * self.life <= t => f64::INFINITY,
            _ => self.life,
        }
    }
}

/// One simulated unit's run to failure (or healthy life).
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// The unit's manufacturing and noise seed.
    pub unit_seed: u64,
    /// Each fault's constant level (canonical order, severity), where it does not grow.
    pub base: [f64; 6],
    /// The growing faults.
    pub growing: Vec<Growth>,
    /// True end of life, flight cycles; +∞ when nothing grows.
    pub eol: f64,
    /// Flight cycles between checks.
    pub step: f64,
    /// What kind of trajectory it is.
    pub class: Class,
    /// A first-seen-worn unit's baseline policy (no acceptance baseline); None: the run's reference.
    pub policy: Option<crate::BaselinePolicy>,
    /// Flight cycle of a recorded repair (the chain's unit starts a new life at the first check from it).
    pub repair: Option<f64>,
    /// One check disturbed by a transient (its preflight sees a fault higher than it is).
    pub disturbance: Option<Disturbance>,
    /// Flight cycle from which the predictions are scored (the jump, the repair; 0).
    pub score_from: f64,
    /// Flight cycle where the growth stops (class `stops_growing`): from then on a remaining-life alarm is false.
    pub stop: Option<f64>,
}

/// One check whose preflight sees a fault `extra` higher than it is (a cold-soaked seal, a particle passing).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disturbance {
    /// The check's index in the trajectory (from 0).
    pub check: u64,
    /// The fault.
    pub fault: Fault,
    /// How much higher, severity.
    pub extra: f64,
}

/// The classes of trajectories `eha evaluate-rul` scores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Class {
    /// One to three faults growing smoothly to failure ([`draw`]).
    Smooth,
    /// Nothing grows ([`draw`] with `healthy`).
    Healthy,
    /// One fault steady, then a jump of 0.1 to 0.5 at 30–60 % of its life, then linear wear to 1 ([`Law::Jump`]);
    /// scored from the jump.
    AbruptDamage,
    /// One fault growing to 0.4–0.8, repaired (recorded) at 30–60 % of the life, then growing from 0 to 1
    /// ([`Law::Repaired`]); scored from the repair.
    Maintenance,
    /// One or two faults growing linearly from 0.25–0.5 at the first check, with no acceptance baseline: under
    /// `first_healthy_check`.
    FirstSeenWornHealthyCheck,
    /// The same, the unit asserted new (`first_check`).
    FirstSeenWornFirstCheck,
    /// The same, no baseline (`none`).
    FirstSeenWornNoBaseline,
    /// A smooth trajectory one of whose checks, at 30–80 % of the life, sees a fault 0.2–0.4 higher than it is.
    Intermittent,
    /// One fault growing linearly, stopping at 30–60 % of the way to 1 ([`Law::Stops`]); never fails.
    StopsGrowing,
}

impl Class {
    /// The operational classes, in the order they are reported.
    pub const SCENARIOS: [Class; 7] = [
        Class::AbruptDamage,
        Class::Maintenance,
        Class::FirstSeenWornHealthyCheck,
        Class::FirstSeenWornFirstCheck,
        Class::FirstSeenWornNoBaseline,
        Class::Intermittent,
        Class::StopsGrowing,
    ];

    /// The class's name (`abrupt_damage`, `first_seen_worn_first_check`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            Class::Smooth => "smooth",
            Class::Healthy => "healthy",
            Class::AbruptDamage => "abrupt_damage",
            Class::Maintenance => "maintenance",
            Class::FirstSeenWornHealthyCheck => "first_seen_worn_first_healthy_check",
            Class::FirstSeenWornFirstCheck => "first_seen_worn_first_check",
            Class::FirstSeenWornNoBaseline => "first_seen_worn_no_baseline",
            Class::Intermittent => "intermittent",
            Class::StopsGrowing => "stops_growing",
        }
    }
}

impl Trajectory {
    /// Each fault's true level at cycle `t`, severity.
    pub fn levels(&self, t: f64) -> [f64; 6] {
        let mut l = self.base;
        for g in &self.growing {
            l[g.fault.index()] = g.law.level(g.l0, g.life, t);
        }
        l
    }

    /// The end of life a clairvoyant predictor would give at cycle `t`: it knows every growing fault's law and
    /// parameters, but not a change of rate still to come ([`Growth::foreseeable_life`]).
    pub fn foreseeable_eol(&self, t: f64) -> f64 {
        self.growing.iter().map(|g| g.foreseeable_life(t)).fold(f64::INFINITY, f64::min)
    }

    /// The growing fault that reaches its limit first (it sets the end of life); None when nothing grows.
    pub fn first_to_fail(&self) -> Option<&Growth> {
        self.growing.iter().min_by(|a, b| a.life.total_cmp(&b.life))
    }
}

/// Draws one trajectory (module documentation): `healthy` ones grow nothing; `checks` per life set the step.
pub fn draw(rng: &mut impl Rng, est: &Estimator, healthy: bool, checks: usize) -> Trajectory {
    let resolvable: Vec<Fault> = Fault::ALL.iter().copied().filter(|f| est.identifiable(*f)).collect();
    let mut base = [0.0; 6];
    for f in Fault::ALL {
        base[f.index()] = if !est.identifiable(f) {
            rng.gen_range(0.0..0.3)
        } else if rng.gen_bool(0.5) {
            rng.gen_range(0.0..0.15)
        } else {
            0.0
        };
    }
    let mut growing = Vec::new();
    if !healthy {
        let n = match rng.gen_range(0.0..1.0) {
            x if x < 0.5 => 1,
            x if x < 0.8 => 2,
            _ => 3,
        }
        .min(resolvable.len());
        let mut pool = resolvable.clone();
        for _ in 0..n {
            let fault = pool.remove(rng.gen_range(0..pool.len()));
            let law = match rng.gen_range(0..3) {
                0 => Law::Linear,
                1 => Law::Exponential { k: rng.gen_range(1.0..3.0) },
                _ => Law::RateChange {
                    at: rng.gen_range(0.3..0.7),
                    factor: (rng.gen_range(0.5f64.ln()..3f64.ln())).exp(),
                },
            };
            growing.push(Growth { fault, law, l0: rng.gen_range(0.0..0.2), life: rng.gen_range(100.0..400.0) });
        }
    }
    let eol = growing.iter().map(|g| g.life).fold(f64::INFINITY, f64::min);
    let span = if eol.is_finite() { eol } else { 250.0 };
    Trajectory {
        unit_seed: rng.gen(),
        base,
        growing,
        eol,
        step: (span / checks as f64).max(1.0).round(),
        class: if healthy { Class::Healthy } else { Class::Smooth },
        policy: None,
        repair: None,
        disturbance: None,
        score_from: 0.0,
        stop: None,
    }
}

/// Draws one trajectory of an operational class ([`Class`]; [`Class::Smooth`] and [`Class::Healthy`] as [`draw`]),
/// `checks` checks over its life.
pub fn draw_scenario(rng: &mut impl Rng, est: &Estimator, class: Class, checks: usize) -> Trajectory {
    let mut t = draw(rng, est, class == Class::Healthy, checks);
    t.class = class;
    let resolvable: Vec<Fault> = Fault::ALL.iter().copied().filter(|f| est.identifiable(*f)).collect();
    let pick = |rng: &mut dyn rand::RngCore| resolvable[rng.gen_range(0..resolvable.len())];
    let life = rng.gen_range(100.0..400.0);
    let one = |fault: Fault, law: Law, l0: f64| vec![Growth { fault, law, l0, life }];
    match class {
        Class::Smooth | Class::Healthy => return t,
        Class::AbruptDamage => {
            let (at, size) = (rng.gen_range(0.3..0.6), rng.gen_range(0.1..0.5));
            t.growing = one(pick(rng), Law::Jump { at, size }, rng.gen_range(0.0..0.1));
            t.score_from = at * life;
        }
        Class::Maintenance => {
            let (at, before) = (rng.gen_range(0.3..0.6), rng.gen_range(0.4..0.8));
            t.growing = one(pick(rng), Law::Repaired { at, before }, rng.gen_range(0.0..0.1));
            t.repair = Some(at * life);
            t.score_from = at * life;
        }
        Class::FirstSeenWornHealthyCheck | Class::FirstSeenWornFirstCheck | Class::FirstSeenWornNoBaseline => {
            let n = if rng.gen_bool(0.7) { 1 } else { 2.min(resolvable.len()) };
            let mut pool = resolvable.clone();
            t.growing = (0..n)
                .map(|i| Growth {
                    fault: pool.remove(rng.gen_range(0..pool.len())),
                    law: Law::Linear,
                    l0: rng.gen_range(0.25..0.5),
                    life: if i == 0 { life } else { rng.gen_range(100.0..400.0) },
                })
                .collect();
            t.policy = Some(match class {
                Class::FirstSeenWornHealthyCheck => crate::BaselinePolicy::FirstHealthyCheck,
                Class::FirstSeenWornFirstCheck => crate::BaselinePolicy::FirstCheck,
                _ => crate::BaselinePolicy::None,
            });
        }
        Class::Intermittent => {
            let k = (rng.gen_range(0.3..0.8) * checks as f64) as u64;
            t.disturbance = Some(Disturbance { check: k, fault: pick(rng), extra: rng.gen_range(0.2..0.4) });
            return t;
        }
        Class::StopsGrowing => {
            let at = rng.gen_range(0.3..0.6);
            t.growing = one(pick(rng), Law::Stops { at }, rng.gen_range(0.0..0.2));
            t.stop = Some(at * life);
            t.eol = f64::INFINITY;
            t.step = (life / checks as f64).max(1.0).round();
            return t;
        }
    }
    t.eol = t.growing.iter().map(|g| g.life).fold(f64::INFINITY, f64::min);
    t.step = (t.eol / checks as f64).max(1.0).round();
    t
}

/// Two-sided 95 % normal quantile, for the Wilson interval of a pass fraction.
const WILSON_Z95: f64 = 1.959_964;

/// One trajectory run through the chain.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The trajectory.
    pub traj: Trajectory,
    /// Its predictions, for the Saxena metrics.
    pub profile: Profile,
    /// Each peer's point predictions at the same checks on the same estimates ([`eha_rul::peers`], in the order
    /// of [`Peer::ALL`]; a prediction's single draw is the peer's remaining life).
    pub peers: Vec<Profile>,
    /// Checks whose remaining life raised caution or warning (on healthy trajectories: false alarms).
    pub rul_alarms: usize,
    /// Checks with a remaining life.
    pub with_rul: usize,
    /// Checks run.
    pub checks: usize,
    /// Predictions whose 90 % interval holds the true remaining life.
    pub covered: usize,
    /// Each check's estimate of each growing fault: (fault, true level, estimated level), severity.
    pub errors: Vec<(Fault, f64, f64)>,
    /// The confirmed changes of level the chain reported over the run: fault and flight cycle.
    pub breaks: Vec<(Fault, f64)>,
    /// Checks after a fault stopped growing (class `stops_growing`, from ten checks after the stop) and those of
    /// them whose remaining life raised caution or warning.
    pub after_stop: (usize, usize),
}

/// The α-λ scores of a group at one λ.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LambdaScore {
    /// Share of trajectories whose median prediction at λ is within α of the true remaining life.
    pub alpha_lambda_median: f64,
    /// Its 95 % Wilson interval (the scatter of a finite set).
    pub alpha_lambda_median_wilson95: (f64, f64),
    /// Share whose prediction puts at least β of its mass within α.
    pub alpha_lambda_mass: f64,
    /// Share a clairvoyant predictor passes at the same prediction times (it knows every law but not a change of
    /// rate still to come: the ceiling the past sets).
    pub alpha_lambda_clairvoyant: f64,
    /// Share each peer predictor passes at the same prediction times on the same estimates, by name
    /// ([`Peer::as_str`]).
    pub alpha_lambda_peers: BTreeMap<&'static str, f64>,
    /// Median relative accuracy at λ.
    pub relative_accuracy_median: f64,
}

/// The scores of a group of trajectories.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroupScore {
    /// Trajectories in the group.
    pub trajectories: usize,
    /// At λ = 0.5.
    #[serde(rename = "lambda_0.5")]
    pub lambda_half: LambdaScore,
    /// At λ = 0.75.
    #[serde(rename = "lambda_0.75")]
    pub lambda_three_quarters: LambdaScore,
    /// Median prognostic horizon, fraction of the life.
    pub horizon_over_life_median: f64,
    /// Median stable prognostic horizon, fraction of the life.
    pub stable_horizon_over_life_median: f64,
    /// Median convergence, fraction of the life.
    pub convergence_over_life_median: f64,
    /// Median time of the first prediction, fraction of the life.
    pub first_prediction_over_life_median: f64,
    /// Share of predictions whose 90 % interval holds the true remaining life.
    pub interval_coverage: f64,
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Scores a group of trajectories with the Saxena metrics at α and β.
pub fn score(runs: &[&Outcome], alpha: f64, beta: f64) -> GroupScore {
    let n = runs.len();
    let at = |lambda: f64| {
        let tests: Vec<_> = runs.iter().map(|r| r.profile.alpha_lambda(lambda, alpha, beta)).collect();
        let pass_m = tests.iter().filter(|t| t.is_some_and(|t| t.pass_median)).count();
        let pass_p = tests.iter().filter(|t| t.is_some_and(|t| t.pass_mass)).count();
        // The clairvoyant predictor at the same prediction time: what no method can foresee (changes of rate still
        // to come) sets the ceiling. A trajectory without a test counts as failed, as for the chain.
        let pass_c = runs
            .iter()
            .zip(&tests)
            .filter(|(r, t)| t.is_some_and(|t| (r.traj.foreseeable_eol(t.t) - r.traj.eol).abs() <= alpha * t.true_rul))
            .count();
        let mut ra: Vec<f64> = tests.iter().map(|t| t.map_or(f64::NEG_INFINITY, |t| t.relative_accuracy)).collect();
        // The peers at the same checks (their profiles' prediction times are the chain's).
        let alpha_lambda_peers = Peer::ALL
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let pass = runs
                    .iter()
                    .filter(|r| {
                        r.peers.get(i).and_then(|q| q.alpha_lambda(lambda, alpha, beta)).is_some_and(|t| t.pass_median)
                    })
                    .count();
                (p.as_str(), pass as f64 / n.max(1) as f64)
            })
            .collect();
        LambdaScore {
            alpha_lambda_peers,
            alpha_lambda_median: pass_m as f64 / n.max(1) as f64,
            alpha_lambda_median_wilson95: wilson_interval(pass_m, n, WILSON_Z95),
            alpha_lambda_mass: pass_p as f64 / n.max(1) as f64,
            alpha_lambda_clairvoyant: pass_c as f64 / n.max(1) as f64,
            relative_accuracy_median: median(&mut ra),
        }
    };
    let mut ph: Vec<f64> = runs.iter().map(|r| r.profile.horizon(alpha).first / r.profile.t_eol).collect();
    let mut phs: Vec<f64> = runs.iter().map(|r| r.profile.horizon(alpha).stable / r.profile.t_eol).collect();
    let mut conv: Vec<f64> = runs.iter().filter_map(|r| r.profile.convergence()).collect();
    let mut tp: Vec<f64> =
        runs.iter().map(|r| r.profile.predictions.first().map_or(f64::NAN, |p| p.t / r.profile.t_eol)).collect();
    let preds: usize = runs.iter().map(|r| r.profile.predictions.iter().filter(|p| !p.draws.is_empty()).count()).sum();
    let covered: usize = runs.iter().map(|r| r.covered).sum();
    GroupScore {
        trajectories: n,
        lambda_half: at(0.5),
        lambda_three_quarters: at(0.75),
        horizon_over_life_median: median(&mut ph),
        stable_horizon_over_life_median: median(&mut phs),
        convergence_over_life_median: median(&mut conv),
        first_prediction_over_life_median: median(&mut tp),
        interval_coverage: covered as f64 / preds.max(1) as f64,
    }
}

/// The estimator's error on one fault's growing estimates over a tenth of the true level.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ErrorBin {
    /// The tenth of the true level, severity.
    pub level: [f64; 2],
    /// Estimates in it.
    pub n: usize,
    /// Mean error (the bias, which a trend reads as a change of rate when it varies with the level), severity.
    pub mean: Option<f64>,
    /// Root-mean-square error, severity.
    pub rms: Option<f64>,
}

/// The estimator's error on the growing faults of `runs`, by fault and tenth of the true level.
pub fn error_by_level(runs: &[&Outcome]) -> BTreeMap<&'static str, Vec<ErrorBin>> {
    let mut bins: BTreeMap<&'static str, [(usize, f64, f64); 10]> = BTreeMap::new();
    for &(fault, truth, est) in runs.iter().flat_map(|r| &r.errors) {
        let b = &mut bins.entry(fault.as_str()).or_insert([(0, 0.0, 0.0); 10])[((truth * 10.0) as usize).min(9)];
        b.0 += 1;
        b.1 += est - truth;
        b.2 += (est - truth).powi(2);
    }
    bins.into_iter()
        .map(|(name, b)| {
            let rows = b
                .iter()
                .enumerate()
                .map(|(i, (n, s, s2))| {
                    let n_f = (*n).max(1) as f64;
                    ErrorBin {
                        level: [i as f64 / 10.0, (i + 1) as f64 / 10.0],
                        n: *n,
                        mean: (*n > 0).then(|| s / n_f),
                        rms: (*n > 0).then(|| (s2 / n_f).sqrt()),
                    }
                })
                .collect();
            (name, rows)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A law seen before its change of rate, extrapolated from two of its levels, reaches 1 at the foreseeable
    /// life; after the change, or for a law without one, that is the true life.
    #[test]
    fn the_foreseeable_life_extrapolates_the_rate_before_a_change_still_to_come() {
        let law = Law::RateChange { at: 0.4, factor: 2.0 };
        let g = Growth { fault: Fault::JackFriction, law, l0: 0.1, life: 200.0 };
        // Before the change (at 80 cycles): the rate from two levels before it.
        let (t1, t2) = (20.0, 60.0);
        let rate = (law.level(g.l0, g.life, t2) - law.level(g.l0, g.life, t1)) / (t2 - t1);
        let reach = t2 + (1.0 - law.level(g.l0, g.life, t2)) / rate;
        assert!((g.foreseeable_life(t2) - reach).abs() < 1e-9, "{} vs {reach}", g.foreseeable_life(t2));
        // A rate doubling later: the old rate alone takes longer than the life.
        assert!(g.foreseeable_life(t2) > g.life);
        // Past the change the law is known whole.
        assert_eq!(g.foreseeable_life(100.0), g.life);
        for law in [Law::Linear, Law::Exponential { k: 2.0 }] {
            assert_eq!(Growth { law, ..g.clone() }.foreseeable_life(10.0), g.life);
        }
        // The unit's is the earliest over its faults.
        let slow = Growth { fault: Fault::SpoolFriction, law: Law::Linear, l0: 0.0, life: 300.0 };
        let traj = Trajectory {
            unit_seed: 0,
            base: [0.0; 6],
            growing: vec![g.clone(), slow],
            eol: 200.0,
            step: 4.0,
            class: Class::Smooth,
            policy: None,
            repair: None,
            disturbance: None,
            score_from: 0.0,
            stop: None,
        };
        assert!((traj.foreseeable_eol(t2) - g.foreseeable_life(t2).min(300.0)).abs() < 1e-12);
    }
}
