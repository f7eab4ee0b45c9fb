//! The plant-simulator node: a fleet of actuators whose faults grow per flight cycle.
//!
//! Serves `<prefix>/*/fault` (fault commands, JSON; only with `fault_injection`, on by default), answers
//! `<prefix>/*/check/request` by drawing the check's operating conditions from the unit's weather, publishing what
//! its sensors read of them on `<prefix>/<unit>/check/conditions` (the monitor runs there), running the preflight on
//! the unit's detailed model at them and publishing its LVDT spool and jack telemetry on
//! `<prefix>/<unit>/telemetry/plant` in batches, and holds a liveliness token for itself and for each unit.
//!
//! A check request is run only for a unit of the fleet named by its key; one that comes while the unit's check is
//! in flight waits for it, a newer one replacing it ([`crate::slots`]): a flood of requests makes the node simulate
//! at most one check per unit at a time and keep one waiting. Everything refused or superseded is counted by reason
//! (the status reply, `<prefix>/status/plant`).

use crate::config::{levels, FleetConfig};
use crate::plant_state::{self, PlantState};
use crate::replay::Replay;
use crate::slots::{self, Slots};
use crate::{lock, telemetry, zerr, Counters};
use anyhow::Context;
use eha_estimation::preflight;
use eha_model::sequence::PREFLIGHT_TOML;
use eha_model::{Fault, FaultLevels, Params, Preflight, Tolerances};
use eha_proto::{keys, CheckRequest, FaultCommand, FaultState};
use eha_recording::Recording;
use std::collections::BTreeMap;
use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::bytes::Encoding;

/// One simulated actuator.
#[derive(Debug, Clone)]
pub struct Unit {
    /// Its parameters (nominal with its own variability).
    pub params: Params,
    /// Noise seed.
    pub seed: u64,
    /// Current fault levels.
    pub faults: FaultLevels,
    /// Growth per flight cycle.
    pub growth: [f64; 6],
    /// Flight cycles flown (a replayed unit: the flight cycle of the last recording played).
    pub cycle: u64,
    /// The recordings a replayed unit plays instead of being simulated (`units.<id>.replay`).
    pub replay: Option<Replay>,
    /// The operating conditions of its checks.
    pub weather: eha_proto::Weather,
}

/// What a check request makes the plant do for a unit.
enum Job {
    /// Simulate the unit as it is now.
    Simulate(Box<Unit>),
    /// Publish a recording; `last` when no other is left after it.
    Replay { recording: Arc<Recording>, last: bool },
}

impl Unit {
    fn state(&self, id: &str) -> FaultState {
        let map = |v: &dyn Fn(Fault) -> f64| -> BTreeMap<eha_proto::FaultName, f64> {
            Fault::ALL.iter().map(|f| (crate::wire::fault_name(*f), v(*f))).collect()
        };
        FaultState {
            unit: id.to_owned(),
            cycle: self.cycle,
            levels: map(&|f| self.faults.get(f)),
            growth: map(&|f| self.growth[f.index()]),
            conditions: Some(self.weather),
        }
    }

    /// The job of the check starting now, or None for a replayed unit whose recordings are used up.
    fn job(&mut self) -> Option<Job> {
        let Some(replay) = &mut self.replay else { return Some(Job::Simulate(Box::new(self.clone()))) };
        let recording = replay.take_next()?;
        self.cycle = recording.manifest.cycle;
        Some(Job::Replay { recording, last: replay.remaining() == 0 })
    }

    /// Whether the unit is replayed and has no recording left to play.
    fn used_up(&self) -> bool {
        self.replay.as_ref().is_some_and(|r| r.remaining() == 0)
    }

    /// One flight cycle: every fault grows by its rate, up to 1. A replayed unit's cycles are its recordings'.
    fn fly(&mut self) {
        if self.replay.is_some() {
            return;
        }
        self.cycle += 1;
        for f in Fault::ALL {
            let v = (self.faults.get(f) + self.growth[f.index()]).min(1.0);
            self.faults.set(f, v).expect("clamped into [0, 1]");
        }
    }

