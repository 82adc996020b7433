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
    let e = bad(serde_json::json!({"name":"x","area":{"type":"rectangle"},"bogus":1})).unwrap_err();
    assert!(e.message.contains("bogus"), "{e}");
    let e = bad(serde_json::json!({"name":"x","area":{"type":"rectangle"}})).unwrap_err();
    assert_eq!(e.field, "origin");
    let e = bad(serde_json::json!({"name":"x","origin":{"lat":22.5,"lon":113.9},"area":{"type":"rectangle","final":5000},"planner":{"cell":0.5}})).unwrap_err();
    assert!(e.field.contains("cell"), "{e}");
    let e = bad(serde_json::json!({"name":"x","origin":{"lat":22.5,"lon":113.9},"area":{"type":"rectangle"},"fleet":[0]})).unwrap_err();
    assert_eq!(e.field, "fleet");
    let hole = serde_json::json!({"type":"Polygon","coordinates":[square(113.9, 22.5, 0.001), square(113.9002, 22.5002, 0.0001)]});
    assert!(bad(hole).is_ok(), "a hole is an island");
    let e = bad(serde_json::json!({"name":"x","area":{"type":"polygon","coordinates":square(113.9, 22.5, 0.001)},"shore_margin":7})).unwrap_err();
    assert_eq!(e.field, "shore_margin");
    let e = bad(serde_json::json!({"name":"x","area":{"type":"polygon","coordinates":square(113.9, 22.5, 0.001),
        "keep_out":[{"type":"circle","center":[113.9005, 22.5005],"radius_m":-1}]}})).unwrap_err();
    assert_eq!(e.field, "area.keep_out[0]");
    let e = bad(serde_json::json!({"name":"x","area":{"type":"polygon","coordinates":square(113.9, 22.5, 0.001),
        "keep_out":[{"type":"circle","center":[113.9005, 22.5005],"radius_m":500}]}})).unwrap_err();
    assert!(e.message.contains("no water is left"), "{e}");
}

/// As QGIS / ogr2ogr export a lake: a FeatureCollection of MultiPolygons
/// with a CRS member and foreign properties. One part: accepted. Several
/// parts or features: refused, naming them, unless one is chosen. A hole:
/// an island, never dropped. Nothing polygonal: the types found.
// Long on purpose: one export after another, each with its verdict.
#[test]
fn real_exports_are_taken_or_refused_by_name() {
    let lake = square(8.54, 47.37, 0.002);
    let island = square(8.5405, 47.3705, 0.0003);
    let other = square(8.56, 47.37, 0.001);
    let fc = |features: Vec<Value>| {
        serde_json::json!({"type": "FeatureCollection", "name": "lakes",
            "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:OGC:1.3:CRS84"}},
            "features": features})
    };
    let mp = |parts: Vec<Vec<Vec<[f64; 2]>>>| {
        serde_json::json!({"type": "Feature", "properties": {"osm_id": 4242, "natural": "water"},
            "geometry": {"type": "MultiPolygon", "coordinates": parts}})
    };
    let up = |v: &Value, o: &UploadOptions| parse_upload(v.to_string().as_bytes(), o);
    let none = UploadOptions::default();
    // one part, one feature: the lake
    let one = fc(vec![mp(vec![vec![lake.clone()]])]);
    let s = up(&one, &none).unwrap();
    assert!(s.resolve().is_ok());
    // two parts: refused naming them; chosen: accepted
    let two = fc(vec![mp(vec![vec![lake.clone()], vec![other.clone()]])]);
    let e = up(&two, &none).unwrap_err().to_string();
    assert!(
        e.contains("2 polygons") && e.contains("feature 0 part 1") && e.contains("?part="),
        "{e}"
    );
    let pick = UploadOptions {
        part: Some(1),
        ..Default::default()
    };
    assert!(up(&two, &pick).unwrap().resolve().is_ok());
    // two features, the second chosen
    let pair = fc(vec![
        mp(vec![vec![lake.clone()]]),
        mp(vec![vec![other.clone()]]),
    ]);
    assert!(
        up(&pair, &none)
            .unwrap_err()
            .to_string()
            .contains("?feature=")
    );
    let pick = UploadOptions {
        feature: Some(1),
        ..Default::default()
    };
    assert!(up(&pair, &pick).is_ok());
    let e = up(
        &pair,
        &UploadOptions {
            feature: Some(5),
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("feature 1 part 0"), "{e}");
    // an island: taken as a hole, and the boats' water goes around it
    let holed = fc(vec![mp(vec![vec![lake.clone(), island.clone()]])]);
    let s = up(&holed, &none).unwrap();
    let r = s.resolve().unwrap();
    let w = r.water.as_ref().unwrap();
    assert_eq!(w.holes.len(), 1);
    let (e, n) = r.frame.to_local(crate::geo::LatLon::new(47.37065, 8.54065));
    assert!(!r.on_water(Vec2::new(e, n)), "the island's middle is land");
    assert!(r.distance_to_area(crate::geo::LatLon::new(47.37065, 8.54065)) > 5.0);
    // an island reaching out of the lake: refused, naming the ring
    let out = fc(vec![mp(vec![vec![
        lake.clone(),
        square(8.5415, 47.3715, 0.001),
    ]])]);
    let e = up(&out, &none).unwrap().resolve().unwrap_err().to_string();
    assert!(
        e.contains("area.holes") && e.contains("not a valid polygon"),
        "{e}"
    );
    // nothing polygonal: what was found
    let lines = fc(vec![
        serde_json::json!({"type": "Feature", "geometry": {"type": "LineString", "coordinates": [[8.5, 47.3], [8.6, 47.4]]}}),
        serde_json::json!({"type": "Feature", "geometry": {"type": "LineString", "coordinates": [[8.5, 47.3], [8.6, 47.4]]}}),
        serde_json::json!({"type": "Feature", "geometry": {"type": "Point", "coordinates": [8.5, 47.3]}}),
    ]);
    let e = up(&lines, &none).unwrap_err().to_string();
    assert!(e.contains("LineString ×2, Point"), "{e}");
}

