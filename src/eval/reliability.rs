//! Reliability of the `confidence` property (a reliability diagram as a table): every scored
//! prediction goes into a bin of width 0.1 by its confidence; per bin the count, the mean
//! confidence, the observed precision (share of the bin's predictions that are correct) and the
//! gap |precision − mean confidence|; over the bins the expected calibration error
//! ECE = Σ_b (n_b / N)·gap_b (Naeini et al. 2015; Guo et al. 2017) and the largest gap over
//! bins holding at least `min_count` predictions (a bin of 3 has a 95 % interval ±0.4 wide, so
//! its gap says little; each bin also carries its Wilson 95 % interval).
//!
//! What "scored" and "correct" mean is decided by the evaluator ([`super::evaluate_in`]): the
//! predictions counted in the per-class precision, correct when matched. Tables are pooled by
//! adding counts bin by bin ([`Reliability::pool`]), so several surveys give one table.
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Width of a confidence bin.
pub const BIN_WIDTH: f64 = 0.1;
/// Number of bins over [0, 1]; a confidence of 1 falls into the last one.
pub const BINS: usize = 10;
/// Default of [`super::EvalOptions::reliability_min_count`].
pub const DEFAULT_MIN_COUNT: usize = 10;
/// Normal quantile of the two-sided 95 % interval.
const Z95: f64 = 1.959_963_984_540_054;

/// How a lane-line prediction piece is judged (written into the report).
pub const LANE_RULE: &str = "a piece is correct when at least half of its length inside the region lies within \
     lane_tolerance_m of a scored truth centre line (the length-precision rule, per piece); left out when more than \
     half lies along unscored truth only";

/// The bin of a confidence: `floor(10·c)` with values clamped to [0, 1] (1 goes to the last bin;
/// a tolerance of 1e-9 keeps 0.7 written as 0.7 in [0.7, 0.8)).
pub fn bin_of(confidence: f64) -> usize {
    let c = confidence.clamp(0.0, 1.0);
    ((c / BIN_WIDTH + 1e-9).floor() as usize).min(BINS - 1)
}

/// One scored prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    pub confidence: f64,
    pub correct: bool,
}

/// One non-empty bin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Bin {
    /// 0..9: the bin `[index/10, (index+1)/10)`.
    pub index: usize,
    pub lo: f64,
    pub hi: f64,
    pub count: usize,
    pub correct: usize,
    /// Sum of the confidences (kept so that pooled tables have exact means).
    pub confidence_sum: f64,
    pub mean_confidence: f64,
    pub precision: f64,
    /// |precision − mean_confidence|.
    pub gap: f64,
    /// Wilson 95 % interval of the precision.
    pub precision_lo: f64,
    pub precision_hi: f64,
}

/// Counts per bin: (count, correct, sum of confidences).
type Counts = [(usize, usize, f64); BINS];

/// One reliability table (all classes, or one class).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table {
    pub count: usize,
    pub correct: usize,
    pub precision: Option<f64>,
    pub mean_confidence: Option<f64>,
    /// Expected calibration error: the count-weighted mean gap over the bins.
    pub ece: Option<f64>,
    /// Largest gap over bins with at least `min_count` predictions (`None`: no such bin).
    pub max_gap: Option<f64>,
    /// Index of that bin.
    pub max_gap_bin: Option<usize>,
    /// How well confidence ranks right above wrong, from the bins (what the review queue
    /// relies on): the chance that a correct prediction lies in a higher bin than a wrong one,
    /// ties (same bin) counting one half. 0.5 = no ranking; `None` without both kinds.
    #[serde(default)]
    pub auc_binned: Option<f64>,
    /// The non-empty bins, ascending.
    pub bins: Vec<Bin>,
}

impl Table {
    /// The table of a set of outcomes.
    pub fn of(outcomes: &[Outcome], min_count: usize) -> Table {
        let mut counts: Counts = [(0, 0, 0.0); BINS];
        for o in outcomes {
            let b = &mut counts[bin_of(o.confidence)];
            b.0 += 1;
            b.1 += usize::from(o.correct);
            b.2 += o.confidence;
        }
        Table::from_counts(&counts, min_count)
    }

