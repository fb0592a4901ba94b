//! The acoustic frame codec: bounded, bit-packed fields with explicit resolutions (as
//! DCCL does it), a truncated HMAC-SHA256 tag and a CRC-16.
//!
//! Layout, most significant bit first:
//!
//! | field | bits | resolution | range |
//! | --- | --- | --- | --- |
//! | type | 3 | 0 = state, 1 = poll request, 2 = abort, 3 = extended state | |
//! | source id | 5 | vehicle index in the mission | 0-31 |
//! | **state**: seq | 8 | sequence number mod 256 | |
//! | time of fix | 24 | 0.01 s | 0-167 772.15 s |
//! | east, north | 20 + 20 | 0.1 m, two's complement | ±52 428.7 m |
//! | heading | 12 | 360/4096 ° (0.088°) | [0, 360) |
//! | speed | 10 | 0.01 m/s | 0-10.23 m/s |
//! | frame angle | 12 | 360/4096 ° | [0, 360) |
//! | padding | 6 | zero | |
//! | **extended state**: the state's fields to frame angle, then | | | |
//! | depth | 12 | 0.1 m | 0-409.5 m |
//! | stated uncertainty | 10 | 0.1 m (one axis's standard deviation, saturating) | 0-102.3 m |
//! | **request**: target id | 5 | the leader asked | 0-31 |
//! | seq | 8 | | |
//! | time sent | 24 | 0.01 s | |
//! | padding | 3 | zero | |
//! | **abort**: origin id | 5 | the vehicle where the abort was asked for | 0-31 |
//! | seq | 8 | | |
//! | time sent | 24 | 0.01 s (by this sender: each hop is a fresh frame) | |
//! | padding | 3 | zero | |
//!
//! then the tag (6 bytes, when a key is set) over the bytes before it, then the CRC-16
//! (X.25) over everything before it. A state frame is 15 + 6 + 2 = 23 bytes with a key
//! and 17 without; an extended state 17 + 6 + 2 = 25 or 19 (a mission with depth or with
//! navigation error sends these, the paper's world the 23-byte state; a codec takes
//! only its mission's kind); a request, and an abort, is 6 + 6 + 2 = 14 or 8. Values outside a field's range
//! saturate at its bounds (the mission validator keeps missions inside them).
//!
//! The widths and resolutions live in [`shoal_core::wire`], next to the mission limits
//! derived from them.

use std::io::Cursor;

use bitstream_io::{BigEndian, BitRead, BitReader, BitWrite, BitWriter};
use shoal_core::fixed::round;
use shoal_core::geometry::wrap_2pi;
use shoal_core::state::SharedState;
use shoal_core::Point;

use crate::key::LinkKey;

use shoal_core::wire::{
    ABORT_PAD_BITS, ANGLE_BITS, ANGLE_STEPS, DEPTH_BITS, DEPTH_MAX, DEPTH_RES_M, ID_BITS, ID_MAX,
    POS_BITS, POS_MAX, REQUEST_PAD_BITS, SD_BITS, SD_MAX, SD_RES_M, SEQ_BITS, SEQ_MASK, SPEED_BITS,
    SPEED_MAX, STATE_EXT_BODY_LEN, STATE_EXT_PAD_BITS, STATE_PAD_BITS, TIME_BITS, TIME_MAX,
    TYPE_BITS,
};
// Re-exported so the codec's users need not know where the layout is defined.
pub use shoal_core::wire::{
    ABORT_BODY_LEN, ANGLE_RES_RAD, CRC_LEN, POS_RES_M, REQUEST_BODY_LEN, SPEED_RES_MPS,
    STATE_BODY_LEN, TAG_LEN, TIME_RES_S,
};

const TYPE_STATE: u8 = 0;
const TYPE_REQUEST: u8 = 1;
const TYPE_ABORT: u8 = 2;
/// A state with depth and the sender's stated uncertainty (missions with depth or
/// navigation error; the paper's world keeps `TYPE_STATE`).
const TYPE_STATE_EXT: u8 = 3;

