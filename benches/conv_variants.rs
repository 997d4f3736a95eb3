//! `cargo bench --bench conv_variants`: the direct subgroup kernel against Winograd convolution,
//! the same layer on the same input, for the model's 3x3 stride-1 shapes (the measurements
//! behind `posefm::ops::conv::WINOGRAD_MIN_IN_CHANNELS`). Each variant runs 20 times in one
//! submission; the best of 3 submissions is reported. Needs an adapter that runs the cpu kernel
//! set (subgroups of at least 8 lanes, such as lavapipe).

use std::time::Instant;

use posefm::gpu::{Context, GpuTensor, KernelSet, Plan};
use posefm::ops::conv::ConvAlgorithm;
use posefm::ops::{Act, Conv, ConvInput, ConvSpec, InputKind, Workspace};
use posefm::weights::Tensor;

/// (in_c, out_c, h, w, dilation): pyramid levels 1-6, encoder layers, a context conv.
const SHAPES: [(usize, usize, u32, u32, u32); 12] = [
    (16, 16, 224, 320, 1),
    (32, 32, 112, 160, 1),
    (64, 64, 56, 80, 1),
    (96, 96, 28, 40, 1),
    (128, 128, 14, 20, 1),
    (196, 196, 7, 10, 1),
    (32, 32, 56, 80, 1),
    (64, 64, 28, 40, 1),
    (128, 128, 7, 10, 1),
    (256, 256, 4, 5, 1),
    (256, 256, 2, 3, 1),
    (128, 128, 112, 160, 4),
];
const REPS: usize = 20;

fn main() -> posefm::Result<()> {
    let ctx = Context::new(None)?;
    println!("adapter {}", ctx.gpu.describe());
    if !KernelSet::Cpu.runs_on(ctx.profile()) {
        println!("this adapter cannot run the cpu kernel set (subgroups of at least 8 lanes)");
        return Ok(());
    }
    for (ic, oc, h, w, dil) in SHAPES {
        let ramp = |n: usize, m: usize, s: f32| (0..n).map(|i| (i % m) as f32 * s).collect();
        let weight = Tensor {
            shape: vec![oc, ic, 3, 3],
            data: ramp(oc * ic * 9, 17, 0.01),
        };
        let bias = Tensor {
            shape: vec![oc],
            data: vec![0.1; oc],
        };
        let spec = ConvSpec {
            in_c: ic as u32,
            out_c: oc as u32,
            k: 3,
            stride: 1,
            pad: dil,
            dil,
            act: Act::Leaky,
            h,
            w,
            input: InputKind::Activation,
        };
        let layer = |algorithm| Conv::with_algorithm(&ctx, "conv", &weight, &bias, spec, algorithm);
        let shared_rows = h.is_multiple_of(2 * dil);
        let direct_conv = layer(ConvAlgorithm::Vec4Subgroup { shared_rows })?;
        let wino_conv = layer(ConvAlgorithm::Winograd)?;
        let x = GpuTensor::new(&ctx.gpu, "x", ic as u32, h, w)?;
        x.write(&ctx.gpu, &ramp(ic * (h * w) as usize, 13, 0.1))?;
        let y = GpuTensor::new(&ctx.gpu, "y", oc as u32, h, w)?;
        let ws = Workspace::new(&ctx.gpu, wino_conv.workspace())?;
        let input = ConvInput::Activation(&x, &ws);
        let (mut direct, mut wino) = (Plan::default(), Plan::default());
        for _ in 0..REPS {
            direct_conv.record(&ctx, &mut direct, "direct", input, &y, None)?;
            wino_conv.record(&ctx, &mut wino, "winograd", input, &y, None)?;
        }
        direct.run(&ctx.gpu)?; // compiles the pipelines
        wino.run(&ctx.gpu)?;
        let (mut best_direct, mut best_wino) = (f64::MAX, f64::MAX);
        for _ in 0..3 {
            for (plan, best) in [(&direct, &mut best_direct), (&wino, &mut best_wino)] {
                let t = Instant::now();
                plan.run(&ctx.gpu)?;
                *best = best.min(t.elapsed().as_secs_f64() * 1e3 / REPS as f64);
            }
        }
        println!(
            "{ic:4} -> {oc:4} at {h:3}x{w:3}, dilation {dil:2}: direct {best_direct:8.3} ms, Winograd {best_wino:8.3} ms, {:.2}x",
            best_direct / best_wino
        );
    }
    Ok(())
}
