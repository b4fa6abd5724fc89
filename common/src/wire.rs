//! The one codec of the project: serde + bincode 1.x behind `encode` / `decode`.
//!
//! A payload is a 4-byte prefix followed by the message body:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 2 | schema version, u16 little-endian ([`SCHEMA_VERSION`]) |
//! | 2 | 2 | message type id, u16 little-endian ([`Message::TYPE_ID`]) |
//! | 4 | … | body: bincode fixed-width little-endian (u64 lengths, u32 enum tags) |
//!
//! The Zenoh encoding of each sample names the type and version too ([`encoding`]), so a
//! subscriber can route without decoding. `common/wire.md` gives every body's layout.

use serde::Serialize;
use serde::de::DeserializeOwned;

use bincode::Options;

use crate::msgs::{
    CartesianRef, Command, CommandAck, GaitState, JointState, LateralInput, RobotInfo,
    ServiceStatus, SimState, Snapshot, Tick,
};

/// Version of the message schemas. Bump on any change of any body layout.
pub const SCHEMA_VERSION: u16 = 3;

/// Largest payload `decode` accepts \[bytes\]: a length field beyond this is malformed input,
/// not an allocation request.
pub const MAX_PAYLOAD: u64 = 1 << 22;

/// Length of the prefix before the body \[bytes\].
pub const PREFIX_LEN: usize = 4;

/// A message type that travels on a key expression.
pub trait Message: Serialize + DeserializeOwned {
    /// Type name, as used in the encoding and in `wpg echo`.
    const NAME: &'static str;
    /// Stable numeric id in the payload prefix.
    const TYPE_ID: u16;
}

macro_rules! messages {
    ($($ty:ident = $id:literal),* $(,)?) => {
        $(impl Message for $ty {
            const NAME: &'static str = stringify!($ty);
            const TYPE_ID: u16 = $id;
        })*

        /// Any message, for tools that show whatever arrives (`wpg echo`).
        #[derive(Clone, Debug, PartialEq, Serialize)]
        #[serde(tag = "type", content = "value")]
        pub enum AnyMessage {
            $($ty(Box<$ty>),)*
        }

        /// Decode a payload of any known type.
        pub fn decode_any(bytes: &[u8]) -> Result<AnyMessage, WireError> {
            let (_, type_id) = split_prefix(bytes)?;
            match type_id {
                $($id => decode::<$ty>(bytes).map(|m| AnyMessage::$ty(Box::new(m))),)*
                other => Err(WireError::UnknownType { type_id: other }),
            }
        }

        /// Name of the message type with id `type_id`.
        pub fn type_name(type_id: u16) -> Option<&'static str> {
            match type_id {
                $($id => Some(stringify!($ty)),)*
                _ => None,
            }
        }
    };
}

messages! {
    Tick = 1,
    Command = 2,
    CommandAck = 3,
    GaitState = 4,
    LateralInput = 5,
    CartesianRef = 6,
    JointState = 7,
    RobotInfo = 8,
    ServiceStatus = 9,
    Snapshot = 10,
    SimState = 11,
}

/// Why bytes did not decode.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum WireError {
    #[error("payload of {len} bytes is shorter than the {PREFIX_LEN}-byte prefix")]
    TooShort { len: usize },
    #[error("schema version {found} is not the supported version {SCHEMA_VERSION}")]
    SchemaVersion { found: u16 },
    #[error("message type id {found} ({found_name}) where {expected} was expected")]
    WrongType { expected: &'static str, found: u16, found_name: &'static str },
    #[error("unknown message type id {type_id}")]
    UnknownType { type_id: u16 },
    #[error("{ty} body is malformed: {reason}")]
    Malformed { ty: &'static str, reason: String },
    #[error("{ty} body is followed by {extra} trailing bytes")]
    Trailing { ty: &'static str, extra: usize },
}

/// The body layout: bincode 1.x, fixed-width little-endian (common/wire.md).
fn options() -> impl Options {
    bincode::DefaultOptions::new().with_fixint_encoding().with_little_endian()
}

/// Zenoh encoding string of type `M`, e.g. `application/octet-stream;wpg.GaitState.v3`.
pub fn encoding<M: Message>() -> String {
    format!("application/octet-stream;wpg.{}.v{}", M::NAME, SCHEMA_VERSION)
}

/// Serialize `msg` with its prefix.
pub fn encode<M: Message>(msg: &M) -> Vec<u8> {
    let mut out = Vec::with_capacity(64);
    encode_into(msg, &mut out);
    out
}

/// Serialize `msg` with its prefix into `out` (cleared first), reusing its allocation.
pub fn encode_into<M: Message>(msg: &M, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&SCHEMA_VERSION.to_le_bytes());
    out.extend_from_slice(&M::TYPE_ID.to_le_bytes());
    // Serializing plain data into a Vec without a size limit cannot fail (no I/O, no
    // unsupported serde types in our messages); `MAX_PAYLOAD` only bounds decoding.
    options()
        .serialize_into(&mut *out, msg)
        .expect("bincode serialization of a message into a Vec cannot fail");
}

