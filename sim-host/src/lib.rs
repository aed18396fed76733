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

pub mod firmware;
pub mod ipc;
pub mod messages;
pub mod node;
pub mod placement;
pub mod service;

use std::io::Write;
use std::time::Instant;

pub use shared::run::{EpisodeLog, Fault, FaultKind, Latency, SensorLog, SimulationSummary as Summary};
use anyhow::Result;
use shared::blob::{Reading, SensorPose};
use shared::model::Model;
use shared::world::{controller_seed, reading_for, sensor_pose, step_uniform, Evaluation, Objective, Stream, Team, World};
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

/// The plan's sensors as the world sees them: their controllers behind a
/// [`Link`], and what the episode log and the summary need.
struct LinkTeam<'a> {
    model: &'a Model,
    link: &'a mut dyn Link,
    sensors: &'a [usize],
    ids: Vec<u32>,
    poses: Vec<SensorPose>,
    episode: u32,
    /// The view each node asked for next (`None`: it takes no part).
    next: Vec<Option<ViewAction>>,
    logs: Vec<SensorLog>,
    faults: Vec<Fault>,
    latencies: Vec<f64>,
}

impl Team for LinkTeam<'_> {
    type Error = anyhow::Error;
    fn sensors(&self) -> &[usize] {
        self.sensors
    }
    fn begin(&mut self, episode: u64, streams: &mut [Stream]) -> Result<()> {
        let e = episode as u32;
        self.episode = e;
        self.link.begin_episode(e);
        let seeds: Vec<u32> = streams.iter().map(controller_seed).collect();
        self.next = self
            .link
            .reset(e, &seeds)
            .into_iter()
            .map(|r| match r {
                Reply::Answer { action, .. } => Some(action),
                _ => None,
            })
            .collect();
        self.logs = self.ids.iter().map(|&id| SensorLog { sensor: id, actions: Vec::new(), observations: Vec::new() }).collect();
        self.faults = self.link.take_faults();
        Ok(())
    }
    fn act(&mut self, _: usize, streams: &mut [Stream], views: &mut [Option<ViewAction>]) -> Result<()> {
        // The nodes pick their views themselves; each stream's draw is left unused, as the world asks.
        for stream in streams.iter_mut() {
            let _unused = step_uniform(stream);
        }
        views.copy_from_slice(&self.next);
        Ok(())
    }
    fn observe(&mut self, t: usize, views: &[Option<ViewAction>], observations: &[Option<Observation>], fused: &mut [bool]) -> Result<()> {
        let readings: Vec<Option<Reading>> = observations.iter().zip(&self.poses).map(|(o, pose)| o.map(|o| reading_for(self.model, pose, o))).collect();
        let t0 = Instant::now();
        let replies = self.link.step(self.episode, t as u32, &readings);
        self.latencies.push(t0.elapsed().as_secs_f64() * 1e6);
        self.faults.extend(self.link.take_faults());
        let (e, step) = (self.episode, Some(t as u32));
        for k in 0..views.len() {
            self.logs[k].actions.push(views[k].map(|a| a.name().to_string()));
            fused[k] = false;
            let used = match (views[k], observations[k], replies[k]) {
                (Some(_), Some(expected), Reply::Answer { observation: Some(o), action }) => {
                    self.next[k] = Some(action);
                    if o == expected {
                        fused[k] = true;
                        Some(o.0)
                    } else {
                        self.faults.push(Fault { episode: e, step, node: k, sensor: self.ids[k], kind: FaultKind::Mismatch, detail: format!("reported {o:?} for a reading of {expected:?}") });
                        None
                    }
                }
                (Some(_), _, Reply::Refused) => {
                    self.faults.push(Fault { episode: e, step, node: k, sensor: self.ids[k], kind: FaultKind::Refused, detail: "the node refused the reading".into() });
                    None
                }
                _ => {
                    self.next[k] = None;
                    None
                }
            };
            self.logs[k].observations.push(used);
        }
        Ok(())
    }
}

/// Runs `episodes` episodes of `seed`; `sensors[k]` is node `k`'s model
/// position. Writes one JSON line per episode to `log`, flushed per episode.
#[allow(clippy::too_many_arguments)]
pub fn simulate(model: &Model, sensors: &[usize], link: &mut dyn Link, objective: Objective, episodes: usize, seed: u64, log: Option<&mut dyn Write>, mode: &str) -> Result<Summary> {
    simulate_until(model, sensors, link, objective, episodes, seed, log, mode, &|| false)
}

/// [`simulate`], ending early, after the episode under way, once `stop` says so: the summary then
/// covers the episodes that finished (an error when none did).
#[allow(clippy::too_many_arguments)]
pub fn simulate_until(model: &Model, sensors: &[usize], link: &mut dyn Link, objective: Objective, episodes: usize, seed: u64, mut log: Option<&mut dyn Write>, mode: &str, stop: &dyn Fn() -> bool) -> Result<Summary> {
    let started = Instant::now();
    let ids: Vec<u32> = sensors.iter().map(|&s| model.sensors()[s].id).collect();
    let mut team = LinkTeam {
        model,
        link,
        sensors,
        ids: ids.clone(),
        poses: sensors.iter().map(|&s| sensor_pose(model, s)).collect(),
        episode: 0,
        next: Vec::new(),
        logs: Vec::new(),
        faults: Vec::new(),
        latencies: Vec::new(),
    };
    let mut world = World::new(model, objective);
    // Grown as episodes finish: a run may be ended before the count asked for.
    let mut outcomes = Vec::with_capacity(episodes.min(1 << 16));
    let mut all_faults = Vec::new();
    let names = model.type_names();
    let episodes = u32::try_from(episodes).map_err(|_| anyhow::anyhow!("{episodes} episodes: at most {} fit an episode number", u32::MAX))?;
    for e in 0..episodes {
        if stop() {
            break;
        }
        let mut posterior = Vec::new();
        let outcome = world.run(&mut team, seed, e as u64, |_, filter| posterior.push(filter.type_posterior().to_vec()))?;
        let faults = std::mem::take(&mut team.faults);
        if let Some(w) = log.as_deref_mut() {
            let (x, y) = model.cell_xy(model.state_cell(world.states()[0]));
            let line = EpisodeLog {
                episode: e,
                true_type: names[outcome.true_type].clone(),
                start_cell: [x, y],
                sensors: std::mem::take(&mut team.logs),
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
    if outcomes.is_empty() {
        anyhow::bail!("ended before any episode finished");
    }
    let episodes = outcomes.len();
    let ev = Evaluation::from_outcomes(model, objective, &outcomes);
    let latencies = &mut team.latencies;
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
        faults: all_faults.clone(),
        latency: Latency { p50_us: pct(0.5), p90_us: pct(0.9), p99_us: pct(0.99) },
        episodes_per_second: episodes as f64 / started.elapsed().as_secs_f64(),
        cpu: None,
        lost: shared::run::lost_sensors(&all_faults),
    })
}
