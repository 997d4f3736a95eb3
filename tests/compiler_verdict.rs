//! The kernels as a real GPU compiler sees them. Every kernel of `posefm kernels --json` is
//! compiled for AMD RDNA3 (navi31) and RDNA2 (navi21) by Mesa RADV's null device (no GPU: RADV
//! compiles, nothing is submitted), from the SPIR-V that naga emits with the options wgpu's
//! Vulkan back end uses and the runtime checks posefm compiles with. RADV's own statistics
//! (VK_KHR_pipeline_executable_properties) and assembly give, per kernel, registers, spills,
//! workgroup memory, instructions and waves per SIMD, and for the conv GEMM tiles the mix of
//! one K step. Fails on any spill, and where a conv GEMM tile's K step is not straight-line FMA
//! work (ARCHITECTURE.md, "The kernels as a GPU compiler sees them").
//!
//! wgpu cannot open RADV's null device, so this talks to Vulkan through ash. It needs RADV
//! (mesa-vulkan-drivers, which .ci/install-lavapipe installs); elsewhere it says so and passes,
//! except under CI. `POSEFM_VERDICT_ASM=DIR` writes each kernel's assembly there;
//! `POSEFM_VERDICT_CATALOG=FILE` compiles that `posefm kernels --json` output instead.

use std::collections::{BTreeMap, HashMap};
use std::ffi::CStr;
use std::path::Path;
use std::process::Command;

use ash::vk;
use naga::back::spv;
use naga::valid::{Capabilities, ValidationFlags, Validator};
use serde_json::Value;

const RADV_ICD: &str = "/usr/share/vulkan/icd.d/radeon_icd.json";
const FAMILIES: [&str; 2] = ["navi31", "navi21"];
/// The most instructions a conv GEMM tile's K step may cost per FMA on navi31 (loads, im2col,
/// barriers, loop overhead and FMAs together), for every tile the gpu set selects.
const MAX_INSTRUCTIONS_PER_FMA: f64 = 3.0;
/// The fewest waves per SIMD a conv GEMM tile may get on navi31.
const MIN_WAVES: f64 = 8.0;

