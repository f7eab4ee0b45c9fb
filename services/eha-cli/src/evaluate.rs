//! `eha evaluate`: the options of the identification campaign (`eha_campaigns::identification`) and its output.

use crate::artifacts::{self, ArtifactArgs};
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use eha_campaigns::identification::{self, Campaign};

/// Output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// Readable tables.
    Text,
    /// One JSON object.
    Json,
}

/// Arguments of `eha evaluate`.
#[derive(Debug, Args)]
pub struct EvaluateArgs {
    /// Faulty cases, split evenly between random pairs and random six-fault combinations.
    #[arg(long, default_value_t = 600)]
    cases: usize,
    /// Healthy units checked for false alarms.
    #[arg(long, default_value_t = 1000)]
    healthy: usize,
    /// Seed of the campaign (units, faults, noise).
    #[arg(long, default_value_t = 3)]
    seed: u64,
    /// Output format.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
    /// Also write every case to this file, one JSON object per line: `kind`, `unit_seed`, `truth` and the
    /// identification against the population and against the unit's baseline (names, levels, intervals, alerts).
    #[arg(long, value_name = "FILE")]
    cases_out: Option<std::path::PathBuf>,
    /// Check at oil temperatures and supplies drawn over the envelope (configs/conditions.toml), scored per band.
    #[arg(long)]
    conditions: bool,
    /// With --conditions: every check at this oil temperature, °C.
    #[arg(long, requires = "conditions", allow_negative_numbers = true)]
    oil_temperature: Option<f64>,
    /// With --conditions: the oil temperature of each unit's baseline, °C.
    #[arg(long, requires = "conditions", default_value_t = 20.0, allow_negative_numbers = true)]
    baseline_temperature: f64,
    /// With --conditions: the monitoring model at the reference conditions, not the measured ones (as before).
    #[arg(long, requires = "conditions")]
    monitor_at_reference: bool,
    #[command(flatten)]
    artifacts: ArtifactArgs,
}

/// The progress bar of a campaign of `units` units (hidden with `--quiet`).
pub(crate) fn bar(quiet: bool, units: usize) -> indicatif::ProgressBar {
    if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(units as u64)
    }
}

/// Runs `eha evaluate`.
pub fn run(args: EvaluateArgs) -> Result<()> {
    if args.conditions {
        return across_the_envelope(&args);
    }
    let campaign = Campaign { cases: args.cases, healthy: args.healthy, seed: args.seed };
    campaign.validate()?;
    // Opened first, so that a bad path fails before the campaign, not after it.
    let cases_file = match &args.cases_out {
        Some(path) => Some(std::fs::File::create(path).with_context(|| format!("--cases-out {}", path.display()))?),
        None => None,
    };
    let est = artifacts::estimator(&args.artifacts)?;
    let maps = artifacts::maps(&args.artifacts, false)?;
    let pb = bar(args.artifacts.quiet, campaign.units());
    let evaluation = identification::run(&campaign, &est, &maps, &|| pb.inc(1));
    pb.finish_and_clear();
    let evaluation = evaluation?;
    if let (Some(path), Some(file)) = (&args.cases_out, cases_file) {
        let w = std::io::BufWriter::new(file);
        evaluation.write_cases(w).with_context(|| format!("--cases-out {}", path.display()))?;
    }
    match args.format {
        Format::Json => println!("{}", serde_json::to_string_pretty(&evaluation.report)?),
        Format::Text => identification::write_text(&evaluation.report, &mut std::io::stdout().lock())?,
    }
    Ok(())
}

/// `eha evaluate --conditions`.
fn across_the_envelope(args: &EvaluateArgs) -> Result<()> {
    let c = eha_campaigns::conditions::ConditionsCampaign {
        cases: args.cases,
        healthy: args.healthy,
        seed: args.seed,
        oil_temperature_c: args.oil_temperature,
        baseline_temperature_c: args.baseline_temperature,
        monitor_at_reference: args.monitor_at_reference,
    };
    let est = artifacts::estimator(&args.artifacts)?;
    let pb = bar(args.artifacts.quiet, c.cases + c.healthy);
    let report = eha_campaigns::conditions::run(&c, &est, &|| pb.inc(1));
    pb.finish_and_clear();
    let report = report?;
    match args.format {
        Format::Json => println!("{}", serde_json::to_string_pretty(&report)?),
        Format::Text => eha_campaigns::conditions::write_text(&report, &mut std::io::stdout().lock())?,
    }
    Ok(())
}
