//! The reproduction grid: which training runs the paper's tables need
//! (experiment x training seed), where each one lives, what it records when it is done, and how
//! those records become the observations that [`ssd_report`] turns into tables and figures.
//!
//! A run of the grid is the same training as `ssd train` (the experiment's config with a
//! profile, and `train.seed` / `sampler.seed` set to the run's seed), followed by the main
//! evaluation at the config's target value and a sweep over the paper's target values that
//! reuses the trained checkpoint. Its folder is `<runs>/<env>/<profile>-seed<k>/`; the
//! evaluations go to `eval/` inside it and [`RunRecord`] (`reproduce.json`) marks it complete,
//! so a finished run is skipped when the grid runs again.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use ssd_baselines::FetchMethod;
use ssd_baselines::diffuser::{GuideCritic, guided_overrides};
use ssd_report::{Curve, CurvePoint, Metric, Observation};

use ssd_train::config::{EnvKind, ExperimentConfig};
use ssd_train::eval::{EvalReport, FetchEvalReport};

use crate::error::{ReproduceError, io};

/// The experiments of the paper's tables, in table order.
pub const EXPERIMENTS: [&str; 7] = [
    "maze2d-umaze",
    "maze2d-medium",
    "maze2d-large",
    "fetch-reach",
    "fetch-pick-and-place",
    "fetch-push",
    "fetch-slide",
];

/// The target values of the paper's sweep tables for an environment (Maze2D: 0.0125 .. 0.8,
/// Fetch: 0.025 .. 1.0).
pub fn sweep_values(env: EnvKind) -> Vec<f32> {
    let values: &[f64] = match env {
        EnvKind::Maze2d(_) => &ssd_report::MAZE_TARGET_VALUES,
        EnvKind::Fetch(_) => &ssd_report::FETCH_TARGET_VALUES,
    };
    values.iter().map(|&v| v as f32).collect()
}

/// A method of the grid: SSD, or a baseline that is SSD's experiment with its paper's
/// settings (`ssd_baselines`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// SSD, the experiment's config as written.
    #[default]
    Ssd,
    /// Diffuser (Maze2D only): [`ssd_baselines::diffuser::overrides`].
    Diffuser,
    /// Diffuser guided by a HER-relabelled Q (Maze2D only):
    /// [`ssd_baselines::diffuser::guided_overrides`].
    DiffuserHer,
    /// Diffuser guided by a goal-chaining (Actionable Models) Q (Maze2D only).
    DiffuserAm,
    /// Decision Diffuser as the SSD authors run it (Maze2D only): [`ssd_baselines::dd`].
    Dd,
    /// Goal-conditioned IQL (Maze2D only; trained and evaluated in one go,
    /// [`ssd_baselines::iql::run_maze_iql`]).
    Iql,
    /// A Fetch baseline as GoFAR's framework runs it (Fetch only; its run is trained and
    /// evaluated in one go, [`ssd_baselines::train::run_fetch`]).
    Fetch(FetchMethod),
}

impl Method {
    /// Every method, in the tables' order.
    pub const ALL: [Method; 11] = [
        Method::Ssd,
        Method::Iql,
        Method::Diffuser,
        Method::DiffuserHer,
        Method::DiffuserAm,
        Method::Dd,
        Method::Fetch(FetchMethod::Gcsl),
        Method::Fetch(FetchMethod::Wgcsl),
        Method::Fetch(FetchMethod::Gofar),
        Method::Fetch(FetchMethod::Am),
        Method::Fetch(FetchMethod::Ddpg),
    ];

