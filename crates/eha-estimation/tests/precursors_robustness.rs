//! `precursors::compute` on records of any shape: it must never panic (the records are assembled from network
//! payloads of any peer), give finite values or an error naming the check or precursor, and leave the precursors of
//! genuine records bit for bit as they were.

use eha_estimation::preflight::{self, PreflightTraces, Ramp};
use eha_estimation::{precursors, EstimationError, Precursors};
use eha_model::{FaultLevels, Params, Preflight, Tolerances, Trace};
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{Config, RngAlgorithm, RngSeed, TestRunner};
use std::sync::OnceLock;

/// The preflight of `unit` with `faults` (sensor noise `seed`) and the monitoring model's, default definition.
fn pair(unit: &Params, faults: FaultLevels, seed: u64) -> (PreflightTraces, PreflightTraces) {
    let pf = Preflight::default();
    let expected = preflight::run_monitor(&Params::nominal(), &pf).unwrap();
    (preflight::run_unit(unit, &faults, seed, &pf).unwrap(), expected)
}

/// The nominal unit's preflight and the monitoring model's, simulated once for the whole file.
fn nominal() -> &'static (PreflightTraces, PreflightTraces) {
    static PAIR: OnceLock<(PreflightTraces, PreflightTraces)> = OnceLock::new();
    PAIR.get_or_init(|| pair(&Params::nominal(), FaultLevels::NONE, 1))
}

fn worn_unit() -> Params {
    Params::nominal().with_variability(&Tolerances::default(), 1002)
}

