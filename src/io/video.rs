//! Video files through FFmpeg: any container and codec the `ffmpeg` program reads, decoded by it
//! as a child process (so that the library and `cargo install` need no system library at build
//! time) into RGBA frames on a pipe, in presentation order, with their presentation timestamps
//! from `ffprobe`. The display rotation of phone videos is applied as players apply it (FFmpeg's
//! autorotation), unless the coded orientation is asked for.
//!
//! Why a pipe of our own rather than a crate: the crates that drive the `ffmpeg` program add a
//! dependency tree for what is two commands and a `read_exact` here, and those that link
//! libavcodec need FFmpeg's development files at build time.

use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::io::image::Image;

/// Where FFmpeg's programs are: `ffmpeg` given (a path) or found on PATH, and `ffprobe` beside
/// it or on PATH.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Ffmpeg {
    pub ffmpeg: PathBuf,
    pub ffprobe: PathBuf,
}

impl Ffmpeg {
    /// The programs at `given` (the `ffmpeg` executable; `--ffmpeg`, `POSEFM_FFMPEG`), else on
    /// PATH; each must run. Fails with how to install them where they are missing.
    pub fn locate(given: Option<&Path>) -> Result<Ffmpeg> {
        let ffmpeg = given.map_or_else(|| PathBuf::from("ffmpeg"), Path::to_path_buf);
        let beside = ffmpeg.with_file_name(match ffmpeg.extension() {
            Some(ext) => format!("ffprobe.{}", ext.to_string_lossy()),
            None => "ffprobe".into(),
        });
        let ffprobe = match given.is_some() && beside.is_file() {
            true => beside,
            false => PathBuf::from("ffprobe"),
        };
        for program in [&ffmpeg, &ffprobe] {
            let runs = Command::new(program)
                .arg("-version")
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()
                .is_ok_and(|s| s.success());
            if !runs {
                return Err(Error::Invalid(format!(
                    "--video needs FFmpeg's programs, and {} does not run: install FFmpeg (Debian and Ubuntu: apt-get install ffmpeg; macOS: brew install ffmpeg), or give the ffmpeg program with --ffmpeg PATH or POSEFM_FFMPEG",
                    program.display()
                )));
            }
        }
        Ok(Ffmpeg { ffmpeg, ffprobe })
    }
}

/// A video's first video stream as it will be decoded.
#[derive(Debug, PartialEq)]
pub struct Video {
    pub path: PathBuf,
    pub ffmpeg: Ffmpeg,
    /// The decoded frames' size: the display size, or the coded one with `coded_orientation`.
    pub width: u32,
    pub height: u32,
    /// The display rotation the container states, in degrees (counter-clockwise, as ffprobe
    /// reports it); applied unless `coded_orientation`.
    pub rotation: i32,
    pub coded_orientation: bool,
    /// Each frame's presentation time, in seconds from the first frame's, in presentation order.
    pub timestamps: Vec<f64>,
}

impl Video {
    /// What ffprobe says of `path`: size, rotation and every frame's presentation time (ffprobe
    /// decodes the stream for them, so that they are the frames ffmpeg will give).
    pub fn probe(ffmpeg: &Ffmpeg, path: &Path, coded_orientation: bool) -> Result<Video> {
        let out = Command::new(&ffmpeg.ffprobe)
            .args(["-v", "error", "-select_streams", "v:0", "-of", "json"])
            .args([
                "-show_entries",
                "stream=width,height:stream_side_data=rotation:frame=best_effort_timestamp_time",
            ])
            .arg(path)
            .stdin(Stdio::null())
            .output()
            .map_err(|e| Error::Invalid(format!("{}: {e}", ffmpeg.ffprobe.display())))?;
        let failed = |msg: &str| Error::Image {
            path: path.to_path_buf(),
            msg: msg.to_string(),
        };
        if !out.status.success() {
            let said = String::from_utf8_lossy(&out.stderr);
            return Err(failed(&format!(
                "ffprobe cannot read it as a video: {}",
                said.trim()
            )));
        }
        let v: serde_json::Value = serde_json::from_slice(&out.stdout)
            .map_err(|e| failed(&format!("ffprobe's output: {e}")))?;
        let stream = &v["streams"][0];
        let (Some(w), Some(h)) = (stream["width"].as_u64(), stream["height"].as_u64()) else {
            return Err(failed("it has no video stream"));
        };
        let rotation = stream["side_data_list"]
            .as_array()
            .into_iter()
            .flatten()
            .find_map(|d| d["rotation"].as_f64())
            .map_or(0, |r| r.round() as i32);
        let mut pts: Vec<f64> = v["frames"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|f| f["best_effort_timestamp_time"].as_str()?.parse().ok())
            .collect();
        pts.sort_by(f64::total_cmp);
        let start = pts.first().copied().unwrap_or(0.0);
        let quarter_turn = rotation.rem_euclid(180) == 90;
        let (width, height) = match quarter_turn && !coded_orientation {
            true => (h as u32, w as u32),
            false => (w as u32, h as u32),
        };
        Ok(Video {
            path: path.to_path_buf(),
            ffmpeg: ffmpeg.clone(),
            width,
            height,
            rotation,
            coded_orientation,
            timestamps: pts.iter().map(|t| t - start).collect(),
        })
    }
}

/// One frame of a video in a sequence: its index in the source's presentation order.
#[derive(Clone, Debug, PartialEq)]
pub struct VideoFrame {
    pub video: Arc<Video>,
    pub index: usize,
}

/// The decoded frames of a video, read in order from ffmpeg's pipe.
pub struct VideoFrames {
    video: Arc<Video>,
    child: Child,
    pipe: BufReader<ChildStdout>,
    /// Index of the frame the pipe gives next.
    next: usize,
}

impl VideoFrames {
    pub fn open(video: Arc<Video>) -> Result<VideoFrames> {
        let mut cmd = Command::new(&video.ffmpeg.ffmpeg);
        cmd.args(["-v", "error", "-nostdin"]);
        if video.coded_orientation {
            cmd.arg("-noautorotate");
        }
        cmd.arg("-i")
            .arg(&video.path)
            .args(["-map", "0:v:0", "-fps_mode", "passthrough"])
            .args(["-f", "rawvideo", "-pix_fmt", "rgba", "pipe:1"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null());
        let mut child = cmd
            .spawn()
            .map_err(|e| Error::Invalid(format!("{}: {e}", video.ffmpeg.ffmpeg.display())))?;
        let pipe = BufReader::with_capacity(1 << 20, child.stdout.take().expect("piped"));
        Ok(VideoFrames {
            video,
            child,
            pipe,
            next: 0,
        })
    }

    /// Frame `index` (frames before it are decoded and dropped; an earlier one starts the
    /// decoder again).
    pub fn frame(&mut self, index: usize) -> Result<Image> {
        if index < self.next {
            *self = VideoFrames::open(self.video.clone())?;
        }
        let (w, h) = (self.video.width, self.video.height);
        let mut rgba = vec![0u8; 4 * w as usize * h as usize];
        while self.next <= index {
            self.pipe.read_exact(&mut rgba).map_err(|e| Error::Image {
                path: self.video.path.clone(),
                msg: format!(
                    "frame {}: ffmpeg gave no more frames ({e}); ffprobe counted {}",
                    self.next,
                    self.video.timestamps.len()
                ),
            })?;
            self.next += 1;
        }
        Ok(Image {
            width: w,
            height: h,
            rgba,
        })
    }
}

impl Drop for VideoFrames {
    fn drop(&mut self) {
        // The decoder is ours: stopped and reaped, never left running.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
