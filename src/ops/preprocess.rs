//! Image bytes to network input (shaders/preprocess.wgsl): BGR / 255, enlarged when smaller than
//! the network size, centre-cropped (spec section 2).

use std::sync::Arc;

use super::expect_shape;
use crate::error::{Error, Result};
use crate::geometry::{Distortion, Intrinsics};
use crate::gpu::{uniform, Context, Gpu, GpuTensor, Kernel, Plan, Workload};

/// Where the network's window sits in an image: enlargement s = num / den (when > 1) and the
/// top-left corner (x1, y1) of the crop in the enlarged image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Crop {
    pub src_w: u32,
    pub src_h: u32,
    pub out_w: u32,
    pub out_h: u32,
    num: u32,
    den: u32,
    /// Enlargement factor (1 when the image is large enough).
    pub scale: f64,
    pub x1: u32,
    pub y1: u32,
}

impl Crop {
    /// The published rule for an `src_w x src_h` image and an `out_w x out_h` network input.
    pub fn new(src_w: u32, src_h: u32, out_w: u32, out_h: u32) -> Result<Self> {
        if src_w == 0 || src_h == 0 {
            return Err(Error::Invalid(format!("image of size {src_w}x{src_h}")));
        }
        // s = max(out_h / src_h, out_w / src_w), compared exactly in integers.
        let (num, den) = if out_h as u64 * src_w as u64 >= out_w as u64 * src_h as u64 {
            (out_h, src_h)
        } else {
            (out_w, src_w)
        };
        let (scale, ew, eh) = if num > den {
            let s = f64::max(out_h as f64 / src_h as f64, out_w as f64 / src_w as f64);
            (
                s,
                (src_w as f64 * s + 0.5).floor() as u32,
                (src_h as f64 * s + 0.5).floor() as u32,
            )
        } else {
            (1.0, src_w, src_h)
        };
        if ew < out_w || eh < out_h {
            return Err(Error::Invalid(format!(
                "image {src_w}x{src_h} enlarged to {ew}x{eh} does not cover {out_w}x{out_h}"
            )));
        }
        Ok(Crop {
            src_w,
            src_h,
            out_w,
            out_h,
            num,
            den,
            scale,
            x1: (ew - out_w) / 2,
            y1: (eh - out_h) / 2,
        })
    }

    /// Intrinsics (fx, fy, cx, cy) of the original image, expressed in the enlarged image.
    pub fn scale_intrinsics(&self, k: [f64; 4]) -> [f64; 4] {
        k.map(|v| v * self.scale)
    }
}

/// A GPU buffer holding one decoded RGBA8 image of a fixed size.
pub struct ImageUpload {
    pub buf: Arc<wgpu::Buffer>,
    pub w: u32,
    pub h: u32,
}

impl ImageUpload {
    pub fn new(gpu: &Gpu, w: u32, h: u32) -> Result<Self> {
        let bytes = 4 * w as u64 * h as u64;
        if bytes == 0 || bytes > gpu.limits.max_storage_buffer_binding_size {
            return Err(Error::Invalid(format!(
                "image {w}x{h} does not fit the adapter's storage binding limit"
            )));
        }
        let buf = gpu.buffer(&wgpu::BufferDescriptor {
            label: Some("image"),
            size: bytes,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Ok(ImageUpload {
            buf: Arc::new(buf),
            w,
            h,
        })
    }

    /// Uploads RGBA8 pixels, row-major.
    pub fn write(&self, gpu: &Gpu, rgba: &[u8]) -> Result<()> {
        if rgba.len() as u64 != 4 * self.w as u64 * self.h as u64 {
            return Err(Error::Invalid(format!(
                "{} bytes given for a {}x{} RGBA image",
                rgba.len(),
                self.w,
                self.h
            )));
        }
        gpu.queue.write_buffer(&self.buf, 0, rgba);
        Ok(())
    }
}

uniform! {
    struct Params {
        src_w: u32,
        src_h: u32,
        x1: u32,
        y1: u32,
        out_w: u32,
        out_h: u32,
        num: u32,
        den: u32,
        enlarge: u32,
        out_off: u32,
        distort: u32,
        fx: f32,
        fy: f32,
        cx: f32,
        cy: f32,
        k1: f32,
        k2: f32,
        p1: f32,
        p2: f32,
        k3: f32,
    }
}

/// out (3 x out_h x out_w) = crop(enlarge(img)) in BGR / 255, undistorted first when `camera`
/// has distortion coefficients (intrinsics in pixels of the original image).
pub fn preprocess(
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    img: &ImageUpload,
    crop: &Crop,
    camera: Option<&Intrinsics>,
    out: &GpuTensor,
) -> Result<()> {
    if (img.w, img.h) != (crop.src_w, crop.src_h) {
        return Err(Error::Invalid(format!(
            "{label}: image is {}x{}, crop was planned for {}x{}",
            img.w, img.h, crop.src_w, crop.src_h
        )));
    }
    expect_shape(label, "output", out, 3, crop.out_h, crop.out_w)?;
    let [fx, fy, cx, cy, k1, k2, p1, p2, k3] = match camera {
        None => [0.0; 9],
        Some(k) => {
            let d = match k.distortion {
                Distortion::None => [0.0; 5],
                Distortion::RadialTangential(d) => d,
                other => {
                    return Err(Error::Invalid(format!(
                        "{label}: the {other:?} lens model is not undone on the GPU yet"
                    )))
                }
            };
            [k.fx, k.fy, k.cx, k.cy, d[0], d[1], d[2], d[3], d[4]].map(|v| v as f32)
        }
    };
    let params = Params {
        src_w: crop.src_w,
        src_h: crop.src_h,
        x1: crop.x1,
        y1: crop.y1,
        out_w: crop.out_w,
        out_h: crop.out_h,
        num: crop.num,
        den: crop.den,
        enlarge: (crop.scale > 1.0) as u32,
        out_off: out.off,
        distort: camera.is_some_and(|k| k.is_distorted()) as u32,
        fx,
        fy,
        cx,
        cy,
        k1,
        k2,
        p1,
        p2,
        k3,
    };
    let pixels = (crop.out_w * crop.out_h) as u64;
    let work = Workload::linear(Kernel::Preprocess, crop.out_w * crop.out_h).with_cost(
        0,
        0,
        4 * (img.w * img.h) as u64 + 12 * pixels,
    );
    plan.push(ctx, label, work, &params, &[&img.buf, &out.buf])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::uniform::check_layout;

    #[test]
    fn params_match_the_shader() -> std::result::Result<(), String> {
        check_layout::<Params>(Kernel::Preprocess)?;
        Ok(())
    }
}
