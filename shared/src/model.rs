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

use std::string::String;
use std::vec::Vec;
use std::{vec, format};

use rand::Rng;

use crate::scenario::{RobotPolicy, Scenario, ScenarioError};
use crate::{Observation, ViewAction};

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

/// An observation the model gives probability zero for this view.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("observation {observation:?} lies outside the view {action} of sensor {sensor_id}")]
pub struct OutsideView {
    /// Id of the sensor.
    pub sensor_id: u32,
    /// The view it chose.
    pub action: ViewAction,
    /// What it reported.
    pub observation: Observation,
}

/// How one observation scales a belief, up to a factor every state shares
/// ([`Model::emission_in_view`]). Free cells are indices into
/// [`Model::free_cells`]; each applies to the states of every type on that cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum InViewEmission<'m> {
    /// Every state on a cell of `free` is multiplied by `miss`, except those on free cell `hit.0`,
    /// multiplied by `hit.1`; every state, in view or not, also by `shared`, which the filter's
    /// normalisation absorbs.
    Scale {
        /// The view's free cells, ascending.
        free: &'m [u32],
        /// The factor of a cell in view but not detected.
        miss: f64,
        /// The detected cell and its factor, if the observation is a detection.
        hit: Option<(usize, f64)>,
        /// The factor shared by every state.
        shared: f64,
    },
    /// A detection without false alarms: every state becomes zero but those on free cell `cell`, which
    /// are multiplied by `detection`.
    Collapse {
        /// The detected free cell.
        cell: usize,
        /// The sensor's detection probability.
        detection: f64,
    },
    /// Every state of free cell `f` is multiplied by `likelihood[f]` (a null observation of a sensor
    /// whose every miss is a false alarm).
    Dense(&'m [f64]),
}

/// Per free cell of `free_cells`, the `(sensor position, view)` pairs of `sensors` whose view holds it,
/// by sensor then view ([`Model::views_covering`]), as offsets and one list.
fn covering(free_cells: usize, sensors: &[SensorModel]) -> (Vec<u32>, Vec<(u32, ViewAction)>) {
    let mut covering_of: Vec<Vec<(u32, ViewAction)>> = vec![Vec::new(); free_cells];
    for (i, sensor) in sensors.iter().enumerate() {
        for a in ViewAction::ALL {
            for &f in &sensor.views[a.index()].free {
                covering_of[f as usize].push((i as u32, a));
            }
        }
    }
    let (mut covering_start, mut covering) = (vec![0u32], Vec::new());
    for views in covering_of {
        covering.extend(views);
        covering_start.push(covering.len() as u32);
    }
    (covering_start, covering)
}

/// The grid's cells: which are obstacles, and the numbering of the free ones (ascending grid index).
struct Cells {
    width: u16,
    height: u16,
    blocked: Vec<bool>,
    /// Grid indices of the free cells, ascending.
    free: Vec<u16>,
    /// Per grid index, its free-cell number (`u32::MAX` for an obstacle).
    index: Vec<u32>,
}

impl Cells {
    fn of(scenario: &Scenario) -> Cells {
        let (width, height) = (scenario.grid.width, scenario.grid.height);
        let cell_count = width as usize * height as usize;
        let mut cells = Cells { width, height, blocked: vec![false; cell_count], free: Vec::new(), index: vec![u32::MAX; cell_count] };
        for &o in &scenario.grid.obstacles {
            let g = cells.grid_index(o);
            cells.blocked[g as usize] = true;
        }
        cells.free = (0..cell_count as u16).filter(|&i| !cells.blocked[i as usize]).collect();
        for (f, &g) in cells.free.iter().enumerate() {
            cells.index[g as usize] = f as u32;
        }
        cells
    }

    fn grid_index(&self, c: [i64; 2]) -> u16 {
        (c[1] as usize * self.width as usize + c[0] as usize) as u16
    }
}

