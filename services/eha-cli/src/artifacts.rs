//! Building, shipping, caching and loading the identification artefacts: failure maps and the six-fault estimator.
//!
//! Both are expensive to build (thousands of detailed-model preflights) and deterministic for given inputs: the
//! parameter files, the preflight, the resolution or the training plan, the format versions and the crate version.
//!
//! **The estimator ships.** The default one, trained by [`TrainingPlan::shipped`] (the plan of the default
//! options), is `models/estimator.bin`, built by `eha train` and embedded in the binary ([`SHIPPED_ESTIMATOR`]), so
//! the demo, the nodes and the containers start without training. [`estimator`] takes, in order:
//!
//! 1. the file `--estimator FILE` names, on its own training plan; it must have been trained on this build's inputs,
//!    else the command fails naming what differs (an explicit choice is never silently replaced by a training);
//! 2. the shipped estimator, when the request is its plan and its header's input hashes are this build's (not with
//!    `--no-shipped-estimator`);
//! 3. `estimator-<key>.bin` in the cache folder (default `.eha-cache/`, `--cache-dir`, `EHA_CACHE_DIR`);
//! 4. else a training: a warning names what differs from the shipped estimator and the expected time, the progress
//!    is a bar on a terminal or a log line every [`PROGRESS_LOG_PERIOD`] elsewhere (a service's log), and the
//!    result is cached.
//!
//! **The estimator file, format 1** (`models/README.md` keeps the version history). All integers little-endian:
//!
//! | bytes | field |
//! |---|---|
//! | 8 | magic [`ESTIMATOR_MAGIC`], `EHA-EST\0` |
//! | 2 | file format, u16 ([`ESTIMATOR_FILE_FORMAT`]) |
//! | 4 | header length `h`, u32 |
//! | `h` | [`EstimatorHeader`], postcard: the input hash (the cache key), each input's digest, the [`TrainingPlan`], the [`ReferenceUnit`], the body's length and FNV-1a 64 checksum |
//! | rest | the `Surrogate` (`eha_estimation::estimator`), postcard, f64 as stored in memory |
//!
//! The header is read first: a file of another surrogate format is recognised as such without decoding its body.
//! Nothing in the file depends on the machine or the time it was built, so training the same plan on the same
//! inputs writes the same bytes, and a loaded estimator is bit for bit the one training produced.
//!
//! **The maps** are cached as JSON, `maps-<key>.json` a `MapSet` (see `eha-estimation`), rebuilt when the file does
//! not parse or its key differs.

use anyhow::{bail, Context, Result};
use eha_estimation::cross_talk;
use eha_estimation::estimator::{self, Estimator, Surrogate, SIMULATING, SURROGATE_FORMAT};
pub use eha_estimation::estimator::{
    TrainingPlan, ABSENT_SHARE, DEFAULT_BIAS_CASES, DEFAULT_CALIBRATION, DEFAULT_CROSS_TALK_CASES, DEFAULT_DEGREE,
    DEFAULT_PLANE_UNITS, DEFAULT_TRAINING, SEEDS,
};
use eha_estimation::maps::{self, MapSet};
use eha_estimation::precursors;
use eha_estimation::preflight::{self, PreflightTraces};
use eha_model::params::{FAULTS_TOML, NOMINAL_TOML, VARIABILITY_TOML};
use eha_model::sequence::PREFLIGHT_TOML;
use eha_model::{FaultLevels, Params, Preflight, Tolerances};
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The reference unit of an estimator file ([`ReferenceUnit`]): its manufacturing and noise seed.
pub const REFERENCE_SEED: u64 = 7;
/// The reference unit's level of every fault, severity: all six present, so that every fault's physics shows.
pub const REFERENCE_LEVEL: f64 = 0.3;
/// How far a reference precursor may move before the physics counts as changed, in its healthy standard deviations
/// (the surrogate's scale): far below anything an estimate notices, far above the last bits a different C library
/// could change.
pub const REFERENCE_TOLERANCE: f64 = 1e-3;

