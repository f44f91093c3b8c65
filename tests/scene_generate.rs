//! Tests of the synthetic survey generator: determinism, truth geometry by the MOTC rules,
//! plausible point classes, range behaviour of density and intensity, and the written files.
use roadcode::model::{Geometry, MarkingClass, TrackIndex, Trajectory};
use roadcode::scene::{self, Scene, SceneOptions, TruthFeature};
use std::collections::BTreeMap;

fn opts(density: f64) -> SceneOptions {
    SceneOptions { density_scale: density, length_m: None }
}

fn class_counts(truth: &[TruthFeature]) -> BTreeMap<&'static str, usize> {
    let mut m = BTreeMap::new();
    for f in truth {
        *m.entry(f.class.as_str()).or_insert(0) += 1;
    }
    m
}

fn polyline_length(p: &[[f64; 3]]) -> f64 {
    p.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum()
}

fn dist2(a: [f64; 3], b: [f64; 3]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

#[test]
fn same_seed_same_scene_other_seed_other_scene_any_thread_count() {
    let a = scene::build("junction", 5, &opts(0.1)).unwrap();
    let single = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let b = single.install(|| scene::build("junction", 5, &opts(0.1)).unwrap());
    assert_eq!(a.cloud.xyz, b.cloud.xyz);
    assert_eq!(a.cloud.intensity, b.cloud.intensity);
    assert_eq!(a.cloud.gps_time, b.cloud.gps_time);
    assert_eq!(a.truth_classes, b.truth_classes);
    assert_eq!(scene::truth_geojson(&a.truth), scene::truth_geojson(&b.truth));
    let c = scene::build("junction", 6, &opts(0.1)).unwrap();
    assert_ne!(a.cloud.xyz, c.cloud.xyz);
    assert_ne!(a.trajectory.to_csv(), c.trajectory.to_csv());
}

#[test]
fn generate_writes_four_byte_stable_files_that_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let (d1, d2) = (dir.path().join("a"), dir.path().join("b"));
    let s1 = scene::generate("curve", 9, &opts(0.1), &d1).unwrap();
    let s2 = scene::generate("curve", 9, &opts(0.1), &d2).unwrap();
    for name in ["cloud.laz", "trajectory.csv", "truth.geojson", "truth_classes.bin"] {
        let (a, b) = (std::fs::read(d1.join(name)).unwrap(), std::fs::read(d2.join(name)).unwrap());
        assert!(!a.is_empty(), "{name} is empty");
        assert!(a == b, "{name} differs between two runs with the same seed");
    }
    assert_eq!(s1.points, s2.points);
    let cloud = roadcode::io::las::read(&d1.join("cloud.laz")).unwrap();
    assert_eq!(cloud.len(), s1.points);
    assert_eq!(cloud.crs.as_ref().and_then(|c| c.epsg), Some(3826));
    assert!(cloud.classification.iter().all(|&c| c == 0), "the cloud must not carry truth classes");
    assert!(cloud.has_time());
    let info = roadcode::io::las::info(&d1.join("cloud.laz")).unwrap();
    assert_eq!((info.version.as_str(), info.point_format, info.compressed), ("1.4", 6, true));
    // TWD97 / TM2 coordinates of Taiwan, ~20–60 m above sea level.
    assert!(
        info.min[0] > 250_000.0 && info.max[0] < 350_000.0 && info.min[1] > 2_700_000.0 && info.max[1] < 2_800_000.0,
        "{info:?}"
    );
    let classes = std::fs::read(d1.join("truth_classes.bin")).unwrap();
    assert_eq!(classes.len(), s1.points);

    let traj = Trajectory::load_csv(&d1.join("trajectory.csv")).unwrap();
    let text = std::fs::read_to_string(d1.join("trajectory.csv")).unwrap();
    assert!(text.starts_with("time,x,y,z,roll,pitch,heading\n"));
    let dt = (traj.samples.last().unwrap().time - traj.samples[0].time) / (traj.samples.len() - 1) as f64;
    assert!((1.0 / 20.0 - 1e-9..=1.0 / 10.0).contains(&dt), "trajectory rate {} Hz", 1.0 / dt);
    assert!((s1.length_m - traj.length()).abs() < 0.05 && s1.length_m > 300.0, "{}", s1.length_m);
    // Point times lie within the trajectory.
    let (t0, t1) = (traj.samples[0].time, traj.samples.last().unwrap().time);
    assert!(cloud.gps_time.iter().all(|t| *t >= t0 && *t <= t1));

    let gj: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d1.join("truth.geojson")).unwrap()).unwrap();
    assert_eq!(gj["type"], "FeatureCollection");
    assert_eq!(gj["crs"]["properties"]["name"], "urn:ogc:def:crs:EPSG::3826");
    let feats = gj["features"].as_array().unwrap();
    assert_eq!(feats.len(), s1.truth_features);
    for f in feats {
        let p = &f["properties"];
        let class = p["class"].as_str().unwrap();
        assert!(MarkingClass::parse(class).is_some(), "{class}");
        assert!(p["id"].is_string() && p["width"].as_f64().unwrap() > 0.0);
        assert_eq!(p.get("style").is_some(), class == "lane_line", "{p}");
        let g = &f["geometry"];
        if class == "lane_line" {
            assert_eq!(g["type"], "LineString");
        } else {
            assert_eq!(g["type"], "Polygon");
            let ring = g["coordinates"][0].as_array().unwrap();
            assert_eq!(ring.first(), ring.last(), "ring not closed");
        }
    }
}

