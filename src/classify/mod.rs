//! From clusters to candidate features: cuts clusters into pieces (double lines into their
//! stripes, long lines into station-aligned pieces so curves stay box-shaped), classifies every
//! piece with the rule program, links lane-line pieces into chains along the track (whose dash /
//! gap statistics give the line style), merges the fragments of solid lines, and builds the
//! published geometry (centre lines for lane lines, oriented-box footprints otherwise).
pub mod chains;
pub mod context;
pub mod engine;
pub mod footprint;
pub mod group;
pub mod rejoin;
pub mod road_edge;
pub mod sparse_lines;
pub mod strays;
pub mod worn_dashes;
pub mod worn_stripes;

pub use engine::{ClassMeta, RuleEngine};

use crate::features::compute::{Shape, compute};
use crate::features::{FeatureVector, registry::idx};
use crate::model::{Candidate, Geometry, MarkingClass, PointCloud, TrackIndex};
use crate::steps::intensity::IntensityModel;
use rayon::prelude::*;
use serde::Serialize;

/// Options of the classification and assembly step (the `classify` table of a profile).
#[derive(Debug, Clone, Serialize)]
pub struct AssembleOptions {
    /// Clusters longer than this along the track are cut into pieces (m).
    pub split_length: f64,
    /// Piece length on the station grid (m); pieces of one cut line meet at multiples of it.
    pub piece_length: f64,
    /// Largest gap between two pieces of one chain (m).
    pub link_max_gap: f64,
    /// Lateral tolerance when linking pieces (m, plus 2 % of the gap).
    pub link_lateral: f64,
    /// Pieces of a dashed chain closer than this are one dash broken by a scan gap (m).
    pub join_gap: f64,
    /// Gaps up to this in a solid chain are bridged (occlusion, worn paint) (m).
    pub bridge_gap: f64,
    /// Spacing of centre-line vertices (m).
    pub vertex_step: f64,
    /// The along-track search for lines too sparse to cluster.
    pub sparse: sparse_lines::SparseLineParams,
    /// The search for worn dashes beyond the lane lines' ends.
    pub worn_dash: worn_dashes::WornDashParams,
}

impl Default for AssembleOptions {
    fn default() -> Self {
        AssembleOptions {
            split_length: 10.0,
            piece_length: 5.0,
            link_max_gap: 14.0,
            link_lateral: 0.15,
            join_gap: 1.0,
            bridge_gap: 14.0,
            vertex_step: 1.0,
            sparse: sparse_lines::SparseLineParams::default(),
            worn_dash: worn_dashes::WornDashParams::default(),
        }
    }
}

/// A classified piece of a cluster.
#[derive(Debug, Clone)]
pub struct Piece {
    pub cluster: u32,
    pub features: FeatureVector,
    pub shape: Shape,
    /// Indices into the marking cloud.
    pub members: Vec<u32>,
    /// (class index in the rule program, confidence)
    pub decision: Option<(usize, f64)>,
}

/// What feature computation needs besides the points.
#[derive(Clone, Copy)]
pub struct PieceContext<'a> {
    pub cloud: &'a PointCloud,
    pub track: Option<&'a TrackIndex>,
    pub model: Option<&'a IntensityModel>,
    /// Plan cell for fill ratio (m): at least the scan's point spacing.
    pub fill_cell: f64,
    /// Along-track scan-line spacing (m; NaN when unknown), published as `line_spacing`.
    pub line_spacing: f64,
    /// Clusters from this label on were grouped by the sparse-line search
    /// ([`sparse_lines::group`]), not by clustering.
    pub sparse_from: u32,
    /// Distance to the carriageway's edge (`edge_distance`); `None` without a kerb stage.
    pub edge: Option<&'a road_edge::EdgeDistance>,
    /// The road surface's level (`lift`); `None` when unknown.
    pub level: Option<&'a road_edge::RoadLevel>,
    /// The road surface's brightness per plan cell (`footprint_z`); `None` when unknown.
    pub brightness: Option<&'a footprint::SurfaceBrightness>,
}

/// Cuts clusters into pieces and computes their features.
pub fn make_pieces(ctx: &PieceContext<'_>, labels: &[u32], n_clusters: usize, opts: &AssembleOptions) -> Vec<Piece> {
    let mut members: Vec<Vec<u32>> = vec![Vec::new(); n_clusters];
    for (i, l) in labels.iter().enumerate() {
        if (*l as usize) < n_clusters {
            members[*l as usize].push(i as u32);
        }
    }
    let mut pieces: Vec<Piece> =
        members.into_par_iter().enumerate().flat_map_iter(|(c, m)| split_cluster(ctx, c as u32, m, opts)).collect();
    pieces.sort_by(|a, b| (a.cluster, a.members[0]).cmp(&(b.cluster, b.members[0])));
    context::fill_neighbour_features(&mut pieces);
    pieces
}

pub(crate) fn piece(ctx: &PieceContext<'_>, cluster: u32, members: Vec<u32>) -> Piece {
    let (mut features, shape) = compute(ctx.cloud, &members, ctx.track, ctx.model, ctx.fill_cell, ctx.line_spacing);
    features.set(idx::LINE_SPACING, ctx.line_spacing);
    features.set(idx::SPARSE_LINE, if cluster >= ctx.sparse_from { 1.0 } else { 0.0 });
    features.set(idx::WORN_DASH, 0.0);
    features.set(idx::BAR_WIDTH, bar_width(ctx.cloud, &members, &shape));
    features.set(idx::EDGE_DISTANCE, ctx.edge.map_or(f64::NAN, |e| e.of_members(ctx.cloud, &members)));
    features.set(idx::LIFT, ctx.level.map_or(f64::NAN, |l| l.lift(ctx.cloud, &members)));
    features.set(idx::FOOTPRINT_Z, ctx.brightness.map_or(f64::NAN, |b| b.z_of_members(ctx.cloud, &members)));
    Piece { cluster, features, shape, members, decision: None }
}

