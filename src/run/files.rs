//! The files of a run: [`Results::write`] (every file computed from the motions), with
//! `skipped.csv` and the odometry bag beside them ([`write_outputs`]), and the removal of files
//! an earlier run left that this run does not write.

use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};

use super::{Results, Skipped};
use crate::error::{Error, Result};
use crate::geometry::matrix;
use crate::geometry::{Frame, Pose};
use crate::io::bag::odometry::{self, OdometryFrame};
use crate::io::g2o::{self, Edge};
use crate::io::outputs::{self, csv_field};
use crate::io::trajectory::{kitti_string, tum_string};
use crate::io::write_atomic;
use crate::plot::{self, PlotInput};
use crate::uncertainty::{self, EIGENVALUE_FLOOR};

/// `skipped.csv`: `frame,path,reason`, one row per frame left out.
pub fn skipped_csv(skipped: &[Skipped]) -> String {
    let mut out = String::from("frame,path,reason\n");
    for s in skipped {
        out.push_str(&format!(
            "{},{},{}\n",
            s.frame,
            csv_field(&s.path.display().to_string()),
            csv_field(&s.reason)
        ));
    }
    out
}

/// Writes the outputs of a run into `out`: the files of `results`; `skipped.csv` when
/// `skipped` is given (`--skip-bad-frames`), else an earlier run's is removed; with
/// `flow_dir` (`--save-flow`) the flow files of pairs this run did not reach are removed, and
/// without it an earlier run's `flow/` is; with `odometry` (`--odometry-out`) the odometry bag
/// is written. Returns the paths written, `flow_dir` included.
pub(super) fn write_outputs(
    results: &Results,
    out: &Path,
    skipped: Option<&[Skipped]>,
    flow_dir: Option<&Path>,
    odometry: Option<&Path>,
) -> Result<Vec<PathBuf>> {
    let mut files = results.write(out)?;
    if let Some(path) = odometry {
        write_atomic(path, &results.odometry_mcap()?)?;
        files.push(path.to_path_buf());
    }
    let csv = out.join("skipped.csv");
    if let Some(skipped) = skipped {
        write_atomic(&csv, skipped_csv(skipped).as_bytes())?;
        files.push(csv);
    } else {
        remove_stale(&csv)?;
    }
    match flow_dir {
        Some(flow_dir) => {
            // Flow files of pairs this run did not reach are from an earlier run.
            for p in results.motions.len().. {
                let f = flow_dir.join(format!("{p:06}.flo"));
                if !f.exists() {
                    break;
                }
                remove_stale(&f)?;
            }
            files.push(flow_dir.to_path_buf());
        }
        None => remove_stale_flow(&out.join("flow"))?,
    }
    Ok(files)
}

/// Removes the `flow/` folder of an earlier run with --save-flow: its NNNNNN.flo files, then the
/// folder if nothing else is in it (files that are not a run's are left alone).
fn remove_stale_flow(dir: &Path) -> Result<()> {
    if !dir.is_dir() {
        return Ok(());
    }
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    for entry in entries {
        let path = entry.map_err(|e| Error::io(dir, e))?.path();
        let name = path.file_name().unwrap_or_default().to_string_lossy();
        let is_flow = name
            .strip_suffix(".flo")
            .is_some_and(|n| n.len() == 6 && n.bytes().all(|b| b.is_ascii_digit()));
        if is_flow {
            remove_stale(&path)?;
        }
    }
    // Not empty (someone else's files): keep it.
    let _ = std::fs::remove_dir(dir);
    Ok(())
}

/// Removes an output file an earlier run left that this run does not write.
fn remove_stale(path: &Path) -> Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(Error::io(path, e)),
        _ => Ok(()),
    }
}

impl Results {
    /// motions.csv ([`outputs::motions_csv`]): the raw motions.
    pub fn motions_csv(&self) -> String {
        outputs::motions_csv(&self.timestamps, &self.frames, &self.motions)
    }

