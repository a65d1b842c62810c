//! Helpers shared by the training test files (each includes this module).

use std::path::PathBuf;

/// A fresh, empty temp folder, removed when dropped (also when the test
/// panics). `name` must be unique within its test file; the process id keeps
/// test files running at once apart.
pub struct Tmp(pub PathBuf);

impl Tmp {
    pub fn new(name: &str) -> Self {
        let d = std::env::temp_dir().join(format!("cosmo_{name}_{}", std::process::id()));
        std::fs::remove_dir_all(&d).ok();
        std::fs::create_dir_all(&d).unwrap();
        Tmp(d)
    }
}

impl Drop for Tmp {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.0).ok();
    }
}
