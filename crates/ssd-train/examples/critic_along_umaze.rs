//! Diagnostic: does a run's critic rank moves toward the U-maze goal above moves away from it?
//!
//! For points every 0.5 along the corridor from the G goal (1, 1) round the U to the dead end
//! (3, 1), it takes up to 200 dataset states within 0.15 of the point that move along the
//! corridor (speed > 0.5) toward the goal, and up to 200 that move away, and prints the mean
//! `min(Q1, Q2)(s, a, g = G)` of each group with the dataset's actions, beside `gamma^(d / 0.03)`
//! (the data moves about 0.03 per step). A critic that can steer plans has `toward > away`
//! everywhere.
//!
//! ```text
//! cargo run --release -p ssd-train --example critic_along_umaze -- runs/maze2d-umaze/default
//! ```

use ssd_critic::Critic;
use ssd_model::TrajectoryShape;
use ssd_train::config::ExperimentConfig;
use ssd_train::run::{RunDir, load_checkpoint};

/// The corridor from the goal: segments `(from, to, direction toward the goal)`.
const CORRIDOR: [([f64; 2], [f64; 2], [f64; 2]); 3] = [
    ([1.0, 1.0], [1.0, 3.0], [0.0, -1.0]),
    ([1.0, 3.0], [3.0, 3.0], [-1.0, 0.0]),
    ([3.0, 3.0], [3.0, 1.0], [0.0, 1.0]),
];
const GOAL: [f32; 2] = [1.0, 1.0];
const PER_GROUP: usize = 200;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let run = std::env::args().nth(1).ok_or("usage: critic_along_umaze RUN_DIR")?;
    let dir = RunDir::create(&run)?;
    let config = ExperimentConfig::load(dir.config_path())?;
    let checkpoint = dir.latest_checkpoint()?.ok_or("the run has no checkpoint")?;
    let device = ssd_model::BackendKind::Flex.device()?;
    let shape =
        TrajectoryShape { horizon: config.sampler.horizon, obs_dim: 4, action_dim: 2, goal_dim: 2 };
    let ssd = load_checkpoint(&checkpoint, &config, shape, &device)?;
    let data = ssd_data::D4rlDataset::read(&config.dataset.path)?;
    let obs = data.observations.as_slice().ok_or("observations are not contiguous")?;
    let act = data.actions.as_slice().ok_or("actions are not contiguous")?;

    println!("{}", checkpoint.display());
    println!("path length  Q toward  Q away  gamma^(d/0.03)");
    for (segment, (from, to, toward)) in CORRIDOR.iter().enumerate() {
        for k in 0..4 {
            let t = k as f64 / 4.0;
            let point = [from[0] + t * (to[0] - from[0]), from[1] + t * (to[1] - from[1])];
            let d = 2.0 * (segment as f64 + t);
            let (q_toward, q_away) = group_values(&ssd.critic, obs, act, point, *toward)?;
            let reference = config.critic.gamma.powf(d / 0.03);
            println!("{d:11.1}  {q_toward:8.3}  {q_away:6.3}  {reference:14.3}");
        }
    }
    Ok(())
}

/// Mean values of the dataset states near `point` moving along `toward` and against it.
fn group_values(
    critic: &Critic,
    obs: &[f32],
    act: &[f32],
    point: [f64; 2],
    toward: [f64; 2],
) -> Result<(f32, f32), Box<dyn std::error::Error>> {
    let mut groups = [(Vec::new(), Vec::new()), (Vec::new(), Vec::new())];
    for (o, a) in obs.chunks_exact(4).zip(act.chunks_exact(2)) {
        let (dx, dy) = (o[0] as f64 - point[0], o[1] as f64 - point[1]);
        let speed = (o[2] as f64).hypot(o[3] as f64);
        if dx.hypot(dy) > 0.15 || speed < 0.5 {
            continue;
        }
        let along = (o[2] as f64 * toward[0] + o[3] as f64 * toward[1]) / speed;
        let group = match along {
            c if c > 0.7 => &mut groups[0],
            c if c < -0.7 => &mut groups[1],
            _ => continue,
        };
        if group.0.len() < 4 * PER_GROUP {
            group.0.extend_from_slice(o);
            group.1.extend_from_slice(a);
        }
    }
    let mut means = [f32::NAN; 2];
    for (mean, (s, a)) in means.iter_mut().zip(&groups) {
        let n = s.len() / 4;
        if n > 0 {
            let g: Vec<f32> = GOAL.iter().copied().cycle().take(2 * n).collect();
            *mean = critic.value(s, a, &g)?.iter().sum::<f32>() / n as f32;
        }
    }
    Ok((means[0], means[1]))
}