/// A QGroundControl plan's keep-out zones (exclusion polygons and circles)
/// are all kept; an inclusion circle is circular water; several inclusions
/// need a choice.
#[test]
fn plan_keep_outs_are_never_dropped() {
    let ring: Vec<[f64; 2]> = square(113.9, 22.5, 0.001)
        .iter()
        .map(|p| [p[1], p[0]])
        .collect();
    let hole: Vec<[f64; 2]> = square(113.9003, 22.5003, 0.0002)
        .iter()
        .map(|p| [p[1], p[0]])
        .collect();
    let plan = |polygons: Value, circles: Value| {
        serde_json::json!({"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "geoFence": {"version": 2, "polygons": polygons, "circles": circles},
            "mission": {"items": []}, "rallyPoints": {"points": []}})
    };
    let up = |v: &Value, o: &UploadOptions| parse_upload(v.to_string().as_bytes(), o);
    let none = UploadOptions::default();
    let ok = plan(
        serde_json::json!([{"inclusion": true, "polygon": ring, "version": 1}]),
        serde_json::json!([]),
    );
    assert!(up(&ok, &none).unwrap().resolve().is_ok());
    let excl = plan(
        serde_json::json!([{"inclusion": true, "polygon": ring}, {"inclusion": false, "polygon": hole}]),
        serde_json::json!([{"inclusion": false, "circle": {"center": [22.5004, 113.9004], "radius": 10}}]),
    );
    let s = up(&excl, &none).unwrap();
    let AreaSpec::Polygon { keep_out, .. } = &s.area else {
        panic!("{:?}", s.area)
    };
    assert_eq!(keep_out.len(), 2, "{keep_out:?}");
    assert!(matches!(&keep_out[1], KeepOut::Circle { center, radius_m }
        if (center[0] - 113.9004).abs() < 1e-9 && (center[1] - 22.5004).abs() < 1e-9 && *radius_m == 10.0));
    let r = s.resolve().unwrap();
    let local = |lat: f64, lon: f64| {
        let (e, n) = r.frame.to_local(crate::geo::LatLon::new(lat, lon));
        Vec2::new(e, n)
    };
    assert!(
        !r.on_water(local(22.5004, 113.9004)),
        "in the exclusion circle"
    );
    assert!(
        !r.on_water(local(22.50032, 113.90032)),
        "in the exclusion polygon"
    );
    assert!(r.on_water(local(22.5008, 113.9008)));
    // the circle fence alone: circular water of that radius
    let round = plan(
        serde_json::json!([]),
        serde_json::json!([{"inclusion": true, "circle": {"center": [22.5, 113.9], "radius": 40}}]),
    );
    let r = up(&round, &none).unwrap().resolve().unwrap();
    let a = r.water.as_ref().unwrap().area_m2();
    let disk = std::f64::consts::PI * 40.0 * 40.0;
    assert!(a < disk && a > 0.99 * disk, "{a} vs {disk}");
    let two = plan(
        serde_json::json!([{"inclusion": true, "polygon": ring}, {"inclusion": true, "polygon": hole}]),
        serde_json::json!([]),
    );
    assert!(
        up(&two, &none)
            .unwrap_err()
            .to_string()
            .contains("?feature=")
    );
    let pick = UploadOptions {
        feature: Some(0),
        ..Default::default()
    };
    assert!(up(&two, &pick).unwrap().resolve().is_ok());
}

