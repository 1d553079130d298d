//! Scripted experts for the Fetch tasks: hand-written controllers that stand in for GoFAR's
//! trained DDPG+HER agents when collecting `expert` data.
//!
//! The scripts are described on [`FetchExpert`].

use super::env::FetchEnv;
use super::task::{DISTANCE_THRESHOLD, FetchTask, GOAL_DIM, N_SUBSTEPS};
use crate::error::EnvError;
use crate::goal_env::GoalEnv;

/// Gain of the proportional law from position error (m) to action: a 10 cm error saturates.
pub const EXPERT_GAIN: f64 = 10.0;

/// Deceleration of a puck sliding on the Slide table (m/s^2): the table's and the puck's friction
/// coefficient is 0.1; measured, a free puck loses 1.57 mm/step of speed per step (0.98 m/s^2).
pub const SLIDE_DECELERATION: f64 = 0.98;

/// Half the width of a Push or PickAndPlace block (m).
const BLOCK_HALF: f64 = 0.025;
/// Radius of the Slide puck (m).
const PUCK_RADIUS: f64 = 0.025;
/// Half the thickness of the closed fingers' box around the grip site along x (m): the grip site
/// is this far from the face that touches an object in front of it.
const FINGER_HALF: f64 = 0.0135;
/// Time of one environment step (s).
const STEP_TIME: f64 = N_SUBSTEPS as f64 * 0.002;

/// The two parameters of Slide's push-and-release, which [`plan_slide_strike`] picks per
/// episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlideStrike {
    /// Angle (rad, counter-clockwise) from the puck-goal line to the direction of the push.
    pub aim: f64,
    /// The puck is let go when its stopping distance reaches this multiple of its distance to
    /// the goal.
    pub release: f64,
}

impl Default for SlideStrike {
    /// Straight at the goal, let go at the computed speed.
    fn default() -> Self {
        SlideStrike { aim: 0.0, release: 1.0 }
    }
}

impl SlideStrike {
    /// The grid [`plan_slide_strike`] tries, in order: the default first, then releases 0.85 and
    /// 1.15 times the computed one, each with aims 0, -5, 5, -10 and 10 degrees (15 in all).
    pub fn candidates() -> Vec<SlideStrike> {
        let mut out = Vec::with_capacity(15);
        for release in [1.0, 0.85, 1.15] {
            for degrees in [0.0_f64, -5.0, 5.0, -10.0, 10.0] {
                out.push(SlideStrike { aim: degrees.to_radians(), release });
            }
        }
        out
    }
}

/// A scripted controller for one Fetch task.
///
/// Each expert acts on what a policy sees, the observation and the goal, and keeps a little
/// memory of its own (its phase, and for Slide the puck's previous position). All of them move
/// the grip site with a proportional law, `a = clip(10 * (target - grip), -1, 1)`, toward a
/// target that the task's script picks:
///
/// - Reach (`reach`): the goal.
/// - Push (`approach-and-push`): a point behind the block on the far side from the goal, reached
///   over the block when the straight way would hit it; then through the block toward the goal
///   (aiming at most 5 cm ahead, so it slows down near the goal), until it is within 2.5 cm.
/// - PickAndPlace (`grasp-lift-carry`): above the block with the fingers open, straight down
///   around it, close for three steps, then carry it so that the block (not the gripper) goes to
///   the goal; a block that slips out is approached again.
/// - Slide (`strike-to-slide`): behind the puck on the line from the puck to the goal (turned by
///   [`SlideStrike::aim`]), then push along it with an action that grows by 0.1 a step, and let
///   go (stop and lift) once the puck's stopping distance `v^2 / (2 * 0.98 m/s^2)` reaches
///   [`SlideStrike::release`] times its distance to the goal; a puck that stops short is pushed
///   again. The puck slides along the fingers' flat face, so its course bends toward the face's
///   normal and the right aim and release differ from episode to episode: [`plan_slide_strike`]
///   picks them per episode by trying a small grid in the simulator from the episode's start.
///
/// Measured success (puck, block or gripper within 0.05 of the goal after 49 actions, the length
/// of a GoFAR episode; 1,000 episodes each): reach 1.000, approach-and-push 0.991,
/// grasp-lift-carry 1.000, strike-to-slide 0.514 (about 0.3 with the default strike alone).
/// The uniform random policy: 0.013, 0.051, 0.029 and 0.006.
///
/// ```
/// use ssd_env::fetch::FetchExpert;
/// use ssd_env::{FetchEnv, FetchTask, GoalEnv};
///
/// let mut env = FetchEnv::new(FetchTask::Push)?;
/// let mut expert = FetchExpert::new(FetchTask::Push);
/// let mut obs = env.reset(0);
/// for _ in 0..49 {
///    let action = expert.action(&obs, &env.target());
///    obs = env.step(&action)?.observation;
/// }
/// assert!(env.is_success());
/// # Ok::<(), ssd_env::EnvError>(())
/// ```
#[derive(Debug, Clone)]
pub struct FetchExpert {
    task: FetchTask,
    phase: Phase,
    /// The object's position at the previous call, for Slide's speed estimate.
    previous_object: Option<[f64; 3]>,
    strike: SlideStrike,
}

