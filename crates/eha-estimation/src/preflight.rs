//! Running a preflight check sequence on a unit and on the monitoring model.

use crate::error::EstimationError;
use eha_model::{simulate, DetailedModel, FaultLevels, MonitorModel, Params, Preflight, TestSequence, Trace};

/// Output rate of the preflight recordings the precursors are computed from, Hz.
pub const PREFLIGHT_RATE: f64 = 2000.0;

/// The responses to one preflight: one trace per check, in the order step, open-loop step, open-loop sines.
#[derive(Debug, Clone, PartialEq)]
pub struct PreflightTraces {
    /// Closed-loop position step.
    pub step: Trace,
    /// Open-loop current step.
    pub ol_step: Trace,
    /// Open-loop current sines, with their frequency in Hz.
    pub ol_sines: Vec<(f64, Trace)>,
    /// Closed-loop ramps, each with what tells it from the others.
    pub ramps: Vec<(Ramp, Trace)>,
}

/// What tells a ramp check from another: its slope, the external load on the jack and the supply pressure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ramp {
    /// Command slope, m/s.
    pub slope: f64,
    /// External load on the jack, N (positive opposes positive motion).
    pub load: f64,
    /// Mean supply pressure as a fraction of the unit's nominal, dimensionless (1 = nominal).
    pub supply: f64,
}

impl Ramp {
    /// The ramp of the check `seq` (which must be a ramp: `Preflight::validate` checks the kind).
    pub fn of(seq: &TestSequence) -> Ramp {
        Ramp { slope: ramp_slope(seq), load: seq.load, supply: seq.supply.mean }
    }
}

fn sine_frequency(seq: &TestSequence) -> f64 {
    match seq.excitation {
        eha_model::Excitation::OlSine { frequency, .. } => frequency,
        _ => unreachable!("Preflight::validate checks the kind of each open-loop sine"),
    }
}

fn ramp_slope(seq: &TestSequence) -> f64 {
    match seq.excitation {
        eha_model::Excitation::Ramp { slope, .. } => slope,
        _ => unreachable!("Preflight::validate checks the kind of each ramp"),
    }
}

/// Duration of the closed-loop hold at null that measures the null trim before the open-loop checks, s.
pub const TRIM_HOLD_S: f64 = 0.3;

/// Runs `preflight` on the detailed model of `unit` with `faults`, sensor noise from `noise_seed`.
///
/// Each check starts from rest at null (the sequence re-centres the actuator between checks). Before the open-loop
/// checks the actuator is held at null in closed loop for [`TRIM_HOLD_S`]; the mean current over the second half of
/// the hold is the null trim added to the open-loop commands, as a servo-amplifier does when it switches to open
/// loop, so that a unit's null bias does not masquerade as a fault.
pub fn run_unit(
    unit: &Params,
    faults: &FaultLevels,
    noise_seed: u64,
    preflight: &Preflight,
) -> Result<PreflightTraces, EstimationError> {
    let check = |k: u64, seq: &TestSequence| -> Result<Trace, EstimationError> {
        let mut m = DetailedModel::new(unit, faults, noise_seed.wrapping_mul(31).wrapping_add(k))?;
        Ok(simulate(&mut m, seq, PREFLIGHT_RATE)?)
    };
    let hold = check(99, &TestSequence::new(eha_model::Excitation::Step { amplitude: 0.0 }, TRIM_HOLD_S))?;
    let half = hold.len() / 2;
    let trim = hold.cor[half..].iter().sum::<f64>() / (hold.len() - half) as f64;
    let check = |k: u64, seq: &TestSequence| {
        let mut seq = *seq;
        seq.trim += trim;
        check(k, &seq)
    };
    Ok(PreflightTraces {
        step: check(0, &preflight.step)?,
        ol_step: check(1, &preflight.ol_step)?,
        ol_sines: preflight
            .ol_sines
            .iter()
            .enumerate()
            .map(|(i, s)| Ok((sine_frequency(s), check(2 + i as u64, s)?)))
            .collect::<Result<_, EstimationError>>()?,
        ramps: preflight
            .ramps
            .iter()
            .enumerate()
            .map(|(i, r)| Ok((Ramp::of(r), check(50 + i as u64, r)?)))
            .collect::<Result<_, EstimationError>>()?,
    })
}

/// Runs `preflight` on the monitoring model of the nominal actuator `nominal`: the expected responses.
pub fn run_monitor(nominal: &Params, preflight: &Preflight) -> Result<PreflightTraces, EstimationError> {
    let check = |seq: &TestSequence| -> Result<Trace, EstimationError> {
        Ok(simulate(&mut MonitorModel::nominal(nominal), seq, PREFLIGHT_RATE)?)
    };
    Ok(PreflightTraces {
        step: check(&preflight.step)?,
        ol_step: check(&preflight.ol_step)?,
        ol_sines: preflight
            .ol_sines
            .iter()
            .map(|s| Ok((sine_frequency(s), check(s)?)))
            .collect::<Result<_, EstimationError>>()?,
        ramps: preflight.ramps.iter().map(|r| Ok((Ramp::of(r), check(r)?))).collect::<Result<_, EstimationError>>()?,
    })
}
