//! Charts as PNG, in memory, drawn with plotters: scatter and line series on linear or log10
//! axes, with a title, axis labels, a legend and optional y error bars.
//!
//! Text uses DejaVu Sans embedded in the binary (`assets/DejaVuSans.ttf`, the Bitstream Vera
//! licence beside it, which allows bundling it unchanged), so no system font or fontconfig is
//! needed and the same chart gives the same bytes on any machine.
//!
//! ```
//! use mudcrack_charts::{Chart, Series, Style};
//! let mut chart = Chart::new("sigma_t against w", "w (%)", "sigma_t (kPa)");
//! chart.series.push(Series::new("paper, Eq. 13", Style::Line)
//!     .with_points((0..=10).map(|k| { let w = 16.0 + k as f64; (w, 680.143 * (-0.124 * w).exp()) })));
//! let png = chart.to_png().unwrap();
//! assert!(png.starts_with(b"\x89PNG"));
//! ```

use std::sync::Once;

use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::element::{DashedPathElement, ErrorBar};
use plotters::prelude::*;

/// Why a chart could not be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlotError {
    #[error("chart of {0} x {1} pixels cannot be made (each side 120..=8192)")]
    Size(u32, u32),
    #[error("drawing the chart failed: {0}")]
    Draw(String),
    #[error("PNG encoding failed: {0}")]
    Encode(String),
}

/// How an axis maps values to positions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Scale {
    #[default]
    Linear,
    /// Base-10 logarithmic; values that are not positive are left out.
    Log10,
}

/// One axis: its label, scale and range (`None`: the data's range with a margin).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Axis {
    pub label: String,
    pub scale: Scale,
    pub range: Option<(f64, f64)>,
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// Straight segments between consecutive points (in the order given).
    Line,
    /// A marker at each point.
    Markers,
    /// Both.
    LineMarkers,
}

/// The shape of a series' markers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Marker {
    Circle,
    Square,
    Triangle,
    Cross,
}

/// One data point; `y_err` = (low, high) draws an error bar from low to high.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub y_err: Option<(f64, f64)>,
}

/// A named set of points drawn in one colour.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub name: String,
    pub style: Style,
    /// `None`: the chart's palette colour for the series' position.
    pub color: Option<[u8; 3]>,
    pub marker: Marker,
    /// Dashed line (for reference curves beside data).
    pub dashed: bool,
    pub points: Vec<Point>,
}

impl Series {
    pub fn new(name: impl Into<String>, style: Style) -> Series {
        Series {
            name: name.into(),
            style,
            color: None,
            marker: Marker::Circle,
            dashed: false,
            points: Vec::new(),
        }
    }

    pub fn with_points(mut self, xy: impl IntoIterator<Item = (f64, f64)>) -> Series {
        self.points
            .extend(xy.into_iter().map(|(x, y)| Point { x, y, y_err: None }));
        self
    }

    /// Points with error bars: (x, y, low, high).
    pub fn with_error_points(
        mut self,
        p: impl IntoIterator<Item = (f64, f64, f64, f64)>,
    ) -> Series {
        self.points
            .extend(p.into_iter().map(|(x, y, lo, hi)| Point {
                x,
                y,
                y_err: Some((lo, hi)),
            }));
        self
    }

    pub fn color(mut self, rgb: [u8; 3]) -> Series {
        self.color = Some(rgb);
        self
    }

    pub fn marker(mut self, m: Marker) -> Series {
        self.marker = m;
        self
    }

    pub fn dashed(mut self) -> Series {
        self.dashed = true;
        self
    }
}

/// Colours told apart in print and by most colour-blind readers (Okabe-Ito, then black).
pub const PALETTE: [[u8; 3]; 8] = [
    [0, 114, 178],
    [213, 94, 0],
    [0, 158, 115],
    [204, 121, 167],
    [230, 159, 0],
    [86, 180, 233],
    [240, 228, 66],
    [0, 0, 0],
];

