//! The recording of one preflight check: the way in for rigs, models and fleet records, and the way out for replays
//! and offline identification. Pure: text in, text out (reading and writing the folder is the caller's:
//! `eha_nodes::recordings`); no clock (the caller gives the time of the recording).
//!
//! A recording is a folder holding `manifest.json` ([`Manifest`]), `plant.csv` (the actuator's responses) and,
//! optionally, `monitor.csv` (the monitoring model's; a rig has none, the node computes it). Each CSV file is one
//! row per sample, [`CSV_HEADER`]: the segment's index in wire order (step, open-loop step, open-loop sines, ramps),
//! the time from the segment's first sample, s, then the four measured signals as the wire's f32, written in their
//! shortest round-trip form so that a value read back is the wire's bit for bit. `docs/recording.md` is the
//! format's reference.
//!
//! A recording is checked against the preflight definition it is read with, which gives every segment's name,
//! command unit, sample count and period: a recording of another definition, format or unit is refused, and an
//! error means no recording.

mod error;
mod stream;
#[cfg(test)]
mod tests;

pub use error::RecordingError;

use eha_estimation::estimator::file::text_digest;
use eha_estimation::preflight::{from_segments, segment_grids, sequences, PreflightTraces};
use eha_model::{Excitation, Preflight, TestSequence};
use serde::{Deserialize, Serialize};

/// The recording format this build writes and reads; a reader refuses another (`docs/recording.md` keeps the
/// history).
pub const FORMAT_VERSION: u32 = 1;

/// Relative tolerance on a segment's sample period against the definition's.
pub const PERIOD_TOLERANCE: f64 = 1e-9;

/// Tolerance on a sample's time `t_s` against `i · dt_s`, in sample periods: far above any rounding of the time
/// (an f32 timestamp of a rig's 1 s segment is within 1.2e-4 of a period), far below a sample dropped or repeated.
pub const TIME_TOLERANCE: f64 = 1e-3;

/// The header of a stream's CSV file: segment index, time from the segment's first sample (s), command (m closed
/// loop, A open loop), servovalve current (A), spool position (m), jack position (m).
pub const CSV_HEADER: [&str; 6] = ["segment", "t_s", "com", "cor_a", "xs_m", "xj_m"];

/// The streams a recording may hold, in manifest order, and their files.
pub const STREAMS: [(&str, &str); 2] = [("plant", "plant.csv"), ("monitor", "monitor.csv")];

/// The preflight definition a recording was made with.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PreflightRef {
    /// FNV-1a 64 of the definition's TOML text, 16 hex digits (the digest an estimator file records of it).
    pub hash: String,
}

/// One segment of a recording: a test of the preflight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentManifest {
    /// The test's name, derived from the definition and stable: `step`, `ol_step`, `ol_sine_5Hz`,
    /// `ramp_up_0.3mm_s`, `ramp_up_3mm_s_load_40kN`, `ramp_down_12mm_s_supply_0.5` (`_2`, `_3` on a repeat).
    pub name: String,
    /// Unit of the `com` column: `m` (closed loop, position) or `A` (open loop, current).
    pub command_unit: String,
    /// Sample period, s.
    pub dt_s: f64,
    /// Number of samples.
    pub samples: usize,
}

/// `manifest.json`: what a recording is of.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// [`FORMAT_VERSION`].
    pub format: u32,
    /// Unit id (letters, digits, `_`, `-`: a unit id of the bus).
    pub unit: String,
    /// Check id.
    pub check: u64,
    /// The unit's flight-cycle count when the check ran, cycles.
    pub cycle: u64,
    /// When the check was recorded, RFC 3339 UTC (given by the caller; unknown: null).
    pub recorded_at: Option<String>,
    /// Where the recording comes from, free text: `eha-plant`, `rig`, `simulink`...
    pub source: String,
    /// The preflight definition it was made with.
    pub preflight: PreflightRef,
    /// The segments, in wire order.
    pub segments: Vec<SegmentManifest>,
    /// The streams it holds: `plant`, optionally `monitor`.
    pub streams: Vec<String>,
    /// The check's operating conditions as the plant measured them (`{"oil_temperature_c", "supply_ratio"}`), or
    /// null when unknown (read as the reference conditions).
    pub conditions: Option<serde_json::Value>,
}

