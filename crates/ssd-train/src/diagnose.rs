//! Diagnostics of the critic on Maze2D: how far its value reaches toward a goal.
//!
//! SSD's planner asks the diffusion model for sub-trajectories of a given value toward a goal,
//! so the plans can only head for a goal from where the critic's value still falls with the
//! distance to it. [`value_profile`] measures that: `min(Q1, Q2)(s, a, g)` of the online heads
//! on dataset states with the dataset's actions, toward each goal cell, summed up per cell and
//! per geodesic distance (moves between free cells, by breadth-first search) from the goal.
//! [`GoalProfile::rank_correlation`] is Spearman's correlation of value and distance over the
//! states (-1: the value orders every state by its distance); [`GoalProfile::reach`] is how many
//! cells from the goal the mean value keeps falling.
//!
//! [`fit_critic`] trains a fresh critic alone (Algorithm 1's critic steps on the batches it
//! draws, no diffusion model) and profiles it as it goes: an experiment of minutes on the
//! critic's settings (discount, target rate, updates), where a whole SSD run takes tens. With
//! the dataset's next actions (the default) Algorithm 1's critic never sees the diffusion model,
//! so this is the critic a run of the same config trains, without the run.

use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use ssd_critic::{Critic, CriticDims, NextActionSource};
use ssd_data::{EpisodeStore, WindowSampler};
use ssd_env::{CellIdx, MazeGrid};

use crate::algorithm::{critic_batch, critic_batch_indices};
use crate::config::ExperimentConfig;
use crate::error::TrainError;
use crate::eval::mean_and_stderr;

/// The critic's mean value in one free cell toward a goal.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CellValue {
    /// The cell `(i, j)`.
    pub cell: CellIdx,
    /// Geodesic distance from the goal cell, in cells.
    pub distance: usize,
    /// Mean `min(Q1, Q2)` of the sampled states in the cell.
    pub mean: f64,
    /// Sampled states in the cell.
    pub count: usize,
}

/// The critic's value of the states at one geodesic distance from a goal.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DistanceBin {
    /// Geodesic distance from the goal cell, in cells.
    pub distance: usize,
    /// Mean value.
    pub mean: f64,
    /// Its standard error.
    pub stderr: f64,
    /// States at this distance.
    pub count: usize,
}

/// The critic's value toward one goal cell.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GoalProfile {
    /// The goal cell; the goal is its D4RL location `(i, j)`.
    pub goal_cell: CellIdx,
    /// Per free cell holding sampled states.
    pub cells: Vec<CellValue>,
    /// Per geodesic distance, nearest first.
    pub by_distance: Vec<DistanceBin>,
    /// Spearman's rank correlation of value and geodesic distance over the states (-1 is best).
    pub rank_correlation: f64,
    /// Distances `1..=reach` whose mean value is below the previous distance's: how many cells
    /// from the goal the value keeps falling.
    pub reach: usize,
    /// The largest geodesic distance of a sampled state.
    pub max_distance: usize,
}

/// The critic's value toward several goals, with the averages over them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ValueProfile {
    /// One profile per goal cell.
    pub goals: Vec<GoalProfile>,
    /// Mean [`GoalProfile::rank_correlation`] over the goals.
    pub mean_rank_correlation: f64,
    /// Mean of `reach / max_distance` over the goals (1: the value falls all the way).
    pub mean_reach_fraction: f64,
}

/// Dataset rows drawn for a profile: `n` rows uniformly at random (seeded), kept where the state
/// lies in a free cell. Returns `(states, actions, cells)`.
pub fn sample_states(
    store: &EpisodeStore,
    grid: &MazeGrid,
    n: usize,
    seed: u64,
) -> (Vec<f32>, Vec<f32>, Vec<CellIdx>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut states, mut actions, mut cells) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..n {
        let row = rng.random_range(0..store.n_rows());
        let s = store.observation(row);
        if let Some(cell) = grid.cell_of(s[0] as f64, s[1] as f64) {
            states.extend_from_slice(s);
            actions.extend_from_slice(store.action(row));
            cells.push(cell);
        }
    }
    (states, actions, cells)
}

