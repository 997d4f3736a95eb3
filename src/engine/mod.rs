//! The embeddable entry points. Weights are loaded once into an [`Engine`]; every image pair is
//! then one submission: preprocessing, feature pyramids, flow decoder, FMNet encoder and all
//! m-sample ODE steps are recorded into one command buffer (a compute pass per stage), and only the final samples are
//! read back. [`Odometry`] streams frames through an engine (`odometry.rs`).

mod odometry;
mod recovery;

pub use odometry::Odometry;
#[doc(hidden)]
pub use recovery::FaultPoint;
pub use recovery::{DeviceRecovery, RecoveryPolicy};

use crate::arch::ModelKind;
use crate::error::{Error, Result};
use crate::geometry::Intrinsics;
use crate::geometry::Motion;
use crate::gpu::{map_read, Context, GpuTensor, Kernel, MemoryPlan, Plan, Timer, Workload};
use crate::io::flo::FlowField;
use crate::io::image::Image;
use crate::model::fmnet::{Encoder, EncoderBuffers, Regression, SamplerBuffers, VectorField};
use crate::model::sampler::{motion_from_normalised, InitialSamples, SamplerConfig, X0Generator};
use crate::model::{FlowBuffers, FlowNet};
use crate::ops::preprocess::intrinsics_layer;
use crate::ops::{self, Crop, ImageUpload, LensMap, Undistort};
use crate::weights::Weights;

// std's Instant panics on wasm32-unknown-unknown; web-time's reads the page's clock.
#[cfg(not(target_arch = "wasm32"))]
use std::time::Instant;
#[cfg(target_arch = "wasm32")]
use web_time::Instant;

/// Network input size (rows, cols) of the published models.
pub const NET_H: u32 = 448;
pub const NET_W: u32 = 640;
/// The flow network's output is in pixels / 20.
pub const FLOW_SCALE: f32 = 20.0;

/// Preprocessing for one input image size (and lens, when it undistorts): two upload slots
/// and a plan for each.
struct Prep {
    crop: Crop,
    lens: Option<LensMap>,
    uploads: [ImageUpload; 2],
    plans: [Plan; 2],
}

enum Head {
    FlowMatching(VectorField),
    Regression(Regression),
}

/// FMNet and its plan (encoder + sampler or regression heads).
struct PoseStage {
    encoder: Encoder,
    enc_bufs: EncoderBuffers,
    head: Head,
    sampler: SamplerBuffers,
    encoder_plan: Plan,
    head_plan: Plan,
    /// Two readback buffers: a pipelined stream maps one pair's samples while the next pair's
    /// submission copies into the other.
    readback: [wgpu::Buffer; 2],
}

/// PoseFM (or TartanVO) on the GPU: weights, buffers and plans, built once.
pub struct Engine {
    pub ctx: Context,
    model: ModelKind,
    flow_net: FlowNet,
    flow_bufs: FlowBuffers,
    pyramid_plans: [Plan; 2],
    /// `decoder_plans[first]` decodes with pyramid `first` as the first image.
    decoder_plans: [Plan; 2],
    prep: Option<Prep>,
    pose: Option<PoseStage>,
    config: SamplerConfig,
    x0: X0Generator,
    /// The horizontal field of view (degrees) of the pinhole camera a lens is undone to; None
    /// keeps the lens's focal lengths.
    undistort_fov: Option<f64>,
    /// The crop and network camera of the intrinsics layer in the pose input.
    intrinsics_written: Option<(Crop, Intrinsics)>,
    timer: Option<Timer>,
    /// CPU milliseconds of the last upload (queue writes) and readback (map and copy).
    cpu_ms: (f64, f64),
    /// Tests only: where the device is destroyed next, and how many times more.
    fault: Option<(FaultPoint, u32)>,
    /// The buffers built with the engine, measured before they were allocated.
    memory_plan: MemoryPlan,
}

/// What [`Engine::build`] makes: the flow network, its buffers, the pyramid and decoder plans
/// of each slot order, and the pose stage.
type Built = (
    FlowNet,
    FlowBuffers,
    [Plan; 2],
    [Plan; 2],
    Option<PoseStage>,
);

