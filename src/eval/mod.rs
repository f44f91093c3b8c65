//! Scores predicted road-marking features against truth (`roadcode eval`).
//!
//! * Per class: TP/FP/FN, precision, recall and F1 (seed 000 eq. 6) with one-to-one greedy
//!   matching by footprint IoU (exact polygon intersection, non-convex shapes and holes
//!   included; lane lines as corridors of `lane_tolerance_m` so single dashes match), and the
//!   centroid error of matched pairs (mean / RMSE / max, seed 001 Table XV style).
//! * Lane lines by length: coverage of the truth centre lines within the lateral tolerance,
//!   lateral RMSE over the covered part, style and colour accuracy, and precision of the
//!   predicted length.
//! * HD-map truth (Argoverse 2): lane boundaries with `lane_mark_type` words are mapped to
//!   class/style/colour; whole crossings are scored as areas (by the predicted bars inside them)
//!   only when [`EvalOptions::crosswalk_areas`] asks for it, never silently.
//! * [`ground_errors`]: type I / type II / total error of a ground filter.
//! * [`reliability`]: observed precision per confidence bin of every scored prediction, ECE.
//!
//! Everything is deterministic: sorted matching with index tie-breaks, ordered reductions.
mod geojson;
pub mod geometry;
mod lanes;
mod matching;
pub mod points;
pub mod reliability;

pub use geojson::{Collection, Role, map_mark_type, parse_collection, read_collection};

use crate::error::{Error, Result};
use crate::model::feature::MarkingClass;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// Class id of a truth crossing scored as an area (see [`EvalOptions::crosswalk_areas`]).
pub const AREA_CLASS: &str = "crosswalk_area";
/// Share of an unmatched prediction's footprint inside an unscored marking of its class above
/// which it is "on" that marking and not counted (half: more of it on the marking than off).
const DONT_CARE_INSIDE_FRACTION: f64 = 0.5;

/// Scoring options. Defaults suit markings of 10–45 cm width surveyed at centimetre accuracy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalOptions {
    /// Minimum IoU for a match. 0.3, not the 0.5 of object detection: markings are thin, so a
    /// lateral error of one third of a 30 cm stop line's width already halves the IoU while the
    /// centroid is 10 cm off — well inside HD-map tolerances (seed 001: ≤ 30 cm).
    pub match_iou: f64,
    /// Lateral tolerance (m) for lane-line coverage and precision, and the half-width of the
    /// corridor lane-line features are matched by.
    pub lane_tolerance_m: f64,
    /// Spacing (m) of the samples along lane lines.
    pub lane_sample_step_m: f64,
    /// Compare a 4-corner box prediction with the truth's minimum-area rectangle instead of its
    /// outline (a box around a non-convex arrow overlaps the outline only by its fill ratio).
    pub compare_boxes: bool,
    /// Accept truth features of class `crosswalk` (a whole crossing area, as in HD maps) and
    /// score them by the predicted `crosswalk_line` bars inside them (row `crosswalk_area`).
    pub crosswalk_areas: bool,
    /// Share of a predicted bar's area that must lie inside a crossing area to count for it.
    pub area_bar_inside_fraction: f64,
    /// Uncovered runs of a dashed truth line up to this length (m), between covered parts, count
    /// as covered: for maps that draw a dashed boundary as one continuous line (0 = off).
    pub dashed_gap_bridge_m: f64,
    /// Score only inside `[xmin, ymin, xmax, ymax]` (file coordinates): polygon features by their
    /// centroid, lane lines sample by sample. For maps larger than the surveyed area.
    pub region: Option<[f64; 4]>,
    /// Truth features whose `scanned_points` property (written by `roadcode scene`) is below
    /// this are not scored: a marking no ray reached (occluded by a barrier, beyond range) is
    /// not a miss of the extraction; a prediction on such a marking is not a false positive
    /// either (it is left out of the counts and the lane precision). 0 scores every truth feature.
    pub min_truth_points: f64,
    /// Likewise for the `scanned_fraction` property (share of the feature the scan observed).
    pub min_scanned_fraction: f64,
    /// A pair also matches when the predicted footprint's centroid lies within this distance (m)
    /// of the truth outline, whatever the IoU (thin markings: a slightly offset thin piece has a
    /// low IoU but is the same marking). `None` (`auto`): 0.25 m when the truth declares an
    /// `eval_region` (the benchmark protocol of such files), else off.
    pub centroid_match_m: Option<f64>,
    /// Reliability table: bins with fewer predictions are left out of its largest gap.
    pub reliability_min_count: usize,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            match_iou: 0.3,
            lane_tolerance_m: 0.20,
            lane_sample_step_m: 0.1,
            compare_boxes: true,
            crosswalk_areas: false,
            area_bar_inside_fraction: 0.5,
            dashed_gap_bridge_m: 0.0,
            region: None,
            min_truth_points: 0.0,
            min_scanned_fraction: 0.0,
            centroid_match_m: None,
            reliability_min_count: reliability::DEFAULT_MIN_COUNT,
        }
    }
}

impl EvalOptions {
    /// The option names, as `set` and the JSON report spell them.
    pub const KEYS: [&'static str; 12] = [
        "match_iou",
        "lane_tolerance_m",
        "lane_sample_step_m",
        "compare_boxes",
        "crosswalk_areas",
        "area_bar_inside_fraction",
        "dashed_gap_bridge_m",
        "region",
        "min_truth_points",
        "min_scanned_fraction",
        "centroid_match_m",
        "reliability_min_count",
    ];

