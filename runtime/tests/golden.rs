//! The committed golden vectors (firmware/golden, made by `imas2 golden` from
//! a distilled paper plan) replay identically on the host runtime; the
//! firmware replays the same files under QEMU, so host and target agree bit
//! for bit.

use runtime::{Controller, Reading};

fn replay(blob: &[u8], v: &[u8]) -> (u32, u32) {
    let mut c = Controller::from_blob(blob).unwrap();
    let u32_at = |i: usize| u32::from_le_bytes(v[i..i + 4].try_into().unwrap());
    assert_eq!(&v[..4], b"GVEC");
    let (seed, first, count) = (u32_at(4), v[8], u32_at(9));
    let mut bad = u32::from(c.reset(seed).index() as u8 != first);
    let mut i = 13;
    for _ in 0..count {
        let reading = Reading { detected: v[i] != 0, range_mm: u32_at(i + 1), bearing_mrad: u32_at(i + 5) as i32 };
        let (kind, obs, action) = (v[i + 9], u16::from_le_bytes([v[i + 10], v[i + 11]]), v[i + 12]);
        i += 13;
        let ok = match (c.step(reading), kind) {
            (Ok(s), 0) => s.observation.0 == obs && s.action.index() as u8 == action,
            (Err(_), 1) => true,
            _ => false,
        };
        bad += u32::from(!ok);
    }
    assert_eq!(i, v.len());
    (count, bad)
}

#[test]
fn golden_vectors_replay_on_the_host() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../firmware/golden");
    let mut files = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "vec") {
            let blob = std::fs::read(path.with_extension("fsc")).unwrap();
            let (steps, bad) = replay(&blob, &std::fs::read(&path).unwrap());
            assert!(steps >= 100);
            assert_eq!(bad, 0, "{}: {bad} of {steps} steps differ", path.display());
            files += 1;
        }
    }
    assert!(files >= 1, "no golden vectors in {}", dir.display());
}
