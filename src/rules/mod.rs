//! The rule language: national marking standards written as rule files, compiled once into a
//! flat program and evaluated per cluster millions of times.
//!
//! `parser` (pest → typed AST) → `compile` (includes/extends, names, units, constants →
//! `eval`'s program) → `classify`/`derive` (the pipeline's hot path). Around it: `diag`
//! (codespan-reporting text and JSON diagnostics), `check` (interval analysis over feature
//! ranges), `explain` (why a feature vector got its class), `diff` (change impact of an edit over a
//! run's cached clusters), `doc` (Markdown summary) and
//! `annotate` (seed 004's path annotation). Reference: `docs/rule-language.md`.
pub mod annotate;
pub mod ast;
pub mod check;
pub mod compile;
pub mod diag;
pub mod diff;
pub mod doc;
pub mod eval;
pub mod explain;
pub mod parser;
pub mod units;

use crate::error::{Error, Result};
use crate::features::FeatureVector;
use std::path::Path;
use std::sync::Arc;

pub use annotate::{Annotation, AnnotationProgram, Evidence, PathNode};
pub use check::{CheckReport, check};
pub use diag::{Diag, JsonDiag, Severity, SourceMap};
pub use diff::{RuleDiff, diff};
pub use doc::render_doc;
pub use explain::{ClassExplain, Explanation, TermExplain, explain};

/// The standard a rule file encodes.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Standard {
    pub id: String,
    pub title: String,
    pub version: String,
    pub sources: Vec<String>,
}

/// One class of a rule set, as the pipeline publishes it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ClassInfo {
    /// Rule-file class name, e.g. "edge_line".
    pub name: String,
    /// Output class it publishes as, e.g. LaneLine.
    pub output: crate::model::MarkingClass,
    pub layer: String,
    /// Stable id used in outputs, e.g. "TW-MOTC/lane_line".
    pub rule_id: String,
}

/// A class's `group within D max L x W` clause, in metres: after classification, pieces of the
/// class whose footprints lie within `within` of each other are parts of one marking and join
/// (transitively, closest first) while the group's oriented box stays within `max_length` ×
/// `max_width`; the union is classified again and kept only when it comes out as the same class
/// (`classify::group`, `docs/rule-language.md`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct GroupSpec {
    /// Largest clear distance between two members' footprints (m).
    pub within: f64,
    /// Longer side of the largest group box (m).
    pub max_length: f64,
    /// Shorter side of the largest group box (m).
    pub max_width: f64,
}

/// The class a feature vector was given.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// Index into `RuleSet::classes()`.
    pub class: usize,
    /// 0..1, from the margins by which the predicate held (see `docs/rule-language.md`).
    pub confidence: f64,
}

/// A compiled rule file (with its includes and base). Cheap to clone; `Send + Sync`.
#[derive(Clone)]
pub struct RuleSet {
    inner: Arc<compile::Compiled>,
    map: Arc<SourceMap>,
    hash: String,
}

impl std::fmt::Debug for RuleSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RuleSet").field("standard", &self.inner.standard).field("classes", &self.inner.infos).finish()
    }
}

/// The outcome of compiling without failing: a rule set if there were no errors, and every
/// diagnostic (errors and compile-time warnings) with the sources they point into.
pub struct CompileOutput {
    pub rules: Option<RuleSet>,
    pub diagnostics: Vec<Diag>,
    pub sources: Arc<SourceMap>,
}

impl CompileOutput {
    pub fn has_errors(&self) -> bool {
        self.diagnostics.iter().any(|d| d.severity == Severity::Error)
    }
    /// All diagnostics rendered by codespan-reporting.
    pub fn render(&self) -> String {
        diag::render_text(&self.sources, &self.diagnostics)
    }
    /// All diagnostics as JSON (`--format json`).
    pub fn render_json(&self) -> String {
        render_diagnostics_json(&self.sources, &self.diagnostics)
    }
    fn into_result(self) -> Result<RuleSet> {
        if let (Some(r), false) = (&self.rules, self.has_errors()) {
            return Ok(r.clone());
        }
        let errors: Vec<&Diag> = self.diagnostics.iter().filter(|d| d.severity == Severity::Error).collect();
        let first = errors
            .first()
            .map(|d| diag::one_line(&self.sources, d))
            .unwrap_or_else(|| "rule file does not compile".into());
        let summary = if errors.len() > 1 { format!("{first} (+{} more)", errors.len() - 1) } else { first };
        let only_errors: Vec<Diag> = errors.into_iter().cloned().collect();
        Err(Error::Rules { summary, rendered: diag::render_text(&self.sources, &only_errors) })
    }
}

