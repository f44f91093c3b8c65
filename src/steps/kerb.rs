//! The `kerb` stage: finds the carriageway edges from local elevation gradients of the ground
//! points, so later stages only see markings on the road surface (seed 000 §2.2.1, after
//! Yang et al. 2013's kerb detection from elevation jumps in cross-sections).
//!
//! Ground points (class 2, or 11 from an earlier run) are projected onto the trajectory and
//! rasterised into cross-sections: one profile per along-track station bin and side, with a
//! fine lateral cell. Walking outward from the trajectory on each side, the first place where
//! the surface rises by `min_step`..`max_step` within `step_width` above the local road plane
//! (a line fitted through the cells just inside, so crossfall and superelevation do not count
//! as steps) and stays up is a kerb; a higher rise (a wall, an embankment) ends the carriageway
//! too. Raw edges are median-filtered along track, gaps up to `max_gap` (parked cars, driveways)
//! are bridged linearly, and sides with no edge nearby fall back to `max_half_width` (roads
//! without kerbs, sparse automotive lidar). Ground points between the edges become class 11
//! (road surface), the others stay class 2; `drop_outside` keeps only the road surface.
use super::{OptKind, OptValue, OptionSpec, Options, Step, StepInfo, StepInput, StepReport};
use crate::error::{Error, Result};
use crate::model::cloud::class;
use crate::model::{PointCloud, TrackIndex};
use rayon::prelude::*;
use std::sync::atomic::{AtomicI64, AtomicU32, Ordering};

pub struct Kerb;

/// Largest cross-section raster (cells); beyond it the run must be tiled or coarsened.
pub const MAX_PROFILE_CELLS: usize = 50_000_000;
/// Length of road surface inside a candidate step that the local road plane is fitted to.
const REFERENCE_LENGTH: f64 = 1.0;
/// Road cross slopes are never steeper than this; a steeper fitted plane is clamped.
const MAX_CROSS_SLOPE: f64 = 0.12;
/// Floor of the point noise used in the significance test (survey-grade scanners).
const MIN_POINT_NOISE: f64 = 0.005;
/// Narrowest median (raised part plus the road hidden behind it) searched past: a barrier's
/// foot (New Jersey profile ~0.6 m) or a kerbed island is wider, a lip is not.
const MIN_MEDIAN_WIDTH: f64 = 0.5;
/// Width beyond a candidate edge over which the surface must be rough: sidewalks, verges and
/// islands are at least a metre wide; a rough joint, a gully or a lip is not.
const ROUGH_LENGTH: f64 = 1.0;
/// Fewest cells with a height spread on each side of a roughness comparison.
const MIN_ROUGH_CELLS: usize = 3;
/// A cell's log-variance is winsorised to this many of its standard errors about the window's
/// median before averaging (Huber's k of about 3 standard errors).
const WINSOR_SE: f64 = 3.0;
/// Side of the square plan cells (in track coordinates) in which [`follow_road`] follows the
/// carriageway: a few points a cell at survey density, fine enough to pass between a refuge
/// island and a kerb corner.
const FOLLOW_CELL: f64 = 0.25;
/// Radius of the road around a candidate cell that its road plane and roughness come from
/// (as [`REFERENCE_LENGTH`] across a profile).
const FOLLOW_REFERENCE: f64 = 1.0;
/// Radius of a candidate cell's surroundings whose roughness is compared with the road's: the
/// metre across of [`ROUGH_LENGTH`].
const FOLLOW_ROUGH_RADIUS: f64 = 0.5;
/// Radius around a candidate cell within which the carriageway the profiles found must be at
/// its level too (within `min_step` of the plane through that carriageway): wider than a
/// driveway's ramp (the sidewalk falls to a dropped kerb over a metre or two), so a followed
/// surface cannot climb a ramp onto the sidewalk beside the carriageway.
const FOLLOW_CARRIAGEWAY: f64 = 2.0;
/// Fewest road cells around a candidate to fit its road plane to.
const MIN_FOLLOW_REFERENCE: usize = 6;
/// Heights are summed in fixed point (0.1 mm) so the parallel sums are order-free.
const Z_UNITS: f64 = 1e4;

static OPTIONS: &[OptionSpec] = &[
    OptionSpec {
        name: "cell",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.1),
        min: 0.01,
        max: 1.0,
        doc: "Lateral cell of the cross-section profiles; the edge is located to about half of it (sub-cell interpolation does better on vertical kerbs).",
    },
    OptionSpec {
        name: "station_bin",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(1.0),
        min: 0.05,
        max: 100.0,
        doc: "Along-track length of one cross-section.",
    },
    OptionSpec {
        name: "min_step",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.05),
        min: 0.005,
        max: 5.0,
        doc: "Smallest rise above the road plane that counts as a kerb.",
    },
    OptionSpec {
        name: "max_step",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.30),
        min: 0.01,
        max: 10.0,
        doc: "Largest kerb height; a higher rise (wall, embankment) also ends the carriageway but is not counted as a kerb.",
    },
    OptionSpec {
        name: "step_width",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.3),
        min: 0.01,
        max: 5.0,
        doc: "Horizontal distance over which the rise must happen (kerb face plus chamfer); slower rises are slopes, not kerbs.",
    },
    OptionSpec {
        name: "max_half_width",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(15.0),
        min: 0.5,
        max: 200.0,
        doc: "Search limit on each side of the trajectory, and the edge used where no kerb is found.",
    },
    OptionSpec {
        name: "smooth_length",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(5.0),
        min: 0.0,
        max: 1000.0,
        doc: "Along-track window of the median filter on the detected edges (rejects isolated false steps).",
    },
    OptionSpec {
        name: "max_gap",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(6.0),
        min: 0.0,
        max: 1000.0,
        doc: "Longest along-track run without a detected edge that is bridged by interpolation (parked cars, driveways); longer runs (junction mouths) use max_half_width.",
    },
    OptionSpec {
        name: "max_median_width",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(1.5),
        min: 0.0,
        max: 20.0,
        doc: "Widest median (barrier or kerbed island, its observed raised part) that median_left / median_right search past.",
    },
    OptionSpec {
        name: "median_left",
        kind: OptKind::Bool,
        unit: "",
        default: OptValue::Bool(false),
        min: 0.0,
        max: 0.0,
        doc: "On the left of the driven path, an edge whose raised part is at most max_median_width wide with road-level surface behind it is a median: the road goes on past it (the other carriageway of a divided road, seen over the barrier), the median itself is not road. Right-hand traffic has its median on the left.",
    },
    OptionSpec {
        name: "median_right",
        kind: OptKind::Bool,
        unit: "",
        default: OptValue::Bool(false),
        min: 0.0,
        max: 0.0,
        doc: "As median_left, on the right of the driven path (left-hand traffic).",
    },
    OptionSpec {
        name: "rough_ratio",
        kind: OptKind::Float,
        unit: "",
        default: OptValue::Float(1.4),
        min: 0.0,
        max: 10.0,
        doc: "A surface whose point-height spread (about each cell's along-track line) is at least this many times the road's just inside it, over a metre and beyond chance, ends the carriageway even without a rise: sidewalks, verges and islands flush with the road or behind kerbs lower than min_step are rougher than asphalt. The road's own spread only falls outward (range noise turns horizontal as incidence grows), so a rise of the spread is another surface; 0 turns the test off.",
    },
    OptionSpec {
        name: "follow_road",
        kind: OptKind::Bool,
        unit: "",
        default: OptValue::Bool(true),
        min: 0.0,
        max: 0.0,
        doc: "Follow the carriageway in plan beyond the edges the cross-sections find: ground that joins it at road level (within half of min_step of the plane of the road around it) and no rougher than it (rough_ratio) is road surface too. A side road leaves through a junction mouth with no kerb across it, and its crossings lie behind refuge islands and kerb corners that a cross-section from the trajectory meets first; sidewalks, verges and islands stay out behind their kerbs and their texture. false keeps only what the cross-sections find.",
    },
    OptionSpec {
        name: "drop_outside",
        kind: OptKind::Bool,
        unit: "",
        default: OptValue::Bool(true),
        min: 0.0,
        max: 0.0,
        doc: "Keep only the road-surface points (class 11); otherwise keep every point, ground beyond the edges as class 2.",
    },
];

