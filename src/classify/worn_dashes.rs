//! Worn dashes: a dashed line whose paint has worn down to a few tens of percent above the
//! asphalt comes back from the intensity split as nothing, or as scattered points no cluster
//! holds, though the dash is still there: over its whole footprint the returns are brighter than
//! the asphalt beside it. Point by point that contrast drowns in the asphalt's own spread (a
//! third of its mean on the foreign surveys); summed over the hundreds of returns a dash holds it
//! is plain.
//!
//! So the search starts from the lane-line pieces the rules found and looks where the line goes
//! on: along the track, at the piece's offset and slope, beyond each end up to `reach` (the
//! longest dash module of the standards: a gap and a dash). There it compares, in 25 cm bins, the
//! returns in the line's band with those on both flanks of it: a run of bins at least
//! `min_length` long whose band is brighter than the flanks beyond chance (a z-score over the
//! run's returns) and by a contrast of at least `min_contrast` is a dash, and the returns of the
//! band over the run are its points. The rules then classify the new piece like any other: the
//! search only offers them the footprint.
use crate::model::PointCloud;
use rayon::prelude::*;

/// Parameters (the `worn_dash_*` options of the `[classify]` table).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct WornDashParams {
    /// How far beyond a line piece's end the search looks (m); 0 disables it.
    pub reach: f64,
    /// Shortest run taken as a dash (m).
    pub min_length: f64,
    /// Least contrast of the band's median over the flanks' (a ratio).
    pub min_contrast: f64,
    /// Least z-score of the run's mean log-contrast.
    pub min_z: f64,
}

impl Default for WornDashParams {
    fn default() -> Self {
        WornDashParams { reach: 12.0, min_length: 1.5, min_contrast: 1.2, min_z: 6.0 }
    }
}

/// Shortest gap between two dashes of a line (m): the shipped standards' dash modules leave at
/// least a metre (TW-MOTC Art. 182 4 m / 6 m, Art. 189-1 1 m / 2 m; it-cds Art. 138 3 m / 4.5 m).
const MIN_GAP: f64 = 1.0;
/// Bin length along the line (m).
const BIN: f64 = 0.25;
/// The band is the line's half-width plus this (m): the points' scatter.
const BAND_MARGIN: f64 = 0.03;
/// The flanks run from this far outside the band (m) ...
const FLANK_FROM: f64 = 0.15;
/// ... to this far (m): asphalt of the same lane, short of a neighbouring line.
const FLANK_TO: f64 = 0.6;
/// A bin's contrast is taken against the flanks within this many bins each side (the flanks'
/// median needs a few tens of returns).
const FLANK_BINS: usize = 2;
/// Fewest returns in a bin's band for it to count: a 25 cm bin of a 10-15 cm line holds tens
/// of returns where the scan samples densely enough to tell a worn dash; at far range, a few
/// returns a bin cannot (their contrast is the range fall-off's as much as the paint's).
const MIN_BAND_POINTS: usize = 8;
/// A run may bridge this many bins that fall short (a bare spot).
const MAX_HOLE_BINS: usize = 1;
/// A bin belongs to a run when its log-contrast reaches this share of ln(min_contrast).
const BIN_SHARE: f64 = 0.5;

/// A run is a dash of the seed's line only when its shoulders (between the band and the
/// flanks) are brighter than the flanks by less than this share of the band's own contrast.
const SHOULDER_SHARE: f64 = 0.5;

/// Share of the returns dropped at each end for a trimmed mean (a stray bright return, a
/// dark hole).
const TRIM: f64 = 0.1;

/// Mean of sorted `v` without its `TRIM` share at each end.
fn trimmed_mean(v: &[f64]) -> f64 {
    let k = (TRIM * v.len() as f64).floor() as usize;
    let core = &v[k..v.len() - k];
    core.iter().sum::<f64>() / core.len() as f64
}

/// A line piece to search beyond: station range, offset at `s0` and slope, band half-width.
/// With a `frame`, these are in the seed's own frame (along and across the line) instead of
/// the track's.
#[derive(Debug, Clone, Copy)]
pub struct LineSeed {
    pub s_lo: f64,
    pub s_hi: f64,
    pub s0: f64,
    pub offset0: f64,
    pub slope: f64,
    pub half_width: f64,
    pub frame: Option<SeedFrame>,
}

/// The own frame of a seed at an angle to the track (a side road's line across the junction
/// mouth): its origin and unit direction in (station, offset) coordinates. Near the track these
/// are a plane's coordinates, so the line runs straight in them as on the ground.
#[derive(Debug, Clone, Copy)]
pub struct SeedFrame {
    pub origin: (f64, f64),
    pub dir: (f64, f64),
}

