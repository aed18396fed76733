//! The decoder refuses every class of malformed blob; valid blobs round-trip;
//! readings map back to the cells they were made from.

// Host-side code: a panic here is a failed test (or a stopped example). The crate's panic-free lints are
// for the controller code that runs on a sensor.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing, clippy::arithmetic_side_effects)]

use proptest::prelude::*;
use runtime::{decode, BlobError, Controller, Expected, StepError, Table};
use shared::blob::{encode, reading_for_cell, ControllerBody, Reading, SensorPose, CRC, PROBABILITY_ONE};
use shared::{Observation, ViewAction};

fn pose() -> SensorPose {
    SensorPose { cell_x: 4, cell_y: 4, grid_width: 10, grid_height: 10, cell_size_mm: 1000, heading_mrad: 0 }
}

struct Tables {
    classes: Vec<u8>,
    transitions: Vec<u8>,
    probabilities: Vec<u8>,
}

fn probabilities(rows: &[[u16; ViewAction::COUNT]]) -> Vec<u8> {
    rows.iter().flat_map(|r| r.iter().flat_map(|p| p.to_le_bytes())).collect()
}

/// Views of radius 2: per view, null and a 3 × 3 quadrant, 10 entries.
const RADIUS: u16 = 2;

fn tables() -> Tables {
    let classes = (0..ViewAction::COUNT * 10).map(|i| (i % 3) as u8).collect();
    let transitions = vec![1, 2, 0, 2, 0, 1];
    let probabilities = probabilities(&[[65535, 0, 0, 0], [16384, 16384, 16384, 16383], [0, 0, 30000, 35535]]);
    Tables { classes, transitions, probabilities }
}

fn body(t: &Tables) -> ControllerBody<'_> {
    ControllerBody {
        scenario_fingerprint: 0x1122_3344_5566_7788,
        sensor_id: 4,
        pose: pose(),
        view_radius: RADIUS,
        node_count: 2 + 1,
        class_count: 2,
        initial_node: 0,
        classes: &t.classes,
        transitions: &t.transitions,
        probabilities: &t.probabilities,
    }
}

/// Re-seals a tampered blob with a correct CRC, so the error behind it shows.
fn reseal(mut blob: Vec<u8>) -> Vec<u8> {
    let n = blob.len() - 4;
    let crc = CRC.checksum(&blob[..n]);
    blob[n..].copy_from_slice(&crc.to_le_bytes());
    blob
}

#[test]
fn valid_blob_decodes_and_runs() {
    let mut t = tables();
    t.classes.iter_mut().for_each(|c| *c %= 2);
    let b = body(&t);
    let blob = encode(&b);
    assert_eq!(decode(&blob).unwrap(), b);
    let mut c = Controller::from_blob(&blob).unwrap();
    assert_eq!(c.reset(1), ViewAction::NW, "node 0 always looks NW");
    let s = c.step(Reading::NOTHING).unwrap();
    assert_eq!(s.observation, Observation::NULL);
    // (NW, null) is class 0 → node transitions[0·2 + 0] = 1.
    assert_eq!(c.node(), 1);
}