static INFO: StepInfo = StepInfo {
    name: "kerb",
    summary: "Road edges from elevation steps in trajectory cross-sections; ground between the kerbs becomes road surface (class 11), the rest is dropped or kept as class 2",
    reference: "seed 000 §2.2.1 (curb detection from local elevation gradients, after Yang B. et al. 2013, Semi-automated extraction and delineation of 3D roads of street scene from mobile laser scanning point clouds, ISPRS J. 79:80-93)",
    options: OPTIONS,
};

/// Kerb-stage parameters (see the option docs).
#[derive(Debug, Clone, PartialEq)]
pub struct KerbParams {
    pub cell: f64,
    pub station_bin: f64,
    pub min_step: f64,
    pub max_step: f64,
    pub step_width: f64,
    pub max_half_width: f64,
    pub smooth_length: f64,
    pub max_gap: f64,
    pub max_median_width: f64,
    pub median_left: bool,
    pub median_right: bool,
    pub rough_ratio: f64,
    pub follow_road: bool,
    pub drop_outside: bool,
}

impl Default for KerbParams {
    fn default() -> Self {
        KerbParams::from_options(&Options::defaults(INFO.name, OPTIONS))
    }
}

impl KerbParams {
    pub fn from_options(o: &Options) -> Self {
        KerbParams {
            cell: o.f64("cell"),
            station_bin: o.f64("station_bin"),
            min_step: o.f64("min_step"),
            max_step: o.f64("max_step"),
            step_width: o.f64("step_width"),
            max_half_width: o.f64("max_half_width"),
            smooth_length: o.f64("smooth_length"),
            max_gap: o.f64("max_gap"),
            max_median_width: o.f64("max_median_width"),
            median_left: o.bool("median_left"),
            median_right: o.bool("median_right"),
            rough_ratio: o.f64("rough_ratio"),
            follow_road: o.bool("follow_road"),
            drop_outside: o.bool("drop_outside"),
        }
    }
}

/// The carriageway edges along the trajectory: per station bin, the distance from the
/// trajectory to the left and right edge (both positive).
#[derive(Debug, Clone, PartialEq)]
pub struct RoadEdges {
    /// Station of the start of bin 0.
    pub station0: f64,
    pub bin: f64,
    pub left: Vec<f64>,
    pub right: Vec<f64>,
    /// Raw (unsmoothed) detections, for diagnostics: `None` where no edge was found.
    pub raw_left: Vec<Option<f64>>,
    pub raw_right: Vec<Option<f64>>,
    /// Bins that held ground points on that side.
    pub has_data_left: Vec<bool>,
    pub has_data_right: Vec<bool>,
    /// Raw detections that were kerbs (not higher walls).
    pub kerbs_left: usize,
    pub kerbs_right: usize,
    /// Per bin, the median searched past on that side (inner and outer distance), smoothed
    /// along track: not road surface, though the road goes on behind it.
    pub median_left: Vec<Option<(f64, f64)>>,
    pub median_right: Vec<Option<(f64, f64)>>,
    /// Per bin, whether that side's edge was seen (a detection, or a gap bridged between
    /// detections) rather than the `max_half_width` fallback.
    pub seen_left: Vec<bool>,
    pub seen_right: Vec<bool>,
}

impl RoadEdges {
    /// Left and right edge distance at `station`, linear between bin centres.
    pub fn at(&self, station: f64) -> (f64, f64) {
        let n = self.left.len();
        let f = ((station - self.station0) / self.bin - 0.5).clamp(0.0, (n - 1) as f64);
        let i = (f.floor() as usize).min(n - 1);
        let j = (i + 1).min(n - 1);
        let t = f - i as f64;
        (self.left[i] + (self.left[j] - self.left[i]) * t, self.right[i] + (self.right[j] - self.right[i]) * t)
    }

    /// Whether the point at (`station`, `offset`) (offset positive to the left) is on the road
    /// surface: within the edges and not on a median.
    pub fn is_road(&self, station: f64, offset: f64) -> bool {
        let (left, right) = self.at(station);
        if offset > left || -offset > right {
            return false;
        }
        let n = self.left.len();
        let b = (((station - self.station0) / self.bin).floor().max(0.0) as usize).min(n - 1);
        let (bands, d) = if offset >= 0.0 { (&self.median_left, offset) } else { (&self.median_right, -offset) };
        !matches!(bands[b], Some((inner, outer)) if d >= inner && d < outer)
    }

    /// Whether the edge on the side of `offset` at `station` was seen (see `seen_left`).
    pub fn seen(&self, station: f64, offset: f64) -> bool {
        let n = self.left.len();
        let b = (((station - self.station0) / self.bin).floor().max(0.0) as usize).min(n - 1);
        if offset >= 0.0 { self.seen_left[b] } else { self.seen_right[b] }
    }
}

fn is_ground(c: u8) -> bool {
    c == class::GROUND || c == class::ROAD_SURFACE
}

/// Median of a small slice (sorted in place); `None` when empty.
fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_unstable_by(f64::total_cmp);
    let m = v.len() / 2;
    Some(if v.len() % 2 == 1 { v[m] } else { 0.5 * (v[m - 1] + v[m]) })
}

/// What one profile shows: the first edge outward (its distance from the trajectory, and
/// whether it is a kerb rather than a higher wall) and the median crossed on the way.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Detection {
    edge: Option<(f64, bool)>,
    /// Inner and outer distance of the last median searched past (not road surface).
    median: Option<(f64, f64)>,
}

/// The first edge outward along one profile (`z[k]`: mean height of lateral cell k from `n[k]`
/// points, NaN when empty; cell k spans `[k, k+1) * cell` from the trajectory); see [`edge_from`].
///
/// With `cross_medians`, an edge whose raised part is no wider than `max_median_width` with
/// road-level surface behind it is a median ([`far_side`]): the search goes on from the
/// surface behind it, and a profile that finds no edge past a median ends at its far end.
fn first_edge(prof: &Profile, p: &KerbParams, cross_medians: bool) -> Detection {
    let (z, n) = (&prof.z[..], &prof.n[..]);
    let mut start = 0;
    let mut median = None;
    loop {
        let step = edge_from(z, n, p, start);
        // A rough surface before any rise ends the road; a rise within step_width of where the
        // surface turns rough is the same edge, located (and searched past) by its rise.
        let gap = ((p.step_width / p.cell).round() as usize).max(1);
        let limit = step.as_ref().map_or(z.len(), |e| e.face.saturating_sub(gap));
        let edge = match texture_edge(prof, p, start, limit) {
            Some(t) => t,
            None => match step {
                Some(e) => e,
                None => {
                    // Past a median the road goes on to the end of the search.
                    let end = median.map(|_| (z.len() as f64 * p.cell, false));
                    return Detection { edge: end, median };
                }
            },
        };
        let here = Detection { edge: Some((edge.distance, edge.kerb)), median };
        // A rough surface at road level has no raised part to search past.
        if p.max_median_width <= 0.0 || edge.texture {
            return here;
        }
        match far_side(z, n, p, edge.face, edge.level) {
            // A rise narrower than a barrier's foot with the road resuming right behind it is
            // no edge on either side: a lip, a noise spike, the foot of a parked car that CSF
            // keeps as ground. The search goes on behind it.
            Some(resume) if resume > start && resume as f64 * p.cell - edge.distance < MIN_MEDIAN_WIDTH => {
                start = resume;
            }
            Some(resume) if resume > start && cross_medians => {
                median = Some((edge.distance, resume as f64 * p.cell));
                start = resume;
            }
            _ => return here,
        }
    }
}

