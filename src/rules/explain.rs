//! `rules explain`: for one feature vector, every class's predicate term by term — the value,
//! pass or fail, the margin — the winner and why, and the class that came closest to winning.
//! For each matching class it also walks the `derive` rules (e.g. `color`), term by term, up to
//! the rule that gives each attribute its value, so the colour decision (RGB or its intensity
//! fallback) is as traceable as the class.
use super::RuleSet;
use super::compile::tree_terms;
use super::units::{fmt_num, fmt_quantity};
use crate::features::FeatureVector;
use serde::Serialize;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TermExplain {
    /// The comparison as written in the rule file.
    pub text: String,
    /// The quantity tested (`width`, `length / width`).
    pub quantity: String,
    /// Its value in base units (None = unknown).
    pub value: Option<f64>,
    pub pass: bool,
    /// Signed normalised margin (None = unknown value).
    pub margin: Option<f64>,
    /// `file:line:col` of the term.
    pub at: String,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassExplain {
    pub class: String,
    pub rule_id: String,
    pub matched: bool,
    /// Predicate margin (and → min, or → max, not → −).
    pub margin: Option<f64>,
    pub confidence: f64,
    pub terms: Vec<TermExplain>,
    /// Derived attributes (for matching classes only; empty otherwise).
    pub derives: Vec<DeriveExplain>,
    /// The class's `group` clause: its pieces join with their neighbours into one marking
    /// after classification (so a run's grouped piece was explained as the union).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub group: Option<super::GroupSpec>,
}

/// One `derive NAME = "VALUE" when …` rule as evaluated.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DeriveRuleExplain {
    pub value: String,
    /// `otherwise` (no condition).
    pub otherwise: bool,
    pub holds: bool,
    pub terms: Vec<TermExplain>,
}

/// One derived attribute: the rules tried in order, up to and including the first that holds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DeriveExplain {
    pub attr: String,
    /// The value given (None: no rule held, the attribute is left out).
    pub value: Option<String>,
    pub rules: Vec<DeriveRuleExplain>,
    /// Rules after the one that held, not evaluated.
    pub not_tried: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Explanation {
    pub standard: String,
    pub classes: Vec<ClassExplain>,
    pub winner: Option<String>,
    pub reason: String,
    /// The non-winning class with the largest margin.
    pub closest_loser: Option<String>,
}

fn finite(v: f64) -> Option<f64> {
    if v.is_finite() {
        Some(v)
    } else if v == f64::MAX || v == f64::INFINITY {
        Some(f64::MAX)
    } else {
        None
    }
}

/// Every term of a compiled predicate, evaluated on `f`.
fn explain_terms(rules: &RuleSet, tree: &super::compile::PredTree, f: &FeatureVector) -> Vec<TermExplain> {
    let c = rules.compiled();
    let map = rules.sources();
    tree_terms(tree)
        .into_iter()
        .map(|t| {
            let (term, m) = (&c.terms[t as usize], &c.meta[t as usize]);
            let v = term.value(&c.code, &f.values);
            let (line, col) = map.line_col(m.span.file, m.span.start);
            TermExplain {
                text: m.text.clone(),
                quantity: m.key.clone(),
                value: if v.is_nan() { None } else { Some(v) },
                pass: term.holds(v),
                margin: finite(term.margin(v)),
                at: format!("{}:{line}:{col}", map.name(m.span.file)),
            }
        })
        .collect()
}

/// The derive rules of class `k` on `f`, as `RuleSet::derive` applies them.
fn explain_derives(rules: &RuleSet, k: &super::compile::CClass, f: &FeatureVector) -> Vec<DeriveExplain> {
    let c = rules.compiled();
    k.derives
        .iter()
        .map(|d| {
            let mut out = DeriveExplain { attr: d.attr.clone(), value: None, rules: Vec::new(), not_tried: 0 };
            for (i, (cond, value)) in d.rules.iter().enumerate() {
                let (holds, terms) = match cond {
                    None => (true, Vec::new()),
                    Some(p) => (p.pred.holds(&c.terms, &c.code, &f.values), explain_terms(rules, &p.tree, f)),
                };
                out.rules.push(DeriveRuleExplain { value: value.clone(), otherwise: cond.is_none(), holds, terms });
                if holds {
                    out.value = Some(value.clone());
                    out.not_tried = d.rules.len() - i - 1;
                    break;
                }
            }
            out
        })
        .collect()
}

