//! `eha identify`: simulate one preflight on a unit with given faults, then identify them.

use crate::artifacts::{self, ArtifactArgs};
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use eha_campaigns::one_check;
use eha_estimation::alerts::AlertThresholds;
use eha_estimation::{identify, precursors, preflight};
use eha_model::{Fault, FaultLevels, Params, Preflight, Tolerances};
use std::path::{Path, PathBuf};

/// Output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// A readable table.
    Text,
    /// One JSON object.
    Json,
}

/// Arguments of `eha identify`.
#[derive(Debug, Args)]
pub struct IdentifyArgs {
    /// A fault of the simulated unit and its severity in [0, 1], e.g. `--fault torque_motor=0.4`; repeatable.
    #[arg(long = "fault", value_name = "NAME=LEVEL")]
    faults: Vec<String>,
    /// Seed of the unit's manufacturing variability and of the sensor noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also run the paper's map-intersection method on this pair (default: the pair of faults given, if two).
    #[arg(long, value_name = "A,B")]
    pair: Option<String>,
    /// Also simulate the unit's acceptance preflight (the same unit healthy, its own noise) and estimate relative
    /// to it, as the prognostics node does once it has the unit's baseline.
    #[arg(long)]
    baseline: bool,
    /// Output format.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
    /// Instead of simulating a unit: a recorded check (docs/recording.md) or a unit's folder of them, each through
    /// the prognostics node's chain in (cycle, check) order, printing each one's health report.
    #[arg(long, value_name = "PATH", conflicts_with_all = ["faults", "pair", "baseline"])]
    recording: Option<PathBuf>,
    /// With `--recording`: the fleet file whose baseline policy and remaining-life settings the chain uses (default:
    /// the built-in fleet's).
    #[arg(long, value_name = "FILE", requires = "recording")]
    config: Option<PathBuf>,
    #[command(flatten)]
    artifacts: ArtifactArgs,
}

fn parse_pair(text: &str) -> Result<(Fault, Fault)> {
    let (a, b) = text.split_once(',').with_context(|| format!("--pair `{text}` is not A,B"))?;
    let (a, b): (Fault, Fault) = (a.trim().parse()?, b.trim().parse()?);
    anyhow::ensure!(a != b, "--pair needs two different faults, got {a} twice");
    Ok((a, b))
}

/// Runs `eha identify`.
pub fn run(args: IdentifyArgs) -> Result<()> {
    if let Some(path) = &args.recording {
        return recorded(&args, path);
    }
    let mut truth = FaultLevels::NONE;
    for f in &args.faults {
        truth.apply_assignment(f).with_context(|| format!("invalid --fault `{f}`"))?;
    }
    let present: Vec<Fault> = Fault::ALL.into_iter().filter(|f| truth.get(*f) > 0.0).collect();
    let pair = match &args.pair {
        Some(p) => Some(parse_pair(p)?),
        None if present.len() == 2 => Some((present[0], present[1])),
        None => None,
    };
    let est = artifacts::estimator(&args.artifacts)?;
    let map_set = pair.map(|_| artifacts::maps(&args.artifacts, false)).transpose()?;

    let nominal = Params::nominal();
    let pf = Preflight::default();
    let unit = nominal.with_variability(&Tolerances::default(), args.seed);
    let expected = preflight::run_monitor(&nominal, &pf).context("monitoring-model preflight")?;
    let traces = preflight::run_unit(&unit, &truth, args.seed, &pf).context("simulating the preflight")?;
    let p = precursors::compute(&traces, &expected).context("computing the precursors")?;
    let baseline = if args.baseline {
        anyhow::ensure!(
            est.has_relative(),
            "--baseline: this estimator has no baseline-relative model (train it on more preflights, --training)"
        );
        Some(
            eha_estimation::acceptance_precursors(&unit, args.seed, &pf, &expected)
                .context("simulating the acceptance preflight")?,
        )
    } else {
        None
    };
    let t0 = std::time::Instant::now();
    let id = identify(&est, &AlertThresholds::default(), &p, baseline.as_ref()).context("identifying")?;
    let elapsed_ms = t0.elapsed().as_secs_f64() * 1e3;

    let map = pair.zip(map_set.as_ref()).map(|((a, b), set)| (a, b, set));
    let check = one_check::OneCheck { seed: args.seed, truth: &truth, est: &est, id: &id, p: &p, elapsed_ms, map };
    let doc = one_check::json(&check);
    match args.format {
        Format::Json => println!("{}", serde_json::to_string_pretty(&doc)?),
        Format::Text => one_check::write_text(&check, &doc, &mut std::io::stdout().lock())?,
    }
    Ok(())
}

/// `eha identify --recording PATH`: the recordings through the node's chain; the bad ones named after the reports.
fn recorded(args: &IdentifyArgs, path: &Path) -> Result<()> {
    let cfg = eha_nodes::config::FleetConfig::load(args.config.as_deref())?;
    let (def, toml) = (Preflight::default(), eha_model::sequence::PREFLIGHT_TOML);
    let (mut paths, mut recs, mut bad) = (Vec::new(), Vec::new(), Vec::new());
    let listed = eha_nodes::recordings::list(path, &def, toml);
    let total = listed.len();
    for (p, r) in listed {
        match r {
            Ok(rec) => {
                paths.push(p);
                recs.push(rec);
            }
            Err(e) => bad.push(e),
        }
    }
    let unit = recs.first().map(|r| r.manifest.unit.clone()).unwrap_or_default();
    let est = if recs.is_empty() { None } else { Some(artifacts::estimator(&args.artifacts)?) };
    let reports = est.map(|e| eha_nodes::report::replay_recordings(&cfg, &unit, &e, &recs)).unwrap_or_default();
    let mut json_reports = Vec::new();
    for (p, r) in paths.iter().zip(reports) {
        match r {
            Ok(r) if args.format == Format::Json => json_reports.push(r),
            Ok(r) => println!("{}", eha_dashboard::text::line(&r)),
            Err(e) => bad.push(format!("{}: {e}", p.display())),
        }
    }
    if args.format == Format::Json {
        println!("{}", serde_json::to_string_pretty(&json_reports)?);
    }
    anyhow::ensure!(total > 0, "{}: no recording found", path.display());
    anyhow::ensure!(bad.is_empty(), "{} of {} recordings not assessed:\n  {}", bad.len(), total, bad.join("\n  "));
    Ok(())
}
