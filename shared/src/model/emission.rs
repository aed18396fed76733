//! What a sensor's observation says about the state: its likelihood ([`Model::emission`]), applied
//! to a belief over every state (`apply_emission`), over the view's cells alone up to a factor every
//! other cell shares (`apply_emission_in_view`, per lane for batched beliefs), or described for a filter
//! to fuse into its own pass (`emission_in_view`); and the observation's draw.
//!
//! Not for: beliefs over time (`filter`, `batch_filter`) or where the views' cells come from (`compile`).

use rand::Rng;

use super::Model;
use crate::{Observation, ViewAction};

/// An observation the model gives probability zero for this view.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("observation {observation:?} lies outside the view {action} of sensor {sensor_id}")]
pub struct OutsideView {
    /// Id of the sensor.
    pub sensor_id: u32,
    /// The view it chose.
    pub action: ViewAction,
    /// What it reported.
    pub observation: Observation,
}

/// How one observation scales a belief, up to a factor every state shares
/// ([`Model::emission_in_view`]). Free cells are indices into
/// [`Model::free_cells`]; each applies to the states of every type on that cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum InViewEmission<'m> {
    /// Every state on a cell of `free` is multiplied by `miss`, except those on free cell `hit.0`,
    /// multiplied by `hit.1`; every state, in view or not, also by `shared`, which the filter's
    /// normalisation absorbs.
    Scale {
        /// The view's free cells, ascending.
        free: &'m [u32],
        /// The factor of a cell in view but not detected.
        miss: f64,
        /// The detected cell and its factor, if the observation is a detection.
        hit: Option<(usize, f64)>,
        /// The factor shared by every state.
        shared: f64,
    },
    /// A detection without false alarms: every state becomes zero but those on free cell `cell`, which
    /// are multiplied by `detection`.
    Collapse {
        /// The detected free cell.
        cell: usize,
        /// The sensor's detection probability.
        detection: f64,
    },
    /// Every state of free cell `f` is multiplied by `likelihood[f]` (a null observation of a sensor
    /// whose every miss is a false alarm).
    Dense(&'m [f64]),
}

impl Model {
    /// `E_i(o | s, a)` for sensor position `sensor`.
    pub fn emission(&self, sensor: usize, action: ViewAction, s: usize, o: Observation) -> f64 {
        let sm = &self.sensors[sensor];
        let view = &sm.views[action.index()];
        let f = s % self.free_cells.len();
        match o.cell() {
            None => view.null_likelihood[f],
            Some(c) => {
                if view.cells.binary_search(&c).is_err() {
                    return 0.0;
                }
                let miss = if view.in_view[f] { 1.0 - sm.detection } else { 1.0 };
                let hit = if view.in_view[f] && self.free_cells[f] == c { sm.detection } else { 0.0 };
                hit + miss * sm.false_alarm / view.cells.len() as f64
            }
        }
    }

