//! The binary codec of the hot-path messages: the only encode/decode in the project.
//!
//! Layout (little-endian): a 4-byte header `[0xF0, version = 1, kind, 0]`, then the fields of
//! the message in declaration order: `u32` robot numbers, `u64` ticks, sequence numbers and
//! versions, `f64` numbers. Sizes are fixed per kind; a payload of another size, another
//! header, a robot number of 0 or a non-finite number is refused with a [`DecodeError`]
//! (receivers drop and count it). The schema of each kind is in docs/fleet.md "Key expressions".

/// First header byte.
pub const MAGIC: u8 = 0xF0;
/// Codec version.
pub const VERSION: u8 = 1;
/// Header length.
pub const HEADER: usize = 4;

use crate::ids::RobotId;

/// Why a payload was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// Wrong length for the kind.
    #[error("payload of {got} bytes, expected {expected} for {schema}")]
    Length {
        /// Bytes received.
        got: usize,
        /// Bytes expected.
        expected: usize,
        /// Schema name.
        schema: &'static str,
    },
    /// Wrong magic, version or kind.
    #[error("bad header {0:02x?}: expected [f0, 01, kind {1}, 00]")]
    Header([u8; 4], u8),
    /// A field that must be finite is not.
    #[error("field {0} is not finite")]
    NonFinite(&'static str),
    /// A field is out of its range.
    #[error("field {field}: {reason}")]
    Range {
        /// Field.
        field: &'static str,
        /// Why.
        reason: String,
    },
    /// JSON payload did not parse.
    #[error("JSON: {0}")]
    Json(String),
}

/// A fixed-size binary message.
pub trait WireMessage: Sized {
    /// Kind byte of the header.
    const KIND: u8;
    /// Total encoded size in bytes (header included).
    const SIZE: usize;
    /// Schema name used as the Zenoh encoding schema, e.g. `formation/sensor/v1`.
    const SCHEMA: &'static str;
    /// Writes the fields (after the header) with `w`.
    fn write(&self, w: &mut Writer<'_>);
    /// Reads the fields (after the header) with `r`, validating them.
    fn read(r: &mut Reader<'_>) -> Result<Self, DecodeError>;

    /// Encodes into a fresh buffer of exactly [`Self::SIZE`] bytes.
    fn encode(&self) -> Vec<u8> {
        let mut buf = vec![0u8; Self::SIZE];
        self.encode_into(&mut buf);
        buf
    }

    /// Encodes into `buf` (at least [`Self::SIZE`] bytes), returning the bytes written.
    fn encode_into(&self, buf: &mut [u8]) -> usize {
        buf[..HEADER].copy_from_slice(&[MAGIC, VERSION, Self::KIND, 0]);
        let mut w = Writer { buf, at: HEADER };
        self.write(&mut w);
        debug_assert_eq!(w.at, Self::SIZE, "{} layout", Self::SCHEMA);
        w.at
    }

    /// Decodes and validates a payload.
    fn decode(bytes: &[u8]) -> Result<Self, DecodeError> {
        if bytes.len() != Self::SIZE {
            return Err(DecodeError::Length { got: bytes.len(), expected: Self::SIZE, schema: Self::SCHEMA });
        }
        let head = [bytes[0], bytes[1], bytes[2], bytes[3]];
        if head != [MAGIC, VERSION, Self::KIND, 0] {
            return Err(DecodeError::Header(head, Self::KIND));
        }
        Self::read(&mut Reader { buf: bytes, at: HEADER })
    }
}

/// Sequential little-endian writer.
pub struct Writer<'a> {
    buf: &'a mut [u8],
    at: usize,
}

impl<'a> Writer<'a> {
    /// A writer over `buf` that has written the header of `kind`.
    pub fn with_header(buf: &'a mut [u8], kind: u8) -> Self {
        buf[..HEADER].copy_from_slice(&[MAGIC, VERSION, kind, 0]);
        Self { buf, at: HEADER }
    }
    /// Writes a u32.
    pub fn u32(&mut self, v: u32) {
        self.buf[self.at..self.at + 4].copy_from_slice(&v.to_le_bytes());
        self.at += 4;
    }
    /// Writes a u64.
    pub fn u64(&mut self, v: u64) {
        self.buf[self.at..self.at + 8].copy_from_slice(&v.to_le_bytes());
        self.at += 8;
    }
    /// Writes an f64.
    pub fn f64(&mut self, v: f64) {
        self.buf[self.at..self.at + 8].copy_from_slice(&v.to_le_bytes());
        self.at += 8;
    }
    /// Writes a 2-vector.
    pub fn v2(&mut self, v: &nalgebra::Vector2<f64>) {
        self.f64(v[0]);
        self.f64(v[1]);
    }
}

/// Sequential little-endian reader (the length was checked before).
pub struct Reader<'a> {
    buf: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    /// A reader after a checked header of `kind` (the caller checks lengths before reading).
    pub fn after_header(bytes: &'a [u8], kind: u8) -> Result<Self, DecodeError> {
        if bytes.len() < HEADER {
            return Err(DecodeError::Length { got: bytes.len(), expected: HEADER, schema: "header" });
        }
        let head = [bytes[0], bytes[1], bytes[2], bytes[3]];
        if head != [MAGIC, VERSION, kind, 0] {
            return Err(DecodeError::Header(head, kind));
        }
        Ok(Self { buf: bytes, at: HEADER })
    }
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut a = [0u8; N];
        a.copy_from_slice(&self.buf[self.at..self.at + N]);
        self.at += N;
        a
    }
    /// Reads a u32.
    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    /// Reads a u64.
    pub fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    /// Reads a finite f64.
    pub fn f64(&mut self, field: &'static str) -> Result<f64, DecodeError> {
        let v = f64::from_le_bytes(self.take());
        if v.is_finite() { Ok(v) } else { Err(DecodeError::NonFinite(field)) }
    }
    /// Reads a finite 2-vector.
    pub fn v2(&mut self, field: &'static str) -> Result<nalgebra::Vector2<f64>, DecodeError> {
        Ok(nalgebra::Vector2::new(self.f64(field)?, self.f64(field)?))
    }
    /// Reads a robot number (1-based, non-zero).
    pub fn robot(&mut self, field: &'static str) -> Result<RobotId, DecodeError> {
        RobotId::new(self.u32() as usize)
            .ok_or_else(|| DecodeError::Range { field, reason: "robot numbers start at 1".into() })
    }
}

/// Parses a JSON payload into `T`, mapping errors to [`DecodeError::Json`].
pub fn decode_json<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, DecodeError> {
    serde_json::from_slice(bytes).map_err(|e| DecodeError::Json(e.to_string()))
}
