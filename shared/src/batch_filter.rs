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
//! - every sum over states (normalisation, type posterior) runs in ascending
//!   state order per lane, as the single filter's does;
//! - emissions are [`Model::apply_emission_in_view_lane`], the single filter's
//!   own update applied to one lane.
//!
//! Its cost follows the belief, not the grid: it keeps the union over lanes of
//! the states that may hold mass (a bit set, visited in ascending order), which
//! starts at the start cells, grows at most one cell per step and leaves out
//! states every lane's detections zeroed. Across lanes the inner loops run over
//! contiguous memory, which the compiler vectorises.
//!
//! Only the type objective is tracked; the trajectory entropy needs the single
//! filter.

use std::vec;
use std::vec::Vec;

use crate::entropy::{argmax, entropy_bits};
use crate::filter::{FilterError, SensorObservation};
use crate::model::Model;

/// Most episodes one pass serves where the caller may choose: enough to spread the cost of each
/// state's bookkeeping over many lanes, few enough that the beliefs stay small
/// (`states · lanes · 16` bytes). Measured at 100×100, T 80, M 100 (a training iteration): 16 lanes
/// 135 ms, 32 lanes 120, 64 (passes of 52 and 48) 102, 128 (one pass of 100) 122.
pub const LANES: usize = 64;

/// Forward filters of `lanes` episodes. Reusable across batches with [`BatchFilter::reset`].
#[derive(Clone, Debug)]
pub struct BatchFilter<'m> {
    model: &'m Model,
    lanes: usize,
    /// `P(s_t | y_{0:t})` of lane `e` at `s · lanes + e` for the states in `support`; the rows of other
    /// states are stale and never read.
    alpha: Vec<f64>,
    scratch: Vec<f64>,
    /// Every state with mass in some lane has its bit set (a set bit may still have none).
    support: StateSet,
    next_support: StateSet,
    initial_support: StateSet,
    /// Per lane, `Σ log2` of the step's shared emission factors, then the running log-likelihood.
    shared_log2: Vec<f64>,
    log2_likelihood: Vec<f64>,
    totals: Vec<f64>,
    /// `P(Z = z | y)` of lane `e` at `e · types + z`.
    type_posterior: Vec<f64>,
    /// The same sums, type-major (lane `e` of type `z` at `z · lanes + e`), made by each step.
    type_lanes: Vec<f64>,
    steps: usize,
}

impl<'m> BatchFilter<'m> {
    /// Filters for `lanes` episodes of `model`.
    pub fn new(model: &'m Model, lanes: usize) -> Self {
        let n = model.state_count();
        let mut initial_support = StateSet::new(n);
        for (s, &p) in model.initial().iter().enumerate() {
            if p != 0.0 {
                initial_support.insert(s);
            }
        }
        BatchFilter {
            model,
            lanes,
            alpha: vec![0.0; n * lanes],
            scratch: vec![0.0; n * lanes],
            support: StateSet::new(n),
            next_support: StateSet::new(n),
            initial_support,
            shared_log2: vec![0.0; lanes],
            log2_likelihood: vec![0.0; lanes],
            totals: vec![0.0; lanes],
            type_posterior: vec![0.0; lanes * model.type_count()],
            type_lanes: vec![0.0; lanes * model.type_count()],
            steps: 0,
        }
    }

    /// Number of episodes filtered side by side.
    pub fn lanes(&self) -> usize {
        self.lanes
    }

