//! Gives the `ssd` binary an rpath to MuJoCo's library, so `target/release/ssd` runs directly
//! (not only under `cargo run`/`cargo xtask`, which also set the loader path).
fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if let Some(dir) = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo::rustc-link-arg-bins=-Wl,-rpath,{}", dir.to_string_lossy());
    }
}
