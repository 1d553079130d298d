//! `cargo xtask`: the project's command line.
//!
//! Thin by design: it installs the native tools the build needs (`setup`), runs the checks
//! (`test`), and hands every other command to our own release binary `ssd`, which does the work.
//! One file per job: `setup.rs` (downloads, checksums, unpacking), `main.rs` (flags, dispatch,
//! cargo invocations).

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};

mod setup;

/// Task runner of the SSD workspace. Every command first runs `setup` (idempotent: it only
/// downloads what is missing), so on a fresh machine any command works straight away.
///
/// Commands other than setup, test and bench are run by the project's release binary `ssd`;
/// `cargo xtask <command> --help` shows their flags.
#[derive(Debug, Parser)]
#[command(name = "cargo xtask", bin_name = "cargo xtask", version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Task,
}

#[derive(Debug, Subcommand)]
enum Task {
    /// Install MuJoCo 3.17.0, CMake and the Fetch models into .tools/ (from PyPI wheels,
    /// sha256-checked).
    Setup,
    /// The whole test suite: formatting, clippy -D warnings, a compile check of the wgpu and
    /// cuda features, `cargo test --release` for the workspace, (as root or with Slurm
    /// installed) the Slurm launcher against a local slurmctld + slurmd, `bench --smoke` with
    /// its PyTorch reference (burn's side alone, said so, where the disk lacks the 10 GiB
    /// PyTorch's install needs), and `gpu-check --cpu`: the command CI runs.
    Test {
        /// Extra arguments for `cargo test` (e.g. a test name filter).
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Benchmarks, written to results/bench/ (JSON and Markdown), with the PyTorch reference
    /// (installed into .tools/bench-venv first). Extra flags go to the `ssd-bench` program.
    Bench {
        /// Flags for `ssd-bench` (see `cargo xtask bench -- --help`).
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Train an experiment, e.g. `cargo xtask train maze2d-umaze` (fetches MuJoCo and generates
    /// the dataset when absent).
    #[command(disable_help_flag = true)]
    Train {
        /// Arguments for `ssd train`.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Evaluate a run's newest checkpoint, e.g. `cargo xtask eval runs/maze2d-umaze/default`.
    #[command(disable_help_flag = true)]
    Eval {
        /// Arguments for `ssd eval`.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Reproduce the paper's tables and figures into results/<profile>/, e.g.
    /// `cargo xtask reproduce-tables --profile smoke` (minutes), `--profile quick --jobs 2`, or
    /// `--profile paper --launcher slurm` on a cluster; see `cargo xtask reproduce-tables --help`.
    #[command(disable_help_flag = true)]
    ReproduceTables {
        /// Arguments for `ssd reproduce-tables`.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Generate a dataset, e.g. `cargo xtask gen-data maze2d-large` (D4RL's procedure) or
    /// `cargo xtask gen-data fetch-push` (GoFAR's random + scripted-expert mix).
    #[command(disable_help_flag = true)]
    GenData {
        /// Arguments for `ssd gen-data`.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Inspect or verify a dataset: `cargo xtask data inspect FILE`, `cargo xtask data verify FILE`.
    #[command(disable_help_flag = true)]
    Data {
        /// Arguments for `ssd data`.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Why a Maze2D run plans as it does: `cargo xtask diagnose run runs/maze2d-large/default`
    /// (its critic's value map, figures in the run's diagnostics/), or `cargo xtask diagnose
    /// critic-fit maze2d-large --set critic.gamma=0.99` (a critic trained alone, in minutes).
    #[command(disable_help_flag = true)]
    Diagnose {
        /// Arguments for `ssd diagnose`.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Train and evaluate one of the paper's baselines on our data, in SSD's evaluation loop:
    /// `cargo xtask baseline gcsl fetch-push`, `cargo xtask baseline diffuser maze2d-umaze`.
    #[command(disable_help_flag = true)]
    Baseline {
        /// Arguments for `ssd baseline`.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// The GPU check (issue 21) in two halves: here, on a CPU machine, build its bundle
    /// (gpu-check/: `ssd` and `ssd-bench` with the wgpu feature, and with `--cuda` the cuda one,
    /// stripped and gzipped, libmujoco and Debian's Vulkan loader), which a GPU machine runs
    /// with `benches/gpu-check.sh` (no toolchain, no network needed there). `--cpu` bundles the
    /// CPU build instead and runs the script here end to end at smoke sizes (the test command
    /// does).
    GpuCheck {
        /// Bundle the CPU build and run `benches/gpu-check.sh --cpu` here.
        #[arg(long, conflicts_with = "cuda")]
        cpu: bool,
        /// Build the CUDA backend in too. burn 0.22's CUDA runtime (cubecl-cuda 0.11) downloads
        /// Tracel's LLVM bundle from GitHub while it builds: this needs that network access.
        #[arg(long)]
        cuda: bool,
    },
    /// Run the `ssd` binary with any arguments.
    #[command(disable_help_flag = true)]
    Ssd {
        /// Arguments for `ssd`.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli.command) {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(task: Task) -> anyhow::Result<ExitCode> {
    let root = project_root();
    let tools = setup::setup(&root)?;
    match task {
        Task::Setup => {
            eprintln!("set-up complete: {}", tools.summary());
            Ok(ExitCode::SUCCESS)
        }
        Task::Test { args } => test(&root, &tools, &args),
        Task::Bench { args } => bench(&root, &tools, &args),
        Task::Train { args } => ssd(&root, &tools, "train", &args),
        Task::Eval { args } => ssd(&root, &tools, "eval", &args),
        Task::GenData { args } => ssd(&root, &tools, "gen-data", &args),
        Task::ReproduceTables { args } => ssd(&root, &tools, "reproduce-tables", &args),
        Task::Data { args } => ssd(&root, &tools, "data", &args),
        Task::Diagnose { args } => ssd(&root, &tools, "diagnose", &args),
        Task::Baseline { args } => ssd(&root, &tools, "baseline", &args),
        Task::GpuCheck { cpu, cuda } => gpu_check(&root, &tools, cpu, cuda),
        Task::Ssd { args } => match args.split_first() {
            Some((cmd, rest)) => ssd(&root, &tools, cmd, rest),
            None => ssd(&root, &tools, "--help", &[]),
        },
    }
}

/// The workspace root (the parent of this crate's folder).
fn project_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives in the workspace")
        .to_path_buf()
}

/// `cargo` with the environment our build needs.
fn cargo(root: &Path, tools: &setup::Tools) -> Command {
    let mut cmd =
        Command::new(std::env::var_os("CARGO").unwrap_or_else(|| OsString::from("cargo")));
    cmd.current_dir(root);
    tools.apply_env(&mut cmd);
    cmd
}

fn status(cmd: &mut Command, what: &str) -> anyhow::Result<bool> {
    let st = cmd.status().with_context(|| format!("could not start {what}"))?;
    Ok(st.success())
}

fn test(root: &Path, tools: &setup::Tools, extra: &[String]) -> anyhow::Result<ExitCode> {
    let python_path = setup::setup_test_python(root)?;
    let steps: [(&str, Vec<&str>); 4] = [
        ("cargo fmt --check", vec!["fmt", "--all", "--", "--check"]),
        (
            "cargo clippy",
            vec![
                "clippy",
                "--workspace",
                "--all-targets",
                "--release",
                "--locked",
                "--",
                "-D",
                "warnings",
            ],
        ),
        // The GPU backends are optional features of ssd-model (the crates above only forward
        // them): check that its code still compiles with both (no GPU or CUDA toolkit needed).
        // DOCS_RS=1 makes CubeCL's LLVM bundler skip its download from GitHub, which this
        // check does not need (it links nothing) and CI cannot reach; see `gpu_check`.
        (
            "cargo check (wgpu and cuda features)",
            vec!["check", "-p", "ssd-model", "--features", "wgpu,cuda", "--release", "--locked"],
        ),
        ("cargo test", vec!["test", "--workspace", "--release", "--locked"]),
    ];
    for (what, args) in steps {
        eprintln!("==> {what}");
        let mut cmd = cargo(root, tools);
        cmd.args(&args);
        if what == "cargo test" {
            cmd.args(extra);
            cmd.env("SSD_TEST_PYTHONPATH", &python_path);
        }
        if what.starts_with("cargo check") {
            cmd.env("DOCS_RS", "1");
        }
        if !status(&mut cmd, what)? {
            bail!("{what} failed");
        }
    }
    if extra.is_empty() {
        slurm_test(root, tools)?;
        let mut smoke = vec!["--smoke".to_string()];
        let free = setup::free_gib(&root.join(".tools"))?;
        if setup::bench_python_ready(root) || free >= setup::BENCH_TORCH_NEEDS_GIB {
            eprintln!(
                "==> cargo xtask bench --smoke (every benchmark for a moment, PyTorch beside)"
            );
        } else {
            // PyTorch's CUDA wheel does not fit: the burn side still runs, and says so.
            eprintln!(
                "==> cargo xtask bench --smoke --no-torch (every benchmark for a moment; the \
                 PyTorch side is SKIPPED: its install needs {:.0} GiB free, this disk has {free:.1})",
                setup::BENCH_TORCH_NEEDS_GIB
            );
            smoke.push("--no-torch".to_string());
        }
        let code = bench(root, tools, &smoke)?;
        if code != ExitCode::SUCCESS {
            bail!("the benchmark smoke run failed");
        }
        eprintln!(
            "==> cargo xtask gpu-check --cpu (the GPU check's script, end to end on the CPU)"
        );
        if gpu_check(root, tools, true, false)? != ExitCode::SUCCESS {
            bail!("the GPU check's script failed on the CPU");
        }
    }
    eprintln!("all checks passed");
    Ok(ExitCode::SUCCESS)
}

/// `ssd-bench` with the PyTorch reference's Python (`SSD_BENCH_PYTHON`), made first when missing
/// (unless `--no-torch` is among the flags).
fn bench(root: &Path, tools: &setup::Tools, args: &[String]) -> anyhow::Result<ExitCode> {
    let mut args = args.to_vec();
    let everything = !args
        .iter()
        .any(|a| ["--smoke", "--help", "-h"].contains(&a.as_str()) || a.starts_with("--suite"));
    if !args.iter().any(|a| a == "--no-torch" || a == "--help" || a == "-h") {
        let python = setup::setup_bench_python(root)?;
        args.insert(0, format!("--python={}", python.display()));
    }
    let code = program(root, tools, "ssd-bench", &args)?;
    if everything && code == ExitCode::SUCCESS {
        // The input fuzzer at full strength (CI runs 300 cases per target in the tests).
        eprintln!("==> fuzzing configs, --set and HDF5 readers: 10,000 cases each");
        let mut cmd = cargo(root, tools);
        cmd.args(["test", "--release", "--locked", "-p", "ssd-train", "--test", "fuzz"]);
        cmd.env("SSD_FUZZ_CASES", "10000");
        if !status(&mut cmd, "the fuzz run")? {
            bail!("the fuzz run found a panic or a hang");
        }
    }
    Ok(code)
}

/// `reproduce-tables --launcher slurm` against a real single-node Slurm (`tests/slurm/run.sh`):
/// where Slurm is installed, or where we are root and can install it with apt (CI); skipped
/// otherwise, with a message.
fn slurm_test(root: &Path, tools: &setup::Tools) -> anyhow::Result<()> {
    let has = |prog: &str| {
        Command::new("sh")
            .args(["-c", &format!("command -v {prog}")])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    let is_root = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    let installed = ["slurmctld", "slurmd", "munged", "sbatch"].iter().all(|p| has(p));
    let installable = is_root && has("apt-get");
    if !(installed || installable) {
        eprintln!(
            "==> Slurm test skipped: it needs slurmctld, slurmd, munged and sbatch, or root and \
             apt-get to install them (run tests/slurm/run.sh target/release/ssd yourself)"
        );
        return Ok(());
    }
    eprintln!("==> Slurm test (reproduce-tables --launcher slurm on a local slurmctld + slurmd)");
    let target =
        std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), PathBuf::from);
    let mut cmd = Command::new("bash");
    cmd.current_dir(root).arg("tests/slurm/run.sh").arg(target.join("release").join("ssd"));
    tools.apply_env(&mut cmd);
    if !status(&mut cmd, "the Slurm test")? {
        bail!("the Slurm test failed");
    }
    Ok(())
}

/// The folder of the GPU check's bundle (git-ignored).
const GPU_BUNDLE: &str = "gpu-check";

/// `cargo xtask gpu-check`: builds the bundle that `benches/gpu-check.sh` runs (the wgpu
/// backend, and the CUDA one with `cuda`); with `cpu`, from the CPU build, and runs the script
/// here.
fn gpu_check(root: &Path, tools: &setup::Tools, cpu: bool, cuda: bool) -> anyhow::Result<ExitCode> {
    let backends: &[&str] = match (cpu, cuda) {
        (true, _) => &[],
        (false, false) => &["wgpu"],
        (false, true) => &["cuda", "wgpu"],
    };
    let mut build = cargo(root, tools);
    build.args(["build", "--release", "--locked", "-p", "ssd-cli", "-p", "ssd-bench", "--bins"]);
    if !backends.is_empty() {
        let features: Vec<String> = backends
            .iter()
            .flat_map(|b| [format!("ssd-cli/{b}"), format!("ssd-bench/{b}")])
            .collect();
        build.args(["--features", &features.join(",")]);
    }
    if !status(&mut build, "cargo build")? {
        bail!("building the GPU check's binaries failed");
    }
    let bundle = root.join(GPU_BUNDLE);
    for sub in ["bin", "lib", "deb"] {
        let dir = bundle.join(sub);
        if dir.exists() {
            std::fs::remove_dir_all(&dir).with_context(|| format!("clearing {}", dir.display()))?;
        }
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let target =
        std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), PathBuf::from);
    for bin in ["ssd", "ssd-bench"] {
        pack_binary(&target.join("release").join(bin), &bundle.join("bin"))?;
    }
    // Which GPU backends the binaries have, for the script (none: the CPU build).
    std::fs::write(bundle.join("bin/backends.txt"), format!("{}\n", backends.join(" ")))?;
    let lib = tools.mujoco_lib.join("libmujoco.so.3.17.0");
    std::fs::copy(&lib, bundle.join("lib/libmujoco.so.3.17.0"))
        .with_context(|| format!("copying {}", lib.display()))?;
    if !cpu {
        // wgpu needs a Vulkan loader, which a bare GPU image may lack (best effort).
        let got = Command::new("apt-get")
            .args(["download", "libvulkan1"])
            .current_dir(bundle.join("deb"))
            .status()
            .is_ok_and(|s| s.success());
        if !got {
            eprintln!("note: no Vulkan loader bundled (apt-get download libvulkan1 failed)");
        }
    }
    let size = dir_bytes(&bundle.join("bin"))? + dir_bytes(&bundle.join("lib"))?;
    eprintln!("bundle: {} ({:.1} MiB)", bundle.display(), size as f64 / (1 << 20) as f64);
    if !cpu {
        eprintln!(
            "on the GPU machine, from the project folder with {GPU_BUNDLE}/ beside it: \
             benches/gpu-check.sh   (results in $OUT or {GPU_BUNDLE}/out; docs/performance.md)"
        );
        return Ok(ExitCode::SUCCESS);
    }
    let mut run = Command::new("bash");
    run.current_dir(root).args(["benches/gpu-check.sh", "--cpu"]);
    if setup::bench_python_ready(root) {
        run.arg("--python").arg(root.join(".tools/bench-venv/bin/python"));
    } else {
        run.arg("--no-torch");
    }
    run.env("OUT", bundle.join("out-cpu"));
    Ok(if status(&mut run, "benches/gpu-check.sh")? {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// Copies `exe` into `dir` as `<name>.gz`, stripped of its symbols where `strip` exists.
fn pack_binary(exe: &Path, dir: &Path) -> anyhow::Result<()> {
    let name = exe.file_name().context("a binary has a file name")?.to_string_lossy().to_string();
    let plain = dir.join(&name);
    let stripped =
        Command::new("strip").arg("-o").arg(&plain).arg(exe).status().is_ok_and(|s| s.success());
    if !stripped {
        std::fs::copy(exe, &plain).with_context(|| format!("copying {}", exe.display()))?;
    }
    let gz = Command::new("gzip").arg("-6").arg("-f").arg(&plain).status();
    if !gz.is_ok_and(|s| s.success()) {
        bail!("gzip {} failed (is gzip installed?)", plain.display());
    }
    Ok(())
}

/// The bytes of the files directly in `dir`.
fn dir_bytes(dir: &Path) -> anyhow::Result<u64> {
    let mut total = 0;
    for entry in std::fs::read_dir(dir)? {
        total += entry?.metadata()?.len();
    }
    Ok(total)
}

/// Builds the release `ssd` binary and runs `ssd <command> <args>` in the project folder.
fn ssd(
    root: &Path,
    tools: &setup::Tools,
    command: &str,
    args: &[String],
) -> anyhow::Result<ExitCode> {
    let args: Vec<String> =
        std::iter::once(command.to_string()).chain(args.iter().cloned()).collect();
    program(root, tools, "ssd", &args)
}

/// Builds release binary `bin` of package `package` and runs it with `args` in the project
/// folder, with the tools' environment.
fn program(
    root: &Path,
    tools: &setup::Tools,
    bin: &str,
    args: &[String],
) -> anyhow::Result<ExitCode> {
    // Both programs in one build: Cargo resolves the features of a build's packages together,
    // and the benchmarks alone (without ssd-cli's plotters) would enable fewer features of the
    // dependencies they share, so that burn would be compiled a second time for them.
    let mut build = cargo(root, tools);
    build.args(["build", "--release", "--locked", "-p", "ssd-cli", "-p", "ssd-bench", "--bins"]);
    if !status(&mut build, "cargo build")? {
        bail!("building the {bin} binary failed");
    }
    let target =
        std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), PathBuf::from);
    let exe = target.join("release").join(bin);
    let mut cmd = Command::new(&exe);
    cmd.current_dir(root).args(args);
    tools.apply_env(&mut cmd);
    let st = cmd.status().with_context(|| format!("could not start {}", exe.display()))?;
    Ok(match st.code() {
        Some(0) => ExitCode::SUCCESS,
        Some(c) => ExitCode::from(c.clamp(1, 255) as u8),
        None => ExitCode::FAILURE,
    })
}
