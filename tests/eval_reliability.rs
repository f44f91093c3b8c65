//! The reliability table of `roadcode eval` (observed precision per confidence bin): which
//! predictions it scores (inside `eval_region`, not on don't-care truth), what counts as correct
//! (the class rows' one-to-one matching; lane-line pieces by length), the binning and the ECE,
//! and pooling several reports with `eval --pool`.
use roadcode::eval::reliability::Table;
use roadcode::eval::{EvalOptions, EvalReport, evaluate_files};
use serde_json::{Value, json};
use std::process::Command;

fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Value {
    json!({"type": "Polygon", "coordinates": [[[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]]})
}

fn line(x0: f64, x1: f64, y: f64) -> Value {
    json!({"type": "LineString", "coordinates": [[x0, y], [x1, y]]})
}

fn feature(class: &str, geometry: Value, props: Value) -> Value {
    let mut p = json!({"class": class});
    for (k, v) in props.as_object().unwrap() {
        p[k] = v.clone();
    }
    json!({"type": "Feature", "properties": p, "geometry": geometry})
}

/// A crossing bar 0.4 m × 4 m at x0 (truth and prediction alike).
fn bar(x0: f64, props: Value) -> Value {
    feature("crosswalk_line", rect(x0, 1000.0, x0 + 0.4, 1004.0), props)
}

/// A painted dash 3 m × 0.15 m along y = 1010 with its centre line, as benchmark truth gives it.
fn dash(x0: f64, difficult: bool) -> Value {
    feature(
        "lane_line",
        rect(x0, 1009.925, x0 + 3.0, 1010.075),
        json!({"style": "dashed", "color": "white", "difficult": difficult, "centerline": line(x0, x0 + 3.0, 1010.0)}),
    )
}

fn lane(x0: f64, x1: f64, y: f64, confidence: f64) -> Value {
    feature("lane_line", line(x0, x1, y), json!({"style": "dashed", "color": "white", "confidence": confidence}))
}

fn truth() -> Value {
    json!({
        "type": "FeatureCollection",
        "eval_region": rect(990.0, 990.0, 1100.0, 1050.0),
        "features": [
            bar(1000.0, json!({})),
            bar(1001.0, json!({})),
            bar(1002.0, json!({})),
            bar(1003.0, json!({})),
            bar(1004.0, json!({"difficult": true})),
            dash(1000.0, false),
            dash(1006.0, false),
            dash(1012.0, false),
            dash(1018.0, true),
            feature("arrow", rect(1020.0, 1000.0, 1020.6, 1005.0), json!({})),
        ]
    })
}

fn pred() -> Value {
    let c = |v: f64| json!({ "confidence": v });
    json!({
        "type": "FeatureCollection",
        "features": [
            // On scored bars: correct.
            bar(1000.0, c(0.95)),
            bar(1001.0, c(0.93)),
            bar(1002.0, c(0.55)),
            // Two on one bar: the exact one is matched, the other (centroid 0.05 m off, so a
            // candidate too) is a duplicate and a false positive.
            bar(1003.0, c(0.85)),
            bar(1003.05, c(0.82)),
            // On the difficult bar: don't-care, left out.
            bar(1004.0, c(0.91)),
            // On nothing: wrong.
            bar(1030.0, c(0.97)),
            // Centroid outside eval_region: left out.
            bar(1200.0, c(0.98)),
            // Lane lines by length: all of it on a dash (correct); 0.5 m beside a dash (wrong);
            // 1.2 m of 3 m within 0.2 m of a dash's centre line (wrong: below half);
            // on the difficult dash (left out).
            lane(1000.0, 1003.0, 1010.0, 0.75),
            lane(1006.0, 1009.0, 1010.5, 0.72),
            lane(1014.0, 1017.0, 1010.0, 0.66),
            lane(1018.0, 1021.0, 1010.0, 0.69),
            // An arrow on the truth arrow without a confidence, and a false one.
            feature("arrow", rect(1020.0, 1000.0, 1020.6, 1005.0), json!({})),
            feature("arrow", rect(1040.0, 1000.0, 1040.6, 1005.0), c(0.61)),
        ]
    })
}

fn score(truth: &Value, pred: &Value) -> EvalReport {
    let dir = tempfile::tempdir().unwrap();
    let (t, p) = (dir.path().join("truth.geojson"), dir.path().join("pred.geojson"));
    std::fs::write(&t, truth.to_string()).unwrap();
    std::fs::write(&p, pred.to_string()).unwrap();
    evaluate_files(&t, &p, &EvalOptions::default()).unwrap()
}

fn class<'a>(r: &'a EvalReport, name: &str) -> &'a Table {
    &r.reliability.classes.iter().find(|c| c.class == name).unwrap_or_else(|| panic!("no {name} table")).table
}

