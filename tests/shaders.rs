//! Every WGSL kernel parses and validates with naga; needs no GPU.

use posefm::gpu::{for_naga, Kernel, ENABLE_SUBGROUPS};

#[test]
fn every_shader_validates() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".wgsl"))
        .collect();
    on_disk.sort();
    let mut loaded: Vec<String> = Kernel::ALL
        .iter()
        .flat_map(|k| k.files().iter().map(|(name, _)| name.to_string()))
        .collect();
    loaded.sort();
    loaded.dedup();
    assert_eq!(
        on_disk, loaded,
        "every .wgsl file under shaders/ is part of a kernel the library loads"
    );
    for kernel in Kernel::ALL {
        let name = kernel.describe();
        let module = kernel.parse().unwrap_or_else(|e| panic!("{e}"));
        // Core WGSL (unpack2x16float included); subgroups only in the subgroup variants.
        let core = naga::valid::Capabilities::SHADER_FLOAT16_IN_FLOAT32;
        let caps = match (kernel.uses_subgroups(), kernel.uses_matrices()) {
            (true, _) => core | naga::valid::Capabilities::SUBGROUP,
            (_, true) => {
                core | naga::valid::Capabilities::COOPERATIVE_MATRIX
                    | naga::valid::Capabilities::SHADER_FLOAT16
            }
            _ => core,
        };
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), caps)
            .subgroup_stages(naga::valid::ShaderStages::COMPUTE)
            .subgroup_operations(naga::valid::SubgroupOperationSet::all())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{name}: {e:?}"));
        assert!(
            module.entry_points.iter().any(|e| e.name == kernel.entry()),
            "{name} has entry point {}",
            kernel.entry()
        );
    }
}

/// The subgroup kernels are standard WGSL (Tint refuses subgroup builtins without the
/// directive), and naga still refuses the directive, which is why `gpu::for_naga` drops it.
/// When this fails because naga accepts it, delete `for_naga` and pass the source as it is.
#[test]
fn subgroup_kernels_enable_subgroups_and_naga_still_refuses_it() {
    for kernel in Kernel::ALL {
        let (name, src) = kernel.source();
        assert_eq!(
            src.starts_with(ENABLE_SUBGROUPS),
            kernel.uses_subgroups(),
            "{name}: `{ENABLE_SUBGROUPS}` exactly when the kernel uses subgroups"
        );
        if kernel.uses_subgroups() {
            assert!(!for_naga(&src).contains(ENABLE_SUBGROUPS), "{name}");
            let refused = naga::front::wgsl::parse_str(&src);
            assert!(
                refused.is_err(),
                "{name}: naga now accepts `{ENABLE_SUBGROUPS}`: remove gpu::for_naga"
            );
        }
    }
}
