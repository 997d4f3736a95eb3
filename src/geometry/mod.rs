//! Motions, poses and trajectories in f64 (spec section 6): cameras and lenses, rigid poses,
//! the NED and camera frames, the samples of a motion ([`Motion`]) and the 6x6 algebra of
//! their covariances ([`matrix`]).

pub mod matrix;
mod motion;

pub use motion::{Motion, AXES};

use glam::{DMat3, DQuat, DVec3};

use matrix::Mat6;

/// A lens model in OpenCV's conventions, undone on the GPU before the crop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Distortion {
    /// A pinhole camera.
    None,
    /// OpenCV's radial-tangential model (ROS `plumb_bob`, Kalibr `radtan`): k1, k2, p1, p2, k3.
    RadialTangential([f64; 5]),
    /// OpenCV's rational polynomial model (ROS `rational_polynomial`), in OpenCV's order
    /// k1, k2, p1, p2, k3, k4, k5, k6.
    RationalPolynomial([f64; 8]),
    /// OpenCV's `cv::fisheye` equidistant model (Kannala-Brandt; ROS `equidistant`, Kalibr
    /// `equidistant`): k1, k2, k3, k4.
    Equidistant([f64; 4]),
}

impl Distortion {
    /// The model's coefficients in OpenCV's order.
    pub fn coefficients(&self) -> &[f64] {
        match self {
            Distortion::None => &[],
            Distortion::RadialTangential(d) => d,
            Distortion::RationalPolynomial(d) => d,
            Distortion::Equidistant(d) => d,
        }
    }
}

/// The model's ROS name and its coefficients, as the run's notes print them:
/// `equidistant [0.1, 0.01, -0.002, 0.0005]`.
impl std::fmt::Display for Distortion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = match self {
            Distortion::None => return f.write_str("none"),
            Distortion::RadialTangential(_) => "plumb_bob",
            Distortion::RationalPolynomial(_) => "rational_polynomial",
            Distortion::Equidistant(_) => "equidistant",
        };
        write!(f, "{name} {:?}", self.coefficients())
    }
}

/// Pinhole intrinsics in pixels of the original image, with an optional lens [`Distortion`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub distortion: Distortion,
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
            distortion: Distortion::None,
        })
    }

    /// The same camera with a lens model; its coefficients must be finite.
    pub fn with_distortion(self, distortion: Distortion) -> crate::Result<Self> {
        let d = distortion.coefficients();
        if d.iter().any(|v| !v.is_finite()) {
            return Err(crate::Error::Invalid(format!(
                "distortion coefficients {d:?} must be finite"
            )));
        }
        Ok(Intrinsics { distortion, ..self })
    }

    /// Whether the lens model moves any pixel (all-zero coefficients do not).
    pub fn is_distorted(&self) -> bool {
        self.distortion.coefficients().iter().any(|v| *v != 0.0)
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
    /// (x forward, y right, z down): M P M^-1 with M = [`NED_TO_CAMERA`].
    pub fn ned_to_camera(&self) -> Pose {
        let m = NED_TO_CAMERA;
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

/// M = `[[0,1,0],[0,0,1],[1,0,0]]`: NED coordinates (x forward, y right, z down) to camera
/// coordinates (x right, y down, z forward). A rotation, so rotation vectors map by M as well.
pub const NED_TO_CAMERA: DMat3 = DMat3::from_cols(
    DVec3::new(0.0, 0.0, 1.0),
    DVec3::new(1.0, 0.0, 0.0),
    DVec3::new(0.0, 1.0, 0.0),
);

/// A motion (t, r) of the NED frame as the same motion in the camera frame: (M t, M r).
pub fn ned_to_camera_motion(m: &[f64; 6]) -> [f64; 6] {
    let t = NED_TO_CAMERA * DVec3::new(m[0], m[1], m[2]);
    let r = NED_TO_CAMERA * DVec3::new(m[3], m[4], m[5]);
    [t.x, t.y, t.z, r.x, r.y, r.z]
}

/// J S J^T with J = blockdiag(M, M), M = [`NED_TO_CAMERA`]: a covariance of NED motions as one
/// of the same motions in the camera frame (M maps translations and rotation vectors alike).
pub fn ned_to_camera_covariance(s: &Mat6) -> Mat6 {
    matrix::congruence(&matrix::block_diag(NED_TO_CAMERA, NED_TO_CAMERA), s)
}

/// The frame a motion, or its covariance, is expressed in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Frame {
    /// TartanAir's NED body frame, the network's (x forward, y right, z down).
    Ned,
    /// The camera frame of KITTI and TUM (x right, y down, z forward).
    Camera,
}

/// `[v]x`, the matrix of `v x` (cross product).
pub fn skew(v: DVec3) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, v.z, -v.y),
        DVec3::new(-v.z, 0.0, v.x),
        DVec3::new(v.y, -v.x, 0.0),
    )
}

/// The right Jacobian of SO(3): exp(r + d) = exp(r) exp(J_r(r) d) to first order in d.
pub fn right_jacobian(r: DVec3) -> DMat3 {
    let theta = r.length();
    let k = skew(r);
    let (a, b) = if theta < 1e-5 {
        (
            0.5 - theta * theta / 24.0,
            1.0 / 6.0 - theta * theta / 120.0,
        )
    } else {
        (
            (1.0 - theta.cos()) / (theta * theta),
            (theta - theta.sin()) / (theta * theta * theta),
        )
    };
    DMat3::IDENTITY - k * a + k * k * b
}

/// exp of a rotation vector, with the Taylor form near zero.
pub fn rodrigues(r: DVec3) -> DMat3 {
    let theta = r.length();
    let k = skew(r);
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
    fn camera_covariance_permutes_the_axes() {
        let mut s = [[0.0; 6]; 6];
        s[0][0] = 4.0; // NED x (forward) is camera z
        s[5][5] = 9.0; // NED yaw (about down) is camera ry
        s[0][5] = 1.0;
        s[5][0] = 1.0;
        let c = ned_to_camera_covariance(&s);
        assert_eq!((c[2][2], c[4][4], c[2][4], c[4][2]), (4.0, 9.0, 1.0, 1.0));
        assert_eq!(c.iter().flatten().sum::<f64>(), 15.0);
    }

    #[test]
    fn right_jacobian_is_the_derivative_of_exp() {
        for r in [
            DVec3::new(0.3, -0.2, 0.5),
            DVec3::new(1e-7, 2e-7, -1e-7),
            DVec3::new(0.0, 2.9, 0.1),
        ] {
            let jr = right_jacobian(r);
            let h = 1e-6;
            for k in 0..3 {
                let mut d = DVec3::ZERO;
                d[k] = h;
                // exp(r)^T exp(r + d) = exp(J_r d); central differences of its rotation.
                let vee = |d: DVec3| {
                    let m = rodrigues(r).transpose() * rodrigues(r + d);
                    DVec3::new(
                        m.y_axis.z - m.z_axis.y,
                        m.z_axis.x - m.x_axis.z,
                        m.x_axis.y - m.y_axis.x,
                    ) / 2.0
                };
                let w = (vee(d) - vee(-d)) / (2.0 * h);
                assert!(
                    (w - jr.col(k)).length() < 1e-9,
                    "{r} column {k}: {w} vs {}",
                    jr.col(k)
                );
            }
        }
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
