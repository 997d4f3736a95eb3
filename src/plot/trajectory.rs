//! `trajectory.png`: a top view of the estimate and the ground truth with the 1-sigma position
//! ellipses of the propagated covariance (trajectory_cov.csv), and below it the per-pair
//! translation standard deviation.

use std::ops::Range;

use glam::{DMat3, DVec3};
use image::RgbImage;
use plotters::coord::types::{RangedCoordf64, RangedCoordi32};
use plotters::prelude::*;

use super::{
    canvas, draw_legend, encode, free_corner, heading, legend_line, legend_size, tick_format,
    to_px, DataToPixel, EST_COLOR, FONT, GRID, H, HEADING_H, INK, LEGEND_FONT, SIGMA_COLOR, W,
};
use crate::error::Result;

const GT_COLOR: RGBColor = RGBColor(0, 0, 0);

/// At most this many ellipses are drawn (evenly spaced, and the last one) so that they stay
/// apart on long runs.
const MAX_ELLIPSES: usize = 40;

/// What the plot shows; positions and covariances are 3-D in the first camera's frame (x right,
/// y down, z forward; metres), seen from above: x across, z up the page.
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

/// Renders the trajectory plot as PNG bytes.
pub fn trajectory_png(input: &PlotInput) -> Result<Vec<u8>> {
    encode(&draw_trajectory(input)?.0, "trajectory plot")
}

/// Where the trajectory plot put its data: the top view's (x, y) and the lower panel's
/// (pair, std) to pixels; the tests look up the drawn pixels through it.
#[cfg_attr(not(test), allow(dead_code))]
struct TrajectoryMaps {
    top_view: DataToPixel,
    pair_std: Cartesian2d<RangedCoordi32, RangedCoordf64>,
}

/// The smallest box around the finite points.
#[derive(Clone, Copy, Debug)]
struct Bounds {
    lo: [f64; 2],
    hi: [f64; 2],
}

impl Bounds {
    /// `None` when no point is finite.
    fn of<'a>(points: impl IntoIterator<Item = &'a (f64, f64)>) -> Option<Bounds> {
        points
            .into_iter()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .fold(None, |b: Option<Bounds>, p| {
                let b = b.unwrap_or(Bounds {
                    lo: [p.0, p.1],
                    hi: [p.0, p.1],
                });
                Some(Bounds {
                    lo: [b.lo[0].min(p.0), b.lo[1].min(p.1)],
                    hi: [b.hi[0].max(p.0), b.hi[1].max(p.1)],
                })
            })
    }
    fn span(&self, k: usize) -> f64 {
        self.hi[k] - self.lo[k]
    }
    fn union(&self, o: &Bounds) -> Bounds {
        Bounds {
            lo: [self.lo[0].min(o.lo[0]), self.lo[1].min(o.lo[1])],
            hi: [self.hi[0].max(o.hi[0]), self.hi[1].max(o.hi[1])],
        }
    }
}

/// Ranges that show `b` centred, 5% padded, at the same data units per pixel on both axes in
/// a plotting area of `px` pixels whose top `reserved_top` pixels stay free (for the legend);
/// a single point gets a unit square around it.
fn equal_scale(b: &Bounds, px: (u32, u32), reserved_top: u32) -> (Range<f64>, Range<f64>) {
    let (sx, sy) = if b.span(0).max(b.span(1)) > 0.0 {
        (b.span(0), b.span(1))
    } else {
        (1.0, 1.0)
    };
    let (pw, ph) = (px.0.max(1) as f64, px.1.max(1) as f64);
    let ph_data = (ph - reserved_top as f64).max(1.0);
    let per_px = 1.1 * (sx / pw).max(sy / ph_data);
    let c = [(b.lo[0] + b.hi[0]) / 2.0, (b.lo[1] + b.hi[1]) / 2.0];
    let y0 = c[1] - per_px * ph_data / 2.0;
    (
        c[0] - per_px * pw / 2.0..c[0] + per_px * pw / 2.0,
        y0..y0 + per_px * ph,
    )
}

