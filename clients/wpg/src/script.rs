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
    ids: Ids,
    last_sent_tick: Option<u64>,
}

/// Where a player's command ids come from.
#[derive(Clone, Debug)]
enum Ids {
    /// 1, 2, … (`wpg sim`: no network, nobody else's commands, a run reproducible).
    Counted(CommandIds),
    /// Drawn at random like an interactive client's ([`CommandIds::interactive`], rand's
    /// thread generator is a CSPRNG): on a network (`wpg up --walk`), nobody can predict
    /// them and take them first.
    Random,
}

impl Ids {
    fn next_id(&mut self) -> u64 {
        match self {
            Ids::Counted(ids) => ids.next_id(),
            Ids::Random => CommandIds::interactive(rand::random()),
        }
    }
}

impl ScriptPlayer {
    /// The player of `script` for `robot`, its commands numbered 1, 2, … (offline).
    pub fn new(robot: &str, script: &[ScriptCommand]) -> Self {
        Self::with_ids(robot, script, Ids::Counted(CommandIds::new(0)))
    }

    /// The player of `script` for `robot` on a network: ids drawn at random.
    pub fn networked(robot: &str, script: &[ScriptCommand]) -> Self {
        Self::with_ids(robot, script, Ids::Random)
    }

    fn with_ids(robot: &str, script: &[ScriptCommand], ids: Ids) -> Self {
        ScriptPlayer {
            robot: robot.to_owned(),
            script: script.to_vec(),
            sent: vec![false; script.len()],
            ids,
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

#[cfg(test)]
mod tests {
    use super::*;
    use wpg_common::msgs::CommandKind;

    fn ids(mut player: ScriptPlayer) -> Vec<u64> {
        let mut out = Vec::new();
        player.due(100, None, &mut out);
        out.iter().map(|c| c.id).collect()
    }

    #[test]
    fn offline_ids_count_and_networked_ones_are_drawn_at_random() {
        let script: Vec<ScriptCommand> = (0..3)
            .map(|t| ScriptCommand { trigger: Trigger::Tick(t), kind: CommandKind::Start })
            .collect();
        assert_eq!(ids(ScriptPlayer::new("r", &script)), [1, 2, 3]);
        let (a, b) = (
            ids(ScriptPlayer::networked("r", &script)),
            ids(ScriptPlayer::networked("r", &script)),
        );
        // Never a counted id (high half 0), and two runs share none (2⁻⁶⁴-ish odds).
        assert!(a.iter().chain(&b).all(|&id| id >> 32 != 0), "{a:?} {b:?}");
        assert!(a.iter().all(|id| !b.contains(id)), "{a:?} {b:?}");
    }
}
