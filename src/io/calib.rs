//! Camera calibration files: the one-line format of DPVO and DROID-SLAM, `--intrinsics`
//! values (and the fixed cameras of the published code), KITTI's calib.txt (P2), EuRoC's
//! sensor.yaml, and the published TUM-RGBD and TartanAir cameras. `files` reads `--calib` in
//! every format, telling it from the content; `formats` reads OpenCV's, ROS's, Kalibr's and
//! EuRoC's, through the small YAML and XML readers beside it.

mod files;
mod formats;
mod tree;
mod xml;
mod yaml;

pub use files::{load_camera_file, parse_camera_file};
pub use formats::{CalibFormat, CalibratedSize, CameraFile, FORMATS};

use std::path::Path;

use crate::error::{Error, Result};
use crate::geometry::{Distortion, Intrinsics, Pose};
use crate::io::trajectory::{data_lines, numbers};

/// Intrinsics from `fx fy cx cy [k1 k2 p1 p2 [k3]]` values (4, 8 or 9 numbers).
pub fn from_values(v: &[f64], origin: &str) -> Result<Intrinsics> {
    if ![4, 8, 9].contains(&v.len()) {
        return Err(Error::Invalid(format!(
            "{origin}: expected fx fy cx cy [k1 k2 p1 p2 [k3]] (4, 8 or 9 numbers), got {}",
            v.len()
        )));
    }
    let k = Intrinsics::new(v[0], v[1], v[2], v[3])
        .map_err(|e| Error::Invalid(format!("{origin}: {e}")))?;
    if v.len() == 4 {
        return Ok(k);
    }
    let k3 = v.get(8).copied().unwrap_or(0.0);
    k.with_distortion(Distortion::RadialTangential([v[4], v[5], v[6], v[7], k3]))
        .map_err(|e| Error::Invalid(format!("{origin}: {e}")))
}

/// Parses a calibration file of one line `fx fy cx cy [k1 k2 p1 p2 [k3]]` (the format of DPVO
/// and DROID-SLAM; spaces, tabs or commas between values; `#` comment lines are skipped).
pub fn parse_calib(text: &str, origin: &str) -> Result<Intrinsics> {
    let text = text.replace(',', " ");
    let mut lines = data_lines(&text);
    let Some((line, fields)) = lines.next() else {
        return Err(Error::Invalid(format!(
            "{origin}: no calibration line (expected fx fy cx cy [k1 k2 p1 p2 [k3]])"
        )));
    };
    if let Some((extra, _)) = lines.next() {
        return Err(Error::Invalid(format!("{origin}:{extra}: a calibration file holds one line (fx fy cx cy [k1 k2 p1 p2 [k3]]); this is a second one")));
    }
    let v = numbers(&fields, origin, line)?;
    from_values(&v, &format!("{origin}:{line}"))
}

/// Reads a calibration file (see [`parse_calib`]).
pub fn load_calib(path: &Path) -> Result<Intrinsics> {
    let text = crate::io::read_text(path)?;
    parse_calib(&text, &path.display().to_string())
}

/// The fixed cameras of the published PoseFM code (docs/spec.md, section 9), by
/// their `--intrinsics` names: it uses KITTI's 707.0912 camera for every sequence and one
/// camera for TUM fr1, fr2 and fr3 alike, neither with distortion.
pub const PUBLISHED_INTRINSICS: [(&str, [f64; 4]); 3] = [
    ("published-kitti", [707.0912, 707.0912, 601.8873, 183.1104]),
    ("published-tum", [525.0, 525.0, 319.5, 239.5]),
    ("published-tartanair", TARTANAIR),
];

/// TartanAir's pinhole camera (fx, fy, cx, cy for 640 x 480 images), which the published code
/// also fixes.
const TARTANAIR: [f64; 4] = [320.0, 320.0, 320.0, 240.0];

