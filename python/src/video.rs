//! `posefm.video_frames`: a video's frames, decoded by FFmpeg's programs as `posefm run --video`
//! decodes them, with their presentation times, for an `Odometry` to be fed in three lines.

use std::path::PathBuf;
use std::sync::Arc;

use numpy::ndarray::Array3;
use numpy::{IntoPyArray, PyArray3};
use pyo3::prelude::*;

use posefm::io::video::{Ffmpeg, Video, VideoFrames as Decoder};

use crate::to_py;

/// The frames of a video in presentation order, each as `(stamp, frame)`: seconds from the
/// first frame, and an HxWx3 uint8 RGB array (rotated as players show it unless
/// `coded_orientation`). `len()` is the number of frames ffprobe counted.
#[pyclass(module = "posefm", unsendable)]
pub struct VideoFrames {
    video: Arc<Video>,
    decoder: Decoder,
    next: usize,
}

/// A video file's frames (any container and codec FFmpeg reads). `ffmpeg`: the ffmpeg program
/// where it is not on PATH (its ffprobe beside it), as `--ffmpeg` takes it; POSEFM_FFMPEG is
/// read when it is None.
#[pyfunction]
#[pyo3(signature = (path, *, ffmpeg=None, coded_orientation=false))]
pub fn video_frames(
    path: PathBuf,
    ffmpeg: Option<PathBuf>,
    coded_orientation: bool,
) -> PyResult<VideoFrames> {
    let ffmpeg = ffmpeg.or_else(|| std::env::var_os("POSEFM_FFMPEG").map(PathBuf::from));
    let ffmpeg = Ffmpeg::locate(ffmpeg.as_deref()).map_err(to_py)?;
    if !path.is_file() {
        return Err(to_py(posefm::Error::io(
            &path,
            std::io::ErrorKind::NotFound.into(),
        )));
    }
    let video = Arc::new(Video::probe(&ffmpeg, &path, coded_orientation).map_err(to_py)?);
    let decoder = Decoder::open(video.clone()).map_err(to_py)?;
    Ok(VideoFrames {
        video,
        decoder,
        next: 0,
    })
}

#[pymethods]
impl VideoFrames {
    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__<'py>(
        &mut self,
        py: Python<'py>,
    ) -> PyResult<Option<(f64, Bound<'py, PyArray3<u8>>)>> {
        let Some(&stamp) = self.video.timestamps.get(self.next) else {
            return Ok(None);
        };
        let img = self.decoder.frame(self.next).map_err(to_py)?;
        self.next += 1;
        let (h, w) = (img.height as usize, img.width as usize);
        let rgb = Array3::from_shape_fn((h, w, 3), |(y, x, c)| img.rgba[4 * (y * w + x) + c]);
        Ok(Some((stamp, rgb.into_pyarray(py))))
    }

    fn __len__(&self) -> usize {
        self.video.timestamps.len()
    }

    /// Every frame's presentation time, seconds from the first frame.
    #[getter]
    fn timestamps(&self) -> Vec<f64> {
        self.video.timestamps.clone()
    }

    /// The frames' width and height (after the display rotation, unless `coded_orientation`).
    #[getter]
    fn size(&self) -> (u32, u32) {
        (self.video.width, self.video.height)
    }

    /// The display rotation the container states, degrees counter-clockwise.
    #[getter]
    fn rotation(&self) -> i32 {
        self.video.rotation
    }
}
