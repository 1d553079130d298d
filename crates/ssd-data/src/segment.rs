//! Splitting a D4RL stream into episodes, by one of three rules, and D4RL's stale rows.
//!
//! A released Maze2D file is one continuous stream. How it is cut into episodes changes which
//! sub-trajectories exist for training:
//!
//! - [`Segmentation::Timeouts`]: after every `timeouts`/`terminals` flag (D4RL's own split; in
//!   Maze2D a flag marks where a navigation goal was reached or timed out).
//! - [`Segmentation::LeaveGoalRegion`]: Diffuser's rule: an episode ends at `t` when the agent is
//!   within `radius` of a fixed goal at `t` and not at `t + 1` (the original flags are ignored).
//! - [`Segmentation::SsdAuthors`]: the SSD authors' rule: each timeout segment's goal is relabelled
//!   to the segment's final xy, then the leave-region rule applies inside the segment, and
//!   episodes longer than `max_len` are cut (umaze 250, medium 500, large 600).
//!
//! Known D4RL quirks, handled here explicitly:
//!
//! - *Stale observation after a goal reset*: the generation script does not advance the
//!   observation on a timeout step, so the row after each timeout repeats the previous
//!   observation while `infos/qpos`/`infos/qvel` hold the true state. [`StaleObservations::Repair`]
//!   (the default) rewrites those rows from `infos/qpos ++ infos/qvel`.
//! - *Rewards describe `observations[t]`*, not the next state. No rule here reads rewards: the
//!   region tests use the xy of `observations[t]` directly, and SSD relabels goals itself.

use std::ops::Range;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::d4rl::D4rlDataset;
use crate::error::{DataError, Result};

/// How to cut a stream into episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "rule", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Segmentation {
    /// After every timeout or terminal flag; pieces longer than `max_len` are cut.
    Timeouts {
        /// Longest episode (none: unlimited).
        #[serde(default)]
        max_len: Option<usize>,
    },
    /// Diffuser's rule: the episode ends at `t` when `|xy_t - goal| < radius` and
    /// `|xy_{t+1} - goal| >= radius`.
    LeaveGoalRegion {
        /// The fixed goal (the single-task target, e.g. the `G` cell).
        goal: [f64; 2],
        /// Region radius (Diffuser: 0.5).
        radius: f64,
        /// Longest episode (none: unlimited).
        #[serde(default)]
        max_len: Option<usize>,
    },
    /// The SSD authors' rule: per timeout segment, the leave-region rule around the segment's
    /// final xy; then episodes longer than `max_len` are cut.
    SsdAuthors {
        /// Region radius (authors: 0.5).
        radius: f64,
        /// Longest episode (authors: umaze 250, medium 500, large 600).
        max_len: usize,
    },
}

impl Segmentation {
    /// The SSD authors' rule with their radius and max path length for a maze of
    /// `max_episode_steps` 300 / 600 / 800 (umaze / medium / large).
    pub fn ssd_authors_maze2d(max_episode_steps: usize) -> Self {
        let max_len = match max_episode_steps {
            300 => 250,
            600 => 500,
            _ => 600,
        };
        Segmentation::SsdAuthors { radius: 0.5, max_len }
    }

    /// Episodes of `data` as half-open row ranges, in order, covering every row once. The region
    /// rules read the xy of `observations[:, 0..2]`.
    pub fn episodes(&self, data: &D4rlDataset) -> Vec<Range<usize>> {
        let n = data.len();
        let xy = |t: usize| [data.observations[[t, 0]] as f64, data.observations[[t, 1]] as f64];
        let near = |t: usize, g: [f64; 2], r: f64| {
            let p = xy(t);
            ((p[0] - g[0]).powi(2) + (p[1] - g[1]).powi(2)).sqrt() < r
        };
        match self {
            Segmentation::Timeouts { max_len } => cap(data.timeout_segments(), *max_len),
            Segmentation::LeaveGoalRegion { goal, radius, max_len } => {
                let cuts = (0..n.saturating_sub(1))
                    .filter(|&t| near(t, *goal, *radius) && !near(t + 1, *goal, *radius));
                cap(split_after(0..n, cuts), *max_len)
            }
            Segmentation::SsdAuthors { radius, max_len } => {
                let mut out = Vec::new();
                for seg in data.timeout_segments() {
                    let g = xy(seg.end - 1);
                    let cuts = (seg.start..seg.end - 1)
                        .filter(|&t| near(t, g, *radius) && !near(t + 1, g, *radius));
                    out.extend(split_after(seg.clone(), cuts));
                }
                cap(out, Some(*max_len))
            }
        }
    }
}

