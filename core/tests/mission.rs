//! Data-driven mission validation cases: a mission string in, the reported fields out.

use shoal_core::mission::{ChannelKind, Frame, Guidance, Law, PredictorKind, Role, Turns, EXAMPLE};
use shoal_core::Mission;

const BASE: &str = r#"
name = "t"
duration_s = 100.0
[[vehicle]]
id = "auv1"
role = "leader"
start = { e = 0.0, n = 0.0, heading_deg = 90.0 }
speed_mps = 1.5
waypoints = [[300.0, 0.0], [300.0, 400.0]]
[[vehicle]]
id = "auv2"
role = "follower"
leader = "auv1"
start = { e = -40.0, n = 0.0, heading_deg = 90.0 }
offset = { x = -20.0, y = -30.0 }
"#;

fn errors(text: &str) -> Vec<String> {
    match Mission::parse(text) {
        Ok(_) => Vec::new(),
        Err(e) => e.errors.iter().map(|e| e.to_string()).collect(),
    }
}

fn assert_error(text: &str, expected: &str) {
    let errs = errors(text);
    assert!(
        errs.iter().any(|e| e.contains(expected)),
        "expected an error containing {expected:?}, got {errs:#?}"
    );
}

#[test]
fn minimal_mission_gets_documented_defaults() {
    let m = Mission::parse(BASE).unwrap();
    assert_eq!(m.seed, 1);
    assert_eq!(m.sim.dt_s, 0.05);
    assert_eq!(m.sim.control_period_s, 0.1);
    assert_eq!(m.channel.kind, ChannelKind::Acoustic);
    assert_eq!(m.channel.period_s, 20.0);
    assert_eq!(m.channel.loss_rate, 0.03);
    assert_eq!(m.channel.mean_burst, 3.0);
    assert!(
        (m.channel.sound_speed_mps - 1465.9).abs() < 0.1,
        "{}",
        m.channel.sound_speed_mps
    );
    let Role::Follower(f) = &m.vehicles[1].role else {
        panic!()
    };
    assert_eq!(f.leader_index, 0);
    // shoal's own methods for a mission that names none.
    assert_eq!(f.predictor, PredictorKind::Mission);
    assert!(
        matches!(f.guidance, Guidance::Shoal { kp, ki, max_correction_mps }
        if (kp, ki, max_correction_mps) == (0.08, 0.001, 1.0))
    );
    let Role::Leader(l) = &m.vehicles[0].role else {
        panic!()
    };
    assert_eq!((l.turns, l.frame), (Turns::Formation, Frame::Path));
    assert_eq!(m.steps_per_control(), 2);
    assert_eq!(m.control_ticks(), 1000);
    assert_eq!(m.period_ticks(), 200);
}

#[test]
fn the_printed_example_is_a_valid_mission_of_defaults() {
    use shoal_core::mission::{defaults as d, MacKind};
    let m = Mission::parse(EXAMPLE).unwrap();
    // Every value the example writes out is the default `defaults` holds.
    assert_eq!(m.seed, d::SEED);
    assert_eq!(
        (m.sim.dt_s, m.sim.control_period_s, m.sim.current),
        (d::DT_S, d::CONTROL_PERIOD_S, (0.0, 0.0))
    );
    assert_eq!(m.sim.model_mismatch, d::MODEL_MISMATCH);
    assert_eq!(m.metrics.settle_s, d::SETTLE_S);
    let c = &m.channel;
    assert_eq!(c.kind, ChannelKind::Acoustic);
    assert_eq!(
        (c.period_s, c.water_temp_c, c.modem_delay_s, c.range_m),
        (d::PERIOD_S, d::WATER_TEMP_C, d::MODEM_DELAY_S, d::RANGE_M)
    );
    assert_eq!((c.loss_rate, c.mean_burst), (d::LOSS_RATE, d::MEAN_BURST));
    assert_eq!(
        (c.bit_rate_bps, c.preamble_s, c.bit_error_rate),
        (d::BIT_RATE_BPS, d::PREAMBLE_S, d::BIT_ERROR_RATE)
    );
    assert_eq!(
        c.sound_speed_mps,
        shoal_core::mission::marczak_sound_speed(d::WATER_TEMP_C)
    );
    assert_eq!(c.outages.len(), 1);
    assert_eq!((m.mac.kind, m.mac.guard_s), (MacKind::Tdma, d::GUARD_S));
    assert_eq!(
        (
            m.link.key_file.clone(),
            m.link.max_age_s,
            m.link.clock_skew_s
        ),
        (None, d::MAX_AGE_S, d::CLOCK_SKEW_S)
    );
    assert_eq!(m.vehicles.len(), 2);
    for v in &m.vehicles {
        assert_eq!(v.model, Default::default());
        assert_eq!(v.slot_offset_s, None);
        assert_eq!(v.navigation, Default::default());
    }
    let Role::Leader(l) = &m.vehicles[0].role else {
        panic!()
    };
    assert_eq!(l.arrival_radius_m, d::ARRIVAL_RADIUS_M);
    assert_eq!((l.turns, l.frame), (d::TURNS, d::FRAME));
    assert_eq!(m.vehicles[1].start.speed_mps, d::START_SPEED_MPS);
    let Role::Follower(f) = &m.vehicles[1].role else {
        panic!()
    };
    assert_eq!(
        f.guidance,
        Guidance::Shoal {
            kp: d::SHOAL_KP,
            ki: d::SHOAL_KI,
            max_correction_mps: d::SHOAL_MAX_CORRECTION_MPS
        }
    );
    assert_eq!(d::LAW, Law::Shoal);
    assert_eq!(f.predictor, d::PREDICTOR);
    assert_eq!(f.leader_timeout_s, d::LEADER_TIMEOUT_S);
}

