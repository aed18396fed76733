//! `imas2 plan --schedule halving`: the race's rules, its equality with the
//! full schedule where they must agree, determinism, and resuming mid-round.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::contents;

const ITERATIONS: usize = 60;

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("imas2-halving-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn plan(out: &Path, schedule: &str, extra: &[&str]) -> std::process::Child {
    let iterations = ITERATIONS.to_string();
    let args = [
        "plan", "--scenario", "paper-stoch-large", "--candidates", "all", "--iterations", &iterations, "--samples", "40",
        "--imitate-myopic", "10", "--eval-samples", "400", "--seed", "9", "--quiet", "--schedule", schedule, "--out",
    ];
    // Two rounds unless `extra` says otherwise.
    let k: &[&str] = if extra.contains(&"--k") { &[] } else { &["--k", "2"] };
    Command::new(env!("CARGO_BIN_EXE_imas2")).args(args).arg(out).args(k).args(extra).stdout(Stdio::null()).spawn().unwrap()
}

fn run(out: &Path, schedule: &str, extra: &[&str]) {
    assert!(plan(out, schedule, extra).wait().unwrap().success(), "plan --schedule {schedule} {extra:?} failed");
}

fn report(out: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(out.join("plan.json")).unwrap()).unwrap()
}

/// Kills the plan `child` as soon as `marker` appears.
fn kill_when(mut child: std::process::Child, marker: &Path) {
    let started = Instant::now();
    while !marker.exists() {
        assert!(started.elapsed() < Duration::from_secs(120), "{} did not appear", marker.display());
        assert!(child.try_wait().unwrap().is_none(), "the run ended before {} was seen", marker.display());
        std::thread::sleep(Duration::from_millis(1));
    }
    child.kill().unwrap();
    child.wait().unwrap();
}

/// The race's rules, checked on a halving plan's report.
fn check_rules(v: &serde_json::Value) {
    let n = ITERATIONS;
    for r in v["rounds"].as_array().unwrap() {
        let candidates = r["candidates"].as_array().unwrap();
        let finalists: Vec<&serde_json::Value> = candidates.iter().filter(|c| c.get("dropped").is_none()).collect();
        // 9 and 8 candidates: the best half at every cut leaves one.
        assert_eq!(finalists.len(), 1, "round {}", r["round"]);
        assert_eq!(finalists[0]["sensor"], r["chosen"]);
        assert_eq!(finalists[0]["iterations"].as_u64().unwrap() as usize, n, "the winner has had the full budget");
        let mut cut_sizes = std::collections::BTreeMap::new();
        for c in candidates {
            let iterations = c["iterations"].as_u64().unwrap() as usize;
            assert!(iterations <= n);
            for cut in c["cuts"].as_array().unwrap() {
                *cut_sizes.entry(cut["iteration"].as_u64().unwrap()).or_insert(0usize) += 1;
                assert!(cut["minus_leader_bits"].as_f64().unwrap() >= 0.0, "the leader has the lowest score: {cut}");
            }
            if let Some(why) = c.get("dropped") {
                let last = c["cuts"].as_array().unwrap().last().unwrap();
                assert_eq!(last["iteration"].as_u64().unwrap() as usize, iterations, "a dropped candidate stops at its last cut");
                let (d, se) = (last["minus_leader_bits"].as_f64().unwrap(), last["minus_leader_std_error"].as_f64().unwrap());
                let why = why.as_str().unwrap();
                assert!(if why.starts_with("clearly worse") { d > 2.0 * se } else { why.starts_with("not among the best") }, "{why}: {d} ± {se}");
            }
        }
        // Each cut keeps at most half of those it scored.
        let sizes: Vec<usize> = cut_sizes.values().copied().collect();
        assert_eq!(sizes[0], candidates.len());
        for w in sizes.windows(2) {
            assert!(w[1] <= w[0].div_ceil(2), "cut sizes {sizes:?}");
        }
    }
    let total: usize = v["rounds"].as_array().unwrap().iter().flat_map(|r| r["candidates"].as_array().unwrap()).map(|c| c["iterations"].as_u64().unwrap() as usize).sum();
    assert!(total * 100 <= (9 + 8) * n * 40, "{total} iterations against {} for the full schedule", (9 + 8) * n);

}

