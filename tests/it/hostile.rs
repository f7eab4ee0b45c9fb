//! Hostile peers on the bus, each from its own client session: the nodes refuse what does not fit, count it by
//! reason, keep the genuine units' checks complete and identical to a run without the attack, and lose nothing
//! they stored.

// Each test holds the suite-wide serialisation guard (`util::serial`) for its whole duration, awaits included.
#![allow(clippy::await_holding_lock)]

use crate::nodes::{fleet_cfg, query, query_once, query_within, start, start_in, Nodes};
use eha_estimation::preflight;
use eha_model::{FaultLevels, Params, Preflight, Tolerances};
use eha_proto::{keys, CheckRequest, HealthReport, NodeStatus, TelemetryBatch};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Every await of these tests is bounded.
macro_rules! ztimeout {
    ($f:expr) => {
        tokio::time::timeout(Duration::from_secs(90), $f).await.expect("timed out")
    };
}

/// A new peer session that has seen the nodes' liveliness tokens: a peer that has just opened does not know the
/// nodes' queryables yet (declarations come after the connection), and a query sent then gets no reply at all.
async fn client(n: &Nodes) -> zenoh::Session {
    let s = eha_nodes::open(eha_nodes::zenoh_config(&[], &n.connect, false).unwrap()).await.unwrap();
    for node in ["plant", "monitor", "prognostics"] {
        crate::nodes::alive(&s, &keys::node_token(&n.cfg.prefix, node)).await;
    }
    s
}

async fn status(n: &Nodes, node: &str) -> NodeStatus {
    let body = ztimeout!(query(&n.client, &keys::status(&n.cfg.prefix, node), None)).unwrap();
    serde_json::from_str(&body).unwrap()
}

/// The next report published on `sub`.
async fn next_report(
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
) -> HealthReport {
    let s = ztimeout!(sub.recv_async()).unwrap();
    serde_json::from_slice(&s.payload().to_bytes()).unwrap()
}

/// The unit's first check (started when it appears, read from the history once stored) and two on demand.
async fn three_checks(n: &Nodes) -> [HealthReport; 3] {
    let p = &n.cfg.prefix;
    let first = crate::nodes::first_report(n, "u1").await;
    let mut on_demand = Vec::new();
    for _ in 0..2 {
        let r: HealthReport =
            serde_json::from_str(&ztimeout!(query(&n.client, &keys::preflight(p, "u1"), None)).unwrap()).unwrap();
        on_demand.push(r);
    }
    let [second, third] = <[HealthReport; 2]>::try_from(on_demand).unwrap();
    [first, second, third]
}

/// What must be the same with and without an attack: the report of each check, but for its wall-clock time.
fn outcome(r: &HealthReport) -> HealthReport {
    HealthReport { time: String::new(), ..r.clone() }
}

/// A genuine-looking batch of check `check` of `unit` (the shape of segment 0 batch 0 of the default preflight at
/// `batch` samples per batch), for an attacker to corrupt.
fn template(unit: &str, check: u64, batch: usize) -> TelemetryBatch {
    let traces = preflight::run_monitor(&Params::nominal(), &Preflight::default()).unwrap();
    let mut b =
        eha_nodes::telemetry::to_batches(unit, check, (0, eha_nodes::wire::reference_conditions()), &traces, batch)
            .swap_remove(0);
    b.cycle = 0;
    b
}

