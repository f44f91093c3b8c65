//! The review screens rendered into ratatui's `TestBackend`: insta snapshots of the overview, a
//! selected feature, the re-label menu and help at 120×40 and 80×24, the too-small message, and
//! key sequences driving the app (confirm, re-label, move with snapping, undo).
use roadcode::model::Geometry;
use roadcode::review::{MemoryStore, ReviewFeature, Session, SnapIndex, Status, Store, StoredTrajectory};
use roadcode::tui::{self, Action, App, Backdrop, Key, Keymap, Palette};
use std::collections::BTreeMap;

/// Grey asphalt with bright paint under every feature of the fixture (so the map shows both).
struct Asphalt;

impl Backdrop for Asphalt {
    fn render(&self, centre: [f64; 2], mpp: f64, w: usize, h: usize, height: bool, out: &mut Vec<Option<[u8; 3]>>) {
        out.clear();
        for py in 0..h {
            for px in 0..w {
                let x = centre[0] + (px as f64 - w as f64 / 2.0) * mpp;
                let y = centre[1] - (py as f64 - h as f64 / 2.0) * mpp;
                let road = (-6.0..6.0).contains(&y);
                let paint = (y.abs() < 0.08) || ((19.9..20.3).contains(&x) && y.abs() < 3.0);
                out.push(match (road, paint, height) {
                    (false, ..) => None,
                    (true, true, false) => Some([230, 230, 230]),
                    (true, false, false) => Some([72, 72, 72]),
                    (true, _, true) => Some([40, (120.0 + y * 10.0) as u8, 90]),
                });
            }
        }
    }
    fn extent(&self) -> Option<[f64; 4]> {
        Some([-10.0, -6.0, 40.0, 6.0])
    }
}

fn feature(id: i64, class: &str, layer: &str, confidence: f64, geometry: Geometry) -> ReviewFeature {
    ReviewFeature {
        id,
        key: format!("k-{id}"),
        class: class.into(),
        layer: layer.into(),
        attributes: if class == "lane_line" {
            BTreeMap::from([("style".to_string(), "dashed".to_string()), ("color".to_string(), "white".to_string())])
        } else {
            BTreeMap::new()
        },
        confidence,
        rule: format!("TW-MOTC/{class}"),
        status: Status::Candidate,
        run_id: 1,
        geometry,
        station: 10.0,
        offset: 0.0,
        evidence: BTreeMap::from([
            ("width".to_string(), 0.15),
            ("length".to_string(), 4.0),
            ("points".to_string(), 120.0),
        ]),
    }
}

fn store() -> MemoryStore {
    let line = |x0: f64, x1: f64| Geometry::LineString(vec![[x0, 0.1, 5.0], [x1, 0.1, 5.0]]);
    let mut s = MemoryStore::new(
        vec![
            feature(1, "lane_line", "lane_lines", 0.9, line(0.0, 4.0)),
            feature(2, "lane_line", "lane_lines", 0.4, line(10.0, 14.0)),
            feature(
                3,
                "stop_line",
                "stop_lines",
                0.6,
                roadcode::review::geom::rectangle([19.9, -3.0], [20.3, 3.0], 5.0),
            ),
            feature(
                4,
                "crosswalk_line",
                "crosswalk_lines",
                0.2,
                roadcode::review::geom::rectangle([25.0, -3.0], [25.4, 0.0], 5.0),
            ),
        ],
        vec![
            ("lane_line".into(), "lane_lines".into(), true),
            ("stop_line".into(), "stop_lines".into(), false),
            ("crosswalk_line".into(), "crosswalk_lines".into(), false),
            ("guiding_line".into(), "guiding_lines".into(), false),
        ],
    );
    s.trajectory = Some(StoredTrajectory { samples: (-10..40).map(|i| [i as f64, -2.0, 90.0]).collect() });
    s
}

fn app() -> App<MemoryStore> {
    let mut session = Session::open(store(), "tester").unwrap();
    session.set_clock(|| "2026-12-14T00:00:00Z".to_string());
    // Paint along y = 0 (feature 2 sits 0.1 m off it).
    let pts: Vec<[f64; 2]> =
        (0..2000).flat_map(|i| (-3..=3).map(move |j| [i as f64 * 0.01, j as f64 * 0.02])).collect();
    session.set_snap_index(SnapIndex::new(pts, 0.25));
    let mut app = App::new(session, Keymap::default(), "fixture".into());
    app.backdrop = Some(Box::new(Asphalt));
    app.palette = Palette::TrueColor;
    app
}

fn key(s: &str) -> Key {
    Key::parse(s).unwrap()
}

