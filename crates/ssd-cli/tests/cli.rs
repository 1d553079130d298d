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

    // Its reader gone (`ssd data inspect FILE | head`), inspect ends quietly, without a panic.
    let mut closed = Command::new(env!("CARGO_BIN_EXE_ssd"))
        .current_dir(dir.path())
        .args(["data", "inspect", "data/maze2d-umaze.hdf5"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(closed.stdout.take());
    let out = closed.wait_with_output().unwrap();
    assert!(!text(&out).contains("panicked"), "{}", text(&out));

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

/// The tiny experiment: seconds per run.
const CONFIG: &str = include_str!("../../ssd-train/tests/tiny.toml");

#[test]
fn a_backend_this_build_cannot_run_is_a_clear_error_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), CONFIG).unwrap();
    let train = |backend: &str| {
        ssd(dir.path(), &["train", "maze2d-umaze", "--config", "tiny.toml", "--backend", backend])
    };
    let unknown = train("tpu");
    assert!(!unknown.status.success());
    let t = text(&unknown);
    assert!(t.contains("tpu") && t.contains("flex"), "{t}");
    if !cfg!(feature = "wgpu") {
        let wgpu = train("wgpu");
        assert!(!wgpu.status.success());
        assert!(text(&wgpu).contains("--features wgpu"), "{}", text(&wgpu));
    }
    if !cfg!(feature = "cuda") {
        let cuda = train("cuda");
        assert!(!cuda.status.success());
        assert!(text(&cuda).contains("--features cuda"), "{}", text(&cuda));
    }
    assert!(!text(&unknown).contains("panicked"));
    assert!(!dir.path().join("data/tiny.hdf5").exists(), "no dataset was generated");
}

