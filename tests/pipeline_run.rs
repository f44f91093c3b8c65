//! The pipeline end to end on a small sample scene: per-class counts and a sample of features
//! (insta snapshot), byte-identical outputs across runs, cache hits on a re-run, and the
//! outputs reading back (classified LAS classes, GeoJSON).
use roadcode::classify::RuleEngine;
use roadcode::pipeline::{self, Profile, RulesIdentity, RunRequest};
use roadcode::rules::RuleSet;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn request(scene: &Path, out: &Path, cache: Option<PathBuf>) -> RunRequest {
    request_for(&scene.join("cloud.laz"), scene, out, cache)
}

/// The Taiwan profile's run of `cloud` with the trajectory of `scene`.
fn request_for(cloud: &Path, scene: &Path, out: &Path, cache: Option<PathBuf>) -> RunRequest {
    RunRequest {
        cache_dir: cache,
        ..RunRequest::new(
            cloud,
            &scene.join("trajectory.csv"),
            out,
            Profile::load(&root().join("profiles/tw-default.toml")).unwrap(),
        )
    }
}

fn rules() -> (RuleSet, RulesIdentity) {
    let path = root().join("rules/tw-motc.rules");
    let r = RuleSet::load(&path).unwrap();
    let id = RulesIdentity::of(&path, &r);
    (r, id)
}

