//! posefm for Python: the library's `Engine`, `Odometry`, `Motion` and `eval` behind NumPy
//! arrays. Nothing is computed here: arguments are checked and converted (images to RGBA8,
//! intrinsics, poses), the library runs, and its results are copied into arrays.
//!
//! GPU work runs on a worker thread while the calling thread waits with the GIL released and
//! wakes every 50 ms to run Python's signal handlers, so Ctrl-C raises KeyboardInterrupt at
//! once; the pair in progress finishes in the background (a stream keeps its motion) and the
//! next call on the same engine waits for it.

use std::panic::AssertUnwindSafe;
use std::path::PathBuf;
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use glam::{DMat3, DVec3};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods,
    PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyKeyboardInterrupt};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

use posefm::eval::{self, Align};
use posefm::geometry::Frame;
use posefm::gpu::{Context, KernelSet, Options};
use posefm::io::calib;
use posefm::io::image::Image;
use posefm::io::trajectory::{self, TrajFormat, TrajectoryFile};
use posefm::{Error, InitialSamples, Intrinsics, Pose, SamplerConfig, Trajectory, Weights};

create_exception!(
    posefm,
    PosefmError,
    PyException,
    "Every error posefm raises; the message is the one the posefm command line prints."
);
create_exception!(
    posefm,
    InputError,
    PosefmError,
    "Bad input: a file that cannot be read, weights, images, intrinsics, arrays of the wrong \
     shape or dtype, out-of-range settings."
);
create_exception!(
    posefm,
    GpuError,
    PosefmError,
    "No adapter, no device, or an error the GPU reported (validation, out of memory, device lost)."
);

fn to_py(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::NoAdapter | Error::AdapterNotFound { .. } | Error::Device { .. } | Error::Gpu(_) => {
            GpuError::new_err(msg)
        }
        Error::Interrupted(_) => PyKeyboardInterrupt::new_err(msg),
        _ => InputError::new_err(msg),
    }
}

fn bad(msg: String) -> PyErr {
    InputError::new_err(msg)
}

