//! Deterministic synthetic weights, so that tests and benchmarks need no downloaded checkpoint.
//!
//! The algorithm is specified in weights-format/SPEC.md and implemented a second time, independently,
//! in weights-format/synth.py; the goldens are computed by the PyTorch reference from the Python
//! copy, so a divergence here fails the golden tests.

use crate::arch::{self, ModelKind};
use crate::weights::{Tensor, Weights};

/// splitmix64, one stream per tensor.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [-1, 1), exact in f32 (24 random bits).
    fn uniform(&mut self) -> f32 {
        ((self.next() >> 40) as f64 / 16_777_216.0 * 2.0 - 1.0) as f32
    }
}

pub(crate) fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ *b as u64).wrapping_mul(0x100_0000_01b3)
    })
}

/// Fan-in-scaled uniform values for one tensor: weights sqrt(gain / fan_in), biases 0.1.
pub fn synth_tensor(seed: u64, name: &str, shape: &[usize]) -> Vec<f32> {
    let mut rng = SplitMix64(seed ^ fnv1a64(name.as_bytes()));
    let n: usize = shape.iter().product();
    let scale = if shape.len() == 1 {
        0.1f32
    } else {
        let fan_in = match shape.len() {
            4 if name.contains(".deconv") || name.contains(".upfeat") => shape[0] * 4,
            4 => shape[1] * shape[2] * shape[3],
            _ => shape[1],
        };
        let gain = if name.ends_with(".0.weight") {
            6.0
        } else {
            3.0
        };
        (gain / fan_in as f64).sqrt() as f32
    };
    (0..n).map(|_| rng.uniform() * scale).collect()
}

/// All tensors of `variant` for `seed`.
pub fn synth_weights(variant: ModelKind, seed: u64) -> Weights {
    let tensors = arch::tensors(variant)
        .into_iter()
        .map(|(name, shape)| {
            let data = synth_tensor(seed, &name, &shape);
            (name, Tensor { shape, data })
        })
        .collect();
    Weights::from_tensors(variant, tensors, format!("synthetic seed {seed}"))
}
