//! The formats `--calib` reads, what a file of them gives ([`CameraFile`]), and one reader per
//! structured format, each from the YAML or XML tree: OpenCV FileStorage, ROS camera_info,
//! Kalibr camchains and EuRoC's sensor.yaml. Every error names
//! the file, the line, the format and the field.

use glam::{DMat3, DVec3};

use super::tree::{Node, Value};
use super::EurocCamera;
use crate::error::{Error, Result};
use crate::geometry::{Distortion, Intrinsics, Pose};

/// The formats `--calib` reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CalibFormat {
    OneLine,
    KittiCalib,
    EurocSensor,
    OpenCvYaml,
    OpenCvXml,
    RosCameraInfo,
    KalibrCamchain,
}

impl CalibFormat {
    pub fn name(self) -> &'static str {
        match self {
            CalibFormat::OneLine => "one-line calibration",
            CalibFormat::KittiCalib => "KITTI calib.txt",
            CalibFormat::EurocSensor => "EuRoC sensor.yaml",
            CalibFormat::OpenCvYaml => "OpenCV FileStorage YAML",
            CalibFormat::OpenCvXml => "OpenCV FileStorage XML",
            CalibFormat::RosCameraInfo => "ROS camera_info YAML",
            CalibFormat::KalibrCamchain => "Kalibr camchain YAML",
        }
    }
}

/// Every format `--calib` reads, for messages.
pub const FORMATS: &str = "one line `fx fy cx cy [k1 k2 p1 p2 [k3]]`, KITTI calib.txt (P2), EuRoC sensor.yaml, OpenCV FileStorage YAML or XML (camera_matrix, distortion_coefficients), ROS camera_info YAML (camera_calibration's output) and Kalibr camchain YAML (cam0, cam1, ...)";

/// The image size a calibration was made at, as its file states it.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibratedSize {
    pub width: u32,
    pub height: u32,
    /// The file and the fields that state it, for messages.
    pub source: String,
}

impl CalibratedSize {
    /// The intrinsics for frames of `frame` (width, height): unchanged at the stated size;
    /// scaled per axis when the aspect ratio is the same to within a pixel; else an error
    /// with both sizes. Pixel centres sit at integer coordinates (OpenCV's convention, and
    /// the one of a half-pixel resize), so c' = (c + 1/2) s - 1/2; the lens coefficients act
    /// on normalised coordinates and stay.
    pub fn adapt(&self, k: Intrinsics, frame: (u32, u32)) -> Result<Intrinsics> {
        let (w, h) = (frame.0 as f64, frame.1 as f64);
        let (cw, ch) = (self.width as f64, self.height as f64);
        if frame == (self.width, self.height) {
            return Ok(k);
        }
        let (sx, sy) = (w / cw, h / ch);
        if (cw * sy - w).abs() > 1.0 || (ch * sx - h).abs() > 1.0 {
            return Err(Error::Invalid(format!(
                "{} states {}x{} but the frames are {}x{}: another aspect ratio, so the intrinsics cannot be scaled to the frames",
                self.source, self.width, self.height, frame.0, frame.1
            )));
        }
        let scaled = Intrinsics::new(
            k.fx * sx,
            k.fy * sy,
            (k.cx + 0.5) * sx - 0.5,
            (k.cy + 0.5) * sy - 0.5,
        )?;
        scaled.with_distortion(k.distortion)
    }
}

/// What a calibration file says about the camera.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraFile {
    pub format: CalibFormat,
    pub intrinsics: Intrinsics,
    /// The image size the calibration was made at, when the file states one.
    pub size: Option<CalibratedSize>,
}

impl CameraFile {
    /// What was read, as the run's note says it: `Kalibr camchain YAML: fx=.. fy=.. cx=.. cy=..,
    /// equidistant [..], calibrated at 848x800`.
    pub fn describe(&self) -> String {
        let k = &self.intrinsics;
        let mut s = format!(
            "{}: fx={} fy={} cx={} cy={}",
            self.format.name(),
            k.fx,
            k.fy,
            k.cx,
            k.cy
        );
        if k.distortion != Distortion::None {
            s.push_str(&format!(", {}", k.distortion));
        }
        if let Some(size) = &self.size {
            s.push_str(&format!(", calibrated at {}x{}", size.width, size.height));
        }
        s
    }
}

