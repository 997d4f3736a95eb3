//! Image bytes to network input (shaders/preprocess.wgsl): BGR / 255 of the centre crop of the
//! image, enlarged first when smaller than the network size exactly as the published loader
//! does it (OpenCV's 8-bit `INTER_LINEAR` resize, spec section 2), and undistorted on the way
//! when the camera has a lens model.

mod resize;

pub use resize::intrinsics_layer;

use std::sync::Arc;

use super::expect_shape;
use crate::error::{Error, Result};
use crate::geometry::{Distortion, Intrinsics};
use crate::gpu::{uniform, Context, Gpu, GpuTensor, Kernel, Plan, Workload};

/// OpenCV's fixed-point weight scale in its 8-bit resize (`INTER_RESIZE_COEF_BITS` = 11).
const FIXED_ONE: f32 = 2048.0;

/// Where the network's window sits in an image: the enlarged size (the image's own size when it
/// is large enough) and the top-left corner (x1, y1) of the crop in the enlarged image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Crop {
    pub src_w: u32,
    pub src_h: u32,
    pub out_w: u32,
    pub out_h: u32,
    pub enlarged_w: u32,
    pub enlarged_h: u32,
    /// Enlargement factor s (1 when the image is large enough).
    pub scale: f64,
    pub x1: u32,
    pub y1: u32,
}

/// One output column (or row) of OpenCV's `INTER_LINEAR` resize, in cv::resize's own
/// arithmetic: (`i0`, `i1`) are the two source pixels it reads and `frac` the weight of `i1`
/// (the weight of `i0` is `1 - frac`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearTap {
    pub i0: u32,
    pub i1: u32,
    pub frac: f32,
}

impl LinearTap {
    /// The 11-bit weights of `i0` and `i1` in OpenCV's 8-bit resize (rounded half to even).
    pub fn fixed_weights(&self) -> (i32, i32) {
        (
            ((1.0 - self.frac) * FIXED_ONE).round_ties_even() as i32,
            (self.frac * FIXED_ONE).round_ties_even() as i32,
        )
    }
}

/// The taps of outputs `range` of a resize from `n_in` to `n_out` pixels along one axis. OpenCV
/// zeroes the fraction of columns past either edge but not of rows (only their indices clamp),
/// which is `zero_edge_fraction`.
fn linear_taps(
    n_in: u32,
    n_out: u32,
    range: std::ops::Range<u32>,
    zero_edge_fraction: bool,
) -> Vec<LinearTap> {
    let scale = cv_resize_scale(n_in, n_out);
    let last = n_in as i64 - 1;
    range
        .map(|d| {
            // f32, as in cv::resize's 8-bit path.
            let pos = ((d as f64 + 0.5) * scale - 0.5) as f32;
            let mut s = pos.floor() as i64;
            let mut frac = pos - pos.floor();
            if zero_edge_fraction && s < 0 {
                (s, frac) = (0, 0.0);
            }
            if zero_edge_fraction && s >= last {
                (s, frac) = (last, 0.0);
            }
            LinearTap {
                i0: s.clamp(0, last) as u32,
                i1: (s + 1).clamp(0, last) as u32,
                frac,
            }
        })
        .collect()
}

/// cv::resize's source step per output pixel: 1 / inv_scale with inv_scale = n_out / n_in,
/// both in f64 (not n_in / n_out, which rounds differently).
fn cv_resize_scale(n_in: u32, n_out: u32) -> f64 {
    1.0 / (n_out as f64 / n_in as f64)
}

