//! Finding scenarios by name or path, choosing sensors, and drawing maps.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{bail, Context, Result};
use shared::model::Model;
use shared::scenario::{builtin, Scenario, BUILTIN};

/// Where a scenario named on the command line comes from.
pub enum Source {
    /// A built-in scenario: its name and TOML text.
    Builtin(&'static str, &'static str),
    /// A file.
    File(std::path::PathBuf),
}

/// Whether `name_or_path` names a built-in scenario or a file: a built-in name that is also the name
/// of a file in the working directory is refused as ambiguous (`./NAME` names the file), and a path
/// that is there but cannot be followed (a symbolic link loop, a dangling link) is a file whose reading
/// then fails with the system's reason.
pub fn resolve(name_or_path: &str) -> Result<Source> {
    let path = Path::new(name_or_path);
    // `symlink_metadata`, not `exists`: a link that cannot be followed is still there.
    let there = std::fs::symlink_metadata(path).is_ok();
    match BUILTIN.iter().find(|b| b.0 == name_or_path) {
        Some(_) if there => bail!("'{name_or_path}' is both a built-in scenario and a file here: write ./{name_or_path} for the file, or rename it"),
        Some((name, text)) => Ok(Source::Builtin(name, text)),
        None if there => Ok(Source::File(path.to_path_buf())),
        None => {
            let names: Vec<&str> = BUILTIN.iter().map(|b| b.0).collect();
            bail!("no built-in scenario or file named '{name_or_path}' (built-ins: {})", names.join(", "))
        }
    }
}

/// The text of a scenario file (at most 16 MiB, a regular file, UTF-8).
pub fn read_file(path: &Path) -> Result<String> {
    let bytes = shared::run::read_limited(path, 16 << 20, None)?;
    String::from_utf8(bytes).with_context(|| format!("scenario file {}: not UTF-8 text", path.display()))
}

/// The built-in scenario called `name_or_path`, or else the scenario file at that path ([`resolve`]).
pub fn load(name_or_path: &str) -> Result<Scenario> {
    match resolve(name_or_path)? {
        Source::Builtin(name, _) => builtin(name).with_context(|| format!("built-in scenario {name}")),
        Source::File(path) => Scenario::from_toml(&read_file(&path)?).with_context(|| format!("scenario file {}", path.display())),
    }
}

/// Parses a sensor-id list — `none`, `all`, `0,3,5`, `0-4` or a mix such as `0-2,5` —
/// against the scenario's sensors. Returns ids in the order given.
///
/// # Errors
/// An id the scenario does not have, a repeated id, or a malformed item.
pub fn parse_sensor_ids(spec: &str, scenario: &Scenario) -> Result<Vec<u32>> {
    let spec = spec.trim();
    if spec == "none" || spec.is_empty() {
        return Ok(Vec::new());
    }
    if spec == "all" {
        return Ok(scenario.sensors.iter().map(|s| s.id).collect());
    }
    let mut ids = Vec::new();
    for item in spec.split(',') {
        let item = item.trim();
        let parse = |s: &str| -> Result<u32> {
            s.trim().parse::<u32>().with_context(|| format!("sensor list '{spec}': '{s}' is not a sensor id"))
        };
        let range = match item.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (parse(a)?, parse(b)?);
                if a > b {
                    bail!("sensor list '{spec}': range '{item}' is empty");
                }
                a..=b
            }
            None => {
                let a = parse(item)?;
                a..=a
            }
        };
        for id in range {
            if scenario.sensor_index(id).is_none() {
                let known: Vec<String> = scenario.sensors.iter().map(|s| s.id.to_string()).collect();
                bail!("sensor list '{spec}': scenario '{}' has no sensor {id} (it has {})", scenario.name, known.join(","));
            }
            if ids.contains(&id) {
                bail!("sensor list '{spec}': sensor {id} appears twice");
            }
            ids.push(id);
        }
    }
    Ok(ids)
}

/// An ASCII map of the scenario: `#` obstacle, `S` start cell, `A`, `B`, …
/// the goal of the first, second, … type, digits the sensors (ids 0–9; `*`
/// for others). Followed by a legend and a sensor table.
pub fn render_map(scenario: &Scenario, model: &Model) -> String {
    let (w, h) = (model.width() as i64, model.height() as i64);
    let mut grid = vec![vec!['.'; w as usize]; h as usize];
    for o in &scenario.grid.obstacles {
        grid[o[1] as usize][o[0] as usize] = '#';
    }
    for (c, weight) in scenario.start_cells() {
        if weight > 0.0 {
            grid[c[1] as usize][c[0] as usize] = 'S';
        }
    }
    for (i, t) in scenario.types.iter().enumerate() {
        grid[t.goal[1] as usize][t.goal[0] as usize] = (b'A' + (i % 26) as u8) as char;
    }
    for s in &scenario.sensors {
        grid[s.cell[1] as usize][s.cell[0] as usize] = if s.id < 10 { (b'0' + s.id as u8) as char } else { '*' };
    }
    let mut out = String::new();
    let _ = writeln!(out, "{} — {}x{}, horizon {}, fingerprint {:016x}", scenario.name, w, h, scenario.horizon, scenario.fingerprint());
    let _ = write!(out, "     ");
    for x in 0..w {
        let _ = write!(out, "{:>2}", x % 100);
    }
    out.push('\n');
    for (y, row) in grid.iter().enumerate() {
        let _ = write!(out, "  {y:>2} ");
        for c in row {
            let _ = write!(out, " {c}");
        }
        out.push('\n');
    }
    let _ = writeln!(out, "\n  # obstacle   S start cell   x east, y south");
    let framed = scenario.grid.cell_size_m.is_some();
    if framed {
        let [ox, oy] = scenario.grid.origin_m();
        let _ = writeln!(out, "  map frame: cells of {} m, the grid's lower-left corner at ({ox}, {oy}) m, x east, y north", scenario.grid.cell_size());
    }
    if scenario.grid.line_of_sight {
        let _ = writeln!(out, "  obstacles block views (line of sight)");
    }
    for (i, t) in scenario.types.iter().enumerate() {
        let _ = writeln!(
            out,
            "  {} goal of type '{}' (prior {}) at [{}, {}]",
            (b'A' + (i % 26) as u8) as char,
            t.name,
            t.prior,
            t.goal[0],
            t.goal[1]
        );
    }
    let _ = writeln!(out, "\n  sensor  cell      radius  detection  false-alarm  view cells NW/NE/SW/SE{}", if framed { "  x, y (m)" } else { "" });
    for (s, sm) in scenario.sensors.iter().zip(model.sensors()) {
        let views: Vec<String> = shared::ViewAction::ALL.iter().map(|&a| sm.view_cells(a).len().to_string()).collect();
        let cell = format!("[{}, {}]", s.cell[0], s.cell[1]);
        let mut views = views.join("/");
        if framed {
            let [x, y] = scenario.grid.cell_centre_m(s.cell);
            views = format!("{views:<22}  {x:.3}, {y:.3}");
        }
        let _ = writeln!(
            out,
            "  {:>6}  {cell:<8}  {:>6}  {:>9}  {:>11}  {views}",
            s.id,
            sm.radius,
            s.detection,
            s.false_alarm,
        );
    }
    out
}
