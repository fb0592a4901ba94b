//! The acoustic frame's field widths and resolutions, and the mission limits that follow
//! from them. The gateway's codec packs with these and mission validation bounds with
//! them, so a valid mission can never produce a value the wire would saturate.

use std::f64::consts::TAU;

/// Frame type (0 = state, 1 = poll request, 2 = abort, 3 = state with depth and stated
/// uncertainty).
pub const TYPE_BITS: u32 = 3;
/// Source (and poll target) id: the vehicle's index in the mission.
pub const ID_BITS: u32 = 5;
/// Sequence number, modulo 2^8.
pub const SEQ_BITS: u32 = 8;
/// Time of fix (state) or time sent (request, abort), unsigned.
pub const TIME_BITS: u32 = 24;
/// Time steps per second: a resolution of 0.01 s.
pub const TIME_STEPS_PER_S: u32 = 100;
/// East and north, each two's complement.
pub const POS_BITS: u32 = 20;
/// Position steps per metre: a resolution of 0.1 m.
pub const POS_STEPS_PER_M: u32 = 10;
/// Heading and frame angle, each a fraction of a full turn.
pub const ANGLE_BITS: u32 = 12;
/// Speed, unsigned.
pub const SPEED_BITS: u32 = 10;
/// Speed steps per m/s: a resolution of 0.01 m/s.
pub const SPEED_STEPS_PER_MPS: u32 = 100;
/// Depth (extended state frame), unsigned.
pub const DEPTH_BITS: u32 = 12;
/// Depth steps per metre: a resolution of 0.1 m.
pub const DEPTH_STEPS_PER_M: u32 = 10;
/// The sender's stated position uncertainty (one axis's standard deviation; extended
/// state frame), unsigned, saturating at its largest value.
pub const SD_BITS: u32 = 10;
/// Uncertainty steps per metre: a resolution of 0.1 m (the field ends at 102.3 m).
pub const SD_STEPS_PER_M: u32 = 10;
/// Truncated HMAC-SHA256 tag, when the fleet has a key.
pub const TAG_LEN: usize = 6;
/// CRC-16 (X.25) at the end of every frame.
pub const CRC_LEN: usize = 2;

// Resolutions as divisions, which IEEE rounds correctly: 1.0 / 100.0 is the same double
// as the literal 0.01, so quantisation is bit-for-bit what it was with literals.
pub const TIME_RES_S: f64 = 1.0 / TIME_STEPS_PER_S as f64;
pub const POS_RES_M: f64 = 1.0 / POS_STEPS_PER_M as f64;
pub const SPEED_RES_MPS: f64 = 1.0 / SPEED_STEPS_PER_MPS as f64;
pub const DEPTH_RES_M: f64 = 1.0 / DEPTH_STEPS_PER_M as f64;
pub const SD_RES_M: f64 = 1.0 / SD_STEPS_PER_M as f64;
/// Steps in a full turn.
pub const ANGLE_STEPS: u32 = 1 << ANGLE_BITS;
pub const ANGLE_RES_RAD: f64 = TAU / ANGLE_STEPS as f64;

/// Largest id, time, position magnitude and speed a field holds, in steps.
pub const ID_MAX: u32 = (1 << ID_BITS) - 1;
pub const SEQ_MASK: u32 = (1 << SEQ_BITS) - 1;
pub const TIME_MAX: u32 = (1 << TIME_BITS) - 1;
pub const POS_MAX: i32 = (1 << (POS_BITS - 1)) - 1;
pub const SPEED_MAX: u32 = (1 << SPEED_BITS) - 1;
pub const DEPTH_MAX: u32 = (1 << DEPTH_BITS) - 1;
pub const SD_MAX: u32 = (1 << SD_BITS) - 1;

/// State body: type, id, seq, time, east, north, heading, speed, frame angle.
pub const STATE_FIELD_BITS: u32 = TYPE_BITS
    + ID_BITS
    + SEQ_BITS
    + TIME_BITS
    + 2 * POS_BITS
    + ANGLE_BITS
    + SPEED_BITS
    + ANGLE_BITS;
