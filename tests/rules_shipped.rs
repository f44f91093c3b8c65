//! The shipped rule files: they compile, `check` finds no errors and only warnings that a
//! `# check:` comment explains, they classify the regulation's shapes as the regulation says,
//! and the Italian file's path annotation reproduces seed 004's situations.
use roadcode::features::FeatureVector;
use roadcode::features::registry::idx;
use roadcode::rules::{Evidence, RuleSet, Severity, check, explain, render_doc};
use std::path::{Path, PathBuf};

fn path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("rules").join(name)
}

fn load(name: &str) -> RuleSet {
    RuleSet::load(&path(name)).unwrap_or_else(|e| match &e {
        roadcode::Error::Rules { rendered, .. } => panic!("{e}\n{rendered}"),
        _ => panic!("{e}"),
    })
}

fn fv(pairs: &[(usize, f64)]) -> FeatureVector {
    let mut f = FeatureVector::default();
    for (i, v) in pairs {
        f.values[*i] = *v;
    }
    f
}

/// A solid bar of `length` × `width` at `angle` to the track, with consistent derived features.
fn bar(length: f64, width: f64, angle_deg: f64) -> FeatureVector {
    let a = angle_deg.to_radians();
    fv(&[
        (idx::LENGTH, length),
        (idx::WIDTH, width),
        (idx::ASPECT, length / width),
        (idx::AREA, length * width),
        (idx::FILL, 0.95),
        (idx::ALONG, length * a.cos() + width * a.sin()),
        (idx::ACROSS, length * a.sin() + width * a.cos()),
        (idx::ANGLE_TO_TRACK, angle_deg),
        (idx::STRIPES, 1.0),
        (idx::CONTRAST, 4.0),
        // a solid bar standing alone: as wide all along, full centre, no neighbours in a row
        (idx::NARROW_FRACTION, 0.0),
        (idx::CORE_FILL, 1.0),
        (idx::LADDER_BARS, 1.0),
    ])
}

/// The same bar as one of `n` side by side (a ladder crossing's bars).
fn in_row(mut f: FeatureVector, n: f64) -> FeatureVector {
    f.values[idx::LADDER_BARS] = n;
    f
}

fn class_of(r: &RuleSet, f: &FeatureVector) -> Option<String> {
    r.classify(f).map(|d| r.classes()[d.class].name.clone())
}

#[test]
fn shipped_files_check_clean_and_every_warning_is_explained() {
    for name in ["tw-motc.rules", "it-cds.rules"] {
        let r = load(name);
        let report = check(&r);
        assert_eq!(report.errors(), 0, "{}", report.render());
        let text = std::fs::read_to_string(path(name)).unwrap();
        let explained: Vec<&str> = text.lines().filter(|l| l.trim_start().starts_with("# check:")).collect();
        for d in &report.diagnostics {
            assert_eq!(d.severity, Severity::Warning);
            // the warning names classes; one `# check:` comment must name the class it points at
            let class = r.sources().text(d.span).to_string();
            assert!(
                explained.iter().any(|l| l.contains(&class)),
                "{name}: warning not explained by a `# check:` comment naming `{class}`:\n{}",
                report.render()
            );
        }
    }
}

