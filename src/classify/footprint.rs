//! Footprint contrast (feature `footprint_z`): is the road under a piece brighter than the road
//! around it, counting every return there and not only those the intensity split kept?
//!
//! Paint, even worn paint, raises the intensity of the whole patch it covers: its returns are
//! brighter on average than the asphalt beside it, by far more than chance over the tens of
//! returns a glyph or an arrow holds. A clump of asphalt returns that merely fell above the
//! paint threshold (the asphalt's own bright tail) does not: the returns of the same patch that
//! fell below it pull its mean back to the asphalt's. So per piece: the mean log-intensity of
//! all road-surface returns in the plan cells its points occupy, against the mean of the ring
//! of cells around them, as a z-score over the ring's spread.
use crate::model::PointCloud;
use crate::model::cloud::class;
use rayon::prelude::*;

/// Side of the plan cells (m): the kerb stage's cell, a few returns each at survey density.
pub const CELL: f32 = 0.25;
/// The ring: cells within this many cells (Chebyshev) of the footprint's, outside it (0.5 m:
/// asphalt of the same lane, short of most neighbouring markings).
const RING: i64 = 2;
/// Fewest returns on each side for a z-score (below: unknown).
const MIN_RETURNS: u32 = 8;
/// Largest raster (cells) a tile may take; a larger tile reads every piece as unknown.
const MAX_CELLS: usize = 40_000_000;

/// Per plan cell: count, sum and sum of squares of the log-intensity of the road-surface returns.
pub struct SurfaceBrightness {
    anchor: [f32; 2],
    x0: i64,
    y0: i64,
    nx: usize,
    ny: usize,
    count: Vec<u32>,
    sum: Vec<f64>,
    sum_sq: Vec<f64>,
}

fn cell_of(p: &[f32; 3], anchor: [f32; 2]) -> Option<(i64, i64)> {
    let (x, y) = ((p[0] - anchor[0]) / CELL, (p[1] - anchor[1]) / CELL);
    (x.is_finite() && y.is_finite()).then(|| (x.floor() as i64, y.floor() as i64))
}

impl SurfaceBrightness {
    /// From the road-surface returns (class 11, paint included) of `cloud` that carry an
    /// intensity. `None` for a cloud without them or a raster above [`MAX_CELLS`].
    pub fn new(cloud: &PointCloud, anchor: [f32; 2]) -> Option<Self> {
        let cells: Vec<(i64, i64, f64)> = cloud
            .xyz
            .par_iter()
            .zip(&cloud.classification)
            .zip(&cloud.intensity)
            .filter(|((_, c), i)| **c == class::ROAD_SURFACE && **i > 0)
            .filter_map(|((p, _), i)| cell_of(p, anchor).map(|(x, y)| (x, y, (*i as f64).ln())))
            .collect();
        if cells.is_empty() {
            return None;
        }
        let (xmin, xmax, ymin, ymax) =
            cells.iter().fold((i64::MAX, i64::MIN, i64::MAX, i64::MIN), |(a, b, c, d), &(x, y, _)| {
                (a.min(x), b.max(x), c.min(y), d.max(y))
            });
        let (nx, ny) = ((xmax - xmin + 1) as usize, (ymax - ymin + 1) as usize);
        if nx.saturating_mul(ny) > MAX_CELLS {
            return None;
        }
        let mut count = vec![0u32; nx * ny];
        let mut sum = vec![0f64; nx * ny];
        let mut sum_sq = vec![0f64; nx * ny];
        // In input order: the sums are the same on every run (no parallel reduction order).
        for &(x, y, v) in &cells {
            let k = (y - ymin) as usize * nx + (x - xmin) as usize;
            count[k] += 1;
            sum[k] += v;
            sum_sq[k] += v * v;
        }
        Some(SurfaceBrightness { anchor, x0: xmin, y0: ymin, nx, ny, count, sum, sum_sq })
    }

    fn index(&self, x: i64, y: i64) -> Option<usize> {
        let (cx, cy) = (x - self.x0, y - self.y0);
        (cx >= 0 && cy >= 0 && (cx as usize) < self.nx && (cy as usize) < self.ny)
            .then(|| cy as usize * self.nx + cx as usize)
    }