/// (bin index, count, correct) of every non-empty bin.
fn bins(t: &Table) -> Vec<(usize, usize, usize)> {
    t.bins.iter().map(|b| (b.index, b.count, b.correct)).collect()
}

#[test]
fn each_scored_prediction_lands_in_its_bin_with_the_matching_verdict() {
    let r = score(&truth(), &pred());
    let rel = &r.reliability;
    let table = r.to_table();
    // Crossing bars: the one on the difficult bar and the one outside the region are left out;
    // of two on one bar only one is right.
    assert_eq!(bins(class(&r, "crosswalk_line")), [(5, 1, 1), (8, 2, 1), (9, 3, 2)], "{table}");
    // Lane lines by length: the piece on the difficult dash is left out.
    assert_eq!(bins(class(&r, "lane_line")), [(6, 1, 0), (7, 2, 1)], "{table}");
    assert_eq!(bins(class(&r, "arrow")), [(6, 1, 0)], "{table}");
    assert_eq!(rel.without_confidence, 1);
    assert_eq!(bins(&rel.overall), [(5, 1, 1), (6, 2, 0), (7, 2, 1), (8, 2, 1), (9, 3, 2)], "{table}");

    // The same predictions as the class rows count, with the same verdicts.
    let row = |name: &str| r.classes.iter().find(|c| c.class == name).unwrap();
    let cw = row("crosswalk_line");
    assert_eq!((cw.tp, cw.fp), (4, 2), "{table}");
    assert_eq!((class(&r, "crosswalk_line").count, class(&r, "crosswalk_line").correct), (cw.tp + cw.fp, cw.tp));
    let ar = row("arrow");
    assert_eq!((ar.tp, ar.fp), (1, 1));

    // Means, gaps, ECE and the largest gap by hand.
    let b9 = &rel.overall.bins[4];
    assert!((b9.mean_confidence - (0.95 + 0.93 + 0.97) / 3.0).abs() < 1e-9);
    assert!((b9.gap - ((0.95 + 0.93 + 0.97) / 3.0 - 2.0 / 3.0)).abs() < 1e-9);
    let gaps = [
        (1.0, (1.0f64 - 0.55).abs()),
        (2.0, (0.0f64 - (0.66 + 0.61) / 2.0).abs()),
        (2.0, (0.5f64 - (0.75 + 0.72) / 2.0).abs()),
        (2.0, (0.5f64 - (0.85 + 0.82) / 2.0).abs()),
        (3.0, ((0.95 + 0.93 + 0.97) / 3.0 - 2.0f64 / 3.0).abs()),
    ];
    let ece = gaps.iter().map(|(n, g)| n * g).sum::<f64>() / 10.0;
    assert!((rel.overall.ece.unwrap() - ece).abs() < 1e-9, "{table}");
    assert_eq!(rel.overall.count, 10);
    // Every scored prediction is listed with its verdict (11: the arrow without confidence too).
    assert_eq!(rel.predictions.len(), 11);
    assert_eq!(rel.predictions.iter().filter(|v| v.correct).count(), 6);
    let wrong_confident: Vec<f64> =
        rel.predictions.iter().filter(|v| !v.correct).filter_map(|v| v.confidence).filter(|c| *c > 0.9).collect();
    assert_eq!(wrong_confident, [0.97]);
    assert_eq!(rel.overall.correct, 5);
    // Default min_count 10: no bin is large enough for the largest gap.
    assert_eq!(rel.overall.max_gap, None);
    let mut opts = EvalOptions::default();
    opts.set("reliability_min_count", "2").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (t, p) = (dir.path().join("t.geojson"), dir.path().join("p.geojson"));
    std::fs::write(&t, truth().to_string()).unwrap();
    std::fs::write(&p, pred().to_string()).unwrap();
    let r2 = evaluate_files(&t, &p, &opts).unwrap();
    // Bin 6 (two wrong at 0.635) has the largest gap of the bins with ≥ 2; bin 5 (gap 0.45) holds one.
    assert_eq!(r2.reliability.overall.max_gap_bin, Some(6));
    assert!((r2.reliability.overall.max_gap.unwrap() - 0.635).abs() < 1e-9);
    assert!(table.contains("reliability of `confidence`"), "{table}");
}

