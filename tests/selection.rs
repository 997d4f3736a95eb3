//! Which algorithm every layer of both models runs, per kernel set: the selection stated as a
//! table and checked against each op's `select`, without a GPU. The layer shapes come from the
//! same functions the models are built from (model::pwc, model::fmnet) at 448x640.

use posefm::gpu::{DeviceClass, DeviceProfile, KernelSet, Kernels, Precision};
use posefm::model::{fmnet, pwc};
use posefm::ops::conv::{self, ConvAlgorithm};
use posefm::ops::{deconv, mlp};

/// lavapipe as seen on the development machine (Mesa 25, 256-bit vectors).
fn lavapipe() -> DeviceProfile {
    DeviceProfile {
        class: DeviceClass::Cpu,
        subgroup_sizes: Some((8, 8)),
        timestamps: true,
        max_storage_binding: 128 << 20,
        storage_offset_alignment: 16,
        max_workgroups_per_dimension: 65535,
        max_workgroup_storage: 32768,
        max_workgroup_invocations: 1024,
        matrix_size: None,
    }
}

/// A discrete GPU of 32-lane subgroups.
fn gpu() -> DeviceProfile {
    DeviceProfile {
        class: DeviceClass::Gpu,
        subgroup_sizes: Some((32, 32)),
        max_storage_binding: 2 << 30,
        storage_offset_alignment: 256,
        ..lavapipe()
    }
}

/// The four choices of the columns below: the cpu set, the cpu set without Winograd
/// (`--no-winograd`), the gpu set, the portable set.
const COLUMNS: [(KernelSet, bool); 4] = [
    (KernelSet::Cpu, true),
    (KernelSet::Cpu, false),
    (KernelSet::Gpu, true),
    (KernelSet::Portable, true),
];

/// W winograd, S vec4-subgroup with shared rows, s vec4-subgroup, V vec4, D direct; GM/S the
/// GEMM of the tile M output channels wide, its reduction split in S.
fn algorithm(code: &str) -> ConvAlgorithm {
    if let Some(gemm) = code.strip_prefix('G') {
        let (bm, splits) = gemm.split_once('/').unwrap();
        let bm: u32 = bm.parse().unwrap();
        let tile = conv::gemm::TILES.into_iter().find(|t| t.bm == bm).unwrap();
        let splits = splits.parse().unwrap();
        return ConvAlgorithm::Gemm { tile, splits };
    }
    match code {
        "W" => ConvAlgorithm::Winograd,
        "S" => ConvAlgorithm::Vec4Subgroup { shared_rows: true },
        "s" => ConvAlgorithm::Vec4Subgroup { shared_rows: false },
        "V" => ConvAlgorithm::Vec4,
        "D" => ConvAlgorithm::Direct,
        _ => panic!("unknown code {code}"),
    }
}

