//! The autopilot bridges' pure codecs, beside the gateway's: bytes in, values out, no
//! sockets and no clocks (time is passed in). The shells that drive them (`shoal bridge
//! moos`, `shoal bridge mavlink`) own the sockets.
//!
//! - [`moos`]: MOOS v10's wire format (a MOOSDB's clients talk it over TCP): messages,
//!   the packets that carry them, the asynchronous handshake and its welcome, timing
//!   messages, and MOOS time against mission time.
//! - [`moos_bridge`]: the MOOS bridge's decisions: `nav` from a MOOSDB's mail, the
//!   `DESIRED_*` it posts for a setpoint, another helm spotted, a `.moos` file checked.
//! - [`mavlink_bridge`]: the MAVLink bridge's decisions (ArduSub, ArduRover): `nav` from
//!   the autopilot's messages, the targets it sends for a setpoint in `alt-hold` or
//!   `guided`, when it must not steer. The messages are the `mavlink` crate's.

pub mod mavlink_bridge;
pub mod moos;
pub mod moos_bridge;

use shoal_core::topics::NavMsg;

/// The `nav` a bridge gives out at a control period: only one newer than the last it
/// gave, so that a frontseat that falls silent shows as navigation that does not move
/// on (both bridges decide it here).
#[derive(Debug, Clone)]
pub struct FreshNav {
    given_t: f64,
}

impl Default for FreshNav {
    fn default() -> Self {
        FreshNav {
            given_t: f64::NEG_INFINITY,
        }
    }
}

impl FreshNav {
    /// `nav` if it is newer than the last one taken (which it then is), else `None`.
    pub fn take(&mut self, nav: Option<NavMsg>) -> Option<NavMsg> {
        let nav = nav.filter(|n| n.t_s > self.given_t)?;
        self.given_t = nav.t_s;
        Some(nav)
    }
}

/// Python packages from PyPI for the codecs' cross-tests (pymoos2, pymavlink): the
/// system's Python if it imports the package, else a copy pip installs once into the
/// temporary directory. Its absence is a failure, not a skip: pip fetches it from the
/// registry as cargo fetches crates.
#[cfg(test)]
pub(crate) mod pytest {
    use std::path::{Path, PathBuf};
    use std::process::Command;

    /// The `PYTHONPATH` under which `python3` imports `import` (`None`: the system's
    /// Python does by itself), installing `spec` (`pymavlink==2.4.50`) there if need be;
    /// `deps`: with its dependencies.
    pub fn python_with(spec: &str, import: &str, deps: bool) -> Option<PathBuf> {
        let has = |path: Option<&Path>| {
            let mut c = Command::new("python3");
            c.args(["-c", &format!("import {import}")]);
            if let Some(p) = path {
                c.env("PYTHONPATH", p);
            }
            c.output().is_ok_and(|o| o.status.success())
        };
        if has(None) {
            return None;
        }
        let name = spec.replace("==", "-");
        let dir = std::env::temp_dir().join(format!("shoal-{name}"));
        if !has(Some(&dir)) {
            let tmp = std::env::temp_dir().join(format!("shoal-{name}-{}", std::process::id()));
            let mut c = Command::new("python3");
            c.args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
            ]);
            if !deps {
                c.arg("--no-deps");
            }
            let o = c
                .arg("--target")
                .arg(&tmp)
                .arg(spec)
                .output()
                .expect("python3 runs (the codecs' cross-tests need Python 3.8 or later)");
            assert!(
                o.status.success(),
                "pip install {spec} (for a codec's cross-test) failed: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            // Another test process may have won the race: either copy is the same.
            if std::fs::rename(&tmp, &dir).is_err() {
                let _ = std::fs::remove_dir_all(&tmp);
            }
        }
        assert!(
            has(Some(&dir)),
            "{spec} installed in {} does not import",
            dir.display()
        );
        Some(dir)
    }
}
