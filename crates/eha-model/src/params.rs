//! Parameter sets: nominal physics, fault mapping and unit-to-unit variability.
//!
//! The values live in `configs/*.toml`, one `{ value, unit, source }` entry per parameter. The files are embedded
//! as the built-in defaults; other files can be parsed from text with the `from_toml_str` constructors (this crate
//! does no I/O). Every unit string is checked against the unit the model expects, every unknown key is rejected.

use crate::error::ModelError;
use crate::faults::{Fault, FaultLevels};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

/// The embedded `configs/nominal.toml`.
pub const NOMINAL_TOML: &str = include_str!("../../../configs/nominal.toml");
/// The embedded `configs/faults.toml`.
pub const FAULTS_TOML: &str = include_str!("../../../configs/faults.toml");
/// The embedded `configs/variability.toml`.
pub const VARIABILITY_TOML: &str = include_str!("../../../configs/variability.toml");

/// Physical parameters of one actuator, SI units throughout (the unit is in each field's doc).
///
/// Symbols follow the paper's table (GAP, GM, KSF, ...). Torques of the first stage are expressed per unit of
/// flapper-tip or spool displacement, hence stiffnesses in N (= N*m/m) as in the reference model [S8].
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// Integration step, s.
    pub dt: f64,
    /// Sample rate of the servo-amplifier (sensor ADC and control law, zero-order hold), Hz.
    pub control_rate: f64,
    /// Proportional gain of the position loop GAP, A/m.
    pub gap: f64,
    /// Rated (saturation) current of the servo-amplifier, A.
    pub rated_current: f64,
    /// Torque-motor gain GM, N*m/A.
    pub gm: f64,
    /// Servovalve null bias: a current offset added to the command, A (0 on the nominal unit).
    pub null_bias: f64,
    /// Armature/flapper inertia JF, kg*m (torque per flapper-tip acceleration).
    pub jf: f64,
    /// Flapper damping CF, N*s (torque per flapper-tip velocity).
    pub cf: f64,
    /// Flapper stiffness KF, N (torque per flapper-tip displacement).
    pub kf: f64,
    /// Feedback-spring stiffness KSF, N (torque per unit displacement).
    pub ksf: f64,
    /// Flapper half stroke XFM, m.
    pub xfm: f64,
    /// First-stage flow gain GQF, m^2/s.
    pub gqf: f64,
    /// First-stage pressure gain GPF, Pa/m.
    pub gpf: f64,
    /// Total backlash between feedback spring and spool, m.
    pub backlash: f64,
    /// Spool mass, kg.
    pub ms: f64,
    /// Spool viscous damping, N*s/m.
    pub cs: f64,
    /// Spool end area ASV, m^2.
    pub asv: f64,
    /// Spool half stroke XSM, m.
    pub xsm: f64,
    /// Spool dynamic (Coulomb) friction, N.
    pub fds: f64,
    /// Spool static friction, N.
    pub fss: f64,
    /// Valve flow gain GQ at the nominal supply, m^2/s.
    pub gq: f64,
    /// Valve null pressure gain GP of a new valve, Pa/m.
    pub gp: f64,
    /// Nominal supply minus return pressure PSR, Pa.
    pub psr: f64,
    /// Cross-piston leakage coefficient, m^3/(s*Pa).
    pub clk: f64,
    /// Spool-sleeve radial clearance of a new valve, m.
    pub radial_clearance: f64,
    /// Land corner radius of a new valve, m.
    pub corner_radius: f64,
    /// Jack piston area AJ, m^2.
    pub aj: f64,
    /// Equivalent moving mass MJ (surface and rod), kg.
    pub mj: f64,
    /// Jack viscous coefficient CJ, N*s/m.
    pub cj: f64,
    /// Jack load-independent dynamic friction FDJ, N.
    pub fdj: f64,
    /// Static/dynamic friction ratio FSD of the jack, dimensionless.
    pub fsd: f64,
    /// Efficiency against an opposing load, in (0, 1].
    pub eta_opposing: f64,
    /// Efficiency with an aiding load, in (0, 1] (reversible transmission).
    pub eta_aiding: f64,
    /// Jack half stroke XJM, m.
    pub xjm: f64,
    /// Spool LVDT offset, m.
    pub lvdt_offset: f64,
    /// Spool LVDT noise standard deviation, m.
    pub lvdt_noise: f64,
    /// Spool LVDT ADC full scale (+/-), m.
    pub lvdt_range: f64,
    /// Spool LVDT ADC resolution, bits.
    pub lvdt_bits: f64,
    /// Jack transducer offset, m.
    pub jack_offset: f64,
    /// Jack transducer noise standard deviation, m.
    pub jack_noise: f64,
    /// Jack ADC full scale (+/-), m.
    pub jack_range: f64,
    /// Jack ADC resolution, bits.
    pub jack_bits: f64,
    /// Scatter of the external load a check applies (the set force of whatever holds the surface), relative
    /// standard deviation, drawn per check.
    pub load_noise: f64,
    /// Level-1 values of the six faults.
    pub faults: FaultMapping,
}