    /// Sets one option from text (`--set key=value`): numbers, `true`/`false`, and for `region`
    /// `xmin,ymin,xmax,ymax` or `none`. Unknown keys and bad values are errors; the result is
    /// validated.
    pub fn set(&mut self, key: &str, value: &str) -> Result<()> {
        let v = value.trim();
        let num = || -> Result<f64> {
            v.parse::<f64>().map_err(|_| Error::option("eval", key, format!("`{v}` is not a number")))
        };
        let flag = || -> Result<bool> {
            match v {
                "true" | "yes" | "1" => Ok(true),
                "false" | "no" | "0" => Ok(false),
                _ => Err(Error::option("eval", key, format!("`{v}` is not true or false"))),
            }
        };
        match key {
            "match_iou" => self.match_iou = num()?,
            "lane_tolerance_m" => self.lane_tolerance_m = num()?,
            "lane_sample_step_m" => self.lane_sample_step_m = num()?,
            "compare_boxes" => self.compare_boxes = flag()?,
            "crosswalk_areas" => self.crosswalk_areas = flag()?,
            "area_bar_inside_fraction" => self.area_bar_inside_fraction = num()?,
            "dashed_gap_bridge_m" => self.dashed_gap_bridge_m = num()?,
            "min_scanned_fraction" => {
                self.min_scanned_fraction =
                    v.parse::<f64>().map_err(|_| Error::option("eval", key, format!("`{v}` is not a number")))?
            }
            "min_truth_points" => {
                self.min_truth_points =
                    v.parse::<f64>().map_err(|_| Error::option("eval", key, format!("`{v}` is not a number")))?
            }
            "centroid_match_m" if v.eq_ignore_ascii_case("auto") => self.centroid_match_m = None,
            "centroid_match_m" => self.centroid_match_m = Some(num()?),
            "reliability_min_count" => {
                self.reliability_min_count = v
                    .parse::<usize>()
                    .map_err(|_| Error::option("eval", key, format!("`{v}` is not a whole number")))?
            }
            "region" if v.eq_ignore_ascii_case("none") => self.region = None,
            "region" => {
                let parts: Vec<f64> = v
                    .split(',')
                    .map(|p| p.trim().parse::<f64>())
                    .collect::<Result<_, _>>()
                    .map_err(|_| Error::option("eval", key, format!("`{v}` is not xmin,ymin,xmax,ymax")))?;
                let r: [f64; 4] = parts
                    .try_into()
                    .map_err(|_| Error::option("eval", key, format!("`{v}` needs exactly 4 numbers")))?;
                self.region = Some(r);
            }
            _ => {
                let hint = crate::util::did_you_mean(key, &Self::KEYS)
                    .map(|s| format!(" (did you mean `{s}`?)"))
                    .unwrap_or_default();
                return Err(Error::option("eval", key, format!("unknown option{hint}")));
            }
        }
        self.validate()
    }

    /// Checks every option's range; `evaluate_files` calls it.
    pub fn validate(&self) -> Result<()> {
        let bad = |key: &str, msg: &str| Err(Error::option("eval", key, msg));
        if !(self.match_iou > 0.0 && self.match_iou <= 1.0) {
            return bad("match_iou", "must be in (0, 1]");
        }
        if !(self.lane_tolerance_m > 0.0 && self.lane_tolerance_m.is_finite()) {
            return bad("lane_tolerance_m", "must be a positive length");
        }
        if !(self.lane_sample_step_m > 0.0 && self.lane_sample_step_m.is_finite()) {
            return bad("lane_sample_step_m", "must be a positive length");
        }
        if !(self.area_bar_inside_fraction > 0.0 && self.area_bar_inside_fraction <= 1.0) {
            return bad("area_bar_inside_fraction", "must be in (0, 1]");
        }
        if !(self.dashed_gap_bridge_m >= 0.0 && self.dashed_gap_bridge_m.is_finite()) {
            return bad("dashed_gap_bridge_m", "must be a length ≥ 0");
        }
        if let Some(c) = self.centroid_match_m
            && !(c >= 0.0 && c.is_finite())
        {
            return bad("centroid_match_m", "must be a distance ≥ 0 (or auto)");
        }
        if let Some(r) = self.region
            && !(r.iter().all(|v| v.is_finite()) && r[0] < r[2] && r[1] < r[3])
        {
            return bad("region", "must be [xmin, ymin, xmax, ymax] with min < max");
        }
        Ok(())
    }
}

/// Geometry of a feature in file coordinates (x, y; z is ignored for scoring).
#[derive(Debug, Clone, PartialEq)]
pub enum EvalGeometry {
    /// Centre lines (one for a LineString, several for a MultiLineString).
    Lines(Vec<Vec<[f64; 2]>>),
    /// Polygons, each `[outer ring, holes...]`, rings not repeating their first point.
    Polygons(Vec<Vec<Vec<[f64; 2]>>>),
}

/// One truth or predicted feature as the evaluator sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalFeature {
    pub id: String,
    /// A [`MarkingClass`] id, or [`AREA_CLASS`] for truth crossing areas.
    pub class: String,
    /// Lane lines: solid | dashed | double.
    pub style: Option<String>,
    pub color: Option<String>,
    pub width: Option<f64>,
    pub geometry: EvalGeometry,
}

/// Mean, RMSE and maximum of a set of distances (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorStats {
    pub n: usize,
    pub mean: f64,
    pub rmse: f64,
    pub max: f64,
}

impl ErrorStats {
    fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        let n = values.len() as f64;
        Some(ErrorStats {
            n: values.len(),
            mean: values.iter().sum::<f64>() / n,
            rmse: (values.iter().map(|v| v * v).sum::<f64>() / n).sqrt(),
            max: values.iter().copied().fold(0.0, f64::max),
        })
    }
}