/// Fewest points a bar's width is estimated from (`bar_width`).
const BAR_WIDTH_MIN_POINTS: usize = 5;

/// The paint's width from the spread of its points across the box (feature `bar_width`): n
/// points sampling a width w uniformly span (n - 1) / (n + 1) of it on average, and the
/// trimmed range between the k-th points from each end spans (n - 1 - 2k) / (n + 1); the
/// measured range is scaled back by that. 5 % are trimmed on each side from 20 points on
/// (one bled-over return must not widen a 50 cm stripe past its standard's band).
fn bar_width(cloud: &PointCloud, members: &[u32], shape: &Shape) -> f64 {
    let n = members.len();
    if n < BAR_WIDTH_MIN_POINTS {
        return f64::NAN;
    }
    let [umin, umax, vmin, vmax] = shape.extent;
    let axis = shape.axis;
    let across = if umax - umin >= vmax - vmin { [-axis[1], axis[0]] } else { axis };
    let mut v: Vec<f64> = members
        .iter()
        .map(|&i| {
            let q = cloud.xyz[i as usize];
            (q[0] as f64 - shape.centroid[0]) * across[0] + (q[1] as f64 - shape.centroid[1]) * across[1]
        })
        .collect();
    v.sort_by(f64::total_cmp);
    let k = if n >= 20 { n / 20 } else { 0 };
    (v[n - 1 - k] - v[k]) * (n + 1) as f64 / (n - 1 - 2 * k) as f64
}

fn split_cluster(ctx: &PieceContext<'_>, cluster: u32, members: Vec<u32>, opts: &AssembleOptions) -> Vec<Piece> {
    if members.is_empty() {
        return Vec::new();
    }
    let members = strays::trim_lateral_strays(ctx, members);
    // A line along the track longer than a curve keeps straight (joined over tens of metres,
    // curving through more than the orientation split's 50°) is cut on the station grid first:
    // stroke directions are compared within one piece, not along the whole bend.
    if let Some(bins) = station_bins(ctx, &members, opts) {
        return bins.into_iter().flat_map(|m| split_cluster_part(ctx, cluster, m, opts)).collect();
    }
    let parts = split_by_orientation(ctx.cloud, members);
    if parts.len() > 1 {
        return parts.into_iter().flat_map(|m| split_cluster_part(ctx, cluster, m, opts)).collect();
    }
    split_cluster_part(ctx, cluster, parts.into_iter().next().unwrap(), opts)
}

/// Length along the track beyond which a cluster is cut on the station grid before the
/// orientation split (m): past twice the cutting length, so only clusters that the cut would
/// make several pieces of anyway; a line on a 100 m radius turns 50° in 87 m.
const BEND_LENGTH_FACTOR: f64 = 2.0;

/// The station-grid bins of one line along the track far longer than `split_length`.
fn station_bins(ctx: &PieceContext<'_>, members: &[u32], opts: &AssembleOptions) -> Option<Vec<Vec<u32>>> {
    let t = ctx.track?;
    let (o, to) = (ctx.cloud.origin, t.origin());
    let (stations, offsets): (Vec<f64>, Vec<f64>) = members
        .iter()
        .map(|&i| {
            let p = ctx.cloud.xyz[i as usize];
            let c = t.project_local([p[0] as f64 + o[0] - to[0], p[1] as f64 + o[1] - to[1]]);
            (c.station, c.offset)
        })
        .unzip();
    let extent = |v: &[f64]| {
        let (lo, hi) = v.iter().fold((f64::MAX, f64::MIN), |(lo, hi), s| (lo.min(*s), hi.max(*s)));
        hi - lo
    };
    // One line along the track: long, and within a bar's width across it all along (a stop
    // line or a crossing with lane lines ending on it spans metres across the track, and
    // needs the orientation split over the whole cluster).
    if !(extent(&stations) > BEND_LENGTH_FACTOR * opts.split_length.max(opts.piece_length))
        || extent(&offsets) > BAR_WIDTH
    {
        return None;
    }
    Some(bin_by_station(members, &stations, opts.piece_length))
}

/// Members grouped by the global station grid of `piece_length` (in grid order), so the same
/// line cut in two tiles gives the same pieces.
fn bin_by_station(members: &[u32], stations: &[f64], piece_length: f64) -> Vec<Vec<u32>> {
    let mut bins: std::collections::BTreeMap<i64, Vec<u32>> = Default::default();
    for (&i, s) in members.iter().zip(stations) {
        bins.entry((s / piece_length).floor() as i64).or_default().push(i);
    }
    bins.into_values().collect()
}

fn split_cluster_part(ctx: &PieceContext<'_>, cluster: u32, members: Vec<u32>, opts: &AssembleOptions) -> Vec<Piece> {
    if members.len() < 3 {
        return Vec::new();
    }
    let whole = piece(ctx, cluster, members);
    let f = &whole.features;
    // Long along the track: cut on the global station grid, so the same line cut in two tiles
    // gives the same pieces, and a curved line becomes nearly straight pieces.
    if let Some(t) = ctx.track
        && f.get(idx::ALONG) > opts.split_length
        && f.get(idx::ANGLE_TO_TRACK) < 30.0
    {
        let (o, to) = (ctx.cloud.origin, t.origin());
        let stations: Vec<f64> = whole
            .members
            .iter()
            .map(|&i| {
                let p = ctx.cloud.xyz[i as usize];
                t.project_local([p[0] as f64 + o[0] - to[0], p[1] as f64 + o[1] - to[1]]).station
            })
            .collect();
        return bin_by_station(&whole.members, &stations, opts.piece_length)
            .into_iter()
            .filter(|m| m.len() >= 3)
            .flat_map(|m| split_stripes(ctx, piece(ctx, cluster, m)))
            .collect();
    }
    split_stripes(ctx, whole)
}

