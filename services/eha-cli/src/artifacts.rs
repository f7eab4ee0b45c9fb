//! Building, caching and loading the identification artefacts: failure maps and the six-fault estimator.
//!
//! Both are expensive to build (thousands of detailed-model preflights) and deterministic for given inputs, so
//! they are cached as JSON files in a cache folder (default `.eha-cache/`, or `--cache-dir`, or `EHA_CACHE_DIR`),
//! named by a hash of everything they depend on: the parameter files, the preflight, the resolution or training
//! size, the format versions and the crate version. A cache file that does not parse, or whose key differs, is
//! rebuilt. Format: `maps-<key>.json` is a `MapSet`, `estimator-<key>.json` a `Surrogate` (see `eha-estimation`).

use anyhow::{Context, Result};
use eha_estimation::cross_talk;
use eha_estimation::estimator::{self, Estimator, Surrogate};
use eha_estimation::maps::{self, MapSet};
use eha_estimation::preflight;
use eha_model::params::{FAULTS_TOML, NOMINAL_TOML, VARIABILITY_TOML};
use eha_model::sequence::PREFLIGHT_TOML;
use eha_model::{Params, Preflight, Tolerances};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

/// The common options of the commands that need maps or the estimator.
#[derive(Debug, Clone, clap::Args)]
pub struct ArtifactArgs {
    /// Folder of the cached maps and estimator.
    #[arg(long, env = "EHA_CACHE_DIR", default_value = ".eha-cache")]
    pub cache_dir: PathBuf,
    /// Grid levels per axis of the failure maps (11 = steps of 0.1).
    #[arg(long, default_value_t = 11)]
    pub resolution: usize,
    /// Training units of the six-fault estimator's surrogate (each simulated faulty and healthy).
    #[arg(long, default_value_t = 6000)]
    pub training: usize,
    /// Polynomial degree of the estimator's surrogate (1 to 4). Its baseline-relative model needs four training units
    /// per coefficient (degree 4: about 1100 for one baseline component, 3300 for the 21 of the default set); with
    /// fewer, the estimator has only the population reference.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=4))]
    pub surrogate_degree: u32,
    /// Held-out preflights that calibrate the estimator's intervals (and half as many healthy units, checked twice,
    /// that measure how high healthy units' intervals reach, for the alerts).
    #[arg(long, default_value_t = 400)]
    pub calibration: usize,
    /// Simulated monitored units (one to three faults growing) on which the estimator's mean error by level is
    /// measured and stored beside it, for the remaining-life trend's bias correction (`rul.bias_corrected`).
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(20..))]
    pub bias_cases: u64,
    /// Simulated units per node of the estimator's grid correction in the jack-friction / corner-rounding plane
    /// (63 nodes; 0, the default, for none; 16 is the setting measured): the relative model's mean error on jack
    /// friction there, where the seals' wear meets a little rounding of the valve's corners, taken out of its
    /// likelihood. It halves that mean error but not the remaining-life misses, which come from each unit's own
    /// error (README, **The plane correction**), so it is off by default.
    #[arg(long, default_value_t = 0)]
    pub plane_units: usize,
    /// Simulated units, each checked early and later in its wear, on which the estimates' cross-talk is measured
    /// (`eha_estimation::cross_talk`: how far jack friction's error slides with the drift of the corner rounding's
    /// estimate), for the remaining-life trend's correction (`rul.cross_talk`); 0 for none.
    #[arg(long, default_value_t = 600)]
    pub cross_talk_cases: usize,
    /// Healthy units that measure the precursors' scatter for the maps.
    #[arg(long, default_value_t = 200)]
    pub healthy_scatter: usize,
    /// No progress bars (they are also hidden when stderr is not a terminal).
    #[arg(long)]
    pub quiet: bool,
}

