use micromath::F32Ext;
use nalgebra::{Matrix2, Vector2};
use shared::blob::{class_entry, detection_entry, ControllerBody, Reading, SymbolError, HIDDEN, PROBABILITY_ROW_LEN};
use shared::{Observation, ViewAction};

use crate::decode::{decode_expected, BlobError, Expected};
use crate::prng::XorShift32;

/// What one step produced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Step {
    /// The observation symbol the reading was turned into.
    pub observation: Observation,
    /// The view to take next.
    pub action: ViewAction,
}

/// Why a step was refused; the controller's state is then unchanged.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepError {
    /// The reading points outside the grid.
    ReadingOffGrid,
    /// An observation symbol outside the alphabet.
    ObservationOutOfRange {
        /// The symbol given.
        observation: u16,
    },
    /// An observation of a cell outside the view just taken, or of a cell of its quadrant that line of
    /// sight hides ([`HIDDEN`]): the model gives it probability zero.
    OutsideView {
        /// The symbol given, or the one the reading was turned into.
        observation: u16,
        /// The view taken.
        action: ViewAction,
    },
    /// A table lookup failed. Cannot happen for a validated blob; reported instead of trusted.
    Corrupt,
}

/// A finite-state controller running from a borrowed, validated blob.
///
/// Invariant: `node < node_count` and every table index it forms is in range;
/// RAM use is this struct (a few dozen bytes) — the tables stay in the blob.
#[derive(Clone, Debug)]
pub struct Controller<'a> {
    body: ControllerBody<'a>,
    node: u8,
    action: ViewAction,
    rng: XorShift32,
}

impl<'a> Controller<'a> {
    /// Decodes and validates `blob`; the controller is reset with seed 0.
    pub fn from_blob(blob: &'a [u8]) -> Result<Self, BlobError> {
        Self::from_blob_expecting(blob, Expected::default())
    }

    /// As [`from_blob`](Self::from_blob), refusing a blob for another scenario or sensor.
    pub fn from_blob_expecting(blob: &'a [u8], expected: Expected) -> Result<Self, BlobError> {
        let body = decode_expected(blob, expected)?;
        let mut c = Controller { body, node: body.initial_node, action: ViewAction::NW, rng: XorShift32::new(0) };
        c.reset(0);
        Ok(c)
    }

