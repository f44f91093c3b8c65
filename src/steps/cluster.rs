//! `cluster`: Euclidean clustering (Rusu 2010, as PCL's EuclideanClusterExtraction): points
//! closer than `tolerance` belong to one cluster; clusters outside [min_points, max_points] are
//! dropped. Flood fill over a grid whose cell is the tolerance, so each query looks at 3 x 3
//! cells. Cluster ids follow the smallest point index in each cluster: deterministic.
use super::grid::Grid2;
use super::{OptKind, OptValue, OptionSpec, Options, Step, StepInfo, StepInput, StepReport};
use crate::error::Result;
use crate::model::PointCloud;
use crate::util::union_find_root;

pub struct Cluster;

static OPTIONS: &[OptionSpec] = &[
    OptionSpec {
        name: "tolerance",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.10),
        min: 0.001,
        max: 100.0,
        doc: "Largest distance between neighbouring points of one cluster.",
    },
    OptionSpec {
        name: "min_points",
        kind: OptKind::Int,
        unit: "",
        default: OptValue::Int(10),
        min: 1.0,
        max: 1.0e9,
        doc: "Smallest cluster kept.",
    },
    OptionSpec {
        name: "max_points",
        kind: OptKind::Int,
        unit: "",
        default: OptValue::Int(2_000_000),
        min: 1.0,
        max: 1.0e10,
        doc: "Largest cluster kept.",
    },
    OptionSpec {
        name: "planar",
        kind: OptKind::Bool,
        unit: "",
        default: OptValue::Bool(false),
        min: 0.0,
        max: 1.0,
        doc: "Measure distances in plan (x, y) only, as for paint on a surface with z noise.",
    },
    OptionSpec {
        name: "along_tolerance",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.0),
        min: 0.0,
        max: 100.0,
        doc: "Tolerance along the trajectory when a trajectory is known; 0 = auto: 2.5 x the measured scan-line spacing, at least `tolerance`, at most `max_along`. Profilers leave gaps between scan lines along the track, not across it.",
    },
    OptionSpec {
        name: "max_along",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.35),
        min: 0.001,
        max: 100.0,
        doc: "Upper bound of the automatic along-track tolerance (below the 0.4 m gaps of ladder crosswalks, Art. 185).",
    },
    OptionSpec {
        name: "max_across",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.35),
        min: 0.0,
        max: 100.0,
        doc: "Upper bound of the automatic across-track tolerance when a trajectory is known: per 1 m band of lateral offset, 1.5 x the measured point spacing within scan lines (which grows with range and grazing incidence), at least `tolerance`. 0 = off (`tolerance` everywhere). Below the 0.4 m gaps between crosswalk bars (Art. 185). Where it binds, chunks of one bar across the track (no longer along the track than a 0.6 m bar, end to end within 1.5 x the spacing) are joined again.",
    },
    OptionSpec {
        name: "line_spacing",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.0),
        min: 0.0,
        max: 10.0,
        doc: "Scan-line spacing on the road handed to the features (fill cell, rules' `line_spacing`); 0 = measured from the paint points. Set it for spinning lidars, whose rings run along the track beside the vehicle and fool the measurement.",
    },
];

static INFO: StepInfo = StepInfo {
    name: "cluster",
    summary: "Euclidean clustering with a distance tolerance and min/max cluster sizes",
    reference: "Rusu 2010; seed 000 §2.2.1",
    options: OPTIONS,
};

/// Label for points in no kept cluster.
pub const NOISE: u32 = u32::MAX;

/// Cluster label per point (`NOISE` for dropped points) and the number of clusters.
pub fn euclidean(
    xyz: &[[f32; 3]],
    tolerance: f32,
    min_points: usize,
    max_points: usize,
    planar: bool,
) -> (Vec<u32>, usize) {
    let flat: Vec<[f32; 3]>;
    let pts: &[[f32; 3]] = if planar {
        flat = xyz.iter().map(|p| [p[0], p[1], 0.0]).collect();
        &flat
    } else {
        xyz
    };
    let grid = Grid2::new(pts, tolerance);
    let mut label = vec![NOISE; pts.len()];
    let mut visited = vec![false; pts.len()];
    let mut queue: Vec<u32> = Vec::new();
    let mut members: Vec<u32> = Vec::new();
    let mut next = 0u32;
    for seed in 0..pts.len() {
        if visited[seed] {
            continue;
        }
        visited[seed] = true;
        queue.clear();
        members.clear();
        queue.push(seed as u32);
        while let Some(i) = queue.pop() {
            members.push(i);
            grid.for_each_within(pts, pts[i as usize], tolerance, |j, _| {
                if !visited[j as usize] {
                    visited[j as usize] = true;
                    queue.push(j);
                }
            });
        }
        if members.len() >= min_points && members.len() <= max_points {
            for &m in &members {
                label[m as usize] = next;
            }
            next += 1;
        }
    }
    (label, next as usize)
}

