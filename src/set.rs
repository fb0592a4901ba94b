//! `--set KEY=VALUE` (`shoal sim`, `shoal up`, `shoal sweep`): a change to a mission's TOML
//! document, made before the mission is parsed and validated, so a changed mission is
//! checked exactly as a file is.
//!
//! - KEY is a dotted path into the document's tables and inline tables
//!   (`channel.loss_rate`, `sim.current`, `sim.current.e`, `duration_s`); a table that is
//!   missing is created (inline), and the validator refuses one it does not know.
//! - `vehicle.ID.KEY` addresses the `[[vehicle]]` whose `id` is ID; `vehicle.*.KEY`
//!   every vehicle that takes KEY (a leader takes no `predictor`, a follower no
//!   `waypoints`, a follower with `law = "paper-improved"` no `guidance.lookahead_m`: the
//!   validator says which), and at least one must.
//! - VALUE is a TOML value (`0.1`, `true`, `"plan"`, `[0.1, 0.0]`, `{ e = 0.1, n = 0 }`);
//!   text that is not one is a string, so `predictor=plan` works. An array is replaced
//!   whole (`channel.outage=[]` removes every outage).
//!
//! A validation error on a field a set wrote (or on a table above it) is reported
//! against that set, with the field named as the set spelt it: `FILE: --set
//! vehicle.auv2.predictor=foo: vehicle.auv2.predictor: unknown predictor ...`.

use std::path::{Path, PathBuf};

use shoal_core::mission::{FieldError, MissionError};
use shoal_core::Mission;
use toml_edit::{DocumentMut, InlineTable, Item, TableLike, Value};

use crate::link::{load_mission, LoadedMission};

/// The mission `command` (`shoal sim`, `shoal up`) runs: the file as it is without a
/// set, else the file with `sets` applied, whose text (what `mission-as-run.toml`
/// holds, and what keys the link) starts with a header naming the command and the sets.
pub fn load_with_sets(
    mission: &Path,
    sets: &[String],
    command: &str,
) -> Result<LoadedMission, String> {
    if sets.is_empty() {
        return load_mission(mission);
    }
    let sets: Vec<Set> = sets
        .iter()
        .map(|s| Set::parse(s))
        .collect::<Result<_, _>>()?;
    let given: Vec<String> = sets.iter().map(Set::shown).collect();
    let label = format!("{} with {}", mission.display(), given.join(" "));
    let header = format!(
        "# The mission as run by {command}: {label}\n\
         # (link.key_file is relative to that file's folder)\n"
    );
    Base::read(mission)?
        .with(&sets, &header, &label)
        .map_err(|e| e.join("\nerror: "))
}

/// Where a set goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Target {
    /// A dotted path from the top of the document.
    Path(Vec<String>),
    /// The path inside the vehicle whose id is `id` (`None`: `*`, every vehicle that
    /// takes it).
    Vehicle {
        id: Option<String>,
        path: Vec<String>,
    },
}

/// One `--set KEY=VALUE`.
#[derive(Debug, Clone)]
pub struct Set {
    /// The key as given.
    pub key: String,
    /// The value as given.
    pub text: String,
    pub target: Target,
    pub value: Value,
}

impl Set {
    /// `KEY=VALUE`, split at the first `=`.
    pub fn parse(arg: &str) -> Result<Set, String> {
        let (key, text) = arg
            .split_once('=')
            .ok_or_else(|| format!("--set {arg}: expected KEY=VALUE"))?;
        Set::new(key.trim(), text)
    }

    /// A set of `key` to the value written `text`.
    pub fn new(key: &str, text: &str) -> Result<Set, String> {
        Ok(Set {
            key: key.to_string(),
            text: text.to_string(),
            target: parse_key(key).map_err(|e| format!("--set {key}={text}: {e}"))?,
            value: parse_value(text),
        })
    }

    /// A set of a whole number (the sweep's seeds).
    pub fn integer(key: &str, v: i64) -> Set {
        Set::new(key, &v.to_string()).expect("a plain key")
    }

    /// `--set KEY=VALUE`, as the set is named in messages.
    pub fn shown(&self) -> String {
        format!("--set {}={}", self.key, self.text)
    }

    /// The value for a table cell: a string's text, anything else as given.
    pub fn cell(&self) -> String {
        match &self.value {
            Value::String(s) => s.value().clone(),
            _ => self.text.trim().to_string(),
        }
    }
}

