//! The gateway's serial link driver, for a UWM2000 (`serial:PATH[,BAUD]`) or its
//! emulator (`emu:PATH[,BAUD]`): 8N1, no flow control. It owns the port on its own
//! thread: frames to send are written whole, COBS-framed between zero delimiters;
//! received bytes are deframed (resynchronising after garbage) into frames. A port
//! that is absent or vanishes is retried with backoff while the gateway keeps running;
//! the link state is shared for the status key. Every byte is logged, timestamped, in
//! hex, both ways.

use std::fs::File;
use std::io::{Read, Write};

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use shoal_core::time::MissionClock;
use shoal_core::topics::AcousticMsg;
use shoal_gateway::framer::{self, Deframer};
use tokio::sync::mpsc;

use super::unix_now;

/// The serial driver's boundary: frames to send, and frames received with their time.
pub struct LinkDriver {
    pub outgoing: mpsc::UnboundedSender<AcousticMsg>,
    pub incoming: mpsc::UnboundedReceiver<AcousticMsg>,
}

/// A `--link` value.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkSpec {
    Sim,
    Serial {
        path: PathBuf,
        baud: u32,
        emulated: bool,
    },
}

impl LinkSpec {
    /// Parses `sim`, `serial:PATH[,BAUD]` or `emu:PATH[,BAUD]` (default 9600 baud).
    pub fn parse(s: &str) -> Result<LinkSpec, String> {
        if s == "sim" {
            return Ok(LinkSpec::Sim);
        }
        let (emulated, rest) = match s.split_once(':') {
            Some(("serial", r)) => (false, r),
            Some(("emu", r)) => (true, r),
            _ => {
                return Err(format!(
                    "--link: \"{s}\": expected sim, serial:PATH[,BAUD] or emu:PATH[,BAUD]"
                ))
            }
        };
        let (path, baud) = match rest.rsplit_once(',') {
            Some((p, b)) => (
                p,
                b.parse::<u32>().ok().filter(|&b| b > 0).ok_or_else(|| {
                    format!("--link: \"{s}\": the baud rate \"{b}\" is not a positive integer")
                })?,
            ),
            None => (rest, 9600),
        };
        if path.is_empty() {
            return Err(format!("--link: \"{s}\": no device path"));
        }
        Ok(LinkSpec::Serial {
            path: PathBuf::from(path),
            baud,
            emulated,
        })
    }
}

/// What the status key reports about the link.
#[derive(Debug, Clone, Default)]
pub struct LinkState {
    pub up: bool,
    pub last_error: Option<String>,
    /// Frames that could not be written (port down or write failed).
    pub unsent: u64,
    pub garbage: u64,
}

/// Starts the driver thread; frames in and out go through the returned channels.
pub fn spawn(
    path: PathBuf,
    baud: u32,
    emulated: bool,
    clock: MissionClock,
    log: Option<PathBuf>,
) -> std::io::Result<(LinkDriver, Arc<Mutex<LinkState>>)> {
    let (outgoing, out_rx) = mpsc::unbounded_channel::<AcousticMsg>();
    let (in_tx, incoming) = mpsc::unbounded_channel::<AcousticMsg>();
    let state = Arc::new(Mutex::new(LinkState::default()));
    let st = state.clone();
    let log = match log {
        Some(p) => Some(File::options().create(true).append(true).open(p)?),
        None => None,
    };
    std::thread::Builder::new()
        .name("serial".into())
        .spawn(move || drive(path, baud, emulated, clock, log, out_rx, in_tx, st))?;
    Ok((LinkDriver { outgoing, incoming }, state))
}

fn set_down(st: &Mutex<LinkState>, path: &std::path::Path, err: &dyn std::fmt::Display) {
    let mut s = st.lock().unwrap();
    s.up = false;
    s.last_error = Some(format!("{}: {err}", path.display()));
}

