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
