//! `eha sim`'s output: one simulated trace as CSV (a header, one row per sample) or as one JSON object (what was
//! run, each column's unit, one array per column).

use eha_model::{Conditions, Fault, FaultLevels, Trace};
use std::io::Write;

/// Writes `trace` as CSV: the header `t,com,cor,xs,xj,...` of [`Trace::COLUMNS`], values in `{:e}`.
pub fn write_csv(out: &mut impl Write, trace: &Trace) -> std::io::Result<()> {
    let names: Vec<&str> = Trace::COLUMNS.iter().map(|(n, _)| *n).collect();
    writeln!(out, "{}", names.join(","))?;
    let cols = trace.columns();
    for i in 0..trace.len() {
        for (j, c) in cols.iter().enumerate() {
            if j > 0 {
                out.write_all(b",")?;
            }
            write!(out, "{:e}", c[i])?;
        }
        out.write_all(b"\n")?;
    }
    Ok(())
}

/// What a simulated trace is of, for its JSON form.
#[derive(Debug, Clone)]
pub struct TraceInfo<'a> {
    /// The test (`step`, `ol-sine`, ...).
    pub test: &'a str,
    /// The model (`detailed`, `monitor`).
    pub model: &'a str,
    /// The noise (and variability) seed.
    pub seed: u64,
    /// Output rate, Hz.
    pub rate_hz: f64,
    /// Simulated duration, s.
    pub duration_s: f64,
    /// The fault levels.
    pub faults: &'a FaultLevels,
    /// The check's conditions (oil temperature °C, supply ratio).
    pub conditions: Conditions,
}

/// Writes `trace` as one JSON object and a newline.
pub fn write_json(out: &mut impl Write, trace: &Trace, info: &TraceInfo) -> std::io::Result<()> {
    let mut columns = serde_json::Map::new();
    let mut units = serde_json::Map::new();
    for ((name, unit), col) in Trace::COLUMNS.iter().zip(trace.columns()) {
        columns.insert((*name).into(), serde_json::json!(col));
        units.insert((*name).into(), serde_json::json!(unit));
    }
    let fault_map: serde_json::Map<String, serde_json::Value> =
        Fault::ALL.iter().map(|f| (f.as_str().to_owned(), serde_json::json!(info.faults.get(*f)))).collect();
    let doc = serde_json::json!({
        "test": info.test,
        "model": info.model,
        "seed": info.seed,
        "rate_hz": info.rate_hz,
        "duration_s": info.duration_s,
        "faults": fault_map,
        "conditions": info.conditions,
        "units": units,
        "columns": columns,
    });
    serde_json::to_writer(&mut *out, &doc)?;
    out.write_all(b"\n")
}
