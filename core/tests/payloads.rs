//! Fuzzing the bus boundary: every JSON payload a process takes from Zenoh goes through
//! `topics::parse_payload`, then through its conversion into the cores' types. Random
//! bytes, and valid payloads with any field set to any value (numbers, extremes, NaN as
//! it cannot be written in JSON, nulls, strings, nesting), must never panic anywhere on
//! that path. `PROPTEST_CASES` sets the number of cases (CI runs proptest's default,
//! 256 per property); a long run: `PROPTEST_CASES=200000 cargo test --release -p
//! shoal-core --test payloads`.

use proptest::prelude::*;
use serde_json::{json, Value};
use shoal_core::bus::Batch;
use shoal_core::topics::{
    parse_payload, AbortRequestMsg, AcousticMsg, FormationMsg, NavMsg, ReceivedMsg, SetpointMsg,
    StateMsg,
};
use shoal_core::Point;

/// Parses `bytes` as every payload type of the bus and converts what parses, as the
/// shells do.
fn take(bytes: &[u8]) {
    if let Some(n) = parse_payload::<NavMsg>(bytes) {
        let _ = n.to_nav();
    }
    if let Some(s) = parse_payload::<SetpointMsg>(bytes) {
        let sp = s.to_setpoint(5.0, Point::new(0.0, 0.0));
        let _ = SetpointMsg::from(&sp);
    }
    let _ = parse_payload::<FormationMsg>(bytes);
    if let Some(s) = parse_payload::<StateMsg>(bytes) {
        let _ = s.to_state(0);
    }
    let _ = parse_payload::<AcousticMsg>(bytes);
    if let Some(b) = parse_payload::<Batch<StateMsg>>(bytes) {
        for s in &b.items {
            let _ = s.to_state(31);
        }
    }
    if let Some(b) = parse_payload::<ReceivedMsg>(bytes) {
        for s in &b.items {
            let _ = s.to_state(31);
        }
    }
    let _ = parse_payload::<AbortRequestMsg>(bytes);
    let _ = parse_payload::<Batch<AcousticMsg>>(bytes);
    let _ = parse_payload::<Batch<Value>>(bytes);
}

/// Any JSON value a field might be given.
fn any_value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        any::<i64>().prop_map(|i| json!(i)),
        any::<u64>().prop_map(|u| json!(u)),
        any::<f64>().prop_map(|f| json!(f)),
        prop_oneof![Just(1e308), Just(-1e308), Just(5e-324), Just(0.0)].prop_map(|f| json!(f)),
        ".{0,12}".prop_map(Value::String),
    ];
    leaf.prop_recursive(2, 8, 4, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..4).prop_map(Value::Array),
            prop::collection::vec(("[a-z_]{1,8}", inner), 0..4)
                .prop_map(|kv| Value::Object(kv.into_iter().collect())),
        ]
    })
}

/// A valid example of every payload.
fn examples() -> Vec<Value> {
    let state = json!({"src": "auv1", "seq": 3, "t_fix_s": 1.0, "e_m": 2.0, "n_m": 3.0,
        "heading_deg": 90.0, "speed_mps": 1.5, "frame_deg": 90.0});
    let frame = json!({"t_s": 1.0, "src": "auv1", "dst": null, "kind": "state", "seq": 1,
        "slot": 0, "hex": "00ff"});
    vec![
        json!({"t_s": 1.0, "e_m": 2.0, "n_m": 3.0, "heading_deg": 90.0, "speed_mps": 1.5}),
        json!({"t_s": 1.0, "heading_deg": 90.0, "speed_mps": 1.5, "mode": "hold",
            "hold_e_m": 1.0, "hold_n_m": 2.0, "valid_until_s": 6.0}),
        json!({"t_s": 1.0, "leader": "auv1", "ex_m": 0.5, "ey_m": null,
            "estimate_age_s": 2.0, "lost": false}),
        state.clone(),
        frame.clone(),
        json!({"tick": 7, "items": [state.clone()]}),
        json!({"tick": 7, "items": [state], "abort": {"t_s": 300.0, "origin": "auv1"}}),
        json!({"tick": 7, "items": [frame]}),
        json!({"t_s": 300.0, "reason": "operator"}),
        json!({"t_s": 1.0, "e_m": 2.0, "n_m": 3.0, "heading_deg": 90.0, "speed_mps": 1.5,
            "lat_deg": 46.45, "lon_deg": 6.55}),
        json!({"t_s": 1.0, "leader": "auv1", "ex_m": 0.5, "ey_m": 0.25,
            "estimate_age_s": 2.0, "estimate_sd_m": 1.5, "lost": false}),
    ]
}

proptest! {
    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
        take(&bytes);
    }

    #[test]
    fn any_field_of_a_valid_payload_set_to_any_value_never_panics(
        which in 0usize..9,
        field in 0usize..9,
        value in any_value(),
    ) {
        let mut v = examples()[which].clone();
        let obj = v.as_object_mut().unwrap();
        let key = obj.keys().nth(field % obj.len()).unwrap().clone();
        obj.insert(key, value);
        take(serde_json::to_string(&v).unwrap().as_bytes());
    }
}

#[test]
fn every_example_parses_as_its_type() {
    let e = examples();
    let b = |v: &Value| serde_json::to_vec(v).unwrap();
    assert!(parse_payload::<NavMsg>(&b(&e[0])).is_some());
    assert!(parse_payload::<SetpointMsg>(&b(&e[1])).is_some());
    assert!(parse_payload::<FormationMsg>(&b(&e[2])).is_some());
    assert!(parse_payload::<StateMsg>(&b(&e[3])).is_some());
    assert!(parse_payload::<AcousticMsg>(&b(&e[4])).is_some());
    assert!(parse_payload::<Batch<StateMsg>>(&b(&e[5])).is_some());
    // `received`, with and without the abort its gateway took.
    assert!(parse_payload::<ReceivedMsg>(&b(&e[5])).is_some_and(|r| r.abort.is_none()));
    assert!(parse_payload::<ReceivedMsg>(&b(&e[6])).is_some_and(|r| r.abort.is_some()));
    assert!(parse_payload::<Batch<AcousticMsg>>(&b(&e[7])).is_some());
    assert!(parse_payload::<AbortRequestMsg>(&b(&e[8])).is_some());
    // With an [origin], navigation says where it is on the globe; with the mission
    // estimator, the report says how sure it is.
    let nav = parse_payload::<NavMsg>(&b(&e[9])).unwrap();
    assert_eq!((nav.lat_deg, nav.lon_deg), (Some(46.45), Some(6.55)));
    let f = parse_payload::<FormationMsg>(&b(&e[10])).unwrap();
    assert_eq!(f.estimate_sd_m, Some(1.5));
    // Any JSON object is an abort request (the fields are only logged).
    assert_eq!(
        parse_payload::<AbortRequestMsg>(b"{}"),
        Some(AbortRequestMsg::default())
    );
}
