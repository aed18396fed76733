//! How long-running work reports progress: the library counts, the caller
//! draws (the `imas2` CLI with a progress bar on stderr).

/// A receiver of progress, shared by the worker threads of one job.
///
/// A job is a sequence of phases: [`start`](Self::start), any number of
/// [`set_message`](Self::set_message) and [`advance`](Self::advance), then
/// [`finish`](Self::finish). The units are policy-gradient iterations, or
/// episodes for an evaluation.
pub trait Progress: Sync {
    /// A new phase of `total` units, labelled `message`.
    fn start(&self, total: u64, message: &str);
    /// A new label for the current phase.
    fn set_message(&self, message: &str);
    /// `units` more units done.
    fn advance(&self, units: u64);
    /// The phase is over.
    fn finish(&self);
    /// Something the user should hear of while the job goes on (a failed task submitted again), one line.
    fn note(&self, line: &str);
}

/// Reports nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct Quiet;

impl Progress for Quiet {
    fn start(&self, _: u64, _: &str) {}
    fn set_message(&self, _: &str) {}
    fn advance(&self, _: u64) {}
    fn finish(&self) {}
    fn note(&self, _: &str) {}
}