    fn counts(&self) -> Counts {
        let mut c: Counts = [(0, 0, 0.0); BINS];
        for b in &self.bins {
            if b.index < BINS {
                let e = &mut c[b.index];
                e.0 += b.count;
                e.1 += b.correct;
                e.2 += b.confidence_sum;
            }
        }
        c
    }

    fn from_counts(counts: &Counts, min_count: usize) -> Table {
        let mut bins = Vec::new();
        let (mut n, mut correct, mut conf_sum, mut weighted_gap) = (0usize, 0usize, 0.0, 0.0);
        let mut max: Option<(f64, usize)> = None;
        for (index, &(count, ok, sum)) in counts.iter().enumerate() {
            if count == 0 {
                continue;
            }
            let mean = sum / count as f64;
            let precision = ok as f64 / count as f64;
            let gap = (precision - mean).abs();
            let (precision_lo, precision_hi) = wilson(ok, count);
            n += count;
            correct += ok;
            conf_sum += sum;
            weighted_gap += count as f64 * gap;
            if count >= min_count.max(1) && max.is_none_or(|(g, _)| gap > g) {
                max = Some((gap, index));
            }
            bins.push(Bin {
                index,
                lo: index as f64 * BIN_WIDTH,
                hi: (index + 1) as f64 * BIN_WIDTH,
                count,
                correct: ok,
                confidence_sum: sum,
                mean_confidence: mean,
                precision,
                gap,
                precision_lo,
                precision_hi,
            });
        }
        let div = |a: f64| (n > 0).then(|| a / n as f64);
        // Σ over wrong predictions of the correct ones above them (+ half those beside them).
        let (mut above, mut correct_below) = (0.0, 0usize);
        for &(count, ok, _) in counts.iter() {
            let wrong = count - ok;
            above += wrong as f64 * ((correct - correct_below - ok) as f64 + 0.5 * ok as f64);
            correct_below += ok;
        }
        let wrong_total = n - correct;
        Table {
            count: n,
            correct,
            precision: div(correct as f64),
            mean_confidence: div(conf_sum),
            ece: div(weighted_gap),
            max_gap: max.map(|m| m.0),
            max_gap_bin: max.map(|m| m.1),
            auc_binned: (correct > 0 && wrong_total > 0).then(|| above / (correct * wrong_total) as f64),
            bins,
        }
    }
}

/// Wilson score interval (95 %) of `k` successes in `n` trials.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (n, p) = (n as f64, k as f64 / n as f64);
    let z2 = Z95 * Z95;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = Z95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / denom;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// The table of one class.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassTable {
    pub class: String,
    #[serde(flatten)]
    pub table: Table,
}

/// The reliability section of a report: all classes together and each class with predictions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reliability {
    pub bin_width: f64,
    /// Bins with fewer predictions are left out of `max_gap`.
    pub min_count: usize,
    /// How lane-line pieces are judged ([`LANE_RULE`]).
    pub lane_rule: String,
    /// Scored predictions without a numeric `confidence` property (left out of the tables).
    pub without_confidence: usize,
    pub overall: Table,
    pub classes: Vec<ClassTable>,
    /// Pooled tables: the reports they were pooled from (empty for one evaluation).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sources: Vec<String>,
    /// One evaluation: every scored prediction with its verdict (JSON only, e.g. to list the
    /// confident mistakes); pooled tables leave them out.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub predictions: Vec<Verdict>,
}

/// One scored prediction: its `id` property (else its index in the file), class, confidence
/// and whether it is correct.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    pub id: String,
    pub class: String,
    pub confidence: Option<f64>,
    pub correct: bool,
}

