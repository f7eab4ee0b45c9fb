//! The estimator file: its format, and its check against the inputs of this build. Pure: bytes in, estimator out
//! (reading, caching and writing files is the caller's: `eha_nodes::artifacts`).
//!
//! An estimator is expensive to build (thousands of detailed-model preflights) and deterministic for given inputs:
//! the parameter files, the preflight, the training plan, the format versions and the crate version. Its file
//! records them, so that a build knows whether an estimator is its own without training it again.
//!
//! **Format 1** (`models/README.md` keeps the version history). All integers little-endian:
//!
//! | bytes | field |
//! |---|---|
//! | 8 | magic [`ESTIMATOR_MAGIC`], `EHA-EST\0` |
//! | 2 | file format, u16 ([`ESTIMATOR_FILE_FORMAT`]) |
//! | 4 | header length `h`, u32 |
//! | `h` | [`EstimatorHeader`], postcard: the input hash (the cache key), each input's digest, the [`TrainingPlan`], the [`ReferenceUnit`], the body's length and FNV-1a 64 checksum |
//! | rest | the [`Surrogate`], postcard, f64 as stored in memory |
//!
//! The header is read first: a file of another surrogate format is recognised as such without decoding its body.
//! Nothing in the file depends on the machine or the time it was built, so training the same plan on the same
//! inputs writes the same bytes, and a loaded estimator is bit for bit the one training produced.
//!
//! The input hashes see the configuration files, not the code: the [`ReferenceUnit`], one fixed unit's precursors
//! simulated anew ([`reference_differences`]), shows whether the physics or the precursors changed since training.

use super::{transformed, Estimator, Surrogate, TrainingPlan, SURROGATE_FORMAT};
use crate::error::{EstimationError, EstimatorFileError};
use crate::precursors;
use crate::preflight::{self, PreflightTraces};
use eha_model::conditions::CONDITIONS_TOML;
use eha_model::params::{FAULTS_TOML, NOMINAL_TOML, VARIABILITY_TOML};
use eha_model::sequence::PREFLIGHT_TOML;
use eha_model::{FaultLevels, Params, Preflight, Tolerances};
use serde::{Deserialize, Serialize};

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
/// Magic, file format and header length, bytes.
const PREAMBLE: usize = 8 + 2 + 4;

type Result<T> = std::result::Result<T, EstimatorFileError>;

/// One input of an estimator and its digest: the configuration files by their FNV-1a 64 hash, the versions as they
/// are.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct InputDigest {
    /// What the input is, e.g. `configs/preflight.toml`.
    pub name: String,
    /// Its hash (16 hex digits) or version.
    pub digest: String,
}

/// The inputs of an estimator besides its plan, as this build has them: the crate version (the workspace's, which
/// every crate of the product shares), the surrogate's format and the configuration files compiled in.
pub fn input_digests() -> Vec<InputDigest> {
    let file = |name: &str, text: &str| InputDigest { name: name.into(), digest: text_digest(text) };
    vec![
        InputDigest { name: "eha version".into(), digest: env!("CARGO_PKG_VERSION").into() },
        InputDigest { name: "surrogate format".into(), digest: SURROGATE_FORMAT.to_string() },
        file("configs/nominal.toml", NOMINAL_TOML),
        file("configs/faults.toml", FAULTS_TOML),
        file("configs/variability.toml", VARIABILITY_TOML),
        file("configs/preflight.toml", PREFLIGHT_TOML),
        file("configs/conditions.toml", CONDITIONS_TOML),
    ]
}

/// The digest of a configuration file's text, as an estimator file records it: FNV-1a 64, 16 hex digits. A
/// recording names its preflight definition by it too (`eha-recording`), so both say the same of the same file.
pub fn text_digest(text: &str) -> String {
    format!("{:016x}", fnv1a(&[text.as_bytes()]))
}

/// The input hash of an artefact of `kind` (`estimator`, `maps`) built with the options whose canonical text is
/// `options`, on this build's inputs (the crate version and the configuration files): its cache key, 16 hex digits.
pub fn input_hash(kind: &str, options: &str) -> String {
    let h = fnv1a(&[
        kind.as_bytes(),
        options.as_bytes(),
        env!("CARGO_PKG_VERSION").as_bytes(),
        NOMINAL_TOML.as_bytes(),
        FAULTS_TOML.as_bytes(),
        VARIABILITY_TOML.as_bytes(),
        PREFLIGHT_TOML.as_bytes(),
        CONDITIONS_TOML.as_bytes(),
    ]);
    format!("{h:016x}")
}

