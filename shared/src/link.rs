//! The serial link between the simulator (or any host) and a sensor's firmware.
//!
//! This module provides the frames of that link, [`HostFrame`] and [`SensorFrame`], and their byte
//! form: [`encode`] and the incremental [`FrameReader`]. The protocol itself, in one place, is
//! `docs/sensor-link.md`.
//!
//! A key design decision made in this module is that every frame is checked end to end before it
//! is read: a frame is its postcard encoding followed by the CRC-32 of those bytes (little-endian),
//! COBS-encoded so that it holds no zero byte, and closed by one zero byte. A receiver that starts
//! in the middle of a stream, or meets a corrupted byte, loses at most the frame it is in: the next
//! zero byte starts the next frame, and a frame whose CRC does not match is refused as a whole
//! ([`FrameError`]) instead of being half-trusted. Nothing here allocates; every buffer has a
//! capacity fixed by [`MAX_FRAME`].

use serde::{Deserialize, Serialize};

use crate::blob::CRC;

/// Most bytes of a frame's content (postcard encoding and CRC) before COBS.
pub const MAX_FRAME: usize = 256;
/// Most bytes of a frame on the wire: COBS adds one byte per 254 and the closing zero.
pub const MAX_WIRE_FRAME: usize = MAX_FRAME + MAX_FRAME / 254 + 2;
/// Blob bytes one [`HostFrame::Chunk`] carries at most.
pub const CHUNK: usize = 192;
/// Version of this protocol, sent by the sensor in [`SensorFrame::Hello`].
pub const PROTOCOL_VERSION: u16 = 1;
/// The `step` of an answer to a [`HostFrame::Reset`].
pub const RESET_STEP: u32 = u32::MAX;

/// From the host to the sensor.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum HostFrame<'a> {
    /// Asks for [`SensorFrame::Hello`] with the same `nonce` (the sensor sends one with nonce 0 at
    /// start-up): a host that opens a link to a sensor already running reads answers up to it, and
    /// is then in step with the sensor whatever came before.
    Hello {
        /// Any number but 0, returned in the answer.
        nonce: u32,
    },
    /// Starts loading a controller blob of `length` bytes for sensor `sensor` of the scenario with
    /// fingerprint `fingerprint`; any controller held so far is dropped.
    Load {
        /// Sensor id the blob must carry.
        sensor: u32,
        /// Scenario fingerprint the blob must carry.
        fingerprint: u64,
        /// Blob length in bytes.
        length: u32,
    },
    /// The blob's bytes from `offset`, in order; the chunk that completes it makes the sensor check
    /// the blob and answer [`SensorFrame::Loaded`] or an error.
    Chunk {
        /// Offset of the first byte in the blob.
        offset: u32,
        /// At most [`CHUNK`] bytes.
        bytes: &'a [u8],
    },
    /// Starts episode `episode` with controller seed `seed`.
    Reset {
        /// Episode number.
        episode: u32,
        /// Controller seed.
        seed: u32,
    },
    /// The reading of step `step` of episode `episode`, for the view the sensor chose last.
    Step {
        /// Episode number.
        episode: u32,
        /// Step number, from 0.
        step: u32,
        /// Whether the target was detected.
        detected: bool,
        /// Range, mm.
        range_mm: u32,
        /// Bearing, mrad.
        bearing_mrad: i32,
    },
}

