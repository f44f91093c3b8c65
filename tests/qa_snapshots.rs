//! QA snapshots of the shipped standards over the sample scenes: for each rule file and each
//! preset, the per-class counts and a table of published features; and a differential snapshot
//! of an edited standard (`rules::diff` over a preset run). The workflow is `docs/qa-snapshots.md`;
//! regenerate with `INSTA_UPDATE=always cargo test --test qa_snapshots` (or `cargo insta review`).
//!
//! Scenes are generated in-process at half density (the highway cut to 300 m) so a debug build on
//! two cores stays within a few minutes; each scene is built once and each (scene, rule file) run
//! once, shared between tests through `OnceLock`s.
use roadcode::features::registry::idx;
use roadcode::model::Candidate;
use roadcode::pipeline::{self, Profile, RulesIdentity, RunRequest};
use roadcode::rules::RuleSet;
use roadcode::scene::{self, SceneOptions};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const SEED: u64 = 7;
const DENSITY: f64 = 0.5;
const HIGHWAY_LENGTH_M: f64 = 300.0;
/// Rows of the feature table per output class (in along-track order).
const ROWS_PER_CLASS: usize = 6;

fn root(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

fn snapshot(name: &str, text: &str) {
    insta::with_settings!({
        snapshot_path => concat!(env!("CARGO_MANIFEST_DIR"), "/snapshots/qa"),
        prepend_module_to_snapshot => false,
        omit_expression => true,
    }, {
        insta::assert_snapshot!(name, text);
    });
}

/// A sample scene written once as LAS + trajectory CSV into a temporary folder.
struct SceneFiles {
    _dir: tempfile::TempDir,
    cloud: PathBuf,
    trajectory: PathBuf,
    points: usize,
}

fn scene_files(preset: &'static str) -> &'static SceneFiles {
    static JUNCTION: OnceLock<SceneFiles> = OnceLock::new();
    static HIGHWAY: OnceLock<SceneFiles> = OnceLock::new();
    static CURVE: OnceLock<SceneFiles> = OnceLock::new();
    let cell = match preset {
        "junction" => &JUNCTION,
        "highway" => &HIGHWAY,
        "curve" => &CURVE,
        other => panic!("no preset {other} in this test"),
    };
    cell.get_or_init(|| {
        let opts = SceneOptions { density_scale: DENSITY, length_m: (preset == "highway").then_some(HIGHWAY_LENGTH_M) };
        let s = scene::build(preset, SEED, &opts).unwrap();
        let dir = tempfile::tempdir().unwrap();
        // Uncompressed LAS: the test measures the pipeline, not LAZ.
        let cloud = dir.path().join("cloud.las");
        let trajectory = dir.path().join("trajectory.csv");
        roadcode::io::las::write(&cloud, &s.cloud).unwrap();
        std::fs::write(&trajectory, s.trajectory.to_csv()).unwrap();
        SceneFiles { _dir: dir, cloud, trajectory, points: s.cloud.len() }
    })
}

/// One pipeline run of a preset under a shipped rule file.
struct Run {
    _dir: tempfile::TempDir,
    out: PathBuf,
    rules: RuleSet,
    candidates: Vec<Candidate>,
    points: usize,
}

fn run(preset: &'static str, rules_file: &'static str) -> &'static Run {
    static RUNS: OnceLock<BTreeMap<(&str, &str), OnceLock<Run>>> = OnceLock::new();
    let runs = RUNS.get_or_init(|| {
        let mut m = BTreeMap::new();
        for p in ["junction", "highway", "curve"] {
            for r in ["rules/tw-motc.rules", "rules/it-cds.rules"] {
                m.insert((p, r), OnceLock::new());
            }
        }
        m
    });
    runs[&(preset, rules_file)].get_or_init(|| {
        let files = scene_files(preset);
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run");
        let rules_path = root(rules_file);
        let rules = RuleSet::load(&rules_path).unwrap();
        let req = RunRequest::new(
            &files.cloud,
            &files.trajectory,
            &out,
            Profile::load(&root("profiles/tw-default.toml")).unwrap(),
        );
        let identity = RulesIdentity::of(&rules_path, &rules);
        let outcome = pipeline::run(&req, &rules, &identity).unwrap();
        Run { _dir: dir, out, rules, candidates: outcome.candidates, points: files.points }
    })
}

fn cm(v: f64) -> String {
    if v.is_finite() { format!("{v:.2}") } else { "-".into() }
}

/// Per-class counts (published features by output class, cluster records by rule-file class)
/// and a table of features: per output class the first few in along-track order.
fn report(preset: &str, r: &Run) -> String {
    let st = r.rules.standard();
    let records = roadcode::rules::diff::load_clusters(&r.out).unwrap();
    let mut s = format!(
        "scene {preset} seed {SEED} density {DENSITY}{}: {} points\nrules {} {}\n\n",
        if preset == "highway" { format!(" length {HIGHWAY_LENGTH_M} m") } else { String::new() },
        r.points,
        st.id,
        st.version
    );
    let mut published: BTreeMap<&str, usize> = BTreeMap::new();
    for c in &r.candidates {
        *published.entry(c.class.as_str()).or_default() += 1;
    }
    s.push_str(&format!("published features: {}\n", r.candidates.len()));
    for (k, n) in &published {
        s.push_str(&format!("  {k:<16} {n:>4}\n"));
    }
    let mut by_rule_class: BTreeMap<String, usize> = BTreeMap::new();
    for rec in &records {
        *by_rule_class.entry(rec.class.clone().unwrap_or_else(|| "none".into())).or_default() += 1;
    }
    s.push_str(&format!("\ncluster records by rule-file class: {}\n", records.len()));
    for (k, n) in &by_rule_class {
        s.push_str(&format!("  {k:<16} {n:>4}\n"));
    }
    s.push_str(&format!(
        "\n{:<16} {:<14} {:<28} {:<8} {:<7} {:>8} {:>8} {:>6}\n",
        "id", "class", "rule", "style", "color", "station", "length", "width"
    ));
    let mut shown: BTreeMap<&str, usize> = BTreeMap::new();
    for c in &r.candidates {
        let n = shown.entry(c.class.as_str()).or_default();
        *n += 1;
        if *n > ROWS_PER_CLASS {
            continue;
        }
        s.push_str(&format!(
            "{:<16} {:<14} {:<28} {:<8} {:<7} {:>8.1} {:>8} {:>6}\n",
            c.id,
            c.class.as_str(),
            c.rule,
            c.style.as_deref().unwrap_or("-"),
            c.color.as_deref().unwrap_or("-"),
            c.station,
            cm(c.length),
            cm(c.width)
        ));
    }
    s
}

/// What every run must satisfy whatever the tuning: the outputs agree with each other.
fn check_consistency(r: &Run) {
    let records = roadcode::rules::diff::load_clusters(&r.out).unwrap();
    let text = std::fs::read_to_string(r.out.join("features.geojson")).unwrap();
    let geojson: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(geojson["features"].as_array().unwrap().len(), r.candidates.len());
    let st = &r.rules.standard().id;
    for c in &r.candidates {
        assert!(c.rule.starts_with(&format!("{st}/")), "{} has rule {} outside {st}", c.id, c.rule);
    }
    // The records re-classified under the run's own rules give back the stored classes.
    for rec in &records {
        let f = roadcode::rules::diff::feature_vector(rec).unwrap();
        let again = r.rules.classify(&f).map(|d| r.rules.classes()[d.class].name.clone());
        assert_eq!(again, rec.class, "record {} re-classifies differently", rec.id);
    }
    // Every non-lane record that got a class published one footprint feature.
    let lane = |name: &str| {
        r.rules
            .class_index(name)
            .is_some_and(|i| r.rules.classes()[i].output == roadcode::model::MarkingClass::LaneLine)
    };
    let footprints = records.iter().filter(|x| x.class.as_deref().is_some_and(|c| !lane(c))).count();
    let published = r.candidates.iter().filter(|c| c.class != roadcode::model::MarkingClass::LaneLine).count();
    assert_eq!(footprints, published);
}

fn standard_snapshot(preset: &'static str, rules_file: &'static str, name: &str) {
    let r = run(preset, rules_file);
    check_consistency(r);
    snapshot(name, &report(preset, r));
}

#[test]
fn tw_motc_junction() {
    standard_snapshot("junction", "rules/tw-motc.rules", "tw_motc_junction");
}

#[test]
fn tw_motc_highway() {
    standard_snapshot("highway", "rules/tw-motc.rules", "tw_motc_highway");
}

#[test]
fn tw_motc_curve() {
    standard_snapshot("curve", "rules/tw-motc.rules", "tw_motc_curve");
}

#[test]
fn it_cds_junction() {
    standard_snapshot("junction", "rules/it-cds.rules", "it_cds_junction");
}

#[test]
fn it_cds_highway() {
    standard_snapshot("highway", "rules/it-cds.rules", "it_cds_highway");
}

#[test]
fn it_cds_curve() {
    standard_snapshot("curve", "rules/it-cds.rules", "it_cds_curve");
}

/// The QA pattern when a standard changes: edit a copy, diff it over a run, review the impact.
#[test]
fn differential_stop_line_min_width_tw_motc_junction() {
    let r = run("junction", "rules/tw-motc.rules");
    let source = std::fs::read_to_string(root("rules/tw-motc.rules")).unwrap();
    // A QA question: stop lines measured narrower than Art. 170's 30 cm (worn paint, sparse scans)
    // are lost; what would admitting 20 cm change?
    let (from, to) = ("const stop_w_min = 0.30 m", "const stop_w_min = 0.20 m");
    let edited = source.replacen(from, to, 1);
    assert_ne!(edited, source, "`{from}` is no longer in rules/tw-motc.rules: update the test's edit");
    let dir = tempfile::tempdir().unwrap();
    let new_path = dir.path().join("tw-motc-edited.rules");
    std::fs::write(&new_path, &edited).unwrap();
    // Includes resolve relative to the rule file; the shipped file has none, so a copy elsewhere compiles.
    let new = RuleSet::load(&new_path).unwrap();
    let records = roadcode::rules::diff::load_clusters(&r.out).unwrap();
    let d = roadcode::rules::diff(&r.rules, &new, &records, &r.out.join("clusters.json")).unwrap();

    assert_eq!(d.stored_mismatch, 0, "the run's own rules must give back its stored classes");
    assert_eq!(d.constants.len(), 1);
    assert_eq!(d.constants[0].name, "stop_w_min");
    assert_eq!((d.constants[0].old.as_deref(), d.constants[0].new.as_deref()), (Some("0.3 m"), Some("0.2 m")));
    // Both stop-line classes (across the track, and beside a crossing) read stop_w_min.
    let stop_classes = ["stop_line", "stop_line_at_crossing"];
    assert!(
        d.classes.iter().all(|c| stop_classes.contains(&c.class.as_str())),
        "only the stop-line classes read stop_w_min: {:?}",
        d.classes
    );
    // A wider stop-line band can only bring clusters into stop_line (old stop lines stay), and
    // only clusters whose width (plus the scan-line spacing) lies in the newly admitted band
    // [0.20 m - tol, 0.30 m - tol).
    let (new_lower, old_lower) = (0.20 - 0.05, 0.30 - 0.05);
    for c in &d.changes {
        assert!(c.to.as_deref().is_some_and(|t| stop_classes.contains(&t)), "{} went to {:?}", c.id, c.to);
        assert!(!c.from.as_deref().is_some_and(|f| stop_classes.contains(&f)), "{} was a stop line already", c.id);
        let rec = records.iter().find(|x| x.id == c.id).unwrap();
        // The rule reads `width + line_spacing >= stop_w_min - tol` (along-track resolution).
        let w = rec.features["width"].unwrap() + rec.features["line_spacing"].unwrap_or(0.0);
        assert!(
            (new_lower..old_lower).contains(&w),
            "{} has width + line spacing {w}, outside the admitted band",
            c.id
        );
    }
    let mut s = String::new();
    s.push_str(&format!("edit of rules/tw-motc.rules: `{from}` → `{to}`\n"));
    s.push_str("scene junction, records of the TW-MOTC run re-classified under both files\n\n");
    // Paths differ per machine; the report names the files by their base name.
    let mut d = d;
    d.old.file = "tw-motc.rules".into();
    d.new.file = "tw-motc-edited.rules".into();
    for l in &mut d.source {
        l.file = Path::new(&l.file).file_name().unwrap().to_string_lossy().into_owned();
    }
    s.push_str(&d.render_text(usize::MAX));
    s.push_str("\nchanged clusters, for review:\n");
    for c in &d.changes {
        let rec = records.iter().find(|x| x.id == c.id).unwrap();
        let f = roadcode::rules::diff::feature_vector(rec).unwrap();
        s.push_str(&format!(
            "  {} {}: width {} across {} along {} angle_to_track {}\n",
            c.id,
            c.kind.as_str(),
            cm(f.get(idx::WIDTH)),
            cm(f.get(idx::ACROSS)),
            cm(f.get(idx::ALONG)),
            cm(f.get(idx::ANGLE_TO_TRACK))
        ));
    }
    // Hashes change with every edit of the shipped file; the snapshot shows the edit itself.
    let s = s.replace(&d.old.hash[..12], "<old hash>").replace(&d.new.hash[..12], "<new hash>");
    snapshot("differential_stop_line_min_width", &s);
}
