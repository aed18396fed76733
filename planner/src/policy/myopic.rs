//! The one-step information-gain policy: each sensor keeps the posterior
//! over environment states given its own history, and takes the view whose
//! next observation minimises the expected `H(Z)` (for the trajectory objective, the view whose
//! next observation tells most about the robot's state: what it takes off `H(X_e)`).
//!
//! It is decentralised (a sensor sees only its own record, as a trained
//! policy does), so an LSTM can represent it; it is greedy in time, so it
//! ignores what later steps could gain. It is the strongest simple adaptive
//! baseline the trained policies must beat.

use std::cell::RefCell;

use shared::filter::SensorObservation;
use shared::model::Model;
use shared::{Observation, ViewAction};

use shared::world::Objective;

use crate::fastmath::{sum, x_log2_x, x_log2_x_in_place};
use crate::policy::SensingPolicy;

/// The myopic policy of model sensor `sensor`. Per-episode memory: the
/// predicted belief `P(s_t | own history)` over states, as `f32`.
#[derive(Clone, Copy, Debug)]
pub struct Myopic<'m> {
    model: &'m Model,
    sensor: usize,
    objective: Objective,
}

impl Myopic<'_> {
    /// The policy's name, in reports and on the command line.
    pub const NAME: &'static str = crate::policy::names::MYOPIC;
}

impl<'m> Myopic<'m> {
    /// The policy of model sensor `sensor` for the type objective.
    pub fn new(model: &'m Model, sensor: usize) -> Self {
        Self::for_objective(model, sensor, Objective::Type)
    }

    /// The policy of model sensor `sensor` for `objective`: for [`Objective::Type`] the view of least
    /// expected `H(Z)` after its observation; for [`Objective::Trajectory`] the view whose observation
    /// `O_t` has the most mutual information with the state `X_t` given the sensor's history, which,
    /// `O_t` depending on the trajectory through `X_t` alone, is exactly what it takes off
    /// `H(X_e | history)`.
    pub fn for_objective(model: &'m Model, sensor: usize, objective: Objective) -> Self {
        Myopic { model, sensor, objective }
    }

    /// The view of least expected `H(Z)` from the predicted belief `belief` (normalised; ties go to the
    /// lower index): the policy's choice, from a belief kept in `f64` by its caller, or its own `f32`
    /// memory (each number taken as `f64`, which is exact).
    pub fn best_view<T: Copy + Into<f64>>(&self, belief: &[T]) -> ViewAction {
        let nf = self.model.free_cell_count();
        let totals: Vec<f64> = belief.chunks_exact(nf).map(sum).collect();
        least_expected_entropy(self.expected_per_view(belief, &totals))
    }

    /// Folds one step's observations, of any sensors, into the predicted belief `belief` and predicts
    /// the next step (a forward filter's step, dense, in `f64`). A belief the observations rule out
    /// (which a model's own records never do) is left as it was.
    ///
    /// # Panics
    /// If an observation names a cell outside its view.
    pub fn fold(model: &Model, belief: &mut [f64], seen: impl IntoIterator<Item = SensorObservation>) {
        let mut posterior = belief.to_vec();
        for o in seen {
            model.apply_emission(o.sensor, o.action, o.observation, &mut posterior).expect("a recorded observation is in its view");
        }
        let total = sum(&posterior);
        if total <= 0.0 {
            return;
        }
        predict(model, &posterior, total, belief);
    }

    /// `E_o[H(Z | b·o)]` for each view, from the predicted belief `b` and its mass per type.
    pub(crate) fn expected_per_view<T: Copy + Into<f64>>(&self, belief: &[T], totals: &[f64]) -> [f64; ViewAction::COUNT] {
        let nf = self.model.free_cell_count();
        let free = self.view_free_cells();
        self.expected_per_view_from(totals, |a, z, i| belief[z * nf + free[a][i]].into())
    }

    /// Per view (in [`ViewAction::ALL`] order), the free indices of its cells, in view order.
    pub(crate) fn view_free_cells(&self) -> [Vec<usize>; ViewAction::COUNT] {
        let sensor = &self.model.sensors()[self.sensor];
        ViewAction::ALL.map(|a| sensor.view_cells(a).iter().map(|&c| self.model.free_index(c).expect("view cells are free")).collect())
    }

    /// `E_o[H(Z | b·o)]` for each view, from what decides it: the predicted belief's mass per type,
    /// `totals`, and `cell_mass(view, type, i)`, its mass of that type at the view's `i`-th cell (views
    /// by index in [`ViewAction::ALL`]). A caller that keeps the belief elsewhere than in one dense
    /// vector (many episodes side by side, say) reads the masses from there.
    ///
    /// For [`Objective::Trajectory`] the value is instead `E_o[H(X_t | b·o)] − H_b(X_t)`, the expected
    /// change of the state's entropy, `−I(X_t; O_t)` (the view-independent `H_b(X_t)` left out), in
    /// the same scaling by `Σ b`.
    pub(crate) fn expected_per_view_from(&self, totals: &[f64], cell_mass: impl Fn(usize, usize, usize) -> f64) -> [f64; ViewAction::COUNT] {
        let sensor = &self.model.sensors()[self.sensor];
        match self.objective {
            Objective::Trajectory => return ViewAction::ALL.map(|a| state_information_loss(totals, sensor.view_cells(a).len(), sensor.detection, sensor.false_alarm, |z, i| cell_mass(a.index(), z, i))),
            // Below: the type's expected entropy.
            Objective::Type => {}
        }
        let (mut terms, mut missed) = (Vec::new(), vec![0.0; totals.len()]);
        let views = ViewAction::ALL.map(|a| {
            let n = sensor.view_cells(a).len();
            push_entropy_terms(totals, n, sensor.detection, sensor.false_alarm, |z, i| cell_mass(a.index(), z, i), &mut missed, &mut terms);
            n
        });
        x_log2_x_in_place(&mut terms);
        let mut rest = &terms[..];
        views.map(|n| expected_from_terms(&mut rest, n, totals.len()))
    }
}

