//! Telemetry throughput from a plant-like publisher to a prognostics-like subscriber on loopback, against raw zenoh
//! puts of the same payload size measured in the same run. The subscriber does what the prognostics node does to
//! every batch before placing it: decodes it in place (`TelemetryBatchView`) and checks every sample is finite.
//!
//! `cargo run --release -p eha-nodes --example telemetry_throughput -- [SAMPLES_PER_BATCH] [BATCHES]`
#![allow(missing_docs)]

use eha_proto::{Sample, TelemetryBatch, TelemetryBatchView, PROTOCOL_VERSION};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;

async fn pair() -> (zenoh::Session, zenoh::Session) {
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let ep = vec![format!("tcp/127.0.0.1:{port}")];
    let a = eha_nodes::open(eha_nodes::zenoh_config(&ep, &[], false).unwrap()).await.unwrap();
    let b = eha_nodes::open(eha_nodes::zenoh_config(&[], &ep, false).unwrap()).await.unwrap();
    tokio::time::sleep(Duration::from_millis(800)).await;
    (a, b)
}

/// Publishes `n` payloads from `make`, returns (messages received, seconds) measured at the subscriber.
async fn run(n: u64, key: &str, payload: Vec<u8>, decode: bool, samples: u64) -> (u64, f64) {
    let (sub_s, pub_s) = pair().await;
    let got = Arc::new(AtomicU64::new(0));
    let first = Arc::new(std::sync::Mutex::new(None::<Instant>));
    let last = Arc::new(std::sync::Mutex::new(None::<Instant>));
    let (g, f, l) = (got.clone(), first.clone(), last.clone());
    let _sub = sub_s
        .declare_subscriber(key)
        .callback(move |s| {
            let now = Instant::now();
            f.lock().unwrap().get_or_insert(now);
            if decode {
                let bytes = s.payload().to_bytes();
                let b: TelemetryBatchView<'_> = eha_proto::decode(&bytes).expect("valid batch");
                assert_eq!(b.samples.len() as u64, samples);
                assert!(b.samples.iter().all(|s| s.is_finite()));
            }
            g.fetch_add(1, Ordering::Relaxed);
            *l.lock().unwrap() = Some(now);
        })
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let publisher = pub_s.declare_publisher(key).congestion_control(CongestionControl::Block).await.unwrap();
    for _ in 0..n {
        publisher.put(payload.clone()).await.unwrap();
    }
    let deadline = Instant::now() + Duration::from_secs(30);
    while got.load(Ordering::Relaxed) < n && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let (f, l) = (first.lock().unwrap().unwrap(), last.lock().unwrap().unwrap());
    (got.load(Ordering::Relaxed), (l - f).as_secs_f64())
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let mut args = std::env::args().skip(1);
    let per: u64 = args.next().map(|a| a.parse().unwrap()).unwrap_or(1000);
    let n: u64 = args.next().map(|a| a.parse().unwrap()).unwrap_or(5000);
    let batch = TelemetryBatch {
        version: PROTOCOL_VERSION,
        unit: "u1".into(),
        check: 1,
        cycle: 1,
        conditions: eha_proto::Conditions { oil_temperature_c: 40.0, supply_ratio: 1.0 },
        segment: 0,
        segments: 7,
        seq: 0,
        batches: 1,
        t0: 0.0,
        dt: 5e-4,
        samples: (0..per).map(|i| Sample { com: 0.005, cor: 0.01, xs: i as f32 * 1e-7, xj: i as f32 * 1e-6 }).collect(),
    };
    let payload = eha_proto::encode(&batch);
    let size = payload.len();
    let (got_t, secs_t) = run(n, "bench/telemetry", payload, true, per).await;
    let (got_r, secs_r) = run(n, "bench/raw", vec![0xA5u8; size], false, per).await;
    let ours = got_t as f64 * per as f64 / secs_t;
    let raw = got_r as f64 / secs_r;
    println!("payload {size} B ({per} samples), {n} messages each");
    println!(
        "telemetry (encode once, decode and check every batch): {got_t}/{n} received, {:.2} M samples/s, {:.0} msg/s",
        ours / 1e6,
        got_t as f64 / secs_t
    );
    println!(
        "raw zenoh puts of the same size:             {got_r}/{n} received, {:.0} msg/s (= {:.2} M samples/s)",
        raw,
        raw * per as f64 / 1e6
    );
    println!("ratio telemetry/raw: {:.2}", (got_t as f64 / secs_t) / raw);
}
