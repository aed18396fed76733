//! The every-view bound: a floor under every policy of a set of sensors.
//!
//! This module scores a set as if each of its sensors saw through all four of its views at every step,
//! each view's observation drawn on its own given the robot's state ([`Model::with_every_view`]).
//! Whatever a policy of those sensors observes (one view per sensor and step, chosen from anything it
//! has seen, its own record or the whole set's) is a function of those observations and of the policy's
//! own draws, and conditioning on more cannot raise an expected entropy: `H(Z | Y_π) ≥ H(Z | Y_all)`
//! for every policy `π`, decentralised or not, and the same for the trajectory objective. So the
//! bound closes from below the interval in which the set's optimum lies; the best policy found closes
//! it from above. It is not a policy and no team reaches it unless one view tells as much as four.
//!
//! A key design decision made here is that the bound is played by the world loop itself, as fixed
//! views of the copies of [`Model::with_every_view`], rather than by a filter of its own: the copies'
//! robot is the other rows' robot (the same chain and seed), so a comparison's every row, the bound
//! included, is scored on the same trajectories and paired per episode, and the exact enumeration of
//! [`crate::evaluation::exact`] applies to it unchanged.

use shared::filter::FilterError;
use shared::model::Model;
use shared::world::{Objective, Outcome};
use shared::ViewAction;

use crate::evaluation::outcomes_reporting;
use crate::evaluation::exact::{exact, Exact, ExactError};
use crate::policy::{SensingPolicy, SimplePolicy};
use crate::progress::Progress;
use crate::policy::team::Participant;

/// The bound's name on the command line (`evaluate --policy every-view`) and in comparisons.
pub const EVERY_VIEW: &str = "every-view";

/// The every-view model of `sensors` and one fixed policy per copy, view `k` for copy `k`.
fn every_view(model: &Model, sensors: &[usize]) -> (Model, Vec<Box<dyn SensingPolicy>>) {
    let copies = model.with_every_view(sensors);
    let policies = sensors.iter().flat_map(|_| ViewAction::ALL.map(|a| SimplePolicy::Fixed(a).build())).collect();
    (copies, policies)
}

fn participants<'p>(policies: &'p [Box<dyn SensingPolicy>]) -> Vec<Participant<'p>> {
    policies.iter().enumerate().map(|(sensor, p)| Participant { sensor, policy: p.as_ref() }).collect()
}

/// The every-view bound of model sensors `sensors` on episodes `0..samples` of `seed`, one outcome per
/// episode, as one phase of `progress` labelled with the bound's name.
pub fn every_view_outcomes(model: &Model, sensors: &[usize], objective: Objective, samples: usize, seed: u64, progress: &dyn Progress) -> Result<Vec<Outcome>, FilterError> {
    let (copies, policies) = every_view(model, sensors);
    outcomes_reporting(&copies, &participants(&policies), objective, samples, seed, EVERY_VIEW, progress)
}

/// The every-view bound of model sensors `sensors`, exactly, by enumerating every observation sequence
/// of the copies ([`exact`]); gives up past `max_steps` filter steps.
pub fn every_view_exact(model: &Model, sensors: &[usize], objective: Objective, max_steps: usize) -> Result<Exact, ExactError> {
    let (copies, policies) = every_view(model, sensors);
    exact(&copies, &participants(&policies), objective, max_steps)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluation::outcomes;
    use crate::policy::optimal::optimal;
    use crate::progress::Quiet;
    use shared::scenario::builtin;
    use shared::world::Estimate;

    /// Each sensor of tiny cut to two steps (four copies of five symbols each make 625 joint observations
    /// a step, too many to enumerate over tiny's four): its exact bound is below its exact Bayes optimum
    /// alone, and the Monte-Carlo bound agrees with the exact one, so the copies' observations are
    /// independent given the state, as the filter of the copies assumes (with copies sharing one stream,
    /// views that overlap see the same draws, and sensor 2's sampled bound is 6 s.e. above its exact value).
    #[test]
    fn the_bound_is_below_the_optimum_and_its_samples_average_to_its_exact_value() {
        let mut scenario = builtin("tiny").unwrap();
        scenario.horizon = 2;
        let model = Model::new(&scenario).unwrap();
        for sensor in 0..model.sensors().len() {
            let bound = every_view_exact(&model, &[sensor], Objective::Type, 10_000_000).unwrap();
            let optimum = optimal(&model, sensor, Objective::Type, 10_000_000).unwrap().entropy_bits;
            assert!(bound.entropy_bits <= optimum + 1e-12, "sensor {sensor}: bound {} above the optimum {optimum}", bound.entropy_bits);
            assert!((bound.total_probability - 1.0).abs() < 1e-9);
            let sampled = Estimate::of(every_view_outcomes(&model, &[sensor], Objective::Type, 200_000, 5, &Quiet).unwrap().iter().map(|o| o.entropy_bits));
            assert!(
                (sampled.mean - bound.entropy_bits).abs() < 4.0 * sampled.std_error + 1e-12,
                "sensor {sensor}: sampled {} ± {} against exact {}",
                sampled.mean,
                sampled.std_error,
                bound.entropy_bits
            );
        }
    }

    /// The bound of two paper sensors lies below each of their 16 fixed assignments, paired on the same
    /// episodes by more than three s.e., and its episodes have the other rows' robot (the same true
    /// type, episode for episode).
    #[test]
    fn the_bound_of_a_set_lies_below_each_fixed_assignment_of_it() {
        let model = Model::new(&builtin("paper-stoch-large").unwrap()).unwrap();
        let sensors = [model.sensor_index(4).unwrap(), model.sensor_index(7).unwrap()];
        let bound = every_view_outcomes(&model, &sensors, Objective::Type, 2000, 9, &Quiet).unwrap();
        for a in ViewAction::ALL {
            for b in ViewAction::ALL {
                let policies = [SimplePolicy::Fixed(a).build(), SimplePolicy::Fixed(b).build()];
                let team: Vec<Participant<'_>> = sensors.iter().zip(&policies).map(|(&sensor, p)| Participant { sensor, policy: p.as_ref() }).collect();
                let fixed = outcomes(&model, &team, Objective::Type, 2000, 9).unwrap();
                assert!(fixed.iter().zip(&bound).all(|(f, b)| f.true_type == b.true_type), "the bound's episodes have another robot");
                let d = Estimate::paired_difference(&Outcome::entropies(&bound), &Outcome::entropies(&fixed));
                assert!(d.mean < -3.0 * d.std_error, "{a}, {b}: bound − fixed {} ± {}", d.mean, d.std_error);
            }
        }
    }
}
