//! The scripted Fetch experts and the collector of GoFAR-style data: the experts' success rates,
//! the random policy's, determinism whatever the thread count, and exact replays of collected
//! episodes from their recorded start.
//!
//! Measured success rates (episodes of 49 actions, as in the datasets; `examples/
//! fetch_expert_rates.rs`, 1,000 episodes of each policy from master seed 1000): experts Reach
//! 1.000, Push 0.991, PickAndPlace 1.000, Slide 0.514 (0.3 without its per-episode planning);
//! the uniform random policy Reach 0.013, Push 0.051, PickAndPlace 0.029, Slide 0.006. (The
//! default 1M-transition files, seed 0, agree: experts 0.992, 1.000 and 0.527 over their 2,000
//! expert episodes; random 0.010, 0.060, 0.032 and 0.004.) The thresholds below sit well below
//! the expert rates and above the random ones for the episode counts used here: with 50
//! episodes a true rate of 0.99 falls under 0.9 with probability below 1e-3, with 20 episodes a
//! true rate of 0.5 falls under 0.2 with probability 1.3e-3, and with 30 episodes a true rate of
//! 0.05 rises above 0.2 with probability 1.3e-3. The episodes are seeded, so each test is
//! deterministic; the margins say how far a change of the scripts may move the rates.

use ssd_env::fetch::{
    DISTANCE_THRESHOLD, FetchCollectConfig, FetchEpisodes, FetchPolicy, collect_fetch,
    episode_seed, plan_slide_strike,
};
use ssd_env::{EnvError, FetchEnv, FetchExpert, FetchTask, GoalEnv};

/// `n` episodes of `task`, all by `policy`, from master seed `seed`.
fn collect(task: FetchTask, n: usize, policy: FetchPolicy, seed: u64) -> FetchEpisodes {
    let expert_fraction = if policy == FetchPolicy::Expert { 1.0 } else { 0.0 };
    let config = FetchCollectConfig {
        n_episodes: n,
        seed,
        expert_fraction,
        threads: 2,
        ..FetchCollectConfig::gofar(task)
    };
    collect_fetch(&config, |_| {}).expect("the Fetch models are installed (cargo xtask setup)")
}

#[test]
fn experts_succeed_at_their_measured_rates() {
    for (task, n, threshold) in [
        (FetchTask::Reach, 50, 0.95),
        (FetchTask::Push, 50, 0.9),
        (FetchTask::PickAndPlace, 50, 0.9),
        (FetchTask::Slide, 20, 0.2),
    ] {
        let episodes = collect(task, n, FetchPolicy::Expert, 7);
        let rate = episodes.success_rate(FetchPolicy::Expert).unwrap();
        assert!(rate >= threshold, "{task}: expert success {rate} < {threshold} over {n}");
        assert_eq!(episodes.success_rate(FetchPolicy::Random), None);
    }
}

#[test]
fn random_policies_rarely_succeed() {
    for task in FetchTask::ALL {
        let episodes = collect(task, 30, FetchPolicy::Random, 8);
        let rate = episodes.success_rate(FetchPolicy::Random).unwrap();
        assert!(rate <= 0.2, "{task}: random success {rate} over 30 episodes");
    }
}

/// Without the planner Slide's script works with its default aim and release; planning can only
/// do better on the same episodes (it tries the default first).
#[test]
fn slide_planning_beats_the_default_strike() {
    let mut env = FetchEnv::new(FetchTask::Slide).unwrap();
    let mut expert = FetchExpert::new(FetchTask::Slide);
    let (mut default_ok, mut planned_ok) = (0, 0);
    for episode in 0..10 {
        env.reset(episode_seed(3, episode));
        let object = env.object_pos().unwrap();
        let (xy, goal) = ([object[0], object[1]], env.target());
        let plan = plan_slide_strike(&mut env, xy, goal, 49).unwrap();
        assert!(plan.tries >= 1 && plan.tries <= 15);
        planned_ok += plan.success as usize;

        expert.reset();
        expert.set_slide_strike(Default::default());
        let mut obs = env.reset_to(Some(xy), goal).unwrap();
        for _ in 0..49 {
            obs = env.step(&expert.action(&obs, &goal)).unwrap().observation;
        }
        default_ok += env.is_success() as usize;
        if plan.tries == 1 {
            assert_eq!(env.is_success(), plan.success, "the plan's first try is the default");
        }
    }
    assert!(planned_ok >= default_ok, "planned {planned_ok}, default {default_ok}");
    assert!(planned_ok >= 2, "planned {planned_ok} of 10");

    let mut push = FetchEnv::new(FetchTask::Push).unwrap();
    push.reset(0);
    let goal = push.target();
    let err = plan_slide_strike(&mut push, [1.3, 0.7], goal, 49).unwrap_err();
    assert!(matches!(err, EnvError::WrongTask { .. }), "{err}");
}