#[allow(clippy::too_many_arguments)]
fn drive(
    path: PathBuf,
    baud: u32,
    emulated: bool,
    clock: MissionClock,
    mut log: Option<File>,
    mut out_rx: mpsc::UnboundedReceiver<AcousticMsg>,
    in_tx: mpsc::UnboundedSender<AcousticMsg>,
    st: Arc<Mutex<LinkState>>,
) {
    let mut backoff = shoal_core::time::Backoff::new(0.1, 2.0);
    let mut deframer = Deframer::default();
    let mut buf = [0u8; 512];
    // The gateway dropping its sender ends the thread.
    while !out_rx.is_closed() {
        let opened = serialport::new(path.to_string_lossy(), baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            // Short: frames to send wait for the next read to time out.
            .timeout(Duration::from_millis(2))
            .open_native();
        let mut port = match opened {
            Ok(mut p) => {
                // The emulator keeps its side open across gateway restarts; an exclusive
                // lock left by a killed gateway would lock the next one out.
                if emulated {
                    let _ = p.set_exclusive(false);
                }
                // Bytes queued while nobody listened are stale: drop them.
                let _ = serialport::SerialPort::clear(&p, serialport::ClearBuffer::Input);
                p
            }
            Err(e) => {
                set_down(&st, &path, &e);
                // Frames for a port that is not there are lost, and counted.
                while out_rx.try_recv().is_ok() {
                    st.lock().unwrap().unsent += 1;
                }
                std::thread::sleep(Duration::from_secs_f64(backoff.fail()));
                continue;
            }
        };
        let up_since = std::time::Instant::now();
        deframer.reset();
        {
            let mut s = st.lock().unwrap();
            s.up = true;
        }
        tracing::info!("serial {}: open at {baud} baud", path.display());
        let err: std::io::Error = 'io: loop {
            if out_rx.is_closed() {
                return;
            }
            while let Ok(msg) = out_rx.try_recv() {
                let Ok(frame) = hex::decode(&msg.hex) else {
                    continue;
                };
                let bytes = framer::encode(&frame);
                match port.write_all(&bytes).and_then(|_| port.flush()) {
                    Ok(()) => {
                        if let Some(f) = log.as_mut() {
                            let now = clock.mission_time(unix_now());
                            let _ = writeln!(f, "{now:.3} tx {}", hex::encode(&bytes));
                        }
                    }
                    // A slow line is not a lost one: count the frame, keep the port.
                    Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {
                        st.lock().unwrap().unsent += 1;
                    }
                    Err(e) => {
                        st.lock().unwrap().unsent += 1;
                        break 'io e;
                    }
                }
            }
            match port.read(&mut buf) {
                Ok(0) => {
                    break 'io std::io::Error::new(std::io::ErrorKind::UnexpectedEof, "end of file")
                }
                Ok(n) => {
                    let now = clock.mission_time(unix_now());
                    if let Some(f) = log.as_mut() {
                        let _ = writeln!(f, "{now:.3} rx {}", hex::encode(&buf[..n]));
                    }
                    for frame in deframer.push(&buf[..n]) {
                        let kind = match shoal_gateway::codec::peek(&frame) {
                            Some((k, _, _)) => k,
                            None => shoal_core::record::FrameKind::State,
                        };
                        let _ = in_tx.send(AcousticMsg {
                            t_s: now,
                            src: String::new(),
                            dst: None,
                            kind,
                            seq: 0,
                            slot: 0,
                            hex: hex::encode(&frame),
                            toa_s: None,
                        });
                    }
                    st.lock().unwrap().garbage = deframer.garbage;
                }
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(e) => break 'io e,
            }
        };
        set_down(&st, &path, &err);
        tracing::warn!("serial {}: lost ({err}); retrying", path.display());
        drop(port);
        // A port that opens and fails at once must not spin: back off, and forgive only
        // a link that stayed up a while.
        if up_since.elapsed() > Duration::from_secs(3) {
            backoff.reset();
        }
        std::thread::sleep(Duration::from_secs_f64(backoff.fail()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn link_values_parse_or_say_why_not() {
        assert_eq!(LinkSpec::parse("sim"), Ok(LinkSpec::Sim));
        assert_eq!(
            LinkSpec::parse("serial:/dev/ttyS0"),
            Ok(LinkSpec::Serial {
                path: "/dev/ttyS0".into(),
                baud: 9600,
                emulated: false
            })
        );
        assert_eq!(
            LinkSpec::parse("emu:/tmp/x,19200"),
            Ok(LinkSpec::Serial {
                path: "/tmp/x".into(),
                baud: 19200,
                emulated: true
            })
        );
        for bad in [
            "serial",
            "serial:",
            "serial:/dev/x,fast",
            "serial:/dev/x,0",
            "tcp:1.2.3.4",
            "sim2",
        ] {
            assert!(LinkSpec::parse(bad).is_err(), "{bad}");
        }
    }
}
