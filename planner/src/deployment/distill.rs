//! Distilling a trained LSTM policy into a finite-state controller (FSC)
//! small enough for a microcontroller.
//!
//! Method:
//! 1. **Nodes.** Roll the LSTM out alone (its behaviour depends only on its own
//!    history) over `rollouts` episodes and cluster the hidden states it visits
//!    with k-means (k-means++ seeding from the given seed) into at most
//!    `max_nodes` nodes. Every rollout starts from the same state, whose
//!    cluster is the initial node; k-means does not reserve that state a node
//!    of its own, so later hidden states may share the initial node.
//! 2. **Transitions.** For every node and every token the sensor can receive
//!    (a view and nothing, or a view and a cell of its quadrant: the entries
//!    of the blob's class table, [`shared::blob::class_entry`]), run one LSTM
//!    step from the node's mean hidden and cell state and take the nearest
//!    node: a next-node vector per token, defined for every token, seen or not.
//! 3. **Classes.** Tokens with identical next-node vectors are merged
//!    losslessly. If more than `max_classes` groups remain, the
//!    `max_classes` most frequent in the rollouts keep their own class and
//!    every other token joins the class whose vector is nearest in
//!    visit-weighted Hamming distance.
//! 4. **Actions.** Each node's action distribution is the mean LSTM
//!    distribution over the rollout states in it, quantised to units of
//!    1/65535 by largest remainder.
//!
//! 5. **Static policies** (the default, sized distillation only). A sensor whose controller, beside
//!    the others' trained LSTMs, loses clearly more than its policy of the plan's best static
//!    assignment ([`holds_view`], decided on episodes of their own) is deployed with the controller
//!    that plays that policy instead ([`Fsc::playing`]: one node holding a view, or four sweeping); and
//!    where the team of blobs still loses clearly to the static assignment, every sensor is. A
//!    controller that reacts is kept unless the data say a static policy is better, and what is
//!    deployed is never clearly worse than the static views.
//!
//! Fidelity is measured, not assumed: [`fidelity`] compares the FSC with the
//! LSTM on held-out rollouts (same histories), and the plan-level entropy is
//! compared in the `distill` command.

use anyhow::Result;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use shared::blob::{encode, entry_symbol, symbols_per_view, ControllerBody, HIDDEN, PROBABILITY_ONE};
use shared::model::Model;
use shared::run::RunDir;
use shared::world::{derive_seed, sensor_pose, Estimate, Evaluation, Outcome, Score, SeedPurpose};
use shared::{Observation, ViewAction};

use crate::deployment::controllers::{controller_outcomes, deployed_outcomes, Deployed};
use crate::training::lstm::{FrozenLstm, Lstm, ACTIONS};
use crate::policy::SensingPolicy;
use crate::training::rollout::Rollout;
use crate::training::episodes::Pool;

/// Distillation settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct DistillConfig {
    /// Largest number of nodes (1..=255).
    pub max_nodes: usize,
    /// Largest number of observation classes (1..=255).
    pub max_classes: usize,
    /// Rollout episodes for clustering.
    pub rollouts: usize,
    /// Seed of the rollouts and of k-means.
    pub seed: u64,
}

/// A finite-state controller, in plain tables.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Fsc {
    /// Number of nodes.
    pub node_count: usize,
    /// Number of classes.
    pub class_count: usize,
    /// Node before the first step.
    pub initial_node: usize,
    /// Radius of the sensor's views.
    pub view_radius: u16,
    /// Class of token `(a, o)` at [`shared::blob::class_entry`]`(pose, view_radius, a, o)`.
    pub classes: Vec<u8>,
    /// Next node at `n · class_count + c`.
    pub transitions: Vec<u8>,
    /// Per node: P(NW, NE, SW, SE) in units of 1/65535, summing to 65535.
    pub probabilities: Vec<[u16; ViewAction::COUNT]>,
}

impl Fsc {
    /// The four-node controller of sensor position `sensor` that sweeps its views clockwise, one a
    /// step, as [`crate::policy::Cycle`] does, whatever it reads.
    pub fn sweeping(model: &Model, sensor: usize) -> Fsc {
        Fsc::taking_in_turn(model, sensor, &crate::policy::CLOCKWISE)
    }

    /// The controller of sensor position `sensor` that takes `views` in turn from the first, one a
    /// step, whatever it reads: one node per view and one class for every reading it can make.
    fn taking_in_turn(model: &Model, sensor: usize, views: &[ViewAction]) -> Fsc {
        let (_, hidden) = class_table_entries(model, sensor);
        Fsc {
            node_count: views.len(),
            class_count: 1,
            initial_node: 0,
            view_radius: model.sensors()[sensor].radius,
            classes: hidden.iter().map(|&h| if h { HIDDEN } else { 0 }).collect(),
            transitions: (0..views.len()).map(|n| ((n + 1) % views.len()) as u8).collect(),
            probabilities: views
                .iter()
                .map(|view| {
                    let mut p = [0; ViewAction::COUNT];
                    p[view.index()] = PROBABILITY_ONE;
                    p
                })
                .collect(),
        }
    }

    /// The controller that plays sensor position `sensor`'s `policy` of a static assignment: a fixed
    /// view ([`holding`](Self::holding)) or the clockwise sweep ([`sweeping`](Self::sweeping)); `None`
    /// for a policy that draws its views.
    pub fn playing(model: &Model, sensor: usize, policy: crate::policy::SimplePolicy) -> Option<Fsc> {
        match policy {
            crate::policy::SimplePolicy::Fixed(view) => Some(Fsc::holding(model, sensor, view)),
            crate::policy::SimplePolicy::Cycle => Some(Fsc::sweeping(model, sensor)),
            crate::policy::SimplePolicy::Uniform => None,
        }
    }

    /// The bytes of the largest blob a controller of at most `max_nodes` nodes and `max_classes` classes
    /// (each at most 255) can have for sensor position `sensor` of `model`: the tables' sizes are those
    /// counts', and nothing else in a blob depends on them.
    pub fn largest_blob_bytes(model: &Model, sensor: usize, max_nodes: usize, max_classes: usize) -> usize {
        let (nodes, classes) = (max_nodes.clamp(1, 255), max_classes.clamp(1, 255));
        let view_radius = model.sensors()[sensor].radius;
        let fsc = Fsc {
            node_count: nodes,
            class_count: classes,
            initial_node: 0,
            view_radius,
            classes: vec![0; ViewAction::COUNT * symbols_per_view(view_radius)],
            transitions: vec![0; nodes * classes],
            probabilities: vec![[0; ViewAction::COUNT]; nodes],
        };
        fsc.to_blob(model, sensor).len()
    }

    /// The one-node controller of sensor position `sensor` that always takes `view`: it reads every
    /// reading the sensor can make (and refuses, as a distilled one does, cells its views never hold).
    pub fn holding(model: &Model, sensor: usize, view: ViewAction) -> Fsc {
        Fsc::taking_in_turn(model, sensor, &[view])
    }

    /// The blob for sensor position `sensor` of `model`.
    pub fn to_blob(&self, model: &Model, sensor: usize) -> Vec<u8> {
        let s = &model.sensors()[sensor];
        let probabilities: Vec<u8> = self.probabilities.iter().flat_map(|r| r.iter().flat_map(|p| p.to_le_bytes())).collect();
        encode(&ControllerBody {
            scenario_fingerprint: model.fingerprint(),
            sensor_id: s.id,
            pose: sensor_pose(model, sensor),
            view_radius: self.view_radius,
            node_count: self.node_count as u8,
            class_count: self.class_count as u8,
            initial_node: self.initial_node as u8,
            classes: &self.classes,
            transitions: &self.transitions,
            probabilities: &probabilities,
        })
    }
}

