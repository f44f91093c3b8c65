//! `rules check`: interval analysis over the features' physical ranges. Each class's predicate
//! is over-approximated by a box (one interval per constrained quantity — a feature or an
//! expression such as `length / width`); a plain conjunction gives an exact box. From the boxes:
//! classes that can never match, classes fully shadowed by an earlier one, pairs that may overlap
//! (and which one wins), gaps between neighbouring classes along one feature, and thresholds
//! outside a feature's physical range. All findings are warnings with locations.
use super::compile::{PredTree, TermMeta};
use super::diag::{self, Diag, Severity, SourceMap};
use super::eval::{AOp, Operand, Term};
use super::units::{Dims, fmt_quantity};
use super::{RuleSet, compile_file_diagnostics};
use crate::features::registry::{FEATURES, lookup};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// A real interval with open or closed ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
    pub lo_open: bool,
    pub hi_open: bool,
}

impl Interval {
    pub const FULL: Interval = Interval { lo: f64::NEG_INFINITY, hi: f64::INFINITY, lo_open: false, hi_open: false };

    pub fn closed(lo: f64, hi: f64) -> Interval {
        Interval { lo, hi, lo_open: false, hi_open: false }
    }
    pub fn is_empty(&self) -> bool {
        self.lo > self.hi
            || (self.lo == self.hi && (self.lo_open || self.hi_open))
            || self.lo.is_nan()
            || self.hi.is_nan()
    }
    pub fn intersect(&self, o: &Interval) -> Interval {
        let (lo, lo_open) = if self.lo > o.lo {
            (self.lo, self.lo_open)
        } else if o.lo > self.lo {
            (o.lo, o.lo_open)
        } else {
            (self.lo, self.lo_open || o.lo_open)
        };
        let (hi, hi_open) = if self.hi < o.hi {
            (self.hi, self.hi_open)
        } else if o.hi < self.hi {
            (o.hi, o.hi_open)
        } else {
            (self.hi, self.hi_open || o.hi_open)
        };
        Interval { lo, hi, lo_open, hi_open }
    }
    pub fn hull(&self, o: &Interval) -> Interval {
        let (lo, lo_open) = if self.lo < o.lo {
            (self.lo, self.lo_open)
        } else if o.lo < self.lo {
            (o.lo, o.lo_open)
        } else {
            (self.lo, self.lo_open && o.lo_open)
        };
        let (hi, hi_open) = if self.hi > o.hi {
            (self.hi, self.hi_open)
        } else if o.hi > self.hi {
            (o.hi, o.hi_open)
        } else {
            (self.hi, self.hi_open && o.hi_open)
        };
        Interval { lo, hi, lo_open, hi_open }
    }
    /// Whether `self` ⊆ `o`.
    pub fn within(&self, o: &Interval) -> bool {
        if self.is_empty() {
            return true;
        }
        let lo_ok = self.lo > o.lo || (self.lo == o.lo && (!o.lo_open || self.lo_open));
        let hi_ok = self.hi < o.hi || (self.hi == o.hi && (!o.hi_open || self.hi_open));
        lo_ok && hi_ok
    }
    pub fn show(&self, d: Dims) -> String {
        format!(
            "{}{} .. {}{}",
            if self.lo_open { "(" } else { "[" },
            fmt_quantity(self.lo, d),
            fmt_quantity(self.hi, d),
            if self.hi_open { ")" } else { "]" }
        )
    }
}

fn div(a: Interval, b: Interval) -> Interval {
    if b.lo <= 0.0 && b.hi >= 0.0 {
        return Interval::FULL;
    }
    let c = [a.lo / b.lo, a.lo / b.hi, a.hi / b.lo, a.hi / b.hi];
    let c: Vec<f64> = c.into_iter().map(|v| if v.is_nan() { 0.0 } else { v }).collect();
    Interval::closed(
        c.iter().cloned().fold(f64::INFINITY, f64::min),
        c.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
    )
}

fn mul(a: Interval, b: Interval) -> Interval {
    let c = [a.lo * b.lo, a.lo * b.hi, a.hi * b.lo, a.hi * b.hi];
    if c.iter().any(|v| v.is_nan()) {
        return Interval::FULL;
    }
    Interval::closed(
        c.iter().cloned().fold(f64::INFINITY, f64::min),
        c.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
    )
}

fn feature_range(i: u16) -> Interval {
    let f = &FEATURES[i as usize];
    Interval::closed(f.min, f.max)
}

