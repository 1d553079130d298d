//! The trainer as a library (without the `ssd` program): a run resumed from a checkpoint ends
//! exactly as an uninterrupted one, an experiment stops on request and resumes, and a trained
//! checkpoint plans through `ssd-plan`.

use std::ops::ControlFlow;
use std::path::Path;

use ssd_env::{Maze2dCollectConfig, MazeLayout, MazeTask, collect_maze2d};
use ssd_train::TrainError;
use ssd_train::config::ExperimentConfig;
use ssd_train::datasets::{PreparedData, maze2d_dataset, prepare_data};
use ssd_train::eval::{MazePlanner, evaluate_checkpoint, load_planner};
use ssd_train::experiment;
use ssd_train::progress::Progress;
use ssd_train::run::{CheckpointState, RunDir, load_critic};
use ssd_train::trainer::train;

/// The tiny experiment of `tests/cli.rs`: seconds per run.
const CONFIG: &str = include_str!("tiny.toml");

fn setup() -> (ExperimentConfig, PreparedData) {
    setup_with(&[])
}

/// [`setup`] with more `--set` overrides.
fn setup_with(more: &[&str]) -> (ExperimentConfig, PreparedData) {
    let path = Path::new("tiny.toml");
    let sets: Vec<String> = ["train.steps=6", "eval.at_end=false", "eval.plan_candidates=2"]
        .iter()
        .chain(more)
        .map(|s| s.to_string())
        .collect();
    let config = ExperimentConfig::parse(CONFIG, path).unwrap().resolve(None, &sets, path).unwrap();
    let collect = Maze2dCollectConfig {
        n_samples: 3000,
        seed: 1,
        ..Maze2dCollectConfig::d4rl(MazeLayout::Umaze)
    };
    let data = maze2d_dataset(collect_maze2d(&collect, usize::MAX, |_| {}).unwrap());
    let prepared = prepare_data(&config, data, Path::new("memory")).unwrap();
    (config, prepared)
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The `metrics` object of each line of a run's metrics log.
fn metrics(run: &RunDir) -> Vec<serde_json::Value> {
    let text = String::from_utf8(read(&run.metrics_path())).unwrap();
    text.lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["metrics"].clone())
        .collect()
}

#[test]
fn a_resumed_run_ends_exactly_as_an_uninterrupted_one() {
    let default = resumed_and_whole(&[]);
    // With Adam's epsilon set (here far from burn's 1e-5, so that the losses move), each
    // resumed optimiser takes its own up again. The model's reaches the model's optimiser
    // alone: the critic never sees the diffusion model, so its loss stays as it was; the
    // critic's moves the critic's loss, and with it the values that condition the model.
    let model = resumed_and_whole(&["train.adam_epsilon=0.5"]);
    let critic = resumed_and_whole(&["critic.adam_epsilon=0.5"]);
    let last = |m: &[serde_json::Value], key: &str| m[5][key].as_f64().unwrap();
    let (diffusion, value) = ("diffusion_loss", "critic_loss");
    assert_ne!(last(&default, diffusion), last(&model, diffusion), "train.adam_epsilon");
    assert_eq!(last(&default, value), last(&model, value), "the model's epsilon is the model's");
    assert_ne!(last(&default, value), last(&critic, value), "critic.adam_epsilon");
    assert_ne!(last(&default, diffusion), last(&critic, diffusion), "the values condition it");
}

