//! `rules diff`: the change impact of editing a standard. Re-classifies the cluster records a run
//! cached in `clusters.json` under an old and a new rule file and reports what changed — counts
//! by from → to, every changed cluster by id, a GeoJSON of their footprints — beside a summary of
//! the edit itself (constants, classes, changed source lines). Also the `clusters.json` helpers
//! `rules explain --run` uses. No terminal I/O here: the CLI picks the format and prints.
use super::RuleSet;
use super::check::Interval;
use super::compile::{Compiled, CompiledPred, PredTree, tree_terms};
use super::units::{Dims, fmt_num, fmt_quantity};
use crate::error::{Error, Result};
use crate::features::{FeatureVector, registry::lookup};
use crate::pipeline::run::ClusterRecord;
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// Confidence differences below this are float noise, not a change.
const CONFIDENCE_EPS: f64 = 1e-9;
/// Label of "no class" in transitions and tables.
pub const NONE: &str = "none";

/// Which rule file a side of the diff is.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RulesSide {
    /// Name of the root source (the path it was loaded from).
    pub file: String,
    pub standard: String,
    pub version: String,
    pub hash: String,
}

/// How a cluster's outcome changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ChangeKind {
    /// No class before, a class now: a feature appears in the output.
    Added,
    /// A class before, none now: a feature disappears.
    Removed,
    /// Another class.
    Reclassified,
    /// Same class, other attributes (e.g. `style`, `color`).
    Attributes,
}

impl ChangeKind {
    pub fn as_str(self) -> &'static str {
        match self {
            ChangeKind::Added => "added",
            ChangeKind::Removed => "removed",
            ChangeKind::Reclassified => "reclassified",
            ChangeKind::Attributes => "attributes",
        }
    }
}

/// One cluster whose class or attributes differ between the two rule files.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClusterChange {
    pub id: String,
    pub kind: ChangeKind,
    /// Rule-file class under OLD / NEW (`None`: unclassified).
    pub from: Option<String>,
    pub to: Option<String>,
    /// Output class each publishes as (`lane_line`, `stop_line`, ...).
    pub from_output: Option<String>,
    pub to_output: Option<String>,
    pub old_confidence: Option<f64>,
    pub new_confidence: Option<f64>,
    pub old_attributes: BTreeMap<String, String>,
    pub new_attributes: BTreeMap<String, String>,
    /// Footprint ring, projected coordinates (from `clusters.json`).
    pub footprint: Vec<[f64; 2]>,
}

/// Number of clusters that went from one class to another (`none` = unclassified).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Transition {
    pub from: String,
    pub to: String,
    pub count: usize,
}

/// Clusters of one class under OLD and under NEW.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ClassCount {
    pub class: String,
    pub old: usize,
    pub new: usize,
}

/// A constant whose value changed, appeared or disappeared (values formatted with units).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ConstantChange {
    pub name: String,
    pub old: Option<String>,
    pub new: Option<String>,
}

/// A class that was added, removed or changed, with what changed in it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ClassChange {
    pub class: String,
    /// `added`, `removed` or `changed`.
    pub change: String,
    pub details: Vec<String>,
}

/// One changed line of a rule source (no context lines).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct SourceLine {
    /// File name as NEW names it (as OLD names it for removed files).
    pub file: String,
    /// `-` (only in OLD) or `+` (only in NEW).
    pub op: char,
    /// 1-based line number in the OLD (for `-`) or NEW (for `+`) file.
    pub line: usize,
    pub text: String,
}

/// The whole report of `rules diff`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RuleDiff {
    pub old: RulesSide,
    pub new: RulesSide,
    /// Cluster records re-classified.
    pub records: usize,
    /// Records whose class or attributes changed (`changes.len()`).
    pub changed: usize,
    /// Records with the same class and attributes but another confidence.
    pub confidence_only: usize,
    /// Records whose class stored in `clusters.json` is not what OLD gives them: the run was made
    /// with other rules, so OLD is not the baseline of the published output.
    pub stored_mismatch: usize,
    /// A few ids of such records (the first in id order), to look at with `rules explain --run`.
    pub stored_mismatch_examples: Vec<String>,
    /// Class changes (from ≠ to), largest first.
    pub transitions: Vec<Transition>,
    /// Every class of either file (and `none`), with its count under OLD and NEW.
    pub counts: Vec<ClassCount>,
    /// Changed clusters, in id order.
    pub changes: Vec<ClusterChange>,
    pub constants: Vec<ConstantChange>,
    pub classes: Vec<ClassChange>,
    pub source: Vec<SourceLine>,
}

