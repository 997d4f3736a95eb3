//! Image sequences: a folder of images, or the published layouts of KITTI odometry, TUM-RGBD,
//! TartanAir and EuRoC. Loaders list frames (paths, timestamps), the camera, and the ground
//! truth when the dataset carries it, as camera poses (x right, y down, z forward) one per
//! frame. They check that every listed image exists but decode none.

use std::cmp::Ordering;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::geometry::{Intrinsics, Pose};
use crate::io::association::associate_frames;
use crate::io::calib::{self, CalibratedSize};
use crate::io::sequence::{Frame, FrameRange, GroundTruth, Sequence};
use crate::io::trajectory::{self, data_lines, numbers, TrajFormat};
use crate::io::video::{Video, VideoFrame};

/// The dataset layouts `posefm run --dataset` reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DatasetKind {
    /// KITTI odometry: `dataset/sequences/NN/{image_2/, calib.txt, times.txt}`, ground truth
    /// `dataset/poses/NN.txt`.
    Kitti,
    /// TUM-RGBD: `rgb.txt`, `rgb/`, `groundtruth.txt`; camera fr1/fr2/fr3 from the folder name.
    Tum,
    /// TartanAir trajectory: `image_left/*_left.png`, `pose_left.txt` (NED).
    TartanAir,
    /// EuRoC MAV (ASL layout): `mav0/cam0/{data.csv, data/, sensor.yaml}`, ground truth
    /// `mav0/state_groundtruth_estimate0/data.csv`.
    Euroc,
}

impl DatasetKind {
    pub fn name(self) -> &'static str {
        match self {
            DatasetKind::Kitti => "kitti",
            DatasetKind::Tum => "tum",
            DatasetKind::TartanAir => "tartanair",
            DatasetKind::Euroc => "euroc",
        }
    }
}

/// Loads a dataset; `intrinsics` overrides the dataset's camera; `with_gt` reads the ground
/// truth when the dataset has one; `range` selects frames (the ground truth only needs to cover
/// those).
pub fn load(
    kind: DatasetKind,
    path: &Path,
    intrinsics: Option<Intrinsics>,
    with_gt: bool,
    range: FrameRange,
) -> Result<Sequence> {
    if !path.is_dir() {
        return Err(Error::Invalid(format!(
            "{}: not a folder (expected a {} sequence)",
            path.display(),
            kind.name()
        )));
    }
    match kind {
        DatasetKind::Kitti => kitti(path, intrinsics, with_gt, range),
        DatasetKind::Tum => tum(path, intrinsics, with_gt, range),
        DatasetKind::TartanAir => tartanair(path, intrinsics, with_gt, range),
        DatasetKind::Euroc => euroc(path, intrinsics, with_gt, range),
    }
}

/// Folder name, for the sequence name.
fn folder_name(path: &Path) -> String {
    let abs = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
    abs.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}

fn read_text(path: &Path) -> Result<String> {
    crate::io::read_text(path)
}

/// Orders names with their digit runs compared as numbers (`img2` before `img10`) and the rest
/// without regard to case (`b.png` before `C.png`); names with zero-padded numbers come out as
/// in a plain sort. Names equal but for case or zero padding are ordered as plain strings.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    fn runs(s: &str) -> Vec<(bool, &str)> {
        let mut out = Vec::new();
        let mut start = 0;
        let bytes = s.as_bytes();
        for i in 1..=bytes.len() {
            if i == bytes.len() || bytes[i].is_ascii_digit() != bytes[start].is_ascii_digit() {
                out.push((bytes[start].is_ascii_digit(), &s[start..i]));
                start = i;
            }
        }
        out
    }
    let (ra, rb) = (runs(a), runs(b));
    for (x, y) in ra.iter().zip(&rb) {
        let o = match (x.0, y.0) {
            (true, true) => {
                let (tx, ty) = (x.1.trim_start_matches('0'), y.1.trim_start_matches('0'));
                tx.len().cmp(&ty.len()).then_with(|| tx.cmp(ty))
            }
            _ => {
                let lower = u8::to_ascii_lowercase;
                x.1.bytes()
                    .map(|b| lower(&b))
                    .cmp(y.1.bytes().map(|b| lower(&b)))
            }
        };
        if o != Ordering::Equal {
            return o;
        }
    }
    ra.len().cmp(&rb.len()).then_with(|| a.cmp(b))
}

