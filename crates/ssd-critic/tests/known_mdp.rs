//! The critic on small deterministic worlds whose goal-conditioned values are known exactly.
//!
//! States, actions and goals are one-hot vectors; `psi(s) = s`. Moving from `s` by `a` to
//! `s' = next(s, a)` and then following shortest paths reaches `g` after `1 + d(s', g)` steps, so
//! the value the paper's target defines is `Q*(s, a, g) = gamma^(k - 1) = gamma^d(s', g)` when
//! `g` is reachable from `s'`, and 0 when it is not.
//!
//! The offline data are shortest paths (as D4RL's maze controller drives), cut into rows the way
//! Algorithm 1 relabels them: half with a goal `k <= h` steps ahead on the same path, half with a
//! goal drawn from the whole dataset.

// Index loops over states and actions read like the definitions they implement.
#![allow(clippy::needless_range_loop)]

use burn::tensor::Device;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ssd_critic::{
    Critic, CriticBatch, CriticConfig, CriticDims, NextActionSource, RelabelledGoal, TargetKind,
};

/// A deterministic world given by its transition table `next[s][a]`.
struct World {
    next: Vec<Vec<usize>>,
    n_actions: usize,
}

impl World {
    fn n_states(&self) -> usize {
        self.next.len()
    }

    /// Breadth-first distances from every state to `goal` (None: unreachable).
    fn distances_to(&self, goal: usize) -> Vec<Option<usize>> {
        let n = self.n_states();
        let mut dist = vec![None; n];
        dist[goal] = Some(0);
        let mut frontier = vec![goal];
        let mut d = 0;
        while !frontier.is_empty() {
            d += 1;
            let mut next_frontier = Vec::new();
            for s in 0..n {
                if dist[s].is_none() && self.next[s].iter().any(|t| frontier.contains(t)) {
                    dist[s] = Some(d);
                    next_frontier.push(s);
                }
            }
            frontier = next_frontier;
        }
        dist
    }

    /// Actions that move (bumping into a wall is never in shortest-path data); at a dead end,
    /// every action (they all stay).
    fn moves(&self, s: usize) -> Vec<usize> {
        let moving: Vec<usize> = (0..self.n_actions).filter(|&a| self.next[s][a] != s).collect();
        if moving.is_empty() { (0..self.n_actions).collect() } else { moving }
    }
}

/// A one-way road of 12 states: a step (+1) or a jump (+2), clamped at the end, where the road
/// is a dead end. A goal behind the current state can never be reached.
fn one_way_road() -> World {
    let n = 12;
    let next = (0..n).map(|s: usize| vec![(s + 1).min(n - 1), (s + 2).min(n - 1)]).collect();
    World { next, n_actions: 2 }
}

/// A path: states `s_0..=s_T` and actions `a_0..a_{T-1}`.
struct Path {
    states: Vec<usize>,
    actions: Vec<usize>,
}

/// Shortest paths between random pairs of states in the same component.
fn shortest_paths(world: &World, n: usize, rng: &mut ChaCha8Rng) -> Vec<Path> {
    let mut paths = Vec::new();
    while paths.len() < n {
        let (start, goal) =
            (rng.random_range(0..world.n_states()), rng.random_range(0..world.n_states()));
        let dist = world.distances_to(goal);
        if start == goal || dist[start].is_none() {
            continue;
        }
        let (mut s, mut states, mut actions) = (start, vec![start], Vec::new());
        while s != goal {
            // Any move that gets one step closer, ties broken at random.
            let best: Vec<usize> = world
                .moves(s)
                .into_iter()
                .filter(|&a| dist[world.next[s][a]] == Some(dist[s].unwrap() - 1))
                .collect();
            let a = best[rng.random_range(0..best.len())];
            s = world.next[s][a];
            actions.push(a);
            states.push(s);
        }
        if world.moves(goal).iter().all(|&a| world.next[goal][a] == goal) {
            // A dead end: the data wait there for two steps.
            for _ in 0..2 {
                actions.push(rng.random_range(0..world.n_actions));
                states.push(goal);
            }
        }
        paths.push(Path { states, actions });
    }
    paths
}

fn one_hot(i: usize, n: usize, out: &mut Vec<f32>) {
    out.extend((0..n).map(|j| if j == i { 1.0 } else { 0.0 }));
}

/// Rows as Algorithm 1 samples them; the next action `a'` is filled in by the caller.
struct Row {
    s: usize,
    a: usize,
    g: usize,
    s_next: usize,
    a_next_dataset: Option<usize>,
    goal: RelabelledGoal,
}

