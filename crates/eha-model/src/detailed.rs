//! The detailed EHA model (paper sections 3-5, Fig. 4): the "real" actuator, faults included.
//!
//! Chain, one fixed explicit step at a time (the caller owns the loop, see [`crate::Actuator`]):
//! 1. servo-amplifier, sampled at `control_rate` with zero-order hold: ADC of the jack transducer (offset, seeded
//!    Gaussian noise, quantisation), proportional law `Cor = sat(GAP*(Com - XJ_meas), +/-rated)`, or the current
//!    commanded directly in open loop;
//! 2. torque motor `TM = GM*(Cor + null bias)`, less the feedback-spring torque `KSF*(XS_fb + XF)` where `XS_fb`
//!    is the spool position seen through the spring/spool backlash;
//! 3. first stage: second-order armature/flapper, hard stops +/-XFM;
//! 4. second stage: spool driven by the pilot pressure `PF = sat(GPF*(XF - ASV*DXS/GQF), +/-PF_max)`, Borello dry
//!    friction, hard stops +/-XSM;
//! 5. valve: `P12 = sat(GPe*(x_eff(XS) - AJ*DXJ/GQ), +/-PSR)` with `GPe = GP/(1 + GP*CLK/GQ)` (working flow and
//!    leakage), `x_eff` the metering opening with the rounded-corner underlap, supply that may vary in time;
//! 6. jack: `MJ*D2XJ = AJ*P12 - CJ*DXJ - FR - FF`, load-dependent Borello friction, ends of travel +/-XJM;
//! 7. spool LVDT sampled with the same ADC chain (offset, noise, quantisation).

use crate::error::ModelError;
use crate::faults::FaultLevels;
use crate::friction::{self, Friction, Mass};
use crate::params::{Effective, Params};
use crate::sequence::{Command, Input};
use crate::{Actuator, Outputs};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;

/// The state of the detailed model, SI units.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State {
    /// Simulated time, s.
    pub t: f64,
    /// Flapper-tip position XF, m.
    pub xf: f64,
    /// Flapper-tip velocity, m/s.
    pub vf: f64,
    /// Spool position XS, m.
    pub xs: f64,
    /// Spool velocity DXS, m/s.
    pub vs: f64,
    /// Spool position seen by the feedback spring through the backlash, m.
    pub xs_fb: f64,
    /// Jack position XJ, m.
    pub xj: f64,
    /// Jack velocity DXJ, m/s.
    pub vj: f64,
    /// Servovalve current held by the servo-amplifier, A.
    pub cor: f64,
    /// Last command (position m or current A).
    pub com: f64,
    /// Last spool LVDT sample, m.
    pub xs_meas: f64,
    /// Last jack transducer sample, m.
    pub xj_meas: f64,
}

#[derive(Debug, Clone, Copy)]
struct Adc {
    offset: f64,
    noise: f64,
    lsb: f64,
    range: f64,
}

impl Adc {
    fn new(offset: f64, noise: f64, range: f64, bits: f64) -> Self {
        Adc { offset, noise, lsb: 2.0 * range / 2f64.powf(bits), range }
    }

    #[inline]
    fn sample(&self, x: f64, z: f64) -> f64 {
        let v = x + self.offset + self.noise * z;
        ((v / self.lsb).round() * self.lsb).clamp(-self.range, self.range)
    }
}

/// The detailed model of one actuator with fixed fault levels.
#[derive(Debug, Clone)]
pub struct DetailedModel {
    p: Params,
    e: Effective,
    state: State,
    rng: Pcg64Mcg,
    steps_per_sample: u64,
    step_index: u64,
    /// Steps left until the next servo-amplifier sample.
    countdown: u64,
    /// External load held since the last sample, N (the check's set load times `load_gain`).
    load: f64,
    /// The set load held since the last sample, N.
    load_set: f64,
    /// This check's ratio of the applied load to the set one (`load_noise` scatter).
    load_gain: f64,
    /// Jack friction for that load.
    jack_friction: Friction,
    flapper: Mass,
    spool: Mass,
    jack: Mass,
    spool_friction: Friction,
    lvdt: Adc,
    jack_adc: Adc,
    half_backlash: f64,
    /// Supply ratio the valve coefficients below were computed for.
    supply_ratio: f64,
    gq: f64,
    gpe: f64,
    psr: f64,
    pf_max: f64,
}