/// How each fault level maps onto the physics: the value each parameter takes at level 1 (linear in between).
///
/// The two frictions and the corner radius reach an absolute value at level 1 (a maintenance limit in newtons or
/// metres, the same for every unit), from the unit's own value at level 0. The other three scale the unit's own
/// parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultMapping {
    /// Spool dynamic friction at level 1, N (the static friction keeps the unit's static/dynamic ratio).
    pub spool_friction_level_one: f64,
    /// Jack load-independent dynamic friction at level 1, N.
    pub jack_friction_level_one: f64,
    /// Radial clearance multiplier at level 1, dimensionless.
    pub radial_clearance_factor: f64,
    /// Land corner radius at level 1, m.
    pub corner_radius_level_one: f64,
    /// Fraction of torque-motor gain lost at level 1, dimensionless.
    pub torque_motor_loss: f64,
    /// Filter clogging coefficient Kintas at level 1, dimensionless.
    pub filter_kintas: f64,
}

/// Standard deviations of the unit-to-unit variability of healthy actuators.
#[derive(Debug, Clone, PartialEq)]
pub struct Tolerances {
    /// Relative sigma of GM.
    pub gm: f64,
    /// Relative sigma of KSF.
    pub ksf: f64,
    /// Relative sigma of KF.
    pub kf: f64,
    /// Relative sigma of GQF.
    pub gqf: f64,
    /// Relative sigma of GQ.
    pub gq: f64,
    /// Relative sigma of GP.
    pub gp: f64,
    /// Relative sigma of the spool friction.
    pub spool_friction: f64,
    /// Relative sigma of the jack friction.
    pub jack_friction: f64,
    /// Relative sigma of the supply pressure.
    pub supply: f64,
    /// Relative sigma of the moving mass.
    pub mj: f64,
    /// Sigma of the servovalve null bias, A.
    pub null_bias: f64,
    /// Sigma of the LVDT offset, m.
    pub lvdt_offset: f64,
    /// Sigma of the jack transducer offset, m.
    pub jack_offset: f64,
}

#[derive(Clone, Copy)]
pub(crate) enum Range {
    Positive,
    NonNegative,
    Any,
    AtLeastOne,
    Fraction,
    Bits,
}

impl Range {
    fn check(self, field: &str, v: f64) -> Result<(), ModelError> {
        let (ok, reason) = match self {
            Range::Positive => (v > 0.0, "must be > 0"),
            Range::NonNegative => (v >= 0.0, "must be >= 0"),
            Range::Any => (true, ""),
            Range::AtLeastOne => (v >= 1.0, "must be >= 1"),
            Range::Fraction => (v > 0.0 && v <= 1.0, "must be in (0, 1]"),
            Range::Bits => ((1.0..=32.0).contains(&v) && v.fract() == 0.0, "must be a whole number of bits in 1..=32"),
        };
        if ok && v.is_finite() {
            Ok(())
        } else {
            Err(ModelError::OutOfRange {
                field: field.to_owned(),
                value: v,
                reason: if reason.is_empty() { "must be finite".into() } else { reason.into() },
            })
        }
    }
}