/// Runs `work` on a worker thread; the caller waits without the GIL and handles signals
/// (a KeyboardInterrupt returns at once, the worker finishes on its own).
fn run_detached<T, F>(py: Python<'_>, work: F) -> PyResult<T>
where
    F: FnOnce() -> posefm::Result<T> + Send + 'static,
    T: Send + 'static,
{
    let (tx, mut rx) = mpsc::channel();
    std::thread::Builder::new()
        .name("posefm-gpu".into())
        .spawn(move || {
            let result = std::panic::catch_unwind(AssertUnwindSafe(work)).unwrap_or_else(|p| {
                let what = p
                    .downcast_ref::<String>()
                    .map(String::as_str)
                    .or_else(|| p.downcast_ref::<&str>().copied())
                    .unwrap_or("unknown");
                Err(Error::Gpu(format!(
                    "internal error in posefm (panic: {what})"
                )))
            });
            let _ = tx.send(result);
        })
        .map_err(|e| GpuError::new_err(format!("cannot start the GPU worker thread: {e}")))?;
    loop {
        // The receiver is not Sync: it moves into the GIL-free closure and back.
        let (received, back) = py.detach(move || (rx.recv_timeout(Duration::from_millis(50)), rx));
        rx = back;
        match received {
            Ok(result) => return result.map_err(to_py),
            Err(RecvTimeoutError::Timeout) => py.check_signals()?,
            Err(RecvTimeoutError::Disconnected) => {
                return Err(GpuError::new_err(
                    "the GPU worker thread ended without a result",
                ))
            }
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> posefm::Result<MutexGuard<'_, T>> {
    m.lock().map_err(|_| {
        Error::Gpu("an earlier call failed inside posefm (panic); build a new Engine".into())
    })
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// `(2, 3)` as Python prints a shape.
fn shape_str(shape: &[usize]) -> String {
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
fn float_array(arr: &Bound<'_, PyUntypedArray>, name: &str) -> PyResult<(Vec<usize>, Vec<f64>)> {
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
enum FrameArg {
    Path(PathBuf),
    Pixels(Image),
}

impl FrameArg {
    fn load(self) -> posefm::Result<Image> {
        match self {
            FrameArg::Path(p) => Image::load(&p),
            FrameArg::Pixels(img) => Ok(img),
        }
    }
}

const IMAGE_KINDS: &str = "an HxWx3 uint8 array (RGB, or BGR with bgr=True), an HxW uint8 grey array or an image file path";

fn frame_arg(obj: &Bound<'_, PyAny>, name: &str, bgr: bool) -> PyResult<FrameArg> {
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
fn pixels(arr: &Bound<'_, PyUntypedArray>, name: &str, bgr: bool) -> PyResult<Image> {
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
fn intrinsics_arg(obj: &Bound<'_, PyAny>) -> PyResult<Intrinsics> {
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
fn poses_array<'py>(py: Python<'py>, poses: &[Pose]) -> Bound<'py, PyArray3<f64>> {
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

fn mat6<'py>(py: Python<'py>, m: &[[f64; 6]; 6]) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((6, 6), |(i, j)| m[i][j]).into_pyarray(py)
}

/// One pair's estimate; arrays in the NED body frame of the network (x forward, y right, z
/// down), as motions.csv and samples.csv; `*_camera` as covariances.csv.
#[pyclass(frozen, module = "posefm")]
struct Motion(posefm::Motion);

#[pymethods]
impl Motion {
    /// Mean of the samples (tx, ty, tz, rx, ry, rz): translation and rotation vector, NED.
    #[getter]
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.0.mean)
    }

    /// Standard deviation of the samples (population, ddof 0), NED.
    #[getter]
    fn std<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.0.std)
    }

    /// Every sample, (m, 6), NED (pose_std applied).
    #[getter]
    fn samples<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let s = &self.0.samples;
        Array2::from_shape_fn((s.len(), 6), |(i, k)| s[i][k]).into_pyarray(py)
    }

    /// Covariance of the samples over (tx, ty, tz, rx, ry, rz), (6, 6), ddof 0, NED; zero for
    /// TartanVO's single sample.
    #[getter]
    fn covariance<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat6(py, &self.0.covariance(Frame::Ned))
    }

    /// The mean in the camera frame (x right, y down, z forward).
    #[getter]
    fn mean_camera<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.0.mean_in(Frame::Camera))
    }

    /// The covariance in the camera frame, as covariances.csv of `posefm run`.
    #[getter]
    fn covariance_camera<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat6(py, &self.0.covariance(Frame::Camera))
    }

    fn __repr__(&self) -> String {
        format!(
            "Motion(mean={:?}, std={:?}, samples={})",
            self.0.mean,
            self.0.std,
            self.0.samples.len()
        )
    }
}

/// The library's engine, or None while an `Odometry` stream has it.
type EngineSlot = Arc<Mutex<Option<posefm::Engine>>>;

const STREAMING: &str = "this Engine is streaming: close its Odometry first (stream.close(), or leave its `with` block)";

fn with_engine<T>(
    slot: &Mutex<Option<posefm::Engine>>,
    f: impl FnOnce(&mut posefm::Engine) -> posefm::Result<T>,
) -> posefm::Result<T> {
    match lock(slot)?.as_mut() {
        Some(engine) => f(engine),
        None => Err(Error::Invalid(STREAMING.into())),
    }
}

/// PoseFM or TartanVO on the GPU: weights loaded and every buffer and pipeline built once.
///
/// weights: a .safetensors file (PoseFM, TartanVO or flow-only). samples: m, samples per pair.
/// num_t: points of the ODE time grid (num_t - 1 midpoint steps). seed: of the initial samples
/// (each pair draws a fresh set from the seeded stream, as `posefm run --seed`). adapter: the
/// adapter whose name contains this (default: POSEFM_ADAPTER, else the high-performance one;
/// POSEFM_WINOGRAD=0 is honoured as by the command line). kernels: auto (cpu on CPU adapters,
/// gpu elsewhere), cpu, gpu or portable. half_weights: convolution weights stored as f16.
#[pyclass(frozen, module = "posefm")]
struct Engine {
    slot: EngineSlot,
    adapter: String,
    kernels: String,
    model: String,
    samples: usize,
    num_t: usize,
}

