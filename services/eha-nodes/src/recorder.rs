//! `eha record`: a client that writes every complete check it sees on the bus as one recording
//! ([`crate::recordings`], `docs/recording.md`).
//!
//! It subscribes to the plant's and the monitor's telemetry of the units its selector names and assembles each
//! check as the prognostics node does ([`crate::telemetry::Side`], the shape from the preflight definition, never
//! from a payload). A check whose two streams are complete is written (off the event loop); one still incomplete
//! `timeout` after its first batch is dropped and said so, as is the oldest when `max_open` checks are open at once.
//! Its subscribers are bounded queues that drop rather than block zenoh, so a slow disk never slows the nodes.

use crate::telemetry::{Shape, Side};
use crate::{bounded_subscriber, recordings, Counters};
use eha_estimation::preflight::run_monitor;
use eha_model::sequence::PREFLIGHT_TOML;
use eha_model::{Params, Preflight};
use eha_proto::{keys, TelemetryBatchView};
use eha_recording::Recording;
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::future::Future;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

/// Batches each of the recorder's two subscriptions holds before it drops (and counts) one.
pub const QUEUE: usize = 4096;

/// Checks remembered as written, so that a late or repeated batch of one does not open it again.
const DONE_REMEMBERED: usize = 4096;

/// What `eha record` records and where.
#[derive(Debug, Clone)]
pub struct RecorderConfig {
    /// Key prefix of the nodes.
    pub prefix: String,
    /// The units recorded: a unit id, or a key-expression chunk such as `*` or `u*`.
    pub units: String,
    /// Root folder: each recording goes to `<out>/<unit>/<cycle>-<check>/`.
    pub out: PathBuf,
    /// A check still incomplete this long after its first batch is dropped.
    pub timeout: Duration,
    /// Checks assembled at once, at most; the oldest is dropped to open one more.
    pub max_open: usize,
    /// The manifests' `source`.
    pub source: String,
}

impl RecorderConfig {
    /// Checks every field, naming the one that is wrong.
    pub fn validate(&self) -> anyhow::Result<()> {
        keys::validate_id("prefix", &self.prefix)?;
        let sel = &self.units;
        let key = keys::telemetry(&self.prefix, sel, keys::Source::Plant);
        anyhow::ensure!(
            !sel.is_empty() && !sel.contains('/') && zenoh::key_expr::KeyExpr::try_from(key.as_str()).is_ok(),
            "--unit `{sel}` is neither a unit id nor a key-expression chunk such as `*` or `u*`"
        );
        anyhow::ensure!(self.timeout > Duration::ZERO, "--timeout must be > 0 s");
        anyhow::ensure!(self.max_open > 0, "--max-open must be >= 1");
        Ok(())
    }
}

/// What the recorder did.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// Subscribed to both streams of the units on `selector` (the plant's key expression): checks from now on are
    /// recorded.
    Subscribed {
        /// The plant stream's key expression.
        selector: String,
    },
    /// Written whole into `path`.
    Recorded {
        /// Unit id.
        unit: String,
        /// Check id.
        check: u64,
        /// The unit's flight cycle at the check.
        cycle: u64,
        /// The recording's folder.
        path: PathBuf,
    },
    /// Not written, and why.
    Dropped {
        /// Unit id.
        unit: String,
        /// Check id.
        check: u64,
        /// Why (incomplete after the timeout, too many open checks, or the write failed).
        why: String,
    },
}

struct Open {
    plant: Side,
    monitor: Side,
    first: Instant,
}

