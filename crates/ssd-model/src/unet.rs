//! The Condition-Prompted-Unet of the paper (Section 3.1, Figure 3): a U-net over the token axis
//! whose stages are transformer blocks, with the goal and the target value as prompt tokens.
//!
//! Shapes, for a batch of `B` sub-trajectories of `T = h + 1` steps with `D = obs + act`:
//!
//! ```text
//! x [B, T, D] --embed + position--> [B, T', w0]            (T' = T padded to a multiple of 2^(L-1))
//!   down stage 0 (w0) -> skip0 -> merge pairs -> [B, T'/2, w1]
//!   down stage 1 (w1) -> skip1 -> merge pairs -> ...
//!   down stage L-1 (w_{L-1})                                (the bottom of the U)
//!   split -> [B, T'/2^(L-2), w_{L-2}] ++ skip_{L-2} -> fuse -> up stage L-2 -> ... -> up stage 0
//!   -> LayerNorm -> Linear -> crop to T -> eps [B, T, D]
//! ```
//!
//! Every stage sees two prompt tokens, the embedded target value `v` and goal `g` projected to the
//! stage's width, appended after the trajectory tokens; their outputs are dropped at the end of
//! the stage. The diffusion-time embedding is added to every token at the start of every stage.
//! Stage widths are `w_i = dim * dim_mults[i]`. Each stage is `conv_blocks` residual temporal
//! blocks (two kernel-5 convolutions over the token axis with the time embedding added, as in
//! Diffuser and the authors' stages), then `depth` pre-LN transformer layers:
//! `x + Attn(LN(x))` then `x + FF(LN(x))`, attention with per-head scale `1/sqrt(w / heads)`.
//!
//! Where this differs from the authors' `TemporalUnetTransformer` (see `docs/fidelity.md`):
//! down- and up-sampling merge and split neighbouring token pairs with linear maps instead of
//! strided convolutions, the residual blocks normalise each token with LayerNorm instead of
//! GroupNorm(8) and do not see the prompt tokens, the prompt tokens are
//! re-projected at every stage instead of riding through the down-sampling, positions are learned
//! (the authors have none, their convolutions give position), and every transformer layer's
//! attention and feed-forward run (theirs run only the first layer and drop its feed-forward).

use burn::module::{Module, Param};
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::{Device, Distribution, Tensor};
use serde::{Deserialize, Serialize};

use crate::error::ModelError;
use crate::{KernelForm, gelu, mish, multi_head_attention, temporal_im2col};

/// The sizes of the data the model generates: fixed by the environment and the horizon.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryShape {
    /// Observation dimensions (4 for Maze2D).
    pub obs_dim: usize,
    /// Action dimensions (2 for Maze2D).
    pub action_dim: usize,
    /// Goal dimensions (2 for Maze2D: the xy position).
    pub goal_dim: usize,
    /// Planning horizon `h`: a plan has `h + 1` tokens (paper: 64 for Maze2D, 16 for Fetch).
    pub horizon: usize,
}

impl TrajectoryShape {
    /// Dimensions of one token, `[state | action]`.
    pub fn token_dim(&self) -> usize {
        self.obs_dim + self.action_dim
    }

    /// Tokens in a plan, `h + 1`.
    pub fn tokens(&self) -> usize {
        self.horizon + 1
    }
}

/// How token positions enter the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PositionalEmbedding {
    /// A learned vector per position, added to the token embeddings (ours, the default).
    #[default]
    Learned,
    /// None (the authors' code, whose convolutions carry position instead).
    None,
}

/// Named model sizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum UnetPreset {
    /// For tests: trains in seconds.
    Tiny,
    /// For the `quick` profile on 2 CPU cores.
    Small,
    /// Close to the authors' widths (dim 128, mults 1,4,8, 8 heads), for a GPU.
    Paper,
}

impl UnetPreset {
    /// Every preset, smallest first.
    pub const ALL: [UnetPreset; 3] = [UnetPreset::Tiny, UnetPreset::Small, UnetPreset::Paper];

