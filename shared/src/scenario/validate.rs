//! The rules of `docs/scenario-format.md`, checked in document order ([`Scenario::validate`]), the
//! refusal of what parsing accepted but a scenario would not use, and [`ScenarioError`], which names
//! the field that breaks a rule and the value found there.
//!
//! Not for: the format's types or the file's text (`scenario`).

use std::collections::HashSet;
use std::format;
use std::string::{String, ToString};
use std::vec;

use super::{CellCoord, Grid, RobotPolicy, Scenario, Start, MAX_CELL_SIZE_M, MAX_GRID_SIDE, MAX_HORIZON, MAX_ORIGIN_M, MAX_SENSORS, MIN_CELL_SIZE_M};

/// Why a scenario was refused. Every variant names the offending field
/// (as a path such as `sensors[2].cell`) and the value found there.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    /// Not TOML, or not the scenario format (unknown field, wrong type, missing field).
    #[error("{0}")]
    Parse(String),
    /// The grid is empty or larger than [`MAX_GRID_SIDE`].
    #[error("grid: size {width}x{height} is outside 1..={max} per side")]
    GridSize {
        /// Width given.
        width: u16,
        /// Height given.
        height: u16,
        /// Largest accepted side.
        max: u16,
    },
    /// `horizon` is 0 or above [`MAX_HORIZON`].
    #[error("horizon: {0} is outside 1..={MAX_HORIZON}")]
    Horizon(u32),
    /// A cell lies outside the grid.
    #[error("{field}: cell [{}, {}] is off the {width}x{height} grid", cell[0], cell[1])]
    CellOffGrid {
        /// Field path.
        field: String,
        /// The cell.
        cell: CellCoord,
        /// Grid width.
        width: u16,
        /// Grid height.
        height: u16,
    },
    /// A cell that must be free is an obstacle.
    #[error("{field}: cell [{}, {}] is an obstacle", cell[0], cell[1])]
    CellOnObstacle {
        /// Field path.
        field: String,
        /// The cell.
        cell: CellCoord,
    },
    /// The same cell or name appears twice in a list.
    #[error("{field}: {value} already appears at {first}")]
    Duplicate {
        /// Field path of the second occurrence.
        field: String,
        /// The repeated value.
        value: String,
        /// Field path of the first occurrence.
        first: String,
    },
    /// A number is outside its allowed range.
    #[error("{field}: {value} is outside {expected}")]
    OutOfRange {
        /// Field path.
        field: String,
        /// The number given.
        value: f64,
        /// The allowed range, in words.
        expected: &'static str,
    },
    /// A nonzero probability too small for the filter's arithmetic.
    #[error("{field}: {value:e} is a nonzero probability below {MIN_PROBABILITY:e}: the filter's likelihoods, products of such factors, would underflow to 0 (a subnormal or nearly so); write 0 or a larger value")]
    Underflow {
        /// Field path.
        field: String,
        /// The number given.
        value: f64,
    },
    /// A value the file gives that the scenario would not use.
    #[error("{field}: {reason}")]
    Ignored {
        /// Field path.
        field: String,
        /// Why it is not used.
        reason: String,
    },
    /// More candidate sensors than [`MAX_SENSORS`].
    #[error("sensors: {0} sensors, more than the {MAX_SENSORS} a scenario may have")]
    TooManySensors(usize),
    /// A list that must not be empty is.
    #[error("{field}: {why}")]
    Empty {
        /// Field path.
        field: String,
        /// What is missing.
        why: &'static str,
    },
    /// The priors of the types do not sum to one.
    #[error("types[*].prior: priors sum to {sum:.6}, not 1")]
    PriorSum {
        /// The sum found.
        sum: f64,
    },
    /// A start cell cannot reach a type's goal.
    #[error("types[{type_index}].goal: [{}, {}] of type '{type_name}' is unreachable from start cell [{}, {}]", goal[0], goal[1], from[0], from[1])]
    GoalUnreachable {
        /// Index of the type.
        type_index: usize,
        /// Its name.
        type_name: String,
        /// Its goal.
        goal: CellCoord,
        /// A start cell with positive weight that cannot reach it.
        from: CellCoord,
    },
}

