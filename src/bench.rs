//! The benchmark behind `posefm bench` and `cargo bench --bench fps`: a stream of generated
//! frames through [`Odometry`](crate::Odometry), warm-up first, then per-stage medians.

use std::path::PathBuf;
use std::time::Instant;

use crate::arch::ModelKind;
use crate::engine::STAGES;
use crate::error::Result;
use crate::gpu::{self, Context, GpuTensor, Plan};
use crate::io::image::Image;
use crate::model::sampler::{InitialSamples, SamplerConfig};
use crate::model::{fmnet, pwc};
use crate::ops::conv::{gemm, ConvAlgorithm};
use crate::ops::{Act, Conv, ConvInput, ConvSpec, InputKind, Workspace};
use crate::weights::Tensor;
use crate::{synth, Engine, Intrinsics, Weights};

/// What to run.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// A weights file; synthetic PoseFM weights (seed 7) when None.
    pub weights: Option<PathBuf>,
    /// Timed frames (each is one image pair of the stream), after `warmup` frames.
    pub frames: usize,
    pub warmup: usize,
    pub samples: usize,
    pub num_t: usize,
    /// Adapter and kernel choices.
    pub gpu: gpu::Options,
}

impl Default for BenchOptions {
    fn default() -> Self {
        BenchOptions {
            weights: None,
            frames: 5,
            warmup: 2,
            samples: 10,
            num_t: 5,
            gpu: gpu::Options::default(),
        }
    }
}

/// Medians over the timed frames.
#[derive(Clone, Debug)]
pub struct BenchReport {
    pub adapter: String,
    pub variant: &'static str,
    /// "f32" or "f16": how the convolution weights are stored.
    pub conv_weights: &'static str,
    /// The kernel set: "cpu", "gpu" or "portable".
    pub kernels: &'static str,
    /// The convolution kernels: "winograd" (the CPU set: Winograd where it pays, subgroup
    /// kernels elsewhere), "subgroup" (the CPU set without Winograd), "gemm" (the GPU set) or
    /// "portable".
    pub conv_kernels: &'static str,
    pub frames: usize,
    pub samples: usize,
    pub num_t: usize,
    /// (stage, median ms): upload (CPU), the GPU stages of [`STAGES`], readback (CPU).
    pub stages: Vec<(String, f64)>,
    /// Median wall-clock ms per frame, end to end.
    pub total_ms: f64,
    pub fps: f64,
    /// Wall-clock ms per frame of a pipelined stream (frame n + 1 submitted before frame n's
    /// samples are read), the same frames after the same warm-up.
    pub pipelined_ms: f64,
    /// Multiply-accumulates per frame of the stream (one pyramid, decoder, encoder, sampler).
    pub macs: u64,
    /// (stage, MACs) for the GFLOP/s of each GPU stage.
    pub stage_macs: Vec<(String, u64)>,
    pub gpu_mem_mb: f64,
    /// Whether GPU stage times come from timestamp queries.
    pub timestamps: bool,
}

impl BenchReport {
    /// Sustained GFLOP/s end to end (2 FLOP per MAC).
    pub fn gflops(&self) -> f64 {
        2.0 * self.macs as f64 / (self.total_ms * 1e6)
    }

    /// `{"adapter":..,"fps":..,"ms":{..stages..,"total":..},"gflops":..,"gpu_mem_mb":..}`.
    pub fn to_json(&self) -> String {
        let stages: Vec<String> = self
            .stages
            .iter()
            .map(|(k, v)| format!("\"{k}\":{v:.3}"))
            .collect();
        format!(
            "{{\"adapter\":{},\"fps\":{:.5},\"ms\":{{{},\"total\":{:.3}}},\"gflops\":{:.3},\"gpu_mem_mb\":{:.1},\"samples\":{},\"steps\":{},\"frames\":{},\"variant\":\"{}\",\"conv_weights\":\"{}\",\"kernels\":\"{}\",\"conv_kernels\":\"{}\",\"pipelined_fps\":{:.5}}}",
            json_string(&self.adapter),
            self.fps,
            stages.join(","),
            self.total_ms,
            self.gflops(),
            self.gpu_mem_mb,
            self.samples,
            self.num_t,
            self.frames,
            self.variant,
            self.conv_weights,
            self.kernels,
            self.conv_kernels,
            1e3 / self.pipelined_ms
        )
    }