fn sample_rows(paths: &[Path], n: usize, horizon: usize, rng: &mut ChaCha8Rng) -> Vec<Row> {
    let all_states: Vec<usize> = paths.iter().flat_map(|p| p.states.iter().copied()).collect();
    (0..n)
        .map(|_| {
            let p = &paths[rng.random_range(0..paths.len())];
            let t = rng.random_range(0..p.actions.len());
            let left = p.actions.len() - t; // steps to the end of the path
            let (g, goal) = if rng.random_bool(0.5) {
                let g = p.states[t + rng.random_range(1..=left.min(horizon))];
                // Steps to its first visit: a path that waits visits its last state again.
                let k = (1..=left).find(|&j| p.states[t + j] == g).unwrap();
                (g, RelabelledGoal::InWindow { k })
            } else {
                // A state from anywhere in the data, redrawn while it lies in the window (as
                // ssd-data's sampler does).
                let window = &p.states[t + 1..=(t + horizon).min(p.states.len() - 1)];
                let mut g = all_states[rng.random_range(0..all_states.len())];
                while window.contains(&g) {
                    g = all_states[rng.random_range(0..all_states.len())];
                }
                (g, RelabelledGoal::Outside)
            };
            Row {
                s: p.states[t],
                a: p.actions[t],
                g,
                s_next: p.states[t + 1],
                a_next_dataset: p.actions.get(t + 1).copied(),
                goal,
            }
        })
        .collect()
}

/// Builds a batch; `a'` is the move with the highest online value at `s'` (a greedy policy over
/// the moves the data contain), or the dataset's next action.
fn batch(world: &World, critic: &Critic, rows: &[Row], source: NextActionSource) -> CriticBatch {
    let (ns, na) = (world.n_states(), world.n_actions);
    let mut b = CriticBatch::default();
    for r in rows {
        one_hot(r.s, ns, &mut b.states);
        one_hot(r.a, na, &mut b.actions);
        one_hot(r.g, ns, &mut b.goals);
        one_hot(r.s_next, ns, &mut b.next_states);
        b.relabelled.push(r.goal);
    }
    let next_actions: Vec<usize> = match source {
        NextActionSource::Dataset => rows.iter().map(|r| r.a_next_dataset.unwrap_or(r.a)).collect(),
        NextActionSource::Policy => {
            // Value of every action at s' for every row, then the best move.
            let mut values = vec![vec![f32::NEG_INFINITY; na]; rows.len()];
            for a in 0..na {
                let (mut s, mut act, mut g) = (Vec::new(), Vec::new(), Vec::new());
                for r in rows {
                    one_hot(r.s_next, ns, &mut s);
                    one_hot(a, na, &mut act);
                    one_hot(r.g, ns, &mut g);
                }
                let v = critic.value(&s, &act, &g).unwrap();
                for (i, r) in rows.iter().enumerate() {
                    if world.moves(r.s_next).contains(&a) {
                        values[i][a] = v[i];
                    }
                }
            }
            values.iter().map(|v| (0..na).max_by(|&x, &y| v[x].total_cmp(&v[y])).unwrap()).collect()
        }
    };
    for a in next_actions {
        one_hot(a, na, &mut b.next_actions);
    }
    b
}

