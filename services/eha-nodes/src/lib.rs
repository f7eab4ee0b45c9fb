//! The three nodes of the product on zenoh, each a library `run(session, config, shutdown)`:
//!
//! - [`plant`]: simulates a fleet of actuators (detailed model with growing faults), runs preflight checks when the
//!   prognostics node asks, publishes LVDT spool and jack telemetry, serves remote fault commands;
//! - [`monitor`]: runs the monitoring model on the same check inputs and publishes the expected telemetry;
//! - [`prognostics`]: triggers a preflight per flight cycle and on demand, assembles both telemetry streams per check,
//!   computes the precursors, identifies the faults, publishes health reports;
//! - [`store`]: the prognostics node's durable health history (every published report, each unit's last started
//!   check and degradation trend) in an embedded SQLite file, WAL mode, group-committed by one writer thread.
//!
//! They are thin adapters: the physics and the estimation live in `eha-model` and `eha-estimation`, the wire formats
//! and key expressions in `eha-proto`. Each node counts the malformed payloads it rejected ([`Counters`]).

pub mod config;
pub mod monitor;
pub mod plant;
pub mod prognostics;
pub mod store;
mod telemetry;

use std::sync::atomic::{AtomicU64, Ordering};

/// A zenoh configuration for a peer: explicit listen/connect endpoints, multicast scouting on or off.
pub fn zenoh_config(listen: &[String], connect: &[String], multicast_scouting: bool) -> anyhow::Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v).map_err(|e| anyhow::anyhow!("zenoh config `{k}`: {e}"))
    };
    set(&mut c, "mode", "\"peer\"".into())?;
    if !listen.is_empty() {
        set(&mut c, "listen/endpoints", serde_json::to_string(listen)?)?;
    }
    if !connect.is_empty() {
        set(&mut c, "connect/endpoints", serde_json::to_string(connect)?)?;
    }
    set(&mut c, "scouting/multicast/enabled", multicast_scouting.to_string())?;
    Ok(c)
}

/// The payload of a queryable's error reply: `{"error": message}` (proto/PROTOCOL.md).
pub(crate) fn error_json(message: impl std::fmt::Display) -> Vec<u8> {
    eha_proto::to_json(&serde_json::json!({ "error": message.to_string() }))
}

/// Opens a zenoh session.
pub async fn open(config: zenoh::Config) -> anyhow::Result<zenoh::Session> {
    zenoh::open(config).await.map_err(|e| anyhow::anyhow!("opening the zenoh session: {e}"))
}

/// Counters a node exposes (for tests and logs).
#[derive(Debug, Default)]
pub struct Counters {
    /// Payloads rejected as malformed or invalid.
    pub rejected: AtomicU64,
    /// Messages handled successfully.
    pub handled: AtomicU64,
}

impl Counters {
    /// Counts a rejection.
    pub fn reject(&self) {
        self.rejected.fetch_add(1, Ordering::Relaxed);
    }
    /// Counts a success.
    pub fn ok(&self) {
        self.handled.fetch_add(1, Ordering::Relaxed);
    }
    /// Rejections so far.
    pub fn rejected(&self) -> u64 {
        self.rejected.load(Ordering::Relaxed)
    }
}

fn zerr(e: zenoh::Error) -> anyhow::Error {
    anyhow::anyhow!("zenoh: {e}")
}
