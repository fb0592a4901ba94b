//! MOOS v10's wire format, pure: what a MOOSDB and its clients send each other over TCP.
//!
//! **A message** (`CMOOSMsg::Serialize`), every number little-endian: its whole length
//! in bytes (an `i32`, this field included), its id (`i32`), its kind and data type (one
//! byte each: `N` notify, `R` register, `T` timing, `W` welcome, `K` poison...; `D`
//! double, `S` string, `B` binary), four strings (each an `i32` length and its bytes,
//! no terminator): the source, the source's aux, the originating community, the key;
//! three `f64`: the time (MOOS time: Unix seconds times `MOOSTimeWarp`), the double
//! value, a second double; and the string value (a string, or binary data).
//!
//! **A packet** (`CMOOSCommPkt`): its whole length (`i32`, the header included), how many
//! messages it holds (`i32`), a compression flag (one byte, 0: shoal, like MOOS itself,
//! never compresses, and refuses a compressed packet), then the messages.
//!
//! **The handshake** (`CMOOSCommClient::HandShake` of an asynchronous client): the
//! protocol string `ELKS CAN'T DANCE 2/8/10` padded with zeros to 32 bytes, then a packet
//! of one `i` (data) message whose key is `asynchronous` and whose string is the client's
//! name. The MOOSDB answers with a packet whose first message is a welcome (`W`: its
//! community, `asynchronous` as its string when it is a v10 DB, the client's clock skew
//! as its double, `hostname=...` in its source aux) or a poison (`K`: the refusal's
//! reason, such as a name already taken). After it an asynchronous client sends a timing
//! message (`T`, key `_async_timing`, its local time) at least once a second, and its
//! mail as it comes.
//!
//! Decoding checks every length against the bytes there are and against
//! [`MAX_PACKET`], and every count against the messages found: a bad packet is an error,
//! never a panic. Names (source, aux, community, key) must be UTF-8; the string value is
//! kept as bytes, so a message decoded and encoded again is the same bytes.

use thiserror::Error;

/// The protocol string a v10 client announces itself with.
pub const PROTOCOL: &[u8] = b"ELKS CAN'T DANCE 2/8/10";
/// The protocol string's field: it is padded with zeros to this many bytes.
pub const PROTOCOL_LEN: usize = 32;
/// The handshake key of an asynchronous (v10) client, and a v10 DB's welcome string.
pub const ASYNCHRONOUS: &str = "asynchronous";
/// The key of an asynchronous client's timing message.
pub const TIMING_KEY: &str = "_async_timing";
/// The largest packet decoded (bytes): MOOS's own clients buffer far less, so a length
/// beyond it is a corrupt stream, not mail.
pub const MAX_PACKET: usize = 16 * 1024 * 1024;
/// A packet's header: its length, its count, its compression flag.
pub const PACKET_HEADER: usize = 9;
/// The smallest message: its length, id, kind, data type, five empty strings, three
/// doubles.
pub const MIN_MESSAGE: usize = 4 + 4 + 2 + 5 * 4 + 3 * 8;

/// Message kinds (`m_cMsgType`).
pub mod kind {
    pub const NOTIFY: u8 = b'N';
    pub const REGISTER: u8 = b'R';
    pub const UNREGISTER: u8 = b'U';
    pub const WILDCARD_REGISTER: u8 = b'*';
    pub const WILDCARD_UNREGISTER: u8 = b'/';
    pub const COMMAND: u8 = b'C';
    pub const ANONYMOUS: u8 = b'A';
    pub const NULL: u8 = b'.';
    pub const DATA: u8 = b'i';
    pub const POISON: u8 = b'K';
    pub const WELCOME: u8 = b'W';
    pub const SERVER_REQUEST: u8 = b'Q';
    pub const TIMING: u8 = b'T';
    pub const TERMINATE: u8 = b'^';
    pub const NOT_SET: u8 = b'~';
}

/// Data types (`m_cDataType`).
pub mod data {
    pub const DOUBLE: u8 = b'D';
    pub const STRING: u8 = b'S';
    pub const BINARY: u8 = b'B';
}

