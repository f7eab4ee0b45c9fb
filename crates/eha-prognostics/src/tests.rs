use super::*;

fn est(level: f64) -> LevelEstimate {
    LevelEstimate { level, low: (level - 0.05).max(0.0), high: (level + 0.05).min(1.0) }
}

/// A record whose every fault reads `level`, or `grow` for jack friction's growth per cycle from 0.
fn record(check: u64, cycle: u64, reference: Reference, baseline_check: Option<u64>, jack: f64) -> CheckRecord {
    let mut estimates = [est(0.02); 6];
    estimates[Fault::JackFriction.index()] = est(jack);
    let mut alerts = [Alert::Nominal; 6];
    if jack >= 0.3 {
        alerts[Fault::JackFriction.index()] = Alert::Advisory;
    }
    CheckRecord {
        check,
        cycle,
        life: 0,
        reference,
        baseline_check,
        estimates,
        alerts,
        alert: alerts.iter().copied().max().unwrap_or(Alert::Nominal),
        outside_envelope: false,
    }
}

fn prognosis() -> Prognosis {
    let faults = vec![Fault::JackFriction, Fault::SpoolFriction];
    Prognosis {
        trended_population: faults.clone(),
        trended_baseline: faults,
        level_bias: None,
        cross_talk: Vec::new(),
        unit: RulSettings::default().unit_config(),
        caution_cycles: 30.0,
        warning_cycles: 10.0,
        interval_scale_population: RulSettings::default().interval_scale_population,
    }
}

/// Against a baseline taken at check 3: checks 4.. of jack friction growing 0.01 per cycle from 0.2.
fn growing(from: u64, to: u64, reference: Reference, baseline: Option<u64>) -> Vec<CheckRecord> {
    (from..to).map(|k| record(k, k * 2, reference, baseline, 0.2 + 0.02 * k as f64)).collect()
}

#[test]
fn the_segment_is_the_latest_records_life_reference_and_baseline_back_to_the_first_that_differs() {
    // Population checks, the baseline taken at check 3, checks against it, the baseline dropped at check 9, and
    // population checks since: the trend restarts at the drop (the population checks before the baseline are not
    // part of it, though they are against the same reference).
    let mut all = growing(0, 3, Reference::Population, None);
    all.push(record(3, 6, Reference::Population, Some(3), 0.2));
    all.extend(growing(4, 9, Reference::Baseline, Some(3)));
    all.extend(growing(9, 12, Reference::Population, None));
    let refs: Vec<&CheckRecord> = all.iter().collect();
    let checks = |s: Vec<&CheckRecord>| s.iter().map(|r| r.check).collect::<Vec<_>>();
    assert_eq!(checks(current_segment(&refs)), vec![9, 10, 11]);
    assert_eq!(checks(current_segment(&refs[..9])), vec![4, 5, 6, 7, 8], "against the baseline");
    assert_eq!(checks(current_segment(&refs[..4])), vec![3], "the check that became the baseline stands alone");
    // A new life, and a cycle counter that went back (a reset unit), start a new segment.
    let mut life = all.clone();
    for r in &mut life[10..] {
        r.life = 1;
    }
    let refs: Vec<&CheckRecord> = life.iter().collect();
    assert_eq!(checks(current_segment(&refs)), vec![10, 11]);
    let mut reset = all.clone();
    reset[11].cycle = 1;
    let refs: Vec<&CheckRecord> = reset.iter().collect();
    assert_eq!(checks(current_segment(&refs)), vec![11]);
    assert!(current_segment(&[]).is_empty());
}

#[test]
fn a_growing_fault_gets_a_remaining_life_that_raises_the_alerts_of_a_fault_showing_wear() {
    let records = growing(0, 40, Reference::Baseline, Some(0));
    let refs: Vec<&CheckRecord> = records.iter().collect();
    let a = assess(&refs, &prognosis());
    assert_eq!(a.series.len(), 2);
    assert_eq!(a.series[0].obs.len(), 40);
    let life = a.life.as_ref().expect("assessed");
    let l = life.life.as_ref().expect("jack friction grows toward its limit");
    assert_eq!(a.driver, Some(Fault::JackFriction));
    // 0.2 + 0.02 k at cycle 2 k: at check 39 (cycle 78) the level is 0.98, the limit 2 cycles away.
    assert!(l.median < 10.0, "{l:?}");
    assert_eq!(a.rul_alert, Some(Alert::Warning));
    assert_eq!(a.alert, Alert::Warning);
    assert_eq!(a.alerts[Fault::JackFriction.index()], Alert::Warning);
    assert_eq!(a.alerts[Fault::SpoolFriction.index()], Alert::Nominal, "spool friction stays put");
    // The same short life on a fault whose estimates all read nominal raises nothing: the rule gates on wear.
    let mut quiet = records.clone();
    for r in &mut quiet {
        r.alerts = [Alert::Nominal; 6];
        r.alert = Alert::Nominal;
    }
    let refs: Vec<&CheckRecord> = quiet.iter().collect();
    let q = assess(&refs, &prognosis());
    assert!(q.life.as_ref().unwrap().life.is_some());
    assert_eq!((q.rul_alert, q.alert), (None, Alert::Nominal));
}