#[test]
fn radv_compiles_every_kernel_without_spills() {
    if !Path::new(RADV_ICD).exists() {
        assert!(
            std::env::var_os("CI").is_none(),
            "RADV is missing: bash .ci/install-lavapipe installs mesa-vulkan-drivers"
        );
        eprintln!("RADV is missing ({RADV_ICD}): nothing compiled");
        return;
    }
    let catalog = catalog();
    let kernels = catalog["kernels"].as_array().expect("kernels");
    let asm_dir = std::env::var_os("POSEFM_VERDICT_ASM").map(std::path::PathBuf::from);
    // The plan's prices (src/bench/efficiency.rs) are for this build's kernels with the
    // default checks (none).
    let own_build = std::env::var_os("POSEFM_VERDICT_CATALOG").is_none()
        && kernels
            .iter()
            .all(|k| k["runtime_checks"]["force_loop_bounding"] == false);
    let mut failures = Vec::new();
    for family in FAMILIES {
        let radv = Radv::open(family);
        println!(
            "\n{} ({} kernels)\n{}",
            radv.name,
            kernels.len(),
            Verdict::HEADER
        );
        for kernel in kernels {
            let name = kernel["name"].as_str().unwrap();
            let matrix = name.starts_with("conv_matrix.wgsl");
            if matrix && !radv.has_matrices {
                println!("{name:<50} (no cooperative matrices on this family)");
                continue;
            }
            let verdict = radv.compile(kernel);
            println!("{}", verdict.row(name));
            if verdict.spills > 0 {
                failures.push(format!(
                    "{family} {name}: {} registers spilled",
                    verdict.spills
                ));
            }
            if let Some(dir) = &asm_dir {
                std::fs::create_dir_all(dir).unwrap();
                let file = format!("{family} {name}.s").replace(['/', ' '], "_");
                std::fs::write(dir.join(file), &verdict.assembly).unwrap();
            }
            if matrix {
                let k = verdict
                    .k_step(true, is_matrix_op)
                    .unwrap_or_else(|e| panic!("{family} {name}: {e}"));
                let wmma = verdict.assembly.lines().filter(|l| is_matrix_op(l)).count();
                println!("    {wmma} v_wmma in the kernel; K step: {}", k.describe());
                if family == "navi31" && k.matrix_ops == 0 {
                    failures.push(format!("{family} {name}: no v_wmma in its K step"));
                }
            }
            let gemm = ["conv_gemm.wgsl", "conv_narrow.wgsl"];
            if let Some(file) = gemm.iter().find(|f| name.starts_with(*f)) {
                let k = verdict
                    .k_step(*file == "conv_gemm.wgsl", |i| fmas(i) > 0)
                    .unwrap_or_else(|e| panic!("{family} {name}: {e}"));
                println!("    K step: {}", k.describe());
                if family == "navi31" && own_build {
                    let priced = posefm::bench::NAVI31_K_STEP
                        .iter()
                        .find(|(n, _)| *n == name);
                    match priced {
                        Some((_, ipf)) if (ipf - k.per_fma()).abs() <= 0.05 => {}
                        _ => failures.push(format!(
                            "{family} {name}: src/bench/efficiency.rs prices {priced:?} instructions per FMA, RADV counts {:.2}: update it",
                            k.per_fma()
                        )),
                    }
                }
                if family == "navi31" {
                    if let Some(why) = k.over_bound(MAX_INSTRUCTIONS_PER_FMA) {
                        failures.push(format!("{family} {name}: K step {why}"));
                    }
                    if verdict.waves < MIN_WAVES {
                        failures.push(format!(
                            "{family} {name}: {} waves per SIMD (at least {MIN_WAVES})",
                            verdict.waves
                        ));
                    }
                }
            }
        }
        println!("(waves per SIMD: RADV's \"Subgroups per SIMD\", from the registers and the workgroup memory the kernel uses)");
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// `posefm kernels --json` on the test's own adapter (lavapipe in CI), with the
/// cooperative-matrix kernels as RDNA3 would build them (16x16x16 f16 matrices, wave64; no
/// adapter here has them) and RADV's variables kept out of its environment; or the file
/// POSEFM_VERDICT_CATALOG names (another build's or another device's catalog).
fn catalog() -> Value {
    if let Some(path) = std::env::var_os("POSEFM_VERDICT_CATALOG") {
        let text = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("POSEFM_VERDICT_CATALOG {path:?}: {e}"));
        return serde_json::from_str(&text).expect("POSEFM_VERDICT_CATALOG is JSON");
    }
    let out = Command::new(env!("CARGO_BIN_EXE_posefm"))
        .args(["-q", "kernels", "--json", "--matrix", "16x16x16@64"])
        .env_remove("RADV_FORCE_FAMILY")
        .output()
        .expect("posefm kernels --json");
    assert!(
        out.status.success(),
        "posefm kernels --json: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("posefm kernels --json is JSON")
}

/// A Vulkan device on RADV's null device for one GPU family.
struct Radv {
    name: String,
    /// Whether the device has VK_KHR_cooperative_matrix (navi31, not navi21).
    has_matrices: bool,
    _entry: ash::Entry,
    instance: ash::Instance,
    device: ash::Device,
    executables: ash::khr::pipeline_executable_properties::Device,
}

impl Radv {
    fn open(family: &str) -> Radv {
        // Read by the Vulkan loader and RADV when the instance is created; this binary has one
        // test, so nothing reads the environment meanwhile.
        std::env::set_var("VK_ICD_FILENAMES", RADV_ICD);
        std::env::set_var("RADV_FORCE_FAMILY", family);
        let entry = unsafe { ash::Entry::load() }.expect("the Vulkan loader (libvulkan1)");
        let app = vk::ApplicationInfo::default().api_version(vk::API_VERSION_1_3);
        let instance = unsafe {
            entry.create_instance(
                &vk::InstanceCreateInfo::default().application_info(&app),
                None,
            )
        }
        .expect("a Vulkan instance on RADV");
        let physical = unsafe { instance.enumerate_physical_devices() }
            .unwrap()
            .into_iter()
            .find(|&pd| {
                let props = unsafe { instance.get_physical_device_properties(pd) };
                let name = props.device_name_as_c_str().unwrap().to_string_lossy();
                name.contains("RADV")
            })
            .unwrap_or_else(|| panic!("RADV_FORCE_FAMILY={family} gave no RADV device"));
        let props = unsafe { instance.get_physical_device_properties(physical) };
        let name = props
            .device_name_as_c_str()
            .unwrap()
            .to_string_lossy()
            .into_owned();
        let family_index = unsafe { instance.get_physical_device_queue_family_properties(physical) }
            .iter()
            .position(|q| q.queue_flags.contains(vk::QueueFlags::COMPUTE))
            .expect("a compute queue") as u32;
        // What wgpu enables that changes code generation: robust buffer access (1 and 2) and
        // zero-initialised workgroup memory; and what reads the compiler's report.
        let mut executable_info =
            vk::PhysicalDevicePipelineExecutablePropertiesFeaturesKHR::default()
                .pipeline_executable_info(true);
        let mut robustness2 =
            vk::PhysicalDeviceRobustness2FeaturesEXT::default().robust_buffer_access2(true);
        let mut vulkan13 = vk::PhysicalDeviceVulkan13Features::default()
            .subgroup_size_control(true)
            .shader_zero_initialize_workgroup_memory(true);
        // What conv_matrix.wgsl needs: cooperative matrices, f16 arithmetic and f16 storage.
        let mut matrices =
            vk::PhysicalDeviceCooperativeMatrixFeaturesKHR::default().cooperative_matrix(true);
        let mut vulkan12 = vk::PhysicalDeviceVulkan12Features::default()
            .shader_float16(true)
            .vulkan_memory_model(true)
            .vulkan_memory_model_device_scope(true);
        let mut vulkan11 = vk::PhysicalDeviceVulkan11Features::default()
            .storage_buffer16_bit_access(true)
            .uniform_and_storage_buffer16_bit_access(true);
        let features = vk::PhysicalDeviceFeatures::default().robust_buffer_access(true);
        // RDNA2 has no matrix instructions, and RADV no cooperative matrices there.
        let has_matrices = unsafe { instance.enumerate_device_extension_properties(physical) }
            .unwrap()
            .iter()
            .any(|e| e.extension_name_as_c_str() == Ok(ash::khr::cooperative_matrix::NAME));
        let mut extensions = vec![
            ash::khr::pipeline_executable_properties::NAME.as_ptr(),
            ash::ext::robustness2::NAME.as_ptr(),
        ];
        if has_matrices {
            extensions.push(ash::khr::cooperative_matrix::NAME.as_ptr());
        }
        let queues = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(family_index)
            .queue_priorities(&[1.0])];
        let info = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queues)
            .enabled_extension_names(&extensions)
            .enabled_features(&features)
            .push_next(&mut executable_info)
            .push_next(&mut robustness2)
            .push_next(&mut vulkan13)
            .push_next(&mut vulkan12)
            .push_next(&mut vulkan11);
        let info = match has_matrices {
            true => info.push_next(&mut matrices),
            false => info,
        };
        let device = unsafe { instance.create_device(physical, &info, None) }
            .unwrap_or_else(|e| panic!("{name}: no device ({e})"));
        let executables = ash::khr::pipeline_executable_properties::Device::new(&instance, &device);
        Radv {
            name,
            has_matrices,
            _entry: entry,
            instance,
            device,
            executables,
        }
    }

    /// Compiles one kernel of the catalog and reads RADV's report of it.
    fn compile(&self, kernel: &Value) -> Verdict {
        let name = kernel["name"].as_str().unwrap();
        let spirv = spirv(kernel);
        let device = &self.device;
        unsafe {
            let module = device
                .create_shader_module(
                    &vk::ShaderModuleCreateInfo::default().code(&spirv.words),
                    None,
                )
                .unwrap();
            let layouts: Vec<vk::DescriptorSetLayout> = spirv
                .groups
                .iter()
                .map(|bindings| {
                    let bindings: Vec<_> = bindings
                        .iter()
                        .map(|&(binding, kind)| {
                            vk::DescriptorSetLayoutBinding::default()
                                .binding(binding)
                                .descriptor_type(kind)
                                .descriptor_count(1)
                                .stage_flags(vk::ShaderStageFlags::COMPUTE)
                        })
                        .collect();
                    device
                        .create_descriptor_set_layout(
                            &vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings),
                            None,
                        )
                        .unwrap()
                })
                .collect();
            let layout = device
                .create_pipeline_layout(
                    &vk::PipelineLayoutCreateInfo::default().set_layouts(&layouts),
                    None,
                )
                .unwrap();
            let entry = std::ffi::CString::new(kernel["entry"].as_str().unwrap()).unwrap();
            // As wgpu-hal creates a compute stage where subgroups are enabled.
            let stage = vk::PipelineShaderStageCreateInfo::default()
                .flags(vk::PipelineShaderStageCreateFlags::ALLOW_VARYING_SUBGROUP_SIZE)
                .stage(vk::ShaderStageFlags::COMPUTE)
                .module(module)
                .name(&entry);
            let create = vk::ComputePipelineCreateInfo::default()
                .flags(
                    vk::PipelineCreateFlags::CAPTURE_STATISTICS_KHR
                        | vk::PipelineCreateFlags::CAPTURE_INTERNAL_REPRESENTATIONS_KHR,
                )
                .stage(stage)
                .layout(layout);
            let pipeline = device
                .create_compute_pipelines(vk::PipelineCache::null(), &[create], None)
                .unwrap_or_else(|(_, e)| panic!("{}: {name} does not compile ({e})", self.name))[0];
            let verdict = self.report(pipeline);
            device.destroy_pipeline(pipeline, None);
            device.destroy_pipeline_layout(layout, None);
            for l in layouts {
                device.destroy_descriptor_set_layout(l, None);
            }
            device.destroy_shader_module(module, None);
            verdict
        }
    }

    /// RADV's statistics and assembly of a compiled pipeline's one executable.
    unsafe fn report(&self, pipeline: vk::Pipeline) -> Verdict {
        let info = vk::PipelineExecutableInfoKHR::default()
            .pipeline(pipeline)
            .executable_index(0);
        let executable = self
            .executables
            .get_pipeline_executable_properties(&vk::PipelineInfoKHR::default().pipeline(pipeline))
            .unwrap()[0];
        let mut stats = HashMap::new();
        for s in self
            .executables
            .get_pipeline_executable_statistics(&info)
            .unwrap()
        {
            let name = s.name_as_c_str().unwrap().to_string_lossy().into_owned();
            let value = match s.format {
                vk::PipelineExecutableStatisticFormatKHR::BOOL32 => s.value.b32 as f64,
                vk::PipelineExecutableStatisticFormatKHR::INT64 => s.value.i64 as f64,
                vk::PipelineExecutableStatisticFormatKHR::UINT64 => s.value.u64 as f64,
                _ => s.value.f64,
            };
            stats.insert(name, value);
        }
        // The representations come in two calls: sizes first, then the text into our buffers.
        let mut reprs = self
            .executables
            .get_pipeline_executable_internal_representations(&info)
            .unwrap();
        let mut buffers: Vec<Vec<u8>> = reprs.iter().map(|r| vec![0u8; r.data_size]).collect();
        for (r, b) in reprs.iter_mut().zip(&mut buffers) {
            r.p_data = b.as_mut_ptr().cast();
        }
        let mut count = reprs.len() as u32;
        let fp = self.executables.fp();
        (fp.get_pipeline_executable_internal_representations_khr)(
            self.device.handle(),
            &info,
            &mut count,
            reprs.as_mut_ptr(),
        )
        .result()
        .unwrap();
        let assembly = reprs
            .iter()
            .zip(&buffers)
            .find(|(r, _)| {
                r.name_as_c_str()
                    .unwrap()
                    .to_string_lossy()
                    .contains("Assembly")
            })
            .map(|(_, b)| {
                CStr::from_bytes_until_nul(b)
                    .unwrap()
                    .to_string_lossy()
                    .into_owned()
            })
            .expect("RADV's assembly of the pipeline");
        let stat = |key: &str| stats.get(key).copied().unwrap_or(f64::NAN);
        Verdict {
            vgprs: stat("VGPRs"),
            sgprs: stat("SGPRs"),
            spills: (stat("Spilled VGPRs") + stat("Spilled SGPRs")) as u64,
            lds: stat("LDS size"),
            instructions: stat("Instructions"),
            waves: stat("Subgroups per SIMD"),
            wave_size: executable.subgroup_size,
            assembly,
        }
    }
}

