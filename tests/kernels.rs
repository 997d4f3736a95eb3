//! Every kernel against the PyTorch reference (float64) at small awkward shapes:
//! tests/golden/kernels.{json,safetensors} from weights-format/gen_goldens.py.
//! Tolerance: max abs error <= 1e-5 x max|reference| per case (1e-3 with f16-stored weights).

mod common;

use common::{ctx, errors, golden};
use posefm::gpu::{subgroups_of_8, Context, GpuTensor, Kernel, Plan};
use posefm::ops::{self, winograd, Act, ConvWeights, Crop, DeconvWeights, ImageUpload};
use posefm::weights::Tensor;
use serde_json::Value;

const TOL: f32 = 1e-5;
/// Convs with f16-stored weights (f16 rounds to 2^-11 relative; the sums average it down).
const TOL_HALF_WEIGHTS: f32 = 1e-3;
/// Marks channels outside a view, to prove kernels write only their channel range.
const SENTINEL: f32 = -1234.5;

type Golden = std::collections::HashMap<String, (Vec<usize>, Vec<f32>)>;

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

fn check(name: &str, got: &[f32], want: &[f32], failures: &mut Vec<String>) {
    check_tol(name, got, want, TOL, failures)
}

fn check_tol(name: &str, got: &[f32], want: &[f32], tol: f32, failures: &mut Vec<String>) {
    let e = errors(got, want);
    println!(
        "{name:10} max abs {:.3e}  max|ref| {:.3e}  max rel {:.3e}",
        e.max_abs, e.max_ref, e.max_rel
    );
    if e.max_abs > tol * e.max_ref.max(1e-30) {
        failures.push(format!(
            "{name}: max abs error {:.3e} at {} (got {}, want {})",
            e.max_abs, e.worst, got[e.worst], want[e.worst]
        ));
    }
}

/// A Winograd convolution of `x` into `out`, with the tiles at channel 2 of a wider workspace
/// view. Cases over 30 channels bind fewer positions per dispatch (as if the binding limit were
/// smaller): 4 where the slabs' offsets allow it, else 8, as the level-2 decoder binds.
fn winograd_conv(
    ctx: &Context,
    cw: &ConvWeights,
    x: &GpuTensor,
    out: &GpuTensor,
    res: Option<&GpuTensor>,
) {
    let (c, h, w, d) = (x.c + 3, x.h, x.w, cw.dil);
    let ws = winograd::Workspace::new(&ctx.gpu, [(c, cw.out_c, h, w, d)]).unwrap();
    let mut tiles = ws.tiles(c, h, w, d).unwrap().channels(2, x.c);
    if x.c > 30 {
        let slab = tiles.slab_bytes();
        let align = ctx.gpu.limits.min_storage_buffer_offset_alignment as u64;
        let n = if (4 * slab).is_multiple_of(align) {
            4
        } else {
            8
        };
        tiles = tiles.with_max_binding(n * slab);
    }
    let mut plan = Plan::default();
    winograd::transform_input(ctx, &mut plan, "tiles", x, &tiles).unwrap();
    winograd::conv(ctx, &mut plan, "winograd", cw, &tiles, &ws, out, res).unwrap();
    plan.run(&ctx.gpu).unwrap();
}

