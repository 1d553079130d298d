//! Behaviour of the Condition-Prompted-Unet and the DDPM: shapes, gradients, overfitting,
//! inpainting, seeding, prompt wiring and checkpoints. Each case runs on the CPU backends.

use std::collections::BTreeMap;

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::Gradients;
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use ssd_model::{
    BackendKind, ClassifierGuide, ConditionPromptedUnet, Conditions, Diffusion, DiffusionConfig,
    Guidance, ModelError, Prediction, Prompts, TrajectoryShape, UnetPreset, checkpoint,
    reinitialize,
};

const CPU: [BackendKind; 2] = [BackendKind::Flex, BackendKind::Ndarray];

fn maze_shape(horizon: usize) -> TrajectoryShape {
    TrajectoryShape { obs_dim: 4, action_dim: 2, goal_dim: 2, horizon }
}

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn values(t: Tensor<3>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

/// A deterministic batch: trajectories in [-1, 1] and conditions taken from them.
fn batch(shape: &TrajectoryShape, batch: usize, device: &Device) -> (Tensor<3>, Conditions) {
    let (t, d) = (shape.tokens(), shape.token_dim());
    let data: Vec<f32> =
        (0..batch * t * d).map(|i| ((i * 7919) % 200) as f32 / 100.0 - 1.0).collect();
    let x0 = Tensor::<3>::from_data(TensorData::new(data, [batch, t, d]), device);
    let state = x0.clone().narrow(1, 0, 1).narrow(2, 0, shape.obs_dim).squeeze_dim::<2>(1);
    let goal = x0.clone().narrow(1, t - 1, 1).narrow(2, 0, shape.goal_dim).squeeze_dim::<2>(1);
    let value = Tensor::<2>::from_data(
        TensorData::new((0..batch).map(|i| 0.1 * i as f32).collect::<Vec<_>>(), [batch, 1]),
        device,
    );
    (x0, Conditions { state, goal, value })
}

fn forward(model: &ConditionPromptedUnet, x: Tensor<3>, c: &Conditions, step: f32) -> Tensor<3> {
    let b = x.dims()[0];
    let steps = Tensor::<1>::from_data(TensorData::new(vec![step; b], [b]), &x.device());
    model.forward(x, steps, c.goal.clone(), c.value.clone())
}

#[test]
fn every_preset_maps_trajectories_to_noise_of_the_same_shape() {
    let device = BackendKind::Flex.device().unwrap();
    for preset in UnetPreset::ALL {
        // The paper's Maze2D horizon (65 tokens, padded inside) and Fetch's (17 tokens).
        for shape in [
            maze_shape(64),
            TrajectoryShape { obs_dim: 25, action_dim: 4, goal_dim: 3, horizon: 16 },
        ] {
            let model = preset.config().init(&shape, &device).unwrap();
            let (x, c) = batch(&shape, 2, &device);
            let out = forward(&model, x, &c, 3.0);
            assert_eq!(out.dims(), [2, shape.tokens(), shape.token_dim()], "{preset:?} {shape:?}");
            assert!(values(out).iter().all(|v| v.is_finite()), "{preset:?}");
        }
    }
}

#[test]
fn the_paper_preset_is_close_to_the_authors_size() {
    let device = BackendKind::Flex.device().unwrap();
    let model = UnetPreset::Paper.config().init(&maze_shape(64), &device).unwrap();
    let n = model.num_params();
    // The authors' network runs ~45M parameters on its forward path.
    assert!((20_000_000..80_000_000).contains(&n), "{n} parameters");
}

/// Collects, for every float parameter, the norm of its gradient (None when it has none).
struct GradNorms<'a> {
    grads: &'a Gradients,
    norms: Vec<Option<f32>>,
}

impl ModuleVisitor for GradNorms<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let norm = param
            .val()
            .grad(self.grads)
            .map(|g| g.powi_scalar(2).sum().sqrt().into_scalar::<f32>());
        self.norms.push(norm);
    }
}