    /// The decoded body.
    pub fn body(&self) -> &ControllerBody<'a> {
        &self.body
    }

    /// The current node.
    pub fn node(&self) -> u8 {
        self.node
    }

    /// Starts an episode: back to the initial node, a new action stream from
    /// `seed`. Returns the first view to take.
    pub fn reset(&mut self, seed: u32) -> ViewAction {
        self.node = self.body.initial_node;
        self.rng = XorShift32::new(seed);
        self.action = self.draw(self.node).unwrap_or(ViewAction::NW);
        self.action
    }

    /// The view the controller last chose.
    pub fn current_action(&self) -> ViewAction {
        self.action
    }

    /// Feeds the reading taken with the current view; returns its symbol and the next view.
    pub fn step(&mut self, reading: Reading) -> Result<Step, StepError> {
        let Some((x, y)) = self.reading_cell(reading)? else {
            return self.observe(Observation::NULL);
        };
        let observation = self.symbol(x, y)?;
        let entry = detection_entry(&self.body.pose, self.body.view_radius, self.action, x, y)
            .map_err(|_| StepError::OutsideView { observation: observation.0, action: self.action })?;
        self.advance(entry, observation)
    }

    /// Feeds an observation symbol directly (hosts that already have symbols).
    pub fn observe(&mut self, observation: Observation) -> Result<Step, StepError> {
        let b = &self.body;
        let entry = class_entry(&b.pose, b.view_radius, self.action, observation).map_err(|e| match e {
            SymbolError::OutsideAlphabet => StepError::ObservationOutOfRange { observation: observation.0 },
            SymbolError::OutsideView => StepError::OutsideView { observation: observation.0, action: self.action },
        })?;
        self.advance(entry, observation)
    }

    /// Moves on the class of class-table entry `entry` and draws the next view.
    fn advance(&mut self, entry: usize, observation: Observation) -> Result<Step, StepError> {
        let b = &self.body;
        let class = b.classes.get(entry).copied().ok_or(StepError::Corrupt)?;
        if class == HIDDEN {
            return Err(StepError::OutsideView { observation: observation.0, action: self.action });
        }
        let t = (self.node as usize).checked_mul(b.class_count as usize).and_then(|x| x.checked_add(class as usize));
        let next = t.and_then(|e| b.transitions.get(e)).copied().ok_or(StepError::Corrupt)?;
        let action = self.draw(next).ok_or(StepError::Corrupt)?;
        self.node = next;
        self.action = action;
        Ok(Step { observation, action })
    }

    /// The observation symbol of a reading: the grid cell the reading points
    /// at, from the sensor's pose, or null.
    pub fn observation(&self, reading: Reading) -> Result<Observation, StepError> {
        match self.reading_cell(reading)? {
            None => Ok(Observation::NULL),
            Some((x, y)) => self.symbol(x, y),
        }
    }

    /// `1 + y · grid_width + x` for a cell on the grid (so below `2^32`).
    fn symbol(&self, x: u16, y: u16) -> Result<Observation, StepError> {
        let index = u32::from(y).wrapping_mul(u32::from(self.body.pose.grid_width)).wrapping_add(u32::from(x)).wrapping_add(1);
        u16::try_from(index).map(Observation).map_err(|_| StepError::ReadingOffGrid)
    }

    /// The grid cell a reading points at (`None` for nothing detected).
    fn reading_cell(&self, reading: Reading) -> Result<Option<(u16, u16)>, StepError> {
        if !reading.detected {
            return Ok(None);
        }
        let p = &self.body.pose;
        // Integer sum first: the same angle on every target.
        let mrad = p.heading_mrad.saturating_add(reading.bearing_mrad);
        let angle = mrad as f32 * 0.001;
        let (s, c) = (F32Ext::sin(angle), F32Ext::cos(angle));
        // A 2×2 f32 product: floating point, so nothing can overflow or panic.
        #[allow(clippy::arithmetic_side_effects)]
        let v = Matrix2::new(c, -s, s, c) * Vector2::new(reading.range_mm as f32, 0.0);
        let cell = p.cell_size_mm as f32;
        let dx = F32Ext::round(v.x / cell);
        let dy_north = F32Ext::round(v.y / cell);
        // |dx|, |dy| beyond the grid mean off-grid; the range check keeps the casts exact.
        let limit = 65_536.0;
        if !(dx.abs() < limit && dy_north.abs() < limit) {
            return Err(StepError::ReadingOffGrid);
        }
        let x = i32::from(p.cell_x).checked_add(dx as i32).ok_or(StepError::ReadingOffGrid)?;
        let y = i32::from(p.cell_y).checked_sub(dy_north as i32).ok_or(StepError::ReadingOffGrid)?;
        if x < 0 || y < 0 || x >= i32::from(p.grid_width) || y >= i32::from(p.grid_height) {
            return Err(StepError::ReadingOffGrid);
        }
        Ok(Some((x as u16, y as u16)))
    }

    /// Draws an action from `node`'s distribution.
    fn draw(&mut self, node: u8) -> Option<ViewAction> {
        let start = (node as usize).checked_mul(PROBABILITY_ROW_LEN)?;
        let row: &[u8; PROBABILITY_ROW_LEN] = self.body.probabilities.get(start..start.checked_add(PROBABILITY_ROW_LEN)?)?.try_into().ok()?;
        let r = u32::from(self.rng.next_unit());
        // One u16 below 65536 per view: the running sum cannot overflow a u32.
        let mut cumulative = 0u32;
        let mut last = ViewAction::NW;
        for (a, p) in ViewAction::ALL.into_iter().zip(row.as_chunks::<2>().0) {
            let p = u32::from(u16::from_le_bytes(*p));
            if p == 0 {
                continue;
            }
            cumulative = cumulative.wrapping_add(p);
            last = a;
            if r < cumulative {
                return Some(a);
            }
        }
        Some(last)
    }
}
