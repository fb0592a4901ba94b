//! Fields a valid mission sets that change nothing, for a warning (`shoal check`,
//! `shoal sim`): a navigation spread of a kind no vehicle flies, a `leader_timeout_s`
//! that the `mission` predictor never reads, ranging settings on a channel that gives
//! no ranges. They are not errors (a file may keep them for a kind it switches to), but
//! a reader of the file would think they act.

use super::schema::{ChannelKind, MacKind, Mission, NavKind, PredictorKind, Role};

/// The `navigation` fields that act with `kind` (`kind` itself always does).
fn acts(kind: NavKind, field: &str) -> bool {
    let heading = field.starts_with("heading_") || field == "start_fix_sd_m";
    let log = matches!(
        field,
        "speed_scale_sd" | "speed_noise_sd_mps" | "current_sd_mps"
    );
    match kind {
        NavKind::Perfect => false,
        NavKind::Compass => heading || log,
        NavKind::Dvl => heading || field.starts_with("dvl_"),
        NavKind::Gps => heading || log || field.starts_with("gps_"),
    }
}

/// Every field of mission text `text` (which parsed as `m`) that is set but has no
/// effect, as a warning naming it.
pub fn inert_fields(text: &str, m: &Mission) -> Vec<String> {
    let Ok(doc) = text.parse::<toml::Table>() else {
        return Vec::new();
    };
    let mut out = Vec::new();
    // Ranges come only from an acoustic TDMA channel's state frames.
    let ranging = doc
        .get("channel")
        .and_then(|c| c.as_table())
        .and_then(|c| c.get("ranging"))
        .and_then(|r| r.as_table());
    if let Some(r) = ranging.filter(|_| !m.gives_ranges()) {
        let why = if m.channel.kind == ChannelKind::Ideal {
            "an ideal channel has no travel time"
        } else if m.mac.kind == MacKind::Poll {
            "poll answers leave at no fixed instant, so they give no ranges"
        } else {
            "channel.ranging.enabled is false"
        };
        for field in r.keys().filter(|f| f.as_str() != "enabled") {
            out.push(format!(
                "channel.ranging.{field} is set but has no effect: {why}"
            ));
        }
    }
    let kinds: Vec<NavKind> = m.vehicles.iter().map(|v| v.navigation.kind).collect();
    let kind_names = |ks: &[NavKind]| {
        let mut names: Vec<&str> = ks.iter().map(|k| k.name()).collect();
        names.sort();
        names.dedup();
        names.join("\", \"")
    };
    if let Some(nav) = doc.get("navigation").and_then(|v| v.as_table()) {
        for field in nav.keys().filter(|f| f.as_str() != "kind") {
            // A mission-wide field acts if it acts for any vehicle that does not set
            // it itself.
            let heeded = m.vehicles.iter().enumerate().any(|(i, v)| {
                let own = vehicle_nav(&doc, i).is_some_and(|t| t.contains_key(field));
                !own && acts(v.navigation.kind, field)
            });
            if !heeded {
                out.push(format!(
                    "navigation.{field} is set but has no effect: the vehicles' navigation is \"{}\"",
                    kind_names(&kinds)
                ));
            }
        }
    }
    for (i, v) in m.vehicles.iter().enumerate() {
        if let Some(nav) = vehicle_nav(&doc, i) {
            for field in nav.keys().filter(|f| f.as_str() != "kind") {
                if !acts(v.navigation.kind, field) {
                    out.push(format!(
                        "vehicle[{i}].navigation.{field} is set but has no effect with kind \"{}\" ({})",
                        v.navigation.kind.name(),
                        v.id
                    ));
                }
            }
        }
        if let Role::Follower(f) = &v.role {
            let set = vehicle(&doc, i).is_some_and(|t| t.contains_key("leader_timeout_s"));
            if set && f.predictor == PredictorKind::Mission {
                out.push(format!(
                    "vehicle[{i}].leader_timeout_s is set but has no effect with the \"mission\" predictor ({}: it is lost once its estimate is too uncertain to hold a slot by, whatever the time since a state)",
                    v.id
                ));
            }
            if f.weave.is_some() && !m.fuses_ranges(i) {
                out.push(format!(
                    "vehicle[{i}].weave is set but has no effect on {}'s navigation: it fuses no ranges (it needs a compass or DVL navigation, ranges on the channel, and a GPS or perfect vehicle or else a top leader to range to), so the weave only costs formation error",
                    v.id
                ));
            }
        }
    }
    out
}

fn vehicle(doc: &toml::Table, i: usize) -> Option<&toml::Table> {
    doc.get("vehicle")?.as_array()?.get(i)?.as_table()
}