/// Detection scores of one class. Ratios are `None` when undefined (no truth and no prediction).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassScore {
    pub class: String,
    pub truth: usize,
    pub pred: usize,
    pub tp: usize,
    pub fp: usize,
    #[serde(rename = "fn")]
    pub fn_: usize,
    pub precision: Option<f64>,
    pub recall: Option<f64>,
    pub f1: Option<f64>,
    /// Mean IoU of the matched pairs.
    pub mean_iou: Option<f64>,
    /// Distance between the centroids of matched footprints.
    pub centroid_error: Option<ErrorStats>,
}

impl ClassScore {
    fn new(class: &str, truth: usize, pred: usize, tp: usize, fp: usize, fn_: usize) -> Self {
        let div = |a: usize, b: usize| (b > 0).then(|| a as f64 / b as f64);
        ClassScore {
            class: class.to_string(),
            truth,
            pred,
            tp,
            fp,
            fn_,
            precision: div(tp, tp + fp),
            recall: div(tp, tp + fn_),
            // 2PR/(P+R) written as 2TP/(2TP+FP+FN): equal where both are defined, and 0 (not
            // undefined) when there are errors but no true positive.
            f1: div(2 * tp, 2 * tp + fp + fn_),
            mean_iou: None,
            centroid_error: None,
        }
    }
}

/// Lane-line length coverage of one truth style.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct StyleCoverage {
    pub style: String,
    pub truth_length_m: f64,
    pub covered_length_m: f64,
    pub coverage: Option<f64>,
    /// Covered length whose nearest prediction has this style.
    pub style_correct_m: f64,
}

/// Lane-line scores by length.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LaneScore {
    pub tolerance_m: f64,
    pub truth_length_m: f64,
    /// Truth length within the tolerance of a predicted line (plus bridged dash gaps, if enabled).
    pub covered_length_m: f64,
    pub coverage: Option<f64>,
    /// Truth length with a predicted line within tolerance (the base of RMSE and accuracies).
    pub measured_length_m: f64,
    pub lateral_rmse_m: Option<f64>,
    pub lateral_mean_m: Option<f64>,
    pub lateral_max_m: Option<f64>,
    pub style_accuracy: Option<f64>,
    /// Measured length where both truth and prediction carry a colour.
    pub color_compared_m: f64,
    pub color_accuracy: Option<f64>,
    /// Predicted length scored for precision (along scored truth or along no truth at all).
    pub pred_length_m: f64,
    pub pred_matched_length_m: f64,
    /// Predicted length along unscored truth lines only: neither right nor wrong.
    pub pred_unscored_length_m: f64,
    pub precision: Option<f64>,
    /// Harmonic mean of length precision and coverage.
    pub f1: Option<f64>,
    pub by_style: Vec<StyleCoverage>,
}

/// Crossing areas scored by the predicted bars inside them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AreaScore {
    pub areas: usize,
    /// Areas holding at least one predicted bar.
    pub areas_detected: usize,
    pub bars: usize,
    /// Bars with at least `area_bar_inside_fraction` of their area inside one crossing.
    pub bars_inside: usize,
    /// `areas_detected / areas`.
    pub recall: Option<f64>,
    /// `bars_inside / bars`.
    pub precision: Option<f64>,
    pub f1: Option<f64>,
    /// Mean over areas of the fraction of the area painted by its bars (ladder crossings are
    /// 33–50 % paint, so this is not expected near 1).
    pub mean_paint_fill: Option<f64>,
}

/// The result of one evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    pub truth_file: Option<String>,
    pub pred_file: Option<String>,
    /// The files' common `crs`, if declared.
    pub crs: Option<String>,
    pub options: EvalOptions,
    /// One row per marking class in `MarkingClass::ALL` order, then `crosswalk_area` if scored.
    pub classes: Vec<ClassScore>,
    pub lanes: LaneScore,
    pub crosswalk_areas: Option<AreaScore>,
    /// Truth features left out on purpose (map boundaries marked `NONE`).
    pub truth_skipped: usize,
    /// Truth flagged `difficult` (don't-care: neither found nor missed).
    pub truth_difficult: usize,
    /// The centroid distance (m) that also makes a pair (0: IoU only); see
    /// [`EvalOptions::centroid_match_m`].
    pub centroid_match_m: f64,
    /// Whether the truth's `eval_region` polygon bounded the scoring.
    pub eval_region: bool,
    /// Micro-averaged detection over the marking classes present in the truth.
    pub overall: OverallScore,
    /// Observed precision per confidence bin (every scored prediction; see [`reliability`]).
    pub reliability: reliability::Reliability,
    pub notes: Vec<String>,
}

/// TP/FP/FN summed over the marking classes present in the truth (scored or don't-care truth
/// of the class inside the region); lane lines count per piece (each dash).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct OverallScore {
    pub classes: Vec<String>,
    pub tp: usize,
    pub fp: usize,
    #[serde(rename = "fn")]
    pub fn_: usize,
    pub precision: Option<f64>,
    pub recall: Option<f64>,
    pub f1: Option<f64>,
}

/// What richer truth files carry beside their features (benchmark truth): centre lines of lane
/// lines given as painted polygons and the polygon bounding what is scored. Vectors run parallel
/// to the feature slices passed to [`evaluate_in`]; missing entries are `None` (lane-line
/// polygons without one get a derived centre line).
#[derive(Debug, Clone, Default)]
pub struct EvalContext {
    pub truth_centerlines: Vec<Option<Vec<Vec<[f64; 2]>>>>,
    pub unscored_centerlines: Vec<Option<Vec<Vec<[f64; 2]>>>>,
    /// Per unscored truth feature: flagged `difficult` (benchmark don't-care: a prediction
    /// matching it by the matching rule is not counted). Missing entries: not difficult.
    pub unscored_difficult: Vec<bool>,
    pub pred_centerlines: Vec<Option<Vec<Vec<[f64; 2]>>>>,
    /// Per prediction: its `confidence` (for the reliability table; missing entries: none).
    pub pred_confidence: Vec<Option<f64>>,
    /// Polygons `[outer, holes...]`: features by their footprint centroid, lane-line lengths
    /// sample by sample.
    pub eval_region: Option<Vec<Vec<Vec<[f64; 2]>>>>,
}

