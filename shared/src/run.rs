//! The run directory: the one interface between the pipeline's stages.
//!
//! `imas2 plan` writes a directory that `imas2 distill`, `sim-host`,
//! `imas2 evaluate --plan`, `imas2 report` and `imas2 run` read and extend.
//! [`RunDir`] owns its layout — every artefact has one path function here
//! and nowhere else — and reads the artefacts that more than one crate
//! reads into typed values, failing with a [`RunDirError`] that names the
//! file. ARCHITECTURE.md ("Run directory") lists what each file holds and
//! which stage writes it.
//!
//! A key design decision made here is that every write goes through
//! [`write_atomically`]: a file is written beside its final name and renamed,
//! so a reader (or a resumed run) sees a complete artefact or none.

use std::collections::BTreeMap;
use std::format;
use std::path::{Path, PathBuf};
use std::string::{String, ToString};
use std::vec::Vec;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::scenario::Scenario;
use crate::world::Objective;

/// Why an artefact of a run directory could not be used.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    /// The file is not there.
    #[error("{} is missing{}", path.display(), hint.map(|h| format!(" ({h})")).unwrap_or_default())]
    Missing {
        /// The file.
        path: PathBuf,
        /// Which command writes it, when known.
        hint: Option<&'static str>,
    },
    /// Reading or writing failed.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The system's error: in the message, and not a `source` as well, so that a chain of
        /// errors (anyhow's `{:#}`) says it once.
        error: std::io::Error,
    },
    /// The file is there but does not hold what it should.
    #[error("{}: {message}", path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the field where possible.
        message: String,
    },
    /// The file's digest is not the one the stage that wrote it recorded.
    #[error("{}: its SHA-256 is {actual}, but {} records {expected}: the file was changed after {} wrote it", path.display(), MANIFEST, written_by(path))]
    Tampered {
        /// The file.
        path: PathBuf,
        /// The digest recorded, hex.
        expected: String,
        /// The file's digest, hex.
        actual: String,
    },
    /// The file is not among those the run directory's manifest records.
    #[error("{}: not recorded in {} (the stage that writes it, {}, records every file it writes)", path.display(), MANIFEST, written_by(path))]
    Unrecorded {
        /// The file.
        path: PathBuf,
    },
    /// Another process holds the lock of a run directory or log.
    #[error("{}: {holder} is writing to it; wait for it to end, or use another directory", path.display())]
    Locked {
        /// The directory or file.
        path: PathBuf,
        /// Who holds it (`process 1234 (imas2 plan …)`), as far as the system says.
        holder: String,
    },
}

/// The name of the run directory's digests file.
pub const MANIFEST: &str = "manifest.json";

/// The command that writes a run-directory file, by its name.
fn written_by(path: &Path) -> &'static str {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let parent = path.parent().and_then(|p| p.file_name()).and_then(|n| n.to_str()).unwrap_or("");
    match (parent, name) {
        _ if name == "baseline.json" || name == "training_curve.csv" || path.components().any(|c| c.as_os_str() == "baselines") => "imas2 baseline ipg",
        ("blobs", _) | (_, "fidelity.json") => "imas2 distill",
        (_, "simulation.json" | "episodes.jsonl") => "imas2 run",
        _ => "imas2 plan",
    }
}

/// `manifest.json`: the SHA-256 of every artefact a later stage reads, recorded by the stage that wrote
/// it (plan: `config.json`, `scenario.toml`, `policies/`, the curves; distill: `blobs/`,
/// `fidelity.json`; run: `simulation.json`, `episodes.jsonl`). `plan.json`, whose wall-clock fields
/// change from run to run, is checked by its consistency instead ([`RunDir::read_plan_head`]).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// `imas2-manifest/1`.
    pub format: String,
    /// Relative path (`/`-separated) → SHA-256, lower-case hex.
    pub sha256: BTreeMap<String, String>,
}

/// The format [`Manifest`] writes and reads.
pub const MANIFEST_FORMAT: &str = "imas2-manifest/1";