/// The stages of one submission, each recorded as a compute pass of its own (and timed as such
/// when timing is on): preprocess, pyramid, decoder, encoder, sampler.
pub const STAGES: [&str; 5] = ["preprocess", "pyramid", "decoder", "encoder", "sampler"];

impl Engine {
    /// Builds everything for `weights` on `ctx`. The model kind is detected from the weights:
    /// PoseFM samples the vector field, TartanVO regresses one motion, flow-only weights run
    /// only [`Engine::flow`]. On an adapter whose limits could refuse it (a buffer limit under
    /// 1 GiB, or a test's memory budget: [`MemoryPlan::worth_measuring`]), the engine's
    /// [`MemoryPlan`] is measured and checked before anything is allocated; elsewhere each
    /// buffer is checked against the limits as it is allocated. Every kernel's needs are
    /// checked against the device's limits before its pipeline is built. An allocation that
    /// fails all the same is an [`Error::OutOfMemory`] naming it.
    pub fn new(ctx: Context, weights: &Weights, config: SamplerConfig) -> Result<Self> {
        config.validate()?;
        // The browser has no no-op backend to measure on.
        #[cfg(not(target_arch = "wasm32"))]
        let measured = match MemoryPlan::worth_measuring(&ctx.gpu) {
            true => Some(Self::plan_memory(&ctx, weights, &config)?),
            false => None,
        };
        #[cfg(target_arch = "wasm32")]
        let measured = None;
        let (flow_net, flow_bufs, pyramid_plans, decoder_plans, pose) =
            Self::build(&ctx, weights, &config)?;
        let memory_plan = measured.unwrap_or_else(|| MemoryPlan::allocated(&ctx.gpu));
        let x0 = X0Generator::new(match config.init {
            InitialSamples::Seed(s) => s,
            InitialSamples::Given(_) => 0,
        });
        let engine = Engine {
            ctx,
            model: weights.model,
            flow_net,
            flow_bufs,
            pyramid_plans,
            decoder_plans,
            prep: None,
            pose,
            config,
            x0,
            undistort_fov: None,
            intrinsics_written: None,
            timer: None,
            cpu_ms: (0.0, 0.0),
            fault: None,
            memory_plan,
        };
        // An allocation that failed (out of memory, over a limit) is told here, by its name.
        engine.ctx.gpu.check()?;
        Ok(engine)
    }