/// The shape a recording of a preflight definition has: what a rig's script needs to write one
/// (`eha recording shape`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingShape {
    /// [`FORMAT_VERSION`].
    pub format: u32,
    /// The definition.
    pub preflight: PreflightRef,
    /// Its segments, in wire order.
    pub segments: Vec<SegmentManifest>,
}

impl RecordingShape {
    /// The shape of recordings of `preflight`, whose TOML text is `preflight_toml`.
    pub fn of(preflight: &Preflight, preflight_toml: &str) -> RecordingShape {
        RecordingShape {
            format: FORMAT_VERSION,
            preflight: PreflightRef { hash: text_digest(preflight_toml) },
            segments: Recording::shape_of(preflight),
        }
    }
}

/// A recording's files as text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordingTexts {
    /// `manifest.json`.
    pub manifest: String,
    /// `plant.csv`.
    pub plant: String,
    /// `monitor.csv`, if the recording has a monitor stream.
    pub monitor: Option<String>,
}

/// The recording of one check: its manifest and responses, checked against the preflight definition.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// What it is of.
    pub manifest: Manifest,
    /// The actuator's responses (measured signals only, as the wire carries them: f32 values, time from each
    /// segment's first sample).
    pub plant: PreflightTraces,
    /// The monitoring model's responses, if recorded.
    pub monitor: Option<PreflightTraces>,
}

impl Recording {
    /// A recording of check `check` of `unit` at flight cycle `cycle` from `source`, recorded at `recorded_at`
    /// (RFC 3339 UTC), of `preflight` (whose TOML text is `preflight_toml`). The traces are checked against the
    /// definition's shape as the files they become, and kept as the recording holds them: values rounded to the
    /// wire's f32, time from each segment's first sample, measured signals only.
    #[allow(clippy::too_many_arguments)] // The manifest's fields: a struct of them would be the manifest itself.
    pub fn new(
        unit: &str,
        check: u64,
        cycle: u64,
        source: &str,
        recorded_at: Option<String>,
        preflight: &Preflight,
        preflight_toml: &str,
        plant: PreflightTraces,
        monitor: Option<PreflightTraces>,
    ) -> Result<Recording, RecordingError> {
        let shape = Recording::shape_of(preflight);
        let plant = stream::normalise("plant.csv", &plant, preflight, &shape)?;
        let monitor = monitor.map(|m| stream::normalise("monitor.csv", &m, preflight, &shape)).transpose()?;
        let streams = STREAMS.iter().take(1 + monitor.is_some() as usize).map(|(s, _)| (*s).to_owned()).collect();
        let manifest = Manifest {
            format: FORMAT_VERSION,
            unit: unit.to_owned(),
            check,
            cycle,
            recorded_at,
            source: source.to_owned(),
            preflight: PreflightRef { hash: text_digest(preflight_toml) },
            segments: shape,
            streams,
            conditions: None,
        };
        check_identity(&manifest)?;
        Ok(Recording { manifest, plant, monitor })
    }

    /// The recording's files.
    pub fn to_texts(&self) -> RecordingTexts {
        let mut manifest = serde_json::to_string_pretty(&self.manifest).expect("a manifest serialises");
        manifest.push('\n');
        RecordingTexts {
            manifest,
            plant: stream::write(&self.plant),
            monitor: self.monitor.as_ref().map(stream::write),
        }
    }

    /// Reads a recording from its files, checked against `preflight` (whose TOML text is `preflight_toml`).
    pub fn from_texts(
        texts: &RecordingTexts,
        preflight: &Preflight,
        preflight_toml: &str,
    ) -> Result<Recording, RecordingError> {
        Recording::from_parts(&texts.manifest, Some(&texts.plant), texts.monitor.as_deref(), preflight, preflight_toml)
    }

    /// Reads a recording from its files as found, any stream file absent (None): the manifest's `streams` must
    /// name exactly the files present.
    pub fn from_parts(
        manifest: &str,
        plant: Option<&str>,
        monitor: Option<&str>,
        preflight: &Preflight,
        preflight_toml: &str,
    ) -> Result<Recording, RecordingError> {
        let manifest = parse_manifest(manifest)?;
        check_identity(&manifest)?;
        let expected = text_digest(preflight_toml);
        if manifest.preflight.hash != expected {
            return Err(RecordingError::OtherPreflight { found: manifest.preflight.hash.clone(), expected });
        }
        let shape = Recording::shape_of(preflight);
        check_segments(&manifest.segments, &shape)?;
        let [plant, monitor] = check_streams(&manifest.streams, [plant, monitor])?;
        let read = |file: &str, text: &str| {
            let traces = stream::read(file, text, &shape)?;
            Ok(from_segments(preflight, traces).expect("one trace per segment of the definition"))
        };
        let plant = read(STREAMS[0].1, plant.expect("check_streams requires the plant stream"))?;
        let monitor = monitor.map(|m| read(STREAMS[1].1, m)).transpose()?;
        Ok(Recording { manifest, plant, monitor })
    }

