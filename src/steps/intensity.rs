//! `intensity`: separates paint from asphalt with Otsu's threshold (Otsu 1979; seed 000 eq. 3)
//! on the ground points' intensity histogram. Because intensity falls with range and incidence,
//! the default first divides each point's intensity by the median intensity of its range band
//! (lateral distance from the trajectory), so one threshold holds across the whole swath; the
//! threshold, the between-class variance and every band's background level are reported.
//!
//! Sparse automotive sweeps break both assumptions: a point's range is not its lateral offset,
//! and weak, worn paint leaves the histogram unimodal, where Otsu splits the asphalt mode in
//! half. Two options cover that case: `background_radius` measures each point against the
//! median of its neighbours instead of its band, and `min_separability` detects a histogram
//! Otsu cannot split (effectiveness η = σ_B²/σ_T², Otsu 1979 §3) and then keeps only the
//! robust high tail (median + `tail_mads` · MAD of ln(ratio)).
use super::{OptKind, OptValue, OptionSpec, Options, Step, StepInfo, StepInput, StepReport};
use crate::error::Result;
use crate::model::cloud::class;
use crate::model::{PointCloud, TrackIndex};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub struct Intensity;

static OPTIONS: &[OptionSpec] = &[
    OptionSpec {
        name: "band_width",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(1.0),
        min: 0.0,
        max: 1000.0,
        doc: "Width of the range bands (lateral distance from the trajectory) normalised separately; 0 = one band.",
    },
    OptionSpec {
        name: "normalize",
        kind: OptKind::Bool,
        unit: "",
        default: OptValue::Bool(true),
        min: 0.0,
        max: 1.0,
        doc: "Divide intensity by its band's median before thresholding (false: Otsu on raw intensity per band).",
    },
    OptionSpec {
        name: "min_ratio",
        kind: OptKind::Float,
        unit: "",
        default: OptValue::Float(1.4),
        min: 1.0,
        max: 100.0,
        doc: "Floor on the threshold as a multiple of the band background, so a swath without paint does not split asphalt texture.",
    },
    OptionSpec {
        name: "bins",
        kind: OptKind::Int,
        unit: "",
        default: OptValue::Int(512),
        min: 16.0,
        max: 65536.0,
        doc: "Histogram bins.",
    },
    OptionSpec {
        name: "background_radius",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.0),
        min: 0.0,
        max: 50.0,
        doc: "Background of each point = median intensity of the ground points within this plan radius (local contrast, for sparse sweeps whose range is not the lateral offset); 0 = the range band's median.",
    },
    OptionSpec {
        name: "speckle_radius",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.075),
        min: 0.0,
        max: 1.0,
        doc: "Each point is judged by the median of the analysed value (ln ratio when normalised) over the ground points within this plan radius, itself included: single returns scatter several-fold around their surface's reflectance (speckle), so point by point a tenth of the asphalt reads as paint; a median over a disc narrower than the narrowest line (10 cm lines, radius 7.5 cm: most of the disc lies on the line) keeps the paint and removes the speckle. A point is paint when both its own value and its median pass the threshold (the gap of a double line stays dark); a disc with fewer than 5 points (sparse data) leaves the point's own value. 0 = point by point.",
    },
    OptionSpec {
        name: "min_separability",
        kind: OptKind::Float,
        unit: "",
        default: OptValue::Float(0.0),
        min: 0.0,
        max: 1.0,
        doc: "Otsu effectiveness η = σ_B²/σ_T² below which the histogram counts as unimodal (no paint mode) and the robust high-tail threshold replaces Otsu's; 0 = always Otsu.",
    },
    OptionSpec {
        name: "max_raise",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.1),
        min: 0.0,
        max: 10.0,
        doc: "Paint lies on the road: a bright ground point more than this above the local road surface (the median over the 3 x 3 surrounding 0.5 m cells of each cell's lower-quartile ground height) is no paint — a parked car's sill or a kerb top that the ground filter kept; 0 = no check.",
    },
    OptionSpec {
        name: "worn_paint",
        kind: OptKind::Bool,
        unit: "",
        default: OptValue::Bool(true),
        min: 0.0,
        max: 1.0,
        doc: "Recover worn paint as whole regions: at levels stepping down from the applied threshold to `worn_ratio`, the points above the level join into connected regions (with the paint they touch), and a region that is mostly below the paint threshold is paint as a whole when it is shaped like a marking: a bar at most `worn_max_width` wide and `worn_max_length` long, 2.5 times as long as wide, filling its box. Point by point these returns are indistinguishable from bright asphalt; as a region they are not. false = the threshold alone.",
    },
    OptionSpec {
        name: "worn_ratio",
        kind: OptKind::Float,
        unit: "",
        default: OptValue::Float(0.0),
        min: 0.0,
        max: 100.0,
        doc: "Lowest level of the worn-paint regions as a ratio to the background (levels step down by 7 % from the applied threshold to it); 0 = `min_ratio`, the floor below which asphalt texture is not split.",
    },
    OptionSpec {
        name: "worn_max_width",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.8),
        min: 0.0,
        max: 10.0,
        doc: "Widest worn region taken as paint (its uniform-width estimate, sqrt(12) x the spread across it): the widest bars of the standards (crossing stripes, stop lines: 0.4-0.6 m) with room for bleed.",
    },
    OptionSpec {
        name: "worn_max_length",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(10.0),
        min: 0.0,
        max: 1000.0,
        doc: "Longest worn region taken as paint: wear is patchy, so worn paint comes back piece by piece (a dash, a stripe, a bar, up to the 8 m crossing bars); a long uniform strip in the weak band is surface material (a concrete gutter, a kerb's foot), not worn paint.",
    },
    OptionSpec {
        name: "tail_mads",
        kind: OptKind::Float,
        unit: "",
        default: OptValue::Float(3.0),
        min: 0.0,
        max: 100.0,
        doc: "High-tail threshold used on a unimodal histogram: median + this many MADs (scaled to σ, ×1.4826) of the analysed value (ln ratio when normalised).",
    },
];

static INFO: StepInfo = StepInfo {
    name: "intensity",
    summary: "Otsu threshold on ground intensity (per range band) keeps the high-reflectance paint points",
    reference: "Otsu 1979; seed 000 §2.2.1 eq. 3",
    options: OPTIONS,
};

/// One range band's statistics.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Band {
    pub from_m: f64,
    pub to_m: f64,
    pub points: usize,
    /// Median intensity of the band (the asphalt background, since paint is a small share).
    pub background: f64,
    /// The raw-intensity threshold this band uses.
    pub threshold: f64,
    /// Paint reference of the band: the brightest median intensity of paint points (above the
    /// threshold) in this band and its neighbours; bands with little paint borrow the nearest.
    #[serde(default)]
    pub paint: f64,
}

