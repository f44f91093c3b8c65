//! Sparse lines: lane lines seen at grazing range — the far carriageway over a median barrier,
//! the far side of a wide road — come back as a point or two per metre, fewer than one per
//! scan line. No clustering tolerance joins points 0.5-1 m apart into a line without also
//! joining everything else, so these points are left as noise by `cluster`.
//!
//! A painted line runs at a nearly constant offset from the trajectory, so in track
//! coordinates (station, offset) its points line up however sparse they are. This module
//! searches the loose paint points (those no cluster took) window by window along the track
//! for such alignments — a small Hough search over offset and a slight slope — and links the
//! windows into tracks. A track becomes one new cluster; `make_pieces` then cuts it on the
//! station grid like any long line and the rule file classifies its pieces, with the
//! `sparse_line` feature telling the rules how the points were grouped.
//!
//! What makes an alignment a line rather than chance or a bright patch (a verge, a worn area):
//! enough points within the band, spread along the window, few points on the flanks beside
//! the band, agreement with the neighbouring windows, and (given the road surface) a share of
//! the band's returns that paint has: a line is sparse because the scan samples it sparsely,
//! so the asphalt around it is as sparse; a few bright returns along a densely sampled kerb lip
//! or seam are a few percent of their band's returns.
use crate::model::{PointCloud, TrackIndex};
use rayon::prelude::*;
use std::collections::{BTreeMap, HashMap};

/// Parameters of the search (the `sparse_*` options of the `[classify]` table).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SparseLineParams {
    /// Along-track window (m); 0 disables the search.
    pub window: f64,
    /// Fewest points within the band in one window.
    pub min_points: usize,
    /// Half-width of the band around the line (m): the paint's half-width plus the points'
    /// lateral noise at range.
    pub band: f64,
    /// Fewest consecutive windows a track spans.
    pub min_windows: usize,
    /// Least share of the surface returns within the band that are paint (0: no test).
    pub min_share: f64,
    /// Least span along its window (m) of a line found in fewer than `min_windows` windows.
    pub lone_span: f64,
}

impl Default for SparseLineParams {
    fn default() -> Self {
        SparseLineParams { window: 10.0, min_points: 6, band: 0.1, min_windows: 3, min_share: 0.1, lone_span: 3.0 }
    }
}

/// The slopes a search tries, in its own frame (across-coordinate change per metre along).
#[derive(Debug, Clone, Copy)]
struct Slopes {
    max: f64,
    steps: i32,
}

/// Along the track: lane lines follow the driven path; the vehicle's wander within its lane
/// stays well below 3 cm per metre.
const ALONG_SLOPES: Slopes = Slopes { max: 0.03, steps: 6 };
/// Across the track (station change per metre of offset): a side road's lines meet the road
/// within 30° of a right angle (tan 30° = 0.58), in steps that keep a 10 m window's ends within
/// the band.
const ACROSS_SLOPES: Slopes = Slopes { max: 0.6, steps: 30 };
/// Diagonal to the track (frames turned 45° either way): a side road's lines that meet the road
/// at 30-60°, which neither family above reaches (tan 15° = 0.27 either side of 45°), in the
/// across family's steps.
const DIAGONAL_SLOPES: Slopes = Slopes { max: 0.27, steps: 14 };
/// Clear gap along a diagonal track that ends a piece (m): below every dash module's gap
/// (Art. 138 c.3 module f, 1.0 m; TW-MOTC's dashes leave 6 m), above the spacing of a sparse
/// line's returns.
const DASH_GAP_MIN: f64 = 1.0;
/// Most lines accepted in one window (a far carriageway holds 4-5 lines).
const MAX_LINES_PER_WINDOW: usize = 8;
/// Outer edge of the flanks beside the band, in band half-widths.
const FLANK_BANDS: f64 = 5.0;
/// Along-window bins (m) whose occupancy tells a line (spread along) from a blob.
const SPREAD_BIN: f64 = 1.0;

