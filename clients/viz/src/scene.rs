//! The scene builder: every message of the pipeline into the channels of one Foxglove
//! context, whatever its sinks (an MCAP file, the WebSocket server, or both).

use std::collections::HashMap;
use std::sync::Arc;

use foxglove::messages::{FrameTransforms, SceneUpdate};
use foxglove::{Channel, Context, PartialMetadata, RawChannel, Schema};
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

/// How often the robot's geometry is logged again (a viewer that connects late or seeks
/// gets it within this) \[ns\].
const ROBOT_PERIOD_NS: u64 = 1_000_000_000;

/// One scene of one robot on the channels of a context.
pub struct Scene {
    context: Arc<Context>,
    body: Body,
    gait: GaitScene,
    transforms: Channel<FrameTransforms>,
    robot: Channel<SceneUpdate>,
    gait_channel: Channel<SceneUpdate>,
    json: HashMap<String, Arc<RawChannel>>,
    /// Log time of the last robot geometry sent \[ns\].
    robot_sent: Option<u64>,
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
            robot_sent: None,
            latest: log_time_ns(0.0),
        }
    }

    pub fn body(&self) -> &Body {
        &self.body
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
                if self.robot_sent.is_none_or(|sent| ns >= sent + ROBOT_PERIOD_NS || ns < sent) {
                    self.robot.log_with_meta(&self.body.entities(ns), meta);
                    self.robot_sent = Some(ns);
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
