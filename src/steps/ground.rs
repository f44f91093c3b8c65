//! The `ground` stage: the Cloth Simulation Filter (CSF) of Zhang et al. 2016, "An easy-to-use
//! airborne LiDAR data filtering method based on cloth simulation", Remote Sens. 8(6) 501.
//!
//! The cloud is turned upside down (z → −z) and a grid of cloth particles falls onto it under
//! gravity (Verlet integration, paper eq. 1–2), held together by internal springs whose
//! stiffness is the rigidness (paper §2.2, eq. 3). A particle that falls below the
//! intersection height value (IHV) of its cell — the highest inverted point there, i.e. the
//! lowest real point — is put back on it and becomes unmovable. When the cloth has settled
//! (largest movement of a step below `convergence`, or `iterations` reached) every point whose
//! vertical distance to the cloth (bilinear interpolation of the particle heights) is below
//! `class_threshold` is ground (class 2), every other point unclassified (class 1).
//!
//! Differences from the authors' code, and why:
//! - the spring solver is a parallel, order-free (Jacobi) relaxation: per constraint pass each
//!   movable particle moves half-way toward the mean of its four neighbours (unmovable
//!   neighbours weighted double, since they carry no share of the correction), repeated
//!   `rigidness` times — the paper's "rn" repetitions — so it runs on all cores and gives the
//!   same answer whatever the thread count;
//! - the IHV is the highest inverted point of each cell (the paper's nearest-point IHV is
//!   available as `ihv_nearest`): in dense mobile-mapping data a cell holds hundreds of points
//!   and the nearest one may be a car body or a kerb face;
//! - an optional despike (`pit_depth`) lifts a cell lower than all eight neighbours by more than
//!   the given depth to its lowest neighbour: stray points below the road (multipath) would
//!   otherwise pin the rigid cloth down and tear a hole of non-ground around each of them.
use super::{OptKind, OptValue, OptionSpec, Options, Step, StepInfo, StepInput, StepReport};
use crate::error::{Error, Result};
use crate::model::PointCloud;
use crate::model::cloud::class;
use rayon::prelude::*;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

pub struct Ground;

/// Velocity damping of the Verlet step (the authors' value).
const DAMPING: f32 = 0.01;
/// Gravity (the authors' value), multiplied by the squared time step.
const GRAVITY: f64 = 0.2;
/// Empty cells around the bounding box, so the cloth hangs over the cloud's edges.
const BUFFER_CELLS: usize = 2;
/// Height above the highest inverted point where the cloth starts.
const START_CLEARANCE: f32 = 0.05;
/// Largest cloth (cells) a single run may allocate (~20 bytes a cell, so ≈ 0.6 GiB). Beyond
/// that the survey must be tiled or the resolution coarsened.
pub const MAX_CLOTH_CELLS: usize = 30_000_000;
/// Slope post-processing only treats movable regions larger than this (particles), as the
/// authors' code does: smaller ones are the cloth bridging objects.
const MIN_SLOPE_COMPONENT: usize = 50;

