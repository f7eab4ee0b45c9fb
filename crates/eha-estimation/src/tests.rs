//! Behaviour of the precursors, maps, estimator and alerts on real detailed-model preflights.

use crate::alerts::{Alert, AlertThresholds};
use crate::estimator::{self, Estimator, LevelBias, LevelEstimate, Reference, Surrogate, TrainingSet};
use crate::maps;
use crate::{identify, precursors, preflight, BaselineTrust};
use eha_model::{Fault, FaultLevels, Params, Preflight, Tolerances};

fn precursors_of(unit: &Params, faults: FaultLevels) -> crate::Precursors {
    let pf = Preflight::default();
    let expected = preflight::run_monitor(&Params::nominal(), &pf).unwrap();
    precursors::compute(&preflight::run_unit(unit, &faults, 1, &pf).unwrap(), &expected).unwrap()
}

#[test]
fn a_new_unit_matches_the_monitoring_model() {
    let p = precursors_of(&Params::nominal(), FaultLevels::NONE);
    for name in ["c_xs", "a_xs", "a_xj", "e_ratio_5hz", "e_norm_5hz", "ol_flow_gain"] {
        let v = p.get(name).unwrap();
        assert!((v - 1.0).abs() < 0.05, "{name} = {v}: a new unit behaves as expected");
    }
    assert!(p.get("rho_xs_5hz").unwrap() > 0.999);
    assert!(p.get("fft_xs_distance").unwrap() < 0.05);
    assert_eq!(p.e_raw.len(), Preflight::default().ol_sines.len());
    assert!(p.e_raw.iter().all(|(_, e)| *e < 0.0), "E(tau) of the paper's sign convention on a new unit");
}

#[test]
fn each_fault_moves_its_signature_precursor() {
    let nominal = Params::nominal();
    let base = precursors_of(&nominal, FaultLevels::NONE);
    let at = |f: Fault| precursors_of(&nominal, FaultLevels::NONE.with(f, 0.8).unwrap());
    let moved = |p: &crate::Precursors, name: &str| p.get(name).unwrap() - base.get(name).unwrap();
    // Torque-motor loss: the spool answers the open-loop step with less amplitude (C up, a down).
    let tm = at(Fault::TorqueMotor);
    assert!(moved(&tm, "a_xs") < -0.3 && moved(&tm, "c_xs") > 0.3);
    // Filter clogging: the spool lags the 10 Hz sine (shape correlation drops) and its fast spectrum shrinks.
    let fc = at(Fault::FilterClogging);
    assert!(moved(&fc, "rho_xs_10hz") < -0.01 && moved(&fc, "fft_xs_hi") < -1.0);
    // Spool friction: dead band distorts the spool's sine response.
    let sf = at(Fault::SpoolFriction);
    assert!(moved(&sf, "rho_xs_2hz") < -0.05);
    // Corner rounding: more flow around null, E(tau) per spool power up.
    let cr = at(Fault::CornerRadius);
    assert!(moved(&cr, "e_norm_5hz") > 0.1 && moved(&cr, "ol_flow_gain") > 0.1);
    // Radial clearance: the step's spectrum departs from the expected one.
    let rc = at(Fault::RadialClearance);
    assert!(moved(&rc, "fft_xj_distance") > 0.2);
}

#[test]
fn the_ramp_pairs_see_jack_friction_on_every_unit_and_corner_rounding_the_other_way() {
    let nominal = Params::nominal();
    let tol = Tolerances::default();
    // Units whose null bias leaves the seals pressed either way at the end of the hold (a single ramp saw all of the
    // friction on some of them and none of it on others). Healthy units scatter the slow pairs by sd ~0.04
    // (`eha maps sensitivity`): a rise of a quarter is six of those.
    for seed in 1001..1005 {
        let unit = nominal.with_variability(&tol, seed);
        let healthy = precursors_of(&unit, FaultLevels::NONE);
        let worn = precursors_of(&unit, FaultLevels::NONE.with(Fault::JackFriction, 0.5).unwrap());
        let rounded = precursors_of(&unit, FaultLevels::NONE.with(Fault::CornerRadius, 0.5).unwrap());
        let h = |p: &crate::Precursors, name: &str| p.get(name).unwrap();
        let gain = |p: &crate::Precursors, name: &str| h(p, name) / h(&healthy, name);
        for name in ["hyst_xs_0.3mmps", "hyst_xs_0.8mmps"] {
            // Friction needs a wider opening to hold the slow ramps; rounded lands pass flow before their edge
            // opens, so the same flow needs about half the opening.
            assert!(gain(&worn, name) > 1.25, "unit {seed}: {name} {} -> {}", h(&healthy, name), h(&worn, name));
            assert!(gain(&rounded, name) < 0.6, "unit {seed}: {name} {} -> {}", h(&healthy, name), h(&rounded, name));
        }
        // At 5 mm/s the friction's pressure is a small share of the opening: the fast pair tells the two apart.
        let slow_over_fast = |p: &crate::Precursors| gain(p, "hyst_xs_0.3mmps") / gain(p, "hyst_xs_5mmps");
        assert!(slow_over_fast(&worn) > 1.15, "unit {seed}: {}", slow_over_fast(&worn));
        assert!(slow_over_fast(&rounded) < 0.9, "unit {seed}: {}", slow_over_fast(&rounded));
    }
}