    /// The name in flags, run names and observations.
    pub fn name(self) -> &'static str {
        match self {
            Method::Ssd => "ssd",
            Method::Diffuser => "diffuser",
            Method::DiffuserHer => "diffuser-her",
            Method::DiffuserAm => "diffuser-am",
            Method::Dd => "dd",
            Method::Iql => "iql",
            Method::Fetch(m) => m.name(),
        }
    }

    /// Whether the method runs on `env` (Diffuser: Maze2D only).
    pub fn runs_on(self, env: EnvKind) -> bool {
        match self {
            Method::Ssd => true,
            Method::Diffuser
            | Method::DiffuserHer
            | Method::DiffuserAm
            | Method::Dd
            | Method::Iql => matches!(env, EnvKind::Maze2d(_)),
            Method::Fetch(_) => matches!(env, EnvKind::Fetch(_)),
        }
    }

    /// The `--set` overrides that make SSD's experiment on `env`, under `profile`, this method's.
    pub fn overrides(self, env: EnvKind, profile: &str) -> Vec<String> {
        match (self, env) {
            (Method::Diffuser, EnvKind::Maze2d(layout)) => {
                ssd_baselines::diffuser::overrides(layout, Some(profile))
            }
            (Method::DiffuserHer, EnvKind::Maze2d(layout)) => {
                guided_overrides(layout, Some(profile), GuideCritic::Her)
            }
            (Method::DiffuserAm, EnvKind::Maze2d(layout)) => {
                guided_overrides(layout, Some(profile), GuideCritic::Am)
            }
            (Method::Dd, EnvKind::Maze2d(_)) => ssd_baselines::dd::overrides(),
            _ => Vec::new(),
        }
    }

    /// The run name of `seed` under `profile`: `<profile>-seed<k>` for SSD (as before methods
    /// existed), `<method>-<profile>-seed<k>` for a baseline.
    pub fn run_name(self, profile: &str, seed: u64) -> String {
        match self {
            Method::Ssd => format!("{profile}-seed{seed}"),
            other => format!("{}-{profile}-seed{seed}", other.name()),
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Method {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Method::ALL.into_iter().find(|m| m.name() == s).ok_or_else(|| {
            let known: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
            format!("no method {s:?} in the grid; it has: {}", known.join(", "))
        })
    }
}

/// A grid of runs: the experiments, the methods, the training seeds, the profile, and where the
/// configs and the run folders are.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// The configs' profile: `smoke`, `quick` or `paper`.
    pub profile: String,
    /// Experiment names (`configs/<name>.toml`).
    pub experiments: Vec<String>,
    /// The methods, each run on the experiments it applies to.
    pub methods: Vec<Method>,
    /// Training seeds.
    pub seeds: Vec<u64>,
    /// Folder of the config files.
    pub configs: PathBuf,
    /// Folder of the run folders.
    pub runs: PathBuf,
    /// `section.key=value` overrides for every run, after the profile (e.g.
    /// `train.backend=wgpu`).
    pub sets: Vec<String>,
    /// Episodes of each target-value sweep evaluation (`None`: the config's `eval.episodes`).
    pub sweep_episodes: Option<usize>,
    /// Whether the runs are evaluated over the paper's target values too (the sweep tables).
    pub sweep: bool,
}

/// One run of a grid.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    /// Its position in the grid (a Slurm array task index).
    pub index: usize,
    /// The experiment.
    pub experiment: String,
    /// The method.
    pub method: Method,
    /// The training seed.
    pub seed: u64,
    /// Its config file.
    pub config_path: PathBuf,
    /// Its run name ([`Method::run_name`]).
    pub name: String,
    /// The `--set` overrides that make it this seed's run (and leave the evaluations to the
    /// grid's task).
    pub sets: Vec<String>,
    /// The run folder.
    pub dir: PathBuf,
}

impl Grid {
    /// The runs, experiments outer, methods (those that apply to the experiment) in between and
    /// seeds inner. An unknown experiment is an error that names the known ones.
    pub fn runs(&self) -> Result<Vec<RunSpec>, ReproduceError> {
        let mut runs = Vec::new();
        for experiment in &self.experiments {
            let config_path = self.configs.join(format!("{experiment}.toml"));
            if !config_path.is_file() {
                return Err(ReproduceError::UnknownExperiment {
                    experiment: experiment.clone(),
                    path: config_path,
                    known: EXPERIMENTS.join(", "),
                });
            }
            for &method in &self.methods {
                let overrides = match method {
                    Method::Ssd => Vec::new(),
                    _ => {
                        let env = ExperimentConfig::load(&config_path)?.env;
                        if !method.runs_on(env) {
                            continue;
                        }
                        method.overrides(env, &self.profile)
                    }
                };
                for &seed in &self.seeds {
                    let name = method.run_name(&self.profile, seed);
                    // The method's settings, the grid's, then the seed's; the evaluations are
                    // the task's own (main, then the sweep).
                    let seeds = [
                        format!("train.seed={seed}"),
                        format!("sampler.seed={seed}"),
                        "eval.at_end=false".into(),
                    ];
                    runs.push(RunSpec {
                        index: runs.len(),
                        experiment: experiment.clone(),
                        method,
                        seed,
                        dir: self.runs.join(experiment).join(&name),
                        name,
                        sets: overrides.iter().chain(&self.sets).cloned().chain(seeds).collect(),
                        config_path: config_path.clone(),
                    });
                }
            }
        }
        Ok(runs)
    }