/// One alignment found in one window.
#[derive(Debug, Clone)]
struct WindowLine {
    window: i64,
    /// Offset at the window's centre station, and slope.
    centre: f64,
    slope: f64,
    members: Vec<u32>,
    /// Occupied `SPREAD_BIN` bins along the window.
    spread: usize,
    /// Points on the flanks beside the band.
    flanks: usize,
}

/// Groups loose points of `cloud` (label `>= n_clusters`) into sparse-line tracks, labelled
/// `n_clusters..`; returns the new cluster count. Deterministic: windows are searched in
/// station order, candidates in a fixed order, ties broken by index.
///
/// `surface`: the road-surface returns (paint included) in track coordinates, as
/// [`track_coords`] gives them, for the share test of [`SparseLineParams::min_share`]; `None`
/// skips that test.
pub fn group(
    cloud: &PointCloud,
    labels: &mut [u32],
    n_clusters: usize,
    track: &TrackIndex,
    p: &SparseLineParams,
    surface: Option<&[(u32, f64, f64)]>,
) -> usize {
    if p.window <= 0.0 || p.min_points < 3 {
        return n_clusters;
    }
    let loose: Vec<u32> = (0..labels.len() as u32).filter(|&i| labels[i as usize] as usize >= n_clusters).collect();
    let mut windows: BTreeMap<i64, Vec<(u32, f64, f64)>> = BTreeMap::new();
    for c in coords_of(&loose, cloud, track) {
        windows.entry((c.1 / p.window).floor() as i64).or_default().push(c);
    }
    // The surface's returns by window of each frame (along: station, offset; across: swapped).
    let surface_coords: &[(u32, f64, f64)] = match surface {
        Some(s) if p.min_share > 0.0 => s,
        _ => &[],
    };
    let by_window = |frame: fn(&(u32, f64, f64)) -> (f64, f64)| {
        let mut w: BTreeMap<i64, Vec<(f64, f64)>> = BTreeMap::new();
        for c in surface_coords {
            let (s, d) = frame(c);
            w.entry((s / p.window).floor() as i64).or_default().push((s, d));
        }
        w
    };
    let (along_surface, across_surface) = (by_window(|c| (c.1, c.2)), by_window(|c| (c.2, c.1)));
    let (left_surface, right_surface) = (by_window(|c| diagonal(c, 1.0)), by_window(|c| diagonal(c, -1.0)));
    let has_surface = surface.is_some() && p.min_share > 0.0;
    let surface_of = |w: &BTreeMap<i64, Vec<(f64, f64)>>, k: i64| -> Option<Vec<(f64, f64)>> {
        has_surface.then(|| w.get(&k).cloned().unwrap_or_default())
    };
    let found: Vec<Vec<WindowLine>> = windows
        .into_par_iter()
        .map(|(k, pts)| search_window(k, &pts, surface_of(&along_surface, k).as_deref(), p, ALONG_SLOPES))
        .collect::<Vec<_>>();
    let tracks = link(found.into_iter().flatten().collect(), p);
    let mut next = n_clusters;
    let mut taken = vec![false; labels.len()];
    for t in tracks {
        for m in t.iter().flat_map(|w| &w.members) {
            labels[*m as usize] = next as u32;
            taken[*m as usize] = true;
        }
        next += 1;
    }
    // Across the track: a side road's lane and edge lines beyond the carriageway's edge, seen
    // over the junction mouth at grazing range. The same search in the swapped frame (windows
    // along the offset, lines at a near-constant station); the corridor shows only their first
    // metres, so one window suffices when the line spans a dash (`lone_span`).
    let across: Vec<(u32, f64, f64)> = coords_of(&loose, cloud, track)
        .into_iter()
        .filter(|c| !taken[c.0 as usize])
        .map(|(i, station, offset)| (i, offset, station))
        .collect();
    let mut windows: BTreeMap<i64, Vec<(u32, f64, f64)>> = BTreeMap::new();
    for c in across {
        windows.entry((c.1 / p.window).floor() as i64).or_default().push(c);
    }
    let found: Vec<Vec<WindowLine>> = windows
        .into_par_iter()
        .map(|(k, pts)| search_window(k, &pts, surface_of(&across_surface, k).as_deref(), p, ACROSS_SLOPES))
        .collect::<Vec<_>>();
    let single = SparseLineParams { min_windows: 1, ..*p };
    // `along`: each point's coordinate along its frame, when a track is to be cut at its gaps.
    let accept = |found: Vec<Vec<WindowLine>>,
                  along: Option<&HashMap<u32, f64>>,
                  labels: &mut [u32],
                  taken: &mut [bool],
                  next: &mut usize| {
        for t in link(found.into_iter().flatten().collect(), &single) {
            // Without neighbouring windows to agree with, a lone window's line must span a dash
            // (`lone_span`) and stand on clean asphalt: flanks at most half as dense as the rule
            // above allows.
            let lone = t.len() < p.min_windows;
            // Diagonally (`along` given) the search tries twice the headings in both frames: its
            // flanks must be cleaner still, at most a third as dense.
            let flank_share = if along.is_some() { 3 } else { 2 };
            // ... and hold twice the points a window's line needs: no neighbour's agreement
            // backs a few chance returns in a row.
            let points: usize = t.iter().map(|w| w.members.len()).sum();
            if lone
                && (spread(&t, p) < p.lone_span.min(p.window)
                    || points < 2 * p.min_points
                    || t.iter().any(|w| flank_share * w.flanks > w.members.len()))
            {
                continue;
            }
            let mut members: Vec<u32> = t.iter().flat_map(|w| w.members.iter().copied()).collect();
            if let Some(along) = along {
                members.sort_by(|a, b| along[a].total_cmp(&along[b]).then(a.cmp(b)));
            }
            for (k, m) in members.iter().enumerate() {
                // A gap along the line wider than any dash module's ends the piece: the line's
                // next dash is a piece of its own, as clustering would have made it.
                if let Some(along) = along
                    && k > 0
                    && along[m] - along[&members[k - 1]] > DASH_GAP_MIN
                {
                    *next += 1;
                }
                labels[*m as usize] = *next as u32;
                taken[*m as usize] = true;
            }
            *next += 1;
        }
    };
    accept(found, None, labels, &mut taken, &mut next);
    // Diagonal to the track: a side road meeting the road at 30-60°, the same search in frames
    // turned 45° either way, on what the other searches left. Only with the road surface known:
    // across 30-60° of headings and offsets, chance alignments in bright scatter (a verge) are
    // many, and the share of the band's returns that are paint is what tells a line from them.
    let diagonal_frames: &[(f64, &BTreeMap<i64, Vec<(f64, f64)>>)] =
        if has_surface { &[(1.0, &left_surface), (-1.0, &right_surface)] } else { &[] };
    for &(sign, frame_surface) in diagonal_frames {
        let mut windows: BTreeMap<i64, Vec<(u32, f64, f64)>> = BTreeMap::new();
        let mut along: HashMap<u32, f64> = HashMap::new();
        for c in coords_of(&loose, cloud, track).into_iter().filter(|c| !taken[c.0 as usize]) {
            let (u, v) = diagonal(&c, sign);
            windows.entry((u / p.window).floor() as i64).or_default().push((c.0, u, v));
            along.insert(c.0, u);
        }
        let found: Vec<Vec<WindowLine>> = windows
            .into_par_iter()
            .map(|(k, pts)| search_window(k, &pts, surface_of(frame_surface, k).as_deref(), p, DIAGONAL_SLOPES))
            .collect::<Vec<_>>();
        accept(found, Some(&along), labels, &mut taken, &mut next);
    }
    next
}