/// One expected entry of a parameter file: `section.key` in `unit`, with its range and where it goes.
pub(crate) struct Spec<T> {
    pub(crate) section: &'static str,
    pub(crate) key: &'static str,
    pub(crate) unit: &'static str,
    pub(crate) range: Range,
    pub(crate) slot: fn(&mut T) -> &mut f64,
}

macro_rules! spec {
    ($section:literal, $key:ident, $unit:literal, $range:ident) => {
        Spec { section: $section, key: stringify!($key), unit: $unit, range: Range::$range, slot: |p| &mut p.$key }
    };
    ($section:literal, $key:ident => $($field:ident).+, $unit:literal, $range:ident) => {
        Spec { section: $section, key: stringify!($key), unit: $unit, range: Range::$range, slot: |p| &mut p.$($field).+ }
    };
}
pub(crate) use spec;

const NOMINAL_SPECS: &[Spec<Params>] = &[
    spec!("simulation", dt, "s", Positive),
    spec!("simulation", control_rate, "Hz", Positive),
    spec!("controller", gap, "A/m", Positive),
    spec!("controller", rated_current, "A", Positive),
    spec!("torque_motor", gm, "N*m/A", Positive),
    spec!("first_stage", jf, "kg*m", Positive),
    spec!("first_stage", cf, "N*s", NonNegative),
    spec!("first_stage", kf, "N", Positive),
    spec!("first_stage", ksf, "N", Positive),
    spec!("first_stage", xfm, "m", Positive),
    spec!("first_stage", gqf, "m^2/s", Positive),
    spec!("first_stage", gpf, "Pa/m", Positive),
    spec!("first_stage", backlash, "m", NonNegative),
    spec!("spool", ms, "kg", Positive),
    spec!("spool", cs, "N*s/m", NonNegative),
    spec!("spool", asv, "m^2", Positive),
    spec!("spool", xsm, "m", Positive),
    spec!("spool", fds, "N", NonNegative),
    spec!("spool", fss, "N", NonNegative),
    spec!("valve", gq, "m^2/s", Positive),
    spec!("valve", gp, "Pa/m", Positive),
    spec!("valve", psr, "Pa", Positive),
    spec!("valve", clk, "m^3/(s*Pa)", NonNegative),
    spec!("valve", radial_clearance, "m", Positive),
    spec!("valve", corner_radius, "m", NonNegative),
    spec!("jack", aj, "m^2", Positive),
    spec!("jack", mj, "kg", Positive),
    spec!("jack", cj, "N*s/m", NonNegative),
    spec!("jack", fdj, "N", NonNegative),
    spec!("jack", fsd, "1", AtLeastOne),
    spec!("jack", eta_opposing, "1", Fraction),
    spec!("jack", eta_aiding, "1", Fraction),
    spec!("jack", xjm, "m", Positive),
    spec!("sensors", lvdt_offset, "m", Any),
    spec!("sensors", lvdt_noise, "m", NonNegative),
    spec!("sensors", lvdt_range, "m", Positive),
    spec!("sensors", lvdt_bits, "1", Bits),
    spec!("sensors", jack_offset, "m", Any),
    spec!("sensors", jack_noise, "m", NonNegative),
    spec!("sensors", jack_range, "m", Positive),
    spec!("sensors", jack_bits, "1", Bits),
    spec!("sensors", load_noise, "1", NonNegative),
];

