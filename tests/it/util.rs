//! Helpers for running the `eha` binary.

use std::io::Read;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Runs `eha` with `args`, returning its output (never panics on a non-zero exit), within 20 minutes (the longest
/// command a test runs is a small campaign; a command that hangs fails the test instead of hanging it).
pub fn eha(args: &[&str]) -> Output {
    eha_within(args, Duration::from_secs(20 * 60))
}

/// Runs `eha` with `args`, returning its output; a run longer than `limit` is killed and fails the test, naming the
/// command.
#[track_caller]
pub fn eha_within(args: &[&str], limit: Duration) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_eha"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the eha binary runs");
    // Both pipes are drained as the command writes (a full pipe would block it).
    let drain = |mut r: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut buf = Vec::new();
            let _ = r.read_to_end(&mut buf);
            buf
        })
    };
    let out = drain(Box::new(child.stdout.take().unwrap()));
    let err = drain(Box::new(child.stderr.take().unwrap()));
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().expect("waiting for eha") {
            break status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("eha {args:?} still running after {limit:?}: killed");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Output { status, stdout: out.join().unwrap(), stderr: err.join().unwrap() }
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
///
/// The estimator of these options is trained into the cache the first time they are asked for, here, before the
/// caller starts anything it times: a test's time limits are then those of a run that loads its estimator,
/// whichever test of the run asks first (a first training takes minutes on a loaded 2-core machine in a debug build).
pub fn small_estimator_args(training: &str) -> [&str; 15] {
    let args = small_args(training);
    static TRAINED: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());
    let mut trained = TRAINED.lock().unwrap_or_else(|e| e.into_inner());
    if !trained.iter().any(|t| t == training) {
        // One identification trains the estimator of these options and caches it (no maps: one fault, no pair).
        let warm = ["identify", "--fault", "torque_motor=0.1", "--format", "json"];
        let out = eha(&[&warm[..], &args[..]].concat());
        assert!(out.status.success(), "training the small estimator: {}", String::from_utf8_lossy(&out.stderr));
        trained.push(training.to_owned());
    }
    args
}

fn small_args(training: &str) -> [&str; 15] {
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
        // No conditions' model: the tests that need one use the shipped estimator.
        "--condition-cases",
        "0",
        "--quiet",
    ]
}
