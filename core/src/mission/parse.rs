//! TOML text to a [`Mission`]: the syntax, the shape of every section (keys, types,
//! enum names), defaults for what is left out, and each value's own checks. Checks that
//! relate values to each other are in `validate.rs`.

use crate::geodesy::Origin;
use crate::geometry::{deg_to_rad, Point};
use crate::toml_read::{line_col, value_f64, Errors, FieldError, Located, Obj};

use super::defaults::{self, marczak_sound_speed};
use super::schema::*;
use super::{validate, MissionError};

impl Mission {
    /// Parses and validates a mission from TOML text.
    pub fn parse(text: &str) -> Result<Mission, MissionError> {
        let (table, located) = syntax(text).map_err(|e| MissionError { errors: vec![e] })?;
        let mut errs = Errors::new(located);
        let m = read_mission(&Obj::new("", &table), &mut errs);
        match m {
            Some(m) if errs.is_empty() => Ok(m),
            _ => Err(MissionError { errors: errs.list }),
        }
    }
}

/// The text as a table, and where each of its keys and values is. `toml_edit` keeps the
/// spans that `toml::Table` drops; both parse with the same parser, so they agree.
fn syntax(text: &str) -> Result<(toml::Table, Located), FieldError> {
    let bad = |message: &str, span: Option<std::ops::Range<usize>>| FieldError {
        path: String::new(),
        // One line per error: the CLI prefixes each line with the file name.
        message: format!("not valid TOML: {}", message.trim().replace('\n', "; ")),
        at: span.map(|s| line_col(text, s.start)),
    };
    let doc = toml_edit::ImDocument::parse(text).map_err(|e| bad(e.message(), e.span()))?;
    let table: toml::Table = toml::from_str(text).map_err(|e| bad(e.message(), e.span()))?;
    Ok((table, Located::index(&doc, text)))
}

/// The `[[vehicle]]` tables and the ids they give, read before anything that names a
/// vehicle (a follower's leader, an outage's link) so names resolve to indices directly.
pub(super) struct Fleet<'a> {
    pub tables: Vec<Obj<'a>>,
    pub ids: Vec<Option<&'a str>>,
}

impl<'a> Fleet<'a> {
    fn new(tables: Vec<Obj<'a>>) -> Self {
        let ids = tables
            .iter()
            .map(|v| v.table.get("id").and_then(|x| x.as_str()))
            .collect();
        Fleet { tables, ids }
    }

    /// The first vehicle with this id.
    pub fn index(&self, id: &str) -> Option<usize> {
        self.ids.iter().position(|x| *x == Some(id))
    }

    /// The vehicle that vehicle `i` names as its leader, if it exists and is another.
    pub fn leader_of(&self, i: usize) -> Option<usize> {
        let l = self.tables[i].table.get("leader")?.as_str()?;
        self.index(l).filter(|&j| j != i)
    }
}

/// An enum field by its name in `names`; `default` if absent, `None` (reported) if
/// the name is unknown or not a string.
fn pick<T: Copy + PartialEq>(
    o: &Obj,
    key: &str,
    names: &NameTable<T>,
    default: T,
    errs: &mut Errors,
) -> Option<T> {
    match o.str(key, errs) {
        Some(s) => {
            let v = names.parse(s);
            if v.is_none() {
                errs.push(o.at(key), names.unknown(s));
            }
            v
        }
        None if o.has(key) => None,
        None => Some(default),
    }
}

fn valid_id(id: &str) -> bool {
    !id.is_empty()
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

fn positive(path: String, v: Option<f64>, errs: &mut Errors) -> Option<f64> {
    match v {
        Some(x) if x > 0.0 => Some(x),
        Some(x) => {
            errs.push(path, format!("must be positive, found {x}"));
            None
        }
        None => None,
    }
}

fn non_negative(path: String, v: Option<f64>, errs: &mut Errors) -> Option<f64> {
    match v {
        Some(x) if x >= 0.0 => Some(x),
        Some(x) => {
            errs.push(path, format!("must be zero or more, found {x}"));
            None
        }
        None => None,
    }
}

/// A value that must not exceed `max` (the upper bounds of `defaults`).
fn at_most(path: String, v: Option<f64>, max: f64, errs: &mut Errors) -> Option<f64> {
    match v {
        Some(x) if x <= max => Some(x),
        Some(x) => {
            errs.push(path, format!("must be at most {max}, found {x}"));
            None
        }
        None => None,
    }
}

fn read_mission(o: &Obj, errs: &mut Errors) -> Option<Mission> {
    o.allow_only(
        &[
            "name",
            "duration_s",
            "seed",
            "sim",
            "metrics",
            "channel",
            "mac",
            "link",
            "safety",
            "vehicle",
            "origin",
            "navigation",
            "clock",
        ],
        errs,
    );
    let origin = read_origin(o, errs);
    let navigation = read_navigation(o, &NavigationConfig::default(), errs);
    let name = o.req_str("name", errs).map(str::to_string);
    if let Some(n) = &name {
        let ok = n
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c));
        if n.is_empty() || n.len() > 100 || !ok || n == "." || n == ".." {
            errs.push(
                "name",
                format!("\"{n}\" must be 1 to 100 letters, digits, '_', '-' or '.' (it names the run folder)"),
            );
        }
    }
    let duration_s = positive("duration_s".into(), o.req_f64("duration_s", errs), errs);
    let seed = o.u64("seed", errs).unwrap_or(defaults::SEED);
    let sim = read_sim(o, errs);
    let metrics = read_metrics(o, errs);

    if !o.has("vehicle") {
        errs.push("vehicle", "missing (expected at least one [[vehicle]])");
    }
    let fleet = Fleet::new(o.tables("vehicle", errs));
    if o.has("vehicle") && fleet.tables.is_empty() && errs.is_empty() {
        errs.push("vehicle", "expected at least one [[vehicle]]");
    }
    let channel = read_channel(o, &fleet, errs);
    let mac = read_mac(o, errs);
    let link = read_link(o, errs);
    let clock = read_clock(o, errs);
    let origin = origin.as_ref().and_then(|o| o.as_ref());
    let safety = read_safety(o, &fleet, duration_s, origin, errs);
    let vehicles: Vec<Option<Vehicle>> = fleet
        .tables
        .iter()
        .enumerate()
        .map(|(i, v)| read_vehicle(i, v, &fleet, origin, navigation.as_ref(), errs))
        .collect();

    validate::timing(
        duration_s,
        sim.as_ref(),
        metrics.as_ref(),
        channel.as_ref(),
        errs,
    );
    validate::fleet(&fleet, channel.as_ref(), mac.as_ref(), errs);
    validate::fence(safety.as_ref(), &vehicles, errs);
    if !errs.is_empty() {
        return None;
    }
    let mission = Mission {
        name: name?,
        duration_s: duration_s?,
        seed,
        sim: sim?,
        metrics: metrics?,
        channel: channel?,
        mac: mac?,
        link: link?,
        safety: safety?,
        clock: clock?,
        vehicles: vehicles.into_iter().collect::<Option<_>>()?,
        origin: origin.copied(),
    };
    validate::depths(&mission, &fleet, errs);
    errs.is_empty().then_some(mission)
}

