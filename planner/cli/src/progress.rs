//! Progress bars on stderr for the library's [`Progress`] reports.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use planner::progress::{Progress, Quiet};

/// One bar per phase, with ETA, on stderr.
pub struct Bar {
    bar: ProgressBar,
}

impl Bar {
    fn new() -> Bar {
        Bar { bar: ProgressBar::hidden() }
    }
}

impl Progress for Bar {
    fn start(&self, total: u64, message: &str) {
        self.bar.set_draw_target(ProgressDrawTarget::stderr());
        self.bar.set_length(total);
        // `reset`, not only the position: it also takes the bar out of the finished state the last
        // phase's `finish` left it in, without which nothing after the first phase is drawn.
        self.bar.reset();
        self.bar.set_style(
            ProgressStyle::with_template("{msg} [{bar:30}] {human_pos}/{human_len}, {elapsed} elapsed, ETA {eta}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        self.bar.set_message(message.to_string());
    }
    fn set_message(&self, message: &str) {
        self.bar.set_message(message.to_string());
    }
    fn advance(&self, units: u64) {
        self.bar.inc(units);
    }
    fn finish(&self) {
        self.bar.finish_and_clear();
    }
    fn note(&self, line: &str) {
        self.bar.suspend(|| eprintln!("{line}"));
    }
}

/// A bar, or nothing with `--quiet`.
pub fn reporter(quiet: bool) -> Box<dyn Progress> {
    if quiet { Box::new(Quiet) } else { Box::new(Bar::new()) }
}
