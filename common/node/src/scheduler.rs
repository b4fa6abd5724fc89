//! The pipeline's tick scheduler: when the next tick may be issued, as a pure state machine.
//! No network, no timer, no thread: the runtime feeds it events (a clock tick, the end of the
//! chain answering a tick, the set of missing peers changing) and asks it, at an instant it
//! passes in, what to do. The tests drive it with made-up instants.
//!
//! Rules (docs/design.md §2, "Ticks"):
//! - **Source.** `Internal`: tick k is due at `start + (k − first)·period`, the schedule
//!   anchored at the first tick issued (and again after every hold); a tick issued more than a
//!   period after its due time counts as late, and the schedule restarts from it (a stall is
//!   never caught up with a burst). `External`: a tick is due when a clock tick at
//!   least as new has arrived; the generator issues its own next tick number, one per clock
//!   tick (a clock that jumped ahead is counted, not caught up with: no burst).
//! - **Flow control.** At most `in_flight` ticks may be unanswered by the end of the chain; with
//!   `in_flight = 1` the pipeline runs in lockstep.
//! - **Re-send.** Ticks unanswered for `resend_after` are sent again, oldest first (a restarted
//!   peer picks the chain up from them; the others answer from their last outputs), and the
//!   internal schedule restarts from there instead of bursting to catch up.
//! - **Hold.** While a needed peer is missing, nothing is issued; when it is back, the
//!   unanswered ticks are sent again.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Where ticks come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// The wall clock at the tick period.
    Internal,
    /// Ticks published by a simulator or driver (lockstep with it).
    External,
}

/// Scheduler settings.
#[derive(Clone, Debug, PartialEq)]
pub struct SchedulerConfig {
    pub source: Source,
    /// Tick period \[s\] as a duration.
    pub period: Duration,
    /// Ticks that may be unanswered at once (≥ 1). Zero answers needed: `None`.
    pub in_flight: Option<u64>,
    /// Silence after which the unanswered ticks are sent again.
    pub resend_after: Duration,
}

/// What the runtime should do now.
#[derive(Clone, Debug, PartialEq)]
pub enum Decision {
    /// Issue tick `tick`, stamped `origin_ns` (the external clock's stamp, or `None`: stamp
    /// it now).
    Issue { tick: u64, origin_ns: Option<u64> },
    /// Send the unanswered ticks `first..=last` again.
    Resend { first: u64, last: u64 },
    /// Nothing until `until` (or the next event when `None`).
    Wait { until: Option<Instant> },
}

/// The scheduler's state.
#[derive(Clone, Debug)]
pub struct Scheduler {
    config: SchedulerConfig,
    /// The next tick to issue.
    next: u64,
    /// Issued ticks not yet answered, oldest first.
    unclosed: VecDeque<u64>,
    /// Internal clock: (instant, tick) the schedule is anchored at.
    anchor: Option<(Instant, u64)>,
    /// External clock: the newest clock tick not yet used and its stamp.
    pending: Option<(u64, u64)>,
    /// When the chain last made progress (an issue, an answer, a re-send).
    last_activity: Option<Instant>,
    /// Names of the needed peers that are missing.
    missing: Vec<String>,
    /// Why the scheduler is not issuing ticks at its rate, when it is not.
    degraded: Option<String>,
    /// Ticks issued more than a period after their due time (internal clock).
    pub late: u64,
    /// Clock ticks that jumped ahead of the generator (external clock).
    pub clock_jumps: u64,
}

impl Scheduler {
    /// A scheduler whose first tick is `next`; `unanswered` is a tick issued before a restart
    /// that the chain may not have answered (it is sent again first).
    pub fn new(config: SchedulerConfig, next: u64, unanswered: Option<u64>) -> Scheduler {
        assert!(config.in_flight.is_none_or(|n| n >= 1), "in_flight ≥ 1");
        let mut unclosed = VecDeque::with_capacity(config.in_flight.unwrap_or(1) as usize + 1);
        if config.in_flight.is_some() {
            unclosed.extend(unanswered);
        }
        Scheduler {
            config,
            next,
            unclosed,
            anchor: None,
            pending: None,
            last_activity: None,
            missing: Vec::new(),
            degraded: None,
            late: 0,
            clock_jumps: 0,
        }
    }

    pub fn config(&self) -> &SchedulerConfig {
        &self.config
    }

    /// The next tick to issue.
    pub fn next_tick(&self) -> u64 {
        self.next
    }

