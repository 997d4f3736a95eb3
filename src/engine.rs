//! The embeddable entry points: load weights once, then run image pairs. One pair is one
//! submission: preprocessing, both feature pyramids and the decoder are recorded into a single
//! compute pass, and only the result is read back.

use crate::error::{Error, Result};
use crate::gpu::{Ctx, Plan};
use crate::io::flo::FlowField;
use crate::io::image::Image;
use crate::model::{FlowBuffers, FlowNet};
use crate::ops::{self, Crop, ImageUpload};
use crate::weights::Weights;

/// Network input size (rows, cols) of the published models.
pub const NET_H: u32 = 448;
pub const NET_W: u32 = 640;
/// The network's flow is in pixels / 20.
pub const FLOW_SCALE: f32 = 20.0;

/// Preprocessing for one input size: two uploads and their dispatches.
struct Prep {
    crop: Crop,
    uploads: [ImageUpload; 2],
    plan: Plan,
}

/// PWC-Net flow on the GPU.
pub struct FlowEngine {
    pub ctx: Ctx,
    net: FlowNet,
    bufs: FlowBuffers,
    plan: Plan,
    prep: Option<Prep>,
}

impl FlowEngine {
    /// Builds the network on `ctx` from validated weights (any variant: all hold `flowNet.*`).
    pub fn new(ctx: Ctx, weights: &Weights) -> Result<Self> {
        let net = FlowNet::new(&ctx, weights)?;
        let bufs = FlowBuffers::new(&ctx, NET_H, NET_W)?;
        let mut plan = Plan::default();
        net.record_pyramid(&ctx, &mut plan, &bufs, 0)?;
        net.record_pyramid(&ctx, &mut plan, &bufs, 1)?;
        net.record_decoder(&ctx, &mut plan, &bufs)?;
        Ok(FlowEngine { ctx, net, bufs, plan, prep: None })
    }

    /// The activation buffers (for tests and for chaining further GPU work).
    pub fn buffers(&self) -> &FlowBuffers {
        &self.bufs
    }

    /// Multiply-accumulates of one forward.
    pub fn macs(&self) -> u64 {
        self.net.macs(NET_H, NET_W)
    }

    /// Runs the network on two images of the same size; returns the crop used and leaves the
    /// flow (flow/20 units) in `buffers().flow`.
    pub fn run(&mut self, img1: &Image, img2: &Image) -> Result<Crop> {
        if (img1.width, img1.height) != (img2.width, img2.height) {
            return Err(Error::Invalid(format!(
                "the two images differ in size: {}x{} and {}x{}",
                img1.width, img1.height, img2.width, img2.height
            )));
        }
        self.prepare(img1.width, img1.height)?;
        let prep = self.prep.as_ref().expect("prepared above");
        prep.uploads[0].write(&self.ctx.gpu, &img1.rgba)?;
        prep.uploads[1].write(&self.ctx.gpu, &img2.rgba)?;
        let gpu = &self.ctx.gpu;
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("flow"), timestamp_writes: None });
            prep.plan.record(&mut pass);
            self.plan.record(&mut pass);
        }
        gpu.queue.submit([enc.finish()]);
        gpu.wait()?;
        Ok(prep.crop)
    }

    /// Flow in pixels of the 448 x 640 crop, at 1/4 resolution (112 x 160).
    pub fn flow(&mut self, img1: &Image, img2: &Image) -> Result<FlowField> {
        self.run(img1, img2)?;
        let f = &self.bufs.flow;
        let data = f.read(&self.ctx.gpu)?.into_iter().map(|v| v * FLOW_SCALE).collect();
        Ok(FlowField { width: f.w, height: f.h, data })
    }

    fn prepare(&mut self, w: u32, h: u32) -> Result<()> {
        if self.prep.as_ref().is_none_or(|p| (p.crop.src_w, p.crop.src_h) != (w, h)) {
            let crop = Crop::new(w, h, NET_W, NET_H)?;
            let uploads = [ImageUpload::new(&self.ctx.gpu, w, h)?, ImageUpload::new(&self.ctx.gpu, w, h)?];
            let mut plan = Plan::default();
            for (i, up) in uploads.iter().enumerate() {
                ops::preprocess(&self.ctx, &mut plan, &format!("preprocess{i}"), up, &crop, &self.bufs.input[i])?;
            }
            self.prep = Some(Prep { crop, uploads, plan });
        }
        Ok(())
    }
}
