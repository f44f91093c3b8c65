//! The project database end to end: a GeoPackage written by `roadcode run` from a small sample
//! scene, read by GDAL without warnings; commits (re-label across layers) with their log rows;
//! the append-only log; the review lock (conflict, stale take-over); files that are not
//! projects; read-only files; and `roadcode export` (shapefiles, GeoJSON, GeoPackage, log).
use roadcode::pipeline::{self, Profile, RulesIdentity, RunRequest};
use roadcode::project::{self, GpkgStore};
use roadcode::review::{Change, ReviewFeature, Status, Store};
use roadcode::rules::RuleSet;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// One small run shared by every test (scene + `roadcode run`, about a second); tests copy its
/// project before changing it.
fn run_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap().keep();
        let scene = dir.join("scene");
        let opts = roadcode::scene::SceneOptions { density_scale: 0.3, length_m: None };
        roadcode::scene::generate("junction", 7, &opts, &scene).unwrap();
        let path = root().join("rules/tw-motc.rules");
        let rules = RuleSet::load(&path).unwrap();
        let identity = RulesIdentity::of(&path, &rules);
        let req = RunRequest::new(
            &scene.join("cloud.laz"),
            &scene.join("trajectory.csv"),
            &dir.join("run"),
            Profile::load(&root().join("profiles/tw-default.toml")).unwrap(),
        );
        pipeline::run(&req, &rules, &identity).unwrap();
        dir.join("run")
    })
}

/// A private copy of the run's project.
fn project_copy() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("project.gpkg");
    std::fs::copy(run_dir().join("project.gpkg"), &path).unwrap();
    (dir, path)
}

/// Runs GDAL's `ogrinfo`; returns stdout and stderr.
fn ogrinfo(args: &[&str], path: &Path) -> (String, String) {
    ogrinfo_then(args, path, &[])
}

/// `ogrinfo ARGS PATH TAIL` (TAIL: layer names).
fn ogrinfo_then(args: &[&str], path: &Path, tail: &[&str]) -> (String, String) {
    let output = match Command::new("ogrinfo").args(args).arg(path).args(tail).output() {
        Ok(o) => o,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            panic!("GDAL's `ogrinfo` is not installed: run scripts/test.sh, which installs gdal-bin")
        }
        Err(e) => panic!("running ogrinfo: {e}"),
    };
    let (out, err) =
        (String::from_utf8_lossy(&output.stdout).into_owned(), String::from_utf8_lossy(&output.stderr).into_owned());
    assert!(output.status.success(), "ogrinfo {args:?} {} failed:\n{out}\n{err}", path.display());
    (out, err)
}

fn assert_has(text: &str, needle: &str) {
    assert!(text.contains(needle), "expected `{needle}` in:\n{text}");
}

/// The `ogrinfo -so -al` block of one layer.
fn layer_block<'a>(out: &'a str, layer: &str) -> &'a str {
    let start = out.find(&format!("Layer name: {layer}\n")).unwrap_or_else(|| panic!("no layer `{layer}` in:\n{out}"));
    let rest = &out[start + 12..];
    &out[start..start + 12 + rest.find("Layer name: ").unwrap_or(rest.len())]
}

/// Checks a layer's geometry type and feature count in `ogrinfo -so -al` output.
fn assert_layer(out: &str, layer: &str, geometry: &str, count: Option<usize>) {
    let block = layer_block(out, layer);
    assert_has(block, &format!("\nGeometry: {geometry}\n"));
    if let Some(n) = count {
        assert_has(block, &format!("\nFeature Count: {n}\n"));
    }
}

fn candidates() -> Vec<roadcode::model::Candidate> {
    roadcode::export::geojson::read_candidates(&run_dir().join("features.geojson")).unwrap()
}

fn roadcode_bin(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_roadcode")).args(args).output().unwrap()
}

