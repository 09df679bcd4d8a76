//! PNG pictures of one snapshot, in memory: the crack pattern ([`render_cracks`], like the
//! paper's Fig. 8 a-f) and the force chains ([`render_forces`], Fig. 8 g-l).
//!
//! Pure Rust and deterministic: tiny-skia draws, text is font8x8's public-domain bitmap
//! glyphs drawn as small squares (no system fonts), and the same input gives the same bytes.
//! The picture frames the nominal sample (0..length by base..height, so a series of
//! snapshots of one case share a frame) grown to hold every particle, with a band above for
//! the water content and a band below for the scale bar.

use tiny_skia::{Color, FillRule, LineCap, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};

use crate::cracks::Crack;
use crate::outcome::{LinkKind, LinkSnapshot, LinkState, PackingInfo, Snapshot, WallId};
use crate::vtk::{link_wall, wall_foot};

/// What a picture looks like.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderOptions {
    /// Width of the image, pixels. Default 1800 (20 px per mm for the 90 mm sample).
    pub width_px: u32,
    /// Longest scale bar, mm. Default 10. A picture of a smaller sample takes the longest
    /// of this and the 1-2-5 lengths below it that fits ([`scale_bar_mm`]).
    pub scale_bar_mm: f64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            width_px: 1800,
            scale_bar_mm: 10.0,
        }
    }
}

/// Why a picture could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RenderError {
    #[error("image of {0} x {1} pixels cannot be made (width 16..=16384)")]
    Size(u32, u32),
    #[error("PNG encoding failed: {0}")]
    Encode(String),
}

/// Soil particles, base particles, broken bonds, debonding, crack outlines.
const SOIL: [u8; 3] = [175, 175, 175];
const BASE: [u8; 3] = [80, 80, 80];
const FAINT_SOIL: [u8; 3] = [228, 228, 228];
/// The colour of a broken soil-soil bond (the paper's green micro-cracks).
pub const GREEN: [u8; 3] = [0, 170, 0];
const DEBOND: [u8; 3] = [235, 130, 0];
const OUTLINE: [u8; 3] = [30, 70, 230];
const TENSION: [u8; 3] = [220, 0, 0];
const COMPRESSION: [u8; 3] = [0, 0, 0];
const INK: [u8; 3] = [0, 0, 0];

/// Disks are drawn at this fraction of their radius, so neighbours stay apart.
const DISK_FILL: f32 = 0.92;
/// Force lines are sorted into this many width classes (one path each).
const WIDTH_CLASSES: usize = 16;
/// The scale bar takes at most this fraction of the sample's width, so that beside its
/// label it stays well inside the picture. Not 1/3 or 2/5: those put the 1-2-5 bars'
/// limits on common sample lengths (15 mm: 5 mm is exactly a third).
const BAR_FRACTION: f64 = 0.35;

/// The scale bar's length, mm: the longest of `preferred` and the 1-2-5 lengths below it
/// (5, 2, 1, 0.5 ... mm) whose bar is at most [`BAR_FRACTION`] of `sample_px`, the width
/// the sample spans in pixels, at `px_per_mm`; the shortest tried (1 um) when none fits.
/// The baseline keeps 10 mm; a 15 mm bar gets 5 mm, a 6 mm bar 2 mm.
pub fn scale_bar_mm(preferred: f64, sample_px: f64, px_per_mm: f64) -> f64 {
    let fits = |mm: f64| mm * px_per_mm <= BAR_FRACTION * sample_px;
    if fits(preferred) {
        return preferred;
    }
    let top = preferred.log10().floor() as i32;
    let mut shortest = preferred;
    for e in (-3..=top).rev() {
        for m in [5.0, 2.0, 1.0] {
            // Rounded to the decade so that labels read `0.5 mm`, not `0.5000000001 mm`.
            let mm = if e >= 0 {
                m * 10f64.powi(e)
            } else {
                m / 10f64.powi(-e)
            };
            if mm >= preferred {
                continue;
            }
            if fits(mm) {
                return mm;
            }
            shortest = mm;
        }
    }
    shortest
}

/// Maps sample coordinates (m, y up) to pixels (y down).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    pub width_px: u32,
    pub height_px: u32,
    /// Pixels per metre.
    pub scale: f64,
    x_lo: f64,
    y_hi: f64,
    left_px: f64,
    top_px: f64,
    /// Size of a font pixel.
    glyph: f32,
}