#[test]
fn too_few_checks_give_a_reason_and_no_alert() {
    let records = growing(0, 3, Reference::Baseline, Some(0));
    let refs: Vec<&CheckRecord> = records.iter().collect();
    let a = assess(&refs, &prognosis());
    let life = a.life.expect("no error");
    assert!(life.life.is_none());
    assert!(life.reason.unwrap().contains("needed for a trend"));
    assert_eq!(a.rul_alert, None);
}

#[test]
fn the_mean_error_and_the_cross_talk_correct_only_the_estimates_they_were_measured_on() {
    let mut p = prognosis();
    p.level_bias = Some(BiasCurves {
        reference: Some(Reference::Baseline),
        curves: vec![(Fault::SpoolFriction, vec![(0.05, 0.01), (0.95, 0.01)])],
    });
    p.cross_talk =
        vec![eha_rul::CrossTalk { fault: "jack_friction".into(), other: "spool_friction".into(), slope: 1.0 }];
    let against_baseline = growing(0, 10, Reference::Baseline, Some(0));
    let refs: Vec<&CheckRecord> = against_baseline.iter().collect();
    let a = assess(&refs, &p);
    assert_eq!(a.bias_corrected, vec![Fault::SpoolFriction]);
    let spool = &a.series[1];
    assert!((spool.obs[0].level - 0.01).abs() < 1e-12, "0.02 less the mean error 0.01: {:?}", spool.obs[0]);
    assert!((a.series[0].obs[0].level - 0.2).abs() < 1e-12, "jack friction is not in the table");
    assert_eq!(a.cross_talk.len(), 1);
    // Against the population: neither (the table and the slopes were measured against baselines).
    let against_population = growing(0, 10, Reference::Population, None);
    let refs: Vec<&CheckRecord> = against_population.iter().collect();
    let b = assess(&refs, &p);
    assert!(b.bias_corrected.is_empty() && b.cross_talk.is_empty());
    assert!((b.series[1].obs[0].level - 0.02).abs() < 1e-12);
}

#[test]
fn the_faults_followed_depend_on_the_reference() {
    let mut p = prognosis();
    p.trended_population = vec![Fault::SpoolFriction];
    let records = growing(0, 10, Reference::Population, None);
    let refs: Vec<&CheckRecord> = records.iter().collect();
    let names: Vec<String> = assess(&refs, &p).series.into_iter().map(|s| s.name).collect();
    assert_eq!(names, vec!["spool_friction"]);
}

#[test]
fn settings_name_the_bad_field_and_the_alert_rule_gates_on_wear() {
    let r = RulSettings::default();
    assert_eq!((r.caution_cycles, r.warning_cycles), (30.0, 10.0));
    assert_eq!(r.bias_corrected_faults(), vec![Fault::SpoolFriction]);
    assert!(r.validate().is_ok());
    let p = Prognosis { caution_cycles: r.caution_cycles, warning_cycles: r.warning_cycles, ..prognosis() };
    assert_eq!(p.alert(5.0, Alert::Nominal), None, "the trend of nominal estimates extrapolates their scatter");
    assert_eq!(p.alert(5.0, Alert::Advisory), Some(Alert::Warning));
    assert_eq!(p.alert(10.0, Alert::Advisory), Some(Alert::Warning));
    assert_eq!(p.alert(20.0, Alert::Caution), Some(Alert::Caution));
    assert_eq!(p.alert(30.5, Alert::Warning), None);
    let bad = RulSettings { bias_corrected: vec!["spool_frcition".into()], ..RulSettings::default() };
    let e = bad.validate().unwrap_err();
    assert_eq!(e.field, "rul.bias_corrected[0]");
    assert!(e.reason.contains("spool_frcition"), "{e}");
    let e = RulSettings { warning_cycles: 40.0, ..RulSettings::default() }.validate().unwrap_err();
    assert_eq!(e.field, "rul.warning_cycles");
    let e = RulSettings { caution_cycles: f64::NAN, ..RulSettings::default() }.validate().unwrap_err();
    assert_eq!(e.field, "rul.caution_cycles");
    let e = RulSettings { interval_scale_population: 0.5, ..RulSettings::default() }.validate().unwrap_err();
    assert_eq!(e.field, "rul.interval_scale_population");
    let e = RulSettings { interval_scale: f64::NAN, ..RulSettings::default() }.validate().unwrap_err();
    assert!(e.reason.contains("interval_scale"), "{e}");
    let s: RulSettings = toml::from_str("min_reports = 8\ncross_talk = false").unwrap();
    assert_eq!((s.min_reports, s.cross_talk, s.caution_cycles), (8, false, 30.0));
    assert!(toml::from_str::<RulSettings>("min_report = 8").is_err(), "unknown fields are refused");
}

