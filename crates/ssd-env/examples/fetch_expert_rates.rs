//! Measures the success rates of the scripted Fetch experts and of the uniform random policy, as
//! quoted in the README and in `tests/fetch_experts.rs`, and the collection speed.
//!
//! ```text
//! cargo run --release -p ssd-env --example fetch_expert_rates -- [EPISODES] [THREADS]
//! ```
//!
//! Each task: `EPISODES` (default 1000) expert episodes and as many random ones, of 49 actions
//! (GoFAR's episodes), from master seed 1000.

use std::time::Instant;

use ssd_env::{FetchCollectConfig, FetchPolicy, FetchTask, collect_fetch};

fn main() -> Result<(), ssd_env::EnvError> {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().map_or(1000, |s| s.parse().expect("EPISODES is a number"));
    let threads: usize = args.next().map_or(1, |s| s.parse().expect("THREADS is a number"));
    println!("task                  policy  episodes  success  ms/episode ({threads} threads)");
    for task in FetchTask::ALL {
        for (policy, fraction) in [(FetchPolicy::Expert, 1.0), (FetchPolicy::Random, 0.0)] {
            let config = FetchCollectConfig {
                n_episodes: n,
                seed: 1000,
                expert_fraction: fraction,
                threads,
                ..FetchCollectConfig::gofar(task)
            };
            let start = Instant::now();
            let episodes = collect_fetch(&config, |_| {})?;
            let ms = 1000.0 * start.elapsed().as_secs_f64() / n as f64;
            let rate = episodes.success_rate(policy).unwrap_or(0.0);
            println!("{:<21} {:<7} {n:>8} {rate:>8.3} {ms:>11.1}", task.name(), policy.name());
        }
    }
    Ok(())
}