    /// A human-readable table.
    pub fn table(&self) -> String {
        let mut out = format!(
            "adapter {}\n{} weights ({} conv weights, {} kernel set, {} conv kernels), m = {}, num_t = {}, {} timed frames (median)\n\n{:<12}{:>12}{:>12}\n",
            self.adapter, self.variant, self.conv_weights, self.kernels, self.conv_kernels, self.samples, self.num_t, self.frames, "stage", "ms", "GFLOP/s"
        );
        for (name, ms) in &self.stages {
            let macs = self
                .stage_macs
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, m)| *m)
                .unwrap_or(0);
            let rate = if macs > 0 && *ms > 0.0 {
                format!("{:.2}", 2.0 * macs as f64 / (ms * 1e6))
            } else {
                "-".into()
            };
            out += &format!("{name:<12}{ms:>12.2}{rate:>12}\n");
        }
        out += &format!(
            "{:<12}{:>12.2}{:>12.2}\n\n",
            "total",
            self.total_ms,
            self.gflops()
        );
        out += &format!(
            "{:.4} frames per second, {:.1} GFLOP per frame, {:.0} MB of GPU buffers{}\n",
            self.fps,
            2.0 * self.macs as f64 / 1e9,
            self.gpu_mem_mb,
            if self.timestamps {
                ""
            } else {
                " (no timestamp queries: GPU stages not timed)"
            }
        );
        out += &format!(
            "pipelined stream (frame n + 1 submitted before frame n is read): {:.2} ms per frame, {:.4} frames per second\n",
            self.pipelined_ms,
            1e3 / self.pipelined_ms
        );
        out
    }
}

fn json_string(s: &str) -> String {
    format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))
}