/// Whether `objective` is the trajectory's, whose value a lookahead adds up step by step (the type's
/// is read once at the end); matched whole, so that another objective must say which it is.
fn is_trajectory(objective: Objective) -> bool {
    match objective {
        Objective::Trajectory => true,
        Objective::Type => false,
    }
}

/// The view of least expected entropy among `expected` (by index in [`ViewAction::ALL`]); ties go to the
/// lower index.
pub(crate) fn least_expected_entropy(expected: [f64; ViewAction::COUNT]) -> ViewAction {
    let mut best = (f64::INFINITY, ViewAction::NW);
    for (h, a) in expected.into_iter().zip(ViewAction::ALL) {
        if h < best.0 {
            best = (h, a);
        }
    }
    best.1
}

/// Appends to `terms` what `E_o[H(Z | b·o)]` sums, for a view of `n` cells with detection `d` and false
/// alarm `q`, from the sums of `b` that decide it: per type its total `totals[z]` and its mass at the
/// view's `i`-th cell, `cell_mass(z, i)`. For a `b` that is not normalised the value is `Σ b` times that
/// of `b / Σ b`.
///
/// With `n` cells in view, nothing is seen with mass `(1 − q)(T_z − d·V_z)` (`V_z` the type's mass in
/// view) and a detection at cell `c` with `d·b_z(c) + (q / n)(T_z − d·V_z)`, exactly the likelihoods of
/// [`Model::apply_emission`] summed; so the cost is `types × n` instead of a pass over every state per
/// observation.
///
/// An observation of masses `t_z` (total `p`) adds `p · H(t / p) = p log2 p − Σ_z t_z log2 t_z`. So the
/// terms are the `n + 1` observations' totals, then their masses (`types` each); once every term is
/// turned into `x log2 x` (in one vectorised pass over many views, [`x_log2_x_in_place`]),
/// [`expected_from_terms`] sums them. `missed` holds one number per type.
fn push_entropy_terms(totals: &[f64], n: usize, d: f64, q: f64, cell_mass: impl Fn(usize, usize) -> f64, missed: &mut [f64], terms: &mut Vec<f64>) {
    let (nt, base) = (totals.len(), q / n.max(1) as f64);
    // Per type: the mass a miss leaves, T_z − d·V_z.
    for (z, m) in missed.iter_mut().enumerate() {
        *m = totals[z] - d * (0..n).map(|i| cell_mass(z, i)).sum::<f64>();
    }
    let first = terms.len();
    terms.resize(first + (n + 1) * (nt + 1), 0.0);
    let (seen, masses) = terms[first..].split_at_mut(n + 1);
    for (t, &m) in masses.iter_mut().zip(missed.iter()) {
        *t = (1.0 - q) * m;
    }
    for (i, cell) in masses[nt..].chunks_exact_mut(nt).enumerate() {
        for (z, (t, &m)) in cell.iter_mut().zip(missed.iter()).enumerate() {
            *t = d * cell_mass(z, i) + base * m;
        }
    }
    for (p, types) in seen.iter_mut().zip(masses.chunks_exact(nt)) {
        *p = types.iter().sum();
    }
}

/// `−I(X_t; O_t)` for a view of `n` cells with detection `d` and false alarm `q`, times `Σ b`, from
/// the sums of the predicted belief `b` that decide it: per type its total `totals[z]` and its mass at
/// the view's `i`-th cell, `cell_mass(z, i)`.
///
/// `I(X_t; O_t) = H(O_t) − H(O_t | X_t)`. The observation's distribution is that of
/// [`push_entropy_terms`] summed over the types; given the state, the observation's entropy depends
/// only on whether the robot is in view: in view at cell `c`, a detection at `c` has `d + (1 − d) q/n`,
/// each other cell `(1 − d) q/n` and nothing `(1 − d)(1 − q)`; out of view, nothing `1 − q` and each
/// cell `q/n` (the likelihoods of [`Model::apply_emission`]). For a `b` of total `T`, in view `V`:
/// `T · I(b / T) = T log2 T − Σ_o p_o log2 p_o − V h_in − (T − V) h_out`.
fn state_information_loss(totals: &[f64], n: usize, d: f64, q: f64, cell_mass: impl Fn(usize, usize) -> f64) -> f64 {
    let t: f64 = totals.iter().sum();
    let cells: Vec<f64> = (0..n).map(|i| (0..totals.len()).map(|z| cell_mass(z, i)).sum()).collect();
    let v: f64 = cells.iter().sum();
    let (missed, base) = (t - d * v, q / n.max(1) as f64);
    let seen = x_log2_x((1.0 - q) * missed) + cells.iter().map(|&m| x_log2_x(d * m + base * missed)).sum::<f64>();
    let h_in = -(x_log2_x(d + (1.0 - d) * base) + n.saturating_sub(1) as f64 * x_log2_x((1.0 - d) * base) + x_log2_x((1.0 - d) * (1.0 - q)));
    let h_out = -(x_log2_x(1.0 - q) + n as f64 * x_log2_x(base));
    seen - x_log2_x(t) + v * h_in + (t - v) * h_out
}

/// The expectation whose terms [`push_entropy_terms`] laid out for a view of `n` cells and `types`
/// types, each term turned into `x log2 x`, from the front of `terms`, which moves past them.
fn expected_from_terms(terms: &mut &[f64], n: usize, types: usize) -> f64 {
    let (totals, rest) = terms.split_at(n + 1);
    let (masses, rest) = rest.split_at((n + 1) * types);
    *terms = rest;
    totals.iter().sum::<f64>() - masses.iter().sum::<f64>()
}

