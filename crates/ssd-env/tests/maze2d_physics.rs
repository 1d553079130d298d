//! Maze2D physics and D4RL's controller on all three layouts: walls hold, and the controller
//! reaches every target from every free cell within the episode limit.

use rand::{RngExt, SeedableRng};
use ssd_env::maze2d::{CELL_JITTER, GOAL_RADIUS, PARTICLE_RADIUS, free_cells_i64, free_square};
use ssd_env::{ControllerConfig, GoalEnv, Maze2dEnv, MazeLayout, MazeTask, WaypointController};

/// How far MuJoCo's soft contacts may let the sphere (radius 0.1) sink into a wall. Pushed with
/// full force (gear 100 on 4.19 kg) or hitting a box edge at the velocity limit it sinks by up to
/// ~0.055 (measured with these tests, which print the maximum); crossing a wall would take its
/// centre through the whole 1.0-wide box.
const PENETRATION_TOL: f64 = 0.08;

/// Distance from `p` to the wall box of cell `(i, j)` in qpos coordinates (0 inside).
fn distance_to_wall(p: [f64; 2], cell: (usize, usize)) -> f64 {
    let (x, y) = free_square(cell);
    let dx = (x[0] - p[0]).max(p[0] - x[1]).max(0.0);
    let dy = (y[0] - p[1]).max(p[1] - y[1]).max(0.0);
    (dx * dx + dy * dy).sqrt()
}

/// Checks the particle against every wall; returns the deepest penetration.
fn assert_outside_walls(env: &Maze2dEnv, walls: &[(usize, usize)], context: &str) -> f64 {
    let p = env.xy();
    let mut deepest: f64 = 0.0;
    for &w in walls {
        let d = distance_to_wall(p, w);
        deepest = deepest.max(PARTICLE_RADIUS - d);
        assert!(
            d > PARTICLE_RADIUS - PENETRATION_TOL,
            "{}: particle at {p:?} is {d:.4} from wall {w:?} ({context})",
            env.layout()
        );
    }
    deepest
}

#[test]
fn pushing_into_every_wall_never_crosses_it() {
    for layout in MazeLayout::ALL {
        let mut env = Maze2dEnv::new(layout, MazeTask::SingleGoal).unwrap();
        let walls = layout.grid().wall_cells();
        let mut deepest: f64 = 0.0;
        for (i, j) in free_cells_i64(&layout.grid()) {
            for dir in [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [1.0, 1.0], [-1.0, 0.7]] {
                env.set_state(&[i as f64 - 0.2, j as f64 - 0.2], &[0.0, 0.0]).unwrap();
                for _ in 0..200 {
                    env.step(&dir).unwrap();
                    let context = format!("from cell ({i}, {j}) pushing {dir:?}");
                    deepest = deepest.max(assert_outside_walls(&env, &walls, &context));
                }
            }
        }
        eprintln!("{layout}: deepest penetration when pushing {deepest:.4}");
    }
}

#[test]
fn random_driving_stays_in_free_space() {
    for layout in MazeLayout::ALL {
        let mut env = Maze2dEnv::new(layout, MazeTask::SingleGoal).unwrap();
        let walls = layout.grid().wall_cells();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        env.reset(3);
        let mut action = [0.0, 0.0];
        let mut deepest: f64 = 0.0;
        for t in 0..60_000 {
            if t % 20 == 0 {
                action = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
            }
            env.step(&action).unwrap();
            deepest = deepest.max(assert_outside_walls(&env, &walls, &format!("random step {t}")));
            let p = env.xy();
            let cell = ssd_env::maze2d::gridify([p[0] + 0.2, p[1] + 0.2]);
            assert!(
                env.grid().is_free(cell.0, cell.1),
                "{layout}: inside wall cell {cell:?} at step {t}"
            );
        }
        eprintln!("{layout}: deepest penetration when driving at random {deepest:.4}");
    }
}

#[test]
fn controller_reaches_every_target_from_every_free_cell() {
    for layout in MazeLayout::ALL {
        let grid = layout.grid();
        let cells = free_cells_i64(&grid);
        let mut env = Maze2dEnv::new(layout, MazeTask::SingleGoal).unwrap();
        let mut rng = ssd_env::rng_for(5, 0);
        let mut longest = 0;
        for &start in &cells {
            for &target in &cells {
                let mut controller =
                    WaypointController::new(grid.clone(), ControllerConfig::default());
                env.set_state(&[start.0 as f64, start.1 as f64], &[0.0, 0.0]).unwrap();
                // A jittered target, as set_target() draws them.
                let jitter = [
                    rng.random_range(-CELL_JITTER..CELL_JITTER),
                    rng.random_range(-CELL_JITTER..CELL_JITTER),
                ];
                env.set_goal(&[target.0 as f64 + jitter[0], target.1 as f64 + jitter[1]]).unwrap();
                let limit = layout.max_episode_steps();
                let mut steps = 0;
                loop {
                    let (action, done) =
                        controller.action(env.xy(), env.velocity(), env.target(), &mut rng);
                    if done {
                        break;
                    }
                    env.step(&action).unwrap();
                    steps += 1;
                    assert!(
                        steps < limit,
                        "{layout}: {start:?} -> {target:?} not reached in {limit} steps"
                    );
                }
                assert!(
                    env.is_success(),
                    "{layout}: done but {:?} is not within {GOAL_RADIUS} of {:?}",
                    env.xy(),
                    env.target()
                );
                longest = longest.max(steps);
            }
        }
        eprintln!(
            "{layout}: all {} start/target pairs reached; longest {longest} steps",
            cells.len().pow(2)
        );
    }
}
