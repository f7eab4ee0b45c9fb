//! The operating conditions of a check — oil temperature and supply pressure — and what they do to the actuator.
//!
//! A preflight check runs at whatever the weather and the hydraulic system give. Temperature acts through the
//! fluid's viscosity (MIL-PRF-83282's published limits, interpolated as ASTM D341 prescribes) on what viscosity
//! governs in the model: laminar shear (the spool's and the jack's viscous damping), laminar leakage (across the
//! piston, and at the valve's null, hence its null pressure gain), the seals' and the spool's dry friction; and
//! through the density on the orifice flow gains. The supply pressure scales the unit's pressure limits and gains
//! and its orifice flow gains. Values and their reasoning: `configs/conditions.toml`.
//!
//! A fault is what wore: at any temperature a fault's level is the same fraction of the way from the new part to
//! its limit, so a friction fault's level-one force scales with the temperature as the new part's does.

use crate::error::ModelError;
use crate::params::{load, spec, Params, Range, Spec};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

/// The embedded `configs/conditions.toml`.
pub const CONDITIONS_TOML: &str = include_str!("../../../configs/conditions.toml");

/// Oil temperatures the viscosity law is used over, °C: a little past the fluid's published points. Conditions
/// outside cannot be simulated (the envelope, narrower, is what the product is qualified over).
pub const MODEL_TEMPERATURE_C: (f64, f64) = (-60.0, 150.0);

/// Supply ratios the models accept for a check, dimensionless (a fraction of the unit's nominal supply).
pub const MODEL_SUPPLY: (f64, f64) = (0.3, 1.3);

/// The operating conditions of one check.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Conditions {
    /// Oil temperature, °C.
    pub oil_temperature_c: f64,
    /// Supply pressure as a fraction of the unit's nominal, dimensionless.
    pub supply_ratio: f64,
}

impl Conditions {
    /// Checks that the models can run at these conditions ([`MODEL_TEMPERATURE_C`], [`MODEL_SUPPLY`]), naming the
    /// field that cannot.
    pub fn validate(&self) -> Result<(), ModelError> {
        let in_range = |field: &str, v: f64, (lo, hi): (f64, f64), unit: &str| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(ModelError::OutOfRange {
                    field: field.into(),
                    value: v,
                    reason: format!("the model runs between {lo} and {hi} {unit}"),
                })
            }
        };
        in_range("oil_temperature_c", self.oil_temperature_c, MODEL_TEMPERATURE_C, "degC")?;
        in_range("supply_ratio", self.supply_ratio, MODEL_SUPPLY, "of the nominal supply")
    }
}

/// The hydraulic fluid: its viscosity and density against temperature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fluid {
    /// The temperature at which the nominal parameter file's viscous values hold, °C.
    pub reference_temperature_c: f64,
    /// Kinematic viscosity at -40 °C, m^2/s.
    pub viscosity_minus_40c: f64,
    /// Kinematic viscosity at 40 °C, m^2/s.
    pub viscosity_40c: f64,
    /// Kinematic viscosity at 100 °C, m^2/s.
    pub viscosity_100c: f64,
    /// Density at 15 °C, kg/m^3.
    pub density_15c: f64,
    /// Volumetric thermal expansion coefficient, 1/K.
    pub expansion: f64,
}

/// ASTM D341's coordinates of a viscosity point: (log10 T in K, log10 log10(nu in mm^2/s + 0.7)).
fn walther(t_c: f64, nu_m2_s: f64) -> (f64, f64) {
    ((t_c + 273.15).log10(), (nu_m2_s * 1e6 + 0.7).log10().log10())
}

impl Fluid {
    /// Kinematic viscosity at `t_c` °C, m^2/s: straight lines between the published points in ASTM D341's
    /// coordinates, the end lines extended.
    pub fn kinematic_viscosity(&self, t_c: f64) -> f64 {
        let a = walther(-40.0, self.viscosity_minus_40c);
        let b = walther(40.0, self.viscosity_40c);
        let c = walther(100.0, self.viscosity_100c);
        let x = (t_c + 273.15).log10();
        let (p, q) = if t_c <= 40.0 { (a, b) } else { (b, c) };
        let y = p.1 + (q.1 - p.1) * (x - p.0) / (q.0 - p.0);
        (10f64.powf(10f64.powf(y)) - 0.7) * 1e-6
    }

    /// Density at `t_c` °C, kg/m^3.
    pub fn density(&self, t_c: f64) -> f64 {
        self.density_15c * (1.0 - self.expansion * (t_c - 15.0))
    }

