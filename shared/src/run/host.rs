//! What a stage asks of the machine it runs on: the memory it may still allocate, whether its
//! standard output was closed, and text made safe to print on its terminal.
//!
//! Not for: anything of the run directory itself.

use std::path::Path;
use std::string::{String, ToString};
use std::vec::Vec;

/// `text` with every control character written as an escape (`\u{1b}`), so that a name from a file
/// cannot move the cursor, ring the bell or retitle the terminal it is printed on.
pub fn escape_control(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// `text` for a terminal: [`escape_control`] but for line feed and tab, which keep a message's lines.
pub fn escape_terminal(text: &str) -> String {
    text.split('\n').map(|line| line.split('\t').map(escape_control).collect::<Vec<_>>().join("\t")).collect::<Vec<_>>().join("\n")
}

/// The memory this process may still allocate, bytes, or `None` where the system does not say: the
/// least of the machine's `MemAvailable` (/proc/meminfo), what the process's address-space limit
/// (`ulimit -v`, /proc/self/limits) leaves beside what it maps already, and what its cgroup's
/// `memory.max` leaves beside `memory.current`.
pub fn available_memory() -> Option<u64> {
    let kib_field = |text: &str, key: &str| -> Option<u64> { text.lines().find(|l| l.starts_with(key))?.split_whitespace().nth(1)?.parse::<u64>().ok()?.checked_mul(1024) };
    let machine = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| kib_field(&t, "MemAvailable:"));
    let address_space = std::fs::read_to_string("/proc/self/limits").ok().and_then(|limits| {
        let soft: u64 = limits.lines().find(|l| l.starts_with("Max address space"))?.split_whitespace().nth(3)?.parse().ok()?;
        let mapped = std::fs::read_to_string("/proc/self/status").ok().and_then(|t| kib_field(&t, "VmSize:")).unwrap_or(0);
        Some(soft.saturating_sub(mapped))
    });
    let cgroup = (|| {
        let max: u64 = std::fs::read_to_string("/sys/fs/cgroup/memory.max").ok()?.trim().parse().ok()?;
        let current: u64 = std::fs::read_to_string("/sys/fs/cgroup/memory.current").ok()?.trim().parse().ok()?;
        Some(max.saturating_sub(current))
    })();
    [machine, address_space, cgroup].into_iter().flatten().min()
}

/// Whether this process was started with its standard output closed. The standard library opens
/// `/dev/null` read-write on a closed descriptor 1 before `main`, so the sign is a `/dev/null` open for
/// reading and writing, which a shell's `> /dev/null` (write-only) never gives; Linux only (`/proc`).
pub fn stdout_was_closed() -> bool {
    let is_null = std::fs::read_link("/proc/self/fd/1").is_ok_and(|p| p == Path::new("/dev/null"));
    let read_write = std::fs::read_to_string("/proc/self/fdinfo/1")
        .ok()
        .and_then(|info| info.lines().find_map(|l| l.strip_prefix("flags:").map(|f| f.trim().to_string())))
        .and_then(|f| u32::from_str_radix(&f, 8).ok())
        .is_some_and(|flags| flags & 3 == 2);
    is_null && read_write
}
