//! `wpg teleop`: steer a walking robot. One-shot flags for scripts (`--start`, `--stop`,
//! `--steer DEG`, `--stride M`, `--feet-distance M`), or an interactive keyboard mode showing
//! the gait state and the last acknowledgement.

use std::collections::BTreeSet;
use std::io::Write;
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use crossterm::event::{self, Event, KeyCode, KeyEvent, KeyModifiers};
use crossterm::{cursor, execute, terminal};
use wpg_common::keys::{self, Service};
use wpg_common::msgs::{AckOutcome, Command, CommandAck, CommandIds, CommandKind, GaitState};
use wpg_node::{Pub, Sub};

/// How long to wait for an acknowledgement \[s\]: long enough for the launcher to restart a
/// crashed footstep service, which then takes the re-sent command.
const ACK_TIMEOUT: Duration = Duration::from_secs(8);
/// An unacknowledged command is sent again (same id) this often \[s\]: a command put while no
/// footstep service is subscribed is otherwise lost.
pub const RESEND_PERIOD: Duration = Duration::from_millis(250);

/// Robots with a footstep service alive.
pub async fn robots_alive(session: &zenoh::Session) -> Result<BTreeSet<String>> {
    let pattern = format!("{}/*/alive/{}", keys::ROOT, Service::Footstep);
    let keys = wpg_node::alive_keys(session, &pattern, Duration::from_millis(500)).await?;
    Ok(keys.iter().filter_map(|k| k.split('/').nth(1)).map(str::to_owned).collect())
}

/// The robot to talk to: the one named, which must be alive, or the only one alive.
pub async fn pick_robot(session: &zenoh::Session, named: Option<&str>) -> Result<String> {
    let alive = robots_alive(session).await?;
    match named {
        Some(r) => {
            keys::check_robot(r)?;
            if !alive.contains(r) {
                let others = if alive.is_empty() {
                    "none".to_owned()
                } else {
                    alive.iter().cloned().collect::<Vec<_>>().join(", ")
                };
                bail!(
                    "no footstep service is alive for robot {r:?} (alive: {others}); is `wpg up` running?"
                );
            }
            Ok(r.to_owned())
        }
        None => match alive.len() {
            0 => bail!("no footstep service is alive on this network; start one with `wpg up`"),
            1 => Ok(alive.into_iter().next().expect("one element")),
            _ => bail!(
                "several robots are walking ({}); choose one with --robot",
                alive.into_iter().collect::<Vec<_>>().join(", ")
            ),
        },
    }
}

/// Wait until `robot`'s walk has ended (the gait state is Idle after having been another).
pub async fn until_standing(session: &zenoh::Session, robot: &str) -> Result<()> {
    let states = Sub::<GaitState>::declare(session, keys::GAIT_STATE.key(robot)).await?;
    let mut walked = false;
    while let Some(s) = states.recv().await {
        match s {
            Ok(s) if s.sagittal.state == wpg_common::msgs::WalkState::Idle => {
                if walked {
                    writeln!(crate::stdout::Out, "the walk ended at tick {}", s.header.tick)?;
                    return Ok(());
                }
            }
            Ok(_) => walked = true,
            Err(_) => {}
        }
    }
    bail!("session closed")
}

/// A command sender that waits for acknowledgements, holding the walk (the deadman's
/// lease, with its heartbeat) while it lives.
pub struct Teleop {
    robot: String,
    cmd: Pub<Command>,
    acks: Sub<CommandAck>,
    _lease: wpg_node::WalkLease,
}

impl Teleop {
    pub async fn new(session: &zenoh::Session, robot: &str) -> Result<Self> {
        let cmd = Pub::declare(session, keys::COMMAND.key(robot)).await?;
        let acks = Sub::declare(session, keys::ACK.key(robot)).await?;
        let lease = wpg_node::hold_walk(session, robot).await?;
        Ok(Teleop { robot: robot.to_owned(), cmd, acks, _lease: lease })
    }

