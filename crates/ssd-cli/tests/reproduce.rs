//! `ssd reproduce-tables --profile smoke` end to end: every experiment of the paper's tables
//! trains (tiny), evaluates over the target values, and every table and figure renders from
//! those real runs; a second invocation skips the complete runs.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn ssd(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ssd"))
        .current_dir(dir)
        .args(args)
        .env("RUST_LOG", "info")
        .output()
        .expect("the ssd binary runs")
}

fn text(out: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr))
}

fn configs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs").canonicalize().unwrap()
}

/// A copy of the `configs` folder in `to` whose Push smoke profile has `with` in place of its
/// `eval.plan_candidates = 2` line.
fn push_edited(configs: &str, to: &Path, with: &str) -> PathBuf {
    std::fs::create_dir(to).unwrap();
    for entry in std::fs::read_dir(configs).unwrap() {
        let path = entry.unwrap().path();
        let mut text = std::fs::read_to_string(&path).unwrap();
        if path.file_name().unwrap() == "fetch-push.toml" {
            text = text.replace("eval.plan_candidates = 2", with);
        }
        std::fs::write(to.join(path.file_name().unwrap()), text).unwrap();
    }
    to.to_path_buf()
}

#[test]
fn the_smoke_profile_renders_every_table_and_figure_from_real_runs() {
    let dir = tempfile::tempdir().unwrap();
    let configs = configs();
    let configs = configs.to_str().unwrap();
    let flags = [
        &["reproduce-tables", "--profile", "smoke", "--configs", configs, "--jobs", "2"][..],
        &["--methods", "ssd,iql,diffuser,diffuser-her,diffuser-am,dd,gcsl,wgcsl,gofar,am,ddpg"],
    ]
    .concat();
    let out = ssd(dir.path(), &flags);
    let t = text(&out);
    assert!(out.status.success(), "{t}");
    assert!(t.contains("84 runs, 0 complete, 84 to do"), "{t}");

    let results = dir.path().join("results/smoke");
    let md = std::fs::read_to_string(results.join("tables.md")).unwrap();
    // The main tables and the target-value tables, with the paper's numbers beside ours.
    for needle in [
        "Maze2D",
        "Multi2D",
        "FetchPush",
        "144.6", // Table 1, umaze
        "0.97",  // Table 2, Push
        "19.84", // Table 3, Push
        "0.375", // final distance, Slide
        "0.0125",
        "Ours against the paper",
    ] {
        assert!(md.contains(needle), "tables.md lacks {needle:?}:\n{md}");
    }
    let tex = std::fs::read_to_string(results.join("tables.tex")).unwrap();
    assert!(tex.matches("\\begin{tabular}").count() >= 8, "{tex}");
    // Every run's record went into the observations: 7 experiments x 2 seeds, main + 7 values.
    let obs: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(results.join("observations.json")).unwrap())
            .unwrap();
    let obs = obs.as_array().unwrap();
    let maze = obs.iter().filter(|o| o["experiment"].as_str().unwrap().starts_with("maze")).count();
    let fetch = obs.len() - maze;
    // The smoke mazes plan with 2 candidates, so the main evaluation is also made with one plan
    // per replanning (the paper's protocol), in a row of its own.
    assert_eq!(
        maze,
        3 * 2 * (8 + 1 + 5) * 2,
        "3 mazes x 2 seeds x (SSD's 8 + 1 evaluations, one of IQL, Diffuser, -HER, -AM, DD) x 2 \
         protocols"
    );
    // The Maze2D baselines' columns beside SSD's, each with the paper's numbers.
    let columns = "| Environment | SSD: ours | SSD: paper | IQL: ours | IQL: paper | Diffuser: ours \
                   | Diffuser: paper | Diffuser-HER: ours | Diffuser-HER: paper | Diffuser-AM: ours \
                   | Diffuser-AM: paper | DD: ours | DD: paper |";
    assert!(md.contains(columns), "{md}");
    assert!(md.contains("| 113.9 ± 1.8 |"), "the paper's Diffuser, U-Maze: {md}");
    assert!(md.contains("U-Maze (v = 0.7; paper v = 0.2), one plan |"), "{md}");
    // The smoke Push and PickAndPlace plan with 2 candidates too: their one-plan evaluations
    // have rows of their own.
    assert_eq!(
        fetch,
        (4 * 2 * (8 + 5) + 2 * 2) * 3,
        "(4 tasks x 2 seeds x (SSD's 8 evaluations, one of each Fetch baseline) + Push's and \
         PickAndPlace's 2 one-plan evaluations each) x 3 metrics"
    );
    for task in ["Push", "PickAndPlace"] {
        let row = |l: &str| l.contains(task) && l.contains(", one plan |");
        assert!(md.lines().any(row), "{task}: {md}");
    }
    let columns =
        "| Environment | SSD: ours | SSD: paper | GCSL: ours | GCSL: paper | WGCSL: ours |";
    assert!(md.contains(columns), "{md}");
    assert!(md.contains("| 0.88 ± 0.09 |"), "the paper's GoFAR, Push: {md}");
    for stem in [
        "maze2d-target-value",
        "fetch-target-value",
        "learning-curves",
        "maze2d-umaze-plans",
        "maze2d-medium-plans",
        "maze2d-large-plans",
        "maze2d-umaze-diffuser-plans",
        "maze2d-large-dd-plans",
        "maze2d-medium-methods-plans",
    ] {
        let png = std::fs::read(results.join("figures").join(format!("{stem}.png"))).unwrap();
        assert!(png.starts_with(b"\x89PNG"), "{stem}.png");
        let svg = std::fs::read_to_string(results.join("figures").join(format!("{stem}.svg")));
        assert!(svg.unwrap().contains("<svg"), "{stem}.svg");
    }
    assert!(results.join("configs/maze2d-umaze-smoke-seed1.toml").is_file());

    // Again: nothing to do, the same tables.
    let again = ssd(dir.path(), &flags);
    assert!(again.status.success(), "{}", text(&again));
    assert!(text(&again).contains("84 complete, 0 to do"), "{}", text(&again));
    assert_eq!(std::fs::read_to_string(results.join("tables.tex")).unwrap(), tex);

    // A run whose record is gone is done again: its evaluations are reused from disk, so its
    // numbers and the tables stay the same.
    let run = dir.path().join("runs/fetch-push/smoke-seed1");
    std::fs::remove_file(run.join("reproduce.json")).unwrap();
    let redo = ssd(dir.path(), &flags);
    assert!(redo.status.success(), "{}", text(&redo));
    assert!(text(&redo).contains("83 complete, 1 to do"), "{}", text(&redo));
    assert!(run.join("reproduce.json").is_file());
    assert_eq!(std::fs::read_to_string(results.join("tables.tex")).unwrap(), tex);

    // A Fetch baseline's run keeps its whole outcome beside its record.
    let gofar = dir.path().join("runs/fetch-push/gofar-smoke-seed1");
    let outcome = std::fs::read_to_string(gofar.join("fetch-run.json")).unwrap();
    assert!(outcome.contains("\"agreement\"") && outcome.contains("\"updates\": 20"), "{outcome}");

    // A record from before the one-plan evaluation existed gets it, from its cached file.
    let record = dir.path().join("runs/maze2d-umaze/smoke-seed0/reproduce.json");
    let mut r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&record).unwrap()).unwrap();
    let one_plan = r.as_object_mut().unwrap().remove("one_plan").expect("a one-plan evaluation");
    std::fs::write(&record, r.to_string()).unwrap();
    let upgrade = ssd(dir.path(), &flags);
    assert!(text(&upgrade).contains("83 complete, 1 to do"), "{}", text(&upgrade));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&record).unwrap()).unwrap();
    assert_eq!(r["one_plan"], one_plan);
    assert_eq!(std::fs::read_to_string(results.join("tables.tex")).unwrap(), tex);

    // A profile whose evaluation settings changed: its complete runs are evaluated again from
    // their checkpoints, not retrained, reusing the evaluations it leaves as they were; back to
    // the settings before, the same tables again.
    let edited =
        push_edited(configs, &dir.path().join("configs-edited"), "eval.plan_candidates = 3");
    let push = dir.path().join("runs/fetch-push/smoke-seed0");
    let before = |f: &str| std::fs::read(push.join(f)).unwrap();
    let (metrics, one_plan) = (before("metrics.jsonl"), before("eval/one-plan.json"));
    let edited_flags: Vec<&str> =
        flags.iter().map(|&f| if f == configs { edited.to_str().unwrap() } else { f }).collect();
    // Until they are evaluated again, their records are stale: collecting leaves them out
    // rather than tabulating them beside the new protocol's.
    let stale = ssd(dir.path(), &[&edited_flags[..], &["--collect"]].concat());
    let t = text(&stale);
    assert!(!stale.status.success(), "{t}");
    assert!(t.contains("2 run(s) of the grid are not complete"), "{t}");
    assert!(t.contains("fetch-push/smoke-seed0") && t.contains("fetch-push/smoke-seed1"), "{t}");
    let obs: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(results.join("observations.json")).unwrap())
            .unwrap();
    let push_ssd = obs
        .as_array()
        .unwrap()
        .iter()
        .filter(|o| o["experiment"] == "fetch-push" && o["method"] == "ssd");
    assert_eq!(push_ssd.count(), 0, "no stale Push record tabulated");
    let changed = ssd(dir.path(), &edited_flags);
    let t = text(&changed);
    assert!(changed.status.success(), "{t}");
    assert!(t.contains("82 complete, 2 to do"), "{t}");
    let log = String::from_utf8(before("reproduce.log")).unwrap();
    assert!(log.contains("evaluating again") && log.contains("its training kept"), "{log}");
    let main: serde_json::Value =
        serde_json::from_str(&String::from_utf8(before("eval/main.json")).unwrap()).unwrap();
    assert_eq!(main["reports"][0]["candidates"], 3, "{main}");
    assert_eq!(before("metrics.jsonl"), metrics, "not retrained");
    assert_eq!(before("eval/one-plan.json"), one_plan, "one plan: reused");
    assert!(String::from_utf8(before("config.toml")).unwrap().contains("plan_candidates = 3"));
    let back = ssd(dir.path(), &flags);
    assert!(text(&back).contains("82 complete, 2 to do"), "{}", text(&back));
    assert_eq!(std::fs::read_to_string(results.join("tables.tex")).unwrap(), tex);

    // A profile whose training settings changed: its runs' records are stale (not tabulated),
    // and the grid names the setting and asks for the folders to be moved away rather than
    // tabulating or overwriting what was trained before.
    let retrain = push_edited(
        configs,
        &dir.path().join("configs-retrain"),
        "eval.plan_candidates = 2\ncritic.normalize_inputs = true",
    );
    let retrain_flags: Vec<&str> =
        flags.iter().map(|&f| if f == configs { retrain.to_str().unwrap() } else { f }).collect();
    let stale = ssd(dir.path(), &[&retrain_flags[..], &["--collect"]].concat());
    let t = text(&stale);
    assert!(!stale.status.success() && t.contains("2 run(s) of the grid are not complete"), "{t}");
    assert!(t.contains("fetch-push/smoke-seed0") && t.contains("fetch-push/smoke-seed1"), "{t}");
    let refused = ssd(dir.path(), &retrain_flags);
    let t = text(&refused);
    assert!(!refused.status.success() && t.contains("smoke-seed0 failed"), "{t}");
    let log = String::from_utf8(before("reproduce.log")).unwrap();
    assert!(log.contains("critic.normalize_inputs") && log.contains("train it anew"), "{log}");
    assert_eq!(before("metrics.jsonl"), metrics, "the trained run is left as it was");
    let back = ssd(dir.path(), &flags);
    assert!(text(&back).contains("84 complete, 0 to do"), "{}", text(&back));
    assert_eq!(std::fs::read_to_string(results.join("tables.tex")).unwrap(), tex);

    // The complete runs are kept beside the tables without their checkpoints, so that a fresh
    // clone (no run folders) resumes the grid from the committed results: nothing to do again.
    let kept = results.join("runs/maze2d-umaze/smoke-seed0");
    for file in ["reproduce.json", "config.toml", "metrics.jsonl", "eval/plans.json"] {
        assert!(kept.join(file).is_file(), "kept {file}");
    }
    assert!(!kept.join("checkpoints").exists());
    assert!(results.join("runs/fetch-push/gofar-smoke-seed1/fetch-run.json").is_file());
    std::fs::rename(dir.path().join("runs"), dir.path().join("runs-before")).unwrap();
    // One kept copy made with another config than the grid's now is trained anew.
    let stale = results.join("runs/fetch-push/smoke-seed0/config.toml");
    let config = std::fs::read_to_string(&stale).unwrap();
    std::fs::write(&stale, config.replace("episodes = 4", "episodes = 3")).unwrap();
    let fresh = ssd(dir.path(), &flags);
    let t = text(&fresh);
    assert!(fresh.status.success(), "{t}");
    assert!(t.contains("83 complete run(s) restored"), "{t}");
    assert!(t.contains("83 complete, 1 to do") && t.contains("trained anew"), "{t}");
    assert!(std::fs::read_to_string(&stale).unwrap().contains("episodes = 4"), "replaced");
    assert!(dir.path().join("runs/fetch-push/smoke-seed0/checkpoints").is_dir(), "retrained");
    assert!(!dir.path().join("runs/fetch-push/smoke-seed1/checkpoints").exists(), "restored");
}