#[test]
fn a_frame_that_does_not_fit_the_turns_or_the_predictor_is_refused() {
    // The paper's frame on formation arcs: the leader never reaches its waypoints.
    let paper_frame = BASE.replacen("waypoints =", "frame = \"paper\"\nwaypoints =", 1);
    assert_error(
        &paper_frame,
        "vehicle[0].frame: frame = \"paper\" is the bearing",
    );
    assert_error(&paper_frame, "turns = \"formation\" (the default)");
    // With waypoint turns the paper's frame is fine, but not under the mission
    // estimator (the default predictor), which places slots in the path frame.
    let waypoint = BASE.replacen(
        "waypoints =",
        "frame = \"paper\"\nturns = \"waypoint\"\nwaypoints =",
        1,
    );
    assert_error(&waypoint, "vehicle[1].role: predictor \"mission\" (the default) places slots in the path frame, and its top leader auv1 has frame = \"paper\"");
    let named = waypoint.replace(
        "offset = { x = -20.0, y = -30.0 }",
        "offset = { x = -20.0, y = -30.0 }\npredictor = \"dead-reckoning\"\nguidance = { law = \"paper\" }",
    );
    let m = Mission::parse(&named).unwrap();
    let Role::Leader(l) = &m.vehicles[0].role else {
        panic!()
    };
    assert_eq!((l.turns, l.frame), (Turns::Waypoint, Frame::Paper));
    assert_error(
        &BASE.replacen("waypoints =", "frame = \"north\"\nwaypoints =", 1),
        "vehicle[0].frame",
    );
}

#[test]
fn unknown_leader_is_named() {
    assert_error(
        &BASE.replace("leader = \"auv1\"", "leader = \"auv9\""),
        "vehicle[1].leader: no vehicle \"auv9\"",
    );
}

#[test]
fn misspelt_keys_are_reported_everywhere_at_once() {
    let text = BASE
        .replace("duration_s = 100.0", "duration_s = 100.0\nsede = 3")
        .replace("offset = { x", "ofset = { x");
    let errs = errors(&text);
    assert!(
        errs.iter().any(|e| e.starts_with("sede: unknown key")),
        "{errs:?}"
    );
    assert!(
        errs.iter()
            .any(|e| e.starts_with("vehicle[1].ofset: unknown key")),
        "{errs:?}"
    );
    assert!(
        errs.iter()
            .any(|e| e.starts_with("vehicle[1].offset: missing")),
        "{errs:?}"
    );
    assert_error(
        &format!("{BASE}[sim]\ndt = 0.1\n"),
        "sim.dt: unknown key (expected one of: dt_s, control_period_s, current, current_gradient, model_mismatch)",
    );
}