#[test]
fn train_prepares_the_dataset_once() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), CONFIG).unwrap();
    let first = ssd(dir.path(), &["train", "maze2d-umaze", "--config", "tiny.toml"]);
    let t = text(&first);
    assert!(first.status.success(), "{t}");
    assert!(t.contains("generating") && t.contains("4 iterations"), "{t}");
    // A tiny model is evaluated under both protocols at the end.
    assert!(
        t.contains(
            "maze2d-umaze single-task (2 episodes, v = 0.2, waypoint follower, replanning every \
             8): normalised"
        ),
        "{t}"
    );
    assert!(t.contains("maze2d-umaze multi-task (2 episodes"), "{t}");
    assert!(t.contains("episodes (SsdAuthors") && t.contains("windows of 17 steps"), "{t}");
    let bytes = std::fs::read(dir.path().join("data/tiny.hdf5")).unwrap();

    let second =
        ssd(dir.path(), &["train", "maze2d-umaze", "--config", "tiny.toml", "--prepare-only"]);
    assert!(second.status.success(), "{}", text(&second));
    assert!(text(&second).contains("is present"), "{}", text(&second));
    assert_eq!(std::fs::read(dir.path().join("data/tiny.hdf5")).unwrap(), bytes);
    // A config that would generate another file is an error, before any training.
    let other = ssd(
        dir.path(),
        &["train", "maze2d-umaze", "--config", "tiny.toml", "--set", "dataset.seed=7"],
    );
    let t = text(&other);
    assert!(!other.status.success() && !t.contains("panicked"), "{t}");
    assert!(t.contains("seed = 1") && t.contains("seed = 7") && t.contains("delete"), "{t}");
    assert_eq!(std::fs::read(dir.path().join("data/tiny.hdf5")).unwrap(), bytes);

    // Evaluation with the paper's inverse dynamics follower, fitted on the run's dataset.
    let out = ssd(
        dir.path(),
        &[
            "eval",
            "runs/maze2d-umaze/default",
            "--episodes",
            "2",
            "--single",
            "--set",
            "eval.follower=inverse-dynamics",
            "--set",
            "eval.inverse_dynamics.steps=20",
            "--set",
            "eval.replan_every=5",
        ],
    );
    let t = text(&out);
    assert!(out.status.success(), "{t}");
    assert!(t.contains("inverse dynamics model fitted"), "{t}");
    let expected =
        "single-task (2 episodes, v = 0.2, inverse-dynamics follower, replanning every 5)";
    assert!(t.contains(expected), "{t}");

    // Several candidate plans per replanning, the critic choosing (loaded from the checkpoint).
    let out = ssd(
        dir.path(),
        &[
            "eval",
            "runs/maze2d-umaze/default",
            "--episodes",
            "2",
            "--multi",
            "--set",
            "eval.plan_candidates=3",
        ],
    );
    let t = text(&out);
    assert!(out.status.success(), "{t}");
    assert!(t.contains("replanning every 8, the critic's best of 3): normalised"), "{t}");
    let plans: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(
            dir.path().join("runs/maze2d-umaze/default/checkpoints/step-00000004/eval.json"),
        )
        .unwrap(),
    )
    .unwrap();
    assert_eq!(plans[0]["candidates"], 3);

    // Evaluation during training goes to metrics.jsonl.
    let out = ssd(
        dir.path(),
        &[
            "train",
            "maze2d-umaze",
            "--config",
            "tiny.toml",
            "--name",
            "evals",
            "--set",
            "eval.every=2",
            "--set",
            "eval.every_episodes=1",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let lines =
        std::fs::read_to_string(dir.path().join("runs/maze2d-umaze/evals/metrics.jsonl")).unwrap();
    let evals: Vec<serde_json::Value> = lines
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v.get("eval").is_some())
        .collect();
    assert_eq!(evals.len(), 2, "{lines}");
    assert_eq!(evals[1]["eval"]["step"], 4);
    assert_eq!(evals[1]["eval"]["reports"][1]["protocol"], "multi-task");
    assert_eq!(evals[1]["eval"]["reports"][1]["episodes"], 1);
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
fn a_dataset_that_does_not_fit_the_environment_is_refused_before_training() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), CONFIG).unwrap();
    train_tiny(dir.path(), &["--prepare-only"]);
    let good = ssd_data::D4rlDataset::read(dir.path().join("data/tiny.hdf5")).unwrap();
    let attributes = ssd_data::read_attributes(dir.path().join("data/tiny.hdf5")).unwrap();
    let n = good.len();
    let mut scaled = good.clone();
    scaled.actions.mapv_inplace(|a| a * 1e6);
    let mut wide = good.clone();
    wide.actions = ndarray::Array2::zeros((n, 3));
    for (name, data, says) in [
        ("scaled", scaled, "outside the action space [-1, 1]"),
        ("wide", wide, "actions have 3 dims, the environment's 2"),
    ] {
        let file = format!("data/{name}.hdf5");
        data.write(dir.path().join(&file), &attributes).unwrap();
        let set = format!("dataset.path={file}");
        let out =
            ssd(dir.path(), &["train", "maze2d-umaze", "--config", "tiny.toml", "--set", &set]);
        let t = text(&out);
        assert!(!out.status.success() && t.contains(says) && t.contains(&file), "{t}");
        assert!(!dir.path().join("runs").exists(), "nothing was trained: {t}");
    }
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

fn metrics(dir: &Path, name: &str) -> Vec<serde_json::Value> {
    let path = dir.join("runs/maze2d-umaze").join(name).join("metrics.jsonl");
    std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["metrics"].clone())
        .collect()
}

/// `ssd train maze2d-umaze --config tiny.toml EXTRA...` in `dir`, which must succeed.
fn train_tiny(dir: &Path, extra: &[&str]) -> Output {
    let args = [&["train", "maze2d-umaze", "--config", "tiny.toml"][..], extra].concat();
    let out = ssd(dir, &args);
    assert!(out.status.success(), "{}", text(&out));
    out
}