/// Reads `DIR/clusters.json` (written by `roadcode run`).
pub fn load_clusters(run_dir: &Path) -> Result<Vec<ClusterRecord>> {
    let path = run_dir.join("clusters.json");
    let bytes = std::fs::read(&path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            Error::input(
                &path,
                "file",
                "no clusters.json here: is this the output folder of `roadcode run` (made by this version)?",
            )
        } else {
            Error::io(&path, e)
        }
    })?;
    serde_json::from_slice(&bytes).map_err(|e| {
        Error::input(&path, format!("line {} column {}", e.line(), e.column()), format!("not a cluster list: {e}"))
    })
}

/// The `crs` member of `DIR/features.geojson`, if the file exists and has one.
pub fn run_crs(run_dir: &Path) -> Result<Option<serde_json::Value>> {
    #[derive(serde::Deserialize)]
    struct OnlyCrs {
        crs: Option<serde_json::Value>,
    }
    let path = run_dir.join("features.geojson");
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(Error::io(&path, e)),
    };
    let only: OnlyCrs = serde_json::from_slice(&bytes).map_err(|e| {
        Error::input(&path, format!("line {} column {}", e.line(), e.column()), format!("not GeoJSON: {e}"))
    })?;
    Ok(only.crs)
}

/// Rebuilds a record's feature vector by registry name. A name the registry does not know is an
/// error (the run was made by another roadcode version); a registry feature the record lacks stays
/// unknown.
pub fn feature_vector(record: &ClusterRecord) -> std::result::Result<FeatureVector, String> {
    let mut f = FeatureVector::default();
    for (name, value) in &record.features {
        let i = lookup(name).ok_or_else(|| {
            format!("unknown feature `{name}` (the run was made by another roadcode version; re-run it)")
        })?;
        f.set(i, value.unwrap_or(f64::NAN));
    }
    Ok(f)
}

/// The record with `id`, or an error naming the file, the number of records and the closest ids.
pub fn find_cluster<'a>(records: &'a [ClusterRecord], id: &str, clusters_file: &Path) -> Result<&'a ClusterRecord> {
    if let Some(r) = records.iter().find(|r| r.id == id) {
        return Ok(r);
    }
    let prefixed: Vec<&str> = records.iter().map(|r| r.id.as_str()).filter(|r| r.starts_with(id)).take(4).collect();
    let hint = if !prefixed.is_empty() {
        format!(" (did you mean {}?)", prefixed.iter().map(|s| format!("`{s}`")).collect::<Vec<_>>().join(", "))
    } else {
        let ids: Vec<&str> = records.iter().map(|r| r.id.as_str()).collect();
        crate::util::did_you_mean(id, &ids).map(|s| format!(" (did you mean `{s}`?)")).unwrap_or_default()
    };
    Err(Error::input(
        clusters_file,
        format!("cluster `{id}`"),
        format!("no such cluster among its {} records{hint}", records.len()),
    ))
}

/// One record's outcome under one rule set.
#[derive(Debug, Clone, PartialEq)]
struct Outcome {
    class: Option<usize>,
    confidence: Option<f64>,
    attributes: BTreeMap<String, String>,
}

fn outcome(rules: &RuleSet, f: &FeatureVector) -> Outcome {
    match rules.classify(f) {
        Some(d) => Outcome {
            class: Some(d.class),
            confidence: Some(d.confidence),
            attributes: rules.derive(d.class, f).into_iter().collect(),
        },
        None => Outcome { class: None, confidence: None, attributes: BTreeMap::new() },
    }
}

fn side(rules: &RuleSet) -> RulesSide {
    let st = rules.standard();
    RulesSide {
        file: rules.sources().name(0).to_string(),
        standard: st.id.clone(),
        version: st.version.clone(),
        hash: rules.source_hash().to_string(),
    }
}

