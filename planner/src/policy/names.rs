//! The names policies are known by in files and on the command line, in one place: every policy's
//! `describe` and every reader of names ([`crate::policy::named`]) use these. A leaf: it imports
//! nothing, so any module may name a policy.

/// `uniform`: a random view each step ([`crate::policy::Uniform`]).
pub const UNIFORM: &str = "uniform";
/// `cycle`: a clockwise sweep ([`crate::policy::Cycle`]).
pub const CYCLE: &str = "cycle";
/// What a fixed view's name starts with, before the view: `fixed:NW` ([`crate::policy::Fixed`]).
pub const FIXED_PREFIX: &str = "fixed:";
/// `myopic` ([`crate::policy::myopic::Myopic`]).
pub const MYOPIC: &str = "myopic";
/// `lookahead`: the two-step [`crate::policy::myopic::Lookahead`].
pub const LOOKAHEAD: &str = "lookahead";
/// What a lookahead's name at another depth starts with, before the depth: `lookahead:3`.
pub const LOOKAHEAD_PREFIX: &str = "lookahead:";
/// `optimal` ([`crate::policy::named::PolicySpec::Optimal`]).
pub const OPTIMAL: &str = "optimal";