/// Reads both files and evaluates. A `crs` declared by both files must agree.
pub fn evaluate_files(truth: &Path, pred: &Path, opts: &EvalOptions) -> Result<EvalReport> {
    evaluate_truth_files(&[truth], pred, opts)
}

/// Like [`evaluate_files`] with the truth spread over several files (an HD map exported as one
/// file per layer, e.g. Argoverse 2 `painted_lines.geojson` + `crosswalks.geojson`). Every
/// declared `crs` must agree.
pub fn evaluate_truth_files(truths: &[&Path], pred: &Path, opts: &EvalOptions) -> Result<EvalReport> {
    opts.validate()?;
    if truths.is_empty() {
        return Err(Error::usage("eval: no truth file given"));
    }
    let mut truth_sets = Vec::with_capacity(truths.len());
    for path in truths {
        truth_sets.push((*path, read_collection(path, Role::Truth, opts)?));
    }
    let p = read_collection(pred, Role::Prediction, opts)?;
    // The first declared CRS is the reference; every other declaration must equal it.
    let mut crs: Option<(&String, &Path)> = None;
    let mut undeclared = Vec::new();
    for (path, declared) in truth_sets.iter().map(|(path, c)| (*path, &c.crs)).chain([(pred, &p.crs)]) {
        match (declared, crs) {
            (Some(b), Some((a, first))) if a != b => {
                return Err(Error::input(
                    path,
                    "crs",
                    format!("CRS `{b}` differs from `{a}` declared by {}", first.display()),
                ));
            }
            (Some(b), None) => crs = Some((b, path)),
            (Some(_), Some(_)) => {}
            (None, _) => undeclared.push(path.display().to_string()),
        }
    }
    let crs = crs.map(|(c, _)| c.clone());
    let skipped: usize = truth_sets.iter().map(|(_, c)| c.skipped).sum();
    let difficult: usize = truth_sets.iter().map(|(_, c)| c.difficult).sum();
    let unscored: Vec<EvalFeature> = truth_sets.iter().flat_map(|(_, c)| c.unscored.iter().cloned()).collect();
    let regions: Vec<Vec<Vec<[f64; 2]>>> =
        truth_sets.iter().filter_map(|(_, c)| c.eval_region.clone()).flatten().collect();
    let ctx = EvalContext {
        truth_centerlines: truth_sets.iter().flat_map(|(_, c)| c.centerlines.iter().cloned()).collect(),
        unscored_centerlines: truth_sets.iter().flat_map(|(_, c)| c.unscored_centerlines.iter().cloned()).collect(),
        unscored_difficult: truth_sets.iter().flat_map(|(_, c)| c.unscored_difficult.iter().copied()).collect(),
        pred_centerlines: p.centerlines.clone(),
        pred_confidence: p.confidences.clone(),
        eval_region: (!regions.is_empty()).then_some(regions),
    };
    let features: Vec<EvalFeature> = truth_sets.into_iter().flat_map(|(_, c)| c.features).collect();
    let mut report = evaluate_in(&features, &unscored, &p.features, opts, &ctx);
    report.truth_difficult = difficult;
    report.truth_file = Some(truths.iter().map(|t| t.display().to_string()).collect::<Vec<_>>().join(", "));
    report.pred_file = Some(pred.display().to_string());
    report.truth_skipped = skipped;
    if skipped > 0 {
        report.notes.push(format!("{skipped} truth features skipped (unpainted map boundaries, type NONE)"));
    }
    if difficult > 0 {
        report.notes.push(format!(
            "{difficult} truth features flagged difficult: don't-care (a prediction on one is not counted)"
        ));
    }
    if unscored.len() > difficult {
        report.notes.push(format!(
            "{} truth features observed too little to score (min_truth_points, min_scanned_fraction): predictions on them are not counted",
            unscored.len() - difficult
        ));
    }
    if crs.is_some() && !undeclared.is_empty() {
        report.notes.push(format!("no crs declared in {}; assumed to be the same", undeclared.join(", ")));
    }
    report.crs = crs;
    Ok(report)
}

/// Scores `pred` against `truth`. Options out of range fall back to their defaults here
/// ([`evaluate_files`] and [`EvalOptions::set`] reject them with an error instead).
pub fn evaluate(truth: &[EvalFeature], pred: &[EvalFeature], opts: &EvalOptions) -> EvalReport {
    evaluate_with_unscored(truth, &[], pred, opts)
}

/// Like [`evaluate`], with truth markings the survey observed too little of to score
/// (`unscored`): a prediction matching one is neither a true nor a false positive — it is
/// left out of the counts and of the lane-line precision, as detection benchmarks treat
/// "don't care" objects.
pub fn evaluate_with_unscored(
    truth: &[EvalFeature],
    unscored: &[EvalFeature],
    pred: &[EvalFeature],
    opts: &EvalOptions,
) -> EvalReport {
    evaluate_in(truth, unscored, pred, opts, &EvalContext::default())
}

/// The region scored, in local coordinates: the `region` box and the truth's `eval_region`.
pub(crate) struct Region {
    bbox: Option<geometry::Bbox>,
    polygons: Vec<Vec<Vec<geometry::P2>>>,
}

impl Region {
    pub(crate) fn contains(&self, p: geometry::P2) -> bool {
        self.bbox.is_none_or(|r| p[0] >= r[0] && p[0] <= r[2] && p[1] >= r[1] && p[1] <= r[3])
            && (self.polygons.is_empty() || self.polygons.iter().any(|rings| geometry::point_in_polygon(p, rings)))
    }
}