impl Drop for Radv {
    fn drop(&mut self) {
        unsafe {
            self.device.destroy_device(None);
            self.instance.destroy_instance(None);
        }
    }
}

/// A kernel's SPIR-V and the descriptor bindings of each of its groups.
struct Spirv {
    words: Vec<u32>,
    groups: Vec<Vec<(u32, vk::DescriptorType)>>,
}

/// naga's SPIR-V of one catalog kernel, with the options wgpu 30's Vulkan back end uses on a
/// Vulkan 1.3 device with robust buffer access 2 (wgpu-hal's `PhysicalDeviceCapabilities`
/// naga options) and the kernel's runtime checks as `create_shader_module_trusted` applies
/// them (wgpu-hal's `compile_stage`).
fn spirv(kernel: &Value) -> Spirv {
    let name = kernel["name"].as_str().unwrap();
    let wgsl = posefm::gpu::for_naga(kernel["wgsl"].as_str().unwrap());
    let module = naga::front::wgsl::parse_str(wgsl).unwrap_or_else(|e| panic!("{name}: {e}"));
    let info = Validator::new(ValidationFlags::all(), Capabilities::all())
        .validate(&module)
        .unwrap_or_else(|e| panic!("{name}: {e:?}"));
    let constants: naga::back::PipelineConstants = kernel["constants"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.as_f64().unwrap()))
        .collect();
    let entry = kernel["entry"].as_str().unwrap();
    let (module, info) = naga::back::pipeline_constants::process_overrides(
        &module,
        &info,
        Some((naga::ShaderStage::Compute, entry)),
        &constants,
    )
    .unwrap_or_else(|e| panic!("{name}: {e}"));
    let checks = &kernel["runtime_checks"];
    let check = |key: &str| {
        checks[key]
            .as_bool()
            .unwrap_or_else(|| panic!("{name}: runtime_checks.{key} missing"))
    };
    let restrict = |on: bool| match on {
        true => naga::proc::BoundsCheckPolicy::Restrict,
        false => naga::proc::BoundsCheckPolicy::Unchecked,
    };
    let options = spv::Options {
        lang_version: (1, 6),
        flags: spv::WriterFlags::LABEL_VARYINGS | spv::WriterFlags::FORCE_POINT_SIZE,
        // wgpu-hal maps each binding to its own group and number: what naga does unmapped.
        fake_missing_bindings: true,
        bounds_check_policies: naga::proc::BoundsCheckPolicies {
            index: restrict(check("bounds_checks")),
            // Robust buffer access 2 bounds storage and uniform buffers in hardware.
            buffer: naga::proc::BoundsCheckPolicy::Unchecked,
            image_load: naga::proc::BoundsCheckPolicy::Unchecked,
            binding_array: naga::proc::BoundsCheckPolicy::Unchecked,
        },
        zero_initialize_workgroup_memory: spv::ZeroInitializeWorkgroupMemoryMode::Native,
        force_loop_bounding: check("force_loop_bounding"),
        emit_int_div_checks: check("int_div_checks"),
        use_storage_input_output_16: false,
        ..spv::Options::default()
    };
    let pipeline = spv::PipelineOptions {
        shader_stage: naga::ShaderStage::Compute,
        entry_point: entry.to_string(),
    };
    let words = spv::write_vec(&module, &info, &options, Some(&pipeline))
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    let mut groups: BTreeMap<u32, Vec<(u32, vk::DescriptorType)>> = BTreeMap::new();
    for (_, var) in module.global_variables.iter() {
        let Some(binding) = &var.binding else {
            continue;
        };
        let kind = match var.space {
            naga::AddressSpace::Uniform => vk::DescriptorType::UNIFORM_BUFFER,
            naga::AddressSpace::Storage { .. } => vk::DescriptorType::STORAGE_BUFFER,
            other => panic!("{name}: a binding in {other:?}"),
        };
        groups
            .entry(binding.group)
            .or_default()
            .push((binding.binding, kind));
    }
    let last = groups.keys().last().map_or(0, |g| g + 1);
    Spirv {
        words,
        groups: (0..last)
            .map(|g| groups.remove(&g).unwrap_or_default())
            .collect(),
    }
}

