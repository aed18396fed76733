//! `manifest.json`: the SHA-256 of every artefact a later stage reads, recorded by the stage that
//! wrote it, and the reads that check a file against it before trusting it.
//!
//! Not for: `plan.json`, whose wall-clock fields change from run to run (`artefacts` checks it for
//! consistency instead).

use std::collections::BTreeMap;
use std::format;
use std::path::{Path, PathBuf};
use std::string::{String, ToString};
use std::vec::Vec;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use super::files::{read, read_blob};
use super::host::escape_control;
use super::{RunDir, RunDirError, MANIFEST};

/// `manifest.json`: the SHA-256 of every artefact a later stage reads, recorded by the stage that wrote
/// it (plan: `config.json`, `scenario.toml`, `policies/`, the curves; distill: `blobs/`,
/// `fidelity.json`; run: `simulation.json`, `episodes.jsonl`). `plan.json`, whose wall-clock fields
/// change from run to run, is checked by its consistency instead ([`RunDir::read_plan_head`]).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// `imas2-manifest/1`.
    pub format: String,
    /// Relative path (`/`-separated) → SHA-256, lower-case hex.
    pub sha256: BTreeMap<String, String>,
}

/// The format [`Manifest`] writes and reads.
pub const MANIFEST_FORMAT: &str = "imas2-manifest/1";

/// The SHA-256 of `bytes`, lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

impl RunDir {
    /// `manifest.json`: the digests of the directory's artefacts.
    pub fn manifest_json(&self) -> PathBuf {
        self.root.join(MANIFEST)
    }

    /// The manifest; [`RunDirError::Missing`] when the directory has none.
    pub fn read_manifest(&self) -> Result<Manifest, RunDirError> {
        let path = self.manifest_json();
        let manifest: Manifest = self.read_json(&path, "written by imas2 plan; a directory planned by an older version must be planned again")?;
        if manifest.format != MANIFEST_FORMAT {
            return Err(RunDirError::Malformed { path, message: format!("format: '{}', expected '{MANIFEST_FORMAT}'", escape_control(&manifest.format)) });
        }
        Ok(manifest)
    }

    /// `path` relative to the directory, `/`-separated, as the manifest names it.
    fn relative(&self, path: &Path) -> Result<String, RunDirError> {
        let rel = path.strip_prefix(&self.root).map_err(|_| RunDirError::Malformed { path: path.to_path_buf(), message: format!("not inside the run directory {}", self.root.display()) })?;
        Ok(rel.components().map(|c| c.as_os_str().to_string_lossy().into_owned()).collect::<Vec<_>>().join("/"))
    }

    /// Records the digests of the files `paths` (inside the directory, already written) in the
    /// manifest, keeping what it records of other files.
    pub fn record(&self, paths: &[PathBuf]) -> Result<(), RunDirError> {
        let mut manifest = match self.read_manifest() {
            Ok(m) => m,
            Err(RunDirError::Missing { .. }) => Manifest { format: MANIFEST_FORMAT.into(), sha256: BTreeMap::new() },
            Err(e) => return Err(e),
        };
        for path in paths {
            let bytes = read(path, None)?;
            manifest.sha256.insert(self.relative(path)?, sha256_hex(&bytes));
        }
        self.write_json(&self.manifest_json(), &manifest)
    }

    /// Checks `bytes`, read from `path`, against the digest the manifest records for it.
    pub fn verify(&self, path: &Path, bytes: &[u8]) -> Result<(), RunDirError> {
        let manifest = self.read_manifest()?;
        let expected = manifest.sha256.get(&self.relative(path)?).ok_or_else(|| RunDirError::Unrecorded { path: path.to_path_buf() })?;
        let actual = sha256_hex(bytes);
        if actual != *expected {
            return Err(RunDirError::Tampered { path: path.to_path_buf(), expected: escape_control(expected), actual });
        }
        Ok(())
    }

    /// Reads an artefact ([`read`]) and checks it against its recorded digest.
    pub fn read_recorded(&self, path: &Path, hint: &'static str) -> Result<Vec<u8>, RunDirError> {
        let bytes = read(path, Some(hint))?;
        self.verify(path, &bytes)?;
        Ok(bytes)
    }

    /// [`read_json`](Self::read_json) of an artefact checked against its recorded digest.
    pub fn read_recorded_json<T: DeserializeOwned>(&self, path: &Path, hint: &'static str) -> Result<T, RunDirError> {
        let bytes = self.read_recorded(path, hint)?;
        serde_json::from_slice(&bytes).map_err(|e| RunDirError::Malformed { path: path.to_path_buf(), message: e.to_string() })
    }

    /// A selected sensor's blob ([`read_blob`]), checked against its recorded digest.
    pub fn read_recorded_blob(&self, sensor: u32) -> Result<Vec<u8>, RunDirError> {
        let path = self.blob(sensor);
        let bytes = read_blob(&path, Some("run `imas2 distill` first"))?;
        self.verify(&path, &bytes)?;
        Ok(bytes)
    }
}
