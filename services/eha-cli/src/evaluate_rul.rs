//! `eha evaluate-rul`: simulated run-to-failure trajectories through the real estimation chain (detailed-model
//! preflight with unit variability and noise → precursors → six-fault estimator → trend → remaining life), scored
//! with the Saxena metrics.
//!
//! A trajectory is one unit (its own manufacturing variability) with one to three of the faults the checks resolve
//! growing, each by its own law, until the first of them reaches 1 (the true end of life):
//! - `linear`: constant rate from a random initial level in [0, 0.2];
//! - `exponential`: `L0 + (1 − L0)(e^{k t/T} − 1)/(e^k − 1)`, curvature `k` in [1, 3];
//! - `rate_change`: linear, the rate multiplied by a factor in [0.5, 3] at 30–70 % of the fault's life.
//!
//! Each fault's life is drawn in [100, 400] flight cycles; the other faults stay at constant random levels (the two
//! the checks do not resolve up to 0.3, the others up to 0.15 or 0). A preflight runs every `life/50` cycles, so
//! about 50 per trajectory. Healthy trajectories (nothing grows) measure RUL false alarms.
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
use eha_estimation::{precursors, preflight, BaselineTrust};
use eha_model::{Fault, FaultLevels, Params, Preflight, Tolerances};
use eha_nodes::config::RulSettings;
use eha_rul::metrics::{wilson_interval, Prediction, Profile};
use eha_rul::unit::assess;
use eha_rul::{FaultSeries, Observation, UnitConfig};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde_json::{json, Value};
use std::time::Instant;

/// Two-sided 95 % normal quantile, for the Wilson interval of a pass fraction.
const WILSON_Z95: f64 = 1.959_964;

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

fn parse_model(s: &str) -> Result<eha_rul::ModelKind, String> {
    eha_rul::ModelKind::ALL
        .into_iter()
        .find(|m| m.as_str() == s)
        .ok_or_else(|| format!("unknown model `{s}` (linear, exponential, rate_change, stationary)"))
}

/// A growing fault's law, written in the trace as data: `{"kind": "linear"}`, `{"kind": "exponential", "k": 3.0}`,
/// `{"kind": "rate_change", "at": 0.4, "factor": 2.5}`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
enum Law {
    Linear,
    Exponential { k: f64 },
    RateChange { at: f64, factor: f64 },
}

impl Law {
    fn name(&self) -> &'static str {
        match self {
            Law::Linear => "linear",
            Law::Exponential { .. } => "exponential",
            Law::RateChange { .. } => "rate_change",
        }
    }

    /// Level at cycle `t` of a fault starting at `l0` and reaching 1 at `life`.
    fn level(&self, l0: f64, life: f64, t: f64) -> f64 {
        let x = (t / life).max(0.0);
        let v = match *self {
            Law::Linear => l0 + (1.0 - l0) * x,
            Law::Exponential { k } => l0 + (1.0 - l0) * (k * x).exp_m1() / k.exp_m1(),
            Law::RateChange { at, factor } => {
                // r1·at + r2·(1 − at) = 1 − l0 with r2 = factor·r1 (in units of the life).
                let r1 = (1.0 - l0) / (at + factor * (1.0 - at));
                l0 + if x <= at { r1 * x } else { r1 * at + factor * r1 * (x - at) }
            }
        };
        v.clamp(0.0, 1.0)
    }
}

#[derive(Debug, Clone)]
struct Growth {
    fault: Fault,
    law: Law,
    l0: f64,
    life: f64,
}

impl Growth {
    /// The cycle where the fault would reach 1 if the law as it stands at cycle `t` went on: its true life, except
    /// for a change of rate still to come, which is unknowable at `t` (the rate before it continues).
    fn foreseeable_life(&self, t: f64) -> f64 {
        match self.law {
            // The rate before the change, r1 = (1 − l0) / (at + factor·(1 − at)) per life, reaches 1 after
            // (at + factor·(1 − at)) lives.
            Law::RateChange { at, factor } if at * self.life > t => self.life * (at + factor * (1.0 - at)),
            _ => self.life,
        }
    }
}