#[test]
fn own_truth_with_line_lanes_and_no_region_scores_every_prediction() {
    let truth = json!({"type": "FeatureCollection", "features": [
        feature("lane_line", line(0.0, 30.0, 0.0), json!({"style": "solid", "color": "white"})),
        feature("stop_line", rect(40.0, -2.0, 40.3, 2.0), json!({})),
    ]});
    let pred = json!({"type": "FeatureCollection", "features": [
        lane(0.0, 30.0, 0.05, 0.9),
        lane(0.0, 30.0, 3.5, 0.9),
        feature("stop_line", rect(40.0, -2.0, 40.3, 2.0), json!({"confidence": 0.3})),
    ]});
    let r = score(&truth, &pred);
    assert_eq!(bins(class(&r, "lane_line")), [(9, 2, 1)]);
    assert_eq!(bins(class(&r, "stop_line")), [(3, 1, 1)]);
    assert!(r.reliability.sources.is_empty());
}

#[test]
fn the_cli_prints_the_table_and_pools_json_reports() {
    let dir = tempfile::tempdir().unwrap();
    let (t, p) = (dir.path().join("truth.geojson"), dir.path().join("pred.geojson"));
    std::fs::write(&t, truth().to_string()).unwrap();
    std::fs::write(&p, pred().to_string()).unwrap();
    let bin = env!("CARGO_BIN_EXE_roadcode");
    let eval = |format: &str| {
        let out = Command::new(bin)
            .args(["eval", "--truth", t.to_str().unwrap(), "--pred", p.to_str().unwrap(), "--format", format])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap()
    };
    let text = eval("text");
    assert!(text.contains("reliability of `confidence`"), "{text}");
    assert!(text.contains("all classes: 10 predictions"), "{text}");
    let json_text = eval("json");
    let v: Value = serde_json::from_str(&json_text).unwrap();
    assert_eq!(v["reliability"]["overall"]["count"], 10);
    let a = dir.path().join("a.json");
    std::fs::write(&a, &json_text).unwrap();
    let out = Command::new(bin)
        .args(["eval", "--pool", a.to_str().unwrap(), a.to_str().unwrap(), "--format", "json"])
        .args(["--set", "reliability_min_count=4"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let pooled: Value = serde_json::from_slice(&out.stdout).unwrap();
    let o = &pooled["reliability"]["overall"];
    assert_eq!((o["count"].as_u64(), o["correct"].as_u64()), (Some(20), Some(10)));
    // Doubling every bin keeps the ECE; bins 6..9 now hold ≥ 4.
    assert!((o["ece"].as_f64().unwrap() - v["reliability"]["overall"]["ece"].as_f64().unwrap()).abs() < 1e-12);
    assert_eq!(o["max_gap_bin"], 6);
    assert_eq!(pooled["reliability"]["sources"].as_array().unwrap().len(), 2);
    // A file without a table is an error naming it.
    let out = Command::new(bin).args(["eval", "--pool", t.to_str().unwrap()]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("truth.geojson"));
}
