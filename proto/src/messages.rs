//! The messages. Postcard ones carry `version` first; JSON ones are documented field by field (docs/ for users of
//! other languages: `proto/PROTOCOL.md`).

use crate::{AlertLevel, FaultName, ProtoError, Reference, Versioned, FAULT_NAMES, PROTOCOL_VERSION};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;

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
        if !self.samples.0.len().is_multiple_of(SAMPLE_BYTES) {
            return Err(ProtoError::Invalid {
                field: "samples".into(),
                reason: format!("{} bytes is not a whole number of {SAMPLE_BYTES}-byte samples", self.samples.0.len()),
            });
        }
        Ok(())
    }
}

/// Operator -> plant (`<prefix>/<unit>/fault` query payload, JSON): set fault levels and/or growth rates.
///
/// `{"set": {"<name>": level, ...}, "growth": {"<name>": increment per flight cycle, ...}}`, both optional.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultCommand {
    /// New levels in [0, 1], by fault name (names are checked by [`FaultCommand::validate`], which says which one
    /// is wrong).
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
                if FaultName::from_name(name).is_none() {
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

    /// The validated levels and growth rates by fault: [`FaultCommand::validate`], then the names as faults.
    #[allow(clippy::type_complexity)]
    pub fn faults(&self) -> Result<(BTreeMap<FaultName, f64>, BTreeMap<FaultName, f64>), ProtoError> {
        self.validate()?;
        let typed = |m: &BTreeMap<String, f64>| {
            m.iter().filter_map(|(n, v)| FaultName::from_name(n).map(|f| (f, *v))).collect::<BTreeMap<_, _>>()
        };
        Ok((typed(&self.set), typed(&self.growth)))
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
    pub levels: BTreeMap<FaultName, f64>,
    /// Growth per flight cycle of each of the six faults.
    pub growth: BTreeMap<FaultName, f64>,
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

/// Remaining useful life of the unit, flight cycles from the check it is reported with: the earliest, draw by draw,
/// over the faults the checks resolve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rul {
    /// Point estimate (median), flight cycles.
    pub cycles: f64,
    /// Lower end of the 90 % interval, flight cycles.
    pub low: f64,
    /// Upper end of the 90 % interval, flight cycles; null when it lies beyond the prediction horizon.
    pub high: Option<f64>,
    /// The fault that drives it (the one with the earliest median).
    pub fault: FaultName,
    /// Each resolvable fault's own remaining life and how its trend was modelled.
    pub faults: BTreeMap<FaultName, FaultRul>,
    /// The faults at their maintenance limit: the upper end of the estimate's 95 % interval reaches it, so it cannot
    /// be excluded and the remaining life is 0 (`cycles`, `low` and `high` all 0), whatever the trend says. Reports
    /// stored before this field existed read as none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub at_limit: Vec<FaultName>,
}

/// A change of level in a fault's estimates (a jump, not wear: a contamination event, damage), where the fault's
/// trend restarts: its remaining life is forecast from the estimates from `check` on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LevelBreak {
    /// The fault.
    pub fault: FaultName,
    /// The check of the first estimate at the new level.
    pub check: u64,
    /// Its flight cycle.
    pub cycle: u64,
    /// The change of level, severity (negative: the level fell).
    pub jump: f64,
    /// The level the estimates before it led to, at that check, severity.
    pub before: f64,
    /// The estimate at the check, severity.
    pub after: f64,
    /// True while no later check confirms it (it is the latest): the next check says whether the level stays
    /// (a break) or comes back (one disturbed check, then left out of the trend).
    pub provisional: bool,
}

/// One fault's remaining useful life within a [`Rul`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultRul {
    /// Median flight cycles until the level reaches 1; null when the fault is not trending there within the horizon.
    pub cycles: Option<f64>,
    /// Lower end of the 90 % interval (null as `cycles`).
    pub low: Option<f64>,
    /// Upper end of the 90 % interval; null when beyond the horizon.
    pub high: Option<f64>,
    /// Posterior weight of each degradation model (`stationary`, `linear`, `exponential`, `rate_change`), summing to 1.
    pub models: BTreeMap<String, f64>,
}