impl SensingPolicy for Myopic<'_> {
    fn describe(&self) -> String {
        Self::NAME.into()
    }
    fn memory_len(&self) -> usize {
        self.model.state_count()
    }
    fn reset(&self, memory: &mut [f32]) {
        for (m, &p) in memory.iter_mut().zip(self.model.initial()) {
            *m = p as f32;
        }
    }
    fn action_probabilities(&self, memory: &[f32]) -> [f64; ViewAction::COUNT] {
        let mut p = [0.0; ViewAction::COUNT];
        p[self.best_view(memory).index()] = 1.0;
        p
    }
    fn observe(&self, memory: &mut [f32], action: ViewAction, observation: Observation) {
        self.observe_all(memory, &[SensorObservation { sensor: self.sensor, action, observation }]);
    }
}

/// An information-gain policy whose memory is a predicted belief over states, into which any
/// sensors' observations fold: [`crate::policy::pooled::PooledTeam`] keeps one such memory for a whole set.
pub trait BeliefPolicy: SensingPolicy {
    /// Folds one step's observations `seen`, of any sensors of the model, into `memory` and predicts
    /// the next step: what [`SensingPolicy::observe`] does with the sensor's own observation alone.
    /// Observations the belief rules out leave it as it was.
    fn observe_all(&self, memory: &mut [f32], seen: &[SensorObservation]);
}

impl BeliefPolicy for Myopic<'_> {
    fn observe_all(&self, memory: &mut [f32], seen: &[SensorObservation]) {
        // The two beliefs in `f64` are as large as the model (hundreds of kilobytes at site scale) and
        // made every step of every episode, so each thread keeps its buffers.
        thread_local! {
            static BELIEFS: RefCell<(Vec<f64>, Vec<f64>)> = const { RefCell::new((Vec::new(), Vec::new())) };
        }
        BELIEFS.with_borrow_mut(|(belief, next)| {
            belief.clear();
            belief.extend(memory.iter().map(|&m| m as f64));
            for o in seen {
                if self.model.apply_emission(o.sensor, o.action, o.observation, belief).is_err() {
                    return;
                }
            }
            let total = sum(belief);
            if total <= 0.0 {
                return;
            }
            next.resize(belief.len(), 0.0);
            predict(self.model, belief, total, next);
            for (m, &n) in memory.iter_mut().zip(next.iter()) {
                *m = n as f32;
            }
        })
    }
}

/// One step of the chain from `posterior / total`: `out` (overwritten) is the predicted belief, made state
/// by state in ascending order, states without mass skipped. (`total` 1 leaves the masses as they are:
/// `b / 1` is `b`.)
fn predict(model: &Model, posterior: &[f64], total: f64, out: &mut [f64]) {
    out.fill(0.0);
    // Most states of a sensor's own belief hold no mass (four in five at a 100×100 site, in runs of a
    // few dozen): blocks of them are passed over in one test, without a branch per state.
    const BLOCK: usize = 8;
    for (i, block) in posterior.chunks(BLOCK).enumerate() {
        if block.iter().fold(0, |bits, b| bits | b.to_bits()) == 0 {
            continue;
        }
        for (k, &b) in block.iter().enumerate() {
            if b == 0.0 {
                continue;
            }
            let (to, p) = model.transitions(i * BLOCK + k);
            for (&t, &p) in to.iter().zip(p) {
                out[t as usize] += b / total * p;
            }
        }
    }
}

/// The two-step information-gain policy: like [`Myopic`], each sensor keeps
/// the predicted belief over states from its own history, but it takes the
/// view that minimises the expected `H(Z)` after its next two observations,
/// the second view chosen per first observation (the greedy choice of
/// [`Myopic`] from there). At the last step it is [`Myopic`].
///
/// It sees one step past the myopic policy's horizon, so it values views that
/// localise the robot for the next look as well as views that reveal its type
/// now. A key design decision: the second step needs the belief after the first
/// observation, predicted one step, only at the cells some view covers, and per
/// type its total (which a prediction keeps). So for each state at such a cell
/// it lists once per step what flows into it from each predecessor, and reads
/// every first observation's prediction off that list; the cost per step follows
/// the views, not the grid. Per-episode memory: the predicted belief and the step.
///
/// [`with_depth`](Self::with_depth) looks further ahead: each step past the second filters a copy of the
/// belief for every view and observation, so each costs `4 · (1 + |view|)` times the one before.
#[derive(Clone, Debug)]
pub struct Lookahead<'m> {
    myopic: Myopic<'m>,
    /// Per view, the free indices of its cells, in view order.
    views: [Vec<usize>; ViewAction::COUNT],
    /// The free cells some view covers, ascending.
    covered: Vec<usize>,
    /// Per view, the position in `covered` of each of its cells.
    positions: [Vec<usize>; ViewAction::COUNT],
    /// Per free cell, bit `a` set when view `a` holds it.
    in_view: Vec<u8>,
    /// Observations looked ahead (at least 2).
    depth: usize,
}

/// What flows in one step into the states at covered cells (type-major, in `covered` order), from
/// the predicted belief `b`: per state, what a miss of the first view leaves of it, and per covered cell
/// `c` what comes from the states at `c`, the part a detection at `c` adds.
struct Inflows {
    /// Per target state, per predecessor: its free cell and `b · P(move)`.
    entries: Vec<(usize, f64)>,
    /// `entries[starts[j]..starts[j + 1]]` flow into target `j`.
    starts: Vec<usize>,
    /// Per covered cell `k`, `from_cell[from_starts[k]..from_starts[k + 1]]`: the targets fed by the
    /// states at that cell, and how much.
    from_cell: Vec<(usize, f64)>,
    from_starts: Vec<usize>,
}