#[test]
fn the_run_writes_a_geopackage_gdal_reads_without_warnings() {
    let path = run_dir().join("project.gpkg");
    let cands = candidates();
    let (out, err) = ogrinfo(&["-so", "-al"], &path);
    assert!(!err.contains("Warning") && !err.contains("ERROR"), "ogrinfo complained:\n{err}");
    assert_has(&out, "using driver `GPKG'");
    // Every layer of the rule file exists, with its geometry type and count.
    let rules = RuleSet::load(&root().join("rules/tw-motc.rules")).unwrap();
    for class in rules.classes() {
        let n = cands.iter().filter(|c| c.layer == class.layer).count();
        let geometry = if class.output.is_linear() { "3D Line String" } else { "3D Polygon" };
        assert_layer(&out, &class.layer, geometry, Some(n));
    }
    assert_layer(&out, "trajectory", "3D Point", None);
    assert_layer(&out, "edit_log", "None", Some(0));
    assert_layer(&out, "runs", "None", Some(1));
    assert_has(&out, "TWD97 / TM2 zone 121");

    // One feature's fields as GDAL sees them.
    let first = &cands[0];
    let (layer, _) = ogrinfo_then(&["-q", "-where", &format!("key = '{}'", first.id)], &path, &[&first.layer]);
    assert_has(&layer, &format!("OGRFeature({}):1\n", first.layer));
    assert_has(&layer, &format!("class (String) = {}", first.class.as_str()));
    assert_has(&layer, "status (String) = candidate");
    assert_has(&layer, &format!("rule (String) = {}", first.rule));
    assert_has(&layer, "run_id (Integer64) = 1");
    assert_has(&layer, &format!("points (Integer64) = {}", first.points));
    assert_has(
        &layer,
        if matches!(first.geometry, roadcode::model::Geometry::LineString(_)) {
            "LINESTRING Z ("
        } else {
            "POLYGON Z ("
        },
    );

    let store = GpkgStore::open_read_only(&path).unwrap();
    assert_eq!(store.integrity_check().unwrap(), "ok");
    let features = store.features().unwrap();
    assert_eq!(features.len(), cands.len());
    // features.geojson rounds to millimetres; the project keeps full precision.
    let mm = |g: &roadcode::model::Geometry| -> Vec<[f64; 3]> {
        g.points().iter().map(|p| p.map(roadcode::export::round_fixed)).collect()
    };
    for (f, c) in features.iter().zip(&cands) {
        assert_eq!((f.key.as_str(), f.status, mm(&f.geometry)), (c.id.as_str(), Status::Candidate, mm(&c.geometry)));
        assert_eq!((f.attributes.get("style"), f.attributes.get("color")), (c.style.as_ref(), c.color.as_ref()));
        assert_eq!(f.evidence.get("length").map(|v| roadcode::export::round_fixed(*v)), Some(c.length));
        assert_eq!(f.id, cands.iter().position(|x| x.id == c.id).unwrap() as i64 + 1);
    }
    // Features carry the evidence of their clusters.
    let with_clusters = store.features_with_clusters().unwrap();
    assert!(with_clusters.iter().all(|(_, ids)| !ids.is_empty()), "every candidate links a cluster");
    assert!(features.iter().all(|f| f.evidence.contains_key("contrast")), "cluster features in the evidence");
    let traj = store.trajectory().unwrap().unwrap();
    let csv = roadcode::model::Trajectory::load_csv(&run_dir().parent().unwrap().join("scene/trajectory.csv")).unwrap();
    assert_eq!(traj.samples.len(), csv.samples.len());
    assert_eq!(traj.samples[0], [csv.samples[0].x, csv.samples[0].y, csv.samples[0].heading]);
    let classes = store.classes().unwrap();
    assert_eq!(classes[0].0, "lane_line");
    assert!(classes.iter().any(|(c, l, linear)| c == "stop_line" && l == "stop_lines" && !linear));
    assert_eq!(store.crs().unwrap().and_then(|c| c.epsg), Some(3826));
    let runs = store.runs().unwrap();
    assert_eq!(runs.len(), 1);
    assert_eq!(runs[0].rules_standard, "TW-MOTC");
    assert_eq!(store.next_feature_id().unwrap(), cands.len() as i64 + 1);

    // PRAGMAs of a GeoPackage 1.3 in WAL mode.
    let conn = rusqlite::Connection::open_with_flags(&path, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY).unwrap();
    let pragma = |name: &str| -> String {
        conn.query_row(&format!("PRAGMA {name}"), [], |r| r.get::<_, rusqlite::types::Value>(0))
            .map(|v| format!("{v:?}"))
            .unwrap()
    };
    assert_eq!(pragma("application_id"), "Integer(1196444487)");
    assert_eq!(pragma("user_version"), "Integer(10300)");
    assert_eq!(pragma("journal_mode"), "Text(\"wal\")");
}