#[test]
fn leader_cycle_is_reported() {
    let text = format!(
        "{}\n[[vehicle]]\nid = \"auv3\"\nrole = \"follower\"\nleader = \"auv4\"\nstart = {{ e = 0.0, n = 0.0, heading_deg = 0.0 }}\noffset = {{ x = 1.0, y = 1.0 }}\n[[vehicle]]\nid = \"auv4\"\nrole = \"follower\"\nleader = \"auv3\"\nstart = {{ e = 0.0, n = 0.0, heading_deg = 0.0 }}\noffset = {{ x = 1.0, y = 1.0 }}\n",
        BASE
    );
    let errs = errors(&text);
    assert_eq!(
        errs,
        vec!["vehicle[2].leader: leader cycle: auv3 -> auv4 -> auv3".to_string()]
    );
    assert_error(
        &BASE.replace("leader = \"auv1\"", "leader = \"auv2\""),
        "vehicle[1].leader: a vehicle cannot lead itself",
    );
}

#[test]
fn non_positive_periods_and_steps() {
    assert_error(
        &format!("{BASE}[channel]\nperiod_s = -20.0\n"),
        "channel.period_s: must be positive, found -20",
    );
    assert_error(
        &format!("{BASE}[sim]\ndt_s = 0.0\n"),
        "sim.dt_s: must be positive",
    );
    assert_error(
        &format!("{BASE}[sim]\ncontrol_period_s = 0.075\n"),
        "sim.control_period_s: must be a whole multiple of sim.dt_s",
    );
    assert_error(
        &BASE.replace("duration_s = 100.0", "duration_s = 0"),
        "duration_s: must be positive",
    );
}

#[test]
fn roles_and_their_fields() {
    assert_error(
        &BASE.replace("leader = \"auv1\"\n", ""),
        "vehicle[1].leader: missing: a follower needs a leader",
    );
    assert_error(
        &BASE.replace(
            "waypoints = [[300.0, 0.0], [300.0, 400.0]]",
            "waypoints = []",
        ),
        "vehicle[0].waypoints: a leader needs at least one waypoint",
    );
    assert_error(
        &BASE.replace("waypoints = [[300.0, 0.0], [300.0, 400.0]]\n", ""),
        "vehicle[0].waypoints: missing",
    );
    assert_error(
        &BASE.replace(
            "waypoints = [[300.0, 0.0], [300.0, 400.0]]",
            "waypoints = [[300.0, 0.0], [1.0]]",
        ),
        "vehicle[0].waypoints[1]: expected [east, north]",
    );
    assert_error(
        &BASE.replace("role = \"leader\"", "role = \"boss\""),
        "vehicle[0].role: unknown role \"boss\"",
    );
    assert_error(
        &BASE.replace(
            "speed_mps = 1.5",
            "speed_mps = 1.5\noffset = { x = 1.0, y = 2.0 }",
        ),
        "vehicle[0].offset: only a follower has this field",
    );
}

#[test]
fn duplicate_ids_and_bad_ids() {
    assert_error(
        &BASE.replace("id = \"auv2\"", "id = \"auv1\""),
        "vehicle[1].id: duplicate id \"auv1\" (also vehicle[0])",
    );
    assert_error(
        &BASE.replace("id = \"auv2\"", "id = \"auv 2\""),
        "vehicle[1].id: \"auv 2\" must be",
    );
}

#[test]
fn unknown_law_and_predictor_names() {
    let text = BASE.replace(
        "offset = { x = -20.0, y = -30.0 }",
        "offset = { x = -20.0, y = -30.0 }\nguidance = { law = \"pure-pursuit\" }\npredictor = \"kalman\"",
    );
    let errs = errors(&text);
    assert!(
        errs.iter()
            .any(|e| e.starts_with("vehicle[1].guidance.law: unknown law \"pure-pursuit\"")),
        "{errs:?}"
    );
    assert!(
        errs.iter()
            .any(|e| e.starts_with("vehicle[1].predictor: unknown predictor \"kalman\"")),
        "{errs:?}"
    );
    let improved = BASE.replace(
        "offset = { x = -20.0, y = -30.0 }",
        "offset = { x = -20.0, y = -30.0 }\nguidance = { law = \"paper-improved\", lookahead_m = 3.0 }",
    );
    assert_error(&improved, "vehicle[1].guidance.lookahead_m: unknown key");
}

