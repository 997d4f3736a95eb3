//! `--calib` files as the tools write them (tests/fixtures/calib/, made by gen_fixtures.py
//! there with cv2.FileStorage of OpenCV 4 and 5, camera_calibration's YAML writer and Kalibr's
//! yaml.dump): each
//! parses to the intrinsics, lens model and image size given to the writer, exactly, and to
//! the same intrinsics as its one-line equivalent. The bad variants are in tests/bad_inputs.rs.

use std::path::{Path, PathBuf};

use posefm::io::calib::{load_calib, load_camera_file};
use posefm::Distortion;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/calib")
        .join(name)
}

fn lens(model: &str, d: &[f64]) -> Distortion {
    match model {
        "radtan" => {
            let mut k = [0.0; 5];
            k[..d.len()].copy_from_slice(d);
            Distortion::RadialTangential(k)
        }
        "rational" => Distortion::RationalPolynomial(d.try_into().unwrap()),
        "equidistant" => Distortion::Equidistant(d.try_into().unwrap()),
        other => panic!("model {other}"),
    }
}

#[test]
fn tool_written_files_parse_to_the_written_camera() {
    let text = std::fs::read_to_string(fixture("expected.json")).unwrap();
    let expected: serde_json::Value = serde_json::from_str(&text).unwrap();
    let cameras = expected["cameras"].as_array().unwrap();
    assert_eq!(cameras.len(), 14);
    let nums = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    for want in cameras {
        let file = want["file"].as_str().unwrap();
        let camera = want["camera"].as_str();
        let got = load_camera_file(&fixture(file), camera)
            .unwrap_or_else(|e| panic!("{file} {camera:?}: {e}"));
        let label = format!("{file} {}", camera.unwrap_or(""));
        assert_eq!(
            got.format.name(),
            want["format"].as_str().unwrap(),
            "{label}"
        );
        let k = nums(&want["k"]);
        let i = got.intrinsics;
        assert_eq!([i.fx, i.fy, i.cx, i.cy], k[..], "{label}");
        assert_eq!(
            i.distortion,
            lens(want["model"].as_str().unwrap(), &nums(&want["d"])),
            "{label}"
        );
        let size = got.size.as_ref().expect("the file states the image size");
        let want_size = nums(&want["size"]);
        assert_eq!(
            [size.width as f64, size.height as f64],
            want_size[..],
            "{label}"
        );
        if let Some(oneline) = want["oneline"].as_str() {
            assert_eq!(
                i,
                load_calib(&fixture(oneline)).unwrap(),
                "{label} against {oneline}"
            );
        }
    }
}

#[test]
fn one_line_files_keep_their_meaning() {
    let got = load_camera_file(&fixture("oneline_radtan.txt"), None).unwrap();
    assert_eq!(got.format.name(), "one-line calibration");
    assert_eq!(
        got.intrinsics,
        load_calib(&fixture("oneline_radtan.txt")).unwrap()
    );
    assert!(got.size.is_none());
}