fn is_image(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| ["png", "jpg", "jpeg"].contains(&e.to_ascii_lowercase().as_str()))
}

/// The PNG and JPEG files of a folder (extensions png, jpg, jpeg in any case), in natural
/// order. Errors when there is none.
pub fn image_folder(dir: &Path) -> Result<Vec<Frame>> {
    image_folder_noting(dir, &mut Vec::new())
}

/// [`image_folder`], adding a note about the files it leaves out.
fn image_folder_noting(dir: &Path, notes: &mut Vec<String>) -> Result<Vec<Frame>> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let (mut paths, mut others, mut hidden) = (Vec::new(), Vec::new(), Vec::new());
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        // Hidden files, among them the AppleDouble `._NAME` files macOS leaves beside images on
        // foreign file systems (metadata, not images).
        if name.starts_with('.') {
            if path.is_file() {
                hidden.push(name);
            }
        } else if is_image(&path) && path.is_file() {
            paths.push(path);
        } else if path.is_file() {
            others.push(name);
        }
    }
    if paths.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no .png or .jpg images",
            dir.display()
        )));
    }
    if !others.is_empty() {
        notes.push(format!(
            "{}: {} file(s) that are not .png/.jpg left out: {}",
            dir.display(),
            others.len(),
            first_names(&mut others)
        ));
    }
    if !hidden.is_empty() {
        notes.push(format!(
            "{}: {} hidden file(s) left out (names starting with '.', such as macOS's AppleDouble '._' files): {}",
            dir.display(),
            hidden.len(),
            first_names(&mut hidden)
        ));
    }
    paths.sort_by(|a, b| {
        natural_cmp(
            &a.file_name().unwrap_or_default().to_string_lossy(),
            &b.file_name().unwrap_or_default().to_string_lossy(),
        )
    });
    Ok(paths
        .into_iter()
        .enumerate()
        .map(|(index, path)| Frame {
            index,
            path,
            timestamp: None,
            message: None,
            video: None,
        })
        .collect())
}

/// The first three of `names` in natural order, and how many more there are.
fn first_names(names: &mut [String]) -> String {
    names.sort_by(|a, b| natural_cmp(a, b));
    let shown = names.iter().take(3).cloned().collect::<Vec<_>>().join(", ");
    match names.len() {
        n if n > 3 => format!("{shown} and {} more", n - 3),
        _ => shown,
    }
}

/// A folder of images with a given camera; no timestamps, no ground truth.
pub fn images(dir: &Path, intrinsics: Intrinsics, range: FrameRange) -> Result<Sequence> {
    let mut notes = Vec::new();
    let frames = image_folder_noting(dir, &mut notes)?;
    let mut seq = Sequence::select(folder_name(dir), frames, range, intrinsics)?;
    seq.notes = notes;
    Ok(seq)
}

fn require_file(path: &Path, what: &str) -> Result<()> {
    if path.is_file() {
        Ok(())
    } else {
        Err(Error::Invalid(format!(
            "{}: missing ({what})",
            path.display()
        )))
    }
}

/// Parses every data line of `text` ([`data_lines`]) with `parse(line, fields)`, in line order;
/// each line must have `n` fields, else the error is `origin:line: expected(count)`.
fn parse_lines<T>(
    text: &str,
    origin: &str,
    n: usize,
    expected: impl Fn(usize) -> String,
    mut parse: impl FnMut(usize, &[&str]) -> Result<T>,
) -> Result<Vec<T>> {
    data_lines(text)
        .map(|(line, fields)| {
            if fields.len() != n {
                return Err(Error::Invalid(format!(
                    "{origin}:{line}: {}",
                    expected(fields.len())
                )));
            }
            parse(line, &fields)
        })
        .collect()
}