/// One cross-section profile: per lateral cell the number of ground points, their mean height
/// (NaN when empty), and the spread of their heights about the cell's along-track line as a
/// log-variance with its sampling variance (NaN / 0 without degrees of freedom).
struct Profile {
    z: Vec<f64>,
    n: Vec<u32>,
    /// Unbiased estimate of ln(σ²) of the cell's heights, floored at [`MIN_POINT_NOISE`]².
    log_var: Vec<f64>,
    /// Sampling variance of `log_var`.
    log_var_var: Vec<f64>,
}

impl Profile {
    fn empty(cells: usize) -> Self {
        Profile {
            z: vec![f64::NAN; cells],
            n: vec![0; cells],
            log_var: vec![f64::NAN; cells],
            log_var_var: vec![0.0; cells],
        }
    }

    fn len(&self) -> usize {
        self.z.len()
    }

    /// Cell `k` from its point count, mean height and (residual sum of squares, degrees of
    /// freedom) as [`cell_spread`] gives them.
    fn set(&mut self, k: usize, n: u32, z: f64, (rss, dof): (f64, f64)) {
        self.n[k] = n;
        self.z[k] = if n == 0 { f64::NAN } else { z };
        (self.log_var[k], self.log_var_var[k]) = log_variance(rss, dof);
    }

    /// The roughness of cells `range`: a weighted mean of their log-variances, each winsorised
    /// to [`WINSOR_SE`] of its own standard error about the window's median (one cell holding a
    /// stray return, a kerb face or a pole's foot does not make a metre rough), and the
    /// variance of that mean. `None` with fewer than [`MIN_ROUGH_CELLS`] cells with spread.
    fn roughness(&self, range: std::ops::Range<usize>, buf: &mut RoughBuf) -> Option<(f64, f64)> {
        buf.cells.clear();
        buf.cells.extend(range.map(|k| (self.log_var[k], self.log_var_var[k])).filter(|c| !c.0.is_nan()));
        pooled_roughness(&buf.cells, &mut buf.values)
    }
}

/// The first place outward from cell `start` (and before cell `limit`) where the surface turns
/// rougher: the roughness of the [`ROUGH_LENGTH`] beyond a cell boundary exceeds that of the
/// [`REFERENCE_LENGTH`] of road inside it by `rough_ratio` (in σ) and by four standard errors.
/// Where several boundaries pass, the edge is the one with the largest contrast (the change
/// point), searched over the next [`ROUGH_LENGTH`].
fn texture_edge(prof: &Profile, p: &KerbParams, start: usize, limit: usize) -> Option<Edge> {
    if p.rough_ratio <= 0.0 {
        return None;
    }
    let cell = p.cell;
    let reference = ((REFERENCE_LENGTH / cell).round() as usize).max(3);
    let outer = ((ROUGH_LENGTH / cell).round() as usize).max(3);
    let min_contrast = 2.0 * p.rough_ratio.max(1.0).ln();
    let mut buf = RoughBuf::default();
    let mut contrast = |j: usize| -> Option<(f64, f64)> {
        let (inside, vi) = prof.roughness(j - reference..j, &mut buf)?;
        let (outside, vo) = prof.roughness(j..j + outer, &mut buf)?;
        Some((outside - inside, (vi + vo).sqrt()))
    };
    let end = limit.min(prof.len().saturating_sub(outer));
    for j in (start + reference)..end {
        if prof.n[j] == 0 {
            continue;
        }
        let Some((c, se)) = contrast(j) else { continue };
        if c < min_contrast || c < 4.0 * se {
            continue;
        }
        let (mut best, mut best_c) = (j, c);
        for jj in j + 1..(j + outer).min(end) {
            if prof.n[jj] == 0 {
                continue;
            }
            if let Some((c2, _)) = contrast(jj)
                && c2 > best_c
            {
                (best, best_c) = (jj, c2);
            }
        }
        let inside: Vec<f64> = (best - reference..best).map(|k| prof.z[k]).filter(|v| !v.is_nan()).collect();
        let level = inside.iter().sum::<f64>() / inside.len().max(1) as f64;
        return Some(Edge { distance: best as f64 * cell, kerb: true, face: best, level, texture: true });
    }
    None
}

/// Residual sum of squares (m²) and degrees of freedom of one cell's heights about a line along
/// track, from its point count and the fixed-point moments `[Σu, Σu², Σu·r, Σr²]` (u: station
/// about the bin centre, r: height about the cell mean, both in 1/`Z_UNITS` m): the grade of
/// the road along one station bin is no roughness.
fn cell_spread(n: u32, m: [f64; 4]) -> (f64, f64) {
    let s = Z_UNITS * Z_UNITS;
    let (su, suu, sur, srr) = (m[0] / Z_UNITS, m[1] / s, m[2] / s, m[3] / s);
    let n = n as f64;
    if n < 2.0 {
        return (0.0, 0.0);
    }
    let spread_u = suu - su * su / n;
    // Points spread along the bin by at least 1 cm (rms) fix the line; otherwise a mean only.
    // (Σ(u−ū)·r = Σu·r, since Σr = 0 about the cell mean.)
    if n >= 3.0 && spread_u > 1e-4 * n { ((srr - sur * sur / spread_u).max(0.0), n - 2.0) } else { (srr, n - 1.0) }
}

/// One edge found by [`edge_from`].
struct Edge {
    /// Distance of the face from the trajectory.
    distance: f64,
    /// A kerb (rise up to `max_step`) rather than a higher wall.
    kerb: bool,
    /// Cell of the face.
    face: usize,
    /// Plain mean height of the road cells just inside the face.
    level: f64,
    /// Found by its roughness ([`texture_edge`]), not by a rise.
    texture: bool,
}

/// Where the road surface resumes behind the wall whose face is cell `face`, when the wall is
/// a median barrier: its observed cells above road `level` span at most `max_median_width`
/// (cells hidden behind it hold no points and do not count: a barrier lower than the sensor
/// shadows the road behind it), and behind them at least [`REFERENCE_LENGTH`] of surface
/// lies at road level — no higher than `min_step` above it (a sidewalk or verge behind a kerb
/// stands higher) and no lower than `max_step` below it (a ditch or embankment). Returns the
/// first cell of that surface.
fn far_side(z: &[f64], n: &[u32], p: &KerbParams, face: usize, level: f64) -> Option<usize> {
    let cell = p.cell;
    let max_width = (p.max_median_width / cell).round() as usize;
    let reference = ((REFERENCE_LENGTH / cell).round() as usize).max(3);
    let at_road_level = |k: usize| {
        let dz = z[k] - level;
        (-p.max_step..=p.min_step).contains(&dz)
    };
    for k in face + 1..z.len() {
        if n[k] == 0 {
            continue;
        }
        if z[k] - level > p.min_step {
            if k - face > max_width {
                return None;
            }
            continue;
        }
        if !at_road_level(k) {
            return None;
        }
        // The surface behind must stay at road level for a reference length.
        let window = k..(k + reference).min(z.len());
        let observed: Vec<usize> = window.clone().filter(|&j| n[j] > 0).collect();
        if observed.len() >= 3 && observed.iter().all(|&j| at_road_level(j)) {
            return Some(k);
        }
        return None;
    }
    None
}

