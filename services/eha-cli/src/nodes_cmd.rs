//! `eha plant|monitor|prognostics|watch|inject|preflight|demo`: the nodes and the operator tools on zenoh.

use crate::artifacts::{self, ArtifactArgs};
use anyhow::{Context, Result};
use clap::Args;
use eha_estimation::alerts::AlertThresholds;
use eha_nodes::config::FleetConfig;
use eha_nodes::{monitor, plant, prognostics, Counters};
use eha_proto::{keys, HealthReport};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

/// Zenoh connection options, in the style of zenoh's own tools: a configuration file, and the command-line
/// options that override it.
#[derive(Debug, Clone, Args)]
pub struct ZenohArgs {
    /// A zenoh configuration file (JSON5, as zenoh's own tools read it: mode, endpoints, TLS, access control...).
    /// `-l`, `-e`, `--mode` and `--no-multicast-scouting` override it.
    #[arg(short = 'c', long = "zenoh-config", value_name = "FILE", env = "EHA_ZENOH_CONFIG")]
    pub zenoh_config: Option<PathBuf>,
    /// Session mode: `peer`, `client` or `router` (default: the file's, else `peer`).
    #[arg(long, value_name = "MODE", value_parser = ["peer", "client", "router"])]
    pub mode: Option<String>,
    /// Endpoints to listen on, e.g. `tcp/0.0.0.0:7447`.
    #[arg(short = 'l', long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Endpoints to connect to, e.g. `tcp/127.0.0.1:7447`.
    #[arg(short = 'e', long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Disable multicast scouting (use it in containers and CI, with explicit endpoints).
    #[arg(long)]
    pub no_multicast_scouting: bool,
}

impl ZenohArgs {
    pub(crate) fn config(&self) -> Result<zenoh::Config> {
        eha_nodes::zenoh_config_with(
            self.zenoh_config.as_deref(),
            &eha_nodes::ZenohOverrides {
                mode: self.mode.clone(),
                listen: self.listen.clone(),
                connect: self.connect.clone(),
                no_multicast_scouting: self.no_multicast_scouting,
            },
        )
    }
}

/// Arguments shared by the node commands.
#[derive(Debug, Args)]
pub struct NodeArgs {
    /// Fleet configuration (format of configs/nodes/fleet.toml) instead of the built-in one.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Serve Prometheus metrics (OpenMetrics text) on `http://ADDR/metrics`, e.g. `127.0.0.1:9464` (off by
    /// default). The list: docs/metrics.md.
    #[arg(long, value_name = "ADDR")]
    metrics: Option<std::net::SocketAddr>,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// The node's counters, and with `--metrics` its metrics endpoint served on the runtime until the node stops.
async fn counters_served(args: &NodeArgs, session: &zenoh::Session) -> Result<Arc<Counters>> {
    let counters = Arc::new(Counters::default());
    if let Some(addr) = args.metrics {
        // Bound now, so that a bad address stops the start with its error.
        let listener = std::net::TcpListener::bind(addr).with_context(|| format!("--metrics {addr}: cannot listen"))?;
        drop(listener);
        let (c, s) = (counters.clone(), session.clone());
        tokio::spawn(async move {
            if let Err(e) = eha_nodes::metrics::serve(addr, c, s, std::future::pending()).await {
                tracing::error!(error = %e, "metrics endpoint stopped");
            }
        });
    }
    Ok(counters)
}

pub(crate) fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread().enable_all().build().context("starting the async runtime")
}

/// Completes on Ctrl-C (SIGINT) or SIGTERM (`docker stop`, systemd): the nodes then stop cleanly, the store
/// committing what it holds.
pub(crate) async fn ctrl_c() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        if let Ok(mut term) = signal(SignalKind::terminate()) {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
            tracing::info!("stopping");
            return;
        }
    }
    let _ = tokio::signal::ctrl_c().await;
}

/// Arguments of `eha plant`.
#[derive(Debug, Args)]
pub struct PlantArgs {
    #[command(flatten)]
    node: NodeArgs,
    /// Directory of the fleet's saved state (`plant-state.json`: every unit's flight cycles, fault levels and
    /// growth), instead of the configuration's `data_dir`. Without either, a restarted plant starts its fleet new.
    #[arg(long, value_name = "DIR")]
    data_dir: Option<PathBuf>,
}

