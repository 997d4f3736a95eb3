//! How long `Engine::new` takes: five builds, each on a fresh context (the kernels compile
//! again; Mesa's shader cache, where the driver has one, stays as it is), and their median.
//!
//! ```text
//! cargo run --release --example engine_startup -- [WEIGHTS.safetensors]
//! ```
//! Without weights it builds synthetic PoseFM ones (the published shapes). `POSEFM_KERNELS`,
//! `POSEFM_ADAPTER` and the other variables of `posefm --help` choose as for the CLI.

use std::time::Instant;

use posefm::{gpu, synth, Engine, ModelKind, SamplerConfig, Weights};

fn main() -> posefm::Result<()> {
    let weights = match std::env::args().nth(1) {
        Some(path) => Weights::load(path.as_ref())?,
        None => synth::synth_weights(ModelKind::PoseFm, 7),
    };
    let options = gpu::Options::from_vars(|name| std::env::var(name).ok())?;
    let mut ms = Vec::new();
    for _ in 0..5 {
        let ctx = gpu::Context::with_options(&options)?;
        let started = Instant::now();
        let engine = Engine::new(ctx, &weights, SamplerConfig::default())?;
        ms.push(started.elapsed().as_secs_f64() * 1e3);
        println!(
            "Engine::new: {:.0} ms ({} weights, {:?} kernels, {})",
            ms[ms.len() - 1],
            engine.model().name(),
            engine.ctx.kernels.set,
            engine.ctx.gpu.describe()
        );
    }
    ms.sort_by(f64::total_cmp);
    println!("median of 5: {:.0} ms", ms[2]);
    Ok(())
}
