//! The cost of the secure bus: telemetry throughput and health-report latency through a zenoh router over mutual
//! TLS with the deployment's access control (`deploy/secure/router.json5`, certificates made by
//! `deploy/secure/make-certs.sh`, every node a client with its own role's certificate), against plain TCP peers (the
//! plant listening, the others connecting to it), in the same run, alternating the two topologies `ROUNDS` times.
//!
//! The routers are `eha router` processes (as deployed), so build the workspace's binaries first.
//!
//! - Throughput: a plant-role session puts `BATCHES` telemetry batches of `SAMPLES` samples on
//!   `eha/u1/telemetry/plant` (congestion control `Block`), a prognostics-role session decodes each in place.
//! - Latency: `UNITS` simulated units checked at once by the three nodes (one process); the delay from the last plant
//!   batch of a check (seen by a prognostics-role client) to its health report (seen by an operator-role client).
//!
//! Needs `bash` and `openssl`. `cargo run --release -p eha-nodes --example secure_bus -- [UNITS] [ROUNDS] [SAMPLES]
//! [BATCHES]`
#![allow(missing_docs)]

use eha_estimation::alerts::AlertThresholds;
use eha_estimation::estimator::{self, Estimator, Surrogate, TrainingSet};
use eha_estimation::preflight;
use eha_model::{Params, Preflight, Tolerances};
use eha_nodes::config::{FleetConfig, UnitConfig};
use eha_nodes::{monitor, plant, prognostics, Counters};
use eha_proto::{keys, HealthReport, Sample, TelemetryBatch, TelemetryBatchView, PROTOCOL_VERSION};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Topology {
    /// Plain TCP peers: the plant listens, the others connect to it.
    Peers,
    /// A plain TCP router (an `eha router` process), every node its client.
    TcpRouter,
    /// A router over mutual TLS with the access control (an `eha router` process), every node its client.
    TlsRouter,
}

/// An `eha router` process, killed when dropped.
struct RouterProcess(std::process::Child);

impl Drop for RouterProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The `eha` binary beside this example's folder (`target/release/eha`: `cargo build --release --workspace`).
fn eha_binary() -> PathBuf {
    let exe = std::env::current_exe().expect("the example's path");
    let bin = exe.parent().and_then(|d| d.parent()).expect("target/<profile>").join("eha");
    assert!(bin.exists(), "{} is missing: cargo build --release --workspace first", bin.display());
    bin
}

/// Starts `eha router ARGS` and waits until it accepts TCP connections on `port`.
fn spawn_router(args: &[String], port: u16) -> RouterProcess {
    let child = std::process::Command::new(eha_binary())
        .arg("router")
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("eha router starts");
    let router = RouterProcess(child);
    let deadline = Instant::now() + Duration::from_secs(20);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < deadline, "the router listens on {port}");
        std::thread::sleep(Duration::from_millis(50));
    }
    router
}

/// One topology's sessions by role: `open(role)` gives a new session of that role; the router (if any) is held.
struct Bus {
    topology: Topology,
    certs: PathBuf,
    endpoint: String,
    _router: Option<RouterProcess>,
}

impl Bus {
    async fn new(topology: Topology, certs: &Path) -> Bus {
        let port = free_port();
        match topology {
            Topology::Peers => {
                Bus { topology, certs: certs.into(), endpoint: format!("tcp/127.0.0.1:{port}"), _router: None }
            }
            Topology::TcpRouter => {
                let args = ["-l".to_owned(), format!("tcp/127.0.0.1:{port}"), "--no-multicast-scouting".to_owned()];
                let router = spawn_router(&args, port);
                Bus { topology, certs: certs.into(), endpoint: format!("tcp/127.0.0.1:{port}"), _router: Some(router) }
            }
            Topology::TlsRouter => {
                let text = std::fs::read_to_string(repo().join("deploy/secure/router.json5")).unwrap();
                let text = text
                    .replace("/certs/", &format!("{}/", certs.display()))
                    .replace("tls/0.0.0.0:7447", &format!("tls/127.0.0.1:{port}"));
                let file = certs.join(format!("router-{port}.json5"));
                std::fs::write(&file, text).unwrap();
                let router = spawn_router(&["-c".to_owned(), file.display().to_string()], port);
                Bus { topology, certs: certs.into(), endpoint: format!("tls/localhost:{port}"), _router: Some(router) }
            }
        }
    }

