//! Behaviour of the trend models, the unit prediction and the metrics.

use crate::metrics::{wilson_interval, Prediction, Profile};
use crate::trend::{ln_gamma_for_tests, ModelKind, Observation, Trend, TrendConfig};
use crate::unit::{assess, current_life_start, FaultSeries, UnitConfig};
use crate::RulError;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64;

/// Noisy observations of `f` at cycles `0..n` (step `dt`), with a 95 % interval of ±1.96 σ.
fn series(f: impl Fn(f64) -> f64, n: usize, dt: f64, sigma: f64, seed: u64) -> Vec<Observation> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let noise = Normal::new(0.0, sigma).unwrap();
    (0..n)
        .map(|i| {
            let t = i as f64 * dt;
            let level = (f(t) + noise.sample(&mut rng)).clamp(0.0, 1.0);
            Observation { cycle: t, level, low: (level - 1.96 * sigma).max(0.0), high: (level + 1.96 * sigma).min(1.0) }
        })
        .collect()
}

fn weight(t: &Trend, k: ModelKind) -> f64 {
    t.model_weights().into_iter().find(|(m, _)| *m == k).unwrap().1
}

#[test]
fn ln_gamma_matches_known_values() {
    for (x, v) in [
        (1.0, 0.0),
        (2.0, 0.0),
        (0.5, 0.572_364_942_924_700_1),
        (10.0, 12.801_827_480_081_469),
        (3.7, 1.428_072_326_665_390_5),
    ] {
        assert!((ln_gamma_for_tests(x) - v).abs() < 1e-8, "lnΓ({x}) = {} vs {v}", ln_gamma_for_tests(x));
    }
}

#[test]
fn evidence_of_the_stationary_model_matches_numerical_integration() {
    // Stationary model y_i ~ N(a, s²σ_i²), a | s² ~ N(m, s²v), s² ~ IG(α, β): the closed-form evidence against a
    // brute-force integral over a and s².
    let obs = series(|_| 0.2, 6, 1.0, 0.05, 9);
    let cfg = TrendConfig::default();
    let (m, v, a0, b0) = (cfg.level_prior_mean, cfg.level_prior_sd.powi(2), cfg.noise_shape, cfg.noise_scale);
    let sig: Vec<f64> = obs.iter().map(|o| ((o.high - o.low) / 3.92).max(cfg.sigma_floor)).collect();
    // Brute force: ∫∫ Π N(y_i; a, s²σ_i²) N(a; m, s²v) IG(s²; a0, b0) da ds².
    let mut total = 0.0;
    let (na, ns) = (2000, 2000);
    let (alo, ahi) = (-1.0, 1.5);
    let (slo, shi) = (1e-4f64.ln(), 10.0f64.ln());
    let da = (ahi - alo) / na as f64;
    let dls = (shi - slo) / ns as f64;
    let ln_ig = |s2: f64| a0 * b0.ln() - ln_gamma_for_tests(a0) - (a0 + 1.0) * s2.ln() - b0 / s2;
    for j in 0..ns {
        let s2 = (slo + (j as f64 + 0.5) * dls).exp();
        let mut inner = 0.0;
        for i in 0..na {
            let a = alo + (i as f64 + 0.5) * da;
            let mut ll = -0.5 * (a - m).powi(2) / (s2 * v) - 0.5 * (2.0 * std::f64::consts::PI * s2 * v).ln();
            for (o, s) in obs.iter().zip(&sig) {
                let var = s2 * s * s;
                ll += -0.5 * (o.level - a).powi(2) / var - 0.5 * (2.0 * std::f64::consts::PI * var).ln();
            }
            inner += ll.exp() * da;
        }
        total += inner * ln_ig(s2).exp() * s2 * dls; // ds² = s² d(ln s²)
    }
    let brute = total.ln();
    let closed = crate::trend::stationary_log_evidence_for_tests(&obs, &cfg);
    assert!((brute - closed).abs() < 1e-3, "brute force {brute} vs closed form {closed}");
}

