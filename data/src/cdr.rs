//! OMG CDR (XCDR1, "plain CDR") encoding as used by ROS 2 (`message_encoding = "cdr"` in MCAP).
//!
//! A serialized message starts with a 4-byte encapsulation header: `00 01 00 00` for CDR little
//! endian (`00 00 00 00` is big endian; ftq writes little endian and reads both). After the header
//! every primitive of size `n` (1, 2, 4 or 8 bytes) is aligned to a multiple of `n` counted from
//! the first byte *after* the header. Strings are a `u32` length that counts the terminating NUL,
//! the bytes, and the NUL. Sequences (`T[]`) are a `u32` element count followed by the elements;
//! fixed arrays (`T[N]`) have no count. Nested structs add no padding of their own.

use thiserror::Error;

/// A CDR decoding problem, with the byte offset (from the start of the message) where it occurred.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CdrError {
    #[error("message too short: needed {need} bytes at offset {offset}, only {len} in message")]
    Short {
        offset: usize,
        need: usize,
        len: usize,
    },
    #[error("unknown CDR encapsulation header {0:02x?} (expected CDR_LE 00 01 or CDR_BE 00 00)")]
    BadHeader([u8; 2]),
    #[error("string at offset {offset} is not NUL-terminated UTF-8")]
    BadString { offset: usize },
    #[error("field `{field}`: {msg}")]
    Invalid { field: &'static str, msg: String },
}

/// Encapsulation header for CDR little endian.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Serializer into a growing byte buffer (little endian).
///
/// The message may start anywhere in the buffer ([`CdrWriter::append_to`]), so a log writer can
/// serialize straight into the record it is building: alignment counts from the message start.
#[derive(Debug, Clone)]
pub struct CdrWriter {
    buf: Vec<u8>,
    /// Index of the encapsulation header in `buf`.
    start: usize,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// A writer holding just the encapsulation header.
    pub fn new() -> Self {
        Self::with_capacity(64)
    }

    /// Like [`CdrWriter::new`] with room for `cap` bytes.
    pub fn with_capacity(cap: usize) -> Self {
        Self::append_to(Vec::with_capacity(cap.max(4)))
    }

    /// Start a message at the end of `buf` (its bytes so far are kept and not part of the
    /// message); [`CdrWriter::into_bytes`] gives the buffer back.
    pub fn append_to(mut buf: Vec<u8>) -> Self {
        let start = buf.len();
        buf.extend_from_slice(&CDR_LE_HEADER);
        Self { buf, start }
    }

    /// Re-use the buffer: clear the message back to just the header.
    pub fn reset(&mut self) {
        self.buf.truncate(self.start + 4);
    }

    /// Reserve room for `n` more bytes (one allocation for a message of known size).
    pub fn reserve(&mut self, n: usize) {
        self.buf.reserve(n);
    }

    #[inline]
    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - self.start - 4;
        let pad = (n - pos % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }
    #[inline]
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    #[inline]
    pub fn bool(&mut self, v: bool) {
        self.buf.push(v as u8);
    }
    #[inline]
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    #[inline]
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    #[inline]
    pub fn f32(&mut self, v: f32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    #[inline]
    pub fn u64(&mut self, v: u64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    #[inline]
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A fixed array `float64[N]` (no length prefix).
    pub fn f64_array(&mut self, v: &[f64]) {
        for x in v {
            self.f64(*x);
        }
    }
    /// A sequence `float64[]`.
    pub fn f64_seq(&mut self, v: &[f64]) {
        self.u32(v.len() as u32);
        self.f64_array(v);
    }
    /// A string (length including NUL, bytes, NUL).
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    /// A sequence `uint8[]`.
    pub fn bytes(&mut self, b: &[u8]) {
        self.u32(b.len() as u32);
        self.buf.extend_from_slice(b);
    }
    /// Start a `uint8[]` of `n` bytes and return the slot to fill (avoids a copy).
    pub fn bytes_slot(&mut self, n: usize) -> &mut [u8] {
        self.u32(n as u32);
        let start = self.buf.len();
        self.buf.resize(start + n, 0);
        &mut self.buf[start..]
    }
    /// Length of the message so far (header included).
    pub fn message_len(&self) -> usize {
        self.buf.len() - self.start
    }
    /// The serialized message (header included).
    pub fn as_bytes(&self) -> &[u8] {
        &self.buf[self.start..]
    }
    /// The whole buffer: whatever preceded the message ([`CdrWriter::append_to`]), then the
    /// message.
    pub fn into_bytes(self) -> Vec<u8> {
        self.buf
    }
}

/// Deserializer over one serialized message (header included).
#[derive(Debug, Clone)]
pub struct CdrReader<'a> {
    data: &'a [u8],
    pos: usize,
    big_endian: bool,
}

impl<'a> CdrReader<'a> {
    /// Check the encapsulation header and position after it.
    pub fn new(data: &'a [u8]) -> Result<Self, CdrError> {
        if data.len() < 4 {
            return Err(CdrError::Short {
                offset: 0,
                need: 4,
                len: data.len(),
            });
        }
        let big_endian = match [data[0], data[1]] {
            [0x00, 0x01] => false,
            [0x00, 0x00] => true,
            other => return Err(CdrError::BadHeader(other)),
        };
        Ok(Self {
            data,
            pos: 4,
            big_endian,
        })
    }

