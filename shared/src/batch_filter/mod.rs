//! The forward filter of [`crate::filter`] for many episodes at once: one
//! pass over the model's transitions serves every episode of a batch.
//!
//! This module provides [`BatchFilter`], which keeps `P(s_t | y_{0:t})` of
//! `lanes` episodes side by side, state-major (`alpha[s · lanes + lane]`), and
//! gives each episode's type posterior, `H(Z | y)`, MAP type and
//! log-likelihood after every step.
//!
//! A key design decision is that every number is bit for bit the one
//! [`ForwardFilter`](crate::filter::ForwardFilter) computes for that episode
//! alone, so that batched training and per-episode evaluation agree exactly:
//!
//! - the prediction gathers each state's mass from its predecessors in
//!   ascending order ([`Model::predecessors`]), which adds the same products in
//!   the same order as the single filter's scatter from each state to its
//!   successors (a state without mass adds `+0`, which changes no sum);
//! - the rows are kept unnormalised, with each lane's `1 / total`, and
//!   normalised where the next prediction first reads them: `(α · inverse) · p`
//!   is the single filter's normalised `α` times `p`;
//! - every sum over states (each type's mass, then the total as the sum of the
//!   types') runs in ascending state order per lane, as the single filter's does;
//! - each emission multiplies the same states by the same factors
//!   ([`Model::emission_in_view`]), in the order of the lane's observations.
//!
//! The second decision is one pass over the belief per step. Prediction,
//! emissions, the type sums and the pruning of rows every lane zeroed are made
//! state by state in one sweep, the lanes of each state summed in registers:
//! at site scale the beliefs do not fit a core's cache, so what costs is
//! reading them and writing them back. So the new rows are made in place: a little ahead of the
//! sweep each old row is read once, normalised into a ring of rows (as many as a move can span in
//! state order, both ways) that stays in cache, and the new rows gather from that ring; by the time a
//! state's new row is made its old row is in the ring, so the new row is written over it. One buffer is
//! held instead of two, and each row is normalised once instead of once per successor. Emissions enter
//! that sweep as, per sensor and view of the
//! step, one factor per lane (1 for the lanes not looking there, and
//! multiplying by 1 is exact), applied to the states of the view's cells
//! ([`Model::views_covering`]); a detected cell's own factor is an exception.
//! A step whose lanes list their sensors in different orders, or with an
//! emission that touches every state, takes the plain path: prediction, then
//! the single filter's emission updates, then the sums.
//!
//! Its cost follows the belief, not the grid: it keeps the union over lanes of
//! the states that may hold mass (a bit set, visited in ascending order), which
//! starts at the start cells, grows at most one cell per step and leaves out
//! states every lane's detections zeroed, and those to which no state passes
//! mass on in any lane: as the single filter does, a state of at most
//! [`NEGLIGIBLE_MASS`] in a lane passes nothing on in it, which at site scale
//! takes the tails of the beliefs out of the sweep. Across lanes the inner loops run over
//! contiguous memory, which the compiler vectorises.
//!
//! Only the type objective is tracked; the trajectory entropy needs the single
//! filter.
//!
//! The parts: this module owns [`BatchFilter`], its lanes and what it reads out (posteriors,
//! entropies, likelihoods, the predicted mass at a state) and the plain path of a step; `sweep` the
//! fused step (the emissions described as factors, then prediction, emissions, sums and pruning in one
//! pass, and the kernels of that pass); `storage` the cache-aligned buffers and the support's bit set.
//!
//! Not for: the trajectory objective, or one episode alone ([`crate::filter`] has both).

mod storage;
mod sweep;

use std::vec;
use std::vec::Vec;

use crate::entropy::{argmax, entropy_bits};
use crate::filter::{FilterError, SensorObservation, NEGLIGIBLE_MASS};
use crate::model::Model;
use storage::{cache_aligned, CacheAligned, StateSet};
use sweep::Exception;