#[test]
fn gradients_reach_every_parameter() {
    for backend in CPU {
        let device = backend.device().unwrap().autodiff();
        let shape = maze_shape(8);
        let model = UnetPreset::Tiny.config().init(&shape, &device).unwrap();
        let diffusion = Diffusion::new(DiffusionConfig::default(), shape).unwrap();
        let (x0, c) = batch(&shape, 4, &device);
        let loss = diffusion.loss(&model, x0, &c, &mut rng(1)).unwrap();
        let grads = loss.backward();
        let mut visitor = GradNorms { grads: &grads, norms: Vec::new() };
        model.visit(&mut visitor);
        assert!(visitor.norms.len() > 30, "{} parameters", visitor.norms.len());
        for (i, norm) in visitor.norms.iter().enumerate() {
            let norm = norm.unwrap_or_else(|| panic!("{backend}: parameter {i} has no gradient"));
            assert!(
                norm > 0.0 && norm.is_finite(),
                "{backend}: parameter {i} gradient norm {norm}"
            );
        }
    }
}

/// Every parameter's gradient in `grads`, flattened in the module's order.
struct FlatGrads<'a> {
    grads: &'a GradientsParams,
    values: Vec<f32>,
}

impl ModuleVisitor for FlatGrads<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let g = self.grads.get::<D>(param.id).expect("every parameter has a gradient");
        self.values.extend(g.into_data().try_to_vec::<f32>().unwrap());
    }
}

fn flat(model: &ConditionPromptedUnet, grads: &GradientsParams) -> Vec<f32> {
    let mut v = FlatGrads { grads, values: Vec::new() };
    model.visit(&mut v);
    v.values
}

#[test]
fn data_parallel_shards_give_the_whole_batchs_loss_and_gradients() {
    let device = BackendKind::Flex.device().unwrap().autodiff();
    let shape = maze_shape(8);
    let model = reinitialize(UnetPreset::Tiny.config().init(&shape, &device).unwrap(), 5);
    let diffusion = Diffusion::new(DiffusionConfig::default(), shape).unwrap();
    // 7 rows: the shards are uneven (3 + 4, 2 + 2 + 3).
    let (x0, c) = batch(&shape, 7, &device);
    let loss = diffusion.loss(&model, x0.clone(), &c, &mut rng(3)).unwrap();
    let value = loss.clone().into_scalar::<f32>();
    let grads = flat(&model, &GradientsParams::from_grads(loss.backward(), &model));
    let scale = grads.iter().fold(0f32, |m, g| m.max(g.abs()));
    assert!(scale > 0.0);

    // One shard is the ordinary pass, bit for bit.
    let (v1, g1) = diffusion.loss_and_grads(&model, x0.clone(), &c, &mut rng(3), 1).unwrap();
    assert_eq!((v1, flat(&model, &g1)), (value, grads.clone()));
    for shards in [2, 3] {
        let (v, g) = diffusion.loss_and_grads(&model, x0.clone(), &c, &mut rng(3), shards).unwrap();
        assert!((v - value).abs() <= 1e-5 * value.abs(), "{shards} shards: loss {v} vs {value}");
        let g = flat(&model, &g);
        assert_eq!(g.len(), grads.len());
        let worst = g.iter().zip(&grads).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(worst <= 1e-4 * scale, "{shards} shards: gradient off by {worst} (scale {scale})");
    }
    // More shards than rows: one row each.
    assert!(diffusion.loss_and_grads(&model, x0, &c, &mut rng(3), 64).is_ok());
}

#[test]
fn sliced_sampling_gives_one_calls_plans() {
    let device = BackendKind::Flex.device().unwrap();
    let shape = maze_shape(8);
    let model = reinitialize(UnetPreset::Tiny.config().init(&shape, &device).unwrap(), 4);
    let config = DiffusionConfig { n_timesteps: 6, ..Default::default() };
    let diffusion = Diffusion::new(config, shape).unwrap();
    let (_, c) = batch(&shape, 5, &device);
    let whole = values(diffusion.sample(&model, &c, &mut rng(9)).unwrap());
    for slices in [1, 2, 3, 16] {
        let sliced = values(diffusion.sample_sliced(&model, &c, &mut rng(9), slices).unwrap());
        assert_eq!(sliced.len(), whole.len());
        let worst = sliced.iter().zip(&whole).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(worst <= 1e-5, "{slices} slices: plans differ by {worst}");
    }
}