#[pymethods]
impl Engine {
    #[new]
    #[pyo3(signature = (weights, samples=10, num_t=5, seed=0, adapter=None, kernels="auto", half_weights=false))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        weights: PathBuf,
        samples: usize,
        num_t: usize,
        seed: u64,
        adapter: Option<String>,
        kernels: &str,
        half_weights: bool,
    ) -> PyResult<Self> {
        let set = match kernels {
            "auto" => None,
            name => Some(KernelSet::parse(name).ok_or_else(|| {
                bad(format!(
                    "kernels='{name}': expected auto, {}",
                    KernelSet::ALL.map(KernelSet::name).join(", ")
                ))
            })?),
        };
        let config = SamplerConfig {
            samples,
            num_t,
            init: InitialSamples::Seed(seed),
        };
        let engine = run_detached(py, move || {
            config.validate()?;
            let weights = Weights::load(&weights)?;
            // POSEFM_ADAPTER and POSEFM_WINOGRAD as the command line reads them; the kernel
            // set is the argument.
            let env = |name: &str| match name {
                "POSEFM_KERNELS" => None,
                _ => std::env::var(name).ok(),
            };
            let mut options = Options::from_vars(env)?;
            if adapter.is_some() {
                options.adapter = adapter;
            }
            options.kernels = set;
            options.half_weights = half_weights;
            posefm::Engine::new(Context::with_options(&options)?, &weights, config)
        })?;
        Ok(Engine {
            adapter: engine.ctx.gpu.describe(),
            kernels: engine.ctx.kernels.set.name().into(),
            model: engine.model().name().into(),
            samples,
            num_t,
            slot: Arc::new(Mutex::new(Some(engine))),
        })
    }

    /// The adapter in use: "name (backend, type)".
    #[getter]
    fn adapter(&self) -> &str {
        &self.adapter
    }

    /// The kernel set the layers were built for (cpu, gpu or portable).
    #[getter]
    fn kernels(&self) -> &str {
        &self.kernels
    }

    /// The network of the weights: "posefm", "tartanvo" or "flow" (flow-only weights).
    #[getter]
    fn model(&self) -> &str {
        &self.model
    }

    #[getter]
    fn samples(&self) -> usize {
        self.samples
    }

    #[getter]
    fn num_t(&self) -> usize {
        self.num_t
    }

    /// Optical flow from img1 to img2 (same size): float32 (112, 160, 2), (u, v) in pixels of
    /// the 448x640 network crop, as `posefm flow` writes it.
    #[pyo3(signature = (img1, img2, *, bgr=false))]
    fn flow<'py>(
        &self,
        py: Python<'py>,
        img1: &Bound<'py, PyAny>,
        img2: &Bound<'py, PyAny>,
        bgr: bool,
    ) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let (a, b) = (frame_arg(img1, "img1", bgr)?, frame_arg(img2, "img2", bgr)?);
        let slot = self.slot.clone();
        let flow = run_detached(py, move || {
            let (a, b) = (a.load()?, b.load()?);
            with_engine(&slot, |e| e.flow(&a, &b))
        })?;
        let (h, w) = (flow.height as usize, flow.width as usize);
        // The library's flow is planar (u plane, then v plane).
        Ok(
            Array3::from_shape_fn((h, w, 2), |(y, x, c)| flow.data[c * h * w + y * w + x])
                .into_pyarray(py),
        )
    }

    /// The motion from img1 to img2 with intrinsics K of the original images. Each call draws
    /// a fresh set of initial samples from the engine's seeded stream.
    #[pyo3(signature = (img1, img2, K, *, bgr=false))]
    #[allow(non_snake_case)]
    fn estimate(
        &self,
        py: Python<'_>,
        img1: &Bound<'_, PyAny>,
        img2: &Bound<'_, PyAny>,
        K: &Bound<'_, PyAny>,
        bgr: bool,
    ) -> PyResult<Motion> {
        let (a, b) = (frame_arg(img1, "img1", bgr)?, frame_arg(img2, "img2", bgr)?);
        let k = intrinsics_arg(K)?;
        let slot = self.slot.clone();
        run_detached(py, move || {
            let (a, b) = (a.load()?, b.load()?);
            with_engine(&slot, |e| e.estimate(&a, &b, &k))
        })
        .map(Motion)
    }

    /// Starts a stream of frames with intrinsics K. The stream has the engine until it is
    /// closed (`close()`, the end of a `with` block, or when it is garbage-collected).
    #[allow(non_snake_case)]
    fn odometry(&self, py: Python<'_>, K: &Bound<'_, PyAny>) -> PyResult<Odometry> {
        let k = intrinsics_arg(K)?;
        // Taken here, not on a worker: an interrupt must not drop the engine on its way.
        let engine = py
            .detach(|| lock(&self.slot).map(|mut slot| slot.take()))
            .map_err(to_py)?
            .ok_or_else(|| bad(STREAMING.into()))?;
        Ok(Odometry {
            slot: self.slot.clone(),
            stream: Arc::new(Mutex::new(Stream {
                odometry: Some(engine.odometry(k)),
                closed: None,
                motions: Vec::new(),
                stamps: Vec::new(),
            })),
        })
    }

    fn __repr__(&self) -> String {
        format!(
            "Engine(model={}, samples={}, num_t={}, kernels={}, adapter={})",
            self.model, self.samples, self.num_t, self.kernels, self.adapter
        )
    }
}

