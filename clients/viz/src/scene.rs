//! The scene builder: every message of the pipeline into the channels of one Foxglove
//! context, whatever its sinks (an MCAP file, the WebSocket server, or both).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use foxglove::messages::{FrameTransforms, SceneUpdate};
use foxglove::{Channel, Context, PartialMetadata, RawChannel, Schema, SinkId};
use wpg_common::wire::AnyMessage;

use crate::schema::{header, json_body, json_schema};
use crate::{Body, GaitScene, VizError, log_time_ns};

/// Frame transforms: world → every link (each `JointState`) and world → the reference
/// frames (each `CartesianRef`).
pub const TOPIC_TRANSFORMS: &str = "/tf";
/// The robot's visual geometry, locked to its links' frames.
pub const TOPIC_ROBOT: &str = "/scene/robot";
/// Footprints, support polygon, CoM, ZMPs, CoP and the ZMP plan.
pub const TOPIC_GAIT: &str = "/scene/gait";

/// The most JSON channels a scene opens, one per key expression seen: the pipeline
/// publishes a few dozen keys, so more means a peer is inventing keys; their messages are
/// refused ([`VizError::TooManyKeys`]) rather than growing the recording's channel table.
pub const MAX_JSON_CHANNELS: usize = 256;

/// Sinks that asked for the robot's geometry: a Foxglove app that subscribes to
/// [`TOPIC_ROBOT`] after it was logged (the geometry is logged once, with the first
/// `JointState`, since it holds the mesh bytes). A WebSocket server's listener files the
/// subscribing client's sink here; the scene sends the geometry to it with the next
/// `JointState`.
#[derive(Clone, Debug, Default)]
pub struct GeometryRequests(Arc<Mutex<Vec<SinkId>>>);

impl GeometryRequests {
    /// Send the robot's geometry to `sink` with the next `JointState`.
    pub fn request(&self, sink: SinkId) {
        self.0.lock().unwrap_or_else(|p| p.into_inner()).push(sink);
    }

    fn take(&self) -> Vec<SinkId> {
        std::mem::take(&mut *self.0.lock().unwrap_or_else(|p| p.into_inner()))
    }
}

/// One scene of one robot on the channels of a context.
pub struct Scene {
    context: Arc<Context>,
    body: Body,
    gait: GaitScene,
    transforms: Channel<FrameTransforms>,
    robot: Channel<SceneUpdate>,
    gait_channel: Channel<SceneUpdate>,
    json: HashMap<String, Arc<RawChannel>>,
    /// Log time of the latest `JointState` \[ns\].
    last_joints: Option<u64>,
    robot_requests: GeometryRequests,
    /// Log time of the latest stamped message, for the unstamped ones \[ns\].
    latest: u64,
}

impl Scene {
    /// The scene of `body` on `context`'s channels (created here).
    pub fn new(context: &Arc<Context>, body: Body) -> Self {
        let g = body.model().gait_geometry();
        Scene {
            transforms: context.channel_builder(TOPIC_TRANSFORMS).build(),
            robot: context.channel_builder(TOPIC_ROBOT).build(),
            gait_channel: context.channel_builder(TOPIC_GAIT).build(),
            context: context.clone(),
            gait: GaitScene::new(g.sole_length, g.sole_width),
            body,
            json: HashMap::new(),
            last_joints: None,
            robot_requests: GeometryRequests::default(),
            latest: log_time_ns(0.0),
        }
    }

    pub fn body(&self) -> &Body {
        &self.body
    }

    /// Where a sink asks for the robot's geometry (see [`GeometryRequests`]).
    pub fn geometry_requests(&self) -> GeometryRequests {
        self.robot_requests.clone()
    }

    /// Log `msg`, received on key expression `key`: on its JSON channel (topic `key`), and
    /// what it shows in 3D. Its log time is its generator time ([`log_time_ns`]); an
    /// unstamped message (`Command`, `RobotInfo`) takes the latest one's.
    pub fn log(&mut self, key: &str, msg: &AnyMessage) -> Result<(), VizError> {
        let ns = header(msg).map_or(self.latest, |h| log_time_ns(h.t));
        self.latest = self.latest.max(ns);
        let meta = PartialMetadata { log_time: Some(ns) };
        let channel = match self.json.get(key) {
            Some(c) => c,
            None if self.json.len() >= MAX_JSON_CHANNELS => {
                return Err(VizError::TooManyKeys { key: key.into(), max: MAX_JSON_CHANNELS });
            }
            None => {
                let (name, schema) = json_schema(msg);
                let c = self
                    .context
                    .channel_builder(key)
                    .message_encoding("json")
                    .schema(Schema::new(name, "jsonschema", schema))
                    .build_raw()
                    .map_err(|e| VizError::Channel { topic: key.into(), message: e.to_string() })?;
                self.json.entry(key.to_owned()).or_insert(c)
            }
        };
        channel.log_with_meta(&json_body(msg), meta);
        match msg {
            AnyMessage::JointState(j) => {
                let t = self.body.link_transforms(key, j, ns)?;
                self.transforms.log_with_meta(&t, meta);
                // Once per recording, and again when time goes back (a new run on the same
                // bridge), so a recording holds the mesh bytes once; late viewers ask for it.
                if self.last_joints.is_none_or(|last| ns < last) {
                    self.robot.log_with_meta(&self.body.entities(ns), meta);
                }
                self.last_joints = Some(ns);
                let late = self.robot_requests.take();
                if !late.is_empty() {
                    let entities = self.body.entities(ns);
                    for sink in late {
                        self.robot.log_with_meta_to_sink(&entities, meta, Some(sink));
                    }
                }
            }
            AnyMessage::CartesianRef(r) => {
                let frames =
                    GaitScene::reference_frames(r, ns).ok_or_else(|| VizError::BadQuaternion {
                        key: key.into(),
                        tick: r.header.tick,
                        field: "t_world_lsole, t_world_rsole or waist_orientation",
                    })?;
                self.transforms.log_with_meta(&frames, meta);
                self.gait_channel.log_with_meta(&self.gait.reference(r, ns), meta);
            }
            AnyMessage::GaitState(g) => {
                self.gait_channel.log_with_meta(&self.gait.plan(g, ns), meta);
            }
            AnyMessage::SimState(s) => {
                self.gait_channel.log_with_meta(&self.gait.measured(s, ns), meta);
            }
            _ => {}
        }
        Ok(())
    }
}
