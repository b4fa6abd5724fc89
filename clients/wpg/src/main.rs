//! `wpg`: run the hybrid walking pattern generator offline, bring the networked services up,
//! steer them, and look inside.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use wpg::stdout::Out;
use wpg_common::config::Scenario;
use wpg_common::msgs::{AckOutcome, CommandKind};
use wpg_node::NodeArgs;

#[derive(Parser)]
#[command(name = "wpg", version, about = "Hybrid walking pattern generator (Ruscelli et al. 2021)")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a scenario offline (one process, no network) and write CSV files and plots.
    Sim {
        /// Scenario file (config/scenarios/*.toml).
        #[arg(long)]
        scenario: PathBuf,
        /// Output directory (created).
        #[arg(long)]
        out: PathBuf,
        /// Also run the whole-body IK and write joints.csv.
        #[arg(long)]
        ik: bool,
        /// Skip the PNG plots.
        #[arg(long)]
        no_plots: bool,
        /// Walk this robot config (config/robots/*.toml) instead of the scenario's robot.
        #[arg(long, value_name = "CONFIG")]
        robot: Option<PathBuf>,
        /// Also write the run as an MCAP recording (the 3D scene and every message, for
        /// Foxglove) to FILE; runs the whole-body IK (the links' frames need the joints).
        #[arg(long, value_name = "FILE")]
        mcap: Option<PathBuf>,
    },
    /// Start the router and the services of a compose file; with --walk, play a scenario.
    Up(UpArgs),
    /// Send gait commands: one-shot with a flag, interactive keyboard mode without.
    Teleop {
        /// Robot to steer (default: the only one alive).
        #[arg(long)]
        robot: Option<String>,
        /// Start the walk and hold it (the deadman's lease) until it ends: Ctrl-C, or losing
        /// this process, stops it; `wpg teleop --stop` from elsewhere ends it too.
        #[arg(long, group = "cmd")]
        start: bool,
        #[arg(long, group = "cmd")]
        stop: bool,
        /// Heading change for the next step [deg], positive = left.
        #[arg(long, group = "cmd", value_name = "DEG", allow_negative_numbers = true)]
        steer: Option<f64>,
        /// Stride (same-foot travel per step) [m].
        #[arg(long, group = "cmd", value_name = "M")]
        stride: Option<f64>,
        /// Lateral distance between the soles [m].
        #[arg(long, group = "cmd", value_name = "M")]
        feet_distance: Option<f64>,
        /// Interactive mode: steering per arrow key [deg].
        #[arg(long, default_value_t = 10.0)]
        steer_step: f64,
        /// Interactive mode: stride change per arrow key [m].
        #[arg(long, default_value_t = 0.02)]
        stride_step: f64,
        /// Interactive mode: feet-distance change per key [m].
        #[arg(long, default_value_t = 0.01)]
        feet_distance_step: f64,
        #[command(flatten)]
        node: NodeArgs,
    },
    /// Which services are alive, their tick rate, last tick, lost/late ticks and latency.
    Status {
        #[arg(long)]
        robot: Option<String>,
        /// How long to listen for health reports [s].
        #[arg(long, default_value_t = 1.5)]
        window: f64,
        #[command(flatten)]
        node: NodeArgs,
    },
    /// Robot configuration tools.
    Robot {
        #[command(subcommand)]
        command: RobotCmd,
    },
    /// Record every message of a running pipeline (wpg/{robot}/**) and its 3D scene to an
    /// MCAP file, until the walk ends or Ctrl-C.
    Record {
        /// MCAP file to write (overwritten).
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        scene: SceneArgs,
        /// Keep recording after the walk ends (until Ctrl-C).
        #[arg(long)]
        keep: bool,
        #[command(flatten)]
        node: NodeArgs,
    },
    /// Serve a running pipeline's 3D scene and messages (wpg/{robot}/**) live to the Foxglove
    /// app over its WebSocket protocol, until Ctrl-C.
    View {
        /// Address the WebSocket server listens on.
        #[arg(long, default_value = "127.0.0.1:8765")]
        bind: std::net::SocketAddr,
        #[command(flatten)]
        scene: SceneArgs,
        #[command(flatten)]
        node: NodeArgs,
    },
    /// Print the messages on a key expression as JSON lines (e.g. 'wpg/humanoid28/**').
    Echo {
        key_expr: String,
        /// Stop after this many messages.
        #[arg(long)]
        count: Option<u64>,
        #[command(flatten)]
        node: NodeArgs,
    },
}