impl SeedFrame {
    /// (along, across) of a (station, offset).
    fn to_local(&self, s: f64, d: f64) -> (f64, f64) {
        let (ds, dd) = (s - self.origin.0, d - self.origin.1);
        (ds * self.dir.0 + dd * self.dir.1, -ds * self.dir.1 + dd * self.dir.0)
    }
    /// (station, offset) of an (along, across).
    fn to_track(&self, u: f64, v: f64) -> (f64, f64) {
        (self.origin.0 + u * self.dir.0 - v * self.dir.1, self.origin.1 + u * self.dir.1 + v * self.dir.0)
    }
}

impl LineSeed {
    /// The seed of a line with points `st` (station, offset), in its own frame: origin at
    /// their mean, along their principal direction. `None` for fewer than 3 points.
    pub fn in_own_frame(st: &[(f64, f64)], half_width: f64) -> Option<LineSeed> {
        if st.len() < 3 {
            return None;
        }
        let n = st.len() as f64;
        let (ms, md) = (st.iter().map(|c| c.0).sum::<f64>() / n, st.iter().map(|c| c.1).sum::<f64>() / n);
        let (mut sss, mut sdd, mut ssd) = (0.0, 0.0, 0.0);
        for c in st {
            let (a, b) = (c.0 - ms, c.1 - md);
            sss += a * a;
            sdd += b * b;
            ssd += a * b;
        }
        let theta = 0.5 * (2.0 * ssd).atan2(sss - sdd);
        let frame = SeedFrame { origin: (ms, md), dir: (theta.cos(), theta.sin()) };
        let (u_lo, u_hi) = st.iter().fold((f64::MAX, f64::MIN), |(a, b), c| {
            let u = frame.to_local(c.0, c.1).0;
            (a.min(u), b.max(u))
        });
        Some(LineSeed { s_lo: u_lo, s_hi: u_hi, s0: 0.0, offset0: 0.0, slope: 0.0, half_width, frame: Some(frame) })
    }

    fn offset_at(&self, s: f64) -> f64 {
        self.offset0 + self.slope * (s - self.s0)
    }
}

/// What a surface return is before the search.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Seen {
    /// Asphalt to the intensity split.
    Surface,
    /// Paint no rule classified (loose, or in an unclassified piece): a worn dash's brighter
    /// parts, which its run takes with the rest.
    Loose,
    /// Paint of a classified piece: the line (or another marking) is seen there.
    Marked,
}

/// One surface return in track coordinates: index into the surface cloud, station, offset,
/// ln(intensity), what it is already (paint is never a flank).
#[derive(Debug, Clone, Copy)]
pub struct SurfacePoint {
    pub index: u32,
    pub station: f64,
    pub offset: f64,
    pub log_i: f64,
    pub seen: Seen,
}

/// Surface returns sorted by station (ties by index), for the band searches, from their
/// (index into `cloud`, station, offset) (`sparse_lines::track_coords`; returns without
/// intensity are left out).
pub fn surface_points(cloud: &PointCloud, coords: &[(u32, f64, f64)], seen: &[Seen]) -> Vec<SurfacePoint> {
    let mut pts: Vec<SurfacePoint> = coords
        .par_iter()
        .filter_map(|&(i, station, offset)| {
            let intensity = cloud.intensity[i as usize];
            (intensity > 0).then(|| SurfacePoint {
                index: i,
                station,
                offset,
                log_i: (intensity as f64).ln(),
                seen: seen[i as usize],
            })
        })
        .collect();
    pts.par_sort_unstable_by(|a, b| a.station.total_cmp(&b.station).then(a.index.cmp(&b.index)));
    pts
}

/// The worn dashes beyond the ends of `seeds`: per dash, the indices (into the surface cloud)
/// of its returns. `taken` marks returns already given to a dash (updated). Deterministic:
/// seeds in order, each end in turn.
pub fn find(surface: &[SurfacePoint], seeds: &[LineSeed], p: &WornDashParams, taken: &mut [bool]) -> Vec<Vec<u32>> {
    if p.reach <= 0.0 || surface.is_empty() {
        return Vec::new();
    }
    let lanes = OffsetLanes::new(surface);
    let mut out = Vec::new();
    for seed in seeds {
        match seed.frame {
            None => {
                for dir in [1.0f64, -1.0] {
                    // A gap clear of the piece's end: the next dash begins after one.
                    let start = if dir > 0.0 { seed.s_hi + MIN_GAP } else { seed.s_lo - MIN_GAP };
                    if let Some(dash) = search(surface, &lanes, seed, start, dir, p, taken) {
                        for &k in &dash {
                            taken[k] = true;
                        }
                        out.push(dash.iter().map(|&k| surface[k].index).collect());
                    }
                }
            }
            Some(frame) => {
                // The same search over the returns around the line, in its own frame.
                let (local, global) = local_surface(surface, &lanes, seed, &frame, p.reach);
                let local_lanes = OffsetLanes::new(&local);
                let mut local_taken: Vec<bool> = global.iter().map(|&g| taken[g]).collect();
                for dir in [1.0f64, -1.0] {
                    let start = if dir > 0.0 { seed.s_hi + MIN_GAP } else { seed.s_lo - MIN_GAP };
                    if let Some(dash) = search(&local, &local_lanes, seed, start, dir, p, &local_taken) {
                        for &k in &dash {
                            local_taken[k] = true;
                            taken[global[k]] = true;
                        }
                        out.push(dash.iter().map(|&k| local[k].index).collect());
                    }
                }
            }
        }
    }
    out
}

