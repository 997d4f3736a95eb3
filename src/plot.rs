//! `trajectory.png`: a top view of the estimate and the ground truth with axes, a legend and the
//! uncertainty (1-sigma position ellipses of the covariance propagated from the per-pair
//! covariances, trajectory_cov.csv), and below it the per-pair translation standard deviation.
//! And the reliability diagram of `posefm eval --plot`. Text uses a built-in 5x7 bitmap font.

use glam::{DMat3, DVec3};
use image::{Rgb, RgbImage};

use crate::error::{Error, Result};

const W: u32 = 1000;
const H: u32 = 1000;
const WHITE: [u8; 3] = [255, 255, 255];
const INK: [u8; 3] = [30, 30, 30];
const GRID: [u8; 3] = [225, 225, 225];
const GT_COLOR: [u8; 3] = [40, 40, 40];
const EST_COLOR: [u8; 3] = [31, 119, 180];
const SIGMA_COLOR: [u8; 3] = [255, 127, 14];

/// What the plot shows; positions and covariances are 3-D (camera frame, metres), the view
/// drops the axis along which the trajectory varies least.
pub struct PlotInput<'a> {
    pub title: String,
    pub ground_truth: Option<&'a [DVec3]>,
    pub estimate: &'a [DVec3],
    /// Label of the estimate in the legend.
    pub estimate_label: String,
    /// Position covariance at each estimated pose (same frame as `estimate`).
    pub covariances: &'a [DMat3],
    /// Per-pair translation standard deviation (norm of the per-axis std).
    pub pair_std: &'a [f64],
    /// Unit of positions and `pair_std` for the axis labels.
    pub unit: String,
    /// An extra line under the title (e.g. the ATE).
    pub note: Option<String>,
}

/// Renders the plot as PNG bytes.
pub fn trajectory_png(input: &PlotInput) -> Result<Vec<u8>> {
    encode(&render(input), "trajectory plot")
}

fn encode(img: &RgbImage, what: &str) -> Result<Vec<u8>> {
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| Error::Invalid(format!("cannot encode the {what}: {e}")))?;
    Ok(bytes)
}

/// A reliability diagram: observed against nominal probability, one curve per entry, with the
/// diagonal a calibrated estimator follows.
pub struct ReliabilityInput<'a> {
    pub title: String,
    pub note: Option<String>,
    /// The nominal probabilities (x).
    pub nominal: &'a [f64],
    /// Label and observed probability at each nominal one.
    pub curves: Vec<(String, Vec<f64>)>,
}

const CURVE_COLORS: [[u8; 3]; 3] = [EST_COLOR, SIGMA_COLOR, [44, 160, 44]];

/// Renders the reliability diagram as PNG bytes.
pub fn reliability_png(input: &ReliabilityInput) -> Result<Vec<u8>> {
    let mut c = Canvas::with_heading(&input.title, input.note.as_deref());
    let panel = Rect {
        x0: 130.0,
        y0: 110.0,
        x1: 910.0,
        y1: 890.0,
    };
    let unit = Bounds {
        x0: 0.0,
        y0: 0.0,
        x1: 1.0,
        y1: 1.0,
    };
    let map = Map::stretch(unit, panel);
    c.axes(
        &map,
        panel,
        "nominal probability of the chi-square region",
        "observed fraction of pairs",
        false,
    );
    let diagonal = [[0.0, 0.0], [1.0, 1.0]];
    c.polyline(&map, &diagonal, GT_COLOR, 1.5, 0.6);
    let mut entries = vec![("calibrated".to_string(), GT_COLOR)];
    for ((label, observed), color) in input.curves.iter().zip(CURVE_COLORS.iter().cycle()) {
        let pts: Vec<[f64; 2]> = input
            .nominal
            .iter()
            .zip(observed)
            .map(|(x, y)| [*x, *y])
            .collect();
        c.polyline(&map, &pts, *color, 2.0, 1.0);
        for p in &pts {
            let (x, y) = map.to_px(*p);
            c.disc(x, y, 4.0, *color);
        }
        entries.push((label.clone(), *color));
    }
    let (lx, ly) = (panel.x0 + 10.0, panel.y0 + 10.0);
    let lw = entries
        .iter()
        .map(|e| e.0.len() as f64 * 12.0)
        .fold(0.0, f64::max)
        + 60.0;
    let lh = 12.0 + 22.0 * entries.len() as f64;
    c.fill_rect(lx, ly, lx + lw, ly + lh, WHITE, 0.85);
    c.rect(lx, ly, lx + lw, ly + lh, [160, 160, 160]);
    for (i, (label, color)) in entries.iter().enumerate() {
        let y = ly + 17.0 + 22.0 * i as f64;
        c.segment((lx + 10.0, y), (lx + 40.0, y), *color, 2.0, 1.0);
        c.text(label, (lx + 50.0) as i32, (y - 7.0) as i32, 2, INK);
    }
    encode(&c.img, "reliability diagram")
}