/// (along, across) of a point in track coordinates in the frame turned 45° towards the left
/// (`sign` 1) or the right (-1) of the track.
fn diagonal(c: &(u32, f64, f64), sign: f64) -> (f64, f64) {
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let (s, d) = (c.1, sign * c.2);
    (h * (s + d), h * (d - s))
}

/// (index, station, offset) of the points `idx` of `cloud` with finite track coordinates, in
/// the order of `idx`.
pub fn track_coords(idx: &[u32], cloud: &PointCloud, track: &TrackIndex) -> Vec<(u32, f64, f64)> {
    coords_of(idx, cloud, track)
}

/// (index, station, offset) of the points `idx` with finite track coordinates.
fn coords_of(idx: &[u32], cloud: &PointCloud, track: &TrackIndex) -> Vec<(u32, f64, f64)> {
    let (o, to) = (cloud.origin, track.origin());
    idx.par_iter()
        .map(|&i| {
            let q = cloud.xyz[i as usize];
            let t = track.project_local([q[0] as f64 + o[0] - to[0], q[1] as f64 + o[1] - to[1]]);
            (i, t.station, t.offset)
        })
        .filter(|c| c.1.is_finite() && c.2.is_finite())
        .collect()
}

/// Occupied `SPREAD_BIN` bins of a track along its search frame (m).
fn spread(t: &[WindowLine], p: &SparseLineParams) -> f64 {
    t.iter().map(|w| w.spread as f64 * SPREAD_BIN).sum::<f64>().min(t.len() as f64 * p.window)
}