/// The surface returns within reach of a seed with its own frame, in that frame (station =
/// along the line, offset = across it), sorted along it (ties by index), and each one's
/// position in `surface`.
fn local_surface(
    surface: &[SurfacePoint],
    lanes: &OffsetLanes,
    seed: &LineSeed,
    frame: &SeedFrame,
    reach: f64,
) -> (Vec<SurfacePoint>, Vec<usize>) {
    let (u_lo, u_hi) = (seed.s_lo - MIN_GAP - reach, seed.s_hi + MIN_GAP + reach);
    let v_max = MAX_SHIFT + seed.half_width + BAND_MARGIN + FLANK_TO.max(FLANK_FROM + SHIFT_FLANK);
    let corners = [(u_lo, -v_max), (u_lo, v_max), (u_hi, -v_max), (u_hi, v_max)].map(|(u, v)| frame.to_track(u, v));
    let (s_lo, s_hi, d_lo, d_hi) = corners.iter().fold((f64::MAX, f64::MIN, f64::MAX, f64::MIN), |(a, b, c, d), q| {
        (a.min(q.0), b.max(q.0), c.min(q.1), d.max(q.1))
    });
    let mut found: Vec<(SurfacePoint, usize)> = Vec::new();
    lanes.for_each_within(surface, (s_lo, s_hi), (d_lo, d_hi), |k| {
        let q = surface[k];
        let (u, v) = frame.to_local(q.station, q.offset);
        if (u_lo..=u_hi).contains(&u) && v.abs() <= v_max {
            found.push((SurfacePoint { station: u, offset: v, ..q }, k));
        }
    });
    found.sort_by(|a, b| a.0.station.total_cmp(&b.0.station).then(a.0.index.cmp(&b.0.index)));
    found.into_iter().unzip()
}

/// Width of the strips of offset the surface returns are indexed by (m).
const LANE_STRIP: f64 = 1.0;

/// The surface returns' positions (in the station-sorted surface) grouped by strip of offset
/// (`LANE_STRIP` m), each strip in station order: a search visits the strips within a metre of
/// its line instead of every return across the road over its reach.
struct OffsetLanes {
    /// Positions, strip by strip.
    order: Vec<u32>,
    /// Per strip (ascending): its number (floor(offset / LANE_STRIP)) and its range in `order`.
    strips: Vec<(i64, usize, usize)>,
}

impl OffsetLanes {
    fn new(surface: &[SurfacePoint]) -> Self {
        let strip_of = |q: &SurfacePoint| (q.offset / LANE_STRIP).floor() as i64;
        let (lo, hi) = surface.iter().fold((i64::MAX, i64::MIN), |(a, b), q| (a.min(strip_of(q)), b.max(strip_of(q))));
        if lo > hi {
            return OffsetLanes { order: Vec::new(), strips: Vec::new() };
        }
        // A counting sort by strip: within a strip the station order (and its tie order) stays.
        let n_strips = (hi - lo + 1) as usize;
        let mut starts = vec![0usize; n_strips + 1];
        for q in surface {
            starts[(strip_of(q) - lo) as usize + 1] += 1;
        }
        for k in 0..n_strips {
            starts[k + 1] += starts[k];
        }
        let mut next = starts.clone();
        let mut order = vec![0u32; surface.len()];
        for (k, q) in surface.iter().enumerate() {
            let slot = &mut next[(strip_of(q) - lo) as usize];
            order[*slot] = k as u32;
            *slot += 1;
        }
        let strips = (0..n_strips)
            .filter(|&k| starts[k + 1] > starts[k])
            .map(|k| (lo + k as i64, starts[k], starts[k + 1]))
            .collect();
        OffsetLanes { order, strips }
    }

    /// Calls `visit` with the position of every return with station in `lo..=hi` in the strips
    /// that `off_lo..=off_hi` spans, strip by strip, each in station order.
    fn for_each_within(
        &self,
        surface: &[SurfacePoint],
        (lo, hi): (f64, f64),
        (off_lo, off_hi): (f64, f64),
        mut visit: impl FnMut(usize),
    ) {
        let (s0, s1) = ((off_lo / LANE_STRIP).floor() as i64, (off_hi / LANE_STRIP).floor() as i64);
        let from = self.strips.partition_point(|s| s.0 < s0);
        for &(_, a, b) in self.strips[from..].iter().take_while(|s| s.0 <= s1) {
            let strip = &self.order[a..b];
            let i = strip.partition_point(|&k| surface[k as usize].station < lo);
            let j = strip.partition_point(|&k| surface[k as usize].station <= hi);
            strip[i..j].iter().for_each(|&k| visit(k as usize));
        }
    }
}

