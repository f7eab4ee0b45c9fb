//! The options of the commands that need maps or the estimator, and the progress bar of their builds: the
//! loading, caching and training are `eha_nodes::artifacts`', the estimator file `eha_estimation::estimator::file`.

use anyhow::Result;
use eha_estimation::estimator::{
    Estimator, DEFAULT_BIAS_CASES, DEFAULT_CALIBRATION, DEFAULT_CROSS_TALK_CASES, DEFAULT_DEGREE, DEFAULT_PLANE_UNITS,
    DEFAULT_TRAINING, SIMULATING,
};
use eha_estimation::maps::MapSet;
use eha_nodes::artifacts::{self as nodes, ArtifactOptions, Progress};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::OnceLock;
use std::time::Duration;

/// The common options of the commands that need maps or the estimator.
#[derive(Debug, Clone, clap::Args)]
pub struct ArtifactArgs {
    /// Folder of the cached maps and estimators (the shipped estimator needs none).
    #[arg(long, env = "EHA_CACHE_DIR", default_value = ".eha-cache")]
    pub cache_dir: PathBuf,
    /// Estimator file to use instead of the shipped one (written by `eha train --out FILE`), on its own training
    /// plan: the training options are then ignored. It must have been trained on this build's inputs.
    #[arg(long, env = "EHA_ESTIMATOR", value_name = "FILE", conflicts_with = "no_shipped_estimator")]
    pub estimator: Option<PathBuf>,
    /// Do not use the estimator shipped with this build: load it from the cache folder or train it anew.
    #[arg(long)]
    pub no_shipped_estimator: bool,
    /// Grid levels per axis of the failure maps (11 = steps of 0.1).
    #[arg(long, default_value_t = 11)]
    pub resolution: usize,
    /// Training units of the six-fault estimator's surrogate (each simulated faulty and healthy).
    #[arg(long, default_value_t = DEFAULT_TRAINING)]
    pub training: usize,
    /// Polynomial degree of the estimator's surrogate (1 to 4). Its baseline-relative model needs four training units
    /// per coefficient (degree 4: about 1100 for one baseline component, 3300 for the 21 of the default set); with
    /// fewer, the estimator has only the population reference.
    #[arg(long, default_value_t = DEFAULT_DEGREE, value_parser = clap::value_parser!(u32).range(1..=4))]
    pub surrogate_degree: u32,
    /// Held-out preflights that calibrate the estimator's intervals (and half as many healthy units, checked twice,
    /// that measure how high healthy units' intervals reach, for the alerts).
    #[arg(long, default_value_t = DEFAULT_CALIBRATION)]
    pub calibration: usize,
    /// Simulated monitored units (one to three faults growing) on which the estimator's mean error by level is
    /// measured and stored beside it, for the remaining-life trend's bias correction (`rul.bias_corrected`).
    #[arg(long, default_value_t = DEFAULT_BIAS_CASES, value_parser = clap::value_parser!(u64).range(20..))]
    pub bias_cases: u64,
    /// Simulated units per node of the estimator's grid correction in the jack-friction / corner-rounding plane
    /// (63 nodes; 0, the default, for none; 16 is the setting measured): the relative model's mean error on jack
    /// friction there, where the seals' wear meets a little rounding of the valve's corners, taken out of its
    /// likelihood. It halves that mean error but not the remaining-life misses, which come from each unit's own
    /// error (docs/validation/rul.md, "The plane correction"), so it is off by default.
    #[arg(long, default_value_t = DEFAULT_PLANE_UNITS)]
    pub plane_units: usize,
    /// Simulated units, each checked early and later in its wear, on which the estimates' cross-talk is measured
    /// (`eha_estimation::cross_talk`: how far jack friction's error slides with the drift of the corner rounding's
    /// estimate), for the remaining-life trend's correction (`rul.cross_talk`); 0 for none.
    #[arg(long, default_value_t = DEFAULT_CROSS_TALK_CASES)]
    pub cross_talk_cases: usize,
    /// Simulated checks across the operating envelope (configs/conditions.toml) the conditions' model is fitted
    /// on; 0 for none (every check then read as at the reference conditions).
    #[arg(long, default_value_t = eha_estimation::estimator::DEFAULT_CONDITION_CASES)]
    pub condition_cases: usize,
    /// Healthy units that measure the precursors' scatter for the maps.
    #[arg(long, default_value_t = 200)]
    pub healthy_scatter: usize,
    /// No progress bars (they are also hidden when stderr is not a terminal; a training then logs its progress
    /// every few seconds instead).
    #[arg(long)]
    pub quiet: bool,
}

