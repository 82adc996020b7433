//! KML polygons, as QGroundControl and Mission Planner import them and as
//! Google Earth and QGIS export them: every `<Polygon>` of every
//! `<Placemark>` (in `<MultiGeometry>` too), its `<outerBoundaryIs>` and
//! `<innerBoundaryIs>` rings (islands), turned into the GeoJSON
//! FeatureCollection the GeoJSON path takes — one feature per placemark,
//! named by its `<name>` — so feature choice, holes and refusals are one.

use quick_xml::Reader;
use quick_xml::events::Event;
use serde_json::{Value, json};

use super::SpecError;

/// The most vertices a KML upload may carry (the body limit bounds it
/// too; this keeps a hostile file from building a huge geometry).
const MAX_VERTICES: usize = 200_000;

/// A KML document after text that is not XML (a header line, a mail
/// client's preamble): where it starts, to say so instead of "not JSON".
pub fn misplaced_xml(body: &[u8]) -> Option<String> {
    let head = &body[..body.len().min(4096)];
    let at = head.windows(5).position(|w| {
        w == b"<?xml" || w.eq_ignore_ascii_case(b"<kml ") || w.eq_ignore_ascii_case(b"<kml>")
    })?;
    let first: String = String::from_utf8_lossy(&head[..at])
        .lines()
        .next()
        .unwrap_or("")
        .chars()
        .take(60)
        .collect();
    Some(format!(
        "KML: not well-formed XML: the document starts at byte {at}, after text that is not XML ({first:?}); a KML file starts with <?xml or <kml"
    ))
}

/// Whether `body` looks like XML (KML): its first non-blank byte is `<`.
pub fn looks_like_xml(body: &[u8]) -> bool {
    let body = body.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(body);
    body.iter()
        .find(|b| !b.is_ascii_whitespace())
        .is_some_and(|&b| b == b'<')
}

/// One placemark being read.
#[derive(Default)]
struct Placemark {
    name: Option<String>,
    /// Polygons: outer ring first, then holes; `[lon, lat]`.
    polygons: Vec<Vec<Vec<[f64; 2]>>>,
}

/// A KML document as a GeoJSON FeatureCollection of its polygon placemarks.
pub fn to_geojson(body: &[u8]) -> Result<Value, SpecError> {
    let text =
        std::str::from_utf8(body).map_err(|e| SpecError::syntax(format!("KML: not UTF-8: {e}")))?;
    let mut reader = Reader::from_str(text);
    // (not trimmed: a text is split at every entity, `Lac d&apos;Annecy
    // &amp; Port` into five events, and trimming each lost its spaces)
    let mut path: Vec<String> = Vec::new();
    let mut features = Vec::new();
    let mut current: Option<Placemark> = None;
    let (mut other, mut vertices, mut root) = (0usize, 0usize, None::<String>);
    let mut placemarks = 0usize;
    // the whole text of the element being read in a placemark, entities
    // and CDATA too (only the last piece was read: `Lac d&apos;Annecy
    // &amp; Port` became "Port")
    let mut text = String::new();
    loop {
        let event = reader.read_event().map_err(|e| {
            SpecError::syntax(format!(
                "KML: not well-formed XML at byte {}: {e}",
                reader.buffer_position()
            ))
        })?;
        match event {
            Event::Start(s) => {
                text.clear();
                let tag = String::from_utf8_lossy(s.local_name().as_ref()).to_string();
                root.get_or_insert_with(|| tag.clone());
                match tag.as_str() {
                    "Placemark" => {
                        placemarks += 1;
                        current = Some(Placemark::default());
                    }
                    "Polygon" => {
                        if let Some(p) = current.as_mut() {
                            p.polygons.push(Vec::new());
                        }
                    }
                    "Point" | "LineString" | "Model" | "Track" => other += 1,
                    _ => {}
                }
                path.push(tag);
            }
            Event::End(_) => {
                if let Some(p) = current.as_mut()
                    && !text.trim().is_empty()
                {
                    vertices += on_text(p, &path, text.trim(), features.len())?;
                }
                text.clear();
                if vertices > MAX_VERTICES {
                    return Err(SpecError::new(
                        "area",
                        format!("KML: more than {MAX_VERTICES} vertices"),
                    ));
                }
                if path.pop().as_deref() == Some("Placemark")
                    && let Some(p) = current.take()
                {
                    push_feature(&mut features, p);
                }
            }
            Event::Text(t) if current.is_some() => {
                text.push_str(
                    &t.decode()
                        .map_err(|e| SpecError::syntax(format!("KML: {e}")))?,
                );
            }
            Event::CData(t) if current.is_some() => {
                text.push_str(
                    &t.decode()
                        .map_err(|e| SpecError::syntax(format!("KML: {e}")))?,
                );
            }
            Event::GeneralRef(r) if current.is_some() => push_ref(&mut text, &r)?,
            Event::Eof => break,
            _ => {}
        }
    }
    collected(root, features, placemarks, other)
}

