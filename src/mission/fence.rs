//! The boats' own geofence for a mission: at a start, each boat's own
//! fence is read and kept, ours (the water's outline, its islands and
//! keep-outs) is uploaded, read back and enabled; at the end every boat
//! gets its own back as it was. What was kept is stored with the run, so
//! a restart does not lose it.

use serde::{Deserialize, Serialize};

use super::fleet::Fleet;
use super::spec::Resolved;
use crate::geo::{LatLon, LocalFrame};
use crate::link::fence::FenceItem;
use crate::link::own_fence::OwnFence;
use crate::planner::Vec2;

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

/// One boat: its own fence read, ours set (its own put back if setting
/// ours failed half-way).
async fn fence_one(
    fleet: &Fleet,
    resolved: &Resolved,
    items: Vec<FenceItem>,
    s: u8,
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
    let own = fleet
        .own_fence(s)
        .await
        .map_err(|e| format!("its own fence could not be read to be put back later: {e}"))?;
    if let Some(why) = circle_conflict(&own, &items, at) {
        return Err(why);
    }
    if let Err(e) = fleet.set_fence(s, items).await {
        if let Err(back) = fleet.restore_fence(s, own).await {
            tracing::warn!(sysid = s, error = %back, "own fence not put back");
        }
        return Err(e.to_string());
    }
    Ok(own)
}

/// Our fence on `sysids`, all at once. A boat outside the water is not
/// touched (an inclusion fence enabled around a boat outside it breaches
/// at once: ArduPilot would take its breach action at the start).
pub async fn set(fleet: &Fleet, resolved: &Resolved, sysids: &[u8]) -> Fenced {
    let Some(items) = items(resolved) else {
        return Fenced::default();
    };
    let count = items.len();
    let results = futures_util::future::join_all(sysids.iter().map(|&s| {
        let items = items.clone();
        async move { (s, fence_one(fleet, resolved, items, s).await) }
    }))
    .await;
    let mut out = Fenced {
        items: count,
        ..Fenced::default()
    };
    for (sysid, r) in results {
        match r {
            Ok(own) => out.kept.push(Kept { sysid, own }),
            Err(e) => out.refused.push((sysid, e)),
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

/// Every boat's own fence back, all at once (one try each: a boat not
/// heard keeps ours, and the log says so).
pub async fn restore(fleet: &Fleet, kept: &[Kept]) {
    futures_util::future::join_all(kept.iter().map(|k| async move {
        if let Err(e) = fleet.restore_fence(k.sysid, k.own.clone()).await {
            tracing::warn!(sysid = k.sysid, error = %e, "own fence not put back");
        }
    }))
    .await;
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