#[test]
fn a_known_load_measures_the_pressure_gain_so_jack_friction_shows_through_any_clearance() {
    let nominal = Params::nominal();
    let tol = Tolerances::default();
    for seed in 1001..1004 {
        let unit = nominal.with_variability(&tol, seed);
        let at = |jack: f64, clearance: f64| {
            let f = FaultLevels::NONE.with(Fault::JackFriction, jack).unwrap();
            precursors_of(&unit, f.with(Fault::RadialClearance, clearance).unwrap())
        };
        let h = |p: &crate::Precursors, name: &str| p.get(name).unwrap();
        let (new, worn, worn_valve, both) = (at(0.0, 0.0), at(1.0, 0.0), at(0.0, 0.5), at(1.0, 0.5));
        // A worn valve's pressure gain is several times smaller: the load needs that much more opening.
        assert!(h(&worn_valve, "load_xs_3mmps_40kn") > 3.0 * h(&new, "load_xs_3mmps_40kn"), "unit {seed}");
        // Unloaded, the same seal friction opens the valve several times further on the worn valve ...
        let rise = |a: &crate::Precursors, b: &crate::Precursors, n: &str| h(b, n) - h(a, n);
        let (sharp, loose) = (rise(&new, &worn, "hyst_xs_3mmps"), rise(&worn_valve, &both, "hyst_xs_3mmps"));
        assert!(loose > 3.0 * sharp, "unit {seed}: hysteresis rise {sharp} on a new valve, {loose} on a worn one");
        // ... but counted in units of the load it moves the loaded-pair precursor by the same amount on both.
        let (sharp, loose) =
            (rise(&new, &worn, "fric_load_3mmps_40kn"), rise(&worn_valve, &both, "fric_load_3mmps_40kn"));
        assert!(sharp > 0.2, "unit {seed}: jack friction at 1 moves fric_load by {sharp}");
        assert!(
            (loose / sharp - 1.0).abs() < 0.15,
            "unit {seed}: fric_load rises {sharp} on a new valve, {loose} on a worn one"
        );
    }
}

#[test]
fn a_reduced_supply_measures_the_corner_underlap_whatever_the_seals_and_the_clearance() {
    let nominal = Params::nominal();
    let tol = Tolerances::default();
    for seed in 1001..1004 {
        let unit = nominal.with_variability(&tol, seed);
        let at = |corner: f64, jack: f64, clearance: f64| {
            let f = FaultLevels::NONE.with(Fault::CornerRadius, corner).unwrap();
            let f = f.with(Fault::JackFriction, jack).unwrap().with(Fault::RadialClearance, clearance).unwrap();
            precursors_of(&unit, f)
        };
        let lap = |p: &crate::Precursors| p.get("lap_xs_12mmps_50pct").unwrap();
        let fric = |p: &crate::Precursors| p.get("fric_load_3mmps_40kn").unwrap();
        let (new, sticky) = (at(0.0, 0.0, 0.0), at(0.0, 1.0, 0.0));
        let (rounded, both, loose) = (at(0.1, 0.0, 0.0), at(0.1, 1.0, 0.0), at(0.1, 1.0, 0.5));
        // Why it is needed: a tenth of the corner rounding moves the loaded pair's friction precursor as far as a
        // fifth of the seals' friction range does.
        assert!(fric(&new) - fric(&rounded) > 0.2 * (fric(&sticky) - fric(&new)), "unit {seed}");
        // A new valve has no underlap, sticky seals or not; a tenth of the rounding shows well above that ...
        assert!(lap(&new).abs() < 0.01 && lap(&sticky).abs() < 0.01, "unit {seed}: {} {}", lap(&new), lap(&sticky));
        let rise = lap(&rounded) - lap(&new);
        assert!(rise > 0.02, "unit {seed}: corner 0.1 moves lap_xs by {rise}");
        // ... and the seals' friction at its limit, or a worn clearance on top, change it by far less.
        for (what, p) in [("jack friction 1", &both), ("jack friction 1 and clearance 0.5", &loose)] {
            let d = lap(p) - lap(&rounded);
            assert!(d.abs() < 0.2 * rise, "unit {seed}: {what} moves lap_xs by {d} (corner 0.1: {rise})");
        }
    }
}

#[test]
fn a_ringing_loop_does_not_read_as_a_rounded_corner() {
    // A worn clearance behind a clogged filter leaves the position loop ringing (~10 Hz) through the 12 mm/s ramps,
    // so the jack runs a little off the ramp's speed over the averaging window and the mean opening with it. The
    // underlap precursor amplifies an opening's error by 1 / (1 - sqrt(1/2)) ~ 3.4: uncorrected it read 0.05 on a
    // sharp valve (0.16 corner levels) and -0.07 with the seals' friction at its limit on unit 1002.
    let unit = Params::nominal().with_variability(&Tolerances::default(), 1002);
    for jack in [0.0, 1.0] {
        let f = FaultLevels::from_array([0.4, jack, 0.97, 0.0, 0.0, 0.92]).unwrap();
        let lap = precursors_of(&unit, f).get("lap_xs_12mmps_50pct").unwrap();
        assert!(lap.abs() < 0.035, "jack friction {jack}: a sharp valve reads lap_xs {lap}");
    }
}