/// Trains the tiny run whole and split at iteration 3, checks that the two end alike, and
/// returns the metrics.
fn resumed_and_whole(sets: &[&str]) -> Vec<serde_json::Value> {
    let (config, prepared) = setup_with(sets);
    let dir = tempfile::tempdir().unwrap();
    let whole = RunDir::create(dir.path().join("whole")).unwrap();
    let summary = train(&config, &prepared, &whole, false, |_| ControlFlow::Continue(())).unwrap();
    assert_eq!((summary.steps, summary.stopped), (6, false));

    // The same run stopped by its caller after iteration 3, then resumed.
    let split = RunDir::create(dir.path().join("split")).unwrap();
    let stop_at_3 = |m: &ssd_train::algorithm::StepMetrics| {
        if m.step == 3 { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    };
    let first = train(&config, &prepared, &split, false, stop_at_3).unwrap();
    assert_eq!((first.steps, first.stopped), (3, true));
    let last = |run: &RunDir| run.latest_checkpoint().unwrap().unwrap();
    let state = |run: &RunDir| CheckpointState::read(&last(run)).unwrap();
    let before = state(&split).train_seconds.unwrap();
    let refused = train(&config, &prepared, &split, false, |_| ControlFlow::Continue(()));
    assert!(refused.unwrap_err().to_string().contains("--resume"), "no silent restart");
    let rest = train(&config, &prepared, &split, true, |_| ControlFlow::Continue(())).unwrap();
    assert_eq!((rest.steps, rest.new_steps), (6, 3));

    // The planning network byte for byte (burn's .bpk files of the optimiser states order
    // their headers differently each time; the metrics below, every loss after the resume,
    // show that those states carried over).
    let ema = "ema.safetensors";
    assert!(read(&last(&whole).join(ema)) == read(&last(&split).join(ema)), "{ema} differs");
    // The checkpoint's state but for its wall-clock time, which covers both calls (the
    // first's as its checkpoint at iteration 3 recorded it: the call itself also spent time
    // before its first iteration, so its `seconds` may exceed it).
    let (mut w, mut s) = (state(&whole), state(&split));
    let (ws, ss) = (w.train_seconds.take().unwrap(), s.train_seconds.take().unwrap());
    assert_eq!(serde_json::to_string(&w).unwrap(), serde_json::to_string(&s).unwrap());
    assert!(ss > before && ws > 0.0, "{ss} s after the resume, {before} before");
    assert!(rest.total_seconds.is_some_and(|t| t >= ss), "the summary counts both calls");
    assert_eq!(metrics(&whole), metrics(&split), "{sets:?}");
    assert_eq!(metrics(&whole).len(), 6);
    metrics(&whole)
}

#[test]
fn a_trained_checkpoint_plans_and_its_evaluation_repeats() {
    let (config, prepared) = setup();
    let dir = tempfile::tempdir().unwrap();
    let run = RunDir::create(dir.path().join("run")).unwrap();
    train(&config, &prepared, &run, false, |_| ControlFlow::Continue(())).unwrap();
    let checkpoint = run.latest_checkpoint().unwrap().unwrap();
    let tasks = [MazeTask::SingleGoal, MazeTask::MultiGoal];
    let reports = evaluate_checkpoint(&checkpoint, &config, &tasks, 2, None, None, 0).unwrap();
    assert_eq!(reports.len(), 2);
    assert_eq!((reports[0].protocol, reports[1].protocol), ("single-task", "multi-task"));
    assert!(
        reports.iter().all(|r| r.candidates == 2 && r.episodes == 2 && r.plans >= 2),
        "{reports:?}"
    );
    // Loaded once, the planner gives the same reports again.
    let planner = MazePlanner::load(&checkpoint, &config).unwrap();
    let again = planner.evaluate(&tasks, 2, config.eval.target_v, planner.replan_every, 0).unwrap();
    for (a, b) in reports.iter().zip(&again) {
        assert_eq!((&a.scores, a.plans, a.first_step), (&b.scores, b.plans, b.first_step));
    }
    // eval.noise_scale replaces the sampler's two noise scales: other plans, the same weights.
    let mut quiet = config.clone();
    quiet.eval.noise_scale = Some(0.0);
    let (_, diffusion, _, _) = load_planner(&checkpoint, &quiet).unwrap();
    let scales = (diffusion.config().init_noise_scale, diffusion.config().step_noise_scale);
    assert_eq!(scales, (0.0, 0.0));
    assert!(config.training_differences(&quiet).is_empty(), "an evaluation setting");
    let still = evaluate_checkpoint(&checkpoint, &quiet, &tasks, 2, None, None, 0).unwrap();
    assert_ne!(still[0].first_step, reports[0].first_step, "the plans change with the noise");
}

#[test]
fn eval_critic_heads_replace_the_checkpoints_critic() {
    let (config, prepared) = setup();
    let dir = tempfile::tempdir().unwrap();
    let mut last = Vec::new();
    for (name, seed) in [("a", 0), ("b", 7)] {
        let mut c = config.clone();
        c.train.seed = seed;
        let run = RunDir::create(dir.path().join(name)).unwrap();
        train(&c, &prepared, &run, false, |_| ControlFlow::Continue(())).unwrap();
        last.push(run.latest_checkpoint().unwrap().unwrap());
    }
    let shape = ssd_model::TrajectoryShape {
        obs_dim: 4,
        action_dim: 2,
        goal_dim: 2,
        horizon: config.sampler.horizon,
    };
    let device = config.train.backend.device().unwrap();
    let value = |checkpoint: &Path, c: &ExperimentConfig| {
        let critic = load_critic(checkpoint, c, shape, &device).unwrap();
        critic.value(&[1.0, 2.0, 0.1, -0.1], &[0.5, -0.5], &[1.0, 1.0]).unwrap()[0]
    };
    let mut with_b = config.clone();
    with_b.eval.critic_heads = Some(last[1].join("critic.bpk"));
    let (own, b) = (value(&last[0], &config), value(&last[1], &config));
    assert_ne!(own, b, "two seeds, two critics");
    assert_eq!(value(&last[0], &with_b), b, "run a's checkpoint planned with b's heads");
}

/// A [`Progress`] that records what it is told and raises `stop` at iteration 3.
struct StopAt3<'a> {
    stop: &'a std::sync::atomic::AtomicBool,
    seen: std::sync::Mutex<Vec<u64>>,
}

