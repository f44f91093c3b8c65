//! The QA commands through the binary: `rules diff` (report, GeoJSON with the run's CRS, exit
//! codes) and `rules explain --run --cluster`, over a run folder written by hand.
use std::path::Path;
use std::process::Command;

const RULES: &str = r#"
standard "QA" version "1"
const stop_w_min = 0.30 m
class stop_line layer "stop_lines" {
  when width in stop_w_min .. 0.45 m and across > 2.5 m
}
class lane_line layer "lane_lines" {
  when width < 0.25 m and along > 1 m
}
"#;

fn record(id: &str, class: Option<&str>, width: f64, along: f64, across: f64) -> serde_json::Value {
    let mut features = serde_json::Map::new();
    for f in roadcode::features::FEATURES {
        features.insert(f.name.into(), serde_json::Value::Null);
    }
    features.insert("width".into(), width.into());
    features.insert("along".into(), along.into());
    features.insert("across".into(), across.into());
    serde_json::json!({
        "id": id, "class": class, "confidence": null, "features": features,
        "footprint": [[100.0, 200.0], [101.0, 200.0], [101.0, 203.0], [100.0, 203.0], [100.0, 200.0]],
    })
}

/// A run folder (clusters.json + features.geojson with an EPSG:3826 crs) and the two rule files.
fn fixture(dir: &Path) {
    let run = dir.join("run");
    std::fs::create_dir_all(&run).unwrap();
    let records = serde_json::json!([
        record("c-0000000001", Some("stop_line"), 0.35, 0.35, 3.0),
        record("c-0000000002", None, 0.27, 0.27, 3.2),
        record("c-0000000003", Some("lane_line"), 0.10, 4.0, 0.1),
    ]);
    std::fs::write(run.join("clusters.json"), records.to_string()).unwrap();
    std::fs::write(
        run.join("features.geojson"),
        r#"{"type":"FeatureCollection","crs":{"type":"name","properties":{"name":"urn:ogc:def:crs:EPSG::3826"}},"features":[]}"#,
    )
    .unwrap();
    std::fs::write(dir.join("old.rules"), RULES).unwrap();
    let edited = RULES.replace("const stop_w_min = 0.30 m", "const stop_w_min = 0.25 m");
    assert_ne!(edited, RULES);
    std::fs::write(dir.join("new.rules"), edited).unwrap();
}

fn roadcode(dir: &Path, args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_roadcode")).current_dir(dir).args(args).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn diff_reports_writes_geojson_and_exits_by_flag() {
    let dir = tempfile::tempdir().unwrap();
    fixture(dir.path());
    let (code, out, err) =
        roadcode(dir.path(), &["rules", "diff", "old.rules", "new.rules", "--run", "run", "--out", "changes.geojson"]);
    assert_eq!(code, 0, "a diff is information: {err}");
    assert!(out.contains("const stop_w_min: 0.3 m → 0.25 m"), "{out}");
    assert!(out.contains("1  none → stop_line"), "{out}");
    assert!(out.contains("c-0000000002") && !out.contains("c-0000000003 "), "{out}");
    let g: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("changes.geojson")).unwrap()).unwrap();
    assert_eq!(g["crs"]["properties"]["name"], "urn:ogc:def:crs:EPSG::3826");
    let features = g["features"].as_array().unwrap();
    assert_eq!(features.len(), 1);
    assert_eq!(features[0]["properties"]["id"], "c-0000000002");
    assert_eq!(features[0]["properties"]["to"], "stop_line");
    assert_eq!(features[0]["geometry"]["coordinates"][0][2], serde_json::json!([101.0, 203.0]));

    let (code, _, _) =
        roadcode(dir.path(), &["rules", "diff", "old.rules", "new.rules", "--run", "run", "--fail-on-change"]);
    assert_eq!(code, 1, "--fail-on-change with a change");
    let (code, _, _) =
        roadcode(dir.path(), &["rules", "diff", "old.rules", "old.rules", "--run", "run", "--fail-on-change"]);
    assert_eq!(code, 0, "--fail-on-change without a change");

    let (code, out, _) =
        roadcode(dir.path(), &["rules", "diff", "old.rules", "new.rules", "--run", "run", "--format", "json"]);
    assert_eq!(code, 0);
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(j["changed"], 1);
    assert_eq!(j["changes"][0]["kind"], "added");
    assert_eq!(j["transitions"][0], serde_json::json!({"from": "none", "to": "stop_line", "count": 1}));
}

#[test]
fn diff_without_a_run_folder_is_an_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    fixture(dir.path());
    let (code, _, err) = roadcode(dir.path(), &["rules", "diff", "old.rules", "new.rules", "--run", "nowhere"]);
    assert_eq!(code, 2);
    assert!(err.contains("nowhere/clusters.json") && err.contains("roadcode run"), "{err}");
}

#[test]
fn explain_from_a_run_by_cluster_id() {
    let dir = tempfile::tempdir().unwrap();
    fixture(dir.path());
    let (code, out, err) =
        roadcode(dir.path(), &["rules", "explain", "new.rules", "--run", "run", "--cluster", "c-0000000002"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("stored class: none") && out.contains("winner: stop_line"), "{out}");
    assert!(out.contains("width = 0.27 m"), "{out}");

    let (code, _, err) =
        roadcode(dir.path(), &["rules", "explain", "new.rules", "--run", "run", "--cluster", "c-000000002"]);
    assert_eq!(code, 2);
    assert!(err.contains("3 records") && err.contains("did you mean `c-0000000002`"), "{err}");

    let (code, _, err) = roadcode(
        dir.path(),
        &["rules", "explain", "new.rules", "--run", "run", "--cluster", "c-0000000002", "--features", "width=1"],
    );
    assert_eq!(code, 2);
    assert!(err.contains("cannot be used with"), "{err}");
}
