//! Feature outputs: GeoJSON round trip and byte stability, shapefile layers read by GDAL's
//! `ogrinfo` (geometry type, count, CRS, fields, values), atomicity and error messages.
use roadcode::export::{geojson, shapefile};
use roadcode::model::{Candidate, Crs, Geometry, MarkingClass};
use std::path::Path;
use std::process::Command;

const E0: f64 = 302_000.0;
const N0: f64 = 2_770_000.0;

fn base(id: &str, class: MarkingClass, layer: &str, geometry: Geometry) -> Candidate {
    Candidate {
        id: id.to_string(),
        class,
        layer: layer.to_string(),
        confidence: 0.912,
        rule: format!("tw.{}", class.as_str()),
        standard: "TW-MOTC".to_string(),
        length: 4.003,
        width: 0.152,
        aspect: 26.336,
        heading_deg: 87.25,
        points: 1234,
        mean_intensity: 48_211.5,
        style: None,
        color: None,
        geometry,
        station: 123.456,
        offset: -1.875,
    }
}

fn rectangle(x: f64, y: f64, w: f64, h: f64, z: f64) -> Geometry {
    Geometry::Polygon(vec![[x, y, z], [x + w, y, z], [x + w, y + h, z], [x, y + h, z], [x, y, z]])
}

/// A small map: three lane-line dashes/lines (one with unknown colour), a stop line, two
/// crosswalk bars and an arrow, in TWD97 / TM2 (EPSG:3826) coordinates at millimetre precision.
fn sample() -> Vec<Candidate> {
    let mut out = Vec::new();
    for (k, (style, color)) in
        [("dashed", Some("white")), ("dashed", Some("white")), ("solid", None)].into_iter().enumerate()
    {
        let x = E0 + 3.5 * k as f64;
        let mut c = base(
            &format!("ll-{k:04}"),
            MarkingClass::LaneLine,
            "lane_lines",
            Geometry::LineString(vec![[x, N0, 12.301], [x + 0.012, N0 + 2.0, 12.305], [x + 0.031, N0 + 4.0, 12.312]]),
        );
        c.style = Some(style.to_string());
        c.color = color.map(str::to_string);
        c.offset = -5.25 + 3.5 * k as f64;
        out.push(c);
    }
    out.push(base("sl-0001", MarkingClass::StopLine, "stop_lines", rectangle(E0, N0 + 20.0, 7.0, 0.4, 12.4)));
    for k in 0..2 {
        let x = E0 + 1.0 * k as f64;
        out.push(base(
            &format!("cw-{k:04}"),
            MarkingClass::CrosswalkLine,
            "crosswalks",
            rectangle(x, N0 + 22.0, 0.4, 3.0, 12.41),
        ));
    }
    let mut arrow = base("ar-0001", MarkingClass::Arrow, "symbols", rectangle(E0 + 1.75, N0 + 10.0, 0.6, 5.0, 12.35));
    arrow.points = 9876;
    out.push(arrow);
    out
}

fn tw97() -> Crs {
    Crs::from_epsg(3826)
}

/// Runs GDAL's `ogrinfo`; its absence fails the test (the project's test script installs it).
fn ogrinfo(args: &[&str], path: &Path) -> String {
    let output = match Command::new("ogrinfo").args(args).arg(path).output() {
        Ok(o) => o,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => panic!(
            "GDAL's `ogrinfo` is not installed, so the shapefile/GeoJSON outputs cannot be checked: \
             run the project's test script (`.ci/run`), which installs gdal-bin"
        ),
        Err(e) => panic!("running ogrinfo: {e}"),
    };
    let text = String::from_utf8_lossy(&output.stdout).into_owned() + &String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "ogrinfo {args:?} {} failed:\n{text}", path.display());
    text
}

fn assert_has(text: &str, needle: &str) {
    assert!(text.contains(needle), "expected `{needle}` in:\n{text}");
}

#[test]
fn geojson_round_trips_and_is_byte_stable() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.geojson"), dir.path().join("b.geojson"));
    let candidates = sample();
    geojson::write(&a, &candidates, Some(&tw97())).unwrap();
    geojson::write(&b, &candidates, Some(&tw97())).unwrap();
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap(), "same candidates, different bytes");

    let back = geojson::read(&a).unwrap();
    assert_eq!(back.candidates, candidates);
    assert_eq!(back.crs.and_then(|c| c.epsg), Some(3826));
    assert_eq!(geojson::read_candidates(&a).unwrap().len(), 7);

    // Writing what was read gives the same bytes: the format is a fixed point.
    geojson::write(&b, &back.candidates, Some(&tw97())).unwrap();
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