/// First bytes of an estimator file.
pub const ESTIMATOR_MAGIC: [u8; 8] = *b"EHA-EST\0";
/// The estimator file format this build writes and reads (history in `models/README.md`).
pub const ESTIMATOR_FILE_FORMAT: u16 = 1;
/// Magic, file format and header length.
const PREAMBLE: usize = 8 + 2 + 4;

/// The estimator shipped with this build, `models/estimator.bin`, embedded so that the binary needs no file beside
/// it (in the repository, the image, or wherever `cargo run` starts).
pub static SHIPPED_ESTIMATOR: &[u8] = include_bytes!("../../../models/estimator.bin");
/// The shipped file's place in the repository, for messages.
pub const SHIPPED_PATH: &str = "models/estimator.bin";
/// The command that rebuilds the shipped file, for messages.
pub const RETRAIN_COMMAND: &str = "cargo run --release -p eha-cli -- train --out models/estimator.bin";

/// Tracing target of the training's messages: shown by the default log filter (`main`), so that a service that
/// trains says so and logs its progress even without `RUST_LOG`.
pub const TRAINING_LOG: &str = "eha::training";
/// How often a training without a progress bar logs its progress.
pub const PROGRESS_LOG_PERIOD: Duration = Duration::from_secs(5);
/// Rough cost of one identification against one detailed-model preflight, for the training time announced before a
/// training starts (the calibration identifies thousands of simulated units); the progress then measures its own.
const IDENTIFICATION_COST: f64 = 0.35;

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
    /// Healthy units that measure the precursors' scatter for the maps.
    #[arg(long, default_value_t = 200)]
    pub healthy_scatter: usize,
    /// No progress bars (they are also hidden when stderr is not a terminal; a training then logs its progress
    /// every few seconds instead).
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

    /// The training plan these options ask for.
    pub fn plan(&self) -> TrainingPlan {
        TrainingPlan {
            training: self.training as u64,
            calibration: self.calibration as u64,
            healthy: (self.calibration / 2) as u64,
            bias_cases: self.bias_cases,
            plane_units: self.plane_units as u64,
            cross_talk_cases: self.cross_talk_cases as u64,
            degree: self.surrogate_degree,
            absent_share: ABSENT_SHARE,
            seeds: SEEDS,
        }
    }

    /// Whether progress goes to a bar (else to the log, every [`PROGRESS_LOG_PERIOD`]).
    pub(crate) fn bar_shown(&self) -> bool {
        !self.quiet && std::io::stderr().is_terminal()
    }
}

/// One input of an estimator and its digest: the configuration files by their FNV-1a 64 hash, the versions as they
/// are.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct InputDigest {
    /// What the input is, e.g. `configs/preflight.toml`.
    pub name: String,
    /// Its hash (16 hex digits) or version.
    pub digest: String,
}

/// The inputs of an estimator besides its plan, as this build has them: the crate version, the surrogate's format
/// and the configuration files compiled in.
pub fn input_digests() -> Vec<InputDigest> {
    let file = |name: &str, text: &str| InputDigest {
        name: name.into(),
        digest: format!("{:016x}", fnv1a(&[text.as_bytes()])),
    };
    vec![
        InputDigest { name: "eha version".into(), digest: env!("CARGO_PKG_VERSION").into() },
        InputDigest { name: "surrogate format".into(), digest: SURROGATE_FORMAT.to_string() },
        file("configs/nominal.toml", NOMINAL_TOML),
        file("configs/faults.toml", FAULTS_TOML),
        file("configs/variability.toml", VARIABILITY_TOML),
        file("configs/preflight.toml", PREFLIGHT_TOML),
    ]
}

/// The input hash of an estimator trained by `plan` on this build's inputs: its cache key.
pub fn estimator_key(plan: &TrainingPlan) -> String {
    key("estimator", &plan.canonical())
}

