//! Lost and out-of-order records from wrapping 32-bit sequence numbers.

use serde::Serialize;

/// What a sequence number says about its record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SequenceVerdict {
    /// Newer than every record seen so far: use it. `gap` records were skipped before it.
    Fresh {
        /// The sequence number extended to 64 bits (never wraps).
        extended: u64,
        /// Sequence numbers skipped between the previous fresh record and this one.
        gap: u32,
    },
    /// Older than the newest record, and not seen before: it arrived out of order. Stale.
    Late,
    /// Seen before. Stale.
    Duplicate,
}

impl SequenceVerdict {
    /// Whether the record should be used.
    pub fn is_fresh(&self) -> bool {
        matches!(self, SequenceVerdict::Fresh { .. })
    }
}

/// Sequence counters, see [`SequenceTracker`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SequenceCounts {
    /// Records that never arrived: skipped sequence numbers, less those that came late.
    pub lost: u64,
    /// Records that arrived after a newer one and were dropped.
    pub out_of_order: u64,
    /// Records that arrived twice (the second copy was dropped).
    pub duplicates: u64,
}

/// Classifies wrapping `u32` sequence numbers as fresh, late or duplicate.
///
/// Distances are taken in wrapping arithmetic: `b` is newer than `a` when `b - a (mod 2^32)` is
/// in `1..2^31`, so the counter may wrap from `u32::MAX` to 0 without a hiccup. The 64 sequence
/// numbers below the newest are remembered, so a late record within that window is told apart
/// from a duplicate and taken off the lost count; one older than the window (or than the
/// stream's first record) counts as late, and stays lost if it was counted lost.
#[derive(Debug, Clone, Default)]
pub struct SequenceTracker {
    newest: Option<u32>,
    extended: u64,
    /// Whether any record was ever seen (across restarts).
    started: bool,
    /// Bit `i` set: sequence number `newest - i` has been seen.
    window: u64,
    /// Sequence numbers from the stream's first record to the newest: bits beyond it say nothing.
    span: u64,
    counts: SequenceCounts,
}

impl SequenceTracker {
    /// A tracker that has seen nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// Forgets the stream (a new stream starts its numbering afresh); keeps the counts.
    pub fn restart(&mut self) {
        self.newest = None;
        self.window = 0;
        self.span = 0;
    }

    /// The counters so far.
    pub fn counts(&self) -> SequenceCounts {
        self.counts
    }

    /// The newest sequence number seen, extended to 64 bits.
    pub fn newest_extended(&self) -> Option<u64> {
        self.newest.map(|_| self.extended)
    }

