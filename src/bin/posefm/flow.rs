//! `posefm flow`: the optical flow of an image pair.

use std::path::{Path, PathBuf};

use posefm::io::image::Image;
use posefm::{Engine, Error, Result, SamplerConfig, Weights};

use crate::console::inform;
use crate::gpu_args::GpuArgs;

#[derive(clap::Args)]
pub struct FlowArgs {
    /// Weights file (.safetensors; see weights-format/SPEC.md).
    #[arg(long, short, value_name = "FILE")]
    weights: PathBuf,
    /// First image (PNG or JPEG).
    #[arg(long, value_name = "FILE")]
    img1: PathBuf,
    /// Second image, same size as the first.
    #[arg(long, value_name = "FILE")]
    img2: PathBuf,
    /// Output .flo file (Middlebury); needed unless --png is given.
    #[arg(long, short, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Write a colour-coded PNG of the flow (Middlebury colour wheel: hue the direction,
    /// saturation the length, relative to the largest flow), at the flow's 160x112.
    #[arg(long, value_name = "FILE")]
    png: Option<PathBuf>,
    /// Draw the --png at the size of the 640x448 network crop instead (the flow sampled
    /// bilinearly), with the colour wheel as a legend in the lower right corner: its rim
    /// is the largest flow.
    #[arg(long, requires = "png")]
    png_crop: bool,
    #[command(flatten)]
    gpu: GpuArgs,
}

impl FlowArgs {
    /// Whether a .flo or a picture is asked for (the parser refuses a command with neither).
    pub fn has_output(&self) -> bool {
        self.out.is_some() || self.png.is_some()
    }
}

pub fn run(args: FlowArgs) -> Result<()> {
    let FlowArgs {
        weights,
        img1,
        img2,
        out,
        png,
        png_crop,
        gpu,
    } = args;
    // Everything that can be checked is checked before the GPU work.
    let (a, b) = (Image::load(&img1)?, Image::load(&img2)?);
    if (a.width, a.height) != (b.width, b.height) {
        return Err(Error::Invalid(format!(
            "{} is {}x{} but {} is {}x{}: the two images of a pair must have one size",
            img1.display(),
            a.width,
            a.height,
            img2.display(),
            b.width,
            b.height
        )));
    }
    for p in out.iter().chain(&png) {
        let dir = p
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        posefm::io::check_writable_dir(dir, "output folder")?;
    }
    let weights = Weights::load(&weights)?;
    let mut engine = Engine::new(gpu.ctx()?, &weights, SamplerConfig::default())?;
    let flow = engine.flow(&a, &b)?;
    if let Some(out) = &out {
        posefm::io::write_atomic(out, &flow.to_flo())?;
    }
    if let Some(png) = &png {
        let picture = match png_crop {
            true => flow.to_color_with_legend(posefm::engine::NET_W / flow.width),
            false => flow.to_color(),
        };
        let mut bytes = Vec::new();
        picture
            .write_to(
                &mut std::io::Cursor::new(&mut bytes),
                image::ImageFormat::Png,
            )
            .map_err(|e| {
                posefm::Error::Invalid(format!("{}: cannot encode PNG: {e}", png.display()))
            })?;
        posefm::io::write_atomic(png, &bytes)?;
    }
    let written: Vec<String> = out
        .iter()
        .chain(&png)
        .map(|p| p.display().to_string())
        .collect();
    inform(&format!(
        "wrote {} ({}x{} flow) on {}",
        written.join(", "),
        flow.width,
        flow.height,
        engine.ctx.gpu.describe()
    ));
    Ok(())
}