const FAULT_SPECS: &[Spec<FaultMapping>] = &[
    spec!("spool_friction", level_one => spool_friction_level_one, "N", Positive),
    spec!("jack_friction", level_one => jack_friction_level_one, "N", Positive),
    spec!("radial_clearance", factor => radial_clearance_factor, "1", AtLeastOne),
    spec!("corner_radius", level_one => corner_radius_level_one, "m", NonNegative),
    spec!("torque_motor", loss => torque_motor_loss, "1", NonNegative),
    spec!("filter_clogging", kintas => filter_kintas, "1", NonNegative),
];

const TOLERANCE_SPECS: &[Spec<Tolerances>] = &[
    spec!("relative", gm, "1", NonNegative),
    spec!("relative", ksf, "1", NonNegative),
    spec!("relative", kf, "1", NonNegative),
    spec!("relative", gqf, "1", NonNegative),
    spec!("relative", gq, "1", NonNegative),
    spec!("relative", gp, "1", NonNegative),
    spec!("relative", spool_friction, "1", NonNegative),
    spec!("relative", jack_friction, "1", NonNegative),
    spec!("relative", supply, "1", NonNegative),
    spec!("relative", mj, "1", NonNegative),
    spec!("absolute", null_bias, "A", NonNegative),
    spec!("absolute", lvdt_offset, "m", NonNegative),
    spec!("absolute", jack_offset, "m", NonNegative),
];

/// Parses `text` and fills `target` from `specs`, rejecting unknown keys, wrong units and out-of-range values.
pub(crate) fn load<T>(text: &str, specs: &[Spec<T>], target: &mut T) -> Result<(), ModelError> {
    let doc: toml::Table = text.parse().map_err(|e: toml::de::Error| ModelError::Toml { message: e.to_string() })?;
    for (section, entries) in &doc {
        let table = entries.as_table().ok_or_else(|| ModelError::MalformedField {
            field: section.clone(),
            reason: "expected a [section] of parameters".into(),
        })?;
        for key in table.keys() {
            if !specs.iter().any(|s| s.section == section && s.key == key) {
                return Err(ModelError::UnknownField { field: format!("{section}.{key}") });
            }
        }
    }
    for spec in specs {
        let field = format!("{}.{}", spec.section, spec.key);
        let entry = doc
            .get(spec.section)
            .and_then(|s| s.get(spec.key))
            .ok_or_else(|| ModelError::MissingField { field: field.clone() })?;
        let entry = entry.as_table().ok_or_else(|| ModelError::MalformedField {
            field: field.clone(),
            reason: "expected { value = ..., unit = \"...\", source = \"...\" }".into(),
        })?;
        for key in entry.keys() {
            if !matches!(key.as_str(), "value" | "unit" | "source") {
                return Err(ModelError::UnknownField { field: format!("{field}.{key}") });
            }
        }
        let value = match entry.get("value") {
            Some(toml::Value::Float(v)) => *v,
            Some(toml::Value::Integer(v)) => *v as f64,
            Some(_) => return Err(ModelError::MalformedField { field, reason: "`value` must be a number".into() }),
            None => return Err(ModelError::MissingField { field: format!("{field}.value") }),
        };
        let unit = entry
            .get("unit")
            .and_then(|u| u.as_str())
            .ok_or_else(|| ModelError::MissingField { field: format!("{field}.unit") })?;
        if unit != spec.unit {
            return Err(ModelError::WrongUnit { field, expected: spec.unit.into(), found: unit.into() });
        }
        if entry.get("source").and_then(|s| s.as_str()).is_none_or(|s| s.trim().is_empty()) {
            return Err(ModelError::MissingField { field: format!("{field}.source") });
        }
        spec.range.check(&field, value)?;
        *(spec.slot)(target) = value;
    }
    Ok(())
}

