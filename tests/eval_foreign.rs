//! `roadcode eval` on truth made by others (the foreign-MLS benchmark format: painted polygons
//! with `centerline`, `difficult`, a collection-level `eval_region`), known answers on tiny
//! hand-made files, and the per-point evaluation.
use roadcode::eval::{EvalOptions, EvalReport, evaluate_files};
use serde_json::{Value, json};

fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Value {
    json!({"type": "Polygon", "coordinates": [[[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]]})
}

fn feature(class: &str, geometry: Value, extra: Value) -> Value {
    let mut props = json!({"class": class, "style": "solid", "color": "white"});
    for (k, v) in extra.as_object().unwrap() {
        props[k] = v.clone();
    }
    json!({"type": "Feature", "properties": props, "geometry": geometry})
}

fn collection(features: Vec<Value>, region: Option<Value>) -> Value {
    let mut c = json!({"type": "FeatureCollection", "features": features});
    if let Some(r) = region {
        c["eval_region"] = r;
    }
    c
}

fn score(truth: &Value, pred: &Value, opts: &EvalOptions) -> EvalReport {
    let dir = tempfile::tempdir().unwrap();
    let (t, p) = (dir.path().join("truth.geojson"), dir.path().join("pred.geojson"));
    std::fs::write(&t, truth.to_string()).unwrap();
    std::fs::write(&p, pred.to_string()).unwrap();
    evaluate_files(&t, &p, opts).unwrap()
}

fn row<'a>(r: &'a EvalReport, class: &str) -> &'a roadcode::eval::ClassScore {
    r.classes.iter().find(|c| c.class == class).unwrap()
}

/// The whole test area, as the benchmark's `eval_region`.
fn big_region() -> Value {
    rect(900.0, 900.0, 1100.0, 1100.0)
}

#[test]
fn a_centroid_within_a_quarter_metre_matches_although_iou_is_below_0_3() {
    // Truth stop line 3 m × 0.30 m; the prediction is the same bar 0.25 m to the side: the
    // overlap is 0.05 m wide (IoU 0.15 / 1.65 = 0.09) but its centroid lies 0.10 m from the truth.
    let truth =
        collection(vec![feature("stop_line", rect(1000.0, 1000.0, 1003.0, 1000.3), json!({}))], Some(big_region()));
    let pred = collection(vec![feature("stop_line", rect(1000.0, 1000.25, 1003.0, 1000.55), json!({}))], None);
    let r = score(&truth, &pred, &EvalOptions::default());
    let s = row(&r, "stop_line");
    assert_eq!((s.tp, s.fp, s.fn_), (1, 0, 0), "{}", r.to_table());
    assert!(s.mean_iou.unwrap() < 0.3);
    assert_eq!(r.centroid_match_m, 0.25);
    assert_eq!(r.overall.f1, Some(1.0));
    // By IoU alone it is a miss and a false positive.
    let mut iou_only = EvalOptions::default();
    iou_only.set("centroid_match_m", "0").unwrap();
    let s = score(&truth, &pred, &iou_only);
    assert_eq!((row(&s, "stop_line").tp, row(&s, "stop_line").fp), (0, 1));
    // 0.55 m to the side: the centroid lies 0.40 m from the truth's edge: no match.
    let far = collection(vec![feature("stop_line", rect(1000.0, 1000.55, 1003.0, 1000.85), json!({}))], None);
    let s = score(&truth, &far, &EvalOptions::default());
    assert_eq!(row(&s, "stop_line").tp, 0);
}