impl Scenario {
    /// Checks every rule of `docs/scenario-format.md`, in document order,
    /// and reports the first one broken.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        self.check_grid()?;
        if self.horizon == 0 || self.horizon > MAX_HORIZON {
            return Err(ScenarioError::Horizon(self.horizon));
        }
        let obstacles = self.check_obstacles()?;
        self.check_motion()?;
        self.check_start(&obstacles)?;
        self.check_types(&obstacles)?;
        self.check_sensors(&obstacles)?;
        self.check_reachable(&obstacles)
    }

    /// The grid's size, cell size and origin.
    fn check_grid(&self) -> Result<(), ScenarioError> {
        let Grid { width, height, .. } = self.grid;
        if width == 0 || height == 0 || width > MAX_GRID_SIDE || height > MAX_GRID_SIDE {
            return Err(ScenarioError::GridSize { width, height, max: MAX_GRID_SIDE });
        }
        if let Some(size) = self.grid.cell_size_m {
            if !(size.is_finite() && (MIN_CELL_SIZE_M..=MAX_CELL_SIZE_M).contains(&size)) {
                return Err(ScenarioError::OutOfRange { field: "grid.cell_size_m".to_string(), value: size, expected: "[0.001, 1000] metres" });
            }
        }
        if let Some(origin) = self.grid.origin {
            if self.grid.cell_size_m.is_none() {
                return Err(ScenarioError::Empty { field: "grid.origin".to_string(), why: "an origin needs grid.cell_size_m" });
            }
            for (axis, v) in ["grid.origin[0]", "grid.origin[1]"].into_iter().zip(origin) {
                if !(v.is_finite() && v.abs() <= MAX_ORIGIN_M) {
                    return Err(ScenarioError::OutOfRange { field: axis.to_string(), value: v, expected: "[-1e7, 1e7] metres" });
                }
            }
        }
        Ok(())
    }

    /// The obstacles, each on the grid and listed once; they are returned as a set.
    fn check_obstacles(&self) -> Result<HashSet<CellCoord>, ScenarioError> {
        let mut obstacles = HashSet::new();
        for (i, &c) in self.grid.obstacles.iter().enumerate() {
            let field = format!("grid.obstacles[{i}]");
            self.check_on_grid(&field, c)?;
            if !obstacles.insert(c) {
                let first = self.grid.obstacles.iter().position(|&o| o == c).unwrap_or(0);
                return Err(ScenarioError::Duplicate {
                    field,
                    value: format!("[{}, {}]", c[0], c[1]),
                    first: format!("grid.obstacles[{first}]"),
                });
            }
        }
        Ok(obstacles)
    }

    /// The motion's slip and the robot policy's temperature.
    fn check_motion(&self) -> Result<(), ScenarioError> {
        if self.motion.slip > 0.0 && self.motion.slip < MIN_PROBABILITY {
            return Err(ScenarioError::Underflow { field: "motion.slip".to_string(), value: self.motion.slip });
        }
        if !(self.motion.slip.is_finite() && (0.0..0.5).contains(&self.motion.slip)) {
            // 0.5 would leave the intended move probability 0: a corridor could trap the robot.
            return Err(ScenarioError::OutOfRange { field: "motion.slip".to_string(), value: self.motion.slip, expected: "[0, 0.5)" });
        }
        if let RobotPolicy::Softmax { temperature } = self.robot_policy {
            if !(temperature.is_finite() && temperature > 0.0) {
                return Err(ScenarioError::OutOfRange {
                    field: "robot_policy.temperature".to_string(),
                    value: temperature,
                    expected: "(0, inf)",
                });
            }
        }
        Ok(())
    }

    /// The start: a column of the grid with a free cell, or free cells listed once with finite
    /// weights that are not all zero.
    fn check_start(&self, obstacles: &HashSet<CellCoord>) -> Result<(), ScenarioError> {
        match &self.start {
            Start::Column(x) => {
                if *x < 0 || *x >= self.grid.width as i64 {
                    return Err(ScenarioError::OutOfRange {
                        field: "start.column".to_string(),
                        value: *x as f64,
                        expected: "the grid's columns",
                    });
                }
                if self.start_cells().is_empty() {
                    return Err(ScenarioError::Empty {
                        field: "start.column".to_string(),
                        why: "every cell of this column is an obstacle",
                    });
                }
            }
            Start::Cells(cells) => {
                if cells.is_empty() {
                    return Err(ScenarioError::Empty { field: "start.cells".to_string(), why: "no start cell given" });
                }
                let mut seen = HashSet::new();
                let mut total = 0.0;
                for (i, wc) in cells.iter().enumerate() {
                    let field = format!("start.cells[{i}].cell");
                    self.check_free(&field, wc.cell, obstacles)?;
                    if !seen.insert(wc.cell) {
                        let first = cells.iter().position(|o| o.cell == wc.cell).unwrap_or(0);
                        return Err(ScenarioError::Duplicate {
                            field,
                            value: format!("[{}, {}]", wc.cell[0], wc.cell[1]),
                            first: format!("start.cells[{first}].cell"),
                        });
                    }
                    if !(wc.weight.is_finite() && wc.weight >= 0.0) {
                        return Err(ScenarioError::OutOfRange {
                            field: format!("start.cells[{i}].weight"),
                            value: wc.weight,
                            expected: "[0, inf)",
                        });
                    }
                    total += wc.weight;
                    if !total.is_finite() {
                        return Err(ScenarioError::OutOfRange {
                            field: format!("start.cells[{i}].weight"),
                            value: wc.weight,
                            expected: "weights whose sum is finite",
                        });
                    }
                }
                if total <= 0.0 {
                    return Err(ScenarioError::Empty { field: "start.cells".to_string(), why: "all weights are zero" });
                }
            }
        }
        Ok(())
    }

    /// The robot types: at least one, named once each, priors that are probabilities summing to
    /// one, goals on free cells.
    fn check_types(&self, obstacles: &HashSet<CellCoord>) -> Result<(), ScenarioError> {
        if self.types.is_empty() {
            return Err(ScenarioError::Empty { field: "types".to_string(), why: "at least one robot type is needed" });
        }
        let mut sum = 0.0;
        for (i, t) in self.types.iter().enumerate() {
            if t.name.is_empty() {
                return Err(ScenarioError::Empty { field: format!("types[{i}].name"), why: "the name is empty" });
            }
            if let Some(first) = self.types[..i].iter().position(|o| o.name == t.name) {
                return Err(ScenarioError::Duplicate {
                    field: format!("types[{i}].name"),
                    value: format!("'{}'", t.name),
                    first: format!("types[{first}].name"),
                });
            }
            check_probability(&format!("types[{i}].prior"), t.prior, 1.0, "[0, 1]")?;
            sum += t.prior;
            self.check_free(&format!("types[{i}].goal"), t.goal, obstacles)?;
        }
        if (sum - 1.0).abs() > 1e-9 {
            return Err(ScenarioError::PriorSum { sum });
        }
        Ok(())
    }

    /// The candidate sensors: at most [`MAX_SENSORS`], ids listed once, on free cells, ranges
    /// and rates in bounds.
    fn check_sensors(&self, obstacles: &HashSet<CellCoord>) -> Result<(), ScenarioError> {
        if self.sensors.len() > MAX_SENSORS {
            return Err(ScenarioError::TooManySensors(self.sensors.len()));
        }
        for (i, s) in self.sensors.iter().enumerate() {
            if let Some(first) = self.sensors[..i].iter().position(|o| o.id == s.id) {
                return Err(ScenarioError::Duplicate {
                    field: format!("sensors[{i}].id"),
                    value: s.id.to_string(),
                    first: format!("sensors[{first}].id"),
                });
            }
            self.check_free(&format!("sensors[{i}].cell"), s.cell, obstacles)?;
            let r = s.range.radius();
            if !(1..=MAX_GRID_SIDE as i64).contains(&r) {
                return Err(ScenarioError::OutOfRange {
                    field: format!("sensors[{i}].range"),
                    value: r as f64,
                    expected: "1..=200",
                });
            }
            check_probability(&format!("sensors[{i}].detection"), s.detection, 1.0, "[0, 1]")?;
            check_probability(&format!("sensors[{i}].false_alarm"), s.false_alarm, 1.0, "[0, 1]")?;
        }
        Ok(())
    }

    /// Every type's goal reachable from every start cell of positive weight.
    fn check_reachable(&self, obstacles: &HashSet<CellCoord>) -> Result<(), ScenarioError> {
        let start_cells = self.start_cells();
        // Reachability: the grid's moves are reversible, so one search from
        // each goal decides it for every start cell.
        for (i, t) in self.types.iter().enumerate() {
            let reach = self.reachable_from(t.goal, obstacles);
            for &(c, w) in &start_cells {
                if w > 0.0 && !reach.contains(&c) {
                    return Err(ScenarioError::GoalUnreachable {
                        type_index: i,
                        type_name: t.name.clone(),
                        goal: t.goal,
                        from: c,
                    });
                }
            }
        }
        Ok(())
    }

    /// `c` on the grid and not an obstacle.
    fn check_free(&self, field: &str, c: CellCoord, obstacles: &HashSet<CellCoord>) -> Result<(), ScenarioError> {
        self.check_on_grid(field, c)?;
        if obstacles.contains(&c) {
            return Err(ScenarioError::CellOnObstacle { field: field.to_string(), cell: c });
        }
        Ok(())
    }

    fn check_on_grid(&self, field: &str, c: CellCoord) -> Result<(), ScenarioError> {
        let (w, h) = (self.grid.width, self.grid.height);
        if c[0] < 0 || c[1] < 0 || c[0] >= w as i64 || c[1] >= h as i64 {
            return Err(ScenarioError::CellOffGrid { field: field.to_string(), cell: c, width: w, height: h });
        }
        Ok(())
    }

    fn reachable_from(&self, from: CellCoord, obstacles: &HashSet<CellCoord>) -> HashSet<CellCoord> {
        let mut seen = HashSet::from([from]);
        let mut stack = vec![from];
        while let Some([x, y]) = stack.pop() {
            for n in [[x + 1, y], [x - 1, y], [x, y + 1], [x, y - 1]] {
                if self.check_on_grid("", n).is_ok() && !obstacles.contains(&n) && seen.insert(n) {
                    stack.push(n);
                }
            }
        }
        seen
    }
}