/// What RADV says of one compiled kernel.
struct Verdict {
    vgprs: f64,
    sgprs: f64,
    spills: u64,
    lds: f64,
    instructions: f64,
    waves: f64,
    wave_size: u32,
    assembly: String,
}

impl Verdict {
    const HEADER: &'static str =
        "kernel                                              wave  VGPRs  SGPRs spills   LDS B  instr  waves/SIMD";

    fn row(&self, name: &str) -> String {
        format!(
            "{name:<50} {:>5} {:>6} {:>6} {:>6} {:>7} {:>6} {:>11}",
            self.wave_size,
            self.vgprs,
            self.sgprs,
            self.spills,
            self.lds,
            self.instructions,
            self.waves
        )
    }

    /// The K loop of a conv GEMM tile: the innermost loop whose body holds the FMAs and, where
    /// the tile is `staged`, stages the tiles in workgroup memory (a workgroup of one wave has
    /// no barriers), counted from the assembly. conv_narrow.wgsl's K loop is its channel loop,
    /// inside the loop over taps whose per-tap setup it leaves out (at least 32 channels a tap
    /// in the model's layers).
    fn k_step(&self, staged: bool, work: fn(&str) -> bool) -> Result<Mix, String> {
        let blocks = blocks(&self.assembly);
        // A loop is a branch back to an earlier block: (head, tail) as block indices.
        let loops: Vec<(usize, usize)> = blocks
            .iter()
            .enumerate()
            .flat_map(|(i, b)| {
                b.targets
                    .iter()
                    .filter_map(|t| blocks.iter().position(|c| &c.label == t))
                    .filter(move |&head| head <= i)
                    .map(move |head| (head, i))
            })
            .collect();
        let holds = |(head, tail): (usize, usize), what: fn(&str) -> bool| {
            blocks[head..=tail]
                .iter()
                .any(|b| b.instructions.iter().any(|i| what(i)))
        };
        let (head, tail) = loops
            .iter()
            .copied()
            .filter(|&l| (!staged || holds(l, is_lds_store)) && holds(l, work))
            .min_by_key(|(h, t)| t - h)
            .ok_or(match staged {
                true => "no loop both stores to workgroup memory and does the product",
                false => "no loop does the product",
            })?;
        let inner_loops = loops
            .iter()
            .filter(|&&(h, t)| (h, t) != (head, tail) && head <= h && t <= tail)
            .count();
        let mut mix = Mix {
            inner_loops,
            ..Mix::default()
        };
        for i in blocks[head..=tail].iter().flat_map(|b| &b.instructions) {
            mix.add(i);
        }
        Ok(mix)
    }
}

