//! Image decoding to RGBA8: grayscale, 16-bit and alpha images are converted, not refused; a
//! frame of a sequence, from a file or a bag's compressed message, is also checked whole.

use std::io::{BufRead, Seek};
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

/// The size in the header of frame `index`'s image (its format guessed by `reader`), without
/// decoding it: how a sequence is checked before the GPU starts.
pub fn header_size<R: BufRead + Seek>(
    reader: image::ImageReader<R>,
    index: usize,
) -> std::result::Result<(u32, u32), String> {
    reader
        .into_dimensions()
        .map_err(|e| format!("frame {index}: cannot read the image header: {e}"))
}

/// [`header_size`] of frame `index`'s bytes (a page's file or a bag's message) named `name`:
/// the format is told from the content, else from the name's extension, as from a file; an
/// empty one is refused as `posefm run` refuses an empty file.
pub fn frame_header(
    bytes: &[u8],
    name: &str,
    index: usize,
) -> std::result::Result<(u32, u32), String> {
    if bytes.is_empty() {
        return Err(format!("frame {index}: empty file (0 bytes)"));
    }
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| format!("frame {index}: {e}"))?;
    if reader.format().is_none() {
        if let Ok(format) = image::ImageFormat::from_path(name) {
            reader.set_format(format);
        }
    }
    header_size(reader, index)
}

/// Why frame `index` (`dims`) cannot follow frame `first` (`first_name`, `first_dims`).
pub fn size_mismatch(
    index: usize,
    dims: (u32, u32),
    first: usize,
    first_name: &str,
    first_dims: (u32, u32),
) -> String {
    let (w, h) = first_dims;
    format!(
        "frame {index} is {}x{}, but frame {first} ({first_name}) is {w}x{h}: all images of a sequence must have one size",
        dims.0, dims.1
    )
}
