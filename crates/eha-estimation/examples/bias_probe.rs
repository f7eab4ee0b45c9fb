//! The estimator's mean error by true level, per fault, against each unit's healthy baseline: the bias that a
//! trend over successive checks reads as a change of rate. Two distributions of the levels: `calib` (every fault
//! absent with probability 0.4, else uniform: the calibration cases') and `monitor` (one to three faults uniform on
//! [0, 1], the others absent or under 0.15: the cases a monitored unit goes through, as in `eha evaluate-rul`).
//!
//! `cargo run --release -p eha-estimation --example bias_probe -- .eha-cache/estimator-<key>.json calib|monitor N SEED`
use eha_estimation::estimator::{self, Estimator, Surrogate};
use eha_estimation::{precursors, preflight};
use eha_model::{FaultLevels, Params, Preflight, Tolerances};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (path, mode) = (&args[1], args[2].as_str());
    let n: u64 = args[3].parse().unwrap();
    let seed: u64 = args[4].parse().unwrap();
    let s: Surrogate = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let est = Estimator::new(s).unwrap();
    let (nominal, tol, pf) = (Params::nominal(), Tolerances::default(), Preflight::default());
    let expected = preflight::run_monitor(&nominal, &pf).unwrap();
    let out: Vec<([f64; 6], [bool; 6], [f64; 6])> = (0..n)
        .into_par_iter()
        .map(|i| {
            let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed.wrapping_mul(7_000_003).wrapping_add(i));
            let (levels, scored) = match mode {
                "calib" => {
                    let l = estimator::random_levels(&mut rng, 0.4);
                    (l, l.map(|v| v > 0.0))
                }
                _ => {
                    let mut l = [0.0; 6];
                    for v in &mut l {
                        if rng.gen_bool(0.5) {
                            *v = rng.gen_range(0.0..0.15);
                        }
                    }
                    let k = [1, 1, 1, 2, 2, 3][rng.gen_range(0..6)];
                    let mut pool: Vec<usize> = (0..6).collect();
                    let mut scored = [false; 6];
                    for _ in 0..k {
                        let d = pool.remove(rng.gen_range(0..pool.len()));
                        l[d] = rng.gen();
                        scored[d] = true;
                    }
                    (l, scored)
                }
            };
            let unit = nominal.with_variability(&tol, rng.gen());
            let base = preflight::run_unit(&unit, &FaultLevels::NONE, rng.gen(), &pf).unwrap();
            let base = precursors::compute(&base, &expected).unwrap();
            let tr = preflight::run_unit(&unit, &FaultLevels::from_array(levels).unwrap(), rng.gen(), &pf).unwrap();
            let p = precursors::compute(&tr, &expected).unwrap();
            let e = est.estimate_with(&p, Some(&base)).unwrap().0;
            (levels, scored, e.map(|x| x.level))
        })
        .collect();
    for (d, f) in eha_model::Fault::ALL.iter().enumerate() {
        let mut bins = [(0.0, 0usize); 10];
        for (l, s, e) in &out {
            if s[d] {
                let b = ((l[d] * 10.0) as usize).min(9);
                bins[b].0 += e[d] - l[d];
                bins[b].1 += 1;
            }
        }
        let row: Vec<String> = bins.iter().map(|(s, c)| format!("{:+.4}({c})", s / (*c).max(1) as f64)).collect();
        println!("{:17} {}", f.as_str(), row.join(" "));
    }
}
