//! The monitoring model (paper section 6, Fig. 5): a simplified nominal actuator with the same logical structure.
//!
//! Simplifications with respect to [`crate::DetailedModel`], each cheaper and each deliberate:
//! - no dry friction (spool or jack), no backlash, no sensor offset, noise or ADC, continuous control law;
//! - first stage reduced to first order: the flapper inertia is neglected, `XF` relaxes with time constant
//!   `CF/(KF+KSF)` towards the torque balance, hard stops kept;
//! - spool mass neglected: `DXS = GQF*XF/ASV` (the pilot flow fills the spool end chamber), hard stops kept;
//! - faults never applied: it is the nominal actuator, whatever the unit's condition;
//! - a 10x larger default step (1e-4 s): with the stiff spool and flapper dynamics gone, nothing needs 1e-5 s.
//!
//! Its nominal step response is therefore close to the detailed one but not identical (paper Fig. 6): the
//! neglected spool friction and nonlinearities delay the real actuator slightly.

use crate::error::ModelError;
use crate::params::Params;
use crate::sequence::{Command, Input};
use crate::{Actuator, Outputs};

/// Default integration step of the monitoring model, s.
pub const MONITOR_DT: f64 = 1e-4;

/// The nominal, simplified model.
#[derive(Debug, Clone)]
pub struct MonitorModel {
    p: Params,
    dt: f64,
    step_index: u64,
    /// 1 - exp(-dt/tau_f): exact discretisation of the first-order first stage.
    alpha_f: f64,
    /// GM/(KF+KSF), m/A, and KSF/(KF+KSF): the first stage's torque balance.
    xf_per_amp: f64,
    xf_per_xs: f64,
    /// dt*GQF/ASV: spool travel per step per unit flapper opening.
    xs_gain: f64,
    /// Valve and jack coefficients at nominal supply (see [`Actuator::step`] for the supply scaling).
    gpe: f64,
    k: f64,
    inv_unsat: f64,
    inv_sat: f64,
    b: f64,
    t: f64,
    xf: f64,
    xs: f64,
    xj: f64,
    vj: f64,
    cor: f64,
    com: f64,
    supply_ratio: f64,
}

impl MonitorModel {
    /// The monitoring model of the nominal unit `p` (faults, variability draws, noise ignored), step `dt` s.
    pub fn new(p: &Params, dt: f64) -> Result<Self, ModelError> {
        if !(dt > 0.0 && dt <= 1e-3) {
            return Err(ModelError::OutOfRange {
                field: "dt".into(),
                value: dt,
                reason: "must be in (0, 1e-3] s".into(),
            });
        }
        let tau_f = p.cf / (p.kf + p.ksf);
        let gpe = p.gp / (1.0 + p.gp * p.clk / p.gq);
        let b = p.aj * p.aj * gpe / p.gq;
        let k = dt / p.mj;
        Ok(MonitorModel {
            p: p.clone(),
            dt,
            step_index: 0,
            alpha_f: 1.0 - (-dt / tau_f).exp(),
            xf_per_amp: p.gm / (p.kf + p.ksf),
            xf_per_xs: p.ksf / (p.kf + p.ksf),
            xs_gain: dt * p.gqf / p.asv,
            gpe,
            k,
            inv_unsat: 1.0 / (1.0 + k * (b + p.cj)),
            inv_sat: 1.0 / (1.0 + k * p.cj),
            b,
            t: 0.0,
            xf: 0.0,
            xs: 0.0,
            xj: 0.0,
            vj: 0.0,
            cor: 0.0,
            com: 0.0,
            supply_ratio: 1.0,
        })
    }

    /// With the default step [`MONITOR_DT`].
    pub fn nominal(p: &Params) -> Self {
        MonitorModel::new(p, MONITOR_DT).expect("default monitor step is valid")
    }

    fn p12(&self) -> f64 {
        let r = self.supply_ratio;
        let psr = self.p.psr * r;
        (self.gpe * (self.xs - self.p.aj * self.vj / self.p.gq)).clamp(-psr, psr)
    }
}

impl Actuator for MonitorModel {
    /// One step. The supply pressure only scales the pressure limit (linearised: the flow and pressure gains are
    /// taken at the nominal supply, a second-order effect for the few-percent variations of a healthy supply).
    #[inline]
    fn step(&mut self, input: &Input) -> Result<(), ModelError> {
        let p = &self.p;
        let (com, demand) = match input.command {
            Command::Position(com) => (com, p.gap * (com - self.xj)),
            Command::Current(cur) => (cur, cur),
        };
        self.com = com;
        self.cor = (demand + input.dither).clamp(-p.rated_current, p.rated_current);
        self.supply_ratio = input.supply_ratio;

        let xf_eq = self.xf_per_amp * self.cor - self.xf_per_xs * self.xs;
        self.xf = (self.xf + self.alpha_f * (xf_eq - self.xf)).clamp(-p.xfm, p.xfm);
        self.xs = (self.xs + self.xs_gain * self.xf).clamp(-p.xsm, p.xsm);

        // Jack with the pressure damping integrated implicitly (see crate::friction), viscous friction only.
        let f0 = p.aj * self.gpe * self.xs;
        let fmax = p.aj * p.psr * input.supply_ratio;
        let mut v = (self.vj + self.k * (f0 - input.load)) * self.inv_unsat;
        let drive = f0 - self.b * v;
        if drive.abs() > fmax {
            v = (self.vj + self.k * (fmax.copysign(drive) - input.load)) * self.inv_sat;
        }
        let mut x = self.xj + v * self.dt;
        if x.abs() >= p.xjm {
            x = p.xjm.copysign(x);
            v = 0.0;
        }
        self.xj = x;
        self.vj = v;
        self.step_index += 1;
        self.t = self.step_index as f64 * self.dt;
        Ok(())
    }

    fn outputs(&self) -> Outputs {
        Outputs {
            t: self.t,
            com: self.com,
            cor: self.cor,
            xs: self.xs,
            xj: self.xj,
            xs_true: self.xs,
            xj_true: self.xj,
            xf: self.xf,
            p12: self.p12(),
        }
    }

    fn dt(&self) -> f64 {
        self.dt
    }

    fn check_finite(&self) -> Result<(), ModelError> {
        for (state, value) in [("xf", self.xf), ("xs", self.xs), ("xj", self.xj), ("vj", self.vj)] {
            if !value.is_finite() {
                return Err(ModelError::NonFinite { time_s: self.t, state, value, dt_s: self.dt });
            }
        }
        Ok(())
    }
}