/// From the sensor to the host: one answer per host frame, and a [`SensorFrame::Hello`] at start-up.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum SensorFrame {
    /// The sensor is up: its protocol version, the largest blob it holds, and the controller it
    /// holds (`None` before a blob is loaded).
    Hello {
        /// The nonce of the [`HostFrame::Hello`] answered; 0 at start-up.
        nonce: u32,
        /// [`PROTOCOL_VERSION`] of the firmware.
        protocol: u16,
        /// Largest blob, bytes.
        capacity: u32,
        /// Sensor id of the loaded controller.
        sensor: Option<u32>,
    },
    /// A chunk was stored; the next one starts at `next`.
    Stored {
        /// Offset the next chunk must start at.
        next: u32,
    },
    /// The blob is complete and valid; the controller is ready for [`HostFrame::Reset`].
    Loaded {
        /// Its sensor id.
        sensor: u32,
        /// Its node count.
        nodes: u16,
    },
    /// The answer to a reset ([`RESET_STEP`]) or a step: the reading's observation symbol (0 for a
    /// reset) and the next view (`0..4`).
    Action {
        /// Episode answered.
        episode: u32,
        /// Step answered, or [`RESET_STEP`].
        step: u32,
        /// Observation symbol.
        observation: u16,
        /// Next view index.
        view: u8,
    },
    /// The host frame could not be served.
    Error(LinkError),
}

/// Why a sensor refused a host frame. A refused frame changes nothing on the sensor, but for
/// [`LinkError::Reading`]: the controller stays as it was and the step is used up, so the next step
/// follows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum LinkError {
    /// The frame's COBS or CRC is wrong, or its content is not a host frame.
    BadFrame,
    /// The frame was longer than [`MAX_WIRE_FRAME`] bytes.
    FrameTooLong,
    /// A blob longer than the sensor holds.
    BlobTooLarge {
        /// Bytes announced.
        length: u32,
        /// Bytes the sensor holds.
        capacity: u32,
    },
    /// A chunk not at the next offset, past the announced length, or without a [`HostFrame::Load`].
    ChunkOutOfOrder {
        /// Offset expected.
        expected: u32,
    },
    /// The blob is not a valid controller for the announced sensor and scenario; the host, which
    /// has the blob, can say why with the runtime's decoder.
    BlobRefused,
    /// A reset or a step before a controller was loaded.
    NoController,
    /// A step before the first reset.
    NoEpisode,
    /// A step of another episode than the last reset's, or not the next step.
    OutOfOrder {
        /// Episode expected.
        episode: u32,
        /// Step expected.
        step: u32,
    },
    /// The controller refused the reading (for instance a detection off the sensor's grid).
    Reading,
}

/// Why bytes read are not a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameError {
    /// More than [`MAX_WIRE_FRAME`] bytes without a closing zero.
    TooLong,
    /// Not a COBS encoding.
    Cobs,
    /// Fewer bytes than a CRC.
    TooShort,
    /// The CRC does not match the content.
    Crc {
        /// CRC carried by the frame.
        stored: u32,
        /// CRC of its content.
        computed: u32,
    },
    /// The content is not a frame of the expected kind.
    Content,
}

impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FrameError::TooLong => write!(f, "more than {MAX_WIRE_FRAME} bytes without a frame end"),
            FrameError::Cobs => write!(f, "not a COBS encoding"),
            FrameError::TooShort => write!(f, "shorter than its CRC"),
            FrameError::Crc { stored, computed } => write!(f, "CRC {stored:08x} carried, {computed:08x} computed"),
            FrameError::Content => write!(f, "its content is not a frame of this side"),
        }
    }
}

/// `frame` as it goes on the wire, written into `out`: the number of bytes, or `None` if `out` is
/// too small (a buffer of [`MAX_WIRE_FRAME`] bytes always suffices for frames of this module).
pub fn encode<T: Serialize>(frame: &T, out: &mut [u8]) -> Option<usize> {
    let mut content = [0u8; MAX_FRAME];
    let used = postcard::to_slice(frame, &mut content[..MAX_FRAME - 4]).ok()?.len();
    let crc = CRC.checksum(content.get(..used)?).to_le_bytes();
    content.get_mut(used..used + 4)?.copy_from_slice(&crc);
    let n = cobs::try_encode(content.get(..used + 4)?, out).ok()?;
    *out.get_mut(n)? = 0;
    Some(n + 1)
}

/// Collects bytes until a frame is complete, then checks and decodes it.
#[derive(Clone, Debug)]
pub struct FrameReader {
    buffer: [u8; MAX_WIRE_FRAME],
    len: usize,
    /// A frame overflowed the buffer: its bytes are dropped up to its closing zero.
    overflowed: bool,
    /// Length of the last frame's checked content at the buffer's start (`None`: the last frame
    /// was refused, or bytes of the next one came since).
    last: Option<usize>,
}

