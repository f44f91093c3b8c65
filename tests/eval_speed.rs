//! Size and speed: a 1 km curved highway with about 2000 features evaluates quickly and
//! gives the scores its construction implies.
use roadcode::eval::{EvalFeature, EvalGeometry, EvalOptions, evaluate};
use std::time::Instant;

/// Centre of the carriageway: a 1 km arc of radius 2 km, in TWD97-like coordinates.
fn road(s: f64, offset: f64) -> [f64; 2] {
    let r = 2000.0;
    let a = s / r;
    let (x0, y0) = (300_000.0, 2_700_000.0);
    [x0 + (r - offset) * a.sin(), y0 + r - (r - offset) * a.cos()]
}

fn lane(id: String, style: &str, offset: f64, s0: f64, s1: f64) -> EvalFeature {
    let n = ((s1 - s0) / 1.0).ceil().max(1.0) as usize;
    let pts = (0..=n).map(|k| road(s0 + (s1 - s0) * k as f64 / n as f64, offset)).collect();
    EvalFeature {
        id,
        class: "lane_line".into(),
        style: Some(style.into()),
        color: Some(if style == "double" { "yellow" } else { "white" }.into()),
        width: Some(0.15),
        geometry: EvalGeometry::Lines(vec![pts]),
    }
}

fn bar(id: String, class: &str, s: f64, offset: f64, along: f64, across: f64) -> EvalFeature {
    let ring = vec![
        road(s, offset - across / 2.0),
        road(s + along, offset - across / 2.0),
        road(s + along, offset + across / 2.0),
        road(s, offset + across / 2.0),
    ];
    EvalFeature {
        id,
        class: class.into(),
        style: None,
        color: None,
        width: None,
        geometry: EvalGeometry::Polygons(vec![vec![ring]]),
    }
}

/// Truth, and a prediction with solid lines cut into 50 m runs, 2 cm lateral error everywhere.
fn highway(km: usize, lateral: f64, solid_piece: f64) -> Vec<EvalFeature> {
    let len = 1000.0 * km as f64;
    let mut f = Vec::new();
    let mut s = 0.0;
    while s < len - 1e-9 {
        let e = (s + solid_piece).min(len);
        f.push(lane(format!("edge-r-{s}"), "solid", -7.0 + lateral, s, e));
        f.push(lane(format!("edge-l-{s}"), "solid", 7.0 + lateral, s, e));
        f.push(lane(format!("dbl-a-{s}"), "double", 0.1 + lateral, s, e));
        f.push(lane(format!("dbl-b-{s}"), "double", -0.1 + lateral, s, e));
        s = e;
    }
    for k in 0..100 * km {
        let s = 10.0 * k as f64;
        for (j, off) in [-3.5, 3.5].iter().enumerate() {
            f.push(lane(format!("dash-{j}-{k}"), "dashed", off + lateral, s, s + 4.0));
        }
    }
    // Guiding chevrons, arrows and crosswalk bars: 1700 polygons.
    for k in 0..1700 * km {
        let s = 0.5 + k as f64 * (999.0 / 1700.0);
        let (class, along, across) = match k % 3 {
            0 => ("guiding_line", 0.3, 2.0),
            1 => ("arrow", 0.5, 0.5),
            _ => ("crosswalk_line", 0.4, 2.5),
        };
        let off = -5.25 + 10.5 * ((k % 2) as f64);
        f.push(bar(format!("p{k}"), class, s, off + lateral, along, across));
    }
    f
}

#[test]
fn one_kilometre_highway_is_fast_and_scored_as_built() {
    let truth = highway(1, 0.0, 1000.0);
    let pred = highway(1, 0.02, 50.0);
    assert!(truth.len() >= 1900, "{}", truth.len());
    let start = Instant::now();
    let r = evaluate(&truth, &pred, &EvalOptions::default());
    let secs = start.elapsed().as_secs_f64();
    eprintln!("evaluated {} truth / {} predicted features in {secs:.3} s", truth.len(), pred.len());
    // Generous: the test profile is not a release build and the machine is shared.
    assert!(secs < 10.0, "{secs} s");
    let l = &r.lanes;
    assert!((l.truth_length_m - 4800.0).abs() < 1.0, "{}", l.truth_length_m);
    assert!(l.coverage.unwrap() > 0.999, "{:?}", l.coverage);
    assert!((l.lateral_rmse_m.unwrap() - 0.02).abs() < 1e-3, "{:?}", l.lateral_rmse_m);
    assert!(l.style_accuracy.unwrap() > 0.999);
    for class in ["guiding_line", "arrow", "crosswalk_line"] {
        let c = r.classes.iter().find(|c| c.class == class).unwrap();
        assert_eq!(c.f1, Some(1.0), "{class}: {c:?}");
    }
    // Dashes match one to one; 1 km solid truths against 50 m runs do not reach the IoU.
    let lanes = r.classes.iter().find(|c| c.class == "lane_line").unwrap();
    assert!(lanes.tp >= 200, "{lanes:?}");
}

#[test]
fn ten_kilometres_scale_linearly() {
    let truth = highway(10, 0.0, 1000.0);
    let pred = highway(10, 0.02, 50.0);
    let start = Instant::now();
    let r = evaluate(&truth, &pred, &EvalOptions::default());
    let secs = start.elapsed().as_secs_f64();
    eprintln!("evaluated {} truth / {} predicted features in {secs:.3} s", truth.len(), pred.len());
    assert!(secs < 60.0, "{secs} s");
    assert!((r.lanes.truth_length_m - 48_000.0).abs() < 10.0, "{}", r.lanes.truth_length_m);
    assert!(r.lanes.coverage.unwrap() > 0.999);
    let arrows = r.classes.iter().find(|c| c.class == "arrow").unwrap();
    assert_eq!((arrows.truth, arrows.f1), (5667, Some(1.0)));
}
