//! The compiler: loads a rule file with its includes and base (`extends`), merges them, checks
//! names and units, folds constants, and lowers predicates into the flat program of `eval.rs`.
//! It collects every error of every file instead of stopping at the first.
use super::annotate::{AnnotationProgram, EvidenceClass, NodeType, TierInfo, WindowCond};
use super::ast::*;
use super::diag::{Diag, SourceMap};
use super::eval::{AOp, BOp, MAX_BOOL_STACK, MAX_STACK, Operand, Predicate, Term};
use super::parser::parse_file;
use super::units::{self, Dims, fmt_quantity};
use super::{ClassInfo, GroupSpec, Standard};
use crate::features::registry::{FEATURES, Scope, lookup};
use crate::model::MarkingClass;
use std::path::{Path, PathBuf};

/// Default logistic steepness of confidence (see `eval::confidence_from_margin`).
pub const DEFAULT_STEEPNESS: f64 = 4.0;
/// Default confidence gained per supporting item in path annotation.
pub const DEFAULT_GAIN: f64 = 0.3;
const MAX_INCLUDE_DEPTH: usize = 16;

/// A predicate as a tree over term indices (kept for check, explain and doc).
#[derive(Debug, Clone, PartialEq)]
pub enum PredTree {
    Term(u32),
    And(Vec<PredTree>),
    Or(Vec<PredTree>),
    Not(Box<PredTree>),
}

/// What the checker and `explain` need to know about a term beyond its numbers.
#[derive(Debug, Clone, PartialEq)]
pub struct TermMeta {
    /// The comparison as written.
    pub text: String,
    /// Canonical text of the operand (`width`, `length / width`): terms with equal keys
    /// constrain the same quantity.
    pub key: String,
    pub dims: Dims,
    pub span: Span,
    /// Features the operand reads.
    pub features: Vec<u16>,
    /// Span of the threshold(s) (for out-of-range warnings).
    pub bound_span: Span,
}

#[derive(Debug, Clone)]
pub struct CompiledPred {
    pub pred: Predicate,
    pub tree: PredTree,
    pub span: Span,
}

#[derive(Debug, Clone)]
pub struct CDerive {
    pub attr: String,
    pub rules: Vec<(Option<CompiledPred>, String)>,
}

#[derive(Debug, Clone)]
pub struct CClass {
    pub pred: CompiledPred,
    pub steepness: f64,
    /// The `support` of the `confidence` clause (points at which the evidence counts 63 %).
    pub support: Option<f64>,
    /// The `calibrate` knots (rule confidence, observed precision), ascending; empty: none.
    pub calibration: Vec<(f64, f64)>,
    pub priority: i64,
    pub attrs: Vec<(String, String)>,
    pub derives: Vec<CDerive>,
    pub name_span: Span,
    pub body: Span,
    /// The `group` clause, with its span (for `check` and `doc`).
    pub group: Option<(GroupSpec, Span)>,
    /// Position in declaration order (after merging).
    pub declared: usize,
}

#[derive(Debug, Clone)]
pub struct ConstInfo {
    pub name: String,
    pub value: f64,
    pub dims: Dims,
    pub span: Span,
}

/// Everything the compiler produces (wrapped by `RuleSet`).
pub struct Compiled {
    pub standard: Standard,
    pub infos: Vec<ClassInfo>,
    pub classes: Vec<CClass>,
    pub terms: Vec<Term>,
    pub meta: Vec<TermMeta>,
    pub code: Vec<AOp>,
    pub constants: Vec<ConstInfo>,
    pub annotation: AnnotationProgram,
    pub warnings: Vec<Diag>,
}

struct Entry<T> {
    name: String,
    span: Span,
    /// Came from an `extends` base: an own definition overrides it instead of clashing.
    base: bool,
    item: T,
}

#[derive(Default)]
struct Merged {
    standard: Option<StandardAst>,
    consts: Vec<Entry<Expr>>,
    classes: Vec<Entry<ClassAst>>,
    default_conf: Option<(Expr, Option<Expr>)>,
    tiers: Vec<Entry<(Expr, Expr)>>,
    evidence: Vec<Entry<(Option<Ident>, Option<Expr>)>>,
    groups: Vec<Entry<Vec<Ident>>>,
    gain: Option<Expr>,
    nodes: Vec<Entry<NodeAst>>,
}

impl Merged {
    fn mark_base(&mut self, base: bool) {
        macro_rules! mark {
            ($($f:ident),*) => { $( for e in &mut self.$f { e.base = base; } )* };
        }
        mark!(consts, classes, tiers, evidence, groups, nodes);
    }
}

fn put<T>(list: &mut Vec<Entry<T>>, e: Entry<T>, code: &'static str, what: &str, diags: &mut Vec<Diag>) {
    if let Some(old) = list.iter_mut().find(|o| o.name == e.name) {
        if old.base {
            // A regional file overrides its national base in place (order is kept).
            *old = e;
        } else {
            diags.push(
                Diag::error(code, e.span, format!("{what} `{}` is defined twice", e.name))
                    .label("second definition")
                    .related(old.span, "first defined here")
                    .hint(format!("rename one of them, or remove the duplicate {what}")),
            );
        }
    } else {
        list.push(e);
    }
}

fn absorb(into: &mut Merged, from: Merged, diags: &mut Vec<Diag>) {
    for e in from.consts {
        put(&mut into.consts, e, "duplicate-constant", "constant", diags);
    }
    for e in from.classes {
        put(&mut into.classes, e, "duplicate-class", "class", diags);
    }
    for e in from.tiers {
        put(&mut into.tiers, e, "duplicate-tier", "tier", diags);
    }
    for e in from.evidence {
        put(&mut into.evidence, e, "duplicate-evidence", "evidence class", diags);
    }
    for e in from.groups {
        put(&mut into.groups, e, "duplicate-group", "group", diags);
    }
    for e in from.nodes {
        put(&mut into.nodes, e, "duplicate-node", "node", diags);
    }
    if from.default_conf.is_some() {
        into.default_conf = from.default_conf;
    }
    if from.gain.is_some() {
        into.gain = from.gain;
    }
}

/// Loads files and merges them.
pub struct Loader {
    pub map: SourceMap,
    pub diags: Vec<Diag>,
    stack: Vec<PathBuf>,
}

impl Default for Loader {
    fn default() -> Self {
        Self::new()
    }
}

impl Loader {
    pub fn new() -> Loader {
        Loader { map: SourceMap::default(), diags: vec![], stack: vec![] }
    }

    fn load_path(&mut self, path: &Path, at: Option<Span>) -> Option<Merged> {
        let key = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
        if self.stack.contains(&key) {
            let span = at.unwrap_or_default();
            self.diags.push(
                Diag::error(
                    "include-cycle",
                    span,
                    format!("`{}` includes itself (through {})", path.display(), self.stack.len()),
                )
                .label("cycle")
                .hint("remove one of the `include`/`extends` lines that close the loop"),
            );
            return None;
        }
        if self.stack.len() >= MAX_INCLUDE_DEPTH {
            self.diags
                .push(Diag::error("include-cycle", at.unwrap_or_default(), "includes nested too deeply").label("here"));
            return None;
        }
        let src = match std::fs::read_to_string(path) {
            Ok(s) => s,
            Err(e) => {
                let span = at.unwrap_or_default();
                self.diags.push(
                    Diag::error("bad-include", span, format!("cannot read `{}`: {e}", path.display()))
                        .label("this file")
                        .hint("paths are relative to the including file's directory"),
                );
                return None;
            }
        };
        self.stack.push(key);
        let dir = path.parent().map(Path::to_path_buf);
        let m = self.load_source(path.display().to_string(), src, dir);
        self.stack.pop();
        Some(m)
    }

