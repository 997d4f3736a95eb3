//! The two figures, drawn with plotters' bitmap backend and an embedded font (a subset of
//! DejaVu Sans, assets/fonts/), encoded as PNG by the `image` crate: `trajectory.png` of
//! `posefm run` (`trajectory`) and the reliability diagram of `posefm eval --plot`
//! (`reliability`). This file holds what both share: the canvas and its heading, the font,
//! the colours, tick labels and the placement of the legend.

mod reliability;
mod trajectory;

pub use reliability::{reliability_png, ReliabilityInput};
pub use trajectory::{trajectory_png, PlotInput};

use std::ops::Range;
use std::sync::OnceLock;

use image::RgbImage;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::{Error, Result};

/// Size of both figures in pixels.
const W: u32 = 1000;
const H: u32 = 1000;
/// Height of the band at the top of both figures that holds the title and the note.
const HEADING_H: u32 = 80;

/// The family name the embedded font is registered under: plotters' default for labels.
const FONT: &str = "sans-serif";
static FONT_BYTES: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans-subset.ttf");

const INK: RGBColor = RGBColor(30, 30, 30);
const GRID: RGBColor = RGBColor(222, 222, 222);
const LEGEND_BORDER: RGBColor = RGBColor(160, 160, 160);
const EST_COLOR: RGBColor = RGBColor(31, 119, 180);
const SIGMA_COLOR: RGBColor = RGBColor(255, 127, 14);
/// Font size of the legends.
const LEGEND_FONT: f64 = 17.0;

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type DrawResult<T> = std::result::Result<
    T,
    DrawingAreaErrorKind<<BitMapBackend<'static> as DrawingBackend>::ErrorType>,
>;
/// Data coordinates (x, y) to pixels of a figure.
type DataToPixel = Cartesian2d<RangedCoordf64, RangedCoordf64>;

/// Paints a white W x H canvas with `paint`; returns the image and what `paint` returned.
fn canvas<T>(what: &str, paint: impl FnOnce(&Area) -> DrawResult<T>) -> Result<(RgbImage, T)> {
    register_font()?;
    let mut pixels = vec![255u8; (W * H * 3) as usize];
    let painted = {
        let root = BitMapBackend::with_buffer(&mut pixels, (W, H)).into_drawing_area();
        paint(&root).and_then(|t| root.present().map(|()| t))
    };
    let t = painted.map_err(|e| Error::Invalid(format!("cannot draw the {what}: {e}")))?;
    let img = RgbImage::from_raw(W, H, pixels)
        .ok_or_else(|| Error::Invalid(format!("the {what} has the wrong pixel count")))?;
    Ok((img, t))
}

/// Makes the embedded font plotters' "sans-serif" (once per process).
fn register_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(Error::Invalid(
            "the plots' embedded font (assets/fonts/DejaVuSans-subset.ttf) does not parse".into(),
        ))
    }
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

/// The title and an optional note line in the top band; returns the area below it.
fn heading<'a>(root: &Area<'a>, title: &str, note: Option<&str>) -> DrawResult<Area<'a>> {
    let (band, body) = root.split_vertically(HEADING_H);
    band.draw_text(title, &(FONT, 26).into_font().color(&INK), (20, 14))?;
    if let Some(note) = note {
        band.draw_text(note, &(FONT, 18).into_font().color(&INK), (20, 50))?;
    }
    Ok(body)
}

/// Pixel offset of `p` from the top left of a plotting area whose last pixel is `px` (y down),
/// as plotters maps the ranges `x` and `y` onto it.
fn to_px(p: (f64, f64), x: &Range<f64>, y: &Range<f64>, px: (u32, u32)) -> (f64, f64) {
    (
        (p.0 - x.start) / (x.end - x.start) * px.0 as f64,
        (y.end - p.1) / (y.end - y.start) * px.1 as f64,
    )
}

/// Size in pixels of plotters' legend box for these labels (its layout: 30 px for the marks,
/// 10 px margins).
fn legend_size(labels: &[&str], font_size: f64) -> Result<(f64, f64)> {
    register_font()?;
    let mut text = MultiLineText::<(i32, i32), &str>::new((0, 0), (FONT, font_size).into_font());
    for l in labels {
        text.push_line(*l);
    }
    let (w, h) = text
        .estimate_dimension()
        .map_err(|e| Error::Invalid(format!("cannot lay out the legend: {e}")))?;
    Ok((f64::from(w + 30 + 20), f64::from(h + 20)))
}