#[test]
fn every_error_class() {
    let mut t = tables();
    t.classes.iter_mut().for_each(|c| *c %= 2);
    let good = encode(&body(&t));
    let err = |b: &[u8]| decode(b).unwrap_err();

    assert_eq!(err(&good[..5]), BlobError::TooShort { len: 5 });
    let mut m = good.clone();
    m[0] = b'X';
    assert!(matches!(err(&m), BlobError::BadMagic { found } if found[0] == b'X'));
    let mut v = good.clone();
    v[4] = 9;
    assert_eq!(err(&v), BlobError::UnknownVersion { found: 9 });
    let mut flip = good.clone();
    flip[20] ^= 0x10;
    assert!(matches!(err(&flip), BlobError::CrcMismatch { .. }));
    // Cut inside the body, re-sealed: truncation.
    let mut cut = good[..good.len() - 40].to_vec();
    cut.extend_from_slice(&[0; 4]);
    assert_eq!(err(&reseal(cut)), BlobError::Truncated);
    // Garbage where the body should be.
    let mut junk = good[..6].to_vec();
    junk.extend_from_slice(&[0xff; 12]);
    junk.extend_from_slice(&[0; 4]);
    assert!(matches!(err(&reseal(junk)), BlobError::Malformed | BlobError::Truncated));
    // An extra byte before the CRC.
    let mut trailing = good[..good.len() - 4].to_vec();
    trailing.push(7);
    trailing.extend_from_slice(&[0; 4]);
    assert!(matches!(err(&reseal(trailing)), BlobError::TrailingBytes { count: 1, .. }));

    fn refused<'a>(t: &'a Tables, f: impl Fn(&mut ControllerBody<'a>)) -> BlobError {
        let mut b = body(t);
        f(&mut b);
        decode(&encode(&b)).unwrap_err()
    }
    let bad_classes: Vec<u8> = (0..40).map(|i| if i == 17 { 2 } else { 0 }).collect();
    let bad_transitions = [1u8, 2, 0, 3, 0, 1];
    let bad_p = probabilities(&[[65535, 0, 0, 0], [16384, 16384, 16384, 16384], [0, 0, 30000, 35535]]);
    let with = |f: &dyn Fn(&mut ControllerBody<'_>)| refused(&t, f);
    assert_eq!(with(&|b| b.node_count = 0), BlobError::BadCount { field: "node_count", value: 0 });
    assert_eq!(with(&|b| b.class_count = 0), BlobError::BadCount { field: "class_count", value: 0 });
    assert_eq!(with(&|b| b.pose.cell_size_mm = 0), BlobError::ZeroCellSize);
    assert!(matches!(with(&|b| b.pose.cell_x = 10), BlobError::SensorOffGrid { x: 10, .. }));
    assert!(matches!(with(&|b| b.pose.cell_y = 200), BlobError::SensorOffGrid { y: 200, .. }));
    assert_eq!(with(&|b| b.view_radius = 3), BlobError::TableSize { table: Table::Classes, expected: 68, found: 40 });
    assert_eq!(with(&|b| b.pose.cell_x = 10).to_string(), "pose: sensor cell (10, 4) is off its 10x10 grid");
    assert_eq!(refused(&t, |b| b.classes = &b.classes[1..]), BlobError::TableSize { table: Table::Classes, expected: 40, found: 39 });
    assert_eq!(refused(&t, |b| b.transitions = &b.transitions[..5]), BlobError::TableSize { table: Table::Transitions, expected: 6, found: 5 });
    assert_eq!(refused(&t, |b| b.probabilities = &b.probabilities[..16]), BlobError::TableSize { table: Table::Probabilities, expected: 24, found: 16 });
    assert_eq!(with(&|b| b.initial_node = 3), BlobError::NodeOutOfRange { entry: None, value: 3 });
    assert_eq!(refused(&t, |b| b.classes = &bad_classes), BlobError::ClassOutOfRange { entry: 17, value: 2 });
    assert_eq!(refused(&t, |b| b.transitions = &bad_transitions), BlobError::NodeOutOfRange { entry: Some(3), value: 3 });
    assert_eq!(refused(&t, |b| b.probabilities = &bad_p), BlobError::ProbabilitiesDoNotSumToOne { node: 1, sum: 65536 });

    let expect = |e: Expected| Controller::from_blob_expecting(&good, e).map(|_| ()).unwrap_err();
    assert_eq!(
        expect(Expected { scenario_fingerprint: Some(1), sensor_id: None }),
        BlobError::WrongScenario { expected: 1, found: 0x1122_3344_5566_7788 }
    );
    assert_eq!(expect(Expected { scenario_fingerprint: None, sensor_id: Some(5) }), BlobError::WrongSensor { expected: 5, found: 4 });
    assert!(Controller::from_blob_expecting(&good, Expected { scenario_fingerprint: Some(0x1122_3344_5566_7788), sensor_id: Some(4) }).is_ok());
    // Every message names what is wrong.
    assert!(format!("{}", BlobError::ClassOutOfRange { entry: 17, value: 2 }).contains("classes[17]"));
}

#[test]
fn readings_map_back_to_their_cells() {
    for heading in [0, 1571, -2000, 3141, 6283, -12_000] {
        for (sx, sy) in [(0u16, 0u16), (4, 4), (9, 3), (5, 9)] {
            let p = SensorPose { cell_x: sx, cell_y: sy, grid_width: 10, grid_height: 10, cell_size_mm: 750, heading_mrad: heading };
            let t = tables();
            let mut b = body(&t);
            b.pose = p;
            let mut tt = tables();
            tt.classes.iter_mut().for_each(|c| *c %= 2);
            b.classes = &tt.classes;
            let blob = encode(&b);
            let c = Controller::from_blob(&blob).unwrap();
            for y in 0..10u16 {
                for x in 0..10u16 {
                    let r = reading_for_cell(&p, x, y);
                    assert_eq!(c.observation(r), Ok(Observation(1 + y * 10 + x)), "sensor ({sx},{sy}) heading {heading}: cell ({x},{y}) reading {r:?}");
                }
            }
            assert_eq!(c.observation(Reading::NOTHING), Ok(Observation::NULL));
            let far = Reading { detected: true, range_mm: 20_000, bearing_mrad: 0 };
            assert_eq!(c.observation(far), Err(StepError::ReadingOffGrid));
            let huge = Reading { detected: true, range_mm: u32::MAX, bearing_mrad: i32::MIN };
            assert_eq!(c.observation(huge), Err(StepError::ReadingOffGrid));
        }
    }
}

#[test]
fn observations_outside_the_view_taken_are_refused() {
    let mut t = tables();
    t.classes.iter_mut().for_each(|c| *c %= 2);
    let blob = encode(&body(&t));
    let mut c = Controller::from_blob(&blob).unwrap();
    // Node 0 looks NW from (4, 4) with radius 2: cells x, y in 2..=4.
    assert_eq!(c.reset(1), ViewAction::NW);
    let cell = |x: u16, y: u16| Observation(1 + y * 10 + x);
    for (x, y) in [(5, 4), (4, 5), (1, 3), (3, 1), (9, 9)] {
        assert_eq!(c.observe(cell(x, y)), Err(StepError::OutsideView { observation: cell(x, y).0, action: ViewAction::NW }));
        assert_eq!(c.node(), 0, "a refused observation leaves the controller where it was");
    }
    // The same refusal for a reading of that cell.
    let far = reading_for_cell(&pose(), 6, 4);
    assert_eq!(c.step(far), Err(StepError::OutsideView { observation: cell(6, 4).0, action: ViewAction::NW }));
    // The quadrant's corners are in view.
    for (x, y) in [(2, 2), (4, 4)] {
        let mut d = Controller::from_blob(&blob).unwrap();
        d.reset(1);
        assert!(d.observe(cell(x, y)).is_ok(), "({x}, {y})");
    }
}

#[test]
fn actions_follow_the_stored_probabilities() {
    let mut t = tables();
    t.classes.iter_mut().for_each(|c| *c = 0);
    t.transitions = vec![1, 1, 1, 1, 1, 1];
    let blob = encode(&body(&t));
    let mut c = Controller::from_blob(&blob).unwrap();
    c.reset(12345);
    let mut counts = [0usize; ViewAction::COUNT];
    let n = 200_000;
    for _ in 0..n {
        counts[c.observe(Observation::NULL).unwrap().action.index()] += 1;
    }
    for (k, &count) in counts.iter().enumerate() {
        let expected = [16384.0, 16384.0, 16384.0, 16383.0][k] / 65535.0;
        assert!((count as f64 / n as f64 - expected).abs() < 0.005, "action {k}: {count}");
    }
    assert_eq!(c.observe(Observation(101)), Err(StepError::ObservationOutOfRange { observation: 101 }));
    // Same seed, same stream.
    let mut d = Controller::from_blob(&blob).unwrap();
    let (a, b) = (c.reset(9), d.reset(9));
    assert_eq!(a, b);
    for _ in 0..100 {
        assert_eq!(c.observe(Observation::NULL), d.observe(Observation::NULL));
    }
}

#[allow(clippy::type_complexity)]
fn arb_controller() -> impl Strategy<Value = (u16, u16, u16, u8, u8, Vec<u8>, Vec<u8>, Vec<[u16; ViewAction::COUNT]>, u64, u32)> {
    (1u16..12, 1u16..12, 0u16..6, 1u8..40, 1u8..20).prop_flat_map(|(w, h, r, nodes, classes)| {
        (
            Just(w),
            Just(h),
            Just(r),
            Just(nodes),
            Just(classes),
            proptest::collection::vec(0..classes, ViewAction::COUNT * shared::blob::symbols_per_view(r)),
            proptest::collection::vec(0..nodes, nodes as usize * classes as usize),
            proptest::collection::vec(
                (0u16..=PROBABILITY_ONE, 0u16..=PROBABILITY_ONE, 0u16..=PROBABILITY_ONE).prop_map(|(a, b, c)| {
                    let mut v = [a, b, c];
                    v.sort();
                    [v[0], v[1] - v[0], v[2] - v[1], PROBABILITY_ONE - v[2]]
                }),
                nodes as usize,
            ),
            any::<u64>(),
            any::<u32>(),
        )
    })
}

proptest! {
    #[test]
    fn encode_decode_round_trip((w, h, r, nodes, classes, cls, trans, probs, fp, id) in arb_controller()) {
        let p = probabilities(&probs);
        let b = ControllerBody {
            scenario_fingerprint: fp,
            sensor_id: id,
            pose: SensorPose { cell_x: w - 1, cell_y: 0, grid_width: w, grid_height: h, cell_size_mm: 500, heading_mrad: -7 },
            view_radius: r,
            node_count: nodes,
            class_count: classes,
            initial_node: nodes - 1,
            classes: &cls,
            transitions: &trans,
            probabilities: &p,
        };
        let blob = encode(&b);
        prop_assert_eq!(decode(&blob), Ok(b));
        // Any single flipped bit is caught.
        let mut bad = blob.clone();
        let i = (fp as usize) % bad.len();
        bad[i] ^= 1 << (id % 8);
        prop_assert!(decode(&bad).is_err());
    }
}

#[test]
fn hidden_cells_decode_and_are_refused_as_outside_the_view() {
    let mut t = tables();
    t.classes.iter_mut().for_each(|c| *c %= 2);
    // NW block (entries 0..10): entry 1 + j·3 + i; (i, j) = (1, 0) is cell (3, 4).
    t.classes[2] = shared::blob::HIDDEN;
    let blob = encode(&body(&t));
    let mut c = Controller::from_blob(&blob).unwrap();
    assert_eq!(c.reset(1), ViewAction::NW);
    let hidden = Observation(4 * 10 + 3 + 1);
    assert_eq!(c.observe(hidden), Err(StepError::OutsideView { observation: hidden.0, action: ViewAction::NW }));
    assert_eq!(c.node(), 0, "a refused observation does not move the controller");
    let reading = reading_for_cell(&pose(), 3, 4);
    assert_eq!(c.step(reading), Err(StepError::OutsideView { observation: hidden.0, action: ViewAction::NW }));
    // The cell beside it is seen.
    assert!(c.observe(Observation(4 * 10 + 4 + 1)).is_ok());
    // Any other value at or above class_count is still refused.
    t.classes[2] = 254;
    assert_eq!(decode(&encode(&body(&t))).unwrap_err(), BlobError::ClassOutOfRange { entry: 2, value: 254 });
}
