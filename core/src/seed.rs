//! Seeded random streams: one per purpose and per directed link, derived from the
//! mission seed and the vehicles' ids (not their positions in the file), so a run
//! reproduces exactly and adding a vehicle changes no other link's draws.

/// FNV-1a over the bytes: a stable, platform-independent hash for stream keys.
fn fnv1a(h: u64, bytes: &[u8]) -> u64 {
    bytes
        .iter()
        .fold(h, |h, &b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3))
}

/// SplitMix64's finaliser: spreads nearby keys over the whole seed space.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The seed of the stream for `purpose` on the directed link `src -> dst`.
pub fn link_stream(seed: u64, purpose: &str, src: &str, dst: &str) -> u64 {
    let mut h = fnv1a(0xcbf2_9ce4_8422_2325, purpose.as_bytes());
    h = fnv1a(h, &[0]);
    h = fnv1a(h, src.as_bytes());
    h = fnv1a(h, b"->");
    h = fnv1a(h, dst.as_bytes());
    mix(h ^ mix(seed))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_differ_by_seed_link_direction_and_purpose_and_are_stable() {
        let a = link_stream(1, "loss", "auv1", "auv2");
        assert_eq!(a, link_stream(1, "loss", "auv1", "auv2"));
        assert_ne!(a, link_stream(2, "loss", "auv1", "auv2"));
        assert_ne!(a, link_stream(1, "loss", "auv2", "auv1"));
        assert_ne!(a, link_stream(1, "other", "auv1", "auv2"));
        assert_ne!(
            link_stream(1, "loss", "auv1", "auv23"),
            link_stream(1, "loss", "auv12", "auv3")
        );
    }
}