/// What is wrong with bytes that were to be a MOOS packet or message.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MoosError {
    #[error("{what}: {need} bytes needed, {have} there")]
    Short {
        what: &'static str,
        need: usize,
        have: usize,
    },
    #[error("a packet length of {0} bytes (at least {PACKET_HEADER}, at most {MAX_PACKET})")]
    PacketLength(i64),
    #[error("a packet stating {0} messages")]
    NegativeCount(i64),
    #[error("a compressed packet (flag {0}): shoal decodes uncompressed packets only")]
    Compressed(u8),
    #[error("a message length of {stated} bytes where {room} remain in its packet (at least {MIN_MESSAGE})")]
    MessageLength { stated: i64, room: usize },
    #[error("a message whose fields take {used} bytes but whose length says {stated}")]
    MessageMismatch { stated: usize, used: usize },
    #[error("a {field} string of {stated} bytes where {room} remain in its message")]
    StringLength {
        field: &'static str,
        stated: i64,
        room: usize,
    },
    #[error("the {field} is not UTF-8")]
    NotUtf8 { field: &'static str },
    #[error("a packet stating {stated} messages that holds {found}")]
    Count { stated: usize, found: usize },
    #[error("{0} bytes after the packet's last message")]
    Trailing(usize),
    #[error("the MOOSDB refused the connection: {0}")]
    Refused(String),
    #[error("the MOOSDB answered the handshake with a message of kind {0:?}, not a welcome")]
    NotWelcome(char),
    #[error("the MOOSDB answered the handshake with an empty packet")]
    NoWelcome,
}

/// One MOOS message, every field as the wire carries it.
#[derive(Debug, Clone, PartialEq)]
pub struct Msg {
    pub id: i32,
    /// A [`kind`].
    pub kind: u8,
    /// A [`data`] type.
    pub data_type: u8,
    pub src: String,
    pub src_aux: String,
    pub community: String,
    pub key: String,
    /// MOOS time (s).
    pub time: f64,
    pub val: f64,
    pub val2: f64,
    /// The string value, or binary data.
    pub sval: Vec<u8>,
}

impl Msg {
    /// A double message as `CMOOSMsg(kind, key, val, time)` makes it (id -1, `val2` -1,
    /// no source: the client's post fills those).
    pub fn double(kind: u8, key: &str, val: f64, time: f64) -> Msg {
        Msg {
            id: -1,
            kind,
            data_type: data::DOUBLE,
            src: String::new(),
            src_aux: String::new(),
            community: String::new(),
            key: key.to_string(),
            time,
            val,
            val2: -1.0,
            sval: Vec::new(),
        }
    }

    /// A string message (its double -1, as MOOS makes it).
    pub fn string(kind: u8, key: &str, s: &str, time: f64) -> Msg {
        Msg {
            data_type: data::STRING,
            val: -1.0,
            sval: s.as_bytes().to_vec(),
            ..Msg::double(kind, key, -1.0, time)
        }
    }

    /// A binary message.
    pub fn binary(kind: u8, key: &str, bytes: &[u8], time: f64) -> Msg {
        Msg {
            data_type: data::BINARY,
            sval: bytes.to_vec(),
            ..Msg::string(kind, key, "", time)
        }
    }

    /// The string value, if it is a string message in UTF-8.
    pub fn text(&self) -> Option<&str> {
        (self.data_type == data::STRING)
            .then(|| std::str::from_utf8(&self.sval).ok())
            .flatten()
    }

    /// The double value, if it is a double message.
    pub fn number(&self) -> Option<f64> {
        (self.data_type == data::DOUBLE).then_some(self.val)
    }

    /// Its length on the wire (bytes).
    pub fn encoded_len(&self) -> usize {
        MIN_MESSAGE
            + self.src.len()
            + self.src_aux.len()
            + self.community.len()
            + self.key.len()
            + self.sval.len()
    }

    /// Appends it, as the wire carries it, to `out`.
    pub fn encode_into(&self, out: &mut Vec<u8>) {
        let len = i32::try_from(self.encoded_len()).expect("a message under 2 GiB");
        out.extend_from_slice(&len.to_le_bytes());
        out.extend_from_slice(&self.id.to_le_bytes());
        out.push(self.kind);
        out.push(self.data_type);
        for s in [&self.src, &self.src_aux, &self.community, &self.key] {
            put_bytes(out, s.as_bytes());
        }
        for x in [self.time, self.val, self.val2] {
            out.extend_from_slice(&x.to_le_bytes());
        }
        put_bytes(out, &self.sval);
    }