#[derive(Debug, Clone)]
struct Trajectory {
    unit_seed: u64,
    base: [f64; 6],
    growing: Vec<Growth>,
    /// True end of life (cycles); +∞ when nothing grows.
    eol: f64,
    step: f64,
}

impl Trajectory {
    fn levels(&self, t: f64) -> [f64; 6] {
        let mut l = self.base;
        for g in &self.growing {
            l[g.fault.index()] = g.law.level(g.l0, g.life, t);
        }
        l
    }

    /// The end of life a clairvoyant predictor would give at cycle `t`: it knows every growing fault's law and
    /// parameters, but not a change of rate still to come ([`Growth::foreseeable_life`]).
    fn foreseeable_eol(&self, t: f64) -> f64 {
        self.growing.iter().map(|g| g.foreseeable_life(t)).fold(f64::INFINITY, f64::min)
    }

    /// The growing fault that reaches its limit first (it sets the end of life); None when nothing grows.
    fn first_to_fail(&self) -> Option<&Growth> {
        self.growing.iter().min_by(|a, b| a.life.total_cmp(&b.life))
    }
}

fn draw(rng: &mut impl Rng, est: &Estimator, healthy: bool, checks: usize) -> Trajectory {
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
    Trajectory { unit_seed: rng.gen(), base, growing, eol, step: (span / checks as f64).max(1.0).round() }
}

/// One trajectory's outcome.
struct Run {
    traj: Trajectory,
    profile: Profile,
    /// Checks whose RUL raised caution or warning (healthy trajectories: false alarms).
    rul_alarms: usize,
    /// Checks with a RUL (healthy trajectories).
    with_rul: usize,
    checks: usize,
    /// Predictions whose 90 % interval holds the true remaining life.
    covered: usize,
    /// RUL computation times, ms.
    rul_ms: Vec<f64>,
    /// Each check's estimate of each growing fault: (fault, true level, estimated level).
    errors: Vec<(Fault, f64, f64)>,
    /// Check by check: (cycle, true levels, estimates (level, low, high) of the resolvable faults, RUL (median, low, high)).
    log: Vec<Value>,
}

