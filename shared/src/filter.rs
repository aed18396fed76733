//! The exact forward (HMM) filter over environment states.
//!
//! Given any set of sensors' view actions and observations, step by step, the
//! filter keeps the posterior `P(s_t | y_{0:t})` over environment states,
//! scaled to sum to one after every step so that long horizons never
//! underflow; the scale factors accumulate into the log-likelihood.
//! From it come the posterior over the type `Z`, `H(Z | y)`, the MAP type and,
//! when enabled, the exact trajectory entropy `H(X_e | y)` by the recursion of
//! Hernando, Crespi & Cybenko (2005).
//!
//! A sensor that reports nothing at a step (a crashed node, a dropped message)
//! is simply left out of that step's observations: a missing observation
//! carries no information, which is the same as marginalising it out.
//!
//! A key design decision is that a state whose normalised mass is at most
//! [`NEGLIGIBLE_MASS`] (2⁻⁷⁰, about 8.5 · 10⁻²²) is dropped before the next
//! prediction: it passes nothing on. At site scale most of a belief's support is
//! the tail of where the robot might be (at a generated 100×100 building, T 80,
//! a fifth of the states with mass hold less than that in every episode), and the
//! cost of a step follows the support. A step drops at most `states · 2⁻⁷⁰` of
//! the normalised mass, about 10⁻¹⁶ with 120,000 states (200×200 cells, three
//! types), so the numbers are those of the filter that keeps every state to far
//! better than the 10⁻¹² the project holds its filters to; a property test holds
//! the two to that on generated buildings, and [`ForwardFilter::keeping_every_state`]
//! is that filter. The one observable difference: observations possible only
//! through dropped states are [`FilterError::Impossible`], where under the model
//! that happens with probability about that of the dropped mass.

use std::vec;
use std::vec::Vec;

use crate::entropy::{argmax, entropy_bits};
use crate::model::{Model, OutsideView};
use crate::{Observation, ViewAction};

/// One sensor's contribution to one time step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SensorObservation {
    /// Position of the sensor in [`Model::sensors`].
    pub sensor: usize,
    /// The view it chose at this step.
    pub action: ViewAction,
    /// What it observed.
    pub observation: Observation,
}

/// Why a filter step failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FilterError {
    /// An observation outside the chosen view.
    #[error("step {step}: {source}")]
    OutsideView {
        /// Zero-based time step.
        step: usize,
        /// The offending observation.
        source: OutsideView,
    },
    /// The observations have probability zero under the model, or are possible only through states
    /// the filter dropped for their negligible mass ([`NEGLIGIBLE_MASS`]).
    #[error("step {step}: the observations so far are impossible under the model (or possible only through states of mass at most 2^-70, which the filter drops)")]
    Impossible {
        /// Zero-based time step.
        step: usize,
    },
    /// A sensor position outside the model.
    #[error("step {step}: no sensor at position {sensor}")]
    UnknownSensor {
        /// Zero-based time step.
        step: usize,
        /// The position given.
        sensor: usize,
    },
}

/// A state with at most this normalised mass is dropped before the next prediction (module docs): 2⁻⁷⁰.
pub const NEGLIGIBLE_MASS: f64 = 1.0 / (1u128 << 70) as f64;

/// Forward filter state. Reusable across episodes with [`ForwardFilter::reset`].
#[derive(Clone, Debug)]
pub struct ForwardFilter<'m> {
    model: &'m Model,
    /// States with at most this normalised mass pass nothing on: [`NEGLIGIBLE_MASS`], or 0 to keep
    /// every one with mass.
    floor: f64,
    /// Normalised `P(s_t | y_{0:t})`.
    alpha: Vec<f64>,
    scratch: Vec<f64>,
    /// Per state: `H(S_{0:t-1} | S_t = s, y_{0:t})` in bits, when tracked.
    history_entropy: Option<(Vec<f64>, Vec<f64>)>,
    /// `P(Z | y_{0:t})`, made by each step (the prior is given before the first).
    type_posterior: Vec<f64>,
    log2_likelihood: f64,
    steps: usize,
}

impl<'m> ForwardFilter<'m> {
    /// A filter that tracks the type posterior only.
    pub fn new(model: &'m Model) -> Self {
        ForwardFilter {
            model,
            floor: NEGLIGIBLE_MASS,
            alpha: vec![0.0; model.state_count()],
            scratch: vec![0.0; model.state_count()],
            history_entropy: None,
            type_posterior: vec![0.0; model.type_count()],
            log2_likelihood: 0.0,
            steps: 0,
        }
    }

    /// A filter that also tracks the trajectory entropy `H(X_e | y)`.
    pub fn with_trajectory_entropy(model: &'m Model) -> Self {
        let mut f = Self::new(model);
        f.history_entropy = Some((vec![0.0; model.state_count()], vec![0.0; model.state_count()]));
        f
    }

    /// The same filter, but one that drops no state for its small mass: every state with mass passes
    /// it on (module docs). The reference the default filter is tested against.
    pub fn keeping_every_state(mut self) -> Self {
        self.floor = 0.0;
        self
    }

    /// Forgets all observations: back to before step 0.
    pub fn reset(&mut self) {
        self.steps = 0;
        self.log2_likelihood = 0.0;
    }

