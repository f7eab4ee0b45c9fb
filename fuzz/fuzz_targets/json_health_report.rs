//! A health report from any peer (or the history store): parsing never panics, and a parsed report serialises to
//! JSON that parses to it again.
#![no_main]

use eha_proto::{from_json, to_json, HealthReport};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(r) = from_json::<HealthReport>(data) {
        assert_eq!(from_json::<HealthReport>(&to_json(&r)).as_ref(), Ok(&r));
    }
});