/// Hidden states, cell states, action distributions and next tokens visited by the LSTM.
struct Visits {
    hidden: Vec<f32>,
    cell: Vec<f32>,
    probs: Vec<f32>,
    /// Class-table entry of the token fed after each visit (`u32::MAX` after the last step).
    next_token: Vec<u32>,
}

fn visits(model: &Model, sensor: usize, lstm: &Lstm, episodes: usize, seed: u64) -> Visits {
    let pool = Pool::generate(model, seed, &[], 0, episodes);
    let hd = lstm.shape().hidden;
    // The network's own tokens: token 1 + e is class-table entry e.
    let tokens = lstm.shape().tokens;
    let mut v = Visits { hidden: Vec::new(), cell: Vec::new(), probs: Vec::new(), next_token: Vec::new() };
    let chunk = 256;
    let mut rollout = Rollout::default();
    for start in (0..episodes).step_by(chunk) {
        let len = chunk.min(episodes - start);
        rollout.run(model, lstm, sensor, pool.seed(), pool.episode_index(start)..pool.episode_index(start + len), |b, t| pool.state(start + b, t));
        for t in 0..model.horizon() {
            let (h, c) = (rollout.trace.hidden(t), rollout.trace.cell_state(t));
            for b in 0..len {
                v.hidden.extend_from_slice(&h[b * hd..(b + 1) * hd]);
                v.cell.extend_from_slice(&c[b * hd..(b + 1) * hd]);
                let p = &rollout.trace.probs[(t * len + b) * ACTIONS..(t * len + b + 1) * ACTIONS];
                v.probs.extend_from_slice(p);
                let i = t * len + b;
                let entry = || tokens.token(rollout.record.actions[i], rollout.record.observations[i]) - 1;
                v.next_token.push(if t + 1 < model.horizon() { entry() } else { u32::MAX });
            }
        }
    }
    v
}

fn distance2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

fn nearest(point: &[f32], centroids: &[f32], dim: usize) -> usize {
    let mut best = (0, f32::INFINITY);
    for (k, c) in centroids.chunks_exact(dim).enumerate() {
        let d = distance2(point, c);
        if d < best.1 {
            best = (k, d);
        }
    }
    best.0
}

/// k-means with k-means++ seeding; returns centroids (`k × dim`) and assignments.
fn kmeans(points: &[f32], dim: usize, k: usize, rng: &mut ChaCha8Rng) -> (Vec<f32>, Vec<usize>) {
    let n = points.len() / dim;
    let point = |i: usize| &points[i * dim..(i + 1) * dim];
    let mut centroids: Vec<f32> = point(rng.random_range(0..n)).to_vec();
    let mut d2: Vec<f32> = (0..n).map(|i| distance2(point(i), &centroids)).collect();
    while centroids.len() / dim < k {
        let total: f64 = d2.iter().map(|&x| x as f64).sum();
        if total <= 0.0 {
            break; // Fewer distinct points than k.
        }
        let mut u = rng.random::<f64>() * total;
        let mut pick = n - 1;
        for (i, &x) in d2.iter().enumerate() {
            u -= x as f64;
            if u <= 0.0 && x > 0.0 {
                pick = i;
                break;
            }
        }
        let c = point(pick).to_vec();
        for (i, d) in d2.iter_mut().enumerate() {
            *d = d.min(distance2(point(i), &c));
        }
        centroids.extend(c);
    }
    let k = centroids.len() / dim;
    let mut assign = vec![0usize; n];
    for _ in 0..50 {
        let mut changed = false;
        for (i, slot) in assign.iter_mut().enumerate() {
            let a = nearest(point(i), &centroids, dim);
            changed |= a != *slot;
            *slot = a;
        }
        let mut sums = vec![0.0f64; k * dim];
        let mut counts = vec![0usize; k];
        for i in 0..n {
            counts[assign[i]] += 1;
            for (s, &x) in sums[assign[i] * dim..(assign[i] + 1) * dim].iter_mut().zip(point(i)) {
                *s += x as f64;
            }
        }
        for j in 0..k {
            if counts[j] > 0 {
                for (c, s) in centroids[j * dim..(j + 1) * dim].iter_mut().zip(&sums[j * dim..(j + 1) * dim]) {
                    *c = (*s / counts[j] as f64) as f32;
                }
            }
        }
        if !changed {
            break;
        }
    }
    (centroids, assign)
}

/// Quantises a distribution to four `u16` summing to 65535 (largest remainder).
pub fn quantise(p: [f64; ViewAction::COUNT]) -> [u16; ViewAction::COUNT] {
    let total: f64 = p.iter().sum();
    let scaled: Vec<f64> = p.iter().map(|x| x / total * PROBABILITY_ONE as f64).collect();
    let mut q = [0u16; ViewAction::COUNT];
    for i in 0..ViewAction::COUNT {
        q[i] = scaled[i].floor() as u16;
    }
    let mut rest = PROBABILITY_ONE as i64 - q.iter().map(|&x| x as i64).sum::<i64>();
    let mut order: Vec<usize> = (0..ViewAction::COUNT).collect();
    order.sort_by(|&a, &b| (scaled[b] - scaled[b].floor()).total_cmp(&(scaled[a] - scaled[a].floor())).then(a.cmp(&b)));
    for &i in order.iter().cycle() {
        if rest == 0 {
            break;
        }
        q[i] += 1;
        rest -= 1;
    }
    q
}

/// `next[e][k]`: the node reached from node `k` (its centroid's hidden state, its mean cell state
/// over its `visits`) on the token of class-table entry `e` (`None`: an entry nothing reaches, which
/// stays at node 0).
fn next_nodes(frozen: &FrozenLstm, centroids: &[f32], cell: &[f64], visits: &[usize], symbols: &[Option<(ViewAction, Observation)>]) -> Vec<Vec<u8>> {
    let (hd, nodes) = (frozen.lstm().shape().hidden, visits.len());
    let mut next = vec![vec![0u8; nodes]; symbols.len()];
    let mut memory = vec![0.0f32; frozen.memory_len()];
    for k in 0..nodes {
        for (row, symbol) in next.iter_mut().zip(symbols) {
            let Some((a, o)) = *symbol else { continue };
            memory[..hd].copy_from_slice(&centroids[k * hd..(k + 1) * hd]);
            for (m, c) in memory[hd..2 * hd].iter_mut().zip(&cell[k * hd..(k + 1) * hd]) {
                *m = (*c / visits[k].max(1) as f64) as f32;
            }
            frozen.observe(&mut memory, a, o);
            row[k] = nearest(&memory[..hd], centroids, hd) as u8;
        }
    }
    next
}

/// The token of each class-table entry of sensor position `sensor` (`None` for quadrant cells off the
/// grid, which nothing reaches), and whether the entry is one the sensor never observes.
fn class_table_entries(model: &Model, sensor: usize) -> (Vec<Option<(ViewAction, Observation)>>, Vec<bool>) {
    let (pose, radius) = (sensor_pose(model, sensor), model.sensors()[sensor].radius);
    let symbols: Vec<Option<(ViewAction, Observation)>> = (0..ACTIONS * symbols_per_view(radius)).map(|e| entry_symbol(&pose, radius, e)).collect();
    // With line of sight, a quadrant cell on the grid that the view does not hold is never observed
    // either, and the blob says so ([`HIDDEN`]) so that a runtime refuses a reading there.
    let hidden = symbols
        .iter()
        .map(|symbol| match *symbol {
            Some((a, o)) if model.line_of_sight() => o.cell().is_some_and(|c| model.sensors()[sensor].view_cells(a).binary_search(&c).is_err()),
            _ => false,
        })
        .collect();
    (symbols, hidden)
}