#[test]
fn a_resumed_run_matches_an_uninterrupted_one() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), CONFIG).unwrap();
    let train = |extra: &[&str]| train_tiny(dir.path(), extra);
    train(&["--name", "whole", "--set", "train.steps=6"]);
    train(&["--name", "split", "--set", "train.steps=3"]);
    // Without --resume an existing run is refused, and nothing is touched.
    let refused =
        ssd(dir.path(), &["train", "maze2d-umaze", "--config", "tiny.toml", "--name", "split"]);
    assert!(!refused.status.success() && text(&refused).contains("--resume"), "{}", text(&refused));
    // A different config is refused on resume.
    let other = ssd(
        dir.path(),
        &[
            "train",
            "maze2d-umaze",
            "--config",
            "tiny.toml",
            "--name",
            "split",
            "--resume",
            "--set",
            "train.steps=6",
            "--set",
            "critic.gamma=0.9",
        ],
    );
    assert!(!other.status.success() && text(&other).contains("another config"), "{}", text(&other));
    assert!(text(&other).contains("(critic.gamma)"), "the setting is named: {}", text(&other));
    // Each checkpoint records its iterations' wall-clock time, summed over the resumes.
    let split_dir = dir.path().join("runs/maze2d-umaze/split/checkpoints");
    let seconds = |step: &str| -> f64 {
        let state = std::fs::read_to_string(split_dir.join(step).join("state.json")).unwrap();
        let state: serde_json::Value = serde_json::from_str(&state).unwrap();
        state["train_seconds"].as_f64().unwrap_or_else(|| panic!("no train_seconds: {state}"))
    };
    let first = seconds("step-00000003");
    assert!(first > 0.0);
    // Step 3 was logged after the checkpoint at step 2: resuming redoes it from there. The
    // evaluation settings may change on resume: they never touch the trained weights.
    train(&["--name", "split", "--resume", "--set", "train.steps=6", "--set", "eval.target_v=0.5"]);
    assert!(seconds("step-00000006") > first, "the time before the resume is counted");

    let (whole, split) = (metrics(dir.path(), "whole"), metrics(dir.path(), "split"));
    assert_eq!(whole.len(), 6);
    assert_eq!(whole, split);

    // The planning network of the last checkpoint loads on its own, with its normalisers.
    let ckpt = dir.path().join("runs/maze2d-umaze/split/checkpoints/step-00000006");
    let device = ssd_model::BackendKind::Flex.device().unwrap();
    let (model, meta) =
        ssd_model::ConditionPromptedUnet::load(&ckpt.join("ema.safetensors"), &device).unwrap();
    assert_eq!(model.shape().horizon, 16);
    assert!(meta["ssd.normalizer.obs"].contains("min-max"), "{meta:?}");
}

