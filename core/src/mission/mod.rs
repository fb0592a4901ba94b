//! The mission file: one TOML file describes a whole run. Parsed and validated as a
//! whole: every bad field is reported at once, with its path, and shape errors (syntax,
//! wrong type, unknown key) also with their line and column.
//!
//! Where things are, and where a new field goes:
//!
//! - `schema.rs`: the types, and the name tables of the enums files name. Add the field
//!   to its struct (and a variant's name to its `NAMES` table).
//! - `defaults.rs`: the default of every optional field.
//! - `parse.rs`: TOML to the types. Read the field in its section's `read_*` function
//!   (and add its key to that section's `allow_only` list); a check that needs only the
//!   field's own value (positive, in a range) sits next to the read.
//! - `validate.rs`: checks across fields and sections, across vehicles, and against the
//!   frame codec's limits ([`crate::wire`]).
//! - `../example.toml`: the field with its default and a comment; a test checks that the
//!   example parses to the defaults.

/// Defaults for every optional field. `shoal --example` prints them (see [`EXAMPLE`]).
pub mod defaults;
mod inert;
mod parse;
mod schema;
mod validate;

use std::fmt;

pub use crate::toml_read::{FieldError, Location};
// The limits the frame codec imposes, defined with its field widths in `wire`.
pub use crate::wire::{MAX_COORD_M, MAX_DURATION_S, MAX_SPEED_MPS, MAX_VEHICLES, TIME_RES_S};
pub use defaults::marczak_sound_speed;
pub use inert::inert_fields;
pub use schema::*;

/// Dynamics steps a run may take (bounds memory and time).
pub const MAX_STEPS: f64 = 1e8;

/// A complete mission file with every default filled in, as `shoal --example` prints it.
pub const EXAMPLE: &str = include_str!("../example.toml");

/// Every problem found in a mission file.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct MissionError {
    pub errors: Vec<FieldError>,
}

impl fmt::Display for MissionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, e) in self.errors.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            if let Some(at) = e.at {
                write!(f, "{at}: ")?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

impl MissionError {
    /// The message with every line prefixed by the file name (and, for shape errors,
    /// `:line:column`), as the CLI prints it: `mission.toml:12:5: vehicle[1].offest: ...`.
    pub fn with_file(&self, file: &str) -> String {
        self.errors
            .iter()
            .map(|e| match e.at {
                Some(at) => format!("{file}:{at}: {e}"),
                None => format!("{file}: {e}"),
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}
