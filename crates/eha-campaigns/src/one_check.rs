//! `eha identify`'s output: one simulated check's truth, estimates, alerts, precursors and, for a fault pair, the
//! paper's map method, as JSON or as a table.

use eha_estimation::estimator::Estimator;
use eha_estimation::maps::MapSet;
use eha_estimation::precursors::Precursors;
use eha_estimation::Identification;
use eha_model::{Fault, FaultLevels};
use serde_json::{json, Map, Value};
use std::io::Write;

/// One identified check and what it is of.
pub struct OneCheck<'a> {
    /// The unit's seed.
    pub seed: u64,
    /// The true fault levels.
    pub truth: &'a FaultLevels,
    /// The estimator.
    pub est: &'a Estimator,
    /// Its identification.
    pub id: &'a Identification,
    /// The check's precursors.
    pub p: &'a Precursors,
    /// Time of the identification, ms.
    pub elapsed_ms: f64,
    /// The pair the map method reads, and its maps.
    pub map: Option<(Fault, Fault, &'a MapSet)>,
}

/// The check as one JSON object.
pub fn json(c: &OneCheck) -> Value {
    let (truth, est, id, p) = (c.truth, c.est, c.id, c.p);
    let mut truth_json = Map::new();
    let mut estimate_json = Map::new();
    let mut alerts_json = Map::new();
    for f in Fault::ALL {
        let e = id.estimate[f.index()];
        truth_json.insert(f.as_str().into(), json!(truth.get(f)));
        estimate_json.insert(
            f.as_str().into(),
            json!({"level": e.level, "low": e.low, "high": e.high, "identifiable": est.identifiable_with(f, id.reference)}),
        );
        alerts_json.insert(f.as_str().into(), json!(id.alerts[f.index()].as_str()));
    }
    let precursors_json: Map<String, Value> = p.names.iter().cloned().zip(p.values.iter().map(|v| json!(v))).collect();
    let mut doc = json!({
        "seed": c.seed,
        "truth": truth_json,
        "estimate": estimate_json,
        "alerts": alerts_json,
        "alert": id.alert.as_str(),
        "reference": id.reference.as_str(),
        "precursors": precursors_json,
        "e_tau_raw": p.e_raw.iter().map(|(f, e)| json!({"frequency_hz": f, "e_m2": e})).collect::<Vec<_>>(),
        "identification_ms": c.elapsed_ms,
    });
    if let Some((a, b, set)) = c.map {
        let (map, swapped) = set.pair(a, b).expect("all 15 pairs are built");
        let pe = map.identify(set, &p.values, 0.05, 2.5, 101);
        doc["map_method"] = match pe {
            Ok(pe) => {
                let ((l1, h1), (l2, h2)) = pe.interval;
                let (e1, e2) = (
                    json!({"level": pe.level.0, "low": l1, "high": h1}),
                    json!({"level": pe.level.1, "low": l2, "high": h2}),
                );
                let (ea, eb) = if swapped { (e2, e1) } else { (e1, e2) };
                json!({"pair": [a.as_str(), b.as_str()], "estimate": {a.as_str(): ea, b.as_str(): eb},
                       "maps_used": pe.maps_used, "widenings": pe.widenings})
            }
            Err(e) => json!({"pair": [a.as_str(), b.as_str()], "error": e.to_string()}),
        };
    }
    doc
}

/// The check as a table (`doc`: its [`json`], for the map method's part).
pub fn write_text(c: &OneCheck, doc: &Value, w: &mut dyn Write) -> std::io::Result<()> {
    let (truth, est, id) = (c.truth, c.est, c.id);

    writeln!(
        w,
        "unit seed {}  alert {}  relative to the {}  ({:.1} ms)",
        c.seed,
        id.alert.as_str(),
        id.reference.as_str(),
        c.elapsed_ms
    )?;
    writeln!(w, "{:18} {:>6} {:>8} {:>16} {:>9}", "fault", "truth", "estimate", "95% interval", "alert")?;
    for f in Fault::ALL {
        let e = id.estimate[f.index()];
        let note = if est.identifiable_with(f, id.reference) { "" } else { "  (not resolvable by these checks)" };
        writeln!(
            w,
            "{:18} {:6.2} {:8.2}     [{:.2}, {:.2}] {:>9}{note}",
            f.as_str(),
            truth.get(f),
            e.level,
            e.low,
            e.high,
            id.alerts[f.index()].as_str()
        )?;
    }
    if let Some(m) = doc.get("map_method") {
        writeln!(w, "map method (paper): {m}")?;
    }
    Ok(())
}
