//! The scene builder without a network: link frames against the model's own home geometry,
//! the visuals against the URDF, footprints and the support polygon against the sole size,
//! and the JSON channels' schemas against the messages.

use foxglove::messages::{FrameTransform, SceneEntity, line_primitive};
use wpg_common::config::{Frame, RobotConfig, load};
use wpg_common::msgs::{
    CartesianRef, FootPose, Header, IkStatus, JointState, Pose, SagittalState, Side, Support,
    TaskErrors,
};
use wpg_common::wire::AnyMessage;
use wpg_model::test_support::robot_config_path;
use wpg_viz::{Body, GaitScene, LOG_TIME_BASE_NS, VizError, json_body, json_schema, log_time_ns};

fn humanoid() -> Body {
    let path = robot_config_path("humanoid28");
    let config: RobotConfig = load(&path).unwrap();
    Body::load(&config, &path).unwrap()
}

fn joints_at_home(body: &Body) -> JointState {
    let m = body.model();
    let base = m.t_world_base_home();
    let q = base.rotation;
    JointState {
        header: Header::new("humanoid28", 7, 0.01, 0),
        base: Pose { position: base.translation.vector.into(), orientation: [q.i, q.j, q.k, q.w] },
        q: m.home().to_vec(),
        q_vel: vec![0.0; m.nq()],
        errors: TaskErrors::default(),
        at_position_limit: Vec::new(),
        at_velocity_limit: Vec::new(),
        status: IkStatus::Ok,
        solver_iterations: 0,
        solve_time_us: 0.0,
    }
}

fn find<'a>(t: &'a [FrameTransform], child: &str) -> &'a FrameTransform {
    t.iter().find(|f| f.child_frame_id == child).unwrap_or_else(|| panic!("no frame {child}"))
}

/// humanoid28 with its soles given as its foot links at the offsets of its sole links (0.069 m
/// down), and its torso frame moved off its link: the offset frames are frames of the scene,
/// the soles where the sole links are.
#[test]
fn robot_config_frames_at_an_offset_are_frames_of_their_own() {
    let path = robot_config_path("humanoid28");
    let mut config: RobotConfig = load(&path).unwrap();
    let at = |link: &str, xyz: [f64; 3]| Frame { link: link.into(), xyz, rpy: [0.0; 3] };
    config.frames.left_sole = at("LFoot", [0.0, 0.0, -0.069]);
    config.frames.right_sole = at("RFoot", [0.0, 0.0, -0.069]);
    config.frames.torso = at("torso", [0.0, 0.0, 0.25]);
    let mut body = Body::load(&config, &path).unwrap();
    let names: Vec<&str> = body.link_names().skip(33).collect();
    assert_eq!(names, ["frames/left_sole", "frames/right_sole", "frames/torso"]);
    let joints = joints_at_home(&body);
    let tf = body.link_transforms("k", &joints, 0).unwrap().transforms;
    assert_eq!(tf.len(), 36);
    for (frame, link) in [("frames/left_sole", "l_sole"), ("frames/right_sole", "r_sole")] {
        let (a, b) = (find(&tf, frame), find(&tf, link));
        assert_eq!((a.translation, a.rotation), (b.translation, b.rotation), "{frame}");
    }
    let (torso, link) = (find(&tf, "frames/torso"), find(&tf, "torso"));
    let (p, q) = (torso.translation.unwrap(), link.translation.unwrap());
    let d = ((p.x - q.x).powi(2) + (p.y - q.y).powi(2) + (p.z - q.z).powi(2)).sqrt();
    assert!((d - 0.25).abs() < 1e-12 && torso.rotation == link.rotation, "{p:?} {q:?}");
}