/// The first edge outward from cell `start`.
///
/// A candidate rise must clear `min_step` and also stand out of the noise: four standard errors
/// of the difference between the high side's mean and the fitted road plane, with the noise
/// measured from the plane fit's residuals — sparse profiles (a point or two per cell) would
/// otherwise show 5 cm "kerbs" by chance.
fn edge_from(z: &[f64], n: &[u32], p: &KerbParams, start: usize) -> Option<Edge> {
    let cell = p.cell;
    let gap = ((p.step_width / cell).round() as usize).max(1);
    let reference = ((REFERENCE_LENGTH / cell).round() as usize).max(3);
    let line_at = |fit: (f64, f64), k: usize| fit.0 + fit.1 * (k as f64 + 0.5) * cell;
    for k in (start + reference + gap)..z.len() {
        if z[k].is_nan() {
            continue;
        }
        // Point-weighted least-squares line through the road cells just inside the candidate.
        let inside = (k + 1 - gap - reference)..(k + 1 - gap);
        let (mut cells, mut w, mut sx, mut sy, mut sxx, mut sxy, mut syy) = (0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for j in inside.clone().filter(|&j| n[j] > 0) {
            let (x, v, wj) = ((j as f64 + 0.5) * cell, z[j], n[j] as f64);
            cells += 1;
            w += wj;
            sx += wj * x;
            sy += wj * v;
            sxx += wj * x * x;
            sxy += wj * x * v;
            syy += wj * v * v;
        }
        if cells < 3 {
            continue;
        }
        let det = w * sxx - sx * sx;
        let slope =
            if det > 1e-12 { ((w * sxy - sx * sy) / det).clamp(-MAX_CROSS_SLOPE, MAX_CROSS_SLOPE) } else { 0.0 };
        let fit = ((sy - slope * sx) / w, slope);
        if z[k] - line_at(fit, k) < p.min_step {
            continue;
        }
        // The high side must persist over the next step_width: its pooled mean above the plane.
        let (mut hw, mut hsum, mut hx, mut hz) = (0.0, 0.0, 0.0, 0.0);
        for j in (k..(k + gap).min(z.len())).filter(|&j| n[j] > 0) {
            hw += n[j] as f64;
            hsum += n[j] as f64 * (z[j] - line_at(fit, j));
            hx += n[j] as f64 * (j as f64 + 0.5) * cell;
            hz += n[j] as f64 * z[j];
        }
        let (rise, hx) = (hsum / hw, hx / hw);
        // Guard against a plane tilted by a few noisy cells: the high side must also stand
        // above the plain mean of the road cells by half a step.
        if hz / hw - sy / w < 0.5 * p.min_step {
            continue;
        }
        // Point noise from the fit: a cell mean of n points scatters by sigma/sqrt(n), so the
        // point-weighted mean squared residual is about cells * sigma^2 / w.
        let residual = (syy - 2.0 * fit.0 * sy - 2.0 * fit.1 * sxy
            + fit.0 * fit.0 * w
            + 2.0 * fit.0 * fit.1 * sx
            + fit.1 * fit.1 * sxx)
            / w;
        let sigma = (residual.max(0.0) * w / (cells as f64 - 2.0).max(1.0)).sqrt().max(MIN_POINT_NOISE);
        // Standard error of (high-side mean − plane extrapolated there): the plane's
        // prediction error grows with the distance from the fitted cells' centre.
        let spread = (sxx - sx * sx / w).max(1e-12);
        let lever = hx - sx / w;
        let noise = sigma * (1.0 / hw + 1.0 / w + lever * lever / spread).sqrt();
        if rise < p.min_step || rise < 4.0 * noise {
            continue;
        }
        // Locate the face: the first cell after the road that is partly up, with the fraction
        // of it that is up interpolated from its mean height.
        let first = (k + 1 - gap..=k).find(|&j| n[j] > 0 && z[j] - line_at(fit, j) > 0.1 * rise).unwrap_or(k);
        let up = ((z[first] - line_at(fit, first)) / rise).clamp(0.0, 1.0);
        return Some(Edge {
            distance: (first as f64 + 1.0 - up) * cell,
            kerb: rise <= p.max_step,
            face: first,
            level: sy / w,
            texture: false,
        });
    }
    None
}

/// Median filter (window in bins) over the detections, then linear bridging of gaps up to
/// `max_gap_bins`, then the fallback; with, per bin, whether it was not the fallback.
fn smooth_side(raw: &[Option<f64>], window: usize, max_gap_bins: usize, fallback: f64) -> (Vec<f64>, Vec<bool>) {
    let half = window / 2;
    let filtered: Vec<Option<f64>> = (0..raw.len())
        .into_par_iter()
        .map_init(Vec::new, |buf: &mut Vec<f64>, i| {
            raw[i]?;
            buf.clear();
            buf.extend(raw[i.saturating_sub(half)..(i + half + 1).min(raw.len())].iter().flatten());
            median(buf)
        })
        .collect();
    let mut out = vec![fallback; raw.len()];
    let mut seen = vec![false; raw.len()];
    let mut last: Option<(usize, f64)> = None;
    for i in 0..raw.len() {
        if let Some(v) = filtered[i] {
            out[i] = v;
            seen[i] = true;
            if let Some((j, w)) = last
                && i - j > 1
                && i - j - 1 <= max_gap_bins
            {
                for (g, slot) in out.iter_mut().enumerate().take(i).skip(j + 1) {
                    *slot = w + (v - w) * (g - j) as f64 / (i - j) as f64;
                    seen[g] = true;
                }
            }
            last = Some((i, v));
        }
    }
    (out, seen)
}

/// Median bands along track: a bin keeps a band when most of the bins with data in the
/// window around it crossed one (isolated crossings, or isolated failures to cross, are
/// outvoted), with the window's median inner and outer distances.
fn smooth_medians(raw: &[Option<(f64, f64)>], has_data: &[bool], window: usize) -> Vec<Option<(f64, f64)>> {
    let half = window / 2;
    (0..raw.len())
        .into_par_iter()
        .map(|i| {
            let range = i.saturating_sub(half)..(i + half + 1).min(raw.len());
            let with_data = range.clone().filter(|&j| has_data[j]).count();
            let (mut inner, mut outer): (Vec<f64>, Vec<f64>) = raw[range].iter().flatten().copied().unzip();
            if inner.is_empty() || 2 * inner.len() <= with_data {
                return None;
            }
            Some((median(&mut inner)?, median(&mut outer)?))
        })
        .collect()
}

/// Projections of the ground points onto the track: (station, offset) in f32, NaN for others.
pub fn project_ground(cloud: &PointCloud, track: &TrackIndex) -> Vec<[f32; 2]> {
    ground_coords(cloud, |i| {
        let t = track.project_cloud_point(&cloud.xyz[i], cloud.origin);
        [t.station, t.offset]
    })
}

/// [`project_ground`] from each point's `[station, offset]` (`coord(i)`, e.g. a projection
/// computed once for a whole chain of stages); asked only for ground points.
pub fn ground_coords(cloud: &PointCloud, coord: impl Fn(usize) -> [f64; 2] + Sync) -> Vec<[f32; 2]> {
    cloud
        .xyz
        .par_iter()
        .zip(cloud.classification.par_iter())
        .enumerate()
        .map(|(i, (p, &c))| {
            if !is_ground(c) || !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite()) {
                return [f32::NAN; 2];
            }
            let t = coord(i);
            [t[0] as f32, t[1] as f32]
        })
        .collect()
}