#[test]
fn maps_of_the_papers_pair_are_usable_and_identify_it() {
    let nominal = Params::nominal();
    let set =
        maps::build(&nominal, &Tolerances::default(), &Preflight::default(), 11, 100, "test".into(), &|| {}).unwrap();
    assert_eq!(set.maps.len(), 15);
    let (map, swapped) = set.pair(Fault::SpoolFriction, Fault::FilterClogging).unwrap();
    assert!(!swapped);
    assert!(map.chosen.len() >= 2, "the paper's pair has independent usable maps: {:?}", map.chosen);
    // A unit of that pair, identified on its maps.
    let unit = maps::map_unit(&nominal);
    let truth = FaultLevels::NONE.with(Fault::SpoolFriction, 0.45).unwrap().with(Fault::FilterClogging, 0.7).unwrap();
    let p = precursors_of(&unit, truth);
    let est = map.identify(&set, &p.values, 0.05, 2.5, 81).unwrap();
    let ((l1, h1), (l2, h2)) = est.interval;
    assert!(l1 <= 0.45 && 0.45 <= h1 && l2 <= 0.7 && 0.7 <= h2, "{est:?}");
    assert!((est.level.0 - 0.45).abs() < 0.15 && (est.level.1 - 0.7).abs() < 0.15, "{est:?}");
}

#[test]
fn estimator_flags_a_worn_unit_and_leaves_healthy_ones_alone() {
    let nominal = Params::nominal();
    let tol = Tolerances::default();
    let pf = Preflight::default();
    let expected = preflight::run_monitor(&nominal, &pf).unwrap();
    let cases = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 500, 11, 0.4, &|| {}).unwrap();
    let calib = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 80, 12, 0.4, &|| {}).unwrap();
    let s = Surrogate::fit(&TrainingSet::from_cases(&cases), 2, "test".into()).unwrap();
    let est = Estimator::new(s).unwrap().calibrate(&calib, &[]).unwrap();
    let th = AlertThresholds::default();

    for seed in 0..5 {
        let unit = nominal.with_variability(&tol, 100 + seed);
        let tr = preflight::run_unit(&unit, &FaultLevels::NONE, seed, &pf).unwrap();
        let id = identify(&est, &th, &precursors::compute(&tr, &expected).unwrap(), None).unwrap();
        assert!(id.alert <= Alert::Advisory, "healthy unit {seed}: {:?}", id);
    }
    let unit = nominal.with_variability(&tol, 200);
    let truth = FaultLevels::NONE.with(Fault::TorqueMotor, 0.8).unwrap();
    let tr = preflight::run_unit(&unit, &truth, 3, &pf).unwrap();
    let id = identify(&est, &th, &precursors::compute(&tr, &expected).unwrap(), None).unwrap();
    let e = id.estimate[Fault::TorqueMotor.index()];
    assert!((e.level - 0.8).abs() < 0.2 && e.low <= 0.8 && 0.8 <= e.high, "{e:?}");
    assert!(id.alerts[Fault::TorqueMotor.index()] >= Alert::Caution, "{:?}", id.alerts);
    // Names of another preflight definition are refused, not silently mismatched.
    let mut other = precursors::compute(&tr, &expected).unwrap();
    other.names[0] = "something_else".into();
    assert!(est.estimate(&other).is_err());
}