    /// Dynamic viscosity at `t_c` °C, Pa*s.
    pub fn dynamic_viscosity(&self, t_c: f64) -> f64 {
        self.density(t_c) * self.kinematic_viscosity(t_c)
    }

    /// Dynamic viscosity at `t_c` °C over that at the reference temperature, dimensionless.
    pub fn viscosity_ratio(&self, t_c: f64) -> f64 {
        self.dynamic_viscosity(t_c) / self.dynamic_viscosity(self.reference_temperature_c)
    }
}

/// Exponents `n` of the viscosity ratio for what it governs: `value(T) = value_ref * (mu(T)/mu_ref)^n`.
#[derive(Debug, Clone, PartialEq)]
pub struct Effects {
    /// Spool viscous damping `cs`.
    pub spool_damping: f64,
    /// Jack viscous damping `cj`.
    pub jack_damping: f64,
    /// Cross-piston leakage `clk`.
    pub leakage: f64,
    /// Valve null pressure gain `gp`.
    pub null_pressure_gain: f64,
    /// Flapper damping `cf`.
    pub flapper_damping: f64,
    /// Jack seal dry friction (new part and limit).
    pub seal_friction: f64,
    /// Spool dry friction (new part and limit).
    pub spool_friction: f64,
}

/// The conditions the product is qualified over.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Envelope {
    /// Lowest oil temperature, °C.
    pub oil_temperature_min_c: f64,
    /// Highest oil temperature, °C.
    pub oil_temperature_max_c: f64,
    /// Lowest supply, a fraction of the unit's nominal.
    pub supply_min: f64,
    /// Highest supply, a fraction of the unit's nominal.
    pub supply_max: f64,
    /// Lowest oil temperature of a check that may become a unit's baseline, °C.
    pub baseline_temperature_min_c: f64,
    /// Highest oil temperature of a check that may become a unit's baseline, °C.
    pub baseline_temperature_max_c: f64,
}

impl Envelope {
    /// Why `c` is outside the envelope (the first condition that is), or None inside it.
    pub fn outside(&self, c: &Conditions) -> Option<String> {
        let t = c.oil_temperature_c;
        if !(self.oil_temperature_min_c..=self.oil_temperature_max_c).contains(&t) {
            return Some(format!(
                "oil temperature {t:.1} degC is outside the envelope [{}, {}] degC",
                self.oil_temperature_min_c, self.oil_temperature_max_c
            ));
        }
        let s = c.supply_ratio;
        if !(self.supply_min..=self.supply_max).contains(&s) {
            return Some(format!(
                "supply {s:.3} of nominal is outside the envelope [{}, {}]",
                self.supply_min, self.supply_max
            ));
        }
        None
    }

    /// Why a check at `c` may not become a unit's baseline (outside the envelope, or the baseline's temperatures),
    /// or None.
    pub fn not_a_baseline(&self, c: &Conditions) -> Option<String> {
        if let Some(why) = self.outside(c) {
            return Some(why);
        }
        let t = c.oil_temperature_c;
        (!(self.baseline_temperature_min_c..=self.baseline_temperature_max_c).contains(&t)).then(|| {
            format!(
                "oil temperature {t:.1} degC is outside a baseline's [{}, {}] degC",
                self.baseline_temperature_min_c, self.baseline_temperature_max_c
            )
        })
    }

    /// Checks the envelope itself: finite, ordered, inside what the models run at.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field: &str, value: f64, reason: &str| {
            Err(ModelError::OutOfRange { field: field.into(), value, reason: reason.into() })
        };
        let (t0, t1) = MODEL_TEMPERATURE_C;
        if !(t0 <= self.oil_temperature_min_c && self.oil_temperature_min_c < self.oil_temperature_max_c) {
            return bad("envelope.oil_temperature_min", self.oil_temperature_min_c, "must be >= -60 and < the max");
        }
        if self.oil_temperature_max_c > t1 {
            return bad("envelope.oil_temperature_max", self.oil_temperature_max_c, "must be <= 150");
        }
        let (s0, s1) = MODEL_SUPPLY;
        if !(s0 <= self.supply_min && self.supply_min < self.supply_max) {
            return bad("envelope.supply_min", self.supply_min, "must be >= 0.3 and < the max");
        }
        if self.supply_max > s1 {
            return bad("envelope.supply_max", self.supply_max, "must be <= 1.3");
        }
        let (b0, b1) = (self.baseline_temperature_min_c, self.baseline_temperature_max_c);
        if !(self.oil_temperature_min_c <= b0 && b0 < b1 && b1 <= self.oil_temperature_max_c) {
            return bad("envelope.baseline_temperature_min", b0, "must be inside the envelope and below the max");
        }
        Ok(())
    }
}