/// Where a script is within an episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Moving into position (behind the object, or above it for a grasp).
    Approach,
    /// PickAndPlace: fingers closing around the block, for the given number of steps so far.
    Close(u8),
    /// Push: pushing the block; PickAndPlace: carrying it.
    Drive,
    /// Slide: pushing the puck, for the given number of steps so far.
    Strike(u8),
    /// Slide: the puck has been let go; the gripper stays out of its way.
    Release,
}

impl FetchExpert {
    /// The expert for `task`, at the start of an episode, with the default [`SlideStrike`].
    pub fn new(task: FetchTask) -> Self {
        FetchExpert {
            task,
            phase: Phase::Approach,
            previous_object: None,
            strike: SlideStrike::default(),
        }
    }

    /// The task.
    pub fn task(&self) -> FetchTask {
        self.task
    }

    /// The script's name, as recorded in dataset files: `reach`, `approach-and-push`,
    /// `strike-to-slide` or `grasp-lift-carry`.
    pub fn name(&self) -> &'static str {
        expert_name(self.task)
    }

    /// Slide's parameters (the other tasks ignore them).
    pub fn slide_strike(&self) -> SlideStrike {
        self.strike
    }

    /// Sets Slide's parameters (the other tasks ignore them).
    pub fn set_slide_strike(&mut self, strike: SlideStrike) {
        self.strike = strike;
    }

    /// Forgets the episode's memory; call it at the start of every episode.
    pub fn reset(&mut self) {
        self.phase = Phase::Approach;
        self.previous_object = None;
    }

    /// The action for observation `obs` (the task's layout, see [`FetchEnv`]) and goal `goal`,
    /// in `[-1, 1]^4` and rounded to `f32` values, so that a dataset's `f32` record of it replays
    /// exactly what the expert did.
    ///
    /// # Panics
    ///
    /// If `obs` is shorter than the task's observation.
    pub fn action(&mut self, obs: &[f64], goal: &[f64; GOAL_DIM]) -> [f64; 4] {
        assert!(obs.len() >= self.task.obs_dim(), "{}: observation too short", self.task);
        let view = ObsView::new(self.task, obs);
        let action = match self.task {
            FetchTask::Reach => toward(view.grip, *goal, 0.0),
            FetchTask::Push => self.push(&view, goal),
            FetchTask::Slide => self.slide(&view, goal),
            FetchTask::PickAndPlace => self.pick_and_place(&view, goal),
        };
        action.map(|a| a.clamp(-1.0, 1.0) as f32 as f64)
    }

    fn push(&mut self, v: &ObsView, goal: &[f64; 3]) -> [f64; 4] {
        let Some(line) = PushLine::new(v.object, goal, 0.025) else { return hold() };
        // The grip site's distance behind the block's centre when the fingers touch it.
        let contact = BLOCK_HALF + 0.015;
        let (along, lateral) = line.coords(v.grip);
        let aligned = along < -(contact - 0.01) && lateral.abs() < 0.02;
        let low = v.grip[2] < v.object[2] + 0.01;
        self.phase = match self.phase {
            Phase::Drive if along < -(contact + 0.05) || lateral.abs() > 0.04 || !low => {
                Phase::Approach
            }
            Phase::Approach if aligned && low => Phase::Drive,
            phase => phase,
        };
        let z = v.object[2] - 0.01;
        if self.phase == Phase::Drive {
            // Aim ahead of the contact point by the remaining distance (at most 5 cm), so the
            // block slows down near the goal; the lateral error is steered away on the way.
            let ahead = line.distance.min(0.05) - contact + 0.005;
            return toward(v.grip, line.point(ahead, 0.0, z), 0.0);
        }
        approach_behind(v, &line, contact + 0.03, z)
    }

    fn slide(&mut self, v: &ObsView, goal: &[f64; 3]) -> [f64; 4] {
        let moved = sub(v.object, self.previous_object.replace(v.object).unwrap_or(v.object));
        let Some(line) = PushLine::new(v.object, goal, 0.01) else { return hold() };
        let line = line.rotated(self.strike.aim);
        let contact = PUCK_RADIUS + FINGER_HALF;
        let (along, lateral) = line.coords(v.grip);
        // Above the puck's centre, so that the fingers' lower edge does not press on the table
        // (which makes the puck stick to them).
        let z = v.object[2] + 0.01;
        let low = v.grip[2] < z + 0.01;
        let speed = (moved[0] * line.dir[0] + moved[1] * line.dir[1]) / STEP_TIME;
        let grip_speed = (v.grip_step[0] * line.dir[0] + v.grip_step[1] * line.dir[1]) / STEP_TIME;
        let stopping = speed.max(0.0).powi(2) / (2.0 * SLIDE_DECELERATION);
        self.phase = match self.phase {
            Phase::Approach
                if along < -(contact - 0.005)
                    && along > -(contact + 0.015)
                    && lateral.abs() < 0.005
                    && low
                    && grip_speed.abs() < 0.1 =>
            {
                Phase::Strike(0)
            }
            Phase::Strike(_) if stopping >= self.strike.release * line.distance => Phase::Release,
            // The puck left the fingers or slid off their face: it is on its way.
            Phase::Strike(n) if (n > 3 && along < -(contact + 0.02)) || lateral.abs() > 0.035 => {
                Phase::Release
            }
            Phase::Strike(n) => Phase::Strike(n.saturating_add(1)),
            Phase::Release if speed.abs() < 0.01 && line.distance > 0.04 => Phase::Approach,
            phase => phase,
        };
        match self.phase {
            Phase::Strike(n) => {
                let c = (0.1 * (n as f64 + 1.0)).min(1.0);
                let mut a = toward(v.grip, [v.grip[0], v.grip[1], z], 0.0);
                a[0] = c * line.dir[0];
                a[1] = c * line.dir[1];
                a
            }
            Phase::Release => toward(v.grip, [v.grip[0], v.grip[1], z + 0.02], 0.0),
            _ => approach_behind(v, &line, contact + 0.005, z),
        }
    }

    fn pick_and_place(&mut self, v: &ObsView, goal: &[f64; 3]) -> [f64; 4] {
        const OPEN: f64 = 1.0;
        const CLOSE: f64 = -1.0;
        let rel = sub(v.object, v.grip);
        let xy_error = (rel[0] * rel[0] + rel[1] * rel[1]).sqrt();
        let between_fingers = xy_error < 0.02 && rel[2].abs() < 0.03;
        let open = v.fingers[0] + v.fingers[1] > 2.0 * BLOCK_HALF - 0.004;
        self.phase = match self.phase {
            Phase::Approach if between_fingers && open => Phase::Close(0),
            Phase::Close(_) | Phase::Drive if !between_fingers => Phase::Approach,
            Phase::Close(n) if n >= 2 => Phase::Drive,
            Phase::Close(n) => Phase::Close(n + 1),
            phase => phase,
        };
        match self.phase {
            Phase::Close(_) => [0.0, 0.0, 0.0, CLOSE],
            Phase::Drive => {
                // Move the block (not the grip site) to the goal.
                let target = sub(add(v.grip, *goal), v.object);
                toward(v.grip, target, CLOSE)
            }
            _ => {
                // Over the block first (rising if low and not yet above it), then straight
                // down with the fingers open.
                let above = [v.object[0], v.object[1], v.object[2] + 0.05];
                if xy_error > 0.01 {
                    let low = v.grip[2] < v.object[2] + 0.03;
                    let target = if low && xy_error >= 0.03 {
                        [v.grip[0], v.grip[1], above[2]]
                    } else {
                        above
                    };
                    return toward(v.grip, target, OPEN);
                }
                toward(v.grip, v.object, OPEN)
            }
        }
    }
}

