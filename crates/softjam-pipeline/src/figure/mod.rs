//! Drawing figures in the letter's style with plotters: each figure is drawn once as SVG and
//! rasterised to PNG from that SVG (resvg), so the two always show the same thing.

pub mod chart;
pub mod contour;
pub mod maps;
pub mod table;

pub use table::{columns, fit_exponent, read, read_some, thin, Series2};

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    #[error("table {path}: {reason}")]
    Table { path: String, reason: String },
    #[error("figure {path}: {reason}")]
    Draw { path: String, reason: String },
    #[error("{0}")]
    Plot(String),
}

pub type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// Any plotters error as a figure error.
pub fn plot_err<E: std::fmt::Display>(e: E) -> FigureError {
    FigureError::Plot(e.to_string())
}

/// PNG pixels per SVG unit.
const PNG_SCALE: f32 = 2.0;

/// Draws with `f` on a `size` canvas and writes `<stem>.svg` and `<stem>.png`.
pub fn save(
    stem: &Path,
    size: (u32, u32),
    f: impl FnOnce(&Area) -> Result<(), FigureError>,
) -> Result<(), FigureError> {
    let fail = |reason: String| FigureError::Draw {
        path: stem.display().to_string(),
        reason,
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
        f(&root).map_err(|e| match e {
            FigureError::Plot(r) => fail(r),
            other => other,
        })?;
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    std::fs::write(stem.with_extension("svg"), &svg).map_err(|e| fail(e.to_string()))?;
    let png = rasterise(&svg).map_err(fail)?;
    std::fs::write(stem.with_extension("png"), png).map_err(|e| fail(e.to_string()))?;
    Ok(())
}

fn fonts() -> std::sync::Arc<resvg::usvg::fontdb::Database> {
    static DB: std::sync::OnceLock<std::sync::Arc<resvg::usvg::fontdb::Database>> =
        std::sync::OnceLock::new();
    DB.get_or_init(|| {
        let mut db = resvg::usvg::fontdb::Database::new();
        db.load_system_fonts();
        // plotters asks for "sans-serif"; point it at a font this machine has (Debian's
        // DejaVu when present, otherwise the first family found, in a fixed order).
        let mut families: Vec<String> = db
            .faces()
            .flat_map(|f| f.families.iter().map(|(n, _)| n.clone()))
            .collect();
        families.sort();
        let pick = families
            .iter()
            .find(|n| n.as_str() == "DejaVu Sans")
            .or(families.first())
            .cloned();
        if let Some(name) = pick {
            db.set_sans_serif_family(name);
        }
        std::sync::Arc::new(db)
    })
    .clone()
}

/// The SVG as PNG; text is drawn with the system's fonts (none installed: no text).
pub fn rasterise(svg: &str) -> Result<Vec<u8>, String> {
    let opt = resvg::usvg::Options {
        fontdb: fonts(),
        ..Default::default()
    };
    let tree = resvg::usvg::Tree::from_str(svg, &opt).map_err(|e| e.to_string())?;
    let s = tree.size();
    let (w, h) = (
        (s.width() * PNG_SCALE).ceil() as u32,
        (s.height() * PNG_SCALE).ceil() as u32,
    );
    let mut pixmap =
        resvg::tiny_skia::Pixmap::new(w, h).ok_or_else(|| format!("cannot allocate {w}×{h}"))?;
    pixmap.fill(resvg::tiny_skia::Color::WHITE);
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::from_scale(PNG_SCALE, PNG_SCALE),
        &mut pixmap.as_mut(),
    );
    pixmap.encode_png().map_err(|e| e.to_string())
}