/// Extended state body: the state's fields, then depth and the stated uncertainty.
pub const STATE_EXT_FIELD_BITS: u32 = STATE_FIELD_BITS + DEPTH_BITS + SD_BITS;
/// Request body: type, id, target id, seq, time sent.
pub const REQUEST_FIELD_BITS: u32 = TYPE_BITS + 2 * ID_BITS + SEQ_BITS + TIME_BITS;
/// Abort body: type, id (the sender), origin id (where the abort was asked for), seq,
/// time sent. The same size as a request, told apart by its type.
pub const ABORT_FIELD_BITS: u32 = TYPE_BITS + 2 * ID_BITS + SEQ_BITS + TIME_BITS;
/// Bodies are padded with zero bits to whole bytes.
pub const STATE_BODY_LEN: usize = STATE_FIELD_BITS.div_ceil(8) as usize;
pub const STATE_EXT_BODY_LEN: usize = STATE_EXT_FIELD_BITS.div_ceil(8) as usize;
pub const REQUEST_BODY_LEN: usize = REQUEST_FIELD_BITS.div_ceil(8) as usize;
pub const ABORT_BODY_LEN: usize = ABORT_FIELD_BITS.div_ceil(8) as usize;
pub const STATE_PAD_BITS: u32 = 8 * STATE_BODY_LEN as u32 - STATE_FIELD_BITS;
pub const STATE_EXT_PAD_BITS: u32 = 8 * STATE_EXT_BODY_LEN as u32 - STATE_EXT_FIELD_BITS;
pub const REQUEST_PAD_BITS: u32 = 8 * REQUEST_BODY_LEN as u32 - REQUEST_FIELD_BITS;
pub const ABORT_PAD_BITS: u32 = 8 * ABORT_BODY_LEN as u32 - ABORT_FIELD_BITS;

// Mission limits. Those in metres and seconds are rounded down to whole thousands: a
// limit people can remember, with a margin below the field's true end.

/// The largest fleet: one id per vehicle.
pub const MAX_VEHICLES: usize = 1 << ID_BITS;
/// |east| and |north| must stay within this (the field ends at 52 428.7 m).
pub const MAX_COORD_M: f64 = (POS_MAX as u32 / POS_STEPS_PER_M / 1000 * 1000) as f64;
/// Mission time must stay within this (the field ends at 167 772.15 s).
pub const MAX_DURATION_S: f64 = (TIME_MAX / TIME_STEPS_PER_S / 1000 * 1000) as f64;
/// The top speed the field holds (10.23 m/s).
pub const MAX_SPEED_MPS: f64 = SPEED_MAX as f64 / SPEED_STEPS_PER_MPS as f64;
/// The deepest a vehicle may be (the field ends at 409.5 m).
pub const MAX_DEPTH_M: f64 = (DEPTH_MAX / DEPTH_STEPS_PER_M / 100 * 100) as f64;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_match_the_documented_layout() {
        assert_eq!((STATE_BODY_LEN, STATE_PAD_BITS), (15, 6));
        // The extended state: two bytes more, no padding.
        assert_eq!((STATE_EXT_BODY_LEN, STATE_EXT_PAD_BITS), (17, 0));
        assert_eq!(MAX_DEPTH_M, 400.0);
        assert!(MAX_DEPTH_M <= DEPTH_MAX as f64 * DEPTH_RES_M);
        assert_eq!((REQUEST_BODY_LEN, REQUEST_PAD_BITS), (6, 3));
        // An abort is as long as a request: the decoder tells them apart by type.
        assert_eq!((ABORT_BODY_LEN, ABORT_PAD_BITS), (REQUEST_BODY_LEN, 3));
        assert_eq!(MAX_VEHICLES, 32);
        assert_eq!(MAX_COORD_M, 52_000.0);
        assert_eq!(MAX_DURATION_S, 167_000.0);
        assert_eq!(MAX_SPEED_MPS, 10.23);
        assert_eq!((TIME_RES_S, POS_RES_M, SPEED_RES_MPS), (0.01, 0.1, 0.01));
        assert!(MAX_COORD_M <= POS_MAX as f64 * POS_RES_M);
        assert!(MAX_DURATION_S <= TIME_MAX as f64 * TIME_RES_S);
    }
}
