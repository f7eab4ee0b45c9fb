//! Which precursors pull an estimate where: for one unit with the given faults, each precursor's residual (in its
//! noise model's standard deviations) at the truth and at the estimate, against the unit's baseline as the
//! prognostics node estimates, with the log-likelihood of both.
//!
//! `cargo run --release -p eha-lab --example posterior_probe -- .eha-cache/estimator-KEY.json 300 0,0.95,0,0.05,0,0`
use eha_lab::bench as common;

use eha_estimation::estimator::Estimator;

fn main() {
    let usage = "usage: posterior_probe ESTIMATOR_JSON UNIT_SEED s,j,r,c,t,f";
    let mut args = std::env::args().skip(1);
    let path = args.next().expect(usage);
    let seed: u64 = args.next().expect(usage).parse().expect(usage);
    let levels: Vec<f64> = args.next().expect(usage).split(',').map(|v| v.parse().expect(usage)).collect();
    let truth: [f64; 6] = levels.try_into().expect(usage);
    let s = common::surrogate(&path);
    let names = s.precursors.clone();
    let est = Estimator::new(s).expect("estimator");
    let (p, base) = common::Bench::new().check(seed, truth);
    let (e, reference) = est.estimate_with(&p, Some(&base)).unwrap();
    let at: [f64; 6] = std::array::from_fn(|d| e[d].level);
    let (rt, llt, _) = est.residuals_at(&p, Some(&base), &truth).unwrap();
    let (re, lle, _) = est.residuals_at(&p, Some(&base), &at).unwrap();
    println!(
        "reference {}  truth {truth:?}  estimate {:?}",
        reference.as_str(),
        at.map(|v| (v * 1000.0).round() / 1000.0)
    );
    println!("log-likelihood at the truth {llt:.2}, at the estimate {lle:.2}");
    println!("{:<30} {:>8} {:>8}", "precursor", "truth", "estimate");
    for (j, n) in names.iter().enumerate() {
        println!("{n:<30} {:>8.2} {:>8.2}", rt[j], re[j]);
    }
}