    /// Applies a command atomically: all of it, or nothing and the first field that is wrong.
    fn apply(&mut self, c: &FaultCommand) -> Result<(), String> {
        if let Some(w) = &c.conditions {
            crate::weather::validate("conditions", w)?;
        }
        let (mut faults, mut growth) = (self.faults, self.growth);
        for (name, v) in &c.set {
            let f: Fault = name.parse().map_err(|e| format!("set.{name}: {e}"))?;
            faults.set(f, *v).map_err(|e| format!("set.{name}: {e}"))?;
        }
        for (name, v) in &c.growth {
            let f: Fault = name.parse().map_err(|e| format!("growth.{name}: {e}"))?;
            if !(0.0..=1.0).contains(v) {
                return Err(format!("growth.{name}: {v} is outside [0, 1]"));
            }
            growth[f.index()] = *v;
        }
        (self.faults, self.growth) = (faults, growth);
        if let Some(w) = c.conditions {
            self.weather = w;
        }
        Ok(())
    }
}

/// The fleet's state, shared by the node's tasks.
pub type Fleet = Arc<Mutex<BTreeMap<String, Unit>>>;

/// Builds the fleet of `cfg`. A replayed unit's recordings are read and checked now: each refused one is logged
/// with why (the others are replayed), and a unit with none to replay is an error.
pub fn fleet(cfg: &FleetConfig) -> anyhow::Result<Fleet> {
    let nominal = Params::nominal();
    let tol = Tolerances::default();
    let def = Preflight::default();
    let mut units = BTreeMap::new();
    for u in &cfg.units {
        let faults = levels("faults", &u.faults)?;
        let g = levels("growth", &u.growth)?.as_array();
        let replay = match &u.replay {
            None => None,
            Some(dir) => {
                let (replay, refused) = Replay::load(&u.id, dir, &def, PREFLIGHT_TOML)?;
                for r in &refused {
                    tracing::warn!(unit = %u.id, recording = %r.path.display(), reason = %r.reason,
                        "recording refused: not replayed");
                }
                tracing::info!(unit = %u.id, recordings = replay.remaining(), refused = refused.len(),
                    folder = %dir.display(), "unit replayed from recordings");
                Some(replay)
            }
        };
        let params = nominal.with_variability(&tol, u.seed);
        let weather = u.conditions.unwrap_or_else(crate::weather::reference);
        units.insert(u.id.clone(), Unit { params, seed: u.seed, faults, growth: g, cycle: 0, replay, weather });
    }
    Ok(Arc::new(Mutex::new(units)))
}

/// Builds the fleet of `cfg` and resumes it from the state saved in `dir` ([`PlantState`]): each unit of the
/// fleet file with a saved state of the same seed continues at its saved cycle, levels and growth; the others start
/// as the fleet file says. The state is saved at once, so the file lists exactly the fleet being simulated.
pub fn open_fleet(cfg: &FleetConfig, dir: &std::path::Path) -> anyhow::Result<(Fleet, PlantState)> {
    let fleet = fleet(cfg)?;
    let (state, saved) =
        PlantState::open(dir).with_context(|| format!("opening the plant's state in {}", dir.display()))?;
    {
        let mut units = lock(&fleet);
        for (id, u) in units.iter_mut().filter(|(_, u)| u.replay.is_none()) {
            match saved.get(id) {
                Some(s) if plant_state::resume(u, s) => {
                    tracing::info!(unit = %id, cycle = u.cycle, "resumed from the saved state");
                }
                Some(s) => tracing::warn!(unit = %id, saved_seed = s.seed, seed = u.seed,
                    "the fleet file gives the unit another seed (another build): it starts new"),
                None => tracing::info!(unit = %id, "no saved state: starts as the fleet file says"),
            }
        }
        for id in saved.keys().filter(|id| !units.contains_key(*id)) {
            tracing::warn!(unit = %id, "saved unit not in the fleet file: dropped from the state");
        }
        state.save(units.iter().filter(|(_, u)| u.replay.is_none()))?;
    }
    Ok((fleet, state))
}

/// Check requests queued before new ones are dropped (counted as `queue_full`): one per unit is all a genuine
/// prognostics node sends at a time.
pub(crate) const CHECK_QUEUE: usize = 1024;

/// Runs the plant node until `shutdown` completes, keeping no state across restarts. `counters` counts rejected
/// payloads.
pub async fn run(
    session: zenoh::Session,
    cfg: FleetConfig,
    fleet: Fleet,
    counters: Arc<Counters>,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    run_with(session, cfg, fleet, None, counters, shutdown).await
}

