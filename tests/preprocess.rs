//! Preprocessing of frames smaller than 448x640 against the published loader (spec section 2):
//! OpenCV's 8-bit enlargement byte for byte (tests/golden/enlarge.json) and the intrinsics layer
//! of KITTI cameras (tests/golden/kitti_size.safetensors), both from weights-format/gen_goldens.py
//! with cv2 and torchvision; and the intrinsics layer the engine gives the network when it
//! undoes a lens. (The lens models themselves are kernel goldens: tests/kernels.rs.)

mod common;

use common::{ctx, errors, golden, repo};
use posefm::engine::{NET_H, NET_W};
use posefm::gpu::{GpuTensor, Plan};
use posefm::io::image::Image;
use posefm::ops::preprocess::intrinsics_layer;
use posefm::ops::{self, Crop, ImageUpload};
use posefm::Intrinsics;
use serde_json::Value;

/// The generator's procedural image: byte ((y w + x) 3 + c) is an integer hash of that index.
fn procedural_image(w: u32, h: u32, seed: u32) -> Image {
    let rgb: Vec<u8> = (0..3 * w * h)
        .map(|i| {
            let mut v = i.wrapping_add(seed << 24).wrapping_mul(0x9E37_79B1);
            v ^= v >> 15;
            v = v.wrapping_mul(0x85EB_CA77);
            v ^= v >> 13;
            (v >> 24) as u8
        })
        .collect();
    Image::from_rgb8(w, h, &rgb).unwrap()
}

fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ *b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

fn field(case: &Value, key: &str) -> u32 {
    case[key]
        .as_u64()
        .unwrap_or_else(|| panic!("{case} lacks {key}")) as u32
}

/// The network input of images at 1241x376, 1226x370, 320x240 and 500x400, times 255, is
/// cv2.resize(INTER_LINEAR)'s 8-bit enlargement, cropped, byte for byte.
#[test]
fn enlargement_matches_opencv_bytes() {
    let ctx = ctx();
    let cases: Vec<Value> =
        serde_json::from_str(&std::fs::read_to_string(repo("tests/golden/enlarge.json")).unwrap())
            .unwrap();
    assert_eq!(cases.len(), 4);
    let mut failures = Vec::new();
    for case in &cases {
        let (w, h) = (field(case, "w"), field(case, "h"));
        let img = procedural_image(w, h, field(case, "seed"));
        let crop = Crop::new(w, h, NET_W, NET_H).unwrap();
        assert_eq!(
            (crop.enlarged_w, crop.enlarged_h, crop.x1, crop.y1),
            (
                field(case, "enlarged_w"),
                field(case, "enlarged_h"),
                field(case, "x1"),
                field(case, "y1")
            ),
            "{w}x{h}: enlarged size and crop corner"
        );
        let up = ImageUpload::new(&ctx.gpu, w, h).unwrap();
        up.write(&ctx.gpu, &img.rgba).unwrap();
        let out = GpuTensor::new(&ctx.gpu, "out", 3, NET_H, NET_W).unwrap();
        let mut plan = Plan::default();
        ops::preprocess(&ctx, &mut plan, "enlarge", &up, &crop, None, &out).unwrap();
        plan.run(&ctx.gpu).unwrap();
        let values = out.read(&ctx.gpu).unwrap();
        let off_byte = values
            .iter()
            .map(|v| (v * 255.0 - (v * 255.0).round()).abs())
            .fold(0f32, f32::max);
        assert!(
            off_byte < 1e-3,
            "{w}x{h}: a value is not a byte / 255 ({off_byte})"
        );
        let bytes: Vec<u8> = values.iter().map(|v| (v * 255.0).round() as u8).collect();
        let plane = (NET_W * NET_H) as usize;
        let row_bytes = |y: usize| -> Vec<u8> {
            (0..3)
                .flat_map(|c| &bytes[c * plane + y * NET_W as usize..][..NET_W as usize])
                .copied()
                .collect()
        };
        let want = case["row_fnv1a64"].as_array().unwrap();
        let bad: Vec<usize> = (0..NET_H as usize)
            .filter(|&y| format!("{:016x}", fnv1a64(&row_bytes(y))) != want[y].as_str().unwrap())
            .collect();
        println!(
            "{w}x{h}: enlarged to {}x{}, {} of 448 crop rows differ from cv2",
            crop.enlarged_w,
            crop.enlarged_h,
            bad.len()
        );
        if !bad.is_empty() {
            failures.push(format!("{w}x{h}: rows {bad:?} differ from cv2.resize"));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The intrinsics layer of KITTI frames (enlarged by 448/376 and 448/370) within 1e-6 of the
/// published loader's: cv2 float resize of the full-resolution layer, crop, torchvision Resize.
#[test]
fn intrinsics_layer_of_enlarged_frames_matches_published_loader() {
    let g = golden("tests/golden/kitti_size.safetensors");
    let cases = [
        (
            "1241x376",
            1241,
            376,
            [718.856, 718.856, 607.1928, 185.2157],
        ),
        (
            "1226x370",
            1226,
            370,
            [707.0912, 707.0912, 601.8873, 183.1104],
        ),
    ];
    for (name, w, h, [fx, fy, cx, cy]) in cases {
        let crop = Crop::new(w, h, NET_W, NET_H).unwrap();
        let k = Intrinsics::new(fx, fy, cx, cy).unwrap();
        let got = intrinsics_layer(&crop, &k, NET_H / 4, NET_W / 4);
        let e = errors(&got, &g[&format!("intrinsics_{name}")].1);
        println!(
            "intrinsics layer {name}: max abs {:.3e}  max|ref| {:.3e}",
            e.max_abs, e.max_ref
        );
        assert!(e.max_abs <= 1e-6, "{name}: {:.3e}", e.max_abs);
    }
}

/// With a lens undone to `--undistort-fov`'s pinhole camera, the network's intrinsics layer is
/// that camera's: a lens of focal length 500 undone to the field of view whose focal length is
/// KITTI 00's 718.856 gets the published loader's layer of KITTI 00.
#[test]
fn undistorting_engine_gives_the_network_the_output_pinhole() {
    let g = golden("tests/golden/kitti_size.safetensors");
    let weights = posefm::synth::synth_weights(posefm::ModelKind::PoseFm, 7);
    let config = posefm::SamplerConfig {
        samples: 2,
        ..Default::default()
    };
    let mut engine = posefm::Engine::new(ctx(), &weights, config).unwrap();
    let lens = Intrinsics::new(500.0, 500.0, 607.1928, 185.2157)
        .and_then(|k| k.with_distortion(posefm::Distortion::Equidistant([0.05, -0.01, 0.0, 0.0])))
        .unwrap();
    let fov = 2.0 * (1241.0f64 / (2.0 * 718.856)).atan().to_degrees();
    engine.set_undistort_fov(Some(fov));
    let flow = vec![0.0; 2 * 112 * 160];
    engine
        .estimate_from_flow(&flow, (1241, 376), &lens)
        .unwrap();
    let layer = engine.flow_buffers().pose_input.channels(2, 2);
    let got = layer.read(&engine.ctx.gpu).unwrap();
    let e = errors(&got, &g["intrinsics_1241x376"].1);
    println!("layer of the undistorted camera: max abs {:.3e}", e.max_abs);
    assert!(e.max_abs <= 1e-6, "{:.3e}", e.max_abs);
}