/// The SHA-256 of `bytes`, lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Who holds the `flock` lock of the file or directory `path`, from `/proc/locks` and the holder's
/// command line (`process 1234 (imas2 plan …)`), or `another process` where the system does not say.
pub fn lock_holder(path: &Path) -> String {
    use std::os::unix::fs::MetadataExt;
    let Ok(meta) = std::fs::metadata(path) else { return "another process".into() };
    let (inode, dev) = (meta.ino(), meta.dev());
    // Device numbers in /proc/locks are `major:minor` in hex.
    let (major, minor) = (((dev >> 8) & 0xfff) | ((dev >> 32) & !0xfff), (dev & 0xff) | ((dev >> 12) & !0xff));
    let wanted = format!("{major:02x}:{minor:02x}:{inode}");
    let pid = std::fs::read_to_string("/proc/locks").ok().and_then(|locks| {
        locks.lines().find_map(|line| {
            let fields: Vec<&str> = line.split_whitespace().collect();
            let at = fields.iter().position(|f| *f == "FLOCK")?;
            (fields.get(at + 4) == Some(&wanted.as_str())).then(|| fields.get(at + 3)?.parse::<u32>().ok()).flatten()
        })
    });
    match pid {
        Some(pid) => {
            let command = std::fs::read(format!("/proc/{pid}/cmdline")).map(|c| c.split(|b| *b == 0).filter(|a| !a.is_empty()).map(|a| String::from_utf8_lossy(a).into_owned()).collect::<Vec<_>>().join(" ")).unwrap_or_default();
            if command.is_empty() {
                format!("process {pid}")
            } else {
                format!("process {pid} ({})", escape_control(&command))
            }
        }
        None => "another process".into(),
    }
}

