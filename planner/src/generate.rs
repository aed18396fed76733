//! Site-scale scenarios: `imas2 scenario generate building` (docs/scenario-format.md).
//!
//! A building is made by recursive division: the floor is split by walls into
//! rooms, each wall with one door of one or two cells. Walls stand on even
//! coordinates and doors on odd ones, so no later wall closes an earlier door
//! and every free cell is reachable from every other. The robot enters on the
//! west side (the free cells of column 0); each type heads for its own goal,
//! drawn among the free cells of the eastern half, as far from the other goals
//! as a few draws find. Sensors stand on distinct free cells with mixed ranges,
//! detection and false-alarm rates. Everything is drawn from one seed.

use std::collections::VecDeque;

use anyhow::{bail, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::scenario::{CellCoord, Grid, Motion, Range, RobotPolicy, RobotType, Scenario, Sensor, Start, MAX_GRID_SIDE, MAX_SENSORS};

/// What to generate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BuildingSpec {
    /// Columns.
    pub width: u16,
    /// Rows.
    pub height: u16,
    /// Candidate sensors.
    pub sensors: usize,
    /// Robot types (values of `Z`).
    pub types: usize,
    /// Time steps.
    pub horizon: u32,
    /// Seed of every draw.
    pub seed: u64,
}

/// The smallest side of a room, in free cells.
const MIN_ROOM: i64 = 3;

/// A building floor as [`BuildingSpec`] says, as a valid scenario.
///
/// # Errors
/// A side below 8 cells or above [`MAX_GRID_SIDE`] (the scenario format's limit), no type or more than 26, no sensor,
/// more sensors than [`MAX_SENSORS`] or than free cells, or a zero horizon.
pub fn building(spec: &BuildingSpec) -> Result<Scenario> {
    let (w, h) = (i64::from(spec.width), i64::from(spec.height));
    let sides = 8..=i64::from(MAX_GRID_SIDE);
    if !sides.contains(&w) || !sides.contains(&h) {
        bail!("--size {}x{}: each side must be 8 to {MAX_GRID_SIDE} cells (the scenario format's limit)", spec.width, spec.height);
    }
    if spec.types == 0 || spec.types > 26 {
        bail!("--types {}: must be 1 to 26", spec.types);
    }
    if spec.sensors == 0 || spec.sensors > MAX_SENSORS {
        bail!("--sensors {}: must be 1 to {MAX_SENSORS}", spec.sensors);
    }
    if spec.horizon == 0 {
        bail!("--horizon must be at least 1");
    }
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let mut wall = vec![false; (w * h) as usize];
    divide(&mut wall, w, &mut rng, 0, 0, w, h);
    let free: Vec<CellCoord> = (0..h).flat_map(|y| (0..w).map(move |x| [x, y])).filter(|&[x, y]| !wall[(y * w + x) as usize]).collect();
    debug_assert!(connected(&wall, w, h, free.len()), "recursive division leaves one connected floor");
    if spec.sensors + spec.types > free.len() {
        bail!("--sensors {}: the floor has only {} free cells", spec.sensors, free.len());
    }

    let east: Vec<CellCoord> = free.iter().copied().filter(|c| c[0] >= w / 2).collect();
    let mut goals: Vec<CellCoord> = Vec::new();
    for _ in 0..spec.types {
        // The best of a few draws: far from the goals so far.
        let far = |c: &CellCoord| goals.iter().map(|g| (g[0] - c[0]).abs() + (g[1] - c[1]).abs()).min().unwrap_or(i64::MAX);
        let mut best = east[rng.random_range(0..east.len())];
        for _ in 0..16 {
            let c = east[rng.random_range(0..east.len())];
            if !goals.contains(&c) && (goals.contains(&best) || far(&c) > far(&best)) {
                best = c;
            }
        }
        if goals.contains(&best) {
            best = *east.iter().find(|c| !goals.contains(c)).expect("more free cells than types");
        }
        goals.push(best);
    }
    let types = goals
        .iter()
        .enumerate()
        .map(|(i, &goal)| RobotType { name: format!("type-{}", (b'a' + i as u8) as char), prior: 1.0 / spec.types as f64, goal })
        .collect();

    // Distinct free cells for the sensors, by a partial shuffle.
    let mut cells = free.clone();
    let mut sensors = Vec::with_capacity(spec.sensors);
    for id in 0..spec.sensors {
        let j = rng.random_range(id..cells.len());
        cells.swap(id, j);
        sensors.push(Sensor {
            id: id as u32,
            cell: cells[id],
            range: Range::Radius(rng.random_range(2..=5)),
            detection: round3(rng.random_range(0.7..0.95)),
            false_alarm: round3(rng.random_range(0.0..0.05)),
        });
    }

    let obstacles: Vec<CellCoord> = (0..h).flat_map(|y| (0..w).map(move |x| [x, y])).filter(|&[x, y]| wall[(y * w + x) as usize]).collect();
    let scenario = Scenario {
        name: format!("building-{w}x{h}-s{}", spec.seed),
        description: format!(
            "Generated building floor, {w}x{h} cells ({} of them walls), {} robot types, {} candidate sensors, horizon {} (imas2 scenario generate building --seed {}).",
            count_walls(&wall),
            spec.types,
            spec.sensors,
            spec.horizon,
            spec.seed
        ),
        horizon: spec.horizon,
        grid: Grid { width: spec.width, height: spec.height, cell_size_m: None, origin: None, line_of_sight: false, obstacles },
        motion: Motion { slip: 0.05 },
        robot_policy: RobotPolicy::Softmax { temperature: 0.5 },
        start: Start::Column(0),
        types,
        sensors,
    };
    scenario.validate()?;
    Ok(scenario)
}

