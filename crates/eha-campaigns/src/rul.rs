//! The remaining-life campaign (`eha evaluate-rul`): simulated run-to-failure trajectories through the real estimation chain (detailed-model
//! preflight with unit variability and noise → precursors → six-fault estimator → trend → remaining life), scored
//! with the Saxena metrics.
//!
//! The trajectories are `eha_prognostics::scenario`'s: one to three resolvable faults growing, each by its own law
//! (linear, exponential, change of rate), until the first reaches 1; a preflight every `life/50` cycles; healthy
//! trajectories (nothing grows) measure RUL false alarms.
//!
//! Beside the chain's α-λ, each group gives a clairvoyant predictor's (`alpha_lambda_clairvoyant`), at the same
//! prediction times: it knows every growing fault's law and parameters but not a change of rate still to come, so
//! it is the ceiling that what the past can tell sets on these trajectories (beyond it, only by luck).
//!
//! Seeds: the estimator is trained on seed 1 and calibrated on seed 2; the trajectories use `--seed` (default 4).

use crate::{percentile, CampaignError};
use eha_estimation::alerts::{Alert, AlertThresholds};
use eha_estimation::estimator::{Estimator, LevelEstimate, Reference};
use eha_estimation::{precursors, preflight};
use eha_model::{Fault, FaultLevels, Params, Preflight, Tolerances};
use eha_prognostics::scenario::{
    self, draw, draw_scenario, Class, ErrorBin, GroupScore, Growth, LambdaScore, Outcome, Trajectory,
};
use eha_prognostics::{Baseline, BaselineChange, BaselinePolicy, CheckRecord, Prognosis, RulSettings};
use eha_rul::metrics::{Prediction, Profile};
use eha_rul::peers::Peer;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::Serialize;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::io::Write;
use std::time::Instant;

/// Which baseline the estimates of a trajectory are relative to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BaselineChoice {
    /// The unit's preflight when new (all levels 0), before the monitored life starts.
    Acceptance,
    /// The first monitored check that qualifies as a baseline (`eha_estimation::qualifies_as_baseline`).
    FirstCheck,
    /// None: every estimate against the population.
    Population,
}

impl BaselineChoice {
    /// The name in the JSON output (`acceptance`, `first_check`, `population`).
    pub fn name(self) -> &'static str {
        match self {
            BaselineChoice::Acceptance => "acceptance",
            BaselineChoice::FirstCheck => "first_check",
            BaselineChoice::Population => "population",
        }
    }
}

/// What a campaign simulates and how the chain runs (the `eha evaluate-rul` options of the same names).
#[derive(Debug, Clone, PartialEq)]
pub struct Campaign {
    /// Run-to-failure trajectories.
    pub trajectories: usize,
    /// Healthy trajectories (nothing grows), for RUL false alarms.
    pub healthy: usize,
    /// Preflight checks per trajectory's life.
    pub checks: usize,
    /// Seed of the trajectories (units, laws, noise).
    pub seed: u64,
    /// α of the α-λ accuracy and of the prognostic-horizon band.
    pub alpha: f64,
    /// β: the probability mass the stricter α-λ criterion asks inside the cone.
    pub beta: f64,
    /// Degradation models to weigh (`stationary` is always in); empty: the node's.
    pub models: Vec<eha_rul::ModelKind>,
    /// Scale of the limit's uncertainty from the estimator's systematic error (0: a sharp limit).
    pub systematic_scale: f64,
    /// Half-life of an observation's weight in the trend, fraction of the history's span (`None`: the node's).
    pub memory: Option<f64>,
    /// Diagnostic: the trend fed the true levels plus Gaussian noise of this standard deviation (severity) instead
    /// of the preflight and the estimator.
    pub oracle_noise: Option<f64>,
    /// With the oracle: a constant per-unit, per-fault bias of this standard deviation (severity).
    pub oracle_bias: f64,
    /// What the estimates are relative to.
    pub reference: BaselineChoice,
    /// With [`BaselineChoice::Acceptance`]: cross-check the acceptance baseline against the population at every
    /// check (node policy `first_healthy_check`) instead of trusting it (node policy `first_check`).
    pub cross_check_acceptance: bool,
    /// Faults whose estimates the trend takes less the estimator's mean error by level (`rul.bias_corrected`);
    /// `None`: the node's default.
    pub bias_corrected: Option<Vec<Fault>>,
    /// Correct the trend's input by the estimator's measured cross-talk (`rul.cross_talk`).
    pub cross_talk: bool,
    /// Look for changes of level in the estimates (`rul.level_breaks`).
    pub level_breaks: bool,
    /// The operational scenario classes also scored, each separately.
    pub scenarios: Vec<Class>,
    /// Trajectories of each scenario class.
    pub scenario_trajectories: usize,
    /// Each check at an oil temperature and a supply drawn uniformly over the envelope (`configs/conditions.toml`):
    /// the plant there, the monitoring model and the estimate at what the conditions' sensors read.
    pub conditions: bool,
}