/// Median spacing between scan lines along the track, from the points' stations: within
/// across-track columns of 6 cm (wide enough that every line leaves a point in them at the
/// usual angular steps), consecutive stations of different lines differ by one line step;
/// pairs closer than 1 cm come from the same line.
pub fn line_spacing(stations: &[f64], offsets: &[f64]) -> Option<f64> {
    let mut keyed: Vec<(i64, f64)> =
        offsets.iter().zip(stations).map(|(d, s)| ((d / 0.06).floor() as i64, *s)).collect();
    keyed.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let mut gaps: Vec<f64> = keyed
        .windows(2)
        .filter(|w| w[0].0 == w[1].0)
        .map(|w| w[1].1 - w[0].1)
        .filter(|g| *g > 0.01 && *g < 1.0)
        .collect();
    if gaps.len() < 20 {
        return None;
    }
    let mid = gaps.len() / 2;
    Some(*gaps.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1)
}

/// Width of the lateral-offset bands over which the in-line point spacing is measured (m).
const ACROSS_BAND: f64 = 1.0;
/// A gap up to this many times the typical in-line spacing still joins two points of one
/// marking (a missed return, worn paint).
const ACROSS_FACTOR: f64 = 1.5;
/// Points of one scan line closer than this are one sample for the spacing that joins fragments
/// (m): double echoes, one footprint cut by a voxel boundary; half a 5 cm voxel step (seed 000
/// eq. 2), below any spacing of consecutive voxel centroids.
const COINCIDENT: f64 = 0.025;
/// Pieces of a bar across the track are no longer along the track than the widest transverse
/// bar, 0.60 m (seed 000 Table 1 crosswalk W 0.30-0.60 m; Art. 170 stop line 30-40 cm), plus
/// one scan-line step.
const TRANSVERSE_BAR_MAX: f64 = 0.60;
/// Fewest in-line gaps that make a band's spacing measured; other bands take their nearest
/// measured neighbour's.
const MIN_BAND_GAPS: usize = 10;

/// Median point spacing across the track within scan lines, per band of `ACROSS_BAND` m of
/// lateral offset (index 0 = the band starting at `first_band * ACROSS_BAND`). A rotating
/// profiler's points along one scan line spread with range and, on the road, with grazing
/// incidence: a few centimetres under the vehicle, decimetres at 10-15 m. Points of one line
/// share a station to within a small fraction of the line step, so within one band they fall
/// in one station bucket of half a line step; consecutive offsets in a bucket are the gaps.
/// `None` without a line spacing or without any measured band.
pub fn across_spacing(
    stations: &[f64],
    offsets: &[f64],
    line_spacing: f64,
    coincident: f64,
) -> Option<(i64, Vec<f64>)> {
    if !(line_spacing > 0.0) || stations.is_empty() {
        return None;
    }
    let bucket = 0.5 * line_spacing;
    let mut keyed: Vec<(i64, i64, f64)> = offsets
        .iter()
        .zip(stations)
        .map(|(d, s)| ((d / ACROSS_BAND).floor() as i64, (s / bucket).floor() as i64, *d))
        .collect();
    keyed.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.total_cmp(&b.2)));
    let (first, last) = (keyed[0].0, keyed[keyed.len() - 1].0);
    let n_bands = (last - first + 1) as usize;
    let mut gaps: Vec<Vec<f64>> = vec![Vec::new(); n_bands];
    for w in keyed.windows(2) {
        let g = w[1].2 - w[0].2;
        // Same band, same line; points closer than `coincident` and gaps wider than any
        // in-line spacing (the next marking) say nothing about the spacing.
        if w[0].0 == w[1].0 && w[0].1 == w[1].1 && g > coincident && g < 1.5 {
            gaps[(w[0].0 - first) as usize].push(g);
        }
    }
    let mut spacing: Vec<f64> = gaps
        .iter_mut()
        .map(|g| {
            if g.len() < MIN_BAND_GAPS {
                return f64::NAN;
            }
            let mid = g.len() / 2;
            *g.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1
        })
        .collect();
    let measured: Vec<usize> = (0..n_bands).filter(|b| spacing[*b].is_finite()).collect();
    if measured.is_empty() {
        return None;
    }
    for b in 0..n_bands {
        if !spacing[b].is_finite() {
            let near = *measured.iter().min_by_key(|m| ((**m as i64 - b as i64).abs(), **m)).unwrap();
            spacing[b] = spacing[near];
        }
    }
    Some((first, spacing))
}

