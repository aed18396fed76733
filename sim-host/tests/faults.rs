//! Faults and bad input: a node killed mid-run, a corrupt blob, a node that
//! answers for the wrong step, stale shared memory from a crashed run.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A small distilled plan (paper-det-small, sensors 2, 4, 6), committed as a
/// fixture so that the simulator is tested without the planner: written by
/// `imas2 plan --scenario paper-det-small --candidates 2,4,6 --k 3 --iterations 30 --samples 30
/// --learning-rate 3e-3 --estimator baseline --imitate-myopic 0 --embedding 16 --hidden 16 --eval-samples 200 --seed 4`
/// and `imas2 distill --max-nodes 8 --max-classes 8`; only `plan.json`, `scenario.toml`, `blobs/` and
/// `manifest.json` (their digests only) kept.
fn plan_dir() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/plan-det-small"))
}

/// A copy of the fixture plan in a temporary directory, removed when dropped (also after a failed
/// assertion, so that runs do not pile copies up).
struct PlanCopy(tempfile::TempDir);

impl std::ops::Deref for PlanCopy {
    type Target = Path;
    fn deref(&self) -> &Path {
        self.0.path()
    }
}

fn copy_plan(name: &str) -> PlanCopy {
    let to = tempfile::Builder::new().prefix(&format!("imas2-faults-{name}-")).tempdir().unwrap();
    let status = Command::new("cp").arg("-r").arg(plan_dir().join(".")).arg(to.path()).status().unwrap();
    assert!(status.success());
    PlanCopy(to)
}

fn sim_host() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sim-host"));
    c.args(["--node-exe", env!("CARGO_BIN_EXE_sensor-node")]);
    c
}

/// The deadline is a minute: a dead node is found by its exit status, not by waiting out the deadline
/// (a notification to it does not fail, see `sim_host::service`).
#[test]
fn a_killed_node_is_a_fault_and_is_respawned_with_restart() {
    let dir = copy_plan("kill");
    let log = dir.join("episodes.jsonl");
    let mut child = sim_host()
        .args(["--plan", dir.to_str().unwrap(), "--episodes", "400", "--seed", "3", "--json", "--restart", "--deadline-ms", "60000", "--log", log.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // "node 1: sensor 4, pid 1234"
    let stderr = BufReader::new(child.stderr.take().unwrap());
    let mut pid = None;
    let mut lines = stderr.lines();
    for line in lines.by_ref() {
        let line = line.unwrap();
        if line.starts_with("node 1:") {
            pid = line.rsplit(' ').next().and_then(|p| p.parse::<u32>().ok());
            break;
        }
    }
    // Keep draining sim-host's stderr so it can never block on a full pipe.
    std::thread::spawn(move || for _ in lines {});
    let pid = pid.expect("sim-host names its nodes' pids");
    let started = Instant::now();
    while std::fs::read_to_string(&log).map(|s| s.lines().count()).unwrap_or(0) < 20 {
        assert!(started.elapsed() < Duration::from_secs(120), "no episodes logged");
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(Command::new("kill").args(["-9", &pid.to_string()]).status().unwrap().success());
    let killed_at = Instant::now();
    let out = child.wait_with_output().unwrap();
    assert!(killed_at.elapsed() < Duration::from_secs(30), "the run waited out the deadline for its dead node");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stdout));
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let faults = summary["faults"].as_array().unwrap();
    let kinds: Vec<&str> = faults.iter().filter(|f| f["node"] == 1).map(|f| f["kind"].as_str().unwrap()).collect();
    assert!(kinds.contains(&"exited"), "{kinds:?}");
    assert!(kinds.contains(&"restarted"), "{kinds:?}");
    assert!(faults.iter().all(|f| f["node"] == 1), "only the killed node faulted: {faults:?}");
    // No finished episode is lost, and the others carried on.
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&log).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 400);
    assert_eq!(summary["episodes"], 400);
    let killed = lines.iter().find(|l| !l["faults"].as_array().unwrap().is_empty()).expect("an episode records the fault");
    let sensor1 = &killed["sensors"][1]["observations"];
    assert!(sensor1.as_array().unwrap().iter().any(|o| o.is_null()), "the dead node's observations are missing, not invented");
    // After the restart the node is used again.
    let last = lines.last().unwrap();
    assert!(last["sensors"][1]["observations"].as_array().unwrap().iter().all(|o| !o.is_null()));
}

