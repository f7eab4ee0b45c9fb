//! `eha identify`, `eha maps`, `eha evaluate` as a user runs them, on small artefacts in the run's cache folder.

use crate::util::{eha_err, eha_ok};

const FAULTS: [&str; 6] =
    ["spool_friction", "jack_friction", "radial_clearance", "corner_radius", "torque_motor", "filter_clogging"];

/// Small artefact settings, so that the first build takes seconds, in the run's shared cache folder.
fn small() -> Vec<String> {
    ["--resolution", "3", "--healthy-scatter", "20"]
        .into_iter()
        .chain(crate::util::small_estimator_args("240"))
        .map(str::to_string)
        .collect()
}

fn with<'a>(base: &[&'a str], extra: &'a [String]) -> Vec<&'a str> {
    base.iter().cloned().chain(extra.iter().map(String::as_str)).collect()
}

#[test]
fn identify_prints_truth_estimates_alerts_and_precursors_for_all_six_faults() {
    let _serial = crate::util::serial();
    let opts = small();
    let args = [
        "identify",
        "--fault",
        "torque_motor=0.7",
        "--fault",
        "filter_clogging=0.4",
        "--seed",
        "4",
        "--format",
        "json",
    ];
    let out = eha_ok(&with(&args, &opts));
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    for f in FAULTS {
        assert!(v["truth"][f].is_f64(), "truth.{f}");
        let e = &v["estimate"][f];
        let (l, lo, hi) = (e["level"].as_f64().unwrap(), e["low"].as_f64().unwrap(), e["high"].as_f64().unwrap());
        assert!((0.0..=1.0).contains(&lo) && lo <= l && l <= hi && hi <= 1.0, "estimate.{f}: {e}");
        assert!(["nominal", "advisory", "caution", "warning"].contains(&v["alerts"][f].as_str().unwrap()));
    }
    assert_eq!(v["truth"]["torque_motor"], 0.7);
    assert!(["nominal", "advisory", "caution", "warning"].contains(&v["alert"].as_str().unwrap()));
    assert!(v["precursors"]["c_xs"].is_f64() && v["precursors"]["e_ratio_5hz"].is_f64());
    // Two faults given: the paper's map method runs on that pair too.
    assert_eq!(v["map_method"]["pair"][0], "torque_motor");
    // A second run reuses the cached artefacts and gives the same answer.
    let again = eha_ok(&with(&args, &opts));
    let w: serde_json::Value = serde_json::from_str(&again).unwrap();
    assert_eq!(v["estimate"], w["estimate"]);
}

#[test]
fn identify_rejects_bad_faults_by_name() {
    let _serial = crate::util::serial();
    let opts = small();
    let e = eha_err(&with(&["identify", "--fault", "torque=0.5"], &opts));
    assert!(e.contains("torque"), "{e}");
    let e = eha_err(&with(&["identify", "--fault", "torque_motor=2"], &opts));
    assert!(e.contains("torque_motor") && e.contains('2'), "{e}");
    let e = eha_err(&with(&["identify", "--pair", "torque_motor,torque_motor"], &opts));
    assert!(e.contains("--pair"), "{e}");
}