/// The in-line spacing of `across_spacing`'s table at lateral `offset` (bands beyond the
/// table take its nearest end's).
pub fn in_line_spacing_at((first_band, per_band): &(i64, Vec<f64>), offset: f64) -> f64 {
    let band = ((offset / ACROSS_BAND).floor() as i64 - first_band).clamp(0, per_band.len() as i64 - 1);
    per_band[band as usize]
}

/// A monotone map of lateral offset in which one isotropic tolerance stands for a tolerance
/// that varies across the track: the offset axis is stretched by `tolerance / local tolerance`
/// band by band (piecewise linear, continuous), so where points are sparse the same warped
/// distance spans more metres.
struct OffsetWarp {
    first_band: i64,
    /// Warped offset at the start of each band, and one past the last.
    starts: Vec<f64>,
    /// `tolerance / local tolerance` per band.
    scale: Vec<f64>,
}

impl OffsetWarp {
    fn new(first_band: i64, local_tolerance: &[f64], tolerance: f64) -> Self {
        let scale: Vec<f64> = local_tolerance.iter().map(|t| tolerance / t).collect();
        let mut starts = Vec::with_capacity(scale.len() + 1);
        let mut w = first_band as f64 * ACROSS_BAND;
        starts.push(w);
        for k in &scale {
            w += k * ACROSS_BAND;
            starts.push(w);
        }
        OffsetWarp { first_band, starts, scale }
    }

    fn apply(&self, offset: f64) -> f64 {
        let band =
            ((offset / ACROSS_BAND).floor() as i64 - self.first_band).clamp(0, self.scale.len() as i64 - 1) as usize;
        let band_start = (band as i64 + self.first_band) as f64 * ACROSS_BAND;
        self.starts[band] + (offset - band_start) * self.scale[band]
    }
}

/// Parameters of clustering in the track frame (the `cluster` stage's options).
#[derive(Debug, Clone, Copy)]
pub struct TrackClusterParams {
    /// Smallest tolerance in any direction (m).
    pub tolerance: f32,
    /// Along-track tolerance (m); 0 = from the measured scan-line spacing.
    pub along: f32,
    /// Upper bound of the automatic along-track tolerance (m).
    pub max_along: f32,
    /// Upper bound of the automatic across-track tolerance (m); 0 = `tolerance` everywhere.
    pub max_across: f32,
    pub min_points: usize,
    pub max_points: usize,
}

impl TrackClusterParams {
    pub fn from_options(o: &Options) -> Self {
        TrackClusterParams {
            tolerance: o.f64("tolerance") as f32,
            along: o.f64("along_tolerance") as f32,
            max_along: o.f64("max_along") as f32,
            max_across: o.f64("max_across") as f32,
            min_points: o.usize("min_points"),
            max_points: o.usize("max_points"),
        }
    }
}

