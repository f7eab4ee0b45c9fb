//! `eha evaluate-rul`: the options of the remaining-life campaign (`eha_campaigns::rul`) and its output.

use crate::artifacts::{self, ArtifactArgs};
use crate::evaluate::{bar, Format};
use anyhow::{Context, Result};
use clap::Args;
use eha_campaigns::rul::{self, Campaign};
use eha_model::Fault;
use eha_prognostics::scenario::Class;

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

impl From<BaselineChoice> for rul::BaselineChoice {
    fn from(c: BaselineChoice) -> Self {
        match c {
            BaselineChoice::Acceptance => rul::BaselineChoice::Acceptance,
            BaselineChoice::FirstCheck => rul::BaselineChoice::FirstCheck,
            BaselineChoice::Population => rul::BaselineChoice::Population,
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
    /// Each check at an oil temperature and a supply drawn over the envelope (configs/conditions.toml).
    #[arg(long)]
    conditions: bool,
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

/// `eha evaluate-rul`.
pub fn run(args: EvaluateRulArgs) -> Result<()> {
    let campaign = Campaign {
        trajectories: args.trajectories,
        healthy: args.healthy,
        checks: args.checks,
        seed: args.seed,
        alpha: args.alpha,
        beta: args.beta,
        models: args.models.clone(),
        systematic_scale: args.systematic_scale,
        memory: args.memory,
        oracle_noise: args.oracle_noise,
        oracle_bias: args.oracle_bias,
        reference: args.reference.into(),
        cross_check_acceptance: args.cross_check_acceptance,
        bias_corrected: args.bias_corrected.as_ref().map(|v| v.iter().flatten().copied().collect()),
        cross_talk: !args.no_cross_talk,
        level_breaks: !args.no_level_breaks,
        scenarios: match &args.scenarios {
            Some(v) if v.is_empty() => Class::SCENARIOS.to_vec(),
            Some(v) => v.clone(),
            None => Vec::new(),
        },
        scenario_trajectories: args.scenario_trajectories,
        conditions: args.conditions,
    };
    campaign.validate()?;
    let est = artifacts::estimator(&args.artifacts)?;
    anyhow::ensure!(
        !campaign.needs_relative() || est.has_relative(),
        "--reference {} needs the estimator's baseline-relative model, which {} training preflights are too few \
         to fit (--training; or --reference population)",
        campaign.reference.name().replace('_', "-"),
        args.artifacts.training
    );
    let pb = bar(args.artifacts.quiet, campaign.units());
    let evaluation = rul::run(&campaign, &est, &|| pb.inc(1));
    pb.finish_and_clear();
    let evaluation = evaluation?;
    if let Some(path) = &args.trace {
        let file = std::fs::File::create(path).with_context(|| format!("creating --trace {}", path.display()))?;
        evaluation.write_trace(std::io::BufWriter::new(file)).with_context(|| format!("--trace {}", path.display()))?;
    }
    match args.format {
        Format::Json => println!("{}", serde_json::to_string_pretty(&evaluation.report)?),
        Format::Text => rul::write_text(&evaluation.report, &mut std::io::stdout().lock())?,
    }
    Ok(())
}
