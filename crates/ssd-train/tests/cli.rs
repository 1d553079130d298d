//! The `ssd` program end to end: good runs, and bad input that must give a clear message, a
//! non-zero exit status and no lost data.

use std::path::Path;
use std::process::{Command, Output};

fn ssd(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ssd"))
        .current_dir(dir)
        .args(args)
        .env("RUST_LOG", "info")
        .output()
        .expect("the ssd binary runs")
}

fn text(out: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr))
}

#[test]
fn gen_data_inspect_and_verify() {
    let dir = tempfile::tempdir().unwrap();
    let out = ssd(dir.path(), &["gen-data", "maze2d-umaze", "--samples", "5000", "--seed", "3"]);
    assert!(out.status.success(), "{}", text(&out));
    let file = dir.path().join("data/maze2d-umaze.hdf5");
    assert!(file.exists());

    let again = ssd(dir.path(), &["gen-data", "maze2d-umaze", "--samples", "5000"]);
    assert!(!again.status.success());
    assert!(text(&again).contains("--force"), "{}", text(&again));

    let inspect = ssd(dir.path(), &["data", "inspect", "data/maze2d-umaze.hdf5"]);
    let t = text(&inspect);
    assert!(inspect.status.success(), "{t}");
    assert!(t.contains("[5000, 4]") && t.contains("infos/qvel") && t.contains("seed = 3"), "{t}");

    let verify = ssd(dir.path(), &["data", "verify", "data/maze2d-umaze.hdf5"]);
    let t = text(&verify);
    assert!(verify.status.success(), "{t}");
    assert!(t.contains("PASS") && t.contains("maze2d-umaze"), "{t}");

    // The same file checked against the wrong maze fails, with status 1.
    let wrong =
        ssd(dir.path(), &["data", "verify", "data/maze2d-umaze.hdf5", "--env", "maze2d-large"]);
    assert_eq!(wrong.status.code(), Some(1), "{}", text(&wrong));
    assert!(text(&wrong).contains("FAIL"));
}

#[test]
fn unknown_env_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = ssd(dir.path(), &["gen-data", "maze2d-huge"]);
    assert!(!out.status.success());
    let t = text(&out);
    assert!(t.contains("maze2d-huge") && t.contains("maze2d-medium"), "{t}");
    assert!(!t.contains("panicked"), "{t}");
}

#[test]
fn bad_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let missing = ssd(dir.path(), &["data", "verify", "nope.hdf5", "--env", "maze2d-umaze"]);
    assert!(!missing.status.success());
    assert!(text(&missing).contains("nope.hdf5: no such file"), "{}", text(&missing));

    std::fs::write(dir.path().join("notes.hdf5"), "not hdf5").unwrap();
    let not_hdf5 = ssd(dir.path(), &["data", "inspect", "notes.hdf5"]);
    assert!(!not_hdf5.status.success());
    assert!(text(&not_hdf5).contains("not an HDF5 file"), "{}", text(&not_hdf5));
    assert!(!text(&not_hdf5).contains("panicked"));
}

const CONFIG: &str = r#"
env = "maze2d-umaze"
[dataset]
path = "data/tiny.hdf5"
samples = 3000
seed = 1
action_noise = 0.5
segmentation = { rule = "ssd-authors", radius = 0.5, max_len = 250 }
stale_observations = "repair"
normalizer = "min-max"
[sampler]
horizon = 16
batch_size = 8
in_window_prob = 0.5
pad_after_goal = true
windows = "inside"
seed = 0
"#;

#[test]
fn train_prepares_the_dataset_once() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), CONFIG).unwrap();
    let first = ssd(dir.path(), &["train", "maze2d-umaze", "--config", "tiny.toml"]);
    let t = text(&first);
    assert!(first.status.success(), "{t}");
    assert!(t.contains("generating") && t.contains("not available yet"), "{t}");
    assert!(t.contains("episodes (SsdAuthors") && t.contains("windows of 17 steps"), "{t}");
    let bytes = std::fs::read(dir.path().join("data/tiny.hdf5")).unwrap();

    let second = ssd(dir.path(), &["train", "maze2d-umaze", "--config", "tiny.toml"]);
    assert!(second.status.success(), "{}", text(&second));
    assert!(text(&second).contains("is present"), "{}", text(&second));
    assert_eq!(std::fs::read(dir.path().join("data/tiny.hdf5")).unwrap(), bytes);
}

#[test]
fn train_keeps_a_corrupt_dataset_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), CONFIG).unwrap();
    std::fs::create_dir(dir.path().join("data")).unwrap();
    std::fs::write(dir.path().join("data/tiny.hdf5"), "garbage").unwrap();
    let out = ssd(dir.path(), &["train", "maze2d-umaze", "--config", "tiny.toml"]);
    assert!(!out.status.success());
    let t = text(&out);
    assert!(t.contains("data/tiny.hdf5") && t.contains("not an HDF5 file"), "{t}");
    assert_eq!(std::fs::read_to_string(dir.path().join("data/tiny.hdf5")).unwrap(), "garbage");
}

#[test]
fn config_errors_name_file_key_and_line() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("bad.toml"), CONFIG.replace("seed = 1", "seeds = 1")).unwrap();
    let out = ssd(dir.path(), &["train", "maze2d-umaze", "--config", "bad.toml"]);
    assert!(!out.status.success());
    let t = text(&out);
    assert!(t.contains("bad.toml") && t.contains("seeds") && t.contains("line 6"), "{t}");

    let missing = ssd(dir.path(), &["train", "maze2d-nothing"]);
    assert!(!missing.status.success());
    assert!(text(&missing).contains("configs/maze2d-nothing.toml"), "{}", text(&missing));
}
