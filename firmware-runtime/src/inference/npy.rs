//! A minimal reader for numpy `.npy` files (format 1.0/2.0/3.0, little-endian float32, C order):
//! the reference tensors written by `train export`.

use std::path::{Path, PathBuf};

/// A float32 array read from a `.npy` file.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    /// Shape, C order.
    pub shape: Vec<usize>,
    /// Values, C order.
    pub data: Vec<f32>,
}

/// Why a `.npy` file could not be read.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {detail} (reference tensors must be float32 '<f4', C order, numpy .npy; re-export with `python -m train export`)")]
pub struct NpyError {
    /// The file.
    pub path: PathBuf,
    /// What was wrong.
    pub detail: String,
}

fn header_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let at = header.find(&format!("'{key}'"))?;
    let rest = &header[at + key.len() + 2..];
    let colon = rest.find(':')?;
    Some(rest[colon + 1..].trim_start())
}

/// Parse `.npy` bytes.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<NpyArray, NpyError> {
    let err = |detail: String| NpyError { path: path.to_path_buf(), detail };
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(err("not a .npy file (magic missing)".into()));
    }
    let major = bytes[6];
    let (header_len, start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        _ => return Err(err(format!("unsupported .npy version {major}"))),
    };
    let header = bytes.get(start..start + header_len).ok_or_else(|| err("truncated header".into()))?;
    let header = std::str::from_utf8(header).map_err(|_| err("header is not text".into()))?;
    let descr = header_value(header, "descr").ok_or_else(|| err("no 'descr' in header".into()))?;
    if !(descr.starts_with("'<f4'") || descr.starts_with("'float32'")) {
        return Err(err(format!("dtype {} is not '<f4'", descr.split(',').next().unwrap_or(descr))));
    }
    let fortran = header_value(header, "fortran_order").ok_or_else(|| err("no 'fortran_order'".into()))?;
    if !fortran.starts_with("False") {
        return Err(err("fortran_order is True".into()));
    }
    let shape_text = header_value(header, "shape").ok_or_else(|| err("no 'shape'".into()))?;
    let open = shape_text.find('(').ok_or_else(|| err("shape is not a tuple".into()))?;
    let close = shape_text.find(')').ok_or_else(|| err("shape is not a tuple".into()))?;
    let shape = shape_text[open + 1..close]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| err(format!("bad dimension {s:?}"))))
        .collect::<Result<Vec<_>, _>>()?;
    let count: usize = shape.iter().product();
    let body = &bytes[start + header_len..];
    if body.len() != count * 4 {
        return Err(err(format!("{} data bytes for shape {shape:?} (need {})", body.len(), count * 4)));
    }
    let data = body.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    Ok(NpyArray { shape, data })
}

/// Read a `.npy` file.
pub fn read(path: &Path) -> Result<NpyArray, NpyError> {
    let bytes = std::fs::read(path).map_err(|e| NpyError { path: path.to_path_buf(), detail: e.to_string() })?;
    parse(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_a_v1_float32_file() {
        let header = "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }";
        let mut padded = header.to_string();
        while !(10 + padded.len() + 1).is_multiple_of(64) {
            padded.push(' ');
        }
        padded.push('\n');
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(padded.len() as u16).to_le_bytes());
        bytes.extend_from_slice(padded.as_bytes());
        for v in [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.5] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        let a = parse(Path::new("t.npy"), &bytes).unwrap();
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(a.data[5], 6.5);
    }
}
