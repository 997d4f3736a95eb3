//! Shared helpers of the golden tests: golden files, a GPU context, error reports, test frames.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use posefm::gpu::{Context, KernelSet, Kernels, Options};

pub fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// All tensors of a golden safetensors file as (shape, f32 values).
pub fn golden(path: &str) -> HashMap<String, (Vec<usize>, Vec<f32>)> {
    let bytes = std::fs::read(repo(path)).unwrap_or_else(|e| {
        panic!("{path}: {e} (regenerate with python3 weights-format/gen_goldens.py)")
    });
    let st = safetensors::SafeTensors::deserialize(&bytes).expect("golden file parses");
    st.iter()
        .map(|(name, v)| {
            assert_eq!(v.dtype(), safetensors::Dtype::F32, "{name}");
            let data = v
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            (name.to_string(), (v.shape().to_vec(), data))
        })
        .collect()
}

/// The GPU context of the tests, opened as the CLI opens it from the POSEFM_* variables
/// (POSEFM_ADAPTER, POSEFM_KERNELS, POSEFM_LIMITS=webgpu for WebGPU's default limits); the
/// tests need an adapter (CI installs lavapipe).
pub fn ctx() -> Context {
    Context::with_options(&options()).unwrap_or_else(|e| {
        panic!("GPU tests need a Vulkan/Metal/DX12 adapter (bash .ci/install-lavapipe): {e}")
    })
}

/// A context of [`options`] opened for cooperative matrices (`Precision::F16Matrix`), where
/// the adapter has them; None elsewhere, except that POSEFM_EXPECT_MATRICES=1 (CI's Mesa 26
/// step) makes their absence a failure.
#[allow(dead_code)]
pub fn matrix_ctx() -> Option<Context> {
    let options = Options {
        precision: posefm::gpu::Precision::F16Matrix,
        ..options()
    };
    match Context::with_options(&options) {
        Ok(ctx) => Some(ctx),
        Err(e) if std::env::var_os("POSEFM_EXPECT_MATRICES").is_none() => {
            eprintln!("no cooperative matrices here, nothing run: {e}");
            None
        }
        Err(e) => panic!("POSEFM_EXPECT_MATRICES is set: {e}"),
    }
}

/// The options of [`ctx`]: the POSEFM_* variables.
pub fn options() -> Options {
    Options::from_vars(|name| std::env::var(name).ok()).expect("POSEFM_* variables")
}

/// `check(item)` for every item, side by side on threads of their own, the results in the
/// items' order; a panic in one is raised again as it was. lavapipe and SwiftShader compile a
/// pipeline on the calling thread, so a cold shader cache is compiled on every core, not one
/// (tests/kernels.rs: 224 s cold one after the other, 115 s side by side, on 2 cores).
pub fn side_by_side<T: Send, R: Send>(items: Vec<T>, check: impl Fn(T) -> R + Sync) -> Vec<R> {
    std::thread::scope(|s| {
        let check = &check;
        let running: Vec<_> = items
            .into_iter()
            .map(|item| s.spawn(move || check(item)))
            .collect();
        running
            .into_iter()
            .map(|t| {
                t.join()
                    .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
            })
            .collect()
    })
}

/// Every kernel choice the adapter runs, default first: the CPU set with and without Winograd,
/// and the portable set; only the context's own where POSEFM_KERNELS names a set (CI runs the
/// slowest goldens on SwiftShader for one set).
pub fn kernel_choices(ctx: &Context) -> Vec<Kernels> {
    let mut choices = vec![ctx.kernels];
    if std::env::var("POSEFM_KERNELS").is_ok_and(|s| !s.is_empty() && s != "auto") {
        return choices;
    }
    for set in KernelSet::ALL
        .into_iter()
        .filter(|s| s.runs_on(ctx.profile()))
    {
        for winograd in [true, false] {
            let k = Kernels {
                set,
                winograd,
                half_weights: false,
                precision: posefm::gpu::Precision::F32,
            };
            if !choices.contains(&k) && (set == KernelSet::Cpu || !winograd) {
                choices.push(k);
            }
        }
    }
    choices
}

/// Max abs error, max |reference|, and max relative error (|d| / max(|ref|, 1e-3 max|ref|)).
pub struct Errors {
    pub max_abs: f32,
    pub max_ref: f32,
    pub max_rel: f32,
    pub worst: usize,
}

pub fn errors(got: &[f32], want: &[f32]) -> Errors {
    assert_eq!(got.len(), want.len(), "lengths differ");
    let max_ref = want.iter().fold(0f32, |m, v| m.max(v.abs()));
    let floor = (1e-3 * max_ref).max(f32::MIN_POSITIVE);
    let mut e = Errors {
        max_abs: 0.0,
        max_ref,
        max_rel: 0.0,
        worst: 0,
    };
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let d = (g - w).abs();
        assert!(d.is_finite(), "non-finite result {g} at {i}");
        if d > e.max_abs {
            e.max_abs = d;
            e.worst = i;
        }
        e.max_rel = e.max_rel.max(d / w.abs().max(floor));
    }
    e
}

