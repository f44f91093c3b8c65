//! Computes the registry's cluster-scope features from a cluster's points: the PCA oriented box
//! of the plan-view projection (seed 000 eqs. 4–5), the trajectory-relative extents, intensity
//! statistics, density, fill ratio, the stripe count of the cross profile and, when the cloud
//! has colour, the colour of the cluster's mean RGB.
use super::registry::{FeatureVector, idx};
use crate::model::{PointCloud, TrackIndex};
use crate::steps::intensity::IntensityModel;

/// Smallest plan cell used for fill ratio and occupied area (m); sparser scans use a cell of
/// their point spacing, passed by the caller, so a solid bar still fills its box.
pub const FILL_CELL: f64 = 0.05;
/// Bin of the cross profile that counts stripes (m).
const PROFILE_BIN: f64 = 0.025;

/// Geometry of a cluster in the cloud's local frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Shape {
    pub centroid: [f64; 3],
    /// Unit vector of the long axis (plan).
    pub axis: [f64; 2],
    /// Extents along the axis and across it, relative to the centroid: (min_u, max_u, min_v, max_v).
    pub extent: [f64; 4],
    /// Box corners (plan, local frame), counter-clockwise.
    pub corners: [[f64; 2]; 4],
    /// Station range of the points (when a trajectory is known).
    pub station: (f64, f64),
    /// Lateral offset of the centroid.
    pub offset: f64,
    /// Position (in the cross coordinate, relative to the centroid) of the valley between two
    /// stripes, when the cross profile shows exactly two.
    pub stripe_split: Option<f64>,
    /// Whether the cross profile was taken across the track (true) or across the box (false).
    pub split_by_offset: bool,
}