static OPTIONS: &[OptionSpec] = &[
    OptionSpec {
        name: "cloth_resolution",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.5),
        min: 0.01,
        max: 100.0,
        doc: "Horizontal spacing of the cloth particles (grid cell edge). Smaller follows the terrain more closely but costs more; about 2-4 times the point spacing is usual.",
    },
    OptionSpec {
        name: "rigidness",
        kind: OptKind::Int,
        unit: "",
        default: OptValue::Int(3),
        min: 1.0,
        max: 3.0,
        doc: "Cloth stiffness (paper's rn): 1 steep terrain, 2 terraces/gentle slopes, 3 flat (urban streets). Number of half-way spring corrections per time step.",
    },
    OptionSpec {
        name: "time_step",
        kind: OptKind::Float,
        unit: "",
        default: OptValue::Float(0.65),
        min: 0.01,
        max: 2.0,
        doc: "Time step of the Verlet integration; gravity displacement per step is 0.2 * time_step^2.",
    },
    OptionSpec {
        name: "iterations",
        kind: OptKind::Int,
        unit: "",
        default: OptValue::Int(500),
        min: 1.0,
        max: 100_000.0,
        doc: "Maximum number of simulation steps.",
    },
    OptionSpec {
        name: "class_threshold",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.25),
        min: 0.001,
        max: 100.0,
        doc: "A point closer (vertically) than this to the settled cloth is ground. 0.25 m rather than the airborne 0.5 m: mobile-mapping range noise is 1-3 cm and a rigid cloth sits within about 0.1 m of kerb tops, while car bodies, bumpers and low vegetation start higher.",
    },
    OptionSpec {
        name: "slope_smooth",
        kind: OptKind::Bool,
        unit: "",
        default: OptValue::Bool(false),
        min: 0.0,
        max: 0.0,
        doc: "Post-processing for steep slopes (paper §2.3): small movable cloth regions next to settled particles are snapped onto the terrain when their IHV differs from the neighbour by less than slope_step.",
    },
    OptionSpec {
        name: "slope_step",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.3),
        min: 0.0,
        max: 100.0,
        doc: "Height difference below which slope post-processing snaps a particle onto the terrain (the authors' height_diff_threshold).",
    },
    OptionSpec {
        name: "convergence",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.005),
        min: 0.0,
        max: 10.0,
        doc: "Stop when no particle moved more than this in one step (the authors' 0.005 m).",
    },
    OptionSpec {
        name: "pit_depth",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.5),
        min: 0.0,
        max: 1000.0,
        doc: "Despike: a cloth cell lower than all 8 neighbours by more than this (stray points below the surface) is lifted to its lowest neighbour before the simulation; 0 disables.",
    },
    OptionSpec {
        name: "floor_support",
        kind: OptKind::Int,
        unit: "points",
        default: OptValue::Int(2),
        min: 0.0,
        max: 64.0,
        doc: "A cell's floor (IHV) is its lowest point with at least this many other points within class_threshold of its height in the cell and the 8 around it: a stray return below the road (multipath, in every real survey) has none and cannot pin the cloth. Cells whose neighbourhood holds this many points or fewer keep their lowest point; 0 = the plain lowest point.",
    },
    OptionSpec {
        name: "ihv_nearest",
        kind: OptKind::Bool,
        unit: "",
        default: OptValue::Bool(false),
        min: 0.0,
        max: 0.0,
        doc: "Use the paper's IHV (height of the point nearest each particle) instead of the lowest point of the cell.",
    },
];

static INFO: StepInfo = StepInfo {
    name: "ground",
    summary: "Cloth Simulation Filter: drops a rigid cloth on the inverted cloud and marks points near it as ground (class 2), the rest unclassified (class 1); keeps all points",
    reference: "Zhang W. et al. 2016, An easy-to-use airborne LiDAR data filtering method based on cloth simulation, Remote Sens. 8(6) 501, doi:10.3390/rs8060501 (eqs. 1-3, §2.2-2.3); seed 000 §2.2.1",
    options: OPTIONS,
};

/// CSF parameters (see the option docs).
#[derive(Debug, Clone, PartialEq)]
pub struct CsfParams {
    pub cloth_resolution: f64,
    pub rigidness: u32,
    pub time_step: f64,
    pub iterations: usize,
    pub class_threshold: f64,
    pub slope_smooth: bool,
    pub slope_step: f64,
    pub convergence: f64,
    pub pit_depth: f64,
    pub floor_support: usize,
    pub ihv_nearest: bool,
}

impl Default for CsfParams {
    fn default() -> Self {
        CsfParams::from_options(&Options::defaults(INFO.name, OPTIONS))
    }
}

impl CsfParams {
    pub fn from_options(o: &Options) -> Self {
        CsfParams {
            cloth_resolution: o.f64("cloth_resolution"),
            rigidness: o.usize("rigidness").clamp(1, 3) as u32,
            time_step: o.f64("time_step"),
            iterations: o.usize("iterations").max(1),
            class_threshold: o.f64("class_threshold"),
            slope_smooth: o.bool("slope_smooth"),
            slope_step: o.f64("slope_step"),
            convergence: o.f64("convergence"),
            pit_depth: o.f64("pit_depth"),
            floor_support: o.usize("floor_support"),
            ihv_nearest: o.bool("ihv_nearest"),
        }
    }
}

/// What one CSF run did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CsfStats {
    pub ground_points: usize,
    pub cloth_cells: usize,
    pub iterations: usize,
    /// True when the run stopped on `convergence` rather than on `iterations`.
    pub converged: bool,
}

/// The settled cloth: particle heights in the inverted frame (h = −z) on a regular grid.
#[derive(Debug, Clone)]
pub struct Cloth {
    pub cols: usize,
    pub rows: usize,
    /// Local (x, y) of particle (0, 0).
    pub origin: [f64; 2],
    pub resolution: f64,
    /// Inverted heights, row-major (`row * cols + col`).
    pub height: Vec<f32>,
}