/// The pose of position `t` and quaternion `q` (x, y, z, w) read at `origin:line`; a zero
/// quaternion is an error.
fn quaternion_pose(t: [f64; 3], q: [f64; 4], origin: &str, line: usize) -> Result<Pose> {
    trajectory::pose_from_tum(&t, &q)
        .ok_or_else(|| Error::Invalid(format!("{origin}:{line}: the quaternion is zero")))
}

/// KITTI's times.txt: one timestamp (seconds) per line.
pub fn parse_kitti_times(text: &str, origin: &str) -> Result<Vec<f64>> {
    let expected = |n| format!("expected one timestamp, got {n} values");
    parse_lines(text, origin, 1, expected, |line, fields| {
        Ok(numbers(fields, origin, line)?[0])
    })
}

/// An image list entry: (1-based line, timestamp in seconds, file name as written).
pub type ListEntry = (usize, f64, String);

/// The frames of a timestamped image list whose files are relative to `dir`: every listed image
/// must exist, and the list must not be empty. `origin` names the list in errors.
fn listed_frames(entries: Vec<ListEntry>, dir: &Path, origin: &str) -> Result<Vec<Frame>> {
    let mut frames = Vec::new();
    for (line, t, file) in entries {
        let image = dir.join(file);
        if !image.is_file() {
            return Err(Error::Invalid(format!(
                "{origin}:{line}: image {} does not exist",
                image.display()
            )));
        }
        frames.push(Frame {
            index: frames.len(),
            path: image,
            timestamp: Some(t),
            message: None,
            video: None,
        });
    }
    if frames.is_empty() {
        return Err(Error::Invalid(format!("{origin}: no images listed")));
    }
    Ok(frames)
}

/// TUM-RGBD's rgb.txt: `timestamp rgb/NAME.png` lines.
pub fn parse_tum_list(text: &str, origin: &str) -> Result<Vec<ListEntry>> {
    let expected = |n| format!("expected 'timestamp filename', got {n} values");
    parse_lines(text, origin, 2, expected, |line, fields| {
        Ok((
            line,
            numbers(&fields[..1], origin, line)?[0],
            fields[1].to_string(),
        ))
    })
}

/// TartanAir's pose_left.txt (`tx ty tz qx qy qz qw` per image, NED), as camera-frame poses
/// P_cam = M P_ned M^-1.
pub fn parse_tartanair_poses(text: &str, origin: &str) -> Result<Vec<Pose>> {
    let expected = |n| format!("expected 7 values (tx ty tz qx qy qz qw), got {n}");
    parse_lines(text, origin, 7, expected, |line, fields| {
        let v = numbers(fields, origin, line)?;
        let p = quaternion_pose([v[0], v[1], v[2]], [v[3], v[4], v[5], v[6]], origin, line)?;
        Ok(p.ned_to_camera())
    })
}

/// EuRoC's cam0/data.csv: `timestamp [ns],filename` rows.
pub fn parse_euroc_list(text: &str, origin: &str) -> Result<Vec<ListEntry>> {
    let mut out = Vec::new();
    for (line, ts, rest) in euroc_rows(text) {
        if rest.len() != 1 {
            return Err(Error::Invalid(format!(
                "{origin}:{line}: expected 'timestamp,filename', got {} values",
                rest.len() + 1
            )));
        }
        out.push((line, euroc_seconds(ts, origin, line)?, rest[0].to_string()));
    }
    Ok(out)
}

