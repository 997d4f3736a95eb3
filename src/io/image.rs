//! Image decoding to RGBA8: grayscale, 16-bit and alpha images are converted, not refused; a
//! frame of a sequence, from a file or a bag's compressed message, is also checked whole.

use std::path::Path;

use crate::error::{Error, Result};
use crate::io::{read_file, MAX_IMAGE_BYTES};

/// A decoded image, RGBA8 row-major.
#[derive(Clone, Debug)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<u8>,
}

impl Image {
    /// Decodes a PNG or JPEG file.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = read_file(path, MAX_IMAGE_BYTES, "an image file")?;
        Self::decode(&bytes).map_err(|msg| Error::Image {
            path: path.to_path_buf(),
            msg,
        })
    }

    /// Decodes image bytes; the error says why.
    pub fn decode(bytes: &[u8]) -> std::result::Result<Self, String> {
        let img =
            image::load_from_memory(bytes).map_err(|e| format!("cannot decode image: {e}"))?;
        let rgba = img.to_rgba8();
        let (width, height) = rgba.dimensions();
        if width == 0 || height == 0 {
            return Err("image has no pixels".into());
        }
        Ok(Image {
            width,
            height,
            rgba: rgba.into_raw(),
        })
    }

    /// Wraps RGB8 pixels (e.g. from a camera driver).
    pub fn from_rgb8(width: u32, height: u32, rgb: &[u8]) -> Result<Self> {
        if rgb.len() as u64 != 3 * width as u64 * height as u64 || width == 0 || height == 0 {
            return Err(Error::Invalid(format!(
                "{} bytes are not a {width}x{height} RGB image",
                rgb.len()
            )));
        }
        let rgba = rgb
            .chunks_exact(3)
            .flat_map(|p| [p[0], p[1], p[2], 255])
            .collect();
        Ok(Image {
            width,
            height,
            rgba,
        })
    }
}

/// Decodes a frame; a JPEG without its end-of-image marker is reported as truncated (the
/// decoder would fill the missing part with grey).
pub fn load_frame(path: &Path) -> Result<Image> {
    let bytes = read_file(path, MAX_IMAGE_BYTES, "an image file")?;
    decode_frame(&bytes).map_err(|msg| Error::Image {
        path: path.to_path_buf(),
        msg,
    })
}

/// [`load_frame`] on bytes: the error says why.
pub fn decode_frame(bytes: &[u8]) -> std::result::Result<Image, String> {
    if bytes.starts_with(&[0xFF, 0xD8]) {
        let tail = &bytes[bytes.len().saturating_sub(4096)..];
        if !tail.windows(2).any(|w| w == [0xFF, 0xD9]) {
            return Err("truncated JPEG: no end-of-image marker".into());
        }
    }
    Image::decode(bytes)
}
