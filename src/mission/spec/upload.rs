//! Uploads in the formats operators have: our JSON, GeoJSON (a Feature, a
//! FeatureCollection or a bare Polygon) and QGroundControl `.plan` files.

use serde::Deserialize;
use serde_json::Value;

use super::foreign::{PlanRing, check_crs, choose_geojson, choose_plan};
use super::{AreaSpec, FleetSpec, GuidanceStyle, KeepOut, MissionSpec, SpecError};
use crate::planner::Method;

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
    /// Which feature of a FeatureCollection (or inclusion polygon of a
    /// `.plan`) is the area, from 0, when there are several.
    pub feature: Option<usize>,
    /// Which part of a MultiPolygon, from 0, when there are several.
    pub part: Option<usize>,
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
    let v: Value = if super::kml::looks_like_xml(body) {
        super::kml::to_geojson(body)?
    } else {
        serde_json::from_slice(body).map_err(|e| match super::kml::misplaced_xml(body) {
            Some(m) => SpecError::syntax(m),
            None => SpecError::syntax(format!("not JSON: {e}")),
        })?
    };
    let Value::Object(obj) = &v else {
        return Err(SpecError::syntax("expected a JSON object"));
    };
    let kind = obj.get("type").and_then(Value::as_str);
    let mut spec = if obj.get("fileType").and_then(Value::as_str) == Some("Plan") {
        from_plan(&v, opts.feature)?
    } else if matches!(
        kind,
        Some("Feature" | "FeatureCollection" | "Polygon" | "MultiPolygon" | "GeometryCollection")
    ) {
        from_geojson(&v, opts)?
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

fn from_geojson(v: &Value, opts: &UploadOptions) -> Result<MissionSpec, SpecError> {
    check_crs(v)?;
    let found = choose_geojson(v, opts.feature, opts.part)?;
    let props = found.properties;
    let coordinates = ring_of(&found.rings[0], "geometry.coordinates", false)?;
    let holes = found.rings[1..]
        .iter()
        .map(|h| ring_of(h, "geometry.coordinates (hole)", false))
        .collect::<Result<Vec<_>, _>>()?;
    let mut spec = MissionSpec::static_polygon("Uploaded area", coordinates);
    if let AreaSpec::Polygon { holes: h, .. } = &mut spec.area {
        *h = holes;
    }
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
                | "stall_s" | "shore_margin" | "fence" | "max_distance_m" => {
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

fn from_plan(v: &Value, feature: Option<usize>) -> Result<MissionSpec, SpecError> {
    let plan = choose_plan(v, feature)?;
    // QGC writes [lat, lon] and leaves rings open
    let coordinates = match &plan.ring {
        PlanRing::Polygon(poly) => ring_of(poly, plan.field, true)?,
        PlanRing::Circle(centre, r) => circle_ring(*centre, *r, plan.field)?,
    };
    let mut keep_out = Vec::new();
    for p in &plan.exclusion_polygons {
        keep_out.push(KeepOut::Polygon {
            coordinates: ring_of(p, "geoFence.polygons[] (exclusion)", true)?,
        });
    }
    for &([lat, lon], radius_m) in &plan.exclusion_circles {
        keep_out.push(KeepOut::Circle {
            center: [lon, lat],
            radius_m,
        });
    }
    let mut spec = MissionSpec::static_polygon("QGroundControl plan", coordinates);
    if let AreaSpec::Polygon { keep_out: k, .. } = &mut spec.area {
        *k = keep_out;
    }
    Ok(spec)
}

/// An inclusion circle (`[lat, lon]` centre, radius m) as a 64-gon of
/// `[lon, lat]` vertices on the circle: inscribed, so the water never
/// exceeds the fence.
fn circle_ring(centre: [f64; 2], r: f64, field: &str) -> Result<Vec<[f64; 2]>, SpecError> {
    let c = crate::geo::LatLon::new(centre[0], centre[1]);
    if !(c.is_valid() && r.is_finite() && r > 0.0 && r <= super::MAX_EXTENT_M) {
        return Err(SpecError::new(
            field,
            format!(
                "a circle of radius {r} m about ({}, {}) is not an area",
                centre[0], centre[1]
            ),
        ));
    }
    let frame = crate::geo::LocalFrame::new(c);
    Ok((0..64)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 64.0;
            let g = frame.to_global(r * a.cos(), r * a.sin());
            [g.lon, g.lat]
        })
        .collect())
}
