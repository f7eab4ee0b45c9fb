//! The data and control plane (postcard, `version` first): the check request, and the telemetry batches a check's
//! samples travel in, with the borrowed view a receiver reads them in place through.

use crate::{ProtoError, Versioned, PROTOCOL_VERSION};
use serde::{Deserialize, Serialize};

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

/// A check's operating conditions as the plant's sensors read them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Conditions {
    /// Oil temperature, °C.
    pub oil_temperature_c: f64,
    /// Supply pressure as a fraction of the unit's nominal, dimensionless.
    pub supply_ratio: f64,
}

impl Conditions {
    /// Checks that both values are finite, naming the first that is not (`<prefix>.oil_temperature_c`); their range
    /// is the model's to judge.
    pub fn check(&self, prefix: &str) -> Result<(), ProtoError> {
        for (name, v) in [("oil_temperature_c", self.oil_temperature_c), ("supply_ratio", self.supply_ratio)] {
            if !v.is_finite() {
                return Err(ProtoError::Invalid {
                    field: format!("{prefix}.{name}"),
                    reason: format!("{v} is not finite"),
                });
            }
        }
        Ok(())
    }
}

/// Plant -> monitor and prognostics (`<prefix>/<unit>/check/conditions`): check `check` of `unit` starts, at these
/// measured conditions. The monitor runs the monitoring model at them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckConditions {
    /// [`PROTOCOL_VERSION`].
    pub version: u16,
    /// Unit id.
    pub unit: String,
    /// Check id (from the [`CheckRequest`]).
    pub check: u64,
    /// The measured conditions.
    pub conditions: Conditions,
}

impl CheckConditions {
    /// A message of the current protocol version.
    pub fn new(unit: impl Into<String>, check: u64, conditions: Conditions) -> Self {
        CheckConditions { version: PROTOCOL_VERSION, unit: unit.into(), check, conditions }
    }
}

impl Versioned for CheckConditions {
    fn version(&self) -> u16 {
        self.version
    }

    fn check(&self) -> Result<(), ProtoError> {
        self.conditions.check("conditions")
    }
}

/// One sample of a preflight segment. SI units: `com` m (closed loop) or A (open loop), `cor` A, `xs` and `xj` m.
#[derive(Debug, Clone, Copy, PartialEq)]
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

/// Bytes of one [`Sample`] on the wire: `com`, `cor`, `xs`, `xj`, each an f32 little-endian.
pub const SAMPLE_BYTES: usize = 16;

impl Sample {
    /// The sample's wire bytes.
    pub fn to_bytes(self) -> [u8; SAMPLE_BYTES] {
        let mut b = [0u8; SAMPLE_BYTES];
        for (chunk, v) in b.chunks_exact_mut(4).zip([self.com, self.cor, self.xs, self.xj]) {
            chunk.copy_from_slice(&v.to_le_bytes());
        }
        b
    }

    /// The sample of its wire bytes.
    pub fn from_bytes(b: &[u8; SAMPLE_BYTES]) -> Sample {
        let f = |i: usize| f32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        Sample { com: f(0), cor: f(4), xs: f(8), xj: f(12) }
    }

    /// Whether all four values are finite.
    pub fn is_finite(&self) -> bool {
        self.com.is_finite() && self.cor.is_finite() && self.xs.is_finite() && self.xj.is_finite()
    }
}

/// The samples of a received batch as they are on the wire, read in place (no per-sample copy on decoding): a
/// whole number of [`SAMPLE_BYTES`]-byte samples once [`decode`](crate::decode) has checked the batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SampleBytes<'a>(&'a [u8]);

impl<'a> SampleBytes<'a> {
    /// The samples of `bytes`, or None if it is not a whole number of samples.
    pub fn new(bytes: &'a [u8]) -> Option<Self> {
        bytes.len().is_multiple_of(SAMPLE_BYTES).then_some(SampleBytes(bytes))
    }