/// Where the legend goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LegendAt {
    #[default]
    TopRight,
    TopLeft,
    BottomRight,
    BottomLeft,
    /// No legend.
    Hidden,
}

/// A chart: axes, series, title, size.
#[derive(Debug, Clone, PartialEq)]
pub struct Chart {
    pub title: String,
    pub x: Axis,
    pub y: Axis,
    pub series: Vec<Series>,
    pub legend: LegendAt,
    pub width_px: u32,
    pub height_px: u32,
}

/// The family name the embedded font is registered under.
const FONT: &str = "sans-serif";

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let bytes = include_bytes!("../assets/DejaVuSans.ttf");
        if plotters::style::register_font(FONT, FontStyle::Normal, bytes).is_err() {
            unreachable!("the embedded font parses");
        }
    });
}

impl Chart {
    /// An empty 900 x 600 chart on linear axes.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Chart {
        Chart {
            title: title.into(),
            x: Axis {
                label: x_label.into(),
                ..Axis::default()
            },
            y: Axis {
                label: y_label.into(),
                ..Axis::default()
            },
            series: Vec::new(),
            legend: LegendAt::default(),
            width_px: 900,
            height_px: 600,
        }
    }

    /// The chart as PNG bytes.
    pub fn to_png(&self) -> Result<Vec<u8>, PlotError> {
        encode_png(self.width_px, self.height_px, &self.to_rgb()?)
    }

    /// Charts of one width stacked top to bottom, as one PNG (a figure of several panels).
    pub fn stacked_png(charts: &[Chart]) -> Result<Vec<u8>, PlotError> {
        let w = charts.first().map_or(0, |c| c.width_px);
        if let Some(c) = charts.iter().find(|c| c.width_px != w) {
            return Err(PlotError::Draw(format!(
                "stacked charts must share a width: {} and {w} pixels",
                c.width_px
            )));
        }
        let mut rgb = Vec::new();
        for c in charts {
            // Rows of equal width: the stack is the panels' pixels one after the other.
            rgb.extend(c.to_rgb()?);
        }
        let h: u32 = charts.iter().map(|c| c.height_px).sum();
        encode_png(w, h, &rgb)
    }

    /// The chart as 8-bit RGB pixels, row by row.
    pub fn to_rgb(&self) -> Result<Vec<u8>, PlotError> {
        let (w, h) = (self.width_px, self.height_px);
        if !(120..=8192).contains(&w) || !(120..=8192).contains(&h) {
            return Err(PlotError::Size(w, h));
        }
        register_font();
        let mut buf = vec![255u8; w as usize * h as usize * 3];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            let x = resolve_range(&self.x, self.series.iter().flat_map(|s| &s.points), |p| {
                vec![p.x]
            });
            let y = resolve_range(&self.y, self.series.iter().flat_map(|s| &s.points), |p| {
                let mut v = vec![p.y];
                v.extend(p.y_err.iter().flat_map(|e| [e.0, e.1]));
                v
            });
            let ranges = (x, y);
            let (x, y) = (x.0..x.1, y.0..y.1);
            match (self.x.scale, self.y.scale) {
                (Scale::Linear, Scale::Linear) => self.draw(&root, ranges, x, y),
                (Scale::Log10, Scale::Linear) => self.draw(&root, ranges, x.log_scale(), y),
                (Scale::Linear, Scale::Log10) => self.draw(&root, ranges, x, y.log_scale()),
                (Scale::Log10, Scale::Log10) => {
                    self.draw(&root, ranges, x.log_scale(), y.log_scale())
                }
            }?;
            root.present().map_err(draw_error)?;
        }
        Ok(buf)
    }

    /// Draws the chart on `root` with the axes `x` and `y`, which show `ranges`.
    fn draw<X, Y>(
        &self,
        root: &DrawingArea<BitMapBackend<'_>, Shift>,
        ranges: ((f64, f64), (f64, f64)),
        x: X,
        y: Y,
    ) -> Result<(), PlotError>
    where
        X: AsRangedCoord<Value = f64>,
        Y: AsRangedCoord<Value = f64>,
        X::CoordDescType: ValueFormatter<f64>,
        Y::CoordDescType: ValueFormatter<f64>,
    {
        // Sizes scale with the chart (16 px axis labels at the default 900 x 600), but not
        // below what stays legible.
        let s = (self.width_px.min(self.height_px * 3 / 2) as f64 / 900.0).max(0.85);
        let px = |v: f64| ((v * s).round() as u32).max(1);
        let font = |size: f64| (FONT, size * s).into_font();
        let mut builder = ChartBuilder::on(root);
        builder
            .margin(px(16.0))
            .x_label_area_size(px(56.0))
            .y_label_area_size(px(80.0));
        if !self.title.is_empty() {
            builder.caption(&self.title, font(20.0));
        }
        let mut chart = builder.build_cartesian_2d(x, y).map_err(draw_error)?;
        let (xs, ys) = (self.x.scale, self.y.scale);
        chart
            .configure_mesh()
            .x_desc(self.x.label.as_str())
            .y_desc(self.y.label.as_str())
            .label_style(font(14.0))
            .axis_desc_style(font(16.0))
            .bold_line_style(RGBColor(225, 225, 225))
            .light_line_style(TRANSPARENT)
            .x_label_formatter(&|v| tick(*v, xs))
            .y_label_formatter(&|v| tick(*v, ys))
            .draw()
            .map_err(draw_error)?;
        // The mesh draws the left and bottom axes; the frame closes the plot area.
        let ((x_lo, x_hi), (y_lo, y_hi)) = ranges;
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(x_lo, y_lo), (x_hi, y_hi)],
                BLACK.stroke_width(1),
            )))
            .map_err(draw_error)?;

        // plotters moves what lies outside the axes onto the plot area's edge: points there
        // are left out, error bars cut at the edge. The ranges are finite (and positive on a
        // log axis), so this leaves out values that are not finite (or not positive) too.
        let inside = |p: &Point| x_lo <= p.x && p.x <= x_hi && y_lo <= p.y && p.y <= y_hi;
        for (k, series) in self.series.iter().enumerate() {
            let [red, green, blue] = series.color.unwrap_or(PALETTE[k % PALETTE.len()]);
            let look = Look {
                line: matches!(series.style, Style::Line | Style::LineMarkers),
                marker: matches!(series.style, Style::Markers | Style::LineMarkers)
                    .then_some(series.marker),
                dashed: series.dashed,
                color: RGBColor(red, green, blue),
                r: px(6.0),
                width: px(2.0),
            };
            let pts: Vec<&Point> = series.points.iter().filter(|p| inside(p)).collect();
            let xy = || pts.iter().map(|p| (p.x, p.y));
            let stroke = look.color.stroke_width(look.width);
            // The legend entry hangs on the series' line, or on an empty series when the
            // series has markers only.
            let entry = if look.line && look.dashed {
                chart.draw_series(DashedLineSeries::new(xy(), px(12.0), px(8.0), stroke))
            } else if look.line {
                chart.draw_series(LineSeries::new(xy(), stroke))
            } else {
                chart.draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
            }
            .map_err(draw_error)?;
            if self.legend != LegendAt::Hidden {
                entry.label(series.name.as_str()).legend(move |(lx, ly)| {
                    // The sample: a short line (dashed or solid) and a marker of the
                    // series' shape. The closure returns one type for every look, so
                    // the sample holds the line and every shape, and what the series
                    // does not draw is transparent.
                    let len = 24;
                    let ink = |on: bool| {
                        if on {
                            look.color.to_rgba()
                        } else {
                            TRANSPARENT
                        }
                    };
                    // A dash as long as the line with no gap is a solid line.
                    let (dash, gap) = if look.dashed { (6, 4) } else { (len as u32, 0) };
                    let shape = |m: Marker| ink(look.marker == Some(m)).filled();
                    let (r, ri, mid) = (look.r, look.r as i32, (len / 2, 0));
                    let cross = ink(look.marker == Some(Marker::Cross)).stroke_width(2);
                    EmptyElement::at((lx, ly))
                        + DashedPathElement::new(
                            vec![(0, 0), (len, 0)],
                            dash,
                            gap,
                            ink(look.line).stroke_width(look.width),
                        )
                        + Circle::new(mid, r, shape(Marker::Circle))
                        + Rectangle::new(
                            [(mid.0 - ri, -ri), (mid.0 + ri, ri)],
                            shape(Marker::Square),
                        )
                        + TriangleMarker::new(mid, r + 1, shape(Marker::Triangle))
                        + Cross::new(mid, r, cross)
                });
            }
            let bars = pts.iter().filter_map(|p| {
                let (lo, hi) = p.y_err?;
                let style = look.color.stroke_width(px(1.5));
                let (lo, hi) = (lo.max(y_lo), hi.min(y_hi));
                Some(ErrorBar::new_vertical(p.x, lo, p.y, hi, style, 2 * look.r))
            });
            chart.draw_series(bars).map_err(draw_error)?;
            let (r, ri, fill) = (look.r, look.r as i32, look.color.filled());
            match look.marker {
                None => Ok(()),
                Some(Marker::Circle) => chart
                    .draw_series(xy().map(|c| Circle::new(c, r, fill)))
                    .map(|_| ()),
                Some(Marker::Square) => chart
                    .draw_series(xy().map(|c| {
                        EmptyElement::at(c) + Rectangle::new([(-ri, -ri), (ri, ri)], fill)
                    }))
                    .map(|_| ()),
                Some(Marker::Triangle) => chart
                    .draw_series(xy().map(|c| TriangleMarker::new(c, r + 1, fill)))
                    .map(|_| ()),
                Some(Marker::Cross) => chart
                    .draw_series(xy().map(|c| Cross::new(c, r, look.color.stroke_width(2))))
                    .map(|_| ()),
            }
            .map_err(draw_error)?;
        }
        if self.legend != LegendAt::Hidden && !self.series.is_empty() {
            let at = match self.legend {
                LegendAt::TopLeft => SeriesLabelPosition::UpperLeft,
                LegendAt::BottomRight => SeriesLabelPosition::LowerRight,
                LegendAt::BottomLeft => SeriesLabelPosition::LowerLeft,
                _ => SeriesLabelPosition::UpperRight,
            };
            chart
                .configure_series_labels()
                .position(at)
                .label_font(font(14.0))
                .background_style(WHITE.mix(0.92))
                .border_style(BLACK)
                .draw()
                .map_err(draw_error)?;
        }
        Ok(())
    }
}