    /// The resolved config of `run`: its file, the grid's profile, the run's seed.
    pub fn config(&self, run: &RunSpec) -> Result<ExperimentConfig, ReproduceError> {
        let config = ExperimentConfig::load(&run.config_path)?;
        Ok(config.resolve(Some(&self.profile), &run.sets, &run.config_path)?)
    }

    /// The grid in a line: profile, experiments, methods, seeds.
    pub fn describe(&self) -> String {
        let seeds: Vec<String> = self.seeds.iter().map(u64::to_string).collect();
        let methods = match &self.methods[..] {
            [Method::Ssd] => String::new(),
            m => format!(", methods {}", m.iter().map(|m| m.name()).collect::<Vec<_>>().join(",")),
        };
        format!(
            "profile {}, {}{methods}, seeds {}",
            self.profile,
            self.experiments.join(" "),
            seeds.join(",")
        )
    }
}

/// Training seeds as text: a count `N` (seeds 0 to N-1) or a comma-separated list (`0,3`, or
/// `4,` for the one seed 4).
pub fn parse_seeds(s: &str) -> Result<Vec<u64>, String> {
    let seeds: Vec<u64> = if !s.contains(',') {
        let n: u64 = s.trim().parse().map_err(|_| {
            format!("--seeds {s:?}: expected a count such as 5 or a list such as 0,3")
        })?;
        (0..n).collect()
    } else {
        s.split(',')
            .map(str::trim)
            .filter(|x| !x.is_empty())
            .map(str::parse::<u64>)
            .collect::<Result<_, _>>()
            .map_err(|_| format!("--seeds {s:?}: expected a list of seeds such as 0,3"))?
    };
    if seeds.is_empty() {
        return Err(format!(
            "--seeds {s:?}: no seeds (a number alone is a count: seed 0 alone is `--seeds 1` \
             or the list `--seeds 0,`)"
        ));
    }
    Ok(seeds)
}

/// Seeds as a list that [`parse_seeds`] reads back as these seeds: a one-seed list needs the
/// comma to stay a list (`0` alone would be a count of none).
pub fn seeds_flag(seeds: &[u64]) -> String {
    let list: Vec<String> = seeds.iter().map(u64::to_string).collect();
    if list.len() == 1 { format!("{},", list[0]) } else { list.join(",") }
}

impl RunSpec {
    /// Where the run's record is written once it is complete.
    pub fn record_path(&self) -> PathBuf {
        self.dir.join("reproduce.json")
    }

    /// Where the main evaluation repeated by the paper's protocol is written.
    pub fn one_plan_path(&self) -> PathBuf {
        self.dir.join("eval").join("one-plan.json")
    }

    /// Where an evaluation of the run at target value `v` is written (`main` for the main one).
    pub fn eval_path(&self, v: Option<f32>) -> PathBuf {
        match v {
            None => self.dir.join("eval").join("main.json"),
            Some(v) => self.dir.join("eval").join(format!("v{v}.json")),
        }
    }

    /// The record, when the run is complete (a record that does not parse is an error).
    pub fn record(&self) -> Result<Option<RunRecord>, ReproduceError> {
        let path = self.record_path();
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(io(&path))?;
        serde_json::from_str(&text).map(Some).map_err(|e| ReproduceError::File {
            path,
            message: format!("not a run record ({e}); delete it to redo the run's evaluations"),
        })
    }
}

/// One metric of one evaluation, averaged over its episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MetricValue {
    /// What was measured.
    pub metric: Metric,
    /// The mean over episodes.
    pub value: f64,
    /// Its standard error over episodes.
    pub stderr: f64,
}

