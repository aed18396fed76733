//! The IMAS² planner: everything between a scenario file and a set of
//! trained, selected sensing policies.
//!
//! Today the crate provides the pieces every later stage stands on:
//! sensing [`policy`] objects, seeded [`episode`] sampling, the Monte-Carlo
//! estimator of `H(Z | Y)` and `H(X_e | Y)` ([`evaluate`]), its exact
//! counterpart for tiny scenarios ([`exact`]), scenario loading and display
//! ([`scenarios`]), and the `imas2` command line built on them.
//!
//! A key design decision made in this crate is that randomness is addressed,
//! not consumed: every draw comes from a stream named by `(seed, role,
//! episode)` (see [`episode`]). Results therefore never depend on the number
//! of threads, and two sensor sets evaluated on the same seed see the same
//! robot trajectories, which makes their difference far less noisy.
#![deny(missing_docs)]

pub mod adam;
pub mod analysis;
pub mod baseline;
pub mod bound;
pub mod controllers;
pub mod distill;

pub mod evaluate;
pub mod exact;
pub mod experiment;
pub mod fastmath;
pub mod generate;
pub mod graph;
pub mod halving;
pub mod learner;
pub mod lstm;
pub mod myopic;
pub mod optimal;
pub mod placement;
pub mod plan;
pub mod policies;
pub mod policy;
pub mod pooled;
pub mod progress;
pub mod refine;
pub mod rollout;
pub mod round;
pub mod scenarios;
pub mod slurm;
pub mod team;
#[cfg(feature = "torch")]
pub mod torch_lstm;
pub mod train;
pub mod untrained;
pub mod weights;
