//! The sensor-side runtime: decodes a controller blob and steps the
//! finite-state controller it holds, on the host or on a Cortex-M.
//!
//! This crate provides [`Controller`]: [`Controller::from_blob`] checks a blob
//! completely (magic, version, CRC, every table size and index, every
//! probability row) and then borrows its tables; [`Controller::reset`] starts
//! an episode and gives the first view; [`Controller::step`] takes the raw
//! [`Reading`] the front-end produced for that view and returns the
//! observation symbol and the next view.
//!
//! A key design decision made in this crate is that no input can make it
//! panic or allocate: it is `#![no_std]` without `alloc`, every table access
//! is checked, all integer arithmetic is checked (clippy denies `unwrap`,
//! `panic`, indexing and unchecked arithmetic here), and a blob is validated
//! once, at load, so that stepping only meets indices already proven in
//! range — and still checks them, returning an error instead of trusting.
//!
//! The same code runs on the host (the planner's `--controllers fsc`
//! evaluation, the simulator's sensor nodes) and on `thumbv7em-none-eabihf`;
//! the arithmetic is written so that both compute identical symbols and
//! actions: trigonometry goes through `micromath` explicitly (on the host,
//! std's inherent `f32` methods would otherwise silently win), and the action
//! draw is integer-only.
#![no_std]
#![deny(missing_docs)]

mod controller;
mod decode;
pub mod golden;
pub mod link;
mod prng;

pub use controller::{Controller, Step, StepError};
pub use decode::{decode, BlobError, Expected, Table};
pub use prng::XorShift32;
pub use shared::blob::{ControllerBody, Reading, SensorPose};
pub use shared::{Observation, ViewAction};

/// CRC-32/ISO-HDLC of `bytes`, the checksum that closes every blob.
pub fn crc32(bytes: &[u8]) -> u32 {
    shared::blob::CRC.checksum(bytes)
}
