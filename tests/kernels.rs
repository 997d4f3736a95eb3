//! Every kernel against the PyTorch reference (float64) at small awkward shapes:
//! tests/golden/kernels.{json,safetensors} from weights-format/gen_goldens.py.
//! Tolerance: max abs error <= 1e-5 x max|reference| per case (1e-3 with f16-stored weights).

mod common;

use common::{errors, golden};
use posefm::gpu::{Context, GpuTensor, KernelSet, Kernels, Options, Plan, ShaderChecks};
use posefm::ops::conv::{self, ConvAlgorithm};
use posefm::ops::deconv::DeconvAlgorithm;
use posefm::ops::{
    self, Act, Conv, ConvInput, ConvSpec, Crop, Deconv, DeconvSpec, ImageUpload, InputKind,
    LensMap, SharedInput, Undistort, Workspace,
};
use posefm::weights::Tensor;
use posefm::{Distortion, Intrinsics};
use serde_json::Value;

const TOL: f32 = 1e-5;
/// Convs with f16-stored weights (f16 rounds to 2^-11 relative; the sums average it down).
const TOL_HALF_WEIGHTS: f32 = 1e-3;
/// Marks channels outside a view, to prove kernels write only their channel range.
const SENTINEL: f32 = -1234.5;

type Golden = std::collections::HashMap<String, (Vec<usize>, Vec<f32>)>;

/// What a run of every case found: the cases over tolerance, and every GPU output in the order
/// computed (two runs compared bit for bit).
#[derive(Default)]
struct Report {
    failures: Vec<String>,
    outputs: Vec<(String, Vec<f32>)>,
}

fn tensor(g: &Golden, name: &str) -> Tensor {
    let (shape, data) = g
        .get(name)
        .unwrap_or_else(|| panic!("golden has no {name}"));
    Tensor {
        shape: shape.clone(),
        data: data.clone(),
    }
}

/// A view of `c` channels at channel 2 of a wider buffer filled with the sentinel.
fn embedded(ctx: &Context, c: u32, h: u32, w: u32, data: Option<&[f32]>) -> GpuTensor {
    let full = GpuTensor::new(&ctx.gpu, "test", c + 5, h, w).unwrap();
    full.write(&ctx.gpu, &vec![SENTINEL; full.len() as usize])
        .unwrap();
    let view = full.channels(2, c);
    if let Some(d) = data {
        view.write(&ctx.gpu, d).unwrap();
    }
    view
}

/// Reads the whole buffer behind a view and checks that nothing outside the view changed.
fn read_checked(ctx: &Context, view: &GpuTensor, name: &str) -> Vec<f32> {
    let full = GpuTensor {
        off: 0,
        c: view.c + 5,
        ..view.clone()
    };
    let all = full.read(&ctx.gpu).unwrap();
    let (a, b) = (view.off as usize, (view.off + view.len()) as usize);
    assert!(
        all[..a].iter().chain(&all[b..]).all(|v| *v == SENTINEL),
        "{name}: wrote outside its channel range"
    );
    all[a..b].to_vec()
}

fn u(case: &Value, key: &str) -> u32 {
    case[key]
        .as_u64()
        .unwrap_or_else(|| panic!("case {case} lacks {key}")) as u32
}

fn check(name: &str, got: &[f32], want: &[f32], report: &mut Report) {
    check_tol(name, got, want, TOL, report)
}

fn check_tol(name: &str, got: &[f32], want: &[f32], tol: f32, report: &mut Report) {
    report.outputs.push((name.to_string(), got.to_vec()));
    let e = errors(got, want);
    println!(
        "{name:10} max abs {:.3e}  max|ref| {:.3e}  max rel {:.3e}",
        e.max_abs, e.max_ref, e.max_rel
    );
    if e.max_abs > tol * e.max_ref.max(1e-30) {
        report.failures.push(format!(
            "{name}: max abs error {:.3e} at {} (got {}, want {})",
            e.max_abs, e.worst, got[e.worst], want[e.worst]
        ));
    }
}