#[test]
fn a_difficult_piece_is_dont_care() {
    let truth = collection(
        vec![
            feature("crosswalk_line", rect(1000.0, 1000.0, 1000.4, 1004.0), json!({"difficult": false})),
            feature("crosswalk_line", rect(1001.0, 1000.0, 1001.4, 1004.0), json!({"difficult": true})),
            feature("crosswalk_line", rect(1002.0, 1000.0, 1002.4, 1004.0), json!({"difficult": true})),
        ],
        Some(big_region()),
    );
    // One prediction on the scored bar, one on a difficult bar, none on the other difficult one.
    let pred = collection(
        vec![
            feature("crosswalk_line", rect(1000.0, 1000.0, 1000.4, 1004.0), json!({})),
            feature("crosswalk_line", rect(1001.02, 1000.1, 1001.42, 1004.1), json!({})),
        ],
        None,
    );
    let r = score(&truth, &pred, &EvalOptions::default());
    let s = row(&r, "crosswalk_line");
    // Without the don't-care: truth 3, TP 2, FN 1 — or, with the flag ignored, FP 1.
    assert_eq!((s.truth, s.pred, s.tp, s.fp, s.fn_), (1, 1, 1, 0, 0), "{}", r.to_table());
    assert_eq!(r.truth_difficult, 2);
}

#[test]
fn predictions_outside_the_eval_region_are_ignored() {
    let region = rect(990.0, 990.0, 1010.0, 1010.0);
    let truth = collection(vec![feature("arrow", rect(1000.0, 1000.0, 1000.6, 1005.0), json!({}))], Some(region));
    let pred = collection(
        vec![
            feature("arrow", rect(1000.0, 1000.0, 1000.6, 1005.0), json!({})),
            // Centroid outside (x 1011.3): ignored although it overlaps the region.
            feature("arrow", rect(1009.0, 1000.0, 1013.6, 1005.0), json!({})),
            // Centroid inside: a false positive.
            feature("arrow", rect(1005.0, 1000.0, 1005.6, 1005.0), json!({})),
        ],
        None,
    );
    let r = score(&truth, &pred, &EvalOptions::default());
    let s = row(&r, "arrow");
    assert_eq!((s.pred, s.tp, s.fp, s.fn_), (2, 1, 1, 0), "{}", r.to_table());
    assert!(r.eval_region);
}

/// A dash 3 m × 0.15 m along x at y = 1000.
fn dash(x0: f64, with_centerline: bool, extra: Value) -> Value {
    let mut props = json!({"style": "dashed"});
    if with_centerline {
        props["centerline"] = json!({"type": "LineString", "coordinates": [[x0, 1000.0], [x0 + 3.0, 1000.0]]});
    }
    for (k, v) in extra.as_object().unwrap() {
        props[k] = v.clone();
    }
    feature("lane_line", rect(x0, 999.925, x0 + 3.0, 1000.075), props)
}

fn line(coords: Vec<[f64; 2]>, style: &str) -> Value {
    json!({"type": "Feature", "properties": {"class": "lane_line", "style": style, "color": "white", "width": 0.15},
           "geometry": {"type": "LineString", "coordinates": coords}})
}

#[test]
fn lane_lines_as_polygons_with_or_without_centerline() {
    for with_centerline in [true, false] {
        let truth = collection(
            vec![dash(1000.0, with_centerline, json!({})), dash(1007.0, with_centerline, json!({}))],
            Some(big_region()),
        );
        // The first dash found 5 cm to the side, the second not at all, one false dash elsewhere.
        let pred = collection(
            vec![
                line(vec![[1000.0, 1000.05], [1003.0, 1000.05]], "dashed"),
                line(vec![[1020.0, 1000.0], [1023.0, 1000.0]], "dashed"),
            ],
            None,
        );
        let r = score(&truth, &pred, &EvalOptions::default());
        let s = row(&r, "lane_line");
        assert_eq!((s.truth, s.tp, s.fp, s.fn_), (2, 1, 1, 1), "{}", r.to_table());
        let l = &r.lanes;
        assert!((l.truth_length_m - 6.0).abs() < 1e-6, "{with_centerline}: {}", l.truth_length_m);
        assert!((l.coverage.unwrap() - 0.5).abs() < 1e-6);
        assert!((l.precision.unwrap() - 0.5).abs() < 1e-6);
        assert!((l.lateral_rmse_m.unwrap() - 0.05).abs() < 1e-6);
        assert!((l.style_accuracy.unwrap() - 1.0).abs() < 1e-9);
    }
}