fn snap(name: &str, text: &str) {
    insta::with_settings!({snapshot_path => concat!(env!("CARGO_MANIFEST_DIR"), "/snapshots/review"), prepend_module_to_snapshot => false}, {
        insta::assert_snapshot!(name, text);
    });
}

#[test]
fn screens_at_120x40_and_80x24() {
    for (w, h) in [(120u16, 40u16), (80, 24)] {
        let mut a = app();
        // Overview: zoomed out over the whole fixture.
        a.view.mpp = 0.5;
        a.view.centre = [15.0, 0.0];
        let b = {
            let mut t = ratatui::Terminal::new(ratatui::backend::TestBackend::new(w, h)).unwrap();
            let mut c = tui::map::Canvas::default();
            t.draw(|f| tui::ui::draw(f, &mut a, &mut c)).unwrap();
            t.backend().clone()
        };
        snap(&format!("overview_{w}x{h}"), &tui::screen_text(&b));
        // A feature selected (the first in the queue: least confident).
        let b = tui::render_to_test_backend(&mut a, w, h);
        let text = tui::screen_text(&b);
        assert!(text.contains("#4 crosswalk_line"), "{text}");
        snap(&format!("selected_{w}x{h}"), &text);
        a.on_key(key("r"));
        let text = tui::screen_text(&tui::render_to_test_backend(&mut a, w, h));
        assert!(text.contains("Re-label as") && text.contains("2 stop_line"), "{text}");
        snap(&format!("relabel_{w}x{h}"), &text);
        a.on_key(key("esc"));
        a.on_key(key("?"));
        let text = tui::screen_text(&tui::render_to_test_backend(&mut a, w, h));
        assert!(text.contains("confirm the feature"), "{text}");
        snap(&format!("help_{w}x{h}"), &text);
    }
}

#[test]
fn the_map_is_half_blocks_in_class_colours() {
    let mut a = app();
    let b = tui::render_to_test_backend(&mut a, 120, 40);
    let buf = b.buffer();
    let mut selected = 0;
    let mut asphalt = 0;
    for y in 1..38 {
        for x in 0..70 {
            let c = &buf[(x, y)];
            if c.symbol() == "▀" || c.symbol() == "▄" {
                if c.fg == ratatui::style::Color::Rgb(255, 0, 200) || c.bg == ratatui::style::Color::Rgb(255, 0, 200) {
                    selected += 1;
                }
                if c.bg == ratatui::style::Color::Rgb(72, 72, 72) {
                    asphalt += 1;
                }
            }
        }
    }
    assert!(selected > 10, "the selected crosswalk bar is drawn highlighted ({selected} cells)");
    assert!(asphalt > 500, "the raster shows under the features ({asphalt} cells)");
    // The 256-colour fallback uses indexed colours only.
    a.palette = Palette::Indexed256;
    let b = tui::render_to_test_backend(&mut a, 120, 40);
    let any_rgb = b
        .buffer()
        .content
        .iter()
        .any(|c| matches!(c.fg, ratatui::style::Color::Rgb(..)) || matches!(c.bg, ratatui::style::Color::Rgb(..)));
    assert!(!any_rgb);
}

#[test]
fn a_small_terminal_gets_a_message_not_a_broken_layout() {
    let mut a = app();
    let text = tui::screen_text(&tui::render_to_test_backend(&mut a, 60, 20));
    assert!(text.contains("needs at least 80×24"), "{text}");
}

#[test]
fn keys_drive_confirm_relabel_move_with_snapping_and_undo() {
    let mut a = app();
    let _ = tui::render_to_test_backend(&mut a, 120, 40);
    // Queue: 4 (0.2), 2 (0.4), 3 (0.6), 1 (0.9).
    a.on_key(key("c")); // confirm 4, cursor moves to 2
    assert_eq!(a.session.feature(4).unwrap().status, Status::Confirmed);
    assert_eq!(a.current().unwrap().id, 2);
    // Move 2 with snapping: one step (0.05 m) left of the track = +y, then Enter.
    a.on_key(key("m"));
    a.on_key(key("left"));
    a.on_key(key("enter"));
    let y = a.session.feature(2).unwrap().geometry.points()[0][1];
    assert!(y.abs() < 0.01, "snapped onto the paint at y = 0, not left at 0.15: {y}");
    assert_eq!(a.session.feature(2).unwrap().status, Status::Corrected);
    // Re-label 3 (stop line) as a crosswalk line from the menu, by digit.
    a.on_key(key("n"));
    assert_eq!(a.current().unwrap().id, 3);
    a.on_key(key("r"));
    a.on_key(key("3"));
    assert_eq!(a.session.feature(3).unwrap().class, "crosswalk_line");
    // Undo the re-label.
    a.on_key(key("u"));
    assert_eq!(a.session.feature(3).unwrap().class, "stop_line");
    assert!(a.message.as_ref().unwrap().0.contains("undid relabel"));
    a.on_key(key("ctrl-r"));
    assert_eq!(a.session.feature(3).unwrap().class, "crosswalk_line");
    // Edit an attribute through the menu: colour → yellow.
    a.on_key(key("p"));
    a.on_key(key("a"));
    a.on_key(key("2"));
    a.on_key(key("2"));
    assert_eq!(a.session.feature(2).unwrap().attributes.get("color").map(String::as_str), Some("yellow"));
    let log = a.session.store().log().unwrap();
    let actions: Vec<&str> = log.iter().map(|e| e.action.as_str()).collect();
    assert_eq!(actions, ["confirm", "move", "relabel", "undo", "redo", "edit"]);
    a.on_key(key("q"));
    assert!(a.quit);
}

