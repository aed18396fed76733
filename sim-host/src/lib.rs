//! Hardware-in-the-loop simulation of a distilled plan.
//!
//! The host plays the world and the fusion centre: it samples the robot's
//! trajectory, turns what each sensor would see under the view its
//! controller chose into a raw front-end [`Reading`], hands the readings to
//! the controllers, and fuses the observation symbols they report with the
//! exact forward filter. The controllers sit behind a [`Link`]: in
//! separate `sensor-node` processes over iceoryx2 shared memory
//! ([`ipc::IpcLink`]), or called directly ([`InProcess`]).
//!
//! A key design decision made here is that the world is simulated exactly
//! as `imas2 evaluate --controllers fsc` simulates it — the same robot and
//! sensor streams, the same controller seeds — so a fault-free run gives the
//! same entropy and accuracy as that evaluation, and the in-process and
//! multi-process runs give identical logs and summaries (up to timing).
//!
//! Faults: a node that does not answer a step before the deadline (killed,
//! hung), answers for the wrong episode or step, or reports a symbol that is
//! not the one its reading encodes, is recorded as a fault and its answer is
//! not used; the filter then simply leaves that sensor out of the step,
//! which is exact marginalisation of a missing observation.
#![deny(missing_docs)]

pub mod ipc;
pub mod node;
pub mod placement;

use std::io::Write;
use std::time::Instant;

use anyhow::Result;
use rand::Rng;
use rand_chacha::ChaCha8Rng as Stream;
use serde::Serialize;
use shared::blob::{reading_for_cell, Reading, SensorPose};
use shared::filter::SensorObservation;
use shared::model::Model;
use shared::{Observation, ViewAction};

/// A controller's answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reply {
    /// The reading's symbol (`None` for a reset) and the next view.
    Answer {
        /// Observation symbol reported.
        observation: Option<Observation>,
        /// View to take next.
        action: ViewAction,
    },
    /// The node refused the reading.
    Refused,
    /// No usable answer (see the link's faults).
    Missing,
}

/// Something that went wrong with a node.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Fault {
    /// Episode.
    pub episode: u32,
    /// Step, if during one.
    pub step: Option<u32>,
    /// Node index (position in the plan's selection).
    pub node: usize,
    /// Sensor id.
    pub sensor: u32,
    /// `timeout`, `exited`, `wrong_step`, `refused`, `mismatch` or `restarted`.
    pub kind: String,
    /// Details.
    pub detail: String,
}

/// Where the controllers run.
pub trait Link {
    /// Called before every episode (a link may restart nodes here).
    fn begin_episode(&mut self, episode: u32);
    /// Starts an episode on every node with these controller seeds.
    fn reset(&mut self, episode: u32, seeds: &[u32]) -> Vec<Reply>;
    /// One step: `readings[k]` for node `k`, or `None` to leave it out.
    fn step(&mut self, episode: u32, step: u32, readings: &[Option<Reading>]) -> Vec<Reply>;
    /// Faults seen since the last call.
    fn take_faults(&mut self) -> Vec<Fault>;
}

/// Controllers called directly, in this process.
pub struct InProcess<'a> {
    controllers: Vec<runtime::Controller<'a>>,
}

impl<'a> InProcess<'a> {
    /// Loads every blob; the error names the sensor.
    pub fn new(blobs: &'a [(u32, Vec<u8>)], fingerprint: u64) -> Result<Self> {
        let controllers = blobs
            .iter()
            .map(|(id, b)| {
                runtime::Controller::from_blob_expecting(b, runtime::Expected { scenario_fingerprint: Some(fingerprint), sensor_id: Some(*id) })
                    .map_err(|e| anyhow::anyhow!("blob of sensor {id}: {e}"))
            })
            .collect::<Result<_>>()?;
        Ok(InProcess { controllers })
    }
}

impl Link for InProcess<'_> {
    fn begin_episode(&mut self, _: u32) {}
    fn reset(&mut self, _: u32, seeds: &[u32]) -> Vec<Reply> {
        self.controllers.iter_mut().zip(seeds).map(|(c, &s)| Reply::Answer { observation: None, action: c.reset(s) }).collect()
    }
    fn step(&mut self, _: u32, _: u32, readings: &[Option<Reading>]) -> Vec<Reply> {
        self.controllers
            .iter_mut()
            .zip(readings)
            .map(|(c, r)| match r {
                None => Reply::Missing,
                Some(r) => match c.step(*r) {
                    Ok(s) => Reply::Answer { observation: Some(s.observation), action: s.action },
                    Err(_) => Reply::Refused,
                },
            })
            .collect()
    }
    fn take_faults(&mut self) -> Vec<Fault> {
        Vec::new()
    }
}

/// One sensor's record in an episode log line.
#[derive(Clone, Debug, Serialize)]
pub struct SensorLog {
    /// Sensor id.
    pub sensor: u32,
    /// View taken at each step (`null` where the node gave none).
    pub actions: Vec<Option<String>>,
    /// Observation reported at each step (`null` where none was used).
    pub observations: Vec<Option<u16>>,
}

/// One line of the episode log.
#[derive(Clone, Debug, Serialize)]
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
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Latency {
    /// Median.
    pub p50_us: f64,
    /// 90th percentile.
    pub p90_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
}

/// What `sim-host --json` prints.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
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
    /// The one CPU the simulation ran on, if it was pinned (see [`placement`]).
    pub cpu: Option<usize>,
}

