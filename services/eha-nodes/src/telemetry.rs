//! Preflight responses <-> telemetry batches, and the per-check assembly that tolerates reordering and loss and
//! refuses what does not fit the preflight definition.
//!
//! The receiver never takes a size from the wire: the [`Shape`] of a check (its segments, each one's sample count
//! and period) comes from the preflight definition, and a batch is placed by its `seq` and declared `batches` only
//! where both fit that shape. A batch that does not fit, repeats samples already held, carries a non-finite
//! number or disagrees with the check's flight cycle is refused with its reason, and changes nothing.

use eha_estimation::preflight::{from_segments, measured_trace, segment_count, segments, PreflightTraces};
use eha_model::{Preflight, Trace};
use eha_proto::{Conditions, Sample, TelemetryBatch, TelemetryBatchView, PROTOCOL_VERSION};

/// The samples batch `seq` of `batches` holds in a segment of `len` samples: `seq * ceil(len / batches) ..`, up
/// to that many. None if `seq` or `batches` cannot be a batch of such a segment.
pub fn batch_span(len: usize, batches: u32, seq: u32) -> Option<std::ops::Range<usize>> {
    let (b, s) = (batches as usize, seq as usize);
    if b == 0 || b > len.max(1) || s >= b {
        return None;
    }
    let per = len.div_ceil(b);
    let lo = s.checked_mul(per)?;
    (lo < len || (len == 0 && s == 0)).then(|| lo..(lo + per).min(len))
}

/// Splits a check's responses, run at the measured `conditions`, into batches of at most `batch` samples, as evenly
/// as [`batch_span`] places them.
pub fn to_batches(
    unit: &str,
    check: u64,
    (cycle, conditions): (u64, Conditions),
    traces: &PreflightTraces,
    batch: usize,
) -> Vec<TelemetryBatch> {
    let segs = segments(traces);
    let n_seg = segs.len() as u16;
    let mut out = Vec::new();
    for (si, tr) in segs.iter().enumerate() {
        let dt = if tr.len() > 1 { tr.t[1] - tr.t[0] } else { 0.0 };
        let n_batches = tr.len().div_ceil(batch.max(1)).max(1) as u32;
        for b in 0..n_batches {
            let span = batch_span(tr.len(), n_batches, b).unwrap_or(0..0);
            out.push(TelemetryBatch {
                version: PROTOCOL_VERSION,
                unit: unit.to_owned(),
                check,
                cycle,
                conditions,
                segment: si as u16,
                segments: n_seg,
                seq: b,
                batches: n_batches,
                t0: tr.t.get(span.start).copied().unwrap_or(0.0),
                dt,
                samples: span
                    .map(|i| Sample {
                        com: tr.com[i] as f32,
                        cor: tr.cor[i] as f32,
                        xs: tr.xs[i] as f32,
                        xj: tr.xj[i] as f32,
                    })
                    .collect(),
            });
        }
    }
    out
}

/// One segment's shape: how many samples, at what period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentShape {
    /// Samples in the segment.
    pub samples: usize,
    /// Sample period, s.
    pub dt: f64,
}

/// The shape of a check's telemetry, from the preflight definition (the monitoring model's responses to it, which
/// the actuator's have sample for sample).
#[derive(Debug, Clone, PartialEq)]
pub struct Shape {
    segments: Vec<SegmentShape>,
}

/// Relative tolerance on a batch's sample period against the definition's (the two models record at the same
/// output rate; their periods differ by rounding only).
const PERIOD_TOLERANCE: f64 = 1e-6;

/// Largest |t0| a batch may carry, s: far beyond any preflight, short of where f64 loses the sample period.
const MAX_T0_S: f64 = 1e6;