/// Buffers `compute` reuses from cluster to cluster (one set per thread).
#[derive(Default)]
struct Scratch {
    /// The cluster's points, in member order.
    pts: Vec<[f32; 3]>,
    /// (station, offset) of every point, when there is a trajectory.
    track: Vec<(f64, f64)>,
    /// Occupied fill cells.
    cells: Vec<u64>,
    /// Coordinates of one kind or another (trimmed width, cross profile, spacing).
    values: Vec<f64>,
    /// Sorted track coordinates and line offsets for the in-line spacing.
    sorted: Vec<(f64, f64)>,
    line: Vec<f64>,
    /// Spacing grid: (cell key, point) sorted, and the nearest distances.
    keyed: Vec<(u64, u32)>,
    nearest: Vec<f32>,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

/// Computes features and shape of the cluster `members` (indices into `cloud`).
pub fn compute(
    cloud: &PointCloud,
    members: &[u32],
    track: Option<&TrackIndex>,
    model: Option<&IntensityModel>,
    fill_cell: f64,
    line_spacing: f64,
) -> (FeatureVector, Shape) {
    SCRATCH.with(|s| match s.try_borrow_mut() {
        Ok(mut s) => compute_with(cloud, members, track, model, fill_cell, line_spacing, &mut s),
        // Only if a caller ever nests `compute` (not today): fresh buffers.
        Err(_) => compute_with(cloud, members, track, model, fill_cell, line_spacing, &mut Scratch::default()),
    })
}

fn compute_with(
    cloud: &PointCloud,
    members: &[u32],
    track: Option<&TrackIndex>,
    model: Option<&IntensityModel>,
    fill_cell: f64,
    line_spacing: f64,
    scratch: &mut Scratch,
) -> (FeatureVector, Shape) {
    let mut f = FeatureVector::default();
    let n = members.len().max(1) as f64;
    let Scratch { pts, track: coords, cells, values, sorted, line, keyed, nearest } = scratch;
    pts.clear();
    pts.extend(members.iter().map(|&i| cloud.xyz[i as usize]));
    let pts = &pts[..];
    let (mut cx, mut cy, mut cz) = (0f64, 0f64, 0f64);
    for p in pts {
        cx += p[0] as f64;
        cy += p[1] as f64;
        cz += p[2] as f64;
    }
    let (cx, cy, cz) = (cx / n, cy / n, cz / n);
    // Covariance of the plan projection (eq. 4) and its principal axis (closed form for 2 x 2).
    let (mut sxx, mut syy, mut sxy) = (0f64, 0f64, 0f64);
    let (mut zmin, mut zmax) = (f64::MAX, f64::MIN);
    for p in pts {
        let (dx, dy) = (p[0] as f64 - cx, p[1] as f64 - cy);
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
        zmin = zmin.min(p[2] as f64);
        zmax = zmax.max(p[2] as f64);
    }
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let axis = [theta.cos(), theta.sin()];
    let perp = [-axis[1], axis[0]];
    // Extents along the axes (eq. 5).
    let (mut umin, mut umax, mut vmin, mut vmax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in pts {
        let (dx, dy) = (p[0] as f64 - cx, p[1] as f64 - cy);
        let (u, v) = (dx * axis[0] + dy * axis[1], dx * perp[0] + dy * perp[1]);
        umin = umin.min(u);
        umax = umax.max(u);
        vmin = vmin.min(v);
        vmax = vmax.max(v);
    }
    let (mut length, mut width) = (umax - umin, vmax - vmin);
    if width > length {
        std::mem::swap(&mut length, &mut width);
    }
    let corner = |u: f64, v: f64| [cx + u * axis[0] + v * perp[0], cy + u * axis[1] + v * perp[1]];
    let corners = [corner(umin, vmin), corner(umax, vmin), corner(umax, vmax), corner(umin, vmax)];
    f.set(idx::LENGTH, length);
    f.set(idx::WIDTH, width);
    values.clear();
    values.extend(pts.iter().map(|p| {
        let (dx, dy) = (p[0] as f64 - cx, p[1] as f64 - cy);
        // Across the short side of the box.
        if umax - umin >= vmax - vmin { dx * perp[0] + dy * perp[1] } else { dx * axis[0] + dy * axis[1] }
    }));
    f.set(idx::TRIMMED_WIDTH, trimmed_width(values));
    f.set(idx::ASPECT, if width > 0.0 { length / width } else { f64::INFINITY });
    // Heading of the long axis, clockwise from north, folded to [0, 180).
    let long = if umax - umin >= vmax - vmin { axis } else { perp };
    let heading = (90.0 - long[1].atan2(long[0]).to_degrees()).rem_euclid(180.0);
    f.set(idx::HEADING, heading);
    f.set(idx::AREA, length * width);
    f.set(idx::POINTS, members.len() as f64);
    f.set(idx::HEIGHT_RANGE, zmax - zmin);

    // Track coordinates of every point, once (the fill lattice and the extents along and
    // across the track both use them).
    coords.clear();
    if let Some(t) = track {
        let (o, to) = (cloud.origin, t.origin());
        coords.extend(pts.iter().map(|p| {
            let q = t.project_local([p[0] as f64 + o[0] - to[0], p[1] as f64 + o[1] - to[1]]);
            (q.station, q.offset)
        }));
    }

    // Occupied plan cells in the box frame: fill ratio and density.
    // The cell must not be finer than the points are apart, or a sparsely sampled bar (far
    // from the scanner, where one scan line's points spread at grazing incidence) looks
    // half empty: the cluster's own typical spacing sets a floor.
    let cell = fill_cell.max(FILL_CELL).max(SPACING_CELL_FACTOR * typical_spacing(pts, keyed, nearest));
    // A profiler samples a lattice: scan lines `line_spacing` apart along the track, points
    // within a line apart by a spacing that grows with range. Far out, the nearest neighbour
    // is the next line's point while one line's points lie decimetres apart across the
    // track, so the cell is stretched across the track to the cluster's own in-line spacing,
    // and each box axis takes the lattice step in its direction.
    let (cell_u, cell_v) = match track {
        Some(t) if line_spacing > 0.0 => {
            let (o, to) = (cloud.origin, t.origin());
            let across = SPACING_CELL_FACTOR * in_line_spacing(coords, line_spacing, sorted, line, values);
            let direction = t.project_local([cx + o[0] - to[0], cy + o[1] - to[1]]).direction;
            let phi = theta - direction;
            lattice_cells(cell, cell.max(across), phi)
        }
        _ => (cell, cell),
    };
    cells.clear();
    cells.extend(pts.iter().map(|p| {
        let (dx, dy) = (p[0] as f64 - cx, p[1] as f64 - cy);
        let u = ((dx * axis[0] + dy * axis[1] - umin) / cell_u) as u64;
        let v = ((dx * perp[0] + dy * perp[1] - vmin) / cell_v) as u64;
        (u << 32) | v
    }));
    cells.sort_unstable();
    cells.dedup();
    let occupied = cells.len() as f64 * cell_u * cell_v;
    shape_profile(pts, [cx, cy], axis, [umin, umax, vmin, vmax], (cell_u, cell_v), cells, &mut f);
    let box_area = ((umax - umin).max(cell_u)) * ((vmax - vmin).max(cell_v));
    f.set(idx::FILL, (occupied / box_area).min(1.0));
    f.set(idx::DENSITY, members.len() as f64 / occupied.max(cell_u * cell_v));

    // Intensity statistics.
    let mean_i = members.iter().map(|&i| cloud.intensity[i as usize] as f64).sum::<f64>() / n;
    let var_i = members.iter().map(|&i| (cloud.intensity[i as usize] as f64 - mean_i).powi(2)).sum::<f64>() / n;
    f.set(idx::MEAN_INTENSITY, mean_i);
    f.set(idx::INTENSITY_STD, var_i.sqrt());

    colour(cloud, members, &mut f);

    // Trajectory-relative extents.
    let mut shape_station = (f64::NAN, f64::NAN);
    let mut offset_c = f64::NAN;
    let mut split_by_offset = false;
    if let Some(t) = track {
        let (o, to) = (cloud.origin, t.origin());
        let local = |x: f64, y: f64| [x + o[0] - to[0], y + o[1] - to[1]];
        let c = t.project_local(local(cx, cy));
        let (mut smin, mut smax, mut dmin, mut dmax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(station, offset) in coords.iter() {
            smin = smin.min(station);
            smax = smax.max(station);
            dmin = dmin.min(offset);
            dmax = dmax.max(offset);
        }
        f.set(idx::ALONG, smax - smin);
        f.set(idx::ACROSS, dmax - dmin);
        let long_angle = long[1].atan2(long[0]);
        let mut a = (long_angle - c.direction).to_degrees().rem_euclid(180.0);
        if a > 90.0 {
            a = 180.0 - a;
        }
        f.set(idx::ANGLE_TO_TRACK, a);
        f.set(idx::OFFSET, c.offset);
        f.set(idx::ABS_OFFSET, c.offset.abs());
        f.set(idx::STATION, c.station);
        shape_station = (smin, smax);
        offset_c = c.offset;
        split_by_offset = a < 30.0;
        if let Some(m) = model {
            let bg = m.background_at(c.offset.abs());
            f.set(idx::CONTRAST, mean_i / bg);
            f.set(idx::PAINT_CONTRAST, mean_i / m.paint_at(c.offset.abs()));
        }
    } else if let Some(m) = model {
        f.set(idx::CONTRAST, mean_i / m.background_at(0.0));
    }

    // Cross profile: across the track for lines along it (curves stay straight there), else
    // across the box.
    values.clear();
    if split_by_offset {
        values.extend(coords.iter().map(|(_, d)| d - offset_c));
    } else {
        values.extend(pts.iter().map(|p| (p[0] as f64 - cx) * perp[0] + (p[1] as f64 - cy) * perp[1]));
    }
    let (stripes, split) = stripe_count(values);
    f.set(idx::STRIPES, stripes as f64);

    let shape = Shape {
        centroid: [cx, cy, cz],
        axis,
        extent: [umin, umax, vmin, vmax],
        corners,
        station: shape_station,
        offset: offset_c,
        stripe_split: if stripes == 2 { split } else { None },
        split_by_offset,
    };
    (f, shape)
}

/// Fill cells are at least this many times the cluster's typical nearest-neighbour spacing.
const SPACING_CELL_FACTOR: f64 = 1.25;
/// Fill cells along the box axes `(u, v)` for a lattice whose cells are `along` x `across`
/// the track, `phi` (radians) being the angle of the box's u axis to the track: each axis takes
/// the lattice step in its direction (elliptic blend; exact along and across the track).
fn lattice_cells(along: f64, across: f64, phi: f64) -> (f64, f64) {
    let (sin, cos) = phi.sin_cos();
    let step = |c: f64, s: f64| ((along * c).powi(2) + (across * s).powi(2)).sqrt();
    (step(cos, sin), step(sin, cos))
}

/// Fewest points for which `trimmed_width` trims.
const TRIM_MIN_POINTS: usize = 20;

/// Range of the across-box coordinates `v` without the outermost 5 % (at least one) on each
/// side, from `TRIM_MIN_POINTS` points on; the plain range below. Reorders `v`.
fn trimmed_width(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let k = if v.len() >= TRIM_MIN_POINTS { (v.len() / 20).max(1) } else { 0 };
    // The k-th smallest and k-th largest: two selections, not a sort.
    let n = v.len();
    let hi = *v.select_nth_unstable_by(n - 1 - k, f64::total_cmp).1;
    let lo = *v[..n - k].select_nth_unstable_by(k, f64::total_cmp).1;
    hi - lo
}

/// Median spacing between consecutive points of one scan line across the track, from the
/// points' (station, offset): a line's points share a station, and a station jump of more than
/// half a line step starts the next line. 0 with fewer than 3 such gaps (too few to tell).
/// `sorted`, `line` and `gaps` are buffers.
fn in_line_spacing(
    coords: &[(f64, f64)],
    line_spacing: f64,
    sorted: &mut Vec<(f64, f64)>,
    line: &mut Vec<f64>,
    gaps: &mut Vec<f64>,
) -> f64 {
    sorted.clear();
    sorted.extend_from_slice(coords);
    // Unstable is the stable order here: pairs equal under the total order are the same bits.
    sorted.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    gaps.clear();
    let mut start = 0;
    for k in 1..=sorted.len() {
        if k == sorted.len() || sorted[k].0 - sorted[k - 1].0 > 0.5 * line_spacing {
            line.clear();
            line.extend(sorted[start..k].iter().map(|c| c.1));
            line.sort_unstable_by(f64::total_cmp);
            // Coincident points (voxel centroids never are) say nothing about the spacing.
            gaps.extend(line.windows(2).map(|w| w[1] - w[0]).filter(|g| *g > 0.005));
            start = k;
        }
    }
    if gaps.len() < 3 {
        return 0.0;
    }
    let mid = gaps.len() / 2;
    *gaps.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// Points sampled for the typical spacing (evenly through the cluster).
const SPACING_SAMPLES: usize = 256;
/// Neighbours farther than this (plan, m) do not count for the typical spacing.
const SPACING_REACH: f32 = 1.0;

/// Median plan distance from a point of the cluster to its nearest neighbour in the cluster
/// (over an even sample of its points; coincident points and those beyond `SPACING_REACH`
/// left out); 0 for fewer than 3 points. `keyed` and `nearest` are buffers.
///
/// The search walks square rings of cells outwards from the point's cell and stops once the
/// ring's inner edge lies beyond the nearest distance found, so a dense cluster looks at a
/// few cells, not at everything within the reach.
fn typical_spacing(pts: &[[f32; 3]], keyed: &mut Vec<(u64, u32)>, nearest: &mut Vec<f32>) -> f64 {
    if pts.len() < 3 {
        return 0.0;
    }
    let (lo, hi) = pts.iter().fold(([f32::MAX; 2], [f32::MIN; 2]), |(lo, hi), p| {
        ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])])
    });
    // About two points' spacing per cell (from the box, which overstates it for a diagonal
    // line: then the cell is coarser, the search as exact).
    let area = ((hi[0] - lo[0]) as f64).max(1e-3) * ((hi[1] - lo[1]) as f64).max(1e-3);
    let cell = (2.0 * (area / pts.len() as f64).sqrt()).clamp(0.05, SPACING_REACH as f64 / 4.0);
    let cell_of = |p: &[f32; 3]| {
        let cx = ((p[0] as f64 - lo[0] as f64) / cell).floor() as i64;
        let cy = ((p[1] as f64 - lo[1] as f64) / cell).floor() as i64;
        (cx, cy)
    };
    let key = |cx: i64, cy: i64| ((cy as u64) << 32) | cx as u64;
    keyed.clear();
    keyed.extend(pts.iter().enumerate().map(|(i, p)| {
        let (cx, cy) = cell_of(p);
        (key(cx, cy), i as u32)
    }));
    keyed.sort_unstable();
    let cell_points = |cx: i64, cy: i64| -> &[(u64, u32)] {
        if cx < 0 || cy < 0 {
            return &[];
        }
        let k = key(cx, cy);
        let a = keyed.partition_point(|e| e.0 < k);
        let b = a + keyed[a..].partition_point(|e| e.0 == k);
        &keyed[a..b]
    };
    let rings = (SPACING_REACH as f64 / cell).ceil() as i64 + 1;
    let r2 = SPACING_REACH * SPACING_REACH;
    let step = (pts.len() / SPACING_SAMPLES).max(1);
    nearest.clear();
    for i in (0..pts.len()).step_by(step) {
        let p = pts[i];
        let (px, py) = cell_of(&p);
        let mut best = f32::MAX;
        for r in 0..=rings {
            for cy in py - r..=py + r {
                // The ring only: its top and bottom rows whole, the columns between at its ends.
                let edge = cy == py - r || cy == py + r;
                let mut cx = px - r;
                while cx <= px + r {
                    for &(_, j) in cell_points(cx, cy) {
                        let q = pts[j as usize];
                        // As the grid search measured it (the plan points have z = 0).
                        let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (0f32 - 0f32).powi(2);
                        if d2 <= r2 && j as usize != i && d2 > 0.0 && d2 < best {
                            best = d2;
                        }
                    }
                    cx += if edge || r == 0 { 1 } else { 2 * r };
                }
            }
            // Points of farther rings lie more than r cells from p (a margin for rounding).
            if best < f32::MAX && (best as f64).sqrt() < r as f64 * cell * (1.0 - 1e-4) {
                break;
            }
        }
        if best < f32::MAX {
            nearest.push(best.sqrt());
        }
    }
    if nearest.is_empty() {
        return 0.0;
    }
    let mid = nearest.len() / 2;
    *nearest.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1 as f64
}