/// A narrow piece whose cross profile shows two stripes (a double line merged by clustering)
/// becomes two pieces, one per stripe; a piece that is a row of long bars joined by a few
/// returns in their gaps (a crossing's stripes, see [`split_row`]) becomes one piece per bar.
fn split_stripes(ctx: &PieceContext<'_>, p: Piece) -> Vec<Piece> {
    if let Some(bars) = split_row(ctx, &p) {
        return bars;
    }
    let Some(valley) = p.shape.stripe_split else {
        return vec![p];
    };
    if p.features.get(idx::WIDTH) > 0.8 {
        return vec![p];
    }
    // Double lines run along the track. Across it the cross profile runs along the track,
    // where the scan samples one line per `line_spacing`: a missed scan line in a stop line or
    // a crossing bar looks like a valley between two stripes.
    if p.features.get(idx::ANGLE_TO_TRACK) >= 45.0 {
        return vec![p];
    }
    let cloud = ctx.cloud;
    let cross = |i: u32| -> f64 {
        let q = cloud.xyz[i as usize];
        match (p.shape.split_by_offset, ctx.track) {
            (true, Some(t)) => {
                let (o, to) = (cloud.origin, t.origin());
                t.project_local([q[0] as f64 + o[0] - to[0], q[1] as f64 + o[1] - to[1]]).offset - p.shape.offset
            }
            _ => {
                let perp = [-p.shape.axis[1], p.shape.axis[0]];
                (q[0] as f64 - p.shape.centroid[0]) * perp[0] + (q[1] as f64 - p.shape.centroid[1]) * perp[1]
            }
        }
    };
    let (a, b): (Vec<u32>, Vec<u32>) = p.members.iter().partition(|i| cross(**i) < valley);
    if a.len() < 3 || b.len() < 3 {
        return vec![p];
    }
    vec![piece(ctx, p.cluster, a), piece(ctx, p.cluster, b)]
}

/// Shortest bar of a row that [`split_row`] separates (m): a crossing's bars are 2 m and
/// longer (TW Art. 185: 2-8 m; IT Art. 145 c.4: at least 2.5 m); a glyph's strokes side by side
/// are shorter and stay one glyph.
const ROW_BAR_MIN_LENGTH: f64 = 2.0;
/// Narrowest clear gap between two bars of a row (m): the ladder's gaps are 0.4-0.8 m (TW
/// Art. 185) or 0.5 m (IT Art. 145); a double line's 10 cm gap is split by the stripe test.
const ROW_GAP_MIN: f64 = 0.2;
/// Bin of the cross profile that finds a row's gaps (m).
const ROW_BIN: f64 = 0.025;
/// A gap's bins hold less than this share of the typical occupied bin (a few returns bled or
/// speckled into the gap join the bars into one cluster, but do not fill it).
const ROW_GAP_FLOOR: f64 = 0.15;

