//! Hostile inputs, table-driven: every bad input gives the exact error written next to it; the
//! library returns it as an `Error`, the CLI prints it as one line `error: ...` with exit code 1
//! (never 101, never a panic message). Images that are merely unusual (grayscale, 16-bit, alpha,
//! palette, smaller than the network input) are converted or enlarged, not refused. Also: the
//! regression inputs of crashes the fuzzers found (fuzz/), and device trouble (no adapter, an
//! adapter that is not there, a lost device, a request beyond the adapter's limits).
//!
//! Everything here but the `gpu_` tests runs without a GPU.

mod common;
use common::s;

use common::{flow_tensors, st_file, Tensors};

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use posefm::io::flo::FlowField;
use posefm::io::image::Image;
use posefm::io::outputs::{parse_covariances_csv, parse_motions_csv};
use posefm::io::{calib, trajectory};
use posefm::model::sampler::parse_x0;
use posefm::ops::Crop;
use posefm::ModelKind;
use posefm::{synth, Engine, Intrinsics, SamplerConfig, Weights};
use safetensors::Dtype;

struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        let p = std::env::temp_dir().join(format!("posefm-bad-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        TempDir(p)
    }

    fn path(&self, p: &str) -> PathBuf {
        self.0.join(p)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Compares every row and reports all mismatches at once.
fn check_table(rows: &[(&str, String, String)]) {
    let bad: Vec<String> = rows
        .iter()
        .filter(|(_, got, want)| got != want)
        .map(|(name, got, want)| format!("{name}:\n   got: {got}\n  want: {want}"))
        .collect();
    for (name, got, _) in rows {
        println!("{name:40} {got}");
    }
    assert!(
        bad.is_empty(),
        "{} of {} rows differ:\n{}",
        bad.len(),
        rows.len(),
        bad.join("\n")
    );
}

fn err<T: std::fmt::Debug, E: std::fmt::Display>(r: Result<T, E>) -> String {
    match r {
        Ok(v) => format!("(no error: {v:?})"),
        Err(e) => e.to_string(),
    }
}

// ------------------------------------------------------------------------------ weights

/// A file of 8 + `n` header bytes claiming a header of `claim` bytes.
fn header_claiming(claim: u64, n: usize) -> Vec<u8> {
    let mut b = claim.to_le_bytes().to_vec();
    b.resize(8 + n, b' ');
    b
}

fn parse(bytes: &[u8]) -> String {
    err(Weights::parse(bytes, Path::new("w.safetensors")).map(|w| w.model))
}

#[test]
fn bad_weights_table() {
    let good = st_file(&flow_tensors());
    let header_len = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
    let data_len = good.len() - 8 - header_len;
    let with = |f: &dyn Fn(&mut Tensors)| {
        let mut t = flow_tensors();
        f(&mut t);
        parse(&st_file(&t))
    };
    let f16 = |v: f32| half::f16::from_f32(v).to_le_bytes().to_vec();
    let bf16 = |v: f32| half::bf16::from_f32(v).to_le_bytes().to_vec();
    let rows = vec![
        ("empty file", parse(&[]), "w.safetensors: file is 0 bytes long, too short for a safetensors header".to_string()),
        ("5 bytes", parse(&good[..5]), "w.safetensors: file is 5 bytes long, too short for a safetensors header".into()),
        ("header cut short", parse(&good[..200]), format!("w.safetensors: header size {header_len} bytes exceeds the file (200 bytes): truncated file")),
        ("header size past the end", parse(&header_claiming(1000, 92)), "w.safetensors: header size 1000 bytes exceeds the file (100 bytes): truncated file".into()),
        (
            "oversized header (100 MB + 1)",
            parse(&header_claiming(100_000_001, 8)),
            "w.safetensors: header size 100000001 bytes is absurd (limit 100 MB): not a safetensors file or corrupt".into(),
        ),
        (
            "oversized header (u64::MAX)",
            parse(&header_claiming(u64::MAX, 8)),
            "w.safetensors: header size 18446744073709551615 bytes is absurd (limit 100 MB): not a safetensors file or corrupt".into(),
        ),
        ("header not JSON", parse(&header_claiming(4, 4)), "w.safetensors: not a valid safetensors file: invalid JSON in header: EOF while parsing a value at line 1 column 4".into()),
        (
            "tensor data cut short",
            parse(&good[..good.len() - 1000]),
            format!("w.safetensors: truncated file: the header describes {data_len} bytes of tensor data, but only {} follow it", data_len - 1000),
        ),
        (
            "bytes after the tensor data",
            parse(&[&good[..], &[0u8; 16][..]].concat()),
            format!("w.safetensors: 16 bytes after the {data_len} bytes of tensor data the header describes: not a safetensors file or corrupt"),
        ),
        ("not a checkpoint", parse(&st_file(&[("other.weight".into(), Dtype::F32, vec![1], vec![0; 4])])), "w.safetensors: no flowNet.*, poseNet.* or flowPoseNet.* tensors: not a PoseFM or TartanVO checkpoint".into()),
        (
            "missing tensor",
            with(&|t| t.retain(|x| x.0 != "flowNet.conv3b.0.bias")),
            "w.safetensors: missing tensor flowNet.conv3b.0.bias (expected shape [64]) for a flow checkpoint".into(),
        ),
        ("wrong shape", with(&|t| t[0].2 = vec![16, 3, 9]), "w.safetensors: tensor flowNet.conv1a.0.weight has shape [16, 3, 9], expected [16, 3, 3, 3]".into()),
        (
            "wrong shape, same size",
            with(&|t| t[0].2 = vec![3, 16, 3, 3]),
            "w.safetensors: tensor flowNet.conv1a.0.weight has shape [3, 16, 3, 3], expected [16, 3, 3, 3]".into(),
        ),
        ("dtype I32", with(&|t| t[1].1 = Dtype::I32), "w.safetensors: tensor flowNet.conv1a.0.bias has dtype I32; F32, F16 and BF16 are accepted".into()),
        (
            "dtype F64",
            with(&|t| {
                t[1].1 = Dtype::F64;
                t[1].3 = vec![0; 8 * 16];
            }),
            "w.safetensors: tensor flowNet.conv1a.0.bias has dtype F64; F32, F16 and BF16 are accepted".into(),
        ),
        ("dtype U8", with(&|t| t[1] = (t[1].0.clone(), Dtype::U8, vec![16], vec![1; 16])), "w.safetensors: tensor flowNet.conv1a.0.bias has dtype U8; F32, F16 and BF16 are accepted".into()),
        (
            "shape and data length disagree",
            {
                // 16 x 3 x 3 x 3 F32 needs 1728 bytes; the offsets give 1724.
                let h = br#"{"flowNet.conv1a.0.weight":{"dtype":"F32","shape":[16,3,3,3],"data_offsets":[0,1724]}}"#;
                parse(&[&(h.len() as u64).to_le_bytes()[..], h, &[0u8; 1724]].concat())
            },
            "w.safetensors: not a valid safetensors file: invalid shape, data type, or offset for tensor".into(),
        ),
        ("NaN (F32)", with(&|t| t[2].3[8..12].copy_from_slice(&f32::NAN.to_le_bytes())), "w.safetensors: tensor flowNet.conv1aa.0.weight holds a non-finite value (NaN) at element 2".into()),
        ("+inf (F32)", with(&|t| t[3].3[0..4].copy_from_slice(&f32::INFINITY.to_le_bytes())), "w.safetensors: tensor flowNet.conv1aa.0.bias holds a non-finite value (inf) at element 0".into()),
        (
            "-inf (F16)",
            with(&|t| {
                let vals: Vec<f32> = bytemuck::cast_slice(&t[4].3).to_vec();
                t[4].1 = Dtype::F16;
                t[4].3 = vals.iter().enumerate().flat_map(|(i, v)| f16(if i == 7 { f32::NEG_INFINITY } else { *v })).collect();
            }),
            "w.safetensors: tensor flowNet.conv1b.0.weight holds a non-finite value (-inf) at element 7".into(),
        ),
        (
            "F16 overflow to inf (70000)",
            with(&|t| {
                t[5].1 = Dtype::F16;
                t[5].3 = (0..16).flat_map(|i| f16(if i == 3 { 70000.0 } else { 0.0 })).collect();
            }),
            "w.safetensors: tensor flowNet.conv1b.0.bias holds a non-finite value (inf) at element 3".into(),
        ),
        (
            "NaN (BF16)",
            with(&|t| {
                t[1].1 = Dtype::BF16;
                t[1].3 = (0..16).flat_map(|i| bf16(if i == 15 { f32::NAN } else { 0.5 })).collect();
            }),
            "w.safetensors: tensor flowNet.conv1a.0.bias holds a non-finite value (NaN) at element 15".into(),
        ),
        (
            "unexpected tensor",
            with(&|t| t.push(("flowNet.conv7.0.weight".into(), Dtype::F32, vec![1], vec![0; 4]))),
            "w.safetensors: unexpected tensor flowNet.conv7.0.weight: not part of the flow layout".into(),
        ),
        (
            "PoseFM and TartanVO tensors",
            with(&|t| {
                t.push(("poseNet.x".into(), Dtype::F32, vec![1], vec![0; 4]));
                t.push(("flowPoseNet.x".into(), Dtype::F32, vec![1], vec![0; 4]));
            }),
            "w.safetensors: holds both poseNet.* and flowPoseNet.* tensors".into(),
        ),
    ];
    check_table(&rows);
}

// ------------------------------------------------------------------------ text inputs

/// The header of covariances.csv, written out from the issue's column names.
fn covariances_header() -> String {
    let axes = ["tx", "ty", "tz", "rx", "ry", "rz"];
    let names: Vec<String> = axes
        .iter()
        .flat_map(|a| axes.iter().map(move |b| format!("c_{a}_{b}")))
        .collect();
    format!("pair,t0,t1,{}", names.join(","))
}

/// The 36 entries of the 6x6 identity, row-major.
fn identity_entries() -> Vec<String> {
    (0..36)
        .map(|k| if k % 7 == 0 { "1" } else { "0" }.to_string())
        .collect()
}

#[test]
fn bad_text_inputs_table() {
    let calib = |t: &str| err(calib::parse_calib(t, "calib.txt"));
    let flo =
        |b: &[u8]| err(FlowField::from_flo(b, Path::new("f.flo")).map(|f| (f.width, f.height)));
    let magic = 202021.25f32.to_le_bytes();
    let flo_header = |w: i32, h: i32, extra: usize| {
        [
            &magic[..],
            &w.to_le_bytes(),
            &h.to_le_bytes(),
            &vec![0u8; extra],
        ]
        .concat()
    };
    let focal = |fx: &str, fy: &str| {
        format!("intrinsics fx={fx} fy={fy} cx=320 cy=240: focal lengths must be positive and all values finite")
    };
    let cov_header = covariances_header();
    // A covariances.csv row: the identity, with `edit` applied to its 36 entries.
    let cov_row = |pair: &str, t0: &str, t1: &str, edit: &dyn Fn(&mut Vec<String>)| {
        let mut c = identity_entries();
        edit(&mut c);
        format!("{pair},{t0},{t1},{}\n", c.join(","))
    };
    let covs = |rows: &[String]| {
        err(parse_covariances_csv(
            &format!("{cov_header}\n{}", rows.concat()),
            "cov.csv",
        ))
    };
    let good = cov_row("0", "0", "1", &|_| {});
    let motions = |t: &str| err(parse_motions_csv(t, "motions.csv"));
    let motions_header = "pair,t0,t1,tx,ty,tz,rx,ry,rz,std_tx,std_ty,std_tz,std_rx,std_ry,std_rz";
    let rows = vec![
        ("covariances: other header", err(parse_covariances_csv("pair,t0,t1,tx\n", "cov.csv")), format!("cov.csv:1: expected the header {cov_header}")),
        ("covariances: 38 values", covs(&[cov_row("0", "0", "1", &|c| { c.pop(); })]), "cov.csv:2: expected 39 values (pair,t0,t1 and 36 more), got 38".into()),
        ("covariances: NaN", covs(&[cov_row("0", "0", "1", &|c| c[3] = "nan".into())]), "cov.csv:2: 'nan' is not a finite number".into()),
        ("covariances: not symmetric", covs(&[cov_row("0", "0", "1", &|c| { c[1] = "0.5".into(); c[6] = "0.25".into(); })]), "cov.csv:2: c_tx_ty = 0.5 but c_ty_tx = 0.25: a covariance is symmetric".into()),
        ("covariances: negative variance", covs(&[cov_row("0", "0", "1", &|c| c[28] = "-1".into())]), "cov.csv:2: c_ry_ry = -1: a variance cannot be negative".into()),
        ("covariances: pair out of order", covs(&[good.clone(), cov_row("5", "1", "2", &|_| {})]), "cov.csv:3: pair '5' where pair 1 was expected (pairs in order from 0)".into()),
        ("covariances: pairs not chained", covs(&[good.clone(), cov_row("1", "2", "3", &|_| {})]), "cov.csv:3: t0 = 2 is not the t1 of the pair before (1): each pair starts at the frame where the one before ended, as a run writes them".into()),
        ("covariances: no pairs", covs(&[]), "cov.csv: no pairs".into()),
        ("motions: 14 values", motions(&format!("{motions_header}\n0,0,1,1,0,0,0,0,0,0,0,0,0,0\n")), "motions.csv:2: expected 15 values (pair,t0,t1 and 12 more), got 14".into()),
        ("motions: frame columns, 16 values", motions(&format!("{motions_header},frame0,frame1\n0,0,1,1,0,0,0,0,0,0,0,0,0,0,0,1\n")), "motions.csv:2: expected 17 values (pair,t0,t1 and 14 more), got 16".into()),
        ("calib: zero focal length", calib("0 320 320 240\n"), format!("calib.txt:1: {}", focal("0", "320"))),
        ("calib: negative focal length", calib("# cam\n320 -320 320 240\n"), format!("calib.txt:2: {}", focal("320", "-320"))),
        ("calib: NaN", calib("nan 320 320 240"), "calib.txt:1: 'nan' is not a finite number".into()),
        ("calib: infinite distortion", calib("320 320 320 240 0.1 inf 0 0"), "calib.txt:1: 'inf' is not a finite number".into()),
        ("calib: 3 values", calib("320 320 320"), "calib.txt:1: expected fx fy cx cy [k1 k2 p1 p2 [k3]] (4, 8 or 9 numbers), got 3".into()),
        ("calib: empty", calib("# nothing\n\n"), "calib.txt: no calibration line (expected fx fy cx cy [k1 k2 p1 p2 [k3]])".into()),
        ("--intrinsics: zero focal", err(calib::parse_intrinsics_arg("320,0,320,240")), format!("--intrinsics '320,0,320,240': {}", focal("320", "0"))),
        ("--intrinsics: negative focal", err(calib::parse_intrinsics_arg("-320,320,320,240")), format!("--intrinsics '-320,320,320,240': {}", focal("-320", "320"))),
        (
            "KITTI P2: zero focal",
            err(calib::parse_kitti_p2("P2: 0 0 607 45 0 718 185 0 0 0 1 0\n", "calib.txt")),
            "calib.txt:1: intrinsics fx=0 fy=718 cx=607 cy=185: focal lengths must be positive and all values finite".into(),
        ),
        (
            "EuRoC: negative focal",
            err(calib::parse_euroc_sensor("T_BS:\n  data: [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]\nintrinsics: [-458.6, 457.3, 367.2, 248.4]\n", "sensor.yaml").map(|c| c.intrinsics)),
            "sensor.yaml:3: EuRoC sensor.yaml: intrinsics: intrinsics fx=-458.6 fy=457.3 cx=367.2 cy=248.4: focal lengths must be positive and all values finite".into(),
        ),
        ("library: Intrinsics::new(0, ..)", err(Intrinsics::new(0.0, 320.0, 320.0, 240.0)), focal("0", "320")),
        ("TUM: zero quaternion", err(trajectory::parse_tum("0 1 2 3 0 0 0 0\n", "gt.tum")), "gt.tum:1: the quaternion is zero".into()),
        ("TUM: NaN position", err(trajectory::parse_tum("0 NaN 2 3 0 0 0 1\n", "gt.tum")), "gt.tum:1: 'NaN' is not a finite number".into()),
        ("TUM: 7 values", err(trajectory::parse_tum("0 1 2 3 0 0 1\n", "gt.tum")), "gt.tum:1: expected 8 values (timestamp tx ty tz qx qy qz qw), got 7".into()),
        ("KITTI: 11 values", err(trajectory::parse_kitti("1 0 0 0 0 1 0 0 0 0 1\n", "gt.kitti")), "gt.kitti:1: expected 12 values (3x4 matrix, row-major), got 11".into()),
        ("x0: NaN", err(parse_x0("1 2 3 4 5 6\n0 0 0 nan 0 0\n", "x0.txt")), "x0.txt:2: expected 6 finite numbers (tx ty tz rx ry rz), got '0 0 0 nan 0 0'".into()),
        ("x0: empty", err(parse_x0("# none\n", "x0.txt")), "x0.txt: no initial samples".into()),
        (".flo: wrong magic", flo(b"PIEX\x01\0\0\0\x01\0\0\0\0\0\0\0\0\0\0\0"), "f.flo: not a Middlebury .flo file (missing PIEH magic)".into()),
        (".flo: negative size", flo(&flo_header(-4, 2, 0)), "f.flo: implausible size -4x2".into()),
        (".flo: truncated", flo(&flo_header(2, 2, 31)), "f.flo: 43 bytes, expected 44 for 2x2".into()),
        (
            ".flo: 65536x65536 (fuzz crash)",
            flo(&std::fs::read(common::repo("tests/fixtures/fuzz/flo-crash-65536x65536.flo")).unwrap()),
            "f.flo: 24 bytes, expected 34359738380 for 65536x65536".into(),
        ),
        (".flo: 100000x100000", flo(&flo_header(100_000, 100_000, 0)), "f.flo: 12 bytes, expected 80000000012 for 100000x100000".into()),
    ];
    check_table(&rows);
}

// ------------------------------------------------------------------------------ images

/// `img` encoded as PNG.
fn png(img: image::DynamicImage) -> Vec<u8> {
    let mut b = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut b), image::ImageFormat::Png)
        .unwrap();
    b
}

