//! The factored Dec-POMDP of a scenario (the paper's Assumption 2), compiled
//! into flat tables.
//!
//! The environment agent's state is `(cell, type)`; its chain `P_e` is stored
//! sparsely (at most five successors per state: four moves and staying) and is
//! block-diagonal in the type, which never changes. Each sensor's emission
//! `E_i(o | s_e, a_i)` depends only on the environment state and the sensor's
//! own view action. Sensors have no local state of their own.
//!
//! Every state index `s` satisfies `s = type * free_cell_count + free_cell`,
//! where free cells are numbered in ascending grid-index order.
//!
//! One type, [`Model`], whose parts share its private tables: this module owns the type, its
//! accessors and the chain's draws; `compile` builds it from a scenario (free cells, the robot's
//! chain and its transpose, the sensors' views; [`Model::with_every_view`]), `robot` holds the robot's
//! moves and its policy by value iteration, and `emission` the likelihood of an observation in each
//! of the forms the filters apply it, and its draw.
//!
//! Not for: beliefs over time (`filter`, `batch_filter`), episodes (`world`), anything a policy decides.

mod compile;
mod emission;
mod robot;

use std::string::String;
use std::vec::Vec;
use std::format;

use rand::Rng;

use crate::ViewAction;

pub use emission::{InViewEmission, OutsideView};

/// A compiled scenario.
#[derive(Clone, Debug)]
pub struct Model {
    width: u16,
    height: u16,
    horizon: usize,
    free_cells: Vec<u16>,
    free_index: Vec<u32>,
    type_names: Vec<String>,
    priors: Vec<f64>,
    goals: Vec<u16>,
    initial: Vec<f64>,
    initial_cdf: Vec<f64>,
    row_start: Vec<u32>,
    successor: Vec<u32>,
    probability: Vec<f64>,
    /// The transposed chain: per state, its predecessors in ascending order and their probabilities.
    predecessor_start: Vec<u32>,
    predecessor: Vec<u32>,
    predecessor_probability: Vec<f64>,
    sensors: Vec<SensorModel>,
    /// Per free cell, the `(sensor position, view)` pairs whose view holds it, by sensor then view.
    covering_start: Vec<u32>,
    covering: Vec<(u32, ViewAction)>,
    fingerprint: u64,
    cell_size_mm: u32,
    line_of_sight: bool,
}

/// One candidate sensor's emission model.
#[derive(Clone, Debug)]
pub struct SensorModel {
    /// The id users select it by.
    pub id: u32,
    /// Its cell `(x, y)`.
    pub cell: (u16, u16),
    /// Chebyshev radius of each view.
    pub radius: u16,
    /// Detection probability inside the chosen view.
    pub detection: f64,
    /// False-alarm probability when not detected.
    pub false_alarm: f64,
    views: [View; ViewAction::COUNT],
}

#[derive(Clone, Debug)]
struct View {
    /// Grid indices of the free cells in view, ascending.
    cells: Vec<u16>,
    /// Their free-cell indices, in the same order.
    free: Vec<u32>,
    /// Per free cell: whether it is in view.
    in_view: Vec<bool>,
    /// Per free cell: probability of the null observation.
    null_likelihood: Vec<f64>,
}

impl SensorModel {
    /// Grid indices of the free cells the view `action` covers, ascending.
    pub fn view_cells(&self, action: ViewAction) -> &[u16] {
        &self.views[action.index()].cells
    }
}

