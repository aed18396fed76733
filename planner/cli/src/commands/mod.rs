//! One module per subcommand: its arguments and its body.

pub mod analyze;
pub mod baseline;
pub mod distill;
pub mod evaluate;
pub mod experiment;
pub mod export_graph;
pub mod golden;
pub mod inspect;
pub mod plan;
pub mod plan_task;
pub mod report;
pub mod run;
pub mod scenario;
