//! The estimator's mean error by true level, per fault ([`LevelBias::measure`]): the bias that a trend over
//! successive checks reads as a change of rate. Two distributions of the levels: `calib` (every fault absent with
//! probability 0.4, else uniform: the calibration cases') and `monitor` ([`estimator::simulate_monitored_cases`]: one
//! to three faults uniform on [0, 1], the others absent or under 0.15, as a monitored unit goes through and as the
//! table the `eha` commands store beside the surrogate).
//!
//! `cargo run --release -p eha-lab --example bias_probe -- .eha-cache/estimator-<key>.json calib|monitor N SEED`
use eha_estimation::estimator::{self, Estimator, LevelBias, MonitoredCase, Surrogate};
use eha_estimation::preflight;
use eha_model::{Params, Preflight, Tolerances};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (path, mode) = (&args[1], args[2].as_str());
    let n: usize = args[3].parse().unwrap();
    let seed: u64 = args[4].parse().unwrap();
    let s: Surrogate = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let est = Estimator::new(s).unwrap();
    let (nominal, tol, pf) = (Params::nominal(), Tolerances::default(), Preflight::default());
    let expected = preflight::run_monitor(&nominal, &pf).unwrap();
    let cases: Vec<MonitoredCase> = match mode {
        "calib" => estimator::simulate_cases(&nominal, &tol, &pf, &expected, n, seed, 0.4, &|| ())
            .unwrap()
            .into_iter()
            .map(|case| MonitoredCase { growing: case.levels.map(|v| v > 0.0), case })
            .collect(),
        "monitor" => estimator::simulate_monitored_cases(&nominal, &tol, &pf, &expected, n, seed, &|| ()).unwrap(),
        other => panic!("mode `{other}`: calib or monitor"),
    };
    let bias = LevelBias::measure(&est, &cases).unwrap();
    println!("mean error (cases) by tenth of the true level, against the {}", bias.reference.as_str());
    for (d, f) in eha_model::Fault::ALL.iter().enumerate() {
        let row: Vec<String> = bias.mean[d].iter().zip(&bias.count[d]).map(|(m, c)| format!("{m:+.4}({c})")).collect();
        println!("{:17} {}", f.as_str(), row.join(" "));
    }
    println!("rms error by tenth");
    for (d, f) in eha_model::Fault::ALL.iter().enumerate() {
        let row: Vec<String> = bias.rms[d].iter().map(|r| format!("{r:.4}")).collect();
        println!("{:17} {}", f.as_str(), row.join(" "));
    }
}
