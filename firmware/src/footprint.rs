//! The smallest program that loads a blob and runs its controller: what
//! `arm-none-eabi-size` reports for it is the runtime's footprint (plus the
//! vector table and start-up code of cortex-m-rt). No printing.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::debug;
use panic_semihosting as _;
use runtime::{Controller, Reading, ViewAction};

static BLOB: &[u8] = include_bytes!("../golden/sensor-4.fsc");

#[entry]
fn main() -> ! {
    // Volatile reads keep the compiler from folding the blob or the readings.
    let blob: &[u8] = unsafe { core::ptr::read_volatile(&BLOB) };
    let mut ok = false;
    if let Ok(mut c) = Controller::from_blob(blob) {
        let mut range = 1000u32;
        let mut a = c.reset(7);
        for i in 0..1000u32 {
            let reading = Reading { detected: i % 3 == 0, range_mm: range, bearing_mrad: (i as i32 % 3141) - 1570 };
            if let Ok(step) = c.step(unsafe { core::ptr::read_volatile(&reading) }) {
                a = step.action;
            }
            range = 500 + (range * 7 + 13) % 2500;
        }
        ok = a.index() < ViewAction::COUNT;
    }
    debug::exit(if ok { debug::EXIT_SUCCESS } else { debug::EXIT_FAILURE });
    loop {}
}
