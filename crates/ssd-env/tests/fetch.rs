//! The Fetch tasks against gymnasium-robotics 1.4.2: the set-up's reference values, a trajectory
//! computed by the Python package, the reset and goal distributions, determinism, and scripted
//! pushes and grasps that show the objects can be moved.

use rand::RngExt;
use ssd_env::fetch::{DISTANCE_THRESHOLD, MIN_OBJECT_DISTANCE};
use ssd_env::{EnvError, FetchEnv, FetchTask, GoalEnv, rng_for};

fn env(task: FetchTask) -> FetchEnv {
    FetchEnv::new(task).expect("the Fetch models are installed (cargo xtask setup)")
}

fn assert_close(found: &[f64], expected: &[f64], tol: f64, what: &str) {
    assert_eq!(found.len(), expected.len(), "{what}: length");
    for (k, (f, e)) in found.iter().zip(expected).enumerate() {
        assert!(
            (f - e).abs() <= tol,
            "{what}[{k}]: found {f}, expected {e} (tol {tol})\n{found:?}"
        );
    }
}

/// `initial_gripper_xpos` and `height_offset` after set-up, as gymnasium-robotics 1.4.2 computes
/// them on MuJoCo 3.17.0 (shared/reference/fetch.md).
#[test]
fn setup_matches_the_reference_values() {
    let cases: [(FetchTask, [f64; 3], Option<f64>); 4] = [
        (FetchTask::Reach, [1.341813, 0.749101, 0.534722], None),
        (FetchTask::Push, [1.362850, 0.749100, 0.416013], Some(0.4248922)),
        (FetchTask::Slide, [1.013003, 0.749154, 0.415503], Some(0.4199994)),
        // PickAndPlace starts as Push; its object rests at the same height.
        (FetchTask::PickAndPlace, [1.341913, 0.749101, 0.534722], Some(0.4248922)),
    ];
    for (task, gripper, height) in cases {
        let env = env(task);
        assert_close(&env.initial_gripper_xpos(), &gripper, 1e-5, task.name());
        match (env.height_offset(), height) {
            (Some(found), Some(expected)) => {
                assert!((found - expected).abs() < 1e-6, "{task}: height_offset {found}");
            }
            (None, None) => {}
            (found, expected) => panic!("{task}: height_offset {found:?}, expected {expected:?}"),
        }
    }
}