impl FaultMapping {
    /// Parses a fault-mapping file (format of `configs/faults.toml`).
    pub fn from_toml_str(text: &str) -> Result<Self, ModelError> {
        let mut m = FaultMapping {
            spool_friction_level_one: 0.0,
            jack_friction_level_one: 0.0,
            radial_clearance_factor: 1.0,
            corner_radius_level_one: 0.0,
            torque_motor_loss: 0.0,
            filter_kintas: 0.0,
        };
        load(text, FAULT_SPECS, &mut m)?;
        for (field, v) in [("torque_motor.loss", m.torque_motor_loss), ("filter_clogging.kintas", m.filter_kintas)] {
            if v >= 1.0 {
                return Err(ModelError::OutOfRange { field: field.into(), value: v, reason: "must be < 1".into() });
            }
        }
        Ok(m)
    }
}

impl Default for FaultMapping {
    fn default() -> Self {
        FaultMapping::from_toml_str(FAULTS_TOML).expect("embedded configs/faults.toml is valid")
    }
}

impl Params {
    /// Parses a nominal parameter file (format of `configs/nominal.toml`), with the given fault mapping.
    pub fn from_toml_str(text: &str, faults: FaultMapping) -> Result<Self, ModelError> {
        let mut p = Params::zeroed(faults);
        load(text, NOMINAL_SPECS, &mut p)?;
        p.validate()?;
        Ok(p)
    }

    /// The built-in nominal actuator: `configs/nominal.toml` and `configs/faults.toml`.
    pub fn nominal() -> Self {
        Params::from_toml_str(NOMINAL_TOML, FaultMapping::default()).expect("embedded configs/nominal.toml is valid")
    }

    /// Cross-field checks that one field's range cannot express.
    pub fn validate(&self) -> Result<(), ModelError> {
        let checks = [
            ("spool.fss", self.fss, self.fss >= self.fds, "static spool friction must be >= dynamic (spool.fds)"),
            (
                "spool_friction.level_one",
                self.faults.spool_friction_level_one,
                self.faults.spool_friction_level_one > self.fds,
                "the friction at the maintenance limit must exceed a new spool's (spool.fds)",
            ),
            (
                "jack_friction.level_one",
                self.faults.jack_friction_level_one,
                self.faults.jack_friction_level_one > self.fdj,
                "the friction at the maintenance limit must exceed a new jack's (jack.fdj)",
            ),
            ("sensors.lvdt_range", self.lvdt_range, self.lvdt_range >= self.xsm, "must cover the spool stroke"),
            ("sensors.jack_range", self.jack_range, self.jack_range >= self.xjm, "must cover the jack stroke"),
            (
                "simulation.control_rate",
                self.control_rate,
                self.control_rate * self.dt <= 1.0,
                "cannot exceed the integration rate 1/dt",
            ),
        ];
        for (field, value, ok, reason) in checks {
            if !ok {
                return Err(ModelError::OutOfRange { field: field.into(), value, reason: reason.into() });
            }
        }
        Ok(())
    }

    fn zeroed(faults: FaultMapping) -> Self {
        Params {
            dt: 0.0,
            control_rate: 0.0,
            gap: 0.0,
            rated_current: 0.0,
            gm: 0.0,
            null_bias: 0.0,
            jf: 0.0,
            cf: 0.0,
            kf: 0.0,
            ksf: 0.0,
            xfm: 0.0,
            gqf: 0.0,
            gpf: 0.0,
            backlash: 0.0,
            ms: 0.0,
            cs: 0.0,
            asv: 0.0,
            xsm: 0.0,
            fds: 0.0,
            fss: 0.0,
            gq: 0.0,
            gp: 0.0,
            psr: 0.0,
            clk: 0.0,
            radial_clearance: 0.0,
            corner_radius: 0.0,
            aj: 0.0,
            mj: 0.0,
            cj: 0.0,
            fdj: 0.0,
            fsd: 0.0,
            eta_opposing: 0.0,
            eta_aiding: 0.0,
            xjm: 0.0,
            lvdt_offset: 0.0,
            lvdt_noise: 0.0,
            lvdt_range: 0.0,
            lvdt_bits: 0.0,
            jack_offset: 0.0,
            jack_noise: 0.0,
            jack_range: 0.0,
            jack_bits: 0.0,
            load_noise: 0.0,
            faults,
        }
    }

