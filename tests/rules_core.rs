//! Core behaviour of the rule compiler and evaluator: classification order, units, NaN,
//! arithmetic, include/extends, derive and confidence.
use roadcode::features::FeatureVector;
use roadcode::features::registry::idx;
use roadcode::rules::RuleSet;

fn fv(pairs: &[(usize, f64)]) -> FeatureVector {
    let mut f = FeatureVector::default();
    for (i, v) in pairs {
        f.values[*i] = *v;
    }
    f
}

const SMALL: &str = r#"
standard "T" title "Test" version "1" source "none"
const tol = 2 cm
class lane_line layer "lanes" {
  when width in 10 cm - tol .. 25 cm + tol and length / width > 10
  derive style = "dashed" when gap_mean > 2 m
  derive style = "solid" otherwise
  attr kind = "line"
}
class stop_line {
  when across > 2.5 m and along / across < 3 and angle_to_track in 60 deg .. 90°
}
class crosswalk_line priority 5 {
  when width in 0.30 m .. 0.60 m and aspect in 1 .. 20
}
"#;

#[test]
fn classify_order_units_and_priority() {
    let r = RuleSet::compile_str("small.rules", SMALL).unwrap();
    let names: Vec<&str> = r.classes().iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["crosswalk_line", "lane_line", "stop_line"], "priority 5 is tried first");
    assert_eq!(r.classes()[1].rule_id, "T/lane_line");
    assert_eq!(r.classes()[1].layer, "lanes");
    assert_eq!(r.classes()[2].layer, "stop_lines");
    let lane = fv(&[(idx::WIDTH, 0.11), (idx::LENGTH, 4.0)]);
    let d = r.classify(&lane).unwrap();
    assert_eq!(r.classes()[d.class].name, "lane_line");
    assert!(d.confidence > 0.5 && d.confidence < 1.0, "{}", d.confidence);
    // 0.265 m is inside 0.27 with the 2 cm tolerance; 0.28 is outside
    assert!(r.classify(&fv(&[(idx::WIDTH, 0.265), (idx::LENGTH, 4.0)])).is_some());
    assert!(r.classify(&fv(&[(idx::WIDTH, 0.28), (idx::LENGTH, 4.0)])).is_none());
    let stop = fv(&[(idx::ACROSS, 3.5), (idx::ALONG, 0.35), (idx::ANGLE_TO_TRACK, 85.0)]);
    assert_eq!(r.classes()[r.classify(&stop).unwrap().class].name, "stop_line");
}

#[test]
fn nan_never_matches_and_confidence_grows_with_margin() {
    let r = RuleSet::compile_str("small.rules", SMALL).unwrap();
    assert!(r.classify(&FeatureVector::default()).is_none());
    assert!(r.classify(&fv(&[(idx::WIDTH, 0.15)])).is_none(), "length unknown → ratio NaN → no match");
    let edge = r.classify(&fv(&[(idx::WIDTH, 0.09), (idx::LENGTH, 40.0)])).unwrap().confidence;
    let centre = r.classify(&fv(&[(idx::WIDTH, 0.175), (idx::LENGTH, 40.0)])).unwrap().confidence;
    assert!(centre > edge, "{centre} vs {edge}");
    assert!(centre > 0.9);
}

#[test]
fn calibrate_maps_rule_confidence_to_observed_precision() {
    let calibrated =
        SMALL.replace("  attr kind = \"line\"\n", "  attr kind = \"line\"\n  calibrate 0.5 -> 0.9, 0.9 -> 0.98\n");
    let (r, c) =
        (RuleSet::compile_str("small.rules", SMALL).unwrap(), RuleSet::compile_str("c.rules", &calibrated).unwrap());
    for width in [0.09, 0.12, 0.175] {
        let f = fv(&[(idx::WIDTH, width), (idx::LENGTH, 40.0)]);
        let (raw, cal) = (r.classify(&f).unwrap(), c.classify(&f).unwrap());
        assert_eq!(raw.class, cal.class, "calibration never changes the class");
        // Linear between the knots, the last knot's precision beyond it.
        let want = if raw.confidence >= 0.9 { 0.98 } else { 0.9 + 0.08 * (raw.confidence - 0.5) / 0.4 };
        assert!(
            (cal.confidence - want).abs() < 1e-9,
            "{width}: {} -> {} (want {want})",
            raw.confidence,
            cal.confidence
        );
    }
    // The classes without a clause keep the rules' own confidence.
    let stop = fv(&[(idx::ACROSS, 3.5), (idx::ALONG, 0.35), (idx::ANGLE_TO_TRACK, 85.0)]);
    assert_eq!(r.classify(&stop).unwrap().confidence, c.classify(&stop).unwrap().confidence);
}

