//! Every kernel the engine builds (`posefm kernels`) translated by naga's back ends as wgpu translates it on each platform: MSL
//! (Metal, macOS and iOS), HLSL (DX12, Windows) and SPIR-V (Vulkan), with the kernel's pipeline
//! constants applied. The SPIR-V must pass `spirv-val` for Vulkan 1.1 (Debian's spirv-tools;
//! CI installs it). The kernels are listed by building them on the test adapter; the
//! translation proves the shaders' text, not a Metal or DX12 driver.

use std::process::Command;

use naga::back::pipeline_constants::process_overrides;
use naga::valid::{Capabilities, ModuleInfo, ShaderStages, SubgroupOperationSet, ValidationFlags};
use naga::{Module, ShaderStage};
use posefm::gpu::Kernel;
use posefm::kernel_catalog::Catalog;

/// The kernel's module with its override constants replaced, validated as wgpu validates it.
fn specialised(kernel: Kernel) -> (Module, ModuleInfo) {
    let name = kernel.describe();
    let module = kernel.parse().unwrap_or_else(|e| panic!("{e}"));
    let info = naga::valid::Validator::new(ValidationFlags::all(), Capabilities::all())
        .subgroup_stages(ShaderStages::COMPUTE)
        .subgroup_operations(SubgroupOperationSet::all())
        .validate(&module)
        .unwrap_or_else(|e| panic!("{name}: {e:?}"));
    let constants = kernel
        .constants()
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
    let entry = Some((ShaderStage::Compute, kernel.entry()));
    let (module, info) = process_overrides(&module, &info, entry, &constants)
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    (module.into_owned(), info.into_owned())
}

fn msl(kernel: Kernel, module: &Module, info: &ModuleInfo) -> Result<String, String> {
    use naga::back::msl;
    let options = msl::Options {
        // simd_broadcast and friends: Metal 2.1 on; wgpu asks for the device's version.
        lang_version: (2, 4),
        ..Default::default()
    };
    let pipeline = msl::PipelineOptions {
        entry_point: Some((ShaderStage::Compute, kernel.entry().to_string())),
        ..Default::default()
    };
    msl::write_string(module, info, &options, &pipeline)
        .map(|(text, _)| text)
        .map_err(|e| e.to_string())
}

fn hlsl(kernel: Kernel, module: &Module, info: &ModuleInfo) -> Result<String, String> {
    use naga::back::hlsl;
    let options = hlsl::Options {
        // Wave intrinsics (the subgroup builtins) need shader model 6.0.
        shader_model: hlsl::ShaderModel::V6_0,
        ..Default::default()
    };
    let pipeline = hlsl::PipelineOptions {
        entry_point: Some((ShaderStage::Compute, kernel.entry().to_string())),
    };
    let mut text = String::new();
    hlsl::Writer::new(&mut text, &options, &pipeline)
        .write(module, info, None)
        .map_err(|e| e.to_string())?;
    Ok(text)
}

fn spirv(kernel: Kernel, module: &Module, info: &ModuleInfo) -> Result<Vec<u32>, String> {
    use naga::back::spv;
    let options = spv::Options {
        // SPIR-V 1.3, Vulkan 1.1's: the first with the subgroup (GroupNonUniform) operations.
        lang_version: (1, 3),
        ..Default::default()
    };
    let pipeline = spv::PipelineOptions {
        shader_stage: ShaderStage::Compute,
        entry_point: kernel.entry().to_string(),
    };
    spv::write_vec(module, info, &options, Some(&pipeline)).map_err(|e| e.to_string())
}

/// `spirv-val --target-env vulkan1.1` on the words: None when it passes, else what it said.
fn spirv_val(words: &[u32], dir: &std::path::Path, name: &str) -> Option<String> {
    let path = dir.join(format!("{}.spv", name.replace([' ', '/', '='], "_")));
    std::fs::write(&path, bytemuck::cast_slice(words)).unwrap();
    let out = Command::new("spirv-val")
        .args(["--target-env", "vulkan1.1"])
        .arg(&path)
        .output()
        .expect("spirv-val runs");
    (!out.status.success()).then(|| {
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr)
    })
}

#[test]
fn every_kernel_translates_to_msl_hlsl_and_valid_spirv() {
    let have_spirv_val = Command::new("spirv-val").arg("--version").output().is_ok();
    if !have_spirv_val {
        assert!(
            std::env::var_os("CI").is_none(),
            "spirv-val is missing: apt-get install spirv-tools"
        );
        eprintln!(
            "spirv-val is missing (apt-get install spirv-tools): SPIR-V translated, not validated"
        );
    }
    let dir = tempfile_dir();
    let kernels = Catalog::build(&posefm::gpu::Options::default())
        .unwrap_or_else(|e| panic!("the catalog is built on an adapter (CI: lavapipe): {e}"))
        .kernels;
    let mut failures = Vec::new();
    for &kernel in &kernels {
        let name = kernel.describe();
        let (module, info) = specialised(kernel);
        if let Err(e) = msl(kernel, &module, &info) {
            failures.push(format!("{name}: MSL: {e}"));
        }
        if let Err(e) = hlsl(kernel, &module, &info) {
            failures.push(format!("{name}: HLSL: {e}"));
        }
        match spirv(kernel, &module, &info) {
            Err(e) => failures.push(format!("{name}: SPIR-V: {e}")),
            Ok(words) if have_spirv_val => {
                if let Some(e) = spirv_val(&words, &dir, &name) {
                    failures.push(format!("{name}: spirv-val: {e}"));
                }
            }
            Ok(_) => {}
        }
    }
    eprintln!(
        "{} kernels translated to MSL 2.4, HLSL SM 6.0 and SPIR-V 1.3{}",
        kernels.len(),
        if have_spirv_val {
            " (spirv-val: Vulkan 1.1)"
        } else {
            ""
        }
    );
    std::fs::remove_dir_all(&dir).ok();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The cooperative-matrix kernels (8x8 and 16x16; no catalog here has them) through naga's
/// back ends: SPIR-V must translate (Debian 12's spirv-val predates SPV_KHR_cooperative_matrix;
/// RADV compiles it in tests/compiler_verdict.rs and Mesa 26's lavapipe runs it in CI); what MSL
/// and HLSL do is printed (naga 30: MSL translates, HLSL refuses; ARCHITECTURE.md,
/// "Convolutions on cooperative matrices").
#[test]
fn matrix_kernels_translate_to_spirv() {
    for (size, workgroup) in [(8, 8), (16, 32)] {
        let kernel = posefm::gpu::Kernel::ConvMatrix {
            tile: posefm::ops::conv::gemm::matrix_tile(size),
            workgroup,
        };
        let name = kernel.describe();
        let (module, info) = specialised(kernel);
        let verdict = |r: Result<String, String>| match r {
            Ok(_) => "translates".to_string(),
            Err(e) => format!("refused ({})", e.lines().next().unwrap_or("")),
        };
        println!("{name}: MSL {}", verdict(msl(kernel, &module, &info)));
        println!("{name}: HLSL {}", verdict(hlsl(kernel, &module, &info)));
        if let Err(e) = spirv(kernel, &module, &info) {
            panic!("{name}: SPIR-V: {e}");
        }
    }
}

fn tempfile_dir() -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("posefm-spirv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