/// The alignments of one window, best first, each taking its points away from the next;
/// `surface`: the road surface's returns in the window (frame coordinates), if known.
fn search_window(
    window: i64,
    pts: &[(u32, f64, f64)],
    surface: Option<&[(f64, f64)]>,
    p: &SparseLineParams,
    slopes: Slopes,
) -> Vec<WindowLine> {
    let mid = (window as f64 + 0.5) * p.window;
    let mut left: Vec<(u32, f64, f64)> = pts.to_vec();
    let mut out = Vec::new();
    while left.len() >= p.min_points && out.len() < MAX_LINES_PER_WINDOW {
        let Some((centre, slope, n)) = best_alignment(&left, mid, p.band, slopes) else { break };
        if n < p.min_points {
            break;
        }
        let resid = |&(_, s, d): &(u32, f64, f64)| d - centre - slope * (s - mid);
        let (inside, rest): (Vec<(u32, f64, f64)>, Vec<(u32, f64, f64)>) =
            left.iter().partition(|q| resid(q).abs() <= p.band);
        // Spread along the window: a line, not a blob (a glyph, a patch of bright grass).
        let bins = ((p.window / SPREAD_BIN).ceil() as usize).max(1);
        let mut seen = vec![false; bins];
        for q in &inside {
            seen[(((q.1 - mid) / SPREAD_BIN + bins as f64 / 2.0).floor().max(0.0) as usize).min(bins - 1)] = true;
        }
        let spread = seen.iter().filter(|s| **s).count();
        // Flanks, 4 band widths each side: paint beside a line is bare asphalt, while a bright
        // area (or chance) puts points there too. The flanks' density must stay below a
        // quarter of the band's: flanks / (8 band) <= inside / (2 band) / 4.
        // Counted over all the window's points: spent points of an earlier search still count.
        let flanks = pts.iter().filter(|q| (p.band..FLANK_BANDS * p.band).contains(&resid(q).abs())).count();
        // Paint's share of the band's returns: the scan samples the line as densely as the
        // asphalt beside it (see the module doc).
        let share_ok = surface.is_none_or(|sf| {
            let all = sf.iter().filter(|&&(s, d)| (d - centre - slope * (s - mid)).abs() <= p.band).count();
            inside.len() as f64 >= p.min_share * all.max(inside.len()) as f64
        });
        if spread * 2 >= p.min_points && flanks <= inside.len() && share_ok {
            let members = inside.iter().map(|q| q.0).collect();
            out.push(WindowLine { window, centre, slope, members, spread, flanks });
        }
        // Either way its points are spent: the next search looks for another line.
        left = rest;
    }
    out
}

