//! The batched forward filter gives, lane by lane and step by step, exactly the single filter's numbers:
//! the type posterior, the log-likelihood and the state posterior, bit for bit, on random sensors
//! (detection 1 included, with and without false alarms, so that detections collapse beliefs) and
//! observation records sampled from the model, each lane's sensors in one order or in another; an
//! impossible lane is reported as that lane. The next step's prediction read off a state
//! (`predicted_mass`) is the single filter's posterior pushed through the chain, bit for bit.

use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::batch_filter::BatchFilter;
use shared::filter::{FilterError, ForwardFilter, SensorObservation, NEGLIGIBLE_MASS};
use shared::model::Model;
use shared::scenario::builtin;
use shared::{Observation, ViewAction};

fn record(model: &Model, sensors: &[usize], rng: &mut ChaCha8Rng) -> Vec<Vec<SensorObservation>> {
    let mut s = model.sample_initial(rng);
    (0..model.horizon())
        .map(|t| {
            if t > 0 {
                s = model.sample_next(s, rng);
            }
            sensors
                .iter()
                .map(|&i| {
                    let action = ViewAction::from_index(rng.random_range(0..ViewAction::COUNT)).unwrap();
                    SensorObservation { sensor: i, action, observation: model.sample_observation(i, action, s, rng) }
                })
                .collect()
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(40))]
    #[test]
    fn batched_lanes_equal_single_filters_bit_for_bit(
        scenario in prop::sample::select(vec!["tiny", "paper-stoch-large", "paper-det-small", "paper-stoch-small"]),
        lanes in prop::sample::select(vec![1usize, 3, 4, 7, 16, 21, 36]),
        detection in prop::sample::select(vec![0.3, 0.8, 1.0]),
        false_alarm in prop::sample::select(vec![0.0, 0.0, 0.01, 0.2]),
        sensors in prop::collection::btree_set(0usize..3, 1..=3),
        seed in any::<u64>(),
        reversed_lanes in prop::sample::select(vec![0usize, 0, 2, 3]),
    ) {
        let mut s = builtin(scenario).unwrap();
        for (k, sensor) in s.sensors.iter_mut().enumerate() {
            sensor.detection = if k % 2 == 0 { detection } else { 0.9 };
            sensor.false_alarm = if k % 3 == 0 { false_alarm } else { 0.0 };
        }
        let model = Model::new(&s).unwrap();
        let sensors: Vec<usize> = sensors.into_iter().collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // Every `reversed_lanes`-th lane lists its sensors in the other order: the batch must still
        // multiply each lane's factors in that lane's order.
        let records: Vec<_> = (0..lanes)
            .map(|e| {
                let mut r = record(&model, &sensors, &mut rng);
                if reversed_lanes > 0 && e % reversed_lanes == 1 {
                    r.iter_mut().for_each(|step| step.reverse());
                }
                r
            })
            .collect();
        let mut singles: Vec<ForwardFilter> = (0..lanes).map(|_| ForwardFilter::new(&model)).collect();
        let mut batch = BatchFilter::new(&model, lanes);
        // Twice: the second batch reuses the filter after a reset.
        for _ in 0..2 {
            batch.reset();
            singles.iter_mut().for_each(|f| f.reset());
            // `t` indexes every lane's record at once, so it cannot be one record's iterator.
            #[allow(clippy::needless_range_loop)]
            for t in 0..model.horizon() {
                let step: Vec<(usize, SensorObservation)> = (0..lanes).flat_map(|e| records[e][t].iter().map(move |&o| (e, o))).collect();
                batch.step(&step).unwrap();
                for (e, f) in singles.iter_mut().enumerate() {
                    f.step(&records[e][t]).unwrap();
                }
                let types = model.type_count();
                let posteriors = batch.type_posteriors().to_vec();
                for (e, f) in singles.iter_mut().enumerate() {
                    let single: Vec<u64> = f.type_posterior().iter().map(|p| p.to_bits()).collect();
                    let batched: Vec<u64> = posteriors[e * types..(e + 1) * types].iter().map(|p| p.to_bits()).collect();
                    prop_assert_eq!(single, batched, "lane {} step {}", e, t);
                    prop_assert_eq!(f.log2_likelihood().to_bits(), batch.log2_likelihoods()[e].to_bits(), "lane {} step {}", e, t);
                }
                let e = t % lanes;
                let single: Vec<u64> = singles[e].state_posterior().iter().map(|p| p.to_bits()).collect();
                let batched: Vec<u64> = batch.state_posterior(e).iter().map(|p| p.to_bits()).collect();
                prop_assert_eq!(single, batched, "state posterior, lane {} step {}", e, t);
                // The next step's prediction at each state, read off without making the step: the single
                // filter's posterior pushed through the chain in ascending state order, from the states
                // above the floor.
                let mut predicted = vec![0.0; model.state_count()];
                for (s, &b) in singles[e].state_posterior().iter().enumerate() {
                    if b <= NEGLIGIBLE_MASS {
                        continue;
                    }
                    let (to, p) = model.transitions(s);
                    for (&to, &p) in to.iter().zip(p) {
                        predicted[to as usize] += b * p;
                    }
                }
                let mut lanes_mass = vec![0.0; lanes];
                for (state, &p) in predicted.iter().enumerate() {
                    batch.predicted_mass(state, &mut lanes_mass);
                    prop_assert_eq!(lanes_mass[e].to_bits(), p.to_bits(), "prediction at state {}, lane {} step {}", state, e, t);
                }
            }
            let mut h = Vec::new();
            batch.type_entropies_bits(&mut h);
            for (e, f) in singles.iter_mut().enumerate() {
                prop_assert_eq!(h[e].to_bits(), f.type_entropy_bits().to_bits());
            }
        }
    }
}