/// [`run`], saving the fleet's state into `saved` (from [`open_fleet`]) after every flight cycle and before a fault
/// command is acknowledged. A save that fails is logged (the simulation goes on; the file keeps the last saved
/// state) and a fault command whose state could not be saved is answered with an error, though applied.
pub async fn run_with(
    session: zenoh::Session,
    cfg: FleetConfig,
    fleet: Fleet,
    saved: Option<PlantState>,
    counters: Arc<Counters>,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let save = |fleet: &Fleet| -> Result<(), String> {
        let Some(s) = &saved else { return Ok(()) };
        // A replayed unit's state is its folder's: a restarted plant replays it from its first recording.
        s.save(lock(fleet).iter().filter(|(_, u)| u.replay.is_none())).map_err(|e| {
            tracing::error!(error = %e, "the plant's state is not saved");
            e.to_string()
        })
    };
    let prefix = cfg.prefix.clone();
    let preflight_def = Arc::new(Preflight::default());
    // Fault injection is a simulator feature: a site that feeds real telemetry turns it off and nobody can reach it.
    let faults_q = match cfg.fault_injection {
        true => Some(session.declare_queryable(keys::fault_all(&prefix)).await.map_err(zerr)?),
        false => None,
    };
    let status_q = session.declare_queryable(keys::status(&prefix, "plant")).await.map_err(zerr)?;
    let (_checks_sub, mut checks) =
        crate::bounded_subscriber(&session, keys::check_request_all(&prefix), CHECK_QUEUE, counters.clone()).await?;
    // One check simulated or streamed per unit, one waiting.
    let slots = Arc::new(Mutex::new(Slots::new(usize::MAX)));
    // The tokens last: a unit that is alive answers check requests.
    let _node_token = session.liveliness().declare_token(keys::node_token(&prefix, "plant")).await.map_err(zerr)?;
    let mut unit_tokens = BTreeMap::new();
    let ids: Vec<String> = lock(&fleet).keys().cloned().collect();
    for id in ids {
        let token = session.liveliness().declare_token(keys::unit_token(&prefix, &id)).await.map_err(zerr)?;
        unit_tokens.insert(id, token);
    }
    // Replayed units whose last recording is published: their tokens go (one message per unit at most).
    let (used_up_tx, mut used_up) = tokio::sync::mpsc::channel::<String>(unit_tokens.len().max(1));
    let mut cycle = tokio::time::interval(Duration::from_secs_f64(cfg.cycle_period_s));
    cycle.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    cycle.tick().await;
    tokio::pin!(shutdown);
    tracing::info!(%prefix, units = unit_tokens.len(), "plant node running");
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            _ = cycle.tick() => {
                for (id, u) in lock(&fleet).iter_mut() {
                    u.fly();
                    counters.metrics.flight_cycles(id, u.cycle);
                }
                counters.metrics.queue("check_requests", checks.len());
                let _ = save(&fleet);
            }
            q = async { match &faults_q { Some(q) => q.recv_async().await, None => std::future::pending().await } } => {
                let Ok(query) = q else { break };
                let payload = query.payload().map(|p| p.to_bytes().into_owned());
                let command = payload.as_ref().is_some_and(|b| !b.is_empty());
                let (mut replies, ok) = fault_replies(&prefix, &fleet, query.key_expr(), payload);
                // A command is acknowledged once it is saved: a plant restarted after the reply still has it.
                if ok && command {
                    if let Err(e) = save(&fleet) {
                        let msg = format!("the command is applied but the plant's state is not saved: {e}");
                        replies = vec![(query.key_expr().to_string(), Err(eha_proto::ErrorReply::json(msg)))];
                    }
                }
                if ok { counters.ok() } else { counters.refuse("bad_command", format_args!("fault query on `{}`", query.key_expr())) }
                for (key, reply) in replies {
                    let res = match reply {
                        Ok(body) => query.reply(key, body).encoding(Encoding::APPLICATION_JSON).await,
                        Err(body) => query.reply_err(body).encoding(Encoding::APPLICATION_JSON).await,
                    };
                    if let Err(e) = res {
                        tracing::warn!(error = %e, "fault reply failed");
                    }
                }
            }
            Some(id) = used_up.recv() => {
                if unit_tokens.remove(&id).is_some() {
                    tracing::info!(unit = %id, "replay finished: the unit's recordings are used up, its token goes");
                }
            }
            q = status_q.recv_async() => {
                let Ok(query) = q else { break };
                let units = lock(&fleet).keys().cloned().collect();
                crate::reply_status(&query, &prefix, &counters.status("plant", units)).await;
            }
            s = checks.recv() => {
                let Some(sample) = s else { break };
                let Some(req) = slots::unit_message::<CheckRequest>(&prefix, &counters, &sample, "check request") else { continue };
                match lock(&fleet).get(&req.unit) {
                    None => {
                        counters.refuse("unknown_unit", format_args!("check request for unit `{}` not in the fleet", req.unit));
                        continue;
                    }
                    Some(u) if u.used_up() => {
                        counters.refuse("replay_done", format_args!("check request for unit `{}`: its recordings are used up", req.unit));
                        continue;
                    }
                    Some(_) => {}
                }
                counters.ok();
                let Some(req) = slots::admit(&slots, &counters, req) else { continue };
                let (session, prefix, def, fleet) = (session.clone(), prefix.clone(), preflight_def.clone(), fleet.clone());
                let (batch, scale, used_up_tx) = (cfg.batch_samples, cfg.time_scale, used_up_tx.clone());
                tokio::spawn(slots::run_in_turn(slots.clone(), req, move |req| {
                    // The unit as it is when its check starts (its faults and cycle move on between checks), or
                    // its next recording.
                    let job = lock(&fleet).get_mut(&req.unit).and_then(Unit::job);
                    let (session, prefix, def, used_up_tx) = (session.clone(), prefix.clone(), def.clone(), used_up_tx.clone());
                    async move {
                        let Some(job) = job else { return };
                        let last = matches!(job, Job::Replay { last: true, .. });
                        let unit = req.unit.clone();
                        if let Err(e) = run_check(session, &prefix, req, job, def, batch, scale).await {
                            tracing::error!(error = %format!("{e:#}"), "check failed");
                        }
                        if last {
                            let _ = used_up_tx.try_send(unit);
                        }
                    }
                }));
            }
        }
    }
    drop(unit_tokens);
    Ok(())
}

