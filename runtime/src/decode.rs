use core::fmt;

use shared::blob::{symbols_per_view, ControllerBody, CRC, CRC_LEN, HEADER_LEN, HIDDEN, MAGIC, MAX_CLASSES, MAX_NODES, PROBABILITY_ONE, PROBABILITY_ROW_LEN, VERSION};
use shared::ViewAction;

/// A table of the blob body.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Table {
    /// The (view, observation) → class table: per view, the null observation and the quadrant's cells.
    Classes,
    /// The (node, class) → node table.
    Transitions,
    /// The per-node action probabilities.
    Probabilities,
}

/// Why a blob was refused. Byte offsets count from the blob's first byte.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlobError {
    /// Fewer bytes than a header and a CRC.
    TooShort {
        /// Bytes given.
        len: usize,
    },
    /// The first four bytes are not `IMFS`.
    BadMagic {
        /// What they were.
        found: [u8; 4],
    },
    /// A format version this runtime does not read.
    UnknownVersion {
        /// The version found at byte 4.
        found: u16,
    },
    /// The CRC-32 in the last four bytes does not match the content.
    CrcMismatch {
        /// CRC stored in the blob.
        stored: u32,
        /// CRC of the content.
        computed: u32,
    },
    /// The body ends early (the blob was cut, then its CRC recomputed).
    Truncated,
    /// The body is not a well-formed controller body.
    Malformed,
    /// Bytes between the body and the CRC.
    TrailingBytes {
        /// How many.
        count: usize,
        /// Offset of the first.
        offset: usize,
    },
    /// A count is zero or above the format's limit.
    BadCount {
        /// `"node_count"` or `"class_count"`.
        field: &'static str,
        /// The value.
        value: usize,
    },
    /// The pose's `cell_size_mm` is zero.
    ZeroCellSize,
    /// The sensor's cell is not on its grid.
    SensorOffGrid {
        /// `cell_x`.
        x: u16,
        /// `cell_y`.
        y: u16,
        /// `grid_width`.
        width: u16,
        /// `grid_height`.
        height: u16,
    },
    /// A table has the wrong number of bytes.
    TableSize {
        /// Which table.
        table: Table,
        /// Bytes it must have.
        expected: usize,
        /// Bytes it has.
        found: usize,
    },
    /// A class index is not below `class_count`.
    ClassOutOfRange {
        /// Entry in the classes table.
        entry: usize,
        /// Its value.
        value: u8,
    },
    /// A node index is not below `node_count` (`entry` is `None` for the initial node).
    NodeOutOfRange {
        /// Entry in the transitions table, or `None` for `initial_node`.
        entry: Option<usize>,
        /// Its value.
        value: u8,
    },
    /// A node's four probabilities do not sum to 65535.
    ProbabilitiesDoNotSumToOne {
        /// The node.
        node: usize,
        /// Their sum.
        sum: u32,
    },
    /// The blob was made for another scenario than the caller expects.
    WrongScenario {
        /// Fingerprint expected.
        expected: u64,
        /// Fingerprint in the blob.
        found: u64,
    },
    /// The blob belongs to another sensor than the caller expects.
    WrongSensor {
        /// Sensor id expected.
        expected: u32,
        /// Sensor id in the blob.
        found: u32,
    },
}

/// No `source`: every variant says all it knows in its message.
impl core::error::Error for BlobError {}

impl fmt::Display for BlobError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            BlobError::TooShort { len } => write!(f, "blob of {len} bytes is shorter than header and CRC ({} bytes)", HEADER_LEN + CRC_LEN),
            BlobError::BadMagic { found } => write!(f, "bytes 0..4 are {found:02x?}, not the magic \"IMFS\""),
            BlobError::UnknownVersion { found } => write!(f, "bytes 4..6: format version {found}, this runtime reads {VERSION}"),
            BlobError::CrcMismatch { stored, computed } => write!(f, "last 4 bytes: CRC-32 {stored:08x} stored, {computed:08x} computed"),
            BlobError::Truncated => write!(f, "body ends early (byte {HEADER_LEN} on)"),
            BlobError::Malformed => write!(f, "body (byte {HEADER_LEN} on) is not a controller body"),
            BlobError::TrailingBytes { count, offset } => write!(f, "{count} trailing bytes at byte {offset}"),
            BlobError::BadCount { field, value } => write!(f, "{field} is {value}, outside 1..=255"),
            BlobError::ZeroCellSize => write!(f, "pose.cell_size_mm is 0"),
            BlobError::SensorOffGrid { x, y, width, height } => write!(f, "pose: sensor cell ({x}, {y}) is off its {width}x{height} grid"),
            BlobError::TableSize { table, expected, found } => write!(f, "{table:?} table has {found} bytes, expected {expected}"),
            BlobError::ClassOutOfRange { entry, value } => write!(f, "classes[{entry}] = {value} is neither below class_count nor HIDDEN (255)"),
            BlobError::NodeOutOfRange { entry: Some(e), value } => write!(f, "transitions[{e}] = {value} is not below node_count"),
            BlobError::NodeOutOfRange { entry: None, value } => write!(f, "initial_node {value} is not below node_count"),
            BlobError::ProbabilitiesDoNotSumToOne { node, sum } => write!(f, "node {node}: probabilities sum to {sum}, not {PROBABILITY_ONE}"),
            BlobError::WrongScenario { expected, found } => write!(f, "blob is for scenario {found:016x}, expected {expected:016x}"),
            BlobError::WrongSensor { expected, found } => write!(f, "blob is for sensor {found}, expected sensor {expected}"),
        }
    }
}