impl Campaign {
    /// Checks the campaign's options, naming the bad one.
    pub fn validate(&self) -> Result<(), CampaignError> {
        let bad = |option: &'static str, reason: String| Err(CampaignError::Option { option, reason });
        if self.trajectories < 1 && self.scenarios.is_empty() {
            return bad("--trajectories", "must be at least 1 (or --scenarios given)".into());
        }
        if !self.scenarios.is_empty() && self.scenario_trajectories < 1 {
            return bad("--scenario-trajectories", "must be at least 1".into());
        }
        if self.checks < 10 {
            return bad("--checks", format!("must be at least 10, got {}", self.checks));
        }
        if !(self.alpha > 0.0 && self.alpha < 1.0) {
            return bad("--alpha", format!("must be in (0, 1), got {}", self.alpha));
        }
        if !(self.beta > 0.0 && self.beta <= 1.0) {
            return bad("--beta", format!("must be in (0, 1], got {}", self.beta));
        }
        if let Some(sd) = self.oracle_noise {
            if !(sd > 0.0 && sd < 0.5) {
                return bad("--oracle-noise", format!("must be in (0, 0.5), got {sd}"));
            }
            if !(0.0..0.5).contains(&self.oracle_bias) {
                return bad("--oracle-bias", format!("must be in [0, 0.5), got {}", self.oracle_bias));
            }
        }
        Ok(())
    }

    /// Whether the campaign needs the estimator's baseline-relative model (estimates against a baseline, not the
    /// oracle).
    pub fn needs_relative(&self) -> bool {
        self.reference != BaselineChoice::Population && self.oracle_noise.is_none()
    }

    /// The trajectories the campaign runs (each one step of its progress).
    pub fn units(&self) -> usize {
        self.trajectories + self.healthy + self.scenarios.len() * self.scenario_trajectories
    }
}

/// What the trajectories are run with: the product's chain, and the diagnostic choices of the command line.
struct Bench<'a> {
    /// `--oracle-noise` and `--oracle-bias` (severity).
    oracle: Option<(f64, f64)>,
    reference: BaselineChoice,
    cross_check_acceptance: bool,
    nominal: &'a Params,
    pf: &'a Preflight,
    expected: &'a preflight::PreflightTraces,
    est: &'a Estimator,
    prognosis: &'a Prognosis,
    /// With `--conditions`: the conditions' physics and envelope.
    operating: Option<eha_model::Operating>,
}

/// The precursors of `unit` with `levels` checked with the sensor noise `noise`: at the reference conditions, or
/// (`operating`) at conditions drawn over the envelope from `noise`, with what the sensors read of them.
fn check_precursors(
    bench: &Bench,
    unit: &Params,
    levels: &FaultLevels,
    noise: u64,
) -> Result<(precursors::Precursors, Option<eha_model::Conditions>), CampaignError> {
    let Some(o) = bench.operating.as_ref() else {
        let traces = preflight::run_unit(unit, levels, noise, bench.pf)?;
        return Ok((precursors::compute(&traces, bench.expected)?, None));
    };
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(noise ^ 0xC0_4D17);
    let env = o.envelope;
    let truth = eha_model::Conditions {
        oil_temperature_c: rng.gen_range(env.oil_temperature_min_c..=env.oil_temperature_max_c),
        supply_ratio: rng.gen_range(env.supply_min..=env.supply_max),
    };
    let (p, read) =
        eha_estimation::estimator::check_at_conditions(o, bench.nominal, unit, levels, &truth, noise, bench.pf)?;
    Ok((p, Some(read)))
}