#[allow(clippy::too_many_arguments)]
fn run_one(
    oracle: Option<(f64, f64)>,
    (reference, cross_check_acceptance): (BaselineChoice, bool),
    traj: Trajectory,
    nominal: &Params,
    pf: &Preflight,
    expected: &preflight::PreflightTraces,
    est: &Estimator,
    ucfg: &UnitConfig,
    settings: &RulSettings,
) -> Result<Run> {
    let unit = nominal.with_variability(&Tolerances::default(), traj.unit_seed);
    let resolvable: Vec<Fault> = Fault::ALL.iter().copied().filter(|f| est.identifiable(*f)).collect();
    let mut series: Vec<FaultSeries> =
        resolvable.iter().map(|f| FaultSeries { name: f.as_str().into(), obs: Vec::new() }).collect();
    let end = if traj.eol.is_finite() { traj.eol } else { traj.step * 50.0 };
    let (mut predictions, mut rul_alarms, mut with_rul, mut covered, mut checks) = (Vec::new(), 0, 0, 0, 0);
    let mut rul_ms = Vec::new();
    let mut errors = Vec::new();
    let mut log = Vec::new();
    let mut baseline = match reference {
        BaselineChoice::Acceptance if oracle.is_none() => {
            Some(eha_estimation::acceptance_precursors(&unit, traj.unit_seed, pf, expected)?)
        }
        _ => None,
    };
    // Each fault's alert at the latest check (what gates a remaining life's alarm, as in the node).
    let mut alerts = [Alert::Nominal; 6];
    // What this check's estimates are relative to (`oracle`, `baseline`, `population`), and whether it dropped the
    // baseline (for the trace).
    let (mut reference_now, mut dropped) = ("oracle", false);
    // The mean-error table the trend's estimates of `corrected` are corrected by (as in the prognostics node).
    let corrected = settings.bias_corrected_faults();
    let bias = est.level_bias();
    let mut k = 0u64;
    loop {
        let t = k as f64 * traj.step;
        if t >= end {
            break;
        }
        // The estimator's own estimates at this check (before any correction), for the trace and the error table.
        let mut raw: Vec<(Fault, [f64; 3])> = Vec::new();
        let noise = traj.unit_seed.wrapping_mul(1_000_003).wrapping_add(k);
        let truth = traj.levels(t);
        if let Some((sd, bias_sd)) = oracle {
            let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(noise);
            for (s, f) in series.iter_mut().zip(&resolvable) {
                // The bias is fixed per unit and fault: drawn from a generator seeded by them only.
                let mut brng = rand_pcg::Pcg64Mcg::seed_from_u64(traj.unit_seed ^ ((f.index() as u64 + 1) * 0x9e37));
                let bias = bias_sd * rand_distr::Distribution::<f64>::sample(&rand_distr::StandardNormal, &mut brng);
                let e: f64 = rand_distr::Distribution::<f64>::sample(&rand_distr::StandardNormal, &mut rng);
                let level = (truth[f.index()] + bias + sd * e).clamp(0.0, 1.0);
                let half = 1.96 * (sd * sd + bias_sd * bias_sd).sqrt();
                let (low, high) = ((level - half).max(0.0), (level + half).min(1.0));
                alerts[f.index()] = AlertThresholds::default()
                    .classify(&LevelEstimate { level, low, high }, est.healthy_reach(*f, Reference::Baseline));
                raw.push((*f, [level, low, high]));
                s.obs.push(Observation { cycle: t, level, low, high });
            }
        } else {
            let levels = FaultLevels::from_array(truth)?;
            let traces = preflight::run_unit(&unit, &levels, noise, pf)?;
            let p = precursors::compute(&traces, expected)?;
            // As the prognostics node: relative to the baseline, cross-checked against the population.
            let trust = match reference {
                BaselineChoice::Acceptance if !cross_check_acceptance => BaselineTrust::Asserted,
                _ => BaselineTrust::CrossChecked,
            };
            let (id, distrusted) = eha_estimation::identify_checked(
                est,
                &AlertThresholds::default(),
                &p,
                baseline.as_ref().map(|b| (b, trust)),
            )?;
            alerts = id.alerts;
            (reference_now, dropped) = (id.reference.as_str(), distrusted);
            if distrusted {
                baseline = None;
                for s in &mut series {
                    s.obs.clear();
                }
            }
            if reference == BaselineChoice::FirstCheck
                && baseline.is_none()
                && !distrusted
                && eha_estimation::qualifies_as_baseline(est, &id)
            {
                // As the prognostics node does: this check becomes the unit's baseline, and the trend restarts
                // on estimates relative to it.
                baseline = Some(p);
                for s in &mut series {
                    s.obs.clear();
                }
            } else {
                let bias = bias.filter(|b| b.reference == id.reference);
                for (s, f) in series.iter_mut().zip(&resolvable) {
                    let mut e = id.estimate[f.index()];
                    raw.push((*f, [e.level, e.low, e.high]));
                    if let Some(b) = bias.filter(|_| corrected.contains(f)) {
                        e = b.correct(*f, e);
                    }
                    s.obs.push(Observation { cycle: t, level: e.level, low: e.low, high: e.high });
                }
            }
        }
        for g in &traj.growing {
            if let Some((_, e)) = raw.iter().find(|(f, _)| *f == g.fault) {
                errors.push((g.fault, truth[g.fault.index()], e[0]));
            }
        }
        checks += 1;
        let t0 = Instant::now();
        // The cross-talk slopes were measured against baselines: estimates against the population (a dropped
        // baseline, or before the first check that qualifies) take none, as in the node (`trend_cross_talk`).
        let life = if reference_now == Reference::Population.as_str() && !ucfg.cross_talk.is_empty() {
            assess(&series, &UnitConfig { cross_talk: Vec::new(), ..ucfg.clone() })?
        } else {
            assess(&series, ucfg)?
        };
        rul_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        let started = series[0].obs.len() >= ucfg.min_reports;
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
            "baseline_dropped": dropped,
        }));
        if let Some(l) = &life.life {
            with_rul += 1;
            let driver = l.driver.parse::<Fault>().map_or(Alert::Nominal, |f| alerts[f.index()]);
            if settings.alert(l.low, driver).is_some() {
                rul_alarms += 1;
            }
            if traj.eol.is_finite() {
                let r = traj.eol - t;
                covered += usize::from(l.low <= r && (r <= l.high || l.high.is_infinite()));
            }
        }
        if started && (life.life.is_some() || !predictions.is_empty()) {
            // From the first prediction on, a check without one counts as a prediction at +∞.
            predictions.push(Prediction { t, draws: if life.life.is_some() { life.draws } else { Vec::new() } });
        }
        k += 1;
    }
    Ok(Run {
        profile: Profile { t_eol: traj.eol, predictions },
        traj,
        rul_alarms,
        with_rul,
        checks,
        covered,
        rul_ms,
        errors,
        log,
    })
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Scores of a group of trajectories.
fn score(runs: &[&Run], alpha: f64, beta: f64) -> Value {
    let n = runs.len();
    let mut out = serde_json::Map::new();
    out.insert("trajectories".into(), json!(n));
    for lambda in [0.5, 0.75] {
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
        out.insert(
            format!("lambda_{lambda}"),
            json!({
                "alpha_lambda_median": pass_m as f64 / n.max(1) as f64,
                "alpha_lambda_median_wilson95": wilson_interval(pass_m, n, WILSON_Z95),
                "alpha_lambda_mass": pass_p as f64 / n.max(1) as f64,
                "alpha_lambda_clairvoyant": pass_c as f64 / n.max(1) as f64,
                "relative_accuracy_median": median(&mut ra),
            }),
        );
    }
    let mut ph: Vec<f64> = runs.iter().map(|r| r.profile.horizon(alpha).first / r.profile.t_eol).collect();
    let mut phs: Vec<f64> = runs.iter().map(|r| r.profile.horizon(alpha).stable / r.profile.t_eol).collect();
    let mut conv: Vec<f64> = runs.iter().filter_map(|r| r.profile.convergence()).collect();
    let mut tp: Vec<f64> =
        runs.iter().map(|r| r.profile.predictions.first().map_or(f64::NAN, |p| p.t / r.profile.t_eol)).collect();
    let preds: usize = runs.iter().map(|r| r.profile.predictions.iter().filter(|p| !p.draws.is_empty()).count()).sum();
    let covered: usize = runs.iter().map(|r| r.covered).sum();
    out.insert("horizon_over_life_median".into(), json!(median(&mut ph)));
    out.insert("stable_horizon_over_life_median".into(), json!(median(&mut phs)));
    out.insert("convergence_over_life_median".into(), json!(median(&mut conv)));
    out.insert("first_prediction_over_life_median".into(), json!(median(&mut tp)));
    out.insert("interval_coverage".into(), json!(covered as f64 / preds.max(1) as f64));
    Value::Object(out)
}

