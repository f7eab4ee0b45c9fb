//! The monitor node: the monitoring model (the nominal actuator) answers every check request with the expected
//! responses on `<prefix>/<unit>/telemetry/monitor`.

use crate::config::FleetConfig;
use crate::plant::{check_request, CHECK_QUEUE};
use crate::slots::{self, Slots};
use crate::{lock, telemetry, zerr, Counters};
use eha_estimation::preflight;
use eha_model::{Params, Preflight};
use eha_proto::keys;
use std::future::Future;
use std::sync::{Arc, Mutex};

/// Runs the monitor node until `shutdown` completes.
///
/// A check request is answered only for a unit of the fleet file (any valid unit with `discover`, up to
/// `max_units` at a time) named by its key; one that comes while the unit's answer streams waits for it (see
/// [`crate::slots`]).
pub async fn run(
    session: zenoh::Session,
    cfg: FleetConfig,
    counters: Arc<Counters>,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let prefix = cfg.prefix.clone();
    // The monitoring model is deterministic and nominal: its responses to the preflight are the same for every
    // check, so they are computed once.
    let expected = Arc::new(
        tokio::task::spawn_blocking(|| preflight::run_monitor(&Params::nominal(), &Preflight::default())).await??,
    );
    let status_q = session.declare_queryable(keys::status(&prefix, "monitor")).await.map_err(zerr)?;
    let (_checks_sub, mut checks) =
        crate::bounded_subscriber(&session, keys::check_request_all(&prefix), CHECK_QUEUE, counters.clone()).await?;
    let slots = Arc::new(Mutex::new(Slots::new(cfg.max_units)));
    // The token last: a node that is alive is ready (the model computed, the requests subscribed).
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
                let Some(req) = check_request(&prefix, &counters, &sample) else { continue };
                if !cfg.discover && !cfg.lists(&req.unit) {
                    counters.refuse("unknown_unit", format_args!("check request for unit `{}` not in the fleet", req.unit));
                    continue;
                }
                counters.ok();
                let Some(req) = slots::admit(&slots, &counters, req) else { continue };
                let (session, prefix, expected) = (session.clone(), prefix.clone(), expected.clone());
                let batch = cfg.batch_samples;
                tokio::spawn(slots::run_in_turn(slots.clone(), req, move |req| {
                    let (session, prefix, expected) = (session.clone(), prefix.clone(), expected.clone());
                    async move {
                        if let Err(e) = stream(&session, &prefix, &req, &expected, batch).await {
                            tracing::warn!(unit = %req.unit, check = req.check, error = %format!("{e:#}"), "monitor answer not streamed");
                        }
                    }
                }));
            }
        }
    }
    Ok(())
}

/// Streams the expected responses of one check.
async fn stream(
    session: &zenoh::Session,
    prefix: &str,
    req: &eha_proto::CheckRequest,
    expected: &preflight::PreflightTraces,
    batch: usize,
) -> anyhow::Result<()> {
    let publisher = session
        .declare_publisher(keys::telemetry(prefix, &req.unit, keys::Source::Monitor))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .map_err(zerr)?;
    for b in telemetry::to_batches(&req.unit, req.check, 0, expected, batch) {
        publisher.put(eha_proto::encode(&b)).await.map_err(zerr)?;
    }
    Ok(())
}
