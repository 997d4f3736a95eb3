//! The posefm command line. Every failure prints one line `error: ...` and exits with 1.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};
use posefm::gpu::{list_adapters, Ctx, ADAPTER_ENV};
use posefm::io::image::Image;
use posefm::model::Variant;
use posefm::{synth, Engine, Result, SamplerConfig, Weights};

#[derive(Parser)]
#[command(name = "posefm", version, about = "PoseFM / TartanVO visual odometry on the GPU (wgpu + WGSL)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Optical flow of an image pair with the checkpoint's PWC-Net, written as Middlebury .flo.
    ///
    /// Both images are preprocessed as the published models expect (centre crop to 448x640,
    /// enlarged first when smaller). The flow is at 1/4 resolution, 112x160, in pixels of the
    /// 448x640 crop (the network output x 20).
    Flow {
        /// Weights file (.safetensors; see weights-format/SPEC.md).
        #[arg(long)]
        weights: PathBuf,
        /// First image (PNG or JPEG).
        #[arg(long)]
        img1: PathBuf,
        /// Second image, same size as the first.
        #[arg(long)]
        img2: PathBuf,
        /// Output .flo file.
        #[arg(long)]
        out: PathBuf,
        /// Also write a colour-coded PNG of the flow.
        #[arg(long)]
        png: Option<PathBuf>,
        #[command(flatten)]
        gpu: GpuArgs,
    },
    /// List and validate the tensors of a weights file.
    Inspect {
        /// Weights file (.safetensors).
        weights: PathBuf,
    },
    /// Write deterministic synthetic weights (fan-in scaled), for tests and benchmarks.
    SynthWeights {
        #[arg(long, default_value_t = 7)]
        seed: u64,
        #[arg(long, value_enum, default_value_t = SynthVariant::Posefm)]
        variant: SynthVariant,
        /// Output .safetensors file.
        #[arg(long)]
        out: PathBuf,
    },
    /// List the GPU adapters wgpu can see (names usable with --adapter).
    Adapters,
}

#[derive(clap::Args)]
struct GpuArgs {
    /// Use the adapter whose name contains NAME (case-insensitive); default: the environment
    /// variable POSEFM_ADAPTER, else the high-performance adapter. See `posefm adapters`.
    #[arg(long, value_name = "NAME")]
    adapter: Option<String>,
}

#[derive(Clone, Copy, ValueEnum)]
enum SynthVariant {
    Posefm,
    Tartanvo,
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Flow { weights, img1, img2, out, png, gpu } => {
            let weights = Weights::load(&weights)?;
            let (a, b) = (Image::load(&img1)?, Image::load(&img2)?);
            let mut engine = Engine::new(Ctx::new(gpu.adapter.as_deref())?, &weights, SamplerConfig::default())?;
            let flow = engine.flow(&a, &b)?;
            posefm::io::write_atomic(&out, &flow.to_flo())?;
            if let Some(png) = png {
                let mut bytes = Vec::new();
                flow.to_color()
                    .write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
                    .map_err(|e| posefm::Error::Invalid(format!("{}: cannot encode PNG: {e}", png.display())))?;
                posefm::io::write_atomic(&png, &bytes)?;
            }
            eprintln!("wrote {} ({}x{} flow) on {}", out.display(), flow.width, flow.height, engine.ctx.gpu.describe());
            Ok(())
        }
        Command::Inspect { weights } => {
            let w = Weights::load(&weights)?;
            for (name, shape) in w.list() {
                println!("{name}\t{shape:?}");
            }
            println!("# {}: {} checkpoint, {} tensors, {} parameters, source: {}", weights.display(), w.variant.name(), w.list().len(), w.parameter_count(), w.source);
            Ok(())
        }
        Command::SynthWeights { seed, variant, out } => {
            let variant = match variant {
                SynthVariant::Posefm => Variant::PoseFm,
                SynthVariant::Tartanvo => Variant::TartanVo,
            };
            synth::synth_weights(variant, seed).save(&out)?;
            eprintln!("wrote {} ({} weights, seed {seed})", out.display(), variant.name());
            Ok(())
        }
        Command::Adapters => {
            let adapters = list_adapters();
            if adapters.is_empty() {
                return Err(posefm::Error::NoAdapter);
            }
            for a in adapters {
                println!("{a}");
            }
            eprintln!("(choose one with --adapter NAME or {ADAPTER_ENV}=NAME)");
            Ok(())
        }
    }
}
