//! [`Model::new`]: a scenario compiled into the model's tables, in the order they depend on each other
//! (the free cells, each move's outcomes, each type's chain, the sparse chain and its transpose, the
//! initial distribution, the sensors' views and which views cover each cell), and
//! [`Model::with_every_view`], the same world watched through every view at once.
//!
//! Not for: reading the tables (the accessors are `model`'s, the emissions `emission`'s) or the robot's
//! policy itself (`robot`).

use std::vec::Vec;
use std::vec;

use super::robot::{robot_chain, MOVES};
use super::{Model, SensorModel, View};
use crate::scenario::{Scenario, ScenarioError};
use crate::ViewAction;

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{builtin, RobotPolicy};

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