/// Every conv of PWC-DC and of poseNet's encoder (flowPoseNet's is the same): the algorithm in
/// each column of [`COLUMNS`], then the layer's input size. In the cpu and portable sets,
/// stride-2 and 1x1 convs are direct; 3x3 stride-1 convs of 64 or more input channels are
/// Winograd in the cpu set; the others take the vec4 kernels where widths are multiples of 4
/// and heights even, sharing input rows where heights are multiples of 2 x dilation. In the gpu
/// set every conv is a GEMM: the unstaged 4-channel tile for layers of at most 4 channels, else
/// the widest staged tile (64, 32, 16 channels) that pads the output channels by at most an
/// eighth, the reduction split until the layer gives 264 workgroups, keeping at least 128 of K
/// per split (whole channels for the 4-channel tile).
const CONVS: [(&str, &str); 109] = [
    ("flowNet.conv1a.0", "D D G16/1 D"),            // 448x640
    ("flowNet.conv1aa.0", "S S G16/1 V"),           // 224x320
    ("flowNet.conv1b.0", "S S G16/1 V"),            // 224x320
    ("flowNet.conv2a.0", "D D G32/1 D"),            // 224x320
    ("flowNet.conv2aa.0", "S S G32/2 V"),           // 112x160
    ("flowNet.conv2b.0", "S S G32/2 V"),            // 112x160
    ("flowNet.conv3a.0", "D D G64/2 D"),            // 112x160
    ("flowNet.conv3aa.0", "W S G64/4 V"),           // 56x80
    ("flowNet.conv3b.0", "W S G64/4 V"),            // 56x80
    ("flowNet.conv4a.0", "D D G32/4 D"),            // 56x80
    ("flowNet.conv4aa.0", "W S G32/6 V"),           // 28x40
    ("flowNet.conv4b.0", "W S G32/6 V"),            // 28x40
    ("flowNet.conv5a.0", "D D G64/6 D"),            // 28x40
    ("flowNet.conv5aa.0", "W S G64/9 V"),           // 14x20
    ("flowNet.conv5b.0", "W S G64/9 V"),            // 14x20
    ("flowNet.conv6aa.0", "D D G16/9 D"),           // 14x20
    ("flowNet.conv6a.0", "W D G16/13 D"),           // 7x10
    ("flowNet.conv6b.0", "W D G16/13 D"),           // 7x10
    ("flowNet.conv6_0.0", "W D G64/5 D"),           // 7x10
    ("flowNet.conv6_1.0", "W D G64/14 D"),          // 7x10
    ("flowNet.conv6_2.0", "W D G32/22 D"),          // 7x10
    ("flowNet.conv6_3.0", "W D G64/28 D"),          // 7x10
    ("flowNet.conv6_4.0", "W D G32/32 D"),          // 7x10
    ("flowNet.predict_flow6", "W D G4/36 D"),       // 7x10
    ("flowNet.conv5_0.0", "W S G64/14 V"),          // 14x20
    ("flowNet.conv5_1.0", "W S G64/22 V"),          // 14x20
    ("flowNet.conv5_2.0", "W S G32/30 V"),          // 14x20
    ("flowNet.conv5_3.0", "W S G64/36 V"),          // 14x20
    ("flowNet.conv5_4.0", "W S G32/40 V"),          // 14x20
    ("flowNet.predict_flow5", "W S G4/45 V"),       // 14x20
    ("flowNet.conv4_0.0", "W S G64/8 V"),           // 28x40
    ("flowNet.conv4_1.0", "W S G64/8 V"),           // 28x40
    ("flowNet.conv4_2.0", "W S G32/10 V"),          // 28x40
    ("flowNet.conv4_3.0", "W S G64/15 V"),          // 28x40
    ("flowNet.conv4_4.0", "W S G32/28 V"),          // 28x40
    ("flowNet.predict_flow4", "W S G4/42 V"),       // 28x40
    ("flowNet.conv3_0.0", "W S G64/2 V"),           // 56x80
    ("flowNet.conv3_1.0", "W S G64/2 V"),           // 56x80
    ("flowNet.conv3_2.0", "W S G32/3 V"),           // 56x80
    ("flowNet.conv3_3.0", "W S G64/4 V"),           // 56x80
    ("flowNet.conv3_4.0", "W S G32/8 V"),           // 56x80
    ("flowNet.predict_flow3", "W S G4/30 V"),       // 56x80
    ("flowNet.conv2_0.0", "W S G64/1 V"),           // 112x160
    ("flowNet.conv2_1.0", "W S G64/1 V"),           // 112x160
    ("flowNet.conv2_2.0", "W S G32/1 V"),           // 112x160
    ("flowNet.conv2_3.0", "W S G64/1 V"),           // 112x160
    ("flowNet.conv2_4.0", "W S G32/2 V"),           // 112x160
    ("flowNet.predict_flow2", "W S G4/8 V"),        // 112x160
    ("flowNet.dc_conv1.0", "W S G64/1 V"),          // 112x160
    ("flowNet.dc_conv2.0", "W S G64/1 V"),          // 112x160
    ("flowNet.dc_conv3.0", "W S G64/1 V"),          // 112x160
    ("flowNet.dc_conv4.0", "W S G32/1 V"),          // 112x160
    ("flowNet.dc_conv5.0", "W s G64/1 V"),          // 112x160
    ("flowNet.dc_conv6.0", "W S G32/2 V"),          // 112x160
    ("flowNet.dc_conv7", "S S G4/2 V"),             // 112x160
    ("poseNet.firstconv.0.0", "D D G32/1 D"),       // 112x160
    ("poseNet.firstconv.1.0", "S S G32/2 V"),       // 56x80
    ("poseNet.firstconv.2.0", "S S G32/2 V"),       // 56x80
    ("poseNet.layer1.0.conv1.0", "D D G64/2 D"),    // 56x80
    ("poseNet.layer1.0.downsample", "D D G64/1 D"), // 56x80
    ("poseNet.layer1.0.conv2", "W S G64/4 V"),      // 28x40
    ("poseNet.layer1.1.conv1.0", "W S G64/4 V"),    // 28x40
    ("poseNet.layer1.1.conv2", "W S G64/4 V"),      // 28x40
    ("poseNet.layer1.2.conv1.0", "W S G64/4 V"),    // 28x40
    ("poseNet.layer1.2.conv2", "W S G64/4 V"),      // 28x40
    ("poseNet.layer2.0.conv1.0", "D D G64/4 D"),    // 28x40
    ("poseNet.layer2.0.downsample", "D D G64/1 D"), // 28x40
    ("poseNet.layer2.0.conv2", "W S G64/9 V"),      // 14x20
    ("poseNet.layer2.1.conv1.0", "W S G64/9 V"),    // 14x20
    ("poseNet.layer2.1.conv2", "W S G64/9 V"),      // 14x20
    ("poseNet.layer2.2.conv1.0", "W S G64/9 V"),    // 14x20
    ("poseNet.layer2.2.conv2", "W S G64/9 V"),      // 14x20
    ("poseNet.layer2.3.conv1.0", "W S G64/9 V"),    // 14x20
    ("poseNet.layer2.3.conv2", "W S G64/9 V"),      // 14x20
    ("poseNet.layer3.0.conv1.0", "D D G64/9 D"),    // 14x20
    ("poseNet.layer3.0.downsample", "D D G64/1 D"), // 14x20
    ("poseNet.layer3.0.conv2", "W D G64/9 D"),      // 7x10
    ("poseNet.layer3.1.conv1.0", "W D G64/9 D"),    // 7x10
    ("poseNet.layer3.1.conv2", "W D G64/9 D"),      // 7x10
    ("poseNet.layer3.2.conv1.0", "W D G64/9 D"),    // 7x10
    ("poseNet.layer3.2.conv2", "W D G64/9 D"),      // 7x10
    ("poseNet.layer3.3.conv1.0", "W D G64/9 D"),    // 7x10
    ("poseNet.layer3.3.conv2", "W D G64/9 D"),      // 7x10
    ("poseNet.layer3.4.conv1.0", "W D G64/9 D"),    // 7x10
    ("poseNet.layer3.4.conv2", "W D G64/9 D"),      // 7x10
    ("poseNet.layer3.5.conv1.0", "W D G64/9 D"),    // 7x10
    ("poseNet.layer3.5.conv2", "W D G64/9 D"),      // 7x10
    ("poseNet.layer4.0.conv1.0", "D D G64/9 D"),    // 7x10
    ("poseNet.layer4.0.downsample", "D D G64/1 D"), // 7x10
    ("poseNet.layer4.0.conv2", "W D G64/18 D"),     // 4x5
    ("poseNet.layer4.1.conv1.0", "W D G64/18 D"),   // 4x5
    ("poseNet.layer4.1.conv2", "W D G64/18 D"),     // 4x5
    ("poseNet.layer4.2.conv1.0", "W D G64/18 D"),   // 4x5
    ("poseNet.layer4.2.conv2", "W D G64/18 D"),     // 4x5
    ("poseNet.layer4.3.conv1.0", "W D G64/18 D"),   // 4x5
    ("poseNet.layer4.3.conv2", "W D G64/18 D"),     // 4x5
    ("poseNet.layer4.4.conv1.0", "W D G64/18 D"),   // 4x5
    ("poseNet.layer4.4.conv2", "W D G64/18 D"),     // 4x5
    ("poseNet.layer4.5.conv1.0", "W D G64/18 D"),   // 4x5
    ("poseNet.layer4.5.conv2", "W D G64/18 D"),     // 4x5
    ("poseNet.layer4.6.conv1.0", "W D G64/18 D"),   // 4x5
    ("poseNet.layer4.6.conv2", "W D G64/18 D"),     // 4x5
    ("poseNet.layer5.0.conv1.0", "D D G64/18 D"),   // 4x5
    ("poseNet.layer5.0.downsample", "D D G64/2 D"), // 4x5
    ("poseNet.layer5.0.conv2", "W D G64/18 D"),     // 2x3
    ("poseNet.layer5.1.conv1.0", "W D G64/18 D"),   // 2x3
    ("poseNet.layer5.1.conv2", "W D G64/18 D"),     // 2x3
    ("poseNet.layer5.2.conv1.0", "W D G64/18 D"),   // 2x3
    ("poseNet.layer5.2.conv2", "W D G64/18 D"),     // 2x3
];

