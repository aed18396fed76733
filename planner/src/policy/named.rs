//! Every policy a user can name without training one: the simple ones, the
//! myopic heuristic and, for one sensor of a tiny scenario, the Bayes
//! optimum. `--policy` on the command line parses into [`PolicySpec`].

use std::fmt;
use std::str::FromStr;

use shared::model::Model;
use shared::world::Objective;

use crate::policy::myopic::{Lookahead, Myopic};
use crate::policy::optimal::{optimal, OptimalError};
use crate::policy::{SensingPolicy, SimplePolicy};

/// The deepest lookahead a user can name: each step more costs `4 · (1 + |view|)` times the one before
/// (about 15 times at paper size).
pub const MAX_LOOKAHEAD_DEPTH: usize = 4;

/// Largest history tree `optimal` searches when named as a policy.
pub const OPTIMAL_MAX_NODES: usize = 10_000_000;

/// A policy by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PolicySpec {
    /// `uniform`, `cycle`, `fixed:NW|NE|SW|SE`.
    Simple(SimplePolicy),
    /// `myopic`: one-step information gain on the sensor's own history.
    Myopic,
    /// `lookahead` (two steps) or `lookahead:N`: information gain `N` steps ahead on the sensor's own
    /// history; `depth` is in `2..=`[`MAX_LOOKAHEAD_DEPTH`].
    Lookahead {
        /// Observations looked ahead.
        depth: usize,
    },
    /// `optimal`: the sensor's Bayes-optimal policy when it acts alone.
    Optimal,
}

impl PolicySpec {
    /// The policy of model sensor `sensor`.
    ///
    /// # Errors
    /// For `optimal`, when the sensor's history tree is too large to search.
    pub fn build<'m>(self, model: &'m Model, sensor: usize, objective: Objective) -> Result<Box<dyn SensingPolicy + 'm>, OptimalError> {
        Ok(match self {
            PolicySpec::Simple(p) => p.build(),
            PolicySpec::Myopic => Box::new(Myopic::for_objective(model, sensor, objective)),
            PolicySpec::Lookahead { depth } => Box::new(Lookahead::for_objective(model, sensor, depth, objective)),
            PolicySpec::Optimal => Box::new(optimal(model, sensor, objective, OPTIMAL_MAX_NODES)?.policy),
        })
    }
}

impl fmt::Display for PolicySpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PolicySpec::Simple(p) => p.fmt(f),
            PolicySpec::Myopic => f.write_str(Myopic::NAME),
            PolicySpec::Lookahead { depth } => f.write_str(&Lookahead::name(*depth)),
            PolicySpec::Optimal => f.write_str("optimal"),
        }
    }
}

impl FromStr for PolicySpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            s if s == Myopic::NAME => Ok(PolicySpec::Myopic),
            s if s == Lookahead::name(2) => Ok(PolicySpec::Lookahead { depth: 2 }),
            "optimal" => Ok(PolicySpec::Optimal),
            _ => match s.strip_prefix("lookahead:") {
                Some(n) => match n.parse() {
                    Ok(depth) if (2..=MAX_LOOKAHEAD_DEPTH).contains(&depth) => Ok(PolicySpec::Lookahead { depth }),
                    _ => Err(format!("'{s}': a lookahead's depth is a whole number from 2 to {MAX_LOOKAHEAD_DEPTH}")),
                },
                None => s.parse().map(PolicySpec::Simple).map_err(|_| format!("unknown policy '{s}': expected uniform, cycle, fixed:NW|NE|SW|SE, myopic, lookahead, lookahead:N or optimal")),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::SimplePolicy;
    use shared::ViewAction;

    /// Every policy's name reads back as that policy.
    #[test]
    fn names_read_back() {
        let mut specs = vec![PolicySpec::Myopic, PolicySpec::Optimal, PolicySpec::Simple(SimplePolicy::Uniform), PolicySpec::Simple(SimplePolicy::Cycle)];
        specs.extend(ViewAction::ALL.map(|a| PolicySpec::Simple(SimplePolicy::Fixed(a))));
        specs.extend((2..=MAX_LOOKAHEAD_DEPTH).map(|depth| PolicySpec::Lookahead { depth }));
        for spec in specs {
            assert_eq!(spec.to_string().parse::<PolicySpec>(), Ok(spec), "{spec}");
        }
        assert!("lookahead:1".parse::<PolicySpec>().is_err() && "lookahead:2".parse::<PolicySpec>() == Ok(PolicySpec::Lookahead { depth: 2 }));
    }
}