impl Cloth {
    /// Real (non-inverted) cloth height at local (x, y), bilinear between the four particles.
    #[inline]
    pub fn z_at(&self, x: f32, y: f32) -> f32 {
        let fx = ((x as f64 - self.origin[0]) / self.resolution) as f32;
        let fy = ((y as f64 - self.origin[1]) / self.resolution) as f32;
        let c0 = (fx.floor().max(0.0) as usize).min(self.cols - 2);
        let r0 = (fy.floor().max(0.0) as usize).min(self.rows - 2);
        let tx = (fx - c0 as f32).clamp(0.0, 1.0);
        let ty = (fy - r0 as f32).clamp(0.0, 1.0);
        let i = r0 * self.cols + c0;
        let h = &self.height;
        let top = h[i] + (h[i + 1] - h[i]) * tx;
        let bottom = h[i + self.cols] + (h[i + self.cols + 1] - h[i + self.cols]) * tx;
        -(top + (bottom - top) * ty)
    }
}

/// Float → u32 key whose unsigned order is the float's order (for atomic max).
#[inline]
fn ordered_key(v: f32) -> u32 {
    let b = v.to_bits();
    if b >> 31 == 1 { !b } else { b | 0x8000_0000 }
}

#[inline]
fn from_ordered_key(k: u32) -> f32 {
    f32::from_bits(if k >> 31 == 1 { k & 0x7fff_ffff } else { !k })
}

fn is_finite3(p: &[f32; 3]) -> bool {
    p[0].is_finite() && p[1].is_finite() && p[2].is_finite()
}

/// Plan-view bounds of the finite points, or `None` when there are none.
fn finite_bounds(xyz: &[[f32; 3]]) -> Option<[f32; 4]> {
    let b = xyz
        .par_iter()
        .filter(|p| is_finite3(p))
        .fold(
            || [f32::INFINITY, f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY],
            |b, p| [b[0].min(p[0]), b[1].min(p[1]), b[2].max(p[0]), b[3].max(p[1])],
        )
        .reduce(
            || [f32::INFINITY, f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY],
            |a, b| [a[0].min(b[0]), a[1].min(b[1]), a[2].max(b[2]), a[3].max(b[3])],
        );
    (b[0] <= b[2]).then_some(b)
}

/// The cloth grid laid over the cloud, with the IHV of every particle (NaN: no point).
struct Grid {
    cols: usize,
    rows: usize,
    origin: [f64; 2],
    res: f64,
}

impl Grid {
    fn new(bounds: [f32; 4], res: f64) -> Result<Grid> {
        let span_x = (bounds[2] - bounds[0]) as f64;
        let span_y = (bounds[3] - bounds[1]) as f64;
        let cols_f = (span_x / res).floor() + 1.0 + 2.0 * BUFFER_CELLS as f64;
        let rows_f = (span_y / res).floor() + 1.0 + 2.0 * BUFFER_CELLS as f64;
        if cols_f * rows_f > MAX_CLOTH_CELLS as f64 {
            return Err(Error::option(
                "stage `ground`",
                "cloth_resolution",
                format!(
                    "the cloud spans {span_x:.1} m x {span_y:.1} m, which at {res} m needs {:.0} cloth cells (limit {MAX_CLOTH_CELLS}); raise cloth_resolution or process the survey in tiles",
                    cols_f * rows_f
                ),
            ));
        }
        let b = BUFFER_CELLS as f64 * res;
        Ok(Grid {
            cols: cols_f as usize,
            rows: rows_f as usize,
            origin: [bounds[0] as f64 - b, bounds[1] as f64 - b],
            res,
        })
    }

    /// Nearest particle of a local point, and its squared plan distance in cell units.
    #[inline]
    fn nearest(&self, p: &[f32; 3]) -> (usize, f32) {
        let fx = (p[0] as f64 - self.origin[0]) / self.res;
        let fy = (p[1] as f64 - self.origin[1]) / self.res;
        let c = (fx.round().max(0.0) as usize).min(self.cols - 1);
        let r = (fy.round().max(0.0) as usize).min(self.rows - 1);
        let (dx, dy) = ((fx - c as f64) as f32, (fy - r as f64) as f32);
        (r * self.cols + c, dx * dx + dy * dy)
    }

    fn cells(&self) -> usize {
        self.cols * self.rows
    }
}

