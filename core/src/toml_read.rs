//! A small reader over a parsed TOML table that collects every problem with its field
//! path instead of stopping at the first, so a mission is validated as a whole. Errors
//! about the file's shape (syntax, a value of the wrong type, an unknown key) also carry
//! the line and column, found from the spans `toml_edit` keeps.

use std::collections::HashMap;
use std::fmt;

use toml::{Table, Value};

/// One problem in a mission, at a field path such as `vehicle[1].offset.x`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldError {
    pub path: String,
    pub message: String,
    /// Where in the text, for errors about the file's shape. Semantic errors (a value
    /// out of range, a missing leader) have only their path: they are about a value,
    /// and the path names it whichever way the file spells it.
    pub at: Option<Location>,
}

/// A place in a text, both counted from 1; the column counts characters, not bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Location {
    pub line: usize,
    pub column: usize,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.line, self.column)
    }
}

/// The line and column of byte `offset` of `text` (an offset inside a character, or
/// past the end, counts as that character's, or the end's, place).
pub fn line_col(text: &str, offset: usize) -> Location {
    let mut o = offset.min(text.len());
    while !text.is_char_boundary(o) {
        o -= 1;
    }
    let before = &text[..o];
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    Location {
        line: before.matches('\n').count() + 1,
        column: before[line_start..].chars().count() + 1,
    }
}

/// Where each field path's key and value start in the text.
#[derive(Debug, Default)]
pub struct Located {
    keys: HashMap<String, Location>,
    values: HashMap<String, Location>,
}

impl Located {
    /// Indexes every key and value of a parsed document by the paths [`Obj`] reports.
    pub fn index(doc: &toml_edit::ImDocument<&str>, text: &str) -> Located {
        let mut l = Located::default();
        l.table("", doc.as_table(), text);
        l
    }

    fn put(
        map: &mut HashMap<String, Location>,
        path: &str,
        span: Option<std::ops::Range<usize>>,
        text: &str,
    ) {
        if let Some(s) = span {
            map.entry(path.to_string())
                .or_insert(line_col(text, s.start));
        }
    }

    fn table(&mut self, path: &str, t: &toml_edit::Table, text: &str) {
        for (k, item) in t.iter() {
            let p = join(path, k);
            Self::put(&mut self.keys, &p, t.key(k).and_then(|k| k.span()), text);
            self.item(&p, item, text);
        }
    }

    fn item(&mut self, path: &str, item: &toml_edit::Item, text: &str) {
        use toml_edit::Item;
        match item {
            Item::None => {}
            Item::Value(v) => self.value(path, v, text),
            Item::Table(t) => {
                Self::put(&mut self.values, path, t.span(), text);
                self.table(path, t, text);
            }
            Item::ArrayOfTables(a) => {
                Self::put(&mut self.values, path, a.span(), text);
                for (i, t) in a.iter().enumerate() {
                    let p = format!("{path}[{i}]");
                    Self::put(&mut self.values, &p, t.span(), text);
                    self.table(&p, t, text);
                }
            }
        }
    }

    fn value(&mut self, path: &str, v: &toml_edit::Value, text: &str) {
        use toml_edit::Value;
        Self::put(&mut self.values, path, v.span(), text);
        match v {
            Value::InlineTable(t) => {
                for (k, v) in t.iter() {
                    let p = join(path, k);
                    Self::put(&mut self.keys, &p, t.key(k).and_then(|k| k.span()), text);
                    self.value(&p, v, text);
                }
            }
            Value::Array(a) => {
                for (i, v) in a.iter().enumerate() {
                    self.value(&format!("{path}[{i}]"), v, text);
                }
            }
            _ => {}
        }
    }
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.path.is_empty() {
            write!(f, "{}", self.message)
        } else {
            write!(f, "{}: {}", self.path, self.message)
        }
    }
}

/// Collects field errors.
#[derive(Debug, Default)]
pub struct Errors {
    pub list: Vec<FieldError>,
    located: Located,
}

impl Errors {
    pub fn new(located: Located) -> Self {
        Self {
            list: Vec::new(),
            located,
        }
    }

    /// A semantic error: reported with its path only.
    pub fn push(&mut self, path: impl Into<String>, message: impl Into<String>) {
        self.list.push(FieldError {
            path: path.into(),
            message: message.into(),
            at: None,
        });
    }