#[test]
fn junction_pipeline_counts_determinism_cache_and_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene");
    let opts = roadcode::scene::SceneOptions { density_scale: 0.6, length_m: None };
    roadcode::scene::generate("junction", 7, &opts, &scene).unwrap();
    let (rules, identity) = rules();
    assert!(rules.class_count() >= 6);

    let cache = dir.path().join("cache");
    let out1 = dir.path().join("run1");
    let first = pipeline::run(&request(&scene, &out1, Some(cache.clone())), &rules, &identity).unwrap();
    let out2 = dir.path().join("run2");
    let second = pipeline::run(&request(&scene, &out2, Some(cache.clone())), &rules, &identity).unwrap();

    // Same input and rules: byte-identical outputs.
    for f in [
        "features.geojson",
        "cloud.laz",
        "ground.pcd",
        "markings.pcd",
        "clusters.json",
        "shp/lane_lines.shp",
        "shp/lane_lines.dbf",
    ] {
        let (a, b) = (std::fs::read(out1.join(f)).unwrap(), std::fs::read(out2.join(f)).unwrap());
        assert!(a == b, "{f} differs between runs");
    }
    // The second run found the heavy stages in the cache.
    let stage =
        |r: &roadcode::pipeline::report::RunReport, n: &str| r.stages.iter().find(|s| s.name == n).cloned().unwrap();
    assert_eq!(stage(&first.report, "ground").cache_hits, 0);
    assert!(stage(&second.report, "ground").cache_hits > 0 && stage(&second.report, "ground").cache_misses == 0);
    assert!(stage(&second.report, "cluster").cache_hits > 0 && stage(&second.report, "cluster").cache_misses == 0);
    // The report names inputs by content hash and the rules by id and hash.
    assert_eq!(first.report.cloud.hash, roadcode::util::hash_file(&scene.join("cloud.laz")).unwrap());
    assert_eq!(first.report.rules.id, "TW-MOTC");
    assert!(first.report.intensity.iter().all(|m| m.otsu_threshold > 1.0));
    // No staging folder left.
    assert!(
        std::fs::read_dir(&out1).unwrap().all(|e| !e.unwrap().file_name().to_string_lossy().starts_with(".staging"))
    );

    // ground.pcd (streamed tile by tile) reads back whole: the header's count is every record,
    // the frame is the classified cloud's, and its points are the ground voxels of the cores
    // (fewer than the ground and road points at full resolution, and not a handful).
    let ground_path = out1.join("ground.pcd");
    let ground = roadcode::io::pcd::read(&ground_path).unwrap();
    let ground_bytes = std::fs::read(&ground_path).unwrap();
    let header_len = ground_bytes.windows(12).position(|w| w == b"DATA binary\n").unwrap() + 12;
    assert_eq!(ground_bytes.len() - header_len, ground.len() * 16, "ground.pcd records");
    let header = String::from_utf8_lossy(&ground_bytes[..header_len]).into_owned();
    assert!(header.contains(&format!("\nPOINTS {}\n", ground.len())), "{header}");
    assert!(header.contains("FIELDS x y z intensity\n"), "{header}");
    assert!(
        std::fs::read_dir(&out1).unwrap().all(|e| !e.unwrap().file_name().to_string_lossy().contains(".body")),
        "no PCD body file published"
    );

    // The classified cloud reads back with every point, ground and marking classes present.
    let las = roadcode::io::las::read(&out1.join("cloud.laz")).unwrap();
    assert_eq!(las.len() as u64, first.report.cloud.points);
    let count = |c: u8| las.classification.iter().filter(|v| **v == c).count();
    assert!(count(11) > las.len() / 10, "road surface points");
    assert!(count(roadcode::model::MarkingClass::LaneLine.las_class()) > 1000, "lane-line points");
    assert!(count(roadcode::model::MarkingClass::CrosswalkLine.las_class()) > 1000, "crosswalk points");
    assert_eq!(las.crs.as_ref().and_then(|c| c.epsg), Some(3826));
    let surface = count(2) + count(11);
    assert!(ground.len() > surface / 50 && ground.len() < las.len(), "{} ground voxels", ground.len());
    assert_eq!(ground.crs.as_ref().and_then(|c| c.epsg), Some(3826));
    let (lo, hi) = las.bounds().unwrap();
    let (glo, ghi) = ground.bounds().unwrap();
    let world = |c: &roadcode::model::PointCloud, p: [f32; 3], k: usize| c.origin[k] + p[k] as f64;
    for k in 0..3 {
        assert!(world(&ground, glo, k) >= world(&las, lo, k) - 0.1, "axis {k} min");
        assert!(world(&ground, ghi, k) <= world(&las, hi, k) + 0.1, "axis {k} max");
    }
    let lookup = roadcode::export::las::read_class_lookup(&out1.join("cloud.laz")).unwrap();
    assert!(lookup.iter().any(|(c, d)| *c == 64 && d == "lane_line"));

    // Features read back; the snapshot shows per-class counts and a sample.
    let feats = roadcode::export::geojson::read_candidates(&out1.join("features.geojson")).unwrap();
    assert_eq!(feats.len(), first.candidates.len());
    let mut counts = std::collections::BTreeMap::new();
    for f in &feats {
        *counts.entry(f.class.as_str()).or_insert(0) += 1;
    }
    let mut snap = String::from("per-class counts:\n");
    for (k, v) in &counts {
        snap.push_str(&format!("  {k:<16} {v}\n"));
    }
    snap.push_str("sample (first 12 by id): id | class | rule | style | color | length | width\n");
    let mut sorted: Vec<_> = feats.iter().collect();
    sorted.sort_by(|a, b| a.id.cmp(&b.id));
    for f in sorted.iter().take(12) {
        snap.push_str(&format!(
            "  {} | {} | {} | {} | {} | {:.1} | {:.2}\n",
            f.id,
            f.class.as_str(),
            f.rule,
            f.style.as_deref().unwrap_or("-"),
            f.color.as_deref().unwrap_or("-"),
            f.length,
            f.width
        ));
    }
    insta::with_settings!({snapshot_path => concat!(env!("CARGO_MANIFEST_DIR"), "/snapshots/pipeline"), prepend_module_to_snapshot => false}, {
        insta::assert_snapshot!("junction_seed7_counts", snap);
    });

    // Quality floor on this small scene (the full figures are in the closing notes and docs).
    let report = roadcode::eval::evaluate_files(&scene.join("truth.geojson"), &out1.join("features.geojson"), &{
        let mut o = roadcode::eval::EvalOptions::default();
        o.min_truth_points = 20.0;
        o
    })
    .unwrap();
    let coverage = report.lanes.coverage.unwrap();
    let rmse = report.lanes.lateral_rmse_m.unwrap();
    assert!(coverage > 0.7, "lane coverage {coverage}");
    assert!(rmse < 0.07, "lane lateral RMSE {rmse}");
}

/// The survey's per-pulse fields as the classified cloud should carry them, keyed by the
/// point's time and millimetre position.
type PulseKey = (u64, i64, i64);

