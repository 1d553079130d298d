//! The critic's regression target `y(x, g')` (paper, equation 5), built per row on the host.
//!
//! For a window `s_{t:t+h}` and relabelled goal `g'`:
//!
//! - if `g' = psi(s_{t+k})` for a `k` in the window: `y = gamma^(k-1)` (reached in `k` steps);
//! - otherwise, by [`TargetKind`]: `gamma^n * Q'(s_{t+n}, a', g')` (goal chaining, `n` =
//!   [`crate::CriticConfig::chain_steps`], the paper's 1),
//!   `max_{k'} gamma^k' Q'(s_{t+k'}, a'_{k'}, g')` (the naive target), or `0` (no chaining).
//!
//! `Q'` is the target network, its two heads combined by [`crate::TargetHeads`].

use crate::config::TargetKind;

/// Where a relabelled goal lies relative to its window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RelabelledGoal {
    /// `g' = psi(s_{t+k})`, `0 <= k <= h`: a successful sub-trajectory (`k = 0`: the state is
    /// already at the goal, target 1).
    InWindow {
        /// Steps from `s_t` to the goal state.
        k: usize,
    },
    /// `g'` comes from elsewhere in the dataset: the target bootstraps.
    Outside,
}

impl RelabelledGoal {
    /// From a sampler's goal step (`k`, or a negative number for a goal outside the window).
    pub fn from_goal_step(step: i32) -> Self {
        match usize::try_from(step) {
            Ok(k) => RelabelledGoal::InWindow { k },
            Err(_) => RelabelledGoal::Outside,
        }
    }
}

/// The bootstrapped estimates a row's target may use, from the target network.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bootstrap<'a> {
    /// Not needed (in-window rows, or [`TargetKind::InWindowOnly`]).
    None,
    /// `Q'(s_{t+n}, a', g')` for goal chaining `n` steps ahead (the paper: `n = 1`).
    Chained {
        /// `n`, the steps from `s_t` to the bootstrapped state.
        steps: usize,
        /// The target heads' estimate there.
        q: f32,
    },
    /// `Q'(s_{t+k'}, a'_{k'}, g')` for `k' = 1, 2, ...` for the naive max-over-k target.
    Later(&'a [f32]),
}

/// The target `y` of one row.
pub fn target_value(
    goal: RelabelledGoal,
    kind: TargetKind,
    gamma: f64,
    bootstrap: Bootstrap,
) -> f32 {
    match goal {
        RelabelledGoal::InWindow { k } => gamma.powi(k.saturating_sub(1) as i32) as f32,
        RelabelledGoal::Outside => match (kind, bootstrap) {
            (TargetKind::InWindowOnly, _) => 0.0,
            (TargetKind::GoalChaining, Bootstrap::Chained { steps, q }) => {
                (gamma.powi(steps as i32) * q as f64) as f32
            }
            (TargetKind::MaxOverK, Bootstrap::Later(qs)) => qs
                .iter()
                .enumerate()
                .map(|(i, &q)| (gamma.powi(i as i32 + 1) * q as f64) as f32)
                .fold(f32::NEG_INFINITY, f32::max),
            (kind, bootstrap) => {
                panic!("target {kind:?} for an outside goal needs its bootstrap, got {bootstrap:?}")
            }
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GAMMA: f64 = 0.98;

    #[test]
    fn an_in_window_goal_is_worth_gamma_to_the_steps_before_it() {
        // Reached at the next state (k = 1): y = 1; at the end of an h = 64 window: 0.98^63.
        let y = |k| {
            target_value(
                RelabelledGoal::InWindow { k },
                TargetKind::GoalChaining,
                GAMMA,
                Bootstrap::None,
            )
        };
        assert_eq!(y(1), 1.0);
        assert!((y(2) - 0.98).abs() < 1e-7);
        assert!((y(64) - 0.98f64.powi(63) as f32).abs() < 1e-6);
        // The in-window target ignores any bootstrap and the target kind.
        for kind in [TargetKind::MaxOverK, TargetKind::InWindowOnly] {
            let v = target_value(
                RelabelledGoal::InWindow { k: 3 },
                kind,
                GAMMA,
                Bootstrap::Chained { steps: 1, q: 0.1 },
            );
            assert!((v - 0.9604).abs() < 1e-6);
        }
    }

    #[test]
    fn an_outside_goal_chains_at_the_next_state_or_n_steps_on() {
        let chain = |steps| {
            target_value(
                RelabelledGoal::Outside,
                TargetKind::GoalChaining,
                GAMMA,
                Bootstrap::Chained { steps, q: 0.5 },
            )
        };
        assert!((chain(1) - 0.49).abs() < 1e-7);
        assert!((chain(16) - 0.98f32.powi(16) * 0.5).abs() < 1e-6);
        let v =
            target_value(RelabelledGoal::Outside, TargetKind::InWindowOnly, GAMMA, Bootstrap::None);
        assert_eq!(v, 0.0);
    }

    #[test]
    fn the_naive_target_takes_the_best_discounted_later_estimate() {
        // gamma^1 * 0.5 = 0.49, gamma^2 * 0.9 = 0.864, gamma^3 * 0.2 = 0.188: the max is at k' = 2.
        let qs = [0.5, 0.9, 0.2];
        let v = target_value(
            RelabelledGoal::Outside,
            TargetKind::MaxOverK,
            GAMMA,
            Bootstrap::Later(&qs),
        );
        assert!((v - 0.98 * 0.98 * 0.9).abs() < 1e-6, "{v}");
        // It is never below the goal-chaining target with the same first estimate.
        let chained = target_value(
            RelabelledGoal::Outside,
            TargetKind::GoalChaining,
            GAMMA,
            Bootstrap::Chained { steps: 1, q: 0.5 },
        );
        assert!(v >= chained);
    }

    #[test]
    fn goal_steps_from_the_sampler_map_to_relabelled_goals() {
        // The sampler writes k >= 1 for an in-window goal and -1 for an outside one; a padded
        // window (goal at its last step, k = h) is still in-window.
        assert_eq!(RelabelledGoal::from_goal_step(1), RelabelledGoal::InWindow { k: 1 });
        assert_eq!(RelabelledGoal::from_goal_step(64), RelabelledGoal::InWindow { k: 64 });
        assert_eq!(RelabelledGoal::from_goal_step(-1), RelabelledGoal::Outside);
        assert_eq!(RelabelledGoal::from_goal_step(0), RelabelledGoal::InWindow { k: 0 });
        let at_goal = RelabelledGoal::InWindow { k: 0 };
        assert_eq!(target_value(at_goal, TargetKind::GoalChaining, GAMMA, Bootstrap::None), 1.0);
    }
}