/// Fraction of `medians` within `rel` of `truth`, and their median.
#[test]
fn evidence_with_correlated_errors_is_the_multivariate_student_t_density() {
    // With errors s·S·C^{1/2} and the conjugate prior, the stationary model's marginal likelihood is a multivariate
    // Student-t: y ~ t_{2a0}(m·1, (b0/a0)(S C S + v·11ᵀ)). The whitened fit must give exactly that density.
    let obs = series(|t| 0.2 + 0.002 * t, 12, 3.0, 0.04, 21);
    let cfg = TrendConfig {
        error_correlation: 0.7,
        error_correlation_length: 0.3,
        memory: f64::INFINITY,
        ..TrendConfig::default()
    };
    let trend = Trend::fit(&obs, &cfg).unwrap();
    let n = obs.len();
    let span = obs[n - 1].cycle - obs[0].cycle;
    let (m, v, a0, b0) = (cfg.level_prior_mean, cfg.level_prior_sd.powi(2), cfg.noise_shape, cfg.noise_scale);
    let sig: Vec<f64> = obs.iter().map(|o| ((o.high - o.low) / 3.92).max(cfg.sigma_floor)).collect();
    let psi = nalgebra::DMatrix::<f64>::from_fn(n, n, |i, j| {
        let c = if i == j {
            1.0
        } else {
            cfg.error_correlation * (-(obs[i].cycle - obs[j].cycle).abs() / (cfg.error_correlation_length * span)).exp()
        };
        (b0 / a0) * (sig[i] * sig[j] * c + v)
    });
    let r = nalgebra::DVector::<f64>::from_fn(n, |i, _| obs[i].level - m);
    let ch = psi.cholesky().unwrap();
    let log_det: f64 = (0..n).map(|i| 2.0 * ch.l()[(i, i)].ln()).sum();
    let q = r.dot(&ch.solve(&r));
    let nu = 2.0 * a0;
    let nf = n as f64;
    let expected = ln_gamma_for_tests((nu + nf) / 2.0)
        - ln_gamma_for_tests(nu / 2.0)
        - 0.5 * nf * (nu * std::f64::consts::PI).ln()
        - 0.5 * log_det
        - 0.5 * (nu + nf) * (1.0 + q / nu).ln();
    let got = trend.log_evidence_for_tests(ModelKind::Stationary);
    assert!((got - expected).abs() < 1e-8, "whitened evidence {got} vs the Student-t density {expected}");
    // And with independent errors the two differ: the correlation is not ignored.
    let indep = Trend::fit(&obs, &TrendConfig { error_correlation: 0.0, ..cfg }).unwrap();
    assert!((indep.log_evidence_for_tests(ModelKind::Stationary) - expected).abs() > 0.1);
}

fn accuracy(medians: &mut [f64], truth: f64, rel: f64) -> (f64, f64) {
    let within = medians.iter().filter(|m| (*m - truth).abs() <= rel * truth).count() as f64 / medians.len() as f64;
    medians.sort_by(f64::total_cmp);
    (within, medians[medians.len() / 2])
}

#[test]
fn a_linear_trend_is_found_and_its_crossing_predicted() {
    // Level 0.1 + 0.01 t observed for 30 cycles (σ = 0.03): 0.4 at cycle 30, 60 cycles to go. Twenty noise draws.
    let mut medians = Vec::new();
    let mut covered = 0;
    for seed in 0..20 {
        let obs = series(|t| 0.1 + 0.01 * t, 31, 1.0, 0.03, seed);
        let trend = Trend::fit(&obs, &TrendConfig::default()).unwrap();
        assert!(weight(&trend, ModelKind::Stationary) < 0.01, "{:?}", trend.model_weights());
        let life = trend.life();
        covered += (life.low < 60.0 && life.high > 60.0) as usize;
        medians.push(life.median);
    }
    let (within, median) = accuracy(&mut medians, 60.0, 0.2);
    assert!(within >= 0.7, "{within} within 20 %: {medians:?}");
    assert!((median - 60.0).abs() < 6.0, "median of medians {median}");
    assert!(covered >= 17, "{covered}/20 intervals cover the truth");
}

#[test]
fn a_healthy_unit_has_no_finite_remaining_life() {
    let obs = series(|_| 0.04, 30, 1.0, 0.03, 2);
    let trend = Trend::fit(&obs, &TrendConfig::default()).unwrap();
    assert!(weight(&trend, ModelKind::Stationary) > 0.5, "{:?}", trend.model_weights());
    let life = trend.life();
    assert!(life.median.is_infinite(), "median {}", life.median);
}

#[test]
fn a_fault_whose_estimates_sit_at_the_top_of_the_scale_has_no_life_left() {
    // A fault that reached its limit 20 checks ago: the estimates, capped at 1, sit just under it.
    let at = |level: f64| Observation { cycle: 0.0, level, low: level - 0.03, high: 1.0 };
    let mut obs: Vec<Observation> =
        (0..30).map(|i| Observation { cycle: i as f64, ..at(0.985 + 0.0004 * i as f64) }).collect();
    let trend = Trend::fit(&obs, &TrendConfig::default()).unwrap();
    let life = trend.life();
    assert_eq!((life.median, life.low, life.high), (0.0, 0.0, 0.0));
    // Below the margin, but the interval still reaches the limit: it cannot be excluded, no life left either.
    for o in &mut obs {
        o.level -= 0.05;
        o.low -= 0.05;
    }
    let trend = Trend::fit(&obs, &TrendConfig::default()).unwrap();
    assert_eq!(trend.life().low, 0.0, "{:?}", trend.life());
    // The whole interval under the limit: the flat history says the fault is not moving.
    for o in &mut obs {
        o.high -= 0.03;
    }
    let trend = Trend::fit(&obs, &TrendConfig::default()).unwrap();
    assert!(trend.life().median > 0.0, "{:?}", trend.life());
}

