//! posefm in a browser tab: the page (web/app.js) opens a [`Session`] on the browser's WebGPU
//! with the weights' bytes and the camera, pushes each frame's image bytes and draws every
//! motion it gets back; the outputs are the CLI's files, written by the same library code.
//!
//! Every call that waits for the GPU returns a promise (the web has no blocking wait). The
//! messages of bad input are the library's, so the page says what `posefm run` says.

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::rc::Rc;

use posefm::geometry::Frame;
use posefm::gpu::{Context, Options};
use posefm::io::calib::{self, CameraFile};
use posefm::io::image::{decode_frame, frame_header, size_mismatch, Image};
use posefm::io::outputs::{self, FrameRecord};
use posefm::io::trajectory::tum_string;
use posefm::{Engine, Error, InitialSamples, Motion, Odometry, SamplerConfig, Weights};
use wasm_bindgen::prelude::*;
use web_time::Instant;

#[wasm_bindgen]
extern "C" {
    #[wasm_bindgen(js_namespace = console, js_name = error)]
    fn console_error(message: &str);
}

/// A panic is a bug: its message goes to the console (a wasm panic itself only says
/// "unreachable").
#[wasm_bindgen(start)]
fn start() {
    std::panic::set_hook(Box::new(|info| console_error(&info.to_string())));
}

fn js_error(e: impl std::fmt::Display) -> JsValue {
    JsError::new(&e.to_string()).into()
}

/// The stream: the engine until the first frame gives the camera its size, then the odometry.
/// One lives per session, behind an Rc: boxing the large variants would save nothing.
#[allow(clippy::large_enum_variant)]
enum State {
    Waiting(Engine),
    Streaming(Odometry),
    /// A call failed with the engine in an unknown state (or the device is gone).
    Failed,
}

struct Stream {
    state: State,
    camera: CameraFile,
    /// Each pushed frame's name; frame 0's size.
    names: Vec<String>,
    size: Option<(u32, u32)>,
    motions: Vec<Motion>,
}

/// One run of posefm over a sequence of frames.
#[wasm_bindgen]
pub struct Session {
    stream: Rc<RefCell<Stream>>,
    adapter: String,
    kernels: String,
}

// A push holds the stream's borrow across its awaits on purpose: that borrow is what makes a
// second push, made before the first resolved, fail with a clear error instead of interleaving.
#[allow(clippy::await_holding_refcell_ref)]
#[wasm_bindgen]
impl Session {
    /// Opens the browser's WebGPU adapter and builds the engine.
    /// - `weights`, `weights_name`: the .safetensors file's bytes and its name (for messages).
    /// - `camera`, `camera_name`: `fx,fy,cx,cy[,k1,k2,p1,p2[,k3]]` as `--intrinsics` takes it
    ///   (no name), or the text of a calibration file that `--calib` reads and its name;
    ///   `camera_id` picks a camera of a Kalibr camchain (`--camera`).
    /// - `samples`, `seed`: `--samples` and `--seed`.
    /// - `kernels`: `--kernels` (auto, cpu, gpu, portable); empty is auto.
    // One argument per input of the page, as JS passes them.
    #[allow(clippy::too_many_arguments)]
    pub async fn open(
        weights: Vec<u8>,
        weights_name: String,
        camera: String,
        camera_name: Option<String>,
        camera_id: Option<String>,
        samples: u32,
        seed: u64,
        kernels: String,
    ) -> Result<Session, JsValue> {
        let camera = match &camera_name {
            Some(name) => calib::parse_camera_file(&camera, name, camera_id.as_deref()),
            None => calib::parse_intrinsics_arg(&camera).map(|intrinsics| CameraFile {
                format: calib::CalibFormat::OneLine,
                intrinsics,
                size: None,
            }),
        }
        .map_err(js_error)?;
        let weights_path = Path::new(&weights_name);
        let weights = Weights::parse(&weights, weights_path).map_err(js_error)?;
        weights.check_odometry(weights_path).map_err(js_error)?;
        let config = SamplerConfig {
            samples: samples as usize,
            init: InitialSamples::Seed(seed),
            ..SamplerConfig::default()
        };
        let options = Options::from_vars(|var| match var {
            "POSEFM_KERNELS" => Some(kernels.clone()),
            _ => None,
        })
        .map_err(js_error)?;
        let ctx = Context::open(&options).await.map_err(js_error)?;
        let adapter = ctx.gpu.describe();
        let kernels = ctx.kernels.conv_name().to_string();
        let mut engine = Engine::new(ctx, &weights, config).map_err(js_error)?;
        // GPU timestamps per stage where the browser's adapter has timestamp queries.
        engine.enable_timing();
        Ok(Session {
            stream: Rc::new(RefCell::new(Stream {
                state: State::Waiting(engine),
                camera,
                names: Vec::new(),
                size: None,
                motions: Vec::new(),
            })),
            adapter,
            kernels,
        })
    }

