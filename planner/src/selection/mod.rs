//! Choosing the sensors: IMAS²'s greedy rounds ([`plan`]), what every candidate of a round shares and
//! the paper's full round ([`round`]), the halving schedules ([`halving`]), block-coordinate refinement
//! after the rounds ([`refine`]), and the selection baselines (independent policy gradient, set
//! selectors, brute force: [`baseline`]).
//!
//! Not for how a candidate is trained (`crate::training`) nor where (`crate::execution`).

pub mod baseline;
pub mod halving;
pub mod config;
pub mod plan;
pub mod report;
pub mod refine;
pub mod round;
pub mod slice;
