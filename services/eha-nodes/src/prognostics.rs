//! The prognostics node: triggers a preflight on every unit once per flight cycle and on demand
//! (`<prefix>/<unit>/preflight`), assembles the plant and monitor telemetry of each check (in any order; a check
//! missing data when `check_timeout_s` expires is reported incomplete, never used), computes the precursors, runs
//! the unit's prognostics chain (`eha_prognostics::identify`, then `eha_prognostics::assess` over the unit's records:
//! the six faults' estimates, each resolvable fault's trend, the remaining useful life and its alerts) and publishes
//! a health report on `<prefix>/<unit>/health`. The rules below are the chain's; the node holds the unit's state
//! (records, baseline, life) in its store and memory.
//!
//! **Baseline.** The first complete check of a unit that looks healthy against the population of healthy units
//! (six `nominal` alerts, every resolvable fault's interval under `eha_estimation::BASELINE_MAX_HIGH`, see
//! `eha_estimation::qualifies_as_baseline`) becomes the unit's *baseline*: every later check is estimated relative to it (see
//! `eha_estimation::estimator`), which removes the unit's own build from the estimates. The report says which
//! (`reference`, `baseline_check`); the trend only uses reports on the unit's current baseline (a dropped or new
//! baseline restarts it). The fleet file's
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
//! A unit of the fleet file is checked while its liveliness token (`<prefix>/alive/unit/<unit>`) is present: as
//! soon as it appears, then once per flight cycle. Tokens of units not in the fleet file are refused and counted
//! (anyone on a shared bus can declare one), unless the fleet file sets `discover = true`, and then up to
//! `max_units` units in all. The node's own token (`<prefix>/alive/node/prognostics`) is declared once it is ready
//! to serve.
//!
//! **Staleness.** Every report says how current the unit's health is (`status`, `since`, `missing`): `stale` after
//! `stale_after_checks` incomplete checks in a row, `unreachable` once the unit's token is gone (reported once, in a
//! report of its own check id — by the check in flight if it expires, after it if it completes — and no check is
//! started until the token is back); the nodes a check needs are
//! followed through their tokens (`<prefix>/alive/node/*`). The fleet status (`<prefix>/status`, [`FleetStatus`])
//! is served, and published when it changes.
//!
//! **Alerts.** Each report that changes the unit's alert level or status causes one alert event
//! (`crate::alerts::transition`), committed with the report and published on `<prefix>/<unit>/alert` after it;
//! `<prefix>/<unit>/alerts` lists the unit's alerts and records an operator's acknowledgement or shelving (committed
//! before the reply).
//!
//! **Standby.** The node works only while it holds its store's directory lock; `eha prognostics` waits on it, so a
//! second node on the same data directory is a standby that takes over, from the store, when the first dies.
//!
//! **Hostile input.** Nothing a peer sends sizes what the node holds: a check's telemetry is assembled into the
//! [`Shape`] of the preflight definition, and a batch that does not fit it, names another unit than its key, repeats
//! samples, or carries an implausible flight cycle is refused and counted by reason (the node's status reply,
//! `<prefix>/status/prognostics`). One check is in flight per unit: a preflight query on a busy unit waits for the
//! check in flight (at most `limits.max_queued_queries` of them, then a `busy` error reply naming the check);
//! history replies are paged; the telemetry queues drop (and count) rather than block zenoh; the store's write
//! queue is bounded. An assessment that fails, even by a panic, is stored and published as an incomplete report
//! with its reason.

use crate::alerts::{AlertMark, StoredAction};
use crate::config::{BaselinePolicy, FleetConfig, RulSettings};
use crate::store::{Store, StoreError};
use crate::telemetry::{Shape, Side};
use crate::{lock, wire, zerr, Counters};
use eha_estimation::alerts::AlertThresholds;
use eha_estimation::estimator::Estimator;
use eha_estimation::precursors;
use eha_model::{Fault, Preflight};
use eha_prognostics::{Baseline, BaselineChange, CheckInput, CheckRecord, Prognosis};
use eha_proto::{
    keys, AlertAction, AlertActionKind, AlertCommand, AlertLevel, AlertRecord, AlertState, CheckRequest, ErrorReply,
    FaultEstimate, FaultRul, FleetStatus, Freshness, HealthReport, HistoryQuery, LevelBreak, MaintenanceAction,
    MaintenanceCommand, MaintenanceRecord, NodeLiveliness, Rul, StoreStatus, TelemetryBatchView, UnitFleetStatus,
    UnitStatus,
};
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime};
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

/// The last flight cycle a unit was checked at (its latest complete report), with the report's wall-clock time and
/// life: what a new check's cycle count is checked against.
#[derive(Debug, Clone, Copy)]
struct LastCycle {
    cycle: u64,
    at: SystemTime,
    life: u32,
}

#[derive(Default)]
struct State {
    units: BTreeSet<String>,
    /// Units discovered on the bus (with `discover`), not in the fleet file: bounded by `max_units`.
    discovered: BTreeSet<String>,
    next_check: HashMap<String, u64>,
    pending: HashMap<(String, u64), Pending>,
    /// Last complete report per unit: what an incomplete one carries over.
    last: HashMap<String, (f64, AlertLevel)>,
    /// Each unit's last checked flight cycle.
    cycles: HashMap<String, LastCycle>,
    /// What the chain keeps of each unit's complete reports, by check id: the trend's data (the last
    /// [`TREND_WINDOW`]). Shared, so that an assessment takes the window without copying the records.
    history: HashMap<String, BTreeMap<u64, Arc<CheckRecord>>>,
    /// Each unit's baseline check.
    baselines: HashMap<String, Arc<Baseline>>,
    /// The fleet file, for each unit's baseline policy.
    cfg: Option<Arc<FleetConfig>>,
    /// Each unit's current life and the last check started before the maintenance that began it.
    lives: HashMap<String, (u32, u64)>,
    /// Units with stored rows that could not be read at start, with what is wrong.
    damaged: BTreeMap<String, Vec<String>>,
    /// Each unit's checks in a row, up to its last report, that were incomplete or could not be started.
    missed: HashMap<String, u32>,
    /// Monitored units whose liveliness token is gone, or was not seen within two flight cycles (at least a check
    /// timeout) of the node's start:
    /// no check can be started on them, so one in flight for a unit in here began before its token went. Each is
    /// reported `unreachable` once: at once when no check of it is in flight; else the check that expires is that
    /// report, and one that completes is published first and followed by it on its own id (reports in check order).
    unreachable: BTreeSet<String>,
    /// Checks whose telemetry is complete and which are being assessed and published (no longer `pending`).
    assessing: BTreeSet<(String, u64)>,
    /// The liveliness of the nodes a check needs (`plant`, `monitor`), from their tokens.
    nodes: BTreeMap<String, NodeLiveliness>,
    /// Each unit's freshness in its last report (what the fleet status says of it).
    freshness: HashMap<String, Freshness>,
    /// The fleet status last published on `<prefix>/status`, but for its time: published again when it changes.
    published: Option<FleetStatus>,
    /// Each unit's alert mark: what its next alert event is relative to (its last stored report's).
    alert_marks: HashMap<String, AlertMark>,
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

    /// Whether a check of `unit` is in flight: waiting for its telemetry, or being assessed and published.
    fn checking(&self, unit: &str) -> bool {
        self.pending.keys().chain(self.assessing.iter()).any(|(u, _)| u == unit)
    }

    /// The unit's missed checks in a row once `report` is stored: 0 after a complete check, one more otherwise.
    fn missed_after(&self, report: &HealthReport) -> u32 {
        match report.complete {
            true => 0,
            false => self.missed.get(&report.unit).copied().unwrap_or(0).saturating_add(1),
        }
    }