    /// The message at the start of `buf` and the bytes it took.
    pub fn decode(buf: &[u8]) -> Result<(Msg, usize), MoosError> {
        let mut head = Reader::new(buf, "a message's length");
        let stated = head.i32()? as i64;
        if stated < MIN_MESSAGE as i64 || stated > buf.len() as i64 {
            return Err(MoosError::MessageLength {
                stated,
                room: buf.len(),
            });
        }
        let len = stated as usize;
        let mut r = Reader::new(&buf[..len], "a message");
        r.pos = 4;
        let id = r.i32()?;
        let kind = r.u8()?;
        let data_type = r.u8()?;
        let src = r.name("source")?;
        let src_aux = r.name("source aux")?;
        let community = r.name("community")?;
        let key = r.name("key")?;
        let time = r.f64()?;
        let val = r.f64()?;
        let val2 = r.f64()?;
        let sval = r.bytes("string value")?.to_vec();
        if r.pos != len {
            return Err(MoosError::MessageMismatch {
                stated: len,
                used: r.pos,
            });
        }
        Ok((
            Msg {
                id,
                kind,
                data_type,
                src,
                src_aux,
                community,
                key,
                time,
                val,
                val2,
                sval,
            },
            len,
        ))
    }
}

fn put_bytes(out: &mut Vec<u8>, b: &[u8]) {
    let len = i32::try_from(b.len()).expect("a string under 2 GiB");
    out.extend_from_slice(&len.to_le_bytes());
    out.extend_from_slice(b);
}

/// Reads little-endian fields from a slice, every read checked.
struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    what: &'static str,
}