/// The Winograd convolution of `x` as a shared input: `x` is channels 2.. of a view that
/// starts two channels earlier, so the tiles sit at an offset in a wider tile tensor. Cases
/// over 30 channels bind fewer positions per dispatch (as if the binding limit were smaller): 4
/// where the slabs' offsets allow it, else 8, as the level-2 decoder binds.
fn winograd_shared(
    ctx: &Context,
    name: &str,
    weights: (&Tensor, &Tensor),
    spec: ConvSpec,
    x: &GpuTensor,
    out: &GpuTensor,
    res: Option<&GpuTensor>,
) {
    let spec = ConvSpec {
        input: InputKind::Shared,
        ..spec
    };
    let conv = Conv::with_algorithm(
        ctx,
        name,
        weights.0,
        weights.1,
        spec,
        ConvAlgorithm::Winograd,
    )
    .unwrap();
    let tensor = GpuTensor {
        off: x.off - 2 * x.plane(),
        c: x.c + 2,
        ..x.clone()
    };
    let size = conv
        .workspace()
        .max(SharedInput::workspace_for(&tensor, &[&conv]).unwrap());
    let mut ws = Workspace::new(&ctx.gpu, size).unwrap();
    if x.c > 30 {
        let slab = ws.tiles(tensor.c, x.h, x.w, spec.dil).unwrap().slab_bytes();
        let align = ctx.profile().storage_offset_alignment;
        let n = if (4 * slab).is_multiple_of(align) {
            4
        } else {
            8
        };
        ws = ws.with_max_binding(n * slab);
    }
    let shared = SharedInput::new(tensor, &[&conv], &ws).unwrap();
    let mut plan = Plan::default();
    shared.written(ctx, &mut plan, "tiles", 2, x.c).unwrap();
    let input = ConvInput::Shared(&shared, 2);
    conv.record(ctx, &mut plan, name, input, out, res).unwrap();
    plan.run(&ctx.gpu).unwrap();
}

/// `conv` of `x` into `out` (an activation input, with its own workspace).
fn run_conv(ctx: &Context, conv: &Conv, x: &GpuTensor, out: &GpuTensor, res: Option<&GpuTensor>) {
    let ws = Workspace::new(&ctx.gpu, conv.workspace()).unwrap();
    let mut plan = Plan::default();
    let input = ConvInput::Activation(x, &ws);
    conv.record(ctx, &mut plan, "conv", input, out, res)
        .unwrap();
    plan.run(&ctx.gpu).unwrap();
}

/// The cases conv_vec4 runs (stride-1 3x3 on widths of 4), and those whose rows share input
/// rows in the subgroup variant (heights that are multiples of 2 x dilation).
const VEC4_CASES: [&str; 8] = [
    "conv_i", "conv_j", "conv_k", "conv_l", "conv_m", "conv_n", "conv_o", "conv_p",
];
const SHARED_ROW_CASES: [&str; 4] = ["conv_i", "conv_k", "conv_n", "conv_p"];

/// The layer of a conv case of tests/golden/kernels.json.
fn conv_spec(case: &Value) -> ConvSpec {
    let act = match case["act"].as_str().unwrap() {
        "leaky" => Act::Leaky,
        "relu" => Act::Relu,
        _ => Act::None,
    };
    ConvSpec {
        in_c: u(case, "in_c"),
        out_c: u(case, "out_c"),
        k: u(case, "k"),
        stride: u(case, "stride"),
        pad: u(case, "pad"),
        dil: u(case, "dil"),
        act,
        h: u(case, "h"),
        w: u(case, "w"),
        input: InputKind::Activation,
    }
}