#[test]
fn wrong_types_name_what_was_expected() {
    assert_error(
        &BASE.replace("offset = { x = -20.0", "offset = { x = \"behind\""),
        "vehicle[1].offset.x: expected a number, found a string",
    );
    assert_error(
        &BASE.replace("name = \"t\"", "name = 3"),
        "name: expected a string, found an integer",
    );
    assert_error("name = [", "not valid TOML");
}

#[test]
fn unreachable_burst_loss_says_why() {
    assert_error(
        &format!("{BASE}[channel]\nloss_rate = 0.8\nmean_burst = 2.0\n"),
        "channel.mean_burst: loss_rate 0.8 needs bursts of at least 4.000 frames",
    );
    assert_error(
        &format!("{BASE}[channel]\nloss_rate = 1.0\n"),
        "channel.loss_rate: expected 0 <= loss_rate < 1",
    );
    assert_error(
        &format!("{BASE}[channel]\nmean_burst = 0.5\n"),
        "channel.mean_burst: expected at least 1",
    );
}

#[test]
fn outages_must_be_ordered_intervals() {
    assert_error(
        &format!("{BASE}[[channel.outage]]\nfrom_s = 100.0\nto_s = 60.0\n"),
        "channel.outage[0].to_s: must be after from_s (100)",
    );
}

#[test]
fn every_error_is_reported_not_only_the_first() {
    let text = BASE
        .replace("leader = \"auv1\"", "leader = \"auv9\"")
        .replace("speed_mps = 1.5", "speed_mps = -1.0")
        + "[channel]\nperiod_s = 0\n";
    let errs = errors(&text);
    assert_eq!(errs.len(), 3, "{errs:#?}");
}

#[test]
fn link_layer_fields_are_validated() {
    assert_error(
        &format!("{BASE}[mac]\nkind = \"aloha\"\n"),
        "mac.kind: unknown medium access \"aloha\" (expected \"tdma\" or \"poll\")",
    );
    assert_error(
        &format!("{BASE}[[channel.outage]]\nfrom_s = 1.0\nto_s = 2.0\nlink = \"auv1->auv7\"\n"),
        "channel.outage[0].link: no vehicle \"auv7\"",
    );
    assert_error(
        &format!("{BASE}[[channel.outage]]\nfrom_s = 1.0\nto_s = 2.0\nlink = \"auv1\"\n"),
        "channel.outage[0].link: expected \"src->dst\"",
    );
    assert_error(
        &BASE.replace("speed_mps = 1.5", "speed_mps = 1.5\nslot_offset_s = 25.0"),
        "vehicle[0].slot_offset_s: expected 0 <= slot_offset_s < channel.period_s (20)",
    );
    assert_error(
        &format!("{BASE}[link]\nmax_age_s = 0\n"),
        "link.max_age_s: must be positive",
    );
    // Upper bounds of the timing fields: the bound itself is valid, above it is not.
    for (field, max) in [("max_age_s", 3600.0), ("clock_skew_s", 60.0)] {
        assert!(Mission::parse(&format!("{BASE}[link]\n{field} = {max:.1}\n")).is_ok());
        assert_error(
            &format!("{BASE}[link]\n{field} = {:.1}\n", max + 1.0),
            &format!("link.{field}: must be at most {max}, found {}", max + 1.0),
        );
    }
    assert_error(
        &BASE.replace(
            "leader = \"auv1\"",
            "leader = \"auv1\"\nleader_timeout_s = 1e9",
        ),
        "leader_timeout_s: must be at most 3600, found 1000000000",
    );
    assert_error(
        &format!("{BASE}[link]\nkey = \"x\"\n"),
        "link.key: unknown key",
    );
    assert_error(
        &BASE.replace(
            "waypoints = [[300.0, 0.0], [300.0, 400.0]]",
            "waypoints = [[300.0, 0.0], [90000.0, 400.0]]",
        ),
        "vehicle[0].waypoints[1]: within 52000 m of the origin",
    );
    let m = Mission::parse(&format!(
        "{BASE}[mac]\nkind = \"poll\"\n[[channel.outage]]\nfrom_s = 1.0\nto_s = 2.0\nlink = \"auv1->auv2\"\n"
    ))
    .unwrap();
    assert_eq!(m.channel.outages[0].link, Some((0, 1)));
    assert!(m.channel.outages[0].covers(1.5, 0, 1));
    assert!(!m.channel.outages[0].covers(1.5, 1, 0));
    assert!((m.channel.airtime_s(23) - (0.1 + 184.0 / 6600.0)).abs() < 1e-12);
}