/// A piece that is a row of parallel bars, each at least [`ROW_BAR_MIN_LENGTH`] long and
/// [`ELONGATED`] times as long as wide, joined into one cluster by returns in their gaps, split
/// into its bars (cut at every gap of the cross profile at least [`ROW_GAP_MIN`] wide; the
/// returns in the gaps are left out). Across
/// the track the profile runs along it, where a missed scan line is a gap of one line step: the
/// gap must then also exceed 2.5 line steps. `None` when the piece is no such row.
fn split_row(ctx: &PieceContext<'_>, p: &Piece) -> Option<Vec<Piece>> {
    let f = &p.features;
    if f.get(idx::LENGTH) < ROW_BAR_MIN_LENGTH || f.get(idx::WIDTH) < 2.0 * ROW_GAP_MIN || p.members.len() < 20 {
        return None;
    }
    let [umin, umax, vmin, vmax] = p.shape.extent;
    let axis = p.shape.axis;
    let (along, across) =
        if umax - umin >= vmax - vmin { (axis, [-axis[1], axis[0]]) } else { ([-axis[1], axis[0]], axis) };
    let coord = |i: u32, d: [f64; 2]| {
        let q = ctx.cloud.xyz[i as usize];
        (q[0] as f64 - p.shape.centroid[0]) * d[0] + (q[1] as f64 - p.shape.centroid[1]) * d[1]
    };
    let cross: Vec<f64> = p.members.iter().map(|&i| coord(i, across)).collect();
    let mut min_gap = ROW_GAP_MIN;
    if f.get(idx::ANGLE_TO_TRACK) >= 45.0 && ctx.line_spacing.is_finite() {
        min_gap = min_gap.max(2.5 * ctx.line_spacing);
    }
    let lo = cross.iter().cloned().fold(f64::MAX, f64::min);
    let nb = ((cross.iter().cloned().fold(f64::MIN, f64::max) - lo) / ROW_BIN) as usize + 1;
    let mut hist = vec![0u32; nb];
    for v in &cross {
        hist[((v - lo) / ROW_BIN) as usize] += 1;
    }
    let occupied: Vec<u32> = hist.iter().copied().filter(|h| *h > 0).collect();
    let floor = ROW_GAP_FLOOR * occupied.iter().map(|h| *h as f64).sum::<f64>() / occupied.len() as f64;
    // The low runs wide enough to be gaps (never at the profile's ends, which are occupied),
    // as [start, end) in the cross coordinate.
    let min_bins = (min_gap / ROW_BIN).ceil() as usize;
    let mut gaps: Vec<(f64, f64)> = Vec::new();
    let mut run_start: Option<usize> = None;
    for (b, h) in hist.iter().enumerate() {
        if (*h as f64) <= floor {
            run_start.get_or_insert(b);
        } else if let Some(a) = run_start.take()
            && b - a >= min_bins
        {
            gaps.push((lo + a as f64 * ROW_BIN, lo + b as f64 * ROW_BIN));
        }
    }
    if gaps.is_empty() {
        return None;
    }
    // Bar k lies before gap k; the returns in a gap (those that joined the bars) belong to none.
    let mut bars: Vec<Vec<u32>> = vec![Vec::new(); gaps.len() + 1];
    for (&i, v) in p.members.iter().zip(&cross) {
        let k = gaps.partition_point(|g| g.1 <= *v);
        if k == gaps.len() || *v < gaps[k].0 {
            bars[k].push(i);
        }
    }
    let min_points = (p.members.len() / (10 * bars.len())).max(3);
    bars.retain(|b| b.len() >= min_points);
    let all_bars = bars.len() >= 2
        && bars.iter().all(|b| {
            let (mut a0, mut a1, mut c0, mut c1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for &i in b {
                let (a, c) = (coord(i, along), coord(i, across));
                (a0, a1, c0, c1) = (a0.min(a), a1.max(a), c0.min(c), c1.max(c));
            }
            a1 - a0 >= ROW_BAR_MIN_LENGTH && a1 - a0 >= ELONGATED * (c1 - c0)
        });
    all_bars.then(|| bars.into_iter().map(|b| piece(ctx, p.cluster, b)).collect())
}

/// Radius of the neighbourhood that gives a point its local stroke direction (m).
const STROKE_RADIUS: f32 = 0.6;
/// Linearity (1 − λ2/λ1) above which a point lies on a straight stroke.
const LINEAR: f64 = 0.8;

/// Paint strokes that touch (a lane line ending on a stop line, a line running into a
/// crosswalk) form one cluster. When a large cluster's straight strokes fall into two directions
/// at least 50° apart, each with a real share of the points, the cluster is split by direction:
/// straight points join the direction they follow, the rest join their nearest straight point,
/// and each direction's points are re-split into connected parts.
pub fn split_by_orientation(cloud: &PointCloud, members: Vec<u32>) -> Vec<Vec<u32>> {
    if members.len() < 60 {
        return vec![members];
    }
    let pts = cloud.plan_points(&members);
    let (lo, hi) = pts.iter().fold(([f32::MAX; 2], [f32::MIN; 2]), |(lo, hi), p| {
        ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])])
    });
    if (hi[0] - lo[0]).max(hi[1] - lo[1]) < 2.0 || (hi[0] - lo[0]).min(hi[1] - lo[1]) < 1.0 {
        return vec![members];
    }
    let grid = crate::steps::grid::Grid2::new(&pts, STROKE_RADIUS);
    // Local direction (degrees in [0, 180)) and linearity of every point.
    let local: Vec<(f64, f64)> = (0..pts.len())
        .map(|i| {
            let (mut n, mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0f64, 0f64, 0f64, 0f64, 0f64, 0f64);
            grid.for_each_within(&pts, pts[i], STROKE_RADIUS, |j, _| {
                let q = pts[j as usize];
                let (x, y) = ((q[0] - pts[i][0]) as f64, (q[1] - pts[i][1]) as f64);
                n += 1.0;
                sx += x;
                sy += y;
                sxx += x * x;
                syy += y * y;
                sxy += x * y;
            });
            let (mx, my) = (sx / n, sy / n);
            let (cxx, cyy, cxy) = (sxx / n - mx * mx, syy / n - my * my, sxy / n - mx * my);
            let tr = cxx + cyy;
            let det = cxx * cyy - cxy * cxy;
            let disc = ((tr * tr / 4.0) - det).max(0.0).sqrt();
            let (l1, l2) = (tr / 2.0 + disc, tr / 2.0 - disc);
            let lin = if l1 > 0.0 { 1.0 - l2.max(0.0) / l1 } else { 0.0 };
            let theta = (0.5 * (2.0 * cxy).atan2(cxx - cyy)).to_degrees().rem_euclid(180.0);
            (theta, lin)
        })
        .collect();
    let linear: Vec<usize> = (0..pts.len()).filter(|i| local[*i].1 >= LINEAR).collect();
    if linear.len() < 40 {
        return vec![members];
    }
    // Direction histogram (10 degree bins, circular) and its two strongest separated modes.
    let mut hist = [0usize; 18];
    for &i in &linear {
        hist[((local[i].0 / 10.0) as usize).min(17)] += 1;
    }
    let smooth: Vec<usize> = (0..18).map(|b| hist[(b + 17) % 18] + hist[b] + hist[(b + 1) % 18]).collect();
    let m1 = (0..18).max_by_key(|b| (smooth[*b], 18 - b)).unwrap();
    let circ = |a: f64, b: f64| {
        let d = (a - b).rem_euclid(180.0);
        d.min(180.0 - d)
    };
    let m2 = (0..18).filter(|b| circ(*b as f64 * 10.0, m1 as f64 * 10.0) >= 50.0).max_by_key(|b| (smooth[*b], 18 - b));
    let Some(m2) = m2 else { return vec![members] };
    // A real second direction (≥ 5 % and 20 points) is needed for any split. With one dominant
    // direction (line ends touching a stop line) the split is taken as it comes; without one
    // (arrow heads and bends, glyphs, or a stop line with many line ends on it) only when the
    // parts look like one long bar with thin line ends on it.
    let n_lin = linear.len() as f64;
    if (smooth[m2] as f64) < (0.05 * n_lin).max(20.0) {
        return vec![members];
    }
    let dominant = smooth[m1] as f64 >= 0.6 * n_lin;
    let dirs = [m1 as f64 * 10.0 + 5.0, m2 as f64 * 10.0 + 5.0];
    // Straight points follow their direction; the others take their nearest straight point's.
    let mut group = vec![usize::MAX; pts.len()];
    for &i in &linear {
        group[i] = if circ(local[i].0, dirs[0]) <= circ(local[i].0, dirs[1]) { 0 } else { 1 };
    }
    let lin_pts: Vec<[f32; 3]> = linear.iter().map(|&i| pts[i]).collect();
    let lin_grid = crate::steps::grid::Grid2::new(&lin_pts, STROKE_RADIUS);
    for i in 0..pts.len() {
        if group[i] != usize::MAX {
            continue;
        }
        let mut best = (f32::MAX, 0usize);
        lin_grid.for_each_within(&lin_pts, pts[i], 2.0 * STROKE_RADIUS, |j, d2| {
            if d2 < best.0 {
                best = (d2, group[linear[j as usize]]);
            }
        });
        group[i] = best.1;
    }
    // Connected parts of each direction, as positions into `pts`.
    let mut parts: Vec<(usize, Vec<usize>)> = Vec::new();
    for g in 0..2 {
        let idx: Vec<usize> = (0..pts.len()).filter(|i| group[*i] == g).collect();
        let sub: Vec<[f32; 3]> = idx.iter().map(|&i| pts[i]).collect();
        let (labels, n) = crate::steps::cluster::euclidean(&sub, 0.25, 3, usize::MAX, true);
        let mut by_label = vec![Vec::new(); n];
        for (k, l) in labels.iter().enumerate() {
            if (*l as usize) < n {
                by_label[*l as usize].push(idx[k]);
            }
        }
        parts.extend(by_label.into_iter().map(|m| (g, m)));
    }
    // Only strokes are split apart: every sizeable part elongated along its direction (an
    // arrow's head or a glyph's corner cut off its shaft is compact, and stays on).
    let sizeable = (0.05 * pts.len() as f64).max(20.0) as usize;
    let all_strokes = parts.iter().filter(|(_, m)| m.len() >= sizeable).all(|(g, m)| {
        let (along, across) = extents_in(&pts, m, dirs[*g]);
        along >= ELONGATED * across
    });
    if !all_strokes || (!dominant && !bar_with_line_ends(&pts, &parts, dirs)) {
        return vec![members];
    }
    parts.into_iter().map(|(_, m)| m.into_iter().map(|i| members[i]).collect()).collect()
}