    /// Fills a report's `status`, `since` and `missing`: a complete check is `fresh`; an incomplete one names the
    /// nodes whose part is missing (its own, and those whose token is gone) and is `unreachable` when the unit's
    /// token is gone, `stale` when it makes `stale_after_checks` in a row. Changes nothing: [`State::stored`]
    /// counts the report once it is stored.
    fn freshen(&self, report: &mut HealthReport) {
        let unit = &report.unit;
        if report.complete {
            report.freshness = Freshness::default();
        } else {
            let missed = self.missed_after(report);
            let mut missing: BTreeSet<String> = report.freshness.missing.drain(..).collect();
            missing.extend(self.nodes.iter().filter(|(_, l)| **l != NodeLiveliness::Alive).map(|(n, _)| n.clone()));
            let stale_after = self.cfg.as_ref().map_or(3, |c| c.stale_after_checks);
            let status = if self.unreachable.contains(unit) {
                missing.insert("plant".to_owned());
                UnitStatus::Unreachable
            } else if missed >= stale_after {
                UnitStatus::Stale
            } else {
                UnitStatus::Fresh
            };
            let since = (status != UnitStatus::Fresh)
                .then(|| self.cycles.get(unit).map(|l| humantime::format_rfc3339_millis(l.at).to_string()))
                .flatten();
            report.freshness = Freshness { status, since, missing: missing.into_iter().collect() };
        }
    }

    /// Counts a stored report in its unit's missed checks and freshness (what the fleet status says), and a
    /// complete one in its trend data and last checked cycle.
    fn stored(&mut self, report: &HealthReport) {
        self.missed.insert(report.unit.clone(), self.missed_after(report));
        self.freshness.insert(report.unit.clone(), report.freshness.clone());
        if report.complete {
            remember(self.history.entry(report.unit.clone()).or_default(), report);
            let last = LastCycle { cycle: report.cycle, at: SystemTime::now(), life: report.life };
            self.cycles.insert(report.unit.clone(), last);
        }
    }

    /// The units the node is to check: the fleet file's and those discovered.
    fn expected(&self) -> BTreeSet<String> {
        let listed = self.cfg.iter().flat_map(|c| c.units.iter().map(|u| u.id.clone()));
        listed.chain(self.discovered.iter().cloned()).collect()
    }

    /// The fleet's status now (`time` left empty: the caller stamps it).
    fn fleet_status(&self) -> FleetStatus {
        let mut nodes = self.nodes.clone();
        nodes.insert("prognostics".to_owned(), NodeLiveliness::Alive);
        let units = self
            .expected()
            .into_iter()
            .map(|u| {
                let last = self.cycles.get(&u);
                let status = UnitFleetStatus {
                    freshness: self.freshness.get(&u).cloned().unwrap_or_default(),
                    last_check: self.next_check.get(&u).copied().unwrap_or(0),
                    last_cycle: last.map(|l| l.cycle),
                    last_complete: last.map(|l| humantime::format_rfc3339_millis(l.at).to_string()),
                    missed_checks: self.missed.get(&u).copied().unwrap_or(0),
                };
                (u, status)
            })
            .collect();
        FleetStatus { time: String::new(), nodes, units }
    }

    fn baseline_policy(&self, unit: &str) -> BaselinePolicy {
        self.cfg.as_ref().map_or(BaselinePolicy::default(), |c| c.baseline_policy(unit))
    }

    /// Whether the node monitors `unit`: listed in the fleet file, or discovered (with `discover`).
    fn monitors(&self, unit: &str) -> bool {
        self.cfg.as_ref().is_some_and(|c| c.lists(unit)) || self.discovered.contains(unit)
    }

    /// Checks a check's flight cycle count against the unit's last one: not below it in the same life (only a
    /// recorded maintenance starts a life whose count may restart), and not further ahead than the time since
    /// allows at the fleet's cycle period plus `limits.max_cycle_lead` (for a unit never checked: ahead of the
    /// fleet's most advanced unit). A refusal names the reason and why.
    fn plausible_cycle(
        &self,
        unit: &str,
        cycle: u64,
        life: u32,
        now: SystemTime,
    ) -> Result<(), (&'static str, String)> {
        let Some(cfg) = &self.cfg else { return Ok(()) };
        let reach = |l: &LastCycle| {
            let elapsed = now.duration_since(l.at).unwrap_or_default().as_secs_f64();
            let flown = (elapsed / cfg.cycle_period_s).ceil();
            l.cycle
                .saturating_add(if flown.is_finite() { flown as u64 } else { u64::MAX })
                .saturating_add(cfg.limits.max_cycle_lead)
        };
        match self.cycles.get(unit) {
            Some(l) if l.life == life && cycle < l.cycle => Err((
                "cycle_regressed",
                format!(
                    "`cycle` = {cycle} is below the unit's last checked cycle {} and no maintenance is recorded since \
                     (record one on `maintenance` if the unit was replaced or reset)",
                    l.cycle
                ),
            )),
            Some(l) if cycle > reach(l) => Err((
                "cycle_ahead",
                format!(
                    "`cycle` = {cycle} is beyond the {} cycles the unit can have flown since cycle {}",
                    reach(l),
                    l.cycle
                ),
            )),
            Some(_) => Ok(()),
            None => match self.cycles.values().map(reach).max() {
                Some(max) if cycle > max => Err((
                    "cycle_ahead",
                    format!("`cycle` = {cycle} is beyond the fleet's most advanced unit's reach of {max} cycles"),
                )),
                _ => Ok(()),
            },
        }
    }
}

type Shared = Arc<Mutex<State>>;

/// Complete checks per unit the trend is fitted to (the most recent): bounds the node's memory and the fit's cost
/// on a unit with a long life (a few thousand checks, ~1 kB each in memory).
pub const TREND_WINDOW: usize = 2000;

/// Keeps what the chain needs of a complete report in the unit's in-memory trend data (window bounded).
fn remember(history: &mut BTreeMap<u64, Arc<CheckRecord>>, report: &HealthReport) {
    let Some(r) = wire::record(report) else {
        tracing::warn!(unit = %report.unit, check = report.check, "report without its six estimates: not in the trend");
        return;
    };
    history.insert(r.check, Arc::new(r));
    while history.len() > TREND_WINDOW {
        history.pop_first();
    }
}

fn now_rfc3339() -> String {
    humantime::format_rfc3339_millis(SystemTime::now()).to_string()
}

/// The wall-clock time of a stored report (its `time`), or now if it does not parse.
fn report_time(r: &HealthReport) -> SystemTime {
    humantime::parse_rfc3339_weak(&r.time).unwrap_or_else(|_| SystemTime::now())
}

