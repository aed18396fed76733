//! One writer at a time: the exclusive `flock` a writer holds on the run directory (or the episode
//! log), released when its file is closed or the process ends however it ends, and who holds it when a
//! second writer is refused.
//!
//! Not for: waiting on a lock (a second writer is refused at once) or locks between threads.

use std::format;
use std::path::Path;
use std::string::String;
use std::vec::Vec;

use super::host::escape_control;
use super::{RunDir, RunDirError};

/// Who holds the `flock` lock of the file or directory `path`, from `/proc/locks` and the holder's
/// command line (`process 1234 (imas2 plan …)`), or `another process` where the system does not say.
pub fn lock_holder(path: &Path) -> String {
    use std::os::unix::fs::MetadataExt;
    let Ok(meta) = std::fs::metadata(path) else { return "another process".into() };
    let (inode, dev) = (meta.ino(), meta.dev());
    // Device numbers in /proc/locks are `major:minor` in hex.
    let (major, minor) = (((dev >> 8) & 0xfff) | ((dev >> 32) & !0xfff), (dev & 0xff) | ((dev >> 12) & !0xff));
    let wanted = format!("{major:02x}:{minor:02x}:{inode}");
    let pid = std::fs::read_to_string("/proc/locks").ok().and_then(|locks| {
        locks.lines().find_map(|line| {
            let fields: Vec<&str> = line.split_whitespace().collect();
            let at = fields.iter().position(|f| *f == "FLOCK")?;
            (fields.get(at + 4) == Some(&wanted.as_str())).then(|| fields.get(at + 3)?.parse::<u32>().ok()).flatten()
        })
    });
    match pid {
        Some(pid) => {
            let command = std::fs::read(format!("/proc/{pid}/cmdline")).map(|c| c.split(|b| *b == 0).filter(|a| !a.is_empty()).map(|a| String::from_utf8_lossy(a).into_owned()).collect::<Vec<_>>().join(" ")).unwrap_or_default();
            if command.is_empty() {
                format!("process {pid}")
            } else {
                format!("process {pid} ({})", escape_control(&command))
            }
        }
        None => "another process".into(),
    }
}

/// Takes the exclusive `flock` lock of `file` (opened on `path`) without waiting: refused, naming the
/// holder, while another process holds it. The system releases it when the file is closed or the
/// process ends, however it ends.
pub fn lock_exclusively(file: &std::fs::File, path: &Path) -> Result<(), RunDirError> {
    match file.try_lock() {
        Ok(()) => Ok(()),
        Err(std::fs::TryLockError::WouldBlock) => Err(RunDirError::Locked { path: path.to_path_buf(), holder: lock_holder(path) }),
        Err(std::fs::TryLockError::Error(error)) => Err(RunDirError::Io { path: path.to_path_buf(), error }),
    }
}

/// The lock a writer of a run directory holds ([`RunDir::lock`]); dropping it releases it.
#[derive(Debug)]
pub struct RunLock {
    _dir: std::fs::File,
}

impl RunDir {
    /// The lock of a writer of the directory (an exclusive `flock` on the directory itself): refused,
    /// naming the holder, while another plan, distill, simulation or report writes to it. Released
    /// when dropped or when the process ends, however it ends.
    pub fn lock(&self) -> Result<RunLock, RunDirError> {
        let dir = std::fs::File::open(&self.root).map_err(|source| match source.kind() {
            std::io::ErrorKind::NotFound => RunDirError::Missing { path: self.root.clone(), hint: Some("run `imas2 plan` first") },
            _ => RunDirError::Io { path: self.root.clone(), error: source },
        })?;
        lock_exclusively(&dir, &self.root)?;
        Ok(RunLock { _dir: dir })
    }
}
