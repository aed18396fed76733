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
//!
//! The parts: this module owns the layout (a path function per artefact) and [`RunDirError`]; `files`
//! reads and writes one file (size limits, atomic writes, JSON, checked postcard); `manifest` the
//! digests a stage records and a later one checks; `lock` the one writer's `flock`; `artefacts` the
//! types of the files more than one crate reads, and their checked readers; `host` what a stage asks
//! of the machine it runs on (free memory, a closed standard output, text safe for a terminal).
//!
//! Not for: what an artefact means to the stage that writes it (the planner's report, checkpoints
//! and pools are the planner's types), or any I/O outside a run directory but the episode log's lock.

mod artefacts;
mod files;
mod host;
mod lock;
mod manifest;

use std::format;
use std::path::{Path, PathBuf};
use std::string::String;

pub use artefacts::{lost_sensors, EpisodeLog, Fault, FaultKind, Latency, PlanHead, PolicyEntry, SensorLog, SimulationSummary};
pub use files::{from_checked_postcard, read, read_blob, read_limited, to_checked_postcard, write_atomically, MAX_BLOB_LEN, MAX_FILE_LEN};
pub use host::{available_memory, escape_control, escape_terminal, stdout_was_closed};
pub use lock::{lock_exclusively, lock_holder, RunLock};
pub use manifest::{sha256_hex, Manifest, MANIFEST_FORMAT};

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

    /// `plan.json`: the plan's report (`planner::selection::report::PlanReport`).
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
    /// (`planner::training::warm_start::warm_start`); absent when the plan had none.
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
    /// `planner::training::episodes::Pool::to_bytes`), `warm/sensor-<id>.safetensors`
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

    /// The files of [`slurm_round`](Self::slurm_round)`(round)`, each by name.
    pub fn slurm_files(&self, round: usize) -> SlurmRoundFiles {
        SlurmRoundFiles { dir: self.slurm_round(round) }
    }
}

/// The files of one round under `imas2 plan --executor slurm` ([`RunDir::slurm_round`] says what each holds).
#[derive(Clone, Debug)]
pub struct SlurmRoundFiles {
    dir: PathBuf,
}

impl SlurmRoundFiles {
    /// `slurm/round-<round>/`.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
    /// `inputs.json`, written last of the round's inputs.
    pub fn inputs(&self) -> PathBuf {
        self.dir.join("inputs.json")
    }
    /// `jobs.json`: the arrays submitted.
    pub fn jobs(&self) -> PathBuf {
        self.dir.join("jobs.json")
    }
    /// `train.pool`: the round's training episodes, when they are held whole.
    pub fn train_pool(&self) -> PathBuf {
        self.dir.join("train.pool")
    }
    /// `eval.pool`: the round's evaluation episodes.
    pub fn eval_pool(&self) -> PathBuf {
        self.dir.join("eval.pool")
    }
    /// `frozen/sensor-<id>.safetensors`: a sensor selected before the round, from which each task
    /// samples training episodes too many to hold.
    pub fn frozen(&self, sensor: u32) -> PathBuf {
        self.dir.join("frozen").join(format!("sensor-{sensor}.safetensors"))
    }
    /// `warm/sensor-<id>.safetensors`: `halving-warm`'s start of a candidate.
    pub fn warm(&self, sensor: u32) -> PathBuf {
        self.dir.join("warm").join(format!("sensor-{sensor}.safetensors"))
    }
    /// `task.sh`: the batch script.
    pub fn task_script(&self) -> PathBuf {
        self.dir.join("task.sh")
    }
    /// `events.log`: every task that failed and what became of it.
    pub fn events(&self) -> PathBuf {
        self.dir.join("events.log")
    }
    /// `logs/`: each task's output.
    pub fn logs(&self) -> PathBuf {
        self.dir.join("logs")
    }
    /// `logs/sensor-<id>.job-<job>.log`: one task's output (`%a` and `%A` make Slurm's pattern of them).
    pub fn log(&self, sensor: &str, job: &str) -> PathBuf {
        self.logs().join(format!("sensor-{sensor}.job-{job}.log"))
    }
}