/// Like [`evaluate_with_unscored`], with the extras of richer truth files ([`EvalContext`]).
pub fn evaluate_in(
    truth: &[EvalFeature],
    unscored: &[EvalFeature],
    pred: &[EvalFeature],
    opts: &EvalOptions,
    ctx: &EvalContext,
) -> EvalReport {
    let opts = sanitised(opts);
    let origin = local_origin(truth.iter().chain(pred));
    let region = Region {
        bbox: opts.region.map(|r| [r[0] - origin[0], r[1] - origin[1], r[2] - origin[0], r[3] - origin[1]]),
        polygons: ctx
            .eval_region
            .iter()
            .flatten()
            .map(|rings| rings.iter().map(|r| matching::shift(r, origin)).collect())
            .collect(),
    };
    let centroid_m = opts.centroid_match_m.unwrap_or(if ctx.eval_region.is_some() { 0.25 } else { 0.0 });
    let in_region = |f: &EvalFeature| -> bool {
        if opts.region.is_none() && region.polygons.is_empty() {
            return true;
        }
        region.contains(matching::footprint_of(f, origin, &opts).centroid)
    };
    // Counting keeps features whose footprint centroid is in the region; lane-line lengths are
    // clipped sample by sample, so they take every line.
    let all_truth: Vec<&EvalFeature> = truth.iter().collect();
    let all_pred: Vec<&EvalFeature> = pred.iter().collect();
    let truth: Vec<&EvalFeature> = truth.iter().filter(|f| in_region(f)).collect();
    let confidence_of = |i: usize| ctx.pred_confidence.get(i).copied().flatten();
    let (pred, pred_conf): (Vec<&EvalFeature>, Vec<Option<f64>>) =
        pred.iter().enumerate().filter(|(_, f)| in_region(f)).map(|(i, f)| (f, confidence_of(i))).unzip();
    // Every scored prediction with its confidence and whether it is correct (reliability table).
    let mut outcomes: Vec<(String, Option<f64>, bool)> = Vec::new();
    let mut outcome_ids: Vec<String> = Vec::new();
    let lane_name = MarkingClass::LaneLine.as_str();
    let of_class = |set: &[&EvalFeature], class: &str| -> Vec<usize> {
        set.iter().enumerate().filter(|(_, f)| f.class == class).map(|(i, _)| i).collect()
    };

    let mut notes = Vec::new();
    // Rows of the marking classes present in the truth (for the overall figure).
    let mut present: Vec<usize> = Vec::new();
    let areas: Vec<&EvalFeature> = of_class(&truth, AREA_CLASS).into_iter().map(|i| truth[i]).collect();
    let score_areas = opts.crosswalk_areas && !areas.is_empty();
    let mut classes = Vec::new();
    for class in MarkingClass::ALL {
        let name = class.as_str();
        let t: Vec<&EvalFeature> = of_class(&truth, name).into_iter().map(|i| truth[i]).collect();
        let p_idx = of_class(&pred, name);
        let p: Vec<&EvalFeature> = p_idx.iter().map(|&i| pred[i]).collect();
        if class == MarkingClass::CrosswalkLine && score_areas && t.is_empty() {
            notes.push(
                "truth has crossing areas, not bars: crosswalk_line predictions are scored in row crosswalk_area"
                    .into(),
            );
            continue;
        }
        let pairs = matching::match_features(&t, &p, origin, &opts, centroid_m);
        // Unmatched predictions lying mostly on an unscored marking of the class are not
        // counted: the marking is neither right nor wrong to find, and what the survey shows of
        // it (a few scan lines) is often a piece whose IoU with the whole outline is low.
        let matched: std::collections::BTreeSet<usize> = pairs.iter().map(|x| x.pred).collect();
        let rest_idx: Vec<usize> = (0..p.len()).filter(|i| !matched.contains(i)).collect();
        let rest: Vec<&EvalFeature> = rest_idx.iter().map(|&i| p[i]).collect();
        let dont_care: Vec<&EvalFeature> = unscored.iter().filter(|f| f.class == name && in_region(f)).collect();
        // Difficult truth takes the predictions left over that match it by the same rule (as
        // crowd/ignore truth in detection benchmarks: scored truth is matched first); then any
        // unscored truth those lying mostly on one.
        let difficult: Vec<&EvalFeature> = unscored
            .iter()
            .enumerate()
            .filter(|(i, f)| {
                ctx.unscored_difficult.get(*i).copied().unwrap_or(false) && f.class == name && in_region(f)
            })
            .map(|(_, f)| f)
            .collect();
        let on_dont_care: std::collections::BTreeSet<usize> =
            matching::match_features(&difficult, &rest, origin, &opts, centroid_m).iter().map(|x| x.pred).collect();
        let rest_idx: Vec<usize> = (0..rest.len()).filter(|i| !on_dont_care.contains(i)).map(|i| rest_idx[i]).collect();
        let rest: Vec<&EvalFeature> = rest_idx.iter().map(|&i| p[i]).collect();
        let on_unscored = matching::mostly_on_flags(&dont_care, &rest, origin, &opts, DONT_CARE_INSIDE_FRACTION);
        let ignored = on_dont_care.len() + on_unscored.iter().filter(|f| **f).count();
        // Lane lines are judged by length below; the rest: matched = correct, and the false
        // positives are what is left once don't-care predictions are taken out.
        if name != lane_name {
            for (k, &pi) in p_idx.iter().enumerate() {
                if matched.contains(&k) {
                    outcomes.push((name.to_string(), pred_conf[pi], true));
                    outcome_ids.push(pred[pi].id.clone());
                }
            }
            for (k, &r) in rest_idx.iter().enumerate() {
                if !on_unscored[k] {
                    outcomes.push((name.to_string(), pred_conf[p_idx[r]], false));
                    outcome_ids.push(pred[p_idx[r]].id.clone());
                }
            }
        }
        let counted = p.len() - ignored;
        if !t.is_empty() || !dont_care.is_empty() {
            present.push(classes.len());
        }
        let mut row =
            ClassScore::new(name, t.len(), counted, pairs.len(), counted - pairs.len(), t.len() - pairs.len());
        if !pairs.is_empty() {
            row.mean_iou = Some(pairs.iter().map(|x| x.iou).sum::<f64>() / pairs.len() as f64);
        }
        row.centroid_error = ErrorStats::of(&pairs.iter().map(|x| x.centroid_distance).collect::<Vec<_>>());
        classes.push(row);
    }

    let crosswalk_areas = score_areas.then(|| {
        let bar_idx = of_class(&pred, MarkingClass::CrosswalkLine.as_str());
        let bars: Vec<&EvalFeature> = bar_idx.iter().map(|&i| pred[i]).collect();
        let a = matching::assign_bars(&areas, &bars, origin, &opts);
        for (&i, inside) in bar_idx.iter().zip(&a.bar_inside) {
            outcomes.push((MarkingClass::CrosswalkLine.as_str().to_string(), pred_conf[i], *inside));
            outcome_ids.push(pred[i].id.clone());
        }
        let detected = a.area_hit.iter().filter(|h| **h).count();
        let inside = a.bar_inside.iter().filter(|h| **h).count();
        let recall = (!areas.is_empty()).then(|| detected as f64 / areas.len() as f64);
        let precision = (!bars.is_empty()).then(|| inside as f64 / bars.len() as f64);
        let f1 = match (precision, recall) {
            (Some(p), Some(r)) if p + r > 0.0 => Some(2.0 * p * r / (p + r)),
            (_, Some(_)) => Some(0.0),
            _ => None,
        };
        let mut row =
            ClassScore::new(AREA_CLASS, areas.len(), bars.len(), detected, bars.len() - inside, areas.len() - detected);
        row.precision = precision;
        row.recall = recall;
        row.f1 = f1;
        classes.push(row);
        AreaScore {
            areas: areas.len(),
            areas_detected: detected,
            bars: bars.len(),
            bars_inside: inside,
            recall,
            precision,
            f1,
            mean_paint_fill: (!areas.is_empty()).then(|| a.area_fill.iter().sum::<f64>() / areas.len() as f64),
        }
    });

    // Lane lines with their centre lines: line geometry as given, painted polygons by their
    // `centerline` (from the context) or one derived from the outline.
    fn with_lines<'a>(set: &[&'a EvalFeature], extra: &[Option<Vec<Vec<[f64; 2]>>>]) -> Vec<lanes::LaneLines<'a>> {
        let lane = MarkingClass::LaneLine.as_str();
        set.iter()
            .enumerate()
            .filter(|(_, f)| f.class == lane)
            .map(|(i, f)| {
                let lines = match (&f.geometry, extra.get(i).and_then(Option::as_ref)) {
                    (EvalGeometry::Lines(l), _) => l.clone(),
                    (EvalGeometry::Polygons(_), Some(c)) => c.clone(),
                    (EvalGeometry::Polygons(p), None) => {
                        p.iter().map(|rings| geometry::polygon_centerline(&rings[0])).collect()
                    }
                };
                (*f, lines)
            })
            .collect()
    }
    let all_unscored: Vec<&EvalFeature> = unscored.iter().collect();
    let t_lanes = with_lines(&all_truth, &ctx.truth_centerlines);
    let p_lanes = with_lines(&all_pred, &ctx.pred_centerlines);
    let u_lanes = with_lines(&all_unscored, &ctx.unscored_centerlines);
    let lanes = lanes::score_lanes(&t_lanes, &u_lanes, &p_lanes, origin, &opts, &region);
    // Lane-line pieces by length (reliability::LANE_RULE): correct when at least half of the
    // length counted for precision lies along scored truth.
    let lane_pred_idx: Vec<usize> = (0..all_pred.len()).filter(|&i| all_pred[i].class == lane_name).collect();
    for (&i, piece) in
        lane_pred_idx.iter().zip(lanes::piece_lengths(&t_lanes, &u_lanes, &p_lanes, origin, &opts, &region))
    {
        let counted = piece.total_m - piece.unscored_m;
        if piece.total_m <= 0.0 || piece.unscored_m > 0.5 * piece.total_m {
            continue; // outside the region, or mostly along unscored truth: not scored
        }
        outcomes.push((lane_name.to_string(), confidence_of(i), piece.matched_m >= 0.5 * counted));
        outcome_ids.push(all_pred[i].id.clone());
    }
    let class_order: Vec<&str> = MarkingClass::ALL.iter().map(|c| c.as_str()).collect();
    let mut reliability = reliability::Reliability::build(&outcomes, &class_order, opts.reliability_min_count);
    reliability.predictions = outcome_ids
        .into_iter()
        .zip(outcomes)
        .map(|(id, (class, confidence, correct))| reliability::Verdict { id, class, confidence, correct })
        .collect();

    let mut overall = OverallScore::default();
    for &i in &present {
        let c = &classes[i];
        overall.classes.push(c.class.clone());
        overall.tp += c.tp;
        overall.fp += c.fp;
        overall.fn_ += c.fn_;
    }
    let div = |a: usize, b: usize| (b > 0).then(|| a as f64 / b as f64);
    overall.precision = div(overall.tp, overall.tp + overall.fp);
    overall.recall = div(overall.tp, overall.tp + overall.fn_);
    overall.f1 = div(2 * overall.tp, 2 * overall.tp + overall.fp + overall.fn_);

    EvalReport {
        truth_file: None,
        pred_file: None,
        crs: None,
        options: opts,
        classes,
        lanes,
        crosswalk_areas,
        truth_skipped: 0,
        truth_difficult: 0,
        centroid_match_m: centroid_m,
        eval_region: !region.polygons.is_empty(),
        overall,
        reliability,
        notes,
    }
}

