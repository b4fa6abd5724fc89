//! Tick authority at a stage: which input ticks a stage takes, as a pure state machine (no
//! network, no timer; the runner passes the instants in, the tests made-up ones).
//!
//! One clock issues the ticks (the scheduler of the process with the first stage, following
//! the simulator's clock or its own): it never has more than its in-flight window unanswered,
//! re-sends only unanswered ticks, and never catches a stall up with a burst
//! ([`crate::scheduler`]). So a stage that processed tick `l` at instant `at` can receive, at
//! `now`, no newer tick than `l + window + ⌊(now − at) / period⌋`: the window, plus the ticks
//! the clock can have issued since at its rate. An input beyond that was stamped ahead (forged,
//! corrupt or from another run): it is refused and never becomes state, so it cannot make
//! every real tick after it look old and freeze the stage.
//!
//! An older input is answered from the stage's kept outputs (a re-send). When only old inputs
//! that no kept output answers have come for [`REBASE_AFTER`], the stage's last tick is ahead of
//! the clock's (taken from a poisoned cache, or let through by a window opened by a long
//! pause): the gate forgets it and takes the clock's ticks again, reported, instead of
//! waiting for good for a tick that never comes.

use std::time::{Duration, Instant};

/// How long a stage waits on old inputs it cannot answer before it takes the clock's ticks
/// as they come (the scheduler re-sends its unanswered ticks every 200 ms, so this is about
/// five re-sends) \[s\].
pub const REBASE_AFTER: Duration = Duration::from_secs(1);

/// What the stage does with one input tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// New and within what the clock can have issued: process it.
    Process,
    /// The last tick processed or an older one: answer it from the outputs kept, if there
    /// (re-sent ticks are never processed twice).
    Answer,
    /// Newer than the clock can have issued: refused. `allowed` is the newest tick it can
    /// have issued now.
    Ahead { last: u64, allowed: u64 },
}

/// The tick gate of one stage.
#[derive(Clone, Debug)]
pub struct TickGate {
    /// Ticks the clock may have unanswered at once, plus one (the outputs a stage keeps).
    window: u64,
    period: Duration,
    /// The last tick processed and when.
    last: Option<(u64, Instant)>,
    /// Since when only old inputs that no kept output answered have come.
    stuck_since: Option<Instant>,
}

impl TickGate {
    /// A gate for a stage keeping `window` outputs, on a clock of tick `period`.
    pub fn new(window: u64, period: Duration) -> Self {
        TickGate { window: window.max(1), period, last: None, stuck_since: None }
    }

    /// The last tick processed (or resumed after).
    pub fn last(&self) -> Option<u64> {
        self.last.map(|(t, _)| t)
    }

    /// How long before `now` the last tick was processed.
    pub fn since_last(&self, now: Instant) -> Option<Duration> {
        self.last.map(|(_, at)| now.saturating_duration_since(at))
    }

    /// The newest tick the clock can have issued at `now`, given the last one processed.
    pub fn allowed(&self, now: Instant) -> Option<u64> {
        self.last.map(|(t, at)| {
            let since = now.saturating_duration_since(at).as_nanos();
            let issued = since / self.period.as_nanos().max(1);
            t.saturating_add(self.window).saturating_add(issued.min(u64::MAX as u128) as u64)
        })
    }

    /// What to do with an input of `tick` arriving at `now`.
    pub fn judge(&self, tick: u64, now: Instant) -> Verdict {
        match (self.last(), self.allowed(now)) {
            (None, _) => Verdict::Process,
            (Some(l), _) if tick <= l => Verdict::Answer,
            (Some(l), Some(allowed)) if tick > allowed => Verdict::Ahead { last: l, allowed },
            _ => Verdict::Process,
        }
    }

    /// `tick` was processed at `now` (or the stage resumed after it).
    pub fn processed(&mut self, tick: u64, now: Instant) {
        self.last = Some((tick, now));
        self.stuck_since = None;
    }

    /// An old input was answered from a kept output: the chain is moving.
    pub fn answered(&mut self) {
        self.stuck_since = None;
    }