fn bare(seg: &str) -> bool {
    !seg.is_empty()
        && seg
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

fn parse_key(key: &str) -> Result<Target, String> {
    let segs: Vec<String> = key.split('.').map(str::to_string).collect();
    let bad = || {
        format!(
            "expected a dotted key such as channel.loss_rate or vehicle.ID.predictor, found \"{key}\""
        )
    };
    if segs[0] == "vehicle" {
        if segs.len() < 3 {
            return Err(format!(
                "a vehicle's field is vehicle.ID.KEY (or vehicle.*.KEY for every vehicle that takes KEY), found \"{key}\""
            ));
        }
        let id = match segs[1].as_str() {
            "*" => None,
            s if bare(s) => Some(s.to_string()),
            _ => return Err(bad()),
        };
        let path = segs[2..].to_vec();
        if !path.iter().all(|s| bare(s)) {
            return Err(bad());
        }
        return Ok(Target::Vehicle { id, path });
    }
    if !segs.iter().all(|s| bare(s)) {
        return Err(bad());
    }
    Ok(Target::Path(segs))
}

/// A TOML value, or the text as a string if it is not one.
pub fn parse_value(text: &str) -> Value {
    match text.trim().parse::<Value>() {
        Ok(v) => v,
        Err(_) => Value::from(text),
    }
}

/// Splits a `shoal sweep` value list at its top-level commas: commas inside brackets,
/// braces or quotes belong to a value (`[0.1,0.0],[0.0,0.1]` is two values).
pub fn split_values(list: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let (mut depth, mut quote, mut escaped) = (0i32, None::<char>, false);
    for c in list.chars() {
        match quote {
            Some(q) => {
                if escaped {
                    escaped = false;
                } else if c == '\\' && q == '"' {
                    escaped = true;
                } else if c == q {
                    quote = None;
                }
            }
            None => match c {
                '"' | '\'' => quote = Some(c),
                '[' | '{' => depth += 1,
                ']' | '}' => depth -= 1,
                ',' if depth <= 0 => {
                    out.push(std::mem::take(&mut cur));
                    continue;
                }
                _ => {}
            },
        }
        cur.push(c);
    }
    out.push(cur);
    out
}

/// What a set wrote: the field path the validator uses (`vehicle[1].predictor`) and,
/// for a vehicle, its index and id.
#[derive(Debug, Clone)]
struct Written {
    set: usize,
    path: String,
    vehicle: Option<(usize, String)>,
}

/// A mission file read once, to which sets are applied.
pub struct Base {
    pub path: PathBuf,
    doc: Option<DocumentMut>,
    /// The file's own errors, as a plain `shoal sim` would report them.
    own: Option<MissionError>,
}

impl Base {
    pub fn read(path: &Path) -> Result<Base, String> {
        let name = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|e| format!("{name}: cannot read: {e}"))?;
        Ok(Base {
            path: path.to_path_buf(),
            doc: text.parse::<DocumentMut>().ok(),
            own: Mission::parse(&text).err(),
        })
    }

    fn file(&self) -> String {
        self.path.display().to_string()
    }

    /// The mission with `sets` applied in order (a later set of the same field wins).
    /// The text run (whose hash keys the link) is `header` followed by the changed
    /// document. Errors come one per line; `label` names the changed mission in those
    /// not caused by one set alone (`FILE with --set ...`).
    pub fn with(
        &self,
        sets: &[Set],
        header: &str,
        label: &str,
    ) -> Result<LoadedMission, Vec<String>> {
        let file = self.file();
        let Some(doc) = &self.doc else {
            // Not TOML at all: the file's own error, with its line and column.
            let own = self
                .own
                .as_ref()
                .expect("a file that is not TOML fails to parse");
            return Err(own.with_file(&file).lines().map(str::to_string).collect());
        };
        let mut doc = doc.clone();
        let mut written = Vec::new();
        for (i, s) in sets.iter().enumerate() {
            let w = apply(&mut doc, s).map_err(|e| vec![format!("{file}: {}: {e}", s.shown())])?;
            written.extend(w.into_iter().map(|(path, vehicle)| Written {
                set: i,
                path,
                vehicle,
            }));
        }
        let text = format!("{header}{doc}");
        match Mission::parse(&text) {
            Ok(mission) => Ok(LoadedMission {
                path: self.path.clone(),
                text,
                mission,
            }),
            Err(e) => Err(e
                .errors
                .iter()
                .map(|e| self.describe(e, sets, &written, label))
                .collect()),
        }
    }

    fn describe(&self, e: &FieldError, sets: &[Set], written: &[Written], label: &str) -> String {
        let file = self.file();
        let msg = &e.message;
        if let Some(w) = written.iter().rev().find(|w| related(&e.path, &w.path)) {
            let field = match &w.vehicle {
                Some((i, id)) => {
                    let canon = format!("vehicle[{i}]");
                    match e.path.strip_prefix(&canon) {
                        Some(rest) => format!("vehicle.{id}{rest}"),
                        None => e.path.clone(),
                    }
                }
                None => e.path.clone(),
            };
            return format!("{file}: {}: {field}: {msg}", sets[w.set].shown());
        }
        // The file's own error (the same with or without the sets): as for the file.
        if let Some(own) = self.own.as_ref().and_then(|o| {
            o.errors
                .iter()
                .find(|o| o.path == e.path && &o.message == msg)
        }) {
            return match own.at {
                Some(at) => format!("{file}:{at}: {own}"),
                None => format!("{file}: {own}"),
            };
        }
        // Caused by the sets together with the rest of the file.
        let shown = FieldError {
            at: None,
            ..e.clone()
        };
        format!("{label}: {shown}")
    }
}