#[test]
fn a_second_training_in_one_run_folder_fails_at_once_and_a_killed_ones_lock_does_not_block() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), CONFIG).unwrap();
    let sets = [
        "--name",
        "busy",
        "--set",
        "train.steps=2000",
        "--set",
        "train.checkpoint_every=20",
        "--set",
        "eval.at_end=false",
    ];
    train_tiny(dir.path(), &["--prepare-only"]);
    let args = [&["train", "maze2d-umaze", "--config", "tiny.toml"][..], &sets].concat();
    let mut first = Command::new(env!("CARGO_BIN_EXE_ssd"))
        .current_dir(dir.path())
        .args(&args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let run = dir.path().join("runs/maze2d-umaze/busy");
    let started = std::time::Instant::now();
    while metrics_lines(&run) < 2 {
        assert!(started.elapsed().as_secs() < 120, "the first training never logged");
        assert!(first.try_wait().unwrap().is_none(), "the first training ended early");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    for resume in [false, true] {
        let second =
            ssd(dir.path(), &[&args[..], if resume { &["--resume"] } else { &[] }].concat());
        let t = text(&second);
        assert!(!second.status.success(), "{t}");
        assert!(
            t.contains("in use by another training") && t.contains(&format!("pid {}", first.id())),
            "{t}"
        );
        assert!(t.contains("--name busy"), "the holder's command line is named: {t}");
    }
    assert_eq!(std::fs::read_to_string(run.join("config.toml")).unwrap(), config);
    let before = metrics_lines(&run);
    std::thread::sleep(std::time::Duration::from_millis(200));
    assert!(metrics_lines(&run) >= before, "the first run's metrics were not cut");

    // Killed (SIGKILL), the first leaves its lock file behind; it does not block a resume.
    assert!(first.try_wait().unwrap().is_none(), "the first training is still running");
    first.kill().unwrap();
    first.wait().unwrap();
    assert!(run.join("writer.lock").exists());
    train_tiny(dir.path(), &[&sets[..], &["--resume"]].concat());
    let m = metrics(dir.path(), "busy");
    assert_eq!(m.last().unwrap()["step"], 2000);
}

/// Fault injection: a run killed with SIGKILL at 10 points of its training (some of them while
/// a checkpoint is written), resumed after each, and a run stopped by SIGTERM and resumed as a
/// requeued Slurm task would be, both end with the metrics of an uninterrupted run.
#[test]
fn runs_killed_at_ten_points_or_terminated_resume_to_the_uninterrupted_metrics() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), CONFIG).unwrap();
    let sets = |name: &'static str| {
        let mut v = vec!["--name", name, "--set", "train.steps=60", "--set"];
        v.extend(["train.checkpoint_every=5", "--set", "eval.at_end=false", "--resume"]);
        v
    };
    train_tiny(dir.path(), &sets("whole"));
    let whole = metrics(dir.path(), "whole");
    assert_eq!(whole.len(), 60);
    let spawn = |name: &'static str| {
        let args = [&["train", "maze2d-umaze", "--config", "tiny.toml"][..], &sets(name)].concat();
        Command::new(env!("CARGO_BIN_EXE_ssd"))
            .current_dir(dir.path())
            .args(&args)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let wait_for_lines = |run: &Path, n: usize, child: &mut std::process::Child| {
        let started = std::time::Instant::now();
        while metrics_lines(run) < n && child.try_wait().unwrap().is_none() {
            assert!(started.elapsed().as_secs() < 120, "no progress to {n} lines");
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
    };
    // Kill points: one in each stretch of 5 iterations, drawn by a fixed-seed generator.
    let mut state = 0x9e37_79b9_7f4a_7c15_u64;
    let run = dir.path().join("runs/maze2d-umaze/killed");
    for i in 0..10 {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let at = 5 * i + 1 + (state >> 33) as usize % 5;
        let mut child = spawn("killed");
        wait_for_lines(&run, at, &mut child);
        assert!(child.try_wait().unwrap().is_none(), "killed while running, at {at}");
        child.kill().unwrap();
        child.wait().unwrap();
    }
    train_tiny(dir.path(), &sets("killed"));
    assert_eq!(metrics(dir.path(), "killed"), whole);

    // SIGTERM: the run checkpoints its iteration, says so and stops; a resume finishes it.
    let run = dir.path().join("runs/maze2d-umaze/terminated");
    let mut child = spawn("terminated");
    wait_for_lines(&run, 22, &mut child);
    // SAFETY: sends a signal to our own child process.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) }, 0);
    let out = child.wait_with_output().unwrap();
    let t = text(&out);
    assert!(!out.status.success() && t.contains("stopped by SIGTERM after iteration"), "{t}");
    assert!(!t.contains("panicked"), "{t}");
    let step: usize =
        t.split("after iteration ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
    assert!(step < 60, "{t}");
    assert!(run.join(format!("checkpoints/step-{step:08}/state.json")).exists(), "{t}");
    train_tiny(dir.path(), &sets("terminated"));
    assert_eq!(metrics(dir.path(), "terminated"), whole);
}

/// A disk that fills during a checkpoint: the run stops with a clear error, keeps its earlier
/// checkpoints, and once space is freed `--resume` ends with the uninterrupted metrics. The
/// disk is a small tmpfs, which needs root (or CAP_SYS_ADMIN); without, the test says so and
/// passes.
#[test]
fn a_full_disk_during_a_checkpoint_loses_nothing_and_resumes_exactly() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), CONFIG).unwrap();
    let sets = |runs: &str| {
        let v = ["--set", "train.steps=6", "--set", "eval.at_end=false", "--runs", runs];
        v.map(String::from).to_vec()
    };
    let args = |runs: &str, extra: &[&str]| {
        let mut v: Vec<String> =
            ["train", "maze2d-umaze", "--config", "tiny.toml"].map(String::from).to_vec();
        v.extend(sets(runs));
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let run = |a: Vec<String>| ssd(dir.path(), &a.iter().map(String::as_str).collect::<Vec<_>>());
    let whole = run(args("runs", &[]));
    assert!(whole.status.success(), "{}", text(&whole));
    let checkpoint = dir.path().join("runs/maze2d-umaze/default/checkpoints/step-00000002");
    let bytes: u64 = std::fs::read_dir(&checkpoint)
        .unwrap()
        .map(|e| e.unwrap().metadata().unwrap().len().div_ceil(4096) * 4096)
        .sum();
    // Room for two checkpoints and a half: the third (step 6) fills the disk.
    let disk = dir.path().join("disk");
    std::fs::create_dir(&disk).unwrap();
    let size = format!("size={}k", bytes * 5 / 2 / 1024);
    let mounted =
        Command::new("mount").args(["-t", "tmpfs", "-o", &size, "tmpfs"]).arg(&disk).output();
    if !mounted.as_ref().is_ok_and(|o| o.status.success()) {
        eprintln!("skipped: mounting a tmpfs needs root ({mounted:?})");
        return;
    }
    struct Unmount(std::path::PathBuf);
    impl Drop for Unmount {
        fn drop(&mut self) {
            let _ = Command::new("umount").arg(&self.0).status();
        }
    }
    let _unmount = Unmount(disk.clone());
    let on_disk = disk.join("runs").display().to_string();
    let full = run(args(&on_disk, &[]));
    let t = text(&full);
    assert!(!full.status.success(), "{t}");
    assert!(t.contains("No space left on device") && !t.contains("panicked"), "{t}");
    let kept = disk.join("runs/maze2d-umaze/default/checkpoints");
    assert!(kept.join("step-00000004/state.json").exists(), "{t}");
    assert!(!kept.join("step-00000006/state.json").exists(), "{t}");
    // Space freed (the disk grown), the run resumes from step 4.
    let grown = Command::new("mount").args(["-o", "remount,size=64m"]).arg(&disk).status().unwrap();
    assert!(grown.success());
    let resumed = run(args(&on_disk, &["--resume"]));
    assert!(resumed.status.success(), "{}", text(&resumed));
    let read = |root: &Path| {
        std::fs::read_to_string(root.join("maze2d-umaze/default/metrics.jsonl"))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["metrics"].clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(read(&disk.join("runs")), read(&dir.path().join("runs")));
}

fn metrics_lines(run: &Path) -> usize {
    std::fs::read_to_string(run.join("metrics.jsonl")).map_or(0, |t| t.lines().count())
}

#[test]
fn the_papers_policy_next_action_changes_the_targets_and_resumes_exactly() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), CONFIG).unwrap();
    let train = |extra: &[&str]| {
        let base = ["--set", "eval.at_end=false", "--set", "train.steps=4"];
        train_tiny(dir.path(), &[&base[..], extra].concat());
    };
    let policy = ["--set", "critic.next_action=policy"];
    train(&["--name", "dataset"]);
    train(&[&["--name", "whole"][..], &policy].concat());
    train(&[&["--name", "split", "--set", "train.steps=3"][..], &policy].concat());
    train(&[&["--name", "split", "--resume"][..], &policy].concat());

    let (dataset, whole, split) = (
        metrics(dir.path(), "dataset"),
        metrics(dir.path(), "whole"),
        metrics(dir.path(), "split"),
    );
    assert_eq!(whole.len(), 4);
    // Sampling a' is part of each iteration's seeded stream: resuming repeats it exactly.
    assert_eq!(whole, split);
    // The first iteration's critic sees the same batch either way; only its chained targets
    // (outside-window goals) differ, since a' ~ pi_theta is not the dataset's a_{t+1}.
    let target = |m: &[serde_json::Value], i: usize| m[i]["target_mean"].as_f64().unwrap();
    assert_eq!(dataset[0]["in_window"], whole[0]["in_window"]);
    assert!(
        (0..4).any(|i| target(&dataset, i) != target(&whole, i)),
        "targets: dataset {dataset:?}, policy {whole:?}"
    );
}

