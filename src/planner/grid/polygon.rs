//! Plane polygons: containment, area, centroid, edge crossings.

use crate::planner::Vec2;

/// Even-odd rule; points on an edge may go either way.
pub fn point_in_polygon(p: Vec2, ring: &[Vec2]) -> bool {
    let mut inside = false;
    let n = ring.len();
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (ring[i], ring[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Signed area (positive counter-clockwise).
pub fn polygon_area(ring: &[Vec2]) -> f64 {
    let n = ring.len();
    (0..n)
        .map(|i| {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum::<f64>()
        / 2.0
}

/// Area centroid of a simple polygon (the vertex mean if degenerate).
pub fn polygon_centroid(ring: &[Vec2]) -> Vec2 {
    let a = polygon_area(ring);
    let n = ring.len();
    if a.abs() < 1e-12 {
        return ring.iter().sum::<Vec2>() / n as f64;
    }
    let mut c = Vec2::zeros();
    for i in 0..n {
        let (p, q) = (ring[i], ring[(i + 1) % n]);
        let k = p.x * q.y - q.x * p.y;
        c += (p + q) * k;
    }
    c / (6.0 * a)
}

/// The smallest u > 1e-12 at which the ray c + u·(x − c) crosses an edge.
pub(super) fn ray_exit(c: Vec2, x: Vec2, ring: &[Vec2]) -> Option<f64> {
    let d = x - c;
    if d.norm_squared() < 1e-18 {
        return None;
    }
    let n = ring.len();
    let mut best: Option<f64> = None;
    for i in 0..n {
        let (a, b) = (ring[i], ring[(i + 1) % n]);
        let e = b - a;
        let den = d.x * e.y - d.y * e.x;
        if den.abs() < 1e-15 {
            continue;
        }
        let w = a - c;
        let u = (w.x * e.y - w.y * e.x) / den;
        let v = (w.x * d.y - w.y * d.x) / den;
        if u > 1e-12 && (-1e-12..=1.0 + 1e-12).contains(&v) && best.is_none_or(|b| u < b) {
            best = Some(u);
        }
    }
    best
}

/// True if two segments properly intersect or touch.
pub fn segments_intersect(p1: Vec2, p2: Vec2, q1: Vec2, q2: Vec2) -> bool {
    let cross = |o: Vec2, a: Vec2, b: Vec2| (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x);
    let on = |a: Vec2, b: Vec2, p: Vec2| {
        p.x >= a.x.min(b.x) - 1e-12
            && p.x <= a.x.max(b.x) + 1e-12
            && p.y >= a.y.min(b.y) - 1e-12
            && p.y <= a.y.max(b.y) + 1e-12
    };
    let d1 = cross(q1, q2, p1);
    let d2 = cross(q1, q2, p2);
    let d3 = cross(p1, p2, q1);
    let d4 = cross(p1, p2, q2);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    (d1 == 0.0 && on(q1, q2, p1))
        || (d2 == 0.0 && on(q1, q2, p2))
        || (d3 == 0.0 && on(p1, p2, q1))
        || (d4 == 0.0 && on(p1, p2, q2))
}

/// The first pair of non-adjacent edges that intersect, if any.
pub fn self_intersection(ring: &[Vec2]) -> Option<(usize, usize)> {
    let n = ring.len();
    // sweep along x: only edges whose x-ranges overlap can cross, so a
    // 10 000-vertex shoreline costs about n log n, not n²
    let mut edges: Vec<(f64, f64, usize)> = (0..n)
        .map(|i| {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            (a.x.min(b.x), a.x.max(b.x), i)
        })
        .collect();
    edges.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.2.cmp(&b.2)));
    let mut found: Option<(usize, usize)> = None;
    for (k, &(_, x1, i)) in edges.iter().enumerate() {
        for &(x0j, _, j) in &edges[k + 1..] {
            if x0j > x1 {
                break;
            }
            let (lo, hi) = (i.min(j), i.max(j));
            if hi == lo + 1 || (lo == 0 && hi == n - 1) {
                continue;
            }
            if segments_intersect(ring[lo], ring[(lo + 1) % n], ring[hi], ring[(hi + 1) % n])
                && found.is_none_or(|f| (lo, hi) < f)
            {
                found = Some((lo, hi));
            }
        }
    }
    found
}
