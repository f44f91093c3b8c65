//! The rule files and processing profiles shipped inside the binary (`include_str!` of `rules/`
//! and `profiles/`), and the one lookup rule every `--rules` / `--profile` value goes through, so
//! an installed `roadcode` works from any folder and never picks up another checkout's files.
//!
//! Lookup of a value `V` given on the command line ([`Source::resolve`]):
//! 1. `builtin:NAME` always means the built-in `NAME` (the form `report.json` records);
//! 2. a value with a path separator or an extension (`rules/x.rules`, `./tw-default`, `p.toml`)
//!    always means that file;
//! 3. a bare word (`tw-motc`) means the file of that name when one exists in the working
//!    directory, else the built-in of that name; an unknown name is an error listing the
//!    built-in names (with a "did you mean").
//!
//! A profile's `rules = "…"` line is resolved by [`resolve_profile_rules`]: relative to the
//! profile file's folder for a profile file (as before), within the built-in set for a built-in
//! profile (`../rules/tw-motc.rules` → `builtin:tw-motc`).
use crate::error::{Error, Result};
use crate::rules::{CheckReport, RuleSet};
use serde::Serialize;
use std::path::{Component, Path, PathBuf};

/// Prefix of a built-in's label (`builtin:tw-motc`), in reports and accepted as input.
pub const BUILTIN_PREFIX: &str = "builtin:";

/// What a built-in file is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum AssetKind {
    Rules,
    Profile,
}

impl AssetKind {
    fn noun(self) -> &'static str {
        match self {
            AssetKind::Rules => "rule file",
            AssetKind::Profile => "profile",
        }
    }
}

/// One file embedded in the binary.
#[derive(Debug, PartialEq, Eq)]
pub struct Asset {
    pub kind: AssetKind,
    /// The name it is addressed by (`tw-motc`): the file stem.
    pub name: &'static str,
    /// Where it was embedded from, relative to the crate root (`rules/tw-motc.rules`). Rule
    /// diagnostics name this path, and the rule set's source hash is computed with it, so a
    /// built-in hashes exactly as the repository file loaded from the crate root.
    pub file: &'static str,
    pub text: &'static str,
}

impl Asset {
    /// `builtin:NAME`.
    pub fn label(&self) -> String {
        format!("{BUILTIN_PREFIX}{}", self.name)
    }

    /// blake3 of the text (what `b3sum` prints for the repository file).
    pub fn content_hash(&self) -> String {
        crate::util::hash_bytes(self.text.as_bytes())
    }
}

macro_rules! asset {
    ($kind:expr, $name:literal, $dir:literal, $ext:literal) => {
        Asset {
            kind: $kind,
            name: $name,
            file: concat!($dir, "/", $name, ".", $ext),
            text: include_str!(concat!("../", $dir, "/", $name, ".", $ext)),
        }
    };
}

/// Every built-in, rule files first, each kind sorted by name.
pub static ASSETS: &[Asset] = &[
    asset!(AssetKind::Rules, "it-cds", "rules", "rules"),
    asset!(AssetKind::Rules, "tw-motc", "rules", "rules"),
    asset!(AssetKind::Profile, "av2-sparse", "profiles", "toml"),
    asset!(AssetKind::Profile, "tw-default", "profiles", "toml"),
];

/// The built-in profile `run` and `demo` use without `--profile`.
pub const DEFAULT_PROFILE: &str = "tw-default";

/// The built-ins of one kind.
pub fn builtins(kind: AssetKind) -> impl Iterator<Item = &'static Asset> {
    ASSETS.iter().filter(move |a| a.kind == kind)
}

/// The built-in of that kind and name.
pub fn builtin(kind: AssetKind, name: &str) -> Option<&'static Asset> {
    builtins(kind).find(|a| a.name == name)
}

/// Names of the built-ins of one kind, sorted.
pub fn names(kind: AssetKind) -> Vec<&'static str> {
    builtins(kind).map(|a| a.name).collect()
}