/// A basic block of RADV's assembly: its label, instructions and the labels it branches to.
struct Block {
    label: String,
    instructions: Vec<String>,
    targets: Vec<String>,
}

/// Splits ACO's disassembly into blocks: a line ending in ':' (`BB3:`) starts one; every other
/// non-empty line is an instruction, its hex encoding after ';' dropped.
fn blocks(assembly: &str) -> Vec<Block> {
    let mut blocks = vec![Block {
        label: String::new(),
        instructions: Vec::new(),
        targets: Vec::new(),
    }];
    for line in assembly.lines() {
        let line = line.split(';').next().unwrap().trim();
        // "(then repeated N times)" abbreviates s_nop runs: counted once.
        if line.is_empty() || line.starts_with("//") || line.starts_with('(') {
            continue;
        }
        if let Some(label) = line.strip_suffix(':') {
            blocks.push(Block {
                label: label.to_string(),
                instructions: Vec::new(),
                targets: Vec::new(),
            });
            continue;
        }
        let b = blocks.last_mut().unwrap();
        if line.starts_with("s_branch") || line.starts_with("s_cbranch") {
            if let Some(target) = line.split_whitespace().nth(1) {
                b.targets.push(target.trim_end_matches(',').to_string());
            }
        }
        b.instructions.push(line.to_string());
    }
    blocks
}