/// `[origin]`: `lat_deg` and `lon_deg`, both required (`None` inside when the mission has
/// none; `None` outside when it is bad). Within 85 degrees of the equator: nearer the
/// poles a local plane of metres east and north is no longer a sound model.
fn read_origin(o: &Obj, errs: &mut Errors) -> Option<Option<Origin>> {
    if !o.has("origin") {
        return Some(None);
    }
    let t = o.table("origin", errs)?;
    t.allow_only(&["lat_deg", "lon_deg"], errs);
    let lat = t.req_f64("lat_deg", errs);
    let lon = t.req_f64("lon_deg", errs);
    let lat = lat.and_then(|x| {
        (x.is_finite() && x.abs() <= 85.0).then_some(x).or_else(|| {
            errs.push(
                t.at("lat_deg"),
                format!("expected -85 to 85 degrees, found {x}"),
            );
            None
        })
    });
    let lon = lon.and_then(|x| {
        (x.is_finite() && x.abs() <= 180.0)
            .then_some(x)
            .or_else(|| {
                errs.push(
                    t.at("lon_deg"),
                    format!("expected -180 to 180 degrees, found {x}"),
                );
                None
            })
    });
    Some(Some(Origin {
        lat_deg: lat?,
        lon_deg: lon?,
    }))
}

/// `[safety]`. A geofence needs at least three corners; `on_end` is `hold` or `stop`;
/// each `[[safety.abort]]` names a vehicle of the mission and a time inside it.
fn read_safety(
    o: &Obj,
    fleet: &Fleet,
    duration_s: Option<f64>,
    origin: Option<&Origin>,
    errs: &mut Errors,
) -> Option<SafetyConfig> {
    let s = o.section("safety", errs)?;
    let before = errs.len();
    s.allow_only(
        &[
            "geofence",
            "min_separation_m",
            "setpoint_ttl_s",
            "on_lost",
            "on_end",
            "abort",
        ],
        errs,
    );
    let mut geofence = None;
    if let Some(a) = s.array("geofence", errs) {
        let corners: Vec<Point> = a
            .iter()
            .enumerate()
            .filter_map(|(i, p)| read_point(p, &format!("{}[{i}]", s.at("geofence")), origin, errs))
            .collect();
        if a.len() < 3 {
            errs.push(
                s.at("geofence"),
                format!("a polygon needs at least 3 corners, found {}", a.len()),
            );
        }
        geofence = Some(corners);
    }
    let min_sep = non_negative(
        s.at("min_separation_m"),
        s.f64("min_separation_m", errs)
            .or(Some(defaults::MIN_SEPARATION_M)),
        errs,
    );
    let ttl = positive(
        s.at("setpoint_ttl_s"),
        s.f64("setpoint_ttl_s", errs)
            .or(Some(defaults::SETPOINT_TTL_S)),
        errs,
    );
    let on_lost = pick(&s, "on_lost", &SafetyAction::NAMES, defaults::ON_LOST, errs);
    let on_end = pick(&s, "on_end", &SafetyAction::NAMES, defaults::ON_END, errs);
    if on_end == Some(SafetyAction::Continue) {
        errs.push(
            s.at("on_end"),
            "expected \"hold\" or \"stop\": there is nothing to continue after the end",
        );
    }
    let mut aborts = Vec::new();
    for t in s.tables("abort", errs) {
        t.allow_only(&["at_s", "from"], errs);
        let at = non_negative(t.at("at_s"), t.req_f64("at_s", errs), errs);
        let at = match (at, duration_s) {
            (Some(a), Some(d)) if a >= d => {
                errs.push(
                    t.at("at_s"),
                    format!("must be less than duration_s ({d}), found {a}: the abort would never happen"),
                );
                None
            }
            _ => at,
        };
        let from = t.req_str("from", errs).and_then(|id| {
            let i = fleet.index(id);
            if i.is_none() {
                errs.push(t.at("from"), format!("no vehicle \"{id}\""));
            }
            i
        });
        if let (Some(at_s), Some(from)) = (at, from) {
            aborts.push(Abort { at_s, from });
        }
    }
    if errs.len() > before {
        return None;
    }
    Some(SafetyConfig {
        geofence,
        min_separation_m: min_sep?,
        setpoint_ttl_s: ttl?,
        on_lost: on_lost?,
        on_end: on_end?,
        aborts,
    })
}