/// A query of `<prefix>/<unit>/health/history`: selector parameters, all optional, combined with AND.
///
/// `from_check=N;to_check=M` (inclusive check ids), `since=T;until=T` (RFC 3339 UTC, inclusive, on the report's
/// `time`), `last=K` (only the K most recent of those), `limit=L` (at most L reports in the reply, oldest first;
/// default [`HISTORY_PAGE_DEFAULT`], at most [`HISTORY_PAGE_MAX`]). A reply that leaves matches out carries the
/// selector parameters of the next page ([`HistoryQuery::next_page`]) in its attachment, `next=<parameters>`.
/// Unknown or repeated parameters are rejected.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct HistoryQuery {
    /// Lowest check id.
    pub from_check: Option<u64>,
    /// Highest check id.
    pub to_check: Option<u64>,
    /// Earliest report time, normalised to RFC 3339 UTC with milliseconds (comparable as text with `time`).
    pub since: Option<String>,
    /// Latest report time, normalised like `since`.
    pub until: Option<String>,
    /// Keep only the most recent K matching reports.
    pub last: Option<usize>,
    /// At most this many reports in one reply (None: [`HISTORY_PAGE_DEFAULT`]).
    pub limit: Option<usize>,
}

/// Reports in a history reply when the query sets no `limit`.
pub const HISTORY_PAGE_DEFAULT: usize = 100;
/// The largest `limit` of a history query: a reply is at most this many reports (a few MB of JSON).
pub const HISTORY_PAGE_MAX: usize = 1000;
/// The attachment key of a history reply that has a next page: `next=<selector parameters>`.
pub const NEXT_PAGE_ATTACHMENT: &str = "next";

fn percent_decode(field: &str, s: &str) -> Result<String, ProtoError> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = s.get(i + 1..i + 3).and_then(|h| u8::from_str_radix(h, 16).ok());
            let Some(v) = hex else {
                return Err(ProtoError::Invalid {
                    field: field.into(),
                    reason: format!("bad percent-escape in `{s}`"),
                });
            };
            out.push(v);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).map_err(|_| ProtoError::Invalid { field: field.into(), reason: "not UTF-8".into() })
}

fn normalise_time(field: &str, v: &str) -> Result<String, ProtoError> {
    let t = humantime::parse_rfc3339_weak(v).map_err(|e| ProtoError::Invalid {
        field: field.into(),
        reason: format!("`{v}` is not an RFC 3339 time ({e})"),
    })?;
    Ok(humantime::format_rfc3339_millis(t).to_string())
}

impl HistoryQuery {
    /// Parses selector parameters (`a=1;b=2`, percent-encoded values), naming the offending parameter on error.
    pub fn from_parameters(params: &str) -> Result<Self, ProtoError> {
        let mut q = HistoryQuery::default();
        let mut seen = std::collections::BTreeSet::new();
        for part in params.split(';').filter(|p| !p.is_empty()) {
            let (k, v) = part.split_once('=').unwrap_or((part, ""));
            let k = percent_decode("parameter", k)?;
            let v = percent_decode(&k, v)?;
            if !seen.insert(k.clone()) {
                return Err(ProtoError::Invalid { field: k, reason: "given twice".into() });
            }
            let int = |v: &str| {
                v.parse::<u64>().map_err(|_| ProtoError::Invalid {
                    field: k.clone(),
                    reason: format!("`{v}` is not a non-negative integer"),
                })
            };
            match k.as_str() {
                "from_check" => q.from_check = Some(int(&v)?),
                "to_check" => q.to_check = Some(int(&v)?),
                "last" => q.last = Some(usize::try_from(int(&v)?).unwrap_or(usize::MAX)),
                "limit" => {
                    let l = int(&v)?;
                    if !(1..=HISTORY_PAGE_MAX as u64).contains(&l) {
                        return Err(ProtoError::Invalid {
                            field: k.clone(),
                            reason: format!("{l} is outside 1..={HISTORY_PAGE_MAX} reports per reply"),
                        });
                    }
                    q.limit = Some(l as usize);
                }
                "since" => q.since = Some(normalise_time(&k, &v)?),
                "until" => q.until = Some(normalise_time(&k, &v)?),
                _ => {
                    return Err(ProtoError::Invalid {
                        field: k.clone(),
                        reason: "unknown parameter (expected from_check, to_check, since, until, last, limit)".into(),
                    })
                }
            }
        }
        if let (Some(a), Some(b)) = (q.from_check, q.to_check) {
            if a > b {
                return Err(ProtoError::Invalid { field: "from_check".into(), reason: format!("{a} > to_check {b}") });
            }
        }
        if let (Some(a), Some(b)) = (&q.since, &q.until) {
            if a > b {
                return Err(ProtoError::Invalid { field: "since".into(), reason: format!("{a} is after until {b}") });
            }
        }
        Ok(q)
    }

