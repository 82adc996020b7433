//! The checks of a mission's area: positions, a polygon's ring (clean,
//! simple, not degenerate, within reach of its origin) and its frame.

use super::{MAX_EXTENT_M, MAX_GROWTH_RATE, MAX_LAT_DEG, SpecError};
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
fn clean_ring(coords: &[[f64; 2]]) -> Result<Vec<LatLon>, SpecError> {
    let mut pts: Vec<LatLon> = Vec::with_capacity(coords.len());
    for (k, c) in coords.iter().enumerate() {
        let p = LatLon::new(c[1], c[0]);
        if !p.is_valid() || p.lat.abs() > MAX_LAT_DEG {
            return Err(SpecError::new(
                "area.coordinates",
                format!(
                    "vertex {k} [{}, {}] is not a [lon, lat] position within ±{MAX_LAT_DEG}° latitude",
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
            "area.coordinates",
            "a polygon needs at least 3 distinct vertices",
        ));
    }
    if pts.len() > 10_000 {
        return Err(SpecError::new(
            "area.coordinates",
            "more than 10000 vertices",
        ));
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
    let pts = clean_ring(coordinates)?;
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