#[test]
fn every_conv_runs_the_algorithm_of_the_table() {
    let size = (448, 640);
    let mut layers = pwc::conv_layers(size);
    layers.extend(fmnet::conv_layers("poseNet", (4, 112, 160)));
    let tartanvo = fmnet::conv_layers("flowPoseNet", (4, 112, 160));
    let names: Vec<&str> = layers.iter().map(|(n, _)| n.as_str()).collect();
    let table: Vec<&str> = CONVS.iter().map(|(n, _)| *n).collect();
    assert_eq!(names, table, "the table lists every conv, in model order");
    let profile = lavapipe();
    for (name, spec) in layers.iter().chain(&tartanvo) {
        let row = name.replace("flowPoseNet.", "poseNet.");
        let (_, codes) = CONVS.iter().find(|(n, _)| *n == row).unwrap();
        for ((set, winograd), code) in COLUMNS.iter().zip(codes.split(' ')) {
            let kernels = Kernels {
                set: *set,
                winograd: *winograd,
                half_weights: false,
                precision: Precision::F32,
            };
            let chosen = conv::select(spec, &profile, &kernels);
            assert_eq!(chosen, algorithm(code), "{name} {spec:?} with {kernels:?}");
            assert!(chosen.supports(spec, &profile), "{name}");
        }
    }
    // A GPU's auto set is the gpu one, with the same choices as its column.
    let gpu = gpu();
    assert_eq!(KernelSet::auto(&gpu), KernelSet::Gpu);
    for ((name, spec), (_, codes)) in layers.iter().zip(&CONVS) {
        let kernels = Kernels {
            set: KernelSet::auto(&gpu),
            winograd: true,
            half_weights: false,
            precision: Precision::F32,
        };
        let gemm = codes.split(' ').nth(2).unwrap();
        assert_eq!(
            conv::select(spec, &gpu, &kernels),
            algorithm(gemm),
            "{name}"
        );
    }
}

