//! The output files of a run: [`Results`] (trajectory, motions, samples, metrics, plot, all
//! computed from the motions, without a GPU), `skipped.csv`, the removal of files an earlier
//! run left, and [`parse_samples_csv`] to read the samples back.

use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};

use super::Skipped;
use crate::error::{Error, Result};
use crate::eval::{self, Align, Metrics};
use crate::geometry::{Pose, Trajectory};
use crate::io::dataset::Sequence;
use crate::io::trajectory::{fmt_f64, kitti_string, tum_string};
use crate::io::write_atomic;
use crate::model::sampler::Motion;
use crate::plot::{self, PlotInput};

/// `skipped.csv`: `frame,path,reason`, one row per frame left out.
pub fn skipped_csv(skipped: &[Skipped]) -> String {
    fn field(s: &str) -> String {
        if s.contains([',', '"', '\n', '\r']) {
            format!("\"{}\"", s.replace('"', "\"\""))
        } else {
            s.to_string()
        }
    }
    let mut out = String::from("frame,path,reason\n");
    for s in skipped {
        out.push_str(&format!(
            "{},{},{}\n",
            s.frame,
            field(&s.path.display().to_string()),
            field(&s.reason)
        ));
    }
    out
}

/// Writes the outputs of a run into `out`: the files of `results`; `skipped.csv` when
/// `skipped` is given (`--skip-bad-frames`), else an earlier run's is removed; and with
/// `flow_dir` (`--save-flow`) the flow files of pairs this run did not reach are removed.
/// Returns the paths written.
pub(super) fn write_outputs(
    results: &Results,
    out: &Path,
    skipped: Option<&[Skipped]>,
    flow_dir: Option<&Path>,
) -> Result<Vec<PathBuf>> {
    let mut files = results.write(out)?;
    let csv = out.join("skipped.csv");
    if let Some(skipped) = skipped {
        write_atomic(&csv, skipped_csv(skipped).as_bytes())?;
        files.push(csv);
    } else {
        remove_stale(&csv)?;
    }
    if let Some(flow_dir) = flow_dir {
        // Flow files of pairs this run did not reach are from an earlier run.
        for p in results.motions.len().. {
            let f = flow_dir.join(format!("{p:06}.flo"));
            if !f.exists() {
                break;
            }
            remove_stale(&f)?;
        }
    }
    Ok(files)
}

/// Removes an output file an earlier run left that this run does not write.
fn remove_stale(path: &Path) -> Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(Error::io(path, e)),
        _ => Ok(()),
    }
}

/// The outputs of a run, computed from the motions.
#[derive(Clone, Debug)]
pub struct Results {
    pub name: String,
    /// One per frame: the dataset's timestamps, else the frame index.
    pub timestamps: Vec<f64>,
    /// One per pair, as the engine returned them (NED, pose_std applied).
    pub motions: Vec<Motion>,
    /// With ground truth: the motions rescaled to the ground-truth translation norm.
    pub scaled: Option<Vec<Motion>>,
    /// Camera-frame poses composed from `scaled` (else `motions`), one per frame.
    pub poses: Vec<Pose>,
    pub ground_truth: Option<Vec<Pose>>,
    pub metrics: Option<Metrics>,
    pub metrics_error: Option<String>,
}

impl Results {
    /// From a sequence (timestamps, ground truth) and its motions (one per pair).
    pub fn new(seq: &Sequence, motions: Vec<Motion>) -> Result<Self> {
        Self::from_parts(
            seq.name.clone(),
            seq.timestamps(),
            motions,
            seq.gt.as_ref().map(|g| g.poses.clone()),
        )
    }