/// The critic's value of `states` (with `actions`, each in the free cell `cells[k]`) toward each
/// of `goal_cells`.
pub fn value_profile(
    critic: &Critic,
    grid: &MazeGrid,
    (states, actions, cells): (&[f32], &[f32], &[CellIdx]),
    goal_cells: &[CellIdx],
) -> Result<ValueProfile, TrainError> {
    let mut goals = Vec::with_capacity(goal_cells.len());
    for &goal_cell in goal_cells {
        let goal = [goal_cell.0 as f32, goal_cell.1 as f32];
        let g: Vec<f32> = goal.iter().copied().cycle().take(2 * cells.len()).collect();
        let values = critic.value(states, actions, &g)?;
        goals.push(goal_profile(grid, goal_cell, cells, &values));
    }
    let n = goals.len().max(1) as f64;
    Ok(ValueProfile {
        mean_rank_correlation: goals.iter().map(|g| g.rank_correlation).sum::<f64>() / n,
        mean_reach_fraction: goals
            .iter()
            .map(|g| g.reach as f64 / g.max_distance.max(1) as f64)
            .sum::<f64>()
            / n,
        goals,
    })
}

/// One goal's profile from the values of states in `cells`.
fn goal_profile(
    grid: &MazeGrid,
    goal_cell: CellIdx,
    cells: &[CellIdx],
    values: &[f32],
) -> GoalProfile {
    let dist = grid.distances_from(goal_cell);
    let index = |c: CellIdx| c.0 * grid.cols() + c.1;
    let (mut distances, mut kept) = (Vec::new(), Vec::new());
    let mut per_cell = vec![(0.0f64, 0usize); grid.rows() * grid.cols()];
    for (&cell, &v) in cells.iter().zip(values) {
        if let Some(d) = dist[index(cell)] {
            distances.push(d as f64);
            kept.push(v as f64);
            per_cell[index(cell)].0 += v as f64;
            per_cell[index(cell)].1 += 1;
        }
    }
    let max_distance = distances.iter().fold(0.0f64, |a, &b| a.max(b)) as usize;
    let mut bins: Vec<Vec<f64>> = vec![Vec::new(); max_distance + 1];
    for (&d, &v) in distances.iter().zip(&kept) {
        bins[d as usize].push(v);
    }
    let by_distance: Vec<DistanceBin> = bins
        .iter()
        .enumerate()
        .filter(|(_, b)| !b.is_empty())
        .map(|(distance, b)| {
            let (mean, stderr) = mean_and_stderr(b);
            DistanceBin { distance, mean, stderr, count: b.len() }
        })
        .collect();
    let reach = by_distance.windows(2).take_while(|w| w[1].mean < w[0].mean).count();
    let cells = grid
        .free_cells()
        .into_iter()
        .filter_map(|c| {
            let (sum, count) = per_cell[index(c)];
            let distance = dist[index(c)]?;
            (count > 0).then(|| CellValue { cell: c, distance, mean: sum / count as f64, count })
        })
        .collect();
    GoalProfile {
        goal_cell,
        cells,
        by_distance,
        rank_correlation: spearman(&kept, &distances),
        reach,
        max_distance,
    }
}

/// Spearman's rank correlation (ties get their mean rank); 0 where either side is constant.
pub fn spearman(a: &[f64], b: &[f64]) -> f64 {
    let (ra, rb) = (ranks(a), ranks(b));
    let n = ra.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    if va == 0.0 || vb == 0.0 { 0.0 } else { cov / (va * vb).sqrt() }
}

fn ranks(xs: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..xs.len()).collect();
    order.sort_by(|&i, &j| xs[i].total_cmp(&xs[j]));
    let mut ranks = vec![0.0; xs.len()];
    let mut start = 0;
    while start < order.len() {
        let mut end = start + 1;
        while end < order.len() && xs[order[end]] == xs[order[start]] {
            end += 1;
        }
        let rank = (start + end - 1) as f64 / 2.0;
        for &k in &order[start..end] {
            ranks[k] = rank;
        }
        start = end;
    }
    ranks
}

