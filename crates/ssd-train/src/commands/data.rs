//! `ssd data inspect` and `ssd data verify`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use ssd_data::{D4rlDataset, column_stats, list_entries, read_attributes};
use ssd_env::MazeLayout;
use ssd_train::datasets::{SegmentDeviation, guess_layout, replay_maze2d};

/// Flags of `ssd data inspect`.
#[derive(Debug, clap::Args)]
pub struct InspectArgs {
    /// An HDF5 file in D4RL's layout (ours or a released D4RL file).
    pub file: PathBuf,
}

/// Flags of `ssd data verify`.
#[derive(Debug, clap::Args)]
pub struct VerifyArgs {
    /// A Maze2D HDF5 file with infos/qpos and infos/qvel.
    pub file: PathBuf,
    /// The maze [default: from the file's `env` attribute or its name].
    #[arg(long)]
    pub env: Option<String>,
    /// Largest acceptable one-step deviation (simulator set to each recorded state, stepped with
    /// its action, compared with the next recorded state); the exit status is 1 if any step
    /// exceeds it. Open-loop drift is reported but not judged. The default allows for the f32
    /// rounding of stored states: positions then replay to < 1e-6, and velocities to < 1e-6 except
    /// at the rare steps where the rounding moves a wall contact across its activation margin
    /// (up to ~5e-5 in our own files).
    #[arg(long, default_value_t = 1e-4)]
    pub tolerance: f64,
    /// Worker threads [default: all cores].
    #[arg(long)]
    pub threads: Option<usize>,
    /// How many of the worst segments to list.
    #[arg(long, default_value_t = 5)]
    pub show: usize,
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

pub fn verify(args: VerifyArgs) -> anyhow::Result<ExitCode> {
    let path = &args.file;
    let attributes = read_attributes(path)?;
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
    let threads =
        args.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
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
