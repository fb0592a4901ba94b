//! `shoal bus listen` and `shoal bus put`: a bare Zenoh client for an operator (and
//! the namespace trial) to see what reaches a host and to check what its access control
//! lets through. `listen` prints every sample as a JSON line; `put` publishes one
//! payload. Both exit 1 when no session can be opened (a refused certificate, nothing
//! listening), so "could this credential get in?" is an exit status.

use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::anyhow;
use clap::{Args, Subcommand};
use shoal_core::topics::MAX_PAYLOAD_BYTES;

use super::{block_on, init_tracing, set, stop_signal, zenoh_config, Failure};

#[derive(Subcommand, Debug)]
pub enum BusCommand {
    /// Subscribe to key expressions and print each sample on stdout as one JSON line,
    /// `{"key": KEY, "bytes": N, "payload": JSON}` (`payload` is the parsed JSON, a
    /// string if it is not JSON, null over 64 KiB). Runs until --for-s or --count is
    /// reached, or SIGINT/SIGTERM; exit 0. A line `listening as ZID` goes to stderr
    /// once the session is open.
    Listen {
        #[command(flatten)]
        to: Connect,
        /// Stop after this many wall seconds.
        #[arg(long, value_name = "S")]
        for_s: Option<f64>,
        /// Stop after this many samples.
        #[arg(long, value_name = "N")]
        count: Option<u64>,
        /// The key expressions (e.g. 'shoal/*/nav'). The access control of the router
        /// may refuse some: a refused subscription receives nothing.
        #[arg(required = true, value_name = "KEYEXPR")]
        keys: Vec<String>,
    },
    /// Publish PAYLOAD (text, normally JSON) on KEY, --repeat times --every-s apart,
    /// then exit 0. A put the router's access control refuses is dropped silently by
    /// the router: check on the receiving side.
    Put {
        #[command(flatten)]
        to: Connect,
        /// How many times to publish.
        #[arg(long, default_value_t = 1, value_name = "N")]
        repeat: u32,
        /// Wall seconds between repeats.
        #[arg(long, default_value_t = 0.2, value_name = "S")]
        every_s: f64,
        /// The key (one key, no wildcards).
        #[arg(value_name = "KEY")]
        key: String,
        /// The payload.
        #[arg(value_name = "PAYLOAD", required_unless_present = "payload_file")]
        payload: Option<String>,
        /// Read the payload from this file instead (any size: a router refuses what is
        /// over its `max_message_size`).
        #[arg(long, value_name = "FILE", conflicts_with = "payload")]
        payload_file: Option<PathBuf>,
    },
}

/// Where a bus tool connects.
#[derive(Args, Debug)]
pub struct Connect {
    /// Connect as a client to this endpoint (e.g. tcp/127.0.0.1:7447).
    #[arg(long, value_name = "ENDPOINT", required_unless_present = "zenoh")]
    pub connect: Option<String>,
    /// A Zenoh JSON5 client config instead (for TLS: `root_ca_certificate`,
    /// `connect_certificate`, `connect_private_key`; relative paths are read beside
    /// the file). Multicast scouting is turned off whatever it says.
    #[arg(long, value_name = "CONFIG", conflicts_with = "connect")]
    pub zenoh: Option<PathBuf>,
    /// Give up opening the session after this many seconds (exit 1).
    #[arg(long, default_value_t = 5.0, value_name = "S")]
    pub timeout_s: f64,
}

fn seconds(flag: &str, s: f64) -> Result<Duration, Failure> {
    if (0.0..1e9).contains(&s) {
        Ok(Duration::from_secs_f64(s))
    } else {
        Err(Failure::BadInput(format!(
            "--{flag}: must be a number of seconds >= 0, found {s}"
        )))
    }
}

async fn open(to: &Connect) -> Result<zenoh::Session, Failure> {
    let mut cfg = zenoh_config(to.zenoh.as_deref(), to.connect.as_deref())
        .map_err(|e| Failure::BadInput(format!("{e:#}")))?;
    let timeout = seconds("timeout-s", to.timeout_s)?;
    let ms = timeout.as_millis().to_string();
    set(&mut cfg, "connect/timeout_ms", &ms)?;
    set(&mut cfg, "connect/exit_on_failure", "true")?;
    let where_ = to
        .connect
        .clone()
        .or_else(|| to.zenoh.as_ref().map(|p| p.display().to_string()))
        .unwrap_or_default();
    // Zenoh's own connect timeout covers the retries; this one covers a handshake
    // that never ends.
    match tokio::time::timeout(timeout + Duration::from_secs(2), zenoh::open(cfg)).await {
        Ok(Ok(s)) => Ok(s),
        Ok(Err(e)) => Err(Failure::Other(anyhow!("no session with {where_}: {e}"))),
        Err(_) => Err(Failure::Other(anyhow!(
            "no session with {where_}: timed out after {:.1} s",
            to.timeout_s
        ))),
    }
}