#[test]
fn data_parallel_training_is_deterministic_and_resumes_exactly() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), CONFIG).unwrap();
    let train = |extra: &[&str]| {
        let base = ["--set", "eval.at_end=false", "--set", "train.steps=4"];
        let sliced = ["--set", "train.data_parallel=3"];
        train_tiny(dir.path(), &[&base[..], &sliced, extra].concat());
    };
    train(&["--name", "whole"]);
    train(&["--name", "again"]);
    train(&["--name", "split", "--set", "train.steps=3"]);
    train(&["--name", "split", "--resume"]);
    let whole = metrics(dir.path(), "whole");
    assert_eq!(whole.len(), 4);
    assert_eq!(whole, metrics(dir.path(), "again"));
    assert_eq!(whole, metrics(dir.path(), "split"));
    assert!(whole.iter().all(|m| m["diffusion_loss"].as_f64().unwrap().is_finite()));

    // Evaluation with sliced plan batches (2 episodes, 2 slices), at the end and by `ssd eval`.
    let mut args = vec!["train", "maze2d-umaze", "--config", "tiny.toml", "--name", "evaluated"];
    args.extend_from_slice(&["--set", "train.steps=2", "--set", "eval.data_parallel=2"]);
    let out = ssd(dir.path(), &args);
    assert!(out.status.success() && text(&out).contains("normalised score"), "{}", text(&out));
    let out = ssd(dir.path(), &["eval", "runs/maze2d-umaze/evaluated"]);
    assert!(out.status.success() && text(&out).contains("normalised score"), "{}", text(&out));
}

