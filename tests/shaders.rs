//! Every WGSL kernel parses and validates with naga; needs no GPU.

use posefm::gpu::Kernel;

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
        let (name, src) = kernel.source();
        let module = naga::front::wgsl::parse_str(&src)
            .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(&src)));
        // Core WGSL (unpack2x16float included); subgroups only in the subgroup variants.
        let core = naga::valid::Capabilities::SHADER_FLOAT16_IN_FLOAT32;
        let caps = match kernel.uses_subgroups() {
            true => core | naga::valid::Capabilities::SUBGROUP,
            false => core,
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
