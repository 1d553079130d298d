//! The Fetch methods on synthetic data whose actions move a point toward later positions: each
//! must learn to act toward a goal, and the sampler's rewards and settings' checks must hold.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ssd_baselines::checkpoint::FetchCheckpoints;
use ssd_baselines::her::HerSampler;
use ssd_baselines::train::{train_fetch, train_fetch_with};
use ssd_baselines::{AmChaining, FetchConfig, FetchMethod, WgcslAdvantage};
use ssd_data::FetchDataset;

const T: usize = 10;
const OD: usize = 10;

/// Episodes of a point (observation dims 0..3, the achieved goal) moving by `0.05 a` per step:
/// half of them in one random direction `a`, half by a new random `a` every step (so that a
/// critic sees actions away from a goal too); the commanded goal is where the episode ends.
fn straight_lines(n: usize, seed: u64) -> FetchDataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut o, mut ag, mut g, mut u) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for ep in 0..n {
        let mut p: [f32; 3] = std::array::from_fn(|_| rng.random_range(-0.5..0.5));
        let mut a: [f32; 3] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
        for t in 0..T {
            o.extend(p);
            o.extend([0.0; OD - 3]);
            ag.extend(p);
            if t + 1 < T {
                if ep % 2 == 1 {
                    a = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
                }
                u.extend([a[0], a[1], a[2], 0.0]);
                (0..3).for_each(|j| p[j] += 0.05 * a[j]);
            }
        }
        (0..T - 1).for_each(|_| g.extend(p));
    }
    FetchDataset { n_episodes: n, obs_per_episode: T, obs_dim: OD, o, ag, g, u }
}

/// Mean cosine between the policy's movement and the direction from a point to its goal.
fn alignment(config: FetchConfig) -> f32 {
    let data = straight_lines(256, 1);
    let config = FetchConfig { batch_size: 128, hidden: vec![64, 64], ..config };
    let device = ssd_model::BackendKind::Flex.device().unwrap();
    let policy = train_fetch(&data, &config, &device, |_, loss| assert!(loss.is_finite())).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let (mut obs, mut goals, mut dirs) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..100 {
        let p: [f32; 3] = std::array::from_fn(|_| rng.random_range(-0.4..0.4));
        let d: [f32; 3] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
        obs.extend(p);
        obs.extend([0.0; OD - 3]);
        goals.extend((0..3).map(|j| p[j] + 0.2 * d[j]));
        dirs.push(d);
    }
    let actions = policy.act(&obs, &goals);
    let cos = |a: &[f32], d: &[f32; 3]| {
        let dot: f32 = (0..3).map(|j| a[j] * d[j]).sum();
        let norm = |v: &[f32]| v[..3].iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-6);
        dot / (norm(a) * norm(d))
    };
    actions.chunks(4).zip(&dirs).map(|(a, d)| cos(a, d)).sum::<f32>() / dirs.len() as f32
}

#[test]
fn the_weighted_regressions_learn_to_move_toward_the_goal() {
    for method in [FetchMethod::Gcsl, FetchMethod::Wgcsl, FetchMethod::Gofar] {
        let cos = alignment(FetchConfig { updates: 400, ..FetchConfig::of(method) });
        assert!(cos > 0.8, "{method}: mean cosine to the goal's direction {cos}");
    }
    // WGCSL with the advantage of GoFAR's code now (the default is the TD error, its code when
    // its paper was published).
    let policy =
        FetchConfig { advantage: WgcslAdvantage::Policy, ..FetchConfig::of(FetchMethod::Wgcsl) };
    let cos = alignment(FetchConfig { updates: 400, ..policy });
    assert!(cos > 0.8, "WGCSL (the policy's advantage): mean cosine to the goal's direction {cos}");
    // GoFAR with its weights capped (ours, a diagnostic) learns as well ...
    let capped = FetchConfig { gofar_weight_cap: Some(1.0), ..FetchConfig::of(FetchMethod::Gofar) };
    let cos = alignment(FetchConfig { updates: 400, ..capped });
    assert!(cos > 0.8, "GoFAR, weights capped at 1: mean cosine to the goal's direction {cos}");
    // ... and the cap bounds the weights: the first actor loss, `mean(w (pi - a)^2)` with
    // `(pi - a)^2 <= 4`, is at most four times a tiny cap, where uncapped (`w ~ 1` at the
    // start) it is the regression's error.
    let data = straight_lines(16, 2);
    let device = ssd_model::BackendKind::Flex.device().unwrap();
    let first_loss = |cap: Option<f64>| {
        let config = FetchConfig {
            updates: 1,
            gofar_weight_cap: cap,
            ..FetchConfig::of(FetchMethod::Gofar)
        };
        let mut loss = f32::NAN;
        train_fetch(&data, &config, &device, |_, l| loss = l).unwrap();
        loss
    };
    let (tiny, none) = (first_loss(Some(1e-6)), first_loss(None));
    assert!(tiny <= 4e-6 && none > 1e-3, "first actor loss capped {tiny}, uncapped {none}");
}