    /// The selector parameters of this query (the inverse of [`HistoryQuery::from_parameters`]).
    pub fn to_parameters(&self) -> String {
        let mut p = Vec::new();
        if let Some(v) = self.from_check {
            p.push(format!("from_check={v}"));
        }
        if let Some(v) = self.to_check {
            p.push(format!("to_check={v}"));
        }
        if let Some(v) = &self.since {
            p.push(format!("since={v}"));
        }
        if let Some(v) = &self.until {
            p.push(format!("until={v}"));
        }
        if let Some(v) = self.last {
            p.push(format!("last={v}"));
        }
        if let Some(v) = self.limit {
            p.push(format!("limit={v}"));
        }
        p.join(";")
    }

    /// Reports in one reply: `limit`, or [`HISTORY_PAGE_DEFAULT`].
    pub fn page_size(&self) -> usize {
        self.limit.unwrap_or(HISTORY_PAGE_DEFAULT).clamp(1, HISTORY_PAGE_MAX)
    }

    /// The query of the page after one that ended at check `last_check`: the same parameters, from the next check
    /// on. (With `last = K`, the K most recent of the rest are the rest of the K most recent.) None when
    /// `last_check` is the highest possible id or past `to_check`.
    pub fn next_page(&self, last_check: u64) -> Option<HistoryQuery> {
        let from = last_check.checked_add(1)?;
        if self.to_check.is_some_and(|to| from > to) {
            return None;
        }
        Some(HistoryQuery { from_check: Some(from), ..self.clone() })
    }

    /// Whether a report passes the check and time bounds (`last` is applied by the caller, over the matches).
    pub fn matches(&self, check: u64, time: &str) -> bool {
        self.from_check.is_none_or(|a| check >= a)
            && self.to_check.is_none_or(|b| check <= b)
            && self.since.as_deref().is_none_or(|a| time >= a)
            && self.until.as_deref().is_none_or(|b| time <= b)
    }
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
    pub faults: BTreeMap<FaultName, FaultEstimate>,
    /// Alert of each fault.
    pub alerts: BTreeMap<FaultName, AlertLevel>,
    /// 1 = new, 0 = at the maintenance limit (1 minus the largest resolved fault level).
    pub health_index: f64,
    /// The unit's alert: the most severe of its faults' and its remaining life's.
    pub alert: AlertLevel,
    /// Remaining useful life, or null before there is enough history.
    pub rul: Option<Rul>,
    /// Why `rul` is null.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rul_reason: Option<String>,
    /// The precursors the estimate was computed from.
    pub precursors: BTreeMap<String, f64>,
    /// What the estimates are relative to: the unit's own healthy baseline check or the population of healthy
    /// units. Reports stored before this field existed read as `population`.
    #[serde(default)]
    pub reference: Reference,
    /// The check whose precursors are the unit's baseline, when it has one; a report whose `baseline_check` is its
    /// own `check` is the one that became the baseline.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baseline_check: Option<u64>,
    /// Why this check, which the unit's baseline policy would have made its baseline, was not: a resolvable fault
    /// reads above what healthy units reach against the population (a worn unit taken as its own reference would
    /// read its wear as zero from then on), or, under `first_healthy_check`, the check does not look healthy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baseline_refused: Option<String>,
    /// Each fault's latest change of level in the current trend segment, where its trend restarts. Reports stored
    /// before this field existed read as none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub level_breaks: Vec<LevelBreak>,
    /// The unit's life this check belongs to: 0 until the first recorded maintenance ([`MaintenanceRecord`]), then
    /// the number of the last maintenance before the check. The trend and the remaining life use the reports of the
    /// current life only. Reports stored before this field existed read as 0.
    #[serde(default)]
    pub life: u32,
    /// How current the unit's health is (`status`, `since`, `missing`): a report of a unit the node cannot check
    /// says so, and its carried-over `health_index` is never presented as fresh. Reports stored before these fields
    /// existed read as `fresh`.
    #[serde(flatten)]
    pub freshness: Freshness,
}