/// Accuracy of the sensors that measure a check's conditions (95 % bounds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConditionSensors {
    /// Oil temperature, K.
    pub oil_temperature_accuracy_k: f64,
    /// Supply, a fraction of the unit's nominal.
    pub supply_accuracy: f64,
}

/// What a check's conditions do, where the product is qualified, how they are measured: `configs/conditions.toml`.
#[derive(Debug, Clone, PartialEq)]
pub struct Operating {
    /// The hydraulic fluid.
    pub fluid: Fluid,
    /// The exponents of the viscosity ratio.
    pub effects: Effects,
    /// The qualified envelope.
    pub envelope: Envelope,
    /// The conditions' sensors.
    pub sensors: ConditionSensors,
}

const OPERATING_SPECS: &[Spec<Operating>] = &[
    spec!("fluid", reference_temperature => fluid.reference_temperature_c, "degC", Any),
    spec!("fluid", viscosity_minus_40c => fluid.viscosity_minus_40c, "m^2/s", Positive),
    spec!("fluid", viscosity_40c => fluid.viscosity_40c, "m^2/s", Positive),
    spec!("fluid", viscosity_100c => fluid.viscosity_100c, "m^2/s", Positive),
    spec!("fluid", density_15c => fluid.density_15c, "kg/m^3", Positive),
    spec!("fluid", expansion => fluid.expansion, "1/K", NonNegative),
    spec!("effects", spool_damping => effects.spool_damping, "1", Any),
    spec!("effects", jack_damping => effects.jack_damping, "1", Any),
    spec!("effects", leakage => effects.leakage, "1", Any),
    spec!("effects", null_pressure_gain => effects.null_pressure_gain, "1", Any),
    spec!("effects", flapper_damping => effects.flapper_damping, "1", Any),
    spec!("effects", seal_friction => effects.seal_friction, "1", Any),
    spec!("effects", spool_friction => effects.spool_friction, "1", Any),
    spec!("envelope", oil_temperature_min => envelope.oil_temperature_min_c, "degC", Any),
    spec!("envelope", oil_temperature_max => envelope.oil_temperature_max_c, "degC", Any),
    spec!("envelope", supply_min => envelope.supply_min, "1", Positive),
    spec!("envelope", supply_max => envelope.supply_max, "1", Positive),
    spec!("envelope", baseline_temperature_min => envelope.baseline_temperature_min_c, "degC", Any),
    spec!("envelope", baseline_temperature_max => envelope.baseline_temperature_max_c, "degC", Any),
    spec!("sensors", oil_temperature_accuracy => sensors.oil_temperature_accuracy_k, "K", NonNegative),
    spec!("sensors", supply_accuracy => sensors.supply_accuracy, "1", NonNegative),
];

impl Operating {
    /// Parses a conditions file (format of `configs/conditions.toml`).
    pub fn from_toml_str(text: &str) -> Result<Self, ModelError> {
        let mut o = Operating {
            fluid: Fluid {
                reference_temperature_c: 0.0,
                viscosity_minus_40c: 0.0,
                viscosity_40c: 0.0,
                viscosity_100c: 0.0,
                density_15c: 0.0,
                expansion: 0.0,
            },
            effects: Effects {
                spool_damping: 0.0,
                jack_damping: 0.0,
                leakage: 0.0,
                null_pressure_gain: 0.0,
                flapper_damping: 0.0,
                seal_friction: 0.0,
                spool_friction: 0.0,
            },
            envelope: Envelope {
                oil_temperature_min_c: 0.0,
                oil_temperature_max_c: 0.0,
                supply_min: 0.0,
                supply_max: 0.0,
                baseline_temperature_min_c: 0.0,
                baseline_temperature_max_c: 0.0,
            },
            sensors: ConditionSensors { oil_temperature_accuracy_k: 0.0, supply_accuracy: 0.0 },
        };
        load(text, OPERATING_SPECS, &mut o)?;
        let f = &o.fluid;
        if !(f.viscosity_minus_40c > f.viscosity_40c && f.viscosity_40c > f.viscosity_100c) {
            return Err(ModelError::OutOfRange {
                field: "fluid.viscosity_40c".into(),
                value: f.viscosity_40c,
                reason: "viscosity must fall with temperature (-40 > 40 > 100 degC)".into(),
            });
        }
        if f.expansion * (MODEL_TEMPERATURE_C.1 - 15.0) >= 0.5 {
            return Err(ModelError::OutOfRange {
                field: "fluid.expansion".into(),
                value: f.expansion,
                reason: "the density would fall by half inside the model's temperatures".into(),
            });
        }
        let reference = Conditions { oil_temperature_c: f.reference_temperature_c, supply_ratio: 1.0 };
        reference.validate().map_err(|_| ModelError::OutOfRange {
            field: "fluid.reference_temperature".into(),
            value: f.reference_temperature_c,
            reason: "must be between -60 and 150 degC".into(),
        })?;
        o.envelope.validate()?;
        Ok(o)
    }

