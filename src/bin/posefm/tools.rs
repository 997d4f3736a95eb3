//! The small commands: inspect, synth-weights, adapters and kernels.

use std::path::PathBuf;

use clap::ValueEnum;
use posefm::gpu::{self, list_adapters};
use posefm::{synth, ModelKind, Result, Weights};

use crate::console::{inform, out};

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

pub fn adapters(verbose: bool) -> Result<()> {
    let adapters = match verbose {
        true => gpu::adapter_reports(),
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

pub fn kernels(json: bool, adapter: Option<String>, matrix: Option<(u32, u32)>) -> Result<()> {
    let mut options = posefm::gpu::Options::from_vars(|name| std::env::var(name).ok())?;
    if adapter.is_some() {
        options.adapter = adapter;
    }
    let mut catalog = posefm::kernel_catalog::Catalog::build(&options)?;
    if let Some((size, lanes)) = matrix {
        catalog.list_matrix_kernels(size, lanes);
    }
    match json {
        true => out(&format!("{}\n", catalog.to_json()?)),
        false => out(&catalog.table()?),
    }
}
