//! How a plan's waypoints become actions on Maze2D: the authors' PD law or the paper's inverse
//! dynamics model, and the authors' goal hold.

use crate::inverse::InverseDynamics;

/// How a plan's waypoints become actions.
#[derive(Debug, Clone)]
pub enum Follower {
    /// The authors' PD law, [`waypoint_action`].
    Waypoint,
    /// The paper's inverse dynamics model `a = F(s, wp)`.
    InverseDynamics(Box<InverseDynamics>),
    /// No waypoints: the plan's own actions (a policy's plans of one action, e.g. IQL's).
    PlanActions,
}

impl Follower {
    /// The name used in configs and reports.
    pub fn name(&self) -> &'static str {
        match self {
            Follower::Waypoint => "waypoint",
            Follower::InverseDynamics(_) => "inverse-dynamics",
            Follower::PlanActions => "plan-actions",
        }
    }
}

/// The authors' plan follower: `(wp_xy - xy) + (wp_vel - vel)` toward the waypoint
/// `wp = [x, y, vx, vy]`.
pub fn waypoint_action(xy: [f64; 2], vel: [f64; 2], wp: [f64; 4]) -> [f64; 2] {
    [(wp[0] - xy[0]) + (wp[2] - vel[0]), (wp[1] - xy[1]) + (wp[3] - vel[1])]
}

/// The authors' goal hold: `10 (goal - xy) - vel`.
pub fn goal_hold_action(xy: [f64; 2], vel: [f64; 2], goal: [f64; 2]) -> [f64; 2] {
    [10.0 * (goal[0] - xy[0]) - vel[0], 10.0 * (goal[1] - xy[1]) - vel[1]]
}