#[test]
fn tw_table1_lane_stop_guiding() {
    let r = load("tw-motc.rules");
    assert_eq!(r.standard().id, "TW-MOTC");
    // Art. 182 lane line 10 cm (measured 12 cm), 4 m dash
    assert_eq!(class_of(&r, &bar(4.0, 0.12, 2.0)).as_deref(), Some("lane_line"));
    // Art. 183 edge line 15 cm
    assert_eq!(class_of(&r, &bar(30.0, 0.17, 1.0)).as_deref(), Some("edge_line"));
    // Art. 170 stop line 35 cm across a 3.5 m lane, perpendicular
    assert_eq!(class_of(&r, &bar(3.5, 0.35, 88.0)).as_deref(), Some("stop_line"));
    // ... and on a skewed junction at 65°
    assert_eq!(class_of(&r, &bar(3.5, 0.35, 65.0)).as_deref(), Some("stop_line"));
    // Art. 189-1 merge dash 1 m x 0.30 m: Table 1 guiding line (L/W 3.3)
    assert_eq!(class_of(&r, &bar(1.0, 0.30, 0.0)).as_deref(), Some("guiding_line"));
    // A short thick dash, 1.2 m x 0.28 m (a 25 cm dash widened by scatter, L/W 4.3): too long for
    // Table 1's guiding line (L/W <= 4), within its lane-line width: a lane line ...
    assert_eq!(class_of(&r, &bar(1.2, 0.28, 1.0)).as_deref(), Some("lane_line"));
    // ... when it is a solid dash: with a hollow centre (a glyph's or an arrow's piece) it is none
    let mut hollow = bar(1.2, 0.28, 1.0);
    hollow.values[idx::CORE_FILL] = 0.6;
    assert_eq!(class_of(&r, &hollow), None);
    // Art. 165 double line merged into one cluster: 30 cm, two stripes
    let mut double = bar(12.0, 0.30, 0.0);
    double.values[idx::STRIPES] = 2.0;
    assert_eq!(class_of(&r, &double).as_deref(), Some("double_line"));
    // too wide for anything (2 m solid blob along the track)
    assert_eq!(class_of(&r, &bar(3.0, 2.0, 0.0)), None);
    // the stable rule id the pipeline publishes
    let i = r.class_index("edge_line").unwrap();
    assert_eq!(r.classes()[i].rule_id, "TW-MOTC/edge_line");
    assert_eq!(r.classes()[i].output, roadcode::model::MarkingClass::LaneLine);
}

#[test]
fn tw_crosswalk_follows_the_regulation_not_table1() {
    // Art. 185: junction crosswalk bar 0.40 m wide, 2-8 m long → L/W 5-20, outside Table 1's 1-5.
    let r = load("tw-motc.rules");
    for len in [2.0, 4.0, 6.0, 8.0] {
        let f = in_row(bar(len, 0.40, 3.0), 8.0);
        let aspect = len / 0.40;
        assert!((5.0..=20.0).contains(&aspect));
        assert_eq!(class_of(&r, &f).as_deref(), Some("crosswalk_line"), "{len} m bar (L/W {aspect})");
    }
    // and explain shows the aspect term passing with the regulation's bound
    let e = explain(&r, &in_row(bar(8.0, 0.40, 3.0), 8.0));
    assert_eq!(e.winner.as_deref(), Some("crosswalk_line"));
    let cw = e.classes.iter().find(|c| c.class == "crosswalk_line").unwrap();
    let aspect = cw.terms.iter().find(|t| t.quantity == "aspect").unwrap();
    assert!(aspect.pass && (aspect.value.unwrap() - 20.0).abs() < 1e-9);
}

#[test]
fn tw_crosswalk_is_a_row_of_bars_at_any_angle() {
    let r = load("tw-motc.rules");
    // A side road's ladder seen from the main road: bars across our track, in a row.
    assert_eq!(class_of(&r, &in_row(bar(3.0, 0.40, 89.0), 10.0)).as_deref(), Some("crosswalk_line"));
    // Two bars side by side are a ladder whose other bars are worn or unseen (a stop line stands
    // alone, Art. 170); a lone 3 m x 0.4 m bar along the track is nothing the standard draws.
    assert_eq!(class_of(&r, &in_row(bar(3.0, 0.40, 1.0), 2.0)).as_deref(), Some("crosswalk_line"));
    assert_eq!(class_of(&r, &bar(3.0, 0.40, 1.0)), None);
    assert_ne!(class_of(&r, &in_row(bar(3.0, 0.40, 89.0), 2.0)).as_deref(), Some("stop_line"));
    // A lone bar across the track is a stop line (Art. 170), one of a row is not.
    assert_eq!(class_of(&r, &bar(3.0, 0.40, 89.0)).as_deref(), Some("stop_line"));
    assert_ne!(class_of(&r, &in_row(bar(3.0, 0.40, 89.0), 3.0)).as_deref(), Some("stop_line"));
}

