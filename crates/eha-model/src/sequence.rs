//! Preflight test sequences as data: what either model (and later the nodes) runs.
//!
//! A [`TestSequence`] turns simulated time into the model [`Input`] (command, load, supply pressure). The
//! paper's preflight checks are the closed-loop position step, the open-loop current step and the open-loop
//! current sine; ramps and closed-loop sines serve the model's validation (paper Figs 8, 11, 12).

use crate::error::ModelError;
use serde::Deserialize;
use std::f64::consts::TAU;

/// What the servo-amplifier is asked to do at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Closed loop: commanded jack position, m.
    Position(f64),
    /// Open loop: servovalve current commanded directly, A.
    Current(f64),
}

/// The inputs of one integration step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Input {
    /// Position or current command.
    pub command: Command,
    /// External load FR on the jack, N (positive opposes positive motion).
    pub load: f64,
    /// Supply pressure as a fraction of the unit's nominal PSR, dimensionless (1 = nominal).
    pub supply_ratio: f64,
    /// Dither current added to the servo-amplifier's demand, A (0 without dither).
    pub dither: f64,
}

/// The shape of a test's command.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Excitation {
    /// Closed-loop position step of `amplitude` m at `start` s.
    Step {
        /// Step height, m.
        amplitude: f64,
    },
    /// Closed-loop ramp at `slope` m/s from `start` until the position reaches `amplitude` m, then held.
    Ramp {
        /// Ramp rate, m/s (sign gives direction).
        slope: f64,
        /// Final position, m (magnitude).
        amplitude: f64,
    },
    /// Closed-loop position sine, `amplitude` m at `frequency` Hz.
    Sine {
        /// Amplitude, m.
        amplitude: f64,
        /// Frequency, Hz.
        frequency: f64,
    },
    /// Open-loop current step of `amplitude` A.
    OlStep {
        /// Current step, A.
        amplitude: f64,
    },
    /// Open-loop current sine, `amplitude` A at `frequency` Hz.
    OlSine {
        /// Current amplitude, A.
        amplitude: f64,
        /// Frequency, Hz.
        frequency: f64,
    },
}

/// Supply pressure over time.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Supply {
    /// Mean supply as a fraction of nominal, dimensionless.
    pub mean: f64,
    /// Ripple amplitude as a fraction of nominal, dimensionless.
    pub ripple: f64,
    /// Ripple frequency, Hz.
    pub ripple_frequency: f64,
}

/// A dither current added to the servo-amplifier's output during a test, as servo-amplifiers do to keep the spool
/// from sticking on its friction at small, slow commands.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dither {
    /// Amplitude, A (0: no dither).
    pub amplitude: f64,
    /// Frequency, Hz.
    pub frequency: f64,
}

impl Dither {
    /// The dither current at time `t` s, A.
    #[inline]
    pub fn at(&self, t: f64) -> f64 {
        if self.amplitude == 0.0 {
            0.0
        } else {
            self.amplitude * (TAU * self.frequency * t).sin()
        }
    }
}

impl Default for Supply {
    fn default() -> Self {
        Supply { mean: 1.0, ripple: 0.0, ripple_frequency: 0.0 }
    }
}

/// One test: an excitation, when it starts, how long the test lasts, and its boundary conditions.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TestSequence {
    /// The command shape.
    pub excitation: Excitation,
    /// Time at which the excitation starts, s (before it: zero command).
    #[serde(default)]
    pub start: f64,
    /// Total duration of the test, s.
    pub duration: f64,
    /// Constant external load, N (preflight checks run unloaded: 0).
    #[serde(default)]
    pub load: f64,
    /// Supply pressure profile.
    #[serde(default)]
    pub supply: Supply,
    /// Null trim added to open-loop current commands, A: the current that held the jack still in closed loop just
    /// before the open-loop checks, so that they excite the valve around its real hydraulic null (0 for the
    /// monitoring model, which has no null bias).
    #[serde(default)]
    pub trim: f64,
    /// Dither current over the whole test (none by default).
    #[serde(default)]
    pub dither: Dither,
}

impl TestSequence {
    /// A sequence with zero load, nominal supply and the excitation starting at t = 0.
    pub fn new(excitation: Excitation, duration: f64) -> Self {
        TestSequence {
            excitation,
            start: 0.0,
            duration,
            load: 0.0,
            supply: Supply::default(),
            trim: 0.0,
            dither: Dither::default(),
        }
    }

    /// The paper's closed-loop step: 5 mm, no load, 0.5 s.
    pub fn default_step() -> Self {
        TestSequence::new(Excitation::Step { amplitude: 5e-3 }, 0.5)
    }