/// Intersection height values: per particle the inverted height it collides with (NaN: no
/// point in its cell). One parallel pass over the points with atomic max / min.
fn rasterize(grid: &Grid, xyz: &[[f32; 3]], nearest: bool) -> Vec<f32> {
    if nearest {
        // Key: squared distance (non-negative float bits order as integers) in the high half,
        // then the inverted height reversed, so ties go to the highest inverted point.
        let best: Vec<AtomicU64> = (0..grid.cells()).map(|_| AtomicU64::new(u64::MAX)).collect();
        xyz.par_iter().filter(|p| is_finite3(p)).for_each(|p| {
            let (i, d2) = grid.nearest(p);
            let key = ((d2.to_bits() as u64) << 32) | (!ordered_key(-p[2]) as u64);
            best[i].fetch_min(key, Ordering::Relaxed);
        });
        best.into_par_iter()
            .map(|k| {
                let k = k.into_inner();
                if k == u64::MAX { f32::NAN } else { from_ordered_key(!(k as u32)) }
            })
            .collect()
    } else {
        // 0 is below every finite key, so it marks an empty cell.
        let best: Vec<AtomicU32> = (0..grid.cells()).map(|_| AtomicU32::new(0)).collect();
        xyz.par_iter().filter(|p| is_finite3(p)).for_each(|p| {
            best[grid.nearest(p).0].fetch_max(ordered_key(-p[2]), Ordering::Relaxed);
        });
        best.into_par_iter()
            .map(|k| {
                let k = k.into_inner();
                if k == 0 { f32::NAN } else { from_ordered_key(k) }
            })
            .collect()
    }
}

/// Share of the returns of a 3 x 3 cell block that a floor's level (within `class_threshold`)
/// must hold besides the `floor_support` count: a few chance echoes among hundreds of returns
/// are no surface; ground seen beside a car or under a tree still holds more.
const MIN_LEVEL_SHARE: f64 = 0.05;

/// Intersection height values from supported floors: per cell the lowest point that has at
/// least `support` other points within `reach` of its height in its own and the eight
/// neighbouring cells (inverted: the highest such inverted point). A return from below the road
/// (multipath) is isolated in height, so it does not hold the cloth down however deep it lies,
/// while the real surface always has returns around it at its own level — also a lone ground
/// return at the foot of a wall or a car, whose neighbours lie in the cells beside it. A cell
/// whose neighbourhood holds at most `support` points keeps its lowest point (sparse data; the
/// despike still guards it); a cell whose points are all unsupported stays empty and is filled
/// from its neighbours like a gap.
fn supported_floor(grid: &Grid, xyz: &[[f32; 3]], support: usize, reach: f32) -> Vec<f32> {
    // (cell, height) keys sorted: each cell's heights ascending, cells in order.
    let mut keys: Vec<u64> = xyz
        .par_iter()
        .filter(|p| is_finite3(p))
        .map(|p| ((grid.nearest(p).0 as u64) << 32) | ordered_key(p[2]) as u64)
        .collect();
    keys.par_sort_unstable();
    // start[c]..start[c + 1]: the keys of cell c.
    let cells = grid.cells();
    let mut start = vec![0usize; cells + 1];
    for k in &keys {
        start[(k >> 32) as usize + 1] += 1;
    }
    for c in 0..cells {
        start[c + 1] += start[c];
    }
    let (cols, rows) = (grid.cols, grid.rows);
    // The keys are read in place (the low half decodes to the height): no copy of the heights,
    // no allocation per cell.
    let height = |k: &u64| from_ordered_key(*k as u32);
    let run = |c: usize| &keys[start[c]..start[c + 1]];
    (0..cells)
        .into_par_iter()
        .map(|cell| {
            let own = run(cell);
            if own.is_empty() {
                return f32::NAN;
            }
            let (r, c) = (cell / cols, cell % cols);
            // The 3 x 3 block (fewer at the grid's edge), row by row.
            let mut around: [&[u64]; 9] = [&[]; 9];
            let mut n_around = 0;
            for rr in r.saturating_sub(1)..=(r + 1).min(rows - 1) {
                for cc in c.saturating_sub(1)..=(c + 1).min(cols - 1) {
                    around[n_around] = run(rr * cols + cc);
                    n_around += 1;
                }
            }
            let around = &around[..n_around];
            let total: usize = around.iter().map(|h| h.len()).sum();
            if total <= support {
                return -height(&own[0]);
            }
            // Echoes below the road can meet one another by chance in a dense survey; a real
            // surface holds a share of the returns around it, they hold a few of hundreds.
            let needed = (support + 1).max((total as f64 * MIN_LEVEL_SHARE).ceil() as usize);
            // Points of the neighbourhood within `reach` of height z (z itself included).
            let near = |z: f32| -> usize {
                around
                    .iter()
                    .map(|h| {
                        h.partition_point(|k| height(k) <= z + reach) - h.partition_point(|k| height(k) < z - reach)
                    })
                    .sum()
            };
            own.iter().map(height).find(|z| near(*z) >= needed).map_or(f32::NAN, |z| -z)
        })
        .collect()
}