    pub fn from_parts(
        name: String,
        timestamps: Vec<f64>,
        motions: Vec<Motion>,
        ground_truth: Option<Vec<Pose>>,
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
        let scaled: Option<Vec<Motion>> = ground_truth.as_ref().map(|gt| {
            gt.windows(2)
                .zip(&motions)
                .map(|(g, m)| m.scaled_to(g[0].inverse().compose(&g[1]).t.length()))
                .collect()
        });
        let mut trajectory = Trajectory::new();
        for m in scaled.as_ref().unwrap_or(&motions) {
            trajectory.push(&m.mean);
        }
        let poses = trajectory.camera();
        let (metrics, metrics_error) = match &ground_truth {
            Some(gt) => match eval::evaluate(gt, &poses, Align::Sim3) {
                Ok(m) => (Some(m), None),
                Err(e) => (None, Some(e.to_string())),
            },
            None => (None, None),
        };
        Ok(Results {
            name,
            timestamps,
            motions,
            scaled,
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

    /// `motions.csv`: per pair, the mean and std of the samples (NED, before scale alignment).
    pub fn motions_csv(&self) -> String {
        let mut s = String::from(
            "pair,t0,t1,tx,ty,tz,rx,ry,rz,std_tx,std_ty,std_tz,std_rx,std_ry,std_rz\n",
        );
        for (i, m) in self.motions.iter().enumerate() {
            let vals: Vec<String> = [self.timestamps[i], self.timestamps[i + 1]]
                .iter()
                .chain(&m.mean)
                .chain(&m.std)
                .map(|v| fmt_f64(*v))
                .collect();
            s.push_str(&format!("{i},{}\n", vals.join(",")));
        }
        s
    }

    /// `samples.csv`: every sample of every pair (NED, pose_std applied, before scale alignment).
    pub fn samples_csv(&self) -> String {
        let mut s = String::from("pair,sample,tx,ty,tz,rx,ry,rz\n");
        for (i, m) in self.motions.iter().enumerate() {
            for (j, x) in m.samples.iter().enumerate() {
                let vals: Vec<String> = x.iter().map(|v| fmt_f64(*v)).collect();
                s.push_str(&format!("{i},{j},{}\n", vals.join(",")));
            }
        }
        s
    }

    pub fn trajectory_tum(&self) -> String {
        tum_string(&self.timestamps, &self.poses)
    }

    pub fn trajectory_kitti(&self) -> String {
        kitti_string(&self.poses)
    }

    /// `metrics.json` (the output of `posefm eval --json` for this trajectory).
    pub fn metrics_json(&self) -> Option<String> {
        self.metrics.as_ref().map(|m| m.json(true))
    }

    /// Position covariance of every pose (camera frame, unaligned), propagated to first order
    /// from the per-pair sample standard deviations of translation and rotation (taken as
    /// independent): with error state (rotation, position) in the world frame,
    /// d_theta' = d_theta + R_n d_r and d_p' = d_p - [R_n t_n]x d_theta + R_n d_t.
    pub fn position_covariances(&self) -> Vec<DMat3> {
        let m = DMat3::from_cols(
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::new(1.0, 0.0, 0.0),
            DVec3::new(0.0, 1.0, 0.0),
        );
        let (mut a, mut b, mut c) = (DMat3::ZERO, DMat3::ZERO, DMat3::ZERO); // cov(theta), cov(theta, p), cov(p)
        let mut out = vec![c];
        for (motion, pose) in self.used_motions().iter().zip(&self.poses) {
            let r = pose.r;
            let t_cam = m * DVec3::new(motion.mean[0], motion.mean[1], motion.mean[2]);
            let q_t =
                m * DMat3::from_diagonal(
                    DVec3::new(motion.std[0], motion.std[1], motion.std[2]).powf(2.0),
                ) * m.transpose();
            let q_r =
                m * DMat3::from_diagonal(
                    DVec3::new(motion.std[3], motion.std[4], motion.std[5]).powf(2.0),
                ) * m.transpose();
            let av = r * t_cam;
            let k = -DMat3::from_cols(
                DVec3::new(0.0, av.z, -av.y),
                DVec3::new(-av.z, 0.0, av.x),
                DVec3::new(av.y, -av.x, 0.0),
            );
            let b_new = a * k.transpose() + b;
            c = k * a * k.transpose()
                + k * b
                + b.transpose() * k.transpose()
                + c
                + r * q_t * r.transpose();
            b = b_new;
            a += r * q_r * r.transpose();
            out.push(c);
        }
        out
    }

    /// `trajectory.png`: top view of the estimate (Sim(3)-aligned to the ground truth when there
    /// is one) with 1-sigma position ellipses, and the per-pair translation std.
    pub fn plot_png(&self) -> Result<Vec<u8>> {
        let covs = self.position_covariances();
        let (est, covs): (Vec<DVec3>, Vec<DMat3>) = match &self.metrics {
            Some(m) => {
                let s = m.alignment;
                let rot = s.r * s.c;
                (
                    self.poses.iter().map(|p| s.apply_point(p.t)).collect(),
                    covs.iter().map(|c| rot * *c * rot.transpose()).collect(),
                )
            }
            None => (self.poses.iter().map(|p| p.t).collect(), covs),
        };
        let gt: Option<Vec<DVec3>> = self
            .ground_truth
            .as_ref()
            .map(|g| g.iter().map(|p| p.t).collect());
        let pair_std: Vec<f64> = self
            .used_motions()
            .iter()
            .map(|m| (m.std[0].powi(2) + m.std[1].powi(2) + m.std[2].powi(2)).sqrt())
            .collect();
        let note = self.metrics.as_ref().map(|m| {
            format!(
                "ATE rmse {:.4} m (Sim(3), scale {:.4})   RPE rmse {:.4} m, {:.4} deg",
                m.ate.rmse, m.alignment.c, m.rpe_trans.rmse, m.rpe_rot_deg.rmse
            )
        });
        let input = PlotInput {
            title: format!(
                "posefm: {} ({} frames), top view",
                self.name,
                self.timestamps.len()
            ),
            ground_truth: gt.as_deref(),
            estimate: &est,
            estimate_label: if self.metrics.is_some() {
                "estimate (ground-truth scale, Sim(3)-aligned)".into()
            } else {
                "estimate".into()
            },
            covariances: &covs,
            pair_std: &pair_std,
            unit: if self.ground_truth.is_some() {
                "m".into()
            } else {
                "model units".into()
            },
            note,
        };
        plot::trajectory_png(&input)
    }

    /// Writes every output file into `dir` (each atomically); returns their paths.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let mut files = vec![
            ("trajectory.tum", self.trajectory_tum().into_bytes()),
            ("trajectory.kitti", self.trajectory_kitti().into_bytes()),
            ("motions.csv", self.motions_csv().into_bytes()),
            ("samples.csv", self.samples_csv().into_bytes()),
        ];
        match self.metrics_json() {
            Some(json) => files.push(("metrics.json", json.into_bytes())),
            None => remove_stale(&dir.join("metrics.json"))?,
        }
        files.push(("trajectory.png", self.plot_png()?));
        let mut paths = Vec::new();
        for (name, bytes) in files {
            let p = dir.join(name);
            write_atomic(&p, &bytes)?;
            paths.push(p);
        }
        Ok(paths)
    }
}

/// Parses `samples.csv` back into motions (one per pair), e.g. to recompute the outputs.
pub fn parse_samples_csv(text: &str, origin: &str) -> Result<Vec<Motion>> {
    let mut pairs: Vec<Vec<[f64; 6]>> = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let bad = || {
            Error::Invalid(format!(
                "{origin}:{}: expected pair,sample,tx,ty,tz,rx,ry,rz",
                i + 1
            ))
        };
        if f.len() != 8 {
            return Err(bad());
        }
        let pair: usize = f[0].parse().map_err(|_| bad())?;
        let v: Vec<f64> = f[2..]
            .iter()
            .map(|s| s.parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| bad())?;
        if pair == pairs.len() {
            pairs.push(Vec::new());
        } else if pair + 1 != pairs.len() {
            return Err(Error::Invalid(format!(
                "{origin}:{}: pair {pair} out of order",
                i + 1
            )));
        }
        pairs[pair].push([v[0], v[1], v[2], v[3], v[4], v[5]]);
    }
    Ok(pairs.into_iter().map(Motion::from_samples).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn motion(t: [f64; 3], r: [f64; 3]) -> Motion {
        Motion::from_samples(vec![
            [t[0] * 0.9, t[1], t[2], r[0], r[1], r[2]],
            [t[0] * 1.1, t[1] + 0.01, t[2], r[0], r[1], r[2] + 0.001],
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
        assert!(csv.starts_with("pair,t0,t1,tx,ty,tz,rx,ry,rz,std_tx,std_ty,std_tz,std_rx,std_ry,std_rz\n0,0,0.1,1,"), "{csv}");
        let back = parse_samples_csv(&r.samples_csv(), "s").unwrap();
        assert_eq!(back, motions);
        let covs = r.position_covariances();
        assert_eq!(covs.len(), 6);
        assert!(covs[5].determinant() >= 0.0 && covs[5].col(0).x > covs[1].col(0).x);
        assert!(r.plot_png().unwrap().starts_with(b"\x89PNG"));
        assert!(Results::from_parts("s".into(), vec![0.0], motions, None).is_err());
    }
}