/// Re-classifies every record under `old` and `new` and reports the difference. `clusters_file`
/// names the records' file in errors (a record with a feature the registry does not know).
pub fn diff(old: &RuleSet, new: &RuleSet, records: &[ClusterRecord], clusters_file: &Path) -> Result<RuleDiff> {
    let outcomes: Vec<(Outcome, Outcome)> = records
        .par_iter()
        .enumerate()
        .map(|(n, r)| {
            let f = feature_vector(r)
                .map_err(|m| Error::input(clusters_file, format!("record {} (`{}`)", n + 1, r.id), m))?;
            Ok((outcome(old, &f), outcome(new, &f)))
        })
        .collect::<Result<_>>()?;

    let name = |rules: &RuleSet, c: Option<usize>| c.map(|i| rules.classes()[i].name.clone());
    let output = |rules: &RuleSet, c: Option<usize>| c.map(|i| rules.classes()[i].output.as_str().to_string());
    let label = |n: &Option<String>| n.clone().unwrap_or_else(|| NONE.to_string());

    let mut transitions: BTreeMap<(String, String), usize> = BTreeMap::new();
    let mut counts: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for info in old.classes() {
        counts.entry(info.name.clone()).or_default();
    }
    for info in new.classes() {
        counts.entry(info.name.clone()).or_default();
    }
    counts.entry(NONE.to_string()).or_default();
    let mut changes = Vec::new();
    let (mut confidence_only, mut mismatches) = (0, Vec::new());
    for (r, (o, n)) in records.iter().zip(&outcomes) {
        let (from, to) = (name(old, o.class), name(new, n.class));
        counts.get_mut(&label(&from)).expect("every class counted").0 += 1;
        counts.get_mut(&label(&to)).expect("every class counted").1 += 1;
        if r.class != from {
            mismatches.push(r.id.clone());
        }
        let kind = match (&from, &to) {
            (None, Some(_)) => Some(ChangeKind::Added),
            (Some(_), None) => Some(ChangeKind::Removed),
            (Some(a), Some(b)) if a != b => Some(ChangeKind::Reclassified),
            (Some(_), Some(_)) if o.attributes != n.attributes => Some(ChangeKind::Attributes),
            _ => None,
        };
        let Some(kind) = kind else {
            let (a, b) = (o.confidence.unwrap_or(0.0), n.confidence.unwrap_or(0.0));
            if (a - b).abs() > CONFIDENCE_EPS {
                confidence_only += 1;
            }
            continue;
        };
        if kind != ChangeKind::Attributes {
            *transitions.entry((label(&from), label(&to))).or_default() += 1;
        }
        changes.push(ClusterChange {
            id: r.id.clone(),
            kind,
            from_output: output(old, o.class),
            to_output: output(new, n.class),
            from,
            to,
            old_confidence: o.confidence,
            new_confidence: n.confidence,
            old_attributes: o.attributes.clone(),
            new_attributes: n.attributes.clone(),
            footprint: r.footprint.clone(),
        });
    }
    changes.sort_by(|a, b| a.id.cmp(&b.id));
    mismatches.sort();
    let mut transitions: Vec<Transition> =
        transitions.into_iter().map(|((from, to), count)| Transition { from, to, count }).collect();
    transitions.sort_by(|a, b| b.count.cmp(&a.count).then_with(|| (&a.from, &a.to).cmp(&(&b.from, &b.to))));
    // Classes in NEW's evaluation order, then those only OLD has, then `none`.
    let mut order: Vec<String> = new.classes().iter().map(|c| c.name.clone()).collect();
    order.extend(old.classes().iter().map(|c| c.name.clone()).filter(|n| new.class_index(n).is_none()));
    order.push(NONE.to_string());
    let counts = order.into_iter().map(|c| ClassCount { old: counts[&c].0, new: counts[&c].1, class: c }).collect();

    Ok(RuleDiff {
        old: side(old),
        new: side(new),
        records: records.len(),
        changed: changes.len(),
        confidence_only,
        stored_mismatch: mismatches.len(),
        stored_mismatch_examples: mismatches.into_iter().take(5).collect(),
        transitions,
        counts,
        changes,
        constants: constant_changes(old.compiled(), new.compiled()),
        classes: class_changes(old, new),
        source: source_changes(old, new),
    })
}

fn constant_changes(old: &Compiled, new: &Compiled) -> Vec<ConstantChange> {
    let show = |c: &super::compile::ConstInfo| fmt_quantity(c.value, c.dims);
    let olds: BTreeMap<&str, String> = old.constants.iter().map(|c| (c.name.as_str(), show(c))).collect();
    let news: BTreeMap<&str, String> = new.constants.iter().map(|c| (c.name.as_str(), show(c))).collect();
    let mut names: Vec<&str> = olds.keys().chain(news.keys()).copied().collect();
    names.sort_unstable();
    names.dedup();
    names
        .into_iter()
        .filter(|n| olds.get(n) != news.get(n))
        .map(|n| ConstantChange { name: n.to_string(), old: olds.get(n).cloned(), new: news.get(n).cloned() })
        .collect()
}

/// A term as the comparison sees it: what it tests, and its resolved bounds.
#[derive(Debug, Clone, PartialEq)]
struct TermSig {
    text: String,
    key: String,
    bounds: String,
}

fn term_sigs(c: &Compiled, p: &CompiledPred) -> Vec<TermSig> {
    tree_terms(&p.tree)
        .into_iter()
        .map(|t| {
            let (term, meta) = (&c.terms[t as usize], &c.meta[t as usize]);
            // A term's recorded text can run on into a trailing comment; the comparison is the part before it.
            let text = meta.text.split('#').next().unwrap_or_default().trim().to_string();
            TermSig { text, key: meta.key.clone(), bounds: show_bounds(term, meta.dims) }
        })
        .collect()
}

