//! `eha evaluate-rul`: simulated run-to-failure trajectories through the real estimation chain (detailed-model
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

use crate::artifacts::{self, ArtifactArgs};
use crate::evaluate::{percentile, Format};
use anyhow::{Context, Result};
use clap::Args;
use eha_estimation::alerts::{Alert, AlertThresholds};
use eha_estimation::estimator::{Estimator, LevelEstimate, Reference};
use eha_estimation::{precursors, preflight};
use eha_model::{Fault, FaultLevels, Params, Preflight, Tolerances};
use eha_prognostics::scenario::{
    self, draw, draw_scenario, Class, ErrorBin, GroupScore, Growth, LambdaScore, Outcome, Trajectory,
};
use eha_prognostics::{Baseline, BaselineChange, BaselinePolicy, CheckRecord, Prognosis, RulSettings};
use eha_rul::metrics::{Prediction, Profile};
use rand::SeedableRng;
use rayon::prelude::*;
use serde::Serialize;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::time::Instant;

/// Which baseline the estimates of a trajectory are relative to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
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
    fn name(self) -> &'static str {
        match self {
            BaselineChoice::Acceptance => "acceptance",
            BaselineChoice::FirstCheck => "first_check",
            BaselineChoice::Population => "population",
        }
    }
}

/// Arguments of `eha evaluate-rul`.
#[derive(Debug, Args)]
pub struct EvaluateRulArgs {
    /// Run-to-failure trajectories.
    #[arg(long, default_value_t = 200)]
    trajectories: usize,
    /// Healthy trajectories (nothing grows), for RUL false alarms.
    #[arg(long, default_value_t = 40)]
    healthy: usize,
    /// Preflight checks per trajectory's life.
    #[arg(long, default_value_t = 50)]
    checks: usize,
    /// Seed of the trajectories (units, laws, noise).
    #[arg(long, default_value_t = 4)]
    seed: u64,
    /// α of the α-λ accuracy and of the prognostic-horizon band.
    #[arg(long, default_value_t = 0.2)]
    alpha: f64,
    /// β: the probability mass the stricter α-λ criterion asks inside the cone.
    #[arg(long, default_value_t = 0.5)]
    beta: f64,
    /// Degradation models to weigh, comma-separated (`linear`, `exponential`, `rate_change`; `stationary` is always
    /// in). Default: all.
    #[arg(long, value_delimiter = ',', value_parser = parse_model)]
    models: Vec<eha_rul::ModelKind>,
    /// Scale of the limit's uncertainty from the estimator's systematic error (0: a sharp limit).
    #[arg(long, default_value_t = 1.0)]
    systematic_scale: f64,
    /// Half-life of an observation's weight in the trend, fraction of the history's span (default: the node's).
    #[arg(long)]
    memory: Option<f64>,
    /// Diagnostic: skip the preflight and the estimator, and feed the trend the true levels plus independent
    /// Gaussian noise of this standard deviation (severity), with matching 95 % intervals. Separates the RUL
    /// method's own accuracy from the estimator's.
    #[arg(long, value_name = "SD")]
    oracle_noise: Option<f64>,
    /// With `--oracle-noise`: add a constant per-unit, per-fault bias of this standard deviation (severity), the
    /// kind of systematic error the estimator makes.
    #[arg(long, value_name = "SD", default_value_t = 0.0, requires = "oracle_noise")]
    oracle_bias: f64,
    /// What the estimates are relative to: `acceptance` (the unit's healthy preflight when new, as the
    /// prognostics node takes when it first sees a new unit), `first-check` (the first monitored check that
    /// qualifies, as the node's rule `eha_estimation::qualifies_as_baseline`, the unit possibly already slightly
    /// worn) or `population` (no baseline).
    #[arg(long, value_enum, default_value = "acceptance")]
    reference: BaselineChoice,
    /// With `--reference acceptance`: cross-check the acceptance baseline against the population at every check and
    /// drop it on disagreement, as for a baseline that only looked healthy (node policy `first_healthy_check`),
    /// instead of trusting it as known healthy (node policy `first_check`).
    #[arg(long)]
    cross_check_acceptance: bool,
    /// Faults whose estimates the trend takes with the estimator's mean error by level subtracted, comma-separated
    /// fault names or `none` (the prognostics node's `rul.bias_corrected`; default: the node's default).
    #[arg(long, value_delimiter = ',', value_parser = parse_corrected)]
    bias_corrected: Option<Vec<Option<Fault>>>,
    /// Do not correct the trend's input by the estimator's measured cross-talk (the prognostics node's
    /// `rul.cross_talk = false`). It applies to estimates against a baseline only: not with `--reference population`
    /// or the oracle.
    #[arg(long)]
    no_cross_talk: bool,
    /// Do not look for changes of level in the estimates (the prognostics node's `rul.level_breaks = false`): each
    /// fault's trend runs across a jump.
    #[arg(long)]
    no_level_breaks: bool,
    /// Also score the operational scenarios, each class separately (comma-separated; bare: all): abrupt damage
    /// (a jump of 0.1 to 0.5, then wear; scored from the jump), a recorded repair mid-life (scored from it), a unit
    /// first seen worn under each baseline policy, a check disturbed once, a fault that stops growing (its
    /// remaining-life alarms after the stop are false).
    #[arg(long, value_delimiter = ',', num_args = 0.., value_parser = parse_class)]
    scenarios: Option<Vec<Class>>,
    /// Trajectories of each scenario class.
    #[arg(long, default_value_t = 60)]
    scenario_trajectories: usize,
    /// Output format.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
    /// Also write every trajectory, check by check (true levels, estimates, predicted and true RUL), as JSON lines.
    #[arg(long, value_name = "FILE")]
    trace: Option<std::path::PathBuf>,
    #[command(flatten)]
    artifacts: ArtifactArgs,
}