impl Crop {
    /// The published rule for an `src_w x src_h` image and an `out_w x out_h` network input:
    /// s = max(out_h / src_h, out_w / src_w), applied only when > 1, to round(src s).
    pub fn new(src_w: u32, src_h: u32, out_w: u32, out_h: u32) -> Result<Self> {
        if src_w == 0 || src_h == 0 {
            return Err(Error::Invalid(format!("image of size {src_w}x{src_h}")));
        }
        let s = f64::max(out_h as f64 / src_h as f64, out_w as f64 / src_w as f64);
        let (scale, ew, eh) = if s > 1.0 {
            let round = |n: u32| (n as f64 * s + 0.5).floor() as u32;
            (s, round(src_w), round(src_h))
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
            enlarged_w: ew,
            enlarged_h: eh,
            scale,
            x1: (ew - out_w) / 2,
            y1: (eh - out_h) / 2,
        })
    }

    /// The taps of the crop's columns (the identity without enlargement).
    pub fn column_taps(&self) -> Vec<LinearTap> {
        linear_taps(
            self.src_w,
            self.enlarged_w,
            self.x1..self.x1 + self.out_w,
            true,
        )
    }

    /// The taps of the crop's rows.
    pub fn row_taps(&self) -> Vec<LinearTap> {
        linear_taps(
            self.src_h,
            self.enlarged_h,
            self.y1..self.y1 + self.out_h,
            false,
        )
    }
}

/// A lens model undone while preprocessing: the camera the images were taken with, and the
/// pinhole camera the network sees instead (same image size; pixels of the original image).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Undistort {
    pub lens: Intrinsics,
    pub pinhole: Intrinsics,
}

impl Undistort {
    /// What undoes `lens` for images `width` pixels wide: `None` when it has no distortion. The
    /// pinhole keeps the lens's focal lengths and centre, unless `fov_deg` gives its horizontal
    /// field of view across the image width: fx' = width / (2 tan(fov / 2)), fy' = fx' fy / fx,
    /// same centre.
    pub fn new(lens: &Intrinsics, width: u32, fov_deg: Option<f64>) -> Result<Option<Self>> {
        if let Some(fov) = fov_deg {
            if !(fov > 0.0 && fov < 180.0) {
                return Err(Error::Invalid(format!(
                    "undistortion field of view {fov} degrees: it must lie strictly between 0 and 180"
                )));
            }
            if !lens.is_distorted() {
                return Err(Error::Invalid(format!(
                    "undistortion field of view {fov} degrees given, but the camera has no distortion coefficients to undo"
                )));
            }
        }
        if !lens.is_distorted() {
            return Ok(None);
        }
        let pinhole = match fov_deg {
            None => Intrinsics::new(lens.fx, lens.fy, lens.cx, lens.cy)?,
            Some(fov) => {
                let fx = width as f64 / (2.0 * (fov.to_radians() / 2.0).tan());
                Intrinsics::new(fx, fx * lens.fy / lens.fx, lens.cx, lens.cy)?
            }
        };
        Ok(Some(Undistort {
            lens: *lens,
            pinhole,
        }))
    }

    /// Where each crop pixel (row-major) samples the source image: the crop pixel's position
    /// in the undistorted image (cv::resize's (d + 0.5) W / W' - 0.5 when enlarging), through
    /// the pinhole camera and the lens model to the source, in f64 and then rounded to f32, as
    /// OpenCV's `initUndistortRectifyMap` and `fisheye::initUndistortRectifyMap` build their
    /// CV_32FC1 maps. Built once per camera; f32 on the GPU placed fisheye samples 1.5e-5 px
    /// off (measured and dropped, ARCHITECTURE.md).
    pub fn positions(&self, crop: &Crop) -> Vec<[f32; 2]> {
        let (lens, pin) = (&self.lens, &self.pinhole);
        // cv::resize's scale and offset along each axis: source = a * d + b.
        let axis = |n_in: u32, n_out: u32, first: u32| {
            let a = cv_resize_scale(n_in, n_out);
            (a, 0.5 * a - 0.5 + a * first as f64)
        };
        let (ax, bx) = axis(crop.src_w, crop.enlarged_w, crop.x1);
        let (ay, by) = axis(crop.src_h, crop.enlarged_h, crop.y1);
        let distort = |x: f64, y: f64| -> (f64, f64) {
            match lens.distortion {
                Distortion::None => (x, y),
                Distortion::RadialTangential([k1, k2, p1, p2, k3]) => {
                    rational(x, y, [k1, k2, p1, p2, k3, 0.0, 0.0, 0.0])
                }
                Distortion::RationalPolynomial(d) => rational(x, y, d),
                Distortion::Equidistant([k1, k2, k3, k4]) => {
                    let r = (x * x + y * y).sqrt();
                    let theta = r.atan();
                    let (t2, t4) = (theta * theta, theta.powi(4));
                    let theta_d = theta * (1.0 + k1 * t2 + k2 * t4 + k3 * t4 * t2 + k4 * t4 * t4);
                    let scale = if r == 0.0 { 1.0 } else { theta_d / r };
                    (x * scale, y * scale)
                }
            }
        };
        let mut out = Vec::with_capacity((crop.out_w * crop.out_h) as usize);
        for i in 0..crop.out_h {
            let y = (ay * i as f64 + by - pin.cy) / pin.fy;
            for j in 0..crop.out_w {
                let x = (ax * j as f64 + bx - pin.cx) / pin.fx;
                let (xd, yd) = distort(x, y);
                out.push([
                    (lens.fx * xd + lens.cx) as f32,
                    (lens.fy * yd + lens.cy) as f32,
                ]);
            }
        }
        out
    }