/// The name of `task`'s scripted expert (see [`FetchExpert::name`]).
pub fn expert_name(task: FetchTask) -> &'static str {
    match task {
        FetchTask::Reach => "reach",
        FetchTask::Push => "approach-and-push",
        FetchTask::Slide => "strike-to-slide",
        FetchTask::PickAndPlace => "grasp-lift-carry",
    }
}

/// What [`plan_slide_strike`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlidePlan {
    /// The parameters to use: the first candidate that succeeded, else the one that left the
    /// puck closest to the goal.
    pub strike: SlideStrike,
    /// Whether `strike` succeeds (puck within [`DISTANCE_THRESHOLD`] of the goal at the end).
    pub success: bool,
    /// Candidates tried (rollouts run).
    pub tries: usize,
}

/// Picks Slide's [`SlideStrike`] for the episode that starts with the puck at `object_xy` and
/// goal `goal`: tries [`SlideStrike::candidates`] in order, each a rollout of `n_actions` expert
/// actions in `env` from [`FetchEnv::reset_to`]`(object_xy, goal)`, and stops at the first
/// success. The environment is deterministic, so an episode run afterwards from the same start
/// with the chosen parameters repeats the successful rollout exactly. `env` must be a Slide
/// environment; it is left at the end of the last rollout.
pub fn plan_slide_strike(
    env: &mut FetchEnv,
    object_xy: [f64; 2],
    goal: [f64; 3],
    n_actions: usize,
) -> Result<SlidePlan, EnvError> {
    if env.task() != FetchTask::Slide {
        return Err(EnvError::WrongTask {
            what: "plan_slide_strike",
            expected: FetchTask::Slide.name(),
            found: env.task().name(),
        });
    }
    let mut expert = FetchExpert::new(FetchTask::Slide);
    let mut best = (f64::INFINITY, SlideStrike::default());
    let candidates = SlideStrike::candidates();
    for (i, strike) in candidates.iter().enumerate() {
        expert.reset();
        expert.set_slide_strike(*strike);
        let mut obs = env.reset_to(Some(object_xy), goal)?;
        for _ in 0..n_actions {
            let action = expert.action(&obs, &goal);
            obs = env.step(&action)?.observation;
        }
        let distance = super::task::goal_distance(&env.achieved_goal(), &goal);
        if distance < DISTANCE_THRESHOLD {
            return Ok(SlidePlan { strike: *strike, success: true, tries: i + 1 });
        }
        if distance < best.0 {
            best = (distance, *strike);
        }
    }
    Ok(SlidePlan { strike: best.1, success: false, tries: candidates.len() })
}