/// `eha plant`.
pub fn plant(args: PlantArgs) -> Result<()> {
    let cfg = FleetConfig::load(args.node.config.as_deref())?;
    let (fleet, saved) = match args.data_dir.clone().or(cfg.data_dir.clone()) {
        Some(dir) => {
            let (fleet, saved) = plant::open_fleet(&cfg, &dir)?;
            tracing::info!(path = %saved.path().display(), "the fleet's state is saved");
            (fleet, Some(saved))
        }
        None => {
            tracing::warn!("no --data-dir and no data_dir in the configuration: the fleet's state is not saved");
            (plant::fleet(&cfg)?, None)
        }
    };
    runtime()?.block_on(async {
        let session = eha_nodes::open(args.node.zenoh.config()?).await?;
        let counters = counters_served(&args.node, &session).await?;
        plant::run_with(session, cfg, fleet, saved, counters, ctrl_c()).await
    })
}

/// `eha monitor`.
pub fn monitor(args: NodeArgs) -> Result<()> {
    let cfg = FleetConfig::load(args.config.as_deref())?;
    runtime()?.block_on(async {
        let session = eha_nodes::open(args.zenoh.config()?).await?;
        let counters = counters_served(&args, &session).await?;
        monitor::run(session, cfg, counters, ctrl_c()).await
    })
}

/// Arguments of `eha prognostics`.
#[derive(Debug, Args)]
pub struct PrognosticsArgs {
    #[command(flatten)]
    node: NodeArgs,
    /// Directory of the health history (`health.sqlite`), instead of the configuration's `data_dir`.
    #[arg(long, value_name = "DIR")]
    data_dir: Option<PathBuf>,
    #[command(flatten)]
    artifacts: ArtifactArgs,
}

/// `eha prognostics`.
pub fn prognostics(args: PrognosticsArgs) -> Result<()> {
    let cfg = FleetConfig::load(args.node.config.as_deref())?;
    let dir =
        args.data_dir.clone().or(cfg.data_dir.clone()).context("no --data-dir and no data_dir in the configuration")?;
    // The estimator first: a standby has it ready when it takes over.
    let estimator = Arc::new(artifacts::estimator(&args.artifacts)?);
    let store = eha_nodes::store::Store::open_or_wait(&dir, &cfg.store_options())
        .with_context(|| format!("opening the health history in {}", dir.display()))?;
    tracing::info!(path = %store.path().display(), "health history");
    runtime()?.block_on(async {
        let session = eha_nodes::open(args.node.zenoh.config()?).await?;
        let deps = prognostics::Deps { estimator, thresholds: AlertThresholds::default(), store, rul: cfg.rul.clone() };
        let counters = counters_served(&args.node, &session).await?;
        prognostics::run(session, cfg, deps, counters, ctrl_c()).await
    })
}

/// Arguments of `eha ready`.
#[derive(Debug, Args)]
pub struct ReadyArgs {
    /// The node to ask about: `plant`, `monitor`, `prognostics`, `router` (then only the connection to it), or
    /// `dashboard` (then its HTTP address, `--http`: the fleet table answers).
    #[arg(long, value_parser = ["plant", "monitor", "prognostics", "router", "dashboard"])]
    node: String,
    /// The dashboard's HTTP address (`--node dashboard`).
    #[arg(long, required_if_eq("node", "dashboard"))]
    http: Option<std::net::SocketAddr>,
    /// Look at the node's liveliness token only, not its status reply: for a session whose role may not query
    /// (behind access control, as in deploy/docker-compose.secure.yml).
    #[arg(long)]
    token_only: bool,
    /// Seconds to wait for the answers before calling the node not ready.
    #[arg(long, default_value_t = 5.0, value_parser = positive_seconds)]
    timeout_s: f64,
    #[command(flatten)]
    client: ClientArgs,
}

fn positive_seconds(s: &str) -> std::result::Result<f64, String> {
    let v: f64 = s.parse().map_err(|e| format!("`{s}`: {e}"))?;
    if v > 0.0 && v.is_finite() {
        Ok(v)
    } else {
        Err(format!("{v} must be a positive number of seconds"))
    }
}