fn run_one(bench: &Bench, traj: Trajectory) -> Result<Run, CampaignError> {
    let Bench { oracle, reference, cross_check_acceptance, nominal, pf, expected, est, prognosis, .. } = *bench;
    let unit = nominal.with_variability(&Tolerances::default(), traj.unit_seed);
    // The faults of the trace and of the error table.
    let resolvable: Vec<Fault> = Fault::ALL.iter().copied().filter(|f| est.identifiable(*f)).collect();
    let end = if traj.eol.is_finite() { traj.eol } else { traj.step * 50.0 };
    let (mut predictions, mut rul_alarms, mut with_rul, mut covered, mut checks) = (Vec::new(), 0, 0, 0, 0);
    let mut peers: Vec<Vec<Prediction>> = vec![Vec::new(); Peer::ALL.len()];
    let mut rul_ms = Vec::new();
    let mut errors = Vec::new();
    let mut log = Vec::new();
    // The unit's baseline and policy, as the prognostics node would hold them: the acceptance preflight, trusted
    // (policy `first_check`) or cross-checked (`first_healthy_check`); the first check that qualifies
    // (`first_healthy_check`); none.
    let (policy, baseline) = match (reference, oracle) {
        // A unit first seen worn: no acceptance baseline, the scenario's policy.
        (_, None) if traj.policy.is_some() => (traj.policy.unwrap_or_default(), None),
        (_, Some(_)) | (BaselineChoice::Population, _) => (BaselinePolicy::None, None),
        (BaselineChoice::FirstCheck, None) => (BaselinePolicy::FirstHealthyCheck, None),
        (BaselineChoice::Acceptance, None) => (
            if cross_check_acceptance { BaselinePolicy::FirstHealthyCheck } else { BaselinePolicy::FirstCheck },
            Some(Baseline {
                check: 0,
                cycle: 0,
                precursors: eha_estimation::acceptance_precursors(&unit, traj.unit_seed, pf, expected)?,
                conditions: None,
            }),
        ),
    };
    // The unit through the chain (check ids from 1: the acceptance preflight is check 0).
    let mut chain = eha_prognostics::Unit::new(policy, baseline);
    let thresholds = AlertThresholds::default();
    let mut k = 0u64;
    let (mut breaks, mut after_stop) = (Vec::new(), (0, 0));
    loop {
        let t = k as f64 * traj.step;
        if t >= end {
            break;
        }
        // The unit's life: 1 from the first check after a recorded repair.
        let life_no = u32::from(traj.repair.is_some_and(|r| t >= r));
        // The estimator's own estimates at this check (before any correction), for the trace and the error table.
        let mut raw: Vec<(Fault, [f64; 3])> = Vec::new();
        let noise = traj.unit_seed.wrapping_mul(1_000_003).wrapping_add(k);
        let truth = traj.levels(t);
        let (check, cycle) = (k + 1, t as u64);
        // A disturbed check's preflight (or oracle) sees the fault higher than it is.
        let mut seen = truth;
        if let Some(d) = traj.disturbance.filter(|d| d.check == k) {
            seen[d.fault.index()] = (seen[d.fault.index()] + d.extra).min(1.0);
        }
        // What this check's estimates are relative to (`oracle`, `baseline`, `population`), and whether it dropped
        // the baseline (for the trace).
        let t0;
        let (assessment, reference_now, dropped, baseline_check) = if let Some((sd, bias_sd)) = oracle {
            let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(noise);
            let mut estimates = [LevelEstimate { level: 0.0, low: 0.0, high: 0.0 }; 6];
            let mut alerts = [Alert::Nominal; 6];
            for f in &resolvable {
                // The bias is fixed per unit and fault: drawn from a generator seeded by them only.
                let mut brng = rand_pcg::Pcg64Mcg::seed_from_u64(traj.unit_seed ^ ((f.index() as u64 + 1) * 0x9e37));
                let bias = bias_sd * rand_distr::Distribution::<f64>::sample(&rand_distr::StandardNormal, &mut brng);
                let e: f64 = rand_distr::Distribution::<f64>::sample(&rand_distr::StandardNormal, &mut rng);
                let level = (seen[f.index()] + bias + sd * e).clamp(0.0, 1.0);
                let half = 1.96 * (sd * sd + bias_sd * bias_sd).sqrt();
                let (low, high) = ((level - half).max(0.0), (level + half).min(1.0));
                estimates[f.index()] = LevelEstimate { level, low, high };
                alerts[f.index()] =
                    thresholds.classify(&estimates[f.index()], est.healthy_reach(*f, Reference::Baseline));
                raw.push((*f, [level, low, high]));
            }
            let (alert, reference) = (AlertThresholds::unit(&alerts), Reference::Baseline);
            let record = CheckRecord {
                check,
                cycle,
                life: life_no,
                reference,
                baseline_check: None,
                estimates,
                alerts,
                alert,
                outside_envelope: false,
            };
            t0 = Instant::now();
            (chain.push(record, prognosis), "oracle", false, None)
        } else {
            let levels = FaultLevels::from_array(seen)?;
            let (p, read) = check_precursors(bench, &unit, &levels, noise)?;
            let step = chain.identify_at(est, &thresholds, &p, (check, cycle, life_no), false, read)?;
            t0 = Instant::now();
            let assessment = chain.apply(&step, prognosis);
            // The estimates of the check that became the baseline are not part of the trend (nor of the trace).
            if !matches!(step.change, BaselineChange::Taken(_)) {
                let e = &step.record.estimates;
                raw = resolvable
                    .iter()
                    .map(|f| (*f, [e[f.index()].level, e[f.index()].low, e[f.index()].high]))
                    .collect();
            }
            let dropped = step.change == BaselineChange::Dropped;
            (assessment, step.record.reference.as_str(), dropped, step.record.baseline_check)
        };
        for g in &traj.growing {
            if let Some((_, e)) = raw.iter().find(|(f, _)| *f == g.fault) {
                errors.push((g.fault, truth[g.fault.index()], e[0]));
            }
        }
        checks += 1;
        for b in assessment.breaks.iter().filter(|b| !b.at.provisional) {
            if !breaks.contains(&(b.fault, b.at.cycle)) {
                breaks.push((b.fault, b.at.cycle));
            }
        }
        if traj.stop.is_some_and(|s| t >= s + 10.0 * traj.step) {
            after_stop.0 += 1;
            after_stop.1 += usize::from(assessment.rul_alert.is_some());
        }
        let life = assessment.life.clone()?;
        rul_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        let started = assessment.series.first().is_some_and(|s| s.obs.len() >= prognosis.unit.min_reports);
        let fin = |v: f64| if v.is_finite() { json!(v) } else { Value::Null };
        log.push(json!({
            "cycle": t,
            "truth": truth,
            // The estimator's, before the trend's bias correction (the trajectory's `bias_corrected` and
            // `level_bias` say what the trend was fed). Empty at the check that became the baseline (its estimates
            // are not part of the trend).
            "estimates": raw.iter().map(|(f, e)| (f.as_str(), *e)).collect::<std::collections::BTreeMap<_, _>>(),
            "rul": life.life.as_ref().map(|l| json!([fin(l.median), fin(l.low), fin(l.high), l.driver])),
            "true_rul": fin(traj.eol - t),
            "reference": reference_now,
            "baseline_check": baseline_check,
            "baseline_dropped": dropped,
        }));
        // A prediction of the profile the metrics score (from the first one on, from the class's scoring start).
        let scored = started && t >= traj.score_from && (life.life.is_some() || !predictions.is_empty());
        if let Some(l) = &life.life {
            with_rul += 1;
            rul_alarms += usize::from(assessment.rul_alert.is_some());
            if traj.eol.is_finite() && scored {
                let r = traj.eol - t;
                covered += usize::from(l.low <= r && (r <= l.high || l.high.is_infinite()));
            }
        }
        if scored {
            // From the first prediction on, a check without one counts as a prediction at +∞.
            predictions.push(Prediction { t, draws: if life.life.is_some() { life.draws } else { Vec::new() } });
            // The peers on the trend's own input: the followed faults' estimates over the current segment.
            let limit = prognosis.unit.trend.limit;
            for (preds, p) in peers.iter_mut().zip(eha_rul::peers::predictions(&assessment.series, limit, t)) {
                preds.push(p);
            }
        }
        k += 1;
    }
    let outcome = Outcome {
        profile: Profile { t_eol: traj.eol, predictions },
        peers: peers.into_iter().map(|predictions| Profile { t_eol: traj.eol, predictions }).collect(),
        traj,
        rul_alarms,
        with_rul,
        checks,
        covered,
        errors,
        breaks,
        after_stop,
    };
    Ok(Run { outcome, rul_ms, log })
}

