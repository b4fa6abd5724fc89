//! Playing a scenario's command script, tick by tick. The offline runner and the networked
//! driver both use this, so the same script sends the same commands at the same ticks.

use wpg_common::config::{ScriptCommand, Trigger};
use wpg_common::msgs::{Command, CommandIds, SagittalState};
use wpg_footstep::step_starting_next;

/// Sends each scripted command once, at its tick or at the first tick of its step.
#[derive(Clone, Debug)]
pub struct ScriptPlayer {
    robot: String,
    script: Vec<ScriptCommand>,
    sent: Vec<bool>,
    ids: CommandIds,
    last_sent_tick: Option<u64>,
}

impl ScriptPlayer {
    pub fn new(robot: &str, script: &[ScriptCommand]) -> Self {
        ScriptPlayer {
            robot: robot.to_owned(),
            script: script.to_vec(),
            sent: vec![false; script.len()],
            ids: CommandIds::new(0),
            last_sent_tick: None,
        }
    }

    /// Append to `out` the commands due at tick `tick`; `previous` is the sagittal state the
    /// generator published at tick − 1 (`None` at tick 0).
    pub fn due(&mut self, tick: u64, previous: Option<&SagittalState>, out: &mut Vec<Command>) {
        let starting = previous.and_then(step_starting_next);
        for (entry, sent) in self.script.iter().zip(self.sent.iter_mut()) {
            if *sent {
                continue;
            }
            let now = match entry.trigger {
                Trigger::Tick(t) => t <= tick,
                Trigger::Step(k) => starting == Some(k),
            };
            if now {
                *sent = true;
                out.push(Command {
                    robot: self.robot.clone(),
                    id: self.ids.next_id(),
                    kind: entry.kind,
                });
                self.last_sent_tick = Some(tick);
            }
        }
    }

    /// Every command has been sent.
    pub fn finished(&self) -> bool {
        self.sent.iter().all(|&s| s)
    }

    /// Tick at which the last command went out.
    pub fn last_sent_tick(&self) -> Option<u64> {
        self.last_sent_tick
    }
}
