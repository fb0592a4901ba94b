//! One vehicle's gateway step, pure: medium access, the newest-only send queue, the
//! codec, the receiver (integrity and replay checks), the modem's half-duplex busy
//! time, what one slot can carry, and the mission abort. Its two phases of a control
//! tick are [`GatewayNode::transmit`] (the agent's state and the tick in, frames out)
//! and [`GatewayNode::hear`] (frames heard in, accepted states, the abort and link
//! events out).
//!
//! **Abort.** An abort is asked for at phase 3, before `transmit`: by the shell for a
//! put on `shoal/<id>/abort` ([`GatewayNode::request_abort`]), or by `transmit` itself
//! for this vehicle's `[[safety.abort]]` times (the same call, so `shoal sim` and both
//! runtimes inject a scheduled abort at the same tick), or it is heard (an accepted
//! abort frame, phase 5). The first one latches: from that tick on, `hear` reports it
//! to the agent (which takes `safety.on_end`), and the next transmit opportunity (its
//! TDMA slot, its poll request or a poll answer it owes, every tick on an ideal
//! channel) carries one abort frame in place of what was due. A gateway sends at most
//! one abort frame, so a relayed abort never loops.
//! `shoal sim` runs one per vehicle; the `gateway` process runs the same node between
//! Zenoh and its link, and decides nothing of its own.

use std::collections::VecDeque;

use shoal_core::bus::airtime_s;
use shoal_core::mission::Mission;
use shoal_core::record::{AbortCause, DropReason, FrameKind, LinkEvent, LinkEventKind};
use shoal_core::state::SharedState;
use shoal_core::topics::{ClockStatusMsg, GatewayStatusMsg};

use crate::clock::{ClockWatch, Seen};
use crate::codec::{self, Codec, Message};
use crate::framer;
use crate::mac::{Due, Mac};
use crate::queue::SendQueue;
use crate::ranging::{Range, Ranger};
use crate::receiver::Receiver;

/// A frame the gateway puts on the water at its tick (sent at the tick's time).
#[derive(Debug, Clone, PartialEq)]
pub struct TxFrame {
    /// The leader a poll request asks; `None` for a broadcast (a state, an abort).
    pub dst: Option<u16>,
    pub kind: FrameKind,
    pub seq: u32,
    /// The sender's slot index (the channel's loss key).
    pub slot: u64,
    pub bytes: Vec<u8>,
}

/// A frame heard from the link: its bytes, when its reception ended, and what the link
/// says of it (channel-sim knows the sender; a serial modem says nothing). Only the
/// event log uses `src` and `kind`; acting on a frame waits for its tag check.
#[derive(Debug, Clone, PartialEq)]
pub struct Heard {
    pub t_s: f64,
    pub src: Option<u16>,
    pub kind: Option<FrameKind>,
    pub seq: u32,
    pub bytes: Vec<u8>,
    /// When the receiving modem timed the frame's arrival, for its range, if it says
    /// other than `t_s` (channel-sim's timing errors; a serial gateway times the frame
    /// by `t_s` itself).
    pub toa_s: Option<f64>,
}

/// What [`GatewayNode::hear`] produced at one tick.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HeardOutput {
    /// States accepted from the water, in the order heard, for the agent.
    pub accepted: Vec<SharedState>,
    /// `rx` or `drop` (with its reason) for every frame handled, and `abort` at the tick
    /// this gateway took an abort.
    pub events: Vec<LinkEvent>,
    /// The abort this gateway took, at every tick from then on (so an agent that
    /// restarted learns it again): its agent takes `safety.on_end`.
    pub abort: Option<AbortNotice>,
    /// A range to the sender of each accepted state whose send instant is known (an
    /// acoustic TDMA channel: see [`crate::ranging`]), in the order heard.
    pub ranges: Vec<Range>,
}

/// An abort as the gateway took it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AbortNotice {
    /// The mission time of the tick it took it at.
    pub t_s: f64,
    /// The vehicle where it was asked for (this one, unless it was heard).
    pub origin: u16,
    pub cause: AbortCause,
}

