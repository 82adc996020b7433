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

/// A boat's STATUSTEXTs that go out as events per [`WINDOW`]: distinct
/// texts (ArduPilot repeats itself: "PreArm: …" every 30 s, a failing
/// sensor every loop). A companion computer behind mavlink-router sent
/// 1 900 a second: each was a database row and a WebSocket message, and
/// the control loop ran 20× late.
pub const TEXTS_PER_BOAT: usize = 10;

/// The STATUSTEXT limiter of one link: per boat and window, each text once
/// and at most [`TEXTS_PER_BOAT`] of them; the rest counted and summed up
/// in one [`LinkEvent::Suppressed`] (`kind` "statustext", `sources` the
/// boats) when the window closes.
#[derive(Default)]
pub struct Texts {
    started: Option<Instant>,
    boats: HashMap<u8, (HashSet<String>, u64)>,
}

impl Texts {
    /// Whether boat `sysid`'s `text` goes out as an event now.
    pub fn admit(&mut self, sysid: u8, text: &str, now: Instant) -> bool {
        self.started.get_or_insert(now);
        let (seen, held) = self.boats.entry(sysid).or_default();
        if !seen.contains(text) && seen.len() < TEXTS_PER_BOAT {
            seen.insert(text.to_string());
            return true;
        }
        *held += 1;
        false
    }

    /// Closes the window when it is over: the summary of what was held.
    pub fn roll(&mut self, now: Instant) -> Option<LinkEvent> {
        let started = self.started?;
        let window = now.saturating_duration_since(started);
        if window < WINDOW {
            return None;
        }
        let (count, boats) = self
            .boats
            .values()
            .filter(|(_, held)| *held > 0)
            .fold((0, 0), |(c, b), (_, held)| (c + held, b + 1));
        *self = Texts::default();
        (count > 0).then(|| LinkEvent::Suppressed {
            kind: "statustext".into(),
            count,
            sources: boats,
            sources_at_least: false,
            window_s: window.as_secs_f64(),
        })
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

    #[test]
    fn a_boats_text_flood_is_each_text_once_and_a_summary() {
        let t0 = Instant::now();
        let mut t = Texts::default();
        let mut out = 0;
        for k in 0..1900 {
            if t.admit(3, "Bad AHRS", t0) {
                out += 1;
            }
            if t.admit(3, &format!("EKF lane {}", k % 50), t0) {
                out += 1;
            }
        }
        assert_eq!(out, TEXTS_PER_BOAT);
        // another boat has its own share
        assert!(t.admit(4, "Bad AHRS", t0));
        assert!(t.roll(t0 + Duration::from_secs(1)).is_none());
        match t.roll(t0 + WINDOW) {
            Some(LinkEvent::Suppressed {
                kind,
                count,
                sources,
                ..
            }) => {
                assert_eq!(kind, "statustext");
                assert_eq!(count, 2 * 1900 - TEXTS_PER_BOAT as u64);
                assert_eq!(sources, 1);
            }
            e => panic!("{e:?}"),
        }
        // a new window: the text goes out again
        assert!(t.admit(3, "Bad AHRS", t0 + WINDOW));
    }
}