/// Clusters in the track frame: coordinates (station, offset) with the station scaled so one
/// isotropic tolerance gives `tolerance` across and `along` along the track, and the offset
/// warped so the across-track tolerance follows the in-line point spacing band by band.
/// Returns the labels, the cluster count, the along-track tolerance used and the measured
/// scan-line spacing (0 when too few points to tell).
pub fn track_clusters(
    xyz: &[[f32; 3]],
    origin: [f64; 3],
    track: &crate::model::TrackIndex,
    params: &TrackClusterParams,
) -> (Vec<u32>, usize, f32, f32) {
    use rayon::prelude::*;
    let tolerance = params.tolerance;
    let to = track.origin();
    let coords: Vec<(f64, f64)> = xyz
        .par_iter()
        .map(|p| {
            let c = track.project_local([p[0] as f64 + origin[0] - to[0], p[1] as f64 + origin[1] - to[1]]);
            (c.station, c.offset)
        })
        .collect();
    let (s, d): (Vec<f64>, Vec<f64>) = coords.iter().copied().unzip();
    let spacing = line_spacing(&s, &d).unwrap_or(0.0) as f32;
    let along = if params.along > 0.0 {
        params.along
    } else if spacing > 0.0 {
        (2.5 * spacing).clamp(tolerance, params.max_along.max(tolerance))
    } else {
        tolerance
    };
    // The tolerance keeps the spacing as measured since session 3 (pairs closer than 5 mm
    // dropped): the near-coincident pairs it counts keep it small where a band holds a sparse
    // kerb beside the paint. The joining of fragments below takes the spacing without them.
    let table = (params.max_across > tolerance).then(|| across_spacing(&s, &d, spacing as f64, COINCIDENT)).flatten();
    let warp = (params.max_across > tolerance).then(|| across_spacing(&s, &d, spacing as f64, 0.005)).flatten().map(
        |(first, per_band)| {
            let local: Vec<f64> = per_band
                .iter()
                .map(|g| (ACROSS_FACTOR * g).clamp(tolerance as f64, params.max_across as f64))
                .collect();
            OffsetWarp::new(first, &local, tolerance as f64)
        },
    );
    let scale = (tolerance / along) as f64;
    let pts: Vec<[f32; 3]> = coords
        .iter()
        .map(|(s, d)| {
            let d = warp.as_ref().map_or(*d, |w| w.apply(*d));
            [(s * scale) as f32, d as f32, 0.0]
        })
        .collect();
    let (labels, n) = euclidean(&pts, tolerance, 1, usize::MAX, true);
    let (labels, n) = match &table {
        Some(table) => {
            let (labels, n) =
                join_across_fragments(&labels, n, &coords, table, spacing as f64, params.max_across as f64);
            join_along_fragments(&labels, n, &coords, table, spacing as f64, along as f64, params.max_across as f64)
        }
        None => (labels, n),
    };
    let (labels, n) = keep_sizes(&labels, n, params.min_points, params.max_points);
    (labels, n, along, spacing)
}

/// Extent of one cluster in the track frame.
#[derive(Clone, Copy)]
struct TrackBox {
    s: (f64, f64),
    d: (f64, f64),
}