/// Extents (along, across) of the points `part` of `pts` in the frame of `dir_deg` (degrees
/// from the x axis).
fn extents_in(pts: &[[f32; 3]], part: &[usize], dir_deg: f64) -> (f64, f64) {
    let (sin, cos) = dir_deg.to_radians().sin_cos();
    let (mut u0, mut u1, mut v0, mut v1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &i in part {
        let (x, y) = (pts[i][0] as f64, pts[i][1] as f64);
        let (u, v) = (x * cos + y * sin, -x * sin + y * cos);
        (u0, u1, v0, v1) = (u0.min(u), u1.max(u), v0.min(v), v1.max(v));
    }
    (u1 - u0, v1 - v0)
}

/// Shortest bar that reads as a transverse line (m): stop lines span at least one lane.
const LONG_BAR: f64 = 2.5;
/// Widest bar across its own direction (m; with the stubs of the lines that end on it).
const BAR_WIDTH: f64 = 1.0;
/// Bars and line ends are elongated: along at least this many times across.
const ELONGATED: f64 = 3.0;

/// One part of one direction is a long straight bar (≥ `LONG_BAR`, ≤ `BAR_WIDTH` wide) and
/// every sizeable part of the other direction is elongated along that direction (lane lines,
/// single or double, that end on it): a stop line with its lane lines. An arrow's shaft is
/// long too, but its bend and head are compact; a glyph has no bar that long.
fn bar_with_line_ends(pts: &[[f32; 3]], parts: &[(usize, Vec<usize>)], dirs: [f64; 2]) -> bool {
    (0..2).any(|bar_dir| {
        let has_bar = parts.iter().filter(|(g, _)| *g == bar_dir).any(|(_, m)| {
            let (along, across) = extents_in(pts, m, dirs[bar_dir]);
            along >= LONG_BAR && across <= BAR_WIDTH && along >= ELONGATED * across
        });
        // Sizeable parts only: specks left where strokes cross are neither bar nor line.
        let sizeable = (0.05 * pts.len() as f64).max(20.0) as usize;
        let ends: Vec<&Vec<usize>> =
            parts.iter().filter(|(g, m)| *g != bar_dir && m.len() >= sizeable).map(|(_, m)| m).collect();
        has_bar
            && !ends.is_empty()
            && ends.iter().all(|m| {
                let (along, across) = extents_in(pts, m, dirs[1 - bar_dir]);
                along >= ELONGATED * across
            })
    })
}

/// Classifies every piece. Small pieces broken off an arrow (a turn arrow's head joined by a
/// thin neck) take the arrow's class, so the classified cloud labels them with it.
pub fn classify_pieces(pieces: &mut [Piece], rules: &dyn RuleEngine) {
    pieces.par_iter_mut().for_each(|p| p.decision = rules.decide(&p.features));
    let metas: Vec<ClassMeta> = (0..rules.class_count()).map(|c| rules.class_meta(c)).collect();
    // `in_crossing` reads the crossings' stripes this pass found: classify once more when it
    // changed (one more pass; a piece it turns into a stripe does not move the rows again).
    if context::fill_crossing_slots(pieces, &is_crossing(&metas)) {
        pieces.par_iter_mut().for_each(|p| p.decision = rules.decide(&p.features));
    }
    let fragments = arrow_fragments(pieces, &metas);
    for (i, host) in fragment_hosts(pieces, &metas).into_iter().enumerate() {
        if fragments[i]
            && let Some(h) = host
        {
            pieces[i].decision = pieces[h].decision;
        }
    }
}

/// After a repair replaced some pieces: drops those marked in `gone` (indexed as `pieces`),
/// restores the pieces' order, refreshes the neighbourhood features and classifies every piece
/// again, so the result is what classifying the repaired set gives.
pub(crate) fn drop_and_reclassify(pieces: &mut Vec<Piece>, gone: &[bool], rules: &dyn RuleEngine) {
    let mut k = 0;
    pieces.retain(|_| {
        k += 1;
        !gone[k - 1]
    });
    reclassify(pieces, rules);
}

/// After a repair added or replaced pieces: restores the pieces' order, refreshes the
/// neighbourhood features and classifies every piece again.
pub(crate) fn reclassify(pieces: &mut [Piece], rules: &dyn RuleEngine) {
    pieces.sort_by(|a, b| (a.cluster, a.members[0]).cmp(&(b.cluster, b.members[0])));
    context::fill_neighbour_features(pieces);
    classify_pieces(pieces, rules);
}

/// Whether a piece is classified as a crossing's stripe (published as `crosswalk_line`): the
/// stripes whose rows `in_crossing` is measured against.
pub(crate) fn is_crossing(metas: &[ClassMeta]) -> impl Fn(&Piece) -> bool + '_ {
    move |p: &Piece| p.decision.is_some_and(|(c, _)| metas[c].output == MarkingClass::CrosswalkLine)
}