/// Finds the road edges of `cloud`'s ground points along `track`; `None` when no ground point
/// lies within `max_half_width` of the track.
/// `coords` are the points' track coordinates from [`project_ground`].
pub fn find_edges(cloud: &PointCloud, coords: &[[f32; 2]], p: &KerbParams) -> Result<Option<RoadEdges>> {
    let half = p.max_half_width;
    let (lo, hi) = coords
        .par_iter()
        .filter(|c| !c[0].is_nan() && c[1].abs() < half as f32)
        .fold(|| (f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), c| (lo.min(c[0] as f64), hi.max(c[0] as f64)))
        .reduce(|| (f64::INFINITY, f64::NEG_INFINITY), |a, b| (a.0.min(b.0), a.1.max(b.1)));
    if lo > hi {
        return Ok(None);
    }
    let bins_f = ((hi - lo) / p.station_bin).floor() + 1.0;
    let ncell = (half / p.cell).ceil().max(1.0);
    if bins_f * 2.0 * ncell > MAX_PROFILE_CELLS as f64 {
        return Err(Error::option(
            "stage `kerb`",
            "station_bin",
            format!(
                "the ground spans {:.0} m along the trajectory, which needs {:.0} profile cells at station_bin {} m and cell {} m (limit {MAX_PROFILE_CELLS}); coarsen them or process the survey in tiles",
                hi - lo,
                bins_f * 2.0 * ncell,
                p.station_bin,
                p.cell
            ),
        ));
    }
    let (bins, ncell) = (bins_f as usize, ncell as usize);
    let cell_of = |c: &[f32; 2]| -> Option<(usize, usize)> {
        if c[0].is_nan() {
            return None;
        }
        let k = (c[1].abs() as f64 / p.cell) as usize;
        if k >= ncell {
            return None;
        }
        let b = (((c[0] as f64 - lo) / p.station_bin) as usize).min(bins - 1);
        let side = usize::from(c[1] < 0.0);
        Some((b, (b * 2 + side) * ncell + k))
    };
    let sums: Vec<AtomicI64> = (0..bins * 2 * ncell).map(|_| AtomicI64::new(0)).collect();
    let counts: Vec<AtomicU32> = (0..bins * 2 * ncell).map(|_| AtomicU32::new(0)).collect();
    coords.par_iter().zip(cloud.xyz.par_iter()).for_each(|(c, xyz)| {
        if let Some((_, i)) = cell_of(c) {
            sums[i].fetch_add((xyz[2] as f64 * Z_UNITS).round() as i64, Ordering::Relaxed);
            counts[i].fetch_add(1, Ordering::Relaxed);
        }
    });
    let means: Vec<f64> = (0..bins * 2 * ncell)
        .into_par_iter()
        .map(|i| {
            let n = counts[i].load(Ordering::Relaxed);
            if n == 0 { f64::NAN } else { sums[i].load(Ordering::Relaxed) as f64 / Z_UNITS / n as f64 }
        })
        .collect();
    drop(sums);
    // Second pass: each point's height about its cell mean (r) against its station about the
    // bin centre (u), for the cell's spread of heights after removing the along-track grade.
    let moments: Vec<[AtomicI64; 4]> = (0..bins * 2 * ncell).map(|_| Default::default()).collect();
    coords.par_iter().zip(cloud.xyz.par_iter()).for_each(|(c, xyz)| {
        if let Some((b, i)) = cell_of(c) {
            let u = ((c[0] as f64 - lo - (b as f64 + 0.5) * p.station_bin) * Z_UNITS).round() as i64;
            let r = ((xyz[2] as f64 - means[i]) * Z_UNITS).round() as i64;
            let m = &moments[i];
            m[0].fetch_add(u, Ordering::Relaxed);
            m[1].fetch_add(u * u, Ordering::Relaxed);
            m[2].fetch_add(u * r, Ordering::Relaxed);
            m[3].fetch_add(r * r, Ordering::Relaxed);
        }
    });
    // Detect per (bin, side) in parallel; side 0 is the left (positive offsets).
    let detections: Vec<(bool, Detection)> = (0..bins * 2)
        .into_par_iter()
        .map_init(
            || Profile::empty(ncell),
            |prof, bs| {
                let mut any = false;
                for k in 0..ncell {
                    let i = bs * ncell + k;
                    let n = counts[i].load(Ordering::Relaxed);
                    any |= n > 0;
                    let m = moments[i].each_ref().map(|a| a.load(Ordering::Relaxed) as f64);
                    prof.set(k, n, means[i], cell_spread(n, m));
                }
                let cross = if bs % 2 == 0 { p.median_left } else { p.median_right };
                (any, if any { first_edge(prof, p, cross) } else { Detection::default() })
            },
        )
        .collect();
    let side = |s: usize| {
        let raw: Vec<Option<f64>> = (0..bins).map(|b| detections[b * 2 + s].1.edge.map(|d| d.0)).collect();
        let data: Vec<bool> = (0..bins).map(|b| detections[b * 2 + s].0).collect();
        let kerbs = (0..bins).filter(|b| matches!(detections[b * 2 + s].1.edge, Some((_, true)))).count();
        let medians: Vec<Option<(f64, f64)>> = (0..bins).map(|b| detections[b * 2 + s].1.median).collect();
        (raw, data, kerbs, medians)
    };
    let (raw_left, has_data_left, kerbs_left, medians_left) = side(0);
    let (raw_right, has_data_right, kerbs_right, medians_right) = side(1);
    let window = ((p.smooth_length / p.station_bin).round() as usize).max(1);
    let median_left = smooth_medians(&medians_left, &has_data_left, window);
    let median_right = smooth_medians(&medians_right, &has_data_right, window);
    let max_gap_bins = (p.max_gap / p.station_bin).floor() as usize;
    let (left, seen_left) = smooth_side(&raw_left, window, max_gap_bins, half);
    let (right, seen_right) = smooth_side(&raw_right, window, max_gap_bins, half);
    Ok(Some(RoadEdges {
        station0: lo,
        bin: p.station_bin,
        left,
        right,
        seen_left,
        seen_right,
        raw_left,
        raw_right,
        has_data_left,
        has_data_right,
        kerbs_left,
        kerbs_right,
        median_left,
        median_right,
    }))
}

/// One plan cell of [`follow_road`]: its ground points' count, mean height and height spread
/// about a plane through them (log-variance and its sampling variance, as [`Profile::set`]).
#[derive(Clone, Copy)]
struct PlanCell {
    /// Row-major index in the station × offset raster.
    index: usize,
    n: u32,
    z: f64,
    log_var: f64,
    log_var_var: f64,
    /// Most of its points are road surface by the cross-sections' edges, on a side whose
    /// edge was seen: the fallback width is no evidence of road surface (where a row of
    /// parked cars hides the kerb, it takes in the sidewalk behind them).
    seed: bool,
}

/// The state of a plan cell while the carriageway is followed: not reached yet, road, off
/// the road level (an island, a kerb, a sidewalk above it), or not followed for its texture.
const UNSEEN: u8 = 0;
const ROAD: u8 = 1;
const OFF_LEVEL: u8 = 2;
const ROUGH: u8 = 3;

