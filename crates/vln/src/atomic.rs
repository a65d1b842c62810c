//! The one way cosmo writes a file: a temp file beside the target, flushed to
//! disk, renamed over it, then the folder flushed too (a rename is only
//! durable once its directory entry is), so a reader never sees half a file
//! and a crash or power cut never leaves a truncated output or checkpoint.
//! A process killed mid-write leaves its temp file (`.NAME.tmpPID`) behind;
//! [`remove_stale_temps`] clears those of dead writers.

use std::io::Write;
use std::path::{Path, PathBuf};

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
        std::fs::rename(&tmp, file)?;
        sync_dir(file.parent())
    })();
    res.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(file, e)
    })
}

/// Flushes a folder's entries (renames, creations, removals) to disk; `None`
/// or an empty path is the current folder.
pub fn sync_dir(dir: Option<&Path>) -> std::io::Result<()> {
    let dir = match dir {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    // Only Unix can open a folder to fsync it; elsewhere renames are
    // flushed with their file (NTFS journals metadata).
    #[cfg(unix)]
    std::fs::File::open(dir)?.sync_all()?;
    #[cfg(not(unix))]
    let _ = dir;
    Ok(())
}

/// The process id a temp file of [`write_atomic`] was written by, if `name`
/// is one (`.NAME.tmpPID`).
fn temp_writer(name: &str) -> Option<u32> {
    let (stem, pid) = name.rsplit_once(".tmp")?;
    if !stem.starts_with('.') || stem.len() < 2 || pid.is_empty() {
        return None;
    }
    pid.parse().ok()
}

/// Removes the temp files in `dir` that killed writers left behind (any
/// `.NAME.tmpPID` not of this process: a folder has one writer at a time, so
/// another pid's temp file is a dead one's) and returns their paths.
pub fn remove_stale_temps(dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(Error::io(dir, e)),
    };
    let mut removed = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| Error::io(dir, e))?.path();
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
        let stale = name
            .as_deref()
            .and_then(temp_writer)
            .is_some_and(|pid| pid != std::process::id());
        if stale && path.is_file() {
            std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
            removed.push(path);
        }
    }
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temp_names_are_recognised_and_others_left_alone() {
        assert_eq!(temp_writer(".last.json.tmp123"), Some(123));
        assert_eq!(temp_writer(".log.jsonl.tmp7"), Some(7));
        for name in [
            "last.json",
            "last.tmp12",
            ".tmp12",
            ".x.tmp",
            ".x.tmpab",
            "x.json.tmp3",
        ] {
            assert_eq!(temp_writer(name), None, "{name}");
        }
    }

    #[test]
    fn stale_temps_go_and_everything_else_stays() {
        let dir = std::env::temp_dir().join(format!("vln_atomic_{}", std::process::id()));
        std::fs::remove_dir_all(&dir).ok();
        std::fs::create_dir_all(&dir).unwrap();
        let own = format!(".mine.json.tmp{}", std::process::id());
        for name in [".last.json.tmp1", "last.json", own.as_str(), "notes.tmp9"] {
            std::fs::write(dir.join(name), b"x").unwrap();
        }
        write_atomic(&dir.join("out.json"), b"{}").unwrap();
        let removed = remove_stale_temps(&dir).unwrap();
        assert_eq!(removed, vec![dir.join(".last.json.tmp1")]);
        let mut left: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, [own.as_str(), "last.json", "notes.tmp9", "out.json"]);
        assert_eq!(std::fs::read(dir.join("out.json")).unwrap(), b"{}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