    /// Parses and merges one file; `dir` resolves its includes (None = the working directory).
    fn load_source(&mut self, name: String, src: String, dir: Option<PathBuf>) -> Merged {
        let file = self.map.add(name, src);
        let (ast, syntax) = parse_file(file, self.map.source(file));
        self.diags.extend(syntax);
        let resolve = |p: &str| -> PathBuf {
            let p = Path::new(p);
            match &dir {
                Some(d) if p.is_relative() => d.join(p),
                _ => p.to_path_buf(),
            }
        };
        let mut m = Merged::default();
        let mut extended: Option<Span> = None;
        for item in &ast.items {
            if let Item::Extends(s) = item {
                if let Some(first) = extended {
                    self.diags.push(
                        Diag::error("multiple-extends", s.span, "a file can extend only one base")
                            .label("second `extends`")
                            .related(first, "first `extends` here")
                            .hint("use `include` for further files"),
                    );
                    continue;
                }
                extended = Some(s.span);
                if let Some(mut base) = self.load_path(&resolve(&s.value), Some(s.span)) {
                    base.mark_base(true);
                    m = base;
                }
            }
        }
        for item in &ast.items {
            if let Item::Include(s) = item
                && let Some(mut inc) = self.load_path(&resolve(&s.value), Some(s.span))
            {
                inc.mark_base(false);
                inc.standard = None; // an included file's header does not replace ours
                absorb(&mut m, inc, &mut self.diags);
            }
        }
        let mut own = Merged::default();
        let mut own_standard: Option<StandardAst> = None;
        for item in ast.items {
            let d = &mut self.diags;
            match item {
                Item::Standard(s) => {
                    if let Some(first) = &own_standard {
                        d.push(
                            Diag::error("duplicate-standard", s.span, "a file has one `standard` header")
                                .label("second header")
                                .related(first.span, "first header here"),
                        );
                    } else {
                        own_standard = Some(s);
                    }
                }
                Item::Const { name, value, .. } => put(
                    &mut own.consts,
                    Entry { name: name.name.clone(), span: name.span, base: false, item: value },
                    "duplicate-constant",
                    "constant",
                    d,
                ),
                Item::Class(c) => {
                    let Some(n) = c.name.clone() else { continue };
                    put(
                        &mut own.classes,
                        Entry { name: n.name, span: n.span, base: false, item: c },
                        "duplicate-class",
                        "class",
                        d,
                    )
                }
                Item::Tier { name, rank, confidence, .. } => put(
                    &mut own.tiers,
                    Entry { name: name.name.clone(), span: name.span, base: false, item: (rank, confidence) },
                    "duplicate-tier",
                    "tier",
                    d,
                ),
                Item::Evidence { name, tier, advance_tolerance, .. } => put(
                    &mut own.evidence,
                    Entry { name: name.name.clone(), span: name.span, base: false, item: (tier, advance_tolerance) },
                    "duplicate-evidence",
                    "evidence class",
                    d,
                ),
                Item::Group { name, members, .. } => put(
                    &mut own.groups,
                    Entry { name: name.name.clone(), span: name.span, base: false, item: members },
                    "duplicate-group",
                    "group",
                    d,
                ),
                Item::Node(n) => {
                    let Some(id) = n.name.clone() else { continue };
                    put(
                        &mut own.nodes,
                        Entry { name: id.name, span: id.span, base: false, item: n },
                        "duplicate-node",
                        "node",
                        d,
                    )
                }
                Item::DefaultConfidence(e, s, _) => own.default_conf = Some((e, s)),
                Item::SupportGain(e, _) => own.gain = Some(e),
                Item::Include(_) | Item::Extends(_) => {}
            }
        }
        absorb(&mut m, own, &mut self.diags);
        if own_standard.is_some() {
            m.standard = own_standard;
        }
        m
    }
}

/// Loads and compiles a root file given by path.
pub fn compile_path(path: &Path) -> (Loader, Option<Compiled>) {
    let mut loader = Loader::new();
    let merged = match std::fs::read_to_string(path) {
        Ok(src) => {
            let key = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
            loader.stack.push(key);
            let dir = path.parent().map(Path::to_path_buf);
            let m = loader.load_source(path.display().to_string(), src, dir);
            loader.stack.pop();
            m
        }
        Err(_) => return (loader, None),
    };
    let c = finish(&mut loader, merged);
    (loader, c)
}

/// Compiles a root source held in memory; includes are resolved against the working directory.
pub fn compile_source(name: &str, source: &str) -> (Loader, Option<Compiled>) {
    let mut loader = Loader::new();
    let merged = loader.load_source(name.to_string(), source.to_string(), None);
    let c = finish(&mut loader, merged);
    (loader, c)
}

fn finish(loader: &mut Loader, m: Merged) -> Option<Compiled> {
    let mut cx = Cx {
        map: &loader.map,
        diags: vec![],
        consts: m.consts.iter().map(|e| (e.name.clone(), e.span, e.item.clone())).collect(),
        const_values: vec![None; m.consts.len()],
        resolving: vec![false; m.consts.len()],
        terms: vec![],
        meta: vec![],
        code: vec![],
    };
    for i in 0..cx.consts.len() {
        cx.resolve_const(i, 0);
    }
    let standard = match &m.standard {
        Some(s) => Standard {
            id: s.id.value.clone(),
            title: s.title.as_ref().map(|t| t.value.clone()).unwrap_or_else(|| s.id.value.clone()),
            version: s.version.as_ref().map(|t| t.value.clone()).unwrap_or_default(),
            sources: s.sources.iter().map(|t| t.value.clone()).collect(),
        },
        None => {
            cx.diags.push(
                Diag::error(
                    "missing-standard",
                    Span { file: 0, start: 0, end: 0 },
                    "the file has no `standard` header",
                )
                .label("expected `standard \"ID\" version \"…\" source \"…\"` here")
                .hint("start the file with e.g. `standard \"TW-MOTC\" title \"…\" version \"2024-07\" source \"…\"`"),
            );
            Standard { id: String::new(), title: String::new(), version: String::new(), sources: vec![] }
        }
    };
    let default_steepness = match &m.default_conf {
        Some((e, _)) => cx.positive_number(e, "confidence steepness").unwrap_or(DEFAULT_STEEPNESS),
        None => DEFAULT_STEEPNESS,
    };
    let default_support = match &m.default_conf {
        Some((_, Some(s))) => cx.positive_number(s, "confidence support"),
        _ => None,
    };
    // ---- classes
    let mut classes: Vec<(CClass, ClassInfo)> = Vec::new();
    for (declared, e) in m.classes.iter().enumerate() {
        if let Some(c) = cx.class(&e.item, &standard, (default_steepness, default_support), declared) {
            classes.push(c);
        }
    }
    classes.sort_by(|a, b| b.0.priority.cmp(&a.0.priority).then(a.0.declared.cmp(&b.0.declared)));
    // ---- annotation
    let annotation = cx.annotation(&m);
    let mut errors: Vec<Diag> = std::mem::take(&mut cx.diags);
    let (terms, meta, code) = (cx.terms, cx.meta, cx.code);
    let constants: Vec<ConstInfo> = cx
        .consts
        .iter()
        .zip(&cx.const_values)
        .filter_map(|((name, span, _), v)| {
            v.map(|(value, dims)| ConstInfo { name: name.clone(), value, dims, span: *span })
        })
        .collect();
    loader.diags.append(&mut errors);
    let (warnings, errs): (Vec<Diag>, Vec<Diag>) =
        std::mem::take(&mut loader.diags).into_iter().partition(|d| d.severity == super::diag::Severity::Warning);
    loader.diags = errs;
    if !loader.diags.is_empty() {
        loader.diags.extend(warnings);
        return None;
    }
    let (classes, infos) = classes.into_iter().unzip();
    Some(Compiled { standard, infos, classes, terms, meta, code, constants, annotation, warnings })
}