/// The parts of an observation the scripts use.
#[derive(Debug, Clone, Copy)]
struct ObsView {
    grip: [f64; 3],
    /// The object's position (the grip site's for Reach).
    object: [f64; 3],
    fingers: [f64; 2],
    /// The grip site's velocity (m per environment step).
    grip_step: [f64; 3],
}

impl ObsView {
    fn new(task: FetchTask, obs: &[f64]) -> Self {
        let take = |start: usize| [obs[start], obs[start + 1], obs[start + 2]];
        let grip = take(0);
        if task.has_object() {
            ObsView { grip, object: take(3), fingers: [obs[9], obs[10]], grip_step: take(20) }
        } else {
            ObsView { grip, object: grip, fingers: [obs[3], obs[4]], grip_step: take(5) }
        }
    }
}

/// The line from the object toward the goal, in the table plane.
#[derive(Debug, Clone, Copy)]
struct PushLine {
    origin: [f64; 2],
    /// Unit direction.
    dir: [f64; 2],
    /// Distance from the object to the goal (xy).
    distance: f64,
}

impl PushLine {
    /// `None` when the object is already within `done` of the goal.
    fn new(object: [f64; 3], goal: &[f64; 3], done: f64) -> Option<Self> {
        let d = [goal[0] - object[0], goal[1] - object[1]];
        let distance = (d[0] * d[0] + d[1] * d[1]).sqrt();
        (distance > done).then(|| PushLine {
            origin: [object[0], object[1]],
            dir: [d[0] / distance, d[1] / distance],
            distance,
        })
    }

    /// The line turned by `angle` (rad, counter-clockwise) about the object.
    fn rotated(self, angle: f64) -> Self {
        let (s, c) = angle.sin_cos();
        let d = self.dir;
        PushLine { dir: [c * d[0] - s * d[1], s * d[0] + c * d[1]], ..self }
    }