#[test]
fn adams_epsilon_is_the_settings() {
    // Adam's step is `lr m / (sqrt(v) + eps)`: an epsilon far above the gradients' size damps
    // it, so 30 updates of GCSL lower its loss far less than with burn's default (1e-5).
    let data = straight_lines(64, 6);
    let device = ssd_model::BackendKind::Flex.device().unwrap();
    let drop = |adam_epsilon: Option<f64>| {
        let config = FetchConfig {
            updates: 30,
            batch_size: 64,
            hidden: vec![32],
            adam_epsilon,
            ..FetchConfig::of(FetchMethod::Gcsl)
        };
        let mut losses = Vec::new();
        train_fetch(&data, &config, &device, |_, l| losses.push(l)).unwrap();
        losses[0] - losses[losses.len() - 1]
    };
    let (default, damped) = (drop(None), drop(Some(0.9)));
    assert!(default > 0.0 && damped < 0.5 * default, "loss drop {default} against {damped}");
    assert_eq!(drop(Some(1e-5)), default, "None is burn's 1e-5");
}

#[test]
fn the_actor_critics_learn_to_move_toward_the_goal() {
    // Slower than the regressions: the actor follows a critic that must learn first. AM with
    // its default, goal chaining alone (GoFAR's conservative term, linear in Q at random
    // actions, swamps this toy's critic, whose data actions are as random as the term's).
    let ddpg = FetchConfig { updates: 2000, ..FetchConfig::of(FetchMethod::Ddpg) };
    let am = FetchConfig { method: FetchMethod::Am, ..ddpg.clone() };
    assert_eq!(FetchConfig::of(FetchMethod::Am).conservative_weight, 0.0);
    for config in [ddpg, am] {
        let method = config.method;
        let cos = alignment(config);
        assert!(cos > 0.5, "{method}: mean cosine to the goal's direction {cos}");
    }
}

#[test]
fn rewards_are_zero_where_the_next_achieved_goal_is_within_the_threshold() {
    let mut data = straight_lines(8, 3);
    // Even episodes command the next achieved goal at every step (reward 0), odd ones their
    // last position (reward -1 but at the last step).
    for ep in (0..8).step_by(2) {
        for t in 0..T - 1 {
            let next = data.ag[(ep * T + t + 1) * 3..][..3].to_vec();
            data.g[(ep * (T - 1) + t) * 3..][..3].copy_from_slice(&next);
        }
    }
    let mut sampler = HerSampler::new(&data, 0.0, 0).unwrap();
    let batch = sampler.sample(200);
    assert!(batch.rewards.contains(&0.0) && batch.rewards.contains(&-1.0));
    for i in 0..200 {
        let o_next = &batch.next_obs[i * OD..][..3];
        let g = &batch.goals[i * 3..][..3];
        let dist = (0..3).map(|j| (o_next[j] - g[j]).powi(2)).sum::<f32>().sqrt();
        assert_eq!(batch.rewards[i], if dist > 0.05 { -1.0 } else { 0.0 }, "row {i}: {dist}");
        assert_eq!(batch.offsets[i], 0);
    }
    // All relabelled: the goal is a later achieved goal, `offset` steps after the next one.
    let mut sampler = HerSampler::new(&data, 1.0, 0).unwrap();
    let batch = sampler.sample(200);
    assert!(batch.offsets.iter().all(|d| *d < T - 1) && batch.offsets.iter().any(|d| *d > 0));
    for i in (0..200).filter(|i| batch.offsets[*i] == 0) {
        assert_eq!(batch.rewards[i], 0.0, "row {i}: the goal is the next achieved goal");
    }
    // Actionable Models' chaining: the second half's goals permuted among themselves, their
    // rewards recomputed; the first half untouched.
    let mut chained = batch.clone();
    chained.chain_goals(&mut ChaCha8Rng::seed_from_u64(4));
    assert_eq!(chained.goals[..300], batch.goals[..300]);
    assert_ne!(chained.goals[300..], batch.goals[300..]);
    let (mut a, mut b) = (chained.goals[300..].to_vec(), batch.goals[300..].to_vec());
    a.sort_by(f32::total_cmp);
    b.sort_by(f32::total_cmp);
    assert_eq!(a, b, "a permutation");
    assert_eq!(chained.unchained_goals.as_ref(), Some(&batch.goals), "the goals before are kept");
    for i in 100..200 {
        let ag = &chained.next_achieved[i * 3..][..3];
        let reward = ssd_baselines::her::reward(ag, &chained.goals[i * 3..][..3]);
        assert_eq!(chained.rewards[i], reward, "row {i}");
    }
}

