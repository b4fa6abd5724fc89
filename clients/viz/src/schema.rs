//! The JSON form of every message and its JSON schema, for the JSON channels (one per key
//! expression, so a plot panel can plot any field against time).

use schemars::Schema;
use schemars::transform::{RecursiveTransform, Transform};
use wpg_common::msgs::{
    CartesianRef, Command, CommandAck, GaitState, Header, JointState, LateralInput, RobotInfo,
    ServiceStatus, SimState, Snapshot, Tick,
};
use wpg_common::wire::{AnyMessage, Message};

macro_rules! for_each_message {
    ($msg:expr, $m:ident, $ty:ident => $body:expr) => {
        match $msg {
            AnyMessage::Tick($m) => {
                type $ty = Tick;
                $body
            }
            AnyMessage::Command($m) => {
                type $ty = Command;
                $body
            }
            AnyMessage::CommandAck($m) => {
                type $ty = CommandAck;
                $body
            }
            AnyMessage::GaitState($m) => {
                type $ty = GaitState;
                $body
            }
            AnyMessage::LateralInput($m) => {
                type $ty = LateralInput;
                $body
            }
            AnyMessage::CartesianRef($m) => {
                type $ty = CartesianRef;
                $body
            }
            AnyMessage::JointState($m) => {
                type $ty = JointState;
                $body
            }
            AnyMessage::RobotInfo($m) => {
                type $ty = RobotInfo;
                $body
            }
            AnyMessage::ServiceStatus($m) => {
                type $ty = ServiceStatus;
                $body
            }
            AnyMessage::Snapshot($m) => {
                type $ty = Snapshot;
                $body
            }
            AnyMessage::SimState($m) => {
                type $ty = SimState;
                $body
            }
        }
    };
}

/// The type name of `msg` (e.g. `JointState`) and the JSON schema of its type: the serde JSON
/// form [`json_body`] writes, where a non-finite number (a NaN latency not yet measured, say)
/// is `null`, so every `number` of the schema also admits `null`.
pub fn json_schema(msg: &AnyMessage) -> (&'static str, Vec<u8>) {
    for_each_message!(msg, _m, T => {
        let mut schema = schemars::schema_for!(T);
        RecursiveTransform(number_or_null).transform(&mut schema);
        (T::NAME, serde_json::to_vec(&schema).expect("a JSON schema serializes"))
    })
}

/// `"type": "number"` → `"type": ["number", "null"]` (serde_json writes NaN and ±∞ as `null`).
fn number_or_null(schema: &mut Schema) {
    if schema.get("type").and_then(|t| t.as_str()) == Some("number") {
        schema.insert("type".into(), serde_json::json!(["number", "null"]));
    }
}

/// The message inside `msg` as JSON (its fields at the top level).
pub fn json_body(msg: &AnyMessage) -> Vec<u8> {
    for_each_message!(msg, m, _T => serde_json::to_vec(m).expect("messages serialize to JSON"))
}

/// The header of a per-tick message; `None` for `Command` and `RobotInfo`.
pub(crate) fn header(msg: &AnyMessage) -> Option<&Header> {
    use wpg_common::msgs::Stamped;
    match msg {
        AnyMessage::Command(_) | AnyMessage::RobotInfo(_) => None,
        AnyMessage::Tick(m) => Some(m.header()),
        AnyMessage::CommandAck(m) => Some(m.header()),
        AnyMessage::GaitState(m) => Some(m.header()),
        AnyMessage::LateralInput(m) => Some(m.header()),
        AnyMessage::CartesianRef(m) => Some(m.header()),
        AnyMessage::JointState(m) => Some(m.header()),
        AnyMessage::ServiceStatus(m) => Some(m.header()),
        AnyMessage::Snapshot(m) => Some(m.header()),
        AnyMessage::SimState(m) => Some(m.header()),
    }
}
