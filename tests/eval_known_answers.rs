//! Known-answer tests of `roadcode::eval`: scores computed by hand for small synthetic sets.
use roadcode::eval::geometry::Footprint;
use roadcode::eval::{EvalFeature, EvalGeometry, EvalOptions, EvalReport, evaluate};

fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Vec<[f64; 2]> {
    vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
}

fn poly(id: &str, class: &str, ring: Vec<[f64; 2]>) -> EvalFeature {
    EvalFeature {
        id: id.into(),
        class: class.into(),
        style: None,
        color: None,
        width: None,
        geometry: EvalGeometry::Polygons(vec![vec![ring]]),
    }
}

fn line(id: &str, style: &str, color: &str, pts: Vec<[f64; 2]>) -> EvalFeature {
    EvalFeature {
        id: id.into(),
        class: "lane_line".into(),
        style: Some(style.into()),
        color: Some(color.into()),
        width: Some(0.15),
        geometry: EvalGeometry::Lines(vec![pts]),
    }
}

/// A 100 m stretch in projected coordinates (large offsets, as in TWD97): two solid edge lines,
/// one dashed line (4 m dash, 6 m gap), four stop-line bars, two arrows (L-shapes), five crosswalk bars.
fn scene() -> Vec<EvalFeature> {
    let (x0, y0) = (250_000.0, 2_650_000.0);
    let mut f = Vec::new();
    f.push(line("edge-r", "solid", "white", vec![[x0, y0], [x0 + 100.0, y0]]));
    f.push(line("edge-l", "solid", "yellow", vec![[x0, y0 + 7.0], [x0 + 100.0, y0 + 7.0]]));
    for k in 0..10 {
        let s = x0 + 10.0 * k as f64;
        f.push(line(&format!("dash-{k}"), "dashed", "white", vec![[s, y0 + 3.5], [s + 4.0, y0 + 3.5]]));
    }
    for k in 0..4 {
        let x = x0 + 20.0 + 20.0 * k as f64;
        f.push(poly(&format!("stop-{k}"), "stop_line", rect(x, y0 + 0.2, x + 0.4, y0 + 3.3)));
    }
    for k in 0..2 {
        let x = x0 + 30.0 + 40.0 * k as f64;
        let y = y0 + 1.0;
        f.push(poly(
            &format!("arrow-{k}"),
            "arrow",
            vec![[x, y], [x + 5.0, y], [x + 5.0, y + 0.6], [x + 0.6, y + 0.6], [x + 0.6, y + 1.5], [x, y + 1.5]],
        ));
    }
    for k in 0..5 {
        let y = y0 + 0.3 + 1.2 * k as f64;
        f.push(poly(&format!("cross-{k}"), "crosswalk_line", rect(x0 + 90.0, y, x0 + 93.0, y + 0.4)));
    }
    f
}

fn translate(f: &EvalFeature, dx: f64, dy: f64) -> EvalFeature {
    let mut g = f.clone();
    match &mut g.geometry {
        EvalGeometry::Lines(ls) => ls.iter_mut().flatten().for_each(|p| {
            p[0] += dx;
            p[1] += dy
        }),
        EvalGeometry::Polygons(ps) => ps.iter_mut().flatten().flatten().for_each(|p| {
            p[0] += dx;
            p[1] += dy
        }),
    }
    g
}

