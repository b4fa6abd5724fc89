//! The interface of a pipeline stage (footstep, sync, lateral, wbik): one typed input per tick
//! in, one typed output per tick out, its state resumable after a restart. A stage knows
//! nothing of the network, of clocks or of the other stages; the runtime (`wpg-node`) wires
//! it: subscriptions or in-process hand-over, publication on its keys, liveliness, health,
//! tick-continuity accounting, re-sends, resuming from the router's last-value cache.

use crate::keys::{Service, Topic};
use crate::msgs::{Command, CommandAck, RobotInfo, Snapshot, Stamped};
use crate::wire::Message;

/// What a stage exchanges besides its input and output in one tick: the operator's commands
/// (footstep), their acknowledgements, log lines, and whether its output is degraded. The
/// runtime clears the outputs before each tick and keeps the buffers.
#[derive(Clone, Debug, Default)]
pub struct StageIo {
    /// Commands received since the last tick, in arrival order.
    pub commands: Vec<Command>,
    /// Command payloads since the last tick that did not decode: how many, and why the first
    /// was refused. They take no place in the command queue, so garbage never crowds out a
    /// valid command.
    pub malformed: Option<(u64, String)>,
    /// Commands dropped since the last tick: more arrived than the runtime's queue holds.
    pub dropped_commands: u64,
    /// Time since this stage's last processed input, by the runtime's monotonic clock \[s\]
    /// (`None` before the first): what a plausibility check in time divides by, since no
    /// stamp a peer writes can stretch it.
    pub since_last: Option<f64>,
    /// How many operators hold the walk (the deadman's leases); `None`: no deadman.
    pub holders: Option<usize>,
    /// Acknowledgements to publish (`keys::ACK`).
    pub acks: Vec<CommandAck>,
    /// Lines for the service's log (a landing, a refused command).
    pub log: Vec<String>,
    /// Why this tick's output is degraded (`None`: healthy). Shown by `wpg status`.
    pub degraded: Option<String>,
}

impl StageIo {
    /// Clear what the stage writes (the inputs are the runtime's to clear once taken).
    pub fn clear_outputs(&mut self) {
        self.acks.clear();
        self.log.clear();
        self.degraded = None;
    }
}

/// A stage could not process an input: its last output holds, and the runtime reports why.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct StageError(pub String);

/// How many commands may wait for the next tick; more are dropped and reported
/// ([`StageIo::dropped_commands`]).
pub const COMMAND_QUEUE: usize = 256;

/// One stage of the pipeline.
pub trait Stage: Send + 'static {
    /// The per-tick input and output messages.
    type Input: Message + Stamped + Send + 'static;
    type Output: Message + Stamped + Clone + Send + 'static;

    /// The service this stage is: its liveliness token and health report.
    const SERVICE: Service;
    /// Topic of the input (whose producer the stage follows) and of the output.
    const INPUT: Topic;
    const OUTPUT: Topic;
    /// Topic of the stage's private snapshots, when it keeps one ([`Stage::snapshot`]).
    const SNAPSHOT: Option<Topic> = None;
    /// Whether the stage takes the operator's commands (`keys::COMMAND`) and acknowledges them
    /// (`keys::ACK`).
    const TAKES_COMMANDS: bool = false;

    /// An output buffer before any tick. The runtime keeps a few and reuses them.
    fn empty_output(&self) -> Self::Output;

    /// Process one tick's `input` into `out`, which holds an older output of this stage (or an
    /// empty one): every field must be written. Allocation-free once the buffers have grown.
    fn step(
        &mut self,
        input: &Self::Input,
        io: &mut StageIo,
        out: &mut Self::Output,
    ) -> Result<(), StageError>;

    /// Whether a restarted stage takes its state back from the router's last-value cache
    /// ([`Stage::resume`]); a stateless stage just goes on.
    const RESUMES: bool = true;

    /// Take back the state of a previous run from its last published output (and its last
    /// snapshot, for a stage that publishes one); returns the tick it resumed after. When that
    /// is `last`'s tick, `last` is what a re-sent input of that tick is answered with.
    fn resume(
        &mut self,
        last: &Self::Output,
        snapshot: Option<&Snapshot>,
    ) -> Result<u64, StageError>;

    /// After a refused [`Stage::resume`], for the stage that numbers the ticks (its input is
    /// the clock): start afresh but number the next output after `last`'s tick (the cached
    /// last output), after the ticks the pipeline already published. Returns what was lost,
    /// when `last` shows a state a fresh start does not give back (a walk under way): the
    /// stage reports it as degraded for as long as it runs. Other stages ignore it.
    fn start_after(&mut self, _last: &Self::Output) -> Option<String> {
        None
    }

    /// The stage's private state for a restart, when its output alone does not carry it:
    /// written to `buf` (cleared first), with its format version. `None`: nothing to add.
    fn snapshot(&self, _buf: &mut Vec<u8>) -> Option<u32> {
        None
    }

    /// The robot's joint names and tick period, answered on `keys::ROBOT_INFO` (the IK).
    fn info(&self) -> Option<RobotInfo> {
        None
    }
}