/// One point of a critic-only fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CriticFitPoint {
    /// Critic updates done.
    pub updates: usize,
    /// Mean TD loss over the updates since the previous point.
    pub td_loss: f64,
    /// Mean Q of the batches since the previous point.
    pub q_mean: f64,
    /// Seconds since the fit started.
    pub seconds: f64,
    /// [`ValueProfile::mean_rank_correlation`] over the profile's goals.
    pub mean_rank_correlation: f64,
    /// [`ValueProfile::mean_reach_fraction`].
    pub mean_reach_fraction: f64,
    /// The first goal's rank correlation (the maze's `G` cell, where the CLI puts it first).
    pub goal_rank_correlation: f64,
    /// The first goal's reach, in cells, and its largest distance.
    pub goal_reach: (usize, usize),
}

/// How a critic-only fit runs.
#[derive(Debug, Clone)]
pub struct CriticFit<'a> {
    /// The maze's grid.
    pub grid: &'a MazeGrid,
    /// Goal cells to profile (the first is reported alone as well).
    pub goal_cells: Vec<CellIdx>,
    /// Dataset states sampled for the profiles.
    pub states: usize,
    /// Updates in all.
    pub updates: usize,
    /// Profile every this many updates (and at the end).
    pub every: usize,
}

/// Trains a fresh critic of `config` (seeded as Algorithm 1 seeds it) alone on `store` by the
/// config's sampler, profiling its value every `fit.every` updates; `on_point` sees each point.
/// Returns the critic and the final profile.
pub fn fit_critic(
    config: &ExperimentConfig,
    prepared: &crate::datasets::PreparedData,
    fit: &CriticFit,
    mut on_point: impl FnMut(&CriticFitPoint),
) -> Result<(Critic, ValueProfile), TrainError> {
    let sampled = sample_states(&prepared.store, fit.grid, fit.states, config.sampler.seed);
    let view = (&sampled.0[..], &sampled.1[..], &sampled.2[..]);
    let mut profile = None;
    let critic = train_critic_alone(config, prepared, (fit.updates, fit.every), |critic, p| {
        let now = profile.insert(value_profile(critic, fit.grid, view, &fit.goal_cells)?);
        let first = &now.goals[0];
        on_point(&CriticFitPoint {
            updates: p.updates,
            td_loss: p.td_loss,
            q_mean: p.q_mean,
            seconds: p.seconds,
            mean_rank_correlation: now.mean_rank_correlation,
            mean_reach_fraction: now.mean_reach_fraction,
            goal_rank_correlation: first.rank_correlation,
            goal_reach: (first.reach, first.max_distance),
        });
        Ok(())
    })?;
    let profile = match profile {
        Some(p) => p,
        None => value_profile(&critic, fit.grid, view, &fit.goal_cells)?,
    };
    Ok((critic, profile))
}

/// Where a critic trained alone stands.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CriticProgress {
    /// Critic updates done.
    pub updates: usize,
    /// Mean TD loss over the updates since the previous point.
    pub td_loss: f64,
    /// Mean Q of the batches since the previous point.
    pub q_mean: f64,
    /// Seconds since the fit started.
    pub seconds: f64,
}

