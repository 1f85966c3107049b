//! Named weights: PyTorch/timm tensor names ⇄ the network's parameters, through safetensors.
//!
//! Every module implements [`Named`], one walk over its tensors with their PyTorch names; the
//! same walk loads ([`Loader`]) and saves ([`Saver`]), so the two can never disagree.

use std::collections::BTreeMap;
use std::path::Path;

use burn::module::{Param, RunningState};
use burn::tensor::{Device, Tensor, TensorData};
use safetensors::{Dtype, SafeTensors};

use crate::error::{ModelError, Result};

/// A walk over a module's tensors by their PyTorch names.
pub trait Named {
    /// Offers each tensor of the module, under `prefix`, to `io`.
    fn walk<V: TensorIo>(&mut self, prefix: &str, io: &mut V);
}

/// What a walk does with each tensor.
pub trait TensorIo {
    /// A trainable float tensor.
    fn param<const D: usize>(&mut self, name: &str, param: &mut Param<Tensor<D>>);
    /// A non-trainable running statistic (BatchNorm mean/var).
    fn running(&mut self, name: &str, state: &mut RunningState<Tensor<1>>);
    /// BatchNorm's int64 `num_batches_tracked` counter.
    fn counter(&mut self, name: &str, value: &mut i64);
}

/// Joins a prefix and a name with a dot.
pub fn join(prefix: &str, name: &str) -> String {
    if prefix.is_empty() { name.to_string() } else { format!("{prefix}.{name}") }
}

/// A tensor read from a file: shape and values as f32 (or the int64 counter).
#[derive(Debug, Clone)]
pub enum StoredTensor {
    /// A float tensor (f32, or f64/f16/bf16 converted to f32).
    Float {
        /// Its shape.
        shape: Vec<usize>,
        /// Its values, row-major.
        values: Vec<f32>,
    },
    /// An integer scalar or tensor (int64), such as `num_batches_tracked`.
    Int {
        /// Its shape.
        shape: Vec<usize>,
        /// Its values.
        values: Vec<i64>,
    },
}

/// All tensors of a safetensors file, by name.
#[derive(Debug, Clone, Default)]
pub struct TensorFile {
    /// Tensors by name.
    pub tensors: BTreeMap<String, StoredTensor>,
}

