//! How jack friction is read beside a little land-corner rounding: over `N` units (seeds 300...), a grid of
//! corner-radius by jack-friction levels (other faults absent), each unit estimated against its own acceptance
//! baseline as the prognostics node does. Prints, per cell, the mean error of the jack-friction and corner-radius
//! medians, then the precursors whose residual at the truth (in their noise model's standard deviations) is
//! furthest from 0 on average: where the surrogate misses the physics, the estimate moves to make up for it.
//!
//! `cargo run --release -p eha-lab --example corner_jack_probe -- .eha-cache/estimator-KEY.json 12`
//!
//! The plane correction (`PlaneCorrection`, format 21, opt-in) takes the error measured on a grid of other units out of
//! the model: the column `plain` is the same estimator without it. `PLANE_UNITS=N` measures a correction anew on the
//! loaded estimator (N units per node, the training's seed) instead of the one it carries.
use eha_lab::bench as common;

use eha_estimation::estimator::{self, Estimator};
use eha_model::Tolerances;
use rayon::prelude::*;

fn main() {
    let usage = "usage: corner_jack_probe ESTIMATOR_JSON UNITS";
    let mut args = std::env::args().skip(1);
    let path = args.next().expect(usage);
    let units: u64 = args.next().expect(usage).parse().expect(usage);
    let s = common::surrogate(&path);
    let names = s.precursors.clone();
    // The same estimator without its plane correction, if it has one: the column `plain`.
    let mut bare = s.clone();
    let planed = bare.relative.as_mut().and_then(|r| r.plane.take()).is_some();
    let bench = common::Bench::new();
    let mut est = Estimator::new(s).expect("estimator");
    let plain = Estimator::new(bare).expect("estimator");
    // PLANE_UNITS=N: measure the plane correction anew on N units per node (seed 5, as the training does), replacing
    // the estimator's (its intervals stay as calibrated).
    if let Ok(n) = std::env::var("PLANE_UNITS") {
        let n: usize = n.parse().expect("PLANE_UNITS: units per node");
        let grid = estimator::simulate_plane_cases(
            &bench.nominal,
            &Tolerances::default(),
            &bench.pf,
            &bench.expected,
            n,
            5,
            &|| (),
        )
        .expect("plane cases");
        est = Estimator::new(plain.surrogate().clone()).unwrap().correct_plane(&grid).expect("plane correction");
        let shift = &est.surrogate().relative.as_ref().unwrap().plane.as_ref().unwrap().shift;
        let n1 = estimator::PLANE_AXES.1.len();
        for (i, j) in estimator::PLANE_AXES.0.iter().enumerate() {
            let row: Vec<String> = shift[i * n1..(i + 1) * n1].iter().map(|v| format!("{v:+.3}")).collect();
            println!("shift at jack {j:.2} over corner {:?}: {}", estimator::PLANE_AXES.1, row.join(" "));
        }
    }
    let planed = planed || std::env::var("PLANE_UNITS").is_ok();
    let corners = [0.0, 0.03, 0.06, 0.1, 0.15, 0.25];
    let jacks = [0.3, 0.6, 0.9];
    println!(
        "corner jack  jack_err  corner_est  plain_jack_err  (mean over {units} units; plain: without the plane \
         correction{})  largest mean residuals at the truth",
        if planed { "" } else { ", which this estimator has not" }
    );
    let mut all = Vec::new();
    for c in corners {
        for j in jacks {
            let truth = [0.0, j, 0.0, c, 0.0, 0.0];
            let rows: Vec<(f64, f64, Vec<f64>, f64)> = (300..300 + units)
                .into_par_iter()
                .map(|seed| {
                    let (p, base) = bench.check(seed, truth);
                    let (e, _) = est.estimate_with(&p, Some(&base)).unwrap();
                    let (r, _, _) = est.residuals_at(&p, Some(&base), &truth).unwrap();
                    let (q, _) = plain.estimate_with(&p, Some(&base)).unwrap();
                    (e[1].level - j, e[3].level, r, q[1].level - j)
                })
                .collect();
            let n = rows.len() as f64;
            let je = rows.iter().map(|r| r.0).sum::<f64>() / n;
            let ce = rows.iter().map(|r| r.1).sum::<f64>() / n;
            let pe = rows.iter().map(|r| r.3).sum::<f64>() / n;
            if c > 0.0 {
                all.push((je, pe));
            }
            let mut mean: Vec<(usize, f64)> =
                (0..names.len()).map(|k| (k, rows.iter().map(|r| r.2[k]).sum::<f64>() / n)).collect();
            mean.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()));
            let top: Vec<String> = mean.iter().take(4).map(|(k, v)| format!("{} {v:+.2}", names[*k])).collect();
            println!("{c:.2}   {j:.1}  {je:+.3}    {ce:.3}       {pe:+.3}          {}", top.join(", "));
        }
    }
    let m = all.len() as f64;
    let (je, pe) = (all.iter().map(|r| r.0).sum::<f64>() / m, all.iter().map(|r| r.1).sum::<f64>() / m);
    println!("mean jack error over the rounded cells: {je:+.3} (plain {pe:+.3})");
}