    /// The segments of a recording of `preflight`, in wire order: name, command unit, sample period and count.
    pub fn shape_of(preflight: &Preflight) -> Vec<SegmentManifest> {
        let mut names: Vec<String> = Vec::new();
        sequences(preflight)
            .into_iter()
            .zip(segment_grids(preflight))
            .map(|(seq, grid)| {
                let base = segment_name(seq);
                let repeats = names.iter().filter(|n| **n == base).count();
                let name = if repeats == 0 { base.clone() } else { format!("{base}_{}", repeats + 1) };
                names.push(base);
                SegmentManifest {
                    name,
                    command_unit: command_unit(seq).to_owned(),
                    dt_s: grid.period(),
                    samples: grid.samples(),
                }
            })
            .collect()
    }

    /// Checks that the recording is of `unit`.
    pub fn expect_unit(&self, unit: &str) -> Result<(), RecordingError> {
        if self.manifest.unit != unit {
            return Err(RecordingError::UnitMismatch { expected: unit.to_owned(), found: self.manifest.unit.clone() });
        }
        Ok(())
    }

    /// The recording in one line: unit, check, cycle, segments, samples per stream, streams.
    pub fn summary(&self) -> String {
        let m = &self.manifest;
        format!(
            "unit {} check {} cycle {}, {} segments, {} samples, streams {}",
            m.unit,
            m.check,
            m.cycle,
            m.segments.len(),
            self.samples(),
            m.streams.join("+")
        )
    }

    /// Samples of one stream, all segments.
    pub fn samples(&self) -> usize {
        self.manifest.segments.iter().map(|s| s.samples).sum()
    }
}

/// The unit of a test's command: `A` open loop (current), `m` closed loop (position).
fn command_unit(seq: &TestSequence) -> &'static str {
    if seq.is_open_loop() {
        "A"
    } else {
        "m"
    }
}

/// A number in a segment's name: at most six decimals, no trailing zeros (`0.3`, `12`, `0.5`).
fn name_number(v: f64) -> String {
    format!("{}", (v * 1e6).round() / 1e6)
}

/// A test's name, before any repeat's suffix: its kind, frequency or speed and direction, load and supply.
fn segment_name(seq: &TestSequence) -> String {
    let mut name = match seq.excitation {
        Excitation::Step { .. } => "step".to_owned(),
        Excitation::OlStep { .. } => "ol_step".to_owned(),
        Excitation::OlSine { frequency, .. } => format!("ol_sine_{}Hz", name_number(frequency)),
        Excitation::Sine { frequency, .. } => format!("sine_{}Hz", name_number(frequency)),
        Excitation::Ramp { slope, .. } => {
            let dir = if slope > 0.0 { "up" } else { "down" };
            format!("ramp_{dir}_{}mm_s", name_number(slope.abs() * 1e3))
        }
    };
    if seq.load != 0.0 {
        name += &format!("_load_{}kN", name_number(seq.load / 1e3));
    }
    if seq.supply.mean != 1.0 {
        name += &format!("_supply_{}", name_number(seq.supply.mean));
    }
    name
}

/// Parses `manifest.json`: its format first (a manifest of another format is refused as such, whatever its
/// fields), then its fields, each error naming the field or the line.
fn parse_manifest(text: &str) -> Result<Manifest, RecordingError> {
    let value: serde_json::Value = serde_json::from_str(text).map_err(|e| manifest_error(&e))?;
    if let Some(found) = value.get("format").and_then(serde_json::Value::as_u64) {
        if found != FORMAT_VERSION as u64 {
            return Err(RecordingError::UnknownFormat {
                found: u32::try_from(found).unwrap_or(u32::MAX),
                supported: FORMAT_VERSION,
            });
        }
    }
    serde_json::from_str(text).map_err(|e| manifest_error(&e))
}

