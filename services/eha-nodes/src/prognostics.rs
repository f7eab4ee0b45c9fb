//! The prognostics node: triggers a preflight on every unit once per flight cycle and on demand
//! (`<prefix>/<unit>/preflight`), assembles the plant and monitor telemetry of each check (in any order; a check
//! missing data when `check_timeout_s` expires is reported incomplete, never used), computes the precursors,
//! identifies the six faults and publishes a health report on `<prefix>/<unit>/health`.
//!
//! Units are discovered from their liveliness tokens (`<prefix>/alive/unit/*`), so the node needs no fleet list.

use crate::config::FleetConfig;
use crate::telemetry::Side;
use crate::{zerr, Counters};
use eha_estimation::alerts::AlertThresholds;
use eha_estimation::estimator::Estimator;
use eha_estimation::{identify, precursors};
use eha_model::{Fault, Preflight};
use eha_proto::{keys, CheckRequest, FaultEstimate, HealthReport, TelemetryBatch};
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::oneshot;
use zenoh::bytes::Encoding;
use zenoh::sample::SampleKind;

/// What the prognostics node computes with.
#[derive(Clone)]
pub struct Deps {
    /// The six-fault estimator (built or loaded by the caller).
    pub estimator: Arc<Estimator>,
    /// Alert thresholds.
    pub thresholds: AlertThresholds,
}

struct Pending {
    plant: Side,
    monitor: Side,
    started: Instant,
    waiters: Vec<oneshot::Sender<HealthReport>>,
}

#[derive(Default)]
struct State {
    units: BTreeSet<String>,
    next_check: HashMap<String, u64>,
    pending: HashMap<(String, u64), Pending>,
    /// Last complete report per unit: what an incomplete one carries over.
    last: HashMap<String, (f64, String)>,
}

type Shared = Arc<Mutex<State>>;

/// Telemetry batches the node can hold unprocessed per stream.
const TELEMETRY_QUEUE: usize = 1 << 16;

fn now_rfc3339() -> String {
    humantime::format_rfc3339_millis(std::time::SystemTime::now()).to_string()
}

