//! Load and latency: N units checking at the same time through the three nodes in one process (loopback).
//!
//! Prints the reports received, the wall time, the report latency after the last plant batch of its check (as seen
//! by a client on the bus), and the process's CPU time and peak memory.
//! `cargo run --release -p eha-nodes --example fleet_load -- [UNITS] [TRAINING]`
#![allow(missing_docs)]

use eha_estimation::alerts::AlertThresholds;
use eha_estimation::estimator::{self, Estimator, Surrogate, TrainingSet};
use eha_estimation::preflight;
use eha_model::{Params, Preflight, Tolerances};
use eha_nodes::config::{FleetConfig, UnitConfig};
use eha_nodes::{monitor, plant, prognostics, Counters};
use eha_proto::{keys, HealthReport, TelemetryBatch};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

fn proc_stat() -> (f64, u64) {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let f: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let ticks = 100.0;
    let cpu = f.get(11).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0)
        + f.get(12).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let hwm = status
        .lines()
        .find(|l| l.starts_with("VmHWM"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    (cpu / ticks, hwm)
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let mut args = std::env::args().skip(1);
    let units: usize = args.next().map(|a| a.parse().unwrap()).unwrap_or(200);
    let training: usize = args.next().map(|a| a.parse().unwrap()).unwrap_or(400);
    let (nominal, tol, pf) = (Params::nominal(), Tolerances::default(), Preflight::default());
    let expected = preflight::run_monitor(&nominal, &pf).unwrap();
    let cases = estimator::simulate_cases(&nominal, &tol, &pf, &expected, training, 1, 0.4, &|| {}).unwrap();
    let calib = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 60, 2, 0.4, &|| {}).unwrap();
    let healthy = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 30, 3, 1.0, &|| {}).unwrap();
    let est = Arc::new(
        Estimator::new(Surrogate::fit(&TrainingSet::from_cases(&cases), 3, "load".into()).unwrap())
            .unwrap()
            .calibrate(&calib, &healthy)
            .unwrap(),
    );
    let cfg = FleetConfig {
        prefix: "load".into(),
        cycle_period_s: 3600.0,
        batch_samples: 400,
        time_scale: 0.0,
        check_timeout_s: 120.0,
        stale_after_checks: 3,
        data_dir: None,
        rul: Default::default(),
        baseline: Default::default(),
        discover: false,
        max_units: 256,
        limits: Default::default(),
        fault_injection: true,
        units: (0..units)
            .map(|i| UnitConfig {
                id: format!("u{i}"),
                seed: i as u64,
                faults: Default::default(),
                growth: Default::default(),
                baseline: None,
                replay: None,
                conditions: None,
            })
            .collect(),
    };
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let ep = vec![format!("tcp/127.0.0.1:{port}")];
    let open = |l: &[String], c: &[String]| eha_nodes::zenoh_config(l, c, false).unwrap();
    let plant_s = eha_nodes::open(open(&ep, &[])).await.unwrap();
    let mon_s = eha_nodes::open(open(&[], &ep)).await.unwrap();
    let prog_s = eha_nodes::open(open(&[], &ep)).await.unwrap();
    let client = eha_nodes::open(open(&[], &ep)).await.unwrap();
    let never = std::future::pending::<()>;
    tokio::spawn(plant::run(plant_s, cfg.clone(), plant::fleet(&cfg).unwrap(), Arc::new(Counters::default()), never()));
    tokio::spawn(monitor::run(mon_s, cfg.clone(), Arc::new(Counters::default()), never()));
    let data = std::env::temp_dir().join(format!("eha-fleet-load-{}", std::process::id()));
    let store = eha_nodes::store::Store::open(&data).unwrap();
    let deps =
        prognostics::Deps { estimator: est, thresholds: AlertThresholds::default(), store, rul: cfg.rul.clone() };

    // Last plant batch seen per (unit, check), and report arrival times.
    let last_batch: Arc<Mutex<HashMap<(String, u64), Instant>>> = Default::default();
    let lb = last_batch.clone();
    let _tm = client
        .declare_subscriber(keys::telemetry_all(&cfg.prefix, keys::Source::Plant))
        .callback(move |s| {
            if let Ok(b) = eha_proto::decode::<TelemetryBatch>(&s.payload().to_bytes()) {
                lb.lock().unwrap().insert((b.unit, b.check), Instant::now());
            }
        })
        .await
        .unwrap();
    let health = client.declare_subscriber(keys::health_all(&cfg.prefix)).await.unwrap();
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let (cpu0, _) = proc_stat();
    let t0 = Instant::now();
    // The prognostics node's first cycle tick checks every unit it knows: all at the same time.
    tokio::spawn(prognostics::run(prog_s, cfg.clone(), deps, Arc::new(Counters::default()), never()));
    let mut latencies = Vec::new();
    let mut complete = 0;
    let mut got = 0;
    while got < units {
        let Ok(Ok(s)) = tokio::time::timeout(Duration::from_secs(180), health.recv_async()).await else { break };
        let now = Instant::now();
        let r: HealthReport = serde_json::from_slice(&s.payload().to_bytes()).unwrap();
        got += 1;
        complete += usize::from(r.complete);
        if let Some(t) = last_batch.lock().unwrap().get(&(r.unit.clone(), r.check)) {
            latencies.push((now - *t).as_secs_f64() * 1e3);
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    let (cpu1, hwm) = proc_stat();
    latencies.sort_by(|a, b| a.total_cmp(b));
    let q =
        |p: f64| latencies.get(((latencies.len().max(1) - 1) as f64 * p).round() as usize).copied().unwrap_or(f64::NAN);
    println!("{units} units checked at once: {got} reports ({complete} complete) in {wall:.1} s");
    println!(
        "report latency after the last plant batch: p50 {:.1} ms, p95 {:.1} ms, max {:.1} ms",
        q(0.5),
        q(0.95),
        q(1.0)
    );
    println!(
        "process CPU {:.1} s over {wall:.1} s wall (plant simulation included), peak RSS {} MiB",
        cpu1 - cpu0,
        hwm / 1024
    );
    std::process::exit(0);
}