/// Frames heard ahead of the gateway's clock (by at most `link.clock_skew_s`: later ones
/// are dropped on arrival) wait at most this many (a real-time run's clocks differ by a
/// tick or two; more is a fault, and the oldest goes).
const MAX_EARLY_FRAMES: usize = 64;

/// In real time the gateway waits this fraction of a control period for the agent's
/// state of a slot's tick, so its time of fix is the slot's scheduled time.
pub const STATE_WAIT_PERIODS: f64 = 0.5;

#[derive(Debug, Clone)]
pub struct GatewayNode {
    me: u16,
    vehicles: usize,
    mac: Mac,
    codec: Codec,
    receiver: Receiver,
    queue: SendQueue,
    max_age_s: f64,
    clock_skew_s: f64,
    /// Transmissions allowed but not yet made (the modem was busy).
    pending: VecDeque<Due>,
    /// The modem is transmitting until then (half-duplex: one frame at a time).
    busy_until: f64,
    request_seq: u32,
    state_airtime_s: f64,
    request_airtime_s: f64,
    /// What one slot carries on a serial link, in bytes on the line (`None`: no limit).
    slot_capacity: Option<usize>,
    /// Frames not sent because they do not fit their slot.
    pub oversize: u64,
    /// Frames heard whose reception ends after the gateway's current tick.
    early: VecDeque<Heard>,
    /// This vehicle's `[[safety.abort]]` times, in order, and how many have been taken.
    schedule: Vec<f64>,
    scheduled_taken: usize,
    /// The abort it took (the first: later ones change nothing), whether its frame is
    /// still to be sent, and its event (logged at the next `hear`).
    abort: Option<AbortNotice>,
    abort_unsent: bool,
    abort_event: Option<LinkEvent>,
    abort_airtime_s: f64,
    /// The frame it handed to its link at the last `transmit`, as a `sent` event (logged
    /// at the next `hear`, in the same tick): its own record of its side of the link.
    sent_event: Option<LinkEvent>,
    /// What the frames' times say of the clocks.
    clock: ClockWatch,
    /// Ranges from the states heard (`None`: this mission's frames give none).
    ranger: Option<Ranger>,
}

impl GatewayNode {
    pub fn new(mission: &Mission, me: usize, codec: Codec) -> Self {
        let codec = codec.extended(mission.extended_frames());
        let state_airtime_s = airtime_s(&mission.channel, codec.state_len());
        let request_airtime_s = airtime_s(&mission.channel, codec.request_len());
        let abort_airtime_s = airtime_s(&mission.channel, codec.abort_len());
        let ranger = Ranger::new(mission, codec.state_len());
        let mut schedule: Vec<f64> = mission
            .safety
            .aborts
            .iter()
            .filter(|a| a.from == me)
            .map(|a| a.at_s)
            .collect();
        schedule.sort_by(f64::total_cmp);
        Self {
            me: me as u16,
            vehicles: mission.vehicles.len(),
            mac: Mac::new(mission),
            receiver: Receiver::new(mission, codec.clone()).for_vehicle(me as u16),
            codec,
            queue: SendQueue::default(),
            max_age_s: mission.link.max_age_s,
            clock_skew_s: mission.link.clock_skew_s,
            pending: VecDeque::new(),
            busy_until: f64::NEG_INFINITY,
            request_seq: 0,
            state_airtime_s,
            request_airtime_s,
            slot_capacity: None,
            oversize: 0,
            early: VecDeque::new(),
            schedule,
            scheduled_taken: 0,
            abort: None,
            abort_unsent: false,
            abort_event: None,
            sent_event: None,
            abort_airtime_s,
            clock: ClockWatch::new(mission),
            ranger,
        }
    }