/// EuRoC's state_groundtruth_estimate0/data.csv (`timestamp [ns], p_x, p_y, p_z, q_w, q_x,
/// q_y, q_z, ...` body poses), moved to the camera with `t_bs`: (seconds, camera poses).
pub fn parse_euroc_groundtruth(
    text: &str,
    origin: &str,
    t_bs: &Pose,
) -> Result<(Vec<f64>, Vec<Pose>)> {
    let (mut stamps, mut poses) = (Vec::new(), Vec::new());
    for (line, ts, rest) in euroc_rows(text) {
        if rest.len() < 7 {
            return Err(Error::Invalid(format!("{origin}:{line}: expected timestamp, p_x, p_y, p_z, q_w, q_x, q_y, q_z, ...; got {} values", rest.len() + 1)));
        }
        let v = numbers(&rest[..7], origin, line)?;
        let body = quaternion_pose([v[0], v[1], v[2]], [v[4], v[5], v[6], v[3]], origin, line)?;
        stamps.push(euroc_seconds(ts, origin, line)?);
        poses.push(body.compose(t_bs));
    }
    Ok((stamps, poses))
}

/// A KITTI path without image_2/: most often a folder above the sequence (dataset/ or
/// dataset/sequences/); the error names the sequence folder to pass when there is one.
fn kitti_folder_error(path: &Path) -> Error {
    let sequences = [
        path.join("sequences"),
        path.join("dataset/sequences"),
        path.to_path_buf(),
    ];
    let example = sequences.iter().find_map(|dir| {
        let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
            .ok()?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.join("image_2").is_dir())
            .collect();
        found.sort();
        found.into_iter().next()
    });
    let hint = match example {
        Some(seq) => format!(": pass the sequence folder, e.g. {}", seq.display()),
        None => String::new(),
    };
    Error::Invalid(format!(
        "{}: no image_2/ folder: --dataset kitti takes one sequence, dataset/sequences/NN (the folder with image_2/, calib.txt and times.txt){hint}",
        path.display()
    ))
}

/// KITTI odometry: `path` is `dataset/sequences/NN`.
pub fn kitti(
    path: &Path,
    intrinsics: Option<Intrinsics>,
    with_gt: bool,
    range: FrameRange,
) -> Result<Sequence> {
    let name = folder_name(path);
    let mut notes = Vec::new();
    if !path.join("image_2").is_dir() {
        return Err(kitti_folder_error(path));
    }
    let mut frames = image_folder_noting(&path.join("image_2"), &mut notes)?;
    let intrinsics = match intrinsics {
        Some(k) => k,
        None => {
            let calib = path.join("calib.txt");
            require_file(
                &calib,
                "KITTI calibration with the P2 line; or pass --calib / --intrinsics",
            )?;
            calib::parse_kitti_p2(&read_text(&calib)?, &calib.display().to_string())?
        }
    };
    let times = path.join("times.txt");
    if times.is_file() {
        let origin = times.display().to_string();
        let stamps = parse_kitti_times(&read_text(&times)?, &origin)?;
        if stamps.len() != frames.len() {
            return Err(Error::Invalid(format!(
                "{origin}: {} timestamps for {} images in image_2",
                stamps.len(),
                frames.len()
            )));
        }
        frames
            .iter_mut()
            .zip(stamps)
            .for_each(|(f, s)| f.timestamp = Some(s));
    }
    let poses = path
        .parent()
        .and_then(Path::parent)
        .map(|d| d.join("poses").join(format!("{name}.txt")));
    let mut seq = Sequence::select(name, frames, range, intrinsics)?;
    seq.notes = notes;
    if let Some(p) = poses.filter(|p| with_gt && p.is_file()) {
        let t = trajectory::read(&p, Some(TrajFormat::Kitti))?;
        seq.gt = Some(seq.ground_truth_per_frame(&t.poses, &p)?);
    }
    Ok(seq)
}

