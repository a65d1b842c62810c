//! The one way cosmo writes a file: a temp file beside the target, flushed to
//! disk, then renamed over it, so a reader never sees half a file and a crash
//! never leaves a truncated output or checkpoint.

use std::io::Write;
use std::path::Path;

use crate::{Error, Result};

/// Writes `bytes` to `file` atomically (temp file in the same folder + rename).
pub fn write_atomic(file: &Path, bytes: &[u8]) -> Result<()> {
    let name = file
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = file.with_file_name(format!(".{name}.tmp{}", std::process::id()));
    let res = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, file)
    })();
    res.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(file, e)
    })
}