#[test]
fn creating_twice_from_the_same_run_gives_the_same_file() {
    let dir = tempfile::tempdir().unwrap();
    let cands = candidates();
    let clusters = roadcode::rules::diff::load_clusters(run_dir()).unwrap();
    let rules = RuleSet::load(&root().join("rules/tw-motc.rules")).unwrap();
    let classes: Vec<project::ProjectClass> = rules.classes().iter().map(Into::into).collect();
    let crs = roadcode::model::Crs::from_epsg(3826);
    let input = project::ProjectInput {
        candidates: &cands,
        clusters: &clusters,
        trajectory: None,
        crs: Some(&crs),
        classes: &classes,
        run: project::RunInfo { time: "2024-05-01T10:00:00.000Z".into(), ..Default::default() },
    };
    let (a, b) = (dir.path().join("a.gpkg"), dir.path().join("b.gpkg"));
    project::create(&a, &input).unwrap();
    project::create(&b, &input).unwrap();
    assert!(std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(), "two creates differ");
    // Only the project file is left (no temporary file, no journal).
    let mut names: Vec<String> =
        std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    assert_eq!(names, ["a.gpkg", "b.gpkg"]);
    let store = GpkgStore::open_read_only(&a).unwrap();
    assert_eq!(store.trajectory().unwrap(), None);
}

fn change(action: &str, features: Vec<(Option<ReviewFeature>, ReviewFeature)>) -> Change {
    Change {
        action: action.into(),
        operator: "alice".into(),
        time: "2024-05-01T10:00:00Z".into(),
        comment: Some("checked against imagery".into()),
        reverts: None,
        features,
    }
}

#[test]
fn a_relabel_moves_the_feature_between_tables_and_logs_before_and_after() {
    let (_dir, path) = project_copy();
    let mut store = GpkgStore::open(&path, "alice").unwrap();
    let features = store.features().unwrap();
    // A polygon feature re-labelled into another polygon layer.
    let before = features
        .iter()
        .find(|f| f.layer == "guiding_lines")
        .or_else(|| features.iter().find(|f| f.layer == "stop_lines"))
        .unwrap()
        .clone();
    let mut after = before.clone();
    after.class = "crosswalk_line".into();
    after.layer = "crosswalk_lines".into();
    after.status = Status::Corrected;
    let mut confirmed = features.iter().find(|f| f.id != before.id).unwrap().clone();
    let confirmed_before = confirmed.clone();
    confirmed.status = Status::Confirmed;
    let action = store
        .commit(&change(
            "relabel",
            vec![(Some(before.clone()), after.clone()), (Some(confirmed_before), confirmed.clone())],
        ))
        .unwrap();
    assert_eq!(action, 1);
    let ids_before = GpkgStore::open_read_only(&path).unwrap().features_with_clusters().unwrap();
    drop(store);

    // Read back through a new connection: same fid, new table, old table no longer holds it.
    let store = GpkgStore::open(&path, "alice").unwrap();
    let now = store.features().unwrap();
    assert_eq!(now.len(), features.len());
    let moved = now.iter().find(|f| f.id == before.id).unwrap();
    assert_eq!(moved, &after);
    assert_eq!(now.iter().find(|f| f.id == confirmed.id).unwrap().status, Status::Confirmed);
    let conn = rusqlite::Connection::open(&path).unwrap();
    let count = |table: &str| -> i64 {
        conn.query_row(&format!("SELECT COUNT(*) FROM \"{table}\" WHERE fid = ?1"), [before.id], |r| r.get(0)).unwrap()
    };
    assert_eq!((count(&before.layer), count("crosswalk_lines")), (0, 1));
    // The move kept the cluster ids.
    let ids = |v: &[(ReviewFeature, Vec<String>)]| v.iter().find(|(f, _)| f.id == before.id).unwrap().1.clone();
    assert!(!ids(&ids_before).is_empty());
    assert_eq!(ids(&store.features_with_clusters().unwrap()), ids(&ids_before));

    let log = store.log().unwrap();
    assert_eq!(log.len(), 2);
    assert_eq!((log[0].seq, log[0].action_id, log[1].action_id), (1, 1, 1));
    assert_eq!(log[0].before.as_ref(), Some(&before));
    assert_eq!(log[0].after, after);
    assert_eq!((log[0].operator.as_str(), log[0].action.as_str()), ("alice", "relabel"));
    assert_eq!(log[0].comment.as_deref(), Some("checked against imagery"));
    assert_eq!(store.integrity_check().unwrap(), "ok");

    // The log is append-only, even for a plain SQLite client.
    for sql in ["UPDATE edit_log SET operator = 'mallory'", "DELETE FROM edit_log"] {
        let e = conn.execute(sql, []).unwrap_err();
        assert!(e.to_string().contains("append-only"), "{sql}: {e}");
    }
    // A second action gets the next id; an added feature gets a new table row.
    drop(store);
    let mut store = GpkgStore::open(&path, "bob").unwrap();
    let mut added = after.clone();
    added.id = store.next_feature_id().unwrap();
    added.key = format!("added-{}", added.id);
    added.status = Status::Added;
    added.rule = "operator".into();
    assert_eq!(store.commit(&change("add", vec![(None, added.clone())])).unwrap(), 2);
    assert_eq!(store.features().unwrap().last(), Some(&added));
    assert_eq!(store.log().unwrap()[2].before, None);
    // A geometry that does not fit the layer is refused, and nothing is written.
    let mut wrong = added.clone();
    wrong.layer = "lane_lines".into();
    let e = store.commit(&change("relabel", vec![(Some(added.clone()), wrong)])).unwrap_err().to_string();
    assert_has(&e, "layer `lane_lines` holds lines");
    assert_eq!(store.log().unwrap().len(), 3);
    // Small persistent state.
    store.set_state("queue.position", "7").unwrap();
    assert_eq!(store.state("queue.position").unwrap().as_deref(), Some("7"));
    assert_eq!(store.state("missing").unwrap(), None);
    drop(store);
    // GDAL still reads the edited file cleanly.
    let (out, err) = ogrinfo(&["-so", "-al"], &path);
    assert!(!err.contains("Warning") && !err.contains("ERROR"), "ogrinfo complained:\n{err}");
    assert_layer(&out, "edit_log", "None", Some(3));
}

