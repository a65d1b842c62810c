//! SVG to PNG with resvg, fonts from the embedded files only.

use std::sync::{Arc, OnceLock};

use resvg::{tiny_skia, usvg};

use crate::text::{BOLD, REGULAR};

fn fonts() -> Arc<usvg::fontdb::Database> {
    static DB: OnceLock<Arc<usvg::fontdb::Database>> = OnceLock::new();
    DB.get_or_init(|| {
        let mut db = usvg::fontdb::Database::new();
        db.load_font_data(REGULAR.to_vec());
        db.load_font_data(BOLD.to_vec());
        Arc::new(db)
    })
    .clone()
}

/// Rasterises an SVG document at 1 px per SVG unit, on white.
pub fn svg_to_png(svg: &str) -> crate::Result<Vec<u8>> {
    let pixmap = rasterise(svg)?;
    pixmap
        .encode_png()
        .map_err(|e| render_err("PNG encoding", e))
}

/// Rasterises to pixels (RGBA, premultiplied; opaque here since the
/// background is white) for callers that inspect them.
pub fn rasterise(svg: &str) -> crate::Result<tiny_skia::Pixmap> {
    let opt = usvg::Options {
        font_family: "DejaVu Sans".into(),
        fontdb: fonts(),
        ..usvg::Options::default()
    };
    let tree = usvg::Tree::from_str(svg, &opt).map_err(|e| render_err("SVG parsing", e))?;
    let size = tree.size().to_int_size();
    let mut pixmap = tiny_skia::Pixmap::new(size.width(), size.height()).ok_or_else(|| {
        render_err(
            "pixmap",
            format!("cannot allocate {}x{}", size.width(), size.height()),
        )
    })?;
    pixmap.fill(tiny_skia::Color::WHITE);
    resvg::render(
        &tree,
        tiny_skia::Transform::identity(),
        &mut pixmap.as_mut(),
    );
    Ok(pixmap)
}

fn render_err(what: &str, e: impl std::fmt::Display) -> crate::Error {
    crate::Error::Render {
        what: what.into(),
        msg: e.to_string(),
    }
}