    /// This unit's parameters with unit-to-unit variability drawn from `seed` (reproducible).
    ///
    /// Each relative tolerance multiplies its parameter by `1 + sigma*z`, each absolute one adds `sigma*z`, with `z`
    /// standard normal clipped at +/-3 (parts outside 3 sigma fail acceptance).
    pub fn with_variability(&self, tol: &Tolerances, seed: u64) -> Self {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x5EED_0F0A_C70A_7E55);
        let mut z = || -> f64 {
            let v: f64 = StandardNormal.sample(&mut rng);
            v.clamp(-3.0, 3.0)
        };
        let mut p = self.clone();
        p.gm *= 1.0 + tol.gm * z();
        p.ksf *= 1.0 + tol.ksf * z();
        p.kf *= 1.0 + tol.kf * z();
        p.gqf *= 1.0 + tol.gqf * z();
        p.gq *= 1.0 + tol.gq * z();
        p.gp *= 1.0 + tol.gp * z();
        let s = 1.0 + tol.spool_friction * z();
        p.fds *= s;
        p.fss *= s;
        p.fdj *= 1.0 + tol.jack_friction * z();
        let supply = 1.0 + tol.supply * z();
        // Flow gains scale with the square root of the pressure drop across the orifices.
        p.psr *= supply;
        p.gq *= supply.sqrt();
        p.mj *= 1.0 + tol.mj * z();
        p.null_bias += tol.null_bias * z();
        p.lvdt_offset += tol.lvdt_offset * z();
        p.jack_offset += tol.jack_offset * z();
        p
    }
}

impl Tolerances {
    /// Parses a variability file (format of `configs/variability.toml`).
    pub fn from_toml_str(text: &str) -> Result<Self, ModelError> {
        let mut t = Tolerances::zero();
        load(text, TOLERANCE_SPECS, &mut t)?;
        Ok(t)
    }

    /// No variability at all.
    pub fn zero() -> Self {
        Tolerances {
            gm: 0.0,
            ksf: 0.0,
            kf: 0.0,
            gqf: 0.0,
            gq: 0.0,
            gp: 0.0,
            spool_friction: 0.0,
            jack_friction: 0.0,
            supply: 0.0,
            mj: 0.0,
            null_bias: 0.0,
            lvdt_offset: 0.0,
            jack_offset: 0.0,
        }
    }
}

impl Default for Tolerances {
    fn default() -> Self {
        Tolerances::from_toml_str(VARIABILITY_TOML).expect("embedded configs/variability.toml is valid")
    }
}

/// The coefficients one step of the detailed model uses, after the fault levels have been applied.
///
/// Computed once per run so that the step loop does no per-step parameter arithmetic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Effective {
    /// Torque-motor gain, N*m/A.
    pub gm: f64,
    /// First-stage flow gain, m^2/s.
    pub gqf: f64,
    /// Pilot differential-pressure limit, Pa.
    pub pf_max: f64,
    /// Spool dynamic friction, N.
    pub fds: f64,
    /// Spool static friction, N.
    pub fss: f64,
    /// Jack dynamic friction, N.
    pub fdj: f64,
    /// Null pressure gain of the second stage, Pa/m.
    pub gp: f64,
    /// Land corner radius, m.
    pub corner_radius: f64,
    /// Equivalent underlap produced by the corner rounding beyond a new valve's, m.
    pub underlap: f64,
    /// Radial clearance, m.
    pub radial_clearance: f64,
}

