//! End-to-end tests live in `tests/tests/`; this package also builds the
//! `e2e-sensor-node` program they start.
