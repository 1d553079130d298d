//! The one lockstep loop of every evaluation: all episodes step together, and those that need a
//! plan get one from a single batched sampling call.
//!
//! An episode needs a plan when it is not at its goal and has used up its plan (`replan_every`
//! items, or all of them). A [`Protocol`] says what the environment is, what conditions a plan,
//! what an episode follows of one (Maze2D: waypoints; Fetch: actions), how followed items become
//! actions, and what is recorded of each step's reward.

use rand_chacha::ChaCha8Rng;
use ssd_env::GoalEnv;

use crate::error::PlanError;
use crate::planner::Planner;

/// One step of a plan as an episode follows it: a Maze2D waypoint `[x, y, vx, vy]` or a Fetch
/// action.
pub(crate) type Item = [f64; 4];

/// What one family of episodes does in the loop.
pub(crate) trait Protocol {
    /// The environment of each episode.
    type Env: GoalEnv;
    /// Whether an episode is at its goal: it then holds (see [`Protocol::actions`]) and plans
    /// no more while it stays there.
    fn at_goal(&self, env: &Self::Env) -> bool;
    /// The raw state row and goal row that condition an episode's plan.
    fn condition(&self, env: &Self::Env) -> (Vec<f32>, Vec<f32>);
    /// What episode `i` (in `env`) follows of plan `row` of the sampled `x`; `first` marks the
    /// first new plan of a batched call (for logs).
    fn items(
        &mut self,
        plan: (&Planner, &[f32], usize),
        env: &Self::Env,
        i: usize,
        first: bool,
    ) -> Vec<Item>;
    /// This step's action of every episode: `current[i]` is the item it follows, `None` where
    /// it is at its goal and holds.
    fn actions(&self, envs: &[Self::Env], current: &[Option<Item>]) -> Vec<Vec<f64>>;
    /// Records the reward of episode `i` at step `t`.
    fn record(&mut self, i: usize, t: usize, reward: f64);
}

/// Runs `envs` for `steps` steps under `protocol`, replanning every `replan_every` items at
/// target value `target_v`; returns the number of plans followed.
pub(crate) fn run<P: Protocol>(
    protocol: &mut P,
    planner: &Planner,
    envs: &mut [P::Env],
    (steps, replan_every, target_v): (usize, usize, f32),
    rng: &mut ChaCha8Rng,
) -> Result<usize, PlanError> {
    let n = envs.len();
    let mut plans: Vec<Option<(Vec<Item>, usize)>> = vec![None; n];
    let mut planned = 0;
    for t in 0..steps {
        let need: Vec<usize> = (0..n)
            .filter(|&i| {
                !protocol.at_goal(&envs[i])
                    && plans[i].as_ref().is_none_or(|(a, k)| *k >= replan_every.min(a.len()))
            })
            .collect();
        if !need.is_empty() {
            replan(protocol, planner, envs, &need, target_v, rng, &mut plans)?;
            planned += need.len();
        }
        let current: Vec<Option<Item>> = (0..n)
            .map(|i| {
                if protocol.at_goal(&envs[i]) {
                    plans[i] = None;
                    return None;
                }
                let (items, k) = plans[i].as_mut().expect("planned before following");
                let item = items[(*k).min(items.len() - 1)];
                *k += 1;
                Some(item)
            })
            .collect();
        let actions = protocol.actions(envs, &current);
        for (i, (env, action)) in envs.iter_mut().zip(&actions).enumerate() {
            let reward = env.step(action)?.reward;
            protocol.record(i, t, reward);
        }
    }
    Ok(planned)
}

/// New plans for the episodes of `need` from one batched call, the planner's candidates each.
fn replan<P: Protocol>(
    protocol: &mut P,
    planner: &Planner,
    envs: &[P::Env],
    need: &[usize],
    target_v: f32,
    rng: &mut ChaCha8Rng,
    plans: &mut [Option<(Vec<Item>, usize)>],
) -> Result<(), PlanError> {
    let k = planner.candidates();
    let (mut states, mut goals, mut episode_goals) = (Vec::new(), Vec::new(), Vec::new());
    for &i in need {
        let (state, goal) = protocol.condition(&envs[i]);
        for _ in 0..k {
            states.extend_from_slice(&state);
            goals.extend_from_slice(&goal);
        }
        episode_goals.push(goal);
    }
    let values = vec![target_v; need.len() * k];
    let x = planner.sample((&mut states, &mut goals, &values), rng)?;
    let chosen = planner.choose(&x, &episode_goals)?;
    for (&row, &i) in chosen.iter().zip(need) {
        let items = protocol.items((planner, &x, row), &envs[i], i, row == chosen[0]);
        plans[i] = Some((items, 0));
    }
    Ok(())
}