fn finish(loader: compile::Loader, compiled: Option<compile::Compiled>) -> CompileOutput {
    let mut diagnostics = loader.diags;
    let hash = {
        let mut all = Vec::new();
        for (name, src) in &loader.map.files {
            all.extend_from_slice(name.as_bytes());
            all.push(0);
            all.extend_from_slice(src.as_bytes());
            all.push(0);
        }
        crate::util::hash_bytes(&all)
    };
    let sources = Arc::new(loader.map);
    let rules = compiled.map(|c| {
        diagnostics.extend(c.warnings.iter().cloned());
        RuleSet { inner: Arc::new(c), map: sources.clone(), hash }
    });
    diag::sort(&mut diagnostics);
    CompileOutput { rules, diagnostics, sources }
}

/// Compiles a file from disk and returns every diagnostic (never fails; for `rules check`).
pub fn compile_file_diagnostics(path: &Path) -> Result<CompileOutput> {
    std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    let (loader, compiled) = compile::compile_path(path);
    if loader.map.files.is_empty() {
        return Err(Error::io(path, std::io::Error::other("cannot read the rule file")));
    }
    Ok(finish(loader, compiled))
}

/// Compiles a source held in memory and returns every diagnostic.
pub fn compile_str_diagnostics(name: &str, source: &str) -> CompileOutput {
    let (loader, compiled) = compile::compile_source(name, source);
    finish(loader, compiled)
}

/// Diagnostics as a JSON array (one object per diagnostic: severity, code, message, file,
/// line, column, end_line, end_column, start, end, label, hint, related).
pub fn render_diagnostics_json(sources: &SourceMap, diags: &[Diag]) -> String {
    serde_json::to_string_pretty(&diag::to_json(sources, diags)).unwrap_or_else(|_| "[]".into())
}

impl RuleSet {
    /// Loads and compiles a rule file; includes resolve relative to the including file.
    pub fn load(path: &Path) -> Result<RuleSet> {
        compile_file_diagnostics(path)?.into_result()
    }

    /// Compiles a source held in memory; `name` is used in diagnostics, includes resolve
    /// relative to the working directory.
    pub fn compile_str(name: &str, source: &str) -> Result<RuleSet> {
        compile_str_diagnostics(name, source).into_result()
    }

    pub fn standard(&self) -> &Standard {
        &self.inner.standard
    }

    /// blake3 of all sources (root, includes, base) with their names.
    pub fn source_hash(&self) -> &str {
        &self.hash
    }

    /// Classes in evaluation order (priority, then declaration).
    pub fn classes(&self) -> &[ClassInfo] {
        &self.inner.infos
    }

    /// Index of a class by rule-file name.
    pub fn class_index(&self, name: &str) -> Option<usize> {
        self.inner.infos.iter().position(|c| c.name == name)
    }

    /// The sources the rule set was compiled from (for locations in reports).
    pub fn sources(&self) -> &SourceMap {
        &self.map
    }

    /// Compile-time warnings (e.g. chain features in class predicates).
    pub fn warnings(&self) -> &[Diag] {
        &self.inner.warnings
    }

    /// The path-annotation program (seed 004), empty if the file declares no nodes.
    pub fn annotation(&self) -> &AnnotationProgram {
        &self.inner.annotation
    }

    /// The first class (in evaluation order) whose predicate holds, with its confidence.
    #[inline]
    pub fn classify(&self, f: &FeatureVector) -> Option<Decision> {
        let c = &*self.inner;
        for (i, class) in c.classes.iter().enumerate() {
            if class.pred.pred.holds(&c.terms, &c.code, &f.values) {
                let m = class.pred.pred.margin(&c.terms, &c.code, &f.values);
                let points = f.values[crate::features::registry::idx::POINTS];
                let confidence = eval::class_confidence(m, points, class.steepness, class.support, &class.calibration);
                return Some(Decision { class: i, confidence });
            }
        }
        None
    }

    /// The `group` clause of class `class`, if it has one.
    pub fn group(&self, class: usize) -> Option<GroupSpec> {
        self.inner.classes.get(class).and_then(|k| k.group.map(|(g, _)| g))
    }

    /// Whether class `class`'s predicate holds (regardless of order).
    pub fn matches(&self, class: usize, f: &FeatureVector) -> bool {
        let c = &*self.inner;
        c.classes.get(class).is_some_and(|k| k.pred.pred.holds(&c.terms, &c.code, &f.values))
    }

    /// Attributes of a feature of class `class`: fixed `attr`s first, then each derived
    /// attribute's first matching rule (an attribute with no matching rule is left out).
    pub fn derive(&self, class: usize, f: &FeatureVector) -> Vec<(String, String)> {
        let c = &*self.inner;
        let Some(k) = c.classes.get(class) else {
            return vec![];
        };
        let mut out = k.attrs.clone();
        for d in &k.derives {
            for (cond, value) in &d.rules {
                let hit = match cond {
                    None => true,
                    Some(p) => p.pred.holds(&c.terms, &c.code, &f.values),
                };
                if hit {
                    out.push((d.attr.clone(), value.clone()));
                    break;
                }
            }
        }
        out
    }

    pub(crate) fn compiled(&self) -> &compile::Compiled {
        &self.inner
    }
}
