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
];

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