/// The placemarks read, as a FeatureCollection; refused, saying what was
/// found, when the file is not KML or has no polygon.
fn collected(
    root: Option<String>,
    features: Vec<Value>,
    placemarks: usize,
    other: usize,
) -> Result<Value, SpecError> {
    if root.as_deref() != Some("kml") {
        return Err(SpecError::syntax(format!(
            "an XML upload must be KML (<kml> root), found <{}>; also accepted: our mission JSON, GeoJSON, a QGroundControl .plan",
            root.unwrap_or_default()
        )));
    }
    if features.is_empty() {
        return Err(SpecError::new(
            "area",
            format!(
                "no Polygon placemark in the KML (found {placemarks} placemark(s): {other} point/line/model, {} without any geometry); the area must be a Polygon, with holes for islands",
                placemarks.saturating_sub(other)
            ),
        ));
    }
    Ok(json!({"type": "FeatureCollection", "features": features}))
}

/// An entity or character reference in a placemark's text, resolved onto
/// `text`: the five XML entities and `&#…;` (a KML file has no others).
fn push_ref(text: &mut String, r: &quick_xml::events::BytesRef<'_>) -> Result<(), SpecError> {
    let bad = |e: &dyn std::fmt::Display| SpecError::syntax(format!("KML: {e}"));
    if let Some(c) = r.resolve_char_ref().map_err(|e| bad(&e))? {
        text.push(c);
        return Ok(());
    }
    let name = r.decode().map_err(|e| bad(&e))?;
    let Some(s) = quick_xml::escape::resolve_predefined_entity(&name) else {
        let shown: String = name.chars().take(40).collect();
        return Err(bad(&format!("unknown entity &{shown};")));
    };
    text.push_str(s);
    Ok(())
}

/// The text of an element inside a placemark: its name, or a polygon
/// ring's coordinates (the outer ring first). Returns the vertices added.
fn on_text(
    p: &mut Placemark,
    path: &[String],
    s: &str,
    feature: usize,
) -> Result<usize, SpecError> {
    let leaf = path.last().map(String::as_str);
    let parent = path.iter().rev().nth(1).map(String::as_str);
    if leaf == Some("name") && parent == Some("Placemark") {
        // (its lines and indents one space: a name wrapped in the file)
        let words: Vec<&str> = s.split_whitespace().collect();
        p.name = Some(words.join(" ").chars().take(200).collect());
        return Ok(0);
    }
    if leaf != Some("coordinates") || !path.iter().any(|t| t == "Polygon") {
        return Ok(0);
    }
    let Some(poly) = p.polygons.last_mut() else {
        return Ok(0);
    };
    let ring = coordinates(s, feature)?;
    let n = ring.len();
    if path.iter().any(|t| t == "outerBoundaryIs") {
        poly.insert(0, ring);
    } else {
        poly.push(ring);
    }
    Ok(n)
}

fn push_feature(features: &mut Vec<Value>, p: Placemark) {
    let polys: Vec<Vec<Vec<[f64; 2]>>> = p.polygons.into_iter().filter(|r| !r.is_empty()).collect();
    let geometry = match polys.len() {
        0 => return,
        1 => json!({"type": "Polygon", "coordinates": polys[0]}),
        _ => json!({"type": "MultiPolygon", "coordinates": polys}),
    };
    let mut props = serde_json::Map::new();
    if let Some(n) = p.name {
        props.insert("name".into(), Value::String(n));
    }
    features.push(json!({"type": "Feature", "properties": props, "geometry": geometry}));
}

/// `lon,lat[,alt]` tuples separated by white space.
fn coordinates(s: &str, feature: usize) -> Result<Vec<[f64; 2]>, SpecError> {
    s.split_whitespace()
        .enumerate()
        .map(|(k, t)| {
            let mut it = t.split(',').map(str::parse::<f64>);
            match (it.next(), it.next()) {
                (Some(Ok(lon)), Some(Ok(lat))) if lon.is_finite() && lat.is_finite() => {
                    Ok([lon, lat])
                }
                _ => Err(SpecError::new(
                    "area",
                    format!(
                        "KML placemark {feature}: coordinate {k} is {t:?}, expected lon,lat[,alt]"
                    ),
                )),
            }
        })
        .collect()
}
