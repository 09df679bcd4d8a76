//! The report's pictures: cases' snapshots side by side with captions, scaled down.

use super::*;

/// Shrinks a picture to `width` pixels wide by averaging each output pixel's footprint (a
/// box filter: thin crack lines fade instead of vanishing, as with point sampling).
pub fn downscale(src: &Pixmap, width: u32) -> Pixmap {
    if width >= src.width() {
        return src.clone();
    }
    let (sw, sh) = (src.width() as usize, src.height() as usize);
    let width = width.max(1) as usize;
    let height = ((sh * width + sw / 2) / sw).max(1);
    let mut out = Pixmap::new(width as u32, height as u32).expect("a positive size");
    let data = src.data();
    let dst = out.data_mut();
    for y in 0..height {
        let (y0, y1) = (
            y * sh / height,
            ((y + 1) * sh / height).max(y * sh / height + 1),
        );
        for x in 0..width {
            let (x0, x1) = (
                x * sw / width,
                ((x + 1) * sw / width).max(x * sw / width + 1),
            );
            let mut acc = [0u64; 4];
            for sy in y0..y1.min(sh) {
                for sx in x0..x1.min(sw) {
                    let i = 4 * (sy * sw + sx);
                    for (a, d) in acc.iter_mut().zip(&data[i..i + 4]) {
                        *a += *d as u64;
                    }
                }
            }
            let n = ((y1.min(sh) - y0) * (x1.min(sw) - x0)) as u64;
            let o = 4 * (y * width + x);
            for (d, a) in dst[o..o + 4].iter_mut().zip(acc) {
                // Premultiplied channels average to a valid premultiplied pixel.
                *d = ((a + n / 2) / n) as u8;
            }
        }
    }
    out
}

/// One row of a composite: its title and its cells (caption, picture file).
pub type Row = (String, Vec<(String, Option<PathBuf>)>);

/// A grid of pictures: one row per (title, cells), each cell (caption, picture file).
/// Missing pictures are grey boxes. Written as PNG to `out`.
pub fn composite(rows: &[Row], cell_w: u32, out: &Path) -> anyhow::Result<()> {
    let g = 2.0f32;
    let line = (8.0 * g) as u32;
    let gap = 8u32;
    let cols = rows.iter().map(|r| r.1.len()).max().unwrap_or(1).max(1) as u32;
    let mut loaded: Vec<Vec<Option<Pixmap>>> = Vec::new();
    let mut heights = Vec::new();
    for (_, cells) in rows {
        let pics: Vec<Option<Pixmap>> = cells
            .iter()
            .map(|(_, p)| {
                p.as_ref()
                    .and_then(|p| Pixmap::load_png(p).ok())
                    .map(|pm| downscale(&pm, cell_w))
            })
            .collect();
        let h = pics
            .iter()
            .flatten()
            .map(|p| p.height())
            .max()
            .unwrap_or(cell_w / 3);
        heights.push(h);
        loaded.push(pics);
    }
    let width = gap + cols * (cell_w + gap);
    let height: u32 = gap + heights.iter().map(|h| 2 * line + 8 + h + gap).sum::<u32>();
    let mut pm = Pixmap::new(width, height.max(1)).context("picture too large")?;
    pm.fill(Color::WHITE);
    let mut y = gap;
    for ((title, cells), (pics, h)) in rows.iter().zip(loaded.iter().zip(&heights)) {
        draw_text(&mut pm, title, gap as f32, y as f32, g, [0, 0, 0]);
        y += line + 4;
        for (k, ((caption, _), pic)) in cells.iter().zip(pics).enumerate() {
            let x = gap + k as u32 * (cell_w + gap);
            draw_text(&mut pm, caption, x as f32, y as f32, g * 0.75, [60, 60, 60]);
            let top = y + line;
            match pic {
                Some(p) => pm.draw_pixmap(
                    x as i32,
                    top as i32,
                    p.as_ref(),
                    &tiny_skia::PixmapPaint::default(),
                    tiny_skia::Transform::identity(),
                    None,
                ),
                None => {
                    if let Some(r) =
                        tiny_skia::Rect::from_xywh(x as f32, top as f32, cell_w as f32, *h as f32)
                    {
                        let mut paint = tiny_skia::Paint::default();
                        paint.set_color_rgba8(230, 230, 230, 255);
                        pm.fill_rect(r, &paint, tiny_skia::Transform::identity(), None);
                        draw_text(
                            &mut pm,
                            "no picture",
                            x as f32 + 8.0,
                            top as f32 + 8.0,
                            g,
                            [90, 90, 90],
                        );
                    }
                }
            }
        }
        y += line + 4 + h + gap;
    }
    let bytes = pm.encode_png().context("cannot encode a PNG")?;
    std::fs::write(out, bytes).with_context(|| format!("cannot write {}", out.display()))
}

// ---------------------------------------------------------------------------------------
// The document.

/// The snapshots of one case: rows of (crack pattern, force chains) by water content.
pub(crate) fn sequence(images: &Path, key: &str, c: &CaseData) -> anyhow::Result<Option<PathBuf>> {
    let mut ws: Vec<(f64, String)> = std::fs::read_dir(&c.dir)
        .map(|rd| {
            rd.filter_map(|e| {
                let name = e.ok()?.file_name().into_string().ok()?;
                let w = name
                    .strip_prefix("cracks_w")?
                    .strip_suffix(".png")?
                    .to_string();
                Some((w.parse().ok()?, w))
            })
            .collect()
        })
        .unwrap_or_default();
    if ws.is_empty() {
        return Ok(None);
    }
    // Wettest first: the order of drying.
    ws.sort_by(|a, b| b.0.total_cmp(&a.0));
    let rows: Vec<Row> = ws
        .iter()
        .enumerate()
        .map(|(i, (_, w))| {
            let cr = c.dir.join(format!("cracks_w{w}.png"));
            let fo = c.dir.join(format!("forces_w{w}.png"));
            (
                format!("({}) w = {w} %", letter(i)),
                vec![
                    ("crack pattern".to_string(), cr.is_file().then_some(cr)),
                    ("force chains".to_string(), fo.is_file().then_some(fo)),
                ],
            )
        })
        .collect();
    let path = images.join(format!("{key}_sequence.png"));
    // Half-width cells: 7 snapshots x 2 pictures of force chains at full width made a 5 MB PNG.
    composite(&rows, 480, &path)?;
    Ok(Some(path))
}
