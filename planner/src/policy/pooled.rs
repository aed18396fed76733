//! The pooled reference: a set of sensors that share every observation.
//!
//! [`PooledTeam`] runs each member's information-gain policy ([`Myopic`] or [`Lookahead`]) on the
//! belief of everything the whole set has observed so far, instead of on the member's own record. No
//! decentralised policy can be expected to reach it: each sensor would need every other sensor's
//! record at every step, which a trained policy (a function of its sensor's own history) never has.
//! It puts a number on what pooling the records is worth, so that a trained set's distance from the
//! decentralised policies can be read against it. It is not an optimum: each member still picks its
//! view as if the others were not looking in the same step.
//!
//! A key design decision made here is that the pooled belief is kept exactly as each policy keeps its
//! own (the predicted belief in `f32`, each step folded in `f64`, through the policy's own
//! [`BeliefPolicy::observe_all`]), and that each member draws its view from its own stream as a
//! [`crate::policy::team::PolicyTeam`] member does: with one sensor the pooled team is that sensor's policy,
//! to the bit, which is what the tests hold it to.

use std::fmt;
use std::str::FromStr;

use shared::filter::{FilterError, SensorObservation};
use shared::model::Model;
use shared::world::{step_uniform, Objective, Outcome, Stream, Team};
use shared::{Observation, ViewAction};

use crate::evaluation::team_outcomes;
use crate::policy::myopic::{BeliefPolicy, Lookahead, Myopic};
use crate::policy::named::{PolicyNameError, PolicySpec};
use crate::policy::draw_action;
use crate::progress::Progress;

/// Which policy every member of a pooled team runs on the pooled belief.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PooledPolicy {
    /// [`Myopic`]: one step ahead.
    Myopic,
    /// [`Lookahead`] at this depth (at least 2).
    Lookahead(usize),
}

impl PooledPolicy {
    /// The prefix of the policy's name on the command line and in reports.
    pub const PREFIX: &'static str = "pooled:";

    /// What every member runs, as a policy of its own.
    pub fn policy(self) -> PolicySpec {
        match self {
            PooledPolicy::Myopic => PolicySpec::Myopic,
            PooledPolicy::Lookahead(depth) => PolicySpec::Lookahead { depth },
        }
    }
}

impl fmt::Display for PooledPolicy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{}", Self::PREFIX, self.policy())
    }
}

impl FromStr for PooledPolicy {
    type Err = PolicyNameError;
    /// `pooled:` and a policy of [`PolicySpec`] that keeps a belief: `myopic`, `lookahead` or
    /// `lookahead:N`.
    fn from_str(s: &str) -> Result<Self, PolicyNameError> {
        let inner = s.strip_prefix(Self::PREFIX).ok_or_else(|| PolicyNameError::NotPooled(s.into()))?;
        match inner.parse::<PolicySpec>().map_err(|e| PolicyNameError::Pooled { name: s.into(), inner: Box::new(e) })? {
            PolicySpec::Myopic => Ok(PooledPolicy::Myopic),
            PolicySpec::Lookahead { depth } => Ok(PooledPolicy::Lookahead(depth)),
            policy => Err(PolicyNameError::NoBelief { name: s.into(), policy }),
        }
    }
}

/// Members running policy `P` on one pooled belief. Holds that belief (the members' common memory),
/// so one team serves one thread's episodes.
pub struct PooledTeam<P> {
    members: Vec<P>,
    sensors: Vec<usize>,
    memory: Vec<f32>,
    seen: Vec<SensorObservation>,
}

impl<P: BeliefPolicy> PooledTeam<P> {
    /// A team of `members`, the policies of model sensors `sensors` (in that order).
    ///
    /// # Panics
    /// If the two lengths differ, there are no members, or their memories differ in length.
    pub fn new(members: Vec<P>, sensors: Vec<usize>) -> Self {
        assert_eq!(members.len(), sensors.len(), "one policy per sensor");
        let len = members.first().expect("at least one member").memory_len();
        assert!(members.iter().all(|m| m.memory_len() == len), "the members' memories must be alike");
        PooledTeam { members, sensors, memory: vec![0.0; len], seen: Vec::new() }
    }
}

impl<P: BeliefPolicy> Team for PooledTeam<P> {
    type Error = FilterError;
    fn sensors(&self) -> &[usize] {
        &self.sensors
    }
    fn begin(&mut self, _: u64, _: &mut [Stream]) -> Result<(), FilterError> {
        self.members[0].reset(&mut self.memory);
        Ok(())
    }
    fn act(&mut self, _: usize, streams: &mut [Stream], views: &mut [Option<ViewAction>]) -> Result<(), FilterError> {
        for (k, p) in self.members.iter().enumerate() {
            views[k] = Some(draw_action(&p.action_probabilities(&self.memory), step_uniform(&mut streams[k])));
        }
        Ok(())
    }
    fn observe(&mut self, _: usize, views: &[Option<ViewAction>], observations: &[Option<Observation>], _: &mut [bool]) -> Result<(), FilterError> {
        self.seen.clear();
        for (k, &sensor) in self.sensors.iter().enumerate() {
            if let (Some(action), Some(observation)) = (views[k], observations[k]) {
                self.seen.push(SensorObservation { sensor, action, observation });
            }
        }
        self.members[0].observe_all(&mut self.memory, &self.seen);
        Ok(())
    }
}