/// How far outside an arrow's box a broken-off piece's centre may lie (m).
const ARROW_FRAGMENT_REACH: f64 = 0.5;

/// For every piece, the arrow piece it is a fragment of: a guiding-line, text or arrow piece
/// with less than half the arrow's points whose centre lies in (or within
/// `ARROW_FRAGMENT_REACH` of) the arrow's box.
fn fragment_hosts(pieces: &[Piece], metas: &[ClassMeta]) -> Vec<Option<usize>> {
    let output = |p: &Piece| p.decision.map(|(c, _)| metas[c].output);
    let arrows: Vec<usize> = (0..pieces.len()).filter(|i| output(&pieces[*i]) == Some(MarkingClass::Arrow)).collect();
    pieces
        .iter()
        .map(|p| {
            if !matches!(output(p), Some(MarkingClass::GuidingLine | MarkingClass::Text | MarkingClass::Arrow)) {
                return None;
            }
            arrows.iter().copied().find(|&a| {
                p.members.len() * 2 < pieces[a].members.len()
                    && inside_box(&pieces[a], p.shape.centroid, ARROW_FRAGMENT_REACH)
            })
        })
        .collect()
}

fn arrow_fragments(pieces: &[Piece], metas: &[ClassMeta]) -> Vec<bool> {
    fragment_hosts(pieces, metas).iter().map(Option::is_some).collect()
}

/// Assembles candidates from classified pieces. `origin` converts local to projected coordinates.
pub fn assemble(
    pieces: &mut [Piece],
    cloud: &PointCloud,
    track: Option<&TrackIndex>,
    rules: &dyn RuleEngine,
    opts: &AssembleOptions,
) -> Vec<Candidate> {
    let metas: Vec<ClassMeta> = (0..rules.class_count()).map(|c| rules.class_meta(c)).collect();
    let is_lane = |p: &Piece| p.decision.is_some_and(|(c, _)| metas[c].output == MarkingClass::LaneLine);
    let lane_idx: Vec<usize> = (0..pieces.len()).filter(|i| is_lane(&pieces[*i])).collect();
    let chains = chains::link(pieces, &lane_idx, track, opts);
    chains::fill_chain_features(pieces, &chains, opts.join_gap);
    let standard = rules.standard();
    let mut out = Vec::new();
    // Lane lines, chain by chain.
    for chain in &chains {
        let attrs_of = |i: usize| {
            let (c, _) = pieces[i].decision.unwrap();
            rules.attributes(c, &pieces[i].features)
        };
        // Colour of the chain: the attribute most of its pieces derive. Style by segment: a
        // chain that changes style (dashed to solid before a ramp) is published as one line per
        // style, each segment's style the one most of its pieces derive.
        let color = majority(chain.iter().map(|&i| attr(&attrs_of(i), "color")));
        let styles: Vec<Option<String>> = chain.iter().map(|&i| attr(&attrs_of(i), "style")).collect();
        for (lo, hi) in style_segments(&styles) {
            let segment = &chain[lo..hi];
            let style = majority(styles[lo..hi].iter().cloned());
            let merge_gap = if style.as_deref() == Some("dashed") { opts.join_gap } else { opts.bridge_gap };
            for run in chains::runs(pieces, segment, merge_gap) {
                let (c, _) = pieces[run[0]].decision.unwrap();
                out.push(lane_candidate(
                    pieces,
                    &run,
                    cloud,
                    track,
                    &metas[c],
                    &standard,
                    style.clone(),
                    color.clone(),
                    opts,
                ));
            }
        }
    }
    // Everything else, piece by piece; pieces broken off an arrow are part of it, not features.
    let fragments = arrow_fragments(pieces, &metas);
    for (_, p) in pieces.iter().enumerate().filter(|(i, p)| p.decision.is_some() && !is_lane(p) && !fragments[*i]) {
        let (c, conf) = p.decision.unwrap();
        out.push(footprint_candidate(p, cloud, &metas[c], &standard, conf));
    }
    assign_ids(&mut out);
    out.sort_by(|a, b| a.class.cmp(&b.class).then(a.station.total_cmp(&b.station)).then(a.id.cmp(&b.id)));
    out
}

