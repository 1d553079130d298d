//! Dataset files as `ssd data inspect` and `ssd data verify` see them: a summary of a file in
//! D4RL's (Maze2D) or GoFAR's (Fetch) layout, and the replay of its recorded actions through our
//! simulator, judged against a tolerance.

use std::path::Path;
use std::time::Instant;

use ndarray::ArrayView2;
use ssd_data::{
    D4rlDataset, EntrySummary, FETCH_ACTION_DIM, FETCH_GOAL_DIM, FetchDataset, column_stats,
    list_entries, read_attributes,
};
use ssd_env::fetch::DISTANCE_THRESHOLD;
use ssd_env::{FetchTask, MazeLayout};

use super::{
    EpisodeDeviation, ObsGroup, SPREAD_PERTURBATION, SegmentDeviation, guess_fetch_task,
    guess_layout, replay_fetch, replay_maze2d,
};
use crate::error::TrainError;

/// `writeln!` into a `String`, which cannot fail.
macro_rules! say {
    ($out:expr, $($arg:tt)*) => {{
        use std::fmt::Write as _;
        let _ = writeln!($out, $($arg)*);
    }};
}

fn worker_threads(threads: Option<usize>) -> usize {
    threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1)
}

/// The two file layouts we read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Layout {
    /// D4RL's: `observations`, `actions`, ... (Maze2D).
    D4rl,
    /// GoFAR's Fetch buffers: `o`, `ag`, `g`, `u`.
    Fetch,
}

/// A file is in the Fetch layout when it has any of GoFAR's keys and no `observations`.
fn layout_of(entries: &[EntrySummary]) -> Layout {
    let has = |key: &str| entries.iter().any(|e| e.key == key);
    if !has("observations") && ["o", "ag", "g", "u"].iter().any(|k| has(k)) {
        Layout::Fetch
    } else {
        Layout::D4rl
    }
}

/// What `ssd data inspect` prints of a file in D4RL's (Maze2D) or GoFAR's (Fetch) layout:
/// keys, shapes, dtypes, attributes, segment or episode counts and per-column statistics.
pub fn inspect_file(path: &Path) -> Result<String, TrainError> {
    let mut out = String::new();
    let entries = list_entries(path)?;
    let attributes = read_attributes(path)?;
    let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    say!(out, "file: {} ({:.1} MB)", path.display(), size as f64 / 1e6);
    if !attributes.is_empty() {
        say!(out, "attributes:");
        for (k, v) in &attributes {
            say!(out, "  {k} = {v}");
        }
    }
    say!(out, "datasets:");
    say!(out, "  {:<24} {:<14} {:<9} filters", "key", "shape", "dtype");
    for e in &entries {
        say!(
            out,
            "  {:<24} {:<14} {:<9} {}",
            e.key,
            format!("{:?}", e.shape),
            e.dtype,
            e.filters.join(", ")
        );
    }
    if layout_of(&entries) == Layout::Fetch {
        inspect_fetch(&FetchDataset::read(path)?, &mut out);
        return Ok(out);
    }
    let data = D4rlDataset::read(path)?;
    let segments = data.timeout_segments();
    let lens: Vec<usize> = segments.iter().map(|s| s.len()).collect();
    let (min, max) = (lens.iter().min().unwrap_or(&0), lens.iter().max().unwrap_or(&0));
    say!(out, "rows: {}", data.len());
    say!(
        out,
        "segments (split at timeouts/terminals): {} (length min {min}, mean {:.1}, max {max}); terminals: {}",
        segments.len(),
        data.len() as f64 / segments.len().max(1) as f64,
        data.terminals.iter().filter(|&&t| t).count(),
    );
    let reward_sum: f64 = data.rewards.iter().map(|&r| r as f64).sum();
    say!(
        out,
        "rewards: mean {:.4}, nonzero in {:.1}% of rows",
        reward_sum / data.len() as f64,
        100.0 * data.rewards.iter().filter(|&&r| r != 0.0).count() as f64 / data.len() as f64
    );
    let mut tables = vec![("observations", &data.observations), ("actions", &data.actions)];
    tables.extend(data.infos.iter().map(|(k, v)| (k.as_str(), v)));
    for (name, arr) in tables {
        say!(out, "{name} per column: min / max / mean / std");
        for (j, s) in column_stats(arr.view()).iter().enumerate() {
            say!(out, "  [{j}] {:>9.4} {:>9.4} {:>9.4} {:>9.4}", s.min, s.max, s.mean, s.std);
        }
    }
    Ok(out)
}