#[test]
fn every_link_has_a_frame_and_the_soles_sit_where_the_model_measured_them_at_home() {
    let mut body = humanoid();
    let urdf_links = 33; // <link> elements of models/humanoid28/humanoid28.urdf
    assert_eq!(body.link_names().count(), urdf_links);
    let joints = joints_at_home(&body);
    let ns = log_time_ns(joints.header.t);
    let tf = body.link_transforms("k", &joints, ns).unwrap().transforms;
    assert_eq!(tf.len(), urdf_links);
    assert!(tf.iter().all(|f| f.parent_frame_id == wpg_viz::WORLD_FRAME));
    let stamp = tf[0].timestamp.unwrap();
    assert_eq!(stamp.total_nanos(), LOG_TIME_BASE_NS + 70_000_000);
    // The home sole poses of the gait geometry, measured when the model was loaded.
    let g = body.model().gait_geometry();
    for (frame, home) in [("l_sole", g.home_lsole), ("r_sole", g.home_rsole)] {
        let f = find(&tf, frame);
        let p = f.translation.unwrap();
        let q = f.rotation.unwrap();
        assert!((p.x - home.x).abs() < 1e-9, "{frame} x {} vs {}", p.x, home.x);
        assert!((p.y - home.y).abs() < 1e-9, "{frame} y {} vs {}", p.y, home.y);
        assert!((p.z - home.z).abs() < 1e-9, "{frame} z {} vs {}", p.z, home.z);
        // Level, heading `home.yaw`.
        let yaw = 2.0 * q.z.atan2(q.w);
        assert!(q.x.abs() < 1e-9 && q.y.abs() < 1e-9, "{frame} tilted: {q:?}");
        assert!((yaw - home.yaw).abs() < 1e-9);
    }
    // A wrong joint count names the key and both counts.
    let mut bad = joints.clone();
    bad.q.pop();
    let e = body.link_transforms("wpg/humanoid28/wbik/joints", &bad, ns).unwrap_err();
    assert!(matches!(e, VizError::JointCount { got: 27, expected: 28, .. }), "{e}");
    assert!(e.to_string().contains("wpg/humanoid28/wbik/joints"), "{e}");
    let mut bad = joints;
    bad.base.orientation = [0.0, 0.0, 0.0, 2.0];
    assert!(matches!(
        body.link_transforms("k", &bad, ns),
        Err(VizError::BadQuaternion { field: "base", .. })
    ));
}

#[test]
fn the_visuals_are_the_urdf_primitives_on_their_links() {
    let body = humanoid();
    assert!(body.skipped().is_empty(), "{:?}", body.skipped());
    let update = body.entities(LOG_TIME_BASE_NS);
    let count = |e: &SceneEntity| e.cubes.len() + e.cylinders.len() + e.spheres.len();
    // 39 <visual> elements in the URDF, all primitives.
    assert_eq!(update.entities.iter().map(count).sum::<usize>(), 39);
    let links: Vec<&str> = body.link_names().collect();
    for e in &update.entities {
        assert!(links.contains(&e.frame_id.as_str()) && e.frame_locked, "{}", e.frame_id);
    }
    // The thigh: <cylinder radius="0.06" length="0.2"/> at z = -0.1.
    let thigh = update.entities.iter().find(|e| e.frame_id == "LThigh").unwrap();
    let c = &thigh.cylinders[0];
    let size = c.size.unwrap();
    assert_eq!((size.x, size.y, size.z), (0.12, 0.12, 0.2));
    assert_eq!(c.pose.unwrap().position.unwrap().z, -0.1);
}

fn reference(support: Support, lfoot: FootPose, rfoot: FootPose) -> CartesianRef {
    let sagittal = SagittalState { support, lfoot, rfoot, ..SagittalState::default() };
    let mut r = CartesianRef::empty(Header::new("r", 3, 0.01, 0), sagittal);
    r.com = [0.0, 0.0, 0.8];
    r.t_world_lsole.position = [lfoot.x, lfoot.y, 0.0];
    r.t_world_rsole.position = [rfoot.x, rfoot.y, 0.0];
    r
}

fn foot(x: f64, y: f64, yaw: f64) -> FootPose {
    FootPose { x, y, z: 0.0, yaw }
}

