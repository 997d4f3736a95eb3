//! The small commands: inspect, synth-weights, adapters and kernels.

use std::path::PathBuf;

use clap::ValueEnum;
use posefm::gpu::{self, list_adapters};
use posefm::{synth, ModelKind, Result, Weights};

use crate::console::{inform, out, Status};
use crate::gpu_args::GpuArgs;

#[derive(Clone, Copy, ValueEnum)]
pub enum SynthVariant {
    Posefm,
    Tartanvo,
}

pub fn inspect(weights: PathBuf) -> Result<()> {
    let w = Weights::load(&weights)?;
    let mut text = String::new();
    for (name, shape) in w.list() {
        text.push_str(&format!("{name}\t{shape:?}\n"));
    }
    text.push_str(&format!(
        "# {}: {} checkpoint, {} tensors, {} parameters, source: {}\n",
        weights.display(),
        w.model.name(),
        w.list().len(),
        w.parameter_count(),
        w.source
    ));
    out(&text)?;
    Ok(())
}

pub fn synth_weights(seed: u64, variant: SynthVariant, out: PathBuf) -> Result<()> {
    let variant = match variant {
        SynthVariant::Posefm => ModelKind::PoseFm,
        SynthVariant::Tartanvo => ModelKind::TartanVo,
    };
    synth::synth_weights(variant, seed).save(&out)?;
    inform(&format!(
        "wrote {} ({} weights, seed {seed})",
        out.display(),
        variant.name()
    ));
    Ok(())
}

pub fn adapters(verbose: bool, gpu_args: &GpuArgs) -> Result<()> {
    let adapters = match verbose {
        true => gpu::adapter_reports(&gpu_args.options()?),
        false => list_adapters()
            .into_iter()
            .map(|a| format!("{a}\n"))
            .collect(),
    };
    if adapters.is_empty() {
        return Err(posefm::Error::NoAdapter);
    }
    out(&adapters.concat())?;
    inform("(choose one with --adapter NAME or POSEFM_ADAPTER=NAME)");
    Ok(())
}

pub fn kernels(json: bool, gpu_args: &GpuArgs, matrix: Option<(u32, u32)>) -> Result<()> {
    let options = gpu_args.options()?;
    let mut status = Status::new("kernels");
    status.say("building both models with every kernel set the adapter runs (every pipeline compiled: about 40 s on lavapipe)");
    let catalog = posefm::kernel_catalog::Catalog::build(&options);
    status.finish();
    let mut catalog = catalog?;
    if let Some((size, lanes)) = matrix {
        catalog.list_matrix_kernels(size, lanes);
    }
    match json {
        true => out(&format!("{}\n", catalog.to_json()?)),
        false => out(&catalog.table()?),
    }
}

pub fn merge(out: &std::path::Path, chunks: &[PathBuf]) -> Result<()> {
    let (results, files) = posefm::run::merge(out, chunks)?;
    let names: Vec<String> = (files.iter())
        .filter_map(|f| f.file_name())
        .map(|n| n.to_string_lossy().into_owned())
        .collect();
    inform(&format!(
        "{}: {} chunks, {} frames, {} pairs; wrote into {}: {}",
        results.name,
        chunks.len(),
        results.timestamps.len(),
        results.motions.len(),
        out.display(),
        names.join(", ")
    ));
    Ok(())
}