fn rgb_pattern(w: u32, h: u32) -> image::RgbImage {
    image::RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([(x * 7 + y) as u8, (y * 5 + 3 * x) as u8, (x * y) as u8])
    })
}

/// Grayscale, 16-bit, alpha and palette images decode to the RGBA8 the preprocessing reads
/// (16-bit values rounded to 8 bits, grey copied to R, G and B); corrupt ones give the
/// decoder's error.
#[test]
fn unusual_images_are_converted_not_refused() {
    let rgb = rgb_pattern(13, 7);
    let expect_rgb = |img: &Image, want: &dyn Fn(u32, u32) -> [u8; 3], what: &str| {
        assert_eq!((img.width, img.height), (13, 7), "{what}");
        for (i, px) in img.rgba.chunks_exact(4).enumerate() {
            let (x, y) = (i as u32 % 13, i as u32 / 13);
            assert_eq!(px[..3], want(x, y), "{what} at {x},{y}");
        }
    };
    let decode = |b: &[u8]| Image::decode(b).unwrap();
    let gray = image::GrayImage::from_fn(13, 7, |x, y| image::Luma([rgb.get_pixel(x, y)[0]]));
    expect_rgb(
        &decode(&png(gray.clone().into())),
        &|x, y| [gray.get_pixel(x, y)[0]; 3],
        "grayscale 8-bit",
    );
    let gray16 = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(13, 7, |x, y| {
        image::Luma([rgb.get_pixel(x, y)[0] as u16 * 257 + 128])
    });
    expect_rgb(
        &decode(&png(gray16.into())),
        &|x, y| [rgb.get_pixel(x, y)[0]; 3],
        "grayscale 16-bit",
    );
    let rgb16 = image::ImageBuffer::<image::Rgb<u16>, Vec<u16>>::from_fn(13, 7, |x, y| {
        image::Rgb(rgb.get_pixel(x, y).0.map(|v| v as u16 * 257))
    });
    expect_rgb(
        &decode(&png(rgb16.into())),
        &|x, y| rgb.get_pixel(x, y).0,
        "RGB 16-bit",
    );
    let rgba = image::RgbaImage::from_fn(13, 7, |x, y| {
        let p = rgb.get_pixel(x, y).0;
        image::Rgba([p[0], p[1], p[2], (x * 19) as u8])
    });
    let a = decode(&png(rgba.clone().into()));
    expect_rgb(
        &a,
        &|x, y| rgb.get_pixel(x, y).0,
        "RGBA 8-bit (colour kept, not premultiplied)",
    );
    let rgba16 = image::ImageBuffer::<image::Rgba<u16>, Vec<u16>>::from_fn(13, 7, |x, y| {
        image::Rgba(rgba.get_pixel(x, y).0.map(|v| v as u16 * 257))
    });
    expect_rgb(
        &decode(&png(rgba16.into())),
        &|x, y| rgb.get_pixel(x, y).0,
        "RGBA 16-bit",
    );
    let la =
        image::GrayAlphaImage::from_fn(13, 7, |x, y| image::LumaA([gray.get_pixel(x, y)[0], 7]));
    expect_rgb(
        &decode(&png(la.into())),
        &|x, y| [gray.get_pixel(x, y)[0]; 3],
        "grayscale + alpha",
    );
    for f in [
        "palette.png",
        "bw1.png",
        "gray.jpg",
        "cmyk.jpg",
        "rgb16.png",
        "rgba16.png",
        "progressive.jpg",
    ] {
        let img = Image::load(&common::repo(&format!("fuzz/corpus/image/{f}")))
            .unwrap_or_else(|e| panic!("{f}: {e}"));
        assert_eq!(img.rgba.len(), 4 * (img.width * img.height) as usize, "{f}");
    }

    let rows = vec![
        (
            "not an image",
            err(posefm::io::image::decode_frame(b"hello").map(|i| i.width)),
            "cannot decode image: The image format could not be determined".into(),
        ),
        (
            "PNG signature only",
            err(posefm::io::image::decode_frame(b"\x89PNG\r\n\x1a\n").map(|i| i.width)),
            "cannot decode image: unexpected end of file".into(),
        ),
        (
            "truncated JPEG",
            err(posefm::io::image::decode_frame(&[0xFF, 0xD8, 0xFF, 0xE0, 0, 0]).map(|i| i.width)),
            "truncated JPEG: no end-of-image marker".to_string(),
        ),
    ];
    check_table(&rows);
}