#[test]
fn an_exponential_trend_beats_the_linear_one_and_is_extrapolated() {
    // Level 0.05 + 0.05 (e^{t/25} − 1), reaching 1 at t = 25 ln 20 = 74.9, observed for 50 cycles.
    let f = |t: f64| 0.05 + 0.05 * ((t / 25.0).exp() - 1.0);
    // The noise here is independent from check to check, and the trend is told so (`error_correlation` 0). With
    // the default, which takes half of each estimate's variance as a smooth error of the estimator, the same
    // histories give 12 of 20 medians within 20 % (not 14) and a median of medians still within 10 %.
    let truth = 25.0 * 20f64.ln() - 50.0;
    let independent = TrendConfig { error_correlation: 0.0, ..TrendConfig::default() };
    let (mut medians, mut default_medians) = (Vec::new(), Vec::new());
    for seed in 0..20 {
        let obs = series(f, 51, 1.0, 0.02, 100 + seed);
        for (cfg, out) in [(&independent, &mut medians), (&TrendConfig::default(), &mut default_medians)] {
            let trend = Trend::fit(&obs, cfg).unwrap();
            let (e, l) = (weight(&trend, ModelKind::Exponential), weight(&trend, ModelKind::Linear));
            assert!(e > l, "exponential {e} linear {l}");
            out.push(trend.life().median);
        }
    }
    let (within, median) = accuracy(&mut medians, truth, 0.2);
    assert!(within >= 0.7, "{within} within 20 %: {medians:?}");
    assert!((median - truth).abs() < 0.1 * truth, "median of medians {median} vs {truth}");
    let (_, median) = accuracy(&mut default_medians, truth, 0.2);
    assert!((median - truth).abs() < 0.1 * truth, "default settings: median of medians {median} vs {truth}");
}

#[test]
fn a_change_of_rate_is_followed() {
    // 0.002/cycle for 40 cycles, then 0.02/cycle: at t = 60 the level is 0.48, 26 cycles to go at the new rate.
    let f = |t: f64| if t < 40.0 { 0.002 * t } else { 0.08 + 0.02 * (t - 40.0) };
    let obs = series(f, 61, 1.0, 0.02, 4);
    let trend = Trend::fit(&obs, &TrendConfig::default()).unwrap();
    let life = trend.life();
    let truth = (1.0 - 0.48) / 0.02;
    assert!(
        (life.median - truth).abs() < 0.2 * truth,
        "median {} vs {truth}; {:?}",
        life.median,
        trend.model_weights()
    );
    assert!(weight(&trend, ModelKind::Linear) < 0.5, "{:?}", trend.model_weights());
}

#[test]
fn the_components_add_up_to_the_model_weights_and_locate_the_change() {
    // The same change of rate as above (0.002/cycle, then 0.02/cycle from cycle 40): the components' weights sum to
    // each model's weight, every change time lies inside the history, and the heaviest `rate_change` component
    // puts the change within one grid step of cycle 40 with the later rate near 0.02/cycle.
    let f = |t: f64| if t < 40.0 { 0.002 * t } else { 0.08 + 0.02 * (t - 40.0) };
    let trend = Trend::fit(&series(f, 61, 1.0, 0.02, 4), &TrendConfig::default()).unwrap();
    let comps = trend.components();
    for (kind, w) in trend.model_weights() {
        let sum: f64 = comps.iter().filter(|c| c.kind == kind).map(|c| c.weight).sum();
        assert!((sum - w).abs() < 1e-12, "{kind:?}: components {sum} vs model {w}");
    }
    let changes: Vec<_> = comps.iter().filter(|c| c.kind == ModelKind::RateChange).collect();
    assert_eq!(changes.len(), TrendConfig::default().change_grid);
    assert!(changes.iter().all(|c| c.change_cycle > 0.0 && c.change_cycle < 60.0), "{changes:?}");
    assert!(comps.iter().filter(|c| c.kind != ModelKind::RateChange).all(|c| c.change_cycle.is_nan()));
    let best = changes.iter().max_by(|a, b| a.weight.total_cmp(&b.weight)).unwrap();
    let step = changes[1].change_cycle - changes[0].change_cycle;
    assert!((best.change_cycle - 40.0).abs() <= step, "change at {} (grid step {step})", best.change_cycle);
    assert!((best.mean[1] - 0.02).abs() < 0.004, "later rate {}", best.mean[1]);
}

#[test]
fn a_recent_change_of_rate_is_followed() {
    // 0.005/cycle for 51 cycles, then 0.015/cycle for the last 9 (the change at 85 % of the span, as a rate change
    // at 70 % of a fault's life is seen at λ = 0.75 of `eha evaluate-rul`): at t = 60 the level is 0.39, 40.7
    // cycles to go at the new rate. A grid whose latest change is at 70 % of the span reads the two rates mixed
    // (about 0.01/cycle, 61 cycles). Twenty noise draws at σ = 0.01, the estimator's check-to-check scatter; 9
    // observations after the change, more than `change_min_obs`.
    let f = |t: f64| if t < 51.0 { 0.005 * t } else { 0.255 + 0.015 * (t - 51.0) };
    let truth = (1.0 - 0.39) / 0.015;
    let mut medians: Vec<f64> = (0..20)
        .map(|seed| Trend::fit(&series(f, 61, 1.0, 0.01, 300 + seed), &TrendConfig::default()).unwrap().life().median)
        .collect();
    let (within, median) = accuracy(&mut medians, truth, 0.2);
    assert!(within >= 0.7, "{within} within 20 %: {medians:?}");
    // The change falls between two points of the change-time grid (5 cycles apart here): the median of the
    // medians is about 15 % late, inside the α = 0.2 cone.
    assert!((median - truth).abs() < 0.2 * truth, "median of medians {median} vs {truth}");
}