/// KML as Google Earth, QGIS and QGroundControl write it: the polygon
/// placemark (its hole an island) is the area, beside a point placemark;
/// what is not KML, or has no polygon, is refused saying what was found.
#[test]
fn kml_polygons_are_taken_with_their_islands() {
    let file = format!(
        "{}/tests/fixtures/island-lake.kml",
        env!("CARGO_MANIFEST_DIR")
    );
    let kml = std::fs::read(file).unwrap();
    let s = parse_upload(&kml, &UploadOptions::default()).unwrap();
    assert_eq!(s.name, "Island lake");
    let r = s.resolve().unwrap();
    assert_eq!(r.water.as_ref().unwrap().holes.len(), 1, "the island");
    // the same lake as the GeoJSON it was written from
    let gj = format!(
        "{}/tests/fixtures/island-lake.geojson",
        env!("CARGO_MANIFEST_DIR")
    );
    let g = parse_upload(&std::fs::read(gj).unwrap(), &UploadOptions::default())
        .unwrap()
        .resolve()
        .unwrap();
    let (a, b) = (r.water.unwrap().area_m2(), g.water.unwrap().area_m2());
    assert!((a - b).abs() < 1e-6 * b, "{a} vs {b}");
    // two polygon placemarks: a choice, as for GeoJSON
    let two = br#"<kml xmlns="http://www.opengis.net/kml/2.2"><Document>
      <Placemark><name>A</name><Polygon><outerBoundaryIs><LinearRing><coordinates>8.54,47.37,0 8.542,47.37,0 8.542,47.372,0 8.54,47.372,0 8.54,47.37,0</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>
      <Placemark><name>B</name><MultiGeometry><Polygon><outerBoundaryIs><LinearRing><coordinates>8.56,47.37 8.561,47.37 8.561,47.371 8.56,47.37</coordinates></LinearRing></outerBoundaryIs></Polygon></MultiGeometry></Placemark>
    </Document></kml>"#;
    let e = parse_upload(two, &UploadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("?feature="), "{e}");
    let pick = UploadOptions {
        feature: Some(1),
        ..Default::default()
    };
    assert_eq!(parse_upload(two, &pick).unwrap().name, "B");
    // refusals say what was found
    let points = br#"<kml><Document><Placemark><Point><coordinates>8.5,47.3</coordinates></Point></Placemark></Document></kml>"#;
    let e = parse_upload(points, &UploadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no Polygon placemark") && e.contains("1 point/line"),
        "{e}"
    );
    let gpx = br#"<?xml version="1.0"?><gpx version="1.1"><trk/></gpx>"#;
    let e = parse_upload(gpx, &UploadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("must be KML") && e.contains("<gpx>"), "{e}");
    let bad = br#"<kml><Document><Placemark><Polygon><outerBoundaryIs><LinearRing><coordinates>8.5,47.3 x,y 8.6,47.4</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark></Document></kml>"#;
    let e = parse_upload(bad, &UploadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("coordinate 1") && e.contains("\"x,y\""), "{e}");
    let broken = b"<kml><Document><Placemark></Document></kml>";
    assert!(parse_upload(broken, &UploadOptions::default()).is_err());
}

