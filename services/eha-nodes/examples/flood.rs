//! Flood: what a hostile peer on the bus costs the nodes. Three nodes in one process on loopback, four genuine units
//! checked on demand; an attacker session sends, all at once, 1000 concurrent preflight queries on one unit, 10 000
//! spoofed unit tokens and a stream of malformed telemetry batches as fast as it can. Prints the process's resident
//! memory before and after, the genuine units' check latency without and with the flood (median, max), the refusals
//! by reason, and whether every report published is in the history (none lost).
//!
//! `cargo run --release -p eha-nodes --example flood -- [QUERIES] [TOKENS] [FLOOD_SECONDS]`
#![allow(missing_docs)]

use eha_estimation::alerts::AlertThresholds;
use eha_estimation::estimator::{self, Estimator, Surrogate, TrainingSet};
use eha_estimation::preflight;
use eha_model::{Params, Preflight, Tolerances};
use eha_nodes::config::{FleetConfig, UnitConfig};
use eha_nodes::{monitor, plant, prognostics, Counters};
use eha_proto::{keys, HealthReport, HistoryQuery, NodeStatus, Sample, TelemetryBatch, PROTOCOL_VERSION};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Resident and peak resident memory of the process, KiB.
fn memory() -> (u64, u64) {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    (field("VmRSS"), field("VmHWM"))
}

async fn preflight(client: &zenoh::Session, prefix: &str, unit: &str) -> (f64, Option<HealthReport>) {
    let t0 = Instant::now();
    let replies = client.get(keys::preflight(prefix, unit)).timeout(Duration::from_secs(120)).await.unwrap();
    let report = match replies.recv_async().await {
        Ok(r) => r.result().ok().and_then(|s| serde_json::from_slice::<HealthReport>(&s.payload().to_bytes()).ok()),
        Err(_) => None,
    };
    (t0.elapsed().as_secs_f64() * 1e3, report)
}

/// Checks each unit in turn, `rounds` times: each check's latency, ms, and whether it was complete.
async fn genuine(client: &zenoh::Session, prefix: &str, units: &[&str], rounds: usize) -> (Vec<f64>, usize, usize) {
    let (mut lat, mut complete, mut total) = (Vec::new(), 0, 0);
    for _ in 0..rounds {
        for u in units {
            let (ms, r) = preflight(client, prefix, u).await;
            total += 1;
            if r.is_some_and(|r| r.complete) {
                complete += 1;
                lat.push(ms);
            }
        }
    }
    lat.sort_by(|a, b| a.total_cmp(b));
    (lat, complete, total)
}

