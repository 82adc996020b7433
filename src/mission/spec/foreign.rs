//! Areas in other tools' files: GeoJSON (Polygon, MultiPolygon, Feature,
//! FeatureCollection, GeometryCollection, as QGIS, ogr2ogr and OSM tools
//! export them) and QGroundControl `.plan` geofences and surveys. What can
//! be a mission area is found and listed; when there is more than one, the
//! operator chooses (`?feature=K`, `?part=K`). Holes are islands; a plan's
//! exclusion polygons and circles are keep-out zones; an inclusion circle is
//! circular water — nothing that changes where boats may go is dropped.

use serde_json::Value;

use super::SpecError;

/// One polygon found in an upload: where it is, its rings (outer first,
/// `[lon, lat]` as given; never none), and the properties of its feature —
/// borrowed from the upload, so that a file of many parts costs a few words
/// a part, not a copy of its properties each (a 962 KB Feature of 150 000
/// empty parts and 500 KB of properties asked for 75 GB).
#[derive(Clone, Copy, Debug)]
pub struct Found<'a> {
    pub feature: usize,
    pub part: usize,
    pub rings: &'a [Value],
    pub properties: Option<&'a Value>,
}

/// The polygons of a GeoJSON object, and the other geometry types seen
/// (an empty Polygon among them: it has no outline to be an area).
fn polygons<'a>(
    v: &'a Value,
    feature: usize,
    props: Option<&'a Value>,
    out: &mut Vec<Found<'a>>,
    other: &mut Vec<String>,
) {
    let kind = v.get("type").and_then(Value::as_str).unwrap_or("(no type)");
    let mut found = |part: usize, rings: &'a Value, what: &str| match rings.as_array() {
        Some(rings) if !rings.is_empty() => out.push(Found {
            feature,
            part,
            rings,
            properties: props,
        }),
        _ => other.push(format!("empty {what}")),
    };
    match kind {
        "Polygon" => match v.get("coordinates") {
            Some(rings) => found(0, rings, "Polygon"),
            None => other.push("Polygon without coordinates".into()),
        },
        "MultiPolygon" => {
            let parts = v.get("coordinates").and_then(Value::as_array);
            for (part, p) in parts.into_iter().flatten().enumerate() {
                found(part, p, "MultiPolygon part");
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

/// A GeoJSON file's legacy `crs` member (GeoJSON 2008; QGIS and ogr2ogr
/// still write it): WGS 84 longitude/latitude (CRS84, EPSG:4326) is
/// taken, anything else is refused naming it — its numbers are not
/// degrees, and reading them as such would put the area anywhere.
pub fn check_crs(v: &Value) -> Result<(), SpecError> {
    let Some(crs) = v.get("crs").filter(|c| !c.is_null()) else {
        return Ok(());
    };
    let name = crs
        .pointer("/properties/name")
        .and_then(Value::as_str)
        .unwrap_or("(unnamed)");
    let n = name.to_ascii_uppercase();
    // urn:ogc:def:crs:OGC:1.3:CRS84, OGC:CRS84, EPSG:4326, …EPSG::4326
    if n.ends_with("CRS84") || n.ends_with("CRS:84") || n.ends_with(":4326") {
        return Ok(());
    }
    let shown: String = name.chars().take(80).collect();
    Err(SpecError::new(
        "crs",
        format!(
            "the coordinates are in {shown:?}, not WGS 84 longitude/latitude; export the area in EPSG:4326 (QGIS: Export › Save Features As…, CRS EPSG:4326; ogr2ogr -t_srs EPSG:4326 out.geojson in.geojson)"
        ),
    ))
}

/// How many of an upload's polygons an error lists.
const LISTED: usize = 12;

/// The one polygon of a GeoJSON upload a mission can take (its holes are
/// islands): the only one, or the one `feature` / `part` choose. Refused,
/// naming what was found: none, several without a choice, a choice that is
/// not there.
pub fn choose_geojson(
    v: &Value,
    feature: Option<usize>,
    part: Option<usize>,
) -> Result<Found<'_>, SpecError> {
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
    // (the first few: an upload may hold a hundred thousand)
    let listing = || {
        let mut l = found
            .iter()
            .take(LISTED)
            .map(|f| format!("feature {} part {}", f.feature, f.part))
            .collect::<Vec<_>>()
            .join(", ");
        if found.len() > LISTED {
            l.push_str(&format!(", … ({} in all)", found.len()));
        }
        l
    };
    let one = match picked.as_slice() {
        [one] => **one,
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
    Ok(one)
}

/// What a `.plan` says of the water: the area's ring (`[lat, lon]` as QGC
/// writes them) and where it came from, and its keep-out zones.
#[derive(Clone, Debug)]
pub struct PlanArea {
    pub ring: PlanRing,
    pub field: &'static str,
    /// Exclusion polygons (`[lat, lon]` rings).
    pub exclusion_polygons: Vec<Value>,
    /// Exclusion circles: (`[lat, lon]` centre, radius m).
    pub exclusion_circles: Vec<([f64; 2], f64)>,
}

/// The area of a plan: a polygon, or an inclusion circle.
#[derive(Clone, Debug)]
pub enum PlanRing {
    Polygon(Value),
    Circle([f64; 2], f64),
}

fn circle_of(c: &Value, field: &str) -> Result<([f64; 2], f64), SpecError> {
    let centre = c.pointer("/circle/center").and_then(Value::as_array);
    let radius = c.pointer("/circle/radius").and_then(Value::as_f64);
    match (centre, radius) {
        (Some(a), Some(r)) if a.len() >= 2 => match (a[0].as_f64(), a[1].as_f64()) {
            (Some(lat), Some(lon)) => Ok(([lat, lon], r)),
            _ => Err(SpecError::new(field, "circle centre is not [lat, lon]")),
        },
        _ => Err(SpecError::new(
            field,
            "a circle needs {\"circle\": {\"center\": [lat, lon], \"radius\": m}}",
        )),
    }
}

/// What a `.plan` holds, for a refusal: "5 mission items (3 waypoints),
/// 0 geofence polygons, 0 circles, 2 rally points".
fn plan_contents(v: &Value, polygons: usize, circles: usize) -> String {
    let items = v
        .pointer("/mission/items")
        .and_then(Value::as_array)
        .map_or(&[][..], |a| a);
    let waypoints = items
        .iter()
        .filter(|i| i.get("command").and_then(Value::as_u64) == Some(16))
        .count();
    let complex: Vec<String> = items
        .iter()
        .filter_map(|i| i.get("complexItemType").and_then(Value::as_str))
        .map(|k| k.chars().take(40).collect())
        .collect();
    let rally = v
        .pointer("/rallyPoints/points")
        .and_then(Value::as_array)
        .map_or(0, Vec::len);
    let complex = if complex.is_empty() {
        String::new()
    } else {
        format!(", complex items: {}", tally(&complex))
    };
    format!(
        "{} mission item(s) ({waypoints} waypoint(s)){complex}, {polygons} geofence polygon(s), {circles} circle(s), {rally} rally point(s)",
        items.len()
    )
}

/// A plan without an inclusion fence: its (first) survey polygon, or a
/// refusal listing what the plan holds.
fn survey_polygon(
    v: &Value,
    polygons: usize,
    circles: usize,
) -> Result<(PlanRing, &'static str), SpecError> {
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
                format!(
                    "no inclusion geofence polygon or circle and no survey polygon in the plan (found: {}); draw the water as a geofence inclusion polygon or a survey in QGroundControl",
                    plan_contents(v, polygons, circles)
                ),
            )
        })?;
    Ok((PlanRing::Polygon(survey.clone()), "mission.items[].polygon"))
}

