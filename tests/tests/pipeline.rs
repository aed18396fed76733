//! The whole pipeline: a small plan, distilled, simulated with one process
//! per sensor over iceoryx2 — identical to the in-process run and to the
//! planner's own evaluation of the blobs.

use std::path::PathBuf;
use std::time::Duration;

use planner::deployment::controllers::{evaluate_controllers, load_blobs};
use planner::deployment::distill::{distill_plan, DistillConfig};
use planner::selection::plan::plan;
use planner::selection::config::{PlanConfig, Schedule};
use planner::progress::Quiet;
use planner::training::config::{Estimator, TrainConfig};
use shared::model::Model;
use shared::scenario::builtin;
use shared::world::Objective;
use shared::ViewAction;
use sim_host::ipc::{IpcLink, NodeSpec};
use sim_host::{simulate, InProcess};

#[test]
fn plan_distil_simulate_multi_process_equals_in_process() {
    pipeline(&builtin("paper-stoch-small").unwrap(), &[2, 4, 5, 6], "paper");
}

/// The same on a generated building whose walls block views, in a map frame of 0.5 m cells.
#[test]
fn with_line_of_sight_too() {
    let mut scenario = planner::generate::building(&planner::generate::BuildingSpec { width: 16, height: 12, sensors: 5, types: 2, horizon: 14, seed: 5 }).unwrap();
    scenario.grid.line_of_sight = true;
    scenario.grid.cell_size_m = Some(0.5);
    scenario.grid.origin = Some([-3.0, 7.5]);
    scenario.validate().unwrap();
    let model = Model::new(&scenario).unwrap();
    let hidden = (0..5).any(|s| ViewAction::ALL.iter().any(|&a| model.sensors()[s].view_cells(a).len() < Model::new(&shared::scenario::Scenario { grid: shared::scenario::Grid { line_of_sight: false, ..scenario.grid.clone() }, ..scenario.clone() }).unwrap().sensors()[s].view_cells(a).len()));
    assert!(hidden, "some wall hides some cell");
    pipeline(&scenario, &[0, 1, 2, 3], "sight");
}

fn pipeline(scenario: &shared::scenario::Scenario, candidates: &[u32], tag: &str) {
    let dir = std::env::temp_dir().join(format!("imas2-e2e-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let scenario = scenario.clone();
    let train = TrainConfig { iterations: 40, samples: 40, learning_rate: 3e-3, estimator: Estimator::Baseline, objective: Objective::Type, embedding: 16, hidden: 16, backend: Default::default(), imitate_myopic: 0, keep_warm_start: false, branch_steps: 1, imitation_learning_rate: None, imitation_smoothing: 0.0, teacher: Default::default() };
    let report = plan(&dir, &scenario, &PlanConfig { candidates: candidates.to_vec(), k: 3, train, eval_samples: 300, seed: 2, refine: 0, schedule: Schedule::Full, lazy_margin_bits: None, shortlist: None }, false, &Quiet).unwrap();
    distill_plan(&dir, &DistillConfig { max_nodes: 12, max_classes: 16, rollouts: 300, seed: 1 }, 500, 1).unwrap();

    let model = Model::new(&scenario).unwrap();
    let sensors: Vec<usize> = report.selected.iter().map(|id| model.sensor_index(*id).unwrap()).collect();
    let blobs: Vec<(u32, Vec<u8>)> = report.selected.iter().map(|id| (*id, std::fs::read(dir.join(format!("blobs/sensor-{id}.fsc"))).unwrap())).collect();
    let episodes = 150;

    let mut log_in = Vec::new();
    let mut inproc = InProcess::new(&blobs, model.fingerprint()).unwrap();
    let a = simulate(&model, &sensors, &mut inproc, Objective::Type, episodes, 9, Some(&mut log_in), "in-process").unwrap();

    let paths: Vec<NodeSpec> = report.selected.iter().map(|id| NodeSpec::host(*id, dir.join(format!("blobs/sensor-{id}.fsc")))).collect();
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_e2e-sensor-node"));
    let mut link = IpcLink::start(&paths, model.fingerprint(), &exe, Duration::from_secs(2), false).unwrap();
    assert!(link.pids().iter().all(|p| p.is_some()), "one process per sensor");
    let mut log_multi = Vec::new();
    let b = simulate(&model, &sensors, &mut link, Objective::Type, episodes, 9, Some(&mut log_multi), "multi-process").unwrap();
    drop(link);

    assert!(a.faults.is_empty() && b.faults.is_empty(), "{:?}", b.faults);
    assert_eq!(String::from_utf8(log_in).unwrap(), String::from_utf8(log_multi).unwrap(), "identical per-episode logs");
    assert_eq!((a.entropy_bits, a.std_error, a.accuracy, &a.confusion, &a.sensors, a.episodes), (b.entropy_bits, b.std_error, b.accuracy, &b.confusion, &b.sensors, b.episodes));
    // And the planner's host-side evaluation of the same blobs agrees exactly.
    let ev = evaluate_controllers(&model, &load_blobs(&dir, &model, &report.selected).unwrap(), Objective::Type, episodes, 9).unwrap();
    assert_eq!(ev.entropy_bits, a.entropy_bits);
    assert!(b.latency.p50_us > 0.0 && b.episodes_per_second > 0.0);
    let _ = std::fs::remove_dir_all(&dir);
}
