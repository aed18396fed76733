//! The scenario of a cut map: the robot's entry, its types' goals and the candidate sensors, all given
//! in the map frame (metres, x east, y north, as RViz shows them).
//!
//! Free cells that the robot cannot reach from the entry become obstacles, so every free cell of the
//! scenario is one the robot may visit. Sensors stand where `--sensor-at` puts them and on `--sensors`
//! mount points drawn from `--seed`: free cells beside a wall (a 4-neighbour that is an obstacle or
//! off the map).

use std::str::FromStr;

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shared::scenario::{CellCoord, Grid, Motion, Range, RobotPolicy, RobotType, Scenario, Sensor, Start, WeightedCell, MAX_GRID_SIDE, MAX_HORIZON, MAX_SENSORS};

use crate::cells::CellGrid;
use crate::meta::MapMeta;
use crate::ImportError;

/// A point of the map frame, metres: `X,Y`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// East.
    pub x: f64,
    /// North.
    pub y: f64,
}

/// Why a map-frame point (`X,Y`) or region (`X0,Y0:X1,Y1`) does not parse; each names the point's text.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ParsePointError {
    /// No comma between the coordinates.
    #[error("{given:?}: expected X,Y in metres")]
    NotAPair {
        /// The point's text.
        given: String,
    },
    /// A coordinate that is not a finite number.
    #[error("{given:?}: {coordinate:?} is not a finite number of metres")]
    NotANumber {
        /// The point's text.
        given: String,
        /// The coordinate's text.
        coordinate: String,
    },
}

impl FromStr for Point {
    type Err = ParsePointError;
    fn from_str(s: &str) -> Result<Point, ParsePointError> {
        let (x, y) = s.split_once(',').ok_or_else(|| ParsePointError::NotAPair { given: s.into() })?;
        let number = |v: &str| v.trim().parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| ParsePointError::NotANumber { given: s.into(), coordinate: v.trim().into() });
        Ok(Point { x: number(x)?, y: number(y)? })
    }
}

impl std::fmt::Display for Point {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "({}, {}) m", self.x, self.y)
    }
}

/// Where the robot enters: a point, or every free cell whose centre lies in a rectangle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Region {
    /// The cell holding this point: `X,Y`.
    Point(Point),
    /// The free cells whose centres lie in the rectangle with these opposite corners: `X0,Y0:X1,Y1`.
    Rectangle(Point, Point),
}

impl FromStr for Region {
    type Err = ParsePointError;
    fn from_str(s: &str) -> Result<Region, ParsePointError> {
        match s.split_once(':') {
            Some((a, b)) => Ok(Region::Rectangle(a.parse()?, b.parse()?)),
            None => Ok(Region::Point(s.parse()?)),
        }
    }
}

/// `NAME=VALUE`, split.
pub fn named<T: FromStr>(s: &str) -> Result<(String, T), String>
where
    T::Err: std::fmt::Display,
{
    let (name, value) = s.split_once('=').ok_or_else(|| format!("{s:?}: expected NAME=VALUE"))?;
    let name = name.trim();
    if name.is_empty() || name.chars().any(char::is_control) {
        return Err(format!("{s:?}: the name must be non-empty printable text"));
    }
    Ok((name.to_string(), value.parse().map_err(|e| format!("{s:?}: {e}"))?))
}

