//! The results of a run, computed from its motions without a GPU: each pair rescaled
//! ([`PairScale`]), the trajectory composed, its covariances propagated, and with ground truth
//! the metrics (ATE, RPE and the uncertainty's consistency). Its files are in `files`.

use std::path::PathBuf;

use crate::error::{Error, Result};
use crate::eval::{self, consistency, Align, Metrics};
use crate::geometry::matrix::Mat6;
use crate::geometry::{Frame, Motion, Pose, Trajectory};
use crate::io::outputs::FrameRecord;
use crate::io::sequence::Sequence;
use crate::uncertainty;

/// The translation norm each pair is rescaled to before the trajectory is composed.
#[derive(Clone, Debug, PartialEq)]
pub enum PairScale {
    /// The ground truth's, when there is one (the paper's protocol; `--scale gt`).
    GroundTruth,
    /// None: the network's own scale (`--scale none`).
    None,
    /// One norm per pair from a `--scale` file (`source` names it).
    Norms { source: String, norms: Vec<f64> },
}

/// The outputs of a run, computed from the motions.
#[derive(Clone, Debug)]
pub struct Results {
    pub name: String,
    /// One per frame: the dataset's timestamps, else the frame index.
    pub timestamps: Vec<f64>,
    /// One per frame: its index and image (frames.csv); motions.csv and samples.csv name a
    /// pair's frames by these indices.
    pub frames: Vec<FrameRecord>,
    /// One per pair, as the engine returned them (NED, pose_std applied).
    pub motions: Vec<Motion>,
    /// The motions rescaled per [`PairScale`] (with ground truth by default, to its
    /// translation norms); None when they keep the network's scale.
    pub scaled: Option<Vec<Motion>>,
    /// Where `scaled` took its norms from: `gt`, `none` or `file:PATH` (in metrics.json).
    pub scale_source: String,
    /// Camera-frame poses composed from `scaled` (else `motions`), one per frame.
    pub poses: Vec<Pose>,
    pub ground_truth: Option<Vec<Pose>>,
    pub metrics: Option<Metrics>,
    pub metrics_error: Option<String>,
}

impl Results {
    /// From a sequence (timestamps, ground truth, frames) and its motions (one per pair).
    pub fn new(seq: &Sequence, motions: Vec<Motion>) -> Result<Self> {
        Self::from_parts(
            seq.name.clone(),
            seq.timestamps(),
            motions,
            seq.gt.as_ref().map(|g| g.poses.clone()),
        )?
        .with_frames(FrameRecord::of_sequence(seq))
    }

    /// The same results with the frames' indices and images (from [`Results::from_parts`],
    /// frame i is index i of an unknown image).
    pub fn with_frames(self, frames: Vec<FrameRecord>) -> Result<Self> {
        if frames.len() != self.timestamps.len() {
            return Err(Error::Invalid(format!(
                "{} frames for {} timestamps",
                frames.len(),
                self.timestamps.len()
            )));
        }
        Ok(Results { frames, ..self })
    }

    /// With ground truth, the motions are rescaled to its translation norms.
    pub fn from_parts(
        name: String,
        timestamps: Vec<f64>,
        motions: Vec<Motion>,
        ground_truth: Option<Vec<Pose>>,
    ) -> Result<Self> {
        Self::with_scale(
            name,
            timestamps,
            motions,
            ground_truth,
            PairScale::GroundTruth,
        )
    }

