//! Host clocks for stamping samples: a monotonic one for hardware and an injectable one for
//! replay and tests.
//!
//! Drivers stamp what they receive with a [`Clock`] they are given rather than reading the
//! system time themselves, so that a test or a replay decides what time it is and two runs give
//! the same stamps. [`MonotonicClock`] is what hardware uses: it never goes backwards (it is
//! built on [`std::time::Instant`]) and, so that stamps still read as dates in a log viewer, it
//! counts from the wall-clock time at which it was made. [`ManualClock`] is set and advanced by
//! hand; its clones share one time.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// A source of host time in nanoseconds.
///
/// Implementations must be monotonic: a later call never returns less than an earlier one.
pub trait Clock: Send + Sync + std::fmt::Debug {
    /// The current time, nanoseconds.
    fn now_ns(&self) -> u64;
}

/// A monotonic clock anchored at the wall-clock time it was made.
///
/// `now_ns` is the Unix time of construction plus the monotonic time elapsed since: it reads as
/// a date, and adjustments of the system time after construction (NTP steps, a user changing the
/// clock) do not move it.
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    anchor: Instant,
    anchor_unix_ns: u64,
}

impl MonotonicClock {
    /// A clock anchored now. A system time before 1970 anchors at 0.
    pub fn new() -> Self {
        let anchor_unix_ns = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
            .unwrap_or(0);
        Self {
            anchor: Instant::now(),
            anchor_unix_ns,
        }
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        let elapsed_ns = u64::try_from(self.anchor.elapsed().as_nanos()).unwrap_or(u64::MAX);
        self.anchor_unix_ns.saturating_add(elapsed_ns)
    }
}

/// A clock that moves only when told to; clones share the same time.
///
/// ```
/// use membrane_core::clock::{Clock, ManualClock};
///
/// let clock = ManualClock::new(1_000);
/// let driver_side = clock.clone();
/// clock.advance_ns(500);
/// assert_eq!(driver_side.now_ns(), 1_500);
/// ```
#[derive(Debug, Clone, Default)]
pub struct ManualClock {
    now_ns: Arc<AtomicU64>,
}

impl ManualClock {
    /// A clock reading `start_ns`.
    pub fn new(start_ns: u64) -> Self {
        Self {
            now_ns: Arc::new(AtomicU64::new(start_ns)),
        }
    }

    /// Moves the time forward by `dt_ns` (saturating at `u64::MAX`).
    pub fn advance_ns(&self, dt_ns: u64) {
        // fetch_update cannot fail with a closure that always returns Some.
        let _ = self
            .now_ns
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |t| {
                Some(t.saturating_add(dt_ns))
            });
    }

    /// Sets the time to `t_ns` if that is not earlier than now (the clock stays monotonic);
    /// returns whether it moved.
    pub fn set_ns(&self, t_ns: u64) -> bool {
        self.now_ns.fetch_max(t_ns, Ordering::SeqCst) <= t_ns
    }
}

impl Clock for ManualClock {
    fn now_ns(&self) -> u64 {
        self.now_ns.load(Ordering::SeqCst)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_never_goes_back_and_reads_as_a_date() {
        let clock = MonotonicClock::new();
        let mut last = clock.now_ns();
        // 2020-01-01 in Unix nanoseconds: the anchor is a wall-clock date.
        assert!(last > 1_577_836_800_000_000_000);
        for _ in 0..10_000 {
            let now = clock.now_ns();
            assert!(now >= last);
            last = now;
        }
    }

    #[test]
    fn manual_clock_is_shared_and_monotonic() {
        let clock = ManualClock::new(10);
        let other = clock.clone();
        clock.advance_ns(5);
        assert_eq!(other.now_ns(), 15);
        assert!(other.set_ns(100));
        assert_eq!(clock.now_ns(), 100);
        assert!(!clock.set_ns(50), "setting an earlier time is refused");
        assert_eq!(clock.now_ns(), 100);
        clock.advance_ns(u64::MAX);
        assert_eq!(clock.now_ns(), u64::MAX);
    }
}
