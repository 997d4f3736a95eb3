//! The output files of a run: [`Results`] (trajectory, motions, samples, covariances, pose
//! graph, trajectory covariance, metrics, plot, all computed from the motions, without a GPU),
//! `skipped.csv`, the removal of files an earlier run left, and the parsers that read
//! samples.csv, motions.csv and covariances.csv back.

use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};

use super::Skipped;
use crate::calibration;
use crate::error::{Error, Result};
use crate::eval::{self, Align, Metrics};
use crate::geometry::matrix::{self, Mat6};
use crate::geometry::Motion;
use crate::geometry::AXES;
use crate::geometry::{Frame, Pose, Trajectory};
use crate::io::bag_write::{self, OdometryFrame};
use crate::io::g2o::{self, Edge};
use crate::io::sequence::{BagMessage, Sequence};
use crate::io::trajectory::{fmt_f32, fmt_f64, kitti_string, numbers, tum_string};
use crate::io::write_atomic;
use crate::plot::{self, PlotInput};
use crate::uncertainty::{self, EIGENVALUE_FLOOR};

/// A CSV field, quoted when it holds a comma, quote or line break.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// motions.csv's columns before the frame indices (the whole header of earlier runs).
const MOTIONS_HEADER: &str =
    "pair,t0,t1,tx,ty,tz,rx,ry,rz,std_tx,std_ty,std_tz,std_rx,std_ry,std_rz";
/// The last columns of motions.csv and samples.csv: the pair's frames, by index in frames.csv.
const FRAME_COLUMNS: &str = "frame0,frame1";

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

/// A frame of the trajectory: a row of frames.csv.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameRecord {
    /// Index in the whole sequence (as in skipped.csv and `--frames`).
    pub index: usize,
    /// The image file, or the bag; empty where unknown (results recomputed from samples.csv).
    pub path: PathBuf,
    /// In a bag: the message of the image.
    pub message: Option<BagMessage>,
}

impl FrameRecord {
    /// One per frame of `seq`, indexed in the whole sequence.
    pub fn of_sequence(seq: &Sequence) -> Vec<Self> {
        (seq.frames.iter().enumerate())
            .map(|(i, frame)| FrameRecord {
                index: seq.first + i,
                path: frame.path.clone(),
                message: frame.message.clone(),
            })
            .collect()
    }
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
                        motions.iter().map(calibration::camera_estimate).collect();
                    let truths: Vec<Pose> = gt
                        .windows(2)
                        .map(|g| g[0].inverse().compose(&g[1]))
                        .collect();
                    m.uncertainty = Some(calibration::evaluate(&estimates, &truths)?);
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

    /// `frame0,frame1` of pair `i`: its frames' indices (frames.csv).
    fn pair_frames(&self, i: usize) -> String {
        format!("{},{}", self.frames[i].index, self.frames[i + 1].index)
    }

    /// `motions.csv`: per pair, the mean and std of the samples (NED, before scale alignment)
    /// and the indices of its frames.
    pub fn motions_csv(&self) -> String {
        let mut s = format!("{MOTIONS_HEADER},{FRAME_COLUMNS}\n");
        for (i, m) in self.motions.iter().enumerate() {
            let vals: Vec<String> = [self.timestamps[i], self.timestamps[i + 1]]
                .iter()
                .chain(&m.mean)
                .chain(&m.std)
                .map(|v| fmt_f64(*v))
                .collect();
            s.push_str(&format!("{i},{},{}\n", vals.join(","), self.pair_frames(i)));
        }
        s
    }

    /// `samples.csv`: every sample of every pair (NED, pose_std applied, before scale alignment),
    /// as f32, the samples' precision ([`crate::model::sampler::motion_from_normalised`]), with the indices of the
    /// pair's frames.
    pub fn samples_csv(&self) -> String {
        let mut s = format!("pair,sample,tx,ty,tz,rx,ry,rz,{FRAME_COLUMNS}\n");
        for (i, m) in self.motions.iter().enumerate() {
            let frames = self.pair_frames(i);
            for (j, x) in m.samples.iter().enumerate() {
                let vals: Vec<String> = x.iter().map(|v| fmt_f32(*v as f32)).collect();
                s.push_str(&format!("{i},{j},{},{frames}\n", vals.join(",")));
            }
        }
        s
    }

