//! Where each selected sensor goes on the site, in the scenario's map frame.
//!
//! A scenario imported from a map carries its frame (`grid.cell_size_m`, `grid.origin`); one without it
//! has cells of 1 m with the grid's lower-left corner at the origin. A sensor stands at its cell's
//! centre; each of its four views covers a quarter turn of bearings, measured counter-clockwise from
//! east (x) as a map's frame and RViz measure them, so a technician can point the device.

use serde::{Deserialize, Serialize};
use shared::scenario::{CellCoord, Scenario};
use shared::ViewAction;

/// One view's sector of bearings, degrees counter-clockwise from east: `from_deg ≤ bearing ≤ to_deg`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ViewSector {
    /// The view.
    pub view: ViewAction,
    /// First bearing, degrees in `0..360`.
    pub from_deg: f64,
    /// Last bearing, `from_deg + 90`.
    pub to_deg: f64,
}

/// Where one sensor stands and what its views cover.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Placement {
    /// Sensor id.
    pub sensor: u32,
    /// Its grid cell `[x, y]` (x east, y south).
    pub cell: CellCoord,
    /// Map-frame x of the cell's centre, metres (east).
    pub x_m: f64,
    /// Map-frame y of the cell's centre, metres (north).
    pub y_m: f64,
    /// Its views' sectors, in view order.
    pub views: Vec<ViewSector>,
}

/// The sector of bearings view `a` covers: the quarter turn between its two axes.
pub fn sector(a: ViewAction) -> ViewSector {
    let (east, south) = a.signs();
    let from_deg = match (east > 0, south < 0) {
        (true, true) => 0.0,
        (false, true) => 90.0,
        (false, false) => 180.0,
        (true, false) => 270.0,
    };
    ViewSector { view: a, from_deg, to_deg: from_deg + 90.0 }
}

/// The placements of sensors `ids` of `scenario`, in the order given.
///
/// # Errors
/// An id that is not a sensor of `scenario`.
pub fn placements(scenario: &Scenario, ids: &[u32]) -> anyhow::Result<Vec<Placement>> {
    ids.iter()
        .map(|&id| {
            let Some(index) = scenario.sensor_index(id) else {
                anyhow::bail!("sensor {id} is not a sensor of scenario '{}'", scenario.name);
            };
            let cell = scenario.sensors[index].cell;
            let [x_m, y_m] = scenario.grid.cell_centre_m(cell);
            Ok(Placement { sensor: id, cell, x_m, y_m, views: ViewAction::ALL.map(sector).to_vec() })
        })
        .collect()
}

/// `deployment.yaml`: per placed sensor its id, position in metres, cell, views and blob file (relative
/// to the run directory), and the scenario's fingerprint that the blob carries, for a launch file or a
/// technician. Strings are written as JSON strings, which YAML reads as double-quoted scalars.
pub fn deployment_yaml(scenario: &Scenario, placements: &[Placement]) -> String {
    use std::fmt::Write as _;
    let quoted = |s: &str| serde_json::to_string(s).expect("a string serialises");
    let fingerprint = format!("{:016x}", scenario.fingerprint());
    let [ox, oy] = scenario.grid.origin_m();
    let mut out = String::new();
    let _ = writeln!(out, "# Where each selected sensor goes: map frame, metres, x east, y north; bearings in degrees counter-clockwise from east.");
    let _ = writeln!(out, "scenario: {}", quoted(&scenario.name));
    let _ = writeln!(out, "scenario_fingerprint: \"{fingerprint}\"");
    let _ = writeln!(out, "frame:\n  cell_size_m: {}\n  origin: [{ox}, {oy}]", scenario.grid.cell_size());
    let _ = writeln!(out, "sensors:");
    for p in placements {
        let _ = writeln!(out, "  - id: {}\n    x: {}\n    y: {}\n    cell: [{}, {}]\n    heading_deg: 0", p.sensor, p.x_m, p.y_m, p.cell[0], p.cell[1]);
        let views: Vec<String> = p.views.iter().map(|v| format!("{}: [{}, {}]", v.view, v.from_deg, v.to_deg)).collect();
        let _ = writeln!(out, "    views: {{{}}}", views.join(", "));
        let _ = writeln!(out, "    blob: {}", quoted(&shared::run::RunDir::blob_name(p.sensor)));
        let _ = writeln!(out, "    scenario_fingerprint: \"{fingerprint}\"");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sectors_follow_the_views_axes() {
        // NE looks east and north: bearings 0..90 degrees.
        let [nw, ne, sw, se] = ViewAction::ALL.map(sector);
        assert_eq!((ne.from_deg, ne.to_deg), (0.0, 90.0));
        assert_eq!((nw.from_deg, nw.to_deg), (90.0, 180.0));
        assert_eq!((sw.from_deg, sw.to_deg), (180.0, 270.0));
        assert_eq!((se.from_deg, se.to_deg), (270.0, 360.0));
    }

    #[test]
    fn a_framed_sensor_stands_at_its_cell_centre() {
        let mut s = shared::scenario::builtin("tiny").unwrap();
        s.grid.cell_size_m = Some(0.5);
        s.grid.origin = Some([10.0, -4.0]);
        let id = s.sensors[0].id;
        let cell = s.sensors[0].cell;
        let p = &placements(&s, &[id]).unwrap()[0];
        assert!(placements(&s, &[999]).is_err());
        assert_eq!(p.x_m, 10.0 + (cell[0] as f64 + 0.5) * 0.5);
        assert_eq!(p.y_m, -4.0 + ((s.grid.height as i64 - 1 - cell[1]) as f64 + 0.5) * 0.5);
    }
}
