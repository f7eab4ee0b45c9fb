//! A maintenance command from any operator client: parsing and validation never panic.
#![no_main]

use eha_proto::{from_json, MaintenanceCommand, MAX_NOTE_BYTES};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(c) = from_json::<MaintenanceCommand>(data) {
        if let Ok(action) = c.validate() {
            assert_eq!(action.as_str(), c.action);
            assert!(c.note.as_ref().is_none_or(|n| n.len() <= MAX_NOTE_BYTES));
        }
    }
});
