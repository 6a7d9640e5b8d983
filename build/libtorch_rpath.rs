//! Build script shared by the packages whose binaries link libtorch (the `mumi` binary,
//! `training`, `deploy`): it embeds the libtorch library folder as an rpath, so `mumi` and the
//! test binaries run without `LD_LIBRARY_PATH`.
//!
//! The folder is the one torch-sys links against: `$LIBTORCH_LIB/lib` or `$LIBTORCH/lib`
//! (`.cargo/config.toml` points `LIBTORCH` at the CPU libtorch that `scripts/setup.sh`
//! unpacks), or the `lib` folder of the Python `torch` package when `LIBTORCH_USE_PYTORCH` is
//! set. `--disable-new-dtags` writes `DT_RPATH`, which also serves the libraries libtorch
//! itself loads (libc10, libgomp, libcudart).

use std::path::PathBuf;
use std::process::Command;

fn main() {
    for var in [
        "LIBTORCH",
        "LIBTORCH_LIB",
        "LIBTORCH_USE_PYTORCH",
        "PYTHON_SYS_EXECUTABLE",
    ] {
        println!("cargo:rerun-if-env-changed={var}");
    }
    if let Some(lib) = libtorch_lib_dir() {
        println!("cargo:rustc-link-arg=-Wl,--disable-new-dtags");
        println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
    } else {
        println!("cargo:warning=no libtorch folder found: run scripts/setup.sh or set LIBTORCH");
    }
}

fn libtorch_lib_dir() -> Option<PathBuf> {
    if std::env::var_os("LIBTORCH_USE_PYTORCH").is_some() {
        let python = std::env::var("PYTHON_SYS_EXECUTABLE").unwrap_or_else(|_| "python3".into());
        let out = Command::new(python)
            .args([
                "-c",
                "import os, torch; print(os.path.join(os.path.dirname(torch.__file__), 'lib'))",
            ])
            .output()
            .ok()?;
        let path = String::from_utf8(out.stdout).ok()?;
        return Some(PathBuf::from(path.trim()));
    }
    let root = std::env::var_os("LIBTORCH_LIB").or_else(|| std::env::var_os("LIBTORCH"))?;
    let lib = PathBuf::from(root).join("lib");
    // An absolute path: the binaries live in a target folder outside the checkout.
    Some(std::fs::canonicalize(&lib).unwrap_or(lib))
}