/// Whether a unit's health is current ([`Freshness::status`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UnitStatus {
    /// The unit's last complete check is at most `stale_after_checks` checks old: its health and remaining life are
    /// current (an incomplete check now and then does not change that).
    #[default]
    Fresh,
    /// The unit is reachable but its last `stale_after_checks` checks (or more) were incomplete: its health and
    /// remaining life are those of its last complete check, at `since`.
    Stale,
    /// The unit cannot be checked: its liveliness token is gone (the plant is down, or cut off from this node), so
    /// no check is started; its health is that of its last complete check, at `since`.
    Unreachable,
}

impl UnitStatus {
    /// The public name (`fresh`, `stale`, `unreachable`).
    pub fn as_str(self) -> &'static str {
        match self {
            UnitStatus::Fresh => "fresh",
            UnitStatus::Stale => "stale",
            UnitStatus::Unreachable => "unreachable",
        }
    }
}

impl fmt::Display for UnitStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How current a unit's health is, in each [`HealthReport`] and in the [`FleetStatus`].
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Freshness {
    /// `fresh`, `stale` or `unreachable`.
    #[serde(default)]
    pub status: UnitStatus,
    /// When not `fresh`: the time (RFC 3339 UTC) of the unit's last complete check, which the health index and the
    /// remaining life are from; null if it never had one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub since: Option<String>,
    /// The nodes whose part is missing (`plant`, `monitor`): in an incomplete check, or whose liveliness token is
    /// gone. Empty for a complete check.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub missing: Vec<String>,
}

/// A node's liveliness in the [`FleetStatus`], from its token (`<prefix>/alive/node/<node>`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NodeLiveliness {
    /// Its token is present.
    Alive,
    /// Its token was present and is gone (the node stopped, died, or is cut off from the prognostics node).
    Lost,
    /// Its token was never seen since the prognostics node started.
    Absent,
}

/// One unit in the [`FleetStatus`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnitFleetStatus {
    /// How current the unit's health is.
    #[serde(flatten)]
    pub freshness: Freshness,
    /// The last check id issued to the unit (0: none yet).
    pub last_check: u64,
    /// The unit's flight cycle at its last complete check.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_cycle: Option<u64>,
    /// The time (RFC 3339 UTC) of the unit's last complete check.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_complete: Option<String>,
    /// Checks in a row, up to the last, that were incomplete or could not be started.
    pub missed_checks: u32,
}

/// Prognostics -> operator (reply of `<prefix>/status`, and published there when a unit's or a node's status
/// changes; JSON): which nodes and units are alive, stale or lost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetStatus {
    /// When the status was taken (RFC 3339 UTC).
    pub time: String,
    /// The nodes the prognostics node depends on (`plant`, `monitor`) and itself.
    pub nodes: BTreeMap<String, NodeLiveliness>,
    /// Every unit the node monitors (the fleet file's, and discovered ones), by id.
    pub units: BTreeMap<String, UnitFleetStatus>,
}

/// What the maintenance crew did to a unit ([`MaintenanceCommand::action`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MaintenanceAction {
    /// The unit was repaired in place (its faults cleared, its build unchanged): a new life starts, on the same
    /// baseline.
    Repair,
    /// The unit, or its servovalve, was replaced: a new life starts, and a new baseline is taken at the next
    /// healthy check.
    Replace,
}

impl MaintenanceAction {
    /// The public name (`repair`, `replace`).
    pub fn as_str(self) -> &'static str {
        match self {
            MaintenanceAction::Repair => "repair",
            MaintenanceAction::Replace => "replace",
        }
    }
}

/// Longest [`MaintenanceCommand::note`], in bytes.
pub const MAX_NOTE_BYTES: usize = 1000;

/// Operator -> prognostics (`<prefix>/<unit>/maintenance` query payload, JSON): record a maintenance action.
///
/// `{"action": "repair" | "replace", "note": "free text"}`, `note` optional.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaintenanceCommand {
    /// What was done: `repair` or `replace` ([`MaintenanceAction`]); checked by [`MaintenanceCommand::validate`].
    pub action: String,
    /// Free text for the record (work order, part numbers), at most [`MAX_NOTE_BYTES`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

impl MaintenanceCommand {
    /// The command for `action`.
    pub fn new(action: MaintenanceAction, note: Option<String>) -> Self {
        MaintenanceCommand { action: action.as_str().to_owned(), note }
    }

    /// Checks the action and the note's length, naming the field; returns the action.
    pub fn validate(&self) -> Result<MaintenanceAction, ProtoError> {
        let action = match self.action.as_str() {
            "repair" => MaintenanceAction::Repair,
            "replace" => MaintenanceAction::Replace,
            other => {
                return Err(ProtoError::Invalid {
                    field: "action".into(),
                    reason: format!("`{other}` is not `repair` or `replace`"),
                })
            }
        };
        validate_note(&self.note)?;
        Ok(action)
    }
}