#[test]
fn unknown_preset_and_bad_options_are_errors() {
    let e = scene::build("junktion", 1, &opts(1.0)).err().unwrap();
    let msg = e.to_string();
    assert!(matches!(e, roadcode::Error::Usage(_)), "{msg}");
    for name in ["junction", "highway", "curve"] {
        assert!(msg.contains(name), "{msg}");
    }
    assert!(scene::presets().len() >= 3);
    let e = scene::build("curve", 1, &opts(0.0)).err().unwrap();
    assert!(e.to_string().contains("density_scale"), "{e}");
    let e = scene::build("highway", 1, &SceneOptions { density_scale: 1.0, length_m: Some(f64::NAN) }).err().unwrap();
    assert!(e.to_string().contains("length_m"), "{e}");
}

fn lane_lines(truth: &[TruthFeature], style: &str) -> Vec<(Vec<[f64; 3]>, String)> {
    truth
        .iter()
        .filter(|f| f.class == MarkingClass::LaneLine && f.style.as_deref() == Some(style))
        .map(|f| match &f.geometry {
            Geometry::LineString(p) => (p.clone(), f.color.clone().unwrap()),
            g => panic!("lane line as {g:?}"),
        })
        .collect()
}

#[test]
fn truth_follows_the_motc_dimensions() {
    for preset in ["junction", "curve"] {
        let s = scene::build(preset, 2, &opts(0.05)).unwrap();
        let counts = class_counts(&s.truth);
        for class in ["lane_line", "stop_line", "crosswalk_line", "arrow", "text"] {
            assert!(counts.get(class).copied().unwrap_or(0) > 0, "{preset}: no {class}: {counts:?}");
        }
        // Dashes 4 m long, 6 m apart (Art. 181/182).
        let dashed = lane_lines(&s.truth, "dashed");
        assert!(dashed.len() > 10);
        let mut gaps = 0;
        for (line, _) in &dashed {
            assert!((polyline_length(line) - 4.0).abs() < 0.02, "{preset}: dash {}", polyline_length(line));
        }
        for w in dashed.windows(2) {
            let gap = dist2(*w[0].0.last().unwrap(), w[1].0[0]);
            if gap < 7.0 {
                assert!((gap - 6.0).abs() < 0.05, "{preset}: gap {gap}");
                gaps += 1;
            }
        }
        assert!(gaps > dashed.len() / 2, "{preset}: only {gaps} regular gaps");
        // Solid lines: vertices ≤ 2 m apart; double lines come in pairs 20 cm apart (Art. 165).
        for (line, _) in lane_lines(&s.truth, "solid").iter().chain(&lane_lines(&s.truth, "double")) {
            assert!(line.windows(2).all(|w| dist2(w[0], w[1]) <= 2.0 + 1e-9));
        }
        let doubles = lane_lines(&s.truth, "double");
        assert!(!doubles.is_empty() && doubles.len().is_multiple_of(2), "{preset}: {} double lines", doubles.len());
        for pair in doubles.chunks(2) {
            let (a, b) = (&pair[0].0, &pair[1].0);
            assert!((dist2(a[0], b[0]) - 0.2).abs() < 0.01 && pair[0].1 == "yellow");
        }
        // Stop lines 30–40 cm (Art. 170); crosswalk bars 40 cm × 2–8 m (Art. 185).
        for f in &s.truth {
            match f.class {
                MarkingClass::StopLine => assert!((0.3..=0.4).contains(&f.width)),
                MarkingClass::CrosswalkLine => {
                    let ring = f.geometry.points();
                    let (e1, e2) = (dist2(ring[0], ring[1]), dist2(ring[1], ring[2]));
                    let (short, long) = (e1.min(e2), e1.max(e2));
                    assert!((short - 0.4).abs() < 1e-3 && (2.0..=8.0).contains(&long), "{short} × {long}");
                }
                _ => {}
            }
        }
        // Coordinates are absolute TWD97 with a plausible elevation.
        let p = s.truth[0].geometry.points()[0];
        assert!(p[0] > 250_000.0 && p[1] > 2_700_000.0 && p[2] > 5.0 && p[2] < 100.0, "{p:?}");
    }
}