/// Starts a run, waits for 20 logged episodes, does `signal` to node 1, and
/// returns the finished run's exit status, summary and episode log.
fn signal_node_1_mid_run(name: &str, extra: &[&str], signal: impl FnOnce(u32)) -> (std::process::ExitStatus, serde_json::Value, Vec<serde_json::Value>, String) {
    let dir = copy_plan(name);
    let log = dir.join("episodes.jsonl");
    let mut child = sim_host()
        .args(["--plan", dir.to_str().unwrap(), "--episodes", "300", "--seed", "3", "--json", "--deadline-ms", "300", "--log", log.to_str().unwrap()])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let mut pid = None;
    for line in lines.by_ref() {
        let line = line.unwrap();
        if line.starts_with("node 1:") {
            pid = line.rsplit(' ').next().and_then(|p| p.parse::<u32>().ok());
            break;
        }
    }
    let rest = std::thread::spawn(move || lines.map_while(Result::ok).collect::<Vec<_>>().join("\n"));
    let started = Instant::now();
    while std::fs::read_to_string(&log).map(|s| s.lines().count()).unwrap_or(0) < 20 {
        assert!(started.elapsed() < Duration::from_secs(120), "no episodes logged");
        std::thread::sleep(Duration::from_millis(5));
    }
    signal(pid.expect("sim-host names its nodes' pids"));
    let out = child.wait_with_output().unwrap();
    let summary = serde_json::from_slice(&out.stdout).unwrap();
    let log = std::fs::read_to_string(&log).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    (out.status, summary, log, rest.join().unwrap())
}

#[test]
fn a_stopped_and_continued_node_carries_on() {
    let (status, summary, log, _) = signal_node_1_mid_run("stop-cont", &[], |pid| {
        assert!(Command::new("kill").args(["-STOP", &pid.to_string()]).status().unwrap().success());
        std::thread::sleep(Duration::from_millis(50));
        assert!(Command::new("kill").args(["-CONT", &pid.to_string()]).status().unwrap().success());
    });
    assert!(status.success(), "{summary}");
    let exited = summary["faults"].as_array().unwrap().iter().filter(|f| f["kind"] == "exited").count();
    assert_eq!(exited, 0, "no node exits after SIGSTOP and SIGCONT: {}", summary["faults"]);
    assert!(summary.get("lost").is_none());
    let last = log.last().unwrap();
    assert!(last["sensors"][1]["observations"].as_array().unwrap().iter().all(|o| !o.is_null()), "node 1 still answers at the end");
}

#[test]
fn a_run_that_lost_a_sensor_says_so_and_exits_3() {
    let (status, summary, log, stderr) = signal_node_1_mid_run("lost", &[], |pid| {
        assert!(Command::new("kill").args(["-9", &pid.to_string()]).status().unwrap().success());
    });
    assert_eq!(status.code(), Some(3), "{stderr}");
    assert_eq!(summary["lost"], serde_json::json!([6]), "{summary}");
    assert!(stderr.contains("sensors [6] were lost"), "{stderr}");
    assert_eq!(log.len(), 300, "every episode still ran and was logged");
}

#[test]
fn bad_arguments_and_an_unwritable_log_are_named() {
    let dir = plan_dir().to_str().unwrap();
    let cases: [(&[&str], &str); 3] = [
        (&["--plan", dir, "--episodes", "5", "--deadline-ms", "0"], "--deadline-ms must be at least 1"),
        (&["--plan", dir, "--episodes", "5", "--in-process", "--log", "/dev/full"], "/dev/full: No space left on device"),
        (&["--plan", dir, "--episodes", "5", "--in-process", "--json"], "writing to standard output"),
    ];
    for (args, expected) in cases {
        let mut c = sim_host();
        c.args(args);
        if args.contains(&"--json") {
            c.stdout(std::fs::File::create("/dev/full").unwrap());
        }
        let out = c.output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(expected) && !err.contains("panicked"), "{args:?}: {err}");
    }
}

