//! The monitor node: the monitoring model (the nominal actuator) runs each check at the conditions the plant
//! measured (`<prefix>/<unit>/check/conditions`) and answers with the expected responses on
//! `<prefix>/<unit>/telemetry/monitor`, stamped with those conditions.

use crate::config::FleetConfig;
use crate::plant::CHECK_QUEUE;
use crate::slots::{self, Slots};
use crate::{lock, telemetry, wire, zerr, Counters};
use eha_estimation::preflight::{self, PreflightTraces};
use eha_model::{Operating, Params, Preflight};
use eha_proto::{keys, CheckConditions};
use std::future::Future;
use std::sync::{Arc, Mutex};

/// The conditions message of a sample on `<prefix>/<unit>/check/conditions`, or None once it is refused and
/// counted: it must decode, name the unit of its key, and be conditions the model runs at.
fn conditions_message(prefix: &str, counters: &Counters, sample: &zenoh::sample::Sample) -> Option<CheckConditions> {
    let m: CheckConditions = slots::unit_message(prefix, counters, sample, "check conditions")?;
    let key = sample.key_expr().as_str();
    if let Err(e) = wire::conditions(m.conditions).validate() {
        counters.refuse("bad_conditions", format_args!("check conditions on `{key}`: `conditions.{e}"));
        return None;
    }
    Some(m)
}

/// Runs the monitor node until `shutdown` completes.
///
/// A check is answered only for a unit of the fleet file (any valid unit with `discover`, up to `max_units` at a
/// time) named by its key; one that comes while the unit's answer streams waits for it (see [`crate::slots`]).
pub async fn run(
    session: zenoh::Session,
    cfg: FleetConfig,
    counters: Arc<Counters>,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let prefix = cfg.prefix.clone();
    let operating = Arc::new(Operating::default());
    // The responses at the reference conditions, computed once: the common case, and a check that the monitoring
    // model runs before the node says it is ready.
    let reference = operating.reference();
    let at_reference = Arc::new(
        tokio::task::spawn_blocking(|| preflight::run_monitor(&Params::nominal(), &Preflight::default())).await??,
    );
    let status_q = session.declare_queryable(keys::status(&prefix, "monitor")).await.map_err(zerr)?;
    let (_sub, mut checks) =
        crate::bounded_subscriber(&session, keys::check_conditions_all(&prefix), CHECK_QUEUE, counters.clone()).await?;
    let slots = Arc::new(Mutex::new(Slots::<CheckConditions>::new(cfg.max_units)));
    // The token last: a node that is alive is ready (the model computed, the conditions subscribed).
    let _token = session.liveliness().declare_token(keys::node_token(&prefix, "monitor")).await.map_err(zerr)?;
    tokio::pin!(shutdown);
    tracing::info!(%prefix, "monitor node running");
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            q = status_q.recv_async() => {
                let Ok(query) = q else { break };
                let units = lock(&slots).running();
                crate::reply_status(&query, &prefix, &counters.status("monitor", units)).await;
            }
            s = checks.recv() => {
                let Some(sample) = s else { break };
                let Some(m) = conditions_message(&prefix, &counters, &sample) else { continue };
                if !cfg.discover && !cfg.lists(&m.unit) {
                    counters.refuse("unknown_unit", format_args!("check conditions for unit `{}` not in the fleet", m.unit));
                    continue;
                }
                counters.ok();
                let Some(m) = slots::admit(&slots, &counters, m) else { continue };
                let (session, prefix, at_reference, operating) =
                    (session.clone(), prefix.clone(), at_reference.clone(), operating.clone());
                let batch = cfg.batch_samples;
                tokio::spawn(slots::run_in_turn(slots.clone(), m, move |m| {
                    let (session, prefix, at_reference, operating) =
                        (session.clone(), prefix.clone(), at_reference.clone(), operating.clone());
                    async move {
                        if let Err(e) = answer(&session, &prefix, &m, &operating, reference, &at_reference, batch).await {
                            tracing::warn!(unit = %m.unit, check = m.check, error = %format!("{e:#}"), "monitor answer not streamed");
                        }
                    }
                }));
            }
        }
    }
    Ok(())
}

/// Runs the monitoring model at the check's conditions (on a blocking thread) and streams its responses.
async fn answer(
    session: &zenoh::Session,
    prefix: &str,
    m: &CheckConditions,
    operating: &Arc<Operating>,
    reference: eha_model::Conditions,
    at_reference: &Arc<PreflightTraces>,
    batch: usize,
) -> anyhow::Result<()> {
    let at = wire::conditions(m.conditions);
    let expected = if at == reference {
        at_reference.clone()
    } else {
        let operating = operating.clone();
        Arc::new(
            tokio::task::spawn_blocking(move || -> anyhow::Result<PreflightTraces> {
                Ok(preflight::run_monitor(&operating.params_at(&Params::nominal(), &at)?, &Preflight::default())?)
            })
            .await??,
        )
    };
    let publisher = session
        .declare_publisher(keys::telemetry(prefix, &m.unit, keys::Source::Monitor))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .map_err(zerr)?;
    for b in telemetry::to_batches(&m.unit, m.check, (0, m.conditions), &expected, batch) {
        publisher.put(eha_proto::encode(&b)).await.map_err(zerr)?;
    }
    Ok(())
}
