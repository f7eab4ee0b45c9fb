//! Fits one fault's trend from an `eha evaluate-rul --trace FILE` at one check, and prints every component of the
//! mixture (model, grid point, log evidence, weight, parameters) with the remaining life: why a trend weighs its
//! models as it does.
//!
//! `cargo run --release -p eha-lab --example trend_probe -- TRACE INDEX CYCLE FAULT [FIELD=VALUE]...`
//!
//! INDEX is the trajectory's line in the trace (from 0), CYCLE the check's flight cycle (the history up to it is
//! fitted), FAULT the fault's name; FIELD is a `TrendConfig` field, as for `rul_replay` (`models` included).
use eha_rul::{Observation, Trend, TrendConfig};
use std::io::BufRead;

use eha_lab::trend_args as common;

fn main() {
    let usage = "usage: trend_probe TRACE INDEX CYCLE FAULT [FIELD=VALUE]...";
    let args: Vec<String> = std::env::args().collect();
    let (path, index, cycle, fault) = match &args[1..] {
        [p, i, c, f, ..] => (p, i.parse::<usize>().expect(usage), c.parse::<f64>().expect(usage), f),
        _ => panic!("{usage}"),
    };
    let mut cfg = TrendConfig::default();
    for kv in &args[5..] {
        let (k, v) = kv.split_once('=').expect(usage);
        common::set_trend_field(&mut cfg, k, v).unwrap_or_else(|e| panic!("{e}"));
    }
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let line = std::io::BufReader::new(file).lines().nth(index).expect("no such trajectory").expect("reading");
    let r: serde_json::Value = serde_json::from_str(&line).expect("a trace line");
    let obs: Vec<Observation> = r["checks"]
        .as_array()
        .expect("checks")
        .iter()
        .filter(|c| c["cycle"].as_f64().is_some_and(|t| t <= cycle))
        .filter_map(|c| {
            let v = c["estimates"].get(fault.as_str())?.as_array()?;
            let v: Vec<f64> = v.iter().filter_map(|x| x.as_f64()).collect();
            Some(Observation { cycle: c["cycle"].as_f64()?, level: v[0], low: v[1], high: v[2] })
        })
        .collect();
    println!("{} observations of {fault} up to cycle {cycle}; growing: {}", obs.len(), r["growing"]);
    let trend = Trend::fit(&obs, &cfg).expect("fit");
    for c in trend.components() {
        println!(
            "{:<12} beta {:.5} change {:>7.1} log_evidence {:>9.3} weight {:.4} mean {:?}",
            c.kind.as_str(),
            c.beta_per_cycle,
            c.change_cycle,
            c.log_evidence,
            c.weight,
            c.mean.iter().map(|m| format!("{m:.5}")).collect::<Vec<_>>()
        );
    }
    let life = trend.life();
    println!("remaining life: median {:.1} [{:.1}, {:.1}]; models {:?}", life.median, life.low, life.high, life.models);
}
