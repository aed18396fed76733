//! Messages between the simulator host and its sensor-node processes, as
//! plain `repr(C)` payloads for iceoryx2's zero-copy shared memory.
//!
//! Lockstep protocol, per node: the host sends a [`NodeRequest`] (`RESET` at
//! the start of an episode, then one `STEP` per time step, `QUIT` at the end)
//! and waits for the node's [`NodeResponse`] with the same episode and step
//! numbers. A node announces itself with `READY` once its blob has loaded.

use iceoryx2::prelude::ZeroCopySend;

/// From the host to one node.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("imas2::NodeRequest")]
pub struct NodeRequest {
    /// [`NodeRequest::RESET`], [`NodeRequest::STEP`] or [`NodeRequest::QUIT`].
    pub kind: u32,
    /// Episode number.
    pub episode: u32,
    /// Step number within the episode (the reading of step `t` is sent with `step = t`).
    pub step: u32,
    /// Controller seed (`RESET` only).
    pub seed: u32,
    /// Reading: 1 if the target was detected.
    pub detected: u32,
    /// Reading: range, mm.
    pub range_mm: u32,
    /// Reading: bearing, mrad.
    pub bearing_mrad: i32,
}

impl NodeRequest {
    /// Start an episode.
    pub const RESET: u32 = RequestKind::Reset as u32;
    /// A reading for the current view.
    pub const STEP: u32 = RequestKind::Step as u32;
    /// Exit.
    pub const QUIT: u32 = RequestKind::Quit as u32;

    /// The request's kind, or `None` for a number no host sends.
    pub fn kind(&self) -> Option<RequestKind> {
        [RequestKind::Reset, RequestKind::Step, RequestKind::Quit].into_iter().find(|k| *k as u32 == self.kind)
    }
}

/// What a [`NodeRequest`] asks (its `kind` field holds the number).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum RequestKind {
    /// Start an episode with the request's seed.
    Reset = 0,
    /// A reading for the current view.
    Step = 1,
    /// Exit.
    Quit = 2,
}

/// From one node to the host.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("imas2::NodeResponse")]
pub struct NodeResponse {
    /// Index of the node.
    pub node: u32,
    /// [`NodeResponse::READY`], [`NodeResponse::ACTION`] or [`NodeResponse::ERROR`].
    pub kind: u32,
    /// Episode the answer belongs to.
    pub episode: u32,
    /// Step it answers (`u32::MAX` for the reset).
    pub step: u32,
    /// Observation symbol of the reading (`STEP` answers).
    pub observation: u32,
    /// Next view, `0..4`.
    pub action: u32,
}

impl NodeResponse {
    /// The node's blob loaded; it waits for requests.
    pub const READY: u32 = ResponseKind::Ready as u32;
    /// An observation and the next view.
    pub const ACTION: u32 = ResponseKind::Action as u32;
    /// The reading was refused.
    pub const ERROR: u32 = ResponseKind::Error as u32;

    /// The answer's kind, or `None` for a number no node sends.
    pub fn kind(&self) -> Option<ResponseKind> {
        [ResponseKind::Ready, ResponseKind::Action, ResponseKind::Error].into_iter().find(|k| *k as u32 == self.kind)
    }
}

/// What a [`NodeResponse`] says (its `kind` field holds the number).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum ResponseKind {
    /// The node's blob loaded; it waits for requests.
    Ready = 0,
    /// An observation and the next view.
    Action = 1,
    /// The reading was refused.
    Error = 2,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_decode_and_unknown_numbers_are_none() {
        let q = |kind| NodeRequest { kind, episode: 0, step: 0, seed: 0, detected: 0, range_mm: 0, bearing_mrad: 0 };
        assert_eq!([0, 1, 2, 3].map(|k| q(k).kind()), [Some(RequestKind::Reset), Some(RequestKind::Step), Some(RequestKind::Quit), None]);
        let r = |kind| NodeResponse { node: 0, kind, episode: 0, step: 0, observation: 0, action: 0 };
        assert_eq!([0, 1, 2, u32::MAX].map(|k| r(k).kind()), [Some(ResponseKind::Ready), Some(ResponseKind::Action), Some(ResponseKind::Error), None]);
    }
}