/// Runs the recorder until `shutdown` completes, calling `on_event` for every check written or dropped. `counters`
/// counts the batches refused (malformed, another unit's key, not of the definition's shape) and dropped.
pub async fn run(
    session: zenoh::Session,
    cfg: RecorderConfig,
    counters: Arc<Counters>,
    mut on_event: impl FnMut(Event),
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    cfg.validate()?;
    let def = Arc::new(Preflight::default());
    let shape = Shape::of(&run_monitor(&Params::nominal(), &def)?);
    let sub = |source| {
        bounded_subscriber(&session, keys::telemetry(&cfg.prefix, &cfg.units, source), QUEUE, counters.clone())
    };
    let (_plant_sub, mut plant) = sub(keys::Source::Plant).await?;
    let (_monitor_sub, mut monitor) = sub(keys::Source::Monitor).await?;
    let mut open: BTreeMap<(String, u64), Open> = BTreeMap::new();
    let mut done: VecDeque<(String, u64)> = VecDeque::new();
    let mut done_set: BTreeSet<(String, u64)> = BTreeSet::new();
    let (written_tx, mut written) = tokio::sync::mpsc::unbounded_channel::<Event>();
    let mut tick = tokio::time::interval(Duration::from_millis(250));
    tokio::pin!(shutdown);
    on_event(Event::Subscribed { selector: keys::telemetry(&cfg.prefix, &cfg.units, keys::Source::Plant) });
    loop {
        let (sample, from_plant) = tokio::select! {
            _ = &mut shutdown => break,
            s = plant.recv() => (s, true),
            s = monitor.recv() => (s, false),
            Some(e) = written.recv() => { on_event(e); continue }
            _ = tick.tick() => {
                let expired: Vec<_> = open.iter().filter(|(_, o)| o.first.elapsed() > cfg.timeout).map(|(k, _)| k.clone()).collect();
                for k in expired {
                    let o = open.remove(&k).expect("listed");
                    let why = format!("incomplete after {:.1} s: plant {}; monitor {}", cfg.timeout.as_secs_f64(),
                        o.plant.describe(&shape), o.monitor.describe(&shape));
                    on_event(Event::Dropped { unit: k.0, check: k.1, why });
                }
                continue;
            }
        };
        let Some(sample) = sample else { break };
        let payload = sample.payload().to_bytes();
        let key = sample.key_expr().as_str();
        let b: TelemetryBatchView<'_> = match eha_proto::decode(&payload) {
            Ok(b) => b,
            Err(e) => {
                counters.refuse("malformed", format_args!("telemetry on `{key}`: {e}"));
                continue;
            }
        };
        if !keys::unit_of(&cfg.prefix, key).is_ok_and(|u| u == b.unit) {
            counters.refuse("unit_mismatch", format_args!("telemetry on `{key}`: `unit` = `{}`", b.unit));
            continue;
        }
        let k = (b.unit.to_owned(), b.check);
        if done_set.contains(&k) {
            continue;
        }
        if !open.contains_key(&k) && open.len() >= cfg.max_open {
            if let Some(oldest) = open.iter().min_by_key(|(_, o)| o.first).map(|(k, _)| k.clone()) {
                open.remove(&oldest);
                let why = format!("{} checks open at once (--max-open): the oldest is dropped", cfg.max_open);
                on_event(Event::Dropped { unit: oldest.0, check: oldest.1, why });
            }
        }
        let o = open.entry(k.clone()).or_insert_with(|| Open {
            plant: Side::default(),
            monitor: Side::default(),
            first: Instant::now(),
        });
        let side = if from_plant { &mut o.plant } else { &mut o.monitor };
        if let Err(e) = side.insert(&shape, &b) {
            counters.refuse(e.reason, format_args!("telemetry of `{}` check {}: {}", b.unit, b.check, e.detail));
            continue;
        }
        counters.ok();
        if !(o.plant.complete(&shape) && o.monitor.complete(&shape)) {
            continue;
        }
        let o = open.remove(&k).expect("present");
        done.push_back(k.clone());
        done_set.insert(k.clone());
        if done.len() > DONE_REMEMBERED {
            if let Some(old) = done.pop_front() {
                done_set.remove(&old);
            }
        }
        let (cfg, def, shape, tx) = (cfg.clone(), def.clone(), shape.clone(), written_tx.clone());
        tokio::task::spawn_blocking(move || {
            let event = match write(&cfg, &def, &shape, &k, &o) {
                Ok((cycle, path)) => Event::Recorded { unit: k.0, check: k.1, cycle, path },
                Err(e) => Event::Dropped { unit: k.0, check: k.1, why: format!("{e:#}") },
            };
            let _ = tx.send(event);
        });
    }
    Ok(())
}

/// Writes one complete check: its flight cycle and folder.
fn write(
    cfg: &RecorderConfig,
    def: &Preflight,
    shape: &Shape,
    k: &(String, u64),
    o: &Open,
) -> anyhow::Result<(u64, PathBuf)> {
    let (Some(plant), Some(monitor)) = (o.plant.traces(shape, def), o.monitor.traces(shape, def)) else {
        anyhow::bail!("the telemetry does not match the preflight definition");
    };
    let cycle = o.plant.cycle().unwrap_or(0);
    let at = humantime::format_rfc3339_millis(SystemTime::now()).to_string();
    let mut rec = Recording::new(&k.0, k.1, cycle, &cfg.source, Some(at), def, PREFLIGHT_TOML, plant, Some(monitor))?;
    // The conditions the plant measured (the monitor's are the same for a check the node would assess).
    rec.manifest.conditions = o.plant.conditions().map(|c| serde_json::to_value(c).expect("plain numbers"));
    Ok((cycle, recordings::write(&cfg.out, &rec)?))
}

/// Opens a session, waits until it reaches a router or a peer, and records until `shutdown`: for a caller that
/// holds no session (the CLI).
pub async fn record(
    config: zenoh::Config,
    cfg: RecorderConfig,
    on_event: impl FnMut(Event),
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let session = crate::open(config).await?;
    // Subscribed means seen by the bus: wait for a router or a peer (a session alone subscribes to nobody's data).
    let mut said = Instant::now();
    while session.info().routers_zid().await.count() + session.info().peers_zid().await.count() == 0 {
        if said.elapsed() > Duration::from_secs(10) {
            tracing::warn!("no router or peer reached yet: waiting for the bus");
            said = Instant::now();
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    run(session, cfg, Arc::new(Counters::default()), on_event, shutdown).await
}