    /// The z-score of the footprint's mean log-intensity over the ring's: (mean_in - mean_ring)
    /// / (sd_ring / sqrt(n_in)). NaN when either side holds fewer than [`MIN_RETURNS`] returns
    /// or the ring's spread is zero.
    pub fn z_of_members(&self, cloud: &PointCloud, members: &[u32]) -> f64 {
        let mut foot: Vec<(i64, i64)> =
            members.iter().filter_map(|&m| cell_of(&cloud.xyz[m as usize], self.anchor)).collect();
        foot.sort_unstable();
        foot.dedup();
        let mut ring: Vec<(i64, i64)> = Vec::with_capacity(foot.len() * 8);
        for &(x, y) in &foot {
            for dy in -RING..=RING {
                for dx in -RING..=RING {
                    ring.push((x + dx, y + dy));
                }
            }
        }
        ring.sort_unstable();
        ring.dedup();
        let (mut n_in, mut s_in) = (0u32, 0f64);
        let (mut n_out, mut s_out, mut q_out) = (0u32, 0f64, 0f64);
        for &(x, y) in &ring {
            let Some(k) = self.index(x, y) else { continue };
            if foot.binary_search(&(x, y)).is_ok() {
                n_in += self.count[k];
                s_in += self.sum[k];
            } else {
                n_out += self.count[k];
                s_out += self.sum[k];
                q_out += self.sum_sq[k];
            }
        }
        if n_in < MIN_RETURNS || n_out < MIN_RETURNS {
            return f64::NAN;
        }
        let mean_out = s_out / n_out as f64;
        let var_out = (q_out / n_out as f64 - mean_out * mean_out).max(0.0);
        if var_out <= 0.0 {
            return f64::NAN;
        }
        (s_in / n_in as f64 - mean_out) / (var_out / n_in as f64).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4 m x 4 m patch of road returns every 5 cm; those inside `paint` (x and y ranges) are
    /// brighter by `gain`; intensities vary by a deterministic pseudo-random factor.
    fn patch(paint: ([f32; 2], [f32; 2]), gain: f32) -> PointCloud {
        let mut c = PointCloud::with_origin([0.0; 3]);
        let mut s: u64 = 7;
        for iy in 0..80 {
            for ix in 0..80 {
                let (x, y) = (ix as f32 * 0.05, iy as f32 * 0.05);
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let noise = 0.7 + 0.6 * ((s >> 33) as f32 / (1u64 << 31) as f32);
                let inside = (paint.0[0]..paint.0[1]).contains(&x) && (paint.1[0]..paint.1[1]).contains(&y);
                let i = 3000.0 * noise * if inside { gain } else { 1.0 };
                c.push_world([x as f64, y as f64, 0.0], i as u16, None, class::ROAD_SURFACE);
            }
        }
        c
    }

    fn members_above(c: &PointCloud, threshold: u16, x: [f32; 2], y: [f32; 2]) -> Vec<u32> {
        (0..c.len() as u32)
            .filter(|&i| {
                let p = c.xyz[i as usize];
                c.intensity[i as usize] > threshold && (x[0]..x[1]).contains(&p[0]) && (y[0]..y[1]).contains(&p[1])
            })
            .collect()
    }

    #[test]
    fn worn_paint_stands_out_and_the_asphalts_bright_tail_does_not() {
        let area = ([1.5f32, 2.5], [1.5f32, 2.0]);
        // Worn paint: 1.4 x the asphalt; its returns above 3,600 are the piece.
        let worn = patch(area, 1.4);
        let b = SurfaceBrightness::new(&worn, [0.0, 0.0]).unwrap();
        let z = b.z_of_members(&worn, &members_above(&worn, 3600, area.0, area.1));
        assert!(z > 5.0, "worn paint z {z}");
        // The same selection on bare asphalt: the bright tail of the same patch.
        let bare = patch(area, 1.0);
        let b = SurfaceBrightness::new(&bare, [0.0, 0.0]).unwrap();
        let m = members_above(&bare, 3600, area.0, area.1);
        assert!(m.len() > 20);
        let z = b.z_of_members(&bare, &m);
        assert!(z.abs() < 2.0, "asphalt z {z}");
    }
}
