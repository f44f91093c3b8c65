//! Per-point evaluation (`roadcode eval --points`): a truth cloud whose `classification` is
//! per-point truth against a run's classified cloud (`cloud.las|laz`, every input point), as a
//! confusion table, per-category precision / recall / IoU, and — from the run's stage sidecar
//! (`cloud.stage`) — how many truth paint points survived each stage of the chain.
//!
//! The classified cloud is written tile by tile, so its point order is not the input's: points
//! are matched by order when both files agree point for point, else by GPS time and position
//! (1 mm grids of both files may differ by a rounding: positions agree within 1.5 mm).
use crate::error::{Error, Result};
use crate::export::las::stage;
use crate::model::PointCloud;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// Class code → category name (`2=ground,11=road,64..69=paint`).
pub type CategoryMap = Vec<(u8, String)>;

/// Predicted classes as roadcode writes them: 2 ground, 11 road surface, 64–69 marking classes.
pub fn default_pred_map() -> CategoryMap {
    let mut m = vec![(2, "ground".to_string()), (11, "road".to_string())];
    m.extend((64..=69).map(|c| (c, "paint".to_string())));
    m
}

/// Truth classes of the foreign-MLS benchmark clouds: 2 ground, 11 road, 67 paint.
pub fn default_truth_map() -> CategoryMap {
    vec![(2, "ground".to_string()), (11, "road".to_string()), (67, "paint".to_string())]
}

/// Parses `code=name` items (comma-separated, repeatable); `a..b=name` gives a range.
pub fn parse_map(items: &[String]) -> Result<CategoryMap> {
    let mut out: CategoryMap = Vec::new();
    for item in items.iter().flat_map(|s| s.split(',')).map(str::trim).filter(|s| !s.is_empty()) {
        let bad = || Error::usage(format!("--map `{item}`: expected CODE=NAME or FROM..TO=NAME (codes 0-255)"));
        let (codes, name) = item.split_once('=').ok_or_else(bad)?;
        let code = |s: &str| s.trim().parse::<u8>().map_err(|_| bad());
        let (a, b) = match codes.split_once("..") {
            Some((a, b)) => (code(a)?, code(b.trim_start_matches('='))?),
            None => (code(codes)?, code(codes)?),
        };
        if a > b || name.trim().is_empty() {
            return Err(bad());
        }
        for c in a..=b {
            out.retain(|(k, _)| *k != c);
            out.push((c, name.trim().to_string()));
        }
    }
    Ok(out)
}

/// The category of `code` in `map`, else `other`.
fn category<'a>(map: &'a CategoryMap, code: u8) -> &'a str {
    map.iter().find(|(c, _)| *c == code).map_or("other", |(_, n)| n.as_str())
}

/// Categories of a map in first-appearance order, `other` last.
fn categories(map: &CategoryMap) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for (_, n) in map {
        if !out.contains(n) {
            out.push(n.clone());
        }
    }
    out.retain(|n| n != "other");
    out.push("other".into());
    out
}

/// How truth points pair with predicted ones.
#[derive(Debug, Clone, Serialize)]
pub struct Matching {
    /// `order` (identical point sequence) or `gps_time+xyz`.
    pub by: String,
    pub truth_points: usize,
    pub pred_points: usize,
    pub matched: usize,
    pub truth_unmatched: usize,
    pub pred_unmatched: usize,
}

/// One row of the confusion table: a truth class and the predicted classes of its points.
#[derive(Debug, Clone, Serialize)]
pub struct ConfusionRow {
    pub truth_class: u8,
    /// The code's meaning in the foreign-MLS benchmark clouds (and `roadcode scene` defect scenes).
    pub name: String,
    pub category: String,
    pub points: usize,
    /// Counts per predicted class, in [`PointReport::pred_classes`] order.
    pub pred: Vec<usize>,
}

/// Precision / recall / IoU of one category (truth by the truth map, prediction by the map).
#[derive(Debug, Clone, Serialize)]
pub struct CategoryScore {
    pub category: String,
    pub truth: usize,
    pub pred: usize,
    pub tp: usize,
    pub precision: Option<f64>,
    pub recall: Option<f64>,
    pub iou: Option<f64>,
}

/// Truth points of one category surviving a stage (code ≥ the stage's).
#[derive(Debug, Clone, Serialize)]
pub struct StageSurvival {
    pub stage: String,
    pub survived: usize,
    pub share: Option<f64>,
}