#[test]
fn a_units_own_baseline_narrows_its_estimates() {
    let nominal = Params::nominal();
    let tol = Tolerances::default();
    let pf = Preflight::default();
    let expected = preflight::run_monitor(&nominal, &pf).unwrap();
    let cases = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 500, 13, 0.4, &|| {}).unwrap();
    let calib = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 80, 14, 0.4, &|| {}).unwrap();
    let s = Surrogate::fit(&TrainingSet::from_cases(&cases), 2, "test".into()).unwrap();
    assert!(s.relative.as_ref().is_some_and(|r| r.components > 0), "500 cases fit a relative model");
    let healthy = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 40, 15, 1.0, &|| {}).unwrap();
    let est = Estimator::new(s).unwrap().calibrate(&calib, &healthy).unwrap();
    // The mean error by level on monitored units, against their baselines: every growing fault of every case is
    // scored once, in the bin of its true level; the other faults are not.
    let monitored = estimator::simulate_monitored_cases(&nominal, &tol, &pf, &expected, 30, 16, &|| {}).unwrap();
    assert!(est.level_bias().is_none());
    let est = est.calibrate_bias(&monitored).unwrap();
    let table = est.level_bias().unwrap();
    assert_eq!(table.reference, Reference::Baseline);
    for f in Fault::ALL {
        let d = f.index();
        let mut want = [0usize; estimator::BIAS_BINS];
        for m in monitored.iter().filter(|m| m.growing[d]) {
            want[((m.case.levels[d] * 10.0) as usize).min(9)] += 1;
        }
        assert_eq!(table.count[d], want, "{f:?}");
        assert!(table.mean[d].iter().zip(&table.rms[d]).all(|(m, r)| m.abs() <= r + 1e-12), "{f:?}: |mean| <= rms");
    }
    // How high healthy units' intervals reach, per reference: the highest of the healthy calibration checks, and
    // for jack friction, which the checks resolve worst, higher than for the torque motor; a unit's own baseline
    // resolves the torque motor better than the population does.
    for f in Fault::ALL {
        let top = healthy
            .iter()
            .map(|c| est.estimate_with(&c.precursors, Some(&c.baseline)).unwrap().0)
            .fold(0.0f64, |m, e| m.max(e[f.index()].high));
        assert_eq!(est.healthy_reach(f, Reference::Baseline), top, "{f:?}");
    }
    for reference in [Reference::Population, Reference::Baseline] {
        assert!(
            est.healthy_reach(Fault::JackFriction, reference) > est.healthy_reach(Fault::TorqueMotor, reference),
            "{reference:?}"
        );
    }
    assert!(
        est.healthy_reach(Fault::TorqueMotor, Reference::Baseline)
            < est.healthy_reach(Fault::TorqueMotor, Reference::Population)
    );
    let th = AlertThresholds::default();
    let run = |unit: &Params, levels: FaultLevels, noise: u64| {
        precursors::compute(&preflight::run_unit(unit, &levels, noise, &pf).unwrap(), &expected).unwrap()
    };
    let (mut pop_err, mut rel_err, mut pop_width, mut rel_width) = (0.0, 0.0, 0.0, 0.0);
    let mut qualified = 0;
    for seed in 0..4 {
        let unit = nominal.with_variability(&tol, 300 + seed);
        let baseline = run(&unit, FaultLevels::NONE, 1000 + seed);
        let truth = FaultLevels::NONE.with(Fault::SpoolFriction, 0.5).unwrap();
        let p = run(&unit, truth, 2000 + seed);
        let pop = identify(&est, &th, &p, None).unwrap();
        let rel = identify(&est, &th, &p, Some(&baseline)).unwrap();
        // A worn unit's check never becomes its own reference; a relative identification is no candidate either.
        assert!(!crate::qualifies_as_baseline(&est, &pop), "unit {seed}: spool friction 0.5 taken as a baseline");
        assert!(!crate::qualifies_as_baseline(&est, &rel));
        qualified += usize::from(crate::qualifies_as_baseline(&est, &identify(&est, &th, &baseline, None).unwrap()));
        assert_eq!(pop.reference, Reference::Population);
        assert_eq!(rel.reference, Reference::Baseline);
        let i = Fault::SpoolFriction.index();
        let (e, r) = (pop.estimate[i], rel.estimate[i]);
        assert!(r.low <= 0.5 && 0.5 <= r.high, "unit {seed}: {r:?}");
        pop_err += (e.level - 0.5).abs();
        rel_err += (r.level - 0.5).abs();
        pop_width += e.high - e.low;
        rel_width += r.high - r.low;
    }
    assert!(qualified >= 2, "only {qualified} of 4 healthy units' checks qualify as baselines");
    // The cross-check keeps true healthy baselines (it only drops a baseline that disagrees with the population).
    let mut kept = 0;
    for seed in 0..4 {
        let unit = nominal.with_variability(&tol, 300 + seed);
        let healthy = run(&unit, FaultLevels::NONE, 1000 + seed);
        let p = run(&unit, FaultLevels::NONE.with(Fault::TorqueMotor, 0.5).unwrap(), 3000 + seed);
        let (id, distrusted) =
            crate::identify_checked(&est, &th, &p, Some((&healthy, BaselineTrust::CrossChecked))).unwrap();
        assert_eq!(distrusted, id.reference == Reference::Population);
        kept += usize::from(!distrusted);
        // A repeat check of the healthy unit against its baseline raises nothing, the upper-bound rule included.
        let again = identify(&est, &th, &run(&unit, FaultLevels::NONE, 4000 + seed), Some(&healthy)).unwrap();
        assert_eq!(again.alert, Alert::Nominal, "healthy unit {seed}: {again:?}");
    }
    assert!(kept >= 3, "only {kept} of 4 healthy baselines kept by the cross-check");
    assert!(rel_width < pop_width, "baseline-relative intervals {rel_width} vs population {pop_width}");
    assert!(rel_err < pop_err, "baseline-relative error {rel_err} vs population {pop_err}");
    // A baseline from another preflight definition is refused like any other precursors.
    let unit = nominal.with_variability(&tol, 310);
    let mut other = run(&unit, FaultLevels::NONE, 5);
    other.names[1] = "something_else".into();
    let p = run(&unit, FaultLevels::NONE, 6);
    assert!(est.estimate_with(&p, Some(&other)).is_err());
    // The prognostics chain does not fail on it: the baseline is distrusted, the population estimate reported,
    // however much it is trusted.
    for trust in [BaselineTrust::CrossChecked, BaselineTrust::Asserted] {
        let (id, distrusted) = crate::identify_checked(&est, &th, &p, Some((&other, trust))).unwrap();
        assert!(distrusted, "{trust:?}");
        assert_eq!(id.reference, Reference::Population);
    }
    // A baseline that already carried wear hides it: the cross-check sees the population's estimate disagree and
    // drops it; one asserted healthy is kept, as it was asserted.
    let unit = nominal.with_variability(&tol, 320);
    let worn = run(&unit, FaultLevels::NONE.with(Fault::TorqueMotor, 0.5).unwrap(), 7);
    let p = run(&unit, FaultLevels::NONE.with(Fault::TorqueMotor, 0.6).unwrap(), 8);
    let (id, distrusted) = crate::identify_checked(&est, &th, &p, Some((&worn, BaselineTrust::CrossChecked))).unwrap();
    assert!(distrusted, "a baseline worn 0.5 kept by the cross-check: {:?}", id.estimate);
    assert_eq!(id.reference, Reference::Population);
    let (id, distrusted) = crate::identify_checked(&est, &th, &p, Some((&worn, BaselineTrust::Asserted))).unwrap();
    assert!(!distrusted);
    assert_eq!(id.reference, Reference::Baseline);
}