fn read_mac(o: &Obj, errs: &mut Errors) -> Option<MacConfig> {
    let m = o.section("mac", errs)?;
    m.allow_only(&["kind", "guard_s"], errs);
    let kind = pick(&m, "kind", &MacKind::NAMES, defaults::MAC, errs);
    let guard = non_negative(
        m.at("guard_s"),
        m.f64("guard_s", errs).or(Some(defaults::GUARD_S)),
        errs,
    );
    Some(MacConfig {
        kind: kind?,
        guard_s: guard?,
    })
}

fn read_link(o: &Obj, errs: &mut Errors) -> Option<LinkConfig> {
    let l = o.section("link", errs)?;
    l.allow_only(&["key_file", "max_age_s", "clock_skew_s"], errs);
    let key_file = l.str("key_file", errs).map(str::to_string);
    if key_file.as_deref() == Some("") {
        errs.push(
            l.at("key_file"),
            "expected a file name, found an empty string",
        );
    }
    let max_age = positive(
        l.at("max_age_s"),
        l.f64("max_age_s", errs).or(Some(defaults::MAX_AGE_S)),
        errs,
    );
    let max_age = at_most(l.at("max_age_s"), max_age, defaults::MAX_AGE_LIMIT_S, errs);
    let skew = non_negative(
        l.at("clock_skew_s"),
        l.f64("clock_skew_s", errs).or(Some(defaults::CLOCK_SKEW_S)),
        errs,
    );
    let skew = at_most(
        l.at("clock_skew_s"),
        skew,
        defaults::CLOCK_SKEW_LIMIT_S,
        errs,
    );
    Some(LinkConfig {
        key_file,
        max_age_s: max_age?,
        clock_skew_s: skew?,
    })
}

fn read_sim(o: &Obj, errs: &mut Errors) -> Option<SimConfig> {
    let Some(s) = o.table("sim", errs) else {
        if o.has("sim") {
            return None;
        }
        return Some(SimConfig {
            dt_s: defaults::DT_S,
            control_period_s: defaults::CONTROL_PERIOD_S,
            current: defaults::CURRENT,
            current_gradient: defaults::CURRENT_GRADIENT,
            model_mismatch: defaults::MODEL_MISMATCH,
        });
    };
    s.allow_only(
        &[
            "dt_s",
            "control_period_s",
            "current",
            "current_gradient",
            "model_mismatch",
        ],
        errs,
    );
    let mismatch = at_most(
        s.at("model_mismatch"),
        non_negative(
            s.at("model_mismatch"),
            s.f64("model_mismatch", errs)
                .or(Some(defaults::MODEL_MISMATCH)),
            errs,
        ),
        defaults::MODEL_MISMATCH_LIMIT,
        errs,
    );
    let dt = positive(
        s.at("dt_s"),
        s.f64("dt_s", errs).or(Some(defaults::DT_S)),
        errs,
    );
    let cp = positive(
        s.at("control_period_s"),
        s.f64("control_period_s", errs)
            .or(Some(defaults::CONTROL_PERIOD_S)),
        errs,
    );
    if let (Some(dt), Some(cp)) = (dt, cp) {
        let ratio = cp / dt;
        if ratio < 1.0 - 1e-9 || (ratio - ratio.round()).abs() > 1e-6 {
            errs.push(
                s.at("control_period_s"),
                format!("must be a whole multiple of sim.dt_s ({dt}), found {cp}"),
            );
        }
    }
    let current = match s.table("current", errs) {
        Some(c) => {
            c.allow_only(&["e", "n"], errs);
            (
                c.f64("e", errs).unwrap_or(defaults::CURRENT.0),
                c.f64("n", errs).unwrap_or(defaults::CURRENT.1),
            )
        }
        None => defaults::CURRENT,
    };
    let mut gradient = defaults::CURRENT_GRADIENT;
    if let Some(g) = s.table("current_gradient", errs) {
        let keys = ["de_de", "de_dn", "dn_de", "dn_dn"];
        g.allow_only(&keys, errs);
        for (k, key) in keys.iter().enumerate() {
            if let Some(x) = g.f64(key, errs) {
                gradient[k / 2][k % 2] = x;
            }
        }
    }
    Some(SimConfig {
        dt_s: dt?,
        control_period_s: cp?,
        current,
        current_gradient: gradient,
        model_mismatch: mismatch?,
    })
}

