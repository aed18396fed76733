//! The firmware's link server on the host: a committed blob loaded in chunks answers the committed
//! golden readings exactly as the controller called directly does, and every kind of bad host frame
//! gets its error answer and changes nothing.

// Host-side code: a panic here is a failed test (or a stopped example). The crate's panic-free lints are
// for the controller code that runs on a sensor.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing, clippy::arithmetic_side_effects)]

use std::collections::VecDeque;

use runtime::link::{serve, Transport};
use shared::golden::{GoldenVectors, Outcome};
use shared::link::{encode, FrameReader, HostFrame, LinkError, SensorFrame, CHUNK, MAX_WIRE_FRAME, PROTOCOL_VERSION, RESET_STEP};

/// A host that sent its bytes in advance, and keeps what the sensor answered.
#[derive(Default)]
struct Script {
    input: VecDeque<u8>,
    output: Vec<u8>,
}

impl Transport for Script {
    fn read_byte(&mut self) -> Option<u8> {
        self.input.pop_front()
    }
    fn write(&mut self, bytes: &[u8]) {
        self.output.extend_from_slice(bytes);
    }
}

impl Script {
    fn send(&mut self, frame: &HostFrame) {
        let mut out = [0u8; MAX_WIRE_FRAME];
        let n = encode(frame, &mut out).unwrap();
        self.input.extend(&out[..n]);
    }
    fn load(&mut self, blob: &[u8], sensor: u32, fingerprint: u64) {
        self.send(&HostFrame::Load { sensor, fingerprint, length: blob.len() as u32 });
        for (k, chunk) in blob.chunks(CHUNK).enumerate() {
            self.send(&HostFrame::Chunk { offset: (k * CHUNK) as u32, bytes: chunk });
        }
    }
    /// Runs the sensor over everything sent; its answers in order.
    fn run(mut self, capacity: usize) -> Vec<SensorFrame> {
        let mut storage = vec![0u8; capacity];
        serve(&mut self, &mut storage);
        let mut reader = FrameReader::default();
        let mut frames = Vec::new();
        for &b in &self.output {
            if let Some(r) = reader.push(b) {
                frames.push(shared::link::decode::<SensorFrame>(r.unwrap()).unwrap());
            }
        }
        frames
    }
}

fn golden() -> (Vec<u8>, Vec<u8>) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../firmware/golden");
    (std::fs::read(dir.join("sensor-4.fsc")).unwrap(), std::fs::read(dir.join("sensor-4.vec")).unwrap())
}

#[test]
fn a_blob_loaded_in_chunks_answers_the_golden_readings_as_the_controller_does() {
    let (blob, vectors) = golden();
    let body = runtime::decode(&blob).unwrap();
    let v = GoldenVectors::parse(&vectors).unwrap();
    assert!(blob.len() > 2 * CHUNK, "the blob spans several chunks");
    let mut script = Script::default();
    script.load(&blob, body.sensor_id, body.scenario_fingerprint);
    script.send(&HostFrame::Hello { nonce: 5 });
    // Two episodes of the same readings: the second reset must start the controller afresh.
    for episode in [0, 1] {
        script.send(&HostFrame::Reset { episode, seed: v.seed });
        for (t, s) in v.steps().enumerate() {
            let r = s.reading;
            script.send(&HostFrame::Step { episode, step: t as u32, detected: r.detected, range_mm: r.range_mm, bearing_mrad: r.bearing_mrad });
        }
    }
    let answers = script.run(4096);
    let chunks = blob.len().div_ceil(CHUNK);
    let mut expected = vec![SensorFrame::Hello { nonce: 0, protocol: PROTOCOL_VERSION, capacity: 4096, sensor: None }, SensorFrame::Stored { next: 0 }];
    expected.extend((1..chunks).map(|k| SensorFrame::Stored { next: (k * CHUNK) as u32 }));
    expected.push(SensorFrame::Loaded { sensor: body.sensor_id, nodes: u16::from(body.node_count) });
    expected.push(SensorFrame::Hello { nonce: 5, protocol: PROTOCOL_VERSION, capacity: 4096, sensor: Some(body.sensor_id) });
    let mut refused = 0;
    for episode in [0, 1] {
        expected.push(SensorFrame::Action { episode, step: RESET_STEP, observation: 0, view: v.first_action.index() as u8 });
        for (t, s) in v.steps().enumerate() {
            expected.push(match s.outcome {
                Outcome::Stepped { observation, action } => SensorFrame::Action { episode, step: t as u32, observation: observation.0, view: action.index() as u8 },
                Outcome::Refused => {
                    refused += 1;
                    SensorFrame::Error(LinkError::Reading)
                }
            });
        }
    }
    assert!(v.steps().count() >= 100 && refused > 0, "the vectors hold steps and refused readings");
    assert_eq!(answers.len(), expected.len());
    for (k, (a, e)) in answers.iter().zip(&expected).enumerate() {
        assert_eq!(a, e, "answer {k}");
    }
}