/// Everything an import is told besides the files.
#[derive(Clone, Debug, PartialEq)]
pub struct Options {
    /// The scenario's name.
    pub name: String,
    /// Side of a cell, metres: a whole multiple of the map's resolution.
    pub cell: f64,
    /// Where the robot enters (its start cells, equally likely).
    pub entry: Vec<Region>,
    /// One robot type per goal: its name and the point it heads for.
    pub goals: Vec<(String, Point)>,
    /// Priors by type name; types without one share what the others leave, equally.
    pub priors: Vec<(String, f64)>,
    /// Sensors at these points (ids 0, 1, … in this order).
    pub sensors_at: Vec<Point>,
    /// Sensors on this many mount points drawn from `seed` (ids after those of `sensors_at`).
    pub sensors: usize,
    /// The views' reach, metres: a view's radius is this over the cell side, rounded (at least 1).
    pub sensor_range: f64,
    /// Detection probability of every sensor.
    pub detection: f64,
    /// False-alarm probability of every sensor.
    pub false_alarm: f64,
    /// Time steps.
    pub horizon: u32,
    /// The robot's motion noise (`motion.slip`).
    pub slip: f64,
    /// The robot's softmax temperature.
    pub temperature: f64,
    /// Whether walls block views (`grid.line_of_sight`).
    pub line_of_sight: bool,
    /// Seed of the mount points' draw.
    pub seed: u64,
}

impl Options {
    /// The defaults for a map: cells of `cell` metres, the robot model of `scenario generate building`.
    pub fn new(name: impl Into<String>, cell: f64) -> Options {
        Options {
            name: name.into(),
            cell,
            entry: Vec::new(),
            goals: Vec::new(),
            priors: Vec::new(),
            sensors_at: Vec::new(),
            sensors: 0,
            sensor_range: 3.0,
            detection: 0.9,
            false_alarm: 0.01,
            horizon: 80,
            slip: 0.05,
            temperature: 0.5,
            line_of_sight: true,
            seed: 0,
        }
    }
}

/// The scenario of `grid`, and how many free cells the entry cannot reach (made obstacles).
///
/// # Errors
/// [`ImportError::Option`] naming the option and the point: a point off the map or on an obstacle,
/// a goal the entry cannot reach, more sensors than mount points, a number out of range.
pub fn scenario(mut grid: CellGrid, meta: &MapMeta, o: &Options) -> Result<(Scenario, usize), ImportError> {
    let frame = Grid {
        width: grid.width,
        height: grid.height,
        cell_size_m: Some(grid.cell),
        origin: Some(grid.origin),
        line_of_sight: o.line_of_sight,
        obstacles: Vec::new(),
    };
    let starts = entry_cells(&frame, &grid, o)?;
    let reach = grid.reachable(&starts);
    let unreachable = grid.free.iter().zip(&reach).filter(|(f, r)| **f && !**r).count();
    let map_free = std::mem::replace(&mut grid.free, reach);
    let types = robot_types(&frame, &grid, &map_free, o)?;
    let radius = check_robot_and_sensor_numbers(&grid, o)?;
    let cells = sensor_cells(&frame, &grid, &map_free, o)?;
    let sensors = cells
        .iter()
        .enumerate()
        .map(|(id, &cell)| Sensor { id: id as u32, cell, range: Range::Radius(radius), detection: o.detection, false_alarm: o.false_alarm })
        .collect();
    let obstacles = grid.cells().filter(|&c| !grid.is_free(c)).collect();
    let scenario = Scenario {
        name: o.name.clone(),
        description: format!(
            "Imported from {} ({} m a pixel, cells of {} m, {}x{} cells, origin ({}, {}) m).",
            meta.yaml.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default(),
            meta.resolution,
            grid.cell,
            grid.width,
            grid.height,
            grid.origin[0],
            grid.origin[1]
        ),
        horizon: o.horizon,
        grid: Grid { obstacles, ..frame },
        motion: Motion { slip: o.slip },
        robot_policy: RobotPolicy::Softmax { temperature: o.temperature },
        start: Start::Cells(starts.iter().map(|&cell| WeightedCell { cell, weight: 1.0 }).collect()),
        types,
        sensors,
    };
    // Every rule was checked above, naming its option; the format's own check stays the last word.
    scenario.validate().map_err(|e| ImportError::option("the scenario", e.to_string()))?;
    Ok((scenario, unreachable))
}

