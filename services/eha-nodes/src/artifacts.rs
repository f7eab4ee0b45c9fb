//! Shipping, caching, loading and training the identification artefacts: failure maps and the six-fault estimator,
//! for the prognostics node and the commands that need them. The only place that reads or writes artefact files;
//! their format is `eha_estimation::estimator::file`'s.
//!
//! Both are expensive to build (thousands of detailed-model preflights) and deterministic for given inputs: the
//! parameter files, the preflight, the resolution or the training plan, the format versions and the crate version.
//!
//! **The estimator ships.** The default one, trained by [`TrainingPlan::shipped`] (the plan of the default
//! options), is `models/estimator.bin`, built by `eha train` and embedded in the binary ([`SHIPPED_ESTIMATOR`]), so
//! the demo, the nodes and the containers start without training. [`estimator`] takes, in order:
//!
//! 1. the file [`ArtifactOptions::estimator`] names (`--estimator FILE`), on its own training plan; it must have
//!    been trained on this build's inputs, else the command fails naming what differs (an explicit choice is never
//!    silently replaced by a training);
//! 2. the shipped estimator, when the request is its plan and its header's input hashes are this build's (not with
//!    `--no-shipped-estimator`);
//! 3. `estimator-<key>.bin` in the cache folder (default `.eha-cache/`, `--cache-dir`, `EHA_CACHE_DIR`);
//! 4. else a training: a warning names what differs from the shipped estimator and the expected time, the progress
//!    goes to the caller's [`Progress`] (the command's bar on a terminal) or, without one, to a log line every
//!    [`PROGRESS_LOG_PERIOD`] (a service's log), and the result is cached.
//!
//! **The maps** are cached as JSON, `maps-<key>.json` a `MapSet` (see `eha-estimation`), rebuilt when the file does
//! not parse or its key differs.

use anyhow::{Context, Result};
use eha_estimation::cross_talk;
use eha_estimation::estimator::file::{
    decode_body, decode_estimator, encode_estimator, estimator_key, input_hash, read_header, reference_precursors,
    reference_unit, EstimatorFile, EstimatorHeader,
};
use eha_estimation::estimator::{self, Estimator, TrainingPlan, ABSENT_SHARE, SEEDS, SIMULATING};
use eha_estimation::maps::{self, MapSet};
use eha_estimation::preflight;
use eha_model::{Params, Preflight, Tolerances};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The estimator shipped with this build, `models/estimator.bin`, embedded so that the binary needs no file beside
/// it (in the repository, the image, or wherever `cargo run` starts).
pub static SHIPPED_ESTIMATOR: &[u8] = include_bytes!("../../../models/estimator.bin");
/// The shipped file's place in the repository, for messages.
pub const SHIPPED_PATH: &str = "models/estimator.bin";
/// The command that rebuilds the shipped file, for messages.
pub const RETRAIN_COMMAND: &str = "cargo run --release -p eha-cli -- train --out models/estimator.bin";

/// Tracing target of the training's messages: shown by the `eha` command's default log filter, so that a service
/// that trains says so and logs its progress even without `RUST_LOG`.
pub const TRAINING_LOG: &str = "eha::training";
/// How often a training without a [`Progress`] logs its progress.
pub const PROGRESS_LOG_PERIOD: Duration = Duration::from_secs(5);
/// Rough cost of one identification against one detailed-model preflight, for the training time announced before a
/// training starts (the calibration identifies thousands of simulated units); the progress then measures its own.
const IDENTIFICATION_COST: f64 = 0.35;

