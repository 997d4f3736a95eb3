//! `cargo bench --bench conv_variants`: direct against Winograd convolution, the same layer on
//! the same input, for the model's 3x3 stride-1 shapes (the measurements behind
//! `posefm::ops::winograd::pays`). Each variant runs 20 times in one submission; the best of 3
//! submissions is reported. Needs an adapter with the Winograd path (a CPU adapter such as
//! lavapipe: `Context::winograd`).

use std::time::Instant;

use posefm::gpu::{Context, GpuTensor, Plan};
use posefm::ops::{self, winograd, Act, ConvWeights};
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
    if !ctx.winograd {
        println!("this adapter runs no Winograd convolutions (Context::winograd is off)");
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
        let cw = ConvWeights::new(&ctx, "conv", &weight, &bias, 1, dil, dil, Act::Leaky)?;
        let x = GpuTensor::new(&ctx.gpu, "x", ic as u32, h, w)?;
        x.write(&ctx.gpu, &ramp(ic * (h * w) as usize, 13, 0.1))?;
        let y = GpuTensor::new(&ctx.gpu, "y", oc as u32, h, w)?;
        let ws = winograd::Workspace::new(&ctx.gpu, [(ic as u32, oc as u32, h, w, dil)])?;
        let (mut direct, mut wino) = (Plan::default(), Plan::default());
        for _ in 0..REPS {
            ops::conv(&ctx, &mut direct, "direct", &cw, &x, &y, None)?;
            let t = ws.tiles(ic as u32, h, w, dil)?;
            winograd::transform_input(&ctx, &mut wino, "tiles", &x, &t)?;
            winograd::conv(&ctx, &mut wino, "winograd", &cw, &t, &ws, &y, None)?;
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
