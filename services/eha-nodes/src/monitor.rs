//! The monitor node: the monitoring model (the nominal actuator) answers every check request with the expected
//! responses on `<prefix>/<unit>/telemetry/monitor`.

use crate::config::FleetConfig;
use crate::{telemetry, zerr, Counters};
use eha_estimation::preflight;
use eha_model::{Params, Preflight};
use eha_proto::{keys, CheckRequest};
use std::future::Future;
use std::sync::Arc;

/// Runs the monitor node until `shutdown` completes.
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
    let checks = session
        .declare_subscriber(keys::check_request_all(&prefix))
        .with(zenoh::handlers::FifoChannel::new(4096))
        .await
        .map_err(zerr)?;
    // The token last: a node that is alive is ready (the model computed, the requests subscribed).
    let _token = session.liveliness().declare_token(keys::node_token(&prefix, "monitor")).await.map_err(zerr)?;
    tokio::pin!(shutdown);
    tracing::info!(%prefix, "monitor node running");
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            s = checks.recv_async() => {
                let Ok(sample) = s else { break };
                let req: CheckRequest = match eha_proto::decode::<CheckRequest>(&sample.payload().to_bytes()) {
                    Ok(r) if keys::validate_id("unit", &r.unit).is_ok() => r,
                    Ok(r) => {
                        counters.reject();
                        tracing::warn!(unit = %r.unit, "rejected check request: invalid unit id");
                        continue;
                    }
                    Err(e) => {
                        counters.reject();
                        tracing::warn!(key = %sample.key_expr(), error = %e, "rejected check request");
                        continue;
                    }
                };
                counters.ok();
                let publisher = session
                    .declare_publisher(keys::telemetry(&prefix, &req.unit, keys::Source::Monitor))
                    .congestion_control(zenoh::qos::CongestionControl::Block)
                    .await
                    .map_err(zerr)?;
                for b in telemetry::to_batches(&req.unit, req.check, 0, &expected, cfg.batch_samples) {
                    publisher.put(eha_proto::encode(&b)).await.map_err(zerr)?;
                }
            }
        }
    }
    Ok(())
}
