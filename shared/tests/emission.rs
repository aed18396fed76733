//! The view-only emission update equals the dense one up to its shared factor, on random sensors, beliefs,
//! views and observations, and exactly for sensors without false alarms.

use proptest::prelude::*;
use shared::model::Model;
use shared::scenario::builtin;
use shared::{Observation, ViewAction};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    #[test]
    fn view_only_emission_is_the_dense_one_times_its_shared_factor(
        scenario in prop::sample::select(vec!["tiny", "paper-stoch-large", "paper-det-small"]),
        sensor in 0usize..3,
        detection in 0.05f64..1.0,
        false_alarm in prop::sample::select(vec![0.0, 1e-3, 0.02, 0.3, 1.0]),
        action in 0usize..ViewAction::COUNT,
        pick in any::<prop::sample::Index>(),
        null in any::<bool>(),
        seed in any::<u64>(),
    ) {
        let mut s = builtin(scenario).unwrap();
        s.sensors[sensor].detection = detection;
        s.sensors[sensor].false_alarm = false_alarm;
        let model = Model::new(&s).unwrap();
        let action = ViewAction::ALL[action];
        let cells = model.sensors()[sensor].view_cells(action);
        let o = if null || cells.is_empty() { Observation::NULL } else { Observation(cells[pick.index(cells.len())] + 1) };
        // A belief with some zero states, as after detections.
        let mut x = seed | 1;
        let alpha: Vec<f64> = (0..model.state_count()).map(|_| {
            x ^= x << 13; x ^= x >> 7; x ^= x << 17;
            if x % 5 == 0 { 0.0 } else { (x % 1000) as f64 / 1000.0 }
        }).collect();
        let (mut dense, mut in_view) = (alpha.clone(), alpha);
        let a = model.apply_emission(sensor, action, o, &mut dense);
        let b = model.apply_emission_in_view(sensor, action, o, &mut in_view);
        prop_assert_eq!(a.is_ok(), b.is_ok());
        let shared = b.unwrap();
        for (d, v) in dense.iter().zip(&in_view) {
            let scaled = v * shared;
            prop_assert!((d - scaled).abs() <= 1e-12 * d.abs().max(1e-300), "{} against {} (shared {})", d, scaled, shared);
            if false_alarm == 0.0 {
                prop_assert!(*d == scaled, "not exact without false alarms: {} against {}", d, scaled);
            }
        }
    }
}