impl Frame {
    /// The frame of a snapshot (see the module documentation).
    pub fn new(snapshot: &Snapshot, packing: &PackingInfo, opts: &RenderOptions) -> Frame {
        let (mut x_lo, mut x_hi) = (0.0f64, packing.length_m.max(0.0));
        let (mut y_lo, mut y_hi) = (0.0f64, packing.height_m.max(0.0));
        for p in &snapshot.particles {
            x_lo = x_lo.min(p.x_m - p.radius_m);
            x_hi = x_hi.max(p.x_m + p.radius_m);
            y_lo = y_lo.min(p.y_m - p.radius_m);
            y_hi = y_hi.max(p.y_m + p.radius_m);
        }
        if x_hi - x_lo <= 0.0 {
            x_hi = x_lo + 1e-3;
        }
        if y_hi - y_lo <= 0.0 {
            y_hi = y_lo + 1e-3;
        }
        let w = opts.width_px.max(1) as f64;
        let glyph = (w / 600.0).round().max(1.0);
        let margin = (0.02 * w).round().max(4.0);
        let scale = (w - 2.0 * margin) / (x_hi - x_lo);
        let header = 8.0 * glyph * 2.5;
        let footer = 8.0 * glyph * 4.0;
        let height = header + margin + (y_hi - y_lo) * scale + margin + footer;
        Frame {
            width_px: opts.width_px,
            height_px: height.ceil() as u32,
            scale,
            x_lo,
            y_hi,
            left_px: margin,
            top_px: header + margin,
            glyph: glyph as f32,
        }
    }

    /// Pixel coordinates of a point of the sample.
    pub fn px(&self, x_m: f64, y_m: f64) -> (f32, f32) {
        (
            (self.left_px + (x_m - self.x_lo) * self.scale) as f32,
            (self.top_px + (self.y_hi - y_m) * self.scale) as f32,
        )
    }

    fn len(&self, m: f64) -> f32 {
        (m * self.scale) as f32
    }

    /// Top of the footer band (below the sample), pixels.
    fn footer_top(&self) -> f32 {
        self.height_px as f32 - 8.0 * self.glyph * 4.0
    }

    /// The scale bar this frame draws for a preferred length ([`scale_bar_mm`]).
    pub fn scale_bar_mm(&self, preferred: f64) -> f64 {
        let sample_px = self.width_px as f64 - 2.0 * self.left_px;
        scale_bar_mm(preferred, sample_px, self.scale * 1e-3)
    }
}

/// The crack pattern: particles as grey disks (base particles darker), broken soil-soil bonds
/// as green segments across the bond at its contact point (the crack's trace, one bond
/// diameter long, as PFC draws cracks), broken soil-base and soil-wall bonds in orange, each
/// main crack outlined by its principal-axis segment and labelled `C<id> <angle>°`, a scale
/// bar and the water content.
pub fn render_cracks(
    snapshot: &Snapshot,
    packing: &PackingInfo,
    cracks: &[Crack],
    opts: &RenderOptions,
) -> Result<Vec<u8>, RenderError> {
    let frame = Frame::new(snapshot, packing, opts);
    let mut canvas = Canvas::new(frame)?;
    canvas.disks(snapshot, SOIL, BASE);
    canvas.broken_bonds(snapshot, packing);
    for c in cracks {
        canvas.outline(c);
    }
    let mut placed = Vec::new();
    for c in cracks {
        canvas.label(c, &mut placed);
    }
    let title = format!(
        "w = {:.2} %   t = {:.3} s   main cracks: {}",
        snapshot.w_pct,
        snapshot.time_s,
        cracks.len()
    );
    canvas.decorations(&title, opts.scale_bar_mm);
    canvas.png()
}

/// The force chains: every intact bond and touching contact as a line between the centres
/// (to a wall: to the foot on the wall), red in tension and black in compression, its width
/// growing linearly with |normal force| up to half a mean diameter at the largest force;
/// particles faint behind, broken bonds green on top; the water content above, the scale bar
/// and a legend with the largest force below.
pub fn render_forces(
    snapshot: &Snapshot,
    packing: &PackingInfo,
    opts: &RenderOptions,
) -> Result<Vec<u8>, RenderError> {
    let frame = Frame::new(snapshot, packing, opts);
    let mut canvas = Canvas::new(frame)?;
    canvas.disks(snapshot, FAINT_SOIL, FAINT_SOIL);
    let f_max = snapshot
        .links
        .iter()
        .filter(|l| l.state != LinkState::Broken)
        .map(|l| l.normal_force_n.abs())
        .filter(|f| f.is_finite())
        .fold(0.0, f64::max);
    canvas.forces(snapshot, packing, f_max);
    canvas.broken_bonds(snapshot, packing);
    let title = format!("w = {:.2} %   t = {:.3} s", snapshot.w_pct, snapshot.time_s);
    let bar_end = canvas.decorations(&title, opts.scale_bar_mm);
    let legend = format!("red: tension   black: compression   max force {f_max:.2} N");
    canvas.footer_right(&legend, bar_end);
    canvas.png()
}