/// The Fetch part of `inspect`: sizes, final success, how often the achieved goal moves, and
/// per-column statistics.
fn inspect_fetch(data: &FetchDataset, out: &mut String) {
    let (n, t, d) = (data.n_episodes, data.obs_per_episode, data.obs_dim);
    say!(out, "episodes: {n} of {t} observations and {} actions; observation size {d}", t - 1);
    let ag = |ep: usize, s: usize| &data.ag[(ep * t + s) * 3..(ep * t + s + 1) * 3];
    let g_last = |ep: usize| &data.g[(ep * (t - 1) + t - 2) * 3..(ep * (t - 1) + t - 1) * 3];
    let distance = |a: &[f32], b: &[f32]| {
        a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum::<f64>().sqrt()
    };
    let successes = (0..n).filter(|&ep| distance(ag(ep, t - 1), g_last(ep)) < DISTANCE_THRESHOLD);
    let moved = (0..n).filter(|&ep| distance(ag(ep, t - 1), ag(ep, 0)) > 0.01);
    say!(
        out,
        "final success (last achieved goal within {DISTANCE_THRESHOLD} of the goal): {:.1}% of \
         episodes; achieved goal moved more than 1 cm in {:.1}%",
        100.0 * successes.count() as f64 / n as f64,
        100.0 * moved.count() as f64 / n as f64
    );
    for (name, values, width) in [
        ("o", &data.o, d),
        ("ag", &data.ag, FETCH_GOAL_DIM),
        ("g", &data.g, FETCH_GOAL_DIM),
        ("u", &data.u, FETCH_ACTION_DIM),
    ] {
        let rows = values.len() / width;
        let view = ArrayView2::from_shape((rows, width), values).expect("checked by the reader");
        say!(out, "{name} per column: min / max / mean / std");
        for (j, s) in column_stats(view).iter().enumerate() {
            say!(out, "  [{j}] {:>9.4} {:>9.4} {:>9.4} {:>9.4}", s.min, s.max, s.mean, s.std);
        }
    }
}

/// How `ssd data verify` judges a file.
#[derive(Debug, Clone)]
pub struct VerifyOptions {
    /// The maze or Fetch task (`None`: from the file's `env` attribute or its name).
    pub env: Option<String>,
    /// Largest acceptable deviation (see `ssd data verify --help`).
    pub tolerance: f64,
    /// Worker threads (`None`: all cores).
    pub threads: Option<usize>,
    /// How many of the worst segments or episodes to list.
    pub show: usize,
}

/// A file replayed and judged: the report `ssd data verify` prints, and whether it passed.
#[derive(Debug, Clone)]
pub struct Verdict {
    /// The report, lines of text ending in PASS or FAIL.
    pub text: String,
    /// Whether every segment or episode replays within the tolerance.
    pub passed: bool,
}

/// Replays a file's recorded actions through our simulator and judges the largest deviation:
/// Maze2D from its recorded states per segment ([`replay_maze2d`]), Fetch from each episode's
/// recorded object position and goal ([`replay_fetch`]).
pub fn verify_file(path: &Path, options: &VerifyOptions) -> Result<Verdict, TrainError> {
    let attributes = read_attributes(path)?;
    if layout_of(&list_entries(path)?) == Layout::Fetch {
        verify_fetch(path, options, &attributes)
    } else {
        verify_maze2d(path, options, &attributes)
    }
}

/// How a replay ran: the file, its environment, on how many threads, for how long.
struct Replayed<'a, E> {
    path: &'a Path,
    env: E,
    threads: usize,
    seconds: f64,
}

/// `verify` for a Maze2D file: the one-step and open-loop replay of every segment.
fn verify_maze2d(
    path: &Path,
    options: &VerifyOptions,
    attributes: &ssd_data::Attributes,
) -> Result<Verdict, TrainError> {
    let layout: MazeLayout = match &options.env {
        Some(name) => name.parse()?,
        None => guess_layout(path, attributes).ok_or_else(|| TrainError::Undetermined {
            path: path.to_path_buf(),
            message: "cannot tell which maze it holds; pass --env maze2d-umaze|medium|large".into(),
        })?,
    };
    let data = D4rlDataset::read(path)?;
    let threads = worker_threads(options.threads);
    let start = Instant::now();
    let report = replay_maze2d(&data, layout, path, threads)?;
    let replayed = Replayed { path, env: layout, threads, seconds: start.elapsed().as_secs_f64() };
    Ok(maze2d_verdict(&replayed, data.len(), &report, options))
}

