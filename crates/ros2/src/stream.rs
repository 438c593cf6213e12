//! One subscribed stream's latest values and health: arrivals, staleness against its deadline,
//! sequence gaps (from the attachment's per-publisher sequence number), refused samples.
//!
//! Nothing refused is ever handed on: a malformed payload, a sample of another type or hash, a
//! bad attachment or a value that does not validate (a frame without a valid pixel, a wrong
//! pixel encoding, a non-finite wrench) is counted and the stream keeps its previous value.

use crate::node::{FaultKind, SampleInfo};
use serde::Serialize;
use std::collections::{HashMap, VecDeque};
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Counters and state of one stream, as reported.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct StreamStats {
    /// The topic.
    pub topic: String,
    /// Its deadline, ms.
    pub deadline_ms: u64,
    /// Values accepted.
    pub received: u64,
    /// Payloads that are not a valid CDR encoding of the type.
    pub malformed: u64,
    /// Samples whose key names another type or type hash.
    pub wrong_type: u64,
    /// Samples whose attachment is not rmw_zenoh's layout.
    pub bad_attachment: u64,
    /// Decoded values that failed validation (encoding, size, no valid pixel, non-finite).
    pub rejected: u64,
    /// Samples missing according to the publishers' sequence numbers.
    pub lost: u64,
    /// Samples that arrived with a sequence number not above the last one (duplicates,
    /// reordering, a restarted publisher).
    pub out_of_order: u64,
    /// Times the stream went stale (no value within its deadline).
    pub stale_events: u64,
    /// Whether it is stale now.
    pub stale: bool,
    /// Age of the latest value, ms (`None`: nothing received yet).
    pub age_ms: Option<f64>,
    /// The last refusal, for the report.
    pub last_fault: Option<String>,
}

impl StreamStats {
    /// Samples refused for any reason.
    pub fn refused(&self) -> u64 {
        self.malformed + self.wrong_type + self.bad_attachment + self.rejected
    }
}

struct Inner<T> {
    /// The latest values with their arrival, oldest first (at most the stream's history).
    recent: VecDeque<(T, Instant)>,
    /// Number of accepted values, also the index of the latest one plus one.
    count: u64,
    last_sequence: HashMap<[u8; 16], i64>,
    stats: StreamStats,
    /// When the stream last went stale (for detection-time measurements).
    stale_since: Option<Instant>,
}

/// A stream of values of type `T` with its health.
pub struct Stream<T> {
    inner: Mutex<Inner<T>>,
    cond: Condvar,
    deadline: Duration,
    history: usize,
}

impl<T: Clone> std::fmt::Debug for Stream<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Stream")
            .field("stats", &self.stats())
            .finish()
    }
}

impl<T: Clone> Stream<T> {
    /// A stream of `topic` that is stale after `deadline` without a value and keeps only its
    /// latest value.
    pub fn new(topic: &str, deadline: Duration) -> Self {
        Self::with_history(topic, deadline, 1)
    }

    /// A stream that also keeps the `history - 1` values before the latest (at least the
    /// latest), for a reader that takes every value in order ([`Stream::wait_next`]).
    pub fn with_history(topic: &str, deadline: Duration, history: usize) -> Self {
        let history = history.max(1);
        Self {
            inner: Mutex::new(Inner {
                recent: VecDeque::with_capacity(history),
                count: 0,
                last_sequence: HashMap::new(),
                stats: StreamStats {
                    topic: topic.to_owned(),
                    deadline_ms: deadline.as_millis() as u64,
                    stale: true,
                    ..StreamStats::default()
                },
                stale_since: None,
            }),
            cond: Condvar::new(),
            deadline,
            history,
        }
    }

    fn lock(&self) -> MutexGuard<'_, Inner<T>> {
        // A handler that panicked cannot leave the counters inconsistent: keep going.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The deadline.
    pub fn deadline(&self) -> Duration {
        self.deadline
    }

    /// Accepts a value.
    pub fn push(&self, value: T, info: &SampleInfo) {
        let mut g = self.lock();
        if let Some(a) = info.attachment {
            match g.last_sequence.get(&a.source_gid).copied() {
                Some(last) if a.sequence_number > last => {
                    g.stats.lost += (a.sequence_number - last - 1) as u64;
                    g.last_sequence.insert(a.source_gid, a.sequence_number);
                }
                Some(_) => g.stats.out_of_order += 1,
                None => {
                    g.last_sequence.insert(a.source_gid, a.sequence_number);
                }
            }
        }
        if g.recent.len() == self.history {
            g.recent.pop_front();
        }
        g.recent.push_back((value, info.received_at));
        g.count += 1;
        g.stats.received += 1;
        drop(g);
        self.cond.notify_all();
    }

