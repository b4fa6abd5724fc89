//! Playing a scenario's command script through the network (`wpg up --walk`), with live
//! progress, optionally on an external lockstep clock (the launcher acting as the
//! simulator) or on the simulated robot's (each tick after the physics of the last, with a
//! verdict: upright or fallen, CoM and heading against the reference), optionally recording
//! what the pipeline publishes into the same files `wpg sim` writes.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use wpg_common::config::Scenario;
use wpg_common::keys::{self, Service};
use wpg_common::msgs::{
    CartesianRef, Command, CommandAck, GaitState, Header, JointState, SimState, Tick, WalkState,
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
/// How long the driver waits for a tick's gait state or reference once its joints are in \[s\]:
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

/// What drives the ticks of a networked walk.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Clock {
    /// The footstep service's own clock (`--clock internal`); the driver follows it.
    Internal,
    /// The driver, in lockstep: tick k + 1 once the joints of tick k are out.
    External,
    /// The driver, in lockstep with the simulated robot: tick k + 1 once its measured state
    /// of tick k is out (`wpg up --walk S --sim`).
    Sim,
}

/// A fall of the simulated robot.
#[derive(Clone, Debug, PartialEq)]
pub struct Fall {
    pub tick: u64,
    /// Generator time \[s\].
    pub t: f64,
    /// Step number of the reference then.
    pub step: u32,
    pub reason: String,
}

/// What the simulated robot did (the verdict of `python -m wpg_sim play`, from the states it
/// published).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SimVerdict {
    /// Measured states taken.
    pub states: u64,
    pub fall: Option<Fall>,
    /// Measured minus reference CoM at the last state, or at the fall \[m\].
    pub com_error: Option<[f64; 3]>,
    /// Base yaw minus the reference heading at the same instant, wrapped to (−π, π\] \[rad\].
    pub heading_error: Option<f64>,
    /// Largest horizontal CoM error while upright \[m\].
    pub max_com_error: f64,
    /// Largest tilt of the base from the vertical while upright \[rad\].
    pub max_tilt: f64,
}

/// Yaw \[rad\] and tilt from the vertical \[rad\] of a quaternion `[x, y, z, w]`.
fn yaw_tilt(q: [f64; 4]) -> (f64, f64) {
    let [x, y, z, w] = q;
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    let tilt = (1.0 - 2.0 * (x * x + y * y)).clamp(-1.0, 1.0).acos();
    (yaw, tilt)
}

impl SimVerdict {
    /// Take the measured state `s`, with the reference of the same tick when known.
    fn take(&mut self, s: &SimState, reference: Option<&CartesianRef>) {
        if self.fall.is_some() {
            return;
        }
        self.states += 1;
        let (yaw, tilt) = yaw_tilt(s.base.orientation);
        if let Some(r) = reference.filter(|r| r.header.tick == s.header.tick) {
            let e = [0, 1, 2].map(|i| s.com[i] - r.com[i]);
            let d = yaw - r.sagittal.heading;
            self.com_error = Some(e);
            self.heading_error = Some(d.sin().atan2(d.cos()));
            if s.fall.is_none() {
                self.max_com_error = self.max_com_error.max(e[0].hypot(e[1]));
            }
        }
        match &s.fall {
            None => self.max_tilt = self.max_tilt.max(tilt),
            Some(reason) => {
                self.fall = Some(Fall {
                    tick: s.header.tick,
                    t: s.header.t,
                    step: reference.map_or(0, |r| r.sagittal.step),
                    reason: reason.clone(),
                })
            }
        }
    }

