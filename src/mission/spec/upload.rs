//! Uploads in the formats operators have: our JSON, GeoJSON (a Feature, a
//! FeatureCollection or a bare Polygon) and QGroundControl `.plan` files.

use serde::Deserialize;
use serde_json::Value;

use super::foreign::{choose_geojson, choose_plan};
use super::{AreaSpec, FleetSpec, GuidanceStyle, MissionSpec, SpecError};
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
    let v: Value =
        serde_json::from_slice(body).map_err(|e| SpecError::syntax(format!("not JSON: {e}")))?;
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
    let found = choose_geojson(v, opts.feature, opts.part)?;
    let props = found.properties;
    let coordinates = ring_of(&found.rings[0], "geometry.coordinates", false)?;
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

fn from_plan(v: &Value, feature: Option<usize>) -> Result<MissionSpec, SpecError> {
    let (poly, field) = choose_plan(v, feature)?;
    let poly = &poly;
    // QGC writes [lat, lon] and leaves rings open
    let coordinates = ring_of(poly, field, true)?;
    Ok(MissionSpec::static_polygon(
        "QGroundControl plan",
        coordinates,
    ))
}