/// The metrics of one evaluation at one target value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepPoint {
    /// The target value `v` of the plans.
    pub target_v: f32,
    /// What was measured.
    pub values: Vec<MetricValue>,
}

/// What a complete run of the grid recorded (`reproduce.json` in its folder).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The experiment.
    pub experiment: String,
    /// The method's name (records from before methods existed are SSD's).
    #[serde(default = "ssd")]
    pub method: String,
    /// The training seed.
    pub seed: u64,
    /// The profile.
    pub profile: String,
    /// Training iterations.
    pub steps: usize,
    /// The main evaluation (at the config's target value).
    pub main: SweepPoint,
    /// Evaluation episodes per protocol.
    pub episodes: usize,
    /// The target-value sweep.
    pub sweep: Vec<SweepPoint>,
    /// Where the config evaluates otherwise than the paper (several plan candidates; on Fetch,
    /// replanning less often than every step): the main evaluation repeated by the paper's
    /// protocol, one plan per replanning (Fetch: every step).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub one_plan: Option<SweepPoint>,
    /// Seconds the run's last invocation spent in training (with its dataset loading).
    pub train_seconds: f64,
    /// Seconds spent evaluating.
    pub eval_seconds: f64,
}

impl RunRecord {
    /// The run's observations for the tables: the main evaluation and each sweep point.
    pub fn observations(&self) -> Vec<Observation> {
        let point = |p: &SweepPoint, main: bool, one_plan: bool| -> Vec<Observation> {
            p.values
                .iter()
                .map(|m| Observation {
                    method: self.method.clone(),
                    experiment: self.experiment.clone(),
                    seed: self.seed,
                    target_v: decimal(p.target_v),
                    main,
                    one_plan,
                    metric: m.metric,
                    value: m.value,
                })
                .collect()
        };
        let mut obs = point(&self.main, true, false);
        if let Some(p) = &self.one_plan {
            obs.extend(point(p, true, true));
        }
        for p in &self.sweep {
            obs.extend(point(p, false, false));
        }
        obs
    }
}

fn ssd() -> String {
    Method::Ssd.name().into()
}

/// `v` as the f64 of its shortest decimal form (0.2f32 becomes 0.2, not 0.20000000298...).
fn decimal(v: f32) -> f64 {
    v.to_string().parse().unwrap_or(v as f64)
}

/// The metrics of a Maze2D evaluation (one report per protocol).
pub fn maze_point(target_v: f32, reports: &[EvalReport]) -> SweepPoint {
    let values = reports
        .iter()
        .map(|r| MetricValue {
            metric: if r.protocol == "single-task" {
                Metric::MazeSingle
            } else {
                Metric::MazeMulti
            },
            value: r.mean,
            stderr: r.stderr,
        })
        .collect();
    SweepPoint { target_v, values }
}

/// The metrics of a Fetch evaluation.
pub fn fetch_point(target_v: f32, r: &FetchEvalReport) -> SweepPoint {
    let m = |metric, value, stderr| MetricValue { metric, value, stderr };
    SweepPoint {
        target_v,
        values: vec![
            m(Metric::FetchSuccess, r.success, r.success_stderr),
            m(Metric::FetchReturn, r.discounted_return, r.return_stderr),
            m(Metric::FetchFinalDistance, r.final_distance, r.distance_stderr),
        ],
    }
}

