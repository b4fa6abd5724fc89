//! The 3D scene's sinks: MCAP recordings (`wpg sim --mcap`, `wpg record`,
//! `wpg up --walk --record`) and the live Foxglove view (`wpg view`), all fed by one
//! [`wpg_viz::Scene`]: offline from the in-process pipeline, live from the messages of
//! `wpg/{robot}/**` over Zenoh.

use std::fs::File;
use std::io::BufWriter;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context as _, Result, anyhow};
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{Context, McapWriterHandle, WebSocketServer, WebSocketServerHandle};
use wpg_common::config::RobotConfig;
use wpg_common::keys;
use wpg_common::msgs::{JointState, WalkState};
use wpg_common::wire::{self, AnyMessage};
use wpg_viz::{Body, GeometryRequests, Scene};

use crate::offline::Pipeline;

/// The robot of the robot config at `path`, for the scene.
pub fn load_body(path: &Path) -> Result<Body> {
    let config: RobotConfig = wpg_common::config::load(path)?;
    Body::load(&config, path).with_context(|| format!("loading the robot of {}", path.display()))
}

/// An MCAP file being written from a scene.
pub struct McapRecording {
    pub scene: Scene,
    writer: McapWriterHandle<BufWriter<File>>,
    path: PathBuf,
}

impl McapRecording {
    /// Create (or overwrite) the MCAP file `path` for the scene of `body`.
    pub fn create(path: &Path, body: Body) -> Result<Self> {
        let context = Context::new();
        let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let writer = context
            .mcap_writer()
            .create(BufWriter::new(file))
            .map_err(|e| anyhow!("{}: starting the MCAP writer: {e}", path.display()))?;
        let scene = Scene::new(&context, body);
        Ok(McapRecording { scene, writer, path: path.to_owned() })
    }

    /// Log one tick of the offline pipeline, as the services would have published it: the
    /// gait state, the preview, the reference, the acknowledgements and the joints (with the IK).
    pub fn offline_tick(
        &mut self,
        robot: &str,
        pipeline: &Pipeline,
        joints: Option<&JointState>,
    ) -> Result<()> {
        let gait = AnyMessage::GaitState(Box::new(pipeline.gait_state().clone()));
        self.scene.log(&keys::GAIT_STATE.key(robot), &gait)?;
        let preview = AnyMessage::LateralInput(Box::new(pipeline.lateral_input().clone()));
        self.scene.log(&keys::PREVIEW.key(robot), &preview)?;
        let reference = AnyMessage::CartesianRef(Box::new(pipeline.reference().clone()));
        self.scene.log(&keys::REFERENCE.key(robot), &reference)?;
        for ack in &pipeline.events().acks {
            self.scene
                .log(&keys::ACK.key(robot), &AnyMessage::CommandAck(Box::new(ack.clone())))?;
        }
        if let Some(j) = joints {
            self.scene
                .log(&keys::JOINTS.key(robot), &AnyMessage::JointState(Box::new(j.clone())))?;
        }
        Ok(())
    }

    /// Finish the file; its path and size \[bytes\].
    pub fn close(self) -> Result<(PathBuf, u64)> {
        self.writer.close().map_err(|e| anyhow!("{}: closing: {e}", self.path.display()))?;
        let size = std::fs::metadata(&self.path)?.len();
        Ok((self.path, size))
    }
}

/// The live Foxglove view: the WebSocket server the Foxglove app connects to, and its scene.
pub struct LiveView {
    pub scene: Scene,
    server: WebSocketServerHandle,
}

impl LiveView {
    /// Serve the scene of `body` on `bind`.
    pub async fn start(bind: SocketAddr, body: Body) -> Result<Self> {
        let context = Context::new();
        let scene = Scene::new(&context, body);
        let late = Arc::new(LateViewers(scene.geometry_requests()));
        let server = WebSocketServer::new()
            .name("hybrid-wpg")
            .context(&context)
            .listener(late)
            .bind(bind.ip().to_string(), bind.port())
            .start()
            .await
            .map_err(|e| anyhow!("starting the Foxglove WebSocket server on {bind}: {e}"))?;
        Ok(LiveView { scene, server })
    }

    /// The port the server listens on.
    pub fn port(&self) -> u16 {
        self.server.port()
    }

    pub async fn stop(self) {
        self.server.stop().wait().await;
    }
}

/// The server's listener: a client subscribing to the robot's geometry gets it sent (the
/// scene logs it once, so an app connecting mid-walk would otherwise never see the robot).
struct LateViewers(GeometryRequests);

