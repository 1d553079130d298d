//! The memory suite of `ssd-bench`: whether long training grows memory. One tiny training run
//! (the umaze config's smoke profile: the tiny network, 5 diffusion steps, batch 8), with its
//! metrics lines and checkpoints, in this process; the peak resident memory (`VmHWM`) after a
//! short stretch and at the end, and their ratio (the bar: within 10%).

use std::path::Path;

use anyhow::Context;
use serde::Serialize;

use crate::memory_mark::rss;

/// The peaks of one run.
#[derive(Debug, Serialize)]
pub struct MemoryRow {
    /// Iterations of the short stretch and of the whole run.
    pub steps: (usize, usize),
    /// Peak resident memory after the short stretch and at the end (MiB).
    pub peak_mb: (f64, f64),
    /// End over short.
    pub ratio: f64,
}

/// Trains `steps.1` tiny iterations on a 20,000-step umaze stream, checkpointing every tenth,
/// and reads the peak after `steps.0` and at the end; writes `memory.{json,md}` under `out`.
pub fn run(steps: (usize, usize), command: String, out: &Path) -> anyhow::Result<String> {
    let (mut config, _, prepared) = crate::model::bench_ssd(
        Some("smoke"),
        20_000,
        (1, ssd_model::BackendKind::Flex, crate::model::Kernels::default()),
    )?;
    config.train.steps = steps.1;
    config.train.log_every = (steps.0 / 10).max(1);
    config.train.checkpoint_every = (steps.1 / 10).max(1);
    config.eval.every = 0;
    let dir = tempfile_dir()?;
    let run = ssd_train::run::RunDir::create(dir.join("run"))?;
    let mut short = None;
    ssd_train::trainer::train(&config, &prepared, &run, false, |m| {
        if m.step == steps.0 {
            short = rss::peak_kb();
        }
        std::ops::ControlFlow::Continue(())
    })?;
    let end = rss::peak_kb();
    std::fs::remove_dir_all(&dir).ok();
    let (Some(short), Some(end)) = (short, end) else {
        anyhow::bail!("this system does not report VmHWM in /proc/self/status");
    };
    let peak_mb = (short as f64 / 1024.0, end as f64 / 1024.0);
    let row = MemoryRow { steps, peak_mb, ratio: peak_mb.1 / peak_mb.0 };
    let md = format!(
        "# Memory over a long run\n\n`{command}`\n\n| iterations | peak RSS (MiB) |\n|---:|---:|\n\
         | {} | {:.1} |\n| {} | {:.1} |\n\nEnd over {}: {:.3} (bar: at most 1.10, {}).\n",
        steps.0,
        peak_mb.0,
        steps.1,
        peak_mb.1,
        steps.0,
        row.ratio,
        if row.ratio <= 1.10 { "met" } else { "NOT met" }
    );
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let json = serde_json::json!({ "what": "peak RSS of a tiny training run", "command": command, "memory": row });
    std::fs::write(out.join("memory.json"), serde_json::to_string_pretty(&json)?)?;
    std::fs::write(out.join("memory.md"), &md)?;
    Ok(md)
}

/// A fresh folder for the run under the system's temporary folder.
fn tempfile_dir() -> anyhow::Result<std::path::PathBuf> {
    let dir = std::env::temp_dir().join(format!("ssd-bench-memory-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}