/// Simulates one preflight (on a blocking thread: it is CPU work), or takes a replayed unit's recording, and
/// publishes its telemetry.
async fn run_check(
    session: zenoh::Session,
    prefix: &str,
    req: CheckRequest,
    job: Job,
    def: Arc<Preflight>,
    batch: usize,
    time_scale: f64,
) -> anyhow::Result<()> {
    let check = req.check;
    let (traces, cycle, measured) = match job {
        Job::Simulate(unit) => {
            // The check's conditions and what the sensors read of them: the monitor runs at the reading, so it is
            // published before the simulation starts.
            let seed = unit.seed.wrapping_add(check);
            let truth = crate::weather::at(&unit.weather, unit.cycle, seed);
            let operating = eha_model::Operating::default();
            let measured = crate::wire::conditions_wire(operating.measure(&truth, seed));
            publish_conditions(&session, prefix, &req, measured).await?;
            tokio::task::spawn_blocking(move || -> anyhow::Result<_> {
                let params = operating.params_at(&unit.params, &truth).context("the check's conditions")?;
                let t = preflight::run_unit(&params, &unit.faults, seed, &def)?;
                Ok((t, unit.cycle, measured))
            })
            .await
            .context("preflight task")??
        }
        Job::Replay { recording, .. } => {
            let measured = crate::report::recorded_conditions(&recording)
                .map_err(anyhow::Error::msg)?
                .unwrap_or_else(crate::wire::reference_conditions);
            publish_conditions(&session, prefix, &req, measured).await?;
            (recording.plant.clone(), recording.manifest.cycle, measured)
        }
    };
    // Block, not drop, under congestion: a check with a lost batch is wasted.
    let publisher = session
        .declare_publisher(keys::telemetry(prefix, &req.unit, keys::Source::Plant))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .map_err(zerr)?;
    // Paced: the segments stream one after the other, each batch when its last sample is due.
    let start = tokio::time::Instant::now();
    let mut offset = 0.0;
    let mut segment = 0;
    let mut segment_end = 0.0;
    for b in telemetry::to_batches(&req.unit, check, (cycle, measured), &traces, batch) {
        if time_scale > 0.0 {
            if b.segment != segment {
                offset += segment_end;
                segment = b.segment;
            }
            let due = b.t0 + b.dt * b.samples.len().saturating_sub(1) as f64;
            segment_end = due;
            tokio::time::sleep_until(start + Duration::from_secs_f64((offset + due) / time_scale)).await;
        }
        publisher.put(eha_proto::encode(&b)).await.map_err(zerr)?;
    }
    tracing::debug!(unit = %req.unit, check, "plant telemetry published");
    Ok(())
}

