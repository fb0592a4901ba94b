//! A small reader over a parsed TOML table that collects every problem with its field
//! path instead of stopping at the first, so a mission is validated as a whole.

use std::fmt;

use toml::{Table, Value};

/// One problem in a mission, at a field path such as `vehicle[1].offset.x`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldError {
    pub path: String,
    pub message: String,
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
pub struct Errors(pub Vec<FieldError>);

impl Errors {
    pub fn push(&mut self, path: impl Into<String>, message: impl Into<String>) {
        self.0.push(FieldError {
            path: path.into(),
            message: message.into(),
        });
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
                errs.push(
                    self.at(key),
                    format!("unknown key (expected one of: {})", allowed.join(", ")),
                );
            }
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
                errs.push(self.at(key), "expected a finite number");
                None
            }
            None => {
                errs.push(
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

    /// An optional non-negative integer.
    pub fn u64(&self, key: &str, errs: &mut Errors) -> Option<u64> {
        let v = self.table.get(key)?;
        match v {
            Value::Integer(i) if *i >= 0 => Some(*i as u64),
            _ => {
                errs.push(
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
                errs.push(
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
                errs.push(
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
                errs.push(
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
                _ => errs.push(path, format!("expected a table, found {}", type_name(v))),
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
