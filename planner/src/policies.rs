//! Every policy a user can name without training one: the simple ones, the
//! myopic heuristic and, for one sensor of a tiny scenario, the Bayes
//! optimum. `--policy` on the command line parses into [`PolicySpec`].

use std::fmt;
use std::str::FromStr;

use shared::model::Model;
use shared::world::Objective;

use crate::myopic::{Lookahead, Myopic};
use crate::optimal::{optimal, OptimalError};
use crate::policy::{SensingPolicy, SimplePolicy};

/// Largest history tree `optimal` searches when named as a policy.
pub const OPTIMAL_MAX_NODES: usize = 10_000_000;

/// A policy by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PolicySpec {
    /// `uniform`, `cycle`, `fixed:NW|NE|SW|SE`.
    Simple(SimplePolicy),
    /// `myopic`: one-step information gain on the sensor's own history.
    Myopic,
    /// `lookahead`: two-step information gain on the sensor's own history.
    Lookahead,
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
            PolicySpec::Myopic => Box::new(Myopic::new(model, sensor)),
            PolicySpec::Lookahead => Box::new(Lookahead::new(model, sensor)),
            PolicySpec::Optimal => Box::new(optimal(model, sensor, objective, OPTIMAL_MAX_NODES)?.policy),
        })
    }
}

impl fmt::Display for PolicySpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PolicySpec::Simple(p) => p.fmt(f),
            PolicySpec::Myopic => f.write_str("myopic"),
            PolicySpec::Lookahead => f.write_str("lookahead"),
            PolicySpec::Optimal => f.write_str("optimal"),
        }
    }
}

impl FromStr for PolicySpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "myopic" => Ok(PolicySpec::Myopic),
            "lookahead" => Ok(PolicySpec::Lookahead),
            "optimal" => Ok(PolicySpec::Optimal),
            _ => s.parse().map(PolicySpec::Simple).map_err(|_| format!("unknown policy '{s}': expected uniform, cycle, fixed:NW|NE|SW|SE, myopic, lookahead or optimal")),
        }
    }
}
