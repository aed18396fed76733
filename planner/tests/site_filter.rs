//! The batched forward filter on generated buildings (walls, doors, several types, sensors of mixed
//! ranges and rates) gives every lane exactly the single filter's numbers, and keeps as its support
//! exactly the states that hold mass in some lane. Beside the paper scenarios of
//! `shared/tests/batch_filter.rs`, these worlds make moves that skip far in state order (a row of the
//! grid), which is how far the batch filter's in-place sweep must hold its new rows back.

use planner::generate::{building, BuildingSpec};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::batch_filter::BatchFilter;
use shared::filter::{ForwardFilter, SensorObservation};
use shared::model::Model;
use shared::ViewAction;

/// Per lane, an episode of `model` with every sensor on a random view at every step.
fn random_view_records(model: &Model, lanes: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<Vec<SensorObservation>>> {
    (0..lanes)
        .map(|_| {
            let mut state = model.sample_initial(rng);
            (0..model.horizon())
                .map(|t| {
                    if t > 0 {
                        state = model.sample_next(state, rng);
                    }
                    (0..model.sensors().len())
                        .map(|i| {
                            let action = ViewAction::from_index(rng.random_range(0..ViewAction::COUNT)).unwrap();
                            SensorObservation { sensor: i, action, observation: model.sample_observation(i, action, state, rng) }
                        })
                        .collect()
                })
                .collect()
        })
        .collect()
}

/// Step `t` of every lane's record, as the batch filter takes it.
fn lanes_step(records: &[Vec<Vec<SensorObservation>>], t: usize) -> Vec<(usize, SensorObservation)> {
    records.iter().enumerate().flat_map(|(e, record)| record[t].iter().map(move |&o| (e, o))).collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]
    #[test]
    fn batched_lanes_equal_single_filters_on_generated_buildings(
        width in 8u16..28,
        height in 8u16..24,
        types in 1usize..4,
        horizon in 4u32..20,
        lanes in prop::sample::select(vec![1usize, 5, 16, 37]),
        certain in any::<bool>(),
        seed in any::<u64>(),
    ) {
        let mut s = building(&BuildingSpec { width, height, sensors: 4, types, horizon, seed }).unwrap();
        if certain {
            // Detection 1 without false alarms for half the sensors: misses zero the cells in view and
            // detections collapse beliefs, so that rows are pruned.
            for sensor in s.sensors.iter_mut().step_by(2) {
                sensor.detection = 1.0;
                sensor.false_alarm = 0.0;
            }
        }
        let model = Model::new(&s).unwrap();
        let records = random_view_records(&model, lanes, &mut ChaCha8Rng::seed_from_u64(seed ^ 0x5eed));
        let mut batch = BatchFilter::new(&model, lanes);
        let mut singles: Vec<ForwardFilter> = (0..lanes).map(|_| ForwardFilter::new(&model)).collect();
        let types = model.type_count();
        // `t` indexes every lane's record at once, so it cannot be one record's iterator.
        #[allow(clippy::needless_range_loop)]
        for t in 0..model.horizon() {
            batch.step(&lanes_step(&records, t)).unwrap();
            for (e, f) in singles.iter_mut().enumerate() {
                f.step(&records[e][t]).unwrap();
            }
            let posteriors = batch.type_posteriors().to_vec();
            let mut held = vec![false; model.state_count()];
            for (e, f) in singles.iter_mut().enumerate() {
                let single: Vec<u64> = f.type_posterior().iter().map(|p| p.to_bits()).collect();
                let batched: Vec<u64> = posteriors[e * types..(e + 1) * types].iter().map(|p| p.to_bits()).collect();
                prop_assert_eq!(single, batched, "type posterior, lane {} step {}", e, t);
                prop_assert_eq!(f.log2_likelihood().to_bits(), batch.log2_likelihoods()[e].to_bits(), "log-likelihood, lane {} step {}", e, t);
                let single: Vec<u64> = f.state_posterior().iter().map(|p| p.to_bits()).collect();
                let batched: Vec<u64> = batch.state_posterior(e).iter().map(|p| p.to_bits()).collect();
                prop_assert_eq!(single, batched, "state posterior, lane {} step {}", e, t);
                for (h, &p) in held.iter_mut().zip(f.state_posterior()) {
                    *h |= p != 0.0;
                }
            }
            let held = held.iter().filter(|&&h| h).count();
            prop_assert_eq!(batch.support_size(), held, "support at step {}", t);
        }
    }
}

