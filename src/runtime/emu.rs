//! `uwm2000-emu`: a LinkQuest UWM2000 on a pseudo-terminal, so a gateway's serial side
//! runs without hardware. It offers a stable path (a symlink it keeps pointing at its
//! current pseudo-terminal), runs the pure `Modem` on the mission clock (serial pacing
//! at the baud rate, wake-up latency, bounded buffer, half-duplex, injected noise), and
//! carries its packets through channel-sim over Zenoh like a gateway's `sim` link. It
//! can vanish and reappear, on a schedule or on command.

use std::io::{Read, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{anyhow, Context};
use clap::Args;
use nix::fcntl::{fcntl, FcntlArg, OFlag};
use serialport::{SerialPort, TTYPort};
use shoal_channel_sim::modem::{Modem, ModemConfig};
use shoal_core::bus::Batch;
use shoal_core::record::FrameKind;
use shoal_core::seed::link_stream;
use shoal_core::topics::{self, AcousticMsg};
use tokio::sync::mpsc;

use super::subscribe_json;
use super::{load, open, put_json, stop_signal, unix_now, vehicle_index, Common, Failure};

/// What `--help` says this process is.
pub const ABOUT: &str = "A UWM2000 acoustic modem emulated on a pseudo-terminal: a transparent pipe between a serial port (a stable symlink path) and channel-sim's water, paced at the baud rate in mission time. Exit status: 0 at the end of the mission, 2 for bad input, 1 for other failures, 128+N on signal N.";

#[derive(Args, Debug, Clone)]
pub struct EmuArgs {
    #[command(flatten)]
    pub common: Common,
    /// The vehicle whose modem this is.
    #[arg(long, value_name = "ID")]
    pub vehicle: String,
    /// The stable serial path to offer (a symlink to the current pseudo-terminal).
    #[arg(long, value_name = "PATH")]
    pub path: PathBuf,
    /// Serial line rate (8N1).
    #[arg(long, default_value_t = 9600)]
    pub baud: u32,
    /// Wake-up latency: from the first byte of a packet to its transmission, at least (s).
    #[arg(long, default_value_t = 0.05, value_name = "S")]
    pub wake_latency_s: f64,
    /// Bytes the modem buffers (the UWM2000 holds about 900 kB).
    #[arg(long, default_value_t = 900_000, value_name = "BYTES")]
    pub buffer_bytes: usize,
    /// Probability per byte to the host of inserting a random garbage byte.
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    pub garbage_rate: f64,
    /// Probability per byte to the host of flipping one of its bits.
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    pub flip_rate: f64,
    /// Vanish at mission time AT for FOR seconds (repeatable), e.g. --vanish 100:30.
    #[arg(long, value_name = "AT:FOR")]
    pub vanish: Vec<String>,
}

pub fn interface(id: &str) -> String {
    format!(
        "uwm2000-emu {id}\n\
         serial: a pseudo-terminal behind the --path symlink (8N1, paced at --baud)\n\
         subscribes:\n  {}  packets from the water\n  shoal/{id}/emu/command  \"vanish\" or \"appear\"\n\
         publishes:\n  {}  packets for the water\n  shoal/{id}/emu/status  {{t_s, present, counters}}\n",
        topics::acoustic_rx(id),
        topics::acoustic_tx(id),
    )
}

pub fn main(args: EmuArgs) -> i32 {
    let iface = args.common.interface.then(|| interface(&args.vehicle));
    super::process_main("uwm2000-emu", iface, run(args))
}

/// A pseudo-terminal pair; the emulator keeps the slave open too, so the master reads
/// no EIO while no gateway has the port open.
struct Pty {
    master: TTYPort,
    _slave: TTYPort,
    name: PathBuf,
}

fn open_pty() -> anyhow::Result<Pty> {
    // serialport makes the slave raw (a modem's line carries bytes, not text lines).
    let (mut master, slave) = TTYPort::pair().context("creating a pseudo-terminal")?;
    // It leaves the master blocking; the emulator's loop must never wait on a gateway
    // that does not read: what the pseudo-terminal does not take is counted as lost.
    let fd = master.as_raw_fd();
    let flags = fcntl(fd, FcntlArg::F_GETFL).context("reading the pseudo-terminal's flags")?;
    fcntl(
        fd,
        FcntlArg::F_SETFL(OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK),
    )
    .context("making the pseudo-terminal non-blocking")?;
    // A zero timeout: reads and writes take what is there now and return.
    master.set_timeout(Duration::ZERO)?;
    let name = slave
        .name()
        .ok_or_else(|| anyhow!("the pseudo-terminal has no name"))?;
    Ok(Pty {
        master,
        _slave: slave,
        name: PathBuf::from(name),
    })
}

/// Points `link` at `target`, atomically: a temporary symlink of this process in the
/// same folder is renamed over it. Anything at `link` that is not a symlink is refused
/// (the emulator must never replace a real device or file).
fn point(link: &Path, target: &Path) -> anyhow::Result<()> {
    if let Ok(md) = std::fs::symlink_metadata(link) {
        if !md.file_type().is_symlink() {
            return Err(anyhow!(
                "{}: exists and is not a symlink; refusing to replace it",
                link.display()
            ));
        }
    }
    let name = link
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = link.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(target, &tmp)
        .with_context(|| format!("{}: cannot create a symlink", tmp.display()))?;
    std::fs::rename(&tmp, link).with_context(|| format!("{}: cannot replace", link.display()))
}

/// Removes the stable path if it is our symlink.
fn unlink(link: &Path) {
    if std::fs::symlink_metadata(link).is_ok_and(|m| m.file_type().is_symlink()) {
        let _ = std::fs::remove_file(link);
    }
}

fn read_master(p: &mut Pty, out: &mut Vec<u8>) {
    let mut buf = [0u8; 4096];
    // Nothing to read ends the loop as an error (timed out or would block).
    while let Ok(n @ 1..) = p.master.read(&mut buf) {
        out.extend_from_slice(&buf[..n]);
    }
}

/// Writes what the pseudo-terminal takes; returns how many bytes it did not.
fn write_master(p: &mut Pty, bytes: &[u8]) -> usize {
    let n = p.master.write(bytes).unwrap_or(0);
    bytes.len() - n.min(bytes.len())
}

/// `AT:FOR` in mission seconds (AT >= 0, FOR > 0).
pub fn parse_vanish(v: &str) -> Option<(f64, f64)> {
    let (a, b) = v.split_once(':')?;
    let (a, b): (f64, f64) = (a.parse().ok()?, b.parse().ok()?);
    (a.is_finite() && b.is_finite() && a >= 0.0 && b > 0.0).then_some((a, b))
}

async fn run(args: EmuArgs) -> Result<(), Failure> {
    let (lm, clock) = load(&args.common)?;
    let m = &lm.mission;
    // Only checked: the modem's identity is its path and its Zenoh keys.
    vehicle_index(m, &lm.path, &args.vehicle)?;
    let id = args.vehicle.clone();
    let mut schedule = Vec::new();
    for v in &args.vanish {
        schedule.push(parse_vanish(v).ok_or_else(|| {
            Failure::BadInput(format!(
                "--vanish: \"{v}\": expected AT:FOR in mission seconds, e.g. 100:30"
            ))
        })?);
    }
    for (name, p) in [
        ("--garbage-rate", args.garbage_rate),
        ("--flip-rate", args.flip_rate),
    ] {
        if !(0.0..=1.0).contains(&p) {
            return Err(Failure::BadInput(format!(
                "{name}: expected a probability, found {p}"
            )));
        }
    }
    if args.baud == 0 || !args.wake_latency_s.is_finite() || args.wake_latency_s < 0.0 {
        return Err(Failure::BadInput(
            "--baud must be positive and --wake-latency-s zero or more".into(),
        ));
    }
    let cfg = ModemConfig {
        baud: args.baud as f64,
        wake_latency_s: args.wake_latency_s,
        buffer_bytes: args.buffer_bytes,
        garbage_rate: args.garbage_rate,
        flip_rate: args.flip_rate,
        ..Default::default()
    };
    let mut modem = Modem::new(cfg, link_stream(m.seed, "modem-noise", &id, &id));
    let mut pty = Some(open_pty()?);
    point(&args.path, &pty.as_ref().unwrap().name)?;
    println!("uwm2000-emu {id}: serial port at {}", args.path.display());
    let session = open(&args.common).await?;

    let (rx_tx, mut from_water) = mpsc::unbounded_channel::<AcousticMsg>();
    subscribe_json(
        &session,
        &topics::acoustic_rx(&id),
        move |_, b: Batch<AcousticMsg>| {
            for msg in b.items {
                let _ = rx_tx.send(msg);
            }
        },
    )
    .await?;
    let (cmd_tx, mut commands) = mpsc::unbounded_channel::<String>();
    session
        .declare_subscriber(topics::emu_command(&id))
        .callback(move |s| {
            if let Ok(t) = s.payload().try_to_string() {
                let _ = cmd_tx.send(t.trim().trim_matches('"').to_string());
            }
        })
        .background()
        .await
        .map_err(|e| anyhow!("subscribing to commands: {e}"))?;

    tracing::info!(
        "uwm2000-emu {id}: {} -> {}",
        args.path.display(),
        pty.as_ref().unwrap().name.display()
    );

    let ids: Vec<String> = m.vehicles.iter().map(|v| v.id.clone()).collect();
    let end = m.duration_s;
    let period = m.channel.period_s;
    let stop = stop_signal(args.common.exit_with_parent);
    tokio::pin!(stop);
    let mut commanded_absent = false;
    let mut host_bytes = Vec::new();
    let mut last_status = f64::NEG_INFINITY;
    loop {
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(1)) => {}
            sig = &mut stop => {
                unlink(&args.path);
                let _ = session.close().await;
                return Err(Failure::Signal(sig));
            }
        }
        let now = clock.mission_time(unix_now());
        if now >= end {
            break;
        }
        while let Ok(c) = commands.try_recv() {
            match c.as_str() {
                "vanish" => commanded_absent = true,
                "appear" => commanded_absent = false,
                other => tracing::warn!("uwm2000-emu {id}: unknown command {other:?}"),
            }
        }
        let scheduled_absent = schedule
            .iter()
            .any(|&(at, dur)| now >= at && now < at + dur);
        let present = !(commanded_absent || scheduled_absent);
        match (present, pty.is_some()) {
            (false, true) => {
                tracing::info!("uwm2000-emu {id}: the port vanishes at mission time {now:.1} s");
                // The path goes first, so nothing reopens a pseudo-terminal about to be reused.
                unlink(&args.path);
                pty = None;
                modem.drop_serial();
            }
            (true, false) => {
                let p = open_pty()?;
                point(&args.path, &p.name)?;
                tracing::info!(
                    "uwm2000-emu {id}: the port is back at {now:.1} s ({})",
                    p.name.display()
                );
                pty = Some(p);
            }
            _ => {}
        }
        if let Some(p) = &mut pty {
            host_bytes.clear();
            read_master(p, &mut host_bytes);
            if !host_bytes.is_empty() {
                modem.from_host(now, &host_bytes);
            }
        }
        if let Some(packet) = modem.poll_transmit(now, |n| m.channel.airtime_s(n)) {
            // The modem does not parse what it carries; the label is for the run's
            // accounting only (frame kind and target from the clear header).
            let peeked = shoal_gateway::framer::Deframer::default()
                .push(&packet)
                .first()
                .and_then(|f| shoal_gateway::codec::peek(f));
            let (kind, dst) = match peeked {
                Some((k, _, t)) => (k, t.and_then(|t| ids.get(t as usize).cloned())),
                None => (FrameKind::State, None),
            };
            let msg = AcousticMsg {
                t_s: now,
                src: id.clone(),
                dst,
                kind,
                seq: modem.counters.packets_out as u32,
                slot: (now / period).floor().max(0.0) as u64,
                hex: hex::encode(&packet),
                toa_s: None,
            };
            // Its tick is the first the world runs at or after the packet leaves.
            let tick = (now / m.sim.control_period_s - 1e-9).ceil().max(0.0) as u64;
            put_json(
                &session,
                &topics::acoustic_tx(&id),
                &Batch::new(tick, vec![msg]),
            )
            .await;
        }
        while let Ok(msg) = from_water.try_recv() {
            if let Ok(bytes) = hex::decode(&msg.hex) {
                modem.from_water(now, &bytes);
            }
        }
        if let Some(p) = &mut pty {
            let out = modem.to_host(now);
            if !out.is_empty() {
                let lost = write_master(p, &out);
                modem.counters.overflow_bytes += lost as u64;
            }
        }
        if now - last_status >= 1.0 {
            last_status = now;
            let c = &modem.counters;
            let status = serde_json::json!({
                "t_s": (now * 1e3).round() / 1e3, "present": pty.is_some(),
                "bytes_from_host": c.bytes_from_host, "bytes_to_host": c.bytes_to_host,
                "packets_out": c.packets_out, "packets_in": c.packets_in,
                "overflow_bytes": c.overflow_bytes, "garbage_bytes": c.garbage_bytes, "flipped_bytes": c.flipped_bytes,
            });
            put_json(&session, &topics::emu_status(&id), &status).await;
        }
    }
    tracing::info!("uwm2000-emu {id}: mission over; {:?}", modem.counters);
    unlink(&args.path);
    tokio::time::sleep(Duration::from_millis(200)).await;
    let _ = session.close().await;
    Ok(())
}