/// Lifts isolated pits (spikes in the inverted frame): a filled cell higher (inverted) than all
/// but one of its filled 8-neighbours (at least 4 of them) by more than `depth` gets the second
/// highest neighbour's value. Allowing one deep neighbour catches stray points in adjacent cells;
/// the bottom of a valley or ditch has two neighbours along it at its own level and is kept.
fn despike(ihv: &mut Vec<f32>, cols: usize, rows: usize, depth: f32) -> usize {
    let src: &[f32] = ihv;
    let out: Vec<(f32, bool)> = (0..rows)
        .into_par_iter()
        .flat_map_iter(|r| {
            (0..cols).map(move |c| {
                let v = src[r * cols + c];
                if v.is_nan() {
                    return (v, false);
                }
                // The two highest neighbours.
                let (mut first, mut second, mut n) = (f32::NEG_INFINITY, f32::NEG_INFINITY, 0);
                for dr in -1i64..=1 {
                    for dc in -1i64..=1 {
                        let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                        if (dr == 0 && dc == 0) || rr < 0 || cc < 0 || rr >= rows as i64 || cc >= cols as i64 {
                            continue;
                        }
                        let w = src[rr as usize * cols + cc as usize];
                        if w.is_nan() {
                            continue;
                        }
                        n += 1;
                        if w > first {
                            second = first;
                            first = w;
                        } else if w > second {
                            second = w;
                        }
                    }
                }
                if n >= 4 && v - second > depth { (second, true) } else { (v, false) }
            })
        })
        .collect();
    let lifted = out.iter().filter(|o| o.1).count();
    *ihv = out.into_iter().map(|o| o.0).collect();
    lifted
}

/// Gives empty cells the mean of the nearest filled cell in each of the four grid directions
/// (the authors' scan-line fill), so the cloth does not sag through gaps in the data. Linear in
/// the number of cells. Returns false when no cell is filled.
fn fill_holes(ihv: &mut [f32], cols: usize, rows: usize) -> bool {
    let mut sum = vec![0f32; ihv.len()];
    let mut count = vec![0u8; ihv.len()];
    // Rows: left-to-right and right-to-left sweeps, in parallel per row.
    ihv.par_chunks(cols).zip(sum.par_chunks_mut(cols)).zip(count.par_chunks_mut(cols)).for_each(|((h, s), n)| {
        let mut last = f32::NAN;
        for c in 0..cols {
            if h[c].is_nan() {
                if !last.is_nan() {
                    s[c] += last;
                    n[c] += 1;
                }
            } else {
                last = h[c];
            }
        }
        last = f32::NAN;
        for c in (0..cols).rev() {
            if h[c].is_nan() {
                if !last.is_nan() {
                    s[c] += last;
                    n[c] += 1;
                }
            } else {
                last = h[c];
            }
        }
    });
    // Columns: top-down and bottom-up, one row at a time (cache-friendly).
    let mut last = vec![f32::NAN; cols];
    for order in [false, true] {
        last.fill(f32::NAN);
        for k in 0..rows {
            let r = if order { rows - 1 - k } else { k };
            for c in 0..cols {
                let i = r * cols + c;
                if ihv[i].is_nan() {
                    if !last[c].is_nan() {
                        sum[i] += last[c];
                        count[i] += 1;
                    }
                } else {
                    last[c] = ihv[i];
                }
            }
        }
    }
    let mut any = false;
    for i in 0..ihv.len() {
        if ihv[i].is_nan() {
            if count[i] > 0 {
                ihv[i] = sum[i] / count[i] as f32;
            }
        } else {
            any = true;
        }
    }
    any
}

/// The springs of a particle, as in the authors' cloth: the 8 immediate neighbours (distance 1
/// and √2) and the 8 secondary ones (distance 2 and 2√2), as (row, column) steps.
const SPRINGS: [(i32, i32); 16] = [
    (0, -1),
    (0, 1),
    (-1, 0),
    (1, 0),
    (-1, -1),
    (-1, 1),
    (1, -1),
    (1, 1),
    (0, -2),
    (0, 2),
    (-2, 0),
    (2, 0),
    (-2, -2),
    (-2, 2),
    (2, -2),
    (2, 2),
];