/// A typed, folded expression.
#[derive(Debug, Clone, PartialEq)]
enum CE {
    Const(f64),
    Feat(u16),
    Neg(Box<CE>),
    Bin(Box<CE>, ArithOp, Box<CE>),
}

impl CE {
    fn constant(&self) -> Option<f64> {
        if let CE::Const(c) = self { Some(*c) } else { None }
    }
    fn text(&self) -> String {
        match self {
            CE::Const(c) => units::fmt_num(*c),
            CE::Feat(i) => FEATURES[*i as usize].name.to_string(),
            CE::Neg(e) => format!("-{}", e.text_paren()),
            CE::Bin(a, op, b) => format!("{} {} {}", a.text_paren(), op.symbol(), b.text_paren()),
        }
    }
    fn text_paren(&self) -> String {
        match self {
            CE::Bin(..) => format!("({})", self.text()),
            _ => self.text(),
        }
    }
    fn features(&self, out: &mut Vec<u16>) {
        match self {
            CE::Feat(i) => {
                if !out.contains(i) {
                    out.push(*i)
                }
            }
            CE::Neg(e) => e.features(out),
            CE::Bin(a, _, b) => {
                a.features(out);
                b.features(out);
            }
            CE::Const(_) => {}
        }
    }
    fn emit(&self, code: &mut Vec<AOp>, depth: usize, max: &mut usize) {
        *max = (*max).max(depth + 1);
        match self {
            CE::Const(c) => code.push(AOp::Const(*c)),
            CE::Feat(i) => code.push(AOp::Feat(*i)),
            CE::Neg(e) => {
                e.emit(code, depth, max);
                code.push(AOp::Neg);
            }
            CE::Bin(a, op, b) => {
                a.emit(code, depth, max);
                b.emit(code, depth + 1, max);
                code.push(match op {
                    ArithOp::Add => AOp::Add,
                    ArithOp::Sub => AOp::Sub,
                    ArithOp::Mul => AOp::Mul,
                    ArithOp::Div => AOp::Div,
                });
            }
        }
    }
}

struct Cx<'m> {
    map: &'m SourceMap,
    diags: Vec<Diag>,
    consts: Vec<(String, Span, Expr)>,
    const_values: Vec<Option<(f64, Dims)>>,
    resolving: Vec<bool>,
    terms: Vec<Term>,
    meta: Vec<TermMeta>,
    code: Vec<AOp>,
}

fn is_bare_literal(e: &Expr) -> bool {
    match e {
        Expr::Num { unit: None, .. } => true,
        Expr::Neg(inner, _) => is_bare_literal(inner),
        _ => false,
    }
}

fn is_zero_literal(e: &Expr) -> bool {
    match e {
        Expr::Num { value, unit: None, .. } => *value == 0.0,
        Expr::Neg(inner, _) => is_zero_literal(inner),
        _ => false,
    }
}

