//! Distillation on a small plan: blobs decode, the runtime reproduces the
//! observations, and the FSC plan stays close to the LSTM plan.

use std::process::Command;

use planner::deployment::controllers::{deployed_outcomes, evaluate_controllers, load_blobs, Deployed};
use planner::deployment::distill::{distill_plan, DistillConfig};
use planner::selection::plan::plan;
use planner::selection::config::{PlanConfig, Schedule};
use planner::progress::Quiet;
use planner::training::config::{Estimator, TrainConfig};
use shared::model::Model;
use shared::scenario::builtin;
use shared::world::Objective;

/// A 2-of-3 plan of paper-det-small in `dir` whose policies act on what they saw (a warm start by
/// imitation of the myopic policy, then the gradient), so that a controller must keep their memory to
/// match them.
fn small_plan(dir: &std::path::Path) -> (shared::scenario::Scenario, planner::selection::report::PlanReport) {
    let scenario = builtin("paper-det-small").unwrap();
    let train = TrainConfig { iterations: 80, samples: 50, learning_rate: 3e-3, estimator: Estimator::Stepwise, objective: Objective::Type, embedding: 32, hidden: 32, backend: Default::default(), imitate_myopic: 60, keep_warm_start: false, branch_steps: 1, imitation_learning_rate: None, imitation_smoothing: 0.0, teacher: Default::default() };
    let report = plan(dir, &scenario, &PlanConfig { candidates: vec![2, 4, 6], k: 2, train, eval_samples: 500, seed: 3, refine: 0, schedule: Schedule::Full, lazy_margin_bits: None, shortlist: None }, false, &Quiet).unwrap();
    (scenario, report)
}

