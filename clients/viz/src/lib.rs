//! The hybrid WPG's 3D scene for Foxglove: the pipeline's messages turned into Foxglove frame
//! transforms, scene entities and JSON channels, logged to a [`foxglove::Context`] whose sinks
//! are an MCAP file (`wpg sim --mcap`, `wpg record`, `wpg up --walk --record`) or the Foxglove
//! WebSocket server (`wpg view`). One scene builder ([`Scene`]), any sink; no network here.
//!
//! - [`Body`]: the robot's links as frames (the world → link transform of every URDF link at
//!   every tick, from the `JointState`'s floating base and joints through `wpg_model`'s forward
//!   kinematics), the robot config's frames at an offset from a link as frames of their own
//!   ([`TASK_FRAME_PREFIX`]: a proposed sole frame where the URDF has no sole link, where the
//!   gait, the IK and the simulator have it), and its visual geometry as scene entities
//!   attached to the links' frames, logged
//!   once (with the mesh bytes) and sent again only to a viewer that subscribes later
//!   ([`GeometryRequests`]); a Foxglove app seeking in a recording gets it as the latest
//!   message on its topic.
//! - [`GaitScene`]: footprints, the support polygon, the CoM, the ZMP reference and tracked ZMP,
//!   the planned ZMP path, the measured CoP and CoM, and the reference frames of the CoM and the
//!   soles (from the `CartesianRef`), all in the world frame.
//! - [`Scene`]: both of them and one JSON channel per key expression (topic = the key, schema =
//!   the message type's JSON schema), on one context.
//!
//! Times: a message's log time is [`log_time_ns`] of its generator time `t = tick·dt` (the
//! header's), offset by a fixed epoch [`LOG_TIME_BASE_NS`] (2000-01-01T00:00:00Z), so a
//! recording reads as a date and two recordings of the same scenario line up tick by tick.

mod body;
mod gait;
mod scene;
mod schema;

pub use body::{Body, TASK_FRAME_PREFIX, WORLD_FRAME};
pub use gait::{GaitScene, REF_COM_FRAME, REF_LSOLE_FRAME, REF_RSOLE_FRAME};
pub use scene::{
    GeometryRequests, MAX_JSON_CHANNELS, Scene, TOPIC_GAIT, TOPIC_ROBOT, TOPIC_TRANSFORMS,
};
pub use schema::{json_body, json_schema};

use foxglove::messages::Timestamp;

/// The log time of generator time 0: 2000-01-01T00:00:00Z \[ns since the UNIX epoch\].
pub const LOG_TIME_BASE_NS: u64 = 946_684_800_000_000_000;

/// Log time of generator time `t` \[s\]: [`LOG_TIME_BASE_NS`] + t \[ns since the UNIX epoch\]
/// (negative times clamp to the base).
pub fn log_time_ns(t: f64) -> u64 {
    LOG_TIME_BASE_NS + (t.max(0.0) * 1e9).round() as u64
}

/// The Foxglove timestamp of `ns` \[ns since the UNIX epoch\].
pub(crate) fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

/// Why the scene could not be built or a message not shown.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error("{}: cannot read the URDF: {message}", path.display())]
    Urdf { path: std::path::PathBuf, message: String },
    #[error(transparent)]
    Model(#[from] wpg_model::ModelError),
    #[error(
        "{key}: tick {tick} has {got} joint positions, the robot model `{robot}` has {expected} joints"
    )]
    JointCount { key: String, tick: u64, got: usize, expected: usize, robot: String },
    #[error("{key}: tick {tick}: `{field}` is not a unit quaternion")]
    BadQuaternion { key: String, tick: u64, field: &'static str },
    #[error(
        "{key}: not shown: the scene already has {max} JSON channels (one per key expression; \
         the pipeline publishes a few dozen)"
    )]
    TooManyKeys { key: String, max: usize },
    #[error("{topic}: cannot create the Foxglove channel: {message}")]
    Channel { topic: String, message: String },
}
