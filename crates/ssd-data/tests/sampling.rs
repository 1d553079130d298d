//! Properties of windows, goal relabelling and padding (Algorithm 1's data side), checked over
//! many seeds on stores whose observations encode where they come from.

use std::path::Path;

use rand::{RngExt, SeedableRng};
use ssd_data::{
    Batch, DiffusionGoals, EpisodeStore, GoalMap, NOT_IN_WINDOW, SamplerConfig, SamplerError,
    WindowMode, WindowSampler,
};

/// Observations `[episode, step in episode, row, 0]`, actions `[row, -row]`; goal = dims 0..2,
/// i.e. (episode, step): a goal tells which row it came from.
fn store(lengths: &[usize]) -> EpisodeStore {
    let (mut obs, mut act, mut episodes) = (Vec::new(), Vec::new(), Vec::new());
    let mut row = 0;
    for (e, &len) in lengths.iter().enumerate() {
        episodes.push(row..row + len);
        for s in 0..len {
            obs.extend([e as f32, s as f32, row as f32, 0.0]);
            act.extend([row as f32, -(row as f32)]);
            row += 1;
        }
    }
    EpisodeStore::new(4, 2, obs, act, episodes, GoalMap::maze2d(), Path::new("test")).unwrap()
}

fn random_lengths(seed: u64) -> Vec<usize> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..40).map(|_| rng.random_range(1..120)).collect()
}

fn config(horizon: usize, windows: WindowMode, pad: bool, seed: u64) -> SamplerConfig {
    SamplerConfig {
        horizon,
        batch_size: 128,
        in_window_prob: 0.5,
        pad_after_goal: pad,
        windows,
        seed,
        ..SamplerConfig::default()
    }
}

fn step(batch: &Batch, i: usize, s: usize) -> &[f32] {
    let start = (i * batch.steps + s) * 4;
    &batch.observations[start..start + 4]
}

#[test]
fn inside_windows_never_cross_episodes() {
    for seed in 0..20 {
        let st = store(&random_lengths(seed));
        let sampler = WindowSampler::new(&st, config(16, WindowMode::Inside, false, seed)).unwrap();
        for index in 0..10 {
            let batch = sampler.sample(index);
            for i in 0..batch.batch_size {
                let first = step(&batch, i, 0);
                assert_eq!(first[2] as usize, batch.start_rows[i]);
                for s in 0..batch.steps {
                    let o = step(&batch, i, s);
                    assert_eq!(
                        o[0], first[0],
                        "seed {seed}: window {i} crosses an episode at step {s}"
                    );
                    assert_eq!(o[2], first[2] + s as f32, "steps are consecutive rows");
                    let a = &batch.actions[(i * batch.steps + s) * 2..][..2];
                    assert_eq!(a, [o[2], -o[2]], "actions belong to their observations");
                }
            }
        }
    }
}

#[test]
fn every_inside_window_start_is_reachable() {
    // Episodes of 5 and 3 steps with h = 2: starts 0, 1, 2 and 5 (four windows).
    let st = store(&[5, 3]);
    let sampler = WindowSampler::new(&st, config(2, WindowMode::Inside, false, 1)).unwrap();
    assert_eq!(sampler.n_windows(), 4);
    let mut seen = std::collections::BTreeSet::new();
    for index in 0..20 {
        seen.extend(sampler.sample(index).start_rows);
    }
    assert_eq!(seen.into_iter().collect::<Vec<_>>(), vec![0, 1, 2, 5]);
}

#[test]
fn in_window_fraction_converges_to_one_half_and_k_is_uniform() {
    let st = store(&random_lengths(3));
    let h = 16;
    let sampler = WindowSampler::new(&st, config(h, WindowMode::Inside, true, 7)).unwrap();
    let (mut inside, mut total) = (0usize, 0usize);
    let mut counts = vec![0usize; h + 1];
    for index in 0..400 {
        for &k in &sampler.sample(index).goal_step {
            total += 1;
            if k != NOT_IN_WINDOW {
                inside += 1;
                counts[k as usize] += 1;
            }
        }
    }
    let frac = inside as f64 / total as f64;
    // 51,200 Bernoulli(0.5) draws: standard error 0.0022.
    assert!((frac - 0.5).abs() < 0.01, "in-window fraction {frac}");
    assert_eq!(counts[0], 0, "k starts at 1");
    let expected = inside as f64 / h as f64;
    for (k, &c) in counts.iter().enumerate().skip(1) {
        assert!((c as f64 - expected).abs() < 0.1 * expected, "k = {k}: {c} vs {expected}");
    }
}

