//! Helpers for running the `eha` binary.

use std::process::{Command, Output};

/// Runs `eha` with `args`, returning its output (never panics on a non-zero exit).
pub fn eha(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_eha")).args(args).output().expect("the eha binary runs")
}

/// Runs `eha` and asserts success, returning stdout.
#[track_caller]
pub fn eha_ok(args: &[&str]) -> String {
    let out = eha(args);
    assert!(out.status.success(), "eha {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// Runs `eha`, asserts failure and returns stderr.
#[track_caller]
pub fn eha_err(args: &[&str]) -> String {
    let out = eha(args);
    assert!(!out.status.success(), "eha {args:?} should fail");
    assert!(out.stdout.is_empty(), "nothing on stdout when failing");
    String::from_utf8(out.stderr).unwrap()
}

/// Parses the CSV printed by `eha sim` into its header and rows.
pub fn parse_csv(text: &str) -> (Vec<String>, Vec<Vec<f64>>) {
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(str::to_owned).collect();
    let rows = lines.map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    (header, rows)
}

/// Every system test runs one at a time: on a 2-core machine, a test that starts processes or zenoh sessions,
/// run beside another (even one that only scans the sources or simulates a unit for a few seconds), is starved of a
/// core (timers fire late, telemetry misses its check's timeout) and its failures say nothing about the product.
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The cache folder of this run of the tests: the tests that use the same small artefacts share them, so the first
/// to need one builds it and the others load it (both paths run). In the system's temporary folder, named by the
/// process id; emptied when first used, so a run never loads a previous build's artefacts.
pub fn shared_cache() -> &'static str {
    static DIR: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("eha-it-cache-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir.to_str().expect("a UTF-8 temporary folder").to_owned()
    })
}

/// The artefact options that keep a test's estimator small (seconds to build): `training` training preflights (240,
/// or 600 for the baseline-relative model), 40 calibration, 40 bias-table and 40 cross-talk units, degree 3, in the
/// run's [`shared_cache`], no progress bars.
pub fn small_estimator_args(training: &str) -> [&str; 13] {
    [
        "--cache-dir",
        shared_cache(),
        "--training",
        training,
        "--calibration",
        "40",
        "--bias-cases",
        "40",
        "--cross-talk-cases",
        "40",
        // The default (degree 4) needs thousands of training preflights.
        "--surrogate-degree",
        "3",
        "--quiet",
    ]
}
