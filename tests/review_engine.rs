//! The review engine without a terminal: queue order, every action, undo/redo (also across a
//! reopen, rebuilt from the log), snapping, lane-aligned moves, and that a failed commit leaves
//! the session as it was.
use roadcode::model::Geometry;
use roadcode::review::{MemoryStore, Move, ReviewFeature, Session, SnapIndex, Status, Store, StoredTrajectory};
use std::collections::BTreeMap;

fn feature(id: i64, class: &str, layer: &str, confidence: f64, geometry: Geometry) -> ReviewFeature {
    ReviewFeature {
        id,
        key: format!("k-{id}"),
        class: class.into(),
        layer: layer.into(),
        attributes: BTreeMap::new(),
        confidence,
        rule: format!("TW-MOTC/{class}"),
        status: Status::Candidate,
        run_id: 1,
        geometry,
        station: 0.0,
        offset: 0.0,
        evidence: BTreeMap::from([("width".to_string(), 0.15)]),
    }
}

fn line(p: &[[f64; 2]]) -> Geometry {
    Geometry::LineString(p.iter().map(|q| [q[0], q[1], 5.0]).collect())
}

fn boxed(x0: f64, y0: f64, x1: f64, y1: f64) -> Geometry {
    roadcode::review::geom::rectangle([x0, y0], [x1, y1], 5.0)
}

fn classes() -> Vec<(String, String, bool)> {
    [
        ("lane_line", "lane_lines", true),
        ("stop_line", "stop_lines", false),
        ("crosswalk_line", "crosswalk_lines", false),
    ]
    .iter()
    .map(|(c, l, lin)| (c.to_string(), l.to_string(), *lin))
    .collect()
}

/// Two lane-line fragments along y = 0 (gap 4-8 m), a stop line, a crosswalk bar; an
/// east-bound trajectory along y = -2.
fn store() -> MemoryStore {
    let mut s = MemoryStore::new(
        vec![
            feature(1, "lane_line", "lane_lines", 0.9, line(&[[0.0, 0.0], [4.0, 0.0]])),
            feature(2, "lane_line", "lane_lines", 0.4, line(&[[8.0, 0.0], [12.0, 0.0]])),
            feature(3, "stop_line", "stop_lines", 0.6, boxed(20.0, -3.0, 20.4, 3.0)),
            feature(4, "crosswalk_line", "crosswalk_lines", 0.2, boxed(25.0, -3.0, 25.4, 0.0)),
        ],
        classes(),
    );
    s.trajectory = Some(StoredTrajectory { samples: (0..40).map(|i| [i as f64, -2.0, 90.0]).collect() });
    s
}

fn session() -> Session<MemoryStore> {
    let mut s = Session::open(store(), "tester").unwrap();
    s.set_clock(|| "2026-12-14T00:00:00Z".to_string());
    s
}

#[test]
fn queue_is_least_confident_first_and_skips_hidden_layers() {
    let mut s = session();
    assert_eq!(s.queue(), &[4, 2, 3, 1]);
    assert_eq!(s.current().unwrap().id, 4);
    s.next_in_queue().unwrap();
    assert_eq!(s.current().unwrap().id, 2);
    s.toggle_layer("lane_lines").unwrap();
    assert_eq!(s.queue(), &[4, 3]);
    assert!(!s.is_visible("lane_lines"));
    s.jump(1).unwrap();
    assert!(s.is_visible("lane_lines"), "jumping to a hidden feature shows its layer");
    assert_eq!(s.current().unwrap().id, 1);
}

#[test]
fn status_actions_are_logged_with_before_and_after() {
    let mut s = session();
    s.confirm(4).unwrap();
    s.reject(3).unwrap();
    assert_eq!(s.feature(4).unwrap().status, Status::Confirmed);
    assert_eq!(s.feature(3).unwrap().status, Status::Rejected);
    let log = s.store().log().unwrap();
    assert_eq!(log.len(), 2);
    assert_eq!(log[0].action, "confirm");
    assert_eq!(log[0].before.as_ref().unwrap().status, Status::Candidate);
    assert_eq!(log[0].after.status, Status::Confirmed);
    assert_eq!(log[1].operator, "tester");
    assert_eq!(log[1].time, "2026-12-14T00:00:00Z");
}