/// The per-point evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct PointReport {
    pub truth_file: String,
    pub pred_file: String,
    pub matching: Matching,
    /// Predicted class codes present (columns), with the classified cloud's lookup names.
    pub pred_classes: Vec<(u8, String)>,
    pub rows: Vec<ConfusionRow>,
    pub pred_map: CategoryMap,
    pub truth_map: CategoryMap,
    /// Category × category counts: `category_confusion[truth][pred]`, in `categories` order.
    pub categories: Vec<String>,
    pub category_confusion: Vec<Vec<usize>>,
    pub scores: Vec<CategoryScore>,
    /// The stage sidecar read, if any.
    pub stage_file: Option<String>,
    /// Truth paint points (matched) and how many survived each stage; `None` without sidecar.
    pub truth_paint: usize,
    pub paint_stages: Option<Vec<StageSurvival>>,
    /// The same for truth road points.
    pub truth_road: usize,
    pub road_stages: Option<Vec<StageSurvival>>,
}

/// Reads both clouds (and the stage sidecar beside `pred`, or `stages`), pairs their points and
/// counts.
pub fn evaluate_points(
    truth: &Path,
    pred: &Path,
    stages: Option<&Path>,
    pred_map: &CategoryMap,
    truth_map: &CategoryMap,
) -> Result<PointReport> {
    let t = crate::io::las::read(truth)?;
    let p = crate::io::las::read(pred)?;
    let stage_file = match stages {
        Some(s) => Some(s.to_path_buf()),
        None => Some(crate::export::las::stage_path(pred)).filter(|s| s.exists()),
    };
    let stage_codes = stage_file.as_deref().map(crate::export::las::read_stages).transpose()?;
    if let (Some(s), Some(f)) = (&stage_codes, &stage_file)
        && s.len() != p.len()
    {
        return Err(Error::input(
            f,
            "points",
            format!("{} stage codes for the {} points of {}", s.len(), p.len(), pred.display()),
        ));
    }
    let lookup: BTreeMap<u8, String> = crate::export::las::read_class_lookup(pred)?.into_iter().collect();
    let (pairs, by) = pair_points(&t, &p);
    let mut report = count(&t, &p, &pairs, stage_codes.as_deref(), pred_map, truth_map, &lookup);
    report.matching.by = by.to_string();
    report.truth_file = truth.display().to_string();
    report.pred_file = pred.display().to_string();
    report.stage_file = stage_file.map(|f| f.display().to_string());
    Ok(report)
}

/// Grid position in 0.1 mm (both files are on 1 mm grids, possibly offset by a rounding).
fn tenth_mm(c: &PointCloud, i: usize) -> [i64; 3] {
    let w = c.world(i);
    [(w[0] * 1e4).round() as i64, (w[1] * 1e4).round() as i64, (w[2] * 1e4).round() as i64]
}

/// Positions within 1.5 mm on every axis.
fn close(a: [i64; 3], b: [i64; 3]) -> bool {
    (0..3).all(|k| (a[k] - b[k]).abs() <= 15)
}

/// `(truth index, pred index)` pairs and how they were found.
fn pair_points(t: &PointCloud, p: &PointCloud) -> (Vec<(u32, u32)>, &'static str) {
    use rayon::prelude::*;
    let timed = t.has_time() && p.has_time();
    if t.len() == p.len()
        && (0..t.len())
            .into_par_iter()
            .all(|i| (!timed || t.gps_time[i] == p.gps_time[i]) && close(tenth_mm(t, i), tenth_mm(p, i)))
    {
        return ((0..t.len() as u32).map(|i| (i, i)).collect(), "order");
    }
    // Sorted by (time, x, y, z); within one time, each truth point takes the first unused
    // predicted point within 1.5 mm.
    let key = |c: &PointCloud, i: usize| -> (u64, [i64; 3]) {
        let time = if timed { c.gps_time[i].to_bits() } else { 0 };
        let mut pos = tenth_mm(c, i);
        if !timed {
            // Without times: exact 1 mm cells (no tolerance).
            pos = pos.map(|v| (v as f64 / 10.0).round() as i64);
        }
        (time, pos)
    };
    let sorted = |c: &PointCloud| {
        let mut v: Vec<((u64, [i64; 3]), u32)> = (0..c.len()).into_par_iter().map(|i| (key(c, i), i as u32)).collect();
        v.par_sort_unstable();
        v
    };
    let (ts, ps) = (sorted(t), sorted(p));
    let mut pairs = Vec::with_capacity(ts.len().min(ps.len()));
    let (mut i, mut j) = (0, 0);
    while i < ts.len() && j < ps.len() {
        let (tt, pt) = (ts[i].0.0, ps[j].0.0);
        if tt < pt {
            i += 1;
            continue;
        }
        if pt < tt {
            j += 1;
            continue;
        }
        let i_end = i + ts[i..].iter().take_while(|e| e.0.0 == tt).count();
        let j_end = j + ps[j..].iter().take_while(|e| e.0.0 == tt).count();
        if !timed {
            // Equal cells are equal keys: pair them in order.
            for (a, b) in ts[i..i_end].iter().zip(&ps[j..j_end]) {
                if a.0 == b.0 {
                    pairs.push((a.1, b.1));
                }
            }
        } else {
            let mut used = vec![false; j_end - j];
            for a in &ts[i..i_end] {
                if let Some(k) = (j..j_end).find(|&k| !used[k - j] && close(a.0.1, ps[k].0.1)) {
                    used[k - j] = true;
                    pairs.push((a.1, ps[k].1));
                }
            }
        }
        i = i_end;
        j = j_end;
    }
    pairs.sort_unstable();
    (pairs, if timed { "gps_time+xyz" } else { "xyz" })
}

