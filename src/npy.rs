//! NumPy `.npy` (format 1.0, little-endian) writing: what users load with `numpy.load`.

use std::io::Write;

/// An element type `.npy` can describe.
pub trait NpyElement: bytemuck::Pod {
    /// The dtype string, e.g. `<f4`.
    const DESCR: &'static str;
}

impl NpyElement for f32 {
    const DESCR: &'static str = "<f4";
}
impl NpyElement for u8 {
    const DESCR: &'static str = "|u1";
}
impl NpyElement for i32 {
    const DESCR: &'static str = "<i4";
}

/// The header of a C-ordered array of `shape`, padded so the data starts at a multiple of 64.
pub fn header<T: NpyElement>(shape: &[usize]) -> Vec<u8> {
    header_with_descr(T::DESCR, shape)
}

/// [`header`] for the dtype string `descr` (e.g. `<f8`).
pub fn header_with_descr(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let mut dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    let unpadded = 10 + dict.len() + 1;
    dict.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    dict.push('\n');
    let mut out = Vec::with_capacity(10 + dict.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

/// Writes `data` (C order, `shape`) as an `.npy` stream. Little-endian hosts only (x86, ARM).
pub fn write<T: NpyElement>(
    mut out: impl Write,
    shape: &[usize],
    data: &[T],
) -> std::io::Result<()> {
    let cells = shape.iter().product::<usize>();
    if cells != data.len() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!(
                "an array of shape {shape:?} has {cells} values, and {} were given",
                data.len()
            ),
        ));
    }
    out.write_all(&header::<T>(shape))?;
    out.write_all(bytemuck::cast_slice(data))?;
    out.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_aligned_and_readable() {
        let h = header::<f32>(&[3, 5]);
        assert_eq!(h.len() % 64, 0);
        assert_eq!(&h[..8], b"\x93NUMPY\x01\x00");
        let len = u16::from_le_bytes([h[8], h[9]]) as usize;
        assert_eq!(len + 10, h.len());
        let text = std::str::from_utf8(&h[10..]).unwrap();
        assert!(text.starts_with("{'descr': '<f4', 'fortran_order': False, 'shape': (3, 5), }"));
        assert!(text.ends_with('\n'));
    }

    #[test]
    fn a_shape_that_does_not_match_the_data_is_an_error_and_writes_nothing() {
        let mut out = Vec::new();
        let e = write(&mut out, &[2, 3], &[0f32; 5]).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidInput);
        assert!(e.to_string().contains("[2, 3]"), "{e}");
        assert!(out.is_empty());
    }
}
