//! Coverage for GIS: a GeoTIFF (WGS 84 geographic, EPSG:4326) that QGIS
//! and GDAL place without help, and the covered cells as GeoJSON polygons
//! (one per run of covered cells in a grid column, to keep it small).
//!
//! The grid lives in the mission's local tangent plane; over a mission
//! area (a few km at most) the plane maps to latitude and longitude
//! linearly to well under a centimetre, so one pixel size in degrees,
//! taken at the grid's centre, georeferences the whole image.

use serde_json::{Value, json};

use crate::geo::LocalFrame;
use crate::mission::snapshot::CoverageView;
use crate::mission::tick::LOW_CONFIDENCE;

/// Most polygons a cells export gives (beyond: use the GeoTIFF).
pub const MAX_FEATURES: usize = 200_000;

/// The grid's geotransform in degrees: (west lon, north lat, Δlon per
/// cell, Δlat per cell), from the frame at the grid's centre.
fn degrees(v: &CoverageView, frame: &LocalFrame) -> (f64, f64, f64, f64) {
    let g = &v.geom;
    let (w, h) = (g.nx as f64 * g.cell, g.ny as f64 * g.cell);
    let (cx, cy) = (g.x0 + w / 2.0, g.y0 + h / 2.0);
    let c = frame.to_global(cx, cy);
    let e = frame.to_global(cx + 1.0, cy);
    let n = frame.to_global(cx, cy + 1.0);
    let (dlon, dlat) = ((e.lon - c.lon) * g.cell, (n.lat - c.lat) * g.cell);
    let west = c.lon - dlon * g.nx as f64 / 2.0;
    let north = c.lat + dlat * g.ny as f64 / 2.0;
    (west, north, dlon, dlat)
}

/// The shade of a cell covered first, and of one covered last.
pub const EARLY: [u8; 4] = [198, 219, 239, 255];
pub const LATE: [u8; 4] = [8, 48, 107, 255];

/// The latest cover time of the view (at least 1 ms): the late end of the
/// colour ramp.
pub fn last_cover(v: &CoverageView) -> f32 {
    v.cover_time
        .iter()
        .filter(|t| t.is_finite())
        .fold(0.0f32, |a, &b| a.max(b))
        .max(1e-3)
}

/// The colour of a cell (RGBA), in the PNG and the GeoTIFF alike: claimed
/// with low confidence amber (unknown confidence is not low), covered
/// shaded from early to late, in the area pale, outside transparent.
pub fn colour(v: &CoverageView, idx: usize, t_max: f32) -> [u8; 4] {
    let t = v.cover_time[idx];
    if t.is_finite() && v.confidence[idx] < LOW_CONFIDENCE {
        [230, 126, 34, 255]
    } else if t.is_finite() {
        let f = (t / t_max).clamp(0.0, 1.0);
        let mix =
            |k: usize| (f32::from(EARLY[k]) + (f32::from(LATE[k]) - f32::from(EARLY[k])) * f) as u8;
        [mix(0), mix(1), mix(2), 255]
    } else if v.active.get(idx) {
        [250, 246, 232, 255]
    } else {
        [0, 0, 0, 0]
    }
}

/// The coverage as a GeoTIFF: one pixel a cell, north up, RGBA (alpha 0
/// outside the area), uncompressed in one strip, with the GeoTIFF keys
/// for WGS 84 and its tie point and pixel scale.
pub fn coverage_geotiff(v: &CoverageView, frame: &LocalFrame) -> Vec<u8> {
    let (nx, ny) = (v.geom.nx, v.geom.ny);
    let t_max = last_cover(v);
    let mut px = Vec::with_capacity(nx * ny * 4);
    for row in 0..ny {
        let iy = ny - 1 - row;
        for ix in 0..nx {
            px.extend(colour(v, v.geom.index(ix, iy), t_max));
        }
    }
    let (west, north, dlon, dlat) = degrees(v, frame);
    let doubles = |xs: &[f64]| xs.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let scale = doubles(&[dlon, dlat, 0.0]);
    let tie = doubles(&[0.0, 0.0, 0.0, west, north, 0.0]);
    // GeoKeyDirectory: version 1.1.0, 3 keys: model geographic, raster
    // pixel-is-area, geographic CRS EPSG:4326
    let keys: Vec<u8> = [
        1u16, 1, 0, 3, 1024, 0, 1, 2, 1025, 0, 1, 1, 2048, 0, 1, 4326,
    ]
    .iter()
    .flat_map(|k| k.to_le_bytes())
    .collect();
    let bits: Vec<u8> = [8u16; 4].iter().flat_map(|b| b.to_le_bytes()).collect();
    let mut t = Tiff::default();
    t.long(256, nx as u32); // width
    t.long(257, ny as u32); // height
    t.data(258, 3, 4, bits); // 8 bits a sample
    t.short(259, 1); // no compression
    t.short(262, 2); // RGB
    t.pixels(273); // strip offset: the pixels, after the values
    t.short(277, 4); // samples a pixel
    t.long(278, ny as u32); // rows a strip
    t.long(279, px.len() as u32); // strip bytes
    t.short(284, 1); // chunky
    t.short(338, 2); // the 4th sample: unassociated alpha
    t.short(339, 1); // unsigned integers
    t.data(33550, 12, 3, scale);
    t.data(33922, 12, 6, tie);
    t.data(34735, 3, 16, keys);
    t.write(&px)
}