/// The robot's start cells (`--entry`): the cells of its points and the free cells whose centres its
/// rectangles hold, in row order, each once.
fn entry_cells(frame: &Grid, grid: &CellGrid, o: &Options) -> Result<Vec<CellCoord>, ImportError> {
    if o.entry.is_empty() {
        return Err(ImportError::option("--entry", "give at least one entry point or rectangle (X,Y or X0,Y0:X1,Y1)"));
    }
    let mut starts: Vec<CellCoord> = Vec::new();
    for region in &o.entry {
        match *region {
            Region::Point(p) => starts.push(locate(frame, grid, &grid.free, "--entry", p)?),
            Region::Rectangle(a, b) => {
                let (x0, x1, y0, y1) = (a.x.min(b.x), a.x.max(b.x), a.y.min(b.y), a.y.max(b.y));
                let inside: Vec<CellCoord> = grid
                    .cells()
                    .filter(|&c| {
                        let [cx, cy] = frame.cell_centre_m(c);
                        grid.is_free(c) && (x0..=x1).contains(&cx) && (y0..=y1).contains(&cy)
                    })
                    .collect();
                if inside.is_empty() {
                    return Err(ImportError::option("--entry", format!("the rectangle {a} to {b} holds the centre of no free cell")));
                }
                starts.extend(inside);
            }
        }
    }
    starts.sort_unstable_by_key(|c| (c[1], c[0]));
    starts.dedup();
    Ok(starts)
}

/// One robot type per `--goal`, each goal a cell the entry reaches (`grid.free`) and free on the map
/// (`map_free`); priors as `--prior` gives them, the types without one sharing what the others leave.
fn robot_types(frame: &Grid, grid: &CellGrid, map_free: &[bool], o: &Options) -> Result<Vec<RobotType>, ImportError> {
    if o.goals.is_empty() {
        return Err(ImportError::option("--goal", "give at least one robot type as NAME=X,Y"));
    }
    if o.goals.len() > 26 {
        return Err(ImportError::option("--goal", format!("{} types, more than 26", o.goals.len())));
    }
    let mut types = Vec::with_capacity(o.goals.len());
    for (i, (name, p)) in o.goals.iter().enumerate() {
        if o.goals[..i].iter().any(|(n, _)| n == name) {
            return Err(ImportError::option("--goal", format!("type {name:?} is given twice")));
        }
        let c = locate(frame, grid, map_free, "--goal", *p).map_err(|e| match e {
            ImportError::Option { option, why } => ImportError::Option { option, why: format!("{name}={why}") },
            e => e,
        })?;
        types.push(RobotType { name: name.clone(), prior: f64::NAN, goal: c });
    }
    let mut given = 0.0;
    for (name, p) in &o.priors {
        let t = types.iter_mut().find(|t| &t.name == name).ok_or_else(|| ImportError::option("--prior", format!("{name}: no --goal names this type")))?;
        if !(p.is_finite() && (0.0..=1.0).contains(p)) {
            return Err(ImportError::option("--prior", format!("{name}={p} is outside [0, 1]")));
        }
        if !t.prior.is_nan() {
            return Err(ImportError::option("--prior", format!("{name} is given twice")));
        }
        t.prior = *p;
        given += p;
    }
    let rest = types.iter().filter(|t| t.prior.is_nan()).count();
    if given > 1.0 + 1e-9 || (rest == 0 && (given - 1.0).abs() > 1e-9) {
        return Err(ImportError::option("--prior", format!("the priors given sum to {given}, not 1")));
    }
    for t in types.iter_mut().filter(|t| t.prior.is_nan()) {
        t.prior = (1.0 - given) / rest as f64;
    }
    Ok(types)
}

