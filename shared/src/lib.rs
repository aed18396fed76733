//! The vocabulary every IMAS² crate agrees on.
//!
//! This crate provides the types that cross crate boundaries: a sensor's
//! [`ViewAction`], the [`Observation`] symbol it emits and, with the `std`
//! feature, the [`scenario`] file format, the compiled factored Dec-POMDP
//! ([`model`]) and the exact [`filter`] over its environment states.
//!
//! A key design decision made in this crate is that the part a sensor's
//! firmware needs builds under `#![no_std]` without an allocator, and
//! everything that needs a heap (the model, the filter) sits behind the `std`
//! feature. The runtime crate depends on this crate with default features
//! off, so nothing host-only can leak onto a microcontroller.
//!
//! Conventions used throughout:
//! - Grid cells are `(x, y)` with `x` growing east and `y` growing **south**:
//!   row 0 is the northern edge, as on a printed map.
//! - A grid cell's index is `y * width + x`.
//! - Entropies are in bits.
#![no_std]
#![deny(missing_docs)]

#[cfg(feature = "std")]
extern crate std;

mod action;
pub mod blob;
pub mod golden;
pub mod link;
mod observation;
pub mod sight;

pub use action::{ParseViewActionError, ViewAction};
pub use observation::Observation;

#[cfg(feature = "std")]
pub mod batch_filter;
#[cfg(feature = "std")]
pub mod entropy;
#[cfg(feature = "std")]
pub mod filter;
#[cfg(feature = "std")]
pub mod model;
#[cfg(feature = "std")]
pub mod run;
#[cfg(feature = "std")]
pub mod scenario;
#[cfg(feature = "std")]
pub mod world;