    /// Open-loop current step: 5 mA (5 % of rated), 0.5 s.
    pub fn default_ol_step() -> Self {
        TestSequence::new(Excitation::OlStep { amplitude: 5e-3 }, 0.5)
    }

    /// The paper's open-loop current sine: 5 mA at `frequency` Hz for `cycles` whole periods.
    pub fn ol_sine(frequency: f64, cycles: f64) -> Self {
        TestSequence::new(Excitation::OlSine { amplitude: 5e-3, frequency }, cycles / frequency)
    }

    /// Checks that every number is finite and in range, naming the offending field.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field: &str, value: f64, reason: &str| {
            Err(ModelError::OutOfRange { field: field.into(), value, reason: reason.into() })
        };
        if !(self.duration > 0.0 && self.duration.is_finite()) {
            return bad("duration", self.duration, "must be > 0");
        }
        if !(self.start >= 0.0 && self.start.is_finite()) {
            return bad("start", self.start, "must be >= 0");
        }
        if !self.load.is_finite() {
            return bad("load", self.load, "must be finite");
        }
        if !self.trim.is_finite() {
            return bad("trim", self.trim, "must be finite");
        }
        let d = self.dither;
        if !(d.amplitude >= 0.0 && d.amplitude.is_finite()) {
            return bad("dither.amplitude", d.amplitude, "must be >= 0");
        }
        if d.amplitude > 0.0 && !(d.frequency > 0.0 && d.frequency.is_finite()) {
            return bad("dither.frequency", d.frequency, "must be > 0 with a dither");
        }
        let s = self.supply;
        if !(s.mean > 0.0 && s.ripple >= 0.0 && s.ripple < s.mean && s.ripple_frequency >= 0.0) {
            return bad("supply.ripple", s.ripple, "need mean > 0, 0 <= ripple < mean, frequency >= 0");
        }
        let (amplitude, frequency, slope) = match self.excitation {
            Excitation::Step { amplitude } | Excitation::OlStep { amplitude } => (amplitude, 1.0, 1.0),
            Excitation::Sine { amplitude, frequency } | Excitation::OlSine { amplitude, frequency } => {
                (amplitude, frequency, 1.0)
            }
            Excitation::Ramp { slope, amplitude } => (amplitude, 1.0, slope),
        };
        if !amplitude.is_finite() {
            return bad("amplitude", amplitude, "must be finite");
        }
        if !(frequency > 0.0 && frequency.is_finite()) {
            return bad("frequency", frequency, "must be > 0");
        }
        if !(slope != 0.0 && slope.is_finite()) {
            return bad("slope", slope, "must be non-zero");
        }
        Ok(())
    }

    /// True when the servo-amplifier runs open loop (current commanded directly).
    pub fn is_open_loop(&self) -> bool {
        matches!(self.excitation, Excitation::OlStep { .. } | Excitation::OlSine { .. })
    }

    /// The model input at time `t` s.
    #[inline]
    pub fn input_at(&self, t: f64) -> Input {
        let tau = t - self.start;
        let on = tau >= 0.0;
        let command = match self.excitation {
            Excitation::Step { amplitude } => Command::Position(if on { amplitude } else { 0.0 }),
            Excitation::Ramp { slope, amplitude } => {
                let x = if on { (slope * tau).clamp(-amplitude.abs(), amplitude.abs()) } else { 0.0 };
                Command::Position(x)
            }
            Excitation::Sine { amplitude, frequency } => {
                Command::Position(if on { amplitude * (TAU * frequency * tau).sin() } else { 0.0 })
            }
            Excitation::OlStep { amplitude } => Command::Current(self.trim + if on { amplitude } else { 0.0 }),
            Excitation::OlSine { amplitude, frequency } => {
                Command::Current(self.trim + if on { amplitude * (TAU * frequency * tau).sin() } else { 0.0 })
            }
        };
        let s = self.supply;
        let supply_ratio =
            if s.ripple == 0.0 { s.mean } else { s.mean + s.ripple * (TAU * s.ripple_frequency * t).sin() };
        Input { command, load: self.load, supply_ratio, dither: self.dither.at(t) }
    }
}

/// Evaluates a [`TestSequence`] at evenly spaced times `t0 + n*spacing` without a `sin` per call: each sinusoid is
/// a unit phasor rotated by its phase increment, resynchronised exactly every [`InputCursor::RESYNC`] calls.
#[derive(Debug, Clone)]
pub struct InputCursor {
    seq: TestSequence,
    t0: f64,
    spacing: f64,
    n: u64,
    /// (cos, sin) of the excitation phase and of its increment.
    exc: (f64, f64),
    exc_step: (f64, f64),
    /// (cos, sin) of the supply ripple phase and of its increment.
    sup: (f64, f64),
    sup_step: (f64, f64),
    /// (cos, sin) of the dither phase and of its increment.
    dit: (f64, f64),
    dit_step: (f64, f64),
}

