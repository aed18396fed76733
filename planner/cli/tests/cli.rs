//! The `imas2` command line, as a user runs it.

use std::process::{Command, Output};

fn imas2(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_imas2")).args(args).output().expect("imas2 runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A temporary directory for one test, removed when dropped.
fn temp_dir() -> tempfile::TempDir {
    tempfile::Builder::new().prefix("imas2-cli-").tempdir().unwrap()
}

#[test]
fn scenario_list_export_validate_show() {
    let o = imas2(&["scenario", "list"]);
    assert!(o.status.success());
    let names: Vec<String> = stdout(&o).lines().map(|l| l.split('\t').next().unwrap().to_string()).collect();
    for n in ["paper-det-small", "paper-det-large", "paper-stoch-small", "paper-stoch-large"] {
        assert!(names.iter().any(|x| x == n), "{names:?}");
    }
    let dir = temp_dir();
    for name in &names {
        let exported = imas2(&["scenario", "export", name]);
        assert!(exported.status.success());
        let path = dir.path().join(format!("{name}.toml"));
        std::fs::write(&path, &exported.stdout).unwrap();
        let v = imas2(&["scenario", "validate", path.to_str().unwrap()]);
        assert!(v.status.success(), "{}", stderr(&v));
        let shown = imas2(&["scenario", "show", path.to_str().unwrap()]);
        assert!(shown.status.success());
        assert!(stdout(&shown).contains("fingerprint"));
    }
    let map = stdout(&imas2(&["scenario", "show", "paper-det-small"]));
    // Row 1 holds sensors 0, 7 and 2 and the normal goal A; obstacles at x = 3.
    assert!(map.contains("   1  S 0 . # . 7 . 2 . A"), "{map}");
}

#[test]
fn validate_reports_the_field() {
    let text = String::from_utf8(imas2(&["scenario", "export", "tiny"]).stdout).unwrap();
    let dir = temp_dir();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, text.replacen("detection = 0.7", "detection = 1.7", 1)).unwrap();
    let o = imas2(&["scenario", "validate", path.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("sensors[0].detection: 1.7"), "{}", stderr(&o));
    let o = imas2(&["scenario", "show", "no-such-scenario"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("paper-det-small"), "lists the built-ins: {}", stderr(&o));
}

#[test]
fn evaluate_json_is_deterministic_and_complete() {
    let args = ["evaluate", "--scenario", "paper-stoch-large", "--sensors", "0,3,5", "--policy", "uniform", "--samples", "3000", "--seed", "9", "--json"];
    let a = imas2(&args);
    assert!(a.status.success(), "{}", stderr(&a));
    let mut threaded = args.to_vec();
    threaded.extend(["--threads", "1"]);
    let b = imas2(&threaded);
    assert_eq!(stdout(&a), stdout(&b), "same seed, other thread count: identical JSON");
    let v: serde_json::Value = serde_json::from_str(&stdout(&a)).unwrap();
    for field in ["entropy_bits", "std_error", "accuracy", "samples", "sensors", "objective", "confusion"] {
        assert!(v.get(field).is_some(), "missing {field}");
    }
    assert_eq!(v["samples"], 3000);
    assert_eq!(v["sensors"], serde_json::json!([0, 3, 5]));
    assert_eq!(v["objective"], "type");
    // The command's number is the library's for the same sensors, policy, episodes and seed.
    let model = shared::model::Model::new(&shared::scenario::builtin("paper-stoch-large").unwrap()).unwrap();
    let uniform = planner::policy::Uniform;
    let participants: Vec<planner::policy::team::Participant<'_>> = [0, 3, 5].iter().map(|&id| planner::policy::team::Participant { sensor: model.sensor_index(id).unwrap(), policy: &uniform }).collect();
    let library = planner::evaluation::evaluate(&model, &participants, shared::world::Objective::Type, 3000, 9).unwrap();
    assert_eq!(v["entropy_bits"].as_f64().unwrap(), library.entropy_bits);
    assert_eq!(v["std_error"].as_f64().unwrap(), library.std_error);
    assert_eq!(v["accuracy"].as_f64().unwrap(), library.accuracy);
    let total: u64 = v["confusion"].as_array().unwrap().iter().flat_map(|r| r.as_array().unwrap()).map(|x| x.as_u64().unwrap()).sum();
    assert_eq!(total, 3000);
    let other = imas2(&["evaluate", "--scenario", "paper-stoch-large", "--sensors", "0,3,5", "--samples", "3000", "--seed", "10", "--json"]);
    assert_ne!(stdout(&a), stdout(&other));
}

#[test]
fn evaluate_prior_and_trajectory() {
    let o = imas2(&["evaluate", "--scenario", "paper-det-small", "--sensors", "none", "--samples", "50", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["entropy_bits"].as_f64().unwrap(), 1.0);
    let o = imas2(&["evaluate", "--scenario", "tiny", "--sensors", "0-2", "--policy", "fixed:NE,cycle,fixed:SE", "--objective", "trajectory", "--samples", "20000", "--exact", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (mc, se, ex) = (v["entropy_bits"].as_f64().unwrap(), v["std_error"].as_f64().unwrap(), v["exact"]["entropy_bits"].as_f64().unwrap());
    assert!((mc - ex).abs() < 4.0 * se, "{mc} ± {se} vs {ex}");
}

#[test]
fn bad_arguments_are_named() {
    let cases: [(&[&str], &str); 17] = [
        (&["evaluate", "--scenario", "paper-det-small", "--sensors", "0", "--policy", "optimal"], "history tree has up to"),
        (&["baseline", "optimal", "--scenario", "tiny", "--sensor", "7"], "no sensor 7"),
        (&["evaluate", "--scenario", "paper-det-small", "--sensors", "0,12"], "no sensor 12"),
        (&["evaluate", "--scenario", "paper-det-small", "--sensors", "0,0"], "sensor 0 appears twice"),
        (&["evaluate", "--scenario", "paper-det-small", "--sensors", "0,x"], "'x' is not a sensor id"),
        (&["evaluate", "--scenario", "paper-det-small", "--sensors", "0,1", "--policy", "fixed:up"], "fixed:up"),
        (&["evaluate", "--scenario", "paper-det-small", "--sensors", "0,1", "--policy", "cycle,cycle,cycle"], "3 policies given for 2 sensors"),
        (&["plan", "--scenario", "tiny", "--k", "1", "--device", "cuda", "--out", "/nonexistent/imas2-cli"], "--device cuda needs --backend torch"),
        (&["baseline", "ipg", "--scenario", "tiny", "--set", "0", "--device", "cuda"], "--device cuda needs --backend torch"),
        (&["run", "--scenario", "tiny", "--k", "1", "--device", "cuda", "--out", "/nonexistent/imas2-cli"], "--device cuda needs --backend torch"),
        (&["plan", "--scenario", "tiny", "--k", "1", "--teacher", "greedy", "--out", "/nonexistent/imas2-cli"], "[possible values: myopic, lookahead, lookahead:3, team]"),
        (&["evaluate", "--scenario", "tiny", "--sensors", "0", "--policy", "lookahead3"], "myopic, lookahead, lookahead:N or optimal"),
        (&["evaluate", "--scenario", "tiny", "--sensors", "0", "--policy", "lookahead:9"], "'lookahead:9': a lookahead's depth is a whole number from 2 to 4"),
        (&["distill", "--plan", "/nonexistent/imas2-cli", "--max-nodes", "0"], "--max-nodes 0: must be 1 to 255"),
        (&["distill", "--plan", "/nonexistent/imas2-cli", "--max-classes", "256"], "--max-classes 256: must be 1 to 255"),
        (&["distill", "--plan", "/nonexistent/imas2-cli", "--eval-samples", "1"], "--eval-samples 1: must be at least 2"),
        (&["golden", "--plan", "/nonexistent/imas2-cli", "--out", "/nonexistent/imas2-golden", "--episodes", "0"], "--episodes must be at least 1"),
    ];
    for (args, expected) in cases {
        let o = imas2(args);
        assert!(!o.status.success(), "{args:?}");
        assert!(stderr(&o).contains(expected), "{args:?}: {}", stderr(&o));
    }
    // Without the `torch` feature, the torch backend is refused with the way to get it.
    if !cfg!(feature = "torch") {
        let o = imas2(&["plan", "--scenario", "tiny", "--k", "1", "--backend", "torch", "--out", "/nonexistent/imas2-cli"]);
        assert!(!o.status.success());
        assert!(stderr(&o).contains("scripts/setup-libtorch.sh"), "{}", stderr(&o));
    }
}

#[test]
fn optimal_and_untrained_baselines() {
    // The optimum of a tiny sensor alone equals what `evaluate --exact` gives its policy, and is below every
    // other policy it lists.
    let o = imas2(&["baseline", "optimal", "--scenario", "tiny", "--sensor", "2", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let optimum = v["entropy_bits"].as_f64().unwrap();
    for other in v["others"].as_array().unwrap() {
        assert!(other[1].as_f64().unwrap() >= optimum - 1e-12, "{other}");
    }
    let e = imas2(&["evaluate", "--scenario", "tiny", "--sensors", "2", "--policy", "optimal", "--exact", "--samples", "10", "--json"]);
    let e: serde_json::Value = serde_json::from_slice(&e.stdout).unwrap();
    assert!((e["exact"]["entropy_bits"].as_f64().unwrap() - optimum).abs() < 1e-12);
    // The every-view bound of the same sensor, exactly, is below its optimum (by about 0.03 bits).
    let b = imas2(&["evaluate", "--scenario", "tiny", "--sensors", "2", "--policy", "every-view", "--exact", "--samples", "10", "--json"]);
    assert!(b.status.success(), "{}", stderr(&b));
    let b: serde_json::Value = serde_json::from_slice(&b.stdout).unwrap();
    assert!(b["exact"]["entropy_bits"].as_f64().unwrap() < optimum - 0.01, "bound {} against the optimum {optimum}", b["exact"]);

    // The static baseline's comparison: the best static assignment is its own reference.
    let o = imas2(&["baseline", "static", "--scenario", "paper-stoch-small", "--sensors", "2,4", "--samples", "300", "--eval-samples", "400", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let rows = v["rows"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["policy"].as_str().unwrap()).collect();
    assert_eq!(names, ["best static", "uniform", "cycle", "myopic", "lookahead", "pooled:lookahead", "every-view"]);
    assert_eq!(rows[0]["minus_static_bits"], 0.0);
    assert_eq!(rows[3]["minus_myopic_bits"], 0.0);
    assert_eq!(v["assignment"].as_array().unwrap().len(), 2);

    // A pooled team of one sensor is that sensor's own policy; a pooled policy is the whole set's.
    let entropy = |policy: &str| {
        let o = imas2(&["evaluate", "--scenario", "paper-stoch-small", "--sensors", "4", "--policy", policy, "--samples", "300", "--json"]);
        assert!(o.status.success(), "{}", stderr(&o));
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()["entropy_bits"].clone()
    };
    assert_eq!(entropy("pooled:lookahead"), entropy("lookahead"));
    let o = imas2(&["evaluate", "--scenario", "paper-stoch-small", "--sensors", "2,4", "--policy", "myopic,pooled:myopic"]);
    assert!(!o.status.success() && stderr(&o).contains("give it alone"), "{}", stderr(&o));
    let o = imas2(&["evaluate", "--scenario", "paper-stoch-small", "--sensors", "2,4", "--policy", "every-view,myopic"]);
    assert!(!o.status.success() && stderr(&o).contains("every-view is a bound for the whole set"), "{}", stderr(&o));
}

#[test]
fn generated_buildings_validate_and_follow_their_seed() {
    let gen = |seed: &str| imas2(&["scenario", "generate", "building", "--size", "60x45", "--sensors", "20", "--types", "3", "--horizon", "50", "--seed", seed]);
    let a = gen("4");
    assert!(a.status.success(), "{}", stderr(&a));
    assert_eq!(stdout(&a), stdout(&gen("4")), "the same seed, the same file");
    assert_ne!(stdout(&a), stdout(&gen("5")));
    let file = std::env::temp_dir().join(format!("imas2-building-{}.toml", std::process::id()));
    std::fs::write(&file, stdout(&a)).unwrap();
    let v = imas2(&["scenario", "validate", file.to_str().unwrap()]);
    assert!(v.status.success(), "{}", stderr(&v));
    let s = shared::scenario::Scenario::from_toml(&stdout(&a)).unwrap();
    assert_eq!((s.grid.width, s.grid.height, s.sensors.len(), s.types.len(), s.horizon), (60, 45, 20, 3, 50));
    // It plans: one round of a short training runs on it.
    let out = std::env::temp_dir().join(format!("imas2-building-plan-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let p = imas2(&["plan", "--scenario", file.to_str().unwrap(), "--candidates", "0-2", "--k", "1", "--iterations", "3", "--samples", "8", "--imitate-myopic", "2", "--eval-samples", "20", "--quiet", "--out", out.to_str().unwrap()]);
    assert!(p.status.success(), "{}", stderr(&p));
    // Its controller distils into a blob whose class table covers the sensor's views, not the grid, and the
    // runtime runs it.
    let d = imas2(&["distill", "--plan", out.to_str().unwrap(), "--max-nodes", "32", "--max-classes", "32", "--rollouts", "50", "--eval-samples", "50"]);
    assert!(d.status.success(), "{}", stderr(&d));
    let fidelity: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("fidelity.json")).unwrap()).unwrap();
    let blob = std::fs::read(out.join(fidelity["sensors"][0]["blob"].as_str().unwrap())).unwrap();
    let body = runtime::decode(&blob).unwrap();
    assert_eq!(body.classes.len(), shared::ViewAction::COUNT * shared::blob::symbols_per_view(body.view_radius));
    assert!(blob.len() <= 4096, "{} bytes", blob.len());
    let e = imas2(&["evaluate", "--plan", out.to_str().unwrap(), "--controllers", "fsc", "--samples", "20"]);
    assert!(e.status.success(), "{}", stderr(&e));
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_file(&file);
    let bad = imas2(&["scenario", "generate", "building", "--size", "100"]);
    assert!(!bad.status.success() && stderr(&bad).contains("WIDTHxHEIGHT"), "{}", stderr(&bad));
}

#[test]
fn evaluate_against_policy_pairs_two_policies_of_the_same_sensors() {
    let json = |args: &[&str]| -> serde_json::Value {
        let mut all = vec!["evaluate", "--scenario", "paper-det-small", "--sensors", "4,6", "--samples", "400", "--seed", "5", "--json"];
        all.extend_from_slice(args);
        let e = imas2(&all);
        assert!(e.status.success(), "{}", stderr(&e));
        serde_json::from_str(&stdout(&e)).unwrap()
    };
    let same = json(&["--policy", "myopic", "--against-policy", "myopic"]);
    assert_eq!((same["against"]["difference_bits"].as_f64(), same["against"]["difference_std_error"].as_f64()), (Some(0.0), Some(0.0)));
    assert_eq!(same["against"]["policies"], serde_json::json!(["myopic", "myopic"]));
    assert!(same["against"].get("plan").is_none());
    // Each side is its own evaluation on the shared episodes, and the difference is the mean of theirs.
    for (mine, theirs) in [("myopic", "cycle,fixed:NE"), ("uniform", "pooled:myopic")] {
        let r = json(&["--policy", mine, "--against-policy", theirs]);
        let (this, that) = (json(&["--policy", mine]), json(&["--policy", theirs]));
        assert_eq!((&r["entropy_bits"], &r["against"]["entropy_bits"]), (&this["entropy_bits"], &that["entropy_bits"]));
        let d = this["entropy_bits"].as_f64().unwrap() - that["entropy_bits"].as_f64().unwrap();
        assert!((r["against"]["difference_bits"].as_f64().unwrap() - d).abs() < 1e-12, "{mine} against {theirs}");
        let (paired, unpaired) = (r["against"]["difference_std_error"].as_f64().unwrap(), this["std_error"].as_f64().unwrap().hypot(that["std_error"].as_f64().unwrap()));
        assert!(paired > 0.0 && paired.is_finite() && paired != unpaired, "{mine} against {theirs}: {paired} (unpaired {unpaired})");
    }
    let text = imas2(&["evaluate", "--scenario", "paper-det-small", "--sensors", "4,6", "--policy", "myopic", "--against-policy", "cycle", "--samples", "50"]);
    assert!(text.status.success() && stdout(&text).contains("against cycle,cycle (sensors 4,6)"), "{}", stdout(&text));
    for (bad, says) in [(&["--against-policy", "fixed:UP"][..], "--against-policy: "), (&["--against-policy", "cycle,cycle,cycle"][..], "--against-policy: 3 policies given for 2 sensors")] {
        let mut args = vec!["evaluate", "--scenario", "paper-det-small", "--sensors", "4,6", "--samples", "10"];
        args.extend_from_slice(bad);
        let e = imas2(&args);
        assert!(!e.status.success() && stderr(&e).contains(says), "{}", stderr(&e));
    }
}

#[test]
fn evaluate_against_pairs_two_plans_on_the_same_episodes() {
    let dir = std::env::temp_dir().join(format!("imas2-against-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let plan = |name: &str, sensor: &str, scenario: &str| {
        let out = dir.join(name);
        let p = imas2(&["plan", "--scenario", scenario, "--candidates", sensor, "--k", "1", "--iterations", "3", "--samples", "8", "--imitate-myopic", "2", "--eval-samples", "20", "--quiet", "--out", out.to_str().unwrap()]);
        assert!(p.status.success(), "{}", stderr(&p));
        out
    };
    let (a, b, other) = (plan("a", "0", "tiny"), plan("b", "2", "tiny"), plan("c", "0", "paper-det-small"));
    let json = |against: &std::path::Path| -> serde_json::Value {
        let e = imas2(&["evaluate", "--plan", a.to_str().unwrap(), "--against", against.to_str().unwrap(), "--samples", "300", "--seed", "4", "--json"]);
        assert!(e.status.success(), "{}", stderr(&e));
        serde_json::from_str(&stdout(&e)).unwrap()
    };
    // Against itself, every episode's difference is zero: the two evaluations share their episodes.
    let same = json(&a);
    assert_eq!((same["against"]["difference_bits"].as_f64(), same["against"]["difference_std_error"].as_f64()), (Some(0.0), Some(0.0)));
    // Against another plan: its own evaluation on those episodes, and the mean of the differences.
    let r = json(&b);
    let alone = imas2(&["evaluate", "--plan", b.to_str().unwrap(), "--samples", "300", "--seed", "4", "--json"]);
    let alone: serde_json::Value = serde_json::from_str(&stdout(&alone)).unwrap();
    assert_eq!(r["against"]["entropy_bits"], alone["entropy_bits"]);
    let d = r["entropy_bits"].as_f64().unwrap() - alone["entropy_bits"].as_f64().unwrap();
    assert!((r["against"]["difference_bits"].as_f64().unwrap() - d).abs() < 1e-12);
    assert!(r["against"]["difference_std_error"].as_f64().unwrap() > 0.0);
    let foreign = imas2(&["evaluate", "--plan", a.to_str().unwrap(), "--against", other.to_str().unwrap(), "--samples", "10"]);
    assert!(!foreign.status.success() && stderr(&foreign).contains("is not --plan's"), "{}", stderr(&foreign));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Every command given a plan scores it on the plan's objective; `--objective` naming another is refused
/// with both named, unless `--objective-override` asks for it.
#[test]
fn commands_given_a_plan_take_its_objective() {
    let dir = temp_dir();
    let plan = |name: &str, objective: &str| {
        let out = dir.path().join(name);
        let p = imas2(&["plan", "--scenario", "tiny", "--candidates", "2", "--k", "1", "--objective", objective, "--iterations", "3", "--samples", "8", "--imitate-myopic", "2", "--eval-samples", "20", "--seed", "3", "--quiet", "--out", out.to_str().unwrap()]);
        assert!(p.status.success(), "{}", stderr(&p));
        out.to_str().unwrap().to_string()
    };
    let (trajectory, by_type) = (plan("trajectory", "trajectory"), plan("type", "type"));
    let t = trajectory.as_str();
    let plan_json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("trajectory/plan.json")).unwrap()).unwrap();
    assert_eq!(plan_json["objective"], "trajectory");
    assert_eq!(plan_json["comparison"]["objective"], "trajectory", "plan.json's comparison is scored on the plan's objective");
    let evaluate = ["evaluate", "--plan", t, "--samples", "50", "--seed", "2", "--json"];
    let static_ = ["baseline", "static", "--plan", t, "--samples", "20", "--eval-samples", "20", "--json"];
    let with = |base: &[&str], more: &[&str]| -> Vec<String> { base.iter().chain(more).map(|s| s.to_string()).collect() };
    let refused = "infers H(X_e|Y) (--objective trajectory); leave --objective out";
    // (arguments, the objective the JSON reports, or a part of the error).
    let table: Vec<(Vec<String>, Result<&str, &str>)> = vec![
        (with(&evaluate, &[]), Ok("trajectory")),
        (with(&evaluate, &["--objective", "trajectory"]), Ok("trajectory")),
        (with(&evaluate, &["--objective", "type"]), Err(refused)),
        (with(&evaluate, &["--objective", "type", "--objective-override"]), Ok("type")),
        (with(&evaluate, &["--exact"]), Ok("trajectory")),
        (with(&evaluate, &["--against", t]), Ok("trajectory")),
        (with(&evaluate, &["--against", &by_type]), Err("it infers H(Z|Y), --plan infers H(X_e|Y)")),
        (with(&evaluate, &["--objective-override"]), Err("--objective")),
        (with(&static_, &[]), Ok("trajectory")),
        (with(&static_, &["--objective", "trajectory"]), Ok("trajectory")),
        (with(&static_, &["--objective", "type"]), Err(refused)),
        (with(&static_, &["--objective", "type", "--objective-override"]), Ok("type")),
        (vec!["plan".into(), "--scenario".into(), "tiny".into(), "--candidates".into(), "2".into(), "--k".into(), "1".into(), "--iterations".into(), "3".into(), "--samples".into(), "8".into(), "--imitate-myopic".into(), "2".into(), "--eval-samples".into(), "20".into(), "--seed".into(), "3".into(), "--quiet".into(), "--json".into(), "--resume".into(), "--out".into(), t.into()], Ok("trajectory")),
    ];
    for (args, expected) in &table {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = imas2(&args);
        match expected {
            Ok(objective) => {
                assert!(o.status.success(), "{args:?}: {}", stderr(&o));
                let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
                assert_eq!(v["objective"], *objective, "{args:?}");
                if let Some(rows) = v["rows"].as_array() {
                    // The trained row too: on tiny a trajectory's entropy is above a bit, the type's below.
                    let trained = rows.iter().find(|r| r["policy"] == "trained").expect("the plan's own row");
                    assert_eq!(trained["entropy_bits"].as_f64().unwrap() > 1.0, *objective == "trajectory", "{args:?}: {trained}");
                }
            }
            Err(part) => assert!(!o.status.success() && stderr(&o).contains(part), "{args:?}: {}", stderr(&o)),
        }
    }
    // A resumed plan keeps its objective; another one is a different plan.
    let o = imas2(&["plan", "--scenario", "tiny", "--candidates", "2", "--k", "1", "--objective", "type", "--iterations", "3", "--samples", "8", "--imitate-myopic", "2", "--eval-samples", "20", "--seed", "3", "--quiet", "--resume", "--out", t]);
    assert!(!o.status.success() && stderr(&o).contains("objective"), "{}", stderr(&o));
}
