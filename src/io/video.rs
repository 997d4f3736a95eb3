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
    /// What ffprobe said of damage it read past (a file cut short, a corrupt packet), for a
    /// note: the frames it could not decode are not in `timestamps`.
    pub damage: Option<String>,
}

impl Video {
    /// What ffprobe says of `path`: size, rotation and every frame's presentation time (ffprobe
    /// decodes the stream for them, so that they are the frames ffmpeg will give).
    pub fn probe(ffmpeg: &Ffmpeg, path: &Path, coded_orientation: bool) -> Result<Video> {
        let out = Command::new(&ffmpeg.ffprobe)
            .args(["-v", "error", "-select_streams", "v:0", "-of", "json"])
            .args([
                "-show_entries",
                "stream=codec_name,codec_tag_string,width,height:stream_side_data=rotation:frame=best_effort_timestamp_time,width,height",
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
        let frames = v["frames"].as_array().map_or(&[][..], |f| &f[..]);
        let time = |f: &serde_json::Value| -> Option<f64> {
            f["best_effort_timestamp_time"].as_str()?.parse().ok()
        };
        let mut pts: Vec<f64> = frames.iter().filter_map(time).collect();
        if pts.is_empty() {
            // ffprobe names no codec it has no decoder for, only the container's tag.
            let tag = stream["codec_tag_string"].as_str().unwrap_or("?");
            return Err(failed(&match stream["codec_name"].as_str() {
                None | Some("unknown") => format!(
                    "its video codec (tag {tag}) is not one this FFmpeg decodes (`ffmpeg -decoders` lists those it has): use an FFmpeg built with it, or convert the video where one is"
                ),
                Some(codec) => format!(
                    "ffprobe decoded no frame of its {codec} video stream{}",
                    String::from_utf8_lossy(&out.stderr)
                        .lines()
                        .next()
                        .map_or(String::new(), |l| format!(": {}", l.trim()))
                ),
            }));
        }
        pts.sort_by(f64::total_cmp);
        let start = pts[0];
        // ffmpeg scales every frame to the first one's size without a word: a size that
        // changes mid-stream (a screen recording, a spliced file) is refused instead.
        let size = |f: &serde_json::Value| (f["width"].as_u64(), f["height"].as_u64());
        if let Some(f) = frames.iter().find(|f| size(f) != (Some(w), Some(h))) {
            let (fw, fh) = size(f);
            return Err(failed(&format!(
                "its frame at t = {} s is {}x{}, but the stream is {w}x{h}: the video's size changes mid-stream, and a sequence has one size (cut it there, or scale it first: ffmpeg -i IN -vf scale={w}:{h} OUT)",
                time(f).map_or("?".into(), |t| format!("{}", t - start)),
                fw.unwrap_or(0),
                fh.unwrap_or(0)
            )));
        }
        let said = String::from_utf8_lossy(&out.stderr);
        let damage = (!said.trim().is_empty()).then(|| {
            format!(
                "ffprobe read past damage, and the run has the {} frames it could decode: {}",
                pts.len(),
                said.lines().next().unwrap_or("").trim()
            )
        });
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
            damage,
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
                    "ffmpeg gave no more frames at t = {} s ({e}); ffprobe counted {}",
                    (self.video.timestamps.get(self.next)).map_or("?".into(), |t| t.to_string()),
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

/// Whether `source` is a live source, read as it arrives rather than probed whole: a network URL
/// (`rtsp://`, `udp://`, `srt://`, `http://`, ...) or a camera device (`/dev/video0`).
pub fn is_live(source: &Path) -> bool {
    let s = source.to_string_lossy();
    s.contains("://") || s.starts_with("/dev/")
}

/// One frame of a live source: its index among the frames the decoder gave, its presentation
/// time (seconds from the first frame's), and its pixels.
pub struct LiveFrame {
    pub index: usize,
    pub stamp: f64,
    pub image: Image,
}

/// What the decoding thread hands over: the newest frame not taken yet, and the counts.
#[derive(Default)]
struct Newest {
    frame: Option<LiveFrame>,
    received: usize,
    /// Frames overwritten before they were taken (the GPU was busy).
    dropped: usize,
    /// Why the decoder stopped giving frames (the stream ended, or an error), once it has.
    ended: Option<String>,
}

/// A live source decoded by ffmpeg in real time: a thread reads every frame from the pipe as it
/// comes and keeps only the newest, so a consumer slower than the source drops frames (counted)
/// instead of falling behind, as `posefm node` does.
pub struct LiveFrames {
    pub source: PathBuf,
    pub width: u32,
    pub height: u32,
    child: Child,
    newest: Arc<(std::sync::Mutex<Newest>, std::sync::Condvar)>,
}

impl LiveFrames {
    /// Starts decoding `source` (a URL or a device, as ffmpeg's `-i` takes it); waits at most
    /// `timeout` for its first frame's size.
    pub fn open(
        ffmpeg: &Ffmpeg,
        source: &Path,
        timeout: std::time::Duration,
    ) -> Result<LiveFrames> {
        let mut child = Command::new(&ffmpeg.ffmpeg)
            .args(["-v", "info", "-nostdin", "-hide_banner"])
            // Live: start after a short look at the stream instead of FFmpeg's 5 s, and pass
            // frames on as they are decoded.
            .args([
                "-fflags",
                "nobuffer",
                "-probesize",
                "500000",
                "-analyzeduration",
                "1000000",
            ])
            // A camera on Linux is a V4L2 device, which ffmpeg does not guess from the path.
            .args(match source.starts_with("/dev/video") {
                true => &["-f", "v4l2"][..],
                false => &[][..],
            })
            .arg("-i")
            .arg(source)
            // showinfo prints each frame's presentation time on stderr, in the order the frames
            // reach the pipe.
            .args([
                "-map",
                "0:v:0",
                "-fps_mode",
                "passthrough",
                "-vf",
                "showinfo",
            ])
            .args(["-f", "rawvideo", "-pix_fmt", "rgba", "pipe:1"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| Error::Invalid(format!("{}: {e}", ffmpeg.ffmpeg.display())))?;
        let (stdout, stderr) = (
            child.stdout.take().expect("piped"),
            child.stderr.take().expect("piped"),
        );
        // stderr: the output stream's size first, then one pts_time per frame.
        let (size_tx, size_rx) = std::sync::mpsc::channel::<(u32, u32)>();
        let (stamp_tx, stamp_rx) = std::sync::mpsc::channel::<f64>();
        let said = Arc::new(std::sync::Mutex::new(String::new()));
        let said_by_ffmpeg = said.clone();
        std::thread::spawn(move || {
            use std::io::BufRead;
            let mut output_section = false;
            for line in BufReader::new(stderr).lines().map_while(|l| l.ok()) {
                if line.starts_with("Output #0") {
                    output_section = true;
                }
                if output_section && line.contains("Video: rawvideo") {
                    if let Some(size) = rawvideo_size(&line) {
                        let _ = size_tx.send(size);
                    }
                }
                if let Some(t) = line.split("pts_time:").nth(1) {
                    if let Some(t) = t.split_whitespace().next().and_then(|t| t.parse().ok()) {
                        let _ = stamp_tx.send(t);
                    }
                } else if !line.contains("Parsed_showinfo") {
                    let mut s = said_by_ffmpeg.lock().unwrap_or_else(|e| e.into_inner());
                    s.push_str(&line);
                    s.push('\n');
                }
            }
        });
        let failed = |why: String| Error::Image {
            path: source.to_path_buf(),
            msg: why,
        };
        let (width, height) = match size_rx.recv_timeout(timeout) {
            Ok(size) => size,
            Err(_) => {
                let _ = child.kill();
                let _ = child.wait();
                let said = said.lock().unwrap_or_else(|e| e.into_inner()).clone();
                let last = said
                    .lines()
                    .rfind(|l| !l.trim().is_empty())
                    .unwrap_or("")
                    .to_string();
                return Err(failed(format!(
                    "no video arrived within {} s (--stream-timeout){}",
                    timeout.as_secs_f64(),
                    match last.is_empty() {
                        true => String::new(),
                        false => format!("; ffmpeg said: {}", last.trim()),
                    }
                )));
            }
        };
        let newest = Arc::new((
            std::sync::Mutex::new(Newest::default()),
            std::sync::Condvar::new(),
        ));
        let shared = newest.clone();
        std::thread::spawn(move || {
            let mut pipe = BufReader::with_capacity(1 << 20, stdout);
            let mut first = None;
            let (lock, arrived) = &*shared;
            for index in 0.. {
                let mut rgba = vec![0u8; 4 * width as usize * height as usize];
                let ended = pipe.read_exact(&mut rgba).err().map(|e| match e.kind() {
                    std::io::ErrorKind::UnexpectedEof => "the stream ended".to_string(),
                    _ => format!("reading ffmpeg's frames: {e}"),
                });
                let mut n = lock.lock().unwrap_or_else(|e| e.into_inner());
                if let Some(why) = ended {
                    n.ended = Some(why);
                    arrived.notify_all();
                    return;
                }
                let pts = stamp_rx
                    .recv_timeout(std::time::Duration::from_secs(1))
                    .ok();
                let t0 = *first.get_or_insert(pts.unwrap_or(0.0));
                n.received += 1;
                if n.frame.is_some() {
                    n.dropped += 1;
                }
                n.frame = Some(LiveFrame {
                    index,
                    stamp: pts.map_or(f64::NAN, |t| t - t0),
                    image: Image {
                        width,
                        height,
                        rgba,
                    },
                });
                arrived.notify_all();
            }
        });
        Ok(LiveFrames {
            source: source.to_path_buf(),
            width,
            height,
            child,
            newest,
        })
    }

    /// The newest frame not taken yet, waiting for one at most `timeout`, or until `stop` says
    /// so. None when the stream ended, sent nothing for `timeout`, or `stop` was set; then
    /// [`LiveFrames::counts`] says which.
    pub fn next(&self, timeout: std::time::Duration, stop: &dyn Fn() -> bool) -> Option<LiveFrame> {
        let (lock, arrived) = &*self.newest;
        let deadline = std::time::Instant::now() + timeout;
        let mut n = lock.lock().unwrap_or_else(|e| e.into_inner());
        loop {
            if let Some(frame) = n.frame.take() {
                return Some(frame);
            }
            let now = std::time::Instant::now();
            if n.ended.is_some() || stop() || now >= deadline {
                if n.ended.is_none() && now >= deadline {
                    n.ended = Some(format!(
                        "no frame for {} s (--stream-timeout)",
                        timeout.as_secs_f64()
                    ));
                }
                return None;
            }
            // Woken by a frame, or every 100 ms to look at `stop`.
            let wait = (deadline - now).min(std::time::Duration::from_millis(100));
            n = arrived
                .wait_timeout(n, wait)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }

    /// (frames received, frames dropped, why the stream ended if it has).
    pub fn counts(&self) -> (usize, usize, Option<String>) {
        let n = self.newest.0.lock().unwrap_or_else(|e| e.into_inner());
        (n.received, n.dropped, n.ended.clone())
    }
}

impl Drop for LiveFrames {
    fn drop(&mut self) {
        // The decoder is ours: stopped and reaped, never left running.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `WxH` of ffmpeg's output stream line (`Stream #0:0: Video: rawvideo (RGBA / ...), rgba,
/// 320x240, q=2-31, ...`).
fn rawvideo_size(line: &str) -> Option<(u32, u32)> {
    line.split(|c: char| c == ',' || c.is_whitespace())
        .filter_map(|w| w.split_once('x'))
        .find_map(|(w, h)| Some((w.parse().ok()?, h.parse().ok()?)))
        .filter(|&(w, h): &(u32, u32)| w > 0 && h > 0)
}
