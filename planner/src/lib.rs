//! The IMAS² planner: everything between a scenario file and a set of trained, selected sensing
//! policies distilled into controllers.
//!
//! Its folders follow the data: [`policy`] (policies that need no training, and the bounds),
//! [`evaluation`] (the objective, estimated and exact), [`training`] (LSTM policies and the paper's
//! policy gradient), [`selection`] (IMAS²'s greedy rounds, their schedules, refinement and the
//! selection baselines), [`execution`] (where a round trains: here or on Slurm), [`deployment`]
//! (distillation, controllers, placement), [`experiment`] (the paper's studies); [`scenarios`] and
//! [`generate`] find and make scenarios, [`progress`] reports long work.
//!
//! A key design decision made in this crate is that randomness is addressed, not consumed: every draw
//! comes from a stream named by `(seed, role, episode)` (`shared::world::stream`). Results therefore
//! never depend on the number of threads, and two sensor sets evaluated on the same seed see the same
//! robot trajectories, which makes their difference far less noisy.
#![deny(missing_docs)]

pub mod deployment;
pub mod evaluation;
pub mod execution;
pub mod experiment;
pub mod fastmath;
pub mod generate;
pub mod policy;
pub mod progress;
pub mod scenarios;
pub mod selection;
pub mod training;