#[test]
fn goals_come_from_the_right_rows() {
    let st = store(&random_lengths(5));
    let sampler = WindowSampler::new(&st, config(8, WindowMode::Inside, true, 2)).unwrap();
    for index in 0..50 {
        let batch = sampler.sample(index);
        for i in 0..batch.batch_size {
            let goal = &batch.goals[i * 2..i * 2 + 2];
            let first = step(&batch, i, 0);
            let k = batch.goal_step[i];
            if k == NOT_IN_WINDOW {
                // Not from this window: another episode, or a step outside t..=t+h.
                let same_episode = goal[0] == first[0];
                let within = goal[1] >= first[1] && goal[1] <= first[1] + 8.0;
                assert!(!(same_episode && within), "outside goal {goal:?} lies in the window");
            } else {
                assert_eq!(goal, [first[0], first[1] + k as f32], "g' = psi(s_(t+k))");
            }
        }
    }
}

#[test]
fn padding_after_the_goal_is_exact() {
    let st = store(&random_lengths(8));
    let sampler = WindowSampler::new(&st, config(12, WindowMode::Inside, true, 4)).unwrap();
    let mut padded = 0;
    for index in 0..30 {
        let batch = sampler.sample(index);
        for i in 0..batch.batch_size {
            let k = batch.goal_step[i];
            let t = batch.start_rows[i] as f32;
            for s in 0..batch.steps {
                let row =
                    if k != NOT_IN_WINDOW && s as i32 > k { t + k as f32 } else { t + s as f32 };
                assert_eq!(step(&batch, i, s)[2], row, "window {i} step {s} (k = {k})");
                assert_eq!(batch.actions[(i * batch.steps + s) * 2], row);
                padded += (row != t + s as f32) as usize;
            }
        }
    }
    assert!(padded > 0);
}

#[test]
fn end_padded_windows_repeat_the_last_step() {
    let st = store(&[3, 7]);
    let sampler = WindowSampler::new(&st, config(5, WindowMode::PadEnd, false, 9)).unwrap();
    assert_eq!(sampler.n_windows(), 10, "one window per step");
    let mut starts = std::collections::BTreeSet::new();
    for index in 0..20 {
        let batch = sampler.sample(index);
        for i in 0..batch.batch_size {
            let t = batch.start_rows[i];
            starts.insert(t);
            let end = if t < 3 { 3 } else { 10 };
            for s in 0..batch.steps {
                assert_eq!(step(&batch, i, s)[2] as usize, (t + s).min(end - 1));
            }
        }
    }
    assert_eq!(starts.len(), 10);
}

#[test]
fn batches_are_deterministic_and_independent_of_threads() {
    let st = store(&random_lengths(11));
    let sampler = WindowSampler::new(&st, config(16, WindowMode::Inside, true, 42)).unwrap();
    let a = sampler.sample(3);
    assert_eq!(a, sampler.sample(3));
    assert_ne!(a.start_rows, sampler.sample(4).start_rows);
    for threads in [2, 3, 8] {
        let mut b = Batch::default();
        sampler.sample_into_threads(3, &mut b, threads);
        assert_eq!(a, b, "{threads} threads");
    }
    let other_seed = WindowSampler::new(&st, config(16, WindowMode::Inside, true, 43)).unwrap();
    assert_ne!(a.start_rows, other_seed.sample(3).start_rows);
}

#[test]
fn too_short_episodes_are_a_clear_error() {
    let st = store(&[3, 4]);
    let err = WindowSampler::new(&st, config(10, WindowMode::Inside, true, 0)).unwrap_err();
    assert_eq!(err, SamplerError::NoWindows { needed: 11, horizon: 10, longest: 4 });
    assert!(err.to_string().contains("longest: 4"));
    let bad = SamplerConfig { in_window_prob: 1.5, ..config(2, WindowMode::Inside, true, 0) };
    assert!(matches!(WindowSampler::new(&st, bad), Err(SamplerError::Config(_))));
}