    /// The preset's configuration.
    pub fn config(self) -> UnetConfig {
        match self {
            UnetPreset::Tiny => UnetConfig {
                dim: 16,
                dim_mults: vec![1, 2],
                heads: 2,
                depth: 1,
                ff_mult: 2,
                positional: PositionalEmbedding::Learned,
                conv_blocks: 1,
                conv_kernel: 5,
                mish: KernelForm::Burn,
                gelu: KernelForm::Burn,
                im2col: KernelForm::Burn,
                attention: KernelForm::Burn,
            },
            UnetPreset::Small => UnetConfig {
                dim: 32,
                dim_mults: vec![1, 2, 4],
                heads: 4,
                depth: 1,
                ff_mult: 2,
                positional: PositionalEmbedding::Learned,
                conv_blocks: 1,
                conv_kernel: 5,
                mish: KernelForm::Burn,
                gelu: KernelForm::Burn,
                im2col: KernelForm::Burn,
                attention: KernelForm::Burn,
            },
            UnetPreset::Paper => UnetConfig {
                dim: 128,
                dim_mults: vec![1, 4, 8],
                heads: 8,
                depth: 2,
                ff_mult: 4,
                positional: PositionalEmbedding::Learned,
                conv_blocks: 1,
                conv_kernel: 5,
                mish: KernelForm::Burn,
                gelu: KernelForm::Burn,
                im2col: KernelForm::Burn,
                attention: KernelForm::Burn,
            },
        }
    }

    /// The name used in configs.
    pub fn name(self) -> &'static str {
        match self {
            UnetPreset::Tiny => "tiny",
            UnetPreset::Small => "small",
            UnetPreset::Paper => "paper",
        }
    }
}

impl std::str::FromStr for UnetPreset {
    type Err = ModelError;

    fn from_str(s: &str) -> Result<Self, ModelError> {
        UnetPreset::ALL.into_iter().find(|p| p.name() == s).ok_or_else(|| {
            ModelError::InvalidConfig(format!(
                "unknown model preset {s:?}; known presets: {}",
                UnetPreset::ALL.map(UnetPreset::name).join(", ")
            ))
        })
    }
}

/// The widths of a Condition-Prompted-Unet. Use [`UnetPreset::config`] for the named sizes.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnetConfig {
    /// Width of the first stage and of the prompt and time embeddings (authors: 128).
    pub dim: usize,
    /// Width multiplier per U-net level; the length halves from one level to the next
    /// (authors: 1, 4, 8).
    pub dim_mults: Vec<usize>,
    /// Attention heads in every stage; each stage's width must be divisible by it (authors: 8).
    pub heads: usize,
    /// Transformer layers per stage.
    pub depth: usize,
    /// Feed-forward hidden width as a multiple of the stage width.
    pub ff_mult: usize,
    /// How positions are embedded.
    #[serde(default)]
    pub positional: PositionalEmbedding,
    /// Residual temporal convolution blocks per stage, run before its transformer layers
    /// (authors: 2 per level; 0 = attention only).
    #[serde(default)]
    pub conv_blocks: usize,
    /// Kernel size of those convolutions over the token axis (authors: 5; must be odd).
    #[serde(default = "default_conv_kernel")]
    pub conv_kernel: usize,
    /// Which Mish the time embedding and the temporal blocks compute: burn's composition (the
    /// scores so far were trained with it) or the fused one-pass form (flex; the same function,
    /// rounded differently: see [`KernelForm`]).
    #[serde(default)]
    pub mish: KernelForm,
    /// Which exact GELU the transformer layers' feed-forward computes: burn's or the fused
    /// one-pass form (flex; the same function within 1e-6, rounded differently: see
    /// [`crate::fused_gelu`]).
    #[serde(default)]
    pub gelu: KernelForm,
    /// Which im2col the temporal blocks compute: burn's composition or the fused one-pass form
    /// (flex; exact forward, its backward summed in another order: see [`temporal_im2col`]).
    #[serde(default)]
    pub im2col: KernelForm,
    /// Which self-attention the transformer layers compute: burn's (permuted views and burn's
    /// attention op) or the fused one-pass form (flex; see [`multi_head_attention`]).
    #[serde(default)]
    pub attention: KernelForm,
}

fn default_conv_kernel() -> usize {
    5
}

