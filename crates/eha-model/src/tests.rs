//! Behaviour of the models, with numbers: each effect the issue names and each fault signature of the paper.
//!
//! Every check goes through [`run`], the one place that builds and runs a model, so the API can change freely.

use crate::sequence::Supply;
use crate::*;

/// Runs `seq` on the detailed model of `p` with `faults` (noise seed 1), recording at 10 kHz.
#[track_caller]
fn run(p: &Params, faults: &[(Fault, f64)], seq: TestSequence) -> Trace {
    let mut levels = FaultLevels::NONE;
    for &(f, l) in faults {
        levels.set(f, l).unwrap();
    }
    let mut m = DetailedModel::new(p, &levels, 1).unwrap();
    simulate(&mut m, &seq, 10_000.0).unwrap()
}

/// The nominal unit without sensor noise: isolates the physics from the noise-driven dither of the loop.
fn quiet() -> Params {
    let mut p = Params::nominal();
    p.lvdt_noise = 0.0;
    p.jack_noise = 0.0;
    p
}

fn step(amplitude: f64, duration: f64) -> TestSequence {
    TestSequence::new(Excitation::Step { amplitude }, duration)
}

fn ramp(slope: f64, amplitude: f64) -> TestSequence {
    TestSequence::new(Excitation::Ramp { slope, amplitude }, amplitude / slope + 0.3)
}

fn ol_step(amplitude: f64, duration: f64) -> TestSequence {
    TestSequence::new(Excitation::OlStep { amplitude }, duration)
}

fn ol_sine(frequency: f64) -> TestSequence {
    TestSequence::ol_sine(frequency, 5.0)
}

/// Step-response figures on the true jack position.
#[derive(Debug)]
struct StepInfo {
    /// Overshoot, fraction of the step.
    overshoot: f64,
    /// Last time outside the +/-2 % band, s.
    settling: f64,
    /// Final error (mean over the last 0.1 s), m.
    final_error: f64,
    /// Peak-to-peak error over the last 0.2 s, m.
    tail_p2p: f64,
}

fn step_info(tr: &Trace, amplitude: f64) -> StepInfo {
    let peak = tr.xj_true.iter().cloned().fold(f64::MIN, f64::max);
    let last = tr.t[tr.len() - 1];
    let settling =
        tr.t.iter()
            .zip(&tr.xj_true)
            .filter(|(_, x)| (**x - amplitude).abs() > 0.02 * amplitude)
            .map(|(t, _)| *t)
            .fold(0.0, f64::max);
    let tail: Vec<f64> =
        tr.t.iter().zip(&tr.xj_true).filter(|(t, _)| **t >= last - 0.1).map(|(_, x)| x - amplitude).collect();
    let wide: Vec<f64> =
        tr.t.iter().zip(&tr.xj_true).filter(|(t, _)| **t >= last - 0.2).map(|(_, x)| x - amplitude).collect();
    StepInfo {
        overshoot: (peak - amplitude) / amplitude,
        settling,
        final_error: tail.iter().sum::<f64>() / tail.len() as f64,
        tail_p2p: wide.iter().cloned().fold(f64::MIN, f64::max) - wide.iter().cloned().fold(f64::MAX, f64::min),
    }
}

/// Command at which the jack first moves by more than 1 um on a ramp (the breakaway resolution), m.
fn breakaway(tr: &Trace) -> f64 {
    let x0 = tr.xj_true[0];
    let i = tr.xj_true.iter().position(|x| (x - x0).abs() > 1e-6).expect("the jack moves");
    tr.com[i]
}