/// Result of the intensity analysis.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct IntensityModel {
    /// Otsu threshold (ratio to the band background when normalised, raw intensity otherwise).
    pub otsu_threshold: f64,
    /// Between-class variance at the threshold (σ_B²; of ln(ratio) when normalised).
    pub between_class_variance: f64,
    /// Threshold actually applied (after the `min_ratio` floor), same units.
    pub applied_threshold: f64,
    /// Otsu's effectiveness η = σ_B²/σ_T² of the histogram (1 = two spikes, ~0.64 for a single
    /// Gaussian mode split at its mean); 0 when it could not be computed.
    #[serde(default)]
    pub separability: f64,
    /// Which threshold was applied: `otsu`, or `tail` when η fell below `min_separability`.
    #[serde(default = "otsu_method")]
    pub method: String,
    /// `background_radius` of the run (0: per-band background).
    #[serde(default)]
    pub background_radius: f64,
    pub normalized: bool,
    pub band_width: f64,
    pub bands: Vec<Band>,
    /// Bright points dropped because they stand more than `max_raise` above the road surface.
    #[serde(default)]
    pub raised_points: usize,
    /// Lowest level of the worn-paint regions (same units as `applied_threshold`); NaN when
    /// the worn-paint pass did not run.
    #[serde(default = "nan")]
    pub worn_threshold: f64,
    /// Worn regions taken as paint, and the weak points they added.
    #[serde(default)]
    pub worn_regions: usize,
    #[serde(default)]
    pub worn_points: usize,
}

fn nan() -> f64 {
    f64::NAN
}

fn otsu_method() -> String {
    "otsu".into()
}

impl IntensityModel {
    fn band_index(&self, abs_offset: f64) -> usize {
        if self.band_width <= 0.0 {
            0
        } else {
            ((abs_offset / self.band_width) as usize).min(self.bands.len().saturating_sub(1))
        }
    }
    /// Background (asphalt) intensity at a lateral distance.
    pub fn background_at(&self, abs_offset: f64) -> f64 {
        self.bands.get(self.band_index(abs_offset)).map(|b| b.background).unwrap_or(f64::NAN)
    }
    /// Median paint intensity at a lateral distance (NaN when the survey shows too little paint).
    pub fn paint_at(&self, abs_offset: f64) -> f64 {
        self.bands.get(self.band_index(abs_offset)).map(|b| b.paint).unwrap_or(f64::NAN)
    }
    /// Raw threshold at a lateral distance.
    pub fn threshold_at(&self, abs_offset: f64) -> f64 {
        self.bands.get(self.band_index(abs_offset)).map(|b| b.threshold).unwrap_or(f64::INFINITY)
    }
}

/// Otsu's method on a histogram: the bin index `t` maximising σ_B²(t) = ω0 ω1 (μ0 − μ1)², where
/// class 0 holds bins `..=t`. Returns `(t, σ_B²)` in bin units; `None` for fewer than two
/// non-empty bins.
pub fn otsu(hist: &[u64]) -> Option<(usize, f64)> {
    let total: u64 = hist.iter().sum();
    if hist.iter().filter(|c| **c > 0).count() < 2 {
        return None;
    }
    let sum_all: f64 = hist.iter().enumerate().map(|(i, c)| i as f64 * *c as f64).sum();
    let (mut w0, mut sum0) = (0f64, 0f64);
    // Every threshold inside an empty gap between the modes gives the same variance: take the
    // middle of that plateau rather than its first bin, so the split sits between the classes.
    let mut vars = vec![f64::NEG_INFINITY; hist.len()];
    for (t, &c) in hist.iter().enumerate() {
        w0 += c as f64;
        sum0 += t as f64 * c as f64;
        let w1 = total as f64 - w0;
        if w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let (mu0, mu1) = (sum0 / w0, (sum_all - sum0) / w1);
        vars[t] = (w0 / total as f64) * (w1 / total as f64) * (mu0 - mu1).powi(2);
    }
    let best = vars.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let first = vars.iter().position(|v| *v >= best * (1.0 - 1e-12))?;
    let last = first + vars[first..].iter().take_while(|v| **v >= best * (1.0 - 1e-12)).count() - 1;
    Some(((first + last) / 2, best))
}

/// Otsu's effectiveness measure η = σ_B²/σ_T² (Otsu 1979 eq. 12) of a histogram, from the
/// between-class variance `between` (bin units) at the chosen threshold. Near 1 for two
/// well-separated modes; a single Gaussian mode gives 2/π ≈ 0.64. 0 for a degenerate histogram.
pub fn separability(hist: &[u64], between: f64) -> f64 {
    let n: f64 = hist.iter().sum::<u64>() as f64;
    if n == 0.0 {
        return 0.0;
    }
    let mean = hist.iter().enumerate().map(|(i, c)| i as f64 * *c as f64).sum::<f64>() / n;
    let total = hist.iter().enumerate().map(|(i, c)| (i as f64 - mean).powi(2) * *c as f64).sum::<f64>() / n;
    if total > 0.0 { (between / total).clamp(0.0, 1.0) } else { 0.0 }
}

/// The robust high-tail threshold: median + `mads` · 1.4826 · MAD of `values` (NaN-free).
pub fn robust_tail(values: &[f64], mads: f64) -> f64 {
    if values.is_empty() {
        return f64::INFINITY;
    }
    let mut v = values.to_vec();
    let mid = v.len() / 2;
    let med = *v.select_nth_unstable_by(mid, f64::total_cmp).1;
    let mut dev: Vec<f64> = v.iter().map(|x| (x - med).abs()).collect();
    let mad = *dev.select_nth_unstable_by(mid, f64::total_cmp).1;
    med + mads * 1.4826 * mad
}

/// `judge(point, neighbours, scratch)` for every point that `member` accepts, given the
/// accepted points within `radius` (plan distance) of it, the point itself included; NaN for
/// the others. In parallel, in point order. `scratch` is an empty buffer the judge may fill
/// (one per worker, reused from point to point: no allocation per point).
fn over_plan_neighbours(
    cloud: &PointCloud,
    member: impl Fn(usize) -> bool,
    radius: f64,
    judge: impl Fn(usize, &[u32], &mut Vec<f64>) -> f64 + Sync,
) -> Vec<f64> {
    let members: Vec<u32> = (0..cloud.len() as u32).filter(|i| member(*i as usize)).collect();
    let flat: Vec<[f32; 3]> = members
        .iter()
        .map(|i| {
            let p = cloud.xyz[*i as usize];
            [p[0], p[1], 0.0]
        })
        .collect();
    let grid = super::grid::Grid2::new(&flat, radius as f32);
    let judged: Vec<f64> = (0..flat.len())
        .into_par_iter()
        .map_init(
            || (Vec::new(), Vec::new()),
            |(near, scratch): &mut (Vec<u32>, Vec<f64>), k| {
                near.clear();
                scratch.clear();
                grid.for_each_within(&flat, flat[k], radius as f32, |j, _| near.push(members[j as usize]));
                judge(members[k] as usize, near, scratch)
            },
        )
        .collect();
    let mut out = vec![f64::NAN; cloud.len()];
    for (k, i) in members.iter().enumerate() {
        out[*i as usize] = judged[k];
    }
    out
}

