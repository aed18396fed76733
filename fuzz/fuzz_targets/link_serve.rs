//! Any bytes from the host, with or without a valid blob loaded first: the firmware's link server
//! must answer with whole sensor frames and never panic or hang (it returns when the input ends).
#![no_main]

use libfuzzer_sys::fuzz_target;
use runtime::link::{serve, Transport};
use shared::link::{decode, encode, FrameReader, HostFrame, SensorFrame, CHUNK, MAX_WIRE_FRAME};

static REAL: &[u8] = include_bytes!("../../firmware/golden/sensor-4.fsc");

struct Script<'a> {
    input: std::slice::Iter<'a, u8>,
    output: Vec<u8>,
}

impl Transport for Script<'_> {
    fn read_byte(&mut self) -> Option<u8> {
        self.input.next().copied()
    }
    fn write(&mut self, bytes: &[u8]) {
        self.output.extend_from_slice(bytes);
    }
}

fn frame(out: &mut Vec<u8>, f: &HostFrame) {
    let mut buf = [0u8; MAX_WIRE_FRAME];
    let n = encode(f, &mut buf).expect("a host frame fits");
    out.extend_from_slice(&buf[..n]);
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else { return };
    // Mode 1: the real blob loaded first, so that resets and steps reach the controller.
    let mut input = Vec::new();
    if mode & 1 == 1 {
        let body = runtime::decode(REAL).expect("the committed blob decodes");
        frame(&mut input, &HostFrame::Load { sensor: body.sensor_id, fingerprint: body.scenario_fingerprint, length: REAL.len() as u32 });
        for (k, bytes) in REAL.chunks(CHUNK).enumerate() {
            frame(&mut input, &HostFrame::Chunk { offset: (k * CHUNK) as u32, bytes });
        }
    }
    // Mode 2: the rest as host frames, one per 0-free run, so that their content reaches the decoder.
    if mode & 2 == 2 {
        for piece in rest.split(|&b| b == 0) {
            let mut buf = [0u8; MAX_WIRE_FRAME + 8];
            let content = &piece[..piece.len().min(MAX_WIRE_FRAME - 8)];
            let crc = shared::blob::CRC.checksum(content).to_le_bytes();
            let mut raw = content.to_vec();
            raw.extend_from_slice(&crc);
            if let Ok(n) = cobs::try_encode(&raw, &mut buf) {
                input.extend_from_slice(&buf[..n]);
                input.push(0);
            }
        }
    } else {
        input.extend_from_slice(rest);
    }
    let mut link = Script { input: input.iter(), output: Vec::new() };
    let mut storage = [0u8; 4096];
    serve(&mut link, &mut storage);
    let mut reader = FrameReader::default();
    for &b in &link.output {
        if let Some(f) = reader.push(b) {
            assert!(f.ok().and_then(|c| decode::<SensorFrame>(c).ok()).is_some(), "the server sent a frame that does not read");
        }
    }
});
