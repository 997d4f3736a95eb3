//! A plan as data, for running it through another WebGPU implementation: its kernels, the
//! initial contents of every buffer it binds, and its dispatches with their bindings.
//! tests/dawn/replay.mjs runs a written capture through Dawn and compares a range of one buffer
//! with a reference the caller gives (a golden, never the engine's own output).

use std::path::Path;

use serde_json::{json, Value};

use super::plan::Plan;
use super::tensor::read_bytes;
use super::{Gpu, Kernel};
use crate::error::{Error, Result};

/// A kernel as `posefm kernels --json` and a capture describe it: its name
/// ([`Kernel::describe`]), file, entry point, override constants, whether it uses subgroups, and
/// its WGSL ([`Kernel::source`]).
pub fn kernel_json(kernel: Kernel) -> Value {
    let (file, wgsl) = kernel.source();
    let constants: serde_json::Map<String, Value> = kernel
        .constants()
        .into_iter()
        .map(|(name, value)| (name.to_string(), json!(value)))
        .collect();
    json!({
        "name": kernel.describe(),
        "file": file,
        "entry": kernel.entry(),
        "constants": constants,
        "subgroups": kernel.uses_subgroups(),
        "wgsl": wgsl,
    })
}

/// The dispatches of one or more plans, in order, with what they read.
pub struct Capture {
    kernels: Vec<Kernel>,
    buffers: Vec<CapturedBuffer>,
    dispatches: Vec<CapturedDispatch>,
}

struct CapturedBuffer {
    buffer: wgpu::Buffer,
    /// The whole buffer as it was when captured, before the plans ran.
    contents: Vec<u8>,
}

struct CapturedDispatch {
    label: String,
    kernel: usize,
    groups: [u32; 3],
    /// (buffer index, byte offset, byte size) of bindings 0, 1, ...
    bindings: Vec<(usize, u64, u64)>,
}

/// How far a replayed range may be from its reference.
#[derive(Clone, Copy, Debug)]
pub enum Tolerance {
    /// max |error| <= this x max |reference| (tests/kernels.rs).
    OfMaxReference(f64),
    /// max |error| <= this (tests/fmnet.rs).
    Absolute(f64),
}

/// The range of a captured buffer a replay checks, and the reference it must match.
pub struct Expected<'a> {
    /// Names the case in the replay's report.
    pub name: String,
    pub buffer: &'a wgpu::Buffer,
    /// In bytes.
    pub offset: u64,
    pub values: Vec<f32>,
    pub tolerance: Tolerance,
}

impl Capture {
    /// Captures `plans`: every buffer they bind is read back now, so capture them before they
    /// run. Each buffer needs COPY_SRC.
    pub fn of(gpu: &Gpu, plans: &[&Plan]) -> Result<Self> {
        let mut capture = Capture {
            kernels: Vec::new(),
            buffers: Vec::new(),
            dispatches: Vec::new(),
        };
        for d in plans.iter().flat_map(|p| &p.dispatches) {
            let kernel = index_of(&mut capture.kernels, d.work.kernel);
            let mut bindings = Vec::with_capacity(d.bindings.len());
            for (i, b) in d.bindings.iter().enumerate() {
                if !b.buffer.usage().contains(wgpu::BufferUsages::COPY_SRC) {
                    return Err(Error::Gpu(format!(
                        "capture of {}: the buffer of binding {i} cannot be read back (it lacks COPY_SRC)",
                        d.label
                    )));
                }
                let buffer = match capture.buffers.iter().position(|c| c.buffer == b.buffer) {
                    Some(index) => index,
                    None => {
                        let contents =
                            pollster::block_on(read_bytes(gpu, &b.buffer, 0, b.buffer.size()))?;
                        capture.buffers.push(CapturedBuffer {
                            buffer: b.buffer.clone(),
                            contents,
                        });
                        capture.buffers.len() - 1
                    }
                };
                let size = b.size.unwrap_or(b.buffer.size() - b.offset);
                bindings.push((buffer, b.offset, size));
            }
            capture.dispatches.push(CapturedDispatch {
                label: d.label.clone(),
                kernel,
                groups: d.work.groups,
                bindings,
            });
        }
        Ok(capture)
    }

    /// Writes the capture into `dir`: capture.json, bufferN.bin (each buffer's initial
    /// contents) and expected.bin (`expected`'s values, f32 little-endian).
    pub fn write(&self, dir: &Path, expected: &Expected) -> Result<()> {
        let checked = self
            .buffers
            .iter()
            .position(|c| c.buffer == *expected.buffer)
            .ok_or_else(|| {
                Error::Invalid(format!(
                    "{}: the checked buffer is bound by no captured dispatch",
                    expected.name
                ))
            })?;
        let write = |name: &str, bytes: &[u8]| {
            let path = dir.join(name);
            std::fs::write(&path, bytes).map_err(|e| Error::io(&path, e))
        };
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let mut buffers = Vec::new();
        for (i, c) in self.buffers.iter().enumerate() {
            let file = format!("buffer{i}.bin");
            write(&file, &c.contents)?;
            let uniform = c.buffer.usage().contains(wgpu::BufferUsages::UNIFORM);
            buffers.push(json!({
                "file": file,
                "size": c.buffer.size(),
                "usage": if uniform { "uniform" } else { "storage" },
            }));
        }
        write("expected.bin", bytemuck::cast_slice(&expected.values))?;
        let (tolerance, of_max_reference) = match expected.tolerance {
            Tolerance::OfMaxReference(t) => (t, true),
            Tolerance::Absolute(t) => (t, false),
        };
        let dispatches: Vec<Value> = self
            .dispatches
            .iter()
            .map(|d| {
                let bindings: Vec<Value> = d
                    .bindings
                    .iter()
                    .enumerate()
                    .map(|(binding, (buffer, offset, size))| {
                        json!({"binding": binding, "buffer": buffer, "offset": offset, "size": size})
                    })
                    .collect();
                json!({
                    "label": d.label,
                    "kernel": d.kernel,
                    "workgroups": d.groups,
                    "bindings": bindings,
                })
            })
            .collect();
        let capture = json!({
            "kernels": self.kernels.iter().map(|k| kernel_json(*k)).collect::<Vec<_>>(),
            "buffers": buffers,
            "dispatches": dispatches,
            "expected": {
                "name": expected.name,
                "buffer": checked,
                "offset": expected.offset,
                "values": expected.values.len(),
                "file": "expected.bin",
                "tolerance": tolerance,
                "of_max_reference": of_max_reference,
            },
        });
        write("capture.json", format!("{capture:#}\n").as_bytes())
    }
}

/// The index of `item` in `list`, appended when it is not there yet.
fn index_of<T: PartialEq>(list: &mut Vec<T>, item: T) -> usize {
    match list.iter().position(|x| *x == item) {
        Some(i) => i,
        None => {
            list.push(item);
            list.len() - 1
        }
    }
}
