//! OMG CDR as ROS 2 writes it: a 4-byte encapsulation header, then primitives aligned to their
//! size relative to the first byte after the header.
//!
//! Supported representations: XCDR1 (`CDR_BE` = `00 00`, `CDR_LE` = `00 01`; 8-byte primitives
//! aligned to 8) and plain XCDR2 (`CDR2_BE` = `00 06`, `CDR2_LE` = `00 07`; alignment capped at
//! 4). Strings are a `u32` length that counts a trailing NUL, the bytes, then the NUL; sequences
//! are a `u32` element count then the elements.
//!
//! [`CdrWriter`] is the encoder the tests use to build rosbag2-style recordings.
//!
//! ```
//! use membrane_sensors::record::cdr::{CdrReader, CdrWriter};
//!
//! let mut w = CdrWriter::new_le();
//! w.u8(7);
//! w.f64(1.5); // aligned to 8 after the header: 7 padding bytes
//! let bytes = w.finish();
//! assert_eq!(bytes.len(), 4 + 16);
//! let mut r = CdrReader::new(&bytes).unwrap();
//! assert_eq!(r.u8().unwrap(), 7);
//! assert_eq!(r.f64().unwrap(), 1.5);
//! ```

/// Byte order of a CDR payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endian {
    /// Big endian.
    Big,
    /// Little endian.
    Little,
}

/// A CDR decoding failure: what was being read and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CdrError(pub String);

impl std::fmt::Display for CdrError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Result of CDR decoding.
pub type CdrResult<T> = std::result::Result<T, CdrError>;

/// Reads CDR primitives from one encapsulated payload, with bounds checks on every read.
pub struct CdrReader<'a> {
    /// The payload after the 4-byte encapsulation header.
    buf: &'a [u8],
    pos: usize,
    endian: Endian,
    /// Largest alignment applied (8 for XCDR1, 4 for XCDR2).
    max_align: usize,
}

impl<'a> CdrReader<'a> {
    /// Parses the encapsulation header and positions the reader after it.
    pub fn new(bytes: &'a [u8]) -> CdrResult<Self> {
        if bytes.len() < 4 {
            return Err(CdrError(format!(
                "payload of {} bytes has no 4-byte encapsulation header",
                bytes.len()
            )));
        }
        let (endian, max_align) = match (bytes[0], bytes[1]) {
            (0, 0) => (Endian::Big, 8),
            (0, 1) => (Endian::Little, 8),
            (0, 6) => (Endian::Big, 4),
            (0, 7) => (Endian::Little, 4),
            (a, b) => {
                return Err(CdrError(format!(
                    "unsupported CDR representation 0x{a:02x}{b:02x}"
                )));
            }
        };
        Ok(Self {
            buf: &bytes[4..],
            pos: 0,
            endian,
            max_align,
        })
    }

    /// The payload's byte order.
    pub fn endian(&self) -> Endian {
        self.endian
    }

    fn align(&mut self, size: usize) {
        let a = size.min(self.max_align);
        self.pos = self.pos.div_ceil(a) * a;
    }

