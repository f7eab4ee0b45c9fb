//! Recordings on the bus, with the nodes as processes: `eha record` beside a running deployment, then the same
//! checks replayed by a plant from the recordings through a fresh deployment; and a rig's recording (the Python
//! example's) replayed and assessed.

// Each test holds the suite-wide serialisation guard (`util::serial`) for its whole duration, awaits included: that
// is its purpose, and no other task of the test takes it.
#![allow(clippy::await_holding_lock)]

use crate::processes::{spawn, Killed};
use crate::util::{eha, eha_ok};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Checks recorded of the growing fault.
const CHECKS: usize = 20;

fn fleet_file(dir: &Path, prefix: &str, units: &str) -> PathBuf {
    let path = dir.join("fleet.toml");
    let text = format!(
        "prefix = \"{prefix}\"\ncycle_period_s = 1.0\nbatch_samples = 2000\ncheck_timeout_s = 60.0\n\
         baseline = \"first_check\"\n{units}"
    );
    std::fs::write(&path, text).unwrap();
    path
}

/// The plant, the monitor and the prognostics node of `fleet` on a router of their own at `ep`.
/// `then` runs once the router is up, before the nodes start.
fn deployment(fleet: &Path, ep: &str, data: &Path, small: &[&str], then: impl FnOnce()) -> Killed {
    let fleet = fleet.to_str().unwrap();
    let mut nodes = Killed(vec![spawn(&["router", "-l", ep, "--no-multicast-scouting"])]);
    then();
    for node in ["plant", "monitor"] {
        nodes.0.push(spawn(&[node, "--config", fleet, "-e", ep, "--no-multicast-scouting"]));
    }
    let data = data.to_str().unwrap();
    let prog = ["prognostics", "--config", fleet, "-e", ep, "--no-multicast-scouting", "--data-dir", data];
    nodes.0.push(spawn(&[&prog[..], small].concat()));
    nodes
}

/// The unit's stored reports, once at least `n` of them are complete (bounded: 300 s, then the test fails saying
/// how many there were).
fn complete_reports(client: &[&str], unit: &str, n: usize) -> Vec<Value> {
    let start = Instant::now();
    loop {
        let out = eha(&[&["history", "--unit", unit, "--format", "json"][..], client].concat());
        let reports: Vec<Value> =
            if out.status.success() { serde_json::from_slice(&out.stdout).unwrap_or_default() } else { Vec::new() };
        let complete: Vec<Value> = reports.into_iter().filter(|r| r["complete"] == true).collect();
        if complete.len() >= n {
            return complete;
        }
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "{unit}: {} complete reports after 300 s, {n} awaited",
            complete.len()
        );
        std::thread::sleep(Duration::from_millis(500));
    }
}

/// Recording folders under `dir`, once there are `n` (bounded: 300 s).
fn recordings(dir: &Path, n: usize) -> Vec<PathBuf> {
    let start = Instant::now();
    loop {
        let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
            .map(|d| d.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| !is_hidden(p)).collect())
            .unwrap_or_default();
        if found.len() >= n {
            found.sort();
            return found;
        }
        assert!(start.elapsed() < Duration::from_secs(300), "{} recordings after 300 s, {n} awaited", found.len());
        std::thread::sleep(Duration::from_millis(250));
    }
}

fn is_hidden(p: &Path) -> bool {
    p.file_name().is_some_and(|n| n.to_string_lossy().starts_with('.'))
}

/// A report with its check ids (its own and those it names) mapped through `ids` (None: as they are), and its time
/// and freshness (when and how it was served, not what it says) left out.
fn what_it_says(r: &Value, ids: Option<&BTreeMap<u64, u64>>) -> Value {
    let mut r = r.clone();
    let map = |v: &mut Value| {
        if let (Some(c), Some(ids)) = (v.as_u64(), ids) {
            *v = Value::from(ids.get(&c).copied().unwrap_or(u64::MAX));
        }
    };
    let o = r.as_object_mut().unwrap();
    for k in ["time", "status", "since", "missing"] {
        o.remove(k);
    }
    map(o.get_mut("check").unwrap());
    if let Some(b) = o.get_mut("baseline_check") {
        map(b);
    }
    if let Some(Value::Array(breaks)) = o.get_mut("level_breaks") {
        for b in breaks {
            map(b.get_mut("check").unwrap());
        }
    }
    r
}