/// Median intensity of the ground points within `radius` (plan distance) of every point (NaN
/// for non-ground points and for ground points with fewer than 8 neighbours, which then fall
/// back to their band). The point itself counts, so a lone bright point is not its own
/// background only when it has company.
fn local_background(cloud: &PointCloud, radius: f64) -> Vec<f64> {
    over_plan_neighbours(
        cloud,
        |i| is_ground(cloud.classification[i]),
        radius,
        |_, near, values| {
            if near.len() < 8 {
                return f64::NAN;
            }
            // As f64 (exact for u16, same order): the median is the same value.
            values.extend(near.iter().map(|j| cloud.intensity[*j as usize] as f64));
            let mid = values.len() / 2;
            values.select_nth_unstable_by(mid, f64::total_cmp).1.max(1.0)
        },
    )
}

/// Fewest points (itself included) in a speckle disc for its median to replace a point's value.
const MIN_SPECKLE_NEIGHBOURS: usize = 5;

/// Median of `values` (NaN: not analysed) over the analysed points within `radius` (plan
/// distance) of every analysed point, the point itself included; NaN stays NaN.
fn speckle_median(cloud: &PointCloud, values: &[f64], radius: f64) -> Vec<f64> {
    over_plan_neighbours(
        cloud,
        |i| !values[i].is_nan(),
        radius,
        |i, near, around| {
            // Too few neighbours for a median to say anything (sparse data): the point alone.
            if near.len() < MIN_SPECKLE_NEIGHBOURS {
                return values[i];
            }
            around.extend(near.iter().map(|j| values[*j as usize]));
            let mid = around.len() / 2;
            *around.select_nth_unstable_by(mid, f64::total_cmp).1
        },
    )
}

fn median(values: &mut [u16]) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mid = values.len() / 2;
    *values.select_nth_unstable(mid).1 as f64
}

/// Whether a point takes part in the analysis: bare ground or road surface.
fn is_ground(c: u8) -> bool {
    c == class::GROUND || c == class::ROAD_SURFACE
}

/// Lateral distance of every point from the trajectory (0 without one).
pub fn abs_offsets(cloud: &PointCloud, track: Option<&TrackIndex>) -> Vec<f64> {
    let mut v = signed_offsets(cloud, track);
    v.iter_mut().for_each(|d| *d = d.abs());
    v
}

/// Signed lateral offset of every point (left positive; 0 without a trajectory).
pub fn signed_offsets(cloud: &PointCloud, track: Option<&TrackIndex>) -> Vec<f64> {
    match track {
        None => vec![0.0; cloud.len()],
        Some(t) => {
            let (o, to) = (cloud.origin, t.origin());
            cloud
                .xyz
                .par_iter()
                .map(|p| t.project_local([p[0] as f64 + o[0] - to[0], p[1] as f64 + o[1] - to[1]]).offset)
                .collect()
        }
    }
}

/// Analyses the ground points' intensity and returns the model and the paint mask.
pub fn analyse(cloud: &PointCloud, track: Option<&TrackIndex>, options: &Options) -> (IntensityModel, Vec<bool>) {
    analyse_with_offsets(cloud, track.map(|t| signed_offsets(cloud, Some(t))), options)
}