/// TUM-RGBD: `path` holds `rgb.txt` (`timestamp rgb/NAME.png` lines), the images, and
/// optionally `groundtruth.txt` (TUM format), associated by nearest timestamp (0.01 s).
pub fn tum(
    path: &Path,
    intrinsics: Option<Intrinsics>,
    with_gt: bool,
    range: FrameRange,
) -> Result<Sequence> {
    let name = folder_name(path);
    let intrinsics = match intrinsics {
        Some(k) => k,
        None => {
            let fr = calib::tum_freiburg_from_name(&name)
                .ok_or_else(|| Error::Invalid(format!("{}: cannot tell the camera (freiburg1, 2 or 3) from the folder name '{name}'; pass --calib or --intrinsics", path.display())))?;
            calib::tum_camera(fr).ok_or_else(|| Error::Invalid(format!("no TUM camera fr{fr}")))?
        }
    };
    let list = path.join("rgb.txt");
    require_file(&list, "TUM-RGBD image list")?;
    let origin = list.display().to_string();
    let frames = listed_frames(parse_tum_list(&read_text(&list)?, &origin)?, path, &origin)?;
    let mut seq = Sequence::select(name, frames, range, intrinsics)?;
    let gt_path = path.join("groundtruth.txt");
    if with_gt && gt_path.is_file() {
        let t = trajectory::read(&gt_path, Some(TrajFormat::Tum))?;
        let stamps = t.stamps.unwrap_or_default();
        seq.gt = Some(associated(&seq, &stamps, &t.poses, gt_path)?);
    }
    Ok(seq)
}

/// TartanAir trajectory folder (e.g. `abandonedfactory/Easy/P000`): `image_left/*.png` and
/// optionally `pose_left.txt` (`tx ty tz qx qy qz qw` per image, NED), converted to the camera
/// frame as P_cam = M P_ned M^-1.
pub fn tartanair(
    path: &Path,
    intrinsics: Option<Intrinsics>,
    with_gt: bool,
    range: FrameRange,
) -> Result<Sequence> {
    let name = folder_name(path);
    let mut notes = Vec::new();
    let frames = image_folder_noting(&path.join("image_left"), &mut notes)?;
    let intrinsics = intrinsics.unwrap_or_else(calib::tartanair_camera);
    let mut seq = Sequence::select(name, frames, range, intrinsics)?;
    seq.notes = notes;
    let pose_file = path.join("pose_left.txt");
    if with_gt && pose_file.is_file() {
        let poses =
            parse_tartanair_poses(&read_text(&pose_file)?, &pose_file.display().to_string())?;
        seq.gt = Some(seq.ground_truth_per_frame(&poses, &pose_file)?);
    }
    Ok(seq)
}

/// `timestamp [ns], ...` CSV rows of EuRoC: (line, seconds, the other fields).
fn euroc_rows(text: &str) -> impl Iterator<Item = (usize, &str, Vec<&str>)> {
    text.lines().enumerate().filter_map(|(i, l)| {
        let l = l.trim();
        if l.is_empty() || l.starts_with('#') {
            return None;
        }
        let mut f = l.split(',').map(str::trim);
        let ts = f.next().unwrap_or("");
        Some((i + 1, ts, f.collect()))
    })
}

fn euroc_seconds(ts: &str, origin: &str, line: usize) -> Result<f64> {
    let ns: u64 = ts.parse().map_err(|_| {
        Error::Invalid(format!(
            "{origin}:{line}: '{ts}' is not a timestamp in nanoseconds"
        ))
    })?;
    Ok((ns / 1_000_000_000) as f64 + (ns % 1_000_000_000) as f64 * 1e-9)
}

