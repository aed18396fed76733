//! Hardware-in-the-loop simulator.
//!
//! Not implemented yet (see the sim-host issue): the crate exists so the
//! workspace has its final shape.
#![deny(missing_docs)]
