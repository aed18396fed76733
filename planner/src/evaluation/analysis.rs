//! Empirical checks of the paper's set-function properties on fixed policies.
//!
//! For fixed sensing policies, `I(X_e; Y_A)` is monotone and submodular in the
//! sensor set `A` (the paper's Lemma 4), while `I(Z; Y_A)` is only
//! ε-approximately submodular (Lemma 5): diminishing gains can fail for the
//! type. [`diminishing_gains`] measures, on common random numbers, every local
//! triple `(U, k, j)` and reports how often and by how much the gain of `j`
//! grows when `k` joins `U` — which is exactly the local form of a
//! submodularity violation.

use std::collections::HashMap;

use serde::Serialize;
use shared::filter::FilterError;
use shared::model::Model;
use shared::world::Objective;

use crate::evaluation::outcomes;
use crate::policy::SensingPolicy;
use crate::policy::team::Participant;

/// One `(U, k, j)` triple whose gain grew.
#[derive(Clone, Debug, Serialize)]
pub struct Violation {
    /// The base set `U`, sensor ids.
    pub base: Vec<u32>,
    /// The sensor `k` added to `U`.
    pub added: u32,
    /// The sensor `j` whose gain is compared.
    pub sensor: u32,
    /// `gain(j | U + k) − gain(j | U)`, bits; positive is a violation.
    pub excess_bits: f64,
    /// Standard error of `excess_bits`.
    pub std_error: f64,
}

/// Summary over all triples.
#[derive(Clone, Debug, Serialize)]
pub struct GainsReport {
    /// Objective measured.
    pub objective: Objective,
    /// Episodes per set.
    pub samples: usize,
    /// Largest set size evaluated.
    pub max_set_size: usize,
    /// Number of `(U, k, j)` triples checked.
    pub triples: usize,
    /// Triples whose estimated gain grew at all.
    pub increased: usize,
    /// Triples whose gain grew by more than three standard errors.
    pub significant: usize,
    /// The largest estimated excess, bits (≤ 0 when gains always diminished).
    pub max_excess_bits: f64,
    /// The significant violations, largest first (at most 20).
    pub worst: Vec<Violation>,
}

/// Evaluates every subset of `candidates` up to `max_set_size` sensors (all
/// with `policy`, on the same seed) and checks diminishing gains.
pub fn diminishing_gains(
    model: &Model,
    candidates: &[u32],
    policy: &dyn SensingPolicy,
    objective: Objective,
    max_set_size: usize,
    samples: usize,
    seed: u64,
) -> Result<GainsReport, FilterError> {
    let n = candidates.len();
    let mut values: HashMap<u64, Vec<f64>> = HashMap::new();
    for mask in 0u64..(1u64 << n) {
        if mask.count_ones() as usize > max_set_size {
            continue;
        }
        let participants: Vec<Participant<'_>> = (0..n)
            .filter(|i| mask & (1 << i) != 0)
            .map(|i| Participant { sensor: model.sensor_index(candidates[i]).expect("candidate ids are checked"), policy })
            .collect();
        let o = outcomes(model, &participants, objective, samples, seed)?;
        values.insert(mask, o.iter().map(|o| o.entropy_bits).collect());
    }
    let ids = |mask: u64| -> Vec<u32> { (0..n).filter(|i| mask & (1 << i) != 0).map(|i| candidates[i]).collect() };
    let mut triples = 0;
    let mut increased = 0;
    let mut max_excess = f64::NEG_INFINITY;
    let mut worst = Vec::new();
    for (&u, hu) in &values {
        if u.count_ones() as usize + 2 > max_set_size {
            continue;
        }
        for k in 0..n {
            for j in 0..n {
                let (bk, bj) = (1u64 << k, 1u64 << j);
                // The excess is symmetric in j and k, so each pair counts once.
                if k >= j || u & (bk | bj) != 0 {
                    continue;
                }
                let (huj, huk, hukj) = (&values[&(u | bj)], &values[&(u | bk)], &values[&(u | bk | bj)]);
                // excess = gain(j|U+k) − gain(j|U) = (H(U+k) − H(U+k+j)) − (H(U) − H(U+j)), per episode.
                let d: Vec<f64> = (0..samples).map(|i| huk[i] - hukj[i] - hu[i] + huj[i]).collect();
                let mean = d.iter().sum::<f64>() / samples as f64;
                let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (samples.max(2) - 1) as f64;
                let se = (var / samples as f64).sqrt();
                triples += 1;
                if mean > 0.0 {
                    increased += 1;
                }
                max_excess = max_excess.max(mean);
                if mean > 3.0 * se && mean > 1e-12 {
                    worst.push(Violation { base: ids(u), added: candidates[k], sensor: candidates[j], excess_bits: mean, std_error: se });
                }
            }
        }
    }
    worst.sort_by(|a, b| b.excess_bits.total_cmp(&a.excess_bits).then_with(|| a.base.cmp(&b.base)).then(a.added.cmp(&b.added)).then(a.sensor.cmp(&b.sensor)));
    let significant = worst.len();
    worst.truncate(20);
    Ok(GainsReport {
        objective,
        samples,
        max_set_size,
        triples,
        increased,
        significant,
        max_excess_bits: if triples == 0 { 0.0 } else { max_excess },
        worst,
    })
}