/// The built-in by name, or the error naming every built-in of the kind.
pub fn builtin_or_error(kind: AssetKind, name: &str) -> Result<&'static Asset> {
    builtin(kind, name).ok_or_else(|| unknown_name(kind, name))
}

fn unknown_name(kind: AssetKind, name: &str) -> Error {
    let known = names(kind);
    let hint = crate::util::did_you_mean(name, &known).map(|s| format!(" (did you mean `{s}`?)")).unwrap_or_default();
    Error::usage(format!(
        "{} `{name}`: no such file, and no built-in {} of that name{hint}; built-in {}s: {}",
        kind.noun(),
        kind.noun(),
        kind.noun(),
        known.join(", ")
    ))
}

/// A value without a path separator and without an extension: may name a built-in.
pub fn is_bare_name(value: &Path) -> bool {
    let mut components = value.components();
    matches!((components.next(), components.next()), (Some(Component::Normal(_)), None))
        && value.extension().is_none()
        && !value.to_string_lossy().contains(['/', '\\'])
}

/// Where a rule file or profile comes from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Source {
    File(PathBuf),
    Builtin(&'static Asset),
}

impl Source {
    /// Resolves a command-line value (see the module doc for the rule).
    pub fn resolve(value: &Path, kind: AssetKind) -> Result<Source> {
        let text = value.to_string_lossy();
        if let Some(name) = text.strip_prefix(BUILTIN_PREFIX) {
            return builtin_or_error(kind, name).map(Source::Builtin);
        }
        if !is_bare_name(value) || value.exists() {
            return Ok(Source::File(value.to_path_buf()));
        }
        builtin_or_error(kind, &text).map(Source::Builtin)
    }

    /// `builtin:NAME` or the path as given: what reports record.
    pub fn label(&self) -> String {
        match self {
            Source::File(p) => p.display().to_string(),
            Source::Builtin(a) => a.label(),
        }
    }

    /// The label as a path (for the fields of the run identity, which hold paths).
    pub fn label_path(&self) -> PathBuf {
        match self {
            Source::File(p) => p.clone(),
            Source::Builtin(a) => PathBuf::from(a.label()),
        }
    }

    /// The text: the file read from disk, or the embedded text.
    pub fn read(&self) -> Result<String> {
        match self {
            Source::File(p) => std::fs::read_to_string(p).map_err(|e| Error::io(p, e)),
            Source::Builtin(a) => Ok(a.text.to_string()),
        }
    }

    /// A file stem for default output names (`rules doc`).
    pub fn stem(&self) -> String {
        match self {
            Source::File(p) => p.file_stem().unwrap_or_default().to_string_lossy().into_owned(),
            Source::Builtin(a) => a.name.to_string(),
        }
    }
}

/// Compiles a rule file from either source. Built-ins are self-contained (no includes; the
/// test `builtin_rules_compile_standalone` holds them to it).
pub fn load_rules(source: &Source) -> Result<RuleSet> {
    match source {
        Source::File(p) => RuleSet::load(p),
        Source::Builtin(a) => RuleSet::compile_str(a.file, a.text),
    }
}

/// `rules check` of either source.
pub fn check_rules(source: &Source) -> Result<CheckReport> {
    match source {
        Source::File(p) => crate::rules::check::check_file(p),
        Source::Builtin(a) => {
            let out = crate::rules::compile_str_diagnostics(a.file, a.text);
            Ok(match (&out.rules, out.has_errors()) {
                (Some(r), false) => crate::rules::check(r),
                _ => CheckReport { diagnostics: out.diagnostics, sources: out.sources },
            })
        }
    }
}

