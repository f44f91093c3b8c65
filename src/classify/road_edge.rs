//! Distance to the carriageway's edge (feature `edge_distance`): how far a piece lies from the
//! ground the `kerb` stage left off the road (sidewalks, verges, islands). Text and arrows stand
//! in a lane, so a piece that touches the kerb is a kerb lip or the bright edge of a sidewalk,
//! whatever its shape.
//!
//! The kerb stage's verdict is kept per plan cell ([`off_road_cells`], before its
//! `drop_outside` removes the sidewalk's points), and a chamfer distance transform over the
//! tile ([`EdgeDistance`]) gives every cell its distance to the nearest off-road cell, up to
//! [`REACH`].
use crate::model::PointCloud;
use crate::model::cloud::class;
use rayon::prelude::*;

/// Side of the plan cells (m): the kerb stage's own plan cell (`follow_road`), a few ground
/// points a cell at survey density.
pub const CELL: f32 = 0.25;
/// Farthest distance measured (m); pieces farther from any off-road cell read this.
pub const REACH: f64 = 3.0;
/// Largest raster (cells) a tile's transform may take; a larger tile reads every piece as
/// unknown rather than allocate without bound.
const MAX_CELLS: usize = 40_000_000;

fn cell_of(p: &[f32; 3], anchor: [f32; 2]) -> Option<(u32, u32)> {
    let (x, y) = ((p[0] - anchor[0]) / CELL, (p[1] - anchor[1]) / CELL);
    (x >= 0.0 && y >= 0.0 && x < u32::MAX as f32 && y < u32::MAX as f32).then(|| (x as u32, y as u32))
}

fn key(ix: u32, iy: u32) -> u64 {
    ((iy as u64) << 32) | ix as u64
}

/// The plan cells (keys `iy << 32 | ix` on a [`CELL`] grid anchored at `anchor`, ascending)
/// where the ground the kerb stage kept off the carriageway (class 2) outnumbers its road
/// surface (class 11): the sidewalks, verges and islands beside the road. A cell with both is
/// the kerb line itself; the majority decides it.
pub fn off_road_cells(cloud: &PointCloud, anchor: [f32; 2]) -> Vec<u64> {
    let mut keyed: Vec<(u64, bool)> = cloud
        .xyz
        .par_iter()
        .zip(&cloud.classification)
        .filter_map(|(p, c)| {
            let road = match *c {
                class::ROAD_SURFACE => true,
                class::GROUND => false,
                _ => return None,
            };
            cell_of(p, anchor).map(|(ix, iy)| (key(ix, iy), road))
        })
        .collect();
    keyed.par_sort_unstable();
    let mut out = Vec::new();
    let mut i = 0;
    while i < keyed.len() {
        let k = keyed[i].0;
        let (mut ground, mut road) = (0usize, 0usize);
        while i < keyed.len() && keyed[i].0 == k {
            if keyed[i].1 {
                road += 1;
            } else {
                ground += 1;
            }
            i += 1;
        }
        if ground > road {
            out.push(k);
        }
    }
    out
}

/// Each plan cell's distance to the nearest off-road cell (m, capped at [`REACH`]) over the
/// bounding box of a set of points.
pub struct EdgeDistance {
    anchor: [f32; 2],
    /// Grid origin in cells from `anchor`.
    x0: u32,
    y0: u32,
    nx: usize,
    ny: usize,
    dist: Vec<f32>,
}

impl EdgeDistance {
    /// The transform over the cells of `cloud`'s bounding box grown by [`REACH`], from the
    /// off-road cells of [`off_road_cells`] (same `anchor`). `None` for an empty cloud or a
    /// raster above [`MAX_CELLS`].
    pub fn new(off_road: &[u64], cloud: &PointCloud, anchor: [f32; 2]) -> Option<Self> {
        let (lo, hi) = cloud.bounds()?;
        let reach = (REACH as f32 / CELL).ceil() as i64 + 1;
        let cell = |v: f32, a: f32| ((v - a) / CELL).floor() as i64;
        let (x0, y0) = ((cell(lo[0], anchor[0]) - reach).max(0), (cell(lo[1], anchor[1]) - reach).max(0));
        let (x1, y1) = (cell(hi[0], anchor[0]) + reach, cell(hi[1], anchor[1]) + reach);
        if x1 < x0 || y1 < y0 {
            return None;
        }
        let (nx, ny) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
        if nx.saturating_mul(ny) > MAX_CELLS {
            return None;
        }
        let far = (REACH as f32 / CELL) + 1.0;
        let mut dist = vec![far; nx * ny];
        for k in off_road {
            let (ix, iy) = ((*k & 0xffff_ffff) as i64 - x0, (*k >> 32) as i64 - y0);
            if ix >= 0 && iy >= 0 && (ix as usize) < nx && (iy as usize) < ny {
                dist[iy as usize * nx + ix as usize] = 0.0;
            }
        }
        chamfer(&mut dist, nx, ny);
        for d in &mut dist {
            *d = (*d * CELL).min(REACH as f32);
        }
        Some(EdgeDistance { anchor, x0: x0 as u32, y0: y0 as u32, nx, ny, dist })
    }