    /// The conditions the nominal parameters hold at: the reference temperature, the nominal supply.
    pub fn reference(&self) -> Conditions {
        Conditions { oil_temperature_c: self.fluid.reference_temperature_c, supply_ratio: 1.0 }
    }

    /// The unit `p` (its parameters those at the reference conditions) at the conditions `c`.
    ///
    /// The supply scales the unit's supply pressure as a lower or higher regulated pressure would: the pressure
    /// limits and pressure gains linearly, the orifice flow gains as its square root, in both stages. It is the
    /// unit's, not the tests': a preflight's tests keep their supply ratios (its reduced-supply ramp pair is at half
    /// of whatever the system gives), by which the precursors know them.
    pub fn params_at(&self, p: &Params, c: &Conditions) -> Result<Params, ModelError> {
        c.validate()?;
        let t = c.oil_temperature_c;
        let f = &self.fluid;
        let r = f.viscosity_ratio(t);
        let orifice = (f.density(t) / f.density(f.reference_temperature_c)).powf(-0.5);
        let e = &self.effects;
        let mut q = p.clone();
        q.cs *= r.powf(e.spool_damping);
        q.cj *= r.powf(e.jack_damping);
        q.clk *= r.powf(e.leakage);
        q.gp *= r.powf(e.null_pressure_gain) * orifice;
        q.cf *= r.powf(e.flapper_damping);
        q.gq *= orifice;
        q.gqf *= orifice;
        let s = c.supply_ratio;
        q.psr *= s;
        q.gpf *= s;
        q.gq *= s.sqrt();
        q.gqf *= s.sqrt();
        q.gp *= s.sqrt();
        let spool = r.powf(e.spool_friction);
        q.fds *= spool;
        q.fss *= spool;
        q.faults.spool_friction_level_one *= spool;
        let seal = r.powf(e.seal_friction);
        q.fdj *= seal;
        q.faults.jack_friction_level_one *= seal;
        q.validate()?;
        Ok(q)
    }

    /// What the conditions' sensors read of `truth` on the check seeded `seed`: each the truth plus a normal error
    /// of sigma = accuracy/2, clipped at 3 sigma.
    pub fn measure(&self, truth: &Conditions, seed: u64) -> Conditions {
        let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0xC0_4D17_1045);
        let mut z = || -> f64 { StandardNormal.sample(&mut rng) };
        let (zt, zs) = (z().clamp(-3.0, 3.0), z().clamp(-3.0, 3.0));
        Conditions {
            oil_temperature_c: truth.oil_temperature_c + 0.5 * self.sensors.oil_temperature_accuracy_k * zt,
            supply_ratio: truth.supply_ratio * (1.0 + 0.5 * self.sensors.supply_accuracy * zs),
        }
    }
}