/// What the commands that need maps or the estimator ask for: which estimator, the cache folder, and the options
/// the maps and the estimator are built with (the `eha` options of the same names).
#[derive(Debug, Clone, PartialEq)]
pub struct ArtifactOptions {
    /// Folder of the cached maps and estimators (the shipped estimator needs none).
    pub cache_dir: PathBuf,
    /// Estimator file to use instead of the shipped one, on its own training plan (the training options are then
    /// ignored); it must have been trained on this build's inputs.
    pub estimator: Option<PathBuf>,
    /// Do not use the estimator shipped with this build: load it from the cache folder or train it anew.
    pub no_shipped_estimator: bool,
    /// Grid levels per axis of the failure maps.
    pub resolution: usize,
    /// Healthy units that measure the precursors' scatter for the maps.
    pub healthy_scatter: usize,
    /// Training units of the estimator's surrogate.
    pub training: usize,
    /// Polynomial degree of the estimator's surrogate (1 to 4).
    pub surrogate_degree: u32,
    /// Held-out preflights that calibrate the estimator's intervals (and half as many healthy units).
    pub calibration: usize,
    /// Simulated monitored units of the estimator's mean-error table.
    pub bias_cases: u64,
    /// Simulated units per node of the jack-friction / corner-rounding plane correction (0: none).
    pub plane_units: usize,
    /// Simulated units of the cross-talk measurement (0: none).
    pub cross_talk_cases: usize,
    /// Checks across the operating envelope the conditions' model is fitted on (0: none).
    pub condition_cases: usize,
}

