//! Learned sensing policies and how they are trained: the LSTM ([`lstm`], its weights files in
//! [`weights`]), a policy under training behind one trait for every backend ([`learner`], Adam in
//! [`adam`], libtorch in `torch_lstm`), the episodes training draws from and the batched rollouts and
//! scores over them ([`rollout`]), and the paper's policy gradient with its estimators and warm starts
//! ([`train`]).
//!
//! Not for choosing which sensors to train (`crate::selection`) nor for where training runs
//! (`crate::execution`): a training here is one candidate beside fixed, frozen sensors.

pub mod adam;
pub mod config;
pub mod episodes;
pub mod estimators;
pub mod learner;
pub mod lstm;
pub mod rollout;
pub mod scorer;
pub mod teach;
#[cfg(feature = "torch")]
pub mod torch_lstm;
pub mod train;
pub mod warm_start;
pub mod weights;
