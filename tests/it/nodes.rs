//! The three nodes over real zenoh sessions (peer mode, loopback, multicast scouting off), in one process.

// Each test holds the suite-wide serialisation guard (`util::serial`) for its whole duration, awaits included: that
// is its purpose, and no other task of the test takes it.
#![allow(clippy::await_holding_lock)]

use eha_estimation::alerts::AlertThresholds;
use eha_estimation::estimator::{self, Estimator, LevelBias, Reference, Surrogate, TrainingSet};
use eha_estimation::preflight;
use eha_model::{Fault, Params, Preflight, Tolerances};
use eha_nodes::config::{FleetConfig, UnitConfig};
use eha_nodes::{monitor, plant, prognostics, wire, Counters};
use eha_prognostics::{CheckRecord, Prognosis, RulSettings};
use eha_proto::{keys, AlertLevel, FaultName, FaultState, HealthReport, MaintenanceAction, MaintenanceRecord};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

/// Every await of these tests is bounded.
macro_rules! ztimeout {
    ($f:expr) => {
        tokio::time::timeout(Duration::from_secs(90), $f).await.expect("timed out")
    };
}

/// A small estimator shared by the tests (training the full one takes half a minute).
pub(crate) fn small_estimator() -> Arc<Estimator> {
    static EST: OnceLock<Arc<Estimator>> = OnceLock::new();
    EST.get_or_init(|| {
        let (nominal, tol, pf) = (Params::nominal(), Tolerances::default(), Preflight::default());
        let expected = preflight::run_monitor(&nominal, &pf).unwrap();
        // 600: enough for the baseline-relative model (one baseline component at degree 3 with the corner hinges).
        let cases = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 600, 21, 0.4, &|| {}).unwrap();
        // 120 calibration units: the baseline rule's limits come from how high their healthy intervals reach, and
        // with 60 the healthy unit u1 (seed 5) sat at their edge: one of its first ten checks was refused.
        let calib = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 120, 22, 0.4, &|| {}).unwrap();
        let healthy = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 60, 23, 1.0, &|| {}).unwrap();
        let monitored = estimator::simulate_monitored_cases(&nominal, &tol, &pf, &expected, 40, 24, &|| {}).unwrap();
        let s = Surrogate::fit(&TrainingSet::from_cases(&cases), 3, "it".into()).unwrap();
        Arc::new(Estimator::new(s).unwrap().calibrate(&calib, &healthy).unwrap().calibrate_bias(&monitored).unwrap())
    })
    .clone()
}

/// The prognostics node's dependencies: the small estimator and a history store in a fresh temporary directory
/// (kept while the returned guard lives).
pub(crate) fn prognostics_deps(cfg: &FleetConfig) -> (prognostics::Deps, tempfile::TempDir) {
    let data = tempfile::tempdir().unwrap();
    let store = eha_nodes::store::Store::open(data.path()).unwrap();
    let deps = prognostics::Deps {
        estimator: small_estimator(),
        thresholds: AlertThresholds::default(),
        store,
        rul: cfg.rul.clone(),
    };
    (deps, data)
}

pub(crate) fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

pub(crate) fn fleet_cfg() -> FleetConfig {
    FleetConfig {
        prefix: format!("it{}", free_port()),
        cycle_period_s: 3600.0,
        batch_samples: 300,
        time_scale: 0.0,
        check_timeout_s: 10.0,
        stale_after_checks: 3,
        data_dir: None,
        rul: Default::default(),
        baseline: Default::default(),
        discover: false,
        max_units: 256,
        limits: Default::default(),
        fault_injection: true,
        units: vec![UnitConfig {
            id: "u1".into(),
            seed: 5,
            faults: Default::default(),
            growth: Default::default(),
            baseline: None,
            replay: None,
            conditions: None,
        }],
    }
}

pub(crate) struct Nodes {
    pub(crate) client: zenoh::Session,
    pub(crate) cfg: FleetConfig,
    pub(crate) plant_counters: Arc<Counters>,
    pub(crate) prog_counters: Arc<Counters>,
    pub(crate) monitor_counters: Arc<Counters>,
    pub(crate) stop: tokio::sync::watch::Sender<bool>,
    pub(crate) fleet: plant::Fleet,
    /// The prognostics node's own stop and task, so that a test can restart it on the same history.
    pub(crate) prog_stop: tokio::sync::watch::Sender<bool>,
    pub(crate) prog_task: tokio::task::JoinHandle<anyhow::Result<()>>,
    pub(crate) connect: Vec<String>,
    pub(crate) data: tempfile::TempDir,
    /// The prognostics node's store (a handle on the same file and writer).
    pub(crate) store: Option<eha_nodes::store::Store>,
}

impl Nodes {
    /// Stops the prognostics node, waits for its end, and starts a new one on the same history directory.
    async fn restart_prognostics(&mut self) {
        let _ = self.prog_stop.send(true);
        let ended = ztimeout!(&mut self.prog_task);
        ended.unwrap().unwrap();
        // The node's store is closed, its lock with it, once every handle is gone: this one is the last.
        drop(self.store.take());
        let store = reopen(self.data.path(), &self.cfg).await;
        self.store = Some(store.clone());
        let deps = prognostics::Deps {
            estimator: small_estimator(),
            thresholds: AlertThresholds::default(),
            store,
            rul: self.cfg.rul.clone(),
        };
        let session = eha_nodes::open(eha_nodes::zenoh_config(&[], &self.connect, false).unwrap()).await.unwrap();
        let (stop, rx) = tokio::sync::watch::channel(false);
        let until = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
            let _ = rx.changed().await;
        };
        // Ready when its token appears (the old node's may still be seen a moment: wait for the new one's).
        let token = keys::node_token(&self.cfg.prefix, "prognostics");
        let tokens = self.client.liveliness().declare_subscriber(&token).await.unwrap();
        self.prog_stop = stop;
        self.prog_task =
            tokio::spawn(prognostics::run(session, self.cfg.clone(), deps, self.prog_counters.clone(), until(rx)));
        while ztimeout!(tokens.recv_async()).unwrap().kind() != zenoh::sample::SampleKind::Put {}
    }
}