/// One trajectory's outcome, with what the command measures beside the scores.
struct Run {
    outcome: Outcome,
    /// Remaining-life update times, ms.
    rul_ms: Vec<f64>,
    /// Check by check, for `--trace`: cycle, true levels, the estimator's estimates of the resolvable faults, the
    /// remaining life (median, low, high, driver), the reference and baseline.
    log: Vec<Value>,
}

/// What a campaign reports (`eha evaluate-rul --format json`; [`write_text`] as tables): the Saxena metrics of the
/// trajectories, by group, the healthy trajectories' false alarms, the scenarios' scores, the estimates' error by
/// level, and the time of a remaining-life update.
#[derive(Debug, Serialize)]
pub struct Report {
    alpha: f64,
    beta: f64,
    seed: u64,
    /// The faults whose estimates the trend took corrected by the mean-error table.
    bias_corrected: Vec<&'static str>,
    /// The cross-talk corrections the trend's input took (fault, other, slope).
    cross_talk: Vec<eha_rul::CrossTalk>,
    /// The estimates the table was measured on, and the only ones it corrects.
    level_bias_reference: Option<&'static str>,
    reference: &'static str,
    cross_check_acceptance: bool,
    all: GroupScore,
    by_law_of_the_first_fault: BTreeMap<&'static str, GroupScore>,
    by_first_failing_fault: BTreeMap<&'static str, GroupScore>,
    by_number_of_growing_faults: BTreeMap<String, GroupScore>,
    estimate_error_by_level: BTreeMap<&'static str, Vec<ErrorBin>>,
    healthy: Healthy,
    /// Smooth trajectories whose estimates the chain read a confirmed change of level in (none happens in them).
    smooth_trajectories_with_a_level_break: usize,
    /// Each operational scenario class (`--scenarios`).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    scenarios: BTreeMap<&'static str, ScenarioScore>,
    rul_update_ms: Percentiles,
    preflights: usize,
    wall_s: f64,
}