#[test]
fn deconv_and_linear_layers_follow_the_set() {
    let deconvs: Vec<_> = (3..=6)
        .flat_map(|level| pwc::upsampling_layers(level, (448, 640)))
        .collect();
    assert_eq!(deconvs.len(), 8);
    let mut linears = fmnet::linear_layers("poseNet", true);
    linears.extend(fmnet::linear_layers("flowPoseNet", false));
    assert_eq!(linears.len(), 5);
    let profile = lavapipe();
    for (set, deconv_algorithm, linear_algorithm) in [
        (
            KernelSet::Cpu,
            deconv::DeconvAlgorithm::Subgroup,
            mlp::LinearAlgorithm::Subgroup,
        ),
        (
            KernelSet::Gpu,
            deconv::DeconvAlgorithm::Direct,
            mlp::LinearAlgorithm::Gpu,
        ),
        (
            KernelSet::Portable,
            deconv::DeconvAlgorithm::Direct,
            mlp::LinearAlgorithm::RowMajor,
        ),
    ] {
        let kernels = Kernels {
            set,
            winograd: true,
            half_weights: false,
            precision: Precision::F32,
        };
        for (name, spec) in &deconvs {
            let chosen = deconv::select(spec, &profile, &kernels);
            assert_eq!(chosen, deconv_algorithm, "{name} in the {set:?} set");
        }
        for (name, spec) in &linears {
            let chosen = mlp::select(spec, &profile, &kernels);
            assert_eq!(chosen, linear_algorithm, "{name} in the {set:?} set");
        }
    }
}