/// Sizes chosen by the wire, telemetry not tied to its key, a flight cycle that cannot be: an attacker that sees
/// every check request of u1 answers it at once, before the plant, with batches of every bad kind. Each is refused
/// under its reason, and u1's checks come out complete and identical to a run without the attack.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn bad_batches_are_refused_by_reason_and_the_genuine_checks_are_unchanged() {
    let _serial = crate::util::serial();
    // Without the attack.
    let clean = start(fleet_cfg()).await;
    let clean_checks = three_checks(&clean).await;
    let _ = clean.stop.send(true);
    let _ = clean.prog_stop.send(true);
    for c in &clean_checks {
        assert!(c.complete, "{:?}", c.reason);
    }

    let n = start(fleet_cfg()).await;
    let p = n.cfg.prefix.clone();
    let attacker = client(&n).await;
    let requests = attacker.declare_subscriber(keys::check_request(&p, "u1")).await.unwrap();
    let batch = n.cfg.batch_samples;
    let (a, pp) = (attacker.clone(), p.clone());
    tokio::spawn(async move {
        while let Ok(s) = requests.recv_async().await {
            let Ok(req) = eha_proto::decode::<CheckRequest>(&s.payload().to_bytes()) else { continue };
            let t = template("u1", req.check, batch);
            let mut bad: Vec<(String, TelemetryBatch)> = Vec::new();
            let key = |u: &str| keys::telemetry(&pp, u, keys::Source::Plant);
            let mut m = |k: String, f: &dyn Fn(&mut TelemetryBatch)| {
                let mut b = t.clone();
                f(&mut b);
                bad.push((k, b));
            };
            m(key("u1"), &|b| b.batches = u32::MAX); // 2^32 batches
            m(key("u1"), &|b| b.segments = u16::MAX);
            m(key("u1"), &|b| b.seq = 1 << 20);
            m(key("u1"), &|b| b.samples.truncate(3));
            m(key("u1"), &|b| b.dt *= 2.0);
            m(key("u1"), &|b| b.samples[0].xj = f32::INFINITY);
            m(key("u2"), &|_| {}); // u1's batch on u2's key
            m(key("u9"), &|b| b.unit = "u9".into()); // a unit not in the fleet
            if req.check >= 2 {
                // Further ahead than the unit can have flown since its first check. (Before a unit's first check
                // there is no cycle to compare with: a batch that fits the definition and names a plausible cycle
                // is the plant's own as far as the node can tell; only the bus's access control keeps others from
                // publishing on the plant's keys.)
                m(key("u1"), &|b| b.cycle = 1_000_000_000);
            }
            for (k, b) in bad {
                a.put(k, eha_proto::encode(&b)).await.unwrap();
            }
            // The monitor side too.
            let mut b = t.clone();
            b.segments = 3;
            a.put(keys::telemetry(&pp, "u1", keys::Source::Monitor), eha_proto::encode(&b)).await.unwrap();
        }
    });
    // And a replay of the first genuine batches: their samples are held already. Only the plant's batches (remote
    // ones): the attacker's own bad batches on the same key would otherwise be the first it sees, when they come
    // before the plant's, and no genuine batch would be replayed.
    let replayed = attacker
        .declare_subscriber(keys::telemetry(&p, "u1", keys::Source::Plant))
        .allowed_origin(zenoh::sample::Locality::Remote)
        .await
        .unwrap();
    let (a, pp, stop_replay) = (attacker.clone(), p.clone(), Arc::new(AtomicBool::new(false)));
    let stop = stop_replay.clone();
    tokio::spawn(async move {
        let mut seen = std::collections::BTreeSet::new();
        while let Ok(s) = replayed.recv_async().await {
            let bytes = s.payload().to_bytes().into_owned();
            if stop.load(Ordering::Relaxed) || !seen.insert(bytes.clone()) || seen.len() > 4 {
                continue;
            }
            a.put(keys::telemetry(&pp, "u1", keys::Source::Plant), bytes).await.unwrap();
        }
    });
    let checks = three_checks(&n).await;
    stop_replay.store(true, Ordering::Relaxed);
    for (attacked, clean) in checks.iter().zip(&clean_checks) {
        assert_eq!(outcome(attacked), outcome(clean), "check {}, attacked, is the clean run's", clean.check);
    }
    let s = status(&n, "prognostics").await;
    for reason in ["shape", "period", "sample", "unit_mismatch", "unknown_unit", "duplicate"] {
        assert!(s.rejected.get(reason).copied().unwrap_or(0) >= 1, "{reason}: {:?}", s.rejected);
    }
    // The far-ahead cycle is refused as such when it comes first, or as disagreeing with the genuine batches.
    let cycle = ["cycle_ahead", "cycle"].iter().map(|r| s.rejected.get(*r).copied().unwrap_or(0)).sum::<u64>();
    assert!(cycle >= 1, "{:?}", s.rejected);
    assert_eq!(s.rejected.values().sum::<u64>(), n.prog_counters.rejected());
    // Nothing of the attack is in the history: u1's reports are the two checks, u9 has none.
    let history: Vec<HealthReport> =
        serde_json::from_str(&ztimeout!(query(&n.client, &keys::health_history(&p, "u1"), None)).unwrap()).unwrap();
    assert_eq!(history.iter().map(outcome).collect::<Vec<_>>(), checks.iter().map(outcome).collect::<Vec<_>>());
    let none = ztimeout!(query(&n.client, &keys::health_history(&p, "u9"), None)).unwrap();
    assert_eq!(none, "[]");
    let _ = n.stop.send(true);
}