/// What to do with D4RL's stale rows (the row after each timeout repeats the previous
/// observation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StaleObservations {
    /// Rewrite every observation from `infos/qpos ++ infos/qvel` where they differ (needs those
    /// keys and `obs_dim = nq + nv`). Only the stale rows differ in D4RL's Maze2D files.
    #[default]
    Repair,
    /// Leave the file's observations as they are.
    Keep,
}

/// Applies `policy` to `data` in place; returns how many rows were rewritten.
pub fn fix_stale_observations(
    data: &mut D4rlDataset,
    policy: StaleObservations,
    path: &Path,
) -> Result<usize> {
    if policy == StaleObservations::Keep {
        return Ok(0);
    }
    data.info("qpos", path)?;
    data.info("qvel", path)?;
    let D4rlDataset { observations, infos, .. } = data;
    let (qpos, qvel) = (&infos["qpos"], &infos["qvel"]);
    let (nq, nv) = (qpos.ncols(), qvel.ncols());
    if observations.ncols() != nq + nv {
        return Err(DataError::Shape {
            path: path.into(),
            key: "observations".into(),
            expected: format!(
                "[N, {}] (= infos/qpos ++ infos/qvel) to repair stale rows; use stale_observations = \"keep\"",
                nq + nv
            ),
            found: observations.shape().to_vec(),
        });
    }
    let mut fixed = 0;
    for (t, mut obs) in observations.rows_mut().into_iter().enumerate() {
        let state = qpos.row(t).into_iter().chain(qvel.row(t));
        if obs.iter().zip(state.clone()).any(|(a, b)| a != b) {
            obs.iter_mut().zip(state).for_each(|(o, s)| *o = *s);
            fixed += 1;
        }
    }
    Ok(fixed)
}

/// Splits `range` after each of the (increasing) `cuts`.
fn split_after(range: Range<usize>, cuts: impl Iterator<Item = usize>) -> Vec<Range<usize>> {
    let mut out = Vec::new();
    let mut start = range.start;
    for t in cuts {
        out.push(start..t + 1);
        start = t + 1;
    }
    if start < range.end {
        out.push(start..range.end);
    }
    out
}

