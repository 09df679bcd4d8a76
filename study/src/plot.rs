//! Small charts as PNG, in memory: scatter and line series on linear or log10 axes, with
//! ticks, tick labels, axis labels, a title, a legend and optional y error bars.
//!
//! Written for the reproduction report (sigma_t and E against w beside the paper's curves)
//! and meant to be reused for other plots (speed against error). Like the engine's
//! `render` module it uses only tiny-skia and font8x8's public-domain bitmap glyphs: no
//! system fonts, no files, and the same chart gives the same bytes on any machine.
//!
//! ```
//! use mudcrack_study::plot::{Chart, Series, Style};
//! let mut chart = Chart::new("sigma_t against w", "w (%)", "sigma_t (kPa)");
//! chart.series.push(Series::new("paper, Eq. 13", Style::Line)
//!     .with_points((0..=10).map(|k| { let w = 16.0 + k as f64; (w, 680.143 * (-0.124 * w).exp()) })));
//! let png = chart.to_png().unwrap();
//! assert!(png.starts_with(b"\x89PNG"));
//! ```

use tiny_skia::{Color, FillRule, LineCap, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};

/// Why a chart could not be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlotError {
    #[error("chart of {0} x {1} pixels cannot be made (each side 120..=8192)")]
    Size(u32, u32),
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