struct Stream {
    odometry: Option<posefm::Odometry>,
    /// The trajectory and frame count when the stream was closed.
    closed: Option<(Trajectory, usize)>,
    motions: Vec<posefm::Motion>,
    /// The `stamp` of each frame pushed: all given, or none.
    stamps: Vec<Option<f64>>,
}

impl Stream {
    /// The frames' times: their stamps, else their indices.
    fn stamps(&mut self) -> Vec<f64> {
        (self.stamps.iter().enumerate())
            .map(|(i, t)| t.unwrap_or(i as f64))
            .collect()
    }

    /// The camera poses of the frames pushed.
    fn poses(&mut self) -> Vec<Pose> {
        match (&self.odometry, &self.closed) {
            (Some(o), _) if o.frames() > 0 => o.trajectory().camera(),
            (None, Some((t, frames))) if *frames > 0 => t.camera(),
            _ => Vec::new(),
        }
    }

    /// Ends the stream: returns the engine and keeps the trajectory.
    fn close(&mut self) -> Option<posefm::Engine> {
        let odometry = self.odometry.take()?;
        self.closed = Some((odometry.trajectory().clone(), odometry.frames()));
        Some(odometry.into_engine())
    }
}

/// Streaming odometry (from `Engine.odometry`): one frame at a time; each new frame costs one
/// feature pyramid, one flow decoder and one pose network pass.
#[pyclass(frozen, module = "posefm")]
struct Odometry {
    slot: EngineSlot,
    stream: Arc<Mutex<Stream>>,
}

#[pymethods]
impl Odometry {
    /// Feeds the next frame (same size as the first); returns the motion from the previous
    /// frame, None for the first. `stamp`: the frame's time in seconds (every frame has one,
    /// or none has), for `posefm.eval` against a TUM reference.
    #[pyo3(signature = (img, *, bgr=false, stamp=None))]
    fn push(
        &self,
        py: Python<'_>,
        img: &Bound<'_, PyAny>,
        bgr: bool,
        stamp: Option<f64>,
    ) -> PyResult<Option<Motion>> {
        let frame = frame_arg(img, "img", bgr)?;
        if stamp.is_some_and(|t| !t.is_finite()) {
            return Err(bad("stamp: expected a finite time in seconds".into()));
        }
        let stream = self.stream.clone();
        run_detached(py, move || {
            let img = frame.load()?;
            let mut s = lock(&stream)?;
            if let Some(first) = s.stamps.first().filter(|t| t.is_some() != stamp.is_some()) {
                return Err(Error::Invalid(format!(
                    "frame {} has {} stamp= but frame 0 has {}: give every frame a stamp, or none",
                    s.stamps.len(),
                    if stamp.is_some() { "a" } else { "no" },
                    if first.is_some() { "one" } else { "none" }
                )));
            }
            let odometry = s
                .odometry
                .as_mut()
                .ok_or_else(|| Error::Invalid("this stream is closed".into()))?;
            let motion = odometry.push(&img)?;
            s.motions.extend(motion.clone());
            s.stamps.push(stamp);
            Ok(motion)
        })
        .map(|m| m.map(Motion))
    }

