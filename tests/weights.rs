//! Weights validation: every corrupt or mismatched file is refused with an error naming the
//! problem, before any GPU work, and the CLI turns it into one line and exit code 1.

mod common;

use common::{flow_tensors, st_file};

use std::collections::HashMap;
use std::path::Path;
use std::process::Command;

use posefm::ModelKind;
use posefm::{synth, Weights};
use safetensors::Dtype;

fn err(bytes: &[u8]) -> String {
    Weights::parse(bytes, Path::new("w.safetensors"))
        .unwrap_err()
        .to_string()
}

#[test]
fn valid_files_load_in_every_dtype_and_with_module_prefix() {
    let w = Weights::parse(&st_file(&flow_tensors()), Path::new("w")).unwrap();
    assert_eq!(w.model, ModelKind::FlowOnly);
    for dtype in [Dtype::F16, Dtype::BF16] {
        let t: Vec<_> = flow_tensors()
            .into_iter()
            .map(|(n, _, s, b)| {
                let vals: &[f32] = bytemuck::cast_slice(&b);
                let bytes: Vec<u8> = match dtype {
                    Dtype::F16 => vals
                        .iter()
                        .flat_map(|v| half::f16::from_f32(*v).to_le_bytes())
                        .collect(),
                    _ => vals
                        .iter()
                        .flat_map(|v| half::bf16::from_f32(*v).to_le_bytes())
                        .collect(),
                };
                (format!("module.{n}"), dtype, s, bytes)
            })
            .collect();
        let w = Weights::parse(&st_file(&t), Path::new("w")).unwrap();
        let orig = synth::synth_tensor(1, "flowNet.conv1a.0.weight", &[16, 3, 3, 3]);
        let got = &w.get("flowNet.conv1a.0.weight").unwrap().data;
        assert!(
            got.iter()
                .zip(&orig)
                .all(|(a, b)| (a - b).abs() <= 1e-2 * b.abs().max(1e-3)),
            "{dtype:?} converted"
        );
    }
}

#[test]
fn corrupt_and_mismatched_files_name_the_problem() {
    let good = st_file(&flow_tensors());
    assert!(err(&good[..5]).contains("too short"));
    assert!(err(&good[..good.len() / 2]).contains("w.safetensors"));
    let mut absurd = good.clone();
    absurd[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    assert!(err(&absurd).contains("absurd"), "{}", err(&absurd));
    let mut past_end = good[..100].to_vec();
    past_end[..8].copy_from_slice(&1000u64.to_le_bytes());
    assert!(err(&past_end).contains("truncated"));

    let mut missing = flow_tensors();
    missing.retain(|t| t.0 != "flowNet.conv3b.0.bias");
    assert!(err(&st_file(&missing)).contains("missing tensor flowNet.conv3b.0.bias"));

    let mut shape = flow_tensors();
    shape[0].2 = vec![16, 3, 9];
    assert!(err(&st_file(&shape)).contains("flowNet.conv1a.0.weight has shape [16, 3, 9]"));

    let mut dtype = flow_tensors();
    dtype[1].1 = Dtype::I32;
    assert!(err(&st_file(&dtype)).contains("flowNet.conv1a.0.bias has dtype I32"));

    let mut nan = flow_tensors();
    nan[2].3[0..4].copy_from_slice(&f32::NAN.to_le_bytes());
    assert!(err(&st_file(&nan)).contains("flowNet.conv1aa.0.weight holds a non-finite value"));

    let mut extra = flow_tensors();
    extra.push((
        "flowNet.conv7.0.weight".into(),
        Dtype::F32,
        vec![1],
        vec![0; 4],
    ));
    assert!(err(&st_file(&extra)).contains("unexpected tensor flowNet.conv7.0.weight"));

    assert!(err(&st_file(&[(
        "other.weight".into(),
        Dtype::F32,
        vec![1],
        vec![0; 4]
    )]))
    .contains("not a PoseFM or TartanVO"));
}

#[test]
fn synthetic_weights_round_trip_through_a_file() {
    let dir = std::env::temp_dir().join(format!("posefm-weights-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("tartanvo.safetensors");
    synth::synth_weights(ModelKind::TartanVo, 3)
        .save(&path)
        .unwrap();
    let w = Weights::load(&path).unwrap();
    assert_eq!(w.model, ModelKind::TartanVo);
    assert_eq!(w.source, "synthetic seed 3");
    let name = "flowPoseNet.voflow_rot.2.weight";
    assert_eq!(
        w.get(name).unwrap().data,
        synth::synth_tensor(3, name, &[3, 32])
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn cli_reports_bad_weights_in_one_line_with_exit_code_1() {
    let dir = std::env::temp_dir().join(format!("posefm-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cases: HashMap<&str, Vec<u8>> = HashMap::from([
        ("empty.safetensors", vec![]),
        (
            "truncated.safetensors",
            st_file(&flow_tensors())[..4096].to_vec(),
        ),
        (
            "garbage.safetensors",
            b"this is not a weights file at all".to_vec(),
        ),
    ]);
    for (name, bytes) in &cases {
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_posefm"))
            .arg("inspect")
            .arg(&path)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{name}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{name}: one line, got {stderr}");
        assert!(
            stderr.starts_with("error: ") && stderr.contains(name),
            "{name}: {stderr}"
        );
    }
    let out = Command::new(env!("CARGO_BIN_EXE_posefm"))
        .args(["inspect", "/nonexistent/w.safetensors"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The same weights always give the same bytes (the metadata in one order, not a HashMap's of
/// the moment), and the file loads back with its metadata and every tensor.
#[test]
fn saved_weights_are_the_same_bytes_every_time() {
    let dir = common::TempDir::new("posefm-weights", "save");
    let weights = synth::synth_weights(ModelKind::TartanVo, 3);
    let paths = [dir.0.join("a.safetensors"), dir.0.join("b.safetensors")];
    for p in &paths {
        weights.save(p).unwrap();
    }
    let bytes = paths.each_ref().map(|p| std::fs::read(p).unwrap());
    assert_eq!(bytes[0], bytes[1]);
    let header_len = u64::from_le_bytes(bytes[0][..8].try_into().unwrap()) as usize;
    assert_eq!(header_len % 8, 0, "the data starts 8-byte aligned");
    let header = std::str::from_utf8(&bytes[0][8..8 + header_len]).unwrap();
    assert!(
        header.starts_with(r#"{"__metadata__":{"format":"posefm-weights","format_version":"1","source":"synthetic seed 3","variant":"tartanvo"},"#),
        "{}",
        &header[..120]
    );
    let back = Weights::load(&paths[0]).unwrap();
    assert_eq!(
        (back.model, back.source.as_str()),
        (ModelKind::TartanVo, "synthetic seed 3")
    );
    assert_eq!(back.parameter_count(), weights.parameter_count());
}