#[test]
fn halving_races_by_its_rules_agrees_with_full_and_resumes_mid_round() {
    let halving = dir("halving");
    run(&halving, "halving", &["--threads", "1"]);
    let v = report(&halving);
    let n = ITERATIONS;
    check_rules(&v);
    // A candidate starts a round from the same network under both schedules, and the race continues its
    // training: where the race picks full's winner, the weights and the curve are full's, byte for byte.
    let full = dir("full");
    run(&full, "full", &[]);
    let f = report(&full);
    let winner = v["rounds"][0]["chosen"].as_u64().unwrap();
    let weights = |d: &Path, round: usize, sensor: u64| std::fs::read(d.join(format!("checkpoints/round-{round}/sensor-{sensor}.safetensors"))).unwrap();
    assert_eq!(f["rounds"][0]["chosen"], winner, "the race picked another sensor than full in round 1");
    let same_rounds = (0..2).take_while(|&i| v["rounds"][i]["chosen"] == f["rounds"][i]["chosen"]).count();
    for round in 1..=same_rounds {
        let chosen = v["rounds"][round - 1]["chosen"].as_u64().unwrap();
        assert!(weights(&halving, round, chosen) == weights(&full, round, chosen), "round {round}'s winner trained differently under the two schedules");
    }
    if same_rounds == 2 {
        let policies = |d: &Path| contents(&d.join("policies"));
        assert!(policies(&halving) == policies(&full), "the same selection, other policies");
    }
    let curve = |d: &Path| -> Vec<String> {
        std::fs::read_to_string(d.join("training_curves.csv")).unwrap().lines().filter(|l| l.starts_with(&format!("1,{winner},"))).map(String::from).collect()
    };
    assert_eq!(curve(&halving).len(), n);
    assert_eq!(curve(&halving), curve(&full));

    // Warm starts: round 1 is halving's; later rounds start from the previous round's networks.
    let warm = dir("warm");
    run(&warm, "halving-warm", &[]);
    let w = report(&warm);
    check_rules(&w);
    let untimed = |round: &serde_json::Value| -> serde_json::Value {
        let mut r = round.clone();
        for c in r["candidates"].as_array_mut().unwrap() {
            c.as_object_mut().unwrap().remove("ms_per_iteration");
        }
        r
    };
    assert_eq!(untimed(&w["rounds"][0]), untimed(&v["rounds"][0]), "halving-warm's round 1 has nothing to warm-start from");
    let second = v["rounds"][1]["chosen"].as_u64().unwrap();
    if w["rounds"][1]["chosen"].as_u64() == Some(second) {
        assert!(weights(&warm, 2, second) != weights(&halving, 2, second), "the warm start changed nothing");
    }

    let threads = dir("two-threads");
    run(&threads, "halving", &["--threads", "2"]);
    assert!(contents(&threads) == contents(&halving), "thread count changed the halving plan");

    // Killed right after the first cut's decision: the resume retrains the survivors to that cut and goes on.
    let resumed = dir("resumed");
    kill_when(plan(&resumed, "halving", &[]), &resumed.join("checkpoints/round-1/cut-0.json"));
    assert!(!resumed.join("plan.json").exists());
    run(&resumed, "halving", &["--resume"]);
    assert!(contents(&resumed) == contents(&halving), "the resumed halving plan differs");

    // The report draws the races and says why each candidate left.
    let report = Command::new(env!("CARGO_BIN_EXE_imas2")).args(["report", "--dir"]).arg(&halving).output().unwrap();
    assert!(report.status.success(), "{}", String::from_utf8_lossy(&report.stderr));
    let html = std::fs::read_to_string(halving.join("report/index.html")).unwrap();
    let dropped = v["rounds"].as_array().unwrap().iter().flat_map(|r| r["candidates"].as_array().unwrap()).filter(|c| c.get("dropped").is_some()).count();
    assert!(html.contains("race.svg") && html.matches("behind sensor").count() == dropped, "the report lists {} of {dropped} departures", html.matches("behind sensor").count());
    assert!(std::fs::read_to_string(halving.join("report/race.svg")).unwrap().matches("round ").count() >= 2);
    let _ = std::fs::remove_dir_all(halving.join("report"));

    // A damaged decision is refused, naming its file.
    let cut = halving.join("checkpoints/round-1/cut-0.json");
    let text = std::fs::read_to_string(&cut).unwrap();
    std::fs::write(&cut, text.replacen("\"survivors\": [", "\"survivors\": [0, ", 1)).unwrap();
    std::fs::remove_file(halving.join("plan.json")).unwrap();
    let winner_json = halving.join(format!("checkpoints/round-1/sensor-{winner}.json"));
    std::fs::remove_file(&winner_json).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_imas2"))
        .args(["plan", "--scenario", "paper-stoch-large", "--candidates", "all", "--k", "2", "--iterations", &n.to_string(), "--samples", "40"])
        .args(["--imitate-myopic", "10", "--eval-samples", "400", "--seed", "9", "--quiet", "--schedule", "halving", "--resume", "--out"])
        .arg(&halving)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cut-0.json") && err.contains("checksum"), "{err}");
    for d in [halving, full, warm, threads, resumed] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// Each round's trained candidates and those lazy skipping left out, as (sensor, score at its first cut or
/// its end) and sensors.
fn trained_and_skipped(round: &serde_json::Value) -> (Vec<(u64, f64)>, Vec<u64>) {
    let trained = round["candidates"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            let first = c["cuts"].as_array().and_then(|cuts| cuts.first()).map_or(&c["entropy_bits"], |cut| &cut["entropy_bits"]);
            (c["sensor"].as_u64().unwrap(), first.as_f64().unwrap())
        })
        .collect();
    let skipped = round.get("skipped").map_or(Vec::new(), |s| s.as_array().unwrap().iter().map(|s| s["sensor"].as_u64().unwrap()).collect());
    (trained, skipped)
}