#[test]
fn tw_shape_tells_arrows_glyphs_and_dashes_apart() {
    let r = load("tw-motc.rules");
    // A turn arrow: 4.8 m x 2.0 m box (its head reaches sideways, L/W 2.4) with a thin shaft.
    let mut turn = bar(4.8, 2.0, 1.0);
    turn.values[idx::FILL] = 0.3;
    turn.values[idx::NARROW_FRACTION] = 0.8;
    turn.values[idx::CORE_FILL] = 0.4;
    assert_eq!(class_of(&r, &turn).as_deref(), Some("arrow"));
    // The same box with strokes everywhere across it (a glyph) is text.
    turn.values[idx::NARROW_FRACTION] = 0.2;
    assert_eq!(class_of(&r, &turn).as_deref(), Some("text"));
    // The glyph's box over asphalt no brighter than around it (a clump of the asphalt's bright
    // tail: footprint_z about 0) is no paint; worn paint a few standard errors above is.
    turn.values[idx::FOOTPRINT_Z] = -2.1;
    assert_eq!(class_of(&r, &turn), None);
    turn.values[idx::FOOTPRINT_Z] = 3.8;
    assert_eq!(class_of(&r, &turn).as_deref(), Some("text"));
    // A digit 0 sampled coarsely: fills its box like a dash, but its centre is empty.
    let mut zero = bar(2.1, 0.93, 1.0);
    zero.values[idx::FILL] = 0.72;
    zero.values[idx::CORE_FILL] = 0.1;
    assert_eq!(class_of(&r, &zero).as_deref(), Some("text"));
    zero.values[idx::CORE_FILL] = 1.0; // a solid 2 m x 0.93 m block: a guiding mark (Table 1)
    assert_eq!(class_of(&r, &zero).as_deref(), Some("guiding_line"));
    // A digit 1: a stroke with a foot, 2.1 m x 0.5 m, not a bar.
    let mut one = bar(2.1, 0.5, 1.0);
    one.values[idx::NARROW_FRACTION] = 0.7;
    assert_eq!(class_of(&r, &one).as_deref(), Some("text"));
}

#[test]
fn tw_derive_style_and_colour() {
    let r = load("tw-motc.rules");
    let lane = r.class_index("lane_line").unwrap();
    let mut f = bar(4.0, 0.12, 0.0);
    f.values[idx::CHAIN_LENGTH] = 100.0;
    f.values[idx::CHAIN_PIECES] = 10.0;
    f.values[idx::PAINTED_FRACTION] = 0.4; // Art. 182 4 m / 6 m
    f.values[idx::GAP_CV] = 0.05; // a regular module
    f.values[idx::DASH_MEAN] = 4.0;
    f.values[idx::PAINT_CONTRAST] = 1.0; // as bright as the band's paint: white
    let attrs = r.derive(lane, &f);
    assert!(attrs.contains(&("style".into(), "dashed".into())), "{attrs:?}");
    assert!(attrs.contains(&("color".into(), "white".into())));
    // Half painted, but with irregular gaps (parked cars hiding a solid line): stays solid.
    f.values[idx::PAINTED_FRACTION] = 0.5;
    f.values[idx::GAP_CV] = 1.2;
    f.values[idx::DASH_MEAN] = 9.0;
    assert!(r.derive(lane, &f).contains(&("style".into(), "solid".into())), "occluded solid line");
    f.values[idx::PAINTED_FRACTION] = 0.98;
    f.values[idx::PAINT_CONTRAST] = 0.7; // clearly below the band's (white) paint: yellow
    let attrs = r.derive(lane, &f);
    assert!(attrs.contains(&("style".into(), "solid".into())), "{attrs:?}");
    assert!(attrs.contains(&("color".into(), "yellow".into())));
    f.values[idx::PARALLEL_GAP] = 0.10; // Art. 165 double
    assert!(r.derive(lane, &f).contains(&("style".into(), "double".into())));
    // unknown paint level: colour is left out, not guessed
    f.values[idx::PAINT_CONTRAST] = f64::NAN;
    assert!(!r.derive(lane, &f).iter().any(|(k, _)| k == "color"));
}