/// A deterministic textured frame, shifted by `n` pixels per frame so the flow is non-trivial.
pub fn frame(n: usize, width: u32, height: u32) -> Image {
    let mut rgba = Vec::with_capacity((4 * width * height) as usize);
    for y in 0..height {
        for x in 0..width {
            let (u, v) = (x as f32 + 3.0 * n as f32, y as f32 + n as f32);
            let r = 128.0 + 60.0 * (u * 0.031).sin() + 40.0 * (v * 0.017 + u * 0.011).cos();
            let g = 128.0 + 70.0 * (v * 0.023).sin() * (u * 0.007).cos();
            let b = 128.0 + 50.0 * ((u + v) * 0.013).sin() + 30.0 * (u * 0.052).cos();
            rgba.extend([r as u8, g as u8, b as u8, 255]);
        }
    }
    Image {
        width,
        height,
        rgba,
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    if v.is_empty() {
        0.0
    } else {
        v[v.len() / 2]
    }
}

/// The engine the benchmark runs: the given weights or synthetic ones, seeded x0.
fn engine(opts: &BenchOptions) -> Result<Engine> {
    let weights = match &opts.weights {
        Some(p) => Weights::load(p)?,
        None => synth::synth_weights(ModelKind::PoseFm, 7),
    };
    let config = SamplerConfig {
        samples: opts.samples,
        num_t: opts.num_t,
        init: InitialSamples::Seed(0),
    };
    Engine::new(Context::with_options(&opts.gpu)?, &weights, config)
}

/// Times every dispatch of one pair on its own (`posefm bench --profile`): the slowest
/// dispatches and the totals per layer family, as a table.
pub fn profile(opts: &BenchOptions) -> Result<String> {
    let mut engine = engine(opts)?;
    let k = Intrinsics::new(320.0, 320.0, 320.0, 240.0)?;
    let (a, b) = (frame(0, 640, 480), frame(1, 640, 480));
    engine.estimate(&a, &b, &k)?; // compiles every pipeline
    let times = engine.profile()?;
    let total: f64 = times.iter().map(|(_, _, ms)| ms).sum();
    // Family: the label without digits ("decoder2.conv3" -> "decoder.conv").
    let mut families: Vec<(String, f64, usize)> = Vec::new();
    for (label, _, ms) in &times {
        let family: String = label.chars().filter(|c| !c.is_ascii_digit()).collect();
        match families.iter_mut().find(|f| f.0 == family) {
            Some(f) => {
                f.1 += ms;
                f.2 += 1;
            }
            None => families.push((family, *ms, 1)),
        }
    }
    families.sort_by(|x, y| y.1.total_cmp(&x.1));
    let mut slowest = times.clone();
    slowest.sort_by(|x, y| y.2.total_cmp(&x.2));
    let mut out = format!(
        "adapter {}, {} kernels ({} convolutions)
{} dispatches, {total:.1} ms when each runs alone

by family:
",
        engine.ctx.gpu.describe(),
        engine.ctx.kernels.set.name(),
        engine.ctx.kernels.conv_name(),
        times.len()
    );
    for (family, ms, n) in &families {
        out += &format!(
            "{ms:10.1} ms {:5.1}%  {n:3}x  {family}
",
            100.0 * ms / total
        );
    }
    out += "
slowest dispatches:
";
    for (label, kernel, ms) in slowest.iter().take(15) {
        out += &format!(
            "{ms:10.1} ms  {label:32} {}
",
            kernel.describe()
        );
    }
    Ok(out)
}

/// The H100-class machine `posefm bench --plan` prices dispatches for: multiply-adds per
/// second (half the fp32 peak), one multiply-add per cycle along a chain, device-memory bytes
/// per second, and the cost of one dispatch.
pub const PLAN_MACS_PER_S: f64 = 30e12;
pub const PLAN_CHAIN_PER_S: f64 = 1.7e9;
pub const PLAN_BYTES_PER_S: f64 = 3e12;
pub const PLAN_DISPATCH_S: f64 = 2e-6;

/// The slowest GPU a dispatch should not stall for long: an integrated GPU at a quarter of its
/// peak, 0.1 TFLOP/s. A watchdog resets a GPU whose queue hangs (Windows' TDR after 2 s), so
/// no single dispatch may come near that there.
pub const WATCHDOG_FLOPS_PER_S: f64 = 1e11;

/// One dispatch of a frame and its lower bound on an H100-class GPU.
#[derive(Clone, Debug)]
pub struct PlannedDispatch {
    pub label: String,
    pub work: gpu::Workload,
    /// max(MACs / 30e12, chain / 1.7e9, bytes / 3e12) + 2 us, in ms.
    pub bound_ms: f64,
}

/// Every dispatch of one streamed 640x480 frame with the chosen kernels, as the engine records
/// them, and the frame's lower bound (`posefm bench --plan`). Runs nothing on the adapter.
pub struct PlanReport {
    pub adapter: String,
    pub kernels: &'static str,
    pub dispatches: Vec<PlannedDispatch>,
}

impl PlanReport {
    pub fn bound_ms(&self) -> f64 {
        self.dispatches.iter().map(|d| d.bound_ms).sum()
    }

    /// The dispatch of the most multiply-adds, and its ms at [`WATCHDOG_FLOPS_PER_S`].
    pub fn largest(&self) -> Option<(&PlannedDispatch, f64)> {
        let d = self.dispatches.iter().max_by_key(|d| d.work.cost.macs)?;
        Some((
            d,
            1e3 * 2.0 * d.work.cost.macs as f64 / WATCHDOG_FLOPS_PER_S,
        ))
    }

    /// `{"kernels":..,"adapter":..,"bound_ms":..,"dispatches":[{..}, ..]}`.
    pub fn to_json(&self) -> String {
        let dispatches: Vec<String> = self
            .dispatches
            .iter()
            .map(|d| {
                let (w, c) = (&d.work, &d.work.cost);
                format!(
                    "{{\"label\":{},\"kernel\":{},\"workgroup_size\":{},\"workgroups\":[{},{},{}],\"macs\":{},\"chain\":{},\"bytes\":{},\"bound_ms\":{:.6}}}",
                    json_string(&d.label),
                    json_string(&w.kernel.describe()),
                    w.kernel.workgroup_size(),
                    w.groups[0],
                    w.groups[1],
                    w.groups[2],
                    c.macs,
                    c.chain,
                    c.bytes,
                    d.bound_ms
                )
            })
            .collect();
        let largest = match self.largest() {
            Some((d, ms)) => format!(
                "{{\"label\":{},\"kernel\":{},\"macs\":{},\"ms_at_0_1_tflops\":{ms:.3}}}",
                json_string(&d.label),
                json_string(&d.work.kernel.describe()),
                d.work.cost.macs
            ),
            None => "null".into(),
        };
        format!(
            "{{\"kernels\":\"{}\",\"adapter\":{},\"bound_ms\":{:.4},\"largest\":{largest},\"dispatches\":[{}]}}",
            self.kernels,
            json_string(&self.adapter),
            self.bound_ms(),
            dispatches.join(",")
        )
    }

    /// A table: every dispatch, then the totals.
    pub fn table(&self) -> String {
        let mut out = format!(
            "{} kernels, planned on {}; bound per dispatch = max(MACs / 30e12, chain / 1.7e9, bytes / 3e12) + 2 us\n\n{:<34}{:<32}{:>5}{:>18}{:>14}{:>10}{:>12}{:>10}\n",
            self.kernels, self.adapter, "dispatch", "kernel", "wg", "workgroups", "MACs", "chain", "bytes", "bound us"
        );
        for d in &self.dispatches {
            let (w, c) = (&d.work, &d.work.cost);
            let [x, y, z] = w.groups;
            out += &format!(
                "{:<34}{:<32}{:>5}{:>18}{:>14}{:>10}{:>12}{:>10.2}\n",
                d.label,
                w.kernel.describe(),
                w.kernel.workgroup_size(),
                format!("{x}x{y}x{z}"),
                c.macs,
                c.chain,
                c.bytes,
                1e3 * d.bound_ms
            );
        }
        let macs: u64 = self.dispatches.iter().map(|d| d.work.cost.macs).sum();
        out += &format!(
            "\n{} dispatches, {:.1} GMAC executed, bound {:.3} ms per frame ({:.0} FPS)\n",
            self.dispatches.len(),
            macs as f64 / 1e9,
            self.bound_ms(),
            1e3 / self.bound_ms()
        );
        if let Some((d, ms)) = self.largest() {
            out += &format!(
                "largest dispatch: {} ({}), {:.1} GMAC: {ms:.0} ms at 0.1 TFLOP/s (an integrated GPU at a quarter of its peak; watchdogs reset a GPU after about 2 s)\n",
                d.label,
                d.work.kernel.describe(),
                d.work.cost.macs as f64 / 1e9
            );
        }
        out
    }
}

/// The dispatch plan of one streamed frame and its H100 lower bound.
pub fn plan(opts: &BenchOptions) -> Result<PlanReport> {
    let mut engine = engine(opts)?;
    let kernels = engine.ctx.kernels.set.name();
    let adapter = engine.ctx.gpu.describe();
    let dispatches = engine
        .stream_dispatches(640, 480, None)?
        .into_iter()
        .map(|(label, work)| {
            let c = work.cost;
            let s = (c.macs as f64 / PLAN_MACS_PER_S)
                .max(c.chain as f64 / PLAN_CHAIN_PER_S)
                .max(c.bytes as f64 / PLAN_BYTES_PER_S);
            PlannedDispatch {
                label,
                work,
                bound_ms: 1e3 * (s + PLAN_DISPATCH_S),
            }
        })
        .collect();
    Ok(PlanReport {
        adapter,
        kernels,
        dispatches,
    })
}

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

/// Wall-clock ms per frame of the frames after `warmup`, pushed as a pipelined stream.
fn pipelined(odo: crate::Odometry, frames: &[Image], warmup: usize) -> Result<f64> {
    let k = Intrinsics::new(320.0, 320.0, 320.0, 240.0)?;
    let mut odo = odo.into_engine().odometry(k);
    for img in &frames[..=warmup] {
        odo.push_pipelined(img)?;
    }
    odo.finish()?;
    let t0 = Instant::now();
    for img in &frames[warmup + 1..] {
        odo.push_pipelined(img)?;
    }
    odo.finish()?;
    Ok(t0.elapsed().as_secs_f64() * 1e3 / (frames.len() - warmup - 1) as f64)
}

/// Runs the benchmark.
pub fn run(opts: &BenchOptions) -> Result<BenchReport> {
    run_reporting(opts, &mut |_| {})
}

/// [`run`], saying through `status` what it does next: building the engine, each warm-up
/// and timed frame, the pipelined stream (the warm-up alone takes about 30 s on lavapipe).
pub fn run_reporting(opts: &BenchOptions, status: &mut dyn FnMut(&str)) -> Result<BenchReport> {
    status("building the engine: weights, GPU buffers, kernel compilation");
    let mut engine = engine(opts)?;
    let timestamps = engine.enable_timing();
    let adapter = engine.ctx.gpu.describe();
    let (flow_macs, encoder_macs, head_macs) = engine.macs();
    let pyramid_macs = engine.pyramid_macs();
    let variant = engine.model().name();
    let kernels = engine.ctx.kernels;
    let gpu_mem_mb = engine.ctx.gpu.allocated_bytes() as f64 / (1 << 20) as f64;
    let mut odo = engine.odometry(Intrinsics::new(320.0, 320.0, 320.0, 240.0)?);
    let (w, h) = (640, 480);
    let frames: Vec<Image> = (0..=opts.warmup + opts.frames)
        .map(|n| frame(n, w, h))
        .collect();

    let mut per_stage: Vec<Vec<f64>> = vec![Vec::new(); STAGES.len() + 2];
    let mut totals = Vec::new();
    for (n, img) in frames.iter().enumerate() {
        // Frame 0 only starts the stream; the warm-up and timed frames each end a pair.
        status(&match n {
            0 => {
                "first frame: no pair yet (a pair ends at the next frame), its feature pyramid only"
                    .into()
            }
            1 if opts.warmup > 0 => format!(
                "warm-up frame 1 of {} (the first pair compiles the pipelines)",
                opts.warmup
            ),
            n if n <= opts.warmup => format!("warm-up frame {n} of {}", opts.warmup),
            n => format!("timed frame {} of {}", n - opts.warmup, opts.frames),
        });
        let t0 = Instant::now();
        let motion = odo.push(img)?;
        let total = t0.elapsed().as_secs_f64() * 1e3;
        let (upload, readback) = odo.last_cpu_ms();
        let gpu = odo.stage_times()?;
        if motion.is_none() || n <= opts.warmup {
            continue;
        }
        totals.push(total);
        per_stage[0].push(upload);
        for (i, name) in STAGES.iter().enumerate() {
            per_stage[i + 1].push(
                gpu.iter()
                    .find(|(l, _)| l == name)
                    .map(|(_, ms)| *ms)
                    .unwrap_or(0.0),
            );
        }
        per_stage[STAGES.len() + 1].push(readback);
    }
    let names = std::iter::once("upload")
        .chain(STAGES)
        .chain(std::iter::once("readback"));
    let stages = names
        .zip(per_stage)
        .map(|(n, v)| (n.to_string(), median(v)))
        .collect();
    let total_ms = median(totals);
    status("the same frames as a pipelined stream");
    let pipelined_ms = pipelined(odo, &frames, opts.warmup)?;
    let decoder_macs = flow_macs - 2 * pyramid_macs;
    Ok(BenchReport {
        adapter,
        variant,
        conv_weights: if kernels.half_weights { "f16" } else { "f32" },
        kernels: kernels.set.name(),
        conv_kernels: kernels.conv_name(),
        frames: opts.frames,
        samples: opts.samples,
        num_t: opts.num_t,
        stages,
        total_ms,
        fps: 1e3 / total_ms,
        pipelined_ms,
        macs: pyramid_macs + decoder_macs + encoder_macs + head_macs,
        stage_macs: vec![
            ("pyramid".into(), pyramid_macs),
            ("decoder".into(), decoder_macs),
            ("encoder".into(), encoder_macs),
            ("sampler".into(), head_macs),
        ],
        gpu_mem_mb,
        timestamps,
    })
}
