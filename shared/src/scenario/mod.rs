//! The scenario file format (TOML), its validation, and the built-in scenarios.
//!
//! The format is specified in `docs/scenario-format.md`. Parsing refuses
//! unknown fields; [`Scenario::validate`] then checks every cross-field rule
//! and names the offending field and value in its [`ScenarioError`]. A
//! scenario that validates always compiles into a [`Model`](crate::model::Model).
//!
//! This module owns the format's types, the file's text both ways, the fingerprint and the built-in
//! scenarios; `validate` the format's rules and [`ScenarioError`], which names the field that breaks one.
//!
//! Not for: what a scenario becomes ([`Model`](crate::model::Model) compiles it) or where a scenario
//! file comes from (the planner resolves names and files, `site-import` makes one of a map).

mod validate;

use std::fmt;
use std::string::{String, ToString};
use std::vec::Vec;

use serde::{Deserialize, Serialize};

pub use validate::{ScenarioError, MIN_PROBABILITY};
use validate::nothing_ignored;

/// Largest accepted grid side, so that every observation fits a `u16`.
pub const MAX_GRID_SIDE: u16 = 200;
/// Largest accepted horizon.
pub const MAX_HORIZON: u32 = 1000;
/// Largest number of candidate sensors: every sensor's views are tabulated
/// over the whole grid (about 1.5 MB each on a 200 × 200 grid).
pub const MAX_SENSORS: usize = 256;
/// Radius of the `"small"` sensing range.
pub const SMALL_RADIUS: u16 = 1;
/// Radius of the `"large"` sensing range.
pub const LARGE_RADIUS: u16 = 2;

/// A grid cell `[x, y]`, `x` east, `y` south, both from 0.
pub type CellCoord = [i64; 2];

/// A whole scenario: the world, the robot's behaviour and the candidate sensors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name, shown in reports.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Number of time steps; each selected sensor makes one observation per step.
    pub horizon: u32,
    /// Size and obstacles.
    pub grid: Grid,
    /// Motion noise.
    pub motion: Motion,
    /// How the robot picks its moves towards its goal.
    pub robot_policy: RobotPolicy,
    /// Distribution of the robot's first cell.
    pub start: Start,
    /// Robot types: the hidden quantity `Z`.
    pub types: Vec<RobotType>,
    /// Candidate sensors.
    #[serde(default)]
    pub sensors: Vec<Sensor>,
}

/// Grid size and obstacle cells.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    /// Number of columns.
    pub width: u16,
    /// Number of rows.
    pub height: u16,
    /// Side of one cell in metres: the grid's place in a site's map frame, with [`Grid::origin`].
    /// Without it a cell is 1 m and the grid's lower-left corner is at the frame's origin.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cell_size_m: Option<f64>,
    /// Map-frame coordinates (metres, x east, y north) of the grid's lower-left corner.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub origin: Option<[f64; 2]>,
    /// Whether obstacles block views: a view then holds only the cells of its quadrant that the
    /// sensor sees ([`crate::sight`]).
    #[serde(default, skip_serializing_if = "is_false")]
    pub line_of_sight: bool,
    /// Cells the robot can never enter. Moving into one leaves the robot in place.
    #[serde(default)]
    pub obstacles: Vec<CellCoord>,
}

fn is_false(b: &bool) -> bool {
    !*b
}

/// Smallest accepted `grid.cell_size_m`: a blob measures cells in whole millimetres.
pub const MIN_CELL_SIZE_M: f64 = 0.001;
/// Largest accepted `grid.cell_size_m`.
pub const MAX_CELL_SIZE_M: f64 = 1000.0;
/// Largest accepted magnitude of a `grid.origin` coordinate, metres.
pub const MAX_ORIGIN_M: f64 = 1e7;

impl Grid {
    /// Side of one cell, metres (1 without [`Grid::cell_size_m`]).
    pub fn cell_size(&self) -> f64 {
        self.cell_size_m.unwrap_or(1.0)
    }