fn split_prefix(bytes: &[u8]) -> Result<(u16, u16), WireError> {
    if bytes.len() < PREFIX_LEN {
        return Err(WireError::TooShort { len: bytes.len() });
    }
    let version = u16::from_le_bytes([bytes[0], bytes[1]]);
    if version != SCHEMA_VERSION {
        return Err(WireError::SchemaVersion { found: version });
    }
    Ok((version, u16::from_le_bytes([bytes[2], bytes[3]])))
}

/// Decode a payload of type `M`, refusing a wrong version or type, short or trailing bytes.
pub fn decode<M: Message>(bytes: &[u8]) -> Result<M, WireError> {
    let (_, type_id) = split_prefix(bytes)?;
    if type_id != M::TYPE_ID {
        return Err(WireError::WrongType {
            expected: M::NAME,
            found: type_id,
            found_name: type_name(type_id).unwrap_or("unknown"),
        });
    }
    let mut body = &bytes[PREFIX_LEN..];
    let msg = options()
        .with_limit(MAX_PAYLOAD)
        .deserialize_from(&mut body)
        .map_err(|e| WireError::Malformed { ty: M::NAME, reason: e.to_string() })?;
    if !body.is_empty() {
        return Err(WireError::Trailing { ty: M::NAME, extra: body.len() });
    }
    Ok(msg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::*;

    fn sample_command() -> Command {
        Command { robot: "r".into(), id: 7, kind: CommandKind::Steer { phi: -0.5 } }
    }

    #[test]
    fn round_trip_and_layout() {
        let msg = sample_command();
        let bytes = encode(&msg);
        // prefix, then robot: u64 length 1 + 'r', id u64, enum tag u32 = 2 (Steer), f64.
        let mut expected = SCHEMA_VERSION.to_le_bytes().to_vec();
        expected.extend_from_slice(&[2, 0]);
        expected.extend_from_slice(&1u64.to_le_bytes());
        expected.push(b'r');
        expected.extend_from_slice(&7u64.to_le_bytes());
        expected.extend_from_slice(&2u32.to_le_bytes());
        expected.extend_from_slice(&(-0.5f64).to_le_bytes());
        assert_eq!(bytes, expected);
        assert_eq!(decode::<Command>(&bytes).unwrap(), msg);
    }

    #[test]
    fn refuses_short_trailing_wrong_type_and_version() {
        let bytes = encode(&sample_command());
        assert_eq!(decode::<Command>(&bytes[..3]), Err(WireError::TooShort { len: 3 }));
        assert!(matches!(
            decode::<Command>(&bytes[..bytes.len() - 1]),
            Err(WireError::Malformed { ty: "Command", .. })
        ));
        let mut long = bytes.clone();
        long.push(0);
        assert_eq!(decode::<Command>(&long), Err(WireError::Trailing { ty: "Command", extra: 1 }));
        assert!(matches!(
            decode::<Tick>(&bytes),
            Err(WireError::WrongType { expected: "Tick", found: 2, found_name: "Command" })
        ));
        let mut old = bytes.clone();
        old[0] = 9;
        assert_eq!(decode::<Command>(&old), Err(WireError::SchemaVersion { found: 9 }));
    }

    #[test]
    fn huge_length_field_is_malformed_not_an_allocation() {
        let mut bytes = SCHEMA_VERSION.to_le_bytes().to_vec();
        bytes.extend_from_slice(&[2, 0]);
        bytes.extend_from_slice(&u64::MAX.to_le_bytes());
        assert!(matches!(decode::<Command>(&bytes), Err(WireError::Malformed { .. })));
    }

    #[test]
    fn decode_any_names_the_type() {
        let bytes = encode(&sample_command());
        let any = decode_any(&bytes).unwrap();
        let json = serde_json::to_string(&any).unwrap();
        assert!(json.starts_with(r#"{"type":"Command","value":{"robot":"r","id":7"#), "{json}");
        assert_eq!(encoding::<Command>(), "application/octet-stream;wpg.Command.v3");
    }

    proptest::proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(0u8..=255, 0..200)) {
            let _ = decode_any(&bytes);
            let _ = decode::<GaitState>(&bytes);
        }
    }

    /// A body of exactly `MAX_PAYLOAD` bytes decodes, one byte more is refused (the Python
    /// client's `test_wire` checks the same boundary).
    #[test]
    fn bodies_over_max_payload_are_refused() {
        // Command body: robot (8 + n) + id 8 + kind tag 4 + phi 8.
        let with_body = |len: usize| Command {
            robot: "r".repeat(len - 28),
            id: 1,
            kind: CommandKind::Steer { phi: 0.1 },
        };
        let fits = with_body(MAX_PAYLOAD as usize);
        assert_eq!(encode(&fits).len() - PREFIX_LEN, MAX_PAYLOAD as usize);
        assert_eq!(decode::<Command>(&encode(&fits)).unwrap(), fits);
        let over = encode(&with_body(MAX_PAYLOAD as usize + 1));
        assert!(
            matches!(decode::<Command>(&over), Err(WireError::Malformed { .. })),
            "{:?}",
            decode::<Command>(&over)
        );
    }
}
