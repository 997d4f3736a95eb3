//! The benchmark behind `posefm bench` and `cargo bench --bench fps`: a stream of generated
//! frames through [`Odometry`](crate::Odometry), warm-up first, then per-stage medians.
//!
//! [`profile`] and [`plan`] report on the dispatches of one frame (dispatches.rs), [`tiles()`]
//! times the GEMM tiles (tiles.rs); efficiency.rs holds the compiler's instructions per FMA the
//! plan's bound prices.

mod dispatches;
mod efficiency;
mod tiles;

pub use dispatches::{
    plan, profile, PlanReport, PlannedDispatch, PLAN_BYTES_PER_S, PLAN_CHAIN_PER_S,
    PLAN_DISPATCH_S, PLAN_MACS_PER_S, WATCHDOG_FLOPS_PER_S,
};
pub use efficiency::{instructions_per_fma, NAVI31_K_STEP};
pub use tiles::{tiles, tiles_header, tiles_json, tiles_row, TileTiming};

use std::path::PathBuf;
use std::time::Instant;

use crate::arch::ModelKind;
use crate::engine::STAGES;
use crate::error::Result;
use crate::gpu::{self, Context};
use crate::io::image::Image;
use crate::model::sampler::{InitialSamples, SamplerConfig};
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