/// Explains how `rules` classifies `f`.
pub fn explain(rules: &RuleSet, f: &FeatureVector) -> Explanation {
    let c = rules.compiled();
    let mut classes = Vec::new();
    for (k, info) in c.classes.iter().zip(rules.classes()) {
        let terms = explain_terms(rules, &k.pred.tree, f);
        let matched = k.pred.pred.holds(&c.terms, &c.code, &f.values);
        let margin = k.pred.pred.margin(&c.terms, &c.code, &f.values);
        classes.push(ClassExplain {
            class: info.name.clone(),
            rule_id: info.rule_id.clone(),
            matched,
            margin: finite(margin),
            confidence: if matched {
                super::eval::class_confidence(
                    margin,
                    f.values[crate::features::registry::idx::POINTS],
                    k.steepness,
                    k.support,
                    &k.calibration,
                )
            } else {
                0.0
            },
            terms,
            derives: if matched { explain_derives(rules, k, f) } else { Vec::new() },
            group: k.group.map(|(g, _)| g),
        });
    }
    let winner = classes.iter().position(|x| x.matched);
    let closest = classes
        .iter()
        .enumerate()
        .filter(|(i, _)| Some(*i) != winner)
        .max_by(|a, b| {
            a.1.margin
                .unwrap_or(f64::NEG_INFINITY)
                .total_cmp(&b.1.margin.unwrap_or(f64::NEG_INFINITY))
                .then(b.0.cmp(&a.0))
        })
        .map(|(_, x)| x.class.clone());
    let reason = match winner {
        Some(w) => {
            let also: Vec<&str> = classes[w + 1..].iter().filter(|x| x.matched).map(|x| x.class.as_str()).collect();
            let mut r = format!(
                "`{}` is the first class in evaluation order whose predicate holds (margin {}, confidence {})",
                classes[w].class,
                classes[w].margin.map(fmt_num).unwrap_or_else(|| "unknown".into()),
                fmt_num(classes[w].confidence)
            );
            if !also.is_empty() {
                r.push_str(&format!("; also matched but tried later: {}", also.join(", ")));
            }
            r
        }
        None => "no class's predicate holds".to_string(),
    };
    Explanation {
        standard: rules.standard().id.clone(),
        classes,
        winner: winner.map(|w| rules.classes()[w].name.clone()),
        reason,
        closest_loser: closest,
    }
}

/// One line on a `group` clause, for `explain` and `doc`.
pub fn group_text(g: &super::GroupSpec) -> String {
    let m = |v: f64| fmt_quantity(v, super::units::Dims::LENGTH);
    format!(
        "group: pieces within {} of each other join into one (box up to {} × {}), classified again as the union",
        m(g.within),
        m(g.max_length),
        m(g.max_width)
    )
}

impl Explanation {
    /// Human-readable report.
    pub fn render(&self, rules: &RuleSet) -> String {
        let c = rules.compiled();
        let mut s = String::new();
        let term_line = |s: &mut String, indent: &str, t: &TermExplain, dims| {
            s.push_str(&format!(
                "{indent}{} {:<48} {} = {}{}  [{}]\n",
                if t.pass { "pass" } else { "FAIL" },
                t.text,
                t.quantity,
                t.value.map(|v| fmt_quantity(v, dims)).unwrap_or_else(|| "unknown".into()),
                t.margin.map(|m| format!(", margin {}", fmt_num(m))).unwrap_or_default(),
                t.at
            ));
        };
        for (x, k) in self.classes.iter().zip(&c.classes) {
            s.push_str(&format!(
                "{} {} ({}): {}{}\n",
                if x.matched { "✔" } else { "✘" },
                x.class,
                x.rule_id,
                if x.matched { "matches" } else { "fails" },
                x.margin.map(|m| format!(", margin {}", fmt_num(m))).unwrap_or_default()
            ));
            for (t, ti) in x.terms.iter().zip(tree_terms(&k.pred.tree)) {
                term_line(&mut s, "    ", t, c.meta[ti as usize].dims);
            }
            if let Some(g) = &x.group {
                s.push_str(&format!("    {}\n", group_text(g)));
            }
            for (d, cd) in x.derives.iter().zip(&k.derives) {
                s.push_str(&format!(
                    "    derive {} = {}\n",
                    d.attr,
                    d.value.as_ref().map(|v| format!("\"{v}\"")).unwrap_or_else(|| "(none: no rule holds)".into())
                ));
                for (r, (cond, _)) in d.rules.iter().zip(&cd.rules) {
                    let when = if r.otherwise {
                        "otherwise"
                    } else if r.holds {
                        "holds"
                    } else {
                        "fails"
                    };
                    s.push_str(&format!("      {} \"{}\" {when}\n", if r.holds { "✔" } else { "✘" }, r.value));
                    if let Some(p) = cond {
                        for (t, ti) in r.terms.iter().zip(tree_terms(&p.tree)) {
                            term_line(&mut s, "          ", t, c.meta[ti as usize].dims);
                        }
                    }
                }
                if d.not_tried > 0 {
                    s.push_str(&format!("      ({} later rule(s) not tried)\n", d.not_tried));
                }
            }
        }
        s.push_str(&format!("winner: {}\n", self.winner.as_deref().unwrap_or("none")));
        s.push_str(&format!("why: {}\n", self.reason));
        if let Some(l) = &self.closest_loser {
            s.push_str(&format!("closest loser: {l}\n"));
        }
        s
    }
}
