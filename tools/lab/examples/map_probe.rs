//! Whether a low reading is the likelihood's or the posterior's: on `N` units (seeds 300...) with jack friction beside
//! a little corner rounding (and a sharp-corner control), each against its own acceptance baseline, the posterior
//! median's mean error, the likelihood maximum's (a coordinate hill climb from the truth and from the median), and the
//! norm of the mean standardised residual at the truth beside what noise alone gives (`sqrt(precursors / N)`).
//!
//! `cargo run --release -p eha-lab --example map_probe -- ESTIMATOR_JSON 24`

use eha_lab::bench as common;

use eha_estimation::estimator::Estimator;
use rayon::prelude::*;

/// The best log-likelihood point found by a coordinate search from each start, steps from 0.05 halving to 1e-4.
fn climb(ll: &dyn Fn(&[f64; 6]) -> f64, starts: &[[f64; 6]]) -> [f64; 6] {
    let mut best = (starts[0], f64::NEG_INFINITY);
    for start in starts {
        let (mut x, mut fx, mut step) = (*start, ll(start), 0.05);
        while step > 1e-4 {
            let mut moved = false;
            for d in 0..6 {
                for sign in [-1.0, 1.0] {
                    let mut y = x;
                    y[d] = (y[d] + sign * step).clamp(0.0, 1.1);
                    let fy = ll(&y);
                    if fy > fx {
                        (x, fx, moved) = (y, fy, true);
                    }
                }
            }
            if !moved {
                step /= 2.0;
            }
        }
        if fx > best.1 {
            best = (x, fx);
        }
    }
    best.0
}

fn main() {
    let usage = "usage: map_probe ESTIMATOR_JSON UNITS";
    let mut args = std::env::args().skip(1);
    let path = args.next().expect(usage);
    let units: u64 = args.next().expect(usage).parse().expect(usage);
    let s = common::surrogate(&path);
    let k = s.precursors.len();
    let est = Estimator::new(s).expect("estimator");
    let bench = common::Bench::new();
    println!("jack, corner: median error, maximum's error (jack), |mean residual at the truth| (noise alone)");
    for (j, c) in [(0.9, 0.0), (0.9, 0.06), (0.6, 0.1), (0.9, 0.15)] {
        let truth = [0.0, j, 0.0, c, 0.0, 0.0];
        let rows: Vec<(f64, f64, Vec<f64>)> = (300..300 + units)
            .into_par_iter()
            .map(|seed| {
                let (p, base) = bench.check(seed, truth);
                let (e, _) = est.estimate_with(&p, Some(&base)).unwrap();
                let median: [f64; 6] = std::array::from_fn(|d| e[d].level);
                let ll = |l: &[f64; 6]| est.residuals_at(&p, Some(&base), l).unwrap().1;
                let best = climb(&ll, &[truth, median]);
                let r = est.residuals_at(&p, Some(&base), &truth).unwrap().0;
                (median[1] - j, best[1] - j, r)
            })
            .collect();
        let n = rows.len() as f64;
        let mean_r: f64 = (0..k).map(|q| (rows.iter().map(|r| r.2[q]).sum::<f64>() / n).powi(2)).sum::<f64>().sqrt();
        println!(
            "{j:.1}, {c:.2}: {:+.3}, {:+.3}, {mean_r:.2} ({:.2})",
            rows.iter().map(|r| r.0).sum::<f64>() / n,
            rows.iter().map(|r| r.1).sum::<f64>() / n,
            (k as f64 / n).sqrt()
        );
    }
}