/// The two coordinate axes to show: all but the one of least spread (of the ground truth when
/// there is one).
fn view_axes(points: &[DVec3]) -> (usize, usize) {
    let spread = |k: usize| {
        let (lo, hi) = points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p[k]), hi.max(p[k]))
            });
        hi - lo
    };
    let s = [spread(0), spread(1), spread(2)];
    // Ties (e.g. a straight line) prefer dropping y: the camera frame's down axis.
    let drop = [1usize, 0, 2]
        .into_iter()
        .min_by(|&a, &b| s[a].total_cmp(&s[b]))
        .unwrap_or(1);
    match drop {
        0 => (2, 1),
        1 => (0, 2),
        _ => (0, 1),
    }
}

pub fn render(input: &PlotInput) -> RgbImage {
    let mut c = Canvas::with_heading(&input.title, input.note.as_deref());
    let basis: Vec<DVec3> = input
        .ground_truth
        .filter(|g| !g.is_empty())
        .unwrap_or(input.estimate)
        .to_vec();
    let (ax, ay) = view_axes(&basis);
    let names = ["x", "y", "z"];
    let proj = |p: &DVec3| [p[ax], p[ay]];
    let gt: Vec<[f64; 2]> = input.ground_truth.unwrap_or(&[]).iter().map(proj).collect();
    let est: Vec<[f64; 2]> = input.estimate.iter().map(proj).collect();
    let ellipses: Vec<([f64; 2], [[f64; 2]; 2])> = input
        .estimate
        .iter()
        .zip(input.covariances)
        .map(|(p, s)| {
            (
                proj(p),
                [
                    [s.col(ax)[ax], s.col(ay)[ax]],
                    [s.col(ax)[ay], s.col(ay)[ay]],
                ],
            )
        })
        .filter(|(_, s)| s.iter().flatten().all(|v| v.is_finite()))
        .collect();

    // Main panel: the top view, equal scale on both axes.
    let panel = Rect {
        x0: 90.0,
        y0: 90.0,
        x1: 970.0,
        y1: 700.0,
    };
    let mut pts: Vec<[f64; 2]> = gt.iter().chain(&est).copied().collect();
    for (m, s) in &ellipses {
        // Keep ellipses in view unless they dwarf the trajectory.
        let r = (s[0][0].max(s[1][1])).sqrt();
        if r.is_finite() {
            pts.push([m[0] + r, m[1] + r]);
            pts.push([m[0] - r, m[1] - r]);
        }
    }
    let traj_bounds = Bounds::of(gt.iter().chain(&est).copied());
    let mut b = Bounds::of(pts.iter().copied());
    if b.span_x() > 3.0 * traj_bounds.span_x().max(traj_bounds.span_y())
        || b.span_y() > 3.0 * traj_bounds.span_x().max(traj_bounds.span_y())
    {
        b = traj_bounds;
    }
    let map = Map::equal(b.padded(0.05), panel);
    c.axes(
        &map,
        panel,
        &format!("{} [{}]", names[ax], input.unit),
        &format!("{} [{}]", names[ay], input.unit),
        false,
    );
    let stride = (ellipses.len() / 40).max(1);
    for (i, (m, s)) in ellipses.iter().enumerate() {
        if i % stride == 0 || i + 1 == ellipses.len() {
            c.ellipse(&map, *m, *s, SIGMA_COLOR, 0.8);
        }
    }
    if gt.len() > 1 {
        c.polyline(&map, &gt, GT_COLOR, 2.0, 1.0);
    }
    c.polyline(&map, &est, EST_COLOR, 2.0, 1.0);
    if let Some(p) = est.first() {
        let (x, y) = map.to_px(*p);
        c.disc(x, y, 4.0, EST_COLOR);
    }
    // Legend.
    let mut entries = Vec::new();
    if !gt.is_empty() {
        entries.push(("ground truth".to_string(), GT_COLOR, false));
    }
    entries.push((input.estimate_label.clone(), EST_COLOR, false));
    if !ellipses.is_empty() {
        entries.push((
            "1-sigma position (propagated per-pair covariance)".to_string(),
            SIGMA_COLOR,
            true,
        ));
    }
    let lw = entries
        .iter()
        .map(|e| e.0.len() as f64 * 12.0)
        .fold(0.0, f64::max)
        + 60.0;
    let (lx, ly) = (panel.x0 + 10.0, panel.y0 + 10.0);
    c.fill_rect(
        lx,
        ly,
        lx + lw,
        ly + 12.0 + 22.0 * entries.len() as f64,
        WHITE,
        0.85,
    );
    c.rect(
        lx,
        ly,
        lx + lw,
        ly + 12.0 + 22.0 * entries.len() as f64,
        [160, 160, 160],
    );
    for (i, (label, color, ring)) in entries.iter().enumerate() {
        let y = ly + 17.0 + 22.0 * i as f64;
        if *ring {
            c.ellipse_px(lx + 25.0, y, 14.0, 6.0, *color, 0.8);
        } else {
            c.segment((lx + 10.0, y), (lx + 40.0, y), *color, 2.0, 1.0);
        }
        c.text(label, (lx + 50.0) as i32, (y - 7.0) as i32, 2, INK);
    }

    // Lower panel: per-pair translation std.
    let lower = Rect {
        x0: 90.0,
        y0: 810.0,
        x1: 970.0,
        y1: 950.0,
    };
    let series: Vec<[f64; 2]> = input
        .pair_std
        .iter()
        .enumerate()
        .map(|(i, s)| [i as f64, *s])
        .collect();
    let mut sb = Bounds::of(series.iter().copied().chain([[0.0, 0.0]]));
    if sb.y1 <= sb.y0 {
        sb.y1 = sb.y0 + 1.0;
    }
    if sb.x1 <= sb.x0 {
        sb.x1 = sb.x0 + 1.0;
    }
    sb.y1 += 0.05 * (sb.y1 - sb.y0);
    let smap = Map::stretch(sb, lower);
    c.text(
        "per-pair translation std (norm of the per-axis std)",
        lower.x0 as i32,
        lower.y0 as i32 - 46,
        2,
        INK,
    );
    c.axes(&smap, lower, "pair", &format!("std [{}]", input.unit), true);
    if series.len() > 1 {
        c.polyline(&smap, &series, SIGMA_COLOR, 2.0, 1.0);
    }
    for p in &series {
        let (x, y) = smap.to_px(*p);
        if series.len() <= 200 {
            c.disc(x, y, 2.5, SIGMA_COLOR);
        }
    }
    c.img
}

