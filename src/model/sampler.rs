//! Initial samples, and the final ones as a [`Motion`] (spec section 5).

use crate::arch::POSE_STD;
use crate::error::{Error, Result};
use crate::geometry::Motion;

/// Sampling settings; the defaults are the paper's.
#[derive(Clone, Debug, PartialEq)]
pub struct SamplerConfig {
    /// m, the number of samples per pair.
    pub samples: usize,
    /// num_t, points of the time grid linspace(0, 1, num_t): num_t - 1 midpoint steps.
    pub num_t: usize,
    /// Initial samples: drawn from a seed, or given (the same for every pair).
    pub init: InitialSamples,
}

impl Default for SamplerConfig {
    fn default() -> Self {
        SamplerConfig {
            samples: 10,
            num_t: 5,
            init: InitialSamples::Seed(0),
        }
    }
}

/// Where x0 comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum InitialSamples {
    /// Drawn by [`X0Generator`] from this seed, a fresh set for every pair.
    Seed(u64),
    /// Supplied by the caller (m rows), reused for every pair.
    Given(Vec<[f32; 6]>),
}

impl SamplerConfig {
    pub fn validate(&self) -> Result<()> {
        if self.samples == 0 || self.samples > 4096 {
            return Err(Error::Invalid(format!(
                "samples = {}: must be between 1 and 4096",
                self.samples
            )));
        }
        if self.num_t < 2 || self.num_t > 1000 {
            return Err(Error::Invalid(format!(
                "steps (num_t) = {}: must be between 2 and 1000",
                self.num_t
            )));
        }
        if let InitialSamples::Given(x0) = &self.init {
            if x0.len() != self.samples {
                return Err(Error::Invalid(format!(
                    "{} initial samples given for {} samples",
                    x0.len(),
                    self.samples
                )));
            }
        }
        Ok(())
    }
}

/// splitmix64's increment of its state per draw.
const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// x0 per the paper: translation ~ N(0, I3), rotation = rotation vector of a uniformly random
/// rotation (angle in [0, pi]). The generator is splitmix64; normals come from Box-Muller on
/// 53-bit uniforms; the rotation from a normalised Gaussian quaternion with w >= 0. Values are
/// computed in f64 and rounded to f32, so platforms whose libm differs by an ulp still agree.
#[derive(Clone)]
pub struct X0Generator {
    state: u64,
    spare: Option<f64>,
}

impl X0Generator {
    pub fn new(seed: u64) -> Self {
        X0Generator {
            state: seed,
            spare: None,
        }
    }

    /// The generator of `seed` as it is after `draws` x0 samples, without drawing them: the
    /// state advances by a constant per u64, and a sample takes 7 normals, two per pair of
    /// u64s (an odd count leaves the pair's second normal spare). So a run that starts at pair
    /// k of a sequence (`--frames START:END`, a chunk) draws what the whole run draws there.
    pub fn after(seed: u64, draws: u64) -> Self {
        let normals = 7 * draws;
        let mut g = X0Generator {
            state: seed.wrapping_add(GAMMA.wrapping_mul(normals / 2 * 2)),
            spare: None,
        };
        if normals % 2 == 1 {
            g.normal(); // the last pair drawn: its first normal used, its second spare
        }
        g
    }

    fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GAMMA);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let u1 = ((self.next_u64() >> 11) + 1) as f64 / (1u64 << 53) as f64; // (0, 1]
        let u2 = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let r = (-2.0 * u1.ln()).sqrt();
        let a = std::f64::consts::TAU * u2;
        self.spare = Some(r * a.sin());
        r * a.cos()
    }

    /// One x0 = (t, r).
    pub fn sample(&mut self) -> [f32; 6] {
        let t = [self.normal(), self.normal(), self.normal()];
        let mut q = [self.normal(), self.normal(), self.normal(), self.normal()]; // w, x, y, z
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        let sign = if q[0] < 0.0 { -1.0 } else { 1.0 };
        q.iter_mut().for_each(|v| *v *= sign / n);
        let s = (q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        let k = if s > 0.0 {
            2.0 * s.atan2(q[0]) / s
        } else {
            0.0
        };
        [t[0], t[1], t[2], q[1] * k, q[2] * k, q[3] * k].map(|v| v as f32)
    }

    pub fn samples(&mut self, m: usize) -> Vec<[f32; 6]> {
        (0..m).map(|_| self.sample()).collect()
    }
}