/// The cases pinned below: (label, unit, faults, noise seed).
fn pinned_cases() -> [(&'static str, Params, FaultLevels, u64); 3] {
    [
        ("NOMINAL", Params::nominal(), FaultLevels::NONE, 1),
        ("WORN", worn_unit(), FaultLevels::from_array([0.5, 0.6, 0.4, 0.5, 0.3, 0.6]).unwrap(), 7),
        ("SEIZED", worn_unit(), FaultLevels::from_array([1.0; 6]).unwrap(), 9),
    ]
}

// Recorded with `print_pinned_precursors` from the code before records were checked (the ramp-span fix and the
// robustness checks must not move a genuine precursor by one bit). A deliberate change of the physics, the
// preflight definition or a precursor's formula moves them: re-record then, and say so in the commit.
const NOMINAL: [(&str, f64); 37] = [
    ("fft_xs_distance", 0.005165528193982175),
    ("fft_xj_distance", 0.012599325543888668),
    ("fft_xs_lo", 0.00379554656772886),
    ("fft_xs_mid", 0.009229962234211804),
    ("fft_xs_hi", 0.002430211535730153),
    ("fft_xj_lo", 0.0273067987186073),
    ("fft_xj_mid", 0.021259777162305555),
    ("fft_xj_hi", -0.001728418693825022),
    ("c_xs", 1.0160378952558593),
    ("c_xj", 1.0240286888779786),
    ("a_xs", 0.9841333375545678),
    ("a_xj", 0.9765345069828208),
    ("ol_flow_gain", 0.9932987407933836),
    ("e_ratio_2hz", 0.9834873550833075),
    ("e_norm_2hz", 0.9900258335236655),
    ("rho_xs_2hz", 0.9995461752446912),
    ("e_ratio_5hz", 0.9828959087795074),
    ("e_norm_5hz", 0.9897783913026417),
    ("rho_xs_5hz", 0.9994710561456751),
    ("e_ratio_10hz", 0.9801193802175838),
    ("e_norm_10hz", 0.9904788609421249),
    ("rho_xs_10hz", 0.999320247082806),
    ("hyst_lag_0.3mmps", 1.0715315287402698),
    ("hyst_xs_0.3mmps", 1.061191217311685),
    ("hyst_lag_0.8mmps", 1.1104465893919975),
    ("hyst_xs_0.8mmps", 1.0983349422755198),
    ("hyst_lag_5mmps", 1.0280532113453695),
    ("hyst_xs_5mmps", 1.0195797546707963),
    ("hyst_lag_12mmps", 1.0187036475076288),
    ("hyst_xs_12mmps", 1.0086435721648292),
    ("hyst_lag_3mmps", 1.0461141904020346),
    ("hyst_xs_3mmps", 1.0313552101158001),
    ("hyst_lag_3mmps_40kn", 1.3952287540547812),
    ("hyst_xs_3mmps_40kn", 1.3811039061521442),
    ("load_xs_3mmps_40kn", 0.8783668191053027),
    ("fric_load_3mmps_40kn", 0.13872450198607145),
    ("lap_xs_12mmps_50pct", -0.003937019431511332),
];
const NOMINAL_E: [(f64, f64); 3] =
    [(2.0, -3.628860431473843e-8), (5.0, -1.3023745209793854e-8), (10.0, -6.3607524140306106e-9)];
const WORN: [(&str, f64); 37] = [
    ("fft_xs_distance", 0.28743127776675453),
    ("fft_xj_distance", 0.3561862279373897),
    ("fft_xs_lo", 0.1815693326098009),
    ("fft_xs_mid", -0.1747480522483152),
    ("fft_xs_hi", -0.7345752530938883),
    ("fft_xj_lo", 0.672769929042472),
    ("fft_xj_mid", 0.34771080991114645),
    ("fft_xj_hi", -0.02953388152912466),
    ("c_xs", 1.0363310679564888),
    ("c_xj", 1.0974990531998803),
    ("a_xs", 0.9631601890260127),
    ("a_xj", 0.9109737264552648),
    ("ol_flow_gain", 0.956074884847944),
    ("e_ratio_2hz", -0.5702362955712952),
    ("e_norm_2hz", -0.7709668161871028),
    ("rho_xs_2hz", 0.930471475010293),
    ("e_ratio_5hz", -2.8832827005619817),
    ("e_norm_5hz", -4.009078705536245),
    ("rho_xs_5hz", 0.909777523103107),
    ("e_ratio_10hz", -2.9631443512886344),
    ("e_norm_10hz", -4.486429142782269),
    ("rho_xs_10hz", 0.8737635490468465),
    ("hyst_lag_0.3mmps", 6.651401193897702),
    ("hyst_xs_0.3mmps", 5.762726517770615),
    ("hyst_lag_0.8mmps", 2.753629219173377),
    ("hyst_xs_0.8mmps", 2.3266475512850024),
    ("hyst_lag_5mmps", 1.2475722599721455),
    ("hyst_xs_5mmps", 1.1875997601797808),
    ("hyst_lag_12mmps", 1.2800494551419788),
    ("hyst_xs_12mmps", 1.0836049271950354),
    ("hyst_lag_3mmps", 1.5566252985065943),
    ("hyst_xs_3mmps", 1.3166160353972547),
    ("hyst_lag_3mmps_40kn", 4.302658839361216),
    ("hyst_xs_3mmps_40kn", 3.6452725848955554),
    ("load_xs_3mmps_40kn", 3.6482725355300083),
    ("fric_load_3mmps_40kn", -0.5090353178674438),
    ("lap_xs_12mmps_50pct", 0.16149956861828446),
];
const WORN_E: [(f64, f64); 3] =
    [(2.0, 2.104051382962227e-8), (5.0, 3.8204594122844626e-8), (10.0, 1.9230134579520488e-8)];
const SEIZED: [(&str, f64); 37] = [
    ("fft_xs_distance", 0.6979493049312163),
    ("fft_xj_distance", 1.1748134492246927),
    ("fft_xs_lo", 0.32065548190425375),
    ("fft_xs_mid", -4.347410324823147),
    ("fft_xs_hi", -2.5588915590657892),
    ("fft_xj_lo", 2.0129901614560244),
    ("fft_xj_mid", -0.572602411247379),
    ("fft_xj_hi", -0.226446366750888),
    ("c_xs", 4.168310995575123),
    ("c_xj", -100.0),
    ("a_xs", 0.23425407640496662),
    ("a_xj", -0.0048436055282863825),
    ("ol_flow_gain", -0.015031124471526955),
    ("e_ratio_2hz", 0.007723905849343012),
    ("e_norm_2hz", 0.08449682468971946),
    ("rho_xs_2hz", -0.26362207386841385),
    ("e_ratio_5hz", 0.016790309084347657),
    ("e_norm_5hz", 0.2832363034449211),
    ("rho_xs_5hz", -0.17423358802871325),
    ("e_ratio_10hz", 0.022791919194172054),
    ("e_norm_10hz", 0.838796840737313),
    ("rho_xs_10hz", -0.1658333027723231),
    ("hyst_lag_0.3mmps", 50.800377123771405),
    ("hyst_xs_0.3mmps", 12.964507580893342),
    ("hyst_lag_0.8mmps", 37.971873251639444),
    ("hyst_xs_0.8mmps", 13.865764123367653),
    ("hyst_lag_5mmps", 6.3748092100561164),
    ("hyst_xs_5mmps", 3.0549421523072664),
    ("hyst_lag_12mmps", 3.849710623614818),
    ("hyst_xs_12mmps", 1.8740796559054358),
    ("hyst_lag_3mmps", 9.992005442049841),
    ("hyst_xs_3mmps", 4.677021226530519),
    ("hyst_lag_3mmps_40kn", 23.876229896003906),
    ("hyst_xs_3mmps_40kn", 11.379851466358081),
    ("load_xs_3mmps_40kn", 12.349285042829983),
    ("fric_load_3mmps_40kn", -0.49482579585591596),
    ("lap_xs_12mmps_50pct", 0.34242849087106647),
];
const SEIZED_E: [(f64, f64); 3] =
    [(2.0, -2.8499579753860684e-10), (5.0, -2.2247799136712633e-10), (10.0, -1.4791438467683062e-10)];

fn assert_pinned(label: &str, p: &Precursors, values: &[(&str, f64)], e_raw: &[(f64, f64)]) {
    let names: Vec<&str> = values.iter().map(|(n, _)| *n).collect();
    assert_eq!(p.names, names, "{label}: precursor names");
    for ((name, want), got) in values.iter().zip(&p.values) {
        assert_eq!(got.to_bits(), want.to_bits(), "{label}: {name} = {got:?}, pinned {want:?}");
    }
    assert_eq!(p.e_raw.len(), e_raw.len(), "{label}: E(tau) count");
    for ((f, want), (g, got)) in e_raw.iter().zip(&p.e_raw) {
        assert_eq!((g.to_bits(), got.to_bits()), (f.to_bits(), want.to_bits()), "{label}: E(tau) at {f} Hz");
    }
}

/// A pinned table: each precursor's value and E(tau) by frequency.
type Pinned<'a> = (&'a [(&'a str, f64)], &'a [(f64, f64)]);

#[test]
fn genuine_precursors_are_pinned_bit_for_bit() {
    let tables: [Pinned<'_>; 3] = [(&NOMINAL, &NOMINAL_E), (&WORN, &WORN_E), (&SEIZED, &SEIZED_E)];
    for ((label, unit, faults, seed), (values, e_raw)) in pinned_cases().into_iter().zip(tables) {
        let (actual, expected) = if label == "NOMINAL" { nominal().clone() } else { pair(&unit, faults, seed) };
        let p = precursors::compute(&actual, &expected).unwrap();
        assert_pinned(label, &p, values, e_raw);
    }
}

/// Prints the pinned tables in this file's syntax (`cargo test -p eha-estimation --test precursors_robustness
/// print_pinned_precursors -- --ignored --nocapture`).
#[test]
#[ignore = "prints the pinned tables for re-recording"]
fn print_pinned_precursors() {
    for (label, unit, faults, seed) in pinned_cases() {
        let (actual, expected) = pair(&unit, faults, seed);
        let p = precursors::compute(&actual, &expected).unwrap();
        println!("const {label}: [(&str, f64); {}] = [", p.names.len());
        for (n, v) in p.names.iter().zip(&p.values) {
            println!("    (\"{n}\", {v:?}),");
        }
        println!("];\nconst {label}_E: [(f64, f64); {}] = [", p.e_raw.len());
        for (f, e) in &p.e_raw {
            println!("    ({f:?}, {e:?}),");
        }
        println!("];");
    }
}

/// Every record of a preflight, in telemetry segment order: step, open-loop step, sines, ramps.
fn segments_mut(p: &mut PreflightTraces) -> Vec<&mut Trace> {
    let mut v = vec![&mut p.step, &mut p.ol_step];
    v.extend(p.ol_sines.iter_mut().map(|(_, t)| t));
    v.extend(p.ramps.iter_mut().map(|(_, t)| t));
    v
}

/// The columns `compute` reads, by number: t, com, xs, xj.
fn column(t: &mut Trace, col: usize) -> &mut Vec<f64> {
    match col % 4 {
        0 => &mut t.t,
        1 => &mut t.com,
        2 => &mut t.xs,
        _ => &mut t.xj,
    }
}

/// No panic, and either finite values (as many as names) or an error.
fn finite_or_err(actual: &PreflightTraces, expected: &PreflightTraces) -> Result<Precursors, EstimationError> {
    let r = precursors::compute(actual, expected);
    if let Ok(p) = &r {
        assert_eq!(p.names.len(), p.values.len());
        for (n, v) in p.names.iter().zip(&p.values) {
            assert!(v.is_finite(), "{n} = {v}");
        }
        assert!(p.e_raw.iter().all(|(f, e)| f.is_finite() && e.is_finite()), "{:?}", p.e_raw);
    }
    r
}

#[test]
fn a_ramp_whose_command_never_moves_gives_an_error_not_a_panic_in_precursors() {
    let (actual, expected) = nominal();
    // Every ramp, on either side: the command all zero (ramp_span gave start = end = len and window_speed read one
    // sample past the record).
    for i in 0..actual.ramps.len() {
        for monitor in [false, true] {
            let (mut a, mut m) = (actual.clone(), expected.clone());
            let side = if monitor { &mut m } else { &mut a };
            side.ramps[i].1.com.iter_mut().for_each(|c| *c = 0.0);
            match precursors::compute(&a, &m) {
                Err(EstimationError::MismatchedRecords { check, reason }) => {
                    assert!(check.starts_with("ramp "), "{check}");
                    let who = if monitor { "monitor" } else { "actual" };
                    assert_eq!(reason, format!("the {who} command never leaves 0"));
                }
                other => panic!("ramp {i}, monitor {monitor}: {other:?}"),
            }
        }
    }
    // A command that moves only at its very last sample, or from its first one.
    let (mut a, m) = (actual.clone(), expected.clone());
    let com = &mut a.ramps[0].1.com;
    com.iter_mut().for_each(|c| *c = 0.0);
    *com.last_mut().unwrap() = 1e-4;
    finite_or_err(&a, &m).unwrap();
    let (mut a, m) = (actual.clone(), expected.clone());
    a.ramps[0].1.com[0] = 1e-6;
    let e = finite_or_err(&a, &m).unwrap_err();
    assert!(e.to_string().contains("no hold before the ramp"), "{e}");
}

#[test]
fn precursors_of_records_of_a_broken_shape_are_errors_naming_the_check() {
    let (actual, expected) = nominal();
    let segments = segments_mut(&mut actual.clone()).len();
    let check_of = |e: EstimationError| match e {
        EstimationError::MismatchedRecords { check, reason } => format!("{check}: {reason}"),
        other => panic!("{other:?}"),
    };
    for s in 0..segments {
        for monitor in [false, true] {
            let run = |edit: &dyn Fn(&mut Trace)| {
                let (mut a, mut m) = (actual.clone(), expected.clone());
                edit(segments_mut(if monitor { &mut m } else { &mut a }).swap_remove(s));
                finite_or_err(&a, &m)
            };
            // Lengths 0, 1, 2, 7, one short of the other side, every column alike.
            for len in [0, 1, 2, 7] {
                let e = run(&|t| {
                    for col in 0..4 {
                        column(t, col).truncate(len);
                    }
                });
                assert!(check_of(e.unwrap_err()).contains("samples"));
            }
            // One column shorter or longer than `t`.
            for col in 1..4 {
                let e = run(&|t| {
                    column(t, col).pop();
                });
                assert!(check_of(e.unwrap_err()).contains("samples"));
                let e = run(&|t| column(t, col).push(0.0));
                assert!(check_of(e.unwrap_err()).contains("samples"));
            }
            // A non-finite sample in any column.
            for col in 0..4 {
                for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                    let e = run(&|t| {
                        let c = column(t, col);
                        let i = c.len() / 3;
                        c[i] = v;
                    });
                    assert!(check_of(e.unwrap_err()).contains(&format!("{v}")));
                }
            }
            // Time standing still, going back, shuffled.
            for edit in [
                &(|t: &mut Trace| t.t[5] = t.t[4]) as &dyn Fn(&mut Trace),
                &|t| {
                    let j = 700.min(t.len() - 1);
                    t.t.swap(3, j)
                },
                &|t| t.t.reverse(),
                &|t| t.t.iter_mut().for_each(|x| *x = 0.0),
            ] {
                let e = run(edit);
                assert!(check_of(e.unwrap_err()).contains("time does not increase"));
            }
        }
    }
    // Sine and ramp lists that do not pair up.
    let mut a = actual.clone();
    a.ol_sines.pop();
    assert!(check_of(finite_or_err(&a, expected).unwrap_err()).starts_with("ol_sines"));
    let mut a = actual.clone();
    a.ol_sines[1].0 = f64::NAN;
    assert!(check_of(finite_or_err(&a, expected).unwrap_err()).starts_with("ol_sines"));
    let mut a = actual.clone();
    a.ramps.push(a.ramps[0].clone());
    assert!(check_of(finite_or_err(&a, expected).unwrap_err()).starts_with("ramps"));
    let mut a = actual.clone();
    a.ramps[2].0.supply = 0.9;
    assert!(check_of(finite_or_err(&a, expected).unwrap_err()).starts_with("ramps"));
}

#[test]
fn precursors_of_overflowing_samples_are_an_error_naming_the_precursor() {
    let (actual, expected) = nominal();
    let segments = segments_mut(&mut actual.clone()).len();
    for s in 0..segments {
        for col in 1..4 {
            for monitor in [false, true] {
                let (mut a, mut m) = (actual.clone(), expected.clone());
                let t = segments_mut(if monitor { &mut m } else { &mut a }).swap_remove(s);
                column(t, col).iter_mut().for_each(|v| *v = if *v >= 0.0 { f64::MAX } else { -f64::MAX });
                match finite_or_err(&a, &m) {
                    Ok(_) | Err(EstimationError::Dsp { .. }) | Err(EstimationError::MismatchedRecords { .. }) => {}
                    Err(EstimationError::OutOfRange { field, value, .. }) => {
                        assert!(!value.is_finite() && !field.is_empty(), "{field} = {value}")
                    }
                    Err(other) => panic!("{other:?}"),
                }
            }
        }
    }
    // The step's spool position at 1e300: its spectrum overflows.
    let mut a = actual.clone();
    a.step.xs.iter_mut().for_each(|v| *v *= 1e300);
    match finite_or_err(&a, expected) {
        Err(EstimationError::OutOfRange { field, value, .. }) => {
            assert!(field.starts_with("fft_xs"), "{field} {value}")
        }
        other => panic!("{other:?}"),
    }
}

/// One perturbation of a genuine preflight, applied to the actual side, the monitor side or both.
#[derive(Debug, Clone)]
enum Edit {
    /// Multiply a column of a record.
    Scale { seg: Index, col: usize, factor: f64 },
    /// Add to a column of a record.
    Offset { seg: Index, col: usize, offset: f64 },
    /// A record's command all zero.
    ZeroCommand { seg: Index },
    /// A column of a record all zero.
    ZeroColumn { seg: Index, col: usize },
    /// One sample set to `value`.
    Inject { seg: Index, col: usize, pos: Index, value: f64 },
    /// A record cut or extended (repeating its last sample, time going on) to `len` samples, or to `frac` of its
    /// length; one column only, or all.
    Resize { seg: Index, col: Option<usize>, len: Option<usize>, frac: f64 },
    /// Two time stamps swapped, or one repeated.
    Time { seg: Index, i: Index, j: Index, repeat: bool },
    /// The time stamps scaled (a faster or slower record).
    TimeScale { seg: Index, factor: f64 },
    /// The record reversed in time (values only, time kept).
    Reverse { seg: Index },
    /// A sine dropped, duplicated or given another frequency.
    Sine { idx: Index, op: u8, frequency: f64 },
    /// A ramp dropped, duplicated or described otherwise.
    Ramp { idx: Index, op: u8, value: f64 },
}

fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(f64::MAX),
        Just(-f64::MAX),
        Just(f64::MIN_POSITIVE),
        Just(0.0),
        Just(-0.0),
        Just(1e300),
        Just(-1e-300),
        -1e3..1e3f64,
        -1e-2..1e-2f64,
    ]
}

