//! `precursors::compute` on a genuine preflight perturbed by the input: it never panics, and gives finite values or
//! an error. The genuine pair (the nominal unit and the monitoring model) is simulated once per process; the input
//! is a list of edits (`arbitrary`), each applied to the actual side, the monitor side or both, so that the records
//! keep the shape of the preflight definition unless an edit breaks it.
#![no_main]

use eha_estimation::precursors;
use eha_estimation::preflight::{self, PreflightTraces, Ramp};
use eha_model::{FaultLevels, Params, Preflight, Trace};
use libfuzzer_sys::arbitrary::{self, Arbitrary};
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

fn genuine() -> &'static (PreflightTraces, PreflightTraces) {
    static PAIR: OnceLock<(PreflightTraces, PreflightTraces)> = OnceLock::new();
    PAIR.get_or_init(|| {
        let pf = Preflight::default();
        let expected = preflight::run_monitor(&Params::nominal(), &pf).expect("monitor preflight");
        let actual = preflight::run_unit(&Params::nominal(), &FaultLevels::NONE, 1, &pf).expect("unit preflight");
        (actual, expected)
    })
}

#[derive(Debug, Arbitrary)]
enum Side {
    Actual,
    Monitor,
    Both,
}

/// A value: one of the awkward ones, or any bit pattern.
#[derive(Debug, Arbitrary)]
enum Value {
    Nan,
    Inf,
    NegInf,
    Max,
    NegMax,
    Tiny,
    Zero,
    Any(f64),
}

impl Value {
    fn get(&self) -> f64 {
        match self {
            Value::Nan => f64::NAN,
            Value::Inf => f64::INFINITY,
            Value::NegInf => f64::NEG_INFINITY,
            Value::Max => f64::MAX,
            Value::NegMax => -f64::MAX,
            Value::Tiny => f64::MIN_POSITIVE,
            Value::Zero => 0.0,
            Value::Any(v) => *v,
        }
    }
}

/// One perturbation; `seg` picks a record (step, open-loop step, sines, ramps), `col` a column (t, com, xs, xj).
#[derive(Debug, Arbitrary)]
enum Edit {
    Scale {
        seg: u8,
        col: u8,
        factor: Value,
    },
    Offset {
        seg: u8,
        col: u8,
        offset: Value,
    },
    ZeroColumn {
        seg: u8,
        col: u8,
    },
    Inject {
        seg: u8,
        col: u8,
        pos: u16,
        value: Value,
    },
    /// Cut or extend to `len` samples (time going on at the last step, values repeating), one column or all.
    Resize {
        seg: u8,
        col: Option<u8>,
        len: u16,
    },
    SwapTime {
        seg: u8,
        i: u16,
        j: u16,
    },
    RepeatTime {
        seg: u8,
        i: u16,
    },
    TimeScale {
        seg: u8,
        factor: Value,
    },
    Reverse {
        seg: u8,
    },
    DropSine(u8),
    DuplicateSine(u8),
    SineFrequency(u8, Value),
    DropRamp(u8),
    DuplicateRamp(u8),
    RampSlope(u8, Value),
    RampLoad(u8, Value),
    RampSupply(u8, Value),
}

fn with(p: &mut PreflightTraces, seg: u8, f: impl FnOnce(&mut Trace)) {
    let mut s: Vec<&mut Trace> = vec![&mut p.step, &mut p.ol_step];
    s.extend(p.ol_sines.iter_mut().map(|(_, t)| t));
    s.extend(p.ramps.iter_mut().map(|(_, t)| t));
    let i = seg as usize % s.len();
    f(s.swap_remove(i));
}

fn column(t: &mut Trace, col: u8) -> &mut Vec<f64> {
    match col % 4 {
        0 => &mut t.t,
        1 => &mut t.com,
        2 => &mut t.xs,
        _ => &mut t.xj,
    }
}

fn resize(v: &mut Vec<f64>, len: usize, is_time: bool) {
    if len <= v.len() {
        v.truncate(len);
        return;
    }
    let (last, step) = match v.as_slice() {
        [.., a, b] if is_time => (*b, b - a),
        [.., b] => (*b, 0.0),
        [] => (0.0, 0.0),
    };
    let extra = len - v.len();
    v.extend((1..=extra).map(|k| last + k as f64 * step));
}

