//! Runs a controller for N steps (argument), for instruction counting:
//! `valgrind --tool=callgrind target/release/examples/steps 1000` and 11000;
//! the difference over 10,000 is the cost of one `step`. One reading in three
//! is a detection inside the view just taken (so that it is looked up, not
//! refused as outside the view), which costs a sine and a cosine.

// Host-side code: a panic here is a failed test (or a stopped example). The crate's panic-free lints are
// for the controller code that runs on a sensor.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing, clippy::arithmetic_side_effects)]
fn main() {
    let n: u32 = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(1000);
    let blob = include_bytes!("../../firmware/golden/sensor-4.fsc");
    let mut c = runtime::Controller::from_blob(blob).expect("valid blob");
    let mut a = c.reset(7);
    let mut refused = 0u32;
    for i in 0..n {
        // The quadrant of view `a` in the sensor's frame (heading 0: x east, y north), from its first bearing.
        let base = match a {
            runtime::ViewAction::NE => 0,
            runtime::ViewAction::NW => 1571,
            runtime::ViewAction::SW => -3142,
            runtime::ViewAction::SE => -1571,
        };
        let reading = runtime::Reading { detected: i % 3 == 0, range_mm: 600 + (i * 13) % 1400, bearing_mrad: base + 100 + (i as i32 * 37) % 1370 };
        match c.step(std::hint::black_box(reading)) {
            Ok(step) => a = step.action,
            Err(_) => refused += 1,
        }
    }
    std::hint::black_box(a);
    eprintln!("{n} steps, {refused} refused");
}