/// The precursors of one fixed simulated unit ([`REFERENCE_SEED`], every fault at [`REFERENCE_LEVEL`]) when the
/// estimator was trained, in units of the surrogate's scale: simulated anew, they show whether the physics or the
/// precursors changed since, which no input hash sees (code, not configuration).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReferenceUnit {
    /// The unit's manufacturing and noise seed.
    pub seed: u64,
    /// Every fault's level, severity.
    pub level: f64,
    /// The estimator's precursors, in the surrogate's order.
    pub precursors: Vec<String>,
    /// Their values over the surrogate's scale.
    pub scaled: Vec<f64>,
}

/// The header of an estimator file (module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimatorHeader {
    /// The input hash ([`estimator_key`]), 16 hex digits.
    pub key: String,
    /// Each input's digest ([`input_digests`]).
    pub inputs: Vec<InputDigest>,
    /// The training plan.
    pub plan: TrainingPlan,
    /// The reference unit's precursors.
    pub reference: ReferenceUnit,
    /// Length of the body, bytes.
    pub body_len: u64,
    /// FNV-1a 64 of the body.
    pub body_fnv1a: u64,
}

impl EstimatorHeader {
    /// What differs between the inputs this header records and this build's: `configs/preflight.toml <hash> (the
    /// file's: <hash>)`, an input missing on either side, or the input hash itself.
    pub fn input_differences(&self) -> Vec<String> {
        let current = input_digests();
        let mut out = Vec::new();
        for c in &current {
            match self.inputs.iter().find(|i| i.name == c.name) {
                Some(i) if i.digest == c.digest => {}
                Some(i) => out.push(format!("{} {} (the file's: {})", c.name, c.digest, i.digest)),
                None => out.push(format!("{} {} (not in the file)", c.name, c.digest)),
            }
        }
        for i in self.inputs.iter().filter(|i| !current.iter().any(|c| c.name == i.name)) {
            out.push(format!("the file's input {} {}, unknown to this build", i.name, i.digest));
        }
        if out.is_empty() && self.key != estimator_key(&self.plan) {
            out.push(format!("the input hash {} (the file's: {})", estimator_key(&self.plan), self.key));
        }
        out
    }

    /// What differs between this header and an estimator trained by `plan` on this build's inputs.
    pub fn differences(&self, plan: &TrainingPlan) -> Vec<String> {
        let mut out = plan.differences(&self.plan);
        out.extend(self.input_differences());
        out
    }
}