/// Most episodes one pass serves where the caller may choose: enough to spread the cost of each
/// state's bookkeeping over many lanes, few enough that the beliefs stay small
/// (`states · lanes · 8` bytes). Measured at 100×100, T 80, M 100 (a training iteration, `stepwise`)
/// with the one-pass step: 32 lanes 99–120 ms, 64 (52 and 48) 72–79, 128 (one
/// pass of 100) 60–78; and 10,000 evaluation episodes 5.9–6.2 s with 64, 5.3–5.6 s with 128.
pub const LANES: usize = 128;

/// Forward filters of `lanes` episodes. Reusable across batches with [`BatchFilter::reset`].
#[derive(Clone, Debug)]
pub struct BatchFilter<'m> {
    model: &'m Model,
    /// As the single filter's: a state with at most this normalised mass in a lane passes nothing on
    /// in that lane ([`NEGLIGIBLE_MASS`], or 0).
    floor: f64,
    lanes: usize,
    /// Lanes `0..active` are filtered; the others are free for [`fork`](BatchFilter::fork).
    active: usize,
    /// `P(s_t | y_{0:t})` of lane `e` at `s · lanes + e`, up to the factor `inverse[e]`, for the states
    /// in `support`; the rows of other states are stale and never read.
    alpha: CacheAligned,
    /// The old rows the sweep reads, normalised: row `s` at slot `s % ring_rows`, made once the sweep
    /// reaches the first state that may read it, and read until it is past the last.
    ring: CacheAligned,
    /// The farthest any state's predecessor lies past it (`s − t` for a move `s → t`).
    reach_back: usize,
    /// As many rows as a state's predecessors can span: the farthest a predecessor lies before it,
    /// plus the farthest one lies past it, plus one.
    ring_rows: usize,
    /// Every state with mass in some lane has its bit set (a set bit may still have none).
    support: StateSet,
    next_support: StateSet,
    /// The states of `support` that pass mass on in some lane (more than `floor`), found by each sweep.
    live: StateSet,
    initial_support: StateSet,
    /// Per lane, `Σ log2` of the step's shared emission factors, then the running log-likelihood.
    shared_log2: Vec<f64>,
    log2_likelihood: Vec<f64>,
    totals: Vec<f64>,
    /// Per lane, one over the last step's total: the rows of `alpha` are kept unnormalised, and each
    /// is normalised where it is next read, bit for bit as the single filter normalises its belief.
    inverse: CacheAligned,
    /// `P(Z = z | y)` of lane `e` at `e · types + z`, made when asked for.
    type_posterior: Vec<f64>,
    /// The sums of each type's unnormalised rows, type-major (lane `e` of type `z` at `z · lanes + e`),
    /// made by each step.
    type_lanes: CacheAligned,
    steps: usize,
    /// The step's emissions (see [`BatchFilter::describe_emissions`]): the rank of each model sensor
    /// (`u32::MAX`: not observed this step), the sensors by rank, a factor per lane for each of a rank's
    /// views, the detected cells' factors, and per lane the rank of its last observation.
    rank: Vec<u32>,
    observed: Vec<usize>,
    factors: Vec<f64>,
    exceptions: Vec<Exception>,
    last_rank: Vec<u32>,
    /// Scratch of one state's pass: its views in order, and the values exceptions replace.
    order: Vec<u32>,
    saved: Vec<f64>,
    /// The lanes a detection collapsed this step, and per lane its free cell (`usize::MAX`: none).
    collapsed: Vec<usize>,
    collapsed_at: Vec<usize>,
    /// Whether the step's emissions may zero a row (a factor of 0, or a collapse). Without, a row
    /// gathered from rows with mass has mass, so the pass need not look for rows to prune.
    zeroing: bool,
    /// One target state's predecessors in the support: offset of their row and probability.
    rows: Vec<(usize, f64)>,
}