/// [`analyse`] given the points' signed offsets from the trajectory (`None`: no trajectory),
/// e.g. from a projection computed once for a whole chain of stages.
pub fn analyse_with_offsets(
    cloud: &PointCloud,
    signed: Option<Vec<f64>>,
    options: &Options,
) -> (IntensityModel, Vec<bool>) {
    let band_width = if signed.is_some() { options.f64("band_width") } else { 0.0 };
    let normalized = options.bool("normalize");
    let min_ratio = options.f64("min_ratio");
    let bins = options.usize("bins");
    let background_radius = options.f64("background_radius");
    let min_separability = options.f64("min_separability");
    let tail_mads = options.f64("tail_mads");
    let max_raise = options.f64("max_raise");
    let speckle_radius = options.f64("speckle_radius");
    let signed = signed.unwrap_or_else(|| vec![0.0; cloud.len()]);
    let offsets: Vec<f64> = signed.iter().map(|d| d.abs()).collect();
    let band_of = |off: f64| {
        if band_width > 0.0 { (off / band_width) as usize } else { 0 }
    };
    let n_bands = offsets
        .iter()
        .zip(&cloud.classification)
        .filter(|(_, c)| is_ground(**c))
        .map(|(o, _)| band_of(*o) + 1)
        .max()
        .unwrap_or(1);
    let mut per_band: Vec<Vec<u16>> = vec![Vec::new(); n_bands];
    for ((o, c), v) in offsets.iter().zip(&cloud.classification).zip(&cloud.intensity) {
        if is_ground(*c) {
            per_band[band_of(*o)].push(*v);
        }
    }
    let mut bands: Vec<Band> = per_band
        .iter_mut()
        .enumerate()
        .map(|(b, vals)| Band {
            from_m: b as f64 * band_width,
            to_m: if band_width > 0.0 { (b + 1) as f64 * band_width } else { f64::MAX },
            points: vals.len(),
            background: median(vals).max(1.0),
            threshold: f64::MAX,
            paint: f64::NAN,
        })
        .collect();
    // Sparse bands (far range) borrow the background of the nearest well-populated band.
    for b in 0..bands.len() {
        if bands[b].points < 50 {
            let donor = (0..bands.len()).filter(|d| bands[*d].points >= 50).min_by_key(|d| d.abs_diff(b));
            if let Some(d) = donor {
                bands[b].background = bands[d].background;
            }
        }
    }
    // The asphalt background per band and side of the path: the two sides can see different
    // surfaces at the same range (a grass verge on one, the other carriageway seen over a
    // median barrier on the other), and one side's background would make the other's verge
    // look like paint. A side with too few points in a band uses the band's.
    let mut per_side: Vec<Vec<u16>> = vec![Vec::new(); 2 * n_bands];
    for (((o, d), c), v) in offsets.iter().zip(&signed).zip(&cloud.classification).zip(&cloud.intensity) {
        if is_ground(*c) {
            per_side[2 * band_of(*o) + usize::from(*d < 0.0)].push(*v);
        }
    }
    let side_background: Vec<f64> = per_side
        .iter_mut()
        .enumerate()
        .map(|(k, vals)| if vals.len() >= 50 { median(vals).max(1.0) } else { bands[k / 2].background })
        .collect();
    let band_side = |i: usize| 2 * band_of(offsets[i]) + usize::from(signed[i] < 0.0);
    // Histogram of the analysed quantity.
    // Normalised ratios are multiplicative (paint reflects several times the asphalt), so the
    // histogram is taken over ln(ratio): asphalt, yellow and white paint then form comparably
    // wide modes and the split falls between asphalt and all paint, not between the two paints.
    let (lo_v, hi_v) = if normalized {
        (0.05f64.ln(), 50f64.ln())
    } else {
        (0.0, cloud.intensity.iter().copied().max().unwrap_or(1) as f64 + 1.0)
    };
    // Background of each point: its neighbourhood's median (local contrast) or its band's.
    let local = (background_radius > 0.0).then(|| local_background(cloud, background_radius));
    let background_of = |i: usize| -> f64 {
        match &local {
            Some(l) if l[i].is_finite() => l[i],
            _ => side_background[band_side(i)],
        }
    };
    let value = |i: usize| -> f64 {
        let v = cloud.intensity[i] as f64;
        if normalized { (v.max(1.0) / background_of(i)).ln() } else { v }
    };
    // The analysed value of every ground point (NaN elsewhere), then its speckle median.
    let raw: Vec<f64> = (0..cloud.len())
        .into_par_iter()
        .map(|i| if is_ground(cloud.classification[i]) { value(i) } else { f64::NAN })
        .collect();
    let smoothed = (speckle_radius > 0.0).then(|| speckle_median(cloud, &raw, speckle_radius));
    let judged = smoothed.as_deref().unwrap_or(&raw);
    let ground_values: Vec<f64> = judged.iter().copied().filter(|v| !v.is_nan()).collect();
    let mut hist = vec![0u64; bins];
    for v in &ground_values {
        let b = (((v - lo_v) / (hi_v - lo_v)).clamp(0.0, 1.0) * bins as f64) as usize;
        hist[b.min(bins - 1)] += 1;
    }
    let bin_width = (hi_v - lo_v) / bins as f64;
    let (t_bin, var) = otsu(&hist).unwrap_or((bins - 1, 0.0));
    // Class 0 holds bins ..= t, so the threshold value is the upper edge of bin t.
    let edge = lo_v + (t_bin + 1) as f64 * bin_width;
    let otsu_threshold = if normalized { edge.exp() } else { edge };
    // σ_B² in the histogram's units (ln-ratio² when normalised).
    let between = var * bin_width * bin_width;
    let separability = separability(&hist, var);
    // A unimodal histogram (weak paint contrast) has no valley for Otsu to find: it would
    // split the asphalt mode itself. Keep only its robust high tail instead.
    let tail = separability < min_separability;
    let chosen = if tail {
        let t = robust_tail(&ground_values, tail_mads);
        if normalized { t.exp() } else { t }
    } else {
        otsu_threshold
    };
    let applied = if normalized { chosen.max(min_ratio) } else { chosen };
    for b in &mut bands {
        b.threshold = if normalized { applied * b.background } else { applied.max(min_ratio * b.background) };
    }
    let mut mask: Vec<bool> = (0..cloud.len())
        .into_par_iter()
        .map(|i| {
            // Paint both by itself and by its neighbourhood: the median removes lone bright
            // returns on asphalt, the point's own value keeps the dark gap between the two
            // lines of a double line (whose neighbourhood median is paint).
            let v = judged[i].min(raw[i]);
            if v.is_nan() {
                return false;
            }
            if normalized {
                v > applied.ln()
            } else {
                // Raw intensity: the threshold, floored at min_ratio times the background.
                let background = match &local {
                    Some(l) if l[i].is_finite() => l[i],
                    _ => side_background[band_side(i)],
                };
                v > applied.max(min_ratio * background)
            }
        })
        .collect();
    // Worn paint: regions of weak points shaped like a marking (see the `worn_paint` option),
    // sought at levels from just below the applied threshold down to the floor, so a worn mark
    // is taken at the highest level where it stands apart as a bar (at lower levels it may join
    // asphalt grains around it) — a component tree, as MSER takes stable regions of an image.
    let worn_floor = {
        let r = options.f64("worn_ratio");
        if r > 0.0 { r } else { min_ratio }
    };
    let worn_on = normalized && options.bool("worn_paint") && worn_floor < applied;
    let (mut worn_regions, mut worn_points) = (0usize, 0usize);
    if worn_on {
        let value_of = |i: usize| judged[i].min(raw[i]);
        let shape = WornShape { max_width: options.f64("worn_max_width"), max_length: options.f64("worn_max_length") };
        let veto = long_weak_strips(cloud, value_of, worn_floor.ln(), &mask, shape.max_length);
        let mut level = applied * WORN_LEVEL_STEP;
        loop {
            let low = level.max(worn_floor);
            let (r, p) = accept_worn_regions(cloud, value_of, low.ln(), &veto, &mut mask, &shape);
            worn_regions += r;
            worn_points += p;
            if low <= worn_floor {
                break;
            }
            level *= WORN_LEVEL_STEP;
        }
    }
    let worn_low = worn_on.then(|| worn_floor.ln());
    let raised_points = if max_raise > 0.0 { drop_raised(cloud, &mut mask, max_raise) } else { 0 };
    // Paint level per band and side, for telling paints apart (white vs yellow) whatever the
    // range. The reference of a band is the brightest median among its side's and the other
    // side's neighbouring bands: one side may hold only a yellow centre line while white lines
    // lie at the same range on the other side.
    let nb = bands.len();
    let mut paint_vals: Vec<Vec<u16>> = vec![Vec::new(); 2 * nb];
    for (i, m) in mask.iter().enumerate() {
        if *m {
            let side = usize::from(signed[i] < 0.0);
            paint_vals[2 * band_of(offsets[i]).min(nb - 1) + side].push(cloud.intensity[i]);
        }
    }
    let medians: Vec<f64> = paint_vals.iter_mut().map(|v| if v.len() >= 30 { median(v) } else { f64::NAN }).collect();
    for b in 0..nb {
        let (lo, hi) = (b.saturating_sub(1), (b + 1).min(nb - 1));
        bands[b].paint = (2 * lo..2 * hi + 2).map(|k| medians[k]).filter(|m| m.is_finite()).fold(f64::NAN, f64::max);
    }
    let counts: Vec<bool> = bands.iter().map(|b| b.paint.is_finite()).collect();
    for b in 0..nb {
        if !counts[b]
            && let Some(d) = (0..nb).filter(|d| counts[*d]).min_by_key(|d| d.abs_diff(b))
        {
            bands[b].paint = bands[d].paint;
        }
    }
    let model = IntensityModel {
        otsu_threshold,
        between_class_variance: between,
        applied_threshold: applied,
        separability,
        method: if tail { "tail" } else { "otsu" }.into(),
        background_radius,
        normalized,
        band_width,
        bands,
        raised_points,
        worn_threshold: worn_low.map_or(f64::NAN, f64::exp),
        worn_regions,
        worn_points,
    };
    (model, mask)
}