impl<'a> Reader<'a> {
    fn new(buf: &'a [u8], what: &'static str) -> Self {
        Reader { buf, pos: 0, what }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], MoosError> {
        if self.buf.len() - self.pos < n {
            return Err(MoosError::Short {
                what: self.what,
                need: self.pos + n,
                have: self.buf.len(),
            });
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn u8(&mut self) -> Result<u8, MoosError> {
        Ok(self.take(1)?[0])
    }

    fn i32(&mut self) -> Result<i32, MoosError> {
        Ok(i32::from_le_bytes(
            self.take(4)?.try_into().expect("4 bytes"),
        ))
    }

    fn f64(&mut self) -> Result<f64, MoosError> {
        Ok(f64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }

    fn bytes(&mut self, field: &'static str) -> Result<&'a [u8], MoosError> {
        let stated = self.i32()? as i64;
        let room = self.buf.len() - self.pos;
        if stated < 0 || stated > room as i64 {
            return Err(MoosError::StringLength {
                field,
                stated,
                room,
            });
        }
        self.take(stated as usize)
    }

    fn name(&mut self, field: &'static str) -> Result<String, MoosError> {
        let b = self.bytes(field)?;
        String::from_utf8(b.to_vec()).map_err(|_| MoosError::NotUtf8 { field })
    }
}

/// A packet of `msgs`, as the wire carries it.
pub fn encode_packet(msgs: &[Msg]) -> Vec<u8> {
    let len = PACKET_HEADER + msgs.iter().map(Msg::encoded_len).sum::<usize>();
    let mut out = Vec::with_capacity(len);
    out.extend_from_slice(&i32::try_from(len).expect("under 2 GiB").to_le_bytes());
    out.extend_from_slice(
        &i32::try_from(msgs.len())
            .expect("under 2^31 messages")
            .to_le_bytes(),
    );
    out.push(0);
    for m in msgs {
        m.encode_into(&mut out);
    }
    out
}

/// The whole length of the packet whose first bytes are `head` (for reading a stream:
/// how many bytes to wait for), once its 4-byte length is there; an error for a length
/// no packet has.
pub fn packet_len(head: &[u8]) -> Result<Option<usize>, MoosError> {
    let Some(b) = head.get(..4) else {
        return Ok(None);
    };
    let stated = i32::from_le_bytes(b.try_into().expect("4 bytes")) as i64;
    if stated < PACKET_HEADER as i64 || stated > MAX_PACKET as i64 {
        return Err(MoosError::PacketLength(stated));
    }
    Ok(Some(stated as usize))
}

/// The messages of the packet that is exactly `buf`.
pub fn decode_packet(buf: &[u8]) -> Result<Vec<Msg>, MoosError> {
    let len = packet_len(buf)?.ok_or(MoosError::Short {
        what: "a packet's length",
        need: 4,
        have: buf.len(),
    })?;
    let mut r = Reader::new(buf, "a packet's header");
    if buf.len() < len {
        return Err(MoosError::Short {
            what: "a packet",
            need: len,
            have: buf.len(),
        });
    }
    if buf.len() > len {
        return Err(MoosError::Trailing(buf.len() - len));
    }
    r.pos = 4;
    let count = r.i32()? as i64;
    if count < 0 {
        return Err(MoosError::NegativeCount(count));
    }
    let flag = r.u8()?;
    if flag != 0 {
        return Err(MoosError::Compressed(flag));
    }
    let count = count as usize;
    let mut msgs = Vec::with_capacity(count.min(len / MIN_MESSAGE));
    let mut pos = PACKET_HEADER;
    while msgs.len() < count {
        if pos == len {
            return Err(MoosError::Count {
                stated: count,
                found: msgs.len(),
            });
        }
        let (m, used) = Msg::decode(&buf[pos..len])?;
        msgs.push(m);
        pos += used;
    }
    if pos != len {
        return Err(MoosError::Trailing(len - pos));
    }
    Ok(msgs)
}

/// What a client sends first: the protocol string, padded, and the packet that names it
/// as an asynchronous client `name`, stamped with MOOS time `time`.
pub fn handshake(name: &str, time: f64) -> Vec<u8> {
    let mut out = vec![0u8; PROTOCOL_LEN];
    out[..PROTOCOL.len()].copy_from_slice(PROTOCOL);
    out.extend(encode_packet(&[Msg::string(
        kind::DATA,
        ASYNCHRONOUS,
        name,
        time,
    )]));
    out
}

/// The MOOSDB's answer to a handshake, as a client uses it.
#[derive(Debug, Clone, PartialEq)]
pub struct Welcome {
    /// The DB's community (its vehicle, by MOOS-IvP's convention).
    pub community: String,
    /// Whether the DB is a v10 (asynchronous) one.
    pub asynchronous: bool,
    /// The client's clock skew as the DB measured it (s).
    pub skew_s: f64,
    /// The DB's host as it sees itself (`hostname=` in the source aux), if it said.
    pub db_host: Option<String>,
}

/// The welcome of the DB's answer to the handshake (its packet's messages), or the
/// refusal it is.
pub fn welcome(reply: &[Msg]) -> Result<Welcome, MoosError> {
    let first = reply.first().ok_or(MoosError::NoWelcome)?;
    match first.kind {
        kind::WELCOME => Ok(Welcome {
            community: first.community.clone(),
            // Its string, whatever its data type says: a real MOOSDB's welcome is a
            // double (the skew) that carries the string too.
            asynchronous: std::str::from_utf8(&first.sval)
                .is_ok_and(|s| s.eq_ignore_ascii_case(ASYNCHRONOUS)),
            skew_s: first.val,
            db_host: first
                .src_aux
                .split(',')
                .filter_map(|kv| kv.split_once('='))
                .find(|(k, _)| k.trim().eq_ignore_ascii_case("hostname"))
                .map(|(_, v)| v.trim().to_string()),
        }),
        kind::POISON => Err(MoosError::Refused(
            String::from_utf8_lossy(&first.sval).into_owned(),
        )),
        k => Err(MoosError::NotWelcome(k as char)),
    }
}

/// A connected client's outgoing mail, as `CMOOSCommClient::Post` stamps it: its own
/// name as the source and ids counting from 0 (a timing message goes out unposted: id
/// -1, no source).
#[derive(Debug, Clone)]
pub struct Poster {
    name: String,
    next_id: i32,
}

impl Poster {
    pub fn new(name: &str) -> Self {
        Poster {
            name: name.to_string(),
            next_id: 0,
        }
    }

    fn post(&mut self, mut m: Msg) -> Msg {
        m.src = self.name.clone();
        m.id = self.next_id;
        self.next_id = self.next_id.wrapping_add(1);
        m
    }

    /// A double notification of `key` at MOOS time `time`.
    pub fn notify(&mut self, key: &str, val: f64, time: f64) -> Msg {
        self.post(Msg::double(kind::NOTIFY, key, val, time))
    }

    /// A string notification.
    pub fn notify_text(&mut self, key: &str, s: &str, time: f64) -> Msg {
        self.post(Msg::string(kind::NOTIFY, key, s, time))
    }

    /// A subscription to `key`, at most once per `interval_s` (0: every change).
    pub fn register(&mut self, key: &str, interval_s: f64, time: f64) -> Msg {
        self.post(Msg::double(kind::REGISTER, key, interval_s, time))
    }

    /// The timing message an asynchronous client sends at least once a second, of its
    /// local MOOS time.
    pub fn timing(&self, local_time: f64) -> Msg {
        Msg::double(kind::TIMING, TIMING_KEY, 0.0, local_time)
    }
}

/// Whether `s` is a MOOSDB's address, `HOST:PORT` with a port above 0 (as `--moosdb`
/// takes it); else why not.
pub fn check_db_addr(s: &str) -> Result<(), String> {
    match s.rsplit_once(':') {
        Some((host, port)) if !host.is_empty() && port.parse::<u16>().is_ok_and(|p| p > 0) => {
            Ok(())
        }
        _ => Err(format!(
            "\"{s}\": expected HOST:PORT, such as localhost:9000"
        )),
    }
}

/// Mission time (s) of MOOS time `moos_time` in a community at `warp` whose mission began
/// at Unix time `epoch_s`: MOOS time is Unix time times the warp.
pub fn mission_time_s(moos_time: f64, epoch_s: f64, warp: f64) -> f64 {
    moos_time - epoch_s * warp
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// `NAV_X` = 12.5 from uSimMarine at MOOS time 1000.25, by hand from the layout.
    fn nav_x_bytes() -> Vec<u8> {
        let mut b = Vec::new();
        let strings: [&[u8]; 4] = [b"uSimMarine", b"", b"alpha", b"NAV_X"];
        let len = MIN_MESSAGE + 10 + 5 + 5;
        b.extend_from_slice(&(len as i32).to_le_bytes());
        b.extend_from_slice(&7i32.to_le_bytes());
        b.extend_from_slice(b"ND");
        for s in strings {
            b.extend_from_slice(&(s.len() as i32).to_le_bytes());
            b.extend_from_slice(s);
        }
        for x in [1000.25f64, 12.5, -1.0] {
            b.extend_from_slice(&x.to_le_bytes());
        }
        b.extend_from_slice(&0i32.to_le_bytes());
        b
    }

    #[test]
    fn a_message_is_the_bytes_moos_lays_out() {
        let m = Msg {
            id: 7,
            src: "uSimMarine".into(),
            community: "alpha".into(),
            ..Msg::double(kind::NOTIFY, "NAV_X", 12.5, 1000.25)
        };
        let mut out = Vec::new();
        m.encode_into(&mut out);
        assert_eq!(out, nav_x_bytes());
        assert_eq!(out.len(), m.encoded_len());
        assert_eq!(Msg::decode(&out).unwrap(), (m, out.len()));
    }

    #[test]
    fn a_packet_has_its_length_its_count_and_no_compression() {
        let a = Msg::string(kind::NOTIFY, "DEPLOY", "true", 5.0);
        let b = Msg::binary(kind::NOTIFY, "BLOB", &[0, 255, 10], 6.0);
        let p = encode_packet(&[a.clone(), b.clone()]);
        let len = PACKET_HEADER + a.encoded_len() + b.encoded_len();
        assert_eq!(p[..4], (len as i32).to_le_bytes());
        assert_eq!(p[4..8], 2i32.to_le_bytes());
        assert_eq!(p[8], 0);
        assert_eq!(packet_len(&p[..3]), Ok(None));
        assert_eq!(packet_len(&p), Ok(Some(len)));
        let got = decode_packet(&p).unwrap();
        assert_eq!(got, [a, b]);
        assert_eq!(got[0].text(), Some("true"));
        assert_eq!(got[0].number(), None);
        assert_eq!(got[1].sval, [0, 255, 10]);
        assert_eq!(decode_packet(&encode_packet(&[])).unwrap(), []);
    }

    #[test]
    fn the_handshake_announces_the_protocol_and_an_asynchronous_name() {
        let h = handshake("shoal_bridge_auv2", 1.5e9);
        assert_eq!(&h[..23], b"ELKS CAN'T DANCE 2/8/10");
        assert!(h[23..32].iter().all(|&b| b == 0));
        let msgs = decode_packet(&h[32..]).unwrap();
        assert_eq!(msgs.len(), 1);
        let m = &msgs[0];
        assert_eq!((m.kind, m.key.as_str()), (kind::DATA, "asynchronous"));
        assert_eq!(m.text(), Some("shoal_bridge_auv2"));
        assert_eq!((m.id, m.time, m.src.as_str()), (-1, 1.5e9, ""));
    }

    #[test]
    fn a_welcome_gives_the_community_and_a_poison_is_a_refusal() {
        let w = Msg {
            community: "auv2".into(),
            src_aux: "hostname=lake-auv2".into(),
            val: 0.004,
            ..Msg::string(kind::WELCOME, "", "asynchronous", 0.0)
        };
        assert_eq!(
            welcome(&[w]).unwrap(),
            Welcome {
                community: "auv2".into(),
                asynchronous: true,
                skew_s: 0.004,
                db_host: Some("lake-auv2".into()),
            }
        );
        let old = Msg::string(kind::WELCOME, "", "", 0.0);
        assert!(!welcome(&[old]).unwrap().asynchronous);
        let k = Msg::string(kind::POISON, "", "client name already in use", 0.0);
        assert_eq!(
            welcome(&[k]).unwrap_err().to_string(),
            "the MOOSDB refused the connection: client name already in use"
        );
        assert_eq!(welcome(&[]), Err(MoosError::NoWelcome));
        assert_eq!(
            welcome(&[Msg::double(kind::NOTIFY, "X", 1.0, 0.0)]),
            Err(MoosError::NotWelcome('N'))
        );
    }

    #[test]
    fn posts_carry_the_clients_name_and_count_their_ids() {
        let mut p = Poster::new("shoal_bridge_auv2");
        let r = p.register("NAV_LAT", 0.0, 10.0);
        let n = p.notify("DESIRED_HEADING", 90.0, 11.0);
        let s = p.notify_text("NODE_REPORT", "NAME=auv1,X=1", 12.0);
        assert_eq!((r.kind, r.id, r.val), (kind::REGISTER, 0, 0.0));
        assert_eq!(
            (n.kind, n.id, n.val, n.number()),
            (kind::NOTIFY, 1, 90.0, Some(90.0))
        );
        assert_eq!((s.id, s.text()), (2, Some("NAME=auv1,X=1")));
        assert!([&r, &n, &s].iter().all(|m| m.src == "shoal_bridge_auv2"));
        let t = p.timing(13.0);
        assert_eq!(
            (t.kind, t.key.as_str(), t.id, t.src.as_str(), t.time),
            (kind::TIMING, "_async_timing", -1, "", 13.0)
        );
    }

    #[test]
    fn moos_time_is_unix_time_times_the_warp() {
        // Ten wall seconds after an epoch at warp 10: 100 mission seconds.
        let epoch = 1_766_390_400.0;
        assert_eq!(mission_time_s((epoch + 10.0) * 10.0, epoch, 10.0), 100.0);
        assert_eq!(mission_time_s(epoch + 3.0, epoch, 1.0), 3.0);
    }

    #[test]
    fn bad_packets_are_errors_that_say_what_is_wrong() {
        let good = encode_packet(&[Msg::double(kind::NOTIFY, "NAV_X", 1.0, 2.0)]);
        let with = |f: &dyn Fn(&mut Vec<u8>)| {
            let mut b = good.clone();
            f(&mut b);
            decode_packet(&b).unwrap_err()
        };
        // Short: the stream stopped inside it.
        assert_eq!(
            decode_packet(&good[..good.len() - 1]).unwrap_err(),
            MoosError::Short {
                what: "a packet",
                need: good.len(),
                have: good.len() - 1
            }
        );
        assert!(matches!(
            decode_packet(&good[..2]),
            Err(MoosError::Short { need: 4, .. })
        ));
        // Oversized, negative or below the header.
        for len in [i32::MAX, -5, 8] {
            assert_eq!(
                with(&|b| b[..4].copy_from_slice(&len.to_le_bytes())),
                MoosError::PacketLength(len as i64)
            );
        }
        // More messages stated than there are; a negative count; one fewer than there are.
        assert_eq!(
            with(&|b| b[4..8].copy_from_slice(&2i32.to_le_bytes())),
            MoosError::Count {
                stated: 2,
                found: 1
            }
        );
        assert_eq!(
            with(&|b| b[4..8].copy_from_slice(&(-1i32).to_le_bytes())),
            MoosError::NegativeCount(-1)
        );
        assert_eq!(
            with(&|b| b[4..8].copy_from_slice(&0i32.to_le_bytes())),
            MoosError::Trailing(good.len() - PACKET_HEADER)
        );
        // Compressed.
        assert_eq!(with(&|b| b[8] = 1), MoosError::Compressed(1));
        // A message longer than its packet, shorter than any message.
        assert!(matches!(
            with(&|b| b[9..13].copy_from_slice(&1000i32.to_le_bytes())),
            MoosError::MessageLength { stated: 1000, .. }
        ));
        assert!(matches!(
            with(&|b| b[9..13].copy_from_slice(&10i32.to_le_bytes())),
            MoosError::MessageLength { stated: 10, .. }
        ));
        // A string longer than its message; a key that is not UTF-8.
        let key_at = PACKET_HEADER + 4 + 4 + 2 + 3 * 4;
        assert!(matches!(
            with(&|b| b[key_at..key_at + 4].copy_from_slice(&99i32.to_le_bytes())),
            MoosError::StringLength {
                field: "key",
                stated: 99,
                ..
            }
        ));
        assert_eq!(
            with(&|b| b[key_at + 4] = 0xff),
            MoosError::NotUtf8 { field: "key" }
        );
        // Bytes after the packet it says it is.
        let mut long = good.clone();
        long.push(0);
        assert_eq!(decode_packet(&long), Err(MoosError::Trailing(1)));
    }

    /// A Python that imports pymoos2 (PyPI, 0.1.0, pure Python; see
    /// [`crate::pytest::python_with`]).
    fn pymoos2() -> Option<std::path::PathBuf> {
        crate::pytest::python_with("pymoos2==0.1.0", "pymoos2.core.MOOSCommPkt", false)
    }

    fn to_json(m: &Msg) -> serde_json::Value {
        let d = |x: f64| hex::encode(x.to_le_bytes());
        serde_json::json!({
            "id": m.id, "kind": m.kind, "data_type": m.data_type, "src": m.src,
            "src_aux": m.src_aux, "community": m.community, "key": m.key,
            "time": d(m.time), "val": d(m.val), "val2": d(m.val2), "sval": hex::encode(&m.sval),
        })
    }

    /// Packets of every data type and of the messages the bridge sends and reads.
    fn cross_packets() -> Vec<Vec<Msg>> {
        let mut p = Poster::new("shoal_bridge_auv2");
        let welcome = Msg {
            community: "auv2".into(),
            src_aux: "hostname=lake-auv2".into(),
            val: 0.0042,
            ..Msg::string(kind::WELCOME, "", "asynchronous", 1.766e10)
        };
        let nav = |key: &str, v: f64| Msg {
            id: 41,
            src: "uSimMarineV22".into(),
            community: "auv2".into(),
            ..Msg::double(kind::NOTIFY, key, v, 1.766390412e10)
        };
        vec![
            vec![],
            vec![welcome],
            vec![
                nav("NAV_LAT", 46.45231),
                nav("NAV_LONG", 6.59012),
                nav("NAV_HEADING", 271.5),
                nav("NAV_SPEED", 1.48),
                nav("NAV_DEPTH", 5.02),
            ],
            vec![
                p.timing(1.766390413e10),
                p.register("NAV_LAT", 0.0, 1.766390413e10),
                p.notify("DESIRED_HEADING", 88.25, 1.766390413e10),
                p.notify_text(
                    "NODE_REPORT",
                    "NAME=auv1,X=12.5,Y=-3,SPD=1.5,HDG=90,TYPE=UUV",
                    1.766390413e10,
                ),
                p.notify_text("SHOAL_NOTE", "ünïcödé, 水", 1.0),
                Msg::binary(kind::NOTIFY, "BLOB", &(0..=255u8).collect::<Vec<_>>(), -1.0),
            ],
        ]
    }

    #[test]
    fn pymoos2_reads_our_packets_and_writes_the_same_bytes_as_we_do() {
        let path = pymoos2();
        let packets = cross_packets();
        let req = serde_json::json!({
            "decode": packets.iter().map(|ms| hex::encode(encode_packet(ms))).collect::<Vec<_>>(),
            "encode": packets.iter().map(|ms| ms.iter().map(to_json).collect::<Vec<_>>()).collect::<Vec<_>>(),
        });
        let mut c = std::process::Command::new("python3");
        c.arg("-c")
            .arg(include_str!("../testdata/pymoos2_cross.py"))
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped());
        if let Some(p) = &path {
            c.env("PYTHONPATH", p);
        }
        let mut kid = c.spawn().expect("python3 runs");
        use std::io::Write;
        kid.stdin
            .take()
            .unwrap()
            .write_all(req.to_string().as_bytes())
            .unwrap();
        let o = kid.wait_with_output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let got: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        for (i, ms) in packets.iter().enumerate() {
            // pymoos2 read every field of every message as we wrote it...
            let theirs = got["decoded"][i].as_array().unwrap();
            assert_eq!(theirs.len(), ms.len(), "packet {i}");
            for (t, m) in theirs.iter().zip(ms) {
                assert_eq!(*t, to_json(m), "packet {i}");
            }
            // ...and wrote the same messages as the same bytes, which we read back.
            let bytes = hex::decode(got["encoded"][i].as_str().unwrap()).unwrap();
            assert_eq!(bytes, encode_packet(ms), "packet {i}");
            assert_eq!(decode_packet(&bytes).unwrap(), *ms, "packet {i}");
        }
    }

    /// Bytes a real MOOSDB (core-moos V10, built from its public sources; nothing of it
    /// is in this repository but what it sent) wrote to a client named `capture_client`
    /// in community `auv2`: its welcome, its refusal of a second client of that name,
    /// and the mail of a NAV_X = 12.5 the client posted and subscribed to.
    #[test]
    fn a_real_moosdbs_bytes_decode_and_encode_again_the_same() {
        let welcome = include_bytes!("../testdata/moosdb/welcome.bin");
        let msgs = decode_packet(welcome).unwrap();
        let w = super::welcome(&msgs).unwrap();
        assert_eq!((w.community.as_str(), w.asynchronous), ("auv2", true));
        assert_eq!(w.db_host.as_deref(), Some("vm"));
        assert_eq!(encode_packet(&msgs), welcome);

        let poison = include_bytes!("../testdata/moosdb/poison.bin");
        let msgs = decode_packet(poison).unwrap();
        assert_eq!(
            super::welcome(&msgs),
            Err(MoosError::Refused(
                "A client of this name (\"capture_client\") already exists".into()
            ))
        );
        assert_eq!(encode_packet(&msgs), poison);

        let mail = include_bytes!("../testdata/moosdb/mail-nav-x.bin");
        let msgs = decode_packet(mail).unwrap();
        assert_eq!(msgs.len(), 1);
        let m = &msgs[0];
        assert_eq!(
            (
                m.kind,
                m.key.as_str(),
                m.number(),
                m.src.as_str(),
                m.community.as_str()
            ),
            (kind::NOTIFY, "NAV_X", Some(12.5), "capture_client", "auv2")
        );
        assert_eq!((m.id, m.val2), (1, -1.0));
        assert_eq!(encode_packet(&msgs), mail);
    }

    fn any_msg() -> impl Strategy<Value = Msg> {
        (
            any::<i32>(),
            prop::sample::select(vec![
                kind::NOTIFY,
                kind::REGISTER,
                kind::TIMING,
                kind::WELCOME,
                kind::DATA,
            ]),
            prop::sample::select(vec![data::DOUBLE, data::STRING, data::BINARY]),
            (
                "[A-Za-z_]{0,12}",
                "[ -~]{0,12}",
                "[a-z0-9]{0,8}",
                "[A-Z_]{0,16}",
            ),
            (any::<f64>(), any::<f64>(), any::<f64>()),
            prop::collection::vec(any::<u8>(), 0..64),
        )
            .prop_map(
                |(id, kind, data_type, (src, src_aux, community, key), (time, val, val2), sval)| {
                    Msg {
                        id,
                        kind,
                        data_type,
                        src,
                        src_aux,
                        community,
                        key,
                        time,
                        val,
                        val2,
                        sval,
                    }
                },
            )
    }

    proptest! {
        /// Encoded and decoded again, any packet is the same bytes (NaNs included:
        /// compared as bytes).
        #[test]
        fn any_packet_round_trips_byte_for_byte(msgs in prop::collection::vec(any_msg(), 0..6)) {
            let bytes = encode_packet(&msgs);
            let back = decode_packet(&bytes).unwrap();
            prop_assert_eq!(back.len(), msgs.len());
            prop_assert_eq!(encode_packet(&back), bytes);
        }

        /// Whatever the bytes, the decoder answers (an error or messages), never panics.
        #[test]
        fn any_bytes_decode_or_fail_without_panicking(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
            let _ = decode_packet(&bytes);
            let _ = Msg::decode(&bytes);
            let _ = packet_len(&bytes);
        }

        /// A good packet cut or corrupted anywhere still never panics.
        #[test]
        fn a_corrupted_packet_never_panics(msgs in prop::collection::vec(any_msg(), 1..4), at in any::<prop::sample::Index>(), byte in any::<u8>(), cut in any::<prop::sample::Index>()) {
            let mut bytes = encode_packet(&msgs);
            let i = at.index(bytes.len());
            bytes[i] = byte;
            let _ = decode_packet(&bytes);
            let n = cut.index(bytes.len());
            let _ = decode_packet(&bytes[..n]);
        }
    }
}
