//! Playing a scenario's command script through the network (`wpg up --walk`), with live
//! progress, optionally on an external lockstep clock (the launcher acting as the
//! simulator), optionally recording what the pipeline publishes into the same files
//! `wpg sim` writes.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use wpg_common::config::Scenario;
use wpg_common::keys::{self, Service};
use wpg_common::msgs::{
    CartesianRef, Command, CommandAck, GaitState, Header, JointState, Tick, WalkState,
};
use wpg_footstep::landing_of;
use wpg_node::{PeerWatch, Pub, Sub, now_ns};

use crate::record;
use crate::script::ScriptPlayer;

/// How long a tick may take through the chain before the lockstep driver gives up.
const TICK_TIMEOUT: Duration = Duration::from_secs(30);
/// Silence after which the lockstep driver sends a tick (and its commands) again: a
/// restarted footstep service may have missed them; it takes each tick and command once.
const TICK_RESEND: Duration = Duration::from_millis(500);
/// How long the driver waits for a tick's gait state or reference once its joints are in [s]:
/// they come from other publishers than the joints and may arrive after them, and the next
/// tick's commands and the end of the walk are decided on them.
const TRAILING_GRACE: Duration = Duration::from_secs(1);

/// The files of a recorded networked run.
struct Recorder {
    trajectory: BufWriter<File>,
    footsteps: BufWriter<File>,
    joints: BufWriter<File>,
    dt: f64,
    files: Vec<PathBuf>,
}

impl Recorder {
    fn create(dir: &Path, joint_names: &[String], dt: f64) -> Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let open = |n: &str| -> Result<(BufWriter<File>, PathBuf)> {
            let p = dir.join(n);
            Ok((
                BufWriter::new(
                    File::create(&p).with_context(|| format!("creating {}", p.display()))?,
                ),
                p,
            ))
        };
        let (mut trajectory, a) = open("trajectory.csv")?;
        let (mut footsteps, b) = open("footsteps.csv")?;
        let (mut joints, c) = open("joints.csv")?;
        writeln!(trajectory, "{}", record::TRAJECTORY_HEADER)?;
        writeln!(footsteps, "{}", record::FOOTSTEPS_HEADER)?;
        writeln!(joints, "{}", record::joints_header(joint_names))?;
        Ok(Recorder { trajectory, footsteps, joints, dt, files: vec![a, b, c] })
    }

    fn reference(&mut self, r: &CartesianRef) -> Result<()> {
        record::write_trajectory_row(&mut self.trajectory, r)?;
        if let Some(l) = landing_of(r.header.tick, &r.sagittal) {
            record::write_footstep_row(&mut self.footsteps, &l, self.dt)?;
        }
        Ok(())
    }

    fn joints(&mut self, j: &JointState) -> Result<()> {
        Ok(record::write_joints_row(&mut self.joints, j)?)
    }

    fn finish(mut self) -> Result<Vec<PathBuf>> {
        self.trajectory.flush()?;
        self.footsteps.flush()?;
        self.joints.flush()?;
        Ok(self.files)
    }
}

/// What a networked walk saw.
#[derive(Debug, Default)]
pub struct WalkSummary {
    pub ticks: u64,
    pub landings: u32,
    /// Ticks missing from the reference and joint streams (gaps in the tick numbers).
    pub lost_references: u64,
    pub lost_joints: u64,
    pub acks: Vec<CommandAck>,
    pub files: Vec<PathBuf>,
    /// Tick → joints latency, median and p99 [µs] (external clock only).
    pub latency_p50_us: f64,
    pub latency_p99_us: f64,
}

/// One line of live progress.
/// What the driver keeps of the references it has taken.
struct References {
    last_tick: Option<u64>,
    /// Consecutive Idle ticks since the script finished.
    idle_ticks: u64,
    /// Progress line: when it was last shown, references since, the rate then [Hz].
    shown: Instant,
    since_shown: u64,
    rate_hz: f64,
}

impl References {
    fn new() -> Self {
        References {
            last_tick: None,
            idle_ticks: 0,
            shown: Instant::now(),
            since_shown: 0,
            rate_hz: 0.0,
        }
    }