/// `text` with every control character written as an escape (`\u{1b}`), so that a name from a file
/// cannot move the cursor, ring the bell or retitle the terminal it is printed on.
pub fn escape_control(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// `text` for a terminal: [`escape_control`] but for line feed and tab, which keep a message's lines.
pub fn escape_terminal(text: &str) -> String {
    text.split('\n').map(|line| line.split('\t').map(escape_control).collect::<Vec<_>>().join("\t")).collect::<Vec<_>>().join("\n")
}

/// Takes the exclusive `flock` lock of `file` (opened on `path`) without waiting: refused, naming the
/// holder, while another process holds it. The system releases it when the file is closed or the
/// process ends, however it ends.
pub fn lock_exclusively(file: &std::fs::File, path: &Path) -> Result<(), RunDirError> {
    match file.try_lock() {
        Ok(()) => Ok(()),
        Err(std::fs::TryLockError::WouldBlock) => Err(RunDirError::Locked { path: path.to_path_buf(), holder: lock_holder(path) }),
        Err(std::fs::TryLockError::Error(error)) => Err(RunDirError::Io { path: path.to_path_buf(), error }),
    }
}

/// The lock a writer of a run directory holds ([`RunDir::lock`]); dropping it releases it.
#[derive(Debug)]
pub struct RunLock {
    _dir: std::fs::File,
}

/// A run directory. Paths it returns are inside `root`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    /// The run directory at `root` (nothing is created or checked).
    pub fn new(root: impl Into<PathBuf>) -> RunDir {
        RunDir { root: root.into() }
    }

    /// The directory itself.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `plan.json`: the plan's report (`planner::selection::plan::PlanReport`).
    pub fn plan_json(&self) -> PathBuf {
        self.root.join("plan.json")
    }

    /// `config.json`: the settings a plan was started with (for `--resume`).
    pub fn config_json(&self) -> PathBuf {
        self.root.join("config.json")
    }

    /// `scenario.toml`: the scenario the plan was made for.
    pub fn scenario_toml(&self) -> PathBuf {
        self.root.join("scenario.toml")
    }

    /// `training_curves.csv`: `round,sensor,iteration,entropy_bits`.
    pub fn training_curves_csv(&self) -> PathBuf {
        self.root.join("training_curves.csv")
    }

    /// `warm_start_curves.csv`: `sensor,iteration,entropy_bits`, every candidate's warm start
    /// (`planner::training::train::warm_start`); absent when the plan had none.
    pub fn warm_start_curves_csv(&self) -> PathBuf {
        self.root.join("warm_start_curves.csv")
    }

    /// `checkpoints/warm-start/sensor-<id>.csv`: one candidate's warm-start curve,
    /// `iteration,entropy_bits`, written when its warm start is made.
    pub fn warm_start_curve(&self, sensor: u32) -> PathBuf {
        self.root.join("checkpoints").join("warm-start").join(format!("sensor-{sensor}.csv"))
    }

    /// A selected policy's weights, relative to the directory (as `plan.json` stores it).
    pub fn policy_name(sensor: u32) -> String {
        format!("policies/sensor-{sensor}.safetensors")
    }

    /// A selected policy's weights.
    pub fn policy(&self, sensor: u32) -> PathBuf {
        self.root.join(Self::policy_name(sensor))
    }

    /// A distilled controller's blob, relative to the directory (as `fidelity.json` stores it).
    pub fn blob_name(sensor: u32) -> String {
        format!("blobs/sensor-{sensor}.fsc")
    }

    /// A distilled controller's blob.
    pub fn blob(&self, sensor: u32) -> PathBuf {
        self.root.join(Self::blob_name(sensor))
    }

    /// `fidelity.json`: the distillation's report (`planner::deployment::distill::FidelityReport`).
    pub fn fidelity_json(&self) -> PathBuf {
        self.root.join("fidelity.json")
    }

    /// `site.png`: the site's map image under the scenario's grid (`imas2 run --map`, `imas2 report --map`), drawn by the report.
    pub fn site_png(&self) -> PathBuf {
        self.root.join("site.png")
    }

    /// `deployment.yaml`: where each selected sensor goes, in metres, and its blob (written by `imas2 run`).
    pub fn deployment_yaml(&self) -> PathBuf {
        self.root.join("deployment.yaml")
    }

    /// `simulation.json`: the simulator's [`SimulationSummary`].
    pub fn simulation_json(&self) -> PathBuf {
        self.root.join("simulation.json")
    }

    /// `episodes.jsonl`: one [`EpisodeLog`] per line.
    pub fn episodes_jsonl(&self) -> PathBuf {
        self.root.join("episodes.jsonl")
    }

    /// `baselines/`: one directory per baseline.
    pub fn baselines_dir(&self) -> PathBuf {
        self.root.join("baselines")
    }

    /// `baselines/<name>/`: a baseline's own directory.
    pub fn baseline(&self, name: &str) -> RunDir {
        RunDir::new(self.baselines_dir().join(name))
    }

    /// `baseline.json` of a baseline's directory (`planner::selection::baseline::BaselineReport`).
    pub fn baseline_json(&self) -> PathBuf {
        self.root.join("baseline.json")
    }

    /// `training_curve.csv` of a baseline's directory: `iteration,entropy_bits`.
    pub fn baseline_curve_csv(&self) -> PathBuf {
        self.root.join("training_curve.csv")
    }

    /// `report/`: the HTML report.
    pub fn report_dir(&self) -> PathBuf {
        self.root.join("report")
    }

    /// `checkpoints/round-<round>/sensor-<id>.{safetensors,json}`: one
    /// trained candidate's weights and record (the record is written last).
    pub fn checkpoint(&self, round: usize, sensor: u32) -> (PathBuf, PathBuf) {
        let dir = self.root.join("checkpoints").join(format!("round-{round}"));
        (dir.join(format!("sensor-{sensor}.safetensors")), dir.join(format!("sensor-{sensor}.json")))
    }

    /// `checkpoints/round-<round>/cut-<cut>.json`: the decision a halving
    /// race took at its 0-based cut `cut` (`imas2 plan --schedule halving`).
    pub fn race_cut(&self, round: usize, cut: usize) -> PathBuf {
        self.root.join("checkpoints").join(format!("round-{round}")).join(format!("cut-{cut}.json"))
    }

    /// `checkpoints/round-<round>/skipped.json`: the candidates lazy
    /// skipping left out of a halving race (`imas2 plan --lazy`).
    pub fn race_skipped(&self, round: usize) -> PathBuf {
        self.root.join("checkpoints").join(format!("round-{round}")).join("skipped.json")
    }

    /// `checkpoints/refine-<pass>/sensor-<id>.{safetensors,json}`: one
    /// refined policy's weights and record (the record is written last).
    pub fn refine_checkpoint(&self, pass: usize, sensor: u32) -> (PathBuf, PathBuf) {
        let dir = self.root.join("checkpoints").join(format!("refine-{pass}"));
        (dir.join(format!("sensor-{sensor}.safetensors")), dir.join(format!("sensor-{sensor}.json")))
    }

    /// `slurm/round-<round>/`: what `imas2 plan --executor slurm` hands the
    /// round's tasks and what it keeps of them: `inputs.json` (the round's
    /// candidates and the sensors selected before it), `train.pool` and
    /// `eval.pool` (the round's episodes with those sensors' records,
    /// `planner::training::rollout::Pool::to_bytes`), `warm/sensor-<id>.safetensors`
    /// (`halving-warm`'s starts), `race/` (a halving race's slices),
    /// `task.sh` (the batch script), `jobs.json` (the arrays
    /// submitted), `events.log` (every task that failed and what became of
    /// it) and `logs/sensor-<id>.job-<job>.log` (each task's output).
    pub fn slurm_round(&self, round: usize) -> PathBuf {
        self.root.join("slurm").join(format!("round-{round}"))
    }

    /// `slurm/round-<round>/race/sensor-<id>.cut-<cut>.bin`: what the task
    /// that trained candidate `sensor` to cut `cut` of a halving race handed
    /// back (`planner::execution::slurm`'s slice result: its network, optimiser state,
    /// curve and scores; postcard with a CRC-32).
    pub fn slurm_slice(&self, round: usize, sensor: u32, cut: usize) -> PathBuf {
        self.slurm_round(round).join("race").join(format!("sensor-{sensor}.cut-{cut}.bin"))
    }

    /// `slurm/starts/sensor-<id>.safetensors`: a candidate's starting network
    /// (the same in every round), made by the first task that needs it.
    pub fn slurm_start(&self, sensor: u32) -> PathBuf {
        self.root.join("slurm").join("starts").join(format!("sensor-{sensor}.safetensors"))
    }

    /// Reads and parses a JSON artefact; `hint` says which command writes it.
    pub fn read_json<T: DeserializeOwned>(&self, path: &Path, hint: &'static str) -> Result<T, RunDirError> {
        let bytes = read(path, Some(hint))?;
        serde_json::from_slice(&bytes).map_err(|e| RunDirError::Malformed { path: path.to_path_buf(), message: e.to_string() })
    }

    /// [`read_json`](Self::read_json), or `None` when the file is not there.
    pub fn read_json_if_present<T: DeserializeOwned>(&self, path: &Path) -> Result<Option<T>, RunDirError> {
        match self.read_json(path, "") {
            Err(RunDirError::Missing { .. }) => Ok(None),
            other => other.map(Some),
        }
    }

    /// Serialises `value` as pretty JSON into `path`, atomically.
    pub fn write_json<T: Serialize>(&self, path: &Path, value: &T) -> Result<(), RunDirError> {
        let text = serde_json::to_string_pretty(value).map_err(|e| RunDirError::Malformed { path: path.to_path_buf(), message: e.to_string() })?;
        write_atomically(path, text.as_bytes())
    }

    /// The plan's scenario, checked against its digest in `manifest.json` and the fingerprint
    /// `plan.json` records; every sensor `plan.json` selects must be one of its sensors.
    pub fn read_scenario(&self) -> Result<Scenario, RunDirError> {
        let head = self.read_plan_head()?;
        let path = self.scenario_toml();
        let text = String::from_utf8(self.read_recorded(&path, "written by imas2 plan")?).map_err(|e| RunDirError::Malformed { path: path.clone(), message: e.to_string() })?;
        let scenario = Scenario::from_toml(&text).map_err(|e| RunDirError::Malformed { path: path.clone(), message: e.to_string() })?;
        let fingerprint = format!("{:016x}", scenario.fingerprint());
        if fingerprint != head.scenario_fingerprint {
            return Err(RunDirError::Malformed { path, message: format!("scenario fingerprint {fingerprint} is not the plan's {}", head.scenario_fingerprint) });
        }
        if let Some(id) = head.selected.iter().find(|id| !scenario.sensors.iter().any(|s| s.id == **id)) {
            return Err(RunDirError::Malformed { path: self.plan_json(), message: format!("selected: sensor {id} is not a sensor of the plan's scenario ({})", self.scenario_toml().display()) });
        }
        Ok(scenario)
    }

    /// The part of `plan.json` that every later stage needs, checked for consistency: the selection
    /// is not empty, names no sensor twice, and lists the same sensors in the same order as
    /// `policies`, each with its file under `policies/`.
    pub fn read_plan_head(&self) -> Result<PlanHead, RunDirError> {
        let path = self.plan_json();
        let head: PlanHead = self.read_json(&path, "run `imas2 plan` first")?;
        let bad = |message: String| Err(RunDirError::Malformed { path: path.clone(), message });
        if head.selected.is_empty() {
            return bad("selected: no sensor".into());
        }
        for (i, id) in head.selected.iter().enumerate() {
            if head.selected[..i].contains(id) {
                return bad(format!("selected: sensor {id} is listed twice"));
            }
        }
        let listed: Vec<u32> = head.policies.iter().map(|p| p.sensor).collect();
        if listed != head.selected {
            return bad(format!("selected: {:?} are not the sensors whose policies the plan wrote (policies: {listed:?})", head.selected));
        }
        if let Some(p) = head.policies.iter().find(|p| p.weights != Self::policy_name(p.sensor)) {
            return bad(format!("policies: sensor {}'s weights are '{}', not {}", p.sensor, escape_control(&p.weights), Self::policy_name(p.sensor)));
        }
        Ok(head)
    }

    /// `simulation.json`, checked against its digest.
    pub fn read_simulation(&self) -> Result<SimulationSummary, RunDirError> {
        self.read_recorded_json(&self.simulation_json(), "run `imas2 run`, or `sim-host --plan DIR --json`, first")
    }

    /// `manifest.json`: the digests of the directory's artefacts.
    pub fn manifest_json(&self) -> PathBuf {
        self.root.join(MANIFEST)
    }

    /// The manifest; [`RunDirError::Missing`] when the directory has none.
    pub fn read_manifest(&self) -> Result<Manifest, RunDirError> {
        let path = self.manifest_json();
        let manifest: Manifest = self.read_json(&path, "written by imas2 plan; a directory planned by an older version must be planned again")?;
        if manifest.format != MANIFEST_FORMAT {
            return Err(RunDirError::Malformed { path, message: format!("format: '{}', expected '{MANIFEST_FORMAT}'", escape_control(&manifest.format)) });
        }
        Ok(manifest)
    }

    /// `path` relative to the directory, `/`-separated, as the manifest names it.
    fn relative(&self, path: &Path) -> Result<String, RunDirError> {
        let rel = path.strip_prefix(&self.root).map_err(|_| RunDirError::Malformed { path: path.to_path_buf(), message: format!("not inside the run directory {}", self.root.display()) })?;
        Ok(rel.components().map(|c| c.as_os_str().to_string_lossy().into_owned()).collect::<Vec<_>>().join("/"))
    }

    /// Records the digests of the files `paths` (inside the directory, already written) in the
    /// manifest, keeping what it records of other files.
    pub fn record(&self, paths: &[PathBuf]) -> Result<(), RunDirError> {
        let mut manifest = match self.read_manifest() {
            Ok(m) => m,
            Err(RunDirError::Missing { .. }) => Manifest { format: MANIFEST_FORMAT.into(), sha256: BTreeMap::new() },
            Err(e) => return Err(e),
        };
        for path in paths {
            let bytes = read(path, None)?;
            manifest.sha256.insert(self.relative(path)?, sha256_hex(&bytes));
        }
        self.write_json(&self.manifest_json(), &manifest)
    }

    /// Checks `bytes`, read from `path`, against the digest the manifest records for it.
    pub fn verify(&self, path: &Path, bytes: &[u8]) -> Result<(), RunDirError> {
        let manifest = self.read_manifest()?;
        let expected = manifest.sha256.get(&self.relative(path)?).ok_or_else(|| RunDirError::Unrecorded { path: path.to_path_buf() })?;
        let actual = sha256_hex(bytes);
        if actual != *expected {
            return Err(RunDirError::Tampered { path: path.to_path_buf(), expected: escape_control(expected), actual });
        }
        Ok(())
    }

    /// Reads an artefact ([`read`]) and checks it against its recorded digest.
    pub fn read_recorded(&self, path: &Path, hint: &'static str) -> Result<Vec<u8>, RunDirError> {
        let bytes = read(path, Some(hint))?;
        self.verify(path, &bytes)?;
        Ok(bytes)
    }

    /// [`read_json`](Self::read_json) of an artefact checked against its recorded digest.
    pub fn read_recorded_json<T: DeserializeOwned>(&self, path: &Path, hint: &'static str) -> Result<T, RunDirError> {
        let bytes = self.read_recorded(path, hint)?;
        serde_json::from_slice(&bytes).map_err(|e| RunDirError::Malformed { path: path.to_path_buf(), message: e.to_string() })
    }

    /// A selected sensor's blob ([`read_blob`]), checked against its recorded digest.
    pub fn read_recorded_blob(&self, sensor: u32) -> Result<Vec<u8>, RunDirError> {
        let path = self.blob(sensor);
        let bytes = read_blob(&path, Some("run `imas2 distill` first"))?;
        self.verify(&path, &bytes)?;
        Ok(bytes)
    }

    /// The lock of a writer of the directory (an exclusive `flock` on the directory itself): refused,
    /// naming the holder, while another plan, distill, simulation or report writes to it. Released
    /// when dropped or when the process ends, however it ends.
    pub fn lock(&self) -> Result<RunLock, RunDirError> {
        let dir = std::fs::File::open(&self.root).map_err(|source| match source.kind() {
            std::io::ErrorKind::NotFound => RunDirError::Missing { path: self.root.clone(), hint: Some("run `imas2 plan` first") },
            _ => RunDirError::Io { path: self.root.clone(), error: source },
        })?;
        lock_exclusively(&dir, &self.root)?;
        Ok(RunLock { _dir: dir })
    }
}

