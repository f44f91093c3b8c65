//! The pipeline on real third-party surveys: the Argoverse 2 sweep scored against its HD map and
//! the Lille street crop, both from the data folder (`../shared/data` beside the checkout, as in
//! CI, or `$ROADCODE_DATA`; never copied into the repository: `tests/common/data.rs`), and the
//! vendor MLS slice (BSD, vendored in `tests/fixtures/jakarto-mls-slice/`), the last two run
//! without a trajectory file.
mod common;

use common::data::{fixture, require};
use roadcode::eval::{EvalOptions, evaluate_truth_files};
use roadcode::pipeline::{self, Profile, RulesIdentity, RunRequest};
use roadcode::rules::RuleSet;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn rules() -> (RuleSet, RulesIdentity) {
    let path = root().join("rules/tw-motc.rules");
    let r = RuleSet::load(&path).unwrap();
    let id = RulesIdentity::of(&path, &r);
    (r, id)
}

/// The Argoverse 2 log (CC BY-NC-SA: read from the data folder, never vendored).
const AV2: &str = "av2-sensor-log-7fab2350";

/// The part of the map the sweep reaches: ±25 m around the vehicle at the sweep's time (the map
/// holds 801 m of painted lines over the whole 16 s log; one sweep sees 69 m of them).
const AV2_REGION: &str = "5198.8,2360.4,5248.8,2410.4";

/// Runs the sparse profile on one AV2 sweep (only options differ from the default) and scores
/// it against the map inside [`AV2_REGION`]; checks that the split kept a thin tail, not the
/// ground (Otsu on this unimodal histogram, the old behaviour, kept 28 % of it and covered 0.004).
fn av2_lanes(av2: &Path, sweep: &str) -> roadcode::eval::LaneScore {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let profile = Profile::load(&root().join("profiles/av2-sparse.toml")).unwrap();
    let req = RunRequest::new(
        &av2.join(format!("sensors/lidar/{sweep}_city.las")),
        &av2.join("derived/trajectory.csv"),
        &out,
        profile,
    );
    let (rules, identity) = rules();
    let outcome = pipeline::run(&req, &rules, &identity).unwrap();

    let model = &outcome.report.intensity[0];
    assert_eq!(model.method, "tail", "η {}", model.separability);
    let split = outcome.report.stages.iter().find(|s| s.name == "intensity").cloned().unwrap();
    let share = split.points_out as f64 / split.points_in as f64;
    assert!(share < 0.10, "the intensity split kept {:.1} % of the ground as paint", 100.0 * share);

    let mut opts = EvalOptions::default();
    opts.set("crosswalk_areas", "true").unwrap();
    opts.set("region", AV2_REGION).unwrap();
    let truths = [av2.join("derived/painted_lines.geojson"), av2.join("derived/crosswalks.geojson")];
    let truth_refs: Vec<&Path> = truths.iter().map(PathBuf::as_path).collect();
    let report = evaluate_truth_files(&truth_refs, &out.join("features.geojson"), &opts).unwrap();
    let lanes = report.lanes;
    assert!(lanes.truth_length_m > 60.0 && lanes.truth_length_m < 80.0, "region truth {} m", lanes.truth_length_m);
    assert!(lanes.lateral_rmse_m.unwrap() <= 0.18, "lateral RMSE {:?}", lanes.lateral_rmse_m);
    lanes
}

/// First sweep. Measured (session 8): coverage 0.117, length precision 0.368, lateral RMSE 0.080 m.
#[test]
fn av2_first_sweep_finds_painted_lane_lines() {
    let Some(av2) = require(AV2) else { return };
    let lanes = av2_lanes(&av2, "315966265259836000");
    let (coverage, precision) = (lanes.coverage.unwrap(), lanes.precision.unwrap());
    assert!(coverage >= 0.08, "lane-line coverage {coverage:.3} (measured 0.117)");
    assert!(precision >= 0.18, "lane-line precision {precision:.3} (measured 0.368)");
}

/// Second sweep, 0.1 s later. Measured (session 8): coverage 0.186, precision 0.338, RMSE 0.132 m.
#[test]
fn av2_second_sweep_finds_painted_lane_lines() {
    let Some(av2) = require(AV2) else { return };
    let lanes = av2_lanes(&av2, "315966265360032000");
    let (coverage, precision) = (lanes.coverage.unwrap(), lanes.precision.unwrap());
    assert!(coverage >= 0.12, "lane-line coverage {coverage:.3} (measured 0.186)");
    assert!(precision >= 0.28, "lane-line precision {precision:.3} (measured 0.338)");
}