impl Default for FrameReader {
    fn default() -> Self {
        FrameReader { buffer: [0; MAX_WIRE_FRAME], len: 0, overflowed: false, last: None }
    }
}

impl FrameReader {
    /// Takes one byte; at a frame's closing zero, the frame's checked content (postcard bytes
    /// without the CRC) or why it is not a frame. An empty frame (two zeros in a row) is skipped.
    pub fn push(&mut self, byte: u8) -> Option<Result<&[u8], FrameError>> {
        self.last = None;
        if byte != 0 {
            match self.buffer.get_mut(self.len) {
                Some(slot) if !self.overflowed => {
                    *slot = byte;
                    self.len += 1;
                }
                _ => self.overflowed = true,
            }
            return None;
        }
        let (len, overflowed) = (self.len, self.overflowed);
        self.len = 0;
        self.overflowed = false;
        if overflowed {
            return Some(Err(FrameError::TooLong));
        }
        if len == 0 {
            return None;
        }
        Some(self.check(len))
    }

    fn check(&mut self, len: usize) -> Result<&[u8], FrameError> {
        let wire = self.buffer.get_mut(..len).ok_or(FrameError::TooLong)?;
        let n = cobs::decode_in_place(wire).map_err(|_| FrameError::Cobs)?;
        let content = self.buffer.get(..n).ok_or(FrameError::Cobs)?;
        let body_len = n.checked_sub(4).ok_or(FrameError::TooShort)?;
        let (body, crc) = content.split_at(body_len);
        let stored = u32::from_le_bytes(crc.try_into().map_err(|_| FrameError::TooShort)?);
        let computed = CRC.checksum(body);
        if stored != computed {
            return Err(FrameError::Crc { stored, computed });
        }
        self.last = Some(body_len);
        Ok(body)
    }

    /// The checked content of the frame the last [`push`](Self::push) completed, if it was one.
    pub fn last(&self) -> Option<&[u8]> {
        self.buffer.get(..self.last?)
    }
}