fn sanitised(opts: &EvalOptions) -> EvalOptions {
    let d = EvalOptions::default();
    let mut o = opts.clone();
    let in_unit = |v: f64| v > 0.0 && v <= 1.0;
    let length = |v: f64| v > 0.0 && v.is_finite();
    if !in_unit(o.match_iou) {
        o.match_iou = d.match_iou;
    }
    if !length(o.lane_tolerance_m) {
        o.lane_tolerance_m = d.lane_tolerance_m;
    }
    if !length(o.lane_sample_step_m) {
        o.lane_sample_step_m = d.lane_sample_step_m;
    }
    if !in_unit(o.area_bar_inside_fraction) {
        o.area_bar_inside_fraction = d.area_bar_inside_fraction;
    }
    if !(o.dashed_gap_bridge_m >= 0.0 && o.dashed_gap_bridge_m.is_finite()) {
        o.dashed_gap_bridge_m = d.dashed_gap_bridge_m;
    }
    if o.centroid_match_m.is_some_and(|c| !(c >= 0.0 && c.is_finite())) {
        o.centroid_match_m = None;
    }
    if o.validate().is_err() {
        o.region = None; // the only check left is the region's
    }
    o
}

/// The lower-left corner of all coordinates: geometry is computed relative to it, so projected
/// coordinates of 10^6 m keep their centimetres in f64 products.
fn local_origin<'a>(features: impl Iterator<Item = &'a EvalFeature>) -> [f64; 2] {
    let mut o = [f64::INFINITY, f64::INFINITY];
    for f in features {
        let mut visit = |p: &[f64; 2]| {
            o[0] = o[0].min(p[0]);
            o[1] = o[1].min(p[1]);
        };
        match &f.geometry {
            EvalGeometry::Lines(ls) => ls.iter().flatten().for_each(&mut visit),
            EvalGeometry::Polygons(ps) => ps.iter().flatten().flatten().for_each(&mut visit),
        }
    }
    if o[0].is_finite() { o } else { [0.0, 0.0] }
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.3}")).unwrap_or_else(|| "-".to_string())
}