const INK: [u8; 3] = [0, 0, 0];
const GRID: [u8; 3] = [225, 225, 225];
const WHITE: [u8; 3] = [255, 255, 255];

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
        self.render()?
            .encode_png()
            .map_err(|e| PlotError::Encode(e.to_string()))
    }

    /// The chart as a pixmap (to compose with other pictures).
    pub fn render(&self) -> Result<Pixmap, PlotError> {
        let (w, h) = (self.width_px, self.height_px);
        if !(120..=8192).contains(&w) || !(120..=8192).contains(&h) {
            return Err(PlotError::Size(w, h));
        }
        let mut pm = Pixmap::new(w, h).ok_or(PlotError::Size(w, h))?;
        pm.fill(Color::WHITE);
        // Font pixels per glyph pixel: 2 at the default 900 px width, text 16 px high.
        let g = ((w.min(h * 3 / 2) as f32 / 450.0).round()).max(1.0);
        let xr = resolve_range(
            &self.x,
            self.series
                .iter()
                .flat_map(|s| s.points.iter())
                .map(|p| vec![p.x]),
        );
        let yr = resolve_range(
            &self.y,
            self.series.iter().flat_map(|s| s.points.iter()).map(|p| {
                let mut v = vec![p.y];
                if let Some((lo, hi)) = p.y_err {
                    v.extend([lo, hi]);
                }
                v
            }),
        );
        let xt = ticks(self.x.scale, xr);
        let yt = ticks(self.y.scale, yr);
        let ytl: Vec<String> = yt.iter().map(|t| t.1.clone()).collect();
        let ytw = ytl.iter().map(|s| text_width(s, g)).fold(0.0, f32::max);

        // Layout: title band, then the plot area with room for y tick labels and the
        // vertical y label on the left and x tick labels and label below.
        let line = 8.0 * g;
        let left = 2.0 * line + ytw + 2.0 * g;
        let right = (w as f32 * 0.03).max(2.0 * line);
        let top = if self.title.is_empty() {
            line
        } else {
            3.0 * line
        };
        let bottom = 4.5 * line;
        let area = Area {
            x0: left,
            y0: top,
            x1: w as f32 - right,
            y1: h as f32 - bottom,
            xs: self.x.scale,
            ys: self.y.scale,
            xr,
            yr,
        };
        if area.x1 - area.x0 < 20.0 || area.y1 - area.y0 < 20.0 {
            return Err(PlotError::Size(w, h));
        }
        let mut c = Canvas { pm: &mut pm, g };

        // Grid and ticks.
        let mut grid = PathBuilder::new();
        let mut tick = PathBuilder::new();
        for (v, label) in &xt {
            let x = area.px_x(*v);
            grid.move_to(x, area.y0);
            grid.line_to(x, area.y1);
            tick.move_to(x, area.y1);
            tick.line_to(x, area.y1 + 1.5 * g * 2.0);
            c.text(
                label,
                x - text_width(label, g) / 2.0,
                area.y1 + 4.0 * g,
                INK,
            );
        }
        for (v, label) in &yt {
            let y = area.px_y(*v);
            grid.move_to(area.x0, y);
            grid.line_to(area.x1, y);
            tick.move_to(area.x0 - 3.0 * g, y);
            tick.line_to(area.x0, y);
            c.text(
                label,
                area.x0 - 4.0 * g - text_width(label, g),
                y - 4.0 * g,
                INK,
            );
        }
        c.stroke(grid, GRID, g * 0.5, false);
        c.stroke(tick, INK, g * 0.5, false);
        if let Some(r) = Rect::from_ltrb(area.x0, area.y0, area.x1, area.y1) {
            c.stroke(rect_path(r), INK, g * 0.75, false);
        }

        // Labels and title.
        let xl = &self.x.label;
        c.text(
            xl,
            (area.x0 + area.x1 - text_width(xl, g)) / 2.0,
            area.y1 + 4.0 * g + 2.0 * line,
            INK,
        );
        let yl = &self.y.label;
        c.text_up(yl, g, (area.y0 + area.y1 + text_width(yl, g)) / 2.0, INK);
        let tl = &self.title;
        c.text(tl, (w as f32 - text_width(tl, g)) / 2.0, line, INK);

        // Series, clipped to the plot area.
        let clip = Rect::from_ltrb(area.x0, area.y0, area.x1, area.y1);
        for (k, s) in self.series.iter().enumerate() {
            let rgb = s.color.unwrap_or(PALETTE[k % PALETTE.len()]);
            let pts: Vec<PxPoint> = s
                .points
                .iter()
                .filter_map(|p| {
                    let x = area.try_x(p.x)?;
                    let y = area.try_y(p.y)?;
                    let err = p.y_err.and_then(|(lo, hi)| {
                        Some((area.try_y(lo).unwrap_or(area.y1), area.try_y(hi)?))
                    });
                    Some((x, y, err))
                })
                .collect();
            if matches!(s.style, Style::Line | Style::LineMarkers) && pts.len() > 1 {
                let mut pb = PathBuilder::new();
                pb.move_to(pts[0].0, pts[0].1);
                for p in &pts[1..] {
                    pb.line_to(p.0, p.1);
                }
                c.stroke_clipped(pb, rgb, 1.25 * g, s.dashed, clip);
            }
            let mut bars = PathBuilder::new();
            for (x, _, err) in &pts {
                if let Some((lo, hi)) = err {
                    bars.move_to(*x, *lo);
                    bars.line_to(*x, *hi);
                    bars.move_to(x - 2.5 * g, *lo);
                    bars.line_to(x + 2.5 * g, *lo);
                    bars.move_to(x - 2.5 * g, *hi);
                    bars.line_to(x + 2.5 * g, *hi);
                }
            }
            c.stroke_clipped(bars, rgb, 0.75 * g, false, clip);
            if matches!(s.style, Style::Markers | Style::LineMarkers) {
                for (x, y, _) in &pts {
                    if clip.is_some_and(|r| {
                        *x >= r.left() && *x <= r.right() && *y >= r.top() && *y <= r.bottom()
                    }) {
                        c.marker(s.marker, *x, *y, 3.5 * g, rgb);
                    }
                }
            }
        }
        if self.legend != LegendAt::Hidden && !self.series.is_empty() {
            legend(&mut c, &area, &self.series, self.legend);
        }
        Ok(pm)
    }
}

/// A point in pixels with its error bar's ends (y of low, y of high).
type PxPoint = (f32, f32, Option<(f32, f32)>);

/// The plot area in pixels and the value ranges it shows.
struct Area {
    x0: f32,
    y0: f32,
    x1: f32,
    y1: f32,
    xs: Scale,
    ys: Scale,
    xr: (f64, f64),
    yr: (f64, f64),
}