/// A check whose telemetry fits the definition but that the estimation chain cannot assess (a ramp whose command
/// never leaves 0) is stored and published as incomplete, with why, and the unit's next check is complete. A fake
/// plant in the test answers the node's check requests with the unit's genuine responses, the first one tampered.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_check_the_chain_cannot_assess_is_reported_incomplete_and_the_next_is_complete() {
    let _serial = crate::util::serial();
    // The shared estimator is trained (by the first test to ask) before anything here is started or timed.
    crate::nodes::small_estimator();
    let cfg = fleet_cfg();
    let p = cfg.prefix.clone();
    let port = crate::nodes::free_port();
    let listen = vec![format!("tcp/127.0.0.1:{port}")];
    let fake = eha_nodes::open(eha_nodes::zenoh_config(&listen, &[], false).unwrap()).await.unwrap();
    let connect = |_: ()| eha_nodes::zenoh_config(&[], &listen, false).unwrap();
    let (stop, rx) = tokio::sync::watch::channel(false);
    let until = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
        let _ = rx.changed().await;
    };
    let counters = Arc::new(eha_nodes::Counters::default());
    tokio::spawn(eha_nodes::monitor::run(
        eha_nodes::open(connect(())).await.unwrap(),
        cfg.clone(),
        Arc::new(eha_nodes::Counters::default()),
        until(rx.clone()),
    ));
    let (deps, _data) = crate::nodes::prognostics_deps(&cfg);
    tokio::spawn(eha_nodes::prognostics::run(
        eha_nodes::open(connect(())).await.unwrap(),
        cfg.clone(),
        deps,
        counters.clone(),
        until(rx.clone()),
    ));
    let client = eha_nodes::open(connect(())).await.unwrap();
    let health = client.declare_subscriber(keys::health(&p, "u1")).await.unwrap();
    let requests = fake.declare_subscriber(keys::check_request(&p, "u1")).await.unwrap();
    crate::nodes::alive(&client, &keys::node_token(&p, "monitor")).await;
    crate::nodes::alive(&client, &keys::node_token(&p, "prognostics")).await;
    let _token = fake.liveliness().declare_token(keys::unit_token(&p, "u1")).await.unwrap();
    let params = Params::nominal().with_variability(&Tolerances::default(), cfg.units[0].seed);
    let def = Preflight::default();
    for n in 0..2 {
        let req: CheckRequest =
            eha_proto::decode(&ztimeout!(requests.recv_async()).unwrap().payload().to_bytes()).unwrap();
        // As the plant does: the check's conditions first, for the monitor.
        let at = eha_proto::CheckConditions::new("u1", req.check, eha_nodes::wire::reference_conditions());
        fake.put(keys::check_conditions(&p, "u1"), eha_proto::encode(&at)).await.unwrap();
        let traces =
            preflight::run_unit(&params, &FaultLevels::NONE, cfg.units[0].seed.wrapping_add(req.check), &def).unwrap();
        let mut batches = eha_nodes::telemetry::to_batches(
            "u1",
            req.check,
            (0, eha_nodes::wire::reference_conditions()),
            &traces,
            cfg.batch_samples,
        );
        if n == 0 {
            // The first ramp (the segment after the step, the open-loop step and the sines): command all zero.
            let ramp = 2 + def.ol_sines.len() as u16;
            for b in batches.iter_mut().filter(|b| b.segment == ramp) {
                for s in &mut b.samples {
                    s.com = 0.0;
                }
            }
        }
        // Blocking under congestion, as the real plant publishes: a batch dropped on a loaded machine would make the
        // check incomplete for a reason this test is not about.
        for b in &batches {
            fake.put(keys::telemetry(&p, "u1", keys::Source::Plant), eha_proto::encode(b))
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .await
                .unwrap();
        }
        let r = next_report(&health).await;
        assert_eq!(r.check, req.check);
        if n == 0 {
            assert!(!r.complete, "the tampered check is incomplete");
            let why = r.reason.clone().unwrap_or_default();
            assert!(why.contains("precursors") || why.contains("assessment"), "{why}");
        } else {
            assert!(r.complete, "{:?}", r.reason);
        }
        if n == 0 {
            // Ask for the next check now (the node checks once per cycle, an hour here).
            let c = client.clone();
            let key = keys::preflight(&p, "u1");
            tokio::spawn(async move {
                let _ = query_once(&c, &key, None).await;
            });
        }
    }
    // Both reports are stored.
    let history: Vec<HealthReport> =
        serde_json::from_str(&ztimeout!(query(&client, &keys::health_history(&p, "u1"), None)).unwrap()).unwrap();
    assert_eq!(history.iter().map(|r| r.complete).collect::<Vec<_>>(), [false, true]);
    let _ = stop.send(true);
}

