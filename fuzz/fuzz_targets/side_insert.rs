//! Telemetry assembly under any sequence of batches: `Side::insert` (what the prognostics node does with every
//! batch it receives) never panics, and a side offered every genuine batch of a check, among any number of
//! foreign ones it refused, is complete.
#![no_main]

use libfuzzer_sys::arbitrary::{self, Arbitrary};
use eha_nodes::telemetry::{batch_span, SegmentShape, Shape, Side};
use eha_proto::{decode, encode, Sample, TelemetryBatch, TelemetryBatchView, PROTOCOL_VERSION};
use libfuzzer_sys::fuzz_target;

/// Two segments of 10 and 7 samples every 0.5 ms, sent in 3 and 2 batches.
const SEGMENTS: [(usize, u32); 2] = [(10, 3), (7, 2)];
const DT: f64 = 5e-4;
const CYCLE: u64 = 4;

#[derive(Debug, Arbitrary)]
enum Op {
    /// One of the five genuine batches (index modulo 5).
    Genuine(u8),
    /// A genuine batch with one field changed to a value from the input.
    Mutated { which: u8, field: u8, value: u64 },
    /// Bytes as they come.
    Raw(Vec<u8>),
}

fn genuine() -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for (segment, (len, batches)) in SEGMENTS.iter().enumerate() {
        for seq in 0..*batches {
            let span = batch_span(*len, *batches, seq).expect("a genuine span");
            out.push(encode(&TelemetryBatch {
                version: PROTOCOL_VERSION,
                unit: "u1".into(),
                check: 1,
                cycle: CYCLE,
                conditions: eha_proto::Conditions { oil_temperature_c: 40.0, supply_ratio: 1.0 },
                segment: segment as u16,
                segments: SEGMENTS.len() as u16,
                seq,
                batches: *batches,
                t0: span.start as f64 * DT,
                dt: DT,
                samples: span.map(|i| Sample { com: i as f32, cor: 0.0, xs: 0.0, xj: 0.0 }).collect(),
            }));
        }
    }
    out
}

fn mutate(b: &mut TelemetryBatch, field: u8, v: u64) {
    match field % 9 {
        0 => b.segment = v as u16,
        1 => b.segments = v as u16,
        2 => b.seq = v as u32,
        3 => b.batches = v as u32,
        4 => b.t0 = f64::from_bits(v),
        5 => b.dt = f64::from_bits(v),
        6 => b.cycle = v,
        7 => b.samples.truncate(v as usize % (b.samples.len() + 1)),
        _ => {
            if let Some(s) = b.samples.first_mut() {
                s.xs = f32::from_bits(v as u32);
            }
        }
    }
}

fuzz_target!(|ops: Vec<Op>| {
    let shape = Shape::new(SEGMENTS.iter().map(|(samples, _)| SegmentShape { samples: *samples, dt: DT }).collect());
    let genuine = genuine();
    let mut side = Side::default();
    let mut offered = [false; 5];
    let mut foreign_accepted = false;
    for op in ops {
        let (bytes, index) = match op {
            Op::Genuine(i) => (genuine[i as usize % 5].clone(), Some(i as usize % 5)),
            Op::Mutated { which, field, value } => {
                let mut b: TelemetryBatch = decode(&genuine[which as usize % 5]).expect("a genuine batch decodes");
                mutate(&mut b, field, value);
                let bytes = encode(&b);
                let index = genuine.iter().position(|g| *g == bytes);
                (bytes, index)
            }
            Op::Raw(bytes) => {
                let index = genuine.iter().position(|g| *g == bytes);
                (bytes, index)
            }
        };
        let Ok(view) = decode::<TelemetryBatchView<'_>>(&bytes) else { continue };
        let accepted = side.insert(&shape, &view).is_ok();
        match index {
            Some(i) => offered[i] = true,
            None => foreign_accepted |= accepted,
        }
        let _ = side.missing(&shape);
    }
    if offered.iter().all(|o| *o) && !foreign_accepted {
        assert!(side.complete(&shape), "every genuine batch offered, no foreign one taken: {}", side.missing(&shape));
        assert_eq!(side.cycle(), Some(CYCLE));
    }
});