/// Per free cell and move of [`MOVES`]: the outcome distribution (free cell, probability), a move
/// slipping sideways with probability `slip` each way and one off the grid or into an obstacle staying.
fn move_outcomes(cells: &Cells, slip: f64) -> Vec<Vec<Vec<(u32, f64)>>> {
    let (width, height, free_index) = (cells.width, cells.height, &cells.index);
    cells
        .free
        .iter()
        .map(|&g| {
            let (x, y) = ((g % width) as i64, (g / width) as i64);
            let target = |dx: i64, dy: i64| -> u32 {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= width as i64 || ny >= height as i64 {
                    return free_index[g as usize];
                }
                let n = free_index[(ny as usize) * width as usize + nx as usize];
                if n == u32::MAX { free_index[g as usize] } else { n }
            };
            MOVES
                .iter()
                .map(|&(dx, dy)| {
                    let mut out: Vec<(u32, f64)> = Vec::with_capacity(3);
                    let mut add = |to: u32, p: f64| {
                        if p <= 0.0 {
                            return;
                        }
                        match out.iter_mut().find(|(t, _)| *t == to) {
                            Some(e) => e.1 += p,
                            None => out.push((to, p)),
                        }
                    };
                    if (dx, dy) == (0, 0) {
                        add(target(0, 0), 1.0);
                    } else {
                        add(target(dx, dy), 1.0 - 2.0 * slip);
                        add(target(dy, dx), slip);
                        add(target(-dy, -dx), slip);
                    }
                    out
                })
                .collect()
        })
        .collect()
}

/// The robot's chain towards free cell `goal`, per free cell its successors (ascending) and their
/// probabilities: each move weighed by `policy` on its expected steps to the goal
/// ([`shortest_path_values`]); the goal, and a cell that cannot reach it, keep the robot where it is.
fn robot_chain(outcomes: &[Vec<Vec<(u32, f64)>>], goal: usize, policy: &RobotPolicy) -> Vec<Vec<(u32, f64)>> {
    let values = shortest_path_values(outcomes, goal);
    let mut chain = Vec::with_capacity(outcomes.len());
    for f in 0..outcomes.len() {
        if f == goal || !values[f].is_finite() {
            chain.push(vec![(f as u32, 1.0)]);
            continue;
        }
        let q: Vec<f64> = outcomes[f]
            .iter()
            .map(|o| 1.0 + o.iter().map(|&(to, p)| p * values[to as usize]).sum::<f64>())
            .collect();
        let q_min = q.iter().cloned().fold(f64::INFINITY, f64::min);
        let weights: Vec<f64> = q
            .iter()
            .map(|&qa| match *policy {
                RobotPolicy::Softmax { temperature } => (-(qa - q_min) / temperature).exp(),
                RobotPolicy::Argmax => {
                    if qa <= q_min + 1e-9 { 1.0 } else { 0.0 }
                }
            })
            .collect();
        let total: f64 = weights.iter().sum();
        let mut next: Vec<(u32, f64)> = Vec::new();
        for (m, w) in weights.iter().enumerate() {
            for &(to, p) in &outcomes[f][m] {
                let p = p * w / total;
                if p <= 0.0 {
                    continue;
                }
                match next.iter_mut().find(|(t, _)| *t == to) {
                    Some(e) => e.1 += p,
                    None => next.push((to, p)),
                }
            }
        }
        next.sort_by_key(|e| e.0);
        chain.push(next);
    }
    chain
}

/// The chains of every type (`chains[z]`, over `nf` free cells) as one sparse chain over the states
/// `z · nf + f`: row offsets, successors and probabilities (CSR).
fn sparse_chain(chains: &[Vec<Vec<(u32, f64)>>], nf: usize) -> (Vec<u32>, Vec<u32>, Vec<f64>) {
    let mut row_start = Vec::with_capacity(chains.len() * nf + 1);
    let mut successor = Vec::new();
    let mut probability = Vec::new();
    row_start.push(0);
    for (z, chain) in chains.iter().enumerate() {
        for row in chain {
            for &(to, p) in row {
                successor.push((z * nf) as u32 + to);
                probability.push(p);
            }
            row_start.push(successor.len() as u32);
        }
    }
    (row_start, successor, probability)
}