/// `eha ready`: whether a node is ready (exit 0) or not (exit 2, with why), for container health checks and
/// scripts. A node is ready when its liveliness token is present and it answers its status query; the router when
/// a session connects to it; the dashboard when its fleet table answers over HTTP. For a standby prognostics node (waiting on the store's lock), this is the readiness of
/// the service: the active node's.
pub fn ready(args: ReadyArgs) -> Result<()> {
    let timeout = Duration::from_secs_f64(args.timeout_s);
    if let Some(addr) = args.http.filter(|_| args.node == "dashboard") {
        eha_dashboard::probe::probe(addr, timeout)?;
        println!("dashboard ready");
        return Ok(());
    }
    runtime()?.block_on(async {
        let session = tokio::time::timeout(timeout, eha_nodes::open(args.client.zenoh.config()?))
            .await
            .context("no zenoh session within the timeout")??;
        if args.node == "router" {
            let routers = session.info().routers_zid().await.count();
            anyhow::ensure!(routers > 0, "connected, but to no router");
            println!("router ready");
            return Ok(());
        }
        eha_dashboard::query::node_ready(&session, &args.client.prefix, &args.node, args.token_only, timeout).await?;
        println!("{} {}", args.node, if args.token_only { "alive" } else { "ready" });
        Ok(())
    })
}

