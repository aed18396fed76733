//! Every policy a user can name without training one: the simple ones, the
//! myopic heuristic and, for one sensor of a tiny scenario, the Bayes
//! optimum. `--policy` on the command line parses into [`PolicySpec`].
//!
//! The names themselves live here too, with the one reader of them ([`read`]) that every parser of a
//! policy's name goes through, and the one error they give ([`PolicyNameError`]).

use std::fmt;
use std::str::FromStr;

use shared::model::Model;
use shared::world::Objective;

use crate::policy::myopic::{Lookahead, Myopic};
use crate::policy::optimal::{optimal, OptimalError};
use crate::policy::names::{CYCLE, FIXED_PREFIX, LOOKAHEAD, LOOKAHEAD_PREFIX, MYOPIC, OPTIMAL, UNIFORM};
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
            PolicySpec::Myopic => f.write_str(MYOPIC),
            PolicySpec::Lookahead { depth } => f.write_str(&Lookahead::name(*depth)),
            PolicySpec::Optimal => f.write_str(OPTIMAL),
        }
    }
}

impl FromStr for PolicySpec {
    type Err = PolicyNameError;
    fn from_str(s: &str) -> Result<Self, PolicyNameError> {
        match read(s) {
            // Here a fixed view that is none of the four is an unknown policy, with the whole list.
            Err(PolicyNameError::View { .. }) => Err(PolicyNameError::Unknown { name: s.into(), expected: Expected::Any }),
            read => read,
        }
    }
}


/// The one reader of the policy names: `uniform`, `cycle`, `fixed:NW|NE|SW|SE` (the view in any case),
/// `myopic`, `lookahead`, `lookahead:N` (`N` in `2..=`[`MAX_LOOKAHEAD_DEPTH`]) and `optimal`. Every
/// parser of a name ([`PolicySpec`], [`SimplePolicy`], [`crate::policy::pooled::PooledPolicy`]) reads
/// with it, then keeps what its place admits and says what it expected there.
pub fn read(s: &str) -> Result<PolicySpec, PolicyNameError> {
    match s {
        UNIFORM => Ok(PolicySpec::Simple(SimplePolicy::Uniform)),
        CYCLE => Ok(PolicySpec::Simple(SimplePolicy::Cycle)),
        MYOPIC => Ok(PolicySpec::Myopic),
        LOOKAHEAD => Ok(PolicySpec::Lookahead { depth: 2 }),
        OPTIMAL => Ok(PolicySpec::Optimal),
        _ => {
            if let Some(view) = s.strip_prefix(FIXED_PREFIX) {
                view.parse().map(|a| PolicySpec::Simple(SimplePolicy::Fixed(a))).map_err(|view| PolicyNameError::View { name: s.into(), view })
            } else if let Some(n) = s.strip_prefix(LOOKAHEAD_PREFIX) {
                match n.parse() {
                    Ok(depth) if (2..=MAX_LOOKAHEAD_DEPTH).contains(&depth) => Ok(PolicySpec::Lookahead { depth }),
                    _ => Err(PolicyNameError::Depth(s.into())),
                }
            } else {
                Err(PolicyNameError::Unknown { name: s.into(), expected: Expected::Any })
            }
        }
    }
}

/// Which names a place admits, as an error lists them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Expected {
    /// A [`SimplePolicy`].
    Simple,
    /// Any [`PolicySpec`].
    Any,
}

impl fmt::Display for Expected {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Expected::Simple => "uniform, cycle or fixed:NW|NE|SW|SE",
            Expected::Any => "uniform, cycle, fixed:NW|NE|SW|SE, myopic, lookahead, lookahead:N or optimal",
        })
    }
}

/// The pooled policies, as an error lists them.
const POOLED_EXPECTED: &str = "pooled:myopic, pooled:lookahead or pooled:lookahead:N";

/// Why a policy's name did not parse; its text is what follows the option on the command line.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum PolicyNameError {
    /// No policy this place admits has the name.
    #[error("unknown policy '{name}': expected {expected}")]
    Unknown {
        /// The name given.
        name: String,
        /// What the place admits.
        expected: Expected,
    },
    /// `fixed:` and no view (where only a simple policy is admitted).
    #[error("policy '{name}': {view}")]
    View {
        /// The name given.
        name: String,
        /// Why the view did not parse.
        view: shared::ParseViewActionError,
    },
    /// `lookahead:` and no depth a user can name.
    #[error("'{0}': a lookahead's depth is a whole number from 2 to {MAX_LOOKAHEAD_DEPTH}")]
    Depth(String),
    /// A pooled policy's name without `pooled:`.
    #[error("'{0}' is not a pooled policy ({POOLED_EXPECTED})")]
    NotPooled(String),
    /// `pooled:` and no policy's name.
    #[error("'{name}': {inner}")]
    Pooled {
        /// The name given.
        name: String,
        /// Why what follows `pooled:` is no policy.
        inner: Box<PolicyNameError>,
    },
    /// `pooled:` and a policy that keeps no belief to pool.
    #[error("'{name}': {policy} keeps no belief to pool; expected {POOLED_EXPECTED}")]
    NoBelief {
        /// The name given.
        name: String,
        /// The policy it names.
        policy: PolicySpec,
    },
    /// No warm start's teacher has the name (worded as a file's unknown value is).
    #[error("unknown variant `{name}`, expected one of {expected}")]
    Teacher {
        /// The name given.
        name: String,
        /// The teachers' names, quoted, as the reader of the teachers lists them.
        expected: String,
    },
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

    /// What each parser says of a name it refuses, word for word as the command line prints it.
    #[test]
    fn refusals_say_what_was_expected() {
        use crate::policy::pooled::PooledPolicy;
        let spec = |s: &str| s.parse::<PolicySpec>().unwrap_err().to_string();
        let simple = |s: &str| s.parse::<SimplePolicy>().unwrap_err().to_string();
        let pooled = |s: &str| s.parse::<PooledPolicy>().unwrap_err().to_string();
        let all = "uniform, cycle, fixed:NW|NE|SW|SE, myopic, lookahead, lookahead:N or optimal";
        assert_eq!(spec("greedy"), format!("unknown policy 'greedy': expected {all}"));
        assert_eq!(spec("fixed:N"), format!("unknown policy 'fixed:N': expected {all}"));
        assert_eq!(spec("lookahead:9"), "'lookahead:9': a lookahead's depth is a whole number from 2 to 4");
        assert_eq!(simple("fixed:N"), "policy 'fixed:N': expected one of NW, NE, SW, SE");
        assert_eq!(simple("myopic"), "unknown policy 'myopic': expected uniform, cycle or fixed:NW|NE|SW|SE");
        assert_eq!(simple("lookahead:9"), "unknown policy 'lookahead:9': expected uniform, cycle or fixed:NW|NE|SW|SE");
        let expected = "pooled:myopic, pooled:lookahead or pooled:lookahead:N";
        assert_eq!(pooled("myopic"), format!("'myopic' is not a pooled policy ({expected})"));
        assert_eq!(pooled("pooled:cycle"), format!("'pooled:cycle': cycle keeps no belief to pool; expected {expected}"));
        assert_eq!(pooled("pooled:lookahead:5"), "'pooled:lookahead:5': 'lookahead:5': a lookahead's depth is a whole number from 2 to 4");
        assert_eq!(pooled("pooled:"), format!("'pooled:': unknown policy '': expected {all}"));
    }
}