    /// The time of each frame pushed, (n,) float64: the `stamp` given to push, else the
    /// frame's index, as trajectory.tum of `posefm run` has them.
    #[getter]
    fn stamps<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let stamps = self.with_stream(py, Stream::stamps)?;
        Ok(Array1::from_vec(stamps).into_pyarray(py))
    }

    /// Poses of the frames pushed so far, (n, 4, 4) float64, camera frame (x right, y down,
    /// z forward), the first the identity: trajectory.kitti of `posefm run` without ground truth.
    #[getter]
    fn poses<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let poses = self.with_stream(py, Stream::poses)?;
        Ok(poses_array(py, &poses))
    }

    /// The motion of every pair so far.
    #[getter]
    fn motions(&self, py: Python<'_>) -> PyResult<Vec<Motion>> {
        let motions = self.with_stream(py, |s| s.motions.clone())?;
        Ok(motions.into_iter().map(Motion).collect())
    }

    /// Frames pushed so far.
    #[getter]
    fn frames(&self, py: Python<'_>) -> PyResult<usize> {
        self.with_stream(py, |s| match (&s.odometry, &s.closed) {
            (Some(o), _) => o.frames(),
            (None, Some((_, frames))) => *frames,
            (None, None) => 0,
        })
    }

    /// Ends the stream and gives the engine back (poses and motions stay readable).
    fn close(&self, py: Python<'_>) -> PyResult<()> {
        if let Some(engine) = self.with_stream(py, Stream::close)? {
            py.detach(|| lock(&self.slot).map(|mut slot| *slot = Some(engine)))
                .map_err(to_py)?;
        }
        Ok(())
    }

    fn __enter__(slf: Py<Self>) -> Py<Self> {
        slf
    }

    #[pyo3(signature = (*_args))]
    fn __exit__(&self, py: Python<'_>, _args: &Bound<'_, pyo3::types::PyTuple>) -> PyResult<()> {
        self.close(py)
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        Ok(format!("Odometry(frames={})", self.frames(py)?))
    }
}

impl Odometry {
    /// `f` of the stream's state, waited for without the GIL (a push may be finishing after
    /// Ctrl-C).
    fn with_stream<T: Send>(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&mut Stream) -> T + Send,
    ) -> PyResult<T> {
        py.detach(|| lock(&self.stream).map(|mut s| f(&mut s)))
            .map_err(to_py)
    }
}

impl Drop for Odometry {
    fn drop(&mut self) {
        if let Ok(mut s) = self.stream.lock() {
            if let (Some(engine), Ok(mut slot)) = (s.close(), self.slot.lock()) {
                *slot = Some(engine);
            }
        }
    }
}

/// Error statistics, as evo reports them.
#[pyclass(frozen, module = "posefm.eval")]
struct Stats {
    stats: eval::Stats,
    errors: Vec<f64>,
}