/// Per ground point, whether [`follow_road`] reached it: road surface joined to the carriageway
/// that the cross-sections' `edges` leave out (`false` for every other point).
///
/// The ground within `max_half_width` of the track is rasterised into square plan cells of
/// [`FOLLOW_CELL`] in track coordinates; the cells most of whose points lie between the edges
/// are the carriageway, and it grows breadth-first (8 neighbours) into a cell when
/// - its mean height lies within half of `min_step` of the plane fitted to the road cells
///   within [`FOLLOW_REFERENCE`] of it (gradient clamped to [`MAX_CROSS_SLOPE`]): a kerb, an
///   island or a driveway's ramp is a break, a side road's grade is not; and
/// - with `rough_ratio` > 0, the surface around it (the cells not yet road within
///   [`FOLLOW_ROUGH_RADIUS`]) is not rougher than that road by `rough_ratio` in σ: paving,
///   grass and gravel behind a kerb lower than half of `min_step` stay out. Without enough
///   cells with a spread to tell, the cell is not followed (a sparse scan keeps the
///   cross-sections' answer).
///
/// Cells are decided once, in breadth-first order from the carriageway (seeds in raster
/// order), so the result is deterministic.
pub fn follow_road(cloud: &PointCloud, coords: &[[f32; 2]], edges: &RoadEdges, p: &KerbParams) -> Result<Vec<bool>> {
    let half = p.max_half_width;
    let g = FOLLOW_CELL;
    let n_points = coords.len();
    let lo = edges.station0;
    let hi = lo + edges.left.len() as f64 * edges.bin;
    let rows = ((hi - lo) / g).ceil().max(1.0);
    let cols = (2.0 * half / g).ceil().max(1.0);
    if rows * cols > MAX_PROFILE_CELLS as f64 {
        return Err(Error::option(
            "stage `kerb`",
            "follow_road",
            format!(
                "following the road in plan over {:.0} m along the trajectory needs {:.0} cells of {g} m (limit {MAX_PROFILE_CELLS}); turn it off or process the survey in tiles",
                hi - lo,
                rows * cols
            ),
        ));
    }
    let (rows, cols) = (rows as usize, cols as usize);
    let cell_of = |c: &[f32; 2]| -> Option<usize> {
        if c[0].is_nan() || c[1].abs() as f64 >= half {
            return None;
        }
        let r = (((c[0] as f64 - lo) / g).floor().max(0.0) as usize).min(rows - 1);
        let k = (((c[1] as f64 + half) / g).floor().max(0.0) as usize).min(cols - 1);
        Some(r * cols + k)
    };
    // Points sorted by cell (ties by index: the order, and every sum below, is deterministic).
    let mut order: Vec<(u32, u32)> =
        coords.par_iter().enumerate().filter_map(|(i, c)| cell_of(c).map(|k| (k as u32, i as u32))).collect();
    order.par_sort_unstable();
    let mut starts: Vec<usize> = (0..order.len()).filter(|&j| j == 0 || order[j].0 != order[j - 1].0).collect();
    starts.push(order.len());
    let cells: Vec<PlanCell> = starts
        .par_windows(2)
        .map(|w| {
            let pts = &order[w[0]..w[1]];
            let index = pts[0].0 as usize;
            let (r, k) = (index / cols, index % cols);
            let (cu, cv) = (lo + (r as f64 + 0.5) * g, -half + (k as f64 + 0.5) * g);
            let n = pts.len() as f64;
            let (mut su, mut sv, mut sz) = (0.0, 0.0, 0.0);
            let mut road = 0usize;
            for &(_, i) in pts {
                let (c, z) = (coords[i as usize], cloud.xyz[i as usize][2] as f64);
                su += c[0] as f64 - cu;
                sv += c[1] as f64 - cv;
                sz += z;
                let (t, o) = (c[0] as f64, c[1] as f64);
                road += usize::from(edges.is_road(t, o) && edges.seen(t, o));
            }
            let (mu, mv, mz) = (su / n, sv / n, sz / n);
            let (mut uu, mut uv, mut vv, mut uz, mut vz, mut zz) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
            for &(_, i) in pts {
                let c = coords[i as usize];
                let (u, v, z) = (c[0] as f64 - cu - mu, c[1] as f64 - cv - mv, cloud.xyz[i as usize][2] as f64 - mz);
                uu += u * u;
                uv += u * v;
                vv += v * v;
                uz += u * z;
                vz += v * z;
                zz += z * z;
            }
            // The spread about a plane through the cell's points (its grade is no roughness);
            // about their mean when they do not span the cell in both directions.
            let det = uu * vv - uv * uv;
            let (rss, dof) = if n >= 4.0 && det > 1e-8 * n * n {
                let (a, b) = ((vv * uz - uv * vz) / det, (uu * vz - uv * uz) / det);
                ((zz - a * uz - b * vz).max(0.0), n - 3.0)
            } else {
                (zz, n - 1.0)
            };
            let (log_var, log_var_var) = log_variance(rss, dof);
            PlanCell { index, n: pts.len() as u32, z: mz, log_var, log_var_var, seed: 2 * road > pts.len() }
        })
        .collect();
    // Raster index → cell.
    let mut at = vec![u32::MAX; rows * cols];
    for (j, c) in cells.iter().enumerate() {
        at[c.index] = j as u32;
    }
    let mut state: Vec<u8> = cells.iter().map(|c| if c.seed { ROAD } else { UNSEEN }).collect();
    // The carriageway's roughness each road cell carries: its own spread on the carriageway the
    // profiles found, inherited (the median around it) by the cells followed from there. Once
    // the front had crept onto a sidewalk, the sidewalk around it would be its own reference.
    let mut anchor: Vec<f64> = cells.iter().map(|c| if c.seed { c.log_var } else { f64::NAN }).collect();
    let mut anchors: Vec<f64> = Vec::new();
    let mut queue: std::collections::VecDeque<u32> =
        (0..cells.len() as u32).filter(|&j| cells[j as usize].seed).collect();
    let reach = (FOLLOW_REFERENCE / g).ceil() as isize;
    let seed_reach = (FOLLOW_CARRIAGEWAY / g).ceil() as isize;
    let mut carriageway: Vec<(f64, f64, f64, f64)> = Vec::new();
    let rough_reach = (FOLLOW_ROUGH_RADIUS / g).ceil() as isize;
    let min_contrast = 2.0 * p.rough_ratio.max(1.0).ln();
    let tolerance = 0.5 * p.min_step;
    let mut reference: Vec<(f64, f64, f64, f64)> = Vec::new();
    let (mut rough_ref, mut rough_out, mut buf) = (Vec::new(), Vec::new(), Vec::new());
    while let Some(a) = queue.pop_front() {
        let ia = cells[a as usize].index;
        let (ra, ka) = ((ia / cols) as isize, (ia % cols) as isize);
        for (dr, dk) in [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)] {
            let (r, k) = (ra + dr, ka + dk);
            if r < 0 || k < 0 || r >= rows as isize || k >= cols as isize {
                continue;
            }
            let b = at[r as usize * cols + k as usize];
            if b == u32::MAX || state[b as usize] != UNSEEN {
                continue;
            }
            // The road around the candidate: its cells' positions, heights and weights, and
            // their spreads; the candidate's surroundings that are not road yet.
            reference.clear();
            rough_ref.clear();
            rough_out.clear();
            anchors.clear();
            for rr in (r - reach).max(0)..=(r + reach).min(rows as isize - 1) {
                for kk in (k - reach).max(0)..=(k + reach).min(cols as isize - 1) {
                    let (du, dv) = ((rr - r) as f64, (kk - k) as f64);
                    let d2 = du * du + dv * dv;
                    if d2 > (reach * reach) as f64 {
                        continue;
                    }
                    let j = at[rr as usize * cols + kk as usize];
                    if j == u32::MAX {
                        continue;
                    }
                    let c = &cells[j as usize];
                    if state[j as usize] == ROAD {
                        reference.push((du * g, dv * g, c.z, c.n as f64));
                        if !c.log_var.is_nan() {
                            rough_ref.push((c.log_var, c.log_var_var));
                        }
                        if !anchor[j as usize].is_nan() {
                            anchors.push(anchor[j as usize]);
                        }
                    } else if d2 <= (rough_reach * rough_reach) as f64
                        && state[j as usize] != OFF_LEVEL
                        && !c.log_var.is_nan()
                    {
                        // Cells off the road level are no texture of this surface: the cells
                        // straddling an island's or a kerb's face spread by its height.
                        rough_out.push((c.log_var, c.log_var_var));
                    }
                }
            }
            let level = road_plane_at(&reference);
            let cb = &cells[b as usize];
            let mut road = matches!(level, Some(z) if (cb.z - z).abs() <= tolerance);
            if road {
                // The carriageway nearby, if any, is at the same level: a surface reached over
                // a gentle ramp (a driveway's) that stands a kerb above it is a sidewalk.
                carriageway.clear();
                for rr in (r - seed_reach).max(0)..=(r + seed_reach).min(rows as isize - 1) {
                    for kk in (k - seed_reach).max(0)..=(k + seed_reach).min(cols as isize - 1) {
                        let (du, dv) = ((rr - r) as f64, (kk - k) as f64);
                        if du * du + dv * dv > (seed_reach * seed_reach) as f64 {
                            continue;
                        }
                        let j = at[rr as usize * cols + kk as usize];
                        if j != u32::MAX && cells[j as usize].seed {
                            let c = &cells[j as usize];
                            carriageway.push((du * g, dv * g, c.z, c.n as f64));
                        }
                    }
                }
                if let Some(z) = road_plane_at(&carriageway) {
                    road = (cb.z - z).abs() <= tolerance;
                }
            }
            let level_ok = road;
            let inherited = median(&mut anchors);
            if road && p.rough_ratio > 0.0 {
                // No rougher than the road around it, nor than the carriageway it came from.
                road = match (pooled_roughness(&rough_ref, &mut buf), pooled_roughness(&rough_out, &mut buf), inherited)
                {
                    (Some(inside), Some(outside), Some(inherited)) => {
                        outside.0 - inside.0 < min_contrast && outside.0 - inherited < min_contrast
                    }
                    _ => false,
                };
            }
            anchor[b as usize] = inherited.unwrap_or(f64::NAN);
            state[b as usize] = match (level_ok, road) {
                (_, true) => ROAD,
                (true, false) => ROUGH,
                (false, _) => OFF_LEVEL,
            };
            if road {
                queue.push_back(b);
            }
        }
    }
    let mut followed = vec![false; n_points];
    for (c, w) in cells.iter().zip(starts.windows(2)) {
        if !c.seed && state[at[c.index] as usize] == ROAD {
            for &(_, i) in &order[w[0]..w[1]] {
                followed[i as usize] = true;
            }
        }
    }
    Ok(followed)
}