/// 20 checks of a unit whose torque motor wears, recorded by `eha record` beside the deployment, then replayed by a
/// plant from the recordings through a fresh deployment (new data folders, same fleet file otherwise): every
/// report says what the original said (estimates, alerts, baseline, level breaks, remaining life). The chain is
/// deterministic and the recording keeps the wire's f32 samples exactly, so equal means equal, not close. Once the
/// recordings are used up the unit's token goes. A rig's recording (the Python example's, a unit of its own) is
/// replayed and assessed too.
#[test]
fn recorded_checks_replay_through_a_fresh_deployment_to_the_same_reports() {
    let python = crate::cli_recording::python_with_numpy();
    let _serial = crate::util::serial();
    let small = crate::util::small_estimator_args("240");
    let root = tempfile::tempdir().unwrap();
    let out = root.path().join("recordings");
    let port = crate::nodes::free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let prefix = format!("rec{port}");
    let client = ["-e", ep.as_str(), "--no-multicast-scouting", "--prefix", prefix.as_str()];

    // The original: a wearing torque motor, the recorder subscribed before the nodes start (it records every
    // complete check from the first).
    let first = root.path().join("first");
    std::fs::create_dir_all(&first).unwrap();
    let wearing =
        "[[units]]\nid = \"u1\"\nseed = 9\nfaults = { torque_motor = 0.1 }\ngrowth = { torque_motor = 0.03 }\n";
    let fleet = fleet_file(&first, &prefix, wearing);
    let mut recorder = Command::new(env!("CARGO_BIN_EXE_eha"))
        .args([&["record", "--out", out.to_str().unwrap(), "--unit", "u1"][..], &client[..]].concat())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut said = std::io::BufReader::new(recorder.stderr.take().unwrap());
    let mut nodes = deployment(&fleet, &ep, &first.join("data"), &small, || {
        // The recorder says when it is subscribed; the other nodes start after it, so it sees the first check.
        let mut line = String::new();
        std::io::BufRead::read_line(&mut said, &mut line).unwrap();
        assert!(line.starts_with("recording "), "the recorder said: {line}");
    });
    nodes.0.push(recorder);
    let recorded = recordings(&out.join("u1"), CHECKS);
    let original = complete_reports(&client, "u1", CHECKS);
    drop(nodes);
    let recorded = &recorded[..CHECKS];
    let mut originals: BTreeMap<u64, &Value> = BTreeMap::new();
    for r in &original {
        originals.insert(r["check"].as_u64().unwrap(), r);
    }
    // Each recording is of a check the node reported complete.
    let rec_checks: Vec<u64> = recorded
        .iter()
        .map(|p| {
            let m: Value = serde_json::from_str(&std::fs::read_to_string(p.join("manifest.json")).unwrap()).unwrap();
            m["check"].as_u64().unwrap()
        })
        .collect();
    for c in &rec_checks {
        assert!(originals.contains_key(c), "check {c} recorded but not reported complete");
    }

    // Offline, without a bus: the same folder through `eha identify --recording` gives the node's reports.
    let folder = out.join("u1");
    let identify = [&["identify", "--recording", folder.to_str().unwrap(), "--format", "json"][..], &small[..]];
    let offline: Vec<Value> = serde_json::from_str(&eha_ok(&identify.concat())).unwrap();
    assert!(offline.len() >= CHECKS, "{} offline reports", offline.len());
    for (c, r) in rec_checks.iter().zip(&offline) {
        assert_eq!(what_it_says(r, None), what_it_says(originals[c], None), "check {c} offline says otherwise");
    }

    // A rig's check, written by the Python example for a unit of its own.
    let rig = root.path().join("rig");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/rig/to_recording.py");
    let py = Command::new(&python)
        .arg(&script)
        .args(["--out", rig.join("0000000001-0000000001").to_str().unwrap(), "--eha", env!("CARGO_BIN_EXE_eha")])
        .args(["--unit", "rig1", "--check", "1", "--cycle", "1"])
        .output()
        .unwrap();
    assert!(py.status.success(), "{}", String::from_utf8_lossy(&py.stderr));

    // The replay: a fresh deployment whose plant plays the recordings.
    let second = root.path().join("second");
    std::fs::create_dir_all(&second).unwrap();
    let units = format!(
        "[[units]]\nid = \"u1\"\nseed = 9\nreplay = \"{}\"\n[[units]]\nid = \"rig1\"\nseed = 1\nreplay = \"{}\"\n",
        out.join("u1").display(),
        rig.display()
    );
    let fleet = fleet_file(&second, &prefix, &units);
    let nodes = deployment(&fleet, &ep, &second.join("data"), &small, || ());
    // Fault commands are refused on a replayed unit, naming why (its faults are what its recordings hold).
    let start = Instant::now();
    let refused = loop {
        let out = eha(&[&["inject", "--unit", "u1", "--fault", "torque_motor=0.5"][..], &client[..]].concat());
        assert!(!out.status.success(), "a fault command on a replayed unit was applied");
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        if err.contains("replayed") || start.elapsed() > Duration::from_secs(60) {
            break err;
        }
        std::thread::sleep(Duration::from_millis(500)); // the plant is not up yet: no one answered
    };
    assert!(refused.contains("unit `u1` is replayed from recordings"), "{refused}");
    let replayed = complete_reports(&client, "u1", CHECKS);
    let rig_report = &complete_reports(&client, "rig1", 1)[0];
    assert!(rig_report["faults"].as_object().is_some_and(|f| f.len() == 6), "{rig_report}");
    // The replayed check ids, in order, stand for the recorded ones.
    let ids: BTreeMap<u64, u64> =
        rec_checks.iter().zip(&replayed).map(|(o, r)| (*o, r["check"].as_u64().unwrap())).collect();
    let mut with_life = 0;
    for (c, r) in rec_checks.iter().zip(&replayed) {
        // The original's check ids (its own, its baseline's, its breaks') as the replay numbers them.
        let o = what_it_says(originals[c], Some(&ids));
        assert_eq!(what_it_says(r, None), o, "check {c} replayed says otherwise");
        with_life += usize::from(!r["rul"].is_null());
    }
    assert!(with_life > 0, "no report of the wearing unit gave a remaining life: the comparison left it untested");
    // Used up: the unit's token goes, and the prognostics node says the unit is unreachable.
    let start = Instant::now();
    let unreachable = || {
        let status = eha_ok(&[&["status"][..], &client[..]].concat());
        status.lines().any(|l| l.starts_with("u1 ") && l.contains("unreachable")).then_some(()).ok_or(status)
    };
    while unreachable().is_err() && start.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(500));
    }
    if let Err(status) = unreachable() {
        panic!("u1's recordings are used up but it is not unreachable after 60 s: {status}");
    }
    drop(nodes);
}