fn summary(lat: &[f64]) -> String {
    let q = |p: f64| lat.get(((lat.len().max(1) - 1) as f64 * p).round() as usize).copied().unwrap_or(f64::NAN);
    format!("median {:.0} ms, max {:.0} ms over {} checks", q(0.5), q(1.0), lat.len())
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let mut args = std::env::args().skip(1);
    let queries: usize = args.next().map(|a| a.parse().unwrap()).unwrap_or(1000);
    let tokens: usize = args.next().map(|a| a.parse().unwrap()).unwrap_or(10_000);
    let flood_s: f64 = args.next().map(|a| a.parse().unwrap()).unwrap_or(20.0);
    let est = train_estimator();
    let units = ["u1", "u2", "u3", "u4"];
    let cfg = fleet(&units);
    let p = cfg.prefix.clone();
    let (client, attacker, store) = start_nodes(&cfg, est).await;
    // Every report published, to compare with the history at the end.
    let published = Arc::new(std::sync::Mutex::new(Vec::<HealthReport>::new()));
    let pb = published.clone();
    let _health = client
        .declare_subscriber(keys::health_all(&p))
        .callback(move |s| {
            if let Ok(r) = serde_json::from_slice::<HealthReport>(&s.payload().to_bytes()) {
                pb.lock().unwrap().push(r);
            }
        })
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_secs(3)).await;
    // Warm-up: each unit's first checks (and baselines).
    genuine(&client, &p, &units, 1).await;
    let (quiet, quiet_ok, quiet_n) = genuine(&client, &p, &units[1..], 3).await;
    let (rss0, _) = memory();

    // The flood: preflight queries on u1, spoofed tokens, malformed batches, all at once.
    let stop = Arc::new(AtomicBool::new(false));
    let sent = Arc::new(AtomicU64::new(0));
    let mut query_tasks = Vec::new();
    for _ in 0..queries {
        let (a, p) = (attacker.clone(), p.clone());
        query_tasks.push(tokio::spawn(async move {
            let replies = a.get(keys::preflight(&p, "u1")).timeout(Duration::from_secs(120)).await.unwrap();
            replies.recv_async().await.is_ok()
        }));
    }
    let mut spoofed = Vec::new();
    for i in 0..tokens {
        spoofed.push(attacker.liveliness().declare_token(keys::unit_token(&p, &format!("spoof{i}"))).await.unwrap());
    }
    let junk = junk_batches(attacker.clone(), p.clone(), stop.clone(), sent.clone());
    let flood_start = Instant::now();
    let (flooded, flooded_ok, flooded_n) = genuine(&client, &p, &units[1..], 3).await;
    let left = flood_s - flood_start.elapsed().as_secs_f64();
    if left > 0.0 {
        tokio::time::sleep(Duration::from_secs_f64(left)).await;
    }
    stop.store(true, Ordering::Relaxed);
    let _ = junk.await;
    let answered = futures_count(query_tasks).await;
    let flood_secs = flood_start.elapsed().as_secs_f64();
    drop(spoofed);
    tokio::time::sleep(Duration::from_secs(2)).await;
    let (rss1, hwm) = memory();

    // Nothing lost: every report published is in the history, unchanged.
    let published = published.lock().unwrap().clone();
    let mut missing = 0;
    for r in &published {
        let q = HistoryQuery { from_check: Some(r.check), to_check: Some(r.check), ..HistoryQuery::default() };
        if store.history(&r.unit, &q).unwrap().first() != Some(r) {
            missing += 1;
        }
    }
    let replies = client.get(keys::status(&p, "prognostics")).await.unwrap();
    let status: NodeStatus =
        serde_json::from_slice(&replies.recv_async().await.unwrap().result().unwrap().payload().to_bytes()).unwrap();
    println!("flood of {flood_secs:.1} s: {queries} preflight queries on u1, {tokens} spoofed unit tokens, {} malformed batches", sent.load(Ordering::Relaxed));
    println!("genuine checks of u2..u4 without the flood: {} ({quiet_ok}/{quiet_n} complete)", summary(&quiet));
    println!("genuine checks of u2..u4 during the flood:  {} ({flooded_ok}/{flooded_n} complete)", summary(&flooded));
    println!(
        "latency ratio flooded/quiet (medians): {:.2}",
        flooded.get(flooded.len() / 2).copied().unwrap_or(f64::NAN)
            / quiet.get(quiet.len() / 2).copied().unwrap_or(f64::NAN)
    );
    println!("preflight queries on u1 answered (report or busy reply): {answered}/{queries}");
    println!(
        "resident memory: {} MiB before the flood, {} MiB after (peak {} MiB)",
        rss0 / 1024,
        rss1 / 1024,
        hwm / 1024
    );
    println!("monitored units after the flood: {:?}", status.units);
    println!("refused by reason: {:?}", status.rejected);
    println!("reports published: {}, missing from the history: {missing}", published.len());
    std::process::exit(0);
}

/// A small estimator (400 preflights): enough to check units, quick to train.
fn train_estimator() -> Arc<Estimator> {
    let (nominal, tol, pf) = (Params::nominal(), Tolerances::default(), Preflight::default());
    let expected = preflight::run_monitor(&nominal, &pf).unwrap();
    eprintln!("training a small estimator (400 preflights)...");
    let cases = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 400, 1, 0.4, &|| {}).unwrap();
    let calib = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 60, 2, 0.4, &|| {}).unwrap();
    let healthy = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 30, 3, 1.0, &|| {}).unwrap();
    Arc::new(
        Estimator::new(Surrogate::fit(&TrainingSet::from_cases(&cases), 3, "flood".into()).unwrap())
            .unwrap()
            .calibrate(&calib, &healthy)
            .unwrap(),
    )
}

