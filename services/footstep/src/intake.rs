//! The operator's command intake (sec. 6.1): start, stop, steer, stride and feet distance,
//! each checked against the walking state and the limits, clamped with the reason reported or
//! refused, and acknowledged. A command received during step k applies to step k+1; a
//! command sent again under the same id is taken once, every copy getting the first answer.

use nalgebra::Vector2;
use wpg_common::msgs::{AckOutcome, Command, CommandAck, CommandKind, Header, WalkState};

use crate::machine::{self, StopRequest, on_stop};
use crate::{Footstep, Phase, PlanInput, RECENT_COMMANDS, SteerLimit, StepKind, Taken, plan_step};

impl Footstep {
    fn ack(&self, cmd: &Command, outcome: AckOutcome, effective_step: u32) -> CommandAck {
        CommandAck {
            header: Header::new(&self.robot, self.tick, self.model.params.dt, 0),
            id: cmd.id,
            requested: Some(cmd.kind),
            outcome,
            effective_step,
        }
    }

    /// Step number a command received now takes effect on.
    fn next_step_number(&self) -> u32 {
        match self.phase {
            Phase::Standing => 1,
            Phase::Shift { .. } => 2,
            Phase::Step { .. } => self.step + 1,
        }
    }

    fn refuse(&self, cmd: &Command, reason: impl Into<String>) -> CommandAck {
        self.ack(cmd, AckOutcome::Refused { reason: reason.into() }, 0)
    }

    /// Take one command (sec. 6.1). Never panics; a refused command changes nothing.
    pub fn handle(&mut self, cmd: &Command) -> CommandAck {
        if cmd.robot != self.robot {
            // A robot name is at most 64 characters (keys::check_robot): echo no more.
            let named: String = cmd.robot.chars().take(64).collect();
            let cut = if named.len() < cmd.robot.len() { "…" } else { "" };
            return self.refuse(
                cmd,
                format!("command for robot {named:?}{cut}, this is {:?}", self.robot),
            );
        }
        if let Some(t) = self.recent.iter().find(|t| t.id == cmd.id) {
            if t.kind.same_as(&cmd.kind) {
                return self.ack(cmd, t.outcome.clone(), t.effective_step);
            }
            // Not remembered: the id keeps the first command's answer.
            return self.refuse(
                cmd,
                format!(
                    "id {:#x} was already taken by another command ({:?}); send this one under \
                     a fresh id",
                    cmd.id, t.kind
                ),
            );
        }
        let ack = match cmd.kind {
            CommandKind::Start => self.handle_start(cmd),
            CommandKind::Stop => self.handle_stop(cmd),
            CommandKind::Steer { phi } => self.handle_steer(cmd, phi),
            CommandKind::Stride { stride } => self.handle_stride(cmd, stride),
            CommandKind::FeetDistance { distance } => self.handle_feet_distance(cmd, distance),
        };
        if self.recent.len() == RECENT_COMMANDS {
            self.recent.pop_front();
        }
        self.recent.push_back(Taken {
            id: cmd.id,
            kind: cmd.kind,
            outcome: ack.outcome.clone(),
            effective_step: ack.effective_step,
        });
        ack
    }

    fn handle_start(&mut self, cmd: &Command) -> CommandAck {
        if !self.held {
            return self.refuse(
                cmd,
                "no operator holds the walk (deadman): start it from a client that holds a \
                 lease and beats (wpg teleop, the Python client, a scenario driver; a lease \
                 token without heartbeats, from an older client, holds nothing)",
            );
        }
        if self.state() != WalkState::Idle {
            return self
                .refuse(cmd, format!("already {}; start is taken when Idle", self.state().name()));
        }
        let p = &self.model.params;
        let stance = p.first_swing.other();
        let input = PlanInput {
            kind: StepKind::First,
            stance,
            feet: self.feet,
            com: self.com,
            com_vel: Vector2::zeros(),
            heading: self.heading,
            speed_target: self.model.speed_of_stride(self.stride),
            feet_distance: self.feet_distance,
            steer: 0.0,
        };
        let first = plan_step(&self.model, &input);
        self.prev_turns = [0.0; 2];
        self.phase = Phase::Shift { first, ticks: p.shift_ticks };
        self.phase_tick = 1;
        self.plan_version += 1;
        let note = format!(
            "weight shift {:.2} s onto the {:?} foot, then the first step ({:?} foot)",
            f64::from(p.shift_ticks) * p.dt,
            stance,
            p.first_swing
        );
        self.ack(cmd, AckOutcome::Accepted { note }, 1)
    }

    fn handle_stop(&mut self, cmd: &Command) -> CommandAck {
        match self.stop_walk() {
            Ok((note, effective_step)) => {
                self.ack(cmd, AckOutcome::Accepted { note }, effective_step)
            }
            Err(reason) => self.refuse(cmd, reason),
        }
    }