/// Points on the 1-sigma ellipse of the 2x2 covariance `s` around `m`; `None` when it has no
/// extent (zero covariance, e.g. TartanVO's single sample, or the first pose).
fn sigma_ellipse(m: (f64, f64), s: [[f64; 2]; 2]) -> Option<Vec<(f64, f64)>> {
    let (a, b, c) = (s[0][0], s[0][1], s[1][1]);
    let mid = (a + c) / 2.0;
    let rad = (((a - c) / 2.0).powi(2) + b * b).sqrt();
    let (r1, r2) = ((mid + rad).max(0.0).sqrt(), (mid - rad).max(0.0).sqrt());
    if !(r1 > 0.0 && r1.is_finite() && m.0.is_finite() && m.1.is_finite()) {
        return None;
    }
    let th = 0.5 * (2.0 * b).atan2(a - c);
    Some(
        (0..=48)
            .map(|i| {
                let t = std::f64::consts::TAU * i as f64 / 48.0;
                let (u, v) = (r1 * t.cos(), r2 * t.sin());
                (
                    m.0 + u * th.cos() - v * th.sin(),
                    m.1 + u * th.sin() + v * th.cos(),
                )
            })
            .collect(),
    )
}

/// Draws the trajectory plot; also returns where it put the data.
fn draw_trajectory(input: &PlotInput) -> Result<(RgbImage, TrajectoryMaps)> {
    // The top view: x (right) across, z (forward) up.
    let (ax, ay) = (0, 2);
    let project = |p: &DVec3| (p[ax], p[ay]);
    let finite = |p: &(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let gt: Vec<(f64, f64)> = input
        .ground_truth
        .unwrap_or(&[])
        .iter()
        .map(project)
        .filter(finite)
        .collect();
    let est: Vec<(f64, f64)> = input.estimate.iter().map(project).filter(finite).collect();
    let ellipses: Vec<Vec<(f64, f64)>> = input
        .estimate
        .iter()
        .zip(input.covariances)
        .filter_map(|(p, s)| {
            sigma_ellipse(
                project(p),
                [
                    [s.col(ax)[ax], s.col(ay)[ax]],
                    [s.col(ax)[ay], s.col(ay)[ay]],
                ],
            )
        })
        .collect();
    let stride = ellipses.len().div_ceil(MAX_ELLIPSES).max(1);
    let ellipses: Vec<&Vec<(f64, f64)>> = ellipses
        .iter()
        .enumerate()
        .filter(|(i, _)| i % stride == 0 || i + 1 == ellipses.len())
        .map(|(_, e)| e)
        .collect();

    // The ellipses are kept in view unless they dwarf the trajectory.
    let unit = Bounds {
        lo: [-1.0, -1.0],
        hi: [1.0, 1.0],
    };
    let traj = Bounds::of(gt.iter().chain(&est)).unwrap_or(unit);
    let view = match Bounds::of(ellipses.iter().copied().flatten()) {
        Some(e) => {
            let all = traj.union(&e);
            let limit = 3.0 * traj.span(0).max(traj.span(1));
            if all.span(0).max(all.span(1)) > limit {
                traj
            } else {
                all
            }
        }
        None => traj,
    };
    let names = ["x (right)", "y (down)", "z (forward)"];
    const SIGMA_LABEL: &str = "1σ position (propagated covariance, trajectory_cov.csv)";
    let mut labels = Vec::new();
    if !ellipses.is_empty() {
        labels.push(SIGMA_LABEL);
    }
    if !gt.is_empty() {
        labels.push("ground truth");
    }
    labels.push(&input.estimate_label);
    if !est.is_empty() {
        labels.push("start");
    }
    let legend = legend_size(&labels, LEGEND_FONT)?;

    const MARGIN: u32 = 20;
    const X_LABELS: u32 = 55;
    const Y_LABELS: u32 = 90;
    const LOWER_H: u32 = 230;
    // Plotters maps a range onto the plotting area's first to last pixel.
    let plot_px = (
        W - 2 * MARGIN - Y_LABELS - 1,
        H - HEADING_H - LOWER_H - 2 * MARGIN - X_LABELS - 1,
    );
    // The legend goes into a corner the lines leave free, else above them.
    let (xr, yr) = equal_scale(&view, plot_px, 0);
    let lines_px: Vec<Vec<(f64, f64)>> = ellipses
        .iter()
        .copied()
        .chain([&gt, &est])
        .map(|l| l.iter().map(|p| to_px(*p, &xr, &yr, plot_px)).collect())
        .collect();
    let ((xr, yr), legend_at) = match free_corner(&lines_px, plot_px, legend) {
        Some(corner) => ((xr, yr), corner),
        None => (
            equal_scale(&view, plot_px, legend.1 as u32 + 10),
            SeriesLabelPosition::UpperLeft,
        ),
    };
    let (x_ticks, y_ticks) = (tick_format(&xr), tick_format(&yr));
    canvas("trajectory plot", |root| {
        let body = heading(root, &input.title, input.note.as_deref())?;
        let (top, lower) = body.split_vertically(H - HEADING_H - LOWER_H);
        let mut chart = ChartBuilder::on(&top)
            .margin(MARGIN)
            .x_label_area_size(X_LABELS)
            .y_label_area_size(Y_LABELS)
            .build_cartesian_2d(xr, yr)?;
        chart
            .configure_mesh()
            .bold_line_style(GRID)
            .light_line_style(TRANSPARENT)
            .axis_style(INK)
            .label_style((FONT, 16).into_font().color(&INK))
            .axis_desc_style((FONT, 18).into_font().color(&INK))
            .x_label_formatter(&x_ticks)
            .y_label_formatter(&y_ticks)
            .x_desc(format!("{} [{}]", names[ax], input.unit))
            .y_desc(format!("{} [{}]", names[ay], input.unit))
            .draw()?;

        chart.draw_series(
            ellipses
                .iter()
                .map(|e| Polygon::new(e.to_vec(), SIGMA_COLOR.mix(0.12).filled())),
        )?;
        if !ellipses.is_empty() {
            chart
                .draw_series(
                    ellipses
                        .iter()
                        .map(|e| PathElement::new(e.to_vec(), SIGMA_COLOR.mix(0.9))),
                )?
                .label(SIGMA_LABEL)
                .legend(|(x, y)| {
                    let ring: Vec<(i32, i32)> = (0..=24)
                        .map(|i| {
                            let t = std::f64::consts::TAU * i as f64 / 24.0;
                            (x + 12 + (11.0 * t.cos()) as i32, y + (5.0 * t.sin()) as i32)
                        })
                        .collect();
                    PathElement::new(ring, SIGMA_COLOR)
                });
        }
        if !gt.is_empty() {
            chart
                .draw_series(LineSeries::new(
                    gt.iter().copied(),
                    GT_COLOR.stroke_width(2),
                ))?
                .label("ground truth")
                .legend(legend_line(GT_COLOR));
        }
        chart
            .draw_series(LineSeries::new(
                est.iter().copied(),
                EST_COLOR.stroke_width(2),
            ))?
            .label(input.estimate_label.as_str())
            .legend(legend_line(EST_COLOR));
        if let Some(start) = est.first() {
            chart
                .draw_series(std::iter::once(Circle::new(*start, 5, EST_COLOR.filled())))?
                .label("start")
                .legend(|(x, y)| Circle::new((x + 12, y), 5, EST_COLOR.filled()));
        }
        draw_legend(&mut chart, legend_at)?;
        let top_view = chart.as_coord_spec().clone();

        // Lower panel: the per-pair translation std against the pair index.
        let n = input.pair_std.len() as i32;
        let std_max = input
            .pair_std
            .iter()
            .copied()
            .filter(|s| s.is_finite())
            .fold(0.0, f64::max);
        let y_max = if std_max > 0.0 { 1.08 * std_max } else { 1.0 };
        let mut chart = ChartBuilder::on(&lower)
            .margin(MARGIN)
            .x_label_area_size(X_LABELS)
            .y_label_area_size(Y_LABELS)
            .caption(
                "per-pair translation std (norm of the per-axis std)",
                (FONT, 18).into_font().color(&INK),
            )
            .build_cartesian_2d(0..(n - 1).max(1), 0.0..y_max)?;
        chart
            .configure_mesh()
            .bold_line_style(GRID)
            .light_line_style(TRANSPARENT)
            .axis_style(INK)
            .y_labels(5)
            .label_style((FONT, 16).into_font().color(&INK))
            .axis_desc_style((FONT, 18).into_font().color(&INK))
            .y_label_formatter(&tick_format(&(0.0..y_max)))
            .x_desc("pair")
            .y_desc(format!("std [{}]", input.unit))
            .draw()?;
        let series = (0..n).zip(input.pair_std.iter().copied());
        let marker = if n <= 200 { 3 } else { 0 };
        chart.draw_series(
            LineSeries::new(
                series.filter(|p| p.1.is_finite()),
                SIGMA_COLOR.stroke_width(2),
            )
            .point_size(marker),
        )?;
        Ok(TrajectoryMaps {
            top_view,
            pair_std: chart.as_coord_spec().clone(),
        })
    })
}

#[cfg(test)]
mod tests {
    use plotters::coord::CoordTranslate;

    use super::*;
    use crate::plot::tests::{color_near, rgb};

    fn input<'a>(gt: Option<&'a [DVec3]>, est: &'a [DVec3], covs: &'a [DMat3]) -> PlotInput<'a> {
        PlotInput {
            title: "posefm: test (5 frames, 10 samples per pair), top view".into(),
            ground_truth: gt,
            estimate: est,
            estimate_label: "estimate".into(),
            covariances: covs,
            pair_std: &[0.1, 0.3, 0.2, 0.4],
            unit: "m".into(),
            note: Some("ATE rmse 1.0000 m".into()),
        }
    }

    #[test]
    fn trajectory_and_ground_truth_are_drawn_where_they_project() {
        // A 10 m square loop of ground truth in the x-z plane (y is the flat axis) and a 6 m
        // square estimate inside it, 1-sigma 0.5 m at its third pose.
        let square = |lo: f64, hi: f64| {
            [(lo, lo), (hi, lo), (hi, hi), (lo, hi), (lo, lo)].map(|(x, z)| DVec3::new(x, 0.3, z))
        };
        let (gt, est) = (square(0.0, 10.0), square(2.0, 8.0));
        let mut covs = [DMat3::ZERO; 5];
        covs[2] = DMat3::from_diagonal(DVec3::splat(0.25));
        let (img, map) = draw_trajectory(&input(Some(&gt), &est, &covs)).unwrap();
        assert_eq!(img.dimensions(), (W, H));
        let px = |x: f64, z: f64| map.top_view.translate(&(x, z));

        for (x, z) in [(5.0, 0.0), (10.0, 5.0), (5.0, 10.0), (0.0, 5.0)] {
            assert!(
                color_near(&img, px(x, z), 1, |c| c == rgb(GT_COLOR)),
                "ground truth at {x} {z}"
            );
        }
        for ((x, z), inwards) in [(5.0, 2.0), (8.0, 5.0), (5.0, 8.0), (2.0, 5.0)]
            .into_iter()
            .zip([(0.0, 1.0), (-1.0, 0.0), (0.0, -1.0), (1.0, 0.0)])
        {
            assert!(
                color_near(&img, px(x, z), 1, |c| c == rgb(EST_COLOR)),
                "estimate at {x} {z}"
            );
            let inside = px(x + inwards.0, z + inwards.1);
            assert!(!color_near(&img, inside, 2, |c| c == rgb(EST_COLOR)
                || c == rgb(GT_COLOR)));
        }
        // The ellipse around (8, 8): its outline 0.5 m to the side, orange over the background.
        let orange = |c: [u8; 3]| c[0] > 230 && (120..170).contains(&c[1]) && c[2] < 90;
        assert!(color_near(&img, px(8.5, 8.0), 1, orange));
        assert!(color_near(&img, px(8.0, 8.5), 1, orange));
        assert!(
            !color_near(&img, px(2.5, 2.0), 3, orange),
            "no ellipse where the covariance is zero"
        );
        // Same scale on both axes, z up.
        let ((x0, y0), (x1, y1)) = (px(0.0, 0.0), px(10.0, 10.0));
        assert!(
            (x1 - x0 - (y0 - y1)).abs() <= 1 && x1 - x0 > 300,
            "{x0} {y0} {x1} {y1}"
        );
        // The lower panel: the per-pair std at each pair.
        for (i, std) in [0.1, 0.3, 0.2, 0.4].into_iter().enumerate() {
            let at = map.pair_std.translate(&(i as i32, std));
            assert!(
                color_near(&img, at, 1, |c| c == rgb(SIGMA_COLOR)),
                "pair {i}"
            );
        }
        let between = map.pair_std.translate(&(1, 0.1));
        assert!(!color_near(&img, between, 3, |c| c == rgb(SIGMA_COLOR)));
        // The square fills every corner, so the legend gets a strip above it.
        assert!(px(0.0, 10.0).1 > HEADING_H as i32 + 20 + 4 * 22);
    }

    #[test]
    fn title_and_note_are_rendered() {
        let est = [DVec3::ZERO, DVec3::X];
        let ink = |img: &RgbImage| {
            (0..HEADING_H)
                .flat_map(|y| (0..W).map(move |x| (x, y)))
                .filter(|&(x, y)| img.get_pixel(x, y).0.iter().any(|&v| v < 128))
                .count()
        };
        let mut plot = input(None, &est, &[]);
        let (with_text, _) = draw_trajectory(&plot).unwrap();
        plot.title.clear();
        plot.note = None;
        let (without, _) = draw_trajectory(&plot).unwrap();
        assert_eq!(ink(&without), 0);
        assert!(ink(&with_text) > 1000, "{}", ink(&with_text));
        // Characters outside the embedded subset are drawn as its box glyph, not dropped.
        plot.title = "東京".into();
        let (boxes, _) = draw_trajectory(&plot).unwrap();
        assert!(ink(&boxes) > 40, "{}", ink(&boxes));
    }

    #[test]
    fn degenerate_trajectories_still_plot() {
        let point = [DVec3::new(1.0, 2.0, 3.0)];
        let still = [DVec3::new(1.0, 2.0, 3.0); 5];
        let zero = [DMat3::ZERO; 5];
        let mut one_frame = input(None, &point, &zero[..1]);
        one_frame.pair_std = &[];
        let all_equal = input(Some(&still), &still, &zero);
        let one_gt_pose = input(Some(&point), &still, &zero);
        for (what, plot) in [
            ("one frame", one_frame),
            ("all poses equal", all_equal),
            ("one ground-truth pose", one_gt_pose),
        ] {
            let png = trajectory_png(&plot).unwrap();
            let img = image::load_from_memory(&png).unwrap().to_rgb8();
            assert_eq!(img.dimensions(), (W, H), "{what}");
            let (_, map) = draw_trajectory(&plot).unwrap();
            let at = map.top_view.translate(&(1.0, 3.0));
            assert!(
                color_near(&img, at, 1, |c| c == rgb(EST_COLOR)),
                "{what}: start marker"
            );
        }
    }

    #[test]
    fn equal_scale_is_centred_and_keeps_the_reserved_strip_free() {
        let b = Bounds {
            lo: [0.0, 0.0],
            hi: [10.0, 5.0],
        };
        let (x, y) = equal_scale(&b, (100, 200), 0);
        assert!((x.end - x.start - 11.0).abs() < 1e-12 && (y.end - y.start - 22.0).abs() < 1e-12);
        assert!((x.start + x.end - 10.0).abs() < 1e-12 && (y.start + y.end - 5.0).abs() < 1e-12);
        let (x, y) = equal_scale(&b, (100, 100), 60);
        // 5 m in the 40 px left is what limits: 1.1 * 5 / 40 m per pixel.
        assert!((x.end - x.start - 13.75).abs() < 1e-12 && (y.end - y.start - 13.75).abs() < 1e-12);
        assert!((x.start + x.end - 10.0).abs() < 1e-12 && (y.start + 0.25).abs() < 1e-12);
        assert!(to_px((0.0, 5.0), &x, &y, (100, 100)).1 >= 60.0);
        let point = Bounds {
            lo: [2.0, 3.0],
            hi: [2.0, 3.0],
        };
        let (x, y) = equal_scale(&point, (100, 100), 0);
        assert!((x.start - 1.45).abs() < 1e-12 && (y.end - 3.55).abs() < 1e-12);
    }
}