/// Checks a command's free-text note: at most [`MAX_NOTE_BYTES`].
fn validate_note(note: &Option<String>) -> Result<(), ProtoError> {
    match note {
        Some(n) if n.len() > MAX_NOTE_BYTES => Err(ProtoError::Invalid {
            field: "note".into(),
            reason: format!("{} bytes, at most {MAX_NOTE_BYTES}", n.len()),
        }),
        _ => Ok(()),
    }
}

/// Prognostics -> operator (reply of the maintenance queryable, JSON; also its stored form): one recorded maintenance.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MaintenanceRecord {
    /// Unit id.
    pub unit: String,
    /// The life this maintenance starts (1 for the unit's first).
    pub life: u32,
    /// What was done.
    pub action: MaintenanceAction,
    /// The operator's note.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// The last check started before the maintenance: checks after it belong to the new life.
    pub after_check: u64,
    /// Wall-clock time of the record, RFC 3339 UTC.
    pub time: String,
}

/// The payload of every queryable's error reply (JSON): `{"error": "<message naming the field>"}`, and for a
/// preflight query on a unit whose check is already in flight with its queue of waiting queries full,
/// `"busy_check": <that check's id>` (ask again once its report is published).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ErrorReply {
    /// What was wrong, naming the field.
    pub error: String,
    /// The check in flight on a busy unit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub busy_check: Option<u64>,
}

impl ErrorReply {
    /// An error reply.
    pub fn new(message: impl std::fmt::Display) -> Self {
        ErrorReply { error: message.to_string(), busy_check: None }
    }

    /// The JSON payload of an error reply saying `message`.
    pub fn json(message: impl std::fmt::Display) -> Vec<u8> {
        crate::to_json(&ErrorReply::new(message))
    }
}

/// Each node -> operator (reply of `<prefix>/status/<node>`, JSON): what the node is doing and what it refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NodeStatus {
    /// `plant`, `monitor` or `prognostics`.
    pub node: String,
    /// Messages handled.
    pub handled: u64,
    /// Payloads refused, by reason (`malformed`, `unit_mismatch`, `unknown_unit`, `shape`, `duplicate`, `busy`, ...:
    /// `proto/PROTOCOL.md` lists them).
    pub rejected: BTreeMap<String, u64>,
    /// The units the node serves (simulates, or monitors).
    pub units: Vec<String>,
    /// The prognostics node's history store.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub store: Option<StoreStatus>,
}

/// The prognostics node's history store in its [`NodeStatus`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StoreStatus {
    /// False after a write failed (disk or quota full, I/O error) until one succeeds again: meanwhile the node
    /// publishes no report (it publishes only what it stored) and keeps serving the history.
    pub writable: bool,
    /// The last write error.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_error: Option<String>,
    /// Writes that failed since the node started.
    pub failed_writes: u64,
    /// Units with stored rows that could not be read at start, each with what is wrong: the node serves the rest.
    #[serde(default)]
    pub damaged: BTreeMap<String, Vec<String>>,
}

/// What changed in a unit's alert ([`AlertEvent::change`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlertChange {
    /// The unit's alert rose from `nominal`: a new alert opens (its id is this check's).
    Raised,
    /// The alert rose while open (an acknowledged or shelved alert opens again).
    Escalated,
    /// The alert fell, but not to `nominal`.
    Lowered,
    /// The alert fell to `nominal`: the alert closes.
    Cleared,
    /// The unit's health stopped being current (`stale` or `unreachable`): its alert is that of its last complete
    /// check, at `since`.
    Stale,
    /// The unit's health is current again, at the same alert level.
    Fresh,
    /// At the same level and status, a fault's estimates changed level at this check (`report.level_breaks`): a
    /// jump, which restarts the fault's trend.
    LevelBreak,
}

impl AlertChange {
    /// The public name (`raised`, `escalated`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            AlertChange::Raised => "raised",
            AlertChange::Escalated => "escalated",
            AlertChange::Lowered => "lowered",
            AlertChange::Cleared => "cleared",
            AlertChange::Stale => "stale",
            AlertChange::Fresh => "fresh",
            AlertChange::LevelBreak => "level_break",
        }
    }
}

