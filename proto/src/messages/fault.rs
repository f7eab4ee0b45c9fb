//! The plant's fault queryable (JSON): the command that sets a unit's fault levels and growth rates, and the
//! unit's fault state in reply.

use crate::{FaultName, ProtoError, FAULT_NAMES};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Operator -> plant (`<prefix>/<unit>/fault` query payload, JSON): set fault levels and/or growth rates.
///
/// `{"set": {"<name>": level, ...}, "growth": {"<name>": increment per flight cycle, ...}, "conditions": {...}}`, each
/// optional ([`Weather`]).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultCommand {
    /// New levels in [0, 1], by fault name (names are checked by [`FaultCommand::validate`], which says which one
    /// is wrong).
    #[serde(default)]
    pub set: BTreeMap<String, f64>,
    /// New growth rates, severity per flight cycle, in [0, 1].
    #[serde(default)]
    pub growth: BTreeMap<String, f64>,
    /// New operating conditions of the unit's checks (replacing the unit's whole [`Weather`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conditions: Option<Weather>,
}

/// The operating conditions of a simulated unit's checks: a mean, a daily and a seasonal cycle, a random spread.
///
/// At flight cycle `n` the oil is at `oil_temperature_c + daily_amplitude_k sin(2 pi n / cycles_per_day) +
/// season_amplitude_k sin(2 pi n / cycles_per_season) + spread_k z` °C and the supply at `supply_ratio (1 +
/// supply_spread z')`, with `z, z'` standard normal draws of the check (clipped at 3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Weather {
    /// Mean oil temperature, °C.
    pub oil_temperature_c: f64,
    /// Mean supply, a fraction of the unit's nominal.
    #[serde(default = "one")]
    pub supply_ratio: f64,
    /// Amplitude of the daily cycle, K.
    #[serde(default)]
    pub daily_amplitude_k: f64,
    /// Flight cycles per day.
    #[serde(default = "cycles_per_day")]
    pub cycles_per_day: f64,
    /// Amplitude of the seasonal cycle, K.
    #[serde(default)]
    pub season_amplitude_k: f64,
    /// Flight cycles per year.
    #[serde(default = "cycles_per_season")]
    pub cycles_per_season: f64,
    /// Standard deviation of a check's temperature about the cycles, K.
    #[serde(default)]
    pub spread_k: f64,
    /// Relative standard deviation of a check's supply.
    #[serde(default)]
    pub supply_spread: f64,
}

fn one() -> f64 {
    1.0
}
fn cycles_per_day() -> f64 {
    4.0
}
fn cycles_per_season() -> f64 {
    1460.0
}

impl Weather {
    /// Fixed conditions: no cycle, no spread.
    pub fn fixed(oil_temperature_c: f64, supply_ratio: f64) -> Self {
        Weather {
            oil_temperature_c,
            supply_ratio,
            daily_amplitude_k: 0.0,
            cycles_per_day: cycles_per_day(),
            season_amplitude_k: 0.0,
            cycles_per_season: cycles_per_season(),
            spread_k: 0.0,
            supply_spread: 0.0,
        }
    }

    /// The warmest and coldest temperature and the lowest and highest supply it can give (the cycles' peaks, 3
    /// spreads out): (°C, °C, ratio, ratio).
    pub fn extremes(&self) -> (f64, f64, f64, f64) {
        let dt = self.daily_amplitude_k + self.season_amplitude_k + 3.0 * self.spread_k;
        let ds = 3.0 * self.supply_spread;
        (
            self.oil_temperature_c - dt,
            self.oil_temperature_c + dt,
            self.supply_ratio * (1.0 - ds),
            self.supply_ratio * (1.0 + ds),
        )
    }

    /// Checks every field is finite, the amplitudes and spreads not negative, the periods positive, naming the
    /// first that is not (`<prefix>.<field>`); whether the model runs at its extremes is the plant's to judge.
    pub fn validate(&self, prefix: &str) -> Result<(), ProtoError> {
        let fields = [
            ("oil_temperature_c", self.oil_temperature_c, f64::NEG_INFINITY),
            ("supply_ratio", self.supply_ratio, f64::MIN_POSITIVE),
            ("daily_amplitude_k", self.daily_amplitude_k, 0.0),
            ("cycles_per_day", self.cycles_per_day, f64::MIN_POSITIVE),
            ("season_amplitude_k", self.season_amplitude_k, 0.0),
            ("cycles_per_season", self.cycles_per_season, f64::MIN_POSITIVE),
            ("spread_k", self.spread_k, 0.0),
            ("supply_spread", self.supply_spread, 0.0),
        ];
        for (name, v, min) in fields {
            if !v.is_finite() || v < min {
                let reason = if v.is_finite() { format!("{v} is below {min}") } else { format!("{v} is not finite") };
                return Err(ProtoError::Invalid { field: format!("{prefix}.{name}"), reason });
            }
        }
        Ok(())
    }
}

impl FaultCommand {
    /// Checks every name and value, naming the first problem; nothing is applied on error.
    pub fn validate(&self) -> Result<(), ProtoError> {
        for (part, map) in [("set", &self.set), ("growth", &self.growth)] {
            for (name, v) in map {
                if FaultName::from_name(name).is_none() {
                    return Err(ProtoError::Invalid {
                        field: format!("{part}.{name}"),
                        reason: format!("unknown fault (expected one of {})", FAULT_NAMES.join(", ")),
                    });
                }
                if !(0.0..=1.0).contains(v) {
                    return Err(ProtoError::Invalid {
                        field: format!("{part}.{name}"),
                        reason: format!("{v} is outside [0, 1]"),
                    });
                }
            }
        }
        if let Some(w) = &self.conditions {
            w.validate("conditions")?;
        }
        Ok(())
    }

    /// The validated levels and growth rates by fault: [`FaultCommand::validate`], then the names as faults.
    #[allow(clippy::type_complexity)]
    pub fn faults(&self) -> Result<(BTreeMap<FaultName, f64>, BTreeMap<FaultName, f64>), ProtoError> {
        self.validate()?;
        let typed = |m: &BTreeMap<String, f64>| {
            m.iter().filter_map(|(n, v)| FaultName::from_name(n).map(|f| (f, *v))).collect::<BTreeMap<_, _>>()
        };
        Ok((typed(&self.set), typed(&self.growth)))
    }
}

/// Plant -> operator (reply of the fault queryable, JSON): the unit's whole fault state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultState {
    /// Unit id.
    pub unit: String,
    /// Flight cycles flown.
    pub cycle: u64,
    /// Level of each of the six faults.
    pub levels: BTreeMap<FaultName, f64>,
    /// Growth per flight cycle of each of the six faults.
    pub growth: BTreeMap<FaultName, f64>,
    /// The operating conditions of its checks (states of a plant before they existed read as none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conditions: Option<Weather>,
}