impl ArtifactOptions {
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
        let spec = estimator::ConditionSpec::over(&eha_model::Operating::default().envelope);
        let min_conditions = 4 * spec.basis_len() * estimator_terms(spec.degree);
        anyhow::ensure!(
            self.condition_cases == 0 || self.condition_cases >= min_conditions,
            "--condition-cases {}: 0 (every check taken at the reference conditions) or at least {min_conditions}",
            self.condition_cases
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

    /// The training plan these options ask for.
    pub fn plan(&self) -> TrainingPlan {
        TrainingPlan {
            training: self.training as u64,
            calibration: self.calibration as u64,
            healthy: (self.calibration / 2) as u64,
            bias_cases: self.bias_cases,
            plane_units: self.plane_units as u64,
            cross_talk_cases: self.cross_talk_cases as u64,
            condition_cases: self.condition_cases as u64,
            degree: self.surrogate_degree,
            absent_share: ABSENT_SHARE,
            seeds: SEEDS,
        }
    }
}

/// The monomials of total degree up to `degree` in the six levels.
fn estimator_terms(degree: u32) -> usize {
    (1..=6).fold(1, |acc, i| acc * (degree as usize + i) / i)
}

/// Where a build of the maps or a training shows its progress (a command's progress bar). Without one, a training
/// logs a line every [`PROGRESS_LOG_PERIOD`] on [`TRAINING_LOG`] instead, and the maps show none.
pub trait Progress: Sync {
    /// A counted build starts: `total` preflights, of `what` (`maps`, `estimator`).
    fn start(&self, what: &'static str, total: u64);
    /// `n` more preflights are done.
    fn advance(&self, n: u64);
    /// The training enters a phase: [`SIMULATING`] the counted preflights again, any other an uncounted step named
    /// `name` (fitting the surrogate, calibrating the intervals…).
    fn phase(&self, name: &'static str);
    /// The build is over (done or failed): the display goes away.
    fn finish(&self);
}

/// Reads and decodes the estimator file at `path`.
pub fn read_estimator_file(path: &Path) -> Result<EstimatorFile> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    decode_estimator(&bytes).with_context(|| format!("{} is not a usable estimator file", path.display()))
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

/// Writes `bytes` to `path` through a temporary file beside it, so a reader never sees half a file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating folder {}", dir.display()))?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// The maps' cache path and key.
pub fn maps_path(a: &ArtifactOptions) -> (PathBuf, String) {
    let k =
        input_hash("maps", &format!("res={} healthy={} format={}", a.resolution, a.healthy_scatter, maps::MAP_FORMAT));
    (a.cache_dir.join(format!("maps-{k}.json")), k)
}

/// Loads the cached maps or builds them (on all cores, showing the build on `progress`) and caches them.
pub fn maps(a: &ArtifactOptions, force: bool, progress: Option<&dyn Progress>) -> Result<MapSet> {
    let (path, k) = maps_path(a);
    if !force {
        if let Some(m) = read_cached::<MapSet>(&path).filter(|m| m.key == k && m.format == maps::MAP_FORMAT) {
            tracing::info!(path = %path.display(), "failure maps from cache");
            return Ok(m);
        }
    }
    let total = 15 * a.resolution * a.resolution;
    if let Some(p) = progress {
        p.start("maps", total as u64);
    }
    let t0 = Instant::now();
    let set = maps::build(
        &Params::nominal(),
        &Tolerances::default(),
        &Preflight::default(),
        a.resolution,
        a.healthy_scatter,
        k,
        &|| {
            if let Some(p) = progress {
                p.advance(1);
            }
        },
    );
    if let Some(p) = progress {
        p.finish();
    }
    let set = set.context("building the failure maps")?;
    tracing::info!(seconds = t0.elapsed().as_secs_f64(), simulations = total, "failure maps built");
    std::fs::create_dir_all(&a.cache_dir)
        .with_context(|| format!("creating cache folder {}", a.cache_dir.display()))?;
    write_atomic(&path, &serde_json::to_vec(&set)?)?;
    Ok(set)
}

/// The estimator's cache path for `plan`.
pub fn estimator_cache_path(a: &ArtifactOptions, plan: &TrainingPlan) -> PathBuf {
    a.cache_dir.join(format!("estimator-{}.bin", estimator_key(plan)))
}

/// The estimator the options ask for, in the order of the module docs: the options' estimator file, the shipped
/// one, the cache, a training (cached, showing its progress on `progress`).
pub fn estimator(a: &ArtifactOptions, progress: Option<&dyn Progress>) -> Result<Estimator> {
    if let Some(path) = &a.estimator {
        let file = read_estimator_file(path).with_context(|| format!("--estimator {}", path.display()))?;
        let d = file.header.input_differences();
        anyhow::ensure!(
            d.is_empty(),
            "--estimator {}: trained on other inputs than this build's: {}; retrain it: eha train --out {}{}",
            path.display(),
            d.join("; "),
            path.display(),
            file.header.plan.options()
        );
        tracing::info!(path = %path.display(), key = %file.header.key, "estimator from --estimator");
        return Ok(file.estimator);
    }
    a.validate()?;
    let plan = a.plan();
    let why = if a.no_shipped_estimator {
        "--no-shipped-estimator".to_owned()
    } else {
        match shipped_estimator(&plan) {
            Ok(est) => {
                tracing::info!(key = %estimator_key(&plan), "estimator shipped with this build");
                return Ok(est);
            }
            Err(why) => why,
        }
    };
    let path = estimator_cache_path(a, &plan);
    match std::fs::read(&path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => tracing::warn!(path = %path.display(), error = %e, "ignoring unreadable cache file"),
        Ok(bytes) => match decode_estimator(&bytes) {
            Ok(f) if f.header.differences(&plan).is_empty() => {
                tracing::info!(path = %path.display(), "estimator from cache");
                return Ok(f.estimator);
            }
            Ok(f) => tracing::warn!(path = %path.display(), differences = %f.header.differences(&plan).join("; "),
                "ignoring a cached estimator of other inputs"),
            Err(e) => tracing::warn!(path = %path.display(), error = %chain(e), "ignoring unreadable cache file"),
        },
    }
    let trained = train(&plan, &format!("{why}; then cached in {}", a.cache_dir.display()), progress)?;
    write_atomic(&path, &trained.bytes)?;
    Ok(trained.estimator)
}

/// An error with its causes, `a: b: c`.
fn chain(e: impl std::error::Error + Send + Sync + 'static) -> String {
    format!("{:#}", anyhow::Error::new(e))
}

/// The shipped estimator, when it fits `plan` and this build's inputs; else why not (for the warning).
fn shipped_estimator(plan: &TrainingPlan) -> std::result::Result<Estimator, String> {
    if SHIPPED_ESTIMATOR.is_empty() {
        return Err(format!("this build ships no estimator ({SHIPPED_PATH} is empty)"));
    }
    let unreadable = |e| format!("the shipped estimator ({SHIPPED_PATH}) is unreadable: {}", chain(e));
    let (header, body) = read_header(SHIPPED_ESTIMATOR).map_err(unreadable)?;
    let d = header.differences(plan);
    if !d.is_empty() {
        let same_inputs = header.input_differences().is_empty();
        return Err(format!(
            "{} from the shipped estimator: {}",
            if same_inputs { "this request differs" } else { "this build's inputs differ" },
            d.join("; ")
        ));
    }
    decode_body(&header, body).map_err(unreadable)
}

/// A trained estimator and its file.
pub struct Trained {
    /// The estimator, decoded from `bytes`.
    pub estimator: Estimator,
    /// The estimator file.
    pub bytes: Vec<u8>,
    /// Its header.
    pub header: EstimatorHeader,
    /// Simulated preflights.
    pub preflights: u64,
}

/// The training's progress: preflights simulated, the current phase, and how long it expects to take.
struct Training<'a> {
    done: AtomicU64,
    total: u64,
    identifications: u64,
    phase: Mutex<(&'static str, Instant)>,
    start: Instant,
    view: Option<&'a dyn Progress>,
}

impl Training<'_> {
    /// Seconds per preflight on all threads so far, if any is done.
    fn rate(&self) -> Option<f64> {
        let done = self.done.load(Ordering::Relaxed);
        (done > 0).then(|| self.start.elapsed().as_secs_f64() / done as f64)
    }

    /// The progress line of the log.
    fn log(&self) {
        let done = self.done.load(Ordering::Relaxed);
        let elapsed = self.start.elapsed().as_secs_f64();
        let (phase, since) = *self.phase.lock().unwrap_or_else(|e| e.into_inner());
        let per = self.rate().unwrap_or(0.0);
        let calibration = self.identifications as f64 * IDENTIFICATION_COST * per;
        if phase == SIMULATING {
            let left = per * (self.total - done.min(self.total)) as f64 + calibration;
            tracing::info!(target: TRAINING_LOG,
                "training the estimator: {done}/{} preflights ({:.0} %), {} elapsed, about {} left",
                self.total, 100.0 * done as f64 / self.total.max(1) as f64, minutes(elapsed), minutes(left));
        } else {
            tracing::info!(target: TRAINING_LOG, "training the estimator: {phase} ({} in it), {} elapsed",
                minutes(since.elapsed().as_secs_f64()), minutes(elapsed));
        }
    }
}

impl estimator::TrainingProgress for Training<'_> {
    fn preflights(&self, n: u64) {
        self.done.fetch_add(n, Ordering::Relaxed);
        if let Some(v) = self.view {
            v.advance(n);
        }
    }

