//! `imas2 scenario`: list, show, validate and export scenarios.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::Subcommand;
use planner::scenarios::{load, render_map};
use shared::model::Model;
use shared::scenario::{Scenario, BUILTIN};
use site_import::{Options, Point, Region};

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
        /// Walls block views (`grid.line_of_sight = true`).
        #[arg(long)]
        line_of_sight: bool,
    },
    /// Print a scenario made from a site's map as TOML (docs/guide/your-site.md).
    #[command(subcommand)]
    Import(ImportCommand),
}

/// The map formats `imas2 scenario import` reads.
#[derive(Subcommand)]
pub enum ImportCommand {
    /// A ROS map_server occupancy map: its YAML file and the PGM or PNG image it names.
    RosMap(RosMapArgs),
}

/// `imas2 scenario import ros-map`: points are in the map frame, metres, x east, y north (as RViz shows them).
#[derive(clap::Args)]
pub struct RosMapArgs {
    /// map_server's YAML file (image, resolution, origin, negate, occupied_thresh, free_thresh, mode).
    pub map: PathBuf,
    /// Side of a grid cell, metres: a whole multiple of the map's resolution.
    #[arg(long, value_name = "METRES")]
    pub cell: f64,
    /// Where the robot enters: X,Y (the cell there) or X0,Y0:X1,Y1 (the free cells in that rectangle). Repeatable.
    #[arg(long, required = true, allow_hyphen_values = true, value_name = "X,Y|X0,Y0:X1,Y1", value_parser = parse_region)]
    pub entry: Vec<Region>,
    /// A robot type and its goal: NAME=X,Y. Repeatable, one type each.
    #[arg(long = "goal", required = true, value_name = "NAME=X,Y", value_parser = site_import::build::named::<Point>)]
    pub goals: Vec<(String, Point)>,
    /// A type's prior: NAME=P. Types without one share what the others leave equally.
    #[arg(long = "prior", value_name = "NAME=P", value_parser = site_import::build::named::<f64>)]
    pub priors: Vec<(String, f64)>,
    /// A candidate sensor at X,Y (ids 0, 1, … in the order given). Repeatable.
    #[arg(long = "sensor-at", allow_hyphen_values = true, value_name = "X,Y", value_parser = parse_point)]
    pub sensors_at: Vec<Point>,
    /// Candidate sensors drawn on free cells beside a wall (ids after the --sensor-at ones).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub sensors: usize,
    /// Reach of a view, metres (its radius in cells is this over --cell, rounded, at least 1).
    #[arg(long, value_name = "METRES", default_value_t = 3.0)]
    pub sensor_range: f64,
    /// Detection probability of every sensor.
    #[arg(long, default_value_t = 0.9)]
    pub detection: f64,
    /// False-alarm probability of every sensor.
    #[arg(long, default_value_t = 0.01)]
    pub false_alarm: f64,
    /// Time steps.
    #[arg(long, default_value_t = 80)]
    pub horizon: u32,
    /// The robot's motion noise (each orthogonal move's probability).
    #[arg(long, default_value_t = 0.05)]
    pub slip: f64,
    /// The robot's softmax temperature, in steps.
    #[arg(long, default_value_t = 0.5)]
    pub temperature: f64,
    /// Let views see through walls (by default walls block them: `grid.line_of_sight = true`).
    #[arg(long)]
    pub no_line_of_sight: bool,
    /// Seed of the drawn sensors' mount points.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The scenario's name (by default `site-` and the YAML file's name).
    #[arg(long)]
    pub name: Option<String>,
}

fn parse_region(s: &str) -> Result<Region, site_import::ParsePointError> {
    s.parse()
}

fn parse_point(s: &str) -> Result<Point, site_import::ParsePointError> {
    s.parse()
}

/// Imports a ROS map; the scenario on standard output, a summary on standard error.
fn import_ros_map(a: RosMapArgs) -> Result<()> {
    let stem = a.map.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "map".into());
    let options = Options {
        name: a.name.unwrap_or_else(|| format!("site-{stem}")),
        cell: a.cell,
        entry: a.entry,
        goals: a.goals,
        priors: a.priors,
        sensors_at: a.sensors_at,
        sensors: a.sensors,
        sensor_range: a.sensor_range,
        detection: a.detection,
        false_alarm: a.false_alarm,
        horizon: a.horizon,
        slip: a.slip,
        temperature: a.temperature,
        line_of_sight: !a.no_line_of_sight,
        seed: a.seed,
    };
    let imported = site_import::import(&a.map, &options)?;
    let s = &imported.scenario;
    let free = s.grid.width as usize * s.grid.height as usize - s.grid.obstacles.len();
    eprintln!(
        "{}: {}x{} pixels of {} m -> {}x{} cells of {} m, {free} free ({} free cells the entry cannot reach made obstacles), {} types, {} candidate sensors, fingerprint {:016x}",
        a.map.display(),
        imported.image_size.0,
        imported.image_size.1,
        imported.meta.resolution,
        s.grid.width,
        s.grid.height,
        s.grid.cell_size(),
        imported.unreachable_cells,
        s.types.len(),
        s.sensors.len(),
        s.fingerprint()
    );
    out!("{}", s.to_toml());
    Ok(())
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
        ScenarioCommand::Generate { kind: _, size, sensors, types, horizon, seed, line_of_sight } => {
            let (width, height) = parse_size(&size)?;
            let mut s = planner::generate::building(&planner::generate::BuildingSpec { width, height, sensors, types, horizon, seed })?;
            s.grid.line_of_sight = line_of_sight;
            out!("{}", s.to_toml());
        }
        ScenarioCommand::Import(ImportCommand::RosMap(args)) => import_ros_map(args)?,
        ScenarioCommand::Export { scenario } => match BUILTIN.iter().find(|b| b.0 == scenario) {
            // Built-ins keep their comments.
            Some((_, text)) => out!("{text}"),
            None => out!("{}", load(&scenario)?.to_toml()),
        },
    }
    Ok(ExitCode::SUCCESS)
}