#[test]
fn a_broken_checkpoint_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), CONFIG).unwrap();
    let out = ssd(dir.path(), &["train", "maze2d-umaze", "--config", "tiny.toml"]);
    assert!(out.status.success(), "{}", text(&out));
    let ckpt = dir.path().join("runs/maze2d-umaze/default/checkpoints/step-00000004");
    let resume = || {
        ssd(
            dir.path(),
            &[
                "train",
                "maze2d-umaze",
                "--config",
                "tiny.toml",
                "--resume",
                "--set",
                "train.steps=6",
            ],
        )
    };

    std::fs::write(ckpt.join("model.bpk"), b"not a burnpack file").unwrap();
    let out = resume();
    let t = text(&out);
    assert!(!out.status.success() && t.contains("model.bpk") && !t.contains("panicked"), "{t}");

    std::fs::remove_file(ckpt.join("model.bpk")).unwrap();
    let out = resume();
    let t = text(&out);
    assert!(!out.status.success() && t.contains("model.bpk: missing"), "{t}");

    std::fs::write(ckpt.join("state.json"), "{").unwrap();
    let out = resume();
    let t = text(&out);
    assert!(!out.status.success() && t.contains("corrupt state.json"), "{t}");
}

#[test]
fn profiles_and_sets_are_checked() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), CONFIG).unwrap();
    let run = |extra: &[&str]| {
        let mut args = vec!["train", "maze2d-umaze", "--config", "tiny.toml", "--prepare-only"];
        args.extend_from_slice(extra);
        ssd(dir.path(), &args)
    };
    let out = run(&["--profile", "fast"]);
    assert!(!out.status.success() && text(&out).contains("paper, quick"), "{}", text(&out));
    let out = run(&["--set", "train.stepz=3"]);
    assert!(!out.status.success() && text(&out).contains("stepz"), "{}", text(&out));
    let out = run(&["--set", "model.preset=huge"]);
    assert!(!out.status.success() && text(&out).contains("huge"), "{}", text(&out));
    let out = run(&["--set", "train.data_parallel=0"]);
    assert!(!out.status.success() && text(&out).contains("train.data_parallel"), "{}", text(&out));
    let out = run(&["--set", "eval.replan_every=17"]);
    assert!(!out.status.success() && text(&out).contains("eval.replan_every"), "{}", text(&out));
    let out = run(&["--set", "critic.updates_per_step=0"]);
    assert!(!out.status.success() && text(&out).contains("diffusion.prompts"), "{}", text(&out));
    let out = run(&["--set", "eval.plan_once=true", "--set", "eval.replan_every=8"]);
    assert!(!out.status.success() && text(&out).contains("eval.plan_once"), "{}", text(&out));
    let out = run(&["--set", "eval.target_v=-1"]);
    assert!(!out.status.success() && text(&out).contains("eval.target_v"), "{}", text(&out));
    // Run names stay inside the runs folder.
    for name in ["../../x", "/tmp/abs", ".hidden", "a/b", ""] {
        let out = run(&["--name", name]);
        assert!(!out.status.success() && text(&out).contains("not a run name"), "{}", text(&out));
    }
    assert!(run(&["--profile", "paper"]).status.success());
}