    /// samples.csv ([`outputs::samples_csv`]): the raw samples.
    pub fn samples_csv(&self) -> String {
        outputs::samples_csv(&self.frames, &self.motions)
    }

    /// frames.csv ([`outputs::frames_csv`]).
    pub fn frames_csv(&self) -> String {
        outputs::frames_csv(&self.timestamps, &self.frames)
    }

    /// The odometry as ROS messages: per frame the pose of trajectory.tum with the covariance
    /// of trajectory_cov.csv, and the velocity of the pair ending there (its mean motion in the
    /// camera frame over the time between the frames; with ground truth the rescaled motion).
    /// Frames of a bag keep their header stamps exactly.
    pub fn odometry_frames(&self) -> Vec<OdometryFrame> {
        let covariances = self.trajectory_covariances();
        let used = self.used_motions();
        (0..self.poses.len())
            .map(|i| {
                let stamp = match &self.frames[i].message {
                    Some(m) => m.stamp,
                    None => odometry::stamp_of(self.timestamps[i]),
                };
                let pair = i
                    .checked_sub(1)
                    .map(|p| (&used[p], self.timestamps[i] - self.timestamps[p]));
                OdometryFrame::new(stamp, self.poses[i], &covariances[i], pair)
            })
            .collect()
    }

    /// The `--odometry-out` bag: [`Results::odometry_frames`] as MCAP.
    pub fn odometry_mcap(&self) -> Result<Vec<u8>> {
        odometry::odometry_mcap(&self.odometry_frames())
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

    /// covariances.csv ([`outputs::covariances_csv`]): of the raw motions, camera frame.
    pub fn covariances_csv(&self) -> String {
        outputs::covariances_csv(&self.timestamps, &self.motions)
    }

    /// trajectory_cov.csv ([`outputs::trajectory_cov_csv`]) of
    /// [`Results::trajectory_covariances`].
    pub fn trajectory_cov_csv(&self) -> String {
        outputs::trajectory_cov_csv(
            &self.timestamps,
            &self.frames,
            &self.trajectory_covariances(),
        )
    }

    /// `posegraph.g2o`: a vertex per pose of trajectory.tum, an edge per pair whose measurement
    /// is the pair's mean motion (the one the trajectory composes) and whose information is
    /// [`uncertainty::g2o_information`] of its covariance; the header says how.
    pub fn posegraph_g2o(&self) -> String {
        let used = self.used_motions();
        let mut raised = 0;
        let edges: Vec<Edge> = used
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let mean = m.mean_in(Frame::Camera);
                let (information, r) =
                    uncertainty::g2o_information(&mean, &m.covariance(Frame::Camera));
                raised += r as usize;
                Edge {
                    from: i,
                    to: i + 1,
                    measurement: Pose::from_motion(&mean),
                    information,
                }
            })
            .collect();
        let mut header = vec![
            format!("posefm pose graph of {}: vertex i is pose i of trajectory.tum (camera frame: x right, y down, z forward); edge i -> i+1 is the mean motion of pair i", self.name),
            "information: in g2o's error convention, (translation, x y z of the unit quaternion with w >= 0) of Z^-1 X for measurement Z: the inverse of G S G^T, S the covariance of the pair's samples (camera frame, over translation and rotation vector), G = blockdiag(R^T, J_r(r) / 2) its first-order map to that error".to_string(),
            format!("eigenvalue floor: before S is inverted, its eigenvalues in the network's units (translation / 0.13 m, rotation / 0.013 rad) are raised to at least {EIGENVALUE_FLOOR:e} (a std of 0.13 mm, 0.013 mrad): {raised} of {} edges needed it (fewer than 7 samples, identical samples, TartanVO's single sample)", edges.len()),
        ];
        if self.scaled.is_some() {
            let norms = match self.scale_source.strip_prefix("file:") {
                Some(file) => format!("the translation norm {file} gives"),
                None => "the ground-truth translation norm".into(),
            };
            header.push(format!("the motions and their samples are rescaled to {norms} of each pair, as for trajectory.tum"));
        }
        g2o::pose_graph_string(&header, &self.poses, &edges)
    }

    /// `trajectory.png`: top view of the estimate (Sim(3)-aligned to the ground truth when there
    /// is one) with 1-sigma position ellipses, and the per-pair translation std.
    pub fn plot_png(&self) -> Result<Vec<u8>> {
        let covs: Vec<DMat3> = self
            .trajectory_covariances()
            .iter()
            .map(|c| DMat3::from_cols_array_2d(&matrix::transpose(&matrix::block(c, 0, 0))))
            .collect();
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
        // One view for every run: the first camera's frame seen from above (x right, z
        // forward). The estimate starts there; a ground truth in a world frame of its own (TUM's
        // motion capture), and the estimate aligned to it, are brought into the frame of the
        // ground truth's first pose.
        let first = (self.ground_truth.as_ref())
            .and_then(|g| g.first().copied())
            .unwrap_or(Pose::IDENTITY);
        let to_first = |p: DVec3| first.r.transpose() * (p - first.t);
        let est: Vec<DVec3> = est.into_iter().map(to_first).collect();
        let covs: Vec<DMat3> = (covs.iter())
            .map(|c| first.r.transpose() * *c * first.r)
            .collect();
        let gt: Option<Vec<DVec3>> = self
            .ground_truth
            .as_ref()
            .map(|g| g.iter().map(|p| to_first(p.t)).collect());
        let pair_std: Vec<f64> = self
            .used_motions()
            .iter()
            .map(|m| (m.std[0].powi(2) + m.std[1].powi(2) + m.std[2].powi(2)).sqrt())
            .collect();
        let aligned = self
            .metrics
            .as_ref()
            .is_some_and(|m| m.alignment_skipped.is_none());
        let note = self.metrics.as_ref().map(|m| {
            let alignment = match aligned {
                true => format!("Sim(3), scale {:.4}", m.alignment.c),
                false => "unaligned: ground truth static or collinear".into(),
            };
            format!(
                "ATE rmse {:.4} m ({alignment})   RPE rmse {:.4} m, {:.4} deg",
                m.ate.rmse, m.rpe_trans.rmse, m.rpe_rot_deg.rmse
            )
        });
        let input = PlotInput {
            title: format!(
                "posefm: {} ({} frames{}), top view of the first camera's frame",
                self.name,
                self.timestamps.len(),
                match self.motions.first().map(|m| m.samples.len()) {
                    Some(1) => ", 1 sample per pair".to_string(),
                    Some(m) => format!(", {m} samples per pair"),
                    None => String::new(),
                }
            ),
            ground_truth: gt.as_deref(),
            estimate: &est,
            estimate_label: match (&self.metrics, self.scale_source.as_str(), aligned) {
                (Some(_), "gt", true) => "estimate (ground-truth scale, Sim(3)-aligned)".into(),
                (Some(_), "gt", false) => "estimate (ground-truth scale)".into(),
                (Some(_), "none", true) => "estimate (Sim(3)-aligned)".into(),
                (Some(_), "none", false) => "estimate (network scale)".into(),
                (Some(_), _, true) => "estimate (--scale file, Sim(3)-aligned)".into(),
                (Some(_), _, false) => "estimate (--scale file)".into(),
                (None, _, _) => "estimate".into(),
            },
            covariances: &covs,
            pair_std: &pair_std,
            unit: if self.ground_truth.is_some() || self.scaled.is_some() {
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
            ("frames.csv", self.frames_csv().into_bytes()),
            ("motions.csv", self.motions_csv().into_bytes()),
            ("samples.csv", self.samples_csv().into_bytes()),
            ("covariances.csv", self.covariances_csv().into_bytes()),
            ("trajectory_cov.csv", self.trajectory_cov_csv().into_bytes()),
            ("posegraph.g2o", self.posegraph_g2o().into_bytes()),
        ];
        match self.metrics_json() {
            Some(json) => files.push(("metrics.json", json.into_bytes())),
            None => remove_stale(&dir.join("metrics.json"))?,
        }
        // The ground truth of the frames done, pose by pose beside the estimate, so that
        // `posefm eval` compares exactly what the run did.
        match &self.ground_truth {
            Some(gt) => {
                files.push((
                    "groundtruth.tum",
                    tum_string(&self.timestamps, gt).into_bytes(),
                ));
                files.push(("groundtruth.kitti", kitti_string(gt).into_bytes()));
            }
            None => {
                remove_stale(&dir.join("groundtruth.tum"))?;
                remove_stale(&dir.join("groundtruth.kitti"))?;
            }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Motion;
    use crate::io::outputs::{parse_motions_csv, parse_samples_csv, FrameRecord};
    use crate::io::sequence::BagMessage;
    use crate::run::results::tests::motion;

    #[test]
    fn frames_csv_and_the_frame_columns() {
        let motions: Vec<Motion> = (0..3)
            .map(|_| motion([1.0, 0.0, 0.0], [0.0, 0.0, 0.1]))
            .collect();
        let file = |index: usize, path: &str| FrameRecord {
            index,
            path: PathBuf::from(path),
            message: None,
        };
        let in_bag = FrameRecord {
            message: Some(BagMessage {
                topic: "/cam/image_raw".into(),
                channel: 1,
                index: 4,
                stamp: (1, 500_000_000),
                header: Ok((32, 24)),
            }),
            ..file(4, "b.mcap")
        };
        // Frame 2 was skipped: pair 1 is frames 1 and 3.
        let frames = vec![
            file(0, "a.png"),
            file(1, "x,y.png"),
            file(3, "c.png"),
            in_bag,
        ];
        let r = Results::from_parts("s".into(), vec![0.0, 1.0, 3.0, 1.5], motions.clone(), None)
            .unwrap()
            .with_frames(frames)
            .unwrap();
        assert_eq!(
            r.frames_csv(),
            "frame,timestamp,file,topic,message\n0,0,a.png,,\n1,1,\"x,y.png\",,\n3,3,c.png,,\n4,1.5,b.mcap,/cam/image_raw,4\n"
        );
        let csv = r.motions_csv();
        let pairs: Vec<&str> = csv.lines().skip(1).map(|l| &l[l.len() - 4..]).collect();
        assert_eq!(pairs, [",0,1", ",1,3", ",3,4"]);
        assert!(r.samples_csv().lines().nth(3).unwrap().ends_with(",1,3"));
        assert_eq!(parse_samples_csv(&r.samples_csv(), "s").unwrap(), motions);
        // motions.csv of earlier runs, without the frame columns, reads the same.
        let old: String = r
            .motions_csv()
            .lines()
            .map(|l| l.rsplitn(3, ',').nth(2).unwrap().to_string() + "\n")
            .collect();
        assert!(old.starts_with(
            "pair,t0,t1,tx,ty,tz,rx,ry,rz,std_tx,std_ty,std_tz,std_rx,std_ry,std_rz\n"
        ));
        assert_eq!(
            parse_motions_csv(&old, "m").unwrap(),
            parse_motions_csv(&r.motions_csv(), "m").unwrap()
        );
        // The odometry keeps a bag frame's stamp; the twist is the motion over the time between.
        let odometry = r.odometry_frames();
        assert_eq!(odometry[3].stamp, (1, 500_000_000));
        assert_eq!(odometry[1].stamp, (1, 0));
        assert!(odometry[0].twist.is_none());
        let (v, c) = odometry[2].twist.unwrap();
        let (m, cov) = (
            motions[1].mean_in(Frame::Camera),
            motions[1].covariance(Frame::Camera),
        );
        assert_eq!(v, m.map(|x| x / 2.0));
        assert_eq!(c[0][0], cov[0][0] / 4.0);
        assert!(
            Results::from_parts("s".into(), vec![0.0, 1.0], motions[..1].to_vec(), None)
                .unwrap()
                .with_frames(vec![file(0, "a.png")])
                .is_err()
        );
    }
}