impl EvalReport {
    /// A fixed-width text table: one row per class, then the lane-line block.
    pub fn to_table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:<15} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>8} {:>8} {:>8}",
            "class", "truth", "pred", "TP", "FP", "FN", "P", "R", "F1", "IoU", "c.mean", "c.rmse", "c.max"
        );
        for c in &self.classes {
            let (m, r, x) = match c.centroid_error {
                Some(e) => (format!("{:.3}", e.mean), format!("{:.3}", e.rmse), format!("{:.3}", e.max)),
                None => ("-".into(), "-".into(), "-".into()),
            };
            let _ = writeln!(
                s,
                "{:<15} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>8} {:>8} {:>8}",
                c.class,
                c.truth,
                c.pred,
                c.tp,
                c.fp,
                c.fn_,
                fmt_opt(c.precision),
                fmt_opt(c.recall),
                fmt_opt(c.f1),
                fmt_opt(c.mean_iou),
                m,
                r,
                x
            );
        }
        let o = &self.overall;
        if !o.classes.is_empty() {
            let _ = writeln!(
                s,
                "{:<15} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6}   (micro over {}; lane lines per piece)",
                "overall",
                o.tp + o.fn_,
                o.tp + o.fp,
                o.tp,
                o.fp,
                o.fn_,
                fmt_opt(o.precision),
                fmt_opt(o.recall),
                fmt_opt(o.f1),
                o.classes.join(", ")
            );
            let _ = writeln!(s, "overall F1 {}", fmt_opt(o.f1));
        }
        let l = &self.lanes;
        let _ = writeln!(
            s,
            "\nlane lines by length (the lane_line row above counts pieces, e.g. dashes; tolerance {:.3} m): truth {:.3} m, predicted {:.3} m",
            l.tolerance_m, l.truth_length_m, l.pred_length_m
        );
        if l.pred_unscored_length_m > 0.0 {
            let _ =
                writeln!(s, "  (and {:.3} m predicted along unscored truth: not counted)", l.pred_unscored_length_m);
        }
        let _ =
            writeln!(s, "  coverage {}  precision {}  F1 {}", fmt_opt(l.coverage), fmt_opt(l.precision), fmt_opt(l.f1));
        let _ = writeln!(
            s,
            "  lateral RMSE {} m  mean {} m  max {} m",
            fmt_opt(l.lateral_rmse_m),
            fmt_opt(l.lateral_mean_m),
            fmt_opt(l.lateral_max_m)
        );
        let _ = writeln!(
            s,
            "  style accuracy {}  colour accuracy {} (over {:.3} m)",
            fmt_opt(l.style_accuracy),
            fmt_opt(l.color_accuracy),
            l.color_compared_m
        );
        if !l.by_style.is_empty() {
            let _ = writeln!(
                s,
                "  {:<8} {:>12} {:>12} {:>9} {:>12}",
                "style", "truth_m", "covered_m", "coverage", "style_ok_m"
            );
            for b in &l.by_style {
                let _ = writeln!(
                    s,
                    "  {:<8} {:>12.3} {:>12.3} {:>9} {:>12.3}",
                    b.style,
                    b.truth_length_m,
                    b.covered_length_m,
                    fmt_opt(b.coverage),
                    b.style_correct_m
                );
            }
        }
        if let Some(a) = &self.crosswalk_areas {
            let _ = writeln!(
                s,
                "\ncrossing areas: {} of {} detected, {} of {} bars inside; P {} R {} F1 {}; mean paint fill {}",
                a.areas_detected,
                a.areas,
                a.bars_inside,
                a.bars,
                fmt_opt(a.precision),
                fmt_opt(a.recall),
                fmt_opt(a.f1),
                fmt_opt(a.mean_paint_fill)
            );
        }
        let _ = write!(s, "\n{}", self.reliability.to_table());
        for n in &self.notes {
            let _ = writeln!(s, "note: {n}");
        }
        s
    }

    /// Pretty JSON of the whole report (for `--format json`).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"))
    }

    /// One message per named class whose F1 is below `min`. A class with neither truth nor
    /// prediction has no F1 and does not fail; a name that is no scored class does.
    pub fn min_f1_failures(&self, classes: &[&str], min: f64) -> Vec<String> {
        let mut out = Vec::new();
        for name in classes {
            match self.classes.iter().find(|c| c.class == *name) {
                None => out.push(format!("{name}: not a scored class")),
                Some(c) => {
                    if let Some(f1) = c.f1
                        && f1 < min
                    {
                        out.push(format!("{name}: F1 {f1:.3} < {min:.3} (TP {}, FP {}, FN {})", c.tp, c.fp, c.fn_));
                    }
                }
            }
        }
        out
    }

    /// Messages for lane-line figures outside the given bounds (coverage ≥, RMSE ≤, style ≥).
    pub fn lane_failures(&self, min_coverage: f64, max_rmse_m: f64, min_style_accuracy: f64) -> Vec<String> {
        let l = &self.lanes;
        let mut out = Vec::new();
        if l.truth_length_m <= 0.0 {
            return out;
        }
        let cov = l.coverage.unwrap_or(0.0);
        if cov < min_coverage {
            out.push(format!("lane_line: coverage {cov:.3} < {min_coverage:.3}"));
        }
        match l.lateral_rmse_m {
            Some(r) if r > max_rmse_m => out.push(format!("lane_line: lateral RMSE {r:.3} m > {max_rmse_m:.3} m")),
            None => out.push("lane_line: no lateral RMSE (nothing covered)".into()),
            _ => {}
        }
        let st = l.style_accuracy.unwrap_or(0.0);
        if st < min_style_accuracy {
            out.push(format!("lane_line: style accuracy {st:.3} < {min_style_accuracy:.3}"));
        }
        out
    }
}

