//! Preflight responses <-> telemetry batches, and the per-check assembly that tolerates reordering and loss.

use eha_estimation::preflight::{PreflightTraces, Ramp};
use eha_model::{Excitation, Preflight, Trace};
use eha_proto::{Sample, TelemetryBatch, PROTOCOL_VERSION};

/// The segments of a preflight in wire order: step, open-loop step, open-loop sines, ramps.
pub fn segments(t: &PreflightTraces) -> Vec<&Trace> {
    let mut v = vec![&t.step, &t.ol_step];
    v.extend(t.ol_sines.iter().map(|(_, tr)| tr));
    v.extend(t.ramps.iter().map(|(_, tr)| tr));
    v
}

/// Number of segments of a preflight definition.
pub fn segment_count(p: &Preflight) -> usize {
    2 + p.ol_sines.len() + p.ramps.len()
}

/// Splits a check's responses into batches of at most `batch` samples.
pub fn to_batches(unit: &str, check: u64, cycle: u64, traces: &PreflightTraces, batch: usize) -> Vec<TelemetryBatch> {
    let segs = segments(traces);
    let n_seg = segs.len() as u16;
    let mut out = Vec::new();
    for (si, tr) in segs.iter().enumerate() {
        let dt = if tr.len() > 1 { tr.t[1] - tr.t[0] } else { 0.0 };
        let n_batches = tr.len().div_ceil(batch).max(1) as u32;
        for b in 0..n_batches as usize {
            let lo = b * batch;
            let hi = ((b + 1) * batch).min(tr.len());
            out.push(TelemetryBatch {
                version: PROTOCOL_VERSION,
                unit: unit.to_owned(),
                check,
                cycle,
                segment: si as u16,
                segments: n_seg,
                seq: b as u32,
                batches: n_batches,
                t0: tr.t.get(lo).copied().unwrap_or(0.0),
                dt,
                samples: (lo..hi)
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

/// One side (plant or monitor) of one check, being assembled from its batches in any order.
#[derive(Debug, Default)]
pub struct Side {
    segments: Vec<Vec<Option<TelemetryBatch>>>,
    /// The unit's flight cycle (from the batches).
    pub cycle: u64,
}

impl Side {
    /// Stores a batch; rejects batches inconsistent with the ones already held (returns false).
    pub fn insert(&mut self, b: TelemetryBatch) -> bool {
        if self.segments.is_empty() {
            self.segments = (0..b.segments).map(|_| Vec::new()).collect();
        }
        if b.segments as usize != self.segments.len() || b.segment >= b.segments || b.seq >= b.batches {
            return false;
        }
        let seg = &mut self.segments[b.segment as usize];
        if seg.is_empty() {
            seg.resize_with(b.batches as usize, || None);
        }
        if seg.len() != b.batches as usize {
            return false;
        }
        self.cycle = b.cycle;
        let i = b.seq as usize;
        seg[i] = Some(b);
        true
    }

    /// True when every batch of every segment is held.
    pub fn complete(&self) -> bool {
        !self.segments.is_empty() && self.segments.iter().all(|s| !s.is_empty() && s.iter().all(Option::is_some))
    }

    /// What is missing, for the incomplete report.
    pub fn missing(&self) -> String {
        if self.segments.is_empty() {
            return "no telemetry".into();
        }
        let mut parts = Vec::new();
        for (i, s) in self.segments.iter().enumerate() {
            let have = s.iter().filter(|b| b.is_some()).count();
            if s.is_empty() || have < s.len() {
                parts.push(format!("segment {i}: {have} of {} batches", s.len().max(1)));
            }
        }
        parts.join(", ")
    }

    /// Rebuilds the responses of a complete side, with the preflight definition giving sine frequencies and ramp
    /// slopes. `None` if incomplete or not of that preflight's shape.
    pub fn traces(&self, p: &Preflight) -> Option<PreflightTraces> {
        if !self.complete() || self.segments.len() != segment_count(p) {
            return None;
        }
        let tr: Vec<Trace> = self
            .segments
            .iter()
            .map(|s| {
                let mut t = Trace::default();
                for b in s.iter().flatten() {
                    for (j, smp) in b.samples.iter().enumerate() {
                        t.t.push(b.t0 + j as f64 * b.dt);
                        t.com.push(smp.com as f64);
                        t.cor.push(smp.cor as f64);
                        t.xs.push(smp.xs as f64);
                        t.xj.push(smp.xj as f64);
                        t.xs_true.push(smp.xs as f64);
                        t.xj_true.push(smp.xj as f64);
                        t.xf.push(0.0);
                        t.p12.push(0.0);
                    }
                }
                t
            })
            .collect();
        let mut it = tr.into_iter();
        let step = it.next()?;
        let ol_step = it.next()?;
        let ol_sines = p
            .ol_sines
            .iter()
            .map(|s| match s.excitation {
                Excitation::OlSine { frequency, .. } => it.next().map(|t| (frequency, t)),
                _ => None,
            })
            .collect::<Option<Vec<_>>>()?;
        let ramps = p
            .ramps
            .iter()
            .map(|s| match s.excitation {
                Excitation::Ramp { .. } => it.next().map(|t| (Ramp::of(s), t)),
                _ => None,
            })
            .collect::<Option<Vec<_>>>()?;
        Some(PreflightTraces { step, ol_step, ol_sines, ramps })
    }
}