/// A pixmap and its frame.
struct Canvas {
    frame: Frame,
    pixmap: Pixmap,
}

fn paint(rgb: [u8; 3], alpha: u8, anti_alias: bool) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color(Color::from_rgba8(rgb[0], rgb[1], rgb[2], alpha));
    p.anti_alias = anti_alias;
    p
}

fn stroke(width: f32) -> Stroke {
    Stroke {
        width,
        line_cap: LineCap::Butt,
        ..Stroke::default()
    }
}

/// Particle positions by id, for the links.
fn positions(snapshot: &Snapshot) -> Vec<Option<(f64, f64, f64)>> {
    snapshot
        .index_by_id()
        .into_iter()
        .map(|k| {
            k.map(|k| {
                let p = &snapshot.particles[k as usize];
                (p.x_m, p.y_m, p.radius_m)
            })
        })
        .collect()
}

/// A link in sample coordinates.
#[derive(Debug, Clone, Copy)]
struct LinkGeometry {
    /// Centre of i, and the other end: the centre of j, or i's foot on the wall.
    a: [f64; 2],
    b: [f64; 2],
    /// Contact point (mid-gap on the line of centres; at a wall, the foot).
    contact: [f64; 2],
    /// Unit direction from i towards j or the wall.
    normal: [f64; 2],
}

/// The geometry of a link; `None` when a particle is missing from the snapshot.
fn geometry(
    l: &LinkSnapshot,
    pos: &[Option<(f64, f64, f64)>],
    packing: &PackingInfo,
) -> Option<LinkGeometry> {
    let (xi, yi, ri) = (*pos.get(l.i as usize)?)?;
    let wall = link_wall(l, packing);
    let (b, n) = match wall {
        Some(w) => {
            let n = match w {
                WallId::Left => [-1.0, 0.0],
                WallId::Right => [1.0, 0.0],
                WallId::Base => [0.0, -1.0],
            };
            (wall_foot(w, xi, yi, packing), n)
        }
        None if l.kind == LinkKind::SoilWall => return None,
        None => {
            let (xj, yj, _) = (*pos.get(l.j as usize)?)?;
            let d = ((xj - xi).powi(2) + (yj - yi).powi(2)).sqrt();
            if d <= 0.0 {
                return None;
            }
            ([xj, yj], [(xj - xi) / d, (yj - yi) / d])
        }
    };
    let r = if wall.is_some() {
        ri
    } else {
        ri + 0.5 * l.gap_m
    };
    Some(LinkGeometry {
        a: [xi, yi],
        b,
        contact: [xi + n[0] * r, yi + n[1] * r],
        normal: n,
    })
}

impl Canvas {
    fn new(frame: Frame) -> Result<Canvas, RenderError> {
        let (w, h) = (frame.width_px, frame.height_px);
        if !(16..=16384).contains(&w) || !(1..=16384).contains(&h) {
            return Err(RenderError::Size(w, h));
        }
        let mut pixmap = Pixmap::new(w, h).ok_or(RenderError::Size(w, h))?;
        pixmap.fill(Color::WHITE);
        Ok(Canvas { frame, pixmap })
    }

    /// The picture as PNG: deflate level 3 on the `Up` filter. tiny-skia's own `encode_png`
    /// (png's `Balanced`, deflate level 6) spent 160-250 ms on each 1800 px
    /// baseline picture, most of a case's 4 s of drawing; level 3 on `Up` spends 40-75 ms
    /// for files within 6 % of that size (measured on one cracks and one forces picture;
    /// fdeflate's fastest mode was faster still but made files 1.2-3 times larger).
    fn png(&self) -> Result<Vec<u8>, RenderError> {
        let encode = |e: png::EncodingError| RenderError::Encode(e.to_string());
        // The pixmap stores premultiplied colour; PNG wants it straight.
        let rgba = self.pixmap.clone().take_demultiplied();
        let mut out = Vec::new();
        let mut encoder = png::Encoder::new(&mut out, self.pixmap.width(), self.pixmap.height());
        encoder.set_color(png::ColorType::Rgba);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_deflate_compression(png::DeflateCompression::Level(3));
        encoder.set_filter(png::Filter::Up);
        let mut writer = encoder.write_header().map_err(encode)?;
        writer.write_image_data(&rgba).map_err(encode)?;
        writer.finish().map_err(encode)?;
        Ok(out)
    }

    fn fill(&mut self, pb: PathBuilder, rgb: [u8; 3], alpha: u8, anti_alias: bool) {
        if let Some(path) = pb.finish() {
            self.pixmap.fill_path(
                &path,
                &paint(rgb, alpha, anti_alias),
                FillRule::Winding,
                Transform::identity(),
                None,
            );
        }
    }