/// Smaller images are enlarged by s = max(448/H, 640/W) to (round(W s), round(H s)), then
/// centre-cropped; larger ones are only cropped (spec section 2).
#[test]
fn small_and_large_images_crop_per_spec() {
    type Case = ((u32, u32), f64, (u32, u32)); // size, scale, crop corner
    let cases: [Case; 7] = [
        ((640, 448), 1.0, (0, 0)),
        ((640, 480), 1.0, (0, 16)),
        ((160, 120), 4.0, (0, 16)),
        ((97, 61), 448.0 / 61.0, (36, 0)),
        ((1, 1), 640.0, (0, 96)),
        ((4000, 3000), 1.0, (1680, 1276)),
        ((639, 1000), 640.0 / 639.0, (0, 277)),
    ];
    for ((w, h), scale, corner) in cases {
        let c = Crop::new(w, h, 640, 448).unwrap();
        assert_eq!((c.scale, (c.x1, c.y1)), (scale, corner), "{w}x{h}");
    }
    assert_eq!(err(Crop::new(0, 480, 640, 448)), "image of size 0x480");
}

// ------------------------------------------------------------------------------ the CLI

fn posefm(args: &[&str]) -> Output {
    posefm_env(args, &[])
}

fn posefm_env(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_posefm"));
    c.args(args);
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("posefm runs")
}

/// What the CLI printed on stderr, checked to be one `error:` line, exit code 1, no panic.
fn cli_error(o: &Output) -> String {
    cli_error_with_code(o, 1)
}

/// [`cli_error`] for a command line that does not parse: exit code 2, as clap's own.
fn usage_error(o: &Output) -> String {
    cli_error_with_code(o, 2)
}

fn cli_error_with_code(o: &Output, code: i32) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(
        !err.contains("panicked") && o.status.code() != Some(101),
        "a panic: {err}"
    );
    assert_eq!(o.status.code(), Some(code), "exit code of: {err}");
    assert!(
        err.starts_with("error: ") && err.ends_with('\n') && err.lines().count() == 1,
        "one line 'error: ...': {err:?}"
    );
    err.trim_end().to_string()
}

/// Four 32x24 frames.
fn frames(dir: &Path) -> Vec<PathBuf> {
    std::fs::create_dir_all(dir).unwrap();
    (0..4)
        .map(|i| {
            let p = dir.join(format!("frame{i}.png"));
            std::fs::write(&p, png(image::DynamicImage::ImageRgb8(rgb_pattern(32, 24)))).unwrap();
            p
        })
        .collect()
}

