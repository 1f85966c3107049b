//! Reads the weight tensors of a TFLite file: just enough FlatBuffers for
//! `Model.subgraphs[0].tensors[]` (shape, type, buffer, name) and `Model.buffers[].data`, so the
//! shipped model file stays exactly as its package has it and no TFLite runtime is needed.
//! Every offset is checked against the file: a cut or foreign file is an error, not a panic.

use std::collections::HashMap;

use crate::blazeface::onnx::Initializer;

/// TFLite's `TensorType` codes that hold weights here.
const FLOAT32: u8 = 0;
const FLOAT16: u8 = 1;

/// The file, read as FlatBuffers tables.
struct Buf<'a>(&'a [u8]);

impl<'a> Buf<'a> {
    fn bytes<const N: usize>(&self, at: usize) -> Result<[u8; N], String> {
        self.0
            .get(at..at.checked_add(N).ok_or("an offset past the end")?)
            .map(|b| b.try_into().expect("N bytes"))
            .ok_or_else(|| format!("offset {at} is past the end of the file ({} bytes)", self.0.len()))
    }

    fn u32(&self, at: usize) -> Result<usize, String> {
        Ok(u32::from_le_bytes(self.bytes(at)?) as usize)
    }

    fn u16(&self, at: usize) -> Result<usize, String> {
        Ok(u16::from_le_bytes(self.bytes(at)?) as usize)
    }

    /// The target of the offset stored at `at` (offsets count from where they are stored).
    fn follow(&self, at: usize) -> Result<usize, String> {
        at.checked_add(self.u32(at)?).ok_or_else(|| "an offset past the end".into())
    }

    /// Where field `index` of the table at `table` lies, if the table has it.
    fn field(&self, table: usize, index: usize) -> Result<Option<usize>, String> {
        let soffset = i32::from_le_bytes(self.bytes(table)?) as i64;
        let vtable = usize::try_from(table as i64 - soffset).map_err(|_| "a vtable before the file's start")?;
        let vtable_len = self.u16(vtable)?;
        let slot = 4 + 2 * index;
        if slot + 2 > vtable_len {
            return Ok(None);
        }
        Ok(match self.u16(vtable + slot)? {
            0 => None,
            off => Some(table + off),
        })
    }

    /// A vector field: where its elements start, and how many there are.
    fn vector(&self, table: usize, index: usize) -> Result<Option<(usize, usize)>, String> {
        let Some(at) = self.field(table, index)? else { return Ok(None) };
        let start = self.follow(at)?;
        let len = self.u32(start)?;
        Ok(Some((start + 4, len)))
    }

    /// The `i`-th table of a vector of tables starting at `start`.
    fn table_at(&self, start: usize, i: usize) -> Result<usize, String> {
        self.follow(start + 4 * i)
    }

    /// `len` bytes from `start`, if the file holds them.
    fn slice(&self, start: usize, len: usize) -> Option<&'a [u8]> {
        self.0.get(start..start.checked_add(len)?)
    }

    fn string(&self, table: usize, index: usize) -> Result<String, String> {
        let Some((start, len)) = self.vector(table, index)? else { return Ok(String::new()) };
        let b = self.slice(start, len).ok_or("a name past the end of the file")?;
        Ok(String::from_utf8_lossy(b).into_owned())
    }
}

/// IEEE half to single precision (normal, subnormal, infinite and NaN alike).
fn f16_to_f32(h: u16) -> f32 {
    let (sign, exp, frac) = (u32::from(h >> 15) << 31, u32::from((h >> 10) & 0x1f), u32::from(h & 0x3ff));
    let bits = match exp {
        0 if frac == 0 => sign,
        0 => return if sign != 0 { -1.0 } else { 1.0 } * frac as f32 * 2f32.powi(-24),
        0x1f => sign | 0x7f80_0000 | (frac << 13),
        _ => sign | ((exp + 112) << 23) | (frac << 13),
    };
    f32::from_bits(bits)
}

/// The float weights (`f32` or `f16` tensors with data, `f16` widened to `f32`) of the first
/// subgraph, by tensor name.
pub fn weights(model: &[u8]) -> Result<HashMap<String, Initializer>, String> {
    if model.get(4..8) != Some(b"TFL3") {
        return Err("not a TFLite file (no TFL3 identifier)".into());
    }
    let b = Buf(model);
    let root = b.follow(0)?;
    let (subgraphs, n_sub) = b.vector(root, 2)?.ok_or("no subgraphs")?;
    let (buffers, n_buf) = b.vector(root, 4)?.ok_or("no buffers")?;
    if n_sub == 0 {
        return Err("no subgraphs".into());
    }
    let graph = b.table_at(subgraphs, 0)?;
    let (tensors, n_tensors) = b.vector(graph, 0)?.ok_or("no tensors")?;
    let mut out = HashMap::new();
    for i in 0..n_tensors {
        let t = b.table_at(tensors, i)?;
        let ty = match b.field(t, 1)? {
            Some(at) => b.bytes::<1>(at)?[0],
            None => FLOAT32,
        };
        let buffer = match b.field(t, 2)? {
            Some(at) => b.u32(at)?,
            None => 0,
        };
        if (ty != FLOAT32 && ty != FLOAT16) || buffer == 0 {
            continue; // not a float tensor, or an activation (buffer 0 is the empty one)
        }
        if buffer >= n_buf {
            return Err(format!("tensor {i} names buffer {buffer} of {n_buf}"));
        }
        let Some((data, len)) = b.vector(b.table_at(buffers, buffer)?, 0)? else { continue };
        let name = b.string(t, 3)?;
        let shape = match b.vector(t, 0)? {
            Some((s, n)) => (0..n).map(|k| b.u32(s + 4 * k)).collect::<Result<Vec<_>, _>>()?,
            None => Vec::new(),
        };
        let bytes = b.slice(data, len).ok_or_else(|| format!("{name}: its data runs past the end"))?;
        let values: Vec<f32> = if ty == FLOAT16 {
            bytes.chunks_exact(2).map(|c| f16_to_f32(u16::from_le_bytes([c[0], c[1]]))).collect()
        } else {
            bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
        };
        if values.len() != shape.iter().product::<usize>() {
            return Err(format!("{name}: {} values for shape {shape:?}", values.len()));
        }
        out.insert(name, Initializer { dims: shape, values });
    }
    if out.is_empty() {
        return Err("no float weights in it".into());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn halves_widen_exactly() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x3555), 0.333_251_95);
        assert_eq!(f16_to_f32(0x0001), 2f32.powi(-24), "the smallest subnormal");
        assert_eq!(f16_to_f32(0x8000).to_bits(), (-0.0f32).to_bits());
        assert_eq!(f16_to_f32(0x7c00), f32::INFINITY);
        assert!(f16_to_f32(0x7e00).is_nan());
    }

    #[test]
    fn cut_or_foreign_bytes_are_errors_not_panics() {
        let model = crate::face_mesh::MODEL;
        assert!(weights(b"").is_err());
        assert!(weights(b"\0\0\0\0ONNX").is_err());
        for cut in [8, 64, 4096, model.len() / 2, model.len() - 1] {
            // Whatever survives the cut, reading it must not panic.
            let _ = weights(&model[..cut]);
        }
        let mut bad = model.to_vec();
        bad[0..4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(weights(&bad).is_err(), "a root offset past the end");
    }
}