#[test]
fn bad_grids_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let configs = configs();
    let configs = configs.to_str().unwrap();
    let base = ["reproduce-tables", "--profile", "smoke", "--configs", configs];

    let unknown = ssd(dir.path(), &[&base[..], &["--envs", "maze2d-huge"]].concat());
    assert!(!unknown.status.success());
    let t = text(&unknown);
    assert!(t.contains("maze2d-huge") && t.contains("fetch-slide"), "{t}");
    assert!(!t.contains("panicked"), "{t}");

    let profile = ssd(dir.path(), &["reproduce-tables", "--profile", "fast", "--configs", configs]);
    assert!(!profile.status.success());
    assert!(text(&profile).contains("expected smoke, quick or paper"), "{}", text(&profile));

    let seeds = ssd(dir.path(), &[&base[..], &["--seeds", "two"]].concat());
    assert!(!seeds.status.success());
    assert!(text(&seeds).contains("--seeds \"two\""), "{}", text(&seeds));

    let task = ssd(dir.path(), &[&base[..], &["--envs", "fetch-push", "--task", "2"]].concat());
    assert!(!task.status.success());
    assert!(text(&task).contains("outside the grid of 2 runs"), "{}", text(&task));

    // Collecting before any run is complete says so.
    let collect = ssd(dir.path(), &[&base[..], &["--collect"]].concat());
    assert!(!collect.status.success());
    assert!(text(&collect).contains("nothing to tabulate"), "{}", text(&collect));
}