#[test]
fn the_90_percent_interval_covers_the_truth_about_as_often_as_it_says() {
    // 200 linear trajectories with random rates and noise, observed over their first half.
    let mut rng = Pcg64::seed_from_u64(77);
    let mut covered = 0;
    let n = 200;
    for k in 0..n {
        let rate = rand::Rng::gen_range(&mut rng, 0.004..0.02);
        let sigma = rand::Rng::gen_range(&mut rng, 0.01..0.05);
        let life = 1.0 / rate;
        let obs = series(|t| rate * t, 25, 0.5 * life / 24.0, sigma, 1000 + k);
        let trend = Trend::fit(&obs, &TrendConfig::default()).unwrap();
        let l = trend.life();
        let truth = life - obs.last().unwrap().cycle;
        if l.low <= truth && truth <= l.high {
            covered += 1;
        }
    }
    let c = covered as f64 / n as f64;
    assert!((0.8..=0.99).contains(&c), "coverage {c}");
}

#[test]
fn same_history_same_answer() {
    let obs = series(|t| 0.1 + 0.01 * t, 20, 1.0, 0.03, 5);
    let a = Trend::fit(&obs, &TrendConfig::default()).unwrap().life();
    let b = Trend::fit(&obs, &TrendConfig::default()).unwrap().life();
    assert_eq!(a, b);
}

#[test]
fn bad_inputs_are_rejected_naming_what() {
    let mut obs = series(|t| 0.01 * t, 10, 1.0, 0.03, 6);
    obs[3].level = f64::NAN;
    assert!(matches!(Trend::fit(&obs, &TrendConfig::default()), Err(RulError::Observation { index: 3, .. })));
    let cfg = TrendConfig { rate_prior_sd: -1.0, ..TrendConfig::default() };
    let e = Trend::fit(&series(|t| 0.01 * t, 10, 1.0, 0.03, 6), &cfg).unwrap_err();
    assert!(e.to_string().contains("rate_prior_sd"), "{e}");
    for memory in [0.0, -1.0, f64::NAN] {
        let cfg = TrendConfig { memory, ..TrendConfig::default() };
        let e = Trend::fit(&series(|t| 0.01 * t, 10, 1.0, 0.03, 6), &cfg).unwrap_err();
        assert!(e.to_string().contains("memory"), "{e}");
    }
    for error_correlation in [-0.1, 1.0, f64::NAN] {
        let cfg = TrendConfig { error_correlation, ..TrendConfig::default() };
        let e = Trend::fit(&series(|t| 0.01 * t, 10, 1.0, 0.03, 6), &cfg).unwrap_err();
        assert!(e.to_string().contains("error_correlation"), "{e}");
    }
    for error_correlation_length in [0.0, f64::INFINITY] {
        let cfg = TrendConfig { error_correlation: 0.5, error_correlation_length, ..TrendConfig::default() };
        let e = Trend::fit(&series(|t| 0.01 * t, 10, 1.0, 0.03, 6), &cfg).unwrap_err();
        assert!(e.to_string().contains("error_correlation_length"), "{e}");
    }
    for change_latest in [0.15, 1.0, f64::NAN] {
        let cfg = TrendConfig { change_latest, ..TrendConfig::default() };
        let e = Trend::fit(&series(|t| 0.01 * t, 10, 1.0, 0.03, 6), &cfg).unwrap_err();
        assert!(e.to_string().contains("change_latest"), "{e}");
    }
    for exp_shape_max in [0.3, 0.1, f64::INFINITY, f64::NAN] {
        let cfg = TrendConfig { exp_shape_max, ..TrendConfig::default() };
        let e = Trend::fit(&series(|t| 0.01 * t, 10, 1.0, 0.03, 6), &cfg).unwrap_err();
        assert!(e.to_string().contains("exp_shape_max"), "{e}");
    }
    for rate_change_prior in [0.0, -1.0, f64::INFINITY, f64::NAN] {
        let cfg = TrendConfig { rate_change_prior, ..TrendConfig::default() };
        let e = Trend::fit(&series(|t| 0.01 * t, 10, 1.0, 0.03, 6), &cfg).unwrap_err();
        assert!(e.to_string().contains("rate_change_prior"), "{e}");
    }
    let u = UnitConfig { min_reports: 1, ..UnitConfig::default() };
    assert!(assess(&[], &u).unwrap_err().to_string().contains("min_reports"));
}

