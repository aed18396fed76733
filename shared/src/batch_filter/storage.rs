//! The batched filter's storage: buffers whose first number starts a cache line, and the support, a
//! bit set of states visited in ascending order.
//!
//! Not for: what the numbers mean (`batch_filter`, `sweep`).

use std::vec;
use std::vec::Vec;

use aligned_vec::{AVec, ConstAlign};

/// Numbers whose first lies on a 64-byte boundary (a cache line). The lane loops read and write whole
/// vectors of 4 lanes from rows `lanes` apart, a multiple of 4 wherever the planner makes a filter, so
/// with the buffer aligned no load or store straddles two cache lines. A `Vec<f64>` is only 8- or 16-byte aligned, so the allocator
/// chose: on the machine of BENCHMARKS.md, of two identical filters side by side, the one whose ring
/// started 48 bytes past a line swept 16 % slower than the one whose ring started 32 bytes past.
pub(super) type CacheAligned = AVec<f64, ConstAlign<64>>;

/// `len` copies of `value`, cache-line aligned.
pub(super) fn cache_aligned(value: f64, len: usize) -> CacheAligned {
    AVec::from_iter(64, core::iter::repeat_n(value, len))
}

/// A set of state indices as bits, visited in ascending order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(super) struct StateSet {
    pub(super) words: Vec<u64>,
}

impl StateSet {
    pub(super) fn new(states: usize) -> Self {
        StateSet { words: vec![0; states.div_ceil(64)] }
    }

    pub(super) fn clear(&mut self) {
        self.words.fill(0);
    }

    #[inline(always)]
    pub(super) fn insert(&mut self, s: usize) {
        self.words[s / 64] |= 1 << (s % 64);
    }

    #[inline(always)]
    pub(super) fn contains(&self, s: usize) -> bool {
        self.words[s / 64] & (1 << (s % 64)) != 0
    }

    pub(super) fn len(&self) -> usize {
        self.words.iter().map(|w| w.count_ones() as usize).sum()
    }

    /// The states in ascending order.
    #[inline(always)]
    pub(super) fn iter(&self) -> impl Iterator<Item = usize> + '_ {
        self.words.iter().enumerate().flat_map(|(i, &word)| Bits(word).map(move |b| i * 64 + b))
    }
}

/// The set bits of a word, lowest first.
struct Bits(u64);

impl Iterator for Bits {
    type Item = usize;

    #[inline(always)]
    fn next(&mut self) -> Option<usize> {
        if self.0 == 0 {
            return None;
        }
        let b = self.0.trailing_zeros() as usize;
        self.0 &= self.0 - 1;
        Some(b)
    }
}