/// One sample as the JSON line `listen` prints.
pub fn sample_line(key: &str, bytes: &[u8]) -> String {
    let payload = if bytes.len() > MAX_PAYLOAD_BYTES {
        serde_json::Value::Null
    } else {
        serde_json::from_slice(bytes).unwrap_or_else(|_| {
            serde_json::Value::String(String::from_utf8_lossy(bytes).into_owned())
        })
    };
    serde_json::json!({"key": key, "bytes": bytes.len(), "payload": payload}).to_string()
}

async fn listen(
    to: &Connect,
    for_s: Option<f64>,
    count: Option<u64>,
    keys: &[String],
) -> Result<(), Failure> {
    let limit = for_s.map(|s| seconds("for-s", s)).transpose()?;
    for k in keys {
        zenoh::key_expr::KeyExpr::try_from(k.as_str())
            .map_err(|e| Failure::BadInput(format!("KEYEXPR {k:?}: {e}")))?;
    }
    let session = open(to).await?;
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<String>();
    let mut subs = Vec::new();
    for k in keys {
        let tx = tx.clone();
        let sub = session
            .declare_subscriber(k.as_str())
            .callback(move |s| {
                let _ = tx.send(sample_line(s.key_expr().as_str(), &s.payload().to_bytes()));
            })
            .await
            .map_err(|e| anyhow!("subscribing to {k}: {e}"))?;
        subs.push(sub);
    }
    eprintln!("listening as {} to {}", session.zid(), keys.join(" "));
    let deadline = async {
        match limit {
            Some(d) => tokio::time::sleep(d).await,
            None => std::future::pending().await,
        }
    };
    tokio::pin!(deadline);
    let stop = stop_signal(false);
    tokio::pin!(stop);
    let mut seen = 0u64;
    let mut out = std::io::stdout().lock();
    while count.is_none_or(|c| seen < c) {
        tokio::select! {
            line = rx.recv() => {
                let Some(line) = line else { break };
                seen += 1;
                // A closed stdout (a pipe to `head`) ends the listening.
                if writeln!(out, "{line}").and_then(|_| out.flush()).is_err() {
                    break;
                }
            }
            _ = &mut deadline => break,
            _ = &mut stop => break,
        }
    }
    drop(subs);
    let _ = session.close().await;
    Ok(())
}

async fn put(
    to: &Connect,
    repeat: u32,
    every_s: f64,
    key: &str,
    payload: Vec<u8>,
) -> Result<(), Failure> {
    let every = seconds("every-s", every_s)?;
    zenoh::key_expr::KeyExpr::try_from(key)
        .map_err(|e| Failure::BadInput(format!("KEY {key:?}: {e}")))?;
    if key.contains('*') {
        return Err(Failure::BadInput(format!(
            "KEY {key:?}: a put needs one key, not a wildcard"
        )));
    }
    let session = open(to).await?;
    for i in 0..repeat {
        if i > 0 {
            tokio::time::sleep(every).await;
        }
        session
            .put(key, payload.clone())
            .await
            .map_err(|e| anyhow!("putting {key}: {e}"))?;
    }
    // Let the last put leave before the session closes.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let _ = session.close().await;
    Ok(())
}

pub fn main(cmd: BusCommand) -> i32 {
    init_tracing();
    let r = block_on(async {
        match &cmd {
            BusCommand::Listen {
                to,
                for_s,
                count,
                keys,
            } => listen(to, *for_s, *count, keys).await,
            BusCommand::Put {
                to,
                repeat,
                every_s,
                key,
                payload,
                payload_file,
            } => {
                let bytes = match (payload, payload_file) {
                    (Some(p), _) => p.clone().into_bytes(),
                    (None, Some(f)) => std::fs::read(f).map_err(|e| {
                        Failure::BadInput(format!("--payload-file {}: {e}", f.display()))
                    })?,
                    (None, None) => unreachable!("clap requires one"),
                };
                put(to, *repeat, *every_s, key, bytes).await
            }
        }
    });
    match r {
        Ok(()) => 0,
        Err(f) => f.exit_code("shoal bus"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sample_line_carries_json_text_or_nothing_over_the_bound() {
        let v: serde_json::Value =
            serde_json::from_str(&sample_line("shoal/a/nav", br#"{"t_s":1.5}"#)).unwrap();
        assert_eq!(v["key"], "shoal/a/nav");
        assert_eq!(v["payload"]["t_s"], 1.5);
        assert_eq!(v["bytes"], 11);
        let v: serde_json::Value = serde_json::from_str(&sample_line("k", b"forged")).unwrap();
        assert_eq!(v["payload"], "forged");
        let big = vec![b'x'; MAX_PAYLOAD_BYTES + 1];
        let v: serde_json::Value = serde_json::from_str(&sample_line("k", &big)).unwrap();
        assert!(v["payload"].is_null());
        assert_eq!(v["bytes"], MAX_PAYLOAD_BYTES + 1);
    }
}