fn read_metrics(o: &Obj, errs: &mut Errors) -> Option<MetricsConfig> {
    let Some(m) = o.table("metrics", errs) else {
        return (!o.has("metrics")).then_some(MetricsConfig {
            settle_s: defaults::SETTLE_S,
        });
    };
    m.allow_only(&["settle_s"], errs);
    let settle = non_negative(
        m.at("settle_s"),
        m.f64("settle_s", errs).or(Some(defaults::SETTLE_S)),
        errs,
    );
    Some(MetricsConfig { settle_s: settle? })
}

fn read_channel(o: &Obj, fleet: &Fleet, errs: &mut Errors) -> Option<ChannelConfig> {
    let c = o.section("channel", errs)?;
    let before = errs.len();
    c.allow_only(
        &[
            "kind",
            "period_s",
            "water_temp_c",
            "sound_speed_mps",
            "modem_delay_s",
            "range_m",
            "loss_rate",
            "mean_burst",
            "bit_rate_bps",
            "preamble_s",
            "bit_error_rate",
            "outage",
            "sound_speed_error_mps",
            "modem_delay_error_s",
            "ranging",
        ],
        errs,
    );
    let kind = pick(
        &c,
        "kind",
        &ChannelKind::NAMES,
        defaults::CHANNEL_KIND,
        errs,
    );
    let period = positive(
        c.at("period_s"),
        c.f64("period_s", errs).or(Some(defaults::PERIOD_S)),
        errs,
    );
    let temp = c
        .f64("water_temp_c", errs)
        .unwrap_or(defaults::WATER_TEMP_C);
    // The range matters only where the sound speed comes from the temperature.
    if !c.has("sound_speed_mps") && !(0.0..=40.0).contains(&temp) {
        errs.push(
            c.at("water_temp_c"),
            format!("expected 0 to 40 °C (Marczak's range), found {temp}"),
        );
    }
    let sound = positive(
        c.at("sound_speed_mps"),
        c.f64("sound_speed_mps", errs)
            .or(Some(marczak_sound_speed(temp))),
        errs,
    );
    let modem_delay = non_negative(
        c.at("modem_delay_s"),
        c.f64("modem_delay_s", errs)
            .or(Some(defaults::MODEM_DELAY_S)),
        errs,
    );
    let range = positive(
        c.at("range_m"),
        c.f64("range_m", errs).or(Some(defaults::RANGE_M)),
        errs,
    );
    let loss = c.f64("loss_rate", errs).unwrap_or(defaults::LOSS_RATE);
    let burst = c.f64("mean_burst", errs).unwrap_or(defaults::MEAN_BURST);
    let mut loss_ok = true;
    if !(0.0..1.0).contains(&loss) {
        errs.push(
            c.at("loss_rate"),
            format!("expected 0 <= loss_rate < 1, found {loss}"),
        );
        loss_ok = false;
    }
    if burst < 1.0 {
        errs.push(
            c.at("mean_burst"),
            format!("expected at least 1 frame, found {burst}"),
        );
        loss_ok = false;
    }
    // Gilbert-Elliott with a lossy bad state: mean loss p/(p+r), mean burst 1/r, so the
    // good->bad probability p = r L / (1 - L) must not exceed 1.
    if loss_ok && loss > 0.0 {
        let p = loss / ((1.0 - loss) * burst);
        if p > 1.0 {
            errs.push(
                c.at("mean_burst"),
                format!(
                    "loss_rate {loss} needs bursts of at least {:.3} frames on average \
                     (mean burst B and loss L need L / (1 - L) <= B), found {burst}",
                    loss / (1.0 - loss)
                ),
            );
        }
    }
    let bit_rate = positive(
        c.at("bit_rate_bps"),
        c.f64("bit_rate_bps", errs).or(Some(defaults::BIT_RATE_BPS)),
        errs,
    );
    let preamble = non_negative(
        c.at("preamble_s"),
        c.f64("preamble_s", errs).or(Some(defaults::PREAMBLE_S)),
        errs,
    );
    let ber = c
        .f64("bit_error_rate", errs)
        .unwrap_or(defaults::BIT_ERROR_RATE);
    if !(0.0..=0.5).contains(&ber) {
        errs.push(
            c.at("bit_error_rate"),
            format!("expected 0 to 0.5, found {ber}"),
        );
    }
    let sound_error = c
        .f64("sound_speed_error_mps", errs)
        .unwrap_or(defaults::SOUND_SPEED_ERROR_MPS);
    if let Some(s) = sound {
        if sound_error.abs() >= 0.1 * s {
            errs.push(
                c.at("sound_speed_error_mps"),
                format!("expected under a tenth of the sound speed ({s} m/s), found {sound_error}"),
            );
        }
    }
    let delay_error = c
        .f64("modem_delay_error_s", errs)
        .unwrap_or(defaults::MODEM_DELAY_ERROR_S);
    if let Some(d) = modem_delay {
        if d + delay_error < 0.0 {
            errs.push(
                c.at("modem_delay_error_s"),
                format!(
                    "makes the true modem delay negative (modem_delay_s {d}), found {delay_error}"
                ),
            );
        }
    }
    let ranging = read_ranging(&c, errs);
    let mut outages = Vec::new();
    for t in c.tables("outage", errs) {
        t.allow_only(&["from_s", "to_s", "link"], errs);
        // `None`: every link; `Some(None)`: a link that names no pair of vehicles.
        let link = t.str("link", errs).map(|l| match l.split_once("->") {
            Some((a, b)) if !a.trim().is_empty() && !b.trim().is_empty() => {
                match (fleet.index(a.trim()), fleet.index(b.trim())) {
                    (Some(a), Some(b)) if a != b => Some((a, b)),
                    (Some(_), Some(_)) => {
                        errs.push(t.at("link"), "a link joins two different vehicles");
                        None
                    }
                    (a_ix, _) => {
                        let missing = if a_ix.is_none() { a.trim() } else { b.trim() };
                        errs.push(t.at("link"), format!("no vehicle \"{missing}\""));
                        None
                    }
                }
            }
            _ => {
                errs.push(
                    t.at("link"),
                    format!("expected \"src->dst\", found \"{l}\""),
                );
                None
            }
        });
        let from = non_negative(t.at("from_s"), t.req_f64("from_s", errs), errs);
        let to = t.req_f64("to_s", errs);
        if let (Some(from), Some(to)) = (from, to) {
            if to <= from {
                errs.push(
                    t.at("to_s"),
                    format!("must be after from_s ({from}), found {to}"),
                );
            } else if let Some(link) = link.map_or(Some(None), |l| l.map(Some)) {
                outages.push(Outage {
                    from_s: from,
                    to_s: to,
                    link,
                });
            }
        }
    }
    if errs.len() > before {
        return None;
    }
    Some(ChannelConfig {
        kind: kind?,
        period_s: period?,
        water_temp_c: temp,
        sound_speed_mps: sound?,
        modem_delay_s: modem_delay?,
        range_m: range?,
        loss_rate: loss,
        mean_burst: burst,
        bit_rate_bps: bit_rate?,
        preamble_s: preamble?,
        bit_error_rate: ber,
        outages,
        sound_speed_error_mps: sound_error,
        modem_delay_error_s: delay_error,
        ranging: ranging?,
    })
}