/// The sparse chain `(row_start, successor, probability)` transposed: per state its predecessors in
/// ascending order and the probability of each moving to it, in the same layout.
fn transposed(row_start: &[u32], successor: &[u32], probability: &[f64]) -> (Vec<u32>, Vec<u32>, Vec<f64>) {
    let state_count = row_start.len() - 1;
    let mut into: Vec<Vec<(u32, f64)>> = vec![Vec::new(); state_count];
    for s in 0..state_count {
        for k in row_start[s] as usize..row_start[s + 1] as usize {
            into[successor[k] as usize].push((s as u32, probability[k]));
        }
    }
    let mut predecessor_start = Vec::with_capacity(state_count + 1);
    let (mut predecessor, mut predecessor_probability) = (Vec::with_capacity(successor.len()), Vec::with_capacity(successor.len()));
    predecessor_start.push(0);
    for list in into {
        for (s, p) in list {
            predecessor.push(s);
            predecessor_probability.push(p);
        }
        predecessor_start.push(predecessor.len() as u32);
    }
    (predecessor_start, predecessor, predecessor_probability)
}

/// The distribution of `s_0` (each type's prior spread over the start cells by their weights) and its
/// running sums, which [`Model::sample_initial`] searches.
fn initial_distribution(scenario: &Scenario, cells: &Cells) -> (Vec<f64>, Vec<f64>) {
    let (types, nf) = (&scenario.types, cells.free.len());
    let starts = scenario.start_cells();
    let start_total: f64 = starts.iter().map(|s| s.1).sum();
    let mut initial = vec![0.0; types.len() * nf];
    for (z, t) in types.iter().enumerate() {
        for &(c, w) in &starts {
            let f = cells.index[cells.grid_index(c) as usize] as usize;
            initial[z * nf + f] += t.prior * w / start_total;
        }
    }
    let mut acc = 0.0;
    let initial_cdf = initial
        .iter()
        .map(|p| {
            acc += p;
            acc
        })
        .collect();
    (initial, initial_cdf)
}

impl SensorModel {
    /// The emission model of scenario sensor `s` on `cells`, its views honouring obstacles when
    /// `line_of_sight` is set.
    fn new(s: &crate::scenario::Sensor, cells: &Cells, line_of_sight: bool) -> SensorModel {
        let r = s.range.radius();
        SensorModel {
            id: s.id,
            cell: (s.cell[0] as u16, s.cell[1] as u16),
            radius: r as u16,
            detection: s.detection,
            false_alarm: s.false_alarm,
            views: ViewAction::ALL.map(|a| View::new(s, a, cells, line_of_sight)),
        }
    }
}

impl View {
    /// The free cells of `action`'s quadrant within sensor `s`'s radius (that it sees, under
    /// `line_of_sight`), and each free cell's likelihood of the null observation through it.
    fn new(s: &crate::scenario::Sensor, action: ViewAction, cells: &Cells, line_of_sight: bool) -> View {
        let (x, y, r) = (s.cell[0], s.cell[1], s.range.radius());
        let (width, height, blocked) = (cells.width, cells.height, &cells.blocked);
        let (sx, sy) = action.signs();
        let mut in_quadrant: Vec<u16> = Vec::new();
        for j in 0..=r {
            for i in 0..=r {
                let (cx, cy) = (x + sx as i64 * i, y + sy as i64 * j);
                if cx < 0 || cy < 0 || cx >= width as i64 || cy >= height as i64 {
                    continue;
                }
                let g = cells.grid_index([cx, cy]);
                let seen = || crate::sight::visible((x as u16, y as u16), (cx as u16, cy as u16), |bx, by| blocked[by as usize * width as usize + bx as usize]);
                if !blocked[g as usize] && (!line_of_sight || seen()) {
                    in_quadrant.push(g);
                }
            }
        }
        in_quadrant.sort_unstable();
        let mut in_view = vec![false; cells.free.len()];
        for &g in &in_quadrant {
            in_view[cells.index[g as usize] as usize] = true;
        }
        let null_likelihood = in_view.iter().map(|&v| (1.0 - s.false_alarm) * if v { 1.0 - s.detection } else { 1.0 }).collect();
        let free = in_quadrant.iter().map(|&g| cells.index[g as usize]).collect();
        View { cells: in_quadrant, free, in_view, null_likelihood }
    }
}

/// The robot's moves, in the order the value iteration considers them.
const MOVES: [(i64, i64); 5] = [(0, -1), (0, 1), (1, 0), (-1, 0), (0, 0)];

