//! `ssd baseline`: one of the paper's baselines trained and evaluated on our data, in SSD's
//! evaluation loop (`ssd-baselines`).

use std::path::PathBuf;
use std::process::ExitCode;

use ssd_baselines::checkpoint::FetchCheckpoints;
use ssd_baselines::diffuser::{self, GuideCritic, guided_overrides as guided};
use ssd_baselines::iql::{IqlConfig, IqlGoals, run_maze_iql};
use ssd_baselines::train::run_fetch;
use ssd_baselines::{AmChaining, DiscriminatorInit, FetchConfig, FetchMethod, WgcslAdvantage};
use ssd_env::{FetchTask, MazeLayout};
use ssd_plan::FetchEvalConfig;
use ssd_train::config::EnvKind;
use ssd_train::progress::Progress;

/// The baselines, one subcommand each.
#[derive(Debug, clap::Subcommand)]
pub enum Method {
    /// Fetch: GCSL (goal-conditioned supervised learning), as GoFAR's framework runs it.
    Gcsl(FetchArgs),
    /// Fetch: WGCSL (GCSL weighted by a TD critic's advantage).
    Wgcsl(FetchArgs),
    /// Fetch: GoFAR (occupancy matching with a discriminator's reward).
    Gofar(FetchArgs),
    /// Fetch: Actionable Models (goal chaining; GoFAR's conservative term as an option).
    Am(FetchArgs),
    /// Fetch: offline DDPG + HER.
    Ddpg(FetchArgs),
    /// Maze2D: Diffuser (Janner et al. 2022), SSD's experiment with Diffuser's settings (no
    /// prompts, no critic, the goal inpainted at the plan's end, one plan per episode followed
    /// open loop; `ssd_baselines::diffuser` lists them) into `<runs>/<env>/<name>/`, then
    /// evaluated like SSD. `ssd eval` and `--resume` work on its run as on SSD's.
    Diffuser(MazeArgs),
    /// Maze2D: Diffuser guided by a Q trained beside it with hindsight relabelling (classifier
    /// guidance, Diffuser's scale 0.1 and 2 steps; `ssd_baselines::diffuser::guided_overrides`).
    DiffuserHer(MazeArgs),
    /// Maze2D: Diffuser guided by a Q trained with goal chaining (Actionable Models').
    DiffuserAm(MazeArgs),
    /// Maze2D: Decision Diffuser as the SSD authors run it, SSD's experiment with its settings
    /// (classifier-free guidance on the goal and the window's mean value, one plan per
    /// episode; `ssd_baselines::dd` lists them), trained and evaluated like Diffuser.
    Dd(MazeArgs),
    /// Maze2D: goal-conditioned IQL (expectile value, twin critics, advantage-weighted policy;
    /// the IQL repository's settings, hindsight goals), on the experiment's dataset, evaluated
    /// under both protocols in SSD's loop, the policy acting every step.
    Iql(IqlArgs),
}

/// Flags of IQL: the experiment (its dataset and episodes) and IQL's own.
#[derive(Debug, clap::Args)]
pub struct IqlArgs {
    #[command(flatten)]
    pub experiment: super::ExperimentArgs,
    /// Gradient updates [default: the profile's: quick 50,000, paper 1M, smoke 20].
    #[arg(long)]
    pub updates: Option<usize>,
    /// Seed of the weights and batches (the training seed), and of the evaluation's episodes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Evaluation episodes per protocol [default: the config's `eval.episodes`].
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Which goals IQL learns toward: `hindsight` (ours: goal-conditioned, hindsight goals) or
    /// `task` (D4RL's task as the Diffuser paper ran IQL: the sparse reward toward the
    /// single-task target, no goal input, so that Multi2D's goal is not seen).
    #[arg(long, value_enum, default_value_t = IqlGoalsArg::Hindsight)]
    pub goals: IqlGoalsArg,
    /// Where to write the run's settings and evaluation as JSON.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// `--goals` of IQL.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum IqlGoalsArg {
    /// Goal-conditioned, hindsight goals (ours).
    Hindsight,
    /// D4RL's single-task reward, no goal input (the Diffuser paper's IQL).
    Task,
}