    /// [`Results::from_parts`] with the pairs' norms from `scale`.
    pub fn with_scale(
        name: String,
        timestamps: Vec<f64>,
        motions: Vec<Motion>,
        ground_truth: Option<Vec<Pose>>,
        scale: PairScale,
    ) -> Result<Self> {
        if timestamps.len() != motions.len() + 1 {
            return Err(Error::Invalid(format!(
                "{} timestamps for {} motions: expected one more timestamp than motions",
                timestamps.len(),
                motions.len()
            )));
        }
        if let Some(gt) = &ground_truth {
            if gt.len() != timestamps.len() {
                return Err(Error::Invalid(format!(
                    "{} ground-truth poses for {} frames",
                    gt.len(),
                    timestamps.len()
                )));
            }
        }
        let norms: Option<Vec<f64>> = match (&scale, &ground_truth) {
            (PairScale::GroundTruth, Some(gt)) => Some(
                gt.windows(2)
                    .map(|g| g[0].inverse().compose(&g[1]).t.length())
                    .collect(),
            ),
            (PairScale::Norms { norms, .. }, _) => {
                if norms.len() != motions.len() {
                    return Err(Error::Invalid(format!(
                        "{} scale norms for {} motions",
                        norms.len(),
                        motions.len()
                    )));
                }
                Some(norms.clone())
            }
            _ => None,
        };
        let scale_source = match (&scale, &norms) {
            (PairScale::Norms { source, .. }, _) => format!("file:{source}"),
            (_, Some(_)) => "gt".to_string(),
            (_, None) => "none".to_string(),
        };
        let scaled: Option<Vec<Motion>> = norms.map(|n| {
            n.iter()
                .zip(&motions)
                .map(|(norm, m)| m.scaled_to(*norm))
                .collect()
        });
        let compose = |motions: &[Motion]| {
            let mut trajectory = Trajectory::new();
            for m in motions {
                trajectory.push(&m.mean);
            }
            trajectory.camera()
        };
        let poses = compose(scaled.as_ref().unwrap_or(&motions));
        let (metrics, metrics_error) = match &ground_truth {
            Some(gt) => match eval::evaluate(gt, &poses, Align::Sim3) {
                Ok(mut m) => {
                    m.scale_source = Some(scale_source.clone());
                    if scaled.is_some() {
                        m.unscaled = eval::evaluate_as_given(gt, &compose(&motions), Align::Sim3)
                            .ok()
                            .map(Box::new);
                    }
                    // The raw motions and covariances.csv, as `posefm eval --run` reads them.
                    let estimates: Vec<(Pose, Mat6)> =
                        motions.iter().map(consistency::camera_estimate).collect();
                    let truths: Vec<Pose> = gt
                        .windows(2)
                        .map(|g| g[0].inverse().compose(&g[1]))
                        .collect();
                    m.uncertainty = Some(consistency::evaluate(&estimates, &truths)?);
                    (Some(m), None)
                }
                Err(e) => (None, Some(e.to_string())),
            },
            None => (None, None),
        };
        let frames = (0..timestamps.len())
            .map(|index| FrameRecord {
                index,
                path: PathBuf::new(),
                message: None,
            })
            .collect();
        Ok(Results {
            name,
            timestamps,
            frames,
            motions,
            scaled,
            scale_source,
            poses,
            ground_truth,
            metrics,
            metrics_error,
        })
    }

    /// The motions the trajectory was composed from.
    pub fn used_motions(&self) -> &[Motion] {
        self.scaled.as_deref().unwrap_or(&self.motions)
    }