fn row<'a>(r: &'a EvalReport, class: &str) -> &'a roadcode::eval::ClassScore {
    r.classes.iter().find(|c| c.class == class).unwrap_or_else(|| panic!("no row {class}"))
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn identical_sets_score_perfectly() {
    let truth = scene();
    let r = evaluate(&truth, &truth, &EvalOptions::default());
    for class in ["lane_line", "stop_line", "crosswalk_line", "arrow"] {
        let c = row(&r, class);
        assert_eq!(c.f1, Some(1.0), "{class}: {c:?}");
        assert_eq!(c.fp + c.fn_, 0);
        let e = c.centroid_error.unwrap();
        assert!(e.max < 1e-6, "{class} centroid error {e:?}");
    }
    assert_eq!(row(&r, "lane_line").tp, 12);
    // Classes absent from both sets have no F1 at all.
    assert_eq!(row(&r, "text").f1, None);
    let l = &r.lanes;
    assert!(close(l.truth_length_m, 240.0, 1e-6), "{}", l.truth_length_m);
    assert_eq!(l.coverage, Some(1.0));
    assert!(l.lateral_rmse_m.unwrap() < 1e-9);
    assert_eq!(l.style_accuracy, Some(1.0));
    assert_eq!(l.color_accuracy, Some(1.0));
    assert_eq!(l.precision, Some(1.0));
    assert!(r.min_f1_failures(&["stop_line", "crosswalk_line", "arrow", "text"], 0.95).is_empty());
    assert!(r.lane_failures(0.95, 0.05, 0.95).is_empty());
}

#[test]
fn lateral_shift_of_three_centimetres_gives_that_rmse() {
    let truth = scene();
    let pred: Vec<EvalFeature> = truth.iter().map(|f| translate(f, 0.0, 0.03)).collect();
    let r = evaluate(&truth, &pred, &EvalOptions::default());
    let l = &r.lanes;
    assert_eq!(l.coverage, Some(1.0));
    assert!(close(l.lateral_rmse_m.unwrap(), 0.03, 1e-6), "{:?}", l.lateral_rmse_m);
    assert!(close(l.lateral_max_m.unwrap(), 0.03, 1e-6));
    // Every feature still matches, and each centroid is 3 cm off.
    for class in ["lane_line", "stop_line", "crosswalk_line", "arrow"] {
        let c = row(&r, class);
        assert_eq!(c.f1, Some(1.0), "{class}");
        let e = c.centroid_error.unwrap();
        assert!(close(e.mean, 0.03, 1e-6) && close(e.rmse, 0.03, 1e-6) && close(e.max, 0.03, 1e-6), "{class} {e:?}");
    }
    // A crosswalk bar 0.4 m wide shifted 0.03 m: IoU = 0.37/0.43.
    assert!(close(row(&r, "crosswalk_line").mean_iou.unwrap(), 0.37 / 0.43, 1e-9));
}

#[test]
fn shift_beyond_tolerance_uncovers_lines() {
    let truth = scene();
    let pred: Vec<EvalFeature> = truth.iter().map(|f| translate(f, 0.0, 0.25)).collect();
    let r = evaluate(&truth, &pred, &EvalOptions::default());
    assert_eq!(r.lanes.coverage, Some(0.0));
    assert_eq!(r.lanes.precision, Some(0.0));
    assert_eq!(r.lanes.lateral_rmse_m, None);
    assert!(!r.lane_failures(0.95, 0.05, 0.95).is_empty());
}

#[test]
fn a_missing_feature_is_one_false_negative() {
    let truth = scene();
    let pred: Vec<EvalFeature> = truth.iter().filter(|f| f.id != "stop-2").cloned().collect();
    let r = evaluate(&truth, &pred, &EvalOptions::default());
    let c = row(&r, "stop_line");
    assert_eq!((c.truth, c.pred, c.tp, c.fp, c.fn_), (4, 3, 3, 0, 1));
    assert_eq!(c.recall, Some(0.75));
    assert_eq!(c.precision, Some(1.0));
    // F1 = 2PR/(P+R) = 1.5/1.75
    assert!(close(c.f1.unwrap(), 1.5 / 1.75, 1e-12));
    let fails = r.min_f1_failures(&["stop_line"], 0.95);
    assert_eq!(fails.len(), 1);
    assert!(fails[0].contains("stop_line") && fails[0].contains("0.857"), "{fails:?}");
}