#[test]
fn hinges_are_zero_below_their_knot_and_the_distance_above_it() {
    for (j, knot) in estimator::HINGE_KNOTS.iter().enumerate() {
        assert!(estimator::hinge(j, knot - 0.5) < 1e-5, "hinge {j} below its knot");
        let above = estimator::hinge(j, knot + 0.5);
        assert!((above - 0.5).abs() < 1e-5, "hinge {j} 0.5 above its knot: {above}");
        // Rounded at the knot: w ln 2, not a corner.
        assert!((estimator::hinge(j, *knot) - estimator::HINGE_WIDTH * 2f64.ln()).abs() < 1e-12);
    }
}

/// A surrogate of degree 3 on a synthetic training set in which one precursor follows the corner rounding up to 0.4
/// and then stops, as the slow ramp pairs' openings do (`eha maps sensitivity`).
fn kinked_surrogate() -> Surrogate {
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
    let noise = Normal::new(0.0, 0.002).unwrap();
    let c = Fault::CornerRadius.index();
    let (mut levels, mut values, mut baselines) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..1500 {
        let l = estimator::random_levels(&mut rng, 0.4);
        let mut v = vec![l[c].min(0.4) + 0.2 * l[0] + noise.sample(&mut rng)];
        // Other precursors: the other levels, so the residual covariance is well conditioned.
        v.extend((0..6).filter(|d| *d != c).map(|d| l[d] + noise.sample(&mut rng)));
        levels.push(l);
        values.push(v);
        baselines.push((0..6).map(|_| noise.sample(&mut rng) + rng.gen_range(-0.01..0.01)).collect());
    }
    let names = (0..6).map(|i| format!("p{i}")).collect();
    let set = TrainingSet { levels, values, baselines, names };
    Surrogate::fit(&set, 3, "kink".into()).unwrap()
}

/// The surrogate's hinges follow the kink of [`kinked_surrogate`]'s precursor, which the polynomial alone smears into
/// a wave. Measured: residual sd 0.0037 with the hinges (noise 0.002; the kink at 0.4 lies between two knots), 0.0151
/// without them.
#[test]
fn the_surrogate_follows_a_precursor_that_stops_at_a_kink() {
    let s = kinked_surrogate();
    let kinked_sd = s.residual_cov[0].sqrt() * s.scale[0];
    assert!(kinked_sd < 0.005, "residual sd of the kinked precursor {kinked_sd:.4} (noise 0.002)");
}

#[test]
fn a_surrogate_with_a_term_that_is_neither_a_power_nor_a_hinge_is_refused() {
    let good = kinked_surrogate();
    assert!(Estimator::new(good.clone()).is_ok());
    for (d, code) in
        [(Fault::CornerRadius.index(), 42u8), (Fault::SpoolFriction.index(), estimator::MAX_DEGREE as u8 + 1)]
    {
        let mut bad = good.clone();
        bad.terms[1][d] = code;
        let err = Estimator::new(bad).err().expect("refused").to_string();
        assert!(err.contains("term") && err.contains(&code.to_string()), "{err}");
    }
}

