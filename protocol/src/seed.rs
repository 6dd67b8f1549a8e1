//! The one seed mixer of the project (SplitMix64's finaliser) and the seeds derived with it: an
//! actor's sampler seeds from the run seed, an episode's random streams from its reset seed.

/// SplitMix64's output function: a bijective 64-bit mix whose outputs for neighbouring inputs
/// are unrelated.
pub const fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Seed of the sampler of environment `env_id` of actor `actor_id` in a run seeded `seed`
/// (the control message's seed; every actor derives its own this way).
pub const fn sampler_seed(seed: u64, actor_id: u32, env_id: u32) -> u64 {
    mix64(mix64(mix64(seed) ^ actor_id as u64) ^ env_id as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mix64_matches_splitmix64() {
        // SplitMix64 seeded with 0 yields 0xe220a8397b1dcdaf first (Vigna's reference code).
        assert_eq!(mix64(0), 0xe220_a839_7b1d_cdaf);
    }

    #[test]
    fn sampler_seeds_differ_per_actor_and_env() {
        let a = sampler_seed(0, 0, 0);
        assert_ne!(a, sampler_seed(0, 0, 1));
        assert_ne!(a, sampler_seed(0, 1, 0));
        assert_ne!(a, sampler_seed(1, 0, 0));
        assert_eq!(a, mix64(mix64(mix64(0))));
    }
}