impl Default for Operating {
    fn default() -> Self {
        Operating::from_toml_str(CONDITIONS_TOML).expect("embedded configs/conditions.toml is valid")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fluid_passes_through_its_published_points() {
        let o = Operating::default();
        let f = &o.fluid;
        for (t, nu) in [(-40.0, 2.2e-3), (40.0, 1.4e-5), (100.0, 3.45e-6)] {
            let got = f.kinematic_viscosity(t);
            assert!((got / nu - 1.0).abs() < 1e-9, "{t} degC: {got} vs {nu}");
        }
        // Monotone, and at the reference nominal.toml's 0.012 Pa*s within 5 % (the file says 4 %).
        let mut last = f64::INFINITY;
        for t in (-60..=150).step_by(5) {
            let nu = f.kinematic_viscosity(t as f64);
            assert!(nu < last && nu > 0.0, "{t} degC: {nu}");
            last = nu;
        }
        assert!((f.dynamic_viscosity(40.0) / 0.012 - 1.0).abs() < 0.05, "{}", f.dynamic_viscosity(40.0));
        assert!((f.viscosity_ratio(f.reference_temperature_c) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn cold_oil_thickens_what_viscosity_governs_and_the_supply_scales_the_unit() {
        let o = Operating::default();
        let p = Params::nominal();
        let cold = o.params_at(&p, &Conditions { oil_temperature_c: -30.0, supply_ratio: 1.0 }).unwrap();
        let hot = o.params_at(&p, &Conditions { oil_temperature_c: 70.0, supply_ratio: 1.0 }).unwrap();
        let r = o.fluid.viscosity_ratio(-30.0);
        assert!(r > 50.0, "cold oil is tens of times more viscous: {r}");
        assert!((cold.cs / p.cs - r).abs() < 1e-9 * r);
        assert!((cold.clk * r / p.clk - 1.0).abs() < 1e-9);
        assert!(cold.fdj > p.fdj && hot.fdj < p.fdj && hot.cj < p.cj && hot.gp < p.gp);
        // A friction fault keeps its meaning: level one scales as the new part does.
        let ratio = |q: &Params| q.faults.jack_friction_level_one / q.fdj;
        assert!((ratio(&cold) - ratio(&p)).abs() < 1e-12);
        assert_eq!(o.params_at(&p, &o.reference()).unwrap(), p, "the reference changes nothing");

        let low = o.params_at(&p, &Conditions { oil_temperature_c: 40.0, supply_ratio: 0.9 }).unwrap();
        assert!((low.psr / p.psr - 0.9).abs() < 1e-12 && (low.gq / p.gq - 0.9f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn conditions_the_model_cannot_run_are_refused_by_name() {
        let o = Operating::default();
        let p = Params::nominal();
        for (c, field) in [
            (Conditions { oil_temperature_c: 500.0, supply_ratio: 1.0 }, "oil_temperature_c"),
            (Conditions { oil_temperature_c: f64::NAN, supply_ratio: 1.0 }, "oil_temperature_c"),
            (Conditions { oil_temperature_c: 20.0, supply_ratio: 0.0 }, "supply_ratio"),
        ] {
            let err = o.params_at(&p, &c).map(|_| ());
            assert!(matches!(&err, Err(ModelError::OutOfRange { field: f, .. }) if f == field), "{err:?}");
        }
        let env = &o.envelope;
        assert!(env.outside(&Conditions { oil_temperature_c: 20.0, supply_ratio: 1.0 }).is_none());
        let why = env.outside(&Conditions { oil_temperature_c: -45.0, supply_ratio: 1.0 }).unwrap();
        assert!(why.contains("oil temperature -45.0"), "{why}");
        assert!(env.outside(&Conditions { oil_temperature_c: 20.0, supply_ratio: 1.1 }).is_some());
    }

    #[test]
    fn a_bad_conditions_file_is_refused_by_field() {
        let text = CONDITIONS_TOML.replace("viscosity_40c = { value = 1.4e-5", "viscosity_40c = { value = 1.4e-2");
        let err = Operating::from_toml_str(&text).unwrap_err();
        assert!(matches!(&err, ModelError::OutOfRange { field, .. } if field == "fluid.viscosity_40c"), "{err}");
        let text = CONDITIONS_TOML.replace("unit = \"degC\", source = \"[E] cold soak", "unit = \"K\", source = \"x");
        let err = Operating::from_toml_str(&text).unwrap_err();
        assert!(
            matches!(&err, ModelError::WrongUnit { field, .. } if field == "envelope.oil_temperature_min"),
            "{err}"
        );
    }

    #[test]
    fn the_sensors_read_within_their_accuracy() {
        let o = Operating::default();
        let truth = Conditions { oil_temperature_c: 10.0, supply_ratio: 0.95 };
        let reads: Vec<Conditions> = (0..2000).map(|s| o.measure(&truth, s)).collect();
        let within = reads.iter().filter(|c| (c.oil_temperature_c - 10.0).abs() <= 2.0).count();
        assert!((1860..=1940).contains(&within), "95 % within +/-2 K: {within} of 2000");
        assert!(reads.iter().all(|c| (c.supply_ratio / 0.95 - 1.0).abs() <= 0.015 + 1e-12));
        assert_eq!(o.measure(&truth, 7), o.measure(&truth, 7), "seeded");
    }
}