#[test]
fn the_unit_life_is_the_earliest_fault_and_waits_for_history() {
    let cfg = UnitConfig::default();
    let slow = FaultSeries { name: "slow".into(), obs: series(|t| 0.005 * t, 30, 1.0, 0.02, 7) };
    let fast = FaultSeries { name: "fast".into(), obs: series(|t| 0.02 * t, 30, 1.0, 0.02, 8) };
    let u = assess(&[slow.clone(), fast.clone()], &cfg).unwrap();
    let life = u.life.expect("a life");
    assert_eq!(life.driver, "fast");
    // fast: level 0.58 at cycle 29, 21 cycles to go; never later than fast alone.
    assert!((life.median - 21.0).abs() < 0.2 * 21.0, "median {}", life.median);
    let fast_only = assess(&[fast], &cfg).unwrap().life.unwrap();
    assert!(life.median <= fast_only.median + 1e-9);
    let short = FaultSeries { name: "fast".into(), obs: series(|t| 0.02 * t, 4, 1.0, 0.02, 8) };
    let u = assess(&[short], &cfg).unwrap();
    assert!(u.life.is_none() && u.reason.unwrap().contains("needed"));
    let flat = FaultSeries { name: "flat".into(), obs: series(|_| 0.03, 30, 1.0, 0.02, 9) };
    let u = assess(&[flat], &cfg).unwrap();
    assert!(u.life.is_none() && u.reason.unwrap().contains("no resolvable fault trends"));
}

#[test]
fn a_reset_unit_starts_a_new_life() {
    assert_eq!(current_life_start(&[1, 2, 3]), 0);
    assert_eq!(current_life_start(&[1, 2, 3, 1, 2]), 3);
    assert_eq!(current_life_start(&[5, 1, 2, 0, 1]), 3);
    assert_eq!(current_life_start(&[]), 0);
}

fn point(t: f64, median: f64) -> Prediction {
    Prediction { t, draws: vec![median * 0.95, median, median * 1.05] }
}

#[test]
fn saxena_metrics_of_perfect_biased_and_missing_predictions() {
    let eol = 100.0;
    let perfect =
        Profile { t_eol: eol, predictions: (1..10).map(|i| point(i as f64 * 10.0, eol - i as f64 * 10.0)).collect() };
    let a = perfect.alpha_lambda(0.5, 0.2, 0.5).unwrap();
    assert!(a.pass_median && a.pass_mass && (a.relative_accuracy - 1.0).abs() < 1e-12);
    assert_eq!(a.t, 60.0, "t_P = 10, t_λ = 10 + 0.5·90 = 55 -> first prediction at 60");
    let h = perfect.horizon(0.2);
    assert_eq!((h.first, h.stable), (90.0, 90.0));
    assert!(perfect.convergence().unwrap() < 0.6);
    // 40 % late everywhere: fails α-λ, inside the wide PH band only when 0.4 r* <= 20 i.e. r* <= 50.
    let late = Profile {
        t_eol: eol,
        predictions: (1..10).map(|i| point(i as f64 * 10.0, 1.4 * (eol - i as f64 * 10.0))).collect(),
    };
    let a = late.alpha_lambda(0.5, 0.2, 0.5).unwrap();
    assert!(!a.pass_median && !a.pass_mass && (a.relative_accuracy - 0.6).abs() < 1e-9);
    assert_eq!(late.horizon(0.2).first, 50.0);
    // A prediction that goes missing after it was right: first horizon stays, stable one moves.
    let mut gap = perfect.clone();
    gap.predictions[3].draws.clear();
    let h = gap.horizon(0.2);
    assert_eq!((h.first, h.stable), (90.0, 50.0));
    assert!(gap.convergence().unwrap() > perfect.convergence().unwrap());
}

#[test]
fn a_smooth_error_of_the_estimates_is_not_read_as_a_change_of_rate() {
    // A linear fault (0.1 + 0.004 t, at the limit at cycle 225) whose estimates carry a smooth error of the level,
    // ±0.025 severity over a 0.4 period (the shape `eha evaluate-rul --trace` shows for friction), and a little
    // independent scatter; 95 % intervals of ±0.06 as the estimator's. Observed to cycle 150 (level 0.7): 75 to go.
    // Treating the smooth error as independent noise reads its wiggles as accelerations or slowdowns.
    let (mut corr, mut indep) = (Vec::new(), Vec::new());
    for k in 0..16 {
        let phase = k as f64 / 16.0;
        let truth = |t: f64| 0.1 + 0.004 * t;
        let wiggle = |t: f64| 0.025 * (2.0 * std::f64::consts::PI * ((truth(t) - 0.1) / 0.4 + phase)).sin();
        let mut obs = series(|t| truth(t) + wiggle(t), 51, 3.0, 0.004, 300 + k);
        for o in &mut obs {
            (o.low, o.high) = ((o.level - 0.06).max(0.0), (o.level + 0.06).min(1.0));
        }
        let d = TrendConfig::default();
        corr.push(Trend::fit(&obs, &d).unwrap().life().median);
        indep.push(Trend::fit(&obs, &TrendConfig { error_correlation: 0.0, ..d }).unwrap().life().median);
    }
    let err = |v: &[f64]| v.iter().map(|m| (m / 75.0).ln().abs()).sum::<f64>() / v.len() as f64;
    let (wc, _) = accuracy(&mut corr.clone(), 75.0, 0.2);
    let (wi, _) = accuracy(&mut indep.clone(), 75.0, 0.2);
    eprintln!("correlated {wc} {:.3} {corr:?}\nindependent {wi} {:.3} {indep:?}", err(&corr), err(&indep));
    assert!(
        err(&corr) < err(&indep),
        "mean |ln(median / truth)|: correlated {} vs independent {}",
        err(&corr),
        err(&indep)
    );
    assert!(wc > wi, "within 20 %: correlated {wc} vs independent {wi}");
}