/// What the caller knows the blob must be for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Expected {
    /// Scenario fingerprint, if known.
    pub scenario_fingerprint: Option<u64>,
    /// Sensor id, if known.
    pub sensor_id: Option<u32>,
}

/// Decodes and fully validates a blob.
pub fn decode(bytes: &[u8]) -> Result<ControllerBody<'_>, BlobError> {
    let len = bytes.len();
    let content_len = len.checked_sub(CRC_LEN).filter(|&c| c >= HEADER_LEN).ok_or(BlobError::TooShort { len })?;
    let (content, crc) = bytes.split_at(content_len);
    let magic: [u8; 4] = content.get(..4).and_then(|m| m.try_into().ok()).ok_or(BlobError::TooShort { len })?;
    if magic != MAGIC {
        return Err(BlobError::BadMagic { found: magic });
    }
    let version = content.get(4..6).and_then(|v| v.try_into().ok()).map(u16::from_le_bytes).ok_or(BlobError::TooShort { len })?;
    if version != VERSION {
        return Err(BlobError::UnknownVersion { found: version });
    }
    let stored = crc.try_into().map(u32::from_le_bytes).map_err(|_| BlobError::TooShort { len })?;
    let computed = CRC.checksum(content);
    if stored != computed {
        return Err(BlobError::CrcMismatch { stored, computed });
    }
    let body_bytes = content.get(HEADER_LEN..).ok_or(BlobError::TooShort { len })?;
    let (body, rest) = postcard::take_from_bytes::<ControllerBody<'_>>(body_bytes).map_err(|e| match e {
        postcard::Error::DeserializeUnexpectedEnd => BlobError::Truncated,
        _ => BlobError::Malformed,
    })?;
    if !rest.is_empty() {
        return Err(BlobError::TrailingBytes { count: rest.len(), offset: content_len.saturating_sub(rest.len()) });
    }
    validate(&body)?;
    Ok(body)
}

/// Decodes, validates, and checks the blob is the one the caller expects.
pub fn decode_expected(bytes: &[u8], expected: Expected) -> Result<ControllerBody<'_>, BlobError> {
    let body = decode(bytes)?;
    if let Some(e) = expected.scenario_fingerprint {
        if e != body.scenario_fingerprint {
            return Err(BlobError::WrongScenario { expected: e, found: body.scenario_fingerprint });
        }
    }
    if let Some(e) = expected.sensor_id {
        if e != body.sensor_id {
            return Err(BlobError::WrongSensor { expected: e, found: body.sensor_id });
        }
    }
    Ok(body)
}

fn validate(b: &ControllerBody<'_>) -> Result<(), BlobError> {
    let nodes = b.node_count as usize;
    let classes = b.class_count as usize;
    if nodes == 0 || nodes > MAX_NODES {
        return Err(BlobError::BadCount { field: "node_count", value: nodes });
    }
    if classes == 0 || classes > MAX_CLASSES {
        return Err(BlobError::BadCount { field: "class_count", value: classes });
    }
    let p = &b.pose;
    if p.cell_size_mm == 0 {
        return Err(BlobError::ZeroCellSize);
    }
    if p.cell_x >= p.grid_width || p.cell_y >= p.grid_height {
        return Err(BlobError::SensorOffGrid { x: p.cell_x, y: p.cell_y, width: p.grid_width, height: p.grid_height });
    }
    let sizes = [
        (Table::Classes, b.classes.len(), symbols_per_view(b.view_radius).saturating_mul(ViewAction::COUNT)),
        (Table::Transitions, b.transitions.len(), nodes.saturating_mul(classes)),
        (Table::Probabilities, b.probabilities.len(), nodes.saturating_mul(PROBABILITY_ROW_LEN)),
    ];
    for (table, found, expected) in sizes {
        if found != expected {
            return Err(BlobError::TableSize { table, expected, found });
        }
    }
    if b.initial_node as usize >= nodes {
        return Err(BlobError::NodeOutOfRange { entry: None, value: b.initial_node });
    }
    if let Some((entry, &value)) = b.classes.iter().enumerate().find(|(_, &c)| c != HIDDEN && c as usize >= classes) {
        return Err(BlobError::ClassOutOfRange { entry, value });
    }
    if let Some((entry, &value)) = b.transitions.iter().enumerate().find(|(_, &n)| n as usize >= nodes) {
        return Err(BlobError::NodeOutOfRange { entry: Some(entry), value });
    }
    for (node, row) in b.probabilities.chunks_exact(PROBABILITY_ROW_LEN).enumerate() {
        let sum: u32 = row.chunks_exact(2).map(|c| u32::from(u16::from_le_bytes([c.first().copied().unwrap_or(0), c.get(1).copied().unwrap_or(0)]))).sum();
        if sum != u32::from(PROBABILITY_ONE) {
            return Err(BlobError::ProbabilitiesDoNotSumToOne { node, sum });
        }
    }
    Ok(())
}