/// An instruction's operation, its encoding suffix (`_e32`, `_e64`, ...) dropped.
fn mnemonic(i: &str) -> &str {
    let m = i.split_whitespace().next().unwrap_or("");
    ["_e32", "_e64", "_dpp", "_sdwa"]
        .iter()
        .find_map(|suffix| m.strip_suffix(suffix))
        .unwrap_or(m)
}

fn is_lds_store(i: &str) -> bool {
    let m = mnemonic(i);
    m.starts_with("ds_store") || m.starts_with("ds_write")
}

/// A matrix multiply-accumulate of RDNA3's WMMA unit.
fn is_matrix_op(i: &str) -> bool {
    mnemonic(i.trim()).starts_with("v_wmma")
}

fn is_barrier(i: &str) -> bool {
    mnemonic(i).starts_with("s_barrier")
}

/// The f32 fused multiply-adds of one instruction: RDNA3's dual-issue (VOPD) pairs count two
/// where both halves are FMAs. `v_fma_mix_f32` takes f16 operands (f16 weights) to f32; by 1.0
/// it is ACO's f16 to f32 conversion, not an FMA.
fn fmas(i: &str) -> u32 {
    i.split("::")
        .map(|half| {
            let m = mnemonic(half.trim());
            let m = m.strip_prefix("v_dual_").map_or(m, |r| r);
            let m = m.strip_prefix("v_").unwrap_or("");
            let conversion = || half.split(',').nth(2).map(str::trim) == Some("1.0");
            match m {
                "fma_mix_f32" if conversion() => 0,
                "fma_f32" | "fmac_f32" | "mac_f32" | "fmamk_f32" | "fmaak_f32"
                | "fmac_legacy_f32" | "fma_legacy_f32" | "fma_mix_f32" => 1,
                "pk_fma_f32" => 2,
                _ => 0,
            }
        })
        .sum()
}