    fn stroke(&mut self, pb: PathBuilder, rgb: [u8; 3], alpha: u8, width: f32) {
        if let Some(path) = pb.finish() {
            self.pixmap.stroke_path(
                &path,
                &paint(rgb, alpha, true),
                &stroke(width),
                Transform::identity(),
                None,
            );
        }
    }

    /// Soil disks in `soil`, fixed (base) disks in `base`; one path per colour.
    fn disks(&mut self, snapshot: &Snapshot, soil: [u8; 3], base: [u8; 3]) {
        for (fixed, rgb) in [(false, soil), (true, base)] {
            let mut pb = PathBuilder::new();
            for p in snapshot.particles.iter().filter(|p| p.fixed == fixed) {
                let (x, y) = self.frame.px(p.x_m, p.y_m);
                let r = self.frame.len(p.radius_m) * DISK_FILL;
                if r > 0.0 && x.is_finite() && y.is_finite() {
                    pb.push_circle(x, y, r);
                }
            }
            self.fill(pb, rgb, 255, true);
        }
    }

    /// Broken bonds: a segment across the bond at its contact point, as long as the sum of
    /// the two radii (a wall bond: the particle's diameter); soil-soil green, others orange.
    fn broken_bonds(&mut self, snapshot: &Snapshot, packing: &PackingInfo) {
        let pos = positions(snapshot);
        let width = (self.frame.len(0.25 * packing.mean_radius_m)).max(2.0);
        let (mut green, mut orange) = (PathBuilder::new(), PathBuilder::new());
        for l in snapshot
            .links
            .iter()
            .filter(|l| l.state == LinkState::Broken)
        {
            let Some(LinkGeometry {
                contact: c,
                normal: n,
                ..
            }) = geometry(l, &pos, packing)
            else {
                continue;
            };
            let ri = pos[l.i as usize].map_or(0.0, |p| p.2);
            // Half the trace: the mean of the two radii, or the particle's radius at a wall.
            let half = match link_wall(l, packing) {
                Some(_) => ri,
                None => {
                    let rj = pos.get(l.j as usize).copied().flatten().map_or(ri, |p| p.2);
                    0.5 * (ri + rj)
                }
            };
            let t = [-n[1] * half, n[0] * half];
            let (x0, y0) = self.frame.px(c[0] - t[0], c[1] - t[1]);
            let (x1, y1) = self.frame.px(c[0] + t[0], c[1] + t[1]);
            let pb = if l.kind == LinkKind::SoilSoil {
                &mut green
            } else {
                &mut orange
            };
            pb.move_to(x0, y0);
            pb.line_to(x1, y1);
        }
        self.stroke(orange, DEBOND, 255, width);
        self.stroke(green, GREEN, 255, width);
    }

    /// Intact bonds and contacts as force lines, thin classes first.
    fn forces(&mut self, snapshot: &Snapshot, packing: &PackingInfo, f_max: f64) {
        if f_max <= 0.0 {
            return;
        }
        let pos = positions(snapshot);
        let w_max = self.frame.len(packing.mean_radius_m).max(2.0);
        let w_min = 0.5f32;
        let mut classes: Vec<[PathBuilder; 2]> = (0..WIDTH_CLASSES)
            .map(|_| [PathBuilder::new(), PathBuilder::new()])
            .collect();
        for l in snapshot
            .links
            .iter()
            .filter(|l| l.state != LinkState::Broken)
        {
            let f = l.normal_force_n;
            if f == 0.0 || !f.is_finite() {
                continue;
            }
            let Some(LinkGeometry { a, b, .. }) = geometry(l, &pos, packing) else {
                continue;
            };
            let class = ((f.abs() / f_max * WIDTH_CLASSES as f64).ceil() as usize)
                .clamp(1, WIDTH_CLASSES)
                - 1;
            let (x0, y0) = self.frame.px(a[0], a[1]);
            let (x1, y1) = self.frame.px(b[0], b[1]);
            let pb = &mut classes[class][(f > 0.0) as usize];
            pb.move_to(x0, y0);
            pb.line_to(x1, y1);
        }
        for (k, [compression, tension]) in classes.into_iter().enumerate() {
            let width = w_min + (w_max - w_min) * (k + 1) as f32 / WIDTH_CLASSES as f32;
            self.stroke(compression, COMPRESSION, 255, width);
            self.stroke(tension, TENSION, 255, width);
        }
    }

    /// A main crack's principal-axis segment, with a dot at each end.
    fn outline(&mut self, c: &Crack) {
        let g = self.frame.glyph;
        let (x0, y0) = self.frame.px(c.bottom_x_m, c.bottom_y_m);
        let (x1, y1) = self.frame.px(c.top_x_m, c.top_y_m);
        let mut pb = PathBuilder::new();
        pb.move_to(x0, y0);
        pb.line_to(x1, y1);
        self.stroke(pb, OUTLINE, 170, 2.0 * g);
        for (x, y) in [(x0, y0), (x1, y1)] {
            let mut pb = PathBuilder::new();
            pb.push_circle(x, y, 3.0 * g);
            self.fill(pb, OUTLINE, 170, true);
        }
    }