/// `eha record`'s core on loopback: a check whose monitor stream never comes is dropped after the timeout, saying
/// what it lacked, and nothing is written; a malformed batch is refused and counted; a complete check that follows is
/// recorded whole.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_recorder_drops_a_check_that_never_completes_and_records_the_next() {
    use eha_nodes::recorder::{self, Event, RecorderConfig};
    use eha_nodes::Counters;
    use eha_proto::keys::{self, Source};
    use std::sync::Arc;
    let _serial = crate::util::serial();
    let ep = vec![format!("tcp/127.0.0.1:{}", crate::nodes::free_port())];
    let sender = eha_nodes::open(eha_nodes::zenoh_config(&ep, &[], false).unwrap()).await.unwrap();
    let rec_s = eha_nodes::open(eha_nodes::zenoh_config(&[], &ep, false).unwrap()).await.unwrap();
    let out = tempfile::tempdir().unwrap();
    let cfg = RecorderConfig {
        prefix: "rtest".into(),
        units: "*".into(),
        out: out.path().to_owned(),
        timeout: Duration::from_secs(1),
        max_open: 4,
        source: "test".into(),
    };
    let (tx, mut events) = tokio::sync::mpsc::unbounded_channel();
    let counters = Arc::new(Counters::default());
    let (_stop, stopped) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(recorder::run(rec_s, cfg, counters.clone(), move |e| drop(tx.send(e)), async move {
        let _ = stopped.await;
    }));
    macro_rules! next {
        () => {
            tokio::time::timeout(Duration::from_secs(60), events.recv()).await.expect("an event within 60 s")
        };
    }
    assert!(matches!(next!(), Some(Event::Subscribed { .. })));
    // The batches of a genuine check (the monitoring model's responses serve as the plant's here).
    let def = eha_model::Preflight::default();
    let traces = eha_estimation::preflight::run_monitor(&eha_model::Params::nominal(), &def).unwrap();
    let publishers = |source| sender.declare_publisher(keys::telemetry("rtest", "u1", source));
    let (plant, monitor) = (publishers(Source::Plant).await.unwrap(), publishers(Source::Monitor).await.unwrap());
    for p in [&plant, &monitor] {
        let start = Instant::now();
        while !p.matching_status().await.unwrap().matching() {
            assert!(start.elapsed() < Duration::from_secs(30), "the recorder's subscriptions never reached the sender");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
    let rejected = counters.rejected();
    plant.put(vec![0xffu8; 32]).await.unwrap();
    for b in eha_nodes::telemetry::to_batches("u1", 1, (5, eha_nodes::wire::reference_conditions()), &traces, 2000) {
        plant.put(eha_proto::encode(&b)).await.unwrap();
    }
    let dropped = next!();
    assert!(
        matches!(&dropped, Some(Event::Dropped { unit, check: 1, why }) if unit == "u1"
            && why.contains("incomplete after 1.0 s") && why.contains("monitor no telemetry")),
        "{dropped:?}"
    );
    assert_eq!(counters.rejected(), rejected + 1, "the malformed batch is refused and counted");
    assert!(!out.path().join("u1").exists(), "nothing is written of a dropped check");
    for b in eha_nodes::telemetry::to_batches("u1", 2, (6, eha_nodes::wire::reference_conditions()), &traces, 2000) {
        plant.put(eha_proto::encode(&b)).await.unwrap();
        monitor.put(eha_proto::encode(&b)).await.unwrap();
    }
    let recorded = next!();
    let Some(Event::Recorded { check: 2, cycle: 6, path, .. }) = recorded else { panic!("{recorded:?}") };
    let rec = eha_nodes::recordings::read(&path, &def, eha_model::sequence::PREFLIGHT_TOML).unwrap();
    assert_eq!((rec.manifest.unit.as_str(), rec.manifest.check, rec.manifest.cycle), ("u1", 2, 6));
    assert!(rec.monitor.is_some());
}