#[derive(Clone, Copy)]
struct Rect {
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
}

#[derive(Clone, Copy, Debug)]
struct Bounds {
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
}

impl Bounds {
    fn of(points: impl Iterator<Item = [f64; 2]>) -> Bounds {
        let mut b = Bounds {
            x0: f64::INFINITY,
            y0: f64::INFINITY,
            x1: f64::NEG_INFINITY,
            y1: f64::NEG_INFINITY,
        };
        for p in points.filter(|p| p[0].is_finite() && p[1].is_finite()) {
            b.x0 = b.x0.min(p[0]);
            b.x1 = b.x1.max(p[0]);
            b.y0 = b.y0.min(p[1]);
            b.y1 = b.y1.max(p[1]);
        }
        if !b.x0.is_finite() {
            b = Bounds {
                x0: -1.0,
                y0: -1.0,
                x1: 1.0,
                y1: 1.0,
            };
        }
        b
    }
    fn span_x(&self) -> f64 {
        self.x1 - self.x0
    }
    fn span_y(&self) -> f64 {
        self.y1 - self.y0
    }
    fn padded(&self, f: f64) -> Bounds {
        let s = self.span_x().max(self.span_y()).max(1e-9);
        let p = f * s;
        Bounds {
            x0: self.x0 - p,
            y0: self.y0 - p,
            x1: self.x1 + p,
            y1: self.y1 + p,
        }
    }
}

/// Data to pixel coordinates.
struct Map {
    sx: f64,
    sy: f64,
    ox: f64,
    oy: f64,
    b: Bounds,
}

