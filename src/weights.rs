//! Weights: safetensors files with the published PyTorch names and layouts (weights-format/SPEC.md).
//!
//! Everything is validated on the CPU before any GPU work: header sanity, dtype, every expected
//! tensor present with its published shape, no unexpected tensor under our prefixes, finite values.

use std::collections::HashMap;
use std::path::Path;

use safetensors::{Dtype, SafeTensorError, SafeTensors};

use crate::arch::{self, ModelKind};
use crate::error::{Error, Result};

/// Version of our file layout, written as metadata key `format_version`.
pub const FORMAT_VERSION: &str = "1";

/// One tensor in PyTorch layout, converted to f32.
#[derive(Clone, Debug)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// A validated set of weights for one published model.
#[derive(Debug)]
pub struct Weights {
    pub model: ModelKind,
    /// Where the weights came from (metadata `source`, or the file name).
    pub source: String,
    tensors: HashMap<String, Tensor>,
}

impl Weights {
    pub(crate) fn from_tensors(
        model: ModelKind,
        tensors: HashMap<String, Tensor>,
        source: String,
    ) -> Self {
        Weights {
            model,
            source,
            tensors,
        }
    }

    /// Reads and validates a safetensors file.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = crate::io::read_file(path, crate::io::MAX_WEIGHTS_BYTES, "a weights file")?;
        Self::parse(&bytes, path)
    }

    /// A quick look at the start of a weights file, before anything else of a run is read: a
    /// file that is plainly something else (an image, a PyTorch checkpoint, text) is refused
    /// at once with what it is. A missing or unreadable file is left to [`Weights::load`].
    pub fn sniff(path: &Path) -> Result<()> {
        use std::io::Read;
        let mut head = Vec::with_capacity(512);
        let Ok(file) = std::fs::File::open(path) else {
            return Ok(());
        };
        if file.take(512).read_to_end(&mut head).is_err() || head.len() < 9 {
            return Ok(());
        }
        match (head[8] != b'{').then(|| recognise(&head)).flatten() {
            Some(what) => Err(Error::weights(
                path,
                format!("not a safetensors file: {what}"),
            )),
            None => Ok(()),
        }
    }

    /// Fails unless these weights estimate motion (PoseFM or TartanVO, not the flow network
    /// alone); `path` names the file in the error.
    pub fn check_odometry(&self, path: &Path) -> Result<()> {
        match self.model {
            ModelKind::FlowOnly => Err(Error::weights(path, "holds only flowNet.*: `posefm run` needs PoseFM (poseNet.*) or TartanVO (flowPoseNet.*) weights")),
            _ => Ok(()),
        }
    }

    /// Validates safetensors bytes; `path` only names the file in errors.
    pub fn parse(bytes: &[u8], path: &Path) -> Result<Self> {
        check_header(bytes, path)?;
        let st = SafeTensors::deserialize(bytes).map_err(|e| match e {
            SafeTensorError::MetadataIncompleteBuffer => {
                Error::weights(path, data_size_mismatch(bytes))
            }
            e => Error::weights(path, format!("not a valid safetensors file: {e}")),
        })?;
        let metadata = SafeTensors::read_metadata(bytes)
            .ok()
            .and_then(|(_, m)| m.metadata().clone());

        let mut raw = HashMap::new();
        for (name, view) in st.iter() {
            let name = name.trim_start_matches("module.");
            if !["flowNet.", "poseNet.", "flowPoseNet."]
                .iter()
                .any(|p| name.starts_with(p))
            {
                continue; // optimiser state or other networks: not ours to judge
            }
            raw.insert(name.to_string(), view);
        }
        let has = |prefix: &str| raw.keys().any(|k| k.starts_with(prefix));
        let variant = match (has("poseNet."), has("flowPoseNet.")) {
            (true, true) => return Err(Error::weights(path, "holds both poseNet.* and flowPoseNet.* tensors")),
            (true, false) => ModelKind::PoseFm,
            (false, true) => ModelKind::TartanVo,
            (false, false) if has("flowNet.") => ModelKind::FlowOnly,
            _ => return Err(Error::weights(path, "no flowNet.*, poseNet.* or flowPoseNet.* tensors: not a PoseFM or TartanVO checkpoint")),
        };

        let expected = arch::tensors(variant);
        let mut tensors = HashMap::with_capacity(expected.len());
        for (name, shape) in &expected {
            let view = raw.remove(name).ok_or_else(|| {
                Error::weights(
                    path,
                    format!(
                        "missing tensor {name} (expected shape {shape:?}) for a {} checkpoint",
                        variant.name()
                    ),
                )
            })?;
            if view.shape() != shape.as_slice() {
                return Err(Error::weights(
                    path,
                    format!(
                        "tensor {name} has shape {:?}, expected {shape:?}",
                        view.shape()
                    ),
                ));
            }
            let data = to_f32(view.dtype(), view.data()).ok_or_else(|| {
                Error::weights(
                    path,
                    format!(
                        "tensor {name} has dtype {:?}; F32, F16 and BF16 are accepted",
                        view.dtype()
                    ),
                )
            })?;
            if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                return Err(Error::weights(
                    path,
                    format!(
                        "tensor {name} holds a non-finite value ({}) at element {i}",
                        data[i]
                    ),
                ));
            }
            tensors.insert(
                name.clone(),
                Tensor {
                    shape: shape.clone(),
                    data,
                },
            );
        }
        // deconv2 is in every published checkpoint but unused; anything else left over is a mismatch.
        if let Some(extra) = raw
            .keys()
            .filter(|k| !k.starts_with("flowNet.deconv2."))
            .min()
        {
            return Err(Error::weights(
                path,
                format!(
                    "unexpected tensor {extra}: not part of the {} layout",
                    variant.name()
                ),
            ));
        }
        let source = metadata
            .as_ref()
            .and_then(|m| m.get("source").cloned())
            .unwrap_or_else(|| {
                path.file_name()
                    .map(|f| f.to_string_lossy().into_owned())
                    .unwrap_or_default()
            });
        Ok(Weights {
            model: variant,
            source,
            tensors,
        })
    }

    /// A tensor by its published name (without `module.`).
    pub fn get(&self, name: &str) -> Result<&Tensor> {
        self.tensors
            .get(name)
            .ok_or_else(|| Error::Invalid(format!("weights have no tensor {name}")))
    }

    /// The weight and bias of layer `name` (`name.weight`, `name.bias`).
    pub fn layer(&self, name: &str) -> Result<(&Tensor, &Tensor)> {
        Ok((
            self.get(&format!("{name}.weight"))?,
            self.get(&format!("{name}.bias"))?,
        ))
    }

    /// Names and shapes in published order.
    pub fn list(&self) -> Vec<(String, Vec<usize>)> {
        arch::tensors(self.model)
    }

    /// Number of parameters.
    pub fn parameter_count(&self) -> usize {
        self.tensors.values().map(|t| t.data.len()).sum()
    }

    /// Writes an F32 safetensors file with our metadata, atomically (temporary file, then rename).
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut names: Vec<&String> = self.tensors.keys().collect();
        names.sort();
        let views = names
            .iter()
            .map(|n| {
                let t = &self.tensors[*n];
                let view = safetensors::tensor::TensorView::new(
                    Dtype::F32,
                    t.shape.clone(),
                    bytemuck::cast_slice(&t.data),
                )
                .map_err(|e| Error::weights(path, format!("tensor {n}: {e}")))?;
                Ok((n.as_str(), view))
            })
            .collect::<Result<Vec<_>>>()?;
        let metadata = std::collections::BTreeMap::from([
            ("format", "posefm-weights"),
            ("format_version", FORMAT_VERSION),
            ("variant", self.model.name()),
            ("source", &self.source),
        ]);
        let bytes = safetensors::serialize(views, None::<HashMap<String, String>>)
            .map_err(|e| Error::weights(path, e.to_string()))?;
        crate::io::write_atomic(path, &with_metadata(&bytes, &metadata))
    }
}