/// The height at the origin of the point-weighted plane through `cells` (position along and
/// across the track relative to the candidate, mean height, points), its gradient clamped to
/// [`MAX_CROSS_SLOPE`]; `None` with fewer than [`MIN_FOLLOW_REFERENCE`] cells.
fn road_plane_at(cells: &[(f64, f64, f64, f64)]) -> Option<f64> {
    if cells.len() < MIN_FOLLOW_REFERENCE {
        return None;
    }
    let w: f64 = cells.iter().map(|c| c.3).sum();
    let (mu, mv, mz) = cells.iter().fold((0.0, 0.0, 0.0), |s, c| (s.0 + c.3 * c.0, s.1 + c.3 * c.1, s.2 + c.3 * c.2));
    let (mu, mv, mz) = (mu / w, mv / w, mz / w);
    let (mut uu, mut uv, mut vv, mut uz, mut vz) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(u, v, z, n) in cells {
        let (u, v, z) = (u - mu, v - mv, z - mz);
        uu += n * u * u;
        uv += n * u * v;
        vv += n * v * v;
        uz += n * u * z;
        vz += n * v * z;
    }
    let det = uu * vv - uv * uv;
    let (mut a, mut b) = if det > 1e-9 * w * w {
        ((vv * uz - uv * vz) / det, (uu * vz - uv * uz) / det)
    } else if uu + vv > 0.0 {
        // The cells lie on a line: the gradient along it only.
        let t = (uz + vz) / (uu + vv);
        (t * uu / (uu + vv), t * vv / (uu + vv))
    } else {
        (0.0, 0.0)
    };
    let slope = a.hypot(b);
    if slope > MAX_CROSS_SLOPE {
        (a, b) = (a * MAX_CROSS_SLOPE / slope, b * MAX_CROSS_SLOPE / slope);
    }
    Some(mz - a * mu - b * mv)
}

/// Scratch space of a roughness: the cells' (log-variance, its variance) and their values.
#[derive(Default)]
struct RoughBuf {
    cells: Vec<(f64, f64)>,
    values: Vec<f64>,
}

/// The roughness of a set of cells, (log-variance, its sampling variance) each: a weighted
/// mean of the log-variances, each winsorised to [`WINSOR_SE`] of its own standard error about
/// their median (one cell holding a stray return, a kerb face or a pole's foot does not make a
/// metre rough), and the variance of that mean. `None` with fewer than [`MIN_ROUGH_CELLS`].
fn pooled_roughness(cells: &[(f64, f64)], values: &mut Vec<f64>) -> Option<(f64, f64)> {
    if cells.len() < MIN_ROUGH_CELLS {
        return None;
    }
    values.clear();
    values.extend(cells.iter().map(|c| c.0));
    let mid = median(values)?;
    let (mut sum, mut weight) = (0.0, 0.0);
    for &(v, var) in cells {
        let lim = WINSOR_SE * var.sqrt();
        let w = 1.0 / var;
        sum += w * v.clamp(mid - lim, mid + lim);
        weight += w;
    }
    Some((sum / weight, 1.0 / weight))
}

/// Unbiased ln(σ²) of heights with residual sum of squares `rss` on `dof` degrees of freedom,
/// σ floored at [`MIN_POINT_NOISE`], and its sampling variance; (NaN, 0) without freedom.
fn log_variance(rss: f64, dof: f64) -> (f64, f64) {
    if dof <= 0.0 {
        return (f64::NAN, 0.0);
    }
    // E[ln(χ²_d / d)] = ψ(d/2) − ln(d/2) ≈ −1/d − 1/(3d²); Var = ψ'(d/2) ≈ 2/d + 2/d².
    let floor = MIN_POINT_NOISE * MIN_POINT_NOISE;
    ((rss / dof).max(floor).ln() + 1.0 / dof + 1.0 / (3.0 * dof * dof), 2.0 / dof + 2.0 / (dof * dof))
}

impl Step for Kerb {
    fn info(&self) -> &'static StepInfo {
        &INFO
    }

    fn run(&self, input: StepInput<'_>, options: &Options) -> Result<(PointCloud, StepReport)> {
        self.run_projected(input, None, options)
    }
}