    /// Asks for an abort at mission time `now` (phase 3 of its tick, before
    /// [`GatewayNode::transmit`]): a put on `shoal/<id>/abort` (`Local`), or this
    /// vehicle's `[[safety.abort]]` time (`Scheduled`, which `transmit` asks for
    /// itself). The first abort the gateway takes latches (see the module's notes);
    /// returns whether this one was it.
    pub fn request_abort(&mut self, now: f64, cause: AbortCause) -> bool {
        self.take_abort(now, self.me, cause, 0)
    }

    /// The abort this gateway took, if any.
    pub fn aborted(&self) -> Option<AbortNotice> {
        self.abort
    }

    fn take_abort(&mut self, now: f64, origin: u16, cause: AbortCause, seq: u32) -> bool {
        if self.abort.is_some() {
            return false;
        }
        self.abort = Some(AbortNotice {
            t_s: now,
            origin,
            cause,
        });
        self.abort_unsent = true;
        self.abort_event = Some(LinkEvent {
            t_s: now,
            src: origin,
            dst: self.me,
            seq,
            bytes: 0,
            frame: FrameKind::Abort,
            kind: LinkEventKind::Abort(cause),
        });
        true
    }

    /// A gateway on a serial modem at `baud` (8N1): a slot carries its share of the
    /// period at the slower of the serial line and the acoustic payload rate, and a
    /// frame that does not fit is not sent.
    pub fn on_serial(mut self, mission: &Mission, baud: u32) -> Self {
        let slots = (0..mission.vehicles.len())
            .filter(|&i| self.mac.offset_ticks(i).is_some())
            .count()
            .max(1);
        let rate = (baud as f64 / 10.0).min(mission.channel.bit_rate_bps / 8.0);
        self.slot_capacity = Some((mission.channel.period_s / slots as f64 * rate) as usize);
        self
    }

    /// Whether a state frame would go out at `tick` (by the schedule or a poll answer
    /// owed): the tick at which the gateway needs its agent's state of that tick.
    pub fn wants_state(&self, tick: u64) -> bool {
        matches!(
            self.pending
                .front()
                .copied()
                .or_else(|| self.mac.due(self.me as usize, tick)),
            Some(Due::State { .. })
        )
    }

    /// What this vehicle transmits at control tick `tick` (time `now`), if anything: its
    /// scheduled slot or a poll answer it owes, once its modem is free (a poll answer
    /// goes before its own request). `state` is its agent's newest state; it is used
    /// only when a state frame goes out now, and never if older than `link.max_age_s`.
    /// An abort not yet sent takes the place of whatever is due (keeping its slot
    /// index, the channel's loss key). First, a `[[safety.abort]]` time of this vehicle
    /// that has come is asked for ([`GatewayNode::request_abort`]).
    pub fn transmit(&mut self, tick: u64, now: f64, state: Option<SharedState>) -> Option<TxFrame> {
        while self
            .schedule
            .get(self.scheduled_taken)
            .is_some_and(|&at| at <= now + 1e-9)
        {
            self.scheduled_taken += 1;
            self.request_abort(now, AbortCause::Scheduled);
        }
        if let Some(d) = self.mac.due(self.me as usize, tick) {
            self.pending.push_back(d);
        }
        if now + 1e-9 < self.busy_until {
            return None;
        }
        let due = self.pending.pop_front()?;
        let frame = match (due, self.abort.filter(|_| self.abort_unsent)) {
            (Due::State { slot } | Due::Request { slot, .. }, Some(a)) => {
                self.abort_unsent = false;
                self.busy_until = now + self.abort_airtime_s;
                TxFrame {
                    dst: None,
                    kind: FrameKind::Abort,
                    seq: tick as u32,
                    slot,
                    bytes: self.codec.encode_abort(self.me, a.origin, tick as u32, now),
                }
            }
            (due, None) => match due {
                Due::State { slot } => {
                    self.busy_until = now + self.state_airtime_s;
                    if let Some(s) = state {
                        self.queue.offer(s);
                    }
                    let s = self.queue.take(now, self.max_age_s)?;
                    TxFrame {
                        dst: None,
                        kind: FrameKind::State,
                        seq: s.seq,
                        slot,
                        bytes: self.codec.encode_state(&s),
                    }
                }
                Due::Request { target, slot } => {
                    self.busy_until = now + self.request_airtime_s;
                    self.request_seq = self.request_seq.wrapping_add(1);
                    TxFrame {
                        dst: Some(target),
                        kind: FrameKind::Request,
                        seq: self.request_seq,
                        slot,
                        bytes: self
                            .codec
                            .encode_request(self.me, target, self.request_seq, now),
                    }
                }
            },
        };
        if self
            .slot_capacity
            .is_some_and(|cap| framer::encoded_len(frame.bytes.len()) > cap)
        {
            self.oversize += 1;
            return None;
        }
        self.sent_event = Some(LinkEvent {
            t_s: now,
            src: self.me,
            dst: frame.dst.unwrap_or(self.me),
            seq: frame.seq,
            bytes: frame.bytes.len() as u32,
            frame: frame.kind,
            kind: LinkEventKind::Sent,
        });
        Some(frame)
    }