/// Physically possible values of a term's operand (interval arithmetic over feature ranges).
pub fn operand_range(t: &Term, code: &[AOp]) -> Interval {
    match t.operand {
        Operand::Feature(i) => feature_range(i),
        Operand::Ratio(a, b) => div(feature_range(a), feature_range(b)),
        Operand::Code(s, l) => {
            let mut st: Vec<Interval> = Vec::new();
            for op in &code[s as usize..(s + l) as usize] {
                match *op {
                    AOp::Feat(i) => st.push(feature_range(i)),
                    AOp::Const(c) => st.push(Interval::closed(c, c)),
                    AOp::Neg => {
                        if let Some(x) = st.pop() {
                            st.push(Interval::closed(-x.hi, -x.lo));
                        }
                    }
                    bin => {
                        let (Some(b), Some(a)) = (st.pop(), st.pop()) else {
                            return Interval::FULL;
                        };
                        st.push(match bin {
                            AOp::Add => Interval::closed(a.lo + b.lo, a.hi + b.hi),
                            AOp::Sub => Interval::closed(a.lo - b.hi, a.hi - b.lo),
                            AOp::Mul => mul(a, b),
                            _ => div(a, b),
                        });
                    }
                }
            }
            let r = st.pop().unwrap_or(Interval::FULL);
            if r.lo.is_nan() || r.hi.is_nan() { Interval::FULL } else { r }
        }
    }
}

fn term_interval(t: &Term) -> Option<Interval> {
    if t.not_equal {
        return None;
    }
    Some(Interval { lo: t.lo, hi: t.hi, lo_open: !t.lo_incl, hi_open: !t.hi_incl })
}

/// Over-approximating box of a predicate; `exact` when the predicate is exactly the box.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassBox {
    pub dims: BTreeMap<String, (Interval, Dims)>,
    pub exact: bool,
}

fn build_box(tree: &PredTree, terms: &[Term], meta: &[TermMeta]) -> ClassBox {
    match tree {
        PredTree::Term(i) => {
            let (t, m) = (&terms[*i as usize], &meta[*i as usize]);
            match term_interval(t) {
                Some(iv) => ClassBox { dims: BTreeMap::from([(m.key.clone(), (iv, m.dims))]), exact: true },
                None => ClassBox { dims: BTreeMap::new(), exact: false },
            }
        }
        PredTree::Not(_) => ClassBox { dims: BTreeMap::new(), exact: false },
        PredTree::And(parts) => {
            let mut b = ClassBox { dims: BTreeMap::new(), exact: true };
            for p in parts {
                let c = build_box(p, terms, meta);
                b.exact &= c.exact;
                for (k, (iv, d)) in c.dims {
                    b.dims.entry(k).and_modify(|e| e.0 = e.0.intersect(&iv)).or_insert((iv, d));
                }
            }
            b
        }
        PredTree::Or(parts) => {
            let boxes: Vec<ClassBox> = parts.iter().map(|p| build_box(p, terms, meta)).collect();
            let mut dims = BTreeMap::new();
            if let Some(first) = boxes.first() {
                for (k, (iv, d)) in &first.dims {
                    let mut h = *iv;
                    let mut everywhere = true;
                    for b in &boxes[1..] {
                        match b.dims.get(k) {
                            Some((x, _)) => h = h.hull(x),
                            None => everywhere = false,
                        }
                    }
                    if everywhere {
                        dims.insert(k.clone(), (h, *d));
                    }
                }
            }
            ClassBox { dims, exact: boxes.len() == 1 && boxes[0].exact }
        }
    }
}

/// The result of `check`: every diagnostic (compile errors, if any, and analysis warnings).
#[derive(Debug, Clone)]
pub struct CheckReport {
    pub diagnostics: Vec<Diag>,
    pub sources: Arc<SourceMap>,
}

/// A serialisable summary of a check (`roadcode rules check --format json`).
#[derive(Debug, Clone, serde::Serialize)]
pub struct CheckJson {
    pub file: String,
    pub errors: usize,
    pub warnings: usize,
    pub diagnostics: Vec<diag::JsonDiag>,
}

impl CheckReport {
    pub fn errors(&self) -> usize {
        self.diagnostics.iter().filter(|d| d.severity == Severity::Error).count()
    }
    pub fn warnings(&self) -> usize {
        self.diagnostics.iter().filter(|d| d.severity == Severity::Warning).count()
    }
    /// codespan-reporting text of every finding, then a one-line tally.
    pub fn render(&self) -> String {
        let mut s = diag::render_text(&self.sources, &self.diagnostics);
        s.push_str(&format!("{}: {} error(s), {} warning(s)\n", self.sources.name(0), self.errors(), self.warnings()));
        s
    }
    pub fn to_json(&self) -> CheckJson {
        CheckJson {
            file: self.sources.name(0).to_string(),
            errors: self.errors(),
            warnings: self.warnings(),
            diagnostics: diag::to_json(&self.sources, &self.diagnostics),
        }
    }
}

