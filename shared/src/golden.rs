//! Golden test vectors: front-end readings and the outputs a controller gave
//! for them on the host, to be replayed on a target and compared bit for bit.
//!
//! The format is specified in `docs/golden-vectors.md`:
//!
//! ```text
//! magic "GVEC" | seed u32 | first action u8 | count u32 |
//! count × ( detected u8 | range_mm u32 | bearing_mrad i32 | kind u8 | observation u16 | action u8 )
//! ```
//!
//! all little-endian. The reader ([`GoldenVectors::parse`]) is `no_std`,
//! allocation-free and panic-free, so the firmware uses it as it is; the
//! writer ([`GoldenWriter`]) needs `std`.

use crate::blob::Reading;
use crate::{Observation, ViewAction};

/// First four bytes of every vector file.
pub const MAGIC: [u8; 4] = *b"GVEC";
/// Bytes before the first step: magic, seed, first action, count.
pub const HEADER_LEN: usize = 13;
/// Bytes of one step.
pub const STEP_LEN: usize = 13;

/// What the host controller did with one reading.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// The step succeeded (`kind` 0) with this observation and next view.
    Stepped {
        /// Observation symbol.
        observation: Observation,
        /// Next view.
        action: ViewAction,
    },
    /// The step was refused (`kind` 1): an off-grid reading.
    Refused,
}

/// One recorded step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GoldenStep {
    /// The reading handed to the controller.
    pub reading: Reading,
    /// What the host controller answered.
    pub outcome: Outcome,
}

/// Why a vector file was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GoldenError {
    /// Shorter than its header.
    TooShort,
    /// The first four bytes are not `GVEC`.
    BadMagic,
    /// The first action or a step's action is not a view (`0..4`).
    BadAction {
        /// Byte offset of the field.
        offset: usize,
    },
    /// A step's kind is neither 0 nor 1.
    BadKind {
        /// Byte offset of the field.
        offset: usize,
    },
    /// The length is not `HEADER_LEN + count · STEP_LEN`.
    WrongLength {
        /// Steps the header announces.
        count: u32,
        /// Bytes in the file.
        len: usize,
    },
}

impl core::fmt::Display for GoldenError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            GoldenError::TooShort => write!(f, "shorter than the {HEADER_LEN}-byte header"),
            GoldenError::BadMagic => write!(f, "does not start with GVEC"),
            GoldenError::BadAction { offset } => write!(f, "byte {offset}: not a view action (0..{})", crate::ViewAction::COUNT),
            GoldenError::BadKind { offset } => write!(f, "byte {offset}: step kind is neither 0 nor 1"),
            GoldenError::WrongLength { count, len } => write!(f, "{len} bytes, but the header announces {count} steps"),
        }
    }
}

/// A parsed, fully validated vector file, borrowing its bytes.
#[derive(Clone, Copy, Debug)]
pub struct GoldenVectors<'a> {
    /// Seed the controller was reset with.
    pub seed: u32,
    /// The view `reset` returned.
    pub first_action: ViewAction,
    steps: &'a [u8],
}

fn array<const N: usize>(bytes: &[u8], at: usize) -> Option<[u8; N]> {
    bytes.get(at..at.checked_add(N)?)?.try_into().ok()
}

impl<'a> GoldenVectors<'a> {
    /// Checks the whole file: header, length and every step's fields.
    pub fn parse(bytes: &'a [u8]) -> Result<GoldenVectors<'a>, GoldenError> {
        let header: [u8; HEADER_LEN] = array(bytes, 0).ok_or(GoldenError::TooShort)?;
        if header[..4] != MAGIC {
            return Err(GoldenError::BadMagic);
        }
        let seed = u32::from_le_bytes([header[4], header[5], header[6], header[7]]);
        let first_action = ViewAction::from_index(header[8] as usize).ok_or(GoldenError::BadAction { offset: 8 })?;
        let count = u32::from_le_bytes([header[9], header[10], header[11], header[12]]);
        let steps = bytes.get(HEADER_LEN..).ok_or(GoldenError::TooShort)?;
        if (count as usize).checked_mul(STEP_LEN) != Some(steps.len()) {
            return Err(GoldenError::WrongLength { count, len: bytes.len() });
        }
        let vectors = GoldenVectors { seed, first_action, steps };
        for (k, chunk) in steps.chunks_exact(STEP_LEN).enumerate() {
            let offset = HEADER_LEN + k * STEP_LEN;
            match chunk[9] {
                0 if ViewAction::from_index(chunk[12] as usize).is_none() => return Err(GoldenError::BadAction { offset: offset + 12 }),
                0 | 1 => {}
                _ => return Err(GoldenError::BadKind { offset: offset + 9 }),
            }
        }
        Ok(vectors)
    }

    /// Number of recorded steps.
    pub fn len(&self) -> usize {
        self.steps.len() / STEP_LEN
    }

    /// Whether no step is recorded.
    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// The recorded steps, in order.
    pub fn steps(&self) -> impl Iterator<Item = GoldenStep> + 'a {
        self.steps.chunks_exact(STEP_LEN).filter_map(|s| {
            let reading = Reading { detected: *s.first()? != 0, range_mm: u32::from_le_bytes(array(s, 1)?), bearing_mrad: i32::from_le_bytes(array(s, 5)?) };
            let outcome = match s.get(9)? {
                0 => Outcome::Stepped { observation: Observation(u16::from_le_bytes(array(s, 10)?)), action: ViewAction::from_index(*s.get(12)? as usize)? },
                _ => Outcome::Refused,
            };
            Some(GoldenStep { reading, outcome })
        })
    }
}