fn factor() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(0.0),
        Just(-1.0),
        Just(1e-300),
        Just(1e300),
        Just(f64::MAX),
        Just(f64::NAN),
        0.5..2.0f64,
        -10.0..10.0f64,
    ]
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<Index>(), 0..4usize, factor()).prop_map(|(seg, col, factor)| Edit::Scale { seg, col, factor }),
        (any::<Index>(), 0..4usize, wild()).prop_map(|(seg, col, offset)| Edit::Offset { seg, col, offset }),
        any::<Index>().prop_map(|seg| Edit::ZeroCommand { seg }),
        (any::<Index>(), 0..4usize).prop_map(|(seg, col)| Edit::ZeroColumn { seg, col }),
        (any::<Index>(), 0..4usize, any::<Index>(), wild()).prop_map(|(seg, col, pos, value)| Edit::Inject {
            seg,
            col,
            pos,
            value
        }),
        (any::<Index>(), proptest::option::of(0..4usize), proptest::option::of(0..12usize), 0.0..1.5f64)
            .prop_map(|(seg, col, len, frac)| Edit::Resize { seg, col, len, frac }),
        (any::<Index>(), any::<Index>(), any::<Index>(), any::<bool>()).prop_map(|(seg, i, j, repeat)| Edit::Time {
            seg,
            i,
            j,
            repeat
        }),
        (any::<Index>(), factor()).prop_map(|(seg, factor)| Edit::TimeScale { seg, factor }),
        any::<Index>().prop_map(|seg| Edit::Reverse { seg }),
        (any::<Index>(), 0..3u8, wild()).prop_map(|(idx, op, frequency)| Edit::Sine { idx, op, frequency }),
        (any::<Index>(), 0..6u8, wild()).prop_map(|(idx, op, value)| Edit::Ramp { idx, op, value }),
    ]
}

