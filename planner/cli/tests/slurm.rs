//! `imas2 plan --executor slurm` on a one-node cluster (`bash scripts/slurm-local.sh start`): the plan equals
//! the local plan; a cancelled task is retried; a task that fails every time stops the plan with the round, the
//! candidate and Slurm's reason, keeping the finished work; a coordinator killed mid-round resumes without
//! submitting again what was still running.
//!
//! Without a cluster that answers, each test says so on stderr and passes, unless `IMAS2_REQUIRE_SLURM` is set
//! (the README's test command sets it and starts the cluster first).

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

mod common;
use common::contents;

/// The cluster has two CPUs: one plan on it at a time.
static CLUSTER: Mutex<()> = Mutex::new(());

fn cluster() -> Option<std::sync::MutexGuard<'static, ()>> {
    let answers = Command::new("sinfo").args(["-h", "-o", "%T"]).output().is_ok_and(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).lines().any(|l| ["idle", "mixed", "allocated"].contains(&l.trim())));
    if !answers {
        assert!(std::env::var_os("IMAS2_REQUIRE_SLURM").is_none(), "IMAS2_REQUIRE_SLURM is set and no Slurm node answers: run `bash scripts/slurm-local.sh start`");
        eprintln!("no Slurm node answers (bash scripts/slurm-local.sh start): test not run");
        return None;
    }
    Some(CLUSTER.lock().unwrap_or_else(|p| p.into_inner()))
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("imas2-slurm-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A plan of `candidates` with `iterations` per training; `extra` follows.
fn plan(out: &Path, candidates: &str, k: &str, iterations: &str, extra: &[&str]) -> Command {
    // A halving race on paper-stoch-large keeps several candidates over several cuts.
    let scenario = if extra.contains(&"halving") { "paper-stoch-large" } else { "paper-det-small" };
    let mut c = Command::new(env!("CARGO_BIN_EXE_imas2"));
    c.args(["plan", "--scenario", scenario, "--candidates", candidates, "--k", k, "--iterations", iterations, "--samples", "20"]);
    c.args(["--imitate-myopic", "10", "--eval-samples", "200", "--seed", "5", "--quiet", "--out"]).arg(out).args(extra);
    c.stdout(Stdio::null()).stderr(Stdio::piped());
    c
}

/// The local plan of these arguments, made once for every test that compares with it.
fn local(candidates: &str, k: &str, iterations: &str, extra: &[&str]) -> Vec<(PathBuf, Vec<u8>)> {
    type Made = Vec<(String, Vec<(PathBuf, Vec<u8>)>)>;
    static MADE: Mutex<Made> = Mutex::new(Vec::new());
    let key = format!("{candidates} {k} {iterations} {extra:?}");
    let mut made = MADE.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(m) = made.iter().find(|m| m.0 == key) {
        return m.1.clone();
    }
    let out = dir(&format!("local-{candidates}-{k}-{iterations}-{}", extra.join("")));
    ok(run(plan(&out, candidates, k, iterations, extra)), "local plan");
    let files = contents(&out);
    std::fs::remove_dir_all(&out).unwrap();
    made.push((key, files.clone()));
    files
}

fn run(mut command: Command) -> Output {
    command.output().unwrap()
}

fn ok(output: Output, what: &str) {
    assert!(output.status.success(), "{what} failed: {}", String::from_utf8_lossy(&output.stderr));
}

const SLURM: [&str; 6] = ["--executor", "slurm", "--max-parallel", "2", "--poll-seconds", "0.2"];

fn squeue(out: &Path) -> Vec<(String, String)> {
    // Only this test's tasks: their command is the run directory's task.sh.
    let o = Command::new("squeue").args(["-h", "-r", "-o", "%i|%T|%o"]).output().unwrap();
    let dir = std::fs::canonicalize(out).unwrap_or(out.to_path_buf());
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter(|l| l.contains(&*dir.to_string_lossy()))
        .map(|l| {
            let f: Vec<&str> = l.split('|').collect();
            (f[0].to_string(), f[1].to_string())
        })
        .collect()
}

fn wait_for(what: &str, timeout: Duration, mut done: impl FnMut() -> bool) {
    let started = Instant::now();
    while !done() {
        assert!(started.elapsed() < timeout, "waited {timeout:?} for {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn submissions(out: &Path, round: usize) -> Vec<serde_json::Value> {
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join(format!("slurm/round-{round}/jobs.json"))).unwrap()).unwrap();
    v["submissions"].as_array().unwrap().clone()
}

#[test]
fn a_plan_on_slurm_equals_the_local_plan() {
    let Some(_cluster) = cluster() else { return };
    let slurm = dir("equal");
    ok(run(plan(&slurm, "0-4", "2", "40", &SLURM)), "slurm plan");
    let (a, b) = (local("0-4", "2", "40", &[]), contents(&slurm));
    assert!(a.iter().any(|f| f.0.starts_with("checkpoints/round-2")) && a.iter().any(|f| f.0.starts_with("policies")));
    assert_eq!(a.iter().map(|f| &f.0).collect::<Vec<_>>(), b.iter().map(|f| &f.0).collect::<Vec<_>>());
    for (x, y) in a.iter().zip(&b) {
        assert!(x.1 == y.1, "{} differs between the local plan and the plan on Slurm", x.0.display());
    }
    // One array per round, a task per remaining candidate, each with its log.
    for (round, n) in [(1, 5), (2, 4)] {
        let s = submissions(&slurm, round);
        assert_eq!(s.len(), 1, "round {round}: {s:?}");
        assert_eq!(s[0]["sensors"].as_array().unwrap().len(), n);
        let logs = std::fs::read_dir(slurm.join(format!("slurm/round-{round}/logs"))).unwrap().count();
        assert_eq!(logs, n);
    }
    std::fs::remove_dir_all(&slurm).unwrap();
}

#[test]
fn a_halving_race_on_slurm_equals_the_local_race() {
    let Some(_cluster) = cluster() else { return };
    for schedule in ["halving", "halving-warm"] {
        let slurm = dir(schedule);
        ok(run(plan(&slurm, "0-4", "2", "60", &[&SLURM[..], &["--schedule", schedule]].concat())), "halving plan on slurm");
        let (a, b) = (local("0-4", "2", "60", &["--schedule", schedule]), contents(&slurm));
        assert!(a.iter().any(|f| f.0.ends_with("cut-1.json")), "{schedule}: the race had fewer than two decided cuts");
        assert_eq!(a.iter().map(|f| &f.0).collect::<Vec<_>>(), b.iter().map(|f| &f.0).collect::<Vec<_>>());
        for (x, y) in a.iter().zip(&b) {
            assert!(x.1 == y.1, "{schedule}: {} differs between the local race and the race on Slurm", x.0.display());
        }
        // One array per scored slice, each going on from the slice before: a finalist has one slice result
        // per cut it was scored at, the last at the budget.
        let plan: serde_json::Value = serde_json::from_slice(&std::fs::read(slurm.join("plan.json")).unwrap()).unwrap();
        for round in plan["rounds"].as_array().unwrap() {
            let (r, chosen) = (round["round"].as_u64().unwrap(), round["chosen"].as_u64().unwrap());
            let slices = std::fs::read_dir(slurm.join(format!("slurm/round-{r}/race"))).unwrap().flatten().filter(|e| e.file_name().to_string_lossy().starts_with(&format!("sensor-{chosen}.cut-"))).count();
            let finalist = round["candidates"].as_array().unwrap().iter().find(|c| c["sensor"] == round["chosen"]).unwrap();
            assert_eq!(slices, finalist["cuts"].as_array().unwrap().len() + 1, "{schedule}, round {r}");
            assert!(slices >= 2, "{schedule}, round {r}: the winner was trained in one slice");
        }
        std::fs::remove_dir_all(&slurm).unwrap();
    }
}

#[test]
fn a_cancelled_task_is_submitted_again_and_the_plan_is_unchanged() {
    let Some(_cluster) = cluster() else { return };
    let slurm = dir("cancel");
    let child = plan(&slurm, "0-3", "1", "1500", &SLURM).spawn().unwrap();
    let mut cancelled = String::new();
    wait_for("a running task", Duration::from_secs(60), || {
        if let Some((id, _)) = squeue(&slurm).into_iter().find(|t| t.1 == "RUNNING") {
            cancelled = id;
            true
        } else {
            false
        }
    });
    assert!(Command::new("scancel").arg(&cancelled).status().unwrap().success());
    ok(child.wait_with_output().unwrap(), "slurm plan with a cancelled task");
    let events = std::fs::read_to_string(slurm.join("slurm/round-1/events.log")).unwrap();
    let sensor = cancelled.split('_').nth(1).unwrap();
    assert!(events.contains(&format!("sensor {sensor}: task {cancelled} (attempt 1 of 3) ended CANCELLED")) && events.contains("submitting it again"), "{events}");
    assert_eq!(submissions(&slurm, 1).len(), 2);
    assert!(local("0-3", "1", "1500", &[]) == contents(&slurm), "the plan with a cancelled task differs from the local plan");
    std::fs::remove_dir_all(&slurm).unwrap();
}

#[test]
fn a_task_that_always_fails_stops_the_plan_and_keeps_the_finished_work() {
    let Some(_cluster) = cluster() else { return };
    let slurm = dir("fail");
    // A directory where sensor 3's round-1 weights go: its task cannot write its checkpoint, every time.
    let blocked = slurm.join("checkpoints/round-1/sensor-3.safetensors");
    std::fs::create_dir_all(&blocked).unwrap();
    let output = run(plan(&slurm, "0-4", "2", "40", &[&SLURM[..], &["--retries", "1"]].concat()));
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    for part in ["round 1: candidate sensor 3 failed on Slurm 2 times", "attempt 2 of 2", "ended FAILED (reason NonZeroExitCode)", "exit code 1:0", "sensor-3.safetensors", "--resume"] {
        assert!(stderr.contains(part), "no {part:?} in: {stderr}");
    }
    for c in [0, 1, 2, 4] {
        assert!(slurm.join(format!("checkpoints/round-1/sensor-{c}.json")).exists(), "sensor {c}'s finished work was not kept");
    }
    assert!(!slurm.join("plan.json").exists());
    // Once the cause is gone, --resume trains only sensor 3 in round 1 and gives the local plan.
    std::fs::remove_dir(&blocked).unwrap();
    ok(run(plan(&slurm, "0-4", "2", "40", &[&SLURM[..], &["--resume"]].concat())), "resumed slurm plan");
    let round1 = submissions(&slurm, 1);
    assert_eq!(round1.last().unwrap()["sensors"], serde_json::json!([3]), "{round1:?}");
    assert!(local("0-4", "2", "40", &[]) == contents(&slurm), "the resumed plan differs from the local plan");
    std::fs::remove_dir_all(&slurm).unwrap();
}

#[test]
fn a_killed_coordinator_resumes_without_submitting_running_tasks_again() {
    let Some(_cluster) = cluster() else { return };
    let slurm = dir("kill");
    let mut child = plan(&slurm, "0-3", "1", "1500", &SLURM).spawn().unwrap();
    wait_for("a running task", Duration::from_secs(60), || squeue(&slurm).iter().any(|t| t.1 == "RUNNING"));
    child.kill().unwrap();
    child.wait().unwrap();
    // The tasks go on without their coordinator; the resumed one waits for them.
    assert!(!squeue(&slurm).is_empty(), "the tasks stopped with the coordinator");
    ok(run(plan(&slurm, "0-3", "1", "1500", &[&SLURM[..], &["--resume"]].concat())), "resumed slurm plan");
    assert_eq!(submissions(&slurm, 1).len(), 1, "a task still in the queue was submitted again");
    assert!(local("0-3", "1", "1500", &[]) == contents(&slurm), "the resumed plan differs from the local plan");
    std::fs::remove_dir_all(&slurm).unwrap();
}

#[test]
fn a_partition_slurm_refuses_is_reported_with_sbatch_s_words() {
    let Some(_cluster) = cluster() else { return };
    let out = dir("partition");
    let o = run(plan(&out, "0-4", "2", "10", &[&SLURM[..], &["--partition", "no-such-partition"]].concat()));
    assert!(!o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("round 1: submitting the array of sensors 0, 1, 2, 3, 4") && stderr.contains("--partition=no-such-partition") && stderr.contains("invalid partition"), "{stderr}");
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn a_task_that_cannot_see_the_run_directory_says_so() {
    let out = dir("unseen");
    let o = Command::new(env!("CARGO_BIN_EXE_imas2")).args(["plan-task", "--dir"]).arg(&out).args(["--round", "1", "--sensor", "3"]).output().unwrap();
    assert!(!o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("slurm/round-1/inputs.json is not there on node") && stderr.contains("a filesystem that the coordinator and every node see"), "{stderr}");
}

#[test]
fn slurm_options_without_the_slurm_executor_are_refused() {
    let out = dir("options");
    for (option, value) in [("--partition", "cpu"), ("--max-parallel", "2"), ("--sbatch-arg", "--time=1:00:00")] {
        let o = run(plan(&out, "0-4", "2", "10", &[option, value]));
        assert!(!o.status.success());
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(stderr.contains(&format!("{option} applies to --executor slurm only")), "{stderr}");
        assert!(!out.exists(), "a refused plan left {}", out.display());
    }
}
