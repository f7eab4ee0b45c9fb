//! The nodes' Prometheus metrics, served as OpenMetrics text on `--metrics ADDR` (`GET /metrics`), with
//! `prometheus-client` (the Prometheus project's own Rust client: exposition format, label families, histograms) and
//! `axum` (the tokio ecosystem's HTTP server) instead of a hand-written encoder and server.
//!
//! Every node has one [`NodeMetrics`] (in its [`crate::Counters`]). Names follow Prometheus' conventions (`eha_`
//! prefix, base units: seconds, `_total` for counters, which the encoder appends); every label set is bounded by
//! configuration (the fleet's units, the six faults, the refusal reasons of the code), never by a payload. The list
//! with each metric's meaning is in `docs/metrics.md`.

use crate::Counters;
use eha_proto::{AlertLevel, HealthReport, UnitStatus};
use prometheus_client::encoding::text::encode;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{exponential_buckets, Histogram};
use prometheus_client::registry::Registry;
use std::net::SocketAddr;
use std::sync::atomic::AtomicU64;
use std::sync::Arc;

/// A metric's labels.
pub type Labels = Vec<(String, String)>;

/// A float gauge.
pub type FloatGauge = Gauge<f64, AtomicU64>;

/// The content type of the OpenMetrics text exposition.
pub const CONTENT_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

fn labels(pairs: &[(&str, &str)]) -> Labels {
    pairs.iter().map(|(k, v)| ((*k).to_owned(), (*v).to_owned())).collect()
}

/// One node's metrics: the handles the node updates, and the registry they are encoded from.
pub struct NodeMetrics {
    registry: Registry,
    handled: Counter,
    rejected: Family<Labels, Counter>,
    /// Checks by outcome (`started`, `complete`, `incomplete`, `stale`: a report of a unit whose health is not
    /// current).
    pub checks: Family<Labels, Counter>,
    /// Health reports published.
    pub reports: Counter,
    /// Alert events published, by `change`.
    pub alert_events: Family<Labels, Counter>,
    /// Telemetry batches received (the prognostics node), by `source` (`plant`, `monitor`); refused ones are also
    /// in `rejected`.
    pub batches: Family<Labels, Counter>,
    /// Time of a history-store commit (the report, or a check id), seconds.
    pub store_commit_seconds: Histogram,
    /// Time of a check's identification (precursors to estimates), seconds.
    pub identification_seconds: Histogram,
    /// Time of a unit's remaining-life assessment (trend and alerts), seconds.
    pub rul_seconds: Histogram,
    /// Messages waiting in a bounded queue, by `queue`.
    pub queue_depth: Family<Labels, Gauge>,
    /// zenoh sessions this node's session is connected to, by `kind` (`router`, `peer`).
    pub zenoh_connections: Family<Labels, Gauge>,
    /// Per unit: health index (1 new, 0 at the limit).
    pub unit_health_index: Family<Labels, FloatGauge>,
    /// Per unit: alert level as a number (0 nominal, 1 advisory, 2 caution, 3 warning).
    pub unit_alert_level: Family<Labels, Gauge>,
    /// Per unit: status as a number (0 fresh, 1 stale, 2 unreachable).
    pub unit_status: Family<Labels, Gauge>,
    /// Per unit and fault: the estimate and its 95 % interval, by `bound` (`estimate`, `low`, `high`), severity.
    pub unit_fault_level: Family<Labels, FloatGauge>,
    /// Per unit: remaining life, flight cycles, by `quantile` (`0.5` median, `0.05` lower end); absent without one.
    pub unit_rul_cycles: Family<Labels, FloatGauge>,
    /// Per unit: flight cycles since its last complete check.
    pub unit_cycles_since_complete_check: Family<Labels, Gauge>,
    /// Per unit: flight cycles flown (the plant).
    pub unit_flight_cycles: Family<Labels, Gauge>,
}