    /// Distance (m) of the cell holding `p` to the nearest off-road cell; [`REACH`] outside
    /// the raster.
    pub fn at(&self, p: &[f32; 3]) -> f64 {
        let Some((ix, iy)) = cell_of(p, self.anchor) else { return REACH };
        let (ix, iy) = (ix as i64 - self.x0 as i64, iy as i64 - self.y0 as i64);
        if ix < 0 || iy < 0 || ix as usize >= self.nx || iy as usize >= self.ny {
            return REACH;
        }
        self.dist[iy as usize * self.nx + ix as usize] as f64
    }

    /// The piece's distance: that of its point nearest the edge.
    pub fn of_members(&self, cloud: &PointCloud, members: &[u32]) -> f64 {
        members.iter().map(|&m| self.at(&cloud.xyz[m as usize])).fold(REACH, f64::min)
    }
}

/// The road surface's level on the [`CELL`] grid (feature `lift`): per cell the 25th-percentile
/// height of the ground returns in it (paint lies in the surface, a kerb face above it; the lower
/// quartile is the asphalt's level where a cell holds both).
pub struct RoadLevel {
    anchor: [f32; 2],
    x0: i64,
    y0: i64,
    nx: usize,
    ny: usize,
    low: Vec<f32>,
}

impl RoadLevel {
    /// From the ground and road-surface returns of `cloud` (classes 2 and 11). `None` for a
    /// cloud without them or a raster above [`MAX_CELLS`].
    pub fn new(cloud: &PointCloud, anchor: [f32; 2]) -> Option<Self> {
        // Each ground return's cell (a counting sort by cell: linear, no comparison sort of the
        // tile's million returns).
        let cells: Vec<(u32, u32, f32)> = cloud
            .xyz
            .par_iter()
            .zip(&cloud.classification)
            .filter(|(_, c)| matches!(**c, class::ROAD_SURFACE | class::GROUND))
            .filter_map(|(p, _)| cell_of(p, anchor).map(|(ix, iy)| (ix, iy, p[2])))
            .collect();
        if cells.is_empty() {
            return None;
        }
        let (xmin, xmax, ymin, ymax) = cells
            .par_iter()
            .fold(|| (u32::MAX, 0, u32::MAX, 0), |(a, b, c, d), &(x, y, _)| (a.min(x), b.max(x), c.min(y), d.max(y)))
            .reduce(|| (u32::MAX, 0, u32::MAX, 0), |l, r| (l.0.min(r.0), l.1.max(r.1), l.2.min(r.2), l.3.max(r.3)));
        let (nx, ny) = ((xmax - xmin + 1) as usize, (ymax - ymin + 1) as usize);
        if nx.saturating_mul(ny) > MAX_CELLS {
            return None;
        }
        let index = |x: u32, y: u32| (y - ymin) as usize * nx + (x - xmin) as usize;
        let mut start = vec![0u32; nx * ny + 1];
        for &(x, y, _) in &cells {
            start[index(x, y) + 1] += 1;
        }
        for k in 1..start.len() {
            start[k] += start[k - 1];
        }
        let mut fill = start.clone();
        let mut heights = vec![0f32; cells.len()];
        for &(x, y, z) in &cells {
            let k = index(x, y);
            heights[fill[k] as usize] = z;
            fill[k] += 1;
        }
        drop((cells, fill));
        // Each cell's lower-quartile height (the value of that rank, whatever the input order).
        let mut slices: Vec<&mut [f32]> = Vec::with_capacity(nx * ny);
        let mut rest = heights.as_mut_slice();
        for k in 0..nx * ny {
            let (cell, tail) = rest.split_at_mut((start[k + 1] - start[k]) as usize);
            slices.push(cell);
            rest = tail;
        }
        let low: Vec<f32> = slices
            .into_par_iter()
            .map(|cell| {
                if cell.is_empty() {
                    return f32::NAN;
                }
                let q = (cell.len() - 1) / 4;
                *cell.select_nth_unstable_by(q, f32::total_cmp).1
            })
            .collect();
        Some(RoadLevel { anchor, x0: xmin as i64, y0: ymin as i64, nx, ny, low })
    }

    /// The road's level beside `p`: the lowest cell level among the 3 x 3 cells around it.
    fn level_at(&self, p: &[f32; 3]) -> Option<f32> {
        let (ix, iy) = cell_of(p, self.anchor)?;
        let (cx, cy) = (ix as i64 - self.x0, iy as i64 - self.y0);
        let mut best: Option<f32> = None;
        for dy in -1..=1 {
            for dx in -1..=1 {
                let (x, y) = (cx + dx, cy + dy);
                if x < 0 || y < 0 || x as usize >= self.nx || y as usize >= self.ny {
                    continue;
                }
                let v = self.low[y as usize * self.nx + x as usize];
                if !v.is_nan() {
                    best = Some(best.map_or(v, |b| b.min(v)));
                }
            }
        }
        best
    }

