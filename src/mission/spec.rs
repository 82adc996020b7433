//! What an operator uploads: a mission's name, area (the growing rectangle
//! of PLANNER.md or a polygon), fleet, planner parameters, method and
//! guidance style — from our JSON, a GeoJSON Polygon Feature, or a
//! QGroundControl `.plan` file — and its validation, with errors that name
//! the field.

use serde::{Deserialize, Serialize};
use serde_json::Value;
use thiserror::Error;

use crate::geo::{LatLon, LocalFrame};
use crate::planner::grid::{Area, polygon_area, polygon_centroid, self_intersection};
use crate::planner::{Extent, Method, PlannerConfig, Vec2};

/// Largest polygon extent accepted (the local tangent plane is good to a few km).
pub const MAX_EXTENT_M: f64 = 20_000.0;
/// Highest latitude of an origin or a vertex, degrees: nearer the poles a
/// local east–north frame of a few km degenerates (a degree of longitude
/// shrinks to nothing).
pub const MAX_LAT_DEG: f64 = 85.0;
/// Fastest polygon growth accepted, scale per second (full size from a
/// point in one second is already a flood, not a spill).
pub const MAX_GROWTH_RATE: f64 = 1.0;
/// Share of the tick the planner's estimated work may take.
pub const TICK_SHARE: f64 = 0.8;

/// A bad upload: `syntax` errors are malformed documents (HTTP 400); the
/// others are valid documents with a bad value (HTTP 422). `field` names
/// the offending field.
#[derive(Debug, Clone, PartialEq, Error, Serialize)]
#[error("{field}: {message}")]
pub struct SpecError {
    pub field: String,
    pub message: String,
    #[serde(skip)]
    pub syntax: bool,
}

impl SpecError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        SpecError {
            field: field.into(),
            message: message.into(),
            syntax: false,
        }
    }

    fn syntax(message: impl Into<String>) -> Self {
        SpecError {
            field: "body".into(),
            message: message.into(),
            syntax: true,
        }
    }
}

/// The mission area.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
pub enum AreaSpec {
    /// PLANNER.md's rectangle centred on the origin, growing from `initial`
    /// to `final` side lengths at `growth` m/s per side (0 = static).
    Rectangle {
        #[serde(default = "default_initial")]
        initial: Extent,
        #[serde(rename = "final", default = "default_final")]
        final_: Extent,
        #[serde(default = "default_growth")]
        growth: f64,
    },
    /// A polygon, GeoJSON order `[lon, lat]` (closed or open ring), growing
    /// about its centroid from `initial_scale` at `growth_rate` per second
    /// (0 = static at full size).
    Polygon {
        coordinates: Vec<[f64; 2]>,
        #[serde(default = "one")]
        initial_scale: f64,
        #[serde(default)]
        growth_rate: f64,
    },
}

fn default_initial() -> Extent {
    PlannerConfig::default().area_initial
}
fn default_final() -> Extent {
    PlannerConfig::default().area_final
}
fn default_growth() -> f64 {
    PlannerConfig::default().growth
}
fn one() -> f64 {
    1.0
}

/// Which boats fly the mission: `"all"` (every boat connected when the
/// mission starts) or a list of system ids.
#[derive(Clone, Debug, PartialEq, Default)]
pub enum FleetSpec {
    #[default]
    All,
    Ids(Vec<u8>),
}

impl Serialize for FleetSpec {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            FleetSpec::All => s.serialize_str("all"),
            FleetSpec::Ids(ids) => ids.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for FleetSpec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<FleetSpec, D::Error> {
        let v = Value::deserialize(d)?;
        match &v {
            Value::String(s) if s == "all" => Ok(FleetSpec::All),
            Value::Array(_) => serde_json::from_value::<Vec<u8>>(v)
                .map(FleetSpec::Ids)
                .map_err(|e| serde::de::Error::custom(format!("system ids 1..=255: {e}"))),
            _ => Err(serde::de::Error::custom(
                "expected \"all\" or a list of system ids",
            )),
        }
    }
}