impl Shape {
    /// The shape of `expected`, the monitoring model's responses to the preflight definition.
    pub fn of(expected: &PreflightTraces) -> Shape {
        Shape {
            segments: segments(expected)
                .into_iter()
                .map(|t| SegmentShape { samples: t.len(), dt: if t.len() > 1 { t.t[1] - t.t[0] } else { 0.0 } })
                .collect(),
        }
    }

    /// A shape of the given segments (for tools and fuzzing; the nodes take [`Shape::of`] the definition).
    pub fn new(segments: Vec<SegmentShape>) -> Shape {
        Shape { segments }
    }

    /// The segments.
    pub fn segments(&self) -> &[SegmentShape] {
        &self.segments
    }

    /// Samples of a whole check (one side).
    pub fn samples(&self) -> usize {
        self.segments.iter().map(|s| s.samples).sum()
    }
}

/// Why a batch was refused: a reason (a metric label: `shape`, `period`, `time`, `sample`, `duplicate`, `cycle`,
/// `conditions`)
/// and what was wrong, naming the field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Refusal {
    /// The reason's label.
    pub reason: &'static str,
    /// What was wrong.
    pub detail: String,
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({})", self.detail, self.reason)
    }
}

fn refuse(reason: &'static str, detail: String) -> Result<(), Refusal> {
    Err(Refusal { reason, detail })
}

/// One segment being assembled: buffers of the definition's size, allocated at its first accepted batch.
#[derive(Debug, Default)]
struct Segment {
    t: Vec<f64>,
    samples: Vec<Sample>,
    held: Vec<bool>,
    count: usize,
}

/// One side (plant or monitor) of one check, being assembled from its batches in any order.
#[derive(Debug, Default)]
pub struct Side {
    segments: Vec<Segment>,
    cycle: Option<u64>,
    conditions: Option<Conditions>,
    refused: u64,
    last_refusal: Option<Refusal>,
}

impl Side {
    /// Stores a batch that fits `shape`; refuses (and keeps nothing of) one that does not fit it, overlaps samples
    /// already held, carries a non-finite value, or has another flight cycle than the batches already held.
    pub fn insert(&mut self, shape: &Shape, b: &TelemetryBatchView<'_>) -> Result<(), Refusal> {
        let r = self.check(shape, b);
        if let Err(e) = &r {
            self.refused += 1;
            self.last_refusal = Some(e.clone());
            return r;
        }
        if self.segments.is_empty() {
            self.segments = shape.segments.iter().map(|_| Segment::default()).collect();
        }
        let len = shape.segments[b.segment as usize].samples;
        let span = batch_span(len, b.batches, b.seq).unwrap_or(0..0);
        let seg = &mut self.segments[b.segment as usize];
        if seg.held.is_empty() {
            seg.t = vec![0.0; len];
            seg.samples = vec![Sample { com: 0.0, cor: 0.0, xs: 0.0, xj: 0.0 }; len];
            seg.held = vec![false; len];
        }
        for (j, (i, s)) in span.zip(b.samples.iter()).enumerate() {
            seg.t[i] = b.t0 + j as f64 * b.dt;
            seg.samples[i] = s;
            seg.held[i] = true;
            seg.count += 1;
        }
        self.cycle = Some(b.cycle);
        self.conditions = Some(b.conditions);
        Ok(())
    }