fn exported(name: &str) -> Vec<u8> {
    let file = format!(
        "{}/tests/fixtures/exported/{name}",
        env!("CARGO_MANIFEST_DIR")
    );
    std::fs::read(file).unwrap()
}

/// East–west and north–south extent of a local ring, m.
fn extent(ring: &[Vec2]) -> (f64, f64) {
    let (mut lo, mut hi) = (ring[0], ring[0]);
    for p in ring {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    (hi.x - lo.x, hi.y - lo.y)
}

fn refusal(body: &[u8]) -> String {
    parse_upload(body, &UploadOptions::default())
        .and_then(|s| s.resolve().map(|_| s))
        .unwrap_err()
        .to_string()
}

/// Files written by tools nobody here wrote (tests/fixtures/exported,
/// QGroundControl's and MAVSDK's own test files): the good ones are taken
/// as the areas they hold, the broken ones refused saying what is wrong.
#[test]
fn files_as_qgroundcontrol_and_mavsdk_write_them() {
    // MAVSDK's QGC survey plan: the survey polygon (36 × 54 m) is the area
    let s = parse_upload(
        &exported("mavsdk-qgroundcontrol_sample_with_survey.plan"),
        &UploadOptions::default(),
    )
    .unwrap();
    let r = s.resolve().unwrap();
    let w = r.water.as_ref().expect("a polygonal area");
    let (dx, dy) = extent(r.ring.as_ref().unwrap());
    assert!(
        (35.0..38.0).contains(&dx) && (52.0..56.0).contains(&dy),
        "{dx} × {dy}"
    );
    assert!(w.holes.is_empty() && w.zones.is_empty());
    // QGC's KML polygon (Google Earth export): the placemark is the area
    let s = parse_upload(&exported("qgc-GoodPolygon.kml"), &UploadOptions::default()).unwrap();
    assert_eq!(s.name, "Untitled Polygon");
    assert!(s.resolve().unwrap().water.unwrap().area_m2() > 1000.0);
    // a placemark with no geometry, text before the XML, a plan of waypoints
    let e = refusal(&exported("qgc-MissingPolygonNode.kml"));
    assert!(
        e.contains("1 placemark(s)") && e.contains("1 without any geometry"),
        "{e}"
    );
    let e = refusal(&exported("qgc-PolygonBadXml.kml"));
    assert!(
        e.contains("KML") && e.contains("Incorrectly formed XML test file"),
        "{e}"
    );
    let e = refusal(&exported("qgc-SectionTest.plan"));
    assert!(
        e.contains("5 mission item(s) (3 waypoint(s))") && e.contains("0 geofence polygon(s)"),
        "{e}"
    );
}

/// Siblings of the exported files: a GeoJSON in a projected CRS (QGIS
/// keeps the layer's CRS unless told) is refused naming it, projected
/// numbers without a `crs` get the same hint, and a version-1 `.plan`
/// geofence polygon is the area, not dropped.
#[test]
fn projected_geojson_is_refused_and_old_plan_fences_are_taken() {
    let projected = br#"{"type":"FeatureCollection","crs":{"type":"name","properties":{"name":"urn:ogc:def:crs:EPSG::3765"}},
      "features":[{"type":"Feature","properties":{},"geometry":{"type":"Polygon","coordinates":[[[470011.6,5062586.2],[470128.1,5062427.3],[470063.2,5062414.9],[469982.8,5062500.9],[470011.6,5062586.2]]]}}]}"#;
    let e = refusal(projected);
    assert!(e.contains("EPSG::3765") && e.contains("EPSG:4326"), "{e}");
    let bare = String::from_utf8_lossy(projected).replace("EPSG::3765", "CRS84");
    let e = refusal(bare.as_bytes());
    assert!(e.contains("projected metres"), "{e}");
    let wgs84 = serde_json::json!({"type": "FeatureCollection",
        "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:OGC:1.3:CRS84"}},
        "features": [{"type": "Feature", "properties": {},
            "geometry": {"type": "Polygon", "coordinates": [square(8.54, 47.37, 0.0005)]}}]});
    assert!(parse_upload(wgs84.to_string().as_bytes(), &UploadOptions::default()).is_ok());
    let v1 = serde_json::json!({"fileType": "Plan", "version": 1,
        "geoFence": {"version": 1, "polygon": [[47.37, 8.54], [47.37, 8.5405], [47.3704, 8.5405], [47.3704, 8.54]]},
        "mission": {"items": [], "version": 2}, "rallyPoints": {"points": [], "version": 1}});
    let s = parse_upload(v1.to_string().as_bytes(), &UploadOptions::default()).unwrap();
    let (dx, _) = extent(s.resolve().unwrap().ring.as_ref().unwrap());
    assert!((dx - 37.8).abs() < 1.0, "{dx}");
}

