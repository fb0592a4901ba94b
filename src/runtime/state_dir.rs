//! The agent's state folder: where its progress file lives (`DIR/ID.progress.json`).
//! The shell only moves bytes: it reads the file once at start and writes whatever
//! `shoal_agent::ProgressKeeper` hands it, crash-safe (a temporary file, fsync, rename,
//! fsync of the folder), so a restart finds either the old progress or the new one,
//! never half of one. The writes happen on a thread of their own ([`Writer`]), so a slow
//! disk never delays a setpoint. What the bytes mean and whether to trust them is the
//! core's.

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use shoal_agent::ProgressKeeper;

use super::Failure;

/// The default state folder: `$STATE_DIRECTORY` (what systemd's `StateDirectory=` sets,
/// `/var/lib/shoal` in the generated unit), else `$XDG_STATE_HOME/shoal`, else
/// `$HOME/.local/state/shoal`.
pub fn default_dir() -> Option<PathBuf> {
    let var = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty());
    if let Some(d) = var("STATE_DIRECTORY") {
        // systemd separates several directories with ':'; the first is ours.
        let first = d
            .to_string_lossy()
            .split(':')
            .next()
            .unwrap_or("")
            .to_string();
        return Some(PathBuf::from(first));
    }
    if let Some(x) = var("XDG_STATE_HOME") {
        return Some(PathBuf::from(x).join("shoal"));
    }
    var("HOME").map(|h| PathBuf::from(h).join(".local/state/shoal"))
}

pub struct StateDir {
    path: PathBuf,
    tmp: PathBuf,
    dir: PathBuf,
}

impl StateDir {
    /// The progress file of vehicle `id` in `dir` (or the default folder), created if
    /// missing and checked writable before anything starts: bad input otherwise.
    pub fn open(dir: Option<&Path>, id: &str) -> Result<StateDir, Failure> {
        let dir = match dir {
            Some(d) if d.as_os_str().is_empty() => {
                return Err(Failure::BadInput(
                    "--state-dir: an empty path; give a folder".into(),
                ))
            }
            Some(d) => d.to_path_buf(),
            None => default_dir().ok_or_else(|| {
                Failure::BadInput(
                    "--state-dir: no default (neither STATE_DIRECTORY, XDG_STATE_HOME nor HOME is set); give a folder".into(),
                )
            })?,
        };
        let bad =
            |what: String| Failure::BadInput(format!("--state-dir: {}: {what}", dir.display()));
        if dir.exists() && !dir.is_dir() {
            return Err(bad("not a folder".into()));
        }
        fs::create_dir_all(&dir).map_err(|e| bad(format!("cannot create: {e}")))?;
        let name = ProgressKeeper::file_name(id);
        let s = StateDir {
            path: dir.join(&name),
            tmp: dir.join(format!(".{name}.tmp")),
            dir: dir.clone(),
        };
        // Writable? The temporary file is what every write goes through.
        File::create(&s.tmp)
            .and_then(|_| fs::remove_file(&s.tmp))
            .map_err(|e| bad(format!("cannot write: {e}")))?;
        Ok(s)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The progress file's bytes; `None` when there is none. A file that cannot be
    /// read is reported and taken as none (the core then decides as without one).
    pub fn read(&self) -> Option<Vec<u8>> {
        match fs::read(&self.path) {
            Ok(b) => Some(b),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(e) => {
                tracing::warn!(
                    "{}: cannot read the progress file, ignoring it: {e}",
                    self.path.display()
                );
                None
            }
        }
    }

    /// The writer thread of this folder; `who` names the process in its warnings.
    pub fn writer(self, who: String) -> Writer {
        let (tx, rx) = mpsc::channel::<Vec<u8>>();
        let handle = std::thread::spawn(move || {
            let mut pending: Option<Vec<u8>> = None;
            let mut failing = false;
            loop {
                // While a write is owed, try again every second; otherwise wait.
                let got = match pending {
                    Some(_) => rx.recv_timeout(Duration::from_secs(1)),
                    None => rx.recv().map_err(|_| mpsc::RecvTimeoutError::Disconnected),
                };
                let last = match got {
                    Ok(b) => {
                        // Only the newest progress matters.
                        pending = Some(rx.try_iter().last().unwrap_or(b));
                        false
                    }
                    Err(mpsc::RecvTimeoutError::Timeout) => false,
                    Err(mpsc::RecvTimeoutError::Disconnected) => true,
                };
                if let Some(b) = &pending {
                    match self.write(b) {
                        Ok(()) => {
                            pending = None;
                            failing = false;
                        }
                        Err(e) => {
                            if !failing {
                                tracing::warn!(
                                    "{who}: {}: cannot write the progress file ({e}); retrying every second",
                                    self.path.display()
                                );
                            }
                            failing = true;
                        }
                    }
                }
                if last {
                    return;
                }
            }
        });
        Writer {
            tx: Some(tx),
            handle: Some(handle),
        }
    }

    /// Replaces the progress file with `bytes`, crash-safe: written to a temporary
    /// file, flushed to disk, renamed over the old one, and the rename flushed too.
    pub fn write(&self, bytes: &[u8]) -> std::io::Result<()> {
        let mut f = File::create(&self.tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        fs::rename(&self.tmp, &self.path)?;
        File::open(&self.dir)?.sync_all()
    }
}

/// Writes progress files on its own thread, newest first, retrying a failed write.
pub struct Writer {
    tx: Option<mpsc::Sender<Vec<u8>>>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl Writer {
    /// Hands `bytes` to the writer thread (never blocks).
    pub fn put(&self, bytes: Vec<u8>) {
        if let Some(tx) = &self.tx {
            let _ = tx.send(bytes);
        }
    }

    /// Waits until what was handed over is written (or tried once more).
    pub fn finish(mut self) {
        self.tx = None;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file_of(root: &Path) -> PathBuf {
        root.join("a/b/auv1.progress.json")
    }

    #[test]
    fn a_write_replaces_the_whole_file_and_bad_folders_are_bad_input() {
        let root = std::env::temp_dir().join(format!("shoal-state-{}", std::process::id()));
        let _ = fs::remove_dir_all(&root);
        let s = StateDir::open(Some(&root.join("a/b")), "auv1").unwrap();
        assert_eq!(s.read(), None);
        s.write(b"{\"long\": \"first progress\"}\n").unwrap();
        s.write(b"{}\n").unwrap();
        assert_eq!(s.read().as_deref(), Some(&b"{}\n"[..]));
        assert_eq!(s.path(), root.join("a/b/auv1.progress.json"));
        // Only the progress file is left (no temporary file).
        assert_eq!(fs::read_dir(root.join("a/b")).unwrap().count(), 1);
        // Through the writer thread: the newest bytes end up in the file.
        let s = StateDir::open(Some(&root.join("a/b")), "auv1").unwrap();
        let w = s.writer("test".into());
        for i in 0..50 {
            w.put(format!("{i}\n").into_bytes());
        }
        w.finish();
        assert_eq!(fs::read_to_string(file_of(&root)).unwrap(), "49\n");
        let file = file_of(&root);
        for bad in [file.as_path(), Path::new("")] {
            match StateDir::open(Some(bad), "auv1") {
                Err(Failure::BadInput(m)) => assert!(m.starts_with("--state-dir"), "{m}"),
                _ => panic!("{} accepted", bad.display()),
            }
        }
        fs::remove_dir_all(&root).unwrap();
    }
}