#[test]
fn lazy_skipping_skips_by_its_bounds_changes_nothing_with_a_wide_margin_and_resumes() {
    let extra = ["--k", "3", "--threads", "1"];
    let plain = dir("lazy-plain");
    run(&plain, "halving", &extra);
    // A margin no gain reaches skips nothing: the race is halving's.
    let wide = dir("lazy-wide");
    run(&wide, "halving", &[&extra[..], &["--lazy", "1000"]].concat());
    let (p, w) = (report(&plain), report(&wide));
    let untimed = |v: &serde_json::Value| -> serde_json::Value {
        let mut rounds = v["rounds"].clone();
        for r in rounds.as_array_mut().unwrap() {
            for c in r["candidates"].as_array_mut().unwrap() {
                c.as_object_mut().unwrap().remove("ms_per_iteration");
            }
        }
        rounds
    };
    assert_eq!(untimed(&p), untimed(&w), "a margin of 1000 bits changed the race");
    assert!(contents(&plain.join("policies")) == contents(&wide.join("policies")));

    // Margin 0: every skipped candidate's bound is its gain when last scored, below the best gain at the
    // cut, and no higher than any bounded candidate trained.
    let lazy = dir("lazy-zero");
    run(&lazy, "halving", &[&extra[..], &["--lazy", "0"]].concat());
    let v = report(&lazy);
    let rounds = v["rounds"].as_array().unwrap();
    let prior = v["prior_entropy_bits"].as_f64().unwrap();
    let base = |i: usize| if i == 0 { prior } else { rounds[i - 1]["entropy_bits"].as_f64().unwrap() };
    let mut last_gain: std::collections::BTreeMap<u64, (usize, f64)> = std::collections::BTreeMap::new();
    let mut skipped_any = 0;
    let mut remaining: Vec<u64> = (0..9).collect();
    for (i, r) in rounds.iter().enumerate() {
        let (trained, skipped) = trained_and_skipped(r);
        let mut all: Vec<u64> = trained.iter().map(|t| t.0).chain(skipped.iter().copied()).collect();
        all.sort();
        assert_eq!(all, remaining, "round {}: the trained and the skipped are the round's candidates", i + 1);
        if i == 0 {
            assert!(skipped.is_empty(), "round 1 has no bounds");
        }
        let bounded_trained: Vec<f64> = trained.iter().filter_map(|t| last_gain.get(&t.0).map(|g| g.1)).collect();
        for s in r.get("skipped").map_or(&Vec::new(), |s| s.as_array().unwrap()) {
            let sensor = s["sensor"].as_u64().unwrap();
            let bound = s["bound"]["gain_bits"].as_f64().unwrap();
            let (round, gain) = last_gain[&sensor];
            assert_eq!((s["bound"]["round"].as_u64().unwrap() as usize, bound), (round, gain), "sensor {sensor}'s bound is its gain when last scored");
            let leader = s["leader"].as_u64().unwrap();
            let leader_first = trained.iter().find(|t| t.0 == leader).expect("the leader was trained").1;
            let leader_gain = s["leader_gain_bits"].as_f64().unwrap();
            assert!((leader_gain - (base(i) - leader_first)).abs() < 1e-12, "the leader's gain is the round's base minus its score at the cut");
            assert!(bound < leader_gain, "sensor {sensor} skipped with a bound {bound} not below {leader_gain}");
            assert!(bounded_trained.iter().all(|&b| b >= bound), "sensor {sensor} skipped before a candidate with a lower bound was trained");
        }
        skipped_any += skipped.len();
        for t in &trained {
            last_gain.insert(t.0, (i + 1, base(i) - t.1));
        }
        remaining.retain(|&c| c != r["chosen"].as_u64().unwrap());
    }
    assert!(skipped_any > 0, "margin 0 skipped nothing here");
    let total = |v: &serde_json::Value| -> u64 { v["rounds"].as_array().unwrap().iter().flat_map(|r| r["candidates"].as_array().unwrap()).map(|c| c["iterations"].as_u64().unwrap()).sum() };
    assert!(total(&v) < total(&p), "skipping saved no iterations");
    let text = Command::new(env!("CARGO_BIN_EXE_imas2")).args(["report", "--dir"]).arg(&lazy).output().unwrap();
    assert!(text.status.success());
    assert_eq!(std::fs::read_to_string(lazy.join("report/index.html")).unwrap().matches("skipped: its gain").count(), skipped_any);
    let _ = std::fs::remove_dir_all(lazy.join("report"));

    // Killed after round 2's skipping was decided: the resume (on another thread count) gives the same plan.
    let resumed = dir("lazy-resumed");
    kill_when(plan(&resumed, "halving", &["--k", "3", "--lazy", "0", "--threads", "2"]), &resumed.join("checkpoints/round-2/skipped.json"));
    run(&resumed, "halving", &["--k", "3", "--lazy", "0", "--threads", "2", "--resume"]);
    assert!(contents(&resumed) == contents(&lazy), "the resumed lazy plan differs");

    // Only with a halving schedule, and a margin of bits.
    for (schedule, margin, says) in [("full", "0.01", "halving schedule"), ("halving", "-1", "at least 0")] {
        let out = Command::new(env!("CARGO_BIN_EXE_imas2"))
            .args(["plan", "--scenario", "paper-stoch-large", "--k", "2", "--schedule", schedule, "--lazy", margin, "--out"])
            .arg(dir("lazy-refused"))
            .output()
            .unwrap();
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--lazy") && err.contains(says), "{err}");
    }
    for d in [plain, wide, lazy, resumed] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// A shortlist trains only the candidates it keeps: every round lists each remaining candidate's
/// screening score, best first, and those trained are the best three; each of those trains as it
/// would without the shortlist; a plan killed in round 2's race resumes to the same plan; 0 is refused.
#[test]
fn a_shortlist_trains_only_its_best_screened_candidates_and_resumes() {
    let short = dir("shortlist");
    run(&short, "halving", &["--threads", "1", "--shortlist", "3"]);
    let v = report(&short);
    let sensor = |c: &serde_json::Value| c["sensor"].as_u64().unwrap();
    let mut remaining: Vec<u64> = (0..9).collect();
    for r in v["rounds"].as_array().unwrap() {
        let screening = r["screening"].as_array().unwrap();
        let mut screened: Vec<u64> = screening.iter().map(sensor).collect();
        screened.sort();
        assert_eq!(screened, remaining, "round {}: every remaining candidate is screened", r["round"]);
        let bits: Vec<f64> = screening.iter().map(|s| s["myopic_entropy_bits"].as_f64().unwrap()).collect();
        assert!(bits.windows(2).all(|w| w[0] <= w[1]), "best first: {bits:?}");
        assert!(screening.iter().enumerate().all(|(i, s)| s["shortlisted"].as_bool().unwrap() == (i < 3)));
        let mut trained: Vec<u64> = r["candidates"].as_array().unwrap().iter().map(sensor).collect();
        let mut best: Vec<u64> = screening[..3].iter().map(sensor).collect();
        trained.sort();
        best.sort();
        assert_eq!(trained, best, "round {}: the trained are the shortlist", r["round"]);
        remaining.retain(|&c| c != r["chosen"].as_u64().unwrap());
    }

    // Killed in round 2's race, resumed on another thread count: the same plan.
    let resumed = dir("shortlist-resumed");
    kill_when(plan(&resumed, "halving", &["--threads", "2", "--shortlist", "3"]), &resumed.join("checkpoints/round-2/cut-0.json"));
    run(&resumed, "halving", &["--threads", "2", "--shortlist", "3", "--resume"]);
    assert!(contents(&resumed) == contents(&short), "the resumed shortlist plan differs");

    // Under the full schedule a shortlisted candidate trains and scores as without the shortlist.
    let (plain, listed) = (dir("shortlist-full-plain"), dir("shortlist-full"));
    run(&plain, "full", &["--k", "1"]);
    run(&listed, "full", &["--k", "1", "--shortlist", "3"]);
    let scores = |out: &Path| -> Vec<(u64, f64)> { report(out)["rounds"][0]["candidates"].as_array().unwrap().iter().map(|c| (sensor(c), c["entropy_bits"].as_f64().unwrap())).collect() };
    let all = scores(&plain);
    let kept = scores(&listed);
    assert_eq!(kept.len(), 3);
    for c in &kept {
        assert!(all.contains(c), "sensor {} scored {} with the shortlist, not as without it", c.0, c.1);
    }

    let out = Command::new(env!("CARGO_BIN_EXE_imas2")).args(["plan", "--scenario", "paper-stoch-large", "--k", "2", "--shortlist", "0", "--out"]).arg(dir("shortlist-refused")).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--shortlist") && err.contains("at least 1"), "{err}");
    for d in [short, resumed, plain, listed] {
        let _ = std::fs::remove_dir_all(d);
    }
}