    /// A main crack's label `C<id> <angle>°` on a white backing, centred above the upper end
    /// of its outline; moved up (then, at the top, down) past the labels already `placed`,
    /// so close cracks keep readable labels.
    fn label(&mut self, c: &Crack, placed: &mut Vec<[f32; 4]>) {
        let g = self.frame.glyph;
        let (x1, y1) = self.frame.px(c.top_x_m, c.top_y_m);
        let label = format!("C{} {:+.1}°", c.id, c.angle_deg);
        let (w, h) = (text_width(&label, g) + 2.0 * g, 10.0 * g);
        let x = (x1 - 0.5 * w).clamp(0.0, (self.frame.width_px as f32 - w).max(0.0));
        // Below the title band (the header is the frame's top minus its margin).
        let y_min = (self.frame.top_px - self.frame.left_px) as f32;
        let y = free_spot([x, y1 - h - 5.0 * g, w, h], y_min, g, placed);
        placed.push([x, y, w, h]);
        if let Some(r) = Rect::from_xywh(x, y, w, h) {
            self.pixmap.fill_rect(
                r,
                &paint([255, 255, 255], 210, false),
                Transform::identity(),
                None,
            );
        }
        self.text(&label, x + g, y + g, OUTLINE);
    }

    /// Title above the sample, scale bar below it; returns the right end of the bar's
    /// label (the left margin when there is no bar), pixels.
    fn decorations(&mut self, title: &str, preferred_bar_mm: f64) -> f32 {
        let g = self.frame.glyph;
        self.text(title, self.frame.left_px as f32, 8.0 * g * 0.75, INK);
        let mut end = self.frame.left_px as f32;
        if preferred_bar_mm > 0.0 && preferred_bar_mm.is_finite() {
            let bar_mm = self.frame.scale_bar_mm(preferred_bar_mm);
            let x = self.frame.left_px as f32;
            let y = self.frame.footer_top() + 8.0 * g * 1.5;
            let len = self.frame.len(bar_mm * 1e-3);
            if let Some(r) = Rect::from_xywh(x, y, len, 2.0 * g) {
                self.pixmap
                    .fill_rect(r, &paint(INK, 255, false), Transform::identity(), None);
            }
            for tick in [x, x + len - g] {
                if let Some(r) = Rect::from_xywh(tick, y - 2.0 * g, g, 6.0 * g) {
                    self.pixmap
                        .fill_rect(r, &paint(INK, 255, false), Transform::identity(), None);
                }
            }
            let label = format!("{bar_mm} mm");
            self.text(&label, x + len + 4.0 * g, y - 3.0 * g, INK);
            end = x + len + 4.0 * g + text_width(&label, g);
        }
        end
    }

    /// Text at the right end of the footer: level with the scale bar's label when it
    /// clears it (`after`: the label's right end) by two characters, else on a line of
    /// its own below (the footer holds both).
    fn footer_right(&mut self, s: &str, after: f32) {
        let g = self.frame.glyph;
        let x = self.frame.width_px as f32 - self.frame.left_px as f32 - text_width(s, g);
        let y = self.frame.footer_top() + 8.0 * g * 1.5 - 3.0 * g;
        let y = if x >= after + 16.0 * g {
            y
        } else {
            y + 10.0 * g
        };
        self.text(s, x.max(0.0), y, INK);
    }

    /// Text in font8x8 glyphs, each font pixel a `glyph`-sized square; top-left at (x, y).
    fn text(&mut self, s: &str, x: f32, y: f32, rgb: [u8; 3]) {
        draw_text(&mut self.pixmap, s, x, y, self.frame.glyph, rgb);
    }
}

/// Draws `s` in font8x8 glyphs, each font pixel a `g`-sized square, top-left at (x, y),
/// without anti-aliasing (crisp at whole-pixel sizes); characters outside Basic Latin and
/// Latin-1 are drawn as `?`. The pictures' own text, and the captions of pictures composed
/// from them (the reproduction report).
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
            &paint(rgb, 255, false),
            FillRule::Winding,
            Transform::identity(),
            None,
        );
    }
}

