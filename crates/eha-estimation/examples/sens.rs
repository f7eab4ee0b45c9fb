//! Quick sensitivity probe (development aid).
#![allow(missing_docs)]
use eha_estimation::{precursors, preflight};
use eha_model::{Fault, FaultLevels, Params, Preflight, Tolerances};

fn main() {
    let nominal = Params::nominal();
    let pf = Preflight::default();
    let expected = preflight::run_monitor(&nominal, &pf).unwrap();
    let base =
        precursors::compute(&preflight::run_unit(&nominal, &FaultLevels::NONE, 1, &pf).unwrap(), &expected).unwrap();
    // healthy scatter
    let tol = Tolerances::default();
    let hs: Vec<Vec<f64>> = (0..40)
        .map(|s| {
            let u = nominal.with_variability(&tol, s);
            precursors::compute(&preflight::run_unit(&u, &FaultLevels::NONE, s, &pf).unwrap(), &expected)
                .unwrap()
                .values
        })
        .collect();
    let n = base.values.len();
    let sd: Vec<f64> = (0..n)
        .map(|k| {
            let m = hs.iter().map(|v| v[k]).sum::<f64>() / hs.len() as f64;
            (hs.iter().map(|v| (v[k] - m).powi(2)).sum::<f64>() / (hs.len() - 1) as f64).sqrt()
        })
        .collect();
    for (k, nm) in base.names.iter().enumerate() {
        print!("{:>2}:{} ", k, nm);
    }
    println!();
    print!("{:18}", "precursor");
    for k in 0..n {
        print!("{:>7}", k);
    }
    println!();
    print!("{:18}", "healthy sd");
    for v in &sd {
        print!("{:7.3}", v);
    }
    println!();
    for f in Fault::ALL {
        for l in [0.25, 0.5, 1.0] {
            let lv = FaultLevels::NONE.with(f, l).unwrap();
            let p = precursors::compute(&preflight::run_unit(&nominal, &lv, 1, &pf).unwrap(), &expected).unwrap();
            print!("{:14}{:4}", &f.as_str()[..f.as_str().len().min(13)], l);
            for (k, v) in p.values.iter().enumerate() {
                print!("{:7.1}", (v - base.values[k]) / sd[k]);
            }
            println!();
        }
    }
}
