//! Rate-limited reports of what strangers on the link do. Anyone who can
//! send UDP to an unsigned endpoint can claim any system id from any number
//! of source ports; each such claim, refused frame or route change must not
//! become a log line, a database row and a WebSocket message of its own.
//! Per kind and per [`WINDOW`], the first reports of distinct sources go out
//! as they happen; the rest are counted and summed up in one
//! [`LinkEvent::Suppressed`] when the window closes. Memory is bounded:
//! at most [`MAX_SOURCES`] sources are remembered per kind and window.

use std::collections::{HashMap, HashSet};
use std::time::{Duration, Instant};

use super::fleet::LinkEvent;

/// How long a window of reports lasts.
pub const WINDOW: Duration = Duration::from_secs(10);
/// Reports of one kind that go out in full per window.
pub const PER_WINDOW: usize = 5;
/// Sources remembered per kind and window (the count goes on beyond).
pub const MAX_SOURCES: usize = 1024;

#[derive(Default)]
struct Window {
    /// (system id, source) pairs reported in full this window.
    reported: HashSet<(u8, String)>,
    /// Reports not sent this window.
    suppressed: u64,
    /// Distinct sources of the suppressed reports (bounded).
    sources: HashSet<String>,
    sources_overflow: bool,
}

/// The limiter of one link.
pub struct Reports {
    started: Instant,
    kinds: HashMap<&'static str, Window>,
}

impl Reports {
    pub fn new(now: Instant) -> Self {
        Reports {
            started: now,
            kinds: HashMap::new(),
        }
    }

    /// Whether a report of `kind` about `system_id` from `source` goes out
    /// in full now; a repeat of one already reported this window does not,
    /// nor anything past [`PER_WINDOW`] (both are counted).
    pub fn admit(&mut self, kind: &'static str, system_id: u8, source: &str) -> bool {
        let w = self.kinds.entry(kind).or_default();
        let key = (system_id, source.to_string());
        if !w.reported.contains(&key) && w.reported.len() < PER_WINDOW {
            w.reported.insert(key);
            return true;
        }
        // a repeat, or one too many: held back and counted
        w.suppressed += 1;
        if w.sources.len() < MAX_SOURCES {
            w.sources.insert(key.1);
        } else if !w.sources.contains(&key.1) {
            w.sources_overflow = true;
        }
        false
    }

    /// Closes the window when it is over: one summary per kind that had
    /// suppressed reports. Call it often (the link's 100 ms timer).
    pub fn roll(&mut self, now: Instant) -> Vec<LinkEvent> {
        if now.saturating_duration_since(self.started) < WINDOW {
            return Vec::new();
        }
        let window_s = now.saturating_duration_since(self.started).as_secs_f64();
        self.started = now;
        let mut out: Vec<LinkEvent> = self
            .kinds
            .drain()
            .filter(|(_, w)| w.suppressed > 0)
            .map(|(kind, w)| LinkEvent::Suppressed {
                kind: kind.to_string(),
                count: w.suppressed,
                sources: w.sources.len(),
                sources_at_least: w.sources_overflow,
                window_s,
            })
            .collect();
        out.sort_by(|a, b| format!("{a:?}").cmp(&format!("{b:?}")));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flood_becomes_a_few_reports_and_one_summary() {
        let t0 = Instant::now();
        let mut r = Reports::new(t0);
        let mut full = 0;
        for port in 0..20_000u32 {
            if r.admit("sysid_conflict", 1, &format!("10.0.0.9:{port}")) {
                full += 1;
            }
        }
        assert_eq!(full, PER_WINDOW);
        // a repeat of one reported is not reported again in the window (counted)
        assert!(!r.admit("sysid_conflict", 1, "10.0.0.9:0"));
        // other kinds have their own quota
        assert!(r.admit("route_moved", 3, "10.0.0.9:1"));
        assert!(r.roll(t0 + Duration::from_secs(1)).is_empty());
        let s = r.roll(t0 + WINDOW);
        assert_eq!(s.len(), 1, "{s:?}");
        match &s[0] {
            LinkEvent::Suppressed {
                kind,
                count,
                sources,
                sources_at_least,
                ..
            } => {
                assert_eq!(kind, "sysid_conflict");
                assert_eq!(*count, 20_000 - PER_WINDOW as u64 + 1);
                assert_eq!(*sources, MAX_SOURCES);
                assert!(*sources_at_least);
            }
            e => panic!("{e:?}"),
        }
        // a new window reports again, and remembers nothing of the old one
        assert!(r.admit("sysid_conflict", 1, "10.0.0.9:0"));
        assert!(r.kinds.values().all(|w| w.sources.is_empty()));
    }
}
