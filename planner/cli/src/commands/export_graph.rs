//! `imas2 export-graph`: a controller blob's graph as Graphviz or Cassandra's policy graph.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::Args;

/// `--format` of `export-graph`.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum GraphFormat {
    /// Graphviz.
    Dot,
    /// Cassandra's .pg policy graph (argmax action per node, classes as observations).
    Pg,
}

/// `imas2 export-graph`: a controller blob's graph.
#[derive(Args)]
pub struct ExportGraphArgs {
    /// The .fsc file.
    file: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t = GraphFormat::Dot)]
    format: GraphFormat,
}

/// Runs `imas2 export-graph`.
pub fn run(a: &ExportGraphArgs) -> Result<ExitCode> {
    let bytes = shared::run::read_blob(&a.file, None)?;
    let body = runtime::decode(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", a.file.display()))?;
    out!("{}", match a.format {
        GraphFormat::Dot => planner::deployment::graph::dot(&body),
        GraphFormat::Pg => planner::deployment::graph::pg(&body),
    });
    Ok(ExitCode::SUCCESS)
}
