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
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
        let sensors: Vec<usize> = (0..model.sensors().len()).collect();
        let records: Vec<Vec<Vec<SensorObservation>>> = (0..lanes)
            .map(|_| {
                let mut state = model.sample_initial(&mut rng);
                (0..model.horizon())
                    .map(|t| {
                        if t > 0 {
                            state = model.sample_next(state, &mut rng);
                        }
                        sensors
                            .iter()
                            .map(|&i| {
                                let action = ViewAction::from_index(rng.random_range(0..4)).unwrap();
                                SensorObservation { sensor: i, action, observation: model.sample_observation(i, action, state, &mut rng) }
                            })
                            .collect()
                    })
                    .collect()
            })
            .collect();
        let mut batch = BatchFilter::new(&model, lanes);
        let mut singles: Vec<ForwardFilter> = (0..lanes).map(|_| ForwardFilter::new(&model)).collect();
        let types = model.type_count();
        // `t` indexes every lane's record at once, so it cannot be one record's iterator.
        #[allow(clippy::needless_range_loop)]
        for t in 0..model.horizon() {
            let step: Vec<(usize, SensorObservation)> = (0..lanes).flat_map(|e| records[e][t].iter().map(move |&o| (e, o))).collect();
            batch.step(&step).unwrap();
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