#[test]
fn a_jump_in_the_estimates_is_reported_at_its_check_and_the_trend_restarts_there() {
    // Jack friction at 0.05 for eight checks, then 0.45 and wearing at 0.01 per cycle (a check every 2 cycles).
    let records: Vec<CheckRecord> = (1..=20u64)
        .map(|k| {
            let jack = if k <= 8 { 0.05 } else { 0.45 + 0.01 * (2 * (k - 9)) as f64 };
            record(k, 2 * k, Reference::Baseline, Some(0), jack)
        })
        .collect();
    let refs: Vec<&CheckRecord> = records.iter().collect();
    let a = assess(&refs, &prognosis());
    assert_eq!(a.breaks.len(), 1, "{:?}", a.breaks);
    let b = a.breaks[0];
    assert_eq!((b.fault, b.check), (Fault::JackFriction, 9));
    assert!((b.at.jump - 0.4).abs() < 1e-9 && !b.at.provisional, "{b:?}");
    let jack = a.life.as_ref().unwrap().faults.iter().find(|f| f.name == "jack_friction").unwrap();
    assert_eq!(jack.since_cycle, 18.0, "the trend starts at the break");
    // 0.45 + 0.01·22 = 0.67 at cycle 40: 33 cycles left at 0.01 per cycle.
    let life = a.life.unwrap().life.unwrap();
    assert!((life.median - 33.0).abs() < 33.0 * 0.2, "median {}", life.median);
    // At the jump itself: reported, provisional, and no remaining life until the trend has restarted.
    let a = assess(&refs[..9], &prognosis());
    assert!(a.breaks[0].at.provisional && a.breaks[0].check == 9);
    let l = a.life.unwrap();
    assert!(l.life.is_none() && l.reason.as_deref().unwrap().contains("jack_friction"), "{:?}", l.reason);
}

#[test]
fn a_fault_whose_interval_reaches_the_limit_is_at_limit_with_no_life_left_and_a_warning() {
    // Two checks only, the second's jack friction interval reaching 1: no trend yet, but no life left either.
    let mut records = vec![record(1, 2, Reference::Population, None, 0.7)];
    let mut at = record(2, 4, Reference::Population, None, 0.84);
    at.estimates[Fault::JackFriction.index()].high = 1.0;
    records.push(at);
    let refs: Vec<&CheckRecord> = records.iter().collect();
    let a = assess(&refs, &prognosis());
    assert_eq!(a.at_limit, vec![Fault::JackFriction]);
    let life = a.life.unwrap().life.unwrap();
    assert_eq!((life.median, life.low), (0.0, 0.0));
    assert_eq!(a.driver, Some(Fault::JackFriction));
    assert_eq!(a.alert, Alert::Warning);
}

/// The same estimates read against the population get the wider interval of `interval_scale_population` (their
/// per-unit offset is unseen by the trend), the same median.
#[test]
fn estimates_against_the_population_get_the_wider_interval() {
    let life = |reference: Reference| {
        let recs = growing(0, 20, reference, None);
        let refs: Vec<&CheckRecord> = recs.iter().collect();
        crate::assess(&refs, &prognosis()).life.unwrap().life.unwrap()
    };
    let (base, pop) = (life(Reference::Baseline), life(Reference::Population));
    assert!(prognosis().interval_scale_population > prognosis().unit.interval_scale);
    assert!((pop.median - base.median).abs() < 1e-3 * base.median, "{pop:?} vs {base:?}");
    assert!(pop.low < base.low && pop.high > base.high, "{pop:?} vs {base:?}");
}