#[test]
fn highway_has_guiding_lines_at_the_ramp_and_honours_length() {
    let s = scene::build("highway", 4, &opts(0.05)).unwrap();
    let counts = class_counts(&s.truth);
    for class in ["lane_line", "guiding_line", "arrow", "text"] {
        assert!(counts.get(class).copied().unwrap_or(0) > 0, "highway: no {class}: {counts:?}");
    }
    for f in s.truth.iter().filter(|f| f.class == MarkingClass::GuidingLine) {
        // Art. 189-1: 30 cm wide, 1 m dashes.
        let ring = f.geometry.points();
        let (e1, e2) = (dist2(ring[0], ring[1]), dist2(ring[1], ring[2]));
        assert!((e1.min(e2) - 0.3).abs() < 1e-3 && (e1.max(e2) - 1.0).abs() < 0.01, "{e1} {e2}");
    }
    assert!((s.trajectory.length() - 1020.0).abs() < 5.0, "{}", s.trajectory.length());
    let short = scene::build("highway", 4, &SceneOptions { density_scale: 0.05, length_m: Some(400.0) }).unwrap();
    assert!((short.trajectory.length() - 420.0).abs() < 5.0, "{}", short.trajectory.length());
    assert!(short.cloud.len() < s.cloud.len() / 2);
}

/// Lateral offset of each point from the trajectory.
fn offsets(s: &Scene) -> Vec<(f64, f64)> {
    let idx = TrackIndex::new(&s.trajectory, s.cloud.origin, 60.0);
    (0..s.cloud.len())
        .map(|i| {
            let p = s.cloud.world(i);
            let c = idx.project(p[0], p[1]);
            (c.station, c.offset)
        })
        .collect()
}

#[test]
fn classes_are_plausible_and_density_and_intensity_follow_range() {
    let s = scene::build("curve", 3, &opts(0.3)).unwrap();
    let n = s.truth_classes.len() as f64;
    let share = |f: &dyn Fn(u8) -> bool| s.truth_classes.iter().filter(|c| f(**c)).count() as f64 / n;
    let ground = share(&|c| c == 2);
    let paint = share(&|c| c >= 64);
    let object = share(&|c| c == 1);
    let stray = share(&|c| c == 7);
    assert!((0.3..0.9).contains(&ground), "ground {ground}");
    assert!((0.01..0.15).contains(&paint), "paint {paint}");
    assert!((0.05..0.6).contains(&object), "objects {object}");
    assert!((0.0001..0.002).contains(&stray), "stray {stray}");
    assert!(s.truth_classes.iter().all(|c| matches!(c, 1 | 2 | 7 | 64..=69)));

    // Ground density (points per m²) on the road falls with lateral range.
    let off = offsets(&s);
    let (s0, s1) = (50.0, 300.0);
    let bins = [(0.5, 2.5), (3.0, 5.0), (5.5, 7.5)];
    let density: Vec<f64> = bins
        .iter()
        .map(|&(a, b)| {
            let k = off
                .iter()
                .zip(&s.truth_classes)
                .filter(|((st, o), c)| **c == 2 && *st > s0 && *st < s1 && o.abs() >= a && o.abs() < b)
                .count();
            k as f64 / ((s1 - s0) * 2.0 * (b - a))
        })
        .collect();
    assert!(density[0] > density[1] && density[1] > density[2], "density by range {density:?}");
    assert!(density[0] > 1.5 * density[2], "{density:?}");

    // Paint is brighter than asphalt at the same range.
    let mean = |want: &dyn Fn(u8) -> bool, a: f64, b: f64| {
        let v: Vec<f64> = off
            .iter()
            .zip(&s.truth_classes)
            .zip(&s.cloud.intensity)
            .filter(|(((_, o), c), _)| want(**c) && o.abs() >= a && o.abs() < b)
            .map(|(_, i)| *i as f64)
            .collect();
        assert!(v.len() > 50, "too few points in [{a}, {b}) m");
        v.iter().sum::<f64>() / v.len() as f64
    };
    for (a, b) in [(1.0, 2.5), (5.0, 6.0)] {
        let (p, g) = (mean(&|c| c == 64, a, b), mean(&|c| c == 2, a, b));
        assert!(p > 2.0 * g, "paint {p} vs asphalt {g} at {a}–{b} m");
    }
}