#[test]
fn lane_samples_outside_the_eval_region_do_not_count() {
    // A 10 m solid run, the region covering its first 4 m; the prediction lies beyond, from 4.3 m.
    let run = feature(
        "lane_line",
        rect(1000.0, 999.925, 1010.0, 1000.075),
        json!({"centerline": {"type": "LineString", "coordinates": [[1000.0, 1000.0], [1010.0, 1000.0]]}}),
    );
    let truth = collection(vec![run], Some(rect(990.0, 990.0, 1004.0, 1010.0)));
    let pred = collection(vec![line(vec![[1004.3, 1000.0], [1010.0, 1000.0]], "solid")], None);
    let r = score(&truth, &pred, &EvalOptions::default());
    assert!((r.lanes.truth_length_m - 4.0).abs() < 1e-6, "{}", r.to_table());
    assert_eq!(r.lanes.covered_length_m, 0.0);
    assert_eq!(r.lanes.pred_length_m, 0.0);
}

#[test]
fn a_curved_piece_without_centerline_gets_a_medial_line() {
    // A quarter ring of radius 20 m, 0.15 m wide, as a polygon of 2 × 31 vertices.
    let (c, r0, r1) = ([1000.0, 1000.0], 19.925, 20.075);
    let arc = |r: f64, k: usize| {
        let a = std::f64::consts::FRAC_PI_2 * k as f64 / 30.0;
        [c[0] + r * a.cos(), c[1] + r * a.sin()]
    };
    let mut ring: Vec<[f64; 2]> = (0..=30).map(|k| arc(r1, k)).collect();
    ring.extend((0..=30).rev().map(|k| arc(r0, k)));
    ring.push(ring[0]);
    let truth = collection(
        vec![feature("lane_line", json!({"type": "Polygon", "coordinates": [ring]}), json!({}))],
        Some(rect(900.0, 900.0, 1100.0, 1100.0)),
    );
    let pred = collection(vec![line((0..=60).map(|k| arc_mid(c, k)).collect(), "solid")], None);
    let r = score(&truth, &pred, &EvalOptions::default());
    let quarter = std::f64::consts::FRAC_PI_2 * 20.0;
    assert!((r.lanes.truth_length_m - quarter).abs() < 0.3, "{}", r.to_table());
    assert!(r.lanes.coverage.unwrap() > 0.98, "{}", r.to_table());
    assert!(r.lanes.lateral_rmse_m.unwrap() < 0.02);
    assert_eq!(row(&r, "lane_line").tp, 1);
}

fn arc_mid(c: [f64; 2], k: usize) -> [f64; 2] {
    let a = std::f64::consts::FRAC_PI_2 * k as f64 / 60.0;
    [c[0] + 20.0 * a.cos(), c[1] + 20.0 * a.sin()]
}

#[test]
fn roadcode_truth_keeps_its_rules() {
    // Line truth without eval_region: no centroid rule, IoU of tolerance corridors as before.
    let truth = collection(vec![feature("stop_line", rect(1000.0, 1000.0, 1003.0, 1000.3), json!({}))], None);
    let pred = collection(vec![feature("stop_line", rect(1000.0, 1000.25, 1003.0, 1000.55), json!({}))], None);
    let r = score(&truth, &pred, &EvalOptions::default());
    assert_eq!(r.centroid_match_m, 0.0);
    assert_eq!(row(&r, "stop_line").tp, 0);
}

// ---------------------------------------------------------------------------------------------
// Per-point evaluation.

mod common;

use roadcode::classify::RuleEngine as _;
use roadcode::eval::points::{self, PointReport};
use roadcode::export::las::stage;
use roadcode::pipeline::{self, Profile, RulesIdentity, RunRequest};
use roadcode::rules::RuleSet;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