/// Decodes a frame's checked content ([`FrameReader::push`]).
pub fn decode<'a, T: Deserialize<'a>>(content: &'a [u8]) -> Result<T, FrameError> {
    match postcard::take_from_bytes(content) {
        Ok((frame, [])) => Ok(frame),
        _ => Err(FrameError::Content),
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::vec::Vec;

    fn wire<T: Serialize>(frame: &T) -> ([u8; MAX_WIRE_FRAME], usize) {
        let mut out = [0u8; MAX_WIRE_FRAME];
        let n = encode(frame, &mut out).unwrap();
        (out, n)
    }

    fn read_all(reader: &mut FrameReader, bytes: &[u8]) -> Option<Result<HostFrame<'static>, FrameError>> {
        let mut last = None;
        for &b in bytes {
            if let Some(r) = reader.push(b) {
                // Chunks borrow the reader; the tests below only compare frames without bytes.
                last = Some(r.and_then(|c| match decode::<HostFrame>(c)? {
                    HostFrame::Chunk { offset, .. } => Ok(HostFrame::Chunk { offset, bytes: &[] }),
                    HostFrame::Hello { nonce } => Ok(HostFrame::Hello { nonce }),
                    HostFrame::Load { sensor, fingerprint, length } => Ok(HostFrame::Load { sensor, fingerprint, length }),
                    HostFrame::Reset { episode, seed } => Ok(HostFrame::Reset { episode, seed }),
                    HostFrame::Step { episode, step, detected, range_mm, bearing_mrad } => Ok(HostFrame::Step { episode, step, detected, range_mm, bearing_mrad }),
                }));
            }
        }
        last
    }

    #[test]
    fn frames_round_trip_and_hold_no_zero_before_their_end() {
        let bytes = [0u8, 1, 2, 0, 255, 0];
        let frames = [
            HostFrame::Hello { nonce: 1 },
            HostFrame::Load { sensor: 4, fingerprint: u64::MAX, length: 1357 },
            HostFrame::Reset { episode: 7, seed: 0 },
            HostFrame::Step { episode: 1, step: 14, detected: true, range_mm: 0, bearing_mrad: -3141 },
        ];
        for f in frames {
            let (out, n) = wire(&f);
            assert!(out[..n - 1].iter().all(|&b| b != 0) && out[n - 1] == 0, "{f:?}");
            assert_eq!(read_all(&mut FrameReader::default(), &out[..n]), Some(Ok(f)));
        }
        let (out, n) = wire(&HostFrame::Chunk { offset: 192, bytes: &bytes });
        let (mut reader, mut frames) = (FrameReader::default(), 0);
        for &b in &out[..n] {
            if let Some(r) = reader.push(b) {
                assert_eq!(decode::<HostFrame>(r.unwrap()), Ok(HostFrame::Chunk { offset: 192, bytes: &bytes }));
                frames += 1;
            }
        }
        assert_eq!(frames, 1);
        let answer = SensorFrame::Action { episode: 3, step: RESET_STEP, observation: 0, view: 2 };
        let (out, n) = wire(&answer);
        let mut reader = FrameReader::default();
        let got: Vec<_> = out[..n].iter().filter_map(|&b| reader.push(b).map(|r| r.and_then(decode::<SensorFrame>))).collect();
        assert_eq!(got, [Ok(answer)]);
    }

    #[test]
    fn the_start_up_hello_is_the_worked_example_of_the_protocol_document() {
        let (out, n) = wire(&SensorFrame::Hello { nonce: 0, protocol: PROTOCOL_VERSION, capacity: 16 * 1024, sensor: None });
        assert_eq!(out[..n], [0x01, 0x01, 0x05, 0x01, 0x80, 0x80, 0x01, 0x05, 0x34, 0x6a, 0x7b, 0xb5, 0x00]);
    }

    #[test]
    fn every_flipped_bit_of_a_frame_is_refused_and_the_next_frame_still_reads() {
        let f = HostFrame::Step { episode: 2, step: 9, detected: false, range_mm: 1200, bearing_mrad: 17 };
        let (out, n) = wire(&f);
        for byte in 0..n - 1 {
            for bit in 0..8 {
                let mut bad = out;
                bad[byte] ^= 1 << bit;
                let mut reader = FrameReader::default();
                // A flip that makes a zero splits the frame in two; neither half may read as a frame.
                let mut results = Vec::new();
                for &b in &bad[..n] {
                    if let Some(r) = reader.push(b) {
                        results.push(r.and_then(decode::<HostFrame>).is_ok());
                    }
                }
                assert!(results.iter().all(|ok| !ok), "byte {byte} bit {bit}: {results:?}");
                assert_eq!(read_all(&mut reader, &out[..n]), Some(Ok(f)), "after byte {byte} bit {bit}");
            }
        }
    }

    #[test]
    fn an_overlong_frame_is_refused_once_and_reading_resumes() {
        let mut reader = FrameReader::default();
        let flood = [7u8; MAX_WIRE_FRAME + 10];
        assert!(flood.iter().all(|&b| reader.push(b).is_none()));
        assert_eq!(reader.push(0).map(|r| r.map(|_| ())), Some(Err(FrameError::TooLong)));
        let (out, n) = wire(&HostFrame::Hello { nonce: 77 });
        assert_eq!(read_all(&mut reader, &out[..n]), Some(Ok(HostFrame::Hello { nonce: 77 })));
        // Empty frames (zeros in a row) are skipped, and a frame of the other side is not content.
        assert_eq!(reader.push(0).map(|r| r.map(|_| ())), None);
        let (out, n) = wire(&SensorFrame::Stored { next: 5 });
        assert_eq!(read_all(&mut reader, &out[..n]), Some(Err(FrameError::Content)));
    }
}