    fn check(&self, shape: &Shape, b: &TelemetryBatchView<'_>) -> Result<(), Refusal> {
        let n = shape.segments.len();
        if b.segments as usize != n {
            return refuse("shape", format!("`segments` = {}, the preflight has {n}", b.segments));
        }
        let Some(seg) = shape.segments.get(b.segment as usize) else {
            return refuse("shape", format!("`segment` = {} of {n}", b.segment));
        };
        let Some(span) = batch_span(seg.samples, b.batches, b.seq) else {
            return refuse(
                "shape",
                format!("`seq` = {} of `batches` = {} in a segment of {} samples", b.seq, b.batches, seg.samples),
            );
        };
        if b.samples.len() != span.len() {
            return refuse(
                "shape",
                format!("`samples`: {} where batch {} of {} holds {}", b.samples.len(), b.seq, b.batches, span.len()),
            );
        }
        if !(b.dt.is_finite() && (b.dt - seg.dt).abs() <= PERIOD_TOLERANCE * seg.dt.abs()) {
            return refuse("period", format!("`dt` = {} s, the preflight samples every {} s", b.dt, seg.dt));
        }
        if !(b.t0.is_finite() && b.t0.abs() <= MAX_T0_S) {
            return refuse("time", format!("`t0` = {} s", b.t0));
        }
        if let Some(i) = b.samples.iter().position(|s| !s.is_finite()) {
            return refuse("sample", format!("`samples[{i}]` is not finite"));
        }
        if let Some(c) = self.cycle.filter(|c| *c != b.cycle) {
            return refuse("cycle", format!("`cycle` = {}, the check's batches say {c}", b.cycle));
        }
        if let Some(c) = self.conditions.filter(|c| *c != b.conditions) {
            return refuse("conditions", format!("`conditions` = {:?}, the check's batches say {c:?}", b.conditions));
        }
        if let Some(held) = self.segments.get(b.segment as usize).filter(|s| !s.held.is_empty()) {
            if held.held[span.clone()].iter().any(|h| *h) {
                return refuse(
                    "duplicate",
                    format!("batch {} of segment {} repeats samples already held", b.seq, b.segment),
                );
            }
        }
        Ok(())
    }

    /// Records a refusal decided by the caller (for example an implausible flight cycle), for [`Side::missing`].
    pub fn note_refusal(&mut self, reason: &'static str, detail: String) {
        self.refused += 1;
        self.last_refusal = Some(Refusal { reason, detail });
    }

    /// The check's flight cycle (from its accepted batches).
    pub fn cycle(&self) -> Option<u64> {
        self.cycle
    }

    /// The check's measured conditions (from its accepted batches).
    pub fn conditions(&self) -> Option<Conditions> {
        self.conditions
    }

    /// True when every sample of every segment of `shape` is held.
    pub fn complete(&self, shape: &Shape) -> bool {
        self.segments.len() == shape.segments.len()
            && self.segments.iter().zip(&shape.segments).all(|(s, sh)| s.count == sh.samples)
    }

    /// `complete`, or what is missing ([`Side::missing`]).
    pub fn describe(&self, shape: &Shape) -> String {
        if self.complete(shape) {
            "complete".into()
        } else {
            self.missing(shape)
        }
    }

    /// What is missing, for the incomplete report, with the last refusal if any.
    pub fn missing(&self, shape: &Shape) -> String {
        let mut parts = Vec::new();
        if self.segments.is_empty() {
            parts.push("no telemetry".to_owned());
        } else {
            for (i, (s, sh)) in self.segments.iter().zip(&shape.segments).enumerate() {
                if s.count < sh.samples {
                    parts.push(format!("segment {i}: {} of {} samples", s.count, sh.samples));
                }
            }
        }
        if let Some(r) = &self.last_refusal {
            parts.push(format!("{} batches refused, the last: {r}", self.refused));
        }
        parts.join(", ")
    }

