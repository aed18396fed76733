//! From trained policies to what goes on the site: distillation into finite-state controller blobs
//! ([`distill`]), those controllers in the world loop ([`controllers`]), views of a blob ([`graph`]),
//! and where each selected sensor goes in metres ([`placement`]).
//!
//! Not for the blob's format (`shared::blob`) nor for running it on a sensor (the `runtime` crate).

pub mod controllers;
pub mod distill;
pub mod graph;
pub mod placement;
