//! One-to-one matching of predicted to true features by footprint overlap (IoU), per class,
//! and the scoring of whole-crossing truth areas by the predicted bars inside them.
use super::geometry::{Footprint, P2, distance_to_line, distance_to_polygon, min_area_rectangle};
use super::{EvalFeature, EvalGeometry, EvalOptions};
use rayon::prelude::*;

/// The footprint a feature is compared by: polygons as given, centre lines as a corridor of
/// half-width `lane_tolerance_m`.
pub fn footprint_of(f: &EvalFeature, origin: P2, opts: &EvalOptions) -> Footprint {
    match &f.geometry {
        EvalGeometry::Polygons(polys) => {
            let shifted: Vec<Vec<Vec<P2>>> =
                polys.iter().map(|rings| rings.iter().map(|r| shift(r, origin)).collect()).collect();
            Footprint::multi_polygon(&shifted)
        }
        EvalGeometry::Lines(lines) => {
            let parts: Vec<Footprint> =
                lines.iter().map(|l| Footprint::corridor(&shift(l, origin), opts.lane_tolerance_m)).collect();
            // Parts of a MultiLineString are disjoint stripes (e.g. the two lines of a double).
            Footprint::concat(parts)
        }
    }
}

/// Distance from a local point to a truth feature's outline (0 inside); lines: to their
/// tolerance corridor.
fn distance_to_outline(f: &EvalFeature, p: P2, origin: P2, opts: &EvalOptions) -> f64 {
    let q = [p[0] + origin[0], p[1] + origin[1]];
    match &f.geometry {
        EvalGeometry::Polygons(polys) => {
            polys.iter().map(|rings| distance_to_polygon(q, rings)).fold(f64::INFINITY, f64::min)
        }
        EvalGeometry::Lines(lines) => lines
            .iter()
            .map(|l| (distance_to_line(q, l) - opts.lane_tolerance_m).max(0.0))
            .fold(f64::INFINITY, f64::min),
    }
}

pub fn shift(points: &[P2], origin: P2) -> Vec<P2> {
    points.iter().map(|p| [p[0] - origin[0], p[1] - origin[1]]).collect()
}

/// A prediction published as an oriented box: one polygon, one ring, four corners.
pub fn is_box(f: &EvalFeature) -> bool {
    matches!(&f.geometry, EvalGeometry::Polygons(p) if p.len() == 1 && p[0].len() == 1 && p[0][0].len() == 4)
}

/// A matched pair: truth index, prediction index, IoU, centroid distance (m).
#[derive(Debug, Clone, Copy)]
pub struct Pair {
    pub truth: usize,
    pub pred: usize,
    pub iou: f64,
    pub centroid_distance: f64,
}

