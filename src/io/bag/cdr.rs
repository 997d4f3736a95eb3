//! The CDR encoding of ROS 2 messages (OMG XCDR1 as rosbag2 stores it), by hand for the few
//! message types posefm reads and writes: a 4-byte encapsulation header (0x00 0x01 little
//! endian, 0x00 0x00 big endian, then two option bytes), then the fields in order, each
//! primitive aligned to its own size (at most 8) counted from the end of the header; strings
//! are a u32 length including the terminating NUL, then the bytes; sequences a u32 count, then
//! the elements; fixed arrays only the elements.

/// Why a message does not parse: what was being read and at which byte of the message.
pub type CdrResult<T> = std::result::Result<T, String>;

/// Reads the fields of one CDR message in order.
pub struct CdrReader<'a> {
    bytes: &'a [u8],
    /// Position in `bytes`; alignment counts from [`HEADER`] bytes on.
    pos: usize,
    little_endian: bool,
}

/// The encapsulation header's length.
const HEADER: usize = 4;

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header (plain CDR, either byte order).
    pub fn new(bytes: &'a [u8]) -> CdrResult<Self> {
        let little_endian = match bytes {
            [0, 1, _, _, ..] => true,
            [0, 0, _, _, ..] => false,
            [a, b, _, _, ..] => {
                return Err(format!(
                    "CDR: encapsulation 0x{a:02x}{b:02x} is not plain CDR (0x0000 or 0x0001)"
                ))
            }
            _ => {
                return Err(format!(
                    "CDR: {} bytes, too short for the encapsulation header",
                    bytes.len()
                ))
            }
        };
        Ok(CdrReader {
            bytes,
            pos: HEADER,
            little_endian,
        })
    }

    /// The next `n` bytes, after padding to a multiple of `align`.
    fn take(&mut self, n: usize, align: usize, what: &str) -> CdrResult<&'a [u8]> {
        let start = HEADER + (self.pos - HEADER).div_ceil(align) * align;
        match start.checked_add(n).filter(|&end| end <= self.bytes.len()) {
            Some(end) => {
                self.pos = end;
                Ok(&self.bytes[start..end])
            }
            None => Err(format!(
                "CDR: the message ends at byte {} before {what} (at byte {start}, {n} bytes)",
                self.bytes.len()
            )),
        }
    }

    fn array<const N: usize>(&mut self, what: &str) -> CdrResult<[u8; N]> {
        let mut b: [u8; N] = self.take(N, N, what)?.try_into().expect("N bytes taken");
        if !self.little_endian {
            b.reverse();
        }
        Ok(b)
    }

    pub fn u8(&mut self, what: &str) -> CdrResult<u8> {
        Ok(self.take(1, 1, what)?[0])
    }

    pub fn u32(&mut self, what: &str) -> CdrResult<u32> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    pub fn i32(&mut self, what: &str) -> CdrResult<i32> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }

    pub fn f64(&mut self, what: &str) -> CdrResult<f64> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }

    /// A sequence's or string's length, checked against the bytes left (`size` bytes each).
    fn length(&mut self, size: usize, what: &str) -> CdrResult<usize> {
        let n = self.u32(what)? as usize;
        let left = self.bytes.len() - self.pos;
        if n.saturating_mul(size) > left {
            return Err(format!(
                "CDR: {what} claims {n} element(s) of {size} byte(s) at byte {}, but only {left} bytes follow",
                self.pos - 4
            ));
        }
        Ok(n)
    }

    pub fn string(&mut self, what: &str) -> CdrResult<String> {
        let n = self.length(1, what)?;
        let at = self.pos;
        let bytes = self.take(n, 1, what)?;
        // The length counts a terminating NUL; tolerate writers that leave it out.
        let text = bytes.strip_suffix(&[0]).unwrap_or(bytes);
        String::from_utf8(text.to_vec())
            .map_err(|_| format!("CDR: {what} at byte {at} is not UTF-8"))
    }

    /// A `uint8[]` field, borrowed.
    pub fn bytes(&mut self, what: &str) -> CdrResult<&'a [u8]> {
        let n = self.length(1, what)?;
        self.take(n, 1, what)
    }

    pub fn f64_seq(&mut self, what: &str) -> CdrResult<Vec<f64>> {
        let n = self.length(8, what)?;
        (0..n).map(|_| self.f64(what)).collect()
    }

    pub fn f64_array<const N: usize>(&mut self, what: &str) -> CdrResult<[f64; N]> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(what)?;
        }
        Ok(out)
    }
}

/// Writes a little-endian CDR message field by field.
pub struct CdrWriter {
    bytes: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    pub fn new() -> Self {
        CdrWriter {
            bytes: vec![0, 1, 0, 0],
        }
    }

    /// A primitive, aligned to its size.
    fn put(&mut self, b: &[u8]) {
        let align = b.len();
        let padded = HEADER + (self.bytes.len() - HEADER).div_ceil(align) * align;
        self.bytes.resize(padded, 0);
        self.bytes.extend_from_slice(b);
    }

    pub fn u8(&mut self, v: u8) {
        self.put(&[v]);
    }

    pub fn u32(&mut self, v: u32) {
        self.put(&v.to_le_bytes());
    }

    pub fn i32(&mut self, v: i32) {
        self.put(&v.to_le_bytes());
    }

    pub fn f64(&mut self, v: f64) {
        self.put(&v.to_le_bytes());
    }

    pub fn f64s(&mut self, v: &[f64]) {
        v.iter().for_each(|x| self.f64(*x));
    }

    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.bytes.extend_from_slice(s.as_bytes());
        self.bytes.push(0);
    }

    /// A `uint8[]` field.
    pub fn bytes(&mut self, b: &[u8]) {
        self.u32(b.len() as u32);
        self.bytes.extend_from_slice(b);
    }

    pub fn finish(self) -> Vec<u8> {
        self.bytes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_counts_from_after_the_header() {
        let mut w = CdrWriter::new();
        w.string("ab"); // length 3 at 4..8, "ab\0" at 8..11
        w.f64(1.5); // padded to 16 (offset 12 after the header is a multiple of 8)
        w.u32(7);
        let b = w.finish();
        assert_eq!(&b[..11], &[0, 1, 0, 0, 3, 0, 0, 0, b'a', b'b', 0]);
        assert_eq!(&b[11..12], &[0]);
        assert_eq!(b.len(), 12 + 8 + 4);
        let mut r = CdrReader::new(&b).unwrap();
        assert_eq!(r.string("s").unwrap(), "ab");
        assert_eq!(r.f64("x").unwrap(), 1.5);
        assert_eq!(r.u32("n").unwrap(), 7);
        assert!(r
            .u8("past the end")
            .unwrap_err()
            .contains("ends at byte 24"));
    }

    #[test]
    fn big_endian_and_bad_lengths() {
        // Big-endian: u32 0x01020304, then a sequence claiming 1000 bytes.
        let b = [0, 0, 0, 0, 1, 2, 3, 4, 0, 0, 3, 232, 9];
        let mut r = CdrReader::new(&b).unwrap();
        assert_eq!(r.u32("n").unwrap(), 0x0102_0304);
        assert_eq!(
            r.bytes("data").unwrap_err(),
            "CDR: data claims 1000 element(s) of 1 byte(s) at byte 8, but only 1 bytes follow"
        );
        assert_eq!(
            CdrReader::new(&[0x10, 0x01, 0, 0]).err().unwrap(),
            "CDR: encapsulation 0x1001 is not plain CDR (0x0000 or 0x0001)"
        );
        assert!(CdrReader::new(&[0, 1]).is_err());
    }
}