/// The judged report of a Maze2D replay of `rows` rows.
fn maze2d_verdict(
    replayed: &Replayed<MazeLayout>,
    rows: usize,
    report: &super::ReplayReport,
    options: &VerifyOptions,
) -> Verdict {
    let Replayed { path, env: layout, threads, seconds: secs } = *replayed;
    let mut out = String::new();
    let mut worst = report.segments.clone();
    worst.sort_by(|a, b| b.one_step.max().total_cmp(&a.one_step.max()));
    let over = worst.iter().filter(|s| s.one_step.max() > options.tolerance).count();
    let sorted = |f: fn(&SegmentDeviation) -> f64| {
        let mut v: Vec<f64> = report.segments.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v
    };
    let pct = |v: &[f64], p: f64| {
        v.get(((v.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(0.0)
    };
    let step = sorted(|s| s.one_step.max());
    let drift = sorted(|s| s.open_loop.max());
    say!(
        out,
        "file: {} ({layout}, {} rows, {} segments)",
        path.display(),
        rows,
        report.segments.len()
    );
    say!(out, "replayed {rows} steps on {threads} threads in {secs:.1} s");
    if let Some(w) = worst.first() {
        say!(
            out,
            "one-step deviation: largest {:.3e} (qpos {:.3e}, qvel {:.3e}) in the segment at row {} ({} rows)",
            w.one_step.max(),
            w.one_step.qpos,
            w.one_step.qvel,
            w.start,
            w.len
        );
    }
    say!(
        out,
        "per segment, one-step deviation: median {:.3e}, 99% {:.3e}; open-loop drift: median {:.3e}, \
         99% {:.3e}, largest {:.3e}",
        pct(&step, 0.5),
        pct(&step, 0.99),
        pct(&drift, 0.5),
        pct(&drift, 0.99),
        pct(&drift, 1.0)
    );
    worst_segments(&mut out, &worst[..worst.len().min(options.show)]);
    say!(
        out,
        "observations differ from qpos++qvel in {} rows, {} of them right after a timeout \
         (D4RL's stale-observation quirk)",
        report.obs_state_mismatches,
        report.stale_after_timeout
    );
    if over == 0 {
        say!(out, "PASS: every step replays within {:e}", options.tolerance);
    } else {
        say!(
            out,
            "FAIL: {over} of {} segments deviate by more than {:e}",
            report.segments.len(),
            options.tolerance
        );
    }
    Verdict { text: out, passed: over == 0 }
}

/// `verify` for a Fetch file: replay every episode from its recorded start (see
/// [`replay_fetch`]) and judge the largest deviation.
fn verify_fetch(
    path: &Path,
    options: &VerifyOptions,
    attributes: &ssd_data::Attributes,
) -> Result<Verdict, TrainError> {
    let task: FetchTask = match &options.env {
        Some(name) => name.parse()?,
        None => guess_fetch_task(path, attributes).ok_or_else(|| TrainError::Undetermined {
            path: path.to_path_buf(),
            message: "cannot tell which Fetch task it holds; pass --env fetch-reach|fetch-push|\
                      fetch-slide|fetch-pick-and-place"
                .into(),
        })?,
    };
    let data = FetchDataset::read(path)?;
    let threads = worker_threads(options.threads);
    let start = Instant::now();
    let report = replay_fetch(&data, task, path, threads)?;
    let replayed = Replayed { path, env: task, threads, seconds: start.elapsed().as_secs_f64() };
    let sizes = (data.n_episodes, data.obs_per_episode, data.obs_dim);
    Ok(fetch_verdict(&replayed, sizes, &report, options))
}

/// The judged report of a Fetch replay of `n` episodes of `t` observations of `obs_dim`.
fn fetch_verdict(
    replayed: &Replayed<FetchTask>,
    (n, t, obs_dim): (usize, usize, usize),
    report: &super::FetchReplayReport,
    options: &VerifyOptions,
) -> Verdict {
    let Replayed { path, env: task, threads, seconds: secs } = *replayed;
    let mut out = String::new();
    let mut worst: Vec<EpisodeDeviation> = report.episodes.clone();
    worst.sort_by(|a, b| b.max.total_cmp(&a.max));
    let mut sorted: Vec<f64> = report.episodes.iter().map(|e| e.max).collect();
    sorted.sort_by(f64::total_cmp);
    let pct = |p: f64| sorted[((sorted.len() as f64 - 1.0) * p).round() as usize];
    let initial = report.episodes.iter().map(|e| e.initial).fold(0.0, f64::max);
    let over = report.episodes.iter().filter(|e| !e.within(options.tolerance)).count();
    let dim_name = |k: usize| {
        if k < obs_dim { format!("o[{k}]") } else { format!("ag[{}]", k - obs_dim) }
    };
    say!(out, "file: {} ({task}, {n} episodes of {t} observations)", path.display());
    say!(out, "replayed {} steps on {threads} threads in {secs:.1} s", n * (t - 1));
    if let Some(w) = worst.first() {
        say!(
            out,
            "largest observation deviation: {:.3e} (episode {}, observation {}, {}); first \
             observations: largest {initial:.3e}",
            w.max,
            w.episode,
            w.worst_step,
            dim_name(w.worst_dim)
        );
    }
    say!(out, "per episode: median {:.3e}, 99% {:.3e}", pct(0.5), pct(0.99));
    fetch_tables(&mut out, report, (&worst, dim_name), options);
    if report.changing_goals > 0 {
        say!(
            out,
            "{} episodes have a goal that changes within the episode (relabelled data?); they were \
             replayed with their first goal",
            report.changing_goals
        );
    }
    if over == 0 {
        say!(
            out,
            "PASS: every episode replays within {:e} or the simulator's own spread",
            options.tolerance
        );
    } else {
        say!(
            out,
            "FAIL: {over} of {n} episodes deviate by more than {:e} and the simulator's own spread",
            options.tolerance
        );
    }
    Verdict { text: out, passed: over == 0 }
}

/// The per-group table of a Fetch replay and its worst episodes (`dim_name` names an
/// observation or achieved-goal dimension).
fn fetch_tables(
    out: &mut String,
    report: &super::FetchReplayReport,
    (worst, dim_name): (&[EpisodeDeviation], impl Fn(usize) -> String),
    options: &VerifyOptions,
) {
    say!(
        out,
        "per group (spread: the simulator's own, its object's start moved by \
         {SPREAD_PERTURBATION:e}; over: episodes beyond both the tolerance and the spread):\n  \
         {:>10} {:>10} {:>10} {:>6}",
        "group",
        "largest",
        "spread",
        "over"
    );
    for (g, group) in ObsGroup::ALL.iter().enumerate() {
        let largest = report.episodes.iter().map(|e| e.groups[g]).fold(0.0, f64::max);
        let spread = report.episodes.iter().map(|e| e.spread[g]).fold(0.0, f64::max);
        let tolerance = options.tolerance;
        let over = report.episodes.iter().filter(|e| !e.group_within(g, tolerance)).count();
        say!(out, "  {:>10} {largest:>10.3e} {spread:>10.3e} {over:>6}", group.name());
    }
    say!(
        out,
        "worst episodes:\n  {:>9} {:>10} {:>10} {:>6} {:>7}",
        "episode",
        "largest",
        "first obs",
        "obs",
        "dim"
    );
    for e in worst.iter().take(options.show) {
        say!(
            out,
            "  {:>9} {:>10.3e} {:>10.3e} {:>6} {:>7}",
            e.episode,
            e.max,
            e.initial,
            e.worst_step,
            dim_name(e.worst_dim)
        );
    }
}

/// The table of the worst segments of a Maze2D replay.
fn worst_segments(out: &mut String, worst: &[SegmentDeviation]) {
    say!(
        out,
        "worst segments (one step):\n  {:>9} {:>6} {:>10} {:>10} {:>10}",
        "start",
        "rows",
        "step qpos",
        "step qvel",
        "open loop"
    );
    for s in worst {
        say!(
            out,
            "  {:>9} {:>6} {:>10.3e} {:>10.3e} {:>10.3e}",
            s.start,
            s.len,
            s.one_step.qpos,
            s.one_step.qvel,
            s.open_loop.max()
        );
    }
}