impl Reliability {
    /// Builds the section from `(class, confidence, correct)` per scored prediction; classes
    /// keep the order of their first appearance in `class_order` (then any others, by name).
    pub fn build(scored: &[(String, Option<f64>, bool)], class_order: &[&str], min_count: usize) -> Reliability {
        let mut by_class: BTreeMap<&str, Vec<Outcome>> = BTreeMap::new();
        let mut all = Vec::new();
        let mut without = 0;
        for (class, confidence, correct) in scored {
            let Some(c) = confidence else {
                without += 1;
                continue;
            };
            let o = Outcome { confidence: *c, correct: *correct };
            all.push(o);
            by_class.entry(class.as_str()).or_default().push(o);
        }
        let mut classes = Vec::new();
        for name in class_order {
            if let Some(v) = by_class.remove(name) {
                classes.push(ClassTable { class: name.to_string(), table: Table::of(&v, min_count) });
            }
        }
        for (name, v) in by_class {
            classes.push(ClassTable { class: name.to_string(), table: Table::of(&v, min_count) });
        }
        Reliability {
            bin_width: BIN_WIDTH,
            min_count,
            lane_rule: LANE_RULE.to_string(),
            without_confidence: without,
            overall: Table::of(&all, min_count),
            classes,
            sources: Vec::new(),
            predictions: Vec::new(),
        }
    }

    /// Adds the counts of several sections bin by bin (e.g. the reports of several surveys);
    /// `min_count` applies to the pooled bins. Classes keep the order of their first appearance.
    pub fn pool(parts: &[(String, Reliability)], min_count: usize) -> Reliability {
        let add = |acc: &mut Counts, t: &Table| {
            for (a, b) in acc.iter_mut().zip(t.counts()) {
                a.0 += b.0;
                a.1 += b.1;
                a.2 += b.2;
            }
        };
        let mut overall: Counts = [(0, 0, 0.0); BINS];
        let mut order: Vec<String> = Vec::new();
        let mut classes: BTreeMap<String, Counts> = BTreeMap::new();
        let mut without = 0;
        for (_, r) in parts {
            add(&mut overall, &r.overall);
            without += r.without_confidence;
            for c in &r.classes {
                if !classes.contains_key(&c.class) {
                    order.push(c.class.clone());
                }
                add(classes.entry(c.class.clone()).or_insert([(0, 0, 0.0); BINS]), &c.table);
            }
        }
        let lane_rule = parts.first().map_or_else(|| LANE_RULE.to_string(), |(_, r)| r.lane_rule.clone());
        Reliability {
            bin_width: BIN_WIDTH,
            min_count,
            lane_rule,
            without_confidence: without,
            overall: Table::from_counts(&overall, min_count),
            classes: order
                .into_iter()
                .map(|name| {
                    let t = Table::from_counts(&classes[&name], min_count);
                    ClassTable { class: name, table: t }
                })
                .collect(),
            sources: parts.iter().map(|(s, _)| s.clone()).collect(),
            predictions: Vec::new(),
        }
    }

    /// Reads the section from a `roadcode eval --format json` report (`reliability`, or
    /// `eval.reliability` as `demo --format json` nests it).
    pub fn from_report_json(v: &serde_json::Value) -> Option<Reliability> {
        let r = v.get("reliability").or_else(|| v.get("eval").and_then(|e| e.get("reliability")))?;
        serde_json::from_value(r.clone()).ok()
    }

    /// The text block of the report.
    pub fn to_table(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let f = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |x| format!("{x:.3}"));
        let _ = writeln!(
            s,
            "reliability of `confidence` (bins of {:.1}; correct = matched as in the class rows above)",
            self.bin_width
        );
        let _ = writeln!(s, "  lane lines: {}", self.lane_rule);
        if !self.sources.is_empty() {
            let _ = writeln!(s, "  pooled over {}: {}", self.sources.len(), self.sources.join(", "));
        }
        let o = &self.overall;
        let gap_bin = |t: &Table| {
            t.max_gap_bin.map_or_else(String::new, |b| {
                format!(" in [{:.1}, {:.1})", b as f64 * self.bin_width, (b + 1) as f64 * self.bin_width)
            })
        };
        let _ = writeln!(
            s,
            "  all classes: {} predictions, precision {}, mean confidence {}, ECE {}, max gap {}{} (bins with >= {}), \
             AUC {}",
            o.count,
            f(o.precision),
            f(o.mean_confidence),
            f(o.ece),
            f(o.max_gap),
            gap_bin(o),
            self.min_count,
            f(o.auc_binned)
        );
        if self.without_confidence > 0 {
            let _ = writeln!(s, "  ({} scored predictions carry no confidence: left out)", self.without_confidence);
        }
        let _ = writeln!(
            s,
            "  {:<15} {:>9} {:>6} {:>7} {:>6} {:>6} {:>6} {:>13}",
            "class", "bin", "n", "correct", "conf", "P", "gap", "P 95 %"
        );
        let rows = std::iter::once(("all", o)).chain(self.classes.iter().map(|c| (c.class.as_str(), &c.table)));
        for (name, t) in rows {
            for b in &t.bins {
                let _ = writeln!(
                    s,
                    "  {:<15} {:>9} {:>6} {:>7} {:>6.3} {:>6.3} {:>6.3} {:>13}",
                    name,
                    format!("{:.1}-{:.1}", b.lo, b.hi),
                    b.count,
                    b.correct,
                    b.mean_confidence,
                    b.precision,
                    b.gap,
                    format!("{:.2}-{:.2}", b.precision_lo, b.precision_hi)
                );
            }
            if name != "all" {
                let _ = writeln!(
                    s,
                    "  {:<15} {:>9} {:>6} {:>7} {:>6} {:>6}   ECE {}, max gap {}{}, AUC {}",
                    name,
                    "all",
                    t.count,
                    t.correct,
                    f(t.mean_confidence),
                    f(t.precision),
                    f(t.ece),
                    f(t.max_gap),
                    gap_bin(t),
                    f(t.auc_binned)
                );
            }
        }
        s
    }
}