impl Area {
    fn frac(scale: Scale, r: (f64, f64), v: f64) -> Option<f64> {
        let t = |v: f64| match scale {
            Scale::Linear => Some(v),
            Scale::Log10 => (v > 0.0).then(|| v.log10()),
        };
        let (a, b, v) = (t(r.0)?, t(r.1)?, t(v)?);
        v.is_finite().then(|| (v - a) / (b - a))
    }
    fn try_x(&self, v: f64) -> Option<f32> {
        Area::frac(self.xs, self.xr, v).map(|f| self.x0 + (f as f32) * (self.x1 - self.x0))
    }
    fn try_y(&self, v: f64) -> Option<f32> {
        Area::frac(self.ys, self.yr, v).map(|f| self.y1 - (f as f32) * (self.y1 - self.y0))
    }
    fn px_x(&self, v: f64) -> f32 {
        self.try_x(v).unwrap_or(self.x0)
    }
    fn px_y(&self, v: f64) -> f32 {
        self.try_y(v).unwrap_or(self.y1)
    }
}

/// The axis range: the one given, else the data's (finite values, positive on a log axis)
/// with a 5 % margin (a factor on log axes); a single value gets a range around it.
fn resolve_range(axis: &Axis, values: impl Iterator<Item = Vec<f64>>) -> (f64, f64) {
    if let Some((a, b)) = axis.range
        && a.is_finite()
        && b.is_finite()
        && a < b
        && (axis.scale == Scale::Linear || a > 0.0)
    {
        return (a, b);
    }
    let ok = |v: &f64| v.is_finite() && (axis.scale == Scale::Linear || *v > 0.0);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.flatten().filter(ok) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    match axis.scale {
        Scale::Linear => {
            if !lo.is_finite() {
                return (0.0, 1.0);
            }
            if lo == hi {
                let d = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
                return (lo - d, hi + d);
            }
            let m = 0.05 * (hi - lo);
            (lo - m, hi + m)
        }
        Scale::Log10 => {
            if !lo.is_finite() {
                return (1.0, 10.0);
            }
            if lo == hi {
                return (lo / 2.0, hi * 2.0);
            }
            let m = (hi / lo).powf(0.05);
            (lo / m, hi * m)
        }
    }
}

/// Tick values within the range and their labels.
pub fn ticks(scale: Scale, (lo, hi): (f64, f64)) -> Vec<(f64, String)> {
    match scale {
        Scale::Linear => {
            let step = nice_step((hi - lo) / 6.0);
            let vals = linear_ticks(lo, hi, step);
            vals.into_iter()
                .map(|v| (v, format_tick(v, step)))
                .collect()
        }
        Scale::Log10 => log_ticks(lo, hi)
            .into_iter()
            .map(|v| (v, format_log_tick(v)))
            .collect(),
    }
}

/// The 1-2-5 step nearest above `raw` (a positive, finite number), else 1.
pub fn nice_step(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let e = raw.log10().floor();
    let base = 10f64.powf(e);
    let f = raw / base;
    let m = if f <= 1.0 + 1e-9 {
        1.0
    } else if f <= 2.0 + 1e-9 {
        2.0
    } else if f <= 5.0 + 1e-9 {
        5.0
    } else {
        10.0
    };
    m * base
}

/// Multiples of `step` in [lo, hi]; computed as k * step (not by accumulation) so that
/// 0.1 + 0.2 rounding never shows in a label.
pub fn linear_ticks(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let k0 = (lo / step - 1e-9).ceil() as i64;
    let k1 = (hi / step + 1e-9).floor() as i64;
    (k0..=k1.min(k0 + 1000))
        .map(|k| {
            let v = k as f64 * step;
            if v.abs() < step * 1e-9 { 0.0 } else { v }
        })
        .collect()
}

/// Powers of ten in [lo, hi]; with fewer than three, also their 2 and 5 multiples.
pub fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    if !(lo > 0.0 && hi > lo) {
        return Vec::new();
    }
    let e0 = lo.log10().floor() as i32;
    let e1 = hi.log10().ceil() as i32;
    let inside = |v: &f64| *v >= lo * (1.0 - 1e-9) && *v <= hi * (1.0 + 1e-9);
    let decades: Vec<f64> = (e0..=e1).map(|e| 10f64.powi(e)).filter(inside).collect();
    if decades.len() >= 3 {
        return decades;
    }
    (e0..=e1)
        .flat_map(|e| [1.0, 2.0, 5.0].map(|m| m * 10f64.powi(e)))
        .filter(inside)
        .collect()
}

