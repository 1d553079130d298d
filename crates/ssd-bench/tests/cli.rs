//! The `ssd-bench` program as a user runs it: bad settings are clear errors before any work.

use std::path::Path;
use std::process::{Command, Output};

fn text(out: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr))
}

#[test]
fn the_pytorch_comparison_without_torch_is_a_clear_error_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../benches/torch_ssd.py");
    let script = script.to_str().unwrap();
    let run = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_ssd-bench"))
            .current_dir(dir.path())
            .args(["--suite", "compare", "--out", "out"])
            .args(args)
            .env_remove("SSD_BENCH_PYTHON")
            .output()
            .expect("the ssd-bench binary runs");
        let t = text(&out);
        assert!(!out.status.success() && !t.contains("panicked"), "{t}");
        assert!(!dir.path().join("out").exists(), "nothing is written: {t}");
        t
    };
    let t = run(&[]);
    assert!(t.contains("needs a Python with torch") && t.contains("--no-torch"), "{t}");
    let t = run(&["--python", "/nonexistent/python3"]);
    assert!(t.contains("could not run /nonexistent/python3"), "{t}");
    // Stand-ins for Python: one without torch (fails the import as Python would), one with.
    let fake = |name: &str, body: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, format!("#!/bin/sh\n{body}\n")).unwrap();
        std::fs::set_permissions(&path, std::os::unix::fs::PermissionsExt::from_mode(0o755))
            .unwrap();
        path.to_str().unwrap().to_string()
    };
    let with = fake("python-with-torch", "exit 0");
    let t = run(&["--python", &with, "--torch-script", "missing.py"]);
    assert!(t.contains("missing.py is missing"), "{t}");
    let without = fake(
        "python-without-torch",
        "echo \"ModuleNotFoundError: No module named 'torch'\" >&2\nexit 1",
    );
    let t = run(&["--python", &without, "--torch-script", script]);
    assert!(t.contains("cannot import torch (ModuleNotFoundError"), "{t}");
}