#[test]
fn timing_is_checked_against_the_codec_and_the_run() {
    assert_error(
        &format!("{BASE}[sim]\ndt_s = 0.001\ncontrol_period_s = 0.005\n"),
        "sim.control_period_s: at least 0.01 s",
    );
    assert_error(
        &format!("{BASE}[sim]\ndt_s = 1e-300\ncontrol_period_s = 1e-300\n"),
        "sim.control_period_s: at least 0.01 s",
    );
    assert_error(
        &(BASE.replace("duration_s = 100.0", "duration_s = 160000.0")
            + "[sim]\ndt_s = 0.001\ncontrol_period_s = 0.01\n"),
        "sim.dt_s: duration_s / dt_s is 160000000 steps",
    );
    assert_error(
        &format!("{BASE}[metrics]\nsettle_s = 100.0\n"),
        "metrics.settle_s: must be less than duration_s (100)",
    );
    assert_error(
        &format!("{BASE}[sim]\ncontrol_period_s = 200.0\ndt_s = 200.0\n"),
        "sim.control_period_s: must not exceed duration_s",
    );
    assert_error(
        &format!("{BASE}[channel]\nperiod_s = 20.05\n"),
        "channel.period_s: must be a whole multiple of sim.control_period_s",
    );
    assert_error(
        &BASE.replace(
            "speed_mps = 1.5",
            "speed_mps = 1.5\nmodel = { speed_max_mps = 12.0 }",
        ),
        "vehicle[0].model.speed_max_mps: at most 10.23 m/s",
    );
    assert_error(
        &format!(
            "{}[mac]\nkind = \"poll\"\n",
            BASE.replace("speed_mps = 1.5", "speed_mps = 1.5\nslot_offset_s = 1.0")
        ),
        "vehicle[0].slot_offset_s: with mac.kind = \"poll\" a leader has no slot",
    );
    assert_error(
        &BASE.replace("name = \"t\"", "name = \"a b\""),
        "name: \"a b\" must be 1 to 100 letters",
    );
    // The temperature range applies only when it sets the sound speed.
    assert!(Mission::parse(&format!(
        "{BASE}[channel]\nwater_temp_c = 60.0\nsound_speed_mps = 1500.0\n"
    ))
    .is_ok());
}

#[test]
fn the_plan_predictor_needs_a_leader_with_a_plan() {
    let ok = BASE.replace(
        "offset = { x = -20.0, y = -30.0 }",
        "offset = { x = -20.0, y = -30.0 }\npredictor = \"plan\"",
    );
    let m = Mission::parse(&ok).unwrap();
    let Role::Follower(f) = &m.vehicles[1].role else {
        panic!()
    };
    assert_eq!(f.predictor, PredictorKind::Plan);
    let chained = format!(
        "{BASE}[[vehicle]]\nid = \"auv3\"\nrole = \"follower\"\nleader = \"auv2\"\npredictor = \"plan\"\n\
         start = {{ e = 0.0, n = 0.0, heading_deg = 0.0 }}\noffset = {{ x = 1.0, y = 1.0 }}\n"
    );
    assert_error(
        &chained,
        "vehicle[2].predictor: \"plan\" follows a leader's waypoint plan, and auv2 is a follower",
    );
}