impl UnetConfig {
    /// Checks the widths against each other and against the trajectory shape.
    pub fn validate(&self, shape: &TrajectoryShape) -> Result<(), ModelError> {
        let bad = |msg: String| Err(ModelError::InvalidConfig(msg));
        if self.dim == 0 || self.heads == 0 || self.depth == 0 || self.ff_mult == 0 {
            return bad(format!("dim, heads, depth and ff_mult must be positive: {self:?}"));
        }
        if self.conv_blocks > 0 && self.conv_kernel.is_multiple_of(2) {
            return bad(format!("conv_kernel must be odd, got {}", self.conv_kernel));
        }
        if self.dim_mults.is_empty() || self.dim_mults.contains(&0) {
            return bad(format!("dim_mults must be non-empty and positive: {:?}", self.dim_mults));
        }
        if !self.dim.is_multiple_of(2) {
            return bad(format!("dim must be even (sinusoidal time features), got {}", self.dim));
        }
        for (level, width) in self.widths().into_iter().enumerate() {
            if width % self.heads != 0 {
                return bad(format!(
                    "stage width {width} (level {level}) is not divisible by {} heads",
                    self.heads
                ));
            }
        }
        if shape.obs_dim == 0 || shape.action_dim == 0 || shape.goal_dim == 0 {
            return bad(format!("obs_dim, action_dim and goal_dim must be positive: {shape:?}"));
        }
        if shape.horizon == 0 {
            return bad("horizon must be positive".to_string());
        }
        Ok(())
    }

    /// The width of every U-net level.
    pub fn widths(&self) -> Vec<usize> {
        self.dim_mults.iter().map(|m| m * self.dim).collect()
    }

    /// Tokens after padding `shape.tokens()` to a multiple of `2^(levels - 1)`.
    pub fn padded_tokens(&self, shape: &TrajectoryShape) -> usize {
        let multiple = 1 << (self.dim_mults.len() - 1);
        shape.tokens().div_ceil(multiple) * multiple
    }

    /// Builds the network on `device` (weights by burn's initialisers; see
    /// [`crate::init::reinitialize`] for seeded weights).
    pub fn init(
        &self,
        shape: &TrajectoryShape,
        device: &Device,
    ) -> Result<ConditionPromptedUnet, ModelError> {
        self.validate(shape)?;
        let widths = self.widths();
        let levels = widths.len();
        let dim = self.dim;
        let time_dim = dim;
        let stage = |width: usize| Stage::new(width, time_dim, dim, self, device);

        let down = widths.iter().map(|&w| stage(w)).collect();
        let merge = (0..levels - 1).map(|i| linear(2 * widths[i], widths[i + 1], device)).collect();
        let split = (0..levels - 1).map(|i| linear(widths[i + 1], 2 * widths[i], device)).collect();
        let fuse = (0..levels - 1).map(|i| linear(2 * widths[i], widths[i], device)).collect();
        let up = (0..levels - 1).map(|i| stage(widths[i])).collect();

        let position = match self.positional {
            PositionalEmbedding::Learned => Some(Param::from_tensor(Tensor::random(
                [self.padded_tokens(shape), dim],
                Distribution::Normal(0.0, 0.02),
                device,
            ))),
            PositionalEmbedding::None => None,
        };

        Ok(ConditionPromptedUnet {
            token_embed: linear(shape.token_dim(), dim, device),
            position,
            time_embed: TimeEmbedding::new(dim, time_dim, self.mish, device),
            value_embed: linear(1, dim, device),
            goal_embed: linear(shape.goal_dim, dim, device),
            down,
            merge,
            split,
            fuse,
            up,
            head_norm: LayerNormConfig::new(dim).init(device),
            head: linear(dim, shape.token_dim(), device),
            config: self.clone(),
            shape: ShapeInfo::from(shape),
            dim,
            padded_tokens: self.padded_tokens(shape),
        })
    }
}

fn linear(d_in: usize, d_out: usize, device: &Device) -> Linear {
    LinearConfig::new(d_in, d_out).init(device)
}

/// The trajectory shape, kept in the module as plain numbers.
#[derive(Debug, Clone, Copy)]
struct ShapeInfo {
    obs_dim: usize,
    action_dim: usize,
    goal_dim: usize,
    horizon: usize,
}

