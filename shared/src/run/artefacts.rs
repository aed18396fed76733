//! The run directory's files that more than one crate reads, as types: the head of `plan.json`, the
//! simulation's summary and episode log with their faults; and the readers that check `plan.json` and
//! the scenario against each other before any later stage uses them.
//!
//! Not for: the planner's full report (`planner::selection::report::PlanReport`), read only by the planner and the
//! command line.

use std::format;
use std::string::{String, ToString};
use std::vec::Vec;

use serde::{Deserialize, Serialize};

use super::host::escape_control;
use super::{RunDir, RunDirError};
use crate::scenario::Scenario;
use crate::world::Objective;

impl RunDir {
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
    use crate::run::write_atomically;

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