#[test]
fn overfitting_one_batch_drives_the_loss_down_by_ninety_percent() {
    // Both regression targets: the noise (the paper) and the clean sample (Diffuser's Maze2D).
    for prediction in [Prediction::Epsilon, Prediction::Sample] {
        let device = BackendKind::Flex.device().unwrap().autodiff();
        let shape = maze_shape(8);
        let mut model = reinitialize(UnetPreset::Tiny.config().init(&shape, &device).unwrap(), 3);
        let config = DiffusionConfig { prediction, ..Default::default() };
        let diffusion = Diffusion::new(config, shape).unwrap();
        let (x0, c) = batch(&shape, 8, &device);
        let mut optim = AdamConfig::new().init();
        let mut losses = Vec::new();
        for _ in 0..300 {
            // The same diffusion steps and noise every time: one batch, to be memorised.
            let loss = diffusion.loss(&model, x0.clone(), &c, &mut rng(7)).unwrap();
            losses.push(loss.clone().into_scalar::<f32>());
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(3e-3, model, grads);
        }
        let (first, last) = (losses[0], *losses.last().unwrap());
        assert!(last < 0.1 * first, "{prediction:?}: loss {first} -> {last}");
    }
}

#[test]
fn sampled_plans_hold_the_conditions_exactly() {
    for backend in CPU {
        let device = backend.device().unwrap();
        let shape = maze_shape(8);
        let model = UnetPreset::Tiny.config().init(&shape, &device).unwrap();
        let config =
            DiffusionConfig { goal_inpaint_offset: Some(0), n_timesteps: 10, ..Default::default() };
        let diffusion = Diffusion::new(config, shape).unwrap();
        let (_, c) = batch(&shape, 5, &device);
        let plans = diffusion.sample(&model, &c, &mut rng(2)).unwrap();
        assert_eq!(plans.dims(), [5, 9, 6]);

        let first = plans.clone().narrow(1, 0, 1).narrow(2, 0, 4).squeeze_dim::<2>(1);
        let last = plans.clone().narrow(1, 8, 1).narrow(2, 0, 2).squeeze_dim::<2>(1);
        let vec2 = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(vec2(first), vec2(c.state.clone()), "{backend}: first state");
        assert_eq!(vec2(last), vec2(c.goal.clone()), "{backend}: goal at the last token");
        // The free entries are clipped samples, not copies of anything.
        let all = values(plans);
        assert!(all.iter().all(|v| v.is_finite() && v.abs() <= 1.0 + 1e-5), "{backend}");
    }
}

#[test]
fn classifier_guidance_moves_the_plans_up_its_gradient_and_keeps_the_conditions() {
    let device = BackendKind::Flex.device().unwrap();
    let shape = maze_shape(8);
    let model = UnetPreset::Tiny.config().init(&shape, &device).unwrap();
    let config = DiffusionConfig { n_timesteps: 10, clip_denoised: false, ..Default::default() };
    let diffusion = Diffusion::new(config, shape).unwrap();
    let (_, c) = batch(&shape, 3, &device);
    let plain = values(diffusion.sample(&model, &c, &mut rng(5)).unwrap());
    // J = the sum of the first action dimension over the plan: its gradient is 1 there.
    let calls = std::cell::Cell::new(0);
    let sample = |guide: ClassifierGuide| {
        let mut up = vec![0.0f32; 3 * 9 * 6];
        up.iter_mut().skip(4).step_by(6).for_each(|v| *v = 1.0);
        let up = Tensor::<3>::from_data(TensorData::new(up, [3, 9, 6]), &device);
        let x = diffusion
            .sample_guided(&model, &c, &mut rng(5), &guide, |x: Tensor<3>| {
                calls.set(calls.get() + 1);
                Ok::<_, ModelError>(up.clone().reshape(x.dims()))
            })
            .unwrap();
        values(x)
    };
    let zero = sample(ClassifierGuide { scale: 0.0, ..Default::default() });
    assert_eq!(zero, plain, "no step size is the unguided sampler");
    assert_eq!(calls.get(), 2 * 8, "two gradient steps at each of the steps 9 ..= 2");
    let guide = ClassifierGuide { scale: 50.0, scale_by_variance: false, ..Default::default() };
    let guided = sample(guide);
    let first_action = |x: &[f32]| x.iter().skip(4).step_by(6).sum::<f32>();
    assert!(first_action(&guided) > first_action(&plain) + 1.0, "{guided:?}");
    for (row, (g, p)) in guided.chunks(9 * 6).zip(plain.chunks(9 * 6)).enumerate() {
        assert_eq!(g[..4], p[..4], "row {row}: the current state stays inpainted");
    }
}

