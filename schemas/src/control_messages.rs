//! The control plane's messages: [`ControlRequest`] and [`ControlResponse`], exchanged
//! over iceoryx2 request–response on the `control` service.
//!
//! Text travels in fixed `[u8; N]` fields as NUL-padded UTF-8: the text fills
//! the first bytes, every byte after it is 0, and a text of exactly N bytes
//! has no terminator (C peers: use `strnlen(field, N)`).

use core::fmt;
use core::str::Utf8Error;

use iceoryx2::prelude::ZeroCopySend;

use crate::SCHEMA_VERSION;

/// Values of [`ControlRequest::op`]. 0 is never sent.
pub mod op {
    /// Freeze the plant; the loop keeps publishing with `flags::PAUSED`.
    pub const PAUSE: u32 = 1;
    /// Continue after a PAUSE.
    pub const RESUME: u32 = 2;
    /// Return the plant to its initial conditions and clear a fault.
    pub const RESET: u32 = 3;
    /// Set the config key `key` (e.g. `plant.m_a`) to the text `value`.
    pub const SET: u32 = 4;
    /// Ask for a one-line status summary in the response message.
    pub const STATUS: u32 = 5;
}

/// Why a text does not fit a fixed text field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TextError {
    /// The text is `len` bytes of UTF-8, the field holds `capacity`.
    TooLong { len: usize, capacity: usize },
    /// The text contains a NUL byte at byte `at`, which would end it early.
    InteriorNul { at: usize },
}

impl fmt::Display for TextError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::TooLong { len, capacity } => {
                write!(f, "text is {len} bytes, the field holds {capacity}")
            }
            Self::InteriorNul { at } => write!(f, "text contains a NUL byte at byte {at}"),
        }
    }
}

impl core::error::Error for TextError {}

/// A control-plane request, client → server.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("vibroplant::ControlRequest")]
pub struct ControlRequest {
    /// Wire contract version, [`SCHEMA_VERSION`]. Unit: none.
    pub schema_version: u32,
    /// One of [`op`]. Unit: enum.
    pub op: u32,
    /// Config key for [`op::SET`], e.g. `plant.m_a`; NUL-padded UTF-8.
    /// Unit: text.
    pub key: [u8; 64],
    /// Value for [`op::SET`] as text, e.g. `12.5`; NUL-padded UTF-8.
    /// Unit: text (the key's unit).
    pub value: [u8; 64],
}

const _: () = assert!(size_of::<ControlRequest>() == 136);
const _: () = assert!(align_of::<ControlRequest>() == 4);

impl ControlRequest {
    /// A request for `op` with empty key and value (PAUSE, RESUME, RESET, STATUS).
    pub const fn new(op: u32) -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            op,
            key: [0; 64],
            value: [0; 64],
        }
    }

    /// A [`op::SET`] request; fails if `key` or `value` does not fit 64 bytes.
    pub const fn set_config(key: &str, value: &str) -> Result<Self, TextError> {
        let mut request = Self::new(op::SET);
        request.key = match encode(key) {
            Ok(bytes) => bytes,
            Err(e) => return Err(e),
        };
        request.value = match encode(value) {
            Ok(bytes) => bytes,
            Err(e) => return Err(e),
        };
        Ok(request)
    }

    /// Replaces the key; on error the request is unchanged.
    pub const fn set_key(&mut self, key: &str) -> Result<(), TextError> {
        match encode(key) {
            Ok(bytes) => {
                self.key = bytes;
                Ok(())
            }
            Err(e) => Err(e),
        }
    }

    /// Replaces the value; on error the request is unchanged.
    pub const fn set_value(&mut self, value: &str) -> Result<(), TextError> {
        match encode(value) {
            Ok(bytes) => {
                self.value = bytes;
                Ok(())
            }
            Err(e) => Err(e),
        }
    }

    /// The key up to its first NUL; fails if a peer sent invalid UTF-8.
    pub const fn key(&self) -> Result<&str, Utf8Error> {
        decode(&self.key)
    }

    /// The value up to its first NUL; fails if a peer sent invalid UTF-8.
    pub const fn value(&self) -> Result<&str, Utf8Error> {
        decode(&self.value)
    }
}

/// The answer to one [`ControlRequest`], server → client.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("vibroplant::ControlResponse")]
pub struct ControlResponse {
    /// Wire contract version, [`SCHEMA_VERSION`]. Unit: none.
    pub schema_version: u32,
    /// 1 if the request was carried out, 0 if not. Unit: bool.
    pub ok: u32,
    /// Human-readable result or error, NUL-padded UTF-8. Unit: text.
    pub message: [u8; 192],
}

const _: () = assert!(size_of::<ControlResponse>() == 200);
const _: () = assert!(align_of::<ControlResponse>() == 4);

impl ControlResponse {
    /// A success carrying `message`, cut to fit (see [`Self::set_message`]).
    pub const fn success(message: &str) -> Self {
        Self::new(true, message)
    }