fn apply(p: &mut PreflightTraces, e: &Edit) {
    let with = |p: &mut PreflightTraces, seg: &Index, f: &mut dyn FnMut(&mut Trace)| {
        let mut s = segments_mut(p);
        if !s.is_empty() {
            let i = seg.index(s.len());
            f(s.swap_remove(i));
        }
    };
    match e {
        Edit::Scale { seg, col, factor } => {
            with(p, seg, &mut |t| column(t, *col).iter_mut().for_each(|v| *v *= factor))
        }
        Edit::Offset { seg, col, offset } => {
            with(p, seg, &mut |t| column(t, *col).iter_mut().for_each(|v| *v += offset))
        }
        Edit::ZeroCommand { seg } => with(p, seg, &mut |t| t.com.iter_mut().for_each(|v| *v = 0.0)),
        Edit::ZeroColumn { seg, col } => with(p, seg, &mut |t| column(t, *col).iter_mut().for_each(|v| *v = 0.0)),
        Edit::Inject { seg, col, pos, value } => with(p, seg, &mut |t| {
            let c = column(t, *col);
            if !c.is_empty() {
                let i = pos.index(c.len());
                c[i] = *value;
            }
        }),
        Edit::Resize { seg, col, len, frac } => with(p, seg, &mut |t| {
            let n = len.unwrap_or((t.len() as f64 * frac) as usize);
            let cols: Vec<usize> = col.map_or((0..4).collect(), |c| vec![c]);
            for c in cols {
                let v = column(t, c);
                if n <= v.len() {
                    v.truncate(n);
                } else {
                    let (last, step) = match v.as_slice() {
                        [.., a, b] if c == 0 => (*b, b - a),
                        [.., b] => (*b, 0.0),
                        [] => (0.0, 0.0),
                    };
                    let extra = n - v.len();
                    v.extend((1..=extra).map(|k| last + k as f64 * step));
                }
            }
        }),
        Edit::Time { seg, i, j, repeat } => with(p, seg, &mut |t| {
            if !t.t.is_empty() {
                let (i, j) = (i.index(t.t.len()), j.index(t.t.len()));
                if *repeat {
                    t.t[i] = t.t[j];
                } else {
                    t.t.swap(i, j);
                }
            }
        }),
        Edit::TimeScale { seg, factor } => with(p, seg, &mut |t| t.t.iter_mut().for_each(|v| *v *= factor)),
        Edit::Reverse { seg } => with(p, seg, &mut |t| {
            for c in 1..4 {
                column(t, c).reverse();
            }
        }),
        Edit::Sine { idx, op, frequency } => {
            if p.ol_sines.is_empty() {
                return;
            }
            let i = idx.index(p.ol_sines.len());
            match op {
                0 => drop(p.ol_sines.remove(i)),
                1 => p.ol_sines.push(p.ol_sines[i].clone()),
                _ => p.ol_sines[i].0 = *frequency,
            }
        }
        Edit::Ramp { idx, op, value } => {
            if p.ramps.is_empty() {
                return;
            }
            let i = idx.index(p.ramps.len());
            let r: Ramp = p.ramps[i].0;
            match op {
                0 => drop(p.ramps.remove(i)),
                1 => p.ramps.push(p.ramps[i].clone()),
                2 => p.ramps[i].0 = Ramp { slope: *value, ..r },
                3 => p.ramps[i].0 = Ramp { slope: -r.slope, ..r },
                4 => p.ramps[i].0 = Ramp { load: *value, ..r },
                _ => p.ramps[i].0 = Ramp { supply: *value, ..r },
            }
        }
    }
}

