//! IQL on a synthetic Maze2D-shaped dataset: every episode a straight run in one of the four
//! axis directions at rest (no velocity to read the direction from), its action that direction.
//! With hindsight goals ahead of the particle, the
//! policy must learn to head for the goal; with D4RL's task instead, for the task's target
//! whatever goal it is given.

use std::path::Path;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ssd_baselines::iql::{IqlConfig, IqlGoals, train_iql};
use ssd_data::{EpisodeStore, GoalMap};

fn straight_runs() -> EpisodeStore {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (episodes, steps) = (200, 20);
    let (mut obs, mut act, mut ranges) = (Vec::new(), Vec::new(), Vec::new());
    for e in 0..episodes {
        let d = [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]][e % 4];
        let start: [f32; 2] = [rng.random_range(0.0..5.0), rng.random_range(0.0..5.0)];
        for t in 0..steps {
            let x = [start[0] + 0.1 * t as f32 * d[0], start[1] + 0.1 * t as f32 * d[1]];
            obs.extend([x[0], x[1], 0.0, 0.0]);
            act.extend(d);
        }
        ranges.push(e * steps..(e + 1) * steps);
    }
    EpisodeStore::new(4, 2, obs, act, ranges, GoalMap::maze2d(), Path::new("straight")).unwrap()
}

#[test]
fn iql_heads_for_the_goal() {
    let store = straight_runs();
    let config = IqlConfig {
        updates: 3000,
        batch_size: 64,
        hidden: vec![64, 64],
        ..IqlConfig::for_profile("quick")
    };
    let device = ssd_model::BackendKind::Flex.device().unwrap();
    let mut losses = Vec::new();
    let policy = train_iql(&store, &config, &device, |_, l| losses.push(l)).unwrap();
    assert_eq!(losses.len(), 3000);
    let from = [2.5, 2.5, 0.0, 0.0];
    for (goal, axis, sign) in [([3.5, 2.5], 0, 1.0), ([1.5, 2.5], 0, -1.0), ([2.5, 3.5], 1, 1.0)] {
        let a = policy.act(&from, &goal);
        assert!(
            sign * a[axis] > 0.3 && sign * a[axis] > 2.0 * a[1 - axis].abs(),
            "toward {goal:?}: action {a:?}"
        );
    }
    let bad = IqlConfig { expectile: 1.5, ..config };
    assert!(
        train_iql(&store, &bad, &device, |_, _| {}).unwrap_err().to_string().contains("expectile")
    );
}

#[test]
fn iql_on_the_task_heads_for_its_target_whatever_the_goal() {
    let store = straight_runs();
    let device = ssd_model::BackendKind::Flex.device().unwrap();
    let from = [3.0, 2.5, 0.0, 0.0];
    // The task's target one unit right of `from`, then one unit left: the action turns with it.
    for (target, sign) in [([4.0, 2.5], 1.0), ([2.0, 2.5], -1.0)] {
        let config = IqlConfig {
            updates: 3000,
            batch_size: 64,
            hidden: vec![64, 64],
            goals: IqlGoals::Task { goal: target.to_vec() },
            ..IqlConfig::for_profile("quick")
        };
        let policy = train_iql(&store, &config, &device, |_, _| {}).unwrap();
        let a = policy.act(&from, &target);
        assert!(sign * a[0] > 0.15 && sign * a[0] > 2.0 * a[1].abs(), "toward {target:?}: {a:?}");
        for goal in [[1.0, 2.5], [3.0, 0.5]] {
            assert_eq!(policy.act(&from, &goal), a, "the goal {goal:?} is not seen");
        }
    }
    let bad =
        IqlConfig { goals: IqlGoals::Task { goal: vec![4.0] }, ..IqlConfig::for_profile("quick") };
    let err = train_iql(&store, &bad, &device, |_, _| {}).unwrap_err().to_string();
    assert!(err.contains("task's goal"), "{err}");
}