impl Kerb {
    /// [`Step::run`] with the ground points' track coordinates when they are already known
    /// (`coords`, as [`ground_coords`] gives them; `None`: projected here).
    pub fn run_projected(
        &self,
        input: StepInput<'_>,
        coords: Option<Vec<[f32; 2]>>,
        options: &Options,
    ) -> Result<(PointCloud, StepReport)> {
        let track = input.track.ok_or_else(|| {
            Error::usage(
                "stage `kerb` needs the vehicle trajectory to search outward from (give --trajectory TRAJ.csv)",
            )
        })?;
        if options.f64("min_step") >= options.f64("max_step") {
            return Err(Error::option(
                "stage `kerb`",
                "min_step",
                format!("min_step {} must be below max_step {}", options.f64("min_step"), options.f64("max_step")),
            ));
        }
        let p = KerbParams::from_options(options);
        let mut cloud = input.cloud;
        cloud.classification.resize(cloud.xyz.len(), class::UNCLASSIFIED);
        let points_in = cloud.len();
        let coords = coords.unwrap_or_else(|| project_ground(&cloud, track));
        let edges = find_edges(&cloud, &coords, &p)?;
        let followed = match &edges {
            Some(e) if p.follow_road => follow_road(&cloud, &coords, e, &p)?,
            _ => Vec::new(),
        };
        let followed_points = followed.iter().filter(|f| **f).count();
        let road_points = match &edges {
            Some(e) => cloud
                .classification
                .par_iter_mut()
                .zip(coords.par_iter())
                .enumerate()
                .map(|(i, (c, t))| {
                    if t[0].is_nan() {
                        return 0;
                    }
                    let road = e.is_road(t[0] as f64, t[1] as f64) || followed.get(i).copied().unwrap_or(false);
                    *c = if road { class::ROAD_SURFACE } else { class::GROUND };
                    usize::from(road)
                })
                .sum(),
            None => {
                // No ground near the track: nothing is road surface.
                cloud.classification.par_iter_mut().for_each(|c| {
                    if *c == class::ROAD_SURFACE {
                        *c = class::GROUND;
                    }
                });
                0
            }
        };
        drop(coords);
        if p.drop_outside {
            let keep: Vec<bool> = cloud.classification.par_iter().map(|c| *c == class::ROAD_SURFACE).collect();
            cloud = cloud.filtered(&keep);
        }
        let fraction = |kerbs: usize, data: &[bool]| {
            let with_data = data.iter().filter(|d| **d).count();
            if with_data == 0 { 0.0 } else { kerbs as f64 / with_data as f64 }
        };
        let mut figures = vec![("road_points".to_string(), road_points as f64)];
        if let Some(e) = &edges {
            let bins_with_data: Vec<usize> =
                (0..e.left.len()).filter(|&b| e.has_data_left[b] || e.has_data_right[b]).collect();
            let mean_width = if bins_with_data.is_empty() {
                0.0
            } else {
                bins_with_data.iter().map(|&b| e.left[b] + e.right[b]).sum::<f64>() / bins_with_data.len() as f64
            };
            figures.push(("kerb_found_left".into(), fraction(e.kerbs_left, &e.has_data_left)));
            figures.push(("kerb_found_right".into(), fraction(e.kerbs_right, &e.has_data_right)));
            figures.push(("mean_width".into(), mean_width));
            figures.push(("stations".into(), e.left.len() as f64));
            figures.push(("followed_points".into(), followed_points as f64));
        } else {
            figures.extend([
                ("kerb_found_left".into(), 0.0),
                ("kerb_found_right".into(), 0.0),
                ("mean_width".into(), 0.0),
                ("stations".into(), 0.0),
                ("followed_points".into(), 0.0),
            ]);
        }
        let report = StepReport { points_in, points_out: cloud.len(), figures };
        Ok((cloud, report))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cross-section profile from a height function over 0..20 m (NaN: no ground point),
    /// 8 points a cell with 1 cm of height spread.
    fn profile(height: impl Fn(f64) -> f64) -> Profile {
        rough_profile(height, |_| 0.01, 8)
    }

    /// [`profile`] with the height spread (σ, m) a function of the distance too, `points` a cell.
    fn rough_profile(height: impl Fn(f64) -> f64, sigma: impl Fn(f64) -> f64, points: u32) -> Profile {
        let cell = 0.1;
        let mut prof = Profile::empty(200);
        for k in 0..200 {
            let d = (k as f64 + 0.5) * cell;
            let h = height(d);
            let n = if h.is_nan() { 0 } else { points };
            let dof = (n as f64 - 2.0).max(0.0);
            prof.set(k, n, h, (sigma(d).powi(2) * dof, dof));
        }
        prof
    }

    fn params(cross: bool) -> KerbParams {
        KerbParams { median_left: cross, max_half_width: 20.0, ..KerbParams::default() }
    }

    /// Road with 2 % crossfall from the track; a barrier foot at 6.2-6.5 m (the ground points
    /// CSF keeps on its face), its shadow to 11 m, the other carriageway at road level beyond.
    fn divided(d: f64) -> f64 {
        match d {
            d if d < 6.2 => -0.02 * d,
            d if d < 6.5 => 0.2,
            d if d < 11.0 => f64::NAN,
            d => -0.124 - 0.02 * (d - 11.0),
        }
    }

    #[test]
    fn a_median_barrier_is_searched_past_and_is_not_road() {
        let prof = profile(divided);
        let stop = first_edge(&prof, &params(false), false);
        let (edge, _) = stop.edge.expect("barrier found");
        assert!((edge - 6.2).abs() < 0.15, "edge {edge}");
        assert_eq!(stop.median, None);
        let past = first_edge(&prof, &params(true), true);
        // No edge beyond the other carriageway: the road runs to the end of the search.
        assert_eq!(past.edge.map(|e| e.0), Some(20.0));
        let (inner, outer) = past.median.expect("median");
        assert!((inner - 6.2).abs() < 0.15 && (outer - 11.0).abs() < 0.15, "median {inner}..{outer}");
    }

    #[test]
    fn a_kerb_with_a_sidewalk_or_a_lip_is_not_a_median() {
        // Kerb at 7 m, sidewalk 15 cm up beyond it: the sidewalk is no road level.
        let prof = profile(|d| if d < 7.0 { -0.02 * d } else { -0.14 + 0.15 });
        let e = first_edge(&prof, &params(true), true);
        assert!((e.edge.unwrap().0 - 7.0).abs() < 0.15 && e.median.is_none(), "{e:?}");
        // A 20 cm lip at 8.2 m (the foot of a parked car kept as ground) with road right behind
        // it is no edge on either side, and no median; the kerb at 12 m is.
        let prof = profile(|d| match d {
            d if (8.2..8.4).contains(&d) => 0.2,
            d if d >= 12.0 => 0.15,
            _ => 0.0,
        });
        for cross in [false, true] {
            let e = first_edge(&prof, &params(cross), cross);
            assert!(e.median.is_none() && (e.edge.unwrap().0 - 12.0).abs() < 0.15, "{e:?}");
        }
        // A wall wider than max_median_width (a 3 m raised island) ends the road.
        let prof = profile(|d| if (6.0..9.0).contains(&d) { 0.5 } else { 0.0 });
        let e = first_edge(&prof, &params(true), true);
        assert!(e.median.is_none() && (e.edge.unwrap().0 - 6.0).abs() < 0.15, "{e:?}");
    }

    /// Road height spread falling outward as range noise turns horizontal (1.5 cm under the
    /// scanner, 0.4 cm at 8 m and beyond).
    fn road_sigma(d: f64) -> f64 {
        (0.015 - 0.0014 * d).max(0.004)
    }

    #[test]
    fn a_rough_surface_flush_with_the_road_ends_it() {
        // Sidewalk at 7 m, 1 cm above the road (no kerb), 2 cm of spread against the road's
        // 0.6 cm there; 12 points a cell.
        let height = |d: f64| if d < 7.0 { -0.02 * d } else { -0.13 };
        let sigma = |d: f64| if d < 7.0 { road_sigma(d) } else { 0.02 };
        let prof = rough_profile(height, sigma, 12);
        let e = first_edge(&prof, &params(true), true);
        let (edge, kerb) = e.edge.expect("edge");
        assert!((edge - 7.0).abs() <= 0.15 && kerb && e.median.is_none(), "{e:?}");
        // Near the scanner the contrast is smaller (1.3 cm against 2 cm) and still found.
        // 40 points a cell there, as under a survey scanner.
        let prof = rough_profile(|d| if d < 1.5 { 0.0 } else { 0.01 }, |d| if d < 1.5 { 0.013 } else { 0.02 }, 40);
        let e = first_edge(&prof, &params(false), false);
        assert!((e.edge.unwrap().0 - 1.5).abs() <= 0.15, "{e:?}");
        // Off, the same profile has no edge.
        let off = KerbParams { rough_ratio: 0.0, ..params(false) };
        assert_eq!(first_edge(&prof, &off, false).edge, None);
    }

    #[test]
    fn road_spread_falling_outward_spikes_and_narrow_strips_are_no_edge() {
        // Spread falling outward, one cell with a stray return (8 cm) at 4 m, a 30 cm rough
        // gully at 6 m; the kerb at 10 m is the edge.
        let sigma = |d: f64| match d {
            d if (4.0..4.1).contains(&d) => 0.08,
            d if (6.0..6.3).contains(&d) => 0.02,
            d => road_sigma(d),
        };
        let prof = rough_profile(|d| if d < 10.0 { -0.02 * d } else { -0.05 }, sigma, 12);
        let e = first_edge(&prof, &params(false), false);
        assert!((e.edge.unwrap().0 - 10.0).abs() <= 0.15, "{e:?}");
        // Without the kerb there is no edge at all.
        let prof = rough_profile(|d| -0.02 * d, sigma, 12);
        assert_eq!(first_edge(&prof, &params(false), false).edge, None);
    }

    #[test]
    fn road_edges_exclude_the_median_band() {
        let edges = RoadEdges {
            station0: 0.0,
            bin: 1.0,
            left: vec![20.0; 3],
            right: vec![5.0; 3],
            raw_left: vec![None; 3],
            raw_right: vec![None; 3],
            has_data_left: vec![true; 3],
            has_data_right: vec![true; 3],
            kerbs_left: 0,
            kerbs_right: 0,
            median_left: vec![Some((6.2, 11.0)); 3],
            median_right: vec![None; 3],
            seen_left: vec![false; 3],
            seen_right: vec![true; 3],
        };
        assert!(edges.is_road(1.5, 5.0) && edges.is_road(1.5, 15.0) && edges.is_road(1.5, -4.0));
        assert!(!edges.is_road(1.5, 8.0) && !edges.is_road(1.5, -6.0) && !edges.is_road(1.5, 21.0));
    }
}
