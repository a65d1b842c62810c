//! Writing pictures and pages atomically: a temp file beside the target,
//! then a rename, so a reader never sees half a file.

use std::path::Path;

use crate::scene::EpisodeScene;
use crate::{Error, Result};

/// Writes `bytes` to `path` via a temp file in the same directory and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if path.file_name().is_none() {
        return Err(Error::invalid(
            "output path",
            path.display().to_string(),
            "expected a file name",
        ));
    }
    Ok(vln::atomic::write_atomic(path, bytes)?)
}

/// Picture format chosen by the file extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Svg,
    Png,
}

impl Format {
    pub fn from_path(path: &Path) -> Result<Self> {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
            .as_deref()
        {
            Some("svg") => Ok(Format::Svg),
            Some("png") => Ok(Format::Png),
            _ => Err(Error::invalid(
                "output file",
                path.display().to_string(),
                "expected a .png or .svg extension",
            )),
        }
    }
}

/// Renders the scene in the given format.
pub fn encode_map(scene: &EpisodeScene, format: Format) -> Result<Vec<u8>> {
    let svg = crate::map::render_svg(scene)?;
    match format {
        Format::Svg => Ok(svg.into_bytes()),
        Format::Png => crate::raster::svg_to_png(&svg),
    }
}

/// Renders the scene and writes it to `path` (.svg or .png).
pub fn save_map(scene: &EpisodeScene, path: &Path) -> Result<()> {
    let format = Format::from_path(path)?;
    write_atomic(path, &encode_map(scene, format)?)
}