impl Params {
    /// Applies fault levels to this unit's parameters (the documented mapping of `configs/faults.toml`).
    pub fn effective(&self, faults: &FaultLevels) -> Effective {
        let m = &self.faults;
        let lerp = |lvl: f64, one: f64| 1.0 + (one - 1.0) * lvl;
        // The frictions and the corner radius go from the unit's own value to the absolute limit, so that level 1 is
        // the same force or radius on every unit whatever its value when new.
        let toward = |fault: Fault, own: f64, one: f64| own + (one - own) * faults.get(fault);
        let static_ratio = if self.fds > 0.0 { self.fss / self.fds } else { 1.0 };
        let fds = toward(Fault::SpoolFriction, self.fds, m.spool_friction_level_one);
        let fss = toward(Fault::SpoolFriction, self.fss, m.spool_friction_level_one * static_ratio);
        let fdj = toward(Fault::JackFriction, self.fdj, m.jack_friction_level_one);
        let clearance = lerp(faults.get(Fault::RadialClearance), m.radial_clearance_factor);
        let corner = toward(Fault::CornerRadius, self.corner_radius, m.corner_radius_level_one);
        let kintas = m.filter_kintas * faults.get(Fault::FilterClogging);
        // Kp0 ~ 1/hr^2 (Merritt). Rounding beyond the new valve's own corner radius (whose effect is already in the
        // nominal GQ and GP) acts as an underlap u in series: Kp0(underlap) = 2*PSR/u.
        let gp_clearance = self.gp / (clearance * clearance);
        let underlap = corner - self.corner_radius;
        let gp = 1.0 / (1.0 / gp_clearance + underlap / (2.0 * self.psr));
        Effective {
            gm: self.gm * (1.0 - m.torque_motor_loss * faults.get(Fault::TorqueMotor)),
            gqf: self.gqf * (1.0 - kintas),
            pf_max: self.psr * (1.0 - kintas),
            fds,
            fss,
            fdj,
            gp,
            underlap,
            corner_radius: corner,
            radial_clearance: self.radial_clearance * clearance,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_files_load() {
        let p = Params::nominal();
        assert_eq!(p.dt, 1e-5);
        assert!((p.gm - p.ksf * p.xsm / p.rated_current).abs() < 1e-9, "GM is derived from KSF*XSM/Imax");
        Tolerances::default();
    }

    #[test]
    fn wrong_unit_is_rejected_with_field_name() {
        let text =
            NOMINAL_TOML.replace("gap = { value = 40.0, unit = \"A/m\"", "gap = { value = 40.0, unit = \"mA/mm\"");
        let err = Params::from_toml_str(&text, FaultMapping::default()).unwrap_err();
        assert!(matches!(&err, ModelError::WrongUnit { field, .. } if field == "controller.gap"), "{err}");
    }

    #[test]
    fn unknown_missing_and_negative_fields_are_rejected() {
        let extra = format!("{NOMINAL_TOML}\n[jack2]\nfoo = {{ value = 1.0, unit = \"m\", source = \"x\" }}\n");
        let err = Params::from_toml_str(&extra, FaultMapping::default()).unwrap_err();
        assert!(matches!(&err, ModelError::UnknownField { field } if field == "jack2.foo"), "{err}");

        let missing: String = NOMINAL_TOML.lines().filter(|l| !l.starts_with("mj =")).collect::<Vec<_>>().join("\n");
        let err = Params::from_toml_str(&missing, FaultMapping::default()).unwrap_err();
        assert!(matches!(&err, ModelError::MissingField { field } if field == "jack.mj"), "{err}");

        let negative = NOMINAL_TOML.replace("mj = { value = 7400.0", "mj = { value = -7400.0");
        let err = Params::from_toml_str(&negative, FaultMapping::default()).unwrap_err();
        assert!(matches!(&err, ModelError::OutOfRange { field, .. } if field == "jack.mj"), "{err}");
    }

    #[test]
    fn variability_is_seeded_and_bounded() {
        let p = Params::nominal();
        let tol = Tolerances::default();
        let a = p.with_variability(&tol, 1);
        assert_eq!(a, p.with_variability(&tol, 1));
        assert_ne!(a, p.with_variability(&tol, 2));
        for seed in 0..200 {
            let u = p.with_variability(&tol, seed);
            assert!((u.gm / p.gm - 1.0).abs() <= 3.0 * tol.gm + 1e-12);
            assert!(u.null_bias.abs() <= 3.0 * tol.null_bias + 1e-15);
        }
        assert_eq!(p.with_variability(&Tolerances::zero(), 5), p);
    }

    #[test]
    fn friction_limits_are_the_same_force_on_every_unit() {
        let p = Params::nominal();
        let tol = Tolerances::default();
        let (a, b) = (p.with_variability(&tol, 1), p.with_variability(&tol, 2));
        assert!((a.fdj - b.fdj).abs() > 10.0 && (a.fds - b.fds).abs() > 0.01, "two units with their own frictions");
        let level = |l: f64| {
            let mut f = FaultLevels::NONE;
            f.set(Fault::JackFriction, l).unwrap();
            f.set(Fault::SpoolFriction, l).unwrap();
            f
        };
        let (a1, b1) = (a.effective(&level(1.0)), b.effective(&level(1.0)));
        assert!((a1.fdj - b1.fdj).abs() < 1e-9 && (a1.fds - b1.fds).abs() < 1e-12, "level 1 is one force");
        assert!((a1.fdj - p.faults.jack_friction_level_one).abs() < 1e-9);
        // In between, the unit's own share fades linearly: at 0.8 a fifth of the difference is left.
        let (a8, b8) = (a.effective(&level(0.8)), b.effective(&level(0.8)));
        assert!(((a8.fdj - b8.fdj) - 0.2 * (a.fdj - b.fdj)).abs() < 1e-9);
        assert!(((a8.fss - b8.fss) - 0.2 * (a.fss - b.fss)).abs() < 1e-12);
    }

    #[test]
    fn a_friction_limit_below_a_new_unit_is_rejected() {
        let m = FaultMapping { jack_friction_level_one: 500.0, ..FaultMapping::default() };
        let err = Params::from_toml_str(NOMINAL_TOML, m).unwrap_err();
        assert!(matches!(&err, ModelError::OutOfRange { field, .. } if field == "jack_friction.level_one"), "{err}");
        let bad = FAULTS_TOML.replace("value = 20.0, unit = \"N\"", "value = 20.0, unit = \"1\"");
        let err = FaultMapping::from_toml_str(&bad).unwrap_err();
        assert!(matches!(&err, ModelError::WrongUnit { field, .. } if field == "spool_friction.level_one"), "{err}");
    }

    #[test]
    fn fault_mapping_endpoints() {
        let p = Params::nominal();
        let e0 = p.effective(&FaultLevels::NONE);
        let all = FaultLevels::from_array([1.0; 6]).unwrap();
        let e1 = p.effective(&all);
        assert!((e1.fds - p.faults.spool_friction_level_one).abs() < 1e-12);
        assert!((e1.fss / e1.fds - p.fss / p.fds).abs() < 1e-12, "the static/dynamic ratio is kept");
        assert!((e1.fdj - p.faults.jack_friction_level_one).abs() < 1e-9);
        assert_eq!((e0.fds, e0.fss, e0.fdj), (p.fds, p.fss, p.fdj));
        assert!((e1.radial_clearance / e0.radial_clearance - p.faults.radial_clearance_factor).abs() < 1e-12);
        assert!((e1.corner_radius - p.faults.corner_radius_level_one).abs() < 1e-15);
        assert_eq!(e0.underlap, 0.0, "a new valve's own corner radius is in its nominal gains");
        assert!((e1.gm / e0.gm - (1.0 - p.faults.torque_motor_loss)).abs() < 1e-12);
        assert!((e1.gqf / e0.gqf - (1.0 - p.faults.filter_kintas)).abs() < 1e-12);
        assert!(e1.gp < e0.gp / 10.0, "a 4x clearance divides the pressure gain by ~16");
    }
}
