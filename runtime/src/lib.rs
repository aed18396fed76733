//! The sensor-side runtime: loads a controller blob and steps it.
//!
//! Not implemented yet: the blob format, decoder and controller are the
//! subject of the runtime issue. Today the crate only proves that the
//! no_std part of `shared` links into a `#![no_std]` crate without an
//! allocator, on the host and on `thumbv7em-none-eabihf`.
#![no_std]
#![deny(missing_docs)]

pub use shared::{Observation, ViewAction};