/// One Jacobi constraint pass: each movable particle moves half-way toward the weighted mean of
/// the particles it is sprung to (unmovable ones weigh 2, as they take no share of the
/// correction). Reads `src`, writes `dst`, so rows run in parallel and the result does not
/// depend on the order. `weight[i]`: 1 for a movable particle, 2 for a settled one.
///
/// Interior cells (all 16 springs inside the grid) are computed a row at a time, the springs
/// summed in `SPRINGS` order for every cell, movable or not (a settled one then keeps its
/// height): straight-line arithmetic the compiler vectorizes, the same sums as cell by cell.
fn relax(src: &[f32], dst: &mut [f32], weight: &[f32], cols: usize, rows: usize) {
    dst.par_chunks_mut(cols).enumerate().for_each(|(r, out)| {
        let base = r * cols;
        let one_cell = |c: usize| -> f32 {
            let i = base + c;
            let h = src[i];
            if weight[i] != 1.0 {
                return h;
            }
            let (mut acc, mut wsum) = (0f32, 0f32);
            for &(dr, dc) in &SPRINGS {
                let (rr, cc) = (r as i64 + dr as i64, c as i64 + dc as i64);
                if rr < 0 || cc < 0 || rr >= rows as i64 || cc >= cols as i64 {
                    continue;
                }
                let j = rr as usize * cols + cc as usize;
                let w = weight[j];
                acc += w * src[j];
                wsum += w;
            }
            if wsum > 0.0 { h + 0.5 * (acc / wsum - h) } else { h }
        };
        if !(r >= 2 && r + 2 < rows && cols > 4) {
            for (c, o) in out.iter_mut().enumerate() {
                *o = one_cell(c);
            }
            return;
        }
        for c in [0, 1, cols - 2, cols - 1] {
            out[c] = one_cell(c);
        }
        // Spring `t` of interior cell `2 + k` reads element `k` of slice `t`.
        let m = cols - 4;
        fn springs_of<'a>(v: &'a [f32], base: usize, cols: usize, m: usize) -> [&'a [f32]; 16] {
            std::array::from_fn(|t| {
                let (dr, dc) = SPRINGS[t];
                let start = (base as isize + dr as isize * cols as isize + 2 + dc as isize) as usize;
                &v[start..start + m]
            })
        }
        let (hs, ws) = (springs_of(src, base, cols, m), springs_of(weight, base, cols, m));
        let (h, own_weight) = (&src[base + 2..base + 2 + m], &weight[base + 2..base + 2 + m]);
        // `LANES` cells at a time in fixed-size arrays (what the compiler turns into vector
        // registers), the rest one by one; per cell the same operations in the same order.
        const LANES: usize = 8;
        let lanes = |v: &[f32], k: usize| -> [f32; LANES] { v[k..k + LANES].try_into().expect("LANES") };
        let mut k = 0;
        while k + LANES <= m {
            let (hk, own) = (lanes(h, k), lanes(own_weight, k));
            let o = &mut out[2 + k..2 + k + LANES];
            // Settled particles keep their height: late in the simulation most cells are.
            if own.iter().all(|w| *w != 1.0) {
                o.copy_from_slice(&hk);
                k += LANES;
                continue;
            }
            let (mut acc, mut wsum) = ([0f32; LANES], [0f32; LANES]);
            for t in 0..16 {
                let (w, x) = (lanes(ws[t], k), lanes(hs[t], k));
                for l in 0..LANES {
                    acc[l] += w[l] * x[l];
                    wsum[l] += w[l];
                }
            }
            for l in 0..LANES {
                let moved = hk[l] + 0.5 * (acc[l] / wsum[l] - hk[l]);
                o[l] = if own[l] == 1.0 { moved } else { hk[l] };
            }
            k += LANES;
        }
        for k in k..m {
            let (mut acc, mut wsum) = (0f32, 0f32);
            for t in 0..16 {
                let w = ws[t][k];
                acc += w * hs[t][k];
                wsum += w;
            }
            let moved = h[k] + 0.5 * (acc / wsum - h[k]);
            out[2 + k] = if own_weight[k] == 1.0 { moved } else { h[k] };
        }
    });
}

/// Slope post-processing (paper §2.3, the authors' `movableFilter`): in every 4-connected region
/// of still-movable particles larger than `MIN_SLOPE_COMPONENT` (cloth hanging over a steep
/// slope rather than over an object), particles next to a settled one whose IHV differs from it
/// by less than `step` are snapped onto their IHV, and the snapping spreads through the region
/// while neighbouring IHVs stay within `step` of each other.
fn slope_postprocess(height: &mut [f32], movable: &mut [bool], ihv: &[f32], cols: usize, rows: usize, step: f32) {
    let n = cols * rows;
    let mut seen = vec![false; n];
    let mut members = Vec::new();
    let mut queue = VecDeque::new();
    let neighbours = |i: usize| {
        let (r, c) = (i / cols, i % cols);
        [
            (c > 0).then(|| i - 1),
            (c + 1 < cols).then(|| i + 1),
            (r > 0).then(|| i - cols),
            (r + 1 < rows).then(|| i + cols),
        ]
    };
    let close = |a: f32, b: f32| (a - b).abs() < step;
    for seed in 0..n {
        if !movable[seed] || seen[seed] {
            continue;
        }
        members.clear();
        seen[seed] = true;
        queue.push_back(seed);
        while let Some(i) = queue.pop_front() {
            members.push(i);
            for j in neighbours(i).into_iter().flatten() {
                if movable[j] && !seen[j] {
                    seen[j] = true;
                    queue.push_back(j);
                }
            }
        }
        if members.len() <= MIN_SLOPE_COMPONENT {
            continue;
        }
        // Seeds: members next to a settled particle with a similar IHV.
        for &i in &members {
            if neighbours(i).into_iter().flatten().any(|j| !movable[j] && close(ihv[i], ihv[j])) {
                height[i] = ihv[i];
                movable[i] = false;
                queue.push_back(i);
            }
        }
        while let Some(i) = queue.pop_front() {
            for j in neighbours(i).into_iter().flatten() {
                if movable[j] && close(ihv[i], ihv[j]) {
                    height[j] = ihv[j];
                    movable[j] = false;
                    queue.push_back(j);
                }
            }
        }
    }
}

