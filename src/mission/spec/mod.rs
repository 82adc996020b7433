//! What an operator uploads: a mission's name, area (the growing rectangle
//! of PLANNER.md or a polygon), fleet, planner parameters, method and
//! guidance style — from our JSON, a GeoJSON Polygon Feature, or a
//! QGroundControl `.plan` file — and its validation, with errors that name
//! the field.

use serde::{Deserialize, Serialize};
use serde_json::Value;
use thiserror::Error;

mod area;
mod foreign;
mod kml;
mod upload;
pub mod water;

use crate::geo::{LatLon, LocalFrame};
use crate::planner::grid::{Area, WaterMap};
use crate::planner::{Extent, Method, PlannerConfig, Vec2};
use area::{bounding_extent, check_growth, check_latlon, polygon_frame, water_shape};
pub use upload::{UploadOptions, parse_upload};
pub use water::{
    DEFAULT_SHORE_MARGIN_M, KeepOut, MIN_CLAIMABLE_SHARE, WaterShape, check_water_left, water_left,
};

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
    /// A polygon of water, GeoJSON order `[lon, lat]` (closed or open
    /// ring), less its `holes` (islands) and `keep_out` zones, growing about
    /// its centroid from `initial_scale` at `growth_rate` per second (0 =
    /// static at full size) — within the water.
    Polygon {
        coordinates: Vec<[f64; 2]>,
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        holes: Vec<Vec<[f64; 2]>>,
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        keep_out: Vec<KeepOut>,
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
    /// A start refuses boats farther than this from the area, m; default
    /// [`DEFAULT_MAX_DISTANCE_M`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_distance_m: Option<f64>,
    /// How far boats keep from the shore, islands and keep-out zones of a
    /// polygon area, m; default [`DEFAULT_SHORE_MARGIN_M`]. Water nearer the
    /// shore is covered by sensing from farther out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shore_margin: Option<f64>,
    /// The boats' own geofence for the run: at start each boat's own fence
    /// is read and kept, ours (the water's outline to stay in, its islands
    /// and keep-out zones to stay out of) is uploaded, read back and
    /// enabled, and at the end the boat's own is put back. Left out: on
    /// for a polygon area, on the boats that take it (the `fence` event
    /// names the others and why). `true`: for any area, and a boat that
    /// does not take it fails the start. `false`: no fence.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fence: Option<bool>,
}

/// How far from the area a boat may be when a mission starts, m.
pub const DEFAULT_MAX_DISTANCE_M: f64 = 2_000.0;

fn default_method() -> Method {
    Method::BEST
}

/// A validated mission, ready to build a planner.
#[derive(Clone, Debug)]
pub struct Resolved {
    pub spec: MissionSpec,
    pub cfg: PlannerConfig,
    pub frame: LocalFrame,
    /// The polygon's outline in local metres (None for the rectangle).
    pub ring: Option<Vec<Vec2>>,
    /// The polygon's water: the outline less islands and keep-out zones.
    pub water: Option<WaterShape>,
    pub initial_scale: f64,
    pub growth_rate: f64,
}