/// How guidance reaches the boat (MAVLINK.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum GuidanceStyle {
    /// SET_POSITION_TARGET_GLOBAL_INT position-only (3580): a look-ahead
    /// point along the desired velocity; persists on the boat.
    #[default]
    Position,
    /// Velocity without yaw (3527): the autopilot steers along it; expires
    /// on the boat after 3 s.
    Velocity,
}

/// A mission as uploaded (and stored).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MissionSpec {
    pub name: String,
    /// Local frame origin; for a rectangle its centre (required), for a
    /// polygon the centroid by default.
    #[serde(default)]
    pub origin: Option<LatLon>,
    pub area: AreaSpec,
    #[serde(default)]
    pub fleet: FleetSpec,
    /// Planner parameters (PLANNER.md §1), each optional.
    #[serde(default)]
    pub planner: serde_json::Map<String, Value>,
    #[serde(default = "default_method")]
    pub method: Method,
    /// Completion threshold (fraction of the final area); default 0.99.
    #[serde(default)]
    pub completion: Option<f64>,
    #[serde(default)]
    pub guidance: GuidanceStyle,
    /// Mission time without new coverage (while boats are engaged) after
    /// which the mission reports a stall, s; default 60.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stall_s: Option<f64>,
}

fn default_method() -> Method {
    Method::BEST
}

/// A validated mission, ready to build a planner.
#[derive(Clone, Debug)]
pub struct Resolved {
    pub spec: MissionSpec,
    pub cfg: PlannerConfig,
    pub frame: LocalFrame,
    /// The polygon in local metres (None for the rectangle).
    pub ring: Option<Vec<Vec2>>,
    pub initial_scale: f64,
    pub growth_rate: f64,
}

impl Resolved {
    /// The area on its grid, at t = 0.
    pub fn area(&self) -> Area {
        match &self.ring {
            Some(r) => Area::polygon(self.cfg.cell, r, self.initial_scale, self.growth_rate),
            None => Area::from_config(&self.cfg),
        }
    }

    /// Outline of the final area in lat/lon (a closed ring, GeoJSON order).
    pub fn outline(&self) -> Vec<[f64; 2]> {
        let pts: Vec<Vec2> = match &self.ring {
            Some(r) => r.clone(),
            None => {
                let (w, h) = (self.cfg.area_final.w / 2.0, self.cfg.area_final.h / 2.0);
                vec![
                    Vec2::new(-w, -h),
                    Vec2::new(w, -h),
                    Vec2::new(w, h),
                    Vec2::new(-w, h),
                ]
            }
        };
        let mut out: Vec<[f64; 2]> = pts
            .iter()
            .map(|p| {
                let g = self.frame.to_global(p.x, p.y);
                [g.lon, g.lat]
            })
            .collect();
        if let Some(first) = out.first().copied() {
            out.push(first);
        }
        out
    }
}

impl Resolved {
    /// The planner's estimated work per control tick for `boats` boats, in
    /// seconds of one core (release build). A cost model measured with
    /// `cargo bench --bench planner`: sensing and merging scale with the
    /// sensor footprint, `cells`/`central` scan the whole grid per boat, and
    /// the safety filter rolls 48 candidates out over the horizon against
    /// up to 9 neighbours.
    pub fn tick_work_s(&self, boats: usize) -> f64 {
        let cfg = &self.cfg;
        let n = boats.max(1) as f64;
        let cells = (cfg.area_final.w / cfg.cell).ceil() * (cfg.area_final.h / cfg.cell).ceil();
        let footprint = std::f64::consts::PI * (cfg.d_s / cfg.cell).powi(2);
        let mut ns = n * footprint * 20.0 + cells / 64.0 * 2.0;
        if matches!(self.spec.method, Method::Cells | Method::Central) {
            ns += n * cells * 8.0;
        }
        if cfg.safety.unwrap_or(true) && boats > 1 {
            let steps = (cfg.safety_horizon / cfg.dt).round();
            ns += n * 48.0 * steps * (n - 1.0).min(9.0) * 4.0;
        }
        ns * 1e-9
    }

