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
//! Four topologies: plain TCP peers, a TCP router, a TLS router without the access control (what TLS costs on its
//! own) and the deployment's TLS router with it.
//!
//! Needs `bash` and `openssl`. `cargo run --release -p eha-nodes --example secure_bus -- [UNITS] [ROUNDS] [SAMPLES]
//! [BATCHES]`; `UNITS` 0 measures the throughput only; `SECURE_BUS_ONLY=NAME` runs only the topologies whose name
//! starts with NAME (`TLS router` for both TLS legs). A leg whose batches do not all arrive within 60 s of the last
//! put is reported as stalled, not averaged. CPU time is read from `/proc` (Linux).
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
    /// A router over mutual TLS without the access control: what TLS costs apart from the access control.
    TlsRouterNoAcl,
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
    router: Option<RouterProcess>,
}

impl Bus {
    async fn new(topology: Topology, certs: &Path) -> Bus {
        let port = free_port();
        match topology {
            Topology::Peers => {
                Bus { topology, certs: certs.into(), endpoint: format!("tcp/127.0.0.1:{port}"), router: None }
            }
            Topology::TcpRouter => {
                let args = ["-l".to_owned(), format!("tcp/127.0.0.1:{port}"), "--no-multicast-scouting".to_owned()];
                let router = spawn_router(&args, port);
                Bus { topology, certs: certs.into(), endpoint: format!("tcp/127.0.0.1:{port}"), router: Some(router) }
            }
            Topology::TlsRouter | Topology::TlsRouterNoAcl => {
                let text = std::fs::read_to_string(repo().join("deploy/secure/router.json5")).unwrap();
                let mut text = text
                    .replace("/certs/", &format!("{}/", certs.display()))
                    .replace("tls/0.0.0.0:7447", &format!("tls/127.0.0.1:{port}"));
                if topology == Topology::TlsRouterNoAcl {
                    assert!(text.contains("enabled: true,\n    default_permission"), "router.json5's access control");
                    text = text
                        .replace("enabled: true,\n    default_permission", "enabled: false,\n    default_permission");
                }
                let file = certs.join(format!("router-{port}.json5"));
                std::fs::write(&file, text).unwrap();
                let router = spawn_router(&["-c".to_owned(), file.display().to_string()], port);
                Bus { topology, certs: certs.into(), endpoint: format!("tls/localhost:{port}"), router: Some(router) }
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
            Topology::TlsRouter | Topology::TlsRouterNoAcl => role_config(role, &self.certs, &self.endpoint),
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

/// CPU time (user + system) a process has used, s, from `/proc/<pid>/stat` (Linux; clock ticks of 1/100 s).
fn cpu_s(pid: &str) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // The command name (field 2) is in parentheses and may hold spaces: count the fields after it.
    let fields: Vec<&str> = stat.rsplit_once(')').map(|(_, r)| r.split_whitespace().collect()).unwrap_or_default();
    let tick = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

/// One throughput leg's outcome.
struct Throughput {
    /// Samples per second from the first batch received to the last, when every batch arrived.
    rate: Option<f64>,
    /// Batches received within 60 s of the last put.
    received: u64,
    /// CPU time over the leg, s: this process (publisher and subscriber sessions) and the router process.
    cpu_ends_s: f64,
    cpu_router_s: f64,
}

/// Telemetry samples per second, plant role to prognostics role.
async fn throughput(bus: &Bus, samples: u64, batches: u64) -> Throughput {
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
        conditions: eha_proto::Conditions { oil_temperature_c: 40.0, supply_ratio: 1.0 },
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
    let router_pid = bus.router.as_ref().map(|r| r.0.id().to_string());
    let cpu = || (cpu_s("self"), router_pid.as_deref().map_or(0.0, cpu_s));
    let cpu0 = cpu();
    for _ in 0..batches {
        publisher.put(payload.clone()).await.unwrap();
    }
    let deadline = Instant::now() + Duration::from_secs(60);
    while got.load(Ordering::Relaxed) < batches && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let cpu1 = cpu();
    let n = got.load(Ordering::Relaxed);
    if n < batches {
        eprintln!("{:?}: only {n} of {batches} batches received within 60 s (stalled)", bus.topology);
    }
    let _ = (sub_s.close().await, pub_s.close().await);
    let (first, last) = *span.lock().unwrap();
    let rate = match (n == batches, first, last) {
        (true, Some(f), Some(l)) => Some(n as f64 * samples as f64 / (l - f).as_secs_f64()),
        _ => None,
    };
    Throughput { rate, received: n, cpu_ends_s: cpu1.0 - cpu0.0, cpu_router_s: cpu1.1 - cpu0.1 }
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
                replay: None,
                conditions: None,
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

    // The latency leg's estimator (trained here, a small one: the assessments are not what is measured).
    let est = (units > 0).then(|| {
        let (nominal, tol, pf) = (Params::nominal(), Tolerances::default(), Preflight::default());
        let expected = preflight::run_monitor(&nominal, &pf).unwrap();
        let cases = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 400, 1, 0.4, &|| {}).unwrap();
        let calib = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 60, 2, 0.4, &|| {}).unwrap();
        let healthy = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 30, 3, 1.0, &|| {}).unwrap();
        Arc::new(
            Estimator::new(Surrogate::fit(&TrainingSet::from_cases(&cases), 3, "secure-bus".into()).unwrap())
                .unwrap()
                .calibrate(&calib, &healthy)
                .unwrap(),
        )
    });

    const LEGS: [(&str, Topology); 4] = [
        ("plain TCP peers", Topology::Peers),
        ("TCP router", Topology::TcpRouter),
        ("TLS router", Topology::TlsRouterNoAcl),
        ("TLS router + ACL", Topology::TlsRouter),
    ];
    let only = std::env::var("SECURE_BUS_ONLY").unwrap_or_default();
    let legs: Vec<(&str, Topology)> = LEGS.into_iter().filter(|(name, _)| name.starts_with(&only)).collect();
    assert!(!legs.is_empty(), "SECURE_BUS_ONLY={only} names no topology");
    #[derive(Default)]
    struct Leg {
        rates: Vec<f64>,
        latencies: Vec<f64>,
        reports: usize,
        stalls: usize,
        /// CPU s per million samples delivered: this process's, the router's.
        cpu_ends: Vec<f64>,
        cpu_router: Vec<f64>,
    }
    let mut out: HashMap<&str, Leg> = HashMap::new();
    for round in 0..rounds {
        for &(name, topology) in &legs {
            // A bus (and router) of its own for each measurement: nothing queued by one is left for the other.
            let t = throughput(&Bus::new(topology, &certs).await, samples, batches).await;
            let (mut l, got) = match &est {
                None => (Vec::new(), 0),
                Some(est) => latency(&Bus::new(topology, &certs).await, units, est.clone(), round).await,
            };
            let m = median(&mut l);
            let leg = out.entry(name).or_default();
            let delivered = t.received as f64 * samples as f64 / 1e6;
            match t.rate {
                Some(r) => {
                    println!(
                        "round {round} {name:>16}: telemetry {:.2} M samples/s, CPU {:.3} + {:.3} (router) s per M \
                         samples; {got}/{units} reports, latency median {m:.1} ms",
                        r / 1e6,
                        t.cpu_ends_s / delivered,
                        t.cpu_router_s / delivered
                    );
                    leg.rates.push(r);
                    leg.cpu_ends.push(t.cpu_ends_s / delivered);
                    leg.cpu_router.push(t.cpu_router_s / delivered);
                }
                None => {
                    println!(
                        "round {round} {name:>16}: telemetry STALLED, {} of {batches} batches; {got}/{units} reports, \
                         latency median {m:.1} ms",
                        t.received
                    );
                    leg.stalls += 1;
                }
            }
            if !l.is_empty() {
                leg.latencies.push(m);
            }
            leg.reports += got;
        }
    }
    let _ = std::fs::remove_dir_all(&certs);
    println!("medians over {rounds} rounds ({samples}-sample batches x {batches}; {units} units checked at once):");
    let mut plain = None;
    for &(name, _) in &legs {
        let leg = out.get_mut(name).unwrap();
        let (r, l) = (median(&mut leg.rates), median(&mut leg.latencies));
        let (ce, cr) = (median(&mut leg.cpu_ends), median(&mut leg.cpu_router));
        let (pr, pl) = *plain.get_or_insert((r, l));
        println!(
            "  {name:>16}: telemetry {:.2} M samples/s ({:.2} of {}), {} stalled of {rounds}; CPU per M samples \
             {:.3} s + {:.3} s router; report latency {l:.1} ms ({:.2} of {}); reports {}/{}",
            r / 1e6,
            r / pr,
            legs[0].0,
            leg.stalls,
            ce,
            cr,
            l / pl,
            legs[0].0,
            leg.reports,
            units * rounds
        );
    }
    std::process::exit(0);
}