#[test]
fn derive_uses_chain_features() {
    let r = RuleSet::compile_str("small.rules", SMALL).unwrap();
    let lane = r.class_index("lane_line").unwrap();
    let dashed = fv(&[(idx::GAP_MEAN, 6.0)]);
    assert_eq!(
        r.derive(lane, &dashed),
        vec![("kind".to_string(), "line".to_string()), ("style".to_string(), "dashed".to_string())]
    );
    assert_eq!(r.derive(lane, &FeatureVector::default())[1].1, "solid");
}

#[test]
fn source_hash_changes_with_source() {
    let a = RuleSet::compile_str("small.rules", SMALL).unwrap();
    let b = RuleSet::compile_str("small.rules", &SMALL.replace("2 cm", "3 cm")).unwrap();
    assert_ne!(a.source_hash(), b.source_hash());
    assert_eq!(a.source_hash(), RuleSet::compile_str("small.rules", SMALL).unwrap().source_hash());
}

#[test]
fn or_not_and_arithmetic() {
    let src = r#"standard "T"
class arrow { when (fill_ratio < 0.6 or not (aspect > 3)) and area - 1 m² > 0 m² }"#;
    let r = RuleSet::compile_str("x.rules", src).unwrap();
    assert!(r.classify(&fv(&[(idx::FILL, 0.4), (idx::ASPECT, 5.0), (idx::AREA, 2.0)])).is_some());
    assert!(r.classify(&fv(&[(idx::FILL, 0.9), (idx::ASPECT, 2.0), (idx::AREA, 2.0)])).is_some());
    assert!(r.classify(&fv(&[(idx::FILL, 0.9), (idx::ASPECT, 5.0), (idx::AREA, 2.0)])).is_none());
    assert!(r.classify(&fv(&[(idx::FILL, 0.4), (idx::ASPECT, 5.0), (idx::AREA, 0.5)])).is_none());
}

#[test]
fn extends_overrides_constants_and_classes() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("national.rules"),
        r#"standard "N" version "1"
const stop_min = 0.30 m
class stop_line { when width >= stop_min and across > 2.5 m }
class text { when fill_ratio < 0.5 }
"#,
    )
    .unwrap();
    std::fs::write(
        dir.path().join("region.rules"),
        r#"extends "national.rules"
standard "R" version "2"
const stop_min = 0.50 m
class text { when fill_ratio < 0.4 }
"#,
    )
    .unwrap();
    let n = RuleSet::load(&dir.path().join("national.rules")).unwrap();
    let r = RuleSet::load(&dir.path().join("region.rules")).unwrap();
    assert_eq!(r.standard().id, "R");
    let f = fv(&[(idx::WIDTH, 0.40), (idx::ACROSS, 3.0)]);
    assert!(n.classify(&f).is_some());
    assert!(r.classify(&f).is_none(), "regional constant applies to the national class");
    let names: Vec<&str> = r.classes().iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["stop_line", "text"], "override keeps the base order");
    assert!(r.classify(&fv(&[(idx::FILL, 0.45)])).is_none());
    assert_eq!(r.classes()[0].rule_id, "R/stop_line");
}

#[test]
fn open_and_closed_bounds_are_exact() {
    let src = r#"standard "T"
class lane_line { when width > 0.10 m and width < 0.30 m }
class crosswalk_line { when width >= 0.30 m and width <= 0.60 m and width != 0.45 m }"#;
    let r = RuleSet::compile_str("x.rules", src).unwrap();
    let at = |w: f64| r.classify(&fv(&[(idx::WIDTH, w)])).map(|d| r.classes()[d.class].name.clone());
    assert_eq!(at(0.10), None, "open lower bound");
    assert_eq!(
        at(0.30).as_deref(),
        Some("crosswalk_line"),
        "open upper bound of the lane, closed lower of the crosswalk"
    );
    assert_eq!(at(0.2999).as_deref(), Some("lane_line"));
    assert_eq!(at(0.60).as_deref(), Some("crosswalk_line"));
    assert_eq!(at(0.45), None, "!= excludes the point");
    assert_eq!(at(f64::NAN), None);
}