    /// Take reference `r` (a stale copy is skipped): count, record, show progress.
    fn take(
        &mut self,
        r: &CartesianRef,
        script_finished: bool,
        summary: &mut WalkSummary,
        recorder: Option<&mut Recorder>,
    ) -> Result<()> {
        if self.last_tick.is_some_and(|t| r.header.tick <= t) {
            return Ok(());
        }
        if let Some(t) = self.last_tick {
            summary.lost_references += r.header.tick - t - 1;
        }
        self.last_tick = Some(r.header.tick);
        if let Some(rec) = recorder {
            rec.reference(r)?;
        }
        if landing_of(r.header.tick, &r.sagittal).is_some() {
            summary.landings += 1;
        }
        let idle = r.sagittal.state == WalkState::Idle;
        self.idle_ticks = if script_finished && idle { self.idle_ticks + 1 } else { 0 };
        self.since_shown += 1;
        if self.shown.elapsed() > Duration::from_millis(200) {
            self.rate_hz = self.since_shown as f64 / self.shown.elapsed().as_secs_f64();
            self.shown = Instant::now();
            self.since_shown = 0;
            progress(r, self.rate_hz);
        }
        Ok(())
    }
}

fn progress(r: &CartesianRef, rate_hz: f64) {
    let s = &r.sagittal;
    let v = s.com_sag_vel[0].hypot(s.com_sag_vel[1]);
    eprint!(
        "\r  t {:7.2} s │ {:<8} │ step {:>3} │ heading {:7.1}° │ CoM speed {:5.3} m/s │ {:6.1} Hz   ",
        r.header.t,
        s.state.name(),
        s.step,
        s.heading.to_degrees(),
        v,
        rate_hz
    );
}