/// The healthy trajectories' remaining lives: false alarms.
#[derive(Debug, Serialize)]
struct Healthy {
    trajectories: usize,
    checks: usize,
    checks_with_a_rul: usize,
    checks_with_rul_caution_or_warning: usize,
    trajectories_with_any_rul_alarm: usize,
    /// Trajectories whose estimates the chain read a confirmed change of level in (none happens in them).
    trajectories_with_a_level_break: usize,
}

/// One operational scenario class's scores.
#[derive(Debug, Serialize)]
struct ScenarioScore {
    trajectories: usize,
    /// The Saxena metrics from the class's scoring start (the jump, the repair; the first check), for the classes
    /// that run to failure.
    #[serde(skip_serializing_if = "Option::is_none")]
    score: Option<GroupScore>,
    /// Trajectories with a confirmed change of level read by the chain.
    trajectories_with_a_level_break: usize,
    /// Abrupt damage: trajectories whose jump the chain read as a change of level of the jumped fault, at the
    /// jump's check or the next.
    #[serde(skip_serializing_if = "Option::is_none")]
    jumps_detected: Option<usize>,
    /// A fault that stops growing: checks from ten checks after the stop, and those whose remaining life raised
    /// caution or warning (false alarms).
    #[serde(skip_serializing_if = "Option::is_none")]
    checks_after_stop: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    rul_alarms_after_stop: Option<usize>,
}

#[derive(Debug, Serialize)]
struct Percentiles {
    p50: f64,
    p95: f64,
}

/// A campaign's report and its trajectories.
pub struct Evaluation {
    /// The report.
    pub report: Report,
    runs: Vec<Run>,
    /// What the trend's estimates were corrected by: the table's reference and curves (bin centre, mean error).
    level_bias: Option<Value>,
}

impl Evaluation {
    /// Writes every trajectory to `w`, one JSON object per line (the `--trace` file, which `rul_replay` replays):
    /// its class, end of life, growing faults' laws, α-λ, what the trend's input was corrected by (the faults, the
    /// table, the cross-talk), and check by check the true levels, estimates, predicted and true remaining life.
    pub fn write_trace(&self, mut w: impl Write) -> std::io::Result<()> {
        let r = &self.report;
        for run in &self.runs {
            let (o, log) = (&run.outcome, &run.log);
            let growing: Vec<Value> = o
                .traj
                .growing
                .iter()
                .map(|g| json!({"fault": g.fault.as_str(), "law": g.law, "l0": g.l0, "life": g.life}))
                .collect();
            let t = |l| o.profile.alpha_lambda(l, r.alpha, r.beta);
            writeln!(
                w,
                "{}",
                json!({"class": o.traj.class, "eol": if o.traj.eol.is_finite() { json!(o.traj.eol) } else { Value::Null },
                "growing": growing, "alpha_lambda_0.5": t(0.5), "alpha_lambda_0.75": t(0.75),
                "score_from": o.traj.score_from, "repair": o.traj.repair,
                "bias_corrected": &r.bias_corrected, "level_bias": &self.level_bias, "cross_talk": &r.cross_talk,
                "checks": log})
            )?;
        }
        w.flush()
    }
}