/// Ground-filter accuracy against per-point truth (Sithole & Vosselman's measures).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GroundErrors {
    pub points: usize,
    pub truth_ground: usize,
    pub truth_nonground: usize,
    /// Ground points classified as non-ground.
    pub ground_as_nonground: usize,
    /// Non-ground points classified as ground.
    pub nonground_as_ground: usize,
    /// Type I error: ground rejected, as a fraction of the truth ground points.
    pub type1: f64,
    /// Type II error: non-ground accepted, as a fraction of the truth non-ground points.
    pub type2: f64,
    /// Total error: all misclassified points over all points.
    pub total: f64,
    /// Cohen's kappa of the two labellings.
    pub kappa: f64,
}

/// Type I / II / total error of `pred_ground` against `truth_ground` (one flag per point, same
/// order). The slices must have equal length: a mismatch is a caller bug and panics.
pub fn ground_errors(truth_ground: &[bool], pred_ground: &[bool]) -> GroundErrors {
    assert_eq!(truth_ground.len(), pred_ground.len(), "ground_errors: truth and prediction differ in length");
    let (mut a, mut b, mut c, mut d) = (0usize, 0usize, 0usize, 0usize);
    for (&t, &p) in truth_ground.iter().zip(pred_ground) {
        match (t, p) {
            (true, true) => a += 1,
            (true, false) => b += 1,
            (false, true) => c += 1,
            (false, false) => d += 1,
        }
    }
    let n = (a + b + c + d) as f64;
    let frac = |x: usize, y: usize| if y > 0 { x as f64 / y as f64 } else { 0.0 };
    let (total, kappa) = if n > 0.0 {
        let po = (a + d) as f64 / n;
        let pe = ((a + b) as f64 * (a + c) as f64 + (c + d) as f64 * (b + d) as f64) / (n * n);
        (frac(b + c, a + b + c + d), if pe < 1.0 { (po - pe) / (1.0 - pe) } else { 1.0 })
    } else {
        (0.0, 1.0)
    };
    GroundErrors {
        points: a + b + c + d,
        truth_ground: a + b,
        truth_nonground: c + d,
        ground_as_nonground: b,
        nonground_as_ground: c,
        type1: frac(b, a + b),
        type2: frac(c, c + d),
        total,
        kappa,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ground_errors_by_hand() {
        // 4 ground (1 rejected), 6 non-ground (2 accepted).
        let t = [true, true, true, true, false, false, false, false, false, false];
        let p = [true, true, true, false, true, true, false, false, false, false];
        let g = ground_errors(&t, &p);
        assert_eq!((g.ground_as_nonground, g.nonground_as_ground), (1, 2));
        assert!((g.type1 - 0.25).abs() < 1e-12);
        assert!((g.type2 - 2.0 / 6.0).abs() < 1e-12);
        assert!((g.total - 0.3).abs() < 1e-12);
        // po = 0.7, pe = (4·5 + 6·5)/100 = 0.5 → kappa 0.4
        assert!((g.kappa - 0.4).abs() < 1e-12);
    }

    #[test]
    fn mark_types_map() {
        assert_eq!(map_mark_type("SOLID_WHITE"), Some(("solid", Some("white"))));
        assert_eq!(map_mark_type("DASHED_YELLOW"), Some(("dashed", Some("yellow"))));
        assert_eq!(map_mark_type("DOUBLE_SOLID_YELLOW"), Some(("double", Some("yellow"))));
        assert_eq!(map_mark_type("DASH_SOLID_WHITE"), Some(("double", Some("white"))));
        assert_eq!(map_mark_type("WEIRD"), None);
    }
}