fn train(
    world: &World,
    paths: &[Path],
    config: CriticConfig,
    source: NextActionSource,
    horizon: usize,
    steps: usize,
) -> Critic {
    let (ns, na) = (world.n_states(), world.n_actions);
    let dims = CriticDims { state_dim: ns, action_dim: na, goal_dim: ns };
    let mut critic = Critic::new(config, dims, 0, &Device::flex()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..steps {
        let rows = sample_rows(paths, 256, horizon, &mut rng);
        let b = batch(world, &critic, &rows, source);
        critic.update(&b, &mut rng).unwrap();
    }
    critic
}

fn q(world: &World, critic: &Critic, s: usize, a: usize, g: usize) -> f32 {
    let (ns, na) = (world.n_states(), world.n_actions);
    let (mut sv, mut av, mut gv) = (Vec::new(), Vec::new(), Vec::new());
    one_hot(s, ns, &mut sv);
    one_hot(a, na, &mut av);
    one_hot(g, ns, &mut gv);
    critic.value(&sv, &av, &gv).unwrap()[0]
}

/// Settings for small worlds: a faster learning rate and target than the paper's 1M-step run.
fn test_config(gamma: f64, target: TargetKind) -> CriticConfig {
    CriticConfig {
        hidden: vec![128, 128],
        learning_rate: 3e-3,
        gamma,
        tau: 0.1,
        target_every: 1,
        target,
        ..CriticConfig::default()
    }
}

#[test]
fn goal_chaining_recovers_the_true_values_of_a_known_mdp() {
    let world = one_way_road();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let paths = shortest_paths(&world, 400, &mut rng);
    let gamma = 0.8;
    // h = 2: most goals are further than the window, so their values come from chaining.
    let critic = train(
        &world,
        &paths,
        test_config(gamma, TargetKind::GoalChaining),
        NextActionSource::Policy,
        2,
        1500,
    );

    let (mut errors, mut unreachable) = (Vec::new(), Vec::new());
    for g in 0..world.n_states() {
        let dist = world.distances_to(g);
        for s in 0..world.n_states() {
            for a in world.moves(s) {
                let v = q(&world, &critic, s, a, g);
                match dist[world.next[s][a]] {
                    Some(d) => errors.push(((v - gamma.powi(d as i32) as f32).abs(), s, a, g, d)),
                    None => unreachable.push((v.abs(), s, a, g)),
                }
            }
        }
    }
    let stats = |mut e: Vec<f32>| {
        e.sort_by(f32::total_cmp);
        (e.iter().sum::<f32>() / e.len() as f32, e[e.len() * 95 / 100], e[e.len() - 1])
    };
    let (mean, p95, worst) = stats(errors.iter().map(|e| e.0).collect());
    let (far, _, _) = stats(errors.iter().filter(|e| e.4 >= 3).map(|e| e.0).collect());
    let (mean_u, p95_u, worst_u) = stats(unreachable.iter().map(|e| e.0).collect());
    eprintln!(
        "{} reachable (s, a, g): |Q - gamma^d| mean {mean:.4}, 95th percentile {p95:.4}, worst \
         {worst:.4}, mean for goals 3+ steps away {far:.4}; {} unreachable: |Q| mean {mean_u:.4}, \
         95th percentile {p95_u:.4}, worst {worst_u:.4}",
        errors.len(),
        unreachable.len()
    );
    // The stated tolerances (measured: 0.011, 0.048, 0.10, 0.016; unreachable 0.043, 0.12, 0.44).
    assert!(mean < 0.03 && p95 < 0.08 && worst < 0.15, "reachable errors {mean} {p95} {worst}");
    assert!(far < 0.04, "goals beyond the window h = 2 rely on chaining: error {far}");
    assert!(mean_u < 0.06 && p95_u < 0.2, "unreachable goals: |Q| mean {mean_u}, p95 {p95_u}");
}

/// A line of 9 states, actions left/right; A = 0, B = 4, C = 8.
fn line() -> World {
    let next = (0..9usize).map(|s| vec![s.saturating_sub(1), (s + 1).min(8)]).collect();
    World { next, n_actions: 2 }
}

/// Paths A -> just past B (0..=5) and just before B -> C (3..=8): no path holds both A and C.
fn stitching_paths() -> Vec<Path> {
    let right = |from: usize, to: usize| Path {
        states: (from..=to).collect(),
        actions: vec![1; to - from],
    };
    vec![right(0, 5), right(3, 8)]
}

#[test]
fn goal_chaining_stitches_paths_that_relabelling_alone_cannot() {
    let world = line();
    let paths = stitching_paths();
    let gamma = 0.9;
    let (a, c, right) = (0, 8, 1);
    let mut results = Vec::new();
    for kind in [TargetKind::GoalChaining, TargetKind::InWindowOnly] {
        // The authors' dataset next action; h = 4, so no window from A ever contains C.
        let critic =
            train(&world, &paths, test_config(gamma, kind), NextActionSource::Dataset, 4, 1500);
        results.push((kind, q(&world, &critic, a, right, c), q(&world, &critic, a, right, 4)));
    }
    eprintln!("Q(A, right, C) and Q(A, right, B): {results:?}");
    let (_, chained, chained_b) = results[0];
    let (_, alone, alone_b) = results[1];
    // Both learn A -> B (in the window): gamma^3 = 0.729.
    for v in [chained_b, alone_b] {
        assert!((v - 0.729).abs() < 0.08, "Q(A, right, B) = {v}");
    }
    // Only chaining reaches C: the true value is gamma^7 = 0.478.
    assert!((chained - 0.478).abs() < 0.08, "with goal chaining Q(A, right, C) = {chained}");
    assert!(alone.abs() < 0.05, "with in-window relabelling alone Q(A, right, C) = {alone}");
}