/// The (centre offset, slope, count) with most points within `band`, over the slope steps;
/// for each slope the densest band of residual offsets by a sliding window over the sorted
/// values. Ties go to the smaller |slope|, then the smaller centre.
fn best_alignment(pts: &[(u32, f64, f64)], mid: f64, band: f64, slopes: Slopes) -> Option<(f64, f64, usize)> {
    let mut best: Option<(f64, f64, usize)> = None;
    let mut ds: Vec<f64> = Vec::with_capacity(pts.len());
    let (mut counts, mut sorted): (Vec<u32>, Vec<f64>) = (Vec::new(), Vec::with_capacity(pts.len()));
    let order = (0..=slopes.steps).flat_map(|k| if k == 0 { vec![0] } else { vec![k, -k] });
    for k in order {
        let slope = slopes.max * k as f64 / slopes.steps as f64;
        ds.clear();
        ds.extend(pts.iter().map(|&(_, s, d)| d - slope * (s - mid)));
        // Residuals in buckets of a quarter band (the bucket index never decreases with the
        // value, so buckets in order, each sorted, are the sorted residuals). A run spans at
        // most 2 band, i.e. at most ten consecutive buckets (one more for rounding): when no
        // ten hold more points than the best run so far, this slope cannot win (a win needs
        // strictly more) and is skipped.
        let w = 0.25 * band;
        let (lo, hi) = ds.iter().fold((f64::MAX, f64::MIN), |(lo, hi), d| (lo.min(*d), hi.max(*d)));
        let nb = if w > 0.0 && hi >= lo { ((hi - lo) / w) as usize + 1 } else { usize::MAX };
        if nb <= 4 * ds.len() + 4096 {
            let bucket = |d: f64| (((d - lo) / w) as usize).min(nb - 1);
            counts.clear();
            counts.resize(nb + 1, 0);
            for d in &ds {
                counts[bucket(*d) + 1] += 1;
            }
            if let Some(b) = best {
                let mut window: u32 = counts[1..].iter().take(10).sum();
                let mut most = window;
                for i in 10..nb {
                    window = window + counts[i + 1] - counts[i + 1 - 10];
                    most = most.max(window);
                }
                if most as usize <= b.2 {
                    continue;
                }
            }
            for i in 1..=nb {
                counts[i] += counts[i - 1];
            }
            sorted.clear();
            sorted.resize(ds.len(), 0.0);
            let mut next = counts.clone();
            for d in &ds {
                let b = bucket(*d);
                sorted[next[b] as usize] = *d;
                next[b] += 1;
            }
            for i in 0..nb {
                sorted[counts[i] as usize..counts[i + 1] as usize].sort_unstable_by(f64::total_cmp);
            }
            std::mem::swap(&mut ds, &mut sorted);
        } else {
            ds.sort_unstable_by(f64::total_cmp);
        }
        let mut j = 0;
        for i in 0..ds.len() {
            while ds[i] - ds[j] > 2.0 * band {
                j += 1;
            }
            let n = i + 1 - j;
            if best.is_none_or(|b| n > b.2) {
                // Centre of the run: the median of the points in it.
                best = Some((ds[(i + j) / 2], slope, n));
            }
        }
    }
    best
}

