//! The step types of the cores as the messages of the bus, both ways, written once:
//! `shoal sim`'s in-memory bus and the runtime's Zenoh shells convert through these
//! same functions and the payload types of `core::topics`, so the two runtimes see the
//! same numbers bit for bit (JSON on Zenoh round-trips every f64 exactly).

use shoal_agent::FusedRange;
use shoal_channel_sim::{Delivery, Frame};
use shoal_core::state::SharedState;
use shoal_core::topics::{AbortNoticeMsg, AcousticMsg, RangeMsg, StateMsg};
use shoal_core::Mission;
use shoal_gateway::{AbortNotice, Heard, HeardOutput, TxFrame};

/// A frame that gateway `src` transmits at mission time `t`, as `acoustic/tx` carries it.
pub fn tx_msg(m: &Mission, src: usize, t: f64, f: &TxFrame) -> AcousticMsg {
    AcousticMsg {
        t_s: t,
        src: m.vehicles[src].id.clone(),
        dst: f.dst.map(|d| m.vehicles[d as usize].id.clone()),
        kind: f.kind,
        seq: f.seq,
        slot: f.slot,
        hex: hex::encode(&f.bytes),
        toa_s: None,
    }
}

/// The world's frame for an `acoustic/tx` message from vehicle `src` (`None` if its
/// bytes are not hex).
pub fn frame_of(m: &Mission, src: usize, msg: &AcousticMsg) -> Option<Frame> {
    Some(Frame {
        src: src as u16,
        dst: msg
            .dst
            .as_deref()
            .and_then(|d| m.vehicle_index(d))
            .map(|d| d as u16),
        kind: msg.kind,
        seq: msg.seq,
        t_send_s: msg.t_s,
        slot: msg.slot,
        bytes: hex::decode(&msg.hex).ok()?,
    })
}

/// A delivery, as `acoustic/rx` carries it to the receiving gateway.
pub fn rx_msg(m: &Mission, d: &Delivery) -> AcousticMsg {
    AcousticMsg {
        t_s: d.t_arrive_s,
        src: m.vehicles[d.frame.src as usize].id.clone(),
        dst: Some(m.vehicles[d.dst as usize].id.clone()),
        kind: d.frame.kind,
        seq: d.frame.seq,
        slot: d.frame.slot,
        hex: hex::encode(&d.frame.bytes),
        toa_s: (d.toa_s != d.t_arrive_s).then_some(d.toa_s),
    }
}

/// What a gateway hears from an `acoustic/rx` message (`None` if its bytes are not hex).
pub fn heard_of(m: &Mission, msg: &AcousticMsg) -> Option<Heard> {
    Some(Heard {
        t_s: msg.t_s,
        src: m.vehicle_index(&msg.src).map(|i| i as u16),
        kind: Some(msg.kind),
        seq: msg.seq,
        bytes: hex::decode(&msg.hex).ok()?,
        toa_s: msg.toa_s,
    })
}

/// The states a gateway accepted at a tick as `received` carries them, each with the
/// range its frame gave (the node's ranges follow its accepted states in order).
pub fn received_items(m: &Mission, out: &HeardOutput) -> Vec<StateMsg> {
    let mut ranges = out.ranges.iter().peekable();
    out.accepted
        .iter()
        .map(|s| {
            let mut msg = state_msg(m, s);
            if let Some(r) = ranges.next_if(|r| (r.src, r.seq) == (s.src, s.seq)) {
                (msg.range_m, msg.range_sd_m) = (Some(r.slant_m), Some(r.sd_m));
            }
            msg
        })
        .collect()
}

/// The ranges an agent's step took, as its `formation` report carries them.
pub fn range_msgs(m: &Mission, fused: &[FusedRange]) -> Vec<RangeMsg> {
    fused
        .iter()
        .map(|r| RangeMsg {
            src: m.vehicles[r.src as usize].id.clone(),
            seq: r.seq,
            range_m: r.range_m,
            sd_m: r.sd_m,
            used: r.used,
        })
        .collect()
}

/// A state as `state` and `received` carry it.
pub fn state_msg(m: &Mission, s: &SharedState) -> StateMsg {
    StateMsg::new(s, &m.vehicles[s.src as usize].id)
}

/// The state of a `state` or `received` message (`None` for a sender the mission does
/// not have).
pub fn state_of(m: &Mission, msg: &StateMsg) -> Option<SharedState> {
    m.vehicle_index(&msg.src).map(|i| msg.to_state(i as u16))
}

/// The abort a gateway took, as `received` carries it to its agent.
pub fn abort_msg(m: &Mission, a: &AbortNotice) -> AbortNoticeMsg {
    AbortNoticeMsg {
        t_s: a.t_s,
        origin: m.vehicles[a.origin as usize].id.clone(),
    }
}
