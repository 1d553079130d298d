//! Makes MuJoCo's shared library findable at run time by `cargo test` and `cargo run`.
//!
//! `mujoco-rs` links `libmujoco.so` from `MUJOCO_DYNAMIC_LINK_DIR` but binaries get no rpath.
//! Cargo adds native search paths that lie inside the target directory to the dynamic loader's
//! path when it runs tests and binaries, so we copy the library into `OUT_DIR` and announce it.
use std::env;
use std::path::PathBuf;

const LIB: &str = "libmujoco.so.3.17.0";

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let Some(dir) = env::var_os("MUJOCO_DYNAMIC_LINK_DIR") else {
        println!(
            "cargo::warning=MUJOCO_DYNAMIC_LINK_DIR is not set; run `cargo xtask setup` to install \
             MuJoCo 3.17.0"
        );
        return;
    };
    let src = PathBuf::from(dir).join(LIB);
    println!("cargo::rerun-if-changed={}", src.display());
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    if let Err(e) = std::fs::copy(&src, out.join(LIB)) {
        panic!(
            "cannot copy {} into the build folder ({e}); run `cargo xtask setup` to install \
             MuJoCo 3.17.0",
            src.display()
        );
    }
    println!("cargo::rustc-link-search=native={}", out.display());
}