    /// The pinhole camera the network sees for `camera`: the undistorted camera, or `camera`
    /// itself when it has no distortion.
    pub fn network_camera(
        camera: &Intrinsics,
        width: u32,
        fov_deg: Option<f64>,
    ) -> Result<Intrinsics> {
        Ok(match Undistort::new(camera, width, fov_deg)? {
            Some(u) => u.pinhole,
            None => Intrinsics {
                distortion: Distortion::None,
                ..*camera
            },
        })
    }
}

/// OpenCV's rational model at normalised coordinates (radial-tangential is k4 = k5 = k6 = 0):
/// `d` = k1 k2 p1 p2 k3 k4 k5 k6.
fn rational(x: f64, y: f64, d: [f64; 8]) -> (f64, f64) {
    let [k1, k2, p1, p2, k3, k4, k5, k6] = d;
    let (x2, y2) = (x * x, y * y);
    let r2 = x2 + y2;
    let xy2 = 2.0 * x * y;
    let kr = (1.0 + ((k3 * r2 + k2) * r2 + k1) * r2) / (1.0 + ((k6 * r2 + k5) * r2 + k4) * r2);
    (
        x * kr + p1 * xy2 + p2 * (r2 + 2.0 * x2),
        y * kr + p1 * (r2 + 2.0 * y2) + p2 * xy2,
    )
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
        out_w: u32,
        out_h: u32,
        out_off: u32,
    }
}

/// The shader's `Tap` records: the crop's columns, then its rows.
fn tap_words(crop: &Crop) -> Vec<u32> {
    let taps = crop.column_taps().into_iter().chain(crop.row_taps());
    taps.flat_map(|t| {
        let (w0, w1) = t.fixed_weights();
        [t.i0, t.i1, w0 as u32, w1 as u32]
    })
    .collect()
}

/// An undistortion's sampling positions for one crop, on the GPU: built once per camera and
/// image size, read by every frame's preprocessing (both upload slots share it).
pub struct LensMap {
    pub undistort: Undistort,
    pub crop: Crop,
    positions: wgpu::Buffer,
}

impl LensMap {
    pub fn new(gpu: &Gpu, undistort: &Undistort, crop: &Crop) -> Self {
        let words: Vec<f32> = undistort.positions(crop).into_iter().flatten().collect();
        let positions = gpu.buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("undistortion map"),
            contents: bytemuck::cast_slice(&words),
            usage: wgpu::BufferUsages::STORAGE,
        });
        LensMap {
            undistort: *undistort,
            crop: *crop,
            positions,
        }
    }
}