/// `n` textured `w x h` frames, `dir/frame{i}.png`, each shifted by a few pixels (smaller than
/// 640x480: the engine enlarges them).
pub fn write_frames(dir: &Path, n: usize, w: u32, h: u32) -> Vec<PathBuf> {
    std::fs::create_dir_all(dir).unwrap();
    (0..n)
        .map(|i| {
            let img = image::RgbImage::from_fn(w, h, |x, y| {
                let (x, y) = (x as f32 + 2.5 * i as f32, y as f32 + 0.8 * i as f32);
                let v = |a: f32, b: f32, c: f32| {
                    (128.0 + 60.0 * (a * x + b * y).sin() + 40.0 * (c * y - 0.05 * x).cos()) as u8
                };
                image::Rgb([v(0.3, 0.1, 0.25), v(0.17, -0.2, 0.1), v(0.05, 0.33, 0.4)])
            });
            let p = dir.join(format!("frame{i}.png"));
            img.save(&p).unwrap();
            p
        })
        .collect()
}

/// A fresh folder under the system temp dir, removed when dropped.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(prefix: &str, tag: &str) -> TempDir {
        let p = std::env::temp_dir().join(format!("posefm-{prefix}-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        TempDir(p)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// (name, dtype, shape, bytes) of the tensors of a safetensors file.
pub type Tensors = Vec<(String, safetensors::Dtype, Vec<usize>, Vec<u8>)>;

/// A safetensors file holding `tensors`.
pub fn st_file(tensors: &[(String, safetensors::Dtype, Vec<usize>, Vec<u8>)]) -> Vec<u8> {
    let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
        .iter()
        .map(|(n, d, s, b)| {
            (
                n.clone(),
                safetensors::tensor::TensorView::new(*d, s.clone(), b).unwrap(),
            )
        })
        .collect();
    safetensors::serialize(views, None).unwrap()
}

/// All flowNet tensors of synthetic weights (seed 1), F32.
pub fn flow_tensors() -> Tensors {
    posefm::arch::tensors(posefm::ModelKind::FlowOnly)
        .into_iter()
        .map(|(name, shape)| {
            let data = posefm::synth::synth_tensor(1, &name, &shape);
            (
                name,
                safetensors::Dtype::F32,
                shape,
                bytemuck::cast_slice(&data).to_vec(),
            )
        })
        .collect()
}

/// Runs the posefm binary of this build.
pub fn posefm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_posefm"))
        .args(args)
        .output()
        .expect("posefm runs")
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

pub fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// One `error: ...` line on stderr, exit code `code`, and each of `needles` in the line.
pub fn fails_with(o: &Output, code: i32, needles: &[&str]) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(code), "{err}");
    assert!(
        err.starts_with("error: ") && err.lines().count() == 1,
        "{err}"
    );
    for n in needles {
        assert!(err.contains(n), "'{n}' not in: {err}");
    }
}

/// `posefm eval --ref OUT/groundtruth.tum --run OUT --json` on a run's outputs, which must
/// succeed: its JSON.
pub fn eval_run(out: &Path) -> serde_json::Value {
    let o = posefm(&[
        "eval",
        "--ref",
        s(&out.join("groundtruth.tum")),
        "--run",
        s(out),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// The flow the engine computed last, at every pyramid level and the final one, within 1e-3
/// (flow/20 units) of the float64 reference for tests/data/frame{0,1}.png on synthetic weights
/// of seed 7 (tests/golden/flow_448x640.safetensors), whether `Engine::flow` or
/// `Engine::estimate` ran it.
pub fn assert_flow_is_the_golden(engine: &posefm::Engine) {
    let g = golden("tests/golden/flow_448x640.safetensors");
    let bufs = engine.flow_buffers();
    let mut worst = 0f32;
    for (i, level) in (2..=6).rev().enumerate() {
        let got = bufs.flows[i].read(&engine.ctx.gpu).unwrap();
        let e = errors(&got, &g[&format!("flow{level}")].1);
        println!(
            "flow{level}: max abs {:.3e}  max|ref| {:.3e}",
            e.max_abs, e.max_ref
        );
        worst = worst.max(e.max_abs);
    }
    let got = bufs.flow.read(&engine.ctx.gpu).unwrap();
    let want = &g["flow"].1;
    let e = errors(&got, want);
    println!(
        "flow (final, flow/20 units): max abs {:.3e}  max|ref| {:.3e}  max rel {:.3e}",
        e.max_abs, e.max_ref, e.max_rel
    );
    let above = got
        .iter()
        .zip(want)
        .filter(|(x, y)| (*x - *y).abs() > 1e-3)
        .count();
    assert!(
        e.max_abs <= 1e-3 && worst <= 1e-3,
        "{above} elements above 1e-3 (max {:.3e}, intermediate max {worst:.3e})",
        e.max_abs
    );
}

/// The rows of a CSV text (its header left out) without the columns named `drop`.
pub fn csv_without(text: &str, drop: &[&str]) -> Vec<Vec<String>> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let keep: Vec<usize> = (0..header.len())
        .filter(|&i| !drop.contains(&header[i]))
        .collect();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&i| cells[i].to_string()).collect()
        })
        .collect()
}
