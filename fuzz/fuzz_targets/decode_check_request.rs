//! A check request from any peer: `decode` never panics, and a decoded request re-encodes to bytes that decode to
//! it again.
#![no_main]

use eha_proto::{decode, encode, CheckRequest};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(m) = decode::<CheckRequest>(data) {
        let bytes = encode(&m);
        assert_eq!(decode::<CheckRequest>(&bytes).as_ref(), Ok(&m));
    }
});