/// Runs the prognostics node until `shutdown` completes.
pub async fn run(
    session: zenoh::Session,
    cfg: FleetConfig,
    deps: Deps,
    counters: Arc<Counters>,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let prefix = cfg.prefix.clone();
    let def = Arc::new(Preflight::default());
    let state: Shared = Arc::new(Mutex::new(State::default()));
    let _token = session.liveliness().declare_token(keys::node_token(&prefix, "prognostics")).await.map_err(zerr)?;
    let alive =
        session.liveliness().declare_subscriber(keys::unit_token(&prefix, "*")).history(true).await.map_err(zerr)?;
    // Deep queues: a fleet checking at once sends thousands of batches; zenoh's reception must never wait on us.
    let plant = session
        .declare_subscriber(keys::telemetry_all(&prefix, keys::Source::Plant))
        .with(zenoh::handlers::FifoChannel::new(TELEMETRY_QUEUE))
        .await
        .map_err(zerr)?;
    let monitor = session
        .declare_subscriber(keys::telemetry_all(&prefix, keys::Source::Monitor))
        .with(zenoh::handlers::FifoChannel::new(TELEMETRY_QUEUE))
        .await
        .map_err(zerr)?;
    let preflight_q = session.declare_queryable(keys::preflight_all(&prefix)).await.map_err(zerr)?;
    let mut cycle = tokio::time::interval(Duration::from_secs_f64(cfg.cycle_period_s));
    cycle.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut sweep = tokio::time::interval(Duration::from_millis(100));
    let timeout = Duration::from_secs_f64(cfg.check_timeout_s);
    tokio::pin!(shutdown);
    tracing::info!(%prefix, "prognostics node running");
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            _ = cycle.tick() => {
                let units: Vec<String> = state.lock().unwrap().units.iter().cloned().collect();
                for unit in units {
                    let busy = state.lock().unwrap().pending.keys().any(|(u, _)| *u == unit);
                    if !busy {
                        start_check(&session, &prefix, &state, &unit, None).await;
                    }
                }
            }
            _ = sweep.tick() => {
                let expired: Vec<((String, u64), Pending)> = {
                    let mut st = state.lock().unwrap();
                    let keys: Vec<(String, u64)> = st.pending.iter()
                        .filter(|(_, p)| p.started.elapsed() > timeout).map(|(k, _)| k.clone()).collect();
                    keys.into_iter().filter_map(|k| st.pending.remove(&k).map(|p| (k, p))).collect()
                };
                for ((unit, check), p) in expired {
                    let reason = format!("telemetry incomplete after {:.1} s: plant {}; monitor {}",
                        timeout.as_secs_f64(), describe(&p.plant), describe(&p.monitor));
                    let report = incomplete(&state, &unit, check, p.plant.cycle, reason);
                    publish(&session, &prefix, report, p.waiters).await;
                }
            }
            s = alive.recv_async() => {
                let Ok(sample) = s else { break };
                let key = sample.key_expr().as_str().to_owned();
                let Some(unit) = key.rsplit('/').next().filter(|u| keys::validate_id("unit", u).is_ok()) else { continue };
                let mut st = state.lock().unwrap();
                match sample.kind() {
                    SampleKind::Put => { st.units.insert(unit.to_owned()); }
                    SampleKind::Delete => { st.units.remove(unit); }
                }
            }
            s = plant.recv_async() => {
                let Ok(sample) = s else { break };
                on_batch(&session, &prefix, &state, &def, &deps, &counters, &sample, true).await;
            }
            s = monitor.recv_async() => {
                let Ok(sample) = s else { break };
                on_batch(&session, &prefix, &state, &def, &deps, &counters, &sample, false).await;
            }
            q = preflight_q.recv_async() => {
                let Ok(query) = q else { break };
                let unit = match keys::unit_of(&prefix, query.key_expr().as_str()) {
                    Ok(u) if state.lock().unwrap().units.contains(&u) => u,
                    Ok(u) => {
                        counters.reject();
                        let _ = query.reply_err(format!("{{\"error\": \"unknown unit `{u}`\"}}")).await;
                        continue;
                    }
                    Err(e) => {
                        counters.reject();
                        let _ = query.reply_err(eha_proto::to_json(&serde_json::json!({"error": e.to_string()}))).await;
                        continue;
                    }
                };
                let (tx, rx) = oneshot::channel();
                start_check(&session, &prefix, &state, &unit, Some(tx)).await;
                tokio::spawn(async move {
                    match tokio::time::timeout(timeout + Duration::from_secs(1), rx).await {
                        Ok(Ok(report)) => {
                            let _ = query.reply(query.key_expr().clone(), eha_proto::to_json(&report))
                                .encoding(Encoding::APPLICATION_JSON).await;
                        }
                        _ => { let _ = query.reply_err("{\"error\": \"no report\"}").await; }
                    }
                });
            }
        }
    }
    Ok(())
}

fn describe(s: &Side) -> String {
    if s.complete() {
        "complete".into()
    } else {
        s.missing()
    }
}

async fn start_check(
    session: &zenoh::Session,
    prefix: &str,
    state: &Shared,
    unit: &str,
    waiter: Option<oneshot::Sender<HealthReport>>,
) {
    let check = {
        let mut st = state.lock().unwrap();
        let n = st.next_check.entry(unit.to_owned()).or_insert(0);
        *n += 1;
        let check = *n;
        st.pending.insert(
            (unit.to_owned(), check),
            Pending {
                plant: Side::default(),
                monitor: Side::default(),
                started: Instant::now(),
                waiters: waiter.into_iter().collect(),
            },
        );
        check
    };
    let req = eha_proto::encode(&CheckRequest::new(unit, check));
    if let Err(e) = session.put(keys::check_request(prefix, unit), req).await {
        tracing::warn!(%unit, error = %e, "check request not sent");
    }
}