/// A fault at its maintenance limit is not read low by the edge of the posterior's box: on a synthetic surrogate
/// whose first precursor follows spool friction with noise worth 0.08 of level (as wide as spool or jack friction's
/// posterior near the limit), the mean reading of a true 1 over 100 noise draws. Measured: 0.916 with a box ending at
/// 1, which cuts every posterior there; 0.956 with the box to [`estimator::LEVEL_BOX_HIGH`] and the reading clipped
/// to 1 (the clipping keeps a little of the bias: a reading cannot exceed the truth at the top).
#[test]
fn a_fault_at_its_limit_is_not_read_low_by_the_edge_of_the_prior() {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(21);
    let (wide, tight) = (Normal::new(0.0, 0.08).unwrap(), Normal::new(0.0, 0.01).unwrap());
    let (mut levels, mut values, mut baselines) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..600 {
        let l = estimator::random_levels(&mut rng, 0.4);
        let mut v = vec![l[0] + wide.sample(&mut rng)];
        v.extend((1..6).map(|d| l[d] + tight.sample(&mut rng)));
        levels.push(l);
        values.push(v);
        baselines.push(vec![0.0; 6]);
    }
    let names: Vec<String> = (0..6).map(|i| format!("p{i}")).collect();
    let set = TrainingSet { levels, values, baselines, names: names.clone() };
    let est = Estimator::new(Surrogate::fit(&set, 2, "edge".into()).unwrap()).unwrap();
    let readings: Vec<f64> = (0..100)
        .map(|_| {
            let mut values = vec![1.0 + wide.sample(&mut rng)];
            values.extend((1..6).map(|_| tight.sample(&mut rng)));
            let p = crate::Precursors { names: names.clone(), values, e_raw: Vec::new() };
            let e = est.estimate(&p).unwrap()[0];
            assert!(e.level <= 1.0 && e.high <= 1.0 && e.low <= e.level, "{e:?}");
            e.level
        })
        .collect();
    let mean = readings.iter().sum::<f64>() / readings.len() as f64;
    assert!(mean > 0.94, "mean reading of a fault at its limit {mean:.3}");
}

/// A synthetic training set of `n` cases in which precursor 0 follows spool friction with a noise that grows five-fold
/// with jack friction (0.01 to 0.05, geometrically), the others their own level with a noise of 0.01.
fn spread_set(n: usize) -> TrainingSet {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(31);
    let (mut levels, mut values, mut baselines) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..n {
        let l = estimator::random_levels(&mut rng, 0.4);
        let mut z = || -> f64 { StandardNormal.sample(&mut rng) };
        let mut v = vec![l[0] + 0.01 * 5f64.powf(l[1]) * z()];
        v.extend((1..6).map(|d| l[d] + 0.01 * z()));
        levels.push(l);
        values.push(v);
        baselines.push((0..6).map(|_| 0.01 * z()).collect());
    }
    TrainingSet { levels, values, baselines, names: (0..6).map(|i| format!("p{i}")).collect() }
}

/// `ln sd` of precursor `j` of `noise` at levels `l`, unclamped.
fn log_sd(noise: &estimator::NoiseModel, j: usize, l: &[f64; 6]) -> f64 {
    noise
        .terms
        .iter()
        .zip(&noise.log_sd[j])
        .map(|(t, c)| c * (0..6).map(|d| l[d].powi(t[d] as i32)).product::<f64>())
        .sum()
}

/// The noise model follows a spread that one fault moves: precursor 0's spread relative to the others' grows
/// five-fold from no jack friction to its limit, and their product stays put (the levels move the weights, not the
/// likelihood's overall scale). A precursor that is precise where the unit is healthy is then weighed there: the
/// spool-friction interval of a unit without jack friction is narrower than with the spreads pooled.
#[test]
fn the_noise_model_follows_a_spread_that_one_fault_moves() {
    let set = spread_set(20000);
    let s = Surrogate::fit(&set, 2, "spread".into()).unwrap();
    let noise = &s.noise;
    assert_eq!(noise.terms.len(), 28, "20000 cases resolve a quadratic in every level");
    let (at0, at1) = ([0.5, 0.0, 0.0, 0.0, 0.0, 0.0], [0.5, 1.0, 0.0, 0.0, 0.0, 0.0]);
    let ratio = |l: &[f64; 6]| (log_sd(noise, 0, l) - log_sd(noise, 2, l)).exp();
    let growth = ratio(&at1) / ratio(&at0);
    assert!((4.0..6.0).contains(&growth), "precursor 0's spread over precursor 2's grows {growth:.2}-fold (truth 5)");
    let total = |l: &[f64; 6]| (0..6).map(|j| log_sd(noise, j, l)).sum::<f64>();
    assert!((total(&at1) - total(&at0)).abs() < 1e-9, "the overall scale moves with the levels");
    // Against the spreads pooled: the same set with its noise model reduced to one spread per precursor.
    let mut pooled = s.clone();
    pooled.noise = Surrogate::fit(&spread_set(400), 2, "small".into()).unwrap().noise;
    assert_eq!(pooled.noise.terms.len(), 1, "400 cases are too few to resolve how the spreads move");
    let k = pooled.precursors.len();
    pooled.noise.log_sd = (0..k).map(|j| vec![0.5 * s.residual_cov[j * k + j].ln()]).collect();
    pooled.noise.log_sd_range = pooled.noise.log_sd.iter().map(|c| [c[0], c[0]]).collect();
    let sd: Vec<f64> = (0..k).map(|j| s.residual_cov[j * k + j].sqrt()).collect();
    pooled.noise.standardised_cov = (0..k * k).map(|i| s.residual_cov[i] / (sd[i / k] * sd[i % k])).collect();
    let (level, fitted, pooled) = (Estimator::new(s.clone()).unwrap(), at0, Estimator::new(pooled).unwrap());
    let p =
        crate::Precursors { names: set.names.clone(), values: vec![0.5, 0.0, 0.0, 0.0, 0.0, 0.0], e_raw: Vec::new() };
    let (a, b) = (level.estimate(&p).unwrap()[0], pooled.estimate(&p).unwrap()[0]);
    assert!((a.level - fitted[0]).abs() < 0.03, "{a:?}");
    assert!(a.high - a.low < b.high - b.low, "level-dependent {a:?} vs pooled {b:?}");
}