#[test]
fn the_same_seed_gives_the_same_plans() {
    let device = BackendKind::Flex.device().unwrap();
    let shape = maze_shape(8);
    let model = UnetPreset::Tiny.config().init(&shape, &device).unwrap();
    let config = DiffusionConfig { n_timesteps: 10, ..Default::default() };
    let diffusion = Diffusion::new(config, shape).unwrap();
    let (_, c) = batch(&shape, 3, &device);
    let a = values(diffusion.sample(&model, &c, &mut rng(11)).unwrap());
    let b = values(diffusion.sample(&model, &c, &mut rng(11)).unwrap());
    let other = values(diffusion.sample(&model, &c, &mut rng(12)).unwrap());
    assert_eq!(a, b);
    assert_ne!(a, other);
}

#[test]
fn the_value_and_goal_prompts_change_the_prediction() {
    for backend in CPU {
        let device = backend.device().unwrap();
        let shape = maze_shape(8);
        let model = reinitialize(UnetPreset::Tiny.config().init(&shape, &device).unwrap(), 5);
        let (x, c) = batch(&shape, 2, &device);
        let base = values(forward(&model, x.clone(), &c, 5.0));

        let other_value = Conditions { value: c.value.clone().add_scalar(0.5), ..c.clone() };
        let other_goal = Conditions { goal: c.goal.clone().neg(), ..c.clone() };
        for (what, cond) in [("value", other_value), ("goal", other_goal)] {
            let changed = values(forward(&model, x.clone(), &cond, 5.0));
            let diff = base.iter().zip(&changed).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
            assert!(diff > 1e-4, "{backend}: changing the {what} moved the output by {diff}");
        }
        // The diffusion step is wired too.
        let later = values(forward(&model, x, &c, 40.0));
        assert_ne!(base, later, "{backend}: diffusion step");
    }
}

#[test]
fn a_model_plans_the_same_whatever_the_prompts_it_leaves_out_say() {
    // Prompts::None (Diffuser): the goal reaches the plan only by inpainting; Prompts::Goal:
    // the goal prompt, no value.
    let device = BackendKind::Flex.device().unwrap();
    let shape = maze_shape(8);
    let model = reinitialize(UnetPreset::Tiny.config().init(&shape, &device).unwrap(), 5);
    let (_, c) = batch(&shape, 2, &device);
    let other_value = Conditions { value: c.value.clone().add_scalar(0.5), ..c.clone() };
    let other_goal = Conditions { goal: c.goal.clone().neg(), ..c.clone() };
    let cases = [
        (Prompts::None, [true, true]),
        (Prompts::Goal, [true, false]),
        (Prompts::GoalAndValue, [false, false]),
    ];
    for (prompts, same) in cases {
        let config = DiffusionConfig { n_timesteps: 4, prompts, ..Default::default() };
        let diffusion = Diffusion::new(config, shape).unwrap();
        let a = values(diffusion.sample(&model, &c, &mut rng(3)).unwrap());
        for (other, same) in [&other_value, &other_goal].into_iter().zip(same) {
            let b = values(diffusion.sample(&model, other, &mut rng(3)).unwrap());
            assert_eq!(a == b, same, "{prompts:?}");
        }
    }
}

