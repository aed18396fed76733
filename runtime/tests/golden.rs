//! The committed golden vectors (firmware/golden, made by `imas2 golden` from
//! a distilled paper plan) replay identically on the host runtime; the
//! firmware replays the same files under QEMU, so host and target agree bit
//! for bit.

// Host-side code: a panic here is a failed test (or a stopped example). The crate's panic-free lints are
// for the controller code that runs on a sensor.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing, clippy::arithmetic_side_effects)]

use runtime::golden::replay;

#[test]
fn golden_vectors_replay_on_the_host() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../firmware/golden");
    let mut files = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "vec") {
            let blob = std::fs::read(path.with_extension("fsc")).unwrap();
            let r = replay(&blob, &std::fs::read(&path).unwrap()).unwrap();
            assert!(r.steps >= 100);
            assert_eq!(r.mismatches, 0, "{}: {} of {} steps differ", path.display(), r.mismatches, r.steps);
            files += 1;
        }
    }
    assert!(files >= 1, "no golden vectors in {}", dir.display());
}
