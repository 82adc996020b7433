//! Areas in other tools' files: GeoJSON (Polygon, MultiPolygon, Feature,
//! FeatureCollection, GeometryCollection, as QGIS, ogr2ogr and OSM tools
//! export them) and QGroundControl `.plan` geofences and surveys. What can
//! be a mission area is found and listed; when there is more than one, the
//! operator chooses (`?feature=K`, `?part=K`); what the mission cannot honour
//! yet (holes, keep-out zones, circles) is refused with what was found —
//! nothing that changes where boats may go is dropped silently.

use serde_json::Value;

use super::SpecError;

/// One polygon found in an upload: where it is, its rings (outer first,
/// `[lon, lat]` as given), and the properties of its feature.
#[derive(Clone, Debug)]
pub struct Found {
    pub feature: usize,
    pub part: usize,
    pub rings: Vec<Value>,
    pub properties: Option<Value>,
}

/// The polygons of a GeoJSON object, and the other geometry types seen.
fn polygons(
    v: &Value,
    feature: usize,
    props: Option<&Value>,
    out: &mut Vec<Found>,
    other: &mut Vec<String>,
) {
    let kind = v.get("type").and_then(Value::as_str).unwrap_or("(no type)");
    let coords = || v.get("coordinates").and_then(Value::as_array);
    match kind {
        "Polygon" => {
            if let Some(rings) = coords() {
                out.push(Found {
                    feature,
                    part: 0,
                    rings: rings.clone(),
                    properties: props.cloned(),
                });
            }
        }
        "MultiPolygon" => {
            for (part, p) in coords().into_iter().flatten().enumerate() {
                if let Some(rings) = p.as_array() {
                    out.push(Found {
                        feature,
                        part,
                        rings: rings.clone(),
                        properties: props.cloned(),
                    });
                }
            }
        }
        "GeometryCollection" => {
            for g in v
                .get("geometries")
                .and_then(Value::as_array)
                .into_iter()
                .flatten()
            {
                polygons(g, feature, props, out, other);
            }
        }
        "Feature" => match v.get("geometry") {
            Some(g) if !g.is_null() => polygons(g, feature, v.get("properties"), out, other),
            _ => other.push("Feature without geometry".into()),
        },
        "FeatureCollection" => {
            for (k, f) in v
                .get("features")
                .and_then(Value::as_array)
                .into_iter()
                .flatten()
                .enumerate()
            {
                polygons(f, k, None, out, other);
            }
        }
        k => other.push(k.to_string()),
    }
}