/// A linear tick label with as many decimals as the step needs.
pub fn format_tick(v: f64, step: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e6).contains(&a) {
        return format!("{v:e}");
    }
    let decimals = (-(step.log10().floor())).max(0.0) as usize;
    format!("{v:.decimals$}")
}

fn format_log_tick(v: f64) -> String {
    if (1e-3..1e5).contains(&v) {
        // Shortest form that round-trips: 0.002, 50, 1000.
        let s = format!("{v}");
        if s.len() <= 8 {
            return s;
        }
    }
    format!("{v:e}")
}

fn legend(c: &mut Canvas, area: &Area, series: &[Series], at: LegendAt) {
    let g = c.g;
    let line = 8.0 * g;
    let row = 1.5 * line;
    let sample = 3.0 * line;
    let wmax = series
        .iter()
        .map(|s| text_width(&s.name, g))
        .fold(0.0, f32::max);
    let bw = sample + 3.0 * g + wmax + 2.0 * line;
    let bh = row * series.len() as f32 + line;
    let pad = line;
    let (bx, by) = match at {
        LegendAt::TopLeft => (area.x0 + pad, area.y0 + pad),
        LegendAt::BottomRight => (area.x1 - pad - bw, area.y1 - pad - bh),
        LegendAt::BottomLeft => (area.x0 + pad, area.y1 - pad - bh),
        _ => (area.x1 - pad - bw, area.y0 + pad),
    };
    if let Some(r) = Rect::from_xywh(bx, by, bw, bh) {
        c.fill(PathBuilder::from_rect(r), WHITE, 235);
        c.stroke(rect_path(r), INK, 0.5 * g, false);
    }
    for (k, s) in series.iter().enumerate() {
        let rgb = s.color.unwrap_or(PALETTE[k % PALETTE.len()]);
        let cy = by + line / 2.0 + row * k as f32 + row / 2.0;
        let x0 = bx + line;
        if matches!(s.style, Style::Line | Style::LineMarkers) {
            let mut pb = PathBuilder::new();
            pb.move_to(x0, cy);
            pb.line_to(x0 + sample, cy);
            c.stroke(pb, rgb, 1.25 * g, s.dashed);
        }
        if matches!(s.style, Style::Markers | Style::LineMarkers) {
            c.marker(s.marker, x0 + sample / 2.0, cy, 3.5 * g, rgb);
        }
        c.text(&s.name, x0 + sample + 3.0 * g, cy - 4.0 * g, INK);
    }
}

fn rect_path(r: Rect) -> PathBuilder {
    let mut pb = PathBuilder::new();
    pb.push_rect(r);
    pb
}

/// Drawing helpers over a pixmap; `g` is the size of one font pixel.
struct Canvas<'a> {
    pm: &'a mut Pixmap,
    g: f32,
}

fn paint(rgb: [u8; 3], alpha: u8) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color_rgba8(rgb[0], rgb[1], rgb[2], alpha);
    p.anti_alias = true;
    p
}

