//! Diagnostics of the rule compiler and checker: one `Diag` type, rendered either as
//! codespan-reporting text (file:line:col, the source line, a caret, a hint) or as JSON for
//! editors and CI.
use super::ast::Span;
use codespan_reporting::diagnostic::{Diagnostic, Label};
use codespan_reporting::files::SimpleFiles;
use codespan_reporting::term;
use serde::Serialize;

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Severity {
    Error,
    Warning,
}

/// A secondary location ("first defined here").
#[derive(Debug, Clone, PartialEq)]
pub struct Related {
    pub span: Span,
    pub message: String,
}

/// One diagnostic. `code` is a stable short name of the kind of mistake (`unknown-feature`).
#[derive(Debug, Clone, PartialEq)]
pub struct Diag {
    pub severity: Severity,
    pub code: &'static str,
    pub message: String,
    pub span: Span,
    pub label: String,
    pub related: Vec<Related>,
    pub hint: Option<String>,
}

impl Diag {
    pub fn error(code: &'static str, span: Span, message: impl Into<String>) -> Diag {
        Diag {
            severity: Severity::Error,
            code,
            message: message.into(),
            span,
            label: String::new(),
            related: vec![],
            hint: None,
        }
    }
    pub fn warning(code: &'static str, span: Span, message: impl Into<String>) -> Diag {
        Diag { severity: Severity::Warning, ..Diag::error(code, span, message) }
    }
    pub fn label(mut self, label: impl Into<String>) -> Diag {
        self.label = label.into();
        self
    }
    pub fn hint(mut self, hint: impl Into<String>) -> Diag {
        self.hint = Some(hint.into());
        self
    }
    pub fn hint_opt(mut self, hint: Option<String>) -> Diag {
        self.hint = hint;
        self
    }
    pub fn related(mut self, span: Span, message: impl Into<String>) -> Diag {
        self.related.push(Related { span, message: message.into() });
        self
    }
}

/// The source files a diagnostic can point into (root file first, then includes).
#[derive(Debug, Clone, Default)]
pub struct SourceMap {
    pub files: Vec<(String, String)>,
}

impl SourceMap {
    pub fn add(&mut self, name: String, source: String) -> usize {
        self.files.push((name, source));
        self.files.len() - 1
    }
    pub fn name(&self, file: usize) -> &str {
        self.files.get(file).map(|f| f.0.as_str()).unwrap_or("<unknown>")
    }
    pub fn source(&self, file: usize) -> &str {
        self.files.get(file).map(|f| f.1.as_str()).unwrap_or("")
    }
    /// 1-based line and column (in characters) of a byte offset.
    pub fn line_col(&self, file: usize, offset: usize) -> (usize, usize) {
        let src = self.source(file);
        let offset = floor_char_boundary(src, offset.min(src.len()));
        let before = &src[..offset];
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map(|i| i + 1).unwrap_or(0);
        (line, src[line_start..offset].chars().count() + 1)
    }
    /// The source text of a span (empty if out of range).
    pub fn text(&self, span: Span) -> &str {
        let src = self.source(span.file);
        let s = floor_char_boundary(src, span.start.min(src.len()));
        let e = floor_char_boundary(src, span.end.min(src.len())).max(s);
        &src[s..e]
    }
}