impl Default for NodeMetrics {
    fn default() -> Self {
        let seconds = || Histogram::new(exponential_buckets(0.0005, 2.0, 16));
        let m = NodeMetrics {
            registry: Registry::with_prefix("eha"),
            handled: Counter::default(),
            rejected: Family::default(),
            checks: Family::default(),
            reports: Counter::default(),
            alert_events: Family::default(),
            batches: Family::default(),
            store_commit_seconds: seconds(),
            identification_seconds: seconds(),
            rul_seconds: seconds(),
            queue_depth: Family::default(),
            zenoh_connections: Family::default(),
            unit_health_index: Family::default(),
            unit_alert_level: Family::default(),
            unit_status: Family::default(),
            unit_fault_level: Family::default(),
            unit_rul_cycles: Family::default(),
            unit_cycles_since_complete_check: Family::default(),
            unit_flight_cycles: Family::default(),
        };
        let mut r = Registry::with_prefix("eha");
        r.register("messages_handled", "Messages handled successfully", m.handled.clone());
        r.register("rejected", "Payloads and queries refused, by reason", m.rejected.clone());
        r.register("checks", "Preflight checks by outcome", m.checks.clone());
        r.register("reports_published", "Health reports published", m.reports.clone());
        r.register("alert_events", "Alert events published, by change", m.alert_events.clone());
        r.register("telemetry_batches_received", "Telemetry batches received, by source", m.batches.clone());
        r.register("store_commit_seconds", "Time of a history-store commit", m.store_commit_seconds.clone());
        r.register("identification_seconds", "Time of a check's identification", m.identification_seconds.clone());
        r.register("rul_seconds", "Time of a unit's remaining-life assessment", m.rul_seconds.clone());
        r.register("queue_depth", "Messages waiting in a bounded queue", m.queue_depth.clone());
        r.register("zenoh_connections", "zenoh sessions connected to, by kind", m.zenoh_connections.clone());
        r.register("unit_health_index", "Unit health index, 1 new, 0 at the limit", m.unit_health_index.clone());
        r.register(
            "unit_alert_level",
            "Unit alert: 0 nominal, 1 advisory, 2 caution, 3 warning",
            m.unit_alert_level.clone(),
        );
        r.register("unit_status", "Unit status: 0 fresh, 1 stale, 2 unreachable", m.unit_status.clone());
        r.register("unit_fault_level", "Fault estimate and 95 % interval bounds, severity", m.unit_fault_level.clone());
        r.register("unit_rul_cycles", "Remaining useful life, flight cycles", m.unit_rul_cycles.clone());
        r.register(
            "unit_cycles_since_complete_check",
            "Flight cycles since the unit's last complete check",
            m.unit_cycles_since_complete_check.clone(),
        );
        r.register("unit_flight_cycles", "Flight cycles flown", m.unit_flight_cycles.clone());
        NodeMetrics { registry: r, ..m }
    }
}

impl std::fmt::Debug for NodeMetrics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("NodeMetrics")
    }
}

fn alert_number(a: AlertLevel) -> i64 {
    match a {
        AlertLevel::Nominal => 0,
        AlertLevel::Advisory => 1,
        AlertLevel::Caution => 2,
        AlertLevel::Warning => 3,
    }
}

fn status_number(s: UnitStatus) -> i64 {
    match s {
        UnitStatus::Fresh => 0,
        UnitStatus::Stale => 1,
        UnitStatus::Unreachable => 2,
    }
}

impl NodeMetrics {
    /// Counts a check outcome (`started`, `complete`, `incomplete`, `stale`).
    pub fn check(&self, outcome: &str) {
        self.checks.get_or_create(&labels(&[("outcome", outcome)])).inc();
    }

    /// Counts a telemetry batch received from `source` (`plant`, `monitor`).
    pub fn batch(&self, source: &str) {
        self.batches.get_or_create(&labels(&[("source", source)])).inc();
    }

    /// A published report: the unit's gauges, and the counters of reports and check outcomes.
    /// `cycles_since_complete`: flight cycles since the unit's last complete check (0 for a complete one).
    pub fn report(&self, r: &HealthReport, cycles_since_complete: u64) {
        self.reports.inc();
        self.check(if r.complete { "complete" } else { "incomplete" });
        if r.freshness.status != UnitStatus::Fresh {
            self.check("stale");
        }
        let unit = labels(&[("unit", &r.unit)]);
        self.unit_health_index.get_or_create(&unit).set(r.health_index);
        self.unit_alert_level.get_or_create(&unit).set(alert_number(r.alert));
        self.unit_status.get_or_create(&unit).set(status_number(r.freshness.status));
        self.unit_cycles_since_complete_check
            .get_or_create(&unit)
            .set(i64::try_from(cycles_since_complete).unwrap_or(i64::MAX));
        if !r.complete {
            return;
        }
        for (fault, e) in &r.faults {
            let f = fault.as_str();
            for (bound, v) in [("estimate", e.level), ("low", e.low), ("high", e.high)] {
                let l = labels(&[("unit", &r.unit), ("fault", f), ("bound", bound)]);
                self.unit_fault_level.get_or_create(&l).set(v);
            }
        }
        for (q, v) in [("0.5", r.rul.as_ref().map(|l| l.cycles)), ("0.05", r.rul.as_ref().map(|l| l.low))] {
            let l = labels(&[("unit", &r.unit), ("quantile", q)]);
            match v {
                Some(v) => {
                    self.unit_rul_cycles.get_or_create(&l).set(v);
                }
                None => {
                    self.unit_rul_cycles.remove(&l);
                }
            }
        }
    }