/// Distils `lstm`, the policy of sensor position `sensor`.
pub fn distill(model: &Model, sensor: usize, lstm: &Lstm, config: &DistillConfig) -> Fsc {
    let hd = lstm.shape().hidden;
    let v = visits(model, sensor, lstm, config.rollouts, derive_seed(config.seed, SeedPurpose::DistillRollouts, 0));
    let n = v.next_token.len();
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let (centroids, assign) = kmeans(&v.hidden, hd, config.max_nodes.clamp(1, 255), &mut rng);
    let nodes = centroids.len() / hd;
    // Mean cell state, action distribution and visits per node.
    let mut cell = vec![0.0f64; nodes * hd];
    let mut probs = vec![[0.0f64; ViewAction::COUNT]; nodes];
    let mut visits_per_node = vec![0usize; nodes];
    for (i, &k) in assign.iter().enumerate().take(n) {
        visits_per_node[k] += 1;
        for (c, &x) in cell[k * hd..(k + 1) * hd].iter_mut().zip(&v.cell[i * hd..(i + 1) * hd]) {
            *c += x as f64;
        }
        for (p, &x) in probs[k].iter_mut().zip(&v.probs[i * ACTIONS..i * ACTIONS + ViewAction::COUNT]) {
            *p += x as f64;
        }
    }
    // Step 0 of every episode is the start state.
    let initial_node = assign[0];
    let frozen = FrozenLstm::new(lstm.clone());
    let radius = model.sensors()[sensor].radius;
    let (symbols, hidden) = class_table_entries(model, sensor);
    let vocab = symbols.len();
    let next = next_nodes(&frozen, &centroids, &cell, &visits_per_node, &symbols);
    // Token frequencies in the rollouts.
    let mut freq = vec![0usize; vocab];
    for &t in &v.next_token {
        if t != u32::MAX {
            freq[t as usize] += 1;
        }
    }
    // Group identical vectors, most frequent group first (ties: first token); entries off the grid join
    // no group.
    let mut groups: Vec<(Vec<u8>, usize, usize)> = Vec::new(); // (vector, frequency, first token)
    let mut group_of = vec![usize::MAX; vocab];
    for u in (0..vocab).filter(|&u| symbols[u].is_some() && !hidden[u]) {
        match groups.iter().position(|g| g.0 == next[u]) {
            Some(g) => {
                groups[g].1 += freq[u];
                group_of[u] = g;
            }
            None => {
                group_of[u] = groups.len();
                groups.push((next[u].clone(), freq[u], u));
            }
        }
    }
    let mut order: Vec<usize> = (0..groups.len()).collect();
    order.sort_by(|&a, &b| groups[b].1.cmp(&groups[a].1).then(groups[a].2.cmp(&groups[b].2)));
    let max_classes = config.max_classes.clamp(1, 255);
    let kept: Vec<usize> = order.iter().copied().take(max_classes).collect();
    let weight: Vec<f64> = visits_per_node.iter().map(|&c| c as f64 + 1e-3).collect();
    let class_of_group: Vec<usize> = (0..groups.len())
        .map(|g| match kept.iter().position(|&k| k == g) {
            Some(c) => c,
            None => {
                let cost = |c: usize| -> f64 { groups[g].0.iter().zip(&groups[kept[c]].0).zip(&weight).filter(|((a, b), _)| a != b).map(|(_, w)| w).sum() };
                (0..kept.len()).min_by(|&a, &b| cost(a).total_cmp(&cost(b))).expect("at least one class")
            }
        })
        .collect();
    let class_count = kept.len();
    // An entry off the grid is never looked up; it takes its view's null class (entry 0 of its block).
    let per_view = symbols_per_view(radius);
    let class_of = |u: usize| class_of_group[group_of[u]] as u8;
    let classes: Vec<u8> = (0..vocab)
        .map(|u| match (symbols[u], hidden[u]) {
            (Some(_), true) => HIDDEN,
            (Some(_), false) => class_of(u),
            (None, _) => class_of(u - u % per_view),
        })
        .collect();
    let mut transitions = vec![0u8; nodes * class_count];
    for (c, &g) in kept.iter().enumerate() {
        for k in 0..nodes {
            transitions[k * class_count + c] = groups[g].0[k];
        }
    }
    let probabilities = (0..nodes)
        .map(|k| {
            if visits_per_node[k] == 0 {
                quantise([1.0 / ViewAction::COUNT as f64; ViewAction::COUNT])
            } else {
                quantise(probs[k])
            }
        })
        .collect();
    Fsc { node_count: nodes, class_count, initial_node, view_radius: radius, classes, transitions, probabilities }
}

/// How closely an FSC follows its LSTM.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionFidelity {
    /// Steps where both pick the same most-likely action.
    pub argmax_agreement: f64,
    /// Mean total-variation distance between the two action distributions.
    pub mean_total_variation: f64,
    /// Steps compared.
    pub steps: usize,
}