impl InputCursor {
    /// Calls between exact resynchronisations of the phasors.
    pub const RESYNC: u64 = 1024;

    /// Angular frequencies of the excitation, the supply ripple and the dither, rad/s.
    fn omegas(seq: &TestSequence) -> (f64, f64, f64) {
        let exc = match seq.excitation {
            Excitation::Sine { frequency, .. } | Excitation::OlSine { frequency, .. } => TAU * frequency,
            _ => 0.0,
        };
        (exc, TAU * seq.supply.ripple_frequency, TAU * seq.dither.frequency)
    }

    fn new(seq: &TestSequence, t0: f64, spacing: f64) -> Self {
        let (we, ws, wd) = Self::omegas(seq);
        let mut c = InputCursor {
            seq: *seq,
            t0,
            spacing,
            n: 0,
            exc: (1.0, 0.0),
            exc_step: ((we * spacing).cos(), (we * spacing).sin()),
            sup: (1.0, 0.0),
            sup_step: ((ws * spacing).cos(), (ws * spacing).sin()),
            dit: (1.0, 0.0),
            dit_step: ((wd * spacing).cos(), (wd * spacing).sin()),
        };
        c.resync();
        c
    }

    fn resync(&mut self) {
        let (we, ws, wd) = Self::omegas(&self.seq);
        let t = self.t0 + self.n as f64 * self.spacing;
        let pe = we * (t - self.seq.start);
        let (ps, pd) = (ws * t, wd * t);
        self.exc = (pe.cos(), pe.sin());
        self.sup = (ps.cos(), ps.sin());
        self.dit = (pd.cos(), pd.sin());
    }

    /// The input at the current time, then advances by one spacing.
    #[inline]
    pub fn next_input(&mut self) -> Input {
        if self.n.is_multiple_of(Self::RESYNC) && self.n > 0 {
            self.resync();
        }
        let t = self.t0 + self.n as f64 * self.spacing;
        let on = t >= self.seq.start;
        let sin_exc = self.exc.1;
        let command = match self.seq.excitation {
            Excitation::Sine { amplitude, .. } => Command::Position(if on { amplitude * sin_exc } else { 0.0 }),
            Excitation::OlSine { amplitude, .. } => {
                Command::Current(self.seq.trim + if on { amplitude * sin_exc } else { 0.0 })
            }
            _ => self.seq.input_at(t).command,
        };
        let s = self.seq.supply;
        let supply_ratio = if s.ripple == 0.0 { s.mean } else { s.mean + s.ripple * self.sup.1 };
        let dither = self.seq.dither.amplitude * self.dit.1;
        let rot = |(c, s): (f64, f64), (dc, ds): (f64, f64)| (c * dc - s * ds, s * dc + c * ds);
        self.exc = rot(self.exc, self.exc_step);
        self.sup = rot(self.sup, self.sup_step);
        self.dit = rot(self.dit, self.dit_step);
        self.n += 1;
        Input { command, load: self.seq.load, supply_ratio, dither }
    }
}

impl TestSequence {
    /// A cursor over the inputs at `t0 + n*spacing` s.
    pub fn cursor(&self, t0: f64, spacing: f64) -> InputCursor {
        InputCursor::new(self, t0, spacing)
    }
}

/// A full preflight check: the three checks the paper's precursors need.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Preflight {
    /// Closed-loop position step (FFT precursor).
    pub step: TestSequence,
    /// Open-loop current step (correlation coefficient C).
    pub ol_step: TestSequence,
    /// Open-loop current sines at several frequencies (correlation function E(tau)).
    pub ol_sines: Vec<TestSequence>,
    /// Closed-loop ramps (beyond the paper: the jack-friction signature of its Fig. 12, and the near-null flow
    /// gain); may be empty.
    #[serde(default)]
    pub ramps: Vec<TestSequence>,
}

/// The embedded `configs/preflight.toml`.
pub const PREFLIGHT_TOML: &str = include_str!("../../../configs/preflight.toml");

impl Preflight {
    /// Parses a preflight definition (format of `configs/preflight.toml`) and validates every test.
    pub fn from_toml_str(text: &str) -> Result<Self, ModelError> {
        let p: Preflight = toml::from_str(text).map_err(|e| ModelError::Toml { message: e.to_string() })?;
        p.validate()?;
        Ok(p)
    }