/// Plan cell of the road-surface reference (m): small enough that a 10 % grade rises 2.5 cm
/// from a cell's centre to its edge.
const SURFACE_CELL: f64 = 0.5;
/// The cell's reference height is this quantile of its ground points' heights: a cell half
/// covered by a car's sill still gives the road, and one stray low echo does not pull it down.
const SURFACE_QUANTILE: f64 = 0.25;
/// More cells than this (a whole survey in one step) coarsen the reference grid.
const SURFACE_MAX_CELLS: f64 = 16.0e6;

/// Clears `mask` for the points that stand more than `max_raise` above the local road surface
/// and returns how many. The surface at a point is the median, over the 3 × 3 cells around it,
/// of each cell's lower-quartile ground height: robust to a few cells that only a car's sill
/// covers. A point with no ground around it keeps its mark. Only cells near marked points are
/// measured.
fn drop_raised(cloud: &PointCloud, mask: &mut [bool], max_raise: f64) -> usize {
    let marked: Vec<usize> = (0..mask.len()).filter(|i| mask[*i]).collect();
    if marked.is_empty() {
        return 0;
    }
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for &i in &marked {
        let p = cloud.xyz[i];
        x0 = x0.min(p[0] as f64);
        y0 = y0.min(p[1] as f64);
        x1 = x1.max(p[0] as f64);
        y1 = y1.max(p[1] as f64);
    }
    let area = (x1 - x0 + 3.0 * SURFACE_CELL) * (y1 - y0 + 3.0 * SURFACE_CELL);
    let cell = SURFACE_CELL.max((area / SURFACE_MAX_CELLS).sqrt());
    let (x0, y0) = (x0 - 1.5 * cell, y0 - 1.5 * cell);
    let nx = ((x1 - x0) / cell) as usize + 2;
    let ny = ((y1 - y0) / cell) as usize + 2;
    let cell_of = |p: [f32; 3]| -> Option<usize> {
        let (cx, cy) = ((p[0] as f64 - x0) / cell, (p[1] as f64 - y0) / cell);
        (cx >= 0.0 && cy >= 0.0 && (cx as usize) < nx && (cy as usize) < ny).then(|| cy as usize * nx + cx as usize)
    };
    // The cells whose reference a marked point reads: its own and the eight around it.
    let mut wanted = vec![false; nx * ny];
    for &i in &marked {
        let c = cell_of(cloud.xyz[i]).expect("marked points lie inside their own bounds");
        let (cx, cy) = (c % nx, c / nx);
        for y in cy.saturating_sub(1)..=(cy + 1).min(ny - 1) {
            for x in cx.saturating_sub(1)..=(cx + 1).min(nx - 1) {
                wanted[y * nx + x] = true;
            }
        }
    }
    let mut heights: Vec<(u32, f32)> = (0..cloud.len())
        .into_par_iter()
        .filter(|i| is_ground(cloud.classification[*i]))
        .filter_map(|i| {
            let p = cloud.xyz[i];
            cell_of(p).filter(|c| wanted[*c]).map(|c| (c as u32, p[2]))
        })
        .collect();
    heights.par_sort_unstable_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let mut reference = vec![f32::NAN; nx * ny];
    for run in heights.chunk_by(|a, b| a.0 == b.0) {
        let k = ((run.len() - 1) as f64 * SURFACE_QUANTILE).round() as usize;
        reference[run[0].0 as usize] = run[k].1;
    }
    let raised: Vec<usize> = marked
        .par_iter()
        .copied()
        .filter(|&i| {
            let p = cloud.xyz[i];
            let c = cell_of(p).expect("marked points lie inside their own bounds");
            let (cx, cy) = (c % nx, c / nx);
            let mut around: Vec<f32> = Vec::with_capacity(9);
            for y in cy.saturating_sub(1)..=(cy + 1).min(ny - 1) {
                for x in cx.saturating_sub(1)..=(cx + 1).min(nx - 1) {
                    let r = reference[y * nx + x];
                    if r.is_finite() {
                        around.push(r);
                    }
                }
            }
            if around.is_empty() {
                return false;
            }
            let mid = around.len() / 2;
            let surface = *around.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1;
            (p[2] - surface) as f64 > max_raise
        })
        .collect();
    for &i in &raised {
        mask[i] = false;
    }
    raised.len()
}

/// Shape limits of a worn region taken as paint (options `worn_max_width`, `worn_max_length`).
struct WornShape {
    max_width: f64,
    max_length: f64,
}

/// Plan distance within which weak and paint points join one region (m): less than the
/// narrowest gap between two markings (a double line's 10 cm), so lines stay apart, and more
/// than the point spacing on a worn line (a few cm at mobile-mapping density).
const WORN_LINK: f32 = 0.08;
/// Ratio between successive worn-paint levels: fine enough that a worn mark is seen at a level
/// near its own reflectance, coarse enough that a few passes cover applied threshold to floor.
const WORN_LEVEL_STEP: f64 = 0.93;
/// A region with at least this share of points above the applied threshold is healthy paint
/// and its halo of weak points (returns bled over its edges) is left out: only regions that are
/// mostly weak are worn paint, and they are taken whole.
const WORN_STRONG_MAX: f64 = 0.5;
/// Fewest points of a worn region: a shape needs a few dozen returns to be measured.
const WORN_MIN_POINTS: usize = 20;
/// Shortest worn region (m): half a guiding dash (1 m) — below it a speckle patch and a worn
/// fragment look alike.
const WORN_MIN_LENGTH: f64 = 0.5;
/// Narrowest worn region (m): below half the narrowest line (10 cm) the points are one row of
/// returns (a scan line across bright asphalt), not a painted width.
const WORN_MIN_WIDTH: f64 = 0.05;
/// A marking is a bar: length at least this multiple of its width (arrows and glyphs, which
/// are not, come back through their strong parts only).
const WORN_MIN_ASPECT: f64 = 2.5;
/// Share of its box's cells a worn region must cover (cells sized to hold four of its points
/// on average): a bar fills its box; a meandering chain of bright asphalt grains does not.
const WORN_MIN_FILL: f64 = 0.6;