impl ArtifactArgs {
    /// Checks the estimator's training options against what training needs, naming the bad option: a training set
    /// too small for the surrogate's degree, too few calibration, bias-table or cross-talk units, or a plane
    /// correction of one unit per node would otherwise fail only after minutes of simulation.
    pub fn validate(&self) -> Result<()> {
        let degree = self.surrogate_degree;
        let min = estimator::min_training_cases(degree);
        anyhow::ensure!(
            self.training >= min,
            "--training {}: at least {min} for --surrogate-degree {degree} (two per term of the surrogate)",
            self.training
        );
        anyhow::ensure!(
            self.calibration >= estimator::MIN_CALIBRATION_CASES,
            "--calibration {}: at least {}",
            self.calibration,
            estimator::MIN_CALIBRATION_CASES
        );
        anyhow::ensure!(
            self.bias_cases as usize >= estimator::MIN_BIAS_CASES,
            "--bias-cases {}: at least {}",
            self.bias_cases,
            estimator::MIN_BIAS_CASES
        );
        anyhow::ensure!(self.plane_units != 1, "--plane-units 1: 0 (no plane correction) or at least 2 units per node");
        let per_pair = cross_talk::CROSS_TALK_MIN_CASES * cross_talk::CROSS_TALK_PAIRS.len();
        anyhow::ensure!(
            self.cross_talk_cases == 0 || self.cross_talk_cases >= per_pair,
            "--cross-talk-cases {}: 0 (no cross-talk correction) or at least {per_pair} ({} per measured pair)",
            self.cross_talk_cases,
            cross_talk::CROSS_TALK_MIN_CASES
        );
        Ok(())
    }
}