    /// Ticks issued and not yet answered, oldest first.
    pub fn unanswered(&self) -> impl Iterator<Item = u64> + '_ {
        self.unclosed.iter().copied()
    }

    /// Why ticks are not flowing at their rate (holding, re-sending), if they are not.
    pub fn degraded(&self) -> Option<&str> {
        self.degraded.as_deref()
    }

    /// The end of the chain answered tick `tick`: it and every earlier tick are closed.
    pub fn answered(&mut self, tick: u64, now: Instant) {
        let before = self.unclosed.len();
        while self.unclosed.front().is_some_and(|&t| t <= tick) {
            self.unclosed.pop_front();
        }
        if self.unclosed.len() != before {
            self.last_activity = Some(now);
            if self.missing.is_empty() {
                self.degraded = None;
            }
        }
    }

    /// An external clock tick arrived (ignored with the internal clock).
    pub fn clock(&mut self, tick: u64, origin_ns: u64) {
        if self.config.source == Source::External && self.pending.is_none_or(|(t, _)| tick >= t) {
            self.pending = Some((tick, origin_ns));
        }
    }

    /// The needed peers missing now (names). Returns the ticks to send again when the last
    /// one came back.
    pub fn peers(&mut self, missing: &[&str], now: Instant) -> Option<Decision> {
        let was_holding = !self.missing.is_empty();
        self.missing.clear();
        self.missing.extend(missing.iter().map(|s| s.to_string()));
        if !self.missing.is_empty() {
            self.anchor = None;
            self.degraded = Some(format!(
                "holding the walk at tick {}: {} not alive",
                self.next.checked_sub(1).map_or("-".into(), |t| t.to_string()),
                self.missing.join(", ")
            ));
            return None;
        }
        if was_holding {
            self.degraded = None;
            self.last_activity = Some(now);
            return self.resend_all();
        }
        None
    }

    fn resend_all(&self) -> Option<Decision> {
        Some(Decision::Resend { first: *self.unclosed.front()?, last: *self.unclosed.back()? })
    }

    /// What to do at `now`. An `Issue` is taken as done (the tick counts as issued).
    pub fn poll(&mut self, now: Instant) -> Decision {
        if !self.missing.is_empty() {
            return Decision::Wait { until: None };
        }
        // A tick left unanswered before a restart is due again at once.
        let resend_due = Some(self.last_activity.map_or(now, |t| t + self.config.resend_after));
        let full = self.config.in_flight.is_some_and(|n| self.unclosed.len() as u64 >= n);
        if !self.unclosed.is_empty() && resend_due.is_some_and(|due| now >= due) {
            let (first, last) = (self.unclosed[0], *self.unclosed.back().expect("not empty"));
            self.degraded = Some(format!(
                "ticks {first}..={last} not answered after {} ms: sent again",
                self.config.resend_after.as_millis()
            ));
            self.last_activity = Some(now);
            self.anchor = None;
            return Decision::Resend { first, last };
        }
        if full {
            return Decision::Wait { until: resend_due };
        }
        let origin_ns = match self.config.source {
            Source::Internal => {
                let (start, first) = *self.anchor.get_or_insert((now, self.next));
                let due = start + self.config.period * (self.next - first) as u32;
                if now < due {
                    return Decision::Wait { until: Some(due) };
                }
                if now > due + self.config.period {
                    // Over a period late (a stall: a stopped or starved process, a slow
                    // answer): issue it now and restart the schedule here, so the ticks
                    // missed are not caught up at more than the rate.
                    self.late += 1;
                    self.anchor = Some((now, self.next));
                }
                None
            }
            Source::External => match self.pending {
                Some((t, origin)) if t >= self.next => {
                    if t > self.next {
                        self.clock_jumps += 1;
                    }
                    self.pending = None;
                    Some(origin)
                }
                _ => {
                    let until = if self.unclosed.is_empty() { None } else { resend_due };
                    return Decision::Wait { until };
                }
            },
        };
        let tick = self.next;
        self.next += 1;
        if self.config.in_flight.is_some() {
            self.unclosed.push_back(tick);
        }
        self.last_activity = Some(now);
        Decision::Issue { tick, origin_ns }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: Duration = Duration::from_millis(10);

    fn config(source: Source, in_flight: u64) -> SchedulerConfig {
        SchedulerConfig {
            source,
            period: T,
            in_flight: Some(in_flight),
            resend_after: Duration::from_millis(200),
        }
    }

    /// A fake clock: instants as offsets from one origin.
    struct Fake(Instant);

    impl Fake {
        fn at(&self, ms: f64) -> Instant {
            self.0 + Duration::from_secs_f64(ms / 1e3)
        }
    }

    /// Drive the internal clock with a chain answering each tick after `latency(k)` ms;
    /// returns the issue time of every tick \[ms\].
    fn run_internal(in_flight: u64, ticks: u64, latency: impl Fn(u64) -> f64) -> (Vec<f64>, u64) {
        let clock = Fake(Instant::now());
        let mut s = Scheduler::new(config(Source::Internal, in_flight), 0, None);
        let mut issued = Vec::new();
        let mut answers: Vec<(f64, u64)> = Vec::new(); // (time, tick)
        let mut now = 0.0;
        while (issued.len() as u64) < ticks {
            // Answers due by now.
            answers.sort_by(|a, b| a.0.total_cmp(&b.0));
            while answers.first().is_some_and(|a| a.0 <= now) {
                let (_, k) = answers.remove(0);
                s.answered(k, clock.at(now));
            }
            match s.poll(clock.at(now)) {
                Decision::Issue { tick, origin_ns } => {
                    assert_eq!(tick, issued.len() as u64);
                    assert_eq!(origin_ns, None);
                    issued.push(now);
                    answers.push((now + latency(tick), tick));
                }
                Decision::Wait { until } => {
                    let next_answer = answers.iter().map(|a| a.0).fold(f64::INFINITY, f64::min);
                    let until_ms = until
                        .map_or(f64::INFINITY, |u| u.duration_since(clock.0).as_secs_f64() * 1e3);
                    now = until_ms.min(next_answer);
                    assert!(now.is_finite(), "waiting for nothing");
                }
                Decision::Resend { .. } => panic!("no re-send expected"),
            }
        }
        (issued, s.late)
    }

    #[test]
    fn the_internal_clock_issues_exactly_on_the_period_when_the_chain_keeps_up() {
        let (issued, late) = run_internal(1, 1000, |k| 0.3 + 0.6 * ((k * 7919) % 13) as f64 / 13.0);
        for (k, t) in issued.iter().enumerate() {
            assert!((t - 10.0 * k as f64).abs() < 1e-6, "tick {k} at {t} ms");
        }
        assert_eq!(late, 0);
    }

    #[test]
    fn the_internal_clock_is_deterministic() {
        let latency = |k: u64| if k % 50 == 7 { 14.0 } else { 2.0 };
        assert_eq!(run_internal(1, 500, latency), run_internal(1, 500, latency));
    }

    #[test]
    fn a_slow_answer_delays_the_next_tick_counts_it_late_and_restarts_the_schedule() {
        // Tick 5 takes 25 ms: tick 6 (due at 60 ms) goes at 75 ms, late; the schedule restarts
        // there, so ticks 7 and 8 go a period apart (85, 95 ms), not at once to catch up.
        let (issued, late) = run_internal(1, 10, |k| if k == 5 { 25.0 } else { 1.0 });
        assert!((issued[6] - 75.0).abs() < 1e-6, "{issued:?}");
        assert!((issued[7] - 85.0).abs() < 1e-6, "{issued:?}");
        assert!((issued[8] - 95.0).abs() < 1e-6, "{issued:?}");
        assert_eq!(late, 1);
        // A stall of 15 periods (below the re-send time): the ticks after it are a period apart.
        let (issued, late) = run_internal(1, 10, |k| if k == 3 { 150.0 } else { 1.0 });
        let gaps: Vec<f64> = issued.windows(2).map(|w| w[1] - w[0]).collect();
        assert!(gaps[4..].iter().all(|g| (g - 10.0).abs() < 1e-6), "{issued:?}");
        assert_eq!(late, 1);
    }

    #[test]
    fn a_window_of_three_keeps_the_rate_through_a_latency_above_the_period() {
        // 25 ms latency, 10 ms period: lockstep would run at 40 Hz; three in flight keep 100 Hz.
        let (issued, late) = run_internal(3, 200, |_| 25.0);
        let last = *issued.last().unwrap();
        assert!((last - 1990.0).abs() < 1e-6, "last tick at {last} ms");
        assert_eq!(late, 0);
        let (lockstep, _) = run_internal(1, 200, |_| 25.0);
        assert!(*lockstep.last().unwrap() > 4900.0);
    }

    #[test]
    fn unanswered_ticks_are_sent_again_and_the_schedule_restarts_without_a_burst() {
        let clock = Fake(Instant::now());
        let mut s = Scheduler::new(config(Source::Internal, 2), 0, None);
        assert_eq!(s.poll(clock.at(0.0)), Decision::Issue { tick: 0, origin_ns: None });
        assert_eq!(s.poll(clock.at(0.0)), Decision::Wait { until: Some(clock.at(10.0)) });
        assert_eq!(s.poll(clock.at(10.0)), Decision::Issue { tick: 1, origin_ns: None });
        // Two in flight: full; nothing answers until the re-send time.
        assert_eq!(s.poll(clock.at(20.0)), Decision::Wait { until: Some(clock.at(210.0)) });
        assert_eq!(s.poll(clock.at(210.0)), Decision::Resend { first: 0, last: 1 });
        assert!(s.degraded().unwrap().contains("ticks 0..=1 not answered"));
        s.answered(1, clock.at(215.0));
        assert_eq!(s.degraded(), None);
        // Tick 2 was due at 20 ms: it goes now, and tick 3 one period later, not at once.
        assert_eq!(s.poll(clock.at(215.0)), Decision::Issue { tick: 2, origin_ns: None });
        assert_eq!(s.poll(clock.at(215.0)), Decision::Wait { until: Some(clock.at(225.0)) });
    }

    #[test]
    fn a_missing_peer_holds_the_walk_and_its_return_resends_the_unanswered() {
        let clock = Fake(Instant::now());
        let mut s = Scheduler::new(config(Source::Internal, 1), 40, Some(39));
        // Restarted: tick 39 may be unanswered; it is the one in flight.
        assert_eq!(s.unanswered().collect::<Vec<_>>(), [39]);
        assert_eq!(s.peers(&["wbik"], clock.at(0.0)), None);
        assert!(s.degraded().unwrap().contains("holding the walk at tick 39: wbik not alive"));
        assert_eq!(s.poll(clock.at(5000.0)), Decision::Wait { until: None });
        assert_eq!(s.peers(&[], clock.at(6000.0)), Some(Decision::Resend { first: 39, last: 39 }));
        s.answered(39, clock.at(6001.0));
        assert_eq!(s.poll(clock.at(6001.0)), Decision::Issue { tick: 40, origin_ns: None });
        assert_eq!(s.late, 0, "no catching up after a hold");
    }

    #[test]
    fn a_restarted_scheduler_sends_its_unanswered_tick_again_at_once() {
        let clock = Fake(Instant::now());
        let mut s = Scheduler::new(config(Source::External, 1), 201, Some(200));
        // All peers alive: the restarted stage's last output is sent again without waiting for
        // the re-send period, and the clock's own repeat of tick 200 starts nothing new.
        assert_eq!(s.peers(&[], clock.at(0.0)), None);
        s.clock(200, 7);
        assert_eq!(s.poll(clock.at(0.0)), Decision::Resend { first: 200, last: 200 });
        assert_eq!(s.poll(clock.at(1.0)), Decision::Wait { until: Some(clock.at(200.0)) });
        s.answered(200, clock.at(2.0));
        s.clock(201, 8);
        assert_eq!(s.poll(clock.at(3.0)), Decision::Issue { tick: 201, origin_ns: Some(8) });
        assert_eq!(s.clock_jumps, 0);
    }

    #[test]
    fn the_external_clock_issues_on_its_ticks_one_at_a_time() {
        let clock = Fake(Instant::now());
        let mut s = Scheduler::new(config(Source::External, 1), 0, None);
        assert_eq!(s.poll(clock.at(0.0)), Decision::Wait { until: None });
        s.clock(0, 111);
        assert_eq!(s.poll(clock.at(1.0)), Decision::Issue { tick: 0, origin_ns: Some(111) });
        // A clock tick repeated while tick 0 is in flight: nothing new.
        s.clock(0, 112);
        assert_eq!(s.poll(clock.at(2.0)), Decision::Wait { until: Some(clock.at(201.0)) });
        s.answered(0, clock.at(3.0));
        assert_eq!(s.poll(clock.at(3.0)), Decision::Wait { until: None });
        // A clock that jumps ahead: the generator issues its own next tick, one, and counts it.
        s.clock(9, 113);
        assert_eq!(s.poll(clock.at(4.0)), Decision::Issue { tick: 1, origin_ns: Some(113) });
        assert_eq!(s.clock_jumps, 1);
        s.answered(1, clock.at(5.0));
        assert_eq!(s.poll(clock.at(5.0)), Decision::Wait { until: None }, "no catching up");
    }

    #[test]
    fn without_flow_control_ticks_never_wait_for_answers() {
        let clock = Fake(Instant::now());
        let cfg = SchedulerConfig { in_flight: None, ..config(Source::Internal, 1) };
        let mut s = Scheduler::new(cfg, 0, Some(5));
        assert_eq!(s.unanswered().count(), 0);
        for k in 0..5 {
            let at = clock.at(10.0 * k as f64);
            assert_eq!(s.poll(at), Decision::Issue { tick: k, origin_ns: None });
        }
    }
}