    /// A session of `role`; on plain peers the first `listen` session listens and the others connect to it.
    async fn open(&self, role: &str, listen: bool) -> zenoh::Session {
        let ep = vec![self.endpoint.clone()];
        let config = match self.topology {
            Topology::Peers if listen => eha_nodes::zenoh_config(&ep, &[], false).unwrap(),
            Topology::Peers => eha_nodes::zenoh_config(&[], &ep, false).unwrap(),
            Topology::TcpRouter => {
                let mut c = eha_nodes::zenoh_config(&[], &ep, false).unwrap();
                c.insert_json5("mode", "\"client\"").unwrap();
                c
            }
            Topology::TlsRouter => role_config(role, &self.certs, &self.endpoint),
        };
        eha_nodes::open(config).await.unwrap_or_else(|e| panic!("{role} session: {e}"))
    }
}

/// A role's configuration from `deploy/secure/<role>.json5`, its certificates in `certs`, the router at `endpoint`.
fn role_config(role: &str, certs: &Path, endpoint: &str) -> zenoh::Config {
    let text = std::fs::read_to_string(repo().join(format!("deploy/secure/{role}.json5"))).unwrap();
    let text = text.replace("/certs/", &format!("{}/", certs.display()));
    let mut c = zenoh::Config::from_json5(&text).unwrap_or_else(|e| panic!("{role}.json5: {e}"));
    let key = if role == "router" { "listen/endpoints" } else { "connect/endpoints" };
    c.insert_json5(key, &format!("[\"{endpoint}\"]")).unwrap();
    c
}

/// Telemetry samples per second, plant role to prognostics role.
async fn throughput(bus: &Bus, samples: u64, batches: u64) -> f64 {
    let sub_s = bus.open("prognostics", true).await;
    let pub_s = bus.open("plant", false).await;
    tokio::time::sleep(Duration::from_millis(800)).await;
    let key = keys::telemetry("eha", "u1", keys::Source::Plant);
    let got = Arc::new(AtomicU64::new(0));
    let span = Arc::new(Mutex::new((None::<Instant>, None::<Instant>)));
    let (g, sp) = (got.clone(), span.clone());
    let _sub = sub_s
        .declare_subscriber(&key)
        .callback(move |s| {
            let now = Instant::now();
            let bytes = s.payload().to_bytes();
            let b: TelemetryBatchView<'_> = eha_proto::decode(&bytes).expect("a valid batch");
            assert!(b.samples.iter().all(|s| s.is_finite()));
            let mut sp = sp.lock().unwrap();
            sp.0.get_or_insert(now);
            sp.1 = Some(now);
            g.fetch_add(1, Ordering::Relaxed);
        })
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let payload = eha_proto::encode(&TelemetryBatch {
        version: PROTOCOL_VERSION,
        unit: "u1".into(),
        check: 1,
        cycle: 1,
        segment: 0,
        segments: 7,
        seq: 0,
        batches: 1,
        t0: 0.0,
        dt: 5e-4,
        samples: (0..samples)
            .map(|i| Sample { com: 0.005, cor: 0.01, xs: i as f32 * 1e-7, xj: i as f32 * 1e-6 })
            .collect(),
    });
    let publisher = pub_s.declare_publisher(&key).congestion_control(CongestionControl::Block).await.unwrap();
    for _ in 0..batches {
        publisher.put(payload.clone()).await.unwrap();
    }
    let deadline = Instant::now() + Duration::from_secs(60);
    while got.load(Ordering::Relaxed) < batches && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let n = got.load(Ordering::Relaxed);
    if n < batches {
        eprintln!("{:?}: only {n} of {batches} batches received within 60 s", bus.topology);
    }
    let _ = (sub_s.close().await, pub_s.close().await);
    let (first, last) = *span.lock().unwrap();
    match (n == batches, first, last) {
        (true, Some(f), Some(l)) => n as f64 * samples as f64 / (l - f).as_secs_f64(),
        _ => 0.0,
    }
}