/// Errors of one format: `origin[:line]: FORMAT: field: message`.
struct Fields<'a> {
    origin: &'a str,
    format: CalibFormat,
}

impl Fields<'_> {
    fn bad(&self, node: &Node, field: &str, msg: &str) -> Error {
        let (origin, format) = (self.origin, self.format.name());
        Error::Invalid(format!("{origin}:{}: {format}: {field}: {msg}", node.line))
    }

    fn missing(&self, field: &str) -> Error {
        let (origin, format) = (self.origin, self.format.name());
        Error::Invalid(format!("{origin}: {format}: no {field}"))
    }

    fn need<'n>(&self, parent: &'n Node, key: &str, field: &str) -> Result<&'n Node> {
        parent.get(key).ok_or_else(|| self.missing(field))
    }

    fn numbers(&self, node: &Node, field: &str) -> Result<Vec<f64>> {
        node.numbers(&format!("{}: {field}", self.format.name()), self.origin)
    }

    fn count(&self, node: &Node, field: &str, n: usize, what: &str) -> Result<Vec<f64>> {
        let v = self.numbers(node, field)?;
        match v.len() == n {
            true => Ok(v),
            false => Err(self.bad(
                node,
                field,
                &format!("expected {n} values ({what}), got {}", v.len()),
            )),
        }
    }

    fn whole(&self, node: &Node, field: &str) -> Result<u32> {
        let text = node.scalar().unwrap_or("");
        text.parse::<u32>().ok().filter(|v| *v > 0).ok_or_else(|| {
            self.bad(
                node,
                field,
                &format!("'{text}' is not a positive whole number of pixels"),
            )
        })
    }

    /// fx, fy, cx, cy of a row-major 3x3 camera matrix [fx 0 cx; 0 fy cy; 0 0 1].
    fn camera_matrix(&self, node: &Node, k: &[f64], field: &str) -> Result<Intrinsics> {
        if k[1] != 0.0 || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
            return Err(self.bad(
                node,
                field,
                &format!(
                    "[{}] is not a pinhole camera matrix [fx 0 cx, 0 fy cy, 0 0 1] (no skew)",
                    join(k)
                ),
            ));
        }
        Intrinsics::new(k[0], k[4], k[2], k[5]).map_err(|e| self.bad(node, field, &e.to_string()))
    }

    /// The lens model named by `model` (a ROS, Kalibr or OpenCV name; `model_field` in errors)
    /// with the coefficients `d` of `node` (`field`).
    fn lens(
        &self,
        model: (&Node, &str),
        node: &Node,
        field: &str,
        d: &[f64],
    ) -> Result<Distortion> {
        let (model_node, model_field) = model;
        let model = model_node.scalar().unwrap_or("");
        let count = |allowed: &[usize], what: &str| match allowed.contains(&d.len()) {
            true => Ok(()),
            false => Err(self.bad(
                node,
                field,
                &format!(
                    "distortion model {model} takes {what}, got {} values",
                    d.len()
                ),
            )),
        };
        let lens = match model {
            "plumb_bob" | "radtan" | "radial-tangential" => {
                count(&[4, 5], "k1 k2 p1 p2 [k3] (4 or 5 values)")?;
                Distortion::RadialTangential([
                    d[0],
                    d[1],
                    d[2],
                    d[3],
                    d.get(4).copied().unwrap_or(0.0),
                ])
            }
            "rational_polynomial" => {
                count(&[8], "k1 k2 p1 p2 k3 k4 k5 k6 (8 values)")?;
                Distortion::RationalPolynomial(d.try_into().expect("8 values"))
            }
            "equidistant" | "fisheye" => {
                count(&[4], "k1 k2 k3 k4 (4 values)")?;
                Distortion::Equidistant(d.try_into().expect("4 values"))
            }
            "none" => {
                count(&[0], "no coefficients")?;
                Distortion::None
            }
            other => {
                let known = match self.format {
                    CalibFormat::KalibrCamchain => "radtan, equidistant, none",
                    CalibFormat::EurocSensor => "radial-tangential, equidistant",
                    _ => "plumb_bob, rational_polynomial, equidistant",
                };
                return Err(self.bad(
                    model_node,
                    model_field,
                    &format!("unknown model '{other}' (posefm reads {known})"),
                ));
            }
        };
        Ok(match d.iter().all(|v| *v == 0.0) {
            true => Distortion::None,
            false => lens,
        })
    }

    /// `image_width` and `image_height`, both or neither.
    fn size(&self, root: &Node) -> Result<Option<CalibratedSize>> {
        match (root.get("image_width"), root.get("image_height")) {
            (None, None) => Ok(None),
            (Some(w), Some(h)) => Ok(Some(CalibratedSize {
                width: self.whole(w, "image_width")?,
                height: self.whole(h, "image_height")?,
                source: format!(
                    "{} ({} image_width/image_height)",
                    self.origin,
                    self.format.name()
                ),
            })),
            (Some(_), None) => Err(self.missing("image_height")),
            (None, Some(_)) => Err(self.missing("image_width")),
        }
    }

    /// The pinhole camera of a Kalibr camera map (`cam`, its fields named `prefix` + key):
    /// `camera_model: pinhole` (which EuRoC's sensor.yaml may leave out: `model_required`)
    /// and `intrinsics: [fu, fv, pu, pv]`.
    fn kalibr_pinhole(&self, cam: &Node, prefix: &str, model_required: bool) -> Result<Intrinsics> {
        let field = |key: &str| format!("{prefix}{key}");
        match cam.get("camera_model") {
            None if model_required => return Err(self.missing(&field("camera_model"))),
            Some(model) if model.scalar() != Some("pinhole") => {
                let m = model.scalar().unwrap_or("");
                return Err(self.bad(
                    model,
                    &field("camera_model"),
                    &format!("'{m}' is not supported (posefm reads pinhole cameras)"),
                ));
            }
            _ => {}
        }
        let kn = self.need(cam, "intrinsics", &field("intrinsics"))?;
        let k = self.count(kn, &field("intrinsics"), 4, "fu fv pu pv")?;
        Intrinsics::new(k[0], k[1], k[2], k[3])
            .map_err(|e| self.bad(kn, &field("intrinsics"), &e.to_string()))
    }

    /// A `resolution: [width, height]` list in whole pixels (Kalibr's and EuRoC's).
    fn resolution(&self, node: &Node, field: &str) -> Result<(u32, u32)> {
        let r = self.count(node, field, 2, "width height")?;
        if r.iter()
            .any(|v| *v < 1.0 || v.fract() != 0.0 || *v > u32::MAX as f64)
        {
            return Err(self.bad(
                node,
                field,
                &format!("[{}] is not a width and height in whole pixels", join(&r)),
            ));
        }
        Ok((r[0] as u32, r[1] as u32))
    }

    fn with_lens(&self, node: &Node, k: Intrinsics, lens: Distortion) -> Result<Intrinsics> {
        k.with_distortion(lens)
            .map_err(|e| self.bad(node, "distortion_coefficients", &e.to_string()))
    }
}