    /// Checks each test, and that each is of the kind its slot needs.
    pub fn validate(&self) -> Result<(), ModelError> {
        let kind = |field: &str, ok: bool| {
            if ok {
                Ok(())
            } else {
                Err(ModelError::MalformedField {
                    field: field.into(),
                    reason: "wrong excitation kind for this check".into(),
                })
            }
        };
        self.step.validate()?;
        kind("step", matches!(self.step.excitation, Excitation::Step { .. }))?;
        self.ol_step.validate()?;
        kind("ol_step", matches!(self.ol_step.excitation, Excitation::OlStep { .. }))?;
        if self.ol_sines.is_empty() {
            return Err(ModelError::MissingField { field: "ol_sines".into() });
        }
        for s in &self.ol_sines {
            s.validate()?;
            kind("ol_sines", matches!(s.excitation, Excitation::OlSine { .. }))?;
        }
        for r in &self.ramps {
            r.validate()?;
            kind("ramps", matches!(r.excitation, Excitation::Ramp { .. }))?;
        }
        Ok(())
    }
}

impl Default for Preflight {
    fn default() -> Self {
        Preflight::from_toml_str(PREFLIGHT_TOML).expect("embedded configs/preflight.toml is valid")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_is_rate_limited_then_held() {
        let s = TestSequence::new(Excitation::Ramp { slope: 0.01, amplitude: 0.002 }, 1.0);
        assert_eq!(s.input_at(0.1).command, Command::Position(0.001));
        assert_eq!(s.input_at(0.5).command, Command::Position(0.002));
    }

    #[test]
    fn cursor_matches_direct_evaluation() {
        let mut s = TestSequence::new(Excitation::OlSine { amplitude: 5e-3, frequency: 7.0 }, 2.0);
        s.start = 0.013;
        s.trim = 1e-4;
        s.supply = Supply { mean: 1.0, ripple: 0.05, ripple_frequency: 400.0 };
        let mut c = s.cursor(0.0, 1e-4);
        for n in 0..20_000u64 {
            let (a, b) = (c.next_input(), s.input_at(n as f64 * 1e-4));
            let (Command::Current(x), Command::Current(y)) = (a.command, b.command) else { panic!() };
            assert!((x - y).abs() < 1e-12 && (a.supply_ratio - b.supply_ratio).abs() < 1e-12, "n = {n}");
        }
    }

    #[test]
    fn validation_names_the_field() {
        let mut s = TestSequence::default_step();
        s.duration = 0.0;
        assert!(matches!(s.validate(), Err(ModelError::OutOfRange { field, .. }) if field == "duration"));
        let s = TestSequence::new(Excitation::OlSine { amplitude: 5e-3, frequency: -1.0 }, 1.0);
        assert!(matches!(s.validate(), Err(ModelError::OutOfRange { field, .. }) if field == "frequency"));
        let mut s = TestSequence::default_step();
        s.dither = Dither { amplitude: -1e-3, frequency: 250.0 };
        assert!(matches!(s.validate(), Err(ModelError::OutOfRange { field, .. }) if field == "dither.amplitude"));
        s.dither = Dither { amplitude: 1e-3, frequency: 0.0 };
        assert!(matches!(s.validate(), Err(ModelError::OutOfRange { field, .. }) if field == "dither.frequency"));
        s.dither = Dither { amplitude: 0.0, frequency: 0.0 };
        assert!(s.validate().is_ok(), "no dither, no frequency needed");
    }

    #[test]
    fn dither_is_added_to_the_inputs_on_and_off_the_cursor() {
        let mut s = TestSequence::new(Excitation::Ramp { slope: 3e-4, amplitude: 2e-4 }, 1.0);
        s.dither = Dither { amplitude: 8e-3, frequency: 250.0 };
        assert!((s.input_at(0.001).dither - 8e-3).abs() < 1e-12, "a quarter period in: the peak");
        let mut c = s.cursor(0.0, 1e-4);
        for n in 0..5_000u64 {
            assert!((c.next_input().dither - s.input_at(n as f64 * 1e-4).dither).abs() < 1e-12, "n = {n}");
        }
    }

    #[test]
    fn embedded_preflight_is_the_papers() {
        let p = Preflight::default();
        assert_eq!(p.step.excitation, Excitation::Step { amplitude: 5e-3 });
        assert!(p.ol_sines.iter().any(|s| s.excitation == Excitation::OlSine { amplitude: 5e-3, frequency: 5.0 }));
    }
}