    /// Counts a refused sample.
    pub fn fault(&self, kind: &FaultKind) {
        let mut g = self.lock();
        let text = match kind {
            FaultKind::WrongType {
                ros_type,
                type_hash,
            } => {
                g.stats.wrong_type += 1;
                format!("wrong type {ros_type} {type_hash}")
            }
            FaultKind::Malformed(e) => {
                g.stats.malformed += 1;
                format!("malformed: {e}")
            }
            FaultKind::BadAttachment(e) => {
                g.stats.bad_attachment += 1;
                format!("bad attachment: {e}")
            }
        };
        g.stats.last_fault = Some(text);
    }

    /// Counts a decoded value that failed validation.
    pub fn reject(&self, reason: String) {
        let mut g = self.lock();
        g.stats.rejected += 1;
        g.stats.last_fault = Some(format!("rejected: {reason}"));
    }

    /// Re-evaluates staleness at `now`, counting a new stale event; returns whether stale.
    pub fn check(&self, now: Instant) -> bool {
        let mut g = self.lock();
        Self::check_locked(&mut g, now, self.deadline)
    }

    fn check_locked(g: &mut Inner<T>, now: Instant, deadline: Duration) -> bool {
        let stale = match g.recent.back() {
            None => true,
            Some((_, at)) => now.saturating_duration_since(*at) > deadline,
        };
        if stale && !g.stats.stale {
            g.stats.stale_events += 1;
            g.stale_since = Some(now);
        }
        if !stale {
            g.stale_since = None;
        }
        g.stats.stale = stale;
        stale
    }

    /// When the stream was found stale (`None` while fresh).
    pub fn stale_since(&self) -> Option<Instant> {
        self.lock().stale_since
    }

    /// How long since the last value (`None`: never received).
    pub fn age(&self, now: Instant) -> Option<Duration> {
        self.lock()
            .recent
            .back()
            .map(|(_, at)| now.saturating_duration_since(*at))
    }

    /// The latest value if it is within its deadline.
    pub fn fresh(&self, now: Instant) -> Option<T> {
        let mut g = self.lock();
        if Self::check_locked(&mut g, now, self.deadline) {
            return None;
        }
        g.recent.back().map(|(v, _)| v.clone())
    }

    /// The latest value, however old.
    pub fn latest(&self) -> Option<T> {
        self.lock().recent.back().map(|(v, _)| v.clone())
    }

    /// Number of values accepted so far.
    pub fn count(&self) -> u64 {
        self.lock().count
    }

    /// Waits until a value newer than the `after`-th has arrived (`after` = values already
    /// taken) and returns it with the new count, or `None` after `timeout`.
    pub fn wait_newer(&self, after: u64, timeout: Duration) -> Option<(T, u64)> {
        self.wait_after(after, timeout, |g| {
            g.recent.back().map(|(v, _)| (v.clone(), g.count))
        })
    }

    /// Waits until a value after the `after`-th has arrived (`after` = values already taken)
    /// and returns the first of them still held, with its count: every value in arrival
    /// order while the reader keeps within the history, else the oldest held (the ones
    /// before it are gone). `None` after `timeout`.
    pub fn wait_next(&self, after: u64, timeout: Duration) -> Option<(T, u64)> {
        self.wait_after(after, timeout, |g| {
            let oldest = g.count - g.recent.len() as u64;
            let index = after.max(oldest);
            g.recent
                .get((index - oldest) as usize)
                .map(|(v, _)| (v.clone(), index + 1))
        })
    }