/// `eha evaluate-rul`.
pub fn run(args: EvaluateRulArgs) -> Result<()> {
    anyhow::ensure!(args.trajectories >= 1, "--trajectories must be at least 1");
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
    let slopes = (args.oracle_noise.is_none() && args.reference != BaselineChoice::Population)
        .then(|| est.cross_talk())
        .flatten();
    let mut ucfg = settings.unit_config_with(slopes);
    if !args.models.is_empty() {
        ucfg.trend.models = args.models.clone();
    }
    ucfg.trend.systematic_scale = args.systematic_scale;
    if let Some(m) = args.memory {
        ucfg.trend.memory = m;
    }
    ucfg.validate().context("--models / --systematic-scale / --memory")?;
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
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(args.seed);
    let trajs: Vec<Trajectory> = (0..args.trajectories + args.healthy)
        .map(|i| draw(&mut rng, &est, i >= args.trajectories, args.checks))
        .collect();
    let pb = if args.artifacts.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(trajs.len() as u64)
    };
    let t0 = Instant::now();
    let runs: Vec<Run> = trajs
        .into_par_iter()
        .map(|t| {
            let r = run_one(
                oracle,
                (args.reference, args.cross_check_acceptance),
                t,
                &nominal,
                &pf,
                &expected,
                &est,
                &ucfg,
                &settings,
            );
            pb.inc(1);
            r
        })
        .collect::<Result<_>>()?;
    pb.finish_and_clear();
    let wall = t0.elapsed().as_secs_f64();
    // The faults whose estimates the trend took corrected (none for the oracle, or without a table).
    let bias_corrected: Vec<&str> = if oracle.is_some() || est.level_bias().is_none() {
        Vec::new()
    } else {
        settings.bias_corrected_faults().iter().map(|f| f.as_str()).collect()
    };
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
            let growing: Vec<Value> = r
                .traj
                .growing
                .iter()
                .map(|g| json!({"fault": g.fault.as_str(), "law": g.law, "l0": g.l0, "life": g.life}))
                .collect();
            let t = |l| r.profile.alpha_lambda(l, args.alpha, args.beta);
            writeln!(
                f,
                "{}",
                json!({"eol": if r.traj.eol.is_finite() { json!(r.traj.eol) } else { Value::Null },
                "growing": growing, "alpha_lambda_0.5": t(0.5), "alpha_lambda_0.75": t(0.75),
                "bias_corrected": &bias_corrected, "level_bias": &level_bias, "cross_talk": &ucfg.cross_talk,
                "checks": r.log})
            )?;
        }
    }
    let (failing, healthy): (Vec<&Run>, Vec<&Run>) = runs.iter().partition(|r| r.traj.eol.is_finite());
    let mut by_law = serde_json::Map::new();
    for law in ["linear", "exponential", "rate_change"] {
        let group: Vec<&Run> =
            failing.iter().copied().filter(|r| r.traj.first_to_fail().is_some_and(|g| g.law.name() == law)).collect();
        by_law.insert(law.into(), score(&group, args.alpha, args.beta));
    }
    let mut by_fault = serde_json::Map::new();
    for fault in Fault::ALL {
        let group: Vec<&Run> =
            failing.iter().copied().filter(|r| r.traj.first_to_fail().is_some_and(|g| g.fault == fault)).collect();
        if !group.is_empty() {
            by_fault.insert(fault.as_str().into(), score(&group, args.alpha, args.beta));
        }
    }
    let mut multi = serde_json::Map::new();
    for n in 1..=3 {
        let group: Vec<&Run> = failing.iter().copied().filter(|r| r.traj.growing.len() == n).collect();
        multi.insert(format!("{n}_growing"), score(&group, args.alpha, args.beta));
    }
    let healthy_checks: usize = healthy.iter().map(|r| r.checks).sum();
    let mut ms: Vec<f64> = runs.iter().flat_map(|r| r.rul_ms.iter().copied()).collect();
    let report = json!({
        "alpha": args.alpha,
        "beta": args.beta,
        "seed": args.seed,
        "bias_corrected": &bias_corrected,
        // The cross-talk corrections the trend's input took (fault, other, slope).
        "cross_talk": &ucfg.cross_talk,
        // The estimates the table was measured on, and the only ones it corrects.
        "level_bias_reference": est.level_bias().map(|b| b.reference.as_str()),
        "reference": if oracle.is_some() { "oracle" } else { args.reference.name() },
        "cross_check_acceptance": args.cross_check_acceptance,
        "all": score(&failing, args.alpha, args.beta),
        "by_law_of_the_first_fault": by_law,
        "by_first_failing_fault": by_fault,
        "by_number_of_growing_faults": multi,
        "estimate_error_by_level": error_by_level(&failing),
        "healthy": {
            "trajectories": healthy.len(),
            "checks": healthy_checks,
            "checks_with_a_rul": healthy.iter().map(|r| r.with_rul).sum::<usize>(),
            "checks_with_rul_caution_or_warning": healthy.iter().map(|r| r.rul_alarms).sum::<usize>(),
            "trajectories_with_any_rul_alarm": healthy.iter().filter(|r| r.rul_alarms > 0).count(),
        },
        "rul_update_ms": {"p50": percentile(&mut ms, 0.5), "p95": percentile(&mut ms, 0.95)},
        "preflights": runs.iter().map(|r| r.checks).sum::<usize>(),
        "wall_s": wall,
    });
    match args.format {
        Format::Json => println!("{}", serde_json::to_string_pretty(&report)?),
        Format::Text => print_text(&report),
    }
    Ok(())
}