#[test]
fn the_maze_baselines_train_and_evaluate_diffuser_and_dd_planning_once_iql_acting() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), CONFIG).unwrap();
    let args = ["baseline", "diffuser", "maze2d-umaze", "--config", "tiny.toml"];
    let out = ssd(dir.path(), &[&args[..], &["--set", "diffusion.n_timesteps=4"]].concat());
    let t = text(&out);
    assert!(out.status.success(), "{t}");
    // Diffuser's episodes and horizon, its open loop and follower.
    assert!(t.contains("LeaveGoalRegion") && t.contains("windows of 129 steps"), "{t}");
    assert!(t.contains("waypoint follower, replanning every 300"), "{t}");
    let run = dir.path().join("runs/maze2d-umaze/diffuser");
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    for needle in ["prompts = \"none\"", "updates_per_step = 0", "plan_once = true"] {
        assert!(config.contains(needle), "{needle}: {config}");
    }
    let m = metrics(dir.path(), "diffuser");
    assert_eq!(m.len(), 4);
    assert!(m.iter().all(|m| m["critic_loss"] == 0.0 && m["diffusion_loss"].as_f64() > Some(0.0)));
    // One plan per episode (none for an episode that starts at its goal).
    let eval = run.join("checkpoints/step-00000004/eval.json");
    let reports: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&eval).unwrap()).unwrap();
    for r in reports.as_array().unwrap() {
        assert!(r["plans"].as_u64().unwrap() <= r["episodes"].as_u64().unwrap(), "{r}");
    }
    // Its run is SSD's kind of run: it resumes.
    let more = ssd(dir.path(), &[&args[..], &["--resume", "--set", "train.steps=6"]].concat());
    assert!(!more.status.success() && text(&more).contains("another config"), "{}", text(&more));
    let more = [&args[..], &["--resume", "--set", "diffusion.n_timesteps=4"]].concat();
    let out = ssd(dir.path(), &more);
    assert!(out.status.success(), "{}", text(&out));
    // DD: SSD's critic and prompts, guided; one plan per episode too.
    let dd = ssd(dir.path(), &["baseline", "dd", "maze2d-umaze", "--config", "tiny.toml"]);
    assert!(dd.status.success(), "{}", text(&dd));
    let config = std::fs::read_to_string(dir.path().join("runs/maze2d-umaze/dd/config.toml"));
    let config = config.unwrap();
    for needle in ["drop_prob = 0.25", "condition_value = \"window-mean\"", "plan_once = true"] {
        assert!(config.contains(needle), "{needle}: {config}");
    }
    assert!(metrics(dir.path(), "dd").iter().all(|m| m["critic_loss"].as_f64() > Some(0.0)));
    // Guidance needs the critic that plain Diffuser does not train: refused before any work.
    let out =
        ssd(dir.path(), &[&args[..], &["--name", "g", "--set", "eval.guide={scale=0.1}"]].concat());
    assert!(!out.status.success() && text(&out).contains("eval.guide guides"), "{}", text(&out));
    assert!(!dir.path().join("runs/maze2d-umaze/g").exists());
    // Diffuser-HER: Diffuser's model beside a critic trained with hindsight goals alone, which
    // guides its sampling.
    let her = ["baseline", "diffuser-her", "maze2d-umaze", "--config", "tiny.toml"];
    let out = ssd(dir.path(), &[&her[..], &["--set", "diffusion.n_timesteps=4"]].concat());
    assert!(out.status.success(), "{}", text(&out));
    let run = dir.path().join("runs/maze2d-umaze/diffuser-her");
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    for needle in ["prompts = \"none\"", "target = \"in-window-only\"", "[eval.guide]"] {
        assert!(config.contains(needle), "{needle}: {config}");
    }
    assert!(
        metrics(dir.path(), "diffuser-her").iter().all(|m| m["critic_loss"].as_f64() > Some(0.0))
    );
    assert!(run.join("checkpoints/step-00000004/eval.json").is_file());
    // IQL: a policy on the same data, acting every step.
    let iql = ["baseline", "iql", "maze2d-umaze", "--config", "tiny.toml", "--updates", "30"];
    let out = ssd(dir.path(), &[&iql[..], &["--out", "iql.json"]].concat());
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("plan-actions follower, replanning every 1"), "{}", text(&out));
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("iql.json")).unwrap())
            .unwrap();
    assert_eq!(run["config"]["updates"], 30);
    assert_eq!(run["config"]["goals"], "hindsight");
    assert_eq!(run["reports"].as_array().unwrap().len(), 2, "both protocols");
    // IQL on D4RL's task: the single-task target, umaze's G cell, in the record.
    let out = ssd(dir.path(), &[&iql[..], &["--goals", "task", "--out", "task.json"]].concat());
    assert!(out.status.success(), "{}", text(&out));
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("task.json")).unwrap())
            .unwrap();
    assert_eq!(run["config"]["goals"]["task"]["goal"], serde_json::json!([1.0, 1.0]));
    // Fetch is not Diffuser's.
    let push = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/fetch-push.toml");
    let push = push.to_str().unwrap();
    let fetch = ssd(dir.path(), &["baseline", "diffuser", "fetch-push", "--config", push]);
    assert!(
        !fetch.status.success() && text(&fetch).contains("Maze2D baseline"),
        "{}",
        text(&fetch)
    );
}