/// The height at which the rectangle `r` = [x, y, w, h] overlaps none of `placed`: from its
/// own y (at least `y_min`) stepping up by h + gap, then down once the top is reached; its own
/// (clamped) y if no free spot turns up within a few steps per placed rectangle.
fn free_spot(r: [f32; 4], y_min: f32, gap: f32, placed: &[[f32; 4]]) -> f32 {
    let [x, y0, w, h] = r;
    let overlaps = |y: f32| {
        placed
            .iter()
            .any(|p| x < p[0] + p[2] && p[0] < x + w && y < p[1] + p[3] && p[1] < y + h)
    };
    let start = y0.max(y_min);
    let mut y = start;
    let mut step = -(h + gap);
    for _ in 0..4 * (placed.len() + 1) {
        if !overlaps(y) {
            return y;
        }
        if y + step < y_min {
            step = h + gap;
            y = start;
        }
        y += step;
    }
    start
}

/// The 8x8 bitmap of a character (row by row, bit 0 leftmost); `?` for characters outside
/// Basic Latin and Latin-1.
fn glyph(ch: char) -> [u8; 8] {
    use font8x8::legacy::{BASIC_LEGACY, LATIN_LEGACY};
    let c = ch as usize;
    match c {
        0..=127 => BASIC_LEGACY[c],
        0xA0..=0xFF => LATIN_LEGACY[c - 0xA0],
        _ => BASIC_LEGACY['?' as usize],
    }
}