/// Writes a vector file.
#[cfg(feature = "std")]
pub struct GoldenWriter {
    header: std::vec::Vec<u8>,
    steps: std::vec::Vec<u8>,
    count: u32,
}

#[cfg(feature = "std")]
impl GoldenWriter {
    /// A file for a controller reset with `seed` that answered `first_action`.
    pub fn new(seed: u32, first_action: ViewAction) -> GoldenWriter {
        let mut header = MAGIC.to_vec();
        header.extend_from_slice(&seed.to_le_bytes());
        header.push(first_action.index() as u8);
        GoldenWriter { header, steps: std::vec::Vec::new(), count: 0 }
    }

    /// Appends one step.
    pub fn push(&mut self, step: GoldenStep) {
        let r = step.reading;
        self.steps.push(r.detected as u8);
        self.steps.extend_from_slice(&r.range_mm.to_le_bytes());
        self.steps.extend_from_slice(&r.bearing_mrad.to_le_bytes());
        match step.outcome {
            Outcome::Stepped { observation, action } => {
                self.steps.push(0);
                self.steps.extend_from_slice(&observation.0.to_le_bytes());
                self.steps.push(action.index() as u8);
            }
            Outcome::Refused => self.steps.extend_from_slice(&[1, 0, 0, 0]),
        }
        self.count += 1;
    }

    /// The file's bytes.
    pub fn finish(mut self) -> std::vec::Vec<u8> {
        self.header.extend_from_slice(&self.count.to_le_bytes());
        self.header.extend_from_slice(&self.steps);
        self.header
    }
}

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;

    #[test]
    fn written_files_read_back_and_damage_is_named() {
        let steps = [
            GoldenStep { reading: Reading { detected: true, range_mm: 1414, bearing_mrad: -785 }, outcome: Outcome::Stepped { observation: Observation(12), action: ViewAction::SE } },
            GoldenStep { reading: Reading { detected: true, range_mm: 1_000_000, bearing_mrad: 1234 }, outcome: Outcome::Refused },
            GoldenStep { reading: Reading::NOTHING, outcome: Outcome::Stepped { observation: Observation::NULL, action: ViewAction::NW } },
        ];
        let mut w = GoldenWriter::new(77, ViewAction::NE);
        steps.iter().for_each(|s| w.push(*s));
        let bytes = w.finish();
        assert_eq!(bytes.len(), HEADER_LEN + 3 * STEP_LEN);
        let v = GoldenVectors::parse(&bytes).unwrap();
        assert_eq!((v.seed, v.first_action, v.len()), (77, ViewAction::NE, 3));
        assert_eq!(v.steps().collect::<std::vec::Vec<_>>(), steps);

        assert_eq!(GoldenVectors::parse(&bytes[..5]).unwrap_err(), GoldenError::TooShort);
        assert_eq!(GoldenVectors::parse(&bytes[..bytes.len() - 1]).unwrap_err(), GoldenError::WrongLength { count: 3, len: bytes.len() - 1 });
        let mut bad = bytes.clone();
        bad[0] = b'X';
        assert_eq!(GoldenVectors::parse(&bad).unwrap_err(), GoldenError::BadMagic);
        let mut bad = bytes.clone();
        bad[HEADER_LEN + 9] = 7;
        assert_eq!(GoldenVectors::parse(&bad).unwrap_err(), GoldenError::BadKind { offset: HEADER_LEN + 9 });
        let mut bad = bytes.clone();
        bad[HEADER_LEN + 12] = 4;
        assert_eq!(GoldenVectors::parse(&bad).unwrap_err(), GoldenError::BadAction { offset: HEADER_LEN + 12 });
    }
}