/// Paper eq. (2): E(tau) = 1/T int x_T(t + tau) y(t) dt with tau = pi/(2 omega), on uniformly sampled traces.
fn correlation_function(tr: &Trace, frequency: f64) -> f64 {
    let dt = tr.t[1] - tr.t[0];
    let lag = (1.0 / (4.0 * frequency) / dt).round() as usize;
    let n = tr.len() - lag;
    (0..n).map(|i| tr.xs[i + lag] * tr.xj[i]).sum::<f64>() / n as f64
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

fn max_rate(t: &[f64], x: &[f64]) -> f64 {
    t.windows(2).zip(x.windows(2)).map(|(t, x)| (x[1] - x[0]) / (t[1] - t[0])).fold(f64::MIN, f64::max)
}

// ---- Nominal behaviour -------------------------------------------------------------------------------------

#[test]
fn nominal_step_settles_on_command_with_small_friction_error() {
    let tr = run(&quiet(), &[], step(5e-3, 0.5));
    let s = step_info(&tr, 5e-3);
    assert!(s.overshoot > 0.005 && s.overshoot < 0.10, "lightly underdamped, overshoot {:.3}", s.overshoot);
    assert!(s.settling < 0.08, "settles within 80 ms, took {:.3} s", s.settling);
    assert!(s.final_error.abs() < 20e-6, "friction-induced error {:.2e} m", s.final_error);
    assert!(s.tail_p2p < 1e-6, "a new unit comes to rest, p2p {:.2e} m", s.tail_p2p);

    // The residual error is the dry friction's: without it the loop settles much closer to the command.
    let mut p = quiet();
    p.fds = 0.0;
    p.fss = 0.0;
    p.fdj = 0.0;
    let frictionless = step_info(&run(&p, &[], step(5e-3, 0.5)), 5e-3);
    assert!(frictionless.final_error.abs() < 0.5 * s.final_error.abs().max(2e-6), "{frictionless:?} vs {s:?}");
}

#[test]
fn large_step_shows_current_flapper_spool_and_speed_saturations() {
    let p = quiet();
    let tr = run(&p, &[], step(20e-3, 0.4));
    assert_eq!(max_abs(&tr.cor), p.rated_current, "current saturates at the rated current");
    assert_eq!(max_abs(&tr.xf), p.xfm, "the flapper reaches its hard stop");
    assert_eq!(max_abs(&tr.xs_true), p.xsm, "the spool reaches its hard stop");
    let v_max = p.gq * p.xsm / p.aj;
    let v = max_rate(&tr.t, &tr.xj_true);
    assert!(v > 0.95 * v_max && v < 1.01 * v_max, "no-load speed limit {v_max:.3} m/s, got {v:.3}");
    // Spool rate-limited by the flapper stop: GQF*XFM/ASV.
    let vs = max_rate(&tr.t, &tr.xs_true);
    let vs_max = p.gqf * p.xfm / p.asv;
    assert!(vs < 1.01 * vs_max && vs > 0.9 * vs_max, "spool rate {vs:.4} vs limit {vs_max:.4} m/s");
    assert!(step_info(&tr, 20e-3).final_error.abs() < 20e-6);
}

#[test]
fn fast_ramp_is_speed_limited() {
    let p = quiet();
    let tr = run(&p, &[], TestSequence::new(Excitation::Ramp { slope: 0.5, amplitude: 20e-3 }, 0.2));
    let v = max_rate(&tr.t, &tr.xj_true);
    let v_max = p.gq * p.xsm / p.aj;
    assert!(v < 1.01 * v_max, "{v} m/s");
    // The command runs away at 0.5 m/s: the lag grows to several mm.
    let lag = tr.com.iter().zip(&tr.xj_true).map(|(c, x)| c - x).fold(f64::MIN, f64::max);
    assert!(lag > 5e-3, "lag {lag:.4} m");
}

#[test]
fn slow_ramp_shows_stick_slip_and_a_breakaway_resolution() {
    // At 50 um/s the jack alternates between stuck (exactly still) and slipping.
    let tr = run(&quiet(), &[], ramp(5e-5, 0.2e-3));
    let b = breakaway(&tr);
    assert!(b > 1e-6 && b < 20e-6, "breakaway resolution {b:.2e} m");
    let ramp_end = tr.com.iter().position(|c| *c >= 0.2e-3).unwrap();
    let moving: Vec<bool> = tr.xj_true[..ramp_end].windows(2).map(|w| w[1] != w[0]).collect();
    let transitions = moving.windows(2).filter(|w| w[0] != w[1]).count();
    let stuck = moving.iter().filter(|m| !**m).count();
    assert!(transitions >= 10, "several stick-slip cycles, got {transitions} transitions");
    assert!(stuck > moving.len() / 4, "stuck {stuck} of {} samples", moving.len());
    // A faster ramp is followed smoothly once the jack has broken away.
    let tr = run(&quiet(), &[], ramp(2e-4, 0.2e-3));
    let ramp_end = tr.com.iter().position(|c| *c >= 0.2e-3).unwrap();
    let moving: Vec<bool> = tr.xj_true[..ramp_end].windows(2).map(|w| w[1] != w[0]).collect();
    assert!(moving.windows(2).filter(|w| w[0] != w[1]).count() <= 2, "no stick-slip at 0.2 mm/s");
}

#[test]
fn monitor_step_is_close_to_the_detailed_but_not_identical() {
    let p = quiet();
    let seq = step(5e-3, 0.3);
    let detailed = run(&p, &[], seq);
    let monitor = simulate(&mut MonitorModel::nominal(&p), &seq, 10_000.0).unwrap();
    assert_eq!(detailed.len(), monitor.len());
    let diff: Vec<f64> = detailed.xj_true.iter().zip(&monitor.xj).map(|(a, b)| a - b).collect();
    let rms = (diff.iter().map(|d| d * d).sum::<f64>() / diff.len() as f64).sqrt();
    assert!(max_abs(&diff) < 0.1 * 5e-3, "close: max difference {:.2e} m", max_abs(&diff));
    assert!(rms > 1e-6, "not identical: rms difference {rms:.2e} m");
    let s = step_info(&monitor, 5e-3);
    assert!(s.final_error.abs() < 1e-7, "the frictionless monitor settles on the command");
}

// ---- Each effect of the detailed model ---------------------------------------------------------------------

#[test]
fn controller_is_proportional_and_saturates_and_open_loop_passes_current() {
    let p = quiet();
    // 1 mm step: GAP*1 mm = 40 mA is below the rated 100 mA.
    let tr = run(&p, &[], step(1e-3, 0.05));
    let first = tr.cor[1];
    assert!((first - p.gap * 1e-3).abs() < 1e-9, "Cor = GAP*Err at the first sample: {first}");
    let tr = run(&p, &[], step(5e-3, 0.05));
    assert_eq!(tr.cor[1], p.rated_current);
    let tr = run(&p, &[], ol_step(7e-3, 0.05));
    assert!(tr.cor[1..].iter().all(|c| *c == 7e-3), "open loop: the current is the command");
    let tr = run(&p, &[], ol_step(0.5, 0.01));
    assert!(tr.cor[1..].iter().all(|c| *c == p.rated_current), "open loop current saturates too");
}

#[test]
fn torque_motor_against_feedback_spring_sets_spool_position() {
    let mut p = quiet();
    p.fds = 0.0;
    p.fss = 0.0;
    p.backlash = 0.0;
    let i = 5e-3;
    let tr = run(&p, &[], ol_step(i, 0.1));
    let xs = *tr.xs_true.last().unwrap();
    let expected = p.gm * i / p.ksf;
    assert!((xs - expected).abs() < 1e-3 * expected, "XS = GM*I/KSF = {expected:.3e}, got {xs:.3e}");
    // Torque-motor sensitivity loss scales that gain.
    let tr = run(&p, &[(Fault::TorqueMotor, 1.0)], ol_step(i, 0.1));
    let ratio = tr.xs_true.last().unwrap() / xs;
    assert!((ratio - (1.0 - p.faults.torque_motor_loss)).abs() < 1e-3, "ratio {ratio}");
}

#[test]
fn backlash_makes_the_spool_position_depend_on_the_direction_of_approach() {
    // Inside the play the feedback spring is disengaged, so the spool rests anywhere within +/-b/2 of the
    // torque balance: hysteresis between approaching a current from below and from above.
    let hysteresis = |backlash: f64| {
        let mut p = quiet();
        p.fds = 0.0;
        p.fss = 0.0;
        p.backlash = backlash;
        let i = 5e-3;
        let up = *run(&p, &[], ol_step(i, 0.1)).xs_true.last().unwrap();
        let mut m = DetailedModel::new(&p, &FaultLevels::NONE, 1).unwrap();
        simulate(&mut m, &ol_step(2.0 * i, 0.1), 1000.0).unwrap();
        let down = *simulate(&mut m, &ol_step(i, 0.1), 1000.0).unwrap().xs_true.last().unwrap();
        let ideal = p.gm * i / p.ksf;
        assert!((up - ideal).abs() <= backlash / 2.0 + 1e-9 && (down - ideal).abs() <= backlash / 2.0 + 1e-9);
        up - down
    };
    let none = hysteresis(0.0);
    let worn = hysteresis(20e-6);
    assert!(none.abs() < 0.1e-6, "no play, no hysteresis: {none:.2e} m");
    assert!(worn > 2e-6, "20 um of play: {worn:.2e} m of hysteresis");
}

/// The current at which the pilot stage's force overcomes the static spool friction, A: FSS = ASV*GPF*XF, with
/// XF = GM*I/(KF+KSF) at rest.
fn spool_breakaway_current(p: &Params) -> f64 {
    p.fss / (p.asv * p.gpf) * (p.kf + p.ksf) / p.gm
}

#[test]
fn spool_dry_friction_creates_a_current_threshold() {
    let mut p = quiet();
    p.backlash = 0.0;
    let threshold = spool_breakaway_current(&p);
    let tr = run(&p, &[], ol_step(0.8 * threshold, 0.05));
    assert_eq!(max_abs(&tr.xs_true), 0.0, "below the threshold the spool stays stuck");
    let tr = run(&p, &[], ol_step(1.5 * threshold, 0.05));
    assert!(max_abs(&tr.xs_true) > 0.0, "above it the spool breaks away");
}

#[test]
fn valve_pressure_saturates_and_working_flow_reduces_it() {
    let p = quiet();
    // Open loop, jack driven into its end stop: flow stops and P12 rises to the supply PSR.
    let tr = run(&p, &[], ol_step(0.1, 0.4));
    assert_eq!(*tr.xj_true.last().unwrap(), p.xjm, "end of travel reached and held");
    assert!((tr.p12.last().unwrap() - p.psr).abs() < 1e-6 * p.psr, "blocked: P12 = PSR");
    // While moving freely the working flow keeps P12 far below the blocked pressure GP*XS.
    let mid = tr.t.iter().position(|t| *t >= 0.1).unwrap();
    assert!(tr.xj_true[mid] < p.xjm);
    assert!(tr.p12[mid] < 0.05 * p.psr, "moving unloaded: P12 = {:.3e} Pa", tr.p12[mid]);
}

#[test]
fn lower_supply_pressure_lowers_the_speed_limit() {
    let p = quiet();
    let mut seq = TestSequence::new(Excitation::Ramp { slope: 0.5, amplitude: 20e-3 }, 0.2);
    let v_nominal = max_rate(&run(&p, &[], seq).t, &run(&p, &[], seq).xj_true);
    seq.supply = Supply { mean: 0.5, ripple: 0.0, ripple_frequency: 0.0 };
    let tr = run(&p, &[], seq);
    let ratio = max_rate(&tr.t, &tr.xj_true) / v_nominal;
    assert!((ratio - 0.5f64.sqrt()).abs() < 0.02, "orifice flow ~ sqrt(supply): ratio {ratio:.3}");
    // A time-varying supply is accepted and shows in the speed.
    seq.supply = Supply { mean: 1.0, ripple: 0.3, ripple_frequency: 20.0 };
    let tr = run(&p, &[], seq);
    assert!(max_rate(&tr.t, &tr.xj_true) > v_nominal, "the ripple's crests exceed the nominal speed");
}

#[test]
fn external_load_causes_a_droop_and_ends_of_travel_hold() {
    let p = quiet();
    let base = step_info(&run(&p, &[], step(5e-3, 0.5)), 5e-3);
    let mut seq = step(5e-3, 0.5);
    seq.load = 50e3;
    let loaded = step_info(&run(&p, &[], seq), 5e-3);
    assert!(loaded.final_error < base.final_error - 5e-6, "an opposing load pushes the jack back: {loaded:?}");
    seq.load = -50e3;
    let aiding = step_info(&run(&p, &[], seq), 5e-3);
    assert!(aiding.final_error > base.final_error + 5e-6, "an aiding load pulls it forward: {aiding:?}");
    // Commanded beyond the stroke: the jack stops at XJM and stays there.
    let tr = run(&p, &[], step(0.1, 1.0));
    assert!(tr.xj_true.iter().all(|x| *x <= p.xjm));
    assert_eq!(*tr.xj_true.last().unwrap(), p.xjm);
}

#[test]
fn load_dependent_jack_friction_breakaway() {
    // With an opposing load the jack's friction grows as (1/EtO - 1)*|FR|, with an aiding one as (1 - EtA)*|FR|:
    // a slow ramp breaks away later against a load than with none.
    let p = quiet();
    let none = breakaway(&run(&p, &[], ramp(2e-4, 0.1e-3)));
    let mut seq = ramp(2e-4, 0.1e-3);
    seq.load = 60e3;
    let mut m = DetailedModel::new(&p, &FaultLevels::NONE, 1).unwrap();
    // Settle under the load first, so that the ramp starts from rest.
    let hold = TestSequence { excitation: Excitation::Step { amplitude: 0.0 }, duration: 0.3, ..seq };
    simulate(&mut m, &hold, 1000.0).unwrap();
    let tr = simulate(&mut m, &seq, 10_000.0).unwrap();
    let loaded = breakaway(&tr);
    assert!(loaded > none, "breakaway {loaded:.2e} m under load vs {none:.2e} m without");
}

#[test]
fn sensor_offset_noise_and_quantisation() {
    let mut p = quiet();
    p.jack_offset = 100e-6;
    let tr = run(&p, &[], step(5e-3, 0.4));
    // The loop regulates the measured position, so the true one ends short by the offset.
    let err = tr.xj_true.last().unwrap() - 5e-3;
    assert!((err + 100e-6).abs() < 20e-6, "true position error {err:.2e} m");

    let p = Params::nominal();
    let lsb = 2.0 * p.jack_range / 2f64.powf(p.jack_bits);
    let tr = run(&p, &[], step(5e-3, 0.1));
    assert!(tr.xj.iter().all(|x| ((x / lsb).round() * lsb - x).abs() < 1e-12), "ADC codes only");
    let residual: Vec<f64> = tr.xj.iter().zip(&tr.xj_true).skip(500).map(|(m, t)| m - t).collect();
    let sd = (residual.iter().map(|r| r * r).sum::<f64>() / residual.len() as f64).sqrt();
    assert!(sd > 0.7 * p.jack_noise && sd < 1.5 * p.jack_noise, "noise sd {sd:.2e} m");

    // Seeded: the same seed reproduces the trace exactly, another seed does not.
    let levels = FaultLevels::NONE;
    let a = simulate(&mut DetailedModel::new(&p, &levels, 9).unwrap(), &step(5e-3, 0.05), 2000.0).unwrap();
    let b = simulate(&mut DetailedModel::new(&p, &levels, 9).unwrap(), &step(5e-3, 0.05), 2000.0).unwrap();
    let c = simulate(&mut DetailedModel::new(&p, &levels, 10).unwrap(), &step(5e-3, 0.05), 2000.0).unwrap();
    assert_eq!(a, b);
    assert_ne!(a.xj, c.xj);
}

#[test]
fn hard_stops_hold_under_any_drive() {
    let p = quiet();
    let faults: Vec<(Fault, f64)> = Fault::ALL.into_iter().map(|f| (f, 1.0)).collect();
    for seq in [ol_step(0.1, 1.5), ol_step(-0.1, 1.5), step(0.2, 1.5)] {
        let tr = run(&p, &faults, seq);
        assert!(max_abs(&tr.xf) <= p.xfm && max_abs(&tr.xs_true) <= p.xsm && max_abs(&tr.xj_true) <= p.xjm);
        assert_eq!(max_abs(&tr.xj_true), p.xjm, "each drive reaches the jack's end of travel");
    }
}

// ---- Fault signatures (paper Figs 9-12, 14) ---------------------------------------------------------------

#[test]
fn filter_clogging_slows_the_spool_and_enlarges_the_oscillatory_transient() {
    let p = quiet();
    let infos: Vec<(StepInfo, f64)> = [0.0, 0.5, 1.0]
        .iter()
        .map(|&l| {
            let tr = run(&p, &[(Fault::FilterClogging, l)], step(5e-3, 0.5));
            (step_info(&tr, 5e-3), max_rate(&tr.t, &tr.xs_true))
        })
        .collect();
    for w in infos.windows(2) {
        assert!(w[1].1 < w[0].1, "slower spool: {:.4} -> {:.4} m/s", w[0].1, w[1].1);
        assert!(w[1].0.overshoot > w[0].0.overshoot, "larger overshoot: {:?} -> {:?}", w[0].0, w[1].0);
        assert!(w[1].0.settling > w[0].0.settling, "longer actuation time");
    }
    assert!(infos[2].0.overshoot > 3.0 * infos[0].0.overshoot, "{:?}", infos[2].0);
}

#[test]
fn torque_motor_loss_damps_the_response() {
    let p = quiet();
    let os: Vec<f64> = [0.0, 0.5, 1.0]
        .iter()
        .map(|&l| step_info(&run(&p, &[(Fault::TorqueMotor, l)], step(5e-3, 0.5)), 5e-3).overshoot)
        .collect();
    assert!(os[1] < os[0] && os[2] < os[1], "smaller overshoot with sensitivity loss: {os:?}");
    assert!(os[2] < 0.3 * os[0], "{os:?}");
}

#[test]
fn spool_friction_degrades_accuracy_then_limit_cycles() {
    let p = quiet();
    let new = step_info(&run(&p, &[], step(5e-3, 1.0)), 5e-3);
    let mid = step_info(&run(&p, &[(Fault::SpoolFriction, 0.5)], step(5e-3, 1.0)), 5e-3);
    let worn = step_info(&run(&p, &[(Fault::SpoolFriction, 1.0)], step(5e-3, 1.0)), 5e-3);
    assert!(new.tail_p2p < 1e-6, "a new valve settles: {new:?}");
    // A worn spool sticks away from null: the jack drifts until the error is large enough to unstick it,
    // a triangular limit cycle around the command that never settles.
    assert!(mid.tail_p2p > 20e-6 && worn.tail_p2p > mid.tail_p2p, "{mid:?} {worn:?}");
    let tr = run(&p, &[(Fault::SpoolFriction, 1.0)], step(5e-3, 1.0));
    let tail: Vec<f64> = tr.t.iter().zip(&tr.xj_true).filter(|(t, _)| **t > 0.5).map(|(_, x)| x - 5e-3).collect();
    let crossings = tail.windows(2).filter(|w| w[0].signum() != w[1].signum()).count();
    assert!(crossings >= 4, "the jack keeps crossing the command: {crossings} crossings in 0.5 s");
}

#[test]
fn jack_friction_enlarges_the_breakaway_error_on_a_slow_ramp() {
    let p = quiet();
    let b: Vec<f64> =
        [0.0, 0.5, 1.0].iter().map(|&l| breakaway(&run(&p, &[(Fault::JackFriction, l)], ramp(2e-4, 0.2e-3)))).collect();
    assert!(b[1] > b[0] && b[2] > b[1], "breakaway resolution grows: {b:?}");
    assert!(b[2] > 2.0 * b[0], "{b:?}");
}

#[test]
fn clearance_and_corner_radius_move_the_correlation_function_monotonically() {
    let p = quiet();
    for fault in [Fault::RadialClearance, Fault::CornerRadius] {
        let e: Vec<f64> = [0.0, 0.25, 0.5, 0.75, 1.0]
            .iter()
            .map(|&l| correlation_function(&run(&p, &[(fault, l)], ol_sine(5.0)), 5.0))
            .collect();
        let increasing = e.windows(2).all(|w| w[1] > w[0]);
        let decreasing = e.windows(2).all(|w| w[1] < w[0]);
        assert!(increasing || decreasing, "{fault}: E(tau) not monotonic: {e:?}");
        let change = (e[4] - e[0]).abs() / e[0].abs();
        assert!(change > 0.1, "{fault}: E(tau) moves by {change:.3} of its nominal value");
    }
}

// ---- Robustness ---------------------------------------------------------------------------------------------

#[test]
fn healthy_units_vary_but_all_meet_the_step_spec() {
    let tol = Tolerances::default();
    let mut overshoots = Vec::new();
    for seed in 0..12 {
        let p = Params::nominal().with_variability(&tol, seed);
        let s = step_info(&run(&p, &[], step(5e-3, 0.5)), 5e-3);
        assert!(s.overshoot < 0.15 && s.settling < 0.15, "unit {seed}: {s:?}");
        assert!(s.final_error.abs() < 60e-6, "unit {seed}: {s:?}");
        overshoots.push(s.overshoot);
    }
    let spread =
        overshoots.iter().cloned().fold(f64::MIN, f64::max) - overshoots.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread > 0.005, "units differ: overshoots {overshoots:?}");
}