fn join(v: &[f64]) -> String {
    v.iter()
        .map(|x| x.to_string())
        .collect::<Vec<_>>()
        .join(" ")
}

/// An `!!opencv-matrix` (rows, cols, dt, data): its values, checked against rows x cols.
fn opencv_matrix(f: &Fields, node: &Node, field: &str) -> Result<Vec<f64>> {
    let rows = f.whole(
        f.need(node, "rows", &format!("{field}.rows"))?,
        &format!("{field}.rows"),
    )?;
    let cols = f.whole(
        f.need(node, "cols", &format!("{field}.cols"))?,
        &format!("{field}.cols"),
    )?;
    let data = f.need(node, "data", &format!("{field}.data"))?;
    let v = f.numbers(data, &format!("{field}.data"))?;
    let n = rows as usize * cols as usize;
    match v.len() == n {
        true => Ok(v),
        false => Err(f.bad(
            data,
            &format!("{field}.data"),
            &format!(
                "rows x cols = {rows} x {cols} needs {n} values, got {}",
                v.len()
            ),
        )),
    }
}

/// OpenCV FileStorage (calibrateCamera samples): `camera_matrix` and `distortion_coefficients`
/// as opencv-matrix, optional `image_width`/`image_height`; the lens model from the number of
/// coefficients (4 or 5 radial-tangential, 8 rational polynomial; 12 or 14 when the thin
/// prism and tilt terms are zero), or from a `distortion_model` entry where the file has one
/// (cv::fisheye's 4 coefficients need `distortion_model: equidistant` or `fisheye`).
pub(super) fn opencv(root: &Node, format: CalibFormat, origin: &str) -> Result<CameraFile> {
    let f = Fields { origin, format };
    let km = f.need(root, "camera_matrix", "camera_matrix")?;
    let k = opencv_matrix(&f, km, "camera_matrix")?;
    if k.len() != 9 {
        return Err(f.bad(
            km,
            "camera_matrix",
            &format!("expected a 3 x 3 matrix, got {} values", k.len()),
        ));
    }
    let mut intrinsics = f.camera_matrix(km, &k, "camera_matrix")?;
    if let Some(dm) = root.get("distortion_coefficients") {
        let d = opencv_matrix(&f, dm, "distortion_coefficients")?;
        let model_node = root.get("distortion_model");
        // OpenCV writes 12 or 14 coefficients when asked for thin prism or tilt terms: zero
        // ones are the 8-coefficient model, others are refused.
        let zero_tail = matches!(d.len(), 12 | 14) && d[8..].iter().all(|v| *v == 0.0);
        let rational = model_node.is_none_or(|m| m.scalar() == Some("rational_polynomial"));
        let d = if zero_tail && rational {
            &d[..8]
        } else {
            &d[..]
        };
        // Without a distortion_model entry the count names the model.
        let named;
        let model_node = match model_node {
            Some(m) => m,
            None => {
                let name = match d.len() {
                    4 | 5 => "plumb_bob",
                    8 => "rational_polynomial",
                    n => {
                        return Err(f.bad(dm, "distortion_coefficients", &format!("{n} coefficients: posefm reads 4 or 5 (k1 k2 p1 p2 [k3]), 8 (k1 k2 p1 p2 k3 k4 k5 k6), or 12 or 14 whose thin prism and tilt terms are zero")))
                    }
                };
                named = Node {
                    value: Value::Scalar(name.into()),
                    line: dm.line,
                    tag: None,
                };
                &named
            }
        };
        let model = (model_node, "distortion_model");
        let lens = f.lens(model, dm, "distortion_coefficients", d)?;
        intrinsics = f.with_lens(dm, intrinsics, lens)?;
    }
    Ok(CameraFile {
        format,
        intrinsics,
        size: f.size(root)?,
    })
}

