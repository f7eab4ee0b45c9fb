//! Golden wire-format tests (a failure means a protocol bump, not a vector edit) and round-trip properties.

use crate::*;
use proptest::prelude::*;

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

#[test]
fn check_request_bytes_are_pinned() {
    let b = encode(&CheckRequest::new("u1", 17));
    // version 1 | string of 2 bytes "u1" | check 17 (varint)
    assert_eq!(hex(&b), "01027531".to_owned() + "11");
}

#[test]
fn telemetry_batch_bytes_are_pinned() {
    let m = TelemetryBatch {
        version: PROTOCOL_VERSION,
        unit: "u1".into(),
        check: 3,
        cycle: 300,
        segment: 1,
        segments: 7,
        seq: 2,
        batches: 4,
        t0: 0.5,
        dt: 0.0005,
        samples: vec![Sample { com: 0.005, cor: -0.1, xs: 1e-4, xj: 0.0 }],
    };
    assert_eq!(
        hex(&encode(&m)),
        // version 1 | "u1" | check 3 | cycle 300 | segment 1 of 7 | batch 2 of 4 | t0 0.5 | dt 5e-4 | 1 sample
        // (com 0.005, cor -0.1, xs 1e-4, xj 0; f32 little-endian)
        "01027531".to_owned()
            + "03"
            + "ac02"
            + "0107"
            + "0204"
            + "000000000000e03f"
            + "fca9f1d24d62403f"
            + "01"
            + "0ad7a33b"
            + "cdccccbd"
            + "17b7d138"
            + "00000000"
    );
}

#[test]
fn decode_rejects_trailing_bytes_other_versions_and_garbage() {
    let mut b = encode(&CheckRequest::new("u1", 1));
    b.push(0);
    assert!(matches!(decode::<CheckRequest>(&b), Err(ProtoError::TrailingBytes { rest: 1, .. })));
    let mut m = CheckRequest::new("u1", 1);
    m.version = 99;
    assert!(matches!(decode::<CheckRequest>(&encode(&m)), Err(ProtoError::Version { found: 99, .. })));
    assert!(matches!(decode::<TelemetryBatch>(&[0xff, 0xff, 0xff]), Err(ProtoError::Malformed(_))));
}

#[test]
fn fault_command_json_is_validated_by_field() {
    let c: FaultCommand = from_json(br#"{"set": {"torque_motor": 0.4}, "growth": {"jack_friction": 0.01}}"#).unwrap();
    c.validate().unwrap();
    let c: FaultCommand = from_json(br#"{"set": {"torque": 0.4}}"#).unwrap();
    assert!(matches!(c.validate(), Err(ProtoError::Invalid { field, .. }) if field == "set.torque"));
    let c: FaultCommand = from_json(br#"{"growth": {"torque_motor": 1.5}}"#).unwrap();
    assert!(matches!(c.validate(), Err(ProtoError::Invalid { field, .. }) if field == "growth.torque_motor"));
    assert!(matches!(from_json::<FaultCommand>(br#"{"sett": {}}"#), Err(ProtoError::Json(_))));
    assert!(matches!(from_json::<FaultCommand>(b"not json"), Err(ProtoError::Json(_))));
}

#[test]
fn keys_and_units() {
    assert_eq!(keys::telemetry("eha", "u1", keys::Source::Plant), "eha/u1/telemetry/plant");
    assert_eq!(keys::unit_of("eha", "eha/u7/health").unwrap(), "u7");
    assert!(keys::unit_of("eha", "other/u7/health").is_err());
    assert!(keys::validate_id("unit", "u*").is_err());
    assert!(keys::validate_id("unit", "").is_err());
}

proptest! {
    #[test]
    fn telemetry_round_trips(unit in "[a-z0-9_-]{1,8}", check in any::<u64>(), seq in any::<u32>(),
                             samples in proptest::collection::vec(proptest::array::uniform4(-1.0f32..1.0), 0..64)) {
        let m = TelemetryBatch {
            version: PROTOCOL_VERSION, unit, check, cycle: check / 2, segment: 3, segments: 7, seq, batches: seq,
            t0: 1.25, dt: 5e-4,
            samples: samples.iter().map(|s| Sample { com: s[0], cor: s[1], xs: s[2], xj: s[3] }).collect(),
        };
        prop_assert_eq!(decode::<TelemetryBatch>(&encode(&m)).unwrap(), m);
    }

    #[test]
    fn check_request_round_trips(unit in "[A-Za-z0-9_-]{1,12}", check in any::<u64>()) {
        let m = CheckRequest::new(unit, check);
        prop_assert_eq!(decode::<CheckRequest>(&encode(&m)).unwrap(), m);
    }
}