/// Prognostics -> everyone (`<prefix>/<unit>/alert`, JSON): a change of a unit's alert level, or of whether its
/// health is current; edge-triggered (one event per change, never a repeat), committed with the report that caused
/// it before either is published.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlertEvent {
    /// Unit id.
    pub unit: String,
    /// The alert the event belongs to: the id of the check that raised it (0: none open, for a `stale` or
    /// `fresh` event of a unit at `nominal`).
    pub alert: u64,
    /// What changed, at which check (flattened: `change`, `from`, `to`, `status`, `check`, `time`).
    #[serde(flatten)]
    pub what: AlertEventSummary,
    /// The report that caused it (its faults, alerts, remaining life, `level_breaks`).
    pub report: HealthReport,
}

/// Where an alert stands ([`AlertRecord::state`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlertState {
    /// Raised, not yet acknowledged (or escalated since).
    Open,
    /// An operator acknowledged it.
    Acknowledged,
    /// An operator shelved it (known, deferred): it opens again if it escalates.
    Shelved,
    /// The unit's alert fell back to `nominal`.
    Cleared,
}

/// What an operator does to an alert ([`AlertCommand::action`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlertActionKind {
    /// Seen, and being dealt with.
    Acknowledge,
    /// Known and deferred (a planned replacement): it opens again if it escalates.
    Shelve,
}

/// One operator action on an alert, as stored (the audit trail).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct AlertAction {
    /// What was done.
    pub action: AlertActionKind,
    /// Who did it, as the operator's tool said (`--by`, or its configuration).
    pub by: String,
    /// Free text, at most [`MAX_NOTE_BYTES`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// When it was recorded, RFC 3339 UTC.
    pub time: String,
}

/// Operator -> prognostics (`<prefix>/<unit>/alerts` query payload, JSON): acknowledge or shelve one alert.
///
/// `{"alert": 41, "action": "acknowledge" | "shelve", "by": "j.doe", "note": "free text"}`, `note` optional.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlertCommand {
    /// The alert's id ([`AlertRecord::id`]).
    pub alert: u64,
    /// What to do.
    pub action: AlertActionKind,
    /// Who does it: 1 to [`MAX_OPERATOR_BYTES`] bytes.
    pub by: String,
    /// Free text, at most [`MAX_NOTE_BYTES`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// The longest operator name of an [`AlertCommand`], bytes.
pub const MAX_OPERATOR_BYTES: usize = 128;

impl AlertCommand {
    /// Checks the operator's name and the note's length, naming the field.
    pub fn validate(&self) -> Result<(), ProtoError> {
        let by = self.by.trim();
        if by.is_empty() || by.len() > MAX_OPERATOR_BYTES || by.chars().any(char::is_control) {
            return Err(ProtoError::Invalid {
                field: "by".into(),
                reason: format!("1 to {MAX_OPERATOR_BYTES} bytes of printable text needed"),
            });
        }
        validate_note(&self.note)
    }
}

/// Prognostics -> operator (reply of `<prefix>/<unit>/alerts`, JSON): one alert of a unit, from the check that
/// raised it to the one that cleared it, with what operators did about it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlertRecord {
    /// Unit id.
    pub unit: String,
    /// The alert's id: the check that raised it.
    pub id: u64,
    /// Where it stands.
    pub state: AlertState,
    /// The unit's alert level at its latest event.
    pub level: AlertLevel,
    /// The highest level it reached.
    pub highest: AlertLevel,
    /// When it was raised, RFC 3339 UTC.
    pub raised: String,
    /// The check of its latest event.
    pub last_check: u64,
    /// The check that cleared it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cleared_check: Option<u64>,
    /// The faults at `caution` or above in the latest report of the alert.
    pub faults: Vec<FaultName>,
    /// Its events, oldest first (without their reports: the history has them).
    pub events: Vec<AlertEventSummary>,
    /// Operators' actions, oldest first.
    pub actions: Vec<AlertAction>,
}

/// What an [`AlertEvent`] says changed, without its report: also each event of an [`AlertRecord`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlertEventSummary {
    /// What changed.
    pub change: AlertChange,
    /// The unit's alert level before.
    pub from: AlertLevel,
    /// The unit's alert level after.
    pub to: AlertLevel,
    /// How current the unit's health is after.
    pub status: UnitStatus,
    /// The check whose report caused it.
    pub check: u64,
    /// The report's time, RFC 3339 UTC.
    pub time: String,
}