/// A decoded estimator file.
pub struct EstimatorFile {
    /// Its header.
    pub header: EstimatorHeader,
    /// The estimator of its body.
    pub estimator: Estimator,
    /// The file's size, bytes.
    pub size: usize,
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

/// Encodes an estimator file: `header`'s body length and checksum are set from `s`.
pub fn encode_estimator(header: &EstimatorHeader, s: &Surrogate) -> Result<Vec<u8>> {
    let body = postcard::to_stdvec(s).context("encoding the estimator")?;
    let header = EstimatorHeader { body_len: body.len() as u64, body_fnv1a: fnv1a(&[&body]), ..header.clone() };
    let head = postcard::to_stdvec(&header).context("encoding the estimator file's header")?;
    let mut out = Vec::with_capacity(PREAMBLE + head.len() + body.len());
    out.extend_from_slice(&ESTIMATOR_MAGIC);
    out.extend_from_slice(&ESTIMATOR_FILE_FORMAT.to_le_bytes());
    out.extend_from_slice(&u32::try_from(head.len()).context("header too long")?.to_le_bytes());
    out.extend_from_slice(&head);
    out.extend_from_slice(&body);
    Ok(out)
}

/// Reads an estimator file's header, returning it with the body's bytes (not yet checked). Every damage is an error
/// saying what is wrong: not an estimator file, another file format, truncated, a header that does not decode.
pub fn read_header(bytes: &[u8]) -> Result<(EstimatorHeader, &[u8])> {
    if bytes.len() < ESTIMATOR_MAGIC.len() || bytes[..8] != ESTIMATOR_MAGIC {
        if !bytes.is_empty() && ESTIMATOR_MAGIC.starts_with(bytes) {
            bail!("truncated: {} bytes, shorter than the file's preamble", bytes.len());
        }
        bail!("not an eha estimator file (it does not begin with `EHA-EST`)");
    }
    anyhow::ensure!(bytes.len() >= PREAMBLE, "truncated: {} bytes, shorter than the file's preamble", bytes.len());
    let version = u16::from_le_bytes([bytes[8], bytes[9]]);
    anyhow::ensure!(
        version == ESTIMATOR_FILE_FORMAT,
        "estimator file format {version}: this eha reads format {ESTIMATOR_FILE_FORMAT}{}",
        if version > ESTIMATOR_FILE_FORMAT { " (a newer eha wrote it)" } else { "" }
    );
    let h = u32::from_le_bytes([bytes[10], bytes[11], bytes[12], bytes[13]]) as usize;
    anyhow::ensure!(
        bytes.len() - PREAMBLE >= h,
        "truncated: a header of {h} bytes, only {} after the preamble",
        bytes.len() - PREAMBLE
    );
    let (header, rest) = postcard::take_from_bytes::<EstimatorHeader>(&bytes[PREAMBLE..PREAMBLE + h])
        .map_err(|e| anyhow::anyhow!("damaged header: {e}"))?;
    anyhow::ensure!(rest.is_empty(), "damaged header: {} bytes left over", rest.len());
    Ok((header, &bytes[PREAMBLE + h..]))
}

/// Decodes an estimator file's body against its header: length, checksum, the surrogate, and the estimator built
/// from it.
fn decode_body(header: &EstimatorHeader, body: &[u8]) -> Result<Estimator> {
    anyhow::ensure!(
        body.len() as u64 == header.body_len,
        "{}: a body of {} bytes, the header says {}",
        if (body.len() as u64) < header.body_len { "truncated" } else { "damaged" },
        body.len(),
        header.body_len
    );
    anyhow::ensure!(fnv1a(&[body]) == header.body_fnv1a, "damaged body: its checksum is not the header's");
    let (s, rest) = postcard::take_from_bytes::<Surrogate>(body).map_err(|e| anyhow::anyhow!("damaged body: {e}"))?;
    anyhow::ensure!(rest.is_empty(), "damaged body: {} bytes left over", rest.len());
    anyhow::ensure!(
        s.format == SURROGATE_FORMAT && s.key == header.key,
        "damaged body: a surrogate of format {} and key {}, the header's {} and {}",
        s.format,
        s.key,
        SURROGATE_FORMAT,
        header.key
    );
    Estimator::new(s).context("the estimator in the file")
}

/// Decodes a whole estimator file, checking its integrity (not its inputs: [`EstimatorHeader::differences`]).
pub fn decode_estimator(bytes: &[u8]) -> Result<EstimatorFile> {
    let (header, body) = read_header(bytes)?;
    if let Some(d) = header.inputs.iter().find(|i| i.name == "surrogate format") {
        anyhow::ensure!(
            d.digest == SURROGATE_FORMAT.to_string(),
            "an estimator of surrogate format {}: this eha reads format {SURROGATE_FORMAT}",
            d.digest
        );
    }
    let estimator = decode_body(&header, body)?;
    Ok(EstimatorFile { header, estimator, size: bytes.len() })
}

/// Reads and decodes the estimator file at `path`.
pub fn read_estimator_file(path: &Path) -> Result<EstimatorFile> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    decode_estimator(&bytes).with_context(|| format!("{} is not a usable estimator file", path.display()))
}

/// The reference unit's precursors simulated by this build, before scaling: names and transformed values.
fn reference_precursors(expected: &PreflightTraces) -> Result<(Vec<String>, Vec<f64>)> {
    let nominal = Params::nominal();
    let unit = nominal.with_variability(&Tolerances::default(), REFERENCE_SEED);
    let levels = FaultLevels::from_array([REFERENCE_LEVEL; 6])?;
    let traces = preflight::run_unit(&unit, &levels, REFERENCE_SEED, &Preflight::default())
        .context("simulating the reference unit")?;
    let p = precursors::compute(&traces, expected).context("the reference unit's precursors")?;
    Ok(estimator::transformed(&p))
}

