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
//! and key expressions in `eha-proto`. Each node refuses what a peer sends that does not fit its configuration and the
//! preflight definition, counts it by reason ([`Counters`], in its status reply on `<prefix>/status/<node>`) and
//! keeps running with its state unchanged; every queue it holds is bounded.

pub mod alerts;
pub mod artifacts;
pub mod config;
pub mod metrics;
pub mod monitor;
pub mod plant;
pub mod plant_state;
pub mod prognostics;
pub mod recorder;
pub mod recordings;
pub mod replay;
pub mod report;
pub mod slots;
pub mod store;
pub mod telemetry;
pub mod weather;
pub mod wire;

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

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
    set(&mut c, "transport/link/rx/max_message_size", MAX_MESSAGE_BYTES.to_string())?;
    Ok(c)
}

/// What the command line sets over a zenoh configuration file.
#[derive(Debug, Clone, Default)]
pub struct ZenohOverrides {
    /// `peer`, `client` or `router`.
    pub mode: Option<String>,
    /// Endpoints to listen on (replace the file's when given).
    pub listen: Vec<String>,
    /// Endpoints to connect to (replace the file's when given).
    pub connect: Vec<String>,
    /// Turns multicast scouting off.
    pub no_multicast_scouting: bool,
}

/// A zenoh configuration from a zenoh configuration file (JSON5, zenoh's own format) or, without one, today's
/// defaults (peer mode, multicast scouting on), with the command line's overrides on top. The nodes' largest
/// message ([`MAX_MESSAGE_BYTES`]) is set unless the file sets its own.
pub fn zenoh_config_with(file: Option<&std::path::Path>, o: &ZenohOverrides) -> anyhow::Result<zenoh::Config> {
    let mut c = match file {
        Some(p) => {
            let c =
                zenoh::Config::from_file(p).map_err(|e| anyhow::anyhow!("zenoh configuration {}: {e}", p.display()))?;
            let text = std::fs::read_to_string(p).unwrap_or_default();
            if !text.contains("max_message_size") {
                let mut c = c;
                set_json5(&mut c, "transport/link/rx/max_message_size", MAX_MESSAGE_BYTES.to_string())?;
                c
            } else {
                c
            }
        }
        None => zenoh_config(&[], &[], true)?,
    };
    if let Some(m) = &o.mode {
        anyhow::ensure!(["peer", "client", "router"].contains(&m.as_str()), "--mode {m}: peer, client or router");
        set_json5(&mut c, "mode", serde_json::to_string(m)?)?;
    }
    if !o.listen.is_empty() {
        set_json5(&mut c, "listen/endpoints", serde_json::to_string(&o.listen)?)?;
    }
    if !o.connect.is_empty() {
        set_json5(&mut c, "connect/endpoints", serde_json::to_string(&o.connect)?)?;
    }
    if o.no_multicast_scouting {
        set_json5(&mut c, "scouting/multicast/enabled", "false".into())?;
    }
    Ok(c)
}

fn set_json5(c: &mut zenoh::Config, key: &str, value: String) -> anyhow::Result<()> {
    c.insert_json5(key, &value).map_err(|e| anyhow::anyhow!("zenoh config `{key}`: {e}"))
}

/// Whether a query's key expression is a wildcard selector (`*`, `**`, `$*`): it names every unit it matches.
pub(crate) fn is_wildcard(key: &str) -> bool {
    key.contains('*')
}

/// The units, of `units`, whose key (`key_of(unit)`) the query's key expression matches, in order: a wildcard
/// selector (`eha/*/fault`, `eha/**`) gets one reply per unit it names, each on the unit's own key.
pub(crate) fn matching_units<'a>(
    query: &zenoh::key_expr::KeyExpr<'_>,
    units: impl IntoIterator<Item = &'a String>,
    key_of: impl Fn(&str) -> String,
) -> Vec<String> {
    units
        .into_iter()
        .filter(|u| zenoh::key_expr::KeyExpr::try_from(key_of(u)).is_ok_and(|k| query.intersects(&k)))
        .cloned()
        .collect()
}

/// Opens a zenoh session.
pub async fn open(config: zenoh::Config) -> anyhow::Result<zenoh::Session> {
    zenoh::open(config).await.map_err(|e| anyhow::anyhow!("opening the zenoh session: {e}"))
}

/// Opens `path` (created if needed, never truncated: a holder may have written who it is) and takes its exclusive
/// advisory lock without waiting; `Ok(None)` when another holder has it. The lock lasts while the returned file is
/// open, and the kernel releases it when the process dies: one writer per data directory, no stale lock after a
/// `kill -9`.
pub(crate) fn try_lock_file(path: &std::path::Path) -> std::io::Result<Option<std::fs::File>> {
    let file = std::fs::File::options().read(true).write(true).create(true).truncate(false).open(path)?;
    match file.try_lock() {
        Ok(()) => Ok(Some(file)),
        Err(std::fs::TryLockError::WouldBlock) => Ok(None),
        Err(std::fs::TryLockError::Error(e)) => Err(e),
    }
}

/// Locks a mutex whether or not a thread panicked while holding it: the nodes' shared state is updated by whole
/// assignments, so a panic elsewhere (caught and reported) leaves it consistent, and the node keeps running.
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Seconds between two log lines of the same rejection reason; the lines in between are counted, not logged.
const REJECTION_LOG_INTERVAL: Duration = Duration::from_secs(10);

#[derive(Debug, Default)]
struct Reason {
    count: u64,
    last_log: Option<Instant>,
    unlogged: u64,
}