fn read_ranging(c: &Obj, errs: &mut Errors) -> Option<RangingConfig> {
    let r = c.section("ranging", errs)?;
    r.allow_only(&["enabled", "jitter_sd_s", "outlier_rate"], errs);
    let enabled = r.bool("enabled", errs).unwrap_or(defaults::RANGING_ENABLED);
    let jitter = non_negative(
        r.at("jitter_sd_s"),
        r.f64("jitter_sd_s", errs)
            .or(Some(defaults::RANGING_JITTER_SD_S)),
        errs,
    );
    let outliers = r
        .f64("outlier_rate", errs)
        .unwrap_or(defaults::RANGING_OUTLIER_RATE);
    if !(0.0..=0.5).contains(&outliers) {
        errs.push(
            r.at("outlier_rate"),
            format!("expected 0 to 0.5, found {outliers}"),
        );
        return None;
    }
    Some(RangingConfig {
        enabled,
        jitter_sd_s: jitter?,
        outlier_rate: outliers,
    })
}

fn read_clock(o: &Obj, errs: &mut Errors) -> Option<ClockConfig> {
    let c = o.section("clock", errs)?;
    c.allow_only(&["offset_sd_s", "drift_sd_ppm"], errs);
    let offset = non_negative(
        c.at("offset_sd_s"),
        c.f64("offset_sd_s", errs)
            .or(Some(defaults::CLOCK_OFFSET_SD_S)),
        errs,
    );
    let drift = non_negative(
        c.at("drift_sd_ppm"),
        c.f64("drift_sd_ppm", errs)
            .or(Some(defaults::CLOCK_DRIFT_SD_PPM)),
        errs,
    );
    Some(ClockConfig {
        offset_sd_s: offset?,
        drift_sd_ppm: drift?,
    })
}

/// A point: `[east, north]` in metres, or with an `[origin]` also `{ lat_deg, lon_deg }`.
fn read_point(
    v: &toml::Value,
    path: &str,
    origin: Option<&Origin>,
    errs: &mut Errors,
) -> Option<Point> {
    if let Some(t) = v.as_table() {
        let Some(origin) = origin else {
            errs.push_value(
                path,
                "a point in latitude and longitude needs the mission's [origin]",
            );
            return None;
        };
        let (lat, lon) = (
            t.get("lat_deg").and_then(value_f64),
            t.get("lon_deg").and_then(value_f64),
        );
        let extra = t.keys().any(|k| k != "lat_deg" && k != "lon_deg");
        return match (lat, lon) {
            (Some(lat), Some(lon))
                if !extra && lat.is_finite() && lon.is_finite() && lat.abs() <= 85.0 =>
            {
                Some(origin.to_local(lat, lon))
            }
            _ => {
                errs.push_value(
                    path,
                    "expected { lat_deg, lon_deg } as two numbers (degrees, |lat_deg| <= 85)",
                );
                None
            }
        };
    }
    match v.as_array().map(|a| a.as_slice()) {
        Some([e, n]) => match (value_f64(e), value_f64(n)) {
            (Some(e), Some(n)) if e.is_finite() && n.is_finite() => Some(Point::new(e, n)),
            _ => {
                errs.push_value(path, "expected [east, north] as two numbers");
                None
            }
        },
        _ => {
            errs.push_value(path, "expected [east, north] as two numbers");
            None
        }
    }
}