#[test]
fn matching_is_one_to_one() {
    let truth = vec![poly("t", "stop_line", rect(0.0, 0.0, 0.4, 3.0))];
    let pred =
        vec![poly("a", "stop_line", rect(0.0, 0.0, 0.4, 3.0)), poly("b", "stop_line", rect(0.02, 0.0, 0.42, 3.0))];
    let r = evaluate(&truth, &pred, &EvalOptions::default());
    let c = row(&r, "stop_line");
    assert_eq!((c.tp, c.fp, c.fn_), (1, 1, 0));
    // The better prediction (IoU 1) is the one matched.
    assert_eq!(c.mean_iou, Some(1.0));
    assert!(close(c.f1.unwrap(), 2.0 / 3.0, 1e-12));
    // Two truths, one prediction: 1 TP + 1 FN.
    let r2 = evaluate(&pred, &truth, &EvalOptions::default());
    let c2 = row(&r2, "stop_line");
    assert_eq!((c2.tp, c2.fp, c2.fn_), (1, 0, 1));
}

#[test]
fn a_prediction_of_another_class_does_not_match() {
    let truth = vec![poly("t", "stop_line", rect(0.0, 0.0, 0.4, 3.0))];
    let pred = vec![poly("p", "guiding_line", rect(0.0, 0.0, 0.4, 3.0))];
    let r = evaluate(&truth, &pred, &EvalOptions::default());
    assert_eq!(row(&r, "stop_line").fn_, 1);
    assert_eq!(row(&r, "guiding_line").fp, 1);
    assert_eq!(row(&r, "guiding_line").f1, Some(0.0));
}

