//! The reliability diagram of `posefm eval --plot`: observed against nominal probability of
//! the NEES regions, per group, with the diagonal of a consistent estimator.

use image::RgbImage;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::{
    canvas, draw_legend, encode, free_corner, heading, legend_size, tick_format, to_px,
    DataToPixel, EST_COLOR, FONT, GRID, INK, LEGEND_FONT, SIGMA_COLOR,
};
use crate::error::Result;

/// How a curve of the reliability diagram is drawn: its colour, the dash and gap of its line
/// in pixels (None: solid) and its marker.
#[derive(Clone, Copy)]
struct CurveStyle {
    color: RGBColor,
    dash: Option<(u32, u32)>,
    marker: Marker,
}

/// A curve's marker; the size is the radius or half-width in pixels.
#[derive(Clone, Copy)]
enum Marker {
    Disc(i32),
    Square(i32),
    Cross(i32),
}

/// The reliability curves can coincide (rotation and pose of a well calibrated estimator, or
/// a few pairs), so that one drawn over another would hide it: each has its own dash and
/// marker, each marker smaller than those drawn before it, and the gaps of each dashed line
/// show the lines under it.
const CURVE_STYLES: [CurveStyle; 3] = [
    CurveStyle {
        color: EST_COLOR,
        dash: None,
        marker: Marker::Disc(7),
    },
    CurveStyle {
        color: SIGMA_COLOR,
        dash: Some((14, 6)),
        marker: Marker::Square(4),
    },
    CurveStyle {
        color: RGBColor(44, 160, 44),
        dash: Some((4, 6)),
        marker: Marker::Cross(3),
    },
];
const DIAGONAL_COLOR: RGBColor = RGBColor(110, 110, 110);

/// A reliability diagram: observed against nominal probability, one curve per entry, with the
/// diagonal a consistent estimator follows.
pub struct ReliabilityInput<'a> {
    pub title: String,
    pub note: Option<String>,
    /// The nominal probabilities (x).
    pub nominal: &'a [f64],
    /// Label and observed probability at each nominal one.
    pub curves: Vec<(String, Vec<f64>)>,
}

/// Renders the reliability diagram as PNG bytes.
pub fn reliability_png(input: &ReliabilityInput) -> Result<Vec<u8>> {
    encode(&draw_reliability(input)?.0, "reliability diagram")
}

/// Draws the reliability diagram; also returns its data-to-pixel map.
fn draw_reliability(input: &ReliabilityInput) -> Result<(RgbImage, DataToPixel)> {
    let curves: Vec<(&str, Vec<(f64, f64)>)> = input
        .curves
        .iter()
        .map(|(label, observed)| {
            let pts = input.nominal.iter().copied().zip(observed.iter().copied());
            (label.as_str(), pts.filter(|p| p.1.is_finite()).collect())
        })
        .collect();
    const DIAGONAL_LABEL: &str = "calibrated (observed = nominal)";
    let labels: Vec<&str> = std::iter::once(DIAGONAL_LABEL)
        .chain(curves.iter().map(|c| c.0))
        .collect();
    // The plotting area is square: 1000 - 40 - 60 - 80 wide, 920 - 2 * 20 - 60 high.
    let plot_px = (819, 819);
    let unit = 0.0..1.0;
    let lines: Vec<Vec<(f64, f64)>> = curves
        .iter()
        .map(|c| &c.1)
        .chain([&vec![(0.0, 0.0), (1.0, 1.0)]])
        .map(|l| l.iter().map(|p| to_px(*p, &unit, &unit, plot_px)).collect())
        .collect();
    let legend_at = free_corner(&lines, plot_px, legend_size(&labels, LEGEND_FONT)?)
        .unwrap_or(SeriesLabelPosition::LowerRight);
    canvas("reliability diagram", |root| {
        let body = heading(root, &input.title, input.note.as_deref())?;
        let mut chart = ChartBuilder::on(&body)
            .margin(20)
            .margin_left(40)
            .margin_right(60)
            .x_label_area_size(60)
            .y_label_area_size(80)
            .build_cartesian_2d(0.0..1.0, 0.0..1.0)?;
        chart
            .configure_mesh()
            .bold_line_style(GRID)
            .light_line_style(TRANSPARENT)
            .axis_style(INK)
            .x_labels(11)
            .y_labels(11)
            .label_style((FONT, 16).into_font().color(&INK))
            .axis_desc_style((FONT, 18).into_font().color(&INK))
            .x_label_formatter(&tick_format(&unit))
            .y_label_formatter(&tick_format(&unit))
            .x_desc("nominal probability of the chi-square region")
            .y_desc("observed fraction of pairs")
            .draw()?;
        for ((label, pts), style) in curves.iter().zip(CURVE_STYLES.iter().cycle()) {
            let stroke = style.color.stroke_width(2);
            match style.dash {
                Some((dash, gap)) => chart.draw_series(DashedLineSeries::new(
                    pts.iter().copied(),
                    dash,
                    gap,
                    stroke,
                ))?,
                None => chart.draw_series(LineSeries::new(pts.iter().copied(), stroke))?,
            };
            let (style, marker) = (*style, style.marker);
            let markers = pts
                .iter()
                .map(|p| EmptyElement::at(*p) + marker_element(marker, (0, 0), style.color));
            chart
                .draw_series(markers)?
                .label(*label)
                .legend(move |(x, y)| {
                    EmptyElement::at((x, y))
                        + line_element(style, (0, 0), (24, 0))
                        + marker_element(marker, (12, 0), style.color)
                });
        }
        // The diagonal last, dashed: a calibrated curve under it shows through its gaps.
        let (dash, gap) = (10, 6);
        let dashed = DIAGONAL_COLOR.stroke_width(2);
        chart
            .draw_series(DashedLineSeries::new(
                [(0.0, 0.0), (1.0, 1.0)],
                dash,
                gap,
                dashed,
            ))?
            .label(DIAGONAL_LABEL)
            .legend(move |(x, y)| {
                DashedPathElement::new(vec![(x, y), (x + 24, y)], dash / 2, gap / 2, dashed)
            });
        draw_legend(&mut chart, legend_at)?;
        Ok(chart.as_coord_spec().clone())
    })
}