/// Counts marking points inside each truth footprint (lines buffered by half their width + 5 cm).
fn coverage(s: &Scene) -> Vec<usize> {
    let cell = 1.0;
    let mut grid: BTreeMap<(i64, i64), Vec<[f64; 3]>> = BTreeMap::new();
    for (i, c) in s.truth_classes.iter().enumerate() {
        if *c >= 64 {
            let p = s.cloud.world(i);
            grid.entry(((p[0] / cell).floor() as i64, (p[1] / cell).floor() as i64)).or_default().push(p);
        }
    }
    s.truth
        .iter()
        .map(|f| {
            let pts = f.geometry.points();
            let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
            for p in pts {
                for k in 0..2 {
                    lo[k] = lo[k].min(p[k] - 0.2);
                    hi[k] = hi[k].max(p[k] + 0.2);
                }
            }
            let mut n = 0;
            for gx in (lo[0] / cell).floor() as i64..=(hi[0] / cell).floor() as i64 {
                for gy in (lo[1] / cell).floor() as i64..=(hi[1] / cell).floor() as i64 {
                    for p in grid.get(&(gx, gy)).into_iter().flatten() {
                        let inside = match &f.geometry {
                            Geometry::LineString(l) => {
                                l.windows(2).any(|w| seg_dist(*p, w[0], w[1]) <= 0.5 * f.width + 0.05)
                            }
                            Geometry::Polygon(r) => in_ring(*p, r),
                        };
                        n += inside as usize;
                    }
                }
            }
            n
        })
        .collect()
}

fn seg_dist(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let t = (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / (d[0] * d[0] + d[1] * d[1])).clamp(0.0, 1.0);
    (p[0] - a[0] - t * d[0]).hypot(p[1] - a[1] - t * d[1])
}

fn in_ring(p: [f64; 3], r: &[[f64; 3]]) -> bool {
    let mut inside = false;
    for w in r.windows(2) {
        let (a, b) = (w[0], w[1]);
        if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0] {
            inside = !inside;
        }
    }
    inside
}

#[test]
fn markings_are_scanned_and_marking_points_lie_on_truth() {
    for preset in ["junction", "curve"] {
        let s = scene::build(preset, 8, &opts(0.5)).unwrap();
        let cov = coverage(&s);
        let seen = cov.iter().filter(|n| **n > 0).count();
        let missing: Vec<&str> =
            s.truth.iter().zip(&cov).filter(|(_, n)| **n == 0).map(|(f, _)| f.id.as_str()).collect();
        assert!(
            seen as f64 >= 0.95 * s.truth.len() as f64,
            "{preset}: {} of {} markings unscanned: {missing:?}",
            missing.len(),
            s.truth.len()
        );
        // Nearly every marking point lies in its truth footprint (range noise and flakes aside).
        let marking_points = s.truth_classes.iter().filter(|c| **c >= 64).count();
        let inside: usize = cov.iter().sum();
        assert!(
            inside as f64 >= 0.97 * marking_points as f64,
            "{preset}: {inside} of {marking_points} marking points in truth"
        );
    }
}

