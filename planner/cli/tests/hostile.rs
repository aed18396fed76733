//! Hostile input, as a table: each case prepares what a careless or hostile
//! user would hand `imas2`, runs it, and names the error class it must get —
//! a non-zero exit and a message naming the file or argument, never a panic.
//! Extend the table: one row per case.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;

fn imas2() -> Command {
    Command::new(env!("CARGO_BIN_EXE_imas2"))
}

/// Where this binary's cases work: under the build's directory for test files, emptied once per run
/// (the cases share a finished plan, so no one case can remove it).
fn root() -> &'static Path {
    static ROOT: OnceLock<PathBuf> = OnceLock::new();
    ROOT.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("hostile");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    })
}

fn scratch(name: &str) -> PathBuf {
    let dir = root().join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const PLAN: [&str; 16] = ["plan", "--scenario", "tiny", "--candidates", "0,2", "--k", "1", "--iterations", "3", "--samples", "4", "--eval-samples", "20", "--imitate-myopic", "2", "--quiet"];

/// A finished small plan, made once; cases tamper with copies.
fn finished_plan() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = scratch("plan").join("p");
        let o = imas2().args(PLAN).arg("--out").arg(&dir).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        dir
    })
}

/// A copy of the finished plan, and the `--resume` command that must read it back.
fn resume_copy(name: &str) -> (PathBuf, Command) {
    let dir = scratch(name).join("p");
    assert!(Command::new("cp").arg("-r").arg(finished_plan()).arg(&dir).status().unwrap().success());
    let mut c = imas2();
    c.args(PLAN).arg("--out").arg(&dir).arg("--resume");
    (dir, c)
}

/// The finished plan distilled (small controllers), made once; cases tamper with copies.
fn distilled_plan() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = scratch("distilled").join("p");
        assert!(Command::new("cp").arg("-r").arg(finished_plan()).arg(&dir).status().unwrap().success());
        distill(&dir, "4");
        dir
    })
}

fn distill(dir: &Path, nodes: &str) {
    let o = imas2().args(["distill", "--max-nodes", nodes, "--max-classes", "4", "--rollouts", "100", "--eval-samples", "40", "--plan"]).arg(dir).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// A copy of `from` under the scratch directory `name`.
fn copy_of(from: &Path, name: &str) -> PathBuf {
    let dir = scratch(name).join("p");
    assert!(Command::new("cp").arg("-r").arg(from).arg(&dir).status().unwrap().success());
    dir
}

/// The plan's selected sensor (the plans here select one).
fn selected(dir: &Path) -> u64 {
    let plan: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("plan.json")).unwrap()).unwrap();
    plan["selected"][0].as_u64().unwrap()
}

/// A copy of the distilled plan whose selected policy has one weight set to 1e30.
fn with_edited_policy(name: &str) -> PathBuf {
    let dir = copy_of(distilled_plan(), name);
    let path = dir.join(format!("policies/sensor-{}.safetensors", selected(&dir)));
    let mut bytes = std::fs::read(&path).unwrap();
    let n = bytes.len();
    bytes[n - 4..].copy_from_slice(&1e30f32.to_le_bytes());
    std::fs::write(&path, bytes).unwrap();
    dir
}

/// A copy of the distilled plan whose blob is another valid distillation of the same policy (other
/// settings): CRC-valid, for the right sensor and scenario, but not the blob `distill` recorded.
fn with_swapped_blob(name: &str) -> PathBuf {
    let dir = copy_of(distilled_plan(), name);
    let other = copy_of(finished_plan(), &format!("{name}-other"));
    distill(&other, "2");
    let blob = format!("blobs/sensor-{}.fsc", selected(&dir));
    assert!(std::fs::read(other.join(&blob)).unwrap() != std::fs::read(dir.join(&blob)).unwrap(), "the two distillations differ");
    std::fs::copy(other.join(&blob), dir.join(&blob)).unwrap();
    dir
}