#[test]
fn bad_cli_inputs_table() {
    let tmp = TempDir::new("cli");
    let seq = tmp.path("seq");
    let f = frames(&seq);
    let out = tmp.path("out");
    let w = "/nonexistent/w.safetensors";
    let k = "--intrinsics=200,200,16,12";
    // -q: the note saying which camera was read would be a second line.
    let run = |extra: &[&str]| {
        cli_error(&posefm(
            &[
                &[
                    "run",
                    "-q",
                    "--weights",
                    w,
                    "--images",
                    s(&seq),
                    "--out",
                    s(&out),
                ][..],
                extra,
            ]
            .concat(),
        ))
    };
    let focal = |fx: &str| {
        format!("intrinsics fx={fx} fy=200 cx=16 cy=12: focal lengths must be positive and all values finite")
    };
    let mut rows: Vec<(&str, String, String)> = Vec::new();

    let usage = |extra: &[&str]| {
        usage_error(&posefm(
            &[
                &["run", "--weights", w, "--images", s(&seq), "--out", s(&out)][..],
                extra,
            ]
            .concat(),
        ))
    };
    // A value of the wrong form is a usage error (exit code 2) naming the flag and the form.
    const INTRINSICS: &str = "expected fx,fy,cx,cy[,k1,k2,p1,p2[,k3]] (separated by commas) or published-kitti, published-tum or published-tartanair";
    rows.push((
        "zero focal length",
        usage(&["--intrinsics", "0,200,16,12"]),
        format!("error: invalid value '0,200,16,12' for '--intrinsics <FX,FY,CX,CY|NAME>': {INTRINSICS}; {} (see --help)", focal("0")),
    ));
    rows.push((
        "negative focal length",
        usage(&["--intrinsics", "-200,200,16,12"]),
        format!("error: invalid value '-200,200,16,12' for '--intrinsics <FX,FY,CX,CY|NAME>': {INTRINSICS}; {} (see --help)", focal("-200")),
    ));
    let calib = tmp.path("calib.txt");
    std::fs::write(&calib, "-200 200 16 12\n").unwrap();
    rows.push((
        "negative focal length (calib)",
        run(&["--calib", s(&calib)]),
        format!("error: {}:1: {}", s(&calib), focal("-200")),
    ));

    rows.push((
        "--undistort-fov without a lens model",
        run(&[k, "--undistort-fov", "90"]),
        "error: --undistort-fov: undistortion field of view 90 degrees given, but the camera has no distortion coefficients to undo".into(),
    ));
    rows.push((
        "--undistort-fov of 180 degrees",
        usage(&["--intrinsics=200,200,16,12,0.1,0,0,0", "--undistort-fov", "180"]),
        "error: invalid value '180' for '--undistort-fov <DEG>': expected degrees strictly between 0 and 180 (see --help)".into(),
    ));

    // A corrupt image in the middle of the sequence: found before the GPU starts.
    std::fs::write(&f[2], b"\x89PNG\r\n\x1a\ngarbage").unwrap();
    rows.push((
        "corrupt image in the middle",
        run(&[k]),
        format!(
            "error: {}: frame 2: cannot read the image header: unexpected end of file (--skip-bad-frames leaves such frames out)",
            s(&f[2])
        ),
    ));
    std::fs::write(&f[2], b"").unwrap();
    rows.push((
        "empty image in the middle",
        run(&[k]),
        format!(
            "error: {}: frame 2: empty file (0 bytes) (--skip-bad-frames leaves such frames out)",
            s(&f[2])
        ),
    ));
    std::fs::write(
        &f[2],
        png(image::DynamicImage::ImageRgb8(rgb_pattern(30, 24))),
    )
    .unwrap();
    rows.push((
        "frames of different sizes",
        run(&[k]),
        format!("error: {}: frame 2 is 30x24, but frame 0 ({}) is 32x24: all images of a sequence must have one size (--skip-bad-frames leaves such frames out)", s(&f[2]), s(&f[0])),
    ));
    rows.push((
        "frames of different sizes, named by their index in the sequence (as in frames.csv)",
        run(&[k, "--frames", "1:"]),
        format!("error: {}: frame 2 is 30x24, but frame 1 ({}) is 32x24: all images of a sequence must have one size (--skip-bad-frames leaves such frames out)", s(&f[2]), s(&f[1])),
    ));
    std::fs::copy(&f[1], &f[2]).unwrap();

    // Output folders that cannot be written: found before the GPU starts.
    let file = tmp.path("a-file");
    std::fs::write(&file, "x").unwrap();
    let bad_out = |o: &Path| {
        cli_error(&posefm(&[
            "run",
            "-q",
            "--weights",
            w,
            "--images",
            s(&seq),
            k,
            "--out",
            s(o),
        ]))
    };
    rows.push((
        "output folder is a file",
        bad_out(&file),
        format!(
            "error: {}: cannot be the output folder: it exists and is not a folder",
            s(&file)
        ),
    ));
    let under = file.join("out");
    rows.push((
        "output folder under a file",
        bad_out(&under),
        format!(
            "error: {}: cannot create the output folder: Not a directory (os error 20)",
            s(&under)
        ),
    ));
    if cfg!(target_os = "linux") {
        rows.push(("output folder in /proc", bad_out(Path::new("/proc/posefm-out")), "error: /proc/posefm-out: cannot create the output folder: No such file or directory (os error 2)".into()));
    }
    let ro = tmp.path("read-only");
    std::fs::create_dir_all(&ro).unwrap();
    set_mode(&ro, 0o555);
    if std::fs::write(ro.join("probe"), "").is_ok() {
        println!("running as root: a read-only folder is writable, row left out");
    } else {
        rows.push((
            "read-only output folder",
            bad_out(&ro),
            format!(
                "error: {}: cannot write into the output folder: Permission denied (os error 13)",
                s(&ro)
            ),
        ));
    }
    let flo_out = file.join("ab.flo");
    rows.push((
        "flow --out under a file",
        cli_error(&posefm(&[
            "flow",
            "--weights",
            w,
            "--img1",
            s(&f[0]),
            "--img2",
            s(&f[1]),
            "--out",
            s(&flo_out),
        ])),
        format!(
            "error: {}: cannot be the output folder: it exists and is not a folder",
            s(&file)
        ),
    ));

    // Weights.
    rows.push((
        "missing weights",
        run(&[k]),
        "error: /nonexistent/w.safetensors: No such file or directory (os error 2)".into(),
    ));
    rows.push((
        "weights file is a folder",
        cli_error(&posefm(&[
            "run",
            "-q",
            "--weights",
            s(&seq),
            "--images",
            s(&seq),
            k,
            "--out",
            s(&out),
        ])),
        format!("error: {}: Is a directory (os error 21)", s(&seq)),
    ));
    let nan = tmp.path("nan.safetensors");
    let mut t = flow_tensors();
    t[0].3[0..4].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(&nan, st_file(&t)).unwrap();
    rows.push((
        "NaN weights (inspect)",
        cli_error(&posefm(&["inspect", s(&nan)])),
        format!(
            "error: {}: tensor flowNet.conv1a.0.weight holds a non-finite value (NaN) at element 0",
            s(&nan)
        ),
    ));
    rows.push((
        "flow-only weights (run)",
        {
            t[0].3[0..4].copy_from_slice(&0.5f32.to_le_bytes());
            std::fs::write(&nan, st_file(&t)).unwrap();
            cli_error(&posefm(&["run", "-q", "--weights", s(&nan), "--images", s(&seq), k, "--out", s(&out)]))
        },
        format!("error: {}: holds only flowNet.*: `posefm run` needs PoseFM (poseNet.*) or TartanVO (flowPoseNet.*) weights", s(&nan)),
    ));

    // A pair of different sizes, found before the weights are read.
    let small = tmp.path("small.png");
    std::fs::write(
        &small,
        png(image::DynamicImage::ImageLuma16(
            image::ImageBuffer::from_pixel(16, 12, image::Luma([999u16])),
        )),
    )
    .unwrap();
    rows.push((
        "pair of different sizes (flow)",
        cli_error(&posefm(&[
            "flow",
            "--weights",
            w,
            "--img1",
            s(&f[0]),
            "--img2",
            s(&small),
            "--out",
            s(&tmp.path("ab.flo")),
        ])),
        format!(
            "error: {} is 32x24 but {} is 16x12: the two images of a pair must have one size",
            s(&f[0]),
            s(&small)
        ),
    ));

    // Other values.
    rows.push((
        "--samples 0",
        usage(&[k, "--samples", "0"]),
        "error: invalid value '0' for '--samples <M>': expected a whole number of samples per pair; samples = 0: must be between 1 and 4096 (see --help)".into(),
    ));
    rows.push((
        "--steps 1",
        usage(&[k, "--steps", "1"]),
        "error: invalid value '1' for '--steps <N>': expected a whole number of points of the time grid; steps (num_t) = 1: must be between 2 and 1000 (see --help)".into(),
    ));
    rows.push((
        "--frames 3:1",
        usage(&[k, "--frames", "3:1"]),
        "error: invalid value '3:1' for '--frames <START:END>': expected START:END, START: or :END (frame indices from 0, END excluded); 3:1 holds no frame: END must be greater than START (see --help)".into(),
    ));
    rows.push((
        "--frames past the end",
        run(&[k, "--frames", "2:9"]),
        "error: --frames 2:9: the sequence has frames 0..4".into(),
    ));
    let eval_ref = tmp.path("ref.tum");
    std::fs::write(&eval_ref, "0 0 0 0 0 0 0 1\n1 inf 0 0 0 0 0 1\n").unwrap();
    rows.push((
        "eval: infinite position",
        cli_error(&posefm(&[
            "eval",
            "--ref",
            s(&eval_ref),
            "--est",
            s(&eval_ref),
        ])),
        format!("error: {}:2: 'inf' is not a finite number", s(&eval_ref)),
    ));
    rows.push((
        "eval: --plot without covariances",
        usage_error(&posefm(&[
            "eval",
            "--ref",
            s(&eval_ref),
            "--est",
            s(&eval_ref),
            "--plot",
            s(&tmp.path("r.png")),
        ])),
        "error: the following required arguments were not provided: <--cov <FILE>|--run <DIR>> (usage: posefm eval --ref <FILE> --plot <FILE> <--est <FILE>|--run <DIR>> <--cov <FILE>|--run <DIR>>; see --help)".into(),
    ));
    let eval_gt = tmp.path("gt.tum");
    std::fs::write(
        &eval_gt,
        "0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n2 2 1 0 0 0 0 1\n",
    )
    .unwrap();
    let run_dir = tmp.path("rundir");
    std::fs::create_dir_all(&run_dir).unwrap();
    std::fs::copy(&eval_gt, run_dir.join("trajectory.tum")).unwrap();
    let eval_run = || {
        cli_error(&posefm(&[
            "eval",
            "--ref",
            s(&eval_gt),
            "--run",
            s(&run_dir),
        ]))
    };
    rows.push((
        "eval --run: no covariances.csv",
        eval_run(),
        format!(
            "error: --run {}: No such file or directory (os error 2)",
            s(&run_dir.join("covariances.csv"))
        ),
    ));
    let no_est = tmp.path("nosuch.tum");
    rows.push((
        "eval --est: no such file",
        cli_error(&posefm(&[
            "eval",
            "--ref",
            s(&eval_gt),
            "--est",
            s(&no_est),
        ])),
        format!(
            "error: --est {}: No such file or directory (os error 2)",
            s(&no_est)
        ),
    ));
    let mut cov_text = covariances_header() + "\n";
    for (p, t) in [(0, "0,1"), (1, "1,2")] {
        cov_text.push_str(&format!("{p},{t},{}\n", identity_entries().join(",")));
    }
    std::fs::write(run_dir.join("covariances.csv"), &cov_text).unwrap();
    std::fs::write(
        run_dir.join("motions.csv"),
        "pair,t0,t1,tx,ty,tz,rx,ry,rz,std_tx,std_ty,std_tz,std_rx,std_ry,std_rz\n0,0,2,1,0,0,0,0,0,1,1,1,1,1,1\n1,2,3,1,0,0,0,0,0,1,1,1,1,1,1\n",
    )
    .unwrap();
    rows.push((
        "eval --run: motions.csv of another run",
        eval_run(),
        format!(
            "error: pair 0 is frames 0 to 2 in {} but 0 to 1 in {}: they must be of one run",
            s(&run_dir.join("motions.csv")),
            s(&run_dir.join("covariances.csv"))
        ),
    ));
    rows.push((
        "eval: --max-diff -1",
        usage_error(&posefm(&[
            "eval",
            "--ref",
            s(&eval_ref),
            "--est",
            s(&eval_ref),
            "--max-diff=-1",
        ])),
        "error: invalid value '-1' for '--max-diff <SECONDS>': expected a non-negative number of seconds (see --help)".into(),
    ));

    // Files that never end, are too large, or are not text.
    let run_k = |extra: &[&str]| run(&[&[k][..], extra].concat());
    if Path::new("/dev/zero").exists() {
        rows.push(("calibration is /dev/zero", run(&["--calib", "/dev/zero"]), "error: /dev/zero: more than the 268435456 bytes a text file may have (not a regular file; read up to the limit)".into()));
        rows.push(("--x0 /dev/zero", run_k(&["--x0", "/dev/zero"]), "error: /dev/zero: more than the 268435456 bytes a text file may have (not a regular file; read up to the limit)".into()));
        rows.push(("--gt /dev/zero", run_k(&["--gt", "/dev/zero"]), "error: /dev/zero: more than the 268435456 bytes a text file may have (not a regular file; read up to the limit)".into()));
        rows.push((
            "flow --img1 /dev/zero",
            cli_error(&posefm(&["flow", "--weights", w, "--img1", "/dev/zero", "--img2", s(&f[1]), "--out", s(&tmp.path("ab.flo"))])),
            "error: /dev/zero: more than the 268435456 bytes an image file may have (not a regular file; read up to the limit)".into(),
        ));
    }
    let huge = tmp.path("huge.safetensors");
    std::fs::File::create(&huge)
        .unwrap()
        .set_len(3 << 30)
        .unwrap(); // sparse: no disk used
    rows.push((
        "3 GiB weights file",
        cli_error(&posefm(&["inspect", s(&huge)])),
        format!(
            "error: {}: 3221225472 bytes, more than the 2147483648 bytes a weights file may have",
            s(&huge)
        ),
    ));
    let latin1 = tmp.path("latin1.txt");
    std::fs::write(
        &latin1,
        b"# Kalibrierung f\xfcr Kamera 1\n320 320 320 240\n",
    )
    .unwrap();
    rows.push((
        "calibration not UTF-8",
        run(&["--calib", s(&latin1)]),
        format!(
            "error: {}: not a text file (invalid UTF-8 at byte 16)",
            s(&latin1)
        ),
    ));

    // Usage errors: one line as well, exit code 2.
    rows.push(("unknown option", usage_error(&posefm(&["run", "--weights", w, "--bogus"])), "error: unexpected argument '--bogus' found (usage: posefm run --weights <FILE> --out <DIR> <--images <DIR>|--dataset <KIND> <PATH>|--bag <FILE>|--video <SOURCE>>; see --help)".into()));
    rows.push(("invalid number", usage(&[k, "--samples", "ten"]), "error: invalid value 'ten' for '--samples <M>': expected a whole number of samples per pair (see --help)".into()));

    check_table(&rows);
    assert!(
        !out.exists() || std::fs::read_dir(&out).unwrap().next().is_none(),
        "nothing written on error"
    );
    set_mode(&ro, 0o755);
}