/// Runs the cloth simulation over local points `xyz` and returns the settled cloth with the
/// number of steps run and whether it converged; `None` when no point is finite.
pub fn simulate_cloth(xyz: &[[f32; 3]], params: &CsfParams) -> Result<Option<(Cloth, usize, bool)>> {
    let Some(bounds) = finite_bounds(xyz) else {
        return Ok(None);
    };
    let grid = Grid::new(bounds, params.cloth_resolution)?;
    let (cols, rows) = (grid.cols, grid.rows);
    let mut ihv = if params.floor_support > 0 && !params.ihv_nearest {
        supported_floor(&grid, xyz, params.floor_support, params.class_threshold as f32)
    } else {
        rasterize(&grid, xyz, params.ihv_nearest)
    };
    if params.pit_depth > 0.0 {
        despike(&mut ihv, cols, rows, params.pit_depth as f32);
    }
    if !fill_holes(&mut ihv, cols, rows) {
        return Ok(None);
    }
    let top = ihv.par_iter().copied().filter(|v| !v.is_nan()).reduce(|| f32::NEG_INFINITY, f32::max);
    let start = top + START_CLEARANCE;
    let n = cols * rows;
    let mut height = vec![start; n];
    let mut previous = vec![start; n];
    let mut scratch = vec![start; n];
    // A cell nothing can be found for (isolated by empty rows and columns) never collides;
    // the springs carry it.
    let mut movable = vec![true; n];
    // Spring weight of every particle (`relax`): 1 while movable, 2 once settled.
    let mut weight = vec![1f32; n];
    let gravity = (GRAVITY * params.time_step * params.time_step) as f32;
    let convergence = params.convergence as f32;
    let (mut steps, mut converged) = (0, false);
    for _ in 0..params.iterations {
        steps += 1;
        // Verlet step: x' = x + (x - x_old)(1 - damping) - g dt².
        height.par_iter_mut().zip(previous.par_iter_mut()).zip(movable.par_iter()).for_each(|((h, old), &m)| {
            if m {
                let now = *h;
                *h = now + (now - *old) * (1.0 - DAMPING) - gravity;
                *old = now;
            }
        });
        for _ in 0..params.rigidness {
            relax(&height, &mut scratch, &weight, cols, rows);
            std::mem::swap(&mut height, &mut scratch);
        }
        // Largest movement of this step, then collision with the terrain.
        let max_move = height
            .par_iter_mut()
            .zip(previous.par_iter_mut())
            .zip(movable.par_iter_mut())
            .zip(weight.par_iter_mut())
            .zip(ihv.par_iter())
            .map(|((((h, old), m), w), &floor)| {
                if !*m {
                    return 0.0;
                }
                let moved = (*h - *old).abs();
                if *h < floor {
                    *h = floor;
                    *old = floor;
                    *m = false;
                    *w = 2.0;
                }
                moved
            })
            .reduce(|| 0.0, f32::max);
        if max_move > 0.0 && max_move < convergence {
            converged = true;
            break;
        }
        if !movable.par_iter().any(|m| *m) {
            converged = true;
            break;
        }
    }
    if params.slope_smooth {
        slope_postprocess(&mut height, &mut movable, &ihv, cols, rows, params.slope_step as f32);
    }
    Ok(Some((Cloth { cols, rows, origin: grid.origin, resolution: grid.res, height }, steps, converged)))
}

/// Classifies every point of `xyz` into `classes` (ground 2 / unclassified 1) by the CSF.
pub fn classify_ground(xyz: &[[f32; 3]], params: &CsfParams, classes: &mut [u8]) -> Result<CsfStats> {
    debug_assert_eq!(xyz.len(), classes.len());
    let Some((cloth, iterations, converged)) = simulate_cloth(xyz, params)? else {
        classes.par_iter_mut().for_each(|c| *c = class::UNCLASSIFIED);
        return Ok(CsfStats::default());
    };
    let threshold = params.class_threshold as f32;
    let ground_points = xyz
        .par_iter()
        .zip(classes.par_iter_mut())
        .map(|(p, c)| {
            let ground = is_finite3(p) && (p[2] - cloth.z_at(p[0], p[1])).abs() < threshold;
            *c = if ground { class::GROUND } else { class::UNCLASSIFIED };
            ground as usize
        })
        .sum();
    Ok(CsfStats { ground_points, cloth_cells: cloth.cols * cloth.rows, iterations, converged })
}

