//! The pipeline on real third-party surveys from `../shared/data` (beside the checkout, as in CI;
//! never copied into the repository): the Argoverse 2 sweep scored against its HD map.
use roadcode::eval::{EvalOptions, evaluate_truth_files};
use roadcode::pipeline::{self, Profile, RulesIdentity, RunRequest};
use roadcode::rules::RuleSet;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn data(rel: &str) -> PathBuf {
    let p = root().join("../shared/data").join(rel);
    assert!(p.exists(), "{} is missing: the real-data tests need ../shared/data beside the checkout", p.display());
    p
}

fn rules() -> (RuleSet, RulesIdentity) {
    let path = root().join("rules/tw-motc.rules");
    let r = RuleSet::load(&path).unwrap();
    let id = RulesIdentity::of(&path, &r);
    (r, id)
}

/// The part of the map the sweep reaches: ±25 m around the vehicle at the sweep's time (the map
/// holds 801 m of painted lines over the whole 16 s log; one sweep sees 69 m of them).
const AV2_REGION: &str = "5198.8,2360.4,5248.8,2410.4";

/// AV2 log 7fab2350, first sweep, with the sparse profile (only options differ from the
/// default). Measured: lane-line coverage 0.117, length precision 0.183, lateral RMSE 0.080 m.
/// The floors have margin; Otsu on this unimodal histogram (the old behaviour) kept 28 % of the
/// ground as paint and covered 0.004.
#[test]
fn av2_sweep_finds_painted_lane_lines() {
    let av2 = data("av2-sensor-log-7fab2350");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let profile = Profile::load(&root().join("profiles/av2-sparse.toml")).unwrap();
    let req = RunRequest::new(
        &av2.join("sensors/lidar/315966265259836000_city.las"),
        &av2.join("derived/trajectory.csv"),
        &out,
        profile,
    );
    let (rules, identity) = rules();
    let outcome = pipeline::run(&req, &rules, &identity).unwrap();

    // The split detected the unimodal histogram and kept a thin tail, not the ground.
    let model = &outcome.report.intensity[0];
    assert_eq!(model.method, "tail", "η {}", model.separability);
    let stage = |n: &str| outcome.report.stages.iter().find(|s| s.name == n).cloned().unwrap();
    let split = stage("intensity");
    let share = split.points_out as f64 / split.points_in as f64;
    assert!(share < 0.10, "the intensity split kept {:.1} % of the ground as paint", 100.0 * share);

    let mut opts = EvalOptions::default();
    opts.set("crosswalk_areas", "true").unwrap();
    opts.set("region", AV2_REGION).unwrap();
    let truths = [av2.join("derived/painted_lines.geojson"), av2.join("derived/crosswalks.geojson")];
    let truth_refs: Vec<&Path> = truths.iter().map(PathBuf::as_path).collect();
    let report = evaluate_truth_files(&truth_refs, &out.join("features.geojson"), &opts).unwrap();
    let lanes = &report.lanes;
    let coverage = lanes.coverage.unwrap();
    let precision = lanes.precision.unwrap();
    assert!(lanes.truth_length_m > 60.0 && lanes.truth_length_m < 80.0, "region truth {} m", lanes.truth_length_m);
    assert!(coverage >= 0.08, "lane-line coverage {coverage:.3} (measured 0.117)");
    assert!(precision >= 0.10, "lane-line precision {precision:.3} (measured 0.183)");
    assert!(lanes.lateral_rmse_m.unwrap() <= 0.15, "lateral RMSE {:?}", lanes.lateral_rmse_m);
}
