//! The byte-stream framer for a serial modem: a modem is a transparent pipe, so the
//! host delimits frames itself. Each frame is COBS-encoded (no zero byte inside) and
//! written between two zero delimiters; the reader splits on zeros and decodes, so it
//! resynchronises at the next delimiter after any garbage.

/// The largest frame the deframer accepts (longer runs between delimiters are garbage).
pub const MAX_FRAME: usize = 255;

/// `0x00, COBS(frame), 0x00`: what goes on the serial line for one frame.
pub fn encode(frame: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(frame.len() + frame.len() / 254 + 3);
    out.push(0);
    out.extend_from_slice(&cobs::encode_vec(frame));
    out.push(0);
    out
}

/// Bytes on the serial line for a frame of `len` bytes.
pub fn encoded_len(len: usize) -> usize {
    len + len / 254 + 1 + 2
}

/// Splits a byte stream into frames. Feed it bytes as they come, in any pieces.
#[derive(Debug, Clone, Default)]
pub struct Deframer {
    buf: Vec<u8>,
    /// Skipping an over-long run until the next delimiter.
    overflow: bool,
    /// Runs between delimiters that did not decode, or were too long.
    pub garbage: u64,
    pub frames: u64,
}

impl Deframer {
    /// Drops a partial frame (the line was lost); the counters stay.
    pub fn reset(&mut self) {
        self.buf.clear();
        self.overflow = false;
    }

    /// Feeds bytes; returns every frame completed by them, in order.
    pub fn push(&mut self, bytes: &[u8]) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        for &b in bytes {
            if b != 0 {
                if self.buf.len() >= MAX_FRAME + 2 {
                    self.overflow = true;
                    self.buf.clear();
                }
                if !self.overflow {
                    self.buf.push(b);
                }
                continue;
            }
            // A delimiter ends whatever came before it.
            if self.overflow {
                self.garbage += 1;
                self.overflow = false;
            } else if !self.buf.is_empty() {
                match cobs::decode_vec(&self.buf) {
                    Ok(f) if !f.is_empty() && f.len() <= MAX_FRAME => {
                        self.frames += 1;
                        out.push(f);
                    }
                    _ => self.garbage += 1,
                }
            }
            self.buf.clear();
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_survive_any_split_and_garbage_between_them() {
        let a = vec![1u8, 0, 2, 3, 0, 0, 255];
        let b: Vec<u8> = (0..23).collect();
        let mut stream = b"noise\x07".to_vec();
        stream.extend(encode(&a));
        stream.extend([9, 9, 9]);
        stream.extend(encode(&b));
        assert_eq!(encoded_len(a.len()), encode(&a).len());
        for split in 0..stream.len() {
            let mut d = Deframer::default();
            let mut got = d.push(&stream[..split]);
            got.extend(d.push(&stream[split..]));
            assert_eq!(got, vec![a.clone(), b.clone()], "split at {split}");
        }
    }

    #[test]
    fn an_over_long_run_is_skipped_to_the_next_delimiter() {
        let mut d = Deframer::default();
        let mut stream = vec![7u8; 1000];
        stream.extend(encode(&[1, 2, 3]));
        assert_eq!(d.push(&stream), vec![vec![1, 2, 3]]);
        assert_eq!(d.garbage, 1);
    }
}