    /// Side of one cell in whole millimetres, as blobs carry it.
    pub fn cell_size_mm(&self) -> u32 {
        // Validation holds the size to [MIN_CELL_SIZE_M, MAX_CELL_SIZE_M]: 1 ..= 10^6 mm.
        (self.cell_size() * 1000.0).round() as u32
    }

    /// Map-frame coordinates of the grid's lower-left corner (`[0, 0]` without [`Grid::origin`]).
    pub fn origin_m(&self) -> [f64; 2] {
        self.origin.unwrap_or([0.0, 0.0])
    }

    /// Map-frame coordinates (metres, x east, y north) of the centre of cell `[x, y]` (y south).
    pub fn cell_centre_m(&self, cell: CellCoord) -> [f64; 2] {
        let (size, [ox, oy]) = (self.cell_size(), self.origin_m());
        [ox + (cell[0] as f64 + 0.5) * size, oy + ((self.height as i64 - 1 - cell[1]) as f64 + 0.5) * size]
    }

    /// The cell that holds map-frame point `(x, y)`, `None` off the grid. A point on a boundary
    /// between cells belongs to the cell east or north of it.
    pub fn cell_at_m(&self, x: f64, y: f64) -> Option<CellCoord> {
        let (size, [ox, oy]) = (self.cell_size(), self.origin_m());
        let (cx, up) = (((x - ox) / size).floor(), ((y - oy) / size).floor());
        if !(cx >= 0.0 && up >= 0.0 && cx < self.width as f64 && up < self.height as f64) {
            return None;
        }
        Some([cx as i64, self.height as i64 - 1 - up as i64])
    }
}

/// Motion noise of the robot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Motion {
    /// Probability of each of the two moves orthogonal to the intended one;
    /// the intended move happens with `1 - 2 * slip`. `0` is deterministic.
    pub slip: f64,
}

/// The robot's stochastic shortest-path policy, computed by value iteration
/// on the expected number of steps to its type's goal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum RobotPolicy {
    /// `π(a | s) ∝ exp(-(Q(s, a) - min Q(s, ·)) / temperature)`.
    Softmax {
        /// Positive temperature, in steps.
        temperature: f64,
    },
    /// Uniform over the moves that minimise `Q(s, ·)` (ties within 1e-9).
    Argmax,
}

/// Distribution of the robot's first cell.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", deny_unknown_fields)]
pub enum Start {
    /// Uniform over the free cells of this column.
    Column(i64),
    /// Over these cells, proportional to the weights.
    Cells(Vec<WeightedCell>),
}

/// One start cell and its (unnormalised) weight.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WeightedCell {
    /// The cell.
    pub cell: CellCoord,
    /// Non-negative weight.
    pub weight: f64,
}

/// One robot type: a value of the hidden quantity `Z`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotType {
    /// Unique name.
    pub name: String,
    /// Prior probability; the priors sum to one.
    pub prior: f64,
    /// Absorbing goal cell the robot heads for.
    pub goal: CellCoord,
}

/// A candidate sensor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sensor {
    /// Unique id, the name users select it by.
    pub id: u32,
    /// Where it stands.
    pub cell: CellCoord,
    /// Size of each quadrant view.
    pub range: Range,
    /// Probability of detecting the robot when it is inside the chosen view.
    pub detection: f64,
    /// Probability of reporting a uniformly random cell of the chosen view when
    /// the robot was not detected.
    #[serde(default)]
    pub false_alarm: f64,
}

/// Sensing range: the Chebyshev radius of each quadrant view.
///
/// A view of radius `r` in direction `(sx, sy)` holds the free cells
/// `(x + sx·i, y + sy·j)` with `0 <= i, j <= r`, so neighbouring views share the
/// sensor's row and column.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Range {
    /// Radius [`SMALL_RADIUS`].
    Small,
    /// Radius [`LARGE_RADIUS`].
    Large,
    /// An explicit radius.
    Radius(i64),
}

