//! Every parser of the protocol on arbitrary input: bytes or text from any peer on the bus must give a value or an
//! error, never a panic. Deterministic (fixed seeds, no failure files) and bounded in cases.

use eha_proto::keys;
use eha_proto::{
    decode, encode, from_json, CheckRequest, FaultCommand, HealthReport, HistoryQuery, MaintenanceCommand, Sample,
    TelemetryBatch, TelemetryBatchView, FAULT_NAMES, PROTOCOL_VERSION,
};
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{Config, RngAlgorithm, RngSeed};
use serde_json::Value;

/// A deterministic configuration of `cases` cases.
fn config(cases: u32, seed: u64) -> Config {
    Config {
        cases,
        failure_persistence: None,
        rng_algorithm: RngAlgorithm::ChaCha,
        rng_seed: RngSeed::Fixed(seed),
        ..Config::with_cases(cases)
    }
}

fn bytes(max: usize) -> impl Strategy<Value = Vec<u8>> {
    proptest::collection::vec(any::<u8>(), 0..max)
}

/// Decodes `b` as every postcard message; a view that decodes is read whole.
fn decode_all(b: &[u8]) {
    let _ = decode::<CheckRequest>(b);
    if let Ok(m) = decode::<eha_proto::CheckConditions>(b) {
        assert!(m.conditions.oil_temperature_c.is_finite() && m.conditions.supply_ratio.is_finite());
    }
    if let Ok(m) = decode::<TelemetryBatch>(b) {
        assert_eq!(m.version, PROTOCOL_VERSION);
    }
    if let Ok(v) = decode::<TelemetryBatchView<'_>>(b) {
        let n = v.samples.len();
        assert_eq!(v.samples.iter().count(), n);
        assert!(v.samples.get(n).is_none());
        let _ = v.samples.iter().all(|s| s.is_finite());
    }
}

fn batch() -> impl Strategy<Value = TelemetryBatch> {
    let sample =
        proptest::array::uniform4(any::<f32>()).prop_map(|s| Sample { com: s[0], cor: s[1], xs: s[2], xj: s[3] });
    (
        ("[A-Za-z0-9_-]{0,12}", any::<u64>(), any::<u64>(), any::<u16>(), any::<u16>()),
        (any::<u32>(), any::<u32>(), any::<f64>(), any::<f64>()),
        proptest::collection::vec(sample, 0..24),
    )
        .prop_map(|((unit, check, cycle, segment, segments), (seq, batches, t0, dt), samples)| TelemetryBatch {
            version: PROTOCOL_VERSION,
            unit,
            check,
            cycle,
            conditions: eha_proto::Conditions {
                oil_temperature_c: if t0.is_finite() { t0 % 100.0 } else { 20.0 },
                supply_ratio: 0.9,
            },
            segment,
            segments,
            seq,
            batches,
            t0,
            dt,
            samples,
        })
}

/// One edit of an encoding.
#[derive(Debug, Clone)]
enum Mutation {
    Flip(Index, u8),
    Set(Index, u8),
    Insert(Index, u8),
    Delete(Index),
    Truncate(Index),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<Index>(), 0..8u8).prop_map(|(i, bit)| Mutation::Flip(i, bit)),
        (any::<Index>(), any::<u8>()).prop_map(|(i, b)| Mutation::Set(i, b)),
        (any::<Index>(), any::<u8>()).prop_map(|(i, b)| Mutation::Insert(i, b)),
        any::<Index>().prop_map(Mutation::Delete),
        any::<Index>().prop_map(Mutation::Truncate),
    ]
}

fn mutate(b: &mut Vec<u8>, m: &Mutation) {
    if b.is_empty() {
        if let Mutation::Insert(_, x) | Mutation::Set(_, x) = m {
            b.push(*x);
        }
        return;
    }
    match m {
        Mutation::Flip(i, bit) => {
            let i = i.index(b.len());
            b[i] ^= 1 << bit;
        }
        Mutation::Set(i, x) => {
            let i = i.index(b.len());
            b[i] = *x;
        }
        Mutation::Insert(i, x) => b.insert(i.index(b.len() + 1), *x),
        Mutation::Delete(i) => drop(b.remove(i.index(b.len()))),
        Mutation::Truncate(i) => b.truncate(i.index(b.len())),
    }
}