impl TensorFile {
    /// Reads a safetensors file.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|source| ModelError::Io { path: path.to_path_buf(), source })?;
        Self::parse(&bytes).map_err(|message| ModelError::Safetensors { path: path.to_path_buf(), message })
    }

    /// Parses safetensors bytes.
    pub fn parse(bytes: &[u8]) -> std::result::Result<Self, String> {
        let st = SafeTensors::deserialize(bytes).map_err(|e| e.to_string())?;
        let mut tensors = BTreeMap::new();
        for (name, view) in st.tensors() {
            let shape = view.shape().to_vec();
            let data = view.data();
            let stored = match view.dtype() {
                Dtype::F32 => StoredTensor::Float { shape, values: le_chunks(data, f32::from_le_bytes) },
                Dtype::F64 => StoredTensor::Float {
                    shape,
                    values: le_chunks(data, f64::from_le_bytes).into_iter().map(|v| v as f32).collect(),
                },
                Dtype::F16 => StoredTensor::Float {
                    shape,
                    values: le_chunks(data, u16::from_le_bytes)
                        .into_iter()
                        .map(|h| half::f16::from_bits(h).to_f32())
                        .collect(),
                },
                Dtype::BF16 => StoredTensor::Float {
                    shape,
                    values: le_chunks(data, u16::from_le_bytes)
                        .into_iter()
                        .map(|b| half::bf16::from_bits(b).to_f32())
                        .collect(),
                },
                Dtype::I64 => StoredTensor::Int { shape, values: le_chunks(data, i64::from_le_bytes) },
                other => return Err(format!("tensor {name}: unsupported dtype {other:?}")),
            };
            tensors.insert(name, stored);
        }
        Ok(Self { tensors })
    }

    /// Serialises to safetensors bytes (f32 and int64 tensors, names sorted).
    pub fn to_bytes(&self) -> std::result::Result<Vec<u8>, String> {
        let mut buffers: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = Vec::new();
        for (name, t) in &self.tensors {
            match t {
                StoredTensor::Float { shape, values } => buffers.push((
                    name.clone(),
                    Dtype::F32,
                    shape.clone(),
                    values.iter().flat_map(|v| v.to_le_bytes()).collect(),
                )),
                StoredTensor::Int { shape, values } => buffers.push((
                    name.clone(),
                    Dtype::I64,
                    shape.clone(),
                    values.iter().flat_map(|v| v.to_le_bytes()).collect(),
                )),
            }
        }
        let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = buffers
            .iter()
            .map(|(n, d, s, b)| {
                safetensors::tensor::TensorView::new(*d, s.clone(), b)
                    .map(|v| (n.clone(), v))
                    .map_err(|e| format!("tensor {n}: {e}"))
            })
            .collect::<std::result::Result<_, _>>()?;
        safetensors::serialize(views, None).map_err(|e| e.to_string())
    }

    /// Writes a safetensors file.
    pub fn write(&self, path: &Path) -> Result<()> {
        let bytes = self.to_bytes().map_err(|message| ModelError::Safetensors { path: path.to_path_buf(), message })?;
        std::fs::write(path, bytes).map_err(|source| ModelError::Io { path: path.to_path_buf(), source })
    }

    /// The shape of a tensor, if present.
    pub fn shape(&self, name: &str) -> Option<&[usize]> {
        self.tensors.get(name).map(|t| match t {
            StoredTensor::Float { shape, .. } | StoredTensor::Int { shape, .. } => shape.as_slice(),
        })
    }

    /// The element-wise mean of files of the same tensors (the weights of one network at several
    /// points of a run); integer tensors, such as BatchNorm's batch counters, come from the last.
    pub fn mean(files: &[TensorFile]) -> std::result::Result<Self, String> {
        let weighted: Vec<(&TensorFile, f64)> = files.iter().map(|f| (f, 1.0)).collect();
        Self::weighted_mean(&weighted)
    }

    /// The element-wise mean of files of the same tensors, each counted by its weight (weights
    /// that sum to more than 0); integer tensors come from the last file.
    pub fn weighted_mean(files: &[(&TensorFile, f64)]) -> std::result::Result<Self, String> {
        let Some(&(last, _)) = files.last() else { return Err("no weights to average".into()) };
        let total: f64 = files.iter().map(|(_, w)| w).sum();
        if total.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) || files.iter().any(|(_, w)| *w < 0.0) {
            return Err(format!(
                "weights {:?}: not a mean (a negative one, or none above 0)",
                files.iter().map(|(_, w)| w).collect::<Vec<_>>()
            ));
        }
        let mut tensors = BTreeMap::new();
        for (name, t) in &last.tensors {
            let mean = match t {
                StoredTensor::Int { .. } => t.clone(),
                StoredTensor::Float { shape, values } => {
                    let mut sum: Vec<f64> = vec![0.0; values.len()];
                    for (f, w) in files {
                        match f.tensors.get(name) {
                            Some(StoredTensor::Float { shape: s, values: v }) if s == shape => {
                                sum.iter_mut().zip(v).for_each(|(a, &b)| *a += w * f64::from(b));
                            }
                            _ => return Err(format!("tensor {name}: not of shape {shape:?} in every file averaged")),
                        }
                    }
                    StoredTensor::Float {
                        shape: shape.clone(),
                        values: sum.into_iter().map(|x| (x / total) as f32).collect(),
                    }
                }
            };
            tensors.insert(name.clone(), mean);
        }
        if let Some(extra) = files.iter().flat_map(|(f, _)| f.tensors.keys()).find(|k| !last.tensors.contains_key(*k)) {
            return Err(format!("tensor {extra}: not in every file averaged"));
        }
        Ok(Self { tensors })
    }

    /// A copy of this file with every name starting with `prefix.` stripped of it; others dropped.
    pub fn strip_prefix(&self, prefix: &str) -> Self {
        let p = format!("{prefix}.");
        let tensors =
            self.tensors.iter().filter_map(|(k, v)| k.strip_prefix(&p).map(|s| (s.to_string(), v.clone()))).collect();
        Self { tensors }
    }
}