fn parse_corrected(s: &str) -> Result<Option<Fault>, String> {
    if s == "none" {
        return Ok(None);
    }
    s.parse::<Fault>().map(Some).map_err(|e| format!("{e} (or `none`)"))
}

fn parse_class(s: &str) -> Result<Class, String> {
    let names = || Class::SCENARIOS.iter().map(|c| c.as_str()).collect::<Vec<_>>().join(", ");
    Class::SCENARIOS
        .into_iter()
        .find(|c| c.as_str() == s)
        .ok_or_else(|| format!("unknown scenario `{s}` ({})", names()))
}

fn parse_model(s: &str) -> Result<eha_rul::ModelKind, String> {
    eha_rul::ModelKind::ALL
        .into_iter()
        .find(|m| m.as_str() == s)
        .ok_or_else(|| format!("unknown model `{s}` (linear, exponential, rate_change, stationary)"))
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
}

fn run_one(bench: &Bench, traj: Trajectory) -> Result<Run> {
    let Bench { oracle, reference, cross_check_acceptance, nominal, pf, expected, est, prognosis } = *bench;
    let unit = nominal.with_variability(&Tolerances::default(), traj.unit_seed);
    // The faults of the trace and of the error table.
    let resolvable: Vec<Fault> = Fault::ALL.iter().copied().filter(|f| est.identifiable(*f)).collect();
    let end = if traj.eol.is_finite() { traj.eol } else { traj.step * 50.0 };
    let (mut predictions, mut rul_alarms, mut with_rul, mut covered, mut checks) = (Vec::new(), 0, 0, 0, 0);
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
            let record =
                CheckRecord { check, cycle, life: life_no, reference, baseline_check: None, estimates, alerts, alert };
            t0 = Instant::now();
            (chain.push(record, prognosis), "oracle", false, None)
        } else {
            let levels = FaultLevels::from_array(seen)?;
            let traces = preflight::run_unit(&unit, &levels, noise, pf)?;
            let p = precursors::compute(&traces, expected)?;
            let step = chain.identify(est, &thresholds, &p, (check, cycle, life_no), false)?;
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
        }
        k += 1;
    }
    let outcome = Outcome {
        profile: Profile { t_eol: traj.eol, predictions },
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

/// What `eha evaluate-rul` reports (`--format json`).
#[derive(Debug, Serialize)]
struct Report<'a> {
    alpha: f64,
    beta: f64,
    seed: u64,
    /// The faults whose estimates the trend took corrected by the mean-error table.
    bias_corrected: Vec<&'static str>,
    /// The cross-talk corrections the trend's input took (fault, other, slope).
    cross_talk: &'a [eha_rul::CrossTalk],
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

/// `eha evaluate-rul`.
pub fn run(args: EvaluateRulArgs) -> Result<()> {
    anyhow::ensure!(
        args.trajectories >= 1 || args.scenarios.is_some(),
        "--trajectories must be at least 1 (or --scenarios given)"
    );
    let classes: Vec<Class> = match &args.scenarios {
        Some(v) if v.is_empty() => Class::SCENARIOS.to_vec(),
        Some(v) => v.clone(),
        None => Vec::new(),
    };
    anyhow::ensure!(
        classes.is_empty() || args.scenario_trajectories >= 1,
        "--scenario-trajectories must be at least 1"
    );
    anyhow::ensure!(args.checks >= 10, "--checks must be at least 10, got {}", args.checks);
    anyhow::ensure!(args.alpha > 0.0 && args.alpha < 1.0, "--alpha must be in (0, 1), got {}", args.alpha);
    anyhow::ensure!(args.beta > 0.0 && args.beta <= 1.0, "--beta must be in (0, 1], got {}", args.beta);
    let est = artifacts::estimator(&args.artifacts)?;
    anyhow::ensure!(
        args.reference == BaselineChoice::Population || args.oracle_noise.is_some() || est.has_relative(),
        "--reference {} needs the estimator's baseline-relative model, which {} training preflights are too few \
         to fit (--training; or --reference population)",
        args.reference.name().replace('_', "-"),
        args.artifacts.training
    );
    let nominal = Params::nominal();
    let pf = Preflight::default();
    let expected = preflight::run_monitor(&nominal, &pf).context("monitoring-model preflight")?;
    let mut settings = RulSettings::default();
    if let Some(v) = &args.bias_corrected {
        settings.bias_corrected = v.iter().flatten().map(|f| f.as_str().to_owned()).collect();
    }
    settings.cross_talk = !args.no_cross_talk;
    settings.level_breaks = !args.no_level_breaks;
    let oracle = match args.oracle_noise {
        Some(sd) => {
            anyhow::ensure!(sd > 0.0 && sd < 0.5, "--oracle-noise must be in (0, 0.5), got {sd}");
            anyhow::ensure!(
                (0.0..0.5).contains(&args.oracle_bias),
                "--oracle-bias must be in [0, 0.5), got {}",
                args.oracle_bias
            );
            Some((sd, args.oracle_bias))
        }
        None => None,
    };
    // The product's chain, with the command line's trend settings.
    let mut prognosis = Prognosis::new(&est, &settings);
    if oracle.is_some() {
        // The oracle's estimates are the truth plus noise: nothing of the estimator's to correct, and the faults
        // the checks resolve followed as they are.
        prognosis.level_bias = None;
        prognosis.cross_talk.clear();
        prognosis.trended_baseline = Fault::ALL.iter().copied().filter(|f| est.identifiable(*f)).collect();
    }
    if args.reference == BaselineChoice::Population {
        // Never applied to estimates against the population: the report does not list them.
        prognosis.cross_talk.clear();
    }
    if !args.models.is_empty() {
        prognosis.unit.trend.models = args.models.clone();
    }
    prognosis.unit.trend.systematic_scale = args.systematic_scale;
    if let Some(m) = args.memory {
        prognosis.unit.trend.memory = m;
    }
    prognosis.unit.validate().context("--models / --systematic-scale / --memory")?;
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(args.seed);
    // The smooth and healthy trajectories first: a seed draws the same ones with or without the scenarios.
    let mut trajs: Vec<Trajectory> = (0..args.trajectories + args.healthy)
        .map(|i| draw(&mut rng, &est, i >= args.trajectories, args.checks))
        .collect();
    for class in &classes {
        trajs.extend((0..args.scenario_trajectories).map(|_| draw_scenario(&mut rng, &est, *class, args.checks)));
    }
    let pb = if args.artifacts.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(trajs.len() as u64)
    };
    let bench = Bench {
        oracle,
        reference: args.reference,
        cross_check_acceptance: args.cross_check_acceptance,
        nominal: &nominal,
        pf: &pf,
        expected: &expected,
        est: &est,
        prognosis: &prognosis,
    };
    let t0 = Instant::now();
    let runs: Vec<Run> = trajs
        .into_par_iter()
        .map(|t| {
            let r = run_one(&bench, t);
            pb.inc(1);
            r
        })
        .collect::<Result<_>>()?;
    pb.finish_and_clear();
    let wall = t0.elapsed().as_secs_f64();
    // The faults whose estimates the trend took corrected (none for the oracle, or without a table).
    let bias_corrected: Vec<&str> =
        prognosis.level_bias.iter().flat_map(|b| b.curves.iter().map(|(f, _)| f.as_str())).collect();
    if let Some(path) = &args.trace {
        use std::io::Write;
        let mut f = std::io::BufWriter::new(
            std::fs::File::create(path).with_context(|| format!("creating --trace {}", path.display()))?,
        );
        // What the trend's estimates were corrected by: the faults, and the table's reference and curves (bin
        // centre, mean error), so that `rul_replay` replays the chain as it ran.
        let level_bias = est.level_bias().map(|b| {
            json!({"reference": b.reference.as_str(), "faults": Fault::ALL.iter().map(|f| (f.as_str(), b.curve(*f)))
                .collect::<std::collections::BTreeMap<_, _>>()})
        });
        for r in &runs {
            let (o, log) = (&r.outcome, &r.log);
            let growing: Vec<Value> = o
                .traj
                .growing
                .iter()
                .map(|g| json!({"fault": g.fault.as_str(), "law": g.law, "l0": g.l0, "life": g.life}))
                .collect();
            let t = |l| o.profile.alpha_lambda(l, args.alpha, args.beta);
            writeln!(
                f,
                "{}",
                json!({"class": o.traj.class, "eol": if o.traj.eol.is_finite() { json!(o.traj.eol) } else { Value::Null },
                "growing": growing, "alpha_lambda_0.5": t(0.5), "alpha_lambda_0.75": t(0.75),
                "bias_corrected": &bias_corrected, "level_bias": &level_bias, "cross_talk": &prognosis.cross_talk,
                "checks": log})
            )?;
        }
    }
    let of = |c: Class| -> Vec<&Outcome> { runs.iter().map(|r| &r.outcome).filter(|o| o.traj.class == c).collect() };
    let (failing, healthy) = (of(Class::Smooth), of(Class::Healthy));
    let score = |group: &[&Outcome]| scenario::score(group, args.alpha, args.beta);
    let with_break = |group: &[&Outcome]| group.iter().filter(|o| !o.breaks.is_empty()).count();
    let scenarios: BTreeMap<&'static str, ScenarioScore> = classes
        .iter()
        .map(|&c| {
            let group = of(c);
            let jumps_detected = (c == Class::AbruptDamage).then(|| {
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
            let stops = c == Class::StopsGrowing;
            let score = (!stops).then(|| score(&group));
            let sum = |f: &dyn Fn(&Outcome) -> usize| group.iter().map(|o| f(o)).sum::<usize>();
            (
                c.as_str(),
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
        alpha: args.alpha,
        beta: args.beta,
        seed: args.seed,
        bias_corrected,
        cross_talk: &prognosis.cross_talk,
        level_bias_reference: est.level_bias().map(|b| b.reference.as_str()),
        reference: if oracle.is_some() { "oracle" } else { args.reference.name() },
        cross_check_acceptance: args.cross_check_acceptance,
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
    match args.format {
        Format::Json => println!("{}", serde_json::to_string_pretty(&report)?),
        Format::Text => print_text(&report),
    }
    Ok(())
}

fn print_text(r: &Report) {
    let f = |v: f64| if v.is_finite() { format!("{v:.3}") } else { "-".to_owned() };
    println!(
        "remaining useful life over {} run-to-failure trajectories ({} preflights, {:.0} s), α = {}, β = {}, estimates relative to: {}",
        r.all.trajectories, r.preflights, r.wall_s, r.alpha, r.beta, r.reference
    );
    println!(
        "trend fed with the estimator's mean error by level subtracted for: {}",
        if r.bias_corrected.is_empty() {
            "no fault".to_owned()
        } else {
            format!("{} (estimates against the {})", r.bias_corrected.join(", "), r.level_bias_reference.unwrap_or("-"))
        }
    );
    let cross: Vec<String> =
        r.cross_talk.iter().map(|c| format!("{} by {} (slope {:.2})", c.fault, c.other, c.slope)).collect();
    println!(
        "trend fed with the estimates' cross-talk corrected for: {}",
        if cross.is_empty() { "no fault".to_owned() } else { cross.join(", ") }
    );
    println!(
        "{:28} {:>6} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8}",
        "group", "n", "αλ0.5", "αλ0.75", "mass0.5", "mass0.75", "RA0.5", "PH/life", "PHst/l", "cover"
    );
    let row = |name: &str, s: &GroupScore| {
        println!(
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
    row("all", &r.all);
    for (k, v) in &r.by_law_of_the_first_fault {
        row(&format!("first fault {k}"), v);
    }
    for (k, v) in &r.by_first_failing_fault {
        row(&format!("first to fail {k}"), v);
    }
    for (k, v) in &r.by_number_of_growing_faults {
        row(&k.replace('_', " "), v);
    }
    let ci = |l: &LambdaScore| {
        let (lo, hi) = l.alpha_lambda_median_wilson95;
        format!("[{}, {}]", f(lo), f(hi))
    };
    println!(
        "α-λ (median) over all trajectories, 95 % Wilson interval (the scatter of a finite set): λ = 0.5 {}, λ = 0.75 {}",
        ci(&r.all.lambda_half),
        ci(&r.all.lambda_three_quarters)
    );
    println!(
        "α-λ (median) of a clairvoyant predictor that knows every law up to the prediction but not a change of rate \
         still to come (the ceiling the past sets): λ = 0.5 {}, λ = 0.75 {}",
        f(r.all.lambda_half.alpha_lambda_clairvoyant),
        f(r.all.lambda_three_quarters.alpha_lambda_clairvoyant)
    );
    println!(
        "median first prediction at {} of life; median convergence {} of life",
        f(r.all.first_prediction_over_life_median),
        f(r.all.convergence_over_life_median)
    );
    let h = &r.healthy;
    println!(
        "healthy: {} trajectories, {} checks: {} with a RUL, {} with a RUL caution/warning ({} trajectories)",
        h.trajectories,
        h.checks,
        h.checks_with_a_rul,
        h.checks_with_rul_caution_or_warning,
        h.trajectories_with_any_rul_alarm
    );
    println!(
        "changes of level read (none happens): {} of {} smooth trajectories, {} of {} healthy",
        r.smooth_trajectories_with_a_level_break, r.all.trajectories, h.trajectories_with_a_level_break, h.trajectories
    );
    if !r.scenarios.is_empty() {
        println!("operational scenarios (α-λ scored from the jump or the repair; healthy checks as above):");
        println!(
            "{:38} {:>5} {:>9} {:>9} {:>8} {:>8} {:>7} {:>10}",
            "class", "n", "αλ0.5", "αλ0.75", "PH/life", "cover", "breaks", "jumps/stop"
        );
        for (name, s) in &r.scenarios {
            let g = s.score.as_ref();
            let cell = |v: Option<f64>| v.map_or("-".to_owned(), f);
            let extra = match (s.jumps_detected, s.checks_after_stop, s.rul_alarms_after_stop) {
                (Some(j), _, _) => format!("{j} read"),
                (_, Some(c), Some(a)) => format!("{a}/{c} alarms"),
                _ => "-".to_owned(),
            };
            println!(
                "{:38} {:>5} {:>9} {:>9} {:>8} {:>8} {:>7} {:>10}",
                name,
                s.trajectories,
                cell(g.map(|g| g.lambda_half.alpha_lambda_median)),
                cell(g.map(|g| g.lambda_three_quarters.alpha_lambda_median)),
                cell(g.map(|g| g.horizon_over_life_median)),
                cell(g.map(|g| g.interval_coverage)),
                s.trajectories_with_a_level_break,
                extra
            );
        }
    }
    println!("RUL update: p50 {} ms, p95 {} ms", f(r.rul_update_ms.p50), f(r.rul_update_ms.p95));
    println!("estimate error of the growing faults by true level (mean / rms, severity):");
    for (k, rows) in &r.estimate_error_by_level {
        let cells: Vec<String> = rows
            .iter()
            .map(|b| match (b.mean, b.rms) {
                (Some(m), Some(q)) if b.n > 0 => format!("{m:+.3}/{q:.3}"),
                _ => "      -      ".to_owned(),
            })
            .collect();
        println!("  {k:18} {}", cells.join(" "));
    }
}
