//! Distilled controllers in the world: their blobs run by the `runtime`
//! crate, exactly as sensors run them, as a [`Team`] of the one world loop.

use anyhow::{bail, Result};
use rand::Rng;
use shared::blob::SensorPose;
use shared::model::Model;
use shared::run::RunDir;
use shared::world::{reading_for, sensor_pose, Evaluation, Objective, Outcome, Stream, Team};
use shared::{Observation, ViewAction};

/// Estimates the objective with every sensor run by its controller blob
/// through the `runtime` crate, exactly as a sensor would: the controller
/// picks views, the model draws an observation, the front-end reading for it
/// goes into `Controller::step`, and the filter fuses the symbols.
///
/// Robot trajectories are those of every other evaluation with this seed;
/// each controller's action stream is seeded per episode from its sensor's
/// stream.
pub fn evaluate_controllers(model: &Model, blobs: &[(usize, Vec<u8>)], objective: Objective, samples: usize, seed: u64) -> Result<Evaluation> {
    Ok(Evaluation::from_outcomes(model, objective, &controller_outcomes(model, blobs, objective, samples, seed)?))
}

/// The per-episode outcomes behind [`evaluate_controllers`], in episode order.
pub fn controller_outcomes(model: &Model, blobs: &[(usize, Vec<u8>)], objective: Objective, samples: usize, seed: u64) -> Result<Vec<Outcome>> {
    let team = ControllerTeam::new(model, blobs)?;
    crate::evaluation::team_outcomes(model, objective, || team.clone(), samples, seed, &crate::progress::Quiet)
}

/// Distilled controllers as a [`Team`]: each is seeded by the first `u32` of
/// its stream, draws its views with its own generator, and must read every
/// front-end reading as the model's observation.
#[derive(Clone)]
struct ControllerTeam<'a> {
    model: &'a Model,
    sensors: Vec<usize>,
    controllers: Vec<(runtime::Controller<'a>, SensorPose)>,
    next: Vec<ViewAction>,
}

impl<'a> ControllerTeam<'a> {
    fn new(model: &'a Model, blobs: &'a [(usize, Vec<u8>)]) -> Result<Self> {
        let controllers = blobs
            .iter()
            .map(|(sensor, blob)| {
                let expected = runtime::Expected { scenario_fingerprint: Some(model.fingerprint()), sensor_id: Some(model.sensors()[*sensor].id) };
                let c = runtime::Controller::from_blob_expecting(blob, expected).map_err(|e| anyhow::anyhow!("blob of sensor {}: {e}", model.sensors()[*sensor].id))?;
                shared::world::check_blob_pose(model, *sensor, &c.body().pose, c.body().view_radius).map_err(|e| anyhow::anyhow!("blob of sensor {}: {e}", model.sensors()[*sensor].id))?;
                Ok((c, sensor_pose(model, *sensor)))
            })
            .collect::<Result<_>>()?;
        Ok(ControllerTeam { model, sensors: blobs.iter().map(|b| b.0).collect(), controllers, next: Vec::new() })
    }
}

impl Team for ControllerTeam<'_> {
    type Error = anyhow::Error;
    fn sensors(&self) -> &[usize] {
        &self.sensors
    }
    fn begin(&mut self, _: u64, streams: &mut [Stream]) -> Result<()> {
        self.next = self.controllers.iter_mut().zip(streams).map(|((c, _), rng)| c.reset(rng.random::<u32>())).collect();
        Ok(())
    }
    fn act(&mut self, _: usize, _: &mut [Stream], views: &mut [Option<ViewAction>]) -> Result<()> {
        for (v, a) in views.iter_mut().zip(&self.next) {
            *v = Some(*a);
        }
        Ok(())
    }
    fn observe(&mut self, _: usize, _: &[Option<ViewAction>], observations: &[Option<Observation>], _: &mut [bool]) -> Result<()> {
        for (k, ((c, pose), o)) in self.controllers.iter_mut().zip(observations).enumerate() {
            let o = o.expect("every controller acts at every step");
            let id = self.model.sensors()[self.sensors[k]].id;
            let out = c.step(reading_for(self.model, pose, o)).map_err(|err| anyhow::anyhow!("sensor {id}: {err:?}"))?;
            if out.observation != o {
                bail!("sensor {id}: the runtime read {o:?} as {:?}", out.observation);
            }
            self.next[k] = out.action;
        }
        Ok(())
    }
}

/// Reads the blobs `distill_plan` wrote for the plan's selected sensors.
pub fn load_blobs(dir: &std::path::Path, model: &Model, selected: &[u32]) -> Result<Vec<(usize, Vec<u8>)>> {
    selected
        .iter()
        .map(|id| {
            let blob = RunDir::new(dir).read_recorded_blob(*id)?;
            Ok((model.sensor_index(*id).ok_or_else(|| anyhow::anyhow!("the scenario has no sensor {id}"))?, blob))
        })
        .collect()
}