#[test]
fn settings_out_of_range_and_unknown_methods_are_clear_errors() {
    let data = straight_lines(4, 0);
    let device = ssd_model::BackendKind::Flex.device().unwrap();
    let bad = [
        FetchConfig { gamma: 1.0, ..FetchConfig::of(FetchMethod::Wgcsl) },
        FetchConfig { updates: 0, ..FetchConfig::of(FetchMethod::Gcsl) },
        FetchConfig { keep_obs_dims: Some(11), ..FetchConfig::of(FetchMethod::Ddpg) },
        FetchConfig { conservative_weight: -1.0, ..FetchConfig::of(FetchMethod::Am) },
        FetchConfig { gofar_weight_cap: Some(0.0), ..FetchConfig::of(FetchMethod::Gofar) },
        FetchConfig { adam_epsilon: Some(0.0), ..FetchConfig::of(FetchMethod::Gcsl) },
    ];
    let says = [
        "gamma must be in (0, 1)",
        "updates",
        "1..=10",
        "conservative_weight must be >= 0",
        "gofar_weight_cap must be > 0",
        "adam_epsilon must be in (0, 1)",
    ];
    for (config, says) in bad.iter().zip(says) {
        let err = train_fetch(&data, config, &device, |_, _| {}).unwrap_err().to_string();
        assert!(err.contains(says) && err.starts_with(config.method.name()), "{err}");
    }
    let err = "gofar2".parse::<FetchMethod>().unwrap_err().to_string();
    assert!(err.contains("gcsl, wgcsl, gofar, am, ddpg"), "{err}");
    assert_eq!("wgcsl".parse::<FetchMethod>().unwrap(), FetchMethod::Wgcsl);
    assert_eq!("gofar-code".parse::<AmChaining>().unwrap(), AmChaining::GofarCode);
    let err = "gofar".parse::<AmChaining>().unwrap_err().to_string();
    assert!(err.contains("method, gofar-code"), "{err}");
}

#[test]
fn a_resumed_run_goes_on_bit_for_bit_and_a_finished_one_is_not_trained_again() {
    let data = straight_lines(64, 5);
    let device = ssd_model::BackendKind::Flex.device().unwrap();
    let root = std::env::temp_dir().join(format!("ssd-baselines-resume-{}", std::process::id()));
    let (obs, goals) = (vec![0.1; 3 * OD], vec![0.3, -0.2, 0.1, 0.0, 0.2, -0.1, 0.4, 0.4, 0.0]);
    // GoFAR (its discriminator's cycles and stream), AM (its chaining stream and critic), and
    // GoFAR with PyTorch's Adam epsilon (the resumed optimisers must take it up again).
    let small = |method| FetchConfig {
        updates: 45,
        batch_size: 16,
        hidden: vec![16],
        ..FetchConfig::of(method)
    };
    let eps = FetchConfig { adam_epsilon: Some(1e-8), ..small(FetchMethod::Gofar) };
    for (case, config) in
        [small(FetchMethod::Gofar), small(FetchMethod::Am), eps].iter().enumerate()
    {
        let (method, config) = (config.method, config.clone());
        let at = |name: &str| FetchCheckpoints {
            dir: root.join(format!("{case}-{method}-{name}")),
            every: 10,
        };
        let whole =
            train_fetch_with(&data, &config, &device, Some(&at("whole")), |_, _| {}).unwrap();
        // 25 updates (mid-way through GoFAR's second cycle of 20), then on to 45.
        let short = FetchConfig { updates: 25, ..config.clone() };
        train_fetch_with(&data, &short, &device, Some(&at("cut")), |_, _| {}).unwrap();
        // A writer killed between its two renames left its last checkpoint aside: still found.
        let cut = at("cut").dir;
        std::fs::rename(cut.join("checkpoint"), cut.join(".checkpoint-old")).unwrap();
        let mut seen = Vec::new();
        let resumed =
            train_fetch_with(&data, &config, &device, Some(&at("cut")), |u, _| seen.push(u))
                .unwrap();
        assert_eq!((resumed.resumed_from, seen.first(), seen.len()), (25, Some(&26), 20));
        let act = |p: &ssd_baselines::policy::GoalPolicy| p.act(&obs, &goals);
        assert_eq!(act(&resumed.policy), act(&whole.policy), "{method}: resumed != whole");
        assert_eq!(resumed.policy.obs, whole.policy.obs, "{method}: the normalisers");
        assert_eq!(resumed.final_loss, whole.final_loss, "{method}: the last loss");
        // Finished: the policy comes back without an update.
        let again = train_fetch_with(&data, &config, &device, Some(&at("cut")), |u, _| {
            panic!("{method} trained again at update {u}")
        })
        .unwrap();
        assert_eq!(act(&again.policy), act(&whole.policy));
        // Other settings, or a folder another writer holds: clear errors, nothing trained.
        let other = FetchConfig { actor_lr: 1e-4, ..config.clone() };
        let err = train_fetch_with(&data, &other, &device, Some(&at("cut")), |_, _| {})
            .unwrap_err()
            .to_string();
        assert!(err.contains("written with other settings"), "{err}");
        let _held = at("cut").lock().unwrap();
        let err = train_fetch_with(&data, &config, &device, Some(&at("cut")), |_, _| {})
            .unwrap_err()
            .to_string();
        assert!(err.contains("being written by another process"), "{err}");
    }
    std::fs::remove_dir_all(&root).unwrap();
}
