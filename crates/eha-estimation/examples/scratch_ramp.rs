use eha_estimation::preflight;
use eha_model::{FaultLevels, Params, Preflight, Tolerances};
fn main() {
    let nominal = Params::nominal();
    let tol = Tolerances::default();
    let pf = Preflight::default();
    let args: Vec<f64> = std::env::args().skip(2).map(|s| s.parse().unwrap()).collect();
    let seed: u64 = std::env::args().nth(1).unwrap().parse().unwrap();
    let unit = nominal.with_variability(&tol, seed);
    let tr = preflight::run_unit(
        &unit,
        &FaultLevels::from_array([args[0], args[1], args[2], args[3], args[4], args[5]]).unwrap(),
        5,
        &pf,
    )
    .unwrap();
    for (r, t) in &tr.ramps {
        if r.slope.abs() < 0.01 {
            continue;
        }
        let n = t.len();
        let start = t.com.iter().position(|c| *c != 0.0).unwrap_or(n);
        let last = t.com[n - 1].abs();
        let end = t.com.iter().position(|c| c.abs() >= last).unwrap_or(n);
        let hold: f64 = t.xs[start / 2..start].iter().sum::<f64>() / (start - start / 2) as f64;
        let k = (end - start) / 10;
        let means: Vec<String> = (0..10)
            .map(|j| {
                let s = &t.xs_true[start + j * k..start + (j + 1) * k];
                format!("{:.2}", (s.iter().sum::<f64>() / s.len() as f64 - hold) * 1e6)
            })
            .collect();
        let p: Vec<String> = (0..10)
            .map(|j| {
                let s = &t.p12[start + j * k..start + (j + 1) * k];
                format!("{:.2}", s.iter().sum::<f64>() / s.len() as f64 * 1e-6)
            })
            .collect();
        let v: Vec<String> = (0..10)
            .map(|j| {
                let a = start + j * k;
                let b = a + k;
                format!("{:.2}", (t.xj_true[b] - t.xj_true[a]) / (t.t[b] - t.t[a]) * 1e3)
            })
            .collect();
        println!(
            "slope {} supply {}: xs um {}\n   p12 MPa {}\n   vj mm/s {}",
            r.slope,
            r.supply,
            means.join(" "),
            p.join(" "),
            v.join(" ")
        );
    }
}