impl Model {
    /// Grid width.
    pub fn width(&self) -> u16 {
        self.width
    }
    /// Grid height.
    pub fn height(&self) -> u16 {
        self.height
    }
    /// Number of time steps `T`: states `s_0 … s_{T-1}`, one observation per sensor and step.
    pub fn horizon(&self) -> usize {
        self.horizon
    }
    /// The scenario's fingerprint ([`Scenario::fingerprint`](crate::scenario::Scenario::fingerprint)).
    pub fn fingerprint(&self) -> u64 {
        self.fingerprint
    }
    /// Side of one cell in whole millimetres ([`Grid::cell_size_mm`](crate::scenario::Grid::cell_size_mm)).
    pub fn cell_size_mm(&self) -> u32 {
        self.cell_size_mm
    }
    /// Whether obstacles block views (`grid.line_of_sight`): then a view holds only the cells of its
    /// quadrant that [`crate::sight::visible`] lets the sensor see.
    pub fn line_of_sight(&self) -> bool {
        self.line_of_sight
    }
    /// Number of free cells.
    pub fn free_cell_count(&self) -> usize {
        self.free_cells.len()
    }
    /// Grid indices of the free cells, ascending.
    pub fn free_cells(&self) -> &[u16] {
        &self.free_cells
    }
    /// Free-cell number of a grid index, or `None` for obstacles and indices off the grid.
    pub fn free_index(&self, grid_index: u16) -> Option<usize> {
        match self.free_index.get(grid_index as usize) {
            Some(&f) if f != u32::MAX => Some(f as usize),
            _ => None,
        }
    }
    /// Number of robot types.
    pub fn type_count(&self) -> usize {
        self.type_names.len()
    }
    /// Names of the robot types, in scenario order.
    pub fn type_names(&self) -> &[String] {
        &self.type_names
    }
    /// Prior of each type.
    pub fn priors(&self) -> &[f64] {
        &self.priors
    }
    /// Goal grid index of each type.
    pub fn goals(&self) -> &[u16] {
        &self.goals
    }
    /// Number of environment states, `type_count * free_cell_count`.
    pub fn state_count(&self) -> usize {
        self.initial.len()
    }
    /// The type of state `s`.
    pub fn state_type(&self, s: usize) -> usize {
        s / self.free_cells.len()
    }
    /// The grid index of state `s`'s cell.
    pub fn state_cell(&self, s: usize) -> u16 {
        self.free_cells[s % self.free_cells.len()]
    }
    /// The initial distribution over states.
    pub fn initial(&self) -> &[f64] {
        &self.initial
    }
    /// Successors of state `s` and their probabilities (they sum to one).
    #[inline]
    pub fn transitions(&self, s: usize) -> (&[u32], &[f64]) {
        let (a, b) = (self.row_start[s] as usize, self.row_start[s + 1] as usize);
        (&self.successor[a..b], &self.probability[a..b])
    }
    /// Predecessors of state `t` in ascending order, and the probability of each moving to `t`: the
    /// chain of [`transitions`](Self::transitions) transposed.
    #[inline]
    pub fn predecessors(&self, t: usize) -> (&[u32], &[f64]) {
        let (a, b) = (self.predecessor_start[t] as usize, self.predecessor_start[t + 1] as usize);
        (&self.predecessor[a..b], &self.predecessor_probability[a..b])
    }
    /// Number of non-zero transition probabilities.
    pub fn transition_count(&self) -> usize {
        self.successor.len()
    }
    /// The candidate sensors, in scenario order.
    pub fn sensors(&self) -> &[SensorModel] {
        &self.sensors
    }
    /// The `(sensor position, view)` pairs whose view holds free cell `f`, by sensor then view: the
    /// emissions that may touch the states on it.
    pub fn views_covering(&self, f: usize) -> &[(u32, ViewAction)] {
        &self.covering[self.covering_start[f] as usize..self.covering_start[f + 1] as usize]
    }
    /// Position of the sensor with this id.
    pub fn sensor_index(&self, id: u32) -> Option<usize> {
        self.sensors.iter().position(|s| s.id == id)
    }
    /// Size of every sensor's observation alphabet: null plus one symbol per grid cell.
    pub fn observation_count(&self) -> usize {
        self.width as usize * self.height as usize + 1
    }

    /// Draws `s_0`.
    pub fn sample_initial<R: Rng + ?Sized>(&self, rng: &mut R) -> usize {
        let u: f64 = rng.random();
        let total = *self.initial_cdf.last().unwrap_or(&1.0);
        let i = self.initial_cdf.partition_point(|&c| c <= u * total);
        // Guard rounding at the top end, and skip zero-probability states.
        let mut i = i.min(self.initial.len() - 1);
        while self.initial[i] == 0.0 && i > 0 {
            i -= 1;
        }
        i
    }

    /// Draws `s_{t+1}` given `s_t = s`.
    pub fn sample_next<R: Rng + ?Sized>(&self, s: usize, rng: &mut R) -> usize {
        let u: f64 = rng.random();
        let (to, p) = self.transitions(s);
        let mut acc = 0.0;
        for (t, p) in to.iter().zip(p) {
            acc += p;
            if u < acc {
                return *t as usize;
            }
        }
        *to.last().expect("every state has a successor") as usize
    }

    /// `(x, y)` of a grid index.
    pub fn cell_xy(&self, grid_index: u16) -> (u16, u16) {
        (grid_index % self.width, grid_index / self.width)
    }

    /// A short description of a state, e.g. `"normal@(3,4)"`.
    pub fn describe_state(&self, s: usize) -> String {
        let (x, y) = self.cell_xy(self.state_cell(s));
        format!("{}@({x},{y})", self.type_names[self.state_type(s)])
    }
}