#[test]
fn overlapping_episodes_are_rejected() {
    let err = EpisodeStore::new(
        1,
        1,
        vec![0.0; 10],
        vec![0.0; 10],
        vec![0..5, 4..10],
        GoalMap { dims: vec![0] },
        Path::new("x.hdf5"),
    )
    .unwrap_err();
    assert!(err.to_string().contains("episodes"), "{err}");
}

#[test]
fn future_goals_lie_later_in_the_windows_episode() {
    use ssd_data::FutureGoal;
    // Goals are (episode, step in episode): a future goal has the window's episode and a step
    // after the window; an episode-end goal is its last step.
    let lengths = random_lengths(9);
    let st = store(&lengths);
    let h = 8;
    for (mode, p) in
        [(FutureGoal::Later, 1.0), (FutureGoal::EpisodeEnd, 1.0), (FutureGoal::Later, 0.5)]
    {
        let config = SamplerConfig {
            in_window_prob: 0.0,
            future_goal_prob: p,
            future_goal: mode,
            ..config(h, WindowMode::Inside, true, 4)
        };
        let sampler = WindowSampler::new(&st, config).unwrap();
        let (mut future, mut possible) = (0usize, 0usize);
        for index in 0..40 {
            let batch = sampler.sample(index);
            for i in 0..batch.batch_size {
                let first = step(&batch, i, 0);
                let (episode, t) = (first[0], first[1] as usize);
                let last = lengths[episode as usize] - 1;
                let (ge, gs) = (batch.goals[2 * i], batch.goals[2 * i + 1] as usize);
                assert_eq!(batch.goal_step[i], NOT_IN_WINDOW);
                if t + h >= last {
                    continue; // the window ends its episode: a dataset goal, as without the option
                }
                possible += 1;
                if ge == episode && gs > t + h {
                    future += 1;
                    if mode == FutureGoal::EpisodeEnd {
                        assert_eq!(gs, last, "the episode's end");
                    }
                }
            }
        }
        let frac = future as f64 / possible as f64;
        // A uniform dataset goal lands after the window in its own episode ~1/40 of the time.
        assert!((frac - p).abs() < 0.06, "{mode:?} {p}: {frac}");
    }
    let bad = SamplerConfig { future_goal_prob: -0.1, ..config(2, WindowMode::Inside, true, 0) };
    assert!(
        matches!(WindowSampler::new(&st, bad), Err(SamplerError::Config(m)) if m.contains("future_goal_prob"))
    );
}