/// The numbers of the robot's and the sensors' models, each in its range, naming its option; returns
/// the views' radius in cells.
fn check_robot_and_sensor_numbers(grid: &CellGrid, o: &Options) -> Result<i64, ImportError> {
    let radius = (o.sensor_range / grid.cell).round();
    if !(o.sensor_range.is_finite() && o.sensor_range > 0.0 && radius <= f64::from(MAX_GRID_SIDE)) {
        return Err(ImportError::option("--sensor-range", format!("{} m is not a positive reach of at most {MAX_GRID_SIDE} cells of {} m", o.sensor_range, grid.cell)));
    }
    let radius = radius.max(1.0) as i64;
    for (option, v) in [("--detection", o.detection), ("--false-alarm", o.false_alarm)] {
        if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
            return Err(ImportError::option(option, format!("{v} is outside [0, 1]")));
        }
    }
    if !(1..=MAX_HORIZON).contains(&o.horizon) {
        return Err(ImportError::option("--horizon", format!("{} is outside 1..={MAX_HORIZON}", o.horizon)));
    }
    if !(o.slip.is_finite() && (0.0..0.5).contains(&o.slip)) {
        return Err(ImportError::option("--slip", format!("{} is outside [0, 0.5)", o.slip)));
    }
    if !(o.temperature.is_finite() && o.temperature > 0.0) {
        return Err(ImportError::option("--temperature", format!("{} is not positive", o.temperature)));
    }
    Ok(radius)
}

/// The candidate sensors' cells: those of `--sensor-at`, then `--sensors` mount points (free cells
/// beside a wall) drawn from `--seed`, in row order; at least one, at most [`MAX_SENSORS`].
fn sensor_cells(frame: &Grid, grid: &CellGrid, map_free: &[bool], o: &Options) -> Result<Vec<CellCoord>, ImportError> {
    let mut cells: Vec<CellCoord> = Vec::new();
    for p in &o.sensors_at {
        cells.push(locate(frame, grid, map_free, "--sensor-at", *p)?);
    }
    if o.sensors > 0 {
        let mut mounts: Vec<CellCoord> = grid
            .cells()
            .filter(|&c| grid.is_free(c) && !cells.contains(&c))
            .filter(|&[x, y]| [[x + 1, y], [x - 1, y], [x, y + 1], [x, y - 1]].iter().any(|&n| !grid.is_free(n)))
            .collect();
        if o.sensors > mounts.len() {
            return Err(ImportError::option("--sensors", format!("{} mount points asked for, the map has {} (free cells beside a wall)", o.sensors, mounts.len())));
        }
        mounts.shuffle(&mut ChaCha8Rng::seed_from_u64(o.seed));
        let mut drawn = mounts[..o.sensors].to_vec();
        drawn.sort_unstable_by_key(|c| (c[1], c[0]));
        cells.extend(drawn);
    }
    if cells.is_empty() {
        return Err(ImportError::option("--sensors", "give --sensor-at X,Y or --sensors N: the scenario needs candidate sensors"));
    }
    if cells.len() > MAX_SENSORS {
        return Err(ImportError::option("--sensors", format!("{} sensors, more than the {MAX_SENSORS} a scenario may have", cells.len())));
    }
    Ok(cells)
}

/// The free cell holding map-frame point `p`, given for `option`: refused off the map, outside the
/// map's free space (`map_free`), or where the entry cannot reach (`grid.free` after the search).
fn locate(frame: &Grid, grid: &CellGrid, map_free: &[bool], option: &'static str, p: Point) -> Result<CellCoord, ImportError> {
    let c = frame.cell_at_m(p.x, p.y).ok_or_else(|| {
        let [x0, y0] = grid.origin;
        let (x1, y1) = (x0 + grid.cell * f64::from(grid.width), y0 + grid.cell * f64::from(grid.height));
        ImportError::option(option, format!("{p} is off the map, which spans x {x0} to {x1} m and y {y0} to {y1} m"))
    })?;
    let index = c[1] as usize * grid.width as usize + c[0] as usize;
    if !map_free[index] {
        return Err(ImportError::option(option, format!("{p} is in cell [{}, {}], which is not free space on the map (a wall, an obstacle or unknown)", c[0], c[1])));
    }
    if !grid.free[index] {
        return Err(ImportError::option(option, format!("{p} is in cell [{}, {}], which the robot cannot reach from the entry", c[0], c[1])));
    }
    Ok(c)
}