#[test]
fn drawing_a_box_adds_a_feature_and_merge_asks_first() {
    let mut a = app();
    let _ = tui::render_to_test_backend(&mut a, 120, 40);
    a.on_action(Action::Add);
    a.on_key(key("enter"));
    for _ in 0..5 {
        a.on_key(key("right"));
    }
    for _ in 0..3 {
        a.on_key(key("up"));
    }
    a.on_key(key("enter"));
    a.on_key(key("4")); // guiding_line
    let added = a.session.features().iter().find(|f| f.status == Status::Added).expect("added").clone();
    assert_eq!(added.class, "guiding_line");
    assert_eq!(a.current().unwrap().id, added.id, "the new feature is selected");
    // Merge: select feature 2, M proposes 1 (same class), n cancels, M + y merges.
    a.session.jump(2).unwrap();
    a.on_key(key("M"));
    let text = tui::screen_text(&tui::render_to_test_backend(&mut a, 120, 40));
    assert!(text.contains("merge 2 with 1"), "{text}");
    a.on_key(key("n"));
    assert_eq!(a.session.feature(1).unwrap().status, Status::Candidate);
    a.on_key(key("M"));
    a.on_key(key("y"));
    assert_eq!(a.session.feature(1).unwrap().status, Status::Deleted);
}

#[test]
fn frame_bench_counts_only_changed_cells_on_idle_redraws() {
    let mut a = app();
    let r = tui::bench_frames(&mut a, 200, 60, 6).unwrap();
    assert!(r.first_frame_bytes > 10_000, "{r:?}");
    assert!(r.idle_redraw_bytes < 200.0, "an unchanged frame writes (almost) nothing: {r:?}");
    assert!(r.mean_step_bytes < r.first_frame_bytes as f64, "{r:?}");
}

#[test]
fn the_side_panel_explains_the_rule_with_the_clusters_values() {
    let mut a = app();
    a.rules = Some(
        roadcode::rules::RuleSet::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("rules/tw-motc.rules"))
            .unwrap(),
    );
    // Feature 3: a stop line whose recorded cluster values pass the TW-MOTC stop-line rule.
    let mut st = store();
    let f = st.features.get_mut(&3).unwrap();
    f.evidence = BTreeMap::from([
        ("width".to_string(), 0.40),
        ("length".to_string(), 6.0),
        ("along".to_string(), 0.40),
        ("across".to_string(), 6.0),
        ("aspect".to_string(), 15.0),
        ("angle_to_track".to_string(), 90.0),
        ("fill_ratio".to_string(), 0.95),
        ("narrow_fraction".to_string(), 0.0),
        ("ladder_bars".to_string(), 1.0),
        ("line_spacing".to_string(), 0.10),
        ("points".to_string(), 400.0),
    ]);
    f.rule = "TW-MOTC/stop_line".into();
    let session = Session::open(st, "tester").unwrap();
    a.session = session;
    a.session.jump(3).unwrap();
    let text = tui::screen_text(&tui::render_to_test_backend(&mut a, 120, 40));
    assert!(text.contains("why: TW-MOTC/stop_line matched"), "{text}");
    assert!(text.contains("✓ across > stop_across_min = 6.000"), "{text}");
    // A value moved off the rule shows as failing.
    let mut st = a.session.into_store();
    st.features.get_mut(&3).unwrap().evidence.insert("across".into(), 1.0);
    let mut b = app();
    b.rules = a.rules.take();
    b.session = Session::open(st, "tester").unwrap();
    b.session.jump(3).unwrap();
    let text = tui::screen_text(&tui::render_to_test_backend(&mut b, 120, 40));
    assert!(text.contains("no longer matches") && text.contains("✗ across"), "{text}");
}
