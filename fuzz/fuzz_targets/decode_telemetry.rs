//! A telemetry batch from any peer: `decode` of the sender's form and of the receiver's view never panics, a
//! decoded batch re-encodes to bytes that decode to it again, and a view's samples read whole.
#![no_main]

use eha_proto::{decode, encode, TelemetryBatch, TelemetryBatchView};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(m) = decode::<TelemetryBatch>(data) {
        let bytes = encode(&m);
        let again = decode::<TelemetryBatch>(&bytes).expect("a decoded batch re-encodes to a valid one");
        assert_eq!(encode(&again), bytes);
    }
    if let Ok(v) = decode::<TelemetryBatchView<'_>>(data) {
        let n = v.samples.len();
        assert_eq!(v.samples.iter().count(), n);
        assert!(v.samples.get(n).is_none());
        let bytes = encode(&v);
        let again = decode::<TelemetryBatchView<'_>>(&bytes).expect("a decoded view re-encodes to a valid one");
        assert_eq!(encode(&again), bytes);
    }
});