fn survival(codes: impl Iterator<Item = u8>, total: usize) -> Vec<StageSurvival> {
    let mut per_code = [0usize; 256];
    for c in codes {
        per_code[c as usize] += 1;
    }
    (1..stage::NAMES.len())
        .map(|s| {
            let survived: usize = per_code[s..].iter().sum();
            StageSurvival {
                stage: stage::NAMES[s].to_string(),
                survived,
                share: (total > 0).then(|| survived as f64 / total as f64),
            }
        })
        .collect()
}

/// Counts over matched pairs (`pairs`: truth index, predicted index).
pub fn count(
    t: &PointCloud,
    p: &PointCloud,
    pairs: &[(u32, u32)],
    stages: Option<&[u8]>,
    pred_map: &CategoryMap,
    truth_map: &CategoryMap,
    lookup: &BTreeMap<u8, String>,
) -> PointReport {
    let mut table: BTreeMap<u8, BTreeMap<u8, usize>> = BTreeMap::new();
    let mut pred_codes: std::collections::BTreeSet<u8> = std::collections::BTreeSet::new();
    for &(ti, pi) in pairs {
        let (tc, pc) = (t.classification[ti as usize], p.classification[pi as usize]);
        *table.entry(tc).or_default().entry(pc).or_default() += 1;
        pred_codes.insert(pc);
    }
    let pred_classes: Vec<(u8, String)> =
        pred_codes.iter().map(|c| (*c, lookup.get(c).cloned().unwrap_or_else(|| format!("class {c}")))).collect();
    let rows: Vec<ConfusionRow> = table
        .iter()
        .map(|(tc, preds)| ConfusionRow {
            truth_class: *tc,
            name: truth_name(*tc).to_string(),
            category: category(truth_map, *tc).to_string(),
            points: preds.values().sum(),
            pred: pred_classes.iter().map(|(c, _)| preds.get(c).copied().unwrap_or(0)).collect(),
        })
        .collect();
    // Categories: the prediction map's, then the truth map's not in it, `other` last.
    let mut cats = categories(pred_map);
    cats.pop();
    for c in categories(truth_map) {
        if !cats.contains(&c) {
            cats.push(c);
        }
    }
    cats.retain(|c| c != "other");
    cats.push("other".into());
    let idx = |name: &str| cats.iter().position(|c| c == name).expect("every category listed");
    let mut conf = vec![vec![0usize; cats.len()]; cats.len()];
    for (tc, preds) in &table {
        let r = idx(category(truth_map, *tc));
        for (pc, n) in preds {
            conf[r][idx(category(pred_map, *pc))] += n;
        }
    }
    let div = |a: usize, b: usize| (b > 0).then(|| a as f64 / b as f64);
    let scores = cats
        .iter()
        .enumerate()
        .filter(|(_, c)| *c != "other")
        .map(|(k, c)| {
            let truth: usize = conf[k].iter().sum();
            let pred: usize = conf.iter().map(|r| r[k]).sum();
            let tp = conf[k][k];
            CategoryScore {
                category: c.clone(),
                truth,
                pred,
                tp,
                precision: div(tp, pred),
                recall: div(tp, truth),
                iou: div(tp, truth + pred - tp),
            }
        })
        .collect();
    let of_category = |name: &str| -> Vec<u32> {
        pairs
            .iter()
            .filter(|(ti, _)| category(truth_map, t.classification[*ti as usize]) == name)
            .map(|x| x.1)
            .collect()
    };
    let paint = of_category("paint");
    let road = of_category("road");
    let stages_of = |preds: &[u32]| stages.map(|s| survival(preds.iter().map(|pi| s[*pi as usize]), preds.len()));
    PointReport {
        truth_file: String::new(),
        pred_file: String::new(),
        matching: Matching {
            by: String::new(),
            truth_points: t.len(),
            pred_points: p.len(),
            matched: pairs.len(),
            truth_unmatched: t.len() - pairs.len(),
            pred_unmatched: p.len() - pairs.len(),
        },
        pred_classes,
        rows,
        pred_map: pred_map.clone(),
        truth_map: truth_map.clone(),
        categories: cats,
        category_confusion: conf,
        scores,
        stage_file: None,
        truth_paint: paint.len(),
        paint_stages: stages_of(&paint),
        truth_road: road.len(),
        road_stages: stages_of(&road),
    }
}