impl<'m> BatchFilter<'m> {
    /// Filters for `lanes` episodes of `model`.
    pub fn new(model: &'m Model, lanes: usize) -> Self {
        let n = model.state_count();
        let reach = |distance: fn(usize, usize) -> usize| (0..n).map(|s| model.transitions(s).0.iter().map(|&t| distance(s, t as usize)).max().unwrap_or(0)).max().unwrap_or(0);
        let reach_ahead = reach(|s, t| t.saturating_sub(s));
        let reach_back = reach(|s, t| s.saturating_sub(t));
        let ring_rows = reach_ahead + reach_back + 1;
        let mut initial_support = StateSet::new(n);
        for (s, &p) in model.initial().iter().enumerate() {
            if p != 0.0 {
                initial_support.insert(s);
            }
        }
        BatchFilter {
            model,
            floor: NEGLIGIBLE_MASS,
            lanes,
            active: lanes,
            alpha: cache_aligned(0.0, n * lanes),
            ring: cache_aligned(0.0, ring_rows * lanes),
            reach_back,
            ring_rows,
            support: StateSet::new(n),
            next_support: StateSet::new(n),
            live: StateSet::new(n),
            initial_support,
            shared_log2: vec![0.0; lanes],
            log2_likelihood: vec![0.0; lanes],
            totals: vec![0.0; lanes],
            inverse: cache_aligned(1.0, lanes),
            type_posterior: vec![0.0; lanes * model.type_count()],
            type_lanes: cache_aligned(0.0, lanes * model.type_count()),
            steps: 0,
            rank: vec![u32::MAX; model.sensors().len()],
            observed: Vec::new(),
            factors: Vec::new(),
            exceptions: Vec::new(),
            last_rank: vec![u32::MAX; lanes],
            order: Vec::new(),
            saved: Vec::new(),
            collapsed: Vec::new(),
            collapsed_at: vec![usize::MAX; lanes],
            zeroing: true,
            rows: Vec::new(),
        }
    }

    /// The same filters, but ones that drop no state for its small mass, as
    /// [`ForwardFilter::keeping_every_state`](crate::filter::ForwardFilter::keeping_every_state).
    pub fn keeping_every_state(mut self) -> Self {
        self.floor = 0.0;
        self
    }

    /// Number of episodes filtered side by side.
    pub fn lanes(&self) -> usize {
        self.lanes
    }

    /// Forgets all observations of every lane: back to before step 0, every lane filtered.
    pub fn reset(&mut self) {
        self.reset_with(self.lanes);
    }

    /// Forgets all observations of every lane: back to before step 0, lanes `0..active` filtered and
    /// the others free for [`fork`](Self::fork).
    ///
    /// # Panics
    /// If `active` exceeds the lanes.
    pub fn reset_with(&mut self, active: usize) {
        assert!(active <= self.lanes, "{active} of {} lanes", self.lanes);
        self.steps = 0;
        self.active = active;
        self.log2_likelihood.fill(0.0);
        // The free lanes are swept with the filtered ones up to a whole vector (see `predict`); with
        // a zero normaliser they gather zeros from their stale rows.
        self.inverse[active..].fill(0.0);
    }

    /// Number of lanes filtered: those [`reset_with`](Self::reset_with) named and those
    /// [`fork`](Self::fork) added since.
    pub fn active_lanes(&self) -> usize {
        self.active
    }

    /// Adds a lane that continues lane `from` as it stands (same belief, log-likelihood and type
    /// posterior, bit for bit), and returns its index: an episode that branches off another at step τ
    /// is filtered from there on instead of from step 0, in the same sweeps as its source.
    ///
    /// # Panics
    /// If every lane is in use or `from` is not filtered.
    pub fn fork(&mut self, from: usize) -> usize {
        assert!(self.active < self.lanes, "all {} lanes in use", self.lanes);
        assert!(from < self.active, "lane {from} of {} filtered", self.active);
        let (lanes, lane) = (self.lanes, self.active);
        if self.steps > 0 {
            for s in self.support.iter() {
                self.alpha[s * lanes + lane] = self.alpha[s * lanes + from];
            }
            for z in 0..self.model.type_count() {
                self.type_lanes[z * lanes + lane] = self.type_lanes[z * lanes + from];
            }
        }
        self.inverse[lane] = self.inverse[from];
        self.log2_likelihood[lane] = self.log2_likelihood[from];
        self.active += 1;
        lane
    }