#[test]
fn monitored_cases_grow_one_to_three_faults_and_keep_the_others_small() {
    let (nominal, tol, pf) = (Params::nominal(), Tolerances::default(), Preflight::default());
    let expected = preflight::run_monitor(&nominal, &pf).unwrap();
    let cases = estimator::simulate_monitored_cases(&nominal, &tol, &pf, &expected, 24, 3, &|| {}).unwrap();
    let mut large = 0;
    for m in &cases {
        let k = m.growing.iter().filter(|g| **g).count();
        assert!((1..=3).contains(&k), "{:?}", m.growing);
        for d in 0..6 {
            assert!(m.growing[d] || m.case.levels[d] < 0.15, "{:?} {:?}", m.case.levels, m.growing);
            large += usize::from(m.growing[d] && m.case.levels[d] >= 0.15);
        }
    }
    assert!(large > 12, "growing faults span [0, 1]: {large} of the growing levels over 0.15");
    // Too few cases for a table: refused, naming them.
    let s = kinked_surrogate();
    let e = Estimator::new(s).unwrap().calibrate_bias(&cases[..10]).err().unwrap();
    assert!(e.to_string().contains("bias cases"), "{e}");
}

#[test]
fn a_bias_table_is_subtracted_at_the_estimates_level_between_its_counted_bins() {
    // Spool friction: +0.02 up to 0.5, -0.04 from 0.6 up, bin 7 counted too few times; jack friction: no bin counted.
    let mut mean = vec![vec![0.0; 10]; 6];
    let mut count = vec![vec![0usize; 10]; 6];
    for b in 0..10 {
        mean[0][b] = if b < 5 { 0.02 } else { -0.04 };
        count[0][b] = if b == 7 { estimator::BIAS_MIN_CASES - 1 } else { estimator::BIAS_MIN_CASES };
    }
    mean[0][7] = 5.0;
    mean[1] = vec![0.3; 10];
    let t = LevelBias { reference: Reference::Baseline, mean, rms: vec![vec![0.1; 10]; 6], count };
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    assert!(close(t.at(Fault::SpoolFriction, 0.0), 0.02), "flat below the first centre");
    assert!(close(t.at(Fault::SpoolFriction, 0.45), 0.02));
    assert!(close(t.at(Fault::SpoolFriction, 0.50), -0.01), "halfway between 0.45 and 0.55");
    assert!(close(t.at(Fault::SpoolFriction, 0.75), -0.04), "bin 7 skipped");
    assert!(close(t.at(Fault::SpoolFriction, 1.0), -0.04), "flat beyond the last centre");
    assert_eq!(t.at(Fault::JackFriction, 0.5), 0.0, "no counted bin: no correction");
    assert_eq!(t.curve(Fault::SpoolFriction).len(), 9);
    // The whole estimate moves by the error at its median, clipped to [0, 1].
    let e = t.correct(Fault::SpoolFriction, LevelEstimate { level: 0.98, low: 0.9, high: 0.99 });
    assert!(close(e.level, 1.0) && close(e.low, 0.94) && close(e.high, 1.0), "{e:?}");
    let e = t.correct(Fault::SpoolFriction, LevelEstimate { level: 0.01, low: 0.0, high: 0.05 });
    assert!(close(e.level, 0.0) && e.low == 0.0 && close(e.high, 0.03), "{e:?}");
}

/// A hand-made plane correction on a 2 x 3 grid of (jack friction, corner rounding) whose shift at node (i, j) is
/// `0.1 i + 0.01 j`.
fn toy_plane() -> estimator::PlaneCorrection {
    estimator::PlaneCorrection {
        faults: [Fault::JackFriction.index(), Fault::CornerRadius.index()],
        axes: [vec![0.0, 1.0], vec![0.0, 0.1, 0.5]],
        fade: [0.15, 0.3],
        units: 2,
        shift: vec![0.0, 0.01, 0.02, 0.1, 0.11, 0.12],
    }
}

#[test]
fn the_plane_correction_interpolates_its_nodes_and_fades_with_the_other_faults() {
    let p = toy_plane();
    let at = |jack: f64, corner: f64, other: f64| p.shift_at(&[other, jack, 0.0, corner, 0.0, 0.0]);
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    // At the nodes, their values; bilinear between them; flat past the grid's edges.
    assert!(close(at(0.0, 0.1, 0.0), 0.01));
    assert!(close(at(1.0, 0.5, 0.0), 0.12));
    assert!(close(at(0.5, 0.05, 0.0), 0.055), "{}", at(0.5, 0.05, 0.0));
    assert!(close(at(0.25, 0.3, 0.0), 0.75 * 0.015 + 0.25 * 0.115));
    assert!(close(at(1.1, 0.9, 0.0), 0.12));
    // Another fault under the fade's start changes nothing; halfway through the fade, half; past it, nothing.
    assert!(close(at(1.0, 0.5, 0.1), 0.12));
    assert!(close(at(1.0, 0.5, 0.225), 0.06));
    assert_eq!(at(1.0, 0.5, 0.3), 0.0);
    // The warp moves only the first fault, inside the posterior's box.
    let w = p.warp(&[0.1, 1.05, 0.2, 0.5, 0.0, 0.0]);
    assert_eq!(w, [0.1, estimator::LEVEL_BOX_HIGH, 0.2, 0.5, 0.0, 0.0]);
}

