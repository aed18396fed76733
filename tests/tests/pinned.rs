//! Same seed, same bytes: a small fixed run (plan → distil → simulate) must
//! reproduce the files in `tests/fixtures/pinned-run/` exactly, wall-clock
//! fields aside. The fixtures were produced once and are only rewritten on
//! purpose (`IMAS2_BLESS=1 cargo test -p e2e-tests --test pinned`), by a
//! change that means to change results; a refactoring must leave them alone.
//!
//! The recurrent product's `sgemm` kernel is chosen at run time, so a CPU
//! with other SIMD units may round differently; the fixtures come from an
//! x86-64 machine with AVX2 and FMA.

use std::path::{Path, PathBuf};

use planner::deployment::distill::{distill_plan, DistillConfig};
use planner::selection::plan::plan;
use planner::selection::config::{PlanConfig, Schedule};
use planner::progress::Quiet;
use planner::training::config::{Estimator, TrainConfig};
use shared::model::Model;
use shared::scenario::builtin;
use shared::world::Objective;
use sim_host::{simulate, InProcess};

/// JSON keys whose values are wall-clock measurements.
const WALL_CLOCK_KEYS: [&str; 7] = ["\"ms_per_iteration\"", "\"wall_seconds\"", "\"p50_us\"", "\"p90_us\"", "\"p99_us\"", "\"episodes_per_second\"", "\"cpu\""];

fn without_wall_clock(text: &str) -> String {
    text.lines().filter(|l| !WALL_CLOCK_KEYS.iter().any(|k| l.trim_start().starts_with(k))).collect::<Vec<_>>().join("\n")
}

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/pinned-run")
}

/// The run's artefacts, as (fixture name, bytes).
fn produce(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let scenario = builtin("paper-stoch-small").unwrap();
    let train = TrainConfig { iterations: 6, samples: 16, learning_rate: 3e-3, estimator: Estimator::Baseline, objective: Objective::Type, embedding: 8, hidden: 8, backend: Default::default(), imitate_myopic: 0, keep_warm_start: false, branch_steps: 1, imitation_learning_rate: None, imitation_smoothing: 0.0, teacher: Default::default() };
    let report = plan(dir, &scenario, &PlanConfig { candidates: vec![2, 4, 5], k: 2, train, eval_samples: 100, seed: 3, refine: 0, schedule: Schedule::Full, lazy_margin_bits: None, shortlist: None }, false, &Quiet).unwrap();
    distill_plan(dir, &DistillConfig { max_nodes: 8, max_classes: 8, rollouts: 100, seed: 1 }, 200, 1).unwrap();

    let model = Model::new(&scenario).unwrap();
    let sensors: Vec<usize> = report.selected.iter().map(|id| model.sensor_index(*id).unwrap()).collect();
    let blobs: Vec<(u32, Vec<u8>)> = report.selected.iter().map(|id| (*id, std::fs::read(dir.join(format!("blobs/sensor-{id}.fsc"))).unwrap())).collect();
    let mut log = Vec::new();
    let mut link = InProcess::new(&blobs, model.fingerprint()).unwrap();
    let summary = simulate(&model, &sensors, &mut link, Objective::Type, 30, 5, Some(&mut log), "in-process").unwrap();

    let mut files = vec![
        ("plan.json".to_string(), without_wall_clock(&std::fs::read_to_string(dir.join("plan.json")).unwrap()).into_bytes()),
        ("training_curves.csv".to_string(), std::fs::read(dir.join("training_curves.csv")).unwrap()),
        ("fidelity.json".to_string(), std::fs::read(dir.join("fidelity.json")).unwrap()),
        ("simulation.json".to_string(), without_wall_clock(&serde_json::to_string_pretty(&summary).unwrap()).into_bytes()),
        ("episodes.jsonl".to_string(), log),
    ];
    for id in &report.selected {
        files.push((format!("sensor-{id}.safetensors"), std::fs::read(dir.join(format!("policies/sensor-{id}.safetensors"))).unwrap()));
        files.push((format!("sensor-{id}.fsc"), std::fs::read(dir.join(format!("blobs/sensor-{id}.fsc"))).unwrap()));
    }
    files
}

#[test]
fn a_fixed_small_run_reproduces_its_pinned_bytes() {
    let dir = std::env::temp_dir().join(format!("imas2-pinned-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let files = produce(&dir);
    let _ = std::fs::remove_dir_all(&dir);
    let fixtures = fixtures();
    if std::env::var_os("IMAS2_BLESS").is_some() {
        let _ = std::fs::remove_dir_all(&fixtures);
        std::fs::create_dir_all(&fixtures).unwrap();
        for (name, bytes) in &files {
            std::fs::write(fixtures.join(name), bytes).unwrap();
        }
        return;
    }
    let mut expected: Vec<String> = std::fs::read_dir(&fixtures)
        .unwrap_or_else(|e| panic!("{}: {e} (create it with IMAS2_BLESS=1)", fixtures.display()))
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    expected.sort();
    let mut produced: Vec<String> = files.iter().map(|f| f.0.clone()).collect();
    produced.sort();
    assert_eq!(produced, expected, "the run produced other files than the fixtures hold");
    for (name, bytes) in &files {
        let pinned = std::fs::read(fixtures.join(name)).unwrap();
        assert!(pinned == *bytes, "{name} differs from tests/fixtures/pinned-run/{name}");
    }
}