/// The connected regions (plan distance `WORN_LINK`) of the points `member` accepts: the
/// points' plan coordinates, their cloud indices, and each region as indices into both, in a
/// deterministic order (regions by their first point).
fn plan_regions(cloud: &PointCloud, member: impl Fn(usize) -> bool + Sync) -> (Vec<[f32; 3]>, Vec<u32>, Vec<Vec<u32>>) {
    let points: Vec<u32> = (0..cloud.len() as u32).into_par_iter().filter(|&i| member(i as usize)).collect();
    let flat: Vec<[f32; 3]> = points
        .iter()
        .map(|&i| {
            let p = cloud.xyz[i as usize];
            [p[0], p[1], 0.0]
        })
        .collect();
    let grid = super::grid::Grid2::new(&flat, WORN_LINK);
    // Neighbour lists in parallel, then a sequential union-find in index order (deterministic).
    let links: Vec<Vec<u32>> = (0..flat.len())
        .into_par_iter()
        .map(|k| {
            let mut near = Vec::new();
            grid.for_each_within(&flat, flat[k], WORN_LINK, |j, _| {
                if (j as usize) > k {
                    near.push(j);
                }
            });
            near
        })
        .collect();
    let mut parent: Vec<u32> = (0..flat.len() as u32).collect();
    fn root(parent: &mut [u32], mut a: u32) -> u32 {
        while parent[a as usize] != a {
            parent[a as usize] = parent[parent[a as usize] as usize];
            a = parent[a as usize];
        }
        a
    }
    for (k, near) in links.iter().enumerate() {
        for &j in near {
            let (a, b) = (root(&mut parent, k as u32), root(&mut parent, j));
            if a != b {
                parent[a.max(b) as usize] = a.min(b);
            }
        }
    }
    drop(links);
    let roots: Vec<u32> = (0..flat.len() as u32).map(|k| root(&mut parent, k)).collect();
    let mut order: Vec<u32> = (0..flat.len() as u32).collect();
    order.sort_unstable_by_key(|&k| (roots[k as usize], k));
    let regions = order.chunk_by(|a, b| roots[*a as usize] == roots[*b as usize]).map(<[u32]>::to_vec).collect();
    (flat, points, regions)
}

/// The points of the regions above `floor` that are mostly below the paint threshold and
/// longer than `max_length`: long uniform strips (a gutter, a concrete band). At higher levels
/// such a strip breaks into bar-shaped patches, which must not be taken for worn paint.
fn long_weak_strips(
    cloud: &PointCloud,
    value_of: impl Fn(usize) -> f64 + Sync,
    floor: f64,
    mask: &[bool],
    max_length: f64,
) -> Vec<bool> {
    let (flat, points, regions) = plan_regions(cloud, |i| mask[i] || value_of(i) > floor);
    let mut veto = vec![false; cloud.len()];
    for members in &regions {
        let strong = members.iter().filter(|&&k| mask[points[k as usize] as usize]).count();
        if members.len() >= WORN_MIN_POINTS
            && (strong as f64) < WORN_STRONG_MAX * members.len() as f64
            && principal_extents(&flat, members).0 > max_length
        {
            for &k in members {
                veto[points[k as usize] as usize] = true;
            }
        }
    }
    veto
}

/// Joins the points whose value (ln ratio) exceeds `low` into connected regions (plan distance
/// `WORN_LINK`), and marks every point of each region that is mostly below the paint threshold
/// (`mask` false) and shaped like a marking. Points under `veto` take no part. Returns
/// (regions accepted, points added).
fn accept_worn_regions(
    cloud: &PointCloud,
    value_of: impl Fn(usize) -> f64 + Sync,
    low: f64,
    veto: &[bool],
    mask: &mut [bool],
    shape: &WornShape,
) -> (usize, usize) {
    let (flat, points, regions) = plan_regions(cloud, |i| !veto[i] && (mask[i] || value_of(i) > low));
    let accepted: Vec<&Vec<u32>> = regions
        .par_iter()
        .filter(|members| {
            if members.len() < WORN_MIN_POINTS {
                return false;
            }
            let strong = members.iter().filter(|&&k| mask[points[k as usize] as usize]).count();
            if strong as f64 >= WORN_STRONG_MAX * members.len() as f64 {
                return false;
            }
            worn_region_is_marking(&flat, members, shape)
        })
        .collect();
    let mut added = 0usize;
    for members in &accepted {
        for &k in members.iter() {
            let i = points[k as usize] as usize;
            if !mask[i] {
                mask[i] = true;
                added += 1;
            }
        }
    }
    (accepted.len(), added)
}

/// Uniform-width length and width of a region (sqrt(12) x the standard deviation along its
/// principal axes), its axis angle and its mean (relative to its first point).
fn principal_extents(flat: &[[f32; 3]], members: &[u32]) -> (f64, f64, f64, [f64; 2]) {
    let n = members.len() as f64;
    let o = flat[members[0] as usize];
    let (mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0f64, 0f64, 0f64, 0f64, 0f64);
    for &k in members {
        let (x, y) = ((flat[k as usize][0] - o[0]) as f64, (flat[k as usize][1] - o[1]) as f64);
        sx += x;
        sy += y;
        sxx += x * x;
        syy += y * y;
        sxy += x * y;
    }
    let (mx, my) = (sx / n, sy / n);
    let (cxx, cyy, cxy) = (sxx / n - mx * mx, syy / n - my * my, sxy / n - mx * my);
    let half_trace = (cxx + cyy) / 2.0;
    let disc = (((cxx - cyy) / 2.0).powi(2) + cxy * cxy).sqrt();
    let (l1, l2) = (half_trace + disc, (half_trace - disc).max(0.0));
    ((12.0 * l1).sqrt(), (12.0 * l2).sqrt(), 0.5 * (2.0 * cxy).atan2(cxx - cyy), [mx, my])
}

/// Whether a region's points (`members` of `flat`) form a bar: its principal axes give a
/// uniform-width length and width (sqrt(12) x the standard deviation along each), within the
/// limits, elongated, and filling its box.
fn worn_region_is_marking(flat: &[[f32; 3]], members: &[u32], shape: &WornShape) -> bool {
    let n = members.len() as f64;
    let o = flat[members[0] as usize];
    let (length, width, theta, [mx, my]) = principal_extents(flat, members);
    if !(WORN_MIN_LENGTH..=shape.max_length).contains(&length)
        || !(WORN_MIN_WIDTH..=shape.max_width).contains(&width)
        || length < WORN_MIN_ASPECT * width
    {
        return false;
    }
    // Fill: the share of the box's cells that hold a point, cells sized for four points each.
    let (c, s) = (theta.cos(), theta.sin());
    let uv: Vec<(f64, f64)> = members
        .iter()
        .map(|&k| {
            let (x, y) = ((flat[k as usize][0] - o[0]) as f64 - mx, (flat[k as usize][1] - o[1]) as f64 - my);
            (x * c + y * s, -x * s + y * c)
        })
        .collect();
    let (u0, u1, v0, v1) = uv.iter().fold((f64::MAX, f64::MIN, f64::MAX, f64::MIN), |(a, b, c2, d), (u, v)| {
        (a.min(*u), b.max(*u), c2.min(*v), d.max(*v))
    });
    let cell = 2.0 * (length * width / n).sqrt();
    let (nu, nv) = (((u1 - u0) / cell).floor() as usize + 1, ((v1 - v0) / cell).floor() as usize + 1);
    let mut occupied = vec![false; nu * nv];
    for (u, v) in &uv {
        let (a, b) = (((u - u0) / cell) as usize, ((v - v0) / cell) as usize);
        occupied[b.min(nv - 1) * nu + a.min(nu - 1)] = true;
    }
    let fill = occupied.iter().filter(|o| **o).count() as f64 / occupied.len() as f64;
    fill >= WORN_MIN_FILL
}

