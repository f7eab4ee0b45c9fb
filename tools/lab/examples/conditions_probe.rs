//! Compares shapes of the estimator's conditions' model on the same simulated checks across the envelope: each
//! shape fitted on them, then scored by `eha evaluate --conditions`'s campaign (per band of temperature).
//!
//! `cargo run --release -p eha-lab --example conditions_probe -- ESTIMATOR.bin CASES EVAL_CASES SHAPE... [--out F]`
//! with SHAPE = `d<degree>k<knot spacing, K>` (e.g. `d2k20 d3k20 d2k10`); `--out F` writes the last shape's
//! estimator to F (the header of ESTIMATOR.bin, its surrogate with the new conditions' model).

use eha_campaigns::conditions::{self, ConditionsCampaign};
use eha_estimation::estimator::{file, simulate_condition_cases, ConditionSpec};
use eha_model::{Operating, Params, Preflight, Tolerances};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (path, n, eval) = (&args[0], args[1].parse::<usize>().unwrap(), args[2].parse::<usize>().unwrap());
    let out = args.iter().position(|a| a == "--out").map(|i| args[i + 1].clone());
    let shapes: Vec<&String> = args[3..].iter().take_while(|a| *a != "--out").collect();
    let bytes = std::fs::read(path).unwrap();
    let operating = Operating::default();
    let t0 = std::time::Instant::now();
    let cases = simulate_condition_cases(
        &Params::nominal(),
        &Tolerances::default(),
        &Preflight::default(),
        &operating,
        n,
        eha_estimation::estimator::SEEDS.conditions,
        eha_estimation::estimator::ABSENT_SHARE,
        &|| {},
    )
    .unwrap();
    let healthy = simulate_condition_cases(
        &Params::nominal(),
        &Tolerances::default(),
        &Preflight::default(),
        &operating,
        n / 8,
        eha_estimation::estimator::SEEDS.conditions ^ eha_estimation::estimator::HEALTHY_ACROSS_THE_ENVELOPE,
        1.0,
        &|| {},
    )
    .unwrap();
    eprintln!("{n} cases and {} healthy units simulated in {:.0} s", n / 8, t0.elapsed().as_secs_f64());
    for shape in shapes {
        let (d, k) = shape.trim_start_matches('d').split_once('k').unwrap();
        let (degree, spacing): (u32, f64) = (d.parse().unwrap(), k.parse().unwrap());
        let env = operating.envelope;
        let mut knots: Vec<f64> = (0..)
            .map(|i| env.oil_temperature_min_c + spacing * i as f64)
            .take_while(|t| *t < env.oil_temperature_max_c)
            .collect();
        knots.push(env.oil_temperature_max_c);
        let spec = ConditionSpec { degree, knots_c: knots };
        let f = file::decode_estimator(&bytes).unwrap();
        let t1 = std::time::Instant::now();
        let est = f.estimator.fit_conditions_with(&operating, &spec, &cases, &healthy).unwrap();
        eprintln!("{shape}: fitted in {:.1} s", t1.elapsed().as_secs_f64());
        let c = ConditionsCampaign {
            cases: eval,
            healthy: eval,
            seed: 3,
            oil_temperature_c: None,
            baseline_temperature_c: 20.0,
            monitor_at_reference: false,
        };
        let r = conditions::run(&c, &est, &|| {}).unwrap();
        println!("== {shape}");
        conditions::write_text(&r, &mut std::io::stdout()).unwrap();
        if let Some(o) = &out {
            std::fs::write(o, file::encode_estimator(&f.header, est.surrogate()).unwrap()).unwrap();
        }
    }
}