    /// A failure carrying `message`, cut to fit (see [`Self::set_message`]).
    pub const fn failure(message: &str) -> Self {
        Self::new(false, message)
    }

    const fn new(ok: bool, message: &str) -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            ok: ok as u32,
            message: encode_truncated(message),
        }
    }

    /// Whether the request was carried out.
    pub const fn is_ok(&self) -> bool {
        self.ok != 0
    }

    /// Replaces the message. Unlike keys and values, a message never fails:
    /// it is cut at its first NUL and at the last whole UTF-8 character that
    /// fits 192 bytes.
    pub const fn set_message(&mut self, message: &str) {
        self.message = encode_truncated(message);
    }

    /// The message up to its first NUL; fails if a peer sent invalid UTF-8.
    pub const fn message(&self) -> Result<&str, Utf8Error> {
        decode(&self.message)
    }
}

/// `text` as a NUL-padded field, or why it does not fit.
const fn encode<const N: usize>(text: &str) -> Result<[u8; N], TextError> {
    let bytes = text.as_bytes();
    if bytes.len() > N {
        return Err(TextError::TooLong {
            len: bytes.len(),
            capacity: N,
        });
    }
    let mut field = [0; N];
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == 0 {
            return Err(TextError::InteriorNul { at: i });
        }
        field[i] = bytes[i];
        i += 1;
    }
    Ok(field)
}

/// `text` as a NUL-padded field, cut at its first NUL and at the last whole
/// character that fits.
const fn encode_truncated<const N: usize>(text: &str) -> [u8; N] {
    let bytes = text.as_bytes();
    let mut len = 0;
    while len < bytes.len() && bytes[len] != 0 {
        len += 1;
    }
    if len > N {
        len = N;
        // Back off over UTF-8 continuation bytes (0b10xx_xxxx) so the cut
        // never splits a character.
        while len > 0 && bytes[len] & 0xC0 == 0x80 {
            len -= 1;
        }
    }
    let mut field = [0; N];
    let mut i = 0;
    while i < len {
        field[i] = bytes[i];
        i += 1;
    }
    field
}

/// The text of a NUL-padded field.
const fn decode(field: &[u8]) -> Result<&str, Utf8Error> {
    let mut len = 0;
    while len < field.len() && field[len] != 0 {
        len += 1;
    }
    core::str::from_utf8(field.split_at(len).0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_config_round_trips_key_and_value() {
        let request = ControlRequest::set_config("plant.m_a", "12.5").unwrap();
        assert_eq!(request.schema_version, SCHEMA_VERSION);
        assert_eq!(request.op, op::SET);
        assert_eq!(request.key(), Ok("plant.m_a"));
        assert_eq!(request.value(), Ok("12.5"));
        assert!(request.key[9..].iter().all(|&b| b == 0));
    }

    #[test]
    fn text_of_exactly_capacity_has_no_terminator() {
        let key = "k".repeat(64);
        let request = ControlRequest::set_config(&key, "").unwrap();
        assert_eq!(request.key(), Ok(key.as_str()));
        assert_eq!(request.value(), Ok(""));
    }

    #[test]
    fn too_long_or_nul_text_is_rejected_and_leaves_request_unchanged() {
        let mut request = ControlRequest::set_config("plant.m_a", "1").unwrap();
        let long = "k".repeat(65);
        assert_eq!(
            request.set_key(&long),
            Err(TextError::TooLong {
                len: 65,
                capacity: 64
            })
        );
        assert_eq!(
            request.set_value("1\0x"),
            Err(TextError::InteriorNul { at: 1 })
        );
        assert_eq!(request.key(), Ok("plant.m_a"));
        assert_eq!(request.value(), Ok("1"));
    }

    #[test]
    fn invalid_utf8_from_a_peer_is_reported() {
        let mut request = ControlRequest::new(op::SET);
        request.key[0] = 0xFF;
        assert!(request.key().is_err());
    }

    #[test]
    fn response_message_is_cut_at_a_char_boundary() {
        // 95 two-byte characters plus one byte: 191 bytes fit, the next
        // character (bytes 191..193) does not.
        let message = format!("x{}", "é".repeat(100));
        let response = ControlResponse::failure(&message);
        assert!(!response.is_ok());
        let got = response.message().unwrap();
        assert_eq!(got.len(), 191);
        assert!(message.starts_with(got));
    }

    #[test]
    fn response_message_stops_at_nul() {
        let response = ControlResponse::success("done\0garbage");
        assert!(response.is_ok());
        assert_eq!(response.message(), Ok("done"));
    }

    #[test]
    fn text_error_displays_sizes() {
        let e = TextError::TooLong {
            len: 65,
            capacity: 64,
        };
        assert_eq!(e.to_string(), "text is 65 bytes, the field holds 64");
    }
}