/// Training options the estimator cannot be trained with are refused by name before any preflight is simulated
/// (each message is the option check's, not that of the training step that would fail minutes later), and
/// nothing is cached.
#[test]
fn identify_refuses_estimator_options_it_cannot_train_with() {
    let _serial = crate::util::serial();
    let cache = std::env::temp_dir().join(format!("eha-it-refused-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&cache);
    let cache_arg = cache.to_str().unwrap().to_owned();
    let base = |over: &[(&str, &str)]| -> Vec<String> {
        let mut opts = vec![
            ("--cache-dir", cache_arg.as_str()),
            ("--training", "600"),
            ("--surrogate-degree", "3"),
            ("--calibration", "40"),
            ("--bias-cases", "40"),
            ("--cross-talk-cases", "40"),
            ("--plane-units", "0"),
        ];
        for (k, v) in over {
            opts.iter_mut().find(|(name, _)| name == k).expect("a known option").1 = v;
        }
        ["identify", "--fault", "torque_motor=0.5", "--quiet"]
            .into_iter()
            .chain(opts.into_iter().flat_map(|(k, v)| [k, v]))
            .map(str::to_owned)
            .collect()
    };
    let refused = |over: &[(&str, &str)], expect: &[&str]| {
        let args = base(over);
        let e = eha_err(&args.iter().map(String::as_str).collect::<Vec<_>>());
        for part in expect {
            assert!(e.contains(part), "{over:?}: `{part}` not in {e}");
        }
    };
    refused(&[("--training", "100")], &["--training 100", "--surrogate-degree 3", "at least"]);
    refused(&[("--training", "300"), ("--surrogate-degree", "4")], &["--training 300", "--surrogate-degree 4"]);
    refused(&[("--calibration", "5")], &["--calibration 5", "at least 20"]);
    refused(&[("--plane-units", "1")], &["--plane-units 1"]);
    refused(&[("--cross-talk-cases", "5")], &["--cross-talk-cases 5", "at least 20"]);
    assert!(!cache.exists(), "a refused run writes no cache folder");
}

#[test]
fn maps_inspect_and_evaluate_report_in_json() {
    let _serial = crate::util::serial();
    let opts = small();
    let out = eha_ok(&with(&["maps", "inspect", "--format", "json"], &opts));
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["pairs"].as_array().unwrap().len(), 15);
    assert!(v["pairs"][0]["method_works"].is_boolean());

    let dir = tempfile::tempdir().unwrap();
    let cases = dir.path().join("cases.jsonl");
    let cases_arg = cases.to_str().unwrap();
    let args = ["evaluate", "--cases", "6", "--healthy", "4", "--format", "json", "--cases-out", cases_arg];
    let out = eha_ok(&with(&args, &opts));
    let r: serde_json::Value = serde_json::from_str(&out).unwrap();
    // One line per case, with the truth and the identification of each.
    let lines: Vec<serde_json::Value> =
        std::fs::read_to_string(&cases).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 10);
    assert_eq!(lines.iter().filter(|l| l["kind"] == "healthy").count(), 4);
    for l in &lines {
        for f in FAULTS {
            assert!(l["truth"][f].is_f64(), "truth.{f}: {l}");
            let e = &l["population"]["estimate"][f];
            assert!(e["low"].as_f64() <= e["level"].as_f64() && e["level"].as_f64() <= e["high"].as_f64(), "{l}");
            assert!(e["alert"].is_string(), "{l}");
        }
    }
    assert!(lines[0]["kind"].as_str().unwrap().starts_with("pair:"), "{}", lines[0]);
    let e = eha_err(&with(
        &["evaluate", "--cases", "2", "--healthy", "0", "--cases-out", "/nonexistent/dir/c.jsonl"],
        &opts,
    ));
    assert!(e.contains("--cases-out"), "{e}");
    assert_eq!(r["cases"], 10);
    assert_eq!(r["alerts"]["healthy_units"], 4);
    // This estimator (240 training preflights) has no baseline-relative model, so no healthy unit's check may
    // qualify as its baseline, however nominal it reads.
    assert_eq!(r["alerts"]["healthy_qualifying_as_baseline"], 0, "{}", r["alerts"]);
    for f in FAULTS {
        assert!(r["estimator"]["six"][f]["mae"].is_f64(), "estimator.six.{f}");
        assert!(r["identifiable"][f].is_boolean());
    }
    assert!(r["estimator"]["time_ms"]["p95"].is_f64());
}