#[test]
fn a_non_finite_loss_stops_the_run_and_keeps_the_last_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), CONFIG).unwrap();
    // Adam moves every weight by about the learning rate: 1e30 overflows the next forward pass.
    let out = ssd(
        dir.path(),
        &[
            "train",
            "maze2d-umaze",
            "--config",
            "tiny.toml",
            "--set",
            "train.learning_rate=1e30",
            "--set",
            "train.checkpoint_every=1",
            "--set",
            "train.steps=6",
        ],
    );
    let t = text(&out);
    assert!(!out.status.success(), "{t}");
    assert!(t.contains("diffusion loss is NaN") || t.contains("diffusion loss is inf"), "{t}");
    assert!(t.contains("last checkpoint is kept") && !t.contains("panicked"), "{t}");
    let checkpoints: Vec<String> =
        std::fs::read_dir(dir.path().join("runs/maze2d-umaze/default/checkpoints"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
    // The failing iteration wrote nothing; the checkpoints before it are whole.
    let failed: usize = t
        .split("at iteration ")
        .nth(1)
        .and_then(|rest| rest.split(';').next())
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or_else(|| panic!("no iteration in {t}"));
    assert!(failed >= 2, "{t}");
    let mut expected: Vec<String> =
        (1..failed).rev().take(3).map(|s| format!("step-{s:08}")).collect();
    let mut got = checkpoints.clone();
    expected.sort();
    got.sort();
    assert_eq!(got, expected, "{t}");
    let last = dir
        .path()
        .join("runs/maze2d-umaze/default/checkpoints")
        .join(&expected[expected.len() - 1]);
    assert!(last.join("state.json").exists() && last.join("ema.safetensors").exists());
}

#[test]
fn diagnose_profiles_a_runs_critic_and_the_same_critic_fitted_alone() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), CONFIG).unwrap();
    let upd = "critic.updates_per_step=2";
    train_tiny(dir.path(), &["--set", upd, "--set", "eval.at_end=false"]);
    let run = ssd(dir.path(), &["diagnose", "run", "runs/maze2d-umaze/default", "--states", "500"]);
    let t = text(&run);
    assert!(run.status.success(), "{t}");
    assert!(
        t.contains("value toward the goal cell (1, 1)") && t.contains("rank correlation"),
        "{t}"
    );
    let diagnostics = dir.path().join("runs/maze2d-umaze/default/diagnostics");
    assert!(t.contains("single-task first plans") && t.contains("cross a wall"), "{t}");
    for file in ["value-profile.json", "value-map.png", "plan-check.json", "plans-multi-task.png"] {
        assert!(diagnostics.join(file).exists(), "{file}");
    }
    // The run's critic (4 iterations, 2 updates each) is the critic that a fit of 8 updates on
    // the same batches trains: with the dataset's next actions it never sees the diffusion model.
    let fit = ssd(
        dir.path(),
        &[
            "diagnose",
            "critic-fit",
            "maze2d-umaze",
            "--config",
            "tiny.toml",
            "--set",
            upd,
            "--every",
            "4",
            "--states",
            "500",
            "--out",
            "fit",
        ],
    );
    let t = text(&fit);
    assert!(fit.status.success(), "{t}");
    assert!(t.contains("critic-only fit of maze2d-umaze (8 updates"), "{t}");
    let read = |p: &Path| std::fs::read_to_string(p).unwrap();
    assert_eq!(
        read(&dir.path().join("fit/value-profile.json")),
        read(&diagnostics.join("value-profile.json"))
    );
    // The fit writes its heads in the layout of a checkpoint's critic.bpk (the same weights, as
    // the profiles show; the files differ only in their parameters' random ids).
    let size = |p: &Path| std::fs::metadata(p).unwrap().len();
    let last = dir.path().join("runs/maze2d-umaze/default/checkpoints/step-00000004");
    assert_eq!(size(&dir.path().join("fit/critic.bpk")), size(&last.join("critic.bpk")));
    assert!(t.contains("fit/critic.bpk (the online heads"), "{t}");
}
