//! Every kernel the engine can build on an adapter, found by building it rather than listed by
//! hand: `posefm kernels` shows them, and tests/dawn compiles each one with Dawn (Tint).

use serde_json::{json, Value};

use crate::arch::ModelKind;
use crate::error::{Error, Result};
use crate::gpu::{
    kernel_json, Context, Kernel, KernelSet, Kernels, Options, Precision, ShaderChecks,
};
use crate::ops::conv::gemm;
use crate::{synth, Distortion, Engine, Intrinsics, SamplerConfig};

/// The frame size streamed: the 640x480 of the datasets, enlarged to none and cropped.
const FRAME: (u32, u32) = (640, 480);

/// The kernels built on one adapter, each once.
pub struct Catalog {
    /// The adapter, as [`crate::gpu::Gpu::describe`] names it.
    pub adapter: String,
    pub kernels: Vec<Kernel>,
    /// wgpu's runtime checks the kernels were compiled with (the default's: none).
    pub checks: ShaderChecks,
}

impl Catalog {
    /// The kernels built on the adapter of `options` (its kernel set is not used: every set is
    /// built; its shader checks are): those of both models (synthetic weights) streaming a 640x480
    /// frame, with and without a lens, with every kernel set the adapter runs, f32 and f16
    /// weights, Winograd on and off; then every family of [`Kernel::ALL`] the adapter runs and
    /// every GEMM tile with f32 and f16 weights. Building an engine's plans runs nothing on the
    /// GPU, but compiles every pipeline.
    pub fn build(options: &Options) -> Result<Self> {
        let ctx = Context::with_options(options)?;
        let adapter = ctx.gpu.describe();
        let checks = ctx.gpu.shader_checks;
        let mut kernels = build_all(ctx)?;
        // Grouped by file, each file's kernels in the order they were built.
        kernels.sort_by_key(|k| k.source().0);
        Ok(Catalog {
            adapter,
            kernels,
            checks,
        })
    }

    /// Adds the cooperative-matrix kernels a device of `size` x `size` f16 matrices and
    /// `lanes`-lane subgroups would build (`posefm kernels --matrix`), without building them:
    /// no adapter here has that shape.
    pub fn list_matrix_kernels(&mut self, size: u32, lanes: u32) {
        let kernel = Kernel::ConvMatrix {
            tile: gemm::matrix_tile(size),
            workgroup: lanes,
        };
        if !self.kernels.contains(&kernel) {
            self.kernels.push(kernel);
        }
    }

    /// `posefm kernels --json`: `{"adapter", "kernels": [...]}`, each kernel as
    /// [`kernel_json`] with its `workgroup_size`, `workgroup_bytes` and `runtime_checks` (the
    /// wgpu checks it is compiled with on native back ends: bounds_checks, force_loop_bounding,
    /// int_div_checks; tools/radv compiles it so).
    pub fn to_json(&self) -> Result<Value> {
        let checks = self.checks.runtime_checks();
        let runtime_checks = json!({
            "bounds_checks": checks.bounds_checks,
            "force_loop_bounding": checks.force_loop_bounding,
            "int_div_checks": checks.int_div_checks,
        });
        let kernels = self
            .kernels
            .iter()
            .map(|k| {
                let mut v = kernel_json(*k);
                v["workgroup_size"] = json!(k.workgroup_size());
                v["workgroup_bytes"] = json!(workgroup_bytes(*k)?);
                v["runtime_checks"] = runtime_checks.clone();
                Ok(v)
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(json!({ "adapter": self.adapter, "kernels": kernels }))
    }

    /// `posefm kernels`: one row per kernel (file, generated and override constants, entry
    /// point, invocations per workgroup, subgroups, workgroup memory), then the count.
    pub fn table(&self) -> Result<String> {
        let mut out = format!(
            "{:<22} {:<34} {:<10} {:>9} {:>9} {:>15}\n",
            "file", "constants", "entry", "workgroup", "subgroups", "workgroup bytes"
        );
        for k in &self.kernels {
            let name = k.describe();
            let (file, constants) = name.split_once(' ').unwrap_or((&name, ""));
            out += &format!(
                "{file:<22} {constants:<34} {:<10} {:>9} {:>9} {:>15}\n",
                k.entry(),
                k.workgroup_size(),
                if k.uses_subgroups() { "yes" } else { "no" },
                workgroup_bytes(*k)?
            );
        }
        out += &format!(
            "\n{} kernels on {}, compiled with {} of wgpu's runtime checks\n",
            self.kernels.len(),
            self.adapter,
            match self.checks {
                ShaderChecks::Trusted => "none",
                ShaderChecks::All => "all",
            }
        );
        Ok(out)
    }
}

/// Builds everything [`Catalog::build`] lists on `ctx`; the kernels built.
fn build_all(mut ctx: Context) -> Result<Vec<Kernel>> {
    let lens = Intrinsics::new(320.0, 320.0, 320.0, 240.0)?.with_distortion(
        Distortion::RadialTangential([-0.28, 0.07, 0.001, -0.001, 0.0]),
    )?;
    let models = [ModelKind::PoseFm, ModelKind::TartanVo];
    let weights = models.map(|model| synth::synth_weights(model, 7));
    for kernels in kernel_choices(&ctx) {
        for w in &weights {
            ctx.kernels = kernels;
            let mut engine = Engine::new(ctx, w, SamplerConfig::default())?;
            engine.stream_dispatches(FRAME.0, FRAME.1, None)?;
            engine.stream_dispatches(FRAME.0, FRAME.1, Some(&lens))?;
            // The pipelines stay with the context, so each kernel is compiled once.
            ctx = engine.ctx;
        }
    }
    // The subgroup kernels belong to the cpu set: built where it runs.
    let subgroups = KernelSet::Cpu.runs_on(ctx.profile());
    let tiles = gemm::TILES
        .into_iter()
        .flat_map(|tile| [false, true].map(|half| Kernel::ConvGemm { tile, half }));
    // The matrix kernels are built by the engines above, for the device's own matrix and
    // subgroup sizes, where it has them.
    for kernel in Kernel::ALL.into_iter().chain(tiles) {
        if (subgroups || !kernel.uses_subgroups()) && !kernel.uses_matrices() {
            ctx.pipelines.get(&ctx.gpu, kernel)?;
        }
    }
    Ok(ctx.built_kernels())
}

/// Every kernel set the adapter runs, with f32 and f16 weights, and for the cpu set (the only
/// one with Winograd convolutions) Winograd on and off.
fn kernel_choices(ctx: &Context) -> Vec<Kernels> {
    let mut choices = Vec::new();
    for set in KernelSet::ALL
        .into_iter()
        .filter(|s| s.runs_on(ctx.profile()))
    {
        let winograd: &[bool] = match set {
            KernelSet::Cpu => &[true, false],
            _ => &[false],
        };
        for &winograd in winograd {
            for half_weights in [false, true] {
                choices.push(Kernels {
                    set,
                    winograd,
                    half_weights,
                    precision: Precision::F32,
                });
            }
        }
        // A device opened for cooperative matrices runs every set's convolutions on them too.
        if ctx.profile().matrix_size.is_some() {
            choices.push(Kernels {
                set,
                winograd: false,
                half_weights: true,
                precision: Precision::F16Matrix,
            });
        }
    }
    choices
}

/// Bytes of workgroup memory `kernel`'s entry point uses ([`Kernel::requirements`]).
fn workgroup_bytes(kernel: Kernel) -> Result<u32> {
    Ok(kernel.requirements().map_err(Error::Gpu)?.workgroup_bytes)
}