/// Ten steps from the set-up state, with the object 0.11 beside the gripper (along y), as the
/// Python package computes them: `env.reset()`, then `mj_resetData`, the saved time, qpos (object
/// xy replaced) and qvel, `mj_forward`, and `env.step(a)` for the actions below (the first one is
/// clipped). The block and the puck are pushed 16 and 21 cm. Our port matched these to ~1e-17
/// (only the order of the Jacobian sums differs); 1e-9 leaves room for other BLAS orders.
#[test]
fn steps_match_gymnasium_robotics() {
    const ACTIONS: [[f64; 4]; 3] =
        [[0.1, 1.5, -0.1, 1.0], [-0.2, 0.8, 0.0, -0.5], [0.3, 0.6, -0.3, -2.0]];
    let expected: [(FetchTask, &[f64]); 4] = [
        (
            FetchTask::Reach,
            &[
                1.3638875451718668,
                1.0182286160967282,
                0.4908611223916093,
                0.0,
                0.0,
                0.0015743306865765958,
                0.02439815551467294,
                -0.0018380436073160606,
                0.00044221764052803004,
                0.00020034059105938752,
            ],
        ),
        (
            FetchTask::Push,
            &[
                1.3717226347849982,
                0.9831231300488067,
                0.41958816478755967,
                1.3503924972232346,
                1.021741281320366,
                0.4249667734052138,
                -0.021330137561763607,
                0.03861815127155921,
                0.005378608617654157,
                0.0,
                0.0,
                -0.005153934068662983,
                -0.0028886304675332258,
                0.120118857277018,
                -0.0046210722121601076,
                0.004373169378311611,
                0.001474288992621702,
                -0.04975019103703379,
                0.016061581546353836,
                0.1929591264850028,
                0.0017702832553887782,
                0.023232072867070543,
                -0.0007784936964389923,
                0.0003133751255472993,
                0.00805072268700535,
            ],
        ),
        (
            FetchTask::Slide,
            &[
                1.0216357844463853,
                0.9828223038262367,
                0.4195949363652603,
                1.0117927663822024,
                1.0687573855024006,
                0.42004610780603757,
                -0.009843018064182862,
                0.08593508167616393,
                0.000451171440777276,
                0.0,
                0.0,
                -0.0009451450784956914,
                0.00040315963569273743,
                -0.014070700567044675,
                -0.0021972226072735665,
                0.004787617689095865,
                -0.0013131204076856306,
                0.016169638091871944,
                -0.006237821066400123,
                -0.0014960064996325437,
                0.001887629754967044,
                0.021693813165604283,
                0.0005424497927238443,
                0.00023967651439853578,
                0.008860327685135833,
            ],
        ),
        (
            FetchTask::PickAndPlace,
            &[
                1.3634882145256528,
                1.0115690789425598,
                0.49189751700120843,
                1.3419132215026315,
                0.8591010112784144,
                0.4248922445815865,
                -0.02157499302302135,
                -0.15246806766414533,
                -0.06700527241962195,
                0.04349637826844431,
                0.0435556760286358,
                -2.6255384758010304e-14,
                -1.4605642250048603e-13,
                8.228695619724839e-15,
                -0.0014089429172692573,
                -0.02408487950617282,
                0.001620414113561362,
                -8.941017042150477e-14,
                -4.971969594364453e-13,
                1.6456559211370387e-16,
                0.0014089429172751888,
                0.024084879506171754,
                -0.0016204141130062438,
                0.048518858527625906,
                0.04856091847338971,
            ],
        ),
    ];
    for (task, expected) in expected {
        let mut env = env(task);
        let mut qpos = env.initial_qpos().to_vec();
        if task.has_object() {
            // object0:joint is the last joint: qpos[nq - 7..] = [x, y, z, quaternion].
            let adr = env.spec().nq - 7;
            let base = env.initial_gripper_xpos();
            qpos[adr] = base[0];
            qpos[adr + 1] = base[1] + 0.11;
        }
        let qvel = env.initial_qvel().to_vec();
        env.set_state(&qpos, &qvel).unwrap();
        let mut obs = Vec::new();
        for t in 0..10 {
            obs = env.step(&ACTIONS[t % 3]).unwrap().observation;
        }
        assert_close(&obs, expected, 1e-9, task.name());
    }
}