    /// Sets a queue's depth.
    pub fn queue(&self, queue: &str, depth: usize) {
        self.queue_depth.get_or_create(&labels(&[("queue", queue)])).set(i64::try_from(depth).unwrap_or(i64::MAX));
    }

    /// Sets the number of zenoh sessions connected to, by kind.
    pub fn zenoh(&self, routers: usize, peers: usize) {
        for (kind, n) in [("router", routers), ("peer", peers)] {
            self.zenoh_connections.get_or_create(&labels(&[("kind", kind)])).set(n as i64);
        }
    }

    /// Sets a unit's flight cycles flown (the plant).
    pub fn flight_cycles(&self, unit: &str, cycles: u64) {
        self.unit_flight_cycles
            .get_or_create(&labels(&[("unit", unit)]))
            .set(i64::try_from(cycles).unwrap_or(i64::MAX));
    }
}

/// The OpenMetrics text of `counters`' metrics, with its refusal and handled counters brought up to date.
pub fn render(counters: &Counters) -> String {
    let m = &counters.metrics;
    let bump = |c: &Counter, to: u64| {
        let now = c.get();
        if to > now {
            c.inc_by(to - now);
        }
    };
    bump(&m.handled, counters.handled.load(std::sync::atomic::Ordering::Relaxed));
    for (reason, n) in counters.by_reason() {
        bump(&m.rejected.get_or_create(&labels(&[("reason", &reason)])), n);
    }
    let mut text = String::new();
    encode(&mut text, &m.registry).expect("writing to a String cannot fail");
    without_empty_families(&text)
}

/// `text` without the metric families that have no sample yet (a unit gauge on a node that has no unit, a refusal
/// reason never met): the exposition allows both, and some parsers refuse a family with no sample.
fn without_empty_families(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut header = String::new();
    for line in text.lines() {
        if line.starts_with("# HELP ") {
            header.clear();
        }
        if line.starts_with("# ") && line != "# EOF" {
            header.push_str(line);
            header.push('\n');
        } else {
            out.push_str(&header);
            header.clear();
            out.push_str(line);
            out.push('\n');
        }
    }
    out
}

/// The number of routers and peers `session` is connected to.
pub async fn zenoh_connections(session: &zenoh::Session) -> (usize, usize) {
    let info = session.info();
    (info.routers_zid().await.count(), info.peers_zid().await.count())
}

/// Serves `GET /metrics` on `addr` until `shutdown` resolves; also updates the zenoh connection gauges of
/// `session` at each scrape. Errors if the address cannot be bound (named).
pub async fn serve(
    addr: SocketAddr,
    counters: Arc<Counters>,
    session: zenoh::Session,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    use axum::http::header::CONTENT_TYPE as HEADER;
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .map_err(|e| anyhow::anyhow!("--metrics {addr}: cannot listen: {e}"))?;
    tracing::info!(%addr, "metrics served on http://{addr}/metrics");
    let app = axum::Router::new().route(
        "/metrics",
        axum::routing::get(move || {
            let (counters, session) = (counters.clone(), session.clone());
            async move {
                let (routers, peers) = zenoh_connections(&session).await;
                counters.metrics.zenoh(routers, peers);
                ([(HEADER, CONTENT_TYPE)], render(&counters))
            }
        }),
    );
    axum::serve(listener, app).with_graceful_shutdown(shutdown).await?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_family_without_samples_is_left_out_and_the_others_kept_whole() {
        let c = Counters::default();
        c.refuse("malformed", "test");
        c.metrics.check("started");
        let text = render(&c);
        assert!(text.contains("eha_rejected_total{reason=\"malformed\"} 1"), "{text}");
        assert!(text.contains("# TYPE eha_checks counter\neha_checks_total{outcome=\"started\"} 1"), "{text}");
        assert!(!text.contains("eha_unit_health_index"), "no unit yet: {text}");
        assert!(text.ends_with("# EOF\n"), "{text}");
    }
}
