//! The water of a polygon mission in its local frame: the outline, its
//! islands (holes) and keep-out zones (polygons and circles), checked and
//! combined with the `geo` crate — validity (holes inside the outline and
//! apart, rings simple), the boolean difference that takes the keep-out
//! zones out, containment and distances.

use ::geo::{
    BooleanOps, Buffer, Contains, Coord, Distance, Euclidean, LineString, MultiPolygon, Point,
    Polygon, Validation,
};
use serde::{Deserialize, Serialize};

use super::SpecError;
use crate::geo::LocalFrame;
use crate::planner::Vec2;

/// The default distance boats keep from the shore and keep-out zones, m.
pub const DEFAULT_SHORE_MARGIN_M: f64 = 3.0;

/// How far the boats' own fence lies beyond the shore, onto the land, m.
pub const FENCE_SLACK_M: f64 = 2.0;

/// A zone boats must keep out of, as uploaded (GeoJSON order `[lon, lat]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
pub enum KeepOut {
    /// A polygon (closed or open ring).
    Polygon { coordinates: Vec<[f64; 2]> },
    /// A circle about `center` (`[lon, lat]`).
    Circle { center: [f64; 2], radius_m: f64 },
}

/// A keep-out zone in the local frame.
#[derive(Clone, Debug, PartialEq)]
pub enum Zone {
    Polygon(Vec<Vec2>),
    Circle { centre: Vec2, radius: f64 },
}

/// The mission's water, local metres.
#[derive(Clone, Debug)]
pub struct WaterShape {
    pub outer: Vec<Vec2>,
    pub holes: Vec<Vec<Vec2>>,
    pub zones: Vec<Zone>,
    /// The outline less its holes and the keep-out zones.
    shape: MultiPolygon<f64>,
}

fn ring_of(pts: &[Vec2]) -> LineString<f64> {
    let mut cs: Vec<Coord<f64>> = pts.iter().map(|p| Coord { x: p.x, y: p.y }).collect();
    if let Some(&first) = cs.first() {
        cs.push(first);
    }
    LineString::new(cs)
}

fn pts_of(ls: &LineString<f64>) -> Vec<Vec2> {
    let mut v: Vec<Vec2> = ls.coords().map(|c| Vec2::new(c.x, c.y)).collect();
    if v.len() > 1 && v.first() == v.last() {
        v.pop();
    }
    v
}

impl WaterShape {
    /// The water of `outer` less `holes` and `zones`, refused when a ring
    /// is not simple, a hole is not inside the outline or holes overlap, or
    /// nothing is left. `field` names the rings' place in the upload.
    pub fn new(
        outer: Vec<Vec2>,
        holes: Vec<Vec<Vec2>>,
        zones: Vec<Zone>,
    ) -> Result<WaterShape, SpecError> {
        let poly = Polygon::new(ring_of(&outer), holes.iter().map(|h| ring_of(h)).collect());
        if let Some(e) = poly.validation_errors().into_iter().next() {
            return Err(SpecError::new(
                "area.holes",
                format!("the outline and its islands are not a valid polygon: {e}"),
            ));
        }
        let mut keep_out: Vec<Polygon<f64>> = Vec::new();
        for (k, z) in zones.iter().enumerate() {
            match z {
                Zone::Polygon(r) => {
                    let p = Polygon::new(ring_of(r), vec![]);
                    if let Some(e) = p.validation_errors().into_iter().next() {
                        return Err(SpecError::new(
                            format!("area.keep_out[{k}]"),
                            format!("not a valid polygon: {e}"),
                        ));
                    }
                    keep_out.push(p);
                }
                Zone::Circle { centre, radius } => {
                    let c: MultiPolygon<f64> = Point::new(centre.x, centre.y).buffer(*radius);
                    keep_out.extend(c.0);
                }
            }
        }
        let mut shape = MultiPolygon::new(vec![poly]);
        for k in &keep_out {
            shape = shape.difference(k);
        }
        Ok(WaterShape {
            outer,
            holes,
            zones,
            shape,
        })
    }

    /// The water's area, m².
    pub fn area_m2(&self) -> f64 {
        use ::geo::Area as _;
        self.shape.unsigned_area()
    }

    /// Whether `p` is on the water (not on land, an island or in a keep-out zone).
    pub fn contains(&self, p: Vec2) -> bool {
        self.shape.contains(&Point::new(p.x, p.y))
    }

    /// How far `p` is from the water (0 on it), m.
    pub fn distance(&self, p: Vec2) -> f64 {
        if self.contains(p) {
            return 0.0;
        }
        Euclidean.distance(&self.shape, &Point::new(p.x, p.y))
    }