    /// Waits until more than `after` values have arrived, then returns what `pick` takes.
    fn wait_after(
        &self,
        after: u64,
        timeout: Duration,
        pick: impl Fn(&Inner<T>) -> Option<(T, u64)>,
    ) -> Option<(T, u64)> {
        let end = Instant::now() + timeout;
        let mut g = self.lock();
        loop {
            if g.count > after
                && let Some(v) = pick(&g)
            {
                return Some(v);
            }
            let now = Instant::now();
            if now >= end {
                return None;
            }
            g = self
                .cond
                .wait_timeout(g, end - now)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    /// The counters, with staleness evaluated now.
    pub fn stats(&self) -> StreamStats {
        let now = Instant::now();
        let mut g = self.lock();
        Self::check_locked(&mut g, now, self.deadline);
        let mut s = g.stats.clone();
        s.age_ms = g
            .recent
            .back()
            .map(|(_, at)| now.saturating_duration_since(*at).as_secs_f64() * 1e3);
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attachment::Attachment;

    fn info(seq: Option<i64>, at: Instant) -> SampleInfo {
        SampleInfo {
            topic: "/t".into(),
            key: "0/t/x/y".into(),
            attachment: seq.map(|s| Attachment {
                sequence_number: s,
                source_timestamp_ns: 0,
                source_gid: [1; 16],
            }),
            received_at: at,
            received_unix_ns: 0,
        }
    }

    #[test]
    fn gaps_and_reordering_are_counted_per_publisher() {
        let s = Stream::new("/t", Duration::from_millis(50));
        let t = Instant::now();
        for seq in [1, 2, 5, 4, 6] {
            s.push(seq, &info(Some(seq), t));
        }
        let st = s.stats();
        assert_eq!(st.received, 5);
        assert_eq!(st.lost, 2);
        assert_eq!(st.out_of_order, 1);
        s.fault(&FaultKind::Malformed("x".into()));
        s.fault(&FaultKind::WrongType {
            ros_type: "a/msg/B".into(),
            type_hash: "h".into(),
        });
        s.reject("no valid pixel".into());
        let st = s.stats();
        assert_eq!((st.malformed, st.wrong_type, st.rejected), (1, 1, 1));
        assert_eq!(st.refused(), 3);
        assert_eq!(s.latest(), Some(6));
    }

    #[test]
    fn staleness_is_judged_against_the_deadline() {
        let s = Stream::new("/t", Duration::from_millis(50));
        let t0 = Instant::now();
        assert!(s.check(t0), "nothing received yet is stale");
        s.push(1.0, &info(None, t0));
        assert!(!s.check(t0 + Duration::from_millis(10)));
        assert_eq!(s.fresh(t0 + Duration::from_millis(10)), Some(1.0));
        assert!(s.check(t0 + Duration::from_millis(60)));
        assert_eq!(s.fresh(t0 + Duration::from_millis(60)), None);
        assert_eq!(s.latest(), Some(1.0));
        assert_eq!(s.stale_since(), Some(t0 + Duration::from_millis(60)));
        // Two stale periods: the initial one is not an event, the one after a value is.
        assert_eq!(s.stats().stale_events, 1);
    }

    #[test]
    fn an_ordered_reader_takes_every_value_the_history_holds() {
        let s = Stream::with_history("/t", Duration::from_secs(1), 3);
        let t = Instant::now();
        for v in 1..=2u32 {
            s.push(v, &info(None, t));
        }
        assert_eq!(s.wait_next(0, Duration::ZERO), Some((1, 1)));
        assert_eq!(s.wait_next(1, Duration::ZERO), Some((2, 2)));
        assert_eq!(s.wait_next(2, Duration::ZERO), None);
        for v in 3..=6u32 {
            s.push(v, &info(None, t));
        }
        // 3 is gone (history 3: 4, 5, 6): the reader resumes at the oldest held.
        assert_eq!(s.wait_next(2, Duration::ZERO), Some((4, 4)));
        assert_eq!(s.wait_next(4, Duration::ZERO), Some((5, 5)));
        assert_eq!(s.latest(), Some(6));
        assert_eq!(s.wait_newer(0, Duration::ZERO), Some((6, 6)));
    }

    #[test]
    fn waiting_returns_only_newer_values() {
        let s = std::sync::Arc::new(Stream::new("/t", Duration::from_secs(1)));
        assert!(s.wait_newer(0, Duration::from_millis(1)).is_none());
        let s2 = std::sync::Arc::clone(&s);
        let h = std::thread::spawn(move || s2.wait_newer(0, Duration::from_secs(5)));
        s.push(7u32, &info(None, Instant::now()));
        assert_eq!(h.join().unwrap(), Some((7, 1)));
        assert!(s.wait_newer(1, Duration::from_millis(1)).is_none());
    }
}