impl Model {
    /// Validates `scenario` and compiles it.
    pub fn new(scenario: &Scenario) -> Result<Model, ScenarioError> {
        scenario.validate()?;
        let cells = Cells::of(scenario);
        let nf = cells.free.len();
        let types = &scenario.types;
        let outcomes = move_outcomes(&cells, scenario.motion.slip);
        let goals: Vec<u16> = types.iter().map(|t| cells.grid_index(t.goal)).collect();
        let chains: Vec<Vec<Vec<(u32, f64)>>> = goals.iter().map(|&g| robot_chain(&outcomes, cells.index[g as usize] as usize, &scenario.robot_policy)).collect();
        let (row_start, successor, probability) = sparse_chain(&chains, nf);
        let (predecessor_start, predecessor, predecessor_probability) = transposed(&row_start, &successor, &probability);
        let (initial, initial_cdf) = initial_distribution(scenario, &cells);
        let sensors: Vec<SensorModel> = scenario.sensors.iter().map(|s| SensorModel::new(s, &cells, scenario.grid.line_of_sight)).collect();
        let (covering_start, covering) = covering(nf, &sensors);
        let Cells { width, height, free: free_cells, index: free_index, .. } = cells;
        Ok(Model {
            width,
            height,
            horizon: scenario.horizon as usize,
            free_cells,
            free_index,
            type_names: types.iter().map(|t| t.name.clone()).collect(),
            priors: types.iter().map(|t| t.prior).collect(),
            goals,
            initial,
            initial_cdf,
            row_start,
            successor,
            probability,
            predecessor_start,
            predecessor,
            predecessor_probability,
            sensors,
            covering_start,
            covering,
            fingerprint: scenario.fingerprint(),
            cell_size_mm: scenario.grid.cell_size_mm(),
            line_of_sight: scenario.grid.line_of_sight,
        })
    }

    /// The world of this model watched by `sensors` (positions) through every view at once: each
    /// sensor once per view, copy `k` (at position `ViewAction::COUNT · i + k` for the `i`-th of `sensors`) to be looked
    /// through [`ViewAction::ALL`]`[k]`. Copy 0 keeps the sensor's id; the others take the smallest
    /// ids no sensor of this model has, so every copy draws its observations from a stream of its
    /// own and the four views of a step are independent given the state, as four looks of one
    /// sensor would be. The chain, the types and the fingerprint are this model's.
    ///
    /// Whatever a policy of `sensors` observes is a function of what the copies observe (and of the
    /// policy's own draws), so no policy of these sensors, coordinated or not, has a lower expected
    /// `H(Z | y)` than the copies together: the every-view bound.
    ///
    /// # Panics
    /// If a position is not a sensor of this model.
    pub fn with_every_view(&self, sensors: &[usize]) -> Model {
        let taken: Vec<u32> = self.sensors.iter().map(|s| s.id).collect();
        let mut fresh = (0u32..).filter(|id| !taken.contains(id));
        let mut copies = Vec::with_capacity(ViewAction::COUNT * sensors.len());
        for &s in sensors {
            let sensor = &self.sensors[s];
            copies.push(sensor.clone());
            for _ in 1..ViewAction::COUNT {
                copies.push(SensorModel { id: fresh.next().expect("fewer than 2^32 ids are taken"), ..sensor.clone() });
            }
        }
        let (covering_start, covering) = covering(self.free_cells.len(), &copies);
        Model { sensors: copies, covering_start, covering, ..self.clone() }
    }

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
    /// The scenario's fingerprint ([`Scenario::fingerprint`]).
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

    /// `E_i(o | s, a)` for sensor position `sensor`.
    pub fn emission(&self, sensor: usize, action: ViewAction, s: usize, o: Observation) -> f64 {
        let sm = &self.sensors[sensor];
        let view = &sm.views[action.index()];
        let f = s % self.free_cells.len();
        match o.cell() {
            None => view.null_likelihood[f],
            Some(c) => {
                if view.cells.binary_search(&c).is_err() {
                    return 0.0;
                }
                let miss = if view.in_view[f] { 1.0 - sm.detection } else { 1.0 };
                let hit = if view.in_view[f] && self.free_cells[f] == c { sm.detection } else { 0.0 };
                hit + miss * sm.false_alarm / view.cells.len() as f64
            }
        }
    }