#[test]
fn relabel_moves_the_layer_and_converts_the_geometry() {
    let mut s = session();
    s.relabel(1, "stop_line").unwrap();
    let f = s.feature(1).unwrap();
    assert_eq!((f.class.as_str(), f.layer.as_str(), f.status), ("stop_line", "stop_lines", Status::Corrected));
    let Geometry::Polygon(r) = &f.geometry else { panic!("a line re-labelled areal becomes a box") };
    assert_eq!(r.len(), 5);
    let b = roadcode::review::geom::bbox(&f.geometry);
    assert!((b[3] - b[1] - 0.15).abs() < 1e-9, "box as wide as the measured width");
    s.relabel(3, "lane_line").unwrap();
    assert!(matches!(s.feature(3).unwrap().geometry, Geometry::LineString(_)));
    let err = s.relabel(4, "stopline").unwrap_err().to_string();
    assert!(err.contains("did you mean `stop_line`"), "{err}");
}

#[test]
fn undo_and_redo_restore_exact_states_and_survive_a_reopen() {
    let mut s = session();
    s.confirm(4).unwrap();
    s.relabel(2, "crosswalk_line").unwrap();
    assert_eq!(s.undo().unwrap().as_deref(), Some("relabel"));
    assert_eq!(s.feature(2).unwrap(), &store().features[&2]);
    assert_eq!(s.redo().unwrap().as_deref(), Some("relabel"));
    assert_eq!(s.feature(2).unwrap().class, "crosswalk_line");
    s.undo().unwrap();
    // Reopen from the same store: the stacks come back from the log.
    let st = s.into_store();
    let mut s = Session::open(st, "tester").unwrap();
    assert_eq!(s.redo_label(), Some("relabel"));
    assert_eq!(s.undo_label(), Some("confirm"));
    s.redo().unwrap();
    assert_eq!(s.feature(2).unwrap().class, "crosswalk_line");
    s.undo().unwrap();
    s.undo().unwrap();
    assert_eq!(s.feature(4).unwrap().status, Status::Candidate);
    assert!(!s.can_undo());
    // A new action clears redo.
    s.reject(1).unwrap();
    assert!(!s.can_redo());
    // Every step is in the append-only log: confirm, relabel, undo, redo, undo, redo, undo, undo, reject.
    let actions: Vec<String> = s.store().log().unwrap().iter().map(|e| e.action.clone()).collect();
    assert_eq!(actions, ["confirm", "relabel", "undo", "redo", "undo", "redo", "undo", "undo", "reject"]);
}

#[test]
fn reopening_resumes_at_the_same_queue_place() {
    let mut s = session();
    s.next_in_queue().unwrap();
    s.next_in_queue().unwrap();
    let id = s.current().unwrap().id;
    let mut s = Session::open(s.into_store(), "tester").unwrap();
    assert_eq!(s.current().unwrap().id, id);
    assert!(s.next_unreviewed().unwrap());
}

#[test]
fn merge_joins_fragments_across_the_gap_and_undo_restores_both() {
    let mut s = session();
    s.merge(1, 2).unwrap();
    let g = s.feature(1).unwrap().geometry.clone();
    let xs: Vec<f64> = g.points().iter().map(|p| p[0]).collect();
    assert_eq!(xs, vec![0.0, 4.0, 8.0, 12.0]);
    assert_eq!(s.feature(2).unwrap().status, Status::Deleted);
    assert!(!s.queue().contains(&2));
    s.undo().unwrap();
    assert_eq!(s.feature(2).unwrap().status, Status::Candidate);
    assert_eq!(s.feature(1).unwrap().geometry, line(&[[0.0, 0.0], [4.0, 0.0]]));
    assert!(s.merge(1, 3).unwrap_err().to_string().contains("re-label one first"));
}

