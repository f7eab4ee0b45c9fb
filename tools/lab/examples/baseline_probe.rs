//! How much of the precursors' scatter across units is the units' build, which each unit's own healthy baseline
//! removes: for 60 units and a few fault configurations, the spread across units of each transformed precursor
//! (`abs`) and of its change from the unit's healthy preflight (`rel`, another noise draw), both in units of the
//! healthy spread across units.
//!
//! `cargo run --release -p eha-lab --example baseline_probe`
use eha_estimation::{estimator, precursors, preflight};
use eha_model::{FaultLevels, Params, Preflight, Tolerances};
use rayon::prelude::*;

fn sd(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() as f64 - 1.0)).sqrt()
}

fn main() {
    let nominal = Params::nominal();
    let tol = Tolerances::default();
    let pf = Preflight::default();
    let expected = preflight::run_monitor(&nominal, &pf).unwrap();
    let n = 60u64;
    let configs: Vec<[f64; 6]> = vec![
        [0.0; 6],
        [0.6, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.6, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.6, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.6, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.6, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.6],
        [0.3, 0.5, 0.2, 0.4, 0.3, 0.5],
    ];
    let run = |u: u64, l: [f64; 6], noise: u64| {
        let unit = nominal.with_variability(&tol, 1000 + u);
        let tr = preflight::run_unit(&unit, &FaultLevels::from_array(l).unwrap(), noise, &pf).unwrap();
        estimator::transformed(&precursors::compute(&tr, &expected).unwrap())
    };
    let names = run(0, [0.0; 6], 1).0;
    let base: Vec<Vec<f64>> = (0..n).into_par_iter().map(|u| run(u, [0.0; 6], 7 + u * 13).1).collect();
    let healthy_sd: Vec<f64> = (0..names.len()).map(|j| sd(&base.iter().map(|b| b[j]).collect::<Vec<_>>())).collect();
    println!("median over the precursors of the spread across units, in healthy spreads (per precursor for two)");
    for c in &configs {
        let ys: Vec<Vec<f64>> = (0..n).into_par_iter().map(|u| run(u, *c, 900 + u * 17).1).collect();
        let mut ra = Vec::new();
        let mut rr = Vec::new();
        let mut rows = Vec::new();
        for j in 0..names.len() {
            let a: Vec<f64> = ys.iter().map(|y| y[j]).collect();
            let r: Vec<f64> = ys.iter().zip(&base).map(|(y, b)| y[j] - b[j]).collect();
            ra.push(sd(&a) / healthy_sd[j]);
            rr.push(sd(&r) / healthy_sd[j]);
            rows.push(format!(
                "{:<20} abs {:6.2} rel {:6.2}",
                names[j],
                sd(&a) / healthy_sd[j],
                sd(&r) / healthy_sd[j]
            ));
        }
        let med = |v: &mut Vec<f64>| {
            v.sort_by(|a, b| a.total_cmp(b));
            v[v.len() / 2]
        };
        println!("{:?}: abs {:.2} rel {:.2}", c, med(&mut ra.clone()), med(&mut rr.clone()));
        if c.iter().all(|v| *v == 0.0) || c[0] == 0.3 {
            for r in rows {
                println!("   {r}");
            }
        }
    }
}