const X25: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_SDLC);

/// A decoded frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    State(SharedState),
    Request {
        src: u16,
        target: u16,
        seq: u32,
        t_send_s: f64,
    },
    /// A mission abort sent by `src`, first asked for on vehicle `origin`.
    Abort {
        src: u16,
        origin: u16,
        seq: u32,
        t_send_s: f64,
    },
}

/// Why bytes are not a frame, in the order they are checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("length matches no frame")]
    Length,
    #[error("CRC mismatch")]
    Crc,
    #[error("authentication tag mismatch")]
    Auth,
    #[error("invalid field")]
    Field,
}

fn quant_time(t: f64) -> u32 {
    round(t / TIME_RES_S).clamp(0.0, TIME_MAX as f64) as u32
}

fn quant_pos(x: f64) -> i32 {
    (x / POS_RES_M)
        .round()
        .clamp(-(POS_MAX as f64), POS_MAX as f64) as i32
}

fn quant_angle(a: f64) -> u32 {
    (round(wrap_2pi(a) / ANGLE_RES_RAD) as u32) % ANGLE_STEPS
}

/// What a frame's clear header says: its kind, source and (for a request) the leader
/// asked. Unauthenticated: for routing and accounting outside the gateway (the modem
/// emulator labels its packets with it), never for acting on a frame.
pub fn peek(bytes: &[u8]) -> Option<(shoal_core::record::FrameKind, u16, Option<u16>)> {
    use shoal_core::record::FrameKind;
    let b0 = *bytes.first()?;
    let src = (b0 as u32 & ID_MAX) as u16;
    match b0 >> ID_BITS {
        TYPE_STATE | TYPE_STATE_EXT => Some((FrameKind::State, src, None)),
        TYPE_REQUEST => Some((
            FrameKind::Request,
            src,
            Some((*bytes.get(1)? >> (8 - ID_BITS)) as u16),
        )),
        // A broadcast, like a state: no one vehicle is its target.
        TYPE_ABORT => Some((FrameKind::Abort, src, None)),
        _ => None,
    }
}

/// The codec of one mission: with a link key, frames carry a tag; with `extended`,
/// states are the extended frame (depth and stated uncertainty, two bytes more).
#[derive(Debug, Clone)]
pub struct Codec {
    key: Option<LinkKey>,
    extended: bool,
}

impl Codec {
    pub fn new(key: Option<LinkKey>) -> Self {
        Self {
            key,
            extended: false,
        }
    }

    /// This codec, its states extended or not (`Mission::extended_frames`).
    pub fn extended(mut self, on: bool) -> Self {
        self.extended = on;
        self
    }

    pub fn is_extended(&self) -> bool {
        self.extended
    }

    fn state_body_len(&self) -> usize {
        if self.extended {
            STATE_EXT_BODY_LEN
        } else {
            STATE_BODY_LEN
        }
    }

    pub fn has_key(&self) -> bool {
        self.key.is_some()
    }

    /// Size of an encoded state frame.
    pub fn state_len(&self) -> usize {
        self.state_body_len() + self.tag_len() + CRC_LEN
    }

    pub fn request_len(&self) -> usize {
        REQUEST_BODY_LEN + self.tag_len() + CRC_LEN
    }

    /// Size of an encoded abort frame (the size of a request).
    pub fn abort_len(&self) -> usize {
        ABORT_BODY_LEN + self.tag_len() + CRC_LEN
    }

    fn tag_len(&self) -> usize {
        if self.key.is_some() {
            TAG_LEN
        } else {
            0
        }
    }

    fn seal(&self, mut body: Vec<u8>) -> Vec<u8> {
        if let Some(k) = &self.key {
            let tag = k.tag(&body);
            body.extend_from_slice(&tag);
        }
        let crc = X25.checksum(&body);
        body.extend_from_slice(&crc.to_be_bytes());
        body
    }