    /// The adapter, as `posefm adapters` names it.
    #[wasm_bindgen(getter)]
    pub fn adapter(&self) -> String {
        self.adapter.clone()
    }

    /// The convolution kernels, as `posefm bench` names them (winograd, subgroup, gemm,
    /// portable).
    #[wasm_bindgen(getter)]
    pub fn kernels(&self) -> String {
        self.kernels.clone()
    }

    /// Pushes the next frame (PNG or JPEG bytes; `name` for messages). Resolves to the motion
    /// from the frame before as JSON (`{"pair":[i,j],"mean":[6],"std":[6],"samples":[[6],..],
    /// "ms":{"decode":..,"upload":..,"submit":..,"readback":..}}`), or null for the first frame:
    /// CPU clock, the readback's including the wait for the GPU's work.
    /// Await each push before the next.
    pub fn push(&self, frame: Vec<u8>, name: String) -> js_sys::Promise {
        let stream = self.stream.clone();
        wasm_bindgen_futures::future_to_promise(async move {
            let mut stream = borrow_mut(&stream)?;
            let index = stream.names.len();
            let start = Instant::now();
            let image = frame_header(&frame, &name, index)
                .and_then(|_| decode_frame(&frame))
                .map_err(|msg| image_error(&name, msg));
            let decode_ms = start.elapsed().as_secs_f64() * 1e3;
            stream.push(image, name, decode_ms).await.map_err(js_error)
        })
    }

    /// [`Session::push`] of RGBA8 pixels, row-major (a video frame drawn on a canvas).
    pub fn push_rgba(
        &self,
        rgba: Vec<u8>,
        width: u32,
        height: u32,
        name: String,
    ) -> js_sys::Promise {
        let stream = self.stream.clone();
        wasm_bindgen_futures::future_to_promise(async move {
            let mut stream = borrow_mut(&stream)?;
            let image = match rgba.len() as u64 == 4 * width as u64 * height as u64
                && width > 0
                && height > 0
            {
                true => Ok(Image {
                    width,
                    height,
                    rgba,
                }),
                false => Err(image_error(
                    &name,
                    format!("{} bytes are not a {width}x{height} RGBA image", rgba.len()),
                )),
            };
            stream.push(image, name, 0.0).await.map_err(js_error)
        })
    }

    /// Every motion so far, as the page's `#result` holds them.
    pub fn motions_json(&self) -> Result<String, JsValue> {
        let stream = self.borrowed()?;
        let motions: Vec<serde_json::Value> = (stream.motions.iter().enumerate())
            .map(|(i, m)| motion_json(i, m))
            .collect();
        Ok(serde_json::Value::Array(motions).to_string())
    }

    /// motions.csv, as `posefm run` writes it for the frames so far.
    pub fn motions_csv(&self) -> Result<String, JsValue> {
        let s = self.borrowed()?;
        Ok(outputs::motions_csv(
            &s.timestamps(),
            &s.frames(),
            &s.motions,
        ))
    }

    /// samples.csv, as `posefm run` writes it.
    pub fn samples_csv(&self) -> Result<String, JsValue> {
        let s = self.borrowed()?;
        Ok(outputs::samples_csv(&s.frames(), &s.motions))
    }

    /// covariances.csv, as `posefm run` writes it.
    pub fn covariances_csv(&self) -> Result<String, JsValue> {
        let s = self.borrowed()?;
        Ok(outputs::covariances_csv(&s.timestamps(), &s.motions))
    }

    /// trajectory.tum, as `posefm run` writes it without a scale (the frame index as time).
    pub fn trajectory_tum(&self) -> Result<String, JsValue> {
        let s = self.borrowed()?;
        Ok(tum_string(&s.timestamps(), &s.poses()))
    }

    /// What trajectory.png draws: every pose's position (camera frame of frame 0, unscaled)
    /// with its 3x3 position covariance, propagated from the motions' as trajectory_cov.csv,
    /// and each pair's translation std; as JSON `{"poses":[{"t":[3],"cov":[[3],[3],[3]]},..],
    /// "pair_std":[..]}`.
    pub fn plot_json(&self) -> Result<String, JsValue> {
        let s = self.borrowed()?;
        let poses = s.poses();
        let means: Vec<[f64; 6]> = s.motions.iter().map(|m| m.mean_in(Frame::Camera)).collect();
        let covs: Vec<_> = s
            .motions
            .iter()
            .map(|m| m.covariance(Frame::Camera))
            .collect();
        let covariances = posefm::uncertainty::propagate(&poses, &means, &covs);
        let poses: Vec<serde_json::Value> = (poses.iter().zip(&covariances))
            .map(|(pose, c)| {
                let cov: [[f64; 3]; 3] = std::array::from_fn(|r| std::array::from_fn(|k| c[r][k]));
                serde_json::json!({ "t": pose.t.to_array(), "cov": cov })
            })
            .collect();
        let pair_std: Vec<f64> = (s.motions.iter())
            .map(|m| (m.std[0].powi(2) + m.std[1].powi(2) + m.std[2].powi(2)).sqrt())
            .collect();
        Ok(serde_json::json!({ "poses": poses, "pair_std": pair_std }).to_string())
    }