/// The memory this process may still allocate, bytes, or `None` where the system does not say: the
/// least of the machine's `MemAvailable` (/proc/meminfo), what the process's address-space limit
/// (`ulimit -v`, /proc/self/limits) leaves beside what it maps already, and what its cgroup's
/// `memory.max` leaves beside `memory.current`.
pub fn available_memory() -> Option<u64> {
    let kib_field = |text: &str, key: &str| -> Option<u64> { text.lines().find(|l| l.starts_with(key))?.split_whitespace().nth(1)?.parse::<u64>().ok()?.checked_mul(1024) };
    let machine = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| kib_field(&t, "MemAvailable:"));
    let address_space = std::fs::read_to_string("/proc/self/limits").ok().and_then(|limits| {
        let soft: u64 = limits.lines().find(|l| l.starts_with("Max address space"))?.split_whitespace().nth(3)?.parse().ok()?;
        let mapped = std::fs::read_to_string("/proc/self/status").ok().and_then(|t| kib_field(&t, "VmSize:")).unwrap_or(0);
        Some(soft.saturating_sub(mapped))
    });
    let cgroup = (|| {
        let max: u64 = std::fs::read_to_string("/sys/fs/cgroup/memory.max").ok()?.trim().parse().ok()?;
        let current: u64 = std::fs::read_to_string("/sys/fs/cgroup/memory.current").ok()?.trim().parse().ok()?;
        Some(max.saturating_sub(current))
    })();
    [machine, address_space, cgroup].into_iter().flatten().min()
}