#[test]
fn a_clean_run_leaves_no_file_behind() {
    let dir = copy_plan("clean");
    let out = sim_host().args(["--plan", dir.to_str().unwrap(), "--episodes", "5"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let host: u32 = stderr.lines().find_map(|l| l.strip_prefix("host pid ")).and_then(|p| p.trim().parse().ok()).expect("sim-host names its pid");
    assert_eq!(files_of(host), 0, "files of the finished run remain");
}

#[test]
fn a_corrupt_blob_is_reported_before_any_episode() {
    let dir = copy_plan("corrupt");
    let blobs: Vec<PathBuf> = std::fs::read_dir(dir.join("blobs")).unwrap().map(|e| e.unwrap().path()).collect();
    let victim = blobs.iter().find(|p| p.to_string_lossy().ends_with("sensor-4.fsc")).unwrap();
    let mut bytes = std::fs::read(victim).unwrap();
    bytes[12] ^= 0x40;
    std::fs::write(victim, &bytes).unwrap();
    let log = dir.join("episodes.jsonl");
    let out = sim_host().args(["--plan", dir.to_str().unwrap(), "--episodes", "5", "--log", log.to_str().unwrap()]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("sensor 4") && err.contains("CRC-32"), "{err}");
    assert_eq!(std::fs::read_to_string(&log).unwrap_or_default().lines().count(), 0, "no episode ran");
    // A blob of another sensor under this sensor's name.
    let dir = copy_plan("swapped");
    std::fs::copy(dir.join("blobs/sensor-2.fsc"), dir.join("blobs/sensor-4.fsc")).unwrap();
    let out = sim_host().args(["--plan", dir.to_str().unwrap(), "--episodes", "5"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("expected sensor 4"), "{err}");
}

#[test]
fn answers_for_the_wrong_step_are_faults_not_observations() {
    let dir = copy_plan("late");
    // A wrapper that makes node 2 answer with a wrong step number from step 5 on.
    let script = dir.join("node.sh");
    std::fs::write(
        &script,
        format!("#!/bin/sh\ncase \"$*\" in *\"--index 2 \"*) exec {} \"$@\" --answer-wrong-step-at 5;; esac\nexec {} \"$@\"\n", env!("CARGO_BIN_EXE_sensor-node"), env!("CARGO_BIN_EXE_sensor-node")),
    )
    .unwrap();
    Command::new("chmod").arg("+x").arg(&script).status().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_sim-host"))
        .args(["--plan", dir.to_str().unwrap(), "--episodes", "3", "--json", "--deadline-ms", "100", "--node-exe", script.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let faults = summary["faults"].as_array().unwrap();
    assert!(faults.iter().any(|f| f["node"] == 2 && f["kind"] == "wrong_step"), "{faults:?}");
    assert!(faults.iter().all(|f| f["node"] == 2), "{faults:?}");
}

#[test]
fn stale_shared_memory_of_dead_runs_is_removed() {
    let dir = std::env::temp_dir().join(format!("imas2-shm-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // pid 999999999 does not exist; our own pid does.
    let dead = dir.join("imas2_999999999_12_iox2_service_x");
    let alive = dir.join(format!("imas2_{}_12_iox2_service_y", std::process::id()));
    let other = dir.join("someone_else");
    for f in [&dead, &alive, &other] {
        std::fs::write(f, b"x").unwrap();
    }
    // Nested, as iceoryx2 keeps them: nodes/<id>/<prefix>….
    let nested = dir.join("nodes/553793337627390204973367");
    std::fs::create_dir_all(&nested).unwrap();
    let dead_nested = nested.join("imas2_999999999_12_871510341450262565507571913015.port_tag");
    std::fs::write(&dead_nested, b"x").unwrap();
    // Another run's node folder, created but not yet filled.
    let fresh = dir.join("nodes/553793337627390204973368");
    std::fs::create_dir_all(&fresh).unwrap();
    assert_eq!(sim_host::ipc::clean_stale(&dir), 2);
    assert!(fresh.exists(), "an empty folder this call did not empty stays");
    assert!(!dead.exists() && alive.exists() && other.exists());
    assert!(!dead_nested.exists() && !nested.exists(), "the emptied node directory is gone");
    assert!(dir.join("nodes").exists(), "top-level folders stay");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Placement changes timing only: pinned to one CPU or placed by the OS, the
/// nodes and their host compute the same run; a CPU that does not exist is
/// refused by name.
#[test]
fn placement_changes_no_result_and_bad_cpus_are_refused() {
    let dir = copy_plan("placement");
    let run = |extra: &[&str]| -> serde_json::Value {
        let out = sim_host().args(["--plan", dir.to_str().unwrap(), "--episodes", "60", "--seed", "5", "--json"]).args(extra).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let pinned = run(&[]);
    let spread = run(&["--cpu", "any"]);
    assert!(pinned["cpu"].is_u64(), "pinned by default: {}", pinned["cpu"]);
    assert!(spread["cpu"].is_null());
    for field in ["entropy_bits", "accuracy", "confusion", "faults"] {
        assert_eq!(pinned[field], spread[field], "{field}");
    }
    let out = sim_host().args(["--plan", dir.to_str().unwrap(), "--episodes", "5", "--cpu", "100000"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--cpu 100000"), "{}", String::from_utf8_lossy(&out.stderr));
}

/// A host killed with `kill -9` takes its nodes with it.
#[test]
fn nodes_end_when_their_host_is_killed() {
    let dir = copy_plan("host-killed");
    let mut child = sim_host().args(["--plan", dir.to_str().unwrap(), "--episodes", "1000000"]).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    let mut pids = Vec::new();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    for line in lines.by_ref() {
        let line = line.unwrap();
        if line.starts_with("node ") {
            pids.push(line.rsplit(' ').next().unwrap().parse::<u32>().unwrap());
            if pids.len() == 3 {
                break;
            }
        }
    }
    std::thread::spawn(move || for _ in lines {});
    let alive = |pid: u32| std::fs::read_to_string(format!("/proc/{pid}/stat")).map(|s| !s.rsplit(')').next().unwrap_or("").trim_start().starts_with('Z')).unwrap_or(false);
    assert!(pids.iter().all(|&p| alive(p)), "the nodes run");
    child.kill().unwrap();
    child.wait().unwrap();
    let started = Instant::now();
    while pids.iter().any(|&p| alive(p)) {
        assert!(started.elapsed() < Duration::from_secs(5), "nodes outlived their host: {:?}", pids.iter().filter(|&&p| alive(p)).collect::<Vec<_>>());
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Rewrites a blob of a plan copy with `edit` applied to its body: re-encoded, so CRC-valid.
fn rewrite_blob(dir: &Path, sensor: u32, edit: fn(&mut shared::blob::ControllerBody)) {
    let path = dir.join(format!("blobs/sensor-{sensor}.fsc"));
    let bytes = std::fs::read(&path).unwrap();
    let mut body = runtime::decode(&bytes).unwrap();
    edit(&mut body);
    std::fs::write(&path, shared::blob::encode(&body)).unwrap();
}

struct Refusal {
    name: &'static str,
    /// Tampers with a copy of the fixture plan.
    prepare: fn(&Path),
    /// Arguments after `--plan DIR`.
    args: &'static [&'static str],
    /// A substring of stderr.
    expected: &'static str,
}

const REFUSALS: &[Refusal] = &[
    Refusal { name: "a blob whose cell is not the sensor's", prepare: |d| rewrite_blob(d, 4, |b| b.pose.cell_x ^= 1), args: &[], expected: "blob of sensor 4: the blob's cell is [" },
    Refusal {
        name: "a blob whose heading is i32::MAX",
        prepare: |d| rewrite_blob(d, 4, |b| b.pose.heading_mrad = i32::MAX),
        args: &[],
        expected: "blob of sensor 4: the blob's heading_mrad is 2147483647, the scenario's sensor 4 has 0",
    },
    Refusal { name: "a blob for a larger grid", prepare: |d| rewrite_blob(d, 6, |b| b.pose.grid_width += 1), args: &[], expected: "blob of sensor 6: the blob's grid is 11 × 10" },
    Refusal {
        name: "a blob of view radius 0",
        prepare: |d| {
            rewrite_blob(d, 2, |b| {
                b.view_radius = 0;
                b.classes = &b.classes[..shared::ViewAction::COUNT * shared::blob::symbols_per_view(0)];
            })
        },
        args: &[],
        expected: "blob of sensor 2: the blob's view_radius is 0",
    },
    Refusal {
        name: "a valid blob that is not the one distilled",
        prepare: |d| rewrite_blob(d, 4, |b| b.initial_node = (b.initial_node + 1) % b.node_count),
        args: &[],
        expected: "sensor-4.fsc: its SHA-256 is",
    },
    Refusal {
        name: "scenario.toml edited",
        prepare: |d| {
            let mut text = std::fs::read_to_string(d.join("scenario.toml")).unwrap();
            text.push_str("# edited\n");
            std::fs::write(d.join("scenario.toml"), text).unwrap();
        },
        args: &[],
        expected: "scenario.toml: its SHA-256 is",
    },
    Refusal {
        name: "plan.json's selection edited",
        prepare: |d| {
            let path = d.join("plan.json");
            let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
            v["selected"] = serde_json::json!([7, 9]);
            std::fs::write(&path, serde_json::to_vec(&v).unwrap()).unwrap();
        },
        args: &[],
        expected: "plan.json: selected: [7, 9] are not the sensors whose policies the plan wrote",
    },
    Refusal { name: "--episodes u64::MAX in process", prepare: |_| {}, args: &["--episodes", "18446744073709551615"], expected: "18446744073709551615 is not in 1..=100000000" },
    Refusal { name: "--lost-after 0", prepare: |_| {}, args: &["--lost-after", "0"], expected: "0 is not in 1..=1000000" },
];

#[test]
fn tampered_plans_and_unbounded_arguments_are_refused_by_name() {
    let mut failures = Vec::new();
    for case in REFUSALS {
        let dir = copy_plan("refusal");
        (case.prepare)(&dir);
        let episodes: &[&str] = if case.args.contains(&"--episodes") { &[] } else { &["--episodes", "3"] };
        let out = sim_host().args(["--plan", dir.to_str().unwrap(), "--in-process"]).args(episodes).args(case.args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        eprintln!("{}: {}", case.name, err.trim());
        if out.status.success() || !err.contains(case.expected) || err.contains("panicked") {
            failures.push(format!("{}: exit {:?}, stderr {err:?}", case.name, out.status.code()));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The number of files of the run whose host had process id `pid`, anywhere under iceoryx2's directories.
fn files_of(pid: u32) -> usize {
    let stem = format!("{}{pid}_", sim_host::ipc::PREFIX_STEM);
    let (mut n, mut stack) = (0, sim_host::ipc::resource_dirs());
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                stack.push(e.path());
            } else if e.file_name().to_string_lossy().starts_with(&stem) {
                n += 1;
            }
        }
    }
    n
}

fn wait_for_lines(log: &Path, n: usize) {
    let started = Instant::now();
    while std::fs::read_to_string(log).map(|s| s.lines().count()).unwrap_or(0) < n {
        assert!(started.elapsed() < Duration::from_secs(120), "no episodes logged");
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn sigterm_ends_the_run_with_a_summary_of_the_finished_episodes() {
    let dir = copy_plan("sigterm");
    let log = dir.join("episodes.jsonl");
    let child = sim_host().args(["--plan", dir.to_str().unwrap(), "--episodes", "1000000", "--json", "--log", log.to_str().unwrap()]).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    wait_for_lines(&log, 20);
    assert!(Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap().success());
    let host = child.id();
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(143), "{stderr}");
    assert!(stderr.contains("SIGTERM ended the run after"), "{stderr}");
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("no summary ({e}): {stderr}"));
    let logged = std::fs::read_to_string(&log).unwrap().lines().count();
    assert!(logged >= 20 && summary["episodes"] == logged, "the summary counts the {logged} logged episodes: {}", summary["episodes"]);
    assert_eq!(files_of(host), 0, "the run's shared memory is removed");
}

#[test]
fn a_stopped_node_is_declared_lost_and_the_run_goes_on() {
    let started = Instant::now();
    let (status, summary, log, stderr) = signal_node_1_mid_run("lost-after", &["--lost-after", "3"], |pid| {
        assert!(Command::new("kill").args(["-STOP", &pid.to_string()]).status().unwrap().success());
    });
    assert!(started.elapsed() < Duration::from_secs(60), "the run crawled on at a deadline per step");
    assert_eq!(status.code(), Some(3), "{stderr}");
    assert_eq!(summary["lost"], serde_json::json!([6]), "{summary}");
    let faults = summary["faults"].as_array().unwrap();
    assert!(faults.iter().any(|f| f["kind"] == "exited" && f["detail"].as_str().unwrap().contains("3 consecutive deadlines (--lost-after)")), "{faults:?}");
    assert_eq!(faults.iter().filter(|f| f["kind"] == "timeout").count(), 2, "two deadlines missed before the third declared it lost: {faults:?}");
    assert_eq!(log.len(), 300);
}

#[test]
fn a_second_run_on_the_same_log_is_refused_naming_the_first() {
    let dir = copy_plan("one-log");
    let log = dir.join("episodes.jsonl");
    let mut first = sim_host().args(["--plan", dir.to_str().unwrap(), "--episodes", "1000000", "--log", log.to_str().unwrap()]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    wait_for_lines(&log, 5);
    let second = sim_host().args(["--plan", dir.to_str().unwrap(), "--episodes", "5", "--in-process", "--log", log.to_str().unwrap()]).output().unwrap();
    let first_pid = first.id();
    first.kill().unwrap();
    first.wait().unwrap();
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(!second.status.success(), "{err}");
    assert!(err.contains("episodes.jsonl: process") && err.contains(&first_pid.to_string()) && err.contains("is writing to it"), "{err}");
    // The first run's lines are whole JSON.
    for line in std::fs::read_to_string(&log).unwrap().lines() {
        if serde_json::from_str::<serde_json::Value>(line).is_err() {
            // Only the line being written when the first run was killed may be cut short.
            assert!(!line.ends_with('}'), "an invalid line: {line}");
        }
    }
}

#[test]
fn a_closed_standard_output_is_an_error() {
    let out = Command::new("sh")
        .args(["-c", "exec \"$0\" --plan \"$1\" --episodes 3 --in-process --json >&-", env!("CARGO_BIN_EXE_sim-host"), plan_dir().to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("standard output is closed"), "{err}");
}
