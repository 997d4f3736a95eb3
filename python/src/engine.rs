//! `Engine`, `Odometry` and `Motion`: the GPU classes, each call on a worker thread.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3};
use pyo3::prelude::*;

use posefm::engine::FaultPoint;
use posefm::geometry::Frame;
use posefm::gpu::{Context, KernelSet, Options};
use posefm::{
    DeviceRecovery, Error, InitialSamples, Pose, RecoveryPolicy, SamplerConfig, Trajectory, Weights,
};

use crate::convert::{frame_arg, intrinsics_arg, mat6, poses_array};
use crate::{bad, lock, run_detached, to_py};

/// One pair's estimate; arrays in the NED body frame of the network (x forward, y right, z
/// down), as motions.csv and samples.csv; `*_camera` as covariances.csv.
#[pyclass(frozen, module = "posefm")]
pub(crate) struct Motion(posefm::Motion);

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

pub(crate) fn with_engine<T>(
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
pub(crate) struct Engine {
    slot: EngineSlot,
    /// Kept for a stream's recovery from a lost device, which rebuilds from them.
    weights: Arc<Weights>,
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
        let (engine, weights) = run_detached(py, move || {
            config.validate()?;
            let weights = Arc::new(Weights::load(&weights)?);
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
            let engine = posefm::Engine::new(Context::with_options(&options)?, &weights, config)?;
            Ok((engine, weights))
        })?;
        Ok(Engine {
            weights,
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
    /// recover: when the GPU device is lost, rebuild the engine (on the same adapter, else on
    /// fallback_adapter) and go on from the last finished pair, up to max_rebuilds times in a
    /// row, with the motions of an uninterrupted stream; False raises GpuError.
    #[allow(non_snake_case)]
    #[pyo3(signature = (K, *, recover=true, max_rebuilds=3, fallback_adapter=None))]
    fn odometry(
        &self,
        py: Python<'_>,
        K: &Bound<'_, PyAny>,
        recover: bool,
        max_rebuilds: u32,
        fallback_adapter: Option<String>,
    ) -> PyResult<Odometry> {
        let k = intrinsics_arg(K)?;
        // Taken here, not on a worker: an interrupt must not drop the engine on its way.
        let engine = py
            .detach(|| lock(&self.slot).map(|mut slot| slot.take()))
            .map_err(to_py)?
            .ok_or_else(|| bad(STREAMING.into()))?;
        let mut odometry = engine.odometry(k);
        if recover {
            let policy = RecoveryPolicy {
                max_rebuilds,
                fallback_adapter,
            };
            odometry
                .recover(policy, self.weights.clone())
                .map_err(to_py)?;
        }
        Ok(Odometry {
            slot: self.slot.clone(),
            stream: Arc::new(Mutex::new(Stream {
                odometry: Some(odometry),
                closed: None,
                motions: Vec::new(),
                stamps: Vec::new(),
                recovered: Vec::new(),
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

pub(crate) struct Stream {
    odometry: Option<posefm::Odometry>,
    /// The trajectory and frame count when the stream was closed.
    closed: Option<(Trajectory, usize)>,
    motions: Vec<posefm::Motion>,
    /// The `stamp` of each frame pushed: all given, or none.
    pub(crate) stamps: Vec<Option<f64>>,
    /// The recoveries of the stream when it was closed.
    recovered: Vec<DeviceRecovery>,
}

impl Stream {
    /// The frames' times: their stamps, else their indices.
    pub(crate) fn stamps(&mut self) -> Vec<f64> {
        (self.stamps.iter().enumerate())
            .map(|(i, t)| t.unwrap_or(i as f64))
            .collect()
    }

    /// The camera poses of the frames pushed.
    pub(crate) fn poses(&mut self) -> Vec<Pose> {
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
        self.recovered = odometry.recoveries().to_vec();
        Some(odometry.into_engine())
    }
}

/// Streaming odometry (from `Engine.odometry`): one frame at a time; each new frame costs one
/// feature pyramid, one flow decoder and one pose network pass.
#[pyclass(frozen, module = "posefm")]
pub(crate) struct Odometry {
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

    /// The recoveries from a lost GPU device so far (or, once closed, of the whole stream):
    /// (frame, reason, adapter) each, frame the stream's index of the frame whose push lost
    /// the device.
    #[getter]
    fn recoveries(&self, py: Python<'_>) -> PyResult<Vec<(usize, String, String)>> {
        self.with_stream(py, |s| {
            (s.odometry
                .as_ref()
                .map_or(&s.recovered[..], |o| o.recoveries())
                .iter())
            .map(|r| (r.frame, r.reason.clone(), r.adapter.clone()))
            .collect()
        })
    }

    /// Tests only: destroys the real device at the next `times` pushes that reach `at`
    /// ("submit" or "readback").
    fn _inject_device_loss(&self, py: Python<'_>, at: &str, times: u32) -> PyResult<()> {
        let at = match at {
            "submit" => FaultPoint::Submit,
            "readback" => FaultPoint::Readback,
            other => return Err(bad(format!("at='{other}': expected submit or readback"))),
        };
        self.with_stream(py, |s| {
            s.odometry.as_mut().map(|o| o.inject_device_loss(at, times))
        })?;
        Ok(())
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
    pub(crate) fn with_stream<T: Send>(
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