    pub fn encode_state(&self, s: &SharedState) -> Vec<u8> {
        let mut w = BitWriter::endian(Vec::with_capacity(self.state_len()), BigEndian);
        // Writes to a Vec cannot fail and every value fits its width by construction.
        let put = |w: &mut BitWriter<Vec<u8>, BigEndian>, bits: u32, v: u32| {
            w.write(bits, v).expect("write to Vec");
        };
        let ty = if self.extended {
            TYPE_STATE_EXT
        } else {
            TYPE_STATE
        };
        put(&mut w, TYPE_BITS, ty as u32);
        put(&mut w, ID_BITS, (s.src as u32).min(ID_MAX));
        put(&mut w, SEQ_BITS, s.seq & SEQ_MASK);
        put(&mut w, TIME_BITS, quant_time(s.t_fix_s));
        w.write_signed(POS_BITS, quant_pos(s.pos.e))
            .expect("write to Vec");
        w.write_signed(POS_BITS, quant_pos(s.pos.n))
            .expect("write to Vec");
        put(&mut w, ANGLE_BITS, quant_angle(s.heading));
        put(
            &mut w,
            SPEED_BITS,
            ((s.speed_mps / SPEED_RES_MPS)
                .round()
                .clamp(0.0, SPEED_MAX as f64)) as u32,
        );
        put(&mut w, ANGLE_BITS, quant_angle(s.frame_angle));
        if self.extended {
            let steps = |v: f64, res: f64, max: u32| round(v / res).clamp(0.0, max as f64) as u32;
            put(&mut w, DEPTH_BITS, steps(s.depth_m, DEPTH_RES_M, DEPTH_MAX));
            put(&mut w, SD_BITS, steps(s.sd_m, SD_RES_M, SD_MAX));
            put(&mut w, STATE_EXT_PAD_BITS, 0);
        } else {
            put(&mut w, STATE_PAD_BITS, 0);
        }
        debug_assert!(w.byte_aligned());
        self.seal(w.into_writer())
    }

    pub fn encode_request(&self, src: u16, target: u16, seq: u32, t_send_s: f64) -> Vec<u8> {
        let mut w = BitWriter::endian(Vec::with_capacity(self.request_len()), BigEndian);
        let put = |w: &mut BitWriter<Vec<u8>, BigEndian>, bits: u32, v: u32| {
            w.write(bits, v).expect("write to Vec");
        };
        put(&mut w, TYPE_BITS, TYPE_REQUEST as u32);
        put(&mut w, ID_BITS, (src as u32).min(ID_MAX));
        put(&mut w, ID_BITS, (target as u32).min(ID_MAX));
        put(&mut w, SEQ_BITS, seq & SEQ_MASK);
        put(&mut w, TIME_BITS, quant_time(t_send_s));
        put(&mut w, REQUEST_PAD_BITS, 0);
        debug_assert!(w.byte_aligned());
        self.seal(w.into_writer())
    }

    /// An abort that `src` sends at `t_send_s`, first asked for on vehicle `origin`.
    pub fn encode_abort(&self, src: u16, origin: u16, seq: u32, t_send_s: f64) -> Vec<u8> {
        let mut w = BitWriter::endian(Vec::with_capacity(self.abort_len()), BigEndian);
        let put = |w: &mut BitWriter<Vec<u8>, BigEndian>, bits: u32, v: u32| {
            w.write(bits, v).expect("write to Vec");
        };
        put(&mut w, TYPE_BITS, TYPE_ABORT as u32);
        put(&mut w, ID_BITS, (src as u32).min(ID_MAX));
        put(&mut w, ID_BITS, (origin as u32).min(ID_MAX));
        put(&mut w, SEQ_BITS, seq & SEQ_MASK);
        put(&mut w, TIME_BITS, quant_time(t_send_s));
        put(&mut w, ABORT_PAD_BITS, 0);
        debug_assert!(w.byte_aligned());
        self.seal(w.into_writer())
    }