impl Canvas<'_> {
    fn stroke(&mut self, pb: PathBuilder, rgb: [u8; 3], width: f32, dashed: bool) {
        self.stroke_clipped(pb, rgb, width, dashed, None);
    }

    fn stroke_clipped(
        &mut self,
        pb: PathBuilder,
        rgb: [u8; 3],
        width: f32,
        dashed: bool,
        clip: Option<Rect>,
    ) {
        let Some(path) = pb.finish() else { return };
        let mut stroke = Stroke {
            width,
            line_cap: LineCap::Butt,
            ..Stroke::default()
        };
        if dashed {
            stroke.dash = tiny_skia::StrokeDash::new(vec![6.0 * self.g, 4.0 * self.g], 0.0);
        }
        let mask = clip.and_then(|r| {
            let mut m = tiny_skia::Mask::new(self.pm.width(), self.pm.height())?;
            m.fill_path(
                &PathBuilder::from_rect(r),
                FillRule::Winding,
                false,
                Transform::identity(),
            );
            Some(m)
        });
        self.pm.stroke_path(
            &path,
            &paint(rgb, 255),
            &stroke,
            Transform::identity(),
            mask.as_ref(),
        );
    }

    fn fill(&mut self, path: tiny_skia::Path, rgb: [u8; 3], alpha: u8) {
        self.pm.fill_path(
            &path,
            &paint(rgb, alpha),
            FillRule::Winding,
            Transform::identity(),
            None,
        );
    }

    fn marker(&mut self, m: Marker, x: f32, y: f32, r: f32, rgb: [u8; 3]) {
        let mut pb = PathBuilder::new();
        match m {
            Marker::Circle => pb.push_circle(x, y, r),
            Marker::Square => {
                if let Some(rect) = Rect::from_xywh(x - r, y - r, 2.0 * r, 2.0 * r) {
                    pb.push_rect(rect);
                }
            }
            Marker::Triangle => {
                pb.move_to(x, y - 1.2 * r);
                pb.line_to(x + 1.1 * r, y + 0.8 * r);
                pb.line_to(x - 1.1 * r, y + 0.8 * r);
                pb.close();
            }
            Marker::Cross => {
                pb.move_to(x - r, y - r);
                pb.line_to(x + r, y + r);
                pb.move_to(x - r, y + r);
                pb.line_to(x + r, y - r);
                self.stroke(pb, rgb, 0.75 * self.g, false);
                return;
            }
        }
        if let Some(path) = pb.finish() {
            self.fill(path, rgb, 255);
        }
    }

    fn text(&mut self, s: &str, x: f32, y: f32, rgb: [u8; 3]) {
        draw_text(self.pm, s, x, y, self.g, rgb);
    }

    /// Text reading upwards (a y-axis label), its left edge at x = `x`, ending at `y_end`
    /// (the bottom of the text's run).
    fn text_up(&mut self, s: &str, x: f32, y_end: f32, rgb: [u8; 3]) {
        let g = self.g;
        let mut pb = PathBuilder::new();
        for (k, ch) in s.chars().enumerate() {
            let bits = glyph(ch);
            // Rotated 90 degrees counter-clockwise: the glyph's row becomes x, its column -y.
            let y0 = y_end - k as f32 * 8.0 * g;
            for (row, byte) in bits.iter().enumerate() {
                for col in 0..8 {
                    if byte & (1 << col) != 0
                        && let Some(r) =
                            Rect::from_xywh(x + row as f32 * g, y0 - (col as f32 + 1.0) * g, g, g)
                    {
                        pb.push_rect(r);
                    }
                }
            }
        }
        if let Some(path) = pb.finish() {
            self.pm.fill_path(
                &path,
                &paint(rgb, 255),
                FillRule::Winding,
                Transform::identity(),
                None,
            );
        }
    }
}

/// Draws `s` in font8x8 glyphs, each font pixel a `g`-sized square, top-left at (x, y).
/// Characters outside Basic Latin and Latin-1 are drawn as `?`.
pub fn draw_text(pm: &mut Pixmap, s: &str, x: f32, y: f32, g: f32, rgb: [u8; 3]) {
    let mut pb = PathBuilder::new();
    for (k, ch) in s.chars().enumerate() {
        let bits = glyph(ch);
        let x0 = x + k as f32 * 8.0 * g;
        for (row, byte) in bits.iter().enumerate() {
            for col in 0..8 {
                if byte & (1 << col) != 0
                    && let Some(r) = Rect::from_xywh(x0 + col as f32 * g, y + row as f32 * g, g, g)
                {
                    pb.push_rect(r);
                }
            }
        }
    }
    if let Some(path) = pb.finish() {
        pm.fill_path(
            &path,
            &paint(rgb, 255),
            FillRule::Winding,
            Transform::identity(),
            None,
        );
    }
}

/// Width of `s` in pixels at font pixel size `g`.
pub fn text_width(s: &str, g: f32) -> f32 {
    s.chars().count() as f32 * 8.0 * g
}