/// Far from the track the capped across tolerance (`max_across`, kept below the 0.4 m gaps
/// between bars along the track, Art. 185) is below the in-line spacing, and a bar lying
/// across the track (a side road's crossing bar) falls into chunks along its length, each a
/// few scan lines across the bar's width. Where the cap binds (`ACROSS_FACTOR` x the in-line
/// spacing above `max_across`), chunks no longer along the track than a transverse bar
/// (`TRANSVERSE_BAR_MAX` plus a line step), over the same stations (along-track overlap at least
/// half the shorter), end to end across the track with a gap of at most `ACROSS_FACTOR` x the
/// in-line spacing, are one cluster. Lines along the track are longer, so a line and the kerb
/// beside it stay apart.
fn join_across_fragments(
    labels: &[u32],
    n: usize,
    coords: &[(f64, f64)],
    table: &(i64, Vec<f64>),
    line_spacing: f64,
    max_across: f64,
) -> (Vec<u32>, usize) {
    let mut boxes = vec![TrackBox { s: (f64::MAX, f64::MIN), d: (f64::MAX, f64::MIN) }; n];
    for (l, (s, d)) in labels.iter().zip(coords) {
        let b = &mut boxes[*l as usize];
        b.s = (b.s.0.min(*s), b.s.1.max(*s));
        b.d = (b.d.0.min(*d), b.d.1.max(*d));
    }
    let chunk = |k: usize| boxes[k].s.1 - boxes[k].s.0 <= TRANSVERSE_BAR_MAX + line_spacing;
    let mut cands: Vec<usize> = (0..n).filter(|k| chunk(*k)).collect();
    cands.sort_by(|a, b| boxes[*a].s.0.total_cmp(&boxes[*b].s.0).then(a.cmp(b)));
    let mut parent: Vec<usize> = (0..n).collect();
    let mut joined_box = boxes.clone();
    let step = line_spacing.max(0.0);
    for (x, &i) in cands.iter().enumerate() {
        let a = boxes[i];
        for &j in &cands[x + 1..] {
            let b = boxes[j];
            if b.s.0 > a.s.1 + step {
                break;
            }
            let (lo, hi) = if a.d.0 <= b.d.0 { (a, b) } else { (b, a) };
            let gap = hi.d.0 - lo.d.1;
            let limit = ACROSS_FACTOR * in_line_spacing_at(table, 0.5 * (hi.d.0 + lo.d.1));
            let overlap = a.s.1.min(b.s.1) - a.s.0.max(b.s.0);
            let shorter = (a.s.1 - a.s.0).min(b.s.1 - b.s.0);
            if limit > max_across && gap > 0.0 && gap <= limit && overlap >= 0.5 * shorter {
                let (ri, rj) = (union_find_root(&mut parent, i), union_find_root(&mut parent, j));
                // The joined bar must still be one bar's width along the track (no chain of
                // chunks drifting along it).
                let (p, q) = (joined_box[ri], joined_box[rj]);
                let merged =
                    TrackBox { s: (p.s.0.min(q.s.0), p.s.1.max(q.s.1)), d: (p.d.0.min(q.d.0), p.d.1.max(q.d.1)) };
                if ri != rj && merged.s.1 - merged.s.0 <= TRANSVERSE_BAR_MAX + line_spacing {
                    let (keep, gone) = (ri.min(rj), ri.max(rj));
                    parent[gone] = keep;
                    joined_box[keep] = merged;
                }
            }
        }
    }
    let joined: Vec<u32> = labels.iter().map(|l| union_find_root(&mut parent, *l as usize) as u32).collect();
    (joined, n)
}

/// Widest marking that lies along the track as a line (m): a side road's stop line, 30-40 cm
/// (Art. 170), a crossing bar 30-60 cm (seed 000 Table 1), with room for range noise.
const ALONG_LINE_MAX_WIDTH: f64 = 0.60;
/// Fewest points of a piece from which its outermost offset on each side is taken for a stray.
const STRAY_TRIM_MIN: usize = 10;