/// Greedy one-to-one matching by best IoU (ties: lower truth index, then lower prediction index),
/// keeping pairs with IoU ≥ `opts.match_iou`.
///
/// When a prediction is a 4-corner box and `opts.compare_boxes` is set, it is compared with the
/// truth's minimum-area rectangle rather than its outline: the pipeline publishes boxes, and a
/// perfect box around a non-convex arrow or glyph overlaps the outline by only its fill ratio
/// (often 0.3–0.5), which would turn correct detections into misses.
///
/// With `centroid_m > 0` a pair also counts when the prediction's footprint centroid lies within
/// `centroid_m` of the truth outline (lines: of their tolerance corridor), whatever the IoU;
/// such pairs rank by IoU like the others, ties by centroid distance.
///
/// Lane lines given as painted polygons are compared with the painted footprint of predicted
/// centre lines: a corridor of half their `width` (else of `lane_tolerance_m`).
pub fn match_features(
    truth: &[&EvalFeature],
    pred: &[&EvalFeature],
    origin: P2,
    opts: &EvalOptions,
    centroid_m: f64,
) -> Vec<Pair> {
    let truth_fp: Vec<Footprint> = truth.par_iter().map(|f| footprint_of(f, origin, opts)).collect();
    let painted_lanes = truth.iter().any(|f| {
        f.class == crate::model::feature::MarkingClass::LaneLine.as_str()
            && matches!(f.geometry, EvalGeometry::Polygons(_))
    });
    let truth_box: Vec<Option<Footprint>> = truth
        .par_iter()
        .zip(&truth_fp)
        .map(|(f, fp)| {
            if !opts.compare_boxes || !matches!(f.geometry, EvalGeometry::Polygons(_)) {
                return None;
            }
            let rect = min_area_rectangle(&fp.vertices());
            (rect.len() == 4).then(|| Footprint::polygon(&[rect]))
        })
        .collect();
    let pred_fp: Vec<Footprint> = pred
        .par_iter()
        .map(|f| match (&f.geometry, painted_lanes) {
            (EvalGeometry::Lines(lines), true) => {
                let half = f.width.filter(|w| *w > 0.0).map_or(opts.lane_tolerance_m, |w| w / 2.0);
                Footprint::concat(lines.iter().map(|l| Footprint::corridor(&shift(l, origin), half)).collect())
            }
            _ => footprint_of(f, origin, opts),
        })
        .collect();
    let pred_is_box: Vec<bool> = pred.iter().map(|f| is_box(f)).collect();

    let boxes: Vec<super::geometry::Bbox> = pred_fp.iter().map(|f| f.bbox).collect();
    let index = BboxIndex::new(&boxes);
    let mut candidates: Vec<Pair> = (0..truth.len())
        .into_par_iter()
        .flat_map_iter(|ti| {
            let mut found = Vec::new();
            let query = match &truth_box[ti] {
                // The box stands for the same shape and is never smaller than the outline.
                Some(b) => b.bbox,
                None => truth_fp[ti].bbox,
            };
            let query = [query[0] - centroid_m, query[1] - centroid_m, query[2] + centroid_m, query[3] + centroid_m];
            for pi in index.overlapping(&query) {
                let pfp = &pred_fp[pi];
                let tfp = match (&truth_box[ti], pred_is_box[pi]) {
                    (Some(b), true) => b,
                    _ => &truth_fp[ti],
                };
                let near = centroid_m > 0.0 && distance_to_outline(truth[ti], pfp.centroid, origin, opts) <= centroid_m;
                if !near && !super::geometry::bbox_overlaps(&tfp.bbox, &pfp.bbox) {
                    continue;
                }
                let iou = tfp.iou(pfp);
                if (iou >= opts.match_iou && iou > 0.0) || near {
                    let d = (tfp.centroid[0] - pfp.centroid[0]).hypot(tfp.centroid[1] - pfp.centroid[1]);
                    found.push(Pair { truth: ti, pred: pi, iou, centroid_distance: d });
                }
            }
            found
        })
        .collect();
    candidates.sort_by(|a, b| {
        let by_distance = if centroid_m > 0.0 {
            a.centroid_distance.total_cmp(&b.centroid_distance)
        } else {
            std::cmp::Ordering::Equal
        };
        b.iou.total_cmp(&a.iou).then(by_distance).then(a.truth.cmp(&b.truth)).then(a.pred.cmp(&b.pred))
    });
    let mut truth_used = vec![false; truth.len()];
    let mut pred_used = vec![false; pred.len()];
    let mut pairs = Vec::new();
    for c in candidates {
        if !truth_used[c.truth] && !pred_used[c.pred] {
            truth_used[c.truth] = true;
            pred_used[c.pred] = true;
            pairs.push(c);
        }
    }
    pairs.sort_by_key(|p| (p.truth, p.pred));
    pairs
}

/// Per entry of `pred`: whether it lies mostly on one of `markings`: at least `min_fraction` of
/// the prediction's own footprint inside the marking's outline (lines: their tolerance corridor).
/// Used for markings the survey observed too little to score, which are neither right nor
/// wrong to find: a piece of one (an arrow's shaft without its head, seen by a few scan lines)
/// is about that marking even when its IoU with the whole outline is below `match_iou`.
pub fn mostly_on_flags(
    markings: &[&EvalFeature],
    pred: &[&EvalFeature],
    origin: P2,
    opts: &EvalOptions,
    min_fraction: f64,
) -> Vec<bool> {
    if markings.is_empty() || pred.is_empty() {
        return vec![false; pred.len()];
    }
    let marking_fp: Vec<Footprint> = markings.par_iter().map(|f| footprint_of(f, origin, opts)).collect();
    let boxes: Vec<super::geometry::Bbox> = marking_fp.iter().map(|f| f.bbox).collect();
    let index = BboxIndex::new(&boxes);
    pred.par_iter()
        .map(|f| {
            let fp = footprint_of(f, origin, opts);
            fp.area > 0.0
                && index.overlapping(&fp.bbox).into_iter().any(|m| {
                    super::geometry::bbox_overlaps(&marking_fp[m].bbox, &fp.bbox)
                        && marking_fp[m].intersection_area(&fp) >= min_fraction * fp.area
                })
        })
        .collect()
}