/// Reads vehicle `i`. Its leader is resolved here, against the ids the file gives
/// (`fleet`), so a follower is built once with its leader's index.
fn read_vehicle(
    i: usize,
    v: &Obj,
    fleet: &Fleet,
    origin: Option<&Origin>,
    navigation: Option<&NavigationConfig>,
    errs: &mut Errors,
) -> Option<Vehicle> {
    let before = errs.len();
    let id = v.req_str("id", errs).map(str::to_string);
    if let Some(id) = &id {
        if !valid_id(id) {
            errs.push(
                v.at("id"),
                format!("\"{id}\" must be letters, digits, '_' or '-'"),
            );
        }
    }
    let role_name = v.req_str("role", errs);
    let role = role_name.and_then(|r| RoleKind::NAMES.parse(r));
    let common = [
        "id",
        "role",
        "start",
        "model",
        "slot_offset_s",
        "navigation",
        "external",
    ];
    let leader_keys = [
        "speed_mps",
        "waypoints",
        "arrival_radius_m",
        "turns",
        "frame",
        "depth_m",
    ];
    let follower_keys = [
        "leader",
        "offset",
        "guidance",
        "predictor",
        "leader_timeout_s",
        "weave",
    ];
    let allowed: Vec<&str> = match role {
        Some(RoleKind::Leader) => common.iter().chain(leader_keys.iter()).copied().collect(),
        Some(RoleKind::Follower) => common.iter().chain(follower_keys.iter()).copied().collect(),
        None => common
            .iter()
            .chain(leader_keys.iter())
            .chain(follower_keys.iter())
            .copied()
            .collect(),
    };
    for key in v.table.keys() {
        if !allowed.contains(&key.as_str()) {
            let msg = match role {
                Some(RoleKind::Leader) if follower_keys.contains(&key.as_str()) => format!(
                    "only a follower has this field (this vehicle's role is \"{}\")",
                    RoleKind::Leader.name()
                ),
                Some(RoleKind::Follower) if leader_keys.contains(&key.as_str()) => format!(
                    "only a leader has this field (this vehicle's role is \"{}\")",
                    RoleKind::Follower.name()
                ),
                _ => format!("unknown key (expected one of: {})", allowed.join(", ")),
            };
            errs.push_key(v.at(key), msg);
        }
    }

    let start = v.req_table("start", errs).and_then(|s| {
        s.allow_only(&["e", "n", "heading_deg", "speed_mps"], errs);
        let e = s.req_f64("e", errs);
        let n = s.req_f64("n", errs);
        let h = s.req_f64("heading_deg", errs);
        let sp = non_negative(
            s.at("speed_mps"),
            s.f64("speed_mps", errs).or(Some(defaults::START_SPEED_MPS)),
            errs,
        );
        Some(Start {
            pos: Point::new(e?, n?),
            heading: deg_to_rad(h?),
            speed_mps: sp?,
        })
    });
    if let Some(s) = &start {
        validate::within_codec_range(v.at("start"), s.pos, errs);
    }
    let model = read_model(v, errs);
    let slot_offset_s = v.f64("slot_offset_s", errs);
    let external = v.bool("external", errs).unwrap_or(false);
    // Over the mission's `[navigation]` (when that is bad, it is reported there).
    let navigation = navigation.and_then(|base| read_navigation(v, base, errs));

    let role = match role {
        Some(RoleKind::Leader) => read_leader(v, model.as_ref(), origin, errs).map(Role::Leader),
        Some(RoleKind::Follower) => read_follower(i, v, fleet, errs).map(Role::Follower),
        None => {
            if let Some(r) = role_name {
                errs.push(v.at("role"), RoleKind::NAMES.unknown(r));
            }
            None
        }
    };
    if errs.len() > before {
        return None;
    }
    Some(Vehicle {
        id: id?,
        start: start?,
        model: model?,
        role: role?,
        slot_offset_s,
        navigation: navigation?,
        external,
    })
}

/// `navigation` of `o` (the mission's `[navigation]`, or a vehicle's own), each field
/// over `base`: the defaults, or the mission's for a vehicle.
fn read_navigation(
    o: &Obj,
    base: &NavigationConfig,
    errs: &mut Errors,
) -> Option<NavigationConfig> {
    let Some(t) = o.table("navigation", errs) else {
        return (!o.has("navigation")).then(|| base.clone());
    };
    t.allow_only(
        &[
            "kind",
            "start_fix_sd_m",
            "heading_bias_sd_deg",
            "heading_drift_sd_deg",
            "heading_drift_tau_s",
            "heading_noise_sd_deg",
            "speed_scale_sd",
            "speed_noise_sd_mps",
            "current_sd_mps",
            "dvl_noise_sd_mps",
            "dvl_scale_sd",
            "gps_sd_m",
            "gps_tau_s",
            "gps_period_s",
        ],
        errs,
    );
    let kind = pick(&t, "kind", &NavKind::NAMES, base.kind, errs);
    let nn = |key: &str, dv: f64, errs: &mut Errors| {
        non_negative(t.at(key), t.f64(key, errs).or(Some(dv)), errs)
    };
    let pos = |key: &str, dv: f64, errs: &mut Errors| {
        positive(t.at(key), t.f64(key, errs).or(Some(dv)), errs)
    };
    // A fraction: a scale error of 100 % or more is no speed log.
    let fraction =
        |key: &str, dv: f64, errs: &mut Errors| at_most(t.at(key), nn(key, dv, errs), 0.5, errs);
    let b = base;
    Some(NavigationConfig {
        kind: kind?,
        start_fix_sd_m: nn("start_fix_sd_m", b.start_fix_sd_m, errs)?,
        heading_bias_sd_deg: nn("heading_bias_sd_deg", b.heading_bias_sd_deg, errs)?,
        heading_drift_sd_deg: nn("heading_drift_sd_deg", b.heading_drift_sd_deg, errs)?,
        heading_drift_tau_s: pos("heading_drift_tau_s", b.heading_drift_tau_s, errs)?,
        heading_noise_sd_deg: nn("heading_noise_sd_deg", b.heading_noise_sd_deg, errs)?,
        speed_scale_sd: fraction("speed_scale_sd", b.speed_scale_sd, errs)?,
        speed_noise_sd_mps: nn("speed_noise_sd_mps", b.speed_noise_sd_mps, errs)?,
        current_sd_mps: nn("current_sd_mps", b.current_sd_mps, errs)?,
        dvl_noise_sd_mps: nn("dvl_noise_sd_mps", b.dvl_noise_sd_mps, errs)?,
        dvl_scale_sd: fraction("dvl_scale_sd", b.dvl_scale_sd, errs)?,
        gps_sd_m: nn("gps_sd_m", b.gps_sd_m, errs)?,
        gps_tau_s: pos("gps_tau_s", b.gps_tau_s, errs)?,
        gps_period_s: pos("gps_period_s", b.gps_period_s, errs)?,
    })
}