#[test]
fn it_markings() {
    let r = load("it-cds.rules");
    // Art. 144: stop line >= 50 cm across the lane
    assert_eq!(class_of(&r, &bar(3.5, 0.52, 89.0)).as_deref(), Some("stop_line"));
    // a 35 cm bar across the lane is too narrow for an Italian stop line
    assert_eq!(class_of(&r, &bar(3.5, 0.35, 89.0)), None);
    // Art. 145: crosswalk stripe 50 cm x 4 m along the track
    assert_eq!(class_of(&r, &bar(4.0, 0.50, 2.0)).as_deref(), Some("crosswalk_line"));
    // Art. 138: 15 cm lane line; Art. 141: 25 cm edge line
    assert_eq!(class_of(&r, &bar(4.5, 0.17, 1.0)).as_deref(), Some("lane_line"));
    assert_eq!(class_of(&r, &bar(40.0, 0.26, 1.0)).as_deref(), Some("edge_line"));
    // Art. 144 c.4 give-way triangle 50 cm base, 65 cm high: half-filled box
    let mut tooth = bar(0.65, 0.50, 90.0);
    tooth.values[idx::FILL] = 0.5;
    assert_eq!(class_of(&r, &tooth).as_deref(), Some("give_way_tooth"));
}

fn it_nodes(items: &[Evidence]) -> roadcode::rules::Annotation {
    load("it-cds.rules").annotation().annotate(items)
}

#[test]
fn annotate_stop_line_with_stop_sign() {
    let a = it_nodes(&[
        Evidence::new("stop_sign", 99.0).at_lateral(-3.0),
        Evidence::new("stop_line", 100.0),
        Evidence::new("stop_text", 98.0),
    ]);
    assert_eq!(a.nodes.len(), 1, "{a:?}");
    let n = &a.nodes[0];
    assert_eq!(n.node_type, "stop_at_junction");
    assert_eq!(n.group.as_deref(), Some("stop"));
    assert!((n.s - 98.0).abs() < 1e-9, "stop line at 100 m, placed -2.0 m");
    assert_eq!(n.anchor, 1);
    assert_eq!(n.evidence, vec![1, 0, 2]);
    assert!(n.confidence > 0.8 && n.confidence < 1.0);
    assert!(a.unused.is_empty());
}

#[test]
fn annotate_stop_line_with_traffic_light_ahead() {
    let a = it_nodes(&[Evidence::new("stop_line", 100.0), Evidence::new("traffic_light", 112.0)]);
    assert_eq!(a.nodes.len(), 1);
    assert_eq!(a.nodes[0].node_type, "stop_at_traffic_light");
    assert!((a.nodes[0].s - 94.0).abs() < 1e-9);
    assert_eq!(a.nodes[0].evidence, vec![0, 1]);
    // the light far away (200 m on) does not refine this stop line
    let a = it_nodes(&[Evidence::new("stop_line", 100.0), Evidence::new("traffic_light", 300.0)]);
    assert_eq!(a.nodes[0].node_type, "stop_at_junction");
    assert_eq!(a.unused, vec![1]);
}

#[test]
fn annotate_crosswalk_alone() {
    let a = it_nodes(&[Evidence::new("crosswalk", 50.0)]);
    assert_eq!(a.nodes.len(), 1);
    assert_eq!(a.nodes[0].node_type, "yield_at_crosswalk");
    assert!((a.nodes[0].s - 39.5).abs() < 1e-9);
    assert!((a.nodes[0].confidence - 0.8).abs() < 1e-9, "marking tier, no support");
    assert_eq!(a.nodes[0].group, None);
}

#[test]
fn annotate_give_way_line_at_roundabout() {
    let a = it_nodes(&[
        Evidence::new("give_way_line", 200.0),
        Evidence::new("roundabout_sign", 199.0),
        Evidence::new("give_way_sign", 198.5),
    ]);
    assert_eq!(a.nodes.len(), 1, "{a:?}");
    assert_eq!(a.nodes[0].node_type, "yield_at_roundabout");
    assert_eq!(a.nodes[0].group.as_deref(), Some("yield"));
    assert!((a.nodes[0].s - 196.5).abs() < 1e-9);
    assert_eq!(a.nodes[0].evidence, vec![0, 1, 2]);
    // without the roundabout sign it is a plain junction
    let a = it_nodes(&[Evidence::new("give_way_line", 200.0), Evidence::new("give_way_sign", 198.5)]);
    assert_eq!(a.nodes[0].node_type, "yield_at_junction");
}