    /// The buffers an engine of `weights` would allocate on `ctx`, measured on the device's
    /// no-op twin and checked against its buffer limit and memory budget; `ctx`'s device
    /// allocates nothing. [`Engine::new`] starts with it.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn plan_memory(
        ctx: &Context,
        weights: &Weights,
        config: &SamplerConfig,
    ) -> Result<MemoryPlan> {
        let plan = MemoryPlan::measure(ctx, |twin| Self::build(twin, weights, config))?;
        plan.check(&ctx.gpu)?;
        Ok(plan)
    }

    /// The layers, buffers and plans of `weights` on `ctx`: what [`Engine::new`] builds, and
    /// what [`MemoryPlan::measure`] builds on the no-op twin.
    fn build(ctx: &Context, weights: &Weights, config: &SamplerConfig) -> Result<Built> {
        let flow_net = FlowNet::new(ctx, weights, NET_H, NET_W)?;
        let flow_bufs = FlowBuffers::new(ctx, &flow_net)?;
        let mut pyramid_plans = [Plan::default(), Plan::default()];
        let mut decoder_plans = [Plan::default(), Plan::default()];
        for i in 0..2 {
            flow_net.record_pyramid(ctx, &mut pyramid_plans[i], &flow_bufs, i)?;
            flow_net.record_decoder(ctx, &mut decoder_plans[i], &flow_bufs, i)?;
        }
        let pose = Self::build_pose(ctx, weights, config, &flow_bufs)?;
        Ok((flow_net, flow_bufs, pyramid_plans, decoder_plans, pose))
    }

    fn build_pose(
        ctx: &Context,
        weights: &Weights,
        config: &SamplerConfig,
        flow_bufs: &FlowBuffers,
    ) -> Result<Option<PoseStage>> {
        let (prefix, head, m) = match weights.model {
            ModelKind::FlowOnly => return Ok(None),
            ModelKind::PoseFm => (
                "poseNet",
                Head::FlowMatching(VectorField::new(ctx, weights)?),
                config.samples as u32,
            ),
            ModelKind::TartanVo => (
                "flowPoseNet",
                Head::Regression(Regression::new(ctx, weights)?),
                1,
            ),
        };
        let pose_input = flow_bufs.pose_input.clone();
        let encoder = Encoder::new(ctx, weights, prefix, &pose_input)?;
        let enc_bufs = EncoderBuffers::new(ctx, pose_input, &encoder)?;
        let sampler = SamplerBuffers::new(ctx, m)?;
        let mut encoder_plan = Plan::default();
        encoder.record(ctx, &mut encoder_plan, &enc_bufs)?;
        let mut head_plan = Plan::default();
        match &head {
            Head::FlowMatching(vf) => vf.record_sampler(
                ctx,
                &mut head_plan,
                enc_bufs.features(),
                &sampler,
                config.num_t,
            )?,
            Head::Regression(r) => r.record(ctx, &mut head_plan, enc_bufs.features(), &sampler)?,
        }
        let readback = [0, 1].map(|_| {
            ctx.gpu.buffer(&wgpu::BufferDescriptor {
                label: Some("samples readback"),
                size: 24 * m as u64,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        });
        Ok(Some(PoseStage {
            encoder,
            enc_bufs,
            head,
            sampler,
            encoder_plan,
            head_plan,
            readback,
        }))
    }

    /// The long-lived buffers built with the engine (label, bytes), as measured before any was
    /// allocated. The preprocessing of an input size (two image uploads, a lens map) is
    /// allocated when the first frame of that size arrives, and is not in it.
    pub fn memory_plan(&self) -> &MemoryPlan {
        &self.memory_plan
    }

    pub fn model(&self) -> ModelKind {
        self.model
    }

    pub fn config(&self) -> &SamplerConfig {
        &self.config
    }

    /// The flow network's activation buffers (for tests and for chaining further GPU work).
    pub fn flow_buffers(&self) -> &FlowBuffers {
        &self.flow_bufs
    }

    /// The encoder's flattened features after the last run (PoseFM and TartanVO).
    pub fn features(&self) -> Option<&GpuTensor> {
        self.pose.as_ref().map(|p| p.enc_bufs.features())
    }

    /// Multiply-accumulates of one image's feature pyramid.
    pub fn pyramid_macs(&self) -> u64 {
        self.flow_net.pyramid_macs()
    }

    /// Multiply-accumulates per pair: (flow network with both pyramids, encoder, sampler or heads).
    pub fn macs(&self) -> (u64, u64, u64) {
        let flow = self.flow_net.macs();
        let Some(p) = &self.pose else {
            return (flow, 0, 0);
        };
        let head = match &p.head {
            Head::FlowMatching(vf) => vf.macs(p.sampler.m, self.config.num_t),
            Head::Regression(_) => 1536 * 256 + 64 * 128,
        };
        (flow, p.encoder.macs(), head)
    }

    /// Flow in pixels of the 448 x 640 crop, at 1/4 resolution (112 x 160).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn flow(&mut self, img1: &Image, img2: &Image) -> Result<FlowField> {
        pollster::block_on(self.flow_async(img1, img2))
    }

    /// [`Engine::flow`] without blocking.
    pub async fn flow_async(&mut self, img1: &Image, img2: &Image) -> Result<FlowField> {
        self.upload_pair(img1, img2, None)?;
        self.submit(&[0, 1], Some(0), false)?;
        self.last_flow_async().await
    }

    /// Starts the seeded x0 stream where a run from the first frame would be at `pair`: a run of
    /// part of a sequence (`--frames START:END`, a chunk) then draws the whole run's samples for
    /// its pairs, and chunks join bit for bit. No effect with given x0.
    pub fn start_at_pair(&mut self, pair: usize) {
        if let InitialSamples::Seed(seed) = self.config.init {
            self.x0 = X0Generator::after(seed, (pair * self.config.samples) as u64);
        }
    }

    /// The flow of the last pair run (pixels of the 448 x 640 crop), e.g. for `--save-flow`.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn last_flow(&self) -> Result<FlowField> {
        pollster::block_on(self.last_flow_async())
    }

    /// [`Engine::last_flow`] without blocking.
    pub async fn last_flow_async(&self) -> Result<FlowField> {
        self.alive()?;
        let f = &self.flow_bufs.flow;
        let data = self
            .note_loss(f.read_async(&self.ctx.gpu).await)?
            .into_iter()
            .map(|v| v * FLOW_SCALE)
            .collect();
        Ok(FlowField {
            width: f.w,
            height: f.h,
            data,
        })
    }

    /// The motion from `img1` to `img2` (same size), with intrinsics of the original images.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn estimate(&mut self, img1: &Image, img2: &Image, k: &Intrinsics) -> Result<Motion> {
        pollster::block_on(self.estimate_async(img1, img2, k))
    }

    /// [`Engine::estimate`] without blocking: awaits the GPU (on the web, the browser's event
    /// loop runs meanwhile).
    pub async fn estimate_async(
        &mut self,
        img1: &Image,
        img2: &Image,
        k: &Intrinsics,
    ) -> Result<Motion> {
        let crop = self.upload_pair(img1, img2, Some(k))?;
        self.prepare_pose(&crop, k)?;
        self.submit(&[0, 1], Some(0), true)?;
        self.read_motion().await
    }

    /// The motion from a given flow (2 x 112 x 160, flow/20 units, channel 0 = x, e.g. from
    /// another flow estimator) of images of `image_size` (w, h), skipping PWC-Net.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn estimate_from_flow(
        &mut self,
        flow: &[f32],
        image_size: (u32, u32),
        k: &Intrinsics,
    ) -> Result<Motion> {
        pollster::block_on(self.estimate_from_flow_async(flow, image_size, k))
    }

    /// [`Engine::estimate_from_flow`] without blocking.
    pub async fn estimate_from_flow_async(
        &mut self,
        flow: &[f32],
        image_size: (u32, u32),
        k: &Intrinsics,
    ) -> Result<Motion> {
        let crop = Crop::new(image_size.0, image_size.1, NET_W, NET_H)?;
        self.flow_bufs
            .flow
            .write(&self.ctx.gpu, flow)
            .map_err(|e| Error::Invalid(format!("flow: {e} (expected 2x112x160)")))?;
        self.prepare_pose(&crop, k)?;
        self.submit(&[], None, true)?;
        self.read_motion().await
    }

    /// Every dispatch one frame of a stream of `w x h` images records (preprocessing, one
    /// pyramid, decoder, encoder, sampler or heads), with its workload: what `posefm bench
    /// --plan` prices. Builds the preprocessing for that size (undistorting through `camera`'s
    /// lens, when it has one); runs nothing.
    pub fn stream_dispatches(
        &mut self,
        w: u32,
        h: u32,
        camera: Option<&Intrinsics>,
    ) -> Result<Vec<(String, Workload)>> {
        self.prepare(w, h, camera)?;
        let mut plans: Vec<&Plan> = Vec::new();
        if let Some(prep) = &self.prep {
            plans.push(&prep.plans[0]);
        }
        plans.extend([&self.pyramid_plans[0], &self.decoder_plans[0]]);
        if let Some(p) = &self.pose {
            plans.extend([&p.encoder_plan, &p.head_plan]);
        }
        Ok(plans
            .into_iter()
            .flat_map(|p| p.dispatches().map(|(l, w)| (l.to_string(), *w)))
            .collect())
    }

    /// Runs the last prepared pair again with every dispatch timed on its own: (label, kernel,
    /// ms). For finding slow kernels; serialised passes make the total larger than a real run.
    pub fn profile(&self) -> Result<Vec<(String, Kernel, f64)>> {
        let gpu = &self.ctx.gpu;
        let mut out = Vec::new();
        if let Some(prep) = &self.prep {
            for i in 0..2 {
                out.extend(prep.plans[i].profile(gpu)?);
                out.extend(self.pyramid_plans[i].profile(gpu)?);
            }
        }
        out.extend(self.decoder_plans[0].profile(gpu)?);
        if let Some(p) = &self.pose {
            out.extend(p.encoder_plan.profile(gpu)?);
            out.extend(p.head_plan.profile(gpu)?);
        }
        Ok(out)
    }

    /// Undoes lens models to a pinhole camera with this horizontal field of view in degrees
    /// (None: the lens's own focal lengths and centre), see [`Undistort::new`]; the network's
    /// intrinsics are then those of that camera.
    pub fn set_undistort_fov(&mut self, fov_deg: Option<f64>) {
        self.undistort_fov = fov_deg;
    }

    /// Starts a stream: frames go one at a time into [`Odometry::push`].
    pub fn odometry(self, k: Intrinsics) -> Odometry {
        Odometry::new(self, k)
    }

    /// Fails when the device was lost (a lost device never comes back).
    fn alive(&self) -> Result<()> {
        match self.ctx.gpu.lost() {
            Some(why) => Err(lost_error(&why)),
            None => Ok(()),
        }
    }

    /// `r`, or the device's loss when it failed because the device is gone: told by wgpu's
    /// device-lost callback, whatever error the failed call itself reported.
    fn note_loss<T>(&self, r: Result<T>) -> Result<T> {
        match r {
            Err(e) => match self.ctx.gpu.lost_after_failure() {
                Some(why) => Err(lost_error(&why)),
                None => Err(e),
            },
            ok => ok,
        }
    }

    /// Tests: destroys the device when the one-shot fault of `at` is due.
    fn fault_due(&mut self, at: FaultPoint) {
        if let Some((point, times)) = &mut self.fault {
            if *point == at && *times > 0 {
                *times -= 1;
                self.ctx.gpu.destroy();
            }
        }
    }

    fn upload_pair(
        &mut self,
        img1: &Image,
        img2: &Image,
        camera: Option<&Intrinsics>,
    ) -> Result<Crop> {
        if (img1.width, img1.height) != (img2.width, img2.height) {
            return Err(Error::Invalid(format!(
                "the two images differ in size: {}x{} and {}x{}",
                img1.width, img1.height, img2.width, img2.height
            )));
        }
        let crop = self.prepare(img1.width, img1.height, camera)?;
        self.upload(0, img1)?;
        self.upload(1, img2)?;
        Ok(crop)
    }

    /// Builds (or keeps) the preprocessing for `w x h` images, undistorting with `camera` when
    /// it has distortion coefficients; returns its crop.
    fn prepare(&mut self, w: u32, h: u32, camera: Option<&Intrinsics>) -> Result<Crop> {
        self.alive()?;
        let undistort = match camera {
            Some(k) => Undistort::new(k, w, self.undistort_fov)?,
            None => None,
        };
        // The upload buffer holds the image as RGBA8; say so plainly when it cannot exist.
        let bytes = 4 * w as u64 * h as u64;
        let limit = self
            .ctx
            .gpu
            .limits
            .max_storage_buffer_binding_size
            .min(self.ctx.gpu.limits.max_buffer_size);
        if bytes > limit {
            return Err(Error::Invalid(format!(
                "image {w}x{h} needs {bytes} bytes on the GPU (RGBA8), over the adapter's limit of {limit} bytes per storage buffer ({}); downscale the images",
                self.ctx.gpu.info.name
            )));
        }
        if self.prep.as_ref().is_none_or(|p| {
            (p.crop.src_w, p.crop.src_h) != (w, h)
                || p.lens.as_ref().map(|m| m.undistort) != undistort
        }) {
            let crop = Crop::new(w, h, NET_W, NET_H)?;
            let lens = undistort.map(|u| LensMap::new(&self.ctx.gpu, &u, &crop));
            let uploads = [
                ImageUpload::new(&self.ctx.gpu, w, h)?,
                ImageUpload::new(&self.ctx.gpu, w, h)?,
            ];
            let mut plans = [Plan::default(), Plan::default()];
            for i in 0..2 {
                ops::preprocess(
                    &self.ctx,
                    &mut plans[i],
                    &format!("preprocess{i}"),
                    &uploads[i],
                    &crop,
                    lens.as_ref(),
                    &self.flow_bufs.input[i],
                )?;
            }
            self.prep = Some(Prep {
                crop,
                lens,
                uploads,
                plans,
            });
        }
        Ok(self.prep.as_ref().expect("prepared above").crop)
    }

    fn upload(&mut self, slot: usize, img: &Image) -> Result<()> {
        let t0 = Instant::now();
        let prep = self
            .prep
            .as_ref()
            .ok_or_else(|| Error::Invalid("no image size prepared".into()))?;
        prep.uploads[slot].write(&self.ctx.gpu, &img.rgba)?;
        self.cpu_ms.0 = t0.elapsed().as_secs_f64() * 1e3;
        Ok(())
    }

    /// Writes the intrinsics layer (when it changed; of the undistorted camera when a lens is
    /// undone) and this pair's x0.
    fn prepare_pose(&mut self, crop: &Crop, k: &Intrinsics) -> Result<()> {
        let Some(pose) = &self.pose else {
            return Err(Error::Invalid(
                "these weights hold only flowNet.*: no pose network to run".into(),
            ));
        };
        let k = Undistort::network_camera(k, crop.src_w, self.undistort_fov)?;
        if self.intrinsics_written != Some((*crop, k)) {
            let layer = intrinsics_layer(
                crop,
                &k,
                self.flow_bufs.pose_input.h,
                self.flow_bufs.pose_input.w,
            );
            self.flow_bufs
                .pose_input
                .channels(2, 2)
                .write(&self.ctx.gpu, &layer)?;
            self.intrinsics_written = Some((*crop, k));
        }
        if let Head::FlowMatching(_) = pose.head {
            let x0 = match &self.config.init {
                InitialSamples::Given(x0) => x0.clone(),
                InitialSamples::Seed(_) => self.x0.samples(self.config.samples),
            };
            let flat: Vec<f32> = x0.iter().flatten().copied().collect();
            self.ctx
                .gpu
                .queue
                .write_buffer(&pose.sampler.state, 0, bytemuck::cast_slice(&flat));
        }
        Ok(())
    }

    /// Times every stage of the following submissions with GPU timestamps, where the adapter
    /// has them; returns whether it does.
    pub fn enable_timing(&mut self) -> bool {
        if self.timer.is_none() {
            self.timer = Timer::new(&self.ctx.gpu, STAGES.len() as u32);
        }
        self.timer.is_some()
    }

    /// GPU milliseconds per stage of the last submission (empty without timing).
    pub fn stage_times(&mut self) -> Result<Vec<(String, f64)>> {
        pollster::block_on(self.stage_times_async())
    }

    /// [`Engine::stage_times`] without blocking.
    pub async fn stage_times_async(&mut self) -> Result<Vec<(String, f64)>> {
        match &mut self.timer {
            Some(t) => t.read_async(&self.ctx.gpu).await,
            None => Ok(Vec::new()),
        }
    }

    /// One submission, waited for: preprocessing and pyramids of `slots`, the decoder (if
    /// `first` is given), FMNet (if `pose`), and the copy of the samples to readback buffer 0.
    fn submit(&mut self, slots: &[usize], first: Option<usize>, pose: bool) -> Result<()> {
        self.alive()?;
        let r = self
            .submit_inner(slots, first, pose, 0, true)
            .and_then(|_| self.ctx.gpu.wait());
        self.note_loss(r)
    }

    /// [`Engine::submit`] without waiting and without timestamps, the samples copied to
    /// readback buffer `readback`: returns the submission to wait for.
    fn submit_pipelined(
        &mut self,
        slots: &[usize],
        first: Option<usize>,
        readback: usize,
    ) -> Result<wgpu::SubmissionIndex> {
        self.alive()?;
        let r = self.submit_inner(slots, first, true, readback, false);
        self.note_loss(r)
    }

    fn submit_inner(
        &mut self,
        slots: &[usize],
        first: Option<usize>,
        pose: bool,
        readback: usize,
        timed: bool,
    ) -> Result<wgpu::SubmissionIndex> {
        self.fault_due(FaultPoint::Submit);
        let prep = match (slots.is_empty(), &self.prep) {
            (true, _) => None,
            (false, Some(p)) => Some(p),
            (false, None) => return Err(Error::Invalid("no image uploaded".into())),
        };
        let pose = if pose { self.pose.as_ref() } else { None };
        let stages: [Vec<&Plan>; 5] = [
            prep.map(|p| slots.iter().map(|&s| &p.plans[s]).collect())
                .unwrap_or_default(),
            slots.iter().map(|&s| &self.pyramid_plans[s]).collect(),
            first
                .map(|f| vec![&self.decoder_plans[f]])
                .unwrap_or_default(),
            pose.map(|p| vec![&p.encoder_plan]).unwrap_or_default(),
            pose.map(|p| vec![&p.head_plan]).unwrap_or_default(),
        ];
        let gpu = &self.ctx.gpu;
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        for (name, plans) in STAGES.iter().zip(&stages) {
            if plans.is_empty() {
                continue;
            }
            let timer = self.timer.as_mut().filter(|_| timed);
            let timestamp_writes = timer.and_then(|t| t.pass(name));
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(name),
                timestamp_writes,
            });
            for plan in plans {
                plan.record(&mut pass);
            }
        }
        if let Some(t) = self.timer.as_ref().filter(|_| timed) {
            t.resolve(&mut enc);
        }
        if let Some(p) = pose {
            let rb = &p.readback[readback];
            enc.copy_buffer_to_buffer(&p.sampler.state, 0, rb, 0, rb.size());
        }
        Ok(gpu.queue.submit([enc.finish()]))
    }

    /// The samples in readback buffer 0 (after [`Engine::submit`]).
    async fn read_motion(&mut self) -> Result<Motion> {
        self.read_motion_from(0, None).await
    }

    /// The samples in readback buffer `readback` once submission `after` is done (None: all).
    async fn read_motion_from(
        &mut self,
        readback: usize,
        after: Option<wgpu::SubmissionIndex>,
    ) -> Result<Motion> {
        self.alive()?;
        self.fault_due(FaultPoint::Readback);
        let t0 = Instant::now();
        let motion = self.map_samples(readback, after).await;
        let motion = self.note_loss(motion);
        self.cpu_ms.1 = t0.elapsed().as_secs_f64() * 1e3;
        motion
    }

    async fn map_samples(
        &self,
        readback: usize,
        after: Option<wgpu::SubmissionIndex>,
    ) -> Result<Motion> {
        let p = self
            .pose
            .as_ref()
            .ok_or_else(|| Error::Invalid("no pose network".into()))?;
        let rb = &p.readback[readback];
        map_read(&self.ctx.gpu, rb.slice(..), after).await?;
        let raw: Vec<[f32; 6]> = {
            let view = rb
                .slice(..)
                .get_mapped_range()
                .map_err(|e| Error::Gpu(format!("readback mapping failed: {e}")))?;
            bytemuck::cast_slice::<u8, f32>(&view)
                .chunks_exact(6)
                .map(|c| [c[0], c[1], c[2], c[3], c[4], c[5]])
                .collect()
        };
        rb.unmap();
        if let Some(i) = raw.iter().position(|s| s.iter().any(|v| !v.is_finite())) {
            return Err(Error::Gpu(format!(
                "sample {i} is not finite: {:?}",
                raw[i]
            )));
        }
        Ok(motion_from_normalised(&raw))
    }
}

/// The error of a lost device, with what to do about it.
fn lost_error(why: &str) -> Error {
    Error::DeviceLost(format!(
        "{why}; the device never comes back: build a new Context and Engine, or stream with Odometry::recover"
    ))
}