    /// Classifies `seq` and updates the counters.
    pub fn observe(&mut self, seq: u32) -> SequenceVerdict {
        let Some(newest) = self.newest else {
            self.newest = Some(seq);
            // Continue the extended count across restarts so it never goes backwards.
            self.extended = if self.started {
                self.extended + 1
            } else {
                u64::from(seq)
            };
            self.started = true;
            self.window = 1;
            self.span = 1;
            return SequenceVerdict::Fresh {
                extended: self.extended,
                gap: 0,
            };
        };
        let ahead = seq.wrapping_sub(newest);
        if ahead == 0 {
            self.counts.duplicates += 1;
            return SequenceVerdict::Duplicate;
        }
        if ahead < 1 << 31 {
            let gap = ahead - 1;
            self.counts.lost += u64::from(gap);
            self.window = if ahead >= 64 { 0 } else { self.window << ahead };
            self.window |= 1;
            self.newest = Some(seq);
            self.extended += u64::from(ahead);
            self.span += u64::from(ahead);
            return SequenceVerdict::Fresh {
                extended: self.extended,
                gap,
            };
        }
        let behind = newest.wrapping_sub(seq);
        // Only numbers from the stream's first record on were ever counted lost.
        if behind < 64 && u64::from(behind) < self.span {
            let bit = 1u64 << behind;
            if self.window & bit != 0 {
                self.counts.duplicates += 1;
                return SequenceVerdict::Duplicate;
            }
            self.window |= bit;
            // It was counted lost when a newer record skipped over it.
            self.counts.lost = self.counts.lost.saturating_sub(1);
        }
        self.counts.out_of_order += 1;
        SequenceVerdict::Late
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn run(seqs: &[u32]) -> (Vec<SequenceVerdict>, SequenceCounts) {
        let mut t = SequenceTracker::new();
        let v = seqs.iter().map(|&s| t.observe(s)).collect();
        (v, t.counts())
    }

    #[test]
    fn in_order_stream_has_no_events() {
        let (v, c) = run(&[1, 2, 3, 4]);
        assert!(v.iter().all(SequenceVerdict::is_fresh));
        assert_eq!(c, SequenceCounts::default());
    }

    #[test]
    fn gaps_late_and_duplicates() {
        let (v, c) = run(&[1, 2, 5, 3, 3, 5, 7, 1]);
        assert_eq!(
            v[2],
            SequenceVerdict::Fresh {
                extended: 5,
                gap: 2
            }
        );
        assert_eq!(v[3], SequenceVerdict::Late);
        assert_eq!(v[4], SequenceVerdict::Duplicate);
        assert_eq!(v[5], SequenceVerdict::Duplicate);
        assert_eq!(v[7], SequenceVerdict::Duplicate);
        // 4 and 6 never came; 3 came late.
        assert_eq!(
            c,
            SequenceCounts {
                lost: 2,
                out_of_order: 1,
                duplicates: 3
            }
        );
    }

    #[test]
    fn wraps_without_a_hiccup() {
        let (v, c) = run(&[u32::MAX - 1, u32::MAX, 0, 2, 1]);
        assert_eq!(
            v[2],
            SequenceVerdict::Fresh {
                extended: u64::from(u32::MAX) + 1,
                gap: 0
            }
        );
        assert_eq!(v[4], SequenceVerdict::Late);
        assert_eq!(
            c,
            SequenceCounts {
                lost: 0,
                out_of_order: 1,
                duplicates: 0
            }
        );
    }

    #[test]
    fn far_behind_is_late_and_stays_lost() {
        let (v, c) = run(&[1, 100, 2]);
        assert_eq!(v[2], SequenceVerdict::Late);
        assert_eq!((c.lost, c.out_of_order), (98, 1));
        // Half the sequence space ahead counts as behind.
        let (v, _) = run(&[0, 1 << 31]);
        assert_eq!(v[1], SequenceVerdict::Late);
    }

    #[test]
    fn late_records_older_than_the_stream_were_never_lost() {
        // 4 is skipped (lost), then 1..=2 arrive from before the first record: late, and they
        // must not cancel the loss of 4.
        let (v, c) = run(&[3, 5, 1, 2]);
        assert_eq!(v[2], SequenceVerdict::Late);
        assert_eq!((c.lost, c.out_of_order), (1, 2));
    }

    #[test]
    fn restart_keeps_extended_monotonic() {
        let mut t = SequenceTracker::new();
        t.observe(10);
        t.observe(11);
        t.restart();
        assert_eq!(
            t.observe(1),
            SequenceVerdict::Fresh {
                extended: 12,
                gap: 0
            }
        );
    }

    proptest! {
        /// A local permutation of a contiguous range (no record displaced by 64 or more) loses
        /// nothing once every record has arrived, wrapping or not.
        #[test]
        fn local_shuffles_lose_nothing(
            start in any::<u32>(),
            rotations in proptest::collection::vec(0usize..8, 25),
        ) {
            let mut seqs: Vec<u32> = (0..200u32).map(|i| start.wrapping_add(i)).collect();
            for (block, r) in seqs.chunks_mut(8).zip(rotations) {
                block.rotate_left(r);
            }
            let (v, c) = run(&seqs);
            let fresh = v.iter().filter(|x| x.is_fresh()).count() as u64;
            prop_assert_eq!(c.lost, 0);
            prop_assert_eq!(c.duplicates, 0);
            prop_assert_eq!(fresh + c.out_of_order, 200);
        }
    }
}