    /// Enters a phase: the view shows it; the log says so (but for [`SIMULATING`], the counted preflights).
    fn phase(&self, name: &'static str) {
        *self.phase.lock().unwrap_or_else(|e| e.into_inner()) = (name, Instant::now());
        if let Some(v) = self.view {
            v.phase(name);
        }
        if name != SIMULATING {
            tracing::info!(target: TRAINING_LOG, "training the estimator: {name}");
        }
    }
}

/// A duration for people: `45 s`, `12 min 03 s`.
pub fn minutes(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    if s < 60 {
        format!("{s} s")
    } else {
        format!("{} min {:02} s", s / 60, s % 60)
    }
}

/// Trains and calibrates the estimator of `plan` on this build's inputs and encodes its file. `why` says why it
/// trains (the warning that announces the training, with the work and the expected time); the progress goes to
/// `progress`, or without one to the log every [`PROGRESS_LOG_PERIOD`]. The estimator returned is decoded from the
/// file's bytes: the one a later load gives.
pub fn train(plan: &TrainingPlan, why: &str, progress: Option<&dyn Progress>) -> Result<Trained> {
    let nominal = Params::nominal();
    let tol = Tolerances::default();
    let pf = Preflight::default();
    let expected = preflight::run_monitor(&nominal, &pf).context("monitoring-model preflight")?;
    // The reference unit is simulated first: its preflight's time gives the expected training time.
    let t0 = Instant::now();
    let (ref_names, ref_values) = reference_precursors(&expected)?;
    let one = t0.elapsed().as_secs_f64();
    let (preflights, identifications) = plan.work();
    let threads = rayon::current_num_threads().max(1);
    let expect = one * (preflights as f64 + IDENTIFICATION_COST * identifications as f64) / threads as f64;
    tracing::warn!(target: TRAINING_LOG,
        "training the estimator: {preflights} preflights and {identifications} identifications, expected about {} \
         on {threads} threads ({why})", minutes(expect));
    if let Some(v) = progress {
        v.start("estimator", preflights);
    }
    let now = Instant::now();
    let training = Training {
        done: AtomicU64::new(0),
        total: preflights,
        identifications,
        phase: Mutex::new((SIMULATING, now)),
        start: now,
        view: progress,
    };
    let (stop, ticks) = std::sync::mpsc::channel::<()>();
    let surrogate = std::thread::scope(|scope| {
        if progress.is_none() {
            let training = &training;
            scope.spawn(move || {
                while let Err(std::sync::mpsc::RecvTimeoutError::Timeout) = ticks.recv_timeout(PROGRESS_LOG_PERIOD) {
                    training.log();
                }
            });
        }
        let r = estimator::train(plan, estimator_key(plan), &nominal, &tol, &pf, &expected, &training)
            .map(|e| e.surrogate().clone());
        drop(stop);
        r
    });
    if let Some(v) = progress {
        v.finish();
    }
    let surrogate = surrogate?;
    let header = EstimatorHeader::new(plan, reference_unit(ref_names, &ref_values, &surrogate)?);
    let bytes = encode_estimator(&header, &surrogate)?;
    let file = decode_estimator(&bytes).context("decoding the estimator file just encoded")?;
    tracing::info!(target: TRAINING_LOG, "estimator trained in {}: {} bytes", minutes(training.start.elapsed().as_secs_f64()),
        bytes.len());
    Ok(Trained { estimator: file.estimator, bytes, header: file.header, preflights })
}

#[cfg(test)]
mod tests {
    use super::*;
    use eha_estimation::estimator::file::reference_differences;

    /// The shipped estimator must be what `eha train` builds from this build's inputs: its header's input hashes
    /// and plan, its body, and its reference unit simulated anew. Fails when the physics, the preflight or the
    /// configuration changed and nobody retrained.
    #[test]
    fn shipped_estimator_matches_this_build() {
        let retrain = format!("retrain and commit it: {RETRAIN_COMMAND}");
        let file = decode_estimator(SHIPPED_ESTIMATOR)
            .unwrap_or_else(|e| panic!("{SHIPPED_PATH} is not a usable estimator file ({}); {retrain}", chain(e)));
        let plan = TrainingPlan::shipped();
        assert_eq!(file.header.key, estimator_key(&plan), "{SHIPPED_PATH}'s input hash; {retrain}");
        let d = file.header.differences(&plan);
        assert!(d.is_empty(), "{SHIPPED_PATH} was trained on other inputs: {}; {retrain}", d.join("; "));
        let d = reference_differences(&file.header, &file.estimator).unwrap();
        assert!(d.is_empty(), "{SHIPPED_PATH}: {}; {retrain}", d.join("; "));
        assert!(shipped_estimator(&plan).is_ok(), "the default options load the shipped estimator");
    }
}
