//! NumPy `.npy` (format 1.0) and `.npz` (a stored zip of `.npy` files, as `np.savez` writes) for
//! the PlaneRCNN and PlaneAE exports. Small enough to write directly; the zip container comes
//! from the `zip` crate.
use crate::error::{Error, Result};
use std::io::Write;

/// An array ready to be written: dtype descriptor, shape and little-endian bytes.
pub struct Array {
    pub descr: String,
    pub shape: Vec<usize>,
    pub data: Vec<u8>,
}

impl Array {
    pub fn f32(shape: &[usize], v: &[f32]) -> Array {
        Array { descr: "<f4".into(), shape: shape.to_vec(), data: v.iter().flat_map(|x| x.to_le_bytes()).collect() }
    }
    pub fn f64(shape: &[usize], v: &[f64]) -> Array {
        Array { descr: "<f8".into(), shape: shape.to_vec(), data: v.iter().flat_map(|x| x.to_le_bytes()).collect() }
    }
    pub fn u8(shape: &[usize], v: &[u8]) -> Array {
        Array { descr: "|u1".into(), shape: shape.to_vec(), data: v.to_vec() }
    }
    pub fn i32(shape: &[usize], v: &[i32]) -> Array {
        Array { descr: "<i4".into(), shape: shape.to_vec(), data: v.iter().flat_map(|x| x.to_le_bytes()).collect() }
    }
    pub fn i64(shape: &[usize], v: &[i64]) -> Array {
        Array { descr: "<i8".into(), shape: shape.to_vec(), data: v.iter().flat_map(|x| x.to_le_bytes()).collect() }
    }
    /// A 0-d unicode string (`np.array("...")`, dtype `<U n`).
    pub fn string(s: &str) -> Array {
        let n = s.chars().count().max(1);
        let mut data: Vec<u8> = s.chars().flat_map(|c| (c as u32).to_le_bytes()).collect();
        data.resize(n * 4, 0);
        Array { descr: format!("<U{n}"), shape: vec![], data }
    }

    pub fn to_npy(&self) -> Vec<u8> {
        let shape = match self.shape.len() {
            0 => "()".to_string(),
            1 => format!("({},)", self.shape[0]),
            _ => format!("({})", self.shape.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", ")),
        };
        header(&format!("{{'descr': '{}', 'fortran_order': False, 'shape': {shape}, }}", self.descr), &self.data)
    }
}

fn header(dict: &str, data: &[u8]) -> Vec<u8> {
    // Magic (6) + version (2) + length (2) + dict + padding + '\n', a multiple of 64.
    let unpadded = 10 + dict.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let len = dict.len() + pad + 1;
    let mut out = Vec::with_capacity(10 + len + data.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(len as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.extend(std::iter::repeat_n(b' ', pad));
    out.push(b'\n');
    out.extend_from_slice(data);
    out
}

/// An object `.npy` whose payload is a pickled list of lists of integer tuples: `np.load(...,
/// allow_pickle=True)` returns the Python list `[[(a, b, c), …], …]` (PlaneRCNN's `plane_info`).
pub fn pickled_tuple_lists(rows: &[Vec<Vec<i32>>]) -> Vec<u8> {
    // Pickle protocol 2: PROTO, EMPTY_LIST, MARK … APPENDS, TUPLE, BININT, STOP.
    let mut p = vec![0x80, 2, b']'];
    if !rows.is_empty() {
        p.push(b'(');
        for row in rows {
            p.push(b']');
            if !row.is_empty() {
                p.push(b'(');
                for t in row {
                    p.push(b'(');
                    for &v in t {
                        p.push(b'J');
                        p.extend_from_slice(&v.to_le_bytes());
                    }
                    p.push(b't');
                }
                p.push(b'e');
            }
        }
        p.push(b'e');
    }
    p.push(b'.');
    header(&format!("{{'descr': '|O', 'fortran_order': False, 'shape': ({},), }}", rows.len()), &p)
}

/// `np.savez`-style archive: stored (uncompressed) members `<name>.npy`, fixed time stamps.
pub fn npz(members: &[(&str, Array)]) -> Result<Vec<u8>> {
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = zip::write::FileOptions::default().compression_method(zip::CompressionMethod::Stored);
    let err = |e: String| Error::Invalid(format!("npz: {e}"));
    for (name, a) in members {
        zip.start_file(format!("{name}.npy"), options).map_err(|e| err(e.to_string()))?;
        zip.write_all(&a.to_npy()).map_err(|e| err(e.to_string()))?;
    }
    Ok(zip.finish().map_err(|e| err(e.to_string()))?.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_aligned_and_readable() {
        let b = Array::f32(&[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).to_npy();
        assert_eq!(&b[..8], b"\x93NUMPY\x01\x00");
        let len = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert_eq!((10 + len) % 64, 0);
        let dict = std::str::from_utf8(&b[10..10 + len]).unwrap();
        assert!(dict.starts_with("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }"));
        assert!(dict.ends_with('\n'));
        assert_eq!(b.len(), 10 + len + 24);
        assert_eq!(&b[10 + len..10 + len + 4], &1.0f32.to_le_bytes());
        let s = Array::string("ab");
        assert_eq!((s.descr.as_str(), s.data.len()), ("<U2", 8));
    }
}