fn read_leader(
    v: &Obj,
    model: Option<&VehicleModel>,
    origin: Option<&Origin>,
    errs: &mut Errors,
) -> Option<LeaderSpec> {
    let speed = positive(v.at("speed_mps"), v.req_f64("speed_mps", errs), errs);
    let radius = positive(
        v.at("arrival_radius_m"),
        v.f64("arrival_radius_m", errs)
            .or(Some(defaults::ARRIVAL_RADIUS_M)),
        errs,
    );
    let mut wps = Vec::new();
    if !v.has("waypoints") {
        errs.push(
            v.at("waypoints"),
            "missing: a leader needs at least one waypoint",
        );
    } else if let Some(a) = v.array("waypoints", errs) {
        if a.is_empty() {
            errs.push(v.at("waypoints"), "a leader needs at least one waypoint");
        }
        for (i, p) in a.iter().enumerate() {
            let path = format!("{}[{i}]", v.at("waypoints"));
            if let Some(p) = read_point(p, &path, origin, errs) {
                validate::within_codec_range(path, p, errs);
                wps.push(p);
            }
        }
    }
    if let (Some(speed), Some(m)) = (speed, model) {
        if speed > m.speed_max_mps {
            errs.push(
                v.at("speed_mps"),
                format!(
                    "{speed} m/s is above the vehicle's top speed model.speed_max_mps ({})",
                    m.speed_max_mps
                ),
            );
        }
    }
    let depth = non_negative(
        v.at("depth_m"),
        v.f64("depth_m", errs).or(Some(defaults::DEPTH_M)),
        errs,
    );
    let turns = pick(v, "turns", &Turns::NAMES, defaults::TURNS, errs);
    let frame = pick(v, "frame", &Frame::NAMES, defaults::FRAME, errs);
    if let (Some(Turns::Formation), Some(Frame::Paper)) = (turns, frame) {
        errs.push(
            v.at("frame"),
            format!(
                "frame = \"{}\" is the bearing to the waypoint the leader steers at, and with turns = \"{}\"{} it passes wide of its waypoints; use \"{}\" or \"{}\", or turns = \"{}\"",
                Frame::Paper.name(),
                Turns::Formation.name(),
                if v.has("turns") { "" } else { " (the default)" },
                Frame::Path.name(),
                Frame::Heading.name(),
                Turns::Waypoint.name()
            ),
        );
    }
    Some(LeaderSpec {
        speed_mps: speed?,
        waypoints: wps,
        arrival_radius_m: radius?,
        turns: turns?,
        frame: frame?,
        depth_m: depth?,
    })
}

fn read_follower(i: usize, v: &Obj, fleet: &Fleet, errs: &mut Errors) -> Option<FollowerSpec> {
    let leader = if v.has("leader") {
        v.str("leader", errs).and_then(|l| match fleet.index(l) {
            Some(j) if j == i => {
                errs.push(v.at("leader"), "a vehicle cannot lead itself");
                None
            }
            Some(j) => Some((l.to_string(), j)),
            None => {
                errs.push(v.at("leader"), format!("no vehicle \"{l}\""));
                None
            }
        })
    } else {
        errs.push(v.at("leader"), "missing: a follower needs a leader");
        None
    };
    let offset = v.req_table("offset", errs).and_then(|o| {
        o.allow_only(&["x", "y", "z"], errs);
        let z = o.f64("z", errs).unwrap_or(defaults::OFFSET_Z_M);
        Some((o.req_f64("x", errs)?, o.req_f64("y", errs)?, z))
    });
    let guidance = read_guidance(v, errs);
    let predictor = pick(
        v,
        "predictor",
        &PredictorKind::NAMES,
        defaults::PREDICTOR,
        errs,
    );
    let timeout = positive(
        v.at("leader_timeout_s"),
        v.f64("leader_timeout_s", errs)
            .or(Some(defaults::LEADER_TIMEOUT_S)),
        errs,
    );
    let timeout = at_most(
        v.at("leader_timeout_s"),
        timeout,
        defaults::LEADER_TIMEOUT_LIMIT_S,
        errs,
    );
    let weave = read_weave(v, errs);
    let (leader, leader_index) = leader?;
    Some(FollowerSpec {
        leader,
        leader_index,
        offset: offset.map(|(x, y, _)| (x, y))?,
        offset_z: offset?.2,
        guidance: guidance?,
        predictor: predictor?,
        leader_timeout_s: timeout?,
        weave: weave?,
    })
}