    /// Rebuilds the responses of a complete side, with the preflight definition giving sine frequencies and ramp
    /// slopes. `None` if incomplete.
    pub fn traces(&self, shape: &Shape, p: &Preflight) -> Option<PreflightTraces> {
        if !self.complete(shape) || self.segments.len() != segment_count(p) {
            return None;
        }
        let tr: Vec<Trace> = self
            .segments
            .iter()
            .map(|s| {
                let col = |f: fn(&Sample) -> f32| s.samples.iter().map(|x| f(x) as f64).collect();
                measured_trace(s.t.clone(), col(|x| x.com), col(|x| x.cor), col(|x| x.xs), col(|x| x.xj))
            })
            .collect();
        from_segments(p, tr)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use eha_proto::SampleBytes;

    fn shape() -> Shape {
        Shape { segments: vec![SegmentShape { samples: 10, dt: 5e-4 }, SegmentShape { samples: 7, dt: 5e-4 }] }
    }

    /// A genuine batch `seq` of `batches` of segment `segment`, as wire bytes (the samples' view borrows them).
    fn batch(segment: u16, batches: u32, seq: u32, cycle: u64) -> Vec<u8> {
        let len = shape().segments[segment as usize].samples;
        let span = batch_span(len, batches, seq).unwrap();
        eha_proto::encode(&TelemetryBatch {
            version: PROTOCOL_VERSION,
            unit: "u1".into(),
            check: 1,
            cycle,
            conditions: eha_proto::Conditions { oil_temperature_c: 40.0, supply_ratio: 1.0 },
            segment,
            segments: 2,
            seq,
            batches,
            t0: span.start as f64 * 5e-4,
            dt: 5e-4,
            samples: span.map(|i| Sample { com: i as f32, cor: 0.0, xs: 0.0, xj: 0.0 }).collect(),
        })
    }

    fn view(bytes: &[u8]) -> TelemetryBatchView<'_> {
        eha_proto::decode(bytes).unwrap()
    }

    #[test]
    fn batch_spans_tile_a_segment_for_every_batch_count() {
        for len in 1..40usize {
            for batches in 1..=len as u32 {
                let mut covered = 0;
                for seq in 0..batches {
                    if let Some(s) = batch_span(len, batches, seq) {
                        assert_eq!(s.start, covered, "len {len} batches {batches} seq {seq}");
                        covered = s.end;
                    }
                }
                assert_eq!(covered, len, "len {len} batches {batches}");
            }
            assert!(batch_span(len, len as u32 + 1, 0).is_none());
            assert!(batch_span(len, 0, 0).is_none());
            assert!(batch_span(len, u32::MAX, u32::MAX - 1).is_none());
        }
    }

    #[test]
    fn genuine_batches_in_any_order_and_any_split_complete_the_side() {
        let sh = shape();
        let mut side = Side::default();
        let mut all = Vec::new();
        for seq in (0..3).rev() {
            all.push(batch(0, 3, seq, 4));
        }
        // The second segment in two batches.
        all.push(batch(1, 2, 1, 4));
        all.push(batch(1, 2, 0, 4));
        for b in &all {
            side.insert(&sh, &view(b)).unwrap();
        }
        assert!(side.complete(&sh));
        assert_eq!(side.cycle(), Some(4));
        assert_eq!(side.segments[0].samples[9].com, 9.0);
        assert_eq!(side.segments[1].t[6], 6.0 * 5e-4);
        // A batch of another split that overlaps held samples: refused, nothing changed.
        let e = side.insert(&sh, &view(&batch(1, 7, 3, 4))).unwrap_err();
        assert_eq!(e.reason, "duplicate");
    }

