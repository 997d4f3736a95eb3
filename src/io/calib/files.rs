//! `--calib FILE` in any of the formats calibration tools write, told apart by content: the
//! one-line format, KITTI's calib.txt, EuRoC's sensor.yaml, OpenCV FileStorage YAML and XML,
//! ROS camera_info YAML (camera_calibration) and Kalibr camchain YAML.

use std::path::Path;

use super::formats::{
    euroc_sensor, kalibr, kalibr_cameras, opencv, ros_camera_info, CalibFormat, CalibratedSize,
    CameraFile, FORMATS,
};
use super::tree::{Node, Value};
use super::{parse_calib, parse_kitti_p2, xml, yaml};
use crate::error::{Error, Result};
use crate::io::trajectory::data_lines;

/// Reads a calibration file of any format `--calib` takes (see [`parse_camera_file`]).
pub fn load_camera_file(path: &Path, camera: Option<&str>) -> Result<CameraFile> {
    let text = crate::io::read_text(path)?;
    parse_camera_file(&text, &path.display().to_string(), camera)
}

/// Parses a calibration file, its format told from its content; `camera` picks one camera
/// of a Kalibr camchain (`cam1`), which must name one when it holds several.
pub fn parse_camera_file(text: &str, origin: &str, camera: Option<&str>) -> Result<CameraFile> {
    let text = text.trim_start_matches('\u{feff}');
    let body = text.trim_start();
    let first = data_lines(text).next();
    let file = if body.starts_with('<') {
        let (root_name, root) = xml::parse(text, origin)?;
        if root_name != "opencv_storage" {
            return Err(Error::Invalid(format!("{origin}: an XML file whose root is <{root_name}>, not OpenCV FileStorage's <opencv_storage>; --calib reads {FORMATS}")));
        }
        opencv(&root, CalibFormat::OpenCvXml, origin)?
    } else if first.as_ref().is_none_or(|(_, fields)| {
        fields[0]
            .split(',')
            .next()
            .is_some_and(|v| v.parse::<f64>().is_ok())
    }) {
        one_camera_only(CalibFormat::OneLine, origin, camera)?;
        let intrinsics = parse_calib(text, origin)?;
        return Ok(CameraFile {
            format: CalibFormat::OneLine,
            intrinsics,
            size: None,
        });
    } else if data_lines(text).any(|(_, f)| f[0] == "P2:") {
        CameraFile {
            format: CalibFormat::KittiCalib,
            intrinsics: parse_kitti_p2(text, origin)?,
            size: None,
        }
    } else {
        let (line, fields) = first.expect("checked above");
        let shown = fields.join(" ");
        let shown: String = match shown.chars().count() > 40 {
            true => shown.chars().take(40).chain("...".chars()).collect(),
            false => shown,
        };
        let unknown = || {
            Error::Invalid(format!("{origin}:{line}: '{shown}' is not a line of numbers (fx fy cx cy [k1 k2 p1 p2 [k3]]), and the file is none of the other formats --calib reads: {FORMATS}"))
        };
        let looks_like_yaml = body.starts_with("%YAML") || fields[0].ends_with(':');
        let root = match yaml::parse(text, origin) {
            Ok(root) => root,
            Err(e) if looks_like_yaml => return Err(e),
            Err(_) => return Err(unknown()),
        };
        let tagged = |n: &Node| n.tag.as_deref() == Some("opencv-matrix");
        let is_map = |n: &Node| matches!(n.value, Value::Map(_));
        let cams = kalibr_cameras(&root);
        if body.starts_with("%YAML") || root.get("camera_matrix").is_some_and(tagged) {
            opencv(&root, CalibFormat::OpenCvYaml, origin)?
        } else if root.get("camera_matrix").is_some() {
            ros_camera_info(&root, origin)?
        } else if !cams.is_empty() && cams.iter().all(|(_, n)| is_map(n)) {
            return kalibr(&cams, origin, camera);
        } else if root.get("intrinsics").is_some() && root.get("T_BS").is_some() {
            let c = euroc_sensor(&root, origin)?;
            CameraFile {
                format: CalibFormat::EurocSensor,
                intrinsics: c.intrinsics,
                size: c.resolution.map(|(width, height)| CalibratedSize {
                    width,
                    height,
                    source: format!("{origin} (EuRoC sensor.yaml resolution)"),
                }),
            }
        } else {
            return Err(unknown());
        }
    };
    one_camera_only(file.format, origin, camera)?;
    Ok(file)
}