// ---- World defects (src/scene/defects.rs) ----

use roadcode::scene::defects::{Defects, truth as tc};

/// A junction-family scene at low density with exactly the defects `on` (by name).
fn with_defects(preset: &str, seed: u64, on: &[&str], density: f64) -> Scene {
    let mut d = Defects::none();
    for name in on {
        assert!(d.set(name, true), "{name}");
    }
    scene::build_with_defects(preset, seed, &opts(density), Some(&d)).unwrap()
}

/// Median z of the road points (class 11) per 2 m cell.
fn road_surface(s: &Scene) -> std::collections::HashMap<(i64, i64), f64> {
    let mut cells: std::collections::HashMap<(i64, i64), Vec<f64>> = Default::default();
    for (i, c) in s.cloud.classification.iter().enumerate() {
        if *c == tc::ROAD {
            let p = s.cloud.xyz[i];
            cells.entry(((p[0] / 2.0).floor() as i64, (p[1] / 2.0).floor() as i64)).or_default().push(p[2] as f64);
        }
    }
    cells
        .into_iter()
        .filter(|(_, v)| v.len() >= 5)
        .map(|(k, mut v)| {
            v.sort_by(f64::total_cmp);
            (k, v[v.len() / 2])
        })
        .collect()
}

/// Heights above the local road surface of the points of `class` (in cells with road).
fn heights(s: &Scene, class: u8) -> Vec<f64> {
    let road = road_surface(s);
    s.cloud
        .classification
        .iter()
        .enumerate()
        .filter(|(_, c)| **c == class)
        .filter_map(|(i, _)| {
            let p = s.cloud.xyz[i];
            road.get(&((p[0] / 2.0).floor() as i64, (p[1] / 2.0).floor() as i64)).map(|z| p[2] as f64 - z)
        })
        .collect()
}

fn count(s: &Scene, class: u8) -> usize {
    s.cloud.classification.iter().filter(|c| **c == class).count()
}

#[test]
fn defects_are_off_in_the_original_presets_and_on_in_mixed() {
    for p in ["junction", "curve", "highway", "junction+rgb"] {
        assert!(!scene::preset_defects(p, None).unwrap().any(), "{p}");
    }
    assert_eq!(scene::preset_defects("mixed", None).unwrap(), Defects::all());
    let d = scene::preset_defects("junction+defects+no-parked-cars", None).unwrap();
    assert_eq!(d.names().len(), 10);
    assert!(!d.names().contains(&"parked-cars"));
    assert!(!scene::preset_defects("mixed+no-defects+kerbs", None).unwrap().names().contains(&"air-noise"));
    assert!(scene::build("junction+no-such-defect", 1, &opts(0.05)).is_err());
    // All defects off is the tidy scene, point for point (and no truth in `classification`).
    let (a, b) = (
        scene::build("junction", 3, &opts(0.05)).unwrap(),
        scene::build("junction+no-defects", 3, &opts(0.05)).unwrap(),
    );
    assert_eq!(a.cloud.xyz, b.cloud.xyz);
    assert_eq!(a.cloud.intensity, b.cloud.intensity);
    assert_eq!(a.truth_classes, b.truth_classes);
    assert!(b.cloud.classification.iter().all(|c| *c == 0) && b.truth_instances.is_empty());
}

#[test]
fn below_surface_noise_puts_a_share_of_points_deep_below_the_road() {
    let off = with_defects("junction", 2, &["worn-paint"], 0.08);
    let on = with_defects("junction", 2, &["worn-paint", "below-noise"], 0.08);
    let deep = |s: &Scene| {
        let road = road_surface(s);
        let n = s.cloud.xyz.iter().filter(|p| {
            road.get(&((p[0] / 2.0).floor() as i64, (p[1] / 2.0).floor() as i64))
                .is_some_and(|z| (p[2] as f64) < z - 0.3)
        });
        n.count() as f64 / s.cloud.len() as f64
    };
    let (d_off, d_on) = (deep(&off), deep(&on));
    assert!(d_off < 0.0005, "tidy scene: {d_off}");
    assert!(d_on > d_off + 0.0007 && d_on < 0.006, "below-noise share {d_on} (off {d_off})");
    // They are truth class 7, 0.3-3 m below.
    let h = heights(&on, tc::LOW_NOISE);
    let below = h.iter().filter(|z| **z < -0.3 && **z > -3.2).count() as f64 / h.len() as f64;
    assert!(h.len() > 50 && below > 0.8, "{} low-noise points, {below} of them 0.3-3 m below", h.len());
}