#[test]
fn gemm_tiles_follow_the_devices_workgroup_limits() {
    let mut layers = pwc::conv_layers((448, 640));
    layers.extend(fmnet::conv_layers("poseNet", (4, 112, 160)));
    let gpu_set = Kernels {
        set: KernelSet::Gpu,
        winograd: true,
        half_weights: false,
        precision: Precision::F32,
    };
    // WebGPU's defaults: every tile fits, so the choices are those of the table.
    let webgpu = DeviceProfile {
        max_workgroup_storage: 16384,
        max_workgroup_invocations: 256,
        ..gpu()
    };
    for ((name, spec), (_, codes)) in layers.iter().zip(&CONVS) {
        let code = codes.split(' ').nth(2).unwrap();
        assert_eq!(
            conv::select(spec, &webgpu, &gpu_set),
            algorithm(code),
            "{name}"
        );
    }
    // 8 KiB of workgroup memory: of the staged tiles only the 64x64 (8,192 bytes) fits, and
    // every layer of more than 4 channels takes it; with 4 KiB none fits and they run the
    // direct kernel. The unstaged tile needs none: the layers of at most 4 keep it.
    let small = DeviceProfile {
        max_workgroup_storage: 8192,
        ..webgpu.clone()
    };
    let none = DeviceProfile {
        max_workgroup_storage: 4096,
        ..webgpu
    };
    for (name, spec) in &layers {
        let few_channels = spec.out_c <= conv::gemm::NARROW.bm;
        let (small_tile, none_tile) = match few_channels {
            true => (conv::gemm::NARROW, Some(conv::gemm::NARROW)),
            false => (conv::gemm::WIDE, None),
        };
        match conv::select(spec, &small, &gpu_set) {
            ConvAlgorithm::Gemm { tile, .. } => assert_eq!(tile, small_tile, "{name}"),
            other => panic!("{name}: {other:?}"),
        }
        match (conv::select(spec, &none, &gpu_set), none_tile) {
            (ConvAlgorithm::Gemm { tile, .. }, Some(want)) => assert_eq!(tile, want, "{name}"),
            (ConvAlgorithm::Direct, None) => {}
            (other, _) => panic!("{name}: {other:?}"),
        }
    }
}

#[test]
fn auto_takes_the_cpu_set_only_where_it_runs() {
    assert_eq!(KernelSet::auto(&lavapipe()), KernelSet::Cpu);
    assert_eq!(KernelSet::auto(&gpu()), KernelSet::Gpu);
    // SwiftShader: 4-lane subgroups, where the portable set ran 4.6x faster than the gpu set.
    let narrow = DeviceProfile {
        subgroup_sizes: Some((4, 4)),
        ..lavapipe()
    };
    assert_eq!(KernelSet::auto(&narrow), KernelSet::Portable);
    let none = DeviceProfile {
        subgroup_sizes: None,
        ..lavapipe()
    };
    assert_eq!(KernelSet::auto(&none), KernelSet::Portable);
    assert!(!KernelSet::Cpu.runs_on(&narrow));
    let options = posefm::gpu::Options {
        kernels: Some(KernelSet::Cpu),
        ..Default::default()
    };
    let err = options
        .kernels_for(&narrow, "'narrow'")
        .unwrap_err()
        .to_string();
    assert_eq!(
        err,
        "the cpu kernel set needs subgroups of at least 8 lanes; 'narrow' has 4-4 lanes"
    );
}