    /// Number of steps taken.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Advances every lane one step (the first call uses the initial distribution) and conditions each on
    /// its observations: `observations` pairs a lane with one sensor's observation, each lane's in the
    /// order the single filter would be given them.
    ///
    /// # Errors
    /// The first lane whose observations are outside a view or impossible, with the single filter's error;
    /// the filter is then in an unspecified state until [`reset`](Self::reset).
    ///
    /// # Panics
    /// If an observation names a lane that is not filtered.
    pub fn step(&mut self, observations: &[(usize, SensorObservation)]) -> Result<(), (usize, FilterError)> {
        // The lane loops dominate; compile them a second time for AVX2 and pick at run time. Without FMA
        // contraction both versions round identically.
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { self.step_avx2(observations) };
        }
        self.step_portable(observations)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn step_avx2(&mut self, observations: &[(usize, SensorObservation)]) -> Result<(), (usize, FilterError)> {
        self.step_portable(observations)
    }

    #[inline(always)]
    fn step_portable(&mut self, observations: &[(usize, SensorObservation)]) -> Result<(), (usize, FilterError)> {
        let (step, lanes, active) = (self.steps, self.lanes, self.active);
        assert!(observations.iter().all(|&(lane, _)| lane < active), "an observation of a lane that is not filtered");
        self.shared_log2.fill(0.0);
        // After step 0 the emissions are fused into the prediction's pass, unless `describe_emissions`
        // finds a step the plain path must take (a dense emission, a lane collapsing onto two cells, lanes
        // listing their sensors in different orders).
        let fused = step > 0 && self.describe_emissions(observations)?;
        if step == 0 {
            let (alpha, initial) = (&mut self.alpha, self.model.initial());
            self.support.clone_from(&self.initial_support);
            for s in self.support.iter() {
                alpha[s * lanes..s * lanes + active].fill(initial[s]);
            }
        } else {
            self.predict(fused);
        }
        if !fused {
            self.shared_log2.fill(0.0);
            for &(lane, o) in observations {
                if o.sensor >= self.model.sensors().len() {
                    return Err((lane, FilterError::UnknownSensor { step, sensor: o.sensor }));
                }
                let shared = self
                    .model
                    .apply_emission_in_view_lane(o.sensor, o.action, o.observation, &mut self.alpha, lanes, lane)
                    .map_err(|source| (lane, FilterError::OutsideView { step, source }))?;
                if shared != 1.0 {
                    self.shared_log2[lane] += shared.log2();
                }
            }
            self.sum_and_prune();
        }
        // Each lane's total is its type sums' in type order, as the single filter adds them.
        let (totals, sums) = (&mut self.totals[..active], &self.type_lanes);
        totals.fill(0.0);
        for sum in sums.chunks_exact(lanes) {
            for (t, &u) in totals.iter_mut().zip(sum) {
                *t += u;
            }
        }
        if let Some(lane) = totals.iter().position(|&t| t.is_nan() || t <= 0.0) {
            return Err((lane, FilterError::Impossible { step }));
        }
        for ((t, inv), (l, shared)) in totals.iter().zip(self.inverse.iter_mut()).zip(self.log2_likelihood.iter_mut().zip(&self.shared_log2)) {
            *l += t.log2() + shared;
            *inv = 1.0 / *t;
        }
        self.steps += 1;
        Ok(())
    }

    /// Per lane in ascending state order, as the single filter sums: each type's sum of the support's
    /// rows, and the support without the rows every lane zeroed.
    #[inline(always)]
    fn sum_and_prune(&mut self) {
        let (alpha, sums, lanes, active) = (&self.alpha, &mut self.type_lanes, self.lanes, self.active);
        let nf = self.model.free_cell_count();
        sums.fill(0.0);
        // (Plain loops, not closures, in these hot paths: a closure is not compiled for AVX2 with its caller.)
        for (i, word) in self.support.words.iter_mut().enumerate() {
            let mut bits = *word;
            while bits != 0 {
                let b = bits.trailing_zeros();
                let s = i * 64 + b as usize;
                let z = s / nf;
                let mut any = false;
                for (t, &a) in sums[z * lanes..z * lanes + active].iter_mut().zip(&alpha[s * lanes..s * lanes + active]) {
                    *t += a;
                    any |= a != 0.0;
                }
                if !any {
                    *word &= !(1u64 << b);
                }
                bits &= bits - 1;
            }
        }
    }

