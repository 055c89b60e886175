//! gapsim-tensorfile: named tch tensors to and from the bytes of a safetensors file, with
//! its `__metadata__` strings. The adapter's checkpoints and the planner's weight files are
//! both such files; this crate holds the conversion they share, and they add their headers
//! and checks. Float tensors are stored as F32, integer counters (BatchNorm's
//! `num_batches_tracked`) as I64, masks as BOOL, all little-endian on the CPU.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};

use safetensors::{Dtype, SafeTensors, View};
use tch::{Kind, Tensor};

/// What can go wrong converting tensors or reading a file's bytes.
#[derive(Debug, thiserror::Error)]
pub enum TensorFileError {
    /// The bytes are not a safetensors file.
    #[error("not a valid safetensors file (truncated or corrupt?): {0}")]
    Format(String),
    /// A stored tensor has a dtype gapsim does not read.
    #[error("tensor `{name}` is {dtype}, expected F32, I64 or BOOL")]
    Dtype {
        /// The tensor's name.
        name: String,
        /// Its stored dtype.
        dtype: String,
    },
    /// libtorch failed to convert a tensor.
    #[error(transparent)]
    Torch(#[from] tch::TchError),
}

/// The bytes of a safetensors file holding `tensors` (any device; floats as F32, Int64 as
/// I64, Bool as BOOL) and `metadata`.
pub fn serialize<'a>(
    tensors: impl IntoIterator<Item = (&'a str, &'a Tensor)>,
    metadata: HashMap<String, String>,
) -> Result<Vec<u8>, TensorFileError> {
    let raw = tensors
        .into_iter()
        .map(|(name, t)| RawTensor::from_tensor(t).map(|r| (name, r)))
        .collect::<Result<Vec<_>, _>>()?;
    safetensors::serialize(raw.iter().map(|(n, r)| (*n, r)), &Some(metadata))
        .map_err(|e| TensorFileError::Format(format!("{e:?}")))
}

/// The metadata entry `key` of the file in `bytes` (None when absent). Reads only the
/// header.
pub fn metadata_entry(bytes: &[u8], key: &str) -> Result<Option<String>, TensorFileError> {
    let (_, metadata) =
        SafeTensors::read_metadata(bytes).map_err(|e| TensorFileError::Format(format!("{e:?}")))?;
    Ok(metadata
        .metadata()
        .as_ref()
        .and_then(|m| m.get(key))
        .cloned())
}

/// Every tensor of the file in `bytes`, by name, on the CPU.
pub fn deserialize(bytes: &[u8]) -> Result<BTreeMap<String, Tensor>, TensorFileError> {
    let file =
        SafeTensors::deserialize(bytes).map_err(|e| TensorFileError::Format(format!("{e:?}")))?;
    let mut out = BTreeMap::new();
    for (name, view) in file.tensors() {
        let kind = match view.dtype() {
            Dtype::F32 => Kind::Float,
            Dtype::I64 => Kind::Int64,
            Dtype::BOOL => Kind::Bool,
            other => {
                return Err(TensorFileError::Dtype {
                    name,
                    dtype: format!("{other:?}"),
                })
            }
        };
        let shape: Vec<i64> = view.shape().iter().map(|&d| d as i64).collect();
        // safetensors checked that the data is exactly numel * element size bytes
        let t = Tensor::f_from_data_size(view.data(), &shape, kind)?;
        out.insert(name, t);
    }
    Ok(out)
}

/// A tensor's dtype, shape and little-endian bytes, as safetensors serialises them.
struct RawTensor {
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl RawTensor {
    fn from_tensor(t: &Tensor) -> Result<Self, tch::TchError> {
        let t = t.f_to_device(tch::Device::Cpu)?.f_contiguous()?;
        let shape = t.size().iter().map(|&d| d as usize).collect();
        let flat = t.f_flatten(0, -1)?;
        let (dtype, bytes) = match t.kind() {
            Kind::Int64 => {
                let v = Vec::<i64>::try_from(&flat)?;
                (Dtype::I64, v.iter().flat_map(|x| x.to_le_bytes()).collect())
            }
            Kind::Bool => {
                let v = Vec::<bool>::try_from(&flat)?;
                (Dtype::BOOL, v.iter().map(|&x| u8::from(x)).collect())
            }
            _ => {
                let v = Vec::<f32>::try_from(&flat.f_to_kind(Kind::Float)?)?;
                (Dtype::F32, v.iter().flat_map(|x| x.to_le_bytes()).collect())
            }
        };
        Ok(Self {
            dtype,
            shape,
            bytes,
        })
    }
}

impl View for &RawTensor {
    fn dtype(&self) -> Dtype {
        self.dtype
    }

    fn shape(&self) -> &[usize] {
        &self.shape
    }

    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.bytes)
    }

    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_keeps_values_kinds_and_metadata() {
        let f = Tensor::from_slice(&[1.5f32, -2.0, 3.25, 0.0, 7.0, 1e-7]).reshape([2, 3]);
        let i = Tensor::from_slice(&[42i64]);
        let b = Tensor::from_slice(&[true, false, true]);
        let d = Tensor::from_slice(&[0.1f64, 0.2]);
        let meta = HashMap::from([("key".to_owned(), "{\"a\": 1}".to_owned())]);
        let bytes = serialize([("f", &f), ("i", &i), ("b", &b), ("d", &d)], meta).unwrap();
        assert_eq!(
            metadata_entry(&bytes, "key").unwrap().as_deref(),
            Some("{\"a\": 1}")
        );
        assert_eq!(metadata_entry(&bytes, "other").unwrap(), None);
        let back = deserialize(&bytes).unwrap();
        assert_eq!(back.len(), 4);
        assert!(back["f"].equal(&f));
        assert!(back["i"].equal(&i));
        assert!(back["b"].equal(&b));
        // f64 is stored as f32
        assert_eq!(back["d"].kind(), Kind::Float);
        assert!(back["d"].equal(&d.to_kind(Kind::Float)));
    }

    #[test]
    fn truncated_bytes_are_an_error() {
        let t = Tensor::from_slice(&[1.0f32; 16]);
        let bytes = serialize([("t", &t)], HashMap::new()).unwrap();
        for cut in [0, 7, bytes.len() / 2, bytes.len() - 1] {
            let e = deserialize(&bytes[..cut]).unwrap_err();
            assert!(matches!(e, TensorFileError::Format(_)), "cut {cut}: {e}");
        }
    }

    #[test]
    fn unsupported_dtypes_are_named() {
        // a hand-made F16 file
        let header = b"{\"h\":{\"dtype\":\"F16\",\"shape\":[1],\"data_offsets\":[0,2]}}";
        let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
        bytes.extend_from_slice(header);
        bytes.extend_from_slice(&[0, 0]);
        let e = deserialize(&bytes).unwrap_err().to_string();
        assert!(e.contains("`h`") && e.contains("F16"), "{e}");
    }
}
