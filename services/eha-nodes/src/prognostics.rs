//! The prognostics node: triggers a preflight on every unit once per flight cycle and on demand
//! (`<prefix>/<unit>/preflight`), assembles the plant and monitor telemetry of each check (in any order; a check
//! missing data when `check_timeout_s` expires is reported incomplete, never used), computes the precursors,
//! identifies the six faults, fits each resolvable fault's degradation trend over the unit's history, predicts the
//! remaining useful life and publishes a health report on `<prefix>/<unit>/health`.
//!
//! **Baseline.** The first complete check of a unit that looks healthy against the population of healthy units
//! (six `nominal` alerts, every resolvable fault's interval under `eha_estimation::BASELINE_MAX_HIGH`, see
//! `eha_estimation::qualifies_as_baseline`) becomes the unit's *baseline*: every later check is estimated relative to it (see
//! `eha_estimation::estimator`), which removes the unit's own build from the estimates. The report says which
//! (`reference`, `baseline_check`); the trend only uses reports on the unit's current baseline. The fleet file's
//! `baseline` policy (per unit or for all) can turn this off (`none`) for units of unknown history, or state that the
//! unit is new when first monitored (`first_check`): then its first complete check is the baseline whatever it reads
//! against the population (a new unit's own build can read as a little wear there), and that baseline is trusted
//! (`eha_estimation::BaselineTrust::Asserted`) where a merely healthy-looking one is cross-checked against the
//! population at every check and dropped on disagreement. A unit whose cycle
//! counter goes back below its baseline's cycle is a replaced unit: it gets a new baseline. The baseline is the
//! stored report of that check, so it survives restarts like the rest of the history.
//!
//! **Maintenance.** `<prefix>/<unit>/maintenance` records what the crew did ([`MaintenanceCommand`]: `repair` or
//! `replace`): the unit's next checks start a new *life* (`life` in each report), and the trend and the remaining
//! life use the reports of the current life only; a `replace` also drops the baseline, and the next check the unit's
//! policy takes becomes the new one. A check started before the maintenance still belongs to the old life (and never becomes
//! the new baseline). The record is committed to the store before it is acknowledged; a query without payload
//! replies with the unit's records.
//!
//! Every report is committed to the [`Store`] before it is published (a published report is never lost, even to
//! `kill -9`), and so is every check id before its request is sent (ids never repeat across restarts). On start the
//! node resumes each unit's check counter and trend from the store. `<prefix>/<unit>/health/history` serves the
//! stored reports.
//!
//! Units are discovered from their liveliness tokens (`<prefix>/alive/unit/*`), so the node needs no fleet list; a
//! unit is checked as soon as it appears, then once per flight cycle. The node's own token
//! (`<prefix>/alive/node/prognostics`) is declared once it is ready to serve.

use crate::config::{BaselinePolicy, FleetConfig, RulSettings};
use crate::store::{Store, StoreError};
use crate::telemetry::Side;
use crate::{error_json, zerr, Counters};
use eha_estimation::alerts::{Alert, AlertThresholds};
use eha_estimation::cross_talk::CrossTalkSlope;
use eha_estimation::estimator::{Estimator, LevelBias, LevelEstimate, Reference};
use eha_estimation::{precursors, BaselineTrust};
use eha_model::{Fault, Preflight};
use eha_proto::{
    keys, CheckRequest, FaultEstimate, FaultRul, HealthReport, HistoryQuery, MaintenanceAction, MaintenanceCommand,
    MaintenanceRecord, Rul, TelemetryBatch,
};
use eha_rul::unit::{assess as assess_life, current_life_start};
use eha_rul::{FaultSeries, Observation};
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
    /// The health history.
    pub store: Store,
    /// Remaining-useful-life settings.
    pub rul: RulSettings,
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
    /// Complete reports per unit, by check id, without their precursors: the trend's data (the last
    /// [`TREND_WINDOW`]).
    /// Shared, so that an assessment takes the window without copying the reports.
    history: HashMap<String, BTreeMap<u64, Arc<HealthReport>>>,
    /// Each unit's baseline check.
    baselines: HashMap<String, Arc<Baseline>>,
    /// The fleet file, for each unit's baseline policy.
    cfg: Option<Arc<FleetConfig>>,
    /// Each unit's current life and the last check started before the maintenance that began it.
    lives: HashMap<String, (u32, u64)>,
}