    /// Takes the frames heard since the last tick and handles, in order of the end of
    /// their reception, those that ended by `now`; later ones wait for their tick, unless
    /// stamped more than `link.clock_skew_s` ahead: those are dropped (`future`) at once,
    /// so a far-future frame never blocks or fills the buffer. A request for this vehicle
    /// queues its answer (a state frame in the current period, sent at its next
    /// transmit); the first abort accepted, when it has taken none, is taken (and
    /// passed on at its next transmit). Every frame dropped for its time goes to the
    /// clock watch (see [`crate::clock`]), which adds a `clock-skew` event when an
    /// episode begins.
    pub fn hear(
        &mut self,
        tick: u64,
        now: f64,
        frames: impl IntoIterator<Item = Heard>,
    ) -> HeardOutput {
        let mut out = HeardOutput::default();
        out.events.extend(self.sent_event.take());
        out.events.extend(self.abort_event.take());
        self.clock.tick(now);
        for f in frames {
            // NaN stamps are dropped too.
            if f.t_s.is_nan() || f.t_s > now + self.clock_skew_s {
                self.receiver.count(DropReason::Future);
                let e = self.event(&f, LinkEventKind::Drop(DropReason::Future));
                out.events.push(e);
                // The link's stamp, not the sender's: counted by the sender the link
                // names (a frame from nobody, or stamped NaN, says nothing of a clock).
                if e.src != self.me && f.t_s.is_finite() {
                    let seen = Seen::Apart {
                        offset_s: f.t_s - now,
                        reason: DropReason::Future,
                    };
                    if let Some(r) = self.clock.observe(now, e.src, seen) {
                        out.events.push(clock_event(e, e.src, r));
                    }
                }
                continue;
            }
            if self.early.len() == MAX_EARLY_FRAMES {
                self.early.pop_front();
            }
            self.early.push_back(f);
        }
        if self.early.is_empty() {
            out.abort = self.abort;
            return out;
        }
        self.early
            .make_contiguous()
            .sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
        while self.early.front().is_some_and(|f| f.t_s <= now + 1e-9) {
            let f = self.early.pop_front().expect("checked");
            let (judged, timing) = self.receiver.judge(now, &f.bytes);
            let kind = match judged {
                Ok(Message::State(s)) => {
                    if let Some(r) = &self.ranger {
                        out.ranges.extend(r.range(
                            s.src,
                            s.seq,
                            f.toa_s.unwrap_or(f.t_s),
                            s.depth_m,
                        ));
                    }
                    out.accepted.push(s);
                    LinkEventKind::Rx
                }
                Ok(Message::Request { target, .. }) => {
                    if target == self.me {
                        let slot = self.mac.slot_of(tick);
                        self.pending.push_front(Due::State { slot });
                    }
                    LinkEventKind::Rx
                }
                Ok(Message::Abort { origin, .. }) => {
                    if self.take_abort(now, origin, AbortCause::Heard, f.seq) {
                        out.events.extend(self.abort_event.take());
                    }
                    LinkEventKind::Rx
                }
                Err(r) => LinkEventKind::Drop(r),
            };
            let e = self.event(&f, kind);
            out.events.push(e);
            if let Some((src, t)) = timing {
                if let Some(r) = self.clock.observe(now, src, Seen::of(t)) {
                    out.events.push(clock_event(e, src, r));
                }
            }
        }
        out.abort = self.abort;
        out
    }

