//! Replaying golden vectors (`docs/golden-vectors.md`): the host test and
//! the firmware run exactly this, so both compare the same way.

use shared::golden::{GoldenError, GoldenVectors, Outcome};

use crate::{BlobError, Controller};

/// Why a replay could not run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReplayError {
    /// The blob was refused.
    Blob(BlobError),
    /// The vector file was refused.
    Vectors(GoldenError),
}

/// How a replay went.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Replay {
    /// Steps replayed.
    pub steps: u32,
    /// Steps (and the reset) whose output differs from the recorded one.
    pub mismatches: u32,
}

/// Loads `blob`, resets it with the recorded seed and feeds it every
/// recorded reading, counting outputs that differ from the recording.
pub fn replay(blob: &[u8], vectors: &[u8]) -> Result<Replay, ReplayError> {
    let mut c = Controller::from_blob(blob).map_err(ReplayError::Blob)?;
    let v = GoldenVectors::parse(vectors).map_err(ReplayError::Vectors)?;
    let mut r = Replay { steps: 0, mismatches: u32::from(c.reset(v.seed) != v.first_action) };
    for step in v.steps() {
        let same = match (c.step(step.reading), step.outcome) {
            (Ok(s), Outcome::Stepped { observation, action }) => s.observation == observation && s.action == action,
            (Err(_), Outcome::Refused) => true,
            _ => false,
        };
        r.steps = r.steps.saturating_add(1);
        r.mismatches = r.mismatches.saturating_add(u32::from(!same));
    }
    Ok(r)
}