    /// The point of the water's edge (shore, island or keep-out) nearest `p`.
    pub fn nearest_edge(&self, p: Vec2) -> Vec2 {
        let mut best = (f64::INFINITY, p);
        for ring in self.rings() {
            let q = super::nearest_on_ring(&ring, p);
            let d = (q - p).norm();
            if d < best.0 {
                best = (d, q);
            }
        }
        best.1
    }

    /// Every ring of the water (outlines and holes, even-odd), for the grid.
    pub fn rings(&self) -> Vec<Vec<Vec2>> {
        self.shape
            .0
            .iter()
            .flat_map(|p| std::iter::once(p.exterior()).chain(p.interiors()))
            .map(pts_of)
            .filter(|r| r.len() >= 3)
            .collect()
    }

    /// The edge of navigable water — the water shrunk by `margin` — as
    /// closed `[lon, lat]` rings (outlines and holes).
    pub fn navigable_outlines(&self, margin: f64, frame: &LocalFrame) -> Vec<Vec<[f64; 2]>> {
        let inner: MultiPolygon<f64> = if margin > 0.0 {
            self.shape.buffer(-margin)
        } else {
            self.shape.clone()
        };
        inner
            .0
            .iter()
            .flat_map(|p| std::iter::once(p.exterior()).chain(p.interiors()))
            .map(|ls| {
                ls.coords()
                    .map(|c| {
                        let g = frame.to_global(c.x, c.y);
                        [g.lon, g.lat]
                    })
                    .collect()
            })
            .collect()
    }

    /// The water as an autopilot fence: the outline to stay in, each
    /// island and keep-out polygon to stay out of, keep-out circles as
    /// exclusion circles — each moved [`FENCE_SLACK_M`] onto the land side
    /// (a fence on the shoreline itself would fire on GNSS noise and on a
    /// boat turning in the shore band; the planner keeps boats off the
    /// shore, the fence is for when the ground station or the link is
    /// gone), vertices thinned to within 0.3 m. An island or zone too small
    /// to keep after shrinking is left out of the fence only.
    pub fn fence(&self, frame: &LocalFrame) -> Vec<crate::link::fence::FenceItem> {
        use crate::link::fence::FenceItem;
        use ::geo::{Area, Simplify};
        let global = |ls: &LineString<f64>| -> Vec<crate::geo::LatLon> {
            pts_of(&ls.simplify(0.3))
                .iter()
                .map(|p| frame.to_global(p.x, p.y))
                .collect()
        };
        let grown = |ring: &[Vec2], by: f64| -> Option<LineString<f64>> {
            let mp: MultiPolygon<f64> = Polygon::new(ring_of(ring), vec![]).buffer(by);
            mp.0.into_iter()
                .max_by(|a, b| a.unsigned_area().total_cmp(&b.unsigned_area()))
                .map(|p| p.exterior().clone())
                .filter(|e| e.0.len() >= 4)
        };
        let mut out = Vec::new();
        if let Some(e) = grown(&self.outer, FENCE_SLACK_M) {
            out.push(FenceItem::Inclusion {
                vertices: global(&e),
            });
        }
        let polys = self
            .holes
            .iter()
            .chain(self.zones.iter().filter_map(|z| match z {
                Zone::Polygon(r) => Some(r),
                Zone::Circle { .. } => None,
            }));
        for r in polys {
            if let Some(e) = grown(r, -FENCE_SLACK_M) {
                out.push(FenceItem::Exclusion {
                    vertices: global(&e),
                });
            }
        }
        for z in &self.zones {
            if let Zone::Circle { centre, radius } = z
                && *radius > FENCE_SLACK_M + 0.5
            {
                out.push(FenceItem::ExclusionCircle {
                    center: frame.to_global(centre.x, centre.y),
                    radius_m: radius - FENCE_SLACK_M,
                });
            }
        }
        out
    }