/// Whether plan point `q` lies within `margin` of piece `a`'s oriented box.
fn inside_box(a: &Piece, q: [f64; 3], margin: f64) -> bool {
    let (c, u) = (a.shape.centroid, a.shape.axis);
    let (dx, dy) = (q[0] - c[0], q[1] - c[1]);
    let (along, across) = (dx * u[0] + dy * u[1], -dx * u[1] + dy * u[0]);
    let [u0, u1, v0, v1] = a.shape.extent;
    along >= u0 - margin && along <= u1 + margin && across >= v0 - margin && across <= v1 + margin
}

/// A style change takes at least this many consecutive pieces; shorter runs of another
/// style (a dash read as solid at a scan gap) stay in the segment around them.
const MIN_STYLE_RUN: usize = 3;

/// Index ranges `[lo, hi)` of a chain's pieces with one style: runs of equal style, where runs
/// shorter than `MIN_STYLE_RUN` join the segment before them (or after, at the start).
fn style_segments(styles: &[Option<String>]) -> Vec<(usize, usize)> {
    let mut runs: Vec<(usize, usize)> = Vec::new();
    for (i, s) in styles.iter().enumerate() {
        match runs.last_mut() {
            Some((_, hi)) if styles[*hi - 1] == *s => *hi = i + 1,
            _ => runs.push((i, i + 1)),
        }
    }
    let mut out: Vec<(usize, usize)> = Vec::new();
    for (lo, hi) in runs {
        let long = hi - lo >= MIN_STYLE_RUN;
        match out.last_mut() {
            // A short run, or a long one of the same style as the segment so far, extends it.
            Some(last) if !long || styles[last.0] == styles[lo] => last.1 = hi,
            // A short first segment is absorbed by the first long run after it.
            Some(last) if last.1 - last.0 < MIN_STYLE_RUN => last.1 = hi,
            _ => out.push((lo, hi)),
        }
    }
    out
}

fn attr(attrs: &[(String, String)], key: &str) -> Option<String> {
    attrs.iter().find(|(k, _)| k == key).map(|(_, v)| v.clone())
}

/// The most frequent value (ties: the smallest), `None` when no piece gives one.
fn majority(values: impl Iterator<Item = Option<String>>) -> Option<String> {
    let mut counts: std::collections::BTreeMap<String, usize> = Default::default();
    for v in values.flatten() {
        *counts.entry(v).or_default() += 1;
    }
    counts.into_iter().max_by(|a, b| a.1.cmp(&b.1).then(b.0.cmp(&a.0))).map(|(k, _)| k)
}

fn world(cloud: &PointCloud, p: [f64; 3]) -> [f64; 3] {
    [cloud.origin[0] + p[0], cloud.origin[1] + p[1], cloud.origin[2] + p[2]]
}

fn footprint_candidate(p: &Piece, cloud: &PointCloud, meta: &ClassMeta, standard: &str, confidence: f64) -> Candidate {
    let z = p.shape.centroid[2];
    let mut ring: Vec<[f64; 3]> = p.shape.corners.iter().map(|c| world(cloud, [c[0], c[1], z])).collect();
    ring.push(ring[0]);
    let f = &p.features;
    Candidate {
        id: String::new(),
        class: meta.output,
        layer: meta.layer.clone(),
        confidence,
        rule: meta.rule_id.clone(),
        standard: standard.to_string(),
        length: f.get(idx::LENGTH),
        width: f.get(idx::WIDTH),
        aspect: f.get(idx::ASPECT),
        heading_deg: f.get(idx::HEADING),
        points: p.members.len() as u64,
        mean_intensity: f.get(idx::MEAN_INTENSITY),
        style: None,
        color: None,
        geometry: Geometry::Polygon(ring),
        station: nan0(f.get(idx::STATION)),
        offset: nan0(f.get(idx::OFFSET)),
    }
}

fn nan0(v: f64) -> f64 {
    if v.is_finite() { v } else { 0.0 }
}

#[allow(clippy::too_many_arguments)]
fn lane_candidate(
    pieces: &[Piece],
    run: &[usize],
    cloud: &PointCloud,
    track: Option<&TrackIndex>,
    meta: &ClassMeta,
    standard: &str,
    style: Option<String>,
    color: Option<String>,
    opts: &AssembleOptions,
) -> Candidate {
    let line = chains::centre_line(pieces, run, cloud, track, opts.vertex_step);
    let world_line: Vec<[f64; 3]> = line.iter().map(|p| world(cloud, *p)).collect();
    let length: f64 = line.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum();
    let points: usize = run.iter().map(|&i| pieces[i].members.len()).sum();
    let weight = |i: usize| pieces[i].members.len() as f64;
    let wavg =
        |k: usize| run.iter().map(|&i| pieces[i].features.get(k) * weight(i)).sum::<f64>() / points.max(1) as f64;
    let confidence = run.iter().map(|&i| pieces[i].decision.unwrap().1 * weight(i)).sum::<f64>() / points.max(1) as f64;
    let width = wavg(idx::WIDTH);
    let (first, last) = (world_line[0], *world_line.last().unwrap());
    let heading = (90.0 - (last[1] - first[1]).atan2(last[0] - first[0]).to_degrees()).rem_euclid(180.0);
    Candidate {
        id: String::new(),
        class: meta.output,
        layer: meta.layer.clone(),
        confidence,
        rule: meta.rule_id.clone(),
        standard: standard.to_string(),
        length,
        width,
        aspect: if width > 0.0 { length / width } else { 0.0 },
        heading_deg: heading,
        points: points as u64,
        mean_intensity: wavg(idx::MEAN_INTENSITY),
        style,
        color,
        geometry: Geometry::LineString(world_line),
        station: nan0(wavg(idx::STATION)),
        offset: nan0(wavg(idx::OFFSET)),
    }
}