/// Episodes `0..samples` of `seed` played by model sensors `sensors` as a pooled team of `policy`, and
/// scored, in episode order (the robot's paths are those of any other team on the same seed, so the
/// outcomes pair with theirs).
///
/// # Panics
/// If `sensors` is empty.
pub fn pooled_outcomes(model: &Model, sensors: &[usize], policy: PooledPolicy, objective: Objective, samples: usize, seed: u64, progress: &dyn Progress) -> Result<Vec<Outcome>, FilterError> {
    match policy {
        PooledPolicy::Myopic => team_outcomes(model, objective, || PooledTeam::new(sensors.iter().map(|&s| Myopic::for_objective(model, s, objective)).collect(), sensors.to_vec()), samples, seed, progress),
        PooledPolicy::Lookahead(depth) => {
            let members: Vec<Lookahead> = sensors.iter().map(|&s| Lookahead::for_objective(model, s, depth, objective)).collect();
            team_outcomes(model, objective, || PooledTeam::new(members.clone(), sensors.to_vec()), samples, seed, progress)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluation::outcomes;
    use crate::progress::Quiet;
    use crate::policy::team::{Participant, Recorder};
    use shared::scenario::builtin;
    use shared::world::World;

    /// With one sensor, the pooled team is the sensor's own policy, episode for episode.
    #[test]
    fn one_pooled_sensor_is_its_own_policy() {
        let model = Model::new(&builtin("paper-stoch-large").unwrap()).unwrap();
        let (myopic, lookahead) = (Myopic::new(&model, 4), Lookahead::new(&model, 4));
        for (policy, own) in [(PooledPolicy::Myopic, &myopic as &dyn crate::policy::SensingPolicy), (PooledPolicy::Lookahead(2), &lookahead)] {
            let pooled = pooled_outcomes(&model, &[4], policy, Objective::Type, 300, 7, &Quiet).unwrap();
            let alone = outcomes(&model, &[Participant { sensor: 4, policy: own }], Objective::Type, 300, 7).unwrap();
            assert_eq!(Outcome::entropies(&pooled), Outcome::entropies(&alone), "{policy}");
        }
    }

    /// Each member's view is one of least expected `H(Z)` under the belief of every member's record,
    /// made independently: the world's own exact filter of all of them, pushed one step through the chain.
    #[test]
    fn pooled_members_look_where_the_pooled_belief_says() {
        let model = Model::new(&builtin("paper-stoch-large").unwrap()).unwrap();
        let sensors = [4, 5, 6];
        let myopics: Vec<Myopic> = sensors.iter().map(|&s| Myopic::new(&model, s)).collect();
        let mut team = Recorder { inner: PooledTeam::new(myopics.clone(), sensors.to_vec()), actions: Vec::new(), observations: Vec::new() };
        let mut world = World::new(&model, Objective::Type);
        let mut checked = 0;
        for episode in 0..40 {
            let mut predicted: Vec<Vec<f64>> = vec![model.initial().to_vec()];
            world
                .run(&mut team, 11, episode, |_, filter| {
                    let mut next = vec![0.0; model.state_count()];
                    for (s, &b) in filter.state_posterior().iter().enumerate() {
                        let (to, p) = model.transitions(s);
                        for (&t, &p) in to.iter().zip(p) {
                            next[t as usize] += b * p;
                        }
                    }
                    predicted.push(next);
                })
                .unwrap();
            for (t, views) in team.actions.chunks_exact(sensors.len()).enumerate() {
                let belief = &predicted[t];
                let total: f64 = belief.iter().sum();
                let normalised: Vec<f64> = belief.iter().map(|b| b / total).collect();
                let totals: Vec<f64> = normalised.chunks_exact(model.free_cell_count()).map(|c| c.iter().sum()).collect();
                for (k, m) in myopics.iter().enumerate() {
                    let expected = m.expected_per_view(&normalised, &totals);
                    let least = expected.iter().copied().fold(f64::INFINITY, f64::min);
                    assert!(expected[views[k].index()] <= least + 1e-6, "episode {episode} step {t} sensor {}: {:?} takes {} ({expected:?})", sensors[k], views[k], expected[views[k].index()]);
                    checked += 1;
                }
            }
        }
        assert!(checked > 1000);
        // Pooling changes what the members do: some episodes end otherwise than with each on its own record.
        let pooled = pooled_outcomes(&model, &sensors, PooledPolicy::Myopic, Objective::Type, 40, 11, &Quiet).unwrap();
        let participants: Vec<Participant> = sensors.iter().zip(&myopics).map(|(&sensor, policy)| Participant { sensor, policy }).collect();
        let own = outcomes(&model, &participants, Objective::Type, 40, 11).unwrap();
        assert_ne!(Outcome::entropies(&pooled), Outcome::entropies(&own));
    }

    #[test]
    fn pooled_policies_parse_and_print_alike() {
        for s in ["pooled:myopic", "pooled:lookahead", "pooled:lookahead:3"] {
            assert_eq!(s.parse::<PooledPolicy>().unwrap().to_string(), s);
        }
        for s in ["myopic", "pooled:", "pooled:lookahead:1", "pooled:lookahead:5", "pooled:cycle"] {
            assert!(s.parse::<PooledPolicy>().is_err(), "{s}");
        }
    }
}
