//! How jack friction and land-corner rounding combine in the precursors: for one unit (`UNIT_SEED`), a grid of
//! corner-radius levels (0 ... 0.9) by jack-friction levels (0 ... 1), printing the named precursors.
//!
//! `cargo run --release -p eha-lab --example jack_probe -- 1001 hyst_xs_0.3mmps hyst_xs_5mmps lap_xs_12mmps_50pct`

use eha_estimation::{precursors, preflight};
use eha_model::{FaultLevels, Params, Preflight, Tolerances};
use rayon::prelude::*;
fn main() {
    let nominal = Params::nominal();
    let tol = Tolerances::default();
    // `PREFLIGHT=FILE` runs another preflight definition than the embedded `configs/preflight.toml`.
    let pf = match std::env::var("PREFLIGHT") {
        Ok(path) => Preflight::from_toml_str(&std::fs::read_to_string(&path).expect("PREFLIGHT file")).unwrap(),
        Err(_) => Preflight::default(),
    };
    let expected = preflight::run_monitor(&nominal, &pf).unwrap();
    let usage = "usage: jack_probe UNIT_SEED PRECURSOR...";
    let unit_seed: u64 = std::env::args().nth(1).expect(usage).parse().expect(usage);
    let names: Vec<String> = std::env::args().skip(2).collect();
    // `BASE=s,j,r,c,t,f`: levels of the other faults under the grid (jack and corner are the grid's).
    let base: Vec<f64> = match std::env::var("BASE") {
        Ok(b) => b.split(',').map(|v| v.parse().expect("BASE: six comma-separated levels")).collect(),
        Err(_) => vec![0.0; 6],
    };
    println!("corner jack {}", names.join(" "));
    let jobs: Vec<(f64, f64)> = [0.0f64, 0.05, 0.1, 0.2, 0.35, 0.5, 0.7, 0.9]
        .iter()
        .flat_map(|c| (0..=5).map(move |k| (*c, k as f64 * 0.2)))
        .collect();
    let rows: Vec<String> = jobs
        .into_par_iter()
        .map(|(c, l)| {
            let unit = nominal.with_variability(&tol, unit_seed);
            let tr = preflight::run_unit(
                &unit,
                &FaultLevels::from_array([base[0], l, base[2], c, base[4], base[5]]).unwrap(),
                5,
                &pf,
            )
            .unwrap();
            let p = precursors::compute(&tr, &expected).unwrap();
            format!(
                "{c:.2} {l:.1} {}",
                names.iter().map(|n| format!("{:.3}", p.get(n).unwrap_or(f64::NAN))).collect::<Vec<_>>().join(" ")
            )
        })
        .collect();
    for r in rows {
        println!("{r}");
    }
}