/// Rounded to three decimals, so that the TOML stays readable.
fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

/// Splits the free region `[x0, x1) × [y0, y1)` by a wall on an even
/// coordinate with a door on odd ones, and recurses into both sides.
fn divide(wall: &mut [bool], w: i64, rng: &mut ChaCha8Rng, x0: i64, y0: i64, x1: i64, y1: i64) {
    let (dx, dy) = (x1 - x0, y1 - y0);
    let vertical = if dx == dy { rng.random_bool(0.5) } else { dx > dy };
    let (lo, hi, along0, along1) = if vertical { (x0, x1, y0, y1) } else { (y0, y1, x0, x1) };
    // Even wall positions leaving at least MIN_ROOM cells on both sides.
    let positions: Vec<i64> = (lo + MIN_ROOM..hi - MIN_ROOM).filter(|p| p % 2 == 0).collect();
    // Odd door positions along the wall.
    let doors: Vec<i64> = (along0..along1).filter(|p| p % 2 == 1).collect();
    if positions.is_empty() || doors.is_empty() {
        return;
    }
    let at = positions[rng.random_range(0..positions.len())];
    let door = doors[rng.random_range(0..doors.len())];
    let wide = rng.random_bool(0.3) && door + 1 < along1;
    for p in along0..along1 {
        if p == door || (wide && p == door + 1) {
            continue;
        }
        let (x, y) = if vertical { (at, p) } else { (p, at) };
        wall[(y * w + x) as usize] = true;
    }
    if vertical {
        divide(wall, w, rng, x0, y0, at, y1);
        divide(wall, w, rng, at + 1, y0, x1, y1);
    } else {
        divide(wall, w, rng, x0, y0, x1, at);
        divide(wall, w, rng, x0, at + 1, x1, y1);
    }
}

fn count_walls(wall: &[bool]) -> usize {
    wall.iter().filter(|&&b| b).count()
}

/// Whether the `free` free cells of the grid are one 4-connected region.
pub fn connected(wall: &[bool], w: i64, h: i64, free: usize) -> bool {
    let Some(first) = wall.iter().position(|&b| !b) else { return free == 0 };
    let mut seen = vec![false; wall.len()];
    let mut queue = VecDeque::from([first]);
    seen[first] = true;
    let mut count = 0;
    while let Some(i) = queue.pop_front() {
        count += 1;
        let (x, y) = (i as i64 % w, i as i64 / w);
        for (nx, ny) in [(x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)] {
            if (0..w).contains(&nx) && (0..h).contains(&ny) {
                let j = (ny * w + nx) as usize;
                if !wall[j] && !seen[j] {
                    seen[j] = true;
                    queue.push_back(j);
                }
            }
        }
    }
    count == free
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(width: u16, height: u16, seed: u64) -> BuildingSpec {
        BuildingSpec { width, height, sensors: 30, types: 3, horizon: 40, seed }
    }

    #[test]
    fn buildings_are_valid_connected_and_seeded() {
        for (w, h, seed) in [(40, 40, 1), (100, 100, 2), (57, 23, 3), (8, 8, 4)] {
            let s = building(&BuildingSpec { sensors: if w == 8 { 5 } else { 30 }, ..spec(w, h, seed) }).unwrap();
            let (wi, hi) = (i64::from(w), i64::from(h));
            let mut wall = vec![false; (wi * hi) as usize];
            for o in &s.grid.obstacles {
                wall[(o[1] * wi + o[0]) as usize] = true;
            }
            let free = wall.iter().filter(|b| !**b).count();
            assert!(connected(&wall, wi, hi, free), "{w}x{h}: the floor is not connected");
            // Rooms: there are walls on any floor big enough to divide.
            assert!(w < 10 || !s.grid.obstacles.is_empty());
            let mut cells: Vec<CellCoord> = s.sensors.iter().map(|x| x.cell).collect();
            cells.sort();
            cells.dedup();
            assert_eq!(cells.len(), s.sensors.len(), "sensors share a cell");
            assert!(s.sensors.iter().all(|x| !wall[(x.cell[1] * wi + x.cell[0]) as usize]));
            let goals: std::collections::BTreeSet<CellCoord> = s.types.iter().map(|t| t.goal).collect();
            assert_eq!(goals.len(), 3);
            // Valid through the file format too.
            assert_eq!(Scenario::from_toml(&s.to_toml()).unwrap(), s);
        }
        assert_eq!(building(&spec(40, 40, 7)).unwrap(), building(&spec(40, 40, 7)).unwrap());
        assert_ne!(building(&spec(40, 40, 7)).unwrap(), building(&spec(40, 40, 8)).unwrap());
    }

    #[test]
    fn impossible_requests_are_refused_naming_the_option() {
        let e = |s: BuildingSpec| building(&s).unwrap_err().to_string();
        assert!(e(spec(4, 40, 1)).contains("--size 4x40"));
        assert!(e(spec(40, 201, 1)).contains("--size 40x201: each side must be 8 to 200"), "the format's largest side, not the grid's own refusal");
        assert!(e(BuildingSpec { types: 0, ..spec(40, 40, 1) }).contains("--types"));
        assert!(e(BuildingSpec { sensors: 0, ..spec(40, 40, 1) }).contains("--sensors"));
        assert!(e(BuildingSpec { sensors: 300, ..spec(40, 40, 1) }).contains("--sensors 300"));
        assert!(e(BuildingSpec { horizon: 0, ..spec(40, 40, 1) }).contains("--horizon"));
    }
}