impl ServerListener for LateViewers {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        if let (wpg_viz::TOPIC_ROBOT, Some(sink)) = (channel.topic(), client.sink_id()) {
            self.0.request(sink);
        }
    }
}

/// When a bridge stops by itself.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Until {
    /// Only when told to (Ctrl-C, or the `stop` future).
    Stopped,
    /// Also when the walk ends: back to Idle after walking, for [`END_IDLE_S`] of generator
    /// time or [`END_SILENCE`] without any message (the pipeline stopped).
    WalkEnd,
}

/// Generator time the walk stays Idle after walking before a recording ends \[s\].
pub const END_IDLE_S: f64 = 0.5;
/// Silence after the walk started that ends a recording (the pipeline stopped).
pub const END_SILENCE: Duration = Duration::from_secs(3);

/// What a bridge passed on.
#[derive(Debug, Default)]
pub struct BridgeSummary {
    /// Messages logged to the scene.
    pub messages: u64,
    /// Messages that did not decode or could not be shown, and the first reason.
    pub rejected: u64,
    pub first_rejection: Option<String>,
    /// The last tick of a `JointState`.
    pub last_tick: Option<u64>,
    /// Ticks missing between the `JointState`s logged: the router drops what an observer's
    /// session cannot take at once (so that nobody stalls the walk by not reading), which a
    /// machine too loaded to run the bridge in time makes happen.
    pub lost_joints: u64,
}

/// The subscription to every key of one robot, feeding a scene.
pub struct Bridge {
    subscriber:
        zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
}

impl Bridge {
    /// Subscribe to `wpg/{robot}/**`.
    pub async fn subscribe(session: &zenoh::Session, robot: &str) -> Result<Self> {
        keys::check_robot(robot)?;
        let key = format!("{}/{robot}/**", keys::ROOT);
        let subscriber = session
            .declare_subscriber(key.clone())
            .await
            .map_err(|e| anyhow!("subscribing to {key}: {e}"))?;
        Ok(Bridge { subscriber })
    }

    /// Log every message to `scene` until `stop` resolves, Ctrl-C, or (with
    /// [`Until::WalkEnd`]) the walk ends.
    pub async fn run(
        &self,
        scene: &mut Scene,
        until: Until,
        stop: impl std::future::Future<Output = ()>,
    ) -> Result<BridgeSummary> {
        let mut summary = BridgeSummary::default();
        let shutdown = wpg_node::shutdown_signal();
        tokio::pin!(shutdown, stop);
        let mut walked = false;
        let mut idle_since: Option<f64> = None;
        loop {
            let sample = tokio::select! {
                s = self.subscriber.recv_async() => s.map_err(|e| anyhow!("{e}"))?,
                _ = tokio::time::sleep(END_SILENCE), if walked && until == Until::WalkEnd => break,
                _ = &mut shutdown => break,
                _ = &mut stop => break,
            };
            // Yield to the runtime now and then: a flood of samples never leaves the channel
            // empty, so `recv_async` alone would never give the thread back.
            tokio::task::consume_budget().await;
            let key = sample.key_expr().as_str().to_owned();
            let shown = wire::decode_any(&sample.payload().to_bytes())
                .map_err(|e| e.to_string())
                .and_then(|msg| {
                    scene.log(&key, &msg).map_err(|e| e.to_string())?;
                    Ok(msg)
                });
            let msg = match shown {
                Ok(msg) => msg,
                Err(why) => {
                    summary.rejected += 1;
                    summary.first_rejection.get_or_insert_with(|| format!("{key}: {why}"));
                    continue;
                }
            };
            summary.messages += 1;
            match &msg {
                AnyMessage::JointState(j) => {
                    let tick = j.header.tick;
                    if let Some(last) = summary.last_tick.filter(|&last| tick > last + 1) {
                        summary.lost_joints += tick - last - 1;
                    }
                    summary.last_tick = Some(tick);
                }
                AnyMessage::CartesianRef(r) if until == Until::WalkEnd => {
                    if r.sagittal.state == WalkState::Idle {
                        let since = *idle_since.get_or_insert(r.header.t);
                        if walked && r.header.t - since >= END_IDLE_S {
                            break;
                        }
                    } else {
                        walked = true;
                        idle_since = None;
                    }
                }
                _ => {}
            }
        }
        Ok(summary)
    }
}

/// Resolve the robot config of `robot`: `path` if given, else `config/robots/{robot}.toml`.
pub fn robot_config_path(robot: &str, path: Option<PathBuf>) -> PathBuf {
    path.unwrap_or_else(|| PathBuf::from(format!("config/robots/{robot}.toml")))
}
