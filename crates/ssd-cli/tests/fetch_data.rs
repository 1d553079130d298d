//! Fetch data through the `ssd` program: `gen-data` of a tiny file, `data verify` (our own file
//! replays to exactly 0) and `data inspect`, determinism across thread counts, and bad input that
//! must give a clear message, a non-zero exit status and no panic; then SSD on Fetch: a tiny
//! model trained, evaluated at the end and again by `ssd eval`.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::sync::{Mutex, MutexGuard};

use ssd_data::{Attributes, FetchDataset};

/// HDF5 opens files without close-on-exec and locks them: a child spawned by one test while
/// another test has a file open inherits the descriptor, and its lock, until the child exits,
/// and the file's next open then fails with "unable to lock file". In-process HDF5 use and
/// spawning take turns through this lock, so no child starts while a file is open here.
static HDF5_OR_SPAWN: Mutex<()> = Mutex::new(());

fn hdf5_turn() -> MutexGuard<'static, ()> {
    HDF5_OR_SPAWN.lock().unwrap_or_else(|e| e.into_inner())
}

/// `cmd.output()`, spawned in its turn (see [`HDF5_OR_SPAWN`]).
fn output(cmd: &mut Command) -> Output {
    let child = {
        let _turn = hdf5_turn();
        cmd.stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn()
    };
    child.and_then(|c| c.wait_with_output()).expect("the program runs")
}

fn ssd(dir: &Path, args: &[&str]) -> Output {
    output(
        Command::new(env!("CARGO_BIN_EXE_ssd")).current_dir(dir).args(args).env("RUST_LOG", "info"),
    )
}

fn text(out: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr))
}

fn assert_clear_failure(out: &Output, needles: &[&str]) {
    let t = text(out);
    assert!(!out.status.success(), "{t}");
    assert!(!t.contains("panicked"), "{t}");
    for needle in needles {
        assert!(t.contains(needle), "{needle:?} not in:\n{t}");
    }
}

#[test]
fn gen_data_verify_and_inspect_a_fetch_file() {
    let dir = tempfile::tempdir().unwrap();
    let args = ["gen-data", "fetch-push", "--episodes", "8", "--expert-fraction", "0.25"];
    let out = ssd(dir.path(), &[&args[..], &["--seed", "5", "--threads", "1"]].concat());
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("8 episodes of 50 observations, 2 expert"), "{}", text(&out));
    let file = dir.path().join("data/fetch-push.hdf5");

    // The data crate's loader reads it: GoFAR's layout, 50 observations and 49 actions.
    let data = {
        let _turn = hdf5_turn();
        FetchDataset::read(&file).unwrap()
    };
    assert_eq!((data.n_episodes, data.obs_per_episode, data.obs_dim), (8, 50, 25));
    assert_eq!(data.u.len(), 8 * 49 * 4);
    let attributes = {
        let _turn = hdf5_turn();
        ssd_data::read_attributes(&file).unwrap()
    };
    assert_eq!(attributes["env"], "fetch-push");
    assert_eq!(attributes["expert_episodes"], "6..8");
    assert!(attributes["expert"].starts_with("approach-and-push"));
    assert!(attributes["expert_success_rate"].parse::<f64>().is_ok());

    // Same seed on another number of threads: the same bytes.
    let other = ssd(
        dir.path(),
        &[&args[..], &["--seed", "5", "--threads", "3", "--out", "again.hdf5"]].concat(),
    );
    assert!(other.status.success(), "{}", text(&other));
    assert_eq!(
        std::fs::read(&file).unwrap(),
        std::fs::read(dir.path().join("again.hdf5")).unwrap()
    );

    let verify = ssd(dir.path(), &["data", "verify", "data/fetch-push.hdf5"]);
    let t = text(&verify);
    assert!(verify.status.success(), "{t}");
    assert!(t.contains("fetch-push, 8 episodes of 50 observations"), "{t}");
    assert!(t.contains("largest observation deviation: 0.000e0") && t.contains("PASS"), "{t}");

    let inspect = ssd(dir.path(), &["data", "inspect", "data/fetch-push.hdf5"]);
    let t = text(&inspect);
    assert!(inspect.status.success(), "{t}");
    assert!(t.contains("[8, 50, 25]") && t.contains("[8, 49, 4]") && t.contains("seed = 5"), "{t}");
    assert!(
        t.contains("episodes: 8 of 50 observations and 49 actions") && t.contains("u per column"),
        "{t}"
    );

    // The file checked against another task fails clearly: Reach's observations are shorter, and
    // PickAndPlace's dynamics differ (status 1).
    let reach =
        ssd(dir.path(), &["data", "verify", "data/fetch-push.hdf5", "--env", "fetch-reach"]);
    assert_clear_failure(&reach, &["fetch-push.hdf5", "'o'", "[N, T, 10] for fetch-reach"]);
    let pick = ssd(
        dir.path(),
        &["data", "verify", "data/fetch-push.hdf5", "--env", "fetch-pick-and-place"],
    );
    assert_eq!(pick.status.code(), Some(1), "{}", text(&pick));
    assert!(text(&pick).contains("FAIL"));
}