/// The motion of the network's normalised samples (before pose_std). pose_std is applied in
/// f32, so each sample stays an f32 value: samples.csv then holds it exactly in f32's shortest
/// digits.
pub fn motion_from_normalised(raw: &[[f32; 6]]) -> Motion {
    Motion::from_samples(
        raw.iter()
            .map(|s| std::array::from_fn(|k| (s[k] * POSE_STD[k] as f32) as f64))
            .collect(),
    )
}

/// Parses an x0 file: one sample per line, 6 numbers separated by spaces, tabs or commas;
/// `#` starts a comment.
pub fn parse_x0(text: &str, origin: &str) -> Result<Vec<[f32; 6]>> {
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let vals: Vec<&str> = line
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|s| !s.is_empty())
            .collect();
        let nums: Option<Vec<f32>> = vals
            .iter()
            .map(|v| v.parse::<f32>().ok().filter(|x| x.is_finite()))
            .collect();
        match nums {
            Some(n) if n.len() == 6 => rows.push([n[0], n[1], n[2], n[3], n[4], n[5]]),
            _ => {
                return Err(Error::Invalid(format!(
                    "{origin}:{}: expected 6 finite numbers (tx ty tz rx ry rz), got '{line}'",
                    i + 1
                )))
            }
        }
    }
    if rows.is_empty() {
        return Err(Error::Invalid(format!("{origin}: no initial samples")));
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Skipping ahead lands where drawing does, after an even or an odd count of normals.
    #[test]
    fn after_skips_to_where_drawing_gets() {
        for draws in 0..12u64 {
            let mut drawn = X0Generator::new(42);
            drawn.samples(draws as usize);
            let mut skipped = X0Generator::after(42, draws);
            assert_eq!(
                skipped.samples(5),
                drawn.samples(5),
                "after {draws} samples"
            );
        }
    }

    #[test]
    fn x0_distribution_is_plausible() {
        let s = X0Generator::new(1).samples(20000);
        let mean_t: f64 = s.iter().map(|x| x[0] as f64).sum::<f64>() / s.len() as f64;
        let var_t: f64 = s.iter().map(|x| (x[0] as f64).powi(2)).sum::<f64>() / s.len() as f64;
        assert!(
            mean_t.abs() < 0.03 && (var_t - 1.0).abs() < 0.05,
            "{mean_t} {var_t}"
        );
        // Uniform rotations: angle density (1 - cos a) / pi, mean angle pi/2 + 2/pi.
        let angles: Vec<f64> = s
            .iter()
            .map(|x| ((x[3] as f64).powi(2) + (x[4] as f64).powi(2) + (x[5] as f64).powi(2)).sqrt())
            .collect();
        assert!(angles.iter().all(|a| *a <= std::f64::consts::PI + 1e-6));
        let mean_a = angles.iter().sum::<f64>() / angles.len() as f64;
        assert!(
            (mean_a - (std::f64::consts::FRAC_PI_2 + 2.0 / std::f64::consts::PI)).abs() < 0.02,
            "{mean_a}"
        );
        assert_eq!(X0Generator::new(1).samples(3), s[..3].to_vec());
    }

    #[test]
    fn x0_files_parse_or_name_the_line() {
        assert_eq!(
            parse_x0("# x0\n1 2 3 4 5 6\n0,0,0,0,0,0.5\n", "f")
                .unwrap()
                .len(),
            2
        );
        let e = parse_x0("1 2 3 4 5 6\n1 2 3\n", "x0.txt")
            .unwrap_err()
            .to_string();
        assert!(e.contains("x0.txt:2"), "{e}");
        assert!(parse_x0("1 2 3 4 5 nan\n", "f").is_err());
    }
}
