//! The planner and its evaluations as a library: seeded evaluations repeat exactly, settings
//! that cannot work are errors before any episode runs.

use ssd_data::{Normalizer, Normalizers};
use ssd_env::{FetchTask, MazeLayout, MazeTask};
use ssd_model::{
    BackendKind, ConditionPromptedUnet, Diffusion, DiffusionConfig, TrajectoryShape, UnetPreset,
};
use ssd_plan::{
    EvalConfig, FetchEvalConfig, Follower, PlanError, Planner, evaluate_fetch, evaluate_maze2d,
};

fn boxes(obs: usize, act: usize, goal: usize) -> Normalizers {
    let b = |lo: f32, hi: f32, d: usize| Normalizer::MinMax { min: vec![lo; d], max: vec![hi; d] };
    Normalizers { obs: b(-1.0, 4.0, obs), act: b(-1.0, 1.0, act), goal: b(-1.0, 4.0, goal) }
}

fn network(shape: TrajectoryShape) -> (ConditionPromptedUnet, Diffusion) {
    let device = BackendKind::Flex.device().unwrap();
    let model = UnetPreset::Tiny.config().init(&shape, &device).unwrap();
    let config = DiffusionConfig { n_timesteps: 3, ..DiffusionConfig::default() };
    (model, Diffusion::new(config, shape).unwrap())
}

#[test]
fn a_seeded_maze_evaluation_repeats_exactly_and_another_seed_differs() {
    let shape = TrajectoryShape { obs_dim: 4, action_dim: 2, goal_dim: 2, horizon: 8 };
    let (model, diffusion) = network(shape);
    let normalizers = boxes(4, 2, 2);
    let planner = Planner::new(&model, &diffusion, &normalizers);
    let config = EvalConfig {
        episodes: 3,
        target_v: 0.2,
        replan_every: 4,
        task: MazeTask::MultiGoal,
        seed: 5,
    };
    let run =
        |config| evaluate_maze2d(&planner, MazeLayout::Umaze, config, &Follower::Waypoint).unwrap();
    let (a, b) = (run(config), run(config));
    assert_eq!((a.scores.clone(), a.plans, a.first_step), (b.scores, b.plans, b.first_step));
    assert_eq!(a.candidates, 1);
    assert!(a.plans >= 3, "every episode plans at least once: {}", a.plans);
    let other = run(EvalConfig { seed: 6, ..config });
    assert_ne!(a.first_step, other.first_step, "another seed, other episodes and noise");
}

#[test]
fn candidates_without_a_critic_and_a_model_of_the_wrong_size_are_errors() {
    let shape = TrajectoryShape { obs_dim: 4, action_dim: 2, goal_dim: 2, horizon: 8 };
    let (model, diffusion) = network(shape);
    let normalizers = boxes(4, 2, 2);
    let planner = Planner::new(&model, &diffusion, &normalizers);
    let err = planner.with_candidates(4, None).err().expect("no critic to choose");
    assert!(matches!(err, PlanError::NeedsCritic { candidates: 4 }), "{err}");
    assert!(planner.with_candidates(1, None).is_ok(), "one plan needs no critic");
    // A Maze2D-sized model cannot plan for Fetch: said before any episode runs.
    let config = FetchEvalConfig { episodes: 2, target_v: 1.0, replan_every: 1, seed: 0 };
    let err = evaluate_fetch(&planner, FetchTask::Reach, config).expect_err("wrong sizes");
    assert!(matches!(err, PlanError::Sizes { .. }), "{err}");
    assert!(err.to_string().contains("fetch-reach"), "{err}");
}

/// A scripted "policy" as a plan source: each plan is the one action `law(state, goal)`.
struct Scripted<F>(F);

impl<F: Fn(&[f32], &[f32]) -> Vec<f32>> ssd_plan::PlanSource for Scripted<F> {
    fn plans(
        &self,
        states: &[Vec<f32>],
        goals: &[Vec<f32>],
        _target_v: f32,
        _rng: &mut rand_chacha::ChaCha8Rng,
    ) -> Result<Vec<ssd_plan::Plan>, PlanError> {
        Ok(states
            .iter()
            .zip(goals)
            .map(|(s, g)| ssd_plan::Plan { observations: Vec::new(), actions: (self.0)(s, g) })
            .collect())
    }
}

/// FetchReach: the gripper toward the goal (away from it with a negative `gain`).
fn reach_toward(gain: f32) -> Scripted<impl Fn(&[f32], &[f32]) -> Vec<f32>> {
    Scripted(move |s: &[f32], g: &[f32]| {
        let step = |k: usize| (10.0 * gain * (g[k] - s[k])).clamp(-1.0, 1.0);
        vec![step(0), step(1), step(2), 0.0]
    })
}

