//! The raster pyramid through the public API, as the review TUI uses it: a run folder (PCD
//! outputs, or only the classified cloud), a project file beside it, open_or_build, render, bench.
use roadcode::model::PointCloud;
use roadcode::model::cloud::class;
use roadcode::raster::{self, BuildOptions, Location, Pyramid, Shading, Viewport};
use std::path::Path;

const OX: f64 = 310_000.0;
const OY: f64 = 2_770_000.0;

/// A 40 × 8 m road patch every 5 cm with a bright line along y = 4 m (ground class), a tree
/// crown 5 m above the south-west corner (unclassified), and the line as marking class.
fn road() -> (PointCloud, PointCloud) {
    let mut ground = PointCloud::with_origin([OX, OY, 50.0]);
    let mut paint = PointCloud::with_origin([OX, OY, 50.0]);
    for j in 0..160 {
        for i in 0..800 {
            let (x, y) = (i as f32 * 0.05 + 0.02, j as f32 * 0.05 + 0.02);
            let on = (3.9..4.1).contains(&y);
            ground.xyz.push([x, y, 0.0]);
            ground.intensity.push(if on { 9000 } else { 1500 + (i % 7) as u16 * 100 });
            ground.classification.push(if on { class::MARKING_BASE } else { class::GROUND });
            if on {
                paint.xyz.push([x, y, 0.0]);
                paint.intensity.push(9000);
                paint.classification.push(class::UNCLASSIFIED);
            }
        }
    }
    (ground, paint)
}

fn write_pcd_run(dir: &Path) {
    let (ground, paint) = road();
    roadcode::io::pcd::write(&dir.join("ground.pcd"), &ground).expect("ground.pcd");
    roadcode::io::pcd::write(&dir.join("markings.pcd"), &paint).expect("markings.pcd");
}

#[test]
fn project_beside_its_run_folder() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("run");
    std::fs::create_dir(&run).expect("mkdir");
    write_pcd_run(&run);
    let project = dir.path().join("survey.gpkg");
    std::fs::write(&project, b"").expect("project");
    assert_eq!(Location::of(&project).run_dir.as_deref(), Some(run.as_path()));

    let py = raster::open_or_build(&project, &BuildOptions::default()).expect("builds");
    assert!(dir.path().join("survey.raster").is_file());
    let e = py.extent();
    assert!((e[0] - (OX + 0.02)).abs() < 1e-3 && (e[2] - (OX + 39.97)).abs() < 1e-3, "{e:?}");

    // A 200 × 120 frame over the line at 5 cm: the line's rows are tinted, asphalt grey, the
    // rows north of the patch are no data.
    let mut out = Vec::new();
    let view = Viewport { centre: [OX + 20.0, OY + 6.0], metres_per_pixel: 0.05 };
    py.render(&view, 200, 120, Shading::IntensityMarkings, &mut out);
    let at = |x: f64, y: f64| {
        let c = ((x - (view.centre[0] - 100.0 * 0.05)) / 0.05) as usize;
        let r = (((view.centre[1] + 60.0 * 0.05) - y) / 0.05) as usize;
        out[r * 200 + c]
    };
    // Sampled at output pixel centres (x.x25), away from pixel edges.
    let line = at(OX + 20.025, OY + 4.025).expect("line pixel");
    let asphalt = at(OX + 20.025, OY + 6.025).expect("asphalt pixel");
    assert!(line[0] > line[2] + 100, "tinted {line:?}");
    assert_eq!(asphalt[0], asphalt[2]);
    assert_eq!(at(OX + 20.025, OY + 8.525), None);
}

#[test]
fn classified_cloud_when_the_pcds_are_missing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (mut cloud, _) = road();
    // A tree crown above the south-west corner: not part of the plan view of the road.
    for i in 0..200 {
        cloud.push_world([OX + 0.5 + (i % 20) as f64 * 0.01, OY + 0.5 + (i / 20) as f64 * 0.01, 55.0], 60000, None, 1);
    }
    // And an unclassified point outside the road: dropped with the others.
    cloud.push_world([OX + 45.0, OY + 4.0, 50.0], 100, None, class::UNCLASSIFIED);
    roadcode::io::las::write(&dir.path().join("cloud.laz"), &cloud).expect("cloud.laz");
    let py = raster::open_or_build(dir.path(), &BuildOptions::default()).expect("builds");
    assert!(py.extent()[2] < OX + 40.0, "unclassified points are not rasterised: {:?}", py.extent());
    let line = py.pixel_at(0, OX + 10.0, OY + 4.0).expect("line");
    assert_eq!(line.marking, 1.0);
    let corner = py.pixel_at(0, OX + 0.55, OY + 0.55).expect("corner");
    assert!(corner.z_max < 50.01, "the tree crown is not in the plan view: {corner:?}");
}

#[test]
fn no_source_is_a_clear_error() {
    let dir = tempfile::tempdir().expect("tempdir");
    let err = raster::open_or_build(dir.path(), &BuildOptions::default()).expect_err("no sources");
    let msg = err.to_string();
    assert!(msg.contains(&dir.path().display().to_string()) && msg.contains("ground.pcd"), "{msg}");
    let project = dir.path().join("p.gpkg");
    std::fs::write(&project, b"").expect("project");
    assert!(raster::open_or_build(&project, &BuildOptions::default()).is_err());
}

#[test]
fn bench_reports_what_it_measured() {
    let dir = tempfile::tempdir().expect("tempdir");
    write_pcd_run(dir.path());
    let cache = dir.path().join("bench.raster");
    let zooms = [0.05, 0.1, 0.2];
    let r = raster::bench(dir.path(), &cache, 0.05, 200, 120, &zooms, 4).expect("bench");
    assert_eq!(r.file_bytes, std::fs::metadata(&cache).expect("cache").len());
    assert_eq!(r.renders.len(), 3);
    assert!(r.renders.windows(2).all(|w| w[0].level < w[1].level), "{r}");
    assert!(r.renders.iter().all(|t| t.filled > 0.0 && t.mean_ms <= t.max_ms), "{r}");
    assert_eq!(Pyramid::open(&cache).expect("open").tile_count(), r.tiles);
    assert!(r.to_string().contains("render 200×120"));
}