fn le_chunks<const N: usize, T>(data: &[u8], f: fn([u8; N]) -> T) -> Vec<T> {
    data.chunks_exact(N)
        .map(|c| {
            let mut a = [0u8; N];
            a.copy_from_slice(c);
            f(a)
        })
        .collect()
}

/// Loads tensors from a [`TensorFile`] into a module, collecting every mismatch.
pub struct Loader {
    file: TensorFile,
    device: Device,
    problems: Vec<String>,
}

impl Loader {
    /// A loader that takes tensors out of `file` onto `device`.
    pub fn new(file: TensorFile, device: &Device) -> Self {
        Self { file, device: device.clone(), problems: Vec::new() }
    }

    /// Ends the load: an error naming every missing, extra or mis-shaped tensor, if any.
    pub fn finish(mut self) -> Result<()> {
        for name in self.file.tensors.keys() {
            self.problems.push(format!("unexpected tensor `{name}` (the network has no such parameter)"));
        }
        if self.problems.is_empty() { Ok(()) } else { Err(ModelError::Mismatch { problems: self.problems }) }
    }

    fn take_float(&mut self, name: &str, expected: &[usize]) -> Option<(Vec<usize>, Vec<f32>)> {
        match self.file.tensors.remove(name) {
            None => {
                self.problems.push(format!("missing tensor `{name}` (expected shape {expected:?})"));
                None
            }
            Some(StoredTensor::Int { shape, .. }) => {
                self.problems.push(format!("tensor `{name}` is int64 {shape:?}, expected float {expected:?}"));
                None
            }
            Some(StoredTensor::Float { shape, values }) => {
                if shape != expected {
                    self.problems.push(format!("tensor `{name}` has shape {shape:?}, expected {expected:?}"));
                    None
                } else if values.len() != shape.iter().product::<usize>() {
                    self.problems.push(format!("tensor `{name}` holds {} values for shape {shape:?}", values.len()));
                    None
                } else {
                    Some((shape, values))
                }
            }
        }
    }
}

impl TensorIo for Loader {
    fn param<const D: usize>(&mut self, name: &str, param: &mut Param<Tensor<D>>) {
        let expected = param.dims().to_vec();
        if let Some((shape, values)) = self.take_float(name, &expected) {
            let t = Tensor::<D>::from_data(TensorData::new(values, shape), &self.device);
            *param = Param::from_tensor(t);
        }
    }

    fn running(&mut self, name: &str, state: &mut RunningState<Tensor<1>>) {
        let expected = state.value_sync().dims().to_vec();
        if let Some((shape, values)) = self.take_float(name, &expected) {
            *state = RunningState::new(Tensor::<1>::from_data(TensorData::new(values, shape), &self.device));
        }
    }

    fn counter(&mut self, name: &str, value: &mut i64) {
        // Optional: bare state dicts saved without BN counters load too.
        match self.file.tensors.remove(name) {
            Some(StoredTensor::Int { values, .. }) if values.len() == 1 => *value = values[0],
            Some(StoredTensor::Float { values, .. }) if values.len() == 1 => *value = values[0] as i64,
            Some(_) => self.problems.push(format!("tensor `{name}` should be a scalar counter")),
            None => {}
        }
    }
}