    /// `kind` under a fresh, unguessable id (rand's thread generator is a CSPRNG).
    fn command(&mut self, kind: CommandKind) -> Command {
        Command { robot: self.robot.clone(), id: CommandIds::interactive(rand::random()), kind }
    }

    /// Send `kind` once and return its id.
    pub async fn send(&mut self, kind: CommandKind) -> Result<u64> {
        let command = self.command(kind);
        self.cmd.put(&command)?;
        Ok(command.id)
    }

    /// Send `kind` and wait for its acknowledgement, sending it again every
    /// [`RESEND_PERIOD`] until one arrives (the footstep service takes an id once).
    pub async fn request(&mut self, kind: CommandKind) -> Result<CommandAck> {
        let command = self.command(kind);
        let deadline = tokio::time::Instant::now() + ACK_TIMEOUT;
        loop {
            self.cmd.put(&command)?;
            let resend = (tokio::time::Instant::now() + RESEND_PERIOD).min(deadline);
            loop {
                match tokio::time::timeout_at(resend, self.acks.recv()).await {
                    Ok(Some(Ok(a))) if a.id == command.id => return Ok(a),
                    Ok(Some(_)) => continue,
                    Ok(None) => bail!("session closed"),
                    Err(_) => break,
                }
            }
            if tokio::time::Instant::now() >= deadline {
                bail!(
                    "no acknowledgement within {} s (is a footstep service running for {}? \
                     see `wpg status`)",
                    ACK_TIMEOUT.as_secs(),
                    self.robot
                );
            }
        }
    }

    /// An acknowledgement already received, without waiting.
    pub fn try_ack(&self) -> Option<CommandAck> {
        match self.acks.try_recv() {
            Some(Ok(a)) => Some(a),
            _ => None,
        }
    }
}

/// One line describing an acknowledgement.
pub fn describe(a: &CommandAck) -> String {
    let what = a.requested.map_or("malformed command".to_owned(), |k| match k {
        CommandKind::Start => "start".into(),
        CommandKind::Stop => "stop".into(),
        CommandKind::Steer { phi } => format!("steer {:+.1}°", phi.to_degrees()),
        CommandKind::Stride { stride } => format!("stride {stride:.3} m"),
        CommandKind::FeetDistance { distance } => format!("feet distance {distance:.3} m"),
    });
    let outcome = match &a.outcome {
        AckOutcome::Accepted { note } => format!("accepted ({note})"),
        AckOutcome::Clamped { applied, reason } => format!("clamped to {applied:.4}: {reason}"),
        AckOutcome::Refused { reason } => format!("REFUSED: {reason}"),
    };
    let at = if a.effective_step > 0 {
        format!(", from step {}", a.effective_step)
    } else {
        String::new()
    };
    format!("tick {}: {what} {outcome}{at}", a.header.tick)
}

/// Increments of the interactive mode.
#[derive(Clone, Copy, Debug)]
pub struct Steps {
    /// Heading change per arrow key \[deg\].
    pub steer_deg: f64,
    /// Stride change per arrow key \[m\].
    pub stride_m: f64,
    /// Feet-distance change per key \[m\].
    pub feet_distance_m: f64,
}

/// Keyboard mode: keys are read on a thread, the gait state shown at 10 Hz.
pub async fn interactive(session: &zenoh::Session, robot: &str, steps: Steps) -> Result<()> {
    let mut teleop = Teleop::new(session, robot).await?;
    let state = Sub::<GaitState>::declare(session, keys::GAIT_STATE.key(robot)).await?;
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<KeyEvent>();
    std::thread::spawn(move || {
        while let Ok(ev) = event::read() {
            if let Event::Key(k) = ev
                && tx.send(k).is_err()
            {
                break;
            }
        }
    });
    terminal::enable_raw_mode()?;
    let result = keyboard_loop(&mut teleop, &state, &mut rx, robot, steps).await;
    terminal::disable_raw_mode()?;
    println!();
    result
}