fn bin() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_roadcode"))
}

/// Runs `roadcode run --trajectory auto` on `cloud` and returns the report and stderr.
fn run_auto(cloud: &Path, out: &Path) -> (serde_json::Value, String) {
    let o = bin()
        .args(["run", "--no-cache", "--trajectory", "auto", "--cloud"])
        .arg(cloud)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(o.status.success(), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    (report, stderr)
}

fn stage(report: &serde_json::Value, name: &str) -> (u64, u64) {
    let s = report["stages"].as_array().unwrap().iter().find(|s| s["name"] == name).unwrap();
    (s["points_in"].as_u64().unwrap(), s["points_out"].as_u64().unwrap())
}

/// The estimate is announced on stderr and in the report, written beside the outputs, and
/// every output is there.
fn assert_estimated_run(out: &Path, report: &serde_json::Value, stderr: &str) {
    assert!(stderr.contains("trajectory estimated from"), "{stderr}");
    let warnings = report["warnings"].as_array().unwrap();
    assert!(warnings.iter().any(|w| w.as_str().unwrap().contains("trajectory estimated from")), "{warnings:?}");
    let estimated = out.join(roadcode::pipeline::autotrack::FILE_NAME);
    assert!(roadcode::model::Trajectory::load_csv(&estimated).unwrap().samples.len() >= 2);
    assert_eq!(report["trajectory"]["path"].as_str().unwrap(), estimated.display().to_string());
    for f in ["features.geojson", "cloud.laz", "project.gpkg", "clusters.json"] {
        assert!(out.join(f).exists(), "{f} missing");
    }
}

/// Lille street crop (PLY, xyz only, no trajectory): read whole, drive line along the street.
/// Measured: 77,776 of 170,610 points ground (46 %), kerb keeps 63,287; without intensity no
/// point is paint, so no feature (the honest answer).
#[test]
fn lille_ply_runs_without_a_trajectory() {
    // No licence to redistribute (NPM3D research data): read from the data folder, never vendored.
    let Some(lille) = require("npm3d-lille-street-small/Lille_street_small.ply") else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let (report, stderr) = run_auto(&lille, &out);
    assert_estimated_run(&out, &report, &stderr);
    assert_eq!(report["cloud"]["points"], 170_610);
    assert_eq!(report["far_points"], 0, "the estimated line reaches the whole crop");
    let (points, ground) = stage(&report, "ground");
    let share = ground as f64 / points as f64;
    assert!((0.3..0.7).contains(&share), "ground share {share:.3}");
    assert_eq!(stage(&report, "intensity").1, 0, "no intensity, no paint");
    assert_eq!(report["features"], 0);
    // The street runs along the crop's long side and its façades (NNE, about 15°): so does the
    // estimate, end to end (its samples wander by a metre or two: the crop's point density is
    // nearly even, so the density peak under the vehicle is weak).
    let est = roadcode::model::Trajectory::load_csv(&out.join(roadcode::pipeline::autotrack::FILE_NAME)).unwrap();
    let (a, b) = (&est.samples[1], &est.samples[est.samples.len() - 2]);
    let h = (b.x - a.x).atan2(b.y - a.y).to_degrees().rem_euclid(180.0);
    assert!(!(40.0..=170.0).contains(&h), "heading {h}");
}

/// Jakarto vendor slice (LAS, 0.02 s: five scan lines, GPS time, no CRS): the windows move
/// 0.12 m, so the heading comes from across the scan lines (east, the lines run north).
/// Measured: 9,203 of 10,253 points ground; 3 paint points, no feature (one instant of a survey
/// holds no marking a rule can recognise).
#[test]
fn jakarto_slice_runs_without_a_trajectory() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let (report, stderr) = run_auto(&fixture("jakarto-mls-slice/test_0.02_seconde.las"), &out);
    assert_estimated_run(&out, &report, &stderr);
    assert!(stderr.contains("heading across the scan lines"), "{stderr}");
    assert_eq!(report["cloud"]["points"], 10_310);
    let (points, ground) = stage(&report, "ground");
    assert!(ground as f64 > 0.6 * points as f64 && ground < points, "ground {ground} of {points}");
    let est = roadcode::model::Trajectory::load_csv(&out.join(roadcode::pipeline::autotrack::FILE_NAME)).unwrap();
    let h = est.samples[0].heading;
    assert!((60.0..120.0).contains(&h) || (240.0..300.0).contains(&h), "heading {h}");
    assert!(report["features"].as_u64().unwrap() <= 2);
}