/// Return number and count, scan direction, edge, synthetic, scan angle (0.006° steps), user
/// data, point source id.
type Pulse = (u8, u8, bool, bool, bool, i32, u8, u16);

fn pulse_of(p: &las::Point) -> Pulse {
    (
        p.return_number,
        p.number_of_returns,
        p.scan_direction == las::point::ScanDirection::LeftToRight,
        p.is_edge_of_flight_line,
        p.is_synthetic,
        (p.scan_angle / 0.006).round() as i32,
        p.user_data,
        p.point_source_id,
    )
}

fn key_of(p: &las::Point) -> PulseKey {
    (p.gps_time.unwrap().to_bits(), (p.x * 1000.0).round() as i64, (p.y * 1000.0).round() as i64)
}

#[test]
fn classified_cloud_keeps_returns_scan_angle_source_and_user_data_of_legacy_and_extended_input() {
    use std::collections::HashMap;
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene");
    let opts = roadcode::scene::SceneOptions { density_scale: 0.3, length_m: None };
    roadcode::scene::generate("junction", 3, &opts, &scene).unwrap();
    let (rules, identity) = rules();
    let mut reader = las::Reader::from_path(scene.join("cloud.laz")).unwrap();
    let source = reader.header().clone();
    let points: Vec<las::Point> = reader.read_all().unwrap().points().map(|p| p.unwrap()).collect();
    // Point format 1 (legacy: 3-bit returns, scan angle rank in whole degrees) and 6 (extended).
    for (format, name) in [(1u8, "legacy.las"), (6, "extended.laz")] {
        let mut b = las::Builder::from(if format == 1 { (1, 2) } else { (1, 4) });
        b.point_format = las::point::Format::new(format).unwrap();
        b.point_format.is_compressed = name.ends_with(".laz");
        b.transforms = *source.transforms();
        b.vlrs = source.vlrs().clone();
        let path = dir.path().join(name);
        let mut w = las::Writer::from_path(&path, b.into_header().unwrap()).unwrap();
        let mut expected: HashMap<PulseKey, Pulse> = HashMap::new();
        for (i, p) in points.iter().enumerate() {
            let mut q = p.clone();
            q.number_of_returns = 3;
            q.return_number = 1 + (i % 3) as u8;
            q.scan_direction = if i % 2 == 0 { las::point::ScanDirection::LeftToRight } else { Default::default() };
            q.is_edge_of_flight_line = i % 5 == 0;
            q.is_synthetic = i % 7 == 0;
            q.scan_angle = (i % 61) as f32 - 30.0; // whole degrees: exact in both formats
            q.user_data = (i % 251) as u8;
            q.point_source_id = (i % 1000) as u16;
            q.classification = las::point::Classification::Unclassified;
            if format == 1 {
                q.scanner_channel = 0;
                q.is_overlap = false;
            }
            w.write_point(q).unwrap();
        }
        w.close().unwrap();
        // What the file holds (the writer quantises the scan angle its own way).
        for p in las::Reader::from_path(&path).unwrap().read_all().unwrap().points() {
            let p = p.unwrap();
            assert!(expected.insert(key_of(&p), pulse_of(&p)).is_none(), "time and position identify a point");
        }
        assert!(expected.values().any(|v| v.0 == 3 && v.7 > 500), "format {format}: the fields vary");
        let out = dir.path().join(format!("run-{format}"));
        pipeline::run(&request_for(&path, &scene, &out, None), &rules, &identity).unwrap();
        let mut written = las::Reader::from_path(out.join("cloud.laz")).unwrap();
        let mut checked = 0;
        let mut classes = std::collections::BTreeSet::new();
        for p in written.read_all().unwrap().points() {
            let p = p.unwrap();
            let want = expected
                .get(&key_of(&p))
                .unwrap_or_else(|| panic!("format {format}: an output point not in the input"));
            assert_eq!(pulse_of(&p), *want, "format {format}: pulse fields of the point at {:?}", (p.x, p.y));
            classes.insert(u8::from(p.classification));
            checked += 1;
        }
        assert_eq!(checked, points.len(), "format {format}: every input point is in the classified cloud");
        assert!(classes.contains(&2) && classes.contains(&11), "format {format}: still classified: {classes:?}");
    }
}