/// `weave = { amplitude_m, period_s }`: both needed, both positive; none without it.
fn read_weave(v: &Obj, errs: &mut Errors) -> Option<Option<Weave>> {
    if !v.has("weave") {
        return Some(None);
    }
    let w = v.req_table("weave", errs)?;
    w.allow_only(&["amplitude_m", "period_s"], errs);
    let a = positive(w.at("amplitude_m"), w.req_f64("amplitude_m", errs), errs);
    let p = positive(w.at("period_s"), w.req_f64("period_s", errs), errs);
    Some(Some(Weave {
        amplitude_m: a?,
        period_s: p?,
    }))
}

fn read_guidance(v: &Obj, errs: &mut Errors) -> Option<Guidance> {
    let g = v.section("guidance", errs)?;
    let law = pick(&g, "law", &Law::NAMES, defaults::LAW, errs);
    let gain = non_negative(
        g.at("speed_gain"),
        g.f64("speed_gain", errs).or(Some(defaults::SPEED_GAIN)),
        errs,
    );
    match law? {
        Law::Paper => {
            g.allow_only(&["law", "lookahead_m", "speed_gain"], errs);
            let la = positive(
                g.at("lookahead_m"),
                g.f64("lookahead_m", errs).or(Some(defaults::LOOKAHEAD_M)),
                errs,
            );
            Some(Guidance::Paper {
                lookahead_m: la?,
                speed_gain: gain?,
            })
        }
        Law::PaperImproved => {
            g.allow_only(&["law", "kc", "ka", "speed_gain"], errs);
            let kc = g.f64("kc", errs).unwrap_or(defaults::KC);
            let ka = non_negative(g.at("ka"), g.f64("ka", errs).or(Some(defaults::KA)), errs);
            if let Some(ka) = ka {
                if kc - ka <= 0.0 {
                    errs.push(
                        g.at("kc"),
                        format!("kc - ka must be positive (the lookahead kc - ka is used when |ex| < |ey|), found kc = {kc}, ka = {ka}"),
                    );
                    return None;
                }
            }
            Some(Guidance::PaperImproved {
                kc,
                ka: ka?,
                speed_gain: gain?,
            })
        }
        Law::Shoal => {
            g.allow_only(&["law", "kp", "ki", "max_correction_mps"], errs);
            let kp = positive(
                g.at("kp"),
                g.f64("kp", errs).or(Some(defaults::SHOAL_KP)),
                errs,
            );
            let ki = non_negative(
                g.at("ki"),
                g.f64("ki", errs).or(Some(defaults::SHOAL_KI)),
                errs,
            );
            let max = positive(
                g.at("max_correction_mps"),
                g.f64("max_correction_mps", errs)
                    .or(Some(defaults::SHOAL_MAX_CORRECTION_MPS)),
                errs,
            );
            Some(Guidance::Shoal {
                kp: kp?,
                ki: ki?,
                max_correction_mps: max?,
            })
        }
    }
}

fn read_model(v: &Obj, errs: &mut Errors) -> Option<VehicleModel> {
    let d = VehicleModel::default();
    let Some(m) = v.table("model", errs) else {
        return (!v.has("model")).then_some(d);
    };
    m.allow_only(
        &[
            "nomoto_t_s",
            "nomoto_k_per_s",
            "rudder_max_deg",
            "surge_tau_s",
            "speed_max_mps",
            "heading_kp",
            "heading_ki",
            "heading_kd",
            "max_depth_m",
            "depth_tau_s",
            "max_vertical_speed_mps",
        ],
        errs,
    );
    let pos = |key: &str, dv: f64, errs: &mut Errors| {
        positive(m.at(key), m.f64(key, errs).or(Some(dv)), errs)
    };
    let nn = |key: &str, dv: f64, errs: &mut Errors| {
        non_negative(m.at(key), m.f64(key, errs).or(Some(dv)), errs)
    };
    Some(VehicleModel {
        nomoto_t_s: pos("nomoto_t_s", d.nomoto_t_s, errs)?,
        nomoto_k_per_s: pos("nomoto_k_per_s", d.nomoto_k_per_s, errs)?,
        rudder_max_deg: pos("rudder_max_deg", d.rudder_max_deg, errs)?,
        surge_tau_s: pos("surge_tau_s", d.surge_tau_s, errs)?,
        speed_max_mps: validate::codec_speed(
            m.at("speed_max_mps"),
            pos("speed_max_mps", d.speed_max_mps, errs)?,
            errs,
        )?,
        heading_kp: pos("heading_kp", d.heading_kp, errs)?,
        heading_ki: nn("heading_ki", d.heading_ki, errs)?,
        heading_kd: nn("heading_kd", d.heading_kd, errs)?,
        max_depth_m: validate::codec_depth(
            m.at("max_depth_m"),
            nn("max_depth_m", d.max_depth_m, errs)?,
            errs,
        )?,
        depth_tau_s: pos("depth_tau_s", d.depth_tau_s, errs)?,
        max_vertical_speed_mps: pos("max_vertical_speed_mps", d.max_vertical_speed_mps, errs)?,
    })
}