/// Whether this process was started with its standard output closed. The standard library opens
/// `/dev/null` read-write on a closed descriptor 1 before `main`, so the sign is a `/dev/null` open for
/// reading and writing, which a shell's `> /dev/null` (write-only) never gives; Linux only (`/proc`).
pub fn stdout_was_closed() -> bool {
    let is_null = std::fs::read_link("/proc/self/fd/1").is_ok_and(|p| p == Path::new("/dev/null"));
    let read_write = std::fs::read_to_string("/proc/self/fdinfo/1")
        .ok()
        .and_then(|info| info.lines().find_map(|l| l.strip_prefix("flags:").map(|f| f.trim().to_string())))
        .and_then(|f| u32::from_str_radix(&f, 8).ok())
        .is_some_and(|flags| flags & 3 == 2);
    is_null && read_write
}

/// Largest file [`read`] accepts.
pub const MAX_FILE_LEN: u64 = 256 << 20;
/// Largest controller blob [`read_blob`] accepts (a blob of the format's
/// largest tables on a 200 × 200 grid is about 160 KB).
pub const MAX_BLOB_LEN: u64 = 1 << 20;

/// Reads a whole file of at most [`MAX_FILE_LEN`] bytes; a missing one is
/// [`RunDirError::Missing`], and anything but a regular file (a FIFO, a
/// device) is refused before reading, so a read never blocks or exhausts
/// memory.
pub fn read(path: &Path, hint: Option<&'static str>) -> Result<Vec<u8>, RunDirError> {
    read_limited(path, MAX_FILE_LEN, hint)
}

