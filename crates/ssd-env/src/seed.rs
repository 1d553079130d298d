//! Seeding: one master seed, independent named streams.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The generator used everywhere in this crate.
pub type EnvRng = ChaCha8Rng;

/// A generator for stream `stream` of `seed`: different streams of one seed are independent,
/// and each is reproducible on its own.
pub fn rng_for(seed: u64, stream: u64) -> EnvRng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}
