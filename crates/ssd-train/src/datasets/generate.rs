//! Dataset files made from scratch: Maze2D by the D4RL procedure, Fetch by GoFAR's.

use std::path::Path;
use std::time::Instant;

use ssd_env::{
    FetchCollectConfig, FetchPolicy, Maze2dCollectConfig, collect_fetch, collect_maze2d,
};

use super::{fetch_attributes, fetch_dataset, maze2d_attributes, maze2d_dataset};
use crate::error::TrainError;
use crate::progress::Progress;

/// Creates the folder `out` is to be written into.
fn create_parent(out: &Path) -> Result<(), TrainError> {
    match out.parent().filter(|d| !d.as_os_str().is_empty()) {
        Some(dir) => std::fs::create_dir_all(dir)
            .map_err(|source| TrainError::Io { path: dir.to_path_buf(), source }),
        None => Ok(()),
    }
}

/// Collects one Maze2D dataset by the D4RL procedure and writes it to `out` in D4RL's layout,
/// with a closing log line (`progress` counts samples).
pub fn generate_maze2d(
    config: &Maze2dCollectConfig,
    out: &Path,
    progress: &dyn Progress,
) -> Result<(), TrainError> {
    create_parent(out)?;
    progress.begin(&format!("{} samples", config.layout), config.n_samples as u64, 0);
    let start = Instant::now();
    let stream = collect_maze2d(config, 10_000, |n| progress.advance(n as u64, None));
    progress.end();
    let stream = stream?;
    let collected = start.elapsed().as_secs_f64();
    let goals = stream.timeouts.iter().filter(|&&d| d).count();
    let data = maze2d_dataset(stream);
    let write_start = Instant::now();
    data.write(out, &maze2d_attributes(config))?;
    tracing::info!(
        "wrote {} ({} samples, {} navigation goals, seed {}, noise {}): collected at {:.0} samples/s in \
         {:.1} s, written in {:.1} s",
        out.display(),
        config.n_samples,
        goals,
        config.seed,
        config.action_noise,
        config.n_samples as f64 / collected,
        collected,
        write_start.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Collects one Fetch dataset by GoFAR's procedure (random and scripted-expert episodes) and
/// writes it to `out` in GoFAR's layout, with a closing log line (`progress` counts episodes).
pub fn generate_fetch(
    config: &FetchCollectConfig,
    out: &Path,
    progress: &dyn Progress,
) -> Result<(), TrainError> {
    create_parent(out)?;
    progress.begin(&format!("{} episodes", config.task), config.n_episodes as u64, 0);
    let start = Instant::now();
    let done = std::sync::atomic::AtomicU64::new(0);
    let episodes = collect_fetch(config, |_| {
        let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        progress.advance(n, None);
    });
    progress.end();
    let episodes = episodes?;
    let collected = start.elapsed().as_secs_f64();
    let attributes = fetch_attributes(config, &episodes);
    let rate = |policy| episodes.success_rate(policy).map_or("-".into(), |r| format!("{r:.3}"));
    let (random, expert) = (rate(FetchPolicy::Random), rate(FetchPolicy::Expert));
    let data = fetch_dataset(episodes);
    let write_start = Instant::now();
    data.write(out, &attributes)?;
    tracing::info!(
        "wrote {} ({} episodes of {} observations, {} expert, seed {}; success: random {random}, \
         expert {expert}): collected at {:.0} episodes/s in {:.1} s on {} threads, written in {:.1} s",
        out.display(),
        config.n_episodes,
        config.obs_per_episode,
        config.n_expert(),
        config.seed,
        config.n_episodes as f64 / collected,
        collected,
        config.threads,
        write_start.elapsed().as_secs_f64()
    );
    Ok(())
}