fn manifest() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn run_pipeline(cloud: &Path, trajectory: &Path, out: &Path, profile: &str, rules: &str) {
    let path = manifest().join(format!("rules/{rules}.rules"));
    let r = RuleSet::load(&path).unwrap();
    let id = RulesIdentity::of(&path, &r);
    assert!(r.class_count() > 0);
    let req = RunRequest::new(cloud, trajectory, out, Profile::load(&manifest().join(profile)).unwrap());
    pipeline::run(&req, &r, &id).unwrap();
}

/// `(class, gps_time bits, x, y, z in mm)` of every point, read with the las crate itself.
fn points_of(path: &Path) -> Vec<(u8, u64, [i64; 3])> {
    let mut reader = las::Reader::from_path(path).unwrap();
    reader
        .read_all()
        .unwrap()
        .points()
        .map(|p| {
            let p = p.unwrap();
            let mm = |v: f64| (v * 1000.0).round() as i64;
            (u8::from(p.classification), p.gps_time.unwrap_or(0.0).to_bits(), [mm(p.x), mm(p.y), mm(p.z)])
        })
        .collect()
}

/// Truth class → predicted class → points, matching points by exact GPS time and millimetre
/// position; also the stage code of each truth point's predicted twin.
fn independent_counts(truth: &Path, pred: &Path) -> (BTreeMap<u8, BTreeMap<u8, usize>>, Vec<(u8, u8)>) {
    let t = points_of(truth);
    let p = points_of(pred);
    let codes = std::fs::read(roadcode::export::las::stage_path(pred)).unwrap();
    assert_eq!(&codes[..8], b"RCSTAGE1");
    let codes = &codes[16..];
    assert_eq!(codes.len(), p.len());
    let mut by_key: HashMap<(u64, [i64; 3]), Vec<usize>> = HashMap::new();
    for (i, (_, time, xyz)) in p.iter().enumerate() {
        by_key.entry((*time, *xyz)).or_default().push(i);
    }
    let mut table: BTreeMap<u8, BTreeMap<u8, usize>> = BTreeMap::new();
    let mut stages = Vec::new();
    for (tc, time, xyz) in &t {
        let twin =
            by_key.get_mut(&(*time, *xyz)).and_then(|v| v.pop()).expect("every truth point is in the run's cloud");
        *table.entry(*tc).or_default().entry(p[twin].0).or_default() += 1;
        stages.push((*tc, codes[twin]));
    }
    (table, stages)
}

fn check_against_independent(report: &PointReport, truth: &Path, pred: &Path) {
    let (table, stages) = independent_counts(truth, pred);
    let n: usize = table.values().flat_map(|r| r.values()).sum();
    assert_eq!(report.matching.matched, n);
    assert_eq!(report.matching.truth_unmatched, 0);
    assert_eq!(report.rows.len(), table.len());
    for row in &report.rows {
        let want = &table[&row.truth_class];
        for ((code, _), got) in report.pred_classes.iter().zip(&row.pred) {
            assert_eq!(*got, want.get(code).copied().unwrap_or(0), "truth {} → pred {code}", row.truth_class);
        }
        assert_eq!(row.points, want.values().sum::<usize>());
    }
    // Paint survival: truth 67 points whose twin's stage code reaches each stage.
    let paint: Vec<u8> = stages.iter().filter(|(t, _)| *t == 67).map(|(_, s)| *s).collect();
    assert_eq!(report.truth_paint, paint.len());
    let survival = report.paint_stages.as_ref().expect("stage sidecar read");
    for (k, s) in survival.iter().enumerate() {
        let code = (k + 1) as u8;
        assert_eq!(s.stage, stage::NAMES[code as usize]);
        assert_eq!(s.survived, paint.iter().filter(|c| **c >= code).count(), "stage {}", s.stage);
    }
    assert!(survival.windows(2).all(|w| w[0].survived >= w[1].survived));
    // The stage codes agree with the classes: unclassified ⇔ no stage; marking class ⇔ classified piece.
    let p = points_of(pred);
    let codes = roadcode::export::las::read_stages(&roadcode::export::las::stage_path(pred)).unwrap();
    for ((c, _, _), s) in p.iter().zip(&codes) {
        // Class 1: unclassified (not ground, or beyond the corridor reach).
        assert_eq!(*c == 1, *s == stage::NONE, "class {c} with stage {s}");
        assert_eq!((64..=69).contains(c), *s == stage::CLASSIFY, "class {c} with stage {s}");
    }
}