fn show_bounds(t: &super::eval::Term, dims: Dims) -> String {
    if t.not_equal {
        return format!("≠ {}", fmt_quantity(t.lo, dims));
    }
    match (t.lo.is_finite(), t.hi.is_finite()) {
        (true, true) => Interval { lo: t.lo, hi: t.hi, lo_open: !t.lo_incl, hi_open: !t.hi_incl }.show(dims),
        (true, false) => format!("{} {}", if t.lo_incl { "≥" } else { ">" }, fmt_quantity(t.lo, dims)),
        (false, true) => format!("{} {}", if t.hi_incl { "≤" } else { "<" }, fmt_quantity(t.hi, dims)),
        (false, false) => "any".to_string(),
    }
}

/// The and/or/not shape of a predicate with its terms as placeholders.
fn shape(t: &PredTree) -> String {
    match t {
        PredTree::Term(_) => "t".into(),
        PredTree::Not(x) => format!("not({})", shape(x)),
        PredTree::And(v) => format!("and({})", v.iter().map(shape).collect::<Vec<_>>().join(",")),
        PredTree::Or(v) => format!("or({})", v.iter().map(shape).collect::<Vec<_>>().join(",")),
    }
}

/// What differs between two compiled predicates, one line per difference.
fn predicate_details(what: &str, old: (&Compiled, &CompiledPred), new: (&Compiled, &CompiledPred)) -> Vec<String> {
    let (a, b) = (term_sigs(old.0, old.1), term_sigs(new.0, new.1));
    let same_terms = a.len() == b.len() && a.iter().zip(&b).all(|(x, y)| x.key == y.key);
    if same_terms && shape(&old.1.tree) == shape(&new.1.tree) {
        a.iter()
            .zip(&b)
            .filter(|(x, y)| x.bounds != y.bounds)
            .map(|(x, y)| format!("{what}: `{}`: {} → {}", y.text, x.bounds, y.bounds))
            .collect()
    } else if a == b {
        vec![format!("{what}: and/or/not structure changed")]
    } else {
        let show = |v: &[TermSig]| v.iter().map(|t| format!("{} {}", t.key, t.bounds)).collect::<Vec<_>>().join("; ");
        vec![format!("{what} rewritten: was {}; now {}", show(&a), show(&b))]
    }
}

pub(super) fn class_changes(old: &RuleSet, new: &RuleSet) -> Vec<ClassChange> {
    let (oc, nc) = (old.compiled(), new.compiled());
    let mut out = Vec::new();
    for (ni, info) in new.classes().iter().enumerate() {
        let Some(oi) = old.class_index(&info.name) else {
            out.push(ClassChange {
                class: info.name.clone(),
                change: "added".into(),
                details: vec![format!("evaluation position {}", ni + 1)],
            });
            continue;
        };
        let (o, n) = (&oc.classes[oi], &nc.classes[ni]);
        let oinfo = &old.classes()[oi];
        let mut details = Vec::new();
        if oi != ni {
            details.push(format!("evaluation position {} → {}", oi + 1, ni + 1));
        }
        if oinfo.output != info.output {
            details.push(format!("output {} → {}", oinfo.output.as_str(), info.output.as_str()));
        }
        if oinfo.layer != info.layer {
            details.push(format!("layer \"{}\" → \"{}\"", oinfo.layer, info.layer));
        }
        if oinfo.rule_id != info.rule_id {
            details.push(format!("rule id {} → {}", oinfo.rule_id, info.rule_id));
        }
        details.extend(predicate_details("when", (oc, &o.pred), (nc, &n.pred)));
        if o.steepness != n.steepness {
            details.push(format!("confidence steepness {} → {}", fmt_num(o.steepness), fmt_num(n.steepness)));
        }
        if o.support != n.support {
            let show = |s: Option<f64>| s.map_or("none".to_string(), |v| format!("{} points", fmt_num(v)));
            details.push(format!("confidence support {} → {}", show(o.support), show(n.support)));
        }
        if o.calibration != n.calibration {
            let show = |k: &[(f64, f64)]| {
                if k.is_empty() {
                    "none".to_string()
                } else {
                    k.iter().map(|(r, p)| format!("{} -> {}", fmt_num(*r), fmt_num(*p))).collect::<Vec<_>>().join(", ")
                }
            };
            details.push(format!("calibrate {} → {}", show(&o.calibration), show(&n.calibration)));
        }
        if o.group.map(|g| g.0) != n.group.map(|g| g.0) {
            let show = |g: Option<(super::GroupSpec, super::ast::Span)>| match g {
                None => "none".to_string(),
                Some((g, _)) => format!(
                    "within {} max {} x {}",
                    fmt_quantity(g.within, Dims::LENGTH),
                    fmt_quantity(g.max_length, Dims::LENGTH),
                    fmt_quantity(g.max_width, Dims::LENGTH)
                ),
            };
            // The records are the pieces the run grouped; which pieces join is decided on the
            // points, so re-classifying the records cannot show it.
            details.push(format!("group: {} → {} (re-run to see which pieces join)", show(o.group), show(n.group)));
        }
        if o.attrs != n.attrs {
            let show =
                |v: &[(String, String)]| v.iter().map(|(k, x)| format!("{k} = \"{x}\"")).collect::<Vec<_>>().join(", ");
            details.push(format!("attr: {} → {}", show(&o.attrs), show(&n.attrs)));
        }
        let attrs: std::collections::BTreeSet<&str> =
            o.derives.iter().chain(&n.derives).map(|d| d.attr.as_str()).collect();
        for attr in attrs {
            let find = |c: &super::compile::CClass| c.derives.iter().find(|d| d.attr == attr).cloned();
            match (find(o), find(n)) {
                (None, Some(_)) => details.push(format!("derive {attr}: added")),
                (Some(_), None) => details.push(format!("derive {attr}: removed")),
                (Some(a), Some(b)) => {
                    let values = |d: &super::compile::CDerive| d.rules.iter().map(|r| r.1.clone()).collect::<Vec<_>>();
                    if values(&a) != values(&b) {
                        details.push(format!(
                            "derive {attr}: values {} → {}",
                            values(&a).join("/"),
                            values(&b).join("/")
                        ));
                        continue;
                    }
                    for ((ca, va), (cb, _)) in a.rules.iter().zip(&b.rules) {
                        let what = format!("derive {attr} = \"{va}\"");
                        match (ca, cb) {
                            (Some(pa), Some(pb)) => details.extend(predicate_details(&what, (oc, pa), (nc, pb))),
                            (None, None) => {}
                            _ => details.push(format!("{what}: condition added or removed")),
                        }
                    }
                }
                (None, None) => {}
            }
        }
        if !details.is_empty() {
            out.push(ClassChange { class: info.name.clone(), change: "changed".into(), details });
        }
    }
    for info in old.classes().iter().filter(|c| new.class_index(&c.name).is_none()) {
        out.push(ClassChange { class: info.name.clone(), change: "removed".into(), details: vec![] });
    }
    out
}

