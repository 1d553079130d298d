//! SSD's goal-conditioned critic `Q(s, a, g)` with multi-step goal chaining (paper Section 3.2,
//! equation 5), on the same backend-agnostic burn devices as `ssd-model`.
//!
//! Not implemented yet: the twin Q heads, target networks and the goal-chaining target arrive
//! with the issue "ssd-critic". The crate exists so that the workspace has its final shape and
//! its dependency rules (no MuJoCo, no HDF5) are fixed from the start.
//!
//! # Example
//!
//! ```
//! assert_eq!(ssd_critic::PAPER_GAMMA, 0.98);
//! ```
#![deny(missing_docs)]

/// The discount of the paper's implementation details (the authors' code uses 0.99).
pub const PAPER_GAMMA: f64 = 0.98;
