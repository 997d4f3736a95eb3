//! Python arguments into the library's types (images, intrinsics, trajectories' poses) and
//! results into NumPy arrays.

use std::path::PathBuf;

use numpy::ndarray::{Array2, Array3};
use numpy::{
    IntoPyArray, PyArray2, PyArray3, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods,
    PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

use posefm::io::calib;
use posefm::io::image::Image;
use posefm::{Intrinsics, Pose};

use crate::{bad, to_py};

pub(crate) fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// `(2, 3)` as Python prints a shape.
pub(crate) fn shape_str(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// A real-valued array (any float or integer dtype, any layout) as float64, with its shape.
pub(crate) fn float_array(
    arr: &Bound<'_, PyUntypedArray>,
    name: &str,
) -> PyResult<(Vec<usize>, Vec<f64>)> {
    let dtype = arr.dtype();
    if !matches!(dtype.kind(), b'f' | b'i' | b'u') {
        return Err(bad(format!(
            "{name}: a {dtype} array; expected real numbers (a float or integer dtype)"
        )));
    }
    let as_f64 = arr
        .call_method1("astype", ("float64",))?
        .cast_into::<PyArrayDyn<f64>>()
        .map_err(PyErr::from)?;
    let view = as_f64.readonly();
    Ok((
        arr.shape().to_vec(),
        view.as_array().iter().copied().collect(),
    ))
}

/// An image argument: a file (decoded on the worker, as the CLI decodes it) or pixels.
pub(crate) enum FrameArg {
    Path(PathBuf),
    Pixels(Image),
}

impl FrameArg {
    pub(crate) fn load(self) -> posefm::Result<Image> {
        match self {
            FrameArg::Path(p) => Image::load(&p),
            FrameArg::Pixels(img) => Ok(img),
        }
    }
}

const IMAGE_KINDS: &str = "an HxWx3 uint8 array (RGB, or BGR with bgr=True), an HxW uint8 grey array or an image file path";

pub(crate) fn frame_arg(obj: &Bound<'_, PyAny>, name: &str, bgr: bool) -> PyResult<FrameArg> {
    if let Ok(arr) = obj.cast::<PyUntypedArray>() {
        return pixels(arr, name, bgr).map(FrameArg::Pixels);
    }
    if let Ok(path) = obj.extract::<PathBuf>() {
        return Ok(FrameArg::Path(path));
    }
    Err(bad(format!(
        "{name}: expected {IMAGE_KINDS}, got {}",
        type_name(obj)
    )))
}

/// The RGBA8 pixels of an HxWx3 (RGB or BGR) or HxW (grey) uint8 array of any layout, as
/// `Image::decode` makes them from a file of the same pixels.
pub(crate) fn pixels(arr: &Bound<'_, PyUntypedArray>, name: &str, bgr: bool) -> PyResult<Image> {
    let shape = arr.shape().to_vec();
    let dtype = arr.dtype();
    if !dtype.is_equiv_to(&numpy::dtype::<u8>(arr.py())) {
        return Err(bad(format!(
            "{name}: a {dtype} array of shape {}; expected uint8 pixels (0-255: convert 16-bit or float images first), {IMAGE_KINDS}",
            shape_str(&shape)
        )));
    }
    let grey = match shape[..] {
        [_, _] => true,
        [_, _, 3] => false,
        [_, _, c] => {
            return Err(bad(format!(
                "{name}: an array of shape {} has {c} channels; expected {IMAGE_KINDS}",
                shape_str(&shape)
            )))
        }
        _ => {
            return Err(bad(format!(
                "{name}: an array of shape {} ({} dimensions); expected {IMAGE_KINDS}",
                shape_str(&shape),
                shape.len()
            )))
        }
    };
    let (h, w) = (shape[0], shape[1]);
    let (Ok(height), Ok(width)) = (u32::try_from(h), u32::try_from(w)) else {
        return Err(bad(format!("{name}: {w}x{h} pixels is too large")));
    };
    if h == 0 || w == 0 {
        return Err(bad(format!(
            "{name}: an array of shape {} has no pixels",
            shape_str(&shape)
        )));
    }
    let typed = arr.cast::<PyArrayDyn<u8>>().map_err(PyErr::from)?;
    let view = typed
        .try_readonly()
        .map_err(|e| bad(format!("{name}: cannot read the array: {e}")))?;
    // `iter` walks the array in logical (row-major) order whatever its strides.
    let values = view.as_array();
    let rgba: Vec<u8> = if grey {
        values.iter().flat_map(|&g| [g, g, g, 255]).collect()
    } else {
        let rgb: Vec<u8> = values.iter().copied().collect();
        rgb.chunks_exact(3)
            .flat_map(|p| match bgr {
                true => [p[2], p[1], p[0], 255],
                false => [p[0], p[1], p[2], 255],
            })
            .collect()
    };
    Ok(Image {
        width,
        height,
        rgba,
    })
}

const K_KINDS: &str = "(fx, fy, cx, cy[, k1, k2, p1, p2[, k3]]) in pixels, a 3x3 camera matrix or a calibration file path";

/// Intrinsics from values (as `--intrinsics`), a 3x3 matrix, or a calibration file (as `--calib`).
pub(crate) fn intrinsics_arg(obj: &Bound<'_, PyAny>) -> PyResult<Intrinsics> {
    let (shape, values) = if let Ok(arr) = obj.cast::<PyUntypedArray>() {
        float_array(arr, "K")?
    } else if let Ok(v) = obj.extract::<Vec<f64>>() {
        (vec![v.len()], v)
    } else if let Ok(rows) = obj.extract::<Vec<Vec<f64>>>() {
        let shape = vec![rows.len(), rows.first().map_or(0, Vec::len)];
        if rows.iter().any(|r| r.len() != shape[1]) {
            return Err(bad(format!(
                "K: rows of different lengths; expected {K_KINDS}"
            )));
        }
        (shape, rows.concat())
    } else if let Ok(path) = obj.extract::<PathBuf>() {
        return calib::load_calib(&path).map_err(to_py);
    } else {
        return Err(bad(format!(
            "K: expected {K_KINDS}, got {}",
            type_name(obj)
        )));
    };
    match shape[..] {
        [_] => calib::from_values(&values, "K").map_err(to_py),
        [3, 3] => {
            let m = &values;
            let pinhole = [m[1], m[3], m[6], m[7]].iter().all(|v| *v == 0.0) && m[8] == 1.0;
            if !pinhole {
                return Err(bad(format!(
                    "K: {m:?} (row-major) is not a camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]"
                )));
            }
            calib::from_values(&[m[0], m[4], m[2], m[5]], "K").map_err(to_py)
        }
        _ => Err(bad(format!(
            "K: shape {}; expected {K_KINDS}",
            shape_str(&shape)
        ))),
    }
}

/// Poses as an (n, 4, 4) float64 array.
pub(crate) fn poses_array<'py>(py: Python<'py>, poses: &[Pose]) -> Bound<'py, PyArray3<f64>> {
    Array3::from_shape_fn((poses.len(), 4, 4), |(i, r, c)| {
        let p = &poses[i];
        match (r, c) {
            (3, 3) => 1.0,
            (3, _) => 0.0,
            (_, 3) => p.t[r],
            _ => p.r.col(c)[r],
        }
    })
    .into_pyarray(py)
}

pub(crate) fn mat6<'py>(py: Python<'py>, m: &[[f64; 6]; 6]) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((6, 6), |(i, j)| m[i][j]).into_pyarray(py)
}

/// The pixels (width, height, RGBA8 bytes) the engine uploads for an image argument; for
/// checking array layouts against files without a GPU.
#[pyfunction]
#[pyo3(signature = (img, *, bgr=false))]
pub(crate) fn _frame_rgba<'py>(
    py: Python<'py>,
    img: &Bound<'py, PyAny>,
    bgr: bool,
) -> PyResult<(u32, u32, Bound<'py, PyBytes>)> {
    let image = frame_arg(img, "img", bgr)?.load().map_err(to_py)?;
    Ok((image.width, image.height, PyBytes::new(py, &image.rgba)))
}