#[test]
fn diffusion_batches_head_for_the_windows_end_the_episodes_end_or_a_step_between() {
    for windows in [WindowMode::Inside, WindowMode::PadEnd] {
        let lengths = random_lengths(11);
        let st = store(&lengths);
        let h = 16;
        let paper = config(h, windows, true, 5);
        let sampler = WindowSampler::new(&st, paper.clone()).unwrap();
        assert_eq!(sampler.sample_diffusion(3), sampler.sample(3), "the paper: the same batch");
        let diffuser = SamplerConfig { diffusion_goals: DiffusionGoals::Last, ..paper.clone() };
        let last = WindowSampler::new(&st, diffuser).unwrap().sample_diffusion(3);
        for i in 0..last.batch_size {
            let first = step(&last, i, 0);
            let (episode, t) = (first[0], first[1] as usize);
            let end = (t + h).min(lengths[episode as usize] - 1);
            let goal = (last.goals[2 * i], last.goals[2 * i + 1] as usize);
            assert_eq!(goal, (episode, end), "Diffuser's row {i}: the window's last step");
        }
        let ours =
            SamplerConfig { diffusion_goals: DiffusionGoals::InWindowAndDesired, ..paper.clone() };
        let mixed = WindowSampler::new(&st, ours).unwrap().sample_diffusion(3);
        let mut ks = std::collections::BTreeSet::new();
        for i in (0..mixed.batch_size).step_by(2) {
            let first = step(&mixed, i, 0);
            let (episode, t) = (first[0], first[1] as usize);
            let k = mixed.goal_step[i];
            assert!(k >= 1 && k as usize <= h, "row {i}: always in the window, k = {k}");
            let goal = (mixed.goals[2 * i], mixed.goals[2 * i + 1] as usize);
            assert_eq!(goal, (episode, t + k as usize), "row {i}: psi(s_(t+k))");
            assert_eq!(step(&mixed, i, h)[1] as usize, t + k as usize, "row {i}: PAD");
            ks.insert(k);
        }
        assert!(ks.len() > 3 && ks.iter().any(|&k| (k as usize) < h / 2), "k uniform: {ks:?}");
        for i in (1..mixed.batch_size).step_by(2) {
            let episode = step(&mixed, i, 0)[0];
            let goal = (mixed.goals[2 * i], mixed.goals[2 * i + 1] as usize);
            assert_eq!(
                goal,
                (episode, lengths[episode as usize] - 1),
                "row {i}: the episode's end"
            );
        }
        let authors = SamplerConfig { diffusion_goals: DiffusionGoals::LastAndDesired, ..paper };
        let sampler = WindowSampler::new(&st, authors).unwrap();
        let (a, b) = (sampler.sample_diffusion(3), sampler.sample_diffusion(3));
        assert_eq!(a, b, "a pure function of the index");
        assert_ne!(a.start_rows, sampler.sample(3).start_rows, "windows of its own");
        for i in 0..a.batch_size {
            let first = step(&a, i, 0);
            let (episode, t) = (first[0], first[1] as usize);
            let last = lengths[episode as usize] - 1;
            let goal = (a.goals[2 * i], a.goals[2 * i + 1] as usize);
            let k = a.goal_step[i];
            if i % 2 == 0 {
                assert_eq!(goal, (episode, (t + h).min(last)), "row {i}: the window's last step");
            } else {
                assert_eq!(goal, (episode, last), "row {i}: the episode's last step");
                let expected =
                    if last - t <= h && last > t { (last - t) as i32 } else { NOT_IN_WINDOW };
                if last > t {
                    assert_eq!(k, expected, "row {i}: where the goal lies");
                }
            }
            // Nothing after the goal: the last step is the goal's row, padded where needed.
            if k != NOT_IN_WINDOW {
                assert_eq!(step(&a, i, h)[1] as usize, t + k as usize, "row {i}: PAD");
            }
        }
    }
}

#[test]
fn recorded_desired_goals_are_the_goals_of_the_desired_half() {
    // Three Fetch episodes of 6 steps with commanded goals (10 + e, 20 + e, 30 + e).
    let (n, t) = (3, 6);
    let obs_dim = 25;
    let data = ssd_data::FetchDataset {
        n_episodes: n,
        obs_per_episode: t + 1,
        obs_dim,
        o: (0..n * (t + 1) * obs_dim).map(|i| (i % 7) as f32).collect(),
        ag: vec![0.0; n * (t + 1) * 3],
        g: (0..n)
            .flat_map(|e| (0..t).flat_map(move |_| [10.0, 20.0, 30.0].map(|v| v + e as f32)))
            .collect(),
        u: vec![0.1; n * t * 4],
    };
    let store =
        EpisodeStore::from_fetch(&data, None, GoalMap::fetch_object(), Path::new("test")).unwrap();
    assert_eq!(store.desired_goal(2), Some(&[12.0, 22.0, 32.0][..]));
    let config = SamplerConfig {
        horizon: 2,
        batch_size: 16,
        diffusion_goals: DiffusionGoals::LastAndDesired,
        ..SamplerConfig::default()
    };
    let sampler = WindowSampler::new(&store, config).unwrap();
    let batch = sampler.sample_diffusion(0);
    for i in (1..batch.batch_size).step_by(2) {
        let e = batch.start_rows[i] / t;
        let g = &batch.goals[3 * i..3 * i + 3];
        assert_eq!(g, store.desired_goal(e).unwrap(), "row {i}: its episode's commanded goal");
        assert_eq!(
            batch.goal_step[i], NOT_IN_WINDOW,
            "a commanded goal is not reached in the window"
        );
    }
}
