//! Distilled controllers in the world: their blobs run by the `runtime`
//! crate, exactly as sensors run them, as a [`Team`] of the one world loop,
//! alone or beside trained policies of other sensors.

use anyhow::{bail, Result};
use shared::blob::SensorPose;
use shared::model::Model;
use shared::run::RunDir;
use shared::world::{controller_seed, reading_for, sensor_pose, step_uniform, Evaluation, Objective, Outcome, Stream, Team};
use shared::{Observation, ViewAction};

use crate::policy::{draw_action, SensingPolicy};

/// Estimates the objective with every sensor run by its controller blob
/// through the `runtime` crate, exactly as a sensor would: the controller
/// picks views, the model draws an observation, the front-end reading for it
/// goes into `Controller::step`, and the filter fuses the symbols.
///
/// Robot trajectories and observation noise are those of every other evaluation with this seed
/// ([`Team`]); each controller's generator is seeded per episode by [`controller_seed`].
pub fn evaluate_controllers(model: &Model, blobs: &[(usize, Vec<u8>)], objective: Objective, samples: usize, seed: u64) -> Result<Evaluation> {
    Ok(Evaluation::from_outcomes(model, objective, &controller_outcomes(model, blobs, objective, samples, seed)?))
}

/// The per-episode outcomes behind [`evaluate_controllers`], in episode order.
pub fn controller_outcomes(model: &Model, blobs: &[(usize, Vec<u8>)], objective: Objective, samples: usize, seed: u64) -> Result<Vec<Outcome>> {
    let members: Vec<(usize, Deployed)> = blobs.iter().map(|(sensor, blob)| (*sensor, Deployed::Blob(blob))).collect();
    deployed_outcomes(model, &members, objective, samples, seed)
}

/// How one sensor of a [`deployed_outcomes`] team acts.
#[derive(Clone, Copy)]
pub enum Deployed<'a> {
    /// Its controller blob, run by the `runtime` crate.
    Blob(&'a [u8]),
    /// A policy on the host, drawing its view with one uniform from its sensor's stream per step as
    /// every evaluation of trained policies does ([`crate::policy::team::PolicyTeam`]): a trained
    /// LSTM acts here exactly as in the plan's own evaluation of the same seed.
    Policy(&'a dyn SensingPolicy),
}

/// The per-episode outcomes of a team whose sensors (model positions) act each as `members` says:
/// with every member a [`Deployed::Blob`] this is [`controller_outcomes`], with every member a trained
/// LSTM it is the plan's evaluation, and in between it tells what one sensor's blob costs beside the
/// others' trained policies, paired on the same episodes.
pub fn deployed_outcomes(model: &Model, members: &[(usize, Deployed)], objective: Objective, samples: usize, seed: u64) -> Result<Vec<Outcome>> {
    let team = DeployedTeam::new(model, members)?;
    crate::evaluation::team_outcomes(model, objective, || team.clone(), samples, seed, &crate::progress::Quiet)
}

/// One member of a [`DeployedTeam`] with its per-episode state.
#[derive(Clone)]
enum Member<'a> {
    /// A blob's controller, where the sensor stands, and the view it picked for the next step.
    Blob { controller: runtime::Controller<'a>, pose: SensorPose, next: ViewAction },
    /// A host policy and its memory.
    Policy { policy: &'a dyn SensingPolicy, memory: Vec<f32> },
}

/// [`deployed_outcomes`]'s team: each controller is seeded by [`controller_seed`], draws its views
/// with its own generator (its stream's [`step_uniform`] unused), and must read every front-end reading
/// as the model's observation.
#[derive(Clone)]
struct DeployedTeam<'a> {
    model: &'a Model,
    sensors: Vec<usize>,
    members: Vec<Member<'a>>,
}

impl<'a> DeployedTeam<'a> {
    fn new(model: &'a Model, members: &[(usize, Deployed<'a>)]) -> Result<Self> {
        let built = members
            .iter()
            .map(|&(sensor, how)| match how {
                Deployed::Blob(blob) => {
                    let id = model.sensors()[sensor].id;
                    let expected = runtime::Expected { scenario_fingerprint: Some(model.fingerprint()), sensor_id: Some(id) };
                    let controller = runtime::Controller::from_blob_expecting(blob, expected).map_err(|e| anyhow::anyhow!("blob of sensor {id}: {e}"))?;
                    shared::world::check_blob_pose(model, sensor, &controller.body().pose, controller.body().view_radius).map_err(|e| anyhow::anyhow!("blob of sensor {id}: {e}"))?;
                    Ok(Member::Blob { controller, pose: sensor_pose(model, sensor), next: ViewAction::NW })
                }
                Deployed::Policy(policy) => Ok(Member::Policy { policy, memory: vec![0.0; policy.memory_len()] }),
            })
            .collect::<Result<_>>()?;
        Ok(DeployedTeam { model, sensors: members.iter().map(|m| m.0).collect(), members: built })
    }
}

impl Team for DeployedTeam<'_> {
    type Error = anyhow::Error;
    fn sensors(&self) -> &[usize] {
        &self.sensors
    }
    fn begin(&mut self, _: u64, streams: &mut [Stream]) -> Result<()> {
        for (member, rng) in self.members.iter_mut().zip(streams) {
            match member {
                Member::Blob { controller, next, .. } => *next = controller.reset(controller_seed(rng)),
                Member::Policy { policy, memory } => policy.reset(memory),
            }
        }
        Ok(())
    }
    fn act(&mut self, _: usize, streams: &mut [Stream], views: &mut [Option<ViewAction>]) -> Result<()> {
        for ((v, member), rng) in views.iter_mut().zip(&self.members).zip(streams) {
            let u = step_uniform(rng);
            *v = Some(match member {
                Member::Blob { next, .. } => *next,
                Member::Policy { policy, memory } => draw_action(&policy.action_probabilities(memory), u),
            });
        }
        Ok(())
    }
    fn observe(&mut self, _: usize, views: &[Option<ViewAction>], observations: &[Option<Observation>], _: &mut [bool]) -> Result<()> {
        for (k, member) in self.members.iter_mut().enumerate() {
            let (Some(a), Some(o)) = (views[k], observations[k]) else { bail!("sensor {}: every member acts at every step", self.model.sensors()[self.sensors[k]].id) };
            match member {
                Member::Blob { controller, pose, next } => {
                    let id = self.model.sensors()[self.sensors[k]].id;
                    let out = controller.step(reading_for(self.model, pose, o)).map_err(|err| anyhow::anyhow!("sensor {id}: {err:?}"))?;
                    if out.observation != o {
                        bail!("sensor {id}: the runtime read {o:?} as {:?}", out.observation);
                    }
                    *next = out.action;
                }
                Member::Policy { policy, memory } => policy.observe(memory, a, o),
            }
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