/// Play `scenario`'s script for `robot` on `session`. With `external`, publish the clock
/// ticks in lockstep (tick k+1 only after the joints of tick k); otherwise follow the
/// footstep service's own clock. `joint_names` labels `joints.csv` when recording.
pub async fn walk(
    session: &zenoh::Session,
    scenario: &Scenario,
    external: bool,
    record_dir: Option<&Path>,
    joint_names: &[String],
) -> Result<WalkSummary> {
    let stack = &scenario.stack;
    let robot = stack.robot.name.as_str();
    let dt = stack.gait.dt;
    let gait_sub = Sub::<GaitState>::declare(session, keys::GAIT_STATE.key(robot)).await?;
    let ref_sub = Sub::<CartesianRef>::declare(session, keys::REFERENCE.key(robot)).await?;
    let joint_sub = Sub::<JointState>::declare(session, keys::JOINTS.key(robot)).await?;
    let ack_sub = Sub::<CommandAck>::declare(session, keys::ACK.key(robot)).await?;
    let mut cmd_pub = Pub::<Command>::declare(session, keys::COMMAND.key(robot)).await?;
    let mut tick_pub = Pub::<Tick>::declare(session, keys::CLOCK.key(robot)).await?;
    let peers = PeerWatch::start(session, robot).await?;
    let deadline = Instant::now() + Duration::from_secs(30);
    while !peers.missing(&Service::PIPELINE).is_empty() {
        if Instant::now() > deadline {
            bail!("pipeline services missing: {:?}", peers.missing(&Service::PIPELINE));
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // Let the subscriptions propagate before the first tick.
    tokio::time::sleep(Duration::from_millis(300)).await;

    let mut recorder = match record_dir {
        Some(d) => Some(Recorder::create(d, joint_names, dt)?),
        None => None,
    };
    let mut player = ScriptPlayer::new(robot, &scenario.script);
    let mut summary = WalkSummary::default();
    let mut commands = Vec::new();
    let mut last_gait: Option<GaitState> = None;
    let mut refs = References::new();
    let mut last_joint_tick: Option<u64> = None;
    let mut first_tick: Option<u64> = None;
    let mut latencies = Vec::new();

    let shutdown = wpg_node::shutdown_signal();
    tokio::pin!(shutdown);
    let mut tick: u64 = 0;
    'walk: loop {
        // Commands due at the next tick, from the state of the last one.
        if external {
            while tick > 0 && last_gait.as_ref().is_none_or(|g| g.header.tick + 1 < tick) {
                match tokio::time::timeout(TRAILING_GRACE, gait_sub.recv()).await {
                    Ok(Some(Ok(g))) => last_gait = Some(g),
                    Ok(Some(Err(_))) => continue,
                    Ok(None) | Err(_) => break,
                }
            }
            commands.clear();
            player.due(tick, last_gait.as_ref().map(|g| &g.sagittal), &mut commands);
            for c in &commands {
                cmd_pub.put(c)?;
            }
            tick_pub.put(&Tick { header: Header::new(robot, tick, dt, now_ns()) })?;
        }
        let mut resend_at = tokio::time::Instant::now() + TICK_RESEND;
        // Collect this tick's outputs until its joint positions arrive.
        let mut until = tokio::time::Instant::now() + TICK_TIMEOUT;
        loop {
            tokio::select! {
                g = gait_sub.recv() => {
                    let Some(Ok(g)) = g else { continue };
                    if !external {
                        let k0 = *first_tick.get_or_insert(g.header.tick);
                        commands.clear();
                        player.due(g.header.tick + 1 - k0, Some(&g.sagittal), &mut commands);
                        for c in &commands {
                            cmd_pub.put(c)?;
                        }
                    }
                    last_gait = Some(g);
                }
                r = ref_sub.recv() => {
                    let Some(Ok(r)) = r else { continue };
                    refs.take(&r, player.finished(), &mut summary, recorder.as_mut())?;
                }
                j = joint_sub.recv() => {
                    let Some(Ok(j)) = j else { continue };
                    if last_joint_tick.is_some_and(|t| j.header.tick <= t) {
                        continue;
                    }
                    if let Some(t) = last_joint_tick {
                        summary.lost_joints += j.header.tick - t - 1;
                    }
                    last_joint_tick = Some(j.header.tick);
                    until = tokio::time::Instant::now() + TICK_TIMEOUT;
                    if let Some(rec) = recorder.as_mut() {
                        rec.joints(&j)?;
                    }
                    summary.ticks += 1;
                    if external && j.header.origin_ns != 0 {
                        latencies.push(now_ns().saturating_sub(j.header.origin_ns) as f64 / 1e3);
                    }
                    // This tick's reference may trail its joints: take it before deciding.
                    while refs.last_tick.is_none_or(|t| t < j.header.tick) {
                        match tokio::time::timeout(TRAILING_GRACE, ref_sub.recv()).await {
                            Ok(Some(Ok(r))) => {
                                refs.take(&r, player.finished(), &mut summary, recorder.as_mut())?
                            }
                            Ok(Some(Err(_))) => continue,
                            Ok(None) | Err(_) => break,
                        }
                    }
                    let done = player.finished() && refs.idle_ticks > scenario.end_idle_ticks;
                    if done || j.header.tick >= scenario.max_ticks {
                        break 'walk;
                    }
                    if external && j.header.tick == tick {
                        break;
                    }
                }
                a = ack_sub.recv() => {
                    if let Some(Ok(a)) = a {
                        eprintln!("\r  ack tick {} command {}: {:?}{:30}", a.header.tick, a.id, a.outcome, "");
                        summary.acks.push(a);
                    }
                }
                _ = tokio::time::sleep_until(resend_at), if external => {
                    for c in &commands {
                        cmd_pub.put(c)?;
                    }
                    tick_pub.put(&Tick { header: Header::new(robot, tick, dt, now_ns()) })?;
                    resend_at = tokio::time::Instant::now() + TICK_RESEND;
                }
                _ = tokio::time::sleep_until(until) => {
                    return Err(anyhow!("tick {tick}: no joint positions within {} s", TICK_TIMEOUT.as_secs()));
                }
                _ = &mut shutdown => break 'walk,
            }
        }
        tick += 1;
    }
    progress_done(&last_gait, refs.rate_hz);
    // Acks may trail the last tick.
    while let Ok(Some(Ok(a))) =
        tokio::time::timeout(Duration::from_millis(100), ack_sub.recv()).await
    {
        summary.acks.push(a);
    }
    latencies.sort_by(f64::total_cmp);
    let pct = |p: f64| {
        if latencies.is_empty() {
            f64::NAN
        } else {
            latencies[((latencies.len() - 1) as f64 * p).round() as usize]
        }
    };
    summary.latency_p50_us = pct(0.5);
    summary.latency_p99_us = pct(0.99);
    if let Some(rec) = recorder {
        summary.files = rec.finish()?;
    }
    Ok(summary)
}

fn progress_done(last: &Option<GaitState>, rate_hz: f64) {
    if let Some(g) = last {
        let s = &g.sagittal;
        eprintln!(
            "\r  t {:7.2} s │ {:<8} │ step {:>3} │ heading {:7.1}° │ {:6.1} Hz — walk finished{:10}",
            g.header.t,
            s.state.name(),
            s.step,
            s.heading.to_degrees(),
            rate_hz,
            ""
        );
    }
}