/// ROS camera_info YAML as camera_calibration writes it: `image_width`, `image_height`,
/// `camera_matrix: {rows, cols, data}`, `distortion_model`, `distortion_coefficients: {data}`.
pub(super) fn ros_camera_info(root: &Node, origin: &str) -> Result<CameraFile> {
    let f = Fields {
        origin,
        format: CalibFormat::RosCameraInfo,
    };
    // camera_calibration always writes the size.
    let size = Some(f.size(root)?.ok_or_else(|| f.missing("image_width"))?);
    let km = f.need(root, "camera_matrix", "camera_matrix")?;
    let kd = f.need(km, "data", "camera_matrix.data")?;
    let k = f.count(kd, "camera_matrix.data", 9, "3 x 3, row-major")?;
    let mut intrinsics = f.camera_matrix(kd, &k, "camera_matrix.data")?;
    if let Some(dm) = root.get("distortion_coefficients") {
        let dd = f.need(dm, "data", "distortion_coefficients.data")?;
        let d = f.numbers(dd, "distortion_coefficients.data")?;
        // An empty list is an uncalibrated lens, whatever the model says.
        if !d.is_empty() {
            let model = f.need(root, "distortion_model", "distortion_model")?;
            let field = "distortion_coefficients.data";
            let lens = f.lens((model, "distortion_model"), dd, field, &d)?;
            intrinsics = f.with_lens(dd, intrinsics, lens)?;
        }
    }
    Ok(CameraFile {
        format: f.format,
        intrinsics,
        size,
    })
}

/// The `camN` entries of a Kalibr camchain, in file order.
pub(super) fn kalibr_cameras(root: &Node) -> Vec<(&str, &Node)> {
    let is_cam = |k: &str| {
        k.strip_prefix("cam")
            .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
    };
    match &root.value {
        Value::Map(entries) => entries
            .iter()
            .filter(|(k, _)| is_cam(k))
            .map(|(k, n)| (k.as_str(), n))
            .collect(),
        _ => Vec::new(),
    }
}