/// The fleet of the latency run: `units` healthy units, one check each at the prognostics node's first tick.
fn fleet(units: usize) -> FleetConfig {
    FleetConfig {
        prefix: "eha".into(),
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
            })
            .collect(),
    }
}

/// Report latencies after the last plant batch of each check, ms, and the reports received.
async fn latency(bus: &Bus, units: usize, est: Arc<Estimator>, round: usize) -> (Vec<f64>, usize) {
    let cfg = fleet(units);
    let plant_s = bus.open("plant", true).await;
    let mon_s = bus.open("monitor", false).await;
    let prog_s = bus.open("prognostics", false).await;
    let tap = bus.open("prognostics", false).await;
    let operator = bus.open("operator", false).await;
    let (stop, rx) = tokio::sync::watch::channel(false);
    let until = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
        let _ = rx.changed().await;
    };
    let plant_task = tokio::spawn(plant::run(
        plant_s,
        cfg.clone(),
        plant::fleet(&cfg).unwrap(),
        Arc::new(Counters::default()),
        until(rx.clone()),
    ));
    let monitor_task = tokio::spawn(monitor::run(mon_s, cfg.clone(), Arc::new(Counters::default()), until(rx.clone())));
    let data = std::env::temp_dir().join(format!("eha-secure-bus-{}-{round}-{:?}", std::process::id(), bus.topology));
    let _ = std::fs::remove_dir_all(&data);
    let store = eha_nodes::store::Store::open(&data).unwrap();
    let deps =
        prognostics::Deps { estimator: est, thresholds: AlertThresholds::default(), store, rul: cfg.rul.clone() };
    let last_batch: Arc<Mutex<HashMap<(String, u64), Instant>>> = Default::default();
    let lb = last_batch.clone();
    let _tm = tap
        .declare_subscriber(keys::telemetry_all(&cfg.prefix, keys::Source::Plant))
        .callback(move |s| {
            if let Ok(b) = eha_proto::decode::<TelemetryBatchView<'_>>(&s.payload().to_bytes()) {
                lb.lock().unwrap().insert((b.unit.to_string(), b.check), Instant::now());
            }
        })
        .await
        .unwrap();
    let health = operator.declare_subscriber(keys::health_all(&cfg.prefix)).await.unwrap();
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let prog_task =
        tokio::spawn(prognostics::run(prog_s, cfg.clone(), deps, Arc::new(Counters::default()), until(rx.clone())));
    let mut latencies = Vec::new();
    let mut got = 0;
    while got < units {
        let Ok(Ok(s)) = tokio::time::timeout(Duration::from_secs(180), health.recv_async()).await else { break };
        let now = Instant::now();
        let Ok(r) = serde_json::from_slice::<HealthReport>(&s.payload().to_bytes()) else { continue };
        got += 1;
        if let Some(t) = last_batch.lock().unwrap().get(&(r.unit.clone(), r.check)) {
            latencies.push((now - *t).as_secs_f64() * 1e3);
        }
    }
    let _ = stop.send(true);
    let _ = tokio::join!(plant_task, monitor_task, prog_task);
    let _ = (tap.close().await, operator.close().await);
    let _ = std::fs::remove_dir_all(&data);
    (latencies, got)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    if v.is_empty() {
        return f64::NAN;
    }
    v[v.len() / 2]
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let mut args = std::env::args().skip(1);
    let units: usize = args.next().map(|a| a.parse().unwrap()).unwrap_or(20);
    let rounds: usize = args.next().map(|a| a.parse().unwrap()).unwrap_or(3);
    let samples: u64 = args.next().map(|a| a.parse().unwrap()).unwrap_or(1000);
    let batches: u64 = args.next().map(|a| a.parse().unwrap()).unwrap_or(2000);
    let certs = std::env::temp_dir().join(format!("eha-secure-bus-certs-{}", std::process::id()));
    let out = std::process::Command::new("bash")
        .arg(repo().join("deploy/secure/make-certs.sh"))
        .arg(&certs)
        .output()
        .expect("bash runs make-certs.sh");
    assert!(out.status.success(), "make-certs.sh: {}", String::from_utf8_lossy(&out.stderr));

    let (nominal, tol, pf) = (Params::nominal(), Tolerances::default(), Preflight::default());
    let expected = preflight::run_monitor(&nominal, &pf).unwrap();
    let cases = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 400, 1, 0.4, &|| {}).unwrap();
    let calib = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 60, 2, 0.4, &|| {}).unwrap();
    let healthy = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 30, 3, 1.0, &|| {}).unwrap();
    let est = Arc::new(
        Estimator::new(Surrogate::fit(&TrainingSet::from_cases(&cases), 3, "secure-bus".into()).unwrap())
            .unwrap()
            .calibrate(&calib, &healthy)
            .unwrap(),
    );

    let mut rate: HashMap<&str, Vec<f64>> = HashMap::new();
    let mut lat: HashMap<&str, Vec<f64>> = HashMap::new();
    let mut reports: HashMap<&str, usize> = HashMap::new();
    for round in 0..rounds {
        for (name, topology) in [
            ("plain TCP peers", Topology::Peers),
            ("TCP router", Topology::TcpRouter),
            ("TLS router + ACL", Topology::TlsRouter),
        ] {
            // A bus (and router) of its own for each measurement: nothing queued by one is left for the other.
            let r = throughput(&Bus::new(topology, &certs).await, samples, batches).await;
            let (mut l, got) = latency(&Bus::new(topology, &certs).await, units, est.clone(), round).await;
            let m = median(&mut l);
            println!(
                "round {round} {name:>16}: telemetry {:.2} M samples/s; {got}/{units} reports, latency median {m:.1} ms",
                r / 1e6
            );
            rate.entry(name).or_default().push(r);
            lat.entry(name).or_default().push(m);
            *reports.entry(name).or_default() += got;
        }
    }
    let _ = std::fs::remove_dir_all(&certs);
    let m = |map: &mut HashMap<&str, Vec<f64>>, k: &str| median(map.get_mut(k).unwrap());
    let (rp, rr, rt) = (m(&mut rate, "plain TCP peers"), m(&mut rate, "TCP router"), m(&mut rate, "TLS router + ACL"));
    let (lp, lr, lt) = (m(&mut lat, "plain TCP peers"), m(&mut lat, "TCP router"), m(&mut lat, "TLS router + ACL"));
    println!("medians over {rounds} rounds ({samples}-sample batches x {batches}; {units} units checked at once):");
    println!(
        "  telemetry, M samples/s: plain peers {:.2}, TCP router {:.2}, TLS router {:.2}; TLS/plain {:.2}",
        rp / 1e6,
        rr / 1e6,
        rt / 1e6,
        rt / rp
    );
    println!(
        "  report latency, ms: plain peers {lp:.1}, TCP router {lr:.1}, TLS router {lt:.1}; plain/TLS {:.2}",
        lp / lt
    );
    println!(
        "  reports: plain {}, TCP router {}, TLS router {}",
        reports["plain TCP peers"], reports["TCP router"], reports["TLS router + ACL"]
    );
    std::process::exit(0);
}