/// Fits a monotone map from rule confidence to observed precision (isotonic regression by
/// pool-adjacent-violators; Zadrozny & Elkan 2002) to one class's scored predictions, for its
/// `calibrate` clause: sorted by confidence, neighbouring blocks are pooled while a block's
/// precision is above the next one's or it holds fewer than `min_block` predictions. Each block
/// gives knots at its lowest and highest confidence with its precision smoothed as
/// (correct + 1) / (n + 2) (Laplace: 20 of 20 right is 0.95, not a certainty), so the map is the
/// isotonic step function, ramped linearly only between blocks. Empty for no predictions.
pub fn fit_calibration(outcomes: &[Outcome], min_block: usize) -> Vec<(f64, f64)> {
    let mut sorted: Vec<Outcome> = outcomes.iter().copied().filter(|o| o.confidence.is_finite()).collect();
    sorted.sort_by(|a, b| a.confidence.total_cmp(&b.confidence).then(a.correct.cmp(&b.correct)));
    // Blocks: (n, correct, lowest confidence, highest confidence).
    let mut blocks: Vec<(usize, usize, f64, f64)> = Vec::new();
    let precision = |b: &(usize, usize, f64, f64)| (b.1 as f64 + 1.0) / (b.0 as f64 + 2.0);
    for o in sorted {
        blocks.push((1, usize::from(o.correct), o.confidence, o.confidence));
        // Pool backwards while the order is violated or the last block is too small to stand.
        while blocks.len() >= 2 {
            let (a, b) = (blocks[blocks.len() - 2], blocks[blocks.len() - 1]);
            if precision(&a) >= precision(&b) || a.0 < min_block {
                blocks.pop();
                let last = blocks.last_mut().expect("two blocks");
                *last = (a.0 + b.0, a.1 + b.1, a.2, b.3);
            } else {
                break;
            }
        }
    }
    // A last block below the minimum joins its predecessor (then the order may need pooling).
    while blocks.len() >= 2
        && (blocks[blocks.len() - 1].0 < min_block || {
            let (a, b) = (blocks[blocks.len() - 2], blocks[blocks.len() - 1]);
            precision(&a) >= precision(&b)
        })
    {
        let b = blocks.pop().expect("block");
        let a = blocks.last_mut().expect("block");
        *a = (a.0 + b.0, a.1 + b.1, a.2, b.3);
    }
    let round = |v: f64| (v * 1000.0).round() / 1000.0;
    let mut knots: Vec<(f64, f64)> = Vec::new();
    for b in &blocks {
        let p = round(precision(b));
        for r in [round(b.2), round(b.3)] {
            // Knots ascend strictly in confidence and never fall in precision (rounding may tie).
            match knots.last() {
                Some(&(r0, _)) if r <= r0 => {}
                Some(&(_, p0)) => knots.push((r, p.max(p0))),
                None => knots.push((r, p)),
            }
        }
    }
    knots
}

#[cfg(test)]
mod tests {