    /// Multiplies `alpha` (over states) by the likelihood of observation `o`
    /// of sensor position `sensor` under view `action`.
    ///
    /// # Errors
    /// [`OutsideView`] when `o` names a cell outside the view: the model gives
    /// it probability zero for every state.
    pub fn apply_emission(&self, sensor: usize, action: ViewAction, o: Observation, alpha: &mut [f64]) -> Result<(), OutsideView> {
        let sm = &self.sensors[sensor];
        let view = &sm.views[action.index()];
        let nf = self.free_cells.len();
        match o.cell() {
            None => {
                for block in alpha.chunks_exact_mut(nf) {
                    for (a, l) in block.iter_mut().zip(&view.null_likelihood) {
                        *a *= l;
                    }
                }
            }
            Some(c) => {
                let outside = OutsideView { sensor_id: sm.id, action, observation: o };
                if view.cells.binary_search(&c).is_err() {
                    return Err(outside);
                }
                let fc = self.free_index(c).ok_or(outside)?;
                if sm.false_alarm == 0.0 {
                    for block in alpha.chunks_exact_mut(nf) {
                        let keep = block[fc] * sm.detection;
                        block.fill(0.0);
                        block[fc] = keep;
                    }
                } else {
                    let base = sm.false_alarm / view.cells.len() as f64;
                    for block in alpha.chunks_exact_mut(nf) {
                        for (f, a) in block.iter_mut().enumerate() {
                            let miss = if view.in_view[f] { 1.0 - sm.detection } else { 1.0 };
                            let hit = if f == fc { sm.detection } else { 0.0 };
                            *a *= hit + miss * base;
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// [`apply_emission`](Self::apply_emission) up to a constant factor, touching only the view's cells:
    /// multiplies each state whose cell is in view by its likelihood of `o` divided by the likelihood
    /// every cell outside the view shares, and returns that shared likelihood (`1 − false_alarm` for the
    /// null observation, `false_alarm / |view|` for a detection). Multiplying `alpha` by the returned
    /// value gives `apply_emission`'s result up to rounding, and exactly for a sensor without false
    /// alarms (whose detections take the dense path of `apply_emission` and return 1). A forward filter,
    /// which normalises after the step's emissions, needs no more; the cost is `types × |view|` instead
    /// of every state.
    ///
    /// # Errors
    /// As [`apply_emission`](Self::apply_emission).
    pub fn apply_emission_in_view(&self, sensor: usize, action: ViewAction, o: Observation, alpha: &mut [f64]) -> Result<f64, OutsideView> {
        self.apply_emission_in_view_lane(sensor, action, o, alpha, 1, 0)
    }

    /// [`apply_emission_in_view`](Self::apply_emission_in_view) for lane `lane` of beliefs stored
    /// state-major over `lanes` lanes (`alpha[s · lanes + lane]`), as a batched filter keeps many
    /// episodes: the same operations on the same numbers, lane by lane. A sensor without false alarms
    /// that detects something zeroes every state of the lane but the detected cell's.
    ///
    /// # Errors
    /// As [`apply_emission`](Self::apply_emission).
    ///
    /// # Panics
    /// If `alpha` does not hold `state_count() · lanes` values or `lane ≥ lanes`.
    pub fn apply_emission_in_view_lane(&self, sensor: usize, action: ViewAction, o: Observation, alpha: &mut [f64], lanes: usize, lane: usize) -> Result<f64, OutsideView> {
        assert!(lane < lanes && alpha.len() == self.state_count() * lanes, "{} beliefs of {} lanes for {} states", alpha.len(), lanes, self.state_count());
        let nf = self.free_cells.len();
        let at = |z: usize, f: usize| (z * nf + f) * lanes + lane;
        match self.emission_in_view(sensor, action, o)? {
            InViewEmission::Scale { free, miss, hit, shared } => {
                for z in 0..self.type_count() {
                    for &f in free {
                        alpha[at(z, f as usize)] *= match hit {
                            Some((cell, h)) if cell == f as usize => h,
                            _ => miss,
                        };
                    }
                }
                Ok(shared)
            }
            InViewEmission::Collapse { cell, detection } => {
                for z in 0..self.type_count() {
                    let keep = alpha[at(z, cell)] * detection;
                    for f in 0..nf {
                        alpha[at(z, f)] = 0.0;
                    }
                    alpha[at(z, cell)] = keep;
                }
                Ok(1.0)
            }
            InViewEmission::Dense(likelihood) => {
                for z in 0..self.type_count() {
                    for (f, l) in likelihood.iter().enumerate() {
                        alpha[at(z, f)] *= l;
                    }
                }
                Ok(1.0)
            }
        }
    }

    /// What [`apply_emission_in_view_lane`](Self::apply_emission_in_view_lane) does to a belief for
    /// observation `o` of sensor position `sensor` under view `action`, described instead of applied,
    /// so that a filter can fuse it into another pass over the belief.
    ///
    /// # Errors
    /// As [`apply_emission`](Self::apply_emission).
    pub fn emission_in_view(&self, sensor: usize, action: ViewAction, o: Observation) -> Result<InViewEmission<'_>, OutsideView> {
        let sm = &self.sensors[sensor];
        let view = &sm.views[action.index()];
        let outside_view = OutsideView { sensor_id: sm.id, action, observation: o };
        let outside = 1.0 - sm.false_alarm;
        match o.cell() {
            None if outside > 0.0 => Ok(InViewEmission::Scale { free: &view.free, miss: 1.0 - sm.detection, hit: None, shared: outside }),
            // Every state has likelihood zero: the dense update's result.
            None => Ok(InViewEmission::Dense(&view.null_likelihood)),
            Some(c) => {
                if view.cells.binary_search(&c).is_err() {
                    return Err(outside_view);
                }
                let fc = self.free_index(c).ok_or(outside_view)?;
                if sm.false_alarm > 0.0 {
                    let base = sm.false_alarm / view.cells.len() as f64;
                    let (miss, hit) = (1.0 - sm.detection, 1.0 - sm.detection + sm.detection / base);
                    Ok(InViewEmission::Scale { free: &view.free, miss, hit: Some((fc, hit)), shared: base })
                } else {
                    Ok(InViewEmission::Collapse { cell: fc, detection: sm.detection })
                }
            }
        }
    }

    /// Draws sensor position `sensor`'s observation of state `s` under view `action`.
    /// Always consumes exactly two uniforms from `rng`.
    pub fn sample_observation<R: Rng + ?Sized>(&self, sensor: usize, action: ViewAction, s: usize, rng: &mut R) -> Observation {
        let (u_detect, u_false): (f64, f64) = (rng.random(), rng.random());
        let sm = &self.sensors[sensor];
        let view = &sm.views[action.index()];
        let f = s % self.free_cells.len();
        if view.in_view[f] && u_detect < sm.detection {
            return Observation(self.free_cells[f] + 1);
        }
        if u_false < sm.false_alarm && !view.cells.is_empty() {
            let k = ((u_false / sm.false_alarm) * view.cells.len() as f64) as usize;
            return Observation(view.cells[k.min(view.cells.len() - 1)] + 1);
        }
        Observation::NULL
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::builtin;

    #[test]
    fn emission_matches_sampling_frequencies() {
        use rand::SeedableRng;
        let m = Model::new(&builtin("tiny").unwrap()).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for sensor in 0..m.sensors().len() {
            for a in ViewAction::ALL {
                for s in 0..m.state_count() {
                    let n = 20_000;
                    let mut counts = std::collections::HashMap::new();
                    for _ in 0..n {
                        *counts.entry(m.sample_observation(sensor, a, s, &mut rng)).or_insert(0usize) += 1;
                    }
                    let mut total = m.emission(sensor, a, s, Observation::NULL);
                    for c in 0..(m.observation_count() - 1) as u16 {
                        total += m.emission(sensor, a, s, Observation(c + 1));
                    }
                    assert!((total - 1.0).abs() < 1e-12);
                    for (o, k) in counts {
                        let p = m.emission(sensor, a, s, o);
                        let f = k as f64 / n as f64;
                        assert!((p - f).abs() < 0.015, "sensor {sensor} {a} state {s} {o:?}: {p} vs {f}");
                    }
                }
            }
        }
    }
}