    /// The human-readable verdict.
    pub fn lines(&self) -> Vec<String> {
        let mut out = Vec::new();
        let when = match &self.fall {
            Some(f) => {
                out.push(format!(
                    "FELL at t = {:.2} s (tick {}, step {}): {}",
                    f.t, f.tick, f.step, f.reason
                ));
                "at the fall"
            }
            None => {
                out.push(format!("UPRIGHT: walked to the end ({} ticks)", self.states));
                "at the end"
            }
        };
        if let (Some(e), Some(h)) = (self.com_error, self.heading_error) {
            out.push(format!(
                "  CoM error vs reference {when}: horizontal {:.4} m, vertical {:+.4} m (max horizontal while upright {:.4} m)",
                e[0].hypot(e[1]),
                e[2],
                self.max_com_error
            ));
            out.push(format!("  heading error {when}: {:+.2}°", h.to_degrees()));
        }
        out.push(format!("  max base tilt: {:.2}°", self.max_tilt.to_degrees()));
        out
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
    /// Tick → joints latency, median and p99 \[µs\] (external clock only).
    pub latency_p50_us: f64,
    pub latency_p99_us: f64,
    /// With the simulated robot.
    pub sim: Option<SimVerdict>,
}

/// One line of live progress.
/// What the driver keeps of the references it has taken.
struct References {
    last_tick: Option<u64>,
    /// The last reference taken.
    last: Option<CartesianRef>,
    /// What the progress line says of the simulated robot ("upright", "FALLEN").
    robot: Option<&'static str>,
    /// Consecutive Idle ticks since the script finished.
    idle_ticks: u64,
    /// Progress line: when it was last shown, references since, the rate then \[Hz\].
    shown: Instant,
    since_shown: u64,
    rate_hz: f64,
}

impl References {
    fn new() -> Self {
        References {
            last_tick: None,
            last: None,
            robot: None,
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
            progress(r, self.rate_hz, self.robot);
        }
        self.last = Some(r.clone());
        Ok(())
    }
}

impl References {
    /// Take the references on `ref_sub` up to tick `tick` (waiting at most
    /// [`TRAILING_GRACE`] for each: they come from another publisher than the message that
    /// asked).
    async fn catch_up(
        &mut self,
        tick: u64,
        ref_sub: &Sub<CartesianRef>,
        script_finished: bool,
        summary: &mut WalkSummary,
        mut recorder: Option<&mut Recorder>,
    ) -> Result<()> {
        while self.last_tick.is_none_or(|t| t < tick) {
            match tokio::time::timeout(TRAILING_GRACE, ref_sub.recv()).await {
                Ok(Some(Ok(r))) => {
                    self.take(&r, script_finished, summary, recorder.as_deref_mut())?
                }
                Ok(Some(Err(_))) => continue,
                Ok(None) | Err(_) => break,
            }
        }
        Ok(())
    }
}

fn progress(r: &CartesianRef, rate_hz: f64, robot: Option<&str>) {
    let s = &r.sagittal;
    let v = s.com_sag_vel[0].hypot(s.com_sag_vel[1]);
    eprint!(
        "\r  t {:7.2} s │ {:<8} │ step {:>3} │ heading {:7.1}° │ CoM speed {:5.3} m/s │ {:6.1} Hz{}   ",
        r.header.t,
        s.state.name(),
        s.step,
        s.heading.to_degrees(),
        v,
        rate_hz,
        robot.map(|r| format!(" │ robot {r}")).unwrap_or_default()
    );
}

/// Play `scenario`'s script for `robot` on `session`, on `clock`; a fall of the simulated
/// robot ends the walk. `joint_names` labels `joints.csv` when recording.
pub async fn walk(
    session: &zenoh::Session,
    scenario: &Scenario,
    clock: Clock,
    record_dir: Option<&Path>,
    joint_names: &[String],
) -> Result<WalkSummary> {
    let external = clock != Clock::Internal;
    let with_sim = clock == Clock::Sim;
    let stack = &scenario.stack;
    let robot = stack.robot.name.as_str();
    let dt = stack.gait.dt;
    let gait_sub = Sub::<GaitState>::declare(session, keys::GAIT_STATE.key(robot)).await?;
    let ref_sub = Sub::<CartesianRef>::declare(session, keys::REFERENCE.key(robot)).await?;
    let joint_sub = Sub::<JointState>::declare(session, keys::JOINTS.key(robot)).await?;
    let ack_sub = Sub::<CommandAck>::declare(session, keys::ACK.key(robot)).await?;
    let mut cmd_pub = Pub::<Command>::declare(session, keys::COMMAND.key(robot)).await?;
    let mut tick_pub = Pub::<Tick>::declare(session, keys::CLOCK.key(robot)).await?;
    let sim_sub = Sub::<SimState>::declare(session, keys::SIM_STATE.key(robot)).await?;
    let peers = PeerWatch::start(session, robot).await?;
    // The scenario's driver holds the walk (the deadman's lease, with its heartbeat) while it
    // plays.
    let _lease = wpg_node::hold_walk(session, robot).await?;
    let deadline = Instant::now() + Duration::from_secs(30);
    let needed: Vec<Service> =
        Service::PIPELINE.iter().copied().chain(with_sim.then_some(Service::Sim)).collect();
    while !peers.missing(&needed).is_empty() {
        if Instant::now() > deadline {
            bail!("services missing: {:?}", peers.missing(&needed));
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // Let the subscriptions propagate before the first tick.
    tokio::time::sleep(Duration::from_millis(300)).await;

    let mut recorder = match record_dir {
        Some(d) => Some(Recorder::create(d, joint_names, dt)?),
        None => None,
    };
    // Its ids drawn at random: another operator cannot take them first (`common/wire.md`).
    let mut player = ScriptPlayer::networked(robot, &scenario.script);
    let mut summary = WalkSummary::default();
    let mut commands = Vec::new();
    // The ids of this driver's commands: only their acknowledgements are its business (the
    // others', and those of malformed commands, are counted).
    let mut sent_ids = std::collections::BTreeSet::new();
    let mut other_acks = 0u64;
    let mut last_gait: Option<GaitState> = None;
    let mut refs = References::new();
    let mut last_joint_tick: Option<u64> = None;
    let mut first_tick: Option<u64> = None;
    let mut latencies = Vec::new();
    let mut verdict = SimVerdict::default();
    if with_sim {
        refs.robot = Some("upright");
    }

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
            sent_ids.extend(commands.iter().map(|c| c.id));
            for c in &commands {
                cmd_pub.put(c)?;
            }
            tick_pub.put(&Tick { header: Header::new(robot, tick, dt, now_ns()) })?;
        }
        let mut resend_at = tokio::time::Instant::now() + TICK_RESEND;
        // Collect this tick's outputs until its joint positions (and, with the simulated
        // robot, its measured state) arrive.
        let mut until = tokio::time::Instant::now() + TICK_TIMEOUT;
        let (mut joints_in, mut sim_in, mut walk_over) = (false, !with_sim, false);
        loop {
            tokio::select! {
                g = gait_sub.recv() => {
                    let Some(Ok(g)) = g else { continue };
                    if !external {
                        let k0 = *first_tick.get_or_insert(g.header.tick);
                        commands.clear();
                        player.due(g.header.tick + 1 - k0, Some(&g.sagittal), &mut commands);
                        sent_ids.extend(commands.iter().map(|c| c.id));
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
                    refs.catch_up(j.header.tick, &ref_sub, player.finished(), &mut summary, recorder.as_mut()).await?;
                    let done = player.finished() && refs.idle_ticks > scenario.end_idle_ticks;
                    let end = done || j.header.tick >= scenario.max_ticks;
                    if !external && end {
                        break 'walk;
                    }
                    if external && j.header.tick == tick {
                        joints_in = true;
                        walk_over = end;
                    }
                }
                s = sim_sub.recv(), if with_sim => {
                    let Some(Ok(s)) = s else { continue };
                    if s.header.tick != tick || sim_in {
                        continue; // a copy, or a state of a tick before this driver's
                    }
                    until = tokio::time::Instant::now() + TICK_TIMEOUT;
                    refs.catch_up(s.header.tick, &ref_sub, player.finished(), &mut summary, recorder.as_mut()).await?;
                    verdict.take(&s, refs.last.as_ref());
                    if let Some(f) = &verdict.fall {
                        refs.robot = Some("FALLEN");
                        eprintln!("\r  the robot FELL at t = {:.2} s (tick {}, step {}): {}{:20}", f.t, f.tick, f.step, f.reason, "");
                        walk_over = true;
                    }
                    sim_in = true;
                }
                a = ack_sub.recv() => {
                    match a {
                        Some(Ok(a)) if sent_ids.contains(&a.id) => {
                            eprintln!("\r  ack tick {} command {}: {:?}{:30}", a.header.tick, a.id, a.outcome, "");
                            summary.acks.push(a);
                        }
                        _ => other_acks += 1,
                    }
                }
                _ = tokio::time::sleep_until(resend_at), if external => {
                    if with_sim && !peers.alive().contains(&Service::Sim) {
                        return Err(anyhow!("tick {tick}: the simulated robot left (its liveliness token is gone); the walk stops"));
                    }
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
            if joints_in && sim_in {
                if walk_over {
                    break 'walk;
                }
                break;
            }
        }
        tick += 1;
    }
    progress_done(&last_gait, refs.rate_hz);
    // Acks may trail the last tick.
    while let Ok(Some(Ok(a))) =
        tokio::time::timeout(Duration::from_millis(100), ack_sub.recv()).await
    {
        match sent_ids.contains(&a.id) {
            true => summary.acks.push(a),
            false => other_acks += 1,
        }
    }
    if other_acks > 0 {
        eprintln!(
            "  {other_acks} acknowledgement(s) of other clients' (or malformed) commands seen"
        );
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
    summary.sim = with_sim.then_some(verdict);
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