/// Runs the campaign `c` on all cores through the product's chain (`eha_prognostics`) with the estimator `est`;
/// `tick` is called once per trajectory done ([`Campaign::units`] in all).
pub fn run(c: &Campaign, est: &Estimator, tick: &(dyn Fn() + Sync)) -> Result<Evaluation, CampaignError> {
    c.validate()?;
    let classes = &c.scenarios;
    let nominal = Params::nominal();
    let pf = Preflight::default();
    let expected = preflight::run_monitor(&nominal, &pf)
        .map_err(|source| CampaignError::Step { step: "monitoring-model preflight", source })?;
    let mut settings = RulSettings::default();
    if let Some(v) = &c.bias_corrected {
        settings.bias_corrected = v.iter().map(|f| f.as_str().to_owned()).collect();
    }
    settings.cross_talk = c.cross_talk;
    settings.level_breaks = c.level_breaks;
    let oracle = c.oracle_noise.map(|sd| (sd, c.oracle_bias));
    // The product's chain, with the command line's trend settings.
    let mut prognosis = Prognosis::new(est, &settings);
    if oracle.is_some() {
        // The oracle's estimates are the truth plus noise: nothing of the estimator's to correct, and the faults
        // the checks resolve followed as they are.
        prognosis.level_bias = None;
        prognosis.cross_talk.clear();
        prognosis.trended_baseline = Fault::ALL.iter().copied().filter(|f| est.identifiable(*f)).collect();
    }
    if c.reference == BaselineChoice::Population {
        // Never applied to estimates against the population: the report does not list them.
        prognosis.cross_talk.clear();
    }
    if !c.models.is_empty() {
        prognosis.unit.trend.models = c.models.clone();
    }
    prognosis.unit.trend.systematic_scale = c.systematic_scale;
    if let Some(m) = c.memory {
        prognosis.unit.trend.memory = m;
    }
    prognosis
        .unit
        .validate()
        .map_err(|source| CampaignError::Settings { options: "--models / --systematic-scale / --memory", source })?;
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(c.seed);
    // The smooth and healthy trajectories first: a seed draws the same ones with or without the scenarios.
    let mut trajs: Vec<Trajectory> =
        (0..c.trajectories + c.healthy).map(|i| draw(&mut rng, est, i >= c.trajectories, c.checks)).collect();
    for class in classes {
        trajs.extend((0..c.scenario_trajectories).map(|_| draw_scenario(&mut rng, est, *class, c.checks)));
    }
    let bench = Bench {
        oracle,
        reference: c.reference,
        cross_check_acceptance: c.cross_check_acceptance,
        nominal: &nominal,
        pf: &pf,
        expected: &expected,
        est,
        prognosis: &prognosis,
        operating: c.conditions.then(eha_model::Operating::default),
    };
    let t0 = Instant::now();
    let runs: Vec<Run> = trajs
        .into_par_iter()
        .map(|t| {
            let r = run_one(&bench, t);
            tick();
            r
        })
        .collect::<Result<_, _>>()?;
    let wall = t0.elapsed().as_secs_f64();
    // The faults whose estimates the trend took corrected (none for the oracle, or without a table).
    let bias_corrected: Vec<&str> =
        prognosis.level_bias.iter().flat_map(|b| b.curves.iter().map(|(f, _)| f.as_str())).collect();
    let level_bias = est.level_bias().map(|b| {
        json!({"reference": b.reference.as_str(), "faults": Fault::ALL.iter().map(|f| (f.as_str(), b.curve(*f)))
            .collect::<std::collections::BTreeMap<_, _>>()})
    });
    let of =
        |class: Class| -> Vec<&Outcome> { runs.iter().map(|r| &r.outcome).filter(|o| o.traj.class == class).collect() };
    let (failing, healthy) = (of(Class::Smooth), of(Class::Healthy));
    let score = |group: &[&Outcome]| scenario::score(group, c.alpha, c.beta);
    let with_break = |group: &[&Outcome]| group.iter().filter(|o| !o.breaks.is_empty()).count();
    let scenarios: BTreeMap<&'static str, ScenarioScore> = classes
        .iter()
        .map(|&class| {
            let group = of(class);
            let jumps_detected = (class == Class::AbruptDamage).then(|| {
                group
                    .iter()
                    .filter(|o| {
                        let g = &o.traj.growing[0];
                        // The jump's check is the first at or after the jump's cycle.
                        let (from, to) = (o.traj.score_from, o.traj.score_from + 2.0 * o.traj.step);
                        o.breaks.iter().any(|(f, cycle)| *f == g.fault && *cycle >= from && *cycle < to)
                    })
                    .count()
            });
            let stops = class == Class::StopsGrowing;
            let score = (!stops).then(|| score(&group));
            let sum = |f: &dyn Fn(&Outcome) -> usize| group.iter().map(|o| f(o)).sum::<usize>();
            (
                class.as_str(),
                ScenarioScore {
                    trajectories: group.len(),
                    score,
                    trajectories_with_a_level_break: with_break(&group),
                    jumps_detected,
                    checks_after_stop: stops.then(|| sum(&|o| o.after_stop.0)),
                    rul_alarms_after_stop: stops.then(|| sum(&|o| o.after_stop.1)),
                },
            )
        })
        .collect();
    let first_to_fail = |keep: &dyn Fn(&Growth) -> bool| -> Vec<&Outcome> {
        failing.iter().copied().filter(|r| r.traj.first_to_fail().is_some_and(keep)).collect()
    };
    let by_law = ["linear", "exponential", "rate_change"]
        .into_iter()
        .map(|law| (law, score(&first_to_fail(&|g| g.law.name() == law))))
        .collect();
    let by_fault = Fault::ALL
        .into_iter()
        .map(|fault| (fault.as_str(), first_to_fail(&|g| g.fault == fault)))
        .filter(|(_, group)| !group.is_empty())
        .map(|(name, group)| (name, score(&group)))
        .collect();
    let multi = (1..=3)
        .map(|n| {
            let group: Vec<&Outcome> = failing.iter().copied().filter(|r| r.traj.growing.len() == n).collect();
            (format!("{n}_growing"), score(&group))
        })
        .collect();
    let mut ms: Vec<f64> = runs.iter().flat_map(|r| r.rul_ms.iter().copied()).collect();
    let report = Report {
        alpha: c.alpha,
        beta: c.beta,
        seed: c.seed,
        bias_corrected,
        cross_talk: prognosis.cross_talk.clone(),
        level_bias_reference: est.level_bias().map(|b| b.reference.as_str()),
        reference: if oracle.is_some() { "oracle" } else { c.reference.name() },
        cross_check_acceptance: c.cross_check_acceptance,
        all: score(&failing),
        by_law_of_the_first_fault: by_law,
        by_first_failing_fault: by_fault,
        by_number_of_growing_faults: multi,
        estimate_error_by_level: scenario::error_by_level(&failing),
        healthy: Healthy {
            trajectories: healthy.len(),
            checks: healthy.iter().map(|r| r.checks).sum(),
            checks_with_a_rul: healthy.iter().map(|r| r.with_rul).sum(),
            checks_with_rul_caution_or_warning: healthy.iter().map(|r| r.rul_alarms).sum(),
            trajectories_with_any_rul_alarm: healthy.iter().filter(|r| r.rul_alarms > 0).count(),
            trajectories_with_a_level_break: with_break(&healthy),
        },
        smooth_trajectories_with_a_level_break: with_break(&failing),
        scenarios,
        rul_update_ms: Percentiles { p50: percentile(&mut ms, 0.5), p95: percentile(&mut ms, 0.95) },
        preflights: runs.iter().map(|r| r.outcome.checks).sum(),
        wall_s: wall,
    };
    Ok(Evaluation { report, runs, level_bias })
}