fn ramp(p: &mut PreflightTraces, i: u8, f: impl FnOnce(&mut Ramp)) {
    if !p.ramps.is_empty() {
        let n = p.ramps.len();
        f(&mut p.ramps[i as usize % n].0);
    }
}

fn apply(p: &mut PreflightTraces, e: &Edit) {
    match e {
        Edit::Scale { seg, col, factor } => {
            with(p, *seg, |t| column(t, *col).iter_mut().for_each(|v| *v *= factor.get()))
        }
        Edit::Offset { seg, col, offset } => {
            with(p, *seg, |t| column(t, *col).iter_mut().for_each(|v| *v += offset.get()))
        }
        Edit::ZeroColumn { seg, col } => with(p, *seg, |t| column(t, *col).iter_mut().for_each(|v| *v = 0.0)),
        Edit::Inject { seg, col, pos, value } => with(p, *seg, |t| {
            let c = column(t, *col);
            if !c.is_empty() {
                let n = c.len();
                c[*pos as usize % n] = value.get();
            }
        }),
        Edit::Resize { seg, col, len } => with(p, *seg, |t| match col {
            Some(c) => resize(column(t, *c), *len as usize, c % 4 == 0),
            None => (0..4).for_each(|c| resize(column(t, c), *len as usize, c == 0)),
        }),
        Edit::SwapTime { seg, i, j } => with(p, *seg, |t| {
            if !t.t.is_empty() {
                let n = t.t.len();
                t.t.swap(*i as usize % n, *j as usize % n);
            }
        }),
        Edit::RepeatTime { seg, i } => with(p, *seg, |t| {
            if t.t.len() > 1 {
                let i = 1 + *i as usize % (t.t.len() - 1);
                t.t[i] = t.t[i - 1];
            }
        }),
        Edit::TimeScale { seg, factor } => with(p, *seg, |t| t.t.iter_mut().for_each(|v| *v *= factor.get())),
        Edit::Reverse { seg } => with(p, *seg, |t| (1..4).for_each(|c| column(t, c).reverse())),
        Edit::DropSine(i) => {
            if !p.ol_sines.is_empty() {
                let n = p.ol_sines.len();
                p.ol_sines.remove(*i as usize % n);
            }
        }
        Edit::DuplicateSine(i) => {
            if !p.ol_sines.is_empty() {
                let n = p.ol_sines.len();
                p.ol_sines.push(p.ol_sines[*i as usize % n].clone());
            }
        }
        Edit::SineFrequency(i, f) => {
            if !p.ol_sines.is_empty() {
                let n = p.ol_sines.len();
                p.ol_sines[*i as usize % n].0 = f.get();
            }
        }
        Edit::DropRamp(i) => {
            if !p.ramps.is_empty() {
                let n = p.ramps.len();
                p.ramps.remove(*i as usize % n);
            }
        }
        Edit::DuplicateRamp(i) => {
            if !p.ramps.is_empty() {
                let n = p.ramps.len();
                p.ramps.push(p.ramps[*i as usize % n].clone());
            }
        }
        Edit::RampSlope(i, v) => ramp(p, *i, |r| r.slope = v.get()),
        Edit::RampLoad(i, v) => ramp(p, *i, |r| r.load = v.get()),
        Edit::RampSupply(i, v) => ramp(p, *i, |r| r.supply = v.get()),
    }
}

fuzz_target!(|edits: Vec<(Side, Edit)>| {
    let (actual, expected) = genuine();
    let (mut a, mut m) = (actual.clone(), expected.clone());
    for (side, e) in edits.iter().take(8) {
        if matches!(side, Side::Actual | Side::Both) {
            apply(&mut a, e);
        }
        if matches!(side, Side::Monitor | Side::Both) {
            apply(&mut m, e);
        }
    }
    if let Ok(p) = precursors::compute(&a, &m) {
        assert_eq!(p.names.len(), p.values.len());
        for (n, v) in p.names.iter().zip(&p.values) {
            assert!(v.is_finite(), "{n} = {v}");
        }
        assert!(p.e_raw.iter().all(|(_, e)| e.is_finite()), "{:?}", p.e_raw);
    }
});
