//! `eha sim`: output format, faults, models, and the rejection of bad arguments.

use crate::util::{eha_err, eha_ok, parse_csv};

#[test]
fn step_csv_has_the_documented_header_rate_and_settles() {
    let _serial = crate::util::serial();
    let out = eha_ok(&["sim", "--test", "step", "--duration", "0.3"]);
    let (header, rows) = parse_csv(&out);
    assert_eq!(&header[..5], ["t", "com", "cor", "xs", "xj"]);
    assert_eq!(rows.len(), 601, "0.3 s at the default 2000 Hz, plus t = 0");
    assert!((rows[1][0] - 0.0005).abs() < 1e-12);
    let last = rows.last().unwrap();
    assert!((last[1] - 0.005).abs() < 1e-12, "com is the 5 mm step");
    assert!((last[4] - 0.005).abs() < 30e-6, "xj settles on the command: {}", last[4]);
}

#[test]
fn faults_models_and_seeds_change_the_response() {
    let _serial = crate::util::serial();
    let base = eha_ok(&["sim", "--test", "ol-sine", "--duration", "0.4"]);
    let same = eha_ok(&["sim", "--test", "ol-sine", "--duration", "0.4"]);
    assert_eq!(base, same, "reproducible for a given seed");
    let seeded = eha_ok(&["sim", "--test", "ol-sine", "--duration", "0.4", "--seed", "3"]);
    assert_ne!(base, seeded, "the noise follows the seed");
    let faulty = eha_ok(&["sim", "--test", "ol-sine", "--duration", "0.4", "--fault", "torque_motor=1"]);
    let (_, a) = parse_csv(&base);
    let (_, b) = parse_csv(&faulty);
    let peak = |rows: &[Vec<f64>]| rows.iter().map(|r| r[3].abs()).fold(0.0, f64::max);
    assert!(peak(&b) < 0.6 * peak(&a), "torque-motor loss halves the spool motion");
    let monitor = eha_ok(&["sim", "--test", "step", "--model", "monitor", "--duration", "0.2", "--rate", "1000"]);
    let (header, rows) = parse_csv(&monitor);
    assert_eq!(header[0], "t");
    assert_eq!(rows.len(), 201);
}

#[test]
fn json_output_carries_columns_units_and_all_six_faults() {
    let _serial = crate::util::serial();
    let out =
        eha_ok(&["sim", "--test", "ol-step", "--duration", "0.05", "--format", "json", "--fault", "jack_friction=0.5"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["test"], "olstep");
    assert_eq!(v["faults"].as_object().unwrap().len(), 6);
    assert_eq!(v["faults"]["jack_friction"], 0.5);
    assert_eq!(v["units"]["xs"], "m");
    assert_eq!(v["columns"]["t"].as_array().unwrap().len(), 101);
    assert!(v["columns"]["cor"].as_array().unwrap().iter().skip(1).all(|c| c.as_f64() == Some(0.005)));
}

#[test]
fn bad_arguments_fail_with_a_message_naming_them() {
    let _serial = crate::util::serial();
    let e = eha_err(&["sim", "--fault", "spool_frction=0.5"]);
    assert!(e.contains("spool_frction"), "{e}");
    let e = eha_err(&["sim", "--fault", "jack_friction=1.5"]);
    assert!(e.contains("jack_friction") && e.contains("1.5"), "{e}");
    let e = eha_err(&["sim", "--fault", "jack_friction"]);
    assert!(e.contains("NAME=LEVEL"), "{e}");
    let e = eha_err(&["sim", "--duration", "0"]);
    assert!(e.contains("--duration"), "{e}");
    let e = eha_err(&["sim", "--duration", "-1"]);
    assert!(e.contains("--duration"), "{e}");
    let e = eha_err(&["sim", "--rate", "0"]);
    assert!(e.contains("--rate"), "{e}");
    let e = eha_err(&["sim", "--rate", "1e9"]);
    assert!(e.contains("--rate"), "{e}");
    let e = eha_err(&["sim", "--test", "sine", "--frequency", "-2"]);
    assert!(e.contains("--frequency"), "{e}");
    let e = eha_err(&["sim", "--test", "warp"]);
    assert!(e.contains("warp"), "{e}");
    let e = eha_err(&["sim", "--supply", "0"]);
    assert!(e.contains("--supply"), "{e}");
    let e = eha_err(&["sim", "--oil-temperature", "500"]);
    assert!(e.contains("--oil-temperature") && e.contains("oil_temperature_c"), "{e}");
}

/// Cold oil: the spool's and the jack's damping and the seals' friction rise with the viscosity (configs/
/// conditions.toml), and a 5 mm step at -40 degC is still short of the command 50 ms in, where at 40 degC it is done.
#[test]
fn a_step_in_cold_oil_is_slower() {
    let _serial = crate::util::serial();
    let at = |t: &str, when: f64| {
        let out = eha_ok(&["sim", "--test", "step", "--rate", "1000", "--oil-temperature", t, "--format", "json"]);
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        assert_eq!(v["conditions"]["oil_temperature_c"].as_f64().unwrap(), t.parse::<f64>().unwrap());
        let (ts, xj) = (v["columns"]["t"].as_array().unwrap(), v["columns"]["xj_true"].as_array().unwrap());
        let i = ts.iter().position(|x| x.as_f64().unwrap() >= when).unwrap();
        xj[i].as_f64().unwrap()
    };
    let (cold, warm) = (at("-40", 0.05), at("40", 0.05));
    assert!(warm > 4.9e-3 && cold < 0.8 * warm, "jack at 50 ms: {cold} m at -40 degC, {warm} m at 40 degC");
}

/// Orifice flow: at half the supply the valve passes 1/sqrt(2) of the flow per opening, so a ramp at the same speed
/// needs sqrt(2) times the spool opening.
#[test]
fn a_ramp_at_half_the_supply_needs_a_wider_spool_opening() {
    let _serial = crate::util::serial();
    let opening = |supply: &str| {
        let out = eha_ok(&[
            "sim",
            "--test",
            "ramp",
            "--slope",
            "0.012",
            "--amplitude",
            "0.006",
            "--duration",
            "0.6",
            "--supply",
            supply,
        ]);
        let (header, rows) = parse_csv(&out);
        let (t, xs) = (0, header.iter().position(|h| h == "xs_true").unwrap());
        let mid: Vec<f64> = rows.iter().filter(|r| r[t] > 0.25 && r[t] < 0.45).map(|r| r[xs]).collect();
        mid.iter().sum::<f64>() / mid.len() as f64
    };
    let ratio = opening("0.5") / opening("1");
    assert!((ratio - 2f64.sqrt()).abs() < 0.1, "opening at half supply over nominal: {ratio}");
}

#[test]
fn a_parameter_file_in_the_wrong_unit_is_rejected_by_field() {
    let _serial = crate::util::serial();
    let nominal = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/nominal.toml")).unwrap();
    let bad = nominal.replace("xjm = { value = 0.06, unit = \"m\"", "xjm = { value = 60, unit = \"mm\"");
    assert_ne!(bad, nominal);
    let path = std::env::temp_dir().join(format!("eha-bad-params-{}.toml", std::process::id()));
    std::fs::write(&path, bad).unwrap();
    let e = eha_err(&["sim", "--params", path.to_str().unwrap()]);
    std::fs::remove_file(&path).ok();
    assert!(e.contains("jack.xjm") && e.contains("mm"), "{e}");
}
