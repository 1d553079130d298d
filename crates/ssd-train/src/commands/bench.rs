//! `ssd bench`: throughput of the environment and of dataset generation, each beside the raw
//! MuJoCo step rate measured in the same run.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use serde::Serialize;
use ssd_env::{GoalEnv, Maze2dCollectConfig, Maze2dEnv, MazeLayout, MazeTask, collect_maze2d};
use ssd_train::datasets::{maze2d_attributes, maze2d_dataset, replay_maze2d};

/// Flags of `ssd bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Samples per dataset-generation measurement.
    #[arg(long, default_value_t = 1_000_000)]
    pub samples: usize,
    /// Repetitions of each measurement (the median is reported).
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// Folder for the JSON and Markdown results.
    #[arg(long, default_value = "results/bench")]
    pub out: PathBuf,
}

#[derive(Debug, Serialize)]
struct Measurement {
    name: String,
    unit: &'static str,
    /// Median over repetitions.
    median: f64,
    min: f64,
    max: f64,
    /// median / the raw MuJoCo step rate of the same run.
    ratio_to_raw_mj_step: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    what: &'static str,
    command: String,
    threads: usize,
    samples: usize,
    repeats: usize,
    measurements: Vec<Measurement>,
}

/// Runs `f` `repeats` times; each run returns (items, seconds); gives sorted rates.
fn rates(
    repeats: usize,
    mut f: impl FnMut() -> anyhow::Result<(usize, f64)>,
) -> anyhow::Result<Vec<f64>> {
    let mut out = Vec::with_capacity(repeats);
    for _ in 0..repeats.max(1) {
        let (items, secs) = f()?;
        out.push(items as f64 / secs);
    }
    out.sort_by(f64::total_cmp);
    Ok(out)
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let steps = args.samples;
    let mut rows: Vec<(String, Vec<f64>)> = Vec::new();

    // The bound: bare mj_step on the U-maze model, constant controls.
    let raw = rates(args.repeats, || {
        let mut env = Maze2dEnv::new(MazeLayout::Umaze, MazeTask::SingleGoal)?;
        env.reset(0);
        let t = Instant::now();
        for _ in 0..steps {
            env.physics_step();
        }
        Ok((steps, t.elapsed().as_secs_f64()))
    })?;
    rows.push(("raw mj_step (umaze model)".into(), raw.clone()));

    for layout in MazeLayout::ALL {
        let env_rates = rates(args.repeats, || {
            let mut env = Maze2dEnv::new(layout, MazeTask::SingleGoal)?;
            env.reset(0);
            let t = Instant::now();
            for k in 0..steps {
                // A bang-bang pattern that keeps the particle moving and hitting walls.
                let a = if (k / 50) % 2 == 0 {
                    [1.0, 0.3]
                } else {
                    [-0.4, -1.0]
                };
                env.step(&a)?;
            }
            Ok((steps, t.elapsed().as_secs_f64()))
        })?;
        rows.push((format!("{layout} env step (GoalEnv::step)"), env_rates));
    }

    let dir = tempfile_dir(&args.out)?;
    for layout in MazeLayout::ALL {
        let config = Maze2dCollectConfig {
            n_samples: steps,
            ..Maze2dCollectConfig::d4rl(layout)
        };
        let collect = rates(args.repeats, || {
            let t = Instant::now();
            let s = collect_maze2d(&config, usize::MAX, |_| {})?;
            Ok((s.len(), t.elapsed().as_secs_f64()))
        })?;
        rows.push((format!("{layout} gen-data: collect"), collect));
        let data = maze2d_dataset(collect_maze2d(&config, usize::MAX, |_| {})?);
        let file = dir.join(format!("{layout}.hdf5"));
        let write = rates(args.repeats, || {
            let t = Instant::now();
            data.write(&file, &maze2d_attributes(&config))?;
            Ok((data.len(), t.elapsed().as_secs_f64()))
        })?;
        rows.push((format!("{layout} gen-data: write HDF5 (gzip)"), write));
        let replay = rates(args.repeats, || {
            let t = Instant::now();
            replay_maze2d(&data, layout, &file, 1)?;
            Ok((data.len(), t.elapsed().as_secs_f64()))
        })?;
        rows.push((format!("{layout} data verify: replay, 1 thread"), replay));
        std::fs::remove_file(&file).ok();
    }
    std::fs::remove_dir(&dir).ok();

    let raw_median = raw[raw.len() / 2];
    let measurements: Vec<Measurement> = rows
        .into_iter()
        .map(|(name, r)| {
            let median = r[r.len() / 2];
            Measurement {
                name,
                unit: "steps/s",
                median,
                min: r[0],
                max: r[r.len() - 1],
                ratio_to_raw_mj_step: median / raw_median,
            }
        })
        .collect();
    let report = Report {
        what: "Maze2D environment and dataset-generation throughput",
        command: format!(
            "cargo xtask bench -- --samples {} --repeats {}",
            args.samples, args.repeats
        ),
        threads: 1,
        samples: args.samples,
        repeats: args.repeats,
        measurements,
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let json = args.out.join("maze2d-env.json");
    std::fs::write(&json, serde_json::to_string_pretty(&report)?)?;
    let mut md = format!(
        "| measurement ({} steps, median of {}) | steps/s | min | max | vs raw mj_step |\n|---|---:|---:|---:|---:|\n",
        report.samples, report.repeats
    );
    for m in &report.measurements {
        md.push_str(&format!(
            "| {} | {:.0} | {:.0} | {:.0} | {:.2} |\n",
            m.name, m.median, m.min, m.max, m.ratio_to_raw_mj_step
        ));
    }
    std::fs::write(args.out.join("maze2d-env.md"), &md)?;
    print!("{md}");
    tracing::info!("wrote {} and maze2d-env.md", json.display());
    Ok(ExitCode::SUCCESS)
}

fn tempfile_dir(base: &std::path::Path) -> anyhow::Result<PathBuf> {
    let dir = base.join(format!(".scratch-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}