/// The learning curve of a run: its `metrics.jsonl` lines' diffusion and critic losses.
pub fn learning_curve(
    run_dir: &Path,
    experiment: &str,
    seed: u64,
) -> Result<Curve, ReproduceError> {
    let path = run_dir.join("metrics.jsonl");
    let text = std::fs::read_to_string(&path).map_err(io(&path))?;
    let mut points = Vec::new();
    for (n, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let bad = |what: &str| ReproduceError::File {
            path: path.clone(),
            message: format!("line {}: {what}", n + 1),
        };
        let value: serde_json::Value =
            serde_json::from_str(line).map_err(|e| bad(&format!("not JSON ({e})")))?;
        // Evaluation lines carry no training metrics.
        let Some(m) = value.get("metrics") else { continue };
        let get = |key: &str| m.get(key).and_then(serde_json::Value::as_f64);
        let (Some(step), Some(diffusion_loss), Some(critic_loss)) =
            (get("step"), get("diffusion_loss"), get("critic_loss"))
        else {
            return Err(bad("a metrics line without step, diffusion_loss and critic_loss"));
        };
        points.push(CurvePoint { step: step as u64, diffusion_loss, critic_loss });
    }
    Ok(Curve { experiment: experiment.to_string(), seed, points })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(dir: &Path) -> Grid {
        Grid {
            profile: "smoke".into(),
            experiments: vec!["maze2d-umaze".into(), "fetch-push".into()],
            methods: vec![Method::Ssd],
            seeds: vec![0, 3],
            configs: dir.to_path_buf(),
            runs: dir.join("runs"),
            sets: vec!["train.backend=ndarray".into()],
            sweep_episodes: None,
            sweep: true,
        }
    }

    #[test]
    fn a_grid_names_one_run_per_experiment_and_seed() {
        let dir = tempfile::tempdir().unwrap();
        let g = grid(dir.path());
        assert!(
            matches!(g.runs(), Err(ReproduceError::UnknownExperiment { .. })),
            "configs are missing"
        );
        for e in &g.experiments {
            std::fs::write(dir.path().join(format!("{e}.toml")), "").unwrap();
        }
        let runs = g.runs().unwrap();
        let names: Vec<(usize, &str, u64)> =
            runs.iter().map(|r| (r.index, r.experiment.as_str(), r.seed)).collect();
        assert_eq!(
            names,
            [
                (0, "maze2d-umaze", 0),
                (1, "maze2d-umaze", 3),
                (2, "fetch-push", 0),
                (3, "fetch-push", 3)
            ]
        );
        assert_eq!(runs[1].dir, dir.path().join("runs/maze2d-umaze/smoke-seed3"));
        assert_eq!(
            runs[1].sets,
            ["train.backend=ndarray", "train.seed=3", "sampler.seed=3", "eval.at_end=false"]
        );
        assert_eq!(runs[3].eval_path(Some(0.025)), runs[3].dir.join("eval/v0.025.json"));
    }

    #[test]
    fn a_baseline_runs_on_its_environments_with_its_settings_before_the_grids() {
        let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        let g =
            Grid { methods: vec![Method::Ssd, Method::Diffuser], configs, ..grid(Path::new("/r")) };
        let runs = g.runs().unwrap();
        let names: Vec<(&str, Method, u64)> =
            runs.iter().map(|r| (r.experiment.as_str(), r.method, r.seed)).collect();
        assert_eq!(
            names,
            [
                ("maze2d-umaze", Method::Ssd, 0),
                ("maze2d-umaze", Method::Ssd, 3),
                ("maze2d-umaze", Method::Diffuser, 0),
                ("maze2d-umaze", Method::Diffuser, 3),
                ("fetch-push", Method::Ssd, 0),
                ("fetch-push", Method::Ssd, 3),
            ],
            "Diffuser is Maze2D's"
        );
        let diffuser = &runs[3];
        assert_eq!(diffuser.dir, Path::new("/r/runs/maze2d-umaze/diffuser-smoke-seed3"));
        assert_eq!(diffuser.sets[0], "diffusion.prompts=\"none\"");
        assert_eq!(diffuser.sets[diffuser.sets.len() - 4], "train.backend=ndarray");
        let config = g.config(diffuser).unwrap();
        assert_eq!((config.sampler.horizon, config.train.seed), (128, 3));
        assert!(
            "hdmi"
                .parse::<Method>()
                .unwrap_err()
                .contains("ssd, iql, diffuser, diffuser-her, diffuser-am, dd, gcsl")
        );
        let fetch = Grid { methods: vec!["gofar".parse().unwrap()], ..g };
        let runs = fetch.runs().unwrap();
        assert_eq!(runs.len(), 2, "GoFAR is Fetch's");
        assert_eq!(runs[0].dir, Path::new("/r/runs/fetch-push/gofar-smoke-seed0"));
    }

    #[test]
    fn the_paper_profiles_plan_with_the_papers_target_values_and_protocol() {
        let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        for experiment in EXPERIMENTS {
            let path = configs.join(format!("{experiment}.toml"));
            let paper = ExperimentConfig::load(&path).unwrap().resolve(Some("paper"), &[], &path);
            let v = ssd_report::paper_target_v(experiment).unwrap() as f32;
            let paper = paper.unwrap();
            assert_eq!(paper.eval.target_v, v, "{experiment}");
            // And with the paper's protocol: one plan per replanning, on Fetch every step.
            assert_eq!(paper.eval.plan_candidates.unwrap_or(1), 1, "{experiment}");
            if let EnvKind::Fetch(_) = paper.env_kind() {
                let every = paper.eval.replan_every(paper.env_kind(), paper.sampler.horizon);
                assert_eq!(every, 1, "{experiment}");
            }
        }
    }

    #[test]
    fn seeds_are_a_count_or_a_list() {
        assert_eq!(parse_seeds("3").unwrap(), [0, 1, 2]);
        assert_eq!(parse_seeds("0,3").unwrap(), [0, 3]);
        // One seed as a list, as the grid passes it on to its tasks.
        assert_eq!(parse_seeds("4,").unwrap(), [4]);
        let zero = parse_seeds("0").unwrap_err();
        assert!(zero.contains("no seeds") && zero.contains("--seeds 0,"), "{zero}");
        assert_eq!(parse_seeds("0,").unwrap(), [0]);
        assert!(parse_seeds("two").unwrap_err().contains("expected a count"));
        assert!(parse_seeds("1,x").unwrap_err().contains("a list"));
        for seeds in [vec![0], vec![3], vec![0, 1], vec![2, 5, 7]] {
            assert_eq!(parse_seeds(&seeds_flag(&seeds)).unwrap(), seeds);
        }
    }

    #[test]
    fn a_record_gives_main_and_sweep_observations() {
        let point = |v: f32, value: f64| SweepPoint {
            target_v: v,
            values: vec![MetricValue { metric: Metric::MazeSingle, value, stderr: 1.0 }],
        };
        let record = RunRecord {
            experiment: "maze2d-umaze".into(),
            method: "ssd".into(),
            seed: 2,
            profile: "smoke".into(),
            steps: 20,
            main: point(0.8, 110.0),
            episodes: 4,
            sweep: vec![point(0.1, 90.0), point(0.2, 95.0)],
            one_plan: Some(point(0.8, 60.0)),
            train_seconds: 1.0,
            eval_seconds: 1.0,
        };
        let obs = record.observations();
        assert_eq!(obs.len(), 4);
        assert!(obs[0].main && !obs[0].one_plan && obs[0].target_v == 0.8 && obs[0].value == 110.0);
        assert!(obs[1].main && obs[1].one_plan && obs[1].value == 60.0, "the paper's protocol");
        assert!(!obs[3].main && obs[3].seed == 2 && obs[3].value == 95.0);
        let text = serde_json::to_string(&record).unwrap();
        assert_eq!(serde_json::from_str::<RunRecord>(&text).unwrap(), record);
        // A record written before the one-plan evaluation existed still reads.
        let old = text.replace(r#","one_plan":{"target_v":0.8,"values":[{"metric":"maze-single","value":60.0,"stderr":1.0}]}"#, "");
        assert_ne!(old, text);
        assert_eq!(serde_json::from_str::<RunRecord>(&old).unwrap().one_plan, None);
    }

    #[test]
    fn a_learning_curve_reads_the_metrics_lines() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("metrics.jsonl"),
            "{\"metrics\":{\"step\":5,\"diffusion_loss\":0.5,\"critic_loss\":0.25}}\n\
             {\"eval\":{\"mean\":1.0}}\n\
             {\"metrics\":{\"step\":10,\"diffusion_loss\":0.4,\"critic_loss\":0.2}}\n",
        )
        .unwrap();
        let curve = learning_curve(dir.path(), "maze2d-umaze", 0).unwrap();
        assert_eq!(curve.points.len(), 2);
        assert_eq!((curve.points[1].step, curve.points[1].critic_loss), (10, 0.2));
        std::fs::write(dir.path().join("metrics.jsonl"), "{\"metrics\":{\"step\":5}}\n").unwrap();
        let err = learning_curve(dir.path(), "maze2d-umaze", 0).unwrap_err().to_string();
        assert!(err.contains("line 1"), "{err}");
    }
}