/// Arguments of the operator tools.
#[derive(Debug, Args)]
pub struct ClientArgs {
    /// Key prefix.
    #[arg(long, default_value = keys::DEFAULT_PREFIX)]
    pub prefix: String,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// `eha watch`: subscribe to every unit's health and pretty-print it.
#[derive(Debug, Args)]
pub struct WatchArgs {
    #[command(flatten)]
    client: ClientArgs,
    /// Stop after this many reports (default: until interrupted).
    #[arg(long)]
    count: Option<u64>,
    /// Print the raw JSON instead of a line per report.
    #[arg(long)]
    json: bool,
}

/// `eha watch`.
pub fn watch(args: WatchArgs) -> Result<()> {
    runtime()?.block_on(async {
        let session = eha_nodes::open(args.client.zenoh.config()?).await?;
        let sub = session
            .declare_subscriber(keys::health_all(&args.client.prefix))
            .await
            .map_err(|e| anyhow::anyhow!("subscribing: {e}"))?;
        let mut n = 0;
        while let Ok(sample) = sub.recv_async().await {
            let bytes = sample.payload().to_bytes();
            match eha_proto::from_json::<HealthReport>(&bytes) {
                Ok(_) if args.json => println!("{}", String::from_utf8_lossy(&bytes)),
                Ok(r) => println!("{}", eha_dashboard::view::health_line(&r)),
                Err(e) => eprintln!("ignoring a malformed report on {}: {e}", sample.key_expr()),
            }
            n += 1;
            if args.count.is_some_and(|c| n >= c) {
                break;
            }
        }
        Ok(())
    })
}

/// `eha inject --unit U --fault NAME=LEVEL... [--growth NAME=RATE...]`.
#[derive(Debug, Args)]
pub struct InjectArgs {
    /// Unit id.
    #[arg(long)]
    unit: String,
    /// A fault level to set, `NAME=LEVEL`; repeatable.
    #[arg(long = "fault", value_name = "NAME=LEVEL")]
    faults: Vec<String>,
    /// A growth rate to set, `NAME=RATE` (severity per flight cycle); repeatable.
    #[arg(long = "growth", value_name = "NAME=RATE")]
    growth: Vec<String>,
    /// The operating conditions of the unit's checks from now on, JSON (`{"oil_temperature_c": -30}`, with
    /// `supply_ratio`, `daily_amplitude_k`, `spread_k`, ...: proto/PROTOCOL.md).
    #[arg(long, value_name = "JSON")]
    conditions: Option<String>,
    #[command(flatten)]
    client: ClientArgs,
}

fn assignments(what: &str, items: &[String]) -> Result<std::collections::BTreeMap<String, f64>> {
    let mut m = std::collections::BTreeMap::new();
    for a in items {
        let (n, v) = a.split_once('=').with_context(|| format!("--{what} `{a}` is not NAME=VALUE"))?;
        let v: f64 = v.trim().parse().with_context(|| format!("--{what} `{a}`: `{v}` is not a number"))?;
        m.insert(n.trim().to_owned(), v);
    }
    Ok(m)
}

/// One query, retried while nothing answers: right after a session opens, the routes to the remote queryables are
/// still being learnt and a query can find no one. Gives up after 20 s.
pub(crate) async fn query_json(session: &zenoh::Session, key: &str, payload: Option<Vec<u8>>) -> Result<String> {
    Ok(eha_dashboard::query::reply_within(session, key, payload, Duration::from_secs(20)).await?.0)
}

/// `eha inject`.
pub fn inject(args: InjectArgs) -> Result<()> {
    keys::validate_id("--unit", &args.unit)?;
    let conditions = args.conditions.as_deref().map(|j| eha_proto::from_json(j.as_bytes())).transpose();
    let cmd = eha_proto::FaultCommand {
        set: assignments("fault", &args.faults)?,
        growth: assignments("growth", &args.growth)?,
        conditions: conditions.context("--conditions")?,
    };
    cmd.validate().context("invalid fault command")?;
    runtime()?.block_on(async {
        let session = eha_nodes::open(args.client.zenoh.config()?).await?;
        let key = keys::fault(&args.client.prefix, &args.unit);
        let command = !cmd.set.is_empty() || !cmd.growth.is_empty() || cmd.conditions.is_some();
        let payload = command.then(|| eha_proto::to_json(&cmd));
        println!("{}", query_json(&session, &key, payload).await?);
        Ok(())
    })
}

/// `eha maintenance --unit U [--action repair|replace] [--note TEXT]`.
#[derive(Debug, Args)]
pub struct MaintenanceArgs {
    /// Unit id.
    #[arg(long)]
    unit: String,
    /// What was done: `repair` (faults cleared, same unit: a new life on the same baseline) or `replace` (the unit
    /// or its servovalve replaced: a new life and a new baseline). Without it, the unit's records are printed.
    #[arg(long, value_parser = ["repair", "replace"])]
    action: Option<String>,
    /// Free text for the record (work order, part numbers).
    #[arg(long, requires = "action")]
    note: Option<String>,
    #[command(flatten)]
    client: ClientArgs,
}

/// `eha maintenance`: records a maintenance on the prognostics node (the unit's trend starts afresh), or lists them.
pub fn maintenance(args: MaintenanceArgs) -> Result<()> {
    keys::validate_id("--unit", &args.unit)?;
    let payload = match args.action {
        Some(a) => {
            let cmd = eha_proto::MaintenanceCommand { action: a, note: args.note };
            cmd.validate().context("invalid maintenance command")?;
            Some(eha_proto::to_json(&cmd))
        }
        None => None,
    };
    runtime()?.block_on(async {
        let session = eha_nodes::open(args.client.zenoh.config()?).await?;
        println!("{}", query_json(&session, &keys::maintenance(&args.client.prefix, &args.unit), payload).await?);
        Ok(())
    })
}

/// `eha preflight --unit U`.
#[derive(Debug, Args)]
pub struct PreflightArgs {
    /// Unit id.
    #[arg(long)]
    unit: String,
    #[command(flatten)]
    client: ClientArgs,
}

/// `eha preflight`.
pub fn preflight(args: PreflightArgs) -> Result<()> {
    keys::validate_id("--unit", &args.unit)?;
    runtime()?.block_on(async {
        let session = eha_nodes::open(args.client.zenoh.config()?).await?;
        println!("{}", query_json(&session, &keys::preflight(&args.client.prefix, &args.unit), None).await?);
        Ok(())
    })
}

/// Arguments of `eha router`.
#[derive(Debug, Args)]
pub struct RouterArgs {
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// `eha router`: a session in router mode (zenoh's own routing; with a configuration file, its TLS and access
/// control) until interrupted. The nodes and the operator tools connect to it as clients, so any of them can restart
/// without cutting the others off.
pub fn router(args: RouterArgs) -> Result<()> {
    let mut zenoh = args.zenoh.clone();
    if zenoh.mode.is_none() && zenoh.zenoh_config.is_none() {
        zenoh.mode = Some("router".into());
    }
    let config = zenoh.config()?;
    let mode = config.get_json("mode").unwrap_or_default();
    let listen = config.get_json("listen/endpoints").unwrap_or_default();
    anyhow::ensure!(mode.contains("router"), "eha router: the zenoh configuration's mode is {mode}, not \"router\"");
    runtime()?.block_on(async {
        let session = eha_nodes::open(config).await?;
        tracing::info!(zid = %session.zid(), %listen, "router running");
        eprintln!("router {} listening on {listen}", session.zid());
        ctrl_c().await;
        session.close().await.map_err(|e| anyhow::anyhow!("closing the router session: {e}"))
    })
}

/// Arguments of `eha status`.
#[derive(Debug, Args)]
pub struct StatusArgs {
    #[command(flatten)]
    client: ClientArgs,
    /// Print the JSON replies instead of a summary per node.
    #[arg(long)]
    json: bool,
}

/// `eha status`: the fleet's status (`<prefix>/status`: nodes and units alive, stale or lost), then every node's
/// own status (`<prefix>/status/*`, one reply per node).
pub fn status(args: StatusArgs) -> Result<()> {
    runtime()?.block_on(async {
        let session = eha_nodes::open(args.client.zenoh.config()?).await?;
        let fleet_key = keys::fleet_status(&args.client.prefix);
        match eha_dashboard::query::reply_within(&session, &fleet_key, None, Duration::from_secs(5)).await {
            Ok((body, _)) => {
                let bytes = body.as_bytes();
                if args.json {
                    println!("{body}");
                } else {
                    let f: eha_proto::FleetStatus = eha_proto::from_json(bytes).context("the fleet status")?;
                    let nodes: Vec<String> = f.nodes.iter().map(|(n, l)| format!("{n} {l:?}").to_lowercase()).collect();
                    println!("fleet at {}: {}", f.time, nodes.join(", "));
                    for (u, s) in &f.units {
                        let since = s.freshness.since.as_deref().map(|t| format!(" since {t}")).unwrap_or_default();
                        let missing = match s.freshness.missing.is_empty() {
                            true => String::new(),
                            false => format!(", missing {}", s.freshness.missing.join(" ")),
                        };
                        println!(
                            "{u:<12} {:<11} last check {:>6}, {} missed{since}{missing}",
                            s.freshness.status.as_str(),
                            s.last_check,
                            s.missed_checks
                        );
                    }
                }
            }
            Err(e) => eprintln!("{e:#} (no prognostics node reachable?)"),
        }
        let key = keys::status(&args.client.prefix, "*");
        let replies =
            session.get(&key).timeout(Duration::from_secs(5)).await.map_err(|e| anyhow::anyhow!("query {key}: {e}"))?;
        let mut n = 0;
        while let Ok(reply) = replies.recv_async().await {
            let Ok(sample) = reply.result() else { continue };
            let bytes = sample.payload().to_bytes();
            n += 1;
            if args.json {
                println!("{}", String::from_utf8_lossy(&bytes));
                continue;
            }
            let s: eha_proto::NodeStatus = eha_proto::from_json(&bytes).context("a status reply")?;
            let refused: Vec<String> = s.rejected.iter().map(|(k, v)| format!("{k} {v}")).collect();
            println!(
                "{:<12} handled {:>8}  units {:>4}  refused: {}",
                s.node,
                s.handled,
                s.units.len(),
                if refused.is_empty() { "none".to_owned() } else { refused.join(", ") }
            );
            if let Some(st) = &s.store {
                let state = if st.writable {
                    "writable".to_owned()
                } else {
                    format!("NOT WRITABLE ({})", st.last_error.as_deref().unwrap_or("?"))
                };
                println!(
                    "{:<12} store {state}, {} failed writes, damaged units: {:?}",
                    "",
                    st.failed_writes,
                    st.damaged.keys().collect::<Vec<_>>()
                );
            }
        }
        anyhow::ensure!(n > 0, "{key}: no node answered (are the nodes running and reachable?)");
        Ok(())
    })
}
