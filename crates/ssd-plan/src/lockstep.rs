//! The one lockstep loop of every evaluation: all episodes step together, and those that need a
//! plan get one from a single batched sampling call.
//!
//! An episode needs a plan when it is not at its goal and has used up its plan (`replan_every`
//! items, or all of them). A [`PlanSource`] makes the plans (SSD's [`Planner`]; a baseline's
//! policy would make plans of one action); a [`Protocol`] says what the environment is, what
//! conditions a plan, what an episode follows of one (Maze2D: waypoints; Fetch: actions), how
//! followed items become actions, and what is recorded of each step's reward.

use rand_chacha::ChaCha8Rng;
use ssd_env::GoalEnv;

use crate::error::PlanError;
use crate::planner::Planner;

/// One episode's plan, unnormalised: its states (`obs_dim` each, the first the current state)
/// and its actions (`act_dim` each), row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The planned states, the first the current state (empty for a plan of actions alone).
    pub observations: Vec<f32>,
    /// The planned actions.
    pub actions: Vec<f32>,
}

/// Where the lockstep loop's plans come from: SSD's [`Planner`], or any other method that maps
/// a batch of (state, goal) rows to plans.
pub trait PlanSource {
    /// One plan for each episode of a batch, from its raw state row and goal row, at target
    /// value `target_v` (one batched call for all of them).
    fn plans(
        &self,
        states: &[Vec<f32>],
        goals: &[Vec<f32>],
        target_v: f32,
        rng: &mut ChaCha8Rng,
    ) -> Result<Vec<Plan>, PlanError>;
}

impl PlanSource for Planner<'_> {
    /// The planner's candidates for each episode sampled in one call, and the one it chooses
    /// (an empty batch gets no plans and draws nothing).
    fn plans(
        &self,
        states: &[Vec<f32>],
        goals: &[Vec<f32>],
        target_v: f32,
        rng: &mut ChaCha8Rng,
    ) -> Result<Vec<Plan>, PlanError> {
        if states.is_empty() {
            return Ok(Vec::new());
        }
        let k = self.candidates();
        let (mut rows, mut goal_rows) = (Vec::new(), Vec::new());
        for (state, goal) in states.iter().zip(goals) {
            for _ in 0..k {
                rows.extend_from_slice(state);
                goal_rows.extend_from_slice(goal);
            }
        }
        let values = vec![target_v; states.len() * k];
        let x = self.sample((&mut rows, &mut goal_rows, &values), rng)?;
        let chosen = self.choose(&x, goals)?;
        Ok(chosen
            .into_iter()
            .map(|row| Plan {
                observations: self.observations(&x, row),
                actions: self.actions(&x, row),
            })
            .collect())
    }
}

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
    /// What episode `i` (in `env`) follows of its new `plan`; `first` marks the first new plan
    /// of a batched call (for logs).
    fn items(&mut self, plan: &Plan, env: &Self::Env, i: usize, first: bool) -> Vec<Item>;
    /// This step's action of every episode: `current[i]` is the item it follows, `None` where
    /// it is at its goal and holds.
    fn actions(&self, envs: &[Self::Env], current: &[Option<Item>]) -> Vec<Vec<f64>>;
    /// Records the reward of episode `i` at step `t`.
    fn record(&mut self, i: usize, t: usize, reward: f64);
}

/// Runs `envs` for `steps` steps under `protocol`, with plans from `source` every
/// `replan_every` items at target value `target_v`; returns the number of plans followed.
pub(crate) fn run<P: Protocol>(
    protocol: &mut P,
    source: &dyn PlanSource,
    envs: &mut [P::Env],
    (steps, replan_every, target_v): (usize, usize, f32),
    rng: &mut ChaCha8Rng,
) -> Result<usize, PlanError> {
    let n = envs.len();
    let mut plans: Vec<Option<(Vec<Item>, usize)>> = vec![None; n];
    let mut planned = 0;
    let mut pace = Pace::new(steps);
    for t in 0..steps {
        let need: Vec<usize> = (0..n)
            .filter(|&i| {
                !protocol.at_goal(&envs[i])
                    && plans[i].as_ref().is_none_or(|(a, k)| *k >= replan_every.min(a.len()))
            })
            .collect();
        if !need.is_empty() {
            replan(protocol, source, envs, &need, target_v, rng, &mut plans)?;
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
        pace.log(t + 1, n, planned);
    }
    Ok(planned)
}

/// How far a long evaluation has come: a log line at each tenth of its steps, once it has run
/// for [`Pace::QUIET`] (short evaluations, as in tests, stay silent).
struct Pace {
    steps: usize,
    started: std::time::Instant,
    tenths: usize,
}

impl Pace {
    const QUIET: std::time::Duration = std::time::Duration::from_secs(5);

    fn new(steps: usize) -> Self {
        Pace { steps, started: std::time::Instant::now(), tenths: 0 }
    }

    /// Logs when `done` steps enter a new tenth and the loop has run long enough.
    fn log(&mut self, done: usize, episodes: usize, planned: usize) {
        let tenths = (done * 10).checked_div(self.steps).unwrap_or(0);
        if tenths <= self.tenths {
            return;
        }
        self.tenths = tenths;
        let secs = self.started.elapsed();
        if secs >= Self::QUIET {
            let left =
                secs.as_secs_f64() * (self.steps - done.min(self.steps)) as f64 / done as f64;
            tracing::info!(
                "evaluation: step {done}/{} of {episodes} episodes in lockstep, {planned} plans, \
                 {:.0} s so far, ~{left:.0} s to go",
                self.steps,
                secs.as_secs_f64()
            );
        }
    }
}

/// New plans for the episodes of `need` from one batched call of `source`.
fn replan<P: Protocol>(
    protocol: &mut P,
    source: &dyn PlanSource,
    envs: &[P::Env],
    need: &[usize],
    target_v: f32,
    rng: &mut ChaCha8Rng,
    plans: &mut [Option<(Vec<Item>, usize)>],
) -> Result<(), PlanError> {
    let (states, goals): (Vec<_>, Vec<_>) =
        need.iter().map(|&i| protocol.condition(&envs[i])).unzip();
    let new = source.plans(&states, &goals, target_v, rng)?;
    for (n, (plan, &i)) in new.iter().zip(need).enumerate() {
        let items = protocol.items(plan, &envs[i], i, n == 0);
        plans[i] = Some((items, 0));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::Pace;

    #[test]
    fn pace_marks_each_tenth_of_the_steps_once() {
        let mut pace = Pace::new(50);
        for (done, tenths) in [(1, 0), (4, 0), (5, 1), (6, 1), (26, 5), (49, 9), (50, 10)] {
            pace.log(done, 8, done);
            assert_eq!(pace.tenths, tenths, "after {done} of 50 steps");
        }
        let mut none = Pace::new(0);
        none.log(1, 1, 0);
        assert_eq!(none.tenths, 0);
    }
}