/// `eha evaluate-rul` prints the Saxena metrics; fed unbiased estimates (the oracle), the remaining-life chain is
/// accurate late in life, and healthy units raise no remaining-life alarm. Also through the real estimator, briefly.
#[test]
fn evaluate_rul_scores_trajectories_with_the_saxena_metrics() {
    let _serial = crate::util::serial();
    let opts = small();
    let dir = tempfile::tempdir().unwrap();
    let trace = dir.path().join("trace.jsonl");
    let trace_arg = trace.to_str().unwrap();
    let oracle = [
        "evaluate-rul",
        "--trajectories",
        "12",
        "--healthy",
        "3",
        "--oracle-noise",
        "0.005",
        "--format",
        "json",
        "--trace",
        trace_arg,
    ];
    let v: serde_json::Value = serde_json::from_str(&eha_ok(&with(&oracle, &opts))).unwrap();
    // The trace: one line per trajectory (the 12 failing ones and the 3 healthy units), each growing fault's law as
    // data.
    let lines: Vec<serde_json::Value> =
        std::fs::read_to_string(&trace).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 12 + 3);
    assert_eq!(lines.iter().filter(|l| l["eol"].is_f64()).count(), 12, "the failing trajectories have an end of life");
    for g in lines.iter().flat_map(|l| l["growing"].as_array().unwrap()) {
        let law = &g["law"];
        match law["kind"].as_str() {
            Some("linear") => {}
            Some("exponential") => assert!(law["k"].is_f64(), "{law}"),
            Some("rate_change") => assert!(law["at"].is_f64() && law["factor"].is_f64(), "{law}"),
            _ => panic!("a law is data: {law}"),
        }
    }
    let all = &v["all"];
    assert_eq!(all["trajectories"], 12);
    let al75 = all["lambda_0.75"]["alpha_lambda_median"].as_f64().unwrap();
    assert!(al75 >= 0.75, "α-λ at λ = 0.75 with near-perfect estimates: {al75}");
    // With its 95 % Wilson interval, which holds it and is wide over 12 trajectories.
    let ci = &all["lambda_0.75"]["alpha_lambda_median_wilson95"];
    let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
    assert!(lo < al75 && al75 <= hi && hi - lo > 0.2, "Wilson interval [{lo}, {hi}] of {al75} over 12");
    // The clairvoyant predictor's fraction, at the same prediction times: a fraction.
    let clair = all["lambda_0.5"]["alpha_lambda_clairvoyant"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&clair), "clairvoyant α-λ {clair}");
    // The peers at the same checks on the same estimates, each a fraction; on linear wear seen through near-perfect
    // estimates, a least-squares line through all the checks is right late in life.
    for lambda in ["lambda_0.5", "lambda_0.75"] {
        let peers = all[lambda]["alpha_lambda_peers"].as_object().unwrap();
        let names: Vec<&str> = peers.keys().map(String::as_str).collect();
        assert_eq!(names, ["line_all", "line_last_8", "matlab_exponential"], "{lambda}");
        assert!(peers.values().all(|v| v.as_f64().is_some_and(|v| (0.0..=1.0).contains(&v))), "{peers:?}");
    }
    let linear = &v["by_law_of_the_first_fault"]["linear"];
    if linear["trajectories"].as_u64().unwrap() >= 2 {
        let line = linear["lambda_0.75"]["alpha_lambda_peers"]["line_all"].as_f64().unwrap();
        assert!(line >= 0.5, "the all-checks line on linear wear at λ = 0.75: {line}");
    }
    let ph = all["horizon_over_life_median"].as_f64().unwrap();
    assert!((0.5..=1.0).contains(&ph), "prognostic horizon / life {ph}");
    assert_eq!(v["healthy"]["checks_with_rul_caution_or_warning"], 0);
    assert!(v["healthy"]["checks"].as_u64().unwrap() >= 3 * 40);
    assert_eq!(v["bias_corrected"], serde_json::json!([]), "the oracle's estimates are not the estimator's");
    // Grouped by the first fault to fail: every failing trajectory in exactly one group.
    let groups = v["by_first_failing_fault"].as_object().unwrap();
    assert_eq!(groups.values().map(|g| g["trajectories"].as_u64().unwrap()).sum::<u64>(), 12);
    // The oracle's estimates are the truth plus N(0, 0.005), clamped to [0, 1]: no bias and an rms of 0.005 at
    // every level.
    let errors = v["estimate_error_by_level"].as_object().unwrap();
    assert!(!errors.is_empty());
    for (fault, bins) in errors {
        for b in bins.as_array().unwrap().iter().filter(|b| b["n"].as_u64().unwrap() >= 20) {
            let (mean, rms) = (b["mean"].as_f64().unwrap(), b["rms"].as_f64().unwrap());
            assert!(mean.abs() < 0.003 && (0.003..0.008).contains(&rms), "{fault} {b}: mean {mean}, rms {rms}");
        }
    }
    // Through the real chain (detailed-model preflights and the estimator): the figures exist and are in range, on
    // each reference. 600 training preflights: enough for the baseline-relative model; 240 are not, and the
    // baseline references are then refused instead of silently falling back to the population.
    let opts600: Vec<String> = opts.iter().map(|o| if o == "240" { "600".into() } else { o.clone() }).collect();
    for reference in ["acceptance", "first-check", "population"] {
        let real = ["evaluate-rul", "--trajectories", "2", "--healthy", "0", "--checks", "12", "--format", "json"];
        let args: Vec<&str> = with(&real, &opts600).into_iter().chain(["--reference", reference]).collect();
        let v: serde_json::Value = serde_json::from_str(&eha_ok(&args)).unwrap();
        assert_eq!(v["reference"], reference.replace('-', "_"));
        assert_eq!(v["bias_corrected"], serde_json::json!(["spool_friction"]), "the prognostics node's default");
        assert_eq!(v["level_bias_reference"], "baseline", "measured on estimates against each unit's baseline");
        // The estimator's measured cross-talk corrects the trend of estimates against a baseline, not the population's.
        let cross = v["cross_talk"].as_array().unwrap();
        if reference == "population" {
            assert!(cross.is_empty(), "{cross:?}");
        } else {
            assert_eq!(cross.len(), 1, "{cross:?}");
            assert_eq!(
                (cross[0]["fault"].as_str(), cross[0]["other"].as_str()),
                (Some("jack_friction"), Some("corner_radius"))
            );
            assert!(cross[0]["slope"].as_f64().is_some_and(f64::is_finite), "{cross:?}");
        }
        assert_eq!(v["preflights"].as_u64().map(|n| n >= 2 * 11), Some(true), "{}", v["preflights"]);
        // The chain made remaining-life predictions at λ = 0.5 to score (with none, the median is absent).
        let ra = &v["all"]["lambda_0.5"]["relative_accuracy_median"];
        assert!(ra.as_f64().is_some_and(f64::is_finite), "relative accuracy at λ = 0.5: {ra}");
    }
    let real = ["evaluate-rul", "--trajectories", "2", "--checks", "12", "--reference", "acceptance"];
    let err = eha_err(&with(&real, &opts));
    assert!(err.contains("--reference") && err.contains("training"), "{err}");
    let err = eha_err(&["evaluate-rul", "--alpha", "1.5"]);
    assert!(err.contains("--alpha"), "{err}");
    let err = eha_err(&["evaluate-rul", "--bias-corrected", "spool_friction,spool_frcition"]);
    assert!(err.contains("--bias-corrected") && err.contains("spool_frcition"), "{err}");
    let err = eha_err(&["evaluate-rul", "--bias-cases", "5"]);
    assert!(err.contains("--bias-cases"), "{err}");
    // Without the corrections, through the real chain: the report says so.
    let real = ["evaluate-rul", "--trajectories", "1", "--healthy", "0", "--checks", "10", "--format", "json"];
    let args: Vec<&str> =
        with(&real, &opts600).into_iter().chain(["--bias-corrected", "none", "--no-cross-talk"]).collect();
    let v: serde_json::Value = serde_json::from_str(&eha_ok(&args)).unwrap();
    assert_eq!(v["bias_corrected"], serde_json::json!([]));
    assert_eq!(v["cross_talk"], serde_json::json!([]));
}