fn scaled_reference(names: Vec<String>, values: &[f64], s: &Surrogate) -> Result<ReferenceUnit> {
    anyhow::ensure!(names == s.precursors, "the reference unit's precursors are not the estimator's");
    let scaled = values.iter().zip(&s.scale).map(|(v, sc)| v / sc).collect();
    Ok(ReferenceUnit { seed: REFERENCE_SEED, level: REFERENCE_LEVEL, precursors: names, scaled })
}

/// Simulates the reference unit anew and says where its precursors moved from those of the file's `est` by more
/// than [`REFERENCE_TOLERANCE`] of their healthy spread: a change of the physics or the precursors.
pub fn reference_differences(header: &EstimatorHeader, est: &Estimator) -> Result<Vec<String>> {
    let expected =
        preflight::run_monitor(&Params::nominal(), &Preflight::default()).context("monitoring-model preflight")?;
    let (names, values) = reference_precursors(&expected)?;
    let r = &header.reference;
    if names != r.precursors {
        let gone: Vec<&String> = r.precursors.iter().filter(|n| !names.contains(n)).collect();
        let new: Vec<&String> = names.iter().filter(|n| !r.precursors.contains(n)).collect();
        return Ok(vec![format!(
            "the precursors: this build computes {} ({new:?} new), the file's estimator reads {} ({gone:?} gone)",
            names.len(),
            r.precursors.len()
        )]);
    }
    let scale = &est.surrogate().scale;
    let moved: Vec<String> = names
        .iter()
        .zip(values.iter().zip(scale))
        .zip(&r.scaled)
        .filter_map(|((n, (v, sc)), old)| {
            let d = v / sc - old;
            (d.abs() > REFERENCE_TOLERANCE || !d.is_finite()).then(|| format!("{n} by {d:+.3e}"))
        })
        .collect();
    Ok(if moved.is_empty() {
        Vec::new()
    } else {
        vec![format!(
            "the physics or the precursors: the reference unit's {} moved (in healthy standard deviations): {}",
            if moved.len() == 1 { "precursor" } else { "precursors" },
            moved.join(", ")
        )]
    })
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
    std::fs::create_dir_all(&a.cache_dir)
        .with_context(|| format!("creating cache folder {}", a.cache_dir.display()))?;
    write_atomic(&path, &serde_json::to_vec(&set)?)?;
    Ok(set)
}

/// The estimator's cache path for `plan`.
pub fn estimator_cache_path(a: &ArtifactArgs, plan: &TrainingPlan) -> PathBuf {
    a.cache_dir.join(format!("estimator-{}.bin", estimator_key(plan)))
}

/// The estimator the options ask for, in the order of the module docs: `--estimator FILE`, the shipped one, the
/// cache, a training (cached).
pub fn estimator(a: &ArtifactArgs) -> Result<Estimator> {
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
            Err(e) => {
                tracing::warn!(path = %path.display(), error = %format!("{e:#}"), "ignoring unreadable cache file")
            }
        },
    }
    let trained = train(&plan, a.bar_shown(), &format!("{why}; then cached in {}", a.cache_dir.display()))?;
    write_atomic(&path, &trained.bytes)?;
    Ok(trained.estimator)
}