pub(crate) fn floor_char_boundary(s: &str, mut i: usize) -> usize {
    while i > 0 && !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// Sorts diagnostics by file, position and severity so output is deterministic.
pub fn sort(diags: &mut [Diag]) {
    diags.sort_by(|a, b| {
        (a.span.file, a.span.start, a.severity, a.code, &a.message).cmp(&(
            b.span.file,
            b.span.start,
            b.severity,
            b.code,
            &b.message,
        ))
    });
}

fn to_codespan(d: &Diag) -> Diagnostic<usize> {
    let base = match d.severity {
        Severity::Error => Diagnostic::error(),
        Severity::Warning => Diagnostic::warning(),
    };
    let mut labels = vec![Label::primary(d.span.file, d.span.start..d.span.end).with_message(d.label.clone())];
    for r in &d.related {
        labels.push(Label::secondary(r.span.file, r.span.start..r.span.end).with_message(r.message.clone()));
    }
    let mut diag = base.with_code(d.code).with_message(d.message.clone()).with_labels(labels);
    if let Some(h) = &d.hint {
        diag = diag.with_notes(vec![format!("hint: {h}")]);
    }
    diag
}

/// Renders diagnostics as plain text (no colour), the way a terminal shows them.
pub fn render_text(map: &SourceMap, diags: &[Diag]) -> String {
    let mut files = SimpleFiles::new();
    for (name, src) in &map.files {
        files.add(name.clone(), src.clone());
    }
    let config = term::Config::default();
    let mut out = String::new();
    for d in diags {
        let mut d2 = d.clone();
        // Clamp spans to their file so a bad span can never make rendering fail.
        let len = map.source(d.span.file).len();
        d2.span.start = floor_char_boundary(map.source(d.span.file), d.span.start.min(len));
        d2.span.end = floor_char_boundary(map.source(d.span.file), d.span.end.min(len)).max(d2.span.start);
        for r in &mut d2.related {
            let len = map.source(r.span.file).len();
            r.span.start = floor_char_boundary(map.source(r.span.file), r.span.start.min(len));
            r.span.end = floor_char_boundary(map.source(r.span.file), r.span.end.min(len)).max(r.span.start);
        }
        match term::emit_into_string(&config, &files, &to_codespan(&d2)) {
            Ok(s) => out.push_str(&s),
            Err(e) => {
                out.push_str(&format!("{}: {}: {} (render failed: {e})\n", map.name(d.span.file), d.code, d.message))
            }
        }
    }
    out
}

/// One line per diagnostic: `file:line:col: severity[code]: message`.
pub fn one_line(map: &SourceMap, d: &Diag) -> String {
    let (line, col) = map.line_col(d.span.file, d.span.start);
    let sev = match d.severity {
        Severity::Error => "error",
        Severity::Warning => "warning",
    };
    format!("{}:{line}:{col}: {sev}[{}]: {}", map.name(d.span.file), d.code, d.message)
}

/// The JSON form of one diagnostic (`--format json`).
#[derive(Debug, Clone, Serialize)]
pub struct JsonDiag {
    pub severity: Severity,
    pub code: String,
    pub message: String,
    pub file: String,
    pub line: usize,
    pub column: usize,
    pub end_line: usize,
    pub end_column: usize,
    /// byte offsets
    pub start: usize,
    pub end: usize,
    pub label: String,
    pub hint: Option<String>,
    pub related: Vec<JsonRelated>,
}

#[derive(Debug, Clone, Serialize)]
pub struct JsonRelated {
    pub file: String,
    pub line: usize,
    pub column: usize,
    pub message: String,
}

pub fn to_json(map: &SourceMap, diags: &[Diag]) -> Vec<JsonDiag> {
    diags
        .iter()
        .map(|d| {
            let (line, column) = map.line_col(d.span.file, d.span.start);
            let (end_line, end_column) = map.line_col(d.span.file, d.span.end);
            JsonDiag {
                severity: d.severity,
                code: d.code.to_string(),
                message: d.message.clone(),
                file: map.name(d.span.file).to_string(),
                line,
                column,
                end_line,
                end_column,
                start: d.span.start,
                end: d.span.end,
                label: d.label.clone(),
                hint: d.hint.clone(),
                related: d
                    .related
                    .iter()
                    .map(|r| {
                        let (line, column) = map.line_col(r.span.file, r.span.start);
                        JsonRelated {
                            file: map.name(r.span.file).to_string(),
                            line,
                            column,
                            message: r.message.clone(),
                        }
                    })
                    .collect(),
            }
        })
        .collect()
}
