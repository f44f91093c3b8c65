//! `roadcode::eval` on files: GeoJSON reading, errors that name the file and the place, CRS
//! checks, and the real Argoverse 2 map (read from the data folder, `../shared/data` or
//! `$ROADCODE_DATA`; non-commercial, never copied into the repo).
mod common;

use roadcode::eval::{EvalOptions, EvalReport, Role, evaluate_files, evaluate_truth_files, read_collection};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

fn write(dir: &Path, name: &str, v: &Value) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, serde_json::to_string(v).unwrap()).unwrap();
    p
}

fn collection(crs: Option<&str>, features: Vec<Value>) -> Value {
    let mut v = json!({"type": "FeatureCollection", "features": features});
    if let Some(c) = crs {
        v["crs"] = json!({"type": "name", "properties": {"name": c}});
    }
    v
}

fn stop_line(id: &str, x: f64) -> Value {
    json!({"type": "Feature", "properties": {"id": id, "class": "stop_line", "width": 0.4},
        "geometry": {"type": "Polygon", "coordinates": [[[x, 0.0, 1.0], [x + 0.4, 0.0, 1.0], [x + 0.4, 3.0, 1.0], [x, 3.0, 1.0], [x, 0.0, 1.0]]]}})
}

fn lane(id: &str, style: &str, y: f64) -> Value {
    json!({"type": "Feature", "properties": {"id": id, "class": "lane_line", "style": style, "color": "white", "width": 0.15},
        "geometry": {"type": "LineString", "coordinates": [[0.0, y, 1.0], [50.0, y, 1.0]]}})
}

/// Prediction properties as the pipeline writes them.
fn predicted(mut f: Value) -> Value {
    let props = f["properties"].as_object_mut().unwrap();
    for (k, v) in [
        ("layer", json!("markings")),
        ("confidence", json!(0.9)),
        ("rule", json!("r1")),
        ("standard", json!("TW-MOTC")),
    ] {
        props.insert(k.into(), v);
    }
    f
}

