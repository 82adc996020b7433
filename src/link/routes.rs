//! Where each system id is heard from, and the policy when a second
//! source claims one: pure, over a table the link keeps under its lock.
//!
//! A frame from the route's own endpoint and address refreshes it. From
//! anywhere else, while the route is alive (heard within the link
//! timeout), it is a conflict and the frame is dropped — two boats with
//! one id must not steer each other's missions. A route silent for longer
//! gives way: the boat moved (a new DHCP lease, another radio), and the
//! operator is told.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

/// Where a system id is heard from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Route {
    pub endpoint: usize,
    pub addr: Option<SocketAddr>,
    pub last_heard: Instant,
}

/// What a frame's source means for its system id's route.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Heard {
    /// Its known route (refreshed).
    Known,
    /// The first frame of this id.
    New,
    /// A live route elsewhere: the frame is not the boat's.
    Conflict { known: Route },
    /// The route was silent; it now leads here.
    Moved { from: Route },
}

impl Heard {
    /// Whether the frame is accepted.
    pub fn accepted(&self) -> bool {
        !matches!(self, Heard::Conflict { .. })
    }
}

/// Applies the policy to `routes` for a frame of `sysid` from `endpoint`
/// / `from` at `now`.
pub fn hear(
    routes: &mut HashMap<u8, Route>,
    sysid: u8,
    endpoint: usize,
    from: Option<SocketAddr>,
    now: Instant,
    timeout: Duration,
) -> Heard {
    let here = Route {
        endpoint,
        addr: from,
        last_heard: now,
    };
    match routes.get_mut(&sysid) {
        Some(r) if r.endpoint == endpoint && r.addr == from => {
            r.last_heard = now;
            Heard::Known
        }
        Some(r) if now.saturating_duration_since(r.last_heard) < timeout => {
            Heard::Conflict { known: *r }
        }
        Some(r) => {
            let from = *r;
            *r = here;
            Heard::Moved { from }
        }
        None => {
            routes.insert(sysid, here);
            Heard::New
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_live_route_is_kept_and_a_silent_one_gives_way() {
        let t0 = Instant::now();
        let timeout = Duration::from_millis(3500);
        let a: SocketAddr = "10.0.0.5:14550".parse().unwrap();
        let b: SocketAddr = "10.0.0.9:14550".parse().unwrap();
        let mut routes = HashMap::new();
        assert_eq!(hear(&mut routes, 3, 0, Some(a), t0, timeout), Heard::New);
        let t1 = t0 + Duration::from_secs(1);
        assert_eq!(hear(&mut routes, 3, 0, Some(a), t1, timeout), Heard::Known);
        // a second source while the first is alive: refused, the route stays
        let t2 = t1 + Duration::from_secs(3);
        let h = hear(&mut routes, 3, 0, Some(b), t2, timeout);
        assert!(!h.accepted(), "{h:?}");
        assert_eq!(routes[&3].addr, Some(a));
        // the same address on another endpoint is another source too
        assert!(!hear(&mut routes, 3, 1, Some(a), t2, timeout).accepted());
        // silent for the timeout: the new source takes the id over
        let t3 = t1 + timeout;
        match hear(&mut routes, 3, 0, Some(b), t3, timeout) {
            Heard::Moved { from } => assert_eq!(from.addr, Some(a)),
            other => panic!("{other:?}"),
        }
        assert_eq!(routes[&3].addr, Some(b));
        assert_eq!(routes[&3].last_heard, t3);
    }
}