/// Compares `fsc` with `lstm` on `episodes` held-out rollouts of the LSTM:
/// both see the same history at every step.
pub fn fidelity(model: &Model, sensor: usize, lstm: &Lstm, fsc: &Fsc, episodes: usize, seed: u64) -> ActionFidelity {
    let v = visits(model, sensor, lstm, episodes, seed);
    let horizon = model.horizon();
    let argmax = |p: &[f64]| (0..ViewAction::COUNT).max_by(|&a, &b| p[a].total_cmp(&p[b]).then(b.cmp(&a))).expect("4 actions");
    let (mut agree, mut tv, mut steps) = (0usize, 0.0f64, 0usize);
    // Visits are stored step-major per chunk; regroup into episodes through next_token order.
    let chunk = 256;
    for start in (0..episodes).step_by(chunk) {
        let len = chunk.min(episodes - start);
        let base = start * horizon;
        for b in 0..len {
            let mut node = fsc.initial_node;
            for t in 0..horizon {
                let i = base + t * len + b;
                let lp: Vec<f64> = v.probs[i * ACTIONS..(i + 1) * ACTIONS].iter().map(|&x| x as f64).collect();
                let fp: Vec<f64> = fsc.probabilities[node].iter().map(|&x| x as f64 / PROBABILITY_ONE as f64).collect();
                agree += (argmax(&lp) == argmax(&fp)) as usize;
                tv += 0.5 * lp.iter().zip(&fp).map(|(a, b)| (a - b).abs()).sum::<f64>();
                steps += 1;
                let entry = v.next_token[i];
                if entry != u32::MAX {
                    let class = fsc.classes[entry as usize] as usize;
                    node = fsc.transitions[node * fsc.class_count + class] as usize;
                }
            }
        }
    }
    ActionFidelity { argmax_agreement: agree as f64 / steps as f64, mean_total_variation: tv / steps as f64, steps }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The team rule fires where the blobs lose clearly to the static assignment, and then deploys it
    /// exactly: here blobs holding the worst fixed views of tiny's sensors against the best ones. Where
    /// the blobs already play the static assignment, where every sensor is held, or where one sensor
    /// cannot play its static policy, it does nothing.
    #[test]
    fn the_team_plays_the_static_assignment_exactly_when_its_blobs_lose_to_it_clearly() {
        use crate::policy::untrained::simple_outcomes;
        use crate::policy::SimplePolicy;
        use shared::world::Objective;
        let model = Model::new(&shared::scenario::builtin("tiny").unwrap()).unwrap();
        let (objective, samples, seed) = (Objective::Type, 2000, 7);
        let sensors: Vec<usize> = (0..model.sensors().len()).collect();
        let assignments: Vec<Vec<ViewAction>> = (0..ViewAction::COUNT.pow(sensors.len() as u32))
            .map(|i| sensors.iter().map(|&s| ViewAction::ALL[i / ViewAction::COUNT.pow(s as u32) % ViewAction::COUNT]).collect())
            .collect();
        let fixed = |views: &[ViewAction]| views.iter().map(|&v| SimplePolicy::Fixed(v)).collect::<Vec<_>>();
        let static_entropies = |views: &[ViewAction]| Outcome::entropies(&simple_outcomes(&model, &sensors, &fixed(views), objective, samples, seed).unwrap());
        let mean = |views: &[ViewAction]| static_entropies(views).iter().sum::<f64>();
        let best = assignments.iter().min_by(|a, b| mean(a).total_cmp(&mean(b))).unwrap().clone();
        let worst = assignments.iter().max_by(|a, b| mean(a).total_cmp(&mean(b))).unwrap().clone();
        let holding = |views: &[ViewAction]| Distilled {
            fscs: sensors.iter().map(|&s| (model.sensors()[s].id, s, Fsc::holding(&model, s, views[s]))).collect(),
            blobs: sensors.iter().map(|&s| (s, Fsc::holding(&model, s, views[s]).to_blob(&model, s))).collect(),
            fsc: None,
        };
        let candidates = |views: &[ViewAction]| -> Vec<Option<StaticCandidate>> {
            sensors.iter().map(|&s| Some((SimplePolicy::Fixed(views[s]), Fsc::holding(&model, s, views[s]), Estimate { mean: 0.0, std_error: 0.0, samples: 0 }))).collect()
        };
        let (beside, lstm) = (vec![static_entropies(&worst); sensors.len()], static_entropies(&best));
        let rule = |size: &mut Distilled, held: &mut [Option<HeldView>], candidates| hold_for_the_team(&model, objective, size, held, candidates, &fixed(&best), &beside, &lstm, samples, seed).unwrap();

        // Blobs on the worst views: the rule fires, with the figure recomputed here, and every sensor
        // then plays its best static view, so the team's outcomes are the static assignment's.
        let mut size = holding(&worst);
        let mut held = vec![None; sensors.len()];
        let fired = rule(&mut size, &mut held, candidates(&best)).expect("the worst views lose to the best");
        let blobs_on_worst = Outcome::entropies(&controller_outcomes(&model, &holding(&worst).blobs, objective, samples, seed).unwrap());
        let recomputed = Estimate::paired_difference(&static_entropies(&best), &blobs_on_worst);
        assert_eq!((fired.mean, fired.std_error), (recomputed.mean, recomputed.std_error));
        assert!(fired.mean < -2.0 * fired.std_error, "{fired:?}");
        for (s, h) in held.iter().enumerate() {
            let h = h.as_ref().expect("every sensor plays its static view");
            assert_eq!((h.view, h.sweeps), (best[s], false));
            assert_eq!(size.blobs[s].1, Fsc::holding(&model, s, best[s]).to_blob(&model, s));
            assert_eq!(h.distilled_beside_trained, Estimate::paired_difference(&beside[s], &lstm));
        }
        let deployed = Outcome::entropies(&controller_outcomes(&model, &size.blobs, objective, samples, seed).unwrap());
        assert_eq!(deployed, static_entropies(&best));

        // Blobs already on the best views: static − blobs is exactly zero, and nothing changes.
        let mut size = holding(&best);
        let mut held = vec![None; sensors.len()];
        assert!(rule(&mut size, &mut held, candidates(&best)).is_none());
        assert!(held.iter().all(Option::is_none));
        // Every sensor already held, or one sensor without a controller for its static policy: not tried.
        let mut size = holding(&worst);
        let mut all_held = vec![Some(HeldView { view: worst[0], sweeps: false, distilled_nodes: 1, distilled_classes: 1, distilled_bytes: 1, distilled_beside_trained: recomputed, held_minus_distilled: recomputed }); sensors.len()];
        assert!(rule(&mut size, &mut all_held, vec![None; sensors.len()]).is_none());
        let mut held = vec![None; sensors.len()];
        let mut one_uniform = candidates(&best);
        one_uniform[0] = None;
        assert!(rule(&mut size, &mut held, one_uniform).is_none());
        assert!(held.iter().all(Option::is_none) && size.blobs == holding(&worst).blobs);
    }

    /// Controllers that play static policies score, episode by episode, exactly as those policies on
    /// the host, beside each other and beside host policies: every team on a seed sees the same
    /// observation noise, so the distillation's differences are paired in it.
    #[test]
    fn static_controllers_score_as_their_policies_episode_by_episode() {
        use crate::deployment::controllers::deployed_outcomes;
        use crate::policy::untrained::simple_outcomes;
        use crate::policy::SimplePolicy;
        use shared::world::Objective;
        for (name, objective) in [("tiny", Objective::Type), ("paper-stoch-small", Objective::Type), ("paper-det-small", Objective::Trajectory)] {
            let model = Model::new(&shared::scenario::builtin(name).unwrap()).unwrap();
            let sensors = [2usize, 0, 1];
            let policies = [SimplePolicy::Fixed(ViewAction::SE), SimplePolicy::Cycle, SimplePolicy::Fixed(ViewAction::NW)];
            let host = simple_outcomes(&model, &sensors, &policies, objective, 300, 5).unwrap();
            let controllers: Vec<Vec<u8>> = sensors.iter().zip(policies).map(|(&s, p)| Fsc::playing(&model, s, p).unwrap().to_blob(&model, s)).collect();
            let all: Vec<(usize, Deployed)> = sensors.iter().zip(&controllers).map(|(&s, b)| (s, Deployed::Blob(b))).collect();
            assert_eq!(deployed_outcomes(&model, &all, objective, 300, 5).unwrap(), host, "{name}: every sensor on its controller");
            let uniform = crate::policy::Uniform;
            let mixed: Vec<(usize, Deployed)> = vec![(sensors[0], Deployed::Blob(&controllers[0])), (sensors[1], Deployed::Policy(&uniform)), (sensors[2], Deployed::Blob(&controllers[2]))];
            let with_uniform = [policies[0], SimplePolicy::Uniform, policies[2]];
            assert_eq!(deployed_outcomes(&model, &mixed, objective, 300, 5).unwrap(), simple_outcomes(&model, &sensors, &with_uniform, objective, 300, 5).unwrap(), "{name}: beside a host policy");
        }
    }

    #[test]
    fn quantisation_sums_to_one() {
        for p in [[0.25; 4], [1.0, 0.0, 0.0, 0.0], [0.1, 0.2, 0.3, 0.4], [1e-9, 0.5, 0.5 - 1e-9, 0.0], [1.0, 1.0, 1.0, 0.0]] {
            let q = quantise(p);
            assert_eq!(q.iter().map(|&x| x as u32).sum::<u32>(), 65535, "{p:?} -> {q:?}");
            let total: f64 = p.iter().sum();
            for i in 0..4 {
                assert!((q[i] as f64 / 65535.0 - p[i] / total).abs() < 2.0 / 65535.0);
            }
        }
    }
}

