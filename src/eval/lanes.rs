//! Lane-line scores by length rather than by count, because a predicted solid run may span many
//! truth pieces and the reverse: coverage of the truth centre lines within a lateral tolerance,
//! lateral RMSE over the covered part, style and colour agreement, and prediction precision.
use super::geometry::{P2, SegmentGrid, sample_line};
use super::matching::shift;
use super::{EvalFeature, EvalOptions, LaneScore, Region, StyleCoverage};
use rayon::prelude::*;
use std::collections::BTreeMap;

/// One truth sample: where it is, how much length it stands for, and which line it belongs to.
struct Sample {
    point: P2,
    length: f64,
    line: usize,
}

/// A lane-line feature with its centre lines (file coordinates).
pub type LaneLines<'a> = (&'a EvalFeature, Vec<Vec<P2>>);

fn lines_of<'a>(features: &'a [LaneLines<'_>]) -> Vec<(usize, &'a [P2])> {
    let mut out = Vec::new();
    for (i, (_, lines)) in features.iter().enumerate() {
        for l in lines {
            out.push((i, l.as_slice()));
        }
    }
    out
}

fn samples(lines: &[(usize, Vec<P2>)], opts: &EvalOptions, region: &Region) -> Vec<Sample> {
    let mut out = Vec::new();
    let mut buf = Vec::new();
    for (k, (_, line)) in lines.iter().enumerate() {
        buf.clear();
        sample_line(line, opts.lane_sample_step_m, &mut buf);
        out.extend(buf.iter().filter(|(p, _)| region.contains(*p)).map(|&(point, length)| Sample {
            point,
            length,
            line: k,
        }));
    }
    out
}