fn run_case(ctx: &Context, g: &Golden, case: &Value, report: &mut Report) {
    let name = case["name"].as_str().unwrap();
    let key = |role: &str| format!("{name}.{role}");
    let mut plan = Plan::default();
    match case["op"].as_str().unwrap() {
        "conv" => {
            let spec = conv_spec(case);
            let act = spec.act;
            let (weight, bias) = (tensor(g, &key("weight")), tensor(g, &key("bias")));
            let input = tensor(g, &key("input"));
            let x = embedded(ctx, spec.in_c, spec.h, spec.w, Some(&input.data));
            let want = tensor(g, &key("output"));
            let (oc, oh, ow) = (
                want.shape[0] as u32,
                want.shape[1] as u32,
                want.shape[2] as u32,
            );
            // The direct algorithm the set chooses, then Winograd wherever the set could run it.
            let set = ctx.kernels.set;
            let direct = conv::select(
                &spec,
                ctx.profile(),
                &Kernels {
                    winograd: false,
                    ..ctx.kernels
                },
            );
            let expected = match (VEC4_CASES.contains(&name), set) {
                (_, KernelSet::Gpu) => {
                    conv::gemm::choose(&spec, ctx.profile()).unwrap_or(ConvAlgorithm::Direct)
                }
                (false, _) => ConvAlgorithm::Direct,
                (true, KernelSet::Portable) => ConvAlgorithm::Vec4,
                (true, KernelSet::Cpu) => ConvAlgorithm::Vec4Subgroup {
                    shared_rows: SHARED_ROW_CASES.contains(&name),
                },
            };
            assert_eq!(
                direct, expected,
                "{name}: kernel choice for the {set:?} set"
            );
            let winograd = ConvAlgorithm::Winograd;
            let mut algorithms = vec![direct];
            if set == KernelSet::Cpu
                && ctx.kernels.winograd
                && winograd.supports(&spec, ctx.profile())
            {
                algorithms.push(winograd);
            }
            // Every GEMM tile, whole and split into 3 K ranges (partial sums and reduction).
            if set == KernelSet::Gpu {
                for tile in conv::gemm::TILES {
                    for splits in [1, 3] {
                        let gemm = ConvAlgorithm::Gemm { tile, splits };
                        if gemm.supports(&spec, ctx.profile()) && !algorithms.contains(&gemm) {
                            algorithms.push(gemm);
                        }
                    }
                }
            }
            let precision = if ctx.kernels.half_weights {
                "/f16w"
            } else {
                ""
            };
            let tol = if ctx.kernels.half_weights {
                TOL_HALF_WEIGHTS
            } else {
                TOL
            };
            // Fused residual add (out = conv + res, here with res = a ramp) where the model
            // uses it, after a layer without activation.
            let res: Vec<f32> = (0..want.data.len())
                .map(|i| (i % 7) as f32 * 0.25 - 0.5)
                .collect();
            let with_res: Vec<f32> = want.data.iter().zip(&res).map(|(a, b)| a + b).collect();
            let r = (act == Act::None).then(|| embedded(ctx, oc, oh, ow, Some(&res)));
            for algorithm in algorithms {
                let conv =
                    Conv::with_algorithm(ctx, name, &weight, &bias, spec, algorithm).unwrap();
                let variant = match algorithm {
                    ConvAlgorithm::Gemm { tile, splits } => {
                        format!("gemm {}/{splits}", tile.name())
                    }
                    _ => algorithm.name().to_string(),
                };
                let name = &format!("{name}/{variant}{precision}");
                for residual in [None].into_iter().chain(r.as_ref().map(Some)) {
                    let (suffix, expect) = match residual {
                        Some(_) => ("+res", &with_res),
                        None => ("", &want.data),
                    };
                    let out = embedded(ctx, oc, oh, ow, None);
                    run_conv(ctx, &conv, &x, &out, residual);
                    let name = &format!("{name}{suffix}");
                    check_tol(name, &read_checked(ctx, &out, name), expect, tol, report);
                    if algorithm == winograd {
                        let out = embedded(ctx, oc, oh, ow, None);
                        winograd_shared(ctx, name, (&weight, &bias), spec, &x, &out, residual);
                        let name = &format!("{name}/shared");
                        check_tol(name, &read_checked(ctx, &out, name), expect, tol, report);
                    }
                }
            }
        }
        "deconv" => {
            let spec = DeconvSpec {
                in_c: u(case, "in_c"),
                out_c: u(case, "out_c"),
                h: u(case, "h"),
                w: u(case, "w"),
            };
            let (weight, bias) = (tensor(g, &key("weight")), tensor(g, &key("bias")));
            let algorithm = ops::deconv::select(&spec, ctx.profile(), &ctx.kernels);
            let dw = Deconv::with_algorithm(ctx, name, &weight, &bias, spec, algorithm).unwrap();
            let x = embedded(
                ctx,
                u(case, "in_c"),
                u(case, "h"),
                u(case, "w"),
                Some(&tensor(g, &key("input")).data),
            );
            let out = embedded(
                ctx,
                u(case, "out_c"),
                2 * u(case, "h"),
                2 * u(case, "w"),
                None,
            );
            let subgroup = ctx.kernels.set == KernelSet::Cpu;
            assert_eq!(
                dw.algorithm == DeconvAlgorithm::Subgroup,
                subgroup,
                "{name}: kernel variant"
            );
            let name = &format!("{name}/{}", dw.algorithm.name());
            dw.record(ctx, &mut plan, name, &x, &out).unwrap();
            plan.run(&ctx.gpu).unwrap();
            check(
                name,
                &read_checked(ctx, &out, name),
                &tensor(g, &key("output")).data,
                report,
            );
        }
        "corr" => {
            let (c, h, w) = (u(case, "c"), u(case, "h"), u(case, "w"));
            let a = embedded(ctx, c, h, w, Some(&tensor(g, &key("a")).data));
            let b = embedded(ctx, c, h, w, Some(&tensor(g, &key("b")).data));
            let out = embedded(ctx, 81, h, w, None);
            ops::corr(ctx, &mut plan, name, &a, &b, &out).unwrap();
            plan.run(&ctx.gpu).unwrap();
            check(
                name,
                &read_checked(ctx, &out, name),
                &tensor(g, &key("output")).data,
                report,
            );
        }
        "warp" => {
            let (c, h, w) = (u(case, "c"), u(case, "h"), u(case, "w"));
            let x = embedded(ctx, c, h, w, Some(&tensor(g, &key("input")).data));
            // The flow is stored at half its value and warped with scale 2, as the decoder does.
            let half: Vec<f32> = tensor(g, &key("flow"))
                .data
                .iter()
                .map(|v| v * 0.5)
                .collect();
            let f = embedded(ctx, 2, h, w, Some(&half));
            let out = embedded(ctx, c, h, w, None);
            ops::warp(ctx, &mut plan, name, &x, &f, 2.0, &out).unwrap();
            plan.run(&ctx.gpu).unwrap();
            check(
                name,
                &read_checked(ctx, &out, name),
                &tensor(g, &key("output")).data,
                report,
            );
        }
        "preprocess" => {
            let (h, w, th, tw) = (u(case, "h"), u(case, "w"), u(case, "th"), u(case, "tw"));
            let crop = Crop::new(w, h, tw, th).unwrap();
            assert_eq!(
                (crop.x1, crop.y1),
                (u(case, "x1"), u(case, "y1")),
                "{name}: crop corner"
            );
            assert!(
                (crop.scale - case["s"].as_f64().unwrap()).abs() < 1e-12,
                "{name}: scale"
            );
            let rgb: Vec<u8> = tensor(g, &key("image"))
                .data
                .iter()
                .map(|v| *v as u8)
                .collect();
            let img = posefm::io::image::Image::from_rgb8(w, h, &rgb).unwrap();
            let up = ImageUpload::new(&ctx.gpu, w, h).unwrap();
            up.write(&ctx.gpu, &img.rgba).unwrap();
            let out = embedded(ctx, 3, th, tw, None);
            let lens = case.get("k").map(|k| {
                let u = undistort_of(case, k, w);
                check_map(g, name, &crop, &u, report);
                LensMap::new(&ctx.gpu, &u, &crop)
            });
            ops::preprocess(ctx, &mut plan, name, &up, &crop, lens.as_ref(), &out).unwrap();
            plan.run(&ctx.gpu).unwrap();
            check(
                name,
                &read_checked(ctx, &out, name),
                &tensor(g, &key("output")).data,
                report,
            );
            if let Some(map) = &lens {
                check_positions(ctx, g, name, map, report);
            }
        }
        op => panic!("unknown op {op}"),
    }
}