pub(crate) async fn start(cfg: FleetConfig) -> Nodes {
    start_in(cfg, tempfile::tempdir().unwrap()).await
}

/// [`start`] with the prognostics node's history in `data` (which may hold an earlier history).
pub(crate) async fn start_in(cfg: FleetConfig, data: tempfile::TempDir) -> Nodes {
    let port = free_port();
    let listen = vec![format!("tcp/127.0.0.1:{port}")];
    let connect = listen.clone();
    let plant_s = eha_nodes::open(eha_nodes::zenoh_config(&listen, &[], false).unwrap()).await.unwrap();
    let mon_s = eha_nodes::open(eha_nodes::zenoh_config(&[], &connect, false).unwrap()).await.unwrap();
    let prog_s = eha_nodes::open(eha_nodes::zenoh_config(&[], &connect, false).unwrap()).await.unwrap();
    let client = eha_nodes::open(eha_nodes::zenoh_config(&[], &connect, false).unwrap()).await.unwrap();
    let (stop, rx) = tokio::sync::watch::channel(false);
    let until = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
        let _ = rx.changed().await;
    };
    // The shared estimator is trained (by the first test to ask) before any node starts or any wait is timed.
    let estimator = small_estimator();
    let fleet = plant::fleet(&cfg).unwrap();
    let (pc, mc, gc) = (Arc::new(Counters::default()), Arc::new(Counters::default()), Arc::new(Counters::default()));
    let p = cfg.prefix.clone();
    // As the demo does: the units fly once the monitor and the prognostics node are alive (ready), so the check the
    // prognostics node starts when a unit appears is answered by both.
    tokio::spawn(monitor::run(mon_s, cfg.clone(), mc.clone(), until(rx.clone())));
    alive(&client, &keys::node_token(&p, "monitor")).await;
    let store = reopen(data.path(), &cfg).await;
    let deps = prognostics::Deps {
        estimator,
        thresholds: AlertThresholds::default(),
        store: store.clone(),
        rul: cfg.rul.clone(),
    };
    let (prog_stop, prog_rx) = tokio::sync::watch::channel(false);
    let prog_task = tokio::spawn(prognostics::run(prog_s, cfg.clone(), deps, gc.clone(), until(prog_rx)));
    alive(&client, &keys::node_token(&p, "prognostics")).await;
    tokio::spawn(plant::run(plant_s, cfg.clone(), fleet.clone(), pc.clone(), until(rx.clone())));
    for u in &cfg.units {
        alive(&client, &keys::unit_token(&p, &u.id)).await;
    }
    drop(rx);
    Nodes {
        client,
        cfg,
        plant_counters: pc,
        prog_counters: gc,
        monitor_counters: mc,
        stop,
        fleet,
        prog_stop,
        prog_task,
        connect,
        data,
        store: Some(store),
    }
}

