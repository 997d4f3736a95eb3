//! The checks of the frames: every image header (present, PNG or JPEG or a readable bag
//! message, one size) and the output folders before the GPU starts, and each frame's decoding
//! as the stream reaches it (`FrameReader`: files, or one pass over a bag).

use std::path::{Path, PathBuf};

use super::Skipped;
use crate::error::{Error, Result};
use crate::io::bag::BagImages;
use crate::io::check_writable_dir;
use crate::io::image::{header_size, load_frame, size_mismatch, Image};
use crate::io::sequence::Frame;
use crate::io::video::VideoFrames;

/// Why a frame is bad, without the path (which `skipped.csv` has in its own column).
pub(super) fn reason(e: &Error) -> String {
    match e {
        Error::Image { msg, .. } => msg.clone(),
        Error::Io { source, .. } => source.to_string(),
        other => other.to_string(),
    }
}

/// Reads every image header: each must exist, be a PNG or JPEG (or a readable image message of
/// a bag), and have the size of the first. Returns that size. Errors name frames by their
/// index in the sequence, as frames.csv does.
pub fn check_images(frames: &[Frame]) -> Result<(u32, u32)> {
    let mut size = None;
    for f in frames {
        if let Some(e) = header_error(f, f.index, &mut size) {
            return Err(e);
        }
    }
    size.map(|(w, h, ..)| (w, h))
        .ok_or_else(|| Error::Invalid("no frames".into()))
}

/// [`check_images`] for `--skip-bad-frames`: frames whose header cannot be read, or whose size
/// differs from the first readable frame, are returned as skipped. Errors when fewer than two
/// frames are left.
pub fn check_images_skipping(frames: &[Frame]) -> Result<((u32, u32), Vec<Skipped>)> {
    let mut size = None;
    let skipped: Vec<Skipped> = (frames.iter())
        .filter_map(|f| {
            let e = header_error(f, f.index, &mut size)?;
            Some(Skipped {
                frame: f.index,
                path: f.path.clone(),
                reason: reason(&e),
            })
        })
        .collect();
    let good = frames.len() - skipped.len();
    match size {
        Some((w, h, ..)) if good >= 2 => Ok(((w, h), skipped)),
        _ => Err(Error::Invalid(format!(
            "{good} of {} frames can be read: at least 2 are needed (with --skip-bad-frames)",
            frames.len()
        ))),
    }
}

/// The size of the first readable frame, its index and its path.
type FirstSize<'a> = Option<(u32, u32, usize, &'a Path)>;

/// What is wrong with the header of frame `index`, if anything; `size` is set by the first
/// frame that is readable.
fn header_error<'a>(frame: &'a Frame, index: usize, size: &mut FirstSize<'a>) -> Option<Error> {
    let dims = match frame_size(frame, index) {
        Ok(dims) => dims,
        Err(e) => return Some(e),
    };
    match *size {
        None => *size = Some((dims.0, dims.1, index, &frame.path)),
        Some((w, h, j, first)) if (w, h) != dims => {
            return Some(Error::Image {
                path: frame.path.clone(),
                msg: size_mismatch(index, dims, j, &first.display().to_string(), (w, h)),
            })
        }
        Some(_) => {}
    }
    None
}

/// The size in the header of frame `index`: its image file's, or what listing its bag message
/// found.
fn frame_size(frame: &Frame, index: usize) -> Result<(u32, u32)> {
    if let Some(v) = &frame.video {
        return Ok((v.video.width, v.video.height));
    }
    match &frame.message {
        Some(m) => m.header.clone().map_err(|msg| Error::Image {
            path: frame.path.clone(),
            msg: format!("frame {index}: {msg}"),
        }),
        None => image_size(&frame.path, index),
    }
}

/// The size in the header of the image file of frame `index`.
fn image_size(path: &Path, index: usize) -> Result<(u32, u32)> {
    if std::fs::metadata(path).is_ok_and(|m| m.len() == 0) {
        return Err(Error::Image {
            path: path.to_path_buf(),
            msg: format!("frame {index}: empty file (0 bytes)"),
        });
    }
    image::ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))
        .and_then(|reader| {
            header_size(reader, index).map_err(|msg| Error::Image {
                path: path.to_path_buf(),
                msg,
            })
        })
}

/// Checks that the output folder, with `save_flow` its `flow` folder, and the folder of the
/// `odometry` bag can be written. Returns the flow folder.
pub(super) fn check_output_dirs(
    out: &Path,
    save_flow: bool,
    odometry: Option<&Path>,
) -> Result<PathBuf> {
    check_writable_dir(out, "output folder")?;
    let flow_dir = out.join("flow");
    if save_flow {
        check_writable_dir(&flow_dir, "flow folder")?;
    }
    if let Some(bag) = odometry {
        if bag.is_dir() {
            return Err(Error::Invalid(format!(
                "{}: --odometry-out is a folder, not a .mcap file",
                bag.display()
            )));
        }
        let dir = bag
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        check_writable_dir(dir, "folder of --odometry-out")?;
    }
    Ok(flow_dir)
}

/// Decodes the frames of a stream in order: image files one by one, bag messages in one pass
/// over the bag (opened at its first frame), video frames from one ffmpeg decoder.
#[derive(Default)]
pub(super) struct FrameReader {
    bag: Option<BagImages>,
    video: Option<VideoFrames>,
}

impl FrameReader {
    /// A frame, which must decode to `size`, the size its header said.
    pub(super) fn load(&mut self, frame: &Frame, size: (u32, u32)) -> Result<Image> {
        let img = match (&frame.video, &frame.message) {
            (Some(v), _) => {
                let frames = match &mut self.video {
                    Some(frames) => frames,
                    None => self.video.insert(VideoFrames::open(v.video.clone())?),
                };
                frames.frame(v.index)?
            }
            (None, None) => load_frame(&frame.path)?,
            (None, Some(m)) => {
                let bag = match &mut self.bag {
                    Some(bag) => bag,
                    None => self.bag.insert(BagImages::open(&frame.path, m)?),
                };
                bag.load(m.index)?
            }
        };
        if (img.width, img.height) != size {
            return Err(Error::Image {
                path: frame.path.clone(),
                msg: format!(
                    "decodes to {}x{}, but its header says {}x{}",
                    img.width, img.height, size.0, size.1
                ),
            });
        }
        Ok(img)
    }
}