/// Stable ids: class plus a hash of the geometry rounded to 5 cm, so a re-run on the same input
/// gives the same ids, and a feature that moves less than the rounding keeps its id.
pub fn assign_ids(cands: &mut [Candidate]) {
    let mut seen: std::collections::BTreeMap<String, usize> = Default::default();
    for c in cands.iter_mut() {
        let mut key = String::from(c.class.as_str());
        let pts = c.geometry.points();
        let mid = pts[pts.len() / 2];
        for p in [pts[0], mid, *pts.last().unwrap()] {
            key.push_str(&format!(";{:.0},{:.0}", p[0] * 20.0, p[1] * 20.0));
        }
        let h = crate::util::hash_bytes(key.as_bytes());
        let base = format!("{}-{}", short_class(c.class), &h[..10]);
        let n = seen.entry(base.clone()).or_default();
        c.id = if *n == 0 { base.clone() } else { format!("{base}-{n}") };
        *n += 1;
    }
}

fn short_class(c: MarkingClass) -> &'static str {
    match c {
        MarkingClass::LaneLine => "ll",
        MarkingClass::StopLine => "sl",
        MarkingClass::CrosswalkLine => "cw",
        MarkingClass::GuidingLine => "gl",
        MarkingClass::Arrow => "ar",
        MarkingClass::Text => "tx",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on a 2 cm grid over rectangles `(x0, y0, x1, y1)`, plus single points.
    fn cloud_of(rects: &[(f64, f64, f64, f64)], singles: &[(f64, f64)]) -> PointCloud {
        let mut c = PointCloud::with_origin([0.0; 3]);
        for &(x0, y0, x1, y1) in rects {
            let (nx, ny) = (((x1 - x0) / 0.02) as usize, ((y1 - y0) / 0.02) as usize);
            for i in 0..=nx {
                for j in 0..=ny {
                    c.push_world([x0 + i as f64 * 0.02, y0 + j as f64 * 0.02, 0.0], 100, None, 2);
                }
            }
        }
        for &(x, y) in singles {
            c.push_world([x, y, 0.0], 100, None, 2);
        }
        c
    }

    /// A context without trajectory or intensity model, as the module tests use.
    pub(crate) fn context(cloud: &PointCloud) -> PieceContext<'_> {
        PieceContext {
            cloud,
            track: None,
            model: None,
            fill_cell: crate::features::compute::FILL_CELL,
            line_spacing: f64::NAN,
            sparse_from: u32::MAX,
            edge: None,
            level: None,
            brightness: None,
        }
    }

    #[test]
    fn bar_width_is_the_paints_width_despite_a_stray_return() {
        // A 4 m x 0.5 m stripe and one return bled 8 cm beside it: the box widens, the bar does not.
        let c = cloud_of(&[(0.0, 0.0, 4.0, 0.5)], &[(2.0, 0.58)]);
        let ctx = context(&c);
        let p = piece(&ctx, 0, (0..c.len() as u32).collect());
        assert!(p.features.get(idx::WIDTH) > 0.57, "{}", p.features.get(idx::WIDTH));
        let w = p.features.get(idx::BAR_WIDTH);
        assert!((w - 0.5).abs() < 0.02, "bar_width {w}");
        // The plain trimmed range falls short of the paint by the trimmed share.
        assert!(p.features.get(idx::TRIMMED_WIDTH) < 0.47, "{}", p.features.get(idx::TRIMMED_WIDTH));
    }

    #[test]
    fn a_row_of_stripes_joined_by_returns_in_its_gap_is_split_into_its_stripes() {
        // Two 4.5 m x 0.4 m crossing stripes 0.4 m apart, bridged by three speckle returns.
        let c = cloud_of(&[(0.0, 0.0, 4.5, 0.4), (0.0, 0.8, 4.5, 1.2)], &[(1.0, 0.5), (1.0, 0.6), (1.0, 0.7)]);
        let ctx = context(&c);
        let p = piece(&ctx, 0, (0..c.len() as u32).collect());
        let bars = split_row(&ctx, &p).expect("a row of two stripes");
        assert_eq!(bars.len(), 2);
        for b in &bars {
            assert!((b.features.get(idx::WIDTH) - 0.4).abs() < 0.03, "{}", b.features.get(idx::WIDTH));
            assert!((b.features.get(idx::LENGTH) - 4.5).abs() < 0.03);
        }
        // Without the gap's returns the stripes are two clusters anyway; with them, one piece that
        // `split_stripes` now returns as two.
        assert_eq!(split_stripes(&ctx, p).len(), 2);
    }

    #[test]
    fn short_strokes_side_by_side_and_a_solid_block_are_no_row() {
        // Three 1.2 m strokes 0.3 m apart (a glyph): shorter than any crossing bar.
        let c =
            cloud_of(&[(0.0, 0.0, 1.2, 0.1), (0.0, 0.4, 1.2, 0.5), (0.0, 0.8, 1.2, 0.9), (0.0, 0.0, 0.1, 0.9)], &[]);
        let ctx = context(&c);
        let p = piece(&ctx, 0, (0..c.len() as u32).collect());
        assert!(split_row(&ctx, &p).is_none());
        // A solid 4 m x 1 m block has no gap.
        let c = cloud_of(&[(0.0, 0.0, 4.0, 1.0)], &[]);
        let ctx = context(&c);
        let p = piece(&ctx, 0, (0..c.len() as u32).collect());
        assert!(split_row(&ctx, &p).is_none());
    }
}
