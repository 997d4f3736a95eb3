//! `--calib` files as the tools write them (tests/fixtures/calib/, made by gen_fixtures.py
//! there with cv2.FileStorage of OpenCV 4 and 5, camera_calibration's YAML writer and Kalibr's
//! yaml.dump): each parses to the intrinsics, lens model and image size given to the writer,
//! exactly, and to the same intrinsics as its one-line equivalent; damaged copies are refused
//! or usable, never a panic. The bad variants and their exact errors are in
//! tests/bad_inputs.rs.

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

/// Every prefix of every fixture, and every fixture with one character removed or replaced
/// by a bracket, a colon or a quote: an error or a usable camera, never a panic.
#[test]
fn damaged_files_are_refused_or_usable() {
    let dir = fixture("");
    let mut checked = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "py" || e == "json") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let cuts = text.char_indices().map(|(i, _)| i);
        let mut variants: Vec<String> = cuts.clone().map(|i| text[..i].to_string()).collect();
        for i in cuts {
            let rest = &text[i + text[i..].chars().next().unwrap().len_utf8()..];
            variants.push(format!("{}{rest}", &text[..i]));
            for c in ["[", "<", ":", "\""] {
                variants.push(format!("{}{c}{rest}", &text[..i]));
            }
        }
        for v in &variants {
            for camera in [None, Some("cam1")] {
                if let Ok(c) = posefm::io::calib::parse_camera_file(v, "f", camera) {
                    let k = c.intrinsics;
                    assert!(
                        k.fx > 0.0 && k.fy > 0.0 && k.cx.is_finite() && k.cy.is_finite(),
                        "{v}"
                    );
                }
                checked += 1;
            }
        }
    }
    assert!(checked > 50_000, "{checked}");
}

/// OpenCV writes 12 or 14 coefficients when calibrateCamera was asked for thin prism or tilt
/// terms; zero ones are the 8-coefficient model (non-zero ones are refused: bad_inputs.rs).
#[test]
fn zero_thin_prism_and_tilt_terms_are_the_rational_model() {
    let eight = load_camera_file(&fixture("opencv4_rational.yml"), None).unwrap();
    let text = std::fs::read_to_string(fixture("opencv4_rational.yml")).unwrap();
    let dir = std::env::temp_dir().join(format!("posefm-calib-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (n, model) in [
        (12, ""),
        (14, ""),
        (12, "distortion_model: rational_polynomial\n"),
    ] {
        let zeros = ", 0.".repeat(n - 8);
        let edited = text.replacen("cols: 8", &format!("cols: {n}"), 1).replacen(
            "0.050000000000000003 ]",
            &format!("0.050000000000000003{zeros} ]"),
            1,
        ) + model;
        let path = dir.join(format!("c{n}.yml"));
        std::fs::write(&path, edited).unwrap();
        let got = load_camera_file(&path, None).unwrap_or_else(|e| panic!("{n} {model}: {e}"));
        assert_eq!(got.intrinsics, eight.intrinsics, "{n} coefficients {model}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