#[test]
fn an_impossible_lane_is_named() {
    let model = Model::new(&builtin("paper-det-small").unwrap()).unwrap();
    let mut batch = BatchFilter::new(&model, 3);
    // Lane 1 reports a detection in a cell of its view that no start cell can reach at step 0.
    let sensor = (0..model.sensors().len()).find(|&i| model.sensors()[i].false_alarm == 0.0).unwrap();
    let (action, cell) = ViewAction::ALL
        .into_iter()
        .flat_map(|a| model.sensors()[sensor].view_cells(a).iter().map(move |&c| (a, c)))
        .find(|&(_, c)| {
            let f = model.free_index(c).unwrap();
            (0..model.type_count()).all(|z| model.initial()[z * model.free_cell_count() + f] == 0.0)
        })
        .unwrap();
    let seen = SensorObservation { sensor, action, observation: Observation(cell + 1) };
    let nothing = SensorObservation { sensor, action, observation: Observation::NULL };
    let e = batch.step(&[(0, nothing), (1, seen), (2, nothing)]).unwrap_err();
    assert_eq!(e, (1, FilterError::Impossible { step: 0 }));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// A lane forked off another at step τ and then given its own observations has the numbers of a
    /// single filter given the source lane's observations before τ and its own from τ on; the source
    /// lanes keep theirs.
    #[test]
    fn forked_lanes_equal_single_filters_of_the_spliced_records(
        scenario in prop::sample::select(vec!["tiny", "paper-stoch-large", "paper-det-small"]),
        lanes in prop::sample::select(vec![1usize, 3, 5, 17]),
        branches in 1usize..24,
        base_sees in any::<bool>(),
        seed in any::<u64>(),
    ) {
        let mut s = builtin(scenario).unwrap();
        // Spliced records must be possible: either every observation is possible in every state, or the
        // source lanes see nothing and the forks' own detections collapse their beliefs.
        for sensor in s.sensors.iter_mut() {
            (sensor.detection, sensor.false_alarm) = if base_sees { (0.8, 0.1) } else { (1.0, 0.0) };
        }
        let model = Model::new(&s).unwrap();
        let sensors = [0usize, 1];
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut filter = BatchFilter::new(&model, lanes + branches);
        // Twice: the second round's filter holds the first's stale rows.
        for _ in 0..2 {
            let base: Vec<_> = (0..lanes).map(|_| record(&model, if base_sees { &sensors } else { &[] }, &mut rng)).collect();
            let mut forks: Vec<(usize, usize, Vec<Vec<SensorObservation>>)> =
                (0..branches).map(|_| (rng.random_range(0..model.horizon()), rng.random_range(0..lanes), record(&model, &sensors, &mut rng))).collect();
            forks.sort_by_key(|f| f.0);
            filter.reset_with(lanes);
            let mut next = 0;
            // `t` is the step the forks are keyed by as well as an index into the base records.
            #[allow(clippy::needless_range_loop)]
            for t in 0..model.horizon() {
                while next < forks.len() && forks[next].0 == t {
                    prop_assert_eq!(filter.fork(forks[next].1), lanes + next);
                    if t > 0 {
                        let types = model.type_count();
                        let (p, of) = (filter.type_posteriors().to_vec(), forks[next].1);
                        prop_assert_eq!(&p[(lanes + next) * types..(lanes + next + 1) * types], &p[of * types..(of + 1) * types]);
                    }
                    next += 1;
                }
                let mut step: Vec<(usize, SensorObservation)> = (0..lanes).flat_map(|e| base[e][t].iter().map(move |&o| (e, o))).collect();
                step.extend((0..next).flat_map(|j| forks[j].2[t].iter().map(move |&o| (lanes + j, o))));
                filter.step(&step).unwrap();
            }
            let types = model.type_count();
            let posteriors = filter.type_posteriors().to_vec();
            for (e, record) in base.iter().enumerate() {
                let mut single = ForwardFilter::new(&model);
                for step in record {
                    single.step(step).unwrap();
                }
                let expected: Vec<u64> = single.type_posterior().iter().map(|p| p.to_bits()).collect();
                let batched: Vec<u64> = posteriors[e * types..(e + 1) * types].iter().map(|p| p.to_bits()).collect();
                prop_assert_eq!(expected, batched, "source lane {}", e);
            }
            for (j, (tau, of, own)) in forks.iter().enumerate() {
                let mut single = ForwardFilter::new(&model);
                for t in 0..model.horizon() {
                    single.step(if t < *tau { &base[*of][t] } else { &own[t] }).unwrap();
                }
                let expected: Vec<u64> = single.type_posterior().iter().map(|p| p.to_bits()).collect();
                let forked: Vec<u64> = posteriors[(lanes + j) * types..(lanes + j + 1) * types].iter().map(|p| p.to_bits()).collect();
                prop_assert_eq!(expected, forked, "fork {} of lane {} at step {}", j, of, tau);
                prop_assert_eq!(single.log2_likelihood().to_bits(), filter.log2_likelihoods()[lanes + j].to_bits());
            }
        }
    }
}
