//! Replays golden vectors made by the host runtime (`imas2 golden`) and a set
//! of corrupted blobs on the target; prints `N passed, N failed` over
//! semihosting and exits non-zero on any failure.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use heapless::Vec;
use panic_semihosting as _;
use runtime::{decode, BlobError, Controller, Reading, ViewAction};

mod cases {
    include!("../golden/cases.rs");
}

/// Little-endian field reader over a vector file.
struct Cursor<'a>(&'a [u8]);

impl Cursor<'_> {
    fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        let (head, rest) = (self.0.get(..N)?, self.0.get(N..)?);
        self.0 = rest;
        head.try_into().ok()
    }
    fn u8(&mut self) -> Option<u8> {
        self.take::<1>().map(|b| b[0])
    }
    fn u16(&mut self) -> Option<u16> {
        self.take().map(u16::from_le_bytes)
    }
    fn u32(&mut self) -> Option<u32> {
        self.take().map(u32::from_le_bytes)
    }
    fn i32(&mut self) -> Option<i32> {
        self.take().map(i32::from_le_bytes)
    }
}

/// Replays one vector file; returns (steps checked, mismatches), or None if the file is malformed.
fn replay(blob: &[u8], vectors: &[u8]) -> Option<(u32, u32)> {
    let mut c = Controller::from_blob(blob).ok()?;
    let mut v = Cursor(vectors);
    if v.take::<4>()? != *b"GVEC" {
        return None;
    }
    let seed = v.u32()?;
    let first = v.u8()?;
    let count = v.u32()?;
    let mut bad = u32::from(c.reset(seed).index() as u8 != first);
    for _ in 0..count {
        let reading = Reading { detected: v.u8()? != 0, range_mm: v.u32()?, bearing_mrad: v.i32()? };
        let (kind, observation, action) = (v.u8()?, v.u16()?, v.u8()?);
        let ok = match (c.step(reading), kind) {
            (Ok(step), 0) => step.observation.0 == observation && step.action.index() as u8 == action,
            (Err(_), 1) => true,
            _ => false,
        };
        bad += u32::from(!ok);
    }
    Some((count, bad))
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
            Some((steps, 0)) => {
                hprintln!("sensor {}: {} steps identical to the host", sensor, steps);
                check("golden", true);
            }
            Some((steps, bad)) => {
                hprintln!("sensor {}: {} of {} steps differ from the host", sensor, bad, steps);
                check("golden", false);
            }
            None => check("golden vector file", false),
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