#[test]
fn observations_goals_and_objects_follow_the_documented_ranges() {
    for task in FetchTask::ALL {
        let mut env = env(task);
        let spec = env.spec().clone();
        assert_eq!(spec.name, task.name());
        assert_eq!(spec.obs_dim, if task == FetchTask::Reach { 10 } else { 25 });
        assert_eq!((spec.action_dim, spec.goal_dim, spec.max_episode_steps), (4, 3, 50));
        let base = env.initial_gripper_xpos();
        // object0:joint is the last joint: its z is qpos[nq - 5].
        let initial_object_z = env.initial_qpos()[spec.nq - 5];
        let (obj_range, target_range) = (task.obj_range(), task.target_range());
        let offset = task.target_offset();
        let mut in_air = 0;
        let resets = 200;
        for seed in 0..resets {
            let obs = env.reset(seed);
            assert_eq!(obs.len(), spec.obs_dim);
            assert_eq!(obs, env.observation());
            let goal = env.goal();
            assert_eq!(goal.len(), 3);
            for k in 0..3 {
                let centre = base[k] + offset[k];
                if k < 2 || !task.has_object() {
                    assert!(
                        (goal[k] - centre).abs() <= target_range,
                        "{task} seed {seed}: {goal:?}"
                    );
                }
            }
            assert_eq!(&obs[..3], &env.gripper_pos());
            match env.object_pos() {
                None => assert_eq!(env.achieved_goal(), obs[..3].to_vec()),
                Some(object) => {
                    assert_eq!(env.achieved_goal(), object.to_vec());
                    assert_eq!(&obs[3..6], &object);
                    for k in 0..3 {
                        assert_eq!(obs[6 + k], object[k] - obs[k]);
                    }
                    let (dx, dy) = (object[0] - base[0], object[1] - base[1]);
                    assert!(dx.abs() <= obj_range && dy.abs() <= obj_range, "{task}: {object:?}");
                    assert!((dx * dx + dy * dy).sqrt() >= MIN_OBJECT_DISTANCE);
                    // The object keeps its settled height and orientation: only xy are placed.
                    assert_eq!(qpos_z(&env), initial_object_z);
                    let height = env.height_offset().unwrap();
                    if task.target_in_the_air() {
                        assert!(goal[2] >= height && goal[2] < height + 0.45, "{goal:?}");
                        if goal[2] > height {
                            in_air += 1;
                        }
                    } else {
                        assert_eq!(goal[2], height);
                    }
                }
            }
        }
        if task == FetchTask::PickAndPlace {
            // Half the targets are in the air (binomial(200, 1/2): 70..130 is beyond 4 sigma).
            assert!((70..=130).contains(&in_air), "{in_air} of {resets} targets in the air");
        }
    }
}

/// The object's z in qpos (object0:joint is the last joint).
fn qpos_z(env: &FetchEnv) -> f64 {
    let q = env.qpos();
    q[q.len() - 5]
}

fn random_actions(seed: u64, n: usize) -> Vec<[f64; 4]> {
    let mut rng = rng_for(seed, 99);
    (0..n).map(|_| [(); 4].map(|_| rng.random_range(-1.0..1.0))).collect()
}

#[test]
fn same_seed_and_actions_give_the_same_episode_bit_for_bit() {
    for task in [FetchTask::Push, FetchTask::PickAndPlace] {
        let (mut a, mut b) = (env(task), env(task));
        let actions = random_actions(7, 50);
        assert_eq!(a.reset(11), b.reset(11));
        assert_eq!(a.goal(), b.goal());
        let start = (a.qpos(), a.qvel(), a.observation());
        let mut first = Vec::new();
        for action in &actions {
            let (ta, tb) = (a.step(action).unwrap(), b.step(action).unwrap());
            assert_eq!(ta, tb, "{task}");
            assert_eq!((a.qpos(), a.qvel()), (b.qpos(), b.qvel()));
            first.push(ta);
        }
        // Resetting again with the same seed, or restoring the state recorded after the reset,
        // replays the episode exactly.
        a.reset(11);
        b.set_state(&start.0, &start.1).unwrap();
        assert_eq!(b.observation(), start.2);
        for (action, expected) in actions.iter().zip(&first) {
            assert_eq!(&a.step(action).unwrap(), expected);
            assert_eq!(b.step(action).unwrap().observation, expected.observation);
        }
        // Another seed gives another episode.
        a.reset(12);
        assert_ne!(a.goal(), b.goal());
    }
}

/// One step of a proportional controller that moves the grip site towards `target`.
fn towards(env: &mut FetchEnv, target: [f64; 3], gripper: f64) {
    let g = env.gripper_pos();
    let mut action = [0.0, 0.0, 0.0, gripper];
    for k in 0..3 {
        action[k] = ((target[k] - g[k]) * 10.0).clamp(-1.0, 1.0);
    }
    env.step(&action).unwrap();
}