/// FNV-1a 64: a stable hash (std's `DefaultHasher` may change between Rust releases).
fn fnv1a(parts: &[&[u8]]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for p in parts {
        for b in p.iter().chain(&[0xff]) {
            h ^= *b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

fn key(kind: &str, extra: &str) -> String {
    let h = fnv1a(&[
        kind.as_bytes(),
        extra.as_bytes(),
        env!("CARGO_PKG_VERSION").as_bytes(),
        NOMINAL_TOML.as_bytes(),
        FAULTS_TOML.as_bytes(),
        VARIABILITY_TOML.as_bytes(),
        PREFLIGHT_TOML.as_bytes(),
    ]);
    format!("{h:016x}")
}

fn bar(len: u64, msg: &'static str, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{msg:>12} [{bar:40}] {pos}/{len} preflights, {elapsed} (eta {eta})")
            .expect("static template")
            .progress_chars("=> "),
    );
    pb.set_message(msg);
    pb
}

fn read_cached<T: serde::de::DeserializeOwned>(path: &Path) -> Option<T> {
    let text = std::fs::read_to_string(path).ok()?;
    match serde_json::from_str(&text) {
        Ok(v) => Some(v),
        Err(e) => {
            tracing::warn!(path = %path.display(), error = %e, "ignoring unreadable cache file");
            None
        }
    }
}

fn write_cached<T: serde::Serialize>(dir: &Path, path: &Path, value: &T) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating cache folder {}", dir.display()))?;
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, serde_json::to_vec(value)?).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// The maps' cache path and key.
pub fn maps_path(a: &ArtifactArgs) -> (PathBuf, String) {
    let k = key("maps", &format!("res={} healthy={} format={}", a.resolution, a.healthy_scatter, maps::MAP_FORMAT));
    (a.cache_dir.join(format!("maps-{k}.json")), k)
}

/// Loads the cached maps or builds them (on all cores, with a progress bar) and caches them.
pub fn maps(a: &ArtifactArgs, force: bool) -> Result<MapSet> {
    let (path, k) = maps_path(a);
    if !force {
        if let Some(m) = read_cached::<MapSet>(&path).filter(|m| m.key == k && m.format == maps::MAP_FORMAT) {
            tracing::info!(path = %path.display(), "failure maps from cache");
            return Ok(m);
        }
    }
    let total = 15 * a.resolution * a.resolution;
    let pb = bar(total as u64, "maps", a.quiet);
    let t0 = std::time::Instant::now();
    let set = maps::build(
        &Params::nominal(),
        &Tolerances::default(),
        &Preflight::default(),
        a.resolution,
        a.healthy_scatter,
        k,
        &|| pb.inc(1),
    )
    .context("building the failure maps")?;
    pb.finish_and_clear();
    tracing::info!(seconds = t0.elapsed().as_secs_f64(), simulations = total, "failure maps built");
    write_cached(&a.cache_dir, &path, &set)?;
    Ok(set)
}

/// Loads the cached estimator or trains and calibrates it and caches it.
pub fn estimator(a: &ArtifactArgs) -> Result<Estimator> {
    a.validate()?;
    let k = key(
        "estimator",
        &format!(
            "train={} calib={} bias={} plane={} cross={} degree={} format={}",
            a.training,
            a.calibration,
            a.bias_cases,
            a.plane_units,
            a.cross_talk_cases,
            a.surrogate_degree,
            estimator::SURROGATE_FORMAT
        ),
    );
    let path = a.cache_dir.join(format!("estimator-{k}.json"));
    if let Some(s) = read_cached::<Surrogate>(&path).filter(|s| s.key == k && s.format == estimator::SURROGATE_FORMAT) {
        tracing::info!(path = %path.display(), "estimator from cache");
        return Estimator::new(s).context("cached estimator");
    }
    let nominal = Params::nominal();
    let tol = Tolerances::default();
    let pf = Preflight::default();
    let expected = preflight::run_monitor(&nominal, &pf).context("monitoring-model preflight")?;
    let n_healthy = a.calibration / 2;
    let n_plane = a.plane_units * estimator::PLANE_AXES.0.len() * estimator::PLANE_AXES.1.len();
    let pb = bar(
        (a.training + a.calibration + n_healthy + a.bias_cases as usize + n_plane + a.cross_talk_cases) as u64,
        "estimator",
        a.quiet,
    );
    let cases = estimator::simulate_cases(&nominal, &tol, &pf, &expected, a.training, 1, 0.4, &|| pb.inc(1))
        .context("simulating the training set")?;
    let calib = estimator::simulate_cases(&nominal, &tol, &pf, &expected, a.calibration, 2, 0.4, &|| pb.inc(1))
        .context("simulating the calibration set")?;
    // Healthy units checked twice (check and baseline): how high healthy intervals reach, for the alerts.
    let healthy = estimator::simulate_cases(&nominal, &tol, &pf, &expected, n_healthy, 3, 1.0, &|| pb.inc(1))
        .context("simulating the healthy calibration units")?;
    let monitored =
        estimator::simulate_monitored_cases(&nominal, &tol, &pf, &expected, a.bias_cases as usize, 4, &|| pb.inc(1))
            .context("simulating the monitored units of the bias table")?;
    let s = Surrogate::fit(&estimator::TrainingSet::from_cases(&cases), a.surrogate_degree, k)
        .context("fitting the surrogate")?;
    let mut est = Estimator::new(s)?;
    // The plane correction is of the relative model: a training set too small for one has none to correct.
    if a.plane_units > 0 && est.has_relative() {
        let plane = estimator::simulate_plane_cases(&nominal, &tol, &pf, &expected, a.plane_units, 5, &|| pb.inc(1))
            .context("simulating the units of the plane correction")?;
        est = est.correct_plane(&plane).context("measuring the relative model's reading in the plane")?;
    }
    let drift = if a.cross_talk_cases > 0 && est.has_relative() {
        cross_talk::simulate_drift_cases(&nominal, &tol, &pf, &expected, a.cross_talk_cases, 6, &|| pb.inc(1))
            .context("simulating the units of the cross-talk")?
    } else {
        Vec::new()
    };
    pb.finish_and_clear();
    let mut est = est
        .calibrate(&calib, &healthy)
        .context("calibrating the intervals and the healthy reach")?
        .calibrate_bias(&monitored)
        .context("measuring the estimates' mean error by level")?;
    if !drift.is_empty() {
        est = est.calibrate_cross_talk(&drift).context("measuring the estimates' cross-talk")?;
        for c in est.cross_talk().unwrap_or_default() {
            tracing::info!(fault = %c.fault, other = %c.other, slope = c.slope,
                correlation = c.correlation, units = c.cases, "cross-talk measured");
        }
    }
    write_cached(&a.cache_dir, &path, est.surrogate())?;
    Ok(est)
}
