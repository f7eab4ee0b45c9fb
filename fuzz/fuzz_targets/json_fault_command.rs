//! A fault command from any operator client: parsing and validation never panic, and validation accepts exactly
//! the known fault names with values in [0, 1].
#![no_main]

use eha_proto::{from_json, FaultCommand, FAULT_NAMES};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(c) = from_json::<FaultCommand>(data) {
        let ok =
            c.set.iter().chain(&c.growth).all(|(n, v)| FAULT_NAMES.contains(&n.as_str()) && (0.0..=1.0).contains(v));
        assert_eq!(c.validate().is_ok(), ok);
    }
});