/// Trains a fresh critic of `config` (seeded as Algorithm 1 seeds it, its inputs scaled as the
/// config asks) alone on the prepared dataset by the config's sampler, on any environment:
/// `updates` updates on the batches Algorithm 1's critic steps draw, in its order, with
/// `on_point` called every `every` of them and after the last. With next actions from the
/// dataset Algorithm 1's critic does not depend on the diffusion model, so this trains the
/// critic a run trains, minutes where the run takes tens; its online heads can then choose a
/// run's plan candidates (`eval.critic_heads`).
pub fn train_critic_alone(
    config: &ExperimentConfig,
    prepared: &crate::datasets::PreparedData,
    (updates, every): (usize, usize),
    mut on_point: impl FnMut(&Critic, &CriticProgress) -> Result<(), TrainError>,
) -> Result<Critic, TrainError> {
    if config.critic.next_action == NextActionSource::Policy {
        return Err(TrainError::Config {
            path: "critic.next_action".into(),
            message: "a critic-only fit has no diffusion model to sample a' from; use \"dataset\""
                .into(),
        });
    }
    let store = &prepared.store;
    let device = config.train.backend.device()?;
    let dims = CriticDims {
        state_dim: store.obs_dim(),
        action_dim: store.act_dim(),
        goal_dim: store.goal_map().goal_dim(),
    };
    let mut critic =
        Critic::new(config.critic.clone(), dims, config.train.seed.wrapping_add(1), &device)?;
    crate::algorithm::scale_critic_inputs(&mut critic, &prepared.normalizers())?;
    let sampler = WindowSampler::new(store, config.sampler.clone())
        .map_err(|e| TrainError::Config { path: "sampler".into(), message: e.to_string() })?;
    let mut rng = ChaCha8Rng::seed_from_u64(config.train.seed);
    let (start, mut sums, mut since) = (Instant::now(), (0.0, 0.0), 0usize);
    let n = config.critic.updates_per_step;
    let indices = (0..).flat_map(|step| critic_batch_indices(step, n));
    for (update, index) in (1..=updates).zip(indices) {
        let metrics = critic.update(&critic_batch(&sampler.sample(index)), &mut rng)?;
        if !metrics.td_loss.is_finite() {
            let value = metrics.td_loss;
            return Err(TrainError::NonFinite { what: "critic loss", value, step: update });
        }
        sums = (sums.0 + metrics.td_loss as f64, sums.1 + metrics.q_mean as f64);
        since += 1;
        if update % every.max(1) == 0 || update == updates {
            let progress = CriticProgress {
                updates: update,
                td_loss: sums.0 / since as f64,
                q_mean: sums.1 / since as f64,
                seconds: start.elapsed().as_secs_f64(),
            };
            on_point(&critic, &progress)?;
            (sums, since) = ((0.0, 0.0), 0);
        }
    }
    Ok(critic)
}

/// How sampled plans sit in the maze.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanCheck {
    /// Plans checked.
    pub plans: usize,
    /// Share of plans with a waypoint outside every free square, or two consecutive waypoints
    /// in cells that are not neighbours: plans that cross a wall.
    pub cross_wall: f64,
    /// Share of plans whose last waypoint is geodesically nearer the goal than their start.
    pub nearer_goal: f64,
    /// Mean geodesic distance from the goal, in cells, of the starts and of the last waypoints
    /// (of the plans whose both ends lie in free cells).
    pub mean_distance: (f64, f64),
}