#[test]
fn bad_host_frames_get_their_errors_and_change_nothing() {
    let (blob, _) = golden();
    let body = runtime::decode(&blob).unwrap();
    let (sensor, fingerprint) = (body.sensor_id, body.scenario_fingerprint);
    let mut s = Script::default();
    // Before any blob.
    s.send(&HostFrame::Reset { episode: 0, seed: 1 });
    s.send(&HostFrame::Chunk { offset: 0, bytes: &blob[..10] });
    // Too large, then a chunk out of order, then a wrong sensor id.
    s.send(&HostFrame::Load { sensor, fingerprint, length: 1 << 20 });
    s.send(&HostFrame::Load { sensor, fingerprint, length: blob.len() as u32 });
    s.send(&HostFrame::Chunk { offset: 5, bytes: &blob[5..10] });
    s.load(&blob, sensor + 1, fingerprint);
    // Garbage bytes, an overlong frame, a flipped bit in a frame.
    s.input.extend([1u8, 2, 3, 0]);
    s.input.extend(std::iter::repeat_n(9u8, MAX_WIRE_FRAME + 1).chain([0]));
    let mut out = [0u8; MAX_WIRE_FRAME];
    let n = encode(&HostFrame::Hello { nonce: 1 }, &mut out).unwrap();
    assert_ne!(out[1], 0x10, "the flip must not make a frame end");
    out[1] ^= 0x10;
    s.input.extend(&out[..n]);
    // Now the right blob; a step before a reset; a reset; a step out of order; the right step.
    s.load(&blob, sensor, fingerprint);
    s.send(&HostFrame::Step { episode: 0, step: 0, detected: false, range_mm: 0, bearing_mrad: 0 });
    s.send(&HostFrame::Reset { episode: 3, seed: 9 });
    s.send(&HostFrame::Step { episode: 3, step: 1, detected: false, range_mm: 0, bearing_mrad: 0 });
    s.send(&HostFrame::Step { episode: 2, step: 0, detected: false, range_mm: 0, bearing_mrad: 0 });
    s.send(&HostFrame::Step { episode: 3, step: 0, detected: false, range_mm: 0, bearing_mrad: 0 });
    let answers = s.run(4096);
    let chunks = blob.len().div_ceil(CHUNK);
    let mut c = runtime::Controller::from_blob(&blob).unwrap();
    let first = c.reset(9);
    let step = c.step(runtime::Reading { detected: false, range_mm: 0, bearing_mrad: 0 }).unwrap();
    let mut expected = vec![
        SensorFrame::Hello { nonce: 0, protocol: PROTOCOL_VERSION, capacity: 4096, sensor: None },
        SensorFrame::Error(LinkError::NoController),
        SensorFrame::Error(LinkError::ChunkOutOfOrder { expected: 0 }),
        SensorFrame::Error(LinkError::BlobTooLarge { length: 1 << 20, capacity: 4096 }),
        SensorFrame::Stored { next: 0 },
        SensorFrame::Error(LinkError::ChunkOutOfOrder { expected: 0 }),
        SensorFrame::Stored { next: 0 },
    ];
    expected.extend((1..chunks).map(|k| SensorFrame::Stored { next: (k * CHUNK) as u32 }));
    expected.extend([
        SensorFrame::Error(LinkError::BlobRefused),
        SensorFrame::Error(LinkError::BadFrame),
        SensorFrame::Error(LinkError::FrameTooLong),
        SensorFrame::Error(LinkError::BadFrame),
        SensorFrame::Stored { next: 0 },
    ]);
    expected.extend((1..chunks).map(|k| SensorFrame::Stored { next: (k * CHUNK) as u32 }));
    expected.extend([
        SensorFrame::Loaded { sensor, nodes: u16::from(body.node_count) },
        SensorFrame::Error(LinkError::NoEpisode),
        SensorFrame::Action { episode: 3, step: RESET_STEP, observation: 0, view: first.index() as u8 },
        SensorFrame::Error(LinkError::OutOfOrder { episode: 3, step: 0 }),
        SensorFrame::Error(LinkError::OutOfOrder { episode: 3, step: 0 }),
        SensorFrame::Action { episode: 3, step: 0, observation: step.observation.0, view: step.action.index() as u8 },
    ]);
    assert_eq!(answers, expected);
    // A blob larger than the sensor holds is refused at its announcement, with both sizes.
    let mut small = Script::default();
    small.load(&blob, sensor, fingerprint);
    let answers = small.run(100);
    assert_eq!(answers[1], SensorFrame::Error(LinkError::BlobTooLarge { length: blob.len() as u32, capacity: 100 }));
    assert!(answers[2..].iter().all(|a| *a == SensorFrame::Error(LinkError::ChunkOutOfOrder { expected: 0 })));
}