impl Resolved {
    /// The area on its grid, at t = 0.
    pub fn area(&self) -> Area {
        match (&self.ring, &self.water) {
            (Some(r), Some(w)) => {
                let geom = crate::planner::grid::ring_grid(r, self.cfg.cell);
                // seeable: what a boat on navigable water may claim, at the
                // accuracy the swath is planned for (water only the whole
                // sensor reaches would be counted and never claimed)
                let sight = self.cfg.planned_claim_radius();
                let map = WaterMap::new(geom, &w.rings(), self.navigable_margin(), sight);
                Area::water(
                    std::sync::Arc::new(map),
                    r,
                    self.initial_scale,
                    self.growth_rate,
                )
            }
            (Some(r), None) => {
                Area::polygon(self.cfg.cell, r, self.initial_scale, self.growth_rate)
            }
            _ => Area::from_config(&self.cfg),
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
    /// How far `p` is from the final area (0 inside), m.
    pub fn distance_to_area(&self, p: LatLon) -> f64 {
        let (e, n) = self.frame.to_local(p);
        let q = Vec2::new(e, n);
        if let Some(w) = &self.water {
            return w.distance(q);
        }
        let ring = self.final_ring();
        if crate::planner::grid::point_in_polygon(q, &ring) {
            return 0.0;
        }
        (q - nearest_on_ring(&ring, q)).norm()
    }

    /// The final area's outline in the local frame (the polygon, or the
    /// final rectangle about the origin).
    pub fn final_ring(&self) -> std::borrow::Cow<'_, [Vec2]> {
        if let Some(r) = &self.ring {
            return std::borrow::Cow::Borrowed(r);
        }
        let (w, h) = (self.cfg.area_final.w / 2.0, self.cfg.area_final.h / 2.0);
        std::borrow::Cow::Owned(vec![
            Vec2::new(-w, -h),
            Vec2::new(w, -h),
            Vec2::new(w, h),
            Vec2::new(-w, h),
        ])
    }

    /// Whether local point `p` is on the mission's water (inside the
    /// rectangle; inside the polygon and outside its islands and keep-outs).
    pub fn on_water(&self, p: Vec2) -> bool {
        match &self.water {
            Some(w) => w.contains(p),
            None => crate::planner::grid::point_in_polygon(p, &self.final_ring()),
        }
    }

    /// The point of the area's edge (shore, island, keep-out, rectangle
    /// side) nearest local point `p`.
    pub fn nearest_edge(&self, p: Vec2) -> Vec2 {
        match &self.water {
            Some(w) => w.nearest_edge(p),
            None => nearest_on_ring(&self.final_ring(), p),
        }
    }

    /// The farthest a boat may be from the area at a start, m.
    pub fn max_distance_m(&self) -> f64 {
        self.spec.max_distance_m.unwrap_or(DEFAULT_MAX_DISTANCE_M)
    }
}

/// The point of a closed ring's edges nearest to `p`.
pub fn nearest_on_ring(ring: &[Vec2], p: Vec2) -> Vec2 {
    let mut best = (f64::INFINITY, p);
    for k in 0..ring.len() {
        let (a, b) = (ring[k], ring[(k + 1) % ring.len()]);
        let ab = b - a;
        let t = if ab.norm_squared() > 0.0 {
            ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let q = a + ab * t;
        let d = (q - p).norm();
        if d < best.0 {
            best = (d, q);
        }
    }
    best.1
}

impl Resolved {
    /// The planner's estimated work per control tick for `boats` boats, in
    /// seconds of one core (release build). A cost model fitted to
    /// `cargo bench --bench planner` (issue 15's figures): sensing and
    /// merging scale with the sensor footprint and the changed words;
    /// `cells`/`central` search the cells whose cost bound can still win (a
    /// window of about 2·k_gain on a side about each boat) and skip covered
    /// words; `central`'s lanes recount their runs (lanes × rows); the
    /// safety filter, at worst (a bunched crowd, every boat rolling out all
    /// 48 candidates), costs a rollout step (fitted to the Euler model's
    /// ten sub-steps; the closed-form step is cheaper, so this errs high)
    /// against up to 9 neighbours and their stopping paths per candidate.
    pub fn tick_work_s(&self, boats: usize) -> f64 {
        let cfg = &self.cfg;
        let n = boats.max(1) as f64;
        let (nx, ny) = (
            (cfg.area_final.w / cfg.cell).ceil(),
            (cfg.area_final.h / cfg.cell).ceil(),
        );
        let cells = nx * ny;
        let footprint = std::f64::consts::PI * (cfg.d_s / cfg.cell).powi(2);
        let mut ns = n * footprint * 20.0 + cells / 64.0 * 2.0;
        if matches!(self.spec.method, Method::Cells | Method::Central) {
            let window = (2.0 * crate::planner::cells::K_GAIN / cfg.cell).powi(2);
            ns += n * (window.min(cells) * 2.0 + cells / 64.0);
        }
        if matches!(self.spec.method, Method::Central) {
            let lanes = (cfg.area_final.w.max(cfg.area_final.h) / (2.0 * cfg.d_s)).ceil();
            ns += lanes * nx.max(ny) * 1.0;
        }
        if cfg.safety.unwrap_or(true) && boats > 1 {
            let steps = (cfg.safety_horizon / cfg.dt).round();
            let k = (n - 1.0).min(crate::planner::FILTER_NEAREST as f64);
            ns += n * 48.0 * steps * (40.0 + 2.0 * 2.0 * k);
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
    /// A mission over `area` with every other field at its default (all
    /// boats, the best method, position guidance).
    pub fn new(name: &str, origin: Option<LatLon>, area: AreaSpec) -> Self {
        MissionSpec {
            name: name.into(),
            origin,
            area,
            fleet: FleetSpec::All,
            planner: Default::default(),
            method: Method::BEST,
            completion: None,
            guidance: GuidanceStyle::Position,
            stall_s: None,
            max_distance_m: None,
            shore_margin: None,
            fence: None,
        }
    }

    /// A static polygon mission with every other field at its default
    /// (what a foreign file gives before its properties or query options).
    pub fn static_polygon(name: &str, coordinates: Vec<[f64; 2]>) -> Self {
        let area = AreaSpec::Polygon {
            coordinates,
            holes: Vec::new(),
            keep_out: Vec::new(),
            initial_scale: 1.0,
            growth_rate: 0.0,
        };
        MissionSpec::new(name, None, area)
    }

    /// Validates everything and resolves the planner configuration.
    pub fn resolve(&self) -> Result<Resolved, SpecError> {
        if self.name.trim().is_empty() || self.name.len() > 200 {
            return Err(SpecError::new("name", "must be 1 to 200 characters"));
        }
        // (a name is shown in the console, the logs and exports: a CR, LF,
        // ESC or NUL in it forged log lines, a bidirectional override would
        // disguise it)
        if let Some(c) = self
            .name
            .chars()
            .find(|&c| c.is_control() || crate::logging::is_bidi_control(c))
        {
            return Err(SpecError::new(
                "name",
                format!(
                    "must not contain control characters (found {})",
                    c.escape_unicode()
                ),
            ));
        }
        let mut cfg = self.planner_config()?;
        self.check_fleet()?;
        let (frame, ring, water, s0, rate) = match &self.area {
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
                (LocalFrame::new(origin), None, None, 1.0, 0.0)
            }
            AreaSpec::Polygon {
                coordinates,
                holes,
                keep_out,
                initial_scale,
                growth_rate,
            } => {
                check_growth(*initial_scale, *growth_rate)?;
                let (frame, ring) = polygon_frame(self.origin, coordinates, &cfg)?;
                // the planner's rectangle fields describe the bounding box
                cfg.area_final = bounding_extent(&ring)?;
                cfg.area_initial = cfg.area_final;
                cfg.growth = 0.0;
                let margin = self.shore_margin.unwrap_or(DEFAULT_SHORE_MARGIN_M);
                let water = water_shape(&frame, ring.clone(), holes, keep_out, &cfg, margin)?;
                (frame, Some(ring), Some(water), *initial_scale, *growth_rate)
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
            water,
            initial_scale: s0,
            growth_rate: rate,
        })
    }

    /// The planner settings: defaults with the mission's `planner` fields
    /// over them (an unknown name is refused), its completion and stall time.
    fn planner_config(&self) -> Result<PlannerConfig, SpecError> {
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
        if let Some(d) = self.max_distance_m
            && !(d.is_finite() && (10.0..=100_000.0).contains(&d))
        {
            return Err(SpecError::new(
                "max_distance_m",
                format!("{d} must be in [10, 100000] m"),
            ));
        }
        Ok(cfg)
    }

    /// A listed fleet: not empty, vehicle ids only, none twice.
    fn check_fleet(&self) -> Result<(), SpecError> {
        let FleetSpec::Ids(ids) = &self.fleet else {
            return Ok(());
        };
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
        Ok(())
    }
}

#[cfg(test)]
#[path = "tests.rs"]
mod tests;
