//! The envelope every binary message travels in:
//!
//! ```text
//! offset 0  2 bytes  magic "RC"
//! offset 2  u16 LE   protocol version
//! offset 4  u8       message kind
//! offset 5  ...      the message, bincode 2: little endian, fixed-width integers,
//!                    lengths as u64, enums as a u32 variant index, Option as a u8 tag
//! ```
//!
//! Decoding never panics and never allocates more than [`MAX_MESSAGE_BYTES`]: it refuses
//! an oversized or truncated message, another protocol version, another kind, trailing
//! bytes, and values whose floats are not finite or whose arrays disagree in size.

use bincode::config::{Configuration, Fixint, Limit, LittleEndian};

use crate::messages::{Kind, Message, Problem};

/// Bumped whenever a message's layout changes.
pub const PROTOCOL_VERSION: u16 = 4;

/// The envelope's first two bytes.
pub const MAGIC: [u8; 2] = *b"RC";

/// The largest message accepted (a parameter snapshot of the paper's largest networks
/// is about 2 MB).
pub const MAX_MESSAGE_BYTES: usize = 64 << 20;

const HEADER_BYTES: usize = 5;

type WireConfig = Configuration<LittleEndian, Fixint, Limit<MAX_MESSAGE_BYTES>>;

fn wire_config() -> WireConfig {
    bincode::config::standard().with_little_endian().with_fixed_int_encoding().with_limit::<MAX_MESSAGE_BYTES>()
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DecodeError {
    #[error("message of {len} bytes is larger than the limit of {MAX_MESSAGE_BYTES}")]
    TooLarge { len: usize },
    #[error("message of {len} bytes is shorter than the {HEADER_BYTES}-byte envelope")]
    Truncated { len: usize },
    #[error("not a Recall message (magic bytes {found:?})")]
    BadMagic { found: [u8; 2] },
    #[error("protocol version {found}, this build speaks {PROTOCOL_VERSION}")]
    WrongVersion { found: u16 },
    #[error("message kind {found} ({}), expected {expected:?}", kind_name(*.found))]
    WrongKind { found: u8, expected: Kind },
    #[error("malformed {kind:?} payload: {reason}")]
    Malformed { kind: Kind, reason: String },
    #[error("{trailing} bytes after the end of a {kind:?} message")]
    TrailingBytes { kind: Kind, trailing: usize },
    #[error("{kind:?} field `{field}` holds a non-finite number")]
    NonFinite { kind: Kind, field: &'static str },
    #[error("{kind:?} is inconsistent: {reason}")]
    Inconsistent { kind: Kind, reason: String },
}

/// What a kind byte names, for errors: a receiver on the wrong key sees what it got.
fn kind_name(byte: u8) -> String {
    Kind::from_byte(byte).map_or_else(|| "no kind of this protocol".into(), |kind| format!("{kind:?}"))
}

/// The envelope and payload of `message`.
pub fn encode<M: Message>(message: &M) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(64);
    bytes.extend_from_slice(&MAGIC);
    bytes.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
    bytes.push(M::KIND as u8);
    // Writing into a Vec cannot fail for the plain data types of `messages`.
    bincode::serde::encode_into_std_write(message, &mut bytes, wire_config())
        .expect("protocol messages always serialise");
    bytes
}

/// The message of type `M` in `bytes`, fully checked.
pub fn decode<M: Message>(bytes: &[u8]) -> Result<M, DecodeError> {
    let kind = M::KIND;
    let len = bytes.len();
    if len > MAX_MESSAGE_BYTES {
        return Err(DecodeError::TooLarge { len });
    }
    if len < HEADER_BYTES {
        return Err(DecodeError::Truncated { len });
    }
    if bytes[0..2] != MAGIC {
        return Err(DecodeError::BadMagic { found: [bytes[0], bytes[1]] });
    }
    let version = u16::from_le_bytes([bytes[2], bytes[3]]);
    if version != PROTOCOL_VERSION {
        return Err(DecodeError::WrongVersion { found: version });
    }
    if bytes[4] != kind as u8 {
        return Err(DecodeError::WrongKind { found: bytes[4], expected: kind });
    }
    let payload = &bytes[HEADER_BYTES..];
    let (message, read): (M, usize) = bincode::serde::decode_from_slice(payload, wire_config())
        .map_err(|e| DecodeError::Malformed { kind, reason: e.to_string() })?;
    if read != payload.len() {
        return Err(DecodeError::TrailingBytes { kind, trailing: payload.len() - read });
    }
    match message.problem() {
        None => Ok(message),
        Some(Problem::NonFinite(field)) => Err(DecodeError::NonFinite { kind, field }),
        Some(Problem::Inconsistent(reason)) => Err(DecodeError::Inconsistent { kind, reason }),
    }
}