#[test]
fn footprints_and_the_support_polygon_have_the_sole_size() {
    let (length, width) = (0.2, 0.1);
    let mut gait = GaitScene::new(length, width);
    let (l, r) = (foot(0.0, 0.1, 0.0), foot(0.0, -0.1, 0.0));
    let update = gait.reference(&reference(Support::Double, l, r), 0);
    let entity = |u: &foxglove::messages::SceneUpdate, id: &str| {
        u.entities.iter().find(|e| e.id == id).unwrap().clone()
    };
    let prints = entity(&update, "footprints/landed");
    assert_eq!(prints.lines[0].r#type, line_primitive::Type::LineList as i32);
    // Two soles, 4 edges each, 2 points per edge.
    assert_eq!(prints.lines[0].points.len(), 16);
    let xs: Vec<f64> = prints.lines[0].points.iter().map(|p| p.x).collect();
    assert!(xs.iter().all(|x| (x.abs() - 0.5 * length).abs() < 1e-12), "{xs:?}");
    // Double support: the hull of both soles, a 0.2 × 0.3 rectangle.
    let polygon = entity(&update, "support_polygon");
    let pts = &polygon.lines[0].points;
    assert_eq!(pts.len(), 4);
    let ys: Vec<f64> = pts.iter().map(|p| p.y).collect();
    let y_max = ys.iter().cloned().fold(f64::MIN, f64::max);
    let y_min = ys.iter().cloned().fold(f64::MAX, f64::min);
    assert!(
        (y_max - (0.1 + 0.5 * width)).abs() < 1e-12 && (y_min + 0.1 + 0.5 * width).abs() < 1e-12
    );

    // The right foot swings (single support on the left): no new footprint, the polygon is the
    // left sole. Then it lands turned by 90°, 0.3 m ahead: a third footprint, whose corners are
    // the sole's rotated (length along y).
    let swing = foot(0.15, -0.1, 0.5);
    let update = gait.reference(&reference(Support::Single(Side::Left), l, swing), 1);
    assert_eq!(gait.landed().count(), 2);
    let polygon = entity(&update, "support_polygon");
    assert!(polygon.lines[0].points.iter().all(|p| p.y > 0.0));
    let landed = foot(0.3, -0.1, std::f64::consts::FRAC_PI_2);
    gait.reference(&reference(Support::Double, l, landed), 2);
    let prints: Vec<_> = gait.landed().collect();
    assert_eq!(prints.len(), 3);
    assert_eq!(*prints[2], (Side::Right, landed));
    let corners = wpg_common::geometry::sole_corners(&landed, length, width);
    // Rear right corner of a sole facing +y: behind (−y) and to its right (+x).
    assert!((corners[0].x - (0.3 + 0.5 * width)).abs() < 1e-12);
    assert!((corners[0].y - (-0.1 - 0.5 * length)).abs() < 1e-12);
}

#[test]
fn reference_frames_carry_the_reference_com_and_soles() {
    let mut r = reference(Support::Double, foot(0.01, 0.1, 0.0), foot(0.02, -0.1, 0.0));
    r.com = [0.05, 0.01, 0.79];
    let tf = GaitScene::reference_frames(&r, 5).unwrap().transforms;
    let com = find(&tf, wpg_viz::REF_COM_FRAME).translation.unwrap();
    assert_eq!((com.x, com.y, com.z), (0.05, 0.01, 0.79));
    assert_eq!(find(&tf, wpg_viz::REF_RSOLE_FRAME).translation.unwrap().x, 0.02);
    r.waist_orientation = [0.0; 4];
    assert!(GaitScene::reference_frames(&r, 5).is_none());
}

#[test]
fn json_channels_have_the_message_schema() {
    let body = humanoid();
    let msg = AnyMessage::JointState(Box::new(joints_at_home(&body)));
    let (name, schema) = json_schema(&msg);
    assert_eq!(name, "JointState");
    let schema: serde_json::Value = serde_json::from_slice(&schema).unwrap();
    let value: serde_json::Value = serde_json::from_slice(&json_body(&msg)).unwrap();
    let required = schema["required"].as_array().unwrap();
    assert!(required.len() >= 9, "{required:?}");
    for field in required {
        assert!(value.get(field.as_str().unwrap()).is_some(), "{field} missing");
    }
    assert_eq!(value["q"].as_array().unwrap().len(), 28);
    assert_eq!(log_time_ns(1.5), LOG_TIME_BASE_NS + 1_500_000_000);
}

#[test]
fn meshes_resolve_through_the_search_path_or_are_reported() {
    let dir = std::env::temp_dir().join(format!("wpg-viz-published-{}", std::process::id()));
    let path = wpg_model::test_support::published_layout(&dir);
    let config: RobotConfig = load(&path).unwrap();
    let body = Body::load(&config, &path).unwrap();
    assert!(body.skipped().is_empty(), "{:?}", body.skipped());
    let update = body.entities(LOG_TIME_BASE_NS);
    let models: Vec<_> = update.entities.iter().flat_map(|e| &e.models).collect();
    // The pelvis's package:// mesh, the left hand's relative one and the two fingers'.
    assert_eq!(models.len(), 4);
    let pelvis = update.entities.iter().find(|e| e.frame_id == "pelvis").unwrap();
    assert_eq!(pelvis.models[0].media_type, "model/stl");
    assert_eq!(&pelvis.models[0].data[..], b"solid m\nendsolid m\n");
    // A mesh that does not resolve is not shown, and said so with its link and URI.
    std::fs::remove_file(dir.join("pkgs/humanoid28/meshes/pelvis.stl")).unwrap();
    let body = Body::load(&config, &path).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(body.skipped().len(), 1, "{:?}", body.skipped());
    let why = &body.skipped()[0];
    assert!(
        why.contains("pelvis") && why.contains("package://humanoid28/meshes/pelvis.stl"),
        "{why}"
    );
}

#[test]
fn the_measured_cop_is_shown_on_the_ground_and_removed_when_unloaded() {
    use wpg_common::msgs::{FootContact, SimState};
    let gait = GaitScene::new(0.2, 0.1);
    let contact = |z: f64| FootContact {
        sole: Pose { position: [0.0, 0.0, z], orientation: [0.0, 0.0, 0.0, 1.0] },
        force: [0.0; 3],
        torque: [0.0; 3],
        cop: None,
    };
    let mut m = SimState {
        header: Header::new("r", 9, 0.01, 0),
        base: Pose::default(),
        base_twist: [0.0; 6],
        q: Vec::new(),
        q_vel: Vec::new(),
        torque: Vec::new(),
        com: [0.1, 0.0, 0.8],
        com_vel: [0.0; 3],
        feet: [contact(0.002), contact(0.001)],
        cop: Some([0.12, -0.03]),
        fall: None,
    };
    let update = gait.measured(&m, 5);
    let cop = update.entities.iter().find(|e| e.id == "cop").unwrap();
    let p = cop.spheres[0].pose.unwrap().position.unwrap();
    // On the lower sole's ground height.
    assert_eq!((p.x, p.y, p.z), (0.12, -0.03, 0.001));
    let com = update.entities.iter().find(|e| e.id == "com_measured").unwrap();
    assert_eq!(com.spheres[0].pose.unwrap().position.unwrap().z, 0.8);
    m.cop = None;
    let update = gait.measured(&m, 6);
    assert!(update.entities.iter().all(|e| e.id != "cop"));
    assert_eq!(update.deletions.len(), 1);
    assert_eq!(update.deletions[0].id, "cop");
}

#[test]
fn the_planned_footprints_are_the_plans_footholds_at_the_sole_size() {
    use wpg_common::msgs::{Foothold, GaitState, ZmpPlan, ZmpSegment};
    let (length, width) = (0.2, 0.1);
    let gait = GaitScene::new(length, width);
    let footholds = vec![
        Foothold { side: Side::Right, pose: foot(0.3, -0.1, 0.0) },
        Foothold { side: Side::Left, pose: foot(0.6, 0.1, std::f64::consts::FRAC_PI_2) },
    ];
    let g = GaitState {
        header: Header::new("r", 3, 0.01, 0),
        sagittal: SagittalState::default(),
        zmp_plan: ZmpPlan {
            segments: vec![ZmpSegment::hold([0.0, 0.1], 40)],
            compensation: Vec::new(),
            footholds,
        },
        plan_version: 1,
    };
    let update = gait.plan(&g, 0);
    let planned = update.entities.iter().find(|e| e.id == "footprints/planned").unwrap();
    let pts = &planned.lines[0].points;
    // Two soles, 4 edges each, 2 points per edge.
    assert_eq!(pts.len(), 16);
    // The first: 0.2 long along x around x = 0.3; the second turned 90°: 0.1 wide along x.
    assert!(pts[..8].iter().all(|p| ((p.x - 0.3).abs() - 0.5 * length).abs() < 1e-12));
    assert!(pts[8..].iter().all(|p| ((p.x - 0.6).abs() - 0.5 * width).abs() < 1e-12));
    assert!(pts[8..].iter().all(|p| ((p.y - 0.1).abs() - 0.5 * length).abs() < 1e-12));
}

/// A sink that counts the messages it receives per topic.
struct Counter {
    id: foxglove::SinkId,
    counts: std::sync::Mutex<std::collections::BTreeMap<String, usize>>,
}

impl Counter {
    fn new() -> std::sync::Arc<Self> {
        std::sync::Arc::new(Counter { id: foxglove::SinkId::next(), counts: Default::default() })
    }

    fn count(&self, topic: &str) -> usize {
        self.counts.lock().unwrap().get(topic).copied().unwrap_or(0)
    }
}

impl foxglove::Sink for Counter {
    fn id(&self) -> foxglove::SinkId {
        self.id
    }

    fn log(
        &self,
        channel: &foxglove::RawChannel,
        _msg: &[u8],
        _metadata: &foxglove::Metadata,
    ) -> Result<(), foxglove::FoxgloveError> {
        *self.counts.lock().unwrap().entry(channel.topic().to_owned()).or_default() += 1;
        Ok(())
    }
}

#[test]
fn the_geometry_is_logged_once_and_again_only_to_a_late_subscriber() {
    let context = foxglove::Context::new();
    let (early, late) = (Counter::new(), Counter::new());
    context.add_sink(early.clone());
    context.add_sink(late.clone());
    let mut scene = wpg_viz::Scene::new(&context, humanoid());
    let mut joints = joints_at_home(scene.body());
    let key = "wpg/humanoid28/wbik/joints";
    let mut log_tick = |scene: &mut wpg_viz::Scene, tick: u64| {
        joints.header = Header::new("humanoid28", tick, 0.01, 0);
        scene.log(key, &AnyMessage::JointState(Box::new(joints.clone()))).unwrap();
    };
    // 30 s of walk at 100 Hz: the mesh-carrying geometry once, a link frame per tick.
    for tick in 0..3000 {
        log_tick(&mut scene, tick);
    }
    assert_eq!(early.count(wpg_viz::TOPIC_ROBOT), 1);
    assert_eq!(early.count(wpg_viz::TOPIC_TRANSFORMS), 3000);
    // A viewer that subscribes late gets it with the next tick, and nobody else does.
    scene.geometry_requests().request(foxglove::Sink::id(&*late));
    log_tick(&mut scene, 3000);
    log_tick(&mut scene, 3001);
    assert_eq!((early.count(wpg_viz::TOPIC_ROBOT), late.count(wpg_viz::TOPIC_ROBOT)), (1, 2));
    // Time going back (a new run seen by the same bridge): logged again, to everyone.
    log_tick(&mut scene, 0);
    assert_eq!((early.count(wpg_viz::TOPIC_ROBOT), late.count(wpg_viz::TOPIC_ROBOT)), (2, 3));
    assert_eq!(early.count(key), 3003);
}

#[test]
fn json_channels_are_capped_and_the_refusal_names_the_key() {
    let context = foxglove::Context::new();
    let mut scene = wpg_viz::Scene::new(&context, humanoid());
    let msg = AnyMessage::JointState(Box::new(joints_at_home(scene.body())));
    for i in 0..wpg_viz::MAX_JSON_CHANNELS {
        scene.log(&format!("wpg/humanoid28/k{i}"), &msg).unwrap();
    }
    // Known keys still log; a new one is refused.
    scene.log("wpg/humanoid28/k0", &msg).unwrap();
    let e = scene.log("wpg/humanoid28/invented", &msg).unwrap_err();
    assert!(matches!(e, VizError::TooManyKeys { max: 256, .. }), "{e}");
    assert!(e.to_string().contains("wpg/humanoid28/invented"), "{e}");
}

#[test]
fn a_nan_is_null_in_json_and_the_schema_admits_it() {
    use wpg_common::msgs::ServiceStatus;
    let status = ServiceStatus {
        header: Header::new("humanoid28", 4, 0.01, 0),
        service: "lateral".into(),
        rate_hz: 100.0,
        last_tick: 4,
        lost: 0,
        duplicated: 0,
        reordered: 0,
        late: 0,
        latency_p50_us: f64::NAN,
        latency_p99_us: f64::NAN,
        degraded: None,
    };
    let msg = AnyMessage::ServiceStatus(Box::new(status));
    let value: serde_json::Value = serde_json::from_slice(&json_body(&msg)).unwrap();
    assert!(value["latency_p50_us"].is_null() && value["rate_hz"] == 100.0);
    let (_, schema) = json_schema(&msg);
    let schema: serde_json::Value = serde_json::from_slice(&schema).unwrap();
    let number_or_null = serde_json::json!(["number", "null"]);
    for field in ["latency_p50_us", "rate_hz"] {
        assert_eq!(schema["properties"][field]["type"], number_or_null, "{field}");
    }
    // Integers stay integers.
    assert_eq!(schema["properties"]["lost"]["type"], "integer");
}