/// Strings that reach the fields' checks: the names and words of the payloads, and a few awkward ones.
fn word() -> impl Strategy<Value = String> {
    let names: Vec<String> = FAULT_NAMES
        .iter()
        .chain(&[
            "set",
            "growth",
            "action",
            "note",
            "repair",
            "replace",
            "unit",
            "check",
            "cycle",
            "time",
            "complete",
            "reason",
            "faults",
            "alerts",
            "health_index",
            "alert",
            "rul",
            "rul_reason",
            "precursors",
            "reference",
            "baseline_check",
            "life",
            "level",
            "low",
            "high",
            "cycles",
            "fault",
            "models",
            "nominal",
            "baseline",
            "population",
            "",
            "\u{0}",
            "é",
            "\u{1F600}",
        ])
        .map(|s| s.to_string())
        .collect();
    prop_oneof![3 => proptest::sample::select(names), 1 => "\\PC{0,12}", 1 => "[a-z_]{0,1100}"]
}

fn json_value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        any::<i64>().prop_map(Value::from),
        any::<u64>().prop_map(Value::from),
        any::<f64>().prop_map(Value::from),
        prop_oneof![Just(0.0), Just(1.0), Just(-0.0), Just(1.5), 0.0..1.0f64].prop_map(Value::from),
        word().prop_map(Value::String),
    ];
    leaf.prop_recursive(4, 48, 8, |inner| {
        prop_oneof![
            proptest::collection::vec(inner.clone(), 0..6).prop_map(Value::Array),
            proptest::collection::btree_map(word(), inner, 0..8).prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    })
}