/// Publishes the conditions check `req` runs at, for the monitor (which runs the monitoring model at them).
async fn publish_conditions(
    session: &zenoh::Session,
    prefix: &str,
    req: &CheckRequest,
    measured: eha_proto::Conditions,
) -> anyhow::Result<()> {
    let msg = eha_proto::CheckConditions::new(req.unit.clone(), req.check, measured);
    session
        .put(keys::check_conditions(prefix, &req.unit), eha_proto::encode(&msg))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .map_err(zerr)
}

/// One reply of a queryable: its key and its body (Ok = the answer, Err = an error reply's JSON).
pub type Reply = (String, Result<Vec<u8>, Vec<u8>>);

/// The fault queryable's replies, each a key and a body (Ok = state, Err = error JSON), and whether the query was
/// valid: on a unit's key, [`handle_fault_query`]; on a wildcard selector (`<prefix>/*/fault`, `<prefix>/**`), each
/// matching unit's state on its own key (none when it names no unit), and a fault command on one is refused (a
/// command names one unit).
pub fn fault_replies(
    prefix: &str,
    fleet: &Fleet,
    key: &zenoh::key_expr::KeyExpr<'_>,
    payload: Option<Vec<u8>>,
) -> (Vec<Reply>, bool) {
    if !crate::is_wildcard(key.as_str()) {
        let (reply, ok) = handle_fault_query(prefix, fleet, key.as_str(), payload);
        return (vec![(key.to_string(), reply)], ok);
    }
    if payload.is_some_and(|b| !b.is_empty()) {
        let msg = format!("a fault command names one unit: `{key}` is a wildcard selector");
        return (vec![(key.to_string(), Err(eha_proto::ErrorReply::json(msg)))], false);
    }
    let units = lock(fleet);
    // A replayed unit has no fault state (its faults are in its recordings): not a match.
    let simulated = units.iter().filter(|(_, u)| u.replay.is_none()).map(|(id, _)| id);
    let matching = crate::matching_units(key, simulated, |u| keys::fault(prefix, u));
    let replies =
        matching.into_iter().map(|u| (keys::fault(prefix, &u), Ok(eha_proto::to_json(&units[&u].state(&u))))).collect();
    (replies, true)
}

/// The fault queryable's logic on one unit's key: a reply body (Ok = state, Err = error JSON) and whether the query
/// was valid.
pub fn handle_fault_query(
    prefix: &str,
    fleet: &Fleet,
    key: &str,
    payload: Option<Vec<u8>>,
) -> (Result<Vec<u8>, Vec<u8>>, bool) {
    let err = |msg: String| (Err(eha_proto::ErrorReply::json(msg)), false);
    let unit = match keys::unit_of(prefix, key) {
        Ok(u) => u,
        Err(e) => return err(e.to_string()),
    };
    let mut units = lock(fleet);
    let Some(u) = units.get_mut(&unit) else { return err(format!("unknown unit `{unit}`")) };
    if u.replay.is_some() {
        return err(format!("unit `{unit}` is replayed from recordings: it has no fault state to read or command"));
    }
    if let Some(bytes) = payload.filter(|b| !b.is_empty()) {
        let cmd: FaultCommand = match eha_proto::from_json(&bytes) {
            Ok(c) => c,
            Err(e) => return err(e.to_string()),
        };
        if let Err(e) = cmd.validate() {
            return err(e.to_string());
        }
        if let Err(e) = u.apply(&cmd) {
            return err(e);
        }
        tracing::info!(%unit, ?cmd, "fault command applied");
    }
    (Ok(eha_proto::to_json(&u.state(&unit))), true)
}