/// Dropping the states of negligible mass (`shared::filter::NEGLIGIBLE_MASS`) changes no number by
/// more than the project's 1e-12 against the filter that keeps every state with mass (entropies
/// relative to the entropy or a thousandth of a bit, log-likelihoods relative), on buildings and
/// horizons long enough that it drops many, and it does drop them: the support is smaller. The filter
/// that keeps every state gives, batched, the single filter's numbers bit for bit as well.
#[test]
fn dropping_negligible_states_moves_no_number_by_1e_12() {
    let (mut worst_entropy, mut worst_likelihood, mut kept) = (0.0f64, 0.0f64, (0, 0));
    for (width, height, types, horizon, seed) in [(30u16, 24u16, 3usize, 60u32, 1u64), (40, 30, 2, 80, 2), (24, 24, 3, 120, 3)] {
        let mut s = building(&BuildingSpec { width, height, sensors: 6, types, horizon, seed }).unwrap();
        // One certain sensor too: its misses zero cells and its detections collapse the beliefs.
        s.sensors[0].detection = 1.0;
        s.sensors[0].false_alarm = 0.0;
        let model = Model::new(&s).unwrap();
        let lanes = 24;
        let records = random_view_records(&model, lanes, &mut ChaCha8Rng::seed_from_u64(seed));
        let mut dropping = BatchFilter::new(&model, lanes);
        let mut keeping = BatchFilter::new(&model, lanes).keeping_every_state();
        let mut singles: Vec<ForwardFilter> = (0..lanes).map(|_| ForwardFilter::new(&model).keeping_every_state()).collect();
        let (mut h_dropping, mut h_keeping) = (Vec::new(), Vec::new());
        // `t` indexes every lane's record at once, so it cannot be one record's iterator.
        #[allow(clippy::needless_range_loop)]
        for t in 0..model.horizon() {
            let step = lanes_step(&records, t);
            dropping.step(&step).unwrap();
            keeping.step(&step).unwrap();
            for (e, f) in singles.iter_mut().enumerate() {
                f.step(&records[e][t]).unwrap();
            }
            kept.0 += dropping.support_size();
            kept.1 += keeping.support_size();
            assert!(dropping.support_size() <= keeping.support_size(), "step {t}: dropping grew the support");
            dropping.type_entropies_bits(&mut h_dropping);
            keeping.type_entropies_bits(&mut h_keeping);
            for (e, f) in singles.iter_mut().enumerate() {
                assert_eq!(f.type_entropy_bits().to_bits(), h_keeping[e].to_bits(), "{width}×{height}: lane {e} step {t}");
                assert_eq!(f.log2_likelihood().to_bits(), keeping.log2_likelihoods()[e].to_bits(), "{width}×{height}: lane {e} step {t}");
                let (a, b) = (h_dropping[e], h_keeping[e]);
                // Relative to the entropy, or to a thousandth of a bit where it is less: an entropy of
                // 10⁻⁸ bits is a posterior of about 10⁻⁹ on one type, itself held partly by tails.
                let entropy = (a - b).abs() / b.max(1e-3);
                assert!(entropy <= 1e-12, "{width}×{height}: lane {e} step {t}: H {a} against {b}");
                let (a, b) = (dropping.log2_likelihoods()[e], keeping.log2_likelihoods()[e]);
                let likelihood = (a - b).abs() / b.abs().max(1.0);
                assert!(likelihood <= 1e-12, "{width}×{height}: lane {e} step {t}: log-likelihood {a} against {b}");
                worst_entropy = worst_entropy.max(entropy);
                worst_likelihood = worst_likelihood.max(likelihood);
            }
        }
    }
    assert!(kept.0 < kept.1, "no state was dropped: the test tests nothing");
    eprintln!("largest difference: entropy {worst_entropy:e} (relative, at least 1e-3 bits), log-likelihood {worst_likelihood:e} (relative); support {} of {} state-steps", kept.0, kept.1);
}