#[test]
fn wilson_interval_matches_published_values() {
    // Reference values: statsmodels `proportion_confint(k, n, method="wilson")`, and the closed form at k = 0.
    let close = |(a, b): (f64, f64), (c, d): (f64, f64)| (a - c).abs() < 5e-5 && (b - d).abs() < 5e-5;
    assert!(close(wilson_interval(8, 10, 1.96), (0.49016, 0.94332)), "{:?}", wilson_interval(8, 10, 1.96));
    assert!(close(wilson_interval(161, 200, 1.96), (0.74456, 0.85394)), "{:?}", wilson_interval(161, 200, 1.96));
    let (lo, hi) = wilson_interval(0, 10, 1.96);
    assert_eq!(lo, 0.0);
    assert!((hi - 1.96f64.powi(2) / (10.0 + 1.96f64.powi(2))).abs() < 1e-12);
    assert_eq!(wilson_interval(0, 0, 1.96), (0.0, 1.0));
    // Wider with fewer trials, symmetric in pass / fail.
    let (a, b) = wilson_interval(80, 100, 1.96);
    let (c, d) = wilson_interval(20, 100, 1.96);
    assert!((a - (1.0 - d)).abs() < 1e-12 && (b - (1.0 - c)).abs() < 1e-12);
    assert!(b - a > wilson_interval(800, 1000, 1.96).1 - wilson_interval(800, 1000, 1.96).0);
}

/// A jack friction growing linearly whose estimate slides low by 3 × the drift of a corner rounding that truly
/// stays put (its estimate drifting down by 0.02 over the life): the cross-talk correction gives back the true
/// path, and with it the remaining life; while the other fault truly grows, its drift corrects nothing.
#[test]
fn the_cross_talk_correction_takes_out_the_error_a_quiet_fault_drift_carries() {
    let (n, dt, life) = (30, 4.0, 200.0);
    let corner_drift = |t: f64| -0.02 * t / (n as f64 * dt);
    let jack_true = |t: f64| 0.1 + 0.9 * t / life;
    let obs = |f: &dyn Fn(f64) -> f64| -> Vec<Observation> {
        (0..n)
            .map(|i| {
                let t = i as f64 * dt;
                let l = f(t);
                Observation { cycle: t, level: l, low: l - 0.03, high: l + 0.03 }
            })
            .collect()
    };
    let jack = FaultSeries { name: "jack_friction".into(), obs: obs(&|t| jack_true(t) + 3.0 * corner_drift(t)) };
    let corner = FaultSeries { name: "corner_radius".into(), obs: obs(&|t| 0.08 + corner_drift(t)) };
    let cfg = UnitConfig {
        cross_talk: vec![crate::CrossTalk { fault: "jack_friction".into(), other: "corner_radius".into(), slope: 3.0 }],
        ..Default::default()
    };
    let fixed = crate::unit::correct_cross_talk(&[jack.clone(), corner.clone()], &cfg).unwrap();
    // The corner's trend is stationary with most of its weight, so nearly all of the slid error comes out.
    let start = corner.obs[..cfg.min_reports].iter().map(|o| o.level).sum::<f64>() / cfg.min_reports as f64;
    for (o, raw) in fixed[0].obs.iter().zip(&jack.obs) {
        let full = 3.0 * (0.08 + corner_drift(o.cycle) - start);
        let taken = raw.level - o.level;
        assert!((taken - full).abs() <= 0.2 * full.abs() + 1e-9, "cycle {}: took {taken}, slid {full}", o.cycle);
    }
    assert_eq!(fixed[1], corner, "the other fault's series is left alone");
    let true_rul = life - (n - 1) as f64 * dt;
    let with = assess(&[jack.clone(), corner.clone()], &cfg).unwrap().life.unwrap().median;
    let without = assess(&[jack.clone(), corner.clone()], &UnitConfig::default()).unwrap().life.unwrap().median;
    assert!((with - true_rul).abs() < (without - true_rul).abs(), "{with} vs {without}, truth {true_rul}");
    assert!((with - true_rul).abs() < 0.1 * true_rul, "{with} vs {true_rul}");
    // A corner rounding that truly grows: its trend is not stationary and its drift says nothing of the jack's error.
    let growing = FaultSeries { name: "corner_radius".into(), obs: obs(&|t| 0.08 + 0.4 * t / (n as f64 * dt)) };
    let kept = crate::unit::correct_cross_talk(&[jack.clone(), growing], &cfg).unwrap();
    for (o, raw) in kept[0].obs.iter().zip(&jack.obs) {
        assert!((o.level - raw.level).abs() < 0.01, "cycle {}: moved by {}", o.cycle, raw.level - o.level);
    }
}