#[test]
fn options_come_from_the_posefm_variables() {
    use posefm::gpu::Options;
    let vars = |pairs: &'static [(&'static str, &'static str)]| {
        move |name: &str| {
            pairs
                .iter()
                .find(|(k, _)| *k == name)
                .map(|(_, v)| v.to_string())
        }
    };
    assert_eq!(Options::from_vars(vars(&[])).unwrap(), Options::default());
    let o = Options::from_vars(vars(&[
        ("POSEFM_ADAPTER", "llvmpipe"),
        ("POSEFM_KERNELS", "portable"),
        ("POSEFM_WINOGRAD", "0"),
        ("POSEFM_LIMITS", "webgpu"),
    ]))
    .unwrap();
    assert_eq!(o.adapter.as_deref(), Some("llvmpipe"));
    assert_eq!(o.kernels, Some(KernelSet::Portable));
    assert!(!o.winograd);
    assert_eq!(o.limits, posefm::gpu::DeviceLimits::WebGpuDefault);
    let err = Options::from_vars(vars(&[("POSEFM_LIMITS", "browser")])).unwrap_err();
    assert_eq!(
        err.to_string(),
        "POSEFM_LIMITS: unknown limits 'browser' (adapter, webgpu)"
    );
    let auto = Options::from_vars(vars(&[("POSEFM_KERNELS", "auto")])).unwrap();
    assert_eq!(auto.kernels, None);
    let err = Options::from_vars(vars(&[("POSEFM_KERNELS", "gpu2")])).unwrap_err();
    assert_eq!(
        err.to_string(),
        "POSEFM_KERNELS: unknown kernel set 'gpu2' (auto, cpu, gpu, portable)"
    );
}

/// With `Precision::F16Matrix` on a device with cooperative matrices every conv of the model
/// runs on them, split as the GEMM tiles split, in every set; without matrices, or at f32, the
/// choices are those of the table.
#[test]
fn f16_matrix_precision_takes_the_matrix_tile_where_the_device_has_one() {
    let mut layers = pwc::conv_layers((448, 640));
    layers.extend(fmnet::conv_layers("poseNet", (4, 112, 160)));
    for size in [8, 16] {
        let profile = DeviceProfile {
            matrix_size: Some(size),
            ..gpu()
        };
        for set in KernelSet::ALL {
            let kernels = Kernels {
                set,
                winograd: true,
                half_weights: false,
                precision: Precision::F16Matrix,
            };
            for (name, spec) in &layers {
                match conv::select(spec, &profile, &kernels) {
                    ConvAlgorithm::MatrixGemm { tile, .. } => {
                        assert_eq!(tile, conv::gemm::matrix_tile(size), "{name}")
                    }
                    other => panic!("{name} in the {set:?} set: {other:?}"),
                }
            }
        }
    }
    let f32_kernels = Kernels {
        set: KernelSet::Gpu,
        winograd: true,
        half_weights: false,
        precision: Precision::F32,
    };
    let no_matrices = Kernels {
        precision: Precision::F16Matrix,
        ..f32_kernels
    };
    let with_matrices = DeviceProfile {
        matrix_size: Some(16),
        ..gpu()
    };
    for (name, spec) in &layers {
        let table = conv::select(spec, &gpu(), &f32_kernels);
        assert_eq!(
            conv::select(spec, &with_matrices, &f32_kernels),
            table,
            "{name}"
        );
        assert_eq!(conv::select(spec, &gpu(), &no_matrices), table, "{name}");
    }
}
