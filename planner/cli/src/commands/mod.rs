//! One module per subcommand: its arguments and its body.

pub mod analyze;
pub mod baseline;
pub mod blob;
pub mod distill;
pub mod evaluate;
pub mod experiment;
pub mod plan;
pub mod run;
pub mod scenario;