/// "LineString ×2, Point"
fn tally(kinds: &[String]) -> String {
    let mut counts: Vec<(String, usize)> = Vec::new();
    for k in kinds {
        match counts.iter_mut().find(|(n, _)| n == k) {
            Some(c) => c.1 += 1,
            None => counts.push((k.clone(), 1)),
        }
    }
    counts
        .iter()
        .map(|(k, n)| {
            if *n > 1 {
                format!("{k} ×{n}")
            } else {
                k.clone()
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

const ACCEPTED: &str = "a mission area is a GeoJSON Polygon or MultiPolygon (bare, in a Feature or a FeatureCollection), a QGroundControl .plan, or our mission JSON";

/// The one polygon of a GeoJSON upload a mission can take: the only one,
/// or the one `feature` / `part` choose. Refused, naming what was found:
/// none, several without a choice, a choice that is not there, holes.
pub fn choose_geojson(
    v: &Value,
    feature: Option<usize>,
    part: Option<usize>,
) -> Result<Found, SpecError> {
    let (mut found, mut other) = (Vec::new(), Vec::new());
    polygons(v, 0, None, &mut found, &mut other);
    if found.is_empty() {
        let seen = if other.is_empty() {
            "nothing".to_string()
        } else {
            tally(&other)
        };
        return Err(SpecError::new(
            "geometry",
            format!("no polygon in the upload (found: {seen}); {ACCEPTED}"),
        ));
    }
    let picked: Vec<&Found> = found
        .iter()
        .filter(|f| feature.is_none_or(|k| f.feature == k) && part.is_none_or(|k| f.part == k))
        .collect();
    let listing = || {
        found
            .iter()
            .map(|f| format!("feature {} part {}", f.feature, f.part))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let one = match picked.as_slice() {
        [one] => (*one).clone(),
        [] => {
            return Err(SpecError::new(
                "feature",
                format!(
                    "no polygon at feature {feature:?} part {part:?}; the upload has: {}",
                    listing()
                ),
            ));
        }
        many => {
            return Err(SpecError::new(
                "geometry",
                format!(
                    "{} polygons in the upload ({}): several water bodies in one mission are not supported yet; choose one with ?feature=K (and ?part=K for a MultiPolygon)",
                    many.len(),
                    listing()
                ),
            ));
        }
    };
    if one.rings.len() > 1 {
        return Err(SpecError::new(
            "geometry.coordinates",
            format!(
                "the polygon has {} hole(s) (islands or keep-out zones): holes are not supported yet, and dropping them would send boats across them; nothing was stored",
                one.rings.len() - 1
            ),
        ));
    }
    Ok(one)
}

/// The area of a `.plan`: its one inclusion geofence polygon, else its one
/// survey polygon (`[lat, lon]` as QGC writes them). Keep-out zones
/// (exclusion polygons, circles) and several inclusions are refused.
pub fn choose_plan(v: &Value, feature: Option<usize>) -> Result<(Value, &'static str), SpecError> {
    let polys: &[Value] = v
        .pointer("/geoFence/polygons")
        .and_then(Value::as_array)
        .map_or(&[], |a| a);
    let circles: &[Value] = v
        .pointer("/geoFence/circles")
        .and_then(Value::as_array)
        .map_or(&[], |a| a);
    let inclusion = |x: &Value| x.get("inclusion").and_then(Value::as_bool).unwrap_or(true);
    let exclusions = polys.iter().filter(|p| !inclusion(p)).count();
    let exclusion_circles = circles.iter().filter(|c| !inclusion(c)).count();
    if exclusions + exclusion_circles > 0 {
        return Err(SpecError::new(
            "geoFence",
            format!(
                "the plan's geofence has {exclusions} exclusion polygon(s) and {exclusion_circles} exclusion circle(s): keep-out zones are not supported yet and are never dropped silently; remove them from the plan to run without them; nothing was stored"
            ),
        ));
    }
    if circles.iter().any(inclusion) {
        return Err(SpecError::new(
            "geoFence.circles",
            "inclusion circles are not supported as a mission area yet; draw the water as a polygon",
        ));
    }
    let inclusions: Vec<&Value> = polys.iter().filter(|p| inclusion(p)).collect();
    let fence = match (inclusions.as_slice(), feature) {
        ([], _) => None,
        ([one], None | Some(0)) => Some(*one),
        (many, Some(k)) => Some(*many.get(k).ok_or_else(|| {
            SpecError::new(
                "feature",
                format!(
                    "the plan has {} inclusion polygon(s); ?feature={k} is not one",
                    many.len()
                ),
            )
        })?),
        (many, None) => {
            return Err(SpecError::new(
                "geoFence.polygons",
                format!(
                    "{} inclusion polygons: several water bodies in one mission are not supported yet; choose one with ?feature=K",
                    many.len()
                ),
            ));
        }
    };
    if let Some(p) = fence.and_then(|p| p.get("polygon")) {
        return Ok((p.clone(), "geoFence.polygons[].polygon"));
    }
    let survey = v
        .pointer("/mission/items")
        .and_then(Value::as_array)
        .and_then(|items| {
            items
                .iter()
                .find(|i| i.get("complexItemType").and_then(Value::as_str) == Some("survey"))
                .and_then(|i| i.get("polygon"))
        })
        .ok_or_else(|| {
            SpecError::new(
                "geoFence",
                "no inclusion geofence polygon and no survey polygon in the plan",
            )
        })?;
    Ok((survey.clone(), "mission.items[].polygon"))
}