fn glyph(ch: char) -> [u8; 8] {
    use font8x8::legacy::{BASIC_LEGACY, LATIN_LEGACY};
    let c = ch as usize;
    match c {
        0..=127 => BASIC_LEGACY[c],
        0xA0..=0xFF => LATIN_LEGACY[c - 0xA0],
        _ => BASIC_LEGACY['?' as usize],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_steps_are_one_two_five() {
        assert_eq!(nice_step(0.13), 0.2);
        assert_eq!(nice_step(1.0), 1.0);
        assert_eq!(nice_step(1.7), 2.0);
        assert_eq!(nice_step(3.0), 5.0);
        assert_eq!(nice_step(7.0), 10.0);
        assert_eq!(nice_step(0.0), 1.0);
        assert_eq!(nice_step(f64::NAN), 1.0);
    }

    #[test]
    fn linear_ticks_cover_the_water_content_range_with_clean_labels() {
        // 16.4..26.2 over 6 intervals: raw step 1.63 -> 2, ticks 18, 20, ..., 26.
        let t = ticks(Scale::Linear, (16.4, 26.2));
        let labels: Vec<&str> = t.iter().map(|t| t.1.as_str()).collect();
        assert_eq!(labels, ["18", "20", "22", "24", "26"]);
        // A step of 0.1 must print 0.3, not 0.30000000000000004.
        let t = ticks(Scale::Linear, (0.0, 0.6));
        let labels: Vec<&str> = t.iter().map(|t| t.1.as_str()).collect();
        assert_eq!(labels, ["0.0", "0.1", "0.2", "0.3", "0.4", "0.5", "0.6"]);
        // Negative ranges keep an exact zero.
        let t = linear_ticks(-1.0, 1.0, 0.5);
        assert_eq!(t, [-1.0, -0.5, 0.0, 0.5, 1.0]);
    }

    #[test]
    fn log_ticks_are_decades_or_one_two_five() {
        assert_eq!(log_ticks(0.5, 2000.0), [1.0, 10.0, 100.0, 1000.0]);
        assert_eq!(log_ticks(1.5, 30.0), [2.0, 5.0, 10.0, 20.0]);
        assert!(log_ticks(-1.0, 10.0).is_empty());
        let t = ticks(Scale::Log10, (1e-4, 1.0));
        assert_eq!(t.first().unwrap().1, "1e-4");
        assert_eq!(t.last().unwrap().1, "1");
    }

    #[test]
    fn data_ranges_get_a_margin_and_single_values_a_span() {
        let ax = Axis::default();
        let (a, b) = resolve_range(&ax, [vec![0.0], vec![10.0]].into_iter());
        assert!((a + 0.5).abs() < 1e-12 && (b - 10.5).abs() < 1e-12);
        assert_eq!(resolve_range(&ax, [vec![5.0]].into_iter()), (4.5, 5.5));
        assert_eq!(resolve_range(&ax, std::iter::empty()), (0.0, 1.0));
        // Non-finite values and, on a log axis, non-positive ones are ignored.
        let log = Axis {
            scale: Scale::Log10,
            ..Axis::default()
        };
        let (a, b) = resolve_range(&log, [vec![-1.0, 0.0, 10.0, 1000.0, f64::NAN]].into_iter());
        assert!(a < 10.0 && a > 5.0 && b > 1000.0 && b < 2000.0, "{a} {b}");
        // A given range is used as it is.
        let fixed = Axis {
            range: Some((2.0, 3.0)),
            ..Axis::default()
        };
        assert_eq!(resolve_range(&fixed, [vec![100.0]].into_iter()), (2.0, 3.0));
    }

    fn pixel(pm: &Pixmap, x: f32, y: f32) -> [u8; 3] {
        let p = pm.pixel(x.round() as u32, y.round() as u32).unwrap();
        [p.red(), p.green(), p.blue()]
    }

    /// The chart used below: one red marker at (5, 50) on fixed 0..10 x 0..100 axes.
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

    #[test]
    fn a_marker_lands_where_its_value_maps() {
        let chart = one_marker();
        let pm = chart.render().unwrap();
        assert_eq!((pm.width(), pm.height()), (900, 600));
        // (5, 50) is the centre of the plot area; find the area from its frame: the
        // marker's colour must be at the midpoint of the red pixels' bounding box and the
        // box must be small (a marker, not a line).
        let (mut x0, mut x1, mut y0, mut y1) = (u32::MAX, 0, u32::MAX, 0);
        for y in 0..pm.height() {
            for x in 0..pm.width() {
                let p = pm.pixel(x, y).unwrap();
                if p.red() > 200 && p.green() < 60 && p.blue() < 60 {
                    (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
                }
            }
        }
        assert!(
            x1 >= x0 && x1 - x0 <= 16 && y1 - y0 <= 16,
            "{x0}..{x1} {y0}..{y1}"
        );
        let (cx, cy) = ((x0 + x1) as f32 / 2.0, (y0 + y1) as f32 / 2.0);
        // The frame is black (anti-aliased: dark grey at least): scan left from the marker
        // to the first dark pixel (the y axis) and right to the right edge; the marker sits
        // halfway. Grid lines are light grey and do not count.
        let row = cy.round() as u32;
        let dark = |x: u32| {
            let p = pm.pixel(x, row).unwrap();
            p.red() < 150 && p.green() < 150 && p.blue() < 150
        };
        let left = (0..cx as u32).rev().find(|&x| dark(x)).unwrap();
        let right = (cx as u32..pm.width()).find(|&x| dark(x)).unwrap();
        assert!(
            ((left + right) as f32 / 2.0 - cx).abs() <= 2.0,
            "{left} {cx} {right}"
        );
        assert_eq!(pixel(&pm, cx, cy), [255, 0, 0]);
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
        let pm = chart.render().unwrap();
        let red = pm
            .pixels()
            .iter()
            .any(|p| p.red() > 200 && p.green() < 60 && p.blue() < 60);
        assert!(!red);
    }

    #[test]
    fn same_chart_same_bytes_and_a_decodable_png() {
        let mut chart = Chart::new("E against w", "w (%)", "E (MPa)");
        chart.series.push(
            Series::new("paper", Style::Line)
                .dashed()
                .with_points((0..=20).map(|k| {
                    (
                        16.0 + k as f64 * 0.5,
                        0.736 + 229.3 * (-0.27 * (16.0 + k as f64 * 0.5)).exp(),
                    )
                })),
        );
        chart.series.push(
            Series::new("mudcrack", Style::Markers)
                .marker(Marker::Square)
                .with_error_points([(16.4, 3.0, 2.5, 3.5), (26.2, 0.9, 0.8, 1.0)]),
        );
        let a = chart.to_png().unwrap();
        let b = chart.to_png().unwrap();
        assert_eq!(a, b);
        let pm = Pixmap::decode_png(&a).unwrap();
        assert_eq!((pm.width(), pm.height()), (900, 600));
        // Both series' colours appear (the legend and the data).
        for rgb in [PALETTE[0], PALETTE[1]] {
            assert!(
                pm.pixels()
                    .iter()
                    .any(|p| [p.red(), p.green(), p.blue()] == rgb),
                "{rgb:?} missing"
            );
        }
        // Log axes and an empty chart draw too.
        chart.y.scale = Scale::Log10;
        assert!(chart.to_png().is_ok());
        assert!(Chart::new("", "", "").to_png().is_ok());
        let mut tiny = Chart::new("", "", "");
        tiny.width_px = 10;
        assert_eq!(tiny.render().unwrap_err(), PlotError::Size(10, 600));
    }

    #[test]
    fn text_is_drawn_in_glyph_pixels() {
        let mut pm = Pixmap::new(40, 20).unwrap();
        pm.fill(Color::WHITE);
        draw_text(&mut pm, "I", 0.0, 0.0, 2.0, INK);
        let dark = pm.pixels().iter().filter(|p| p.red() < 128).count();
        // Every set bit of the glyph is one 2 x 2 square, and nothing else is drawn.
        let set: u32 = glyph('I').iter().map(|b| b.count_ones()).sum();
        assert_eq!(dark as u32, set * 4);
        assert_eq!(text_width("abc", 2.0), 48.0);
        assert_eq!(glyph('\u{4e00}'), glyph('?'));
    }
}