fn text_width(s: &str, g: f32) -> f32 {
    s.chars().count() as f32 * 8.0 * g
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::outcome::ParticleState;

    const R: f64 = 0.3e-3;

    fn packing() -> PackingInfo {
        PackingInfo {
            soil_particles: 60,
            base_particles: 16,
            bonds: 0,
            soil_base_bonds: 0,
            wall_bonds: 0,
            bonds_per_particle: 4.0,
            area_fraction: 0.8,
            length_m: 10e-3,
            height_m: 3.6e-3,
            mean_radius_m: R,
            settle_steps: 0,
            settle_ratio: 0.0,
        }
    }

    /// A 10 x 3.6 mm block: 6 rows of 10 soil particles, 1 mm apart in x (0.5..9.5 mm) and
    /// 0.6 mm in y (0.5..3.5 mm), on 16 fixed base particles below y = 0 (x 0..9.6 mm);
    /// bonds between horizontal neighbours, every third one broken, alternately in tension
    /// and compression.
    fn snapshot() -> Snapshot {
        let mut particles = Vec::new();
        let mut links = Vec::new();
        for row in 0..6u32 {
            for col in 0..10u32 {
                particles.push(ParticleState {
                    id: row * 10 + col,
                    x_m: (0.5 + col as f64) * 1e-3,
                    y_m: (0.5 + 0.6 * row as f64) * 1e-3,
                    radius_m: R,
                    vx_m_s: 0.0,
                    vy_m_s: 0.0,
                    fixed: false,
                });
                if col > 0 {
                    let k = row * 10 + col;
                    links.push(LinkSnapshot {
                        i: k - 1,
                        j: k,
                        kind: LinkKind::SoilSoil,
                        state: if k % 3 == 0 {
                            LinkState::Broken
                        } else {
                            LinkState::Bonded
                        },
                        normal_force_n: if k % 2 == 0 { 2.0 } else { -1.0 },
                        shear_force_n: 0.1,
                        gap_m: 0.4e-3,
                    });
                }
            }
        }
        for b in 0..16u32 {
            particles.push(ParticleState {
                id: 60 + b,
                x_m: (0.3 + 0.6 * b as f64) * 1e-3,
                y_m: -R,
                radius_m: R,
                vx_m_s: 0.0,
                vy_m_s: 0.0,
                fixed: true,
            });
        }
        Snapshot {
            w_pct: 24.5,
            time_s: 0.34,
            step: 1000,
            particles,
            links,
        }
    }

    fn crack() -> Crack {
        Crack {
            id: 1,
            initiation_time_s: 0.3,
            initiation_w_pct: 24.7,
            initiation_x_m: 5e-3,
            initiation_y_m: 0.2e-3,
            bottom_initiated: true,
            angle_deg: -61.0,
            ends_angle_deg: -61.0,
            height_fraction: 0.9,
            length_mm: 3.0,
            mean_width_mm: Some(0.1),
            max_width_mm: Some(0.2),
            microcracks: 5,
            tension_breaks: 5,
            shear_breaks: 0,
            bottom_x_m: 7e-3,
            bottom_y_m: 0.2e-3,
            top_x_m: 5e-3,
            top_y_m: 3.2e-3,
        }
    }

    fn opts() -> RenderOptions {
        RenderOptions {
            width_px: 600,
            scale_bar_mm: 2.0,
        }
    }

    fn rgb_at(png: &[u8], x: f32, y: f32) -> [u8; 3] {
        let pm = Pixmap::decode_png(png).unwrap();
        let c = pm.pixel(x as u32, y as u32).unwrap().demultiply();
        [c.red(), c.green(), c.blue()]
    }

    #[test]
    fn same_input_same_bytes_and_expected_size() {
        let (snap, p) = (snapshot(), packing());
        let a = render_cracks(&snap, &p, &[crack()], &opts()).unwrap();
        let b = render_cracks(&snap, &p, &[crack()], &opts()).unwrap();
        assert_eq!(a, b);
        assert_eq!(&a[1..4], b"PNG");
        let frame = Frame::new(&snap, &p, &opts());
        let pm = Pixmap::decode_png(&a).unwrap();
        assert_eq!((pm.width(), pm.height()), (600, frame.height_px));
        // Frame: x from 0 to the nominal 10 mm (all particles lie inside), 12 px margins:
        // 576 px over 10 mm.
        assert!(
            (frame.scale - 576.0 / 10e-3).abs() < 1e-6,
            "{}",
            frame.scale
        );
        let f1 = render_forces(&snap, &p, &opts()).unwrap();
        assert_eq!(f1, render_forces(&snap, &p, &opts()).unwrap());
        assert_eq!(Pixmap::decode_png(&f1).unwrap().width(), 600);
        // Default width.
        let big = render_cracks(&snap, &p, &[], &RenderOptions::default()).unwrap();
        assert_eq!(Pixmap::decode_png(&big).unwrap().width(), 1800);
    }

    #[test]
    fn broken_bond_is_green_and_disks_grey() {
        let (snap, p) = (snapshot(), packing());
        let png = render_cracks(&snap, &p, &[crack()], &opts()).unwrap();
        let frame = Frame::new(&snap, &p, &opts());
        // Link 2-3 (k = 3) is broken: particles at x = 2.5 and 3.5 mm (gap drawn from the
        // positions: radius 0.3 + half the 0.4 mm gap = 3.0 mm), row 0 at y = 0.5 mm. Its
        // trace is ~4 px wide: the pixel at the contact point is pure green.
        let (x, y) = frame.px(3.0e-3, 0.5e-3);
        assert_eq!(rgb_at(&png, x, y), GREEN);
        // Link 0-1 is intact: no trace between them, white background at x = 1.0 mm.
        let (x, y) = frame.px(1.0e-3, 0.5e-3);
        assert_eq!(rgb_at(&png, x, y), [255, 255, 255]);
        // Particle centres: soil grey, base darker.
        let (x, y) = frame.px(0.5e-3, 0.5e-3);
        assert_eq!(rgb_at(&png, x, y), SOIL);
        let (x, y) = frame.px(0.3e-3, -R);
        assert_eq!(rgb_at(&png, x, y), BASE);
    }

    #[test]
    fn forces_are_red_in_tension_and_black_in_compression() {
        let (snap, p) = (snapshot(), packing());
        let png = render_forces(&snap, &p, &opts()).unwrap();
        let frame = Frame::new(&snap, &p, &opts());
        // Row 0: link 0-1 (k = 1) compressive -1 N, link 1-2 (k = 2) tensile 2 N (the
        // largest: drawn one mean radius wide, ~17 px); sample mid-way, in the white gap.
        let (x, y) = frame.px(1.0e-3, 0.5e-3);
        assert_eq!(rgb_at(&png, x, y), COMPRESSION);
        let (x, y) = frame.px(2.0e-3, 0.5e-3);
        assert_eq!(rgb_at(&png, x, y), TENSION);
    }

    #[test]
    fn text_and_scale_bar_are_drawn() {
        let (snap, p) = (snapshot(), packing());
        let png = render_cracks(&snap, &p, &[], &opts()).unwrap();
        let pm = Pixmap::decode_png(&png).unwrap();
        let frame = Frame::new(&snap, &p, &opts());
        let dark_in = |y0: u32, y1: u32| {
            (y0..y1)
                .any(|y| (0..pm.width()).any(|x| pm.pixel(x, y).unwrap().demultiply().red() < 50))
        };
        // The header holds the water content; the footer the scale bar.
        // (glyph size 1 at 600 px: a 20 px header above a 12 px margin.)
        assert!(dark_in(0, 20));
        assert!(dark_in(frame.footer_top() as u32, frame.height_px));
        // The bar is 2 mm = 115 px long, 2 px thick, starting at the left margin.
        let y = (frame.footer_top() + 8.0 * 1.5) as u32;
        let row: Vec<bool> = (0..pm.width())
            .map(|x| pm.pixel(x, y).unwrap().demultiply().red() < 50)
            .collect();
        let first = row.iter().position(|&d| d).unwrap();
        assert_eq!(first, 12);
        assert!(row[12..12 + 115].iter().all(|&d| d));
    }

    #[test]
    fn the_scale_bar_fits_the_sample() {
        // 1800 px wide, 36 px margins: 1728 px over the sample.
        let bar = |length_mm: f64| scale_bar_mm(10.0, 1728.0, 1728.0 / length_mm);
        assert_eq!(bar(90.0), 10.0);
        assert_eq!(bar(30.0), 10.0);
        // 10 mm is two thirds of a 15 mm sample; 5 mm a third.
        assert_eq!(bar(15.0), 5.0);
        assert_eq!(bar(8.0), 2.0);
        assert_eq!(bar(6.0), 2.0);
        assert_eq!(bar(2.0), 0.5);
        assert_eq!(bar(1.4), 0.2);
        assert_eq!(format!("{}", bar(0.1)), "0.02");
        // Never longer than asked for, even where a longer one would fit.
        assert_eq!(scale_bar_mm(2.0, 1728.0, 1728.0 / 90.0), 2.0);
        assert_eq!(scale_bar_mm(3.0, 1728.0, 1728.0 / 6.0), 2.0);
        // The frame passes its own sizes: the 10 mm test sample at 600 px keeps 2 mm.
        let frame = Frame::new(&snapshot(), &packing(), &opts());
        assert_eq!(frame.scale_bar_mm(2.0), 2.0);
        assert_eq!(frame.scale_bar_mm(10.0), 2.0);
    }

    #[test]
    fn the_force_legend_moves_below_a_bar_it_would_cover() {
        let (snap, p) = (snapshot(), packing());
        let frame = Frame::new(&snap, &p, &opts());
        let dark_in = |png: &[u8], y0: f32, y1: f32, x0: u32| {
            let pm = Pixmap::decode_png(png).unwrap();
            (y0 as u32..y1 as u32)
                .any(|y| (x0..pm.width()).any(|x| pm.pixel(x, y).unwrap().demultiply().red() < 50))
        };
        let top = frame.footer_top();
        // At 600 px the 440 px legend would start at x = 148, left of the bar label's end
        // (12 + 115 + 4 + 32 = 163): it goes to the line below, and right of the label on
        // the bar's line nothing is drawn.
        let forces = render_forces(&snap, &p, &opts()).unwrap();
        assert!(dark_in(&forces, top + 19.0, top + 27.0, 0));
        assert!(!dark_in(&forces, top + 9.0, top + 17.0, 170));
        // The crack picture has no legend: its second line stays empty.
        let cracks = render_cracks(&snap, &p, &[], &opts()).unwrap();
        assert!(!dark_in(&cracks, top + 19.0, top + 27.0, 0));
        // Beside a 1 mm bar at 1800 px (its label ends at 36 + 173 + 12 + 96 = 317 px, the
        // legend starts at 1800 - 36 - 1320 = 444 px) the legend shares the bar's line.
        let wide = RenderOptions {
            width_px: 1800,
            scale_bar_mm: 1.0,
        };
        let frame = Frame::new(&snap, &p, &wide);
        let top = frame.footer_top();
        let forces = render_forces(&snap, &p, &wide).unwrap();
        assert!(dark_in(&forces, top + 27.0, top + 51.0, 600));
        assert!(!dark_in(&forces, top + 57.0, top + 81.0, 0));
    }

    #[test]
    fn glyphs_cover_the_labels() {
        // Every character used in labels has a non-empty bitmap; ° comes from Latin-1.
        for ch in "C1 -61.0° w=24.50% t s mm N |Fn| max:"
            .chars()
            .filter(|c| *c != ' ')
        {
            assert!(glyph(ch).iter().any(|&b| b != 0), "{ch}");
        }
        assert_eq!(glyph('€'), glyph('?'));
    }

    #[test]
    fn labels_step_past_each_other() {
        // Three 50 x 10 labels wanting the same spot at y = 100: the second goes up one step
        // (h + gap = 12) to 88, the third to 76; with the top at 90 the second goes down
        // instead, to 112.
        let mut placed = Vec::new();
        for want in [100.0, 88.0, 76.0] {
            let y = free_spot([10.0, 100.0, 50.0, 10.0], 0.0, 2.0, &placed);
            assert_eq!(y, want);
            placed.push([10.0, y, 50.0, 10.0]);
        }
        let placed = [[10.0, 100.0, 50.0, 10.0]];
        assert_eq!(
            free_spot([10.0, 100.0, 50.0, 10.0], 90.0, 2.0, &placed),
            112.0
        );
        // Side by side: no overlap, no move.
        assert_eq!(
            free_spot([60.0, 100.0, 50.0, 10.0], 0.0, 2.0, &placed),
            100.0
        );
    }

    #[test]
    fn impossible_sizes_are_errors() {
        let o = RenderOptions {
            width_px: 0,
            scale_bar_mm: 10.0,
        };
        assert!(matches!(
            render_cracks(&snapshot(), &packing(), &[], &o),
            Err(RenderError::Size(..))
        ));
    }
}