/// Writes the report `r` as readable tables.
pub fn write_text(r: &Report, w: &mut dyn Write) -> std::io::Result<()> {
    let f = |v: f64| if v.is_finite() { format!("{v:.3}") } else { "-".to_owned() };
    writeln!(
        w,
        "remaining useful life over {} run-to-failure trajectories ({} preflights, {:.0} s), α = {}, β = {}, estimates relative to: {}",
        r.all.trajectories, r.preflights, r.wall_s, r.alpha, r.beta, r.reference
    )?;
    writeln!(
        w,
        "trend fed with the estimator's mean error by level subtracted for: {}",
        if r.bias_corrected.is_empty() {
            "no fault".to_owned()
        } else {
            format!("{} (estimates against the {})", r.bias_corrected.join(", "), r.level_bias_reference.unwrap_or("-"))
        }
    )?;
    let cross: Vec<String> =
        r.cross_talk.iter().map(|c| format!("{} by {} (slope {:.2})", c.fault, c.other, c.slope)).collect();
    writeln!(
        w,
        "trend fed with the estimates' cross-talk corrected for: {}",
        if cross.is_empty() { "no fault".to_owned() } else { cross.join(", ") }
    )?;
    writeln!(
        w,
        "{:28} {:>6} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8}",
        "group", "n", "αλ0.5", "αλ0.75", "mass0.5", "mass0.75", "RA0.5", "PH/life", "PHst/l", "cover"
    )?;
    let mut row = |name: &str, s: &GroupScore| -> std::io::Result<()> {
        writeln!(
            w,
            "{:28} {:>6} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8}",
            name,
            s.trajectories,
            f(s.lambda_half.alpha_lambda_median),
            f(s.lambda_three_quarters.alpha_lambda_median),
            f(s.lambda_half.alpha_lambda_mass),
            f(s.lambda_three_quarters.alpha_lambda_mass),
            f(s.lambda_half.relative_accuracy_median),
            f(s.horizon_over_life_median),
            f(s.stable_horizon_over_life_median),
            f(s.interval_coverage),
        )
    };
    row("all", &r.all)?;
    for (k, v) in &r.by_law_of_the_first_fault {
        row(&format!("first fault {k}"), v)?;
    }
    for (k, v) in &r.by_first_failing_fault {
        row(&format!("first to fail {k}"), v)?;
    }
    for (k, v) in &r.by_number_of_growing_faults {
        row(&k.replace('_', " "), v)?;
    }
    let ci = |l: &LambdaScore| {
        let (lo, hi) = l.alpha_lambda_median_wilson95;
        format!("[{}, {}]", f(lo), f(hi))
    };
    writeln!(
        w,
        "α-λ (median) over all trajectories, 95 % Wilson interval (the scatter of a finite set): λ = 0.5 {}, λ = 0.75 {}",
        ci(&r.all.lambda_half),
        ci(&r.all.lambda_three_quarters)
    )?;
    writeln!(
        w,
        "α-λ (median) of a clairvoyant predictor that knows every law up to the prediction but not a change of rate \
         still to come (the ceiling the past sets): λ = 0.5 {}, λ = 0.75 {}",
        f(r.all.lambda_half.alpha_lambda_clairvoyant),
        f(r.all.lambda_three_quarters.alpha_lambda_clairvoyant)
    )?;
    writeln!(
        w,
        "median first prediction at {} of life; median convergence {} of life",
        f(r.all.first_prediction_over_life_median),
        f(r.all.convergence_over_life_median)
    )?;
    let h = &r.healthy;
    writeln!(
        w,
        "healthy: {} trajectories, {} checks: {} with a RUL, {} with a RUL caution/warning ({} trajectories)",
        h.trajectories,
        h.checks,
        h.checks_with_a_rul,
        h.checks_with_rul_caution_or_warning,
        h.trajectories_with_any_rul_alarm
    )?;
    writeln!(
        w,
        "changes of level read (none happens): {} of {} smooth trajectories, {} of {} healthy",
        r.smooth_trajectories_with_a_level_break, r.all.trajectories, h.trajectories_with_a_level_break, h.trajectories
    )?;
    if !r.scenarios.is_empty() {
        writeln!(w, "operational scenarios (α-λ scored from the jump or the repair; healthy checks as above):")?;
        writeln!(
            w,
            "{:38} {:>5} {:>9} {:>9} {:>8} {:>8} {:>7} {:>10}",
            "class", "n", "αλ0.5", "αλ0.75", "PH/life", "cover", "breaks", "jumps/stop"
        )?;
        for (name, s) in &r.scenarios {
            let g = s.score.as_ref();
            let cell = |v: Option<f64>| v.map_or("-".to_owned(), f);
            let extra = match (s.jumps_detected, s.checks_after_stop, s.rul_alarms_after_stop) {
                (Some(j), _, _) => format!("{j} read"),
                (_, Some(c), Some(a)) => format!("{a}/{c} alarms"),
                _ => "-".to_owned(),
            };
            writeln!(
                w,
                "{:38} {:>5} {:>9} {:>9} {:>8} {:>8} {:>7} {:>10}",
                name,
                s.trajectories,
                cell(g.map(|g| g.lambda_half.alpha_lambda_median)),
                cell(g.map(|g| g.lambda_three_quarters.alpha_lambda_median)),
                cell(g.map(|g| g.horizon_over_life_median)),
                cell(g.map(|g| g.interval_coverage)),
                s.trajectories_with_a_level_break,
                extra
            )?;
        }
    }
    write_peers(r, w)?;
    writeln!(w, "RUL update: p50 {} ms, p95 {} ms", f(r.rul_update_ms.p50), f(r.rul_update_ms.p95))?;
    writeln!(w, "estimate error of the growing faults by true level (mean / rms, severity):")?;
    for (k, rows) in &r.estimate_error_by_level {
        let cells: Vec<String> = rows
            .iter()
            .map(|b| match (b.mean, b.rms) {
                (Some(m), Some(q)) if b.n > 0 => format!("{m:+.3}/{q:.3}"),
                _ => "      -      ".to_owned(),
            })
            .collect();
        writeln!(w, "  {k:18} {}", cells.join(" "))?;
    }
    Ok(())
}

