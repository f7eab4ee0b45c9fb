//! How long a scrape of the prognostics node's metrics takes with a fleet of many units, and how large it is:
//! every unit's gauges set from a complete report (six faults with their intervals, a remaining life), then the
//! OpenMetrics text rendered as `GET /metrics` renders it, many times; and once over HTTP from a served endpoint.
//!
//! `cargo run --release -p eha-nodes --example metrics_scrape -- [UNITS]` (default 200).

use eha_nodes::Counters;
use eha_proto::HealthReport;
use std::io::{Read, Write};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn report(unit: &str, check: u64) -> HealthReport {
    let faults: serde_json::Map<String, serde_json::Value> = eha_proto::FAULT_NAMES
        .iter()
        .map(|f| (f.to_string(), serde_json::json!({"level": 0.31, "low": 0.22, "high": 0.4})))
        .collect();
    serde_json::from_value(serde_json::json!({
        "unit": unit, "check": check, "cycle": check * 10, "time": "2026-12-21T00:00:00Z", "complete": true,
        "faults": faults, "alerts": {}, "health_index": 0.69, "alert": "advisory",
        "rul": {"cycles": 120.0, "low": 80.0, "high": 200.0, "fault": "torque_motor", "faults": {}},
        "precursors": {}
    }))
    .expect("a report")
}

fn main() {
    let units: usize = std::env::args().nth(1).map_or(200, |s| s.parse().expect("UNITS is a number"));
    let counters = Arc::new(Counters::default());
    for i in 0..units {
        let unit = format!("u{i}");
        for check in 1..=3 {
            counters.metrics.report(&report(&unit, check), 0);
            counters.metrics.check("started");
        }
    }
    for _ in 0..1000 {
        counters.metrics.store_commit_seconds.observe(0.002);
    }
    let mut times = Vec::new();
    let mut size = 0;
    for _ in 0..200 {
        let t = Instant::now();
        size = eha_nodes::metrics::render(&counters).len();
        times.push(t.elapsed());
    }
    times.sort();
    println!(
        "{units} units: render median {:.2} ms, p95 {:.2} ms, {size} bytes ({:.1} kB)",
        times[times.len() / 2].as_secs_f64() * 1e3,
        times[times.len() * 95 / 100].as_secs_f64() * 1e3,
        size as f64 / 1024.0
    );
    // Over HTTP, as Prometheus scrapes it.
    let rt = tokio::runtime::Runtime::new().expect("runtime");
    rt.block_on(async {
        let session =
            eha_nodes::open(eha_nodes::zenoh_config(&[], &[], false).expect("config")).await.expect("a zenoh session");
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let addr: std::net::SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
        let c = counters.clone();
        tokio::spawn(eha_nodes::metrics::serve(addr, c, session, std::future::pending()));
        tokio::time::sleep(Duration::from_millis(300)).await;
        let mut http = Vec::new();
        for _ in 0..50 {
            let t = Instant::now();
            let mut s = std::net::TcpStream::connect(addr).expect("connect");
            s.write_all(b"GET /metrics HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").unwrap();
            let mut body = Vec::new();
            s.read_to_end(&mut body).unwrap();
            http.push(t.elapsed());
        }
        http.sort();
        println!(
            "{units} units over HTTP on loopback: median {:.2} ms, p95 {:.2} ms",
            http[http.len() / 2].as_secs_f64() * 1e3,
            http[http.len() * 95 / 100].as_secs_f64() * 1e3
        );
    });
}