#[test]
fn non_finite_state_is_reported_as_an_error_not_data() {
    // The hard stops and the implicit hydraulic damping keep the integration bounded for any valid input, so a
    // blow-up is provoked with an input that bypasses validation.
    let p = Params::nominal();
    let mut m = DetailedModel::new(&p, &FaultLevels::NONE, 1).unwrap();
    let bad = Input { command: Command::Position(0.0), load: f64::NAN, supply_ratio: 1.0, dither: 0.0 };
    let mut result = Ok(());
    for _ in 0..100 {
        result = m.step(&bad);
        if result.is_err() {
            break;
        }
    }
    assert!(matches!(result, Err(ModelError::NonFinite { .. })), "{result:?}");
}

mod properties {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

        /// No NaN or infinity for any faults in [0,1]^6 on any sequence; hard stops hold.
        #[test]
        fn any_fault_combination_stays_finite_and_bounded(levels in proptest::array::uniform6(0.0f64..=1.0), seed in 0u64..1000) {
            let p = Params::nominal().with_variability(&Tolerances::default(), seed);
            let faults = FaultLevels::from_array(levels).unwrap();
            let seqs = [
                step(5e-3, 0.15),
                TestSequence::new(Excitation::Ramp { slope: 0.5, amplitude: 10e-3 }, 0.1),
                TestSequence::new(Excitation::Sine { amplitude: 2e-3, frequency: 5.0 }, 0.2),
                ol_step(5e-3, 0.15),
                TestSequence::ol_sine(5.0, 1.0),
            ];
            for seq in seqs {
                let mut m = DetailedModel::new(&p, &faults, seed).unwrap();
                let tr = simulate(&mut m, &seq, 2000.0).unwrap();
                for col in tr.columns() {
                    prop_assert!(col.iter().all(|v| v.is_finite()));
                }
                prop_assert!(max_abs(&tr.xs_true) <= p.xsm && max_abs(&tr.xj_true) <= p.xjm && max_abs(&tr.xf) <= p.xfm);
            }
        }
    }
}

