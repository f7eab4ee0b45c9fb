//! The nodes as separate `eha` processes on loopback, driven by the operator commands, as a user runs them.

use crate::util::eha;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

struct Killed(Vec<Child>);

impl Drop for Killed {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn spawn(args: &[&str]) -> Child {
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
    let cache = dir.join("cache");
    let cache = cache.to_str().unwrap();
    let small = ["--cache-dir", cache, "--training", "200", "--calibration", "40", "--quiet"];
    let _nodes = Killed(vec![
        spawn(&["plant", "--config", fleet, "-l", &ep, "--no-multicast-scouting"]),
        spawn(&["monitor", "--config", fleet, "-e", &ep, "--no-multicast-scouting"]),
        spawn(&[&["prognostics", "--config", fleet, "-e", &ep, "--no-multicast-scouting"][..], &small[..]].concat()),
    ]);
    let client = ["-e", ep.as_str(), "--no-multicast-scouting", "--prefix", prefix.as_str()];

    // The plant answers fault commands once it is up.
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

    // The prognostics process trains its (small) estimator first; then a preflight on demand.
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
    assert!(report["faults"]["torque_motor"]["level"].as_f64().unwrap() > 0.4, "{}", report["faults"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn demo_serves_outside_clients() {
    let _serial = crate::util::serial();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let dir = std::env::temp_dir().join(format!("eha-serve-{}", std::process::id()));
    let cache = dir.join("cache");
    let out = dir.join("report");
    let (cache, out) = (cache.to_str().unwrap(), out.to_str().unwrap());
    let _demo = Killed(vec![spawn(&[
        "demo",
        "--cycles",
        "2",
        "--listen",
        &ep,
        "--serve",
        "--out",
        out,
        "--cache-dir",
        cache,
        "--training",
        "200",
        "--calibration",
        "40",
        "--quiet",
    ])]);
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
