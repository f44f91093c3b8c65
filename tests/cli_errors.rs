//! Bad input through the real binary: a one-line error naming the file and the field, exit
//! code 2, no panic, and no partial output left behind.
use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_roadcode"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

/// A small valid survey shared by the cases (generated once per test process).
fn survey() -> &'static Path {
    static DIR: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let d = tempfile::tempdir().unwrap();
        let opts = roadcode::scene::SceneOptions { density_scale: 0.3, length_m: None };
        roadcode::scene::generate("junction", 3, &opts, d.path()).unwrap();
        d
    })
    .path()
}

/// Runs `roadcode run` with the given cloud/trajectory/extra args; returns (code, stderr, out dir).
fn run(cloud: &Path, traj: &Path, extra: &[&str]) -> (i32, String, PathBuf) {
    let out = tempfile::tempdir().unwrap().keep();
    let o = bin()
        .args(["run", "--cloud"])
        .arg(cloud)
        .arg("--trajectory")
        .arg(traj)
        .arg("--out")
        .arg(&out)
        .args(extra)
        .output()
        .unwrap();
    (o.status.code().unwrap_or(-1), String::from_utf8_lossy(&o.stderr).into_owned(), out)
}

fn assert_clean_error(code: i32, stderr: &str, out: &Path, must_contain: &[&str]) {
    assert_eq!(code, 2, "exit code; stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    let first = stderr.lines().next().unwrap_or_default();
    assert!(first.starts_with("roadcode: error: "), "{stderr}");
    for m in must_contain {
        assert!(first.contains(m), "`{m}` missing in: {first}");
    }
    let left: Vec<_> = std::fs::read_dir(out).map(|d| d.map(|e| e.unwrap().file_name()).collect()).unwrap_or_default();
    assert!(
        left.iter()
            .all(|n| n != "features.geojson" && n != "report.json" && !n.to_string_lossy().starts_with(".staging")),
        "partial output: {left:?}"
    );
}

#[test]
fn truncated_laz_names_the_file() {
    let s = survey();
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("cut.laz");
    let bytes = std::fs::read(s.join("cloud.laz")).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
    let (code, err, out) = run(&bad, &s.join("trajectory.csv"), &["--no-cache"]);
    assert_clean_error(code, &err, &out, &["cut.laz", "truncated"]);
}

#[test]
fn a_las_with_zero_points_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.las");
    let mut c = roadcode::model::PointCloud::with_origin([302000.0, 2770000.0, 0.0]);
    c.crs = Some(roadcode::model::Crs::from_epsg(3826));
    roadcode::io::las::write(&empty, &c).unwrap();
    let (code, err, out) = run(&empty, &survey().join("trajectory.csv"), &[]);
    assert_clean_error(code, &err, &out, &["empty.las", "no points"]);
}

fn write_traj(name: &str, edit: impl Fn(&str) -> String) -> PathBuf {
    let text = std::fs::read_to_string(survey().join("trajectory.csv")).unwrap();
    let p = tempfile::tempdir().unwrap().keep().join(name);
    std::fs::write(&p, edit(&text)).unwrap();
    p
}

#[test]
fn nan_and_non_monotonic_times_name_the_line_and_field() {
    let nan = write_traj("nan.csv", |t| {
        let mut lines: Vec<String> = t.lines().map(str::to_string).collect();
        let f: Vec<&str> = lines[5].split(',').collect();
        lines[5] = std::iter::once("NaN").chain(f[1..].iter().copied()).collect::<Vec<_>>().join(",");
        lines.join("\n")
    });
    let (code, err, out) = run(&survey().join("cloud.laz"), &nan, &[]);
    assert_clean_error(code, &err, &out, &["nan.csv", "line 6", "time"]);

    let back = write_traj("back.csv", |t| {
        let mut lines: Vec<String> = t.lines().map(str::to_string).collect();
        lines.swap(7, 8);
        lines.join("\n")
    });
    let (code, err, out) = run(&survey().join("cloud.laz"), &back, &[]);
    assert_clean_error(code, &err, &out, &["back.csv", "time", "does not increase"]);
}