/// Maze2D: the particle straight at the goal, walls or not (away from it with a negative
/// `gain`), damped by its velocity.
fn maze_toward(gain: f32) -> Scripted<impl Fn(&[f32], &[f32]) -> Vec<f32>> {
    Scripted(move |s: &[f32], g: &[f32]| {
        let step = |k: usize| (5.0 * gain * (g[k] - s[k]) - s[k + 2]).clamp(-1.0, 1.0);
        vec![step(0), step(1)]
    })
}

#[test]
fn the_one_loop_evaluates_any_plan_source() {
    // The gripper position is the first 3 observation dims of FetchReach.
    let config = FetchEvalConfig { episodes: 6, target_v: 1.0, replan_every: 1, seed: 3 };
    let report =
        ssd_plan::evaluate_fetch_with(&reach_toward(1.0), 3, FetchTask::Reach, config).unwrap();
    assert_eq!(report.success, 1.0, "{}", report.summary());
    assert!(report.plans >= 6 && report.final_distance < 0.05, "{}", report.summary());
}

#[test]
fn expert_agreement_tells_a_source_that_steers_as_the_expert_from_one_that_does_not() {
    let config = FetchEvalConfig { episodes: 4, target_v: 1.0, replan_every: 1, seed: 3 };
    let toward =
        ssd_plan::expert_agreement(&reach_toward(1.0), None, 3, FetchTask::Reach, (config, 1))
            .unwrap();
    assert_eq!(toward.expert_success, 1.0, "{}", toward.summary());
    assert!(toward.compared >= 4 && toward.cosine > 0.95, "{}", toward.summary());
    let away =
        ssd_plan::expert_agreement(&reach_toward(-1.0), None, 3, FetchTask::Reach, (config, 2))
            .unwrap();
    assert!(away.cosine < -0.95, "{}", away.summary());
    assert!(away.mean_action_cosine.is_some_and(|c| c < -0.95), "{}", away.summary());
    assert_eq!(away.cosine_by_step.len(), 50);
}

#[test]
fn a_planner_given_no_episodes_plans_nothing() {
    let shape = TrajectoryShape { obs_dim: 3, action_dim: 4, goal_dim: 3, horizon: 4 };
    let (model, diffusion) = network(shape);
    let normalizers = boxes(3, 4, 3);
    let planner = Planner::new(&model, &diffusion, &normalizers);
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    let plans = ssd_plan::PlanSource::plans(&planner, &[], &[], 1.0, &mut rng).unwrap();
    assert!(plans.is_empty());
}

#[test]
fn a_maze_report_says_where_each_episode_started_and_when_it_first_arrived() {
    let layout = MazeLayout::Umaze;
    let config = EvalConfig {
        episodes: 12,
        target_v: 1.0,
        replan_every: 1,
        task: MazeTask::MultiGoal,
        seed: 3,
    };
    let run = |gain| {
        let source = (&maze_toward(gain) as &dyn ssd_plan::PlanSource, 4, 1);
        ssd_plan::evaluate_maze2d_with(source, layout, config, &Follower::PlanActions).unwrap()
    };
    let (toward, away) = (run(1.0), run(-1.0));
    let steps = layout.max_episode_steps();
    for report in [&toward, &away] {
        assert_eq!((report.starts.len(), report.goals.len(), report.arrivals.len()), (12, 12, 12));
        for (i, (&score, arrival)) in report.scores.iter().zip(&report.arrivals).enumerate() {
            match arrival {
                // No reward at all: D4RL's minimum.
                None => assert_eq!(score, layout.normalized_score(0.0), "episode {i}"),
                // Rewards come only from the arrival on: at most one per remaining step.
                Some(t) => {
                    assert!(score > layout.normalized_score(0.0), "episode {i}");
                    let most = layout.normalized_score((steps - t) as f64);
                    assert!(score <= most + 1e-9, "episode {i}: {score} after step {t}");
                }
            }
        }
        for (s, g) in report.starts.iter().zip(&report.goals) {
            assert!(s.iter().chain(g).all(|x| (0.0..5.0).contains(x)), "{s:?} {g:?} in the maze");
        }
    }
    // The same starts and goals; straight at the goal (sliding along walls) arrives everywhere
    // in the U, away from it only where the episode starts at its goal.
    assert_eq!((&toward.starts, &toward.goals), (&away.starts, &away.goals));
    let arrived = |r: &ssd_plan::EvalReport| r.arrivals.iter().flatten().count();
    assert_eq!(arrived(&toward), 12, "{:?}", toward.arrivals);
    assert!(arrived(&away) < 12, "{:?}", away.arrivals);
    assert!(away.arrivals.iter().flatten().all(|&t| t == 0), "{:?}", away.arrivals);
    let line = toward.summary();
    assert!(line.contains("12 of 12 arrived, the median at step"), "{line}");
}
