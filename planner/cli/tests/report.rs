//! The report of a small plan: every picture is written, is SVG, and is referenced by index.html.

use planner::deployment::distill::{distill_plan, DistillConfig};
use planner::selection::plan::plan;
use planner::selection::config::{PlanConfig, Schedule};
use planner::progress::Quiet;
use planner::training::config::{Estimator, TrainConfig};
use shared::scenario::builtin;
use shared::world::Objective;

#[test]
fn report_has_every_picture() {
    let dir = std::env::temp_dir().join(format!("imas2-report-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let train = TrainConfig { iterations: 20, samples: 30, learning_rate: 3e-3, estimator: Estimator::Paper, objective: Objective::Type, embedding: 16, hidden: 16, backend: Default::default(), imitate_myopic: 2, keep_warm_start: false, branch_steps: 1, imitation_learning_rate: None, imitation_smoothing: 0.0, teacher: Default::default() };
    let p = plan(&dir, &builtin("paper-det-large").unwrap(), &PlanConfig { candidates: vec![2, 3, 4], k: 2, train, eval_samples: 200, seed: 1, refine: 0, schedule: Schedule::Full, lazy_margin_bits: None, shortlist: None }, false, &Quiet).unwrap();
    distill_plan(&dir, &DistillConfig { max_nodes: 6, max_classes: 6, rollouts: 100, seed: 1 }, 200, 1).unwrap();
    planner::selection::baseline::ipg(Some(&dir.join("baselines/fixed")), &builtin("paper-det-large").unwrap(), &[3, 4], "fixed", &train, 200, 1, &Quiet).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_imas2")).args(["report", "--dir", dir.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let index = std::path::PathBuf::from(String::from_utf8(out.stdout).unwrap().trim());
    let html = std::fs::read_to_string(&index).unwrap();
    for svg in ["map.svg", "curves.svg", "greedy.svg", "confusion.svg"] {
        assert!(html.contains(&format!("src='{svg}'")), "index.html shows {svg}");
        let text = std::fs::read_to_string(dir.join("report").join(svg)).unwrap();
        assert!(text.trim_start().starts_with("<svg") && text.trim_end().ends_with("</svg>"), "{svg} is an SVG document");
    }
    for id in &p.selected {
        assert!(dir.join(format!("report/graphs/sensor-{id}.dot")).exists());
        assert!(html.contains(&format!("graphs/sensor-{id}.")));
    }
    assert!(html.contains("each candidate imitated the myopic policy for 2 iterations;"), "the warm start is named beside the curves");
    let curves = std::fs::read_to_string(dir.join("report/curves.svg")).unwrap();
    assert!(curves.contains("warm start: imitating the myopic policy, alone"), "the warm start has its panel");
    assert!(std::fs::read_to_string(dir.join("warm_start_curves.csv")).unwrap().lines().count() == 1 + 3 * 3, "three candidates, three points each");
    assert!(html.contains("IPG, fixed set") && html.contains("[3, 4]"), "the Table 1-style comparison is shown");
    let map = std::fs::read_to_string(dir.join("report/map.svg")).unwrap();
    assert!(map.contains(&format!("#{}", 1)) && map.contains("goal of type 'normal'"));
    let numbers: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("report/report.json")).unwrap()).unwrap();
    assert_eq!(numbers["selected"], serde_json::json!(p.selected));
    assert!(numbers["fidelity"]["sensors"].as_array().unwrap().len() == 2);
    let _ = std::fs::remove_dir_all(&dir);
}