fn base_name(name: &str) -> &str {
    Path::new(name).file_name().and_then(|n| n.to_str()).unwrap_or(name)
}

/// Changed lines of the sources: the two roots against each other, other files (includes, bases)
/// paired by file name.
fn source_changes(old: &RuleSet, new: &RuleSet) -> Vec<SourceLine> {
    let (om, nm) = (&old.sources().files, &new.sources().files);
    let mut out = Vec::new();
    let mut paired_old = vec![false; om.len()];
    for (ni, (nname, nsrc)) in nm.iter().enumerate() {
        let oi = if ni == 0 {
            (!om.is_empty()).then_some(0)
        } else {
            (1..om.len()).find(|&i| !paired_old[i] && base_name(&om[i].0) == base_name(nname))
        };
        let osrc = oi.map(|i| {
            paired_old[i] = true;
            om[i].1.as_str()
        });
        out.extend(line_diff(osrc.unwrap_or(""), nsrc, nname));
    }
    for (i, (oname, osrc)) in om.iter().enumerate() {
        if !paired_old[i] {
            out.extend(line_diff(osrc, "", oname));
        }
    }
    out
}

/// Lines only in `a` (`-`) or only in `b` (`+`) by a longest common subsequence, in file order
/// (each run of removals before the additions that replace it).
pub fn line_diff(a: &str, b: &str, file: &str) -> Vec<SourceLine> {
    let (a, b): (Vec<&str>, Vec<&str>) = (a.lines().collect(), b.lines().collect());
    // Trim the common head and tail so the quadratic table covers only the edited middle.
    let head = a.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let tail = a[head..].iter().rev().zip(b[head..].iter().rev()).take_while(|(x, y)| x == y).count();
    let (am, bm) = (&a[head..a.len() - tail], &b[head..b.len() - tail]);
    let (n, m) = (am.len(), bm.len());
    let mut lcs = vec![0u32; (n + 1) * (m + 1)];
    let at = |i: usize, j: usize| i * (m + 1) + j;
    for i in (0..n).rev() {
        for j in (0..m).rev() {
            lcs[at(i, j)] =
                if am[i] == bm[j] { lcs[at(i + 1, j + 1)] + 1 } else { lcs[at(i + 1, j)].max(lcs[at(i, j + 1)]) };
        }
    }
    let (mut i, mut j, mut out) = (0, 0, Vec::new());
    let line = |op: char, k: usize, text: &str| SourceLine {
        file: file.to_string(),
        op,
        line: head + k + 1,
        text: text.to_string(),
    };
    let mut pending_plus = Vec::new();
    while i < n || j < m {
        if i < n && j < m && am[i] == bm[j] {
            out.append(&mut pending_plus);
            i += 1;
            j += 1;
        } else if i < n && (j == m || lcs[at(i + 1, j)] >= lcs[at(i, j + 1)]) {
            out.push(line('-', i, am[i]));
            i += 1;
        } else {
            pending_plus.push(line('+', j, bm[j]));
            j += 1;
        }
    }
    out.append(&mut pending_plus);
    out
}