#[test]
fn a_cross_talk_of_a_fault_with_itself_or_without_a_finite_slope_is_rejected() {
    let mut cfg = UnitConfig {
        cross_talk: vec![crate::CrossTalk { fault: "jack_friction".into(), other: "jack_friction".into(), slope: 1.0 }],
        ..Default::default()
    };
    assert!(cfg.validate().unwrap_err().to_string().contains("cross_talk"));
    cfg.cross_talk[0].other = "corner_radius".into();
    cfg.cross_talk[0].slope = f64::NAN;
    assert!(cfg.validate().unwrap_err().to_string().contains("cross_talk"));
    cfg.cross_talk[0].slope = 3.0;
    assert!(cfg.validate().is_ok());
}

/// A contamination event: a fault steady at 0.05, jumping to 0.45 at cycle 40, then wearing at 0.01 per cycle.
fn jump_then_wear(t: f64) -> f64 {
    if t < 40.0 {
        0.05
    } else {
        0.45 + 0.01 * (t - 40.0)
    }
}

#[test]
fn a_jump_is_a_break_and_the_trend_forecasts_from_the_wear_after_it() {
    use crate::breaks::{segment, BreakConfig};
    let obs = series(jump_then_wear, 30, 2.0, 0.01, 3);
    let seg = segment(&obs, &BreakConfig::default());
    assert_eq!(seg.breaks.len(), 1, "{:?}", seg.breaks);
    let b = seg.breaks[0];
    assert_eq!(b.cycle, 40.0);
    assert!((b.jump - 0.4).abs() < 0.06, "jump {}", b.jump);
    assert!(!b.provisional);
    // The unit's life from the wear after the jump: 0.45 + 0.01·(58 − 40) = 0.63 at the last check, 37 cycles left.
    let cfg = UnitConfig::default();
    let u = assess(&[FaultSeries { name: "spool_friction".into(), obs: obs.clone() }], &cfg).unwrap();
    let life = u.life.expect("a remaining life");
    assert!((life.median - 37.0).abs() < 37.0 * 0.2, "median {} against 37", life.median);
    assert_eq!(u.breaks.len(), 1);
    assert_eq!(u.faults[0].since_cycle, 40.0);
    // Without the break detection the jump and the wear read as one accelerating curve: far too short.
    let off = UnitConfig { breaks: BreakConfig { enabled: false, ..BreakConfig::default() }, ..cfg };
    let whole = assess(&[FaultSeries { name: "spool_friction".into(), obs }], &off).unwrap().life.unwrap();
    assert!(whole.median < 0.8 * 37.0, "one trend across the jump: {}", whole.median);
}

#[test]
fn smooth_wear_of_every_law_has_no_break() {
    use crate::breaks::{segment, BreakConfig};
    let cfg = BreakConfig::default();
    // 50 checks over a life, from 0.1 to 1: linear, exponential (curvature 3), a rate tripling at 40 %.
    type Law = Box<dyn Fn(f64) -> f64>;
    let laws: [(&str, Law); 3] = [
        ("linear", Box::new(|x: f64| 0.1 + 0.9 * x)),
        ("exponential", Box::new(|x: f64| 0.1 + 0.9 * (3.0 * x).exp_m1() / 3f64.exp_m1())),
        (
            "rate_change",
            Box::new(|x: f64| {
                let r1 = 0.9 / (0.4 + 3.0 * 0.6);
                0.1 + if x < 0.4 { r1 * x } else { r1 * 0.4 + 3.0 * r1 * (x - 0.4) }
            }),
        ),
    ];
    for (name, law) in &laws {
        for seed in 0..20 {
            let obs = series(|t| law(t / 200.0), 50, 4.0, 0.012, seed);
            let seg = segment(&obs, &cfg);
            assert!(seg.breaks.is_empty(), "{name} seed {seed}: {:?}", seg.breaks);
        }
    }
}

#[test]
fn one_disturbed_check_is_an_outlier_once_the_next_is_back_and_a_break_until_then() {
    use crate::breaks::{segment, BreakConfig};
    let cfg = UnitConfig::default();
    let mut obs = series(|t| 0.1 + 0.004 * t, 20, 2.0, 0.01, 5);
    obs[12].level += 0.3;
    obs[12].high += 0.3;
    obs[12].low += 0.3;
    // Seen at the disturbed check: a provisional break, and no remaining life until the trend has restarted.
    let seen = &obs[..13];
    let seg = segment(seen, &BreakConfig::default());
    assert_eq!(seg.breaks.len(), 1);
    assert!(seg.breaks[0].provisional);
    let u = assess(&[FaultSeries { name: "jack_friction".into(), obs: seen.to_vec() }], &cfg).unwrap();
    assert!(u.life.is_none());
    let reason = u.reason.unwrap();
    assert!(reason.contains("jack_friction") && reason.contains("not yet confirmed"), "{reason}");
    // One check later the level is back: an outlier, left out, and the trend is whole again.
    let seg = segment(&obs, &BreakConfig::default());
    assert!(seg.breaks.is_empty(), "{:?}", seg.breaks);
    assert_eq!(seg.outliers, vec![12]);
    let u = assess(&[FaultSeries { name: "jack_friction".into(), obs }], &cfg).unwrap();
    assert_eq!(u.faults[0].outliers, 1);
    assert_eq!(u.faults[0].since_cycle, 0.0);
}