    /// Multiplies `alpha` (over states) by the likelihood of observation `o`
    /// of sensor position `sensor` under view `action`.
    ///
    /// # Errors
    /// [`OutsideView`] when `o` names a cell outside the view: the model gives
    /// it probability zero for every state.
    pub fn apply_emission(&self, sensor: usize, action: ViewAction, o: Observation, alpha: &mut [f64]) -> Result<(), OutsideView> {
        let sm = &self.sensors[sensor];
        let view = &sm.views[action.index()];
        let nf = self.free_cells.len();
        match o.cell() {
            None => {
                for block in alpha.chunks_exact_mut(nf) {
                    for (a, l) in block.iter_mut().zip(&view.null_likelihood) {
                        *a *= l;
                    }
                }
            }
            Some(c) => {
                let outside = OutsideView { sensor_id: sm.id, action, observation: o };
                if view.cells.binary_search(&c).is_err() {
                    return Err(outside);
                }
                let fc = self.free_index(c).ok_or(outside)?;
                if sm.false_alarm == 0.0 {
                    for block in alpha.chunks_exact_mut(nf) {
                        let keep = block[fc] * sm.detection;
                        block.fill(0.0);
                        block[fc] = keep;
                    }
                } else {
                    let base = sm.false_alarm / view.cells.len() as f64;
                    for block in alpha.chunks_exact_mut(nf) {
                        for (f, a) in block.iter_mut().enumerate() {
                            let miss = if view.in_view[f] { 1.0 - sm.detection } else { 1.0 };
                            let hit = if f == fc { sm.detection } else { 0.0 };
                            *a *= hit + miss * base;
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// [`apply_emission`](Self::apply_emission) up to a constant factor, touching only the view's cells:
    /// multiplies each state whose cell is in view by its likelihood of `o` divided by the likelihood
    /// every cell outside the view shares, and returns that shared likelihood (`1 − false_alarm` for the
    /// null observation, `false_alarm / |view|` for a detection). Multiplying `alpha` by the returned
    /// value gives `apply_emission`'s result up to rounding, and exactly for a sensor without false
    /// alarms (whose detections take the dense path of `apply_emission` and return 1). A forward filter,
    /// which normalises after the step's emissions, needs no more; the cost is `types × |view|` instead
    /// of every state.
    ///
    /// # Errors
    /// As [`apply_emission`](Self::apply_emission).
    pub fn apply_emission_in_view(&self, sensor: usize, action: ViewAction, o: Observation, alpha: &mut [f64]) -> Result<f64, OutsideView> {
        self.apply_emission_in_view_lane(sensor, action, o, alpha, 1, 0)
    }

    /// [`apply_emission_in_view`](Self::apply_emission_in_view) for lane `lane` of beliefs stored
    /// state-major over `lanes` lanes (`alpha[s · lanes + lane]`), as a batched filter keeps many
    /// episodes: the same operations on the same numbers, lane by lane. A sensor without false alarms
    /// that detects something zeroes every state of the lane but the detected cell's.
    ///
    /// # Errors
    /// As [`apply_emission`](Self::apply_emission).
    ///
    /// # Panics
    /// If `alpha` does not hold `state_count() · lanes` values or `lane ≥ lanes`.
    pub fn apply_emission_in_view_lane(&self, sensor: usize, action: ViewAction, o: Observation, alpha: &mut [f64], lanes: usize, lane: usize) -> Result<f64, OutsideView> {
        assert!(lane < lanes && alpha.len() == self.state_count() * lanes, "{} beliefs of {} lanes for {} states", alpha.len(), lanes, self.state_count());
        let nf = self.free_cells.len();
        let at = |z: usize, f: usize| (z * nf + f) * lanes + lane;
        match self.emission_in_view(sensor, action, o)? {
            InViewEmission::Scale { free, miss, hit, shared } => {
                for z in 0..self.type_count() {
                    for &f in free {
                        alpha[at(z, f as usize)] *= match hit {
                            Some((cell, h)) if cell == f as usize => h,
                            _ => miss,
                        };
                    }
                }
                Ok(shared)
            }
            InViewEmission::Collapse { cell, detection } => {
                for z in 0..self.type_count() {
                    let keep = alpha[at(z, cell)] * detection;
                    for f in 0..nf {
                        alpha[at(z, f)] = 0.0;
                    }
                    alpha[at(z, cell)] = keep;
                }
                Ok(1.0)
            }
            InViewEmission::Dense(likelihood) => {
                for z in 0..self.type_count() {
                    for (f, l) in likelihood.iter().enumerate() {
                        alpha[at(z, f)] *= l;
                    }
                }
                Ok(1.0)
            }
        }
    }

    /// What [`apply_emission_in_view_lane`](Self::apply_emission_in_view_lane) does to a belief for
    /// observation `o` of sensor position `sensor` under view `action`, described instead of applied,
    /// so that a filter can fuse it into another pass over the belief.
    ///
    /// # Errors
    /// As [`apply_emission`](Self::apply_emission).
    pub fn emission_in_view(&self, sensor: usize, action: ViewAction, o: Observation) -> Result<InViewEmission<'_>, OutsideView> {
        let sm = &self.sensors[sensor];
        let view = &sm.views[action.index()];
        let outside_view = OutsideView { sensor_id: sm.id, action, observation: o };
        let outside = 1.0 - sm.false_alarm;
        match o.cell() {
            None if outside > 0.0 => Ok(InViewEmission::Scale { free: &view.free, miss: 1.0 - sm.detection, hit: None, shared: outside }),
            // Every state has likelihood zero: the dense update's result.
            None => Ok(InViewEmission::Dense(&view.null_likelihood)),
            Some(c) => {
                if view.cells.binary_search(&c).is_err() {
                    return Err(outside_view);
                }
                let fc = self.free_index(c).ok_or(outside_view)?;
                if sm.false_alarm > 0.0 {
                    let base = sm.false_alarm / view.cells.len() as f64;
                    let (miss, hit) = (1.0 - sm.detection, 1.0 - sm.detection + sm.detection / base);
                    Ok(InViewEmission::Scale { free: &view.free, miss, hit: Some((fc, hit)), shared: base })
                } else {
                    Ok(InViewEmission::Collapse { cell: fc, detection: sm.detection })
                }
            }
        }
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

    /// Draws sensor position `sensor`'s observation of state `s` under view `action`.
    /// Always consumes exactly two uniforms from `rng`.
    pub fn sample_observation<R: Rng + ?Sized>(&self, sensor: usize, action: ViewAction, s: usize, rng: &mut R) -> Observation {
        let (u_detect, u_false): (f64, f64) = (rng.random(), rng.random());
        let sm = &self.sensors[sensor];
        let view = &sm.views[action.index()];
        let f = s % self.free_cells.len();
        if view.in_view[f] && u_detect < sm.detection {
            return Observation(self.free_cells[f] + 1);
        }
        if u_false < sm.false_alarm && !view.cells.is_empty() {
            let k = ((u_false / sm.false_alarm) * view.cells.len() as f64) as usize;
            return Observation(view.cells[k.min(view.cells.len() - 1)] + 1);
        }
        Observation::NULL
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

/// Expected number of steps to `goal` under the best policy, per free cell
/// (infinite where the goal cannot be reached), by Gauss–Seidel value iteration.
fn shortest_path_values(outcomes: &[Vec<Vec<(u32, f64)>>], goal: usize) -> Vec<f64> {
    let n = outcomes.len();
    // Cells that can reach the goal: a search backwards over positive-probability moves to other cells.
    let mut into: Vec<Vec<u32>> = vec![Vec::new(); n];
    for (f, moves) in outcomes.iter().enumerate() {
        for &(t, p) in moves.iter().flatten() {
            if p > 0.0 && t as usize != f {
                into[t as usize].push(f as u32);
            }
        }
    }
    let mut reaches = vec![false; n];
    reaches[goal] = true;
    let mut frontier = vec![goal as u32];
    while let Some(t) = frontier.pop() {
        for &f in &into[t as usize] {
            if !reaches[f as usize] {
                reaches[f as usize] = true;
                frontier.push(f);
            }
        }
    }
    // Per cell, the moves that may leave it: the probability of staying, and the other outcomes in
    // their order, so that each sweep adds the same products in the same order.
    let mut move_start = vec![0u32];
    let (mut stays, mut outcome_start, mut others) = (Vec::new(), vec![0u32], Vec::new());
    for (f, moves) in outcomes.iter().enumerate() {
        for o in moves {
            let stay: f64 = o.iter().filter(|e| e.0 as usize == f).map(|e| e.1).sum();
            if stay >= 1.0 {
                continue;
            }
            stays.push(stay);
            others.extend(o.iter().filter(|e| e.0 as usize != f).copied());
            outcome_start.push(others.len() as u32);
        }
        move_start.push(stays.len() as u32);
    }
    let mut v: Vec<f64> = (0..n).map(|f| if reaches[f] { 0.0 } else { f64::INFINITY }).collect();
    for _ in 0..1_000_000 {
        let mut delta: f64 = 0.0;
        for f in 0..n {
            if f == goal || !reaches[f] {
                continue;
            }
            let mut best = f64::INFINITY;
            for m in move_start[f] as usize..move_start[f + 1] as usize {
                // Solve v = 1 + stay·v + Σ_{t≠f} p·v(t) for v: exact for self-loops.
                let rest: f64 = others[outcome_start[m] as usize..outcome_start[m + 1] as usize].iter().map(|&(t, p)| p * v[t as usize]).sum();
                best = best.min((1.0 + rest) / (1.0 - stays[m]));
            }
            delta = delta.max((best - v[f]).abs());
            v[f] = best;
        }
        if delta < 1e-12 {
            break;
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::builtin;

    /// The value iteration as plainly written: the same sweeps over the moves as they are given.
    fn plain_shortest_path_values(outcomes: &[Vec<Vec<(u32, f64)>>], goal: usize) -> Vec<f64> {
        let n = outcomes.len();
        let mut reaches = vec![false; n];
        reaches[goal] = true;
        let mut changed = true;
        while changed {
            changed = false;
            for f in 0..n {
                if !reaches[f] && outcomes[f].iter().any(|o| o.iter().any(|&(t, p)| p > 0.0 && reaches[t as usize] && t as usize != f)) {
                    reaches[f] = true;
                    changed = true;
                }
            }
        }
        let mut v: Vec<f64> = (0..n).map(|f| if reaches[f] { 0.0 } else { f64::INFINITY }).collect();
        for _ in 0..1_000_000 {
            let mut delta: f64 = 0.0;
            for f in (0..n).filter(|&f| f != goal && reaches[f]) {
                let best = outcomes[f]
                    .iter()
                    .filter_map(|o| {
                        let stay: f64 = o.iter().filter(|e| e.0 as usize == f).map(|e| e.1).sum();
                        let rest: f64 = o.iter().filter(|e| e.0 as usize != f).map(|e| e.1 * v[e.0 as usize]).sum();
                        (stay < 1.0).then(|| (1.0 + rest) / (1.0 - stay))
                    })
                    .fold(f64::INFINITY, f64::min);
                delta = delta.max((best - v[f]).abs());
                v[f] = best;
            }
            if delta < 1e-12 {
                break;
            }
        }
        v
    }

    #[test]
    fn value_iteration_equals_the_plain_sweeps_bit_for_bit() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..40 {
            let n = rng.random_range(2..40);
            // Random moves over random cells, some staying for sure, some never leaving a dead end.
            let outcomes: Vec<Vec<Vec<(u32, f64)>>> = (0..n)
                .map(|f| {
                    (0..rng.random_range(1..5))
                        .map(|_| {
                            if rng.random::<f64>() < 0.1 {
                                return vec![(f as u32, 1.0)];
                            }
                            let k = rng.random_range(1..4);
                            let w: Vec<f64> = (0..k).map(|_| rng.random::<f64>()).collect();
                            let total: f64 = w.iter().sum();
                            w.iter().map(|x| (rng.random_range(0..n) as u32, x / total)).collect()
                        })
                        .collect()
                })
                .collect();
            let goal = rng.random_range(0..n);
            let (fast, plain) = (shortest_path_values(&outcomes, goal), plain_shortest_path_values(&outcomes, goal));
            assert_eq!(fast.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), plain.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
        }
    }

    #[test]
    fn rows_are_distributions() {
        for (name, _) in crate::scenario::BUILTIN {
            let m = Model::new(&builtin(name).unwrap()).unwrap();
            assert!((m.initial().iter().sum::<f64>() - 1.0).abs() < 1e-12, "{name}");
            for s in 0..m.state_count() {
                let (to, p) = m.transitions(s);
                assert!(!to.is_empty());
                assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12, "{name} state {s}");
                // The type never changes.
                assert!(to.iter().all(|&t| m.state_type(t as usize) == m.state_type(s)));
            }
        }
    }

    #[test]
    fn deterministic_argmax_walks_a_shortest_path() {
        let mut sc = builtin("paper-det-small").unwrap();
        sc.robot_policy = RobotPolicy::Argmax;
        let m = Model::new(&sc).unwrap();
        // From every start cell the robot needs at least its Manhattan distance
        // and, moving greedily, reaches the goal within the grid's BFS distance.
        let nf = m.free_cell_count();
        for z in 0..m.type_count() {
            let goal = m.free_index(m.goals()[z]).unwrap();
            let s = z * nf + goal;
            assert_eq!(m.transitions(s), (&[s as u32][..], &[1.0][..]), "goal is absorbing");
        }
        // Start (0,4), normal goal (9,1): BFS distance 3+1+... along the map is 12.
        let mut s = m.free_index(4 * 10).unwrap();
        let mut steps = 0;
        while m.state_cell(s) != m.goals()[0] {
            let (to, _) = m.transitions(s);
            s = to[0] as usize;
            steps += 1;
            assert!(steps < 50);
        }
        assert_eq!(steps, 12);
    }

    #[test]
    fn emission_matches_sampling_frequencies() {
        use rand::SeedableRng;
        let m = Model::new(&builtin("tiny").unwrap()).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for sensor in 0..m.sensors().len() {
            for a in ViewAction::ALL {
                for s in 0..m.state_count() {
                    let n = 20_000;
                    let mut counts = std::collections::HashMap::new();
                    for _ in 0..n {
                        *counts.entry(m.sample_observation(sensor, a, s, &mut rng)).or_insert(0usize) += 1;
                    }
                    let mut total = m.emission(sensor, a, s, Observation::NULL);
                    for c in 0..(m.observation_count() - 1) as u16 {
                        total += m.emission(sensor, a, s, Observation(c + 1));
                    }
                    assert!((total - 1.0).abs() < 1e-12);
                    for (o, k) in counts {
                        let p = m.emission(sensor, a, s, o);
                        let f = k as f64 / n as f64;
                        assert!((p - f).abs() < 0.015, "sensor {sensor} {a} state {s} {o:?}: {p} vs {f}");
                    }
                }
            }
        }
    }

    /// The every-view model has each chosen sensor four times with its views and rates, the copies' ids
    /// distinct from each other and from every sensor of the model (but copy 0's, the sensor's own), a
    /// covering that lists exactly the copies of the sensors that cover each cell, and the same chain.
    #[test]
    fn every_view_copies_each_sensor_four_times_with_ids_of_their_own() {
        let model = Model::new(&builtin("paper-stoch-large").unwrap()).unwrap();
        let set = [6, 2];
        let copies = model.with_every_view(&set);
        assert_eq!(copies.sensors().len(), 8);
        let mut ids: Vec<u32> = copies.sensors().iter().map(|s| s.id).collect();
        for (i, &s) in set.iter().enumerate() {
            assert_eq!(ids[ViewAction::COUNT * i], model.sensors()[s].id);
            for k in 0..ViewAction::COUNT {
                let (copy, original) = (&copies.sensors()[ViewAction::COUNT * i + k], &model.sensors()[s]);
                assert_eq!((copy.cell, copy.radius, copy.detection, copy.false_alarm), (original.cell, original.radius, original.detection, original.false_alarm));
                for a in ViewAction::ALL {
                    assert_eq!(copy.view_cells(a), original.view_cells(a));
                }
                if k > 0 {
                    assert!(model.sensor_index(copy.id).is_none(), "copy id {} is a sensor of the model", copy.id);
                }
            }
        }
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), 8, "two copies share an id");
        for f in 0..model.free_cell_count() {
            let expected: Vec<(u32, ViewAction)> = set
                .iter()
                .enumerate()
                .flat_map(|(i, &s)| model.views_covering(f).iter().filter(move |c| c.0 as usize == s).flat_map(move |&(_, a)| (0..ViewAction::COUNT).map(move |k| ((ViewAction::COUNT * i + k) as u32, a))))
                .collect();
            let mut got = copies.views_covering(f).to_vec();
            let mut expected = expected;
            got.sort_unstable_by_key(|c| (c.0, c.1.index()));
            expected.sort_unstable_by_key(|c| (c.0, c.1.index()));
            assert_eq!(got, expected, "free cell {f}");
        }
        for s in 0..model.state_count() {
            assert_eq!(copies.transitions(s), model.transitions(s));
        }
        assert_eq!((copies.fingerprint(), copies.horizon()), (model.fingerprint(), model.horizon()));
    }
}