/// Which side an edit goes to.
#[derive(Debug, Clone, Copy)]
enum Side {
    Actual,
    Monitor,
    Both,
}

fn side() -> impl Strategy<Value = Side> {
    prop_oneof![3 => Just(Side::Actual), 1 => Just(Side::Monitor), 2 => Just(Side::Both)]
}

/// Cases of the property below: few enough to run in seconds (each is a clone of two preflights and one compute).
const CASES: u32 = 256;

#[test]
fn precursors_of_perturbed_records_never_panic_and_are_finite_or_an_error() {
    let (actual, expected) = nominal();
    let config = Config {
        cases: CASES,
        failure_persistence: None,
        rng_algorithm: RngAlgorithm::ChaCha,
        rng_seed: RngSeed::Fixed(0x0EA5_F022),
        ..Config::with_cases(CASES)
    };
    let mut runner = TestRunner::new(config);
    let outcomes = std::cell::Cell::new((0u32, 0u32));
    runner
        .run(&proptest::collection::vec((side(), edit()), 1..6), |edits| {
            let (mut a, mut m) = (actual.clone(), expected.clone());
            for (side, e) in &edits {
                if matches!(side, Side::Actual | Side::Both) {
                    apply(&mut a, e);
                }
                if matches!(side, Side::Monitor | Side::Both) {
                    apply(&mut m, e);
                }
            }
            let (ok, err) = outcomes.get();
            outcomes.set(if finite_or_err(&a, &m).is_ok() { (ok + 1, err) } else { (ok, err + 1) });
            Ok(())
        })
        .unwrap();
    // The perturbations reach both outcomes (a property that only ever saw errors would test little).
    let (ok, err) = outcomes.get();
    assert!(ok > 0 && err > 0, "{ok} Ok, {err} Err");
}
