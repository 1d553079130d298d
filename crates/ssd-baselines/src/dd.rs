//! Decision Diffuser (Ajay et al. 2023) on Maze2D as the SSD authors run it for their Table 1
//! (`dc/dd.py`, `eval_dd.py`): a goal- and value-conditioned trajectory model with
//! classifier-free guidance, conditioned on the window's mean value toward its own last step,
//! planned once per episode and followed open loop.
//!
//! As for [`crate::diffuser`], this is SSD's experiment with DD's settings, so the two differ only
//! where DD does:
//!
//! | setting | SSD (quick) | DD |
//! |---|---|---|
//! | conditioning | goal and value prompts | the same prompts, classifier-free guidance: dropped with probability 0.25 in training, `w = 1.2` in sampling |
//! | value condition | `Q(s_t, a_t, g)` of the first step | the mean of `min(Q1, Q2)(s_i, a_i, g)` over the window |
//! | goals of the training windows | the profile's (the paper's or the authors') | their own last step, inpainted there |
//! | plans per episode | one every h / 2 steps, best of 8 | one, at the start |
//! | follower | inverse dynamics (quick) | the waypoint law, the last waypoint at rest after the plan |
//!
//! Horizon (64), diffusion steps (50), the sampling noise scale (0.5) and the critic are SSD's:
//! the authors' DD uses the same numbers, and its critic is a goal-relabelled twin Q like ours.

/// The `section.key=value` overrides (TOML values) that turn SSD's Maze2D experiment into DD's;
/// the same for every maze and profile. Apply them after the profile and before the user's own.
pub fn overrides() -> Vec<String> {
    [
        "diffusion.guidance={drop_prob=0.25,weight=1.2}",
        "train.condition_value=\"window-mean\"",
        "sampler.diffusion_goals=\"last\"",
        "diffusion.goal_inpaint_offset=0",
        "diffusion.init_noise_scale=0.5",
        "diffusion.step_noise_scale=0.5",
        "eval.follower=\"waypoint\"",
        "eval.plan_once=true",
        "eval.plan_candidates=1",
    ]
    .map(String::from)
    .to_vec()
}