    /// A key that should not be there: located at the key.
    pub fn push_key(&mut self, path: impl Into<String>, message: impl Into<String>) {
        let path = path.into();
        let at = self
            .located
            .keys
            .get(&path)
            .or(self.located.values.get(&path));
        self.list.push(FieldError {
            at: at.copied(),
            path,
            message: message.into(),
        });
    }

    /// A value of the wrong shape: located at the value.
    pub fn push_value(&mut self, path: impl Into<String>, message: impl Into<String>) {
        let path = path.into();
        let at = self
            .located
            .values
            .get(&path)
            .or(self.located.keys.get(&path));
        self.list.push(FieldError {
            at: at.copied(),
            path,
            message: message.into(),
        });
    }

    pub fn len(&self) -> usize {
        self.list.len()
    }

    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }
}

pub fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

fn type_name(v: &Value) -> &'static str {
    match v {
        Value::String(_) => "a string",
        Value::Integer(_) => "an integer",
        Value::Float(_) => "a float",
        Value::Boolean(_) => "a boolean",
        Value::Datetime(_) => "a date",
        Value::Array(_) => "an array",
        Value::Table(_) => "a table",
    }
}

/// A view of one TOML table at a path.
pub struct Obj<'a> {
    pub path: String,
    pub table: &'a Table,
}

impl<'a> Obj<'a> {
    pub fn new(path: impl Into<String>, table: &'a Table) -> Self {
        Self {
            path: path.into(),
            table,
        }
    }

    pub fn at(&self, key: &str) -> String {
        join(&self.path, key)
    }

    /// Reports every key not in `allowed` (misspelt keys must not be ignored silently).
    pub fn allow_only(&self, allowed: &[&str], errs: &mut Errors) {
        for key in self.table.keys() {
            if !allowed.contains(&key.as_str()) {
                errs.push_key(
                    self.at(key),
                    format!("unknown key (expected one of: {})", allowed.join(", ")),
                );
            }
        }
    }

    /// An optional section: its table, an empty one where it is absent (so that each of
    /// its fields takes its default), `None` where it is there but not a table (an
    /// error says so).
    pub fn section(&self, key: &str, errs: &mut Errors) -> Option<Obj<'a>> {
        static EMPTY: std::sync::LazyLock<Table> = std::sync::LazyLock::new(Table::new);
        match self.table(key, errs) {
            Some(t) => Some(t),
            None if self.has(key) => None,
            None => Some(Obj::new(self.at(key), &EMPTY)),
        }
    }

    pub fn has(&self, key: &str) -> bool {
        self.table.contains_key(key)
    }

    /// An optional number (integers are accepted as numbers). Wrong types are errors.
    pub fn f64(&self, key: &str, errs: &mut Errors) -> Option<f64> {
        let v = self.table.get(key)?;
        match value_f64(v) {
            Some(x) if x.is_finite() => Some(x),
            Some(_) => {
                errs.push_value(self.at(key), "expected a finite number");
                None
            }
            None => {
                errs.push_value(
                    self.at(key),
                    format!("expected a number, found {}", type_name(v)),
                );
                None
            }
        }
    }

    pub fn req_f64(&self, key: &str, errs: &mut Errors) -> Option<f64> {
        if !self.has(key) {
            errs.push(self.at(key), "missing (expected a number)");
            return None;
        }
        self.f64(key, errs)
    }

    /// An optional boolean.
    pub fn bool(&self, key: &str, errs: &mut Errors) -> Option<bool> {
        let v = self.table.get(key)?;
        match v {
            Value::Boolean(b) => Some(*b),
            _ => {
                errs.push_value(
                    self.at(key),
                    format!("expected true or false, found {}", type_name(v)),
                );
                None
            }
        }
    }

    /// An optional non-negative integer.
    pub fn u64(&self, key: &str, errs: &mut Errors) -> Option<u64> {
        let v = self.table.get(key)?;
        match v {
            Value::Integer(i) if *i >= 0 => Some(*i as u64),
            _ => {
                errs.push_value(
                    self.at(key),
                    format!("expected a non-negative integer, found {}", type_name(v)),
                );
                None
            }
        }
    }

    pub fn str(&self, key: &str, errs: &mut Errors) -> Option<&'a str> {
        let v = self.table.get(key)?;
        match v {
            Value::String(s) => Some(s.as_str()),
            _ => {
                errs.push_value(
                    self.at(key),
                    format!("expected a string, found {}", type_name(v)),
                );
                None
            }
        }
    }

    pub fn req_str(&self, key: &str, errs: &mut Errors) -> Option<&'a str> {
        if !self.has(key) {
            errs.push(self.at(key), "missing (expected a string)");
            return None;
        }
        self.str(key, errs)
    }

    pub fn table(&self, key: &str, errs: &mut Errors) -> Option<Obj<'a>> {
        let v = self.table.get(key)?;
        match v {
            Value::Table(t) => Some(Obj::new(self.at(key), t)),
            _ => {
                errs.push_value(
                    self.at(key),
                    format!("expected a table, found {}", type_name(v)),
                );
                None
            }
        }
    }

    pub fn req_table(&self, key: &str, errs: &mut Errors) -> Option<Obj<'a>> {
        if !self.has(key) {
            errs.push(self.at(key), "missing (expected a table)");
            return None;
        }
        self.table(key, errs)
    }

    pub fn array(&self, key: &str, errs: &mut Errors) -> Option<&'a Vec<Value>> {
        let v = self.table.get(key)?;
        match v {
            Value::Array(a) => Some(a),
            _ => {
                errs.push_value(
                    self.at(key),
                    format!("expected an array, found {}", type_name(v)),
                );
                None
            }
        }
    }

    /// An array of tables, such as `[[vehicle]]`, as views at `key[i]`.
    pub fn tables(&self, key: &str, errs: &mut Errors) -> Vec<Obj<'a>> {
        let Some(a) = self.array(key, errs) else {
            return Vec::new();
        };
        let mut out = Vec::new();
        for (i, v) in a.iter().enumerate() {
            let path = format!("{}[{i}]", self.at(key));
            match v {
                Value::Table(t) => out.push(Obj::new(path, t)),
                _ => errs.push_value(path, format!("expected a table, found {}", type_name(v))),
            }
        }
        out
    }
}

