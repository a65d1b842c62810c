//! Outputs never overwrite inputs: an output path naming one of the
//! command's input files is refused before anything is read or written.

use std::path::{Path, PathBuf};

/// `p` absolute with links resolved, also when it does not exist yet (then
/// its folder is resolved); as given when neither resolves.
fn resolved(p: &Path) -> PathBuf {
    if let Ok(c) = p.canonicalize() {
        return c;
    }
    let (Some(dir), Some(name)) = (p.parent(), p.file_name()) else {
        return p.to_path_buf();
    };
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    dir.canonicalize()
        .map_or_else(|_| p.to_path_buf(), |d| d.join(name))
}

/// Refuses output `out` (passed as `flag`) when it is one of `inputs`
/// (each with the flag that named it).
pub fn not_an_input(flag: &str, out: &Path, inputs: &[(&str, &Path)]) -> anyhow::Result<()> {
    let o = resolved(out);
    if let Some((name, _)) = inputs.iter().find(|(_, p)| resolved(p) == o) {
        anyhow::bail!(
            "{}: {flag} names the same file as {name}; an output never overwrites an input, write it elsewhere",
            out.display()
        );
    }
    Ok(())
}
