//! `posefm bench`: frames per second, or the profile, plan or GEMM tiles of one frame.

use std::path::PathBuf;

use posefm::{bench, Result};

use crate::console::{out, Status};
use crate::gpu_args::GpuArgs;
use crate::value;

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Weights file (.safetensors); default: synthetic weights.
    #[arg(long, short, value_name = "FILE")]
    weights: Option<PathBuf>,
    /// Timed frames.
    #[arg(
        long,
        value_name = "N",
        default_value_t = 5,
        value_parser = value::frame_count,
        allow_negative_numbers = true
    )]
    frames: usize,
    /// Untimed frames first.
    #[arg(
        long,
        value_name = "N",
        default_value_t = 2,
        value_parser = value::whole_number,
        allow_negative_numbers = true
    )]
    warmup: usize,
    /// m, samples per pair.
    #[arg(
        long,
        value_name = "M",
        default_value_t = 10,
        value_parser = value::samples,
        allow_negative_numbers = true
    )]
    samples: usize,
    /// num_t, points of the ODE time grid (num_t - 1 midpoint steps).
    #[arg(
        long,
        value_name = "N",
        default_value_t = 5,
        value_parser = value::steps,
        allow_negative_numbers = true
    )]
    steps: usize,
    /// Print one JSON object: {"adapter","fps","pipelined_fps","ms":{..,"total"},"gflops",
    /// "gpu_mem_mb","kernels","conv_kernels",..}.
    #[arg(long)]
    json: bool,
    /// Instead, time every dispatch of one pair on its own and list the slowest layers.
    #[arg(long, conflicts_with_all = ["json", "plan"])]
    profile: bool,
    /// Instead, list every dispatch of one streamed frame with the chosen kernels (kernel,
    /// workgroup size and count, multiply-adds, the longest chain of them in one
    /// invocation, bytes read and written) and a lower bound on an H100-class GPU: the sum
    /// of max(MACs x instructions per FMA / 30e12 (494.7e12, the FP16 tensor peak, for the
    /// cooperative-matrix kernels), chain / 1.7e9, bytes / 3e12) + 2 us per dispatch
    /// (instructions per FMA: RADV's count of the kernel's inner loop for navi31, 1 where not
    /// measured); then the
    /// largest dispatch (its ms at 0.1 TFLOP/s, against a watchdog's 2 s) and the GPU memory
    /// plan (the buffers built with the engine). Runs nothing
    /// on the adapter; with --json one object
    /// {"kernels","adapter","bound_ms","largest","memory","dispatches"}.
    #[arg(long, conflicts_with = "tiles")]
    plan: bool,
    /// Instead, time every distinct conv shape of the model with every GEMM tile of the gpu
    /// kernel set (each dispatch alone, GPU timestamps, best of 3) beside the tile the set
    /// chooses: how a GPU's tiles are tuned. Slow on CPU adapters.
    #[arg(long, conflicts_with = "profile")]
    tiles: bool,
    #[command(flatten)]
    gpu: GpuArgs,
}

/// What `posefm bench` does: time frames, or one of its other reports.
enum BenchMode {
    Frames,
    Profile,
    Plan,
    Tiles,
}

impl BenchMode {
    fn of(profile: bool, plan: bool, tiles: bool) -> Self {
        match (profile, plan, tiles) {
            (true, _, _) => BenchMode::Profile,
            (_, true, _) => BenchMode::Plan,
            (_, _, true) => BenchMode::Tiles,
            _ => BenchMode::Frames,
        }
    }
}

pub fn run(args: BenchArgs) -> Result<()> {
    let (json, mode) = (
        args.json,
        BenchMode::of(args.profile, args.plan, args.tiles),
    );
    let opts = bench::BenchOptions {
        weights: args.weights,
        frames: args.frames,
        warmup: args.warmup,
        samples: args.samples,
        num_t: args.steps,
        gpu: args.gpu.options()?,
    };
    let text = match mode {
        BenchMode::Profile => bench::profile(&opts)?,
        BenchMode::Plan => {
            let report = bench::plan(&opts)?;
            match json {
                true => format!("{}\n", report.to_json()),
                false => report.table(),
            }
        }
        BenchMode::Tiles if json => {
            format!("{}\n", bench::tiles_json(&bench::tiles(&opts, |_| {})?))
        }
        BenchMode::Tiles => {
            out(&bench::tiles_header())?;
            let mut failed = None;
            bench::tiles(&opts, |row| {
                if let Err(e) = out(&bench::tiles_row(row)) {
                    failed.get_or_insert(e);
                }
            })?;
            failed.map_or(Ok(()), Err)?;
            String::new()
        }
        BenchMode::Frames => {
            let mut status = Status::new("bench");
            let report = bench::run_reporting(&opts, &mut |step| status.say(step));
            status.finish();
            let report = report?;
            match json {
                true => format!("{}\n", report.to_json()),
                false => report.table(),
            }
        }
    };
    out(&text)
}
