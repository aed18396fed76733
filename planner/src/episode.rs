//! Sampling episodes: a robot trajectory and each participating sensor's
//! actions and observations.
//!
//! A key design decision made here is that every random draw comes from a
//! ChaCha8 stream keyed by `(seed, role)` and selected by the episode index,
//! where the role is the robot or one sensor id. Episode `i` is therefore the
//! same whichever thread samples it and however many threads there are, and
//! the robot's trajectory in episode `i` does not depend on which sensors
//! watch it or what they do: comparing two sensor sets on the same seed uses
//! common random numbers.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::model::Model;
use shared::{Observation, ViewAction};

use crate::policy::{draw_action, SensingPolicy};

/// Role of the robot's stream; sensor roles are their ids (below 2^32).
pub const ROBOT_ROLE: u64 = 1 << 32;

/// The robot's trajectory `s_0 … s_{T-1}` in episode `index` of `seed`,
/// written into `states`. It depends on nothing else.
pub fn sample_robot(model: &Model, seed: u64, index: u64, states: &mut Vec<usize>) {
    states.clear();
    let mut robot = stream(seed, ROBOT_ROLE, index);
    let mut s = model.sample_initial(&mut robot);
    for t in 0..model.horizon() {
        if t > 0 {
            s = model.sample_next(s, &mut robot);
        }
        states.push(s);
    }
}

/// The random stream of one role in one episode.
pub fn stream(seed: u64, role: u64, episode: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&role.to_le_bytes());
    let mut rng = ChaCha8Rng::from_seed(key);
    rng.set_stream(episode);
    rng
}

/// A sensor taking part in an episode: its position in the model and its policy.
#[derive(Clone, Copy)]
pub struct Participant<'p> {
    /// Position of the sensor in [`Model::sensors`].
    pub sensor: usize,
    /// Its policy.
    pub policy: &'p dyn SensingPolicy,
}

/// One sampled episode. For `n` participants and horizon `T`,
/// `states.len() == T` and `actions`/`observations` hold `T * n` entries,
/// step-major: entry `t * n + k` belongs to participant `k` at step `t`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Episode {
    /// `s_0 … s_{T-1}`.
    pub states: Vec<usize>,
    /// Views chosen.
    pub actions: Vec<ViewAction>,
    /// Observations received.
    pub observations: Vec<Observation>,
}

impl Episode {
    /// The true type.
    pub fn true_type(&self, model: &Model) -> usize {
        model.state_type(self.states[0])
    }
}

/// Reusable per-thread buffers for [`Sampler::sample_into`].
#[derive(Default)]
pub struct Sampler {
    memories: Vec<Vec<f32>>,
    rngs: Vec<ChaCha8Rng>,
}

impl Sampler {
    /// Samples episode `index` of `seed` into `out`, reusing its buffers.
    pub fn sample_into(&mut self, model: &Model, participants: &[Participant<'_>], seed: u64, index: u64, out: &mut Episode) {
        let horizon = model.horizon();
        let n = participants.len();
        sample_robot(model, seed, index, &mut out.states);
        out.actions.clear();
        out.observations.clear();
        self.memories.resize_with(n, Vec::new);
        self.rngs.clear();
        for (k, p) in participants.iter().enumerate() {
            let m = &mut self.memories[k];
            m.resize(p.policy.memory_len(), 0.0);
            p.policy.reset(m);
            self.rngs.push(stream(seed, model.sensors()[p.sensor].id as u64, index));
        }
        for t in 0..horizon {
            let s = out.states[t];
            for (k, p) in participants.iter().enumerate() {
                let rng = &mut self.rngs[k];
                let probs = p.policy.action_probabilities(&self.memories[k]);
                let action = draw_action(&probs, rng.random());
                let o = model.sample_observation(p.sensor, action, s, rng);
                p.policy.observe(&mut self.memories[k], action, o);
                out.actions.push(action);
                out.observations.push(o);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::{Fixed, Uniform};
    use shared::scenario::builtin;

    #[test]
    fn robot_trajectory_ignores_the_sensors() {
        let model = Model::new(&builtin("paper-stoch-small").unwrap()).unwrap();
        let (u, f) = (Uniform, Fixed(ViewAction::SE));
        let mut sampler = Sampler::default();
        let (mut a, mut b, mut c) = (Episode::default(), Episode::default(), Episode::default());
        for i in 0..20 {
            sampler.sample_into(&model, &[], 5, i, &mut a);
            sampler.sample_into(&model, &[Participant { sensor: 2, policy: &u }, Participant { sensor: 4, policy: &f }], 5, i, &mut b);
            sampler.sample_into(&model, &[Participant { sensor: 4, policy: &f }], 5, i, &mut c);
            assert_eq!(a.states, b.states);
            assert_eq!(a.states, c.states);
            // Sensor 4's record is the same with or without sensor 2 beside it.
            let b4: Vec<_> = b.observations.iter().skip(1).step_by(2).collect();
            let c4: Vec<_> = c.observations.iter().collect();
            assert_eq!(b4, c4);
        }
        sampler.sample_into(&model, &[], 6, 0, &mut b);
        sampler.sample_into(&model, &[], 5, 1, &mut c);
        assert!(a.states != b.states || a.states != c.states);
    }
}