fn err_text(r: roadcode::Result<EvalReport>) -> String {
    match r {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn files_evaluate_and_serialise() {
    let dir = tempfile::tempdir().unwrap();
    let truth = write(
        dir.path(),
        "truth.geojson",
        &collection(Some("EPSG:3826"), vec![stop_line("a", 10.0), stop_line("b", 20.0), lane("l", "solid", 5.0)]),
    );
    let pred = write(
        dir.path(),
        "features.geojson",
        &collection(
            Some("urn:ogc:def:crs:EPSG::3826"),
            vec![predicted(stop_line("p1", 10.02)), predicted(lane("q", "solid", 5.02))],
        ),
    );
    let r = evaluate_files(&truth, &pred, &EvalOptions::default()).unwrap();
    assert_eq!(r.crs.as_deref(), Some("EPSG:3826"));
    let stop = r.classes.iter().find(|c| c.class == "stop_line").unwrap();
    assert_eq!((stop.tp, stop.fp, stop.fn_), (1, 0, 1));
    assert!((r.lanes.lateral_rmse_m.unwrap() - 0.02).abs() < 1e-9);
    let v: Value = serde_json::from_str(&r.to_json()).unwrap();
    assert_eq!(v["classes"][1]["class"], "stop_line");
    assert_eq!(v["classes"][1]["fn"], 1);
    assert_eq!(v["options"]["match_iou"], 0.3);
    assert!(v["lanes"]["coverage"].as_f64().unwrap() > 0.99);
}

#[test]
fn crs_mismatch_is_an_error_naming_both() {
    let dir = tempfile::tempdir().unwrap();
    let truth = write(dir.path(), "truth.geojson", &collection(Some("EPSG:3826"), vec![stop_line("a", 10.0)]));
    let pred =
        write(dir.path(), "features.geojson", &collection(Some("EPSG:3825"), vec![predicted(stop_line("p", 10.0))]));
    let e = err_text(evaluate_files(&truth, &pred, &EvalOptions::default()));
    assert!(
        e.contains("features.geojson") && e.contains("crs") && e.contains("EPSG:3825") && e.contains("EPSG:3826"),
        "{e}"
    );
    // Only one side declaring a CRS is accepted, with a note.
    let bare = write(dir.path(), "bare.geojson", &collection(None, vec![predicted(stop_line("p", 10.0))]));
    let r = evaluate_files(&truth, &bare, &EvalOptions::default()).unwrap();
    assert!(r.notes.iter().any(|n| n.contains("no crs declared")), "{:?}", r.notes);
}

#[test]
fn malformed_features_name_their_index_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let truth = write(dir.path(), "truth.geojson", &collection(None, vec![stop_line("a", 10.0)]));
    let cases: Vec<(Value, &str)> = vec![
        (
            json!({"type": "Feature", "properties": {"class": "stop_line"}, "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [1, "x"], [1, 1], [0, 0]]]}}),
            "coordinates[0][1]",
        ),
        (
            json!({"type": "Feature", "properties": {"class": "stop_lnie"}, "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1]]]}}),
            "did you mean `stop_line`",
        ),
        (
            json!({"type": "Feature", "properties": {"class": "lane_line"}, "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1]]]}}),
            "needs a LineString",
        ),
        (
            json!({"type": "Feature", "properties": {"class": "lane_line"}, "geometry": {"type": "LineString", "coordinates": [[0, 0], [0, 0]]}}),
            "2 distinct points",
        ),
        (
            json!({"type": "Feature", "properties": {"id": "x"}, "geometry": {"type": "Point", "coordinates": [0, 0]}}),
            "missing property `class`",
        ),
        (
            json!({"type": "Feature", "properties": {"class": "arrow", "width": "wide"}, "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1]]]}}),
            "`width`",
        ),
        (json!({"type": "Feature", "properties": {"class": "arrow"}}), "missing `geometry`"),
    ];
    for (k, (bad, expect)) in cases.into_iter().enumerate() {
        let pred = write(
            dir.path(),
            &format!("bad{k}.geojson"),
            &collection(None, vec![predicted(stop_line("ok0", 1.0)), predicted(stop_line("ok1", 3.0)), bad]),
        );
        let e = err_text(evaluate_files(&truth, &pred, &EvalOptions::default()));
        assert!(e.contains(&format!("bad{k}.geojson")) && e.contains("feature 2"), "case {k}: {e}");
        assert!(e.contains(expect), "case {k}: expected `{expect}` in {e}");
    }
    // Not JSON at all: the line and column.
    let broken = dir.path().join("broken.geojson");
    std::fs::write(&broken, "{\"type\": \"FeatureCollection\",\n \"features\": [ oops ]}").unwrap();
    let e = err_text(evaluate_files(&truth, &broken, &EvalOptions::default()));
    assert!(e.contains("broken.geojson") && e.contains("line 2"), "{e}");
    // Not a FeatureCollection.
    let single = write(dir.path(), "single.geojson", &stop_line("s", 0.0));
    assert!(err_text(evaluate_files(&truth, &single, &EvalOptions::default())).contains("FeatureCollection"));
    // A missing file is an I/O error naming it.
    let e = err_text(evaluate_files(&truth, &dir.path().join("nope.geojson"), &EvalOptions::default()));
    assert!(e.contains("nope.geojson"), "{e}");
}

#[test]
fn bad_options_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let truth = write(dir.path(), "truth.geojson", &collection(None, vec![stop_line("a", 10.0)]));
    let opts = EvalOptions { match_iou: 0.0, ..EvalOptions::default() };
    assert!(err_text(evaluate_files(&truth, &truth, &opts)).contains("match_iou"));
    let opts = EvalOptions { region: Some([1.0, 0.0, 0.0, 1.0]), ..EvalOptions::default() };
    assert!(err_text(evaluate_files(&truth, &truth, &opts)).contains("region"));
}

#[test]
fn multi_geometries_and_holes_are_read() {
    let dir = tempfile::tempdir().unwrap();
    // A glyph with a hole, and a double line as a MultiLineString.
    let glyph = json!({"type": "Feature", "properties": {"class": "text"}, "geometry": {"type": "Polygon",
        "coordinates": [[[0, 0], [4, 0], [4, 4], [0, 4], [0, 0]], [[1, 1], [3, 1], [3, 3], [1, 3], [1, 1]]]}});
    let double = json!({"type": "Feature", "properties": {"class": "lane_line", "style": "double", "color": "yellow"},
        "geometry": {"type": "MultiLineString", "coordinates": [[[0, 10], [30, 10]], [[0, 10.3], [30, 10.3]]]}});
    let path = write(dir.path(), "t.geojson", &collection(None, vec![glyph.clone(), double]));
    let c = read_collection(&path, Role::Truth, &EvalOptions::default()).unwrap();
    assert_eq!(c.features.len(), 2);
    let r = evaluate_files(&path, &path, &EvalOptions::default()).unwrap();
    assert_eq!(r.lanes.coverage, Some(1.0));
    assert!((r.lanes.truth_length_m - 60.0).abs() < 1e-9);
    // The filled square (16 m²) against the holed glyph (12 m²): IoU 0.75, below a 0.8 threshold
    // when compared by outline.
    let filled = json!({"type": "Feature", "properties": {"class": "text"}, "geometry": {"type": "Polygon",
        "coordinates": [[[0, 0], [4, 0], [4, 4], [0, 4], [0, 0]]]}});
    let t = write(dir.path(), "glyph.geojson", &collection(None, vec![glyph]));
    let p = write(dir.path(), "filled.geojson", &collection(None, vec![filled]));
    let opts = EvalOptions { compare_boxes: false, ..EvalOptions::default() };
    let r = evaluate_files(&t, &p, &opts).unwrap();
    let text = r.classes.iter().find(|c| c.class == "text").unwrap();
    assert!((text.mean_iou.unwrap() - 0.75).abs() < 1e-9);
}

/// The Argoverse 2 map's derived GeoJSON (CC BY-NC-SA: read from the data folder, never vendored),
/// `None` (test left out) only when the data folder is missing and
/// `ROADCODE_ALLOW_MISSING_DATA=1` (`tests/common/data.rs`).
fn av2() -> Option<PathBuf> {
    common::data::require("av2-sensor-log-7fab2350/derived")
}

#[test]
fn argoverse_map_lines_read_as_truth() {
    let Some(av2) = av2() else { return };
    let lines = av2.join("painted_lines.geojson");
    let c = read_collection(&lines, Role::Truth, &EvalOptions::default()).unwrap();
    assert_eq!(c.features.len(), 58);
    assert_eq!(c.crs.as_deref(), Some("AV2 city frame PIT (local metres)"));
    let count = |style: &str, color: &str| {
        c.features.iter().filter(|f| f.style.as_deref() == Some(style) && f.color.as_deref() == Some(color)).count()
    };
    // The README's census: DASHED_WHITE 12, SOLID_WHITE 24, SOLID_YELLOW 22.
    assert_eq!((count("dashed", "white"), count("solid", "white"), count("solid", "yellow")), (12, 24, 22));
    // The map scored against itself: full coverage; total 2-D length as the README states (801.34 m).
    let r = evaluate_files(&lines, &lines, &EvalOptions::default()).unwrap();
    assert!((r.lanes.truth_length_m - 801.34).abs() < 0.05, "{}", r.lanes.truth_length_m);
    assert_eq!(r.lanes.coverage, Some(1.0));
    assert_eq!(r.lanes.style_accuracy, Some(1.0));
}

#[test]
fn argoverse_mark_types_are_mapped_when_class_and_style_are_absent() {
    let dir = tempfile::tempdir().unwrap();
    let f = |t: &str| {
        json!({"type": "Feature", "properties": {"lane_mark_type": t},
            "geometry": {"type": "LineString", "coordinates": [[0, 0], [10, 0]]}})
    };
    let p =
        write(dir.path(), "m.geojson", &collection(None, vec![f("DOUBLE_SOLID_YELLOW"), f("NONE"), f("DASHED_WHITE")]));
    let c = read_collection(&p, Role::Truth, &EvalOptions::default()).unwrap();
    assert_eq!(c.skipped, 1);
    assert_eq!(c.features[0].style.as_deref(), Some("double"));
    assert_eq!(c.features[0].color.as_deref(), Some("yellow"));
    assert_eq!(c.features[1].style.as_deref(), Some("dashed"));
    let bad = write(dir.path(), "bad.geojson", &collection(None, vec![f("PURPLE_ZIGZAG")]));
    let e = read_collection(&bad, Role::Truth, &EvalOptions::default()).unwrap_err().to_string();
    assert!(e.contains("feature 0") && e.contains("PURPLE_ZIGZAG"), "{e}");
}

#[test]
fn argoverse_crossings_need_the_area_option() {
    let Some(av2) = av2() else { return };
    let lines = av2.join("painted_lines.geojson");
    let crossings = av2.join("crosswalks.geojson");
    let e = err_text(evaluate_truth_files(&[&lines, &crossings], &lines, &EvalOptions::default()));
    assert!(e.contains("crosswalks.geojson") && e.contains("feature 0") && e.contains("crosswalk-area"), "{e}");

    // Predicted bars: a 0.4 m square at each crossing's centroid (inside), plus one far away.
    let opts = EvalOptions { crosswalk_areas: true, ..EvalOptions::default() };
    let areas = read_collection(&crossings, Role::Truth, &opts).unwrap().features;
    assert_eq!(areas.len(), 11);
    let mut bars = Vec::new();
    for (k, a) in areas.iter().enumerate() {
        let roadcode::eval::EvalGeometry::Polygons(p) = &a.geometry else { panic!() };
        let ring = &p[0][0];
        let n = ring.len() as f64;
        let (cx, cy) = (ring.iter().map(|q| q[0]).sum::<f64>() / n, ring.iter().map(|q| q[1]).sum::<f64>() / n);
        // Skip the last crossing: it stays undetected.
        if k < 10 {
            bars.push(bar(cx, cy));
        }
    }
    bars.push(bar(0.0, 0.0));
    let dir = tempfile::tempdir().unwrap();
    let mut pred = collection(Some("AV2 city frame PIT (local metres)"), bars);
    pred["features"].as_array_mut().unwrap().push(predicted(json!({"type": "Feature",
        "properties": {"class": "lane_line", "style": "solid", "color": "white"},
        "geometry": {"type": "LineString", "coordinates": [[5304.84, 2330.0], [5286.78, 2342.58]]}})));
    let pred = write(dir.path(), "features.geojson", &pred);
    let r = evaluate_truth_files(&[&lines, &crossings], &pred, &opts).unwrap();
    let a = r.crosswalk_areas.as_ref().unwrap();
    assert_eq!((a.areas, a.areas_detected, a.bars, a.bars_inside), (11, 10, 11, 10));
    assert!((a.recall.unwrap() - 10.0 / 11.0).abs() < 1e-12);
    assert!((a.precision.unwrap() - 10.0 / 11.0).abs() < 1e-12);
    // Bars are scored against areas, not as unmatched crosswalk_line predictions.
    assert!(r.classes.iter().all(|c| c.class != "crosswalk_line"));
    let row = r.classes.iter().find(|c| c.class == "crosswalk_area").unwrap();
    assert_eq!((row.tp, row.fp, row.fn_), (10, 1, 1));
    // One 22.01 m line predicted of the map's 801 m (plus ≤ 0.2 m of each line joining its
    // ends, within the tolerance), and on the wrong colour (SOLID_YELLOW).
    let covered = r.lanes.covered_length_m;
    assert!(covered > 22.0 && covered < 22.01 + 0.45, "{covered}");
    assert_eq!(r.lanes.color_accuracy, Some(0.0));
    assert!(r.to_table().contains("crossing areas: 10 of 11 detected"));
}

fn bar(cx: f64, cy: f64) -> Value {
    predicted(json!({"type": "Feature", "properties": {"class": "crosswalk_line"}, "geometry": {"type": "Polygon",
        "coordinates": [[[cx - 0.2, cy - 0.2], [cx + 0.2, cy - 0.2], [cx + 0.2, cy + 0.2], [cx - 0.2, cy + 0.2], [cx - 0.2, cy - 0.2]]]}}))
}

#[test]
fn predictions_on_unscored_truth_are_neither_right_nor_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let seen = |mut f: Value, points: u64| {
        f["properties"]["scanned_points"] = json!(points);
        f
    };
    // Stop line "b" and lane "far" were barely scanned: below min_truth_points = 20.
    let truth = write(
        dir.path(),
        "truth.geojson",
        &collection(
            None,
            vec![
                seen(stop_line("a", 10.0), 200),
                seen(stop_line("b", 20.0), 5),
                seen(lane("l", "solid", 5.0), 900),
                seen(lane("far", "solid", 19.0), 12),
            ],
        ),
    );
    let pred = write(
        dir.path(),
        "features.geojson",
        &collection(
            None,
            vec![
                predicted(stop_line("p1", 10.0)),
                predicted(stop_line("p2", 20.0)),
                predicted(stop_line("p3", 30.0)),
                predicted(lane("q", "solid", 5.0)),
                predicted(lane("q2", "solid", 19.0)),
                predicted(lane("q3", "solid", 12.0)),
            ],
        ),
    );
    let mut opts = EvalOptions::default();
    opts.min_truth_points = 20.0;
    let r = evaluate_files(&truth, &pred, &opts).unwrap();
    let stop = r.classes.iter().find(|c| c.class == "stop_line").unwrap();
    // p2 lies on the unscored "b": not counted; p3 lies on nothing: a false positive.
    assert_eq!((stop.truth, stop.pred, stop.tp, stop.fp, stop.fn_), (1, 2, 1, 1, 0));
    // Lanes: "far" is not owed (coverage 1), q2 along it is not counted, q3 is wrong.
    assert!(r.lanes.coverage.unwrap() > 0.99);
    assert!((r.lanes.pred_unscored_length_m - 50.0).abs() < 1.0, "{}", r.lanes.pred_unscored_length_m);
    assert!((r.lanes.precision.unwrap() - 0.5).abs() < 0.02, "{:?}", r.lanes.precision);
    // Without the option every feature is scored: p2 is a hit and q2 covers "far".
    let r = evaluate_files(&truth, &pred, &EvalOptions::default()).unwrap();
    let stop = r.classes.iter().find(|c| c.class == "stop_line").unwrap();
    assert_eq!((stop.tp, stop.fp, stop.fn_), (2, 1, 0));
    assert_eq!(r.lanes.pred_unscored_length_m, 0.0);
}

/// An arrow outline: a 0.3 m shaft from y = 0 to 3.5 and a 1 m wide head to y = 5, at `x`.
fn arrow_outline(id: &str, x: f64, points: u64) -> Value {
    let c = |dx: f64, y: f64| json!([x + dx, y, 1.0]);
    json!({"type": "Feature", "properties": {"id": id, "class": "arrow", "scanned_points": points},
        "geometry": {"type": "Polygon", "coordinates": [[c(-0.15, 0.0), c(0.15, 0.0), c(0.15, 3.5), c(0.5, 3.5),
            c(0.0, 5.0), c(-0.5, 3.5), c(-0.15, 3.5), c(-0.15, 0.0)]]}})
}

/// A predicted box `x0..x1` by `y0..y1`.
fn arrow_box(id: &str, x0: f64, x1: f64, y0: f64, y1: f64) -> Value {
    predicted(json!({"type": "Feature", "properties": {"id": id, "class": "arrow"}, "geometry": {"type": "Polygon",
        "coordinates": [[[x0, y0, 1.0], [x1, y0, 1.0], [x1, y1, 1.0], [x0, y1, 1.0], [x0, y0, 1.0]]]}}))
}

#[test]
fn a_piece_lying_mostly_on_an_unscored_marking_is_not_counted_though_its_iou_is_low() {
    let dir = tempfile::tempdir().unwrap();
    // Two barely scanned arrows (12 points, below min_truth_points = 20) and a scored one.
    let truth = write(
        dir.path(),
        "truth.geojson",
        &collection(
            None,
            vec![arrow_outline("far", 0.0, 12), arrow_outline("far2", 10.0, 12), arrow_outline("near", 20.0, 400)],
        ),
    );
    // Shaft-only boxes (what a few scan lines show of an arrow): on "far", on "near"; and a box
    // beside "far2" that only grazes it (6 % of it on the arrow).
    let pred = write(
        dir.path(),
        "features.geojson",
        &collection(
            None,
            vec![
                arrow_box("shaft_far", -0.17, 0.17, 0.0, 3.4),
                arrow_box("beside_far2", 10.1, 10.9, 0.0, 3.4),
                arrow_box("shaft_near", 19.83, 20.17, 0.0, 3.4),
            ],
        ),
    );
    let mut opts = EvalOptions::default();
    opts.min_truth_points = 20.0;
    let r = evaluate_files(&truth, &pred, &opts).unwrap();
    let arrow = r.classes.iter().find(|c| c.class == "arrow").unwrap();
    // A box is compared with the arrow's minimum-area rectangle (1 x 5 m): the shaft's IoU is
    // 1.16 / 5 = 0.23, below `match_iou`, so on the scored arrow it is a miss and a false
    // positive. On the unscored one it lies 88 % inside the outline: neither right nor wrong.
    // The grazing box still counts.
    assert_eq!((arrow.truth, arrow.pred, arrow.tp, arrow.fp, arrow.fn_), (1, 2, 0, 2, 1), "{arrow:?}");
}