/// Whether an error at `error` is about the field a set wrote at `set`: the field, a
/// field inside it, or a table above it.
fn related(error: &str, set: &str) -> bool {
    !error.is_empty()
        && (error == set
            || error
                .strip_prefix(set)
                .is_some_and(|r| r.starts_with('.') || r.starts_with('['))
            || set
                .strip_prefix(error)
                .is_some_and(|r| r.starts_with('.') || r.starts_with('[')))
}

/// Applies one set to `doc`; returns the paths it wrote, as the validator names them.
/// A field path a set wrote and, for a vehicle's field, the vehicle's index and id.
type Wrote = (String, Option<(usize, String)>);

fn apply(doc: &mut DocumentMut, s: &Set) -> Result<Vec<Wrote>, String> {
    match &s.target {
        Target::Path(path) => {
            put(doc.as_table_mut(), path, 0, &s.value)?;
            Ok(vec![(path.join("."), None)])
        }
        Target::Vehicle { id, path } => {
            let ids = vehicle_ids(doc).ok_or("the mission has no [[vehicle]] tables")?;
            let key = path.join(".");
            let chosen: Vec<usize> = match id {
                Some(id) => {
                    let i = ids.iter().position(|x| x.as_deref() == Some(id.as_str()));
                    let Some(i) = i else {
                        let known: Vec<&str> = ids.iter().flatten().map(String::as_str).collect();
                        return Err(format!(
                            "vehicle.{id}: no vehicle with id \"{id}\" (the mission's: {})",
                            known.join(", ")
                        ));
                    };
                    vec![i]
                }
                None => {
                    let takes: Vec<usize> = (0..ids.len())
                        .filter(|&i| takes_key(doc, i, path, &s.value))
                        .collect();
                    if takes.is_empty() {
                        return Err(format!("vehicle.*.{key}: no vehicle takes {key}"));
                    }
                    takes
                }
            };
            let mut out = Vec::new();
            for i in chosen {
                let t = vehicle_mut(doc, i).expect("an index from vehicle_ids");
                let id = ids[i].clone().unwrap_or_else(|| format!("[{i}]"));
                put(t, path, 0, &s.value).map_err(|e| format!("vehicle.{id}.{e}"))?;
                out.push((format!("vehicle[{i}].{key}"), Some((i, id))));
            }
            Ok(out)
        }
    }
}

/// Whether vehicle `i` takes `path`: setting it alone draws no unknown-key error there.
fn takes_key(doc: &DocumentMut, i: usize, path: &[String], value: &Value) -> bool {
    let mut trial = doc.clone();
    let Some(t) = vehicle_mut(&mut trial, i) else {
        return false;
    };
    if put(t, path, 0, value).is_err() {
        return false;
    }
    let at = format!("vehicle[{i}].{}", path[0]);
    match Mission::parse(&trial.to_string()) {
        Ok(_) => true,
        Err(e) => !e.errors.iter().any(|e| {
            related(&e.path, &at)
                && e.path.starts_with(&at)
                && (e.message.starts_with("unknown key") || e.message.starts_with("only a "))
        }),
    }
}