/// The chain beside the clairvoyant predictor and the peers ([`eha_rul::peers`]), class by class: α-λ (median)
/// at λ = 0.5 / 0.75, at the same checks on the same estimates, and the chain's interval coverage.
fn write_peers(r: &Report, w: &mut dyn Write) -> std::io::Result<()> {
    let f = |v: f64| if v.is_finite() { format!("{v:.2}") } else { "-".to_owned() };
    let pair = |s: &GroupScore, get: &dyn Fn(&LambdaScore) -> f64| {
        format!("{} / {}", f(get(&s.lambda_half)), f(get(&s.lambda_three_quarters)))
    };
    writeln!(
        w,
        "the chain beside the peers, α-λ (median) at λ = 0.5 / 0.75 at the same checks on the same estimates:"
    )?;
    write!(w, "{:38} {:>5} {:>13} {:>13}", "class", "n", "chain", "clairvoyant")?;
    for p in Peer::ALL {
        write!(w, " {:>18}", p.as_str())?;
    }
    writeln!(w, " {:>8}", "cover")?;
    let mut rows: Vec<(String, &GroupScore)> = vec![("smooth".into(), &r.all)];
    rows.extend(r.by_law_of_the_first_fault.iter().map(|(k, v)| (format!("smooth, first fault {k}"), v)));
    rows.extend(r.scenarios.iter().filter_map(|(k, s)| s.score.as_ref().map(|g| ((*k).to_owned(), g))));
    for (name, s) in rows {
        write!(
            w,
            "{:38} {:>5} {:>13} {:>13}",
            name,
            s.trajectories,
            pair(s, &|l| l.alpha_lambda_median),
            pair(s, &|l| l.alpha_lambda_clairvoyant)
        )?;
        for p in Peer::ALL {
            let get = |l: &LambdaScore| l.alpha_lambda_peers.get(p.as_str()).copied().unwrap_or(f64::NAN);
            write!(w, " {:>18}", pair(s, &get))?;
        }
        writeln!(w, " {:>8}", f(s.interval_coverage))?;
    }
    Ok(())
}