    /// Forgets all observations of every lane: back to before step 0.
    pub fn reset(&mut self) {
        self.steps = 0;
        self.log2_likelihood.fill(0.0);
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
        let (step, lanes) = (self.steps, self.lanes);
        if step == 0 {
            let (alpha, initial) = (&mut self.alpha, self.model.initial());
            self.support.clone_from(&self.initial_support);
            for s in self.support.iter() {
                alpha[s * lanes..(s + 1) * lanes].fill(initial[s]);
            }
        } else {
            self.predict();
        }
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
        // Per lane in ascending state order, as the single filter sums; rows every lane zeroed leave.
        // (Plain loops, not closures, in these hot paths: a closure is not compiled for AVX2 with its caller.)
        let (alpha, totals) = (&self.alpha, &mut self.totals);
        totals.fill(0.0);
        for (i, word) in self.support.words.iter_mut().enumerate() {
            let mut bits = *word;
            while bits != 0 {
                let b = bits.trailing_zeros();
                let s = i * 64 + b as usize;
                let mut any = false;
                for (t, &a) in totals.iter_mut().zip(&alpha[s * lanes..(s + 1) * lanes]) {
                    *t += a;
                    any |= a != 0.0;
                }
                if !any {
                    *word &= !(1u64 << b);
                }
                bits &= bits - 1;
            }
        }
        if let Some(lane) = totals.iter().position(|&t| t.is_nan() || t <= 0.0) {
            return Err((lane, FilterError::Impossible { step }));
        }
        for (t, (l, shared)) in totals.iter_mut().zip(self.log2_likelihood.iter_mut().zip(&self.shared_log2)) {
            *l += t.log2() + shared;
            *t = 1.0 / *t;
        }
        // The type posterior is summed in the same pass, per lane in ascending state order (each type's
        // states are one contiguous block), as the single filter sums it.
        let (alpha, inverse, sums) = (&mut self.alpha, &self.totals, &mut self.type_lanes);
        let nf = self.model.free_cell_count();
        sums.fill(0.0);
        for s in self.support.iter() {
            let z = s / nf;
            for ((a, &inv), t) in alpha[s * lanes..(s + 1) * lanes].iter_mut().zip(inverse).zip(&mut sums[z * lanes..(z + 1) * lanes]) {
                *a *= inv;
                *t += *a;
            }
        }
        self.steps += 1;
        Ok(())
    }

    #[inline(always)]
    fn predict(&mut self) {
        let (model, lanes) = (self.model, self.lanes);
        let mut next = std::mem::replace(&mut self.next_support, StateSet::new(0));
        next.clear();
        for s in self.support.iter() {
            for &t in model.transitions(s).0 {
                next.insert(t as usize);
            }
        }
        // A predecessor outside the support has no mass and is skipped (the single filter adds nothing for
        // it either); the first term is stored, not added to zero, which rounds the same.
        let (alpha, scratch, support) = (&self.alpha, &mut self.scratch, &self.support);
        for t in next.iter() {
            let out = &mut scratch[t * lanes..(t + 1) * lanes];
            let (from, p) = model.predecessors(t);
            let mut first = true;
            for (&s, &p) in from.iter().zip(p) {
                if !support.contains(s as usize) {
                    continue;
                }
                let row = &alpha[s as usize * lanes..(s as usize + 1) * lanes];
                if first {
                    for (o, &a) in out.iter_mut().zip(row) {
                        *o = a * p;
                    }
                    first = false;
                } else {
                    for (o, &a) in out.iter_mut().zip(row) {
                        *o += a * p;
                    }
                }
            }
            debug_assert!(!first, "every state of the next support has a predecessor in the support");
        }
        self.next_support = std::mem::replace(&mut self.support, next);
        std::mem::swap(&mut self.alpha, &mut self.scratch);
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
                *p = self.type_lanes[z * lanes + e];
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
            p[s] = self.alpha[s * self.lanes + lane];
        }
        p
    }

    /// Number of states in the support kept (an upper bound on those with mass in some lane).
    pub fn support_size(&self) -> usize {
        self.support.len()
    }
}

/// A set of state indices as bits, visited in ascending order.
#[derive(Clone, Debug, PartialEq, Eq)]
struct StateSet {
    words: Vec<u64>,
}

impl StateSet {
    fn new(states: usize) -> Self {
        StateSet { words: vec![0; states.div_ceil(64)] }
    }

    fn clear(&mut self) {
        self.words.fill(0);
    }

    #[inline(always)]
    fn insert(&mut self, s: usize) {
        self.words[s / 64] |= 1 << (s % 64);
    }

    #[inline(always)]
    fn contains(&self, s: usize) -> bool {
        self.words[s / 64] & (1 << (s % 64)) != 0
    }

    fn len(&self) -> usize {
        self.words.iter().map(|w| w.count_ones() as usize).sum()
    }

    /// The states in ascending order.
    #[inline(always)]
    fn iter(&self) -> impl Iterator<Item = usize> + '_ {
        self.words.iter().enumerate().flat_map(|(i, &word)| Bits(word).map(move |b| i * 64 + b))
    }
}

/// The set bits of a word, lowest first.
struct Bits(u64);

impl Iterator for Bits {
    type Item = usize;

    #[inline(always)]
    fn next(&mut self) -> Option<usize> {
        if self.0 == 0 {
            return None;
        }
        let b = self.0.trailing_zeros() as usize;
        self.0 &= self.0 - 1;
        Some(b)
    }
}