fn one_camera_only(format: CalibFormat, origin: &str, camera: Option<&str>) -> Result<()> {
    match camera {
        Some(name) => Err(Error::Invalid(format!(
            "--camera {name}: {origin} is a {} file, which holds one camera (--camera picks one camera of a Kalibr camchain)",
            format.name()
        ))),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Distortion, Intrinsics};

    #[test]
    fn stated_size_scales_with_the_aspect_ratio() {
        let stated = CalibratedSize {
            width: 1280,
            height: 720,
            source: "c.yaml".into(),
        };
        let k = Intrinsics::new(1000.0, 1002.0, 639.5, 359.5)
            .and_then(|k| k.with_distortion(Distortion::Equidistant([0.1, 0.0, 0.0, 0.0])))
            .unwrap();
        assert_eq!(stated.adapt(k, (1280, 720)).unwrap(), k);
        // Half size: the centre pixel of 1280 (639.5) is the centre of 640 (319.5).
        let half = stated.adapt(k, (640, 360)).unwrap();
        assert_eq!(
            (half.fx, half.fy, half.cx, half.cy),
            (500.0, 501.0, 319.5, 179.5)
        );
        assert_eq!(half.distortion, k.distortion);
        // 1241x698 is 1280x720 to within a pixel (698.06): each axis by its own factor.
        let odd = stated.adapt(k, (1241, 698)).unwrap();
        assert_eq!(
            (odd.fx, odd.fy),
            (1000.0 * 1241.0 / 1280.0, 1002.0 * 698.0 / 720.0)
        );
        let e = stated.adapt(k, (640, 480)).unwrap_err().to_string();
        assert_eq!(e, "c.yaml states 1280x720 but the frames are 640x480: another aspect ratio, so the intrinsics cannot be scaled to the frames");
    }

    #[test]
    fn euroc_sensor_yaml_and_a_byte_order_mark() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/datasets/euroc/MH_01_easy/mav0/cam0/sensor.yaml"
        );
        let text = std::fs::read_to_string(path).unwrap();
        let c = parse_camera_file(&format!("\u{feff}{text}"), "sensor.yaml", None).unwrap();
        let euroc =
            super::super::parse_euroc_sensor(&format!("\u{feff}{text}"), "sensor.yaml").unwrap();
        assert_eq!(euroc.resolution, Some((752, 480)));
        assert_eq!(
            (c.format, c.intrinsics),
            (CalibFormat::EurocSensor, euroc.intrinsics)
        );
        assert_eq!(c.size.map(|s| (s.width, s.height)), euroc.resolution);
    }

    #[test]
    fn opencv4_header_and_published_cameras() {
        let text = "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 5.0e+02, 0., 3.2e+02, 0., 5.0e+02, 2.4e+02, 0., 0., 1. ]\n";
        let c = parse_camera_file(text, "c.yml", None).unwrap();
        assert_eq!(
            (c.format, c.intrinsics.fx, c.intrinsics.cy),
            (CalibFormat::OpenCvYaml, 500.0, 240.0)
        );
        assert_eq!((c.intrinsics.distortion, c.size), (Distortion::None, None));
        let k = super::super::parse_intrinsics_arg("published-kitti").unwrap();
        assert_eq!(
            [k.fx, k.fy, k.cx, k.cy],
            [707.0912, 707.0912, 601.8873, 183.1104]
        );
    }
}
