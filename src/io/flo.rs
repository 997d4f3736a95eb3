//! Middlebury .flo files and the standard flow colour coding.

use std::path::Path;

use crate::error::{Error, Result};

/// A 2-channel flow field in pixels, stored CHW (channel 0 = x).
#[derive(Clone, Debug, PartialEq)]
pub struct FlowField {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

const MAGIC: f32 = 202021.25;

impl FlowField {
    /// (u, v) at pixel (x, y).
    pub fn at(&self, x: u32, y: u32) -> (f32, f32) {
        let i = y as usize * self.width as usize + x as usize;
        (self.data[i], self.data[self.pixels() + i])
    }

    /// width x height.
    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Middlebury .flo bytes: "PIEH", width, height, then interleaved (u, v) rows.
    pub fn to_flo(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(12 + 8 * self.pixels());
        out.extend_from_slice(&MAGIC.to_le_bytes());
        out.extend_from_slice(&(self.width as i32).to_le_bytes());
        out.extend_from_slice(&(self.height as i32).to_le_bytes());
        for y in 0..self.height {
            for x in 0..self.width {
                let (u, v) = self.at(x, y);
                out.extend_from_slice(&u.to_le_bytes());
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }

    /// Parses .flo bytes; `path` only names the file in errors.
    pub fn from_flo(bytes: &[u8], path: &Path) -> Result<Self> {
        let bad = |msg: String| Error::Invalid(format!("{}: {msg}", path.display()));
        if bytes.len() < 12 || f32::from_le_bytes(bytes[0..4].try_into().expect("4 bytes")) != MAGIC
        {
            return Err(bad("not a Middlebury .flo file (missing PIEH magic)".into()));
        }
        let w = i32::from_le_bytes(bytes[4..8].try_into().expect("4 bytes"));
        let h = i32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
        if w <= 0 || h <= 0 || w > 100_000 || h > 100_000 {
            return Err(bad(format!("implausible size {w}x{h}")));
        }
        let (w, h) = (w as u32, h as u32);
        // In u64: w * h overflows u32 from 65536 x 65536 on (a crash found by fuzz/fuzz_targets/flo.rs,
        // kept as tests/fixtures/fuzz/flo-crash-65536x65536.flo).
        let n = w as u64 * h as u64;
        let want = 12 + 8 * n;
        if bytes.len() as u64 != want {
            return Err(bad(format!(
                "{} bytes, expected {want} for {w}x{h}",
                bytes.len()
            )));
        }
        let n = n as usize;
        let vals: Vec<f32> = bytes[12..]
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let mut data = vec![0.0; 2 * n];
        for i in 0..n {
            data[i] = vals[2 * i];
            data[n + i] = vals[2 * i + 1];
        }
        Ok(FlowField {
            width: w,
            height: h,
            data,
        })
    }

    /// Colour-coded picture (Baker et al. colour wheel, saturation by magnitude / max magnitude).
    pub fn to_color(&self) -> image::RgbImage {
        let wheel = color_wheel();
        let n = self.pixels();
        let max_rad = (0..n)
            .map(|i| self.data[i].hypot(self.data[n + i]))
            .fold(1e-6f32, f32::max);
        image::RgbImage::from_fn(self.width, self.height, |x, y| {
            let (u, v) = self.at(x, y);
            let (u, v) = (u / max_rad, v / max_rad);
            let rad = u.hypot(v);
            let a = (-v).atan2(-u) / std::f32::consts::PI;
            let fk = (a + 1.0) / 2.0 * (wheel.len() - 1) as f32;
            let k0 = (fk.floor() as usize).min(wheel.len() - 1);
            let k1 = (k0 + 1) % wheel.len();
            let f = fk - k0 as f32;
            let px = std::array::from_fn(|c| {
                let col = ((1.0 - f) * wheel[k0][c] + f * wheel[k1][c]) / 255.0;
                let col = if rad <= 1.0 {
                    1.0 - rad * (1.0 - col)
                } else {
                    col * 0.75
                };
                (255.0 * col).round().clamp(0.0, 255.0) as u8
            });
            image::Rgb(px)
        })
    }
}

fn color_wheel() -> Vec<[f32; 3]> {
    let segments = [
        (15, [255., 0., 0.], [0., 1., 0.]),
        (6, [255., 255., 0.], [-1., 0., 0.]),
        (4, [0., 255., 0.], [0., 0., 1.]),
        (11, [0., 255., 255.], [0., -1., 0.]),
        (13, [0., 0., 255.], [1., 0., 0.]),
        (6, [255., 0., 255.], [0., 0., -1.]),
    ];
    let mut wheel = Vec::new();
    for (n, start, step) in segments {
        for i in 0..n {
            let t = 255.0 * i as f32 / n as f32;
            wheel.push(std::array::from_fn(|c| start[c] + step[c] * t));
        }
    }
    wheel
}
