//! The planner's followers track real trajectories: given a dataset window as the "plan", the
//! authors' PD law and the paper's inverse dynamics model keep the particle close to it. (So when
//! evaluation scores are low, the plans are to blame, not the follower.)

use ssd_data::{D4rlDataset, EpisodeStore, Normalizer, NormalizerKind, Segmentation};
use ssd_env::{GoalEnv, Maze2dCollectConfig, Maze2dEnv, MazeLayout, MazeTask, collect_maze2d};
use ssd_plan::{InverseDynamics, InverseDynamicsConfig, waypoint_action};

fn dataset(seed: u64) -> D4rlDataset {
    let config = Maze2dCollectConfig {
        n_samples: 20_000,
        seed,
        ..Maze2dCollectConfig::d4rl(MazeLayout::Umaze)
    };
    let stream = collect_maze2d(&config, usize::MAX, |_| {}).unwrap();
    ssd_train::datasets::maze2d_dataset(stream)
}

/// Follows 32 dataset states from each of 20 windows' starts with `act(xy, vel, waypoint)`;
/// returns the mean and worst distance to the last waypoint and the mean distance travelled.
fn track(
    data: &D4rlDataset,
    mut act: impl FnMut([f64; 2], [f64; 2], [f64; 4]) -> [f64; 2],
) -> (f64, f64, f64) {
    let qpos = &data.infos["qpos"];
    let qvel = &data.infos["qvel"];
    let mut env = Maze2dEnv::new(MazeLayout::Umaze, MazeTask::SingleGoal).unwrap();
    env.reset(0);
    let follow = 32;
    let (mut errors, mut travelled) = (Vec::new(), Vec::new());
    for start in (0..19_000).step_by(997) {
        let state = |t: usize| {
            [qpos[[t, 0]] as f64, qpos[[t, 1]] as f64, qvel[[t, 0]] as f64, qvel[[t, 1]] as f64]
        };
        let s0 = state(start);
        env.set_state_xy([s0[0], s0[1]], [s0[2], s0[3]]);
        for k in 1..=follow {
            let wp = state(start + k);
            let (xy, vel) = (env.xy(), env.velocity());
            env.step(&act(xy, vel, wp)).unwrap();
        }
        let end = state(start + follow);
        let xy = env.xy();
        errors.push(((xy[0] - end[0]).powi(2) + (xy[1] - end[1]).powi(2)).sqrt());
        travelled.push(((end[0] - s0[0]).powi(2) + (end[1] - s0[1]).powi(2)).sqrt());
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let worst = errors.iter().copied().fold(0.0, f64::max);
    eprintln!(
        "after {follow} waypoints: error {:.3} (max {worst:.3}) over paths of {:.3}",
        mean(&errors),
        mean(&travelled)
    );
    (mean(&errors), worst, mean(&travelled))
}

#[test]
fn the_waypoint_follower_tracks_dataset_trajectories() {
    let (error, worst, travelled) = track(&dataset(0), waypoint_action);
    // Measured: error 0.101 (max 0.192) over paths of 0.906 on average. A follower that lagged
    // (a wrong sign, a missing velocity term) ends far from the plan's last waypoint.
    assert!(error < 0.2 && worst < 0.4, "mean {error} worst {worst}");
    assert!(travelled > 0.5, "the windows must move for the check to mean anything");
}

#[test]
fn the_inverse_dynamics_follower_tracks_dataset_trajectories() {
    // F is fitted on one dataset and tracks the windows of another (another generator seed).
    let train = dataset(1);
    let segmentation = Segmentation::Timeouts { max_len: None };
    let store = EpisodeStore::from_d4rl(
        train,
        &segmentation,
        ssd_data::StaleObservations::Repair,
        "memory".as_ref(),
    )
    .unwrap();
    let obs = Normalizer::fit(NormalizerKind::MinMax, store.observations(), store.obs_dim());
    let config = InverseDynamicsConfig { steps: 1500, ..Default::default() };
    let device = ssd_model::BackendKind::Flex.device().unwrap();
    let f = InverseDynamics::fit(&store, &obs, &config, 0, &device).unwrap();
    eprintln!("inverse dynamics: last batch MSE {:.4}", f.final_loss);
    let (error, worst, travelled) = track(&dataset(0), |xy, vel, wp| {
        let s = [xy[0], xy[1], vel[0], vel[1]].map(|x| x as f32);
        let a = f.actions(&s, &wp.map(|x| x as f32));
        [a[0] as f64, a[1] as f64]
    });
    // Measured: error 0.003 (max 0.004) over the same paths of 0.906, against 0.101 for the PD
    // law. An F that ignored its target state would drift off the window.
    assert!(error < 0.05 && worst < 0.1, "mean {error} worst {worst}");
    assert!(travelled > 0.5);
}