#[test]
fn geojson_members_and_rounding() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("f.geojson");
    let mut candidates = sample();
    candidates[0].width = 0.150_049_9;
    candidates[0].geometry = Geometry::LineString(vec![[E0 + 0.000_4, N0, 1.0], [E0 + 1.234_56, N0 + 1.0, 1.0]]);
    geojson::write(&p, &candidates, Some(&tw97())).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["crs"]["properties"]["name"], "urn:ogc:def:crs:EPSG::3826");
    let f0 = &v["features"][0];
    assert_eq!(f0["geometry"]["type"], "LineString");
    assert_eq!(f0["geometry"]["coordinates"][1], serde_json::json!([302001.235, 2770001.0, 1.0]));
    assert_eq!(f0["properties"]["width"], 0.15);
    assert_eq!(f0["properties"]["style"], "dashed");
    let keys: Vec<&str> = f0["properties"].as_object().unwrap().keys().map(String::as_str).collect();
    for k in [
        "id",
        "class",
        "layer",
        "confidence",
        "rule",
        "standard",
        "length",
        "width",
        "aspect",
        "heading_deg",
        "points",
        "mean_intensity",
        "station",
        "offset",
        "style",
        "color",
    ] {
        assert!(keys.contains(&k), "property {k} missing: {keys:?}");
    }
    assert_eq!(f0["properties"]["color"], "white");
    assert!(v["features"][2]["properties"]["color"].is_null(), "unknown colour is written as null");
    let stop = &v["features"][3];
    assert_eq!(stop["geometry"]["type"], "Polygon");
    assert_eq!(stop["geometry"]["coordinates"][0].as_array().unwrap().len(), 5);
    assert!(stop["properties"].get("style").is_none(), "non-lane features carry no style");
    // One feature per line.
    assert_eq!(text.lines().count(), candidates.len() + 2);

    // Without an EPSG code there is no crs member.
    geojson::write(&p, &candidates, None).unwrap();
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    assert!(v.get("crs").is_none());
    assert!(geojson::read(&p).unwrap().crs.is_none());
}

fn without_points_in_feature_1(text: &str) -> String {
    let mut v: serde_json::Value = serde_json::from_str(text).unwrap();
    v["features"][1]["properties"].as_object_mut().unwrap().remove("points");
    v.to_string()
}