/// Length of the stretches (m) over which the band's lateral correction is chosen: long enough
/// to hold a few hundred returns of a line's band, short enough that the line drifts by less
/// than a centimetre or two within one.
const CHUNK: f64 = 1.0;
/// Largest lateral correction of the band (m): the seed's line, extrapolated up to a dash module
/// ahead at its own offset and slope, drifts from the paint by several centimetres where the
/// track is not parallel to it (a lane change, a curve's chord) — enough to put half of a
/// 10 cm line outside a band only a few centimetres wider than it.
const MAX_SHIFT: f64 = 0.12;
/// The correction allowed at a distance `d` from the seed's end: `SHIFT_BASE + SHIFT_RATE * d`
/// (m), up to `MAX_SHIFT`: near its end the seed's own fit holds; a line departs from it
/// gradually (2 cm a metre: a lane widening by a metre over 50 m).
const SHIFT_BASE: f64 = 0.02;
const SHIFT_RATE: f64 = 0.02;
/// Step of the lateral correction (m).
const SHIFT_STEP: f64 = 0.01;
/// Resolution of the offset histograms the corrections are chosen on (m): band and flank edges
/// fall on its bins.
const SHIFT_RES: f64 = 0.005;
/// A chunk's brightest shift counts only when its band mean exceeds the seed band's by this
/// many standard errors.
const SHIFT_MIN_Z: f64 = 3.0;

/// Width of the flanks each side of a shifted band (m), from `FLANK_FROM` outside it: the
/// band's contrast is measured against its own flanks, so a brightness gradient across the
/// road (intensity falls with range) does not pull the band towards the trajectory.
const SHIFT_FLANK: f64 = 0.2;