#[test]
fn annotate_advance_stop_sign_150m() {
    // "STOP 150 m" (Art. 108, panel II.1) at 0 m, the real STOP sign at 151 m, no marking
    let a = it_nodes(&[Evidence::new("stop_sign", 0.0).with_panel(150.0), Evidence::new("stop_sign", 151.0)]);
    assert_eq!(a.nodes.len(), 1, "the advance sign must not make a node of its own: {a:?}");
    let n = &a.nodes[0];
    assert_eq!(n.node_type, "stop_at_junction");
    assert_eq!(n.anchor, 1);
    assert_eq!(n.evidence, vec![1, 0]);
    assert!((n.s - 149.0).abs() < 1e-9);
    // an advance sign whose target was never seen is reported unused
    let a = it_nodes(&[Evidence::new("stop_sign", 0.0).with_panel(150.0)]);
    assert!(a.nodes.is_empty());
    assert_eq!(a.unused, vec![0]);
}

#[test]
fn annotate_sign_without_marking_and_iteration() {
    // a give-way sign alone anchors at the sign tier (lower confidence than a marking)
    let a = it_nodes(&[Evidence::new("give_way_sign", 80.0)]);
    assert_eq!(a.nodes.len(), 1);
    assert_eq!(a.nodes[0].node_type, "yield_at_junction");
    assert!((a.nodes[0].confidence - 0.6).abs() < 1e-9);
    // two junctions along the path: each gets its node, evidence is consumed once
    let a = it_nodes(&[
        Evidence::new("stop_line", 100.0),
        Evidence::new("stop_sign", 101.0),
        Evidence::new("give_way_line", 400.0),
        Evidence::new("give_way_sign", 399.0),
        Evidence::new("unknown_thing", 10.0),
    ]);
    let types: Vec<&str> = a.nodes.iter().map(|n| n.node_type.as_str()).collect();
    assert_eq!(types, ["stop_at_junction", "yield_at_junction"]);
    assert_eq!(a.unused, vec![4]);
}

#[test]
fn doc_lists_classes_thresholds_and_sources() {
    let r = load("tw-motc.rules");
    let d = render_doc(&r);
    assert!(d.starts_with("# TW-MOTC"));
    assert!(d.contains("### `crosswalk_line`"));
    assert!(d.contains("Art. 185"));
    assert!(d.contains("`width` 0.25 m … 0.45 m"), "stop line width with tolerance:\n{d}");
    // How each class's confidence is made, as the file states it (steepness, support, knots).
    assert!(
        d.contains("- Confidence: steepness 4, support 20 points")
            && d.contains("calibrated to observed precision: 0.091 → 0.955"),
        "confidence clauses:\n{d}"
    );
    let it = render_doc(&load("it-cds.rules"));
    assert!(it.contains("| `stop_at_traffic_light` | stop_line | -6 m | -7 .. 5 m | stop |"), "{it}");
}

/// The colour a shipped file derives for a lane line with these colour and intensity features.
fn lane_colour(r: &RuleSet, class: &str, colour: &[(usize, f64)]) -> Option<String> {
    let mut f = bar(4.0, 0.12, 0.0);
    for (i, v) in colour {
        f.values[*i] = *v;
    }
    let k = r.class_index(class).unwrap();
    r.derive(k, &f).into_iter().find(|(a, _)| a == "color").map(|(_, v)| v)
}

