//! Shard files: [safetensors](https://huggingface.co/docs/safetensors), so a PyTorch trainer
//! reads them with `safetensors.numpy.load_file` and no Rust code. The layout is documented in
//! `DATASET.md`-style docs in [`super`]; this module only writes and reads the container.
//!
//! Container: u64 little-endian header length, the JSON header (tensor name -> dtype, shape,
//! byte offsets; plus `__metadata__`, a string-to-string map), then the tensor bytes.

use std::collections::BTreeMap;

/// A tensor to write: little-endian bytes of `dtype` ("F32", "U8", "I32") with `shape`.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    pub dtype: &'static str,
    pub shape: Vec<usize>,
    pub bytes: Vec<u8>,
}

impl Tensor {
    pub fn f32(shape: Vec<usize>, values: &[f32]) -> Tensor {
        debug_assert_eq!(shape.iter().product::<usize>(), values.len());
        Tensor {
            dtype: "F32",
            shape,
            bytes: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }
    pub fn u8(shape: Vec<usize>, values: Vec<u8>) -> Tensor {
        Tensor {
            dtype: "U8",
            shape,
            bytes: values,
        }
    }
    pub fn i32(shape: Vec<usize>, values: &[i32]) -> Tensor {
        Tensor {
            dtype: "I32",
            shape,
            bytes: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }
    pub fn as_f32(&self) -> Option<Vec<f32>> {
        (self.dtype == "F32").then(|| {
            self.bytes
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect()
        })
    }
    pub fn as_i32(&self) -> Option<Vec<i32>> {
        (self.dtype == "I32").then(|| {
            self.bytes
                .chunks_exact(4)
                .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect()
        })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ShardError {
    #[error("shard is truncated or not a safetensors file ({0})")]
    Malformed(String),
}

/// Serialises tensors (in name order) and metadata; deterministic for the same input.
pub fn encode(tensors: &BTreeMap<String, Tensor>, metadata: &BTreeMap<String, String>) -> Vec<u8> {
    let mut header = serde_json::Map::new();
    let mut offset = 0usize;
    for (name, t) in tensors {
        header.insert(
            name.clone(),
            serde_json::json!({"dtype": t.dtype, "shape": t.shape, "data_offsets": [offset, offset + t.bytes.len()]}),
        );
        offset += t.bytes.len();
    }
    header.insert(
        "__metadata__".into(),
        serde_json::to_value(metadata).unwrap_or_default(),
    );
    let mut json = serde_json::to_vec(&serde_json::Value::Object(header)).unwrap_or_default();
    // Pad the header so tensor data starts 8-byte aligned (what the reference writer does).
    while (8 + json.len()) % 8 != 0 {
        json.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + json.len() + offset);
    out.extend((json.len() as u64).to_le_bytes());
    out.extend(json);
    for t in tensors.values() {
        out.extend(&t.bytes);
    }
    out
}

/// Reads a shard back: tensors and metadata.
pub fn decode(
    bytes: &[u8],
) -> Result<(BTreeMap<String, Tensor>, BTreeMap<String, String>), ShardError> {
    let bad = |s: &str| ShardError::Malformed(s.to_string());
    let len = u64::from_le_bytes(
        bytes
            .get(..8)
            .ok_or_else(|| bad("shorter than its 8-byte header length"))?
            .try_into()
            .map_err(|_| bad("header"))?,
    ) as usize;
    let header_bytes = bytes
        .get(8..8usize.saturating_add(len))
        .ok_or_else(|| bad("header runs past the end of the file"))?;
    let header: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(header_bytes)
            .map_err(|e| ShardError::Malformed(format!("header is not JSON: {e}")))?;
    let data = &bytes[8 + len..];
    let mut tensors = BTreeMap::new();
    let mut metadata = BTreeMap::new();
    for (name, v) in header {
        if name == "__metadata__" {
            metadata = serde_json::from_value(v)
                .map_err(|e| ShardError::Malformed(format!("metadata: {e}")))?;
            continue;
        }
        let dtype = match v["dtype"].as_str() {
            Some("F32") => "F32",
            Some("U8") => "U8",
            Some("I32") => "I32",
            other => {
                return Err(ShardError::Malformed(format!(
                    "tensor {name}: unsupported dtype {other:?}"
                )))
            }
        };
        let shape: Vec<usize> = serde_json::from_value(v["shape"].clone())
            .map_err(|e| ShardError::Malformed(format!("tensor {name}: {e}")))?;
        let [start, end]: [usize; 2] = serde_json::from_value(v["data_offsets"].clone())
            .map_err(|e| ShardError::Malformed(format!("tensor {name}: {e}")))?;
        let bytes = data.get(start..end).ok_or_else(|| {
            ShardError::Malformed(format!("tensor {name} runs past the end of the file"))
        })?;
        let width = if dtype == "U8" { 1 } else { 4 };
        if shape.iter().product::<usize>() * width != bytes.len() {
            return Err(ShardError::Malformed(format!(
                "tensor {name}: shape {shape:?} does not match its {} bytes",
                bytes.len()
            )));
        }
        tensors.insert(
            name,
            Tensor {
                dtype,
                shape,
                bytes: bytes.to_vec(),
            },
        );
    }
    Ok((tensors, metadata))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_alignment() {
        let mut t = BTreeMap::new();
        t.insert(
            "a".to_string(),
            Tensor::f32(vec![2, 2], &[1.0, 2.0, 3.0, 4.0]),
        );
        t.insert("b".to_string(), Tensor::u8(vec![3], vec![7, 8, 9]));
        let mut m = BTreeMap::new();
        m.insert("k".to_string(), "v".to_string());
        let bytes = encode(&t, &m);
        let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        assert_eq!((8 + header_len) % 8, 0);
        let (t2, m2) = decode(&bytes).unwrap();
        assert_eq!((t2, m2), (t, m));
    }

    #[test]
    fn truncated_shards_are_errors() {
        let mut t = BTreeMap::new();
        t.insert("a".to_string(), Tensor::f32(vec![4], &[1.0; 4]));
        let bytes = encode(&t, &BTreeMap::new());
        for cut in [0, 4, 12, bytes.len() - 1] {
            assert!(decode(&bytes[..cut]).is_err(), "cut at {cut}");
        }
    }
}
