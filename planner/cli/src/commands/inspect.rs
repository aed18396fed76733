//! `imas2 inspect`: a controller blob's header and tables.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::Args;

/// `imas2 inspect`: a controller blob's header and tables.
#[derive(Args)]
pub struct InspectArgs {
    /// The .fsc file.
    file: PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `imas2 inspect`; exits non-zero with the decoder's error on a bad blob.
pub fn run(a: &InspectArgs) -> Result<ExitCode> {
    let file = &a.file;
    let bytes = shared::run::read_blob(file, None)?;
    let body = match runtime::decode(&bytes) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("{}: invalid controller blob: {e}", file.display());
            return Ok(ExitCode::FAILURE);
        }
    };
    let summary = planner::deployment::graph::summary(&body, bytes.len());
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        out!("{}", planner::deployment::graph::describe(&summary));
    }
    Ok(ExitCode::SUCCESS)
}
