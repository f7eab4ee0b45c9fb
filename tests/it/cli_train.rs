//! `eha train` and the shipped estimator as a user runs them: the shipped file matches this build and is what the
//! default options load, an altered or damaged file is refused naming why, and a trained file identifies like a
//! fresh build (on a small plan, so that training takes seconds).

use crate::util::{eha, eha_ok, serial, shared_cache, small_estimator_args};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The shipped estimator in the repository.
fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/estimator.bin")
}

/// A path in the system's temporary folder, private to this run.
fn tmp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("eha-it-train-{}-{name}", std::process::id()))
}

fn s(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 temporary path")
}

/// Runs `eha`, asserts that it fails as an error (exit code 2: no panic, which exits 101) with nothing on stdout,
/// and returns stderr.
#[track_caller]
fn refused(args: &[&str]) -> String {
    let out = eha(args);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "eha {args:?} should fail with an error: {stderr}");
    assert!(out.stdout.is_empty(), "nothing on stdout when failing");
    stderr
}

/// The shipped file is what `eha train` builds from this build's inputs: header, checksums, and the reference unit
/// simulated anew. It fails when the physics, the preflight or the configuration changed without a retraining.
#[test]
fn the_shipped_estimator_matches_this_build() {
    let _serial = crate::util::serial();
    let out = eha(&["train", "--check", s(&shipped())]);
    assert!(
        out.status.success(),
        "models/estimator.bin does not match this build; retrain and commit it: \
         cargo run --release -p eha-cli -- train --out models/estimator.bin\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(stdout.contains("matches this build") && stdout.contains("6000 training"), "{stdout}");
}

/// The default options load the shipped estimator: no training, nothing written to the cache folder.
#[test]
fn the_default_options_load_the_shipped_estimator_without_training() {
    let _serial = serial();
    let cache = tmp("empty-cache");
    let _ = std::fs::remove_dir_all(&cache);
    let out = Command::new(env!("CARGO_BIN_EXE_eha"))
        .args(["identify", "--fault", "spool_friction=0.4", "--seed", "5", "--format", "json", "--quiet"])
        .args(["--cache-dir", s(&cache)])
        .env("RUST_LOG", "eha=info")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("estimator shipped with this build"), "{stderr}");
    assert!(!stderr.contains("training the estimator"), "{stderr}");
    assert!(!cache.exists(), "the shipped estimator needs no cache folder");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let level = v["estimate"]["spool_friction"]["level"].as_f64().unwrap();
    assert!((level - 0.4).abs() < 0.1, "spool friction 0.4 read {level}");
}

/// A header whose digest of an input differs from this build's is refused by `--check` and by `--estimator`, naming
/// the input and how to retrain.
#[test]
fn an_altered_header_is_refused_naming_the_input() {
    let _serial = crate::util::serial();
    let mut bytes = std::fs::read(shipped()).unwrap();
    // In the header, an input's name is followed by its digest: a length byte (16) and 16 hex digits.
    let name = b"configs/preflight.toml";
    let at = bytes.windows(name.len()).position(|w| w == name).expect("the header names the preflight") + name.len();
    assert_eq!(bytes[at], 16, "a digest of 16 hex digits follows the name");
    bytes[at + 1] = if bytes[at + 1] == b'0' { b'1' } else { b'0' };
    let altered = tmp("altered.bin");
    std::fs::write(&altered, &bytes).unwrap();
    let e = refused(&["train", "--check", s(&altered)]);
    assert!(e.contains("configs/preflight.toml") && e.contains("the file's:"), "{e}");
    assert!(e.contains(&format!("retrain it: eha train --out {}", s(&altered))), "{e}");
    // An explicit file of other inputs is an error, not a silent training.
    let e = refused(&["identify", "--fault", "torque_motor=0.5", "--estimator", s(&altered)]);
    assert!(e.contains("--estimator") && e.contains("configs/preflight.toml"), "{e}");
    let _ = std::fs::remove_file(&altered);
}

