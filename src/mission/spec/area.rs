//! The checks of a mission's area: positions, a polygon's ring (clean,
//! simple, not degenerate, within reach of its origin) and its frame.

use super::water::{KeepOut, WaterShape, Zone};
use super::{MAX_EXTENT_M, MAX_GROWTH_RATE, MAX_LAT_DEG, MissionSpec, Resolved, SpecError};
use crate::geo::{LatLon, LocalFrame};
use crate::planner::grid::{polygon_area, self_intersection};
use crate::planner::{Extent, PlannerConfig, Vec2};

pub(super) fn check_latlon(field: &str, p: LatLon) -> Result<(), SpecError> {
    if !p.is_valid() {
        return Err(SpecError::new(
            field,
            format!("({}, {}) is not a position", p.lat, p.lon),
        ));
    }
    if p.lat.abs() > MAX_LAT_DEG {
        return Err(SpecError::new(
            field,
            format!(
                "latitude {} is beyond ±{MAX_LAT_DEG}°, where a local frame degenerates",
                p.lat
            ),
        ));
    }
    Ok(())
}

/// `[lon, lat]` pairs → positions, without the closing vertex or repeats.
fn clean_ring(field: &str, coords: &[[f64; 2]]) -> Result<Vec<LatLon>, SpecError> {
    let mut pts: Vec<LatLon> = Vec::with_capacity(coords.len());
    for (k, c) in coords.iter().enumerate() {
        let p = LatLon::new(c[1], c[0]);
        if !p.is_valid() || p.lat.abs() > MAX_LAT_DEG {
            // metres from a projected export (UTM, a national grid) are the
            // usual cause; say so rather than only "out of range"
            let hint = if c[0].abs() > 360.0 || c[1].abs() > 360.0 {
                "; these look like projected metres: export the area in WGS 84 longitude/latitude (EPSG:4326)"
            } else {
                ""
            };
            return Err(SpecError::new(
                field,
                format!(
                    "vertex {k} [{}, {}] is not a [lon, lat] position within ±{MAX_LAT_DEG}° latitude{hint}",
                    c[0], c[1]
                ),
            ));
        }
        if pts.last() != Some(&p) {
            pts.push(p);
        }
    }
    if pts.len() > 1 && pts.first() == pts.last() {
        pts.pop();
    }
    if pts.len() < 3 {
        return Err(SpecError::new(
            field,
            "a polygon needs at least 3 distinct vertices",
        ));
    }
    if pts.len() > 10_000 {
        return Err(SpecError::new(field, "more than 10000 vertices"));
    }
    Ok(pts)
}

/// A polygon's growth: initial scale in (0, 1], rate in [0, max] per second.
pub(super) fn check_growth(initial_scale: f64, growth_rate: f64) -> Result<(), SpecError> {
    if !(initial_scale.is_finite() && initial_scale > 0.0 && initial_scale <= 1.0) {
        return Err(SpecError::new(
            "area.initial_scale",
            format!("{initial_scale} must be in (0, 1]"),
        ));
    }
    if !(growth_rate.is_finite() && (0.0..=MAX_GROWTH_RATE).contains(&growth_rate)) {
        return Err(SpecError::new(
            "area.growth_rate",
            format!("{growth_rate} must be in [0, {MAX_GROWTH_RATE}] per second"),
        ));
    }
    Ok(())
}

/// The polygon's local frame (its origin, or the vertices' centroid) and
/// its ring in it, checked: simple, not degenerate, within reach.
pub(super) fn polygon_frame(
    origin: Option<LatLon>,
    coordinates: &[[f64; 2]],
    cfg: &PlannerConfig,
) -> Result<(LocalFrame, Vec<Vec2>), SpecError> {
    let pts = clean_ring("area.coordinates", coordinates)?;
    let origin = match origin {
        Some(o) => {
            check_latlon("origin", o)?;
            o
        }
        None => {
            // centroid of the vertices is close enough for a frame origin
            let n = pts.len() as f64;
            LatLon::new(
                pts.iter().map(|p| p.lat).sum::<f64>() / n,
                pts.iter().map(|p| p.lon).sum::<f64>() / n,
            )
        }
    };
    let frame = LocalFrame::new(origin);
    let ring: Vec<Vec2> = pts
        .iter()
        .map(|p| {
            let (e, n) = frame.to_local(*p);
            Vec2::new(e, n)
        })
        .collect();
    if let Some((i, j)) = self_intersection(&ring) {
        return Err(SpecError::new(
            "area.coordinates",
            format!("the polygon intersects itself (edges {i} and {j} cross)"),
        ));
    }
    let a = polygon_area(&ring).abs();
    if a < cfg.cell * cfg.cell * 4.0 {
        return Err(SpecError::new(
            "area.coordinates",
            format!("degenerate polygon: {a:.2} m²"),
        ));
    }
    if let Some(far) = ring
        .iter()
        .find(|p| p.x.abs() > MAX_EXTENT_M || p.y.abs() > MAX_EXTENT_M)
    {
        return Err(SpecError::new(
            "origin",
            format!(
                "the polygon reaches {:.0} m from the origin; it must be within {MAX_EXTENT_M} m",
                far.x.abs().max(far.y.abs())
            ),
        ));
    }
    Ok((frame, ring))
}