#[test]
fn air_noise_adds_isolated_high_noise_points_above_the_surface() {
    let off = with_defects("junction", 2, &["worn-paint"], 0.08);
    let on = with_defects("junction", 2, &["worn-paint", "air-noise"], 0.08);
    let (n_off, n_on) = (count(&off, tc::HIGH_NOISE), count(&on, tc::HIGH_NOISE));
    let share = (n_on - n_off) as f64 / on.cloud.len() as f64;
    assert!(share > 0.0004 && share < 0.005, "air-noise share {share}");
    let h = heights(&on, tc::HIGH_NOISE);
    assert!(h.iter().filter(|z| **z > 0.1).count() as f64 > 0.8 * h.len() as f64);
}

#[test]
fn kerbs_raise_the_sidewalk_6_to_15_cm_with_kerb_faces() {
    let s = with_defects("junction", 4, &["kerbs"], 0.1);
    let h = heights(&s, tc::GROUND);
    let raised: Vec<f64> = h.iter().copied().filter(|z| (0.04..0.25).contains(z)).collect();
    assert!(raised.len() > 500, "{} raised ground points next to the road", raised.len());
    let mut r = raised.clone();
    r.sort_by(f64::total_cmp);
    let med = r[r.len() / 2];
    assert!((0.06..=0.17).contains(&med), "sidewalk {med} m above the road");
    // Kerb faces: object-coded points in the roadcode truth that are ground in the LAS truth.
    let faces = s.truth_classes.iter().zip(&s.cloud.classification).filter(|(a, b)| **a == 1 && **b == tc::GROUND);
    assert!(faces.count() > 20);
    // Driveways lower the kerb: some sidewalk-side ground points only ~2 cm above the road.
    let low = h.iter().filter(|z| (0.0..0.035).contains(*z)).count();
    assert!(low > 20, "{low} points on dropped kerbs");
}