/// Truth class names of the foreign-MLS benchmark clouds (the codes `scene::defects::truth`).
pub fn truth_name(code: u8) -> &'static str {
    use crate::scene::defects::truth as t;
    match code {
        t::OTHER => "object",
        t::GROUND => "ground",
        t::VEGETATION => "vegetation",
        t::FACADE => "facade/wall",
        t::LOW_NOISE => "low noise",
        t::ROAD => "road",
        t::HIGH_NOISE => "high noise",
        t::POLE => "pole",
        t::SIGN => "sign panel",
        t::CAR => "car",
        t::PAINT => "paint",
        t::TRAFFIC_LIGHT => "traffic light",
        t::FENCE => "fence/rail",
        _ => "?",
    }
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.3}")).unwrap_or_else(|| "-".to_string())
}

impl PointReport {
    pub fn to_table(&self) -> String {
        let mut s = String::new();
        let m = &self.matching;
        let _ = writeln!(
            s,
            "points: truth {}, predicted {}, matched {} by {} (unmatched: truth {}, predicted {})",
            m.truth_points, m.pred_points, m.matched, m.by, m.truth_unmatched, m.pred_unmatched
        );
        let _ = writeln!(s, "\ntruth class × predicted class (points)");
        let _ = write!(s, "{:<20} {:>9}", "truth (category)", "points");
        for (c, name) in &self.pred_classes {
            let label = format!("{c} {name}");
            let _ = write!(s, " {:>14}", &label[..label.len().min(14)]);
        }
        let _ = writeln!(s);
        for r in &self.rows {
            let label = format!("{} {} ({})", r.truth_class, r.name, r.category);
            let _ = write!(s, "{:<20} {:>9}", &label[..label.len().min(20)], r.points);
            for n in &r.pred {
                let _ = write!(s, " {n:>14}");
            }
            let _ = writeln!(s);
        }
        let _ = writeln!(s, "\ntruth category × predicted category (points)");
        let _ = write!(s, "{:<10}", "truth");
        for c in &self.categories {
            let _ = write!(s, " {c:>10}");
        }
        let _ = writeln!(s);
        for (c, row) in self.categories.iter().zip(&self.category_confusion) {
            let _ = write!(s, "{c:<10}");
            for n in row {
                let _ = write!(s, " {n:>10}");
            }
            let _ = writeln!(s);
        }
        let _ = writeln!(
            s,
            "\n{:<10} {:>9} {:>9} {:>9} {:>6} {:>6} {:>6}",
            "category", "truth", "pred", "TP", "P", "R", "IoU"
        );
        for c in &self.scores {
            let _ = writeln!(
                s,
                "{:<10} {:>9} {:>9} {:>9} {:>6} {:>6} {:>6}",
                c.category,
                c.truth,
                c.pred,
                c.tp,
                fmt_opt(c.precision),
                fmt_opt(c.recall),
                fmt_opt(c.iou)
            );
        }
        for (what, total, stages) in
            [("paint", self.truth_paint, &self.paint_stages), ("road", self.truth_road, &self.road_stages)]
        {
            match stages {
                Some(list) => {
                    let _ = writeln!(s, "\ntruth {what} points surviving each stage (of {total}):");
                    for st in list {
                        let _ = writeln!(s, "  {:<10} {:>9}  {}", st.stage, st.survived, fmt_opt(st.share));
                    }
                }
                None if what == "paint" => {
                    let _ = writeln!(
                        s,
                        "\nno stage sidecar (cloud.stage) beside the predicted cloud: no per-stage survival"
                    );
                }
                None => {}
            }
        }
        s
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"))
    }
}