    /// An old input of `tick` found no kept output to answer it, at `now`. After
    /// [`REBASE_AFTER`] of nothing else, the gate forgets its last tick and returns it: the
    /// caller processes this input as the next tick.
    pub fn unanswered(&mut self, now: Instant) -> Option<u64> {
        let since = *self.stuck_since.get_or_insert(now);
        if now.saturating_duration_since(since) < REBASE_AFTER {
            return None;
        }
        self.stuck_since = None;
        self.last.take().map(|(t, _)| t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PERIOD: Duration = Duration::from_millis(10);

    fn at(t0: Instant, ms: u64) -> Instant {
        t0 + Duration::from_millis(ms)
    }

    #[test]
    fn a_fresh_stage_takes_its_first_tick_whatever_it_is() {
        let gate = TickGate::new(4, PERIOD);
        assert_eq!(gate.judge(123, Instant::now()), Verdict::Process);
    }

    #[test]
    fn the_window_and_the_ticks_issued_since_bound_what_is_taken() {
        let t0 = Instant::now();
        let mut gate = TickGate::new(4, PERIOD);
        gate.processed(100, t0);
        // At once: the window only (100 + 4).
        assert_eq!(gate.judge(104, t0), Verdict::Process);
        assert_eq!(gate.judge(105, t0), Verdict::Ahead { last: 100, allowed: 104 });
        // 2 s of ticks ahead, 10 ms after: refused.
        assert_eq!(gate.judge(300, at(t0, 10)), Verdict::Ahead { last: 100, allowed: 105 });
        // 35 ms later the clock can have issued 3 more ticks at 10 ms: 100 + 4 + 3.
        assert_eq!(gate.judge(107, at(t0, 35)), Verdict::Process);
        assert_eq!(gate.judge(108, at(t0, 35)), Verdict::Ahead { last: 100, allowed: 107 });
        // A stage held for 2 s (the walk held while a peer was away) takes a tick 200 on.
        assert_eq!(gate.judge(300, at(t0, 2000)), Verdict::Process);
        // Re-sent and old ticks are answered, never processed.
        assert_eq!(gate.judge(100, at(t0, 1)), Verdict::Answer);
        assert_eq!(gate.judge(97, at(t0, 1)), Verdict::Answer);
        // The bound moves with the last tick processed.
        gate.processed(104, at(t0, 40));
        assert_eq!(gate.allowed(at(t0, 40)), Some(108));
    }

    #[test]
    fn the_stamp_of_u64_max_neither_overflows_nor_passes() {
        let t0 = Instant::now();
        let mut gate = TickGate::new(4, PERIOD);
        gate.processed(u64::MAX - 2, t0);
        assert_eq!(gate.allowed(at(t0, 100)), Some(u64::MAX));
        gate.processed(7, t0);
        assert!(matches!(gate.judge(u64::MAX, at(t0, 100)), Verdict::Ahead { .. }));
    }

    #[test]
    fn a_last_tick_ahead_of_the_clock_is_forgotten_after_a_second_of_unanswerable_ticks() {
        // A stage that took tick 10¹² (from a poisoned cache) sees the clock's re-sends of its
        // real tick 500, every 200 ms, none of which it can answer.
        let t0 = Instant::now();
        let mut gate = TickGate::new(4, PERIOD);
        gate.processed(1_000_000_000_000, t0);
        for k in 0..5 {
            assert_eq!(gate.judge(500, at(t0, 200 * k)), Verdict::Answer);
            assert_eq!(gate.unanswered(at(t0, 200 * k)), None, "re-send {k}");
        }
        assert_eq!(gate.unanswered(at(t0, 1000)), Some(1_000_000_000_000));
        assert_eq!(gate.judge(500, at(t0, 1000)), Verdict::Process);
    }

    #[test]
    fn an_answered_re_send_or_a_processed_tick_restarts_the_wait() {
        let t0 = Instant::now();
        let mut gate = TickGate::new(4, PERIOD);
        gate.processed(50, t0);
        assert_eq!(gate.unanswered(at(t0, 0)), None);
        gate.answered();
        // 1.5 s after the first unanswered one, but 0.9 s after the last answer: still waiting.
        assert_eq!(gate.unanswered(at(t0, 600)), None);
        assert_eq!(gate.unanswered(at(t0, 1500)), None);
        gate.processed(51, at(t0, 1500));
        assert_eq!(gate.unanswered(at(t0, 2000)), None);
        assert_eq!(gate.unanswered(at(t0, 3100)), Some(51));
    }
}
