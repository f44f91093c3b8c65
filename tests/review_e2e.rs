//! The review TUI end to end through the real binary in tmux (`send-keys`, `capture-pane`):
//! confirm three features, re-label one, move one with snapping, undo one, quit — then the
//! project database, the exported shapefile and the edit log hold exactly those changes. And a
//! crash test: `kill -9` after N actions, reopen: all N are there, the file passes
//! `PRAGMA integrity_check`, the stale lock is taken over and the queue resumes in place.
use roadcode::pipeline::{self, Profile, RulesIdentity, RunRequest};
use roadcode::project::GpkgStore;
use roadcode::review::{Status, Store};
use roadcode::rules::RuleSet;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A small junction run (scene + pipeline through the library), its folder.
fn demo_run(dir: &Path) -> PathBuf {
    let scene = dir.join("scene");
    let opts = roadcode::scene::SceneOptions { density_scale: 0.5, length_m: None };
    roadcode::scene::generate("junction", 3, &opts, &scene).unwrap();
    let path = root().join("rules/tw-motc.rules");
    let rules = RuleSet::load(&path).unwrap();
    let identity = RulesIdentity::of(&path, &rules);
    let out = dir.join("run");
    let req = RunRequest::new(
        &scene.join("cloud.laz"),
        &scene.join("trajectory.csv"),
        &out,
        Profile::load(&root().join("profiles/tw-default.toml")).unwrap(),
    );
    pipeline::run(&req, &rules, &identity).unwrap();
    assert!(out.join("project.gpkg").is_file());
    out
}

/// `tmux` with a known TERM: CI may run without one, and tmux needs it to start its server.
fn tmux() -> Command {
    let mut c = Command::new("tmux");
    c.env("TERM", "xterm-256color");
    c
}

/// A tmux server of the test's own (`-L`), so tests don't share sessions.
struct Tmux {
    socket: String,
}