/// The first corner of a plotting area whose last pixel is `px` where a legend of `size` (as
/// plotters places it, 5 px from the edges, plus 5 px clearance) covers none of the pixel
/// polylines `lines`; `None` when every corner does.
fn free_corner(
    lines: &[Vec<(f64, f64)>],
    px: (u32, u32),
    size: (f64, f64),
) -> Option<SeriesLabelPosition> {
    use SeriesLabelPosition::*;
    let (w, h) = (size.0 + 10.0, size.1 + 10.0);
    let (right, bottom) = (px.0 as f64 - w, px.1 as f64 - h);
    let covers = |x0: f64, y0: f64| {
        let inside = |p: (f64, f64)| (x0..=x0 + w).contains(&p.0) && (y0..=y0 + h).contains(&p.1);
        lines.iter().any(|line| {
            line.iter().any(|p| inside(*p))
                || line.windows(2).any(|s| {
                    // Points every 2 px along the segment.
                    let n = ((s[1].0 - s[0].0).hypot(s[1].1 - s[0].1) / 2.0)
                        .ceil()
                        .min(2000.0);
                    (1..n as usize).any(|i| {
                        let t = i as f64 / n;
                        inside((
                            s[0].0 + t * (s[1].0 - s[0].0),
                            s[0].1 + t * (s[1].1 - s[0].1),
                        ))
                    })
                })
        })
    };
    [
        (UpperLeft, 0.0, 0.0),
        (UpperRight, right, 0.0),
        (LowerRight, right, bottom),
        (LowerLeft, 0.0, bottom),
    ]
    .into_iter()
    .find(|(_, x0, y0)| !covers(*x0, *y0))
    .map(|c| c.0)
}

/// Tick labels with the same number of decimals along an axis spanning `range`: enough for
/// plotters' 1-2-5 steps (at times one more), and "0" rather than "-0".
fn tick_format(range: &Range<f64>) -> impl Fn(&f64) -> String {
    let span = (range.end - range.start).abs();
    let decimals = if span > 0.0 {
        (1.0 - span.log10().floor()).max(0.0) as usize
    } else {
        1
    };
    move |v| {
        let s = format!("{v:.decimals$}");
        let unsigned = s.trim_start_matches('-');
        if unsigned.chars().all(|c| c == '0' || c == '.') {
            unsigned.to_string()
        } else {
            s
        }
    }
}

/// A short horizontal line as a legend mark.
fn legend_line(color: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(2))
}

/// The series' legend in a boxed corner.
fn draw_legend<'a>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    at: SeriesLabelPosition,
) -> DrawResult<()> {
    chart
        .configure_series_labels()
        .position(at)
        .background_style(WHITE.mix(0.85))
        .border_style(LEGEND_BORDER)
        .label_font((FONT, LEGEND_FONT).into_font().color(&INK))
        .draw()
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(super) fn rgb(c: RGBColor) -> [u8; 3] {
        [c.0, c.1, c.2]
    }

    /// Whether a pixel within `r` of `(x, y)` is `want` (or passes `want`).
    pub(super) fn color_near(
        img: &RgbImage,
        (x, y): (i32, i32),
        r: i32,
        want: impl Fn([u8; 3]) -> bool,
    ) -> bool {
        (y - r..=y + r).any(|y| {
            (x - r..=x + r).any(|x| {
                x >= 0
                    && y >= 0
                    && img
                        .get_pixel_checked(x as u32, y as u32)
                        .is_some_and(|p| want(p.0))
            })
        })
    }

    #[test]
    fn tick_labels_share_their_decimals() {
        let labels = |r: Range<f64>, ticks: &[f64]| -> Vec<String> {
            ticks.iter().map(tick_format(&r)).collect()
        };
        assert_eq!(labels(0.0..0.0648, &[0.0, 0.02]), ["0.000", "0.020"]);
        assert_eq!(
            labels(-2.6..2.4, &[-0.0, 0.5, -2.5]),
            ["0.0", "0.5", "-2.5"]
        );
        assert_eq!(labels(-4.8..14.9, &[-1e-17, 12.0]), ["0", "12"]);
        assert_eq!(labels(0.0..1.0, &[0.1, 1.0]), ["0.1", "1.0"]);
    }

    #[test]
    fn legend_goes_where_no_line_is() {
        use SeriesLabelPosition::*;
        let px = (800, 600);
        let size = (300.0, 100.0);
        let rising = vec![(0.0, 600.0), (800.0, 0.0)];
        assert!(matches!(
            free_corner(std::slice::from_ref(&rising), px, size),
            Some(UpperLeft)
        ));
        // A segment with no point inside the upper-left box still covers it.
        let across_top = vec![(0.0, 50.0), (800.0, 50.0)];
        assert!(matches!(
            free_corner(std::slice::from_ref(&across_top), px, size),
            Some(LowerRight)
        ));
        let box_ = vec![
            (0.0, 0.0),
            (800.0, 0.0),
            (800.0, 600.0),
            (0.0, 600.0),
            (0.0, 0.0),
        ];
        assert!(free_corner(&[box_], px, size).is_none());
        assert!(free_corner(
            &[rising, vec![(0.0, 550.0), (800.0, 550.0)], across_top],
            px,
            size
        )
        .is_none());
    }
}