impl DetailedModel {
    /// A model of the unit `p` with fault levels `faults`, sensor noise drawn from `noise_seed`, at rest at null.
    pub fn new(p: &Params, faults: &FaultLevels, noise_seed: u64) -> Result<Self, ModelError> {
        p.validate()?;
        let e = p.effective(faults);
        let dt = p.dt;
        let steps_per_sample = ((1.0 / (p.control_rate * dt)).round() as u64).max(1);
        let mut m = DetailedModel {
            flapper: Mass::new(p.jf, dt, p.cf, 0.0, p.xfm),
            spool: Mass::new(p.ms, dt, p.asv * p.asv * p.gpf / e.gqf, p.cs, p.xsm),
            jack: Mass::new(p.mj, dt, 0.0, p.cj, p.xjm),
            jack_friction: Friction::symmetric(e.fdj, e.fdj * p.fsd),
            load: 0.0,
            load_set: 0.0,
            load_gain: {
                // Its own stream, so that the sensor noise of a seed does not depend on the load's scatter.
                let z: f64 = StandardNormal.sample(&mut Pcg64Mcg::seed_from_u64(noise_seed ^ 0x10AD_5EED));
                1.0 + p.load_noise * z.clamp(-3.0, 3.0)
            },
            countdown: 0,
            spool_friction: Friction::symmetric(e.fds, e.fss),
            lvdt: Adc::new(p.lvdt_offset, p.lvdt_noise, p.lvdt_range, p.lvdt_bits),
            jack_adc: Adc::new(p.jack_offset, p.jack_noise, p.jack_range, p.jack_bits),
            half_backlash: 0.5 * p.backlash,
            p: p.clone(),
            e,
            state: State::default(),
            rng: Pcg64Mcg::seed_from_u64(noise_seed),
            steps_per_sample,
            step_index: 0,
            supply_ratio: f64::NAN,
            gq: 0.0,
            gpe: 0.0,
            psr: 0.0,
            pf_max: 0.0,
        };
        m.set_supply(1.0);
        Ok(m)
    }

    /// The current state.
    pub fn state(&self) -> &State {
        &self.state
    }

    /// The fault-adjusted coefficients in use.
    pub fn effective(&self) -> &Effective {
        &self.e
    }

    /// Places the jack at `xj` m, at rest (e.g. to start a test away from null).
    pub fn set_jack_position(&mut self, xj: f64) {
        self.state.xj = xj.clamp(-self.p.xjm, self.p.xjm);
        self.state.vj = 0.0;
    }

    fn set_supply(&mut self, ratio: f64) {
        self.supply_ratio = ratio;
        // Orifice flows scale with the square root of the pressure drop, pressure limits linearly.
        self.gq = self.p.gq * ratio.sqrt();
        self.psr = self.p.psr * ratio;
        self.pf_max = self.e.pf_max * ratio;
        let gp = self.e.gp * ratio.sqrt();
        self.gpe = gp / (1.0 + gp * self.p.clk / self.gq);
        self.jack.set_b(self.p.aj * self.p.aj * self.gpe / self.gq);
    }

    /// Metering opening with the rounded-corner underlap `u`: both edges meter inside +/-u.
    #[inline(always)]
    fn opening(xs: f64, u: f64) -> f64 {
        if xs.abs() < u {
            2.0 * xs
        } else {
            xs + u.copysign(xs)
        }
    }

    /// One servo-amplifier sample: hold the inputs, read both ADCs, update the control law.
    fn sample(&mut self, input: &Input) -> Result<(), ModelError> {
        let s = &self.state;
        if !(s.xf + s.vf + s.xs + s.vs + s.xj + s.vj).is_finite() {
            return Err(self.blow_up());
        }
        if input.supply_ratio != self.supply_ratio {
            self.set_supply(input.supply_ratio);
        }
        if input.load != self.load_set {
            self.load_set = input.load;
            self.load = input.load * self.load_gain;
            let p = &self.p;
            self.jack_friction = Friction::with_load(self.e.fdj, p.fsd, p.eta_opposing, p.eta_aiding, self.load);
        }
        let z1: f64 = StandardNormal.sample(&mut self.rng);
        let z2: f64 = StandardNormal.sample(&mut self.rng);
        let p = &self.p;
        let s = &mut self.state;
        s.xj_meas = self.jack_adc.sample(s.xj, z1);
        s.xs_meas = self.lvdt.sample(s.xs, z2);
        let (com, demand) = match input.command {
            Command::Position(com) => (com, p.gap * (com - s.xj_meas)),
            Command::Current(cur) => (cur, cur),
        };
        s.com = com;
        s.cor = (demand + input.dither).clamp(-p.rated_current, p.rated_current);
        Ok(())
    }