impl State {
    /// The life check `check` of `unit` belongs to, and whether it predates the unit's latest maintenance.
    fn life_of(&self, unit: &str, check: u64) -> (u32, bool) {
        match self.lives.get(unit) {
            Some(&(life, after)) if check <= after => (life.saturating_sub(1), true),
            Some(&(life, _)) => (life, false),
            None => (0, false),
        }
    }

    /// Whether a check of `unit` is in flight.
    fn checking(&self, unit: &str) -> bool {
        self.pending.keys().any(|(u, _)| u == unit)
    }

    fn baseline_policy(&self, unit: &str) -> BaselinePolicy {
        self.cfg.as_ref().map_or(BaselinePolicy::default(), |c| c.baseline_policy(unit))
    }
}

/// A unit's baseline: the check whose precursors later checks are estimated relative to.
#[derive(Debug)]
struct Baseline {
    check: u64,
    cycle: u64,
    precursors: precursors::Precursors,
}

impl Baseline {
    /// The baseline a stored report holds (its precursors, by name).
    fn of(report: &HealthReport) -> Self {
        Baseline {
            check: report.check,
            cycle: report.cycle,
            precursors: precursors::Precursors {
                names: report.precursors.keys().cloned().collect(),
                values: report.precursors.values().cloned().collect(),
                e_raw: Vec::new(),
            },
        }
    }
}

type Shared = Arc<Mutex<State>>;

/// Complete checks per unit the trend is fitted to (the most recent): bounds the node's memory and the fit's cost
/// on a unit with a long life (a few thousand checks, ~1 kB each in memory).
pub const TREND_WINDOW: usize = 2000;