/// Far from the track a line along it (a side road's stop line, an edge line) is narrower than
/// the in-line spacing: each scan line hits it at most once, at a random place across its width,
/// and consecutive hits zigzag by up to the width across the track, more than the capped across
/// tolerance allows together with one line step along it, so the line falls into pieces. Where
/// the cap binds, a piece lying at the same offsets as a line (offset ranges overlap, the joined
/// piece still no wider than `ALONG_LINE_MAX_WIDTH`), end to end along the track within twice
/// the along-track tolerance (a missed scan line or two), joins it. One of the two must already
/// be longer along the track than a transverse bar, so the chunks of a side road's crossing bars
/// (each one bar wide along the track, 0.4-0.8 m apart) never join one another.
fn join_along_fragments(
    labels: &[u32],
    n: usize,
    coords: &[(f64, f64)],
    table: &(i64, Vec<f64>),
    line_spacing: f64,
    along: f64,
    max_across: f64,
) -> (Vec<u32>, usize) {
    let mut boxes = vec![TrackBox { s: (f64::MAX, f64::MIN), d: (f64::MAX, f64::MIN) }; n];
    let mut offsets: Vec<Vec<f64>> = vec![Vec::new(); n];
    for (l, (s, d)) in labels.iter().zip(coords) {
        let b = &mut boxes[*l as usize];
        b.s = (b.s.0.min(*s), b.s.1.max(*s));
        offsets[*l as usize].push(*d);
    }
    // Offsets without the outermost point on each side (from STRAY_TRIM_MIN points): one return
    // bled over the line's edge or a stray beside it must not make the line look wide.
    for (b, d) in boxes.iter_mut().zip(offsets.iter_mut()) {
        if d.is_empty() {
            continue;
        }
        d.sort_by(f64::total_cmp);
        let k = usize::from(d.len() >= STRAY_TRIM_MIN);
        b.d = (d[k], d[d.len() - 1 - k]);
    }
    let narrow = |b: &TrackBox| b.d.1 - b.d.0 <= ALONG_LINE_MAX_WIDTH;
    let is_line = |b: &TrackBox| b.s.1 - b.s.0 > TRANSVERSE_BAR_MAX + line_spacing;
    let cap_binds = |b: &TrackBox| ACROSS_FACTOR * in_line_spacing_at(table, 0.5 * (b.d.0 + b.d.1)) > max_across;
    let mut cands: Vec<usize> = (0..n).filter(|k| boxes[*k].s.0 <= boxes[*k].s.1).collect();
    cands.retain(|k| narrow(&boxes[*k]) && cap_binds(&boxes[*k]));
    cands.sort_by(|a, b| boxes[*a].s.0.total_cmp(&boxes[*b].s.0).then(a.cmp(b)));
    let mut parent: Vec<usize> = (0..n).collect();
    let mut joined_box = boxes.clone();
    let reach = 2.0 * along;
    for (x, &i) in cands.iter().enumerate() {
        for &j in &cands[x + 1..] {
            let (ri, rj) = (union_find_root(&mut parent, i), union_find_root(&mut parent, j));
            let (p, q) = (joined_box[ri], joined_box[rj]);
            if boxes[j].s.0 > p.s.1.max(boxes[i].s.1) + reach {
                break;
            }
            if ri == rj {
                continue;
            }
            // End to end along the track (the later one starts after the earlier one's end),
            // at the same offsets.
            let gap = q.s.0.max(p.s.0) - p.s.1.min(q.s.1);
            let overlap = p.d.1.min(q.d.1) - p.d.0.max(q.d.0);
            let merged = TrackBox { s: (p.s.0.min(q.s.0), p.s.1.max(q.s.1)), d: (p.d.0.min(q.d.0), p.d.1.max(q.d.1)) };
            if gap > 0.0 && gap <= reach && overlap >= -COINCIDENT && (is_line(&p) || is_line(&q)) && narrow(&merged) {
                let (keep, gone) = (ri.min(rj), ri.max(rj));
                parent[gone] = keep;
                joined_box[keep] = merged;
            }
        }
    }
    let joined: Vec<u32> = labels.iter().map(|l| union_find_root(&mut parent, *l as usize) as u32).collect();
    (joined, n)
}

/// Drops clusters outside [min_points, max_points] and numbers the rest by their smallest
/// point index (the order `euclidean` gives).
fn keep_sizes(labels: &[u32], n: usize, min_points: usize, max_points: usize) -> (Vec<u32>, usize) {
    let mut count = vec![0usize; n];
    for l in labels {
        count[*l as usize] += 1;
    }
    let mut id = vec![NOISE; n];
    let mut next = 0u32;
    let mut out = Vec::with_capacity(labels.len());
    for l in labels {
        let l = *l as usize;
        if id[l] == NOISE && count[l] >= min_points && count[l] <= max_points {
            id[l] = next;
            next += 1;
        }
        out.push(if count[l] >= min_points && count[l] <= max_points { id[l] } else { NOISE });
    }
    (out, next as usize)
}