#[cfg(unix)]
fn set_mode(p: &Path, mode: u32) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).unwrap();
}

#[cfg(not(unix))]
fn set_mode(p: &Path, mode: u32) {
    let mut perm = std::fs::metadata(p).unwrap().permissions();
    perm.set_readonly(mode & 0o200 == 0);
    std::fs::set_permissions(p, perm).unwrap();
}

/// stdout closed early (`posefm inspect w | head -1`): an error line, not a panic.
#[cfg(unix)]
#[test]
fn closed_stdout_is_an_error_not_a_panic() {
    let tmp = TempDir::new("pipe");
    let w = tmp.path("flow.safetensors");
    std::fs::write(&w, st_file(&flow_tensors())).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_posefm"))
        .args(["inspect", s(&w)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // the reader goes away before posefm writes
    let o = child.wait_with_output().unwrap();
    assert_eq!(cli_error(&o), "error: stdout: Broken pipe (os error 32)");
}

// ---------------------------------------------------------------- device trouble (CLI)

/// `--adapter NAME` that matches nothing, and no adapter at all (the Vulkan loader pointed at a
/// driver list that does not exist): one clear line, exit code 1, no hang.
#[test]
fn missing_adapters_give_one_clear_line() {
    let tmp = TempDir::new("adapter");
    let f = frames(&tmp.path("seq"));
    let w = tmp.path("w.safetensors");
    std::fs::write(&w, st_file(&flow_tensors())).unwrap();
    let flow = |extra: &[&str], env: &[(&str, &str)]| {
        cli_error(&posefm_env(
            &[
                &[
                    "flow",
                    "--weights",
                    s(&w),
                    "--img1",
                    s(&f[0]),
                    "--img2",
                    s(&f[1]),
                    "--out",
                    s(&tmp.path("ab.flo")),
                ][..],
                extra,
            ]
            .concat(),
            env,
        ))
    };
    let available = posefm::gpu::list_adapters().join(", ");
    assert!(!available.is_empty(), "these tests need an adapter");
    let none = [
        ("VK_ICD_FILENAMES", "/nonexistent/icd.json"),
        ("VK_DRIVER_FILES", "/nonexistent/icd.json"),
        ("WGPU_BACKEND", "vulkan"),
    ];
    let no_adapter = "error: no GPU adapter found (Vulkan, Metal or DX12); on Linux without a GPU install Mesa lavapipe: apt-get install mesa-vulkan-drivers";
    let mut rows = vec![
        (
            "--adapter no-such-gpu",
            flow(&["--adapter", "no-such-gpu"], &[]),
            format!("error: no GPU adapter matches 'no-such-gpu'; available: {available}"),
        ),
        (
            "POSEFM_ADAPTER=no-such-gpu",
            flow(&[], &[("POSEFM_ADAPTER", "no-such-gpu")]),
            format!("error: no GPU adapter matches 'no-such-gpu'; available: {available}"),
        ),
    ];
    if cfg!(target_os = "linux") {
        rows.push((
            "no adapter at all (flow)",
            flow(&[], &none),
            no_adapter.to_string(),
        ));
        rows.push((
            "no adapter at all (--adapter x)",
            flow(&["--adapter", "x"], &none),
            no_adapter.to_string(),
        ));
        rows.push((
            "no adapter at all (adapters)",
            cli_error(&posefm_env(&["adapters"], &none)),
            no_adapter.to_string(),
        ));
    }
    check_table(&rows);
}

// ------------------------------------------------------------------------------ GPU

fn gpu_engine() -> Engine {
    Engine::new(
        common::ctx(),
        &synth::synth_weights(ModelKind::PoseFm, 7),
        SamplerConfig {
            samples: 2,
            num_t: 2,
            ..Default::default()
        },
    )
    .unwrap()
}

/// Runs `f` on a thread and fails the test if it does not finish in `secs` (a hang).
fn within<T: Send + 'static>(secs: u64, what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(std::time::Duration::from_secs(secs))
        .unwrap_or_else(|_| panic!("{what}: no answer within {secs} s (a hang)"))
}

/// A pair of different sizes, an image beyond the adapter's buffer limits, a lost device: clear
/// errors, no panic, no hang; a lost device stays lost.
#[test]
fn gpu_device_trouble_gives_clear_errors() {
    let k = Intrinsics::new(320.0, 320.0, 320.0, 240.0).unwrap();
    let flow = vec![0.1f32; 2 * 112 * 160];
    let mut engine = gpu_engine();
    let (a, b) = (
        Image::from_rgb8(64, 48, &vec![9; 64 * 48 * 3]).unwrap(),
        Image::from_rgb8(32, 24, &vec![9; 32 * 24 * 3]).unwrap(),
    );
    assert_eq!(
        err(engine.estimate(&a, &b, &k)),
        "the two images differ in size: 64x48 and 32x24"
    );
    assert_eq!(
        err(engine.flow(&b, &a).map(|f| f.width)),
        "the two images differ in size: 32x24 and 64x48"
    );
    assert_eq!(
        err(engine.estimate_from_flow(&flow[1..], (640, 480), &k)),
        "flow: upload of 35839 values into a 2x112x160 tensor (expected 2x112x160)"
    );
    assert_eq!(
        err(engine.estimate_from_flow(&flow, (0, 480), &k)),
        "image of size 0x480"
    );

    // Beyond the limits: an image whose RGBA8 upload exceeds the largest storage buffer.
    let limits = &engine.ctx.gpu.limits;
    let limit = limits
        .max_storage_buffer_binding_size
        .min(limits.max_buffer_size);
    let side = ((limit / 4) as f64).sqrt() as u32 + 1;
    if side <= 12_000 {
        let big = Image::from_rgb8(
            side,
            side,
            &vec![100; (3 * side as u64 * side as u64) as usize],
        )
        .unwrap();
        let bytes = 4 * side as u64 * side as u64;
        let want = format!("image {side}x{side} needs {bytes} bytes on the GPU (RGBA8), over the adapter's limit of {limit} bytes per storage buffer ({}); downscale the images", engine.ctx.gpu.info.name);
        assert_eq!(err(engine.estimate(&big, &big, &k)), want);
        drop(big);
        let m = engine.estimate_from_flow(&flow, (640, 480), &k).unwrap();
        assert!(
            m.mean.iter().all(|v| v.is_finite()),
            "the engine still works after refusing the image"
        );
    } else {
        println!("the adapter's buffer limit ({limit} bytes) would need a {side}x{side} image: limit row left out");
    }

    // A lost device: every later call fails at once with the same clear error.
    let engine = within(120, "a lost device", move || {
        let mut engine = engine;
        engine.ctx.gpu.device.destroy();
        let first = err(engine.estimate_from_flow(&flow, (640, 480), &k));
        assert_eq!(
            first,
            "GPU device lost: Destroyed; the device never comes back: build a new Context and Engine, or stream with Odometry::recover"
        );
        assert_eq!(err(engine.estimate_from_flow(&flow, (640, 480), &k)), first);
        assert_eq!(err(engine.flow(&a, &a).map(|f| f.width)), first);
        assert_eq!(err(engine.last_flow().map(|f| f.width)), first);
        println!("lost device: {first}");
        engine
    });
    let mut odo = engine.odometry(k);
    let e = within(60, "a stream on a lost device", move || {
        err(odo.push(&Image::from_rgb8(64, 48, &vec![9; 64 * 48 * 3]).unwrap()))
    });
    assert!(e.starts_with("GPU device lost: Destroyed"), "{e}");
}

/// The CLI on an image beyond the adapter's limits: one line, exit code 1.
#[test]
fn gpu_cli_image_beyond_limits() {
    let ctx = common::ctx();
    let limit = ctx
        .gpu
        .limits
        .max_storage_buffer_binding_size
        .min(ctx.gpu.limits.max_buffer_size);
    let name = ctx.gpu.info.name.clone();
    drop(ctx);
    let side = ((limit / 4) as f64).sqrt() as u32 + 1;
    if side > 12_000 {
        println!(
            "the adapter's buffer limit ({limit} bytes) would need a {side}x{side} image: left out"
        );
        return;
    }
    let tmp = TempDir::new("limits");
    let big = tmp.path("big.png");
    std::fs::write(
        &big,
        png(image::DynamicImage::ImageLuma8(
            image::GrayImage::from_pixel(side, side, image::Luma([77])),
        )),
    )
    .unwrap();
    let w = tmp.path("w.safetensors");
    std::fs::write(&w, st_file(&flow_tensors())).unwrap();
    let o = posefm(&[
        "flow",
        "--weights",
        s(&w),
        "--img1",
        s(&big),
        "--img2",
        s(&big),
        "--out",
        s(&tmp.path("ab.flo")),
    ]);
    let bytes = 4 * side as u64 * side as u64;
    assert_eq!(
        cli_error(&o),
        format!("error: image {side}x{side} needs {bytes} bytes on the GPU (RGBA8), over the adapter's limit of {limit} bytes per storage buffer ({name}); downscale the images")
    );
}

/// The preprocessing of unusual images: RGBA with varying alpha, grayscale and 16-bit images
/// give the same network input as the RGB8 image they convert to (alpha is ignored). (The
/// enlargement itself is checked against OpenCV in tests/preprocess.rs and tests/kernels.rs.)
#[test]
fn gpu_preprocessing_of_converted_and_small_images() {
    use posefm::gpu::{GpuTensor, Plan};
    use posefm::ops::{self, ImageUpload};
    let ctx = common::ctx();
    let prep = |img: &Image| -> Vec<f32> {
        let crop = Crop::new(img.width, img.height, 640, 448).unwrap();
        let up = ImageUpload::new(&ctx.gpu, img.width, img.height).unwrap();
        up.write(&ctx.gpu, &img.rgba).unwrap();
        let out = GpuTensor::new(&ctx.gpu, "out", 3, 448, 640).unwrap();
        let mut plan = Plan::default();
        ops::preprocess(&ctx, &mut plan, "prep", &up, &crop, None, &out).unwrap();
        plan.run(&ctx.gpu).unwrap();
        out.read(&ctx.gpu).unwrap()
    };
    // 97x61: enlarged by 448/61 to 712x448, cropped at x = 36.
    let rgb = rgb_pattern(97, 61);
    let base = prep(&Image::decode(&png(rgb.clone().into())).unwrap());
    let rgba = image::RgbaImage::from_fn(97, 61, |x, y| {
        let p = rgb.get_pixel(x, y).0;
        image::Rgba([p[0], p[1], p[2], (x * 3 + y) as u8])
    });
    assert_eq!(
        prep(&Image::decode(&png(rgba.into())).unwrap()),
        base,
        "RGBA: alpha ignored"
    );
    let rgb16 = image::ImageBuffer::<image::Rgb<u16>, Vec<u16>>::from_fn(97, 61, |x, y| {
        image::Rgb(
            rgb.get_pixel(x, y)
                .0
                .map(|v| (v as u16 * 257).saturating_add(100)),
        )
    });
    assert_eq!(
        prep(&Image::decode(&png(rgb16.into())).unwrap()),
        base,
        "RGB 16-bit"
    );
    let gray = image::GrayImage::from_fn(97, 61, |x, y| image::Luma([rgb.get_pixel(x, y)[1]]));
    let grey_rgb = image::RgbImage::from_fn(97, 61, |x, y| image::Rgb([rgb.get_pixel(x, y)[1]; 3]));
    assert_eq!(
        prep(&Image::decode(&png(gray.into())).unwrap()),
        prep(&Image::decode(&png(grey_rgb.into())).unwrap()),
        "grayscale"
    );
}

/// Bad ROS 2 bags (tests/fixtures/bags/gen_bags.py): every error names the bag, and where a
/// message is at fault its topic and index; all found before the weights are read.
#[test]
fn bad_bags_table() {
    let tmp = TempDir::new("bags");
    let bags = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bags");
    let (single, bad, cameras, none) = (
        bags.join("single.mcap"),
        bags.join("bad.mcap"),
        bags.join("cameras.mcap"),
        bags.join("none.mcap"),
    );
    let out = tmp.path("out");
    let k = "--intrinsics=200,210,16,12";
    let run = |bag: &Path, extra: &[&str]| {
        // -q: the note saying which camera was read would be a second line.
        let args = [
            "run",
            "-q",
            "--weights",
            "/nonexistent/w.safetensors",
            "--out",
            s(&out),
        ];
        cli_error(&posefm(&[&args[..], &["--bag", s(bag)], extra].concat()))
    };
    let cut = tmp.path("cut.mcap");
    std::fs::write(&cut, &std::fs::read(&single).unwrap()[..6000]).unwrap();
    let not_mcap = tmp.path("frame.mcap");
    std::fs::write(
        &not_mcap,
        png(image::DynamicImage::ImageRgb8(rgb_pattern(4, 4))),
    )
    .unwrap();
    let two = tmp.path("split");
    std::fs::create_dir_all(&two).unwrap();
    for name in ["a_0.mcap", "a_1.mcap"] {
        std::fs::copy(&single, two.join(name)).unwrap();
    }
    let attachment =
        common::repo("tests/fixtures/fuzz/bag-attachment-shorter-than-its-header.mcap");
    let folder_mcap = tmp.path("odometry.mcap");
    std::fs::create_dir_all(&folder_mcap).unwrap();
    let image_topics = "/garbled/image_raw (sensor_msgs/msg/Image, 3 messages), /yuv/image_raw (sensor_msgs/msg/Image, 3 messages), /short/image_raw (sensor_msgs/msg/Image, 3 messages), /tiff/image_raw/compressed (sensor_msgs/msg/CompressedImage, 3 messages), /cutjpeg/image_raw/compressed (sensor_msgs/msg/CompressedImage, 3 messages)";
    let (b, c) = (s(&bad), s(&cut));
    let rows = vec![
        ("truncated bag", run(&cut, &[k]), format!("error: {c}: frame 2: /cam/image_raw message 2: the bag cannot be read from here on (truncated or corrupt): MCAP file ended in the middle of a record (--skip-bad-frames leaves such frames out)")),
        ("truncated bag (bag-info)", cli_error(&posefm(&["bag-info", c])), format!("error: {c}: truncated or corrupt after message 1 of /cam/image_raw: MCAP file ended in the middle of a record")),
        ("unknown encoding", run(&bad, &["--topic", "/yuv/image_raw", k]), format!("error: {b}: frame 1: /yuv/image_raw message 1: encoding 'yuv422' is not supported (rgb8, bgr8, rgba8, bgra8, mono8 or mono16) (--skip-bad-frames leaves such frames out)")),
        ("data shorter than the image", run(&bad, &["--topic", "/short/image_raw", k]), format!("error: {b}: frame 1: /short/image_raw message 1: data holds 2299 bytes, but 24 rows of step 96 are 2304 bytes (--skip-bad-frames leaves such frames out)")),
        ("CDR that does not parse", run(&bad, &["--topic", "/garbled/image_raw", k]), format!("error: {b}: frame 1: /garbled/image_raw message 1: CDR: header.frame_id claims 1000 element(s) of 1 byte(s) at byte 12, but only 3 bytes follow (--skip-bad-frames leaves such frames out)")),
        ("unknown compressed format", run(&bad, &["--topic", "/tiff/image_raw/compressed", k]), format!("error: {b}: frame 1: /tiff/image_raw/compressed message 1: format 'tiff' is not supported (jpeg or png) (--skip-bad-frames leaves such frames out)")),
        ("no camera info", run(&bad, &["--topic", "/short/image_raw"]), format!("error: {b}: no sensor_msgs/msg/CameraInfo on /short/camera_info (CameraInfo topics: /yuv/camera_info): pass the camera with --calib FILE or --intrinsics fx,fy,cx,cy")),
        ("no such topic", run(&bad, &["--topic", "/nope"]), format!("error: {b}: no topic /nope; image topics: {image_topics}")),
        ("topic of another type", run(&bad, &["--topic", "/yuv/camera_info"]), format!("error: {b}: topic /yuv/camera_info holds sensor_msgs/msg/CameraInfo, not sensor_msgs/msg/Image or CompressedImage; image topics: {image_topics}")),
        ("several image topics", run(&cameras, &[]), format!("error: {}: 9 image topics: /rgb8/image_raw (sensor_msgs/msg/Image, 3 messages), /bgr8/image_raw (sensor_msgs/msg/Image, 3 messages), /rgba8/image_raw (sensor_msgs/msg/Image, 3 messages), /bgra8/image_raw (sensor_msgs/msg/Image, 3 messages), /mono8/image_raw (sensor_msgs/msg/Image, 3 messages), /mono16/image_raw (sensor_msgs/msg/Image, 3 messages), /mono16be/image_raw (sensor_msgs/msg/Image, 3 messages), /jpeg/image_raw/compressed (sensor_msgs/msg/CompressedImage, 3 messages), /png/image_raw/compressed (sensor_msgs/msg/CompressedImage, 3 messages); choose one with --topic", s(&cameras))),
        ("no image topic", run(&none, &[]), format!("error: {}: no sensor_msgs/msg/Image or CompressedImage topic in CDR (topics: /cam/camera_info (sensor_msgs/msg/CameraInfo))", s(&none))),
        // Found by fuzzing: mcap's parser panics on this attachment, which a bag is not read for.
        ("attachment shorter than its header", cli_error(&posefm(&["bag-info", s(&attachment)])), format!("error: {}: truncated or corrupt before the first message: record with opcode 00 length exceeds limit: `3819052484010180608`", s(&attachment))),
        ("not an MCAP file", run(&not_mcap, &[]), format!("error: {}: not an MCAP file (it does not start with the MCAP magic; a ROS 2 bag in the sqlite3 format converts with `ros2 bag convert`)", s(&not_mcap))),
        ("folder of a split bag", run(&two, &[]), format!("error: {}: 2 .mcap files (a split bag): pass one of them", s(&two))),
        ("--odometry-out a folder", run(&single, &[k, "--odometry-out", s(&folder_mcap)]), format!("error: {}: --odometry-out is a folder, not a .mcap file", s(&folder_mcap))),
        ("--topic without --bag", usage_error(&posefm(&["run", "--weights", "w", "--out", s(&out), "--images", s(&two), "--topic", "/x"])), "error: the argument '--images <DIR>' cannot be used with '--topic <TOPIC>' (usage: posefm run --weights <FILE> --out <DIR> <--images <DIR>|--dataset <KIND> <PATH>|--bag <FILE>|--video <SOURCE>>; see --help)".into()),
    ];
    check_table(&rows);
    assert!(
        !out.exists() || std::fs::read_dir(&out).unwrap().next().is_none(),
        "nothing written on error"
    );
}

/// `--skip-bad-frames` before the GPU starts: frames whose header does not read, or whose size
/// differs from the first readable frame, are set aside with the reason; skipped.csv quotes what
/// needs quoting.
#[test]
fn skip_bad_frames_prescan_and_skipped_csv() {
    let tmp = TempDir::new("prescan");
    let dir = tmp.path("seq");
    let f = frames(&dir);
    let extra = dir.join("frame4.png");
    std::fs::write(&f[0], b"GIF89a").unwrap();
    std::fs::write(
        &f[2],
        png(image::DynamicImage::ImageRgb8(rgb_pattern(30, 24))),
    )
    .unwrap();
    std::fs::write(&extra, b"").unwrap();
    let seq = posefm::io::dataset::images(
        &dir,
        Intrinsics::new(1.0, 1.0, 0.0, 0.0).unwrap(),
        Some((0, None)),
    )
    .unwrap();
    // As if the folder's frames were 10 to 14 of a longer sequence: messages name frames so.
    let frames: Vec<_> = (seq.frames.iter().cloned())
        .map(|mut f| {
            f.index += 10;
            f
        })
        .collect();
    let (size, skipped) = posefm::run::check_images_skipping(&frames).unwrap();
    assert_eq!(size, (32, 24), "the first readable frame sets the size");
    let got: Vec<(usize, String)> = skipped
        .iter()
        .map(|s| (s.frame, s.reason.clone()))
        .collect();
    assert_eq!(
        got,
        [
            (10, "frame 10: cannot read the image header: The image format Gif is not supported".to_string()),
            (12, format!("frame 12 is 30x24, but frame 11 ({}) is 32x24: all images of a sequence must have one size", s(&f[1]))),
            (14, "frame 14: empty file (0 bytes)".to_string()),
        ]
    );
    let csv = posefm::run::skipped_csv(&skipped);
    assert_eq!(
        csv,
        format!(
            "frame,path,reason\n10,{},frame 10: cannot read the image header: The image format Gif is not supported\n12,{},\"frame 12 is 30x24, but frame 11 ({}) is 32x24: all images of a sequence must have one size\"\n14,{},frame 14: empty file (0 bytes)\n",
            s(&f[0]),
            s(&f[2]),
            s(&f[1]),
            s(&extra)
        )
    );
    std::fs::write(&f[1], b"").unwrap();
    std::fs::write(&f[3], b"").unwrap();
    assert_eq!(
        err(posefm::run::check_images_skipping(&seq.frames)),
        "1 of 5 frames can be read: at least 2 are needed (with --skip-bad-frames)"
    );
}

// ------------------------------------------------------------------------------ calibration files

/// Every malformed variant of the `--calib` formats (the good files are the fixtures of
/// tests/fixtures/calib, written by the tools; tests/calib_files.rs reads them), each with its
/// exact error; then the same through the CLI for a stated image size of another aspect ratio.
#[test]
fn bad_calibration_files_table() {
    let fixture = |name: &str| {
        std::fs::read_to_string(common::repo(&format!("tests/fixtures/calib/{name}"))).unwrap()
    };
    let parse = |text: &str, origin: &str, camera: Option<&str>| {
        err(calib::parse_camera_file(text, origin, camera).map(|c| c.intrinsics))
    };
    let edits = |name: &str, changes: &[(&str, &str)]| {
        changes.iter().fold(fixture(name), |text, (from, to)| {
            assert!(text.contains(from), "{name} holds '{from}'");
            text.replacen(from, to, 1)
        })
    };
    let edit = |name: &str, from: &str, to: &str| edits(name, &[(from, to)]);
    let (cv_yml, cv_xml, ros, kalibr) = ("c.yml", "c.xml", "ros.yaml", "camchain.yaml");
    let yml = |from: &str, to: &str| parse(&edit("opencv4_radtan.yml", from, to), cv_yml, None);
    let xml = |from: &str, to: &str| parse(&edit("opencv4_radtan.xml", from, to), cv_xml, None);
    let ros_edit = |from: &str, to: &str| parse(&edit("ros_plumb_bob.yaml", from, to), ros, None);
    let chain = |from: &str, to: &str, camera: Option<&str>| {
        parse(&edit("kalibr_camchain.yaml", from, to), kalibr, camera)
    };
    let formats = calib::FORMATS;
    let rows = vec![
        ("OpenCV YAML: no camera_matrix", yml("camera_matrix:", "camera_matrx:"), "c.yml: OpenCV FileStorage YAML: no camera_matrix".to_string()),
        ("OpenCV YAML: 8 values for 3x3", yml(" 0., 0., 1. ]", " 0., 0. ]"), "c.yml:9: OpenCV FileStorage YAML: camera_matrix.data: rows x cols = 3 x 3 needs 9 values, got 8".into()),
        ("OpenCV YAML: not a number", yml("457.29613999999998", "457.29.6"), "c.yml:10: OpenCV FileStorage YAML: camera_matrix.data: '457.29.6' is not a finite number".into()),
        ("OpenCV YAML: no rows", yml("   rows: 1\n", ""), "c.yml: OpenCV FileStorage YAML: no distortion_coefficients.rows".into()),
        (
            "OpenCV YAML: 7 coefficients",
            parse(&edits("opencv4_radtan.yml", &[("cols: 5", "cols: 7"), ("0.0012340000000000001 ]", "0.0012340000000000001, 0., 0. ]")]), cv_yml, None),
            "c.yml:11: OpenCV FileStorage YAML: distortion_coefficients: 7 coefficients: posefm reads 4 or 5 (k1 k2 p1 p2 [k3]), 8 (k1 k2 p1 p2 k3 k4 k5 k6), or 12 or 14 whose thin prism and tilt terms are zero".into(),
        ),
        (
            "OpenCV YAML: thin prism terms",
            parse(&edits("opencv4_rational.yml", &[("cols: 8", "cols: 12"), ("0.050000000000000003 ]", "0.050000000000000003, 0.001, 0., 0., 0. ]")]), cv_yml, None),
            "c.yml:10: OpenCV FileStorage YAML: distortion_coefficients: 12 coefficients: posefm reads 4 or 5 (k1 k2 p1 p2 [k3]), 8 (k1 k2 p1 p2 k3 k4 k5 k6), or 12 or 14 whose thin prism and tilt terms are zero".into(),
        ),
        (
            "OpenCV YAML: rational_polynomial with thin prism terms",
            parse(&edits("opencv4_rational.yml", &[("cols: 8", "cols: 12"), ("0.050000000000000003 ]", "0.050000000000000003, 0.001, 0., 0., 0. ]\ndistortion_model: rational_polynomial")]), cv_yml, None),
            "c.yml:10: OpenCV FileStorage YAML: distortion_coefficients: distortion model rational_polynomial takes k1 k2 p1 p2 k3 k4 k5 k6 (8 values), got 12 values".into(),
        ),
        ("OpenCV YAML: skew", yml("data: [ 458.65431999999998, 0.,", "data: [ 458.65431999999998, 0.5,"), "c.yml:5: OpenCV FileStorage YAML: camera_matrix: [458.65432 0.5 367.21532 0 457.29614 248.37541 0 0 1] is not a pinhole camera matrix [fx 0 cx, 0 fy cy, 0 0 1] (no skew)".into()),
        ("OpenCV YAML: width without height", yml("image_height: 480\n", ""), "c.yml: OpenCV FileStorage YAML: no image_height".into()),
        ("OpenCV YAML: unknown model", parse(&format!("{}distortion_model: kannala_brandt8\n", fixture("opencv4_radtan.yml")), cv_yml, None), "c.yml:17: OpenCV FileStorage YAML: distortion_model: unknown model 'kannala_brandt8' (posefm reads plumb_bob, rational_polynomial, equidistant)".into()),
        ("OpenCV YAML: unclosed list", yml("0.0012340000000000001 ]", "0.0012340000000000001"), "c.yml:15: YAML: a '[' or '{' that is never closed".into()),
        ("OpenCV XML: not a number", xml("<dt>d</dt>\n  <data>\n    458.65431999999998", "<dt>d</dt>\n  <data>\n    fx"), "c.xml:10: OpenCV FileStorage XML: camera_matrix.data: 'fx' is not a finite number".into()),
        (
            "OpenCV XML: no data",
            parse(&edits("opencv4_radtan.xml", &[("<data>\n    -0.28", "<dat>\n    -0.28"), ("</data></distortion_coefficients>", "</dat></distortion_coefficients>")]), cv_xml, None),
            "c.xml: OpenCV FileStorage XML: no distortion_coefficients.data".into(),
        ),
        ("OpenCV XML: width 0", xml("<image_width>752</image_width>", "<image_width>0</image_width>"), "c.xml:3: OpenCV FileStorage XML: image_width: '0' is not a positive whole number of pixels".into()),
        ("OpenCV XML: element not closed", xml("</camera_matrix>", "</camera_matrx>"), "c.xml:11: XML: </camera_matrx> closes <camera_matrix>".into()),
        ("XML: another root", parse("<?xml version=\"1.0\"?>\n<calibration><fx>1</fx></calibration>\n", cv_xml, None), format!("c.xml: an XML file whose root is <calibration>, not OpenCV FileStorage's <opencv_storage>; --calib reads {formats}")),
        ("ROS: no image_height", ros_edit("image_height: 480\n", ""), "ros.yaml: ROS camera_info YAML: no image_height".into()),
        ("ROS: no camera_matrix.data", ros_edit("  data: [458.65432,", "  dat: [458.65432,"), "ros.yaml: ROS camera_info YAML: no camera_matrix.data".into()),
        ("ROS: 8 camera_matrix values", ros_edit("  0.     ,   1.     ]", "  0.     ]"), "ros.yaml:7: ROS camera_info YAML: camera_matrix.data: expected 9 values (3 x 3, row-major), got 8".into()),
        ("ROS: not a number", ros_edit("0.073959", "0.07x3959"), "ros.yaml:14: ROS camera_info YAML: distortion_coefficients.data: '0.07x3959' is not a finite number".into()),
        ("ROS: unknown model", ros_edit("distortion_model: plumb_bob", "distortion_model: fisheye62"), "ros.yaml:10: ROS camera_info YAML: distortion_model: unknown model 'fisheye62' (posefm reads plumb_bob, rational_polynomial, equidistant)".into()),
        ("ROS: plumb_bob with 3", ros_edit("data: [-0.283408, 0.073959, 0.000194, 0.000018, 0.001234]", "data: [-0.283408, 0.073959, 0.000194]"), "ros.yaml:14: ROS camera_info YAML: distortion_coefficients.data: distortion model plumb_bob takes k1 k2 p1 p2 [k3] (4 or 5 values), got 3 values".into()),
        ("ROS: rational with 5", ros_edit("distortion_model: plumb_bob", "distortion_model: rational_polynomial"), "ros.yaml:14: ROS camera_info YAML: distortion_coefficients.data: distortion model rational_polynomial takes k1 k2 p1 p2 k3 k4 k5 k6 (8 values), got 5 values".into()),
        ("ROS: zero focal length", ros_edit("data: [458.65432,", "data: [0.,"), "ros.yaml:7: ROS camera_info YAML: camera_matrix.data: intrinsics fx=0 fy=457.29614 cx=367.21532 cy=248.37541: focal lengths must be positive and all values finite".into()),
        ("Kalibr: two cameras, no --camera", parse(&fixture("kalibr_camchain.yaml"), kalibr, None), "camchain.yaml: a Kalibr camchain with 2 cameras (cam0, cam1): choose one with --camera".into()),
        ("Kalibr: --camera not there", parse(&fixture("kalibr_camchain.yaml"), kalibr, Some("cam2")), "--camera cam2: camchain.yaml has cam0, cam1".into()),
        ("Kalibr: omni camera", chain("camera_model: pinhole", "camera_model: omni", Some("cam0")), "camchain.yaml:4: Kalibr camchain YAML: cam0.camera_model: 'omni' is not supported (posefm reads pinhole cameras)".into()),
        ("Kalibr: fov distortion", chain("distortion_model: radtan", "distortion_model: fov", Some("cam0")), "camchain.yaml:10: Kalibr camchain YAML: cam0.distortion_model: unknown model 'fov' (posefm reads radtan, equidistant, none)".into()),
        ("Kalibr: 3 intrinsics", chain("  - 248.37541\n", "", Some("cam0")), "camchain.yaml:11: Kalibr camchain YAML: cam0.intrinsics: expected 4 values (fu fv pu pv), got 3".into()),
        ("Kalibr: equidistant with 3", chain("  - 0.00658\n  distortion_model: equidistant", "  distortion_model: equidistant", Some("cam1")), "camchain.yaml:41: Kalibr camchain YAML: cam1.distortion_coeffs: distortion model equidistant takes k1 k2 k3 k4 (4 values), got 3 values".into()),
        ("Kalibr: no resolution", chain("  resolution:\n  - 752\n  - 480\n", "", Some("cam0")), "camchain.yaml: Kalibr camchain YAML: no cam0.resolution".into()),
        ("Kalibr: resolution 752.5", chain("  - 752\n", "  - 752.5\n", Some("cam0")), "camchain.yaml:16: Kalibr camchain YAML: cam0.resolution: [752.5 480] is not a width and height in whole pixels".into()),
        ("Kalibr: not a number", chain("  - 457.29614\n", "  - 457.29614x\n", Some("cam0")), "camchain.yaml:13: Kalibr camchain YAML: cam0.intrinsics: '457.29614x' is not a finite number".into()),
        ("--camera with one camera", parse(&fixture("ros_plumb_bob.yaml"), ros, Some("cam1")), "--camera cam1: ros.yaml is a ROS camera_info YAML file, which holds one camera (--camera picks one camera of a Kalibr camchain)".into()),
        ("first line not numbers", parse("fx = 320\nfy = 320\n", "calib.txt", None), format!("calib.txt:1: 'fx = 320' is not a line of numbers (fx fy cx cy [k1 k2 p1 p2 [k3]]), and the file is none of the other formats --calib reads: {formats}")),
        ("JSON camera", parse("{\"fx\": 320, \"fy\": 320}\n", "calib.json", None), format!("calib.json:1: '{{\"fx\": 320, \"fy\": 320}}' is not a line of numbers (fx fy cx cy [k1 k2 p1 p2 [k3]]), and the file is none of the other formats --calib reads: {formats}")),
        ("YAML of something else", parse("fx: 320\nfy: 320\n", "calib.yaml", None), format!("calib.yaml:1: 'fx: 320' is not a line of numbers (fx fy cx cy [k1 k2 p1 p2 [k3]]), and the file is none of the other formats --calib reads: {formats}")),
    ];
    let mut rows = rows;
    // Through the CLI, before the weights are read: 32x24 frames, a 752x480 calibration.
    let tmp = TempDir::new("calib");
    let seq = tmp.path("seq");
    frames(&seq);
    let ros_file = tmp.path("ros.yaml");
    std::fs::write(&ros_file, fixture("ros_plumb_bob.yaml")).unwrap();
    let chain_file = tmp.path("camchain.yaml");
    std::fs::write(&chain_file, fixture("kalibr_camchain.yaml")).unwrap();
    let out = tmp.path("out");
    let run = |extra: &[&str]| {
        let base = [
            "run",
            "-q", // the note saying which camera was read would be a second line
            "--weights",
            "/nonexistent/w.safetensors",
            "--images",
            s(&seq),
            "--out",
            s(&out),
        ];
        cli_error(&posefm(&[&base[..], extra].concat()))
    };
    rows.push((
        "CLI: calibrated at another aspect ratio",
        run(&["--calib", s(&ros_file)]),
        format!("error: {} (ROS camera_info YAML image_width/image_height) states 752x480 but the frames are 32x24: another aspect ratio, so the intrinsics cannot be scaled to the frames", s(&ros_file)),
    ));
    rows.push((
        "CLI: camchain of two without --camera",
        run(&["--calib", s(&chain_file)]),
        format!(
            "error: {}: a Kalibr camchain with 2 cameras (cam0, cam1): choose one with --camera",
            s(&chain_file)
        ),
    ));
    let k = "--intrinsics=200,200,16,12";
    let scale_file = tmp.path("scale.txt");
    std::fs::write(&scale_file, "0.5\n0.5\n").unwrap();
    rows.push((
        "CLI: --scale norms, one too few",
        run(&[k, "--scale", s(&scale_file)]),
        format!(
            "error: {}: 2 translation norms for a sequence of 4 frames: one per pair (3) expected",
            s(&scale_file)
        ),
    ));
    std::fs::write(&scale_file, "0.5\n-0.5\n0.5\n").unwrap();
    rows.push((
        "CLI: --scale negative norm",
        run(&[k, "--scale", s(&scale_file)]),
        format!("error: {}:2: norm -0.5 is negative", s(&scale_file)),
    ));
    std::fs::write(&scale_file, "0 1.5\n10 1.5\n").unwrap();
    rows.push((
        "CLI: --scale speeds, image folder",
        run(&[k, "--scale", s(&scale_file)]),
        format!("error: {}: speeds need the frames' timestamps, and seq has none (an image folder): give one translation norm per pair instead", s(&scale_file)),
    ));
    std::fs::write(&scale_file, "0 1.5 2\n").unwrap();
    rows.push((
        "CLI: --scale 3 columns",
        run(&[k, "--scale", s(&scale_file)]),
        format!("error: {}:1: 3 values: a scale file has one (a pair's translation norm) or two (timestamp speed) per line", s(&scale_file)),
    ));
    rows.push((
        "CLI: unknown --intrinsics name",
        usage_error(&posefm(&["run", "-w", "w", "-o", "out", "-i", "seq", "--intrinsics", "published-euroc"])),
        "error: invalid value 'published-euroc' for '--intrinsics <FX,FY,CX,CY|NAME>': expected fx,fy,cx,cy[,k1,k2,p1,p2[,k3]] (separated by commas) or published-kitti, published-tum or published-tartanair (see --help)".into(),
    ));
    check_table(&rows);
}