/// The estimator's error on the growing faults, by tenth of the true level: count, mean (the bias, which a trend
/// reads as a change of rate when it varies with the level) and root mean square, severity.
fn error_by_level(runs: &[&Run]) -> Value {
    let mut bins: std::collections::BTreeMap<&'static str, [(usize, f64, f64); 10]> = Default::default();
    for &(fault, truth, est) in runs.iter().flat_map(|r| &r.errors) {
        let b = &mut bins.entry(fault.as_str()).or_insert([(0, 0.0, 0.0); 10])[((truth * 10.0) as usize).min(9)];
        b.0 += 1;
        b.1 += est - truth;
        b.2 += (est - truth).powi(2);
    }
    let out: serde_json::Map<String, Value> = bins
        .into_iter()
        .map(|(name, b)| {
            let rows: Vec<Value> = b
                .iter()
                .enumerate()
                .map(|(i, (n, s, s2))| {
                    let n_f = (*n).max(1) as f64;
                    json!({"level": [i as f64 / 10.0, (i + 1) as f64 / 10.0], "n": n,
                        "mean": if *n > 0 { json!(s / n_f) } else { Value::Null },
                        "rms": if *n > 0 { json!((s2 / n_f).sqrt()) } else { Value::Null }})
                })
                .collect();
            (name.to_owned(), Value::Array(rows))
        })
        .collect();
    Value::Object(out)
}

