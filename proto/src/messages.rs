//! The messages. Postcard ones carry `version` first; JSON ones are documented field by field (docs/ for users of
//! other languages: `proto/PROTOCOL.md`).

use crate::{ProtoError, Versioned, PROTOCOL_VERSION};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The six public fault names, in canonical order (they match `eha_model::Fault::as_str`).
pub const FAULT_NAMES: [&str; 6] =
    ["spool_friction", "jack_friction", "radial_clearance", "corner_radius", "torque_motor", "filter_clogging"];

/// Prognostics -> plant and monitor: run preflight check `check` on `unit` now.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckRequest {
    /// [`PROTOCOL_VERSION`].
    pub version: u16,
    /// Unit id.
    pub unit: String,
    /// Check id, unique per unit and increasing.
    pub check: u64,
}

impl CheckRequest {
    /// A request of the current protocol version.
    pub fn new(unit: impl Into<String>, check: u64) -> Self {
        CheckRequest { version: PROTOCOL_VERSION, unit: unit.into(), check }
    }
}

impl Versioned for CheckRequest {
    fn version(&self) -> u16 {
        self.version
    }
}

/// One sample of a preflight segment. SI units: `com` m (closed loop) or A (open loop), `cor` A, `xs` and `xj` m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Command.
    pub com: f32,
    /// Servovalve current, A.
    pub cor: f32,
    /// Spool position (LVDT), m.
    pub xs: f32,
    /// Jack position (transducer), m.
    pub xj: f32,
}

/// Plant or monitor -> prognostics: a batch of consecutive samples of one segment (one test) of one check.
///
/// A check is `segments` segments (step, open-loop step, open-loop sines, ramps: the order of the preflight
/// definition); segment `segment` is `batches` batches numbered by `seq`, each holding samples
/// `seq*batch_len ..` of it. The receiver knows a segment is complete when it holds all `batches` batches.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TelemetryBatch {
    /// [`PROTOCOL_VERSION`].
    pub version: u16,
    /// Unit id.
    pub unit: String,
    /// Check id (from the [`CheckRequest`]).
    pub check: u64,
    /// The unit's flight-cycle count when the check ran (0 from the monitor).
    pub cycle: u64,
    /// Segment index in the preflight.
    pub segment: u16,
    /// Number of segments of the check.
    pub segments: u16,
    /// Batch number within the segment.
    pub seq: u32,
    /// Number of batches of the segment.
    pub batches: u32,
    /// Simulated time of the first sample, s.
    pub t0: f64,
    /// Sample period, s.
    pub dt: f64,
    /// The samples.
    pub samples: Vec<Sample>,
}

impl Versioned for TelemetryBatch {
    fn version(&self) -> u16 {
        self.version
    }
}

/// Operator -> plant (`<prefix>/<unit>/fault` query payload, JSON): set fault levels and/or growth rates.
///
/// `{"set": {"<name>": level, ...}, "growth": {"<name>": increment per flight cycle, ...}}`, both optional.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultCommand {
    /// New levels in [0, 1].
    #[serde(default)]
    pub set: BTreeMap<String, f64>,
    /// New growth rates, severity per flight cycle, in [0, 1].
    #[serde(default)]
    pub growth: BTreeMap<String, f64>,
}

impl FaultCommand {
    /// Checks every name and value, naming the first problem; nothing is applied on error.
    pub fn validate(&self) -> Result<(), ProtoError> {
        for (part, map) in [("set", &self.set), ("growth", &self.growth)] {
            for (name, v) in map {
                if !FAULT_NAMES.contains(&name.as_str()) {
                    return Err(ProtoError::Invalid {
                        field: format!("{part}.{name}"),
                        reason: format!("unknown fault (expected one of {})", FAULT_NAMES.join(", ")),
                    });
                }
                if !(0.0..=1.0).contains(v) {
                    return Err(ProtoError::Invalid {
                        field: format!("{part}.{name}"),
                        reason: format!("{v} is outside [0, 1]"),
                    });
                }
            }
        }
        Ok(())
    }
}

/// Plant -> operator (reply of the fault queryable, JSON): the unit's whole fault state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultState {
    /// Unit id.
    pub unit: String,
    /// Flight cycles flown.
    pub cycle: u64,
    /// Level of each of the six faults.
    pub levels: BTreeMap<String, f64>,
    /// Growth per flight cycle of each of the six faults.
    pub growth: BTreeMap<String, f64>,
}

/// One fault's estimate in a health report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FaultEstimate {
    /// Estimated severity in [0, 1].
    pub level: f64,
    /// Lower end of the 95 % interval.
    pub low: f64,
    /// Upper end of the 95 % interval.
    pub high: f64,
}

/// Remaining useful life, flight cycles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rul {
    /// Point estimate.
    pub cycles: f64,
    /// Lower bound.
    pub low: f64,
    /// Upper bound.
    pub high: f64,
}

/// Prognostics -> everyone (`<prefix>/<unit>/health`, JSON): one report per preflight check.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HealthReport {
    /// Unit id.
    pub unit: String,
    /// Check id.
    pub check: u64,
    /// The unit's flight cycle at the check.
    pub cycle: u64,
    /// Wall-clock time of the report, RFC 3339 UTC.
    pub time: String,
    /// False when the check lacked data; then `reason` says why, `faults` is empty, and `health_index` and
    /// `alert` are carried over from the unit's last complete check.
    pub complete: bool,
    /// Why the report is incomplete.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// All six faults (empty when incomplete).
    pub faults: BTreeMap<String, FaultEstimate>,
    /// Alert of each fault.
    pub alerts: BTreeMap<String, String>,
    /// 1 = new, 0 = at the maintenance limit (1 minus the largest resolved fault level).
    pub health_index: f64,
    /// `nominal`, `advisory`, `caution` or `warning`.
    pub alert: String,
    /// Remaining useful life, or null before there is enough history.
    pub rul: Option<Rul>,
    /// Why `rul` is null.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rul_reason: Option<String>,
    /// The precursors the estimate was computed from.
    pub precursors: BTreeMap<String, f64>,
}
