//! `mudcrack render` and `mudcrack export-vtk`: a finished case's pictures drawn again, its
//! snapshots as VTK files.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use mudcrack_engine::render::RenderOptions;
use mudcrack_store::case;

use crate::common::{BadInput, output_dir, print_paths};

#[derive(Debug, clap::Args)]
pub(crate) struct RenderArgs {
    /// Result directory of a finished `mudcrack run` (or a service case directory).
    #[arg(value_name = "DIR")]
    dir: PathBuf,
    /// Redraw only the snapshot nearest to this mean water content, %; default: all.
    #[arg(long, value_name = "PCT")]
    w: Option<f64>,
    /// Width of the pictures, pixels (16..=16384).
    #[arg(long, value_name = "PX", default_value_t = RenderOptions::default().width_px)]
    width: u32,
}

#[derive(Debug, clap::Args)]
pub(crate) struct ExportVtkArgs {
    /// Result directory of a finished `mudcrack run` (or a service case directory).
    #[arg(value_name = "DIR")]
    dir: PathBuf,
}

pub(crate) fn render(args: &RenderArgs) -> anyhow::Result<()> {
    if let Some(w) = args.w
        && !w.is_finite()
    {
        return Err(BadInput("--w: must be a finite water content".into()).into());
    }
    if !(16..=16384).contains(&args.width) {
        return Err(BadInput("--width: must be 16..=16384 pixels".into()).into());
    }
    // A missing case directory fails at once on its summary.json; an existing one must
    // take the pictures before they are drawn.
    if args.dir.is_dir() {
        output_dir("DIR", &args.dir)?;
    }
    let opts = RenderOptions {
        width_px: args.width,
        ..RenderOptions::default()
    };
    // The pictures `run` drew are overwritten in place (the case's files are found by
    // their names): say which, and how wide they were, so a redraw at another width is
    // not a surprise.
    let before = png_widths(&args.dir);
    let paths = case::render_pictures(&args.dir, args.w, &opts)
        .with_context(|| format!("cannot render the case in {}", args.dir.display()))?;
    let mut err = std::io::stderr().lock();
    for p in &paths {
        if let Some(old) = before.iter().find(|(q, _)| q == p).map(|(_, w)| *w) {
            let was = old.map_or_else(String::new, |w| format!(" (was {w} px wide)"));
            let _ = writeln!(err, "replaced {}{was}", p.display());
        }
    }
    print_paths(&paths)
}

pub(crate) fn export_vtk(args: &ExportVtkArgs) -> anyhow::Result<()> {
    // Only in a case directory (else reading fails at once, and leaves no `vtk/` behind).
    if args.dir.join(case::SUMMARY).is_file() {
        output_dir("the VTK directory", &args.dir.join(case::VTK_DIR))?;
    }
    let paths = case::export_vtk(&args.dir)
        .with_context(|| format!("cannot export the case in {}", args.dir.display()))?;
    print_paths(&paths)
}

/// The PNG files of a directory with their widths (from the header; `None` if unreadable).
pub(crate) fn png_widths(dir: &Path) -> Vec<(PathBuf, Option<u32>)> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .map(|p| {
            // The signature (8 bytes), IHDR's length and type (8), then the width (4, BE).
            let mut head = [0u8; 24];
            let width = std::fs::File::open(&p)
                .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut head))
                .ok()
                .map(|()| u32::from_be_bytes([head[16], head[17], head[18], head[19]]));
            (p, width)
        })
        .collect()
}