    /// Median height of the members above the road's level beside each (m); NaN when none has
    /// road around it.
    pub fn lift(&self, cloud: &PointCloud, members: &[u32]) -> f64 {
        let mut h: Vec<f32> = members
            .iter()
            .filter_map(|&m| {
                let p = &cloud.xyz[m as usize];
                self.level_at(p).map(|l| p[2] - l)
            })
            .collect();
        if h.is_empty() {
            return f64::NAN;
        }
        let mid = h.len() / 2;
        let (_, v, _) = h.select_nth_unstable_by(mid, f32::total_cmp);
        *v as f64
    }
}

/// Two-pass 8-neighbour chamfer transform in cell units (weights 1 and √2: within 8 % of the
/// Euclidean distance), in place over a row-major `nx` x `ny` raster whose sources are 0.
fn chamfer(d: &mut [f32], nx: usize, ny: usize) {
    const A: f32 = 1.0;
    const B: f32 = std::f32::consts::SQRT_2;
    for y in 0..ny {
        for x in 0..nx {
            let mut v = d[y * nx + x];
            if x > 0 {
                v = v.min(d[y * nx + x - 1] + A);
            }
            if y > 0 {
                let up = (y - 1) * nx;
                v = v.min(d[up + x] + A);
                if x > 0 {
                    v = v.min(d[up + x - 1] + B);
                }
                if x + 1 < nx {
                    v = v.min(d[up + x + 1] + B);
                }
            }
            d[y * nx + x] = v;
        }
    }
    for y in (0..ny).rev() {
        for x in (0..nx).rev() {
            let mut v = d[y * nx + x];
            if x + 1 < nx {
                v = v.min(d[y * nx + x + 1] + A);
            }
            if y + 1 < ny {
                let down = (y + 1) * nx;
                v = v.min(d[down + x] + A);
                if x + 1 < nx {
                    v = v.min(d[down + x + 1] + B);
                }
                if x > 0 {
                    v = v.min(d[down + x - 1] + B);
                }
            }
            d[y * nx + x] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_grows_away_from_the_sidewalk_and_a_mixed_cell_follows_its_majority() {
        // Road (class 11) for x in [0, 6) m, sidewalk (class 2) for x in [6, 8) m, points every 5 cm.
        let mut c = PointCloud::with_origin([0.0; 3]);
        for i in 0..160 {
            for j in 0..40 {
                let (x, y) = (i as f32 * 0.05, j as f32 * 0.05);
                c.push_world([x as f64, y as f64, 0.0], 100, None, if x < 6.0 { 11 } else { 2 });
            }
        }
        let cells = off_road_cells(&c, [0.0, 0.0]);
        assert!(!cells.is_empty());
        let e = EdgeDistance::new(&cells, &c, [0.0, 0.0]).expect("raster");
        assert_eq!(e.at(&[6.5, 1.0, 0.0]), 0.0, "on the sidewalk");
        assert!((e.at(&[5.9, 1.0, 0.0]) - 0.25).abs() < 1e-6, "the road cell beside the kerb");
        assert!((e.at(&[4.1, 1.0, 0.0]) - 2.0).abs() < 0.01, "eight cells in: {}", e.at(&[4.1, 1.0, 0.0]));
        assert_eq!(e.at(&[0.1, 1.0, 0.0]), REACH, "beyond the reach");
        // A cloud with no sidewalk: every cell reads the reach.
        let road: Vec<bool> = c.classification.iter().map(|k| *k == 11).collect();
        let only_road = c.filtered(&road);
        let e = EdgeDistance::new(&off_road_cells(&only_road, [0.0, 0.0]), &only_road, [0.0, 0.0]).expect("raster");
        assert_eq!(e.at(&[5.9, 1.0, 0.0]), REACH);
    }

    #[test]
    fn lift_is_zero_on_the_surface_and_centimetres_on_a_kerb_face() {
        // Road at z = 0 with a 2 % crossfall for x in [0, 6) m, a 12 cm kerb face at x = 6.0-6.05 m.
        let mut c = PointCloud::with_origin([0.0; 3]);
        for i in 0..120 {
            for j in 0..40 {
                let (x, y) = (i as f64 * 0.05, j as f64 * 0.05);
                c.push_world([x, y, 0.02 * x], 100, None, 11);
            }
        }
        let first_face = c.len() as u32;
        for j in 0..40 {
            for k in 1..=6 {
                c.push_world([6.02, j as f64 * 0.05, 0.12 + 0.02 * k as f64], 100, None, 11);
            }
        }
        let level = RoadLevel::new(&c, [0.0, 0.0]).expect("level");
        let paint: Vec<u32> = (0..c.len() as u32).filter(|&i| (c.xyz[i as usize][0] - 3.0).abs() < 0.06).collect();
        let lift = level.lift(&c, &paint);
        assert!(lift.abs() < 0.01, "paint on a 2 % crossfall: {lift}");
        let face: Vec<u32> = (first_face..c.len() as u32).collect();
        let lift = level.lift(&c, &face);
        // Face returns 2-12 cm above the asphalt at its foot: the median, 8 cm.
        assert!((0.06..0.10).contains(&lift), "kerb face: {lift}");
    }
}