/// Collects a module's tensors into a [`TensorFile`].
#[derive(Default)]
pub struct Saver {
    /// The collected tensors.
    pub file: TensorFile,
}

fn float_tensor<const D: usize>(t: Tensor<D>) -> StoredTensor {
    let shape = t.dims().to_vec();
    StoredTensor::Float { shape, values: crate::infer::values(t) }
}

impl TensorIo for Saver {
    fn param<const D: usize>(&mut self, name: &str, param: &mut Param<Tensor<D>>) {
        self.file.tensors.insert(name.to_string(), float_tensor(param.val()));
    }

    fn running(&mut self, name: &str, state: &mut RunningState<Tensor<1>>) {
        self.file.tensors.insert(name.to_string(), float_tensor(state.value_sync()));
    }

    fn counter(&mut self, name: &str, value: &mut i64) {
        self.file.tensors.insert(name.to_string(), StoredTensor::Int { shape: vec![], values: vec![*value] });
    }
}

/// Loads `file` into `module` (PyTorch names under `prefix`); every mismatch is one error.
pub fn load_into<M: Named>(module: &mut M, prefix: &str, file: TensorFile, device: &Device) -> Result<()> {
    let mut loader = Loader::new(file, device);
    module.walk(prefix, &mut loader);
    loader.finish()
}

/// The module's tensors under their PyTorch names.
pub fn collect<M: Named>(module: &mut M, prefix: &str) -> TensorFile {
    let mut saver = Saver::default();
    module.walk(prefix, &mut saver);
    saver.file
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(pairs: &[(&str, Vec<f32>)]) -> TensorFile {
        let mut f = TensorFile::default();
        for (n, v) in pairs {
            f.tensors.insert(n.to_string(), StoredTensor::Float { shape: vec![v.len()], values: v.clone() });
        }
        f
    }

    #[test]
    fn the_mean_of_weights_is_taken_tensor_by_tensor_and_counters_come_from_the_last() {
        let mut a = file(&[("w", vec![1.0, 2.0]), ("b", vec![0.0])]);
        let mut b = file(&[("w", vec![3.0, 6.0]), ("b", vec![1.0])]);
        a.tensors.insert("n".into(), StoredTensor::Int { shape: vec![], values: vec![4] });
        b.tensors.insert("n".into(), StoredTensor::Int { shape: vec![], values: vec![9] });
        let m = TensorFile::mean(&[a.clone(), b.clone()]).unwrap();
        // Weighted: a quarter of `a`, three quarters of `b`.
        let w = TensorFile::weighted_mean(&[(&a, 1.0), (&b, 3.0)]).unwrap();
        assert!(matches!(&w.tensors["w"], StoredTensor::Float { values, .. } if values == &[2.5, 5.0]));
        assert!(TensorFile::weighted_mean(&[(&a, 0.0), (&b, 0.0)]).unwrap_err().contains("not a mean"));
        assert!(TensorFile::weighted_mean(&[(&a, -1.0), (&b, 2.0)]).is_err());
        assert!(matches!(&m.tensors["w"], StoredTensor::Float { values, .. } if values == &[2.0, 4.0]));
        assert!(matches!(&m.tensors["b"], StoredTensor::Float { values, .. } if values == &[0.5]));
        assert!(matches!(&m.tensors["n"], StoredTensor::Int { values, .. } if values == &[9]));
        // Files that are not the same network are refused, naming the tensor.
        let other = file(&[("w", vec![1.0, 2.0, 3.0]), ("b", vec![0.0])]);
        assert!(TensorFile::mean(&[a.clone(), other]).unwrap_err().contains("tensor w"));
        let more = file(&[("w", vec![1.0, 2.0]), ("b", vec![0.0]), ("x", vec![1.0])]);
        assert!(TensorFile::mean(&[more, a]).unwrap_err().contains("tensor x"));
        assert!(TensorFile::mean(&[]).is_err());
    }
}