/// What every task of the node shares.
#[derive(Clone)]
struct Ctx {
    session: zenoh::Session,
    prefix: String,
    state: Shared,
    def: Arc<Preflight>,
    shape: Arc<Shape>,
    deps: Deps,
    /// The chain's trend settings and corrections, from the estimator and `deps.rul`.
    prognosis: Arc<Prognosis>,
    counters: Arc<Counters>,
    timeout: Duration,
    max_waiters: usize,
    reads: Arc<tokio::sync::Semaphore>,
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
    // The shape of a check's telemetry, from the preflight definition: the monitoring model's responses to it.
    let shape = {
        let def = def.clone();
        let expected = tokio::task::spawn_blocking(move || {
            eha_estimation::preflight::run_monitor(&eha_model::Params::nominal(), &def)
        })
        .await??;
        Arc::new(Shape::of(&expected))
    };
    let state: Shared = Arc::new(Mutex::new(State::default()));
    {
        let resumed =
            deps.store.resume().map_err(|e| anyhow::anyhow!("resuming from {}: {e}", deps.store.path().display()))?;
        let mut st = lock(&state);
        st.cfg = Some(Arc::new(cfg.clone()));
        for node in ["plant", "monitor"] {
            st.nodes.insert(node.to_owned(), NodeLiveliness::Absent);
        }
        for u in resumed {
            tracing::info!(unit = %u.unit, last_check = u.last_check, reports = u.reports.len(), "resumed");
            if !u.damaged.is_empty() {
                tracing::error!(unit = %u.unit, damaged = ?u.damaged, "stored rows of the unit are unreadable: skipped");
                st.damaged.insert(u.unit.clone(), u.damaged.clone());
            }
            st.next_check.insert(u.unit.clone(), u.last_check);
            let missed = u.reports.iter().rev().take_while(|r| !r.complete).count();
            st.missed.insert(u.unit.clone(), u32::try_from(missed).unwrap_or(u32::MAX));
            if let Some(r) = u.reports.last() {
                st.freshness.insert(u.unit.clone(), r.freshness.clone());
            }
            let last_event = deps.store.last_alert_event(&u.unit).unwrap_or_else(|e| {
                tracing::error!(unit = %u.unit, error = %e, "latest alert event unreadable: the next follows the last report");
                None
            });
            st.alert_marks.insert(u.unit.clone(), AlertMark::resume(u.reports.last(), last_event.as_ref()));
            let last_complete = u.reports.iter().rev().find(|r| r.complete);
            if let Some(r) = last_complete {
                st.last.insert(u.unit.clone(), (r.health_index, r.alert));
                st.cycles.insert(u.unit.clone(), LastCycle { cycle: r.cycle, at: report_time(r), life: r.life });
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
                            st.baselines.insert(u.unit.clone(), Arc::new(wire::baseline(&r)));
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
    let cx = Ctx {
        session: session.clone(),
        prefix: prefix.clone(),
        state: state.clone(),
        def,
        shape,
        deps: deps.clone(),
        prognosis: Arc::new(Prognosis::new(&deps.estimator, &deps.rul)),
        counters: counters.clone(),
        timeout: Duration::from_secs_f64(cfg.check_timeout_s),
        max_waiters: cfg.limits.max_queued_queries,
        reads: Arc::new(tokio::sync::Semaphore::new(cfg.limits.max_concurrent_reads)),
    };
    let alive =
        session.liveliness().declare_subscriber(keys::unit_token(&prefix, "*")).history(true).await.map_err(zerr)?;
    let node_tokens =
        session.liveliness().declare_subscriber(keys::node_token_all(&prefix)).history(true).await.map_err(zerr)?;
    let fleet_q = session.declare_queryable(keys::fleet_status(&prefix)).await.map_err(zerr)?;
    // Bounded queues that never block zenoh's reception: a fleet checking at once sends thousands of batches, and
    // a flood from a hostile peer is dropped and counted, not queued without end.
    let queue = cfg.limits.telemetry_queue;
    let (_plant_sub, mut plant) =
        crate::bounded_subscriber(&session, keys::telemetry_all(&prefix, keys::Source::Plant), queue, counters.clone())
            .await?;
    let (_monitor_sub, mut monitor) = crate::bounded_subscriber(
        &session,
        keys::telemetry_all(&prefix, keys::Source::Monitor),
        queue,
        counters.clone(),
    )
    .await?;
    let preflight_q = session.declare_queryable(keys::preflight_all(&prefix)).await.map_err(zerr)?;
    let history_q = session.declare_queryable(keys::health_history_all(&prefix)).await.map_err(zerr)?;
    let maintenance_q = session.declare_queryable(keys::maintenance_all(&prefix)).await.map_err(zerr)?;
    let alerts_q = session.declare_queryable(keys::alerts_all(&prefix)).await.map_err(zerr)?;
    let alert_command_q = session.declare_queryable(keys::alert_command_all(&prefix)).await.map_err(zerr)?;
    let status_q = session.declare_queryable(keys::status(&prefix, "prognostics")).await.map_err(zerr)?;
    // The token last: a node that is alive has its history loaded and its subscribers and queryables declared.
    let _token = session.liveliness().declare_token(keys::node_token(&prefix, "prognostics")).await.map_err(zerr)?;
    let mut cycle = tokio::time::interval(Duration::from_secs_f64(cfg.cycle_period_s));
    cycle.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut sweep = tokio::time::interval(Duration::from_millis(100));
    let mut store_watch = tokio::time::interval(Duration::from_secs(5));
    let mut store_writable = true;
    tokio::pin!(shutdown);
    tracing::info!(%prefix, "prognostics node running");
    let started = Instant::now();
    // How long a unit of the fleet may take to appear after the start before it is reported unreachable: two
    // flight cycles, and at least a check's timeout (the nodes of a deployment start in any order).
    let grace = Duration::from_secs_f64((2.0 * cfg.cycle_period_s).max(cfg.check_timeout_s));
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            _ = cycle.tick() => {
                let units: Vec<String> = lock(&state).units.iter().cloned().collect();
                for unit in units {
                    let busy = lock(&state).checking(&unit);
                    if !busy {
                        start_check(&cx, &unit, None).await;
                    }
                }
                // A unit of the fleet not seen within the grace after the start cannot be checked: said once.
                if started.elapsed() >= grace {
                    let missing: Vec<String> = {
                        let st = lock(&state);
                        st.expected().into_iter().filter(|u| !st.units.contains(u) && !st.unreachable.contains(u)).collect()
                    };
                    for unit in missing {
                        report_unreachable(&cx, &unit).await;
                    }
                }
                publish_fleet_status(&cx).await;
            }
            s = node_tokens.recv_async() => {
                let Ok(sample) = s else { break };
                let Ok(node) = keys::node_of_token(&prefix, sample.key_expr().as_str()) else { continue };
                // Only the nodes a check needs: the map stays bounded whatever tokens peers declare.
                if node != "plant" && node != "monitor" {
                    continue;
                }
                let l = match sample.kind() {
                    SampleKind::Put => NodeLiveliness::Alive,
                    SampleKind::Delete => NodeLiveliness::Lost,
                };
                let changed = lock(&state).nodes.insert(node.clone(), l) != Some(l);
                if changed {
                    match l {
                        NodeLiveliness::Alive => tracing::info!(%node, "node alive"),
                        _ => tracing::warn!(%node, "node lost: its liveliness token is gone"),
                    }
                    publish_fleet_status(&cx).await;
                }
            }
            q = fleet_q.recv_async() => {
                let Ok(query) = q else { break };
                let status = stamped(lock(&state).fleet_status());
                let _ = query.reply(query.key_expr().clone(), eha_proto::to_json(&status))
                    .encoding(Encoding::APPLICATION_JSON).await;
            }
            _ = store_watch.tick() => {
                // Said once per change, and visible in the status reply meanwhile.
                let h = deps.store.health();
                if h.writable != store_writable {
                    store_writable = h.writable;
                    if h.writable {
                        tracing::info!("the history store is writable again: reports are published again");
                    } else {
                        tracing::error!(error = ?h.last_error, "the history store refuses writes: no report is published until it accepts them");
                    }
                }
            }
            _ = sweep.tick() => {
                counters.metrics.queue("telemetry_plant", plant.len());
                counters.metrics.queue("telemetry_monitor", monitor.len());
                let expired: Vec<((String, u64), Pending)> = {
                    let mut st = lock(&state);
                    let keys: Vec<(String, u64)> = st.pending.iter()
                        .filter(|(_, p)| p.started.elapsed() > cx.timeout).map(|(k, _)| k.clone()).collect();
                    keys.into_iter().filter_map(|k| st.pending.remove(&k).map(|p| (k, p))).collect()
                };
                for ((unit, check), p) in expired {
                    let mut reason = format!("telemetry incomplete after {:.1} s: plant {}; monitor {}",
                        cx.timeout.as_secs_f64(), describe(&p.plant, &cx.shape), describe(&p.monitor, &cx.shape));
                    if lock(&state).unreachable.contains(&unit) {
                        reason = format!("the unit's liveliness token went during the check (its plant is down, or \
                            cut off from this node); {reason}");
                    }
                    let mut report = incomplete(&state, &unit, check, p.plant.cycle().unwrap_or(0), reason);
                    for (node, side) in [("plant", &p.plant), ("monitor", &p.monitor)] {
                        if !side.complete(&cx.shape) {
                            report.freshness.missing.push(node.to_owned());
                        }
                    }
                    publish(&cx, report, p.waiters).await;
                }
            }
            s = alive.recv_async() => {
                let Ok(sample) = s else { break };
                let unit = match keys::unit_of_token(&prefix, sample.key_expr().as_str()) {
                    Ok(u) => u,
                    Err(e) => { counters.refuse("unknown_unit", e); continue; }
                };
                let decided = {
                    let mut st = lock(&state);
                    match sample.kind() {
                        SampleKind::Put if !st.monitors(&unit) => {
                            let listed = st.cfg.as_ref().map_or(0, |c| c.units.len());
                            if cfg.discover && listed + st.discovered.len() < cfg.max_units {
                                tracing::info!(%unit, "unit discovered on the bus");
                                st.discovered.insert(unit.clone());
                                Ok((st.units.insert(unit.clone()), st.checking(&unit)))
                            } else if cfg.discover {
                                Err("max_units reached")
                            } else {
                                Err("not in the fleet file (discover is off)")
                            }
                        }
                        SampleKind::Put => Ok((st.units.insert(unit.clone()), st.checking(&unit))),
                        SampleKind::Delete => {
                            st.units.remove(&unit);
                            Ok((false, st.checking(&unit)))
                        }
                    }
                };
                let (new, busy) = match decided {
                    Ok(d) => d,
                    Err(why) => {
                        counters.refuse("unknown_unit", format_args!("unit token `{unit}`: {why}"));
                        continue;
                    }
                };
                match sample.kind() {
                    SampleKind::Delete => {
                        tracing::warn!(%unit, "unit token gone: the unit cannot be checked");
                        report_unreachable(&cx, &unit).await;
                    }
                    SampleKind::Put => {
                        if lock(&state).unreachable.remove(&unit) {
                            tracing::info!(%unit, "unit reachable again");
                        }
                    }
                }
                // A unit that appears is checked at once, not at the next cycle: a unit first seen new gets its
                // first check (and its baseline) before it has flown.
                if new && !busy {
                    start_check(&cx, &unit, None).await;
                }
            }
            s = plant.recv() => {
                let Some(sample) = s else { break };
                on_batch(&cx, &sample, true).await;
            }
            s = monitor.recv() => {
                let Some(sample) = s else { break };
                on_batch(&cx, &sample, false).await;
            }
            q = history_q.recv_async() => {
                let Ok(query) = q else { break };
                let Some(permit) = read_permit(&cx, &query).await else { continue };
                let cx = cx.clone();
                tokio::spawn(async move {
                    for unit in query_units(&cx, &query, keys::health_history, false).await {
                        serve_history(&cx, query.clone(), unit).await;
                    }
                    drop(permit);
                });
            }
            q = maintenance_q.recv_async() => {
                let Ok(query) = q else { break };
                if refused_wildcard_command(&cx, &query, "a maintenance").await {
                    continue;
                }
                for unit in query_units(&cx, &query, keys::maintenance, false).await {
                    serve_maintenance(&cx, query.clone(), unit).await;
                }
            }
            q = alerts_q.recv_async() => {
                let Ok(query) = q else { break };
                if query.payload().is_some_and(|p| !p.is_empty()) {
                    // Read only: commands have their own key, which access control can refuse a reader.
                    let msg = format!("`{}` is read only: send alert commands to <prefix>/<unit>/alerts/command", query.key_expr());
                    refuse(&query, &cx.counters, "bad_command", ErrorReply::new(msg)).await;
                    continue;
                }
                let Some(permit) = read_permit(&cx, &query).await else { continue };
                let cx = cx.clone();
                tokio::spawn(async move {
                    for unit in query_units(&cx, &query, keys::alerts, false).await {
                        serve_alerts_list(&cx, query.clone(), unit).await;
                    }
                    drop(permit);
                });
            }
            q = alert_command_q.recv_async() => {
                let Ok(query) = q else { break };
                // A command names one unit: a wildcard (`<prefix>/**` browsing included) gets no reply, or a refusal
                // if it carries a command.
                if crate::is_wildcard(query.key_expr().as_str()) {
                    refused_wildcard_command(&cx, &query, "an alert").await;
                    continue;
                }
                if query.payload().is_none_or(|p| p.is_empty()) {
                    let msg = "an alert command needs its payload (`AlertCommand`); the list is <prefix>/<unit>/alerts";
                    refuse(&query, &cx.counters, "bad_command", ErrorReply::new(msg)).await;
                    continue;
                }
                let Some(unit) = query_unit(&cx.prefix, &cx.counters, &query).await else { continue };
                let Some(permit) = read_permit(&cx, &query).await else { continue };
                let cx = cx.clone();
                tokio::spawn(async move {
                    serve_alert_command(&cx, query, unit).await;
                    drop(permit);
                });
            }
            q = status_q.recv_async() => {
                let Ok(query) = q else { break };
                let status = node_status(&cx);
                crate::reply_status(&query, &prefix, &status).await;
            }
            q = preflight_q.recv_async() => {
                let Ok(query) = q else { break };
                // A check moves the actuators: a wildcard selector starts checks only when it names the preflight
                // (`<prefix>/*/preflight`), not when it browses (`<prefix>/**` gets no reply here).
                let key = query.key_expr().as_str();
                if crate::is_wildcard(key) && !key.ends_with("/preflight") {
                    continue;
                }
                for unit in query_units(&cx, &query, keys::preflight, true).await {
                    serve_preflight(&cx, query.clone(), unit).await;
                }
            }
        }
    }
    Ok(())
}

/// The node's status reply: counters by reason, the monitored units, the store's health and damaged units.
fn node_status(cx: &Ctx) -> eha_proto::NodeStatus {
    let (units, damaged) = {
        let st = lock(&cx.state);
        (st.units.iter().cloned().collect(), st.damaged.clone())
    };
    let h = cx.deps.store.health();
    let mut status = cx.counters.status("prognostics", units);
    status.store =
        Some(StoreStatus { writable: h.writable, last_error: h.last_error, failed_writes: h.failed_writes, damaged });
    status
}

/// Serves `<prefix>/<unit>/preflight`: starts a check on the unit and replies with its report; on a unit whose
/// check is in flight, waits for that check's report instead (at most `limits.max_queued_queries` queries per
/// check, then a `busy` error reply naming it).
async fn serve_preflight(cx: &Ctx, query: zenoh::query::Query, unit: String) {
    let (tx, rx) = oneshot::channel();
    let joined = {
        let mut st = lock(&cx.state);
        if !st.units.contains(&unit) {
            Err(ErrorReply::new(format!("unknown unit `{unit}`")))
        } else {
            match st.pending.iter_mut().find(|((u, _), _)| *u == unit) {
                Some(((_, check), p)) if p.waiters.len() >= cx.max_waiters => {
                    let error =
                        format!("busy: check {check} of `{unit}` is in flight with {} queries waiting", cx.max_waiters);
                    Err(ErrorReply { error, busy_check: Some(*check) })
                }
                Some((_, p)) => {
                    p.waiters.push(tx);
                    Ok(None)
                }
                None => Ok(Some(tx)),
            }
        }
    };
    match joined {
        Err(reply) => {
            let reason = if reply.busy_check.is_some() { "busy" } else { "unknown_unit" };
            return refuse(&query, &cx.counters, reason, reply).await;
        }
        Ok(Some(tx)) => start_check(cx, &unit, Some(tx)).await,
        Ok(None) => {}
    }
    let wait = cx.timeout + Duration::from_secs(1);
    // On the unit's own key: the replies to a wildcard selector are one per unit.
    let key = keys::preflight(&cx.prefix, &unit);
    tokio::spawn(async move {
        match tokio::time::timeout(wait, rx).await {
            Ok(Ok(report)) => {
                let _ = query.reply(key, eha_proto::to_json(&report)).encoding(Encoding::APPLICATION_JSON).await;
            }
            _ => {
                let _ = query.reply_err(ErrorReply::json("no report")).await;
            }
        }
    });
}

fn describe(s: &Side, shape: &Shape) -> String {
    if s.complete(shape) {
        "complete".into()
    } else {
        s.missing(shape)
    }
}

/// Serves `<prefix>/<unit>/health/history`: the stored reports as a JSON array, oldest first, at most the query's
/// page size; a reply that leaves matches out carries the next page's selector parameters in its attachment
/// (`next=...`).
async fn serve_history(cx: &Ctx, query: zenoh::query::Query, unit: String) {
    let q = match HistoryQuery::from_parameters(query.parameters().as_str()) {
        Ok(q) => q,
        Err(e) => return refuse(&query, &cx.counters, "bad_query", ErrorReply::new(e)).await,
    };
    let (store, u, page) = (cx.deps.store.clone(), unit.clone(), q);
    let key = keys::health_history(&cx.prefix, &unit);
    let read = tokio::task::spawn_blocking(move || store.history_page(&u, &page)).await;
    match read {
        Ok(Ok(page)) => {
            let mut reply = query.reply(key, eha_proto::to_json(&page.reports)).encoding(Encoding::APPLICATION_JSON);
            if let Some(next) = page.next {
                reply = reply.attachment(format!("{}={}", eha_proto::NEXT_PAGE_ATTACHMENT, next.to_parameters()));
            }
            let _ = reply.await;
            cx.counters.ok();
        }
        Ok(Err(e)) => {
            tracing::error!(%key, error = %e, "history query failed");
            let _ = query.reply_err(ErrorReply::json(e)).await;
        }
        Err(e) => {
            tracing::error!(%key, error = %e, "history read task failed");
            let _ = query.reply_err(ErrorReply::json("the history read failed")).await;
        }
    }
}

/// Refuses `query` with `reply` (a bad request: counted under `reason`).
async fn refuse(query: &zenoh::query::Query, counters: &Counters, reason: &'static str, reply: ErrorReply) {
    counters.refuse(reason, format_args!("query `{}`: {}", query.key_expr(), reply.error));
    let _ = query.reply_err(eha_proto::to_json(&reply)).await;
}

/// A permit to serve a history, maintenance or alerts read, or `None` once `query` is refused as busy (at most
/// `limits.max_concurrent_reads` at once).
async fn read_permit(cx: &Ctx, query: &zenoh::query::Query) -> Option<tokio::sync::OwnedSemaphorePermit> {
    match cx.reads.clone().try_acquire_owned() {
        Ok(p) => Some(p),
        Err(_) => {
            let msg = "busy: too many history, maintenance and alerts queries at once; ask again";
            refuse(query, &cx.counters, "busy", ErrorReply::new(msg)).await;
            None
        }
    }
}

/// Whether `query` is a command (a payload) on a wildcard selector, and so refused: a command names one unit.
async fn refused_wildcard_command(cx: &Ctx, query: &zenoh::query::Query, what: &str) -> bool {
    let wild = crate::is_wildcard(query.key_expr().as_str()) && query.payload().is_some_and(|p| !p.is_empty());
    if wild {
        let msg = format!("{what} command names one unit: `{}` is a wildcard selector", query.key_expr());
        refuse(query, &cx.counters, "bad_command", ErrorReply::new(msg)).await;
    }
    wild
}

/// The units a per-unit query names: the one of a unit's key (none once the query is refused for a bad key), or
/// each known unit a wildcard selector (`<prefix>/*/health/history`, `<prefix>/**`) matches on its key `key_of` —
/// the monitored units, and with `alive_only` false also those the store knows —, possibly none: a query that names
/// no known unit gets no reply.
async fn query_units(
    cx: &Ctx,
    query: &zenoh::query::Query,
    key_of: fn(&str, &str) -> String,
    alive_only: bool,
) -> Vec<String> {
    if !crate::is_wildcard(query.key_expr().as_str()) {
        return query_unit(&cx.prefix, &cx.counters, query).await.into_iter().collect();
    }
    let known: BTreeSet<String> = {
        let st = lock(&cx.state);
        let stored = st.next_check.keys().filter(|_| !alive_only);
        st.units.iter().chain(stored).cloned().collect()
    };
    crate::matching_units(query.key_expr(), &known, |u| key_of(&cx.prefix, u))
}

/// The unit of a per-unit query's key, or `None` once the query is refused for a bad one.
async fn query_unit(prefix: &str, counters: &Counters, query: &zenoh::query::Query) -> Option<String> {
    match keys::unit_of(prefix, query.key_expr().as_str()) {
        Ok(u) => Some(u),
        Err(e) => {
            refuse(query, counters, "bad_query", ErrorReply::new(e)).await;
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
    match tokio::task::spawn_blocking(read).await {
        Ok(Ok(value)) => {
            let _ = query.reply(key, eha_proto::to_json(&value)).encoding(Encoding::APPLICATION_JSON).await;
            true
        }
        Ok(Err(e)) => {
            tracing::error!(%key, error = %e, "{what} query failed");
            let _ = query.reply_err(ErrorReply::json(e)).await;
            false
        }
        Err(e) => {
            tracing::error!(%key, error = %e, "{what} read task failed");
            let _ = query.reply_err(ErrorReply::json(format!("the {what} read failed"))).await;
            false
        }
    }
}

/// Whether `unit` is monitored or in the store; if not, `query` is refused naming it.
async fn known_unit(cx: &Ctx, query: &zenoh::query::Query, unit: &str) -> bool {
    let known = {
        let st = lock(&cx.state);
        st.units.contains(unit) || st.next_check.contains_key(unit)
    };
    if !known {
        refuse(query, &cx.counters, "unknown_unit", ErrorReply::new(format!("unknown unit `{unit}`"))).await;
    }
    known
}

/// The most alerts a reply of `<prefix>/<unit>/alerts` lists (the latest).
pub const ALERTS_REPLY_MAX: usize = 100;

/// Reads a unit's latest alerts ([`ALERTS_REPLY_MAX`], oldest first) with their actions: a blocking read for
/// `spawn_blocking`.
fn alerts_reader(store: Store, unit: String) -> impl FnOnce() -> Result<Vec<AlertRecord>, StoreError> + Send + 'static {
    move || {
        let events = store.alert_events(&unit, ALERTS_REPLY_MAX)?;
        let from = events.iter().map(|e| e.alert).filter(|a| *a > 0).min().unwrap_or(u64::MAX);
        Ok(crate::alerts::alerts(&events, &store.alert_actions(&unit, from)?))
    }
}

/// Serves `<prefix>/<unit>/alerts` (read only, no payload: the dispatcher refuses one): the unit's latest alerts
/// ([`ALERTS_REPLY_MAX`], oldest first).
async fn serve_alerts_list(cx: &Ctx, query: zenoh::query::Query, unit: String) {
    if !known_unit(cx, &query, &unit).await {
        return;
    }
    let key = keys::alerts(&cx.prefix, &unit);
    if reply_stored(&query, key, "alerts", alerts_reader(cx.deps.store.clone(), unit)).await {
        cx.counters.ok();
    }
}

/// Serves `<prefix>/<unit>/alerts/command` (an [`AlertCommand`]; the dispatcher refuses an empty payload): records
/// the acknowledgement or shelving (committed before the reply, the audit trail) and replies with the alert as it
/// now stands. A bad command, an unknown alert, or shelving a cleared one is refused with why, and changes nothing.
async fn serve_alert_command(cx: &Ctx, query: zenoh::query::Query, unit: String) {
    let (state, store, counters) = (&cx.state, &cx.deps.store, &cx.counters);
    if !known_unit(cx, &query, &unit).await {
        return;
    }
    let payload = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
    let command = match eha_proto::from_json::<AlertCommand>(&payload).and_then(|c| c.validate().map(|()| c)) {
        Ok(c) => c,
        Err(e) => return refuse(&query, counters, "bad_command", ErrorReply::new(format!("alert command: {e}"))).await,
    };
    let current = match tokio::task::spawn_blocking(alerts_reader(store.clone(), unit.clone())).await {
        Ok(Ok(a)) => a,
        Ok(Err(e)) => {
            let _ = query.reply_err(ErrorReply::json(e)).await;
            return;
        }
        Err(_) => {
            let _ = query.reply_err(ErrorReply::json("the alerts read failed")).await;
            return;
        }
    };
    let Some(alert) = current.iter().find(|a| a.id == command.alert) else {
        let msg = format!("alert: unit `{unit}` has no alert {} among its latest {ALERTS_REPLY_MAX}", command.alert);
        return refuse(&query, counters, "bad_command", ErrorReply::new(msg)).await;
    };
    if alert.state == AlertState::Cleared && command.action == AlertActionKind::Shelve {
        let msg = format!("action: alert {} of `{unit}` is cleared: there is nothing to shelve", alert.id);
        return refuse(&query, counters, "bad_command", ErrorReply::new(msg)).await;
    }
    let action = StoredAction {
        action: AlertAction {
            action: command.action,
            by: command.by.trim().to_owned(),
            note: command.note.clone(),
            time: now_rfc3339(),
        },
        after_check: alert.last_check.max(lock(state).next_check.get(&unit).copied().unwrap_or(0)),
    };
    if let Err(e) = store.record_alert_action(&unit, alert.id, &action).await {
        tracing::error!(%unit, alert = alert.id, error = %e, "alert action not recorded");
        let _ = query.reply_err(ErrorReply::json(e)).await;
        return;
    }
    tracing::info!(%unit, alert = alert.id, action = ?command.action, by = %action.action.by, "alert action recorded");
    let (s, u, id) = (store.clone(), unit.clone(), alert.id);
    let updated = move || -> Result<AlertRecord, StoreError> {
        let all = alerts_reader(s, u.clone())()?;
        all.into_iter().find(|a| a.id == id).ok_or_else(|| StoreError::Corrupt {
            unit: u,
            check: id,
            reason: "the alert is gone after its action was recorded".into(),
        })
    };
    if reply_stored(&query, keys::alert_command(&cx.prefix, &unit), "alerts", updated).await {
        counters.ok();
    }
}

/// Serves `<prefix>/<unit>/maintenance`: with a [`MaintenanceCommand`] payload, records it (committed before the
/// reply) and starts the unit's next life; without one, replies with the unit's records. A bad command is refused
/// with the field named, and changes nothing.
async fn serve_maintenance(cx: &Ctx, query: zenoh::query::Query, unit: String) {
    let (state, store, counters) = (&cx.state, &cx.deps.store, &cx.counters);
    if !known_unit(cx, &query, &unit).await {
        return;
    }
    let key = keys::maintenance(&cx.prefix, &unit);
    let Some(payload) = query.payload().map(|p| p.to_bytes().into_owned()) else {
        let Some(permit) = read_permit(cx, &query).await else { return };
        let (s, u) = (store.clone(), unit.clone());
        if reply_stored(&query, key, "maintenance", move || s.maintenance(&u)).await {
            counters.ok();
        }
        drop(permit);
        return;
    };
    let command = eha_proto::from_json::<MaintenanceCommand>(&payload).and_then(|c| Ok((c.validate()?, c.note)));
    let (action, note) = match command {
        Ok(c) => c,
        Err(e) => {
            let reply = ErrorReply::new(format!("maintenance command: {e}"));
            return refuse(&query, counters, "bad_command", reply).await;
        }
    };
    let record = {
        let st = lock(state);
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
        let _ = query.reply_err(ErrorReply::json(e)).await;
        return;
    }
    {
        let mut st = lock(state);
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
async fn start_check(cx: &Ctx, unit: &str, waiter: Option<oneshot::Sender<HealthReport>>) {
    cx.counters.metrics.check("started");
    let check = {
        let mut st = lock(&cx.state);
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
        (cx.session.clone(), cx.prefix.clone(), cx.state.clone(), cx.deps.store.clone(), unit.to_owned());
    tokio::spawn(async move {
        // Durable before the request goes out: after a restart the node never reuses a check id.
        if let Err(e) = store.record_check_started(&unit, check).await {
            tracing::error!(%unit, check, error = %e, "check not started: the store refused its id");
            lock(&state).pending.remove(&(unit.clone(), check));
            return;
        }
        let req = eha_proto::encode(&CheckRequest::new(&unit, check));
        if let Err(e) = session.put(keys::check_request(&prefix, &unit), req).await {
            tracing::warn!(%unit, error = %e, "check request not sent");
        }
    });
}

/// One telemetry sample from the bus: decoded in place, tied to its key's unit, placed in its pending check if it
/// fits the preflight's shape and the unit's flight cycle; refused and counted by reason otherwise. A check whose
/// two sides are complete is assessed off the event loop.
async fn on_batch(cx: &Ctx, sample: &zenoh::sample::Sample, from_plant: bool) {
    let counters = &cx.counters;
    counters.metrics.batch(if from_plant { "plant" } else { "monitor" });
    let payload = sample.payload().to_bytes();
    let key = sample.key_expr().as_str();
    let batch: TelemetryBatchView<'_> = match eha_proto::decode(&payload) {
        Ok(b) => b,
        Err(e) => return counters.refuse("malformed", format_args!("telemetry on `{key}`: {e}")),
    };
    match keys::unit_of(&cx.prefix, key) {
        Ok(u) if u == batch.unit => {}
        Ok(u) => {
            return counters.refuse(
                "unit_mismatch",
                format_args!("telemetry on `{key}`: `unit` = `{}` is not the key's `{u}`", batch.unit),
            )
        }
        Err(e) => return counters.refuse("malformed", format_args!("telemetry on `{key}`: {e}")),
    }
    let ready = {
        let mut st = lock(&cx.state);
        if !st.monitors(batch.unit) {
            drop(st);
            return counters
                .refuse("unknown_unit", format_args!("telemetry of unit `{}` not in the fleet", batch.unit));
        }
        let pk = (batch.unit.to_owned(), batch.check);
        let (life, _) = st.life_of(batch.unit, batch.check);
        let first_plant = from_plant && st.pending.get(&pk).is_some_and(|p| p.plant.cycle().is_none());
        if first_plant {
            if let Err((reason, why)) = st.plausible_cycle(batch.unit, batch.cycle, life, SystemTime::now()) {
                if let Some(p) = st.pending.get_mut(&pk) {
                    // Recorded on the side, so that the incomplete report says why.
                    p.plant.note_refusal(reason, why.clone());
                }
                drop(st);
                return counters
                    .refuse(reason, format_args!("telemetry of `{}` check {}: {why}", batch.unit, batch.check));
            }
        }
        let Some(p) = st.pending.get_mut(&pk) else {
            drop(st);
            return counters.refuse(
                "not_pending",
                format_args!(
                    "telemetry of `{}` check {}: no such check in flight (late or foreign)",
                    batch.unit, batch.check
                ),
            );
        };
        let side = if from_plant { &mut p.plant } else { &mut p.monitor };
        if let Err(e) = side.insert(&cx.shape, &batch) {
            drop(st);
            return counters
                .refuse(e.reason, format_args!("telemetry of `{}` check {}: {}", batch.unit, batch.check, e.detail));
        }
        counters.ok();
        if p.plant.complete(&cx.shape) && p.monitor.complete(&cx.shape) {
            st.assessing.insert(pk.clone());
            st.pending.remove(&pk).map(|p| (pk, p))
        } else {
            None
        }
    };
    if let Some(((unit, check), p)) = ready {
        // Assessed and published off the event loop, which keeps draining the telemetry queues meanwhile.
        let cx = cx.clone();
        tokio::spawn(async move {
            let (cx2, u) = (cx.clone(), unit.clone());
            let cycle = p.plant.cycle().unwrap_or(0);
            let (plant, monitor) = (p.plant, p.monitor);
            let assessed = tokio::task::spawn_blocking(move || assess(&cx2, &u, check, &plant, &monitor)).await;
            let report = match assessed {
                Ok(r) => r,
                Err(e) => {
                    // A panic in the estimation chain: the check is stored and published as incomplete, with why.
                    let why = panic_message(e);
                    tracing::error!(%unit, check, error = %why, "assessment failed");
                    incomplete(&cx.state, &unit, check, cycle, format!("assessment failed: {why}"))
                }
            };
            publish(&cx, report, p.waiters).await;
            let owed = {
                let mut st = lock(&cx.state);
                st.assessing.remove(&(unit.clone(), check));
                st.unreachable.contains(&unit) && !st.checking(&unit)
            };
            // The token went during this check (none starts on an unreachable unit): the unit's unreachable report
            // follows this one.
            if owed {
                publish_unreachable(&cx, &unit).await;
            }
        });
    }
}

/// What a failed blocking task said.
fn panic_message(e: tokio::task::JoinError) -> String {
    match e.try_into_panic() {
        Ok(p) => p
            .downcast_ref::<&str>()
            .map(|s| (*s).to_owned())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .map_or_else(|| "panic".to_owned(), |m| format!("panic: {m}")),
        Err(e) => e.to_string(),
    }
}

/// From a complete check to its health report; a check that cannot be assessed gives an incomplete one with why.
fn assess(cx: &Ctx, unit: &str, check: u64, plant: &Side, monitor: &Side) -> HealthReport {
    let (state, def, deps) = (&cx.state, &*cx.def, &cx.deps);
    let cycle = plant.cycle().unwrap_or(0);
    let (Some(actual), Some(expected)) = (plant.traces(&cx.shape, def), monitor.traces(&cx.shape, def)) else {
        return incomplete(state, unit, check, cycle, "telemetry does not match the preflight definition".into());
    };
    let p = match precursors::compute(&actual, &expected) {
        Ok(p) => p,
        Err(e) => return incomplete(state, unit, check, cycle, format!("precursors: {e}")),
    };
    if let Some((name, v)) = p.names.iter().zip(&p.values).find(|(_, v)| !v.is_finite()) {
        return incomplete(state, unit, check, cycle, format!("precursors: `{name}` = {v} is not finite"));
    }
    // The unit's baseline and the records of its earlier checks, for the chain's baseline rule.
    let (base, policy, (life, stale), records) = {
        let st = lock(state);
        let records: Vec<Arc<CheckRecord>> =
            st.history.get(unit).map(|h| h.range(..check).map(|(_, r)| r.clone()).collect()).unwrap_or_default();
        (st.baselines.get(unit).cloned(), st.baseline_policy(unit), st.life_of(unit, check), records)
    };
    let earlier: Vec<&CheckRecord> = records.iter().map(|r| &**r).collect();
    let input = CheckInput { check, cycle, life, before_maintenance: stale, policy, baseline: base.as_deref() };
    let t0 = Instant::now();
    let step = match eha_prognostics::identify(&deps.estimator, &deps.thresholds, &p, &input, &earlier) {
        Ok(s) => s,
        Err(e) => return incomplete(state, unit, check, cycle, format!("identification: {e}")),
    };
    let mut record = step.record;
    if let Some(why) = &step.baseline_refused {
        tracing::info!(unit, check, policy = ?policy, "{why}");
    }
    match step.change {
        BaselineChange::Unchanged => {}
        BaselineChange::Dropped => {
            // The unit keeps no baseline from now on (the next reports and a restart see `baseline_check` null).
            tracing::warn!(unit, check, baseline = base.as_ref().map(|b| b.check), "baseline dropped");
            lock(state).baselines.remove(unit);
        }
        BaselineChange::Taken(b) => {
            // This check becomes the unit's baseline (unless a concurrent one already did).
            let mut st = lock(state);
            if st.baselines.get(unit).is_none_or(|b| cycle < b.cycle) {
                tracing::info!(unit, check, cycle, "baseline taken");
                st.baselines.insert(unit.to_owned(), Arc::new(b));
            }
            record.baseline_check = st.baselines.get(unit).map(|b| b.check);
        }
    }
    let id = step.id;
    let mut faults = BTreeMap::new();
    let mut worst: f64 = 0.0;
    for f in Fault::ALL {
        let e = id.estimate[f.index()];
        faults.insert(wire::fault_name(f), FaultEstimate { level: e.level, low: e.low, high: e.high });
        if deps.estimator.identifiable_with(f, id.reference) {
            worst = worst.max(e.level);
        }
    }
    let health_index = (1.0 - worst).clamp(0.0, 1.0);
    let mut earlier = earlier;
    earlier.push(&record);
    let t1 = Instant::now();
    cx.counters.metrics.identification_seconds.observe((t1 - t0).as_secs_f64());
    let assessment = eha_prognostics::assess(&earlier, &cx.prognosis);
    cx.counters.metrics.rul_seconds.observe(t1.elapsed().as_secs_f64());
    let mut report = HealthReport {
        unit: unit.to_owned(),
        check,
        cycle,
        time: now_rfc3339(),
        complete: true,
        reason: None,
        faults,
        alerts: Fault::ALL
            .iter()
            .map(|f| (wire::fault_name(*f), wire::alert_level(assessment.alerts[f.index()])))
            .collect(),
        health_index,
        alert: wire::alert_level(assessment.alert),
        rul: None,
        rul_reason: None,
        precursors: p.names.iter().cloned().zip(p.values.iter().cloned()).collect(),
        reference: wire::reference_name(record.reference),
        baseline_check: record.baseline_check,
        baseline_refused: step.baseline_refused,
        level_breaks: assessment
            .breaks
            .iter()
            .map(|b| LevelBreak {
                fault: wire::fault_name(b.fault),
                check: b.check,
                cycle: b.at.cycle as u64,
                jump: b.at.jump,
                before: b.at.before,
                after: b.at.after,
                provisional: b.at.provisional,
            })
            .collect(),
        life,
        freshness: Freshness::default(),
    };
    for b in report.level_breaks.iter().filter(|b| b.check == check) {
        tracing::info!(unit, check, fault = %b.fault, jump = b.jump, "change of level: the fault's trend restarts here");
    }
    remaining_life(&mut report, &assessment);
    lock(state).last.insert(unit.to_owned(), (report.health_index, report.alert));
    report
}

/// Fills the report's `rul` (or `rul_reason`) from the chain's assessment of the unit.
fn remaining_life(report: &mut HealthReport, assessment: &eha_prognostics::Assessment) {
    let outcome = match &assessment.life {
        Ok(o) => o,
        Err(e) => {
            tracing::warn!(unit = %report.unit, error = %e, "remaining life not computed");
            report.rul_reason = Some(format!("remaining life not computed: {e}"));
            return;
        }
    };
    let finite = |v: f64| v.is_finite().then_some(v);
    let mut per_fault = BTreeMap::new();
    for f in &outcome.faults {
        // The series are named after the model's faults.
        let Ok(fault) = f.name.parse::<Fault>() else { continue };
        per_fault.insert(
            wire::fault_name(fault),
            FaultRul {
                cycles: finite(f.life.median),
                low: finite(f.life.median).and(finite(f.life.low)),
                high: finite(f.life.median).and(finite(f.life.high)),
                models: f.life.models.iter().map(|(k, w)| (k.as_str().to_owned(), *w)).collect(),
            },
        );
    }
    match (&outcome.life, assessment.driver) {
        (Some(l), Some(driver)) => {
            report.rul = Some(Rul {
                cycles: l.median,
                low: l.low,
                high: finite(l.high),
                fault: wire::fault_name(driver),
                faults: per_fault,
                at_limit: assessment.at_limit.iter().map(|f| wire::fault_name(*f)).collect(),
            })
        }
        (Some(l), None) => report.rul_reason = Some(format!("remaining life driven by `{}`, not a fault", l.driver)),
        (None, _) => report.rul_reason = outcome.reason.clone(),
    }
}

fn incomplete(state: &Shared, unit: &str, check: u64, cycle: u64, reason: String) -> HealthReport {
    let st = lock(state);
    let (health_index, alert) = st.last.get(unit).copied().unwrap_or((1.0, AlertLevel::Nominal));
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
        reference: eha_proto::Reference::Population,
        baseline_check: None,
        baseline_refused: None,
        level_breaks: Vec::new(),
        life,
        freshness: Freshness::default(),
    }
}

/// Reports, once, that a monitored unit cannot be checked (its liveliness token is gone, or was never seen): an
/// incomplete report of its own check id (recorded as started, so ids never repeat), `unreachable`, naming the
/// nodes missing and since when its health is unchanged. The history so explains the gap until the unit is back.
async fn report_unreachable(cx: &Ctx, unit: &str) {
    let in_flight = {
        let mut st = lock(&cx.state);
        if !st.monitors(unit) || !st.unreachable.insert(unit.to_owned()) {
            return;
        }
        // With a check in flight, that check says so (its report if it expires, the next one after it if it
        // completes): the reports stay in check order.
        st.checking(unit)
    };
    if in_flight {
        publish_fleet_status(cx).await;
        return;
    }
    publish_unreachable(cx, unit).await;
}

/// Publishes an unreachable unit's report on a check id of its own (see [`report_unreachable`]).
async fn publish_unreachable(cx: &Ctx, unit: &str) {
    let (check, cycle) = {
        let mut st = lock(&cx.state);
        let n = st.next_check.entry(unit.to_owned()).or_insert(0);
        *n += 1;
        (*n, st.cycles.get(unit).map_or(0, |l| l.cycle))
    };
    if let Err(e) = cx.deps.store.record_check_started(unit, check).await {
        tracing::error!(%unit, check, error = %e, "unreachable unit not reported: the store refused its check id");
        return;
    }
    let reason = "check not started: the unit's liveliness token is gone (its plant is down, or cut off from this \
                  node)"
        .to_owned();
    let report = incomplete(&cx.state, unit, check, cycle, reason);
    publish(cx, report, Vec::new()).await;
    publish_fleet_status(cx).await;
}

/// A fleet status stamped with the time now.
fn stamped(mut s: FleetStatus) -> FleetStatus {
    s.time = now_rfc3339();
    s
}

/// Publishes the fleet status on `<prefix>/status` if it changed since the last time.
async fn publish_fleet_status(cx: &Ctx) {
    let status = {
        let mut st = lock(&cx.state);
        let now = st.fleet_status();
        if st.published.as_ref() == Some(&now) {
            return;
        }
        st.published = Some(now.clone());
        stamped(now)
    };
    let body = eha_proto::to_json(&status);
    if let Err(e) = cx.session.put(keys::fleet_status(&cx.prefix), body).encoding(Encoding::APPLICATION_JSON).await {
        tracing::warn!(error = %e, "fleet status not published");
    }
}

/// Commits the report to the store, then publishes it. A report the store refuses is not published (and the
/// waiting preflight queries get an error reply): what subscribers see is always in the history. A report with a
/// number JSON cannot hold is stored and published as incomplete instead, with why.
async fn publish(cx: &Ctx, mut report: HealthReport, waiters: Vec<oneshot::Sender<HealthReport>>) {
    let (state, store) = (&cx.state, &cx.deps.store);
    lock(state).freshen(&mut report);
    let trend = |r: &HealthReport| {
        serde_json::json!({ "check": r.check, "cycle": r.cycle, "rul": r.rul, "rul_reason": r.rul_reason,
            "health_index": r.health_index, "alert": r.alert })
        .to_string()
    };
    // The alert event the report causes, committed with it (both or neither), so that a restart resumes the mark.
    let event_of = |r: &HealthReport| {
        let mark = lock(state).alert_marks.get(&r.unit).copied().unwrap_or_default();
        crate::alerts::transition(mark, r)
    };
    let (mut event, mut mark) = event_of(&report);
    let t0 = Instant::now();
    let mut stored = store.append_with_event(&report, Some(trend(&report)), event.as_ref()).await;
    cx.counters.metrics.store_commit_seconds.observe(t0.elapsed().as_secs_f64());
    if let Err(StoreError::Unencodable { reason, .. }) = &stored {
        tracing::error!(unit = %report.unit, check = report.check, %reason, "report not encodable: stored as incomplete");
        report = incomplete(state, &report.unit, report.check, report.cycle, format!("report not encodable: {reason}"));
        lock(state).freshen(&mut report);
        (event, mark) = event_of(&report);
        stored = store.append_with_event(&report, Some(trend(&report)), event.as_ref()).await;
    }
    if let Err(e) = stored {
        tracing::error!(unit = %report.unit, check = report.check, error = %e, "report not stored, so not published");
        return;
    }
    {
        let mut st = lock(state);
        st.stored(&report);
        st.alert_marks.insert(report.unit.clone(), mark);
        let since = st.cycles.get(&report.unit).map_or(0, |l| report.cycle.saturating_sub(l.cycle));
        cx.counters.metrics.report(&report, since);
    }
    let body = eha_proto::to_json(&report);
    let key = keys::health(&cx.prefix, &report.unit);
    if let Err(e) = cx.session.put(key, body).encoding(Encoding::APPLICATION_JSON).await {
        tracing::warn!(error = %e, "health report not published");
    }
    if let Some(e) = &event {
        let w = &e.what;
        tracing::info!(unit = %e.unit, alert = e.alert, change = w.change.as_str(), from = %w.from, to = %w.to, status = %w.status, "alert");
        cx.counters
            .metrics
            .alert_events
            .get_or_create(&vec![("change".to_owned(), w.change.as_str().to_owned())])
            .inc();
        let key = keys::alert(&cx.prefix, &e.unit);
        if let Err(err) = cx.session.put(key, eha_proto::to_json(e)).encoding(Encoding::APPLICATION_JSON).await {
            tracing::warn!(error = %err, "alert event not published");
        }
    }
    tracing::info!(unit = %report.unit, check = report.check, complete = report.complete, alert = %report.alert, "health");
    for w in waiters {
        let _ = w.send(report.clone());
    }
}
