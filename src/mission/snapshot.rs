//! Coverage snapshots: the maps of a run encoded for the store (and
//! decoded on a resume), and the coverage view that images and bitmaps are
//! made from, built from a live log or a stored snapshot.

use std::io::{Read, Write as _};
use std::sync::RwLock;

use super::MissionError;
use super::live::LiveLog;
use super::spec::Resolved;
use crate::planner::grid::{Area, Bitset, GridGeom};
use crate::store::SnapshotRow;

/// The coverage of a mission for images and bitmaps.
#[derive(Clone, Debug)]
pub struct CoverageView {
    pub geom: GridGeom,
    pub active: Bitset,
    /// Mission time each cell was first covered (NaN: not covered).
    pub cover_time: Vec<f32>,
    /// How sure each covered cell's claim was (NaN: unknown).
    pub confidence: Vec<f32>,
    pub mission_time: f64,
}

/// Encodes maps for a snapshot: deflate of [n_maps u32, n_swept u32, cells
/// u64, map words…, swept words…, cover times f32…, claim confidence f32…],
/// little-endian (snapshots from before the confidence end at the times).
pub fn encode_maps(
    maps: &[&Bitset],
    swept: &[&Bitset],
    cover_time: &[f32],
    confidence: &[f32],
) -> Vec<u8> {
    let cells = cover_time.len() as u64;
    let mut raw = Vec::new();
    raw.extend((maps.len() as u32).to_le_bytes());
    raw.extend((swept.len() as u32).to_le_bytes());
    raw.extend(cells.to_le_bytes());
    for b in maps.iter().chain(swept) {
        for w in b.words() {
            raw.extend(w.to_le_bytes());
        }
    }
    for c in cover_time.iter().chain(confidence) {
        raw.extend(c.to_le_bytes());
    }
    let mut enc = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
    let _ = enc.write_all(&raw);
    enc.finish().unwrap_or_default()
}

/// Maps restored from a snapshot: per-vessel maps, swept maps, cover times,
/// claim confidence (NaN where unknown).
pub type SavedMaps = (Vec<Bitset>, Vec<Bitset>, Vec<f32>, Vec<f32>);

/// The inverse of [`encode_maps`].
pub fn decode_maps(blob: &[u8], cells: usize) -> Result<SavedMaps, MissionError> {
    let bad = |m: &str| MissionError::Internal(format!("snapshot: {m}"));
    let mut raw = Vec::new();
    flate2::read::ZlibDecoder::new(blob)
        .read_to_end(&mut raw)
        .map_err(|e| bad(&e.to_string()))?;
    if raw.len() < 16 {
        return Err(bad("too short"));
    }
    let nm = u32::from_le_bytes(raw[0..4].try_into().unwrap_or_default()) as usize;
    let ns = u32::from_le_bytes(raw[4..8].try_into().unwrap_or_default()) as usize;
    let c = u64::from_le_bytes(raw[8..16].try_into().unwrap_or_default()) as usize;
    if c != cells {
        return Err(bad(&format!("{c} cells, the mission has {cells}")));
    }
    let words = cells.div_ceil(64);
    let need = 16 + (nm + ns) * words * 8 + cells * 4;
    let with_confidence = raw.len() == need + cells * 4;
    if raw.len() != need && !with_confidence {
        return Err(bad("wrong length"));
    }
    let mut off = 16;
    let mut take = |k: usize| -> Vec<Bitset> {
        (0..k)
            .map(|_| {
                let w: Vec<u64> = raw[off..off + words * 8]
                    .chunks_exact(8)
                    .map(|b| u64::from_le_bytes(b.try_into().unwrap_or_default()))
                    .collect();
                off += words * 8;
                Bitset::from_words(w, cells).unwrap_or_else(|| Bitset::new(cells))
            })
            .collect()
    };
    let maps = take(nm);
    let swept = take(ns);
    let floats = |r: &[u8]| -> Vec<f32> {
        r.chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap_or_default()))
            .collect()
    };
    let cover = floats(&raw[off..off + cells * 4]);
    let confidence = if with_confidence {
        floats(&raw[off + cells * 4..])
    } else {
        vec![f32::NAN; cells]
    };
    Ok((maps, swept, cover, confidence))
}