#[test]
fn verify_reports_a_changed_action() {
    let dir = tempfile::tempdir().unwrap();
    let out =
        ssd(dir.path(), &["gen-data", "fetch-reach", "--episodes", "3", "--out", "reach.hdf5"]);
    assert!(out.status.success(), "{}", text(&out));
    let path = dir.path().join("reach.hdf5");
    let turn = hdf5_turn();
    let mut data = FetchDataset::read(&path).unwrap();
    // Episode 2, action 10: x changed, so the replay leaves the recording at observation 11.
    data.u[(2 * 49 + 10) * 4] = if data.u[(2 * 49 + 10) * 4] > 0.0 { -0.9 } else { 0.9 };
    let tampered = dir.path().join("fetch-reach-tampered.hdf5");
    data.write(&tampered, &Attributes::new()).unwrap();
    drop(turn);
    let verify = ssd(dir.path(), &["data", "verify", "fetch-reach-tampered.hdf5"]);
    let t = text(&verify);
    assert_eq!(verify.status.code(), Some(1), "{t}");
    assert!(t.contains("(episode 2, observation ") && t.contains("FAIL: 1 of 3 episodes"), "{t}");
}

#[test]
fn unknown_tasks_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = ssd(dir.path(), &["gen-data", "fetch-stack", "--episodes", "2"]);
    assert_clear_failure(&out, &["fetch-stack", "fetch-push", "fetch-pick-and-place"]);
    assert!(!dir.path().join("data").exists());

    let out = ssd(dir.path(), &["gen-data", "fetch-push", "--samples", "10"]);
    assert_clear_failure(&out, &["--samples is a Maze2D option"]);
    let out =
        ssd(dir.path(), &["gen-data", "fetch-push", "--episodes", "2", "--expert-fraction", "2"]);
    assert_clear_failure(&out, &["--expert-fraction must be in [0, 1]"]);
    let out = ssd(dir.path(), &["gen-data", "fetch-push", "--episodes", "2", "--expert-noise=-1"]);
    assert_clear_failure(&out, &["--expert-noise must be a finite number >= 0"]);
    let out = ssd(dir.path(), &["gen-data", "maze2d-umaze", "--expert-noise", "0.1"]);
    assert_clear_failure(&out, &["--expert-noise is a Fetch option"]);

    let out = ssd(dir.path(), &["gen-data", "fetch-slide", "--episodes", "2", "--out", "s.hdf5"]);
    assert!(out.status.success(), "{}", text(&out));
    let verify = ssd(dir.path(), &["data", "verify", "s.hdf5", "--env", "fetch-stack"]);
    assert_clear_failure(&verify, &["fetch-stack", "fetch-slide"]);
    // Without the attribute or a telling name, the task must be given.
    {
        let _turn = hdf5_turn();
        let data = FetchDataset::read(dir.path().join("s.hdf5")).unwrap();
        data.write(dir.path().join("buffer.hdf5"), &Attributes::new()).unwrap();
    }
    let verify = ssd(dir.path(), &["data", "verify", "buffer.hdf5"]);
    assert_clear_failure(&verify, &["cannot tell which Fetch task", "--env"]);
}