    #[test]
    fn batches_that_do_not_fit_the_definition_are_refused_and_change_nothing() {
        let sh = shape();
        let mut side = Side::default();
        let mut bad = Vec::new();
        let mut m = |f: &dyn Fn(&mut TelemetryBatch)| {
            let mut b: TelemetryBatch = eha_proto::decode(&batch(0, 2, 0, 4)).unwrap();
            f(&mut b);
            bad.push(eha_proto::encode(&b));
        };
        m(&|b| b.segments = 3);
        m(&|b| b.segment = 2);
        m(&|b| b.batches = u32::MAX);
        m(&|b| b.seq = 2);
        m(&|b| b.samples.truncate(4));
        m(&|b| b.dt = 1e-3);
        m(&|b| b.dt = f64::NAN);
        m(&|b| b.t0 = f64::INFINITY);
        m(&|b| b.samples[2].xs = f32::NAN);
        let reasons: Vec<&str> = bad.iter().map(|b| side.insert(&sh, &view(b)).unwrap_err().reason).collect();
        assert_eq!(reasons, ["shape", "shape", "shape", "shape", "shape", "period", "period", "time", "sample"]);
        assert!(side.segments.is_empty(), "nothing allocated by refused batches");
        assert!(side.missing(&sh).contains("9 batches refused"), "{}", side.missing(&sh));
        // A genuine batch, then the same one again and one of another cycle: both refused.
        side.insert(&sh, &view(&batch(0, 2, 0, 4))).unwrap();
        assert_eq!(side.insert(&sh, &view(&batch(0, 2, 0, 4))).unwrap_err().reason, "duplicate");
        assert_eq!(side.insert(&sh, &view(&batch(0, 2, 1, 5))).unwrap_err().reason, "cycle");
        assert_eq!(side.cycle(), Some(4));
        // One at other conditions than the check's batches: refused.
        let mut other: TelemetryBatch = eha_proto::decode(&batch(0, 2, 1, 4)).unwrap();
        other.conditions.oil_temperature_c = -30.0;
        let other = eha_proto::encode(&other);
        assert_eq!(side.insert(&sh, &view(&other)).unwrap_err().reason, "conditions");
        assert_eq!(side.conditions().map(|c| c.oil_temperature_c), Some(40.0));
        assert!(!side.complete(&sh));
        assert!(side.missing(&sh).contains("segment 0: 5 of 10 samples"), "{}", side.missing(&sh));
    }

    #[test]
    fn a_sample_view_reads_what_the_sender_wrote() {
        let b: TelemetryBatch = eha_proto::decode(&batch(1, 1, 0, 0)).unwrap();
        let bytes = eha_proto::encode(&b);
        let v: TelemetryBatchView<'_> = eha_proto::decode(&bytes).unwrap();
        assert_eq!(v.samples.iter().collect::<Vec<_>>(), b.samples);
        assert!(SampleBytes::new(&[0u8; 17]).is_none());
    }

    #[test]
    fn a_complete_side_rebuilds_the_responses_the_wire_carried() {
        let p = Preflight::default();
        let sent = eha_estimation::preflight::run_monitor(&eha_model::Params::nominal(), &p).unwrap();
        let shape = Shape::of(&sent);
        let bytes: Vec<Vec<u8>> = to_batches("u1", 1, (3, crate::wire::reference_conditions()), &sent, 700)
            .iter()
            .map(eha_proto::encode)
            .collect();
        let mut side = Side::default();
        for b in bytes.iter().rev() {
            side.insert(&shape, &view(b)).unwrap();
        }
        let got = side.traces(&shape, &p).unwrap();
        for (i, (g, s)) in segments(&got).into_iter().zip(segments(&sent)).enumerate() {
            assert_eq!(g.len(), s.len(), "segment {i}");
            let wire = |v: &[f64]| v.iter().map(|x| *x as f32 as f64).collect::<Vec<_>>();
            assert!(g.com == wire(&s.com) && g.cor == wire(&s.cor) && g.xj == wire(&s.xj), "segment {i}: the f32s");
            assert!(g.xs_true == g.xs && g.xf.iter().chain(&g.p12).all(|v| *v == 0.0), "segment {i}: measured only");
        }
        let tags = |t: &PreflightTraces| (t.ol_sines.iter().map(|(f, _)| *f).collect::<Vec<_>>(), t.ramps.len());
        assert_eq!(tags(&got), tags(&sent));
        assert_eq!(
            got.ramps.iter().map(|(r, _)| *r).collect::<Vec<_>>(),
            sent.ramps.iter().map(|(r, _)| *r).collect::<Vec<_>>()
        );
        let fewer = Preflight { ramps: Vec::new(), ..p.clone() };
        assert!(side.traces(&shape, &fewer).is_none(), "the segments of another definition");
    }