#[test]
fn every_file_in_configs_loads() {
    // Each configuration file of the product has a loader; a new file without one fails here.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let name = path.file_name().unwrap().to_str().unwrap();
        let result = match name {
            "nominal.toml" => Params::from_toml_str(&text, FaultMapping::default()).map(|_| ()),
            "faults.toml" => FaultMapping::from_toml_str(&text).map(|_| ()),
            "variability.toml" => Tolerances::from_toml_str(&text).map(|_| ()),
            "preflight.toml" => Preflight::from_toml_str(&text).map(|_| ()),
            "conditions.toml" => crate::Operating::from_toml_str(&text).map(|_| ()),
            other => panic!("configs/{other} has no loader in this test"),
        };
        result.unwrap_or_else(|e| panic!("configs/{name}: {e}"));
        seen += 1;
    }
    assert!(seen >= 5, "found {seen} config files in {}", dir.display());
}

#[test]
fn dither_frees_a_spool_stuck_below_its_threshold() {
    let mut p = quiet();
    p.backlash = 0.0;
    let threshold = spool_breakaway_current(&p);
    let stuck = run(&p, &[], ol_step(0.8 * threshold, 0.1));
    assert_eq!(max_abs(&stuck.xs_true), 0.0, "no dither: stuck below the threshold");
    let mut seq = ol_step(0.8 * threshold, 0.1);
    seq.dither = Dither { amplitude: 8e-3, frequency: 250.0 };
    let freed = run(&p, &[], seq);
    // The dither is in the servo-amplifier's output, on top of the commanded current.
    let excess = freed.cor.iter().zip(&stuck.cor).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!((excess - 8e-3).abs() < 1e-4, "dither amplitude in the current: {excess}");
    // Over whole dither periods the spool sits on the side of the command, as without friction.
    let n = freed.len();
    let mean = freed.xs_true[n / 2..].iter().sum::<f64>() / (n - n / 2) as f64;
    assert!(mean > 0.0, "mean spool position {mean} m with the dither");
}