/// Scores predicted lane lines against true ones (both: features of class `lane_line`).
/// `unscored`: truth lines observed too little to score; predicted length along them (and
/// along no scored line) is left out of the precision.
/// `region`: only samples inside count (truth and prediction alike).
pub fn score_lanes(
    truth: &[LaneLines<'_>],
    unscored: &[LaneLines<'_>],
    pred: &[LaneLines<'_>],
    origin: P2,
    opts: &EvalOptions,
    region: &Region,
) -> LaneScore {
    let tol = opts.lane_tolerance_m;
    let cell = (2.0 * tol).max(1.0);
    let truth_lines: Vec<(usize, Vec<P2>)> = lines_of(truth).into_iter().map(|(i, l)| (i, shift(l, origin))).collect();
    let pred_lines: Vec<(usize, Vec<P2>)> = lines_of(pred).into_iter().map(|(i, l)| (i, shift(l, origin))).collect();
    let pred_grid = SegmentGrid::new(&pred_lines.iter().map(|(_, l)| l.as_slice()).collect::<Vec<_>>(), cell);

    let truth_samples = samples(&truth_lines, opts, region);
    let nearest: Vec<Option<(f64, u32)>> = truth_samples.par_iter().map(|s| pred_grid.nearest(s.point, tol)).collect();
    let covered_raw: Vec<bool> = nearest.iter().map(Option::is_some).collect();
    let covered = bridge_dash_gaps(&truth_samples, &covered_raw, truth, &truth_lines, opts.dashed_gap_bridge_m);

    let mut score = LaneScore { tolerance_m: tol, ..LaneScore::default() };
    let mut by_style: BTreeMap<String, StyleCoverage> = BTreeMap::new();
    let (mut sq, mut abs, mut max, mut measured) = (0.0, 0.0, 0.0f64, 0.0);
    let (mut style_ok, mut color_ok, mut color_seen) = (0.0, 0.0, 0.0);
    for (k, s) in truth_samples.iter().enumerate() {
        let tf = truth[truth_lines[s.line].0].0;
        let style = tf.style.clone().unwrap_or_else(|| "unknown".into());
        let entry =
            by_style.entry(style.clone()).or_insert_with(|| StyleCoverage { style, ..StyleCoverage::default() });
        score.truth_length_m += s.length;
        entry.truth_length_m += s.length;
        if covered[k] {
            score.covered_length_m += s.length;
            entry.covered_length_m += s.length;
        }
        // Accuracy figures use only samples with a real nearest prediction (not bridged gaps).
        if let Some((d, owner)) = nearest[k] {
            let pf = pred[pred_lines[owner as usize].0].0;
            measured += s.length;
            sq += d * d * s.length;
            abs += d * s.length;
            max = max.max(d);
            if tf.style.is_some() && tf.style == pf.style {
                style_ok += s.length;
                entry.style_correct_m += s.length;
            }
            if let (Some(tc), Some(pc)) = (&tf.color, &pf.color) {
                color_seen += s.length;
                if tc == pc {
                    color_ok += s.length;
                }
            }
        }
    }
    score.coverage = ratio(score.covered_length_m, score.truth_length_m);
    score.measured_length_m = measured;
    score.lateral_rmse_m = ratio(sq, measured).map(f64::sqrt);
    score.lateral_mean_m = ratio(abs, measured);
    score.lateral_max_m = (measured > 0.0).then_some(max);
    score.style_accuracy = ratio(style_ok, measured);
    score.color_compared_m = color_seen;
    score.color_accuracy = ratio(color_ok, color_seen);
    for e in by_style.values_mut() {
        e.coverage = ratio(e.covered_length_m, e.truth_length_m);
    }
    score.by_style = by_style.into_values().collect();

    // Precision: predicted length lying within the tolerance of some truth line.
    for (s, (near, on_unscored)) in pred_sample_flags(&truth_lines, unscored, &pred_lines, origin, opts, region) {
        if on_unscored {
            score.pred_unscored_length_m += s.length;
            continue;
        }
        score.pred_length_m += s.length;
        if near {
            score.pred_matched_length_m += s.length;
        }
    }
    score.precision = ratio(score.pred_matched_length_m, score.pred_length_m);
    score.f1 = match (score.precision, score.coverage) {
        (Some(p), Some(r)) if p + r > 0.0 => Some(2.0 * p * r / (p + r)),
        (Some(_), Some(_)) => Some(0.0),
        _ => None,
    };
    score
}

/// Where one predicted lane-line feature's length lies (samples inside the region only).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PieceLength {
    /// Within the tolerance of a scored truth line.
    pub matched_m: f64,
    /// Near no scored truth line but near an unscored one: neither right nor wrong.
    pub unscored_m: f64,
    /// Every sample inside the region.
    pub total_m: f64,
}

/// Per entry of `pred`: where its length lies, by the same samples, tolerance and grids as the
/// length precision of [`score_lanes`] (summed over the pieces, `matched_m` is
/// `pred_matched_length_m` and `total_m − unscored_m` is `pred_length_m`).
pub fn piece_lengths(
    truth: &[LaneLines<'_>],
    unscored: &[LaneLines<'_>],
    pred: &[LaneLines<'_>],
    origin: P2,
    opts: &EvalOptions,
    region: &Region,
) -> Vec<PieceLength> {
    let truth_lines: Vec<(usize, Vec<P2>)> = lines_of(truth).into_iter().map(|(i, l)| (i, shift(l, origin))).collect();
    let pred_lines: Vec<(usize, Vec<P2>)> = lines_of(pred).into_iter().map(|(i, l)| (i, shift(l, origin))).collect();
    let mut out = vec![PieceLength::default(); pred.len()];
    for (s, (near, on_unscored)) in pred_sample_flags(&truth_lines, unscored, &pred_lines, origin, opts, region) {
        let piece = &mut out[pred_lines[s.line].0];
        piece.total_m += s.length;
        if near {
            piece.matched_m += s.length;
        } else if on_unscored {
            piece.unscored_m += s.length;
        }
    }
    out
}

/// The predicted lines' samples inside the region, each with (within the tolerance of a scored
/// truth line, else near an unscored one): the evidence of the length precision, shared by
/// [`score_lanes`] and [`piece_lengths`] so their figures agree by construction.
fn pred_sample_flags(
    truth_lines: &[(usize, Vec<P2>)],
    unscored: &[LaneLines<'_>],
    pred_lines: &[(usize, Vec<P2>)],
    origin: P2,
    opts: &EvalOptions,
    region: &Region,
) -> Vec<(Sample, (bool, bool))> {
    let tol = opts.lane_tolerance_m;
    let cell = (2.0 * tol).max(1.0);
    let unscored_lines: Vec<(usize, Vec<P2>)> =
        lines_of(unscored).into_iter().map(|(i, l)| (i, shift(l, origin))).collect();
    let truth_grid = SegmentGrid::new(&truth_lines.iter().map(|(_, l)| l.as_slice()).collect::<Vec<_>>(), cell);
    let unscored_grid = SegmentGrid::new(&unscored_lines.iter().map(|(_, l)| l.as_slice()).collect::<Vec<_>>(), cell);
    let pred_samples = samples(pred_lines, opts, region);
    let flags: Vec<(bool, bool)> = pred_samples
        .par_iter()
        .map(|s| {
            let near = truth_grid.nearest(s.point, tol).is_some();
            let on_unscored = !near && !unscored_lines.is_empty() && unscored_grid.nearest(s.point, tol).is_some();
            (near, on_unscored)
        })
        .collect();
    pred_samples.into_iter().zip(flags).collect()
}

/// HD maps draw a dashed boundary as one continuous line; predicted dashes then cover only the
/// paint. With `bridge_m > 0`, uncovered runs of a dashed truth line no longer than `bridge_m`
/// that lie between covered samples count as covered (the gaps between detected dashes).
fn bridge_dash_gaps(
    samples: &[Sample],
    covered: &[bool],
    truth: &[LaneLines<'_>],
    lines: &[(usize, Vec<P2>)],
    bridge_m: f64,
) -> Vec<bool> {
    let mut out = covered.to_vec();
    if bridge_m <= 0.0 {
        return out;
    }
    let mut start = 0;
    while start < samples.len() {
        let line = samples[start].line;
        let mut end = start;
        while end < samples.len() && samples[end].line == line {
            end += 1;
        }
        let dashed = truth[lines[line].0].0.style.as_deref() == Some("dashed");
        if dashed {
            let mut k = start;
            while k < end {
                if covered[k] {
                    k += 1;
                    continue;
                }
                let gap_start = k;
                let mut gap_len = 0.0;
                while k < end && !covered[k] {
                    gap_len += samples[k].length;
                    k += 1;
                }
                let bounded = gap_start > start && k < end;
                if bounded && gap_len <= bridge_m {
                    out[gap_start..k].iter_mut().for_each(|c| *c = true);
                }
            }
        }
        start = end;
    }
    out
}

fn ratio(a: f64, b: f64) -> Option<f64> {
    (b > 0.0).then(|| a / b)
}