impl Step for Cluster {
    fn info(&self) -> &'static StepInfo {
        &INFO
    }
    fn run(&self, input: StepInput<'_>, options: &Options) -> Result<(PointCloud, StepReport)> {
        let mut cloud = input.cloud;
        let tol = options.f64("tolerance") as f32;
        let (label, n) = match input.track {
            Some(t) => {
                let (l, n, _, _) =
                    track_clusters(&cloud.xyz, cloud.origin, t, &TrackClusterParams::from_options(options));
                (l, n)
            }
            None => euclidean(
                &cloud.xyz,
                tol,
                options.usize("min_points"),
                options.usize("max_points"),
                options.bool("planar"),
            ),
        };
        let keep: Vec<bool> = label.iter().map(|l| *l != NOISE).collect();
        cloud.label = label;
        let out = cloud.filtered(&keep);
        let report =
            StepReport { points_in: cloud.len(), points_out: out.len(), figures: vec![("clusters".into(), n as f64)] };
        Ok((out, report))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight_track() -> crate::model::TrackIndex {
        let traj = crate::model::Trajectory::straight_east([0.0, 0.0], 30, 10.0);
        crate::model::TrackIndex::new(&traj, [0.0; 3], 30.0)
    }

    fn params() -> TrackClusterParams {
        TrackClusterParams {
            tolerance: 0.10,
            along: 0.0,
            max_along: 0.35,
            max_across: 0.35,
            min_points: 5,
            max_points: 1_000_000,
        }
    }

    #[test]
    fn scan_lines_of_one_bar_join_and_far_sparse_points_join_across() {
        // A profiler with 0.23 m between scan lines: a 0.4 m stop line across the track gets two
        // lines (points 5 cm apart near the vehicle), and dashes along the track give the
        // spacing measurement its gaps.
        let mut pts = Vec::new();
        for line in 0..2 {
            for k in 0..120 {
                pts.push([100.0 + line as f32 * 0.23, -3.0 + k as f32 * 0.05, 0.0]);
            }
        }
        // Far (10-13 m), sparse along the line (0.25 m): two bars of a side road's crossing,
        // 3 lines each, 1.2 m apart.
        for bar in 0..2 {
            for line in 0..3 {
                for k in 0..12 {
                    pts.push([150.0 + bar as f32 * 1.2 + line as f32 * 0.23, 10.0 + k as f32 * 0.25, 0.0]);
                }
            }
        }
        for line in 0..200 {
            pts.push([line as f32 * 0.23, 1.5, 0.0]); // a lane line: one point per scan line
        }
        let (labels, _, along, spacing) = track_clusters(&pts, [0.0; 3], &straight_track(), &params());
        assert!((spacing - 0.23).abs() < 0.01, "{spacing}");
        assert!((along - 0.35).abs() < 1e-6, "{along}");
        assert!(labels[..240].iter().all(|l| *l == labels[0] && *l != NOISE), "stop line split");
        assert!(labels[240..276].iter().all(|l| *l == labels[240] && *l != NOISE), "far bar split");
        assert!(labels[276..312].iter().all(|l| *l == labels[276] && *l != NOISE), "far bar split");
        assert_ne!(labels[240], labels[276], "bars 1.2 m apart joined");
        assert_ne!(labels[0], labels[240]);
        // Without the across adaptation the far bars fall apart into single scan lines' specks.
        let fixed = TrackClusterParams { max_across: 0.0, ..params() };
        let (labels, ..) = track_clusters(&pts, [0.0; 3], &straight_track(), &fixed);
        assert!(!labels[240..276].iter().all(|l| *l == labels[240] && *l != NOISE));
    }
    #[test]
    fn far_bars_across_the_track_join_but_far_lines_along_it_do_not() {
        // A side road's crossing 13-16 m out: 6 bars 1 m apart along the track, each crossed by
        // 3 scan lines 0.12 m apart, with 0.45 m between a line's points (above the 0.35 m cap).
        let mut pts = Vec::new();
        for bar in 0..6 {
            for line in 0..3 {
                for k in 0..7 {
                    pts.push([60.0 + bar as f32 + line as f32 * 0.12, 13.1 + k as f32 * 0.45, 0.0]);
                }
            }
        }
        let bars = pts.len();
        // Far out on the other side, an edge line and a kerb 0.6 m beside it, one point each per
        // scan line: long along the track, so never joined however sparse the band.
        for line in 0..40 {
            pts.push([40.0 + line as f32 * 0.12, -14.4, 0.0]);
            pts.push([40.0 + line as f32 * 0.12, -15.0, 0.0]);
        }
        let far_lines = pts.len();
        for line in 0..300 {
            pts.push([line as f32 * 0.12, 1.5, 0.0]); // a lane line: one point per scan line
        }
        let p = TrackClusterParams { min_points: 10, ..params() };
        let (labels, ..) = track_clusters(&pts, [0.0; 3], &straight_track(), &p);
        for bar in 0..6 {
            let of_bar = &labels[bar * 21..(bar + 1) * 21];
            assert!(of_bar.iter().all(|l| *l == of_bar[0] && *l != NOISE), "bar {bar} split: {of_bar:?}");
        }
        assert_ne!(labels[0], labels[21], "bars 1 m apart joined");
        let (edge, kerb) = (labels[bars], labels[bars + 1]);
        assert!(edge != NOISE && kerb != NOISE && edge != kerb, "edge line and kerb joined");
        assert!(labels[bars..far_lines].iter().step_by(2).all(|l| *l == edge));
    }

    #[test]
    fn a_far_line_along_the_track_hit_once_per_scan_line_stays_one_piece() {
        // A side road's 0.4 m stop line 14.6 m out, along the track, seen by scan lines 0.115 m
        // apart whose points are 0.42 m apart there (above the 0.35 m cap): each line hits the
        // stop line once, at a different place across its width, and lines 7, 8, 21 miss it.
        let mut pts = Vec::new();
        let zigzag = [0.02f32, 0.35, 0.05, 0.38, 0.12, 0.33, 0.01, 0.0, 0.0, 0.27, 0.08, 0.39, 0.15];
        let mut line_pts = Vec::new();
        for line in 0..30 {
            if [7, 8, 21].contains(&line) {
                continue;
            }
            line_pts.push(pts.len());
            pts.push([60.0 + line as f32 * 0.115, 14.6 + zigzag[line % zigzag.len()], 0.0]);
        }
        // Beyond it, a side road's crossing: 4 bars across the track, each 3 scan lines wide,
        // 0.5 m apart along the track, their points 0.42 m apart (they measure the spacing).
        let bars = pts.len();
        for bar in 0..4 {
            for line in 0..3 {
                for k in 0..8 {
                    pts.push([70.0 + bar as f32 * 0.85 + line as f32 * 0.115, 12.9 + k as f32 * 0.42, 0.0]);
                }
            }
        }
        for line in 0..300 {
            pts.push([line as f32 * 0.115, 1.5, 0.0]); // a lane line near the vehicle
        }
        let p = TrackClusterParams { min_points: 5, ..params() };
        let (labels, ..) = track_clusters(&pts, [0.0; 3], &straight_track(), &p);
        let first = labels[line_pts[0]];
        assert!(first != NOISE && line_pts.iter().all(|i| labels[*i] == first), "stop line split");
        for bar in 0..4 {
            let of_bar = &labels[bars + bar * 24..bars + (bar + 1) * 24];
            assert!(of_bar.iter().all(|l| *l == of_bar[0] && *l != NOISE), "bar {bar} split");
        }
        assert_ne!(labels[bars], labels[bars + 24], "crossing bars 0.5 m apart joined");

        // Two halves of one such line 0.46 m apart along the track (three scan lines missed), one
        // of them with a return bled 0.25 m over its edge: still one line.
        let mut pts: Vec<[f32; 3]> = pts[bars..].to_vec();
        let first_line = pts.len();
        for line in (0..30).filter(|l| !(13..16).contains(l)) {
            pts.push([60.0 + line as f32 * 0.115, 14.6 + zigzag[line % zigzag.len()], 0.0]);
        }
        pts.push([60.0 + 5.0 * 0.115, 14.6 - 0.25, 0.0]);
        let (labels, ..) = track_clusters(&pts, [0.0; 3], &straight_track(), &p);
        let first = labels[first_line];
        assert!(
            first != NOISE && labels[first_line..].iter().all(|l| *l == first),
            "stray point kept the halves apart"
        );
    }

    #[test]
    fn separates_known_blobs() {
        let mut pts = Vec::new();
        for blob in 0..3 {
            for i in 0..10 {
                for j in 0..10 {
                    pts.push([blob as f32 * 2.0 + i as f32 * 0.05, j as f32 * 0.05, 0.0]);
                }
            }
        }
        pts.push([10.0, 10.0, 0.0]); // a lone point, below min_points
        let (label, n) = euclidean(&pts, 0.08, 5, 1000, false);
        assert_eq!(n, 3);
        assert_eq!(label[0], 0);
        assert_eq!(label[100], 1);
        assert_eq!(label[299], 2);
        assert_eq!(label[300], NOISE);
        assert!(label[..100].iter().all(|l| *l == 0));
        // Too-small max_points drops everything.
        assert_eq!(euclidean(&pts, 0.08, 5, 50, false).1, 0);
    }
}