    /// What the frames' times say of the clocks at `now` (`gateway/status`'s `clock`).
    pub fn clock_status(&self, now: f64) -> ClockStatusMsg {
        self.clock.status(now)
    }

    /// The gateway's status at mission time `t` (`gateway/status`, once a mission
    /// second, [`shoal_core::topics::status_every`]), with the frames it has handed to
    /// its link and heard from it so far, and with a serial modem its port's state (the
    /// simulated water is always up).
    pub fn status(
        &self,
        t: f64,
        frames_in: u64,
        frames_out: u64,
        serial: Option<&SerialHealth>,
    ) -> GatewayStatusMsg {
        let mut drops: std::collections::BTreeMap<String, u64> = self
            .drops()
            .map(|(r, n)| (r.name().to_string(), n))
            .collect();
        let (up, last_error) = match serial {
            None => (true, None),
            Some(s) => {
                drops.insert("serial-garbage".into(), s.garbage);
                drops.insert("unsent".into(), s.unsent);
                (s.up, s.last_error.clone())
            }
        };
        if self.oversize > 0 {
            drops.insert("oversize".into(), self.oversize);
        }
        GatewayStatusMsg {
            t_s: t,
            link: if up { "up" } else { "down" }.into(),
            frames_in,
            frames_out,
            drops,
            last_error,
            clock: self.clock_status(t),
        }
    }

    /// The event of a frame heard: its sender as the link says or the frame claims, or
    /// this vehicle when that is no vehicle of the mission (the log keys links by id).
    fn event(&self, f: &Heard, kind: LinkEventKind) -> LinkEvent {
        let peeked = codec::peek(&f.bytes);
        let src = f
            .src
            .or(peeked.map(|p| p.1))
            .filter(|&s| (s as usize) < self.vehicles)
            .unwrap_or(self.me);
        LinkEvent {
            t_s: f.t_s,
            src,
            dst: self.me,
            seq: f.seq,
            bytes: f.bytes.len() as u32,
            frame: f.kind.or(peeked.map(|p| p.0)).unwrap_or(FrameKind::State),
            kind,
        }
    }

    /// The receiver's drop counts by reason.
    pub fn drops(&self) -> impl Iterator<Item = (DropReason, u64)> + '_ {
        self.receiver.drops.iter().map(|(r, n)| (*r, *n))
    }
}

/// A serial modem's port as the gateway's driver sees it (see [`GatewayNode::status`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SerialHealth {
    pub up: bool,
    pub last_error: Option<String>,
    /// Frames that could not be written (port down or write failed).
    pub unsent: u64,
    /// Runs of bytes between frame delimiters that did not decode, or were too long.
    pub garbage: u64,
}

