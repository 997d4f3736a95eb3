//! The sensor_msgs a bag's frames come in, decoded from CDR: Image (its encodings converted to
//! RGBA8 as the same image read from a PNG file), CompressedImage (JPEG or PNG, decoded as an
//! image file is) and CameraInfo (the camera and its lens).

use super::cdr::{CdrReader, CdrResult};
use crate::geometry::{Distortion, Intrinsics};
use crate::io::image::{decode_frame, Image};

/// The two image message types, by their ROS 2 names.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageType {
    Raw,
    Compressed,
}

/// std_msgs/Header: (stamp, frame_id).
fn read_header(r: &mut CdrReader) -> CdrResult<((i32, u32), String)> {
    let sec = r.i32("header.stamp.sec")?;
    let nanosec = r.u32("header.stamp.nanosec")?;
    Ok(((sec, nanosec), r.string("header.frame_id")?))
}

/// The encodings of sensor_msgs/Image posefm reads, with their bytes per pixel.
const ENCODINGS: [(&str, usize); 6] = [
    ("rgb8", 3),
    ("bgr8", 3),
    ("rgba8", 4),
    ("bgra8", 4),
    ("mono8", 1),
    ("mono16", 2),
];

/// A sensor_msgs/Image, its pixels borrowed.
struct RawImage<'a> {
    width: u32,
    height: u32,
    encoding: &'static str,
    bytes_per_pixel: usize,
    big_endian: bool,
    step: usize,
    data: &'a [u8],
}

/// Parses a sensor_msgs/Image and checks its encoding and sizes: (stamp, image).
fn parse_raw(bytes: &[u8]) -> CdrResult<((i32, u32), RawImage<'_>)> {
    let mut r = CdrReader::new(bytes)?;
    let (stamp, _) = read_header(&mut r)?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    let encoding = r.string("encoding")?;
    let big_endian = r.u8("is_bigendian")? != 0;
    let step = r.u32("step")? as usize;
    let data = r.bytes("data")?;
    let Some(&(encoding, bpp)) = ENCODINGS.iter().find(|(e, _)| *e == encoding) else {
        return Err(format!(
            "encoding '{encoding}' is not supported (rgb8, bgr8, rgba8, bgra8, mono8 or mono16)"
        ));
    };
    if width == 0 || height == 0 {
        return Err(format!("a {width}x{height} image has no pixels"));
    }
    let row = width as usize * bpp;
    if step < row {
        return Err(format!(
            "step {step} is shorter than a row of {width} {encoding} pixels ({row} bytes)"
        ));
    }
    if data.len() as u64 != step as u64 * height as u64 {
        return Err(format!(
            "data holds {} bytes, but {height} rows of step {step} are {} bytes",
            data.len(),
            step as u64 * height as u64
        ));
    }
    let raw = RawImage {
        width,
        height,
        encoding,
        bytes_per_pixel: bpp,
        big_endian,
        step,
        data,
    };
    Ok((stamp, raw))
}

/// Parses a sensor_msgs/CompressedImage: (stamp, format, data).
fn parse_compressed(bytes: &[u8]) -> CdrResult<((i32, u32), String, &[u8])> {
    let mut r = CdrReader::new(bytes)?;
    let (stamp, _) = read_header(&mut r)?;
    let format = r.string("format")?;
    let data = r.bytes("data")?;
    // image_transport writes e.g. "jpeg", "png" or "bgr8; jpeg compressed bgr8".
    let lower = format.to_ascii_lowercase();
    let (name, magic): (&str, &[u8]) = if lower.contains("jpeg") || lower.contains("jpg") {
        ("JPEG", &[0xFF, 0xD8])
    } else if lower.contains("png") {
        ("PNG", b"\x89PNG")
    } else {
        return Err(format!("format '{format}' is not supported (jpeg or png)"));
    };
    if !data.starts_with(magic) {
        return Err(format!(
            "format '{format}', but the {} data bytes are not {name}",
            data.len()
        ));
    }
    Ok((stamp, format, data))
}

