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
//!
//! A key design decision is that a blob's size does not depend on the grid:
//! a sensor can only ever observe nothing or a cell of the view it took, so
//! its class table holds, per view, one entry for the null observation and
//! one per cell of that view's `(r + 1) × (r + 1)` quadrant, addressed by the
//! cell's offset from the sensor ([`class_entry`]). The planner and the
//! runtime both look entries up through that one function.

use serde::{Deserialize, Serialize};

/// First four bytes of every blob.
pub const MAGIC: [u8; 4] = *b"IMFS";
/// The format version this crate writes and reads.
pub const VERSION: u16 = 2;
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

/// The `classes` value of a quadrant cell that the view does not hold although the cell is on the
/// grid, in a scenario whose obstacles block views (`grid.line_of_sight`): no class (every class is
/// below `class_count` ≤ 255), so a runtime refuses a reading there as outside the view.
pub const HIDDEN: u8 = 0xFF;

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
/// - `classes`: `4 · S` bytes with `S = 1 + (view_radius + 1)²`
///   ([`symbols_per_view`]); entry [`class_entry`]`(pose, view_radius, a, o)`
///   is the class of "took view `a`, observed `o`". Every entry `< class_count` or [`HIDDEN`].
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
    /// Chebyshev radius `r` of the sensor's quadrant views.
    pub view_radius: u16,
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

/// Entries of the classes table per view for views of radius `view_radius`: the null observation and
/// the `(r + 1)²` cells of a quadrant. Saturates instead of overflowing (a radius that large cannot be
/// in a blob that fits memory, so a decoder refuses its table size).
#[inline]
pub const fn symbols_per_view(view_radius: u16) -> usize {
    let side = view_radius as usize + 1;
    side.saturating_mul(side).saturating_add(1)
}

/// Why an observation has no entry in a controller's class table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SymbolError {
    /// The symbol is not `0` (null) or `1 + y · grid_width + x` for a cell of the grid.
    OutsideAlphabet,
    /// The symbol names a cell outside the view taken: the model gives it probability zero.
    OutsideView,
}

/// Where the class of "took view `action`, observed `o`" sits in the classes table of a controller for
/// a sensor at `pose` with views of radius `view_radius`: view `a`'s block starts at `a · S`
/// ([`symbols_per_view`]); its entry 0 is the null observation, and a detection at cell `(x, y)` is
/// entry `1 + j · (r + 1) + i`, where `i = sx · (x − cell_x)` and `j = sy · (y − cell_y)` are the cell's
/// offsets into the quadrant (`(sx, sy)` = [`ViewAction::signs`](crate::ViewAction::signs)), both in
/// `0..=r`.
///
/// # Errors
/// [`SymbolError`] for a symbol off the grid's alphabet or outside the view.
#[inline]
pub fn class_entry(pose: &SensorPose, view_radius: u16, action: crate::ViewAction, o: crate::Observation) -> Result<usize, SymbolError> {
    let Some(cell) = o.cell() else {
        return Ok(action.index().wrapping_mul(symbols_per_view(view_radius)));
    };
    // 32-bit arithmetic (one hardware division on a Cortex-M4): every value is below 2^17.
    let (width, height) = (u32::from(pose.grid_width), u32::from(pose.grid_height));
    let cell = u32::from(cell);
    if width == 0 || cell >= width * height {
        return Err(SymbolError::OutsideAlphabet);
    }
    detection_entry(pose, view_radius, action, (cell % width) as u16, (cell / width) as u16)
}

/// [`class_entry`] of a detection in grid cell `(x, y)`, which the caller knows is on the grid.
///
/// The entry is exact whenever `4 · symbols_per_view(view_radius)` fits a `usize` (always on 64-bit
/// targets; on 32-bit ones for every blob a decoder accepts); beyond that it wraps instead of panicking,
/// and a table lookup with it fails.
///
/// # Errors
/// [`SymbolError::OutsideView`] for a cell outside the view.
#[inline]
pub fn detection_entry(pose: &SensorPose, view_radius: u16, action: crate::ViewAction, x: u16, y: u16) -> Result<usize, SymbolError> {
    // Differences of two u16 fit an i32; a negative offset becomes a huge u32 and fails the bound.
    let (dx, dy) = (i32::from(x) - i32::from(pose.cell_x), i32::from(y) - i32::from(pose.cell_y));
    let (sx, sy) = action.signs();
    let (i, j) = ((sx * dx) as u32, (sy * dy) as u32);
    let r = u32::from(view_radius);
    if i > r || j > r {
        return Err(SymbolError::OutsideView);
    }
    let local = (j as usize).wrapping_mul(r as usize + 1).wrapping_add(i as usize + 1);
    Ok(action.index().wrapping_mul(symbols_per_view(view_radius)).wrapping_add(local))
}

/// The observation symbol of entry `entry` (`< 4 · S`) of the classes table, and the view it is for:
/// the inverse of [`class_entry`]. `None` for an entry past the table or for a quadrant cell off the grid
/// (which no observation reaches).
pub fn entry_symbol(pose: &SensorPose, view_radius: u16, entry: usize) -> Option<(crate::ViewAction, crate::Observation)> {
    let per_view = symbols_per_view(view_radius);
    let action = crate::ViewAction::from_index(entry / per_view)?;
    let local = entry % per_view;
    if local == 0 {
        return Some((action, crate::Observation::NULL));
    }
    let side = view_radius as usize + 1;
    let (i, j) = (((local - 1) % side) as i64, ((local - 1) / side) as i64);
    let (sx, sy) = action.signs();
    let x = i64::from(pose.cell_x) + i64::from(sx) * i;
    let y = i64::from(pose.cell_y) + i64::from(sy) * j;
    if x < 0 || y < 0 || x >= i64::from(pose.grid_width) || y >= i64::from(pose.grid_height) {
        return None;
    }
    let cell = u16::try_from(y * i64::from(pose.grid_width) + x).ok()?;
    Some((action, crate::Observation::detected(cell)?))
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
