//! Runs a controller for N steps (argument), for instruction counting:
//! `valgrind --tool=callgrind target/release/examples/steps 1000` and 11000;
//! the difference over 10,000 is the cost of one `step`.
fn main() {
    let n: u32 = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(1000);
    let blob = include_bytes!("../../firmware/golden/sensor-4.fsc");
    let mut c = runtime::Controller::from_blob(blob).expect("valid blob");
    let mut a = c.reset(7);
    let mut range = 1000u32;
    for i in 0..n {
        let reading = runtime::Reading { detected: i % 3 == 0, range_mm: range, bearing_mrad: (i as i32 % 3141) - 1570 };
        if let Ok(step) = c.step(std::hint::black_box(reading)) {
            a = step.action;
        }
        range = 500 + (range * 7 + 13) % 2500;
    }
    std::hint::black_box(a);
}
