//! The random streams of a run. Everything random in a run is drawn from a stream
//! derived here from the run's seed, so the same seed and config give the same run.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Names the independent streams of a run.
#[derive(Debug, Clone, Copy)]
pub enum Stream {
    /// Uniform start-step actions and exploration noise.
    Acting = 1,
    /// Mini-batch indices.
    Sampling = 2,
    /// Reset seeds of training episodes (the task's start state and its sensor noise).
    TrainEpisodes = 3,
    /// Reset seeds of test episodes.
    TestEpisodes = 4,
}

#[derive(Debug, Clone, Copy)]
pub struct Seeds {
    pub run: u64,
}

/// SplitMix64's finaliser: spreads nearby inputs over the whole range.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Seeds {
    pub fn new(run: u64) -> Self {
        Self { run }
    }

    /// The streams of rollout worker `index`: worker 0 has the run's own, so a run with one
    /// actor draws exactly what the single-process trainer draws.
    pub fn worker(&self, index: u64) -> Seeds {
        if index == 0 { *self } else { Seeds::new(mix(self.run ^ mix(0x5EED_0000 + index))) }
    }

    pub fn rng(&self, stream: Stream) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(mix(self.run ^ mix(stream as u64)))
    }

    /// The reset seed of the `index`-th episode of a stream.
    pub fn episode(&self, stream: Stream, index: u64) -> u64 {
        mix(mix(self.run ^ mix(stream as u64)).wrapping_add(index))
    }
}
