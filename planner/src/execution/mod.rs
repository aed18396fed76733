//! Where a round's candidates train: in this process, or as Slurm job arrays ([`slurm`]).
//!
//! Not for what is trained or in which order (`crate::selection`).

pub mod slurm;