/// The pixels of a raw image as RGBA8, converted exactly as the same image read from a PNG
/// file (through the `image` crate's conversions).
fn raw_to_image(raw: &RawImage) -> Image {
    use image::{DynamicImage, ImageBuffer};
    let (w, h, bpp) = (raw.width, raw.height, raw.bytes_per_pixel);
    let mut packed = Vec::with_capacity(w as usize * h as usize * bpp);
    for row in raw.data.chunks(raw.step).take(h as usize) {
        packed.extend_from_slice(&row[..w as usize * bpp]);
    }
    let swap_rb = |px: &mut [u8]| px.swap(0, 2);
    let img = match raw.encoding {
        "rgb8" | "bgr8" => {
            if raw.encoding == "bgr8" {
                packed.chunks_exact_mut(3).for_each(swap_rb);
            }
            DynamicImage::ImageRgb8(ImageBuffer::from_raw(w, h, packed).expect("sized"))
        }
        "rgba8" | "bgra8" => {
            if raw.encoding == "bgra8" {
                packed.chunks_exact_mut(4).for_each(swap_rb);
            }
            DynamicImage::ImageRgba8(ImageBuffer::from_raw(w, h, packed).expect("sized"))
        }
        "mono16" => {
            let values = packed
                .chunks_exact(2)
                .map(|b| match raw.big_endian {
                    true => u16::from_be_bytes([b[0], b[1]]),
                    false => u16::from_le_bytes([b[0], b[1]]),
                })
                .collect();
            DynamicImage::ImageLuma16(ImageBuffer::from_raw(w, h, values).expect("sized"))
        }
        _ => DynamicImage::ImageLuma8(ImageBuffer::from_raw(w, h, packed).expect("sized")),
    };
    Image {
        width: w,
        height: h,
        // Moves the buffer of rgba8 / bgra8 images instead of copying it.
        rgba: img.into_rgba8().into_raw(),
    }
}

/// Reads an image message's header without decoding pixels: (stamp, size).
pub(super) fn image_header(kind: ImageType, bytes: &[u8]) -> CdrResult<((i32, u32), (u32, u32))> {
    match kind {
        ImageType::Raw => parse_raw(bytes).map(|(stamp, raw)| (stamp, (raw.width, raw.height))),
        ImageType::Compressed => {
            let (stamp, _, data) = parse_compressed(bytes)?;
            let size = image::ImageReader::new(std::io::Cursor::new(data))
                .with_guessed_format()
                .map_err(|e| e.to_string())?
                .into_dimensions()
                .map_err(|e| format!("cannot read the image header: {e}"))?;
            Ok((stamp, size))
        }
    }
}

/// A live image message (`posefm node`'s): header stamp and frame_id, and the pixels, checked
/// and converted as a bag's are.
pub fn image_message(kind: ImageType, bytes: &[u8]) -> CdrResult<((i32, u32), String, Image)> {
    let (stamp, frame_id) = read_header(&mut CdrReader::new(bytes)?)?;
    Ok((stamp, frame_id, decode_image(kind, bytes)?))
}

/// Decodes an image message to RGBA8.
pub(super) fn decode_image(kind: ImageType, bytes: &[u8]) -> CdrResult<Image> {
    match kind {
        ImageType::Raw => parse_raw(bytes).map(|(_, raw)| raw_to_image(&raw)),
        ImageType::Compressed => {
            let (_, _, data) = parse_compressed(bytes)?;
            decode_frame(data)
        }
    }
}

