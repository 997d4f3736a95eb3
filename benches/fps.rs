//! `cargo bench --bench fps [-- --frames N --samples M --steps N --weights W --adapter NAME
//! --kernels SET --no-winograd --half-weights --json]`:
//! the same benchmark as `posefm bench`, with the same POSEFM_* variables.

use posefm::bench::{run, BenchOptions};
use posefm::gpu;

fn main() {
    let mut opts = BenchOptions {
        gpu: gpu::Options::from_vars(|name| std::env::var(name).ok())
            .unwrap_or_else(|e| fail(&e.to_string())),
        ..BenchOptions::default()
    };
    let mut json = false;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = |name: &str| {
            args.next()
                .unwrap_or_else(|| fail(&format!("{name} needs a value")))
        };
        match a.as_str() {
            "--frames" => opts.frames = parse(&value("--frames")),
            "--warmup" => opts.warmup = parse(&value("--warmup")),
            "--samples" => opts.samples = parse(&value("--samples")),
            "--steps" => opts.num_t = parse(&value("--steps")),
            "--weights" => opts.weights = Some(value("--weights").into()),
            "--adapter" => opts.gpu.adapter = Some(value("--adapter")),
            "--kernels" => {
                opts.gpu.kernels =
                    gpu::parse_kernels(&value("--kernels")).unwrap_or_else(|e| fail(&e.to_string()))
            }
            "--no-winograd" => opts.gpu.winograd = false,
            "--half-weights" => opts.gpu.half_weights = true,
            "--json" => json = true,
            "--bench" => {} // passed by cargo
            other => fail(&format!("unknown argument {other}")),
        }
    }
    match run(&opts) {
        Ok(r) if json => println!("{}", r.to_json()),
        Ok(r) => print!("{}", r.table()),
        Err(e) => fail(&e.to_string()),
    }
}

fn parse(s: &str) -> usize {
    s.parse()
        .unwrap_or_else(|_| fail(&format!("not a number: {s}")))
}

fn fail(msg: &str) -> ! {
    eprintln!("error: {msg}");
    std::process::exit(1)
}