/// One sensor's distillation result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorFidelity {
    /// Sensor id.
    pub sensor: u32,
    /// Blob path relative to the plan directory.
    pub blob: String,
    /// Nodes.
    pub nodes: usize,
    /// Observation classes.
    pub classes: usize,
    /// Blob size.
    pub bytes: usize,
    /// Agreement with the LSTM on held-out rollouts.
    pub actions: ActionFidelity,
    /// What this blob costs where it matters, beside the others: the plan with this sensor run from
    /// its blob and every other selected sensor on its trained LSTM, minus the plan with all on their
    /// LSTMs, bits, paired on the plan-level comparison's episodes (with one sensor, the plan's ΔH).
    /// Absent in a `fidelity.json` that did not measure it; written as `{"bits", "std_error"}`, so
    /// read back with `samples` 0.
    #[serde(default, skip_serializing_if = "Option::is_none", with = "crate::selection::report::difference_shape::option")]
    pub delta_beside_trained: Option<Estimate>,
    /// Present when the blob holds one view ([`Fsc::holding`]) instead of the distilled controller,
    /// because that controller, beside the others' LSTMs, lost clearly more than holding the sensor's
    /// view of the plan's best static assignment ([`holds_view`]); `nodes`, `classes`, `bytes`,
    /// `actions` and `delta_beside_trained` are then those of the one-view blob.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held_view: Option<HeldView>,
}

/// A sensor deployed playing its policy of the plan's best static assignment (holding one view, or
/// sweeping its views), and the distilled controller it replaced.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeldView {
    /// The view held: the sensor's in the plan's best static assignment; with `sweeps`, the first of
    /// the sweep.
    pub view: ViewAction,
    /// Whether the sensor sweeps its views clockwise ([`crate::policy::Cycle`]) instead of holding one.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub sweeps: bool,
    /// The distilled controller's nodes.
    pub distilled_nodes: usize,
    /// The distilled controller's classes.
    pub distilled_classes: usize,
    /// The distilled controller's blob size.
    pub distilled_bytes: usize,
    /// The distilled controller beside the others' LSTMs, minus all on their LSTMs (as
    /// [`SensorFidelity::delta_beside_trained`]).
    #[serde(with = "crate::selection::report::difference_shape::one")]
    pub distilled_beside_trained: Estimate,
    /// Holding the view minus the distilled controller, each beside the others' LSTMs, paired on the
    /// episodes the choice was made on (not the comparison's).
    #[serde(with = "crate::selection::report::difference_shape::one")]
    pub held_minus_distilled: Estimate,
}

impl HeldView {
    /// What the sensor does in words: `view NW`, or `the clockwise sweep`.
    pub fn policy_words(&self) -> String {
        if self.sweeps {
            "the clockwise sweep".into()
        } else {
            format!("view {:?}", self.view)
        }
    }
}

/// Whether a sensor holds its view instead of its distilled controller, given `held − distilled`, both
/// beside the others' LSTMs and paired on episodes of their own: only when holding is clearly better
/// ([`Estimate::clearly_negative`]), so that noise does not trade a controller that reacts for one that
/// does not.
pub fn holds_view(held_minus_distilled: &Estimate) -> bool {
    held_minus_distilled.clearly_negative()
}

/// The controller sizes [`distill_plan_sized`] tries, `(max_nodes, max_classes)`, in order of their
/// largest tables (`nodes · classes + 8 · nodes` bytes): the first that meets the goal within the byte
/// budget, and does not lose to the static views, is kept ([`distill_plan_sized`]). The rungs between
/// 128 and 255 nodes are there because the default budget falls between them: at a 40×40 site 128 nodes lost 0.016 bits, 192 and 224 nodes (14.0 and 16.3 KB)
/// 0.0079 and 0.0069, 255 nodes (18.5 KB, over 16 KiB) 0.0061; a second 64 classes at 128 nodes
/// changed nothing (docs/results/distillation-at-sites.md).
pub const SIZE_LADDER: [(usize, usize); 9] = [(32, 32), (64, 64), (128, 64), (192, 64), (224, 64), (128, 128), (255, 64), (255, 128), (255, 255)];
/// Default goal: the blobs lose at most this much against the trained LSTMs, bits (paired, held out).
pub const DEFAULT_MAX_DELTA_BITS: f64 = 0.01;
/// Default budget: no blob larger than this, bytes (a small share of a Cortex-M4's flash).
pub const DEFAULT_MAX_BLOB_BYTES: usize = 16 * 1024;

/// What [`distill_plan_sized`] aims for.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SizeGoal {
    /// Largest accepted `fsc − lstm` entropy, bits.
    pub max_delta_bits: f64,
    /// Largest accepted blob, bytes.
    pub max_blob_bytes: usize,
    /// Rollout episodes for clustering.
    pub rollouts: usize,
    /// Seed of the rollouts and of k-means.
    pub seed: u64,
}

/// One size tried.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SizeTrial {
    /// Node budget.
    pub max_nodes: usize,
    /// Class budget.
    pub max_classes: usize,
    /// The largest blob of the plan at this size, bytes; for a size not distilled, the largest it could
    /// make.
    pub largest_blob_bytes: usize,
    /// Whether it was distilled: a size whose largest possible blob is over the budget is not.
    #[serde(default = "distilled_by_default")]
    pub distilled: bool,
    /// `fsc − lstm` entropy, bits (absent when the blobs were over the budget and not evaluated).
    pub delta_entropy_bits: Option<f64>,
    /// Its paired standard error.
    pub delta_std_error: Option<f64>,
    /// `fsc − best static` entropy, paired, bits, and its standard error, on the same episodes (absent
    /// when not evaluated, or for a plan without a comparison).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub minus_best_static: Option<(f64, f64)>,
}

/// A `fidelity.json` without [`SizeTrial::distilled`] distilled every size it tried.
fn distilled_by_default() -> bool {
    true
}

/// How the controllers' size was chosen, and whether the goal was met.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SizeChoice {
    /// The goal.
    pub goal: SizeGoal,
    /// Every size tried, in order.
    pub trials: Vec<SizeTrial>,
    /// Index into `trials` of the size written.
    pub chosen: usize,
    /// Whether the written controllers meet the goal within the budget.
    pub met: bool,
    /// In words: what was chosen and why, or by how much the goal was missed.
    pub verdict: String,
}

/// `fidelity.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FidelityReport {
    /// Settings.
    pub config: DistillConfig,
    /// Per selected sensor.
    pub sensors: Vec<SensorFidelity>,
    /// Episodes of the plan-level comparison.
    pub samples: usize,
    /// Seed of the plan-level comparison (the same robot trajectories for both; the clustering's
    /// rollouts use a seed derived from the distillation's own, so none of these episodes).
    pub seed: u64,
    /// The plan with its LSTM policies.
    pub lstm: Score,
    /// The plan with every sensor run from its blob by the runtime.
    pub fsc: Score,
    /// `fsc − lstm` entropy, bits.
    pub delta_entropy_bits: f64,
    /// Its paired standard error (per episode: the two runs share robot and sensor streams).
    pub delta_std_error: f64,
    /// The plan's best static assignment of the same sensors on the same episodes (absent for plans
    /// without a comparison, and for a fixed size).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_static: Option<Score>,
    /// `fsc − best static` entropy, paired, bits, and its standard error.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub minus_best_static: Option<(f64, f64)>,
    /// How the size was chosen ([`distill_plan_sized`]; absent for a fixed size).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size_choice: Option<SizeChoice>,
    /// Where every sensor plays its policy of the best static assignment because the distilled team,
    /// after the sensors whose static policy beat their controller alone, still lost to it by over two
    /// paired s.e.: static − blobs on the choice's episodes (bits, standard error). Absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held_for_the_team: Option<(f64, f64)>,
}

