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
        let (wheel, max_rad) = (color_wheel(), self.max_radius());
        image::RgbImage::from_fn(self.width, self.height, |x, y| {
            let (u, v) = self.at(x, y);
            image::Rgb(flow_color(&wheel, u / max_rad, v / max_rad))
        })
    }

    /// [`FlowField::to_color`] `factor` times as large (the flow sampled bilinearly between
    /// pixel centres; for the network's 1/4-resolution flow, factor 4 is the size of the
    /// crop), with a legend in the lower right corner: the colour wheel, whose rim is the
    /// largest flow of the picture.
    pub fn to_color_with_legend(&self, factor: u32) -> image::RgbImage {
        let (wheel, max_rad) = (color_wheel(), self.max_radius());
        let (w, h) = (self.width * factor, self.height * factor);
        let radius = (w.min(h) / 10).max(8) as f32;
        let centre = (w as f32 - radius - 6.0, h as f32 - radius - 6.0);
        image::RgbImage::from_fn(w, h, |x, y| {
            let (dx, dy) = (x as f32 + 0.5 - centre.0, y as f32 + 0.5 - centre.1);
            let rim = dx.hypot(dy) - radius;
            let (u, v) = match rim {
                r if r <= 0.0 => (dx / radius, dy / radius),
                // A dark ring around the wheel keeps it apart from the flow.
                r if r <= 2.0 => return image::Rgb([40, 40, 40]),
                _ => {
                    let (u, v) = self.sample(
                        (x as f32 + 0.5) / factor as f32 - 0.5,
                        (y as f32 + 0.5) / factor as f32 - 0.5,
                    );
                    (u / max_rad, v / max_rad)
                }
            };
            image::Rgb(flow_color(&wheel, u, v))
        })
    }

    /// The largest flow length (at least 1e-6, the scale of the colour coding).
    fn max_radius(&self) -> f32 {
        let n = self.pixels();
        (0..n)
            .map(|i| self.data[i].hypot(self.data[n + i]))
            .fold(1e-6f32, f32::max)
    }

    /// (u, v) bilinearly at the point (x, y) in pixel units (pixel centres at integers),
    /// clamped to the edge pixels.
    fn sample(&self, x: f32, y: f32) -> (f32, f32) {
        let clamp = |v: f32, n: u32| v.clamp(0.0, (n - 1) as f32);
        let (x, y) = (clamp(x, self.width), clamp(y, self.height));
        let (x0, y0) = (x.floor() as u32, y.floor() as u32);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let mix =
            |a: (f32, f32), b: (f32, f32), f: f32| (a.0 + (b.0 - a.0) * f, a.1 + (b.1 - a.1) * f);
        let top = mix(self.at(x0, y0), self.at(x1, y0), fx);
        let bottom = mix(self.at(x0, y1), self.at(x1, y1), fx);
        mix(top, bottom, fy)
    }
}

/// The colour of the flow (u, v) in units of the largest flow (Baker et al.: hue the
/// direction, saturation the length; beyond 1 darkened).
fn flow_color(wheel: &[[f32; 3]], u: f32, v: f32) -> [u8; 3] {
    let rad = u.hypot(v);
    let a = (-v).atan2(-u) / std::f32::consts::PI;
    let fk = (a + 1.0) / 2.0 * (wheel.len() - 1) as f32;
    let k0 = (fk.floor() as usize).min(wheel.len() - 1);
    let k1 = (k0 + 1) % wheel.len();
    let f = fk - k0 as f32;
    std::array::from_fn(|c| {
        let col = ((1.0 - f) * wheel[k0][c] + f * wheel[k1][c]) / 255.0;
        let col = if rad <= 1.0 {
            1.0 - rad * (1.0 - col)
        } else {
            col * 0.75
        };
        (255.0 * col).round().clamp(0.0, 255.0) as u8
    })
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The picture at the crop's size: the flow's colours (a constant flow is one colour) and
    /// the legend, whose centre is no flow (white), whose rim to the right is the largest flow
    /// to the right (Middlebury's red) and to the left the largest to the left (cyan-blue).
    #[test]
    fn crop_sized_picture_has_the_flow_colours_and_a_legend() {
        let (w, h) = (160, 112);
        let n = (w * h) as usize;
        let constant = FlowField {
            width: w,
            height: h,
            data: [vec![3.0; n], vec![-1.0; n]].concat(),
        };
        let small = constant.to_color();
        let big = constant.to_color_with_legend(4);
        assert_eq!(big.dimensions(), (640, 448));
        let radius = 44.0;
        let centre = (640.0 - radius - 6.0, 448.0 - radius - 6.0);
        let mut flow_pixels = 0;
        for (x, y, px) in big.enumerate_pixels() {
            let d = (x as f32 + 0.5 - centre.0).hypot(y as f32 + 0.5 - centre.1);
            if d > radius + 2.0 {
                assert_eq!(px, small.get_pixel(x / 4, y / 4), "({x}, {y})");
                flow_pixels += 1;
            }
        }
        assert!(flow_pixels > 640 * 448 * 9 / 10);
        let at = |dx: f32, dy: f32| {
            big.get_pixel((centre.0 + dx) as u32, (centre.1 + dy) as u32)
                .0
        };
        assert!(at(0.0, 0.0).iter().all(|&c| c >= 250), "{:?}", at(0.0, 0.0));
        let right = at(radius - 1.0, 0.0);
        assert!(
            right[0] >= 250 && right[1] < 20 && right[2] < 20,
            "{right:?}"
        );
        let left = at(-radius + 1.0, 0.0);
        assert!(left[0] < 20 && left[1] > 180 && left[2] >= 250, "{left:?}");
        assert_eq!(at(radius + 1.0, 0.0), [40, 40, 40]);
    }

    /// Between pixel centres the flow is sampled bilinearly, at the edges clamped.
    #[test]
    fn bilinear_sample() {
        let f = FlowField {
            width: 2,
            height: 2,
            data: vec![0.0, 1.0, 2.0, 3.0, 0.0, 0.0, 4.0, 4.0],
        };
        assert_eq!(f.sample(0.5, 0.5), (1.5, 2.0));
        assert_eq!(f.sample(-3.0, 0.0), (0.0, 0.0));
        assert_eq!(f.sample(1.0, 1.0), (3.0, 4.0));
    }
}