/// Per `CHUNK` of the search range (counted from `start` in direction `dir`): the lateral
/// correction of the band (m) that gives its free returns the most contrast over its flanks,
/// among shifts up to the chunk's limit whose band and shoulders hold no paint of a
/// classified piece (the next line over is not this one's continuation) and at least a
/// chunk's worth of returns; chunks where no shift stands out take the nearest one's. The
/// z-score and contrast tests of the run that follows guard against a noise chunk's best
/// shift: over a metre its contrast exceeds the asphalt's by a few hundredths of a log unit,
/// far short of a dash's (`min_log`, which a chunk's shift must reach to count).
#[allow(clippy::too_many_arguments)]
fn band_shifts(
    surface: &[SurfacePoint],
    near: &[(usize, f64)],
    start: f64,
    dir: f64,
    reach: f64,
    hw: f64,
    taken: &[bool],
    min_log: f64,
) -> Vec<f64> {
    let n_chunks = (reach / CHUNK).ceil().max(1.0) as usize;
    let reach_across = MAX_SHIFT + hw + FLANK_FROM + SHIFT_FLANK;
    // Per chunk, histograms over the offset from the seed's line in `SHIFT_RES` bins: the free
    // returns' count and sum of ln intensity (the band), the same over the asphalt ones (the
    // flanks), and the count of paint already classified or taken.
    let n_res = (2.0 * reach_across / SHIFT_RES).ceil() as usize + 1;
    let res_of = |d: f64| (((d + reach_across) / SHIFT_RES).floor().max(0.0) as usize).min(n_res - 1);
    #[derive(Clone, Copy, Default)]
    struct Cell {
        all_n: u32,
        all_sum: f64,
        asphalt_n: u32,
        asphalt_sum: f64,
        marked: u32,
    }
    let mut cells = vec![Cell::default(); n_chunks * n_res];
    let mut sum_sq = vec![0.0f64; n_chunks];
    for &(k, d) in near {
        let q = &surface[k];
        let c = ((q.station - start) * dir / CHUNK).floor();
        if c < 0.0 || c >= n_chunks as f64 || d.abs() > reach_across {
            continue;
        }
        let cell = &mut cells[c as usize * n_res + res_of(d)];
        if q.seen == Seen::Marked || taken[k] {
            cell.marked += 1;
        } else {
            cell.all_n += 1;
            cell.all_sum += q.log_i;
            sum_sq[c as usize] += q.log_i * q.log_i;
            if q.seen == Seen::Surface {
                cell.asphalt_n += 1;
                cell.asphalt_sum += q.log_i;
            }
        }
    }
    let limit_of = |c: usize| (SHIFT_BASE + SHIFT_RATE * (MIN_GAP + (c as f64 + 0.5) * CHUNK)).min(MAX_SHIFT);
    // Per chunk: the best allowed shift and whether it stands out of the noise.
    let chosen: Vec<(f64, bool)> = cells
        .chunks_mut(n_res)
        .enumerate()
        .map(|(c, row)| {
            let steps = (limit_of(c) / SHIFT_STEP).round() as i32;
            // Prefix sums in place: row[i] becomes the total over bins 0..=i.
            for i in 1..row.len() {
                let p = row[i - 1];
                let r = &mut row[i];
                r.all_n += p.all_n;
                r.all_sum += p.all_sum;
                r.asphalt_n += p.asphalt_n;
                r.asphalt_sum += p.asphalt_sum;
                r.marked += p.marked;
            }
            let row = &*row;
            let span = |lo: f64, hi: f64| -> Cell {
                let (a, b) = (res_of(lo), res_of(hi));
                let top = row[b];
                if a == 0 {
                    return top;
                }
                let low = row[a - 1];
                Cell {
                    all_n: top.all_n - low.all_n,
                    all_sum: top.all_sum - low.all_sum,
                    asphalt_n: top.asphalt_n - low.asphalt_n,
                    asphalt_sum: top.asphalt_sum - low.asphalt_sum,
                    marked: top.marked - low.marked,
                }
            };
            let (sum, n) = (row[n_res - 1].all_sum, row[n_res - 1].all_n.max(1) as f64);
            let sd = (sum_sq[c] / n - (sum / n).powi(2)).max(0.0).sqrt();
            // Band mean over the mean of its two flanks' means (each needs returns).
            let contrast_at = |delta: f64| -> Option<(f64, usize)> {
                let band = span(delta - hw, delta + hw);
                let left = span(delta - hw - FLANK_FROM - SHIFT_FLANK, delta - hw - FLANK_FROM);
                let right = span(delta + hw + FLANK_FROM, delta + hw + FLANK_FROM + SHIFT_FLANK);
                let (bn, ln, rn) = (band.all_n as usize, left.asphalt_n as usize, right.asphalt_n as usize);
                (bn >= 4 * MIN_BAND_POINTS && ln >= MIN_BAND_POINTS && rn >= MIN_BAND_POINTS).then(|| {
                    let flanks = 0.5 * (left.asphalt_sum / ln as f64 + right.asphalt_sum / rn as f64);
                    (band.all_sum / bn as f64 - flanks, bn)
                })
            };
            let Some((base, _)) = contrast_at(0.0) else { return (0.0, false) };
            let mut best = (0.0, base, 0usize);
            // From the seed's own band outward, so a tie keeps the smaller correction.
            for k in 1..=steps {
                for delta in [k as f64 * SHIFT_STEP, -(k as f64) * SHIFT_STEP] {
                    // Not even at its shoulders: a shift towards a marking the rules took
                    // would read that marking's unclassified edge as this line.
                    if span(delta - hw - FLANK_FROM, delta + hw + FLANK_FROM).marked > 0 {
                        continue;
                    }
                    if let Some((v, count)) = contrast_at(delta)
                        && v > best.1
                    {
                        best = (delta, v, count);
                    }
                }
            }
            // Significant: a dash's contrast (`min_log`, the run's own test), and more than the
            // seed's own band by `SHIFT_MIN_Z` standard errors of a band mean. Asphalt texture
            // alone gives some shift a few hundredths more than the seed's band now and then;
            // carried to the chunks around, it would pull the band off the line.
            let significant =
                best.2 > 0 && best.1 >= min_log && best.1 - base >= SHIFT_MIN_Z * sd / (best.2 as f64).sqrt();
            (best.0, significant)
        })
        .collect();
    // A line is continuous: a chunk without a significant shift (asphalt beyond the dash, a bare
    // spot) takes the nearest significant chunk's (the one nearer the seed on a tie), clamped to
    // its own limit; none at all: the seed's band.
    (0..chosen.len())
        .map(|c| {
            if chosen[c].1 {
                return chosen[c].0;
            }
            let near = (1..chosen.len()).find_map(|k| {
                [c.checked_sub(k), Some(c + k)].into_iter().flatten().find(|&j| j < chosen.len() && chosen[j].1)
            });
            near.map_or(0.0, |j| chosen[j].0.clamp(-limit_of(c), limit_of(c)))
        })
        .collect()
}