/// The instruction mix of a K step.
#[derive(Default)]
struct Mix {
    instructions: u32,
    fmas: u32,
    other_valu: u32,
    /// Workgroup-memory loads by width in bits.
    lds_loads: BTreeMap<u32, u32>,
    lds_stores: u32,
    /// WMMA instructions (cooperative-matrix multiply-adds).
    matrix_ops: u32,
    memory_loads: u32,
    scalar: u32,
    branches: u32,
    barriers: u32,
    waits: u32,
    /// Loops nested in the K loop: their bodies run more than once a step, so a K step with
    /// any costs more than its static count.
    inner_loops: usize,
}

impl Mix {
    fn add(&mut self, i: &str) {
        let m = mnemonic(i);
        self.instructions += 1;
        let f = fmas(i);
        if f > 0 {
            self.fmas += f;
        } else if is_matrix_op(i) {
            self.matrix_ops += 1;
        } else if m.starts_with("v_") {
            self.other_valu += 1;
        } else if m.starts_with("ds_read") || m.starts_with("ds_load") {
            let width = [
                "b128",
                "b96",
                "b64",
                "b32",
                "u16",
                "u8",
                "2addr_b64",
                "2addr",
            ]
            .iter()
            .find(|w| m.ends_with(*w))
            .map_or(32, |w| match *w {
                "b128" | "2addr_b64" => 128,
                "b96" => 96,
                "b64" | "2addr" => 64,
                "u16" => 16,
                "u8" => 8,
                _ => 32,
            });
            *self.lds_loads.entry(width).or_default() += 1;
        } else if m.starts_with("ds_") {
            self.lds_stores += 1;
        } else if m.starts_with("buffer_load")
            || m.starts_with("global_load")
            || m.starts_with("s_buffer_load")
            || m.starts_with("s_load")
        {
            self.memory_loads += 1;
        } else if m.starts_with("s_branch") || m.starts_with("s_cbranch") {
            self.branches += 1;
        } else if is_barrier(i) {
            self.barriers += 1;
        } else if m.starts_with("s_waitcnt") || m.starts_with("s_wait_") {
            self.waits += 1;
        } else if m.starts_with("s_") {
            self.scalar += 1;
        }
    }

    fn per_fma(&self) -> f64 {
        self.instructions as f64 / self.fmas.max(1) as f64
    }

    fn describe(&self) -> String {
        let lds: Vec<String> = self
            .lds_loads
            .iter()
            .map(|(w, n)| format!("{n}x{w}b"))
            .collect();
        format!(
            "{} instructions, {}{} FMAs{}, {} other VALU, LDS loads {}, {} LDS stores, {} memory loads, {} scalar, {} branches, {} barriers, {} waits{}",
            self.instructions,
            match self.matrix_ops {
                0 => String::new(),
                n => format!("{n} v_wmma, "),
            },
            self.fmas,
            match self.fmas {
                0 => String::new(),
                _ => format!(" ({:.2} per FMA)", self.per_fma()),
            },
            self.other_valu,
            if lds.is_empty() { "none".into() } else { lds.join(" ") },
            self.lds_stores,
            self.memory_loads,
            self.scalar,
            self.branches,
            self.barriers,
            self.waits,
            match self.inner_loops {
                0 => String::new(),
                n => format!(", {n} inner loops (their bodies run more than once a step)"),
            }
        )
    }

    /// Why this K step is over the bound, if it is.
    fn over_bound(&self, bound: f64) -> Option<String> {
        if self.inner_loops > 0 {
            return Some(format!(
                "has {} inner loops: its FMAs are not straight-line",
                self.inner_loops
            ));
        }
        (self.per_fma() > bound).then(|| {
            format!(
                "costs {:.2} instructions per FMA (at most {bound})",
                self.per_fma()
            )
        })
    }
}
