//! NumPy `.npy` files of little-endian f32 in C order: what clips and golden outputs come in.

use std::path::{Path, PathBuf};

/// A `.npy` file that could not be read or written, naming it and why.
#[derive(Debug)]
pub struct NpyError {
    /// The file.
    pub path: PathBuf,
    /// What went wrong.
    pub message: String,
}

impl std::fmt::Display for NpyError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.message)
    }
}

impl std::error::Error for NpyError {}

/// An f32 array with its shape.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    /// Dimensions, outermost first.
    pub shape: Vec<usize>,
    /// Values in C order.
    pub values: Vec<f32>,
}

impl NpyArray {
    /// Reads a `.npy` file (version 1–3, dtype `<f4`, C order).
    pub fn read(path: &Path) -> Result<Self, NpyError> {
        let err = |message: String| NpyError { path: path.to_path_buf(), message };
        let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
        Self::parse(&bytes).map_err(err)
    }

    /// Parses `.npy` bytes.
    pub fn parse(bytes: &[u8]) -> std::result::Result<Self, String> {
        if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
            return Err("not a .npy file (bad magic)".into());
        }
        let (header_len, start): (usize, usize) = match bytes[6] {
            1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
            2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
            v => return Err(format!("unsupported .npy version {v}")),
        };
        let header =
            start.checked_add(header_len).and_then(|end| bytes.get(start..end)).ok_or("truncated .npy header")?;
        let header = std::str::from_utf8(header).map_err(|_| "header is not text")?;
        let descr = field(header, "descr").ok_or("header has no descr")?;
        if !descr.contains("<f4") {
            return Err(format!("dtype {descr} is not little-endian float32 ('<f4')"));
        }
        if field(header, "fortran_order").is_some_and(|f| f.starts_with("True")) {
            return Err("Fortran-order arrays are not supported".into());
        }
        let shape_txt = field(header, "shape").ok_or("header has no shape")?;
        let inner = shape_txt.trim().strip_prefix('(').and_then(|s| s.split(')').next()).ok_or("malformed shape")?;
        let shape: Vec<usize> = inner
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(|s| s.parse::<usize>().map_err(|_| format!("bad dimension '{s}'")))
            .collect::<std::result::Result<_, _>>()?;
        // A shape is input: its product may not fit in memory, nor in a usize.
        let size = shape
            .iter()
            .try_fold(4usize, |acc, &d| acc.checked_mul(d))
            .ok_or_else(|| format!("shape {shape:?} is too large to hold"))?;
        let data = &bytes[start + header_len..];
        if data.len() != size {
            return Err(format!("shape {shape:?} needs {size} bytes of data, the file has {}", data.len()));
        }
        let values = data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        Ok(Self { shape, values })
    }

    /// Serialises as a version-1 `.npy`.
    pub fn to_bytes(&self) -> Vec<u8> {
        let dims: Vec<String> = self.shape.iter().map(|d| d.to_string()).collect();
        let shape = if dims.len() == 1 { format!("({},)", dims[0]) } else { format!("({})", dims.join(", ")) };
        let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}");
        let total = 10 + header.len() + 1;
        header.push_str(&" ".repeat((64 - total % 64) % 64));
        header.push('\n');
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        for v in &self.values {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out
    }

    /// Writes a `.npy` file.
    pub fn write(&self, path: &Path) -> Result<(), NpyError> {
        std::fs::write(path, self.to_bytes()).map_err(|e| NpyError { path: path.to_path_buf(), message: e.to_string() })
    }
}

/// The text after `'key':` in a header dict, up to the end.
fn field<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let k = format!("'{key}':");
    header.find(&k).map(|i| header[i + k.len()..].trim_start())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        let a = NpyArray { shape: vec![2, 3], values: (0..6).map(|v| v as f32).collect() };
        assert_eq!(NpyArray::parse(&a.to_bytes()).unwrap(), a);
    }

    #[test]
    fn a_shape_whose_size_overflows_is_an_error_not_a_panic() {
        let header = "{'descr': '<f4', 'fortran_order': False, 'shape': (4294967296, 4294967296, 16), }";
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend((header.len() as u16).to_le_bytes());
        b.extend(header.as_bytes());
        b.extend([0u8; 16]);
        let e = NpyArray::parse(&b).unwrap_err();
        assert!(e.contains("too large"), "{e}");
        // Version 2: a header length past the end.
        let mut b = b"\x93NUMPY\x02\x00".to_vec();
        b.extend(u32::MAX.to_le_bytes());
        assert!(NpyArray::parse(&b).unwrap_err().contains("truncated"));
    }

    #[test]
    fn truncated_data_is_an_error() {
        let a = NpyArray { shape: vec![4], values: vec![1.0; 4] };
        let b = a.to_bytes();
        let err = NpyArray::parse(&b[..b.len() - 3]).unwrap_err();
        assert!(err.contains("needs 16 bytes"), "{err}");
    }
}