/// Resolves the `rules = "…"` value of a profile.
///
/// - `builtin:NAME` is the built-in `NAME` wherever the profile comes from.
/// - A profile file: an absolute path as is; a relative one against the profile's folder (as
///   before); a bare word naming no file there is the built-in of that name.
/// - A built-in profile: an absolute path as is; otherwise the value's file stem must name a
///   built-in rule file (`../rules/tw-motc.rules` → `builtin:tw-motc`), so a built-in profile
///   never reads a rule file from the disk by accident.
///
/// Returns the path to load (a file, or the `builtin:NAME` label).
pub fn resolve_profile_rules(value: &str, profile: &Source) -> Result<PathBuf> {
    let rel = PathBuf::from(value);
    if let Some(name) = value.strip_prefix(BUILTIN_PREFIX) {
        return builtin_or_error(AssetKind::Rules, name).map(|a| PathBuf::from(a.label()));
    }
    if rel.is_absolute() {
        return Ok(rel);
    }
    match profile {
        Source::File(p) => {
            let beside = p.parent().unwrap_or(Path::new(".")).join(&rel);
            if is_bare_name(&rel) && !beside.exists() {
                return builtin(AssetKind::Rules, value).map(|a| PathBuf::from(a.label())).ok_or_else(|| {
                    let hint = crate::util::did_you_mean(value, &names(AssetKind::Rules))
                        .map(|s| format!(" (did you mean `{s}`?)"))
                        .unwrap_or_default();
                    Error::option(
                        format!("{} [profile]", p.display()),
                        "rules",
                        format!(
                            "`{value}`: no file {} and no built-in rule file of that name{hint}; built-in rule files: {}",
                            beside.display(),
                            names(AssetKind::Rules).join(", ")
                        ),
                    )
                });
            }
            Ok(beside)
        }
        Source::Builtin(a) => {
            let stem = rel.file_stem().unwrap_or_default().to_string_lossy();
            builtin(AssetKind::Rules, &stem).map(|r| PathBuf::from(r.label())).ok_or_else(|| {
                Error::option(
                    format!("{} [profile]", a.label()),
                    "rules",
                    format!("`{value}` names no built-in rule file ({})", names(AssetKind::Rules).join(", ")),
                )
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bare_names_are_words_without_separator_or_extension() {
        assert!(is_bare_name(Path::new("tw-motc")));
        assert!(!is_bare_name(Path::new("tw-motc.rules")));
        assert!(!is_bare_name(Path::new("rules/tw-motc")));
        assert!(!is_bare_name(Path::new("./tw-motc")));
        assert!(!is_bare_name(Path::new("/tw-motc")));
        assert!(!is_bare_name(Path::new("..")));
    }

    #[test]
    fn names_resolve_to_builtins_and_paths_to_files() {
        let s = Source::resolve(Path::new("tw-motc"), AssetKind::Rules).unwrap();
        assert_eq!(s.label(), "builtin:tw-motc");
        let s = Source::resolve(Path::new("builtin:tw-default"), AssetKind::Profile).unwrap();
        assert_eq!(s, Source::Builtin(builtin(AssetKind::Profile, "tw-default").unwrap()));
        let s = Source::resolve(Path::new("somewhere/tw-motc.rules"), AssetKind::Rules).unwrap();
        assert_eq!(s, Source::File(PathBuf::from("somewhere/tw-motc.rules")));
        let e = Source::resolve(Path::new("tw-motcc"), AssetKind::Rules).unwrap_err().to_string();
        assert!(e.contains("did you mean `tw-motc`") && e.contains("it-cds, tw-motc"), "{e}");
        // A profile name is not a rule-file name.
        assert!(Source::resolve(Path::new("tw-default"), AssetKind::Rules).is_err());
    }

    #[test]
    fn builtin_rules_compile_standalone() {
        for a in builtins(AssetKind::Rules) {
            let rules = load_rules(&Source::Builtin(a)).unwrap_or_else(|e| panic!("{}: {e}", a.name));
            assert_eq!(rules.sources().files.len(), 1, "{} must not include other files", a.name);
        }
    }

    #[test]
    fn builtin_profiles_name_builtin_rules() {
        for a in builtins(AssetKind::Profile) {
            let p = crate::pipeline::Profile::from_source(&Source::Builtin(a)).unwrap();
            let rules = p.rules.unwrap().display().to_string();
            assert!(rules.starts_with(BUILTIN_PREFIX), "{}: {rules}", a.name);
        }
    }
}