/// Runs `episodes` episodes of `seed`; `sensors[k]` is node `k`'s model
/// position. Writes one JSON line per episode to `log`, flushed per episode.
pub fn simulate(
    model: &Model,
    sensors: &[usize],
    link: &mut dyn Link,
    objective: planner::evaluate::Objective,
    episodes: usize,
    seed: u64,
    mut log: Option<&mut dyn Write>,
    mode: &str,
) -> Result<Summary> {
    let started = Instant::now();
    let n = sensors.len();
    let ids: Vec<u32> = sensors.iter().map(|&s| model.sensors()[s].id).collect();
    let poses: Vec<SensorPose> = sensors.iter().map(|&s| planner::distill::pose(model, s)).collect();
    let mut filter = objective.filter(model);
    let mut outcomes = Vec::with_capacity(episodes);
    let mut all_faults = Vec::new();
    let mut latencies = Vec::new();
    let mut states = Vec::new();
    let names = model.type_names();
    for e in 0..episodes as u32 {
        link.begin_episode(e);
        planner::episode::sample_robot(model, seed, e as u64, &mut states);
        let mut rngs: Vec<Stream> = ids.iter().map(|&id| planner::episode::stream(seed, id as u64, e as u64)).collect();
        let seeds: Vec<u32> = rngs.iter_mut().map(|r| r.random::<u32>()).collect();
        let mut actions: Vec<Option<ViewAction>> = link
            .reset(e, &seeds)
            .into_iter()
            .map(|r| match r {
                Reply::Answer { action, .. } => Some(action),
                _ => None,
            })
            .collect();
        let mut logs: Vec<SensorLog> = ids.iter().map(|&id| SensorLog { sensor: id, actions: Vec::new(), observations: Vec::new() }).collect();
        let mut posterior = Vec::new();
        let mut faults = link.take_faults();
        filter.reset();
        for (t, &s) in states.iter().enumerate() {
            let mut expected = vec![Observation::NULL; n];
            let readings: Vec<Option<Reading>> = (0..n)
                .map(|k| {
                    let a = actions[k]?;
                    let o = model.sample_observation(sensors[k], a, s, &mut rngs[k]);
                    expected[k] = o;
                    Some(match o.cell() {
                        None => Reading::NOTHING,
                        Some(c) => {
                            let (x, y) = model.cell_xy(c);
                            reading_for_cell(&poses[k], x, y)
                        }
                    })
                })
                .collect();
            let t0 = Instant::now();
            let replies = link.step(e, t as u32, &readings);
            latencies.push(t0.elapsed().as_secs_f64() * 1e6);
            faults.extend(link.take_faults());
            let mut step = Vec::with_capacity(n);
            for k in 0..n {
                let taken = actions[k];
                logs[k].actions.push(taken.map(|a| a.name().to_string()));
                let used = match (taken, replies[k]) {
                    (Some(a), Reply::Answer { observation: Some(o), action }) => {
                        actions[k] = Some(action);
                        if o == expected[k] {
                            step.push(SensorObservation { sensor: sensors[k], action: a, observation: o });
                            Some(o.0)
                        } else {
                            faults.push(Fault { episode: e, step: Some(t as u32), node: k, sensor: ids[k], kind: "mismatch".into(), detail: format!("reported {:?} for a reading of {:?}", o, expected[k]) });
                            None
                        }
                    }
                    (Some(_), Reply::Refused) => {
                        faults.push(Fault { episode: e, step: Some(t as u32), node: k, sensor: ids[k], kind: "refused".into(), detail: "the node refused the reading".into() });
                        None
                    }
                    _ => {
                        actions[k] = None;
                        None
                    }
                };
                logs[k].observations.push(used);
            }
            filter.step(&step)?;
            posterior.push(filter.type_posterior().to_vec());
        }
        let outcome = planner::evaluate::Outcome {
            entropy_bits: objective.entropy_bits(&mut filter),
            true_type: model.state_type(states[0]),
            map_type: filter.map_type(),
        };
        if let Some(w) = log.as_deref_mut() {
            let (x, y) = model.cell_xy(model.state_cell(states[0]));
            let line = EpisodeLog {
                episode: e,
                true_type: names[outcome.true_type].clone(),
                start_cell: [x, y],
                sensors: logs,
                posterior,
                estimate: names[outcome.map_type].clone(),
                entropy_bits: outcome.entropy_bits,
                faults: faults.clone(),
            };
            writeln!(w, "{}", serde_json::to_string(&line)?)?;
            w.flush()?;
        }
        all_faults.extend(faults);
        outcomes.push(outcome);
    }
    let ev = planner::evaluate::Evaluation::from_outcomes(model, objective, &outcomes);
    latencies.sort_by(f64::total_cmp);
    let pct = |p: f64| if latencies.is_empty() { 0.0 } else { latencies[((latencies.len() - 1) as f64 * p).round() as usize] };
    Ok(Summary {
        mode: mode.into(),
        episodes,
        sensors: ids,
        entropy_bits: ev.entropy_bits,
        std_error: ev.std_error,
        accuracy: ev.accuracy,
        confusion: ev.confusion,
        faults: all_faults,
        latency: Latency { p50_us: pct(0.5), p90_us: pct(0.9), p99_us: pct(0.99) },
        episodes_per_second: episodes as f64 / started.elapsed().as_secs_f64(),
        cpu: None,
    })
}