/// Floods that would make the node work or hold without bound: 60 preflight queries at once on one unit (at most
/// `max_queued_queries` wait on its check in flight, the others get a `busy` reply naming it), 300 spoofed unit
/// tokens (none monitored), a flood of check requests to the plant (one check per unit running, the latest
/// request waiting, the others superseded; the genuine check after it complete), and a history
/// read page by page.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn floods_are_bounded_and_the_genuine_unit_keeps_being_checked() {
    let _serial = crate::util::serial();
    let mut cfg = fleet_cfg();
    cfg.limits.max_queued_queries = 4;
    let n = start(cfg).await;
    let p = n.cfg.prefix.clone();
    let [first, ..] = three_checks(&n).await;
    assert!(first.complete);
    let attacker = client(&n).await;

    // Preflight queries at once.
    let mut tasks = Vec::new();
    for _ in 0..60 {
        let (a, key) = (attacker.clone(), keys::preflight(&p, "u1"));
        // Waiting as long as a check can take on a loaded machine: what is asserted is the replies, not their time.
        tasks.push(tokio::spawn(async move { query_within(&a, &key, None, 75).await }));
    }
    let (mut reports, mut busy) = (Vec::new(), Vec::new());
    for t in tasks {
        match ztimeout!(t).unwrap() {
            Ok(body) => reports.push(serde_json::from_str::<HealthReport>(&body).unwrap()),
            Err(e) => busy.push(
                serde_json::from_str::<eha_proto::ErrorReply>(&e)
                    .unwrap_or_else(|x| panic!("an error reply is an ErrorReply, not `{e}`: {x}")),
            ),
        }
    }
    let checks: std::collections::BTreeSet<u64> = reports.iter().map(|r| r.check).collect();
    assert!(!reports.is_empty() && !busy.is_empty(), "{} reports, {} busy", reports.len(), busy.len());
    for b in &busy {
        let check = b.busy_check.unwrap_or_else(|| panic!("a busy reply names the check: {b:?}"));
        assert!(checks.contains(&check), "busy on check {check}, reports of {checks:?}");
    }
    // Each check in flight had at most max_queued_queries waiting on it.
    for c in &checks {
        assert!(reports.iter().filter(|r| r.check == *c).count() <= 4, "check {c}");
    }
    assert_eq!(status(&n, "prognostics").await.rejected.get("busy").copied(), Some(busy.len() as u64));

    // Spoofed unit tokens.
    let mut tokens = Vec::new();
    for i in 0..300 {
        tokens.push(attacker.liveliness().declare_token(keys::unit_token(&p, &format!("fake{i}"))).await.unwrap());
    }
    // Check requests (and conditions) for the plant's unit, as fast as one client sends them.
    let handled_before = [status(&n, "plant").await.handled, status(&n, "monitor").await.handled];
    // The plant's requests, and the monitor's: the conditions a plant would publish for each.
    for i in 0..200 {
        attacker
            .put(keys::check_request(&p, "u1"), eha_proto::encode(&CheckRequest::new("u1", 10_000 + i)))
            .await
            .unwrap();
        let at = eha_proto::CheckConditions::new("u1", 10_000 + i, eha_nodes::wire::reference_conditions());
        attacker.put(keys::check_conditions(&p, "u1"), eha_proto::encode(&at)).await.unwrap();
    }
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    let s = loop {
        let s = status(&n, "prognostics").await;
        if s.rejected.get("unknown_unit").copied().unwrap_or(0) >= 300 || std::time::Instant::now() > deadline {
            break s;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    assert_eq!(s.units, ["u1"], "no spoofed unit is monitored");
    assert!(s.rejected["unknown_unit"] >= 300, "{:?}", s.rejected);
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    let plant = loop {
        let s = status(&n, "plant").await;
        if s.rejected.get("superseded").copied().unwrap_or(0) >= 150 || std::time::Instant::now() > deadline {
            break s;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    // One check running and one waiting: the flood's other requests were superseded one by one.
    assert!(plant.rejected.get("superseded").copied().unwrap_or(0) >= 150, "{:?}", plant.rejected);
    // The genuine request goes once both nodes have taken the whole flood: one that came before the flood's last
    // requests would be superseded by them (the newest request is the one served), on either node.
    for (node, before) in ["plant", "monitor"].into_iter().zip(handled_before) {
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        while status(&n, node).await.handled < before + 200 {
            assert!(std::time::Instant::now() < deadline, "the {node} never took the flood's 200 requests");
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    }
    // The genuine unit is still checked, complete.
    let after: HealthReport =
        serde_json::from_str(&ztimeout!(query(&n.client, &keys::preflight(&p, "u1"), None)).unwrap()).unwrap();
    assert!(after.complete, "{:?}", after.reason);
    drop(tokens);

    // The history page by page: one report per reply, each reply naming the next page.
    let all: Vec<HealthReport> =
        serde_json::from_str(&ztimeout!(query(&n.client, &keys::health_history(&p, "u1"), None)).unwrap()).unwrap();
    assert!(all.len() >= 3, "{} reports", all.len());
    let mut paged = Vec::new();
    let mut params = "limit=1".to_owned();
    for _ in 0..all.len() + 1 {
        let replies = n.client.get(format!("{}?{params}", keys::health_history(&p, "u1"))).await.unwrap();
        let reply = ztimeout!(replies.recv_async()).unwrap();
        let sample = reply.result().unwrap();
        let page: Vec<HealthReport> = serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
        assert_eq!(page.len(), 1);
        paged.extend(page);
        match sample.attachment() {
            Some(a) => {
                params = String::from_utf8(a.to_bytes().into_owned()).unwrap().strip_prefix("next=").unwrap().to_owned()
            }
            None => break,
        }
    }
    assert_eq!(paged, all);
    let _ = n.stop.send(true);
}

/// The store: a second node on the same history refuses to start, naming the holder; a full store (its size quota
/// reached) makes the node say so and publish nothing it could not store while it keeps serving the history, and
/// it writes again once there is room; a corrupt row leaves the node serving the other units and reporting the
/// damaged one.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_store_is_locked_survives_a_full_disk_and_a_corrupt_row() {
    let _serial = crate::util::serial();
    // A history whose unit u2 has a corrupt row, u1 none.
    let data = tempfile::tempdir().unwrap();
    {
        let store = eha_nodes::store::Store::open(data.path()).unwrap();
        let mut r: HealthReport = serde_json::from_str(
            r#"{"unit": "u2", "check": 1, "cycle": 0, "time": "2026-12-19T00:00:00.000Z", "complete": false,
            "reason": "x", "faults": {}, "alerts": {}, "health_index": 1.0, "alert": "nominal", "rul": null,
            "precursors": {}}"#,
        )
        .unwrap();
        store.append(&r, None).await.unwrap();
        r.check = 2;
        store.append(&r, None).await.unwrap();
        let path = store.path().to_path_buf();
        drop(store);
        let raw = rusqlite_connection(&path);
        raw.execute_batch("UPDATE reports SET json = '{not json' WHERE unit = 'u2' AND check_id = 2").unwrap();
    }
    let mut cfg = fleet_cfg();
    cfg.limits.store_max_bytes = Some(1 << 16);
    let data_path = data.path().to_path_buf();
    let n = start_in(cfg, data).await;
    let p = n.cfg.prefix.clone();
    let s = status(&n, "prognostics").await;
    let store = s.store.expect("the prognostics node reports its store");
    assert!(store.writable);
    assert!(
        store.damaged.get("u2").is_some_and(|d| d.iter().any(|m| m.contains("check 2") || m.contains(" 2 "))),
        "{:?}",
        store.damaged
    );

    // A second store on the same directory: refused, naming the holder (this process).
    let e = eha_nodes::store::Store::open(&data_path).unwrap_err().to_string();
    assert!(e.contains(&std::process::id().to_string()), "{e}");

    // Checks until the quota is reached: then no report is published that is not in the history.
    let health = n.client.declare_subscriber(keys::health(&p, "u1")).await.unwrap();
    let mut published = Vec::new();
    let mut full = false;
    for _ in 0..60 {
        let r = query_once(&n.client, &keys::preflight(&p, "u1"), None).await;
        while let Ok(Some(s)) = health.try_recv() {
            published.push(serde_json::from_slice::<HealthReport>(&s.payload().to_bytes()).unwrap());
        }
        let st = status(&n, "prognostics").await.store.unwrap();
        if !st.writable {
            assert!(r.is_err(), "a report the store refused is not given to the query: {r:?}");
            assert!(st.last_error.as_deref().unwrap_or("").contains("full"), "{:?}", st.last_error);
            full = true;
            break;
        }
    }
    assert!(full, "the 64 KiB quota is reached");
    let stored: Vec<HealthReport> =
        serde_json::from_str(&ztimeout!(query(&n.client, &keys::health_history(&p, "u1"), None)).unwrap()).unwrap();
    let stored: BTreeMap<u64, &HealthReport> = stored.iter().map(|r| (r.check, r)).collect();
    for r in &published {
        assert_eq!(stored.get(&r.check), Some(&r), "published check {} is stored, unchanged", r.check);
    }
    // Room again: the next check is stored and published.
    n.store.as_ref().unwrap().set_max_bytes(None).await.unwrap();
    let r: HealthReport =
        serde_json::from_str(&ztimeout!(query(&n.client, &keys::preflight(&p, "u1"), None)).unwrap()).unwrap();
    assert!(r.complete, "{:?}", r.reason);
    assert!(status(&n, "prognostics").await.store.unwrap().writable);
    let _ = n.stop.send(true);
}

fn rusqlite_connection(path: &std::path::Path) -> rusqlite::Connection {
    rusqlite::Connection::open(path).unwrap()
}