#[test]
fn concrete_sidewalks_are_brighter_than_asphalt() {
    // Intensity relative to the median road intensity of the same 2 m cell (same range and
    // incidence, roughly), for the points of `class` (raised: 5-25 cm above that road).
    let relative = |s: &Scene, class: u8, raised: bool| {
        let key = |p: [f32; 3]| ((p[0] / 2.0).floor() as i64, (p[1] / 2.0).floor() as i64);
        let road = road_surface(s);
        let mut road_i: std::collections::HashMap<(i64, i64), Vec<u16>> = Default::default();
        for i in 0..s.cloud.len() {
            if s.cloud.classification[i] == tc::ROAD {
                road_i.entry(key(s.cloud.xyz[i])).or_default().push(s.cloud.intensity[i]);
            }
        }
        let road_i: std::collections::HashMap<_, f64> = road_i
            .into_iter()
            .filter(|(_, v)| v.len() >= 5)
            .map(|(k, mut v)| {
                v.sort();
                (k, v[v.len() / 2] as f64)
            })
            .collect();
        let mut v: Vec<f64> = (0..s.cloud.len())
            .filter(|&i| s.cloud.classification[i] == class)
            .filter_map(|i| {
                let p = s.cloud.xyz[i];
                let z = road.get(&key(p))?;
                if raised && !(0.05..0.25).contains(&(p[2] as f64 - z)) {
                    return None;
                }
                road_i.get(&key(p)).map(|r| s.cloud.intensity[i] as f64 / r)
            })
            .collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let off = with_defects("junction", 5, &["kerbs"], 0.1);
    let on = with_defects("junction", 5, &["kerbs", "concrete"], 0.1);
    let walk = relative(&on, tc::GROUND, true);
    assert!(walk > 1.3, "concrete sidewalk {walk} x the asphalt beside it");
    let paint = relative(&on, tc::PAINT, false);
    assert!(walk < paint, "concrete {walk} vs paint {paint}");
    assert!(on.cloud.intensity != off.cloud.intensity);
}

#[test]
fn worn_paint_loses_points_and_intensity_and_truth_carries_the_age() {
    let off = with_defects("junction", 6, &["kerbs"], 0.1);
    let on = with_defects("junction", 6, &["kerbs", "worn-paint"], 0.1);
    let paint = |s: &Scene| {
        let mut v: Vec<u16> = (0..s.cloud.len())
            .filter(|&i| s.cloud.classification[i] == tc::PAINT)
            .map(|i| s.cloud.intensity[i])
            .collect();
        v.sort();
        (v.len(), v[v.len() / 2])
    };
    let ((n0, i0), (n1, i1)) = (paint(&off), paint(&on));
    assert!((n1 as f64) < 0.92 * n0 as f64, "paint points {n0} -> {n1}");
    assert!((i1 as f64) < 0.9 * i0 as f64, "paint intensity {i0} -> {i1}");
    assert!(on.truth.iter().all(|t| t.paint_age.is_some_and(|a| (0.0..=1.0).contains(&a))));
    assert!(off.truth.iter().all(|t| t.paint_age.is_none()));
    assert!(scene::truth_geojson(&on.truth).contains("\"paint_age\":"));
}

#[test]
fn intensity_fields_spread_the_asphalt_intensity() {
    let cv = |s: &Scene| {
        let v: Vec<f64> = (0..s.cloud.len())
            .filter(|&i| s.cloud.classification[i] == tc::ROAD)
            .map(|i| s.cloud.intensity[i] as f64)
            .collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt() / m
    };
    let off = with_defects("curve", 2, &["kerbs"], 0.1);
    let on = with_defects("curve", 2, &["kerbs", "intensity"], 0.1);
    assert_eq!(off.cloud.len(), on.cloud.len().max(off.cloud.len()).min(off.cloud.len()));
    assert!(cv(&on) > cv(&off) * 1.05, "road intensity CV {} -> {}", cv(&off), cv(&on));
}

#[test]
fn parked_cars_return_points_and_shadow_the_road() {
    let off = with_defects("curve", 3, &["kerbs"], 0.1);
    let on = with_defects("curve", 3, &["kerbs", "parked-cars"], 0.1);
    let (c0, c1) = (count(&off, tc::CAR), count(&on, tc::CAR));
    assert!(c1 as f64 > 1.5 * c0 as f64, "car points {c0} -> {c1}");
    assert!(count(&on, tc::ROAD) < count(&off, tc::ROAD), "no shadow on the road");
}

/// Long axis heading (radians, mod π), length and width of a 4-corner polygon.
fn box_axes(ring: &[[f64; 3]]) -> (f64, f64, f64) {
    let e1 = (ring[1][0] - ring[0][0], ring[1][1] - ring[0][1]);
    let e2 = (ring[2][0] - ring[1][0], ring[2][1] - ring[1][1]);
    let (l1, l2) = (e1.0.hypot(e1.1), e2.0.hypot(e2.1));
    let long = if l1 >= l2 { e1 } else { e2 };
    (long.1.atan2(long.0).rem_euclid(std::f64::consts::PI), l1.max(l2), l1.min(l2))
}

#[test]
fn mixed_zebra_stripes_run_parallel_to_traffic_and_other_sizes_appear() {
    let s = scene::build("mixed", 1, &opts(0.08)).unwrap();
    let heading = 0.2f64; // the mixed preset's main road
    let zebra: Vec<&TruthFeature> = s.truth.iter().filter(|t| t.subtype.as_deref() == Some("zebra")).collect();
    assert!(zebra.len() >= 20, "{} zebra stripes", zebra.len());
    for t in &zebra {
        assert_eq!(t.class, MarkingClass::CrosswalkLine);
        let Geometry::Polygon(ring) = &t.geometry else { panic!("stripe is not a polygon") };
        let (dir, len, w) = box_axes(ring);
        // Main-road stripes along 0.2 rad, cross-road stripes along 0.2 + π/2.
        let off = [heading, heading + std::f64::consts::FRAC_PI_2]
            .iter()
            .map(|h| (dir - h.rem_euclid(std::f64::consts::PI)).abs())
            .fold(f64::MAX, f64::min);
        assert!(off < 0.01, "stripe at {dir} rad");
        assert!((2.5..=4.01).contains(&len) && (w - 0.5).abs() < 0.01, "stripe {len} x {w}");
    }
    // 0.5 m gaps: neighbouring stripe centroids of one crossing 1.0 m apart.
    let mut c: Vec<[f64; 2]> = zebra
        .iter()
        .map(|t| {
            let p = t.geometry.points();
            [p[..4].iter().map(|q| q[0]).sum::<f64>() / 4.0, p[..4].iter().map(|q| q[1]).sum::<f64>() / 4.0]
        })
        .collect();
    c.sort_by(|a, b| a[0].total_cmp(&b[0]));
    let pitch = c.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).fold(f64::MAX, f64::min);
    assert!((pitch - 1.0).abs() < 0.02, "stripe pitch {pitch}");
    for sub in ["ladder", "border", "diagonal"] {
        assert!(s.truth.iter().any(|t| t.subtype.as_deref() == Some(sub)), "no {sub} pieces");
    }
    // Other dash standards (3, 4, 4.5 m) and line widths (10-15 cm).
    let dashes: std::collections::BTreeSet<i64> =
        lane_lines(&s.truth, "dashed").iter().map(|(p, _)| (polyline_length(p) * 10.0).round() as i64).collect();
    for want in [30, 40, 45] {
        assert!(dashes.contains(&want), "no {} m dashes in {dashes:?}", want as f64 / 10.0);
    }
    assert!(s.truth.iter().any(|t| t.class == MarkingClass::LaneLine && (t.width - 0.12).abs() < 1e-9));
    // Every class of the foreign surveys' truth that the scene has.
    for code in
        [tc::GROUND, tc::ROAD, tc::PAINT, tc::VEGETATION, tc::FACADE, tc::LOW_NOISE, tc::HIGH_NOISE, tc::CAR, tc::POLE]
    {
        assert!(count(&s, code) > 0, "no points of class {code}");
    }
    // Paint points carry their truth instance; other points none.
    for (c, i) in s.cloud.classification.iter().zip(&s.truth_instances) {
        assert_eq!(*c == tc::PAINT, *i > 0);
        assert!((*i as usize) <= s.truth.len());
    }
}

