//! The sensor firmware: serves a controller over UART0 with `runtime::link` (`docs/sensor-link.md`).
//!
//! Built for QEMU's `mps2-an386` (Cortex-M4F), whose UART0 is a CMSDK APB UART at `0x4000_4000`
//! with its receive interrupt on IRQ 0; a board with another UART needs only another
//! [`Transport`]. The blob comes over the link at start-up (and again whenever the host loads
//! another), so one binary serves every sensor. Between bytes the core sleeps (`wfi`) until the
//! UART's receive interrupt is pending; the interrupt itself stays masked, so no handler runs.
#![no_std]
#![no_main]

use core::ptr::{addr_of_mut, read_volatile, write_volatile};

use cortex_m::peripheral::NVIC;
use cortex_m_rt::entry;
use panic_semihosting as _;
use runtime::link::{serve, Transport};

/// Largest blob served: four times the 4 KiB the blob format aims at.
const CAPACITY: usize = 16 * 1024;

static mut STORAGE: [u8; CAPACITY] = [0; CAPACITY];

/// A CMSDK APB UART, polled, woken by its receive interrupt.
struct CmsdkUart {
    base: usize,
}

const DATA: usize = 0x00;
const STATE: usize = 0x04;
const CTRL: usize = 0x08;
const INTSTATUS: usize = 0x0c;
const BAUDDIV: usize = 0x10;
const TX_FULL: u32 = 1 << 0;
const RX_FULL: u32 = 1 << 1;
const TX_ENABLE: u32 = 1 << 0;
const RX_ENABLE: u32 = 1 << 1;
const RX_INTERRUPT: u32 = 1 << 3;

/// UART0's receive interrupt on the AN386.
#[derive(Clone, Copy)]
struct Uart0Rx;

// SAFETY: 0 is UART0's receive interrupt number on the mps2-an386.
unsafe impl cortex_m::interrupt::InterruptNumber for Uart0Rx {
    fn number(self) -> u16 {
        0
    }
}

impl CmsdkUart {
    /// # Safety
    /// `base` must be a CMSDK APB UART that nothing else drives.
    unsafe fn new(base: usize) -> Self {
        let uart = CmsdkUart { base };
        // 25 MHz / 115200 baud; QEMU ignores the rate but needs a divider of at least 16.
        uart.write_reg(BAUDDIV, 217);
        uart.write_reg(CTRL, TX_ENABLE | RX_ENABLE | RX_INTERRUPT);
        uart
    }

    fn read_reg(&self, offset: usize) -> u32 {
        // SAFETY: a register of the UART `new` was given.
        unsafe { read_volatile((self.base + offset) as *const u32) }
    }

    fn write_reg(&self, offset: usize, value: u32) {
        // SAFETY: a register of the UART `new` was given.
        unsafe { write_volatile((self.base + offset) as *mut u32, value) }
    }
}

impl Transport for CmsdkUart {
    fn read_byte(&mut self) -> Option<u8> {
        loop {
            if self.read_reg(STATE) & RX_FULL != 0 {
                let byte = self.read_reg(DATA) as u8;
                // Clear the UART's and the NVIC's record of this byte, so that `wfi` waits for the next.
                self.write_reg(INTSTATUS, 1 << 1);
                NVIC::unpend(Uart0Rx);
                return Some(byte);
            }
            // A byte that arrived since the test above left the interrupt pending: `wfi` returns at once.
            cortex_m::asm::wfi();
        }
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            while self.read_reg(STATE) & TX_FULL != 0 {}
            self.write_reg(DATA, u32::from(b));
        }
    }
}

#[entry]
fn main() -> ! {
    // Interrupts stay masked: a pending one only ends `wfi`.
    cortex_m::interrupt::disable();
    // SAFETY: UART0 of the AN386, driven by nothing else.
    let mut uart = unsafe { CmsdkUart::new(0x4000_4000) };
    // SAFETY: enabling the interrupt in the NVIC while PRIMASK masks it runs no handler.
    unsafe { NVIC::unmask(Uart0Rx) };
    // SAFETY: the only reference to STORAGE, taken once.
    let storage = unsafe { &mut *addr_of_mut!(STORAGE) };
    loop {
        serve(&mut uart, storage);
    }
}
