//! map_server's YAML file: where the image is and how to read it.
//!
//! The keys are ROS 2 map_server's (nav2): `image` (a path, relative to the YAML file's folder unless
//! absolute), `resolution` (metres per pixel), `origin` (`[x, y, yaw]`: the map-frame pose of the
//! image's lower-left pixel), `negate` (0 or 1, or a boolean), `occupied_thresh`, `free_thresh` and the
//! optional `mode` (`trinary`, the default, `scale` or `raw`). Other keys are ignored, as map_server
//! ignores them.

use std::path::{Path, PathBuf};

use yaml_rust2::{Yaml, YamlLoader};

use crate::ImportError;

/// Largest YAML file read: map files are a few lines.
pub const MAX_YAML_BYTES: u64 = 1 << 20;

/// How pixel values become occupancy values (map_server's `mode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Occupied, free or unknown by the two thresholds.
    Trinary,
    /// As trinary, values between the thresholds scaled to 1..=99, and a pixel not fully opaque unknown.
    Scale,
    /// The pixel's value itself, in percent; outside 0..=100 unknown.
    Raw,
}

/// A map's metadata, checked.
#[derive(Clone, Debug, PartialEq)]
pub struct MapMeta {
    /// The YAML file.
    pub yaml: PathBuf,
    /// The image file, resolved against the YAML file's folder.
    pub image: PathBuf,
    /// Metres per pixel, `> 0`.
    pub resolution: f64,
    /// Map-frame coordinates (metres) of the lower-left corner of the image's lower-left pixel.
    pub origin: [f64; 2],
    /// Whether dark pixels are free.
    pub negate: bool,
    /// Above this occupancy a pixel is occupied.
    pub occupied_thresh: f64,
    /// Below this occupancy a pixel is free.
    pub free_thresh: f64,
    /// The mode.
    pub mode: Mode,
}

/// Reads a whole file of at most `limit` bytes.
pub(crate) fn read_file(path: &Path, limit: u64) -> Result<Vec<u8>, ImportError> {
    use std::io::Read;
    let io = |source| ImportError::Read { path: path.to_path_buf(), source };
    let meta = std::fs::metadata(path).map_err(io)?;
    if !meta.is_file() {
        return Err(ImportError::Image { path: path.to_path_buf(), why: "not a regular file".into() });
    }
    let mut bytes = Vec::new();
    std::fs::File::open(path).and_then(|f| f.take(limit + 1).read_to_end(&mut bytes)).map_err(io)?;
    if bytes.len() as u64 > limit {
        return Err(ImportError::Image { path: path.to_path_buf(), why: format!("longer than {limit} bytes") });
    }
    Ok(bytes)
}

impl MapMeta {
    /// Reads and checks `yaml`.
    ///
    /// # Errors
    /// [`ImportError::Read`] if it cannot be read, [`ImportError::Yaml`] naming the key otherwise.
    pub fn read(yaml: &Path) -> Result<MapMeta, ImportError> {
        let bytes = read_file(yaml, MAX_YAML_BYTES)?;
        let bad = |why: String| ImportError::Yaml { path: yaml.to_path_buf(), why };
        let text = String::from_utf8(bytes).map_err(|_| bad("not UTF-8 text".into()))?;
        let docs = YamlLoader::load_from_str(&text).map_err(|e| bad(format!("not YAML: {e}")))?;
        let doc = docs.into_iter().next().ok_or_else(|| bad("empty: expected map_server's keys (image, resolution, origin, …)".into()))?;
        if doc.as_hash().is_none() {
            return Err(bad("expected a mapping of map_server's keys (image, resolution, origin, …)".into()));
        }
        let get = |key: &str| -> Result<&Yaml, ImportError> {
            match &doc[key] {
                Yaml::BadValue => Err(bad(format!("key `{key}` is missing"))),
                v => Ok(v),
            }
        };
        let number = |key: &str, v: &Yaml| -> Result<f64, ImportError> {
            let x = match v {
                Yaml::Real(_) => v.as_f64(),
                Yaml::Integer(i) => Some(*i as f64),
                _ => None,
            };
            match x {
                Some(x) if x.is_finite() => Ok(x),
                _ => Err(bad(format!("key `{key}`: expected a finite number, found {}", shown(v)))),
            }
        };
        let image_name = match get("image")? {
            Yaml::String(s) if !s.is_empty() => s.clone(),
            v => return Err(bad(format!("key `image`: expected a file name, found {}", shown(v)))),
        };
        let image = {
            let p = PathBuf::from(&image_name);
            if p.is_absolute() {
                p
            } else {
                yaml.parent().unwrap_or(Path::new("")).join(p)
            }
        };
        let resolution = number("resolution", get("resolution")?)?;
        if resolution <= 0.0 {
            return Err(bad(format!("key `resolution`: {resolution} is not a positive number of metres per pixel")));
        }
        let origin = match get("origin")? {
            Yaml::Array(a) if a.len() == 3 => {
                let x = number("origin[0]", &a[0])?;
                let y = number("origin[1]", &a[1])?;
                let yaw = number("origin[2]", &a[2])?;
                if yaw != 0.0 {
                    return Err(bad(format!("key `origin`: yaw {yaw} rad is not supported (only 0): rotate the map image so that its rows run east-west")));
                }
                [x, y]
            }
            v => return Err(bad(format!("key `origin`: expected [x, y, yaw], found {}", shown(v)))),
        };
        let negate = match get("negate")? {
            Yaml::Integer(0) | Yaml::Boolean(false) => false,
            Yaml::Integer(1) | Yaml::Boolean(true) => true,
            v => return Err(bad(format!("key `negate`: expected 0 or 1, found {}", shown(v)))),
        };
        let occupied_thresh = number("occupied_thresh", get("occupied_thresh")?)?;
        let free_thresh = number("free_thresh", get("free_thresh")?)?;
        for (key, v) in [("occupied_thresh", occupied_thresh), ("free_thresh", free_thresh)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(bad(format!("key `{key}`: {v} is outside [0, 1]")));
            }
        }
        if free_thresh > occupied_thresh {
            return Err(bad(format!("key `free_thresh`: {free_thresh} is above occupied_thresh {occupied_thresh}")));
        }
        let mode = match &doc["mode"] {
            Yaml::BadValue => Mode::Trinary,
            Yaml::String(s) if s == "trinary" => Mode::Trinary,
            Yaml::String(s) if s == "scale" => Mode::Scale,
            Yaml::String(s) if s == "raw" => Mode::Raw,
            v => return Err(bad(format!("key `mode`: expected trinary, scale or raw, found {}", shown(v)))),
        };
        Ok(MapMeta { yaml: yaml.to_path_buf(), image, resolution, origin, negate, occupied_thresh, free_thresh, mode })
    }
}

/// A YAML value as a message shows it.
fn shown(v: &Yaml) -> String {
    match v {
        Yaml::Real(s) => s.clone(),
        Yaml::Integer(i) => i.to_string(),
        Yaml::String(s) => format!("{s:?}"),
        Yaml::Boolean(b) => b.to_string(),
        Yaml::Array(a) => format!("a list of {}", a.len()),
        Yaml::Hash(_) => "a mapping".into(),
        Yaml::Null => "null".into(),
        _ => "an unsupported value".into(),
    }
}
