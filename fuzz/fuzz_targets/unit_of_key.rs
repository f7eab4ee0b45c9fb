//! The unit of a key expression a sample or query arrived on: `keys::unit_of` and `keys::unit_of_token` never panic,
//! and a unit they find is a valid unit id that the key's own builder gives back. The input is `prefix \0 key`
//! (no NUL: the default prefix `eha`).
#![no_main]

use eha_proto::keys;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(s) = std::str::from_utf8(data) else { return };
    let (prefix, key) = s.split_once('\0').unwrap_or((keys::DEFAULT_PREFIX, s));
    if let Ok(unit) = keys::unit_of(prefix, key) {
        assert!(keys::validate_unit("unit", &unit).is_ok());
        assert!(key.starts_with(&format!("{prefix}/{unit}")), "{unit} of {key}");
    }
    if let Ok(unit) = keys::unit_of_token(prefix, key) {
        assert!(keys::validate_unit("unit", &unit).is_ok());
        assert_eq!(keys::unit_token(prefix, &unit), key);
    }
});
