//! Replays golden vectors made by the host runtime (`imas2 golden`) and a set
//! of corrupted blobs on the target; prints `N passed, N failed` over
//! semihosting and exits non-zero on any failure.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use heapless::Vec;
use panic_semihosting as _;
use runtime::golden::{replay, Replay};
use runtime::{decode, BlobError, Controller, Reading, ViewAction};

mod cases {
    include!("../golden/cases.rs");
}

#[entry]
fn main() -> ! {
    let (mut passed, mut failed) = (0u32, 0u32);
    let mut check = |name: &str, ok: bool| {
        if ok {
            passed += 1;
        } else {
            failed += 1;
            hprintln!("FAILED: {}", name);
        }
    };
    for &(sensor, blob, vectors) in cases::CASES {
        match replay(blob, vectors) {
            Ok(Replay { steps, mismatches: 0 }) => {
                hprintln!("sensor {}: {} steps identical to the host", sensor, steps);
                check("golden", true);
            }
            Ok(Replay { steps, mismatches }) => {
                hprintln!("sensor {}: {} of {} steps differ from the host", sensor, mismatches, steps);
                check("golden", false);
            }
            Err(_) => check("golden vector file", false),
        }
    }

    // Corrupted copies of the first blob, in bounded storage.
    let (_, blob, _) = cases::CASES[0];
    let copy = |edit: &dyn Fn(&mut Vec<u8, 4096>)| -> Result<(), BlobError> {
        let mut b: Vec<u8, 4096> = Vec::new();
        b.extend_from_slice(blob).ok();
        edit(&mut b);
        decode(&b).map(|_| ())
    };
    check("valid blob", copy(&|_| {}).is_ok());
    check("too short", matches!(copy(&|b| b.truncate(5)), Err(BlobError::TooShort { len: 5 })));
    check("bad magic", matches!(copy(&|b| b[0] = b'X'), Err(BlobError::BadMagic { .. })));
    check("unknown version", matches!(copy(&|b| b[4] = 9), Err(BlobError::UnknownVersion { found: 9 })));
    check("flipped bit", matches!(copy(&|b| b[40] ^= 4), Err(BlobError::CrcMismatch { .. })));
    check("truncated", matches!(copy(&|b| b.truncate(b.len() - 100)), Err(BlobError::CrcMismatch { .. })));
    let reseal = |b: &mut Vec<u8, 4096>| {
        let n = b.len() - 4;
        let crc = runtime::crc32(&b[..n]);
        b[n..].copy_from_slice(&crc.to_le_bytes());
    };
    check("trailing bytes", matches!(copy(&|b| { let n = b.len() - 4; b.insert(n, 0).ok(); reseal(b) }), Err(BlobError::TrailingBytes { count: 1, .. })));
    check("cut body", matches!(copy(&|b| { let n = b.len(); b.truncate(n - 300); b.extend_from_slice(&[0; 4]).ok(); reseal(b) }), Err(BlobError::Truncated)));
    // Byte 6 onwards is the body: its first byte starts the fingerprint varint; the
    // tables follow the pose, so a large class index near the end of the class table breaks it.
    let mut seen_range_error = false;
    for offset in [60usize, 200, 400] {
        if let Err(BlobError::ClassOutOfRange { .. } | BlobError::NodeOutOfRange { .. } | BlobError::ProbabilitiesDoNotSumToOne { .. }) = copy(&|b| { b[offset] = 0xff; reseal(b) }) {
            seen_range_error = true;
        }
    }
    check("out-of-range index", seen_range_error);
    check("wrong sensor", matches!(
        Controller::from_blob_expecting(blob, runtime::Expected { scenario_fingerprint: None, sensor_id: Some(999) }).map(|_| ()),
        Err(BlobError::WrongSensor { expected: 999, .. })
    ));
    let mut c = Controller::from_blob(blob).ok();
    check("refuses off-grid reading", c.as_mut().map(|c| c.step(Reading { detected: true, range_mm: u32::MAX, bearing_mrad: 0 }).is_err()).unwrap_or(false));
    check("first action is a view", c.as_mut().map(|c| ViewAction::ALL.contains(&c.reset(1))).unwrap_or(false));

    hprintln!("{} passed, {} failed", passed, failed);
    debug::exit(if failed == 0 { debug::EXIT_SUCCESS } else { debug::EXIT_FAILURE });
    loop {}
}
