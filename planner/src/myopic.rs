//! The one-step information-gain policy: each sensor keeps the posterior
//! over environment states given its own history, and takes the view whose
//! next observation minimises the expected `H(Z)`.
//!
//! It is decentralised (a sensor sees only its own record, as a trained
//! policy does), so an LSTM can represent it; it is greedy in time, so it
//! ignores what later steps could gain. It is the strongest simple adaptive
//! baseline the trained policies must beat.

use shared::entropy::entropy_bits;
use shared::model::Model;
use shared::{Observation, ViewAction};

use crate::policy::SensingPolicy;

/// The myopic policy of model sensor `sensor`. Per-episode memory: the
/// predicted belief `P(s_t | own history)` over states, as `f32`.
#[derive(Clone, Copy, Debug)]
pub struct Myopic<'m> {
    model: &'m Model,
    sensor: usize,
}

impl<'m> Myopic<'m> {
    /// The policy of model sensor `sensor`.
    pub fn new(model: &'m Model, sensor: usize) -> Self {
        Myopic { model, sensor }
    }

    /// `E_o[H(Z | b·o)]` for view `action`, from the predicted belief `b`.
    ///
    /// Each observation's type masses follow from three sums per type over `b`: its total `T_z`, its mass
    /// in view `V_z` and its mass at the detected cell. With detection `d`, false alarm `q` and `n` cells
    /// in view, nothing is seen with mass `(1 − q)(T_z − d·V_z)` and a detection at cell `c` with
    /// `d·b_z(c) + (q / n)(T_z − d·V_z)`, exactly the likelihoods of [`Model::apply_emission`] summed; so
    /// the cost is `types × |view|` per view instead of a pass over every state per observation.
    fn expected_type_entropy(&self, belief: &[f64], totals: &[f64], action: ViewAction) -> f64 {
        let (nf, nt) = (self.model.free_cell_count(), self.model.type_count());
        let sensor = &self.model.sensors()[self.sensor];
        let cells = sensor.view_cells(action);
        let (d, q) = (sensor.detection, sensor.false_alarm);
        let base = q / cells.len().max(1) as f64;
        let free: Vec<usize> = cells.iter().map(|&c| self.model.free_index(c).expect("view cells are free")).collect();
        // Per type: the mass a miss leaves, T_z − d·V_z.
        let missed: Vec<f64> = (0..nt).map(|z| totals[z] - d * free.iter().map(|&f| belief[z * nf + f]).sum::<f64>()).collect();
        let mut types = vec![0.0; nt];
        let mut expected = 0.0;
        let mut add = |types: &mut [f64]| {
            let p: f64 = types.iter().sum();
            if p > 0.0 {
                types.iter_mut().for_each(|t| *t /= p);
                expected += p * entropy_bits(types);
            }
        };
        for (t, &m) in types.iter_mut().zip(&missed) {
            *t = (1.0 - q) * m;
        }
        add(&mut types);
        for &f in &free {
            for (z, t) in types.iter_mut().enumerate() {
                *t = d * belief[z * nf + f] + base * missed[z];
            }
            add(&mut types);
        }
        expected
    }
}

impl SensingPolicy for Myopic<'_> {
    fn describe(&self) -> String {
        "myopic".into()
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
        let belief: Vec<f64> = memory.iter().map(|&m| m as f64).collect();
        let nf = self.model.free_cell_count();
        let totals: Vec<f64> = belief.chunks_exact(nf).map(|block| block.iter().sum()).collect();
        let mut best = (f64::INFINITY, ViewAction::NW);
        for a in ViewAction::ALL {
            let h = self.expected_type_entropy(&belief, &totals, a);
            // Ties go to the lower index.
            if h < best.0 {
                best = (h, a);
            }
        }
        let mut p = [0.0; ViewAction::COUNT];
        p[best.1.index()] = 1.0;
        p
    }
    fn observe(&self, memory: &mut [f32], action: ViewAction, observation: Observation) {
        let mut belief: Vec<f64> = memory.iter().map(|&m| m as f64).collect();
        if self.model.apply_emission(self.sensor, action, observation, &mut belief).is_err() {
            return;
        }
        let total: f64 = belief.iter().sum();
        if total <= 0.0 {
            return;
        }
        memory.fill(0.0);
        let mut next = vec![0.0f64; belief.len()];
        for (s, &b) in belief.iter().enumerate() {
            if b == 0.0 {
                continue;
            }
            let (to, p) = self.model.transitions(s);
            for (&t, &p) in to.iter().zip(p) {
                next[t as usize] += b / total * p;
            }
        }
        for (m, n) in memory.iter_mut().zip(next) {
            *m = n as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn expected_entropy_from_sums_equals_the_dense_update() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        for name in ["tiny", "paper-stoch-large", "paper-det-small"] {
            let mut scenario = builtin(name).unwrap();
            for (k, s) in scenario.sensors.iter_mut().enumerate() {
                s.false_alarm = [0.0, 0.05, 0.3][k % 3];
                s.detection = [0.9, 1.0, 0.4][k % 3];
            }
            let model = Model::new(&scenario).unwrap();
            for sensor in 0..model.sensors().len() {
                for _ in 0..5 {
                    let mut belief: Vec<f64> = (0..model.state_count()).map(|_| if rng.random::<f64>() < 0.3 { 0.0 } else { rng.random() }).collect();
                    let total: f64 = belief.iter().sum();
                    belief.iter_mut().for_each(|b| *b /= total);
                    let nf = model.free_cell_count();
                    let totals: Vec<f64> = belief.chunks_exact(nf).map(|b| b.iter().sum()).collect();
                    for a in ViewAction::ALL {
                        let fast = Myopic::new(&model, sensor).expected_type_entropy(&belief, &totals, a);
                        let dense = dense_expected_type_entropy(&model, sensor, &belief, a);
                        assert!((fast - dense).abs() <= 1e-12 * (1.0 + dense), "{name} sensor {sensor} {a}: {fast} against {dense}");
                    }
                }
            }
        }
    }
    use crate::exact::exact;
    use crate::optimal::optimal;
    use crate::policy::Fixed;
    use crate::team::Participant;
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
