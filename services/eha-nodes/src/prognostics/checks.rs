//! A check's course: started (its id stored before its request goes), its telemetry placed as it arrives, assessed
//! off the event loop once both sides are complete (precursors, then the unit's prognostics chain) into its health
//! report, or reported incomplete when it expires.

use super::publish::{publish, publish_unreachable};
use super::state::{Pending, Shared};
use super::{now_rfc3339, Ctx};
use crate::telemetry::Side;
use crate::{lock, report, wire};
use eha_prognostics::{BaselineChange, CheckInput, CheckRecord};
use eha_proto::{keys, AlertLevel, CheckRequest, Freshness, HealthReport, TelemetryBatchView};
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Instant, SystemTime};
use tokio::sync::oneshot;

/// Starts a check: its id and pending entry now (so the caller's "busy" test sees it at once), then, on its own
/// task, the durable record of the id and the request. Many units starting together share one store commit.
pub(super) async fn start_check(cx: &Ctx, unit: &str, waiter: Option<oneshot::Sender<HealthReport>>) {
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
pub(super) async fn on_batch(cx: &Ctx, sample: &zenoh::sample::Sample, from_plant: bool) {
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

/// Reports incomplete every check whose telemetry is still missing after the check timeout, saying what each side
/// lacks (and that the unit's token went, if it did).
pub(super) async fn expire_checks(cx: &Ctx) {
    let expired: Vec<((String, u64), Pending)> = {
        let mut st = lock(&cx.state);
        let keys: Vec<(String, u64)> =
            st.pending.iter().filter(|(_, p)| p.started.elapsed() > cx.timeout).map(|(k, _)| k.clone()).collect();
        keys.into_iter().filter_map(|k| st.pending.remove(&k).map(|p| (k, p))).collect()
    };
    for ((unit, check), p) in expired {
        let mut reason = format!(
            "telemetry incomplete after {:.1} s: plant {}; monitor {}",
            cx.timeout.as_secs_f64(),
            p.plant.describe(&cx.shape),
            p.monitor.describe(&cx.shape)
        );
        if lock(&cx.state).unreachable.contains(&unit) {
            reason = format!(
                "the unit's liveliness token went during the check (its plant is down, or \
                cut off from this node); {reason}"
            );
        }
        let mut report = incomplete(&cx.state, &unit, check, p.plant.cycle().unwrap_or(0), reason);
        for (node, side) in [("plant", &p.plant), ("monitor", &p.monitor)] {
            if !side.complete(&cx.shape) {
                report.freshness.missing.push(node.to_owned());
            }
        }
        publish(cx, report, p.waiters).await;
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
    let measured = plant.conditions();
    if measured != monitor.conditions() {
        let why = format!(
            "the monitor ran at other conditions ({:?}) than the plant measured ({measured:?})",
            monitor.conditions()
        );
        return incomplete(state, unit, check, cycle, why);
    }
    let p = match report::precursors_of(&actual, &expected) {
        Ok(p) => p,
        Err(why) => return incomplete(state, unit, check, cycle, why),
    };
    // The unit's baseline and the records of its earlier checks, for the chain's baseline rule.
    let (base, policy, (life, stale), records) = {
        let st = lock(state);
        let records: Vec<Arc<CheckRecord>> =
            st.history.get(unit).map(|h| h.range(..check).map(|(_, r)| r.clone()).collect()).unwrap_or_default();
        (st.baselines.get(unit).cloned(), st.baseline_policy(unit), st.life_of(unit, check), records)
    };
    let earlier: Vec<&CheckRecord> = records.iter().map(|r| &**r).collect();
    let input = CheckInput {
        check,
        cycle,
        life,
        before_maintenance: stale,
        policy,
        baseline: base.as_deref(),
        conditions: measured.map(wire::conditions),
    };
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
    let mut earlier = earlier;
    earlier.push(&record);
    let t1 = Instant::now();
    cx.counters.metrics.identification_seconds.observe((t1 - t0).as_secs_f64());
    let assessment = eha_prognostics::assess(&earlier, &cx.prognosis);
    cx.counters.metrics.rul_seconds.observe(t1.elapsed().as_secs_f64());
    let report = report::complete(
        &deps.estimator,
        report::Check {
            unit,
            check,
            cycle,
            life,
            time: now_rfc3339(),
            conditions: measured.map(|c| (c, step.outside_envelope.clone())),
        },
        &p,
        (&step.id, &record, step.baseline_refused),
        &assessment,
    );
    for b in report.level_breaks.iter().filter(|b| b.check == check) {
        tracing::info!(unit, check, fault = %b.fault, jump = b.jump, "change of level: the fault's trend restarts here");
    }
    lock(state).last.insert(unit.to_owned(), (report.health_index, report.alert));
    report
}

pub(super) fn incomplete(state: &Shared, unit: &str, check: u64, cycle: u64, reason: String) -> HealthReport {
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
        conditions: None,
        life,
        freshness: Freshness::default(),
    }
}