#[test]
fn small_plan_distils_faithfully() {
    let dir = std::env::temp_dir().join(format!("imas2-distill-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (scenario, report) = small_plan(&dir);
    let config = DistillConfig { max_nodes: 16, max_classes: 24, rollouts: 600, seed: 1 };
    let f = distill_plan(&dir, &config, 4000, 11).unwrap();
    assert_eq!(f.sensors.len(), 2);
    for s in &f.sensors {
        assert!(s.nodes <= 16 && s.classes <= 24);
        assert!(s.bytes <= 4096);
        assert!(s.actions.argmax_agreement > 0.9, "sensor {}: agreement {}", s.sensor, s.actions.argmax_agreement);
        let blob = std::fs::read(dir.join(&s.blob)).unwrap();
        assert_eq!(runtime::decode(&blob).unwrap().sensor_id, s.sensor);
    }
    // The controllers lose no more than noise against the LSTMs, paired on the same episodes.
    assert!(f.delta_entropy_bits.abs() < 3.0 * f.delta_std_error + 0.005, "ΔH = {} ± {}", f.delta_entropy_bits, f.delta_std_error);

    // The CLI's fsc evaluation is the same computation.
    let model = Model::new(&scenario).unwrap();
    let blobs = load_blobs(&dir, &model, &report.selected).unwrap();
    let again = evaluate_controllers(&model, &blobs, Objective::Type, 4000, 11).unwrap();
    assert_eq!(again.entropy_bits, f.fsc.entropy_bits);

    // Each blob beside the other sensor's LSTM: the LSTMs of a deployed team act exactly as in the
    // plan's evaluation (so the per-sensor differences pair episode by episode), and each per-sensor
    // difference is recomputed here from the teams themselves.
    let (_, _, policies) = planner::selection::plan::load_plan(&dir).unwrap();
    let frozen: Vec<planner::training::lstm::FrozenLstm> = policies.iter().map(|(_, l)| planner::training::lstm::FrozenLstm::new(l.clone())).collect();
    let lstm = planner::selection::plan::plan_outcomes(&model, &policies, Objective::Type, 4000, 11).unwrap();
    let as_policies: Vec<(usize, Deployed)> = blobs.iter().zip(&frozen).map(|((sensor, _), p)| (*sensor, Deployed::Policy(p))).collect();
    assert_eq!(deployed_outcomes(&model, &as_policies, Objective::Type, 4000, 11).unwrap(), lstm, "the LSTMs of a deployed team act as in the plan's evaluation");
    for (k, s) in f.sensors.iter().enumerate() {
        let mut members = as_policies.clone();
        members[k].1 = Deployed::Blob(&blobs[k].1);
        let mixed = deployed_outcomes(&model, &members, Objective::Type, 4000, 11).unwrap();
        let d = shared::world::Estimate::paired_difference(&shared::world::Outcome::entropies(&mixed), &shared::world::Outcome::entropies(&lstm));
        let beside = s.delta_beside_trained.expect("measured for every sensor");
        assert_eq!((beside.mean, beside.std_error), (d.mean, d.std_error), "sensor {}", s.sensor);
        assert!(mixed != lstm, "sensor {}'s blob changes some episode", s.sensor);
    }
    let exe = env!("CARGO_BIN_EXE_imas2");
    let o = Command::new(exe).args(["evaluate", "--plan", dir.to_str().unwrap(), "--controllers", "fsc", "--samples", "4000", "--seed", "11", "--json"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["entropy_bits"].as_f64().unwrap(), f.fsc.entropy_bits);

    // inspect and export-graph.
    let blob_path = dir.join(&f.sensors[0].blob);
    let o = Command::new(exe).args(["inspect", blob_path.to_str().unwrap(), "--json"]).output().unwrap();
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["sensor"], f.sensors[0].sensor);
    assert_eq!(v["nodes"].as_u64().unwrap() as usize, f.sensors[0].nodes);
    let dot = Command::new(exe).args(["export-graph", blob_path.to_str().unwrap(), "--format", "dot"]).output().unwrap();
    assert!(String::from_utf8_lossy(&dot.stdout).starts_with("digraph"));
    let pg = Command::new(exe).args(["export-graph", blob_path.to_str().unwrap(), "--format", "pg"]).output().unwrap();
    assert_eq!(String::from_utf8_lossy(&pg.stdout).lines().count(), f.sensors[0].nodes);
    let mut bad = std::fs::read(&blob_path).unwrap();
    bad[10] ^= 0xff;
    let bad_path = dir.join("bad.fsc");
    std::fs::write(&bad_path, &bad).unwrap();
    let o = Command::new(exe).args(["inspect", bad_path.to_str().unwrap()]).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("CRC-32"), "{}", String::from_utf8_lossy(&o.stderr));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The chosen size: the first of the ladder that meets the goal and does not lose clearly to the best
/// static assignment; where none within the byte budget meets the goal, the best within it, the
/// shortfall said; sizes over the budget never written.
#[test]
fn the_size_is_the_smallest_that_meets_the_goal_within_the_budget() {
    use planner::deployment::distill::{distill_plan_sized, SizeGoal, SIZE_LADDER};
    let dir = std::env::temp_dir().join(format!("imas2-distill-sized-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let scenario = builtin("paper-stoch-small").unwrap();
    let train = TrainConfig { iterations: 20, samples: 30, learning_rate: 3e-3, estimator: Estimator::Baseline, objective: Objective::Type, embedding: 16, hidden: 16, backend: Default::default(), imitate_myopic: 20, keep_warm_start: false, branch_steps: 1, imitation_learning_rate: None, imitation_smoothing: 0.0, teacher: Default::default() };
    plan(&dir, &scenario, &PlanConfig { candidates: vec![2, 4, 5], k: 2, train, eval_samples: 200, seed: 1, refine: 0, schedule: Schedule::Full, lazy_margin_bits: None, shortlist: None }, false, &Quiet).unwrap();
    // A goal any size meets: the first size whose blobs do not lose clearly (over two paired s.e.) to
    // the best static assignment; where every size does, the first.
    let easy = SizeGoal { max_delta_bits: 10.0, max_blob_bytes: 16 * 1024, rollouts: 300, seed: 1 };
    let f = distill_plan_sized(&dir, &easy, 400, 2, &Quiet).unwrap();
    let c = f.size_choice.clone().unwrap();
    let behind = |t: &planner::deployment::distill::SizeTrial| t.minus_best_static.is_some_and(|(m, e)| m > 2.0 * e);
    assert!(c.trials.iter().filter(|t| t.delta_entropy_bits.is_some()).all(|t| t.minus_best_static.is_some()), "every size evaluated is compared with the static views: {c:?}");
    let held = f.sensors.iter().any(|s| s.held_view.is_some());
    match c.trials.iter().position(|t| t.delta_entropy_bits.is_some() && !behind(t)) {
        Some(i) => {
            assert!(c.met && c.chosen == i && c.trials.len() == i + 1, "{c:?}");
            if !held {
                assert_eq!(f.minus_best_static, c.trials[i].minus_best_static, "the same episodes");
            }
        }
        None => assert!(c.met && c.chosen == 0 && (held || c.verdict.contains("loses to the best static assignment")), "{c:?}"),
    }
    eprintln!("easy goal: {} sizes tried, {}", c.trials.len(), c.verdict);
    for s in &f.sensors {
        assert!(s.delta_beside_trained.is_some_and(|d| d.mean.is_finite() && d.std_error > 0.0), "sensor {}: {:?}", s.sensor, s.delta_beside_trained);
    }
    assert_eq!((f.config.max_nodes, f.config.max_classes), SIZE_LADDER[c.chosen]);
    assert!(f.best_static.is_some() && f.minus_best_static.is_some(), "compared with the best static assignment");
    // A goal none meets, in a budget that only the smallest sizes fit: every size tried in order,
    // the best evaluated one written, the others over the budget never evaluated.
    let model = Model::new(&scenario).unwrap();
    let sensors: Vec<usize> = f.sensors.iter().map(|s| model.sensor_index(s.sensor).unwrap()).collect();
    let bound = |(n, k): (usize, usize)| sensors.iter().map(|&s| planner::deployment::distill::Fsc::largest_blob_bytes(&model, s, n, k)).max().unwrap();
    // The two smallest sizes fit whatever their blobs; the third may not.
    let budget = bound(SIZE_LADDER[1]);
    assert!(bound(SIZE_LADDER[2]) > budget);
    let hard = SizeGoal { max_delta_bits: -1.0, max_blob_bytes: budget, ..easy };
    let f = distill_plan_sized(&dir, &hard, 400, 2, &Quiet).unwrap();
    let c = f.size_choice.clone().unwrap();
    assert!(!c.met && c.verdict.contains("goal missed"), "{c:?}");
    assert_eq!(c.trials.len(), SIZE_LADDER.len(), "every size tried");
    for (i, (t, &(n, k))) in c.trials.iter().zip(&SIZE_LADDER).enumerate() {
        assert_eq!((t.max_nodes, t.max_classes), (n, k));
        assert_eq!(t.delta_entropy_bits.is_some(), t.largest_blob_bytes <= budget, "evaluated exactly when within the budget: {t:?}");
        let bound = bound((n, k));
        assert!(t.largest_blob_bytes <= bound, "{t:?} within its bound {bound}");
        // Only a size that may fit is distilled (the first always).
        assert_eq!(t.distilled, i == 0 || bound <= budget, "{t:?}, bound {bound}");
        if !t.distilled {
            assert_eq!(t.largest_blob_bytes, bound);
        }
    }
    assert_eq!(c.trials.iter().filter(|t| t.distilled).count(), 2, "{:?}", c.trials);
    let best = c.trials.iter().filter_map(|t| t.delta_entropy_bits).fold(f64::INFINITY, f64::min);
    assert_eq!(c.trials[c.chosen].delta_entropy_bits, Some(best));
    if f.sensors.iter().all(|s| s.held_view.is_none()) {
        assert_eq!(f.delta_entropy_bits, best, "the written blobs are the chosen size's");
    }
    for s in &f.sensors {
        assert!(s.bytes <= budget);
        assert_eq!(std::fs::read(dir.join(&s.blob)).unwrap().len(), s.bytes);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A sensor holds its static view exactly when its distilled controller, beside the others' LSTMs,
/// loses more than holding that view by over two paired s.e., or when the team of blobs loses to the
/// static views by that much; a static controller plays as its policy (a fixed view, the sweep).
#[test]
fn a_sensor_holds_its_static_view_only_where_its_controller_loses_clearly_more() {
    use planner::deployment::distill::{distill_plan_sized, holds_view, Fsc, SizeGoal};
    use planner::policy::SimplePolicy;
    use shared::world::{Estimate, Outcome};
    let dir = std::env::temp_dir().join(format!("imas2-distill-held-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (scenario, report) = small_plan(&dir);
    let assignment: Vec<SimplePolicy> = report.comparison.as_ref().unwrap().assignment.iter().map(|p| p.parse().unwrap()).collect();
    let model = Model::new(&scenario).unwrap();
    let (_, _, policies) = planner::selection::plan::load_plan(&dir).unwrap();
    let frozen: Vec<planner::training::lstm::FrozenLstm> = policies.iter().map(|(_, l)| planner::training::lstm::FrozenLstm::new(l.clone())).collect();
    let (samples, seed) = (2000, 2);
    let lstm = Outcome::entropies(&planner::selection::plan::plan_outcomes(&model, &policies, Objective::Type, samples, seed).unwrap());
    let (mut held_count, mut kept_count, mut teams_held) = (0, 0, 0);
    // Controllers clustered from a single rollout, which are poor, and from 600.
    for rollouts in [1, 600] {
        let goal = SizeGoal { max_delta_bits: 10.0, max_blob_bytes: 16 * 1024, rollouts, seed: 1 };
        let f = distill_plan_sized(&dir, &goal, samples, seed, &Quiet).unwrap();
        let blobs = load_blobs(&dir, &model, &report.selected).unwrap();
        let beside = |k: usize, blob: &[u8], seed: u64| {
            let mut members: Vec<(usize, Deployed)> = blobs.iter().zip(&frozen).map(|((sensor, _), p)| (*sensor, Deployed::Policy(p))).collect();
            members[k].1 = Deployed::Blob(blob);
            Outcome::entropies(&deployed_outcomes(&model, &members, Objective::Type, samples, seed).unwrap())
        };
        // The choice's own episodes.
        let choice = shared::world::derive_seed(seed, shared::world::SeedPurpose::DistillHeldViews, 0);
        // The team's loss is that of the blobs written, held views and all.
        let team = Outcome::entropies(&planner::deployment::controllers::controller_outcomes(&model, &blobs, Objective::Type, samples, seed).unwrap());
        assert_eq!(Estimate::paired_difference(&team, &lstm).mean, f.delta_entropy_bits);
        // The team: where it is written holding every view for the team's sake, its blobs had lost to
        // the static views clearly; otherwise the blobs written do not lose to them clearly, on the
        // choice's episodes.
        let sensors: Vec<usize> = blobs.iter().map(|b| b.0).collect();
        let fixed = Outcome::entropies(&planner::policy::untrained::simple_outcomes(&model, &sensors, &assignment, Objective::Type, samples, choice).unwrap());
        let team_on_choice = Outcome::entropies(&planner::deployment::controllers::controller_outcomes(&model, &blobs, Objective::Type, samples, choice).unwrap());
        match f.held_for_the_team {
            Some((mean, std_error)) => {
                assert!(f.sensors.iter().all(|s| s.held_view.is_some()), "every sensor holds its view");
                assert!(mean < -2.0 * std_error, "{mean} ± {std_error}");
                teams_held += 1;
            }
            None if f.sensors.iter().any(|s| s.held_view.is_none()) => {
                assert!(!holds_view(&Estimate::paired_difference(&fixed, &team_on_choice)), "a team that the static views beat clearly");
            }
            None => {}
        }
        for (k, s) in f.sensors.iter().enumerate() {
            let policy = assignment[k];
            let sensor = blobs[k].0;
            let playing = Fsc::playing(&model, sensor, policy).expect("a static assignment of views and sweeps").to_blob(&model, sensor);
            let d = Estimate::paired_difference(&beside(k, &playing, seed), &lstm);
            match &s.held_view {
                Some(h) => {
                    assert_eq!(blobs[k].1, playing, "sensor {}: the written blob plays {policy:?}", s.sensor);
                    assert_eq!(h.sweeps, policy == SimplePolicy::Cycle);
                    match policy {
                        SimplePolicy::Fixed(view) => assert_eq!((s.nodes, s.classes, h.view), (1, 1, view)),
                        _ => assert_eq!((s.nodes, s.classes), (4, 1)),
                    }
                    assert!(holds_view(&h.held_minus_distilled) || f.held_for_the_team.is_some(), "{h:?}");
                    held_count += 1;
                    let written = s.delta_beside_trained.unwrap();
                    assert_eq!((written.mean, written.std_error), (d.mean, d.std_error), "sensor {}", s.sensor);
                }
                None => {
                    let (held, distilled) = (beside(k, &playing, choice), beside(k, &blobs[k].1, choice));
                    assert!(!holds_view(&Estimate::paired_difference(&held, &distilled)), "sensor {} keeps a controller that its static policy beats", s.sensor);
                    kept_count += 1;
                }
            }
            // A static controller takes its policy's views from any seed, whatever its views read: this
            // sensor's, and the sweep whatever the assignment.
            for policy in [policy, SimplePolicy::Cycle] {
                let playing = Fsc::playing(&model, sensor, policy).unwrap().to_blob(&model, sensor);
                let mut c = runtime::Controller::from_blob(&playing).unwrap();
                let expected = policy.build();
                for seed in 0..16 {
                    let mut memory = vec![0.0; expected.memory_len()];
                    expected.reset(&mut memory);
                    let mut view = c.reset(seed);
                    for step in 0..12 {
                        let p = expected.action_probabilities(&memory);
                        assert_eq!(p[view.index()], 1.0, "sensor {}, step {step}: {view:?} against {p:?}", s.sensor);
                        let cells = model.sensors()[sensor].view_cells(view).to_vec();
                        let reading = std::iter::once(shared::Observation::NULL).chain(cells.into_iter().filter_map(shared::Observation::detected)).nth(step % 3).unwrap_or(shared::Observation::NULL);
                        expected.observe(&mut memory, view, reading);
                        view = c.observe(reading).unwrap().action;
                    }
                }
            }
        }
    }
    eprintln!("{held_count} held, {kept_count} kept, {teams_held} teams held for the team's sake");
    assert!(held_count > 0 && kept_count > 0, "both cases met: {held_count} held, {kept_count} kept");
    let _ = std::fs::remove_dir_all(&dir);
}
