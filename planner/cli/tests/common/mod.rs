//! What the plan tests share.

use std::path::{Path, PathBuf};

/// Every file of the run but the wall-clock lines of the JSON ones (and what `--executor slurm` keeps in
/// `slurm/`), with paths relative to `out`.
pub fn contents(out: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut files = Vec::new();
    let mut stack = vec![out.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let path = e.path();
            if path.is_dir() {
                if path != out.join("slurm") {
                    stack.push(path);
                }
                continue;
            }
            let mut bytes = std::fs::read(&path).unwrap();
            if path.extension().is_some_and(|x| x == "json") {
                let text = String::from_utf8(bytes).unwrap();
                if path.file_name().is_some_and(|n| n == "plan.json") {
                    bytes = text.lines().filter(|l| !l.contains("\"ms_per_iteration\"") && !l.contains("\"wall_seconds\"")).collect::<Vec<_>>().join("\n").into_bytes();
                } else {
                    // A checkpoint record holds a timing, and its checksum covers it.
                    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
                    if let Some(score) = v.get_mut("score") {
                        score.as_object_mut().unwrap().remove("ms_per_iteration");
                        v.as_object_mut().unwrap().remove("checksum");
                    }
                    bytes = serde_json::to_vec(&v).unwrap();
                }
            }
            files.push((path.strip_prefix(out).unwrap().to_path_buf(), bytes));
        }
    }
    files.sort();
    files
}
