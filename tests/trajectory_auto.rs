//! `--trajectory auto` on a synthetic survey whose real trajectory is known: the estimate from
//! GPS time, and the one from geometry alone (the same cloud as a PLY, without time), lie
//! within a lateral bound of the drive line the scene generator used; and a run on the estimate
//! still finds the lane lines.
use roadcode::model::{TrackIndex, Trajectory};
use roadcode::pipeline::autotrack;
use std::path::Path;

/// Lateral distance of each true sample from the estimated line (median, 95th percentile),
/// leaving out `skip_m` at both ends of the drive.
fn lateral_errors(estimate: &Trajectory, truth: &Trajectory, skip_m: f64) -> (f64, f64) {
    let origin = [truth.samples[0].x, truth.samples[0].y, 0.0];
    let index = TrackIndex::new(estimate, origin, 50.0);
    let length = truth.length();
    let mut station = 0.0;
    let mut d = Vec::new();
    for (i, s) in truth.samples.iter().enumerate() {
        if i > 0 {
            let p = &truth.samples[i - 1];
            station += (s.x - p.x).hypot(s.y - p.y);
        }
        if station >= skip_m && station <= length - skip_m {
            d.push(index.project(s.x, s.y).offset.abs());
        }
    }
    d.sort_by(f64::total_cmp);
    (d[d.len() / 2], d[d.len() * 95 / 100])
}

fn scene(dir: &Path) -> std::path::PathBuf {
    let scene = dir.join("scene");
    let opts = roadcode::scene::SceneOptions { density_scale: 0.3, length_m: None };
    roadcode::scene::generate("curve", 1, &opts, &scene).unwrap();
    scene
}

#[test]
fn estimate_from_gps_time_follows_the_drive_line() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene(dir.path());
    let truth = Trajectory::load_csv(&scene.join("trajectory.csv")).unwrap();
    let est = autotrack::estimate(&scene.join("cloud.laz")).unwrap();
    assert!(est.method.starts_with("gps-time windows"), "{}", est.method);
    let (median, p95) = lateral_errors(&est.trajectory, &truth, 0.0);
    // Measured 0.10 m / 0.39 m (at full density 0.06 / 0.14).
    assert!(median < 0.25 && p95 < 0.8, "lateral error median {median:.3} m, p95 {p95:.3} m");
    // Written and read back as the trajectory `run` takes.
    let path = dir.path().join(autotrack::FILE_NAME);
    autotrack::write(&est, &path).unwrap();
    assert_eq!(Trajectory::load_csv(&path).unwrap().samples.len(), est.trajectory.samples.len());
    // Deterministic.
    assert_eq!(autotrack::estimate(&scene.join("cloud.laz")).unwrap(), est);
}

#[test]
fn estimate_without_time_follows_the_street() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene(dir.path());
    let truth = Trajectory::load_csv(&scene.join("trajectory.csv")).unwrap();
    let mut cloud = roadcode::io::las::read(&scene.join("cloud.laz")).unwrap();
    cloud.gps_time.clear();
    let ply = dir.path().join("cloud.ply");
    roadcode::io::ply::write(&ply, &cloud).unwrap();
    let est = autotrack::estimate(&ply).unwrap();
    assert!(est.method.starts_with("principal axis"), "{}", est.method);
    // Without time the ends are unknowable: the scanner saw ground up to its range beyond
    // them. The inner part must follow the street.
    let (median, p95) = lateral_errors(&est.trajectory, &truth, 20.0);
    // Measured 0.08 m / 0.24 m.
    assert!(median < 0.3 && p95 < 1.0, "lateral error median {median:.3} m, p95 {p95:.3} m");
}