/// Smallest nonzero probability a scenario may give.
pub const MIN_PROBABILITY: f64 = 1e-100;

/// Refuses what parsing accepted but the scenario does not hold: array entries beyond a fixed-length
/// array's (`cell = [2, 1, 99]`), and fields a tagged choice ignores (`temperature` under
/// `kind = "argmax"`). `given` is the file's TOML, `kept` the parsed scenario's.
pub(super) fn nothing_ignored(given: &toml::Value, kept: &toml::Value, path: &str) -> Result<(), ScenarioError> {
    let ignored = |reason: String| Err(ScenarioError::Ignored { field: path.to_string(), reason });
    match (given, kept) {
        (toml::Value::Array(a), toml::Value::Array(b)) => {
            if a.len() > b.len() {
                return ignored(format!("{} entries given, {} expected", a.len(), b.len()));
            }
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                nothing_ignored(x, y, &format!("{path}[{i}]"))?;
            }
        }
        (toml::Value::Table(a), toml::Value::Table(b)) => {
            for (key, x) in a {
                let field = if path.is_empty() { key.clone() } else { format!("{path}.{key}") };
                match (b.get(key), a.get("kind").and_then(|k| k.as_str())) {
                    (Some(y), _) => nothing_ignored(x, y, &field)?,
                    // Only a tagged choice (`kind = …`) ignores fields: every other table refuses unknown
                    // ones when parsed, and may leave out of its output a field equal to its default.
                    (None, Some(kind)) => return Err(ScenarioError::Ignored { field, reason: format!("not used under kind = \"{kind}\"; remove it") }),
                    (None, None) => {}
                }
            }
        }
        _ => {}
    }
    Ok(())
}

fn check_probability(field: &str, v: f64, max: f64, expected: &'static str) -> Result<(), ScenarioError> {
    if v > 0.0 && v < MIN_PROBABILITY {
        Err(ScenarioError::Underflow { field: field.to_string(), value: v })
    } else if v.is_finite() && (0.0..=max).contains(&v) {
        Ok(())
    } else {
        Err(ScenarioError::OutOfRange { field: field.to_string(), value: v, expected })
    }
}
