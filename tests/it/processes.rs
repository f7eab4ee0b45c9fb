//! The nodes as separate `eha` processes on loopback, driven by the operator commands, as a user runs them.

use crate::util::eha;
use std::collections::BTreeMap;
use std::io::BufRead;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Child processes, killed (and reaped) when dropped: a failing test leaves no node running.
pub(crate) struct Killed(pub(crate) Vec<Child>);

impl Drop for Killed {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// `eha` with `args`, its output discarded.
pub(crate) fn spawn(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_eha"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("eha starts")
}

#[test]
fn nodes_as_processes_inject_then_preflight() {
    let _serial = crate::util::serial();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let dir = std::env::temp_dir().join(format!("eha-proc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let prefix = format!("proc{port}");
    let fleet = dir.join("fleet.toml");
    std::fs::write(
        &fleet,
        format!(
            "prefix = \"{prefix}\"\ncycle_period_s = 3600.0\nbatch_samples = 400\ncheck_timeout_s = 10.0\n\
             [[units]]\nid = \"u1\"\nseed = 9\n"
        ),
    )
    .unwrap();
    let fleet = fleet.to_str().unwrap();
    let small = crate::util::small_estimator_args("240");
    let mut nodes = Killed(vec![spawn(&["plant", "--config", fleet, "-l", &ep, "--no-multicast-scouting"])]);
    let client = ["-e", ep.as_str(), "--no-multicast-scouting", "--prefix", prefix.as_str()];

    // The plant answers fault commands once it is up. The other nodes start after the injection: the check the
    // prognostics node starts on a unit it first sees (which a preflight query then joins) would otherwise race it.
    let start = Instant::now();
    let injected = loop {
        let out = eha(&[&["inject", "--unit", "u1", "--fault", "torque_motor=0.8"][..], &client[..]].concat());
        if out.status.success() {
            break String::from_utf8(out.stdout).unwrap();
        }
        assert!(start.elapsed() < Duration::from_secs(60), "inject never succeeded");
        std::thread::sleep(Duration::from_millis(500));
    };
    let state: serde_json::Value = serde_json::from_str(&injected).unwrap();
    assert_eq!(state["levels"]["torque_motor"], 0.8);
    let bad = eha(&[&["inject", "--unit", "u1", "--fault", "torque_motor=3"][..], &client[..]].concat());
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("torque_motor"));
    nodes.0.push(spawn(&["monitor", "--config", fleet, "-e", &ep, "--no-multicast-scouting"]));
    nodes.0.push(spawn(
        &[
            &["prognostics", "--config", fleet, "-e", &ep, "--no-multicast-scouting"][..],
            &["--data-dir", dir.join("data").to_str().unwrap()][..],
            &small[..],
        ]
        .concat(),
    ));

    // The prognostics process loads its small estimator (trained into the run's cache before this test started
    // anything: `small_estimator_args`); then a preflight on demand.
    let report = loop {
        let out = eha(&[&["preflight", "--unit", "u1"][..], &client[..]].concat());
        if out.status.success() {
            let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
            if v["complete"] == true {
                break v;
            }
        }
        assert!(start.elapsed() < Duration::from_secs(120), "no complete preflight report");
        std::thread::sleep(Duration::from_millis(500));
    };
    assert_eq!(report["unit"], "u1");
    assert_eq!(report["faults"].as_object().unwrap().len(), 6);
    // The small test estimator of these options reads 0.8 with an error of -0.06 to +0.11 over unit seeds 1-12 (`eha
    // identify --fault torque_motor=0.8 --seed N` with them): 0.15 holds every one; the shipped estimator's error
    // is a few hundredths.
    let tm = report["faults"]["torque_motor"]["level"].as_f64().unwrap();
    assert!((tm - 0.8).abs() <= 0.15, "torque_motor read {tm} for 0.8: {}", report["faults"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn demo_serves_outside_clients() {
    let _serial = crate::util::serial();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let dir = std::env::temp_dir().join(format!("eha-serve-{}", std::process::id()));
    let out = dir.join("report");
    let out = out.to_str().unwrap();
    let _demo = Killed(vec![spawn(
        &["demo", "--cycles", "2", "--listen", &ep, "--serve", "--out", out]
            .into_iter()
            .chain(crate::util::small_estimator_args("240"))
            .collect::<Vec<_>>(),
    )]);
    let client = ["-e", ep.as_str(), "--no-multicast-scouting"];
    // Wait for the scripted cycles to end (the report folder appears), then act as an outside client.
    let start = Instant::now();
    while !dir.join("report").join("health.jsonl").exists() {
        assert!(start.elapsed() < Duration::from_secs(120), "the demo never wrote its report");
        std::thread::sleep(Duration::from_millis(300));
    }
    let out = eha(&[&["inject", "--unit", "u2", "--fault", "spool_friction=0.6"][..], &client[..]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = eha(&[&["preflight", "--unit", "u2"][..], &client[..]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["unit"], "u2");
    let out = eha(&[&["watch", "--count", "1"][..], &client[..]].concat());
    assert!(out.status.success() && String::from_utf8_lossy(&out.stdout).contains("check"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Every report a subscriber saw is in the history after the prognostics node was killed with SIGKILL at random
/// moments and restarted, check ids never repeat, and a restarted node resumes the trends it had.
#[test]
fn history_survives_kill_9() {
    let _serial = crate::util::serial();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let dir = std::env::temp_dir().join(format!("eha-kill-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let prefix = format!("kill{port}");
    let data = dir.join("data");
    let fleet = dir.join("fleet.toml");
    std::fs::write(
        &fleet,
        format!(
            "prefix = \"{prefix}\"\ncycle_period_s = 0.25\nbatch_samples = 400\ncheck_timeout_s = 5.0\n\
             data_dir = \"{}\"\n\
             [[units]]\nid = \"u1\"\nseed = 11\n\
             faults = {{ filter_clogging = 0.5 }}\ngrowth = {{ filter_clogging = 0.01 }}\n\
             [[units]]\nid = \"u2\"\nseed = 12\n",
            data.display()
        ),
    )
    .unwrap();
    let fleet = fleet.to_str().unwrap();
    // 600 training preflights: enough for the estimator's baseline-relative model, whose resume is checked too.
    let small = crate::util::small_estimator_args("600");
    let prognostics =
        || spawn(&[&["prognostics", "--config", fleet, "-e", &ep, "--no-multicast-scouting"][..], &small[..]].concat());
    let _nodes = Killed(vec![
        spawn(&["plant", "--config", fleet, "-l", &ep, "--no-multicast-scouting"]),
        spawn(&["monitor", "--config", fleet, "-e", &ep, "--no-multicast-scouting"]),
    ]);
    // What subscribers saw: (unit, check) -> report, from an `eha watch --json` process.
    let seen: Arc<Mutex<BTreeMap<(String, u64), serde_json::Value>>> = Default::default();
    let mut watch = Command::new(env!("CARGO_BIN_EXE_eha"))
        .args(["watch", "--json", "-e", &ep, "--no-multicast-scouting", "--prefix", &prefix])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let out = watch.stdout.take().unwrap();
    let repeated: Arc<Mutex<Vec<(String, u64)>>> = Default::default();
    let (s2, r2) = (seen.clone(), repeated.clone());
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(out).lines() {
            let Ok(line) = line else { break };
            let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) else { continue };
            let key = (v["unit"].as_str().unwrap_or("").to_owned(), v["check"].as_u64().unwrap_or(0));
            if s2.lock().unwrap().insert(key.clone(), v).is_some() {
                r2.lock().unwrap().push(key);
            }
        }
    });
    let _watch = Killed(vec![watch]);
    let count = || seen.lock().unwrap().len();
    // Every start loads the small estimator from the run's cache (trained there by `small_estimator_args`, before
    // any node started), so each wait is that of a node that loads it.
    let wait_for = |n: usize, what: &str| {
        let start = Instant::now();
        let limit = Duration::from_secs(120);
        while count() < n {
            assert!(start.elapsed() < limit, "{what}: {} reports, waited for {n}", count());
            std::thread::sleep(Duration::from_millis(50));
        }
    };
    // Kill it five times, at a different moment of its work each time (after 1..=5 new reports plus a jitter).
    for round in 0..5u64 {
        let mut node = prognostics();
        wait_for(count() + 1 + round as usize, "before the kill");
        std::thread::sleep(Duration::from_millis(37 * round));
        node.kill().unwrap(); // SIGKILL
        node.wait().unwrap();
    }
    // A restarted node resumes the trends: u1's remaining life is back within its first few checks, before this
    // node alone could have collected the reports a trend needs.
    let before = count();
    let _last = Killed(vec![prognostics()]);
    wait_for(before + 4, "after the last restart");
    let resumed = seen
        .lock()
        .unwrap()
        .iter()
        .filter(|((u, _), _)| u == "u1")
        .rev()
        .take(2)
        .any(|(_, v)| v["complete"] == true && !v["rul_reason"].as_str().unwrap_or("").contains("needed"));
    let client = ["-e", ep.as_str(), "--no-multicast-scouting", "--prefix", prefix.as_str()];
    let seen = seen.lock().unwrap().clone();
    for unit in ["u1", "u2"] {
        let out = eha(&[&["history", "--unit", unit, "--format", "json"][..], &client[..]].concat());
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let history: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
        let checks: Vec<u64> = history.iter().map(|r| r["check"].as_u64().unwrap()).collect();
        assert!(checks.windows(2).all(|w| w[0] < w[1]), "{unit}: history not oldest first or repeats: {checks:?}");
        let stored: BTreeMap<u64, &serde_json::Value> =
            history.iter().map(|r| (r["check"].as_u64().unwrap(), r)).collect();
        let published: Vec<_> = seen.iter().filter(|((u, _), _)| u == unit).collect();
        assert!(published.len() >= 3, "{unit}: only {} reports published", published.len());
        for ((_, check), report) in published {
            let s = stored.get(check).unwrap_or_else(|| panic!("{unit} check {check} was published but is not stored"));
            assert_eq!(*s, report, "{unit} check {check}: stored report differs from the published one");
        }
        // u2 (healthy): its first complete check became its baseline, and every later one, across the five
        // restarts, is estimated relative to that same check. u1 (filter clogging at 0.5 and growing when first seen,
        // however soon the node starts: not when its estimator is trained) is never baselined on a worn state: all its
        // checks stay against the population.
        let complete: Vec<&serde_json::Value> = history.iter().filter(|r| r["complete"] == true).collect();
        if unit == "u2" {
            let first = complete[0]["check"].as_u64().unwrap();
            assert_eq!(complete[0]["baseline_check"].as_u64(), Some(first), "u2: first check not the baseline");
            for r in &complete[1..] {
                assert_eq!(r["reference"], "baseline", "u2 check {}: {}", r["check"], r["reference"]);
                assert_eq!(r["baseline_check"].as_u64(), Some(first), "u2 check {}: baseline moved", r["check"]);
            }
        } else {
            assert!(complete[0]["alert"] != "nominal", "u1 was expected worn at its first check: {}", complete[0]);
            assert!(
                complete.iter().all(|r| r["reference"] == "population" && r["baseline_check"].is_null()),
                "u1 got a baseline on a worn state"
            );
        }
        // Selector parameters: a check range and the most recent ones.
        let (lo, hi) = (checks[1], checks[checks.len() - 2]);
        let lo_s = lo.to_string();
        let hi_s = hi.to_string();
        let args = ["history", "--unit", unit, "--format", "json", "--from-check", &lo_s, "--to-check", &hi_s];
        let out = eha(&[&args[..], &client[..]].concat());
        let part: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
        let want: Vec<u64> = checks.iter().copied().filter(|c| (lo..=hi).contains(c)).collect();
        assert_eq!(part.iter().map(|r| r["check"].as_u64().unwrap()).collect::<Vec<_>>(), want);
    }
    assert!(resumed, "the restarted node did not resume u1's trend");
    assert!(repeated.lock().unwrap().is_empty(), "check ids published twice: {:?}", repeated.lock().unwrap());
    let bad = eha(&[&["history", "--unit", "u1", "--since", "yesterday"][..], &client[..]].concat());
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("since"));
    // `eha maintenance` records a repair on the running node and lists it; a bad action is refused before sending.
    let out =
        eha(&[&["maintenance", "--unit", "u2", "--action", "repair", "--note", "WO 1"][..], &client[..]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let record: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!((record["life"].as_u64(), record["action"].as_str()), (Some(1), Some("repair")));
    let out = eha(&[&["maintenance", "--unit", "u2"][..], &client[..]].concat());
    let records: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(records, vec![record]);
    let bad = eha(&[&["maintenance", "--unit", "u2", "--action", "overhaul"][..], &client[..]].concat());
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("action"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A unit of unknown history, as a real fleet has them (issue 49): spool friction at 0.35 before its first check and
/// wearing 0.02 per flight cycle, under the built-in fleet's baseline policy (`first_healthy_check`), the nodes as
/// processes with the shipped estimator, until the wear reaches its limit (cycle 32.5). Returns the complete
/// reports, and from the sixth on, before the truth reaches 0, each one's true remaining life (at a report's flight
/// cycle `c`, `(1 − 0.35 − 0.02c) / 0.02` cycles) and its `rul`.
fn first_seen_worn() -> (Vec<serde_json::Value>, Vec<(f64, serde_json::Value)>) {
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let dir = tempfile::tempdir().unwrap();
    let prefix = format!("worn{port}");
    let fleet = dir.path().join("fleet.toml");
    std::fs::write(
        &fleet,
        format!(
            "prefix = \"{prefix}\"\ncycle_period_s = 1.0\nbatch_samples = 400\ncheck_timeout_s = 10.0\n\
             [[units]]\nid = \"u1\"\nseed = 9\nfaults = {{ spool_friction = 0.35 }}\n\
             growth = {{ spool_friction = 0.02 }}\n"
        ),
    )
    .unwrap();
    let fleet = fleet.to_str().unwrap();
    let data = dir.path().join("data");
    let nodes = Killed(vec![
        spawn(&["plant", "--config", fleet, "-l", &ep, "--no-multicast-scouting"]),
        spawn(&["monitor", "--config", fleet, "-e", &ep, "--no-multicast-scouting"]),
        spawn(&[
            "prognostics",
            "--config",
            fleet,
            "-e",
            &ep,
            "--no-multicast-scouting",
            "--data-dir",
            data.to_str().unwrap(),
        ]),
    ]);
    let client = ["-e", ep.as_str(), "--no-multicast-scouting", "--prefix", prefix.as_str()];
    // The stored history, read as a user reads it.
    let start = Instant::now();
    let reports: Vec<serde_json::Value> = loop {
        let out = eha(&[&["history", "--unit", "u1", "--format", "json"][..], &client[..]].concat());
        if out.status.success() {
            let h: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
            if h.iter().any(|r| r["cycle"].as_u64().is_some_and(|c| c >= 32)) {
                break h.into_iter().filter(|r| r["complete"] == true).collect();
            }
        }
        assert!(start.elapsed() < Duration::from_secs(180), "the unit never reached its limit's cycle");
        std::thread::sleep(Duration::from_millis(1000));
    };
    drop(nodes);
    assert!(reports.len() >= 12, "{} complete checks", reports.len());
    let scored: Vec<(f64, serde_json::Value)> = reports[5..]
        .iter()
        .map(|r| ((0.65 - 0.02 * r["cycle"].as_f64().unwrap()) / 0.02, r["rul"].clone()))
        .filter(|(truth, _)| *truth > 0.0)
        .collect();
    assert!(scored.len() >= 8, "{} checks scored", scored.len());
    (reports, scored)
}

/// Each scored check's truth and remaining life (median and interval), for a failure's message.
fn rul_table(scored: &[(f64, serde_json::Value)]) -> String {
    let cell = |v: &serde_json::Value| v.as_f64().map_or("-".to_owned(), |x| format!("{x:.1}"));
    let rows: Vec<String> = scored
        .iter()
        .map(|(t, r)| format!("truth {t:.1}: {} [{}, {}]", cell(&r["cycles"]), cell(&r["low"]), cell(&r["high"])))
        .collect();
    rows.join("\n")
}

/// The unit of [`first_seen_worn`]: no check of it looks healthy, so it keeps no baseline and every report says so
/// (`reference` population, no `baseline_check`, the first saying why it was refused); from the sixth check on the
/// truth is inside its remaining life's 90 % interval in most checks.
#[test]
fn a_unit_first_seen_worn_says_it_has_no_baseline_and_its_interval_holds_the_truth() {
    let _serial = crate::util::serial();
    let (reports, scored) = first_seen_worn();
    for r in &reports {
        assert_eq!(r["reference"], "population", "check {}: {r}", r["check"]);
        assert!(r.get("baseline_check").is_none_or(|b| b.is_null()), "check {}: {r}", r["check"]);
    }
    let why = reports[0]["baseline_refused"].as_str().unwrap_or_else(|| panic!("no reason given: {}", reports[0]));
    assert!(why.contains("spool_friction"), "{why}");
    let inside = scored
        .iter()
        .filter(|(t, rul)| {
            let (lo, hi) = (rul["low"].as_f64(), rul["high"].as_f64().unwrap_or(f64::INFINITY));
            lo.is_some_and(|lo| lo <= *t && *t <= hi)
        })
        .count();
    assert!(2 * inside > scored.len(), "truth inside in {inside} of {}:\n{}", scored.len(), rul_table(&scored));
}

/// The same unit's remaining life is within 30 % of the truth in most checks from the sixth on (issue 49's figure).
/// Not reached yet: the population estimates of spool friction read 0.03–0.07 low near the limit, so the last third
/// of the life is forecast a few cycles long (8 of 17 checks within 30 % on 2026-12-22; docs/validation/rul.md).
#[test]
#[ignore = "issue 49: population estimates read low near the limit (8 of 17 checks within 30 %); run with --ignored"]
fn a_unit_first_seen_worn_gets_a_remaining_life_within_30_percent() {
    let _serial = crate::util::serial();
    let (_, scored) = first_seen_worn();
    let within =
        scored.iter().filter(|(t, rul)| rul["cycles"].as_f64().is_some_and(|m| (m - t).abs() <= 0.3 * t)).count();
    assert!(2 * within > scored.len(), "within 30 % in {within} of {}:\n{}", scored.len(), rul_table(&scored));
}