/// Builds an active mission's coverage at mission time `t` from its shared
/// log, off the control loop: the area is rebuilt from the spec, and the
/// log is read in slices so the loop, which appends to it every tick,
/// never waits long for its lock.
pub fn live_coverage(resolved: &Resolved, t: f64, log: &RwLock<LiveLog>) -> CoverageView {
    const SLICE: usize = 1 << 16;
    let mut area: Area = resolved.area();
    area.update(t);
    let cells = area.geom.cells();
    let mut cover_time = vec![f32::NAN; cells];
    let mut confidence = vec![f32::NAN; cells];
    let n = log.read().unwrap_or_else(|p| p.into_inner()).cells.len();
    let mut off = 0;
    while off < n {
        let g = log.read().unwrap_or_else(|p| p.into_inner());
        let end = (off + SLICE).min(n);
        for (k, (&c, &tc)) in g.cells[off..end].iter().zip(&g.times[off..end]).enumerate() {
            if let Some(slot) = cover_time.get_mut(c as usize) {
                *slot = tc;
                confidence[c as usize] = g.confidence.get(off + k).copied().unwrap_or(f32::NAN);
            }
        }
        off = end;
    }
    CoverageView {
        geom: area.geom,
        active: area.active().clone(),
        cover_time,
        confidence,
        mission_time: t,
    }
}

/// Builds the coverage view of a stored mission from its last snapshot.
pub fn stored_coverage(
    resolved: &Resolved,
    snap: Option<&SnapshotRow>,
) -> Result<CoverageView, MissionError> {
    let mut area: Area = resolved.area();
    let cells = area.geom.cells();
    let (t, cover, confidence) = match snap {
        Some(s) => {
            let (_, _, cover, confidence) = decode_maps(&s.maps, cells)?;
            (s.mission_time, cover, confidence)
        }
        None => (0.0, vec![f32::NAN; cells], vec![f32::NAN; cells]),
    };
    area.update(t);
    Ok(CoverageView {
        geom: area.geom,
        active: area.active().clone(),
        cover_time: cover,
        confidence,
        mission_time: t,
    })
}

/// A run's planner as its last snapshot left it (maps, area, metrics), or
/// new when it has none.
pub(super) fn restored(
    resolved: &Resolved,
    area: crate::planner::grid::Area,
    boats: usize,
    snapshot: Option<SnapshotRow>,
) -> Result<
    (
        crate::planner::Planner<crate::planner::FastMaps>,
        super::tick::Restored,
    ),
    MissionError,
> {
    let cfg = resolved.cfg.clone();
    let mut planner: crate::planner::Planner<crate::planner::FastMaps> =
        crate::planner::Planner::with_area(cfg, resolved.spec.method, area, boats);
    let Some(s) = snapshot else {
        return Ok((planner, super::tick::Restored::start()));
    };
    let (maps, swept, cover, confidence) = decode_maps(&s.maps, planner.area().geom.cells())?;
    planner
        .maps_mut()
        .load(maps, swept)
        .map_err(MissionError::Internal)?;
    planner.advance_area(s.mission_time);
    let metrics: super::metrics::RunMetrics = serde_json::from_str(&s.state).unwrap_or_default();
    let from = super::tick::Restored {
        t: s.mission_time,
        metrics,
        cover_time: Some(cover),
        confidence: Some(confidence),
        ..super::tick::Restored::default()
    };
    Ok((planner, from))
}

/// The plan accuracy a run's snapshot state was made with (None: a
/// snapshot from before it was kept).
pub(super) fn planned_accuracy(state: &str) -> Option<f64> {
    serde_json::from_str::<super::metrics::RunMetrics>(state)
        .ok()?
        .plan_accuracy_m
}