fn run_case(ctx: &Context, g: &Golden, case: &Value, failures: &mut Vec<String>) {
    let name = case["name"].as_str().unwrap();
    let key = |role: &str| format!("{name}.{role}");
    let mut plan = Plan::default();
    match case["op"].as_str().unwrap() {
        "conv" => {
            let act = match case["act"].as_str().unwrap() {
                "leaky" => Act::Leaky,
                "relu" => Act::Relu,
                _ => Act::None,
            };
            let cw = ConvWeights::new(
                ctx,
                name,
                &tensor(g, &key("weight")),
                &tensor(g, &key("bias")),
                u(case, "stride"),
                u(case, "pad"),
                u(case, "dil"),
                act,
            )
            .unwrap();
            let input = tensor(g, &key("input"));
            let x = embedded(
                ctx,
                u(case, "in_c"),
                u(case, "h"),
                u(case, "w"),
                Some(&input.data),
            );
            let want = tensor(g, &key("output"));
            let (oc, oh, ow) = (
                want.shape[0] as u32,
                want.shape[1] as u32,
                want.shape[2] as u32,
            );
            let out = embedded(ctx, oc, oh, ow, None);
            let kernel = ops::conv::kernel_for(&cw, &x, &out, None);
            let (Kernel::Conv { half }
            | Kernel::ConvVec4 { half, .. }
            | Kernel::ConvVec4Subgroup { half, .. }) = kernel
            else {
                panic!("{name}: {kernel:?} is not a conv kernel");
            };
            assert_eq!(half, ctx.half_weights, "{name}: weight precision");
            if let Kernel::ConvVec4Subgroup { dil, pair, .. } = kernel {
                // Rows share input rows exactly when the height is a multiple of 2 x dilation.
                let shared = ["conv_i", "conv_k", "conv_n", "conv_p"].contains(&name);
                assert_eq!(pair, if shared { dil } else { 1 }, "{name}: row pairing");
            }
            let fast = matches!(
                kernel,
                Kernel::ConvVec4 { .. } | Kernel::ConvVec4Subgroup { .. }
            );
            assert_eq!(
                matches!(kernel, Kernel::ConvVec4Subgroup { .. }),
                fast && ctx.gpu.subgroup_kernels,
                "{name}: kernel variant"
            );
            let variant = if matches!(kernel, Kernel::ConvVec4Subgroup { .. }) {
                "/sg"
            } else {
                ""
            };
            let precision = if ctx.half_weights { "/f16w" } else { "" };
            let name = &format!("{name}{variant}{precision}");
            let tol = if ctx.half_weights {
                TOL_HALF_WEIGHTS
            } else {
                TOL
            };
            assert_eq!(
                fast,
                ["conv_i", "conv_j", "conv_k", "conv_l", "conv_m", "conv_n", "conv_o", "conv_p"]
                    .contains(&&name[..6]),
                "{name}: kernel choice"
            );
            ops::conv(ctx, &mut plan, name, &cw, &x, &out, None).unwrap();
            plan.run(&ctx.gpu).unwrap();
            check_tol(
                name,
                &read_checked(ctx, &out, name),
                &want.data,
                tol,
                failures,
            );
            // Fused residual add (out = conv + res, here with res = a ramp) where the model
            // uses it, after a layer without activation.
            let res: Vec<f32> = (0..want.data.len())
                .map(|i| (i % 7) as f32 * 0.25 - 0.5)
                .collect();
            let with_res: Vec<f32> = want.data.iter().zip(&res).map(|(a, b)| a + b).collect();
            let r = (act == Act::None).then(|| embedded(ctx, oc, oh, ow, Some(&res)));
            if let Some(r) = &r {
                let mut plan = Plan::default();
                ops::conv(ctx, &mut plan, name, &cw, &x, &out, Some(r)).unwrap();
                plan.run(&ctx.gpu).unwrap();
                check_tol(
                    &format!("{name}+res"),
                    &read_checked(ctx, &out, name),
                    &with_res,
                    tol,
                    failures,
                );
            }
            let eligible = winograd::eligible(cw.k, cw.stride, cw.pad, cw.dil);
            assert_eq!(
                cw.has_winograd(),
                ctx.winograd && eligible,
                "{name}: Winograd weights"
            );
            if cw.has_winograd() && ctx.gpu.subgroup_kernels {
                let name = &format!("{}/winograd{precision}", &name[..6]);
                for residual in [None].into_iter().chain(r.as_ref().map(Some)) {
                    let out = embedded(ctx, oc, oh, ow, None);
                    winograd_conv(ctx, &cw, &x, &out, residual);
                    let name = &format!("{name}{}", if residual.is_some() { "+res" } else { "" });
                    let expect = if residual.is_some() {
                        &with_res
                    } else {
                        &want.data
                    };
                    check_tol(name, &read_checked(ctx, &out, name), expect, tol, failures);
                }
            }
        }
        "deconv" => {
            let dw = DeconvWeights::new(
                ctx,
                name,
                &tensor(g, &key("weight")),
                &tensor(g, &key("bias")),
            )
            .unwrap();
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
            assert_eq!(
                dw.subgroup, ctx.gpu.subgroup_kernels,
                "{name}: kernel variant"
            );
            let name = &format!("{name}{}", if dw.subgroup { "/sg" } else { "" });
            ops::deconv(ctx, &mut plan, name, &dw, &x, &out).unwrap();
            plan.run(&ctx.gpu).unwrap();
            check(
                name,
                &read_checked(ctx, &out, name),
                &tensor(g, &key("output")).data,
                failures,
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
                failures,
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
                failures,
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
            let camera = case.get("k").map(|k| {
                let v = |a: &Value, i: usize| a[i].as_f64().unwrap();
                let d = &case["dist"];
                posefm::Intrinsics::new(v(k, 0), v(k, 1), v(k, 2), v(k, 3))
                    .unwrap()
                    .with_distortion([0, 1, 2, 3, 4].map(|i| v(d, i)))
                    .unwrap()
            });
            ops::preprocess(ctx, &mut plan, name, &up, &crop, camera.as_ref(), &out).unwrap();
            plan.run(&ctx.gpu).unwrap();
            check(
                name,
                &read_checked(ctx, &out, name),
                &tensor(g, &key("output")).data,
                failures,
            );
        }
        op => panic!("unknown op {op}"),
    }
}

#[test]
fn kernels_match_pytorch_reference() {
    let mut ctx = ctx();
    println!("adapter: {}", ctx.gpu.describe());
    let g = golden("tests/golden/kernels.safetensors");
    let cases: Vec<Value> = serde_json::from_str(
        &std::fs::read_to_string(common::repo("tests/golden/kernels.json")).unwrap(),
    )
    .unwrap();
    let mut failures = Vec::new();
    for op in ["conv", "deconv", "corr", "warp", "preprocess"] {
        assert!(
            cases.iter().any(|c| c["op"] == op),
            "no {op} case in the goldens"
        );
    }
    for case in &cases {
        run_case(&ctx, &g, case, &mut failures);
    }
    // Every conv and deconv kernel variant the adapter can run, convs with f32 and f16-stored
    // weights: the subgroup variant wherever subgroups allow it (the default only on CPU
    // adapters), and the portable kernels.
    let default = ctx.gpu.subgroup_kernels;
    let variants = if subgroups_of_8(ctx.gpu.features, &ctx.gpu.info) {
        vec![(true, false), (false, false), (true, true), (false, true)]
    } else {
        vec![(false, true)]
    };
    for (subgroup, half) in variants {
        ctx.gpu.subgroup_kernels = subgroup;
        ctx.half_weights = half;
        if (subgroup, half) != (default, false) {
            // Deconv weights stay f32: its variants differ by subgroups only.
            let ops = if half {
                &["conv"][..]
            } else {
                &["conv", "deconv"][..]
            };
            for case in cases.iter().filter(|c| ops.iter().any(|op| c["op"] == *op)) {
                run_case(&ctx, &g, case, &mut failures);
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} cases over tolerance:\n{}",
        failures.len(),
        failures.join("\n")
    );
}