/// Distils every selected policy of the plan in `dir`: writes
/// `blobs/sensor-<id>.fsc` and `fidelity.json`.
pub fn distill_plan(dir: &std::path::Path, config: &DistillConfig, samples: usize, seed: u64) -> Result<FidelityReport> {
    let _lock = RunDir::new(dir).lock()?;
    let (plan, scenario, policies) = crate::selection::plan::load_plan(dir)?;
    let model = Model::new(&scenario)?;
    let lstm = crate::selection::plan::plan_outcomes(&model, &policies, plan.objective, samples, seed)?;
    let size = distill_size(&model, &policies, config, plan.objective, samples, seed)?;
    write_distilled(dir, &model, plan.objective, &policies, config, size, &lstm, samples, seed, None)
}

/// [`distill_plan`] at the smallest size of [`SIZE_LADDER`] whose blobs lose at most
/// `goal.max_delta_bits` against the LSTMs (paired, on `samples` held-out episodes of `seed`) with no
/// blob over `goal.max_blob_bytes`, and do not lose clearly (over two paired s.e.) to the plan's best
/// static assignment on the same episodes: blobs that keep most of the training's gain may still fall
/// behind views that never move, where the trained policies win little over them. Where every size
/// meeting the goal loses to the static views, the smallest meeting it. Where no size within the
/// budget meets the goal, the one within the
/// budget that loses least is written, and [`SizeChoice::met`] is false with the shortfall in its
/// verdict; where even the smallest is over the budget, the smallest is written. A size after the first
/// whose largest possible blob ([`Fsc::largest_blob_bytes`]) is over the budget is not distilled.
/// `fidelity.json` also holds the plan's best static assignment on the same episodes.
pub fn distill_plan_sized(dir: &std::path::Path, goal: &SizeGoal, samples: usize, seed: u64, progress: &dyn crate::progress::Progress) -> Result<FidelityReport> {
    let _lock = RunDir::new(dir).lock()?;
    let (plan, scenario, policies) = crate::selection::plan::load_plan(dir)?;
    let model = Model::new(&scenario)?;
    let lstm = crate::selection::plan::plan_outcomes(&model, &policies, plan.objective, samples, seed)?;
    let mut trials = Vec::new();
    let mut sized: Vec<Option<Distilled>> = Vec::new();
    let sensors: Vec<usize> = policies.iter().map(|(id, _)| model.sensor_index(*id).expect("plans name scenario sensors")).collect();
    let static_assignment = plan.comparison.as_ref().map(|c| c.assignment.iter().map(|p| p.parse::<crate::policy::SimplePolicy>().map_err(|e| anyhow::anyhow!("plan.json: comparison.assignment {p:?}: {e}"))).collect::<Result<Vec<_>>>()).transpose()?;
    // The best static assignment on the same episodes: a size whose blobs lose to it clearly is passed
    // over while a larger one may not.
    let static_outcomes = match &static_assignment {
        Some(assignment) => Some(crate::policy::untrained::simple_outcomes(&model, &sensors, assignment, plan.objective, samples, seed)?),
        None => None,
    };
    let static_entropies = static_outcomes.as_deref().map(Outcome::entropies);
    progress.start(SIZE_LADDER.len() as u64, "distillation: the smallest controllers that keep the trained quality");
    for (max_nodes, max_classes) in SIZE_LADDER {
        let bound = sensors.iter().map(|&s| Fsc::largest_blob_bytes(&model, s, max_nodes, max_classes)).max().unwrap_or(0);
        if bound > goal.max_blob_bytes && !trials.is_empty() {
            // Distilling a size only to measure blobs that may not fit cost as much as evaluating one
            // (255 nodes: most of a site's distillation), and k-means seldom leaves nodes unused.
            trials.push(SizeTrial { max_nodes, max_classes, largest_blob_bytes: bound, distilled: false, delta_entropy_bits: None, delta_std_error: None, minus_best_static: None });
            sized.push(None);
            progress.advance(1);
            continue;
        }
        let config = DistillConfig { max_nodes, max_classes, rollouts: goal.rollouts, seed: goal.seed };
        let size = distill_size(&model, &policies, &config, plan.objective, 0, seed)?;
        let largest = size.blobs.iter().map(|b| b.1.len()).max().unwrap_or(0);
        let mut trial = SizeTrial { max_nodes, max_classes, largest_blob_bytes: largest, distilled: true, delta_entropy_bits: None, delta_std_error: None, minus_best_static: None };
        progress.advance(1);
        if largest > goal.max_blob_bytes {
            trials.push(trial);
            sized.push(None);
            continue;
        }
        let fsc = controller_outcomes(&model, &size.blobs, plan.objective, samples, seed)?;
        let delta = Estimate::paired_difference(&Outcome::entropies(&fsc), &Outcome::entropies(&lstm));
        (trial.delta_entropy_bits, trial.delta_std_error) = (Some(delta.mean), Some(delta.std_error));
        trial.minus_best_static = static_entropies.as_ref().map(|s| {
            let d = Estimate::paired_difference(&Outcome::entropies(&fsc), s);
            (d.mean, d.std_error)
        });
        let done = meets_both(&trial, goal);
        trials.push(trial);
        sized.push(Some(Distilled { fsc: Some(fsc), ..size }));
        if done {
            break;
        }
    }
    progress.finish();
    // The smallest size that keeps the trained quality and does not lose to the static views; else the
    // smallest that keeps the trained quality; else the one that loses least.
    let met_at = trials.iter().position(|t| meets_both(t, goal)).or_else(|| trials.iter().position(|t| t.delta_entropy_bits.is_some_and(|d| d <= goal.max_delta_bits)));
    let best = trials.iter().enumerate().filter_map(|(i, t)| t.delta_entropy_bits.map(|d| (i, d))).min_by(|a, b| a.1.total_cmp(&b.1)).map(|(i, _)| i);
    let (chosen, met) = match (met_at, best) {
        (Some(i), _) => (i, true),
        (None, Some(i)) => (i, false),
        (None, None) => (0, false),
    };
    let t = &trials[chosen];
    let against_static = match t.minus_best_static {
        Some((m, e)) if meets_both(t, goal) => format!(" and not clearly more than the best static assignment (blobs − static {m:+.4} ± {e:.4})"),
        Some((m, e)) => format!(", though every such size tried loses to the best static assignment (this one by {m:+.4} ± {e:.4})"),
        None => String::new(),
    };
    let verdict = match (met, t.delta_entropy_bits) {
        (true, Some(d)) => format!(
            "{} nodes, {} classes: the smallest size tried whose blobs lose at most {} bits (ΔH {d:+.4} ± {:.4}){against_static}, largest blob {} bytes of at most {}",
            t.max_nodes, t.max_classes, goal.max_delta_bits, t.delta_std_error.unwrap_or(0.0), t.largest_blob_bytes, goal.max_blob_bytes
        ),
        (false, Some(d)) => format!(
            "goal missed: no size within {} bytes loses at most {} bits; the best, {} nodes and {} classes, loses {d:+.4} ± {:.4} bits, {:.4} bits over the goal",
            goal.max_blob_bytes, goal.max_delta_bits, t.max_nodes, t.max_classes, t.delta_std_error.unwrap_or(0.0), d - goal.max_delta_bits
        ),
        _ => format!("goal missed: even {} nodes and {} classes make a blob of {} bytes, over the budget of {}", t.max_nodes, t.max_classes, t.largest_blob_bytes, goal.max_blob_bytes),
    };
    let (max_nodes, max_classes) = (t.max_nodes, t.max_classes);
    let config = DistillConfig { max_nodes, max_classes, rollouts: goal.rollouts, seed: goal.seed };
    let size = match sized.swap_remove(chosen) {
        Some(size) => size,
        None => distill_size(&model, &policies, &config, plan.objective, 0, seed)?,
    };
    let choice = SizeChoice { goal: *goal, trials, chosen, met, verdict };
    write_distilled(dir, &model, plan.objective, &policies, &config, size, &lstm, samples, seed, Some((choice, static_assignment.zip(static_outcomes))))
}