/// The area of a `.plan`: its one inclusion geofence polygon or circle
/// (`feature` chooses among several), else its one survey polygon, with
/// every exclusion polygon and circle as a keep-out zone.
pub fn choose_plan(v: &Value, feature: Option<usize>) -> Result<PlanArea, SpecError> {
    let polys: &[Value] = v
        .pointer("/geoFence/polygons")
        .and_then(Value::as_array)
        .map_or(&[], |a| a);
    let circles: &[Value] = v
        .pointer("/geoFence/circles")
        .and_then(Value::as_array)
        .map_or(&[], |a| a);
    let inclusion = |x: &Value| x.get("inclusion").and_then(Value::as_bool).unwrap_or(true);
    let mut exclusion_polygons = Vec::new();
    for p in polys.iter().filter(|p| !inclusion(p)) {
        let ring = p.get("polygon").cloned().ok_or_else(|| {
            SpecError::new("geoFence.polygons", "an exclusion without its \"polygon\"")
        })?;
        exclusion_polygons.push(ring);
    }
    let exclusion_circles = circles
        .iter()
        .filter(|c| !inclusion(c))
        .map(|c| circle_of(c, "geoFence.circles"))
        .collect::<Result<Vec<_>, _>>()?;
    let mut inclusions: Vec<(PlanRing, &'static str)> = Vec::new();
    for p in polys.iter().filter(|p| inclusion(p)) {
        if let Some(r) = p.get("polygon") {
            inclusions.push((PlanRing::Polygon(r.clone()), "geoFence.polygons[].polygon"));
        }
    }
    // geofence version 1 (QGC before 3.4, still in old files): one
    // inclusion polygon under "polygon"
    if let Some(r) = v
        .pointer("/geoFence/polygon")
        .filter(|r| r.as_array().is_some_and(|a| !a.is_empty()))
    {
        inclusions.push((PlanRing::Polygon(r.clone()), "geoFence.polygon"));
    }
    for c in circles.iter().filter(|c| inclusion(c)) {
        let (centre, r) = circle_of(c, "geoFence.circles")?;
        inclusions.push((PlanRing::Circle(centre, r), "geoFence.circles[]"));
    }
    let (ring, field) = match (inclusions.len(), feature) {
        (0, _) => survey_polygon(v, polys.len(), circles.len())?,
        (1, None | Some(0)) => inclusions.swap_remove(0),
        (n, Some(k)) if k < n => inclusions.swap_remove(k),
        (n, Some(k)) => {
            return Err(SpecError::new(
                "feature",
                format!(
                    "the plan has {n} inclusion polygon(s) and circle(s); ?feature={k} is not one (polygons first, then circles)"
                ),
            ));
        }
        (n, None) => {
            return Err(SpecError::new(
                "geoFence",
                format!(
                    "{n} inclusion polygons and circles: several water bodies in one mission are not supported yet; choose one with ?feature=K (polygons first, then circles)"
                ),
            ));
        }
    };
    Ok(PlanArea {
        ring,
        field,
        exclusion_polygons,
        exclusion_circles,
    })
}