/// The ring's bounding box as an extent, at most [`MAX_EXTENT_M`] across.
pub(super) fn bounding_extent(ring: &[Vec2]) -> Result<Extent, SpecError> {
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for p in ring {
        x0 = x0.min(p.x);
        y0 = y0.min(p.y);
        x1 = x1.max(p.x);
        y1 = y1.max(p.y);
    }
    if x1 - x0 > MAX_EXTENT_M || y1 - y0 > MAX_EXTENT_M {
        return Err(SpecError::new(
            "area.coordinates",
            format!(
                "{:.0}×{:.0} m is larger than {MAX_EXTENT_M} m across",
                x1 - x0,
                y1 - y0
            ),
        ));
    }
    Ok(Extent {
        w: x1 - x0,
        h: y1 - y0,
    })
}

/// A ring of `[lon, lat]` positions in `frame`, checked as the outline is
/// (clean, simple, within reach); `field` names it in errors.
pub(super) fn local_ring(
    frame: &LocalFrame,
    field: &str,
    coordinates: &[[f64; 2]],
) -> Result<Vec<Vec2>, SpecError> {
    let ring: Vec<Vec2> = clean_ring(field, coordinates)?
        .iter()
        .map(|p| {
            let (e, n) = frame.to_local(*p);
            Vec2::new(e, n)
        })
        .collect();
    if let Some((i, j)) = self_intersection(&ring) {
        return Err(SpecError::new(
            field,
            format!("the ring intersects itself (edges {i} and {j} cross)"),
        ));
    }
    within_reach(field, &ring)?;
    Ok(ring)
}

fn within_reach(field: &str, ring: &[Vec2]) -> Result<(), SpecError> {
    if let Some(far) = ring
        .iter()
        .find(|p| p.x.abs() > MAX_EXTENT_M || p.y.abs() > MAX_EXTENT_M)
    {
        return Err(SpecError::new(
            field,
            format!(
                "the ring reaches {:.0} m from the origin; it must be within {MAX_EXTENT_M} m",
                far.x.abs().max(far.y.abs())
            ),
        ));
    }
    Ok(())
}

/// The water of a polygon area: the outline less its islands and keep-out
/// zones, in `frame`, with the margin boats keep from every shore.
pub(super) fn water_shape(
    frame: &LocalFrame,
    outer: Vec<Vec2>,
    holes: &[Vec<[f64; 2]>],
    keep_out: &[KeepOut],
    cfg: &PlannerConfig,
    margin: f64,
) -> Result<WaterShape, SpecError> {
    if holes.len() + keep_out.len() > 1_000 {
        return Err(SpecError::new(
            "area.keep_out",
            "more than 1000 islands and keep-out zones",
        ));
    }
    let holes = holes
        .iter()
        .enumerate()
        .map(|(k, h)| local_ring(frame, &format!("area.holes[{k}]"), h))
        .collect::<Result<Vec<_>, _>>()?;
    let mut zones = Vec::with_capacity(keep_out.len());
    for (k, z) in keep_out.iter().enumerate() {
        let field = format!("area.keep_out[{k}]");
        zones.push(match z {
            KeepOut::Polygon { coordinates } => {
                Zone::Polygon(local_ring(frame, &field, coordinates)?)
            }
            KeepOut::Circle { center, radius_m } => {
                let c = LatLon::new(center[1], center[0]);
                check_latlon(&field, c)?;
                if !(radius_m.is_finite() && *radius_m > 0.0 && *radius_m <= MAX_EXTENT_M) {
                    return Err(SpecError::new(
                        field,
                        format!("radius {radius_m} m must be in (0, {MAX_EXTENT_M}]"),
                    ));
                }
                let (e, n) = frame.to_local(c);
                within_reach(&field, &[Vec2::new(e, n)])?;
                Zone::Circle {
                    centre: Vec2::new(e, n),
                    radius: *radius_m,
                }
            }
        });
    }
    let water = WaterShape::new(outer, holes, zones)?;
    let a = water.area_m2();
    if a < cfg.cell * cfg.cell * 4.0 {
        return Err(SpecError::new(
            "area",
            format!("no water is left outside the islands and keep-out zones ({a:.2} m²)"),
        ));
    }
    if !(margin.is_finite() && margin >= 0.0 && margin < cfg.d_s) {
        return Err(SpecError::new(
            "shore_margin",
            format!(
                "{margin} m must be at least 0 and less than the sensing range d_s = {} m, so the water along the shore can still be seen",
                cfg.d_s
            ),
        ));
    }
    Ok(water)
}

impl MissionSpec {
    /// [`MissionSpec::resolve`] on a blocking thread: a spec with a
    /// thousand keep-out circles takes seconds to resolve, and no request
    /// worker, control loop or STOP ALL may wait behind it (I8).
    pub async fn resolve_off_thread(&self) -> Result<Resolved, SpecError> {
        let spec = self.clone();
        tokio::task::spawn_blocking(move || spec.resolve())
            .await
            .unwrap_or_else(|e| Err(SpecError::new("spec", format!("resolving failed: {e}"))))
    }
}
