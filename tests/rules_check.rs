//! `check` (interval analysis) and `explain`: each warning kind at its location, and the
//! explanation of a decision term by term.
use roadcode::features::FeatureVector;
use roadcode::features::registry::idx;
use roadcode::rules::{RuleSet, check, explain};

fn warnings(src: &str) -> Vec<(String, (usize, usize), String)> {
    let r = RuleSet::compile_str("c.rules", src).unwrap();
    let rep = check(&r);
    assert_eq!(rep.errors(), 0);
    rep.diagnostics
        .iter()
        .map(|d| (d.code.to_string(), r.sources().line_col(d.span.file, d.span.start), d.message.clone()))
        .collect()
}

#[test]
fn never_matches_and_physical_range() {
    let w = warnings(
        "standard \"T\"\nclass arrow { when width > 1 m and width < 0.5 m }\nclass text { when angle_to_track in 60 deg .. 120 deg }\n",
    );
    assert!(w.iter().any(|(c, at, _)| c == "never-matches" && *at == (2, 7)), "{w:?}");
    assert!(
        w.iter().any(|(c, at, m)| c == "outside-physical-range" && *at == (3, 37) && m.contains("120 deg")),
        "{w:?}"
    );
    let w = warnings("standard \"T\"\nclass arrow { when width < -0.1 m }\n");
    assert!(w.iter().any(|(c, at, _)| c == "never-holds" && *at == (2, 20)), "{w:?}");
}

#[test]
fn shadowed_overlap_and_gap() {
    let w = warnings(
        "standard \"T\"\nclass lane_line { when width in 0.05 m .. 0.30 m }\nclass edge_line output lane_line { when width in 0.12 m .. 0.20 m }\nclass crosswalk_line { when width in 0.25 m .. 0.60 m }\nclass guiding_line { when width in 0.80 m .. 1.5 m }\n",
    );
    assert!(w.iter().any(|(c, at, m)| c == "shadowed" && *at == (3, 7) && m.contains("`lane_line`")), "{w:?}");
    assert!(
        w.iter().any(|(c, at, m)| c == "overlap"
            && *at == (4, 7)
            && m.contains("[0.25 m .. 0.3 m]")
            && m.contains("`lane_line` wins")),
        "{w:?}"
    );
    assert!(w.iter().any(|(c, at, m)| c == "gap" && *at == (5, 7) && m.contains("(0.6 m .. 0.8 m)")), "{w:?}");
    // priority changes who wins and removes the shadowing
    let w = warnings(
        "standard \"T\"\nclass lane_line { when width in 0.05 m .. 0.30 m }\nclass edge_line output lane_line priority 1 { when width in 0.12 m .. 0.20 m }\n",
    );
    assert!(w.iter().all(|(c, _, _)| c != "shadowed"), "{w:?}");
    assert!(w.iter().any(|(c, _, m)| c == "overlap" && m.contains("`edge_line` wins (priority 1 > 0)")), "{w:?}");
}

#[test]
fn disjoint_classes_give_no_warning() {
    let w = warnings(
        "standard \"T\"\nclass lane_line { when width >= 0.05 m and width < 0.30 m }\nclass crosswalk_line { when width >= 0.30 m and width <= 0.60 m }\n",
    );
    assert!(w.is_empty(), "{w:?}");
}

#[test]
fn explain_terms_winner_and_closest_loser() {
    let src = "standard \"T\"\nclass stop_line { when across > 2.5 m and width in 0.30 m .. 0.40 m }\nclass lane_line { when width in 0.05 m .. 0.30 m and aspect > 5 }\n";
    let r = RuleSet::compile_str("e.rules", src).unwrap();
    let mut f = FeatureVector::default();
    f.values[idx::WIDTH] = 0.12;
    f.values[idx::ASPECT] = 30.0;
    f.values[idx::ACROSS] = 0.2;
    let e = explain(&r, &f);
    assert_eq!(e.winner.as_deref(), Some("lane_line"));
    assert_eq!(e.closest_loser.as_deref(), Some("stop_line"));
    let stop = &e.classes[0];
    assert!(!stop.matched);
    assert_eq!(stop.terms.len(), 2);
    assert!(!stop.terms[0].pass && stop.terms[0].value == Some(0.2));
    assert!((stop.terms[0].margin.unwrap() - (0.2 - 2.5) / 2.5).abs() < 1e-12);
    assert_eq!(stop.terms[0].at, "e.rules:2:24");
    let text = e.render(&r);
    assert!(text.contains("winner: lane_line") && text.contains("FAIL across > 2.5 m"), "{text}");
    let json = serde_json::to_value(&e).unwrap();
    assert_eq!(json["winner"], "lane_line");
    assert_eq!(json["classes"][1]["terms"][0]["pass"], true);
}