    #[inline]
    fn align(&mut self, n: usize) {
        let rel = self.pos - 4;
        self.pos += (n - rel % n) % n;
    }

    #[inline]
    fn take(&mut self, n: usize) -> Result<&'a [u8], CdrError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.data.len());
        match end {
            Some(end) => {
                let s = &self.data[self.pos..end];
                self.pos = end;
                Ok(s)
            }
            None => Err(CdrError::Short {
                offset: self.pos,
                need: n,
                len: self.data.len(),
            }),
        }
    }

    #[inline]
    fn arr<const N: usize>(&mut self) -> Result<[u8; N], CdrError> {
        self.align(N);
        let s = self.take(N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        if self.big_endian {
            a.reverse();
        }
        Ok(a)
    }

    pub fn u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.take(1)?[0])
    }
    pub fn bool(&mut self) -> Result<bool, CdrError> {
        Ok(self.u8()? != 0)
    }
    pub fn u32(&mut self) -> Result<u32, CdrError> {
        Ok(u32::from_le_bytes(self.arr::<4>()?))
    }
    pub fn i32(&mut self) -> Result<i32, CdrError> {
        Ok(i32::from_le_bytes(self.arr::<4>()?))
    }
    pub fn f32(&mut self) -> Result<f32, CdrError> {
        Ok(f32::from_le_bytes(self.arr::<4>()?))
    }
    pub fn u64(&mut self) -> Result<u64, CdrError> {
        Ok(u64::from_le_bytes(self.arr::<8>()?))
    }
    pub fn f64(&mut self) -> Result<f64, CdrError> {
        Ok(f64::from_le_bytes(self.arr::<8>()?))
    }
    /// A fixed array `float64[N]`.
    pub fn f64_array<const N: usize>(&mut self) -> Result<[f64; N], CdrError> {
        let mut a = [0.0; N];
        for x in a.iter_mut() {
            *x = self.f64()?;
        }
        Ok(a)
    }
    /// A sequence `float64[]`.
    pub fn f64_seq(&mut self) -> Result<Vec<f64>, CdrError> {
        let n = self.u32()? as usize;
        // Each element needs 8 bytes: reject counts the message cannot hold before allocating.
        if n.saturating_mul(8) > self.data.len().saturating_sub(self.pos) + 8 {
            return Err(CdrError::Short {
                offset: self.pos,
                need: n * 8,
                len: self.data.len(),
            });
        }
        (0..n).map(|_| self.f64()).collect()
    }
    /// A string.
    pub fn string(&mut self) -> Result<&'a str, CdrError> {
        let n = self.u32()? as usize;
        let offset = self.pos;
        let s = self.take(n)?;
        if n == 0 {
            // Some writers emit length 0 for an empty string.
            return Ok("");
        }
        if s[n - 1] != 0 {
            return Err(CdrError::BadString { offset });
        }
        std::str::from_utf8(&s[..n - 1]).map_err(|_| CdrError::BadString { offset })
    }
    /// A sequence `uint8[]`, borrowed.
    pub fn bytes(&mut self) -> Result<&'a [u8], CdrError> {
        let n = self.u32()? as usize;
        self.take(n)
    }
    /// Byte offset of the cursor from the start of the message.
    pub fn position(&self) -> usize {
        self.pos
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_counts_from_after_the_header() {
        let mut w = CdrWriter::new();
        w.u8(7); // rel 0
        w.u32(1); // aligned to rel 4 -> 3 pad bytes
        w.u8(1); // rel 8
        w.f64(2.5); // aligned to rel 16
        w.string("ab"); // rel 24: len 3, 'a','b',0
        w.u64(9); // rel 31 -> pad to 32
        let b = w.as_bytes();
        assert_eq!(&b[..4], &CDR_LE_HEADER);
        assert_eq!(b.len(), 4 + 40);
        assert_eq!(&b[4 + 4..4 + 8], &1u32.to_le_bytes());
        assert_eq!(&b[4 + 16..4 + 24], &2.5f64.to_le_bytes());
        assert_eq!(&b[4 + 24..4 + 31], &[3, 0, 0, 0, b'a', b'b', 0]);
        let mut r = CdrReader::new(b).unwrap();
        assert_eq!(r.u8().unwrap(), 7);
        assert_eq!(r.u32().unwrap(), 1);
        assert_eq!(r.u8().unwrap(), 1);
        assert_eq!(r.f64().unwrap(), 2.5);
        assert_eq!(r.string().unwrap(), "ab");
        assert_eq!(r.u64().unwrap(), 9);
        assert!(matches!(r.u8(), Err(CdrError::Short { .. })));
    }

    #[test]
    fn big_endian_is_read() {
        let mut b = vec![0, 0, 0, 0];
        b.extend_from_slice(&0x01020304u32.to_be_bytes());
        let mut r = CdrReader::new(&b).unwrap();
        assert_eq!(r.u32().unwrap(), 0x01020304);
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(CdrReader::new(&[0, 1]).is_err());
        assert!(matches!(
            CdrReader::new(&[9, 9, 0, 0]),
            Err(CdrError::BadHeader(_))
        ));
        let mut w = CdrWriter::new();
        w.u32(1_000_000);
        let mut r = CdrReader::new(w.as_bytes()).unwrap();
        assert!(r.f64_seq().is_err());
        let mut r = CdrReader::new(w.as_bytes()).unwrap();
        assert!(r.bytes().is_err());
    }
}