impl ArtifactArgs {
    /// The options as the library takes them.
    pub fn options(&self) -> ArtifactOptions {
        ArtifactOptions {
            cache_dir: self.cache_dir.clone(),
            estimator: self.estimator.clone(),
            no_shipped_estimator: self.no_shipped_estimator,
            resolution: self.resolution,
            healthy_scatter: self.healthy_scatter,
            training: self.training,
            surrogate_degree: self.surrogate_degree,
            calibration: self.calibration,
            bias_cases: self.bias_cases,
            plane_units: self.plane_units,
            cross_talk_cases: self.cross_talk_cases,
            condition_cases: self.condition_cases,
        }
    }

    /// A progress bar, when one is shown: not `--quiet`, stderr a terminal (else a training logs its progress every
    /// few seconds instead).
    pub fn bar(&self) -> Option<Bar> {
        (!self.quiet && std::io::stderr().is_terminal()).then(Bar::default)
    }
}

/// The estimator the options ask for (`eha_nodes::artifacts::estimator`), a training shown on a bar.
pub fn estimator(a: &ArtifactArgs) -> Result<Estimator> {
    let bar = a.bar();
    nodes::estimator(&a.options(), bar.as_ref().map(|b| b as &dyn Progress))
}

/// The maps the options ask for (`eha_nodes::artifacts::maps`), a build shown on a bar.
pub fn maps(a: &ArtifactArgs, force: bool) -> Result<MapSet> {
    let bar = a.bar();
    nodes::maps(&a.options(), force, bar.as_ref().map(|b| b as &dyn Progress))
}

/// A build's progress bar on stderr, drawn from the build's start on.
#[derive(Default)]
pub struct Bar(OnceLock<ProgressBar>);

impl Bar {
    fn bar(&self) -> &ProgressBar {
        self.0.get_or_init(ProgressBar::hidden)
    }
}

/// The bar of the preflights; a training's estimate of the time left counts the preflights only (the calibration
/// follows).
fn preflights_style(what: &str) -> ProgressStyle {
    let template = if what == "maps" {
        "{msg:>12} [{bar:40}] {pos}/{len} preflights, {elapsed} (eta {eta})"
    } else {
        "{msg} [{bar:40}] {pos}/{len} preflights, {elapsed} (eta {eta}, then calibration)"
    };
    ProgressStyle::with_template(template).expect("static template").progress_chars("=> ")
}

impl Progress for Bar {
    fn start(&self, what: &'static str, total: u64) {
        let pb = self.0.get_or_init(|| ProgressBar::new(total));
        pb.set_length(total);
        pb.set_style(preflights_style(what));
        pb.set_message(what);
    }

    fn advance(&self, n: u64) {
        self.bar().inc(n);
    }

    /// [`SIMULATING`] shows the preflights' bar again, any other phase a spinner with its name.
    fn phase(&self, name: &'static str) {
        let pb = self.bar();
        if name == SIMULATING {
            pb.disable_steady_tick();
            pb.set_style(preflights_style("estimator"));
            pb.set_message("estimator");
        } else {
            pb.set_style(ProgressStyle::with_template("{spinner} {msg} ({elapsed})").expect("static template"));
            pb.set_message(name);
            pb.enable_steady_tick(Duration::from_millis(200));
        }
    }

    fn finish(&self) {
        self.bar().finish_and_clear();
    }
}