impl From<&TrajectoryShape> for ShapeInfo {
    fn from(s: &TrajectoryShape) -> Self {
        ShapeInfo {
            obs_dim: s.obs_dim,
            action_dim: s.action_dim,
            goal_dim: s.goal_dim,
            horizon: s.horizon,
        }
    }
}

/// The denoising network `eps_theta(x_n, n, g, v)`.
#[derive(Module, Debug)]
pub struct ConditionPromptedUnet {
    token_embed: Linear,
    position: Option<Param<Tensor<2>>>,
    time_embed: TimeEmbedding,
    value_embed: Linear,
    goal_embed: Linear,
    down: Vec<Stage>,
    merge: Vec<Linear>,
    split: Vec<Linear>,
    fuse: Vec<Linear>,
    up: Vec<Stage>,
    head_norm: LayerNorm,
    head: Linear,
    #[module(skip)]
    config: UnetConfig,
    #[module(skip)]
    shape: ShapeInfo,
    dim: usize,
    padded_tokens: usize,
}

impl ConditionPromptedUnet {
    /// The widths it was built with.
    pub fn config(&self) -> &UnetConfig {
        &self.config
    }

    /// The shape of the trajectories this network denoises.
    pub fn shape(&self) -> TrajectoryShape {
        let s = self.shape;
        TrajectoryShape {
            obs_dim: s.obs_dim,
            action_dim: s.action_dim,
            goal_dim: s.goal_dim,
            horizon: s.horizon,
        }
    }

    /// Predicts the noise in `x`.
    ///
    /// - `x`: noised normalised trajectories `[B, h + 1, obs + act]`
    /// - `timesteps`: the diffusion step `n` of each row, as floats `[B]` (0 = least noise)
    /// - `goal`: `[B, goal_dim]` (normalised); `value`: target values `[B, 1]`
    ///
    /// Returns the predicted noise `[B, h + 1, obs + act]`.
    pub fn forward(
        &self,
        x: Tensor<3>,
        timesteps: Tensor<1>,
        goal: Tensor<2>,
        value: Tensor<2>,
    ) -> Tensor<3> {
        let [batch, tokens, _] = x.dims();
        let padded = self.padded_tokens;
        let dim = self.dim;

        let time = self.time_embed.forward(timesteps); // [B, dim]
        let prompts = Tensor::cat(
            vec![
                self.value_embed.forward(value).unsqueeze_dim::<3>(1), // [B, 1, dim]
                self.goal_embed.forward(goal).unsqueeze_dim::<3>(1),   // [B, 1, dim]
            ],
            1,
        ); // [B, 2, dim]

        let mut h = self.token_embed.forward(x); // [B, T, dim]
        if padded > tokens {
            let pad = Tensor::zeros([batch, padded - tokens, dim], &h.device());
            h = Tensor::cat(vec![h, pad], 1); // [B, T', dim]
        }
        if let Some(position) = &self.position {
            h = h + position.val().unsqueeze_dim::<3>(0); // [B, T', dim]
        }

        let levels = self.down.len();
        let mut skips = Vec::with_capacity(levels);
        for (level, stage) in self.down.iter().enumerate() {
            h = stage.forward(h, time.clone(), prompts.clone()); // [B, T'/2^level, w_level]
            if level + 1 < levels {
                skips.push(h.clone());
                h = merge_pairs(h, &self.merge[level]); // [B, T'/2^(level+1), w_{level+1}]
            }
        }
        for level in (0..levels - 1).rev() {
            h = split_pairs(h, &self.split[level]); // [B, T'/2^level, w_level]
            let skip = skips.pop().expect("one skip per merge");
            h = self.fuse[level].forward(Tensor::cat(vec![h, skip], 2)); // [B, T'/2^level, w]
            h = self.up[level].forward(h, time.clone(), prompts.clone());
        }

        let out = self.head.forward(self.head_norm.forward(h)); // [B, T', obs + act]
        out.narrow(1, 0, tokens) // [B, T, obs + act]
    }
}