    fn whole(&self) -> &'a [[u8; SAMPLE_BYTES]] {
        self.0.as_chunks::<SAMPLE_BYTES>().0
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.whole().len()
    }

    /// Whether there is no sample.
    pub fn is_empty(&self) -> bool {
        self.whole().is_empty()
    }

    /// Sample `i`, if any.
    pub fn get(&self, i: usize) -> Option<Sample> {
        self.whole().get(i).map(Sample::from_bytes)
    }

    /// The samples in order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = Sample> + 'a {
        self.whole().iter().map(Sample::from_bytes)
    }

    /// The wire bytes.
    pub fn as_bytes(&self) -> &'a [u8] {
        self.0
    }
}

impl Serialize for SampleBytes<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(self.0)
    }
}

impl<'de: 'a, 'a> Deserialize<'de> for SampleBytes<'a> {
    /// Any byte string: [`TelemetryBatchView`]'s [`Versioned::check`] refuses one that is not whole samples, with a
    /// message naming the field (postcard drops the text of errors raised while deserializing).
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Ok(SampleBytes(<&'de [u8]>::deserialize(d)?))
    }
}

/// [`TelemetryBatch::samples`] on the wire: one byte string of [`SAMPLE_BYTES`] per sample.
mod samples_wire {
    use super::{Sample, SampleBytes, SAMPLE_BYTES};
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(samples: &[Sample], s: S) -> Result<S::Ok, S::Error> {
        let mut bytes = Vec::with_capacity(samples.len() * SAMPLE_BYTES);
        for smp in samples {
            bytes.extend_from_slice(&smp.to_bytes());
        }
        s.serialize_bytes(&bytes)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Sample>, D::Error> {
        let bytes = <&'de [u8]>::deserialize(d)?;
        match SampleBytes::new(bytes) {
            Some(s) => Ok(s.iter().collect()),
            None => Err(serde::de::Error::custom(format!("`samples`: not whole {SAMPLE_BYTES}-byte samples"))),
        }
    }
}

/// Plant or monitor -> prognostics: a batch of consecutive samples of one segment (one test) of one check.
///
/// A check is `segments` segments (step, open-loop step, open-loop sines, ramps: the order of the preflight
/// definition); segment `segment` is `batches` batches numbered by `seq`, each holding samples
/// `seq*ceil(n/batches) ..` of the segment's `n`. The receiver knows `n` and the sample period from the preflight
/// definition, so it checks every batch against them. This is the sender's form; a receiver decodes a
/// [`TelemetryBatchView`] of the same bytes, which reads the samples in place.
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
    /// The conditions the check ran at, as measured (the monitor's: those it was given).
    pub conditions: Conditions,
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
    /// The samples (on the wire: one byte string, [`SAMPLE_BYTES`] per sample).
    #[serde(with = "samples_wire")]
    pub samples: Vec<Sample>,
}

impl Versioned for TelemetryBatch {
    fn version(&self) -> u16 {
        self.version
    }

    fn check(&self) -> Result<(), ProtoError> {
        self.conditions.check("conditions")
    }
}

/// A received [`TelemetryBatch`], borrowed from the payload's bytes: the same fields, the samples read in place.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TelemetryBatchView<'a> {
    /// [`PROTOCOL_VERSION`].
    pub version: u16,
    /// Unit id.
    pub unit: &'a str,
    /// Check id.
    pub check: u64,
    /// The unit's flight-cycle count when the check ran (0 from the monitor).
    pub cycle: u64,
    /// The conditions the check ran at, as measured (the monitor's: those it was given).
    pub conditions: Conditions,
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
    #[serde(borrow)]
    pub samples: SampleBytes<'a>,
}

impl Versioned for TelemetryBatchView<'_> {
    fn version(&self) -> u16 {
        self.version
    }

    fn check(&self) -> Result<(), ProtoError> {
        self.conditions.check("conditions")?;
        if !self.samples.0.len().is_multiple_of(SAMPLE_BYTES) {
            return Err(ProtoError::Invalid {
                field: "samples".into(),
                reason: format!("{} bytes is not a whole number of {SAMPLE_BYTES}-byte samples", self.samples.0.len()),
            });
        }
        Ok(())
    }
}
