//! Coverage images and bitmaps, tracks as GeoJSON and GPX.

use serde_json::{Value, json};

use crate::mission::snapshot::CoverageView;
use crate::mission::spec::Resolved;
use crate::store::TrackRow;

/// Largest image side, pixels.
const MAX_SIDE: u32 = 4096;

/// The coverage as a PNG: north up, one cell = `scale` pixels; cells outside
/// the area transparent, uncovered cells pale, covered cells shaded from
/// light (early) to dark (late), like the paper's figures; cells claimed
/// with low confidence (below `LOW_CONFIDENCE`) amber; under it a strip
/// with the legend, a scale bar and north (for GIS, coverage.tif is the
/// georeferenced one).
pub fn coverage_png(v: &CoverageView, scale: Option<u32>) -> Result<Vec<u8>, String> {
    let (nx, ny) = (v.geom.nx as u32, v.geom.ny as u32);
    let scale = scale.unwrap_or_else(|| (512 / nx.max(ny).max(1)).clamp(1, 8));
    let (w, h) = (nx * scale, ny * scale);
    if w > MAX_SIDE || h > MAX_SIDE {
        return Err(format!(
            "{w}×{h} px is over {MAX_SIDE} px a side; ask a smaller scale"
        ));
    }
    let t_max = super::raster::last_cover(v);
    // the cells, then the legend and scale strip below them
    let cw = w.max(super::legend::MIN_WIDTH);
    let mut canvas = super::legend::Canvas::new(cw, h + super::legend::HEIGHT, [0, 0, 0, 0]);
    for iy in 0..ny {
        for ix in 0..nx {
            let c = super::raster::colour(v, v.geom.index(ix as usize, iy as usize), t_max);
            canvas.rect(ix * scale, (ny - 1 - iy) * scale, scale, scale, c);
        }
    }
    let m_per_px = v.geom.cell / f64::from(scale);
    super::legend::draw(
        &mut canvas,
        h,
        t_max,
        m_per_px,
        super::raster::EARLY,
        super::raster::LATE,
    );
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, canvas.w, canvas.h);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().map_err(|e| e.to_string())?;
        wr.write_image_data(&canvas.px).map_err(|e| e.to_string())?;
    }
    Ok(out)
}

fn runs(len: usize, bit: impl Fn(usize) -> bool) -> Vec<usize> {
    let mut out = Vec::new();
    let mut cur = false;
    let mut n = 0;
    for i in 0..len {
        let b = bit(i);
        if b != cur {
            out.push(n);
            n = 0;
            cur = b;
        }
        n += 1;
    }
    out.push(n);
    out
}

/// The coverage as run lengths over the cells in x-major order, starting
/// with a run of "not covered" (possibly 0).
pub fn coverage_rle(v: &CoverageView, r: &Resolved) -> Value {
    let cells = v.geom.cells();
    let covered = v.cover_time.iter().filter(|t| t.is_finite()).count();
    let is_low = |i: usize| {
        v.cover_time[i].is_finite() && v.confidence[i] < crate::mission::tick::LOW_CONFIDENCE
    };
    let low = (0..cells).filter(|&i| is_low(i)).count();
    json!({
        "nx": v.geom.nx,
        "ny": v.geom.ny,
        "cell_m": v.geom.cell,
        "x0_m": v.geom.x0,
        "y0_m": v.geom.y0,
        "origin": r.frame.origin,
        "order": "x-major: cell = ix * ny + iy; ix east, iy north; centre = (x0 + (ix + 0.5) cell, y0 + (iy + 0.5) cell) m from origin",
        "mission_time_s": v.mission_time,
        "covered_cells": covered,
        "active_cells": v.active.count_ones(),
        "covered_runs": runs(cells, |i| v.cover_time[i].is_finite()),
        // claims below the threshold: the edge of an uncertain footprint
        // no later pass made surer (unknown confidence is not low)
        "low_confidence_below": (f64::from(crate::mission::tick::LOW_CONFIDENCE) * 1e4).round() / 1e4,
        "low_confidence_cells": low,
        "low_confidence_runs": runs(cells, is_low),
        "active_runs": runs(cells, |i| v.active.get(i)),
    })
}

fn by_vessel(rows: &[TrackRow]) -> Vec<(i64, Vec<&TrackRow>)> {
    let mut out: Vec<(i64, Vec<&TrackRow>)> = Vec::new();
    for r in rows {
        match out.last_mut() {
            Some((s, v)) if *s == r.sysid => v.push(r),
            _ => out.push((r.sysid, vec![r])),
        }
    }
    out
}

pub fn tracks_geojson(rows: &[TrackRow]) -> Value {
    let features: Vec<Value> = by_vessel(rows)
        .into_iter()
        .map(|(sysid, pts)| {
            json!({
                "type": "Feature",
                "properties": {
                    "sysid": sysid,
                    "points": pts.len(),
                    "start_mission_time_s": pts.first().map(|p| p.mission_time),
                    "end_mission_time_s": pts.last().map(|p| p.mission_time),
                },
                "geometry": {"type": "LineString", "coordinates": pts.iter().map(|p| [p.lon, p.lat]).collect::<Vec<_>>()},
            })
        })
        .collect();
    json!({"type": "FeatureCollection", "features": features})
}

/// ISO 8601 UTC from milliseconds since the epoch.
pub fn iso8601(ms: i64) -> String {
    let secs = ms.div_euclid(1000);
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // civil from days (Howard Hinnant's algorithm)
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + if m <= 2 { 1 } else { 0 };
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{:03}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60,
        ms.rem_euclid(1000)
    )
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

pub fn tracks_gpx(name: &str, rows: &[TrackRow]) -> String {
    let mut out = String::from(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<gpx version=\"1.1\" creator=\"usv-gcs\" xmlns=\"http://www.topografix.com/GPX/1/1\">\n",
    );
    out.push_str(&format!(
        "  <metadata><name>{}</name></metadata>\n",
        xml_escape(name)
    ));
    for (sysid, pts) in by_vessel(rows) {
        out.push_str(&format!("  <trk><name>vessel {sysid}</name><trkseg>\n"));
        for p in pts {
            out.push_str(&format!(
                "    <trkpt lat=\"{:.7}\" lon=\"{:.7}\"><time>{}</time></trkpt>\n",
                p.lat,
                p.lon,
                iso8601(p.time_ms)
            ));
        }
        out.push_str("  </trkseg></trk>\n");
    }
    out.push_str("</gpx>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iso_dates() {
        assert_eq!(iso8601(0), "1970-01-01T00:00:00.000Z");
        assert_eq!(iso8601(951_782_400_123), "2000-02-29T00:00:00.123Z");
        assert_eq!(iso8601(1_796_000_000_000), "2026-11-30T00:53:20.000Z");
    }

    #[test]
    fn run_lengths() {
        let bits = [false, false, true, true, true, false, true];
        assert_eq!(runs(bits.len(), |i| bits[i]), vec![2, 3, 1, 1]);
        let starts_covered = [true, false];
        assert_eq!(runs(2, |i| starts_covered[i]), vec![0, 1, 1]);
    }
}