    /// Refuses a mission whose planning cannot fit its tick: with `boats`
    /// boats and the server's `speedup`, a tick is `dt / speedup` of wall
    /// time and the planner may use [`TICK_SHARE`] of it.
    pub fn check_tick(&self, boats: usize, speedup: f64) -> Result<(), SpecError> {
        let budget = self.cfg.dt / speedup.max(1e-3);
        let work = self.tick_work_s(boats);
        if work > TICK_SHARE * budget {
            return Err(SpecError::new(
                "planner",
                format!(
                    "about {:.1} ms of planning per tick for {boats} boat(s) with method {}, but a tick is {:.1} ms (dt {} s at speed-up {speedup}); use fewer boats, a coarser cell, a smaller area, a longer dt or the paper method",
                    work * 1e3,
                    self.spec.method,
                    budget * 1e3,
                    self.cfg.dt
                ),
            ));
        }
        Ok(())
    }
}

impl MissionSpec {
    /// A static polygon mission with every other field at its default
    /// (what a foreign file gives before its properties or query options).
    pub fn static_polygon(name: &str, coordinates: Vec<[f64; 2]>) -> Self {
        MissionSpec {
            name: name.into(),
            origin: None,
            area: AreaSpec::Polygon {
                coordinates,
                initial_scale: 1.0,
                growth_rate: 0.0,
            },
            fleet: FleetSpec::All,
            planner: Default::default(),
            method: Method::BEST,
            completion: None,
            guidance: GuidanceStyle::Position,
            stall_s: None,
        }
    }