    /// Differential pressure across the jack for the current state, Pa.
    pub fn p12(&self) -> f64 {
        let s = &self.state;
        let x_eff = Self::opening(s.xs, self.e.underlap);
        (self.gpe * (x_eff - self.p.aj * s.vj / self.gq)).clamp(-self.psr, self.psr)
    }

    #[cold]
    fn blow_up(&self) -> ModelError {
        let s = &self.state;
        let (state, value) = [("xf", s.xf), ("vf", s.vf), ("xs", s.xs), ("vs", s.vs), ("xj", s.xj), ("vj", s.vj)]
            .into_iter()
            .find(|(_, v)| !v.is_finite())
            .unwrap_or(("cor", s.cor));
        ModelError::NonFinite { time_s: s.t, state, value, dt_s: self.p.dt }
    }
}

impl Actuator for DetailedModel {
    #[inline]
    fn step(&mut self, input: &Input) -> Result<(), ModelError> {
        // 1. Servo-amplifier: inputs, sensors and control law sampled with zero-order hold.
        if self.countdown == 0 {
            self.sample(input)?;
            self.countdown = self.steps_per_sample;
        }
        self.countdown -= 1;
        self.step_index += 1;
        let p = &self.p;
        let s = &mut self.state;

        // 2-3. Torque motor, feedback spring through the backlash, first stage (no friction, no saturation of
        // the drive: the flapper is stopped by its hard stops only).
        let gap = s.xs - s.xs_fb;
        if gap > self.half_backlash {
            s.xs_fb = s.xs - self.half_backlash;
        } else if gap < -self.half_backlash {
            s.xs_fb = s.xs + self.half_backlash;
        }
        let torque = self.e.gm * (s.cor + p.null_bias) - p.ksf * (s.xs_fb + s.xf) - p.kf * s.xf;
        let f = &self.flapper;
        let mut vf = f.free_velocity(s.vf, torque);
        let mut xf = s.xf + vf * f.dt;
        if xf.abs() >= f.x_max {
            xf = f.x_max.copysign(xf);
            vf = 0.0;
        }
        s.xf = xf;
        s.vf = vf;

        // 4. Spool: pilot pressure on the end areas, hydraulic damping from the pilot flow, dry friction.
        let f0 = p.asv * p.gpf * s.xf;
        friction::step(&mut s.xs, &mut s.vs, &self.spool, f0, p.asv * self.pf_max, 0.0, &self.spool_friction);

        // 5-6. Valve and jack.
        let x_eff = Self::opening(s.xs, self.e.underlap);
        let f0 = p.aj * self.gpe * x_eff;
        friction::step(&mut s.xj, &mut s.vj, &self.jack, f0, p.aj * self.psr, self.load, &self.jack_friction);
        s.t = self.step_index as f64 * p.dt;
        Ok(())
    }

    fn outputs(&self) -> Outputs {
        let s = &self.state;
        Outputs {
            t: s.t,
            com: s.com,
            cor: s.cor,
            xs: s.xs_meas,
            xj: s.xj_meas,
            xs_true: s.xs,
            xj_true: s.xj,
            xf: s.xf,
            p12: self.p12(),
        }
    }

    fn dt(&self) -> f64 {
        self.p.dt
    }

    fn reads_input_next_step(&self) -> bool {
        self.countdown == 0
    }

    fn input_period(&self) -> u64 {
        self.steps_per_sample
    }

    fn check_finite(&self) -> Result<(), ModelError> {
        let s = &self.state;
        if (s.xf + s.vf + s.xs + s.vs + s.xj + s.vj).is_finite() {
            Ok(())
        } else {
            Err(self.blow_up())
        }
    }
}