async fn keyboard_loop(
    teleop: &mut Teleop,
    state: &Sub<GaitState>,
    rx: &mut tokio::sync::mpsc::UnboundedReceiver<KeyEvent>,
    robot: &str,
    steps: Steps,
) -> Result<()> {
    let mut last: Option<GaitState> = None;
    let mut last_ack = String::from("-");
    let mut shown = Instant::now() - Duration::from_secs(1);
    let mut out = std::io::stdout();
    execute!(out, terminal::Clear(terminal::ClearType::All), cursor::MoveTo(0, 0))?;
    loop {
        tokio::select! {
            k = rx.recv() => {
                let Some(k) = k else { return Ok(()) };
                let s = last.as_ref().map(|g| &g.sagittal);
                let stride = s.map_or(0.28, |s| s.stride_cmd);
                let distance = s.map_or(0.2063, |s| s.feet_distance_cmd);
                let kind = match k.code {
                    KeyCode::Char('q') | KeyCode::Esc => return Ok(()),
                    KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => return Ok(()),
                    KeyCode::Char('s') => Some(CommandKind::Start),
                    KeyCode::Char('x') | KeyCode::Char(' ') => Some(CommandKind::Stop),
                    KeyCode::Left => Some(CommandKind::Steer { phi: steps.steer_deg.to_radians() }),
                    KeyCode::Right => Some(CommandKind::Steer { phi: -steps.steer_deg.to_radians() }),
                    KeyCode::Up => Some(CommandKind::Stride { stride: stride + steps.stride_m }),
                    KeyCode::Down => Some(CommandKind::Stride { stride: (stride - steps.stride_m).max(0.0) }),
                    KeyCode::Char('+') | KeyCode::Char('=') => Some(CommandKind::FeetDistance { distance: distance + steps.feet_distance_m }),
                    KeyCode::Char('-') => Some(CommandKind::FeetDistance { distance: distance - steps.feet_distance_m }),
                    _ => None,
                };
                if let Some(kind) = kind {
                    teleop.send(kind).await?;
                }
            }
            g = state.recv() => {
                if let Some(Ok(g)) = g {
                    last = Some(g);
                }
            }
        }
        while let Some(a) = teleop.try_ack() {
            last_ack = describe(&a);
        }
        if shown.elapsed() >= Duration::from_millis(100) {
            shown = Instant::now();
            execute!(
                out,
                cursor::MoveTo(0, 0),
                terminal::Clear(terminal::ClearType::FromCursorDown)
            )?;
            let line = |out: &mut std::io::Stdout, s: String| -> std::io::Result<()> {
                write!(out, "{s}\r\n")
            };
            line(&mut out, format!("wpg teleop — robot {robot}"))?;
            line(&mut out, "  s start   x/space stop   ←/→ steer left/right   ↑/↓ stride   +/- feet distance   q quit".into())?;
            match &last {
                Some(g) => {
                    let s = &g.sagittal;
                    line(
                        &mut out,
                        format!(
                            "  tick {} t {:.2} s │ {} │ step {} │ heading {:.1}° │ CoM speed {:.3} m/s",
                            g.header.tick,
                            g.header.t,
                            s.state.name(),
                            s.step,
                            s.heading.to_degrees(),
                            s.com_sag_vel[0].hypot(s.com_sag_vel[1])
                        ),
                    )?;
                    line(
                        &mut out,
                        format!(
                            "  stride {:.3} m (α_max {:.4} rad) │ feet distance {:.3} m",
                            s.stride_cmd, s.alpha_sag_max, s.feet_distance_cmd
                        ),
                    )?;
                }
                None => line(&mut out, "  (no gait state yet)".into())?,
            }
            line(&mut out, format!("  last ack: {last_ack}"))?;
            out.flush()?;
        }
    }
}