/// out (3 x out_h x out_w) = crop(enlarge(img)) in BGR / 255 (shaders/preprocess.wgsl), or,
/// with `lens`, the crop of the enlarged undistorted image, sampled from `img` in one bilinear
/// pass at the map's positions (shaders/undistort.wgsl).
pub fn preprocess(
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    img: &ImageUpload,
    crop: &Crop,
    lens: Option<&LensMap>,
    out: &GpuTensor,
) -> Result<()> {
    if (img.w, img.h) != (crop.src_w, crop.src_h) {
        return Err(Error::Invalid(format!(
            "{label}: image is {}x{}, crop was planned for {}x{}",
            img.w, img.h, crop.src_w, crop.src_h
        )));
    }
    if lens.is_some_and(|m| m.crop != *crop) {
        return Err(Error::Invalid(format!(
            "{label}: the undistortion map was built for another crop"
        )));
    }
    expect_shape(label, "output", out, 3, crop.out_h, crop.out_w)?;
    let params = Params {
        src_w: crop.src_w,
        src_h: crop.src_h,
        out_w: crop.out_w,
        out_h: crop.out_h,
        out_off: out.off,
    };
    let pixels = (crop.out_w * crop.out_h) as u64;
    let image_bytes = 4 * (img.w * img.h) as u64;
    match lens {
        None => {
            let taps = ctx.gpu.buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("preprocess taps"),
                contents: bytemuck::cast_slice(&tap_words(crop)),
                usage: wgpu::BufferUsages::STORAGE,
            });
            let work = Workload::linear(Kernel::Preprocess, pixels as u32).with_cost(
                0,
                0,
                image_bytes + 12 * pixels,
            );
            plan.push(ctx, label, work, &params, &[&img.buf, &taps, &out.buf])
        }
        Some(map) => {
            let work = Workload::linear(Kernel::Undistort, pixels as u32).with_cost(
                0,
                0,
                image_bytes + 20 * pixels,
            );
            plan.push(
                ctx,
                label,
                work,
                &params,
                &[&img.buf, &map.positions, &out.buf],
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::uniform::check_layout;

    #[test]
    fn params_match_the_shaders() -> std::result::Result<(), String> {
        check_layout::<Params>(Kernel::Preprocess)?;
        check_layout::<Params>(Kernel::Undistort)?;
        Ok(())
    }

    fn fisheye() -> Intrinsics {
        Intrinsics::new(300.0, 310.0, 322.0, 241.0)
            .and_then(|k| k.with_distortion(Distortion::Equidistant([0.1, -0.02, 0.0, 0.0])))
            .expect("valid camera")
    }

    #[test]
    fn undistorted_camera_keeps_the_lens_matrix_or_takes_the_field_of_view() -> Result<()> {
        let lens = fisheye();
        let same = Undistort::network_camera(&lens, 640, None)?;
        assert_eq!(
            (same.fx, same.fy, same.cx, same.cy),
            (300.0, 310.0, 322.0, 241.0)
        );
        assert!(!same.is_distorted());
        // 90 degrees across 640 pixels: fx' = 320; fy' keeps the aspect fy / fx.
        let wide = Undistort::network_camera(&lens, 640, Some(90.0))?;
        assert!((wide.fx - 320.0).abs() < 1e-9 && (wide.fy - 320.0 * 310.0 / 300.0).abs() < 1e-9);
        assert_eq!((wide.cx, wide.cy), (322.0, 241.0));
        let pinhole = Intrinsics::new(300.0, 310.0, 322.0, 241.0)?;
        assert_eq!(Undistort::new(&pinhole, 640, None)?, None);
        assert_eq!(Undistort::network_camera(&pinhole, 640, None)?, pinhole);
        Ok(())
    }

    #[test]
    fn bad_fields_of_view_are_refused_by_name() {
        let message = |camera: &Intrinsics, fov: f64| match Undistort::new(camera, 640, Some(fov)) {
            Err(e) => e.to_string(),
            Ok(u) => panic!("{fov} degrees accepted: {u:?}"),
        };
        for fov in [0.0, 180.0, -5.0, f64::NAN] {
            assert!(
                message(&fisheye(), fov).contains("strictly between 0 and 180"),
                "{fov}"
            );
        }
        let pinhole = Intrinsics::new(300.0, 310.0, 322.0, 241.0).expect("valid camera");
        assert!(message(&pinhole, 90.0).contains("no distortion coefficients"));
    }

    #[test]
    fn taps_without_enlargement_are_the_identity() -> Result<()> {
        let crop = Crop::new(700, 500, 640, 448)?;
        let cols = crop.column_taps();
        assert_eq!((cols.len(), crop.x1, crop.y1), (640, 30, 26));
        for (j, t) in cols.iter().enumerate() {
            assert_eq!((t.i0, t.fixed_weights().1), ((j + 30) as u32, 0));
        }
        Ok(())
    }
}