#[test]
fn a_scripted_push_moves_the_block() {
    let mut env = env(FetchTask::Push);
    env.reset(1);
    let start = env.object_pos().unwrap();
    let g = env.gripper_pos();
    // Push away from the gripper: come down behind the block, then drive through it.
    let (dx, dy) = (start[0] - g[0], start[1] - g[1]);
    let norm = (dx * dx + dy * dy).sqrt();
    let dir = [dx / norm, dy / norm];
    let behind = [start[0] - 0.08 * dir[0], start[1] - 0.08 * dir[1], start[2]];
    for _ in 0..10 {
        towards(&mut env, [behind[0], behind[1], start[2] + 0.06], 0.0);
    }
    for _ in 0..8 {
        towards(&mut env, behind, 0.0);
    }
    let through = [start[0] + 0.04 * dir[0], start[1] + 0.04 * dir[1], start[2]];
    for _ in 0..15 {
        towards(&mut env, through, 0.0);
    }
    let end = env.object_pos().unwrap();
    let moved = ((end[0] - start[0]).powi(2) + (end[1] - start[1]).powi(2)).sqrt();
    assert!(moved > 0.05, "the block moved {moved} m: {start:?} -> {end:?}");
    assert!((end[2] - start[2]).abs() < 0.01, "the block stays on the table: {end:?}");
}

#[test]
fn a_scripted_grasp_lifts_the_block() {
    let mut env = env(FetchTask::PickAndPlace);
    env.reset(2);
    let start = env.object_pos().unwrap();
    let above = [start[0], start[1], start[2] + 0.1];
    let at = [start[0], start[1], start[2] - 0.005];
    for _ in 0..15 {
        towards(&mut env, above, 1.0); // open
    }
    let fingers = env.finger_qpos();
    assert!(fingers[0] > 0.03 && fingers[1] > 0.03, "fingers open: {fingers:?}");
    for _ in 0..10 {
        towards(&mut env, at, 1.0);
    }
    for _ in 0..5 {
        towards(&mut env, at, -1.0); // close
    }
    for _ in 0..15 {
        towards(&mut env, [start[0], start[1], start[2] + 0.15], -1.0);
    }
    let end = env.object_pos().unwrap();
    let lifted = end[2] - env.height_offset().unwrap();
    assert!(lifted > 0.05, "the block rose {lifted} m: {start:?} -> {end:?}");
    assert_eq!(env.achieved_goal(), end.to_vec());
    // The goal-relative reward and success follow the achieved goal.
    env.set_goal(&end).unwrap();
    assert!(env.is_success());
    let goal = [end[0], end[1], end[2] + 2.0 * DISTANCE_THRESHOLD];
    env.set_goal(&goal).unwrap();
    assert!(!env.is_success());
}

#[test]
fn blocked_grippers_keep_the_fingers_closed() {
    for task in [FetchTask::Reach, FetchTask::Push, FetchTask::Slide] {
        let mut env = env(task);
        env.reset(3);
        let gripper_state = if task.has_object() { 9..11 } else { 3..5 };
        for (t, mut action) in random_actions(4, 30).into_iter().enumerate() {
            action[3] = if t % 2 == 0 { 1.0 } else { -1.0 };
            let step = env.step(&action).unwrap();
            assert_eq!(env.finger_qpos(), [0.0, 0.0], "{task} step {t}");
            assert_eq!(&step.observation[gripper_state.clone()], &[0.0, 0.0]);
            let expected = if env.is_success() { 0.0 } else { -1.0 };
            assert_eq!((step.reward, step.success), (expected, env.is_success()));
        }
    }
}

#[test]
fn bad_inputs_are_errors() {
    let mut env = env(FetchTask::Reach);
    env.reset(0);
    assert!(matches!(env.step(&[0.0; 3]), Err(EnvError::Shape { .. })));
    assert!(matches!(env.step(&[0.0, f64::NAN, 0.0, 0.0]), Err(EnvError::NonFinite { .. })));
    assert!(matches!(env.set_goal(&[0.0; 2]), Err(EnvError::Shape { .. })));
    let nq = env.spec().nq;
    assert!(matches!(env.set_state(&vec![0.0; nq + 1], &env.qvel()), Err(EnvError::Shape { .. })));
}

/// Collectors run one environment per thread.
#[test]
fn environments_can_move_to_other_threads() {
    fn is_send<T: Send>() {}
    is_send::<FetchEnv>();
}
