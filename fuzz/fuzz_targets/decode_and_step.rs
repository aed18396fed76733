//! Any bytes as a blob, and any readings for whatever decodes: the runtime
//! must return errors, never panic. The first half of the input seeds a
//! blob (a real one with bytes overwritten, or the raw input), the rest are
//! readings.
#![no_main]

use libfuzzer_sys::fuzz_target;
use runtime::{Controller, Observation, Reading};

static REAL: &[u8] = include_bytes!("../../firmware/golden/sensor-4.fsc");

fuzz_target!(|data: &[u8]| {
    if data.is_empty() {
        return;
    }
    let (head, readings) = data.split_at(data.len() / 2);
    // Mode 0: raw bytes. Mode 1: the real blob with bytes overwritten and the CRC fixed,
    // so that the checks behind the CRC are reached.
    let mut blob = REAL.to_vec();
    let candidate: &[u8] = if head.first().is_some_and(|b| b & 1 == 1) {
        for pair in head[1..].chunks_exact(3) {
            let at = (u16::from_le_bytes([pair[0], pair[1]]) as usize) % blob.len();
            blob[at] = pair[2];
        }
        if head.len() > 1 && head[1] & 2 == 2 {
            blob.truncate(blob.len().saturating_sub(head[1] as usize));
        }
        if blob.len() >= 4 {
            let n = blob.len() - 4;
            let crc = runtime::crc32(&blob[..n]);
            blob[n..].copy_from_slice(&crc.to_le_bytes());
        }
        &blob
    } else {
        head
    };
    let Ok(mut c) = Controller::from_blob(candidate) else { return };
    c.reset(u32::from(readings.first().copied().unwrap_or(0)));
    for r in readings.chunks_exact(9) {
        let reading = Reading {
            detected: r[0] & 1 == 1,
            range_mm: u32::from_le_bytes([r[1], r[2], r[3], r[4]]),
            bearing_mrad: i32::from_le_bytes([r[5], r[6], r[7], r[8]]),
        };
        let _ = c.step(reading);
        let _ = c.observe(Observation(u16::from_le_bytes([r[1], r[2]])));
    }
});