#[test]
fn a_second_reviewer_is_refused_and_a_stale_lock_is_taken_over() {
    let (_dir, path) = project_copy();
    let lock = PathBuf::from(format!("{}.lock", path.display()));
    let first = GpkgStore::open(&path, "alice").unwrap();
    assert!(lock.exists());
    let e = GpkgStore::open(&path, "bob").unwrap_err().to_string();
    assert_has(&e, &format!("project.gpkg is being reviewed by alice (pid {}", std::process::id()));
    assert_has(&e, "delete");
    assert!(!e.contains('\n'), "one line: {e}");
    // Reading is not blocked by a review.
    assert!(GpkgStore::open_read_only(&path).unwrap().features().unwrap().len() > 1);
    drop(first);
    assert!(!lock.exists(), "the lock is released on drop");

    // A lock left by a process that no longer exists (kill -9) is taken over with a warning.
    let mut child = Command::new("true").spawn().unwrap();
    let dead = child.id();
    child.wait().unwrap();
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap().trim().to_string();
    std::fs::write(
        &lock,
        format!(r#"{{"operator":"carol","host":"{host}","pid":{dead},"time":"2024-05-01T09:00:00.000Z"}}"#),
    )
    .unwrap();
    let store = GpkgStore::open(&path, "bob").unwrap();
    assert_has(store.lock_warning().unwrap(), "stale review lock of carol");
    assert_has(&std::fs::read_to_string(&lock).unwrap(), "\"bob\"");
    drop(store);
    // A lock held from another host cannot be checked: refused.
    std::fs::write(&lock, r#"{"operator":"dave","host":"elsewhere","pid":1,"time":"2024-05-01T09:00:00.000Z"}"#)
        .unwrap();
    assert_has(&GpkgStore::open(&path, "bob").unwrap_err().to_string(), "reviewed by dave (pid 1 on elsewhere");
}

#[test]
fn files_that_are_not_projects_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let check = |path: &Path, needle: &str| {
        let e = GpkgStore::open(path, "alice").unwrap_err().to_string();
        assert_has(&e, &path.display().to_string());
        assert_has(&e, "not a roadcode project");
        assert_has(&e, needle);
        assert!(!PathBuf::from(format!("{}.lock", path.display())).exists(), "no lock left behind");
        let e = GpkgStore::open_read_only(path).unwrap_err().to_string();
        assert_has(&e, needle);
    };
    check(&dir.path().join("missing.gpkg"), "no such file");
    assert!(!dir.path().join("missing.gpkg").exists(), "opening does not create a file");
    let text = dir.path().join("notes.gpkg");
    std::fs::write(&text, "just some text, long enough to not be an empty database file at all\n".repeat(20)).unwrap();
    check(&text, "not an SQLite database");
    let plain = dir.path().join("plain.sqlite");
    rusqlite::Connection::open(&plain).unwrap().execute_batch("CREATE TABLE t (x INTEGER);").unwrap();
    check(&plain, "not a GeoPackage");
    // A GeoPackage from another tool.
    let geojson = dir.path().join("f.geojson");
    roadcode::export::geojson::write(&geojson, &candidates()[..2], None).unwrap();
    let other = dir.path().join("other.gpkg");
    let st = Command::new("ogr2ogr").arg("-f").arg("GPKG").arg(&other).arg(&geojson).status().unwrap();
    assert!(st.success());
    check(&other, "a GeoPackage without the roadcode tables");
    check(dir.path(), "not a file");
}

#[test]
fn a_read_only_project_cannot_be_opened_for_review() {
    let (_dir, path) = project_copy();
    let mut perms = std::fs::metadata(&path).unwrap().permissions();
    perms.set_readonly(true);
    std::fs::set_permissions(&path, perms).unwrap();
    let e = GpkgStore::open(&path, "alice").unwrap_err().to_string();
    assert_has(&e, "read-only");
    assert_has(&e, &path.display().to_string());
    // ... but it can be read, and a read-only store refuses to commit.
    let mut store = GpkgStore::open_read_only(&path).unwrap();
    let f = store.features().unwrap()[0].clone();
    let e = store.commit(&change("confirm", vec![(Some(f.clone()), f)])).unwrap_err().to_string();
    assert_has(&e, "read-only");
}

#[test]
fn export_writes_the_selected_statuses_and_the_log() {
    let (dir, path) = project_copy();
    let mut store = GpkgStore::open(&path, "alice").unwrap();
    let features = store.features().unwrap();
    // Confirm two lane lines, correct one more, reject a fourth.
    let lanes: Vec<&ReviewFeature> = features.iter().filter(|f| f.layer == "lane_lines").take(4).collect();
    let with = |f: &ReviewFeature, s: Status| {
        let mut a = f.clone();
        a.status = s;
        (Some(f.clone()), a)
    };
    store
        .commit(&change(
            "confirm",
            vec![with(lanes[0], Status::Confirmed), with(lanes[1], Status::Confirmed), {
                // The corrected one also gets a subtype and a lane assignment from the operator.
                let (b, mut a) = with(lanes[2], Status::Corrected);
                a.attributes.insert("subtype".into(), "edge".into());
                a.attributes.insert("lane".into(), "L2".into());
                (b, a)
            }],
        ))
        .unwrap();
    store.commit(&change("reject", vec![with(lanes[3], Status::Rejected)])).unwrap();
    drop(store);
    let p = path.to_str().unwrap();

    // Shapefiles of the confirmed and corrected features, with the log as CSV beside them.
    let shp = dir.path().join("shp");
    let out = roadcode_bin(&[
        "export",
        dir.path().to_str().unwrap(),
        "--format",
        "shp",
        "--status",
        "confirmed,corrected",
        "--out",
        shp.to_str().unwrap(),
        "--log",
        "csv",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_has(&String::from_utf8_lossy(&out.stdout), "3 features (");
    let (info, err) = ogrinfo(&["-so", "-al"], &shp.join("lane_lines.shp"));
    assert!(!err.contains("Warning") && !err.contains("ERROR"), "{err}");
    assert_has(&info, "Geometry: 3D Line String\nFeature Count: 3\n");
    assert_has(&info, "fid: Integer64 (12.0)");
    assert_has(&info, "status: String (10.0)");
    assert_has(&info, "TWD97");
    let (rows, _) = ogrinfo(&["-q", "-al"], &shp.join("lane_lines.shp"));
    assert_has(&rows, &format!("fid (Integer64) = {}", lanes[2].id));
    assert_has(&rows, "status (String) = corrected");
    assert_has(&rows, "subtype (String) = edge");
    assert_has(&rows, "lane (String) = L2");
    assert!(!rows.contains(&format!("id (String) = {}\n", lanes[3].key)), "rejected feature exported");
    for layer in ["stop_lines", "arrows", "texts"] {
        assert!(shp.join(format!("{layer}.shp")).exists(), "empty layer {layer} written too");
        assert!(shp.join(format!("{layer}.prj")).exists() && shp.join(format!("{layer}.cpg")).exists());
    }
    let csv = std::fs::read_to_string(shp.join("edit_log.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "seq,action_id,time,operator,feature_id,action,reverts,before,after,comment");
    assert_eq!(lines.len(), 5);
    assert!(
        lines[4].starts_with(&format!("4,2,2024-05-01T10:00:00Z,alice,{},reject,,\"{{", lanes[3].id)),
        "{}",
        lines[4]
    );
    assert!(lines[4].ends_with(",checked against imagery"), "{}", lines[4]);

    // GeoJSON with the default statuses (all but rejected and deleted), log as JSON.
    let geojson = dir.path().join("map/features.geojson");
    let out = roadcode_bin(&["export", p, "--format", "geojson", "--out", geojson.to_str().unwrap(), "--log", "json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let file = roadcode::export::geojson::read(&geojson).unwrap();
    assert_eq!(file.candidates.len(), features.len() - 1);
    assert_eq!(file.crs.and_then(|c| c.epsg), Some(3826));
    let text = std::fs::read_to_string(&geojson).unwrap();
    assert_has(
        &text,
        &format!(
            r#"{{"fid":{},"status":"corrected","subtype":"edge","lane":"L2","id":"{}""#,
            lanes[2].id, lanes[2].key
        ),
    );
    let log: Vec<roadcode::review::LogEntry> =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("map/edit_log.json")).unwrap()).unwrap();
    assert_eq!(log.len(), 4);
    assert_eq!(log[3].after.status, Status::Rejected);

    // A clean GeoPackage of the confirmed features only: GDAL reads it, and it is a project.
    let gpkg = dir.path().join("confirmed.gpkg");
    let out =
        roadcode_bin(&["export", p, "--format", "gpkg", "--status", "confirmed", "--out", gpkg.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (info, err) = ogrinfo(&["-so", "-al"], &gpkg);
    assert!(!err.contains("Warning") && !err.contains("ERROR"), "{err}");
    assert_layer(&info, "lane_lines", "3D Line String", Some(2));
    assert_layer(&info, "stop_lines", "3D Polygon", Some(0));
    assert_layer(&info, "edit_log", "None", Some(0));
    let copy = GpkgStore::open_read_only(&gpkg).unwrap();
    assert_eq!(copy.features().unwrap().iter().map(|f| f.id).collect::<Vec<_>>(), vec![lanes[0].id, lanes[1].id]);
    assert!(copy.trajectory().unwrap().is_some());
    // Refusing to overwrite the project itself.
    let out = roadcode_bin(&["export", p, "--format", "gpkg", "--out", p]);
    assert_eq!(out.status.code(), Some(2));
    assert_has(&String::from_utf8_lossy(&out.stderr), "is the project itself");
}

#[test]
fn export_errors_are_one_line_with_exit_code_2() {
    let (dir, path) = project_copy();
    let p = path.to_str().unwrap();
    let out = roadcode_bin(&["export", p, "--format", "shp", "--status", "confirmd,rejected"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_has(&err, "unknown status `confirmd` (did you mean `confirmed`?)");
    assert_eq!(err.lines().count(), 1, "{err}");
    let text = dir.path().join("notes.txt");
    std::fs::write(&text, "hello").unwrap();
    let out = roadcode_bin(&["export", text.to_str().unwrap(), "--format", "geojson"]);
    assert_eq!(out.status.code(), Some(2));
    assert_has(&String::from_utf8_lossy(&out.stderr), "not a roadcode project");
    // A folder without a project.
    let out = roadcode_bin(&["export", dir.path().join("shp").to_str().unwrap(), "--log", "csv"]);
    assert_eq!(out.status.code(), Some(2));
    // Export works while a review holds the lock.
    let _review = GpkgStore::open(&path, "alice").unwrap();
    let out = roadcode_bin(&["export", p, "--log", "csv"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(dir.path().join("export/edit_log.csv").exists());
}
