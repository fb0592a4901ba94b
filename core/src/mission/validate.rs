//! Semantic checks: values against each other, across sections and vehicles, and
//! against the frame codec's limits ([`crate::wire`]). Each reports at the field's path
//! and none stops the others, so a mission's every problem is listed at once.

use std::collections::HashMap;

use crate::geometry::Point;
use crate::toml_read::{value_f64, Errors};

use super::parse::Fleet;
use super::schema::*;
use super::{MAX_COORD_M, MAX_DURATION_S, MAX_SPEED_MPS, MAX_STEPS, MAX_VEHICLES, TIME_RES_S};

/// A position the codec can carry without saturating.
pub(super) fn within_codec_range(path: String, p: Point, errs: &mut Errors) {
    if p.e.abs() > MAX_COORD_M || p.n.abs() > MAX_COORD_M {
        errs.push(
            path,
            format!("within {MAX_COORD_M} m of the origin (the frame codec's range)"),
        );
    }
}

/// A top speed the codec's speed field holds.
pub(super) fn codec_speed(path: String, v: f64, errs: &mut Errors) -> Option<f64> {
    codec_field(path, v, MAX_SPEED_MPS, "m/s", "speed", errs)
}

/// A depth rating the codec's depth field holds.
pub(super) fn codec_depth(path: String, v: f64, errs: &mut Errors) -> Option<f64> {
    codec_field(path, v, crate::wire::MAX_DEPTH_M, "m", "depth", errs)
}

/// `v` if it is at most `max` (`unit`), the largest the codec's `field` field holds.
fn codec_field(
    path: String,
    v: f64,
    max: f64,
    unit: &str,
    field: &str,
    errs: &mut Errors,
) -> Option<f64> {
    if v > max {
        errs.push(
            path,
            format!("at most {max} {unit} (the frame codec's {field} field), found {v}"),
        );
        return None;
    }
    Some(v)
}

/// Every vehicle's depth (its top leader's `depth_m` and the `z` offsets down its
/// chain): not above the surface and not below its own `model.max_depth_m`, reported at
/// the field that sets it.
pub(super) fn depths(m: &Mission, fleet: &Fleet, errs: &mut Errors) {
    for (i, v) in m.vehicles.iter().enumerate() {
        let depth = m.depth(i);
        let obj = &fleet.tables[i];
        let path = match &v.role {
            Role::Leader(_) => obj.at("depth_m"),
            Role::Follower(_) => format!("{}.z", obj.at("offset")),
        };
        if depth < 0.0 {
            errs.push(
                path,
                format!(
                    "puts {} {:.1} m above the surface (its leader's depth plus z); a slot must be at or below it",
                    v.id, -depth
                ),
            );
        } else if depth > v.model.max_depth_m {
            errs.push(
                path,
                format!(
                    "puts {} at {depth} m, below its model.max_depth_m ({} m)",
                    v.id, v.model.max_depth_m
                ),
            );
        }
    }
}

/// The mission's length against the codec's clock, the step counts and the periods.
pub(super) fn timing(
    duration_s: Option<f64>,
    sim: Option<&SimConfig>,
    metrics: Option<&MetricsConfig>,
    channel: Option<&ChannelConfig>,
    errs: &mut Errors,
) {
    let Some(d) = duration_s else {
        return;
    };
    if d > MAX_DURATION_S {
        errs.push(
            "duration_s",
            format!("at most {MAX_DURATION_S} s (the frame codec's time of fix), found {d}"),
        );
    }
    let Some(sim) = sim else {
        return;
    };
    let cp = sim.control_period_s;
    if cp < TIME_RES_S - 1e-12 {
        errs.push(
            "sim.control_period_s",
            format!("at least {TIME_RES_S} s (the frame codec's time resolution), found {cp}"),
        );
    } else if cp > d {
        errs.push(
            "sim.control_period_s",
            format!("must not exceed duration_s ({d}), found {cp}"),
        );
    } else if d / sim.dt_s > MAX_STEPS {
        errs.push(
            "sim.dt_s",
            format!(
                "duration_s / dt_s is {:.0} steps; at most {MAX_STEPS:.0}",
                d / sim.dt_s
            ),
        );
    }
    if let Some(mt) = metrics {
        if mt.settle_s >= d {
            errs.push(
                "metrics.settle_s",
                format!(
                    "must be less than duration_s ({d}), found {}: no sample would count",
                    mt.settle_s
                ),
            );
        }
    }
    if let Some(c) = channel {
        if c.kind == ChannelKind::Acoustic {
            let ratio = c.period_s / cp;
            if (ratio - ratio.round()).abs() > 1e-6 || ratio < 1.0 - 1e-9 {
                errs.push(
                    "channel.period_s",
                    format!(
                        "must be a whole multiple of sim.control_period_s ({cp}), found {}",
                        c.period_s
                    ),
                );
            }
        }
    }
}

