//! The sagittal plane as a pipeline stage (`wpg_common::stage`): one [`Footstep::next_tick`]
//! per clock tick, the operator's commands in, their acknowledgements and the walking state's
//! snapshot out. The runtime decides when a tick is due; this stage only steps.

use wpg_common::keys::{self, Service, Topic};
use wpg_common::msgs::{AckOutcome, CommandAck, GaitState, Header, Snapshot, Tick};
use wpg_common::stage::{COMMAND_QUEUE, Stage, StageError, StageIo};

use crate::{Footstep, FootstepError, GaitModel, SNAPSHOT_FORMAT, TickEvents};

/// The footstep service's stage.
pub struct FootstepStage {
    fs: Footstep,
    model: GaitModel,
    robot: String,
    events: TickEvents,
}

impl FootstepStage {
    pub fn new(robot: &str, model: GaitModel) -> Result<Self, FootstepError> {
        Ok(FootstepStage {
            fs: Footstep::new(robot, model.clone())?,
            model,
            robot: robot.to_owned(),
            events: TickEvents::default(),
        })
    }

    pub fn footstep(&self) -> &Footstep {
        &self.fs
    }
}

impl Stage for FootstepStage {
    type Input = Tick;
    type Output = GaitState;
    const SERVICE: Service = Service::Footstep;
    const INPUT: Topic = keys::CLOCK;
    const OUTPUT: Topic = keys::GAIT_STATE;
    const SNAPSHOT: Option<Topic> = Some(keys::SNAPSHOT);
    const TAKES_COMMANDS: bool = true;

    fn empty_output(&self) -> GaitState {
        self.fs.empty_state()
    }

    /// The next tick of the generator, whatever the clock tick's number (the scheduler issues
    /// the generator's own next tick); the clock's stamp is kept for the latency.
    fn step(
        &mut self,
        tick: &Tick,
        io: &mut StageIo,
        out: &mut GaitState,
    ) -> Result<(), StageError> {
        let held = io.holders.is_none_or(|n| n > 0);
        self.fs.set_held(held);
        self.fs.next_tick(&io.commands, out, &mut self.events);
        out.header.origin_ns = tick.header.origin_ns;
        let t = out.header.tick;
        if let Some(note) = self.events.released.take() {
            io.log.push(format!("tick {t}: no operator holds the walk any more (deadman): {note}"));
        }
        if !held && out.sagittal.state != wpg_common::msgs::WalkState::Idle {
            io.degraded = Some("no operator holds the walk (deadman): stopping".into());
        }
        for ack in self.events.acks.drain(..) {
            io.log.push(format!(
                "tick {t} command {} {:?}: {:?}",
                ack.id, ack.requested, ack.outcome
            ));
            io.acks.push(ack);
        }
        let dropped = (io.dropped_commands > 0).then(|| {
            format!(
                "{} command(s) dropped: more than {COMMAND_QUEUE} arrived within one tick",
                io.dropped_commands
            )
        });
        // One answer per tick for all malformed commands: their ids are unknown, so nobody
        // waits for them one by one, and a flood of garbage cannot flood the acks. (The
        // runtime logs them, at most once a second.)
        let malformed = io.malformed.take().map(|(n, e)| match n {
            1 => format!("malformed command: {e}"),
            n => format!("{n} malformed commands; the first: {e}"),
        });
        for reason in malformed.into_iter().chain(dropped) {
            io.acks.push(CommandAck {
                header: Header::new(&self.robot, t, self.model.params.dt, tick.header.origin_ns),
                id: 0,
                requested: None,
                outcome: AckOutcome::Refused { reason },
                effective_step: 0,
            });
        }
        if let Some(l) = self.events.landing {
            io.log.push(format!("step {} landed ({:?}) at tick {}", l.step, l.side, l.tick));
        }
        Ok(())
    }

    /// The walking state comes from the snapshot (published after each gait state, so it may
    /// be one tick older: the generator then recomputes that tick, to the same bytes).
    fn resume(
        &mut self,
        _last: &GaitState,
        snapshot: Option<&Snapshot>,
    ) -> Result<u64, StageError> {
        let s = snapshot
            .ok_or_else(|| StageError("no snapshot of the walking state in the cache".into()))?;
        if s.format != SNAPSHOT_FORMAT {
            return Err(StageError(format!(
                "snapshot format {} is not this version's {SNAPSHOT_FORMAT}",
                s.format
            )));
        }
        self.fs = Footstep::restore(&s.state, &self.robot, &self.model)
            .map_err(|e| StageError(e.to_string()))?;
        Ok(self.fs.tick())
    }

    /// A walk under way is lost with the snapshot: the generator stands at its home pose
    /// while the robot is where the walk left it (the IK refuses the jump and holds).
    fn start_after(&mut self, last: &GaitState) -> Option<String> {
        let tick = last.header.tick;
        self.fs.start_after(tick);
        let s = &last.sagittal;
        (s.state != wpg_common::msgs::WalkState::Idle).then(|| {
            format!(
                "the walk under way at tick {tick} (step {}, {:?}) is lost, the robot holds \
                 where it was; bring it to its home stance and restart the deployment, router \
                 included (its cache holds that walk), to walk again",
                s.step, s.state
            )
        })
    }

    fn snapshot(&self, buf: &mut Vec<u8>) -> Option<u32> {
        self.fs.snapshot(buf);
        Some(SNAPSHOT_FORMAT)
    }
}