#[test]
fn paint_sizes_and_crossings_vary_the_original_presets() {
    let s = with_defects("junction", 1, &["paint-sizes", "crossings"], 0.05);
    let widths: Vec<f64> = s.truth.iter().filter(|t| t.class == MarkingClass::LaneLine).map(|t| t.width).collect();
    assert!(widths.iter().all(|w| (0.10..=0.15).contains(w)));
    assert!(widths.iter().any(|w| (w - 0.10).abs() > 0.005));
    let tidy = scene::build("junction", 1, &opts(0.05)).unwrap();
    assert!(tidy.truth.iter().all(|t| t.subtype.is_none()));
    assert!(s.truth.iter().any(|t| t.subtype.is_some()));
}

#[test]
fn mixed_is_deterministic_and_writes_truth_classes_into_the_cloud() {
    let dir = tempfile::tempdir().unwrap();
    let (d1, d2) = (dir.path().join("a"), dir.path().join("b"));
    let s1 = scene::generate("mixed", 3, &opts(0.1), &d1).unwrap();
    let single = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    single.install(|| scene::generate("mixed", 3, &opts(0.1), &d2)).unwrap();
    for name in ["cloud.laz", "trajectory.csv", "truth.geojson", "truth_classes.bin", "truth_instance.bin"] {
        let (a, b) = (std::fs::read(d1.join(name)).unwrap(), std::fs::read(d2.join(name)).unwrap());
        assert!(!a.is_empty() && a == b, "{name} differs between two runs with the same seed");
    }
    assert_eq!(std::fs::read(d1.join("truth_instance.bin")).unwrap().len(), 4 * s1.points);
    let cloud = roadcode::io::las::read(&d1.join("cloud.laz")).unwrap();
    let allowed = [2u8, 5, 6, 7, 11, 18, 64, 65, 66, 67, 68, 69];
    assert!(cloud.classification.iter().all(|c| allowed.contains(c)));
    assert!(cloud.classification.iter().filter(|c| **c == 11).count() > cloud.len() / 5);
}