#[test]
fn bad_fetch_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, keys: &[(&str, [usize; 3])], nan_in: Option<&str>| {
        let _turn = hdf5_turn();
        let path = dir.path().join(name);
        let file = hdf5::File::create(&path).unwrap();
        for &(key, shape) in keys {
            let mut arr = ndarray::Array3::<f32>::zeros(shape);
            if nan_in == Some(key) {
                arr[[1, 2, 0]] = f32::NAN;
            }
            file.new_dataset_builder().with_data(&arr).create(key).unwrap();
        }
        file.close().unwrap();
    };
    let (o, ag, g, u) =
        (("o", [2, 50, 25]), ("ag", [2, 50, 3]), ("g", [2, 49, 3]), ("u", [2, 49, 4]));
    write("fetch-push-no-u.hdf5", &[o, ag, g], None);
    write("fetch-push-nan.hdf5", &[o, ag, g, u], Some("o"));
    write("fetch-push-short.hdf5", &[o, ag, g, ("u", [2, 48, 4])], None);

    for command in ["verify", "inspect"] {
        let out = ssd(dir.path(), &["data", command, "fetch-push-no-u.hdf5"]);
        assert_clear_failure(&out, &["fetch-push-no-u.hdf5", "missing key 'u'"]);
        let out = ssd(dir.path(), &["data", command, "fetch-push-nan.hdf5"]);
        assert_clear_failure(&out, &["fetch-push-nan.hdf5", "'o'", "non-finite"]);
        let out = ssd(dir.path(), &["data", command, "fetch-push-short.hdf5"]);
        assert_clear_failure(&out, &["fetch-push-short.hdf5", "'u'", "[2, 49, 4]"]);
    }
}

#[test]
fn a_file_another_process_has_open_is_reported_as_locked_not_damaged() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fetch-push.hdf5");
    // This process writes the file and keeps it open (HDF5 locks it) while `ssd` reads it.
    let _turn = hdf5_turn();
    let file = hdf5::File::create(&path).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ssd"))
        .current_dir(dir.path())
        .args(["data", "inspect", "fetch-push.hdf5"])
        .output()
        .expect("the ssd binary runs");
    file.close().unwrap();
    assert_clear_failure(&out, &["fetch-push.hdf5", "locked by another process"]);
    assert!(!text(&out).contains("damaged"), "{}", text(&out));
}