/// The element of a marker, centred at `at` (pixels from the point it is drawn at). It owns
/// its data ('static), as plotters' composition with `+` requires.
fn marker_element<DB: DrawingBackend>(
    marker: Marker,
    at: (i32, i32),
    color: RGBColor,
) -> DynElement<'static, DB, (i32, i32)> {
    let (x, y) = at;
    match marker {
        Marker::Disc(r) => Circle::new(at, r, color.filled()).into_dyn(),
        Marker::Square(h) => {
            Rectangle::new([(x - h, y - h), (x + h, y + h)], color.filled()).into_dyn()
        }
        Marker::Cross(h) => Cross::new(at, h, color.stroke_width(2)).into_dyn(),
    }
}

/// A curve's line from `from` to `to` (pixels from the point it is drawn at), dashed as the
/// style says.
fn line_element<DB: DrawingBackend>(
    style: CurveStyle,
    from: (i32, i32),
    to: (i32, i32),
) -> DynElement<'static, DB, (i32, i32)> {
    let stroke = style.color.stroke_width(2);
    match style.dash {
        Some((dash, gap)) => DashedPathElement::new(vec![from, to], dash, gap, stroke).into_dyn(),
        None => PathElement::new(vec![from, to], stroke).into_dyn(),
    }
}

#[cfg(test)]
mod tests {
    use plotters::coord::CoordTranslate;

    use super::*;
    use crate::plot::tests::{color_near, rgb};
    use crate::plot::{H, W};

    #[test]
    fn reliability_diagram_shows_each_curve_and_the_diagonal() {
        let nominal: Vec<f64> = (0..10).map(|i| 0.05 + 0.1 * i as f64).collect();
        let curves = vec![
            (
                "rotation".to_string(),
                nominal.iter().map(|p| p * p).collect(),
            ),
            (
                "translation".to_string(),
                nominal.iter().map(|p| p.sqrt()).collect(),
            ),
            (
                "pose".to_string(),
                nominal.iter().map(|p| p.powf(1.5)).collect::<Vec<f64>>(),
            ),
        ];
        let plot = ReliabilityInput {
            title: "reliability".into(),
            note: None,
            nominal: &nominal,
            curves: curves.clone(),
        };
        let png = reliability_png(&plot).unwrap();
        let img = image::load_from_memory(&png).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (W, H));
        let (img, map) = draw_reliability(&plot).unwrap();
        let ((x0, y0), (x1, y1)) = (map.translate(&(0.0, 0.0)), map.translate(&(1.0, 1.0)));
        assert_eq!((x1 - x0, y0 - y1), (819, 819), "square");
        for ((_, observed), style) in curves.iter().zip(CURVE_STYLES) {
            let color = style.color;
            for (x, y) in nominal.iter().zip(observed) {
                assert!(color_near(&img, map.translate(&(*x, *y)), 1, |c| c == rgb(color)));
            }
        }
        // The dashed diagonal: some of the pixels along it (dashes of 10 px, gaps of 6).
        let on_diagonal = (0..=20)
            .filter(|i| {
                let t = 0.4 + 0.01 * *i as f64;
                color_near(&img, map.translate(&(t, t)), 1, |c| {
                    c == rgb(DIAGONAL_COLOR)
                })
            })
            .count();
        assert!((8..=20).contains(&on_diagonal), "{on_diagonal}");
    }

    /// Curves that coincide all stay visible: around every point each curve's colour shows,
    /// and between the points each line shows somewhere along the segment.
    #[test]
    fn coinciding_reliability_curves_stay_visible() {
        let nominal: Vec<f64> = (0..10).map(|i| 0.05 + 0.1 * i as f64).collect();
        let observed: Vec<f64> = nominal.iter().map(|p| 0.8 * p).collect();
        let curves = ["rotation", "translation", "pose"]
            .map(|name| (name.to_string(), observed.clone()))
            .to_vec();
        let plot = ReliabilityInput {
            title: "reliability".into(),
            note: None,
            nominal: &nominal,
            curves,
        };
        let (img, map) = draw_reliability(&plot).unwrap();
        for style in CURVE_STYLES {
            let color = rgb(style.color);
            for (x, y) in nominal.iter().zip(&observed) {
                let at = map.translate(&(*x, *y));
                assert!(color_near(&img, at, 7, |c| c == color), "marker at {at:?}");
            }
            // Along the first segment, away from its markers.
            let seen = (0..60)
                .filter(|i| {
                    let t = 0.065 + 0.07 * *i as f64 / 60.0;
                    color_near(&img, map.translate(&(t, 0.8 * t)), 1, |c| c == color)
                })
                .count();
            assert!(seen > 0, "line of {:?}", style.color);
        }
    }
}