/// Checks `plans` (xy waypoints from each start toward its goal) against the walls of `grid`.
pub fn check_plans(grid: &MazeGrid, plans: &[crate::eval::SampledPlan]) -> PlanCheck {
    let (mut cross, mut nearer, mut measured) = (0usize, 0usize, 0usize);
    let (mut from, mut to) = (0.0, 0.0);
    let mut distances = std::collections::HashMap::new(); // one search per goal cell
    for plan in plans {
        let cells: Vec<Option<CellIdx>> =
            plan.xy.iter().map(|p| grid.cell_of(p[0], p[1])).collect();
        let apart = |a: CellIdx, b: CellIdx| a.0.abs_diff(b.0) + a.1.abs_diff(b.1) > 1;
        let crosses = cells.iter().any(Option::is_none)
            || cells.windows(2).any(|w| matches!((w[0], w[1]), (Some(a), Some(b)) if apart(a, b)));
        cross += usize::from(crosses);
        let goal = grid.cell_of(plan.goal[0], plan.goal[1]);
        let ends = (cells.first().copied().flatten(), cells.last().copied().flatten());
        if let (Some(g), (Some(a), Some(b))) = (goal, ends) {
            let dist = distances.entry(g).or_insert_with(|| grid.distances_from(g));
            let d = |c: CellIdx| dist[c.0 * grid.cols() + c.1];
            if let (Some(da), Some(db)) = (d(a), d(b)) {
                measured += 1;
                nearer += usize::from(db < da);
                (from, to) = (from + da as f64, to + db as f64);
            }
        }
    }
    let share = |k: usize, n: usize| k as f64 / n.max(1) as f64;
    PlanCheck {
        plans: plans.len(),
        cross_wall: share(cross, plans.len()),
        nearer_goal: share(nearer, measured),
        mean_distance: (from / measured.max(1) as f64, to / measured.max(1) as f64),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plans_through_walls_and_toward_the_goal_are_counted() {
        use crate::eval::SampledPlan;
        let grid = ssd_env::MazeLayout::Umaze.grid();
        let plan = |xy: Vec<[f64; 2]>| SampledPlan { start: xy[0], goal: [1.0, 1.0], xy };
        // Round the U from the far arm to (1, 3): legal, nearer (6 -> 2 cells).
        let round = plan(vec![[3.0, 1.0], [3.0, 2.0], [3.0, 3.0], [2.0, 3.0], [1.0, 3.0]]);
        // Straight up from the far arm through the wall at (2, 1).
        let through = plan(vec![[3.0, 1.0], [2.0, 1.0], [1.0, 1.0]]);
        // A jump from (3, 1) to (1, 1) with no waypoint in between also crosses.
        let jump = plan(vec![[3.0, 1.0], [1.0, 1.0]]);
        // Away from the goal: (1, 2) -> (1, 3).
        let away = plan(vec![[1.0, 2.0], [1.0, 3.0]]);
        let check = check_plans(&grid, &[round, through, jump, away]);
        assert_eq!(check.plans, 4);
        assert_eq!(check.cross_wall, 0.5);
        // Measured where both ends are free: round (6 -> 2), jump (6 -> 0), away (1 -> 2); the
        // plan through the wall ends free too (6 -> 0).
        assert_eq!(check.nearer_goal, 0.75);
        assert_eq!(
            check.mean_distance,
            ((6.0 + 6.0 + 6.0 + 1.0) / 4.0, (2.0 + 0.0 + 0.0 + 2.0) / 4.0)
        );
    }

    #[test]
    fn spearman_orders_and_handles_ties() {
        assert!((spearman(&[1.0, 2.0, 3.0], &[10.0, 20.0, 30.0]) - 1.0).abs() < 1e-12);
        assert!((spearman(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        // Ties share their mean rank: ranks (0.5, 0.5, 2) against (0, 1, 2).
        let r = spearman(&[5.0, 5.0, 9.0], &[0.0, 1.0, 2.0]);
        assert!((r - 0.866_025_403_784).abs() < 1e-9, "{r}");
        assert_eq!(spearman(&[1.0, 1.0], &[0.0, 1.0]), 0.0);
    }

    #[test]
    fn a_value_that_falls_with_distance_reaches_all_the_way() {
        let grid = ssd_env::MazeLayout::Umaze.grid();
        let cells: Vec<CellIdx> = grid.free_cells();
        let dist = grid.distances_from((1, 1));
        let d = |c: CellIdx| dist[c.0 * grid.cols() + c.1].unwrap() as f32;
        // 0.9^d: the ideal critic; then a flat one beyond two cells.
        let ideal: Vec<f32> = cells.iter().map(|&c| 0.9f32.powf(d(c))).collect();
        let p = goal_profile(&grid, (1, 1), &cells, &ideal);
        assert_eq!((p.reach, p.max_distance), (6, 6));
        assert!((p.rank_correlation + 1.0).abs() < 1e-9);
        assert_eq!(p.by_distance.len(), 7);
        let flat: Vec<f32> = cells.iter().map(|&c| 0.9f32.powf(d(c).min(2.0))).collect();
        let p = goal_profile(&grid, (1, 1), &cells, &flat);
        assert_eq!(p.reach, 2);
        assert!(p.rank_correlation > -0.9, "{}", p.rank_correlation);
    }
}