    /// `frames.csv`: per frame of the trajectory (row i is pose i of trajectory.tum), its index
    /// in the sequence, timestamp, and image: the file, or the bag with topic and message index.
    pub fn frames_csv(&self) -> String {
        let mut s = String::from("frame,timestamp,file,topic,message\n");
        for (f, t) in self.frames.iter().zip(&self.timestamps) {
            let (topic, message) = match &f.message {
                Some(m) => (csv_field(&m.topic), m.index.to_string()),
                None => (String::new(), String::new()),
            };
            s.push_str(&format!(
                "{},{},{},{topic},{message}\n",
                f.index,
                fmt_f64(*t),
                csv_field(&f.path.display().to_string())
            ));
        }
        s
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
                let twist = i.checked_sub(1).map(|p| {
                    let dt = self.timestamps[i] - self.timestamps[p];
                    // Frames without a positive time between them: the motion per frame.
                    let dt = if dt > 0.0 { dt } else { 1.0 };
                    let m = &used[p];
                    let v = m.mean_in(Frame::Camera).map(|x| x / dt);
                    let c = m
                        .covariance(Frame::Camera)
                        .map(|row| row.map(|x| x / (dt * dt)));
                    (v, c)
                });
                OdometryFrame {
                    stamp: match &self.frames[i].message {
                        Some(m) => m.stamp,
                        None => bag_write::stamp_of(self.timestamps[i]),
                    },
                    pose: self.poses[i],
                    // Exactly symmetric: the upper triangle (trajectory_cov.csv's) mirrored.
                    pose_covariance: std::array::from_fn(|r| {
                        std::array::from_fn(|c| covariances[i][r.min(c)][r.max(c)])
                    }),
                    twist,
                }
            })
            .collect()
    }

    /// The `--odometry-out` bag: [`Results::odometry_frames`] as MCAP.
    pub fn odometry_mcap(&self) -> Result<Vec<u8>> {
        bag_write::odometry_mcap(&self.odometry_frames())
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

    /// `covariances.csv`: per pair, the 6x6 covariance of its samples (pose_std applied, ddof
    /// 0, before scale alignment: the diagonal is the square of motions.csv's std) in the
    /// camera frame, row-major over (tx, ty, tz, rx, ry, rz) as a ROS twist covariance.
    pub fn covariances_csv(&self) -> String {
        let all = (0..6).flat_map(|i| (0..6).map(move |j| (i, j)));
        let mut s = format!("pair,t0,t1,{}\n", uncertainty::column_names(all).join(","));
        for (i, m) in self.motions.iter().enumerate() {
            let c = m.covariance(Frame::Camera);
            s.push_str(&csv_row(
                &i.to_string(),
                &[self.timestamps[i], self.timestamps[i + 1]],
                c.iter().flatten(),
            ));
        }
        s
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

    /// `trajectory_cov.csv`: per frame (by its index in frames.csv), the 21 entries on and
    /// above the diagonal of [`Results::trajectory_covariances`], row by row.
    pub fn trajectory_cov_csv(&self) -> String {
        let upper = (0..6).flat_map(|i| (i..6).map(move |j| (i, j)));
        let mut s = format!("frame,t,{}\n", uncertainty::column_names(upper).join(","));
        for (i, c) in self.trajectory_covariances().iter().enumerate() {
            s.push_str(&csv_row(
                &self.frames[i].index.to_string(),
                &[self.timestamps[i]],
                matrix::upper_triangle(c).iter(),
            ));
        }
        s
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
        let gt: Option<Vec<DVec3>> = self
            .ground_truth
            .as_ref()
            .map(|g| g.iter().map(|p| p.t).collect());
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
                "posefm: {} ({} frames{}), top view",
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

/// Parses `samples.csv` back into motions (one per pair), e.g. to recompute the outputs: the
/// samples are read as the f32 values they were written from, so the motions are the run's;
/// the frame columns are optional (earlier runs wrote none).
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
        if f.len() != 8 && f.len() != 10 {
            return Err(bad());
        }
        let pair: usize = f[0].parse().map_err(|_| bad())?;
        let v: Vec<f64> = f[2..]
            .iter()
            .map(|s| s.parse::<f32>().map(f64::from))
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

/// A CSV row: `lead`, then `stamps` and `values` as round-trip numbers.
fn csv_row<'a>(lead: &str, stamps: &'a [f64], values: impl Iterator<Item = &'a f64>) -> String {
    let fields: Vec<String> = std::iter::once(lead.to_string())
        .chain(stamps.iter().chain(values).map(|v| fmt_f64(*v)))
        .collect();
    fields.join(",") + "\n"
}

/// One row of motions.csv or covariances.csv: the stamps of the pair's frames and its values.
#[derive(Clone, Debug, PartialEq)]
pub struct PairRow<T> {
    pub t0: f64,
    pub t1: f64,
    pub value: T,
}

/// A data row of a per-pair CSV file, with its line number.
struct NumberedRow {
    line: usize,
    t0: f64,
    t1: f64,
    values: Vec<f64>,
}

/// The rows of a run's per-pair CSV file (header `header`, `width` values after pair,t0,t1),
/// pairs numbered from 0, each starting at the frame where the one before ended.
fn parse_pair_rows(
    text: &str,
    origin: &str,
    header: &str,
    width: usize,
) -> Result<Vec<NumberedRow>> {
    let mut lines = text.lines().enumerate();
    if lines.next().map(|(_, l)| l.trim()) != Some(header) {
        return Err(Error::Invalid(format!(
            "{origin}:1: expected the header {header}"
        )));
    }
    let mut rows: Vec<NumberedRow> = Vec::new();
    for (i, line) in lines {
        let n = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() != width + 3 {
            return Err(Error::Invalid(format!(
                "{origin}:{n}: expected {} values (pair,t0,t1 and {width} more), got {}",
                width + 3,
                f.len()
            )));
        }
        if f[0].parse::<usize>().ok() != Some(rows.len()) {
            return Err(Error::Invalid(format!(
                "{origin}:{n}: pair '{}' where pair {} was expected (pairs in order from 0)",
                f[0],
                rows.len()
            )));
        }
        let v = numbers(&f[1..], origin, n)?;
        if let Some(prev) = rows.last().map(|r| r.t1) {
            if v[0] != prev {
                return Err(Error::Invalid(format!("{origin}:{n}: t0 = {} is not the t1 of the pair before ({prev}): each pair starts at the frame where the one before ended, as a run writes them", v[0])));
            }
        }
        rows.push(NumberedRow {
            line: n,
            t0: v[0],
            t1: v[1],
            values: v[2..].to_vec(),
        });
    }
    if rows.is_empty() {
        return Err(Error::Invalid(format!("{origin}: no pairs")));
    }
    Ok(rows)
}

/// Parses `motions.csv`: per pair its stamps and mean (t, r) in the NED frame (the std and
/// frame indices are checked to be numbers, not returned: covariances.csv holds the spread).
/// Files of earlier runs, without the frame columns, are read too.
pub fn parse_motions_csv(text: &str, origin: &str) -> Result<Vec<PairRow<[f64; 6]>>> {
    let with_frames = format!("{MOTIONS_HEADER},{FRAME_COLUMNS}");
    let (header, width) = match text.lines().next().map(str::trim) {
        Some(h) if h == MOTIONS_HEADER => (MOTIONS_HEADER, 12),
        _ => (with_frames.as_str(), 14),
    };
    Ok(parse_pair_rows(text, origin, header, width)?
        .into_iter()
        .map(|r| PairRow {
            t0: r.t0,
            t1: r.t1,
            value: std::array::from_fn(|k| r.values[k]),
        })
        .collect())
}

/// Parses `covariances.csv`: per pair its stamps and covariance (camera frame). A covariance
/// must have no negative variance and be symmetric to 1e-9 of its largest variance (it is
/// then made exactly symmetric).
pub fn parse_covariances_csv(text: &str, origin: &str) -> Result<Vec<PairRow<Mat6>>> {
    let all = (0..6).flat_map(|i| (0..6).map(move |j| (i, j)));
    let header = format!("pair,t0,t1,{}", uncertainty::column_names(all).join(","));
    let mut out = Vec::new();
    for row in parse_pair_rows(text, origin, &header, 36)? {
        let (n, v) = (row.line, &row.values);
        let c: Mat6 = std::array::from_fn(|i| std::array::from_fn(|j| v[6 * i + j]));
        let largest = (0..6).map(|k| c[k][k]).fold(0.0, f64::max);
        for i in 0..6 {
            if c[i][i] < 0.0 {
                return Err(Error::Invalid(format!(
                    "{origin}:{n}: c_{a}_{a} = {}: a variance cannot be negative",
                    c[i][i],
                    a = AXES[i]
                )));
            }
            for j in i + 1..6 {
                if (c[i][j] - c[j][i]).abs() > 1e-9 * largest {
                    return Err(Error::Invalid(format!(
                        "{origin}:{n}: c_{a}_{b} = {} but c_{b}_{a} = {}: a covariance is symmetric",
                        c[i][j],
                        c[j][i],
                        a = AXES[i],
                        b = AXES[j]
                    )));
                }
            }
        }
        out.push(PairRow {
            t0: row.t0,
            t1: row.t1,
            value: std::array::from_fn(|i| std::array::from_fn(|j| (c[i][j] + c[j][i]) / 2.0)),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Samples of f32 values, as the engine's are.
    fn motion(t: [f64; 3], r: [f64; 3]) -> Motion {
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
        assert!(old.starts_with(&format!("{MOTIONS_HEADER}\n")));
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
