//! Sensing policies: what a sensor does next, given its own history.
//!
//! A [`SensingPolicy`] is immutable and shared between threads; everything a
//! policy remembers within an episode lives in a caller-owned memory slice, so
//! one policy object serves any number of parallel episodes without locks or
//! allocation.
//!
//! This folder holds every policy that needs no training and what scores sets of them: the simple
//! ones here, the myopic and lookahead heuristics ([`myopic`]), the Bayes optimum of one sensor
//! ([`optimal`]), the pooled reference ([`pooled`]), the every-view bound ([`bound`]), the untrained
//! baselines a learned policy must beat ([`untrained`]), the one parser of their names ([`named`]) and
//! policies as a team of the world loop ([`team`]). It is not for learned policies (`crate::training`)
//! nor for controllers distilled from them (`crate::deployment`).

pub mod bound;
pub mod myopic;
pub mod named;
pub mod names;
pub mod optimal;
pub mod pooled;
pub mod team;
pub mod untrained;

use std::fmt;
use std::str::FromStr;

use shared::{Observation, ViewAction};

use crate::policy::named::{Expected, PolicyNameError, PolicySpec};

/// A sensor's decision rule `π(a_t | o_{0:t-1}, a_{0:t-1})`.
///
/// Protocol per episode: [`reset`](Self::reset) the memory, then at every step
/// call [`action_probabilities`](Self::action_probabilities), draw an action,
/// observe, and call [`observe`](Self::observe) with both.
pub trait SensingPolicy: Send + Sync {
    /// A name for reports, e.g. `fixed:NW`.
    fn describe(&self) -> String;
    /// Number of `f32` of per-episode memory this policy needs.
    fn memory_len(&self) -> usize;
    /// Puts `memory` (of length [`memory_len`](Self::memory_len)) in the
    /// state before the first step.
    fn reset(&self, memory: &mut [f32]);
    /// The distribution of the next action. Entries are non-negative and sum to one.
    fn action_probabilities(&self, memory: &[f32]) -> [f64; ViewAction::COUNT];
    /// Records the action taken and the observation it produced.
    fn observe(&self, memory: &mut [f32], action: ViewAction, observation: Observation);
}

/// A random view each step, uniformly.
#[derive(Clone, Copy, Debug, Default)]
pub struct Uniform;

impl SensingPolicy for Uniform {
    fn describe(&self) -> String {
        names::UNIFORM.into()
    }
    fn memory_len(&self) -> usize {
        0
    }
    fn reset(&self, _: &mut [f32]) {}
    fn action_probabilities(&self, _: &[f32]) -> [f64; ViewAction::COUNT] {
        [1.0 / ViewAction::COUNT as f64; ViewAction::COUNT]
    }
    fn observe(&self, _: &mut [f32], _: ViewAction, _: Observation) {}
}

/// The same view at every step.
#[derive(Clone, Copy, Debug)]
pub struct Fixed(pub ViewAction);

impl SensingPolicy for Fixed {
    fn describe(&self) -> String {
        format!("{}{}", names::FIXED_PREFIX, self.0)
    }
    fn memory_len(&self) -> usize {
        0
    }
    fn reset(&self, _: &mut [f32]) {}
    fn action_probabilities(&self, _: &[f32]) -> [f64; ViewAction::COUNT] {
        let mut p = [0.0; ViewAction::COUNT];
        p[self.0.index()] = 1.0;
        p
    }
    fn observe(&self, _: &mut [f32], _: ViewAction, _: Observation) {}
}

/// NW, NE, SE, SW, NW, … : a clockwise sweep, one quadrant per step.
#[derive(Clone, Copy, Debug, Default)]
pub struct Cycle;

/// The views of [`Cycle`], in the order it takes them from the first step.
pub const CLOCKWISE: [ViewAction; ViewAction::COUNT] = [ViewAction::NW, ViewAction::NE, ViewAction::SE, ViewAction::SW];

impl SensingPolicy for Cycle {
    fn describe(&self) -> String {
        names::CYCLE.into()
    }
    fn memory_len(&self) -> usize {
        1
    }
    fn reset(&self, memory: &mut [f32]) {
        memory[0] = 0.0;
    }
    fn action_probabilities(&self, memory: &[f32]) -> [f64; ViewAction::COUNT] {
        let mut p = [0.0; ViewAction::COUNT];
        p[CLOCKWISE[memory[0] as usize % CLOCKWISE.len()].index()] = 1.0;
        p
    }
    fn observe(&self, memory: &mut [f32], _: ViewAction, _: Observation) {
        memory[0] = ((memory[0] as usize + 1) % CLOCKWISE.len()) as f32;
    }
}

/// The built-in simple policies, as named on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SimplePolicy {
    /// `uniform`
    Uniform,
    /// `fixed:NW|NE|SW|SE`
    Fixed(ViewAction),
    /// `cycle`
    Cycle,
}