    /// Number of steps taken.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Advances one time step (the first call uses the initial distribution)
    /// and conditions on this step's observations.
    ///
    /// # Errors
    /// On an impossible observation the filter is left in an unspecified
    /// state; [`reset`](Self::reset) it before reuse.
    pub fn step(&mut self, observations: &[SensorObservation]) -> Result<(), FilterError> {
        let step = self.steps;
        if step == 0 {
            self.alpha.copy_from_slice(self.model.initial());
            if let Some((h, _)) = &mut self.history_entropy {
                h.fill(0.0);
            }
        } else {
            self.predict();
        }
        // Each emission touches only its view's cells and leaves out the factor every other cell shares,
        // which the normalisation below makes no matter but for the likelihood.
        let mut log2_shared = 0.0;
        for o in observations {
            if o.sensor >= self.model.sensors().len() {
                return Err(FilterError::UnknownSensor { step, sensor: o.sensor });
            }
            let shared = self
                .model
                .apply_emission_in_view(o.sensor, o.action, o.observation, &mut self.alpha)
                .map_err(|source| FilterError::OutsideView { step, source })?;
            if shared != 1.0 {
                log2_shared += shared.log2();
            }
        }
        // Each type's mass, then the total as their sum in type order, and the type posterior from the
        // sums before normalising: the batched filter adds the same numbers in the same order.
        let nf = self.model.free_cell_count();
        let mut total = 0.0;
        for (z, u) in self.type_posterior.iter_mut().enumerate() {
            let mut sum = 0.0;
            for &a in &self.alpha[z * nf..(z + 1) * nf] {
                sum += a;
            }
            *u = sum;
            total += sum;
        }
        if total.is_nan() || total <= 0.0 {
            return Err(FilterError::Impossible { step });
        }
        let inv = 1.0 / total;
        self.alpha.iter_mut().for_each(|a| *a *= inv);
        self.type_posterior.iter_mut().for_each(|u| *u *= inv);
        self.log2_likelihood += total.log2() + log2_shared;
        self.steps += 1;
        Ok(())
    }

    fn predict(&mut self) {
        let (model, floor) = (self.model, self.floor);
        self.scratch.fill(0.0);
        match &mut self.history_entropy {
            None => {
                for (s, &a) in self.alpha.iter().enumerate() {
                    // Masses are never negative, so with a floor of 0 this skips exactly the empty states.
                    if a <= floor {
                        continue;
                    }
                    let (to, p) = model.transitions(s);
                    for (&t, &p) in to.iter().zip(p) {
                        self.scratch[t as usize] += a * p;
                    }
                }
            }
            Some((h, acc)) => {
                // h'(s') = Σ_s q(s|s') (h(s) − log q(s|s')), q(s|s') = w(s,s') / d(s'),
                // w = α(s) P(s'|s), d = Σ_s w, rearranged as (Σ w (h − log w)) / d + log d.
                acc.fill(0.0);
                for (s, &a) in self.alpha.iter().enumerate() {
                    // Masses are never negative, so with a floor of 0 this skips exactly the empty states.
                    if a <= floor {
                        continue;
                    }
                    let (to, p) = model.transitions(s);
                    for (&t, &p) in to.iter().zip(p) {
                        let w = a * p;
                        // A product that underflows to zero contributes nothing (and 0 · log 0 would be NaN).
                        if w == 0.0 {
                            continue;
                        }
                        self.scratch[t as usize] += w;
                        acc[t as usize] += w * (h[s] - w.log2());
                    }
                }
                for ((hs, &num), &d) in h.iter_mut().zip(acc.iter()).zip(&self.scratch) {
                    *hs = if d > 0.0 { num / d + d.log2() } else { 0.0 };
                }
            }
        }
        std::mem::swap(&mut self.alpha, &mut self.scratch);
    }

    /// `P(s_t | y_{0:t})` over states, after the last step.
    pub fn state_posterior(&self) -> &[f64] {
        &self.alpha
    }

    /// `log2 P(y_{0:t} | a_{0:t})`: the log-likelihood of the observations given the actions.
    pub fn log2_likelihood(&self) -> f64 {
        self.log2_likelihood
    }

    /// `P(Z | y_{0:t})`. Before the first step this is the prior.
    pub fn type_posterior(&mut self) -> &[f64] {
        if self.steps == 0 {
            self.type_posterior.copy_from_slice(self.model.priors());
        }
        &self.type_posterior
    }

    /// `H(Z | y_{0:t})` in bits.
    pub fn type_entropy_bits(&mut self) -> f64 {
        entropy_bits(self.type_posterior())
    }

    /// The most probable type (lowest index on ties).
    pub fn map_type(&mut self) -> usize {
        argmax(self.type_posterior()).unwrap_or(0)
    }

    /// `H(S_{0:t} | y_{0:t})` in bits, or `None` when the filter was built
    /// without trajectory tracking. `0` before the first step.
    pub fn trajectory_entropy_bits(&self) -> Option<f64> {
        let (h, _) = self.history_entropy.as_ref()?;
        if self.steps == 0 {
            return Some(0.0);
        }
        let v: f64 = self
            .alpha
            .iter()
            .zip(h)
            .filter(|(&p, _)| p > 0.0)
            .map(|(&p, &hs)| p * (hs - p.log2()))
            .sum();
        Some(v.max(0.0))
    }
}
