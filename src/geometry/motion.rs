//! A pair's estimate as the samples of its relative motion, and their statistics.

use super::matrix::Mat6;
use super::{ned_to_camera_covariance, ned_to_camera_motion, Frame};

/// The axis names of a motion, in the order of its parameters and of the CSV columns.
pub const AXES: [&str; 6] = ["tx", "ty", "tz", "rx", "ry", "rz"];

/// One pair's estimate: samples with pose_std applied, their mean and standard deviation
/// (population, ddof = 0), in the NED frame: (tx, ty, tz, rx, ry, rz). The engine's samples
/// are f32 values (the network's precision; samples.csv prints them as f32), held as f64 like
/// the statistics computed from them.
#[derive(Clone, Debug, PartialEq)]
pub struct Motion {
    pub samples: Vec<[f64; 6]>,
    pub mean: [f64; 6],
    pub std: [f64; 6],
}

impl Motion {
    pub fn from_samples(samples: Vec<[f64; 6]>) -> Self {
        let n = samples.len().max(1) as f64;
        let mean: [f64; 6] = std::array::from_fn(|k| samples.iter().map(|s| s[k]).sum::<f64>() / n);
        let std = std::array::from_fn(|k| {
            (samples
                .iter()
                .map(|s| (s[k] - mean[k]).powi(2))
                .sum::<f64>()
                / n)
                .sqrt()
        });
        Motion { samples, mean, std }
    }

    /// The mean (t, r) in `frame`: in the camera frame (M t, M r), M = [`NED_TO_CAMERA`](super::NED_TO_CAMERA).
    pub fn mean_in(&self, frame: Frame) -> [f64; 6] {
        match frame {
            Frame::Ned => self.mean,
            Frame::Camera => ned_to_camera_motion(&self.mean),
        }
    }

    /// The covariance of the samples over (tx, ty, tz, rx, ry, rz), population (ddof 0, so its
    /// diagonal is `std` squared), in `frame`: in the camera frame J S J^T, J = blockdiag(M, M).
    /// Zero for a single sample (TartanVO): one sample has no spread.
    pub fn covariance(&self, frame: Frame) -> Mat6 {
        let n = self.samples.len().max(1) as f64;
        let d: Vec<[f64; 6]> = self
            .samples
            .iter()
            .map(|s| std::array::from_fn(|k| s[k] - self.mean[k]))
            .collect();
        let ned = std::array::from_fn(|i| {
            std::array::from_fn(|j| d.iter().map(|x| x[i] * x[j]).sum::<f64>() / n)
        });
        match frame {
            Frame::Ned => ned,
            Frame::Camera => ned_to_camera_covariance(&ned),
        }
    }

    /// The paper's evaluation protocol: every sample's translation rescaled to the ground-truth
    /// translation norm, then mean and std recomputed. Samples of zero translation stay zero.
    pub fn scaled_to(&self, gt_norm: f64) -> Motion {
        let samples = self
            .samples
            .iter()
            .map(|s| {
                let n = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
                let k = if n > 0.0 { gt_norm / n } else { 0.0 };
                [s[0] * k, s[1] * k, s[2] * k, s[3], s[4], s[5]]
            })
            .collect();
        Motion::from_samples(samples)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn covariance_diagonal_is_the_std_squared() {
        let m = Motion::from_samples(vec![
            [1.0, 0.0, 4.0, 0.1, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.3, 0.0, 0.2],
            [2.0, 1.0, 1.0, 0.2, 0.1, 0.0],
        ]);
        let c = m.covariance(Frame::Ned);
        assert!((0..6).all(|k| (c[k][k].sqrt() - m.std[k]).abs() <= 1e-15));
        // tx and tz: deviations (0, -1, 1) and (7/3, -5/3, -2/3), (0 + 5/3 - 2/3) / 3.
        assert!((c[0][2] - 1.0 / 3.0).abs() < 1e-15);
        // Camera frame: NED x (forward) is camera z, NED z (down) is camera y.
        let cam = m.covariance(Frame::Camera);
        assert_eq!(
            (cam[2][2], cam[1][1], cam[2][1]),
            (c[0][0], c[2][2], c[0][2])
        );
        assert_eq!(
            m.mean_in(Frame::Camera)[..3],
            [m.mean[1], m.mean[2], m.mean[0]]
        );
        let single = Motion::from_samples(vec![[1.0, 2.0, 3.0, 0.1, 0.2, 0.3]]);
        assert_eq!(single.covariance(Frame::Camera), [[0.0; 6]; 6]);
    }

    #[test]
    fn scale_alignment_sets_every_sample_norm() {
        let m = Motion::from_samples(vec![
            [3.0, 0.0, 4.0, 0.1, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.3, 0.0, 0.0],
        ]);
        let s = m.scaled_to(2.0);
        assert!((s.samples[0][0] - 1.2).abs() < 1e-15 && (s.samples[0][2] - 1.6).abs() < 1e-15);
        assert_eq!(s.samples[1][..3], [0.0, 2.0, 0.0]);
        assert!((s.mean[3] - 0.2).abs() < 1e-15 && (s.std[3] - 0.1).abs() < 1e-15);
    }
}