impl Cx<'_> {
    fn names(&self) -> Vec<&str> {
        FEATURES.iter().map(|f| f.name).chain(self.consts.iter().map(|c| c.0.as_str())).collect()
    }

    fn resolve_const(&mut self, i: usize, depth: usize) -> Option<(f64, Dims)> {
        if let Some(v) = self.const_values[i] {
            return Some(v);
        }
        let (name, span, expr) = self.consts[i].clone();
        if self.resolving[i] || depth > 64 {
            self.diags.push(
                Diag::error("constant-cycle", span, format!("constant `{name}` depends on itself"))
                    .label("defined in terms of itself")
                    .hint("give one constant of the cycle a literal value"),
            );
            return None;
        }
        if lookup(&name).is_some() {
            self.diags.push(
                Diag::error("constant-shadows-feature", span, format!("constant `{name}` has the name of a feature"))
                    .label("a feature of the registry")
                    .hint("constants and features share one namespace: rename the constant"),
            );
            return None;
        }
        self.resolving[i] = true;
        let r = self.expr(&expr, Some(depth + 1));
        self.resolving[i] = false;
        let (ce, dims) = r?;
        match ce {
            CE::Const(v) => {
                self.const_values[i] = Some((v, dims));
                Some((v, dims))
            }
            _ => {
                self.diags.push(
                    Diag::error(
                        "feature-in-constant",
                        expr.span(),
                        format!("constant `{name}` must not depend on features"),
                    )
                    .label("reads a feature")
                    .hint("features belong in `when` predicates; constants hold thresholds"),
                );
                None
            }
        }
    }

    /// Compiles an expression; `const_depth` is Some inside a constant definition (features forbidden there
    /// are reported by the caller).
    fn expr(&mut self, e: &Expr, const_depth: Option<usize>) -> Option<(CE, Dims)> {
        match e {
            Expr::Num { value, unit, .. } => match unit {
                None => Some((CE::Const(*value), Dims::NONE)),
                Some(u) => match units::unit(&u.name) {
                    Some((scale, dims)) => Some((CE::Const(value * scale), dims)),
                    None => {
                        self.diags.push(
                            Diag::error("unknown-unit", u.span, format!("unknown unit `{}`", u.name)).label("unit"),
                        );
                        None
                    }
                },
            },
            Expr::Name(id) => {
                if let Some(i) = self.consts.iter().position(|c| c.0 == id.name) {
                    let v = self.resolve_const(i, const_depth.unwrap_or(0))?;
                    return Some((CE::Const(v.0), v.1));
                }
                if let Some(i) = lookup(&id.name) {
                    return Some((CE::Feat(i as u16), Dims::of(FEATURES[i].dim)));
                }
                let names = self.names();
                let hint = crate::util::did_you_mean(&id.name, &names).map(|s| format!("did you mean `{s}`?"));
                self.diags.push(
                    Diag::error("unknown-name", id.span, format!("unknown feature or constant `{}`", id.name))
                        .label("not a feature of the registry nor a constant")
                        .hint_opt(hint.or_else(|| Some("`roadcode features` lists the feature names".into()))),
                );
                None
            }
            Expr::Neg(inner, _) => {
                let (ce, d) = self.expr(inner, const_depth)?;
                Some(match ce {
                    CE::Const(c) => (CE::Const(-c), d),
                    other => (CE::Neg(Box::new(other)), d),
                })
            }
            Expr::Bin(a, op, b, span) => {
                let ra = self.expr(a, const_depth);
                let rb = self.expr(b, const_depth);
                let ((ca, da), (cb, db)) = (ra?, rb?);
                let dims = match op {
                    ArithOp::Add | ArithOp::Sub => {
                        if da != db && !is_zero_literal(a) && !is_zero_literal(b) {
                            self.unit_mismatch(
                                *span,
                                a,
                                da,
                                b,
                                db,
                                &format!("cannot {} them", if *op == ArithOp::Add { "add" } else { "subtract" }),
                            );
                            return None;
                        }
                        if is_zero_literal(a) { db } else { da }
                    }
                    ArithOp::Mul => da.mul(db),
                    ArithOp::Div => da.div(db),
                };
                let folded = match (ca.constant(), cb.constant()) {
                    (Some(x), Some(y)) => {
                        let v = match op {
                            ArithOp::Add => x + y,
                            ArithOp::Sub => x - y,
                            ArithOp::Mul => x * y,
                            ArithOp::Div => x / y,
                        };
                        if !v.is_finite() {
                            self.diags.push(
                                Diag::error(
                                    "bad-number",
                                    *span,
                                    "this constant expression is not finite (division by zero?)",
                                )
                                .label("not finite"),
                            );
                            return None;
                        }
                        CE::Const(v)
                    }
                    _ => CE::Bin(Box::new(ca), *op, Box::new(cb)),
                };
                Some((folded, dims))
            }
        }
    }

    fn unit_mismatch(&mut self, span: Span, a: &Expr, da: Dims, b: &Expr, db: Dims, what: &str) {
        let ta = self.map.text(a.span()).to_string();
        let tb = self.map.text(b.span()).to_string();
        let (bare, other_dims) = if is_bare_literal(b) && !da.is_none() {
            (Some(tb.clone()), da)
        } else if is_bare_literal(a) && !db.is_none() {
            (Some(ta.clone()), db)
        } else {
            (None, da)
        };
        let hint = match bare {
            Some(lit) => format!("write the unit: `{lit} {}` ({})", other_dims.symbol(), other_dims.suggestion()),
            None => format!(
                "both sides must have the same dimension; `{ta}` is {} and `{tb}` is {}",
                da.describe(),
                db.describe()
            ),
        };
        self.diags.push(
            Diag::error(
                "unit-mismatch",
                span,
                format!("unit mismatch: `{ta}` is {} but `{tb}` is {}; {what}", da.describe(), db.describe()),
            )
            .label("mismatched units")
            .hint(hint),
        );
    }

    /// The knots of a `calibrate` clause: plain numbers in [0, 1], rule confidences strictly
    /// ascending and precisions never falling (a calibration is monotone: a piece deeper inside
    /// the rule is never less likely right).
    fn calibration(&mut self, knots: &[(Expr, Expr)], span: Span) -> Option<Vec<(f64, f64)>> {
        let mut out: Vec<(f64, f64)> = Vec::new();
        for (raw, precision) in knots {
            let mut number = |e: &Expr| {
                let v = self.expr(e, None).and_then(|(ce, d)| if d.is_none() { ce.constant() } else { None });
                match v {
                    Some(v) if (0.0..=1.0).contains(&v) => Some(v),
                    _ => {
                        self.diags.push(
                            Diag::error(
                                "bad-calibration",
                                e.span(),
                                "a calibration knot is a number in [0, 1] without unit",
                            )
                            .label("here")
                            .hint("e.g. `calibrate 0.5 -> 0.93, 0.8 -> 0.97` (rule confidence -> observed precision)"),
                        );
                        None
                    }
                }
            };
            let (r, p) = (number(raw)?, number(precision)?);
            if let Some(&(r0, p0)) = out.last()
                && (r <= r0 || p < p0)
            {
                self.diags.push(
                    Diag::error(
                        "bad-calibration",
                        raw.span(),
                        format!("calibration knots must ascend in confidence with precision never falling ({r0} -> {p0} comes before)"),
                    )
                    .label("here"),
                );
                return None;
            }
            out.push((r, p));
        }
        if out.is_empty() {
            self.diags.push(Diag::error("bad-calibration", span, "`calibrate` needs at least one knot").label("here"));
            return None;
        }
        Some(out)
    }

    fn positive_number(&mut self, e: &Expr, what: &str) -> Option<f64> {
        let (ce, d) = self.expr(e, None)?;
        match ce.constant() {
            Some(v) if d.is_none() && v > 0.0 => Some(v),
            _ => {
                self.diags.push(
                    Diag::error("bad-confidence", e.span(), format!("{what} must be a positive number without unit"))
                        .label("here")
                        .hint("e.g. `confidence 4` (steeper = confidence rises faster with the margin)"),
                );
                None
            }
        }
    }

    fn constant_of(&mut self, e: &Expr, want: Dims, what: &str) -> Option<f64> {
        let (ce, d) = self.expr(e, None)?;
        let Some(v) = ce.constant() else {
            self.diags.push(
                Diag::error("non-constant-bound", e.span(), format!("{what} must be a constant"))
                    .label("reads a feature")
                    .hint("use a number with a unit or a named constant"),
            );
            return None;
        };
        if d != want && !is_zero_literal(e) {
            let text = self.map.text(e.span()).to_string();
            let hint = if d.is_none() && is_bare_literal(e) {
                format!("write the unit: `{text} {}` ({})", want.symbol(), want.suggestion())
            } else {
                format!("use {}", want.suggestion())
            };
            self.diags.push(
                Diag::error(
                    "unit-mismatch",
                    e.span(),
                    format!("unit mismatch: {what} must be {} but `{text}` is {}", want.describe(), d.describe()),
                )
                .label("mismatched units")
                .hint(hint),
            );
            return None;
        }
        Some(v)
    }

    fn operand(&mut self, ce: &CE, span: Span) -> Option<Operand> {
        Some(match ce {
            CE::Feat(i) => Operand::Feature(*i),
            CE::Bin(a, ArithOp::Div, b) if matches!((&**a, &**b), (CE::Feat(_), CE::Feat(_))) => {
                let (CE::Feat(x), CE::Feat(y)) = (&**a, &**b) else { unreachable!() };
                Operand::Ratio(*x, *y)
            }
            other => {
                let start = self.code.len();
                let mut max = 0;
                other.emit(&mut self.code, 0, &mut max);
                if max > MAX_STACK {
                    self.code.truncate(start);
                    self.diags.push(Diag::error("too-long", span, "expression too complex to evaluate").label("here"));
                    return None;
                }
                Operand::Code(start as u32, (self.code.len() - start) as u32)
            }
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn push_term(
        &mut self,
        ce: CE,
        dims: Dims,
        lo: f64,
        hi: f64,
        lo_incl: bool,
        hi_incl: bool,
        not_equal: bool,
        span: Span,
        bound_span: Span,
    ) -> Option<u32> {
        let operand = self.operand(&ce, span)?;
        let scale = if not_equal || (lo.is_finite() && hi.is_finite() && lo == hi) {
            lo.abs().max(1.0e-9).max(if lo == 0.0 { 1.0 } else { 0.0 })
        } else if lo.is_finite() && hi.is_finite() {
            (hi - lo) / 2.0
        } else {
            let c = if lo.is_finite() { lo } else { hi };
            if c == 0.0 { 1.0 } else { c.abs() }
        };
        let mut features = vec![];
        ce.features(&mut features);
        self.terms.push(Term { operand, lo, hi, lo_incl, hi_incl, not_equal, scale });
        self.meta.push(TermMeta {
            // As written, minus comments inside a term spanning lines (string literals hold no
            // `#` in comparisons), whitespace collapsed.
            text: self
                .map
                .text(span)
                .lines()
                .map(|l| l.split('#').next().unwrap_or(""))
                .collect::<Vec<_>>()
                .join(" ")
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" "),
            key: ce.text(),
            dims,
            span,
            features,
            bound_span,
        });
        Some((self.terms.len() - 1) as u32)
    }

    fn pred(&mut self, p: &Pred) -> Option<PredTree> {
        match p {
            Pred::And(parts, _) | Pred::Or(parts, _) => {
                let mut out = Vec::new();
                let mut ok = true;
                for q in parts {
                    match self.pred(q) {
                        Some(t) => out.push(t),
                        None => ok = false,
                    }
                }
                if !ok {
                    return None;
                }
                Some(if matches!(p, Pred::And(..)) { PredTree::And(out) } else { PredTree::Or(out) })
            }
            Pred::Not(inner, _) => Some(PredTree::Not(Box::new(self.pred(inner)?))),
            Pred::Compare { lhs, op, rhs, span } => {
                let l = self.expr(lhs, None);
                let r = self.expr(rhs, None);
                let ((cl, dl), (cr, dr)) = (l?, r?);
                if dl != dr && !is_zero_literal(lhs) && !is_zero_literal(rhs) {
                    self.unit_mismatch(*span, lhs, dl, rhs, dr, "they cannot be compared");
                    return None;
                }
                let dims = if is_zero_literal(lhs) { dr } else { dl };
                let (operand, op, c, bound) = match (cl.constant(), cr.constant()) {
                    (None, Some(c)) => (cl, *op, c, rhs.span()),
                    (Some(c), None) => (cr, op.flipped(), c, lhs.span()),
                    (None, None) => (CE::Bin(Box::new(cl), ArithOp::Sub, Box::new(cr)), *op, 0.0, *span),
                    (Some(_), Some(_)) => {
                        self.diags.push(
                            Diag::error(
                                "comparison-of-constants",
                                *span,
                                "this comparison reads no feature: it is always true or always false",
                            )
                            .label("constant comparison")
                            .hint("compare a feature (`width`, `length / width`, …) with a threshold"),
                        );
                        return None;
                    }
                };
                let inf = f64::INFINITY;
                let (lo, hi, li, hi_i, ne) = match op {
                    CmpOp::Lt => (-inf, c, true, false, false),
                    CmpOp::Le => (-inf, c, true, true, false),
                    CmpOp::Gt => (c, inf, false, true, false),
                    CmpOp::Ge => (c, inf, true, true, false),
                    CmpOp::Eq => (c, c, true, true, false),
                    CmpOp::Ne => (c, c, true, true, true),
                };
                Some(PredTree::Term(self.push_term(operand, dims, lo, hi, li, hi_i, ne, *span, bound)?))
            }
            Pred::InRange { value, range, span } => {
                let v = self.expr(value, None);
                let (cv, dv) = v?;
                if cv.constant().is_some() {
                    self.diags.push(
                        Diag::error(
                            "comparison-of-constants",
                            value.span(),
                            "the value tested by `in` reads no feature",
                        )
                        .label("constant")
                        .hint("write `FEATURE in LO .. HI`"),
                    );
                    return None;
                }
                let want = if is_zero_literal(value) { Dims::NONE } else { dv };
                let lo = self.constant_of(&range.lo, want, "the lower bound of the range");
                let hi = self.constant_of(&range.hi, want, "the upper bound of the range");
                let (lo, hi) = (lo?, hi?);
                if lo > hi {
                    let lt = self.map.text(range.lo.span()).to_string();
                    let ht = self.map.text(range.hi.span()).to_string();
                    self.diags.push(
                        Diag::error(
                            "inverted-range",
                            range.span,
                            format!("range is inverted: `{lt}` is greater than `{ht}`"),
                        )
                        .label(format!("{} > {}", fmt_quantity(lo, dv), fmt_quantity(hi, dv)))
                        .hint(format!("write `{ht} .. {lt}`")),
                    );
                    return None;
                }
                Some(PredTree::Term(self.push_term(cv, dv, lo, hi, true, true, false, *span, range.span)?))
            }
        }
    }

    fn compile_pred(&mut self, p: &Pred) -> Option<CompiledPred> {
        let tree = self.pred(p)?;
        let mut code = Vec::new();
        let mut max = 0;
        emit_bool(&tree, &mut code, 0, &mut max);
        if max > MAX_BOOL_STACK {
            self.diags.push(Diag::error("too-deep", p.span(), "predicate nested too deeply").label("here"));
            return None;
        }
        let conjunction = match &tree {
            PredTree::Term(t) => Some(vec![*t]),
            PredTree::And(parts) if parts.iter().all(|q| matches!(q, PredTree::Term(_))) => {
                Some(parts.iter().map(|q| if let PredTree::Term(t) = q { *t } else { 0 }).collect())
            }
            _ => None,
        };
        // The fast path copies a plain conjunction's terms next to the class (no `!=` terms).
        let fast = match &conjunction {
            Some(list) => list
                .iter()
                .map(|t| super::eval::FastTerm::of(&self.terms[*t as usize]))
                .collect::<Option<Vec<_>>>()
                .unwrap_or_default(),
            None => vec![],
        };
        Some(CompiledPred { pred: Predicate { code, conjunction, fast }, tree, span: p.span() })
    }

    fn class(
        &mut self,
        c: &ClassAst,
        standard: &Standard,
        (default_steepness, default_support): (f64, Option<f64>),
        declared: usize,
    ) -> Option<(CClass, ClassInfo)> {
        let name = c.name.clone()?;
        let mut ok = true;
        // output class
        let output = match &c.output {
            Some(o) => match MarkingClass::parse(&o.name) {
                Some(m) => Some(m),
                None => {
                    let all: Vec<&str> = MarkingClass::ALL.iter().map(|m| m.as_str()).collect();
                    let hint = crate::util::did_you_mean(&o.name, &all)
                        .map(|s| format!("did you mean `{s}`?"))
                        .unwrap_or_else(|| format!("output classes are: {}", all.join(", ")));
                    self.diags.push(
                        Diag::error("unknown-output", o.span, format!("unknown output class `{}`", o.name))
                            .label("not an output class")
                            .hint(hint),
                    );
                    None
                }
            },
            None => match MarkingClass::parse(&name.name) {
                Some(m) => Some(m),
                None => {
                    let all: Vec<&str> = MarkingClass::ALL.iter().map(|m| m.as_str()).collect();
                    self.diags.push(
                        Diag::error(
                            "unknown-output",
                            name.span,
                            format!("class `{}` does not say which output class it publishes as", name.name),
                        )
                        .label("no `output` clause, and not itself an output class")
                        .hint(format!("add `output CLASS` with one of: {}", all.join(", "))),
                    );
                    None
                }
            },
        };
        if c.when.is_empty() {
            self.diags.push(
                Diag::error("missing-when", name.span, format!("class `{}` has no `when` predicate", name.name))
                    .label("never classifies anything")
                    .hint("add e.g. `when width in 0.10 m .. 0.25 m`"),
            );
            ok = false;
        }
        let when = if c.when.len() == 1 {
            c.when[0].clone()
        } else {
            // From the first clause's predicate to the last's (the `when`s between are keywords).
            let span = match (c.when.first(), c.when.last()) {
                (Some(a), Some(b)) => a.span().to(b.span()),
                _ => name.span,
            };
            Pred::And(c.when.clone(), span)
        };
        let pred = if ok { self.compile_pred(&when) } else { None };
        if let Some(p) = &pred {
            for t in tree_terms(&p.tree) {
                let m = &self.meta[t as usize];
                if let Some(f) = m.features.iter().find(|f| FEATURES[**f as usize].scope == Scope::Chain) {
                    let fname = FEATURES[*f as usize].name;
                    self.diags.push(
                        Diag::warning("chain-feature", m.span, format!("`{fname}` is a chain feature: it is unknown while clusters are classified, so this term never holds"))
                            .label("chain feature in a class predicate")
                            .hint("use chain features in `derive` clauses"),
                    );
                }
            }
        }
        let priority = match &c.priority {
            Some(e) => {
                let (ce, d) = self.expr(e, None)?;
                match ce.constant() {
                    Some(v) if d.is_none() && v.fract() == 0.0 && v.abs() < 1.0e9 => v as i64,
                    _ => {
                        self.diags.push(
                            Diag::error("bad-priority", e.span(), "priority must be a whole number without unit")
                                .label("here")
                                .hint("e.g. `priority 10` (higher is tried first)"),
                        );
                        return None;
                    }
                }
            }
            None => 0,
        };
        let steepness = match &c.confidence {
            Some(e) => self.positive_number(e, "confidence steepness")?,
            None => default_steepness,
        };
        let support = match &c.support {
            Some(e) => Some(self.positive_number(e, "confidence support")?),
            None => default_support,
        };
        let calibration = match &c.calibrate {
            Some((knots, span)) => self.calibration(knots, *span)?,
            None => Vec::new(),
        };
        let mut attrs: Vec<(String, String)> = Vec::new();
        let mut attr_spans: Vec<Span> = Vec::new();
        for (k, v) in &c.attrs {
            if let Some(i) = attrs.iter().position(|a| a.0 == k.name) {
                self.diags.push(
                    Diag::error("duplicate-attr", k.span, format!("attribute `{}` is set twice", k.name))
                        .label("second")
                        .related(attr_spans[i], "first set here"),
                );
                ok = false;
                continue;
            }
            attrs.push((k.name.clone(), v.value.clone()));
            attr_spans.push(k.span);
        }
        let mut derives: Vec<CDerive> = Vec::new();
        let mut closed: Vec<(String, Span)> = Vec::new();
        for d in &c.derives {
            if attrs.iter().any(|a| a.0 == d.attr.name) {
                self.diags.push(
                    Diag::error(
                        "duplicate-attr",
                        d.attr.span,
                        format!("attribute `{}` is both fixed (`attr`) and derived", d.attr.name),
                    )
                    .label("derived here"),
                );
                ok = false;
                continue;
            }
            if let Some((_, at)) = closed.iter().find(|(a, _)| *a == d.attr.name) {
                self.diags.push(
                    Diag::error(
                        "unreachable-derive",
                        d.span,
                        format!("this `derive {}` comes after its `otherwise` and can never apply", d.attr.name),
                    )
                    .label("unreachable")
                    .related(*at, "`otherwise` here")
                    .hint("move `otherwise` to the last rule of the attribute"),
                );
                ok = false;
                continue;
            }
            let cond = match &d.when {
                Some(p) => match self.compile_pred(p) {
                    Some(cp) => Some(cp),
                    None => {
                        ok = false;
                        continue;
                    }
                },
                None => {
                    closed.push((d.attr.name.clone(), d.span));
                    None
                }
            };
            match derives.iter_mut().find(|x| x.attr == d.attr.name) {
                Some(x) => x.rules.push((cond, d.value.value.clone())),
                None => derives.push(CDerive { attr: d.attr.name.clone(), rules: vec![(cond, d.value.value.clone())] }),
            }
        }
        let group = match c.groups.split_first() {
            None => None,
            Some((first, rest)) => {
                for g in rest {
                    self.diags.push(
                        Diag::error(
                            "duplicate-group",
                            g.span,
                            format!("class `{}` has more than one `group` clause", name.name),
                        )
                        .label("second `group`")
                        .related(first.span, "first `group` here")
                        .hint("a class groups its pieces one way: keep one clause"),
                    );
                    ok = false;
                }
                match self.group_clause(first, output) {
                    Some(g) => Some((g, first.span)),
                    None => {
                        ok = false;
                        None
                    }
                }
            }
        };
        let (pred, output) = (pred?, output?);
        if !ok {
            return None;
        }
        let layer = c.layer.as_ref().map(|l| l.value.clone()).unwrap_or_else(|| format!("{}s", output.as_str()));
        let info =
            ClassInfo { name: name.name.clone(), output, layer, rule_id: format!("{}/{}", standard.id, name.name) };
        Some((
            CClass {
                pred,
                steepness,
                support,
                calibration,
                priority,
                attrs,
                derives,
                name_span: name.span,
                body: c.body,
                group,
                declared,
            },
            info,
        ))
    }

    /// Checks a `group` clause: three constant lengths, the distance at least 0 and the box's
    /// sides positive; not on a lane-line class, whose pieces are joined by chaining instead.
    fn group_clause(&mut self, g: &GroupAst, output: Option<MarkingClass>) -> Option<GroupSpec> {
        let within = self.constant_of(&g.within, Dims::LENGTH, "the grouping distance");
        let a = self.constant_of(&g.max[0], Dims::LENGTH, "a side of the largest group box");
        let b = self.constant_of(&g.max[1], Dims::LENGTH, "a side of the largest group box");
        let mut ok = true;
        if output == Some(MarkingClass::LaneLine) {
            self.diags.push(
                Diag::error("bad-group", g.span, "a lane-line class cannot group its pieces")
                    .label("lane-line pieces are linked into chains")
                    .hint("chaining joins a line's pieces along the track; `group` is for markings made of parts (a glyph's strokes)"),
            );
            ok = false;
        }
        if let Some(w) = within
            && w < 0.0
        {
            self.diags.push(
                Diag::error("bad-group", g.within.span(), "the grouping distance must not be negative")
                    .label(fmt_quantity(w, Dims::LENGTH))
                    .hint("`within 0 m` joins footprints that touch; a gap between parts needs its width"),
            );
            ok = false;
        }
        for (v, e) in [(a, &g.max[0]), (b, &g.max[1])] {
            if let Some(v) = v
                && v <= 0.0
            {
                self.diags.push(
                    Diag::error("bad-group", e.span(), "a side of the largest group box must be positive")
                        .label(fmt_quantity(v, Dims::LENGTH))
                        .hint("e.g. `max 2.7 m x 1.7 m` (length and width, in either order)"),
                );
                ok = false;
            }
        }
        let (within, a, b) = (within?, a?, b?);
        ok.then(|| GroupSpec { within, max_length: a.max(b), max_width: a.min(b) })
    }

    fn window(&mut self, r: &Range) -> Option<(f64, f64)> {
        let lo = self.constant_of(&r.lo, Dims::LENGTH, "a window bound");
        let hi = self.constant_of(&r.hi, Dims::LENGTH, "a window bound");
        let (lo, hi) = (lo?, hi?);
        if lo > hi {
            let lt = self.map.text(r.lo.span()).to_string();
            let ht = self.map.text(r.hi.span()).to_string();
            self.diags.push(
                Diag::error("inverted-range", r.span, format!("range is inverted: `{lt}` is greater than `{ht}`"))
                    .label("lower bound above upper bound")
                    .hint(format!("write `{ht} .. {lt}`")),
            );
            return None;
        }
        Some((lo, hi))
    }

    fn annotation(&mut self, m: &Merged) -> AnnotationProgram {
        let mut p = AnnotationProgram { gain: DEFAULT_GAIN, ..Default::default() };
        if let Some(g) = &m.gain {
            match self.expr(g, None) {
                Some((CE::Const(v), d)) if d.is_none() && (0.0..1.0).contains(&v) => p.gain = v,
                Some(_) => self.diags.push(
                    Diag::error("bad-confidence", g.span(), "support gain must be a number in [0, 1)").label("here"),
                ),
                None => {}
            }
        }
        for t in &m.tiers {
            let rank = self.expr(&t.item.0, None);
            let conf = self.expr(&t.item.1, None);
            match (rank, conf) {
                (Some((CE::Const(r), dr)), Some((CE::Const(c), dc)))
                    if dr.is_none() && dc.is_none() && (0.0..=1.0).contains(&c) =>
                {
                    p.tiers.push(TierInfo { name: t.name.clone(), rank: r, confidence: c })
                }
                (Some(_), Some(_)) => self.diags.push(
                    Diag::error(
                        "bad-confidence",
                        t.span,
                        format!("tier `{}`: rank must be a number and confidence a number in [0, 1]", t.name),
                    )
                    .label("this tier"),
                ),
                _ => {}
            }
        }
        let tier_names: Vec<String> = p.tiers.iter().map(|t| t.name.clone()).collect();
        for e in &m.evidence {
            let tier = match &e.item.0 {
                None => None,
                Some(t) => match tier_names.iter().position(|n| *n == t.name) {
                    Some(i) => Some(i),
                    None => {
                        let names: Vec<&str> = tier_names.iter().map(String::as_str).collect();
                        let hint = crate::util::did_you_mean(&t.name, &names)
                            .map(|s| format!("did you mean `{s}`?"))
                            .unwrap_or_else(|| "declare it with `tier NAME rank N confidence C`".into());
                        self.diags.push(
                            Diag::error("unknown-tier", t.span, format!("unknown tier `{}`", t.name))
                                .label("not a declared tier")
                                .hint(hint),
                        );
                        None
                    }
                },
            };
            let advance_tolerance =
                e.item.1.as_ref().and_then(|x| self.constant_of(x, Dims::LENGTH, "an advance tolerance"));
            p.evidence.push(EvidenceClass { name: e.name.clone(), tier, advance_tolerance });
        }
        let ev_names: Vec<String> = p.evidence.iter().map(|e| e.name.clone()).collect();
        let find_ev = |cx: &mut Cx, id: &Ident, code: &'static str, what: &str| -> Option<usize> {
            match ev_names.iter().position(|n| *n == id.name) {
                Some(i) => Some(i),
                None => {
                    let names: Vec<&str> = ev_names.iter().map(String::as_str).collect();
                    let hint = crate::util::did_you_mean(&id.name, &names)
                        .map(|s| format!("did you mean `{s}`?"))
                        .unwrap_or_else(|| "declare it with `evidence NAME tier TIER`".into());
                    cx.diags.push(
                        Diag::error(code, id.span, format!("unknown {what} `{}`", id.name))
                            .label("not a declared evidence class")
                            .hint(hint),
                    );
                    None
                }
            }
        };
        for n in &m.nodes {
            let ast = &n.item;
            let name_span = ast.name.as_ref().map(|i| i.span).unwrap_or(ast.span);
            let mut anchors = Vec::new();
            for a in &ast.anchors {
                if let Some(i) = find_ev(self, a, "unknown-anchor", "anchor class") {
                    if p.evidence[i].tier.is_none() {
                        self.diags.push(
                            Diag::error(
                                "auxiliary-anchor",
                                a.span,
                                format!("`{}` is auxiliary evidence and cannot anchor a node", a.name),
                            )
                            .label("auxiliary")
                            .hint("use it in `require`/`unless`, or give it a tier"),
                        );
                    } else {
                        anchors.push(i);
                    }
                }
            }
            if ast.anchors.is_empty() {
                self.diags.push(
                    Diag::error("missing-anchor", name_span, format!("node `{}` has no `anchor`", n.name))
                        .label("cannot be placed")
                        .hint("add e.g. `anchor stop_line`"),
                );
            }
            let conds = |cx: &mut Cx, refs: &[WindowRef]| -> Vec<WindowCond> {
                let mut out = vec![];
                for w in refs {
                    let c = find_ev(cx, &w.class, "unknown-evidence", "evidence class");
                    let r = cx.window(&w.range);
                    if let (Some(class), Some((lo, hi))) = (c, r) {
                        out.push(WindowCond { class, lo, hi });
                    }
                }
                out
            };
            let supports = conds(self, &ast.supports);
            let requires = conds(self, &ast.requires);
            let unless = conds(self, &ast.unless);
            let place = match &ast.place {
                Some(e) => self.constant_of(e, Dims::LENGTH, "a placement offset").unwrap_or(0.0),
                None => {
                    self.diags.push(
                        Diag::error("missing-place", name_span, format!("node `{}` has no `place` offset", n.name))
                            .label("where is it placed?")
                            .hint("add e.g. `place -2.0 m` (negative = before the anchor)"),
                    );
                    0.0
                }
            };
            let validity = ast.window.as_ref().and_then(|r| self.window(r));
            p.nodes.push(NodeType {
                name: n.name.clone(),
                anchors,
                supports,
                requires,
                unless,
                place,
                validity,
                group: None,
            });
        }
        for g in &m.groups {
            let mut members = vec![];
            for id in &g.item {
                match p.nodes.iter().position(|n| n.name == id.name) {
                    Some(i) => {
                        if let Some(prev) = &p.nodes[i].group {
                            self.diags.push(
                                Diag::error(
                                    "duplicate-group",
                                    id.span,
                                    format!("node `{}` is already in group `{prev}`", id.name),
                                )
                                .label("second group"),
                            );
                        } else {
                            p.nodes[i].group = Some(g.name.clone());
                            members.push(id.name.clone());
                        }
                    }
                    None => {
                        let names: Vec<&str> = p.nodes.iter().map(|n| n.name.as_str()).collect();
                        let hint = crate::util::did_you_mean(&id.name, &names).map(|s| format!("did you mean `{s}`?"));
                        self.diags.push(
                            Diag::error("unknown-node", id.span, format!("unknown node `{}`", id.name))
                                .label("not a declared node")
                                .hint_opt(hint),
                        );
                    }
                }
            }
            p.groups.push((g.name.clone(), members));
        }
        p
    }
}