impl Map {
    /// Same scale on both axes, centred in `r`.
    fn equal(b: Bounds, r: Rect) -> Map {
        let s = ((r.x1 - r.x0) / b.span_x().max(1e-12)).min((r.y1 - r.y0) / b.span_y().max(1e-12));
        let (cx, cy) = ((b.x0 + b.x1) / 2.0, (b.y0 + b.y1) / 2.0);
        let (hx, hy) = ((r.x1 - r.x0) / (2.0 * s), (r.y1 - r.y0) / (2.0 * s));
        let b = Bounds {
            x0: cx - hx,
            x1: cx + hx,
            y0: cy - hy,
            y1: cy + hy,
        };
        Map {
            sx: s,
            sy: s,
            ox: r.x0 - b.x0 * s,
            oy: r.y1 + b.y0 * s,
            b,
        }
    }
    fn stretch(b: Bounds, r: Rect) -> Map {
        let (sx, sy) = ((r.x1 - r.x0) / b.span_x(), (r.y1 - r.y0) / b.span_y());
        Map {
            sx,
            sy,
            ox: r.x0 - b.x0 * sx,
            oy: r.y1 + b.y0 * sy,
            b,
        }
    }
    fn to_px(&self, p: [f64; 2]) -> (f64, f64) {
        (self.ox + p[0] * self.sx, self.oy - p[1] * self.sy)
    }
}

/// 1, 2 or 5 times a power of ten, near `span / n`.
fn tick_step(span: f64, n: f64) -> f64 {
    let raw = (span / n).max(1e-12);
    let mag = 10f64.powf(raw.log10().floor());
    let f = raw / mag;
    mag * if f < 1.5 {
        1.0
    } else if f < 3.5 {
        2.0
    } else if f < 7.5 {
        5.0
    } else {
        10.0
    }
}

/// Tick positions and the power of ten factored out of their labels (0 when none is).
fn ticks(lo: f64, hi: f64, n: f64, integer: bool) -> (Vec<f64>, f64, i32) {
    let mut step = tick_step(hi - lo, n);
    if integer {
        step = step.max(1.0).round();
    }
    let p = step.log10().floor() as i32;
    let exp = if !(-3..5).contains(&p) { p } else { 0 };
    let mut v = (lo / step).ceil() * step;
    let mut out = Vec::new();
    while v <= hi + 1e-9 * step && out.len() < 100 {
        out.push(v);
        v += step;
    }
    (out, step, exp)
}

fn tick_label(v: f64, step: f64, exp: i32) -> String {
    let (v, step) = (v / 10f64.powi(exp), step / 10f64.powi(exp));
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    let s = format!("{:.*}", decimals, v);
    if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') {
        s[1..].to_string()
    } else {
        s
    }
}

fn with_exp(label: &str, exp: i32) -> String {
    if exp == 0 {
        label.to_string()
    } else {
        format!("{label} x 1e{exp}")
    }
}

struct Canvas {
    img: RgbImage,
}

impl Canvas {
    /// A white canvas with the title and an optional note line at the top.
    fn with_heading(title: &str, note: Option<&str>) -> Self {
        let mut c = Canvas {
            img: RgbImage::from_pixel(W, H, Rgb(WHITE)),
        };
        c.text(title, 20, 12, 2, INK);
        if let Some(note) = note {
            c.text(note, 20, 36, 2, INK);
        }
        c
    }

    fn blend(&mut self, x: i64, y: i64, color: [u8; 3], a: f64) {
        if x < 0 || y < 0 || x >= W as i64 || y >= H as i64 || a <= 0.0 {
            return;
        }
        let a = a.min(1.0);
        let p = self.img.get_pixel_mut(x as u32, y as u32);
        for (c, new) in p.0.iter_mut().zip(color) {
            *c = (*c as f64 * (1.0 - a) + new as f64 * a).round() as u8;
        }
    }

