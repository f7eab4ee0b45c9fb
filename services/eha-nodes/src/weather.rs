//! The simulator's weather: the operating conditions of a simulated unit's checks, from its [`Weather`] (the fleet
//! file's `units.<id>.conditions`, or a fault command's `conditions`) and the check. Pure.

use eha_model::{Conditions, Operating};
use eha_proto::Weather;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;
use std::f64::consts::TAU;

/// The weather of a unit whose conditions are not set: fixed at the reference conditions (configs/conditions.toml),
/// where every check ran before the product knew the conditions.
pub fn reference() -> Weather {
    let r = Operating::default().reference();
    Weather::fixed(r.oil_temperature_c, r.supply_ratio)
}

/// Checks `w` (`field`: where it came from, e.g. `units.u1.conditions`): every field's shape, then that the model
/// runs at its extremes (the cycles' peaks, 3 spreads out), naming the field and the value. Nothing is applied on
/// error.
pub fn validate(field: &str, w: &Weather) -> Result<(), String> {
    w.validate(field).map_err(|e| e.to_string())?;
    let (cold, hot, low, high) = w.extremes();
    for (name, c) in [
        ("oil_temperature_c", Conditions { oil_temperature_c: cold, supply_ratio: 1.0 }),
        ("oil_temperature_c", Conditions { oil_temperature_c: hot, supply_ratio: 1.0 }),
        ("supply_ratio", Conditions { oil_temperature_c: w.oil_temperature_c, supply_ratio: low }),
        ("supply_ratio", Conditions { oil_temperature_c: w.oil_temperature_c, supply_ratio: high }),
    ] {
        c.validate().map_err(|e| format!("{field}.{name}: {e} (the weather reaches it)"))?;
    }
    Ok(())
}

/// The true conditions of the check at flight cycle `cycle` whose draws are seeded `seed`.
pub fn at(w: &Weather, cycle: u64, seed: u64) -> Conditions {
    let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0x3EA7_4E12);
    let mut z = || -> f64 { StandardNormal.sample(&mut rng) };
    let (zt, zs) = (z().clamp(-3.0, 3.0), z().clamp(-3.0, 3.0));
    let n = cycle as f64;
    Conditions {
        oil_temperature_c: w.oil_temperature_c
            + w.daily_amplitude_k * (TAU * n / w.cycles_per_day).sin()
            + w.season_amplitude_k * (TAU * n / w.cycles_per_season).sin()
            + w.spread_k * zt,
        supply_ratio: w.supply_ratio * (1.0 + w.supply_spread * zs),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_daily_cycle_and_a_spread_move_the_checks_and_stay_in_their_extremes() {
        let w = Weather { daily_amplitude_k: 10.0, spread_k: 2.0, supply_spread: 0.02, ..Weather::fixed(15.0, 0.95) };
        validate("w", &w).unwrap();
        let cs: Vec<Conditions> = (0..400).map(|n| at(&w, n, n * 7)).collect();
        let (cold, hot, low, high) = w.extremes();
        assert!(cs.iter().all(|c| (cold..=hot).contains(&c.oil_temperature_c)));
        assert!(cs.iter().all(|c| (low..=high).contains(&c.supply_ratio)));
        let t: Vec<f64> = cs.iter().map(|c| c.oil_temperature_c).collect();
        let span = t.iter().cloned().fold(f64::MIN, f64::max) - t.iter().cloned().fold(f64::MAX, f64::min);
        assert!(span > 18.0, "the day's cycle shows: {span} K");
        assert_eq!(at(&Weather::fixed(-30.0, 1.0), 9, 1), Conditions { oil_temperature_c: -30.0, supply_ratio: 1.0 });
    }

    #[test]
    fn weather_the_model_cannot_run_is_refused_by_field() {
        let e = validate("conditions", &Weather::fixed(500.0, 1.0)).unwrap_err();
        assert!(e.starts_with("conditions.oil_temperature_c"), "{e}");
        let e = validate("conditions", &Weather { daily_amplitude_k: 90.0, ..Weather::fixed(20.0, 1.0) }).unwrap_err();
        assert!(e.starts_with("conditions.oil_temperature_c"), "{e}");
        let e = validate("conditions", &Weather::fixed(20.0, 2.0)).unwrap_err();
        assert!(e.starts_with("conditions.supply_ratio"), "{e}");
        let e = validate("conditions", &Weather::fixed(f64::NAN, 1.0)).unwrap_err();
        assert!(e.contains("conditions.oil_temperature_c"), "{e}");
    }
}