#[test]
fn collection_is_deterministic_and_does_not_depend_on_threads() {
    let config = |seed, threads| FetchCollectConfig {
        n_episodes: 12,
        seed,
        expert_fraction: 0.25,
        threads,
        ..FetchCollectConfig::gofar(FetchTask::Push)
    };
    let one = collect_fetch(&config(5, 1), |_| {}).unwrap();
    let three = collect_fetch(&config(5, 3), |_| {}).unwrap();
    assert_eq!(one, three);
    let other = collect_fetch(&config(6, 2), |_| {}).unwrap();
    assert_ne!(one.o, other.o);

    // GoFAR's layout: 50 observations and 49 actions per episode; 9 random, then 3 expert.
    let (n, t) = (12, 50);
    assert_eq!((one.n_episodes(), one.obs_per_episode, one.obs_dim()), (n, t, 25));
    assert_eq!(one.o.len(), n * t * 25);
    assert_eq!(
        (one.ag.len(), one.g.len(), one.u.len()),
        (n * t * 3, n * (t - 1) * 3, n * (t - 1) * 4)
    );
    assert_eq!(one.policies[8], FetchPolicy::Random);
    assert_eq!(one.policies[9..], [FetchPolicy::Expert; 3]);
    assert!(one.u.iter().all(|a| (-1.0..=1.0).contains(a)));
    for ep in 0..n {
        let g = &one.g[ep * (t - 1) * 3..(ep + 1) * (t - 1) * 3];
        assert!(g.chunks(3).all(|step| step == &g[..3]), "episode {ep}: the goal is constant");
        // The achieved goal is the object's position, observation dims 3..6.
        for s in 0..t {
            assert_eq!(
                &one.o[(ep * t + s) * 25 + 3..(ep * t + s) * 25 + 6],
                &one.ag[(ep * t + s) * 3..(ep * t + s + 1) * 3]
            );
        }
        let last = &one.ag[(ep * t + t - 1) * 3..(ep * t + t) * 3];
        let d = last.iter().zip(&g[..3]).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>();
        assert_eq!(one.successes[ep], d.sqrt() < DISTANCE_THRESHOLD, "episode {ep}");
    }
}

#[test]
fn expert_noise_moves_only_the_expert_episodes_actions() {
    let config = |noise| FetchCollectConfig {
        n_episodes: 4,
        expert_fraction: 0.5,
        expert_noise: noise,
        threads: 2,
        ..FetchCollectConfig::gofar(FetchTask::Push)
    };
    let plain = collect_fetch(&config(0.0), |_| {}).unwrap();
    let noisy = collect_fetch(&config(0.2), |_| {}).unwrap();
    let actions = (plain.obs_per_episode - 1) * 4;
    let (random, expert) = (2 * actions, 4 * actions);
    assert_eq!(plain.u[..random], noisy.u[..random], "random episodes unchanged");
    let moved = (random..expert).filter(|&i| plain.u[i] != noisy.u[i]).count();
    assert!(
        moved > (expert - random) * 9 / 10,
        "{moved} of {} expert actions moved",
        expert - random
    );
    assert!(noisy.u.iter().all(|a| (-1.0..=1.0).contains(a)), "clipped to the bounds");
    // The scripted expert stands exactly still at the goal; with noise it never does.
    let still = |u: &[f32]| u[random..].chunks(4).filter(|a| a.iter().all(|v| *v == 0.0)).count();
    assert_eq!(still(&noisy.u), 0);
    let err = collect_fetch(&config(-0.1), |_| {}).unwrap_err().to_string();
    assert!(err.contains("action noise must be finite and >= 0"), "{err}");
}