#[test]
fn colour_from_rgb_when_present_else_intensity() {
    use idx::{CONTRAST, HUE, PAINT_CONTRAST, RGB_PRESENT, SATURATION};
    for (file, class, bright, dim) in [
        ("tw-motc.rules", "lane_line", (PAINT_CONTRAST, 1.0), (PAINT_CONTRAST, 0.7)),
        ("tw-motc.rules", "double_line", (PAINT_CONTRAST, 1.0), (PAINT_CONTRAST, 0.7)),
        ("it-cds.rules", "double_line", (CONTRAST, 4.0), (CONTRAST, 1.5)),
    ] {
        let r = load(file);
        let c = |v: &[(usize, f64)]| lane_colour(&r, class, v);
        // RGB wins over intensity: yellow paint as bright as white, white paint as dim as yellow.
        let yellow = [(RGB_PRESENT, 1.0), (HUE, 48.0), (SATURATION, 0.55)];
        let white = [(RGB_PRESENT, 1.0), (HUE, 40.0), (SATURATION, 0.06)];
        assert_eq!(c(&[&yellow[..], &[bright]].concat()).as_deref(), Some("yellow"), "{file} {class}");
        assert_eq!(c(&[&white[..], &[dim]].concat()).as_deref(), Some("white"), "{file} {class}");
        // A saturated colour outside the yellow band (red) gets no colour, not the intensity guess.
        assert_eq!(c(&[(RGB_PRESENT, 1.0), (HUE, 5.0), (SATURATION, 0.6), dim]), None, "{file} {class}");
        // No colour in the cloud (rgb_present 0, colour unknown) or an old run without the feature:
        // the intensity fallback decides.
        for present in [0.0, f64::NAN] {
            assert_eq!(c(&[(RGB_PRESENT, present), dim]).as_deref(), Some("yellow"), "{file} {class}");
            assert_eq!(c(&[(RGB_PRESENT, present), bright]).as_deref(), Some("white"), "{file} {class}");
        }
        // Too few coloured points: fallback too.
        assert_eq!(c(&[(RGB_PRESENT, 0.2), (HUE, 48.0), (SATURATION, 0.55), bright]).as_deref(), Some("white"));
    }
}

#[test]
fn explain_shows_the_colour_derivation() {
    let r = load("tw-motc.rules");
    let f = FeatureVector::parse_assignments(
        "width=0.11,angle_to_track=2,aspect=40,fill_ratio=0.9,stripes=1,length=4,rgb_present=1,hue=50,saturation=0.4,paint_contrast=1",
    )
    .unwrap();
    let e = explain(&r, &f);
    assert_eq!(e.winner.as_deref(), Some("lane_line"));
    let lane = e.classes.iter().find(|c| c.class == "lane_line").unwrap();
    let colour = lane.derives.iter().find(|d| d.attr == "color").unwrap();
    assert_eq!(colour.value.as_deref(), Some("yellow"));
    assert!(colour.rules[0].holds && colour.rules[0].terms.iter().any(|t| t.quantity == "hue" && t.pass));
    let text = e.render(&r);
    assert!(
        text.contains("derive color = \"yellow\"") && text.contains("hue in yellow_hue_min .. yellow_hue_max"),
        "{text}"
    );
    // Classes that do not match carry no derive explanation.
    assert!(e.classes.iter().filter(|c| !c.matched).all(|c| c.derives.is_empty()));
}

#[test]
fn side_road_lane_lines_across_the_track() {
    // A side road's 4 m dash at the junction mouth, 76° to our track: its width measured along
    // the track reads 19 cm with a bled return (trimmed 11 cm), its box half filled by scan lines.
    for (name, trimmed) in [("tw-motc.rules", 0.11), ("it-cds.rules", 0.13)] {
        let r = load(name);
        let mut dash = bar(3.9, 0.19, 76.0);
        dash.values[idx::TRIMMED_WIDTH] = trimmed;
        dash.values[idx::FILL] = 0.55;
        dash.values[idx::LINE_SPACING] = 0.08;
        assert_eq!(class_of(&r, &dash).as_deref(), Some("lane_line"), "{name}");
        // A 2 m-wide glyph box or a 45 cm bar across the track is no lane line.
        let mut wide = dash.clone();
        wide.values[idx::TRIMMED_WIDTH] = 0.4;
        assert_ne!(class_of(&r, &wide).as_deref(), Some("lane_line"), "{name}");
        // Nor is a bar in a row (a crossing's bar, Art. 185 / Art. 145).
        assert_ne!(class_of(&r, &in_row(dash.clone(), 3.0)).as_deref(), Some("lane_line"), "{name}");
        // Alone in its chain and shorter than a dash module: dashed.
        let lane = r.class_index("lane_line").unwrap();
        dash.values[idx::CHAIN_PIECES] = 1.0;
        dash.values[idx::CHAIN_LENGTH] = 1.7;
        dash.values[idx::PAINTED_FRACTION] = 1.0;
        assert!(r.derive(lane, &dash).contains(&("style".into(), "dashed".into())), "{name}");
    }
}