/// EuRoC MAV in the ASL layout: `path` is the sequence folder holding `mav0` (or `mav0`
/// itself). Frames from `cam0/data.csv`, camera from `cam0/sensor.yaml`; ground truth from
/// `state_groundtruth_estimate0/data.csv` (body poses, moved to cam0 with T_BS).
pub fn euroc(
    path: &Path,
    intrinsics: Option<Intrinsics>,
    with_gt: bool,
    range: FrameRange,
) -> Result<Sequence> {
    let mav0 = if path.join("mav0").is_dir() {
        path.join("mav0")
    } else {
        path.to_path_buf()
    };
    let name = folder_name(if mav0 == path {
        mav0.parent().unwrap_or(path)
    } else {
        path
    });
    let cam0 = mav0.join("cam0");
    let list = cam0.join("data.csv");
    require_file(&list, "EuRoC image list mav0/cam0/data.csv")?;
    let yaml = cam0.join("sensor.yaml");
    require_file(&yaml, "EuRoC camera calibration mav0/cam0/sensor.yaml")?;
    let camera = calib::parse_euroc_sensor(&read_text(&yaml)?, &yaml.display().to_string())?;
    let origin = list.display().to_string();
    let entries = parse_euroc_list(&read_text(&list)?, &origin)?;
    let frames = listed_frames(entries, &cam0.join("data"), &origin)?;
    let mut seq = Sequence::select(name, frames, range, intrinsics.unwrap_or(camera.intrinsics))?;
    let gt_path = mav0.join("state_groundtruth_estimate0").join("data.csv");
    if with_gt && gt_path.is_file() {
        let (stamps, poses) = parse_euroc_groundtruth(
            &read_text(&gt_path)?,
            &gt_path.display().to_string(),
            &camera.t_bs,
        )?;
        seq.gt = Some(associated(&seq, &stamps, &poses, gt_path)?);
    }
    if intrinsics.is_none() {
        seq.calibrated_size = camera.resolution.map(|(width, height)| CalibratedSize {
            width,
            height,
            source: format!("{} (resolution)", yaml.display()),
        });
    }
    Ok(seq)
}

/// Ground truth for `seq` from a trajectory file: a TUM file is associated by timestamp (the
/// frame index where the frames have none) within 0.01 s; a KITTI file needs one pose per frame
/// of the whole sequence.
pub fn ground_truth_file(path: &Path, seq: &Sequence) -> Result<GroundTruth> {
    let t = trajectory::read(path, None)?;
    match &t.stamps {
        Some(stamps) => associated(seq, stamps, &t.poses, path.to_path_buf()),
        None => seq.ground_truth_per_frame(&t.poses, path),
    }
}

/// The ground truth of `seq`'s frames from timestamped `poses` (of `source`), each frame's
/// pose the nearest in time ([`associate_frames`]).
fn associated(
    seq: &Sequence,
    stamps: &[f64],
    poses: &[Pose],
    source: PathBuf,
) -> Result<GroundTruth> {
    Ok(GroundTruth {
        poses: associate_frames(&seq.frames, stamps, poses, &source)?,
        source,
    })
}

/// The sequence of `video`'s frames that `range` selects (source frames, in presentation
/// order), timestamped, with camera `k`.
pub fn video(video: Video, k: Intrinsics, range: FrameRange) -> Result<Sequence> {
    let video = Arc::new(video);
    let name = video
        .path
        .file_stem()
        .map_or("video".into(), |s| s.to_string_lossy().into_owned());
    let frames = (video.timestamps.iter().enumerate())
        .map(|(index, &t)| Frame {
            index,
            path: video.path.clone(),
            timestamp: Some(t),
            message: None,
            video: Some(VideoFrame {
                video: video.clone(),
                index,
            }),
        })
        .collect();
    let mut seq = Sequence::select(name, frames, range, k)?;
    if video.rotation != 0 {
        seq.notes.push(format!(
            "{}: the video is displayed rotated by {} degrees; {}",
            video.path.display(),
            video.rotation,
            match video.coded_orientation {
                true => "its frames are used as coded (--coded-orientation)",
                false => "its frames are rotated so (--coded-orientation keeps them as coded)",
            }
        ));
    }
    if let Some(damage) = &video.damage {
        seq.notes
            .push(format!("{}: {damage}", video.path.display()));
    }
    Ok(seq)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order() {
        let mut v = vec!["img10.png", "img2.png", "img1.png", "a.png", "img02.png"];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            v,
            ["a.png", "img1.png", "img02.png", "img2.png", "img10.png"]
        );
        let mut z = vec!["000010.png", "000002.png", "000001.png"];
        z.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(z, ["000001.png", "000002.png", "000010.png"]);
        let mut c = vec![
            "IMG_10.JPG",
            "b.png",
            "img_9.jpg",
            "C.png",
            "a.PNG",
            "A.png",
        ];
        c.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            c,
            [
                "A.png",
                "a.PNG",
                "b.png",
                "C.png",
                "img_9.jpg",
                "IMG_10.JPG"
            ]
        );
    }
}
