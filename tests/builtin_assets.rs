//! The rule files and profiles built into the binary: a run from a folder without `rules/` or
//! `profiles/` works, the built-ins are the repository files byte for byte, names and paths
//! resolve as documented (src/assets.rs), and report.json says which one a run used.
use roadcode::assets::{ASSETS, AssetKind};
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A small survey shared by the cases (generated once per test process).
fn survey() -> &'static Path {
    static DIR: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let d = tempfile::tempdir().unwrap();
        let opts = roadcode::scene::SceneOptions { density_scale: 0.2, length_m: None };
        roadcode::scene::generate("junction", 3, &opts, d.path()).unwrap();
        d
    })
    .path()
}

/// Runs the binary in `dir`; returns (exit code, stdout, stderr).
fn roadcode(dir: &Path, args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_roadcode")).current_dir(dir).args(args).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `run --dry-run --format json` on the shared survey with extra arguments, from `dir`.
fn dry_run(dir: &Path, extra: &[&str]) -> serde_json::Value {
    let cloud = survey().join("cloud.laz");
    let traj = survey().join("trajectory.csv");
    let mut args = vec![
        "run",
        "--cloud",
        cloud.to_str().unwrap(),
        "--trajectory",
        traj.to_str().unwrap(),
        "--out",
        "out",
        "--dry-run",
        "--format",
        "json",
    ];
    args.extend_from_slice(extra);
    let (code, out, err) = roadcode(dir, &args);
    assert_eq!(code, 0, "{err}");
    serde_json::from_str(&out).unwrap()
}

/// The hash a rule file has when loaded from the crate root by its repository path.
fn repo_rules_hash(file: &str) -> String {
    let text = std::fs::read_to_string(root().join(file)).unwrap();
    roadcode::rules::RuleSet::compile_str(file, &text).unwrap().source_hash().to_string()
}

/// The tw-motc rule file with another version string, to tell a file from the built-in.
fn edited_rules(version: &str) -> String {
    let text = std::fs::read_to_string(root().join("rules/tw-motc.rules")).unwrap();
    let edited = text.replace("version \"2024-07\"", &format!("version \"{version}\""));
    assert_ne!(edited, text, "rules/tw-motc.rules no longer has version \"2024-07\": update the test");
    edited
}

#[test]
fn a_run_from_a_folder_without_rules_or_profiles_uses_the_builtins() {
    let dir = tempfile::tempdir().unwrap();
    let cloud = survey().join("cloud.laz");
    let traj = survey().join("trajectory.csv");
    let (code, _, err) = roadcode(
        dir.path(),
        &[
            "run",
            "--cloud",
            cloud.to_str().unwrap(),
            "--trajectory",
            traj.to_str().unwrap(),
            "--out",
            "run",
            "--no-cache",
            "-q",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("run/report.json")).unwrap()).unwrap();
    assert_eq!(report["rules"]["path"], "builtin:tw-motc");
    assert_eq!(report["rules"]["id"], "TW-MOTC");
    assert_eq!(report["rules"]["hash"], repo_rules_hash("rules/tw-motc.rules"));
    assert_eq!(report["profile"]["path"], "builtin:tw-default");
    assert_eq!(report["profile"]["rules"], "builtin:tw-motc");
    assert_eq!(report["profile"]["hash"], roadcode::util::hash_file(&root().join("profiles/tw-default.toml")).unwrap());
    assert!(report["features"].as_u64().unwrap() > 0, "the built-in rules classify: {report}");
}

#[test]
fn every_builtin_is_its_repository_file_and_every_repository_file_is_built_in() {
    for a in ASSETS {
        let path = root().join(a.file);
        assert_eq!(a.text, std::fs::read_to_string(&path).unwrap(), "{} differs from {}", a.name, a.file);
        assert_eq!(a.content_hash(), roadcode::util::hash_file(&path).unwrap(), "{}", a.name);
    }
    for (dir, ext) in [("rules", "rules"), ("profiles", "toml")] {
        for entry in std::fs::read_dir(root().join(dir)).unwrap() {
            let p = entry.unwrap().path();
            if p.extension().is_some_and(|e| e == ext) {
                let file = format!("{dir}/{}", p.file_name().unwrap().to_string_lossy());
                assert!(ASSETS.iter().any(|a| a.file == file), "{file} is not built in (src/assets.rs)");
            }
        }
    }
    // `rules list` states the hashes a report would carry.
    let (code, out, err) = roadcode(&root(), &["rules", "list", "--format", "json"]);
    assert_eq!(code, 0, "{err}");
    let list: Vec<serde_json::Value> = serde_json::from_str(&out).unwrap();
    assert_eq!(list.len(), ASSETS.len());
    for e in &list {
        let file = e["file"].as_str().unwrap();
        let expected = if e["kind"] == "rules" {
            repo_rules_hash(file)
        } else {
            roadcode::util::hash_file(&root().join(file)).unwrap()
        };
        assert_eq!(e["hash"], expected, "{file}");
        assert_eq!(e["content_hash"], roadcode::util::hash_file(&root().join(file)).unwrap(), "{file}");
    }
    let tw = list.iter().find(|e| e["name"] == "tw-motc").unwrap();
    assert_eq!((tw["id"].as_str(), tw["version"].as_str()), (Some("TW-MOTC"), Some("2024-07")));
    let (code, text, _) = roadcode(&root(), &["rules", "list"]);
    assert_eq!(code, 0);
    for a in ASSETS {
        assert!(text.contains(a.name) && text.contains(a.file), "{} missing in:\n{text}", a.name);
    }
}

#[test]
fn rules_show_prints_the_builtin_text() {
    let dir = tempfile::tempdir().unwrap();
    for a in ASSETS {
        for name in [a.name.to_string(), a.label()] {
            let (code, out, err) = roadcode(dir.path(), &["rules", "show", &name]);
            assert_eq!(code, 0, "{err}");
            assert_eq!(out, std::fs::read_to_string(root().join(a.file)).unwrap(), "{name}");
        }
    }
    let (code, _, err) = roadcode(dir.path(), &["rules", "show", "it-cd"]);
    assert_eq!(code, 2);
    assert!(err.contains("did you mean `it-cds`") && err.contains("tw-default"), "{err}");
}

#[test]
fn an_unknown_name_exits_2_and_lists_the_builtins() {
    let dir = tempfile::tempdir().unwrap();
    let cloud = survey().join("cloud.laz");
    let traj = survey().join("trajectory.csv");
    let run = |extra: &[&str]| {
        let mut args =
            vec!["run", "--cloud", cloud.to_str().unwrap(), "--trajectory", traj.to_str().unwrap(), "--out", "out"];
        args.extend_from_slice(extra);
        roadcode(dir.path(), &args)
    };
    let (code, _, err) = run(&["--profile", "tw-defualt"]);
    assert_eq!(code, 2, "{err}");
    assert_eq!(err.lines().count(), 1, "one line: {err}");
    assert!(err.starts_with("roadcode: error: profile `tw-defualt`"), "{err}");
    assert!(err.contains("did you mean `tw-default`") && err.contains("av2-sparse, tw-default"), "{err}");
    let (code, _, err) = run(&["--rules", "zz-unknown"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("rule file `zz-unknown`") && err.contains("it-cds, tw-motc"), "{err}");
    assert!(!err.contains("did you mean"), "no suggestion for a far name: {err}");
    assert!(!dir.path().join("out/report.json").exists());
    for args in [&["rules", "check", "tw-mot"][..], &["rules", "doc", "tw-mot", "--out", "-"]] {
        let (code, _, err) = roadcode(dir.path(), args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains("did you mean `tw-motc`"), "{args:?}: {err}");
    }
}

#[test]
fn an_explicit_path_wins_over_the_builtin() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("my")).unwrap();
    std::fs::write(dir.path().join("my/tw-motc.rules"), edited_rules("path-wins")).unwrap();
    let plan = dry_run(dir.path(), &["--rules", "my/tw-motc.rules"]);
    assert_eq!(plan["rules"]["path"], "my/tw-motc.rules");
    assert_eq!(plan["rules"]["version"], "path-wins");
    // A bare word that is a file in the working directory is that file ...
    std::fs::write(dir.path().join("tw-motc"), edited_rules("bare-file")).unwrap();
    let plan = dry_run(dir.path(), &["--rules", "tw-motc"]);
    assert_eq!(
        (plan["rules"]["path"].as_str(), plan["rules"]["version"].as_str()),
        (Some("tw-motc"), Some("bare-file"))
    );
    // ... and `builtin:NAME` always the built-in.
    let plan = dry_run(dir.path(), &["--rules", "builtin:tw-motc"]);
    assert_eq!(plan["rules"]["path"], "builtin:tw-motc");
    assert_eq!(plan["rules"]["version"], "2024-07");
    // The repository's own profile file, by path, still names the repository's rule file.
    let profile = root().join("profiles/tw-default.toml");
    let plan = dry_run(dir.path(), &["--profile", profile.to_str().unwrap()]);
    assert_eq!(plan["profile"]["path"], profile.to_str().unwrap());
    let rules = PathBuf::from(plan["rules"]["path"].as_str().unwrap());
    assert_eq!(
        std::fs::canonicalize(rules).unwrap(),
        std::fs::canonicalize(root().join("rules/tw-motc.rules")).unwrap()
    );
    // Other subcommands take the same names and paths.
    let (code, out, err) = roadcode(dir.path(), &["rules", "check", "my/tw-motc.rules", "it-cds", "--format", "json"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("my/tw-motc.rules") && out.contains("rules/it-cds.rules"), "{out}");
}

#[test]
fn a_profile_file_resolves_its_rules_next_to_itself() {
    let dir = tempfile::tempdir().unwrap();
    let conf = dir.path().join("conf");
    std::fs::create_dir(&conf).unwrap();
    std::fs::write(conf.join("mine.rules"), edited_rules("beside-profile")).unwrap();
    std::fs::write(conf.join("p.toml"), "[profile]\nrules = \"mine.rules\"\n[voxel]\nedge = 0.06\n").unwrap();
    // Run from the parent folder: the rule file is found beside the profile, not here.
    let plan = dry_run(dir.path(), &["--profile", "conf/p.toml"]);
    assert_eq!(plan["rules"]["version"], "beside-profile");
    assert_eq!(plan["rules"]["path"], "conf/mine.rules");
    assert_eq!(plan["plan"]["stages"]["voxel"]["values"]["edge"], 0.06);
    // A bare name with no file beside the profile is a built-in rule file.
    std::fs::write(conf.join("q.toml"), "[profile]\nrules = \"it-cds\"\n").unwrap();
    let plan = dry_run(dir.path(), &["--profile", "conf/q.toml"]);
    assert_eq!(plan["rules"]["path"], "builtin:it-cds");
    assert_eq!(plan["rules"]["id"], "IT-CDS");
    std::fs::write(conf.join("r.toml"), "[profile]\nrules = \"it-cdz\"\n").unwrap();
    let cloud = survey().join("cloud.laz");
    let traj = survey().join("trajectory.csv");
    let (code, _, err) = roadcode(
        dir.path(),
        &[
            "run",
            "--cloud",
            cloud.to_str().unwrap(),
            "--trajectory",
            traj.to_str().unwrap(),
            "--out",
            "out",
            "--profile",
            "conf/r.toml",
        ],
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("conf/r.toml [profile]") && err.contains("did you mean `it-cds`"), "{err}");
}

#[test]
fn help_names_the_builtin_defaults() {
    let (code, out, _) = roadcode(&root(), &["run", "--help"]);
    assert_eq!(code, 0);
    let out = out.split_whitespace().collect::<Vec<_>>().join(" ");
    assert!(out.contains("[default: tw-default]") && out.contains("NAME|FILE"), "{out}");
    let (_, out, _) = roadcode(&root(), &["rules", "--help"]);
    for sub in ["list", "show", "check", "explain", "diff", "doc"] {
        assert!(out.contains(sub), "`{sub}` missing in rules --help:\n{out}");
    }
    let names = roadcode::assets::names(AssetKind::Rules);
    assert_eq!(names, ["it-cds", "tw-motc"]);
}