fn vehicle_nav(doc: &toml::Table, i: usize) -> Option<&toml::Table> {
    vehicle(doc, i)?.get("navigation")?.as_table()
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = r#"
name = "t"
duration_s = 100.0
[metrics]
settle_s = 10.0
NAV
[[vehicle]]
id = "auv1"
role = "leader"
start = { e = 0.0, n = 0.0, heading_deg = 0.0 }
speed_mps = 1.0
waypoints = [[0.0, 100.0]]
ONE
[[vehicle]]
id = "auv2"
role = "follower"
leader = "auv1"
start = { e = 0.0, n = -20.0, heading_deg = 0.0 }
offset = { x = -20.0, y = 0.0 }
TWO
"#;

    fn warn(nav: &str, one: &str, two: &str) -> Vec<String> {
        let text = BASE
            .replace("NAV", nav)
            .replace("ONE", one)
            .replace("TWO", two);
        let m = Mission::parse(&text).unwrap();
        inert_fields(&text, &m)
    }

    #[test]
    fn ranging_fields_on_a_channel_that_gives_no_ranges_are_named() {
        let text = BASE
            .replace("NAV", "")
            .replace("ONE", "")
            .replace("TWO", "");
        let with = |extra: &str| {
            let t = format!("{text}{extra}");
            inert_fields(&t, &Mission::parse(&t).unwrap())
        };
        let poll = with("[mac]\nkind = \"poll\"\n[channel.ranging]\njitter_sd_s = 0.001\n");
        assert_eq!(
            poll,
            ["channel.ranging.jitter_sd_s is set but has no effect: poll answers leave at no fixed instant, so they give no ranges"]
        );
        let off = with("[channel.ranging]\nenabled = false\noutlier_rate = 0.1\n");
        assert_eq!(off, ["channel.ranging.outlier_rate is set but has no effect: channel.ranging.enabled is false"]);
        assert!(with("[channel.ranging]\njitter_sd_s = 0.001\n").is_empty());
    }

    #[test]
    fn a_field_of_a_kind_nobody_flies_is_named_and_one_that_acts_is_not() {
        assert!(warn("", "", "").is_empty());
        // The defaults' kind is perfect: nothing of it acts.
        let w = warn("[navigation]\ngps_sd_m = 3.0", "", "");
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].starts_with("navigation.gps_sd_m is set but has no effect"),
            "{w:?}"
        );
        // Acting for one vehicle is enough.
        let w = warn(
            "[navigation]\nkind = \"compass\"\ngps_sd_m = 3.0\nspeed_scale_sd = 0.02",
            "navigation = { kind = \"gps\" }",
            "",
        );
        assert!(w.is_empty(), "{w:?}");
        // A vehicle's own: a DVL has no speed log.
        let w = warn(
            "",
            "",
            "navigation = { kind = \"dvl\", speed_scale_sd = 0.1, dvl_scale_sd = 0.02 }",
        );
        assert_eq!(
            w,
            ["vehicle[1].navigation.speed_scale_sd is set but has no effect with kind \"dvl\" (auv2)"]
        );
    }

    #[test]
    fn a_leader_timeout_the_mission_predictor_never_reads_is_named() {
        let w = warn("", "", "leader_timeout_s = 60.0");
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].starts_with(
            "vehicle[1].leader_timeout_s is set but has no effect with the \"mission\" predictor"
        ));
        assert!(warn("", "", "leader_timeout_s = 60.0\npredictor = \"hold\"").is_empty());
    }

    #[test]
    fn a_weave_without_ranges_to_see_it_is_named() {
        let weave = "weave = { amplitude_m = 10.0, period_s = 90.0 }";
        // An ideal channel: no travel time, no ranges to see it by.
        let w = warn("[channel]\nkind = \"ideal\"", "", weave);
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].starts_with("vehicle[1].weave is set but has no effect on auv2's navigation"),
            "{w:?}"
        );
        // Perfect navigation: nothing to correct.
        let w = warn("[navigation]\nkind = \"perfect\"", "", weave);
        assert_eq!(w.len(), 1, "{w:?}");
        // A compass follower ranging to a GPS leader over an acoustic TDMA channel.
        let fused = "[navigation]\nkind = \"compass\"\n[channel]\nkind = \"acoustic\"\n[mac]\nkind = \"tdma\"";
        let one = "navigation = { kind = \"gps\" }";
        assert!(
            warn(fused, one, weave).is_empty(),
            "{:?}",
            warn(fused, one, weave)
        );
        assert_eq!(warn(fused, one, "").len(), 0);
    }
}
