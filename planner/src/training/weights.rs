//! LSTM weights as safetensors files, readable from PyTorch.
//!
//! Tensor names and shapes are those of a PyTorch module with attributes
//! `embedding = nn.Embedding(vocab, E)`, `lstm = nn.LSTM(E, H)`,
//! `head = nn.Linear(H, 4)`, so `module.load_state_dict(safetensors.torch.load_file(path))`
//! works. The metadata records what the tensors alone do not say: the sensor,
//! the scenario fingerprint and the token encoding.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use anyhow::{bail, Context, Result};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use crate::training::lstm::{Lstm, LstmShape, TokenMap};

/// What a weights file says besides the tensors.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WeightsInfo {
    /// The sensor id the policy belongs to.
    pub sensor: u32,
    /// Fingerprint of the scenario it was trained on.
    pub scenario_fingerprint: u64,
    /// Sizes.
    pub shape: LstmShape,
}

const TOKEN_ENCODING: &str = "0 = start; after action a (NW=0, NE=1, SW=2, SE=3) with quadrant signs (sx, sy) = (-1,-1), (1,-1), (-1,1), (1,1) and observation o: 1 + a*S for o null, else 1 + a*S + 1 + j*(r+1) + i for a detection at cell (sensor_x + sx*i, sensor_y + sy*j), 0 <= i, j <= r, where r = view_radius and S = 1 + (r+1)^2";

/// The format this version writes and reads.
const FORMAT: &str = "imas2-lstm-policy/2";

