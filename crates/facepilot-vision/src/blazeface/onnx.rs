//! Reads the float initializers (the weights) of an ONNX file: just enough protobuf for
//! `ModelProto.graph.initializer[]` with `raw_data` or `float_data`, so the shipped model file
//! stays exactly as its package has it and no ONNX runtime is needed.

use std::collections::HashMap;

/// A weight tensor: its dims and values (row-major).
#[derive(Debug, Clone, PartialEq)]
pub struct Initializer {
    /// Dimensions.
    pub dims: Vec<usize>,
    /// Values.
    pub values: Vec<f32>,
}

/// The values of the weight `key` of a network's weights, checked to have the shape `dims`.
pub(crate) fn take(w: &HashMap<String, Initializer>, key: &str, dims: &[usize]) -> Result<Vec<f32>, String> {
    let t = w.get(key).ok_or_else(|| format!("no weight {key}"))?;
    if t.dims != dims {
        return Err(format!("{key} has shape {:?}, not {dims:?}", t.dims));
    }
    Ok(t.values.clone())
}

/// A protobuf field: number, and its payload (varint value, or bytes of a length-delimited or
/// fixed field).
enum Field<'a> {
    Varint(u64),
    Bytes(&'a [u8]),
}

struct Reader<'a> {
    buf: &'a [u8],
}

impl<'a> Reader<'a> {
    fn varint(&mut self) -> Result<u64, String> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let (&b, rest) = self.buf.split_first().ok_or("a truncated varint")?;
            self.buf = rest;
            v |= u64::from(b & 0x7f) << shift;
            if b & 0x80 == 0 {
                return Ok(v);
            }
        }
        Err("a varint longer than 10 bytes".into())
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        if n > self.buf.len() {
            return Err(format!("a field of {n} bytes with {} left", self.buf.len()));
        }
        let (head, rest) = self.buf.split_at(n);
        self.buf = rest;
        Ok(head)
    }

    fn next(&mut self) -> Result<Option<(u64, Field<'a>)>, String> {
        if self.buf.is_empty() {
            return Ok(None);
        }
        let key = self.varint()?;
        let field = match key & 7 {
            0 => Field::Varint(self.varint()?),
            1 => Field::Bytes(self.take(8)?),
            2 => {
                let n = usize::try_from(self.varint()?).map_err(|_| "a huge length")?;
                Field::Bytes(self.take(n)?)
            }
            5 => Field::Bytes(self.take(4)?),
            t => return Err(format!("wire type {t}, which ONNX files do not use")),
        };
        Ok(Some((key >> 3, field)))
    }
}

fn fields(buf: &[u8]) -> Reader<'_> {
    Reader { buf }
}

/// One `TensorProto`; `None` when it is not float32.
fn tensor(buf: &[u8]) -> Result<Option<(String, Initializer)>, String> {
    const FLOAT: u64 = 1;
    let (mut dims, mut data_type, mut name, mut raw, mut floats) = (Vec::new(), 0, String::new(), None, Vec::new());
    let mut r = fields(buf);
    while let Some((num, f)) = r.next()? {
        match (num, f) {
            (1, Field::Varint(d)) => dims.push(d as usize),
            (1, Field::Bytes(packed)) => {
                let mut p = fields(packed);
                while !p.buf.is_empty() {
                    dims.push(p.varint()? as usize);
                }
            }
            (2, Field::Varint(t)) => data_type = t,
            (4, Field::Bytes(b)) => {
                floats.extend(b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])));
            }
            (8, Field::Bytes(b)) => name = String::from_utf8_lossy(b).into_owned(),
            (9, Field::Bytes(b)) => raw = Some(b),
            _ => {}
        }
    }
    if data_type != FLOAT {
        return Ok(None);
    }
    let values = match raw {
        Some(b) => b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
        None => floats,
    };
    let want: usize = dims.iter().product();
    if values.len() != want {
        return Err(format!("{name}: {} values for dims {dims:?}", values.len()));
    }
    Ok(Some((name, Initializer { dims, values })))
}

/// The float32 initializers of an ONNX model, by name.
pub fn initializers(model: &[u8]) -> Result<HashMap<String, Initializer>, String> {
    let mut out = HashMap::new();
    let mut m = fields(model);
    while let Some((num, f)) = m.next()? {
        let (7, Field::Bytes(graph)) = (num, f) else { continue };
        let mut g = fields(graph);
        while let Some((num, f)) = g.next()? {
            if let (5, Field::Bytes(t)) = (num, f)
                && let Some((name, init)) = tensor(t)?
            {
                out.insert(name, init);
            }
        }
    }
    if out.is_empty() {
        return Err("no float weights in it (not an ONNX model?)".into());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A length-delimited field.
    fn len_field(num: u8, payload: &[u8]) -> Vec<u8> {
        let mut v = vec![(num << 3) | 2, payload.len() as u8];
        v.extend_from_slice(payload);
        v
    }

    #[test]
    fn reads_a_hand_made_model() {
        let mut t = vec![0x08, 2, 0x08, 3, 0x10, 1]; // dims 2, 3 (unpacked), FLOAT
        t.extend(len_field(8, b"w"));
        let raw: Vec<u8> = (0..6).flat_map(|i| (i as f32).to_le_bytes()).collect();
        t.extend(len_field(9, &raw));
        let mut ints = vec![0x0a, 1, 7, 0x10, 7]; // dims [7] packed, INT64: skipped
        ints.extend(len_field(8, b"shape"));
        let graph = [len_field(5, &t), len_field(5, &ints)].concat();
        let model = [vec![0x08, 7], len_field(7, &graph)].concat(); // ir_version, graph
        let w = initializers(&model).unwrap();
        assert_eq!(w.len(), 1);
        assert_eq!(w["w"], Initializer { dims: vec![2, 3], values: vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0] });
    }

    #[test]
    fn cut_or_foreign_bytes_are_errors_not_panics() {
        assert!(initializers(b"").is_err());
        assert!(initializers(&[0x3a, 0x7f, 1, 2]).is_err(), "a graph longer than the file");
        assert!(initializers(&[0x0b]).is_err(), "wire type 3");
        assert!(initializers(&[0x08, 0xff]).is_err(), "a cut varint");
    }
}