/// Candidate lookup by bounding box: a uniform grid of cells holding the boxes that touch them;
/// boxes spanning very many cells (long solid lines) sit in a short list checked every time.
struct BboxIndex<'a> {
    boxes: &'a [super::geometry::Bbox],
    cell: f64,
    /// (cell key, box index), sorted.
    table: Vec<(u64, u32)>,
    big: Vec<u32>,
}

const INDEX_CELL_M: f64 = 10.0;
const MAX_CELLS_PER_BOX: i64 = 64;

impl<'a> BboxIndex<'a> {
    fn new(boxes: &'a [super::geometry::Bbox]) -> Self {
        let cell = INDEX_CELL_M;
        let mut table = Vec::new();
        let mut big = Vec::new();
        for (i, b) in boxes.iter().enumerate() {
            let (x0, y0, x1, y1) = cell_range(b, cell);
            if (x1 - x0 + 1) * (y1 - y0 + 1) > MAX_CELLS_PER_BOX {
                big.push(i as u32);
                continue;
            }
            for cx in x0..=x1 {
                for cy in y0..=y1 {
                    table.push((cell_key(cx, cy), i as u32));
                }
            }
        }
        table.sort_unstable();
        BboxIndex { boxes, cell, table, big }
    }

    /// Indices of boxes overlapping `q`, ascending.
    fn overlapping(&self, q: &super::geometry::Bbox) -> Vec<usize> {
        let (x0, y0, x1, y1) = cell_range(q, self.cell);
        let mut out: Vec<u32> = if (x1 - x0 + 1) * (y1 - y0 + 1) > 16 * MAX_CELLS_PER_BOX {
            (0..self.boxes.len() as u32).collect()
        } else {
            let mut v = self.big.clone();
            for cx in x0..=x1 {
                for cy in y0..=y1 {
                    let k = cell_key(cx, cy);
                    let start = self.table.partition_point(|e| e.0 < k);
                    v.extend(self.table[start..].iter().take_while(|e| e.0 == k).map(|e| e.1));
                }
            }
            v
        };
        out.sort_unstable();
        out.dedup();
        out.into_iter().map(|i| i as usize).filter(|&i| super::geometry::bbox_overlaps(&self.boxes[i], q)).collect()
    }
}

fn cell_range(b: &super::geometry::Bbox, cell: f64) -> (i64, i64, i64, i64) {
    let c = |v: f64| (v / cell).floor() as i64;
    (c(b[0]), c(b[1]), c(b[2]), c(b[3]))
}

fn cell_key(cx: i64, cy: i64) -> u64 {
    (((cx + (1 << 31)) as u64) << 32) | ((cy + (1 << 31)) as u64 & 0xffff_ffff)
}

/// Per truth area: whether any bar was assigned and the fraction of its area the bars paint;
/// per bar: whether it lies (mostly) inside some area.
pub struct AreaAssignment {
    pub area_hit: Vec<bool>,
    pub area_fill: Vec<f64>,
    pub bar_inside: Vec<bool>,
}

/// Assigns each predicted bar to the truth area holding the largest share of it, if that share
/// is ≥ `opts.area_bar_inside_fraction`.
pub fn assign_bars(areas: &[&EvalFeature], bars: &[&EvalFeature], origin: P2, opts: &EvalOptions) -> AreaAssignment {
    let area_fp: Vec<Footprint> = areas.par_iter().map(|f| footprint_of(f, origin, opts)).collect();
    let bar_fp: Vec<Footprint> = bars.par_iter().map(|f| footprint_of(f, origin, opts)).collect();
    let best: Vec<Option<(usize, f64)>> = bar_fp
        .par_iter()
        .map(|b| {
            let mut best: Option<(usize, f64, f64)> = None;
            for (ai, a) in area_fp.iter().enumerate() {
                let inter = a.intersection_area(b);
                let share = if b.area > 0.0 { inter / b.area } else { 0.0 };
                if share >= opts.area_bar_inside_fraction && best.is_none_or(|(_, s, _)| share > s) {
                    best = Some((ai, share, inter));
                }
            }
            best.map(|(ai, _, inter)| (ai, inter))
        })
        .collect();
    let mut area_hit = vec![false; areas.len()];
    let mut painted = vec![0.0; areas.len()];
    for (ai, inter) in best.iter().flatten() {
        area_hit[*ai] = true;
        painted[*ai] += inter;
    }
    let area_fill =
        painted.iter().zip(&area_fp).map(|(p, a)| if a.area > 0.0 { (p / a.area).min(1.0) } else { 0.0 }).collect();
    AreaAssignment { area_hit, area_fill, bar_inside: best.iter().map(Option::is_some).collect() }
}