#[test]
fn geojson_reader_errors_name_file_feature_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.geojson");
    geojson::write(&p, &sample(), Some(&tw97())).unwrap();
    let good = std::fs::read_to_string(&p).unwrap();

    let cases = [
        (
            good.replacen(r#""width":0.152"#, r#""width":"wide""#, 1),
            vec!["bad.geojson", "features[0]", "`width`", "number"],
        ),
        (without_points_in_feature_1(&good), vec!["features[1]", "ll-0001", "`points`", "missing"]),
        (
            good.replace(r#""class":"arrow""#, r#""class":"arow""#),
            vec!["features[6]", "`arow`", "did you mean `arrow`"],
        ),
        (good.replacen(r#""type":"LineString""#, r#""type":"Point""#, 1), vec!["features[0]", "geometry.type"]),
        (good[..good.len() / 2].to_string(), vec!["bad.geojson", "line", "column"]),
        (r#"{"type":"Feature"}"#.to_string(), vec!["FeatureCollection"]),
    ];
    for (text, needles) in cases {
        std::fs::write(&p, &text).unwrap();
        let e = geojson::read_candidates(&p).unwrap_err().to_string();
        for n in needles {
            assert!(e.contains(n), "`{n}` not in error: {e}");
        }
    }
}

#[test]
fn unwritable_candidates_are_errors_and_leave_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("f.geojson");
    let mut candidates = sample();
    candidates[4].aspect = f64::INFINITY;
    let e = geojson::write(&p, &candidates, None).unwrap_err().to_string();
    assert!(e.contains("candidate 4") && e.contains("cw-0000") && e.contains("aspect"), "{e}");
    let mut candidates = sample();
    candidates[2].confidence = 1.5;
    let e = geojson::write(&p, &candidates, None).unwrap_err().to_string();
    assert!(e.contains("ll-0002") && e.contains("confidence"), "{e}");
    let mut candidates = sample();
    candidates[0].geometry = Geometry::LineString(vec![[E0, N0, 0.0]]);
    let e = shapefile::write_layers(dir.path(), &candidates, None).unwrap_err().to_string();
    assert!(e.contains("ll-0000") && e.contains("2 vertices"), "{e}");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0, "a failed write left files behind");
}

#[test]
fn shapefiles_read_by_gdal_with_type_count_crs_and_fields() {
    let dir = tempfile::tempdir().unwrap();
    let candidates = sample();
    let written = shapefile::write_layers(dir.path(), &candidates, Some(&tw97())).unwrap();
    let names: Vec<String> = written.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["crosswalks.shp", "lane_lines.shp", "stop_lines.shp", "symbols.shp"]);
    for layer in ["crosswalks", "lane_lines", "stop_lines", "symbols"] {
        for ext in ["shp", "shx", "dbf", "prj", "cpg"] {
            assert!(dir.path().join(format!("{layer}.{ext}")).is_file(), "{layer}.{ext} missing");
        }
        assert_eq!(std::fs::read_to_string(dir.path().join(format!("{layer}.cpg"))).unwrap(), "UTF-8");
    }
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "staging directory left behind: {leftovers:?}");

    for (layer, geometry, count) in [
        ("lane_lines", "3D Line String", 3),
        ("stop_lines", "3D Polygon", 1),
        ("crosswalks", "3D Polygon", 2),
        ("symbols", "3D Polygon", 1),
    ] {
        let info = ogrinfo(&["-al", "-so"], &dir.path().join(format!("{layer}.shp")));
        assert_has(&info, &format!("Layer name: {layer}"));
        assert_has(&info, &format!("Geometry: {geometry}\n"));
        assert_has(&info, &format!("Feature Count: {count}\n"));
        assert_has(&info, r#"ID["EPSG",3826]"#);
        for field in [
            "id: String",
            "class: String",
            "layer: String",
            "confidence: Real (6.3)",
            "rule: String",
            "standard: String",
            "length: Real (12.3)",
            "width: Real (12.3)",
            "aspect: Real (12.3)",
            "heading: Real (8.3)",
            "points: Integer64 (12.0)",
            "mean_int: Real (12.3)",
            "style: String",
            "color: String",
            "station: Real (14.3)",
            "offset: Real (12.3)",
        ] {
            assert_has(&info, &format!("\n{field}"));
        }
    }

    // Values as GDAL reads them.
    let full = ogrinfo(&["-al"], &dir.path().join("lane_lines.shp"));
    assert_has(&full, "id (String) = ll-0002");
    assert_has(&full, "style (String) = solid");
    assert_has(&full, "color (String) = white");
    assert_has(&full, "offset (Real) = -5.250");
    assert_has(&full, "302000.012 2770002");
    assert_has(&full, "302000.031 2770004");
    assert_has(&full, " 12.312)");
    let symbols = ogrinfo(&["-al"], &dir.path().join("symbols.shp"));
    assert_has(&symbols, "points (Integer64) = 9876");
    assert_has(&symbols, "class (String) = arrow");
}

#[test]
fn shapefiles_are_byte_stable_and_replace_earlier_layers_whole() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let candidates = sample();
    shapefile::write_layers(a.path(), &candidates, Some(&tw97())).unwrap();
    shapefile::write_layers(b.path(), &candidates, Some(&tw97())).unwrap();
    let mut files: Vec<_> = std::fs::read_dir(a.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    files.sort();
    assert_eq!(files.len(), 20);
    for f in &files {
        assert_eq!(std::fs::read(a.path().join(f)).unwrap(), std::fs::read(b.path().join(f)).unwrap(), "{f:?} differs");
    }

    // Re-writing without a CRS removes the now-wrong .prj instead of leaving the old one.
    let one: Vec<Candidate> = candidates.into_iter().filter(|c| c.layer == "stop_lines").collect();
    shapefile::write_layers(a.path(), &one, None).unwrap();
    assert!(!a.path().join("stop_lines.prj").exists());
    let info = ogrinfo(&["-al", "-so"], &a.path().join("stop_lines.shp"));
    assert!(!info.contains("EPSG"), "{info}");
}

#[test]
fn a_layer_mixing_lines_and_polygons_is_an_error_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let mut candidates = sample();
    candidates[3].layer = "lane_lines".to_string();
    let e = shapefile::write_layers(dir.path(), &candidates, Some(&tw97())).unwrap_err().to_string();
    assert!(e.contains("lane_lines") && e.contains("sl-0001") && e.contains("mixes"), "{e}");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0, "no layer may be written when one fails");
}

#[test]
fn gdal_reads_the_geojson_with_its_crs() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("features.geojson");
    geojson::write(&p, &sample(), Some(&tw97())).unwrap();
    let info = ogrinfo(&["-al", "-so"], &p);
    assert_has(&info, "Feature Count: 7\n");
    assert_has(&info, r#"ID["EPSG",3826]"#);
    for field in
        ["id: String", "class: String", "confidence: Real", "points: Integer", "heading_deg: Real", "style: String"]
    {
        assert_has(&info, &format!("\n{field}"));
    }
    let lines = ogrinfo(&["-al", "-where", "class = 'lane_line'"], &p);
    assert_eq!(lines.matches("LINESTRING Z").count(), 3, "{lines}");
    let polys = ogrinfo(&["-al", "-where", "class <> 'lane_line'"], &p);
    assert_eq!(polys.matches("POLYGON Z").count(), 4, "{polys}");
}