/// A controller blob: [`read`] with the limit [`MAX_BLOB_LEN`].
pub fn read_blob(path: &Path, hint: Option<&'static str>) -> Result<Vec<u8>, RunDirError> {
    read_limited(path, MAX_BLOB_LEN, hint)
}

/// [`read`] with a limit of `limit` bytes.
pub fn read_limited(path: &Path, limit: u64, hint: Option<&'static str>) -> Result<Vec<u8>, RunDirError> {
    use std::io::Read;
    let io = |source: std::io::Error| match source.kind() {
        std::io::ErrorKind::NotFound => RunDirError::Missing { path: path.to_path_buf(), hint },
        _ => RunDirError::Io { path: path.to_path_buf(), error: source },
    };
    let meta = std::fs::metadata(path).map_err(io)?;
    if !meta.is_file() {
        return Err(RunDirError::Malformed { path: path.to_path_buf(), message: "not a regular file".into() });
    }
    let too_long = || RunDirError::Malformed { path: path.to_path_buf(), message: format!("longer than {limit} bytes") };
    if meta.len() > limit {
        return Err(too_long());
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    std::fs::File::open(path).and_then(|f| f.take(limit + 1).read_to_end(&mut bytes)).map_err(io)?;
    if bytes.len() as u64 > limit {
        return Err(too_long());
    }
    Ok(bytes)
}

/// `value` as the run directory's binary files hold it: postcard, then the
/// CRC-32 of those bytes, little-endian (`planner::training::rollout::Pool`, a halving
/// slice's result).
///
/// # Panics
/// If `value` does not serialise (every type written this way does).
pub fn to_checked_postcard<T: Serialize>(value: &T) -> Vec<u8> {
    let mut bytes = postcard::to_allocvec(value).expect("the run directory's binary types serialise");
    let sum = crate::blob::CRC.checksum(&bytes);
    bytes.extend_from_slice(&sum.to_le_bytes());
    bytes
}

/// The value of [`to_checked_postcard`]'s bytes, or what is wrong with them.
pub fn from_checked_postcard<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    let (body, sum) = bytes.split_at_checked(bytes.len().wrapping_sub(4)).ok_or("shorter than its checksum")?;
    if crate::blob::CRC.checksum(body).to_le_bytes() != sum {
        return Err("its checksum does not match its contents".into());
    }
    postcard::from_bytes(body).map_err(|e| format!("not what it should hold: {e}"))
}