#[test]
fn every_enum_name_is_shown_in_the_example() {
    use shoal_core::mission::{Law, MacKind, RoleKind, Turns};
    let names = ChannelKind::NAMES
        .names
        .iter()
        .map(|n| n.0)
        .chain(MacKind::NAMES.names.iter().map(|n| n.0))
        .chain(RoleKind::NAMES.names.iter().map(|n| n.0))
        .chain(Law::NAMES.names.iter().map(|n| n.0))
        .chain(PredictorKind::NAMES.names.iter().map(|n| n.0))
        .chain(Turns::NAMES.names.iter().map(|n| n.0))
        .chain(
            shoal_core::mission::NavKind::NAMES
                .names
                .iter()
                .map(|n| n.0),
        );
    for n in names {
        assert!(
            EXAMPLE.contains(&format!("\"{n}\"")),
            "{n} is not in the example"
        );
    }
    assert_eq!(
        PredictorKind::NAMES.unknown("kalman"),
        "unknown predictor \"kalman\" (expected \"hold\", \"dead-reckoning\", \"plan\" or \"mission\")"
    );
    assert_eq!(PredictorKind::Plan.name(), "plan");
    assert_eq!(Law::NAMES.parse("paper-improved"), Some(Law::PaperImproved));
}

#[test]
fn shape_errors_carry_line_and_column_and_semantic_ones_do_not() {
    let text = BASE
        .replace("offset = { x = -20.0", "offset = { x = \"behind\"")
        .replace("speed_mps = 1.5", "speed_mps = -1.5\nsped = 2");
    let e = Mission::parse(&text).unwrap_err();
    let at = |path: &str| {
        e.errors
            .iter()
            .find(|f| f.path == path)
            .unwrap_or_else(|| panic!("{path}: {e}"))
            .at
            .map(|l| (l.line, l.column))
    };
    // Line 1 of BASE is empty: "sped" is on line 9, the offset on line 16.
    assert_eq!(at("vehicle[0].sped"), Some((9, 1)));
    assert_eq!(at("vehicle[1].offset.x"), Some((16, 16)));
    assert_eq!(at("vehicle[0].speed_mps"), None);
    let shown = e.with_file("m.toml");
    assert!(
        shown.contains("m.toml:9:1: vehicle[0].sped: unknown key"),
        "{shown}"
    );
    assert!(
        shown.contains("m.toml: vehicle[0].speed_mps: must be positive"),
        "{shown}"
    );
    let e = Mission::parse("name = \"t\"\nduration_s = [\n").unwrap_err();
    assert_eq!(e.errors.len(), 1);
    assert!(e.errors[0].at.is_some_and(|l| l.line >= 2), "{e:?}");
    assert!(e.with_file("m.toml").starts_with("m.toml:"), "{e}");
}

#[test]
fn an_origin_places_the_mission_on_the_globe_and_takes_latitude_longitude_points() {
    use shoal_core::geodesy::Origin;
    let o = Origin {
        lat_deg: 46.5,
        lon_deg: 6.63,
    };
    let text = BASE.replace(
        "waypoints = [[300.0, 0.0], [300.0, 400.0]]",
        "waypoints = [{ lat_deg = 46.5, lon_deg = 6.64 }, [300.0, 400.0]]",
    ) + "[origin]\nlat_deg = 46.5\nlon_deg = 6.63\n[safety]\ngeofence = [{ lat_deg = 46.49, lon_deg = 6.62 }, { lat_deg = 46.49, lon_deg = 6.66 }, [2000.0, 2000.0], [-2000.0, 2000.0]]\n";
    let m = Mission::parse(&text).unwrap();
    assert_eq!(m.origin, Some(o));
    let Role::Leader(l) = &m.vehicles[0].role else {
        panic!()
    };
    // 0.01 degrees of longitude east at 46.5 N: about 767 m.
    assert_eq!(l.waypoints[0], o.to_local(46.5, 6.64));
    assert!((l.waypoints[0].e - 767.0).abs() < 2.0 && l.waypoints[0].n.abs() < 0.1);
    assert_eq!(l.waypoints[1], shoal_core::Point::new(300.0, 400.0));
    let fence = m.safety.geofence.as_ref().unwrap();
    assert_eq!(fence[0], o.to_local(46.49, 6.62));
    // No origin, no latitude and longitude; bad values are named.
    let no_origin = BASE.replace(
        "waypoints = [[300.0, 0.0], [300.0, 400.0]]",
        "waypoints = [{ lat_deg = 46.5, lon_deg = 6.64 }]",
    );
    assert_error(
        &no_origin,
        "vehicle[0].waypoints[0]: a point in latitude and longitude needs the mission's [origin]",
    );
    assert_error(
        &(BASE.to_string() + "[origin]\nlat_deg = 95.0\nlon_deg = 6.63\n"),
        "origin.lat_deg: expected -85 to 85 degrees, found 95",
    );
    assert_error(
        &(BASE.to_string() + "[origin]\nlat_deg = 46.5\n"),
        "origin.lon_deg",
    );
    assert_error(
        &text.replace("lon_deg = 6.64 }", "lon = 6.64 }"),
        "vehicle[0].waypoints[0]: expected { lat_deg, lon_deg }",
    );
}