#[test]
fn a_fault_whose_interval_reaches_the_limit_has_no_life_left_even_without_history() {
    // A unit first seen worn: one estimate of 0.84 whose interval reaches 1 (the estimates read low near the top).
    let o = Observation { cycle: 10.0, level: 0.84, low: 0.68, high: 1.0 };
    let cfg = UnitConfig::default();
    let u = assess(&[FaultSeries { name: "spool_friction".into(), obs: vec![o] }], &cfg).unwrap();
    let life = u.life.expect("at the limit");
    assert_eq!((life.median, life.low, life.high), (0.0, 0.0, 0.0));
    assert_eq!(u.at_limit, vec!["spool_friction".to_owned()]);
    // With a history that trends slowly: still 0, the trend's forecast is not taken over the interval.
    let mut obs = series(|t| 0.8 + 0.001 * t, 12, 1.0, 0.01, 2);
    obs.last_mut().unwrap().high = 1.0;
    let u = assess(&[FaultSeries { name: "spool_friction".into(), obs }], &cfg).unwrap();
    assert_eq!(u.life.unwrap().low, 0.0);
    // An interval under the limit: the trend's forecast.
    let obs = series(|t| 0.8 + 0.001 * t, 12, 1.0, 0.01, 2);
    let u = assess(&[FaultSeries { name: "spool_friction".into(), obs }], &cfg).unwrap();
    assert!(u.at_limit.is_empty());
    assert!(u.life.is_none_or(|l| l.low > 0.0));
}

#[test]
fn bad_break_settings_are_rejected_naming_the_field() {
    use crate::breaks::BreakConfig;
    for (b, field) in [
        (BreakConfig { min_jump: 0.0, ..BreakConfig::default() }, "breaks.min_jump"),
        (BreakConfig { window: 1, ..BreakConfig::default() }, "breaks.window"),
        (BreakConfig { min_after: 2, ..BreakConfig::default() }, "breaks.min_after"),
        (BreakConfig { scatter_multiple: f64::NAN, ..BreakConfig::default() }, "breaks.scatter_multiple"),
    ] {
        let cfg = UnitConfig { breaks: b, ..UnitConfig::default() };
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
    }
}

#[test]
fn a_jump_seen_before_the_history_is_long_enough_is_said_with_the_history_it_waits_for() {
    // Seven checks over three flight cycles (checks come faster than cycles), the last one jumping by 0.45: too
    // short a history for a trend, and a change of level the report must not hide behind that.
    let obs = series(|t| if t < 2.9 { 0.05 } else { 0.5 }, 7, 0.5, 0.01, 4);
    let u = assess(&[FaultSeries { name: "torque_motor".into(), obs }], &UnitConfig::default()).unwrap();
    assert!(u.life.is_none());
    let reason = u.reason.unwrap();
    assert!(reason.contains("history spans 3 flight cycles, 5 needed"), "{reason}");
    assert!(reason.contains("`torque_motor` changed level by +0.4") && reason.contains("restarts there"), "{reason}");
    assert_eq!(u.breaks.len(), 1, "{:?}", u.breaks);
}

/// Widening spreads the draws about their median in log cycles: the median, 0 and +∞ stay, every other draw moves
/// away from the median, and the unit's remaining life widened holds the one not widened.
#[test]
fn widening_spreads_the_draws_about_their_median_and_keeps_it() {
    let mut d = vec![0.0, 50.0, 100.0, 200.0, f64::INFINITY];
    crate::unit::widen(&mut d, 2.0);
    assert_eq!(d[0], 0.0);
    assert!((d[1] - 25.0).abs() < 1e-9 && d[2] == 100.0 && (d[3] - 400.0).abs() < 1e-9, "{d:?}");
    assert!(d[4].is_infinite());
    let mut same = vec![10.0, 20.0, 30.0];
    crate::unit::widen(&mut same, 1.0);
    assert_eq!(same, vec![10.0, 20.0, 30.0]);
    // Through the unit: a linear wear, its 90 % interval with and without widening.
    let obs: Vec<Observation> = (0..20)
        .map(|k| {
            let c = k as f64 * 5.0;
            let l = 0.2 + 0.004 * c + 0.01 * ((k * 7 % 5) as f64 - 2.0);
            Observation { cycle: c, level: l, low: l - 0.04, high: l + 0.04 }
        })
        .collect();
    let series = [FaultSeries { name: "spool_friction".into(), obs }];
    let plain = assess(&series, &UnitConfig::default()).unwrap().life.unwrap();
    let wide = assess(&series, &UnitConfig { interval_scale: 1.5, ..UnitConfig::default() }).unwrap();
    let (w, f) = (wide.life.unwrap(), &wide.faults[0].life);
    // The median stays, to the interpolation between the two draws either side of it.
    assert!((w.median - plain.median).abs() < 1e-3 * plain.median, "{} vs {}", w.median, plain.median);
    assert!(w.low < plain.low && w.high > plain.high, "{w:?} vs {plain:?}");
    assert!((f.low - w.low).abs() < 1e-9 && (f.high - w.high).abs() < 1e-9, "one fault: its life is the unit's");
    assert!(UnitConfig { interval_scale: 0.5, ..UnitConfig::default() }.validate().is_err());
}