/// Parses `--intrinsics fx,fy,cx,cy[,k1,k2,p1,p2[,k3]]` or a name of
/// [`PUBLISHED_INTRINSICS`].
pub fn parse_intrinsics_arg(s: &str) -> Result<Intrinsics> {
    if !s.contains(',') && s.starts_with(|c: char| c.is_ascii_alphabetic()) {
        let names: Vec<&str> = PUBLISHED_INTRINSICS.iter().map(|(n, _)| *n).collect();
        let (_, k) = PUBLISHED_INTRINSICS
            .iter()
            .find(|(name, _)| *name == s)
            .ok_or_else(|| {
                Error::Invalid(format!(
                    "--intrinsics '{s}': expected fx,fy,cx,cy[,k1,k2,p1,p2[,k3]] or one of {}",
                    names.join(", ")
                ))
            })?;
        return Intrinsics::new(k[0], k[1], k[2], k[3]);
    }
    let v: Result<Vec<f64>> = s
        .split(',')
        .map(|f| {
            f.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    Error::Invalid(format!("--intrinsics '{s}': '{f}' is not a finite number"))
                })
        })
        .collect();
    from_values(&v?, &format!("--intrinsics '{s}'"))
}

/// fx, fy, cx, cy of the `P2:` projection matrix of a KITTI odometry calib.txt.
pub fn parse_kitti_p2(text: &str, origin: &str) -> Result<Intrinsics> {
    for (line, fields) in data_lines(text) {
        if fields[0] != "P2:" {
            continue;
        }
        let v = numbers(&fields[1..], origin, line)?;
        if v.len() != 12 {
            return Err(Error::Invalid(format!(
                "{origin}:{line}: P2 needs 12 values (3x4 projection matrix), got {}",
                v.len()
            )));
        }
        return Intrinsics::new(v[0], v[5], v[2], v[6])
            .map_err(|e| Error::Invalid(format!("{origin}:{line}: {e}")));
    }
    Err(Error::Invalid(format!(
        "{origin}: no 'P2:' line (the left colour camera of KITTI odometry)"
    )))
}

/// What EuRoC's cam0/sensor.yaml says about the camera.
#[derive(Clone, Debug, PartialEq)]
pub struct EurocCamera {
    pub intrinsics: Intrinsics,
    /// Camera (sensor) pose in the body (IMU) frame, `T_BS`.
    pub t_bs: Pose,
    pub resolution: Option<(u32, u32)>,
}

/// Parses EuRoC's mav0/cam0/sensor.yaml: the camera (pinhole; radial-tangential or
/// equidistant lens), `T_BS` and the resolution.
pub fn parse_euroc_sensor(text: &str, origin: &str) -> Result<EurocCamera> {
    formats::euroc_sensor(&yaml::parse(text, origin)?, origin)
}

/// The published RGB calibration of the TUM-RGBD Freiburg 1, 2 and 3 cameras (k1 k2 p1 p2 k3).
pub fn tum_camera(freiburg: u8) -> Option<Intrinsics> {
    let (k, d) = match freiburg {
        1 => (
            [517.3, 516.5, 318.6, 255.3],
            [0.2624, -0.9531, -0.0054, 0.0026, 1.1633],
        ),
        2 => (
            [520.9, 521.0, 325.1, 249.7],
            [0.2312, -0.7849, -0.0033, -0.0001, 0.9172],
        ),
        3 => ([535.4, 539.2, 320.1, 247.6], [0.0; 5]),
        _ => return None,
    };
    Intrinsics::new(k[0], k[1], k[2], k[3])
        .and_then(|i| i.with_distortion(Distortion::RadialTangential(d)))
        .ok()
}

/// Which Freiburg camera a TUM-RGBD folder name refers to (`rgbd_dataset_freiburg1_desk`,
/// `fr2_xyz`, ...).
pub fn tum_freiburg_from_name(name: &str) -> Option<u8> {
    let name = name.to_lowercase();
    for n in 1..=3u8 {
        if name.contains(&format!("freiburg{n}"))
            || name
                .split(|c: char| !c.is_ascii_alphanumeric())
                .any(|t| t == format!("fr{n}"))
        {
            return Some(n);
        }
    }
    None
}