impl Step for Ground {
    fn info(&self) -> &'static StepInfo {
        &INFO
    }

    fn run(&self, input: StepInput<'_>, options: &Options) -> Result<(PointCloud, StepReport)> {
        let params = CsfParams::from_options(options);
        let mut cloud = input.cloud;
        // A malformed cloud (classification shorter than xyz) must not panic below.
        cloud.classification.resize(cloud.xyz.len(), class::UNCLASSIFIED);
        let stats = classify_ground(&cloud.xyz, &params, &mut cloud.classification)?;
        let report = StepReport {
            points_in: cloud.len(),
            points_out: cloud.len(),
            figures: vec![
                ("ground_points".into(), stats.ground_points as f64),
                ("cloth_cells".into(), stats.cloth_cells as f64),
                ("iterations".into(), stats.iterations as f64),
                ("converged".into(), if stats.converged { 1.0 } else { 0.0 }),
            ],
        };
        Ok((cloud, report))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(xyz: Vec<[f32; 3]>) -> Result<(PointCloud, StepReport)> {
        let n = xyz.len();
        let cloud = PointCloud { xyz, intensity: vec![0; n], classification: vec![0; n], ..Default::default() };
        Ground.run(StepInput { cloud, track: None }, &Options::defaults("ground", OPTIONS))
    }

    #[test]
    fn ordered_keys_preserve_float_order() {
        let values = [-1e30f32, -2.5, -0.0, 0.0, 1e-20, 3.25, 7e12];
        for w in values.windows(2) {
            assert!(ordered_key(w[0]) <= ordered_key(w[1]), "{w:?}");
        }
        for v in values {
            assert_eq!(from_ordered_key(ordered_key(v)), v);
            assert_ne!(ordered_key(v), 0, "0 is the empty-cell sentinel");
        }
    }

    #[test]
    fn degenerate_clouds_do_not_panic() {
        let (out, report) = run(Vec::new()).unwrap();
        assert!(out.is_empty() && report.points_out == 0);
        let (out, _) = run(vec![[1.0, 2.0, 3.0]]).unwrap();
        assert_eq!(out.classification, vec![class::GROUND]);
        let (out, _) = run(vec![[5.0, 5.0, 1.0]; 1000]).unwrap();
        assert!(out.classification.iter().all(|c| *c == class::GROUND));
        // Non-finite points are kept, unclassified, and do not disturb the others.
        let (out, _) =
            run(vec![[0.0, 0.0, 0.0], [f32::NAN, 0.0, 0.0], [1.0, 0.0, f32::INFINITY], [1.0, 1.0, 0.0]]).unwrap();
        assert_eq!(out.classification, vec![class::GROUND, class::UNCLASSIFIED, class::UNCLASSIFIED, class::GROUND]);
        let (out, _) = run(vec![[f32::NAN; 3]; 3]).unwrap();
        assert_eq!(out.classification, vec![class::UNCLASSIFIED; 3]);
    }

    #[test]
    fn an_absurd_extent_is_a_clear_error() {
        let e = run(vec![[0.0, 0.0, 0.0], [1.0e6, 1.0e6, 0.0]]).unwrap_err().to_string();
        assert!(e.contains("cloth_resolution") && e.contains("tiles"), "{e}");
    }

    #[test]
    fn flat_plane_with_a_box_is_split_exactly() {
        // A 20 m plane sampled every 0.1 m, and a 2 m cube standing on it (top only).
        let mut xyz = Vec::new();
        for i in 0..200 {
            for j in 0..200 {
                let (x, y) = (i as f32 * 0.1, j as f32 * 0.1);
                let on_box = (8.0..10.0).contains(&x) && (8.0..10.0).contains(&y);
                xyz.push([x, y, if on_box { 2.0 } else { 0.0 }]);
            }
        }
        let (out, report) = run(xyz.clone()).unwrap();
        for (p, c) in xyz.iter().zip(&out.classification) {
            let expect = if p[2] > 1.0 { class::UNCLASSIFIED } else { class::GROUND };
            assert_eq!(*c, expect, "{p:?}");
        }
        assert_eq!(report.figures[0].1 as usize, 200 * 200 - 20 * 20);
    }
}
