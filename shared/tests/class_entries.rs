//! The blob's class-table addressing (`shared::blob::class_entry`) gives every observation a sensor can
//! make under the model its own entry in the block of the view taken, refuses every other cell as outside
//! the view, and is undone by `entry_symbol`; a blob's size does not grow with the grid.

use shared::blob::{class_entry, encode, entry_symbol, symbols_per_view, ControllerBody, SensorPose, SymbolError};
use shared::model::Model;
use shared::scenario::{builtin, BUILTIN};
use shared::world::sensor_pose;
use shared::{Observation, ViewAction};

#[test]
fn every_observation_the_model_allows_has_its_own_entry_and_no_other_does() {
    for (name, _) in BUILTIN {
        let model = Model::new(&builtin(name).unwrap()).unwrap();
        let cells = model.width() as usize * model.height() as usize;
        for (i, sensor) in model.sensors().iter().enumerate() {
            let (pose, r) = (sensor_pose(&model, i), sensor.radius);
            let per_view = symbols_per_view(r);
            for a in ViewAction::ALL {
                let block = a.index() * per_view;
                assert_eq!(class_entry(&pose, r, a, Observation::NULL), Ok(block));
                let mut seen = vec![false; per_view];
                seen[0] = true;
                for cell in 0..cells as u16 {
                    let o = Observation::detected(cell).unwrap();
                    let in_view = sensor.view_cells(a).contains(&cell);
                    match class_entry(&pose, r, a, o) {
                        Ok(e) => {
                            assert!((block..block + per_view).contains(&e), "{name} sensor {}: {a} cell {cell} → {e}", sensor.id);
                            assert!(!seen[e - block], "{name} sensor {}: {a} entry {e} twice", sensor.id);
                            seen[e - block] = true;
                            assert_eq!(entry_symbol(&pose, r, e), Some((a, o)));
                        }
                        // A cell of the quadrant that is a wall keeps its entry; any other cell is outside.
                        Err(err) => {
                            assert!(!in_view, "{name} sensor {}: {a} cell {cell} in view but refused", sensor.id);
                            assert_eq!(err, SymbolError::OutsideView);
                        }
                    }
                }
                let alphabet_end = Observation(cells as u16 + 1);
                assert_eq!(class_entry(&pose, r, a, alphabet_end), Err(SymbolError::OutsideAlphabet));
                // Entries no cell reached are quadrant cells off the grid: entry_symbol says so.
                for (local, &hit) in seen.iter().enumerate() {
                    if !hit {
                        assert_eq!(entry_symbol(&pose, r, block + local), None);
                    }
                }
            }
        }
    }
}

#[test]
fn a_32_node_blob_for_range_3_fits_4_kib_on_the_largest_grid() {
    let (classes, transitions, probabilities) = (vec![0u8; ViewAction::COUNT * symbols_per_view(3)], vec![0u8; 32 * 32], vec![0u8; 32 * shared::blob::PROBABILITY_ROW_LEN]);
    let size = |side: u16| {
        let pose = SensorPose { cell_x: side / 2, cell_y: side / 2, grid_width: side, grid_height: side, cell_size_mm: 1000, heading_mrad: 0 };
        let body = ControllerBody {
            scenario_fingerprint: u64::MAX,
            sensor_id: u32::MAX,
            pose,
            view_radius: 3,
            node_count: 32,
            class_count: 32,
            initial_node: 0,
            classes: &classes,
            transitions: &transitions,
            probabilities: &probabilities,
        };
        encode(&body).len()
    };
    assert!(size(200) <= 4096, "{} bytes", size(200));
    // Only the pose's varints depend on the grid.
    assert!(size(200) - size(10) <= 4, "{} against {}", size(200), size(10));
}
