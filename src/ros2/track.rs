//! The odometry of a live stream, a frame at a time.

use crate::geometry::matrix::Mat6;
use crate::geometry::{Frame, Motion, Pose, Trajectory};
use crate::io::bag::odometry::OdometryFrame;
use crate::uncertainty;

/// The odometry of a live stream, a frame at a time: what
/// [`Results::odometry_frames`](crate::run::Results::odometry_frames) gives for the whole
/// run, by the same compositions and propagation steps, so equal to the bit.
pub struct OdometryTrack {
    trajectory: Trajectory,
    /// The covariance of the last pose.
    sigma: Mat6,
    /// The last frame's time in seconds.
    last: Option<f64>,
}

impl Default for OdometryTrack {
    fn default() -> Self {
        OdometryTrack {
            trajectory: Trajectory::new(),
            sigma: [[0.0; 6]; 6],
            last: None,
        }
    }
}

impl OdometryTrack {
    /// The first frame, at `time` seconds (stamped `stamp`): the origin.
    pub fn first(&mut self, stamp: (i32, u32), time: f64) -> OdometryFrame {
        *self = OdometryTrack::default();
        self.last = Some(time);
        OdometryFrame::new(stamp, self.pose(), &self.sigma, None)
    }

    /// The frame at `time` that `motion` (from the last frame) ends at.
    pub fn step(&mut self, motion: &Motion, stamp: (i32, u32), time: f64) -> OdometryFrame {
        let pose = self.pose();
        self.trajectory.push(&motion.mean);
        let next = self.pose();
        self.sigma = uncertainty::propagate_step(
            &self.sigma,
            &pose,
            &next,
            &motion.mean_in(Frame::Camera),
            &motion.covariance(Frame::Camera),
        );
        let dt = time - self.last.unwrap_or(time);
        self.last = Some(time);
        OdometryFrame::new(stamp, next, &self.sigma, Some((motion, dt)))
    }

    fn pose(&self) -> Pose {
        let ned = self.trajectory.ned();
        ned[ned.len() - 1].ned_to_camera()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::bag::odometry::stamp_of;
    use crate::run::Results;

    /// The live track gives what the run gives for the same motions and times, to the bit.
    #[test]
    fn the_track_is_the_runs_odometry() {
        let motions: Vec<Motion> = (0..6)
            .map(|i| {
                let i = i as f64;
                Motion::from_samples(vec![
                    [0.1 * i, 0.02, 1.0, 0.01, -0.02 * i, 0.003],
                    [0.12 * i, 0.01, 0.9, 0.02, -0.01 * i, 0.001],
                    [0.08 * i, 0.03, 1.1, 0.0, -0.03 * i, 0.002],
                ])
            })
            .collect();
        let times: Vec<f64> = (0..7).map(|i| 1_700_000_000.0 + 0.1 * i as f64).collect();
        let run = Results::from_parts("t".into(), times.clone(), motions.clone(), None)
            .unwrap()
            .odometry_frames();
        let mut track = OdometryTrack::default();
        let mut live = vec![track.first(stamp_of(times[0]), times[0])];
        for (m, t) in motions.iter().zip(&times[1..]) {
            live.push(track.step(m, stamp_of(*t), *t));
        }
        assert_eq!(live, run);
    }
}
