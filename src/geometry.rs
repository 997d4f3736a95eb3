//! Motions, poses and trajectories in f64 (spec section 6).

use glam::{DMat3, DQuat, DVec3};

/// Pinhole intrinsics in pixels of the original image, with optional radial-tangential
/// distortion (k1, k2, p1, p2, k3; OpenCV's model), undone on the GPU before the crop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub distortion: [f64; 5],
}

impl Intrinsics {
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64) -> crate::Result<Self> {
        if !(fx > 0.0
            && fy > 0.0
            && fx.is_finite()
            && fy.is_finite()
            && cx.is_finite()
            && cy.is_finite())
        {
            return Err(crate::Error::Invalid(format!("intrinsics fx={fx} fy={fy} cx={cx} cy={cy}: focal lengths must be positive and all values finite")));
        }
        Ok(Intrinsics {
            fx,
            fy,
            cx,
            cy,
            distortion: [0.0; 5],
        })
    }

    /// The same camera with distortion coefficients k1, k2, p1, p2, k3.
    pub fn with_distortion(self, d: [f64; 5]) -> crate::Result<Self> {
        if d.iter().any(|v| !v.is_finite()) {
            return Err(crate::Error::Invalid(format!(
                "distortion coefficients {d:?} must be finite"
            )));
        }
        Ok(Intrinsics {
            distortion: d,
            ..self
        })
    }

    pub fn is_distorted(&self) -> bool {
        self.distortion.iter().any(|v| *v != 0.0)
    }
}

/// A rigid transform x -> R x + t.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub r: DMat3,
    pub t: DVec3,
}

impl Pose {
    pub const IDENTITY: Pose = Pose {
        r: DMat3::IDENTITY,
        t: DVec3::ZERO,
    };

    /// The published motion parameterisation: R = exp(r) (Rodrigues), translation t as is.
    pub fn from_motion(m: &[f64; 6]) -> Pose {
        Pose {
            r: rodrigues(DVec3::new(m[3], m[4], m[5])),
            t: DVec3::new(m[0], m[1], m[2]),
        }
    }

    /// self * other.
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            r: self.r * other.r,
            t: self.r * other.t + self.t,
        }
    }

    pub fn inverse(&self) -> Pose {
        let rt = self.r.transpose();
        Pose {
            r: rt,
            t: -(rt * self.t),
        }
    }

    /// Unit quaternion of the rotation (x, y, z, w), w >= 0.
    pub fn quaternion(&self) -> DQuat {
        let q = DQuat::from_mat3(&self.r).normalize();
        if q.w < 0.0 {
            -q
        } else {
            q
        }
    }

    /// The same motion seen in the camera frame (x right, y down, z forward) instead of NED
    /// (x forward, y right, z down): M P M^-1 with M = `[[0,1,0],[0,0,1],[1,0,0]]`.
    pub fn ned_to_camera(&self) -> Pose {
        let m = DMat3::from_cols(
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::new(1.0, 0.0, 0.0),
            DVec3::new(0.0, 1.0, 0.0),
        );
        Pose {
            r: m * self.r * m.transpose(),
            t: m * self.t,
        }
    }

    /// Rotation angle in radians.
    pub fn angle(&self) -> f64 {
        ((self.r.x_axis.x + self.r.y_axis.y + self.r.z_axis.z - 1.0) / 2.0)
            .clamp(-1.0, 1.0)
            .acos()
    }
}

/// exp of a rotation vector, with the Taylor form near zero.
pub fn rodrigues(r: DVec3) -> DMat3 {
    let theta = r.length();
    let k = DMat3::from_cols(
        DVec3::new(0.0, r.z, -r.y),
        DVec3::new(-r.z, 0.0, r.x),
        DVec3::new(r.y, -r.x, 0.0),
    );
    let (a, b) = if theta < 1e-8 {
        (1.0 - theta * theta / 6.0, 0.5 - theta * theta / 24.0)
    } else {
        (theta.sin() / theta, (1.0 - theta.cos()) / (theta * theta))
    };
    DMat3::IDENTITY + k * a + k * k * b
}

/// Poses P_0 = I, P_{n+1} = P_n T_n composed from frame-to-frame motions in NED.
#[derive(Clone, Debug)]
pub struct Trajectory {
    ned: Vec<Pose>,
}

impl Default for Trajectory {
    fn default() -> Self {
        Self::new()
    }
}

impl Trajectory {
    pub fn new() -> Self {
        Trajectory {
            ned: vec![Pose::IDENTITY],
        }
    }

    /// Appends the pose reached by `motion` (NED, t and rotation vector).
    pub fn push(&mut self, motion: &[f64; 6]) {
        let last = *self
            .ned
            .last()
            .expect("a trajectory starts with the identity");
        self.ned.push(last.compose(&Pose::from_motion(motion)));
    }

    /// Poses in the NED body frame.
    pub fn ned(&self) -> &[Pose] {
        &self.ned
    }

    /// Poses in the camera frame (KITTI and TUM convention).
    pub fn camera(&self) -> Vec<Pose> {
        self.ned.iter().map(Pose::ned_to_camera).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rodrigues_matches_quaternion_rotation() {
        let r = DVec3::new(0.3, -0.2, 0.5);
        let q = DQuat::from_scaled_axis(r);
        let a = rodrigues(r);
        let b = DMat3::from_quat(q);
        assert!((a - b).to_cols_array().iter().all(|v| v.abs() < 1e-14));
        assert!((rodrigues(DVec3::ZERO) - DMat3::IDENTITY)
            .to_cols_array()
            .iter()
            .all(|v| *v == 0.0));
    }

    #[test]
    fn ned_forward_motion_is_camera_z() {
        let p = Pose::from_motion(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]).ned_to_camera();
        assert_eq!(p.t, DVec3::new(0.0, 0.0, 1.0));
        // Yaw about NED z (down) is rotation about camera y (down).
        let yaw = Pose::from_motion(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.1]).ned_to_camera();
        let expect = rodrigues(DVec3::new(0.0, 0.1, 0.0));
        assert!((yaw.r - expect)
            .to_cols_array()
            .iter()
            .all(|v| v.abs() < 1e-15));
    }

    #[test]
    fn trajectory_composes_and_inverts() {
        let mut t = Trajectory::new();
        let m = [0.5, 0.1, -0.2, 0.01, 0.02, -0.03];
        t.push(&m);
        t.push(&m);
        let p = t.ned();
        let rel = p[1].inverse().compose(&p[2]);
        let want = Pose::from_motion(&m);
        assert!(
            (rel.t - want.t).length() < 1e-14
                && (rel.r - want.r)
                    .to_cols_array()
                    .iter()
                    .all(|v| v.abs() < 1e-14)
        );
    }
}