/// Coordinates to the millimetre: the footprints are no more precise, and the text stays short and stable.
fn mm(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

impl RuleDiff {
    /// Whether any cluster changed class or attributes.
    pub fn has_changes(&self) -> bool {
        self.changed > 0
    }

    /// The changed clusters as a GeoJSON FeatureCollection of footprint polygons (properties id,
    /// kind, from, to, from_output, to_output, old_confidence, new_confidence), coordinates to the
    /// millimetre; `crs` is the run's `crs` member, copied as is.
    pub fn changes_geojson(&self, crs: Option<&serde_json::Value>) -> String {
        use serde_json::{Value, json};
        let features: Vec<Value> = self
            .changes
            .iter()
            .map(|c| {
                json!({
                    "type": "Feature",
                    "id": c.id,
                    "geometry": { "type": "Polygon", "coordinates": [c.footprint.iter().map(|p| [mm(p[0]), mm(p[1])]).collect::<Vec<_>>()] },
                    "properties": {
                        "id": c.id,
                        "kind": c.kind.as_str(),
                        "from": c.from.as_deref().unwrap_or(NONE),
                        "to": c.to.as_deref().unwrap_or(NONE),
                        "from_output": c.from_output,
                        "to_output": c.to_output,
                        "old_confidence": c.old_confidence,
                        "new_confidence": c.new_confidence,
                    }
                })
            })
            .collect();
        let mut fc = serde_json::Map::new();
        fc.insert("type".into(), "FeatureCollection".into());
        fc.insert("name".into(), "rules_diff".into());
        if let Some(crs) = crs {
            fc.insert("crs".into(), crs.clone());
        }
        fc.insert("features".into(), Value::Array(features));
        let mut s = serde_json::to_string(&Value::Object(fc)).expect("GeoJSON serialises");
        s.push('\n');
        s
    }

    /// Human-readable report: the edit, the counts, the transitions and the changed clusters
    /// (at most `max_rows` of them; the rest are counted).
    pub fn render_text(&self, max_rows: usize) -> String {
        let mut s = String::new();
        let conf = |c: Option<f64>| c.map(|v| format!("{v:.3}")).unwrap_or_else(|| "-".into());
        s.push_str(&format!(
            "old: {} ({} {}, {})\nnew: {} ({} {}, {})\n",
            self.old.file,
            self.old.standard,
            self.old.version,
            &self.old.hash[..self.old.hash.len().min(12)],
            self.new.file,
            self.new.standard,
            self.new.version,
            &self.new.hash[..self.new.hash.len().min(12)]
        ));
        s.push_str("\nrule-file edit:\n");
        if self.constants.is_empty() && self.classes.is_empty() && self.source.is_empty() {
            s.push_str("  (identical)\n");
        }
        for c in &self.constants {
            s.push_str(&format!(
                "  const {}: {} → {}\n",
                c.name,
                c.old.as_deref().unwrap_or("(none)"),
                c.new.as_deref().unwrap_or("(none)")
            ));
        }
        for c in &self.classes {
            s.push_str(&format!("  class {}: {}\n", c.class, c.change));
            for d in &c.details {
                s.push_str(&format!("      {d}\n"));
            }
        }
        let mut file = None;
        for l in &self.source {
            if file != Some(&l.file) {
                s.push_str(&format!("  changed lines of {} (- old line, + new line):\n", l.file));
                file = Some(&l.file);
            }
            s.push_str(&format!("    {} {:>4} | {}\n", l.op, l.line, l.text));
        }
        s.push_str(&format!(
            "\n{} clusters re-classified: {} changed, {} only in confidence\n",
            self.records, self.changed, self.confidence_only
        ));
        if self.stored_mismatch > 0 {
            s.push_str(&format!(
                "note: {} clusters are stored with a class OLD does not give them (the run used other rules), e.g. {}\n",
                self.stored_mismatch,
                self.stored_mismatch_examples.join(", ")
            ));
        }
        let w = self.counts.iter().map(|c| c.class.chars().count()).max().unwrap_or(5).max(5);
        s.push_str(&format!("\n  {:<w$} {:>7} {:>7} {:>7}\n", "class", "old", "new", "delta"));
        for c in self.counts.iter().filter(|c| c.old > 0 || c.new > 0) {
            let d = c.new as i64 - c.old as i64;
            let delta = if d == 0 { String::new() } else { format!("{d:+}") };
            s.push_str(&format!("  {:<w$} {:>7} {:>7} {:>7}\n", c.class, c.old, c.new, delta));
        }
        if !self.transitions.is_empty() {
            s.push_str("\ntransitions:\n");
            for t in &self.transitions {
                s.push_str(&format!("  {:>6}  {} → {}\n", t.count, t.from, t.to));
            }
        }
        if !self.changes.is_empty() {
            let none = NONE.to_string();
            let wf = self.changes.iter().map(|c| c.from.as_ref().unwrap_or(&none).chars().count()).max().unwrap_or(4);
            let wt = self.changes.iter().map(|c| c.to.as_ref().unwrap_or(&none).chars().count()).max().unwrap_or(4);
            let (wf, wt) = (wf.max(4), wt.max(2));
            s.push_str(&format!(
                "\n  {:<16} {:<12} {:<wf$} {:<wt$} {:>8} {:>8}  attributes\n",
                "id", "change", "from", "to", "old conf", "new conf"
            ));
            for c in self.changes.iter().take(max_rows) {
                let attrs = if c.old_attributes == c.new_attributes {
                    String::new()
                } else {
                    let show = |m: &BTreeMap<String, String>| {
                        if m.is_empty() {
                            return "-".to_string();
                        }
                        m.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(",")
                    };
                    format!("{} → {}", show(&c.old_attributes), show(&c.new_attributes))
                };
                s.push_str(&format!(
                    "  {:<16} {:<12} {:<wf$} {:<wt$} {:>8} {:>8}  {}\n",
                    c.id,
                    c.kind.as_str(),
                    c.from.as_ref().unwrap_or(&none),
                    c.to.as_ref().unwrap_or(&none),
                    conf(c.old_confidence),
                    conf(c.new_confidence),
                    attrs
                ));
            }
            if self.changes.len() > max_rows {
                s.push_str(&format!(
                    "  … and {} more (--format json or --out for all)\n",
                    self.changes.len() - max_rows
                ));
            }
        }
        // Padded columns leave trailing blanks (an empty delta); drop them.
        s.lines().map(|l| format!("{}\n", l.trim_end())).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = r#"
standard "T" version "1"
const w_min = 0.30 m
class stop_line layer "stop_lines" {
  when width in w_min .. 0.45 m and length > 2 m
  attr color = "white"
}
class lane_line layer "lane_lines" {
  when width < 0.25 m and length > 1 m
  derive style = "dashed" when length < 6 m
  derive style = "solid" otherwise
}
"#;

    fn record(id: &str, width: f64, length: f64, class: Option<&str>) -> ClusterRecord {
        let mut features: BTreeMap<String, Option<f64>> =
            crate::features::FEATURES.iter().map(|f| (f.name.to_string(), None)).collect();
        features.insert("width".into(), Some(width));
        features.insert("length".into(), Some(length));
        ClusterRecord {
            id: id.into(),
            class: class.map(str::to_string),
            confidence: None,
            features,
            footprint: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 0.0]],
        }
    }

    fn records() -> Vec<ClusterRecord> {
        vec![
            record("c-a", 0.35, 3.0, Some("stop_line")),
            record("c-b", 0.28, 3.0, None),
            record("c-c", 0.10, 4.0, Some("lane_line")),
            record("c-d", 0.10, 8.0, Some("lane_line")),
        ]
    }

    #[test]
    fn moved_constant_reclassifies_adds_and_reports_the_edit() {
        let old = RuleSet::compile_str("old.rules", BASE).unwrap();
        let edited = BASE.replace("const w_min = 0.30 m", "const w_min = 0.27 m");
        assert_ne!(edited, BASE);
        let new = RuleSet::compile_str("new.rules", &edited).unwrap();
        let d = diff(&old, &new, &records(), Path::new("clusters.json")).unwrap();
        assert_eq!(d.records, 4);
        assert_eq!(d.changed, 1, "{d:#?}");
        let c = &d.changes[0];
        assert_eq!(
            (c.id.as_str(), c.kind, c.from.as_deref(), c.to.as_deref()),
            ("c-b", ChangeKind::Added, None, Some("stop_line"))
        );
        assert_eq!(d.transitions, vec![Transition { from: "none".into(), to: "stop_line".into(), count: 1 }]);
        assert_eq!(
            d.constants,
            vec![ConstantChange { name: "w_min".into(), old: Some("0.3 m".into()), new: Some("0.27 m".into()) }]
        );
        assert_eq!(d.classes.len(), 1);
        assert!(d.classes[0].details[0].contains("[0.3 m .. 0.45 m] → [0.27 m .. 0.45 m]"), "{:?}", d.classes);
        assert_eq!(d.source.len(), 2);
        assert_eq!((d.source[0].op, d.source[0].line), ('-', 3));
        assert_eq!((d.source[1].op, d.source[1].line, d.source[1].text.as_str()), ('+', 3, "const w_min = 0.27 m"));
        let stop = d.counts.iter().find(|c| c.class == "stop_line").unwrap();
        assert_eq!((stop.old, stop.new), (1, 2));
        assert_eq!(d.stored_mismatch, 0);
        assert!(d.has_changes());
    }

    #[test]
    fn derived_attribute_change_and_removed_class() {
        let old = RuleSet::compile_str("old.rules", BASE).unwrap();
        let edited = BASE.replace("length < 6 m", "length < 9 m").replace("length > 2 m", "length > 3.5 m");
        let new = RuleSet::compile_str("new.rules", &edited).unwrap();
        let d = diff(&old, &new, &records(), Path::new("clusters.json")).unwrap();
        let kinds: Vec<(&str, ChangeKind)> = d.changes.iter().map(|c| (c.id.as_str(), c.kind)).collect();
        // c-a (stop, 3 m long) is no longer a stop line and becomes... nothing (too wide for lane).
        assert_eq!(kinds, vec![("c-a", ChangeKind::Removed), ("c-d", ChangeKind::Attributes)]);
        assert_eq!(d.changes[1].old_attributes["style"], "solid");
        assert_eq!(d.changes[1].new_attributes["style"], "dashed");
        let details: Vec<&String> = d.classes.iter().flat_map(|c| &c.details).collect();
        assert!(details.iter().any(|x| x.contains("derive style = \"dashed\"") && x.contains("< 9 m")), "{details:?}");
    }

    #[test]
    fn identical_files_have_no_changes_and_stale_runs_are_noticed() {
        let a = RuleSet::compile_str("a.rules", BASE).unwrap();
        let mut recs = records();
        recs[1].class = Some("stop_line".into());
        let d = diff(&a, &a, &recs, Path::new("clusters.json")).unwrap();
        assert!(!d.has_changes());
        assert!(d.constants.is_empty() && d.classes.is_empty() && d.source.is_empty());
        assert_eq!((d.stored_mismatch, d.stored_mismatch_examples.clone()), (1, vec!["c-b".to_string()]));
        assert!(d.render_text(10).contains("(identical)"));
    }

    #[test]
    fn unknown_feature_names_the_record_and_missing_cluster_suggests() {
        let a = RuleSet::compile_str("a.rules", BASE).unwrap();
        let mut recs = records();
        recs[2].features.insert("widht".into(), Some(1.0));
        let e = diff(&a, &a, &recs, Path::new("run/clusters.json")).unwrap_err().to_string();
        assert!(e.contains("run/clusters.json") && e.contains("record 3 (`c-c`)") && e.contains("widht"), "{e}");
        let recs = records();
        let e = find_cluster(&recs, "c-x", Path::new("clusters.json")).unwrap_err().to_string();
        assert!(e.contains("4 records") && e.contains("did you mean `c-a`"), "{e}");
        assert_eq!(find_cluster(&recs, "c-d", Path::new("c")).unwrap().id, "c-d");
    }

    #[test]
    fn line_diff_pairs_removals_before_additions() {
        let d = line_diff("a\nb\nc\nd\n", "a\nB\nc\nd\ne\n", "f");
        let v: Vec<(char, usize, &str)> = d.iter().map(|l| (l.op, l.line, l.text.as_str())).collect();
        assert_eq!(v, vec![('-', 2, "b"), ('+', 2, "B"), ('+', 5, "e")]);
    }

    #[test]
    fn geojson_has_polygons_properties_and_crs() {
        let old = RuleSet::compile_str("old.rules", BASE).unwrap();
        let new = RuleSet::compile_str("new.rules", &BASE.replace("0.30 m", "0.27 m")).unwrap();
        let d = diff(&old, &new, &records(), Path::new("clusters.json")).unwrap();
        let crs = serde_json::json!({"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::3826"}});
        let g: serde_json::Value = serde_json::from_str(&d.changes_geojson(Some(&crs))).unwrap();
        assert_eq!(g["crs"], crs);
        let f = &g["features"][0];
        assert_eq!(f["geometry"]["type"], "Polygon");
        assert_eq!(f["geometry"]["coordinates"][0].as_array().unwrap().len(), 4);
        assert_eq!(f["properties"]["from"], "none");
        assert_eq!(f["properties"]["to"], "stop_line");
        assert!(f["properties"]["old_confidence"].is_null());
        assert!(f["properties"]["new_confidence"].as_f64().unwrap() > 0.0);
    }
}