/// Waits until liveliness token `key` is alive (the node that declares it is ready), for at most 60 s.
pub(crate) async fn alive(client: &zenoh::Session, key: &str) {
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    loop {
        let replies = client.liveliness().get(key).timeout(Duration::from_secs(2)).await.unwrap();
        if replies.recv_async().await.is_ok() {
            return;
        }
        assert!(std::time::Instant::now() < deadline, "{key} is not alive");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The unit's first report (of the check the node starts when the unit appears), once stored.
pub(crate) async fn first_report(n: &Nodes, unit: &str) -> HealthReport {
    let key = keys::health_history(&n.cfg.prefix, unit);
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    loop {
        let h: Vec<HealthReport> = serde_json::from_str(&ztimeout!(query(&n.client, &key, None)).unwrap()).unwrap();
        if let Some(r) = h.into_iter().next() {
            return r;
        }
        assert!(std::time::Instant::now() < deadline, "{unit}'s first check is reported");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// Opens the store in `dir` once the node that had it open has let go of it (its writer thread ends after the
/// node's last handle is dropped), for at most 10 s.
pub(crate) async fn reopen(dir: &std::path::Path, cfg: &FleetConfig) -> eha_nodes::store::Store {
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    loop {
        match eha_nodes::store::Store::open_with(dir, &cfg.store_options()) {
            Ok(s) => return s,
            Err(eha_nodes::store::StoreError::Locked { .. }) if std::time::Instant::now() < deadline => {
                tokio::time::sleep(Duration::from_millis(50)).await
            }
            Err(e) => panic!("reopening the store: {e}"),
        }
    }
}

/// A query that waits for its server to be ready: while the node has not yet discovered the unit (or is not yet
/// reachable), it retries, for at most 30 s; any other answer is returned as is.
pub(crate) async fn query(session: &zenoh::Session, key: &str, payload: Option<&str>) -> Result<String, String> {
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    loop {
        let r = query_once(session, key, payload).await;
        let not_ready = matches!(&r, Err(e) if e == "no reply" || e.contains("unknown unit"));
        if !not_ready || std::time::Instant::now() > deadline {
            return r;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

pub(crate) async fn query_once(session: &zenoh::Session, key: &str, payload: Option<&str>) -> Result<String, String> {
    query_within(session, key, payload, 20).await
}

/// [`query_once`], waiting up to `secs` for the reply.
pub(crate) async fn query_within(
    session: &zenoh::Session,
    key: &str,
    payload: Option<&str>,
    secs: u64,
) -> Result<String, String> {
    let mut get = session.get(key).timeout(Duration::from_secs(secs));
    if let Some(p) = payload {
        get = get.payload(p.to_owned());
    }
    let replies = get.await.unwrap();
    let reply = replies.recv_async().await.map_err(|_| "no reply".to_owned())?;
    match reply.result() {
        Ok(s) => Ok(String::from_utf8_lossy(&s.payload().to_bytes()).into_owned()),
        Err(e) => Err(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned()),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn inject_a_fault_run_a_preflight_read_the_estimate() {
    let _serial = crate::util::serial();
    let n = start(fleet_cfg()).await;
    let p = &n.cfg.prefix;
    // Current state, then a fault command.
    let state: FaultState =
        serde_json::from_str(&ztimeout!(query(&n.client, &keys::fault(p, "u1"), None)).unwrap()).unwrap();
    assert_eq!(state.levels[&FaultName::TorqueMotor], 0.0);
    // The healthy unit's first complete check (the node's own, at start, or this one) becomes its baseline.
    let first: HealthReport =
        serde_json::from_str(&ztimeout!(query(&n.client, &keys::preflight(p, "u1"), None)).unwrap()).unwrap();
    assert!(first.complete && first.alert == AlertLevel::Nominal, "{first:?}");
    let history: Vec<HealthReport> =
        serde_json::from_str(&ztimeout!(query(&n.client, &keys::health_history(p, "u1"), None)).unwrap()).unwrap();
    let base = history.iter().find(|r| r.complete).unwrap();
    assert_eq!((base.reference.as_str(), base.baseline_check), ("population", Some(base.check)));
    assert_eq!(first.baseline_check, Some(base.check));
    let reply = ztimeout!(query(
        &n.client,
        &keys::fault(p, "u1"),
        Some(r#"{"set": {"torque_motor": 0.8}, "growth": {"filter_clogging": 0.01}}"#)
    ));
    let state: FaultState = serde_json::from_str(&reply.unwrap()).unwrap();
    assert_eq!(state.levels[&FaultName::TorqueMotor], 0.8);
    assert_eq!(state.growth[&FaultName::FilterClogging], 0.01);
    assert_eq!(state.levels.len(), 6);

    // A preflight on demand: the report is complete and finds the fault.
    let health = n.client.declare_subscriber(keys::health(p, "u1")).await.unwrap();
    let report: HealthReport =
        serde_json::from_str(&ztimeout!(query(&n.client, &keys::preflight(p, "u1"), None)).unwrap()).unwrap();
    assert!(report.complete, "{:?}", report.reason);
    assert_eq!(report.faults.len(), 6);
    let tm = report.faults[&FaultName::TorqueMotor];
    // The in-process test estimator (`small_estimator`) reads 0.8 with an error of -0.10 to +0.09 against the
    // population and -0.03 to +0.02 against a baseline over unit seeds 1-12 (identified one by one): 0.15 holds every
    // one, whichever reference the check has; the shipped estimator's error is a few hundredths.
    assert!((tm.level - 0.8).abs() <= 0.15 && tm.low <= 0.8 && 0.8 <= tm.high, "{tm:?}");
    assert!(report.alert >= AlertLevel::Caution, "{}", report.alert);
    assert!((0.0..=1.0).contains(&report.health_index));
    assert!(report.rul.is_none() && report.rul_reason.is_some());
    // Estimated relative to the baseline.
    assert_eq!((report.reference.as_str(), report.baseline_check), ("baseline", Some(base.check)));
    // The same report was published on the health key, as JSON.
    let sample = ztimeout!(health.recv_async()).unwrap();
    assert_eq!(sample.encoding(), &zenoh::bytes::Encoding::APPLICATION_JSON);
    let published: HealthReport = serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
    assert_eq!(published.check, report.check);
    assert_eq!(n.plant_counters.rejected(), 0);
    // And it is in the history, unchanged.
    let history: Vec<HealthReport> =
        serde_json::from_str(&ztimeout!(query(&n.client, &keys::health_history(p, "u1"), None)).unwrap()).unwrap();
    assert_eq!(history.last(), Some(&report));
    let sel = format!("{}?from_check={};last=1", keys::health_history(p, "u1"), report.check);
    let one: Vec<HealthReport> = serde_json::from_str(&ztimeout!(query(&n.client, &sel, None)).unwrap()).unwrap();
    assert_eq!(one, vec![report]);
    let _ = n.stop.send(true);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn malformed_payloads_are_rejected_counted_and_change_nothing() {
    let _serial = crate::util::serial();
    let n = start(fleet_cfg()).await;
    let p = &n.cfg.prefix;
    let before = n.fleet.lock().unwrap().get("u1").unwrap().faults;
    for bad in [r#"{"set": {"torque": 0.5}}"#, r#"{"set": {"torque_motor": 1.5}}"#, "not json", r#"{"sett": {}}"#] {
        let r = ztimeout!(query(&n.client, &keys::fault(p, "u1"), Some(bad)));
        let err = r.expect_err("an error reply");
        assert!(err.contains("error"), "{err}");
    }
    assert!(ztimeout!(query_once(&n.client, &keys::fault(p, "nobody"), None)).unwrap_err().contains("nobody"));
    assert_eq!(n.fleet.lock().unwrap().get("u1").unwrap().faults, before, "nothing applied");
    // Garbage on every subscribed key.
    for key in [
        keys::check_request(p, "u1"),
        keys::check_conditions(p, "u1"),
        keys::telemetry(p, "u1", keys::Source::Plant),
        keys::telemetry(p, "u1", keys::Source::Monitor),
    ] {
        n.client.put(&key, vec![0xffu8, 0x00, 0x13]).await.unwrap();
        n.client
            .put(
                &key,
                eha_proto::encode(&eha_proto::CheckRequest::new("u1", 1)).into_iter().chain([0]).collect::<Vec<u8>>(),
            )
            .await
            .unwrap();
    }
    // Each node counts what it refused as it arrives: wait for the counts, not for a time.
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    while (n.plant_counters.rejected() < 5 + 2 || n.monitor_counters.rejected() < 2 || n.prog_counters.rejected() < 4)
        && std::time::Instant::now() < deadline
    {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(n.plant_counters.rejected() >= 5 + 2, "plant rejected {}", n.plant_counters.rejected());
    assert!(n.monitor_counters.rejected() >= 2, "monitor rejected {}", n.monitor_counters.rejected());
    assert!(n.prog_counters.rejected() >= 4, "prognostics rejected {}", n.prog_counters.rejected());
    // Bad history selectors: an error naming the parameter, counted; the history still answers.
    let before = n.prog_counters.rejected();
    for (params, field) in [("form_check=1", "form_check"), ("since=soon", "since"), ("last=x", "last")] {
        let sel = format!("{}?{params}", keys::health_history(p, "u1"));
        let err = ztimeout!(query_once(&n.client, &sel, None)).expect_err("an error reply");
        assert!(err.contains(field), "{params}: {err}");
    }
    assert_eq!(n.prog_counters.rejected(), before + 3);
    // Still alive and serving.
    let report: HealthReport =
        serde_json::from_str(&ztimeout!(query(&n.client, &keys::preflight(p, "u1"), None)).unwrap()).unwrap();
    assert!(report.complete);
    let _ = n.stop.send(true);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_plant_restarted_mid_check_gives_an_incomplete_check_then_a_complete_one() {
    let _serial = crate::util::serial();
    // The shared estimator is trained (by the first test to ask) before anything here is started or timed.
    crate::nodes::small_estimator();
    // Hub topology: every node connects to one listening session, so the plant can go and come back.
    let port = free_port();
    let hub_ep = vec![format!("tcp/127.0.0.1:{port}")];
    let _hub = eha_nodes::open(eha_nodes::zenoh_config(&hub_ep, &[], false).unwrap()).await.unwrap();
    let connect = |_: ()| eha_nodes::zenoh_config(&[], &hub_ep, false).unwrap();
    let mut cfg = fleet_cfg();
    // The check timeout stays fleet_cfg's 10 s: the interrupted check is reported when it expires, and the complete
    // one must fit in it on a loaded machine (with 3 s, a debug monitor on 2 cores shared with two release
    // evaluations streamed 85 of 401 batches in time).
    cfg.batch_samples = 5; // ~1700 batches per check: the check takes long enough to be interrupted.
    let p = cfg.prefix.clone();
    let (stop, rx) = tokio::sync::watch::channel(false);
    let until = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
        let _ = rx.changed().await;
    };
    let client = eha_nodes::open(connect(())).await.unwrap();
    let mon_s = eha_nodes::open(connect(())).await.unwrap();
    let prog_s = eha_nodes::open(connect(())).await.unwrap();
    tokio::spawn(monitor::run(mon_s, cfg.clone(), Arc::new(Counters::default()), until(rx.clone())));
    let (deps, _data) = prognostics_deps(&cfg);
    tokio::spawn(prognostics::run(prog_s, cfg.clone(), deps, Arc::new(Counters::default()), until(rx.clone())));
    let health = client.declare_subscriber(keys::health(&p, "u1")).await.unwrap();
    let plant_tm = client.declare_subscriber(keys::telemetry(&p, "u1", keys::Source::Plant)).await.unwrap();

    // First plant: killed as soon as its first telemetry batch of the first check is seen (the check the
    // prognostics node starts as soon as the unit appears).
    let plant_s = eha_nodes::open(connect(())).await.unwrap();
    let (kill, kill_rx) = tokio::sync::oneshot::channel::<()>();
    let plant1 = tokio::spawn(plant::run(
        plant_s.clone(),
        cfg.clone(),
        plant::fleet(&cfg).unwrap(),
        Arc::new(Counters::default()),
        async move {
            let _ = kill_rx.await;
        },
    ));
    ztimeout!(plant_tm.recv_async()).unwrap();
    // Stop listening at once: a subscriber that stops reading fills its queue, and with the plant's blocking
    // telemetry publisher that back-pressures the hub and stalls every route through it.
    plant_tm.undeclare().await.unwrap();
    let _ = kill.send(());
    let _ = ztimeout!(plant1);
    plant_s.close().await.unwrap();
    let first: HealthReport =
        serde_json::from_slice(&ztimeout!(health.recv_async()).unwrap().payload().to_bytes()).unwrap();
    assert!(!first.complete, "the interrupted check is reported incomplete");
    assert!(first.reason.as_deref().unwrap_or("").contains("plant"), "{:?}", first.reason);
    assert!(first.faults.is_empty());
    assert_eq!(first.check, 1, "the unit's first check is the one started when it appeared");
    assert_eq!(first.cycle, 0, "checked before it has flown");

    // A new plant: the next check is complete.
    cfg.batch_samples = 300;
    let unit_tokens = client.liveliness().declare_subscriber(keys::unit_token(&p, "u1")).await.unwrap();
    let plant_s = eha_nodes::open(connect(())).await.unwrap();
    tokio::spawn(plant::run(
        plant_s,
        cfg.clone(),
        plant::fleet(&cfg).unwrap(),
        Arc::new(Counters::default()),
        until(rx),
    ));
    // The new plant is ready when its unit's token is declared again.
    while ztimeout!(unit_tokens.recv_async()).unwrap().kind() != zenoh::sample::SampleKind::Put {}
    let next: HealthReport =
        serde_json::from_str(&ztimeout!(query(&client, &keys::preflight(&p, "u1"), None)).unwrap()).unwrap();
    assert!(next.complete, "{:?}", next.reason);
    assert!(next.check > first.check);
    let _ = stop.send(true);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn real_time_pacing_streams_a_check_at_the_simulated_rate() {
    let _serial = crate::util::serial();
    let mut cfg = fleet_cfg();
    cfg.time_scale = 4.0; // 4 simulated seconds per wall second
    let n = start(cfg).await;
    let p = n.cfg.prefix.clone();
    // Once the check started when the unit appeared is over: the query's own check is timed.
    first_report(&n, "u1").await;
    let t0 = std::time::Instant::now();
    let report: HealthReport =
        serde_json::from_str(&ztimeout!(query(&n.client, &keys::preflight(&p, "u1"), None)).unwrap()).unwrap();
    let wall = t0.elapsed().as_secs_f64();
    assert!(report.complete, "{:?}", report.reason);
    // The preflight holds 5.45 s of tests: at 4x it cannot stream in less than ~1.36 s.
    let simulated: f64 = {
        let d = Preflight::default();
        d.step.duration + d.ol_step.duration + d.ol_sines.iter().chain(&d.ramps).map(|s| s.duration).sum::<f64>()
    };
    assert!(wall >= 0.9 * simulated / 4.0, "paced: {wall:.2} s for {simulated:.2} simulated s");
    let _ = n.stop.send(true);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_fleet_without_baselines_estimates_every_check_against_the_population() {
    let _serial = crate::util::serial();
    let mut cfg = fleet_cfg();
    cfg.baseline = eha_nodes::config::BaselinePolicy::None;
    let n = start(cfg).await;
    let p = &n.cfg.prefix;
    for _ in 0..2 {
        let r: HealthReport =
            serde_json::from_str(&ztimeout!(query(&n.client, &keys::preflight(p, "u1"), None)).unwrap()).unwrap();
        assert!(r.complete, "{:?}", r.reason);
        assert_eq!((r.reference.as_str(), r.baseline_check), ("population", None));
    }
    let _ = n.stop.send(true);
}

/// A unit already worn when first monitored (torque motor 0.6): under `first_healthy_check` no check of it looks
/// healthy, and under `first_check` (the operator's word that it was new) the guard refuses its first complete
/// check all the same, since torque motor reads above what healthy units reach against the population: under both,
/// the report of the check says why it is not the baseline, the unit keeps none, and its wear shows.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_worn_first_check_is_refused_as_the_baseline_under_every_policy() {
    use eha_nodes::config::BaselinePolicy;
    let _serial = crate::util::serial();
    for policy in [BaselinePolicy::FirstHealthyCheck, BaselinePolicy::FirstCheck] {
        let mut cfg = fleet_cfg();
        cfg.units[0].faults.insert("torque_motor".into(), 0.6);
        cfg.units[0].baseline = Some(policy);
        let n = start(cfg).await;
        let p = n.cfg.prefix.clone();
        let mut reports: Vec<HealthReport> = Vec::new();
        for _ in 0..2 {
            let r: HealthReport =
                serde_json::from_str(&ztimeout!(query(&n.client, &keys::preflight(&p, "u1"), None)).unwrap()).unwrap();
            assert!(r.complete, "{:?}", r.reason);
            reports.push(r);
        }
        // The check the node ran when the unit appeared comes first in the history.
        let history: Vec<HealthReport> =
            serde_json::from_str(&ztimeout!(query(&n.client, &keys::health_history(&p, "u1"), None)).unwrap()).unwrap();
        let first = history.iter().find(|r| r.complete).expect("a complete check");
        let last = reports.last().unwrap();
        assert!(last.check > first.check);
        for r in &history {
            assert_eq!((r.baseline_check, r.reference.as_str()), (None, "population"), "{policy:?} check {}", r.check);
        }
        let why = first.baseline_refused.as_deref().unwrap_or_else(|| panic!("{policy:?}: no reason given"));
        assert!(why.contains("torque_motor"), "{policy:?}: {why}");
        let tm = |r: &HealthReport| r.faults[&FaultName::TorqueMotor];
        assert!(tm(last).low > 0.4, "{policy:?}: the wear shows against the population: {:?}", tm(last));
        if policy == BaselinePolicy::FirstCheck {
            // Only the first check of a life is a candidate under `first_check`: the later ones say nothing.
            assert!(why.contains("healthy units reach"), "{why}");
            assert_eq!(last.baseline_refused, None);
        }
        let _ = n.stop.send(true);
        let _ = n.prog_stop.send(true);
    }
}

/// Damage that jumps (torque motor from 0 to 0.45 at once, then wearing): the report of the check that sees it
/// says so (`level_breaks`, provisional, no remaining life while the trend restarts), and once the level stays the
/// break is confirmed and the remaining life is forecast from the wear after it.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_jump_is_reported_at_its_check_and_the_trend_restarts_there() {
    let _serial = crate::util::serial();
    let mut cfg = fleet_cfg();
    cfg.cycle_period_s = 1.0;
    // Asserted new: the baseline is not cross-checked, so the jump keeps the reference (and the trend segment).
    cfg.units[0].baseline = Some(eha_nodes::config::BaselinePolicy::FirstCheck);
    let n = start(cfg).await;
    let p = n.cfg.prefix.clone();
    let health = n.client.declare_subscriber(keys::health(&p, "u1")).await.unwrap();
    let next = || async {
        loop {
            let s = ztimeout!(health.recv_async()).unwrap();
            let r: HealthReport = serde_json::from_slice(&s.payload().to_bytes()).unwrap();
            if r.complete {
                return r;
            }
        }
    };
    let mut before = Vec::new();
    while before.len() < 6 {
        before.push(next().await);
    }
    assert!(before.iter().all(|r| r.level_breaks.is_empty()), "{:?}", before.last());
    let inject = r#"{"set": {"torque_motor": 0.45}, "growth": {"torque_motor": 0.02}}"#;
    ztimeout!(query(&n.client, &keys::fault(&p, "u1"), Some(inject))).unwrap();
    let seen = loop {
        let r = next().await;
        if let Some(b) = r.level_breaks.iter().find(|b| b.fault == FaultName::TorqueMotor) {
            break (r.clone(), b.clone());
        }
        assert!(r.check < before.last().unwrap().check + 4, "no break reported by check {}", r.check);
    };
    let (at, b) = seen;
    assert_eq!(b.check, at.check, "reported by the check that sees it");
    assert!(b.provisional && b.jump > 0.25, "{b:?}");
    assert!(at.rul.is_none(), "{:?}", at.rul);
    assert!(at.rul_reason.as_deref().is_some_and(|r| r.contains("restarts")), "{:?}", at.rul_reason);
    assert_eq!(at.reference.as_str(), "baseline");
    // Confirmed by the next checks; a remaining life from the estimates since the break, short (0.02 per cycle).
    let confirmed = loop {
        let r = next().await;
        assert!(r.check < at.check + 8, "no remaining life after the break by check {}", r.check);
        if r.rul.is_some() {
            break r;
        }
    };
    let kept = confirmed.level_breaks.iter().find(|x| x.fault == FaultName::TorqueMotor).expect("the break is kept");
    assert_eq!(kept.check, b.check);
    assert!(!kept.provisional);
    let rul = confirmed.rul.unwrap();
    assert!(rul.cycles < 60.0, "{rul:?}");
    let _ = n.stop.send(true);
}

/// A fault at its limit (torque motor at 1 from the start, no baseline): the first check's estimate cannot
/// exclude it, so the report gives no life left (0, lower end 0) and a warning, with no history to trend.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_fault_at_its_limit_is_reported_with_no_life_left() {
    let _serial = crate::util::serial();
    let mut cfg = fleet_cfg();
    cfg.units[0].faults.insert("torque_motor".into(), 1.0);
    cfg.units[0].baseline = Some(eha_nodes::config::BaselinePolicy::None);
    let n = start(cfg).await;
    let p = n.cfg.prefix.clone();
    let r: HealthReport =
        serde_json::from_str(&ztimeout!(query(&n.client, &keys::preflight(&p, "u1"), None)).unwrap()).unwrap();
    assert!(r.complete, "{:?}", r.reason);
    let tm = r.faults[&FaultName::TorqueMotor];
    assert!(tm.high >= 0.99, "{tm:?}");
    let rul = r.rul.as_ref().unwrap_or_else(|| panic!("no remaining life: {:?}", r.rul_reason));
    assert_eq!((rul.cycles, rul.low, rul.high), (0.0, 0.0, Some(0.0)));
    assert_eq!((rul.fault, rul.at_limit.clone()), (FaultName::TorqueMotor, vec![FaultName::TorqueMotor]));
    assert_eq!(r.alert, AlertLevel::Warning);
    let _ = n.stop.send(true);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_maintenance_starts_a_new_life_and_a_replacement_a_new_baseline() {
    let _serial = crate::util::serial();
    let mut n = start(fleet_cfg()).await;
    let p = n.cfg.prefix.clone();
    let key = keys::maintenance(&p, "u1");
    let check = |n: &Nodes| {
        let (client, key) = (n.client.clone(), keys::preflight(&p, "u1"));
        async move {
            let r: HealthReport = serde_json::from_str(&query(&client, &key, None).await.unwrap()).unwrap();
            assert!(r.complete, "{:?}", r.reason);
            r
        }
    };
    let healthy = ztimeout!(check(&n));
    let base = healthy.baseline_check.expect("the healthy unit's first check is its baseline");
    assert_eq!(healthy.life, 0);
    ztimeout!(query(&n.client, &keys::fault(&p, "u1"), Some(r#"{"set": {"torque_motor": 0.6}}"#))).unwrap();
    let worn = ztimeout!(check(&n));
    assert_eq!((worn.life, worn.baseline_check), (0, Some(base)));

    // A bad command is refused naming the field, counted, and records nothing.
    let rejected = n.prog_counters.rejected();
    let err = ztimeout!(query(&n.client, &key, Some(r#"{"action": "overhaul"}"#))).unwrap_err();
    assert!(err.contains("action"), "{err}");
    assert_eq!(n.prog_counters.rejected(), rejected + 1);
    let err = ztimeout!(query(&n.client, &keys::maintenance(&p, "nobody"), Some(r#"{"action": "repair"}"#)));
    assert!(err.unwrap_err().contains("unknown unit"));
    assert_eq!(ztimeout!(query(&n.client, &key, None)).unwrap(), "[]");

    // A repair: the next check is in life 1, on the same baseline, and its trend starts afresh.
    let reply = ztimeout!(query(&n.client, &key, Some(r#"{"action": "repair", "note": "WO 17: torque motor"}"#)));
    let repair: MaintenanceRecord = serde_json::from_str(&reply.unwrap()).unwrap();
    assert_eq!((repair.life, repair.action, repair.after_check), (1, MaintenanceAction::Repair, worn.check));
    assert_eq!(repair.note.as_deref(), Some("WO 17: torque motor"));
    ztimeout!(query(&n.client, &keys::fault(&p, "u1"), Some(r#"{"set": {"torque_motor": 0.0}}"#))).unwrap();
    let repaired = ztimeout!(check(&n));
    assert_eq!((repaired.life, repaired.baseline_check), (1, Some(base)));
    assert!(repaired.faults[&FaultName::TorqueMotor].high < 0.3, "{:?}", repaired.faults[&FaultName::TorqueMotor]);
    let reason = repaired.rul_reason.clone().unwrap_or_default();
    assert!(reason.starts_with("1 complete checks in this life"), "{reason}");
    let history: Vec<HealthReport> =
        serde_json::from_str(&ztimeout!(query(&n.client, &keys::health_history(&p, "u1"), None)).unwrap()).unwrap();
    let records: Vec<CheckRecord> = history.iter().filter_map(wire::record).collect();
    let refs: Vec<&CheckRecord> = records.iter().collect();
    let series = eha_prognostics::assess(&refs, &Prognosis::new(&small_estimator(), &n.cfg.rul)).series;
    assert!(series.iter().all(|s| s.obs.len() == 1), "only the repaired check is in the trend: {series:?}");

    // A replacement: life 2, and a new baseline at its first healthy check.
    let reply = ztimeout!(query(&n.client, &key, Some(r#"{"action": "replace"}"#)));
    let replace: MaintenanceRecord = serde_json::from_str(&reply.unwrap()).unwrap();
    assert_eq!((replace.life, replace.after_check), (2, repaired.check));
    // Both survive a restart of the prognostics node: the records, the life, and the baseline being due.
    n.restart_prognostics().await;
    let records: Vec<MaintenanceRecord> =
        serde_json::from_str(&ztimeout!(query(&n.client, &key, None)).unwrap()).unwrap();
    assert_eq!(records, vec![repair, replace.clone()]);
    let new = ztimeout!(check(&n));
    assert_eq!(new.life, 2);
    // The first complete check of life 2 (the restarted node's own, or this one) became the new baseline.
    let history: Vec<HealthReport> =
        serde_json::from_str(&ztimeout!(query(&n.client, &keys::health_history(&p, "u1"), None)).unwrap()).unwrap();
    let first = history.iter().find(|r| r.complete && r.life == 2).unwrap();
    assert!(first.check > replace.after_check);
    assert_eq!((first.reference.as_str(), first.baseline_check), ("population", Some(first.check)));
    assert_ne!(first.check, base);
    assert_eq!(new.baseline_check, Some(first.check));
    let _ = n.stop.send(true);
}

/// A complete report of unit `u` at `check` against `reference`, every fault estimated at 0.5 [0.4, 0.6].
fn report_at(check: u64, reference: &str) -> HealthReport {
    let faults: serde_json::Map<String, serde_json::Value> = Fault::ALL
        .iter()
        .map(|f| (f.as_str().to_owned(), serde_json::json!({"level": 0.5, "low": 0.4, "high": 0.6})))
        .collect();
    serde_json::from_value(serde_json::json!({
        "unit": "u", "check": check, "cycle": 10 * check, "time": "2026-12-17T00:00:00Z", "complete": true,
        "faults": faults, "alerts": {}, "health_index": 1.0, "alert": "nominal", "rul": null, "precursors": {},
        "reference": reference, "baseline_check": 0, "life": 0
    }))
    .unwrap()
}

#[test]
fn the_trend_takes_the_named_faults_estimates_less_the_estimators_mean_error_at_their_level() {
    // Serial like the others: the first test to ask trains the shared estimator (CPU-bound for a while).
    let _serial = crate::util::serial();
    // The small estimator with a made-up table against baselines: +0.05 under 0.45, +0.15 from 0.55 (linear between
    // the bins' centres 0.45 and 0.55), and a bin of too few cases that must be skipped.
    let mut s = small_estimator().surrogate().clone();
    let row: Vec<f64> = (0..10).map(|b| if b < 5 { 0.05 } else { 0.15 }).collect();
    let mut count = vec![vec![100usize; 10]; 6];
    let mut mean = vec![row; 6];
    mean[0][4] = 9.0;
    count[0][4] = estimator::BIAS_MIN_CASES - 1;
    s.level_bias = Some(LevelBias { reference: Reference::Baseline, mean, rms: vec![vec![0.1; 10]; 6], count });
    let est = Estimator::new(s).unwrap();
    let resolvable: Vec<Fault> =
        Fault::ALL.into_iter().filter(|f| est.identifiable_with(*f, Reference::Baseline)).collect();
    assert!(resolvable.len() >= 2, "{resolvable:?}");
    let records: Vec<CheckRecord> = (1..=3).filter_map(|c| wire::record(&report_at(c, "baseline"))).collect();
    let refs: Vec<&CheckRecord> = records.iter().collect();
    let settings = |faults: &[Fault]| RulSettings {
        bias_corrected: faults.iter().map(|f| f.as_str().to_owned()).collect(),
        ..RulSettings::default()
    };
    for corrected in [resolvable[0], resolvable[1]] {
        let series = eha_prognostics::assess(&refs, &Prognosis::new(&est, &settings(&[corrected]))).series;
        // At 0.5: halfway between 0.05 and 0.15, except where bin 4 is skipped (spool friction: flat 0.15 from 0.55
        // down to the last counted centre below, 0.35, so 0.05 + (0.15 - 0.05) * (0.5 - 0.35) / 0.2 = 0.125).
        let b = if corrected == Fault::SpoolFriction { 0.125 } else { 0.10 };
        for s in &series {
            let shift = if s.name == corrected.as_str() { b } else { 0.0 };
            for o in &s.obs {
                let got = [o.level, o.low, o.high];
                let want = [0.5 - shift, 0.4 - shift, 0.6 - shift];
                assert!(got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-12), "{}: {got:?} {want:?}", s.name);
            }
        }
    }
    // Estimates against the population are not those the table was measured on: left alone.
    let records: Vec<CheckRecord> = (1..=3).filter_map(|c| wire::record(&report_at(c, "population"))).collect();
    let refs: Vec<&CheckRecord> = records.iter().collect();
    let series = eha_prognostics::assess(&refs, &Prognosis::new(&est, &settings(&Fault::ALL))).series;
    assert!(series.iter().flat_map(|s| &s.obs).all(|o| o.level == 0.5), "{series:?}");
    // And the small estimator's own table was measured against baselines on its 40 monitored units.
    let own = small_estimator();
    let table = own.level_bias().expect("calibrated");
    assert_eq!(table.reference, Reference::Baseline);
    assert!(table.count.iter().flatten().sum::<usize>() >= 40, "every unit scores at least one growing fault");
}

/// The node runs the chain `eha evaluate-rul` scores: replaying the precursors a unit's reports store, in order,
/// through `eha_prognostics::Unit` (what `evaluate-rul` runs its trajectories through) gives every complete report's
/// reference, baseline, estimates, alerts and remaining life, on a unit whose fault grows until the trend gives one.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_nodes_reports_are_what_the_chain_gives_for_the_same_checks() {
    let _serial = crate::util::serial();
    let mut cfg = fleet_cfg();
    // A flight cycle per second: the node checks the unit at each (as fast as the simulation goes).
    cfg.cycle_period_s = 1.0;
    let n = start(cfg).await;
    let p = n.cfg.prefix.clone();
    let health = n.client.declare_subscriber(keys::health(&p, "u1")).await.unwrap();
    ztimeout!(query(&n.client, &keys::fault(&p, "u1"), Some(r#"{"growth": {"torque_motor": 0.05}}"#))).unwrap();
    let with_rul = ztimeout!(async {
        loop {
            let s = health.recv_async().await.unwrap();
            let r: HealthReport = serde_json::from_slice(&s.payload().to_bytes()).unwrap();
            if r.rul.is_some() {
                break r;
            }
        }
    });
    let history: Vec<HealthReport> =
        serde_json::from_str(&ztimeout!(query(&n.client, &keys::health_history(&p, "u1"), None)).unwrap()).unwrap();
    let _ = n.stop.send(true);
    assert!(history.iter().any(|r| r.check == with_rul.check), "the report with a remaining life is stored");
    let est = small_estimator();
    let prognosis = Prognosis::new(&est, &n.cfg.rul);
    let mut unit = eha_prognostics::Unit::new(n.cfg.baseline_policy("u1"), None);
    let mut compared = 0;
    for r in history.iter().filter(|r| r.complete) {
        let pre = eha_estimation::Precursors {
            names: r.precursors.keys().cloned().collect(),
            values: r.precursors.values().copied().collect(),
            e_raw: Vec::new(),
        };
        let at = r
            .conditions
            .as_ref()
            .map(|c| eha_model::Conditions { oil_temperature_c: c.oil_temperature_c, supply_ratio: c.supply_ratio });
        assert!(at.is_some(), "check {}: the report carries its conditions", r.check);
        let th = AlertThresholds::default();
        let (step, a) = unit.check_at(&est, &th, &prognosis, &pre, (r.check, r.cycle, r.life), false, at).unwrap();
        let stored = wire::record(r).unwrap();
        let what = format!("check {}", r.check);
        assert_eq!(
            (step.record.reference, step.record.baseline_check),
            (stored.reference, stored.baseline_check),
            "{what}"
        );
        assert_eq!(step.record.estimates, stored.estimates, "{what}");
        let alerts: Vec<AlertLevel> = a.alerts.iter().map(|x| wire::alert_level(*x)).collect();
        let published: Vec<AlertLevel> = Fault::ALL.iter().map(|f| r.alerts[&wire::fault_name(*f)]).collect();
        assert_eq!((alerts, wire::alert_level(a.alert)), (published, r.alert), "{what}");
        let life =
            a.life.as_ref().unwrap().life.as_ref().map(|l| (l.median, l.low, l.high.is_finite().then_some(l.high)));
        assert_eq!(life, r.rul.as_ref().map(|x| (x.cycles, x.low, x.high)), "{what}");
        if r.rul.is_none() {
            assert_eq!(a.life.as_ref().unwrap().reason, r.rul_reason, "{what}");
        }
        compared += 1;
    }
    assert!(compared >= 6, "{compared} complete checks");
}

/// Every reply of a query (until its final), as (key, Ok body | Err error body).
async fn replies(
    session: &zenoh::Session,
    selector: &str,
    payload: Option<&str>,
) -> Vec<(String, Result<String, String>)> {
    let mut get = session.get(selector).timeout(Duration::from_secs(20));
    if let Some(p) = payload {
        get = get.payload(p.to_owned());
    }
    let rx = get.await.unwrap();
    let mut out = Vec::new();
    while let Ok(r) = rx.recv_async().await {
        out.push(match r.result() {
            Ok(s) => (s.key_expr().to_string(), Ok(String::from_utf8_lossy(&s.payload().to_bytes()).into_owned())),
            Err(e) => (String::new(), Err(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned())),
        });
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

/// Selectors as zenoh users write them: `<prefix>/*/fault`, `<prefix>/*/health/history?last=1`, `<prefix>/**` get
/// one reply per unit, each on the unit's own key; a selector that names no unit gets no reply; a command sent to
/// a wildcard is refused and applied to nobody.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn wildcard_selectors_get_one_reply_per_unit() {
    let _serial = crate::util::serial();
    let mut cfg = fleet_cfg();
    let mut u2 = cfg.units[0].clone();
    (u2.id, u2.seed) = ("u2".into(), u2.seed + 1);
    cfg.units.push(u2);
    let n = start(cfg).await;
    let p = n.cfg.prefix.clone();
    for u in ["u1", "u2"] {
        first_report(&n, u).await;
    }
    let units = |r: &[(String, Result<String, String>)], key_of: fn(&str, &str) -> String| {
        assert!(r.iter().all(|(_, b)| b.is_ok()), "{r:?}");
        r.iter().map(|(k, _)| k.clone()).collect::<Vec<_>>() == [key_of(&p, "u1"), key_of(&p, "u2")]
    };
    let faults = replies(&n.client, &keys::fault_all(&p), None).await;
    assert!(units(&faults, keys::fault), "{faults:?}");
    let state: FaultState = serde_json::from_str(faults[1].1.as_ref().unwrap()).unwrap();
    assert_eq!(state.unit, "u2");
    let latest = replies(&n.client, &format!("{}?last=1", keys::health_history_all(&p)), None).await;
    assert!(units(&latest, keys::health_history), "{latest:?}");
    for (k, body) in &latest {
        let page: Vec<HealthReport> = serde_json::from_str(body.as_ref().unwrap()).unwrap();
        assert_eq!(page.len(), 1, "{k}");
        assert!(k.contains(&format!("/{}/", page[0].unit)), "{k}: {}", page[0].unit);
    }
    let maintenance = replies(&n.client, &keys::maintenance_all(&p), None).await;
    assert!(units(&maintenance, keys::maintenance), "{maintenance:?}");
    // `<prefix>/**` reaches every queryable: among the replies, each unit's fault state and history.
    let all: Vec<String> = replies(&n.client, &format!("{p}/**"), None).await.into_iter().map(|(k, _)| k).collect();
    for u in ["u1", "u2"] {
        assert!(all.contains(&keys::fault(&p, u)) && all.contains(&keys::health_history(&p, u)), "{all:?}");
    }
    assert!(!all.iter().any(|k| k.ends_with("/preflight")), "browsing starts no check: {all:?}");
    // `<prefix>/*/preflight` checks every unit: one report each.
    let checked = replies(&n.client, &keys::preflight_all(&p), None).await;
    assert!(units(&checked, keys::preflight), "{checked:?}");
    // No unit named: no reply.
    assert!(replies(&n.client, &format!("{p}/zz$*/fault"), None).await.is_empty());
    // A command to a wildcard: refused, nothing applied.
    let before: Vec<_> = ["u1", "u2"].map(|u| n.fleet.lock().unwrap().get(u).unwrap().faults).into();
    let r = replies(&n.client, &keys::fault_all(&p), Some(r#"{"set": {"torque_motor": 0.5}}"#)).await;
    assert!(r.len() == 1 && r[0].1.as_ref().is_err_and(|e| e.contains("one unit")), "{r:?}");
    let after: Vec<_> = ["u1", "u2"].map(|u| n.fleet.lock().unwrap().get(u).unwrap().faults).into();
    assert_eq!(before, after, "nothing applied");
    let r = replies(&n.client, &keys::maintenance_all(&p), Some(r#"{"action": "repair"}"#)).await;
    assert!(r.len() == 1 && r[0].1.as_ref().is_err_and(|e| e.contains("one unit")), "{r:?}");
    assert!(n.store.as_ref().unwrap().maintenance("u1").unwrap().is_empty());
    let _ = n.stop.send(true);
}