/// Serialises `lstm` with its metadata.
pub fn to_bytes(lstm: &Lstm, info: &WeightsInfo) -> Result<Vec<u8>> {
    let shape = lstm.shape();
    let bytes: Vec<Vec<u8>> = shape
        .tensors()
        .iter()
        .map(|(_, _, range)| lstm.parameters()[range.clone()].iter().flat_map(|x| x.to_le_bytes()).collect())
        .collect();
    let views: Vec<(&str, TensorView<'_>)> = shape
        .tensors()
        .into_iter()
        .zip(&bytes)
        .map(|((name, dims, _), b)| Ok((name, TensorView::new(Dtype::F32, dims, b)?)))
        .collect::<Result<_, safetensors::SafeTensorError>>()?;
    let metadata = HashMap::from([
        ("format".to_string(), FORMAT.to_string()),
        ("sensor".to_string(), info.sensor.to_string()),
        ("scenario_fingerprint".to_string(), format!("{:016x}", info.scenario_fingerprint)),
        ("sensor_x".to_string(), shape.tokens.cell_x.to_string()),
        ("sensor_y".to_string(), shape.tokens.cell_y.to_string()),
        ("grid_width".to_string(), shape.tokens.grid_width.to_string()),
        ("grid_height".to_string(), shape.tokens.grid_height.to_string()),
        ("view_radius".to_string(), shape.tokens.view_radius.to_string()),
        ("embedding".to_string(), shape.embedding.to_string()),
        ("hidden".to_string(), shape.hidden.to_string()),
        ("token_encoding".to_string(), TOKEN_ENCODING.to_string()),
        ("gate_order".to_string(), "i, f, g, o (PyTorch)".to_string()),
    ]);
    sort_header(safetensors::serialize(views, Some(metadata))?)
}

/// The safetensors header with its JSON keys in sorted order.
#[derive(serde::Serialize, serde::Deserialize)]
struct SortedHeader {
    #[serde(rename = "__metadata__")]
    metadata: BTreeMap<String, String>,
    #[serde(flatten)]
    tensors: BTreeMap<String, serde_json::Value>,
}

/// Rewrites the header of a serialised file with sorted keys.
///
/// `safetensors` takes the metadata as a `HashMap`, whose iteration order
/// changes from process to process, so equal weights would give different
/// bytes. Only the order of keys changes, so the header keeps its length
/// (padding with spaces, as the format allows) and every data offset stays valid.
fn sort_header(mut bytes: Vec<u8>) -> Result<Vec<u8>> {
    let len = u64::from_le_bytes(bytes[..8].try_into().expect("eight bytes")) as usize;
    let header: SortedHeader = serde_json::from_slice(&bytes[8..8 + len]).context("re-reading the safetensors header")?;
    let sorted = serde_json::to_vec(&header)?;
    if sorted.len() > len {
        bail!("the sorted safetensors header is longer ({} bytes) than the original ({len})", sorted.len());
    }
    bytes[8..8 + sorted.len()].copy_from_slice(&sorted);
    bytes[8 + sorted.len()..8 + len].fill(b' ');
    Ok(bytes)
}

/// Parses a weights file.
pub fn from_bytes(bytes: &[u8]) -> Result<(Lstm, WeightsInfo)> {
    let (_, header) = SafeTensors::read_metadata(bytes).context("not a safetensors file")?;
    let meta = header.metadata().clone().unwrap_or_default();
    let field = |k: &str| -> Result<&String> { meta.get(k).with_context(|| format!("metadata field '{k}' missing")) };
    match field("format")?.as_str() {
        FORMAT => {}
        "imas2-lstm-policy/1" => bail!("metadata 'format' is 'imas2-lstm-policy/1' (tokens over the whole grid), this version reads '{FORMAT}' (tokens over the sensor's views): plan again"),
        other => bail!("metadata 'format' is '{other}', expected '{FORMAT}'"),
    }
    let num = |k: &str| -> Result<usize> { field(k)?.parse().with_context(|| format!("metadata field '{k}' is not a number")) };
    let small = |k: &str| -> Result<u16> { field(k)?.parse().with_context(|| format!("metadata field '{k}' is not a number below 65536")) };
    let tokens = TokenMap { cell_x: small("sensor_x")?, cell_y: small("sensor_y")?, grid_width: small("grid_width")?, grid_height: small("grid_height")?, view_radius: small("view_radius")? };
    let shape = LstmShape { tokens, embedding: num("embedding")?, hidden: num("hidden")? };
    let info = WeightsInfo {
        sensor: num("sensor")? as u32,
        scenario_fingerprint: u64::from_str_radix(field("scenario_fingerprint")?, 16).context("metadata 'scenario_fingerprint'")?,
        shape,
    };
    let st = SafeTensors::deserialize(bytes)?;
    let mut params = vec![0.0f32; shape.parameter_count()];
    for (name, dims, range) in shape.tensors() {
        let t = st.tensor(name).with_context(|| format!("tensor '{name}'"))?;
        if t.dtype() != Dtype::F32 || t.shape() != dims.as_slice() {
            bail!("tensor '{name}': {:?} {:?}, expected F32 {dims:?}", t.dtype(), t.shape());
        }
        for (p, c) in params[range].iter_mut().zip(t.data().chunks_exact(4)) {
            *p = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        }
    }
    Ok((Lstm::from_parameters(shape, params).map_err(anyhow::Error::msg)?, info))
}

/// Writes atomically (temporary file, then rename), so an interrupted run never leaves half a file.
pub fn save(path: &Path, lstm: &Lstm, info: &WeightsInfo) -> Result<()> {
    Ok(shared::run::write_atomically(path, &to_bytes(lstm, info)?)?)
}

/// Reads a weights file.
pub fn load(path: &Path) -> Result<(Lstm, WeightsInfo)> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    from_bytes(&bytes).with_context(|| format!("weights file {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn round_trip() {
        let tokens = TokenMap { cell_x: 3, cell_y: 1, grid_width: 9, grid_height: 4, view_radius: 2 };
        let shape = LstmShape { tokens, embedding: 3, hidden: 4 };
        let lstm = Lstm::init(shape, &mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
        let info = WeightsInfo { sensor: 5, scenario_fingerprint: 0xdead_beef_0123_4567, shape };
        let bytes = to_bytes(&lstm, &info).unwrap();
        let (back, back_info) = from_bytes(&bytes).unwrap();
        assert_eq!(back, lstm);
        assert_eq!(back_info, info);
        assert!(from_bytes(&bytes[..bytes.len() - 4]).is_err());
        // A file of the first format (its tokens over the whole grid) is refused by name.
        let mut old = bytes.clone();
        let at = old.windows(FORMAT.len()).position(|w| w == FORMAT.as_bytes()).unwrap();
        old[at..at + FORMAT.len()].copy_from_slice(b"imas2-lstm-policy/1");
        let e = format!("{:#}", from_bytes(&old).unwrap_err());
        assert!(e.contains("'imas2-lstm-policy/1' (tokens over the whole grid)") && e.contains("plan again"), "{e}");
    }

    /// Every `HashMap` gets its own iteration order, so without sorting these would differ.
    #[test]
    fn equal_weights_give_equal_bytes() {
        let shape = LstmShape { tokens: TokenMap::with_radius(1), embedding: 2, hidden: 3 };
        let lstm = Lstm::init(shape, &mut rand_chacha::ChaCha8Rng::seed_from_u64(2));
        let info = WeightsInfo { sensor: 1, scenario_fingerprint: 7, shape };
        let first = to_bytes(&lstm, &info).unwrap();
        for _ in 0..20 {
            assert_eq!(to_bytes(&lstm, &info).unwrap(), first);
        }
        let len = u64::from_le_bytes(first[..8].try_into().unwrap()) as usize;
        let header = std::str::from_utf8(&first[8..8 + len]).unwrap();
        let keys = ["embedding", "format", "gate_order", "grid_height", "grid_width", "hidden", "scenario_fingerprint", "sensor", "sensor_x", "sensor_y", "token_encoding", "view_radius"];
        let at: Vec<usize> = keys.iter().map(|k| header.find(&format!("\"{k}\":")).unwrap()).collect();
        assert!(at.windows(2).all(|w| w[0] < w[1]), "{header}");
        assert_eq!(from_bytes(&first).unwrap().0, lstm);
    }
}