/// Slices along the long axis: at most this many, each at least two fill cells long.
const PROFILE_SLICES: f64 = 10.0;
/// A slice is narrow when its points span less than this share of the box width.
const NARROW_SHARE: f64 = 0.5;

/// Shape within the box, beyond its fill: `narrow_fraction` (how much of the length is a thin
/// stroke: an arrow's shaft, a digit 1) and `core_fill` (how full the box's centre is: ~1 for a
/// bar, ~0 for a ring like the digit 0). `cells` are the occupied fill cells `(u << 32) | v`.
fn shape_profile(
    pts: &[[f32; 3]],
    centre: [f64; 2],
    axis: [f64; 2],
    [umin, umax, vmin, vmax]: [f64; 4],
    (cell_u, cell_v): (f64, f64),
    cells: &[u64],
    f: &mut FeatureVector,
) {
    let perp = [-axis[1], axis[0]];
    // Work in (long, cross) coordinates whichever box axis is the long one.
    let along_u = umax - umin >= vmax - vmin;
    let (l0, l1, c0, c1) = if along_u { (umin, umax, vmin, vmax) } else { (vmin, vmax, umin, umax) };
    let (length, width) = (l1 - l0, c1 - c0);
    if width <= 0.0 || length <= 0.0 {
        return;
    }
    let slice = (length / PROFILE_SLICES).max(2.0 * if along_u { cell_u } else { cell_v });
    let n_slices = ((length / slice).ceil() as usize).max(1);
    let mut span = vec![(f64::MAX, f64::MIN, 0usize); n_slices];
    for p in pts {
        let (dx, dy) = (p[0] as f64 - centre[0], p[1] as f64 - centre[1]);
        let (u, v) = (dx * axis[0] + dy * axis[1], dx * perp[0] + dy * perp[1]);
        let (l, c) = if along_u { (u, v) } else { (v, u) };
        let k = (((l - l0) / slice) as usize).min(n_slices - 1);
        let s = &mut span[k];
        *s = (s.0.min(c), s.1.max(c), s.2 + 1);
    }
    let measured: Vec<&(f64, f64, usize)> = span.iter().filter(|s| s.2 >= 2).collect();
    if !measured.is_empty() {
        let narrow = measured.iter().filter(|s| s.1 - s.0 < NARROW_SHARE * width).count();
        f.set(idx::NARROW_FRACTION, narrow as f64 / measured.len() as f64);
    }
    // Central third of the box, in fill cells (u and v as the fill grid counts them).
    let (nu, nv) = (((umax - umin) / cell_u) as u64 + 1, ((vmax - vmin) / cell_v) as u64 + 1);
    let (u_lo, u_hi) = (nu / 3, (2 * nu).div_ceil(3).max(nu / 3 + 1));
    let (v_lo, v_hi) = (nv / 3, (2 * nv).div_ceil(3).max(nv / 3 + 1));
    let total = (u_hi - u_lo) * (v_hi - v_lo);
    let inside = cells
        .iter()
        .filter(|c| {
            let (u, v) = (*c >> 32, *c & 0xffff_ffff);
            (u_lo..u_hi).contains(&u) && (v_lo..v_hi).contains(&v)
        })
        .count();
    f.set(idx::CORE_FILL, (inside as f64 / total as f64).min(1.0));
}