    #[test]
    fn calibration_fit_is_monotone_pools_small_blocks_and_smooths() {
        let o = |c: f64, ok: bool| Outcome { confidence: c, correct: ok };
        // Low confidences right half the time, high ones always: two blocks.
        let mut v: Vec<Outcome> = (0..20).map(|i| o(0.5 + i as f64 * 0.005, i % 2 == 0)).collect();
        v.extend((0..20).map(|i| o(0.8 + i as f64 * 0.005, true)));
        let k = fit_calibration(&v, 10);
        assert_eq!(k.len(), 4, "each block's lowest and highest confidence: {k:?}");
        assert!((k[0].1 - 11.0 / 22.0).abs() < 1e-3 && (k[1].1 - 11.0 / 22.0).abs() < 1e-3, "{k:?}");
        assert!((k[2].1 - 21.0 / 22.0).abs() < 1e-3 && (k[3].1 - 21.0 / 22.0).abs() < 1e-3, "{k:?}");
        assert_eq!((k[0].0, k[1].0, k[2].0, k[3].0), (0.5, 0.595, 0.8, 0.895));
        // A violation (the higher block less precise) pools into one knot.
        let mut w: Vec<Outcome> = (0..20).map(|i| o(0.5 + i as f64 * 0.005, true)).collect();
        w.extend((0..20).map(|i| o(0.8 + i as f64 * 0.005, i % 2 == 0)));
        let k = fit_calibration(&w, 10);
        assert_eq!(k.len(), 2, "{k:?}");
        assert!(k.iter().all(|(_, p)| (p - 31.0 / 42.0).abs() < 1e-3));
        // Fewer predictions than a block: one block still.
        assert_eq!(fit_calibration(&[o(0.6, true), o(0.7, true)], 10), [(0.6, 0.75), (0.7, 0.75)]);
        assert!(fit_calibration(&[], 10).is_empty());
    }
    use super::*;

    fn o(confidence: f64, correct: bool) -> Outcome {
        Outcome { confidence, correct }
    }

    #[test]
    fn bins_are_tenths_with_one_in_the_last() {
        assert_eq!(bin_of(0.0), 0);
        assert_eq!(bin_of(0.05), 0);
        assert_eq!(bin_of(0.1), 1);
        assert_eq!(bin_of(0.7), 7); // 0.7 / 0.1 = 6.999… in f64
        assert_eq!(bin_of(0.6999), 6);
        assert_eq!(bin_of(0.999), 9);
        assert_eq!(bin_of(1.0), 9);
        assert_eq!(bin_of(1.5), 9);
        assert_eq!(bin_of(-0.2), 0);
    }

    #[test]
    fn ece_and_max_gap_by_hand() {
        // Bin 5: confidences 0.52, 0.58 → mean 0.55; 1 of 2 correct → P 0.5, gap 0.05.
        // Bin 9: 0.9, 0.9, 0.9, 1.0 → mean 0.925; 1 of 4 correct → P 0.25, gap 0.675.
        let t =
            Table::of(&[o(0.52, true), o(0.58, false), o(0.9, false), o(0.9, true), o(0.9, false), o(1.0, false)], 3);
        assert_eq!(t.count, 6);
        assert_eq!(t.correct, 2);
        assert_eq!(t.bins.len(), 2);
        let (b5, b9) = (&t.bins[0], &t.bins[1]);
        assert_eq!((b5.index, b5.count, b5.correct), (5, 2, 1));
        assert!((b5.mean_confidence - 0.55).abs() < 1e-12);
        assert!((b5.gap - 0.05).abs() < 1e-12);
        assert_eq!((b9.index, b9.count, b9.correct), (9, 4, 1));
        assert!((b9.mean_confidence - 0.925).abs() < 1e-12);
        assert!((b9.gap - 0.675).abs() < 1e-12);
        // ECE = (2·0.05 + 4·0.675) / 6
        assert!((t.ece.unwrap() - (2.0 * 0.05 + 4.0 * 0.675) / 6.0).abs() < 1e-12);
        // Only bin 9 holds ≥ 3.
        assert_eq!(t.max_gap_bin, Some(9));
        assert!((t.max_gap.unwrap() - 0.675).abs() < 1e-12);
        assert!((t.mean_confidence.unwrap() - (0.52 + 0.58 + 0.9 * 3.0 + 1.0) / 6.0).abs() < 1e-12);
        // With min_count 1 the largest gap is still bin 9; with 5 no bin qualifies.
        assert_eq!(Table::of(&[o(0.52, true), o(0.58, false)], 5).max_gap, None);
    }