#[test]
fn a_trajectory_elsewhere_does_not_overlap() {
    let far = write_traj("far.csv", |t| {
        let mut out = Vec::new();
        for (i, l) in t.lines().enumerate() {
            if i == 0 {
                out.push(l.to_string());
                continue;
            }
            let mut f: Vec<String> = l.split(',').map(str::to_string).collect();
            f[1] = format!("{:.3}", f[1].parse::<f64>().unwrap() + 50_000.0);
            out.push(f.join(","));
        }
        out.join("\n")
    });
    let (code, err, out) = run(&survey().join("cloud.laz"), &far, &[]);
    assert_clean_error(code, &err, &out, &["far.csv", "does not overlap"]);
}

#[test]
fn an_unknown_profile_option_names_the_table_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let profile = dir.path().join("p.toml");
    let rules = Path::new(env!("CARGO_MANIFEST_DIR")).join("rules/tw-motc.rules");
    std::fs::write(&profile, format!("[profile]\nrules = {:?}\n[voxel]\nedgee = 0.05\n", rules.display().to_string()))
        .unwrap();
    let (code, err, out) =
        run(&survey().join("cloud.laz"), &survey().join("trajectory.csv"), &["--profile", profile.to_str().unwrap()]);
    assert_clean_error(code, &err, &out, &["p.toml [voxel]", "edgee", "did you mean `edge`"]);
    let (code, err, out) =
        run(&survey().join("cloud.laz"), &survey().join("trajectory.csv"), &["--set", "cluster.tolerence=0.1"]);
    assert_clean_error(code, &err, &out, &["tolerence", "did you mean `tolerance`"]);
}

#[test]
fn a_crs_flag_that_contradicts_the_file_is_an_error() {
    let (code, err, out) = run(&survey().join("cloud.laz"), &survey().join("trajectory.csv"), &["--crs", "EPSG:32651"]);
    assert_clean_error(code, &err, &out, &["cloud.laz", "CRS", "EPSG:3826", "EPSG:32651"]);
    let (code, err, out) = run(&survey().join("cloud.laz"), &survey().join("trajectory.csv"), &["--crs", "EPSG:nope"]);
    assert_clean_error(code, &err, &out, &["--crs"]);
}

#[test]
fn dry_run_validates_without_writing() {
    let (code, err, out) =
        run(&survey().join("cloud.laz"), &survey().join("trajectory.csv"), &["--dry-run", "--format", "json"]);
    assert_eq!(code, 0, "{err}");
    assert!(std::fs::read_dir(&out).unwrap().next().is_none(), "dry run wrote files");
}

#[test]
fn unknown_subcommand_and_stage_exit_2() {
    let o = bin().arg("frobnicate").output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let o = bin().args(["step", "voxle", "-i", "a.las", "-o", "b.las"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("did you mean `voxel`"));
}

#[test]
fn a_json_report_to_a_reader_that_hung_up_ends_without_a_panic() {
    use std::process::Stdio;
    // `roadcode steps --format json | true`: the reader is gone before the report is written.
    let mut child =
        bin().args(["steps", "--format", "json"]).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(out.status.code(), Some(0), "{stderr}");
}

#[test]
fn rules_calibrate_fits_knots_and_names_a_bad_report() {
    let dir = tempfile::tempdir().unwrap();
    // 60 lane-line predictions: the low-confidence third half right, the rest all right.
    let preds: Vec<String> = (0..60)
        .map(|i| {
            let c = 0.5 + 0.008 * i as f64;
            let ok = i >= 20 || i % 2 == 0;
            format!(r#"{{"id":"p{i}","class":"lane_line","confidence":{c},"correct":{ok}}}"#)
        })
        .collect();
    let good = dir.path().join("eval.json");
    std::fs::write(&good, format!(r#"{{"reliability":{{"predictions":[{}]}}}}"#, preds.join(","))).unwrap();
    let out = bin().args(["rules", "calibrate", "--min-block", "20"]).arg(&good).output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("lane_line (60 predictions): calibrate 0.5 -> 0.5, 0.652 -> 0.5, 0.66 -> 0.976, 0.972 -> 0.976"),
        "{text}"
    );
    // The knots compile as a clause.
    let clause = text.lines().find(|l| l.starts_with("lane_line")).unwrap().split(": ").nth(1).unwrap();
    let src = format!("standard \"T\" version \"1\"\nclass lane_line {{\n  when length > 1 m\n  {clause}\n}}\n");
    roadcode::rules::RuleSet::compile_str("t.rules", &src).unwrap();
    // A file that is no eval report: exit 2, named.
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"overall\": 1}").unwrap();
    let out = bin().args(["rules", "calibrate"]).arg(&bad).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.json") && err.contains("reliability.predictions"), "{err}");
}
