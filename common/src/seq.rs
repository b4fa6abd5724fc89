//! Tick-continuity bookkeeping: every consumer counts lost, duplicated and reordered ticks.

/// What one received tick number says about the stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Continuity {
    /// The first tick, or the one right after the last.
    InOrder,
    /// `missing` ticks between the last one and this one never arrived.
    Gap { missing: u64 },
    /// Same tick as the last one.
    Duplicate,
    /// Older than the last one.
    Reordered,
}

/// Counts gaps, duplicates and reorderings in a stream of tick numbers.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SequenceMonitor {
    last: Option<u64>,
    pub lost: u64,
    pub duplicated: u64,
    pub reordered: u64,
}

impl SequenceMonitor {
    /// Record tick `tick` and classify it.
    pub fn observe(&mut self, tick: u64) -> Continuity {
        let verdict = match self.last {
            None => Continuity::InOrder,
            Some(last) if tick == last + 1 => Continuity::InOrder,
            Some(last) if tick > last => Continuity::Gap { missing: tick - last - 1 },
            Some(last) if tick == last => Continuity::Duplicate,
            Some(_) => Continuity::Reordered,
        };
        match verdict {
            Continuity::InOrder => self.last = Some(tick),
            Continuity::Gap { missing } => {
                self.lost += missing;
                self.last = Some(tick);
            }
            Continuity::Duplicate => self.duplicated += 1,
            Continuity::Reordered => self.reordered += 1,
        }
        verdict
    }

    /// The newest tick seen.
    pub fn last(&self) -> Option<u64> {
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classifies_and_counts() {
        let mut m = SequenceMonitor::default();
        assert_eq!(m.observe(5), Continuity::InOrder);
        assert_eq!(m.observe(6), Continuity::InOrder);
        assert_eq!(m.observe(9), Continuity::Gap { missing: 2 });
        assert_eq!(m.observe(9), Continuity::Duplicate);
        assert_eq!(m.observe(7), Continuity::Reordered);
        assert_eq!(m.observe(10), Continuity::InOrder);
        assert_eq!((m.lost, m.duplicated, m.reordered, m.last()), (2, 1, 1, Some(10)));
    }
}