    #[test]
    fn a_calibrated_set_has_zero_ece() {
        // 10 at 0.7 with 7 correct, 10 at 0.9 with 9 correct.
        let mut v = Vec::new();
        for i in 0..10 {
            v.push(o(0.7, i < 7));
            v.push(o(0.9, i < 9));
        }
        let t = Table::of(&v, 10);
        assert!(t.ece.unwrap() < 1e-12);
        assert!(t.max_gap.unwrap() < 1e-12);
        assert!(Table::of(&[], 10).ece.is_none());
    }

    #[test]
    fn binned_auc_counts_pairs_across_bins() {
        // Correct at 0.95 and 0.55, wrong at 0.75 and 0.52: of the 4 (correct, wrong) pairs,
        // 0.95 beats both, 0.55 beats neither (0.52 shares its bin: one half) → (2 + 0.5) / 4.
        let t = Table::of(&[o(0.95, true), o(0.55, true), o(0.75, false), o(0.52, false)], 1);
        assert!((t.auc_binned.unwrap() - 0.625).abs() < 1e-12);
        // All right above all wrong: 1; the reverse: 0; all in one bin: 0.5.
        assert_eq!(Table::of(&[o(0.9, true), o(0.6, false)], 1).auc_binned, Some(1.0));
        assert_eq!(Table::of(&[o(0.6, true), o(0.9, false)], 1).auc_binned, Some(0.0));
        assert_eq!(Table::of(&[o(0.61, true), o(0.69, false)], 1).auc_binned, Some(0.5));
        assert_eq!(Table::of(&[o(0.6, true)], 1).auc_binned, None);
    }

    #[test]
    fn wilson_interval_known_values() {
        let (lo, hi) = wilson(5, 10);
        assert!((lo - 0.2366).abs() < 1e-3 && (hi - 0.7634).abs() < 1e-3, "{lo} {hi}");
        let (lo, hi) = wilson(0, 4);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.4899).abs() < 1e-3, "{hi}");
        assert_eq!(wilson(0, 0), (0.0, 1.0));
    }

    #[test]
    fn pooling_adds_counts_bin_by_bin() {
        let a = Reliability::build(
            &[("arrow".into(), Some(0.55), true), ("arrow".into(), Some(0.95), false), ("text".into(), None, false)],
            &["arrow", "text"],
            1,
        );
        let b = Reliability::build(
            &[("text".into(), Some(0.65), false), ("arrow".into(), Some(0.51), false)],
            &["arrow", "text"],
            1,
        );
        assert_eq!(a.without_confidence, 1);
        let p = Reliability::pool(&[("a".into(), a.clone()), ("b".into(), b.clone())], 2);
        assert_eq!(p.overall.count, 4);
        assert_eq!(p.overall.correct, 1);
        assert_eq!(p.without_confidence, 1);
        assert_eq!(p.classes.iter().map(|c| c.class.as_str()).collect::<Vec<_>>(), ["arrow", "text"]);
        let arrow = &p.classes[0].table;
        assert_eq!(
            arrow.bins.iter().map(|b| (b.index, b.count, b.correct)).collect::<Vec<_>>(),
            [(5, 2, 1), (9, 1, 0)]
        );
        assert!((arrow.bins[0].mean_confidence - 0.53).abs() < 1e-12);
        assert_eq!(arrow.max_gap_bin, Some(5)); // bin 9 has 1 < 2
        // Pooling one part is the identity (but for the sources).
        let same = Reliability::pool(&[("a".into(), a.clone())], 1);
        assert_eq!(Reliability { sources: vec![], ..same }, a); // `build` lists no predictions
        // Through JSON and back.
        let json = serde_json::json!({ "reliability": serde_json::to_value(&b).unwrap() });
        assert_eq!(Reliability::from_report_json(&json), Some(b));
    }
}