/// Parses a sensor_msgs/CameraInfo into the camera: (width, height, intrinsics).
pub fn parse_camera_info(bytes: &[u8]) -> CdrResult<(u32, u32, Intrinsics)> {
    let mut r = CdrReader::new(bytes)?;
    read_header(&mut r)?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    if width == 0 || height == 0 {
        return Err(format!(
            "a {width}x{height} camera: the calibrated image size must have pixels"
        ));
    }
    let model = r.string("distortion_model")?;
    let d = r.f64_seq("d")?;
    let k: [f64; 9] = r.f64_array("k")?;
    r.f64_array::<9>("r")?;
    r.f64_array::<12>("p")?;
    let binning = (r.u32("binning_x")?, r.u32("binning_y")?);
    let roi = [
        r.u32("roi.x_offset")?,
        r.u32("roi.y_offset")?,
        r.u32("roi.height")?,
        r.u32("roi.width")?,
    ];
    if binning.0 > 1 || binning.1 > 1 || roi != [0; 4] && roi != [0, 0, height, width] {
        return Err(format!("binning {}x{} and region of interest {roi:?} are not supported (only full images, binning 0 or 1)", binning.0, binning.1));
    }
    let coefficients = |n: usize| -> CdrResult<Vec<f64>> {
        match d.len() {
            0 => Ok(vec![0.0; n]),
            m if m == n => Ok(d.clone()),
            m => Err(format!(
                "distortion_model '{model}' has {n} coefficients, d holds {m}"
            )),
        }
    };
    let distortion = match model.as_str() {
        "" | "none" if d.iter().all(|v| *v == 0.0) => Distortion::None,
        "" | "none" => {
            return Err(format!(
                "distortion_model '{model}' names no lens model, but d holds {d:?} (plumb_bob, rational_polynomial or equidistant)"
            ))
        }
        "plumb_bob" => Distortion::RadialTangential(coefficients(5)?.try_into().expect("5")),
        "rational_polynomial" => {
            Distortion::RationalPolynomial(coefficients(8)?.try_into().expect("8"))
        }
        "equidistant" => Distortion::Equidistant(coefficients(4)?.try_into().expect("4")),
        other => {
            return Err(format!(
                "distortion_model '{other}' is not supported (plumb_bob, rational_polynomial or equidistant)"
            ))
        }
    };
    if k.iter().all(|v| *v == 0.0) {
        return Err("k is all zero: the camera is not calibrated".into());
    }
    let intrinsics = Intrinsics::new(k[0], k[4], k[2], k[5])
        .and_then(|i| i.with_distortion(distortion))
        .map_err(|e| format!("k: {e}"))?;
    Ok((width, height, intrinsics))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::bag::cdr::CdrWriter;

    fn raw_image(encoding: &str, w: u32, h: u32, step: u32, data: &[u8]) -> Vec<u8> {
        let mut c = CdrWriter::new();
        c.i32(5);
        c.u32(7);
        c.string("cam");
        c.u32(h);
        c.u32(w);
        c.string(encoding);
        c.u8(0);
        c.u32(step);
        c.bytes(data);
        c.finish()
    }

    #[test]
    fn raw_images_convert_as_files_do() {
        // 2x1 bgr8 with a padded step: blue then red.
        let msg = raw_image("bgr8", 2, 1, 8, &[255, 0, 0, 0, 0, 255, 9, 9]);
        let (stamp, raw) = parse_raw(&msg).unwrap();
        assert_eq!(stamp, (5, 7));
        assert_eq!(raw_to_image(&raw).rgba, [0, 0, 255, 255, 255, 0, 0, 255]);
        let mono16 = raw_image("mono16", 1, 1, 2, &[0xff, 0xff]);
        let (_, raw) = parse_raw(&mono16).unwrap();
        assert_eq!(raw_to_image(&raw).rgba, [255, 255, 255, 255]);
        let bad = raw_image("yuv422", 1, 1, 2, &[0, 0]);
        assert_eq!(
            parse_raw(&bad).err().unwrap(),
            "encoding 'yuv422' is not supported (rgb8, bgr8, rgba8, bgra8, mono8 or mono16)"
        );
        let short = raw_image("rgb8", 2, 2, 6, &[0; 11]);
        assert_eq!(
            parse_raw(&short).err().unwrap(),
            "data holds 11 bytes, but 2 rows of step 6 are 12 bytes"
        );
    }

    fn camera_info(model: &str, d: &[f64]) -> Vec<u8> {
        let mut c = CdrWriter::new();
        c.i32(5);
        c.u32(7);
        c.string("cam");
        c.u32(480);
        c.u32(640);
        c.string(model);
        c.u32(d.len() as u32);
        c.f64s(d);
        c.f64s(&[500.0, 0.0, 320.0, 0.0, 501.0, 240.0, 0.0, 0.0, 1.0]);
        c.f64s(&[0.0; 9 + 12]);
        // binning_x, binning_y, roi (x_offset, y_offset, height, width, do_rectify).
        (0..6).for_each(|_| c.u32(0));
        c.u8(0);
        c.finish()
    }

    #[test]
    fn camera_info_lens_models() {
        let lens = |model: &str, d: &[f64]| {
            parse_camera_info(&camera_info(model, d)).map(|c| c.2.distortion)
        };
        let d5 = [0.1, -0.2, 0.001, 0.002, 0.05];
        assert_eq!(lens("plumb_bob", &d5), Ok(Distortion::RadialTangential(d5)));
        // An empty d is an uncalibrated lens: all coefficients zero.
        assert_eq!(
            lens("plumb_bob", &[]),
            Ok(Distortion::RadialTangential([0.0; 5]))
        );
        assert_eq!(lens("", &[0.0; 5]), Ok(Distortion::None));
        assert_eq!(
            lens("", &d5),
            Err("distortion_model '' names no lens model, but d holds [0.1, -0.2, 0.001, 0.002, 0.05] (plumb_bob, rational_polynomial or equidistant)".into())
        );
        assert_eq!(
            lens("equidistant", &d5),
            Err("distortion_model 'equidistant' has 4 coefficients, d holds 5".into())
        );
        // height sits after the CDR header (4 bytes), the stamp (8) and frame_id "cam" (8).
        let mut no_size = camera_info("plumb_bob", &d5);
        no_size[20..24].copy_from_slice(&0u32.to_le_bytes());
        assert_eq!(
            parse_camera_info(&no_size).err().unwrap(),
            "a 640x0 camera: the calibrated image size must have pixels"
        );
        assert_eq!(
            lens("fisheye62", &d5),
            Err("distortion_model 'fisheye62' is not supported (plumb_bob, rational_polynomial or equidistant)".into())
        );
    }
}