    /// The islands and keep-out polygons and circles as `[lon, lat]` rings
    /// (closed), for viewers: what the boats must stay out of.
    pub fn keep_out_outlines(&self, frame: &LocalFrame) -> Vec<Vec<[f64; 2]>> {
        let to = |p: &Vec2| {
            let g = frame.to_global(p.x, p.y);
            [g.lon, g.lat]
        };
        let close = |mut r: Vec<[f64; 2]>| {
            if let Some(&f) = r.first() {
                r.push(f);
            }
            r
        };
        let mut out: Vec<Vec<[f64; 2]>> = self
            .holes
            .iter()
            .map(|h| close(h.iter().map(to).collect()))
            .collect();
        for z in &self.zones {
            let pts: Vec<Vec2> = match z {
                Zone::Polygon(r) => r.clone(),
                Zone::Circle { centre, radius } => (0..48)
                    .map(|k| {
                        let a = k as f64 * std::f64::consts::TAU / 48.0;
                        centre + Vec2::new(a.cos(), a.sin()) * *radius
                    })
                    .collect(),
            };
            out.push(close(pts.iter().map(to).collect()));
        }
        out
    }
}

/// The water of a resolved mission: what the boats keep from its edges.
impl super::Resolved {
    /// The islands and keep-out zones as closed `[lon, lat]` rings.
    pub fn keep_out_outlines(&self) -> Vec<Vec<[f64; 2]>> {
        self.water
            .as_ref()
            .map(|w| w.keep_out_outlines(&self.frame))
            .unwrap_or_default()
    }

    /// The edge of navigable water (the water shrunk by the shore margin)
    /// as closed `[lon, lat]` rings.
    pub fn navigable_outlines(&self) -> Vec<Vec<[f64; 2]>> {
        self.water
            .as_ref()
            .map(|w| w.navigable_outlines(self.navigable_margin(), &self.frame))
            .unwrap_or_default()
    }

    pub fn shore_margin(&self) -> f64 {
        self.spec.shore_margin.unwrap_or(DEFAULT_SHORE_MARGIN_M)
    }

    /// How far from the shore the boats' targets and paths keep, m: the
    /// shore margin, widened by what the safety filter adds to its own
    /// keep for the accuracy the swath is planned for (`shore_k` of its
    /// σ), so that the band between the two, the room to turn, stays as
    /// wide as the operator set it. Water nearer the shore is seen only as
    /// far as a boat's claims reach (claims shrink with the error too).
    pub fn navigable_margin(&self) -> f64 {
        self.navigable_margin_with(&self.cfg)
    }

    /// [`Self::navigable_margin`] were the mission planned with `cfg`.
    pub fn navigable_margin_with(&self, cfg: &crate::planner::PlannerConfig) -> f64 {
        self.shore_margin() + cfg.shore_k * cfg.plan_accuracy_m.max(0.0)
    }

    /// [`water_left`] for this mission planned over `area` (its
    /// [`Self::area`]; nothing to check on a rectangle or without position
    /// error).
    pub fn check_water_left(&self, area: &crate::planner::grid::Area) -> Result<(), String> {
        check_water_left(area, self.cfg.plan_accuracy_m, self.navigable_margin())
    }
}

/// Less of the water than this that the boats can monitor, and a start is
/// refused.
pub const MIN_CLAIMABLE_SHARE: f64 = 0.5;

/// Whether the water `map` (planned for position error `accuracy_m` with
/// targets `margin_m` from the shore) leaves the boats enough to do: some
/// navigable water, and at least [`MIN_CLAIMABLE_SHARE`] of the water in
/// reach of a claim from it. A mission that would leave most of its water
/// unmonitored, or hold its boats where none may go, is refused by name.
pub fn water_left(
    map: &crate::planner::grid::WaterMap,
    accuracy_m: f64,
    margin_m: f64,
) -> Result<(), String> {
    let water = map.water_cells();
    if water == 0 {
        return Ok(());
    }
    let why = |what: String| {
        Err(format!(
            "the boats' position error (σ {accuracy_m:.1} m) leaves {what}: their targets keep \
             {margin_m:.1} m from the shore (the shore margin and the error) and their claims \
             shrink with it; use better receivers (RTK or SBAS) or wider water"
        ))
    };
    if map.navigable_cells() == 0 {
        return why("no navigable water".into());
    }
    let share = 1.0 - map.unreachable_cells() as f64 / water as f64;
    if share < MIN_CLAIMABLE_SHARE {
        return why(format!(
            "only {:.0} % of the water in reach (at least {:.0} % needed)",
            share * 100.0,
            MIN_CLAIMABLE_SHARE * 100.0
        ));
    }
    Ok(())
}

/// [`water_left`] of `area` when it has a shore and the plan allows for
/// position error (`accuracy_m` > 0).
pub fn check_water_left(
    area: &crate::planner::grid::Area,
    accuracy_m: f64,
    margin_m: f64,
) -> Result<(), String> {
    match area.water_map() {
        Some(w) if accuracy_m > 0.0 => water_left(w, accuracy_m, margin_m),
        _ => Ok(()),
    }
}