impl SimplePolicy {
    /// The policy object.
    pub fn build(self) -> Box<dyn SensingPolicy> {
        match self {
            SimplePolicy::Uniform => Box::new(Uniform),
            SimplePolicy::Fixed(a) => Box::new(Fixed(a)),
            SimplePolicy::Cycle => Box::new(Cycle),
        }
    }
}

impl fmt::Display for SimplePolicy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.build().describe())
    }
}

impl FromStr for SimplePolicy {
    type Err = PolicyNameError;
    /// A simple policy's name, read by [`named::read`]: any other policy's name is unknown here.
    fn from_str(s: &str) -> Result<Self, PolicyNameError> {
        match named::read(s) {
            Ok(PolicySpec::Simple(p)) => Ok(p),
            Err(e @ PolicyNameError::View { .. }) => Err(e),
            Ok(_) | Err(_) => Err(PolicyNameError::Unknown { name: s.into(), expected: Expected::Simple }),
        }
    }
}

/// The distribution `p` with a share `epsilon` of its probability spread evenly over the views:
/// `(1 − epsilon) · p + epsilon / 4`, what [`Smoothed`] and the warm start's teachers act on.
pub fn smooth(p: [f64; ViewAction::COUNT], epsilon: f64) -> [f64; ViewAction::COUNT] {
    let spread = epsilon / ViewAction::COUNT as f64;
    p.map(|p| (1.0 - epsilon) * p + spread)
}

/// Samples an action from `p` with the uniform draw `u ∈ [0, 1)`.
pub fn draw_action(p: &[f64; ViewAction::COUNT], u: f64) -> ViewAction {
    let mut acc = 0.0;
    let mut last = ViewAction::NW;
    for a in ViewAction::ALL {
        if p[a.index()] <= 0.0 {
            continue;
        }
        acc += p[a.index()];
        last = a;
        if u < acc {
            return a;
        }
    }
    last
}

/// `policy` with a share `epsilon` of every step's probability spread evenly over the views:
/// `(1 − ε) · π + ε / 4`. Imitating it instead of `policy` leaves a learner's policy stochastic, so
/// that the policy gradient still sees, and can move to, the views the teacher never takes.
pub struct Smoothed<'p> {
    policy: &'p dyn SensingPolicy,
    epsilon: f64,
}

impl<'p> Smoothed<'p> {
    /// `policy` smoothed by `epsilon`.
    ///
    /// # Panics
    /// If `epsilon` is not in `[0, 1]`.
    pub fn new(policy: &'p dyn SensingPolicy, epsilon: f64) -> Self {
        assert!((0.0..=1.0).contains(&epsilon), "a smoothing share of {epsilon} is outside [0, 1]");
        Smoothed { policy, epsilon }
    }
}

impl SensingPolicy for Smoothed<'_> {
    fn describe(&self) -> String {
        format!("{} smoothed by {}", self.policy.describe(), self.epsilon)
    }
    fn memory_len(&self) -> usize {
        self.policy.memory_len()
    }
    fn reset(&self, memory: &mut [f32]) {
        self.policy.reset(memory)
    }
    fn action_probabilities(&self, memory: &[f32]) -> [f64; ViewAction::COUNT] {
        smooth(self.policy.action_probabilities(memory), self.epsilon)
    }
    fn observe(&self, memory: &mut [f32], action: ViewAction, observation: Observation) {
        self.policy.observe(memory, action, observation)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smoothing_spreads_its_share_evenly() {
        let ne = Fixed(ViewAction::NE);
        let p = Smoothed::new(&ne, 0.2).action_probabilities(&[]);
        assert!(p.iter().zip([0.05, 0.85, 0.05, 0.05]).all(|(a, b)| (a - b).abs() < 1e-15), "{p:?}");
        assert_eq!(Smoothed::new(&ne, 0.0).action_probabilities(&[]), [0.0, 1.0, 0.0, 0.0]);
        assert_eq!(Smoothed::new(&ne, 1.0).action_probabilities(&[]), [0.25; 4]);
    }

    #[test]
    fn parse_and_behave() {
        assert_eq!("uniform".parse(), Ok(SimplePolicy::Uniform));
        assert_eq!("fixed:sw".parse(), Ok(SimplePolicy::Fixed(ViewAction::SW)));
        assert!("fixed:N".parse::<SimplePolicy>().is_err());
        assert!("greedy".parse::<SimplePolicy>().is_err());
        let c = Cycle;
        let mut m = [0.0f32];
        c.reset(&mut m);
        let mut seen = vec![];
        for _ in 0..5 {
            let a = draw_action(&c.action_probabilities(&m), 0.3);
            seen.push(a);
            c.observe(&mut m, a, Observation::NULL);
        }
        use ViewAction::*;
        assert_eq!(seen, vec![NW, NE, SE, SW, NW]);
        assert_eq!(draw_action(&[0.0, 0.5, 0.0, 0.5], 0.99), SE);
        assert_eq!(draw_action(&[0.0, 0.5, 0.0, 0.5], 0.0), NE);
        assert_eq!(draw_action(&[0.0, 0.5, 0.0, 0.5], 1.0), SE);
    }
}