/// The fleet: `units`, checked on demand only (a cycle of an hour).
fn fleet(units: &[&str]) -> FleetConfig {
    FleetConfig {
        prefix: "flood".into(),
        cycle_period_s: 3600.0,
        check_timeout_s: 60.0,
        stale_after_checks: 3,
        units: units
            .iter()
            .enumerate()
            .map(|(i, u)| UnitConfig {
                id: (*u).into(),
                seed: 100 + i as u64,
                faults: Default::default(),
                growth: Default::default(),
                baseline: None,
                replay: None,
                conditions: None,
            })
            .collect(),
        ..FleetConfig::default()
    }
}

/// The three nodes on loopback, each in a session of its own, and the client's and the attacker's sessions; the
/// prognostics node's store.
async fn start_nodes(
    cfg: &FleetConfig,
    est: Arc<Estimator>,
) -> (zenoh::Session, zenoh::Session, eha_nodes::store::Store) {
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let ep = vec![format!("tcp/127.0.0.1:{port}")];
    let open = |l: &[String], c: &[String]| eha_nodes::zenoh_config(l, c, false).unwrap();
    let plant_s = eha_nodes::open(open(&ep, &[])).await.unwrap();
    let mon_s = eha_nodes::open(open(&[], &ep)).await.unwrap();
    let prog_s = eha_nodes::open(open(&[], &ep)).await.unwrap();
    let client = eha_nodes::open(open(&[], &ep)).await.unwrap();
    let attacker = eha_nodes::open(open(&[], &ep)).await.unwrap();
    let never = std::future::pending::<()>;
    let counters = Arc::new(Counters::default());
    tokio::spawn(monitor::run(mon_s, cfg.clone(), Arc::new(Counters::default()), never()));
    let data = tempfile_dir();
    let store = eha_nodes::store::Store::open_with(&data, &cfg.store_options()).unwrap();
    let deps = prognostics::Deps {
        estimator: est,
        thresholds: AlertThresholds::default(),
        store: store.clone(),
        rul: cfg.rul.clone(),
    };
    tokio::spawn(prognostics::run(prog_s, cfg.clone(), deps, counters.clone(), never()));
    tokio::time::sleep(Duration::from_secs(2)).await;
    tokio::spawn(plant::run(plant_s, cfg.clone(), plant::fleet(cfg).unwrap(), Arc::new(Counters::default()), never()));
    (client, attacker, store)
}

/// Malformed telemetry batches of u2, as fast as they go, until `stop`; counted in `sent`.
fn junk_batches(
    a: zenoh::Session,
    p: String,
    stop: Arc<AtomicBool>,
    sent: Arc<AtomicU64>,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let bad = TelemetryBatch {
            version: PROTOCOL_VERSION,
            unit: "u2".into(),
            check: 1,
            cycle: 0,
            conditions: eha_proto::Conditions { oil_temperature_c: 40.0, supply_ratio: 1.0 },
            segment: 0,
            segments: u16::MAX,
            seq: 0,
            batches: u32::MAX,
            t0: 0.0,
            dt: 5e-4,
            samples: vec![Sample { com: 0.0, cor: 0.0, xs: 0.0, xj: 0.0 }; 300],
        };
        let payloads = [eha_proto::encode(&bad), vec![0xff; 64], eha_proto::encode(&bad)[..40].to_vec()];
        let publisher = a.declare_publisher(keys::telemetry(&p, "u2", keys::Source::Plant)).await.unwrap();
        let mut i = 0;
        while !stop.load(Ordering::Relaxed) {
            publisher.put(payloads[i % payloads.len()].clone()).await.unwrap();
            i += 1;
            sent.fetch_add(1, Ordering::Relaxed);
            if i % 256 == 0 {
                tokio::task::yield_now().await;
            }
        }
    })
}

/// How many of the query tasks got a reply (a report or an error reply).
async fn futures_count(tasks: Vec<tokio::task::JoinHandle<bool>>) -> usize {
    let mut n = 0;
    for t in tasks {
        n += usize::from(t.await.unwrap_or(false));
    }
    n
}

fn tempfile_dir() -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("eha-flood-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}