    fn take(&mut self, n: usize, what: &str) -> CdrResult<&'a [u8]> {
        let left = self.buf.len().saturating_sub(self.pos);
        if n > left {
            return Err(CdrError(format!(
                "{what}: needs {n} bytes at offset {}, {left} left",
                self.pos
            )));
        }
        let out = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(out)
    }

    fn prim<const N: usize>(&mut self, what: &str) -> CdrResult<[u8; N]> {
        self.align(N);
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N, what)?);
        if self.endian == Endian::Big {
            out.reverse();
        }
        // `out` is now little endian.
        Ok(out)
    }

    /// Reads a `uint8` (also `bool`, `char`).
    pub fn u8(&mut self) -> CdrResult<u8> {
        Ok(self.take(1, "uint8")?[0])
    }

    /// Reads a `uint32`.
    pub fn u32(&mut self) -> CdrResult<u32> {
        self.prim("uint32").map(u32::from_le_bytes)
    }

    /// Reads an `int32`.
    pub fn i32(&mut self) -> CdrResult<i32> {
        self.prim("int32").map(i32::from_le_bytes)
    }

    /// Reads a `float64`.
    pub fn f64(&mut self) -> CdrResult<f64> {
        self.prim("float64").map(f64::from_le_bytes)
    }

    /// Reads a string (length with NUL, bytes, NUL).
    pub fn string(&mut self) -> CdrResult<String> {
        let n = self.u32()? as usize;
        let bytes = self.take(n, "string")?;
        let text = match bytes.split_last() {
            Some((0, text)) => text,
            // Some encoders omit the NUL; an empty string may be length 0.
            _ => bytes,
        };
        String::from_utf8(text.to_vec()).map_err(|_| CdrError("string is not UTF-8".to_owned()))
    }

    /// Reads a `uint8[]` sequence without copying.
    pub fn bytes(&mut self) -> CdrResult<&'a [u8]> {
        let n = self.u32()? as usize;
        self.take(n, "uint8[] data")
    }

    /// Reads a `float64[]` sequence.
    pub fn f64_seq(&mut self) -> CdrResult<Vec<f64>> {
        let n = self.u32()? as usize;
        // Bound the allocation by the bytes actually present.
        if n > self.buf.len().saturating_sub(self.pos) / 8 {
            return Err(CdrError(format!(
                "float64[] of {n} elements exceeds the payload"
            )));
        }
        (0..n).map(|_| self.f64()).collect()
    }

    /// Reads a fixed-size `float64[N]` array (no length prefix).
    pub fn f64_array<const N: usize>(&mut self) -> CdrResult<[f64; N]> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64()?;
        }
        Ok(out)
    }

    /// Bytes left after the current position.
    pub fn remaining(&self) -> usize {
        self.buf.len().saturating_sub(self.pos)
    }

    /// Reads a sequence's element count and checks that `count * min_element_bytes` fits in
    /// the bytes left, so that no allocation is sized by a lying count.
    pub fn seq_len(&mut self, min_element_bytes: usize, what: &str) -> CdrResult<usize> {
        let n = self.u32()? as usize;
        if n.saturating_mul(min_element_bytes.max(1)) > self.remaining() {
            return Err(CdrError(format!(
                "{what}: {n} elements exceed the {} bytes left",
                self.remaining()
            )));
        }
        Ok(n)
    }

    /// Reads a `string[]` sequence.
    pub fn string_seq(&mut self) -> CdrResult<Vec<String>> {
        // Every string is at least its 4-byte length.
        let n = self.seq_len(4, "string[]")?;
        (0..n).map(|_| self.string()).collect()
    }
}

/// Writes CDR payloads (the test-side encoder for rosbag2-style recordings).
#[derive(Debug, Clone)]
pub struct CdrWriter {
    header: [u8; 4],
    buf: Vec<u8>,
    endian: Endian,
    max_align: usize,
}

impl CdrWriter {
    /// An XCDR1 little-endian payload (`CDR_LE`), what ROS 2 writes on x86 and ARM.
    pub fn new_le() -> Self {
        Self::new(Endian::Little, false)
    }

    /// An XCDR1 big-endian payload (`CDR_BE`).
    pub fn new_be() -> Self {
        Self::new(Endian::Big, false)
    }

    /// A payload in the given byte order, XCDR1 or (`xcdr2`) plain XCDR2.
    pub fn new(endian: Endian, xcdr2: bool) -> Self {
        let id = match (endian, xcdr2) {
            (Endian::Big, false) => 0,
            (Endian::Little, false) => 1,
            (Endian::Big, true) => 6,
            (Endian::Little, true) => 7,
        };
        Self {
            header: [0, id, 0, 0],
            buf: Vec::new(),
            endian,
            max_align: if xcdr2 { 4 } else { 8 },
        }
    }

    fn align(&mut self, size: usize) {
        let a = size.min(self.max_align);
        let padded = self.buf.len().div_ceil(a) * a;
        self.buf.resize(padded, 0);
    }

    fn prim<const N: usize>(&mut self, mut le: [u8; N]) {
        self.align(N);
        if self.endian == Endian::Big {
            le.reverse();
        }
        self.buf.extend_from_slice(&le);
    }