    /// An anti-aliased segment of width `w`.
    fn segment(
        &mut self,
        (x0, y0): (f64, f64),
        (x1, y1): (f64, f64),
        color: [u8; 3],
        w: f64,
        alpha: f64,
    ) {
        if ![x0, y0, x1, y1]
            .iter()
            .all(|v| v.is_finite() && v.abs() < 1e6)
        {
            return;
        }
        let r = w / 2.0 + 1.0;
        let (minx, maxx) = (
            (x0.min(x1) - r).floor().max(0.0) as i64,
            (x0.max(x1) + r).ceil().min(W as f64) as i64,
        );
        let (miny, maxy) = (
            (y0.min(y1) - r).floor().max(0.0) as i64,
            (y0.max(y1) + r).ceil().min(H as f64) as i64,
        );
        let (dx, dy) = (x1 - x0, y1 - y0);
        let len2 = dx * dx + dy * dy;
        for y in miny..maxy {
            for x in minx..maxx {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let t = if len2 > 0.0 {
                    (((px - x0) * dx + (py - y0) * dy) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let d = ((px - x0 - t * dx).powi(2) + (py - y0 - t * dy).powi(2)).sqrt();
                let cover = (w / 2.0 + 0.5 - d).clamp(0.0, 1.0);
                if cover > 0.0 {
                    self.blend(x, y, color, cover * alpha);
                }
            }
        }
    }

    fn polyline(&mut self, map: &Map, pts: &[[f64; 2]], color: [u8; 3], w: f64, alpha: f64) {
        let px: Vec<(f64, f64)> = pts.iter().map(|p| map.to_px(*p)).collect();
        for s in px.windows(2) {
            self.segment(s[0], s[1], color, w, alpha);
        }
    }

    fn disc(&mut self, cx: f64, cy: f64, r: f64, color: [u8; 3]) {
        for y in (cy - r - 1.0).floor() as i64..=(cy + r + 1.0).ceil() as i64 {
            for x in (cx - r - 1.0).floor() as i64..=(cx + r + 1.0).ceil() as i64 {
                let d = ((x as f64 + 0.5 - cx).powi(2) + (y as f64 + 0.5 - cy).powi(2)).sqrt();
                self.blend(x, y, color, (r + 0.5 - d).clamp(0.0, 1.0));
            }
        }
    }

    /// The 1-sigma ellipse of a 2x2 covariance (data units).
    fn ellipse(&mut self, map: &Map, m: [f64; 2], s: [[f64; 2]; 2], color: [u8; 3], alpha: f64) {
        let (a, b, c) = (s[0][0], s[0][1], s[1][1]);
        let mid = (a + c) / 2.0;
        let rad = (((a - c) / 2.0).powi(2) + b * b).sqrt();
        let (l1, l2) = ((mid + rad).max(0.0), (mid - rad).max(0.0));
        let th = 0.5 * (2.0 * b).atan2(a - c);
        let (r1, r2) = (l1.sqrt(), l2.sqrt());
        let n = 48;
        let pts: Vec<[f64; 2]> = (0..=n)
            .map(|i| {
                let t = std::f64::consts::TAU * i as f64 / n as f64;
                let (u, v) = (r1 * t.cos(), r2 * t.sin());
                [
                    m[0] + u * th.cos() - v * th.sin(),
                    m[1] + u * th.sin() + v * th.cos(),
                ]
            })
            .collect();
        self.polyline(map, &pts, color, 1.2, alpha);
    }

    fn ellipse_px(&mut self, cx: f64, cy: f64, rx: f64, ry: f64, color: [u8; 3], alpha: f64) {
        let n = 32;
        for i in 0..n {
            let (t0, t1) = (
                std::f64::consts::TAU * i as f64 / n as f64,
                std::f64::consts::TAU * (i + 1) as f64 / n as f64,
            );
            self.segment(
                (cx + rx * t0.cos(), cy + ry * t0.sin()),
                (cx + rx * t1.cos(), cy + ry * t1.sin()),
                color,
                1.2,
                alpha,
            );
        }
    }

    fn fill_rect(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, color: [u8; 3], alpha: f64) {
        for y in y0 as i64..y1 as i64 {
            for x in x0 as i64..x1 as i64 {
                self.blend(x, y, color, alpha);
            }
        }
    }

    fn rect(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, color: [u8; 3]) {
        for (a, b, c, d) in [
            (x0, y0, x1, y0),
            (x1, y0, x1, y1),
            (x1, y1, x0, y1),
            (x0, y1, x0, y0),
        ] {
            self.segment((a, b), (c, d), color, 1.0, 1.0);
        }
    }

    /// Text from the 5x7 font (descenders below), each font pixel `scale` x `scale`, top-left at (x, y).
    fn text(&mut self, s: &str, x: i32, y: i32, scale: i32, color: [u8; 3]) {
        for (i, ch) in s.chars().enumerate() {
            let code = ch as u32;
            let glyph = if (32..127).contains(&code) {
                FONT[(code - 32) as usize]
            } else {
                FONT[('?' as u32 - 32) as usize]
            };
            let gx = x + i as i32 * 6 * scale;
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) != 0 {
                        for dy in 0..scale {
                            for dx in 0..scale {
                                self.blend(
                                    (gx + col * scale + dx) as i64,
                                    (y + row as i32 * scale + dy) as i64,
                                    color,
                                    1.0,
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    fn text_width(s: &str, scale: i32) -> i32 {
        s.chars().count() as i32 * 6 * scale - scale
    }

    /// Frame, grid, ticks with labels, and axis titles (with the power of ten factored out of
    /// the tick labels, if any); `x_integer` keeps x ticks on whole numbers.
    fn axes(&mut self, map: &Map, r: Rect, xlabel: &str, ylabel: &str, x_integer: bool) {
        let b = map.b;
        let (xs, sx, ex) = ticks(
            b.x0,
            b.x1,
            ((r.x1 - r.x0) / 110.0).clamp(2.0, 10.0),
            x_integer,
        );
        let (ys, sy, ey) = ticks(b.y0, b.y1, ((r.y1 - r.y0) / 50.0).clamp(2.0, 10.0), false);
        for v in xs {
            let (px, _) = map.to_px([v, 0.0]);
            self.segment((px, r.y0), (px, r.y1), GRID, 1.0, 1.0);
            self.segment((px, r.y1), (px, r.y1 + 6.0), INK, 1.0, 1.0);
            let label = tick_label(v, sx, ex);
            self.text(
                &label,
                px as i32 - Self::text_width(&label, 2) / 2,
                r.y1 as i32 + 10,
                2,
                INK,
            );
        }
        for v in ys {
            let (_, py) = map.to_px([0.0, v]);
            self.segment((r.x0, py), (r.x1, py), GRID, 1.0, 1.0);
            self.segment((r.x0 - 6.0, py), (r.x0, py), INK, 1.0, 1.0);
            let label = tick_label(v, sy, ey);
            self.text(
                &label,
                r.x0 as i32 - 10 - Self::text_width(&label, 2),
                py as i32 - 7,
                2,
                INK,
            );
        }
        self.rect(r.x0, r.y0, r.x1, r.y1, INK);
        let xlabel = with_exp(xlabel, ex);
        self.text(
            &xlabel,
            ((r.x0 + r.x1) / 2.0) as i32 - Self::text_width(&xlabel, 2) / 2,
            r.y1 as i32 + 30,
            2,
            INK,
        );
        self.text(&with_exp(ylabel, ey), 8, r.y0 as i32 - 22, 2, INK);
    }
}

/// Printable ASCII (32..=126), 5 columns (bit 4 = leftmost) by 9 rows: capitals and digits
/// use the first 7, descenders (g j p q y ,) reach into the last 2.
const FONT: [[u8; 9]; 95] = [
    [0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00], // ' '
    [0x04, 0x04, 0x04, 0x04, 0x04, 0x00, 0x04, 0x00, 0x00], // '!'
    [0x0a, 0x0a, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00], // '"'
    [0x0a, 0x0a, 0x1f, 0x0a, 0x1f, 0x0a, 0x0a, 0x00, 0x00], // '#'
    [0x04, 0x0f, 0x14, 0x0e, 0x05, 0x1e, 0x04, 0x00, 0x00], // '$'
    [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03, 0x00, 0x00], // '%'
    [0x0c, 0x12, 0x14, 0x08, 0x15, 0x12, 0x0d, 0x00, 0x00], // '&'
    [0x04, 0x04, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00], // "'"
    [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02, 0x00, 0x00], // '('
    [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08, 0x00, 0x00], // ')'
    [0x00, 0x04, 0x15, 0x0e, 0x15, 0x04, 0x00, 0x00, 0x00], // '*'
    [0x00, 0x04, 0x04, 0x1f, 0x04, 0x04, 0x00, 0x00, 0x00], // '+'
    [0x00, 0x00, 0x00, 0x00, 0x00, 0x0c, 0x0c, 0x04, 0x08], // ','
    [0x00, 0x00, 0x00, 0x1f, 0x00, 0x00, 0x00, 0x00, 0x00], // '-'
    [0x00, 0x00, 0x00, 0x00, 0x00, 0x0c, 0x0c, 0x00, 0x00], // '.'
    [0x00, 0x01, 0x02, 0x04, 0x08, 0x10, 0x00, 0x00, 0x00], // '/'
    [0x0e, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0e, 0x00, 0x00], // '0'
    [0x04, 0x0c, 0x04, 0x04, 0x04, 0x04, 0x0e, 0x00, 0x00], // '1'
    [0x0e, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1f, 0x00, 0x00], // '2'
    [0x1f, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0e, 0x00, 0x00], // '3'
    [0x02, 0x06, 0x0a, 0x12, 0x1f, 0x02, 0x02, 0x00, 0x00], // '4'
    [0x1f, 0x10, 0x1e, 0x01, 0x01, 0x11, 0x0e, 0x00, 0x00], // '5'
    [0x06, 0x08, 0x10, 0x1e, 0x11, 0x11, 0x0e, 0x00, 0x00], // '6'
    [0x1f, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08, 0x00, 0x00], // '7'
    [0x0e, 0x11, 0x11, 0x0e, 0x11, 0x11, 0x0e, 0x00, 0x00], // '8'
    [0x0e, 0x11, 0x11, 0x0f, 0x01, 0x02, 0x0c, 0x00, 0x00], // '9'
    [0x00, 0x0c, 0x0c, 0x00, 0x0c, 0x0c, 0x00, 0x00, 0x00], // ':'
    [0x00, 0x0c, 0x0c, 0x00, 0x0c, 0x04, 0x08, 0x00, 0x00], // ';'
    [0x02, 0x04, 0x08, 0x10, 0x08, 0x04, 0x02, 0x00, 0x00], // '<'
    [0x00, 0x00, 0x1f, 0x00, 0x1f, 0x00, 0x00, 0x00, 0x00], // '='
    [0x08, 0x04, 0x02, 0x01, 0x02, 0x04, 0x08, 0x00, 0x00], // '>'
    [0x0e, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04, 0x00, 0x00], // '?'
    [0x0e, 0x11, 0x01, 0x0d, 0x15, 0x15, 0x0e, 0x00, 0x00], // '@'
    [0x0e, 0x11, 0x11, 0x1f, 0x11, 0x11, 0x11, 0x00, 0x00], // 'A'
    [0x1e, 0x11, 0x11, 0x1e, 0x11, 0x11, 0x1e, 0x00, 0x00], // 'B'
    [0x0e, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0e, 0x00, 0x00], // 'C'
    [0x1c, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1c, 0x00, 0x00], // 'D'
    [0x1f, 0x10, 0x10, 0x1e, 0x10, 0x10, 0x1f, 0x00, 0x00], // 'E'
    [0x1f, 0x10, 0x10, 0x1e, 0x10, 0x10, 0x10, 0x00, 0x00], // 'F'
    [0x0e, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0f, 0x00, 0x00], // 'G'
    [0x11, 0x11, 0x11, 0x1f, 0x11, 0x11, 0x11, 0x00, 0x00], // 'H'
    [0x0e, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0e, 0x00, 0x00], // 'I'
    [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0c, 0x00, 0x00], // 'J'
    [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11, 0x00, 0x00], // 'K'
    [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1f, 0x00, 0x00], // 'L'
    [0x11, 0x1b, 0x15, 0x15, 0x11, 0x11, 0x11, 0x00, 0x00], // 'M'
    [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11, 0x00, 0x00], // 'N'
    [0x0e, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0e, 0x00, 0x00], // 'O'
    [0x1e, 0x11, 0x11, 0x1e, 0x10, 0x10, 0x10, 0x00, 0x00], // 'P'
    [0x0e, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0d, 0x00, 0x00], // 'Q'
    [0x1e, 0x11, 0x11, 0x1e, 0x14, 0x12, 0x11, 0x00, 0x00], // 'R'
    [0x0f, 0x10, 0x10, 0x0e, 0x01, 0x01, 0x1e, 0x00, 0x00], // 'S'
    [0x1f, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04, 0x00, 0x00], // 'T'
    [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0e, 0x00, 0x00], // 'U'
    [0x11, 0x11, 0x11, 0x11, 0x11, 0x0a, 0x04, 0x00, 0x00], // 'V'
    [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0a, 0x00, 0x00], // 'W'
    [0x11, 0x11, 0x0a, 0x04, 0x0a, 0x11, 0x11, 0x00, 0x00], // 'X'
    [0x11, 0x11, 0x11, 0x0a, 0x04, 0x04, 0x04, 0x00, 0x00], // 'Y'
    [0x1f, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1f, 0x00, 0x00], // 'Z'
    [0x0e, 0x08, 0x08, 0x08, 0x08, 0x08, 0x0e, 0x00, 0x00], // '['
    [0x00, 0x10, 0x08, 0x04, 0x02, 0x01, 0x00, 0x00, 0x00], // '\\'
    [0x0e, 0x02, 0x02, 0x02, 0x02, 0x02, 0x0e, 0x00, 0x00], // ']'
    [0x04, 0x0a, 0x11, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00], // '^'
    [0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x1f, 0x00, 0x00], // '_'
    [0x08, 0x04, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00], // '`'
    [0x00, 0x00, 0x0e, 0x01, 0x0f, 0x11, 0x0f, 0x00, 0x00], // 'a'
    [0x10, 0x10, 0x16, 0x19, 0x11, 0x11, 0x1e, 0x00, 0x00], // 'b'
    [0x00, 0x00, 0x0e, 0x10, 0x10, 0x11, 0x0e, 0x00, 0x00], // 'c'
    [0x01, 0x01, 0x0d, 0x13, 0x11, 0x11, 0x0f, 0x00, 0x00], // 'd'
    [0x00, 0x00, 0x0e, 0x11, 0x1f, 0x10, 0x0e, 0x00, 0x00], // 'e'
    [0x06, 0x09, 0x08, 0x1c, 0x08, 0x08, 0x08, 0x00, 0x00], // 'f'
    [0x00, 0x00, 0x0f, 0x11, 0x11, 0x11, 0x0f, 0x01, 0x0e], // 'g'
    [0x10, 0x10, 0x16, 0x19, 0x11, 0x11, 0x11, 0x00, 0x00], // 'h'
    [0x04, 0x00, 0x0c, 0x04, 0x04, 0x04, 0x0e, 0x00, 0x00], // 'i'
    [0x02, 0x00, 0x06, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0c], // 'j'
    [0x10, 0x10, 0x12, 0x14, 0x18, 0x14, 0x12, 0x00, 0x00], // 'k'
    [0x0c, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0e, 0x00, 0x00], // 'l'
    [0x00, 0x00, 0x1a, 0x15, 0x15, 0x11, 0x11, 0x00, 0x00], // 'm'
    [0x00, 0x00, 0x16, 0x19, 0x11, 0x11, 0x11, 0x00, 0x00], // 'n'
    [0x00, 0x00, 0x0e, 0x11, 0x11, 0x11, 0x0e, 0x00, 0x00], // 'o'
    [0x00, 0x00, 0x1e, 0x11, 0x11, 0x11, 0x1e, 0x10, 0x10], // 'p'
    [0x00, 0x00, 0x0f, 0x11, 0x11, 0x11, 0x0f, 0x01, 0x01], // 'q'
    [0x00, 0x00, 0x16, 0x19, 0x10, 0x10, 0x10, 0x00, 0x00], // 'r'
    [0x00, 0x00, 0x0e, 0x10, 0x0e, 0x01, 0x1e, 0x00, 0x00], // 's'
    [0x08, 0x08, 0x1c, 0x08, 0x08, 0x09, 0x06, 0x00, 0x00], // 't'
    [0x00, 0x00, 0x11, 0x11, 0x11, 0x13, 0x0d, 0x00, 0x00], // 'u'
    [0x00, 0x00, 0x11, 0x11, 0x11, 0x0a, 0x04, 0x00, 0x00], // 'v'
    [0x00, 0x00, 0x11, 0x11, 0x15, 0x15, 0x0a, 0x00, 0x00], // 'w'
    [0x00, 0x00, 0x11, 0x0a, 0x04, 0x0a, 0x11, 0x00, 0x00], // 'x'
    [0x00, 0x00, 0x11, 0x11, 0x11, 0x11, 0x0f, 0x01, 0x0e], // 'y'
    [0x00, 0x00, 0x1f, 0x02, 0x04, 0x08, 0x1f, 0x00, 0x00], // 'z'
    [0x02, 0x04, 0x04, 0x08, 0x04, 0x04, 0x02, 0x00, 0x00], // '{'
    [0x04, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04, 0x00, 0x00], // '|'
    [0x08, 0x04, 0x04, 0x02, 0x04, 0x04, 0x08, 0x00, 0x00], // '}'
    [0x00, 0x00, 0x08, 0x15, 0x02, 0x00, 0x00, 0x00, 0x00], // '~'
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round() {
        assert_eq!(tick_step(10.0, 6.0), 2.0);
        assert_eq!(tick_step(0.3, 6.0), 0.05);
        assert_eq!(tick_label(-0.0001, 0.05, 0), "0.00");
        assert_eq!(tick_label(2.5, 0.5, 0), "2.5");
        let (t, step, exp) = ticks(0.0, 4.1e-4, 3.0, false);
        assert_eq!((t.len(), step, exp), (5, 1e-4, -4));
        assert_eq!(tick_label(t[3], step, exp), "3");
        assert_eq!(ticks(0.0, 2.0, 8.0, true).0, [0.0, 1.0, 2.0]);
    }

    #[test]
    fn view_drops_the_flattest_axis() {
        let pts = [DVec3::new(0.0, 0.1, 0.0), DVec3::new(5.0, 0.0, 3.0)];
        assert_eq!(view_axes(&pts), (0, 2));
        let pts = [DVec3::new(0.0, 0.0, 0.0), DVec3::new(5.0, 3.0, 0.1)];
        assert_eq!(view_axes(&pts), (0, 1));
    }
}