#[test]
fn guidance_weight_one_is_the_conditional_model_and_zero_the_unconditional_one() {
    let device = BackendKind::Flex.device().unwrap();
    let shape = maze_shape(8);
    let model = reinitialize(UnetPreset::Tiny.config().init(&shape, &device).unwrap(), 5);
    let (x0, c) = batch(&shape, 3, &device);
    let plans = |prompts, guidance| {
        let config = DiffusionConfig { n_timesteps: 4, prompts, guidance, ..Default::default() };
        values(Diffusion::new(config, shape).unwrap().sample(&model, &c, &mut rng(3)).unwrap())
    };
    let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5);
    let guided = |weight| Some(Guidance { drop_prob: 0.25, weight });
    let conditional = plans(Prompts::GoalAndValue, None);
    assert!(close(&plans(Prompts::GoalAndValue, guided(1.0)), &conditional));
    assert!(close(&plans(Prompts::GoalAndValue, guided(0.0)), &plans(Prompts::None, None)));
    assert!(!close(&plans(Prompts::GoalAndValue, guided(1.2)), &conditional));
    // Training drops prompts at random: never with drop_prob 0, so the loss is the plain one.
    let loss = |guidance| {
        let config = DiffusionConfig { guidance, ..Default::default() };
        let diffusion = Diffusion::new(config, shape).unwrap();
        diffusion.loss(&model, x0.clone(), &c, &mut rng(1)).unwrap().into_scalar::<f32>()
    };
    assert_eq!(loss(Some(Guidance { drop_prob: 0.0, weight: 1.2 })), loss(None));
    assert_ne!(loss(Some(Guidance { drop_prob: 0.9, weight: 1.2 })), loss(None));
    let bad =
        DiffusionConfig { prompts: Prompts::None, guidance: guided(1.2), ..Default::default() };
    assert!(
        matches!(Diffusion::new(bad, shape), Err(ModelError::InvalidConfig(m)) if m.contains("guidance"))
    );
}

#[test]
fn seeded_weights_are_the_same_on_every_cpu_backend() {
    let shape = maze_shape(8);
    let outputs: Vec<Vec<f32>> = CPU
        .iter()
        .map(|b| {
            let device = b.device().unwrap();
            let model = reinitialize(UnetPreset::Tiny.config().init(&shape, &device).unwrap(), 9);
            let (x, c) = batch(&shape, 2, &device);
            values(forward(&model, x, &c, 7.0))
        })
        .collect();
    for (a, b) in outputs[0].iter().zip(&outputs[1]) {
        assert!((a - b).abs() < 1e-4, "flex {a} vs ndarray {b}");
    }
}

#[test]
fn a_checkpoint_round_trips_and_rejects_the_wrong_network() {
    let dir = tempfile::tempdir().unwrap();
    let device = BackendKind::Flex.device().unwrap();
    let shape = maze_shape(8);
    let model = reinitialize(UnetPreset::Tiny.config().init(&shape, &device).unwrap(), 4);
    let path = dir.path().join("model.safetensors");
    let extra =
        BTreeMap::from([("ssd.normalizer".to_string(), "{\"kind\":\"min-max\"}".to_string())]);
    model.save(&path, &extra).unwrap();

    let (loaded, metadata) = ConditionPromptedUnet::load(&path, &device).unwrap();
    assert_eq!(metadata["ssd.normalizer"], extra["ssd.normalizer"]);
    assert_eq!(metadata["ssd.format"], checkpoint::FORMAT);
    let (x, c) = batch(&shape, 2, &device);
    assert_eq!(values(forward(&model, x.clone(), &c, 2.0)), values(forward(&loaded, x, &c, 2.0)));

    // The same weights into a network for 6-dimensional observations: named shape error.
    let mut wrong =
        UnetPreset::Tiny.config().init(&TrajectoryShape { obs_dim: 6, ..shape }, &device).unwrap();
    let err = checkpoint::load_weights(&mut wrong, &path).unwrap_err().to_string();
    assert!(err.contains("model.safetensors") && err.contains("token_embed.weight"), "{err}");
    assert!(err.contains("[6, 16]") || err.contains("Shape"), "{err}");

    // A different preset: missing and unexpected tensors.
    let mut small = UnetPreset::Small.config().init(&shape, &device).unwrap();
    assert!(checkpoint::load_weights(&mut small, &path).is_err());

    // A missing file and a corrupt file.
    let missing = dir.path().join("none.safetensors");
    let err = ConditionPromptedUnet::load(&missing, &device).unwrap_err().to_string();
    assert!(err.contains("none.safetensors"), "{err}");
    let corrupt = dir.path().join("corrupt.safetensors");
    std::fs::write(&corrupt, b"\x10\x00\x00\x00\x00\x00\x00\x00{not json").unwrap();
    let err = ConditionPromptedUnet::load(&corrupt, &device).unwrap_err();
    assert!(matches!(err, ModelError::Checkpoint { .. }), "{err}");
    assert!(err.to_string().contains("not a safetensors file"), "{err}");
}

