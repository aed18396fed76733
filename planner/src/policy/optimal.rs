//! The Bayes-optimal sensing policy of one sensor alone, by dynamic
//! programming over its own history tree.
//!
//! With one sensor its history `h = (a_0, o_0, …, a_{t−1}, o_{t−1})` is the
//! whole record, and the forward filter after `h` is a sufficient statistic,
//! so the optimum satisfies
//! `V(h) = min_a Σ_o P(o | h, a) · V(h·(a, o))` with `V(h) = H(· | h)` at the
//! horizon. The tree grows as `(Σ_a (1 + |view_a|))^T`: this is a reference
//! for tiny scenarios, which refuses, before it starts, any tree whose size
//! bound exceeds a limit.

use shared::filter::{FilterError, ForwardFilter, SensorObservation};
use shared::model::Model;
use shared::world::Objective;
use shared::{Observation, ViewAction};

use crate::policy::SensingPolicy;

/// Why no optimum was computed.
#[derive(Debug, thiserror::Error)]
pub enum OptimalError {
    /// The history tree may hold more filter steps than allowed.
    #[error("sensor {sensor}: the history tree has up to {bound:.3e} nodes (horizon {horizon}, {branching} (view, observation) pairs per step), over the limit of {limit}")]
    TooLarge {
        /// Sensor id.
        sensor: u32,
        /// Upper bound on the tree's nodes.
        bound: f64,
        /// The scenario's horizon.
        horizon: usize,
        /// `Σ_a (1 + |view_a|)`.
        branching: usize,
        /// The limit given.
        limit: usize,
    },
    /// A filter failure (a bug: enumerated observations are possible by construction).
    #[error(transparent)]
    Filter(#[from] FilterError),
}

/// The optimum's value and the policy that reaches it.
#[derive(Clone, Debug)]
pub struct Optimum {
    /// `min_π E[H(· | Y)]`, bits.
    pub entropy_bits: f64,
    /// The policy: a deterministic decision tree over the sensor's history.
    pub policy: TreePolicy,
    /// Filter steps the search took.
    pub nodes_searched: usize,
}

/// A deterministic policy stored as a tree: node 0 is the empty history;
/// each node holds its view and, for every possible observation under that
/// view, the node of the history one step longer.
///
/// Every node index is below `nodes.len()`, which is below 2^24 − 1 so that
/// an index fits in the policy's one `f32` of memory as its bits.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TreePolicy {
    nodes: Vec<TreeNode>,
}

#[derive(Clone, Debug, PartialEq, Eq)]
struct TreeNode {
    action: ViewAction,
    /// Sorted by observation.
    children: Vec<(Observation, u32)>,
}

/// Memory value of a history the tree does not hold (past the horizon, or
/// impossible). Node indices and this value are below 2^24: as `f32` bits
/// they are small non-negative numbers, never NaN, so copies keep them exact.
const OFF_TREE: u32 = (1 << 24) - 1;

impl TreePolicy {
    /// Number of decision nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether the tree is empty (never, for a computed optimum).
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// The first view.
    pub fn first_action(&self) -> ViewAction {
        self.nodes.first().map(|n| n.action).unwrap_or(ViewAction::NW)
    }
}

impl SensingPolicy for TreePolicy {
    fn describe(&self) -> String {
        format!("optimal({} nodes)", self.nodes.len())
    }
    fn memory_len(&self) -> usize {
        1
    }
    fn reset(&self, memory: &mut [f32]) {
        memory[0] = f32::from_bits(0);
    }
    fn action_probabilities(&self, memory: &[f32]) -> [f64; ViewAction::COUNT] {
        let action = self.nodes.get(memory[0].to_bits() as usize).map(|n| n.action).unwrap_or(ViewAction::NW);
        let mut p = [0.0; ViewAction::COUNT];
        p[action.index()] = 1.0;
        p
    }
    fn observe(&self, memory: &mut [f32], action: ViewAction, observation: Observation) {
        let next = self
            .nodes
            .get(memory[0].to_bits() as usize)
            .filter(|n| n.action == action)
            .and_then(|n| n.children.binary_search_by_key(&observation, |c| c.0).ok().map(|i| n.children[i].1))
            .unwrap_or(OFF_TREE);
        memory[0] = f32::from_bits(next);
    }
}

/// A subtree under construction.
struct Subtree {
    action: ViewAction,
    children: Vec<(Observation, Subtree)>,
}

