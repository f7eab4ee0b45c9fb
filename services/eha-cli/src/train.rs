//! `eha train`: builds the estimator of a training plan (by default the plan the product ships,
//! `models/estimator.bin`) and writes it as an estimator file (format in `eha_estimation::estimator::file`), or
//! checks a file against this build's inputs without training.

use crate::artifacts::ArtifactArgs;
use anyhow::{Context, Result};
use clap::Args;
use eha_estimation::estimator::file::{reference_differences, ESTIMATOR_FILE_FORMAT};
use eha_estimation::estimator::TrainingPlan;
use eha_nodes::artifacts::{self, Progress};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `eha train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Where to write the estimator file [default: models/estimator.bin, the shipped one, from the repository's root].
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Check FILE instead of training: that it is whole (magic, format, checksums), that its header's input hashes and
    /// training plan are this build's and these options', and that its reference unit, simulated anew, gives its
    /// precursors. Fails naming what differs.
    #[arg(long, value_name = "FILE", conflicts_with = "out")]
    check: Option<PathBuf>,
    #[command(flatten)]
    artifacts: ArtifactArgs,
}

/// The plan in words.
fn describe(p: &TrainingPlan) -> String {
    format!(
        "{} training, {} calibration ({} healthy), {} monitored, {} per plane node, {} cross-talk units, {} across the \
         envelope; degree {}",
        p.training, p.calibration, p.healthy, p.bias_cases, p.plane_units, p.cross_talk_cases, p.condition_cases, p.degree
    )
}

/// The command that rebuilds `path` for `plan`.
fn retrain_command(path: &Path, plan: &TrainingPlan) -> String {
    if path.ends_with(artifacts::SHIPPED_PATH) && *plan == TrainingPlan::shipped() {
        artifacts::RETRAIN_COMMAND.to_owned()
    } else {
        format!("eha train --out {}{}", path.display(), plan.options())
    }
}

/// Runs `eha train`.
pub fn run(args: TrainArgs) -> Result<()> {
    let options = args.artifacts.options();
    options.validate()?;
    let plan = options.plan();
    if let Some(path) = &args.check {
        return check(path, &plan);
    }
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from(artifacts::SHIPPED_PATH));
    // An unwritable destination fails now, not after the training.
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("--out {}: creating {}", out.display(), dir.display()))?;
    }
    let probe = out.with_extension("probe");
    std::fs::write(&probe, b"").with_context(|| format!("--out {}: cannot write there", out.display()))?;
    let _ = std::fs::remove_file(&probe);
    let t0 = Instant::now();
    let bar = args.artifacts.bar();
    let why = format!("eha train --out {}", out.display());
    let trained = artifacts::train(&plan, &why, bar.as_ref().map(|b| b as &dyn Progress))?;
    artifacts::write_atomic(&out, &trained.bytes)?;
    println!(
        "wrote {}: {} bytes, estimator file format {}, input hash {}",
        out.display(),
        trained.bytes.len(),
        ESTIMATOR_FILE_FORMAT,
        trained.header.key
    );
    println!("plan: {}", describe(&plan));
    println!("trained in {} ({} preflights)", artifacts::minutes(t0.elapsed().as_secs_f64()), trained.preflights);
    Ok(())
}

/// `eha train --check FILE`.
fn check(path: &Path, plan: &TrainingPlan) -> Result<()> {
    let file = artifacts::read_estimator_file(path)?;
    let mut d = file.header.differences(plan);
    d.extend(reference_differences(&file.header, &file.estimator)?);
    anyhow::ensure!(
        d.is_empty(),
        "{} does not match this build: {}; retrain it: {}",
        path.display(),
        d.join("; "),
        retrain_command(path, plan)
    );
    println!(
        "{}: matches this build: input hash {}, estimator file format {}, {} bytes",
        path.display(),
        file.header.key,
        ESTIMATOR_FILE_FORMAT,
        file.size
    );
    println!("plan: {}", describe(&file.header.plan));
    println!(
        "reference unit (seed {}): its {} precursors as trained",
        file.header.reference.seed,
        file.header.reference.precursors.len()
    );
    Ok(())
}