/// Cuts every range longer than `max_len` into consecutive pieces of at most `max_len`.
fn cap(ranges: Vec<Range<usize>>, max_len: Option<usize>) -> Vec<Range<usize>> {
    let Some(max) = max_len.filter(|&m| m > 0) else { return ranges };
    ranges
        .into_iter()
        .flat_map(|r| (r.start..r.end).step_by(max).map(move |s| s..(s + max).min(r.end)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array1, Array2};

    /// A hand-built stream: xy positions, timeouts; qpos = xy, qvel = 0 so obs = qpos ++ qvel.
    fn stream(xy: &[[f32; 2]], timeouts: &[usize]) -> D4rlDataset {
        let n = xy.len();
        let obs = Array2::from_shape_fn((n, 4), |(t, j)| if j < 2 { xy[t][j] } else { 0.0 });
        let qpos = Array2::from_shape_fn((n, 2), |(t, j)| xy[t][j]);
        D4rlDataset {
            observations: obs,
            actions: Array2::zeros((n, 2)),
            rewards: Array1::zeros(n),
            terminals: Array1::from(vec![false; n]),
            timeouts: Array1::from_shape_fn(n, |t| timeouts.contains(&t)),
            infos: [("qpos".to_string(), qpos), ("qvel".to_string(), Array2::zeros((n, 2)))].into(),
        }
    }

    #[test]
    fn timeouts_split_after_each_flag_and_cap_lengths() {
        let d = stream(&[[0.0, 0.0]; 10], &[2, 3, 7]);
        assert_eq!(
            Segmentation::Timeouts { max_len: None }.episodes(&d),
            vec![0..3, 3..4, 4..8, 8..10]
        );
        assert_eq!(
            Segmentation::Timeouts { max_len: Some(3) }.episodes(&d),
            vec![0..3, 3..4, 4..7, 7..8, 8..10]
        );
    }

    #[test]
    fn diffuser_rule_cuts_when_leaving_the_fixed_goal() {
        // x walks 0, 1, 2 (goal at 2), 3, 2, 1, 2, 2, 5: inside at t = 2, 4, 6, 7.
        let xs = [0.0, 1.0, 2.0, 3.0, 2.0, 1.0, 2.0, 2.0, 5.0];
        let xy: Vec<[f32; 2]> = xs.iter().map(|&x| [x, 0.0]).collect();
        let d = stream(&xy, &[0, 1, 2, 3, 4, 5, 6, 7]); // flags are ignored by this rule
        let rule = Segmentation::LeaveGoalRegion { goal: [2.0, 0.0], radius: 0.5, max_len: None };
        assert_eq!(rule.episodes(&d), vec![0..3, 3..5, 5..8, 8..9]);
    }

    #[test]
    fn ssd_rule_uses_each_segments_final_xy_and_caps() {
        // Segment 0..5 ends at x = 4, its goal: x = [4, 0, 1, 4, 4] is inside at t = 0, 3, 4 and
        // leaves after t = 0. Segment 5..8 ends at x = 9: x = [9, 8, 9] leaves after t = 5.
        let xs = [4.0, 0.0, 1.0, 4.0, 4.0, 9.0, 8.0, 9.0];
        let xy: Vec<[f32; 2]> = xs.iter().map(|&x| [x, 0.0]).collect();
        let d = stream(&xy, &[4]);
        let rule = Segmentation::SsdAuthors { radius: 0.5, max_len: 100 };
        assert_eq!(rule.episodes(&d), vec![0..1, 1..5, 5..6, 6..8]);
        let capped = Segmentation::SsdAuthors { radius: 0.5, max_len: 2 };
        assert_eq!(capped.episodes(&d), vec![0..1, 1..3, 3..5, 5..6, 6..8]);
    }

    #[test]
    fn stale_rows_after_timeouts_are_repaired_from_infos() {
        // The generator's quirk: the row after the timeout at t = 2 repeats row 2's observation.
        let mut d = stream(&[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]], &[2]);
        d.observations[[3, 0]] = 2.0;
        let mut kept = d.clone();
        assert_eq!(
            fix_stale_observations(&mut kept, StaleObservations::Keep, Path::new("x")).unwrap(),
            0
        );
        assert_eq!(kept.observations[[3, 0]], 2.0);
        assert_eq!(
            fix_stale_observations(&mut d, StaleObservations::Repair, Path::new("x")).unwrap(),
            1
        );
        assert_eq!(d.observations[[3, 0]], 3.0);
        // With the stale row the leave-region rule would see a false stay at x = 2.
        let rule = Segmentation::LeaveGoalRegion { goal: [3.0, 0.0], radius: 0.5, max_len: None };
        assert_eq!(rule.episodes(&d), vec![0..4, 4..5]);
        assert_eq!(rule.episodes(&kept), vec![0..5]);
    }

    #[test]
    fn repair_without_infos_names_the_key() {
        let mut d = stream(&[[0.0, 0.0]; 3], &[]);
        d.infos.remove("qvel");
        let err = fix_stale_observations(&mut d, StaleObservations::Repair, Path::new("m.hdf5"))
            .unwrap_err();
        assert!(
            err.to_string().contains("m.hdf5") && err.to_string().contains("infos/qvel"),
            "{err}"
        );
    }

    #[test]
    fn segmentation_parses_from_toml_style_values() {
        let s: Segmentation =
            serde_json::from_str(r#"{"rule": "ssd-authors", "radius": 0.5, "max_len": 250}"#)
                .unwrap();
        assert_eq!(s, Segmentation::ssd_authors_maze2d(300));
        assert!(
            serde_json::from_str::<Segmentation>(r#"{"rule": "timeouts", "max_lne": 3}"#).is_err()
        );
    }
}