/// The optimum for model sensor `sensor` alone; refuses trees that may hold
/// more than `max_nodes` filter steps.
pub fn optimal(model: &Model, sensor: usize, objective: Objective, max_nodes: usize) -> Result<Optimum, OptimalError> {
    let sm = &model.sensors()[sensor];
    let branching: usize = ViewAction::ALL.iter().map(|&a| 1 + sm.view_cells(a).len()).sum();
    let horizon = model.horizon();
    let bound: f64 = (1..=horizon).map(|t| (branching as f64).powi(t as i32)).sum();
    let limit = max_nodes.min(OFF_TREE as usize - 1);
    if bound > limit as f64 {
        return Err(OptimalError::TooLarge { sensor: sm.id, bound, horizon, branching, limit });
    }
    let mut search = Search { model, sensor, objective, steps: 0 };
    let (value, tree) = search.best(&objective.filter(model))?;
    let mut nodes = Vec::new();
    flatten(tree, &mut nodes);
    Ok(Optimum { entropy_bits: value, policy: TreePolicy { nodes }, nodes_searched: search.steps })
}

struct Search<'m> {
    model: &'m Model,
    sensor: usize,
    objective: Objective,
    steps: usize,
}

impl<'m> Search<'m> {
    /// `V` of the history the filter summarises (it has taken `filter.steps()` steps), and the best subtree.
    fn best(&mut self, filter: &ForwardFilter<'m>) -> Result<(f64, Subtree), FilterError> {
        let mut best: Option<(f64, Subtree)> = None;
        for action in ViewAction::ALL {
            let mut value = 0.0;
            let mut children = Vec::new();
            let observations = std::iter::once(Observation::NULL).chain(self.model.sensors()[self.sensor].view_cells(action).iter().map(|&c| Observation(c + 1)));
            for observation in observations {
                let mut next = filter.clone();
                self.steps += 1;
                match next.step(&[SensorObservation { sensor: self.sensor, action, observation }]) {
                    Ok(()) => {}
                    Err(FilterError::Impossible { .. }) => continue,
                    Err(e) => return Err(e),
                }
                let p = (next.log2_likelihood() - filter.log2_likelihood()).exp2();
                if next.steps() == self.model.horizon() {
                    value += p * self.objective.entropy_bits(&mut next);
                    children.push((observation, None));
                } else {
                    let (v, sub) = self.best(&next)?;
                    value += p * v;
                    children.push((observation, Some(sub)));
                }
            }
            if best.as_ref().is_none_or(|b| value < b.0) {
                let children = children.into_iter().filter_map(|(o, s)| s.map(|s| (o, s))).collect();
                best = Some((value, Subtree { action, children }));
            }
        }
        Ok(best.expect("four views"))
    }
}

/// Appends `tree` depth-first and returns its index.
fn flatten(tree: Subtree, nodes: &mut Vec<TreeNode>) -> u32 {
    let index = nodes.len();
    nodes.push(TreeNode { action: tree.action, children: Vec::new() });
    let children = tree.children.into_iter().map(|(o, sub)| (o, flatten(sub, nodes))).collect();
    nodes[index].children = children;
    index as u32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluation::exact::exact;
    use crate::policy::{Cycle, Fixed, Uniform};
    use crate::policy::team::Participant;
    use shared::scenario::builtin;

    #[test]
    fn the_optimum_is_what_its_policy_achieves_and_beats_every_simple_policy() {
        let model = Model::new(&builtin("tiny").unwrap()).unwrap();
        for sensor in 0..model.sensors().len() {
            for objective in Objective::ALL {
                let opt = optimal(&model, sensor, objective, 1_000_000).unwrap();
                let value = |policy: &dyn SensingPolicy| exact(&model, &[Participant { sensor, policy }], objective, 1_000_000).unwrap().entropy_bits;
                let achieved = value(&opt.policy);
                assert!((achieved - opt.entropy_bits).abs() < 1e-12, "sensor {sensor} {objective}: DP {} vs its policy {achieved}", opt.entropy_bits);
                let simple: Vec<Box<dyn SensingPolicy>> = vec![Box::new(Uniform), Box::new(Cycle), Box::new(Fixed(ViewAction::NW)), Box::new(Fixed(ViewAction::NE)), Box::new(Fixed(ViewAction::SW)), Box::new(Fixed(ViewAction::SE))];
                for p in &simple {
                    assert!(opt.entropy_bits <= value(p.as_ref()) + 1e-12, "sensor {sensor} {objective}: optimum {} above {} {}", opt.entropy_bits, p.describe(), value(p.as_ref()));
                }
            }
        }
    }

    #[test]
    fn trees_too_large_are_refused_before_the_search() {
        let model = Model::new(&builtin("paper-det-small").unwrap()).unwrap();
        let err = optimal(&model, 0, Objective::Type, 10_000_000).unwrap_err().to_string();
        assert!(err.contains("over the limit of 10000000"), "{err}");
    }
}
