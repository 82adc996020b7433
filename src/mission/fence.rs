//! The boats' own geofence for a mission: at a start, each boat's own
//! fence is read and kept, ours (the water's outline, its islands and
//! keep-outs) is uploaded, read back and enabled; at the end every boat
//! gets its own back as it was. What was kept is stored with the run, so
//! a restart does not lose it.

use std::sync::Mutex;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::fleet::Fleet;
use super::spec::Resolved;
use crate::geo::{LatLon, LocalFrame};
use crate::link::fence::FenceItem;
use crate::link::own_fence::OwnFence;
use crate::planner::Vec2;

/// The longest a fence exchange with one boat may take for each of its
/// elements, s: three tries of a one-second acknowledgement, for the
/// transfer and for its read-back.
const PER_ITEM_S: f64 = 2.0 * 3.0 * 1.0;
/// Every fence exchange gets at least this long, s …
const MIN_EXCHANGE_S: f64 = 10.0;
/// … and never longer than this, s, whatever the boat does (a vehicle that
/// asks for item 0 again after every item would keep a transfer going
/// for ever; I4).
pub const MAX_EXCHANGE_S: f64 = 45.0;

/// How long a start waits for a boat that refused our fence to have its
/// own back, s (what is not back by then is an open obligation).
const RESTORE_AT_ONCE_S: f64 = 8.0;

/// The deadline of one fence exchange (read, set or restore) of `items`
/// elements.
pub fn deadline(items: usize) -> Duration {
    Duration::from_secs_f64((MIN_EXCHANGE_S + items as f64 * PER_ITEM_S).min(MAX_EXCHANGE_S))
}

/// `f`, or a timeout error naming the boat and the exchange.
async fn bounded<T>(
    s: u8,
    what: &str,
    items: usize,
    f: impl Future<Output = Result<T, crate::link::CommandError>>,
) -> Result<T, String> {
    let d = deadline(items);
    match tokio::time::timeout(d, f).await {
        Ok(r) => r.map_err(|e| e.to_string()),
        Err(_) => {
            tracing::warn!(
                sysid = s,
                what,
                deadline_s = d.as_secs_f64(),
                "fence exchange cut off at its deadline"
            );
            Err(format!(
                "fence {what} with vehicle {s}: not done within {:.0} s, cut off",
                d.as_secs_f64()
            ))
        }
    }
}

fn count(items: &[FenceItem]) -> usize {
    items.iter().map(FenceItem::items).sum()
}

/// One boat's fence as it was before the mission set ours.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Kept {
    pub sysid: u8,
    pub own: OwnFence,
}

/// What a start did with the fence.
#[derive(Debug, Default)]
pub struct Fenced {
    /// The boats that have ours, with what they had.
    pub kept: Vec<Kept>,
    /// Our fence's elements.
    pub items: usize,
    /// The boats that do not have it, and why.
    pub refused: Vec<(u8, String)>,
}

impl Fenced {
    pub fn vessels(&self) -> Vec<u8> {
        self.kept.iter().map(|k| k.sysid).collect()
    }
}

/// Whether a boat that does not take the fence fails the start.
pub fn required(resolved: &Resolved) -> bool {
    resolved.spec.fence == Some(true)
}

/// The fence for a mission's boats (None: none is set), see
/// [`super::spec::MissionSpec::fence`]: a polygon area's water unless the
/// mission says `false`; a rectangle only when it says `true`.
pub fn items(resolved: &Resolved) -> Option<Vec<FenceItem>> {
    match (resolved.spec.fence, &resolved.water) {
        (Some(false), _) | (None, None) => None,
        (Some(true) | None, Some(w)) => Some(w.fence(&resolved.frame)),
        (Some(true), None) => Some(vec![FenceItem::Inclusion {
            vertices: resolved
                .outline()
                .iter()
                .take(4)
                .map(|c| LatLon::new(c[1], c[0]))
                .collect(),
        }]),
    }
}

/// How far the fence reaches from `from`, m (its inclusion vertices and
/// circles' far edges).
fn reach(items: &[FenceItem], from: LatLon) -> f64 {
    let f = LocalFrame::new(from);
    let d = |p: LatLon| {
        let (e, n) = f.to_local(p);
        e.hypot(n)
    };
    items
        .iter()
        .map(|it| match it {
            FenceItem::Inclusion { vertices } => vertices.iter().map(|p| d(*p)).fold(0.0, f64::max),
            FenceItem::InclusionCircle { center, radius_m } => d(*center) + radius_m,
            _ => 0.0,
        })
        .fold(0.0, f64::max)
}