impl Lookahead<'_> {
    /// The policy's name at `depth` observations ahead, in reports and on the command line:
    /// `lookahead` (two) or `lookahead:N`.
    pub fn name(depth: usize) -> String {
        match depth {
            2 => crate::policy::names::LOOKAHEAD.into(),
            d => format!("{}{d}", crate::policy::names::LOOKAHEAD_PREFIX),
        }
    }
}

impl<'m> Lookahead<'m> {
    /// The two-step policy of model sensor `sensor`.
    pub fn new(model: &'m Model, sensor: usize) -> Self {
        Self::with_depth(model, sensor, 2)
    }

    /// The policy of model sensor `sensor` looking `depth` observations ahead (the views after the first
    /// chosen per observation, the last greedily). With `depth` steps to go it is the sensor's Bayes
    /// optimum alone.
    ///
    /// # Panics
    /// If `depth` is below 2 (the myopic policy is [`Myopic`]).
    pub fn with_depth(model: &'m Model, sensor: usize, depth: usize) -> Self {
        Self::for_objective(model, sensor, depth, Objective::Type)
    }

    /// [`with_depth`](Self::with_depth) for `objective`. For [`Objective::Trajectory`] a view's value is
    /// what its observation and the next ones, each view after the first chosen per observation, take
    /// off `H(X_e | history)` in expectation: by the chain rule the sum of each observation's mutual
    /// information with the state it sees, given the observations before it (`Myopic`'s per-step
    /// value, summed along the tree), the second step read off the same inflows as the type's.
    ///
    /// # Panics
    /// If `depth` is below 2.
    pub fn for_objective(model: &'m Model, sensor: usize, depth: usize, objective: Objective) -> Self {
        assert!(depth >= 2, "a lookahead of {depth} steps: the one-step policy is Myopic");
        let views: [Vec<usize>; ViewAction::COUNT] = ViewAction::ALL.map(|a| model.sensors()[sensor].view_cells(a).iter().map(|&c| model.free_index(c).expect("view cells are free")).collect());
        let mut covered: Vec<usize> = views.iter().flatten().copied().collect();
        covered.sort_unstable();
        covered.dedup();
        let positions = views.clone().map(|v| v.iter().map(|f| covered.binary_search(f).expect("covered")).collect());
        let mut in_view = vec![0u8; model.free_cell_count()];
        for (a, v) in views.iter().enumerate() {
            for &f in v {
                in_view[f] |= 1 << a;
            }
        }
        Lookahead { myopic: Myopic::for_objective(model, sensor, objective), views, covered, positions, in_view, depth }
    }

    /// The inflows of the states at covered cells from the predicted belief `belief`.
    fn inflows(&self, belief: &[f64]) -> Inflows {
        let model = self.myopic.model;
        let nf = model.free_cell_count();
        let (mut entries, mut starts) = (Vec::new(), vec![0]);
        for z in 0..model.type_count() {
            for &f in &self.covered {
                let (from, p) = model.predecessors(z * nf + f);
                entries.extend(from.iter().zip(p).map(|(&s, &p)| (s as usize % nf, belief[s as usize] * p)).filter(|&(_, w)| w != 0.0));
                starts.push(entries.len());
            }
        }
        let mut from_starts = vec![0; self.covered.len() + 1];
        let position = |f: usize| self.covered.binary_search(&f).ok();
        for &(f, _) in &entries {
            if let Some(k) = position(f) {
                from_starts[k + 1] += 1;
            }
        }
        for k in 0..self.covered.len() {
            from_starts[k + 1] += from_starts[k];
        }
        let mut from_cell = vec![(0, 0.0); from_starts[self.covered.len()]];
        let mut next = from_starts.clone();
        for j in 0..starts.len() - 1 {
            for &(f, w) in &entries[starts[j]..starts[j + 1]] {
                if let Some(k) = position(f) {
                    from_cell[next[k]] = (j, w);
                    next[k] += 1;
                }
            }
        }
        Inflows { entries, starts, from_cell, from_starts }
    }