/// Compiles `path` and, if it compiles, runs the analysis (`roadcode rules check FILE`).
pub fn check_file(path: &Path) -> crate::Result<CheckReport> {
    let out = compile_file_diagnostics(path)?;
    match (&out.rules, out.has_errors()) {
        (Some(r), false) => Ok(check(r)),
        _ => Ok(CheckReport { diagnostics: out.diagnostics, sources: out.sources }),
    }
}

/// Interval analysis of a compiled rule set (plus its compile-time warnings).
pub fn check(rules: &RuleSet) -> CheckReport {
    let c = rules.compiled();
    let mut out: Vec<Diag> = c.warnings.clone();
    // thresholds outside the physical range, per term
    for (t, m) in c.terms.iter().zip(&c.meta) {
        let phys = operand_range(t, &c.code);
        let Some(iv) = term_interval(t) else { continue };
        if iv.intersect(&phys).is_empty() {
            out.push(
                Diag::warning(
                    "never-holds",
                    m.span,
                    format!("`{}` can never hold: `{}` is physically in {}", m.text, m.key, phys.show(m.dims)),
                )
                .label("outside the physical range")
                .hint("check the threshold's unit and sign"),
            );
            continue;
        }
        for (bound, name) in [(t.lo, "lower"), (t.hi, "upper")] {
            if bound.is_finite() && (bound < phys.lo || bound > phys.hi) {
                out.push(
                    Diag::warning(
                        "outside-physical-range",
                        m.bound_span,
                        format!(
                            "{name} bound {} is outside the physical range of `{}` {}",
                            fmt_quantity(bound, m.dims),
                            m.key,
                            phys.show(m.dims)
                        ),
                    )
                    .label("never reached")
                    .hint("the bound has no effect; tighten it to the physical range or fix the unit"),
                );
            }
        }
    }
    // boxes, intersected with the physical range of each quantity
    let boxes: Vec<ClassBox> = c
        .classes
        .iter()
        .map(|k| {
            let mut b = build_box(&k.pred.tree, &c.terms, &c.meta);
            for (key, (iv, _)) in b.dims.iter_mut() {
                if let Some(t) = c.meta.iter().position(|m| &m.key == key) {
                    *iv = iv.intersect(&operand_range(&c.terms[t], &c.code));
                }
            }
            b
        })
        .collect();
    let infos = rules.classes();
    let empty: Vec<bool> = boxes.iter().map(|b| b.dims.values().any(|(iv, _)| iv.is_empty())).collect();
    for (i, b) in boxes.iter().enumerate() {
        if empty[i] {
            let why: Vec<String> =
                b.dims.iter().filter(|(_, (iv, _))| iv.is_empty()).map(|(k, _)| format!("`{k}`")).collect();
            out.push(
                Diag::warning(
                    "never-matches",
                    c.classes[i].name_span,
                    format!(
                        "class `{}` can never match: its constraints on {} contradict",
                        infos[i].name,
                        why.join(", ")
                    ),
                )
                .label("no feature vector satisfies this class")
                .hint("two terms on the same quantity leave no common value"),
            );
        }
    }
    let range_of = |b: &ClassBox, key: &str| -> Interval {
        if let Some((iv, _)) = b.dims.get(key) {
            return *iv;
        }
        lookup(key).map(|i| feature_range(i as u16)).unwrap_or(Interval::FULL)
    };
    let why_first = |i: usize, j: usize| -> String {
        let (a, b) = (&c.classes[i], &c.classes[j]);
        if a.priority != b.priority {
            format!("priority {} > {}", a.priority, b.priority)
        } else {
            "declared first".to_string()
        }
    };
    for j in 0..boxes.len() {
        if empty[j] {
            continue;
        }
        for i in 0..j {
            if empty[i] {
                continue;
            }
            let (bi, bj) = (&boxes[i], &boxes[j]);
            let shadowed = bi.exact && bi.dims.iter().all(|(k, (iv, _))| range_of(bj, k).within(iv));
            if shadowed {
                out.push(
                    Diag::warning(
                        "shadowed",
                        c.classes[j].name_span,
                        format!(
                            "class `{}` is fully shadowed by `{}`: every feature it matches is taken by `{}` first",
                            infos[j].name, infos[i].name, infos[i].name
                        ),
                    )
                    .label("never wins")
                    .related(
                        c.classes[i].name_span,
                        format!("`{}` is tried first ({})", infos[i].name, why_first(i, j)),
                    )
                    .hint("narrow the earlier class, or raise this class's `priority`"),
                );
                continue;
            }
            let keys: Vec<&String> = bi.dims.keys().chain(bj.dims.keys()).collect();
            let mut overlap = Vec::new();
            let mut disjoint = false;
            let mut seen = std::collections::BTreeSet::new();
            for k in keys {
                if !seen.insert(k.clone()) {
                    continue;
                }
                let x = range_of(bi, k).intersect(&range_of(bj, k));
                if x.is_empty() {
                    disjoint = true;
                    break;
                }
                if bi.dims.contains_key(k) && bj.dims.contains_key(k) {
                    let d = bi.dims[k].1;
                    overlap.push(format!("{k} in {}", x.show(d)));
                }
            }
            if !disjoint {
                let shared = if overlap.is_empty() {
                    "they constrain different features".to_string()
                } else {
                    overlap.join(", ")
                };
                out.push(
                    Diag::warning(
                        "overlap",
                        c.classes[j].name_span,
                        format!(
                            "classes `{}` and `{}` may overlap ({shared}); `{}` wins ({})",
                            infos[i].name,
                            infos[j].name,
                            infos[i].name,
                            why_first(i, j)
                        ),
                    )
                    .label("overlaps an earlier class")
                    .related(c.classes[i].name_span, "wins the overlap"),
                );
            }
        }
    }
    // a group box against the class's own size bounds: the union is classified again, so a
    // box longer than the class admits only lets groups form that the re-check then undoes, and
    // a box shorter than one piece of the class can never hold two
    for (i, k) in c.classes.iter().enumerate() {
        let Some((g, span)) = k.group else { continue };
        if empty[i] {
            continue;
        }
        for (key, side, what) in [("length", g.max_length, "longer"), ("width", g.max_width, "shorter")] {
            let iv = range_of(&boxes[i], key);
            let m = |v: f64| fmt_quantity(v, Dims::LENGTH);
            if side < iv.lo {
                out.push(
                    Diag::warning(
                        "group-never-joins",
                        span,
                        format!(
                            "class `{}` never groups: the box's {what} side {} is below the class's least `{key}` {}",
                            infos[i].name,
                            m(side),
                            m(iv.lo)
                        ),
                    )
                    .label("no two pieces fit this box")
                    .hint("the box bounds the whole marking: give it the size of the largest one"),
                );
            } else if iv.hi.is_finite() && side > iv.hi {
                out.push(
                    Diag::warning(
                        "group-exceeds-class",
                        span,
                        format!(
                            "class `{}`: the group box's {what} side {} exceeds the class's `{key}` bound {}",
                            infos[i].name,
                            m(side),
                            m(iv.hi)
                        ),
                    )
                    .label("larger groups are classified again and fail")
                    .hint(format!("a joined piece must still match the class: a box up to {} says the same", m(iv.hi))),
                );
            }
        }
    }
    // gaps between neighbouring classes along one feature
    let mut keys: Vec<String> = boxes.iter().flat_map(|b| b.dims.keys().cloned()).collect();
    keys.sort();
    keys.dedup();
    for key in keys.iter().filter(|k| lookup(k).is_some()) {
        let mut bands: Vec<(Interval, usize, Dims)> = boxes
            .iter()
            .enumerate()
            .filter(|(i, _)| !empty[*i])
            .filter_map(|(i, b)| b.dims.get(key).map(|(iv, d)| (*iv, i, *d)))
            .filter(|(iv, _, _)| iv.lo.is_finite() || iv.hi.is_finite())
            .collect();
        if bands.len() < 2 {
            continue;
        }
        bands.sort_by(|a, b| a.0.lo.total_cmp(&b.0.lo).then(a.1.cmp(&b.1)));
        let mut reach = bands[0].0;
        let mut reach_class = bands[0].1;
        for (iv, k, d) in &bands[1..] {
            let gap = iv.lo > reach.hi || (iv.lo == reach.hi && reach.hi_open && iv.lo_open);
            if gap && reach.hi.is_finite() {
                let g = Interval { lo: reach.hi, hi: iv.lo, lo_open: !reach.hi_open, hi_open: !iv.lo_open };
                out.push(
                    Diag::warning(
                        "gap",
                        c.classes[*k].name_span,
                        format!(
                            "no class covers `{key}` in {} between `{}` and `{}`",
                            g.show(*d),
                            infos[reach_class].name,
                            infos[*k].name
                        ),
                    )
                    .label("band starts here")
                    .related(c.classes[reach_class].name_span, "band below ends here")
                    .hint("features in the gap stay unclassified; widen a band or add a class if that is not intended"),
                );
            }
            if iv.hi > reach.hi || (iv.hi == reach.hi && !iv.hi_open) {
                reach = Interval { lo: reach.lo, hi: iv.hi, lo_open: reach.lo_open, hi_open: iv.hi_open };
                reach_class = *k;
            }
        }
    }
    diag::sort(&mut out);
    CheckReport { diagnostics: out, sources: Arc::new(rules.sources().clone()) }
}