/// Truncated, damaged or foreign files are refused with an error saying what is wrong, never a panic.
#[test]
fn damaged_files_are_refused_with_a_clear_error() {
    let _serial = crate::util::serial();
    let bytes = std::fs::read(shipped()).unwrap();
    let n = bytes.len();
    let mut flipped = bytes.clone();
    flipped[n / 2] ^= 0x10;
    let mut newer = bytes.clone();
    newer[8] = 9;
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("empty", Vec::new(), "not an eha estimator file"),
        ("text", b"{\"format\": 22}".to_vec(), "not an eha estimator file"),
        ("magic only", bytes[..5].to_vec(), "truncated"),
        ("preamble only", bytes[..12].to_vec(), "truncated"),
        ("half a header", bytes[..100].to_vec(), "truncated"),
        ("half a body", bytes[..n / 2].to_vec(), "truncated"),
        ("one byte short", bytes[..n - 1].to_vec(), "truncated"),
        ("a flipped byte", flipped, "damaged body"),
        ("a newer format", newer, "estimator file format 9"),
    ];
    for (what, content, reason) in cases {
        let path = tmp(&format!("damaged-{}.bin", what.replace(' ', "-")));
        std::fs::write(&path, &content).unwrap();
        let e = refused(&["train", "--check", s(&path)]);
        assert!(e.contains(reason) && e.contains(s(&path)), "{what}: {e}");
        let e = refused(&["identify", "--estimator", s(&path)]);
        assert!(e.contains(reason) && e.contains("--estimator"), "{what}: {e}");
        let _ = std::fs::remove_file(&path);
    }
    let e = refused(&["train", "--check", s(&tmp("missing.bin"))]);
    assert!(e.contains("reading") && e.contains("missing.bin"), "{e}");
}

/// On a small plan: `eha train` writes a file that checks against its options (and names them against the
/// defaults), that identifies exactly as the estimator the cache path trains, and whose bytes are the cached
/// estimator's: training is deterministic, and a loaded estimator is the trained one.
#[test]
fn a_trained_file_identifies_like_a_fresh_build() {
    let _serial = serial();
    let small = small_estimator_args("240");
    let file = tmp("small.bin");
    let with = |base: &[&str]| -> Vec<String> { base.iter().chain(small.iter()).map(|a| a.to_string()).collect() };
    let run = |args: &[String]| eha_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let out = run(&with(&["train", "--out", s(&file)]));
    assert!(out.contains("wrote") && out.contains("240 training"), "{out}");
    let out = run(&with(&["train", "--check", s(&file)]));
    assert!(out.contains("matches this build"), "{out}");
    let e = refused(&["train", "--check", s(&file)]);
    assert!(
        e.contains("--training 6000 (the file's: 240)") && e.contains("--surrogate-degree 4 (the file's: 3)"),
        "{e}"
    );
    assert!(e.contains(&format!("retrain it: eha train --out {}", s(&file))), "{e}");

    // Three faults: no pair for the map method, whose maps this plan does not build.
    let id =
        ["identify", "--fault", "torque_motor=0.7", "--fault", "filter_clogging=0.4", "--fault", "spool_friction=0.2"];
    let id: Vec<&str> = id.into_iter().chain(["--seed", "4", "--format", "json"]).collect();
    let fresh: serde_json::Value = serde_json::from_str(&run(&with(&id))).unwrap();
    let mut loaded_args: Vec<&str> = id.clone();
    loaded_args.extend(["--estimator", s(&file), "--cache-dir", shared_cache()]);
    let loaded: serde_json::Value = serde_json::from_str(&eha_ok(&loaded_args)).unwrap();
    for field in ["estimate", "alerts", "alert", "reference"] {
        assert_eq!(fresh[field], loaded[field], "{field}");
    }
    let trained = std::fs::read(&file).unwrap();
    let cached: Vec<PathBuf> = std::fs::read_dir(shared_cache())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_str().unwrap().starts_with("estimator-"))
        .collect();
    assert!(
        cached.iter().any(|p| std::fs::read(p).unwrap() == trained),
        "the cached estimator of the same plan has the trained file's bytes ({cached:?})"
    );
    let _ = std::fs::remove_file(&file);
}