    /// Checks integrity (length, CRC, tag) and decodes. Never panics, whatever the bytes.
    pub fn decode(&self, bytes: &[u8]) -> Result<Message, DecodeError> {
        let n = bytes.len();
        // (An abort is as long as a request.)
        if n != self.state_len() && n != self.request_len() && n != self.abort_len() {
            return Err(DecodeError::Length);
        }
        let (signed, crc) = bytes.split_at(n - CRC_LEN);
        if X25.checksum(signed).to_be_bytes() != crc {
            return Err(DecodeError::Crc);
        }
        let body_len = n - CRC_LEN - self.tag_len();
        let (body, tag) = signed.split_at(body_len);
        if let Some(k) = &self.key {
            if !k.verify(body, tag) {
                return Err(DecodeError::Auth);
            }
        }
        let mut r = BitReader::endian(Cursor::new(body), BigEndian);
        parse(&mut r, body_len, self.extended).ok_or(DecodeError::Field)
    }
}

/// A mission's codec takes only its own kind of state frame (`extended` or not): the
/// other is a frame from another mission.
fn parse(
    r: &mut BitReader<Cursor<&[u8]>, BigEndian>,
    body_len: usize,
    extended: bool,
) -> Option<Message> {
    let ty: u8 = r.read(TYPE_BITS).ok()?;
    let src: u16 = r.read(ID_BITS).ok()?;
    match (ty, body_len) {
        (TYPE_STATE, STATE_BODY_LEN) | (TYPE_STATE_EXT, STATE_EXT_BODY_LEN)
            if (ty == TYPE_STATE_EXT) == extended =>
        {
            let seq: u32 = r.read(SEQ_BITS).ok()?;
            let t: u32 = r.read(TIME_BITS).ok()?;
            let e: i32 = r.read_signed(POS_BITS).ok()?;
            let nn: i32 = r.read_signed(POS_BITS).ok()?;
            let h: u32 = r.read(ANGLE_BITS).ok()?;
            let u: u32 = r.read(SPEED_BITS).ok()?;
            let fa: u32 = r.read(ANGLE_BITS).ok()?;
            let (mut depth_m, mut sd_m) = (0.0, 0.0);
            if extended {
                let d: u32 = r.read(DEPTH_BITS).ok()?;
                let sd: u32 = r.read(SD_BITS).ok()?;
                (depth_m, sd_m) = (d as f64 * DEPTH_RES_M, sd as f64 * SD_RES_M);
            }
            let pad_bits = if extended {
                STATE_EXT_PAD_BITS
            } else {
                STATE_PAD_BITS
            };
            if pad_bits > 0 && r.read::<u8>(pad_bits).ok()? != 0 {
                return None;
            }
            Some(Message::State(SharedState {
                src,
                seq,
                t_fix_s: t as f64 * TIME_RES_S,
                pos: Point::new(e as f64 * POS_RES_M, nn as f64 * POS_RES_M),
                heading: h as f64 * ANGLE_RES_RAD,
                speed_mps: u as f64 * SPEED_RES_MPS,
                frame_angle: fa as f64 * ANGLE_RES_RAD,
                depth_m,
                sd_m,
            }))
        }
        (TYPE_REQUEST, REQUEST_BODY_LEN) => {
            let target: u16 = r.read(ID_BITS).ok()?;
            let seq: u32 = r.read(SEQ_BITS).ok()?;
            let t: u32 = r.read(TIME_BITS).ok()?;
            let pad: u8 = r.read(REQUEST_PAD_BITS).ok()?;
            (pad == 0).then_some(Message::Request {
                src,
                target,
                seq,
                t_send_s: t as f64 * TIME_RES_S,
            })
        }
        (TYPE_ABORT, ABORT_BODY_LEN) => {
            let origin: u16 = r.read(ID_BITS).ok()?;
            let seq: u32 = r.read(SEQ_BITS).ok()?;
            let t: u32 = r.read(TIME_BITS).ok()?;
            let pad: u8 = r.read(ABORT_PAD_BITS).ok()?;
            (pad == 0).then_some(Message::Abort {
                src,
                origin,
                seq,
                t_send_s: t as f64 * TIME_RES_S,
            })
        }
        _ => None,
    }
}