impl Range {
    /// The radius in cells.
    pub fn radius(self) -> i64 {
        match self {
            Range::Small => SMALL_RADIUS as i64,
            Range::Large => LARGE_RADIUS as i64,
            Range::Radius(r) => r,
        }
    }
}

impl Serialize for Range {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Range::Small => s.serialize_str("small"),
            Range::Large => s.serialize_str("large"),
            Range::Radius(r) => s.serialize_i64(*r),
        }
    }
}

impl<'de> Deserialize<'de> for Range {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = Range;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("\"small\", \"large\" or a positive integer radius")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Range, E> {
                match v {
                    "small" => Ok(Range::Small),
                    "large" => Ok(Range::Large),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Str(v), &self)),
                }
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Range, E> {
                Ok(Range::Radius(v))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Range, E> {
                Ok(Range::Radius(i64::try_from(v).unwrap_or(i64::MAX)))
            }
        }
        d.deserialize_any(V)
    }
}

impl Scenario {
    /// Parses TOML text and validates it.
    pub fn from_toml(text: &str) -> Result<Scenario, ScenarioError> {
        let table: toml::Table = toml::from_str(text).map_err(|e| ScenarioError::Parse(e.to_string()))?;
        let scenario = Scenario::deserialize(table.clone()).map_err(|e| ScenarioError::Parse(e.to_string()))?;
        let read_back = toml::Table::try_from(&scenario).map_err(|e| ScenarioError::Parse(e.to_string()))?;
        nothing_ignored(&toml::Value::Table(table), &toml::Value::Table(read_back), "")?;
        scenario.validate()?;
        Ok(scenario)
    }

    /// The scenario as TOML text that [`Scenario::from_toml`] accepts.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a scenario always serialises to TOML")
    }

    /// A fingerprint of everything that defines the model (all but `name` and
    /// `description`): CRC-64/XZ of its canonical TOML. Plans and controller
    /// blobs carry it so that a controller is never run against another world.
    pub fn fingerprint(&self) -> u64 {
        let mut canonical = self.clone();
        canonical.name.clear();
        canonical.description.clear();
        crc::Crc::<u64>::new(&crc::CRC_64_XZ).checksum(canonical.to_toml().as_bytes())
    }

    /// Position of the sensor with this id in [`Scenario::sensors`].
    pub fn sensor_index(&self, id: u32) -> Option<usize> {
        self.sensors.iter().position(|s| s.id == id)
    }

    /// Start cells and their unnormalised weights. For a `column` start these
    /// are the column's free cells, weight 1 each. Checked by [`Scenario::validate`].
    pub fn start_cells(&self) -> Vec<(CellCoord, f64)> {
        match &self.start {
            Start::Column(x) => (0..self.grid.height as i64)
                .map(|y| [*x, y])
                .filter(|c| !self.grid.obstacles.contains(c))
                .map(|c| (c, 1.0))
                .collect(),
            Start::Cells(cells) => cells.iter().map(|wc| (wc.cell, wc.weight)).collect(),
        }
    }
}

/// The built-in scenarios: `(name, TOML text)`. See `docs/paper-reconstruction.md`.
pub const BUILTIN: [(&str, &str); 5] = [
    ("paper-det-small", include_str!("../../scenarios/paper-det-small.toml")),
    ("paper-det-large", include_str!("../../scenarios/paper-det-large.toml")),
    ("paper-stoch-small", include_str!("../../scenarios/paper-stoch-small.toml")),
    ("paper-stoch-large", include_str!("../../scenarios/paper-stoch-large.toml")),
    ("tiny", include_str!("../../scenarios/tiny.toml")),
];

/// The built-in scenario with this name.
pub fn builtin(name: &str) -> Option<Scenario> {
    BUILTIN
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, text)| Scenario::from_toml(text).expect("built-in scenarios are valid"))
}