/// h5py reads what we write (`cargo xtask test` provides it through SSD_TEST_PYTHONPATH, as for
/// the ssd-data tests; skipped without it).
#[test]
fn h5py_reads_a_generated_fetch_file() {
    let Some(pythonpath) = std::env::var_os("SSD_TEST_PYTHONPATH") else {
        eprintln!(
            "SSD_TEST_PYTHONPATH is not set (run `cargo xtask test`): skipping the h5py check"
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = ssd(dir.path(), &["gen-data", "fetch-pick-and-place", "--episodes", "2"]);
    assert!(out.status.success(), "{}", text(&out));
    let script = r#"
import sys, h5py
with h5py.File(sys.argv[1], "r") as f:
    shapes = {k: f[k].shape for k in ("o", "ag", "g", "u")}
    assert shapes == {"o": (2, 50, 25), "ag": (2, 50, 3), "g": (2, 49, 3), "u": (2, 49, 4)}, shapes
    assert all(f[k].dtype == "float32" for k in shapes)
    assert abs(f["o"][1, 0, 3:6] - f["ag"][1, 0]).max() == 0
    print(f.attrs["env"], f.attrs["expert"])
"#;
    let out = output(
        Command::new(std::env::var("PYTHON").unwrap_or_else(|_| "python3".into()))
            .env("PYTHONPATH", pythonpath)
            .arg("-c")
            .arg(script)
            .arg(dir.path().join("data/fetch-pick-and-place.hdf5")),
    );
    assert!(out.status.success(), "h5py failed: {}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("fetch-pick-and-place grasp-lift-carry"));
}

/// A tiny Fetch experiment: 40 episodes, a tiny model, 4 iterations.
const FETCH_CONFIG: &str = r#"
env = "fetch-push"
[dataset]
path = "data/tiny-push.hdf5"
episodes = 40
expert_fraction = 0.1
seed = 3
keep_obs_dims = 11
normalizer = "min-max"
[sampler]
horizon = 16
batch_size = 8
in_window_prob = 0.5
pad_after_goal = true
windows = "inside"
seed = 0
[model]
preset = "tiny"
[diffusion]
n_timesteps = 4
action_weight = 10.0
action_weight_steps = "first"
mask_inpainted_loss = true
init_noise_scale = 0.5
step_noise_scale = 0.5
clip_denoised = true
[critic]
hidden = [32, 32]
learning_rate = 2e-4
gamma = 0.98
tau = 0.005
target_every = 2
target = "goal-chaining"
next_action = "dataset"
target_heads = "min"
[train]
steps = 4
learning_rate = 2e-4
seed = 0
backend = "flex"
log_every = 1
checkpoint_every = 2
[eval]
episodes = 3
target_v = 0.025
at_end = true
follower = "plan-actions"
"#;

#[test]
fn ssd_trains_and_evaluates_on_fetch() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("push.toml"), FETCH_CONFIG).unwrap();
    let out = ssd(dir.path(), &["train", "fetch-push", "--config", "push.toml"]);
    let t = text(&out);
    assert!(out.status.success(), "{t}");
    assert!(t.contains("generating it by GoFAR's procedure"), "{t}");
    // 40 episodes of 49 steps, 11 of 25 observation dims kept, windows of h + 1 = 17 steps.
    assert!(t.contains("40 of 49..49 steps (mean 49.0, 11 observation dims)"), "{t}");
    assert!(t.contains("windows of 17 steps") && t.contains("4 iterations"), "{t}");
    // The end-of-training evaluation: a plan every step for every episode not at its goal.
    let line = t.lines().find(|l| l.starts_with("fetch-push (3 episodes")).expect(&t);
    assert!(line.contains("v = 0.025, replanning every 1): success"), "{line}");
    let run = dir.path().join("runs/fetch-push/default");
    let eval: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(run.join("checkpoints/step-00000004/eval.json")).unwrap(),
    )
    .unwrap();
    let report = &eval[0];
    let returns = report["returns"].as_array().unwrap();
    assert_eq!(returns.len(), 3);
    for r in returns {
        // sum_t 0.98^t (r_t + 1) over 50 steps lies in [0, (1 - 0.98^50) / 0.02].
        let r = r.as_f64().unwrap();
        assert!((0.0..=31.8).contains(&r), "{r}");
    }
    let plans = report["plans"].as_u64().unwrap();
    assert!(plans <= 150, "{plans}");
    let success = report["success"].as_f64().unwrap();
    let distances = report["final_distances"].as_array().unwrap();
    let reached = distances.iter().filter(|d| d.as_f64().unwrap() < 0.05).count();
    assert_eq!(success, reached as f64 / 3.0, "{report}");

    // `ssd eval` re-evaluates it with other settings; the Maze2D protocol flags are refused.
    let out = ssd(
        dir.path(),
        &["eval", "runs/fetch-push/default", "--episodes", "2", "--target-v", "0.5"],
    );
    let t = text(&out);
    assert!(out.status.success(), "{t}");
    assert!(t.contains("fetch-push (2 episodes, v = 0.5, replanning every 1)"), "{t}");
    // The critic's best of several plans per replanning (loaded from the checkpoint).
    let args = ["eval", "runs/fetch-push/default", "--episodes", "2"];
    let out = ssd(dir.path(), &[&args[..], &["--set", "eval.plan_candidates=3"]].concat());
    let t = text(&out);
    assert!(out.status.success(), "{t}");
    assert!(t.contains("replanning every 1, the critic's best of 3): success"), "{t}");
    let eval: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(run.join("checkpoints/step-00000004/eval.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(eval[0]["candidates"], 3, "{eval}");
    // A critic fitted alone on the run's batches is the run's critic (its next actions come
    // from the dataset): choosing the candidates by its heads evaluates the same episodes.
    let fit = |extra: &[&str]| {
        let args = ["diagnose", "critic-fit", "fetch-push", "--config", "push.toml"];
        let out = ssd(dir.path(), &[&args[..], &["--every", "2"], extra].concat());
        assert!(out.status.success(), "{}", text(&out));
        text(&out)
    };
    let t = fit(&["--out", "fit"]);
    assert!(t.contains("critic-only fit of fetch-push (4 updates") && t.contains("inputs raw"));
    assert_eq!(
        t.lines().filter(|l| matches!(l.split_whitespace().next(), Some("2" | "4"))).count(),
        2,
        "{t}"
    );
    let points: serde_json::Value = read_json(dir.path(), "fit/fit.json");
    assert_eq!(points[1]["updates"], 4, "{points}");
    let heads = ["--set", "eval.critic_heads=fit/critic.bpk", "--out", "by-fit.json"];
    let out = ssd(dir.path(), &[&args[..], &["--set", "eval.plan_candidates=3"], &heads].concat());
    assert!(out.status.success(), "{}", text(&out));
    let by_fit: serde_json::Value = read_json(dir.path(), "by-fit.json");
    for key in ["success", "returns", "final_distances", "plans"] {
        assert_eq!(by_fit[0][key], eval[0][key], "{key}: {by_fit} against {eval}");
    }
    // The heads are read on Fetch: a file that holds none is a clear error.
    std::fs::write(dir.path().join("bad.bpk"), "not a critic").unwrap();
    let bad = ["--set", "eval.plan_candidates=3", "--set", "eval.critic_heads=bad.bpk"];
    let out = ssd(dir.path(), &[&args[..], &bad].concat());
    assert!(!out.status.success() && text(&out).contains("bad.bpk"), "{}", text(&out));
    assert!(!text(&out).contains("panicked"), "{}", text(&out));
    // A critic fitted with normalised inputs chooses with them.
    let t = fit(&["--out", "fit-n", "--set", "critic.normalize_inputs=true"]);
    assert!(t.contains("inputs normalised") && t.contains("critic.normalize_inputs=true"), "{t}");
    let heads = [
        "--set",
        "eval.critic_heads=fit-n/critic.bpk",
        "--set",
        "critic.normalize_inputs=true",
        "--out",
        "by-fit-n.json",
    ];
    let out = ssd(dir.path(), &[&args[..], &["--set", "eval.plan_candidates=3"], &heads].concat());
    assert!(out.status.success(), "{}", text(&out));
    assert!(dir.path().join("by-fit-n.json").is_file());
    let out = ssd(dir.path(), &["eval", "runs/fetch-push/default", "--multi"]);
    assert_clear_failure(&out, &["--single and --multi are the Maze2D protocols"]);

    // `ssd diagnose fetch`: its plans along the expert's episodes, one line per target value.
    let args = ["diagnose", "fetch", "runs/fetch-push/default", "--target-v", "0.2,1"];
    let out = ssd(dir.path(), &[&args[..], &["--episodes", "2"]].concat());
    let t = text(&out);
    assert!(out.status.success(), "{t}");
    assert_eq!(t.lines().filter(|l| l.contains("first planned movement")).count(), 2, "{t}");
    let agreement: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(run.join("diagnostics/agreement.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(agreement[1]["target_v"], 1.0);
    let cosine = agreement[0]["cosine"].as_f64().unwrap();
    assert!((-1.0..=1.0).contains(&cosine), "{agreement}");

    // A Maze2D dataset key in a Fetch config is named.
    let bad = FETCH_CONFIG.replace("episodes = 40\n", "episodes = 40\nsamples = 100\n");
    std::fs::write(dir.path().join("bad.toml"), bad).unwrap();
    let out = ssd(dir.path(), &["train", "fetch-push", "--config", "bad.toml"]);
    assert_clear_failure(&out, &["bad.toml", "dataset.samples is not a setting of fetch-push"]);
}

#[test]
fn a_baseline_trains_and_evaluates_in_the_evaluation_loop() {
    let dir = tempfile::tempdir().unwrap();
    let gen_data = ["gen-data", "fetch-reach", "--episodes", "40", "--out", "reach.hdf5"];
    assert!(ssd(dir.path(), &gen_data).status.success());
    let args = ["baseline", "gcsl", "fetch-reach", "--data", "reach.hdf5", "--updates", "30"];
    let out = ssd(dir.path(), &[&args[..], &["--episodes", "2", "--out", "gcsl.json"]].concat());
    let t = text(&out);
    assert!(out.status.success(), "{t}");
    assert!(t.contains("gcsl fetch-reach (30 updates") && t.contains("success"), "{t}");
    let json: serde_json::Value = read_json(dir.path(), "gcsl.json");
    assert_eq!(json["eval"]["episodes"], 2);
    assert_eq!(json["config"]["updates"], 30);
    // Fewer observation dims, as SSD's Fetch configs keep.
    let keep =
        [&args[..], &["--episodes", "1", "--keep-obs-dims", "6", "--out", "k.json"]].concat();
    assert!(ssd(dir.path(), &keep).status.success());
    let k: serde_json::Value = read_json(dir.path(), "k.json");
    assert_eq!(k["config"]["keep_obs_dims"], 6);
    // The methods with a critic, at GoFAR's settings for each.
    for (method, lr) in [("wgcsl", 5e-4), ("gofar", 1e-3), ("am", 1e-3), ("ddpg", 1e-3)] {
        let args = ["baseline", method, "fetch-reach", "--data", "reach.hdf5", "--updates", "30"];
        let out = ssd(dir.path(), &[&args[..], &["--episodes", "1", "--out", "m.json"]].concat());
        assert!(out.status.success(), "{}", text(&out));
        let m: serde_json::Value = read_json(dir.path(), "m.json");
        assert_eq!(m["method"], method);
        assert_eq!(m["config"]["critic_lr"], lr);
        if method == "wgcsl" {
            assert_eq!(m["config"]["advantage"], "td-error", "WGCSL's default advantage");
        }
        if method == "am" {
            assert_eq!(m["config"]["am_chaining"], "method", "AM's default chaining");
            assert_eq!(m["config"]["conservative_weight"], 0.0, "no conservative term");
        }
        if method == "gofar" {
            assert!(m["config"].get("gofar_weight_cap").is_none(), "no cap by default");
            assert_eq!(m["config"]["discriminator_init"], "xavier", "ours by default");
        }
        assert!(m["config"].get("adam_epsilon").is_none(), "burn's epsilon by default");
    }
    // GoFAR with its weights capped (ours, a diagnostic).
    let gofar = ["baseline", "gofar", "fetch-reach", "--data", "reach.hdf5", "--updates", "30"];
    let flags = ["--episodes", "1", "--gofar-weight-cap", "10", "--out", "g.json"];
    let eps = ["--adam-epsilon", "1e-8", "--discriminator-init", "torch"];
    let out = ssd(dir.path(), &[&gofar[..], &flags, &eps].concat());
    assert!(out.status.success(), "{}", text(&out));
    let g: serde_json::Value = read_json(dir.path(), "g.json");
    assert_eq!(g["config"]["gofar_weight_cap"], 10.0);
    assert_eq!(g["config"]["discriminator_init"], "torch", "GoFAR's code");
    assert_eq!(g["config"]["adam_epsilon"], 1e-8, "PyTorch's epsilon, GoFAR's code");
    let wrong = ssd(dir.path(), &[&gofar[..], &["--adam-epsilon", "0"]].concat());
    assert_clear_failure(&wrong, &["adam_epsilon must be in (0, 1)"]);
    // GCSL without relabelling (GoFAR's `gcbc`); a probability out of range is refused.
    let gcsl = ["baseline", "gcsl", "fetch-reach", "--data", "reach.hdf5", "--updates", "30"];
    let flags = ["--episodes", "1", "--future-p", "0", "--out", "p.json"];
    let out = ssd(dir.path(), &[&gcsl[..], &flags].concat());
    assert!(out.status.success(), "{}", text(&out));
    let p: serde_json::Value = read_json(dir.path(), "p.json");
    assert_eq!(p["config"]["future_p"], 0.0);
    let wrong = ssd(dir.path(), &[&gcsl[..], &["--future-p", "2"]].concat());
    assert_clear_failure(&wrong, &["relabelling probability must be in [0, 1]"]);
    // AM as GoFAR's code runs it: its chained targets and its conservative term.
    let am = ["baseline", "am", "fetch-reach", "--data", "reach.hdf5", "--updates", "30"];
    let flags = ["--episodes", "1", "--am-chaining", "gofar-code", "--conservative-weight", "1"];
    let out = ssd(dir.path(), &[&am[..], &flags, &["--out", "a.json"]].concat());
    assert!(out.status.success(), "{}", text(&out));
    let a: serde_json::Value = read_json(dir.path(), "a.json");
    assert_eq!(a["config"]["am_chaining"], "gofar-code");
    assert_eq!(a["config"]["conservative_weight"], 1.0);
    // Checkpoints: a finished run is evaluated again, on another seed, without training.
    let ck = ["--episodes", "1", "--checkpoints", "ck", "--checkpoint-every", "10"];
    let out = ssd(dir.path(), &[&am[..], &ck, &["--out", "c1.json"]].concat());
    assert!(out.status.success(), "{}", text(&out));
    assert!(dir.path().join("ck/checkpoint/state.json").exists());
    let again = [&am[..], &ck, &["--eval-seed", "7", "--out", "c2.json"]].concat();
    let out = ssd(dir.path(), &again);
    let t = text(&out);
    assert!(out.status.success() && t.contains("resumed after update 30"), "{t}");
    let c2: serde_json::Value = read_json(dir.path(), "c2.json");
    assert_eq!(c2["eval"]["seed"], 7);
    let other = [&am[..], &ck, &["--seed", "1"]].concat();
    assert_clear_failure(&ssd(dir.path(), &other), &["written with other settings"]);
    let wrong =
        ssd(dir.path(), &["baseline", "ddpg", "fetch-reach", "--am-chaining", "gofar-code"]);
    assert_clear_failure(&wrong, &["are AM settings; ddpg has neither"]);
    let wrong = ssd(dir.path(), &["baseline", "am", "fetch-reach", "--gofar-weight-cap", "10"]);
    assert_clear_failure(&wrong, &["--gofar-weight-cap is a GoFAR setting"]);
    let wrong =
        ssd(dir.path(), &["baseline", "gcsl", "fetch-reach", "--discriminator-init", "torch"]);
    assert_clear_failure(&wrong, &["--discriminator-init is a GoFAR setting"]);
    let wrong = ssd(dir.path(), &["baseline", "gcsl", "fetch-reach", "--no-discount-weights"]);
    assert_clear_failure(&wrong, &["--no-discount-weights is a WGCSL setting"]);
    let wrong = ssd(dir.path(), &["baseline", "ddpg", "fetch-reach", "--advantage", "td-error"]);
    assert_clear_failure(&wrong, &["--advantage is a WGCSL setting"]);
    let policy = ["baseline", "wgcsl", "fetch-reach", "--data", "reach.hdf5", "--updates", "30"];
    let out = ssd(
        dir.path(),
        &[&policy[..], &["--episodes", "1", "--advantage", "policy", "--out", "t.json"]].concat(),
    );
    assert!(out.status.success(), "{}", text(&out));
    let t: serde_json::Value = read_json(dir.path(), "t.json");
    assert_eq!(t["config"]["advantage"], "policy");
    let unknown = ssd(dir.path(), &["baseline", "gofar2", "fetch-reach"]);
    let t = text(&unknown);
    assert!(!unknown.status.success() && t.contains("'gofar2'") && t.contains("'gofar'"), "{t}");
    // Data of another task's spaces is a clear error, before any training.
    let wrong = ssd(dir.path(), &["baseline", "gcsl", "fetch-push", "--data", "reach.hdf5"]);
    let t = text(&wrong);
    assert!(!wrong.status.success() && !t.contains("panicked"), "{t}");
    assert!(t.contains("10 dims") && t.contains("fetch-push has 25"), "{t}");
}

/// The JSON file `name` in `dir` (a record an `--out` flag wrote).
fn read_json(dir: &Path, name: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join(name)).unwrap()).unwrap()
}