    /// A mutation of a genuine batch an attacker could send.
    fn mutate(b: &mut TelemetryBatch, kind: u8, v: u64) {
        match kind % 11 {
            0 => b.segments = v as u16,
            1 => b.segment = v as u16 % 3,
            2 => b.batches = v as u32 % 12,
            3 => b.seq = v as u32 % 4,
            4 => b.samples.truncate(v as usize % b.samples.len().max(1)),
            5 => b.dt = f64::from_bits(v),
            6 => b.t0 = f64::from_bits(v),
            7 => b.cycle = v % 6,
            8 => {
                if let Some(s) = b.samples.first_mut() {
                    s.xs = f32::from_bits(v as u32);
                }
            }
            9 => b.samples.iter_mut().for_each(|s| s.com = v as f32),
            _ => b.samples.push(Sample { com: 0.0, cor: 0.0, xs: 0.0, xj: 0.0 }),
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::test_runner::Config {
            cases: 512,
            failure_persistence: None,
            rng_algorithm: proptest::test_runner::RngAlgorithm::ChaCha,
            ..Default::default()
        })]

        /// Any interleaving of attacker batches with the genuine ones never panics, allocates only the definition's
        /// sizes, and leaves the genuine samples complete and unchanged unless an attacker batch that fits the
        /// definition came first.
        #[test]
        fn hostile_interleavings_never_panic_nor_change_the_genuine_samples(
            attacks in proptest::collection::vec((0usize..5, proptest::prelude::any::<u8>(), proptest::prelude::any::<u64>()), 0..24),
            order in proptest::collection::vec(proptest::prelude::any::<u16>(), 5),
        ) {
            let sh = shape();
            let genuine: Vec<Vec<u8>> =
                vec![batch(0, 3, 0, 4), batch(0, 3, 1, 4), batch(0, 3, 2, 4), batch(1, 2, 0, 4), batch(1, 2, 1, 4)];
            let mut stream: Vec<(u16, Vec<u8>, bool)> = Vec::new();
            for (g, o) in genuine.iter().zip(&order) {
                stream.push((*o, g.clone(), false));
            }
            for (i, (which, kind, v)) in attacks.iter().enumerate() {
                let mut b: TelemetryBatch = eha_proto::decode(&genuine[*which]).unwrap();
                mutate(&mut b, *kind, *v);
                let bytes = eha_proto::encode(&b);
                // Whether the node could tell it from a genuine batch: it fits the definition, is not one of the
                // genuine batches, and names the check's cycle.
                let fits = !genuine.contains(&bytes)
                    && b.cycle == 4
                    && Side::default().check(&sh, &eha_proto::decode(&bytes).unwrap()).is_ok();
                stream.push(((i as u16).wrapping_mul(7919), bytes, fits));
            }
            stream.sort_by_key(|(o, _, _)| *o);
            let mut side = Side::default();
            let mut fitting_attack_accepted = false;
            for (_, bytes, fits) in &stream {
                // Some mutations do not even decode (a sample count that is no whole number of samples is
                // impossible here, but a NaN dt is fine); what decodes is offered to the side.
                let Ok(view) = eha_proto::decode::<TelemetryBatchView<'_>>(bytes) else { continue };
                let accepted = side.insert(&sh, &view).is_ok();
                fitting_attack_accepted |= accepted && *fits;
            }
            for (seg, def) in side.segments.iter().zip(sh.segments()) {
                proptest::prop_assert!(
                    seg.held.is_empty() || seg.held.len() == def.samples,
                    "buffers of the definition's size only"
                );
            }
            let cycle_attack = side.cycle() != Some(4);
            if !fitting_attack_accepted && !cycle_attack {
                proptest::prop_assert!(side.complete(&sh));
                for (seg, len) in side.segments.iter().zip([10usize, 7]) {
                    for i in 0..len {
                        proptest::prop_assert_eq!(seg.samples[i].com, i as f32);
                    }
                }
            }
        }
    }
}