/// Issue 32: ESC, CR, LF, NUL and U+202E in a mission's name were stored
/// and reached the text log raw (a forged `FAKE LOG LINE level=ERROR`).
/// Such a name is refused at upload, naming the character; accents and
/// other scripts are names like any.
#[test]
fn a_name_with_control_characters_is_refused() {
    let named = |name: &str| {
        let body = serde_json::json!({"name": name, "origin": {"lat": 22.5, "lon": 113.9},
            "area": {"type": "rectangle"}});
        parse_upload(body.to_string().as_bytes(), &UploadOptions::default())
            .and_then(|s| s.resolve().map(|_| ()))
    };
    for bad in [
        "\u{1b}[31mRED\u{1b}[0m",
        "spill\r\nFAKE LOG LINE level=ERROR",
        "a\u{0}b",
        "harbour \u{202e}llips",
    ] {
        let e = named(bad).unwrap_err();
        assert_eq!(e.field, "name", "{bad:?}: {e}");
        assert!(e.message.contains("control characters"), "{e}");
    }
    named("Lac d'Annecy – nappe n°2, 港口").unwrap();
}

/// Issue 32: KML text is split at every entity and CDATA, and only its
/// last piece was read: `Lac d&apos;Annecy &amp; Port` became "Port", a
/// CDATA name was ignored, and coordinates separated by `&#10;` were
/// refused as "a polygon needs at least 3 distinct vertices". Each
/// element's whole text is read.
#[test]
fn kml_text_is_read_whole_across_entities_and_cdata() {
    let kml = |name: &str, sep: &str| {
        let ring = [
            "6.13,45.86",
            "6.16,45.86",
            "6.16,45.88",
            "6.13,45.88",
            "6.13,45.86",
        ]
        .join(sep);
        format!(
            r#"<kml xmlns="http://www.opengis.net/kml/2.2"><Document><Placemark><name>{name}</name><Polygon><outerBoundaryIs><LinearRing><coordinates>{ring}</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark></Document></kml>"#
        )
    };
    let read = |body: String| parse_upload(body.as_bytes(), &UploadOptions::default());
    let s = read(kml("Lac d&apos;Annecy &amp; Port", " ")).unwrap();
    assert_eq!(s.name, "Lac d'Annecy & Port");
    s.resolve().unwrap();
    let s = read(kml("<![CDATA[Étang <nord> & sud]]>", "&#10;")).unwrap();
    assert_eq!(s.name, "Étang <nord> & sud");
    assert_eq!(s.resolve().unwrap().water.unwrap().outer.len(), 4);
    // a name wrapped over lines is one line; an escape is still refused
    let s = read(kml("Lac\n      d'Annecy", "&#x20;")).unwrap();
    assert_eq!(s.name, "Lac d'Annecy");
    let e = read(kml("RED&#27;[31m", " "))
        .unwrap()
        .resolve()
        .unwrap_err();
    assert_eq!(e.field, "name", "{e}");
    let e = read(kml("&bogus;", " ")).unwrap_err().to_string();
    assert!(e.contains("unknown entity &bogus;"), "{e}");
}