fn manifest_error(e: &serde_json::Error) -> RecordingError {
    let (line, column) = (e.line(), e.column());
    if !e.is_data() {
        return RecordingError::ManifestSyntax { line, column, reason: e.to_string() };
    }
    let full = e.to_string();
    let reason = full.rsplit_once(" at line ").map_or(full.as_str(), |(r, _)| r).to_owned();
    let quoted = |prefix: &str| reason.strip_prefix(prefix).and_then(|r| r.split('`').next()).map(str::to_owned);
    if let Some(field) = quoted("unknown field `") {
        RecordingError::ManifestUnknownField { field, line }
    } else if let Some(field) = quoted("missing field `") {
        RecordingError::ManifestMissingField { field, line }
    } else {
        RecordingError::ManifestInvalid { line, reason }
    }
}

/// The manifest's own fields: its unit id and time.
fn check_identity(m: &Manifest) -> Result<(), RecordingError> {
    eha_proto::keys::validate_unit("unit", &m.unit)
        .map_err(|e| RecordingError::InvalidUnit { reason: e.to_string() })?;
    if let Some(t) = &m.recorded_at {
        let bad = |reason: String| RecordingError::RecordedAt { value: t.clone(), reason };
        if !t.ends_with('Z') {
            return Err(bad("not UTC: it must end in `Z`".into()));
        }
        humantime::parse_rfc3339_weak(t).map_err(|e| bad(e.to_string()))?;
    }
    Ok(())
}

/// The manifest's segments against the definition's: the same names in the same order, then each one's command
/// unit, period and sample count.
fn check_segments(found: &[SegmentManifest], shape: &[SegmentManifest]) -> Result<(), RecordingError> {
    for (index, def) in shape.iter().enumerate() {
        if !found.iter().any(|s| s.name == def.name) {
            return Err(RecordingError::MissingSegment { name: def.name.clone(), index });
        }
    }
    for (index, s) in found.iter().enumerate() {
        if found[..index].iter().any(|p| p.name == s.name) || !shape.iter().any(|d| d.name == s.name) {
            return Err(RecordingError::ExtraSegment { name: s.name.clone(), index });
        }
    }
    for (index, (s, def)) in found.iter().zip(shape).enumerate() {
        if s.name != def.name {
            return Err(RecordingError::SegmentOrder { index, found: s.name.clone(), expected: def.name.clone() });
        }
        if s.command_unit != def.command_unit {
            return Err(RecordingError::CommandUnit {
                index,
                name: s.name.clone(),
                kind: if def.command_unit == "A" { "open-loop" } else { "closed-loop" }.into(),
                expected: def.command_unit.clone(),
                found: s.command_unit.clone(),
            });
        }
        if !(s.dt_s.is_finite() && (s.dt_s - def.dt_s).abs() <= PERIOD_TOLERANCE * def.dt_s) {
            return Err(RecordingError::Period {
                file: "manifest.json".into(),
                index,
                name: s.name.clone(),
                expected: def.dt_s,
                found: s.dt_s,
            });
        }
        if s.samples != def.samples {
            return Err(RecordingError::SampleCount {
                file: "manifest.json".into(),
                index,
                name: s.name.clone(),
                expected: def.samples,
                found: s.samples,
            });
        }
    }
    Ok(())
}

/// The manifest's `streams` against the files present ([`STREAMS`] order): `plant`, optionally `monitor`, each
/// named once, each named one present and each present one named. The texts of the streams, in that order.
fn check_streams<'a>(streams: &[String], texts: [Option<&'a str>; 2]) -> Result<[Option<&'a str>; 2], RecordingError> {
    let bad = |reason: String| RecordingError::Streams { streams: streams.to_vec(), reason };
    for (i, s) in streams.iter().enumerate() {
        if !STREAMS.iter().any(|(n, _)| n == s) {
            return Err(bad(format!("`{s}` is not a stream (plant, monitor)")));
        }
        if streams[..i].contains(s) {
            return Err(bad(format!("`{s}` is named twice")));
        }
    }
    if !streams.iter().any(|s| s == STREAMS[0].0) {
        return Err(bad("a recording holds the plant stream".into()));
    }
    for ((name, file), text) in STREAMS.iter().zip(texts) {
        let named = streams.iter().any(|s| s == name);
        match (named, text.is_some()) {
            (true, false) => {
                return Err(RecordingError::MissingStream { stream: (*name).into(), file: (*file).into() });
            }
            (false, true) => return Err(bad(format!("{file} is present but `{name}` is not named"))),
            _ => {}
        }
    }
    Ok(texts)
}