    /// Writes a `uint8`.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    /// Writes a `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.prim(v.to_le_bytes());
    }

    /// Writes an `int32`.
    pub fn i32(&mut self, v: i32) {
        self.prim(v.to_le_bytes());
    }

    /// Writes a `float64`.
    pub fn f64(&mut self, v: f64) {
        self.prim(v.to_le_bytes());
    }

    /// Writes a string with its NUL.
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// Writes a `uint8[]` sequence.
    pub fn bytes(&mut self, data: &[u8]) {
        self.u32(data.len() as u32);
        self.buf.extend_from_slice(data);
    }

    /// Writes a `float64[]` sequence.
    pub fn f64_seq(&mut self, values: &[f64]) {
        self.u32(values.len() as u32);
        for &v in values {
            self.f64(v);
        }
    }

    /// Writes a fixed-size `float64[N]` array.
    pub fn f64_array(&mut self, values: &[f64]) {
        for &v in values {
            self.f64(v);
        }
    }

    /// Writes a sequence's element count (the elements follow).
    pub fn seq_len(&mut self, n: usize) {
        self.u32(n as u32);
    }

    /// Writes a `string[]` sequence.
    pub fn string_seq(&mut self, values: &[String]) {
        self.seq_len(values.len());
        for v in values {
            self.string(v);
        }
    }

    /// The encapsulation header followed by the payload.
    pub fn finish(self) -> Vec<u8> {
        let mut out = self.header.to_vec();
        out.extend_from_slice(&self.buf);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn little_endian_layout_is_byte_exact() {
        let mut w = CdrWriter::new_le();
        w.i32(-2);
        w.string("ab");
        w.f64(1.0);
        let bytes = w.finish();
        let expected: Vec<u8> = [
            &[0x00, 0x01, 0x00, 0x00][..],
            &[0xfe, 0xff, 0xff, 0xff],    // int32 -2 at offset 0
            &[3, 0, 0, 0, b'a', b'b', 0], // string at 4, ends at 11
            &[0; 5],                      // pad to 16
            &1.0f64.to_le_bytes(),
        ]
        .concat();
        assert_eq!(bytes, expected);
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.i32().unwrap(), -2);
        assert_eq!(r.string().unwrap(), "ab");
        assert_eq!(r.f64().unwrap(), 1.0);
    }

    #[test]
    fn big_endian_and_xcdr2_alignment() {
        let mut w = CdrWriter::new_be();
        w.u8(1);
        w.u32(0x0102_0304);
        let bytes = w.finish();
        assert_eq!(bytes, [0, 0, 0, 0, 1, 0, 0, 0, 1, 2, 3, 4]);
        let mut w = CdrWriter::new(Endian::Little, true);
        w.u8(1);
        w.f64(2.0);
        let bytes = w.finish();
        // XCDR2 aligns 8-byte values to 4 only.
        assert_eq!(bytes.len(), 4 + 4 + 8);
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.u8().unwrap(), 1);
        assert_eq!(r.f64().unwrap(), 2.0);
    }

    #[test]
    fn short_or_lying_payloads_are_errors() {
        assert!(CdrReader::new(&[0, 1]).is_err());
        assert!(CdrReader::new(&[0, 9, 0, 0]).is_err());
        let mut r = CdrReader::new(&[0, 1, 0, 0, 0xff, 0xff, 0xff, 0xff]).unwrap();
        assert!(r.bytes().is_err());
        let mut r = CdrReader::new(&[0, 1, 0, 0, 0xff, 0xff, 0xff, 0x7f]).unwrap();
        assert!(r.f64_seq().is_err());
        let mut r = CdrReader::new(&[0, 1, 0, 0, 2, 0, 0, 0, 1, 0, 0, 0]).unwrap();
        assert!(r.string_seq().is_err());
    }

    #[test]
    fn string_sequences_round_trip() {
        let names = vec!["a".to_owned(), String::new(), "joint_1".to_owned()];
        let mut w = CdrWriter::new_be();
        w.string_seq(&names);
        w.f64(3.0);
        let bytes = w.finish();
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.string_seq().unwrap(), names);
        assert_eq!(r.f64().unwrap(), 3.0);
        assert_eq!(r.remaining(), 0);
    }
}