/// TartanAir's pinhole camera: fx = fy = 320, cx = 320, cy = 240 (640 x 480 images).
pub fn tartanair_camera() -> Intrinsics {
    let [fx, fy, cx, cy] = TARTANAIR;
    Intrinsics {
        fx,
        fy,
        cx,
        cy,
        distortion: Distortion::None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calib_lines() {
        let k = parse_calib("320 320 320 240\n", "c.txt").unwrap();
        assert_eq!((k.fx, k.cy, k.is_distorted()), (320.0, 240.0, false));
        let k = parse_calib(
            "# tum1\n517.3 516.5 318.6 255.3 0.2624 -0.9531 -0.0054 0.0026 1.1633",
            "c.txt",
        )
        .unwrap();
        assert_eq!(
            k.distortion,
            Distortion::RadialTangential([0.2624, -0.9531, -0.0054, 0.0026, 1.1633])
        );
        assert_eq!(
            parse_calib("1,2,3,4,0.1,0.2,0.3,0.4", "c")
                .unwrap()
                .distortion,
            Distortion::RadialTangential([0.1, 0.2, 0.3, 0.4, 0.0])
        );
        let e = parse_calib("\n320 320 abc 240\n", "c.txt")
            .unwrap_err()
            .to_string();
        assert!(e.contains("c.txt:2") && e.contains("'abc'"), "{e}");
        let e = parse_calib("320 320 320\n", "c.txt")
            .unwrap_err()
            .to_string();
        assert!(e.contains("c.txt:1") && e.contains("got 3"), "{e}");
        assert!(parse_calib("320 320 320 240\n1 2 3 4\n", "c.txt")
            .unwrap_err()
            .to_string()
            .contains("c.txt:2"));
        assert!(parse_calib("0 320 320 240", "c").is_err());
        assert_eq!(
            parse_intrinsics_arg("718.856,718.856,607.1928,185.2157")
                .unwrap()
                .cx,
            607.1928
        );
        assert!(parse_intrinsics_arg("1,2,x,4")
            .unwrap_err()
            .to_string()
            .contains("'x'"));
    }

    #[test]
    fn euroc_yaml_with_crlf_and_errors() {
        let yaml = "T_BS:\r\n  cols: 4\r\n  data: [1, 0, 0, 0.5,\r\n    0, 1, 0, 0, 0, 0, 1, 0,\r\n    0, 0, 0, 1]\r\nintrinsics: [458.654, 457.296, 367.215, 248.375] # fu\r\ndistortion_coefficients: [-0.28, 0.07, 0.0002, 1.7e-05]\r\n";
        let c = parse_euroc_sensor(yaml, "s.yaml").unwrap();
        assert_eq!(
            (
                c.intrinsics.fx,
                c.t_bs.t.x,
                c.intrinsics.distortion.coefficients()[3]
            ),
            (458.654, 0.5, 1.7e-05)
        );
        let e = parse_euroc_sensor(&yaml.replace("[1, 0, 0, 0.5,", "[1, 0, 0, 0.5"), "s.yaml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("s.yaml:3"), "{e}");
        let e = parse_euroc_sensor(&yaml.replace("367.215", "x"), "s.yaml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("s.yaml:6") && e.contains("'x'"), "{e}");
        // TUM-VI's sequences in EuRoC's layout have a fisheye lens.
        let fisheye = "T_BS:\n  data: [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]\nintrinsics: [190.9, 190.9, 254.9, 256.9]\ndistortion_model: equidistant\ndistortion_coefficients: [0.0034, 0.0007, -0.002, 0.0002]\n";
        assert_eq!(
            parse_euroc_sensor(fisheye, "s")
                .unwrap()
                .intrinsics
                .distortion,
            Distortion::Equidistant([0.0034, 0.0007, -0.002, 0.0002])
        );
        let e = parse_euroc_sensor(&fisheye.replace("equidistant", "omni"), "s")
            .unwrap_err()
            .to_string();
        assert_eq!(e, "s:4: EuRoC sensor.yaml: distortion_model: unknown model 'omni' (posefm reads radial-tangential, equidistant)");
    }

    #[test]
    fn tum_names() {
        assert_eq!(
            tum_freiburg_from_name("rgbd_dataset_freiburg1_desk"),
            Some(1)
        );
        assert_eq!(tum_freiburg_from_name("fr3_office"), Some(3));
        assert_eq!(tum_freiburg_from_name("office"), None);
        assert_eq!(tum_camera(2).unwrap().fx, 520.9);
    }
}
