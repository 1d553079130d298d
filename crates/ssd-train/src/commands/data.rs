//! `ssd data inspect` and `ssd data verify`, for D4RL-layout (Maze2D) and GoFAR-layout (Fetch)
//! files.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use ndarray::ArrayView2;
use ssd_data::{
    D4rlDataset, EntrySummary, FETCH_ACTION_DIM, FETCH_GOAL_DIM, FetchDataset, column_stats,
    list_entries, read_attributes,
};
use ssd_env::fetch::DISTANCE_THRESHOLD;
use ssd_env::{FetchTask, MazeLayout};
use ssd_train::datasets::{
    EpisodeDeviation, ObsGroup, SPREAD_PERTURBATION, SegmentDeviation, guess_fetch_task,
    guess_layout, replay_fetch, replay_maze2d,
};

/// Flags of `ssd data inspect`.
#[derive(Debug, clap::Args)]
pub struct InspectArgs {
    /// An HDF5 file in D4RL's layout (ours or a released D4RL file) or in GoFAR's Fetch layout
    /// (o, ag, g, u).
    pub file: PathBuf,
}

/// Flags of `ssd data verify`.
#[derive(Debug, clap::Args)]
pub struct VerifyArgs {
    /// A Maze2D HDF5 file with infos/qpos and infos/qvel, or a Fetch file in GoFAR's layout.
    pub file: PathBuf,
    /// The maze or Fetch task [default: from the file's `env` attribute or its name].
    #[arg(long)]
    pub env: Option<String>,
    /// Largest acceptable deviation; the exit status is 1 if any step exceeds it.
    ///
    /// Maze2D: the one-step deviation (simulator set to each recorded state, stepped with its
    /// action, compared with the next recorded state); open-loop drift is reported but not
    /// judged. The default allows for the f32 rounding of stored states: positions then replay
    /// to < 1e-6, and velocities to < 1e-6 except at the rare steps where the rounding moves a
    /// wall contact across its activation margin (up to ~5e-5 in our own files).
    ///
    /// Fetch: the open-loop deviation of the observations and achieved goals (the simulator
    /// reset to each episode's recorded object position and goal, then driven by its recorded
    /// actions), per group (positions, angles compared on the circle, velocities). Our own
    /// files replay to exactly 0; files made by another simulator differ by its rounding, grown
    /// by contacts along the episode, so an episode also passes within the simulator's own
    /// spread: how far a second replay from an object start moved by 1e-6 drifts (large where
    /// contacts make the task chaotic, as in Slide).
    #[arg(long, default_value_t = 1e-4)]
    pub tolerance: f64,
    /// Worker threads [default: all cores].
    #[arg(long)]
    pub threads: Option<usize>,
    /// How many of the worst segments to list.
    #[arg(long, default_value_t = 5)]
    pub show: usize,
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

pub fn inspect(args: InspectArgs) -> anyhow::Result<ExitCode> {
    let path = &args.file;
    let entries = list_entries(path)?;
    let attributes = read_attributes(path)?;
    let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    println!("file: {} ({:.1} MB)", path.display(), size as f64 / 1e6);
    if !attributes.is_empty() {
        println!("attributes:");
        for (k, v) in &attributes {
            println!("  {k} = {v}");
        }
    }
    println!("datasets:");
    println!("  {:<24} {:<14} {:<9} filters", "key", "shape", "dtype");
    for e in &entries {
        println!(
            "  {:<24} {:<14} {:<9} {}",
            e.key,
            format!("{:?}", e.shape),
            e.dtype,
            e.filters.join(", ")
        );
    }
    if layout_of(&entries) == Layout::Fetch {
        let data =
            FetchDataset::read(path).context("reading it as a Fetch dataset (GoFAR layout)")?;
        inspect_fetch(&data);
        return Ok(ExitCode::SUCCESS);
    }
    let data = D4rlDataset::read(path).context("reading it as a D4RL dataset")?;
    let segments = data.timeout_segments();
    let lens: Vec<usize> = segments.iter().map(|s| s.len()).collect();
    let (min, max) = (lens.iter().min().unwrap_or(&0), lens.iter().max().unwrap_or(&0));
    println!("rows: {}", data.len());
    println!(
        "segments (split at timeouts/terminals): {} (length min {min}, mean {:.1}, max {max}); terminals: {}",
        segments.len(),
        data.len() as f64 / segments.len().max(1) as f64,
        data.terminals.iter().filter(|&&t| t).count(),
    );
    let reward_sum: f64 = data.rewards.iter().map(|&r| r as f64).sum();
    println!(
        "rewards: mean {:.4}, nonzero in {:.1}% of rows",
        reward_sum / data.len() as f64,
        100.0 * data.rewards.iter().filter(|&&r| r != 0.0).count() as f64 / data.len() as f64
    );
    let mut tables = vec![("observations", &data.observations), ("actions", &data.actions)];
    tables.extend(data.infos.iter().map(|(k, v)| (k.as_str(), v)));
    for (name, arr) in tables {
        println!("{name} per column: min / max / mean / std");
        for (j, s) in column_stats(arr.view()).iter().enumerate() {
            println!("  [{j}] {:>9.4} {:>9.4} {:>9.4} {:>9.4}", s.min, s.max, s.mean, s.std);
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The Fetch part of `inspect`: sizes, final success, how often the achieved goal moves, and
/// per-column statistics.
fn inspect_fetch(data: &FetchDataset) {
    let (n, t, d) = (data.n_episodes, data.obs_per_episode, data.obs_dim);
    println!("episodes: {n} of {t} observations and {} actions; observation size {d}", t - 1);
    let ag = |ep: usize, s: usize| &data.ag[(ep * t + s) * 3..(ep * t + s + 1) * 3];
    let g_last = |ep: usize| &data.g[(ep * (t - 1) + t - 2) * 3..(ep * (t - 1) + t - 1) * 3];
    let distance = |a: &[f32], b: &[f32]| {
        a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum::<f64>().sqrt()
    };
    let successes = (0..n).filter(|&ep| distance(ag(ep, t - 1), g_last(ep)) < DISTANCE_THRESHOLD);
    let moved = (0..n).filter(|&ep| distance(ag(ep, t - 1), ag(ep, 0)) > 0.01);
    println!(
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
        println!("{name} per column: min / max / mean / std");
        for (j, s) in column_stats(view).iter().enumerate() {
            println!("  [{j}] {:>9.4} {:>9.4} {:>9.4} {:>9.4}", s.min, s.max, s.mean, s.std);
        }
    }
}

fn worker_threads(threads: Option<usize>) -> usize {
    threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1)
}

pub fn verify(args: VerifyArgs) -> anyhow::Result<ExitCode> {
    let path = &args.file;
    let attributes = read_attributes(path)?;
    if layout_of(&list_entries(path)?) == Layout::Fetch {
        return verify_fetch(&args, &attributes);
    }
    let layout: MazeLayout = match &args.env {
        Some(name) => name.parse()?,
        None => guess_layout(path, &attributes).with_context(|| {
            format!(
                "cannot tell which maze {} holds; pass --env maze2d-umaze|medium|large",
                path.display()
            )
        })?,
    };
    let data = D4rlDataset::read(path)?;
    let threads = worker_threads(args.threads);
    let start = Instant::now();
    let report = replay_maze2d(&data, layout, path, threads)?;
    let secs = start.elapsed().as_secs_f64();

    let mut worst = report.segments.clone();
    worst.sort_by(|a, b| b.one_step.max().total_cmp(&a.one_step.max()));
    let over = worst.iter().filter(|s| s.one_step.max() > args.tolerance).count();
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
    println!(
        "file: {} ({layout}, {} rows, {} segments)",
        path.display(),
        data.len(),
        report.segments.len()
    );
    println!("replayed {} steps on {threads} threads in {secs:.1} s", data.len());
    if let Some(w) = worst.first() {
        println!(
            "one-step deviation: largest {:.3e} (qpos {:.3e}, qvel {:.3e}) in the segment at row {} ({} rows)",
            w.one_step.max(),
            w.one_step.qpos,
            w.one_step.qvel,
            w.start,
            w.len
        );
    }
    println!(
        "per segment, one-step deviation: median {:.3e}, 99% {:.3e}; open-loop drift: median {:.3e}, \
         99% {:.3e}, largest {:.3e}",
        pct(&step, 0.5),
        pct(&step, 0.99),
        pct(&drift, 0.5),
        pct(&drift, 0.99),
        pct(&drift, 1.0)
    );
    println!(
        "worst segments (one step):\n  {:>9} {:>6} {:>10} {:>10} {:>10}",
        "start", "rows", "step qpos", "step qvel", "open loop"
    );
    for s in worst.iter().take(args.show) {
        println!(
            "  {:>9} {:>6} {:>10.3e} {:>10.3e} {:>10.3e}",
            s.start,
            s.len,
            s.one_step.qpos,
            s.one_step.qvel,
            s.open_loop.max()
        );
    }
    println!(
        "observations differ from qpos++qvel in {} rows, {} of them right after a timeout \
         (D4RL's stale-observation quirk)",
        report.obs_state_mismatches, report.stale_after_timeout
    );
    if over == 0 {
        println!("PASS: every step replays within {:e}", args.tolerance);
        Ok(ExitCode::SUCCESS)
    } else {
        println!(
            "FAIL: {over} of {} segments deviate by more than {:e}",
            report.segments.len(),
            args.tolerance
        );
        Ok(ExitCode::from(1))
    }
}

/// `verify` for a Fetch file: replay every episode from its recorded start (see
/// [`replay_fetch`]) and judge the largest deviation.
fn verify_fetch(args: &VerifyArgs, attributes: &ssd_data::Attributes) -> anyhow::Result<ExitCode> {
    let path: &Path = &args.file;
    let task: FetchTask = match &args.env {
        Some(name) => name.parse()?,
        None => guess_fetch_task(path, attributes).with_context(|| {
            format!(
                "cannot tell which Fetch task {} holds; pass --env fetch-reach|fetch-push|\
                 fetch-slide|fetch-pick-and-place",
                path.display()
            )
        })?,
    };
    let data = FetchDataset::read(path)?;
    let threads = worker_threads(args.threads);
    let start = Instant::now();
    let report = replay_fetch(&data, task, path, threads)?;
    let secs = start.elapsed().as_secs_f64();

    let (n, t) = (data.n_episodes, data.obs_per_episode);
    let mut worst: Vec<EpisodeDeviation> = report.episodes.clone();
    worst.sort_by(|a, b| b.max.total_cmp(&a.max));
    let mut sorted: Vec<f64> = report.episodes.iter().map(|e| e.max).collect();
    sorted.sort_by(f64::total_cmp);
    let pct = |p: f64| sorted[((sorted.len() as f64 - 1.0) * p).round() as usize];
    let initial = report.episodes.iter().map(|e| e.initial).fold(0.0, f64::max);
    let over = report.episodes.iter().filter(|e| !e.within(args.tolerance)).count();
    let dim_name = |k: usize| {
        if k < data.obs_dim { format!("o[{k}]") } else { format!("ag[{}]", k - data.obs_dim) }
    };
    println!("file: {} ({task}, {n} episodes of {t} observations)", path.display());
    println!("replayed {} steps on {threads} threads in {secs:.1} s", n * (t - 1));
    if let Some(w) = worst.first() {
        println!(
            "largest observation deviation: {:.3e} (episode {}, observation {}, {}); first \
             observations: largest {initial:.3e}",
            w.max,
            w.episode,
            w.worst_step,
            dim_name(w.worst_dim)
        );
    }
    println!("per episode: median {:.3e}, 99% {:.3e}", pct(0.5), pct(0.99));
    println!(
        "per group (spread: the simulator's own, its object's start moved by \
         {SPREAD_PERTURBATION:e}; over: episodes beyond both the tolerance and the spread):\n  \
         {:>10} {:>10} {:>10} {:>6}",
        "group", "largest", "spread", "over"
    );
    for (g, group) in ObsGroup::ALL.iter().enumerate() {
        let largest = report.episodes.iter().map(|e| e.groups[g]).fold(0.0, f64::max);
        let spread = report.episodes.iter().map(|e| e.spread[g]).fold(0.0, f64::max);
        let tolerance = args.tolerance;
        let over = report.episodes.iter().filter(|e| !e.group_within(g, tolerance)).count();
        println!("  {:>10} {largest:>10.3e} {spread:>10.3e} {over:>6}", group.name());
    }
    println!(
        "worst episodes:\n  {:>9} {:>10} {:>10} {:>6} {:>7}",
        "episode", "largest", "first obs", "obs", "dim"
    );
    for e in worst.iter().take(args.show) {
        println!(
            "  {:>9} {:>10.3e} {:>10.3e} {:>6} {:>7}",
            e.episode,
            e.max,
            e.initial,
            e.worst_step,
            dim_name(e.worst_dim)
        );
    }
    if report.changing_goals > 0 {
        println!(
            "{} episodes have a goal that changes within the episode (relabelled data?); they were \
             replayed with their first goal",
            report.changing_goals
        );
    }
    if over == 0 {
        println!(
            "PASS: every episode replays within {:e} or the simulator's own spread",
            args.tolerance
        );
        Ok(ExitCode::SUCCESS)
    } else {
        println!(
            "FAIL: {over} of {n} episodes deviate by more than {:e} and the simulator's own spread",
            args.tolerance
        );
        Ok(ExitCode::from(1))
    }
}