/// Colour features from the mean colour of the cluster's coloured points: `rgb_present` always
/// (0 without a colour channel), hue, saturation and yellowness only when some point has colour,
/// so colourless surveys leave them unknown and rules fall back to intensity.
fn colour(cloud: &PointCloud, members: &[u32], f: &mut FeatureVector) {
    let Some(rgb) = cloud.rgb.as_deref().filter(|_| cloud.has_rgb()) else {
        f.set(idx::RGB_PRESENT, 0.0);
        return;
    };
    let mut sum = [0f64; 3];
    let mut coloured = 0usize;
    for &i in members {
        let c = rgb[i as usize];
        // 0,0,0 is what scanners write for points no camera image covered, not black paint.
        if c != [0; 3] {
            coloured += 1;
            for k in 0..3 {
                sum[k] += c[k] as f64;
            }
        }
    }
    f.set(idx::RGB_PRESENT, coloured as f64 / members.len().max(1) as f64);
    if coloured == 0 {
        return;
    }
    let mean = sum.map(|v| v / coloured as f64);
    let (hue, saturation, yellowness) = hsv_features(mean);
    f.set(idx::HUE, hue);
    f.set(idx::SATURATION, saturation);
    f.set(idx::YELLOWNESS, yellowness);
}

/// HSV hue (degrees, NaN for grey), HSV saturation and yellowness of one colour (any scale).
pub fn hsv_features([r, g, b]: [f64; 3]) -> (f64, f64, f64) {
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    if max <= 0.0 {
        return (f64::NAN, 0.0, 0.0);
    }
    let c = max - min;
    let hue = if c <= 0.0 {
        f64::NAN
    } else if max == r {
        60.0 * ((g - b) / c).rem_euclid(6.0)
    } else if max == g {
        60.0 * ((b - r) / c + 2.0)
    } else {
        60.0 * ((r - g) / c + 4.0)
    };
    (hue, c / max, (0.5 * (r + g) - b) / max)
}

