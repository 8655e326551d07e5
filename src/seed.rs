//! Seed mixing: every random stream of the engine (terrain, starts, aircraft, planners,
//! dataset splits) is keyed by mixing a base seed with what identifies the stream, so a
//! stream never depends on how many others exist or on the thread that draws it.

/// Mixes seeds (splitmix64 finaliser).
pub fn mix(a: u64, b: u64) -> u64 {
    let mut z = a ^ b.wrapping_mul(0x9E37_79B9_7F4A_7C15).rotate_left(17);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A stable 64-bit key of a name (FNV-1a), for streams keyed by what identifies them (a
/// group's name, a condition's name) rather than by their position in a list. Unlike
/// `std`'s hasher its value is fixed across Rust releases and platforms.
pub fn key(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_is_fnv1a() {
        // Published FNV-1a 64 test vectors: the keys must never change, or every stored
        // result would.
        assert_eq!(key(""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(key("a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(key("foobar"), 0x8594_4171_f739_67e8);
    }
}