    /// A point's coordinates along the line (from the object toward the goal) and across it
    /// (positive to the left).
    fn coords(&self, p: [f64; 3]) -> (f64, f64) {
        let d = [p[0] - self.origin[0], p[1] - self.origin[1]];
        (d[0] * self.dir[0] + d[1] * self.dir[1], d[1] * self.dir[0] - d[0] * self.dir[1])
    }

    /// The point at coordinates (`along`, `lateral`) and height `z`.
    fn point(&self, along: f64, lateral: f64, z: f64) -> [f64; 3] {
        let (u, n) = (self.dir, [-self.dir[1], self.dir[0]]);
        [
            self.origin[0] + along * u[0] + lateral * n[0],
            self.origin[1] + along * u[1] + lateral * n[1],
            z,
        ]
    }
}

/// Moves to `standoff` behind the object on the line, at height `z`, with the gripper command
/// 0; rises and crosses above the object when the straight way passes within reach of it.
fn approach_behind(v: &ObsView, line: &PushLine, standoff: f64, z: f64) -> [f64; 4] {
    let behind = line.point(-standoff, 0.0, z);
    let clearance = v.object[2] + 0.08;
    let dx = [behind[0] - v.grip[0], behind[1] - v.grip[1]];
    let far = (dx[0] * dx[0] + dx[1] * dx[1]).sqrt() > 0.015;
    if far && segment_distance(v.grip, behind, v.object) < BLOCK_HALF + 0.035 {
        if v.grip[2] < clearance - 0.02 {
            return toward(v.grip, [v.grip[0], v.grip[1], clearance], 0.0);
        }
        return toward(v.grip, [behind[0], behind[1], clearance], 0.0);
    }
    if far && v.grip[2] > z + 0.02 {
        // Across at the current height, then down.
        return toward(v.grip, [behind[0], behind[1], v.grip[2]], 0.0);
    }
    toward(v.grip, behind, 0.0)
}

/// Distance in the table plane from `p` to the segment from `a` to `b`.
fn segment_distance(a: [f64; 3], b: [f64; 3], p: [f64; 3]) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let ap = [p[0] - a[0], p[1] - a[1]];
    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
    let s = if len2 > 0.0 { ((ap[0] * ab[0] + ap[1] * ab[1]) / len2).clamp(0.0, 1.0) } else { 0.0 };
    let d = [ap[0] - s * ab[0], ap[1] - s * ab[1]];
    (d[0] * d[0] + d[1] * d[1]).sqrt()
}

/// The proportional step from `grip` toward `target`, with gripper command `gripper`.
fn toward(grip: [f64; 3], target: [f64; 3], gripper: f64) -> [f64; 4] {
    let mut a = [0.0, 0.0, 0.0, gripper];
    for k in 0..3 {
        a[k] = (EXPERT_GAIN * (target[k] - grip[k])).clamp(-1.0, 1.0);
    }
    a
}

/// Stand still.
fn hold() -> [f64; 4] {
    [0.0; 4]
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_coordinates_and_points_agree() {
        let line = PushLine::new([1.0, 0.5, 0.4], &[1.3, 0.9, 0.4], 0.01).unwrap();
        assert!((line.distance - 0.5).abs() < 1e-12);
        let p = line.point(-0.1, 0.02, 0.7);
        let (along, lateral) = line.coords(p);
        assert!((along + 0.1).abs() < 1e-12 && (lateral - 0.02).abs() < 1e-12);
        assert_eq!(p[2], 0.7);
        // Turning by 90 degrees makes the old left the new forward.
        let turned = line.rotated(std::f64::consts::FRAC_PI_2);
        let (along, _) = turned.coords(line.point(0.0, 0.3, 0.0));
        assert!((along - 0.3).abs() < 1e-12);
        assert!(PushLine::new([1.0, 0.5, 0.4], &[1.005, 0.5, 0.4], 0.01).is_none());
    }

    #[test]
    fn segment_distance_clamps_to_the_ends() {
        let (a, b) = ([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]);
        assert!((segment_distance(a, b, [0.5, 0.2, 9.0]) - 0.2).abs() < 1e-12);
        assert!((segment_distance(a, b, [-0.3, 0.4, 0.0]) - 0.5).abs() < 1e-12);
        assert!((segment_distance(a, a, [0.3, 0.4, 0.0]) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn candidates_start_with_the_default() {
        let c = SlideStrike::candidates();
        assert_eq!(c.len(), 15);
        assert_eq!(c[0], SlideStrike::default());
    }
}
