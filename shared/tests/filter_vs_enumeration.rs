//! The forward filter against brute-force enumeration of every robot
//! trajectory on the tiny scenario.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::entropy::entropy_bits;
use shared::filter::{ForwardFilter, SensorObservation};
use shared::model::Model;
use shared::scenario::builtin;
use shared::ViewAction;

/// Every trajectory `s_0 … s_{T-1}` with positive prior probability.
fn trajectories(model: &Model, horizon: usize) -> Vec<(Vec<usize>, f64)> {
    let mut out: Vec<(Vec<usize>, f64)> = model
        .initial()
        .iter()
        .enumerate()
        .filter(|(_, &p)| p > 0.0)
        .map(|(s, &p)| (vec![s], p))
        .collect();
    for _ in 1..horizon {
        let mut next = Vec::new();
        for (path, p) in &out {
            let (to, q) = model.transitions(*path.last().unwrap());
            for (&t, &q) in to.iter().zip(q) {
                let mut np = path.clone();
                np.push(t as usize);
                next.push((np, p * q));
            }
        }
        out = next;
    }
    out
}

/// A random but possible observation record: sampled from the model itself.
fn sample_record(model: &Model, sensors: &[usize], horizon: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<SensorObservation>> {
    let mut s = model.sample_initial(rng);
    let mut record = Vec::new();
    for t in 0..horizon {
        if t > 0 {
            s = model.sample_next(s, rng);
        }
        let step = sensors
            .iter()
            .map(|&i| {
                let action = ViewAction::from_index(rng.random_range(0..ViewAction::COUNT)).unwrap();
                SensorObservation { sensor: i, action, observation: model.sample_observation(i, action, s, rng) }
            })
            .collect();
        record.push(step);
    }
    record
}

#[test]
fn filter_equals_enumeration() {
    let mut scenario = builtin("tiny").unwrap();
    let horizon = 5;
    scenario.horizon = horizon as u32;
    let model = Model::new(&scenario).unwrap();
    let all = trajectories(&model, horizon);
    assert!((all.iter().map(|t| t.1).sum::<f64>() - 1.0).abs() < 1e-12);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut detections = 0;
    for case in 0..60 {
        let sensors: Vec<usize> = match case % 4 {
            0 => vec![],
            1 => vec![0],
            2 => vec![1, 2],
            _ => vec![0, 1, 2],
        };
        let record = sample_record(&model, &sensors, horizon, &mut rng);
        detections += record.iter().flatten().filter(|o| !o.observation.is_null()).count();

        // Enumeration.
        let mut joint = Vec::with_capacity(all.len());
        for (path, prior) in &all {
            let mut p = *prior;
            for (t, step) in record.iter().enumerate() {
                for o in step {
                    p *= model.emission(o.sensor, o.action, path[t], o.observation);
                }
            }
            joint.push(p);
        }
        let evidence: f64 = joint.iter().sum();
        let mut type_post = vec![0.0; model.type_count()];
        for ((path, _), p) in all.iter().zip(&joint) {
            type_post[model.state_type(path[0])] += p / evidence;
        }
        let traj_post: Vec<f64> = joint.iter().map(|p| p / evidence).collect();
        let mut last_state = vec![0.0; model.state_count()];
        for ((path, _), p) in all.iter().zip(&traj_post) {
            last_state[path[horizon - 1]] += p;
        }

        // Filter.
        let mut filter = ForwardFilter::with_trajectory_entropy(&model);
        for step in &record {
            filter.step(step).unwrap();
        }
        let fp = filter.type_posterior().to_vec();
        for z in 0..model.type_count() {
            assert!((fp[z] - type_post[z]).abs() < 1e-12, "case {case}: {fp:?} vs {type_post:?}");
        }
        for (a, b) in filter.state_posterior().iter().zip(&last_state) {
            assert!((a - b).abs() < 1e-12);
        }
        assert!((filter.log2_likelihood() - evidence.log2()).abs() < 1e-9);
        assert!((filter.type_entropy_bits() - entropy_bits(&type_post)).abs() < 1e-12);
        let h = filter.trajectory_entropy_bits().unwrap();
        assert!((h - entropy_bits(&traj_post)).abs() < 1e-9, "case {case}: {h} vs {}", entropy_bits(&traj_post));
    }
    assert!(detections > 20, "the records must exercise detections, got {detections}");
}

#[test]
fn impossible_observations_are_errors() {
    let model = Model::new(&builtin("tiny").unwrap()).unwrap();
    let mut filter = ForwardFilter::new(&model);
    // Sensor 0 at (2,1) looking NW sees (1..=2, 0..=1) minus the obstacle; cell (3,2) is outside.
    let outside = shared::Observation::detected(2 * 4 + 3).unwrap();
    let err = filter
        .step(&[SensorObservation { sensor: 0, action: ViewAction::NW, observation: outside }])
        .unwrap_err();
    assert!(matches!(err, shared::filter::FilterError::OutsideView { step: 0, .. }), "{err}");
    // Sensor 2 at (1,0), no false alarms: detecting the robot at (2,0) at t = 0 is in view but impossible
    // since the robot starts in column 0.
    filter.reset();
    let in_view = shared::Observation::detected(2).unwrap();
    let err = filter
        .step(&[SensorObservation { sensor: 2, action: ViewAction::SE, observation: in_view }])
        .unwrap_err();
    assert_eq!(err, shared::filter::FilterError::Impossible { step: 0 });
}