/// Counters a node exposes (in its status reply, and to tests): messages handled, payloads refused by reason.
#[derive(Debug, Default)]
pub struct Counters {
    /// Payloads rejected as malformed or invalid.
    pub rejected: AtomicU64,
    /// Messages handled successfully.
    pub handled: AtomicU64,
    by_reason: Mutex<BTreeMap<&'static str, Reason>>,
    /// The node's Prometheus metrics (`--metrics ADDR`).
    pub metrics: metrics::NodeMetrics,
}

impl Counters {
    /// Counts a refusal under `reason` and logs it, at most once per reason every few seconds (a flood of bad
    /// payloads cannot flood the log: the next line says how many went unlogged).
    pub fn refuse(&self, reason: &'static str, detail: impl std::fmt::Display) {
        self.rejected.fetch_add(1, Ordering::Relaxed);
        let mut map = lock(&self.by_reason);
        let r = map.entry(reason).or_default();
        r.count += 1;
        let now = Instant::now();
        if r.last_log.is_none_or(|t| now.duration_since(t) >= REJECTION_LOG_INTERVAL) {
            let unlogged = std::mem::take(&mut r.unlogged);
            r.last_log = Some(now);
            drop(map);
            tracing::warn!(reason, unlogged, "refused: {detail}");
        } else {
            r.unlogged += 1;
        }
    }

    /// Counts a success.
    pub fn ok(&self) {
        self.handled.fetch_add(1, Ordering::Relaxed);
    }

    /// Rejections so far.
    pub fn rejected(&self) -> u64 {
        self.rejected.load(Ordering::Relaxed)
    }

    /// Rejections so far under `reason`.
    pub fn rejected_for(&self, reason: &str) -> u64 {
        lock(&self.by_reason).get(reason).map_or(0, |r| r.count)
    }

    /// Rejections so far, by reason.
    pub fn by_reason(&self) -> BTreeMap<String, u64> {
        lock(&self.by_reason).iter().map(|(k, r)| ((*k).to_owned(), r.count)).collect()
    }

    /// The node's status reply (without the store's part).
    pub fn status(&self, node: &str, units: Vec<String>) -> eha_proto::NodeStatus {
        eha_proto::NodeStatus {
            node: node.to_owned(),
            handled: self.handled.load(Ordering::Relaxed),
            rejected: self.by_reason(),
            units,
            store: None,
        }
    }
}

/// Bytes of payload a [`bounded_subscriber`] queue holds at most, whatever its count: a flood of large payloads
/// is dropped (and counted) rather than held.
pub const QUEUE_BYTES: usize = 256 << 20;

/// The largest message a node accepts from zenoh (`transport/link/rx/max_message_size`), bytes: a telemetry batch
/// of the largest `batch_samples` or a full history page fits many times; zenoh drops anything larger.
pub const MAX_MESSAGE_BYTES: usize = 16 << 20;

/// The receiving end of a [`bounded_subscriber`].
pub(crate) struct Queue {
    rx: tokio::sync::mpsc::Receiver<zenoh::sample::Sample>,
    bytes: Arc<AtomicUsize>,
}

impl Queue {
    /// The next sample, or None once the subscriber is gone.
    pub(crate) async fn recv(&mut self) -> Option<zenoh::sample::Sample> {
        let s = self.rx.recv().await?;
        self.bytes.fetch_sub(s.payload().len(), Ordering::Relaxed);
        Some(s)
    }

    /// Samples waiting.
    pub(crate) fn len(&self) -> usize {
        self.rx.len()
    }
}

/// A subscriber whose samples go to a bounded queue without ever blocking zenoh's reception: when the queue holds
/// `capacity` samples or [`QUEUE_BYTES`] of payload, a sample is dropped and counted under `queue_full`. Returns
/// the subscriber (undeclared when dropped) and the queue's receiving end.
pub(crate) async fn bounded_subscriber(
    session: &zenoh::Session,
    key: String,
    capacity: usize,
    counters: Arc<Counters>,
) -> anyhow::Result<(zenoh::pubsub::Subscriber<()>, Queue)> {
    let (tx, rx) = tokio::sync::mpsc::channel(capacity.max(1));
    let bytes = Arc::new(AtomicUsize::new(0));
    let held = bytes.clone();
    let what = key.clone();
    let sub = session
        .declare_subscriber(key)
        .callback(move |s| {
            let len = s.payload().len();
            if held.fetch_add(len, Ordering::Relaxed) + len > QUEUE_BYTES {
                held.fetch_sub(len, Ordering::Relaxed);
                counters
                    .refuse("queue_full", format_args!("`{what}`: queue holds {QUEUE_BYTES} bytes, sample dropped"));
            } else if let Err(e) = tx.try_send(s) {
                let s = match e {
                    tokio::sync::mpsc::error::TrySendError::Full(s)
                    | tokio::sync::mpsc::error::TrySendError::Closed(s) => s,
                };
                held.fetch_sub(s.payload().len(), Ordering::Relaxed);
                counters.refuse("queue_full", format_args!("`{what}`: queue full, sample dropped"));
            }
        })
        .await
        .map_err(zerr)?;
    Ok((sub, Queue { rx, bytes }))
}

/// Replies to a node's status query with `status` as JSON, on the node's own key (`<prefix>/status/<node>`): the
/// replies of several nodes to a wildcard selector (`<prefix>/status/*`) have distinct keys, so none is
/// consolidated away.
pub(crate) async fn reply_status(query: &zenoh::query::Query, prefix: &str, status: &eha_proto::NodeStatus) {
    let _ = query
        .reply(eha_proto::keys::status(prefix, &status.node), eha_proto::to_json(status))
        .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
        .await;
}

fn zerr(e: zenoh::Error) -> anyhow::Error {
    anyhow::anyhow!("zenoh: {e}")
}
