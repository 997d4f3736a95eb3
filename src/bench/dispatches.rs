//! What the dispatches of one frame are and cost: `posefm bench --profile` times each on its
//! own, `posefm bench --plan` lists them with a lower bound on an H100-class GPU and the
//! largest one a watchdog would see.

use crate::error::Result;
use crate::gpu::{self, mib, MemoryPlan};
use crate::Intrinsics;

use super::{engine, frame, instructions_per_fma, json_string, BenchOptions};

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
/// Multiply-adds per second of the cooperative-matrix kernels (f16 operands, f32 sums): an H100
/// SXM's dense FP16 tensor-core peak, 989.4 TFLOP/s in NVIDIA's H100 datasheet.
pub const PLAN_MATRIX_MACS_PER_S: f64 = 494.7e12;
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
    /// Instructions per FMA of the kernel's inner loop as RADV compiles it
    /// ([`instructions_per_fma`]; 1 where not measured).
    pub instructions_per_fma: f64,
    /// max(MACs x instructions per FMA / 30e12 (494.7e12 on matrices), chain / 1.7e9,
    /// bytes / 3e12) + 2 us, in ms.
    pub bound_ms: f64,
}

/// The bound's formula, as the table and `bench --help` state it.
pub const PLAN_FORMULA: &str =
    "max(MACs x instructions per FMA / 30e12 (494.7e12 on cooperative matrices), chain / 1.7e9, bytes / 3e12) + 2 us";

/// Every dispatch of one streamed 640x480 frame with the chosen kernels, as the engine records
/// them, and the frame's lower bound (`posefm bench --plan`). Runs nothing on the adapter.
pub struct PlanReport {
    pub adapter: String,
    pub kernels: &'static str,
    pub dispatches: Vec<PlannedDispatch>,
    /// The buffers built with the engine, measured before it allocated them.
    pub memory: MemoryPlan,
    /// Bytes of the 640x480 frame's preprocessing (its image uploads), allocated at the frame.
    pub preprocess_bytes: u64,
    /// The adapter's max_buffer_size, which each buffer of the plan is checked against.
    pub max_buffer_size: u64,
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
                    "{{\"label\":{},\"kernel\":{},\"workgroup_size\":{},\"workgroups\":[{},{},{}],\"macs\":{},\"chain\":{},\"bytes\":{},\"instructions_per_fma\":{},\"bound_ms\":{:.6}}}",
                    json_string(&d.label),
                    json_string(&w.kernel.describe()),
                    w.kernel.workgroup_size(),
                    w.groups[0],
                    w.groups[1],
                    w.groups[2],
                    c.macs,
                    c.chain,
                    c.bytes,
                    d.instructions_per_fma,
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
        let (label, bytes) = self.memory.largest().cloned().unwrap_or_default();
        let memory = format!(
            "{{\"buffers\":{},\"bytes\":{},\"largest\":{{\"label\":{},\"bytes\":{bytes}}},\"preprocess_bytes\":{},\"max_buffer_size\":{}}}",
            self.memory.buffers.len(),
            self.memory.total_bytes(),
            json_string(&label),
            self.preprocess_bytes,
            self.max_buffer_size
        );
        format!(
            "{{\"kernels\":\"{}\",\"adapter\":{},\"bound_ms\":{:.4},\"largest\":{largest},\"memory\":{memory},\"dispatches\":[{}]}}",
            self.kernels,
            json_string(&self.adapter),
            self.bound_ms(),
            dispatches.join(",")
        )
    }

    /// A table: every dispatch, then the totals.
    pub fn table(&self) -> String {
        // The two text columns as wide as their longest entry, so that the numbers line up.
        let widest = |len: fn(&PlannedDispatch) -> usize| {
            self.dispatches.iter().map(len).max().unwrap_or(0).max(8) + 2
        };
        let label_w = widest(|d| d.label.len());
        let kernel_w = widest(|d| d.work.kernel.describe().len());
        let mut out = format!(
            "{} kernels, planned on {}; bound per dispatch = {PLAN_FORMULA} (instructions per FMA: RADV's count for navi31, 1 where not measured)\n\n{:<label_w$}{:<kernel_w$}{:>5}{:>18}{:>14}{:>10}{:>12}{:>7}{:>10}\n",
            self.kernels, self.adapter, "dispatch", "kernel", "wg", "workgroups", "MACs", "chain", "bytes", "i/FMA", "bound us"
        );
        for d in &self.dispatches {
            let (w, c) = (&d.work, &d.work.cost);
            let [x, y, z] = w.groups;
            out += &format!(
                "{:<label_w$}{:<kernel_w$}{:>5}{:>18}{:>14}{:>10}{:>12}{:>7.2}{:>10.2}\n",
                d.label,
                w.kernel.describe(),
                w.kernel.workgroup_size(),
                format!("{x}x{y}x{z}"),
                c.macs,
                c.chain,
                c.bytes,
                d.instructions_per_fma,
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
        if let Some((label, bytes)) = self.memory.largest() {
            out += &format!(
                "GPU memory: {} in {} buffers built with the engine (largest '{label}', {}; max_buffer_size {}), and {} of preprocessing for 640x480 frames\n",
                mib(self.memory.total_bytes()),
                self.memory.buffers.len(),
                mib(*bytes),
                mib(self.max_buffer_size),
                mib(self.preprocess_bytes)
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
    let memory = engine.memory_plan().clone();
    let dispatches = engine
        .stream_dispatches(640, 480, None)?
        .into_iter()
        .map(|(label, work)| {
            let c = work.cost;
            // A loop that issues n instructions per FMA does at most 1/n of the peak's FMAs.
            let ipf = instructions_per_fma(&work.kernel.describe());
            let peak = match work.kernel.uses_matrices() {
                true => PLAN_MATRIX_MACS_PER_S,
                false => PLAN_MACS_PER_S,
            };
            let s = (c.macs as f64 * ipf / peak)
                .max(c.chain as f64 / PLAN_CHAIN_PER_S)
                .max(c.bytes as f64 / PLAN_BYTES_PER_S);
            PlannedDispatch {
                label,
                work,
                instructions_per_fma: ipf,
                bound_ms: 1e3 * (s + PLAN_DISPATCH_S),
            }
        })
        .collect();
    Ok(PlanReport {
        adapter,
        kernels,
        dispatches,
        preprocess_bytes: engine.ctx.gpu.allocated_bytes() - memory.total_bytes(),
        memory,
        max_buffer_size: engine.ctx.gpu.limits.max_buffer_size,
    })
}