/// Whether a size's blobs lose at most the goal against the LSTMs and do not lose clearly
/// ([`Estimate::clearly_positive`]) to the best static assignment where that is known.
fn meets_both(trial: &SizeTrial, goal: &SizeGoal) -> bool {
    let behind_static = trial.minus_best_static.is_some_and(|(mean, std_error)| Estimate { mean, std_error, samples: 0 }.clearly_positive());
    trial.delta_entropy_bits.is_some_and(|d| d <= goal.max_delta_bits) && !behind_static
}

/// One size's controllers for every selected sensor: (id, model sensor, FSC), their blobs and, once
/// evaluated, their outcomes.
struct Distilled {
    fscs: Vec<(u32, usize, Fsc)>,
    blobs: Vec<(usize, Vec<u8>)>,
    fsc: Option<Vec<Outcome>>,
}

/// Distils every policy at `config`'s size; with `samples > 0` also plays the blobs on `samples`
/// episodes of `seed`.
fn distill_size(model: &Model, policies: &[(u32, Lstm)], config: &DistillConfig, objective: shared::world::Objective, samples: usize, seed: u64) -> Result<Distilled> {
    let fscs: Vec<(u32, usize, Fsc)> = policies
        .par_iter()
        .map(|(id, lstm)| {
            let sensor = model.sensor_index(*id).expect("plans name scenario sensors");
            (*id, sensor, distill(model, sensor, lstm, config))
        })
        .collect();
    let blobs: Vec<(usize, Vec<u8>)> = fscs.iter().map(|(_, sensor, fsc)| (*sensor, fsc.to_blob(model, *sensor))).collect();
    let fsc = if samples > 0 { Some(controller_outcomes(model, &blobs, objective, samples, seed)?) } else { None };
    Ok(Distilled { fscs, blobs, fsc })
}

/// Deploys sensor `k` (in plan order) of `size` playing its static `policy` with `playing` (its
/// [`Fsc::playing`]: a fixed view or the sweep) instead of its distilled controller, recording in `held` what that replaced: its
/// size, and its loss beside the others' LSTMs (`beside`, per episode, against `lstm`) and
/// `held_minus_distilled` as measured for the choice.
fn hold_view(model: &Model, size: &mut Distilled, held: &mut Option<HeldView>, k: usize, (policy, playing, held_minus_distilled): (crate::policy::SimplePolicy, Fsc, Estimate), beside: &[f64], lstm: &[f64]) {
    let sensor = size.fscs[k].1;
    let distilled = &size.fscs[k].2;
    let (view, sweeps) = match policy {
        crate::policy::SimplePolicy::Fixed(view) => (view, false),
        _ => (crate::policy::CLOCKWISE[0], true),
    };
    *held = Some(HeldView {
        view,
        sweeps,
        distilled_nodes: distilled.node_count,
        distilled_classes: distilled.class_count,
        distilled_bytes: size.blobs[k].1.len(),
        distilled_beside_trained: Estimate::paired_difference(beside, lstm),
        held_minus_distilled,
    });
    size.blobs[k].1 = playing.to_blob(model, sensor);
    size.fscs[k].2 = playing;
}

/// A sensor's static policy of the plan's best static assignment, the controller that plays it
/// ([`Fsc::playing`]), and that controller minus its distilled one beside the others' LSTMs on the
/// choice's episodes: what [`hold_view`] needs to deploy it.
type StaticCandidate = (crate::policy::SimplePolicy, Fsc, Estimate);

/// The team rule, after the per-sensor one: where `size`'s blobs (some sensors perhaps already
/// `held`) lose clearly ([`holds_view`]) to the best static `assignment` (in plan order) on `seed`'s
/// `samples` episodes, every sensor not yet held plays its static policy (its `candidates` entry,
/// recorded in `held` with `beside` and `lstm` as [`hold_view`] does), so that what is deployed is the
/// best static assignment; returns static − blobs where it did. It does nothing where every sensor is
/// already held or one cannot play its static policy (`uniform` has no controller: its `candidates`
/// entry is `None`).
#[allow(clippy::too_many_arguments)]
fn hold_for_the_team(
    model: &Model,
    objective: shared::world::Objective,
    size: &mut Distilled,
    held: &mut [Option<HeldView>],
    candidates: Vec<Option<StaticCandidate>>,
    assignment: &[crate::policy::SimplePolicy],
    beside: &[Vec<f64>],
    lstm: &[f64],
    samples: usize,
    seed: u64,
) -> Result<Option<Estimate>> {
    let every_one_playable = held.iter().zip(&candidates).all(|(h, c)| h.is_some() || c.is_some());
    if held.iter().all(Option::is_some) || !every_one_playable {
        return Ok(None);
    }
    let ids: Vec<usize> = size.fscs.iter().map(|f| f.1).collect();
    let fixed = Outcome::entropies(&crate::policy::untrained::simple_outcomes(model, &ids, assignment, objective, samples, seed)?);
    let team = Outcome::entropies(&controller_outcomes(model, &size.blobs, objective, samples, seed)?);
    let static_minus_team = Estimate::paired_difference(&fixed, &team);
    if !holds_view(&static_minus_team) {
        return Ok(None);
    }
    for (k, candidate) in candidates.into_iter().enumerate() {
        if let Some(candidate) = candidate.filter(|_| held[k].is_none()) {
            hold_view(model, size, &mut held[k], k, candidate, &beside[k], lstm);
        }
    }
    Ok(Some(static_minus_team))
}

/// Whether the blobs of the size `choice` chose, with the sensors `holding` their views, meet the goal
/// (their loss `delta`, their largest blob `largest` bytes), and the verdict saying so.
/// With `for_the_team` (static − blobs on the choice's episodes), every sensor plays its static policy
/// because the team of blobs lost to the static views.
fn verdict_with_held_views(choice: &SizeChoice, holding: &[u32], for_the_team: Option<(f64, f64)>, delta: Estimate, largest: usize) -> (bool, String) {
    let goal = &choice.goal;
    let met = delta.mean <= goal.max_delta_bits && largest <= goal.max_blob_bytes;
    let t = &choice.trials[choice.chosen];
    let outcome = if met {
        format!("within the goal of {} bits", goal.max_delta_bits)
    } else if delta.mean > goal.max_delta_bits {
        format!("goal missed by {:.4} bits", delta.mean - goal.max_delta_bits)
    } else {
        "goal missed: a blob is over the budget".to_string()
    };
    let why = match for_the_team {
        Some((m, e)) => format!("the team of distilled controllers lost to the best static assignment by over two paired s.e., static − blobs {m:+.4} ± {e:.4} on episodes of their own"),
        None => "each distilled controller lost more, beside the others' LSTMs, by over two paired s.e.".to_string(),
    };
    let verdict = format!(
        "{} nodes, {} classes ({}), with sensor{} {} playing {} polic{} of the best static assignment instead ({why}): the blobs lose {:+.4} ± {:.4} bits, {outcome}; largest blob {largest} bytes of at most {}",
        t.max_nodes,
        t.max_classes,
        t.delta_entropy_bits.map_or_else(|| "not evaluated alone".to_string(), |d| format!("ΔH {d:+.4} with every blob distilled")),
        if holding.len() == 1 { "" } else { "s" },
        holding.iter().map(|id| id.to_string()).collect::<Vec<_>>().join(", "),
        if holding.len() == 1 { "its" } else { "their" },
        if holding.len() == 1 { "y" } else { "ies" },
        delta.mean,
        delta.std_error,
        goal.max_blob_bytes
    );
    (met, verdict)
}