/// `[B, L, w] -> [B, L/2, 2w] -> Linear -> [B, L/2, w']`: each output token sees one pair.
fn merge_pairs(x: Tensor<3>, linear: &Linear) -> Tensor<3> {
    let [batch, len, width] = x.dims();
    linear.forward(x.reshape([batch, len / 2, 2 * width]))
}

/// `[B, L, w'] -> Linear -> [B, L, 2w] -> [B, 2L, w]`: each token becomes a pair.
fn split_pairs(x: Tensor<3>, linear: &Linear) -> Tensor<3> {
    let [batch, len, _] = x.dims();
    let y = linear.forward(x);
    let width = y.dims()[2] / 2;
    y.reshape([batch, 2 * len, width])
}

/// Sinusoidal features of the diffusion step, then `Linear(dim, 4 dim) -> Mish -> Linear`.
#[derive(Module, Debug)]
struct TimeEmbedding {
    first: Linear,
    second: Linear,
    features: usize,
    #[module(skip)]
    mish: KernelForm,
}

impl TimeEmbedding {
    fn new(features: usize, out: usize, mish: KernelForm, device: &Device) -> Self {
        TimeEmbedding {
            first: linear(features, 4 * features, device),
            second: linear(4 * features, out, device),
            features,
            mish,
        }
    }

    /// `[B] -> [B, out]`.
    fn forward(&self, timesteps: Tensor<1>) -> Tensor<2> {
        let half = self.features / 2;
        let device = timesteps.device();
        // freq_j = 10000^(-j / (half - 1)), j = 0..half (Diffuser's SinusoidalPosEmb).
        let scale = (10000f64).ln() / (half.max(2) - 1) as f64;
        let freqs: Vec<f32> = (0..half).map(|j| (-(j as f64) * scale).exp() as f32).collect();
        let freqs = Tensor::<1>::from_floats(freqs.as_slice(), &device).unsqueeze_dim::<2>(0);
        let args = timesteps.unsqueeze_dim::<2>(1) * freqs; // [B, half]
        let features = Tensor::cat(vec![args.clone().sin(), args.cos()], 1); // [B, features]
        self.second.forward(mish(self.first.forward(features), self.mish))
    }
}

/// One U-net stage: `conv_blocks` residual temporal blocks, then time added, prompt tokens
/// appended and `depth` transformer layers.
#[derive(Module, Debug)]
struct Stage {
    time: Linear,
    prompt: Linear,
    convs: Vec<ConvBlock>,
    layers: Vec<TransformerLayer>,
}

impl Stage {
    fn new(
        width: usize,
        time_dim: usize,
        prompt_dim: usize,
        config: &UnetConfig,
        device: &Device,
    ) -> Self {
        Stage {
            time: linear(time_dim, width, device),
            prompt: linear(prompt_dim, width, device),
            convs: (0..config.conv_blocks).map(|_| ConvBlock::new(width, config, device)).collect(),
            layers: (0..config.depth)
                .map(|_| TransformerLayer::new(width, config, device))
                .collect(),
        }
    }

    /// `x [B, L, w]`, `time [B, time_dim]`, `prompts [B, 2, prompt_dim]` -> `[B, L, w]`.
    fn forward(&self, x: Tensor<3>, time: Tensor<2>, prompts: Tensor<3>) -> Tensor<3> {
        let len = x.dims()[1];
        let time = self.time.forward(time).unsqueeze_dim::<3>(1); // [B, 1, w]
        let mut x = x;
        for conv in &self.convs {
            x = conv.forward(x, time.clone()); // [B, L, w]
        }
        let prompts = self.prompt.forward(prompts); // [B, 2, w]
        let mut h = Tensor::cat(vec![x, prompts], 1) + time; // [B, L + 2, w]
        for layer in &self.layers {
            h = layer.forward(h);
        }
        h.narrow(1, 0, len) // [B, L, w]
    }
}

/// A residual temporal block (Diffuser's, as in the authors' stages):
/// `x + Mish(LN(conv(Mish(LN(conv(x))) + time)))`, each `conv` over the token axis with kernel
/// `k` and zero padding, written as a linear map of the `k` neighbouring tokens (an explicit
/// im2col, [`temporal_im2col`], so it runs on the fast matrix product of every backend).
/// LayerNorm over each token's channels stands in for the authors' GroupNorm(8).
#[derive(Module, Debug)]
struct ConvBlock {
    first: Linear,
    first_norm: LayerNorm,
    second: Linear,
    second_norm: LayerNorm,
    kernel: usize,
    #[module(skip)]
    mish: KernelForm,
    #[module(skip)]
    im2col: KernelForm,
}

