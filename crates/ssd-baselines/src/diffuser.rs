//! Diffuser (Janner et al. 2022) on Maze2D, as SSD's experiment with Diffuser's settings: an
//! unconditional trajectory model whose plans reach the goal only because it is inpainted at
//! their last step, planned once per episode and followed open loop by the same waypoint law.
//!
//! Everything else (dataset, network, noise schedule, training budget of the profile, the
//! evaluation loop) is SSD's, so the two differ only where Diffuser's paper and code
//! (`jannerm/diffuser`, branch `maze2d`, `config/maze2d.py`, `scripts/plan_maze2d.py`) do:
//!
//! | setting | SSD (quick) | Diffuser |
//! |---|---|---|
//! | prompts of the network | goal and value | none (`diffusion.prompts = "none"`) |
//! | critic | trained with goal chaining | none (`critic.updates_per_step = 0`) |
//! | episodes of the dataset | the SSD authors' segmentation | cut where the agent leaves the single-task goal |
//! | goals of the training windows | the paper's or the authors' | their own last step, inpainted there |
//! | horizon h, diffusion steps N | 64, 50 | umaze 128, 64; medium 256, 256; large 384, 256 |
//! | the network predicts | the sample (quick) | the sample |
//! | sampling noise scales | 0.5 | 1 (plain DDPM) |
//! | plans per episode | one every h / 2 steps, best of 8 | one, at the start |
//! | follower | inverse dynamics (quick) | `(wp_xy - xy) + (wp_vel - vel)`, the last waypoint at rest after the plan |
//!
//! The smoke profile keeps its 5 diffusion steps; the paper profile takes Diffuser's 2M
//! iterations at batch 32 with 2 accumulated (64), its EMA every 10 steps from step 2000.

use ssd_env::MazeLayout;

/// Diffuser's horizon `h` (a plan has `h + 1` states) and diffusion steps `N` on `layout`.
pub fn horizon_and_steps(layout: MazeLayout) -> (usize, usize) {
    match layout {
        MazeLayout::Umaze => (128, 64),
        MazeLayout::Medium => (256, 256),
        MazeLayout::Large => (384, 256),
    }
}

/// The `section.key=value` overrides (TOML values) that turn SSD's experiment on `layout`,
/// resolved with `profile` (`None`: the file as written, the quick profile), into Diffuser's.
/// Apply them after the profile and before the user's own.
pub fn overrides(layout: MazeLayout, profile: Option<&str>) -> Vec<String> {
    let (horizon, steps) = horizon_and_steps(layout);
    let mut sets: Vec<String> = [
        "diffusion.prompts=\"none\"",
        "critic.updates_per_step=0",
        "sampler.diffusion_goals=\"last\"",
        "diffusion.goal_inpaint_offset=0",
        "diffusion.prediction=\"sample\"",
        "diffusion.init_noise_scale=1.0",
        "diffusion.step_noise_scale=1.0",
        "eval.follower=\"waypoint\"",
        "eval.plan_once=true",
        "eval.plan_candidates=1",
    ]
    .map(String::from)
    .to_vec();
    sets.push(format!("sampler.horizon={horizon}"));
    // Diffuser's episodes: the stream cut each time the agent leaves the single-task goal,
    // at most its max_path_length long.
    let (i, j) = layout.grid().goal_cell().expect("built-in layouts have a goal cell");
    sets.push(format!(
        "dataset.segmentation={{rule=\"leave-goal-region\",goal=[{i}.0,{j}.0],radius=0.5,max_len=40000}}"
    ));
    match profile {
        Some("smoke") => {}
        Some("paper") => {
            sets.push(format!("diffusion.n_timesteps={steps}"));
            sets.extend(
                [
                    "train.steps=2000000",
                    "sampler.batch_size=64",
                    "ema.every=10",
                    "ema.start_step=2000",
                ]
                .map(String::from),
            );
        }
        _ => sets.push(format!("diffusion.n_timesteps={steps}")),
    }
    sets
}

/// The Q that guides Diffuser's sampling in the SSD paper's Diffuser-HER and Diffuser-AM.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GuideCritic {
    /// Hindsight relabelling alone: a goal beyond the window has target 0
    /// (`critic.target = "in-window-only"`).
    Her,
    /// Actionable Models' goal chaining (`critic.target = "goal-chaining"`, SSD's critic).
    Am,
}

/// Diffuser-HER and Diffuser-AM: Diffuser's overrides ([`overrides`]) with a critic trained
/// beside the unconditional model (SSD's critic settings, its target as `critic` says) that
/// guides the sampling by classifier guidance, Diffuser's `scale = 0.1`, 2 gradient steps per
/// reverse step, none below step 2 (the SSD paper's appendix: "the same hyperparameters as the
/// official code"). The guide function is the plan's summed `min(Q1, Q2)` toward the goal
/// ([`ssd_plan::Planner::with_guide`]); the paper does not say how it builds `J` from `Q`.
pub fn guided_overrides(
    layout: MazeLayout,
    profile: Option<&str>,
    critic: GuideCritic,
) -> Vec<String> {
    let mut sets = overrides(layout, profile);
    sets.retain(|s| s != "critic.updates_per_step=0");
    sets.push("eval.guide={scale=0.1,steps=2,stop_below=2}".into());
    sets.push(match critic {
        GuideCritic::Her => "critic.target=\"in-window-only\"".into(),
        GuideCritic::Am => "critic.target=\"goal-chaining\"".into(),
    });
    sets
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_horizon_follows_the_maze_and_the_smoke_profile_keeps_its_diffusion_steps() {
        let quick = overrides(MazeLayout::Large, None);
        assert!(quick.contains(&"sampler.horizon=384".to_string()));
        assert!(quick.contains(&"diffusion.n_timesteps=256".to_string()));
        let smoke = overrides(MazeLayout::Umaze, Some("smoke"));
        assert!(smoke.contains(&"sampler.horizon=128".to_string()));
        assert!(!smoke.iter().any(|s| s.starts_with("diffusion.n_timesteps")));
        assert!(
            overrides(MazeLayout::Umaze, Some("paper")).contains(&"train.steps=2000000".into())
        );
        let cut = "dataset.segmentation={rule=\"leave-goal-region\",goal=[7.0,9.0],radius=0.5,max_len=40000}";
        assert!(quick.contains(&cut.to_string()), "{quick:?}");
    }

    #[test]
    fn the_guided_variants_train_a_critic_and_guide_by_it() {
        let her = guided_overrides(MazeLayout::Umaze, None, GuideCritic::Her);
        assert!(!her.iter().any(|s| s.starts_with("critic.updates_per_step")), "{her:?}");
        assert!(her.contains(&"critic.target=\"in-window-only\"".to_string()));
        assert!(her.iter().any(|s| s.starts_with("eval.guide=")));
        let am = guided_overrides(MazeLayout::Umaze, None, GuideCritic::Am);
        assert!(am.contains(&"critic.target=\"goal-chaining\"".to_string()));
        assert!(am.contains(&"sampler.horizon=128".to_string()));
    }
}
