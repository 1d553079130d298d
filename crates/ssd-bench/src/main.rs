//! `ssd-bench`: the benchmarks of the SSD workspace, apart from the `ssd` program. Run them as
//! `cargo xtask bench` (which also installs the PyTorch reference); flags after `--` go here.
//!
//! Suites (`--suite`): `env` (Maze2D stepping and dataset generation beside the raw MuJoCo step
//! rate), `fetch` (each Fetch task), `model` (the diffusion model's train step and planning
//! latency per backend), `compare` (our networks against `benches/torch_ssd.py` in one run, each
//! case in a child process of this program), `memory` (whether long training grows memory), and
//! `all`. Results are JSON and Markdown under `--out` (default `results/bench/`).

use std::process::ExitCode;

use clap::Parser;

mod compare;
mod memory;
mod memory_mark;
mod model;
mod suites;

/// mimalloc with purging off, as in the `ssd` program, so that the timings here are its timings
/// (glibc's malloc unmaps large freed buffers, and every op then pays page faults again).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// `mi_option_purge_delay` of mimalloc 2's `mi_option_e` (not among the sys crate's constants).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Benchmarks of SSD in Rust: environment and dataset throughput beside raw MuJoCo, the networks
/// against the PyTorch reference, memory over long training.
#[derive(Debug, Parser)]
#[command(name = "ssd-bench", version, about, long_about = None)]
struct Cli {
    #[command(flatten)]
    args: suites::Args,
}

fn main() -> ExitCode {
    // SAFETY: sets a plain integer option of the allocator; valid at any time.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) };
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    match suites::run(cli.args) {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