pub fn value_f64(v: &Value) -> Option<f64> {
    match v {
        Value::Float(f) => Some(*f),
        Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_col_counts_lines_and_characters_from_one() {
        let text = "a = 1\nbé = 2\r\n  c = 3";
        assert_eq!(line_col(text, 0), Location { line: 1, column: 1 });
        assert_eq!(line_col(text, 4), Location { line: 1, column: 5 });
        // Just after the newline: the start of line 2.
        assert_eq!(line_col(text, 6), Location { line: 2, column: 1 });
        // 'é' is two bytes but one column: '=' is the 4th character of line 2.
        assert_eq!(line_col(text, 10), Location { line: 2, column: 4 });
        // Inside a multi-byte character: that character's column.
        assert_eq!(line_col(text, 8), Location { line: 2, column: 2 });
        // After "\r\n": line 3; "c" is its third character.
        assert_eq!(line_col(text, 17), Location { line: 3, column: 3 });
        assert_eq!(line_col(text, 999), Location { line: 3, column: 8 });
        assert_eq!(line_col("", 0), Location { line: 1, column: 1 });
        assert_eq!(
            Location {
                line: 12,
                column: 5
            }
            .to_string(),
            "12:5"
        );
    }

    #[test]
    fn keys_and_values_are_located_in_tables_inline_tables_and_arrays() {
        let text = "x = 1\n[[v]]\nid = \"a\"\n[[v]]\noff = { x = 2, y = [1, 2] }\n";
        let doc = toml_edit::ImDocument::parse(text).unwrap();
        let l = Located::index(&doc, text);
        let at = |m: &HashMap<String, Location>, p: &str| m.get(p).map(|l| (l.line, l.column));
        assert_eq!(at(&l.keys, "x"), Some((1, 1)));
        assert_eq!(at(&l.values, "x"), Some((1, 5)));
        assert_eq!(at(&l.keys, "v[0].id"), Some((3, 1)));
        assert_eq!(at(&l.keys, "v[1].off"), Some((5, 1)));
        assert_eq!(at(&l.keys, "v[1].off.y"), Some((5, 16)));
        assert_eq!(at(&l.values, "v[1].off.y[1]"), Some((5, 24)));
    }
}