/// The id of every element of `vehicle` (None for one without a string id); None if
/// `vehicle` is not an array of tables.
fn vehicle_ids(doc: &DocumentMut) -> Option<Vec<Option<String>>> {
    let id = |t: &dyn TableLike| t.get("id").and_then(|v| v.as_str()).map(str::to_string);
    match doc.get("vehicle")? {
        Item::ArrayOfTables(a) => Some(a.iter().map(|t| id(t)).collect()),
        Item::Value(Value::Array(a)) => Some(
            a.iter()
                .map(|v| v.as_inline_table().and_then(|t| id(t)))
                .collect(),
        ),
        _ => None,
    }
}

fn vehicle_mut(doc: &mut DocumentMut, i: usize) -> Option<&mut dyn TableLike> {
    match doc.get_mut("vehicle")? {
        Item::ArrayOfTables(a) => a.get_mut(i).map(|t| t as &mut dyn TableLike),
        Item::Value(Value::Array(a)) => a
            .get_mut(i)?
            .as_inline_table_mut()
            .map(|t| t as &mut dyn TableLike),
        _ => None,
    }
}

/// Writes `value` at `path[done..]` inside `t`, creating missing tables (inline, so
/// they stay inside their parent); the error names the part of the path in the way.
fn put(t: &mut dyn TableLike, path: &[String], done: usize, value: &Value) -> Result<(), String> {
    let key = path[done].as_str();
    if done + 1 == path.len() {
        match t.get_mut(key) {
            Some(item) => *item = Item::Value(value.clone()),
            None => {
                t.insert(key, Item::Value(value.clone()));
            }
        }
        return Ok(());
    }
    if t.get(key).is_none() {
        t.insert(key, Item::Value(Value::InlineTable(InlineTable::new())));
    }
    let item = t.get_mut(key).expect("just inserted");
    let kind = match item {
        Item::ArrayOfTables(_) | Item::Value(Value::Array(_)) => {
            "an array (set it whole, e.g. channel.outage=[])"
        }
        _ => "not a table",
    };
    match item.as_table_like_mut() {
        Some(sub) => put(sub, path, done + 1, value),
        None => Err(format!("{}: is {kind}", path[..=done].join("."))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FIG2: &str = include_str!("../configs/paper/fig2-constrained.toml");

    fn base(text: &str) -> Base {
        Base {
            path: PathBuf::from("m.toml"),
            doc: text.parse().ok(),
            own: Mission::parse(text).err(),
        }
    }

    fn run(sets: &[&str]) -> Result<LoadedMission, Vec<String>> {
        let sets: Vec<Set> = sets.iter().map(|s| Set::parse(s).unwrap()).collect();
        base(FIG2).with(&sets, "", "m.toml with sets")
    }

    #[test]
    fn values_are_toml_or_else_strings() {
        assert_eq!(parse_value("0.1").as_float(), Some(0.1));
        assert_eq!(parse_value("3").as_integer(), Some(3));
        assert_eq!(parse_value("true").as_bool(), Some(true));
        assert_eq!(parse_value("plan").as_str(), Some("plan"));
        assert_eq!(parse_value("\"plan\"").as_str(), Some("plan"));
        assert_eq!(
            parse_value("[0.1,0.0]").as_array().map(|a| a.len()),
            Some(2)
        );
        assert_eq!(parse_value("0,0.03").as_str(), Some("0,0.03"));
    }

    #[test]
    fn lists_split_at_top_level_commas_only() {
        assert_eq!(split_values("0,0.03,0.1"), ["0", "0.03", "0.1"]);
        assert_eq!(
            split_values("[0.1,0.0],[0.0,0.1]"),
            ["[0.1,0.0]", "[0.0,0.1]"]
        );
        assert_eq!(
            split_values("{ e = 0.1, n = 0 },\"a,b\",'c,d'"),
            ["{ e = 0.1, n = 0 }", "\"a,b\"", "'c,d'"]
        );
        assert_eq!(split_values("plan"), ["plan"]);
    }

    #[test]
    fn sets_change_tables_inline_tables_and_vehicles() {
        let lm = run(&[
            "channel.loss_rate=0.1",
            "channel.mean_burst=2",
            "sim.current={e=0.1,n=0.0}",
            "duration_s=100",
            "metrics.settle_s=10",
            "vehicle.auv2.predictor=plan",
            "vehicle.auv2.guidance.lookahead_m=20",
            "vehicle.auv2.start.e=-50",
            "vehicle.auv2.model.surge_tau_s=7",
        ])
        .unwrap_or_else(|e| panic!("{e:?}"));
        let m = &lm.mission;
        assert_eq!(m.channel.loss_rate, 0.1);
        assert_eq!(m.duration_s, 100.0);
        assert_eq!(m.sim.current, (0.1, 0.0));
        assert_eq!(m.metrics.settle_s, 10.0);
        assert_eq!(m.vehicles[1].start.pos.e, -50.0);
        assert_eq!(m.vehicles[1].model.surge_tau_s, 7.0);
        // The new [vehicle.model] belongs to auv2 alone.
        assert_ne!(m.vehicles[0].model.surge_tau_s, 7.0);
        let text = &lm.text;
        assert!(text.contains("predictor = \"plan\""), "{text}");
        assert!(text.contains("lookahead_m = 20"), "{text}");
        // The rest of the file is kept, comments included.
        assert!(text.contains("# the paper's D"), "{text}");
        // A value of the wrong type is the validator's to refuse, against the set.
        let e = run(&["sim.current=[0.1,0.0]"]).err().unwrap();
        assert!(
            e[0].starts_with("m.toml: --set sim.current=[0.1,0.0]: sim.current: "),
            "{e:?}"
        );
    }

    #[test]
    fn star_sets_every_vehicle_that_takes_the_key() {
        let lm = run(&["vehicle.*.predictor=hold", "vehicle.*.start.speed_mps=1"]).unwrap();
        assert!(lm.text.contains("predictor = \"hold\""));
        // The leader takes no predictor: one line only.
        assert_eq!(lm.text.matches("predictor =").count(), 1);
        assert_eq!(lm.mission.vehicles[0].start.speed_mps, 1.0);
        assert_eq!(lm.mission.vehicles[1].start.speed_mps, 1.0);
        let e = run(&["vehicle.*.predicter=plan"]).err().unwrap();
        assert_eq!(
            e,
            ["m.toml: --set vehicle.*.predicter=plan: vehicle.*.predicter: no vehicle takes predicter"]
        );
    }

    #[test]
    fn errors_name_the_set_and_the_field_as_the_set_spelt_it() {
        let e = run(&["channel.loss_rate=2"]).err().unwrap();
        assert!(
            e[0].starts_with("m.toml: --set channel.loss_rate=2: channel.loss_rate: "),
            "{e:?}"
        );
        let e = run(&["vehicle.auv2.predictor=foo"]).err().unwrap();
        assert!(
            e[0].starts_with("m.toml: --set vehicle.auv2.predictor=foo: vehicle.auv2.predictor: "),
            "{e:?}"
        );
        let e = run(&["chanel.loss_rate=0.1"]).err().unwrap();
        assert!(
            e[0].starts_with("m.toml: --set chanel.loss_rate=0.1: chanel: unknown key"),
            "{e:?}"
        );
        let e = run(&["vehicle.auv9.predictor=plan"]).err().unwrap();
        assert_eq!(
            e,
            ["m.toml: --set vehicle.auv9.predictor=plan: vehicle.auv9: no vehicle with id \"auv9\" (the mission's: auv1, auv2)"]
        );
        let e = run(&["duration_s.x=1"]).err().unwrap();
        assert_eq!(
            e,
            ["m.toml: --set duration_s.x=1: duration_s: is not a table"]
        );
        let e = run(&["channel.outage.from_s=1"]).err().unwrap();
        assert!(e[0].contains("channel.outage: is an array"), "{e:?}");
        assert!(Set::parse("channel.loss_rate").is_err());
        assert!(Set::parse("vehicle.auv2=1").is_err());
        assert!(Set::parse("a..b=1").is_err());
    }

    #[test]
    fn a_whole_array_of_tables_can_be_replaced() {
        let lm = run(&["channel.outage=[]"]).unwrap();
        assert!(lm.mission.channel.outages.is_empty());
    }

    #[test]
    fn the_files_own_errors_keep_their_place() {
        let bad = FIG2.replace("arrival_radius_m", "arival_radius_m");
        let sets = [Set::parse("channel.loss_rate=0.01").unwrap()];
        let e = base(&bad).with(&sets, "", "x").err().unwrap();
        assert!(
            e[0].starts_with("m.toml:46:1: vehicle[0].arival_radius_m: unknown key"),
            "{e:?}"
        );
    }
}