/// What `ssd data verify` relies on: an episode restarted from its recorded object position and
/// goal and driven by its recorded actions gives its recorded observations, bit for bit.
#[test]
fn collected_episodes_replay_exactly_from_their_recorded_start() {
    for task in FetchTask::ALL {
        let config = FetchCollectConfig {
            n_episodes: 2,
            seed: 11,
            expert_fraction: 0.5,
            threads: 1,
            ..FetchCollectConfig::gofar(task)
        };
        let data = collect_fetch(&config, |_| {}).unwrap();
        let (t, d) = (data.obs_per_episode, data.obs_dim());
        let mut env = FetchEnv::new(task).unwrap();
        for ep in 0..2 {
            let obs = |s: usize| &data.o[(ep * t + s) * d..(ep * t + s + 1) * d];
            let xy = task.has_object().then(|| [obs(0)[3] as f64, obs(0)[4] as f64]);
            let g = &data.g[ep * (t - 1) * 3..ep * (t - 1) * 3 + 3];
            let goal = [g[0] as f64, g[1] as f64, g[2] as f64];
            let first = env.reset_to(xy, goal).unwrap();
            assert_eq!(first.iter().map(|&v| v as f32).collect::<Vec<_>>(), obs(0));
            for s in 1..t {
                let u = &data.u[(ep * (t - 1) + s - 1) * 4..(ep * (t - 1) + s) * 4];
                let action: Vec<f64> = u.iter().map(|&a| a as f64).collect();
                let replayed = env.step(&action).unwrap().observation;
                let replayed: Vec<f32> = replayed.iter().map(|&v| v as f32).collect();
                assert_eq!(replayed, obs(s), "{task} episode {ep} observation {s}");
            }
            assert_eq!(env.is_success(), data.successes[ep]);
        }
    }
}

#[test]
fn reset_to_checks_its_inputs() {
    let mut reach = FetchEnv::new(FetchTask::Reach).unwrap();
    let first = reach.reset(4);
    let goal = reach.target();
    reach.step(&[1.0, 0.0, 0.0, 0.0]).unwrap();
    assert_eq!(reach.reset_to(None, goal).unwrap(), first);
    assert_eq!(reach.target(), goal);
    assert!(matches!(reach.reset_to(Some([1.3, 0.7]), goal), Err(EnvError::ResetMismatch { .. })));

    let mut push = FetchEnv::new(FetchTask::Push).unwrap();
    let err = push.reset_to(None, goal).unwrap_err();
    assert!(
        err.to_string().contains("fetch-push") && err.to_string().contains("has an object"),
        "{err}"
    );
    assert!(matches!(push.reset_to(Some([f64::NAN, 0.7]), goal), Err(EnvError::NonFinite { .. })));
    assert!(matches!(
        push.reset_to(Some([1.3, 0.7]), [0.0, f64::INFINITY, 0.0]),
        Err(EnvError::NonFinite { .. })
    ));
    // The object goes where it is told, at its resting height.
    push.reset_to(Some([1.31, 0.72]), goal).unwrap();
    let object = push.object_pos().unwrap();
    assert_eq!([object[0], object[1]], [1.31, 0.72]);
}

#[test]
fn the_paper_mix_and_bad_settings() {
    let push = FetchCollectConfig::gofar(FetchTask::Push);
    assert_eq!((push.n_episodes, push.obs_per_episode, push.n_expert()), (20_000, 50, 2_000));
    assert_eq!(push.policy(17_999), FetchPolicy::Random);
    assert_eq!(push.policy(18_000), FetchPolicy::Expert);
    let reach = FetchCollectConfig::gofar(FetchTask::Reach);
    assert_eq!(reach.n_expert(), 0);
    assert_eq!(reach.policy(19_999), FetchPolicy::Random);

    for bad in [
        FetchCollectConfig { n_episodes: 0, ..push.clone() },
        FetchCollectConfig { obs_per_episode: 1, ..push.clone() },
        FetchCollectConfig { obs_per_episode: 52, ..push.clone() },
        FetchCollectConfig { expert_fraction: 1.5, ..push.clone() },
        FetchCollectConfig { expert_fraction: f64::NAN, ..push.clone() },
        FetchCollectConfig { threads: 0, ..push.clone() },
    ] {
        let err = collect_fetch(&bad, |_| panic!("nothing is collected")).unwrap_err();
        assert!(matches!(err, EnvError::Config { .. }), "{err}");
    }

    // Progress counts every episode once, up to the total.
    let small = FetchCollectConfig { n_episodes: 5, threads: 2, ..reach };
    let calls = std::sync::Mutex::new(Vec::new());
    collect_fetch(&small, |k| calls.lock().unwrap().push(k)).unwrap();
    let mut calls = calls.into_inner().unwrap();
    calls.sort();
    assert_eq!(calls, [1, 2, 3, 4, 5]);

    // Episode seeds are random access and distinct.
    assert_eq!(episode_seed(0, 7), episode_seed(0, 7));
    assert_ne!(episode_seed(0, 7), episode_seed(0, 8));
    assert_ne!(episode_seed(0, 7), episode_seed(1, 7));
}