    /// Validates everything and resolves the planner configuration.
    pub fn resolve(&self) -> Result<Resolved, SpecError> {
        if self.name.trim().is_empty() || self.name.len() > 200 {
            return Err(SpecError::new("name", "must be 1 to 200 characters"));
        }
        let mut obj = match serde_json::to_value(PlannerConfig::default()) {
            Ok(Value::Object(m)) => m,
            _ => return Err(SpecError::new("planner", "internal: default config")),
        };
        for (k, v) in &self.planner {
            if !obj.contains_key(k) {
                return Err(SpecError::new(
                    format!("planner.{k}"),
                    format!(
                        "unknown parameter; known: {}",
                        PlannerConfig::field_names().join(", ")
                    ),
                ));
            }
            obj.insert(k.clone(), v.clone());
        }
        let mut cfg: PlannerConfig = serde_json::from_value(Value::Object(obj))
            .map_err(|e| SpecError::new("planner", e.to_string()))?;
        // real boats: the safety filter is on unless the mission says otherwise
        if cfg.safety.is_none() {
            cfg.safety = Some(true);
        }
        if let Some(c) = self.completion {
            cfg.completion = c;
        }
        if let Some(st) = self.stall_s
            && !(st.is_finite() && (10.0..=3600.0).contains(&st))
        {
            return Err(SpecError::new(
                "stall_s",
                format!("{st} must be in [10, 3600] s"),
            ));
        }
        if let FleetSpec::Ids(ids) = &self.fleet {
            if ids.is_empty() {
                return Err(SpecError::new(
                    "fleet",
                    "an empty list; use \"all\" or list system ids",
                ));
            }
            if let Some(bad) = ids.iter().find(|&&i| i == 0 || i == 255) {
                return Err(SpecError::new(
                    "fleet",
                    format!("{bad} is not a vehicle system id (1..=254)"),
                ));
            }
            let mut s = ids.clone();
            s.sort_unstable();
            s.dedup();
            if s.len() != ids.len() {
                return Err(SpecError::new("fleet", "a system id is listed twice"));
            }
        }
        let (frame, ring, s0, rate) = match &self.area {
            AreaSpec::Rectangle {
                initial,
                final_,
                growth,
            } => {
                let origin = self.origin.ok_or_else(|| {
                    SpecError::new(
                        "origin",
                        "a rectangle needs its centre: {\"lat\": …, \"lon\": …}",
                    )
                })?;
                check_latlon("origin", origin)?;
                cfg.area_initial = *initial;
                cfg.area_final = *final_;
                cfg.growth = *growth;
                (LocalFrame::new(origin), None, 1.0, 0.0)
            }
            AreaSpec::Polygon {
                coordinates,
                initial_scale,
                growth_rate,
            } => {
                let pts = clean_ring(coordinates)?;
                if !(initial_scale.is_finite() && *initial_scale > 0.0 && *initial_scale <= 1.0) {
                    return Err(SpecError::new(
                        "area.initial_scale",
                        format!("{initial_scale} must be in (0, 1]"),
                    ));
                }
                if !(growth_rate.is_finite() && (0.0..=MAX_GROWTH_RATE).contains(growth_rate)) {
                    return Err(SpecError::new(
                        "area.growth_rate",
                        format!("{growth_rate} must be in [0, {MAX_GROWTH_RATE}] per second"),
                    ));
                }
                let origin = match self.origin {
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
                let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
                for p in &ring {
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
                let _ = polygon_centroid(&ring);
                // the planner's rectangle fields describe the bounding box
                cfg.area_final = Extent {
                    w: x1 - x0,
                    h: y1 - y0,
                };
                cfg.area_initial = cfg.area_final;
                cfg.growth = 0.0;
                (frame, Some(ring), *initial_scale, *growth_rate)
            }
        };
        cfg.validate().map_err(|e| {
            let field = match e.field.as_str() {
                "area_initial" | "area_final" | "growth" => format!("area ({})", e.field),
                f => format!("planner.{f}"),
            };
            SpecError::new(field, e.message)
        })?;
        Ok(Resolved {
            spec: self.clone(),
            cfg,
            frame,
            ring,
            initial_scale: s0,
            growth_rate: rate,
        })
    }
}

fn check_latlon(field: &str, p: LatLon) -> Result<(), SpecError> {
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

/// Fields an upload in a foreign format (GeoJSON, `.plan`) may not carry,
/// given as query parameters or GeoJSON properties.
#[derive(Clone, Debug, Default, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct UploadOptions {
    pub name: Option<String>,
    pub method: Option<Method>,
    pub guidance: Option<GuidanceStyle>,
    /// `all` or comma-separated system ids.
    pub fleet: Option<String>,
    pub initial_scale: Option<f64>,
    pub growth_rate: Option<f64>,
}

fn fleet_from_str(s: &str) -> Result<FleetSpec, SpecError> {
    if s == "all" {
        return Ok(FleetSpec::All);
    }
    s.split(',')
        .map(|x| {
            x.trim()
                .parse::<u8>()
                .map_err(|_| SpecError::new("fleet", format!("{x:?} is not a system id")))
        })
        .collect::<Result<Vec<_>, _>>()
        .map(FleetSpec::Ids)
}

/// Parses an upload: our JSON, GeoJSON (Feature, FeatureCollection or bare
/// Polygon), or a QGroundControl `.plan`.
pub fn parse_upload(body: &[u8], opts: &UploadOptions) -> Result<MissionSpec, SpecError> {
    let v: Value =
        serde_json::from_slice(body).map_err(|e| SpecError::syntax(format!("not JSON: {e}")))?;
    let Value::Object(obj) = &v else {
        return Err(SpecError::syntax("expected a JSON object"));
    };
    let kind = obj.get("type").and_then(Value::as_str);
    let mut spec = if obj.get("fileType").and_then(Value::as_str) == Some("Plan") {
        from_plan(&v)?
    } else if matches!(
        kind,
        Some("Feature" | "FeatureCollection" | "Polygon" | "MultiPolygon")
    ) {
        from_geojson(&v)?
    } else {
        serde_json::from_value::<MissionSpec>(v.clone())
            .map_err(|e| SpecError::new("body", e.to_string()))?
    };
    if let Some(n) = &opts.name {
        spec.name = n.clone();
    }
    if let Some(m) = opts.method {
        spec.method = m;
    }
    if let Some(g) = opts.guidance {
        spec.guidance = g;
    }
    if let Some(f) = &opts.fleet {
        spec.fleet = fleet_from_str(f)?;
    }
    if let AreaSpec::Polygon {
        initial_scale,
        growth_rate,
        ..
    } = &mut spec.area
    {
        if let Some(s) = opts.initial_scale {
            *initial_scale = s;
        }
        if let Some(r) = opts.growth_rate {
            *growth_rate = r;
        }
    }
    Ok(spec)
}

fn ring_of(coords: &Value, field: &str, lat_first: bool) -> Result<Vec<[f64; 2]>, SpecError> {
    let arr = coords
        .as_array()
        .ok_or_else(|| SpecError::new(field, "expected an array of positions"))?;
    arr.iter()
        .enumerate()
        .map(|(k, p)| {
            let a = p.as_array().filter(|a| a.len() >= 2);
            let (x, y) = match a.map(|a| (a[0].as_f64(), a[1].as_f64())) {
                Some((Some(x), Some(y))) => (x, y),
                _ => {
                    return Err(SpecError::new(
                        field,
                        format!("position {k} is not [number, number]"),
                    ));
                }
            };
            Ok(if lat_first { [y, x] } else { [x, y] })
        })
        .collect()
}

fn from_geojson(v: &Value) -> Result<MissionSpec, SpecError> {
    let (geometry, props) = match v.get("type").and_then(Value::as_str) {
        Some("FeatureCollection") => {
            let f = v
                .get("features")
                .and_then(Value::as_array)
                .and_then(|fs| {
                    fs.iter().find(|f| {
                        f.pointer("/geometry/type").and_then(Value::as_str) == Some("Polygon")
                    })
                })
                .ok_or_else(|| {
                    SpecError::new("features", "no Polygon feature in the collection")
                })?;
            (
                f.get("geometry").cloned().unwrap_or(Value::Null),
                f.get("properties").cloned(),
            )
        }
        Some("Feature") => (
            v.get("geometry").cloned().unwrap_or(Value::Null),
            v.get("properties").cloned(),
        ),
        _ => (v.clone(), None),
    };
    if geometry.get("type").and_then(Value::as_str) != Some("Polygon") {
        return Err(SpecError::new("geometry", "expected a GeoJSON Polygon"));
    }
    let rings = geometry
        .get("coordinates")
        .and_then(Value::as_array)
        .ok_or_else(|| SpecError::new("geometry.coordinates", "missing"))?;
    if rings.len() != 1 {
        return Err(SpecError::new(
            "geometry.coordinates",
            format!(
                "{} rings: holes are not supported, give the outer ring only",
                rings.len()
            ),
        ));
    }
    let coordinates = ring_of(&rings[0], "geometry.coordinates", false)?;
    let mut spec = MissionSpec::static_polygon("Uploaded area", coordinates);
    if let Some(Value::Object(p)) = props {
        // properties may carry the mission's other fields
        let mut m =
            serde_json::to_value(&spec).map_err(|e| SpecError::new("properties", e.to_string()))?;
        for (k, val) in p {
            match k.as_str() {
                "initial_scale" | "growth_rate" => {
                    m["area"][k.as_str()] = val.clone();
                }
                "name" | "origin" | "fleet" | "planner" | "method" | "completion" | "guidance"
                | "stall_s" => {
                    m[k.as_str()] = val.clone();
                }
                _ => {} // foreign properties (styles, ids) are ignored
            }
        }
        spec =
            serde_json::from_value(m).map_err(|e| SpecError::new("properties", e.to_string()))?;
    }
    Ok(spec)
}

fn from_plan(v: &Value) -> Result<MissionSpec, SpecError> {
    let fence = v
        .pointer("/geoFence/polygons")
        .and_then(Value::as_array)
        .and_then(|ps| {
            ps.iter()
                .find(|p| p.get("inclusion").and_then(Value::as_bool).unwrap_or(true))
        })
        .and_then(|p| p.get("polygon"));
    let survey = || {
        v.pointer("/mission/items")
            .and_then(Value::as_array)
            .and_then(|items| {
                items
                    .iter()
                    .find(|i| i.get("complexItemType").and_then(Value::as_str) == Some("survey"))
                    .and_then(|i| i.get("polygon"))
            })
    };
    let (poly, field) = match fence {
        Some(p) => (p, "geoFence.polygons[].polygon"),
        None => (
            survey().ok_or_else(|| {
                SpecError::new(
                    "geoFence",
                    "no inclusion geofence polygon and no survey polygon in the plan",
                )
            })?,
            "mission.items[].polygon",
        ),
    };
    // QGC writes [lat, lon] and leaves rings open
    let coordinates = ring_of(poly, field, true)?;
    Ok(MissionSpec::static_polygon(
        "QGroundControl plan",
        coordinates,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(lon: f64, lat: f64, d: f64) -> Vec<[f64; 2]> {
        vec![
            [lon, lat],
            [lon + d, lat],
            [lon + d, lat + d],
            [lon, lat + d],
            [lon, lat],
        ]
    }

    #[test]
    fn our_json_rectangle() {
        let body = br#"{"name":"north bay","origin":{"lat":22.5,"lon":113.9},
            "area":{"type":"rectangle","initial":30,"final":50,"growth":1.0},
            "fleet":[1,2,3],"planner":{"k1":0.05},"method":"shared","guidance":"velocity"}"#;
        let s = parse_upload(body, &UploadOptions::default()).unwrap();
        let r = s.resolve().unwrap();
        assert_eq!(r.cfg.k1, 0.05);
        assert_eq!(r.cfg.area_final, Extent::square(50.0));
        assert_eq!(s.fleet, FleetSpec::Ids(vec![1, 2, 3]));
        assert_eq!(s.method, Method::Shared);
        assert_eq!(r.area().active_count(), 3600);
    }

    #[test]
    fn geojson_feature_and_plan_agree() {
        let ring = square(113.9, 22.5, 0.0004);
        let gj = serde_json::json!({"type":"Feature","properties":{"name":"spill","fleet":"all","growth_rate":0.02,"initial_scale":0.5},
            "geometry":{"type":"Polygon","coordinates":[ring]}});
        let s = parse_upload(gj.to_string().as_bytes(), &UploadOptions::default()).unwrap();
        assert_eq!(s.name, "spill");
        let r = s.resolve().unwrap();
        assert!(r.area().active_count() < r.area().final_count());
        // the same square in a QGC plan: [lat, lon], open ring
        let plan_ring: Vec<[f64; 2]> = ring[..4].iter().map(|p| [p[1], p[0]]).collect();
        let plan = serde_json::json!({"fileType":"Plan","version":1,"groundStation":"QGroundControl",
            "geoFence":{"polygons":[{"inclusion":true,"polygon":plan_ring,"version":1}],"circles":[],"version":2},
            "mission":{"items":[]},"rallyPoints":{"points":[]}});
        let p = parse_upload(
            plan.to_string().as_bytes(),
            &UploadOptions {
                name: Some("plan".into()),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(p.name, "plan");
        let rp = p.resolve().unwrap();
        assert_eq!(rp.area().final_count(), r.area().final_count());
        // a survey polygon when there is no fence
        let survey = serde_json::json!({"fileType":"Plan","mission":{"items":[{"type":"ComplexItem","complexItemType":"survey","polygon":plan_ring}]}});
        assert!(
            parse_upload(survey.to_string().as_bytes(), &UploadOptions::default())
                .unwrap()
                .resolve()
                .is_ok()
        );
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(1000))]
        /// Fuzz: arbitrary bytes and arbitrary JSON values in every format
        /// the upload accepts never panic; they parse or give an error.
        #[test]
        fn uploads_never_panic(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..400),
                               x in -1e3f64..1e3, y in -1e3f64..1e3, n in 0usize..8, k in 0u8..6) {
            let _ = parse_upload(&bytes, &UploadOptions::default()).map(|s| s.resolve().map(|_| ()));
            let ring: Vec<[f64; 2]> = (0..n).map(|i| [x + i as f64 * 1e-4, y - (i * i) as f64 * 1e-4]).collect();
            let doc = match k {
                0 => serde_json::json!({"type": "Polygon", "coordinates": [ring]}),
                1 => serde_json::json!({"type": "Feature", "properties": {"name": x, "fleet": y}, "geometry": {"type": "Polygon", "coordinates": [ring]}}),
                2 => serde_json::json!({"fileType": "Plan", "geoFence": {"polygons": [{"polygon": ring}]}}),
                3 => serde_json::json!({"name": "f", "origin": {"lat": x, "lon": y}, "area": {"type": "rectangle", "initial": x, "final": y, "growth": x}}),
                4 => serde_json::json!({"name": "f", "area": {"type": "polygon", "coordinates": ring, "initial_scale": x, "growth_rate": y}, "planner": {"cell": x / 1e3}}),
                _ => serde_json::json!({"type": "FeatureCollection", "features": [{"geometry": {"type": "Polygon", "coordinates": [ring, ring]}}]}),
            };
            let _ = parse_upload(doc.to_string().as_bytes(), &UploadOptions::default()).map(|s| s.resolve().map(|r| r.area().final_count()));
        }
    }

    #[test]
    fn errors_name_the_field() {
        let bad = |body: Value| {
            parse_upload(body.to_string().as_bytes(), &UploadOptions::default())
                .and_then(|s| s.resolve().map(|_| ()))
        };
        assert!(
            parse_upload(b"{not json", &UploadOptions::default())
                .unwrap_err()
                .syntax
        );
        let bow = vec![
            [113.9, 22.5],
            [113.9004, 22.5004],
            [113.9004, 22.5],
            [113.9, 22.5004],
        ];
        let e = bad(serde_json::json!({"type":"Polygon","coordinates":[bow]})).unwrap_err();
        assert_eq!(e.field, "area.coordinates");
        assert!(e.message.contains("intersects itself"), "{e}");
        let line = vec![[113.9, 22.5], [113.9004, 22.5], [113.9008, 22.5]];
        let e = bad(serde_json::json!({"type":"Polygon","coordinates":[line]})).unwrap_err();
        assert!(e.message.contains("degenerate"), "{e}");
        let e = bad(serde_json::json!({"name":"x","origin":{"lat":22.5,"lon":113.9},"area":{"type":"rectangle"},"planner":{"h_a":2}})).unwrap_err();
        assert_eq!(e.field, "planner.h_a");
        let e = bad(serde_json::json!({"name":"x","origin":{"lat":22.5,"lon":113.9},"area":{"type":"rectangle"},"planner":{"nope":2}})).unwrap_err();
        assert_eq!(e.field, "planner.nope");
        let e =
            bad(serde_json::json!({"name":"x","area":{"type":"rectangle"},"bogus":1})).unwrap_err();
        assert!(e.message.contains("bogus"), "{e}");
        let e = bad(serde_json::json!({"name":"x","area":{"type":"rectangle"}})).unwrap_err();
        assert_eq!(e.field, "origin");
        let e = bad(serde_json::json!({"name":"x","origin":{"lat":22.5,"lon":113.9},"area":{"type":"rectangle","final":5000},"planner":{"cell":0.5}})).unwrap_err();
        assert!(e.field.contains("cell"), "{e}");
        let e = bad(serde_json::json!({"name":"x","origin":{"lat":22.5,"lon":113.9},"area":{"type":"rectangle"},"fleet":[0]})).unwrap_err();
        assert_eq!(e.field, "fleet");
        let hole = serde_json::json!({"type":"Polygon","coordinates":[square(113.9, 22.5, 0.001), square(113.9002, 22.5002, 0.0001)]});
        assert!(bad(hole).unwrap_err().message.contains("holes"));
    }
}