/// Links window alignments into tracks: an alignment continues a track when its offset at
/// the windows' common border agrees within the band (one empty window may lie between).
/// Tracks shorter than `min_windows` windows are dropped.
fn link(mut lines: Vec<WindowLine>, p: &SparseLineParams) -> Vec<Vec<WindowLine>> {
    lines.sort_by(|a, b| a.window.cmp(&b.window).then(a.centre.total_cmp(&b.centre)));
    let mut tracks: Vec<Vec<WindowLine>> = Vec::new();
    let at = |w: &WindowLine, station: f64| w.centre + w.slope * (station - (w.window as f64 + 0.5) * p.window);
    for line in lines {
        let start = line.window as f64 * p.window;
        let best = tracks
            .iter()
            .enumerate()
            .filter(|(_, t)| {
                let last = t.last().unwrap();
                (1..=2).contains(&(line.window - last.window))
            })
            .map(|(k, t)| (k, (at(t.last().unwrap(), start) - at(&line, start)).abs()))
            .filter(|(_, d)| *d <= 2.0 * p.band)
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        match best {
            Some((k, _)) if tracks[k].last().unwrap().window != line.window => tracks[k].push(line),
            _ => tracks.push(vec![line]),
        }
    }
    tracks.retain(|t| t.len() >= p.min_windows);
    tracks
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{TrackIndex, Trajectory};

    /// A straight track along +x from x = -10 m, origin at 0.
    fn track_east(length: f64) -> TrackIndex {
        let samples = (length / 5.0) as usize + 5;
        TrackIndex::new(&Trajectory::straight_east([-10.0, 0.0], samples, 5.0), [0.0; 3], 30.0)
    }

    /// A cloud of points at (x, y) with the track along +x (offset = y).
    fn cloud(points: &[[f64; 2]]) -> PointCloud {
        let mut c = PointCloud::default();
        for q in points {
            c.xyz.push([q[0] as f32, q[1] as f32, 0.0]);
            c.intensity.push(1000);
        }
        c
    }

    /// A deterministic pseudo-random sequence in [0, 1).
    fn lcg(state: &mut u64) -> f64 {
        *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn a_line_of_one_point_per_metre_is_one_track_and_scattered_points_are_not() {
        let track = track_east(200.0);
        let mut pts = Vec::new();
        let mut r = 7u64;
        // The line: ~1.2 points per metre at offset 18.8, lateral noise ±5 cm, random gaps.
        let mut s = 0.0;
        while s < 150.0 {
            s += 0.2 + 1.2 * lcg(&mut r);
            pts.push([s, 18.8 + 0.1 * (lcg(&mut r) - 0.5)]);
        }
        let line_points = pts.len();
        // Bright scatter over a 6 m wide strip (a verge): 2 points per square metre.
        for _ in 0..1800 {
            pts.push([150.0 * lcg(&mut r), -16.0 - 6.0 * lcg(&mut r)]);
        }
        let c = cloud(&pts);
        let mut labels = vec![u32::MAX; c.len()];
        let n = group(&c, &mut labels, 0, &track, &SparseLineParams::default(), None);
        assert!(n >= 1, "no track found");
        let on_line = labels[..line_points].iter().filter(|l| **l == labels[0]).count();
        assert!(on_line as f64 > 0.9 * line_points as f64, "{on_line} of {line_points} line points in its track");
        let scatter_taken = labels[line_points..].iter().filter(|l| **l != u32::MAX).count();
        assert!(scatter_taken < 30, "{scatter_taken} scatter points made into lines");
    }

    #[test]
    fn a_side_roads_line_across_the_track_is_found_in_one_window_and_scatter_is_not() {
        let track = track_east(200.0);
        let mut r = 11u64;
        // A side road's edge line at 80° to the track: 15-20 m out (the corridor's last metres),
        // one point per 0.35 m on a single scan line, near-constant station 101.9.
        let mut pts: Vec<[f64; 2]> = (0..14)
            .map(|k| {
                let d = 15.2 + 0.35 * k as f64;
                [101.9 + 0.176 * (d - 15.0) + 0.04 * (lcg(&mut r) - 0.5), d]
            })
            .collect();
        let line_points = pts.len();
        // Bright scatter across the other side's mouth: 1.5 points per square metre.
        for _ in 0..120 {
            pts.push([130.0 + 8.0 * lcg(&mut r), -12.0 - 10.0 * lcg(&mut r)]);
        }
        let c = cloud(&pts);
        let mut labels = vec![u32::MAX; c.len()];
        let n = group(&c, &mut labels, 0, &track, &SparseLineParams::default(), None);
        assert_eq!(n, 1, "one track expected");
        assert!(labels[..line_points].iter().filter(|l| **l == 0).count() >= line_points - 1);
        let scatter_taken = labels[line_points..].iter().filter(|l| **l != u32::MAX).count();
        assert_eq!(scatter_taken, 0);
        // A single window's line must span a dash (`lone_span`, 3 m): 8 returns over 2 m, as
        // many as a sparse dash holds, are no line.
        let short: Vec<[f64; 2]> = (0..8).map(|k| [101.9, 15.2 + 0.25 * k as f64]).collect();
        let short = cloud(&short);
        let mut labels = vec![u32::MAX; short.len()];
        assert_eq!(group(&short, &mut labels, 0, &track, &SparseLineParams::default(), None), 0);
        // A 4 m stretch of the line (12 returns, twice a window's least) is found alone; not
        // where a lone line must span 7 m; 11 returns are too few alone.
        let dash = cloud(&pts[2..line_points]);
        let mut labels = vec![u32::MAX; dash.len()];
        assert_eq!(group(&dash, &mut labels, 0, &track, &SparseLineParams::default(), None), 1);
        let fewer = cloud(&pts[3..line_points]);
        let mut labels = vec![u32::MAX; fewer.len()];
        assert_eq!(group(&fewer, &mut labels, 0, &track, &SparseLineParams::default(), None), 0);
        let longer = SparseLineParams { lone_span: 7.0, ..SparseLineParams::default() };
        let mut labels = vec![u32::MAX; dash.len()];
        assert_eq!(group(&dash, &mut labels, 0, &track, &longer, None), 0);
    }

    #[test]
    fn a_side_roads_dashes_at_45_degrees_are_found_and_a_bright_verge_is_not() {
        let track = track_east(200.0);
        let mut r = 3u64;
        // A side road's dashed line at 45° to the track, 8-16 m out: 4 m dashes, 6 m gaps, a
        // return every 0.3 m along them (grazing range), lateral noise ±3 cm.
        let mut pts: Vec<[f64; 2]> = Vec::new();
        for dash in 0..2 {
            let mut t = 10.0 * dash as f64;
            while t < 10.0 * dash as f64 + 4.0 {
                let (u, n) = (t * std::f64::consts::FRAC_1_SQRT_2, 0.06 * (lcg(&mut r) - 0.5));
                pts.push([100.0 + u - n, 8.0 + u + n]);
                t += 0.3;
            }
        }
        let line_points = pts.len();
        // A bright verge on the other side (a strip 2.5 m wide along the road, as verges are):
        // 2 returns per square metre among 25 of grass.
        for _ in 0..200 {
            pts.push([50.0 + 40.0 * lcg(&mut r), -10.0 - 2.5 * lcg(&mut r)]);
        }
        let c = cloud(&pts);
        // The road surface: the paint, the verge's bright returns and asphalt around both
        // (grazing range by the line: 3 returns per square metre; 25 on the verge).
        let mut surface_pts = pts.clone();
        for _ in 0..(3.0 * 30.0 * 30.0) as usize {
            surface_pts.push([85.0 + 30.0 * lcg(&mut r), 2.0 + 30.0 * lcg(&mut r)]);
        }
        for _ in 0..(25.0 * 40.0 * 2.5) as usize {
            surface_pts.push([50.0 + 40.0 * lcg(&mut r), -10.0 - 2.5 * lcg(&mut r)]);
        }
        let sc = cloud(&surface_pts);
        let idx: Vec<u32> = (0..sc.len() as u32).collect();
        let surface = track_coords(&idx, &sc, &track);
        let mut labels = vec![u32::MAX; c.len()];
        let n = group(&c, &mut labels, 0, &track, &SparseLineParams::default(), Some(&surface));
        assert!(n >= 2, "the dashes found");
        let found = labels[..line_points].iter().filter(|l| **l != u32::MAX).count();
        assert!(found as f64 >= 0.9 * line_points as f64, "{found} of {line_points} dash returns");
        // The dashes are two pieces, cut at the 6 m gap.
        assert!(labels[..line_points / 2 - 1].iter().all(|l| *l == labels[0]));
        assert!(labels[line_points / 2 + 1..line_points].iter().all(|l| *l == labels[line_points - 1]));
        assert_ne!(labels[0], labels[line_points - 1]);
        // No chance alignment in the verge: across its 2.5 m no heading of 30-90° spans half a
        // window, and along it the share of paint among the returns is too low.
        let scatter_taken = labels[line_points..].iter().filter(|l| **l != u32::MAX).count();
        assert_eq!(scatter_taken, 0, "verge returns made into lines");
        assert_eq!(n, 2, "one piece a dash");
    }

    #[test]
    fn clustered_points_are_left_alone_and_short_runs_are_no_track() {
        let track = track_east(100.0);
        // 15 m of line: fewer than min_windows windows of 10 m.
        let pts: Vec<[f64; 2]> = (0..15).map(|k| [40.0 + k as f64, 5.0]).collect();
        let c = cloud(&pts);
        let mut labels = vec![u32::MAX; c.len()];
        assert_eq!(group(&c, &mut labels, 0, &track, &SparseLineParams::default(), None), 0);
        // Points already in cluster 0 are never relabelled.
        let long: Vec<[f64; 2]> = (0..80).map(|k| [k as f64, 5.0]).collect();
        let c = cloud(&long);
        let mut labels = vec![0u32; c.len()];
        assert_eq!(group(&c, &mut labels, 1, &track, &SparseLineParams::default(), None), 1);
        assert!(labels.iter().all(|l| *l == 0));
    }
    /// The same sparse alignment (a point or two per metre) is a line where the scan samples
    /// the road as sparsely (grazing range: the asphalt around it returns a few points per
    /// square metre) and no line where the road around it is densely sampled (a few bright
    /// returns along a kerb lip, 4 m from the track).
    #[test]
    fn a_sparse_alignment_on_densely_sampled_asphalt_is_no_line() {
        let track = track_east(200.0);
        let mut r = 5u64;
        let mut line = Vec::new();
        let mut s = 0.0;
        while s < 100.0 {
            s += 0.2 + 1.2 * lcg(&mut r);
            line.push([s, 4.3 + 0.1 * (lcg(&mut r) - 0.5)]);
        }
        let c = cloud(&line);
        // Asphalt around it, 3-6 m from the track, at `per_m2` returns per square metre; the
        // line's own points are road surface too.
        let surface_at = |per_m2: f64, r: &mut u64| {
            let mut pts = line.clone();
            for _ in 0..(per_m2 * 100.0 * 3.0) as usize {
                pts.push([100.0 * lcg(r), 3.0 + 3.0 * lcg(r)]);
            }
            cloud(&pts)
        };
        for (per_m2, is_line) in [(4.0, true), (400.0, false)] {
            let surface = surface_at(per_m2, &mut r);
            let idx: Vec<u32> = (0..surface.len() as u32).collect();
            let coords = track_coords(&idx, &surface, &track);
            let mut labels = vec![u32::MAX; c.len()];
            let n = group(&c, &mut labels, 0, &track, &SparseLineParams::default(), Some(&coords));
            assert_eq!(n >= 1, is_line, "{per_m2} returns per m2: {n} tracks");
            // Without the surface the share is not tested: a line either way.
            let mut labels = vec![u32::MAX; c.len()];
            assert!(group(&c, &mut labels, 0, &track, &SparseLineParams::default(), None) >= 1);
        }
    }
}