impl Progress for StopAt3<'_> {
    fn begin(&self, what: &str, len: u64, done: u64) {
        assert_eq!(what, "train");
        self.seen.lock().unwrap().push(1000 + len * 10 + done);
    }

    fn advance(&self, done: u64, _note: Option<String>) {
        self.seen.lock().unwrap().push(done);
        if done == 3 {
            self.stop.store(true, std::sync::atomic::Ordering::SeqCst);
        }
    }
}

#[test]
fn an_experiment_stops_on_request_and_resumes() {
    let (config, prepared) = setup();
    let dir = tempfile::tempdir().unwrap();
    let run = RunDir::create(dir.path().join("run")).unwrap();
    let stop = std::sync::atomic::AtomicBool::new(false);
    let progress = StopAt3 { stop: &stop, seen: Default::default() };
    let stopped = experiment::train(&config, &prepared, (&run, false), &stop, &progress);
    match stopped {
        Err(TrainError::Stopped { step: 3, steps: 6, .. }) => {}
        other => panic!("expected a stop after iteration 3, got {other:?}"),
    }
    // Begun at 0 of 6, then iterations 1 to 3.
    assert_eq!(*progress.seen.lock().unwrap(), [1060, 1, 2, 3]);
    let go_on = std::sync::atomic::AtomicBool::new(false);
    let rest = experiment::train(&config, &prepared, (&run, true), &go_on, &()).unwrap();
    assert_eq!((rest.steps, rest.new_steps), (6, 3));
    // The config asks for no evaluation at the end; with one, its reports are written.
    assert!(experiment::evaluate_at_end(&config, &run).unwrap().is_none());
    let mut at_end = config.clone();
    (at_end.eval.at_end, at_end.eval.episodes) = (true, 1);
    let reports = experiment::evaluate_at_end(&at_end, &run).unwrap().expect("asked for");
    assert_eq!(reports.summaries().len(), 2, "both Maze2D protocols");
    assert!(run.latest_checkpoint().unwrap().unwrap().join("eval.json").is_file());
}

/// The numbers a fixed-seed tiny run produces: every logged metric of its 6 iterations, then
/// both Maze2D protocols' per-episode scores and plan counts of its evaluation, in a fixed order.
fn tiny_run_numbers() -> Vec<(String, f64)> {
    let (config, prepared) = setup();
    let dir = tempfile::tempdir().unwrap();
    let run = RunDir::create(dir.path().join("run")).unwrap();
    train(&config, &prepared, &run, false, |_| ControlFlow::Continue(())).unwrap();
    let mut numbers = Vec::new();
    for line in metrics(&run) {
        let line = line.as_object().expect("a metrics object");
        let step = line["step"].as_u64().expect("a step");
        for (name, v) in line.iter().filter(|(name, _)| *name != "step") {
            numbers.push((format!("step {step} {name}"), v.as_f64().expect("a number")));
        }
    }
    let checkpoint = run.latest_checkpoint().unwrap().unwrap();
    let tasks = [MazeTask::SingleGoal, MazeTask::MultiGoal];
    for r in evaluate_checkpoint(&checkpoint, &config, &tasks, 2, None, None, 0).unwrap() {
        for (i, score) in r.scores.iter().enumerate() {
            numbers.push((format!("{} episode {i} score", r.protocol), *score));
        }
        numbers.push((format!("{} plans", r.protocol), r.plans as f64));
    }
    numbers
}

/// Behaviour pinned across refactors: the tiny run's numbers against those recorded in
/// `pinned-tiny-run.json` (`SSD_UPDATE_PINS=1` rewrites the file after an intended change).
///
/// On the CPU model that recorded them the numbers repeat bit for bit; other CPU models round
/// differently (burn's kernels pick SIMD paths per CPU), so the comparison allows a relative
/// 1e-4 on the losses and 2 points (under three steps' reward) on each episode's score. Any
/// change of the algorithm, its seeds or the order of its random draws moves the first losses
/// by far more.
#[test]
fn a_fixed_seed_tiny_run_gives_its_pinned_numbers() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/pinned-tiny-run.json");
    let numbers = tiny_run_numbers();
    if std::env::var_os("SSD_UPDATE_PINS").is_some() {
        let map: serde_json::Map<String, serde_json::Value> =
            numbers.iter().map(|(k, v)| (k.clone(), serde_json::json!(v))).collect();
        std::fs::write(&path, serde_json::to_string_pretty(&map).unwrap() + "\n").unwrap();
        return;
    }
    let pinned: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&read(&path)).unwrap();
    let mut names: Vec<&String> = numbers.iter().map(|(k, _)| k).collect();
    names.sort();
    assert_eq!(names, pinned.keys().collect::<Vec<_>>(), "the same numbers, no more, no fewer");
    for (name, got) in &numbers {
        let want = pinned[name].as_f64().unwrap();
        let tolerance = if name.ends_with("score") { 2.0 } else { 1e-4 * want.abs().max(1e-3) };
        assert!((got - want).abs() <= tolerance, "{name}: {got} against the pinned {want}");
    }
}
