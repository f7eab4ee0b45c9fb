//! The wire protocol of the EHA health-monitoring nodes: message types, the one encode/decode pair, and every key
//! expression. No other crate knows postcard, the JSON payload shapes or the key strings.
//!
//! - Data plane (postcard, [`encode`]/[`decode`]): [`TelemetryBatch`] on `<prefix>/<unit>/telemetry/plant` and
//!   `.../telemetry/monitor`; control: [`CheckRequest`] on `<prefix>/<unit>/check/request`, [`CheckConditions`] on
//!   `<prefix>/<unit>/check/conditions`.
//! - Operator plane (JSON, `application/json`): [`FaultCommand`] / [`FaultState`] on the `<prefix>/<unit>/fault`
//!   queryable, [`HealthReport`] on `<prefix>/<unit>/health` and as the reply of `<prefix>/<unit>/preflight`.
//!
//! The byte layout of every postcard message is pinned by golden tests (`tests.rs`); changing it means bumping
//! [`PROTOCOL_VERSION`].

pub mod keys;
mod messages;
mod names;
#[cfg(test)]
mod tests;

pub use messages::*;
pub use names::{AlertLevel, FaultName, Reference, FAULT_NAMES};

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Version stamped on every postcard message.
///
/// History: 1 — first version (telemetry batches of f32 samples, check requests); 2 — a batch's samples are one
/// byte string, 16 bytes per sample (the receiver reads them in place instead of decoding a sequence); 3 — a check's
/// operating conditions: [`CheckConditions`] on `<prefix>/<unit>/check/conditions`, and in every batch.
pub const PROTOCOL_VERSION: u16 = 3;

/// Why a payload was rejected.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ProtoError {
    /// The bytes are not a valid encoding of the expected message.
    #[error("malformed payload: {0}")]
    Malformed(String),
    /// Bytes left after the message: a desynchronised or incompatible peer.
    #[error("trailing bytes after the message ({rest} of {total} unconsumed)")]
    TrailingBytes {
        /// Unconsumed bytes.
        rest: usize,
        /// Payload size.
        total: usize,
    },
    /// A message of another protocol version.
    #[error("protocol version {found}, this node speaks {expected}")]
    Version {
        /// Version in the message.
        found: u16,
        /// Our version.
        expected: u16,
    },
    /// A JSON payload that does not parse or names an unknown field.
    #[error("invalid JSON: {0}")]
    Json(String),
    /// A well-formed payload with an invalid value; names the field.
    #[error("invalid `{field}`: {reason}")]
    Invalid {
        /// The offending field.
        field: String,
        /// Why.
        reason: String,
    },
}

/// A postcard message that carries the protocol version.
pub trait Versioned {
    /// The version the message was encoded with.
    fn version(&self) -> u16;

    /// What [`decode`] checks beyond the encoding and the version (a message's own consistency), naming the field.
    fn check(&self) -> Result<(), ProtoError> {
        Ok(())
    }
}

/// Encodes a postcard message.
pub fn encode<T: Serialize + Versioned>(msg: &T) -> Vec<u8> {
    postcard::to_allocvec(msg).expect("in-memory postcard encoding of plain data cannot fail")
}

/// Decodes a postcard message, rejecting trailing bytes and other protocol versions. A length in the payload
/// longer than the payload is an error, not an allocation (postcard checks it against the bytes left; serde caps
/// what a sequence preallocates), so a hostile length cannot exhaust memory.
pub fn decode<'a, T: Deserialize<'a> + Versioned>(bytes: &'a [u8]) -> Result<T, ProtoError> {
    let (msg, rest): (T, &[u8]) = postcard::take_from_bytes(bytes).map_err(|e| ProtoError::Malformed(e.to_string()))?;
    if !rest.is_empty() {
        return Err(ProtoError::TrailingBytes { rest: rest.len(), total: bytes.len() });
    }
    if msg.version() != PROTOCOL_VERSION {
        return Err(ProtoError::Version { found: msg.version(), expected: PROTOCOL_VERSION });
    }
    msg.check()?;
    Ok(msg)
}

/// Parses a JSON payload of the operator plane.
///
/// The error names the field it is about (`conditions.oil_temperature_c: invalid type: ...`), by
/// `serde_path_to_error`: serde_json alone says where in the text, not which field.
pub fn from_json<'a, T: Deserialize<'a>>(bytes: &'a [u8]) -> Result<T, ProtoError> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let v: T = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        ProtoError::Json(if path == "." { inner.to_string() } else { format!("{path}: {inner}") })
    })?;
    de.end().map_err(|e| ProtoError::Json(e.to_string()))?;
    Ok(v)
}

/// Serialises a JSON payload of the operator plane.
pub fn to_json<T: Serialize>(msg: &T) -> Vec<u8> {
    serde_json::to_vec(msg).expect("JSON encoding of plain data cannot fail")
}
