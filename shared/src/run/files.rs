//! One file of a run directory read or written whole: reads refused past a size limit or off a regular
//! file before they start, writes that are atomic (written beside the final name, then renamed), JSON
//! artefacts, and the checked postcard of the binary ones.
//!
//! Not for: which file is which (`run`'s paths) or whether a file is the one its stage wrote (`manifest`).

use std::format;
use std::path::Path;
use std::string::{String, ToString};
use std::vec::Vec;

use serde::de::DeserializeOwned;
use serde::Serialize;

use super::{RunDir, RunDirError};

impl RunDir {
    /// Reads and parses a JSON artefact; `hint` says which command writes it.
    pub fn read_json<T: DeserializeOwned>(&self, path: &Path, hint: &'static str) -> Result<T, RunDirError> {
        let bytes = read(path, Some(hint))?;
        serde_json::from_slice(&bytes).map_err(|e| RunDirError::Malformed { path: path.to_path_buf(), message: e.to_string() })
    }

    /// [`read_json`](Self::read_json), or `None` when the file is not there.
    pub fn read_json_if_present<T: DeserializeOwned>(&self, path: &Path) -> Result<Option<T>, RunDirError> {
        match self.read_json(path, "") {
            Err(RunDirError::Missing { .. }) => Ok(None),
            other => other.map(Some),
        }
    }

    /// Serialises `value` as pretty JSON into `path`, atomically.
    pub fn write_json<T: Serialize>(&self, path: &Path, value: &T) -> Result<(), RunDirError> {
        let text = serde_json::to_string_pretty(value).map_err(|e| RunDirError::Malformed { path: path.to_path_buf(), message: e.to_string() })?;
        write_atomically(path, text.as_bytes())
    }
}

/// Largest file [`read`] accepts.
pub const MAX_FILE_LEN: u64 = 256 << 20;
/// Largest controller blob [`read_blob`] accepts (a blob of the format's
/// largest tables on a 200 × 200 grid is about 160 KB).
pub const MAX_BLOB_LEN: u64 = 1 << 20;

/// Reads a whole file of at most [`MAX_FILE_LEN`] bytes; a missing one is
/// [`RunDirError::Missing`], and anything but a regular file (a FIFO, a
/// device) is refused before reading, so a read never blocks or exhausts
/// memory.
pub fn read(path: &Path, hint: Option<&'static str>) -> Result<Vec<u8>, RunDirError> {
    read_limited(path, MAX_FILE_LEN, hint)
}

/// A controller blob: [`read`] with the limit [`MAX_BLOB_LEN`].
pub fn read_blob(path: &Path, hint: Option<&'static str>) -> Result<Vec<u8>, RunDirError> {
    read_limited(path, MAX_BLOB_LEN, hint)
}

/// [`read`] with a limit of `limit` bytes.
pub fn read_limited(path: &Path, limit: u64, hint: Option<&'static str>) -> Result<Vec<u8>, RunDirError> {
    use std::io::Read;
    let io = |source: std::io::Error| match source.kind() {
        std::io::ErrorKind::NotFound => RunDirError::Missing { path: path.to_path_buf(), hint },
        _ => RunDirError::Io { path: path.to_path_buf(), error: source },
    };
    let meta = std::fs::metadata(path).map_err(io)?;
    if !meta.is_file() {
        return Err(RunDirError::Malformed { path: path.to_path_buf(), message: "not a regular file".into() });
    }
    let too_long = || RunDirError::Malformed { path: path.to_path_buf(), message: format!("longer than {limit} bytes") };
    if meta.len() > limit {
        return Err(too_long());
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    std::fs::File::open(path).and_then(|f| f.take(limit + 1).read_to_end(&mut bytes)).map_err(io)?;
    if bytes.len() as u64 > limit {
        return Err(too_long());
    }
    Ok(bytes)
}

/// `value` as the run directory's binary files hold it: postcard, then the
/// CRC-32 of those bytes, little-endian (`planner::training::episodes::Pool`, a halving
/// slice's result).
///
/// # Panics
/// If `value` does not serialise (every type written this way does).
pub fn to_checked_postcard<T: Serialize>(value: &T) -> Vec<u8> {
    let mut bytes = postcard::to_allocvec(value).expect("the run directory's binary types serialise");
    let sum = crate::blob::CRC.checksum(&bytes);
    bytes.extend_from_slice(&sum.to_le_bytes());
    bytes
}

/// The value of [`to_checked_postcard`]'s bytes, or what is wrong with them.
pub fn from_checked_postcard<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    let (body, sum) = bytes.split_at_checked(bytes.len().wrapping_sub(4)).ok_or("shorter than its checksum")?;
    if crate::blob::CRC.checksum(body).to_le_bytes() != sum {
        return Err("its checksum does not match its contents".into());
    }
    postcard::from_bytes(body).map_err(|e| format!("not what it should hold: {e}"))
}

/// Writes `bytes` to `path` through `path.partial` in the same directory,
/// creating the directory first.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), RunDirError> {
    fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunDirError + '_ {
        move |error| RunDirError::Io { path: path.to_path_buf(), error }
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let tmp = path.with_extension("partial");
    if let Err(e) = std::fs::write(&tmp, bytes) {
        // A full disk leaves a partial file behind: remove it, so nothing half-written stays.
        let _ = std::fs::remove_file(&tmp);
        return Err(io(&tmp)(e));
    }
    std::fs::rename(&tmp, path).map_err(io(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fifos_devices_and_long_files_are_refused_before_reading() {
        let dir = std::env::temp_dir().join(format!("imas2-read-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fifo = dir.join("sensor-4.fsc");
        assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
        assert!(read_blob(&fifo, None).unwrap_err().to_string().contains("not a regular file"));
        assert!(read_blob(Path::new("/dev/zero"), None).unwrap_err().to_string().contains("not a regular file"));
        let long = dir.join("long.fsc");
        std::fs::write(&long, std::vec![0u8; MAX_BLOB_LEN as usize + 1]).unwrap();
        assert!(read_blob(&long, None).unwrap_err().to_string().contains("longer than 1048576 bytes"));
        assert_eq!(read(&long, None).unwrap().len(), MAX_BLOB_LEN as usize + 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