/// The `#[pymethods]` of `Stats`: a getter per statistic of `eval::Stats` (each field named once,
/// with its doc), `errors`, and the repr listing the statistics.
macro_rules! stats_methods {
    ($($(#[doc = $doc:expr])* $field:ident),+) => {
        #[pymethods]
        impl Stats {
            $(
                $(#[doc = $doc])*
                #[getter]
                fn $field(&self) -> f64 {
                    self.stats.$field
                }
            )+
            /// Every error (per pose for ATE, per pair for RPE).
            #[getter]
            fn errors<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
                Array1::from_vec(self.errors.clone()).into_pyarray(py)
            }
            fn __repr__(&self) -> String {
                let s = &self.stats;
                let fields = [$(format!(concat!(stringify!($field), "={}"), s.$field)),+];
                format!("Stats({})", fields.join(", "))
            }
        }
    };
}

stats_methods!(
    rmse,
    mean,
    median,
    max,
    min,
    /// Population standard deviation.
    std
);

impl Stats {
    fn new(stats: eval::Stats, errors: &[f64]) -> Stats {
        Stats {
            stats,
            errors: errors.to_vec(),
        }
    }
}

/// Everything `posefm eval` reports.
#[pyclass(frozen, module = "posefm.eval")]
struct Metrics(eval::Metrics);

#[pymethods]
impl Metrics {
    /// Absolute trajectory error (metres) after alignment.
    #[getter]
    fn ate(&self) -> Stats {
        Stats::new(self.0.ate, &self.0.ate_errors)
    }
    /// Relative pose error, delta 1 frame: translation (metres).
    #[getter]
    fn rpe_trans(&self) -> Stats {
        Stats::new(self.0.rpe_trans, &self.0.rpe_trans_errors)
    }
    /// Relative pose error, delta 1 frame: rotation (degrees).
    #[getter]
    fn rpe_rot_deg(&self) -> Stats {
        Stats::new(self.0.rpe_rot_deg, &self.0.rpe_rot_errors_deg)
    }
    /// Scale of the alignment (1 unless sim3).
    #[getter]
    fn scale(&self) -> f64 {
        self.0.alignment.c
    }
    /// The alignment x -> c R x + t applied to the estimate, as a 4x4 matrix [[c R, t], [0, 1]].
    #[getter]
    fn alignment<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let a = &self.0.alignment;
        Array2::from_shape_fn((4, 4), |(r, c)| match (r, c) {
            (3, 3) => 1.0,
            (3, _) => 0.0,
            (_, 3) => a.t[r],
            _ => a.c * a.r.col(c)[r],
        })
        .into_pyarray(py)
    }
    /// Number of associated poses.
    #[getter]
    fn poses(&self) -> usize {
        self.0.poses
    }
    /// The JSON `posefm eval --json` prints (without the newline).
    fn json(&self) -> String {
        self.0.json(false)
    }
    fn __repr__(&self) -> String {
        format!(
            "Metrics(poses={}, ate_rmse={}, rpe_trans_rmse={}, rpe_rot_rmse_deg={}, scale={})",
            self.0.poses,
            self.0.ate.rmse,
            self.0.rpe_trans.rmse,
            self.0.rpe_rot_deg.rmse,
            self.0.alignment.c
        )
    }
}

const TRAJ_KINDS: &str = "an (n, 4, 4) or (n, 3, 4) array of camera poses, an Odometry stream or a trajectory file (TUM or KITTI)";

/// A trajectory argument and the name errors give it: a file read as `posefm eval` reads it,
/// an Odometry stream, or poses (one per frame, like a KITTI file, unless `stamps` gives
/// their times). A stream is timed by the stamps its frames were pushed with; without them,
/// by the frames' indices where `timed_reference` (as `posefm eval --run` takes
/// trajectory.tum against a TUM reference, trajectory.kitti against a KITTI one).
fn trajectory_arg(
    obj: &Bound<'_, PyAny>,
    name: &str,
    format: Option<TrajFormat>,
    stamps: Option<Vec<f64>>,
    timed_reference: bool,
) -> PyResult<(TrajectoryFile, String)> {
    if let Ok(stream) = obj.cast::<Odometry>() {
        if stamps.is_some() {
            return Err(bad(format!(
                "{name}: an Odometry stream has its own stamps; stamps= is for an array of poses"
            )));
        }
        let (poses, times, pushed) = stream.get().with_stream(obj.py(), |s| {
            let pushed = s.stamps.first().is_some_and(Option::is_some);
            (s.poses(), s.stamps(), pushed)
        })?;
        let timed = pushed || timed_reference;
        let file = TrajectoryFile {
            format: if timed { TrajFormat::Tum } else { TrajFormat::Kitti },
            stamps: timed.then_some(times),
            poses,
        };
        return Ok((file, format!("the {name} stream")));
    }
    let Ok(arr) = obj.cast::<PyUntypedArray>() else {
        if stamps.is_some() {
            return Err(bad(format!(
                "{name}: a file has its own timestamps (or none); stamps= is for an array of poses"
            )));
        }
        let path = obj.extract::<PathBuf>().map_err(|_| {
            bad(format!(
                "{name}: expected {TRAJ_KINDS}, got {}",
                type_name(obj)
            ))
        })?;
        let file = trajectory::read(&path, format).map_err(to_py)?;
        return Ok((file, path.display().to_string()));
    };
    let (shape, v) = float_array(arr, name)?;
    let rows = match shape[..] {
        [n, 4, 4] if n > 0 => 4,
        [n, 3, 4] if n > 0 => 3,
        _ => {
            return Err(bad(format!(
                "{name}: an array of shape {}; expected {TRAJ_KINDS}",
                shape_str(&shape)
            )))
        }
    };
    let poses = v
        .chunks_exact(rows * 4)
        .enumerate()
        .map(|(i, m)| {
            if m.iter().any(|x| !x.is_finite()) {
                return Err(bad(format!("{name}[{i}]: not every value is finite")));
            }
            if rows == 4 && m[12..] != [0.0, 0.0, 0.0, 1.0] {
                return Err(bad(format!(
                    "{name}[{i}]: the last row is {:?}, expected [0, 0, 0, 1]",
                    &m[12..]
                )));
            }
            let at = |r: usize, c: usize| m[r * 4 + c];
            Ok(Pose {
                r: DMat3::from_cols(
                    DVec3::new(at(0, 0), at(1, 0), at(2, 0)),
                    DVec3::new(at(0, 1), at(1, 1), at(2, 1)),
                    DVec3::new(at(0, 2), at(1, 2), at(2, 2)),
                ),
                t: DVec3::new(at(0, 3), at(1, 3), at(2, 3)),
            })
        })
        .collect::<PyResult<Vec<Pose>>>()?;
    if let Some(t) = &stamps {
        if t.len() != poses.len() {
            return Err(bad(format!(
                "stamps: {} times for the {} poses of {name}",
                t.len(),
                poses.len()
            )));
        }
        if let Some(i) = t.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!("stamps[{i}]: not a finite time")));
        }
    }
    let file = TrajectoryFile {
        format: match stamps {
            Some(_) => TrajFormat::Tum,
            None => TrajFormat::Kitti,
        },
        stamps,
        poses,
    };
    Ok((file, format!("the {name} array")))
}