/// The input hash of an estimator trained by `plan` on this build's inputs: its cache key.
pub fn estimator_key(plan: &TrainingPlan) -> String {
    input_hash("estimator", &plan.canonical())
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
    /// The header of an estimator trained by `plan` on this build's inputs, with its `reference` unit; the body's
    /// length and checksum are set when the file is encoded ([`encode_estimator`]).
    pub fn new(plan: &TrainingPlan, reference: ReferenceUnit) -> Self {
        EstimatorHeader {
            key: estimator_key(plan),
            inputs: input_digests(),
            plan: plan.clone(),
            reference,
            body_len: 0,
            body_fnv1a: 0,
        }
    }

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

/// Encodes an estimator file: `header`'s body length and checksum are set from `s`.
pub fn encode_estimator(header: &EstimatorHeader, s: &Surrogate) -> Result<Vec<u8>> {
    let encode =
        |what: &'static str| move |e: postcard::Error| EstimatorFileError::Encode { what, reason: e.to_string() };
    let body = postcard::to_stdvec(s).map_err(encode("the estimator"))?;
    let header = EstimatorHeader { body_len: body.len() as u64, body_fnv1a: fnv1a(&[&body]), ..header.clone() };
    let head = postcard::to_stdvec(&header).map_err(encode("the estimator file's header"))?;
    let head_len = u32::try_from(head.len()).map_err(|_| EstimatorFileError::HeaderTooLong { len: head.len() })?;
    let mut out = Vec::with_capacity(PREAMBLE + head.len() + body.len());
    out.extend_from_slice(&ESTIMATOR_MAGIC);
    out.extend_from_slice(&ESTIMATOR_FILE_FORMAT.to_le_bytes());
    out.extend_from_slice(&head_len.to_le_bytes());
    out.extend_from_slice(&head);
    out.extend_from_slice(&body);
    Ok(out)
}

/// Reads an estimator file's header, returning it with the body's bytes (not yet checked). Every damage is an error
/// saying what is wrong: not an estimator file, another file format, truncated, a header that does not decode.
pub fn read_header(bytes: &[u8]) -> Result<(EstimatorHeader, &[u8])> {
    if bytes.len() < ESTIMATOR_MAGIC.len() || bytes[..8] != ESTIMATOR_MAGIC {
        if !bytes.is_empty() && ESTIMATOR_MAGIC.starts_with(bytes) {
            return Err(EstimatorFileError::TruncatedPreamble { len: bytes.len() });
        }
        return Err(EstimatorFileError::NotAnEstimatorFile);
    }
    if bytes.len() < PREAMBLE {
        return Err(EstimatorFileError::TruncatedPreamble { len: bytes.len() });
    }
    let version = u16::from_le_bytes([bytes[8], bytes[9]]);
    if version != ESTIMATOR_FILE_FORMAT {
        return Err(EstimatorFileError::FileFormat { found: version, reads: ESTIMATOR_FILE_FORMAT });
    }
    let h = u32::from_le_bytes([bytes[10], bytes[11], bytes[12], bytes[13]]) as usize;
    if bytes.len() - PREAMBLE < h {
        return Err(EstimatorFileError::TruncatedHeader { header_len: h, available: bytes.len() - PREAMBLE });
    }
    let damaged = |reason: String| EstimatorFileError::DamagedHeader { reason };
    let (header, rest) = postcard::take_from_bytes::<EstimatorHeader>(&bytes[PREAMBLE..PREAMBLE + h])
        .map_err(|e| damaged(e.to_string()))?;
    if !rest.is_empty() {
        return Err(damaged(format!("{} bytes left over", rest.len())));
    }
    Ok((header, &bytes[PREAMBLE + h..]))
}

/// Decodes an estimator file's body against its header: length, checksum, the surrogate, and the estimator built
/// from it.
pub fn decode_body(header: &EstimatorHeader, body: &[u8]) -> Result<Estimator> {
    if body.len() as u64 != header.body_len {
        return Err(EstimatorFileError::BodyLength { len: body.len() as u64, expected: header.body_len });
    }
    let damaged = |reason: String| EstimatorFileError::DamagedBody { reason };
    if fnv1a(&[body]) != header.body_fnv1a {
        return Err(damaged("its checksum is not the header's".into()));
    }
    let (s, rest) = postcard::take_from_bytes::<Surrogate>(body).map_err(|e| damaged(e.to_string()))?;
    if !rest.is_empty() {
        return Err(damaged(format!("{} bytes left over", rest.len())));
    }
    if s.format != SURROGATE_FORMAT || s.key != header.key {
        return Err(damaged(format!(
            "a surrogate of format {} and key {}, the header's {} and {}",
            s.format, s.key, SURROGATE_FORMAT, header.key
        )));
    }
    Estimator::new(s).map_err(EstimatorFileError::Estimator)
}

/// Decodes a whole estimator file, checking its integrity (not its inputs: [`EstimatorHeader::differences`]).
pub fn decode_estimator(bytes: &[u8]) -> Result<EstimatorFile> {
    let (header, body) = read_header(bytes)?;
    if let Some(d) = header.inputs.iter().find(|i| i.name == "surrogate format") {
        if d.digest != SURROGATE_FORMAT.to_string() {
            return Err(EstimatorFileError::SurrogateFormat { found: d.digest.clone(), reads: SURROGATE_FORMAT });
        }
    }
    let estimator = decode_body(&header, body)?;
    Ok(EstimatorFile { header, estimator, size: bytes.len() })
}

/// The reference unit's precursors simulated by this build, before scaling: names and transformed values.
/// `expected` is the monitoring model's preflight ([`preflight::run_monitor`]).
pub fn reference_precursors(expected: &PreflightTraces) -> Result<(Vec<String>, Vec<f64>)> {
    let at = |step: &'static str| move |source: EstimationError| EstimatorFileError::Reference { step, source };
    let nominal = Params::nominal();
    let unit = nominal.with_variability(&Tolerances::default(), REFERENCE_SEED);
    let levels = FaultLevels::from_array([REFERENCE_LEVEL; 6])
        .map_err(|e| at("the reference unit's fault levels")(EstimationError::Model(e)))?;
    let traces = preflight::run_unit(&unit, &levels, REFERENCE_SEED, &Preflight::default())
        .map_err(at("simulating the reference unit"))?;
    let p = precursors::compute(&traces, expected).map_err(at("the reference unit's precursors"))?;
    Ok(transformed(&p))
}

/// The [`ReferenceUnit`] of `s` from the reference precursors ([`reference_precursors`]): their values over the
/// surrogate's scale.
pub fn reference_unit(names: Vec<String>, values: &[f64], s: &Surrogate) -> Result<ReferenceUnit> {
    if names != s.precursors {
        return Err(EstimatorFileError::ReferencePrecursors);
    }
    let scaled = values.iter().zip(&s.scale).map(|(v, sc)| v / sc).collect();
    Ok(ReferenceUnit { seed: REFERENCE_SEED, level: REFERENCE_LEVEL, precursors: names, scaled })
}

/// Simulates the reference unit anew and says where its precursors moved from those of the file's `est` by more
/// than [`REFERENCE_TOLERANCE`] of their healthy spread: a change of the physics or the precursors.
pub fn reference_differences(header: &EstimatorHeader, est: &Estimator) -> Result<Vec<String>> {
    let expected = preflight::run_monitor(&Params::nominal(), &Preflight::default())
        .map_err(|source| EstimatorFileError::Reference { step: "monitoring-model preflight", source })?;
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The estimator shipped with the product (`models/estimator.bin`): a real file to take apart.
    const SHIPPED: &[u8] = include_bytes!("../../../../models/estimator.bin");

    /// Decoding and encoding again gives the same bytes: nothing is lost or reordered, so a freshly trained
    /// estimator (encoded, then decoded) and a loaded one are the same.
    #[test]
    fn the_estimator_file_round_trips_bit_for_bit() {
        let file = decode_estimator(SHIPPED).expect("the shipped file decodes");
        let again = encode_estimator(&file.header, file.estimator.surrogate()).unwrap();
        assert!(again == SHIPPED, "re-encoding changed the file");
    }

    /// Truncated or damaged files are refused with an error saying what is wrong, never a panic, never a load.
    #[test]
    fn damaged_files_are_refused_with_a_reason() {
        let bytes = SHIPPED;
        let (header, _) = read_header(bytes).expect("the shipped header");
        let head_end = bytes.len() - header.body_len as usize;
        let cuts =
            (0..PREAMBLE + 40).chain((PREAMBLE..head_end).step_by(7)).chain((head_end..bytes.len()).step_by(4099));
        for cut in cuts.chain([head_end, bytes.len() - 1]) {
            let e = decode_estimator(&bytes[..cut]).err().unwrap_or_else(|| panic!("{cut} bytes loaded")).to_string();
            assert!(
                e.contains("truncated") || e.contains("damaged header") || e.contains("not an eha estimator file"),
                "cut at {cut}: {e}"
            );
        }
        let flip = |at: usize| {
            let mut b = bytes.to_vec();
            b[at] ^= 0x40;
            decode_estimator(&b).err().map(|e| e.to_string())
        };
        assert!(flip(0).unwrap().contains("not an eha estimator file"));
        assert!(flip(9).unwrap().contains("estimator file format"));
        for at in [head_end, head_end + 1000, bytes.len() / 2, bytes.len() - 1] {
            assert!(flip(at).unwrap().contains("damaged body"), "flip at {at}");
        }
        let mut longer = bytes.to_vec();
        longer.push(0);
        assert!(decode_estimator(&longer).err().unwrap().to_string().contains("damaged"));
    }

    /// A request's differences from the shipped estimator name the options; the options of a plan reproduce it.
    #[test]
    fn plan_differences_name_the_options() {
        let (header, _) = read_header(SHIPPED).expect("the shipped header");
        let small = TrainingPlan { training: 240, degree: 3, ..TrainingPlan::shipped() };
        let d = header.differences(&small);
        assert_eq!(d, ["--training 240 (the file's: 6000)", "--surrogate-degree 3 (the file's: 4)"]);
        assert_eq!(small.options(), " --training 240 --surrogate-degree 3");
        assert_eq!(TrainingPlan::shipped().options(), "");
        assert_ne!(estimator_key(&small), estimator_key(&TrainingPlan::shipped()));
    }
}
