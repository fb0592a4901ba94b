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