/// The shipped estimator, when it fits `plan` and this build's inputs; else why not (for the warning).
fn shipped_estimator(plan: &TrainingPlan) -> std::result::Result<Estimator, String> {
    if SHIPPED_ESTIMATOR.is_empty() {
        return Err(format!("this build ships no estimator ({SHIPPED_PATH} is empty)"));
    }
    let (header, body) = read_header(SHIPPED_ESTIMATOR)
        .map_err(|e| format!("the shipped estimator ({SHIPPED_PATH}) is unreadable: {e:#}"))?;
    let d = header.differences(plan);
    if !d.is_empty() {
        let same_inputs = header.input_differences().is_empty();
        return Err(format!(
            "{} from the shipped estimator: {}",
            if same_inputs { "this request differs" } else { "this build's inputs differ" },
            d.join("; ")
        ));
    }
    decode_body(&header, body).map_err(|e| format!("the shipped estimator ({SHIPPED_PATH}) is unreadable: {e:#}"))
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
struct Progress {
    done: AtomicU64,
    total: u64,
    identifications: u64,
    phase: Mutex<(&'static str, Instant)>,
    start: Instant,
    bar: ProgressBar,
}

impl Progress {
    fn inc(&self, n: u64) {
        self.done.fetch_add(n, Ordering::Relaxed);
        self.bar.inc(n);
    }

    /// Seconds per preflight on all threads so far, if any is done.
    fn rate(&self) -> Option<f64> {
        let done = self.done.load(Ordering::Relaxed);
        (done > 0).then(|| self.start.elapsed().as_secs_f64() / done as f64)
    }

    /// Enters a phase: [`SIMULATING`] shows the preflights' bar, any other a spinner with its name; the log says so.
    fn phase(&self, name: &'static str) {
        *self.phase.lock().unwrap_or_else(|e| e.into_inner()) = (name, Instant::now());
        if name == SIMULATING {
            self.bar.disable_steady_tick();
            self.bar.set_style(preflight_bar_style());
            self.bar.set_message("estimator");
        } else {
            self.bar.set_style(ProgressStyle::with_template("{spinner} {msg} ({elapsed})").expect("static template"));
            self.bar.set_message(name);
            self.bar.enable_steady_tick(Duration::from_millis(200));
            tracing::info!(target: TRAINING_LOG, "training the estimator: {name}");
        }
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

impl estimator::TrainingProgress for Progress {
    fn preflights(&self, n: u64) {
        self.inc(n);
    }

    fn phase(&self, name: &'static str) {
        Progress::phase(self, name);
    }
}

/// The training's bar; its estimate of the time left counts the preflights only (the calibration follows).
fn preflight_bar_style() -> ProgressStyle {
    ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} preflights, {elapsed} (eta {eta}, then calibration)")
        .expect("static template")
        .progress_chars("=> ")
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
/// trains (the warning that announces the training, with the work and the expected time); the progress goes to a
/// bar (`bar`) or to the log every [`PROGRESS_LOG_PERIOD`]. The estimator returned is decoded from the file's bytes:
/// the one a later load gives.
pub fn train(plan: &TrainingPlan, bar: bool, why: &str) -> Result<Trained> {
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
    let pb = if bar {
        let pb = ProgressBar::new(preflights);
        pb.set_style(preflight_bar_style());
        pb.set_message("estimator");
        pb
    } else {
        ProgressBar::hidden()
    };
    let now = Instant::now();
    let progress = Progress {
        done: AtomicU64::new(0),
        total: preflights,
        identifications,
        phase: Mutex::new((SIMULATING, now)),
        start: now,
        bar: pb,
    };
    let (stop, ticks) = std::sync::mpsc::channel::<()>();
    let surrogate = std::thread::scope(|scope| {
        if !bar {
            let progress = &progress;
            scope.spawn(move || {
                while let Err(std::sync::mpsc::RecvTimeoutError::Timeout) = ticks.recv_timeout(PROGRESS_LOG_PERIOD) {
                    progress.log();
                }
            });
        }
        let r = estimator::train(plan, estimator_key(plan), &nominal, &tol, &pf, &expected, &progress)
            .map(|e| e.surrogate().clone());
        drop(stop);
        r
    });
    progress.bar.finish_and_clear();
    let surrogate = surrogate?;
    let header = EstimatorHeader {
        key: estimator_key(plan),
        inputs: input_digests(),
        plan: plan.clone(),
        reference: scaled_reference(ref_names, &ref_values, &surrogate)?,
        body_len: 0,
        body_fnv1a: 0,
    };
    let bytes = encode_estimator(&header, &surrogate)?;
    let file = decode_estimator(&bytes).context("decoding the estimator file just encoded")?;
    tracing::info!(target: TRAINING_LOG, "estimator trained in {}: {} bytes", minutes(progress.start.elapsed().as_secs_f64()),
        bytes.len());
    Ok(Trained { estimator: file.estimator, bytes, header: file.header, preflights })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped estimator must be what `eha train` builds from this build's inputs: its header's input hashes
    /// and plan, its body, and its reference unit simulated anew. Fails when the physics, the preflight or the
    /// configuration changed and nobody retrained.
    #[test]
    fn shipped_estimator_matches_this_build() {
        let retrain = format!("retrain and commit it: {RETRAIN_COMMAND}");
        let file = decode_estimator(SHIPPED_ESTIMATOR)
            .unwrap_or_else(|e| panic!("{SHIPPED_PATH} is not a usable estimator file ({e:#}); {retrain}"));
        let plan = TrainingPlan::shipped();
        assert_eq!(file.header.key, estimator_key(&plan), "{SHIPPED_PATH}'s input hash; {retrain}");
        let d = file.header.differences(&plan);
        assert!(d.is_empty(), "{SHIPPED_PATH} was trained on other inputs: {}; {retrain}", d.join("; "));
        let d = reference_differences(&file.header, &file.estimator).unwrap();
        assert!(d.is_empty(), "{SHIPPED_PATH}: {}; {retrain}", d.join("; "));
        assert!(shipped_estimator(&plan).is_ok(), "the default options load the shipped estimator");
    }

    /// Decoding and encoding again gives the same bytes: nothing is lost or reordered, so a freshly trained
    /// estimator (encoded, then decoded) and a loaded one are the same.
    #[test]
    fn the_estimator_file_round_trips_bit_for_bit() {
        let file = decode_estimator(SHIPPED_ESTIMATOR).expect("the shipped file decodes");
        let again = encode_estimator(&file.header, file.estimator.surrogate()).unwrap();
        assert!(again == SHIPPED_ESTIMATOR, "re-encoding changed the file");
    }

    /// Truncated or damaged files are refused with an error saying what is wrong, never a panic, never a load.
    #[test]
    fn damaged_files_are_refused_with_a_reason() {
        let bytes = SHIPPED_ESTIMATOR;
        let (header, _) = read_header(bytes).expect("the shipped header");
        let head_end = bytes.len() - header.body_len as usize;
        let cuts =
            (0..PREAMBLE + 40).chain((PREAMBLE..head_end).step_by(7)).chain((head_end..bytes.len()).step_by(4099));
        for cut in cuts.chain([head_end, bytes.len() - 1]) {
            let e =
                format!("{:#}", decode_estimator(&bytes[..cut]).err().unwrap_or_else(|| panic!("{cut} bytes loaded")));
            assert!(
                e.contains("truncated") || e.contains("damaged header") || e.contains("not an eha estimator file"),
                "cut at {cut}: {e}"
            );
        }
        let flip = |at: usize| {
            let mut b = bytes.to_vec();
            b[at] ^= 0x40;
            decode_estimator(&b).err().map(|e| format!("{e:#}"))
        };
        assert!(flip(0).unwrap().contains("not an eha estimator file"));
        assert!(flip(9).unwrap().contains("estimator file format"));
        for at in [head_end, head_end + 1000, bytes.len() / 2, bytes.len() - 1] {
            assert!(flip(at).unwrap().contains("damaged body"), "flip at {at}");
        }
        let mut longer = bytes.to_vec();
        longer.push(0);
        assert!(format!("{:#}", decode_estimator(&longer).err().unwrap()).contains("damaged"));
    }

    /// A request's differences from the shipped estimator name the options; the options of a plan reproduce it.
    #[test]
    fn plan_differences_name_the_options() {
        let (header, _) = read_header(SHIPPED_ESTIMATOR).expect("the shipped header");
        let small = TrainingPlan { training: 240, degree: 3, ..TrainingPlan::shipped() };
        let d = header.differences(&small);
        assert_eq!(d, ["--training 240 (the file's: 6000)", "--surrogate-degree 3 (the file's: 4)"]);
        assert_eq!(small.options(), " --training 240 --surrogate-degree 3");
        assert_eq!(TrainingPlan::shipped().options(), "");
        assert_ne!(estimator_key(&small), estimator_key(&TrainingPlan::shipped()));
    }
}