/// A serialized safetensors file with `metadata` as the header's first entry, keys in order:
/// the crate takes metadata as a HashMap, whose order differs from run to run, and the same
/// weights must give the same bytes. The data's offsets are relative to its start, so only the
/// header (padded with spaces to 8 bytes, as the format wants) changes.
fn with_metadata(file: &[u8], metadata: &std::collections::BTreeMap<&str, &str>) -> Vec<u8> {
    let n = u64::from_le_bytes(file[..8].try_into().expect("8-byte header length")) as usize;
    let header = std::str::from_utf8(&file[8..8 + n]).expect("the crate writes UTF-8 JSON");
    let meta = serde_json::to_string(metadata).expect("strings serialize");
    let rest = header.trim_end().trim_start_matches('{');
    let mut header = format!(
        "{{\"__metadata__\":{meta}{}{rest}",
        if rest == "}" { "" } else { "," }
    );
    while header.len() % 8 != 0 {
        header.push(' ');
    }
    let mut out = (header.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(&file[8 + n..]);
    out
}

/// The 8-byte length prefix and the JSON header must fit in the file; checked before parsing so
/// the error says which of the two is wrong.
fn check_header(bytes: &[u8], path: &Path) -> Result<()> {
    if bytes.len() < 8 {
        return Err(Error::weights(
            path,
            format!(
                "file is {} bytes long, too short for a safetensors header",
                bytes.len()
            ),
        ));
    }
    if bytes.get(8) != Some(&b'{') {
        if let Some(what) = recognise(bytes) {
            return Err(Error::weights(
                path,
                format!("not a safetensors file: {what}"),
            ));
        }
    }
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes"));
    if n > 100_000_000 {
        return Err(Error::weights(
            path,
            format!(
                "header size {n} bytes is absurd (limit 100 MB): not a safetensors file or corrupt"
            ),
        ));
    }
    if n > bytes.len() as u64 - 8 {
        return Err(Error::weights(
            path,
            format!(
                "header size {n} bytes exceeds the file ({} bytes): truncated file",
                bytes.len()
            ),
        ));
    }
    Ok(())
}

/// What a file that is not safetensors (its JSON header does not start at byte 8) seems to be,
/// from its first bytes, with what to do about it.
fn recognise(bytes: &[u8]) -> Option<&'static str> {
    let starts = |magic: &[u8]| bytes.starts_with(magic);
    Some(match () {
        _ if starts(b"\x89PNG\r\n\x1a\n") => "it is a PNG image",
        _ if starts(b"\xff\xd8\xff") => "it is a JPEG image",
        _ if starts(b"PK\x03\x04") => "it is a zip archive, as PyTorch saves a .pt/.pth checkpoint; convert it once: python3 weights-format/convert.py CHECKPOINT OUT.safetensors",
        _ if bytes.len() > 1 && bytes[0] == 0x80 && (2..=5).contains(&bytes[1]) => {
            "it is a Python pickle, as PyTorch saves a .pkl checkpoint (TartanVO's tartanvo_1914.pkl); convert it once: python3 weights-format/convert.py CHECKPOINT OUT.safetensors"
        }
        _ if starts(b"version https://git-lfs") => {
            "it is a Git LFS pointer, not the file it points to (git lfs pull fetches it)"
        }
        _ if starts(b"\x1f\x8b") => "it is gzip-compressed (decompress it first)",
        _ if starts(b"\x89HDF") => "it is an HDF5 file (Keras?); posefm reads PyTorch's names, see weights-format/SPEC.md",
        _ => {
            let head = &bytes[..bytes.len().min(512)];
            let text = std::str::from_utf8(head).is_ok_and(|t| {
                t.chars().all(|c| !c.is_control() || c.is_whitespace())
            });
            let lower = String::from_utf8_lossy(head).to_lowercase();
            match () {
                _ if lower.trim_start().starts_with("<!doctype html") || lower.contains("<html") => {
                    "it is an HTML page (a download that saved a web page instead of the file?)"
                }
                _ if text => "it is a text file",
                _ => return None,
            }
        }
    })
}

