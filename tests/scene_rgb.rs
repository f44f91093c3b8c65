//! Colour from RGB end to end: a coloured scene where yellow and white paint return the same
//! laser intensity (`curve+rgb+equal-paint`), so only colour can tell them apart. With RGB the
//! lane-line colour accuracy is high; the same points without RGB still run, on the intensity
//! fallback.
use roadcode::pipeline::{self, Profile, RulesIdentity, RunRequest};
use roadcode::rules::RuleSet;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn run(cloud: &Path, trajectory: &Path, out: &Path) -> roadcode::eval::EvalReport {
    let path = root().join("rules/tw-motc.rules");
    let rules = RuleSet::load(&path).unwrap();
    let identity = RulesIdentity::of(&path, &rules);
    let req =
        RunRequest::new(&cloud, &trajectory, &out, Profile::load(&root().join("profiles/tw-default.toml")).unwrap());
    pipeline::run(&req, &rules, &identity).unwrap();
    let mut o = roadcode::eval::EvalOptions::default();
    o.min_truth_points = 20.0;
    roadcode::eval::evaluate_files(&cloud.with_file_name("truth.geojson"), &out.join("features.geojson"), &o).unwrap()
}

#[test]
fn colour_from_rgb_where_intensity_cannot_tell_and_fallback_without() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene");
    let opts = roadcode::scene::SceneOptions { density_scale: 0.6, length_m: None };
    roadcode::scene::generate("curve+rgb+equal-paint", 3, &opts, &scene).unwrap();
    let info = roadcode::io::las::info(&scene.join("cloud.laz")).unwrap();
    assert!(info.has_rgb && info.point_format == 7, "scene written with colour (PDRF 7)");

    let with = run(&scene.join("cloud.laz"), &scene.join("trajectory.csv"), &dir.path().join("rgb"));
    let acc = with.lanes.color_accuracy.unwrap();
    assert!(with.lanes.color_compared_m > 500.0, "colour compared over {} m", with.lanes.color_compared_m);
    assert!(acc > 0.95, "lane-line colour accuracy with RGB {acc}");
    // Outputs keep the colour: classified cloud in PDRF 7, marking PCD with an rgb field.
    assert_eq!(roadcode::io::las::info(&dir.path().join("rgb/cloud.laz")).unwrap().point_format, 7);
    assert!(roadcode::io::pcd::read(&dir.path().join("rgb/markings.pcd")).unwrap().has_rgb());

    // The same points without colour: the intensity fallback still derives a colour.
    let mut cloud = roadcode::io::las::read(&scene.join("cloud.laz")).unwrap();
    cloud.rgb = None;
    let plain = dir.path().join("plain");
    std::fs::create_dir_all(&plain).unwrap();
    roadcode::io::las::write(&plain.join("cloud.laz"), &cloud).unwrap();
    std::fs::copy(scene.join("truth.geojson"), plain.join("truth.geojson")).unwrap();
    let without = run(&plain.join("cloud.laz"), &scene.join("trajectory.csv"), &dir.path().join("plain-run"));
    assert_eq!(roadcode::io::las::info(&dir.path().join("plain-run/cloud.laz")).unwrap().point_format, 6);
    assert_eq!(without.lanes.coverage, with.lanes.coverage, "colour changes attributes, not geometry");
    assert!(without.lanes.color_compared_m > 500.0, "fallback colours: {} m", without.lanes.color_compared_m);
    let fallback = without.lanes.color_accuracy.unwrap();
    eprintln!("lane colour accuracy: RGB {acc:.3}, intensity fallback on equal paint {fallback:.3}");
    assert!(acc > fallback, "RGB {acc} should beat intensity {fallback} where paint intensities are equal");
}