#[test]
fn a_plane_correction_takes_out_the_jack_error_it_was_measured_on_and_a_malformed_one_is_refused() {
    let nominal = Params::nominal();
    let tol = Tolerances::default();
    let pf = Preflight::default();
    let expected = preflight::run_monitor(&nominal, &pf).unwrap();
    let cases = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 300, 21, 0.4, &|| {}).unwrap();
    let s = Surrogate::fit(&TrainingSet::from_cases(&cases), 1, "plane".into()).unwrap();
    assert!(s.relative.is_some(), "300 cases fit a degree-1 relative model");
    let plain = Estimator::new(s.clone()).unwrap();
    let grid = estimator::simulate_plane_cases(&nominal, &tol, &pf, &expected, 2, 22, &|| {}).unwrap();
    let n1 = estimator::PLANE_AXES.1.len();
    let nodes = estimator::PLANE_AXES.0.len() * n1;
    assert_eq!(grid.len(), 2 * nodes);
    for (node, c) in &grid {
        let j = c.levels[Fault::JackFriction.index()];
        let r = c.levels[Fault::CornerRadius.index()];
        assert_eq!((j, r), (estimator::PLANE_AXES.0[node / n1], estimator::PLANE_AXES.1[node % n1]));
        let others = [0, 2, 4, 5].map(|d| c.levels[d]);
        assert!(others.iter().all(|v| (0.0..estimator::PLANE_FADE[0]).contains(v)), "{:?}", c.levels);
    }
    let corrected = Estimator::new(s.clone()).unwrap().correct_plane(&grid).unwrap();
    let plane = corrected.surrogate().relative.as_ref().unwrap().plane.clone().unwrap();
    assert_eq!((plane.units, plane.shift.len()), (2, nodes));
    assert!(plane.shift[..n1].iter().all(|v| *v == 0.0), "no shift where jack friction is 0: {:?}", plane.shift);
    // On the cases it was measured on (where jack friction is not 0), the mean error of the jack readings per node
    // shrinks; estimates against the population do not use the correction.
    let node_errors = |e: &Estimator| {
        let mut sum = vec![0.0; nodes];
        for (node, c) in &grid {
            sum[*node] += e.estimate_with(&c.precursors, Some(&c.baseline)).unwrap().0[1].level - c.levels[1];
        }
        sum[n1..].iter().map(|v| (v / 2.0).abs()).sum::<f64>() / (nodes - n1) as f64
    };
    let (before, after) = (node_errors(&plain), node_errors(&corrected));
    assert!(after < 0.8 * before, "mean |jack error| per node {before:.3} -> {after:.3}");
    let p0 = &grid[40].1.precursors;
    assert_eq!(plain.estimate(p0).unwrap(), corrected.estimate(p0).unwrap());
    // A plane whose shifts do not fill its grid is refused by name.
    let mut bad = corrected.surrogate().clone();
    bad.relative.as_mut().unwrap().plane.as_mut().unwrap().shift.pop();
    let e = Estimator::new(bad).err().expect("a short plane is refused").to_string();
    assert!(e.contains("plane correction"), "{e}");
    // Too few cases at a node is an error naming the node.
    let e = Estimator::new(s).unwrap().correct_plane(&grid[..3]).err().unwrap().to_string();
    assert!(e.contains("plane cases at node"), "{e}");
}

/// The training-set minimum a tool checks options against is the one the fit enforces: one case fewer is refused
/// by name (the documented figures are those of the surrogate's terms, hinges included).
#[test]
fn a_training_set_under_the_minimum_is_refused_by_name() {
    use rand::SeedableRng;
    assert_eq!((estimator::min_training_cases(3), estimator::min_training_cases(4)), (228, 480));
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
    let n = estimator::min_training_cases(2) - 1;
    let levels: Vec<[f64; 6]> = (0..n).map(|_| estimator::random_levels(&mut rng, 0.4)).collect();
    let values = levels.iter().map(|l| l.to_vec()).collect();
    let baselines = levels.iter().map(|_| vec![0.0; 6]).collect();
    let names = (0..6).map(|i| format!("p{i}")).collect();
    let set = TrainingSet { levels, values, baselines, names };
    match Surrogate::fit(&set, 2, "small".into()) {
        Err(crate::EstimationError::OutOfRange { field, value, .. }) => {
            assert_eq!((field.as_str(), value), ("training cases", n as f64));
        }
        other => panic!("{n} cases at degree 2 should be refused, got {:?}", other.map(|_| ())),
    }
}