/// Why the tensor data after a valid header does not have the size the header describes.
fn data_size_mismatch(bytes: &[u8]) -> String {
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("checked by check_header")) as usize;
    let have = bytes.len() - 8 - n;
    let described = serde_json::from_slice::<serde_json::Value>(&bytes[8..8 + n])
        .ok()
        .and_then(|v| {
            v.as_object().map(|o| {
                o.iter()
                    .filter(|(k, _)| *k != "__metadata__")
                    .filter_map(|(_, t)| t["data_offsets"][1].as_u64())
                    .max()
                    .unwrap_or(0)
            })
        });
    match described {
        Some(end) if (have as u64) < end => format!("truncated file: the header describes {end} bytes of tensor data, but only {have} follow it"),
        Some(end) => format!("{} bytes after the {end} bytes of tensor data the header describes: not a safetensors file or corrupt", have as u64 - end),
        None => "the tensor data does not match the header: not a safetensors file or corrupt".into(),
    }
}

fn to_f32(dtype: Dtype, data: &[u8]) -> Option<Vec<f32>> {
    let words = |n: usize| data.chunks_exact(n);
    Some(match dtype {
        Dtype::F32 => words(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect(),
        Dtype::F16 => words(2)
            .map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32())
            .collect(),
        Dtype::BF16 => words(2)
            .map(|b| half::bf16::from_le_bytes([b[0], b[1]]).to_f32())
            .collect(),
        _ => return None,
    })
}