    /// Stop the walk (a stop command or the deadman): what it does and the step it takes
    /// effect on, or why it cannot.
    fn stop_walk(&mut self) -> Result<(String, u32), String> {
        match on_stop(self.state(), matches!(self.phase, Phase::Shift { .. })) {
            StopRequest::Refused(reason) => Err(reason),
            StopRequest::AbortStart => {
                self.phase = Phase::Standing;
                self.phase_tick = 1;
                self.plan_version += 1;
                Ok(("start aborted before lift-off".into(), 0))
            }
            StopRequest::Stopping => {
                // on_stop asks it of a starting or walking step only.
                if let Phase::Step { stopping, .. } = &mut self.phase {
                    *stopping = true;
                }
                let dropped = if self.pending_steer != 0.0 {
                    format!("; pending steer {:.1}° dropped", self.pending_steer.to_degrees())
                } else {
                    String::new()
                };
                self.pending_steer = 0.0;
                self.plan_version += 1;
                let n = machine::steps_to_stop(self.speed_end(), &self.model);
                let note = format!(
                    "the current step ends, then {} decelerating step(s) and the closing step{dropped}",
                    n
                );
                Ok((note, self.next_step_number()))
            }
        }
    }

    /// Whether an operator holds the walk (the deadman's lease). Without one, a walk in
    /// progress stops with its normal stopping steps at the next tick and a start is refused.
    pub fn set_held(&mut self, held: bool) {
        self.held = held;
    }

    /// The deadman's stop: a walk starting or walking stops as on a stop command; `None` when
    /// it is already stopping or standing.
    pub(crate) fn release(&mut self) -> Option<String> {
        match self.state() {
            WalkState::Starting | WalkState::Walking => self.stop_walk().ok().map(|(n, _)| n),
            _ => None,
        }
    }

    fn handle_steer(&mut self, cmd: &Command, phi: f64) -> CommandAck {
        if !phi.is_finite() {
            return self.refuse(cmd, format!("steering angle {phi} is not finite"));
        }
        if !matches!(self.state(), WalkState::Starting | WalkState::Walking) {
            return self.refuse(
                cmd,
                format!("steering applies while walking, state is {}", self.state().name()),
            );
        }
        let max = self.model.params.steer_max;
        let total = self.pending_steer + phi;
        let combined = self.pending_steer != 0.0;
        self.pending_steer = total.clamp(-max, max);
        self.plan_version += 1;
        let applied = self.predict_next().map_or(self.pending_steer, |p| p.steer);
        let effective = self.next_step_number();
        let mut reasons = Vec::new();
        if combined {
            reasons
                .push(format!("combined with the pending steer into {:.2}°", total.to_degrees()));
        }
        if total.abs() > max {
            reasons.push(format!("|φ| ≤ {:.1}° per step", max.to_degrees()));
        }
        if let Some(limit) = self.predict_next().and_then(|p| p.steer_limit) {
            reasons.push(match limit {
                SteerLimit::Geometric => {
                    "geometric limit atan(step/d) towards the swing side".into()
                }
            });
        }
        if reasons.is_empty() && (applied - phi).abs() < 1e-12 {
            self.ack(
                cmd,
                AckOutcome::Accepted {
                    note: format!("step {effective} turns {:.2}°", applied.to_degrees()),
                },
                effective,
            )
        } else {
            let reason = reasons.join("; ");
            let applied_deg = applied.to_degrees();
            self.ack(
                cmd,
                AckOutcome::Clamped {
                    applied,
                    reason: format!("{reason} (applied {applied_deg:.2}°)"),
                },
                effective,
            )
        }
    }

    fn handle_stride(&mut self, cmd: &Command, stride: f64) -> CommandAck {
        if !stride.is_finite() {
            return self.refuse(cmd, format!("stride {stride} is not finite"));
        }
        let p = &self.model.params;
        let applied = stride.clamp(p.stride_min, p.stride_max);
        self.stride = applied;
        self.plan_version += 1;
        let effective = self.next_step_number();
        let v = self.model.speed_of_stride(applied);
        let steps =
            ((v - self.speed_end()).abs() / self.model.speed_change_per_step()).ceil().max(1.0);
        let note = format!(
            "α_max {:.4} rad, CoM speed {v:.3} m/s from step {effective}, reached within {steps} step(s) (eq. 19: ≤ {:.3} m/s per step)",
            self.model.alpha_max_of_stride(applied),
            self.model.speed_change_per_step()
        );
        if applied == stride {
            self.ack(cmd, AckOutcome::Accepted { note }, effective)
        } else {
            let reason = format!("stride range [{}, {}] m; {note}", p.stride_min, p.stride_max);
            self.ack(cmd, AckOutcome::Clamped { applied, reason }, effective)
        }
    }

    fn handle_feet_distance(&mut self, cmd: &Command, distance: f64) -> CommandAck {
        if !distance.is_finite() {
            return self.refuse(cmd, format!("feet distance {distance} is not finite"));
        }
        let (lo, hi) = (self.model.feet_distance_min, self.model.params.feet_distance_max);
        let applied = distance.clamp(lo, hi);
        self.feet_distance = applied;
        self.plan_version += 1;
        let effective = self.next_step_number();
        let note = format!(
            "the foot landing at the end of step {effective} is {applied:.4} m from its stance foot"
        );
        if applied == distance {
            self.ack(cmd, AckOutcome::Accepted { note }, effective)
        } else {
            let reason = format!(
                "feet distance range [{lo:.4}, {hi}] m (the lower bound keeps {} m between the soles); {note}",
                self.model.params.sole_gap
            );
            self.ack(cmd, AckOutcome::Clamped { applied, reason }, effective)
        }
    }
}