#[test]
fn ranging_and_clock_fields_have_their_defaults_and_are_validated() {
    let m = Mission::parse(BASE).unwrap();
    let c = &m.channel;
    assert_eq!(
        (c.sound_speed_error_mps, c.modem_delay_error_s),
        (3.0, 0.001)
    );
    assert!(c.ranging.enabled);
    assert_eq!(
        (c.ranging.jitter_sd_s, c.ranging.outlier_rate),
        (0.005, 0.05)
    );
    assert_eq!((m.clock.offset_sd_s, m.clock.drift_sd_ppm), (0.001, 1.0));
    assert_error(
        &format!("{BASE}[channel.ranging]\nenabled = \"yes\"\n"),
        "channel.ranging.enabled: expected true or false, found a string",
    );
    assert_error(
        &format!("{BASE}[channel.ranging]\njitter_sd_s = -0.1\n"),
        "channel.ranging.jitter_sd_s: must be zero or more",
    );
    assert_error(
        &format!("{BASE}[channel.ranging]\noutlier_rate = 0.9\n"),
        "channel.ranging.outlier_rate: expected 0 to 0.5, found 0.9",
    );
    assert_error(
        &format!("{BASE}[channel.ranging]\njiter_sd_s = 0.1\n"),
        "channel.ranging.jiter_sd_s: unknown key",
    );
    assert_error(
        &format!("{BASE}[channel]\nsound_speed_error_mps = 200.0\n"),
        "channel.sound_speed_error_mps: expected under a tenth of the sound speed",
    );
    assert_error(
        &format!("{BASE}[channel]\nmodem_delay_error_s = -0.5\n"),
        "channel.modem_delay_error_s: makes the true modem delay negative",
    );
    assert_error(
        &format!("{BASE}[clock]\ndrift_sd_ppm = -1\n"),
        "clock.drift_sd_ppm: must be zero or more",
    );
    assert_error(
        &format!("{BASE}[clock]\nofset_sd_s = 1\n"),
        "clock.ofset_sd_s: unknown key",
    );
}

#[test]
fn ranges_too_uncertain_for_the_spacing_are_warned_of_per_follower() {
    let file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/beyond-paper/lake-asv.toml"
    );
    let text = std::fs::read_to_string(file).unwrap();
    let with = |jitter: &str| {
        let t = text.replace(
            "[mac]",
            &format!("[channel.ranging]\njitter_sd_s = {jitter}\n\n[mac]"),
        );
        Mission::parse(&t).unwrap().ranging_warnings()
    };
    // 5 ms (lake-asv's own) and 10 ms: no warning; 20 ms (29.4 m of range at lake-asv's
    // sound speed) against the 42.4 m from asv1 of auv2 and auv3, but not auv4's 60 m.
    assert!(Mission::parse(&text).unwrap().ranging_warnings().is_empty());
    assert!(with("0.01").is_empty(), "{:?}", with("0.01"));
    let w = with("0.02");
    assert_eq!(w.len(), 2, "{w:?}");
    assert!(
        w[0].starts_with("auv2: its ranges' deviation (29.4 m, from channel.ranging.jitter_sd_s 0.02 s and the clocks) is more than half its planned 42.4 m to the nearest anchor"),
        "{}",
        w[0]
    );
    assert!(w[1].starts_with("auv3:"), "{}", w[1]);
    assert_eq!(with("0.03").len(), 3, "auv4 too at 30 ms");
    // With ranging off, nothing fuses and nothing is warned of.
    let off = text.replace(
        "[mac]",
        "[channel.ranging]\nenabled = false\njitter_sd_s = 0.02\n\n[mac]",
    );
    assert!(Mission::parse(&off).unwrap().ranging_warnings().is_empty());
}