impl Tmux {
    fn start(name: &str, command: &str) -> Tmux {
        let t = Tmux { socket: format!("roadcode-{name}-{}", std::process::id()) };
        let ok = tmux()
            .args(["-L", &t.socket, "new-session", "-d", "-s", "t", "-x", "120", "-y", "40", command])
            .status()
            .expect("tmux is installed (scripts/test.sh installs it)");
        assert!(ok.success());
        t
    }
    fn capture(&self) -> String {
        let o = tmux().args(["-L", &self.socket, "capture-pane", "-p", "-t", "t"]).output().unwrap();
        String::from_utf8_lossy(&o.stdout).into_owned()
    }
    fn wait_for(&self, text: &str) -> String {
        let start = Instant::now();
        loop {
            let s = self.capture();
            if s.contains(text) {
                return s;
            }
            assert!(start.elapsed() < Duration::from_secs(60), "timed out waiting for {text:?}; screen:\n{s}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    fn keys(&self, keys: &[&str]) {
        for k in keys {
            assert!(tmux().args(["-L", &self.socket, "send-keys", "-t", "t", k]).status().unwrap().success());
            std::thread::sleep(Duration::from_millis(30));
        }
    }
    /// Waits until the review screen is drawn with a selected feature in its side panel (a capture
    /// can catch the terminal between the title and the panel while the machine is busy).
    fn wait_selected(&self) -> String {
        let start = Instant::now();
        loop {
            let s = self.capture();
            if s.contains("roadcode review") && s.contains('#') {
                return s;
            }
            assert!(start.elapsed() < Duration::from_secs(60), "timed out waiting for a selection; screen:\n{s}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    /// Presses `n` and waits until the selection moved off `from`; returns the new id.
    fn next_from(&self, from: i64) -> i64 {
        self.keys(&["n"]);
        let start = Instant::now();
        loop {
            let s = self.capture();
            if s.contains('#') && selected_id(&s) != from {
                return selected_id(&s);
            }
            assert!(start.elapsed() < Duration::from_secs(60), "n did not move off {from}:\n{s}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    fn pane_pid(&self) -> Option<u32> {
        let o = tmux().args(["-L", &self.socket, "display", "-p", "-t", "t", "#{pane_pid}"]).output().ok()?;
        String::from_utf8_lossy(&o.stdout).trim().parse().ok()
    }
    fn alive(&self) -> bool {
        tmux().args(["-L", &self.socket, "has-session", "-t", "t"]).status().is_ok_and(|s| s.success())
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = tmux().args(["-L", &self.socket, "kill-server"]).stderr(std::process::Stdio::null()).status();
    }
}

fn review_command(run: &Path, extra: &str) -> String {
    format!(
        "exec env ROADCODE_TIME=2026-12-14T12:00:00Z {} review {} --operator e2e {extra} 2>{}/review.stderr",
        env!("CARGO_BIN_EXE_roadcode"),
        run.display(),
        run.display()
    )
}

/// The id of the selected feature from the side panel (`#12 stop_line`).
fn selected_id(screen: &str) -> i64 {
    let i = screen.find('#').expect("a selected feature");
    screen[i + 1..].chars().take_while(|c| c.is_ascii_digit()).collect::<String>().parse().unwrap()
}

#[test]
fn tmux_confirm_relabel_move_undo_quit_then_database_shapefile_and_log_agree() {
    let dir = tempfile::tempdir().unwrap();
    let run = demo_run(dir.path());
    let gpkg = run.join("project.gpkg");
    let before: Vec<_> = GpkgStore::open_read_only(&gpkg).unwrap().features().unwrap();

    let t = Tmux::start("e2e", &review_command(&run, ""));
    let mut confirmed = Vec::new();
    for _ in 0..3 {
        let s = t.wait_selected();
        let id = selected_id(&s);
        t.keys(&["c"]);
        t.wait_for(&format!("confirmed {id}"));
        confirmed.push(id);
    }
    // Re-label the selected feature as the first class of the menu that differs from its own.
    let s = t.capture();
    let relabelled = selected_id(&s);
    let old_class = before.iter().find(|f| f.id == relabelled).unwrap().class.clone();
    t.keys(&["r"]);
    let menu = t.wait_for("Re-label as");
    let (digit, new_class) = menu
        .lines()
        .filter_map(|l| {
            let i = l.find(|c: char| c.is_ascii_digit())?;
            let rest = &l[i..];
            let d = rest.chars().next()?;
            let name: String =
                rest[1..].trim_start().chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
            (rest[1..].starts_with(' ') && !name.is_empty() && name != old_class && menu.contains("Re-label"))
                .then_some((d, name))
        })
        .find(|(_, n)| {
            ["stop_line", "crosswalk_line", "guiding_line", "lane_line", "arrow", "text"].contains(&n.as_str())
        })
        .expect("a class in the menu");
    t.keys(&[&digit.to_string()]);
    t.wait_for(&format!("{relabelled} is now a {new_class}"));
    // Move the next feature one step (0.05 m) across the track with snapping.
    let moved = t.next_from(relabelled);
    t.keys(&["m", "Left", "Enter"]);
    t.wait_for(&format!("moved {moved}"));
    // A fourth confirm (on the next, untouched feature), then undo it.
    let undone = t.next_from(moved);
    t.keys(&["c"]);
    t.wait_for(&format!("confirmed {undone}"));
    t.keys(&["u"]);
    t.wait_for("undid confirm");
    t.keys(&["q"]);
    let start = Instant::now();
    while t.alive() && start.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(!t.alive(), "q quits and the tmux session closes");

    // The database holds exactly those changes.
    let store = GpkgStore::open_read_only(&gpkg).unwrap();
    let after = store.features().unwrap();
    assert_eq!(store.integrity_check().unwrap(), "ok");
    for f in &after {
        let b = before.iter().find(|x| x.id == f.id).unwrap();
        let expect = if confirmed.contains(&f.id) {
            Status::Confirmed
        } else if f.id == relabelled || f.id == moved {
            Status::Corrected
        } else {
            Status::Candidate
        };
        assert_eq!(
            f.status,
            expect,
            "feature {} (confirmed {confirmed:?}, relabelled {relabelled}, moved {moved}, undone {undone}); log {:?}",
            f.id,
            store.log().unwrap().iter().map(|e| (e.action.clone(), e.feature_id)).collect::<Vec<_>>()
        );
        if f.id == relabelled {
            assert_eq!(f.class, new_class);
        } else {
            assert_eq!(f.class, b.class);
        }
        if f.id == moved {
            assert_ne!(f.geometry, b.geometry, "the moved feature moved");
        } else if f.id != relabelled {
            assert_eq!(f.geometry, b.geometry, "feature {} kept its geometry", f.id);
        }
    }
    // The edit log: 3 confirms, relabel, move, confirm, undo — with before and after.
    let log = store.log().unwrap();
    let actions: Vec<&str> = log.iter().map(|e| e.action.as_str()).collect();
    assert_eq!(actions, ["confirm", "confirm", "confirm", "relabel", "move", "confirm", "undo"]);
    assert!(log.iter().all(|e| e.operator == "e2e" && e.time == "2026-12-14T12:00:00Z"));
    let mv = &log[4];
    assert_eq!(mv.feature_id, moved);
    assert_ne!(mv.before.as_ref().unwrap().geometry, mv.after.geometry);
    assert_eq!(log[6].before.as_ref().unwrap().status, Status::Confirmed);
    assert_eq!(log[6].after.status, Status::Candidate);

    // Export the reviewed map (confirmed + corrected) as shapefiles; read them back.
    let out = dir.path().join("export");
    let st = Command::new(env!("CARGO_BIN_EXE_roadcode"))
        .args(["export", run.to_str().unwrap(), "--format", "shp", "--status", "confirmed,corrected", "--out"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success());
    let mut exported: Vec<(i64, String, String)> = Vec::new();
    for entry in std::fs::read_dir(&out).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "shp") {
            let mut r = shapefile::Reader::from_path(&p).unwrap();
            for rec in r.iter_shapes_and_records() {
                let (_, rec) = rec.unwrap();
                let num = |k: &str| match rec.get(k) {
                    Some(shapefile::dbase::FieldValue::Numeric(Some(v))) => *v as i64,
                    other => panic!("{k}: {other:?}"),
                };
                let text = |k: &str| match rec.get(k) {
                    Some(shapefile::dbase::FieldValue::Character(Some(v))) => v.clone(),
                    other => panic!("{k}: {other:?}"),
                };
                exported.push((num("fid"), text("status"), text("class")));
            }
        }
    }
    exported.sort();
    let mut expected: Vec<(i64, String, String)> = after
        .iter()
        .filter(|f| matches!(f.status, Status::Confirmed | Status::Corrected))
        .map(|f| (f.id, f.status.as_str().to_string(), f.class.clone()))
        .collect();
    expected.sort();
    assert_eq!(exported, expected);
}

#[test]
fn kill_9_after_n_actions_loses_nothing_and_reopening_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let run = demo_run(dir.path());
    let gpkg = run.join("project.gpkg");
    let t = Tmux::start("crash", &review_command(&run, ""));
    let n = 5;
    let mut done = Vec::new();
    for k in 0..n {
        let s = t.wait_selected();
        let id = selected_id(&s);
        if k % 2 == 0 {
            t.keys(&["c"]);
            t.wait_for(&format!("confirmed {id}"));
        } else {
            t.keys(&["x"]);
            t.wait_for(&format!("rejected {id}"));
        }
        done.push(id);
    }
    let resume_at = selected_id(&t.wait_selected());
    let pid = t.pane_pid().expect("pane pid");
    assert!(Command::new("kill").args(["-9", &pid.to_string()]).status().unwrap().success());
    std::thread::sleep(Duration::from_millis(300));

    let store = GpkgStore::open_read_only(&gpkg).unwrap();
    assert_eq!(store.integrity_check().unwrap(), "ok");
    let log = store.log().unwrap();
    assert_eq!(log.len(), n, "every acknowledged action survived the kill");
    for (i, id) in done.iter().enumerate() {
        assert_eq!(log[i].feature_id, *id);
        let f = store.features().unwrap().into_iter().find(|f| f.id == *id).unwrap();
        assert_eq!(f.status, if i % 2 == 0 { Status::Confirmed } else { Status::Rejected });
    }
    drop(store);
    drop(t);
    // Reopen in a new terminal: the stale lock is taken over, the queue resumes where it was.
    let t = Tmux::start("crash2", &review_command(&run, ""));
    let s = t.wait_selected();
    assert_eq!(selected_id(&s), resume_at, "{s}");
    t.keys(&["q"]);
}

#[test]
fn a_second_reviewer_gets_a_lock_message_and_bad_inputs_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let run = demo_run(dir.path());
    let t = Tmux::start("lock", &review_command(&run, ""));
    t.wait_for("roadcode review");
    let o = Command::new(env!("CARGO_BIN_EXE_roadcode"))
        .args(["review", run.to_str().unwrap(), "--operator", "other"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("being reviewed by e2e"), "{err}");
    t.keys(&["q"]);

    // A SQLite database of another tool.
    let foreign = dir.path().join("other.gpkg");
    let c = rusqlite::Connection::open(&foreign).unwrap();
    c.execute_batch("CREATE TABLE t (a INTEGER); INSERT INTO t VALUES (1);").unwrap();
    drop(c);
    let o = Command::new(env!("CARGO_BIN_EXE_roadcode")).args(["review", foreign.to_str().unwrap()]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("other.gpkg") && err.lines().count() == 1, "{err}");
    // A missing raster cache is rebuilt (the bench path opens the project as review does).
    let _ = std::fs::remove_file(run.join("project.raster"));
    let o = Command::new(env!("CARGO_BIN_EXE_roadcode"))
        .args(["review", run.to_str().unwrap(), "--bench", "3"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(run.join("project.raster").is_file(), "the raster cache was rebuilt");
    assert!(String::from_utf8_lossy(&o.stdout).contains("frames at 200×60"));
    // A corrupt raster cache is rebuilt too, not a crash.
    std::fs::write(run.join("project.raster"), b"garbage").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_roadcode"))
        .args(["review", run.to_str().unwrap(), "--bench", "1"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Without markings.pcd, snapping takes the marking classes of the classified cloud.
    std::fs::remove_file(run.join("markings.pcd")).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_roadcode"))
        .args(["review", run.to_str().unwrap(), "--bench", "1"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("taking the snap points from"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // A read-only project: one line, exit 2, before any terminal set-up.
    let gpkg = run.join("project.gpkg");
    let mut perm = std::fs::metadata(&gpkg).unwrap().permissions();
    perm.set_readonly(true);
    std::fs::set_permissions(&gpkg, perm).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_roadcode")).args(["review", run.to_str().unwrap()]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("read-only") && err.lines().count() == 1, "{err}");
    #[allow(clippy::permissions_set_readonly_false)]
    {
        let mut perm = std::fs::metadata(&gpkg).unwrap().permissions();
        perm.set_readonly(false);
        std::fs::set_permissions(&gpkg, perm).unwrap();
    }
    // Not a terminal: a clear message, not a garbled screen.
    let o = Command::new(env!("CARGO_BIN_EXE_roadcode")).args(["review", run.to_str().unwrap()]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("needs a terminal"));
}