/// Across vehicles: the fleet fits the id field, ids are unique, leader chains end at
/// a leader, the plan predictor has a plan to follow, and slots fit the medium access.
/// Reads the raw tables so it runs even when a vehicle had errors of its own.
pub(super) fn fleet(
    fleet: &Fleet,
    channel: Option<&ChannelConfig>,
    mac: Option<&MacConfig>,
    errs: &mut Errors,
) {
    let vobjs = &fleet.tables;
    let ids = &fleet.ids;
    if vobjs.len() > MAX_VEHICLES {
        errs.push(
            "vehicle",
            format!(
                "at most {MAX_VEHICLES} vehicles ({}-bit source ids on the wire), found {}",
                crate::wire::ID_BITS,
                vobjs.len()
            ),
        );
    }
    let mut seen: HashMap<&str, usize> = HashMap::new();
    for (i, id) in ids.iter().enumerate() {
        if let Some(id) = id {
            if let Some(first) = seen.insert(id, i) {
                errs.push(
                    vobjs[i].at("id"),
                    format!("duplicate id \"{id}\" (also vehicle[{first}])"),
                );
            }
        }
    }
    let leader_of: Vec<Option<usize>> = (0..vobjs.len()).map(|i| fleet.leader_of(i)).collect();
    for start in 0..vobjs.len() {
        let mut seen = vec![false; vobjs.len()];
        let mut i = start;
        while let Some(j) = leader_of[i] {
            if seen[i] {
                // Report the cycle once, at its lowest index.
                let mut cyc = vec![i];
                let mut k = j;
                while k != i {
                    cyc.push(k);
                    k = leader_of[k].expect("on the cycle");
                }
                if cyc.iter().min() == Some(&start) {
                    let names: Vec<String> = cyc
                        .iter()
                        .map(|&k| ids[k].unwrap_or("?").to_string())
                        .collect();
                    errs.push(
                        vobjs[start].at("leader"),
                        format!("leader cycle: {} -> {}", names.join(" -> "), names[0]),
                    );
                }
                break;
            }
            seen[i] = true;
            i = j;
        }
    }

    // The plan predictor follows a waypoint plan: only a top leader has one.
    for (i, v) in vobjs.iter().enumerate() {
        let predictor = v
            .table
            .get("predictor")
            .and_then(|p| p.as_str())
            .and_then(|p| PredictorKind::NAMES.parse(p));
        if predictor == Some(PredictorKind::Plan) {
            if let Some(j) = leader_of[i] {
                if leader_of[j].is_some() {
                    errs.push(
                        v.at("predictor"),
                        format!(
                            "\"{}\" follows a leader's waypoint plan, and {} is a follower; use \"{}\"",
                            PredictorKind::Plan.name(),
                            ids[j].unwrap_or("?"),
                            PredictorKind::DeadReckoning.name()
                        ),
                    );
                }
            }
        }
    }
    // The mission predictor places every slot in the top leader's path frame.
    for (i, v) in vobjs.iter().enumerate() {
        let Some(mut top) = leader_of[i] else {
            continue;
        };
        let mut hops = 0;
        while let Some(j) = leader_of[top] {
            top = j;
            hops += 1;
            if hops > vobjs.len() {
                break; // a cycle, reported above
            }
        }
        let predictor = match v.table.get("predictor").and_then(|p| p.as_str()) {
            Some(p) => PredictorKind::NAMES.parse(p),
            None => Some(super::defaults::PREDICTOR),
        };
        let frame = match vobjs[top].table.get("frame").and_then(|f| f.as_str()) {
            Some(f) => Frame::NAMES.parse(f),
            None => Some(super::defaults::FRAME),
        };
        if let (Some(PredictorKind::Mission), Some(f)) = (predictor, frame) {
            if f != Frame::Path {
                let named = if v.has("predictor") {
                    "".to_string()
                } else {
                    " (the default)".to_string()
                };
                errs.push(
                    if v.has("predictor") {
                        v.at("predictor")
                    } else {
                        v.at("role")
                    },
                    format!(
                        "predictor \"{}\"{named} places slots in the path frame, and its top leader {} has frame = \"{}\"; name another predictor or use frame = \"{}\"",
                        PredictorKind::Mission.name(),
                        ids[top].unwrap_or("?"),
                        f.name(),
                        Frame::Path.name()
                    ),
                );
            }
        }
    }
    if let Some(c) = channel {
        for v in vobjs {
            if let Some(off) = v.table.get("slot_offset_s").and_then(value_f64) {
                if !(0.0..c.period_s).contains(&off) {
                    errs.push(
                        v.at("slot_offset_s"),
                        format!(
                            "expected 0 <= slot_offset_s < channel.period_s ({}), found {off}",
                            c.period_s
                        ),
                    );
                }
            }
        }
    }
    if mac.is_some_and(|m| m.kind == MacKind::Poll) {
        for v in vobjs {
            let role = v
                .table
                .get("role")
                .and_then(|r| r.as_str())
                .and_then(|r| RoleKind::NAMES.parse(r));
            if v.has("slot_offset_s") && role == Some(RoleKind::Leader) {
                errs.push(
                    v.at("slot_offset_s"),
                    format!(
                        "with mac.kind = \"{}\" a leader has no slot: it answers when asked",
                        MacKind::Poll.name()
                    ),
                );
            }
        }
    }
}

/// Every leader waypoint lies inside the geofence.
pub(super) fn fence(
    safety: Option<&SafetyConfig>,
    vehicles: &[Option<Vehicle>],
    errs: &mut Errors,
) {
    let Some(poly) = safety.and_then(|s| s.geofence.as_deref()) else {
        return;
    };
    for (i, v) in vehicles.iter().enumerate() {
        if let Some(Vehicle {
            role: Role::Leader(l),
            ..
        }) = v
        {
            for (k, p) in l.waypoints.iter().enumerate() {
                if !crate::geometry::inside_polygon(poly, *p) {
                    errs.push(
                        format!("vehicle[{i}].waypoints[{k}]"),
                        format!(
                            "({}, {}) is outside safety.geofence: no vehicle may be sent out of it",
                            p.e, p.n
                        ),
                    );
                }
            }
        }
    }
}