/// How a series looks, for its legend entry.
#[derive(Clone, Copy)]
struct Look {
    line: bool,
    marker: Option<Marker>,
    dashed: bool,
    color: RGBColor,
    r: u32,
    width: u32,
}

/// The data's range on an axis (finite values, positive on a log axis) with a 5 % margin (a
/// factor on log axes); a single value gets a range around it; a given range is used as it
/// is.
fn resolve_range<'a>(
    axis: &Axis,
    points: impl Iterator<Item = &'a Point>,
    values: impl Fn(&Point) -> Vec<f64>,
) -> (f64, f64) {
    let log = axis.scale == Scale::Log10;
    if let Some((a, b)) = axis.range
        && a.is_finite()
        && b.is_finite()
        && a < b
        && (!log || a > 0.0)
    {
        return (a, b);
    }
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in points.flat_map(values) {
        if v.is_finite() && (!log || v > 0.0) {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    let (a, b) = match (lo.is_finite(), lo == hi, log) {
        (false, _, false) => (0.0, 1.0),
        (false, _, true) => (1.0, 10.0),
        (true, true, false) => {
            let d = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
            (lo - d, hi + d)
        }
        (true, true, true) => (lo / 2.0, hi * 2.0),
        (true, false, false) => {
            let m = 0.05 * (hi - lo);
            (lo - m, hi + m)
        }
        (true, false, true) => {
            let m = (hi / lo).powf(0.05);
            (lo / m, hi * m)
        }
    };
    // Values near f64's limits (a target of 1.8e308 kPa) overflow the margin to infinity, and
    // an axis with an infinite end never finishes its ticks: drop the margin, and halve a
    // span that is itself past the limit.
    let usable = |a: f64, b: f64| a.is_finite() && b.is_finite() && (b - a).is_finite() && a < b;
    if usable(a, b) && (!log || a > 0.0) {
        (a, b)
    } else if usable(lo, hi) {
        (lo, hi)
    } else {
        (lo / 2.0, hi / 2.0)
    }
}

/// A tick label: the value rounded to 12 significant digits (so that a step of 0.1 prints
/// 0.3, not 0.30000000000000004) in its shortest form, with an exponent when very large or
/// small (1e-4). On a log axis, whose grid has every 1..9 x 10^k, only 1, 2 and 5 x 10^k are
/// labelled: the labels of 80, 90 and 100 would run into each other.
fn tick(v: f64, scale: Scale) -> String {
    let v = format!("{v:.11e}").parse::<f64>().unwrap_or(v);
    if scale == Scale::Log10 && v > 0.0 {
        let mantissa = v / 10f64.powf(v.log10().floor());
        if ![1.0, 2.0, 5.0].iter().any(|m| (mantissa - m).abs() < 1e-6) {
            return String::new();
        }
    }
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

fn draw_error(e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw(e.to_string())
}

/// 8-bit RGB pixels of `w` x `h` as PNG bytes.
fn encode_png(w: u32, h: u32, rgb: &[u8]) -> Result<Vec<u8>, PlotError> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()
        .and_then(|mut wr| wr.write_image_data(rgb))
        .map_err(|e| PlotError::Encode(e.to_string()))?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn red(p: [u8; 3]) -> bool {
        p[0] > 200 && p[1] < 60 && p[2] < 60
    }

    /// One red marker at (5, 50) on fixed 0..10 x 0..100 axes, no legend.
    fn one_marker() -> Chart {
        let mut chart = Chart::new("t", "x", "y");
        chart.x.range = Some((0.0, 10.0));
        chart.y.range = Some((0.0, 100.0));
        chart.legend = LegendAt::Hidden;
        chart.series.push(
            Series::new("a", Style::Markers)
                .color([255, 0, 0])
                .with_points([(5.0, 50.0)]),
        );
        chart
    }

    /// The centre of the pixels of one colour, if any.
    fn centre(rgb: &[u8], w: u32, is: impl Fn([u8; 3]) -> bool) -> Option<(f64, f64)> {
        let (mut n, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for (i, p) in rgb.chunks(3).enumerate() {
            if is([p[0], p[1], p[2]]) {
                n += 1.0;
                sx += (i as u32 % w) as f64;
                sy += (i as u32 / w) as f64;
            }
        }
        (n > 0.0).then(|| (sx / n, sy / n))
    }

    #[test]
    fn a_marker_lands_where_its_value_maps() {
        // A red marker at the middle of two blue ones, on linear and on log axes: (5, 50)
        // between (1, 10) and (9, 90); (10, 10) between (1, 1) and (100, 100) on log10 axes.
        let blue = |p: [u8; 3]| p[0] < 60 && p[1] < 60 && p[2] > 200;
        for (log, mid, ends) in [
            (false, (5.0, 50.0), [(1.0, 10.0), (9.0, 90.0)]),
            (true, (10.0, 10.0), [(1.0, 1.0), (100.0, 100.0)]),
        ] {
            let mut chart = one_marker();
            if log {
                chart.x = Axis {
                    scale: Scale::Log10,
                    range: Some((0.5, 200.0)),
                    ..Axis::default()
                };
                chart.y = chart.x.clone();
            }
            chart.series[0].points[0] = Point {
                x: mid.0,
                y: mid.1,
                y_err: None,
            };
            for (k, end) in ends.into_iter().enumerate() {
                chart.series.push(
                    Series::new(format!("end {k}"), Style::Markers)
                        .color([0, 0, 255])
                        .with_points([end]),
                );
            }
            let w = chart.width_px;
            let rgb = chart.to_rgb().unwrap();
            let (rx, ry) = centre(&rgb, w, red).unwrap();
            // Each blue marker alone: split the picture at the red marker.
            let half = |left: bool| {
                let (mut n, mut sx, mut sy) = (0.0, 0.0, 0.0);
                for (i, p) in rgb.chunks(3).enumerate() {
                    let x = (i as u32 % w) as f64;
                    if blue([p[0], p[1], p[2]]) && (x < rx) == left {
                        n += 1.0;
                        sx += x;
                        sy += (i as u32 / w) as f64;
                    }
                }
                (sx / n, sy / n)
            };
            let (a, b) = (half(true), half(false));
            assert!(
                ((a.0 + b.0) / 2.0 - rx).abs() < 1.5 && ((a.1 + b.1) / 2.0 - ry).abs() < 1.5,
                "log {log}: {a:?} {b:?} vs ({rx}, {ry})"
            );
            // Up and to the right: larger values, higher on the picture.
            assert!(a.0 < rx && a.1 > ry, "log {log}: {a:?} ({rx}, {ry})");
        }
    }

    #[test]
    fn points_outside_the_axes_or_not_finite_are_not_drawn() {
        let mut chart = one_marker();
        chart.series[0].points = vec![
            Point {
                x: 50.0,
                y: 50.0,
                y_err: None,
            },
            Point {
                x: f64::NAN,
                y: 1.0,
                y_err: None,
            },
            Point {
                x: 1.0,
                y: f64::INFINITY,
                y_err: None,
            },
        ];
        let rgb = chart.to_rgb().unwrap();
        assert!(!rgb.chunks(3).any(|p| red([p[0], p[1], p[2]])));
        // On a log axis a value that is not positive is left out too.
        chart.y.scale = Scale::Log10;
        chart.y.range = Some((1.0, 100.0));
        chart.series[0].points = vec![Point {
            x: 5.0,
            y: 0.0,
            y_err: None,
        }];
        let rgb = chart.to_rgb().unwrap();
        assert!(!rgb.chunks(3).any(|p| red([p[0], p[1], p[2]])));
    }

    #[test]
    fn same_chart_same_bytes_a_decodable_png_and_every_series_drawn() {
        let mut chart = Chart::new("E against w", "w (%)", "E (MPa)");
        chart.series.push(
            Series::new("paper", Style::Line)
                .dashed()
                .with_points((0..=20).map(|k| {
                    let w = 16.0 + k as f64 * 0.5;
                    (w, 0.736 + 229.3 * (-0.27 * w).exp())
                })),
        );
        chart.series.push(
            Series::new("mudcrack", Style::Markers)
                .marker(Marker::Square)
                .with_error_points([(16.4, 3.0, 2.5, 3.5), (26.2, 0.9, 0.8, 1.0)]),
        );
        let a = chart.to_png().unwrap();
        assert_eq!(a, chart.to_png().unwrap());
        let pm = tiny_skia::Pixmap::decode_png(&a).unwrap();
        assert_eq!((pm.width(), pm.height()), (900, 600));
        for rgb in [PALETTE[0], PALETTE[1]] {
            assert!(
                pm.pixels()
                    .iter()
                    .any(|p| [p.red(), p.green(), p.blue()] == rgb),
                "{rgb:?} missing"
            );
        }
        // Log axes and an empty chart draw too; a chart too small is refused.
        chart.x.scale = Scale::Log10;
        chart.y.scale = Scale::Log10;
        assert!(chart.to_png().is_ok());
        assert!(Chart::new("", "", "").to_png().is_ok());
        let mut tiny = Chart::new("", "", "");
        tiny.width_px = 10;
        assert_eq!(tiny.to_png().unwrap_err(), PlotError::Size(10, 600));
    }

    #[test]
    fn the_legend_shows_only_when_asked() {
        let mut chart = one_marker();
        let hidden = chart.to_rgb().unwrap();
        chart.legend = LegendAt::TopLeft;
        let shown = chart.to_rgb().unwrap();
        // The legend's marker sample is a second red blob, far from the data point.
        let reds = |rgb: &[u8]| rgb.chunks(3).filter(|p| red([p[0], p[1], p[2]])).count();
        assert!(
            reds(&shown) > reds(&hidden) + 20,
            "{} {}",
            reds(&shown),
            reds(&hidden)
        );
    }

    #[test]
    fn values_at_the_limits_of_f64_get_a_finite_range() {
        let pts = |v: &[f64]| -> Vec<Point> {
            v.iter()
                .map(|&y| Point {
                    x: 0.0,
                    y,
                    y_err: None,
                })
                .collect()
        };
        let r = |axis: &Axis, v: &[f64]| resolve_range(axis, pts(v).iter(), |p| vec![p.y]);
        let lin = Axis::default();
        // A margin of 5 % would take f64::MAX to infinity.
        assert_eq!(r(&lin, &[5e-324, f64::MAX]), (5e-324, f64::MAX));
        assert_eq!(
            r(&lin, &[-f64::MAX, f64::MAX]),
            (-f64::MAX / 2.0, f64::MAX / 2.0)
        );
        let log = Axis {
            scale: Scale::Log10,
            ..Axis::default()
        };
        assert_eq!(r(&log, &[5e-324, f64::MAX]), (5e-324, f64::MAX));
    }

    #[test]
    fn data_ranges_get_a_margin_and_single_values_a_span() {
        let pts = |v: &[f64]| -> Vec<Point> {
            v.iter()
                .map(|&x| Point {
                    x,
                    y: 0.0,
                    y_err: None,
                })
                .collect()
        };
        let r = |axis: &Axis, v: &[f64]| resolve_range(axis, pts(v).iter(), |p| vec![p.x]);
        let lin = Axis::default();
        let (a, b) = r(&lin, &[0.0, 10.0]);
        assert!((a + 0.5).abs() < 1e-12 && (b - 10.5).abs() < 1e-12);
        assert_eq!(r(&lin, &[5.0]), (4.5, 5.5));
        assert_eq!(r(&lin, &[]), (0.0, 1.0));
        let log = Axis {
            scale: Scale::Log10,
            ..Axis::default()
        };
        let (a, b) = r(&log, &[-1.0, 0.0, 10.0, 1000.0, f64::NAN]);
        assert!(a < 10.0 && a > 5.0 && b > 1000.0 && b < 2000.0, "{a} {b}");
        let fixed = Axis {
            range: Some((2.0, 3.0)),
            ..Axis::default()
        };
        assert_eq!(r(&fixed, &[100.0]), (2.0, 3.0));
    }

    #[test]
    fn tick_labels_are_short() {
        let lin = Scale::Linear;
        assert_eq!(tick(0.30000000000000004, lin), "0.3");
        assert_eq!(tick(18.0, lin), "18");
        assert_eq!(tick(1e-4, lin), "1e-4");
        assert_eq!(tick(250000.0, lin), "2.5e5");
        assert_eq!(tick(0.0, lin), "0");
        // Log axes label 1, 2 and 5 of each decade.
        let log = Scale::Log10;
        let labels: Vec<String> = [10.0, 20.0, 30.0, 50.0, 90.0, 100.0, 0.2000000000000001]
            .iter()
            .map(|v| tick(*v, log))
            .collect();
        assert_eq!(labels, ["10", "20", "", "50", "", "100", "0.2"]);
    }
}
