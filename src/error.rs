//! The one failure type of every shell (`shoal` and each runtime process) and how it
//! maps to an exit status: bad input exits 2 having started nothing, any other
//! failure exits 1, a stop by signal N exits 128 + N.

use thiserror::Error;

/// A failure and its exit status.
#[derive(Debug, Error)]
pub enum Failure {
    /// Exit 2: the user's input is wrong; nothing was started.
    #[error("{0}")]
    BadInput(String),
    /// Exit 1. Shown with its whole context chain: the outer message alone rarely
    /// says which file or process failed.
    #[error("{0:#}")]
    Other(#[from] anyhow::Error),
    /// Stopped by signal N: exit 128 + N, the shell convention scripts test for.
    #[error("stopped by signal {0}")]
    Signal(i32),
    /// Exit 2: bad input whose every problem has already been printed (`shoal check`).
    #[error("bad input (reported above)")]
    Reported,
}

impl Failure {
    /// The exit status, without printing anything.
    pub fn status(&self) -> i32 {
        match self {
            Failure::BadInput(_) | Failure::Reported => 2,
            Failure::Other(_) => 1,
            Failure::Signal(s) => 128 + s,
        }
    }

    /// Prints `PROGRAM: error: MESSAGE` to stderr and returns the exit status. A stop
    /// by signal prints nothing: whoever sent it knows why.
    pub fn exit_code(self, program: &str) -> i32 {
        self.report(&format!("{program}: error"))
    }

    /// As `exit_code`, for `shoal`'s own commands, whose messages start with a bare
    /// `error:` (the program is the one the user just typed).
    pub fn exit_code_bare(self) -> i32 {
        self.report("error")
    }

    fn report(self, prefix: &str) -> i32 {
        if !matches!(self, Failure::Signal(_) | Failure::Reported) {
            eprintln!("{prefix}: {self}");
        }
        self.status()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    #[test]
    fn statuses_follow_the_shell_conventions() {
        assert_eq!(Failure::BadInput("x".into()).status(), 2);
        assert_eq!(Failure::Other(anyhow::anyhow!("x")).status(), 1);
        assert_eq!(Failure::Signal(2).status(), 130);
        assert_eq!(Failure::Signal(15).exit_code("p"), 143);
    }

    #[test]
    fn other_shows_the_whole_context_chain() {
        let e: anyhow::Result<()> = Err(anyhow::anyhow!("no such file")).context("reading m.toml");
        let f: Failure = e.unwrap_err().into();
        assert_eq!(f.to_string(), "reading m.toml: no such file");
    }
}
