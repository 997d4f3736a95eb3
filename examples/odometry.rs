//! Streaming odometry with the library API: two weights-free ways to try it.
//!
//! ```text
//! cargo run --release --example odometry -- [WEIGHTS.safetensors] [IMAGE ...]
//! ```
//! Without arguments it uses synthetic weights and the two test frames, so the numbers are
//! meaningless but every stage runs; with real weights and a sequence it prints each motion.

use posefm::io::image::Image;
use posefm::{gpu::Context, synth, Engine, Intrinsics, ModelKind, SamplerConfig, Weights};

fn main() -> posefm::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let weights = match args.first() {
        Some(path) => Weights::load(path.as_ref())?,
        None => synth::synth_weights(ModelKind::PoseFm, 7),
    };
    let frames: Vec<String> = if args.len() > 1 {
        args[1..].to_vec()
    } else {
        ["tests/data/frame0.png", "tests/data/frame1.png"]
            .map(String::from)
            .to_vec()
    };
    let engine = Engine::new(Context::new(None)?, &weights, SamplerConfig::default())?;
    println!(
        "{} weights on {}",
        engine.model().name(),
        engine.ctx.gpu.describe()
    );
    // TartanAir's camera; use your own calibration here.
    let mut odo = engine.odometry(Intrinsics::new(320.0, 320.0, 320.0, 240.0)?);
    for path in &frames {
        if let Some(m) = odo.push(&Image::load(path.as_ref())?)? {
            let t = &m.mean;
            println!("{path}: t = ({:+.4} {:+.4} {:+.4}) r = ({:+.5} {:+.5} {:+.5})  std(t) = ({:.4} {:.4} {:.4})", t[0], t[1], t[2], t[3], t[4], t[5], m.std[0], m.std[1], m.std[2]);
        }
    }
    let last = odo
        .trajectory()
        .camera()
        .last()
        .copied()
        .unwrap_or(posefm::Pose::IDENTITY);
    println!("final camera position {:?}", last.t);
    Ok(())
}
