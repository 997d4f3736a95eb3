//! `posefm bench --tiles`: every conv shape of the models through every GEMM tile.

use crate::error::Result;
use crate::gpu::{self, Context, GpuTensor, Plan};
use crate::model::{fmnet, pwc};
use crate::ops::conv::{gemm, ConvAlgorithm};
use crate::ops::{Act, Conv, ConvInput, ConvSpec, InputKind, Workspace};
use crate::weights::Tensor;

use super::{json_string, BenchOptions};

/// One conv shape of the models timed with every GEMM tile (`posefm bench --tiles`).
pub struct TileTiming {
    /// The first layer of this shape.
    pub layer: String,
    pub spec: ConvSpec,
    /// The tile [`gemm::choose`] takes, and its split (direct where no tile fits the adapter).
    pub chosen: ConvAlgorithm,
    /// (tile, splits, best GPU ms of `TILE_REPS`) per tile of [`gemm::TILES`], split as
    /// `choose` would split it.
    pub times: Vec<(gpu::GemmTile, u32, f64)>,
}

const TILE_REPS: usize = 3;

/// Every distinct conv shape of PoseFM at 448x640 through every GEMM tile, each dispatch timed
/// on its own with GPU timestamps (best of 3): the table a GPU's tiles are tuned from. Each row
/// goes to `row` as soon as it is measured (an hour on lavapipe, seconds on a GPU).
pub fn tiles(opts: &BenchOptions, mut row: impl FnMut(&TileTiming)) -> Result<Vec<TileTiming>> {
    let ctx = Context::with_options(&opts.gpu)?;
    let mut layers = pwc::conv_layers((crate::engine::NET_H, crate::engine::NET_W));
    layers.extend(fmnet::conv_layers("poseNet", (4, 112, 160)));
    let mut seen = Vec::new();
    let mut out = Vec::new();
    for (layer, spec) in layers {
        let shape = ConvSpec {
            act: Act::None,
            input: InputKind::Activation,
            ..spec
        };
        if seen.contains(&shape) {
            continue;
        }
        seen.push(shape);
        let ramp =
            |n: u32, m: u32, s: f32| -> Vec<f32> { (0..n).map(|i| (i % m) as f32 * s).collect() };
        let weight = Tensor {
            shape: [shape.out_c, shape.in_c, shape.k, shape.k]
                .map(|d| d as usize)
                .to_vec(),
            data: ramp(shape.out_c * shape.in_c * shape.k * shape.k, 17, 0.01),
        };
        let bias = Tensor {
            shape: vec![shape.out_c as usize],
            data: vec![0.1; shape.out_c as usize],
        };
        let x = GpuTensor::new(&ctx.gpu, "x", shape.in_c, shape.h, shape.w)?;
        x.write(&ctx.gpu, &ramp(shape.in_c * shape.h * shape.w, 13, 0.1))?;
        let (oh, ow) = shape.out_size()?;
        let y = GpuTensor::new(&ctx.gpu, "y", shape.out_c, oh, ow)?;
        let mut times = Vec::new();
        for tile in gemm::TILES.into_iter().filter(|t| t.fits(ctx.profile())) {
            let ConvAlgorithm::Gemm { splits, .. } = gemm::choose_with(&shape, tile) else {
                unreachable!("choose_with gives a GEMM")
            };
            let algorithm = ConvAlgorithm::Gemm { tile, splits };
            let conv = Conv::with_algorithm(&ctx, &layer, &weight, &bias, shape, algorithm)?;
            let ws = Workspace::new(&ctx.gpu, conv.workspace())?;
            let mut plan = Plan::default();
            conv.record(
                &ctx,
                &mut plan,
                &layer,
                ConvInput::Activation(&x, &ws),
                &y,
                None,
            )?;
            plan.run(&ctx.gpu)?; // compiles the pipelines
            let mut best = f64::MAX;
            for _ in 0..TILE_REPS {
                let ms: f64 = plan.profile(&ctx.gpu)?.iter().map(|(_, _, ms)| ms).sum();
                best = best.min(ms);
            }
            times.push((tile, splits, best));
        }
        let timing = TileTiming {
            layer,
            spec: shape,
            chosen: gemm::choose(&shape, ctx.profile()).unwrap_or(ConvAlgorithm::Direct),
            times,
        };
        row(&timing);
        out.push(timing);
    }
    Ok(out)
}

/// The header of the tile table.
pub fn tiles_header() -> String {
    let mut out = format!("{:<28}{:>22}", "first layer", "shape");
    for tile in gemm::TILES {
        out += &format!("{:>18}", tile.name());
    }
    out + "  chosen\n"
}

/// One row of the tile table.
pub fn tiles_row(r: &TileTiming) -> String {
    let s = &r.spec;
    let shape = format!(
        "{}->{} {}x{} k{} s{} d{}",
        s.in_c, s.out_c, s.h, s.w, s.k, s.stride, s.dil
    );
    let mut out = format!("{:<28}{shape:>22}", r.layer);
    for (_, splits, ms) in &r.times {
        out += &format!("{:>18}", format!("{ms:.3} ms /{splits}"));
    }
    if let ConvAlgorithm::Gemm { tile, splits } = r.chosen {
        out += &format!("  {} /{splits}", tile.name());
    }
    out + "\n"
}

/// The tile table as JSON: one object per shape.
pub fn tiles_json(rows: &[TileTiming]) -> String {
    let rows: Vec<String> = rows
        .iter()
        .map(|r| {
            let s = &r.spec;
            let times: Vec<String> = r
                .times
                .iter()
                .map(|(t, splits, ms)| format!("{{\"tile\":\"{}\",\"splits\":{splits},\"ms\":{ms:.5}}}", t.name()))
                .collect();
            let chosen = match r.chosen {
                ConvAlgorithm::Gemm { tile, .. } => tile.name(),
                other => other.name().to_string(),
            };
            format!(
                "{{\"layer\":{},\"in_c\":{},\"out_c\":{},\"h\":{},\"w\":{},\"k\":{},\"stride\":{},\"dil\":{},\"chosen\":\"{chosen}\",\"times\":[{}]}}",
                json_string(&r.layer), s.in_c, s.out_c, s.h, s.w, s.k, s.stride, s.dil, times.join(",")
            )
        })
        .collect();
    format!("[{}]", rows.join(","))
}