fn print_text(r: &Value) {
    let f = |v: &Value| v.as_f64().map_or("-".to_owned(), |x| format!("{x:.3}"));
    println!(
        "remaining useful life over {} run-to-failure trajectories ({} preflights, {:.0} s), α = {}, β = {}, estimates relative to: {}",
        r["all"]["trajectories"],
        r["preflights"],
        r["wall_s"].as_f64().unwrap_or(0.0),
        r["alpha"],
        r["beta"],
        r["reference"]
    );
    let corrected: Vec<&str> =
        r["bias_corrected"].as_array().map(|a| a.iter().filter_map(Value::as_str).collect()).unwrap_or_default();
    println!(
        "trend fed with the estimator's mean error by level subtracted for: {}",
        if corrected.is_empty() {
            "no fault".to_owned()
        } else {
            format!(
                "{} (estimates against the {})",
                corrected.join(", "),
                r["level_bias_reference"].as_str().unwrap_or("-")
            )
        }
    );
    let cross: Vec<String> = r["cross_talk"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|c| {
                    format!(
                        "{} by {} (slope {:.2})",
                        c["fault"].as_str().unwrap_or("?"),
                        c["other"].as_str().unwrap_or("?"),
                        c["slope"].as_f64().unwrap_or(f64::NAN)
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    println!(
        "trend fed with the estimates' cross-talk corrected for: {}",
        if cross.is_empty() { "no fault".to_owned() } else { cross.join(", ") }
    );
    println!(
        "{:28} {:>6} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8}",
        "group", "n", "αλ0.5", "αλ0.75", "mass0.5", "mass0.75", "RA0.5", "PH/life", "PHst/l", "cover"
    );
    let row = |name: &str, s: &Value| {
        println!(
            "{:28} {:>6} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8}",
            name,
            s["trajectories"],
            f(&s["lambda_0.5"]["alpha_lambda_median"]),
            f(&s["lambda_0.75"]["alpha_lambda_median"]),
            f(&s["lambda_0.5"]["alpha_lambda_mass"]),
            f(&s["lambda_0.75"]["alpha_lambda_mass"]),
            f(&s["lambda_0.5"]["relative_accuracy_median"]),
            f(&s["horizon_over_life_median"]),
            f(&s["stable_horizon_over_life_median"]),
            f(&s["interval_coverage"]),
        )
    };
    row("all", &r["all"]);
    for (k, v) in r["by_law_of_the_first_fault"].as_object().into_iter().flatten() {
        row(&format!("first fault {k}"), v);
    }
    for (k, v) in r["by_first_failing_fault"].as_object().into_iter().flatten() {
        row(&format!("first to fail {k}"), v);
    }
    for (k, v) in r["by_number_of_growing_faults"].as_object().into_iter().flatten() {
        row(&k.replace('_', " "), v);
    }
    let ci = |l: &str| {
        let c = &r["all"][l]["alpha_lambda_median_wilson95"];
        format!("[{}, {}]", f(&c[0]), f(&c[1]))
    };
    println!(
        "α-λ (median) over all trajectories, 95 % Wilson interval (the scatter of a finite set): λ = 0.5 {}, λ = 0.75 {}",
        ci("lambda_0.5"),
        ci("lambda_0.75")
    );
    println!(
        "α-λ (median) of a clairvoyant predictor that knows every law up to the prediction but not a change of rate \
         still to come (the ceiling the past sets): λ = 0.5 {}, λ = 0.75 {}",
        f(&r["all"]["lambda_0.5"]["alpha_lambda_clairvoyant"]),
        f(&r["all"]["lambda_0.75"]["alpha_lambda_clairvoyant"])
    );
    println!(
        "median first prediction at {} of life; median convergence {} of life",
        f(&r["all"]["first_prediction_over_life_median"]),
        f(&r["all"]["convergence_over_life_median"])
    );
    let h = &r["healthy"];
    println!(
        "healthy: {} trajectories, {} checks: {} with a RUL, {} with a RUL caution/warning ({} trajectories)",
        h["trajectories"],
        h["checks"],
        h["checks_with_a_rul"],
        h["checks_with_rul_caution_or_warning"],
        h["trajectories_with_any_rul_alarm"]
    );
    println!("RUL update: p50 {} ms, p95 {} ms", f(&r["rul_update_ms"]["p50"]), f(&r["rul_update_ms"]["p95"]));
    println!("estimate error of the growing faults by true level (mean / rms, severity):");
    for (k, rows) in r["estimate_error_by_level"].as_object().into_iter().flatten() {
        let cells: Vec<String> = rows
            .as_array()
            .into_iter()
            .flatten()
            .map(|b| {
                if b["n"] == 0 {
                    "      -      ".to_owned()
                } else {
                    format!("{:+.3}/{:.3}", b["mean"].as_f64().unwrap_or(0.0), b["rms"].as_f64().unwrap_or(0.0))
                }
            })
            .collect();
        println!("  {k:18} {}", cells.join(" "));
    }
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
        let traj = Trajectory { unit_seed: 0, base: [0.0; 6], growing: vec![g.clone(), slow], eol: 200.0, step: 4.0 };
        assert!((traj.foreseeable_eol(t2) - g.foreseeable_life(t2).min(300.0)).abs() < 1e-12);
    }
}