impl Step for Intensity {
    fn info(&self) -> &'static StepInfo {
        &INFO
    }
    fn run(&self, input: StepInput<'_>, options: &Options) -> Result<(PointCloud, StepReport)> {
        let cloud = input.cloud;
        let (model, mask) = analyse(&cloud, input.track, options);
        let out = cloud.filtered(&mask);
        let report = StepReport {
            points_in: cloud.len(),
            points_out: out.len(),
            figures: vec![
                ("otsu_threshold".into(), model.otsu_threshold),
                ("between_class_variance".into(), model.between_class_variance),
                ("applied_threshold".into(), model.applied_threshold),
                ("separability".into(), model.separability),
                ("tail_threshold_used".into(), f64::from(u8::from(model.method == "tail"))),
                ("raised_points".into(), model.raised_points as f64),
                ("worn_threshold".into(), model.worn_threshold),
                ("worn_regions".into(), model.worn_regions as f64),
                ("worn_points".into(), model.worn_points as f64),
            ],
        };
        Ok((out, report))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn otsu_splits_a_bimodal_histogram() {
        // Two Gaussian-ish modes at bins 20 and 80.
        let mut h = vec![0u64; 100];
        for (i, c) in h.iter_mut().enumerate() {
            let x = i as f64;
            *c = (1000.0 * (-((x - 20.0) / 5.0).powi(2)).exp() + 300.0 * (-((x - 80.0) / 5.0).powi(2)).exp()) as u64;
        }
        let (t, var) = otsu(&h).unwrap();
        assert!((40..=60).contains(&t), "threshold bin {t}");
        assert!(var > 0.0);
        assert!(otsu(&[0, 5, 0]).is_none());
    }

    #[test]
    fn paint_kept_with_range_falloff() {
        let mut c = PointCloud::with_origin([0.0; 3]);
        // Asphalt 100 at 0-5 m and 50 beyond; paint 3x background in each band.
        for i in 0..4000 {
            let y = (i % 100) as f64 * 0.1; // lateral 0..10 m
            let bg = if y < 5.0 { 100.0 } else { 50.0 };
            let paint = i % 17 == 0;
            c.push_world(
                [(i / 100) as f64 * 0.1, y, 0.0],
                (bg * if paint { 3.0 } else { 1.0 }) as u16,
                None,
                class::GROUND,
            );
        }
        let traj = crate::model::Trajectory::straight_east([0.0, 0.0], 3, 10.0);
        let idx = TrackIndex::new(&traj, [0.0; 3], 20.0);
        let opts = Options::defaults("intensity", OPTIONS);
        let (model, mask) = analyse(&c, Some(&idx), &opts);
        let expected: Vec<bool> = (0..4000).map(|i| i % 17 == 0).collect();
        assert_eq!(mask, expected);
        assert!(model.otsu_threshold > 1.0 && model.otsu_threshold < 3.0, "{}", model.otsu_threshold);
    }

    /// A unimodal histogram (asphalt noise only, plus a few bright points) has a low Otsu
    /// effectiveness; with `min_separability` set the robust tail keeps only the bright few,
    /// where Otsu keeps about half of the asphalt.
    #[test]
    fn a_bright_sill_above_the_road_is_no_paint_and_paint_on_a_grade_is() {
        // A 20 x 6 m road on a 10 % grade with a painted bar at y 1-1.2 m, and a car's sill at
        // 0.3 m above the road (as bright as paint; the ground filter kept it) at y 4-4.2 m,
        // with road points under and beside it.
        let mut c = PointCloud::with_origin([0.0; 3]);
        let mut sill = Vec::new();
        let mut paint = Vec::new();
        for ix in 0..400 {
            for iy in 0..120 {
                let (x, y) = (ix as f64 * 0.05, iy as f64 * 0.05);
                let road = 0.1 * x;
                let is_paint = (1.0..1.2).contains(&y);
                if is_paint {
                    paint.push(c.len());
                }
                c.push_world([x, y, road], if is_paint { 300 } else { 100 }, None, class::GROUND);
                if (4.0..4.2).contains(&y) {
                    sill.push(c.len());
                    c.push_world([x, y, road + 0.3], 300, None, class::GROUND);
                }
            }
        }
        // Point by point (the sill's edge rows share their speckle discs with the road under
        // them, which would dim them before the raise check sees them).
        let mut opts = Options::defaults("intensity", OPTIONS);
        opts.set(OPTIONS, "speckle_radius", crate::steps::options::RawValue::Float(0.0), "test").unwrap();
        let (model, mask) = analyse(&c, None, &opts);
        assert!(paint.iter().all(|i| mask[*i]), "paint on the grade is kept");
        assert!(sill.iter().all(|i| !mask[*i]), "the raised sill is dropped");
        assert_eq!(model.raised_points, sill.len());
        // With the check off the sill passes as paint.
        let mut off = opts.clone();
        off.set(OPTIONS, "max_raise", crate::steps::options::RawValue::Float(0.0), "test").unwrap();
        let (_, mask) = analyse(&c, None, &off);
        assert!(sill.iter().all(|i| mask[*i]));
    }

    #[test]
    fn speckle_on_asphalt_is_no_paint_but_a_line_and_a_double_lines_gap_are_kept() {
        // A 20 x 4 m road at 5 cm spacing: asphalt 100 with every 7th point a bright speckle
        // (400, as bright as paint), a 10 cm line at y 1.0-1.1 and a double line (10 cm lines
        // at y 2.0-2.1 and 2.2-2.3 with a 10 cm dark gap) of paint 400.
        let mut c = PointCloud::with_origin([0.0; 3]);
        let (mut speckle, mut line, mut gap) = (Vec::new(), Vec::new(), Vec::new());
        let paint_rows = [20, 21, 40, 41, 44, 45];
        for ix in 0..400 {
            for iy in 0..80 {
                let i = c.len();
                let painted = paint_rows.contains(&iy);
                let bright = painted || (ix * 80 + iy) % 7 == 0;
                if painted && iy < 30 {
                    line.push(i);
                } else if iy == 42 || iy == 43 {
                    gap.push(i);
                } else if bright && !painted && (1..15).contains(&iy) && (1..399).contains(&ix) {
                    // (not on the border, where a disc holds too few points for a median)
                    speckle.push(i);
                }
                let (x, y) = (ix as f64 * 0.05, iy as f64 * 0.05);
                c.push_world([x, y, 0.0], if bright { 400 } else { 100 }, None, class::GROUND);
            }
        }
        let opts = Options::defaults("intensity", OPTIONS);
        let (_, mask) = analyse(&c, None, &opts);
        assert!(speckle.iter().all(|i| !mask[*i]), "lone bright returns on asphalt are no paint");
        assert!(line.iter().all(|i| mask[*i]), "a 10 cm line keeps all its points");
        assert!(gap.iter().filter(|i| mask[**i]).count() * 7 <= gap.len(), "the double line's gap stays dark");
        // Point by point the speckle passes as paint.
        let mut off = opts.clone();
        off.set(OPTIONS, "speckle_radius", crate::steps::options::RawValue::Float(0.0), "test").unwrap();
        let (_, mask) = analyse(&c, None, &off);
        assert!(speckle.iter().all(|i| mask[*i]));
    }

    #[test]
    fn unimodal_histogram_falls_back_to_the_robust_tail() {
        let mut c = PointCloud::with_origin([0.0; 3]);
        // Asphalt 4..=12 in a triangular spread; every 50th point a faint paint hit at 20.
        for i in 0..5000u32 {
            let v = if i % 50 == 0 { 20 } else { 4 + (i * 7919 % 9).min(i * 104729 % 9) as u16 };
            c.push_world([(i / 70) as f64 * 0.2, (i % 70) as f64 * 0.2, 0.0], v, None, class::GROUND);
        }
        let mut opts = Options::defaults("intensity", OPTIONS);
        let (otsu_model, otsu_mask) = analyse(&c, None, &opts);
        assert_eq!(otsu_model.method, "otsu");
        opts.set(OPTIONS, "min_separability", crate::steps::options::RawValue::Float(0.9), "test").unwrap();
        let (model, mask) = analyse(&c, None, &opts);
        assert!(model.separability < 0.9, "η {}", model.separability);
        assert_eq!(model.method, "tail");
        let kept = mask.iter().filter(|m| **m).count();
        assert!(otsu_mask.iter().filter(|m| **m).count() > kept);
        assert_eq!(kept, 100, "only the paint hits");
        assert!(mask.iter().enumerate().all(|(i, m)| *m == (i % 50 == 0)));
    }

    /// With a local background, a paint hit is judged against its own neighbourhood: a dark
    /// half and a bright half of the road (two lidar rings with different gains) both show it.
    #[test]
    fn local_background_follows_gain_changes() {
        let mut c = PointCloud::with_origin([0.0; 3]);
        for i in 0..4000u32 {
            let (x, y) = ((i / 40) as f64 * 0.1, (i % 40) as f64 * 0.1);
            let bg = if x < 5.0 { 5.0 } else { 30.0 };
            let paint = (i / 40) % 10 == 3 && (i % 40) % 8 == 0;
            c.push_world([x, y, 0.0], (bg * if paint { 2.5 } else { 1.0 }) as u16, None, class::GROUND);
        }
        let mut opts = Options::defaults("intensity", OPTIONS);
        opts.set(OPTIONS, "background_radius", crate::steps::options::RawValue::Float(1.0), "test").unwrap();
        let (model, mask) = analyse(&c, None, &opts);
        assert_eq!(model.background_radius, 1.0);
        let expected: Vec<bool> = (0..4000u32).map(|i| (i / 40) % 10 == 3 && (i % 40) % 8 == 0).collect();
        assert_eq!(mask, expected);
    }

    /// Worn paint comes back as whole regions shaped like a marking, and only such regions:
    /// not a bright blob, not a long weak strip (a gutter), not the weak halo of a healthy line.
    #[test]
    fn worn_regions_shaped_like_marks_are_paint() {
        use crate::scene::geom::SplitMix64;
        let mut rng = SplitMix64::new(7);
        let mut c = PointCloud::with_origin([0.0; 3]);
        // (x range, y range, reflectance ratio) of each surface; asphalt elsewhere (ratio 1).
        let healthy = ([1.0, 13.0], [1.0, 1.12], 3.0);
        let halo = ([1.0, 13.0], [1.12, 1.16], 1.6);
        let worn = ([2.0, 5.0], [2.0, 2.15], 1.6);
        let blob = ([6.0, 7.0], [2.3, 2.9], 1.6);
        let gutter = ([0.5, 13.5], [3.2, 3.45], 1.6);
        let inside = |r: &([f64; 2], [f64; 2], f64), x: f64, y: f64| {
            (r.0[0]..r.0[1]).contains(&x) && (r.1[0]..r.1[1]).contains(&y)
        };
        let mut label = Vec::new();
        for ix in 0..560 {
            for iy in 0..120 {
                let (x, y) = (ix as f64 * 0.025, 0.5 + iy as f64 * 0.025);
                let (k, ratio) = [healthy, halo, worn, blob, gutter]
                    .iter()
                    .enumerate()
                    .find(|(_, r)| inside(r, x, y))
                    .map_or((5, 1.0), |(k, r)| (k, r.2));
                let speckle = 1.0 + 0.08 * rng.normal();
                c.push_world([x, y, 0.0], (1000.0 * ratio * speckle).max(1.0) as u16, None, class::ROAD_SURFACE);
                label.push(k);
            }
        }
        let traj = crate::model::Trajectory::straight_east([0.0, 0.0], 3, 10.0);
        let idx = TrackIndex::new(&traj, [0.0; 3], 20.0);
        let mut opts = Options::defaults("intensity", OPTIONS);
        // The paint threshold above the worn reflectance, the worn levels reaching below it.
        opts.set(OPTIONS, "min_ratio", crate::steps::options::RawValue::Float(2.2), "test").unwrap();
        opts.set(OPTIONS, "worn_ratio", crate::steps::options::RawValue::Float(1.3), "test").unwrap();
        let share = |mask: &[bool], k: usize| {
            let of: Vec<bool> = mask.iter().zip(&label).filter(|(_, l)| **l == k).map(|(m, _)| *m).collect();
            of.iter().filter(|m| **m).count() as f64 / of.len() as f64
        };
        let (model, mask) = analyse(&c, Some(&idx), &opts);
        assert!(model.applied_threshold >= 2.2, "{}", model.applied_threshold);
        assert!(share(&mask, 0) > 0.95, "healthy line {}", share(&mask, 0));
        assert!(share(&mask, 2) > 0.9, "worn dash {}", share(&mask, 2));
        for (k, what) in [(1, "halo"), (3, "blob"), (4, "gutter"), (5, "asphalt")] {
            assert!(share(&mask, k) < 0.05, "{what} {}", share(&mask, k));
        }
        assert!(model.worn_regions >= 1 && model.worn_points > 0);
        // Without the region pass the worn dash is lost.
        opts.set(OPTIONS, "worn_paint", crate::steps::options::RawValue::Bool(false), "test").unwrap();
        let (_, plain) = analyse(&c, Some(&idx), &opts);
        assert!(share(&plain, 2) < 0.05, "worn dash without regions {}", share(&plain, 2));
    }
}
