//! The controller blob: a distilled finite-state controller for one sensor,
//! and the raw [`Reading`] a sensor front-end hands it.
//!
//! The format is specified in `docs/blob-format.md`. A blob is
//!
//! ```text
//! magic "IMFS" | version u16 LE | postcard(ControllerBody) | CRC-32 u32 LE
//! ```
//!
//! where the CRC (CRC-32/ISO-HDLC) covers every byte before it. The body's
//! tables are byte slices borrowed from the blob, so a decoder needs no
//! allocator and no copy. Decoding and validation live in the `runtime`
//! crate; encoding (host only) is [`encode`].

use serde::{Deserialize, Serialize};

/// First four bytes of every blob.
pub const MAGIC: [u8; 4] = *b"IMFS";
/// The format version this crate writes and reads.
pub const VERSION: u16 = 1;
/// Bytes before the postcard body: magic and version.
pub const HEADER_LEN: usize = 6;
/// Bytes of the trailing CRC.
pub const CRC_LEN: usize = 4;
/// Probabilities are stored in units of `1 / PROBABILITY_ONE`; each node's four sum to exactly this.
pub const PROBABILITY_ONE: u16 = u16::MAX;
/// Bytes of one node's row of the probability table: one `u16` per view.
pub const PROBABILITY_ROW_LEN: usize = 2 * crate::ViewAction::COUNT;
/// Largest node count the format allows.
pub const MAX_NODES: usize = 255;
/// Largest class count the format allows.
pub const MAX_CLASSES: usize = 255;

/// The CRC used by blobs: CRC-32/ISO-HDLC (zlib's).
pub const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Where a sensor stands and how its front-end measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SensorPose {
    /// Sensor cell, x (east).
    pub cell_x: u16,
    /// Sensor cell, y (south).
    pub cell_y: u16,
    /// Grid width in cells.
    pub grid_width: u16,
    /// Grid height in cells.
    pub grid_height: u16,
    /// Side of one cell, millimetres (> 0).
    pub cell_size_mm: u32,
    /// Direction of the sensor's own x axis, milliradians counter-clockwise from east.
    pub heading_mrad: i32,
}

/// A raw measurement from the sensor front-end, in the sensor's own frame.
///
/// `detected == false` is the null observation (range and bearing are then
/// ignored). Otherwise the target is at `range_mm` from the sensor's cell
/// centre, at `bearing_mrad` counter-clockwise from the sensor's heading.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[repr(C)]
pub struct Reading {
    /// Whether the target was seen.
    pub detected: bool,
    /// Distance, millimetres.
    pub range_mm: u32,
    /// Bearing, milliradians counter-clockwise from the sensor's heading.
    pub bearing_mrad: i32,
}

impl Reading {
    /// The null reading.
    pub const NOTHING: Reading = Reading { detected: false, range_mm: 0, bearing_mrad: 0 };
}

/// The postcard body of a blob. Table layouts:
///
/// - `classes`: `4 · observation_count` bytes; entry `a · observation_count + o`
///   is the class of "took view `a`, observed `o`". Every entry `< class_count`.
/// - `transitions`: `node_count · class_count` bytes; entry `n · class_count + c`
///   is the next node. Every entry `< node_count`.
/// - `probabilities`: `node_count · 8` bytes: per node four `u16` LE, the
///   probabilities of NW, NE, SW, SE in units of `1/65535`, summing to 65535.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ControllerBody<'a> {
    /// Fingerprint of the scenario the controller was distilled for.
    pub scenario_fingerprint: u64,
    /// The sensor it belongs to.
    pub sensor_id: u32,
    /// The sensor's pose and front-end geometry.
    pub pose: SensorPose,
    /// Observation alphabet size, `grid_width · grid_height + 1`.
    pub observation_count: u16,
    /// Number of nodes, `1..=255`.
    pub node_count: u8,
    /// Number of classes, `1..=255`.
    pub class_count: u8,
    /// The node before the first step.
    pub initial_node: u8,
    /// Class of each (view, observation) pair.
    #[serde(borrow)]
    pub classes: &'a [u8],
    /// Next node per (node, class).
    #[serde(borrow)]
    pub transitions: &'a [u8],
    /// Action distribution per node.
    #[serde(borrow)]
    pub probabilities: &'a [u8],
}

/// Serialises a body into a complete blob.
#[cfg(feature = "std")]
pub fn encode(body: &ControllerBody<'_>) -> std::vec::Vec<u8> {
    let mut out = std::vec::Vec::with_capacity(HEADER_LEN + 64 + body.classes.len() + body.transitions.len() + body.probabilities.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&postcard::to_allocvec(body).expect("postcard serialises plain structs"));
    let crc = CRC.checksum(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// The reading a front-end would give for a target in grid cell
/// `(target_x, target_y)`, with exact (`f64`) geometry, rounded to whole
/// millimetres and milliradians.
#[cfg(feature = "std")]
pub fn reading_for_cell(pose: &SensorPose, target_x: u16, target_y: u16) -> Reading {
    let cell = pose.cell_size_mm as f64;
    let dx = (target_x as f64 - pose.cell_x as f64) * cell;
    // Grid y grows south; the measurement frame's y grows north.
    let dy = (pose.cell_y as f64 - target_y as f64) * cell;
    let range = dx.hypot(dy);
    let mut bearing = dy.atan2(dx) - pose.heading_mrad as f64 / 1000.0;
    let tau = std::f64::consts::TAU;
    bearing -= tau * ((bearing + std::f64::consts::PI) / tau).floor();
    Reading { detected: true, range_mm: range.round() as u32, bearing_mrad: (bearing * 1000.0).round() as i32 }
}