#[test]
fn per_point_confusion_and_stage_survival_on_a_generated_scene() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene");
    let opts = roadcode::scene::SceneOptions { density_scale: 0.4, length_m: None };
    // With defects on, the scene writes every point's truth class into `classification`.
    roadcode::scene::generate("junction+defects", 5, &opts, &scene).unwrap();
    let out = dir.path().join("run");
    run_pipeline(&scene.join("cloud.laz"), &scene.join("trajectory.csv"), &out, "profiles/tw-default.toml", "tw-motc");
    let (truth, pred) = (scene.join("cloud.laz"), out.join("cloud.laz"));
    let report =
        points::evaluate_points(&truth, &pred, None, &points::default_pred_map(), &points::default_truth_map())
            .unwrap();
    assert!(report.truth_paint > 0, "{}", report.to_table());
    check_against_independent(&report, &truth, &pred);
    // The category table sums the class table.
    let paint = report.categories.iter().position(|c| c == "paint").unwrap();
    let found: usize = report
        .rows
        .iter()
        .filter(|r| r.truth_class == 67)
        .flat_map(|r| report.pred_classes.iter().zip(&r.pred))
        .filter(|((c, _), _)| (64..=69).contains(c))
        .map(|(_, n)| n)
        .sum();
    assert_eq!(report.category_confusion[paint][paint], found);
    // A second run writes the same sidecar (deterministic).
    let out2 = dir.path().join("run2");
    run_pipeline(&scene.join("cloud.laz"), &scene.join("trajectory.csv"), &out2, "profiles/tw-default.toml", "tw-motc");
    assert_eq!(std::fs::read(out.join("cloud.stage")).unwrap(), std::fs::read(out2.join("cloud.stage")).unwrap());
    assert!(report.to_json().contains("\"paint_stages\""));
}

#[test]
fn maps_parse_ranges_and_reject_nonsense() {
    let m = points::parse_map(&["2=ground,11=road".into(), "64..66=paint".into()]).unwrap();
    assert_eq!(m.len(), 5);
    assert_eq!(m[4], (66, "paint".to_string()));
    assert!(points::parse_map(&["300=x".into()]).is_err());
    assert!(points::parse_map(&["5..2=x".into()]).is_err());
    assert!(points::parse_map(&["ground".into()]).is_err());
}

#[test]
fn foreign_survey_features_and_points() {
    let Some(dir) = common::data::require("foreign-mls-karlsruhe/karlsruhe_tw_200") else { return };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    run_pipeline(&dir.join("cloud.laz"), &dir.join("trajectory.csv"), &out, "profiles/tw-default.toml", "tw-motc");
    // Features against the benchmark truth: it reads, and its figures are figures.
    let r = evaluate_files(&dir.join("truth.geojson"), &out.join("features.geojson"), &EvalOptions::default()).unwrap();
    assert!(r.eval_region && r.centroid_match_m == 0.25);
    assert_eq!(r.truth_difficult, 5);
    assert_eq!(row(&r, "lane_line").truth, 44);
    assert!(r.lanes.truth_length_m > 100.0);
    assert!(r.overall.f1.is_some_and(|f| (0.0..=1.0).contains(&f)));
    // Points: every truth point found in the run's cloud, counts as computed here.
    let (truth, pred) = (dir.join("cloud.laz"), out.join("cloud.laz"));
    let report =
        points::evaluate_points(&truth, &pred, None, &points::default_pred_map(), &points::default_truth_map())
            .unwrap();
    check_against_independent(&report, &truth, &pred);
    println!("{}\n{}", r.to_table(), report.to_table());
}