/// The lens of an undistortion case and the pinhole it is undone to (the case's `fov`, else the
/// lens's own camera matrix), checked against the generator's pinhole.
fn undistort_of(case: &Value, k: &Value, w: u32) -> Undistort {
    let v = |a: &Value, i: usize| a[i].as_f64().unwrap();
    let d = &case["dist"];
    let distortion = match case["model"].as_str().unwrap() {
        "radial_tangential" => Distortion::RadialTangential([0, 1, 2, 3, 4].map(|i| v(d, i))),
        "rational_polynomial" => {
            Distortion::RationalPolynomial([0, 1, 2, 3, 4, 5, 6, 7].map(|i| v(d, i)))
        }
        "equidistant" => Distortion::Equidistant([0, 1, 2, 3].map(|i| v(d, i))),
        other => panic!("unknown lens model {other}"),
    };
    let lens = Intrinsics::new(v(k, 0), v(k, 1), v(k, 2), v(k, 3))
        .unwrap()
        .with_distortion(distortion)
        .unwrap();
    let u = Undistort::new(&lens, w, case["fov"].as_f64())
        .unwrap()
        .unwrap();
    let p = &case["pinhole"];
    let got = [u.pinhole.fx, u.pinhole.fy, u.pinhole.cx, u.pinhole.cy];
    for (i, g) in got.iter().enumerate() {
        assert!(
            (g - v(p, i)).abs() < 1e-9 * v(p, i).abs().max(1.0),
            "{}: pinhole {got:?}",
            case["name"]
        );
    }
    u
}