#[test]
fn split_extend_add_delete() {
    let mut s = session();
    let new = s.split(2, None).unwrap();
    assert_eq!(new, 5);
    let a = roadcode::review::geom::length(s.feature(2).unwrap().geometry.points());
    let b = roadcode::review::geom::length(s.feature(5).unwrap().geometry.points());
    assert!((a - 2.0).abs() < 1e-9 && (b - 2.0).abs() < 1e-9);
    s.extend(1, true, 4.0, false).unwrap();
    assert_eq!(s.feature(1).unwrap().geometry.points().last().unwrap()[0], 8.0);
    let added = s.add("stop_line", boxed(30.0, -3.0, 30.4, 3.0)).unwrap();
    assert_eq!(s.feature(added).unwrap().status, Status::Added);
    assert_eq!(s.queue().last(), Some(&added), "operator-drawn features come last");
    s.delete(added).unwrap();
    assert!(!s.queue().contains(&added));
    s.undo().unwrap();
    assert!(s.queue().contains(&added));
    s.undo().unwrap();
    assert_eq!(s.feature(added).unwrap().status, Status::Deleted, "undoing an add leaves a tombstone");
}

#[test]
fn lane_aligned_move_follows_the_trajectory() {
    let mut s = session();
    // Trajectory heading 90° (east): along = +x, across (left) = +y.
    s.translate(3, Move::Track { along: 0.5, across: 0.25 }, false).unwrap();
    let b = roadcode::review::geom::bbox(&s.feature(3).unwrap().geometry);
    assert!((b[0] - 20.5).abs() < 1e-9 && (b[1] + 2.75).abs() < 1e-9, "{b:?}");
}

#[test]
fn snapping_pulls_a_moved_line_onto_the_marking_points() {
    let mut s = session();
    // Paint of feature 1 really lies at y = 0.30.
    let pts: Vec<[f64; 2]> =
        (0..200).flat_map(|i| (0..6).map(move |j| [i as f64 * 0.02, 0.25 + j as f64 * 0.02])).collect();
    s.set_snap_index(SnapIndex::new(pts, 0.25));
    s.translate(1, Move::Grid { dx: 0.0, dy: 0.2 }, true).unwrap();
    let y = s.feature(1).unwrap().geometry.points()[0][1];
    assert!((y - 0.30).abs() < 0.01, "snapped onto the paint centre: {y}");
    // Without snapping the step is exact.
    s.translate(1, Move::Grid { dx: 0.0, dy: 0.2 }, false).unwrap();
    let y2 = s.feature(1).unwrap().geometry.points()[0][1];
    assert!((y2 - y - 0.2).abs() < 1e-9);
    // Vertex snap moves one vertex only, across the line.
    s.move_vertex(1, 1, Move::Grid { dx: 0.0, dy: -0.15 }, true).unwrap();
    let p = s.feature(1).unwrap().geometry.points().to_vec();
    assert!((p[1][1] - 0.30).abs() < 0.02 && (p[1][0] - 4.0).abs() < 1e-9, "{p:?}");
    assert!((p[0][1] - y2).abs() < 1e-9);
}

#[test]
fn a_failed_commit_changes_nothing() {
    let mut st = store();
    st.fail_next_commit = true;
    let mut s = Session::open(st, "tester").unwrap();
    assert!(s.confirm(4).is_err());
    assert_eq!(s.feature(4).unwrap().status, Status::Candidate);
    assert!(!s.can_undo());
    s.confirm(4).unwrap();
    assert_eq!(s.feature(4).unwrap().status, Status::Confirmed);
}

#[test]
fn confirm_all_visible_takes_only_candidates_of_that_layer() {
    let mut s = session();
    s.reject(2).unwrap();
    let ids = s.visible_candidates("lane_lines", [-100.0, -100.0, 100.0, 100.0]);
    assert_eq!(ids, vec![1]);
    assert_eq!(s.confirm_all(&ids).unwrap(), 1);
    assert_eq!(s.feature(2).unwrap().status, Status::Rejected);
    assert_eq!(s.pick(8.5, 0.1, 0.5), Some(2));
}
