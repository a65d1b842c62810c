//! With the `torch` feature the binary records where the PyTorch it was
//! linked against keeps libtorch (an rpath), so that it starts without
//! LD_LIBRARY_PATH. torch-sys's build script reports that folder to the
//! crates that depend on it directly (its `links` key is `tch`).
fn main() {
    println!("cargo::rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    let unix = std::env::var("CARGO_CFG_TARGET_OS").is_ok_and(|os| os == "linux" || os == "macos");
    if let (Ok(dir), true) = (std::env::var("DEP_TCH_LIBTORCH_LIB"), unix) {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