/// The undistortion map against OpenCV's float maps (CV_32FC1): the same f32 values, or one
/// ulp off where OpenCV's f64 arithmetic rounds the other way.
fn check_map(g: &Golden, name: &str, crop: &Crop, u: &Undistort, report: &mut Report) {
    let got = u.positions(crop);
    let (map_x, map_y) = (
        tensor(g, &format!("{name}.map_x")).data,
        tensor(g, &format!("{name}.map_y")).data,
    );
    let (mut worst_ulp, mut worst_px, mut exact) = (0u32, 0f32, 0);
    for (p, want) in got.iter().zip(map_x.iter().zip(&map_y)) {
        for (a, b) in [(p[0], *want.0), (p[1], *want.1)] {
            worst_ulp =
                worst_ulp.max((a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs() as u32);
            worst_px = worst_px.max((a - b).abs());
            exact += (a == b) as usize;
        }
    }
    println!(
        "{name:10} map: max {worst_ulp} ulp ({worst_px:.1e} px), {exact} of {} coordinates exact",
        2 * got.len()
    );
    if got.len() != map_x.len() || worst_ulp > 1 || worst_px > 1e-3 {
        report.failures.push(format!(
            "{name}: map {worst_ulp} ulp ({worst_px} px) from OpenCV's"
        ));
    }
}

/// The sampling positions of an undistortion on the GPU against OpenCV's float maps, within
/// 1e-3 px: an image whose red channel is x and green is y returns the position where all four
/// bilinear taps lie inside the image (images are at most 256 pixels wide and high).
fn check_positions(ctx: &Context, g: &Golden, name: &str, map: &LensMap, report: &mut Report) {
    let crop = &map.crop;
    let (w, h) = (crop.src_w, crop.src_h);
    let ramp: Vec<u8> = (0..h)
        .flat_map(|y| (0..w).flat_map(move |x| [x as u8, y as u8, 0]))
        .collect();
    let img = posefm::io::image::Image::from_rgb8(w, h, &ramp).unwrap();
    let up = ImageUpload::new(&ctx.gpu, w, h).unwrap();
    up.write(&ctx.gpu, &img.rgba).unwrap();
    let out = embedded(ctx, 3, crop.out_h, crop.out_w, None);
    let mut plan = Plan::default();
    ops::preprocess(ctx, &mut plan, name, &up, crop, Some(map), &out).unwrap();
    plan.run(&ctx.gpu).unwrap();
    let got = read_checked(ctx, &out, name);
    report
        .outputs
        .push((format!("{name} positions"), got.clone()));
    let plane = (crop.out_w * crop.out_h) as usize;
    let (map_x, map_y) = (
        tensor(g, &format!("{name}.map_x")).data,
        tensor(g, &format!("{name}.map_y")).data,
    );
    let inside = |p: f32, n: u32| (0.01..=n as f32 - 1.01).contains(&p);
    let (mut worst, mut checked) = (0f32, 0);
    for i in 0..plane {
        if inside(map_x[i], w) && inside(map_y[i], h) {
            // Channel 2 is red (BGR), channel 1 green.
            let (x, y) = (got[2 * plane + i] * 255.0, got[plane + i] * 255.0);
            worst = worst.max((x - map_x[i]).abs()).max((y - map_y[i]).abs());
            checked += 1;
        }
    }
    println!("{name:10} positions: max abs {worst:.3e} px over {checked} of {plane} pixels");
    if worst > 1e-3 || checked < plane / 4 {
        report.failures.push(format!(
            "{name}: positions off by {worst} px ({checked} checked)"
        ));
    }
}

/// Every case with every kernel set the adapter runs, compiled with all of wgpu's runtime checks
/// and with none (posefm's default, [`ShaderChecks`]): both within tolerance of the reference,
/// and the two bit for bit the same. An index out of range reads a clamped element with the
/// checks and another one without, a loop that did not end would hang: the same bits from both
/// are what lets posefm leave the checks out.
/// The convolutions on cooperative matrices (`Precision::F16Matrix`, where the adapter has
/// them: Mesa 26's lavapipe in CI) against the reference with both operands rounded to f16 and
/// f64 sums (tests/golden/matrix.safetensors), whole and split into 3 K ranges, with and
/// without a residual. f16 x f16 products are exact in f32, so what is left is the f32 sums'
/// rounding: the tolerance of the f32 kernels, 1e-5 of the largest output.
#[test]
fn matrix_convs_match_the_f16_operand_reference() {
    let Some(ctx) = common::matrix_ctx() else {
        return;
    };
    let size = ctx.profile().matrix_size.unwrap();
    println!("adapter: {}, {size}x{size} matrices", ctx.gpu.describe());
    let g = golden("tests/golden/kernels.safetensors");
    let rounded = golden("tests/golden/matrix.safetensors");
    let cases: Vec<Value> = serde_json::from_str(
        &std::fs::read_to_string(common::repo("tests/golden/kernels.json")).unwrap(),
    )
    .unwrap();
    let mut report = Report::default();
    let tile = conv::gemm::matrix_tile(size);
    for case in cases.iter().filter(|c| c["op"] == "conv") {
        let name = case["name"].as_str().unwrap();
        let spec = conv_spec(case);
        let (weight, bias) = (
            tensor(&g, &format!("{name}.weight")),
            tensor(&g, &format!("{name}.bias")),
        );
        let input = tensor(&g, &format!("{name}.input"));
        let want = tensor(&rounded, &format!("{name}.output"));
        let x = embedded(&ctx, spec.in_c, spec.h, spec.w, Some(&input.data));
        let (oc, oh, ow) = (
            want.shape[0] as u32,
            want.shape[1] as u32,
            want.shape[2] as u32,
        );
        let chosen = conv::select(&spec, ctx.profile(), &ctx.kernels);
        for splits in [1, 3] {
            let algorithm = ConvAlgorithm::MatrixGemm { tile, splits };
            if !algorithm.supports(&spec, ctx.profile()) {
                continue;
            }
            let conv = Conv::with_algorithm(&ctx, name, &weight, &bias, spec, algorithm).unwrap();
            let res: Vec<f32> = (0..want.data.len())
                .map(|i| (i % 7) as f32 * 0.25 - 0.5)
                .collect();
            let with_res: Vec<f32> = want.data.iter().zip(&res).map(|(a, b)| a + b).collect();
            let r = (spec.act == Act::None).then(|| embedded(&ctx, oc, oh, ow, Some(&res)));
            for residual in [None].into_iter().chain(r.as_ref().map(Some)) {
                let (suffix, expect) = match residual {
                    Some(_) => ("+res", &with_res),
                    None => ("", &want.data),
                };
                let label = format!("{name}/matrix {}/{splits}{suffix}", tile.name());
                let out = embedded(&ctx, oc, oh, ow, None);
                run_conv(&ctx, &conv, &x, &out, residual);
                check(
                    &label,
                    &read_checked(&ctx, &out, &label),
                    expect,
                    &mut report,
                );
            }
        }
        assert!(
            matches!(chosen, ConvAlgorithm::MatrixGemm { .. }),
            "{name}: f16-matrix precision chose {chosen:?}"
        );
    }
    assert!(
        report.outputs.len() >= 32,
        "{} outputs checked",
        report.outputs.len()
    );
    assert!(report.failures.is_empty(), "{}", report.failures.join("\n"));
}

#[test]
fn kernels_match_pytorch_reference() {
    // The two passes side by side, each on a device of its own.
    let checks = common::side_by_side(
        vec![ShaderChecks::Trusted, ShaderChecks::All],
        |shader_checks| {
            let options = Options {
                shader_checks,
                ..common::options()
            };
            let ctx = Context::with_options(&options).unwrap();
            println!(
                "adapter: {}, shader checks: {}",
                ctx.gpu.describe(),
                shader_checks.name()
            );
            every_case(ctx)
        },
    );
    let mut failures = Vec::new();
    for (report, checks) in checks.iter().zip(["no", "all"]) {
        failures.extend(
            report
                .failures
                .iter()
                .map(|f| format!("{f} ({checks} checks)")),
        );
    }
    let [trusted, all] = <[Report; 2]>::try_from(checks)
        .unwrap_or_else(|_| unreachable!("two passes"))
        .map(|r| r.outputs);
    assert_eq!(trusted.len(), all.len());
    for ((name, a), (_, b)) in trusted.iter().zip(&all) {
        let differ = a
            .iter()
            .zip(b)
            .filter(|(x, y)| x.to_bits() != y.to_bits())
            .count();
        if differ > 0 {
            failures.push(format!(
                "{name}: {differ} of {} values differ between no and all shader checks",
                a.len()
            ));
        }
    }
    println!(
        "{} outputs bit-equal with and without shader checks",
        trusted.len()
    );
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

fn every_case(mut ctx: Context) -> Report {
    let g = golden("tests/golden/kernels.safetensors");
    let cases: Vec<Value> = serde_json::from_str(
        &std::fs::read_to_string(common::repo("tests/golden/kernels.json")).unwrap(),
    )
    .unwrap();
    let mut report = Report::default();
    for op in ["conv", "deconv", "corr", "warp", "preprocess"] {
        assert!(
            cases.iter().any(|c| c["op"] == op),
            "no {op} case in the goldens"
        );
    }
    for case in &cases {
        run_case(&ctx, &g, case, &mut report);
    }
    // Every kernel set the adapter runs, convs with f32 and f16-stored weights (deconv weights
    // stay f32 and its variants differ by set only: once per set).
    let default = ctx.kernels;
    let mut deconv_sets = vec![default.set];
    for kernels in common::kernel_choices(&ctx) {
        for half_weights in [false, true] {
            ctx.kernels = Kernels {
                half_weights,
                ..kernels
            };
            if ctx.kernels == default {
                continue;
            }
            let deconv = !half_weights && !deconv_sets.contains(&kernels.set);
            if deconv {
                deconv_sets.push(kernels.set);
            }
            let ops = if deconv {
                &["conv", "deconv"][..]
            } else {
                &["conv"][..]
            };
            for case in cases.iter().filter(|c| ops.iter().any(|op| c["op"] == *op)) {
                run_case(&ctx, &g, case, &mut report);
            }
        }
    }
    report
}