/// Writes `bytes` to `path` through `path.partial` in the same directory,
/// creating the directory first.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), RunDirError> {
    fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunDirError + '_ {
        move |error| RunDirError::Io { path: path.to_path_buf(), error }
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let tmp = path.with_extension("partial");
    if let Err(e) = std::fs::write(&tmp, bytes) {
        // A full disk leaves a partial file behind: remove it, so nothing half-written stays.
        let _ = std::fs::remove_file(&tmp);
        return Err(io(&tmp)(e));
    }
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// The fields of `plan.json` that identify what was planned: every stage
/// after `plan` reads these and nothing else of the planner's report.
#[derive(Clone, Debug, PartialEq, Eq, Deserialize)]
pub struct PlanHead {
    /// Scenario fingerprint, hex.
    pub scenario_fingerprint: String,
    /// What the selection minimises.
    pub objective: Objective,
    /// Selected sensor ids, in selection order.
    pub selected: Vec<u32>,
    /// The selected policies' files, in selection order.
    pub policies: Vec<PolicyEntry>,
}

/// One selected policy in `plan.json`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PolicyEntry {
    /// Sensor id.
    pub sensor: u32,
    /// Its weights, relative to the run directory (`policies/sensor-<id>.safetensors`).
    pub weights: String,
}

/// What went wrong with a simulated sensor node.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// No answer before the step deadline.
    Timeout,
    /// The node's process exited.
    Exited,
    /// An answer for another episode or step.
    WrongStep,
    /// The node refused the reading.
    Refused,
    /// The node reported another symbol than its reading encodes.
    Mismatch,
    /// The node was started again.
    Restarted,
}

/// Sensors whose last exit or restart in `faults` is an exit, in node order.
pub fn lost_sensors(faults: &[Fault]) -> Vec<u32> {
    let mut last: std::collections::BTreeMap<usize, (u32, bool)> = std::collections::BTreeMap::new();
    for f in faults {
        match f.kind {
            FaultKind::Exited => {
                last.insert(f.node, (f.sensor, true));
            }
            FaultKind::Restarted => {
                last.insert(f.node, (f.sensor, false));
            }
            _ => {}
        }
    }
    last.values().filter(|v| v.1).map(|v| v.0).collect()
}

