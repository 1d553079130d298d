//! Complete runs kept beside the tables, so that the grid resumes on a fresh clone.
//!
//! Run folders hold checkpoints (megabytes each) and live outside version control, so a new
//! checkout starts the grid from nothing. Collecting the tables therefore also keeps each
//! complete run's small files (its record, config, metrics and evaluations; no checkpoints)
//! under `<results>/runs/<experiment>/<name>/`, where they are committed with the tables. Before
//! a grid launches its pending runs, each run whose folder is absent is restored from its kept
//! copy, but only when that copy was trained with the config the grid would train now: a copy
//! made with another config (a profile changed since) is left where it is, named in a warning,
//! and the run is trained anew.

use std::path::{Path, PathBuf};

use ssd_train::config::ExperimentConfig;

use crate::error::{ReproduceError, io};
use crate::grid::{Grid, RunSpec};
use crate::task::{done_record, record_is_complete};

/// The kept copy's folder of `spec`'s run under the tables' folder `results`.
pub fn kept_dir(results: &Path, spec: &RunSpec) -> PathBuf {
    results.join("runs").join(&spec.experiment).join(&spec.name)
}

/// Copies each complete run of `runs` (its files, not its checkpoints) to its kept folder under
/// `results`; how many it kept. A run whose record the grid would remake is not complete, and
/// its earlier kept copy (if any) stays as it was. A run without a `config.toml` of its own (the baselines trained
/// in one go) is kept with the config the grid resolves for it.
pub fn keep(grid: &Grid, runs: &[RunSpec], results: &Path) -> Result<usize, ReproduceError> {
    let mut kept = 0;
    for spec in runs {
        if done_record(grid, spec)?.is_none() {
            continue;
        }
        let to = kept_dir(results, spec);
        copy_files(&spec.dir, &to)?;
        let config = to.join("config.toml");
        if !config.exists() {
            std::fs::write(&config, grid.config(spec)?.to_toml()).map_err(io(&config))?;
        }
        kept += 1;
    }
    Ok(kept)
}

/// Restores every run of `runs` whose folder does not exist from its kept copy under `results`,
/// where the copy is complete and was made with the config the grid resolves for the run now;
/// how many it restored.
pub fn restore(grid: &Grid, runs: &[RunSpec], results: &Path) -> Result<usize, ReproduceError> {
    let mut restored = 0;
    for spec in runs {
        let from = kept_dir(results, spec);
        if spec.dir.exists() || !from.join("reproduce.json").exists() {
            continue;
        }
        let kept = RunSpec { dir: from.clone(), ..spec.clone() };
        let Some(record) = kept.record()? else { continue };
        if !record_is_complete(grid, spec, &record)? || !same_config(grid, spec, &from)? {
            tracing::warn!(
                "{}: kept with another config than the grid's now (or before its one-plan \
                 evaluation); {} is trained anew and replaces it once complete",
                from.display(),
                spec.dir.display()
            );
            continue;
        }
        copy_files(&from, &spec.dir)?;
        tracing::info!("{}: restored from {}", spec.dir.display(), from.display());
        restored += 1;
    }
    Ok(restored)
}

/// Whether the kept copy in `dir` was made with the config the grid resolves for `spec` now.
fn same_config(grid: &Grid, spec: &RunSpec, dir: &Path) -> Result<bool, ReproduceError> {
    let path = dir.join("config.toml");
    let Ok(text) = std::fs::read_to_string(&path) else { return Ok(false) };
    let now = grid.config(spec)?.to_toml();
    Ok(ExperimentConfig::parse(&text, &path).is_ok_and(|kept| kept.to_toml() == now))
}

/// Copies the regular files of `from` and of `from/eval` into `to` (created), leaving
/// checkpoints and the writer's lock behind.
fn copy_files(from: &Path, to: &Path) -> Result<(), ReproduceError> {
    for sub in ["", "eval"] {
        let (src, dst) = (from.join(sub), to.join(sub));
        let Ok(entries) = std::fs::read_dir(&src) else { continue };
        std::fs::create_dir_all(&dst).map_err(io(&dst))?;
        for entry in entries {
            let entry = entry.map_err(io(&src))?;
            let name = entry.file_name();
            if name == "writer.lock" || !entry.file_type().map_err(io(&src))?.is_file() {
                continue;
            }
            let target = dst.join(&name);
            std::fs::copy(entry.path(), &target).map_err(io(&target))?;
        }
    }
    Ok(())
}