/// One camera of a Kalibr camchain: `camera_model: pinhole`, `intrinsics: [fu, fv, pu, pv]`,
/// `distortion_model` radtan / equidistant / none, `distortion_coeffs`, `resolution: [w, h]`.
pub(super) fn kalibr(
    cams: &[(&str, &Node)],
    origin: &str,
    camera: Option<&str>,
) -> Result<CameraFile> {
    let names: Vec<&str> = cams.iter().map(|(k, _)| *k).collect();
    let (name, cam) = match camera {
        Some(want) => *cams.iter().find(|(k, _)| *k == want).ok_or_else(|| {
            Error::Invalid(format!(
                "--camera {want}: {origin} has {}",
                names.join(", ")
            ))
        })?,
        None if cams.len() == 1 => cams[0],
        None => {
            return Err(Error::Invalid(format!(
                "{origin}: a Kalibr camchain with {} cameras ({}): choose one with --camera",
                cams.len(),
                names.join(", ")
            )))
        }
    };
    let f = Fields {
        origin,
        format: CalibFormat::KalibrCamchain,
    };
    let field = |key: &str| format!("{name}.{key}");
    let intrinsics = f.kalibr_pinhole(cam, &format!("{name}."), true)?;
    let dist = f.need(cam, "distortion_model", &field("distortion_model"))?;
    let coeffs_node = cam.get("distortion_coeffs");
    let coeffs = match coeffs_node {
        Some(n) => f.numbers(n, &field("distortion_coeffs"))?,
        None if dist.scalar() == Some("none") => Vec::new(),
        None => return Err(f.missing(&field("distortion_coeffs"))),
    };
    let dn = coeffs_node.unwrap_or(dist);
    let model_field = field("distortion_model");
    let lens = f.lens(
        (dist, &model_field),
        dn,
        &field("distortion_coeffs"),
        &coeffs,
    )?;
    let rn = f.need(cam, "resolution", &field("resolution"))?;
    let (width, height) = f.resolution(rn, &field("resolution"))?;
    Ok(CameraFile {
        format: f.format,
        intrinsics: f.with_lens(dn, intrinsics, lens)?,
        size: Some(CalibratedSize {
            width,
            height,
            source: format!("{origin} (Kalibr camchain {name}.resolution)"),
        }),
    })
}

/// EuRoC's mav0/cam0/sensor.yaml: a Kalibr camera at the top level (`camera_model: pinhole`,
/// `intrinsics: [fu, fv, cu, cv]`, `distortion_model` radial-tangential or equidistant, as
/// TUM-VI's EuRoC-layout sequences have it, `distortion_coefficients`, `resolution`), and the
/// camera's pose in the body frame, `T_BS: {rows: 4, cols: 4, data: [16 values, row-major]}`.
pub(super) fn euroc_sensor(root: &Node, origin: &str) -> Result<EurocCamera> {
    let f = Fields {
        origin,
        format: CalibFormat::EurocSensor,
    };
    let mut intrinsics = f.kalibr_pinhole(root, "", false)?;
    if let Some(dn) = root.get("distortion_coefficients") {
        let d = f.numbers(dn, "distortion_coefficients")?;
        // EuRoC's own files always name the model; radial-tangential is what they name.
        let named = Node {
            value: Value::Scalar("radial-tangential".into()),
            line: dn.line,
            tag: None,
        };
        let model = root.get("distortion_model").unwrap_or(&named);
        let lens = f.lens(
            (model, "distortion_model"),
            dn,
            "distortion_coefficients",
            &d,
        )?;
        intrinsics = f.with_lens(dn, intrinsics, lens)?;
    }
    let tn = f.need(root, "T_BS", "T_BS (the camera's pose in the body frame)")?;
    let dn = f.need(tn, "data", "T_BS.data")?;
    let m = f.count(dn, "T_BS.data", 16, "a 4 x 4 matrix, row-major")?;
    let t_bs = Pose {
        r: DMat3::from_cols_array(&[m[0], m[4], m[8], m[1], m[5], m[9], m[2], m[6], m[10]]),
        t: DVec3::new(m[3], m[7], m[11]),
    };
    let resolution = match root.get("resolution") {
        Some(rn) => Some(f.resolution(rn, "resolution")?),
        None => None,
    };
    Ok(EurocCamera {
        intrinsics,
        t_bs,
        resolution,
    })
}