/// The `clock-skew` event of the frame event `e` that began an episode for `src`.
fn clock_event(e: LinkEvent, src: u16, (reason, offset_ms): (DropReason, i64)) -> LinkEvent {
    LinkEvent {
        src,
        kind: LinkEventKind::ClockSkew { reason, offset_ms },
        ..e
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_core::Point;

    const POLL: &str = r#"
name = "t"
duration_s = 100.0
[channel]
period_s = 20.0
[mac]
kind = "poll"
[[vehicle]]
id = "a"
role = "leader"
start = { e = 0.0, n = 0.0, heading_deg = 90.0 }
speed_mps = 1.5
waypoints = [[300.0, 0.0]]
[[vehicle]]
id = "b"
role = "follower"
leader = "a"
start = { e = -20.0, n = 0.0, heading_deg = 90.0 }
offset = { x = -20.0, y = 0.0 }
"#;

    fn state(src: u16, tick: u64) -> SharedState {
        SharedState {
            src,
            seq: tick as u32,
            t_fix_s: tick as f64 * 0.1,
            pos: Point::new(1.0, 2.0),
            heading: 1.0,
            speed_mps: 1.5,
            frame_angle: 1.0,
            depth_m: 0.0,
            sd_m: 0.0,
        }
    }

    #[test]
    fn a_poll_answer_is_due_at_the_next_transmit_and_carries_that_ticks_state() {
        let m = Mission::parse(POLL).unwrap();
        let codec = Codec::new(None);
        let mut leader = GatewayNode::new(&m, 0, codec.clone());
        let mut follower = GatewayNode::new(&m, 1, codec);
        // The follower asks at tick 0; the leader has nothing scheduled.
        assert!(!leader.wants_state(0));
        assert_eq!(leader.transmit(0, 0.0, Some(state(0, 0))), None);
        let req = follower
            .transmit(0, 0.0, None)
            .expect("request at its slot");
        assert_eq!((req.kind, req.dst), (FrameKind::Request, Some(0)));
        // Its own record of what it sent, in the events of the same tick's hear.
        let own = follower.hear(0, 0.0, []);
        assert_eq!(
            own.events,
            vec![LinkEvent {
                t_s: 0.0,
                src: 1,
                dst: 0,
                seq: req.seq,
                bytes: req.bytes.len() as u32,
                frame: FrameKind::Request,
                kind: LinkEventKind::Sent,
            }]
        );
        assert!(follower.hear(1, 0.1, []).events.is_empty(), "once");
        let heard = Heard {
            t_s: 0.2,
            src: Some(1),
            kind: Some(FrameKind::Request),
            seq: req.seq,
            bytes: req.bytes,
            toa_s: None,
        };
        let out = leader.hear(2, 0.2, [heard]);
        assert_eq!(out.events.len(), 1);
        assert_eq!(out.events[0].kind, LinkEventKind::Rx);
        // The answer goes out at the next transmit, with the state of that tick only.
        assert!(leader.wants_state(3));
        let ans = leader.transmit(3, 0.3, Some(state(0, 3))).expect("answer");
        assert_eq!((ans.kind, ans.seq, ans.slot), (FrameKind::State, 3, 0));
        // Heard by the follower: accepted, and a state stamped ahead of the follower's
        // clock waits for its tick.
        let h = |t_s: f64, bytes: Vec<u8>| Heard {
            t_s,
            src: Some(0),
            kind: Some(FrameKind::State),
            seq: 3,
            bytes,
            toa_s: None,
        };
        let early = follower.hear(3, 0.3, [h(0.5, ans.bytes.clone())]);
        assert!(early.accepted.is_empty() && early.events.is_empty());
        let late = follower.hear(5, 0.5, []);
        assert_eq!(
            late.accepted,
            vec![Codec::new(None)
                .extended(true)
                .decode(&ans.bytes)
                .map(|m| match m {
                    Message::State(s) => s,
                    _ => unreachable!(),
                })
                .unwrap()]
        );
    }

    #[test]
    fn a_state_offered_when_no_state_frame_is_due_is_not_kept() {
        let m = Mission::parse(&POLL.replace("kind = \"poll\"", "kind = \"tdma\"")).unwrap();
        let mut node = GatewayNode::new(&m, 1, Codec::new(None));
        // auv b's TDMA slot is at 10 s (tick 100); a state offered at tick 50 is dropped.
        assert!(!node.wants_state(50));
        assert_eq!(node.transmit(50, 5.0, Some(state(1, 50))), None);
        assert!(node.wants_state(100));
        assert_eq!(
            node.transmit(100, 10.0, None),
            None,
            "nothing fresh to send"
        );
    }
}