impl FaultKind {
    /// The name in `simulation.json` and the episode log.
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Timeout => "timeout",
            FaultKind::Exited => "exited",
            FaultKind::WrongStep => "wrong_step",
            FaultKind::Refused => "refused",
            FaultKind::Mismatch => "mismatch",
            FaultKind::Restarted => "restarted",
        }
    }
}

impl core::fmt::Display for FaultKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// Something that went wrong with a node.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Fault {
    /// Episode.
    pub episode: u32,
    /// Step, if during one.
    pub step: Option<u32>,
    /// Node index (position in the plan's selection).
    pub node: usize,
    /// Sensor id.
    pub sensor: u32,
    /// What happened.
    pub kind: FaultKind,
    /// Details.
    pub detail: String,
}

/// One sensor's record in an episode log line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorLog {
    /// Sensor id.
    pub sensor: u32,
    /// View taken at each step (`null` where the node gave none).
    pub actions: Vec<Option<String>>,
    /// Observation reported at each step (`null` where none was used).
    pub observations: Vec<Option<u16>>,
}

/// One line of `episodes.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeLog {
    /// Episode number.
    pub episode: u32,
    /// True type.
    pub true_type: String,
    /// Start cell `[x, y]`.
    pub start_cell: [u16; 2],
    /// Per sensor.
    pub sensors: Vec<SensorLog>,
    /// `P(Z | y_{0:t})` after each step.
    pub posterior: Vec<Vec<f64>>,
    /// MAP type at the end.
    pub estimate: String,
    /// Objective for the episode, bits.
    pub entropy_bits: f64,
    /// Faults during the episode.
    pub faults: Vec<Fault>,
}

/// Latency percentiles of one lockstep step (all readings out, all answers in), µs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Latency {
    /// Median.
    pub p50_us: f64,
    /// 90th percentile.
    pub p90_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
}

/// `simulation.json`: what `sim-host --json` prints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimulationSummary {
    /// `multi-process` or `in-process`.
    pub mode: String,
    /// Episodes run.
    pub episodes: usize,
    /// Sensors (selection order).
    pub sensors: Vec<u32>,
    /// Mean objective, bits.
    pub entropy_bits: f64,
    /// Its standard error.
    pub std_error: f64,
    /// MAP accuracy.
    pub accuracy: f64,
    /// `confusion[true][estimate]`.
    pub confusion: Vec<Vec<u64>>,
    /// Every fault.
    pub faults: Vec<Fault>,
    /// Step latency (not deterministic).
    pub latency: Latency,
    /// Episodes per second (not deterministic).
    pub episodes_per_second: f64,
    /// The one CPU the simulation ran on, if it was pinned.
    pub cpu: Option<usize>,
    /// Sensors whose node died and was not restarted: they took no part from then on (absent when none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub lost: Vec<u32>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fifos_devices_and_long_files_are_refused_before_reading() {
        let dir = std::env::temp_dir().join(format!("imas2-read-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fifo = dir.join("sensor-4.fsc");
        assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
        assert!(read_blob(&fifo, None).unwrap_err().to_string().contains("not a regular file"));
        assert!(read_blob(Path::new("/dev/zero"), None).unwrap_err().to_string().contains("not a regular file"));
        let long = dir.join("long.fsc");
        std::fs::write(&long, std::vec![0u8; MAX_BLOB_LEN as usize + 1]).unwrap();
        assert!(read_blob(&long, None).unwrap_err().to_string().contains("longer than 1048576 bytes"));
        assert_eq!(read(&long, None).unwrap().len(), MAX_BLOB_LEN as usize + 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn missing_and_malformed_files_are_named() {
        let dir = RunDir::new(std::env::temp_dir().join(format!("imas2-rundir-{}", std::process::id())));
        let err = dir.read_plan_head().unwrap_err().to_string();
        assert!(err.contains("plan.json is missing (run `imas2 plan` first)"), "{err}");
        write_atomically(&dir.plan_json(), br#"{"scenario_fingerprint": "00", "objective": "entropy", "selected": []}"#).unwrap();
        let err = dir.read_plan_head().unwrap_err().to_string();
        assert!(err.contains("plan.json: unknown variant `entropy`"), "{err}");
        assert!(!dir.root().join("plan.partial").exists());
        std::fs::remove_dir_all(dir.root()).unwrap();
    }
}