#[test]
fn a_weave_needs_a_positive_amplitude_and_period_and_moves_the_slot_across_its_line() {
    let with = |w: &str| {
        BASE.replace(
            "offset = { x = -20.0, y = -30.0 }",
            &format!("offset = {{ x = -20.0, y = -30.0 }}\nweave = {w}"),
        )
    };
    let m = Mission::parse(&with("{ amplitude_m = 10.0, period_s = 90.0 }")).unwrap();
    let Role::Follower(f) = &m.vehicles[1].role else {
        panic!("auv2 follows")
    };
    let w = f.weave.expect("a weave");
    assert_eq!((w.amplitude_m, w.period_s), (10.0, 90.0));
    // A quarter period in: the whole amplitude, at right angles to the offset, so the
    // distance to the leader is about the same and the bearing turns.
    let (x, y) = w.offset_at(f.offset, 22.5);
    let moved = (x - f.offset.0, y - f.offset.1);
    assert!((moved.0.hypot(moved.1) - 10.0).abs() < 1e-9, "{moved:?}");
    assert!(
        (moved.0 * f.offset.0 + moved.1 * f.offset.1).abs() < 1e-9,
        "{moved:?}"
    );
    // Whole periods: back on the planned slot, moving at its fastest, 2 pi A / P.
    let (x, y) = w.offset_at(f.offset, 90.0);
    assert!((x - f.offset.0).abs() < 1e-9 && (y - f.offset.1).abs() < 1e-9);
    let (vx, vy) = w.velocity_at(f.offset, 90.0);
    assert!((vx.hypot(vy) - std::f64::consts::TAU * 10.0 / 90.0).abs() < 1e-9);
    // Without one, none.
    let Role::Follower(f) = &Mission::parse(BASE).unwrap().vehicles[1].role else {
        panic!("auv2 follows")
    };
    assert!(f.weave.is_none());
    assert_error(
        &with("{ amplitude_m = 0.0, period_s = 90.0 }"),
        "vehicle[1].weave.amplitude_m: must be positive",
    );
    assert_error(
        &with("{ amplitude_m = 10.0, period_s = -1.0 }"),
        "vehicle[1].weave.period_s: must be positive",
    );
    assert_error(&with("{ amplitude_m = 10.0 }"), "vehicle[1].weave.period_s");
    assert_error(
        &with("{ amplitude_m = 10.0, period_s = 90.0, phase = 1.0 }"),
        "vehicle[1].weave.phase",
    );
    assert_error(&with("3.0"), "vehicle[1].weave");
}

#[test]
fn without_an_anchor_a_follower_fuses_in_its_top_leaders_frame() {
    // Compass vehicles on an acoustic TDMA channel: ranges, and nothing that knows
    // where it truly is. A chain of three: both followers' frame is auv1's.
    let chain = BASE.to_string()
        + "[[vehicle]]\nid = \"auv3\"\nrole = \"follower\"\nleader = \"auv2\"\nstart = { e = -80.0, n = 0.0, heading_deg = 90.0 }\noffset = { x = -20.0, y = 30.0 }\n"
        + "[navigation]\nkind = \"compass\"\n[channel]\nkind = \"acoustic\"\n[mac]\nkind = \"tdma\"\n";
    let m = Mission::parse(&chain).unwrap();
    assert!(!m.has_anchor());
    assert_eq!(m.formation_frame(0), None, "the top leader is the frame");
    assert_eq!(
        (m.formation_frame(1), m.formation_frame(2)),
        (Some(0), Some(0))
    );
    assert!(!m.fuses_ranges(0) && m.fuses_ranges(1) && m.fuses_ranges(2));
    // A GPS on any vehicle is an anchor: the truth is the frame.
    let anchored = Mission::parse(&chain.replacen(
        "speed_mps = 1.5",
        "speed_mps = 1.5\nnavigation = { kind = \"gps\" }",
        1,
    ))
    .unwrap();
    assert!(anchored.has_anchor());
    assert_eq!(anchored.formation_frame(1), None);
    assert!(anchored.fuses_ranges(1) && anchored.fuses_ranges(2) && !anchored.fuses_ranges(0));
    // No ranges, no fusion, frame or not.
    let off = Mission::parse(&chain.replace(
        "kind = \"tdma\"",
        "kind = \"tdma\"\n[channel.ranging]\nenabled = false",
    ))
    .unwrap();
    assert!(!off.fuses_ranges(1));
}