    /// `P(Z | y_{0:t})` of every lane, lane-major (`lanes × types`). Before the first step, the prior.
    pub fn type_posteriors(&mut self) -> &[f64] {
        let types = self.model.type_count();
        if self.steps == 0 {
            for lane in self.type_posterior.chunks_exact_mut(types) {
                lane.copy_from_slice(self.model.priors());
            }
            return &self.type_posterior;
        }
        let lanes = self.lanes;
        for (e, lane) in self.type_posterior.chunks_exact_mut(types).enumerate() {
            for (z, p) in lane.iter_mut().enumerate() {
                *p = self.type_lanes[z * lanes + e] * self.inverse[e];
            }
        }
        &self.type_posterior
    }

    /// `H(Z | y_{0:t})` in bits of each lane, into `out` (cleared first).
    pub fn type_entropies_bits(&mut self, out: &mut Vec<f64>) {
        let types = self.model.type_count();
        out.clear();
        out.extend(self.type_posteriors().chunks_exact(types).map(entropy_bits));
    }

    /// The most probable type of each lane (lowest index on ties), into `out` (cleared first).
    pub fn map_types(&mut self, out: &mut Vec<usize>) {
        let types = self.model.type_count();
        out.clear();
        out.extend(self.type_posteriors().chunks_exact(types).map(|p| argmax(p).unwrap_or(0)));
    }

    /// `log2 P(y_{0:t} | a_{0:t})` of each lane.
    pub fn log2_likelihoods(&self) -> &[f64] {
        &self.log2_likelihood
    }

    /// Lane `lane`'s `P(s_t | y_{0:t})` over states, after the last step.
    pub fn state_posterior(&self, lane: usize) -> Vec<f64> {
        let mut p = vec![0.0; self.model.state_count()];
        for s in self.support.iter() {
            p[s] = self.alpha[s * self.lanes + lane] * self.inverse[lane];
        }
        p
    }

    /// Per lane, into `out` (one number per lane, overwritten), `P(s_{t+1} = state | y_{0:t})`: the next
    /// step's prediction at one state, before that step's observations, without making the step. A
    /// policy that chooses its view from the predicted belief needs it only at the states its views
    /// cover. Before the first step, the initial distribution. Bit for bit the single filter's posterior
    /// pushed through the chain ([`Model::transitions`] from each state in ascending order, leaving out
    /// the states at most the floor), as the next step's prediction is before its emissions: the same
    /// terms in the same order.
    ///
    /// # Panics
    /// If `out` is shorter than the lanes or `state` is not a state of the model.
    pub fn predicted_mass(&self, state: usize, out: &mut [f64]) {
        let (lanes, out) = (self.lanes, &mut out[..self.lanes]);
        if self.steps == 0 {
            out.fill(self.model.initial()[state]);
            return;
        }
        out.fill(0.0);
        let (from, p) = self.model.predecessors(state);
        for (&s, &p) in from.iter().zip(p) {
            let s = s as usize;
            if !self.support.contains(s) {
                continue;
            }
            for ((o, &a), &inv) in out.iter_mut().zip(&self.alpha[s * lanes..(s + 1) * lanes]).zip(self.inverse.iter()) {
                // Adding +0 for a state at most the floor changes no sum, and keeps the loop branch-free.
                let a = a * inv;
                *o += if a > self.floor { a * p } else { 0.0 };
            }
        }
    }

    /// Number of states in the support kept (an upper bound on those with mass in some lane).
    pub fn support_size(&self) -> usize {
        self.support.len()
    }
}