// The default of `max_diff` below, written out so that Python's signature shows it.
const _: () = assert!(posefm::io::association::MAX_DIFF == 0.01);

/// ATE and RPE of `est` against `ref`, as `posefm eval` computes them. `stamps`: the times
/// (seconds) of the poses of an `est` array, for a TUM reference.
#[pyfunction]
#[pyo3(signature = (r#ref, est, align="sim3", max_diff=0.01, format=None, *, stamps=None))]
fn evaluate(
    py: Python<'_>,
    r#ref: &Bound<'_, PyAny>,
    est: &Bound<'_, PyAny>,
    align: &str,
    max_diff: f64,
    format: Option<&str>,
    stamps: Option<Vec<f64>>,
) -> PyResult<Metrics> {
    let align = match align {
        "sim3" => Align::Sim3,
        "se3" => Align::Se3,
        "none" => Align::None,
        other => return Err(bad(format!("align='{other}': expected sim3, se3 or none"))),
    };
    if !(max_diff >= 0.0 && max_diff.is_finite()) {
        return Err(bad(format!(
            "max_diff={max_diff}: must be a non-negative number of seconds"
        )));
    }
    let format = match format {
        None => None,
        Some("tum") => Some(TrajFormat::Tum),
        Some("kitti") => Some(TrajFormat::Kitti),
        Some(other) => {
            return Err(bad(format!(
                "format='{other}': expected tum, kitti or None (detected from the file)"
            )))
        }
    };
    let (reference, r) = trajectory_arg(r#ref, "ref", format, None, false)?;
    let timed = reference.stamps.is_some();
    let (estimate, e) = trajectory_arg(est, "est", format, stamps, timed)?;
    // An array has no timestamps of its own: say how to give them (or leave them out).
    let is_array = |obj: &Bound<'_, PyAny>| obj.cast::<PyUntypedArray>().is_ok();
    match (reference.stamps.is_some(), estimate.stamps.is_some()) {
        (true, false) if is_array(est) => {
            return Err(bad(format!(
                "{r} is TUM, associated by timestamp, but {e} has none: give stamps= (one time in seconds per pose), or the Odometry stream itself (its frames' stamps, else their indices)"
            )))
        }
        (false, true) if is_array(est) => {
            return Err(bad(format!(
                "{r} is KITTI, one pose per frame without timestamps: leave out stamps= to compare {e} pose by pose"
            )))
        }
        (false, true) if is_array(r#ref) => {
            return Err(bad(format!(
                "{e} is TUM, with timestamps, but {r} has none: give the reference as a TUM file"
            )))
        }
        _ => {}
    }
    py.detach(|| eval::evaluate_files(&reference, &estimate, align, max_diff, (&r, &e)))
        .map(Metrics)
        .map_err(to_py)
}

/// The ATE statistics of [`evaluate`].
#[pyfunction]
#[pyo3(signature = (r#ref, est, align="sim3", max_diff=0.01, format=None, *, stamps=None))]
fn ate(
    py: Python<'_>,
    r#ref: &Bound<'_, PyAny>,
    est: &Bound<'_, PyAny>,
    align: &str,
    max_diff: f64,
    format: Option<&str>,
    stamps: Option<Vec<f64>>,
) -> PyResult<Stats> {
    evaluate(py, r#ref, est, align, max_diff, format, stamps).map(|m| m.ate())
}

/// The RPE statistics of [`evaluate`]: (translation in metres, rotation in degrees).
#[pyfunction]
#[pyo3(signature = (r#ref, est, align="sim3", max_diff=0.01, format=None, *, stamps=None))]
fn rpe(
    py: Python<'_>,
    r#ref: &Bound<'_, PyAny>,
    est: &Bound<'_, PyAny>,
    align: &str,
    max_diff: f64,
    format: Option<&str>,
    stamps: Option<Vec<f64>>,
) -> PyResult<(Stats, Stats)> {
    evaluate(py, r#ref, est, align, max_diff, format, stamps)
        .map(|m| (m.rpe_trans(), m.rpe_rot_deg()))
}

/// The pixels (width, height, RGBA8 bytes) the engine uploads for an image argument; for
/// checking array layouts against files without a GPU.
#[pyfunction]
#[pyo3(signature = (img, *, bgr=false))]
fn _frame_rgba<'py>(
    py: Python<'py>,
    img: &Bound<'py, PyAny>,
    bgr: bool,
) -> PyResult<(u32, u32, Bound<'py, PyBytes>)> {
    let image = frame_arg(img, "img", bgr)?.load().map_err(to_py)?;
    Ok((image.width, image.height, PyBytes::new(py, &image.rgba)))
}

#[pymodule]
fn _posefm(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("PosefmError", py.get_type::<PosefmError>())?;
    m.add("InputError", py.get_type::<InputError>())?;
    m.add("GpuError", py.get_type::<GpuError>())?;
    m.add_class::<Engine>()?;
    m.add_class::<Odometry>()?;
    m.add_class::<Motion>()?;
    m.add_class::<Stats>()?;
    m.add_class::<Metrics>()?;
    m.add_function(wrap_pyfunction!(evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(ate, m)?)?;
    m.add_function(wrap_pyfunction!(rpe, m)?)?;
    m.add_function(wrap_pyfunction!(_frame_rgba, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