#[test]
fn polygon_iou_of_rectangles_and_l_shapes() {
    let a = Footprint::polygon(&[rect(0.0, 0.0, 2.0, 1.0)]);
    let b = Footprint::polygon(&[rect(1.0, 0.5, 3.0, 1.5)]);
    // Overlap 1×0.5 = 0.5, union 2 + 2 − 0.5 = 3.5.
    assert!(close(a.iou(&b), 0.5 / 3.5, 0.01 * 0.5 / 3.5));
    // A rotated square (diamond) inside a square: area 2 of 4.
    let sq = Footprint::polygon(&[rect(0.0, 0.0, 2.0, 2.0)]);
    let diamond = Footprint::polygon(&[vec![[1.0, 0.0], [2.0, 1.0], [1.0, 2.0], [0.0, 1.0]]]);
    assert!(close(sq.iou(&diamond), 0.5, 0.005));
    // L-shape (3 m²) against an offset square: overlap counted by hand.
    let l = Footprint::polygon(&[vec![[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0.0, 2.0]]]);
    let s = Footprint::polygon(&[rect(0.5, 0.5, 2.5, 2.5)]);
    // Inside the L: [0.5,2]×[0.5,1] = 0.75 plus [0.5,1]×[1,2] = 0.5 → 1.25; union 3 + 4 − 1.25.
    assert!(close(l.intersection_area(&s), 1.25, 0.0125));
    assert!(close(l.iou(&s), 1.25 / 5.75, 0.01 * 1.25 / 5.75));
    // Two L-shapes, one mirrored: they share the corner square and the two arms' halves.
    let m = Footprint::polygon(&[vec![[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [1.0, 2.0], [1.0, 1.0], [0.0, 1.0]]]);
    // L ∩ M = bottom row [0,2]×[0,1] = 2; union 3 + 3 − 2 = 4.
    assert!(close(l.iou(&m), 0.5, 0.005));
}

#[test]
fn box_predictions_are_compared_with_the_truth_rectangle() {
    // A turn arrow as an L (area 3) and a perfect oriented box around it (area 4).
    let l = vec![[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0.0, 2.0]];
    let truth = vec![poly("t", "arrow", l)];
    let pred = vec![poly("p", "arrow", rect(0.0, 0.0, 2.0, 2.0))];
    let r = evaluate(&truth, &pred, &EvalOptions::default());
    assert_eq!(row(&r, "arrow").mean_iou, Some(1.0));
    let outline = EvalOptions { compare_boxes: false, ..EvalOptions::default() };
    let r = evaluate(&truth, &pred, &outline);
    assert!(close(row(&r, "arrow").mean_iou.unwrap(), 0.75, 1e-9));
    // Below the threshold, no match.
    let strict = EvalOptions { compare_boxes: false, match_iou: 0.8, ..EvalOptions::default() };
    assert_eq!(row(&evaluate(&truth, &pred, &strict), "arrow").tp, 0);
}

#[test]
fn style_and_colour_mismatches_are_counted_by_length() {
    let truth = scene();
    // The dashed line's dashes come out labelled solid, the yellow edge line white.
    let pred: Vec<EvalFeature> = truth
        .iter()
        .map(|f| {
            let mut g = f.clone();
            if g.id.starts_with("dash-") {
                g.style = Some("solid".into());
            }
            if g.id == "edge-l" {
                g.color = Some("white".into());
            }
            g
        })
        .collect();
    let r = evaluate(&truth, &pred, &EvalOptions::default());
    let l = &r.lanes;
    // 40 m of 240 m carry the wrong style, 100 m the wrong colour.
    assert!(close(l.style_accuracy.unwrap(), 200.0 / 240.0, 1e-9), "{:?}", l.style_accuracy);
    assert!(close(l.color_accuracy.unwrap(), 140.0 / 240.0, 1e-9), "{:?}", l.color_accuracy);
    let dashed = l.by_style.iter().find(|b| b.style == "dashed").unwrap();
    assert!(close(dashed.truth_length_m, 40.0, 1e-9) && dashed.style_correct_m == 0.0);
    assert!(!r.lane_failures(0.95, 0.05, 0.95).is_empty());
    // A prediction without colour is not compared on colour.
    let uncoloured: Vec<EvalFeature> = truth.iter().map(|f| EvalFeature { color: None, ..f.clone() }).collect();
    let r = evaluate(&truth, &uncoloured, &EvalOptions::default());
    assert_eq!(r.lanes.color_accuracy, None);
    assert_eq!(r.lanes.color_compared_m, 0.0);
}

#[test]
fn a_solid_run_may_span_several_truth_pieces() {
    let truth: Vec<EvalFeature> = (0..5)
        .map(|k| line(&format!("t{k}"), "solid", "white", vec![[20.0 * k as f64, 0.0], [20.0 * k as f64 + 20.0, 0.0]]))
        .collect();
    let pred = vec![line("run", "solid", "white", vec![[0.0, 0.05], [50.0, 0.05], [100.0, 0.05]])];
    let r = evaluate(&truth, &pred, &EvalOptions::default());
    assert!(close(r.lanes.coverage.unwrap(), 1.0, 1e-12));
    assert!(close(r.lanes.lateral_rmse_m.unwrap(), 0.05, 1e-9));
    assert_eq!(r.lanes.precision, Some(1.0));
    // Half the prediction off any truth line: 100 m plus the 0.2 m tolerance past the end.
    let long = vec![line("run", "solid", "white", vec![[0.0, 0.0], [200.0, 0.0]])];
    let r = evaluate(&truth, &long, &EvalOptions::default());
    assert!(close(r.lanes.precision.unwrap(), 100.2 / 200.0, 1e-9), "{:?}", r.lanes.precision);
}

#[test]
fn dash_gaps_of_a_map_boundary_can_be_bridged() {
    // A map draws a dashed boundary as one 100 m line; the survey finds 3 m dashes every 12 m.
    let truth = vec![line("b", "dashed", "white", vec![[0.0, 0.0], [100.0, 0.0]])];
    let pred: Vec<EvalFeature> = (0..9)
        .map(|k| line(&format!("d{k}"), "dashed", "white", vec![[12.0 * k as f64, 0.0], [12.0 * k as f64 + 3.0, 0.0]]))
        .collect();
    let raw = evaluate(&truth, &pred, &EvalOptions::default());
    // Each dash covers its 3 m plus 0.2 m (the tolerance) beyond each end, except before the
    // first, which starts with the line: 3.2 + 8 × 3.4 = 30.4 m of 100 m.
    let c = raw.lanes.coverage.unwrap();
    assert!(close(c, 0.304, 0.002), "{c}");
    let bridged = evaluate(&truth, &pred, &EvalOptions { dashed_gap_bridge_m: 10.0, ..EvalOptions::default() });
    // Gaps between the first and last dash close; the 0.8 m tail after the last one stays open.
    let c = bridged.lanes.coverage.unwrap();
    assert!(close(c, 0.992, 0.002), "{c}");
    // Bridged length is not measured: RMSE and style accuracy use real samples only.
    assert!(close(bridged.lanes.measured_length_m, raw.lanes.measured_length_m, 1e-9));
}

#[test]
fn region_limits_what_is_scored() {
    let truth = scene();
    let pred: Vec<EvalFeature> = truth.iter().filter(|f| f.class != "stop_line").cloned().collect();
    let (x0, y0) = (250_000.0, 2_650_000.0);
    // Only the first 35 m: stop line 0 (x0+20) is inside, the other three are out.
    let opts = EvalOptions { region: Some([x0 - 1.0, y0 - 1.0, x0 + 35.0, y0 + 8.0]), ..EvalOptions::default() };
    let r = evaluate(&truth, &pred, &opts);
    assert_eq!(row(&r, "stop_line").truth, 1);
    assert_eq!(row(&r, "stop_line").fn_, 1);
    // Lane length clipped sample by sample: 2 × 35 m solid + 4 dashes × 4 m.
    assert!(close(r.lanes.truth_length_m, 70.0 + 16.0, 0.11), "{}", r.lanes.truth_length_m);
}

#[test]
fn results_do_not_depend_on_input_order() {
    let truth = scene();
    let mut pred: Vec<EvalFeature> = truth.iter().map(|f| translate(f, 0.01, -0.02)).collect();
    let a = evaluate(&truth, &pred, &EvalOptions::default());
    pred.reverse();
    let b = evaluate(&truth, &pred, &EvalOptions::default());
    for (x, y) in a.classes.iter().zip(&b.classes) {
        assert_eq!((x.tp, x.fp, x.fn_), (y.tp, y.fp, y.fn_));
        assert!(close(x.mean_iou.unwrap_or(0.0), y.mean_iou.unwrap_or(0.0), 1e-12));
    }
    assert_eq!(a.to_table(), b.to_table());
    // Same input → byte-identical JSON.
    assert_eq!(
        a.to_json(),
        evaluate(&truth, &pred.iter().rev().cloned().collect::<Vec<_>>(), &EvalOptions::default()).to_json()
    );
}

#[test]
fn table_is_aligned_with_three_decimals() {
    let truth = scene();
    let pred: Vec<EvalFeature> = truth.iter().filter(|f| f.id != "stop-2").cloned().collect();
    let t = evaluate(&truth, &pred, &EvalOptions::default()).to_table();
    eprintln!("{t}");
    let lines: Vec<&str> = t.lines().collect();
    assert!(lines[0].starts_with("class") && lines[0].contains("F1") && lines[0].contains("c.rmse"));
    let stop = lines.iter().find(|l| l.starts_with("stop_line")).unwrap();
    assert!(stop.contains(" 0.750 ") && stop.contains(" 0.857 "), "{stop}");
    assert_eq!(stop.len(), lines[0].len(), "rows align with the header");
    assert!(t.contains("coverage 1.000"));
    assert!(t.contains("lateral RMSE 0.000 m"));
}