/// A Chinese glyph is one marking made of strokes, which TW-MOTC's `text` class groups; the
/// Italian file's letters are markings each (scored per letter), so it-cds groups only the pieces
/// of one worn letter, never two letters. Both group the fragments of a worn crossing stripe,
/// along it and never across to the next one.
#[test]
fn tw_text_groups_its_strokes_and_it_cds_groups_one_letters_pieces() {
    let tw = load("tw-motc.rules");
    let text = tw.class_index("text").unwrap();
    let g = tw.group(text).expect("tw-motc text groups");
    // the truth glyphs of karlsruhe_tw are 2.5 m x 1.5 m; strokes stand 0.1-0.3 m apart
    assert!(g.max_length >= 2.5 && g.max_width >= 1.5 && g.within >= 0.3, "{g:?}");
    // two glyphs in neighbouring lanes (~3 m apart) and two one after the other stay apart
    assert!(g.within < 1.0 && g.max_length < 5.0, "{g:?}");
    let stripes = |r: &RuleSet| r.class_index("crosswalk_line").unwrap();
    for (i, c) in tw.classes().iter().enumerate() {
        assert!(i == text || i == stripes(&tw) || tw.group(i).is_none(), "{} groups", c.name);
    }
    let it = load("it-cds.rules");
    let letter = it.class_index("text").unwrap();
    for (i, c) in it.classes().iter().enumerate() {
        assert!(i == letter || i == stripes(&it) || it.group(i).is_none(), "{} groups", c.name);
    }
    // karlsruhe_it's letters are 1.6 m x 0.5 m, side by side 14 cm apart: a worn S came back in
    // two halves 0.9 m and 0.8 m long that touch; two letters side by side (1.14 m wide) or one
    // after the other (3.2 m long) stay apart.
    let g = it.group(letter).expect("it-cds text groups a letter's pieces");
    assert!(g.within >= 0.1 && g.max_length >= 1.8 && g.max_width >= 0.6, "{g:?}");
    assert!(g.max_width < 1.14 && g.max_length < 3.2, "{g:?}");
    // A worn stripe's pieces stand up to one stripe period (50 cm stripe + 50 cm gap) apart.
    assert!(it.group(stripes(&it)).is_some_and(|g| g.within >= 1.0));
    // A stripe's fragments join along it: the box is as long as a stripe (TW Art. 185: bars up
    // to 8 m; it Art. 145 c.4: 2.5-4 m and more) and narrower than two stripes side by side with
    // their gap (TW 0.4 + 0.4 + 0.4 m, it 0.5 + 0.5 + 0.5 m).
    for (r, two_wide) in [(&tw, 1.2), (&it, 1.5)] {
        let g = r.group(stripes(r)).expect("crosswalk_line groups");
        assert!(g.max_length >= 8.0 && g.max_width < two_wide && g.max_width >= 0.6, "{g:?}");
    }
    assert!(render_doc(&tw).contains("- Parts of one marking: group: pieces within 0.35 m"));
}

/// A fragment of a worn crossing stripe (measured on karlsruhe_it: 0.44 m x 0.37 m, fill 0.53,
/// in the slot of a missing stripe of an 8-stripe zebra) is a give-way tooth by its shape alone,
/// and part of the crossing once `in_crossing` places it in a stripe slot; unknown (the first
/// reading), it does not decide.
#[test]
fn a_fragment_in_a_stripe_slot_is_part_of_the_crossing() {
    for name in ["it-cds.rules", "tw-motc.rules"] {
        let r = load(name);
        let mut f = bar(0.44, 0.37, 10.0);
        f.values[idx::FILL] = 0.53;
        f.values[idx::CORE_FILL] = 0.5;
        f.values[idx::NARROW_FRACTION] = 0.3;
        f.values[idx::IN_CROSSING] = f64::NAN;
        let alone = class_of(&r, &f);
        f.values[idx::IN_CROSSING] = 0.0;
        assert_eq!(class_of(&r, &f), alone, "{name}: in no slot, as when unknown");
        f.values[idx::IN_CROSSING] = 8.0;
        assert_eq!(class_of(&r, &f).as_deref(), Some("crosswalk_line"), "{name}");
        if name == "it-cds.rules" {
            assert_eq!(alone.as_deref(), Some("give_way_tooth"), "{name}: its shape alone");
        }
    }
}