/// JSON text: a structured value, the same cut short or with raw number text spliced in, or arbitrary text.
fn json_text() -> impl Strategy<Value = Vec<u8>> {
    let number = "[-+]?[0-9]{0,24}(\\.[0-9]{0,24})?([eE][-+]?[0-9]{0,4})?";
    prop_oneof![
        3 => json_value().prop_map(|v| serde_json::to_vec(&v).unwrap()),
        1 => (json_value(), any::<Index>()).prop_map(|(v, i)| {
            let mut b = serde_json::to_vec(&v).unwrap();
            b.truncate(i.index(b.len() + 1));
            b
        }),
        1 => (word(), number, word(), number).prop_map(|(a, x, b, y)| {
            format!(r#"{{"set": {{"{a}": {x}}}, "growth": {{"{b}": {y}}}}}"#).into_bytes()
        }),
        1 => (prop_oneof![Just("repair".to_owned()), Just("replace".to_owned()), word()], "\\PC{0,1010}").prop_map(|(a, n)| {
            serde_json::to_vec(&serde_json::json!({"action": a, "note": n})).unwrap()
        }),
        1 => bytes(256),
    ]
}

/// A valid health report's JSON value, for mutations that keep most of its shape.
fn report_value() -> Value {
    serde_json::json!({
        "unit": "u1", "check": 3, "cycle": 30, "time": "2026-12-15T10:00:00.000Z", "complete": true,
        "faults": {"torque_motor": {"level": 0.1, "low": 0.0, "high": 0.2}},
        "alerts": {"torque_motor": "nominal"}, "health_index": 0.9, "alert": "nominal",
        "rul": {"cycles": 41.0, "low": 22.5, "high": null, "fault": "torque_motor",
                "faults": {"torque_motor": {"cycles": 41.0, "low": 22.5, "high": null, "models": {"linear": 1.0}}}},
        "precursors": {"c_xs": 1.0}, "reference": "population", "baseline_check": 2, "life": 1
    })
}

/// Replaces the value at a path of `v` chosen by `path` (or removes it) with `with`.
fn graft(v: &mut Value, path: &[Index], with: Option<Value>) {
    let Some((i, rest)) = path.split_first() else {
        if let Some(w) = with {
            *v = w;
        }
        return;
    };
    match v {
        Value::Object(m) if !m.is_empty() => {
            let key = m.keys().nth(i.index(m.len())).unwrap().clone();
            if rest.is_empty() && with.is_none() {
                m.remove(&key);
            } else {
                graft(m.get_mut(&key).unwrap(), rest, with);
            }
        }
        Value::Array(a) if !a.is_empty() => {
            let n = a.len();
            graft(&mut a[i.index(n)], rest, with);
        }
        _ => {
            if let Some(w) = with {
                *v = w;
            }
        }
    }
}

proptest! {
    #![proptest_config(config(2000, 0x0EA5_0001))]

    #[test]
    fn arbitrary_bytes_never_panic_the_postcard_decoders(b in bytes(512)) {
        decode_all(&b);
    }

    #[test]
    fn arbitrary_bytes_never_panic_the_json_parsers_and_validators(b in bytes(512)) {
        if let Ok(c) = from_json::<FaultCommand>(&b) {
            let _ = c.validate();
        }
        if let Ok(c) = from_json::<MaintenanceCommand>(&b) {
            let _ = c.validate();
        }
        let _ = from_json::<HealthReport>(&b);
    }
}

proptest! {
    #![proptest_config(config(2000, 0x0EA5_0002))]

    #[test]
    fn mutated_encodings_never_panic_the_postcard_decoders(
        m in batch(), unit in "\\PC{0,16}", check in any::<u64>(),
        edits in proptest::collection::vec(mutation(), 1..8),
    ) {
        // The valid encodings decode to themselves (re-encoding gives the same bytes, NaN samples included).
        let mut b = encode(&m);
        prop_assert_eq!(encode(&decode::<TelemetryBatch>(&b).unwrap()), b.clone());
        prop_assert_eq!(encode(&decode::<TelemetryBatchView<'_>>(&b).unwrap()), b.clone());
        let mut c = encode(&CheckRequest::new(unit, check));
        prop_assert_eq!(encode(&decode::<CheckRequest>(&c).unwrap()), c.clone());
        for e in &edits {
            mutate(&mut b, e);
            mutate(&mut c, e);
        }
        decode_all(&b);
        decode_all(&c);
    }
}

proptest! {
    #![proptest_config(config(1500, 0x0EA5_0003))]

    #[test]
    fn json_shaped_payloads_never_panic_the_parsers_and_validators(b in json_text()) {
        match from_json::<FaultCommand>(&b) {
            Ok(c) => {
                // Validation accepts exactly the known names with levels in [0, 1].
                let ok = c.set.iter().chain(&c.growth).all(|(n, v)| FAULT_NAMES.contains(&n.as_str()) && (0.0..=1.0).contains(v));
                prop_assert_eq!(c.validate().is_ok(), ok);
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
        if let Ok(c) = from_json::<MaintenanceCommand>(&b) {
            let _ = c.validate();
        }
        let _ = from_json::<HealthReport>(&b);
    }

    #[test]
    fn mutated_health_reports_never_panic_the_parser(
        path in proptest::collection::vec(any::<Index>(), 0..5), with in proptest::option::of(json_value()),
    ) {
        let mut v = report_value();
        graft(&mut v, &path, with);
        let text = serde_json::to_vec(&v).unwrap();
        if let Ok(r) = from_json::<HealthReport>(&text) {
            // What parses serialises again and parses to the same report.
            prop_assert_eq!(from_json::<HealthReport>(&eha_proto::to_json(&r)).unwrap(), r);
        }
    }
}

/// A valid RFC 3339 time, written in one of the forms the parser accepts.
fn time() -> impl Strategy<Value = String> {
    "(19[7-9][0-9]|2[0-9]{3}|9999)-(0[1-9]|1[0-2])-(0[1-9]|1[0-9]|2[0-8])T([01][0-9]|2[0-3])(:|%3A)[0-5][0-9]:[0-5][0-9](\\.[0-9]{1,9})?(Z|[+-]0[0-9]:[0-5][0-9])?"
}

/// Selector parameters that reach every branch of the parser: mostly valid ones (a known key with a value of its
/// kind), some with an unknown key, a bad value or a bad escape.
fn parameters() -> impl Strategy<Value = String> {
    let valid = prop_oneof![
        (proptest::sample::select(vec!["from_check", "to_check", "last", "%6c%61st"]), any::<u64>())
            .prop_map(|(k, v)| format!("{k}={v}")),
        (proptest::sample::select(vec!["from_check", "to_check", "last"]), 0..20u64)
            .prop_map(|(k, v)| format!("{k}={v}")),
        (0..1200u64).prop_map(|v| format!("limit={v}")),
        (proptest::sample::select(vec!["since", "until"]), time()).prop_map(|(k, v)| format!("{k}={v}")),
    ];
    let key = proptest::sample::select(vec![
        "from_check",
        "to_check",
        "since",
        "until",
        "last",
        "limit",
        "x",
        "%",
        "%zz",
        "",
    ]);
    let value = prop_oneof![
        Just("18446744073709551616".to_owned()),
        Just("-1".to_owned()),
        Just("2026-02-30T00:00:00Z".to_owned()),
        Just("%e2%82".to_owned()),
        Just("%ff".to_owned()),
        Just("%3B".to_owned()),
        "\\PC{0,8}",
    ];
    let invalid = (key, proptest::option::of(value)).prop_map(|(k, v)| match v {
        Some(v) => format!("{k}={v}"),
        None => k.to_owned(),
    });
    proptest::collection::vec(prop_oneof![6 => valid, 1 => invalid], 0..5).prop_map(|parts| parts.join(";"))
}

proptest! {
    #![proptest_config(config(2000, 0x0EA5_0004))]

    #[test]
    fn history_queries_never_panic_and_what_parses_round_trips(
        s in prop_oneof![parameters(), any::<String>()], last_check in any::<u64>(),
    ) {
        if let Ok(q) = HistoryQuery::from_parameters(&s) {
            prop_assert_eq!(HistoryQuery::from_parameters(&q.to_parameters()), Ok(q.clone()));
            let _ = q.page_size();
            if let Some(next) = q.next_page(last_check) {
                prop_assert_eq!(HistoryQuery::from_parameters(&next.to_parameters()), Ok(next.clone()));
            }
        }
    }

    #[test]
    fn keys_of_any_text_never_panic_and_a_unit_found_is_valid(
        prefix in prop_oneof![Just("eha".to_owned()), Just(String::new()), "\\PC{0,6}"],
        key in prop_oneof![
            "\\PC{0,40}",
            "(eha|)/[A-Za-z0-9_*/-]{0,10}(/[a-z]{0,10}){0,3}",
            "eha/alive/unit/\\PC{0,10}",
            "eha/alive/unit/[A-Za-z0-9_-]{0,8}",
        ],
    ) {
        if let Ok(unit) = keys::unit_of(&prefix, &key) {
            prop_assert!(keys::validate_unit("unit", &unit).is_ok());
            let head = format!("{prefix}/{unit}");
            prop_assert!(key.starts_with(&head), "{} from {}", unit, key);
        }
        if let Ok(unit) = keys::unit_of_token(&prefix, &key) {
            prop_assert!(keys::validate_unit("unit", &unit).is_ok());
            prop_assert_eq!(keys::unit_token(&prefix, &unit), key.clone());
        }
        // A valid unit's keys give it back.
        if keys::validate_unit("unit", &key).is_ok() {
            prop_assert_eq!(keys::unit_of(&prefix, &keys::health(&prefix, &key)), Ok(key.clone()));
        }
    }
}
