/// Marsaglia's xorshift32 (shifts 13, 17, 5): the controller's source of
/// randomness, integer-only so that every target draws the same stream.
///
/// The state is never zero: a zero seed is replaced by `0x9E37_79B9`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct XorShift32(u32);

impl XorShift32 {
    /// A generator seeded with `seed`.
    pub const fn new(seed: u32) -> Self {
        XorShift32(if seed == 0 { 0x9E37_79B9 } else { seed })
    }

    /// The next 32-bit output.
    pub fn next_u32(&mut self) -> u32 {
        let mut x = self.0;
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        self.0 = x;
        x
    }

    /// A draw uniform on `0..65535` (65535 values), for comparing against
    /// cumulative probabilities in units of `1/65535`.
    pub fn next_unit(&mut self) -> u16 {
        // (top 16 bits · 65535) >> 16 lies in 0..=65534 and cannot overflow a u32.
        let top = self.next_u32() >> 16;
        let scaled = top.saturating_mul(65_535) >> 16;
        u16::try_from(scaled).unwrap_or(u16::MAX - 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_stream_and_range() {
        let mut r = XorShift32::new(1);
        // Marsaglia's xorshift32 from state 1.
        assert_eq!(r.next_u32(), 270_369);
        assert_eq!(r.next_u32(), 67_634_689);
        let mut r = XorShift32::new(0);
        for _ in 0..100_000 {
            assert!(r.next_unit() < 65_535);
        }
    }
}