/// Counts separate stripes in a cross profile (coordinates across the line): bins of
/// `PROFILE_BIN`; stripes are separated by a valley of at least two bins below 15 % of the
/// typical occupied bin. Returns the count and, for two stripes, the valley's centre.
pub fn stripe_count(cross: &[f64]) -> (usize, Option<f64>) {
    if cross.is_empty() {
        return (0, None);
    }
    let lo = cross.iter().cloned().fold(f64::MAX, f64::min);
    let hi = cross.iter().cloned().fold(f64::MIN, f64::max);
    let nb = (((hi - lo) / PROFILE_BIN) as usize + 1).min(4000);
    let mut h = vec![0f64; nb];
    for v in cross {
        h[(((v - lo) / PROFILE_BIN) as usize).min(nb - 1)] += 1.0;
    }
    // Raw bins (a 5 cm voxel spacing leaves single empty bins inside a stripe, which the
    // two-bin gap rule ignores); the floor is relative to the typical occupied bin.
    let occupied: Vec<f64> = h.iter().cloned().filter(|v| *v > 0.0).collect();
    let typical = occupied.iter().sum::<f64>() / occupied.len().max(1) as f64;
    let floor = 0.15 * typical;
    let smooth = h;
    let mut stripes = 0;
    let mut gap_run = 0usize;
    let mut in_stripe = false;
    let mut valleys: Vec<(usize, usize)> = Vec::new();
    let mut gap_start = 0usize;
    for (i, v) in smooth.iter().enumerate() {
        if *v > floor {
            if !in_stripe {
                if stripes > 0 && gap_run < 2 {
                    // A dip too short to be a gap: same stripe.
                } else {
                    if stripes > 0 {
                        valleys.push((gap_start, i));
                    }
                    stripes += 1;
                }
                in_stripe = true;
            }
            gap_run = 0;
        } else {
            if in_stripe {
                gap_start = i;
            }
            in_stripe = false;
            gap_run += 1;
        }
    }
    let split =
        if stripes == 2 { valleys.first().map(|(a, b)| lo + (*a + *b) as f64 * 0.5 * PROFILE_BIN) } else { None };
    (stripes, split)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trimmed_width_drops_one_stray_point_beside_a_line() {
        // 30 hits spread over a 0.4 m line's width and one bled return 0.12 m beside it.
        let mut v: Vec<f64> = (0..30).map(|k| -0.2 + 0.4 * ((k * 7) % 30) as f64 / 29.0).collect();
        v.push(-0.32);
        let tw = trimmed_width(&mut v.clone());
        assert!((tw - 0.4).abs() < 0.03, "{tw}");
        // Below 20 points nothing is trimmed: the range.
        assert!(
            (trimmed_width(&mut v[20..].to_vec()) - (v[20..].iter().cloned().fold(f64::MIN, f64::max) + 0.32)).abs()
                < 1e-12
        );
        assert_eq!(trimmed_width(&mut []), 0.0);
    }

    #[test]
    fn obb_of_a_known_rectangle() {
        // A 4 m x 0.4 m rectangle rotated 30 degrees, sampled on a 2 cm grid.
        let mut c = PointCloud::with_origin([0.0; 3]);
        let a = 30f64.to_radians();
        for i in 0..=200 {
            for j in 0..=20 {
                let (u, v) = (i as f64 * 0.02, j as f64 * 0.02);
                c.push_world([10.0 + u * a.cos() - v * a.sin(), 5.0 + u * a.sin() + v * a.cos(), 0.0], 100, None, 2);
            }
        }
        let members: Vec<u32> = (0..c.len() as u32).collect();
        let (f, s) = compute(&c, &members, None, None, FILL_CELL, f64::NAN);
        assert!((f.get(idx::LENGTH) - 4.0).abs() < 1e-3, "{}", f.get(idx::LENGTH));
        assert!((f.get(idx::WIDTH) - 0.4).abs() < 1e-3);
        assert!((f.get(idx::ASPECT) - 10.0).abs() < 0.05);
        // Long axis at 30 deg from +x = 60 deg clockwise from north.
        assert!((f.get(idx::HEADING) - 60.0).abs() < 0.1, "{}", f.get(idx::HEADING));
        assert!(f.get(idx::FILL) > 0.9);
        assert_eq!(f.get(idx::STRIPES), 1.0);
        assert!((s.centroid[0] - (10.0 + 2.0 * a.cos() - 0.2 * a.sin())).abs() < 1e-3);
    }

    /// Features of the cells of a pixel mask (rows along +y, '#' painted), sampled on a 2 cm grid.
    fn mask_features(rows: &[&str], cell: (f64, f64)) -> FeatureVector {
        let mut c = PointCloud::with_origin([0.0; 3]);
        for (r, row) in rows.iter().enumerate() {
            for (k, ch) in row.chars().enumerate() {
                if ch != '#' {
                    continue;
                }
                let (nx, ny) = ((cell.0 / 0.02) as usize, (cell.1 / 0.02) as usize);
                for i in 0..nx {
                    for j in 0..ny {
                        let (x, y) = (k as f64 * cell.0 + i as f64 * 0.02, r as f64 * cell.1 + j as f64 * 0.02);
                        c.push_world([x, y, 0.0], 100, None, 2);
                    }
                }
            }
        }
        let members: Vec<u32> = (0..c.len() as u32).collect();
        compute(&c, &members, None, None, FILL_CELL, f64::NAN).0
    }

    #[test]
    fn stroke_shape_of_a_bar_a_ring_and_an_arrow() {
        let cell = (0.18, 0.32);
        let bar = mask_features(&["#####"; 7], cell);
        assert_eq!(bar.get(idx::NARROW_FRACTION), 0.0);
        assert!(bar.get(idx::CORE_FILL) > 0.95);
        let zero = mask_features(&["#####", "#...#", "#...#", "#...#", "#...#", "#...#", "#####"], cell);
        assert_eq!(zero.get(idx::NARROW_FRACTION), 0.0);
        assert!(zero.get(idx::CORE_FILL) < 0.05, "{}", zero.get(idx::CORE_FILL));
        // A straight arrow: shaft one pixel wide, head five wide (rows from the tail).
        let arrow = mask_features(
            &["..#..", "..#..", "..#..", "..#..", "..#..", "..#..", "..#..", "#####", ".###.", "..#.."],
            (0.2, 0.5),
        );
        assert!(arrow.get(idx::NARROW_FRACTION) >= 0.6, "{}", arrow.get(idx::NARROW_FRACTION));
    }

    #[test]
    fn colour_of_a_yellow_and_a_white_cluster() {
        // Noisy yellow paint (~ 230, 180, 40 in 8 bits) and white paint (~ 235, 235, 230), same intensity.
        let mut c = PointCloud::with_origin([0.0; 3]);
        let mut rng = crate::scene::geom::SplitMix64::stream(3, 4);
        let mut noisy = |v: f64| ((v + 12.0 * rng.normal()).clamp(0.0, 255.0) * 257.0) as u16;
        let mut rgb = Vec::new();
        for i in 0..400 {
            let (base, x) = if i < 200 { ([230.0, 180.0, 40.0], 0.0) } else { ([235.0, 235.0, 230.0], 1.0) };
            c.push_world([x, (i % 200) as f64 * 0.02, 0.0], 3000, None, 2);
            rgb.push([noisy(base[0]), noisy(base[1]), noisy(base[2])]);
        }
        // One uncoloured point (0,0,0) in the yellow cluster lowers the fraction, not the colour.
        rgb[0] = [0; 3];
        c.rgb = Some(rgb);
        let yellow: Vec<u32> = (0..200).collect();
        let white: Vec<u32> = (200..400).collect();
        let (fy, _) = compute(&c, &yellow, None, None, FILL_CELL, f64::NAN);
        let (fw, _) = compute(&c, &white, None, None, FILL_CELL, f64::NAN);
        assert!((fy.get(idx::RGB_PRESENT) - 199.0 / 200.0).abs() < 1e-9);
        assert!((fy.get(idx::HUE) - 44.2).abs() < 2.0, "{}", fy.get(idx::HUE));
        assert!(fy.get(idx::SATURATION) > 0.7 && fy.get(idx::YELLOWNESS) > 0.5);
        assert_eq!(fw.get(idx::RGB_PRESENT), 1.0);
        assert!(fw.get(idx::SATURATION) < 0.1 && fw.get(idx::YELLOWNESS).abs() < 0.1);
        // Same intensity: only colour separates them.
        assert_eq!(fy.get(idx::MEAN_INTENSITY), fw.get(idx::MEAN_INTENSITY));
        // Without a colour channel: present 0, colour unknown.
        c.rgb = None;
        let (fn_, _) = compute(&c, &yellow, None, None, FILL_CELL, f64::NAN);
        assert_eq!(fn_.get(idx::RGB_PRESENT), 0.0);
        assert!(fn_.get(idx::HUE).is_nan() && fn_.get(idx::SATURATION).is_nan() && fn_.get(idx::YELLOWNESS).is_nan());
    }

    #[test]
    fn fill_cells_follow_the_scan_lattice() {
        // Three scan lines 0.12 m apart, 0.45 m between a line's points: the in-line spacing.
        let coords: Vec<(f64, f64)> =
            (0..3).flat_map(|l| (0..7).map(move |k| (100.0 + l as f64 * 0.12, 13.0 + k as f64 * 0.45))).collect();
        let mut b = (Vec::new(), Vec::new(), Vec::new());
        assert!((in_line_spacing(&coords, 0.12, &mut b.0, &mut b.1, &mut b.2) - 0.45).abs() < 1e-9);
        // One point per line: nothing to measure.
        assert_eq!(in_line_spacing(&coords[..1], 0.12, &mut b.0, &mut b.1, &mut b.2), 0.0);
        // A box along the track keeps the along step on u; across it (90°), the axes swap.
        let (u, v) = lattice_cells(0.15, 0.56, 0.0);
        assert!((u - 0.15).abs() < 1e-9 && (v - 0.56).abs() < 1e-9);
        let (u, v) = lattice_cells(0.15, 0.56, std::f64::consts::FRAC_PI_2);
        assert!((u - 0.56).abs() < 1e-9 && (v - 0.15).abs() < 1e-9);
    }

    #[test]
    fn hsv_of_primaries() {
        let (h, s, y) = hsv_features([1.0, 1.0, 0.0]);
        assert_eq!((h, s, y), (60.0, 1.0, 1.0));
        assert_eq!(hsv_features([1.0, 0.0, 0.0]).0, 0.0);
        assert_eq!(hsv_features([0.0, 0.0, 1.0]).0, 240.0);
        assert!((hsv_features([1.0, 0.0, 0.1]).0 - 354.0).abs() < 1e-9);
        let (h, s, y) = hsv_features([0.5, 0.5, 0.5]);
        assert!(h.is_nan() && s == 0.0 && y == 0.0);
    }

    #[test]
    fn two_stripes_are_counted() {
        // Two 10 cm stripes 10 cm apart, sampled every 2 cm.
        let cross: Vec<f64> =
            (0..=5).chain(10..=15).map(|k| k as f64 * 0.02).flat_map(|v| std::iter::repeat_n(v, 20)).collect();
        let (n, split) = stripe_count(&cross);
        assert_eq!(n, 2);
        let s = split.unwrap();
        assert!(s > 0.1 && s < 0.2, "{s}");
        let single: Vec<f64> = (0..=10).map(|k| k as f64 * 0.02).collect();
        assert_eq!(stripe_count(&single).0, 1);
    }
}