/// Keeps a complete report in the unit's in-memory trend data (precursors dropped, window bounded).
fn remember(history: &mut BTreeMap<u64, Arc<HealthReport>>, report: &HealthReport) {
    let mut r = report.clone();
    r.precursors.clear();
    history.insert(r.check, Arc::new(r));
    while history.len() > TREND_WINDOW {
        history.pop_first();
    }
}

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
    {
        let resumed =
            deps.store.resume().map_err(|e| anyhow::anyhow!("resuming from {}: {e}", deps.store.path().display()))?;
        let mut st = state.lock().unwrap();
        st.cfg = Some(Arc::new(cfg.clone()));
        for u in resumed {
            tracing::info!(unit = %u.unit, last_check = u.last_check, reports = u.reports.len(), "resumed");
            st.next_check.insert(u.unit.clone(), u.last_check);
            let last_complete = u.reports.iter().rev().find(|r| r.complete);
            if let Some(r) = last_complete {
                st.last.insert(u.unit.clone(), (r.health_index, r.alert.clone()));
            }
            if let Some(m) = u.maintenance.last() {
                st.lives.insert(u.unit.clone(), (m.life, m.after_check));
            }
            // A replacement recorded after the last complete report: that report's baseline is the old unit's.
            let replaced_since = u
                .maintenance
                .iter()
                .any(|m| m.action == MaintenanceAction::Replace && last_complete.is_none_or(|r| r.life < m.life));
            if let Some(b) = last_complete.and_then(|r| r.baseline_check).filter(|_| !replaced_since) {
                let q = HistoryQuery { from_check: Some(b), to_check: Some(b), ..HistoryQuery::default() };
                match deps.store.history(&u.unit, &q) {
                    Ok(found) => match found.into_iter().find(|r| r.complete && !r.precursors.is_empty()) {
                        Some(r) => {
                            st.baselines.insert(u.unit.clone(), Arc::new(Baseline::of(&r)));
                        }
                        None => {
                            tracing::warn!(unit = %u.unit, check = b, "baseline check not in the store: a new one will be taken")
                        }
                    },
                    Err(e) => {
                        tracing::warn!(unit = %u.unit, check = b, error = %e, "baseline not read: a new one will be taken")
                    }
                }
            }
            let h = st.history.entry(u.unit).or_default();
            for r in u.reports.iter().filter(|r| r.complete) {
                remember(h, r);
            }
        }
    }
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
    let history_q = session.declare_queryable(keys::health_history_all(&prefix)).await.map_err(zerr)?;
    let maintenance_q = session.declare_queryable(keys::maintenance_all(&prefix)).await.map_err(zerr)?;
    // The token last: a node that is alive has its history loaded and its subscribers and queryables declared.
    let _token = session.liveliness().declare_token(keys::node_token(&prefix, "prognostics")).await.map_err(zerr)?;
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
                    let busy = state.lock().unwrap().checking(&unit);
                    if !busy {
                        start_check(&session, &prefix, &state, &deps.store, &unit, None).await;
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
                    publish(&session, &prefix, &state, &deps.store, report, p.waiters).await;
                }
            }
            s = alive.recv_async() => {
                let Ok(sample) = s else { break };
                let key = sample.key_expr().as_str().to_owned();
                let Some(unit) = key.rsplit('/').next().filter(|u| keys::validate_id("unit", u).is_ok()) else { continue };
                let (new, busy) = {
                    let mut st = state.lock().unwrap();
                    let new = match sample.kind() {
                        SampleKind::Put => st.units.insert(unit.to_owned()),
                        SampleKind::Delete => { st.units.remove(unit); false }
                    };
                    (new, st.checking(unit))
                };
                // A unit that appears is checked at once, not at the next cycle: a unit first seen new gets its
                // first check (and its baseline) before it has flown.
                if new && !busy {
                    start_check(&session, &prefix, &state, &deps.store, unit, None).await;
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
            q = history_q.recv_async() => {
                let Ok(query) = q else { break };
                let store = deps.store.clone();
                let prefix = prefix.clone();
                let counters = counters.clone();
                tokio::spawn(async move { serve_history(&prefix, &store, &counters, query).await });
            }
            q = maintenance_q.recv_async() => {
                let Ok(query) = q else { break };
                serve_maintenance(&prefix, &state, &deps.store, &counters, query).await;
            }
            q = preflight_q.recv_async() => {
                let Ok(query) = q else { break };
                let Some(unit) = query_unit(&prefix, &counters, &query).await else { continue };
                if !state.lock().unwrap().units.contains(&unit) {
                    refuse(&query, &counters, format!("unknown unit `{unit}`")).await;
                    continue;
                }
                let (tx, rx) = oneshot::channel();
                start_check(&session, &prefix, &state, &deps.store, &unit, Some(tx)).await;
                tokio::spawn(async move {
                    match tokio::time::timeout(timeout + Duration::from_secs(1), rx).await {
                        Ok(Ok(report)) => {
                            let _ = query.reply(query.key_expr().clone(), eha_proto::to_json(&report))
                                .encoding(Encoding::APPLICATION_JSON).await;
                        }
                        _ => { let _ = query.reply_err(error_json("no report")).await; }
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

/// Serves `<prefix>/<unit>/health/history`: the stored reports as a JSON array, oldest first.
async fn serve_history(prefix: &str, store: &Store, counters: &Counters, query: zenoh::query::Query) {
    let Some(unit) = query_unit(prefix, counters, &query).await else { return };
    let q = match HistoryQuery::from_parameters(query.parameters().as_str()) {
        Ok(q) => q,
        Err(e) => return refuse(&query, counters, e).await,
    };
    let store = store.clone();
    let u = unit.clone();
    reply_stored(&query, keys::health_history(prefix, &unit), "history", move || store.history(&u, &q)).await;
}

/// Refuses `query` with `message` (a bad request: counted as a rejection).
async fn refuse(query: &zenoh::query::Query, counters: &Counters, message: impl std::fmt::Display) {
    counters.reject();
    let _ = query.reply_err(error_json(message)).await;
}

/// The unit of a per-unit query's key, or `None` once the query is refused for a bad one.
async fn query_unit(prefix: &str, counters: &Counters, query: &zenoh::query::Query) -> Option<String> {
    match keys::unit_of(prefix, query.key_expr().as_str()) {
        Ok(u) => Some(u),
        Err(e) => {
            refuse(query, counters, e).await;
            None
        }
    }
}

/// Replies to `query` on `key` with the JSON of a store read, run on a blocking thread; a failed read is an error
/// reply (the store's fault, not the request's: not counted as a rejection). Whether the read succeeded.
async fn reply_stored<T: serde::Serialize + Send + 'static>(
    query: &zenoh::query::Query,
    key: String,
    what: &'static str,
    read: impl FnOnce() -> Result<T, StoreError> + Send + 'static,
) -> bool {
    match tokio::task::spawn_blocking(read).await.expect("store read task") {
        Ok(value) => {
            let _ = query.reply(key, eha_proto::to_json(&value)).encoding(Encoding::APPLICATION_JSON).await;
            true
        }
        Err(e) => {
            tracing::error!(%key, error = %e, "{what} query failed");
            let _ = query.reply_err(error_json(e)).await;
            false
        }
    }
}

/// Serves `<prefix>/<unit>/maintenance`: with a [`MaintenanceCommand`] payload, records it (committed before the
/// reply) and starts the unit's next life; without one, replies with the unit's records. A bad command is refused
/// with the field named, and changes nothing.
async fn serve_maintenance(
    prefix: &str,
    state: &Shared,
    store: &Store,
    counters: &Counters,
    query: zenoh::query::Query,
) {
    let Some(unit) = query_unit(prefix, counters, &query).await else { return };
    let known = {
        let st = state.lock().unwrap();
        st.units.contains(&unit) || st.next_check.contains_key(&unit)
    };
    if !known {
        return refuse(&query, counters, format!("unknown unit `{unit}`")).await;
    }
    let key = keys::maintenance(prefix, &unit);
    let Some(payload) = query.payload().map(|p| p.to_bytes().into_owned()) else {
        let (s, u) = (store.clone(), unit.clone());
        if reply_stored(&query, key, "maintenance", move || s.maintenance(&u)).await {
            counters.ok();
        }
        return;
    };
    let command = eha_proto::from_json::<MaintenanceCommand>(&payload).and_then(|c| Ok((c.validate()?, c.note)));
    let (action, note) = match command {
        Ok(c) => c,
        Err(e) => {
            tracing::warn!(%unit, error = %e, "maintenance command refused");
            return refuse(&query, counters, format!("maintenance command: {e}")).await;
        }
    };
    let record = {
        let st = state.lock().unwrap();
        MaintenanceRecord {
            unit: unit.clone(),
            life: st.lives.get(&unit).map_or(0, |l| l.0) + 1,
            action,
            note,
            after_check: st.next_check.get(&unit).copied().unwrap_or(0),
            time: now_rfc3339(),
        }
    };
    if let Err(e) = store.record_maintenance(&record).await {
        tracing::error!(%unit, error = %e, "maintenance not recorded");
        let _ = query.reply_err(error_json(e)).await;
        return;
    }
    {
        let mut st = state.lock().unwrap();
        st.lives.insert(unit.clone(), (record.life, record.after_check));
        if action == MaintenanceAction::Replace {
            st.baselines.remove(&unit);
        }
    }
    tracing::info!(%unit, life = record.life, action = action.as_str(), after_check = record.after_check, "maintenance recorded");
    counters.ok();
    let _ = query.reply(key, eha_proto::to_json(&record)).encoding(Encoding::APPLICATION_JSON).await;
}

/// Starts a check: its id and pending entry now (so the caller's "busy" test sees it at once), then, on its own
/// task, the durable record of the id and the request. Many units starting together share one store commit.
async fn start_check(
    session: &zenoh::Session,
    prefix: &str,
    state: &Shared,
    store: &Store,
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
    let (session, prefix, state, store, unit) =
        (session.clone(), prefix.to_owned(), state.clone(), store.clone(), unit.to_owned());
    tokio::spawn(async move {
        // Durable before the request goes out: after a restart the node never reuses a check id.
        if let Err(e) = store.record_check_started(&unit, check).await {
            tracing::error!(%unit, check, error = %e, "check not started: the store refused its id");
            state.lock().unwrap().pending.remove(&(unit.clone(), check));
            return;
        }
        let req = eha_proto::encode(&CheckRequest::new(&unit, check));
        if let Err(e) = session.put(keys::check_request(&prefix, &unit), req).await {
            tracing::warn!(%unit, error = %e, "check request not sent");
        }
    });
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
        let st2 = state.clone();
        let deps2 = deps.clone();
        let session = session.clone();
        let prefix = prefix.to_owned();
        tokio::spawn(async move {
            let report =
                tokio::task::spawn_blocking(move || assess(&st, &def, &deps, &unit, check, &p.plant, &p.monitor))
                    .await
                    .expect("assessment task");
            publish(&session, &prefix, &st2, &deps2.store, report, p.waiters).await;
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
    // The unit's baseline, unless its cycle counter went back below it (a replaced unit) or its policy is none.
    let (base, policy, (life, stale), first) = {
        let st = state.lock().unwrap();
        let policy = st.baseline_policy(unit);
        let base = st.baselines.get(unit).cloned().filter(|b| cycle >= b.cycle && policy != BaselinePolicy::None);
        let (life, stale) = st.life_of(unit, check);
        // The unit's first complete check of this life (a cycle counter that went back starts a new one).
        let first = !st
            .history
            .get(unit)
            .is_some_and(|h| h.values().any(|r| r.complete && r.life == life && r.check < check && r.cycle <= cycle));
        (base, policy, (life, stale), first)
    };
    let trust = match policy {
        BaselinePolicy::FirstCheck => BaselineTrust::Asserted,
        _ => BaselineTrust::CrossChecked,
    };
    let checked = eha_estimation::identify_checked(
        &deps.estimator,
        &deps.thresholds,
        &p,
        base.as_ref().map(|b| (&b.precursors, trust)),
    );
    let (id, distrusted) = match checked {
        Ok(c) => c,
        Err(e) => return incomplete(state, unit, check, cycle, format!("identification: {e}")),
    };
    let mut baseline_check = if distrusted {
        // The unit keeps no baseline from now on (the next reports and a restart see `baseline_check` null).
        tracing::warn!(unit, check, baseline = base.as_ref().map(|b| b.check), "baseline dropped");
        state.lock().unwrap().baselines.remove(unit);
        None
    } else {
        base.as_ref().filter(|_| id.reference == Reference::Baseline).map(|b| b.check)
    };
    if baseline_check.is_none()
        && !distrusted
        && !stale
        && match policy {
            BaselinePolicy::FirstHealthyCheck => eha_estimation::qualifies_as_baseline(&deps.estimator, &id),
            BaselinePolicy::FirstCheck => {
                first && deps.estimator.has_relative() && id.reference == Reference::Population
            }
            BaselinePolicy::None => false,
        }
    {
        // This check becomes the unit's baseline (unless a concurrent one already did).
        let mut st = state.lock().unwrap();
        let keep = st.baselines.get(unit).is_some_and(|b| cycle >= b.cycle);
        if !keep {
            tracing::info!(unit, check, cycle, "baseline taken");
            st.baselines.insert(unit.to_owned(), Arc::new(Baseline { check, cycle, precursors: p.clone() }));
        }
        baseline_check = st.baselines.get(unit).map(|b| b.check);
    }
    let mut faults = BTreeMap::new();
    let mut alerts = BTreeMap::new();
    let mut worst: f64 = 0.0;
    for f in Fault::ALL {
        let e = id.estimate[f.index()];
        faults.insert(f.as_str().to_owned(), FaultEstimate { level: e.level, low: e.low, high: e.high });
        alerts.insert(f.as_str().to_owned(), id.alerts[f.index()].as_str().to_owned());
        if deps.estimator.identifiable_with(f, id.reference) {
            worst = worst.max(e.level);
        }
    }
    let health_index = (1.0 - worst).clamp(0.0, 1.0);
    let mut report = HealthReport {
        unit: unit.to_owned(),
        check,
        cycle,
        time: now_rfc3339(),
        complete: true,
        reason: None,
        faults,
        alerts,
        health_index,
        alert: id.alert.as_str().to_owned(),
        rul: None,
        rul_reason: None,
        precursors: p.names.iter().cloned().zip(p.values.iter().cloned()).collect(),
        reference: id.reference.as_str().to_owned(),
        baseline_check,
        life,
    };
    let history: Vec<Arc<HealthReport>> =
        state.lock().unwrap().history.get(unit).map(|h| h.values().cloned().collect()).unwrap_or_default();
    remaining_life(&mut report, &history, deps);
    state.lock().unwrap().last.insert(unit.to_owned(), (report.health_index, report.alert.clone()));
    report
}

/// Fills the report's `rul` (or `rul_reason`) from the unit's earlier complete reports and this one, and raises
/// the alerts the remaining life calls for ([`crate::config::RulSettings::alert`]): `warning` / `caution` when the
/// lower end of a fault's (and the unit's, for its driving fault) 90 % interval is at or under `warning_cycles` /
/// `caution_cycles` and that fault's estimate already raises at least `advisory`.
fn remaining_life(report: &mut HealthReport, history: &[Arc<HealthReport>], deps: &Deps) {
    let mut reports: Vec<&HealthReport> = history.iter().map(|r| &**r).filter(|r| r.check < report.check).collect();
    reports.push(report);
    let series = trend_series(&reports, &deps.estimator, &deps.rul.bias_corrected_faults());
    let outcome = match assess_life(&series, &deps.rul.unit_config_with(trend_cross_talk(&reports, &deps.estimator))) {
        Ok(o) => o,
        Err(e) => {
            tracing::warn!(unit = %report.unit, error = %e, "remaining life not computed");
            report.rul_reason = Some(format!("remaining life not computed: {e}"));
            return;
        }
    };
    let finite = |v: f64| v.is_finite().then_some(v);
    // Each fault's alert from its estimate, before the remaining life raises any.
    let own = report.alerts.clone();
    let own_alert = |name: &str| own.get(name).and_then(|a| Alert::from_name(a)).unwrap_or(Alert::Nominal);
    let mut per_fault = BTreeMap::new();
    for f in &outcome.faults {
        per_fault.insert(
            f.name.clone(),
            FaultRul {
                cycles: finite(f.life.median),
                low: finite(f.life.median).and(finite(f.life.low)),
                high: finite(f.life.median).and(finite(f.life.high)),
                models: f.life.models.iter().map(|(k, w)| (k.as_str().to_owned(), *w)).collect(),
            },
        );
        if let Some(a) = deps.rul.alert(f.life.low, own_alert(&f.name)) {
            raise(report.alerts.entry(f.name.clone()).or_insert_with(|| "nominal".into()), a);
        }
    }
    match outcome.life {
        Some(l) => {
            if let Some(a) = deps.rul.alert(l.low, own_alert(&l.driver)) {
                raise(&mut report.alert, a);
            }
            report.rul =
                Some(Rul { cycles: l.median, low: l.low, high: finite(l.high), fault: l.driver, faults: per_fault });
        }
        None => report.rul_reason = outcome.reason,
    }
}

fn reference_of(name: &str) -> Reference {
    if name == eha_proto::REFERENCE_BASELINE {
        Reference::Baseline
    } else {
        Reference::Population
    }
}

/// The mean-error table [`trend_series`] corrects the trend of `reports` by: the estimator's, when it was measured
/// against the reference of the latest complete report (the series' reference); None otherwise.
pub fn trend_bias<'a>(reports: &[&HealthReport], estimator: &'a Estimator) -> Option<&'a LevelBias> {
    let latest = reports.iter().rev().find(|r| r.complete)?;
    estimator.level_bias().filter(|b| b.reference == reference_of(&latest.reference))
}

/// The cross-talk slopes the trend of `reports` is corrected by: the estimator's, when the latest complete report is
/// against the unit's baseline (the slopes were measured so); None otherwise.
pub fn trend_cross_talk<'a>(reports: &[&HealthReport], estimator: &'a Estimator) -> Option<&'a [CrossTalkSlope]> {
    let latest = reports.iter().rev().find(|r| r.complete)?;
    estimator.cross_talk().filter(|_| reference_of(&latest.reference) == Reference::Baseline)
}

/// The series a unit's trend is fitted to: for each fault the checks resolve, its estimates over the complete
/// reports of the unit's current life (`reports` in check order; the latest report's `life`, and after the last
/// decrease of the flight-cycle counter, which marks a replaced or reset unit, whose trend starts afresh). The
/// estimates of the faults in `bias_corrected` have the estimator's mean error at their level subtracted
/// ([`eha_estimation::estimator::LevelBias::correct`]) when its table was measured against the series' reference.
pub fn trend_series(reports: &[&HealthReport], estimator: &Estimator, bias_corrected: &[Fault]) -> Vec<FaultSeries> {
    let complete: Vec<&HealthReport> = reports.iter().copied().filter(|r| r.complete).collect();
    let cycles: Vec<u64> = complete.iter().map(|r| r.cycle).collect();
    let life = &complete[current_life_start(&cycles)..];
    // Only the estimates of the latest report's life and reference are comparable with it.
    let (life_no, reference, baseline) =
        life.last().map(|r| (r.life, r.reference.as_str(), r.baseline_check)).unwrap_or_default();
    let life: Vec<&HealthReport> = life
        .iter()
        .copied()
        .filter(|r| {
            r.life == life_no
                && r.reference == reference
                && (reference != eha_proto::REFERENCE_BASELINE || r.baseline_check == baseline)
        })
        .collect();
    let reference = reference_of(reference);
    let bias = trend_bias(reports, estimator);
    Fault::ALL
        .iter()
        .filter(|f| estimator.identifiable_with(**f, reference))
        .map(|f| {
            let bias = bias.filter(|_| bias_corrected.contains(f));
            FaultSeries {
                name: f.as_str().to_owned(),
                obs: life
                    .iter()
                    .filter_map(|r| {
                        let e = r.faults.get(f.as_str())?;
                        let mut e = LevelEstimate { level: e.level, low: e.low, high: e.high };
                        if let Some(b) = bias {
                            e = b.correct(*f, e);
                        }
                        Some(Observation { cycle: r.cycle as f64, level: e.level, low: e.low, high: e.high })
                    })
                    .collect(),
            }
        })
        .collect()
}

/// Raises the alert named `alert` to at least `to` (an unknown name counts as `nominal`).
fn raise(alert: &mut String, to: Alert) {
    if to > Alert::from_name(alert).unwrap_or(Alert::Nominal) {
        *alert = to.as_str().to_owned();
    }
}

fn incomplete(state: &Shared, unit: &str, check: u64, cycle: u64, reason: String) -> HealthReport {
    let st = state.lock().unwrap();
    let (health_index, alert) = st.last.get(unit).cloned().unwrap_or((1.0, "nominal".to_owned()));
    let (life, _) = st.life_of(unit, check);
    drop(st);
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
        reference: eha_proto::REFERENCE_POPULATION.to_owned(),
        baseline_check: None,
        life,
    }
}

/// Commits the report to the store, then publishes it. A report the store refuses is not published (and the
/// waiting preflight queries get no report): what subscribers see is always in the history.
async fn publish(
    session: &zenoh::Session,
    prefix: &str,
    state: &Shared,
    store: &Store,
    report: HealthReport,
    waiters: Vec<oneshot::Sender<HealthReport>>,
) {
    let trend = serde_json::json!({ "check": report.check, "cycle": report.cycle, "rul": report.rul,
        "rul_reason": report.rul_reason, "health_index": report.health_index, "alert": report.alert });
    if let Err(e) = store.append(&report, Some(trend.to_string())).await {
        tracing::error!(unit = %report.unit, check = report.check, error = %e, "report not stored, so not published");
        return;
    }
    if report.complete {
        remember(state.lock().unwrap().history.entry(report.unit.clone()).or_default(), &report);
    }
    let body = eha_proto::to_json(&report);
    if let Err(e) = session.put(keys::health(prefix, &report.unit), body).encoding(Encoding::APPLICATION_JSON).await {
        tracing::warn!(error = %e, "health report not published");
    }
    tracing::info!(unit = %report.unit, check = report.check, complete = report.complete, alert = %report.alert, "health");
    for w in waiters {
        let _ = w.send(report.clone());
    }
}