#[test]
fn mismatched_batches_are_named_errors() {
    let device = BackendKind::Flex.device().unwrap();
    let shape = maze_shape(8);
    let model = UnetPreset::Tiny.config().init(&shape, &device).unwrap();
    let diffusion = Diffusion::new(DiffusionConfig::default(), shape).unwrap();
    let (x0, c) = batch(&shape, 3, &device);
    let short = x0.narrow(1, 0, 5);
    let err = diffusion.loss(&model, short, &c, &mut rng(0)).unwrap_err().to_string();
    assert!(err.contains("trajectories") && err.contains("[3, 5, 6]"), "{err}");
    let err = Conditions::from_rows(&[0.0; 7], &[0.0; 4], &[0.0; 2], &shape, &device)
        .unwrap_err()
        .to_string();
    assert!(err.contains("8 state"), "{err}");
}

#[test]
fn the_fused_kernels_compute_the_same_network_and_gradients_as_burns() {
    // The small preset: Mish in the time embedding and in every temporal block, whose
    // convolutions run on the im2col, attention and the GELU in every stage.
    use ssd_model::KernelForm::{Burn, Fused};
    let shape = maze_shape(8);
    let device = BackendKind::Flex.device().unwrap().autodiff();
    let diffusion = Diffusion::new(DiffusionConfig::default(), shape).unwrap();
    let run = |[mish, im2col, attention, gelu]: [ssd_model::KernelForm; 4]| {
        let config =
            ssd_model::UnetConfig { mish, im2col, attention, gelu, ..UnetPreset::Small.config() };
        let model = reinitialize(config.init(&shape, &device).unwrap(), 3);
        let (x, c) = batch(&shape, 3, &device);
        let out = values(forward(&model, x.clone(), &c, 11.0));
        let loss = diffusion.loss(&model, x, &c, &mut rng(5)).unwrap();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        (out, flat(&model, &grads))
    };
    let (burn_out, burn_grads) = run([Burn; 4]);
    let forms = [
        [Fused, Burn, Burn, Burn],
        [Burn, Fused, Burn, Burn],
        [Burn, Burn, Fused, Burn],
        [Burn, Burn, Burn, Fused],
        [Fused; 4],
    ];
    for [mish, im2col, attention, gelu] in forms {
        let (fused_out, fused_grads) = run([mish, im2col, attention, gelu]);
        let what = format!("mish {mish}, im2col {im2col}, attention {attention}, gelu {gelu}");
        for (a, b) in fused_out.iter().zip(&burn_out) {
            assert!((a - b).abs() < 1e-4, "{what}: output {a} vs burn's {b}");
        }
        assert_eq!(fused_grads.len(), burn_grads.len());
        for (a, b) in fused_grads.iter().zip(&burn_grads) {
            assert!((a - b).abs() < 1e-4 * (1.0 + b.abs()), "{what}: gradient {a} vs burn's {b}");
        }
        // The fused activations ran: their formulas round differently from burn's (the fused
        // im2col's forward is exact, and on this small case its backward sums alike).
        if mish == Fused || gelu == Fused {
            let same = fused_out == burn_out && fused_grads == burn_grads;
            assert!(!same, "{what}: bit for bit burn's");
        }
    }
}