#[allow(clippy::too_many_arguments)]
async fn on_batch(
    session: &zenoh::Session,
    prefix: &str,
    state: &Shared,
    def: &Arc<Preflight>,
    deps: &Deps,
    counters: &Counters,
    sample: &zenoh::sample::Sample,
    from_plant: bool,
) {
    let batch: TelemetryBatch = match eha_proto::decode(&sample.payload().to_bytes()) {
        Ok(b) => b,
        Err(e) => {
            counters.reject();
            tracing::warn!(key = %sample.key_expr(), error = %e, "rejected telemetry batch");
            return;
        }
    };
    let ready = {
        let mut st = state.lock().unwrap();
        let key = (batch.unit.clone(), batch.check);
        let Some(p) = st.pending.get_mut(&key) else {
            tracing::debug!(unit = %batch.unit, check = batch.check, "batch of a check not pending (late or foreign)");
            return;
        };
        let side = if from_plant { &mut p.plant } else { &mut p.monitor };
        if !side.insert(batch) {
            counters.reject();
            tracing::warn!(key = %sample.key_expr(), "rejected telemetry batch inconsistent with its check");
            return;
        }
        counters.ok();
        if p.plant.complete() && p.monitor.complete() {
            st.pending.remove(&key).map(|p| (key, p))
        } else {
            None
        }
    };
    if let Some(((unit, check), p)) = ready {
        // Assessed and published off the event loop, which keeps draining the telemetry queues meanwhile.
        let def = def.clone();
        let deps = deps.clone();
        let st = state.clone();
        let session = session.clone();
        let prefix = prefix.to_owned();
        tokio::spawn(async move {
            let report =
                tokio::task::spawn_blocking(move || assess(&st, &def, &deps, &unit, check, &p.plant, &p.monitor))
                    .await
                    .expect("assessment task");
            publish(&session, &prefix, report, p.waiters).await;
        });
    }
}

/// From a complete check to its health report.
fn assess(
    state: &Shared,
    def: &Preflight,
    deps: &Deps,
    unit: &str,
    check: u64,
    plant: &Side,
    monitor: &Side,
) -> HealthReport {
    let cycle = plant.cycle;
    let (Some(actual), Some(expected)) = (plant.traces(def), monitor.traces(def)) else {
        return incomplete(state, unit, check, cycle, "telemetry does not match the preflight definition".into());
    };
    let p = match precursors::compute(&actual, &expected) {
        Ok(p) => p,
        Err(e) => return incomplete(state, unit, check, cycle, format!("precursors: {e}")),
    };
    let id = match identify(&deps.estimator, &deps.thresholds, &p) {
        Ok(id) => id,
        Err(e) => return incomplete(state, unit, check, cycle, format!("identification: {e}")),
    };
    let mut faults = BTreeMap::new();
    let mut alerts = BTreeMap::new();
    let mut worst: f64 = 0.0;
    for f in Fault::ALL {
        let e = id.estimate[f.index()];
        faults.insert(f.as_str().to_owned(), FaultEstimate { level: e.level, low: e.low, high: e.high });
        alerts.insert(f.as_str().to_owned(), id.alerts[f.index()].as_str().to_owned());
        if deps.estimator.identifiable(f) {
            worst = worst.max(e.level);
        }
    }
    let health_index = (1.0 - worst).clamp(0.0, 1.0);
    let alert = id.alert.as_str().to_owned();
    state.lock().unwrap().last.insert(unit.to_owned(), (health_index, alert.clone()));
    HealthReport {
        unit: unit.to_owned(),
        check,
        cycle,
        time: now_rfc3339(),
        complete: true,
        reason: None,
        faults,
        alerts,
        health_index,
        alert,
        rul: None,
        rul_reason: Some("remaining useful life needs the health history (not yet built)".into()),
        precursors: p.names.iter().cloned().zip(p.values.iter().cloned()).collect(),
    }
}

fn incomplete(state: &Shared, unit: &str, check: u64, cycle: u64, reason: String) -> HealthReport {
    let (health_index, alert) = state.lock().unwrap().last.get(unit).cloned().unwrap_or((1.0, "nominal".to_owned()));
    HealthReport {
        unit: unit.to_owned(),
        check,
        cycle,
        time: now_rfc3339(),
        complete: false,
        reason: Some(reason),
        faults: BTreeMap::new(),
        alerts: BTreeMap::new(),
        health_index,
        alert,
        rul: None,
        rul_reason: Some("check incomplete".into()),
        precursors: BTreeMap::new(),
    }
}

async fn publish(
    session: &zenoh::Session,
    prefix: &str,
    report: HealthReport,
    waiters: Vec<oneshot::Sender<HealthReport>>,
) {
    let body = eha_proto::to_json(&report);
    if let Err(e) = session.put(keys::health(prefix, &report.unit), body).encoding(Encoding::APPLICATION_JSON).await {
        tracing::warn!(error = %e, "health report not published");
    }
    tracing::info!(unit = %report.unit, check = report.check, complete = report.complete, alert = %report.alert, "health");
    for w in waiters {
        let _ = w.send(report.clone());
    }
}