    fn borrowed(&self) -> Result<std::cell::Ref<'_, Stream>, JsValue> {
        self.stream
            .try_borrow()
            .map_err(|_| js_error("a frame is still being processed: await each push"))
    }
}

impl Stream {
    /// Pushes a decoded frame (or why it could not be decoded), after checking its size
    /// against frame 0's as `posefm run` checks a folder.
    async fn push(
        &mut self,
        image: posefm::Result<Image>,
        name: String,
        decode_ms: f64,
    ) -> posefm::Result<JsValue> {
        let image = image?;
        let index = self.names.len();
        let dims = (image.width, image.height);
        if let Some(first) = self.size.filter(|first| *first != dims) {
            let msg = size_mismatch(index, dims, 0, &self.names[0], first);
            return Err(image_error(&name, msg));
        }
        let state = std::mem::replace(&mut self.state, State::Failed);
        let mut odometry = match state {
            State::Streaming(odometry) => odometry,
            State::Waiting(engine) => {
                let k = match &self.camera.size {
                    Some(stated) => stated.adapt(self.camera.intrinsics, dims)?,
                    None => self.camera.intrinsics,
                };
                engine.odometry(k)
            }
            State::Failed => {
                return Err(Error::Invalid(
                    "an earlier frame failed: open a new session".into(),
                ))
            }
        };
        let start = Instant::now();
        let motion = odometry.push_async(&image).await;
        let push_ms = start.elapsed().as_secs_f64() * 1e3;
        let motion = motion?;
        let (upload_ms, readback_ms) = odometry.last_cpu_ms();
        // The GPU's own time per stage of this pair (preprocess .. sampler), or null (no
        // timestamp queries). Read after every frame: the first frame's passes are timed too,
        // and the timer holds one submission's.
        let stages = odometry.stage_times_async().await?;
        let gpu_ms = match stages.is_empty() {
            false => serde_json::Value::Object(
                stages
                    .into_iter()
                    .map(|(stage, ms)| (stage, serde_json::json!(ms)))
                    .collect(),
            ),
            true => serde_json::Value::Null,
        };
        self.state = State::Streaming(odometry);
        self.names.push(name);
        self.size = Some(dims);
        Ok(match motion {
            Some(m) => {
                let mut json = motion_json(self.motions.len(), &m);
                // Recording, submitting and the pose math: the push less its upload and readback.
                let submit_ms = (push_ms - upload_ms - readback_ms).max(0.0);
                json["ms"] = serde_json::json!({
                    "decode": decode_ms, "upload": upload_ms, "submit": submit_ms, "readback": readback_ms,
                });
                json["gpu_ms"] = gpu_ms;
                self.motions.push(m);
                JsValue::from_str(&json.to_string())
            }
            None => JsValue::NULL,
        })
    }

    /// The motions composed (camera frame, frame 0 at the origin), as trajectory.tum's.
    fn poses(&self) -> Vec<posefm::Pose> {
        let mut trajectory = posefm::Trajectory::new();
        for m in &self.motions {
            trajectory.push(&m.mean);
        }
        trajectory.camera()
    }

    /// The frame index as time, as `posefm run` times a folder of images.
    fn timestamps(&self) -> Vec<f64> {
        (0..self.names.len()).map(|i| i as f64).collect()
    }

    fn frames(&self) -> Vec<FrameRecord> {
        (self.names.iter().enumerate())
            .map(|(index, name)| FrameRecord {
                index,
                path: PathBuf::from(name),
                message: None,
            })
            .collect()
    }
}

fn image_error(name: &str, msg: String) -> Error {
    Error::Image {
        path: PathBuf::from(name),
        msg,
    }
}

fn borrow_mut(stream: &Rc<RefCell<Stream>>) -> Result<std::cell::RefMut<'_, Stream>, JsValue> {
    stream
        .try_borrow_mut()
        .map_err(|_| js_error("a frame is still being processed: await each push"))
}

fn motion_json(i: usize, m: &Motion) -> serde_json::Value {
    serde_json::json!({
        "pair": [i, i + 1],
        "mean": m.mean,
        "std": m.std,
        "samples": m.samples,
    })
}