/// Which robot `wpg record` and `wpg view` show.
#[derive(clap::Args)]
struct SceneArgs {
    /// Robot to show (default: the only one alive).
    #[arg(long)]
    robot: Option<String>,
    /// Its robot config, for its links and geometry (default: config/robots/ROBOT.toml).
    #[arg(long, value_name = "FILE")]
    robot_config: Option<PathBuf>,
}

impl SceneArgs {
    /// The robot's name and body.
    async fn resolve(self, session: &zenoh::Session) -> Result<(String, wpg_viz::Body)> {
        let robot = wpg::teleop::pick_robot(session, self.robot.as_deref()).await?;
        let body = wpg::viz::load_body(&wpg::viz::robot_config_path(&robot, self.robot_config))?;
        for s in body.skipped() {
            eprintln!("not shown: {s}");
        }
        Ok((robot, body))
    }
}

/// `wpg record`.
async fn record(out: PathBuf, scene: SceneArgs, keep: bool, node: NodeArgs) -> Result<()> {
    let session = node.open(wpg_node::auth::OBSERVER).await?;
    let (robot, body) = scene.resolve(&session).await?;
    let bridge = wpg::viz::Bridge::subscribe(&session, &robot).await?;
    let mut rec = wpg::viz::McapRecording::create(&out, body)?;
    eprintln!("recording wpg/{robot}/** to {} (Ctrl-C stops)", out.display());
    let until = if keep { wpg::viz::Until::Stopped } else { wpg::viz::Until::WalkEnd };
    let summary = bridge.run(&mut rec.scene, until, std::future::pending()).await?;
    // Unsubscribed before the session closes: with the walk still publishing, the bridge's
    // channel, no longer read, fills and holds up the session's receiving, and its close
    // with it (timed out after 10 s, an error exit for a recording written whole).
    drop(bridge);
    let (path, size) = rec.close()?;
    report_bridge(&summary);
    eprintln!("wrote {} ({size} bytes)", path.display());
    session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// `wpg view`.
async fn view(bind: std::net::SocketAddr, scene: SceneArgs, node: NodeArgs) -> Result<()> {
    let session = node.open(wpg_node::auth::OBSERVER).await?;
    let (robot, body) = scene.resolve(&session).await?;
    let bridge = wpg::viz::Bridge::subscribe(&session, &robot).await?;
    let mut live = wpg::viz::LiveView::start(bind, body).await?;
    eprintln!(
        "serving wpg/{robot}/** to Foxglove on ws://{}:{} (open connection → Foxglove WebSocket); Ctrl-C stops",
        bind.ip(),
        live.port()
    );
    let until = wpg::viz::Until::Stopped;
    let summary = bridge.run(&mut live.scene, until, std::future::pending()).await?;
    // Unsubscribed before the session closes (see `record`).
    drop(bridge);
    live.stop().await;
    report_bridge(&summary);
    session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

fn report_bridge(s: &wpg::viz::BridgeSummary) {
    eprintln!("{} messages, last joints tick {:?}", s.messages, s.last_tick);
    if s.lost_joints > 0 {
        eprintln!(
            "{} joint ticks lost: not received (the router drops what an observer cannot take \
             at once; this machine did not run the bridge in time)",
            s.lost_joints
        );
    }
    if let Some(why) = &s.first_rejection {
        eprintln!("{} messages not shown; the first: {why}", s.rejected);
    }
}

#[derive(Subcommand)]
enum RobotCmd {
    /// Identify the swing leg's whole-body ZMP error on the robot (a calibration walk through
    /// the IK) and print the `[multibody]` section of its config.
    Calibrate {
        /// Robot config (config/robots/*.toml).
        #[arg(long)]
        robot: PathBuf,
        /// Gait settings of the calibration walk.
        #[arg(long, default_value = "config/gait.toml")]
        gait: PathBuf,
        /// Preview controller settings.
        #[arg(long, default_value = "config/lateral.toml")]
        lateral: PathBuf,
    },
    /// Propose a robot config for a URDF (frames, sole, a bent-knee home posture solved by the
    /// IK, IK settings) and print it as commented TOML.
    Init {
        /// URDF file, or package://PKG/path resolved through the package search path.
        urdf: String,
        /// Write the config to this file instead of printing it (its `urdf` is then relative
        /// to the file).
        #[arg(long, value_name = "FILE")]
        out: Option<PathBuf>,
        /// Robot name (default: the URDF's).
        #[arg(long)]
        name: Option<String>,
        /// CoM height above the soles at home [m] (default: the straight-legged height less
        /// 6 % of the leg length).
        #[arg(long, value_name = "M")]
        com_height: Option<f64>,
    },
    /// Load a robot config against its URDF, print its geometry and walk a scenario on it
    /// through the IK (joints near their limits), or name its problems.
    Check {
        /// Robot config (config/robots/*.toml).
        config: PathBuf,
        /// Scenario whose commands are walked.
        #[arg(long, default_value = "config/scenarios/paper_fig10.toml")]
        scenario: PathBuf,
        /// Report joints that come closer than this to a position limit [rad or m].
        #[arg(long, default_value_t = 0.05)]
        margin: f64,
    },
}

fn robot(command: RobotCmd) -> Result<()> {
    match command {
        RobotCmd::Calibrate { robot, gait, lateral } => {
            let stack = wpg_common::config::Stack::load(&robot, &gait, &lateral)?;
            let c = wpg::calibrate::calibrate(&stack)?;
            write!(Out, "{}", wpg::calibrate::toml_section(&c))
        }
        RobotCmd::Init { urdf, out, name, com_height } => {
            let started = std::time::Instant::now();
            let (path, key) = wpg::robot_init::urdf_and_key(&urdf, out.as_deref())?;
            let options = wpg::robot_init::InitOptions { name, com_height };
            let proposal = wpg::robot_init::propose(&path, &key, &options)?;
            let text = proposal.to_toml();
            match &out {
                Some(file) => {
                    std::fs::write(file, &text)
                        .with_context(|| format!("writing {}", file.display()))?;
                    eprintln!("wrote {}", file.display());
                }
                None => write!(Out, "{text}")?,
            }
            eprintln!("proposed in {:.2} s", started.elapsed().as_secs_f64());
            Ok(())
        }
        RobotCmd::Check { config, scenario, margin } => {
            let report = wpg::robot_check::check(&config, &scenario, margin)?;
            write!(Out, "{}", report.describe(&scenario, margin))
        }
    }
}

fn sim(
    scenario: PathBuf,
    out: PathBuf,
    ik: bool,
    no_plots: bool,
    robot: Option<PathBuf>,
    mcap: Option<PathBuf>,
) -> Result<()> {
    let mut stdout = Out;
    let mut s = Scenario::load(&scenario)?;
    if let Some(robot) = &robot {
        wpg::robot::swap_robot(&mut s, robot)?;
    }
    let started = std::time::Instant::now();
    let (run, mcap) = match mcap {
        None => (wpg::sim::simulate(&s, ik)?, None),
        Some(path) => {
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let body = wpg_viz::Body::load(&s.stack.robot, &s.stack.robot_path)?;
            let mut rec = wpg::viz::McapRecording::create(&path, body)?;
            let robot = s.stack.robot.name.as_str();
            let run = wpg::sim::simulate_with(&s, true, |p, j| rec.offline_tick(robot, p, j))?;
            (run, Some(rec.close()?))
        }
    };
    let elapsed = started.elapsed();
    let files = wpg::sim::write_outputs(&s, &run, &out, !no_plots)
        .with_context(|| format!("writing {}", out.display()))?;
    let ticks = run.references.len();
    let simulated = ticks as f64 * s.stack.gait.dt;
    writeln!(stdout, "{}: {}", scenario.display(), s.description)?;
    if let Some(robot) = &robot {
        writeln!(stdout, "  robot {} ({})", s.stack.robot.name, robot.display())?;
    }
    writeln!(
        stdout,
        "  {ticks} ticks ({simulated:.2} s simulated) in {:.3} s wall, {:.0}x real time; {} steps landed; final state {}",
        elapsed.as_secs_f64(),
        simulated / elapsed.as_secs_f64().max(1e-9),
        run.landings.len(),
        run.final_state().name()
    )?;
    for a in &run.acks {
        writeln!(stdout, "  {}", wpg::teleop::describe(a))?;
    }
    writeln!(
        stdout,
        "  ZMP margin to the support polygon by step kind [mm] (> 0 inside; switches: the 30 ms around a support switch):"
    )?;
    writeln!(
        stdout,
        "  {:>14} {:>6} {:>12} {:>14} {:>10} {:>14} {:>16} {:>10} {:>9}",
        "step kind",
        "ticks",
        "cart-table",
        "+ switches",
        "sideways",
        "whole-body",
        "+ switches",
        "yaw [N·m]",
        "friction"
    )?;
    let mm = |v: f64| if v.is_finite() { format!("{:+.1}", 1e3 * v) } else { "-".into() };
    let mm_opt = |v: Option<f64>| v.map_or("-".into(), mm);
    for c in wpg::feasibility::summarise(&run.feasibility) {
        writeln!(
            stdout,
            "  {:>14} {:>6} {:>12} {:>14} {:>10} {:>14} {:>16} {:>10.1} {:>9.3}",
            c.class.name(),
            c.ticks,
            mm(c.cart_table),
            mm(c.cart_table_all),
            mm(c.cart_table_sideways),
            mm_opt(c.whole_body),
            mm_opt(c.whole_body_all),
            c.yaw_moment,
            c.friction_ratio
        )?;
    }
    for f in files.files {
        writeln!(stdout, "  wrote {}", f.display())?;
    }
    if let Some((path, size)) = mcap {
        writeln!(stdout, "  wrote {} ({size} bytes)", path.display())?;
        if !no_plots {
            // The scene at the middle of the walk.
            let mid = run.references.len() / 2;
            let mut body = wpg_viz::Body::load(&s.stack.robot, &s.stack.robot_path)?;
            let png = out.join("scene.png");
            let title = format!(
                "{}: the 3D scene at t = {:.2} s",
                s.stack.robot.name, run.references[mid].header.t
            );
            wpg::scene_png::write(
                &png,
                &title,
                &mut body,
                &run.references[..=mid],
                &run.joints[mid],
            )?;
            writeln!(stdout, "  wrote {}", png.display())?;
        }
    }
    Ok(())
}

/// Exit status of `wpg up --walk S --sim` when the simulated robot fell.
const EXIT_FELL: u8 = 2;

/// `wpg up`'s options.
#[derive(clap::Args)]
struct UpArgs {
    /// Compose file.
    #[arg(long, default_value = "deploy/compose.toml")]
    compose: PathBuf,
    /// Run only this host's share of the compose file.
    #[arg(long)]
    host: Option<String>,
    /// Play this scenario's commands through the network (the services run with its
    /// settings), show live progress, and stop everything when it is over.
    #[arg(long, value_name = "SCENARIO", conflicts_with = "scenario")]
    walk: Option<PathBuf>,
    /// Run the services with this scenario's robot, gait and lateral settings, without
    /// playing its commands (e.g. the other hosts of a multi-host --walk).
    #[arg(long, value_name = "SCENARIO")]
    scenario: Option<PathBuf>,
    /// With --walk or --scenario: walk it with this robot config instead of the scenario's
    /// (e.g. config/robots/talos.toml), every service and the simulator.
    #[arg(long, value_name = "CONFIG")]
    robot: Option<PathBuf>,
    /// Drive the pipeline on an external lockstep clock (the launcher acts as the
    /// simulator) instead of the footstep service's wall clock.
    #[arg(long)]
    external_clock: bool,
    /// Also run the simulated robot (the compose file's "sim" profile: MuJoCo physics
    /// servoing the model to the IK's joints), which clocks the pipeline: in real time
    /// (steer with `wpg teleop`), or with --walk in lockstep as fast as the physics runs,
    /// ending with a verdict (exit status 2 if the robot fell).
    #[arg(long, conflicts_with = "external_clock")]
    sim: bool,
    /// With --walk: write trajectory.csv, footsteps.csv and joints.csv of what the
    /// pipeline published into this directory (and with --sim the simulator's sim.csv), and
    /// walk.mcap, the MCAP recording of every message and the 3D scene.
    #[arg(long, value_name = "DIR")]
    record: Option<PathBuf>,
    /// Use this router endpoint instead of the compose file's (e.g. tcp/127.0.0.1:7500).
    #[arg(long, value_name = "ENDPOINT")]
    router: Option<String>,
    /// When the pipeline stops, write the chain latency of every tick (from the
    /// scheduler issuing it to the joints answering it) [µs] into FILE as `tick µs` lines
    /// (the latency benchmark reads it).
    #[arg(long, value_name = "FILE")]
    latency_log: Option<PathBuf>,
    /// Run the pipeline's processes under SCHED_FIFO at this priority (1-99; needs
    /// CAP_SYS_NICE): a 1 kHz chain's tail latency stays under the period on a busy machine.
    #[arg(long, value_name = "PRIORITY", value_parser = clap::value_parser!(u8).range(1..=99))]
    rt_priority: Option<u8>,
}

async fn up(a: UpArgs) -> Result<ExitCode> {
    let UpArgs {
        compose,
        host,
        walk,
        scenario,
        robot,
        external_clock,
        sim,
        record,
        router,
        latency_log,
        rt_priority,
    } = a;
    if record.is_some() && walk.is_none() {
        bail!("--record needs --walk SCENARIO");
    }
    if robot.is_some() && walk.is_none() && scenario.is_none() {
        bail!("--robot replaces a scenario's robot: give --walk SCENARIO or --scenario SCENARIO");
    }
    let clock = match (sim, external_clock) {
        (true, _) => wpg::walk::Clock::Sim,
        (false, true) => wpg::walk::Clock::External,
        (false, false) => wpg::walk::Clock::Internal,
    };
    let mut extra_args = std::collections::BTreeMap::new();
    if sim {
        // With a scenario the driver issues the ticks; without, the simulator does, in real
        // time.
        let mut args: Vec<String> = match &walk {
            Some(_) => vec!["--ticks".into(), "follow".into()],
            None => vec!["--ticks".into(), "issue".into(), "--realtime".into()],
        };
        if let Some(dir) = &record {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            let dir = std::fs::canonicalize(dir)?;
            args.extend(["--record".into(), dir.display().to_string()]);
        }
        extra_args.insert("sim".to_owned(), args);
    }
    if let Some(file) = &latency_log {
        let file = std::path::absolute(file)?;
        extra_args.insert(
            "footstep".to_owned(),
            vec!["--latency-log".into(), file.display().to_string()],
        );
    }
    let opts = wpg::launcher::UpOptions {
        compose,
        host,
        scenario: walk.clone().or(scenario),
        robot: robot.clone(),
        external_clock: clock != wpg::walk::Clock::Internal,
        router,
        profiles: if sim { vec!["sim".into()] } else { Vec::new() },
        extra_args,
        stage_args: rt_priority
            .map(|p| vec!["--rt-priority".to_owned(), p.to_string()])
            .unwrap_or_default(),
    };
    let up = wpg::launcher::Up::start(&opts).await?;
    eprintln!("all services of robot {} are up", up.robot);
    let result = match &walk {
        Some(path) => {
            let mut scenario = Scenario::load(path)?;
            if let Some(r) = &robot {
                scenario.swap_robot(r)?;
            }
            eprintln!("walking {}: {}", path.display(), scenario.description);
            let names =
                wpg_model::RobotModel::load(&scenario.stack.robot, &scenario.stack.robot_path)?
                    .joint_names()
                    .to_vec();
            let mcap = match &record {
                Some(dir) => {
                    let body =
                        wpg_viz::Body::load(&scenario.stack.robot, &scenario.stack.robot_path)?;
                    let bridge = wpg::viz::Bridge::subscribe(&up.session, &up.robot).await?;
                    std::fs::create_dir_all(dir)
                        .with_context(|| format!("creating {}", dir.display()))?;
                    let rec = wpg::viz::McapRecording::create(&dir.join("walk.mcap"), body)?;
                    Some((bridge, rec))
                }
                None => None,
            };
            // The recorder runs as its own task: a flood of messages must not starve the walk.
            let (done, walked) = tokio::sync::oneshot::channel::<()>();
            let recorder = mcap.map(|(bridge, mut rec)| {
                tokio::spawn(async move {
                    let stopped = async {
                        let _ = walked.await;
                    };
                    bridge.run(&mut rec.scene, wpg::viz::Until::Stopped, stopped).await?;
                    rec.close()
                })
            });
            let r = wpg::walk::walk(&up.session, &scenario, clock, record.as_deref(), &names).await;
            let _ = done.send(());
            let mcap = match recorder {
                Some(task) => Some(task.await.context("the MCAP recorder task")?),
                None => None,
            };
            if let Ok(s) = &r {
                eprintln!(
                    "{} ticks, {} steps landed, {} references and {} joint messages lost",
                    s.ticks, s.landings, s.lost_references, s.lost_joints
                );
                if clock != wpg::walk::Clock::Internal {
                    eprintln!(
                        "tick → joints latency: p50 {:.0} µs, p99 {:.0} µs",
                        s.latency_p50_us, s.latency_p99_us
                    );
                }
                for f in &s.files {
                    eprintln!("wrote {}", f.display());
                }
            }
            if let Some((path, size)) = mcap.transpose()? {
                eprintln!("wrote {} ({size} bytes)", path.display());
            }
            r
        }
        None => {
            eprintln!("press Ctrl-C to stop; steer from another terminal with `wpg teleop`");
            wpg_node::shutdown_signal().await;
            Ok(wpg::walk::WalkSummary::default())
        }
    };
    // The simulator writes its sim.csv as it stops.
    up.stop().await?;
    let summary = result?;
    let Some(verdict) = summary.sim else {
        return Ok(ExitCode::SUCCESS);
    };
    if let Some(dir) = &record {
        eprintln!("wrote {}", dir.join("sim.csv").display());
    }
    eprintln!("simulated robot, {} steps landed:", summary.landings);
    for line in verdict.lines() {
        eprintln!("{line}");
    }
    Ok(if verdict.fall.is_some() { ExitCode::from(EXIT_FELL) } else { ExitCode::SUCCESS })
}

#[allow(clippy::too_many_arguments)]
async fn teleop(
    robot: Option<String>,
    kind: Option<CommandKind>,
    steps: wpg::teleop::Steps,
    node: NodeArgs,
) -> Result<ExitCode> {
    let session = node.open(wpg_node::auth::OPERATOR).await?;
    let robot = wpg::teleop::pick_robot(&session, robot.as_deref()).await?;
    let code = match kind {
        Some(kind) => {
            let mut t = wpg::teleop::Teleop::new(&session, &robot).await?;
            // Let the acknowledgement subscription reach the footstep service first.
            tokio::time::sleep(std::time::Duration::from_millis(200)).await;
            let ack = t.request(kind).await?;
            writeln!(Out, "{}", wpg::teleop::describe(&ack))?;
            if matches!(ack.outcome, AckOutcome::Refused { .. }) {
                ExitCode::from(1)
            } else {
                if kind == CommandKind::Start {
                    writeln!(Out, "holding the walk: Ctrl-C stops it (deadman)")?;
                    tokio::select! {
                        r = wpg::teleop::until_standing(&session, &robot) => r?,
                        _ = wpg_node::shutdown_signal() => {},
                    }
                }
                ExitCode::SUCCESS
            }
        }
        None => {
            wpg::teleop::interactive(&session, &robot, steps).await?;
            ExitCode::SUCCESS
        }
    };
    session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(code)
}

async fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Cmd::Sim { scenario, out, ik, no_plots, robot, mcap } => {
            sim(scenario, out, ik, no_plots, robot, mcap).map(|()| ExitCode::SUCCESS)
        }
        Cmd::Record { out, scene, keep, node } => {
            record(out, scene, keep, node).await.map(|()| ExitCode::SUCCESS)
        }
        Cmd::View { bind, scene, node } => {
            view(bind, scene, node).await.map(|()| ExitCode::SUCCESS)
        }
        Cmd::Up(a) => up(a).await,
        Cmd::Teleop {
            robot,
            start,
            stop,
            steer,
            stride,
            feet_distance,
            steer_step,
            stride_step,
            feet_distance_step,
            node,
        } => {
            let kind = if start {
                Some(CommandKind::Start)
            } else if stop {
                Some(CommandKind::Stop)
            } else if let Some(d) = steer {
                Some(CommandKind::Steer { phi: d.to_radians() })
            } else if let Some(m) = stride {
                Some(CommandKind::Stride { stride: m })
            } else {
                feet_distance.map(|m| CommandKind::FeetDistance { distance: m })
            };
            let steps = wpg::teleop::Steps {
                steer_deg: steer_step,
                stride_m: stride_step,
                feet_distance_m: feet_distance_step,
            };
            teleop(robot, kind, steps, node).await
        }
        Cmd::Status { robot, window, node } => {
            let session = node.open(wpg_node::auth::OBSERVER).await?;
            let all = wpg::introspect::gather(
                &session,
                robot.as_deref(),
                std::time::Duration::from_secs_f64(window),
            )
            .await?;
            write!(Out, "{}", wpg::introspect::format_status(&all))?;
            session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Robot { command } => robot(command).map(|()| ExitCode::SUCCESS),
        Cmd::Echo { key_expr, count, node } => {
            let session = node.open(wpg_node::auth::OBSERVER).await?;
            wpg::introspect::echo(&session, &key_expr, count).await?;
            session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
            Ok(ExitCode::SUCCESS)
        }
    }
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    match run(Cli::parse()).await {
        Ok(code) => code,
        // The reader of a report went away (`wpg sim … | head`): it has what it wanted.
        Err(e) if wpg::stdout::closed(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