    /// `E_o1[min_a2 E_o2[H(Z | b·o1·o2)]]` for first view `action`, from the normalised predicted belief `b`,
    /// its mass per type and its [`Inflows`]. For the trajectory objective, the first observation's
    /// [`state_information_loss`] plus the expected least second one's, from the same predictions.
    fn expected_two_step_entropy(&self, belief: &[f64], totals: &[f64], inflows: &Inflows, action: ViewAction) -> f64 {
        let model = self.myopic.model;
        let (nf, nt, nc) = (model.free_cell_count(), model.type_count(), self.covered.len());
        let sensor = &model.sensors()[self.myopic.sensor];
        let (d, q) = (sensor.detection, sensor.false_alarm);
        let first = &self.views[action.index()];
        let bit = 1u8 << action.index();
        let base = q / first.len().max(1) as f64;
        let missed: Vec<f64> = (0..nt).map(|z| totals[z] - d * first.iter().map(|&f| belief[z * nf + f]).sum::<f64>()).collect();
        // Per target: what flows in from the states a miss of this view leaves (scaled by 1 − d in view).
        let missing: Vec<f64> = (0..nt * nc)
            .map(|j| inflows.entries[inflows.starts[j]..inflows.starts[j + 1]].iter().map(|&(f, w)| if self.in_view[f] & bit != 0 { (1.0 - d) * w } else { w }).sum())
            .collect();
        let (mut after, mut predicted, mut missed_next) = (vec![0.0; nt], vec![0.0; nt * nc], vec![0.0; nt]);
        let trajectory = is_trajectory(self.myopic.objective);
        let mut trajectory_change = if trajectory { state_information_loss(totals, first.len(), d, q, |z, i| belief[z * nf + first[i]]) } else { 0.0 };
        // Every first observation's four second views' terms, turned into `x log2 x` in one pass.
        let per_observation: usize = self.positions.iter().map(|at| (at.len() + 1) * (nt + 1)).sum();
        let (mut terms, mut possible) = (Vec::with_capacity((first.len() + 1) * per_observation), 0);
        // The first observation: `None` for nothing seen, `Some(i)` for a detection at the view's cell `i`.
        for seen in std::iter::once(None).chain((0..first.len()).map(Some)) {
            for (z, a) in after.iter_mut().enumerate() {
                *a = match seen {
                    None => (1.0 - q) * missed[z],
                    Some(i) => d * belief[z * nf + first[i]] + base * missed[z],
                };
            }
            if after.iter().sum::<f64>() <= 0.0 {
                continue;
            }
            possible += 1;
            let scale = if seen.is_none() { 1.0 - q } else { base };
            for (p, &m) in predicted.iter_mut().zip(&missing) {
                *p = scale * m;
            }
            if let Some(i) = seen {
                let k = self.positions[action.index()][i];
                for &(j, w) in &inflows.from_cell[inflows.from_starts[k]..inflows.from_starts[k + 1]] {
                    predicted[j] += d * w;
                }
            }
            if trajectory {
                let second = ViewAction::ALL.map(|a| {
                    let at = &self.positions[a.index()];
                    state_information_loss(&after, at.len(), d, q, |z, i| predicted[z * nc + at[i]])
                });
                trajectory_change += second.into_iter().fold(f64::INFINITY, f64::min);
                continue;
            }
            for a in ViewAction::ALL {
                let at = &self.positions[a.index()];
                push_entropy_terms(&after, at.len(), d, q, |z, i| predicted[z * nc + at[i]], &mut missed_next, &mut terms);
            }
        }
        if trajectory {
            return trajectory_change;
        }
        x_log2_x_in_place(&mut terms);
        let mut rest = &terms[..];
        let mut expected = 0.0;
        for _ in 0..possible {
            let mut best = f64::INFINITY;
            for a in ViewAction::ALL {
                best = best.min(expected_from_terms(&mut rest, self.positions[a.index()].len(), nt));
            }
            expected += best;
        }
        expected
    }

    /// For each view, the expected `H(Z)` after `steps` (at least 1) more observations, the views after
    /// the first chosen per observation, from the predicted belief `belief` (of any mass: the values
    /// scale with it). For the trajectory objective, the expected change of `H(X_e)` those
    /// observations make (negative: what they take off it).
    fn expected_per_view(&self, belief: &[f64], steps: usize) -> [f64; ViewAction::COUNT] {
        let model = self.myopic.model;
        let nf = model.free_cell_count();
        let totals: Vec<f64> = belief.chunks_exact(nf).map(sum).collect();
        let trajectory = is_trajectory(self.myopic.objective);
        match steps {
            0 | 1 => self.myopic.expected_per_view(belief, &totals),
            2 => {
                let inflows = self.inflows(belief);
                ViewAction::ALL.map(|a| self.expected_two_step_entropy(belief, &totals, &inflows, a))
            }
            _ => {
                let sensor = self.myopic.sensor;
                let (mut posterior, mut predicted) = (vec![0.0; belief.len()], vec![0.0; belief.len()]);
                // The type's entropy is read at the end; the trajectory's falls by each step's information.
                let now = if trajectory { self.myopic.expected_per_view(belief, &totals) } else { [0.0; ViewAction::COUNT] };
                ViewAction::ALL.map(|a| {
                    let cells = model.sensors()[sensor].view_cells(a);
                    let mut expected = now[a.index()];
                    for o in std::iter::once(Observation::NULL).chain(cells.iter().map(|&c| Observation(c + 1))) {
                        posterior.copy_from_slice(belief);
                        model.apply_emission(sensor, a, o, &mut posterior).expect("the view's own observations");
                        if posterior.iter().sum::<f64>() <= 0.0 {
                            continue;
                        }
                        predict(model, &posterior, 1.0, &mut predicted);
                        expected += self.expected_per_view(&predicted, steps - 1).into_iter().fold(f64::INFINITY, f64::min);
                    }
                    expected
                })
            }
        }
    }
}

impl SensingPolicy for Lookahead<'_> {
    fn describe(&self) -> String {
        Self::name(self.depth)
    }
    fn memory_len(&self) -> usize {
        self.myopic.memory_len() + 1
    }
    fn reset(&self, memory: &mut [f32]) {
        let (belief, step) = memory.split_at_mut(self.myopic.memory_len());
        self.myopic.reset(belief);
        step[0] = 0.0;
    }
    fn action_probabilities(&self, memory: &[f32]) -> [f64; ViewAction::COUNT] {
        let (belief, step) = memory.split_at(self.myopic.memory_len());
        let steps = self.depth.min(self.myopic.model.horizon().saturating_sub(step[0] as usize));
        if steps <= 1 {
            return self.myopic.action_probabilities(belief);
        }
        let belief: Vec<f64> = belief.iter().map(|&m| m as f64).collect();
        let mut p = [0.0; ViewAction::COUNT];
        p[least_expected_entropy(self.expected_per_view(&belief, steps)).index()] = 1.0;
        p
    }
    fn observe(&self, memory: &mut [f32], action: ViewAction, observation: Observation) {
        self.observe_all(memory, &[SensorObservation { sensor: self.myopic.sensor, action, observation }]);
    }
}

