//! `imas2 scenario`: list, show, validate and export scenarios.

use std::process::ExitCode;

use anyhow::Result;
use clap::Subcommand;
use planner::scenarios::{load, render_map};
use shared::model::Model;
use shared::scenario::{Scenario, BUILTIN};

#[derive(Subcommand)]
pub enum ScenarioCommand {
    /// One built-in scenario per line: name, then description.
    List,
    /// An ASCII map of a scenario with its sensors.
    Show {
        /// Built-in name or TOML file.
        scenario: String,
    },
    /// Exit 0 if the file is a valid scenario, else print the error and exit 1.
    Validate {
        /// TOML file, or a built-in name (`./NAME` for a file named like a built-in).
        file: String,
    },
    /// Print a scenario as TOML (accepted by `validate`).
    Export {
        /// Built-in name or TOML file.
        scenario: String,
    },
    /// Print a generated site-scale scenario as TOML.
    Generate {
        /// What to generate: `building` (rooms and corridors by recursive division, one door per wall).
        #[arg(value_parser = ["building"])]
        kind: String,
        /// Columns x rows, e.g. `100x100`.
        #[arg(long, default_value = "40x40")]
        size: String,
        /// Candidate sensors, on distinct free cells.
        #[arg(long, default_value_t = 30)]
        sensors: usize,
        /// Robot types, each with its own goal.
        #[arg(long, default_value_t = 3)]
        types: usize,
        /// Time steps.
        #[arg(long, default_value_t = 40)]
        horizon: u32,
        /// Seed of every draw.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

/// `WxH` as two sides.
fn parse_size(size: &str) -> Result<(u16, u16)> {
    let bad = || anyhow::anyhow!("--size {size}: expected WIDTHxHEIGHT, e.g. 100x100");
    let (w, h) = size.split_once(['x', 'X']).ok_or_else(bad)?;
    Ok((w.trim().parse().map_err(|_| bad())?, h.trim().parse().map_err(|_| bad())?))
}

/// Runs `imas2 scenario …`.
pub fn run(c: ScenarioCommand) -> Result<ExitCode> {
    match c {
        ScenarioCommand::List => {
            for (name, text) in BUILTIN {
                let s = Scenario::from_toml(text)?;
                outln!("{name}\t{}", s.description);
            }
        }
        ScenarioCommand::Show { scenario } => {
            let s = load(&scenario)?;
            let m = Model::new(&s)?;
            out!("{}", render_map(&s, &m));
        }
        ScenarioCommand::Validate { file } => {
            let text = match planner::scenarios::resolve(&file)? {
                planner::scenarios::Source::Builtin(_, text) => text.to_string(),
                planner::scenarios::Source::File(path) => planner::scenarios::read_file(&path)?,
            };
            match Scenario::from_toml(&text) {
                Ok(s) => outln!("{file}: valid scenario '{}', fingerprint {:016x}", s.name, s.fingerprint()),
                Err(e) => {
                    eprintln!("{}", crate::terminal_safe(&format!("{file}: invalid scenario: {e}")));
                    return Ok(ExitCode::FAILURE);
                }
            }
        }
        ScenarioCommand::Generate { kind: _, size, sensors, types, horizon, seed } => {
            let (width, height) = parse_size(&size)?;
            let s = planner::generate::building(&planner::generate::BuildingSpec { width, height, sensors, types, horizon, seed })?;
            out!("{}", s.to_toml());
        }
        ScenarioCommand::Export { scenario } => match BUILTIN.iter().find(|b| b.0 == scenario) {
            // Built-ins keep their comments.
            Some((_, text)) => out!("{text}"),
            None => out!("{}", load(&scenario)?.to_toml()),
        },
    }
    Ok(ExitCode::SUCCESS)
}