/// Why our fence must not go on a boat with `own`, found at `at`: the
/// circle about home it would enforce once enabled does not hold the area.
fn circle_conflict(own: &OwnFence, items: &[FenceItem], at: LatLon) -> Option<String> {
    let r = own.circle_m.filter(|_| !own.enabled)?;
    let reach = reach(items, at);
    (reach > r).then(|| {
        format!(
            "enabling its fence would also enable its circle fence (FENCE_RADIUS {r:.0} m) and the area reaches {reach:.0} m from where the boat is; raise FENCE_RADIUS or clear the circle bit of FENCE_TYPE"
        )
    })
}

/// One boat's own fence, to be put back later: what is owed to it from an
/// earlier run (its fence now may be ours), else read from it.
async fn own_of(
    fleet: &Fleet,
    resolved: &Resolved,
    items: &[FenceItem],
    s: u8,
    owed: Option<&OwnFence>,
) -> Result<OwnFence, String> {
    let at = fleet
        .view(s)
        .and_then(|v| v.position)
        .filter(|p| {
            let (e, n) = resolved.frame.to_local(*p);
            resolved.on_water(Vec2::new(e, n))
        })
        .ok_or_else(|| {
            "outside the water: an inclusion fence would breach at once; bring it into the water first".to_string()
        })?;
    let own = match owed {
        Some(o) => o.clone(),
        None => bounded(
            s,
            "read",
            crate::link::fence::MAX_FENCE_ITEMS,
            fleet.own_fence(s),
        )
        .await
        .map_err(|e| format!("its own fence could not be read to be put back later: {e}"))?,
    };
    if let Some(why) = circle_conflict(&own, items, at) {
        return Err(why);
    }
    Ok(own)
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Puts one boat's own fence back, within its deadline.
pub async fn restore_one(fleet: &Fleet, s: u8, own: OwnFence) -> Result<(), String> {
    let n = count(&own.items);
    bounded(s, "restore", n, fleet.restore_fence(s, own)).await
}

/// The first half of setting our fence: every boat's own fence, all at
/// once (from `owed` where an earlier run still owes it), so that it can
/// be written down as owed before ours is sent. None: the mission sets no
/// fence. A boat outside the water is refused (an inclusion fence enabled
/// around a boat outside it breaches at once: ArduPilot would take its
/// breach action at the start).
pub async fn read_own(
    fleet: &Fleet,
    resolved: &Resolved,
    sysids: &[u8],
    owed: &[Kept],
) -> Option<(Vec<Kept>, Fenced)> {
    let items = items(resolved)?;
    let results = futures_util::future::join_all(sysids.iter().map(|&s| {
        let items = &items;
        let owed = owed.iter().find(|k| k.sysid == s).map(|k| &k.own);
        async move { (s, own_of(fleet, resolved, items, s, owed).await) }
    }))
    .await;
    let mut kept = Vec::new();
    let mut out = Fenced {
        items: items.len(),
        ..Fenced::default()
    };
    for (sysid, r) in results {
        match r {
            Ok(own) => kept.push(Kept { sysid, own }),
            Err(e) => out.refused.push((sysid, e)),
        }
    }
    Some((kept, out))
}

/// The second half: ours on every boat of `kept` (whose own fence is
/// owed), all at once. A boat that does not take it gets its own back at
/// once; `touched` keeps the boats whose own is not back (ours or part of
/// it may be on them).
pub async fn put_ours(
    fleet: &Fleet,
    resolved: &Resolved,
    kept: Vec<Kept>,
    mut out: Fenced,
    touched: &Mutex<Vec<Kept>>,
) -> Fenced {
    let Some(items) = items(resolved) else {
        return out;
    };
    lock(touched).extend(kept.iter().cloned());
    let n = count(&items);
    let results = futures_util::future::join_all(kept.into_iter().map(|k| {
        let items = items.clone();
        async move {
            let r = bounded(k.sysid, "upload", n, fleet.set_fence(k.sysid, items)).await;
            if let Err(e) = &r {
                // briefly: what is not back is owed, and the keeper goes on
                let back = restore_one(fleet, k.sysid, k.own.clone());
                let back = tokio::time::timeout(Duration::from_secs_f64(RESTORE_AT_ONCE_S), back);
                let back = back.await.unwrap_or_else(|_| {
                    Err(format!("not put back within {RESTORE_AT_ONCE_S} s"))
                });
                match back {
                    Ok(()) => lock(touched).retain(|t| t.sysid != k.sysid),
                    Err(back) => {
                        tracing::warn!(sysid = k.sysid, error = %back, set = %e, "own fence not put back")
                    }
                }
            }
            (k, r)
        }
    }))
    .await;
    for (k, r) in results {
        match r {
            Ok(()) => out.kept.push(k),
            Err(e) => out.refused.push((k.sysid, e)),
        }
    }
    out
}

/// Why boats did not take the fence, for a refused start.
pub fn refusals(refused: &[(u8, String)]) -> String {
    let each: Vec<String> = refused
        .iter()
        .map(|(s, e)| format!("vessel {s}: {e}"))
        .collect();
    format!(
        "the fence was not set ({}); every boat was put back as it was (or start with \"fence\": false, or leave it out to go without the fence on boats that do not take it)",
        each.join("; ")
    )
}

/// Every boat's own fence back, all at once, each within its deadline.
/// Returns the boats whose own fence is not back, and why.
pub async fn restore(fleet: &Fleet, kept: &[Kept]) -> Vec<(u8, String)> {
    let results = futures_util::future::join_all(
        kept.iter()
            .map(|k| async move { (k.sysid, restore_one(fleet, k.sysid, k.own.clone()).await) }),
    )
    .await;
    results
        .into_iter()
        .filter_map(|(s, r)| {
            r.err()
                .inspect(|e| tracing::warn!(sysid = s, error = %e, "own fence not put back"))
                .map(|e| (s, e))
        })
        .collect()
}

/// The kept fences as stored with a run.
pub fn to_json(kept: &[Kept]) -> String {
    serde_json::to_string(kept).unwrap_or_else(|_| "[]".to_string())
}

/// The kept fences of a stored run (none when it stored none).
pub fn from_json(stored: Option<&str>) -> Vec<Kept> {
    let Some(s) = stored else {
        return Vec::new();
    };
    serde_json::from_str(s).unwrap_or_else(|e| {
        tracing::error!(error = %e, "a run's kept fences do not read: none will be put back");
        Vec::new()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_circle_fence_the_area_outreaches_is_not_enabled_with_ours() {
        let at = LatLon::new(47.0, 8.0);
        let f = LocalFrame::new(at);
        let lake = vec![FenceItem::Inclusion {
            vertices: [(-50.0, -50.0), (400.0, -50.0), (400.0, 60.0)]
                .iter()
                .map(|&(e, n)| f.to_global(e, n))
                .collect(),
        }];
        let own = OwnFence {
            circle_m: Some(300.0),
            ..OwnFence::default()
        };
        let why = circle_conflict(&own, &lake, at).expect("a 300 m circle, a lake 404 m away");
        assert!(why.contains("FENCE_RADIUS 300 m"), "{why}");
        assert!(why.contains("404 m"), "{why}");
        // already enabled: the boat runs under that circle anyway
        let enabled = OwnFence {
            enabled: true,
            ..own.clone()
        };
        assert_eq!(circle_conflict(&enabled, &lake, at), None);
        let wide = OwnFence {
            circle_m: Some(500.0),
            ..own
        };
        assert_eq!(circle_conflict(&wide, &lake, at), None);
        assert_eq!(circle_conflict(&OwnFence::default(), &lake, at), None);
    }

    #[test]
    fn kept_fences_survive_the_store() {
        let kept = vec![Kept {
            sysid: 3,
            own: OwnFence {
                items: vec![FenceItem::ExclusionCircle {
                    center: LatLon::new(47.0, 8.0),
                    radius_m: 12.5,
                }],
                enabled: true,
                circle_m: Some(300.0),
            },
        }];
        assert_eq!(from_json(Some(&to_json(&kept))), kept);
        assert_eq!(from_json(None), Vec::new());
        assert_eq!(from_json(Some("not json")), Vec::new());
    }
}