/// Searches from `start` in direction `dir` for the first run that is a dash; returns the
/// positions (in `surface`) of its band's returns.
fn search(
    surface: &[SurfacePoint],
    lanes: &OffsetLanes,
    seed: &LineSeed,
    start: f64,
    dir: f64,
    p: &WornDashParams,
    taken: &[bool],
) -> Option<Vec<usize>> {
    let n_bins = (p.reach / BIN).ceil() as usize;
    let (lo, hi) = if dir > 0.0 { (start, start + p.reach) } else { (start - p.reach, start) };
    let hw = seed.half_width + BAND_MARGIN;
    // The returns near the line (position in `surface`, offset from the seed's line): every
    // later step looks within a metre of the line only.
    let across = MAX_SHIFT + hw + FLANK_TO.max(FLANK_FROM + SHIFT_FLANK);
    let (o_lo, o_hi) = {
        let (a, b) = (seed.offset_at(lo), seed.offset_at(hi));
        (a.min(b) - across, a.max(b) + across)
    };
    let mut near: Vec<(usize, f64)> = Vec::new();
    lanes.for_each_within(surface, (lo, hi), (o_lo, o_hi), |k| {
        let q = &surface[k];
        let d = q.offset - seed.offset_at(q.station);
        if d.abs() <= across {
            near.push((k, d));
        }
    });
    let shift = band_shifts(surface, &near, start, dir, p.reach, hw, taken, p.min_contrast.ln());
    // Per bin (counted from the piece's end outward): band returns, flank log-intensities.
    let mut band: Vec<Vec<usize>> = vec![Vec::new(); n_bins];
    let mut flank: Vec<Vec<f64>> = vec![Vec::new(); n_bins];
    // Per bin: the free returns between the band and its flanks (the line's shoulders).
    let mut shoulder: Vec<Vec<f64>> = vec![Vec::new(); n_bins];
    for &(k, d0) in &near {
        let q = &surface[k];
        let b = ((q.station - start) * dir / BIN).floor();
        if b < 0.0 || b >= n_bins as f64 {
            continue;
        }
        let chunk = ((b as usize) as f64 * BIN / CHUNK) as usize;
        let d = (d0 - shift[chunk.min(shift.len() - 1)]).abs();
        if d <= hw {
            band[b as usize].push(k);
        } else if (hw + FLANK_FROM..=hw + FLANK_TO).contains(&d) && q.seen == Seen::Surface {
            flank[b as usize].push(q.log_i);
        } else if d < hw + FLANK_FROM && q.seen != Seen::Marked && !taken[k] {
            shoulder[b as usize].push(q.log_i);
        }
    }
    // Per bin: mean log-contrast of its band over the flanks' median around it, the flanks'
    // spread (for the z-score), and whether paint already lies in it.
    let mut contrast = vec![f64::NAN; n_bins];
    let mut spread = vec![f64::NAN; n_bins];
    let mut seen = vec![false; n_bins];
    let mut shoulder_contrast = vec![f64::NAN; n_bins];
    let mut buf: Vec<f64> = Vec::new();
    for b in 0..n_bins {
        seen[b] = band[b].iter().any(|&k| surface[k].seen == Seen::Marked || taken[k]);
        buf.clear();
        for f in &flank[b.saturating_sub(FLANK_BINS)..(b + FLANK_BINS + 1).min(n_bins)] {
            buf.extend_from_slice(f);
        }
        let free: Vec<f64> = band[b]
            .iter()
            .filter(|&&k| surface[k].seen != Seen::Marked && !taken[k])
            .map(|&k| surface[k].log_i)
            .collect();
        if buf.len() < 2 * MIN_BAND_POINTS || free.len() < MIN_BAND_POINTS {
            continue;
        }
        buf.sort_by(f64::total_cmp);
        let med = buf[buf.len() / 2];
        // 1.4826 MAD: the asphalt's spread, robust to a stray bright return on a flank.
        let mut dev: Vec<f64> = buf.iter().map(|v| (v - med).abs()).collect();
        dev.sort_by(f64::total_cmp);
        spread[b] = 1.4826 * dev[dev.len() / 2];
        // Trimmed means of both (the same estimator on both sides: log-intensities are skewed,
        // so a mean against a median would read bare asphalt as darker).
        let mut free = free;
        free.sort_by(f64::total_cmp);
        let flank_level = trimmed_mean(&buf);
        contrast[b] = trimmed_mean(&free) - flank_level;
        if !shoulder[b].is_empty() {
            shoulder[b].sort_by(f64::total_cmp);
            shoulder_contrast[b] = trimmed_mean(&shoulder[b]) - flank_level;
        }
    }
    let min_log = p.min_contrast.ln();
    let hot = |b: usize| !seen[b] && contrast[b] >= BIN_SHARE * min_log;
    // The first run of hot bins (bare spots of one bin bridged) that passes the tests.
    let mut b = 0;
    while b < n_bins {
        if seen[b] {
            // A classified piece in the band: the line's next piece is seen there, nothing
            // worn between.
            return None;
        }
        if !hot(b) {
            b += 1;
            continue;
        }
        let mut end = b;
        let mut hole = 0;
        let mut k = b + 1;
        while k < n_bins && !seen[k] {
            if hot(k) {
                end = k;
                hole = 0;
            } else {
                hole += 1;
                if hole > MAX_HOLE_BINS {
                    break;
                }
            }
            k += 1;
        }
        let bins = b..end + 1;
        let length = (end + 1 - b) as f64 * BIN;
        // The run's returns, their mean log-contrast and its z-score against the flanks' spread.
        let (mut sum, mut n, mut var) = (0.0, 0usize, 0.0);
        for j in bins.clone().filter(|&j| !contrast[j].is_nan()) {
            let m = band[j].iter().filter(|&&q| surface[q].seen != Seen::Marked && !taken[q]).count();
            sum += contrast[j] * m as f64;
            var += spread[j] * spread[j] * m as f64;
            n += m;
        }
        if n > 0 && length >= p.min_length {
            let mean = sum / n as f64;
            let z = mean / (var / n as f64).sqrt() * (n as f64).sqrt();
            // The shoulders' contrast over the run: a line as wide as the seed has asphalt
            // there; a wider marking the band lies inside (a crossing's stripe, an arrow's
            // shaft) is as bright at its shoulders as in it.
            let (mut s_sum, mut s_n) = (0.0, 0usize);
            for j in bins.clone().filter(|&j| !shoulder_contrast[j].is_nan()) {
                s_sum += shoulder_contrast[j] * shoulder[j].len() as f64;
                s_n += shoulder[j].len();
            }
            let shoulders_dark = s_n == 0 || s_sum / (s_n as f64) < SHOULDER_SHARE * mean;
            if mean >= min_log && z >= p.min_z && shoulders_dark {
                let pts: Vec<usize> = bins
                    .flat_map(|j| band[j].iter().copied())
                    .filter(|&q| surface[q].seen != Seen::Marked && !taken[q])
                    .collect();
                return Some(pts);
            }
        }
        b = end + 1;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Asphalt returns (intensity ~ 4000, spread a third) on a 2 m wide strip along 0..30 m,
    /// with a worn dash (`contrast` times brighter) at offset 0, stations 14-18.
    fn strip(contrast: f64, seed: u64) -> Vec<SurfacePoint> {
        strip_spaced(contrast, seed, 0.05)
    }

    /// [`strip`] with returns `across` apart across the strip (0.05 m along it).
    fn strip_spaced(contrast: f64, seed: u64, across: f64) -> Vec<SurfacePoint> {
        let mut rng = crate::scene::geom::SplitMix64::new(seed);
        let mut pts = Vec::new();
        let mut i = 0u32;
        for ks in 0..600 {
            for kd in 0..(2.0 / across).round() as usize {
                let (s, d) = (ks as f64 * 0.05, -1.0 + kd as f64 * across);
                let dash = (14.0..18.0).contains(&s) && d.abs() <= 0.075;
                let base = 4000.0 * (1.0 + 0.33 * rng.normal()).max(0.05);
                let intensity = if dash { base * contrast } else { base };
                let seen = if s < 8.0 && d.abs() <= 0.075 { Seen::Marked } else { Seen::Surface };
                pts.push(SurfacePoint { index: i, station: s, offset: d, log_i: intensity.ln(), seen });
                i += 1;
            }
        }
        pts.sort_by(|a, b| a.station.total_cmp(&b.station).then(a.index.cmp(&b.index)));
        pts
    }

    fn seed() -> LineSeed {
        LineSeed { s_lo: 4.0, s_hi: 8.0, s0: 6.0, offset0: 0.0, slope: 0.0, half_width: 0.075, frame: None }
    }

    #[test]
    fn a_worn_dash_beyond_a_line_is_found_and_bare_asphalt_is_not() {
        let p = WornDashParams::default();
        for s in [1, 2, 3] {
            // 1.45 times brighter: the band (paint and the asphalt at its edges) reads ~1.25.
            let mut pts = strip(1.45, s);
            // A few of its returns passed the paint threshold and lie loose: the run takes them.
            for q in pts.iter_mut().filter(|q| (15.0..15.5).contains(&q.station) && q.offset.abs() < 0.03) {
                q.seen = Seen::Loose;
            }
            let loose: Vec<u32> = pts.iter().filter(|q| q.seen == Seen::Loose).map(|q| q.index).collect();
            assert!(!loose.is_empty());
            let mut taken = vec![false; pts.len()];
            let dashes = find(&pts, &[seed()], &p, &mut taken);
            assert_eq!(dashes.len(), 1, "seed {s}");
            let stations: Vec<f64> =
                dashes[0].iter().map(|&i| pts.iter().find(|q| q.index == i).unwrap().station).collect();
            let (lo, hi) = stations.iter().fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
            // The run's ends by a bin or so: noise brightens a bin beyond the dash now and then.
            assert!((13.25..14.5).contains(&lo) && (17.5..19.0).contains(&hi), "seed {s}: {lo}..{hi}");
            assert!(loose.iter().all(|i| dashes[0].contains(i)), "seed {s}: the loose returns are the dash's");
            // Without the dash (contrast 1): nothing.
            let bare = strip(1.0, s);
            let mut taken = vec![false; bare.len()];
            assert!(find(&bare, &[seed()], &p, &mut taken).is_empty(), "seed {s}");
        }
    }

    #[test]
    fn a_side_roads_worn_dash_is_found_in_its_lines_own_frame() {
        // The strip of the test above turned 60° to the track (a side road's line across the
        // junction mouth): searched along the track nothing lines up; in the seed's own frame
        // (from its points, the classified paint at 4-8 m along the strip) the dash is found.
        let (sin, cos) = 60f64.to_radians().sin_cos();
        let turn = |(u, v): (f64, f64)| (100.0 + u * cos - v * sin, 5.0 + u * sin + v * cos);
        let p = WornDashParams::default();
        for s in [1, 2] {
            let mut pts = strip(1.45, s);
            let along: Vec<(u32, f64)> = pts.iter().map(|q| (q.index, q.station)).collect();
            for q in pts.iter_mut() {
                (q.station, q.offset) = turn((q.station, q.offset));
            }
            pts.sort_by(|a, b| a.station.total_cmp(&b.station).then(a.index.cmp(&b.index)));
            let seed_points: Vec<(f64, f64)> =
                pts.iter().filter(|q| q.seen == Seen::Marked).map(|q| (q.station, q.offset)).collect();
            let own = LineSeed::in_own_frame(&seed_points, 0.075).unwrap();
            let mut taken = vec![false; pts.len()];
            let dashes = find(&pts, &[own], &p, &mut taken);
            assert_eq!(dashes.len(), 1, "seed {s}");
            let along_of = |i: u32| along.iter().find(|a| a.0 == i).unwrap().1;
            let (lo, hi) =
                dashes[0].iter().fold((f64::MAX, f64::MIN), |(a, b), &i| (a.min(along_of(i)), b.max(along_of(i))));
            assert!((13.25..14.5).contains(&lo) && (17.5..19.0).contains(&hi), "seed {s}: {lo}..{hi}");
            // The same seed in the track's frame looks along the track, off the line.
            let (s_lo, s_hi) = seed_points.iter().fold((f64::MAX, f64::MIN), |(a, b), c| (a.min(c.0), b.max(c.0)));
            let offset0 = seed_points.iter().map(|c| c.1).sum::<f64>() / seed_points.len() as f64;
            let along_track = LineSeed { s_lo, s_hi, s0: 0.5 * (s_lo + s_hi), offset0, slope: 0.0, ..seed() };
            let mut taken = vec![false; pts.len()];
            assert!(find(&pts, &[along_track], &p, &mut taken).is_empty(), "seed {s}");
        }
    }

    /// `find` from `line` takes one dash, all of its returns on the dash's rows (|offset| <= 0.11).
    fn assert_one_dash_on_the_line(pts: &[SurfacePoint], line: LineSeed, s: u64) {
        let mut taken = vec![false; pts.len()];
        let dashes = find(pts, &[line], &WornDashParams::default(), &mut taken);
        assert_eq!(dashes.len(), 1, "seed {s}");
        let offsets: Vec<f64> = dashes[0].iter().map(|&i| pts.iter().find(|q| q.index == i).unwrap().offset).collect();
        assert!(offsets.iter().all(|o| o.abs() <= 0.11), "seed {s}: the band is centred on the dash");
    }

    #[test]
    fn the_band_follows_a_line_that_drifts_from_the_seeds_extrapolation() {
        // The seed's fit puts the line 10 cm beside the worn dash 6-10 m ahead of its end (the
        // track is not parallel to the paint): at the seed's own offset the band holds under
        // half of the dash, too little contrast; shifted, it holds it whole.
        for s in [1, 2, 3] {
            let pts = strip_spaced(1.45, s, 0.025);
            let drifted = LineSeed { offset0: 0.1, ..seed() };
            assert_one_dash_on_the_line(&pts, drifted, s);
        }
    }

    #[test]
    fn a_brightness_gradient_across_the_road_does_not_pull_the_band_off_the_line() {
        // Intensity rising across the strip (returns nearer the scanner are brighter) and the
        // line where the seed says: the band stays on it.
        for s in [1, 2, 3] {
            let mut pts = strip_spaced(1.45, s, 0.025);
            for q in &mut pts {
                q.log_i += 0.6 * q.offset;
            }
            assert_one_dash_on_the_line(&pts, seed(), s);
        }
    }

    #[test]
    fn a_band_inside_a_wider_marking_is_no_dash() {
        // A 50 cm bright bar (a crossing's stripe) along the line ahead: the band over it is
        // bright, but so are its shoulders: no dash of a 15 cm line.
        let mut pts = strip(1.0, 5);
        for q in &mut pts {
            if (14.0..18.0).contains(&q.station) && q.offset.abs() <= 0.25 {
                q.log_i += 1.45f64.ln();
            }
        }
        let mut taken = vec![false; pts.len()];
        assert!(find(&pts, &[seed()], &WornDashParams::default(), &mut taken).is_empty());
    }

    #[test]
    fn the_search_stops_at_the_lines_next_piece() {
        // Paint of the line's next piece at 10-11 m, before the worn dash: the line is seen
        // there, so nothing worn lies between.
        let mut pts = strip(1.45, 4);
        for q in &mut pts {
            if (10.0..11.0).contains(&q.station) && q.offset.abs() <= 0.075 {
                q.seen = Seen::Marked;
            }
        }
        let mut taken = vec![false; pts.len()];
        assert!(find(&pts, &[seed()], &WornDashParams::default(), &mut taken).is_empty());
    }
}