impl ConvBlock {
    fn new(width: usize, config: &UnetConfig, device: &Device) -> Self {
        let kernel = config.conv_kernel;
        ConvBlock {
            first: linear(kernel * width, width, device),
            first_norm: LayerNormConfig::new(width).init(device),
            second: linear(kernel * width, width, device),
            second_norm: LayerNormConfig::new(width).init(device),
            kernel,
            mish: config.mish,
            im2col: config.im2col,
        }
    }

    /// `x [B, L, w]`, `time [B, 1, w]` -> `[B, L, w]`.
    fn forward(&self, x: Tensor<3>, time: Tensor<3>) -> Tensor<3> {
        // `[B, L, w] -> [B, L, k w] -> Linear -> [B, L, w']`.
        let conv =
            |x, linear: &Linear| linear.forward(temporal_im2col(x, self.kernel, self.im2col));
        let h = mish(self.first_norm.forward(conv(x.clone(), &self.first)), self.mish);
        let h = h + time; // [B, L, w]
        let h = mish(self.second_norm.forward(conv(h, &self.second)), self.mish);
        x + h
    }
}

/// A pre-LN transformer layer: `x + Attn(LN(x))`, then `x + FF(LN(x))`.
#[derive(Module, Debug)]
struct TransformerLayer {
    attn_norm: LayerNorm,
    qkv: Linear,
    attn_out: Linear,
    ff_norm: LayerNorm,
    ff_in: Linear,
    ff_out: Linear,
    heads: usize,
    #[module(skip)]
    attention: KernelForm,
    #[module(skip)]
    gelu: KernelForm,
}

impl TransformerLayer {
    fn new(width: usize, config: &UnetConfig, device: &Device) -> Self {
        let (heads, ff_mult) = (config.heads, config.ff_mult);
        TransformerLayer {
            attn_norm: LayerNormConfig::new(width).init(device),
            qkv: linear(width, 3 * width, device),
            attn_out: linear(width, width, device),
            ff_norm: LayerNormConfig::new(width).init(device),
            ff_in: linear(width, ff_mult * width, device),
            ff_out: linear(ff_mult * width, width, device),
            heads,
            attention: config.attention,
            gelu: config.gelu,
        }
    }

    /// `[B, L, w] -> [B, L, w]`.
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        // Multi-head self-attention, scale 1/sqrt(w / heads) (the attention op's default).
        let qkv = self.qkv.forward(self.attn_norm.forward(x.clone())); // [B, L, 3w]
        let context = multi_head_attention(qkv, self.heads, self.attention); // [B, L, w]
        let x = x + self.attn_out.forward(context);

        // Feed-forward.
        let hidden = self.ff_in.forward(self.ff_norm.forward(x.clone()));
        let hidden = gelu(hidden, self.gelu); // [B, L, ff w]
        x + self.ff_out.forward(hidden)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape() -> TrajectoryShape {
        TrajectoryShape { obs_dim: 4, action_dim: 2, goal_dim: 2, horizon: 8 }
    }

    #[test]
    fn padded_tokens_are_a_multiple_of_the_downsampling() {
        let mut config = UnetPreset::Paper.config();
        let s = TrajectoryShape { horizon: 64, ..shape() };
        assert_eq!(config.padded_tokens(&s), 68); // 65 tokens, two halvings
        config.dim_mults = vec![1];
        assert_eq!(config.padded_tokens(&s), 65);
    }

    #[test]
    fn invalid_widths_are_named() {
        let mut config = UnetPreset::Tiny.config();
        config.heads = 3;
        let err = config.validate(&shape()).unwrap_err().to_string();
        assert!(err.contains("not divisible by 3 heads"), "{err}");
        let err = "huge".parse::<UnetPreset>().unwrap_err().to_string();
        assert!(err.contains("tiny, small, paper"), "{err}");
    }
}
