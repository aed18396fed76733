//! Sensing policies as a [`Team`] of the one world loop ([`shared::world`]).

use shared::filter::FilterError;
use shared::world::{step_uniform, Stream, Team};
use shared::{Observation, ViewAction};

use crate::policy::{draw_action, SensingPolicy};

/// A sensor taking part in an episode: its position in the model and its policy.
#[derive(Clone, Copy)]
pub struct Participant<'p> {
    /// Position of the sensor in [`shared::model::Model::sensors`].
    pub sensor: usize,
    /// Its policy.
    pub policy: &'p dyn SensingPolicy,
}

/// Participants acting through their [`SensingPolicy`]: each draws its view
/// with one uniform from its stream per step. Holds every member's
/// per-episode memory, so one team serves one thread's episodes.
pub struct PolicyTeam<'a, 'p> {
    participants: &'a [Participant<'p>],
    sensors: Vec<usize>,
    memories: Vec<Vec<f32>>,
}

impl<'a, 'p> PolicyTeam<'a, 'p> {
    /// A team of `participants`, in that order.
    pub fn new(participants: &'a [Participant<'p>]) -> Self {
        PolicyTeam {
            participants,
            sensors: participants.iter().map(|p| p.sensor).collect(),
            memories: participants.iter().map(|p| vec![0.0; p.policy.memory_len()]).collect(),
        }
    }
}

impl Team for PolicyTeam<'_, '_> {
    type Error = FilterError;
    fn sensors(&self) -> &[usize] {
        &self.sensors
    }
    fn begin(&mut self, _: u64, _: &mut [Stream]) -> Result<(), FilterError> {
        for (p, m) in self.participants.iter().zip(&mut self.memories) {
            p.policy.reset(m);
        }
        Ok(())
    }
    fn act(&mut self, _: usize, streams: &mut [Stream], views: &mut [Option<ViewAction>]) -> Result<(), FilterError> {
        for (k, p) in self.participants.iter().enumerate() {
            let probs = p.policy.action_probabilities(&self.memories[k]);
            views[k] = Some(draw_action(&probs, step_uniform(&mut streams[k])));
        }
        Ok(())
    }
    fn observe(&mut self, _: usize, views: &[Option<ViewAction>], observations: &[Option<Observation>], _: &mut [bool]) -> Result<(), FilterError> {
        for (k, p) in self.participants.iter().enumerate() {
            if let (Some(a), Some(o)) = (views[k], observations[k]) {
                p.policy.observe(&mut self.memories[k], a, o);
            }
        }
        Ok(())
    }
}

/// A team that records what its members did (each step's views and observations, members in order),
/// for tests that compare it with another run.
#[cfg(test)]
pub(crate) struct Recorder<T> {
    pub inner: T,
    pub actions: Vec<ViewAction>,
    pub observations: Vec<Observation>,
}

#[cfg(test)]
impl<T: Team> Team for Recorder<T> {
    type Error = T::Error;
    fn sensors(&self) -> &[usize] {
        self.inner.sensors()
    }
    fn begin(&mut self, e: u64, streams: &mut [Stream]) -> Result<(), T::Error> {
        self.actions.clear();
        self.observations.clear();
        self.inner.begin(e, streams)
    }
    fn act(&mut self, t: usize, streams: &mut [Stream], views: &mut [Option<ViewAction>]) -> Result<(), T::Error> {
        self.inner.act(t, streams, views)
    }
    fn observe(&mut self, t: usize, views: &[Option<ViewAction>], observations: &[Option<Observation>], fused: &mut [bool]) -> Result<(), T::Error> {
        self.actions.extend(views.iter().map(|v| v.unwrap()));
        self.observations.extend(observations.iter().map(|o| o.unwrap()));
        self.inner.observe(t, views, observations, fused)
    }
}


#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::{Fixed, Uniform};
    use shared::model::Model;
    use shared::scenario::builtin;
    use shared::world::{Objective, World};

    #[test]
    fn robot_trajectory_ignores_the_sensors() {
        let model = Model::new(&builtin("paper-stoch-small").unwrap()).unwrap();
        let (u, f) = (Uniform, Fixed(ViewAction::SE));
        let (both, alone) = ([Participant { sensor: 2, policy: &u }, Participant { sensor: 4, policy: &f }], [Participant { sensor: 4, policy: &f }]);
        let mut world = World::new(&model, Objective::Type);
        for i in 0..20 {
            world.run(&mut PolicyTeam::new(&[]), 5, i, |_, _| ()).unwrap();
            let a = world.states().to_vec();
            world.run(&mut PolicyTeam::new(&both), 5, i, |_, _| ()).unwrap();
            assert_eq!(a, world.states());
            world.run(&mut PolicyTeam::new(&alone), 5, i, |_, _| ()).unwrap();
            assert_eq!(a, world.states());
        }
    }

    /// A batch of episodes scored in passes of the batched filter gets exactly what one episode at a time
    /// gets, whatever the pass length, with an LSTM, the myopic policy and a stochastic one acting.
    #[test]
    fn batched_episodes_score_as_single_ones() {
        let model = Model::new(&builtin("paper-stoch-large").unwrap()).unwrap();
        let config = crate::training::config::TrainConfig { embedding: 8, hidden: 8, ..crate::training::config::TrainConfig::paper(Objective::Type, crate::training::config::Estimator::Paper) };
        let lstm = crate::training::lstm::FrozenLstm::new(crate::training::warm_start::initial_network(&model, &config, 5, 3));
        let (u, m) = (Uniform, crate::policy::myopic::Myopic::new(&model, 4));
        let team = [Participant { sensor: 4, policy: &m }, Participant { sensor: 5, policy: &lstm }, Participant { sensor: 7, policy: &u }];
        let mut world = World::new(&model, Objective::Type);
        let single: Vec<_> = (3..40).map(|e| world.run(&mut PolicyTeam::new(&team), 11, e, |_, _| ()).unwrap()).collect();
        for lanes in [1, 5, 64] {
            let mut filter = shared::batch_filter::BatchFilter::new(&model, lanes);
            let batched = world.run_batch(&mut PolicyTeam::new(&team), 11, 3..40, &mut filter).unwrap();
            assert_eq!(batched.len(), single.len());
            for (b, s) in batched.iter().zip(&single) {
                assert_eq!((b.entropy_bits.to_bits(), b.true_type, b.map_type), (s.entropy_bits.to_bits(), s.true_type, s.map_type), "{lanes} lanes");
            }
        }
    }
}
