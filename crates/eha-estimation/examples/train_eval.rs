//! Development probe: train the surrogate and measure the estimator (the real campaign is `eha evaluate`).
#![allow(missing_docs)]
use eha_estimation::estimator::{self, Estimator, Surrogate};
use eha_estimation::{precursors, preflight};
use eha_model::{FaultLevels, Params, Preflight, Tolerances};
use rand::{Rng, SeedableRng};
use std::time::Instant;

fn main() {
    let n: usize = std::env::args().nth(1).map(|a| a.parse().unwrap()).unwrap_or(1500);
    let nominal = Params::nominal();
    let tol = Tolerances::default();
    let pf = Preflight::default();
    let expected = preflight::run_monitor(&nominal, &pf).unwrap();
    let t0 = Instant::now();
    let cases = estimator::simulate_cases(&nominal, &tol, &pf, &expected, n, 1, 0.4, &|| {}).unwrap();
    let set = estimator::TrainingSet::from_cases(&cases);
    let calib = estimator::simulate_cases(&nominal, &tol, &pf, &expected, 300, 2, 0.4, &|| {}).unwrap();
    println!("training {} cases: {:.1} s", n, t0.elapsed().as_secs_f64());
    let s = Surrogate::fit(&set, 3, "dev".into()).unwrap();
    for (nm, r) in s.precursors.iter().zip(&s.r2) {
        print!("{nm}:{r:.3} ");
    }
    println!();
    let est = Estimator::new(s).unwrap().calibrate(&calib).unwrap();
    println!("interval scales {:?}", est.surrogate().interval_scale);
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(99);
    let mut err = vec![vec![]; 6];
    let mut cover = vec![0usize; 6];
    let mut times = vec![];
    let m = 150;
    for _ in 0..m {
        let lv = estimator::random_levels(&mut rng, 0.4);
        let unit = nominal.with_variability(&tol, rng.gen());
        let tr = preflight::run_unit(&unit, &FaultLevels::from_array(lv).unwrap(), rng.gen(), &pf).unwrap();
        let p = precursors::compute(&tr, &expected).unwrap();
        let t = Instant::now();
        let e = est.estimate(&p).unwrap();
        times.push(t.elapsed().as_secs_f64() * 1e3);
        for d in 0..6 {
            err[d].push((e[d].level - lv[d]).abs());
            if e[d].low <= lv[d] && lv[d] <= e[d].high {
                cover[d] += 1;
            }
        }
    }
    times.sort_by(|a, b| a.total_cmp(b));
    println!("p50 {:.1} ms p95 {:.1} ms", times[m / 2], times[m * 95 / 100]);
    for (d, f) in eha_model::Fault::ALL.iter().enumerate() {
        let mae = err[d].iter().sum::<f64>() / m as f64;
        let within = err[d].iter().filter(|e| **e <= 0.15).count() as f64 / m as f64;
        let w10 = err[d].iter().filter(|e| **e <= 0.1).count() as f64 / m as f64;
        println!(
            "{:18} mae {:.3} <=0.1 {:.2} <=0.15 {:.2} coverage {:.2}",
            f.as_str(),
            mae,
            w10,
            within,
            cover[d] as f64 / m as f64
        );
    }
}