/// A directory entry: tag, field type, count, value (when it fits and no
/// bytes are given), the value's bytes.
type Entry = (u16, u16, u32, u32, Option<Vec<u8>>);

/// Entries of one TIFF directory, with the values that do not fit in one.
#[derive(Default)]
struct Tiff {
    entries: Vec<Entry>,
    /// The tag whose value is the offset of the pixel data.
    pixels_tag: Option<u16>,
}

impl Tiff {
    fn short(&mut self, tag: u16, v: u32) {
        self.entries.push((tag, 3, 1, v, None));
    }
    fn long(&mut self, tag: u16, v: u32) {
        self.entries.push((tag, 4, 1, v, None));
    }
    fn pixels(&mut self, tag: u16) {
        self.pixels_tag = Some(tag);
        self.entries.push((tag, 4, 1, 0, None));
    }
    fn data(&mut self, tag: u16, kind: u16, count: u32, bytes: Vec<u8>) {
        self.entries.push((tag, kind, count, 0, Some(bytes)));
    }

    /// Header, the directory (tags in ascending order, as TIFF requires),
    /// the out-of-line values, then the pixels.
    fn write(mut self, pixels: &[u8]) -> Vec<u8> {
        self.entries.sort_by_key(|e| e.0);
        let ifd_len = 2 + 12 * self.entries.len() + 4;
        let mut extra_at = 8 + ifd_len;
        let mut extra = Vec::new();
        let mut offsets = Vec::new();
        for e in &self.entries {
            match &e.4 {
                Some(b) if b.len() > 4 => {
                    offsets.push(Some((extra_at + extra.len()) as u32));
                    extra.extend(b);
                    if extra.len() % 2 == 1 {
                        extra.push(0); // word boundary
                    }
                }
                _ => offsets.push(None),
            }
        }
        extra_at += extra.len();
        let pixels_at = extra_at as u32;
        let mut out = Vec::with_capacity(extra_at + pixels.len());
        out.extend(b"II");
        out.extend(42u16.to_le_bytes());
        out.extend(8u32.to_le_bytes());
        out.extend((self.entries.len() as u16).to_le_bytes());
        for (e, off) in self.entries.iter().zip(&offsets) {
            out.extend(e.0.to_le_bytes());
            out.extend(e.1.to_le_bytes());
            out.extend(e.2.to_le_bytes());
            let mut field = [0u8; 4];
            match (&e.4, off) {
                (_, Some(o)) => field = o.to_le_bytes(),
                (Some(b), None) => field[..b.len()].copy_from_slice(b),
                (None, None) if Some(e.0) == self.pixels_tag => {
                    field = pixels_at.to_le_bytes();
                }
                (None, None) if e.1 == 3 => field[..2].copy_from_slice(&(e.3 as u16).to_le_bytes()),
                (None, None) => field = e.3.to_le_bytes(),
            }
            out.extend(field);
        }
        out.extend(0u32.to_le_bytes()); // no next directory
        out.extend(extra);
        out.extend(pixels);
        out
    }
}

/// The covered cells as a GeoJSON FeatureCollection: a polygon per run of
/// covered cells up a grid column, with the run's first and last cover
/// times (s of mission time) and its least claim confidence.
pub fn covered_cells_geojson(v: &CoverageView, frame: &LocalFrame) -> Result<Value, String> {
    let g = &v.geom;
    let mut features = Vec::new();
    for ix in 0..g.nx {
        let mut iy = 0;
        while iy < g.ny {
            if !v.cover_time[g.index(ix, iy)].is_finite() {
                iy += 1;
                continue;
            }
            let start = iy;
            let (mut first, mut last, mut conf) = (f32::INFINITY, 0.0f32, f32::INFINITY);
            while iy < g.ny && v.cover_time[g.index(ix, iy)].is_finite() {
                let i = g.index(ix, iy);
                first = first.min(v.cover_time[i]);
                last = last.max(v.cover_time[i]);
                if v.confidence[i].is_finite() {
                    conf = conf.min(v.confidence[i]);
                }
                iy += 1;
            }
            if features.len() >= MAX_FEATURES {
                return Err(format!(
                    "over {MAX_FEATURES} polygons: download coverage.tif instead"
                ));
            }
            let x0 = g.x0 + ix as f64 * g.cell;
            let (y0, y1) = (g.y0 + start as f64 * g.cell, g.y0 + iy as f64 * g.cell);
            let corner = |x: f64, y: f64| {
                let p = frame.to_global(x, y);
                json!([(p.lon * 1e7).round() / 1e7, (p.lat * 1e7).round() / 1e7])
            };
            let x1 = x0 + g.cell;
            let ring = [
                corner(x0, y0),
                corner(x1, y0),
                corner(x1, y1),
                corner(x0, y1),
                corner(x0, y0),
            ];
            features.push(json!({
                "type": "Feature",
                "geometry": {"type": "Polygon", "coordinates": [ring]},
                "properties": {
                    "cells": iy - start,
                    "first_covered_s": first,
                    "last_covered_s": last,
                    "min_confidence": conf.is_finite().then_some(conf),
                },
            }));
        }
    }
    Ok(json!({"type": "FeatureCollection", "features": features}))
}