    /// The covariance of every pose of the trajectory (camera frame, unaligned, first pose 0),
    /// propagated to first order from the covariances of the motions it was composed from
    /// ([`uncertainty::propagate`]): position and rotation errors in the first camera's frame.
    pub fn trajectory_covariances(&self) -> Vec<Mat6> {
        let used = self.used_motions();
        let means: Vec<[f64; 6]> = used.iter().map(|m| m.mean_in(Frame::Camera)).collect();
        let covs: Vec<Mat6> = used.iter().map(|m| m.covariance(Frame::Camera)).collect();
        uncertainty::propagate(&self.poses, &means, &covs)
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::io::outputs::{parse_covariances_csv, parse_motions_csv, parse_samples_csv};

    /// Samples of f32 values, as the engine's are.
    pub(in crate::run) fn motion(t: [f64; 3], r: [f64; 3]) -> Motion {
        let f32s = |s: [f64; 6]| s.map(|v| v as f32 as f64);
        Motion::from_samples(vec![
            f32s([t[0] * 0.9, t[1], t[2], r[0], r[1], r[2]]),
            f32s([t[0] * 1.1, t[1] + 0.01, t[2], r[0], r[1], r[2] + 0.001]),
        ])
    }

    #[test]
    fn results_scale_alignment_and_files() {
        let motions: Vec<Motion> = (0..5)
            .map(|i| motion([1.0, 0.05 * i as f64, 0.0], [0.0, 0.0, 0.1]))
            .collect();
        // Ground truth: the same path at twice the scale in the camera frame.
        let mut t = Trajectory::new();
        for m in &motions {
            let mut x = m.mean;
            x[..3].iter_mut().for_each(|v| *v *= 2.0);
            t.push(&x);
        }
        let gt = t.camera();
        let r = Results::from_parts(
            "s".into(),
            (0..6).map(|i| i as f64 * 0.1).collect(),
            motions.clone(),
            Some(gt.clone()),
        )
        .unwrap();
        let m = r.metrics.as_ref().unwrap();
        assert!(m.ate.rmse < 0.05, "{}", m.ate.rmse);
        for (g, p) in gt.windows(2).zip(r.poses.windows(2)) {
            let (a, b) = (
                g[0].inverse().compose(&g[1]).t.length(),
                p[0].inverse().compose(&p[1]).t.length(),
            );
            assert!((a - b).abs() < 0.05 * a, "{a} {b}");
        }
        let csv = r.motions_csv();
        assert!(csv.starts_with("pair,t0,t1,tx,ty,tz,rx,ry,rz,std_tx,std_ty,std_tz,std_rx,std_ry,std_rz,frame0,frame1\n0,0,0.1,1,"), "{csv}");
        let back = parse_samples_csv(&r.samples_csv(), "s").unwrap();
        assert_eq!(back, motions);
        let covs = r.trajectory_covariances();
        assert_eq!(covs.len(), 6);
        assert_eq!(covs[0], [[0.0; 6]; 6]);
        assert!(covs[5][0][0] > covs[1][0][0] && covs[5][5][5] >= covs[1][5][5]);
        assert!(r.plot_png().unwrap().starts_with(b"\x89PNG"));
        // The uncertainty of the raw motions against the ground truth is in metrics.json.
        let json: serde_json::Value = serde_json::from_str(&r.metrics_json().unwrap()).unwrap();
        assert_eq!(json["uncertainty"]["pairs"], 5);
        // covariances.csv reads back exactly, and its diagonal is motions.csv's std squared.
        let back = parse_covariances_csv(&r.covariances_csv(), "c").unwrap();
        let rows = parse_motions_csv(&r.motions_csv(), "m").unwrap();
        for ((c, m), motion) in back.iter().zip(&rows).zip(&motions) {
            assert_eq!(c.value, motion.covariance(Frame::Camera));
            assert_eq!((c.t0, c.t1, m.value), (m.t0, m.t1, motion.mean));
            let ned = motion.covariance(Frame::Ned);
            assert!((0..6).all(|k| (ned[k][k].sqrt() - motion.std[k]).abs() <= 1e-15));
        }
        assert_eq!(r.trajectory_cov_csv().lines().count(), 7);
        assert_eq!(
            r.posegraph_g2o()
                .lines()
                .filter(|l| l.starts_with("EDGE_SE3:QUAT"))
                .count(),
            5
        );
        assert!(Results::from_parts("s".into(), vec![0.0], motions, None).is_err());
    }

    #[test]
    fn scale_sources() {
        let motions: Vec<Motion> = (0..5)
            .map(|i| motion([1.0, 0.05 * i as f64, 0.1], [0.0, 0.02, 0.1]))
            .collect();
        let mut t = Trajectory::new();
        for m in &motions {
            let mut x = m.mean;
            x[..3].iter_mut().for_each(|v| *v *= 3.0);
            t.push(&x);
        }
        let gt = t.camera();
        let stamps: Vec<f64> = (0..6).map(|i| i as f64).collect();
        let run = |scale: PairScale| {
            Results::with_scale(
                "s".into(),
                stamps.clone(),
                motions.clone(),
                Some(gt.clone()),
                scale,
            )
            .unwrap()
        };
        let json = |r: &Results| -> serde_json::Value {
            serde_json::from_str(&r.metrics_json().unwrap()).unwrap()
        };
        // gt: rescaled to the ground truth; the raw figure beside it.
        let r = run(PairScale::GroundTruth);
        let j = json(&r);
        assert_eq!(j["scale_source"], "gt");
        assert!(
            j["unscaled"]["ate"]["rmse"].is_number() && j["gt_scaled"]["ate"]["rmse"].is_number()
        );
        // none: the network's scale, no rescaled motions, Sim(3) takes the factor 3.
        let r = run(PairScale::None);
        assert!(r.scaled.is_none());
        let j = json(&r);
        assert_eq!(j["scale_source"], "none");
        assert!(j.get("unscaled").is_none());
        assert!(
            (j["scale"].as_f64().unwrap() - 3.0).abs() < 0.05,
            "{}",
            j["scale"]
        );
        // A file's norms: each pair's mean translation has (about) that length.
        let norms = vec![0.5, 1.0, 1.5, 2.0, 2.5];
        let r = run(PairScale::Norms {
            source: "v.txt".into(),
            norms: norms.clone(),
        });
        assert_eq!(json(&r)["scale_source"], "file:v.txt");
        for (m, n) in r.scaled.as_ref().unwrap().iter().zip(&norms) {
            let len = (m.mean[0].powi(2) + m.mean[1].powi(2) + m.mean[2].powi(2)).sqrt();
            assert!((len - n).abs() < 0.01 * n, "{len} {n}");
        }
        assert!(r
            .posegraph_g2o()
            .contains("the translation norm v.txt gives"));
        // Without ground truth, the file still scales the trajectory.
        let r = Results::with_scale(
            "s".into(),
            stamps.clone(),
            motions.clone(),
            None,
            PairScale::Norms {
                source: "v.txt".into(),
                norms,
            },
        )
        .unwrap();
        assert!(r.scaled.is_some() && r.metrics.is_none());
        let e = Results::with_scale(
            "s".into(),
            stamps,
            motions,
            None,
            PairScale::Norms {
                source: "v.txt".into(),
                norms: vec![1.0],
            },
        );
        assert!(e.is_err());
    }
}
