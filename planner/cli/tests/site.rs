//! A site from its map to the wall: a ROS map written here is imported (`imas2 scenario import
//! ros-map`), then `imas2 run` plans, distils, simulates one sensor-node process per blob and reports;
//! `deployment.yaml`, `plan.json` and the report say where each sensor goes in metres, and the blobs
//! carry the map's cell size and refuse the cells the walls hide.
//!
//! `imas2 run` starts the `sim-host` binary beside `imas2`: `cargo test --workspace` builds it.

use std::path::Path;
use std::process::Command;

/// A 32 × 16 pixel map at 0.25 m, origin (−4, 2) m: an outer wall and an inner wall from the north edge
/// at pixel column 16 down to row 9, so that the west and east rooms meet only in the south.
fn write_map(dir: &Path) -> std::path::PathBuf {
    let (w, h) = (32usize, 16usize);
    let mut b = format!("P5\n{w} {h}\n255\n").into_bytes();
    for y in 0..h {
        for x in 0..w {
            let wall = x == 0 || y == 0 || x == w - 1 || y == h - 1 || (x == 16 && y <= 9);
            b.push(if wall { 0 } else { 254 });
        }
    }
    std::fs::write(dir.join("depot.pgm"), b).unwrap();
    let yaml = dir.join("depot.yaml");
    std::fs::write(&yaml, "image: depot.pgm\nresolution: 0.25\norigin: [-4.0, 2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n").unwrap();
    yaml
}

fn imas2(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_imas2")).args(args).output().unwrap()
}

#[test]
fn a_ros_map_goes_from_import_to_deployment() {
    let tmp = tempfile::tempdir().unwrap();
    let yaml = write_map(tmp.path());
    // Entry in the west room's south-west, goals in both rooms' north; sensors beside the inner wall
    // (west of it: (−0.25, 4.75) m is cell [7, 2]) and one drawn mount point.
    let o = imas2(&[
        "scenario", "import", "ros-map", yaml.to_str().unwrap(), "--cell", "0.5", "--entry", "-3.25,2.75", "--goal", "west=-2.75,5.25", "--goal", "east=2.75,5.25",
        "--sensor-at", "-0.25,4.75", "--sensor-at", "0.75,2.75", "--sensors", "1", "--horizon", "10", "--seed", "4",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let site = tmp.path().join("site.toml");
    std::fs::write(&site, &o.stdout).unwrap();
    let scenario = shared::scenario::Scenario::from_toml(&String::from_utf8(o.stdout).unwrap()).unwrap();
    assert_eq!((scenario.grid.width, scenario.grid.height, scenario.grid.cell_size_m, scenario.grid.origin), (16, 8, Some(0.5), Some([-4.0, 2.0])));
    assert!(scenario.grid.line_of_sight);
    assert_eq!(scenario.sensors[0].cell, [7, 2]);
    let show = imas2(&["scenario", "show", site.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&show.stdout).contains("-0.250, 4.750"), "show lists positions in metres");

    let out = tmp.path().join("run");
    let o = imas2(&["run", "--scenario", site.to_str().unwrap(), "--k", "3", "--episodes", "20", "--seed", "1", "--quiet", "--map", yaml.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let plan: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("plan.json")).unwrap()).unwrap();
    let selected: Vec<u64> = plan["selected"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
    let placements = plan["placements"].as_array().unwrap();
    assert_eq!(placements.len(), 3);
    let deployment = std::fs::read_to_string(out.join("deployment.yaml")).unwrap();
    let html = std::fs::read_to_string(out.join("report/index.html")).unwrap();
    assert!(html.contains("Where the sensors go"));
    // The map image under the grid: 32 x 16 pixels, the inner wall black at pixel column 16.
    let map_svg = std::fs::read_to_string(out.join("report/map.svg")).unwrap();
    assert!(map_svg.contains("<image href='site.png'"));
    let picture = image::load_from_memory(&std::fs::read(out.join("report/site.png")).unwrap()).unwrap().to_luma8();
    assert_eq!(picture.dimensions(), (32, 16));
    assert_eq!((picture.get_pixel(16, 3).0[0], picture.get_pixel(15, 3).0[0]), (0, 254));
    // Another map than the scenario's is refused before any work.
    let other = tmp.path().join("other.yaml");
    std::fs::write(&other, std::fs::read_to_string(&yaml).unwrap().replace("[-4.0, 2.0, 0.0]", "[0.0, 0.0, 0.0]")).unwrap();
    let o = imas2(&["run", "--scenario", site.to_str().unwrap(), "--k", "3", "--map", other.to_str().unwrap(), "--out", tmp.path().join("other").to_str().unwrap()]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("origin"), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!tmp.path().join("other/plan.json").exists());
    for (p, id) in placements.iter().zip(&selected) {
        assert_eq!(p["sensor"].as_u64(), Some(*id));
        let cell = [p["cell"][0].as_i64().unwrap(), p["cell"][1].as_i64().unwrap()];
        let [x, y] = scenario.grid.cell_centre_m(cell);
        assert_eq!((p["x_m"].as_f64(), p["y_m"].as_f64()), (Some(x), Some(y)));
        assert!(deployment.contains(&format!("  - id: {id}\n    x: {x}\n    y: {y}\n")), "{deployment}");
        assert!(deployment.contains(&format!("blob: \"blobs/sensor-{id}.fsc\"")));
        assert!(html.contains(&format!("<td>{id}</td><td>{x:.3}</td><td>{y:.3}</td>")), "the report lists sensor {id} in metres");
        // The blob: the map's cell size, and hidden cells marked.
        let blob = std::fs::read(out.join(format!("blobs/sensor-{id}.fsc"))).unwrap();
        let body = runtime::decode(&blob).unwrap();
        assert_eq!(body.pose.cell_size_mm, 500);
    }
    assert!(deployment.contains(&format!("scenario_fingerprint: \"{:016x}\"", scenario.fingerprint())));
    let sim: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("simulation.json")).unwrap()).unwrap();
    assert_eq!(sim["faults"].as_array().map(Vec::len), Some(0), "the controllers ran without a fault: {sim}");

    // Sensor 0 stands west of the inner wall: its NE view cannot see the cells behind it, and its blob
    // says so.
    let model = shared::model::Model::new(&scenario).unwrap();
    let ne = model.sensors()[0].view_cells(shared::ViewAction::NE);
    let behind = 2 * 16 + 9; // cell [9, 2]: east of the wall, on the sensor's row
    assert!(!ne.contains(&behind), "the wall hides [9, 2]");
    let blob = std::fs::read(out.join("blobs/sensor-0.fsc")).unwrap();
    let body = runtime::decode(&blob).unwrap();
    let entry = shared::blob::class_entry(&body.pose, body.view_radius, shared::ViewAction::NE, shared::Observation(1 + behind)).unwrap();
    assert_eq!(body.classes[entry], shared::blob::HIDDEN, "the blob marks [9, 2] hidden from NE");
    let seen = shared::blob::class_entry(&body.pose, body.view_radius, shared::ViewAction::NE, shared::Observation(1 + 2 * 16 + 7)).unwrap();
    assert_ne!(body.classes[seen], shared::blob::HIDDEN, "its own cell is seen");
}