fn emit_bool(t: &PredTree, code: &mut Vec<BOp>, depth: usize, max: &mut usize) {
    *max = (*max).max(depth + 1);
    match t {
        PredTree::Term(i) => code.push(BOp::Term(*i)),
        PredTree::Not(inner) => {
            emit_bool(inner, code, depth, max);
            code.push(BOp::Not);
        }
        PredTree::And(parts) | PredTree::Or(parts) => {
            let op = if matches!(t, PredTree::And(_)) { BOp::And } else { BOp::Or };
            for (k, q) in parts.iter().enumerate() {
                emit_bool(q, code, depth + usize::from(k > 0), max);
                if k > 0 {
                    code.push(op);
                }
            }
        }
    }
}

/// Term indices of a tree, in order.
pub fn tree_terms(t: &PredTree) -> Vec<u32> {
    let mut out = vec![];
    fn walk(t: &PredTree, out: &mut Vec<u32>) {
        match t {
            PredTree::Term(i) => out.push(*i),
            PredTree::Not(x) => walk(x, out),
            PredTree::And(v) | PredTree::Or(v) => v.iter().for_each(|x| walk(x, out)),
        }
    }
    walk(t, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use crate::rules::{GroupSpec, Severity, compile_str_diagnostics};

    const HEAD: &str = "standard \"T\"\n";

    fn text_class(clause: &str) -> String {
        format!("{HEAD}class text {{\n  when length in 0.5 m .. 6 m\n  {clause}\n}}\n")
    }

    /// The first error's code, `line:col`, message and hint.
    fn first_error(src: &str) -> (String, (usize, usize), String, Option<String>) {
        let out = compile_str_diagnostics("t.rules", src);
        let d = out
            .diagnostics
            .iter()
            .find(|d| d.severity == Severity::Error)
            .unwrap_or_else(|| panic!("no error in:\n{src}"));
        (d.code.to_string(), out.sources.line_col(0, d.span.start), d.message.clone(), d.hint.clone())
    }

    #[test]
    fn group_clause_compiles_to_metres_with_the_longer_side_first() {
        let out = compile_str_diagnostics("t.rules", &text_class("group within 35 cm max 1700 mm × 2.7 m"));
        assert!(!out.has_errors(), "{}", out.render());
        let r = out.rules.unwrap();
        let g = r.group(r.class_index("text").unwrap()).unwrap();
        assert!((g.within - 0.35).abs() < 1e-12 && g.max_length == 2.7 && (g.max_width - 1.7).abs() < 1e-12, "{g:?}");
        // `max` and `x` stay free as names elsewhere.
        let src = format!(
            "{HEAD}const max = 2.7 m\nconst x = 1.7 m\nclass text {{ when length < max\n group within 0 m max max x x }}\n"
        );
        let out = compile_str_diagnostics("t.rules", &src);
        assert!(!out.has_errors(), "{}", out.render());
        let r = out.rules.unwrap();
        assert_eq!(r.group(0), Some(GroupSpec { within: 0.0, max_length: 2.7, max_width: 1.7 }));
        // A class without the clause does not group; the top-level node `group` still parses.
        let src = format!("{HEAD}class text {{ when length < 2 m }}\n");
        assert_eq!(crate::rules::RuleSet::compile_str("t.rules", &src).unwrap().group(0), None);
    }

    #[test]
    fn group_syntax_errors_point_at_the_word_and_suggest() {
        let (code, at, msg, _) = first_error(&text_class("group within 0.35 m 2.7 m x 1.7 m"));
        assert_eq!((code.as_str(), at), ("syntax", (4, 23)), "{msg}");
        assert!(msg.contains("`max`"), "{msg}");
        let (code, at, _, hint) = first_error(&text_class("group within 0.35 m maxi 2.7 m x 1.7 m"));
        assert_eq!((code.as_str(), at), ("syntax", (4, 23)));
        assert_eq!(hint.as_deref(), Some("did you mean the keyword `max`?"));
        let (code, at, _, hint) = first_error(&text_class("grup within 0.35 m max 2.7 m x 1.7 m"));
        assert_eq!((code.as_str(), at), ("syntax", (4, 3)));
        assert_eq!(hint.as_deref(), Some("did you mean the keyword `group`?"));
        // One mistake in a class is one error: the class's `group within` line is no place to
        // resynchronise at (it would be read as a top-level `group` and fail again).
        let src = format!("{HEAD}class text {{\n  when length <\n  group within 0.3 m max 2 m x 1 m\n}}\n");
        let out = compile_str_diagnostics("t.rules", &src);
        assert_eq!(out.diagnostics.iter().filter(|d| d.severity == Severity::Error).count(), 1, "{}", out.render());
    }

    #[test]
    fn group_units_signs_and_place_are_checked() {
        let (code, at, msg, hint) = first_error(&text_class("group within 0.35 max 2.7 m x 1.7 m"));
        assert_eq!((code.as_str(), at), ("unit-mismatch", (4, 16)), "{msg}");
        assert!(msg.contains("the grouping distance must be a length"), "{msg}");
        assert!(hint.unwrap().contains("0.35 m"));
        let (code, at, msg, _) = first_error(&text_class("group within 0.35 m max 2.7 m x 30 deg"));
        assert_eq!((code.as_str(), at), ("unit-mismatch", (4, 35)), "{msg}");
        let (code, at, _, _) = first_error(&text_class("group within -0.1 m max 2.7 m x 1.7 m"));
        assert_eq!((code.as_str(), at), ("bad-group", (4, 16)));
        let (code, at, _, _) = first_error(&text_class("group within 0.1 m max 2.7 m x 0 m"));
        assert_eq!((code.as_str(), at), ("bad-group", (4, 34)));
        let (code, at, msg, _) = first_error(&text_class("group within glyph_gap max 2.7 m x 1.7 m"));
        assert_eq!((code.as_str(), at), ("unknown-name", (4, 16)), "{msg}");
        let (code, at, _, _) = first_error(&text_class("group within width max 2.7 m x 1.7 m"));
        assert_eq!((code.as_str(), at), ("non-constant-bound", (4, 16)));
        let src = format!(
            "{HEAD}class text {{\n  when length < 2 m\n  group within 0.3 m max 2 m x 1 m\n  group within 0.2 m max 2 m x 1 m\n}}\n"
        );
        let (code, at, _, _) = first_error(&src);
        assert_eq!((code.as_str(), at), ("duplicate-group", (5, 3)));
        let src = format!("{HEAD}class lane_line {{\n  when width < 0.3 m\n  group within 0.3 m max 2 m x 1 m\n}}\n");
        let (code, at, msg, _) = first_error(&src);
        assert_eq!((code.as_str(), at), ("bad-group", (4, 3)), "{msg}");
    }

    #[test]
    fn check_explain_doc_and_diff_show_the_group() {
        let src = text_class("group within 0.35 m max 7 m x 1.7 m");
        let r = crate::rules::RuleSet::compile_str("t.rules", &src).unwrap();
        let report = crate::rules::check(&r);
        let d = report.diagnostics.iter().find(|d| d.code == "group-exceeds-class").expect("warning");
        assert_eq!(report.sources.line_col(0, d.span.start), (4, 3));
        assert!(d.message.contains("7 m") && d.message.contains("6 m"), "{}", d.message);
        let src = text_class("group within 0.35 m max 0.4 m x 0.3 m");
        let r = crate::rules::RuleSet::compile_str("t.rules", &src).unwrap();
        assert!(crate::rules::check(&r).diagnostics.iter().any(|d| d.code == "group-never-joins"));
        let r = crate::rules::RuleSet::compile_str("t.rules", &text_class("group within 0.35 m max 2.7 m x 1.7 m"))
            .unwrap();
        assert!(crate::rules::check(&r).diagnostics.is_empty());
        let mut f = crate::features::FeatureVector::default();
        f.set(crate::features::registry::idx::LENGTH, 2.0);
        let e = crate::rules::explain(&r, &f);
        assert!(e.render(&r).contains("group: pieces within 0.35 m"), "{}", e.render(&r));
        assert!(serde_json::to_string(&e).unwrap().contains("\"max_length\":2.7"));
        assert!(
            crate::rules::render_doc(&r)
                .contains("within 0.35 m of each other join into one (box up to 2.7 m × 1.7 m)")
        );
        let old = crate::rules::RuleSet::compile_str("t.rules", &text_class("")).unwrap();
        let changes = crate::rules::diff::class_changes(&old, &r);
        let details: Vec<&String> = changes.iter().flat_map(|c| &c.details).collect();
        assert!(details.iter().any(|d| d.contains("group: none → within 0.35 m max 2.7 m x 1.7 m")), "{details:?}");
    }
}