/// The plan's best static assignment, a policy per selected sensor in plan order, and its outcomes on
/// the episodes the distillation's figures are measured on.
type StaticPlay = (Vec<crate::policy::SimplePolicy>, Vec<Outcome>);

/// Writes one size's blobs and `fidelity.json`. With `choice` (the size chosen, and the plan's best
/// static assignment with its outcomes on `seed`'s `samples` episodes), a sensor whose distilled controller loses clearly more than its static view
/// ([`holds_view`], both beside the others' LSTMs) is deployed holding that view, and the whole team is
/// measured again.
#[allow(clippy::too_many_arguments)]
fn write_distilled(
    dir: &std::path::Path,
    model: &Model,
    objective: shared::world::Objective,
    policies: &[(u32, Lstm)],
    config: &DistillConfig,
    mut size: Distilled,
    lstm: &[Outcome],
    samples: usize,
    seed: u64,
    choice: Option<(SizeChoice, Option<StaticPlay>)>,
) -> Result<FidelityReport> {
    let run = RunDir::new(dir);
    // The same episodes for both (robot and sensor streams), none of them the clustering's.
    let mut fsc = match size.fsc.take() {
        Some(fsc) => fsc,
        None => controller_outcomes(model, &size.blobs, objective, samples, seed)?,
    };
    let lstm_entropies = Outcome::entropies(lstm);
    let frozen: Vec<FrozenLstm> = policies.iter().map(|(_, l)| FrozenLstm::new(l.clone())).collect();
    let positions: Vec<usize> = size.blobs.iter().map(|b| b.0).collect();
    // The per-episode entropies of the plan with sensor `on_blob` (in plan order) run from `blob` and
    // every other selected sensor on its trained LSTM. The LSTMs beside the blob draw from their
    // sensors' streams exactly as in the plan's own evaluation of `seed`, so its difference from the
    // all-LSTM plan is the one blob's.
    let beside_trained = |on_blob: usize, blob: &[u8], seed: u64| -> Result<Vec<f64>> {
        let members: Vec<(usize, Deployed)> =
            positions.iter().zip(&frozen).enumerate().map(|(k, (sensor, policy))| (*sensor, if k == on_blob { Deployed::Blob(blob) } else { Deployed::Policy(policy) })).collect();
        Ok(Outcome::entropies(&deployed_outcomes(model, &members, objective, samples, seed)?))
    };
    let count = size.blobs.len();
    // Per sensor, the plan with that one sensor on its blob; with one sensor that is the all-blob plan.
    let mut beside: Vec<Vec<f64>> = if count == 1 { vec![Outcome::entropies(&fsc)] } else { (0..count).map(|k| beside_trained(k, &size.blobs[k].1, seed)).collect::<Result<_>>()? };
    // The best static assignment, and its outcomes on `seed`'s episodes.
    let (mut size_choice, assignment, static_outcomes) = match choice {
        Some((c, Some((a, o)))) => (Some(c), Some(a), Some(o)),
        Some((c, None)) => (Some(c), None, None),
        None => (None, None, None),
    };
    let mut held: Vec<Option<HeldView>> = vec![None; count];
    // Which sensors hold their view is decided on episodes of their own, so that the figures written
    // (on `seed`'s episodes) are not those the choice was made on.
    let choice_seed = derive_seed(seed, SeedPurpose::DistillHeldViews, 0);
    // Per sensor not yet playing it: its static policy, the controller that plays it, and that minus its
    // distilled controller beside the others' LSTMs.
    let mut candidates: Vec<Option<StaticCandidate>> = vec![None; count];
    for (k, &policy) in assignment.iter().flatten().enumerate() {
        let sensor = size.fscs[k].1;
        let Some(playing) = Fsc::playing(model, sensor, policy) else { continue };
        let blob = playing.to_blob(model, sensor);
        let held_minus_distilled = Estimate::paired_difference(&beside_trained(k, &blob, choice_seed)?, &beside_trained(k, &size.blobs[k].1, choice_seed)?);
        if holds_view(&held_minus_distilled) {
            hold_view(model, &mut size, &mut held[k], k, (policy, playing, held_minus_distilled), &beside[k], &lstm_entropies);
            beside[k] = beside_trained(k, &size.blobs[k].1, seed)?;
        } else {
            candidates[k] = Some((policy, playing, held_minus_distilled));
        }
    }
    let mut held_for_the_team = None;
    if let Some(assignment) = &assignment {
        let was_held: Vec<bool> = held.iter().map(Option::is_some).collect();
        let team_rule = hold_for_the_team(model, objective, &mut size, &mut held, candidates, assignment, &beside, &lstm_entropies, samples, choice_seed)?;
        if let Some(static_minus_team) = team_rule {
            for k in (0..count).filter(|&k| !was_held[k]) {
                beside[k] = beside_trained(k, &size.blobs[k].1, seed)?;
            }
            held_for_the_team = Some((static_minus_team.mean, static_minus_team.std_error));
        }
    }
    if held.iter().any(Option::is_some) {
        fsc = controller_outcomes(model, &size.blobs, objective, samples, seed)?;
    }
    let delta = Estimate::paired_difference(&Outcome::entropies(&fsc), &lstm_entropies);
    if let Some(c) = size_choice.as_mut() {
        let holding: Vec<u32> = size.fscs.iter().zip(&held).filter(|(_, h)| h.is_some()).map(|(f, _)| f.0).collect();
        if !holding.is_empty() {
            let largest = size.blobs.iter().map(|b| b.1.len()).max().unwrap_or(0);
            (c.met, c.verdict) = verdict_with_held_views(c, &holding, held_for_the_team, delta, largest);
        }
    }
    let mut sensors = Vec::new();
    for ((((id, sensor, fsc), ((_, blob), (_, lstm_policy))), beside), held_view) in size.fscs.iter().zip(size.blobs.iter().zip(policies)).zip(&beside).zip(held) {
        shared::run::write_atomically(&run.blob(*id), blob)?;
        // Held-out rollouts: another seed than the clustering's.
        let actions = fidelity(model, *sensor, lstm_policy, fsc, config.rollouts.max(500), derive_seed(config.seed, SeedPurpose::DistillFidelity, 0));
        let delta_beside_trained = Some(Estimate::paired_difference(beside, &lstm_entropies));
        sensors.push(SensorFidelity { sensor: *id, blob: RunDir::blob_name(*id), nodes: fsc.node_count, classes: fsc.class_count, bytes: blob.len(), actions, delta_beside_trained, held_view });
    }
    let (best_static, minus_best_static) = match static_outcomes {
        Some(outcomes) => {
            let d = Estimate::paired_difference(&Outcome::entropies(&fsc), &Outcome::entropies(&outcomes));
            (Some((&Evaluation::from_outcomes(model, objective, &outcomes)).into()), Some((d.mean, d.std_error)))
        }
        None => (None, None),
    };
    let report = FidelityReport {
        config: *config,
        sensors,
        samples,
        seed,
        delta_entropy_bits: delta.mean,
        delta_std_error: delta.std_error,
        lstm: (&Evaluation::from_outcomes(model, objective, lstm)).into(),
        fsc: (&Evaluation::from_outcomes(model, objective, &fsc)).into(),
        best_static,
        minus_best_static,
        size_choice,
        held_for_the_team,
    };
    run.write_json(&run.fidelity_json(), &report)?;
    let mut written: Vec<std::path::PathBuf> = policies.iter().map(|(id, _)| run.blob(*id)).collect();
    written.push(run.fidelity_json());
    run.record(&written)?;
    Ok(report)
}