/// Flags of a Maze2D baseline: those of `ssd train`, its overrides applied after the profile
/// and before `--set`.
#[derive(Debug, clap::Args)]
pub struct MazeArgs {
    #[command(flatten)]
    pub experiment: super::ExperimentArgs,
    /// Run name [default: the method's name]: the run folder is `<runs>/<env>/<name>/`.
    #[arg(long, value_parser = super::train::run_name)]
    pub name: Option<String>,
    /// Folder of the run folders.
    #[arg(long, default_value = "runs")]
    pub runs: PathBuf,
    /// Continue the run from its last checkpoint (with the same config).
    #[arg(long)]
    pub resume: bool,
}

/// Flags of a Fetch baseline.
#[derive(Debug, clap::Args)]
pub struct FetchArgs {
    /// A Fetch task: fetch-reach, fetch-push, fetch-pick-and-place or fetch-slide.
    pub env: FetchTask,
    /// The dataset [default: data/<env>.hdf5, from `cargo xtask gen-data <env>`].
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Gradient updates [default: GoFAR's 40,000; the quick and the paper profile alike].
    #[arg(long)]
    pub updates: Option<usize>,
    /// Transitions per update [default: GoFAR's 512].
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Seed of the weights and batches (the training seed), and of the evaluation's episodes
    /// unless `--eval-seed` says otherwise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Probability of relabelling a goal to a future achieved goal [default: the method's in
    /// GoFAR's table: 1 for GCSL and WGCSL, 0.5 for DDPG and AM, 0 for GoFAR]; GCSL at 0 is
    /// GoFAR's `gcbc`, a regression on the commanded goals.
    #[arg(long)]
    pub future_p: Option<f64>,
    /// Train and act on the first this many observation dims only [default: all, as GoFAR;
    /// SSD's Fetch configs keep 11].
    #[arg(long)]
    pub keep_obs_dims: Option<usize>,
    /// WGCSL: drop the `gamma^d` factor of its weights (the WGCSL authors' advice for random
    /// datasets of the harder tasks; GoFAR's code keeps it).
    #[arg(long)]
    pub no_discount_weights: bool,
    /// WGCSL: what its advantage subtracts from the TD target: `td-error`, the value of the
    /// data's action (GoFAR's code when its paper, whose WGCSL numbers the SSD paper shows, was
    /// published) or `policy`, the value of the actor's action (GoFAR's code now) [default:
    /// td-error].
    #[arg(long)]
    pub advantage: Option<WgcslAdvantage>,
    /// AM: the weight of GoFAR's conservative term in the critic's loss (GoFAR's code: 1)
    /// [default: 0, off, as the SSD paper's AM loss].
    #[arg(long)]
    pub conservative_weight: Option<f64>,
    /// AM: the targets of its chained rows: `method`, the reward and the bootstrap at the
    /// permuted goal (the method's), or `gofar-code`, the online Q as their reward and the
    /// bootstrap on the goal before the permutation (GoFAR's code) [default: method].
    #[arg(long)]
    pub am_chaining: Option<AmChaining>,
    /// GoFAR: cap its regression weights at this value, `min(max(0, e + 1), CAP)` (ours, a
    /// diagnostic; GoFAR's chi-square has no cap) [default: none].
    #[arg(long)]
    pub gofar_weight_cap: Option<f64>,
    /// GoFAR: its discriminator's initial weights, `xavier` (zero biases, as GoFAR's actor and
    /// value) or `torch` (PyTorch's `nn.Linear` default, as GoFAR's code leaves its
    /// discriminator) [default: xavier].
    #[arg(long)]
    pub discriminator_init: Option<DiscriminatorInit>,
    /// Adam's epsilon of every optimiser of the method (GoFAR's code: PyTorch's 1e-8)
    /// [default: burn's, 1e-5].
    #[arg(long)]
    pub adam_epsilon: Option<f64>,
    /// Keep a checkpoint in this folder (every `--checkpoint-every` updates and at the end) and
    /// resume from the one found there: an interrupted run goes on where it stopped, a finished
    /// one is evaluated again without training (e.g. with another `--eval-seed`).
    #[arg(long)]
    pub checkpoints: Option<PathBuf>,
    /// Updates between checkpoints.
    #[arg(long, default_value_t = 2000, requires = "checkpoints")]
    pub checkpoint_every: usize,
    /// Seed of the evaluation's episodes [default: the training seed, `--seed`].
    #[arg(long)]
    pub eval_seed: Option<u64>,
    /// Evaluation episodes.
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    /// Where to write the run's settings and evaluation as JSON.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(method: Method) -> anyhow::Result<ExitCode> {
    let (fetch, args) = match method {
        Method::Gcsl(a) => (FetchMethod::Gcsl, a),
        Method::Wgcsl(a) => (FetchMethod::Wgcsl, a),
        Method::Gofar(a) => (FetchMethod::Gofar, a),
        Method::Am(a) => (FetchMethod::Am, a),
        Method::Ddpg(a) => (FetchMethod::Ddpg, a),
        Method::Diffuser(a) => return run_maze("diffuser", a, diffuser::overrides),
        Method::DiffuserHer(a) => {
            return run_maze("diffuser-her", a, |l, p| guided(l, p, GuideCritic::Her));
        }
        Method::DiffuserAm(a) => {
            return run_maze("diffuser-am", a, |l, p| guided(l, p, GuideCritic::Am));
        }
        Method::Dd(a) => return run_maze("dd", a, |_, _| ssd_baselines::dd::overrides()),
        Method::Iql(a) => return run_iql(a),
    };
    run_fetch_method(fetch, args)
}

/// A Maze2D baseline: SSD's pipeline (`ssd train`) with the method's overrides for the maze and
/// profile, after the profile and before `--set`.
fn run_maze(
    method: &str,
    args: MazeArgs,
    overrides: impl Fn(MazeLayout, Option<&str>) -> Vec<String>,
) -> anyhow::Result<ExitCode> {
    // The environment of SSD's experiment, resolved without the user's `--set`, which may only
    // hold under the method's settings (e.g. a replanning interval beyond SSD's horizon).
    let e = &args.experiment;
    let plain = super::ExperimentArgs { sets: Vec::new(), ..e.clone() };
    let (ssd, _) = plain.resolve(std::iter::empty())?;
    let EnvKind::Maze2d(layout) = ssd.env else {
        anyhow::bail!("{method} is a Maze2D baseline; {} is not a Maze2D experiment", ssd.env);
    };
    let own = overrides(layout, args.experiment.profile.as_deref());
    let sets = own.into_iter().chain(args.experiment.sets.iter().cloned()).collect();
    let experiment = super::ExperimentArgs { sets, ..args.experiment };
    let (config, config_path) = experiment.resolve(std::iter::empty())?;
    let name = args.name.unwrap_or_else(|| method.into());
    super::train::train_and_evaluate(&config, &config_path, (&args.runs, &name), args.resume)
}

fn run_iql(args: IqlArgs) -> anyhow::Result<ExitCode> {
    let (config, path) = args.experiment.resolve(std::iter::empty())?;
    let EnvKind::Maze2d(layout) = config.env else {
        anyhow::bail!("iql is a Maze2D baseline; {} is not a Maze2D experiment", config.env);
    };
    let profile = args.experiment.profile.as_deref().unwrap_or("quick");
    let defaults = IqlConfig::for_profile(profile);
    let settings = IqlConfig {
        updates: args.updates.unwrap_or(defaults.updates),
        seed: args.seed,
        goals: match args.goals {
            IqlGoalsArg::Hindsight => IqlGoals::Hindsight,
            IqlGoalsArg::Task => {
                let (i, j) = layout.grid().goal_cell().expect("built-in layouts have a goal cell");
                IqlGoals::Task { goal: vec![i as f32, j as f32] }
            }
        },
        ..defaults
    };
    let prepared = ssd_train::experiment::prepare_dataset(&config, &path, &super::Bars::default())?;
    let episodes = args.episodes.unwrap_or(config.eval.episodes);
    let bars = super::Bars::default();
    bars.begin(&format!("iql {}", config.env), settings.updates as u64, 0);
    let run = run_maze_iql(&prepared.store, layout, (&settings, episodes, args.seed), |u, loss| {
        if u % 100 == 0 {
            bars.advance(u as u64, Some(format!("iql {}: loss {loss:.4}", config.env)));
        }
    });
    bars.end();
    let run = run?;
    println!("iql {}: {} updates in {:.0} s", config.env, settings.updates, run.train_seconds);
    for r in &run.reports {
        println!("{}", r.summary());
    }
    if let Some(out) = &args.out {
        std::fs::write(out, serde_json::to_string_pretty(&run)?)?;
        tracing::info!("wrote {}", out.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn run_fetch_method(method: FetchMethod, args: FetchArgs) -> anyhow::Result<ExitCode> {
    let data = args.data.unwrap_or_else(|| crate::default_dataset_path(args.env.name()));
    if args.no_discount_weights && method != FetchMethod::Wgcsl {
        anyhow::bail!("--no-discount-weights is a WGCSL setting; {} has no such weights", method);
    }
    if args.advantage.is_some() && method != FetchMethod::Wgcsl {
        anyhow::bail!("--advantage is a WGCSL setting; {} weights no advantage", method);
    }
    if (args.conservative_weight.is_some() || args.am_chaining.is_some())
        && method != FetchMethod::Am
    {
        anyhow::bail!(
            "--conservative-weight and --am-chaining are AM settings; {method} has neither"
        );
    }
    if args.gofar_weight_cap.is_some() && method != FetchMethod::Gofar {
        anyhow::bail!("--gofar-weight-cap is a GoFAR setting; {method} has no such weights");
    }
    if args.discriminator_init.is_some() && method != FetchMethod::Gofar {
        anyhow::bail!("--discriminator-init is a GoFAR setting; {method} has no discriminator");
    }
    let defaults = FetchConfig::of(method);
    let config = FetchConfig {
        updates: args.updates.unwrap_or(defaults.updates),
        batch_size: args.batch_size.unwrap_or(defaults.batch_size),
        seed: args.seed,
        keep_obs_dims: args.keep_obs_dims,
        discount_weights: !args.no_discount_weights,
        advantage: args.advantage.unwrap_or(defaults.advantage),
        conservative_weight: args.conservative_weight.unwrap_or(defaults.conservative_weight),
        am_chaining: args.am_chaining.unwrap_or(defaults.am_chaining),
        gofar_weight_cap: args.gofar_weight_cap,
        discriminator_init: args.discriminator_init.unwrap_or(defaults.discriminator_init),
        adam_epsilon: args.adam_epsilon,
        future_p: args.future_p.unwrap_or(defaults.future_p),
        ..defaults
    };
    let eval = FetchEvalConfig {
        episodes: args.episodes,
        target_v: 1.0,
        replan_every: 1,
        seed: args.eval_seed.unwrap_or(args.seed),
    };
    let checkpoints =
        args.checkpoints.map(|dir| FetchCheckpoints { dir, every: args.checkpoint_every });
    // Bars, not a bare bar: where stderr is a log file, a line marks each tenth of the updates.
    let bars = super::Bars::default();
    let what = format!("{} {}", method, args.env);
    bars.begin(&what, config.updates as u64, 0);
    let mut first = true;
    let run = run_fetch(&data, args.env, (&config, eval), checkpoints.as_ref(), |u, loss| {
        if std::mem::take(&mut first) && u > 1 {
            // Resumed: the bar's rate counts from the checkpoint's update.
            bars.begin(&what, config.updates as u64, u as u64 - 1);
        }
        let note = (u % 500 == 0).then(|| format!("{} {}: loss {loss:.4}", method, args.env));
        bars.advance(u as u64, note);
    });
    bars.end();
    let run = run?;
    println!("{}", run.summary());
    println!("{}", run.agreement.summary());
    if let Some(out) = &args.out {
        std::fs::write(out, serde_json::to_string_pretty(&run)?)?;
        tracing::info!("wrote {}", out.display());
    }
    Ok(ExitCode::SUCCESS)
}