/// A copy of the distilled plan with `plan.json` edited by `edit`.
fn with_edited_plan_json(name: &str, edit: fn(&mut serde_json::Value)) -> PathBuf {
    let dir = copy_of(distilled_plan(), name);
    let path = dir.join("plan.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(&path, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    dir
}

fn evaluate_plan(dir: &Path) -> Command {
    let mut c = imas2();
    c.args(["evaluate", "--samples", "20", "--plan"]).arg(dir);
    c
}

fn report(dir: &Path) -> Command {
    let mut c = imas2();
    c.args(["report", "--dir"]).arg(dir);
    c
}

/// `scenario validate` of the tiny scenario with `from` replaced by `to`.
fn validate_tiny_with(name: &str, from: &str, to: &str) -> Command {
    let text = String::from_utf8(imas2().args(["scenario", "export", "tiny"]).output().unwrap().stdout).unwrap();
    assert!(text.contains(from), "{from}");
    let path = scratch(name).join("s.toml");
    std::fs::write(&path, text.replace(from, to)).unwrap();
    let mut c = imas2();
    c.args(["scenario", "validate"]).arg(path);
    c
}

struct Case {
    name: &'static str,
    /// Builds the command to run.
    run: fn() -> Command,
    /// A substring of its stderr.
    expected: &'static str,
}

const CASES: &[Case] = &[
    Case {
        name: "imitation smoothing outside [0, 1]",
        run: || {
            let mut c = imas2();
            c.args(["plan", "--scenario", "tiny", "--k", "1", "--imitation-smoothing", "1.5", "--out"]).arg(scratch("smooth").join("out"));
            c
        },
        expected: "--imitation-smoothing: 1.5 is not a share between 0 and 1",
    },
    Case {
        name: "imitation learning rate not positive",
        run: || {
            let mut c = imas2();
            c.args(["plan", "--scenario", "tiny", "--k", "1", "--imitation-learning-rate", "0", "--out"]).arg(scratch("ilr").join("out"));
            c
        },
        expected: "--imitation-learning-rate: 0 is not a positive number",
    },
    Case {
        name: "hidden width 0",
        run: || {
            let mut c = imas2();
            c.args(["plan", "--scenario", "tiny", "--k", "1", "--hidden", "0", "--out"]).arg(scratch("h0").join("out"));
            c
        },
        expected: "--hidden and --embedding must be at least 1",
    },
    Case {
        name: "embedding width 0",
        run: || {
            let mut c = imas2();
            c.args(["plan", "--scenario", "tiny", "--k", "1", "--embedding", "0", "--out"]).arg(scratch("e0").join("out"));
            c
        },
        expected: "--hidden and --embedding must be at least 1",
    },
    Case {
        name: "stdout is a full disk",
        run: || {
            let mut c = imas2();
            c.args(["scenario", "list"]).stdout(File::create("/dev/full").unwrap());
            c
        },
        expected: "writing to standard output",
    },
    Case {
        name: "plan --json to a full disk",
        run: || {
            let (_, mut c) = resume_copy("json-full");
            c.arg("--json").stdout(File::create("/dev/full").unwrap());
            c
        },
        expected: "writing to standard output",
    },
    Case {
        name: "a FIFO named like a blob",
        run: || {
            let fifo = scratch("fifo").join("sensor-4.fsc");
            assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
            let mut c = imas2();
            c.arg("inspect").arg(fifo);
            c
        },
        expected: "not a regular file",
    },
    Case {
        name: "a blob that is /dev/zero",
        run: || {
            let link = scratch("zero").join("sensor-4.fsc");
            std::os::unix::fs::symlink("/dev/zero", &link).unwrap();
            let mut c = imas2();
            c.args(["export-graph"]).arg(link);
            c
        },
        expected: "not a regular file",
    },
    Case {
        name: "a scenario that is a FIFO",
        run: || {
            let fifo = scratch("fifo-scenario").join("site.toml");
            assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
            let mut c = imas2();
            c.args(["evaluate", "--sensors", "0", "--scenario"]).arg(fifo);
            c
        },
        expected: "not a regular file",
    },
    Case {
        name: "a checkpoint copied over another sensor's",
        run: || {
            let (dir, c) = resume_copy("swapped");
            let round = dir.join("checkpoints/round-1");
            for ext in ["json", "safetensors"] {
                std::fs::copy(round.join(format!("sensor-2.{ext}")), round.join(format!("sensor-0.{ext}"))).unwrap();
            }
            c
        },
        expected: "is not the record of sensor 0",
    },
    Case {
        name: "a checkpoint with an edited score",
        run: || {
            let (dir, c) = resume_copy("edited");
            let path = dir.join("checkpoints/round-1/sensor-0.json");
            let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
            v["score"]["entropy_bits"] = serde_json::json!(0.0001);
            std::fs::write(&path, serde_json::to_vec(&v).unwrap()).unwrap();
            c
        },
        expected: "checksum does not match",
    },
    Case {
        name: "two flipped bytes in a checkpoint's weights",
        run: || {
            let (dir, c) = resume_copy("flipped");
            let path = dir.join("checkpoints/round-1/sensor-2.safetensors");
            let mut bytes = std::fs::read(&path).unwrap();
            let n = bytes.len();
            bytes[n - 10] ^= 0x40;
            bytes[n - 30] ^= 0x01;
            std::fs::write(&path, bytes).unwrap();
            c
        },
        expected: "checksum does not match",
    },
    Case {
        name: "start weights whose sum overflows",
        run: || {
            let text = String::from_utf8(imas2().args(["scenario", "export", "tiny"]).output().unwrap().stdout).unwrap();
            let text = text.replace("weight = 2.0", "weight = 1e308").replace("weight = 1.0", "weight = 1e308");
            let path = scratch("huge-weights").join("s.toml");
            std::fs::write(&path, text).unwrap();
            let mut c = imas2();
            c.args(["scenario", "validate"]).arg(path);
            c
        },
        expected: "start.cells[1].weight",
    },
    Case {
        name: "--resume with another setting",
        run: || {
            let (_, mut c) = resume_copy("other-setting");
            c.args(["--learning-rate", "0.5"]);
            c
        },
        expected: "train.learning_rate was 0.0010000000474974513, now 0.5",
    },
    Case {
        name: "--out names a file",
        run: || {
            let file = scratch("out-file").join("plan");
            std::fs::write(&file, "").unwrap();
            let mut c = imas2();
            c.args(["plan", "--scenario", "tiny", "--k", "1", "--out"]).arg(file);
            c
        },
        expected: "a file of that name exists",
    },
    // Tampered artefacts: every stage checks what it reads against the digests in manifest.json.
    Case { name: "a policy's weight set to 1e30, evaluated", run: || evaluate_plan(&with_edited_policy("policy-eval")), expected: ".safetensors: its SHA-256 is" },
    Case {
        name: "a policy's weight set to 1e30, distilled",
        run: || {
            let mut c = imas2();
            c.args(["distill", "--plan"]).arg(with_edited_policy("policy-distill"));
            c
        },
        expected: ".safetensors: its SHA-256 is",
    },
    Case {
        name: "a blob swapped for another valid one, evaluated",
        run: || {
            let mut c = evaluate_plan(&with_swapped_blob("blob-eval"));
            c.args(["--controllers", "fsc"]);
            c
        },
        expected: ".fsc: its SHA-256 is",
    },
    Case { name: "a blob swapped for another valid one, reported", run: || report(&with_swapped_blob("blob-report")), expected: ".fsc: its SHA-256 is" },
    Case {
        name: "a blob swapped for another valid one, golden vectors",
        run: || {
            let dir = with_swapped_blob("blob-golden");
            let mut c = imas2();
            c.args(["golden", "--plan"]).arg(&dir).arg("--out").arg(dir.join("golden"));
            c
        },
        expected: ".fsc: its SHA-256 is",
    },
    Case {
        name: "--resume without config.json",
        run: || {
            let (dir, mut c) = resume_copy("no-config");
            std::fs::remove_file(dir.join("config.json")).unwrap();
            c.args(["--seed", "5"]);
            c
        },
        expected: "config.json is missing, but the directory holds a plan's files",
    },
    Case {
        name: "--resume after config.json was edited to the new seed",
        run: || {
            let (dir, mut c) = resume_copy("edited-config");
            let path = dir.join("config.json");
            let text = std::fs::read_to_string(&path).unwrap().replace("\"seed\": 0", "\"seed\": 5");
            std::fs::write(&path, text).unwrap();
            c.args(["--seed", "5"]);
            c
        },
        expected: "config.json: its SHA-256 is",
    },
    Case {
        name: "a hand-written simulation.json",
        run: || {
            let dir = copy_of(distilled_plan(), "fake-simulation");
            let summary = serde_json::json!({"mode": "in-process", "episodes": 1, "sensors": [selected(&dir)], "entropy_bits": 0.0, "std_error": 0.0, "accuracy": 1.0,
                "confusion": [[1, 0], [0, 0]], "faults": [], "latency": {"p50_us": 0.0, "p90_us": 0.0, "p99_us": 0.0}, "episodes_per_second": 1.0, "cpu": null});
            std::fs::write(dir.join("simulation.json"), serde_json::to_vec(&summary).unwrap()).unwrap();
            report(&dir)
        },
        expected: "simulation.json: not recorded in manifest.json",
    },
    Case {
        name: "a baseline's result edited",
        run: || {
            let dir = copy_of(distilled_plan(), "baseline-edited");
            let out = dir.join("baselines/fixed");
            let o = imas2()
                .args(["baseline", "ipg", "--scenario", "tiny", "--set", "0", "--iterations", "2", "--samples", "4", "--eval-samples", "20", "--imitate-myopic", "0", "--estimator", "baseline", "--quiet", "--out"])
                .arg(&out)
                .output()
                .unwrap();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            let path = out.join("baseline.json");
            let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
            v["evaluation"]["entropy_bits"] = serde_json::json!(0.0001);
            std::fs::write(&path, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
            report(&dir)
        },
        expected: "baseline.json: its SHA-256 is",
    },
    // plan.json is checked for consistency.
    Case {
        name: "plan.json's selection edited, evaluated",
        run: || evaluate_plan(&with_edited_plan_json("selected-eval", |v| v["selected"] = serde_json::json!([7, 9]))),
        expected: "plan.json: selected: [7, 9] are not the sensors whose policies the plan wrote",
    },
    Case {
        name: "plan.json's selection edited, reported",
        run: || report(&with_edited_plan_json("selected-report", |v| v["selected"] = serde_json::json!([7, 9]))),
        expected: "plan.json: selected: [7, 9] are not the sensors whose policies the plan wrote",
    },
    Case {
        name: "plan.json selecting a sensor the scenario lacks",
        run: || {
            report(&with_edited_plan_json("selected-missing", |v| {
                v["selected"] = serde_json::json!([7]);
                v["policies"] = serde_json::json!([{"sensor": 7, "weights": "policies/sensor-7.safetensors"}]);
            }))
        },
        expected: "plan.json: selected: sensor 7 is not a sensor of the plan's scenario",
    },
    Case {
        name: "plan.json's policy path pointing elsewhere",
        run: || evaluate_plan(&with_edited_plan_json("policy-path", |v| v["policies"][0]["weights"] = serde_json::json!("../../../etc/passwd"))),
        expected: "weights are '../../../etc/passwd'",
    },
    // One writer per run directory.
    Case {
        name: "a report while another process writes the directory",
        run: || {
            let dir = copy_of(distilled_plan(), "locked");
            let holder = File::open(&dir).unwrap();
            holder.try_lock().unwrap();
            // Held until this test process ends.
            std::mem::forget(holder);
            report(&dir)
        },
        expected: "is writing to it",
    },
    Case {
        name: "a --resume while another process writes the directory",
        run: || {
            let (dir, c) = resume_copy("locked-resume");
            let holder = File::open(&dir).unwrap();
            holder.try_lock().unwrap();
            std::mem::forget(holder);
            c
        },
        expected: "is writing to it",
    },
    // Bounds, refused before any work.
    Case {
        name: "--threads 100000",
        run: || {
            let mut c = imas2();
            c.args(["plan", "--scenario", "tiny", "--k", "1", "--threads", "100000", "--out"]).arg(scratch("threads").join("out"));
            c
        },
        expected: "100000 is not in 1..=1024",
    },
    Case {
        name: "--iterations u64::MAX",
        run: || {
            let mut c = imas2();
            c.args(["plan", "--scenario", "tiny", "--k", "1", "--iterations", "18446744073709551615", "--out"]).arg(scratch("iterations").join("out"));
            c
        },
        expected: "18446744073709551615 is not in 0..=10000000",
    },
    Case {
        name: "--hidden 100000000",
        run: || {
            let mut c = imas2();
            c.args(["plan", "--scenario", "tiny", "--k", "1", "--hidden", "100000000", "--out"]).arg(scratch("hidden").join("out"));
            c
        },
        expected: "100000000 is not in 0..=4096",
    },
    Case {
        name: "a training pool larger than the machine's memory",
        run: || {
            let mut c = imas2();
            c.args(["plan", "--scenario", "tiny", "--k", "1", "--iterations", "10000000", "--samples", "10000000", "--out"]).arg(scratch("pool").join("out"));
            c
        },
        expected: "--iterations 10000000 × --samples 10000000, --eval-samples 2000, --hidden 64, --embedding 64: needs about",
    },
    Case {
        name: "evaluation pools beyond a 3 GB address-space limit",
        run: || {
            let mut c = Command::new("sh");
            c.args(["-c", "ulimit -v 3000000 && exec \"$0\" plan --scenario tiny --k 1 --eval-samples 100000000 --out \"$1\"", env!("CARGO_BIN_EXE_imas2")]).arg(scratch("ulimit").join("out"));
            c
        },
        expected: "--eval-samples 100000000, --hidden 64, --embedding 64: needs about 4.5 GiB of memory, and this process has",
    },
    Case {
        name: "evaluate --samples u64::MAX",
        run: || {
            let mut c = imas2();
            c.args(["evaluate", "--scenario", "tiny", "--sensors", "0", "--samples", "18446744073709551615"]);
            c
        },
        expected: "18446744073709551615 is not in 0..=100000000",
    },
    Case {
        name: "golden --episodes huge",
        run: || {
            let mut c = imas2();
            c.args(["golden", "--episodes", "1000000000", "--out", "/nonexistent", "--plan"]).arg(distilled_plan());
            c
        },
        expected: "1000000000 is not in 0..=100000",
    },
    Case {
        name: "run --episodes 0, refused before planning",
        run: || {
            let mut c = imas2();
            c.args(["run", "--scenario", "tiny", "--k", "1", "--episodes", "0", "--out"]).arg(scratch("run-0").join("out"));
            c
        },
        expected: "0 is not in 1..=100000000",
    },
    // Scenario fields that parse but would not be used as written.
    Case { name: "a sensor cell of five numbers", run: || validate_tiny_with("cell-5", "cell = [2, 1]", "cell = [2, 1, 99, 99, 99]"), expected: "invalid length 5" },
    Case {
        name: "a temperature under kind = argmax",
        run: || validate_tiny_with("argmax-temperature", "kind = \"softmax\"", "kind = \"argmax\""),
        expected: "robot_policy.temperature: not used under kind = \"argmax\"",
    },
    Case {
        name: "a subnormal detection probability",
        run: || validate_tiny_with("subnormal", "detection = 0.7", "detection = 5e-324"),
        expected: "sensors[0].detection: 5e-324 is a nonzero probability below 1e-100",
    },
    Case { name: "a slip of 1e-300", run: || validate_tiny_with("tiny-slip", "slip = 0.1", "slip = 1e-300"), expected: "motion.slip: 1e-300 is a nonzero probability below 1e-100" },
    // Messages.
    Case {
        name: "a closed standard output",
        run: || {
            let mut c = Command::new("sh");
            c.args(["-c", "exec \"$0\" scenario list >&-", env!("CARGO_BIN_EXE_imas2")]);
            c
        },
        expected: "standard output is closed",
    },
    Case {
        name: "a file named like a built-in scenario",
        run: || {
            let dir = scratch("ambiguous");
            std::fs::write(dir.join("tiny"), "name = \"other\"\n").unwrap();
            let mut c = imas2();
            c.args(["scenario", "show", "tiny"]).current_dir(dir);
            c
        },
        expected: "'tiny' is both a built-in scenario and a file here: write ./tiny for the file",
    },
    Case {
        name: "a scenario that is a symbolic link loop",
        run: || {
            let link = scratch("loop").join("loop.toml");
            std::os::unix::fs::symlink(&link, &link).unwrap();
            let mut c = imas2();
            c.args(["scenario", "show"]).arg(link);
            c
        },
        expected: "loop.toml: Too many levels of symbolic links",
    },
];

/// Training episodes too many to hold are sampled as training reaches them: a plan whose training
/// episodes alone would take 15 GiB trains under a 3 GB address-space limit, until it is stopped (an
/// abort on allocation, or a refusal, would end it first with another status).
#[test]
fn a_plan_with_more_training_episodes_than_memory_trains_within_it() {
    let out = scratch("ulimit-train").join("out");
    let status = Command::new("sh").args(["-c", "ulimit -v 3000000 && exec timeout 8 \"$0\" plan --scenario tiny --k 1 --iterations 10000000 --quiet --out \"$1\"", env!("CARGO_BIN_EXE_imas2")]).arg(&out).output().unwrap();
    assert_eq!(status.status.code(), Some(124), "stopped by the timeout, not ended: {}", String::from_utf8_lossy(&status.stderr));
}

#[test]
fn every_hostile_case_gets_its_named_error() {
    let mut failures = Vec::new();
    for case in CASES {
        let o = (case.run)().stdin(Stdio::null()).stderr(Stdio::piped()).output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        eprintln!("{}: {}", case.name, stderr.trim());
        if o.status.success() || !stderr.contains(case.expected) || stderr.contains("panicked") {
            failures.push(format!("{}: exit {:?}, stderr {stderr:?}", case.name, o.status.code()));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    // A refused setting leaves no directory behind for later runs to refuse.
    let h0 = root().join("h0/out");
    assert!(root().join("h0").exists());
    assert!(!h0.exists(), "{} was created", h0.display());
}

#[test]
fn an_untouched_copy_resumes() {
    let (_, mut c) = resume_copy("untouched");
    let o = c.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Hostile names in a scenario: markup in the report stays text (every SVG parses as XML and holds no
/// element the names spell), and control characters reach no terminal raw.
#[test]
fn hostile_names_are_escaped_in_the_report_and_on_the_terminal() {
    let text = String::from_utf8(imas2().args(["scenario", "export", "tiny"]).output().unwrap().stdout).unwrap();
    let text = text
        .replace("name = \"tiny\"", "name = \"tiny\\u001b]0;owned\\u0007\\u001b[2J\"")
        .replace("name = \"north\"", "name = \"<script>alert(3)</script>\"")
        .replace("name = \"south\"", "name = \"<img src=x onerror=alert(1)>\\u001b[31m\\u0007\"");
    let dir = scratch("hostile-names");
    let scenario = dir.join("s.toml");
    std::fs::write(&scenario, text).unwrap();
    let raw = |bytes: &[u8]| bytes.iter().any(|&b| b == 0x1b || b == 0x07);
    for args in [&["scenario", "validate"][..], &["scenario", "show"][..]] {
        let o = imas2().args(args).arg(&scenario).output().unwrap();
        assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
        assert!(!raw(&o.stdout), "{args:?} printed a control character raw: {:?}", String::from_utf8_lossy(&o.stdout));
    }
    let validated = imas2().args(["scenario", "validate"]).arg(&scenario).output().unwrap();
    assert!(String::from_utf8_lossy(&validated.stdout).contains("tiny\\u{1b}]0;owned\\u{7}"), "{}", String::from_utf8_lossy(&validated.stdout));

    let out = dir.join("p");
    let o = imas2().args(["plan", "--scenario"]).arg(&scenario).args(&PLAN[3..]).arg("--out").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!raw(&o.stdout), "plan printed a control character raw: {:?}", String::from_utf8_lossy(&o.stdout));
    let o = imas2().args(["report", "--dir"]).arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report = out.join("report");
    for svg in ["map.svg", "confusion.svg", "curves.svg", "greedy.svg"] {
        let text = std::fs::read_to_string(report.join(svg)).unwrap();
        let doc = roxmltree::Document::parse(&text).unwrap_or_else(|e| panic!("{svg} is not XML: {e}"));
        let tags: Vec<&str> = doc.descendants().filter(|n| n.is_element()).map(|n| n.tag_name().name()).collect();
        assert!(!tags.iter().any(|t| *t == "script" || *t == "img"), "{svg} holds a <script> or <img> element: {tags:?}");
        assert!(!raw(text.as_bytes()), "{svg} holds a control character");
    }
    let confusion = std::fs::read_to_string(report.join("confusion.svg")).unwrap();
    assert!(confusion.contains("&lt;script&gt;alert(3)&lt;/script&gt;"), "the name is shown as text");
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert!(!html.contains("<script") && !html.contains("<img src=x") && !raw(html.as_bytes()), "index.html carries the markup");
}

/// `imas2 run` takes a simulation for finished only when its summary and log are those the run
/// recorded, with one log line per episode counted. The run uses a copy of imas2 with a stand-in
/// `sim-host` (and `sensor-node`) beside it (the simulator is another package's binary), which writes the log and prints
/// the summary as `sim-host --json --log` does.
#[test]
fn run_does_not_take_a_truncated_episode_log_for_a_finished_simulation() {
    let bin = scratch("run-bin");
    let exe = bin.join("imas2");
    std::fs::copy(env!("CARGO_BIN_EXE_imas2"), &exe).unwrap();
    let out = scratch("run-truncated").join("p");
    let args = ["run", "--scenario", "tiny", "--candidates", "0,2", "--k", "1", "--episodes", "20", "--quiet", "--out"];
    // Without a simulator, refused before any stage runs.
    let o = Command::new(&exe).args(args).arg(&out).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("sim-host not found"), "{err}");
    assert!(!out.join("plan.json").exists(), "planned before finding the simulator");
    let fake = bin.join("sim-host");
    let script = r#"#!/bin/sh
while [ $# -gt 0 ]; do case $1 in --plan) plan=$2;; --log) log=$2;; --episodes) n=$2;; esac; shift; done
sel=$(tr -d ' \n' < "$plan/plan.json" | sed 's/.*"selected":\[\([0-9,]*\)\].*/\1/')
: > "$log"; i=0; while [ $i -lt $n ]; do echo '{}' >> "$log"; i=$((i+1)); done
echo "{\"mode\": \"multi-process\", \"episodes\": $n, \"sensors\": [$sel], \"entropy_bits\": 0.5, \"std_error\": 0.1, \"accuracy\": 0.8, \"confusion\": [[8, 2], [2, 8]], \"faults\": [], \"latency\": {\"p50_us\": 1.0, \"p90_us\": 1.0, \"p99_us\": 1.0}, \"episodes_per_second\": 1.0, \"cpu\": null}"
"#;
    std::fs::write(&fake, script).unwrap();
    assert!(Command::new("chmod").arg("+x").arg(&fake).status().unwrap().success());
    // Nor without the sensor-node executable the simulator starts beside it.
    let o = Command::new(&exe).args(args).arg(&out).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("sensor-node not found"), "{err}");
    assert!(!out.join("plan.json").exists(), "planned before finding the sensor nodes");
    std::fs::write(bin.join("sensor-node"), "a stand-in: the fake simulator starts no node").unwrap();
    let first = Command::new(&exe).args(args).arg(&out).output().unwrap();
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    // Again: every stage's output is there and whole, so nothing runs and the same summary is printed.
    let again = Command::new(&exe).args(args).arg(&out).output().unwrap();
    assert!(again.status.success() && again.stdout == first.stdout, "{}", String::from_utf8_lossy(&again.stderr));
    let run = shared::run::RunDir::new(&out);
    let log = std::fs::read_to_string(run.episodes_jsonl()).unwrap();
    assert_eq!(log.lines().count(), 20);
    let truncated: String = log.lines().take(6).map(|l| format!("{l}\n")).collect::<String>() + "garbage\n";
    std::fs::write(run.episodes_jsonl(), &truncated).unwrap();
    let again = Command::new(&exe).args(args).arg(&out).output().unwrap();
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(!again.status.success() && err.contains("episodes.jsonl: its SHA-256 is"), "{err}");
    // Even recorded as it now is, the log is shorter than the summary says.
    run.record(&[run.episodes_jsonl()]).unwrap();
    let again = Command::new(&exe).args(args).arg(&out).output().unwrap();
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(!again.status.success() && err.contains("episodes.jsonl: 7 episodes, but") && err.contains("simulation.json counts 20"), "{err}");
}

/// An OS error is said once, and `golden` on a tampered blob leaves no output behind.
#[test]
fn os_errors_are_said_once_and_golden_leaves_nothing_behind() {
    let dir = copy_of(finished_plan(), "blobs-a-file");
    std::fs::write(dir.join("blobs"), "").unwrap();
    let o = imas2().args(["distill", "--max-nodes", "4", "--rollouts", "100", "--eval-samples", "40", "--plan"]).arg(&dir).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.matches("(os error").count() == 1, "{err}");
    assert!(err.contains("blobs"), "the file is named: {err}");

    let dir = with_swapped_blob("golden-nothing");
    let golden = dir.join("golden");
    let o = imas2().args(["golden", "--plan"]).arg(&dir).arg("--out").arg(&golden).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains(&format!("blobs/sensor-{}.fsc", selected(&dir))), "{err}");
    assert!(!golden.exists(), "golden left {} behind", golden.display());
}