impl BeliefPolicy for Lookahead<'_> {
    fn observe_all(&self, memory: &mut [f32], seen: &[SensorObservation]) {
        let (belief, step) = memory.split_at_mut(self.myopic.memory_len());
        self.myopic.observe_all(belief, seen);
        step[0] += 1.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::entropy::entropy_bits;

    /// The expected entropy by copying the belief and applying each observation's dense likelihood.
    fn dense_expected_type_entropy(model: &Model, sensor: usize, belief: &[f64], action: ViewAction) -> f64 {
        let (nf, nt) = (model.free_cell_count(), model.type_count());
        let cells = model.sensors()[sensor].view_cells(action);
        let mut expected = 0.0;
        for o in std::iter::once(Observation::NULL).chain(cells.iter().map(|&c| Observation(c + 1))) {
            let mut scratch = belief.to_vec();
            model.apply_emission(sensor, action, o, &mut scratch).unwrap();
            let mut types: Vec<f64> = (0..nt).map(|z| scratch[z * nf..(z + 1) * nf].iter().sum()).collect();
            let p: f64 = types.iter().sum();
            if p > 0.0 {
                types.iter_mut().for_each(|t| *t /= p);
                expected += p * entropy_bits(&types);
            }
        }
        expected
    }

    /// `E_o[H(X_t | b·o)] − H_b(X_t)` over every state, by filtering a copy of `belief` (normalised)
    /// for each observation of view `action`.
    fn dense_state_entropy_change(model: &Model, sensor: usize, belief: &[f64], action: ViewAction) -> f64 {
        let cells = model.sensors()[sensor].view_cells(action);
        let mut expected = -entropy_bits(belief);
        for o in std::iter::once(Observation::NULL).chain(cells.iter().map(|&c| Observation(c + 1))) {
            let mut scratch = belief.to_vec();
            model.apply_emission(sensor, action, o, &mut scratch).unwrap();
            let p: f64 = scratch.iter().sum();
            if p > 0.0 {
                scratch.iter_mut().for_each(|t| *t /= p);
                expected += p * entropy_bits(&scratch);
            }
        }
        expected
    }

    /// For the trajectory objective a view's value, from the belief's sums, is what its observation
    /// takes off the state's entropy, computed by filtering densely.
    #[test]
    fn trajectory_value_from_sums_is_the_fall_of_the_states_entropy() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for (name, model) in varied_models() {
            for sensor in 0..model.sensors().len() {
                for _ in 0..5 {
                    let belief = random_belief(&model, &mut rng);
                    let totals: Vec<f64> = belief.chunks_exact(model.free_cell_count()).map(|b| b.iter().sum()).collect();
                    let fast = Myopic::for_objective(&model, sensor, Objective::Trajectory).expected_per_view(&belief, &totals);
                    for a in ViewAction::ALL {
                        let dense = dense_state_entropy_change(&model, sensor, &belief, a);
                        assert!((fast[a.index()] - dense).abs() <= 1e-9, "{name} sensor {sensor} {a}: {} against {dense}", fast[a.index()]);
                    }
                }
            }
        }
    }

    /// The trajectory objective's expectation `steps` observations ahead by filtering densely: the
    /// first observation's fall of the state's entropy plus, per observation, the best of the dense
    /// expectations one step shorter from the predicted belief, weighted by its probability.
    fn dense_trajectory_lookahead(model: &Model, sensor: usize, belief: &[f64], action: ViewAction, steps: usize) -> f64 {
        let mut expected = dense_state_entropy_change(model, sensor, belief, action);
        if steps == 1 {
            return expected;
        }
        let cells = model.sensors()[sensor].view_cells(action);
        for o in std::iter::once(Observation::NULL).chain(cells.iter().map(|&c| Observation(c + 1))) {
            let mut posterior = belief.to_vec();
            model.apply_emission(sensor, action, o, &mut posterior).unwrap();
            let p: f64 = posterior.iter().sum();
            if p <= 0.0 {
                continue;
            }
            let mut predicted = vec![0.0; belief.len()];
            predict(model, &posterior, p, &mut predicted);
            expected += p * ViewAction::ALL.iter().map(|&a| dense_trajectory_lookahead(model, sensor, &predicted, a, steps - 1)).fold(f64::INFINITY, f64::min);
        }
        expected
    }

    /// The trajectory objective's two-step values from the inflows, and its three-step ones, are the
    /// dense recursion's.
    #[test]
    fn trajectory_lookahead_equals_the_dense_recursion() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        for (name, model) in varied_models() {
            for sensor in [0, model.sensors().len() - 1] {
                let belief = random_belief(&model, &mut rng);
                for steps in [2, 3] {
                    let fast = Lookahead::for_objective(&model, sensor, steps, Objective::Trajectory).expected_per_view(&belief, steps);
                    for a in ViewAction::ALL {
                        let dense = dense_trajectory_lookahead(&model, sensor, &belief, a, steps);
                        assert!((fast[a.index()] - dense).abs() <= 1e-9 * (1.0 + dense.abs()), "{name} sensor {sensor} {a}, {steps} steps: {} against {dense}", fast[a.index()]);
                    }
                }
            }
        }
    }

    /// On tiny, alone, the trajectory objective's myopic and lookahead policies are each sensor's Bayes
    /// optimum for that objective (exact values), where the type objective's are not: on sensor 2 its
    /// lookahead policy is 0.024 bits above it.
    #[test]
    fn the_trajectory_policies_reach_tinys_trajectory_optimum() {
        let model = Model::new(&builtin("tiny").unwrap()).unwrap();
        let value = |sensor, policy: &dyn SensingPolicy| exact(&model, &[Participant { sensor, policy }], Objective::Trajectory, 1_000_000).unwrap().entropy_bits;
        for sensor in 0..model.sensors().len() {
            let optimum = optimal(&model, sensor, Objective::Trajectory, 1_000_000).unwrap().entropy_bits;
            for depth in [1, 2, 3] {
                let h = if depth == 1 { value(sensor, &Myopic::for_objective(&model, sensor, Objective::Trajectory)) } else { value(sensor, &Lookahead::for_objective(&model, sensor, depth, Objective::Trajectory)) };
                assert!((h - optimum).abs() < 1e-9, "sensor {sensor}, depth {depth}: {h} against the optimum {optimum}");
            }
        }
        let optimum = optimal(&model, 2, Objective::Trajectory, 1_000_000).unwrap().entropy_bits;
        assert!(value(2, &Lookahead::new(&model, 2)) > optimum + 0.02);
    }

    /// Three built-in worlds with their sensors' detection and false-alarm rates varied.
    /// A belief over `model`'s states, about 30 % of them zero, drawn from `rng`.
    fn random_belief(model: &Model, rng: &mut impl rand::Rng) -> Vec<f64> {
        let mut belief: Vec<f64> = (0..model.state_count()).map(|_| if rng.random::<f64>() < 0.3 { 0.0 } else { rng.random() }).collect();
        let total: f64 = belief.iter().sum();
        belief.iter_mut().for_each(|b| *b /= total);
        belief
    }

    fn varied_models() -> Vec<(&'static str, Model)> {
        ["tiny", "paper-stoch-large", "paper-det-small"]
            .map(|name| {
                let mut scenario = builtin(name).unwrap();
                for (k, s) in scenario.sensors.iter_mut().enumerate() {
                    s.false_alarm = [0.0, 0.05, 0.3][k % 3];
                    s.detection = [0.9, 1.0, 0.4][k % 3];
                }
                (name, Model::new(&scenario).unwrap())
            })
            .into()
    }

    #[test]
    fn expected_entropy_from_sums_equals_the_dense_update() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        for (name, model) in varied_models() {
            for sensor in 0..model.sensors().len() {
                for _ in 0..5 {
                    let belief = random_belief(&model, &mut rng);
                    let nf = model.free_cell_count();
                    let totals: Vec<f64> = belief.chunks_exact(nf).map(|b| b.iter().sum()).collect();
                    for a in ViewAction::ALL {
                        let fast = Myopic::new(&model, sensor).expected_per_view(&belief, &totals)[a.index()];
                        let dense = dense_expected_type_entropy(&model, sensor, &belief, a);
                        assert!((fast - dense).abs() <= 1e-12 * (1.0 + dense), "{name} sensor {sensor} {a}: {fast} against {dense}");
                    }
                }
            }
        }
    }
    use crate::evaluation::exact::exact;
    use crate::policy::optimal::optimal;
    use crate::policy::Fixed;
    use crate::policy::team::Participant;
    use shared::scenario::builtin;
    use shared::world::Objective;

    /// On tiny, alone (exact values): never below the Bayes optimum; for
    /// sensor 0 it adapts and beats every fixed view; for sensor 2 greed
    /// loses to the best fixed view (0.564 against 0.526 bits), which is why
    /// it is a baseline and not a target.
    #[test]
    fn myopic_is_between_the_optimum_and_the_best_fixed_view() {
        let model = Model::new(&builtin("tiny").unwrap()).unwrap();
        for sensor in 0..model.sensors().len() {
            let value = |policy: &dyn SensingPolicy| exact(&model, &[Participant { sensor, policy }], Objective::Type, 1_000_000).unwrap().entropy_bits;
            let myopic = value(&Myopic::new(&model, sensor));
            let optimum = optimal(&model, sensor, Objective::Type, 1_000_000).unwrap().entropy_bits;
            let best_fixed = ViewAction::ALL.iter().map(|&a| value(&Fixed(a))).fold(f64::INFINITY, f64::min);
            assert!(optimum <= myopic + 1e-9, "sensor {sensor}: optimum {optimum} above myopic {myopic}");
            if sensor == 0 {
                assert!(myopic < best_fixed - 1e-3, "sensor 0: myopic {myopic} not below the best fixed view {best_fixed}");
            }
        }
    }

    /// The expectation `steps` observations ahead by filtering a copy of the belief densely for each
    /// first observation, predicting it one step and taking the best of the dense expectations one step
    /// shorter there (one step: the dense one-step expectation).
    fn dense_lookahead(model: &Model, sensor: usize, belief: &[f64], action: ViewAction, steps: usize) -> f64 {
        if steps == 1 {
            return dense_expected_type_entropy(model, sensor, belief, action);
        }
        let cells = model.sensors()[sensor].view_cells(action);
        let mut expected = 0.0;
        for o in std::iter::once(Observation::NULL).chain(cells.iter().map(|&c| Observation(c + 1))) {
            let mut posterior = belief.to_vec();
            model.apply_emission(sensor, action, o, &mut posterior).unwrap();
            let mut predicted = vec![0.0; belief.len()];
            for (s, &b) in posterior.iter().enumerate() {
                let (to, p) = model.transitions(s);
                for (&t, &p) in to.iter().zip(p) {
                    predicted[t as usize] += b * p;
                }
            }
            expected += ViewAction::ALL.iter().map(|&a| dense_lookahead(model, sensor, &predicted, a, steps - 1)).fold(f64::INFINITY, f64::min);
        }
        expected
    }

    #[test]
    fn two_step_expectation_from_inflows_equals_the_dense_update() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for (name, model) in varied_models() {
            let nf = model.free_cell_count();
            for sensor in 0..model.sensors().len() {
                let lookahead = Lookahead::new(&model, sensor);
                for _ in 0..3 {
                    let mut memory = vec![0.0f32; lookahead.memory_len()];
                    for m in memory.iter_mut().take(model.state_count()) {
                        *m = if rng.random::<f64>() < 0.3 { 0.0 } else { rng.random() };
                    }
                    let total: f32 = memory.iter().sum();
                    memory.iter_mut().for_each(|m| *m /= total);
                    let belief: Vec<f64> = memory[..model.state_count()].iter().map(|&m| m as f64).collect();
                    let totals: Vec<f64> = belief.chunks_exact(nf).map(|b| b.iter().sum()).collect();
                    let inflows = lookahead.inflows(&belief);
                    let mut best = (f64::INFINITY, ViewAction::NW);
                    for a in ViewAction::ALL {
                        let fast = lookahead.expected_two_step_entropy(&belief, &totals, &inflows, a);
                        let dense = dense_lookahead(&model, sensor, &belief, a, 2);
                        assert!((fast - dense).abs() <= 1e-12 * (1.0 + dense), "{name} sensor {sensor} {a}: {fast} against {dense}");
                        if dense < best.0 {
                            best = (dense, a);
                        }
                    }
                    assert_eq!(lookahead.action_probabilities(&memory)[best.1.index()], 1.0, "{name} sensor {sensor}");
                }
            }
        }
    }

    /// Three steps ahead: the dense recursion, one level up from the two-step test's.
    #[test]
    fn three_step_expectation_equals_the_dense_recursion() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
        for (name, model) in varied_models() {
            for sensor in 0..model.sensors().len().min(3) {
                let lookahead = Lookahead::with_depth(&model, sensor, 3);
                let belief = random_belief(&model, &mut rng);
                let fast = lookahead.expected_per_view(&belief, 3);
                for a in ViewAction::ALL {
                    let dense = dense_lookahead(&model, sensor, &belief, a, 3);
                    let f = fast[a.index()];
                    assert!((f - dense).abs() <= 1e-12 * (1.0 + dense), "{name} sensor {sensor} {a}: {f} against {dense}");
                }
            }
        }
    }

    /// With two steps to go the two-step policy is the Bayes optimum (tiny cut to a horizon of 2, exact
    /// values; the optimum by dynamic programming over the history tree, an independent computation);
    /// over tiny's whole horizon it lies between the optimum and the myopic policy's value on sensor 0.
    #[test]
    fn lookahead_is_the_optimum_over_its_depth() {
        for horizon in [2, 3] {
            let mut scenario = builtin("tiny").unwrap();
            scenario.horizon = horizon;
            let model = Model::new(&scenario).unwrap();
            for sensor in 0..model.sensors().len() {
                let lookahead = Lookahead::new(&model, sensor);
                let value = exact(&model, &[Participant { sensor, policy: &lookahead }], Objective::Type, 1_000_000).unwrap().entropy_bits;
                let optimum = optimal(&model, sensor, Objective::Type, 1_000_000).unwrap().entropy_bits;
                if horizon == 2 {
                    assert!((value - optimum).abs() <= 1e-12, "sensor {sensor}, horizon 2: lookahead {value} against the optimum {optimum}");
                } else {
                    assert!(optimum <= value + 1e-12, "sensor {sensor}, horizon {horizon}: lookahead {value} below the optimum {optimum}");
                }
            }
        }
        // Three steps ahead: the optimum with three steps to go, never below it with four.
        for horizon in [3, 4] {
            let mut scenario = builtin("tiny").unwrap();
            scenario.horizon = horizon;
            let model = Model::new(&scenario).unwrap();
            for sensor in 0..model.sensors().len() {
                let lookahead = Lookahead::with_depth(&model, sensor, 3);
                let value = exact(&model, &[Participant { sensor, policy: &lookahead }], Objective::Type, 1_000_000).unwrap().entropy_bits;
                let optimum = optimal(&model, sensor, Objective::Type, 1_000_000).unwrap().entropy_bits;
                assert!(value >= optimum - 1e-12 && (horizon > 3 || value <= optimum + 1e-12), "sensor {sensor}, horizon {horizon}: three steps ahead {value}, the optimum {optimum}");
            }
        }
        let model = Model::new(&builtin("tiny").unwrap()).unwrap();
        let value = |policy: &dyn SensingPolicy| exact(&model, &[Participant { sensor: 0, policy }], Objective::Type, 1_000_000).unwrap().entropy_bits;
        let (lookahead, myopic) = (value(&Lookahead::new(&model, 0)), value(&Myopic::new(&model, 0)));
        let optimum = optimal(&model, 0, Objective::Type, 1_000_000).unwrap().entropy_bits;
        assert!(optimum <= lookahead + 1e-12 && lookahead <= myopic + 1e-12, "sensor 0: optimum {optimum}, lookahead {lookahead}, myopic {myopic}");
    }

    #[test]
    fn the_belief_is_the_filter_of_the_own_history() {
        use shared::filter::{ForwardFilter, SensorObservation};
        let model = Model::new(&builtin("paper-stoch-small").unwrap()).unwrap();
        let m = Myopic::new(&model, 4);
        let mut memory = vec![0.0; m.memory_len()];
        m.reset(&mut memory);
        let mut filter = ForwardFilter::new(&model);
        let history = [(ViewAction::NE, Observation::NULL), (ViewAction::SE, Observation::NULL), (ViewAction::NE, Observation::NULL)];
        for (a, o) in history {
            m.observe(&mut memory, a, o);
            filter.step(&[SensorObservation { sensor: 4, action: a, observation: o }]).unwrap();
        }
        // memory is the prediction one step past the filter's posterior.
        let mut predicted = vec![0.0; model.state_count()];
        for (s, &b) in filter.state_posterior().iter().enumerate() {
            let (to, p) = model.transitions(s);
            for (&t, &p) in to.iter().zip(p) {
                predicted[t as usize] += b * p;
            }
        }
        for (a, b) in memory.iter().zip(&predicted) {
            assert!((*a as f64 - b).abs() < 1e-6, "{a} vs {b}");
        }
    }
}
