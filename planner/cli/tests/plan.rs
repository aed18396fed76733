//! `imas2 plan`: determinism across thread counts, and resuming after a kill.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("imas2-plan-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn args(out: &Path) -> Vec<String> {
    [
        "plan", "--scenario", "paper-det-small", "--candidates", "2-5", "--k", "2", "--iterations", "60", "--samples", "40",
        "--imitate-myopic", "20", "--refine", "1",
        "--eval-samples", "300", "--seed", "5", "--quiet", "--out",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([out.to_str().unwrap().to_string()])
    .collect()
}

/// plan.json without the two wall-clock fields.
fn deterministic_part(out: &Path) -> serde_json::Value {
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("plan.json")).unwrap()).unwrap();
    let o = v.as_object_mut().unwrap();
    assert!(o.remove("ms_per_iteration").unwrap().as_f64().unwrap() > 0.0);
    o.remove("wall_seconds").unwrap();
    for round in o["rounds"].as_array_mut().unwrap() {
        for c in round["candidates"].as_array_mut().unwrap() {
            c.as_object_mut().unwrap().remove("ms_per_iteration");
        }
    }
    v
}

#[test]
fn same_plan_for_any_thread_count_and_after_an_interrupted_run() {
    let exe = env!("CARGO_BIN_EXE_imas2");
    let a = dir("one-thread");
    let status = Command::new(exe).args(args(&a)).args(["--threads", "1"]).status().unwrap();
    assert!(status.success());
    let reference = deterministic_part(&a);
    let v = &reference;
    assert_eq!(v["selected"].as_array().unwrap().len(), 2);
    assert_eq!(v["rounds"][0]["candidates"].as_array().unwrap().len(), 4);
    assert_eq!(v["rounds"][1]["candidates"].as_array().unwrap().len(), 3);
    for field in ["scenario", "scenario_fingerprint", "candidates", "k", "certificate", "evaluation"] {
        assert!(v.get(field).is_some(), "plan.json lacks {field}");
    }
    for f in ["entropy_bits", "std_error", "accuracy", "confusion"] {
        assert!(v["evaluation"].get(f).is_some(), "evaluation lacks {f}");
    }
    let h1 = v["rounds"][0]["entropy_bits"].as_f64().unwrap();
    let h2 = v["rounds"][1]["entropy_bits"].as_f64().unwrap();
    assert!(h2 < h1 && h1 < 1.0, "entropy falls: {h1} then {h2}");
    for r in v["rounds"].as_array().unwrap() {
        // The held-out estimate measures the same selection on other episodes: within the noise of two
        // independent estimates (about √2 of one standard error), but not the same number.
        let chosen = r["candidates"].as_array().unwrap().iter().find(|c| c["sensor"] == r["chosen"]).unwrap();
        let (h, h_se) = (r["entropy_bits"].as_f64().unwrap(), chosen["std_error"].as_f64().unwrap());
        let (held, se) = (r["held_out"]["entropy_bits"].as_f64().unwrap(), r["held_out"]["std_error"].as_f64().unwrap());
        assert!(held != h && (held - h).abs() < 3.0 * (se * se + h_se * h_se).sqrt(), "round {}: {h} ± {h_se} vs held out {held} ± {se}", r["round"]);
    }
    // The comparison's trained row is the final evaluation itself (the same episodes through the world
    // loop instead of the batched pool), and every row is paired against it.
    let rows = v["comparison"]["rows"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["policy"].as_str().unwrap()).collect();
    assert_eq!(names, ["best static", "uniform", "cycle", "myopic", "lookahead", "pooled:lookahead", "every-view", "trained"]);
    assert_eq!(rows[7]["entropy_bits"], v["evaluation"]["entropy_bits"]);
    assert_eq!(rows[7]["minus_trained_bits"], 0.0);
    // One refinement pass: a step per selected sensor, in selection order, kept only when better by
    // more than two paired standard errors.
    let steps = v["refinement"].as_array().unwrap();
    assert_eq!(steps.iter().map(|s| s["sensor"].clone()).collect::<Vec<_>>(), v["selected"].as_array().unwrap().clone());
    for s in steps {
        let (before, after, se) = (s["before_bits"].as_f64().unwrap(), s["after_bits"].as_f64().unwrap(), s["difference_std_error"].as_f64().unwrap());
        assert!(se > 0.0 || after == before, "{s}");
        assert_eq!(s["accepted"].as_bool().unwrap(), after - before < -2.0 * se, "{s}");
    }
    let curves = std::fs::read_to_string(a.join("training_curves.csv")).unwrap();
    assert_eq!(curves.lines().count(), 1 + (4 + 3) * 60);
    // Every candidate's warm start once (made once per plan): 20 imitation iterations, a point before
    // each and one after the last.
    let warm = std::fs::read_to_string(a.join("warm_start_curves.csv")).unwrap();
    assert_eq!(warm.lines().count(), 1 + 4 * 21);
    assert!(warm.lines().skip(1).all(|l| l.split(',').count() == 3), "{warm}");

    let b = dir("two-threads");
    assert!(Command::new(exe).args(args(&b)).args(["--threads", "2"]).status().unwrap().success());
    assert_eq!(deterministic_part(&b), reference, "thread count changed the plan");
    assert!(std::fs::read(b.join("warm_start_curves.csv")).unwrap() == warm.as_bytes(), "thread count changed the warm-start curves");
    let policies = |d: &std::path::Path| -> Vec<(std::ffi::OsString, Vec<u8>)> {
        let mut files: Vec<_> = std::fs::read_dir(d.join("policies")).unwrap().flatten().map(|e| (e.file_name(), std::fs::read(e.path()).unwrap())).collect();
        files.sort();
        files
    };
    assert_eq!(policies(&a).len(), 2);
    assert!(policies(&a) == policies(&b), "thread count changed the weights files");

    // Kill -9 as soon as the first candidate's checkpoint is complete, then resume.
    let c = dir("interrupted");
    let mut child = Command::new(exe).args(args(&c)).stdout(Stdio::null()).spawn().unwrap();
    let marker = c.join("checkpoints/round-1");
    let started = Instant::now();
    loop {
        let done = std::fs::read_dir(&marker).map(|d| d.flatten().any(|e| e.path().extension().is_some_and(|x| x == "json"))).unwrap_or(false);
        if done {
            break;
        }
        assert!(started.elapsed() < Duration::from_secs(120), "no checkpoint appeared");
        assert!(child.try_wait().unwrap().is_none(), "the run ended before any checkpoint was seen");
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!c.join("plan.json").exists(), "the run was killed before it finished");
    let again = Command::new(exe).args(args(&c)).output().unwrap();
    assert!(!again.status.success(), "a second run without --resume is refused");
    assert!(String::from_utf8_lossy(&again.stderr).contains("--resume"));
    assert!(Command::new(exe).args(args(&c)).arg("--resume").status().unwrap().success());
    assert_eq!(deterministic_part(&c), reference, "the resumed run differs");
    // … and byte for byte: floats read back from checkpoints must round-trip.
    let text_without_wall_clock = |d: &Path| -> String {
        std::fs::read_to_string(d.join("plan.json")).unwrap().lines().filter(|l| !l.contains("\"ms_per_iteration\"") && !l.contains("\"wall_seconds\"")).collect::<Vec<_>>().join("\n")
    };
    assert!(text_without_wall_clock(&c) == text_without_wall_clock(&a), "resumed plan.json differs in its text");
    for file in ["training_curves.csv", "warm_start_curves.csv", "config.json", "scenario.toml"] {
        assert!(std::fs::read(c.join(file)).unwrap() == std::fs::read(a.join(file)).unwrap(), "resumed {file} differs");
    }
    assert!(policies(&c) == policies(&a), "resumed weights differ");
    // A finished plan resumed keeps its report, wall-clock fields and all: the rounds and the final
    // evaluation made again from the checkpoints are those it records, so its comparison is not made again.
    let finished = std::fs::read(c.join("plan.json")).unwrap();
    assert!(Command::new(exe).args(args(&c)).arg("--resume").status().unwrap().success());
    assert!(std::fs::read(c.join("plan.json")).unwrap() == finished, "resuming a finished plan wrote its report again");
    // A report these checkpoints do not give is written again, comparison and all.
    let mut edited: serde_json::Value = serde_json::from_slice(&finished).unwrap();
    edited["evaluation"]["entropy_bits"] = serde_json::json!(0.5);
    edited["comparison"]["rows"] = serde_json::json!([]);
    std::fs::write(c.join("plan.json"), serde_json::to_vec_pretty(&edited).unwrap()).unwrap();
    assert!(Command::new(exe).args(args(&c)).arg("--resume").status().unwrap().success());
    assert_eq!(deterministic_part(&c), reference, "a report that does not match the checkpoints was kept");

    // A plan made without refinement, resumed with a refinement pass, is the plan made with it: the
    // rounds come from the checkpoints and only the refinement runs.
    let r = dir("refined-later");
    let mut without: Vec<String> = args(&r);
    let at = without.iter().position(|s| s == "--refine").unwrap();
    without[at + 1] = "0".into();
    assert!(Command::new(exe).args(&without).status().unwrap().success());
    assert!(deterministic_part(&r).get("refinement").is_none_or(|s| s.as_array().unwrap().is_empty()), "no refinement asked for");
    // Resumed without --refine, the plan goes on with what it was made with (0), not the default (1 here).
    let mut unsaid = without.clone();
    unsaid.drain(at..at + 2);
    assert!(Command::new(exe).args(&unsaid).arg("--resume").status().unwrap().success());
    assert!(deterministic_part(&r).get("refinement").is_none_or(|s| s.as_array().unwrap().is_empty()), "the recorded refinement, none");
    assert!(Command::new(exe).args(args(&r)).arg("--resume").status().unwrap().success());
    assert_eq!(deterministic_part(&r), reference, "refining on resume differs from refining at once");
    assert!(std::fs::read(r.join("config.json")).unwrap() == std::fs::read(a.join("config.json")).unwrap(), "config.json records the refinement");
    // Any other setting must still match.
    let mut other = args(&r);
    let at = other.iter().position(|s| s == "--eval-samples").unwrap();
    other[at + 1] = "301".into();
    let refused = Command::new(exe).args(&other).arg("--resume").output().unwrap();
    assert!(!refused.status.success() && String::from_utf8_lossy(&refused.stderr).contains("eval_samples was 300, now 301"), "{}", String::from_utf8_lossy(&refused.stderr));
    // Once the policies have been distilled, another refinement would leave the blobs behind: refused.
    std::fs::write(r.join("fidelity.json"), "{}").unwrap();
    let mut more = args(&r);
    let at = more.iter().position(|s| s == "--refine").unwrap();
    more[at + 1] = "2".into();
    let refused = Command::new(exe).args(&more).arg("--resume").output().unwrap();
    assert!(!refused.status.success() && String::from_utf8_lossy(&refused.stderr).contains("fidelity.json"), "{}", String::from_utf8_lossy(&refused.stderr));
    let _ = std::fs::remove_dir_all(&r);

    // evaluate --plan reads the plan back.
    let e = Command::new(exe).args(["evaluate", "--plan", a.to_str().unwrap(), "--samples", "200", "--seed", "3", "--json"]).output().unwrap();
    assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
    let ev: serde_json::Value = serde_json::from_slice(&e.stdout).unwrap();
    assert_eq!(ev["sensors"], reference["selected"]);
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// The team teacher: alone (round 1) it is the myopic teacher, so round 1 is the gradient training's; beside
/// a frozen sensor it imitates another policy, so round 2 is not; and its plan is the same on any number
/// of threads.
#[test]
fn the_team_teacher_changes_only_the_rounds_beside_frozen_sensors() {
    let exe = env!("CARGO_BIN_EXE_imas2");
    let plan = |name: &str, extra: &[&str]| {
        let d = dir(name);
        assert!(Command::new(exe).args(args(&d)).args(extra).status().unwrap().success(), "{name}");
        let v = deterministic_part(&d);
        let _ = std::fs::remove_dir_all(d);
        v
    };
    // `--training gradient`: the myopic teacher, smoothed, which the team teacher is alone.
    let myopic = plan("teacher-myopic", &["--training", "gradient"]);
    let team = plan("teacher-team", &["--training", "gradient", "--teacher", "team", "--threads", "1"]);
    assert_eq!(team, plan("teacher-team-2", &["--training", "gradient", "--teacher", "team", "--threads", "2"]), "the team teacher's plan depends on the thread count");
    assert_eq!(team["config"]["train"]["teacher"], "team");
    assert!(myopic["config"]["train"].get("teacher").is_none(), "the default teacher is left out of plan.json");
    assert_eq!(myopic["rounds"][0]["candidates"], team["rounds"][0]["candidates"], "alone, the team teacher is the myopic one");
    assert_ne!(myopic["rounds"][1]["candidates"], team["rounds"][1]["candidates"], "beside a frozen sensor it teaches another policy");
}

/// The imitation's rate is its own setting: lowering the policy gradient's rate leaves it at 0.001, and
/// plan.json records it only where the two differ.
#[test]
fn the_imitation_rate_does_not_follow_the_policy_gradient_rate() {
    let exe = env!("CARGO_BIN_EXE_imas2");
    let train = |name: &str, extra: &[&str]| {
        let d = dir(name);
        let base = ["plan", "--scenario", "tiny", "--k", "1", "--iterations", "2", "--samples", "10", "--imitate-myopic", "3", "--eval-samples", "20", "--quiet", "--out"];
        assert!(Command::new(exe).args(base).arg(&d).args(extra).status().unwrap().success(), "{name}");
        let v = deterministic_part(&d);
        let _ = std::fs::remove_dir_all(d);
        v["config"]["train"].clone()
    };
    assert!(train("ilr-default", &[]).get("imitation_learning_rate").is_none());
    let low = train("ilr-low", &["--learning-rate", "1e-4"]);
    assert_eq!(low["imitation_learning_rate"].as_f64().unwrap() as f32, 1e-3, "{low}");
    assert!(train("ilr-same", &["--learning-rate", "1e-4", "--imitation-learning-rate", "1e-4"]).get("imitation_learning_rate").is_none());
}

/// `--training auto` is the long imitation of the lookahead policy on a model of at most 1000 states
/// and of the myopic policy on a larger one; each option given replaces one value of it, and plan.json
/// records what ran. The hidden width follows the model's size too.
#[test]
fn the_default_training_follows_the_model_size_and_yields_to_each_option() {
    let exe = env!("CARGO_BIN_EXE_imas2");
    let site = dir("training-site.toml");
    let generated = Command::new(exe).args(["scenario", "generate", "building", "--size", "30x30", "--sensors", "2", "--types", "3", "--horizon", "6", "--seed", "1"]).output().unwrap();
    assert!(generated.status.success());
    std::fs::write(&site, &generated.stdout).unwrap();
    let train = |name: &str, scenario: &str, extra: &[&str]| {
        let d = dir(name);
        let base = ["plan", "--scenario", scenario, "--candidates", "0", "--k", "1", "--samples", "4", "--eval-samples", "10", "--quiet", "--out"];
        assert!(Command::new(exe).args(base).arg(&d).args(extra).status().unwrap().success(), "{name}");
        let v = deterministic_part(&d);
        let _ = std::fs::remove_dir_all(d);
        let mut train = v["config"]["train"].clone();
        // The refinement's and the shortlist's defaults follow the training too; recorded beside it for
        // the checks below.
        train["refine (plan)"] = v["config"].get("refine").cloned().unwrap_or(serde_json::json!(0));
        train["shortlist (plan)"] = v["config"].get("shortlist").cloned().unwrap_or(serde_json::Value::Null);
        train
    };
    let get = |v: &serde_json::Value, key: &str| v.get(key).cloned().unwrap_or(serde_json::Value::Null);
    let refine = |v: &serde_json::Value| v["refine (plan)"].as_u64().unwrap();
    // Each run names the expensive values itself, so that it stays short; the others come from --training.
    let small = train("training-small", "tiny", &["--imitate-myopic", "2"]);
    assert_eq!((get(&small, "teacher"), get(&small, "imitation_smoothing"), get(&small, "iterations")), (serde_json::json!("lookahead"), serde_json::Value::Null, serde_json::json!(1)), "{small}");
    let large = train("training-large", site.to_str().unwrap(), &["--imitate-myopic", "2", "--iterations", "2"]);
    assert_eq!((get(&large, "teacher"), get(&large, "imitation_smoothing")), (serde_json::Value::Null, serde_json::Value::Null), "the myopic teacher, unsmoothed: {large}");
    let gradient = train("training-gradient", "tiny", &["--training", "gradient", "--imitate-myopic", "2", "--iterations", "2"]);
    assert_eq!((get(&gradient, "teacher"), get(&gradient, "imitation_smoothing"), get(&gradient, "iterations")), (serde_json::Value::Null, serde_json::json!(0.1), serde_json::json!(2)), "{gradient}");
    let mixed = train("training-mixed", "tiny", &["--teacher", "myopic", "--imitate-myopic", "2"]);
    assert_eq!((get(&mixed, "teacher"), get(&mixed, "imitation_smoothing"), get(&mixed, "iterations")), (serde_json::Value::Null, serde_json::Value::Null, serde_json::json!(1)), "{mixed}");
    let default_imitation = train("training-imitation-count", site.to_str().unwrap(), &["--training", "imitation", "--imitate-myopic", "1"]);
    assert_eq!((get(&default_imitation, "teacher"), get(&default_imitation, "iterations")), (serde_json::Value::Null, serde_json::json!(1)), "--training imitation, the myopic teacher: {default_imitation}");
    let site_gradient = train("training-site-gradient", site.to_str().unwrap(), &["--training", "gradient", "--imitate-myopic", "1", "--iterations", "2"]);
    assert_eq!(get(&site_gradient, "imitation_smoothing"), serde_json::json!(0.1), "{site_gradient}");
    // One refinement pass under the imitation recipe (its step is one iteration), none under the gradient's.
    assert_eq!((refine(&small), refine(&mixed), refine(&large), refine(&default_imitation)), (1, 1, 1, 1));
    assert_eq!((refine(&gradient), refine(&site_gradient)), (0, 0));
    assert_eq!(refine(&train("training-no-refine", "tiny", &["--imitate-myopic", "2", "--refine", "0"])), 0);
    // A site plan under the imitation recipe trains the 8 best screened candidates of each round unless
    // told otherwise; a paper-size one and the gradient training train every candidate.
    let shortlist = |v: &serde_json::Value| v["shortlist (plan)"].as_u64();
    assert_eq!((shortlist(&large), shortlist(&default_imitation)), (Some(8), Some(8)));
    assert_eq!((shortlist(&small), shortlist(&gradient), shortlist(&site_gradient)), (None, None, None));
    assert_eq!(shortlist(&train("training-site-all", site.to_str().unwrap(), &["--imitate-myopic", "1", "--iterations", "1", "--shortlist", "all"])), None);
    assert_eq!(shortlist(&train("training-site-3", site.to_str().unwrap(), &["--imitate-myopic", "1", "--iterations", "1", "--shortlist", "3"])), Some(3));
    // A site plan made without a shortlist (as every plan before shortlists were a default) resumes
    // without one when none is given, and is refused one on resume.
    let old = dir("training-site-resumed");
    let base = ["plan", "--scenario", site.to_str().unwrap(), "--candidates", "0", "--k", "1", "--samples", "4", "--eval-samples", "10", "--imitate-myopic", "1", "--iterations", "1", "--quiet", "--out"];
    assert!(Command::new(exe).args(base).arg(&old).args(["--shortlist", "all"]).status().unwrap().success());
    let before = deterministic_part(&old);
    assert!(Command::new(exe).args(base).arg(&old).arg("--resume").status().unwrap().success(), "resumed without --shortlist");
    assert_eq!(deterministic_part(&old), before, "the resumed plan changed");
    let refused = Command::new(exe).args(base).arg(&old).args(["--resume", "--shortlist", "8"]).output().unwrap();
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success() && err.contains("shortlist"), "{err}");
    let bad = Command::new(exe).args(base).arg(dir("training-site-bad")).args(["--shortlist", "many"]).output().unwrap();
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("expected a number of candidates or `all`"));
    let _ = std::fs::remove_dir_all(old);
    // The hidden width follows the model's size, not the training: the paper's on tiny under either.
    let hidden = |v: &serde_json::Value| v["hidden"].as_u64().unwrap();
    assert_eq!((hidden(&small), hidden(&gradient), hidden(&large), hidden(&default_imitation)), (64, 64, 32, 32));
    let wide = train("training-wide", site.to_str().unwrap(), &["--imitate-myopic", "1", "--iterations", "1", "--hidden", "64"]);
    assert_eq!(hidden(&wide), 64, "--hidden given: {wide}");
    let _ = std::fs::remove_file(site);
}
