//! `imas2 report`: `DIR/report/` from what the stages left in `DIR` (written by [`crate::report`]).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::Args;

/// `imas2 report`: the run directory's HTML report.
#[derive(Args)]
pub struct ReportArgs {
    /// Run or plan directory.
    #[arg(long)]
    dir: PathBuf,
    /// The site's ROS map (map.yaml) the scenario was imported from: drawn under the grid (kept in DIR/site.png).
    #[arg(long)]
    map: Option<PathBuf>,
}

/// Runs `imas2 report`.
pub fn run(a: &ReportArgs) -> Result<ExitCode> {
    if let Some(map) = &a.map {
        crate::report::keep_site_picture(&a.dir, map)?;
    }
    outln!("{}", crate::report::write_report(&a.dir)?.display());
    Ok(ExitCode::SUCCESS)
}
