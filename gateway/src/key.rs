//! Keys: the fleet key read from a key file, and the link key derived from it for one
//! mission and one run, so frames from another mission or an earlier run fail their tag.

use hmac::{Hmac, Mac};
use sha2::{Digest, Sha256};
// From core, not the codec: the codec uses keys, so keys must not depend on the codec.
use shoal_core::wire::TAG_LEN;

type HmacSha256 = Hmac<Sha256>;

/// Why a key file is unusable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KeyError {
    #[error("expected the key as hexadecimal digits (comments start with '#'): {0}")]
    NotHex(String),
    #[error("the key is {0} bytes; at least 16 are needed")]
    TooShort(usize),
}

/// The fleet's shared secret.
#[derive(Clone, PartialEq, Eq)]
pub struct FleetKey(Vec<u8>);

impl std::fmt::Debug for FleetKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "FleetKey({} bytes)", self.0.len())
    }
}

impl FleetKey {
    /// Parses a key file: hexadecimal digits (at least 16 bytes' worth); whitespace is
    /// ignored and `#` starts a comment to the end of the line.
    pub fn parse(text: &str) -> Result<FleetKey, KeyError> {
        let digits: String = text
            .lines()
            .map(|l| l.split('#').next().unwrap_or(""))
            .flat_map(|l| l.chars().filter(|c| !c.is_whitespace()))
            .collect();
        let bytes = hex::decode(&digits).map_err(|e| KeyError::NotHex(e.to_string()))?;
        if bytes.len() < 16 {
            return Err(KeyError::TooShort(bytes.len()));
        }
        Ok(FleetKey(bytes))
    }
}

/// SHA-256 of the committed test key's bytes (`configs/keys/test.key`): the key is
/// recognised by what it is, wherever it was copied to.
const TEST_KEY_SHA256: &str = "d55c3bd025335799509eaa77b96d9752bbd303e0dc6348938fec505a2f99f79d";

impl FleetKey {
    /// Whether this is the committed test key, which everyone can read.
    pub fn is_test_key(&self) -> bool {
        hex::encode(Sha256::digest(&self.0)) == TEST_KEY_SHA256
    }
}

/// Why a real modem's gateway refuses to start: on the water anyone in range can send
/// frames, so a frame must carry a tag under a key nobody else has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ModemKeyError {
    #[error("a real modem needs a fleet key (link.key_file or --key): without one any modem in range can inject states")]
    Missing,
    #[error("this is the committed test key, which is public: make a fleet key with `head -c 32 /dev/urandom | xxd -p -c 64 > fleet.key`")]
    TestKey,
    #[error("the key file is readable by group or others (mode {0:03o}): chmod 600 it")]
    Readable(u32),
}

/// The key policy of a real modem (`--link serial`; an emulated modem or channel-sim
/// carries no one else's frames): a key, not the test key, in a file whose permission
/// bits `mode` give group and others nothing.
pub fn check_modem_key(key: Option<(&FleetKey, u32)>) -> Result<(), ModemKeyError> {
    let (key, mode) = key.ok_or(ModemKeyError::Missing)?;
    if key.is_test_key() {
        return Err(ModemKeyError::TestKey);
    }
    if mode & 0o077 != 0 {
        return Err(ModemKeyError::Readable(mode & 0o777));
    }
    Ok(())
}

/// The key that tags every frame of one run of one mission.
#[derive(Clone)]
pub struct LinkKey([u8; 32]);

impl std::fmt::Debug for LinkKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("LinkKey(..)")
    }
}

impl LinkKey {
    /// HMAC-SHA256(fleet key, "shoal link key v1" || SHA-256(mission text) || epoch).
    /// `epoch` is the run's epoch (Unix seconds of mission time 0; 0 for `shoal sim`).
    pub fn derive(fleet: &FleetKey, mission_text: &str, epoch: u64) -> LinkKey {
        let mut mac = HmacSha256::new_from_slice(&fleet.0).expect("HMAC takes any key length");
        mac.update(b"shoal link key v1");
        mac.update(&Sha256::digest(mission_text.as_bytes()));
        mac.update(&epoch.to_be_bytes());
        LinkKey(mac.finalize().into_bytes().into())
    }

    /// The truncated HMAC-SHA256 tag of `body`.
    pub fn tag(&self, body: &[u8]) -> [u8; TAG_LEN] {
        let mut mac = HmacSha256::new_from_slice(&self.0).expect("HMAC takes any key length");
        mac.update(body);
        let full = mac.finalize().into_bytes();
        let mut t = [0u8; TAG_LEN];
        t.copy_from_slice(&full[..TAG_LEN]);
        t
    }

    /// Constant-time check of a truncated tag.
    pub fn verify(&self, body: &[u8], tag: &[u8]) -> bool {
        let mut mac = HmacSha256::new_from_slice(&self.0).expect("HMAC takes any key length");
        mac.update(body);
        mac.verify_truncated_left(tag).is_ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_real_modem_takes_only_a_private_key_that_is_not_the_test_key() {
        let test = FleetKey::parse(include_str!("../../configs/keys/test.key")).unwrap();
        // The same bytes, written differently, are still the test key.
        let copied = FleetKey::parse(&format!("# my key\n{}\n", hex::encode(&test.0))).unwrap();
        let own = FleetKey::parse(&"3c".repeat(32)).unwrap();
        type Case<'a> = (Option<(&'a FleetKey, u32)>, Result<(), ModemKeyError>);
        let cases: [Case; 8] = [
            (None, Err(ModemKeyError::Missing)),
            (Some((&test, 0o600)), Err(ModemKeyError::TestKey)),
            (Some((&copied, 0o400)), Err(ModemKeyError::TestKey)),
            (Some((&own, 0o644)), Err(ModemKeyError::Readable(0o644))),
            (Some((&own, 0o640)), Err(ModemKeyError::Readable(0o640))),
            (Some((&own, 0o604)), Err(ModemKeyError::Readable(0o604))),
            (Some((&own, 0o100600)), Ok(())),
            (Some((&own, 0o400)), Ok(())),
        ];
        for (key, want) in cases {
            assert_eq!(check_modem_key(key), want, "{key:?}");
        }
        assert!(ModemKeyError::Readable(0o644)
            .to_string()
            .contains("mode 644"));
    }
}
