//! A uniform plan-view (x, y) grid over a cloud's points: counting-sorted, so building is O(n)
//! and a cell's points are one contiguous slice. Road surfaces are nearly planar, where a 2-D
//! bucket beats a 3-D kd-tree by a wide margin (dependency-notes §7); queries still use 3-D
//! distances, and 2-D ring distance is a valid lower bound for them, so k-NN stays exact.

/// Cells are capped so a large extent never allocates absurdly; the cell grows instead.
const MAX_CELLS: f64 = 24.0e6;

pub struct Grid2 {
    cell: f32,
    min: [f32; 2],
    dims: [usize; 2],
    /// `starts[c]..starts[c + 1]` indexes `order` for cell `c`.
    starts: Vec<u32>,
    /// Point indices, grouped by cell.
    order: Vec<u32>,
}

impl Grid2 {
    /// Builds a grid with (at least) the requested cell edge over `xyz`.
    pub fn new(xyz: &[[f32; 3]], cell: f32) -> Self {
        let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
        for p in xyz {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if xyz.is_empty() {
            lo = [0.0; 2];
            hi = [0.0; 2];
        }
        let extent = [(hi[0] - lo[0]) as f64, (hi[1] - lo[1]) as f64];
        let mut cell = cell.max(1e-3) as f64;
        let need = (extent[0] / cell + 1.0) * (extent[1] / cell + 1.0);
        if need > MAX_CELLS {
            cell *= (need / MAX_CELLS).sqrt();
        }
        let cell = cell as f32;
        let dims = [(extent[0] / cell as f64) as usize + 1, (extent[1] / cell as f64) as usize + 1];
        let ncell = dims[0] * dims[1];
        let cell_of: Vec<u32> = xyz
            .iter()
            .map(|p| {
                let cx = (((p[0] - lo[0]) / cell) as usize).min(dims[0] - 1);
                let cy = (((p[1] - lo[1]) / cell) as usize).min(dims[1] - 1);
                (cy * dims[0] + cx) as u32
            })
            .collect();
        let mut starts = vec![0u32; ncell + 1];
        for &c in &cell_of {
            starts[c as usize + 1] += 1;
        }
        for c in 0..ncell {
            starts[c + 1] += starts[c];
        }
        let mut fill = starts.clone();
        let mut order = vec![0u32; xyz.len()];
        for (i, &c) in cell_of.iter().enumerate() {
            order[fill[c as usize] as usize] = i as u32;
            fill[c as usize] += 1;
        }
        Grid2 { cell, min: lo, dims, starts, order }
    }

    pub fn cell_size(&self) -> f32 {
        self.cell
    }

    fn cell_coord(&self, v: f32, k: usize) -> i64 {
        ((v - self.min[k]) / self.cell).floor() as i64
    }

    #[inline]
    fn cell_points(&self, cx: i64, cy: i64) -> &[u32] {
        if cx < 0 || cy < 0 || cx as usize >= self.dims[0] || cy as usize >= self.dims[1] {
            return &[];
        }
        let c = cy as usize * self.dims[0] + cx as usize;
        &self.order[self.starts[c] as usize..self.starts[c + 1] as usize]
    }

    /// Calls `visit(index, squared_distance)` for every point within `r` (3-D) of `p`.
    pub fn for_each_within(&self, xyz: &[[f32; 3]], p: [f32; 3], r: f32, mut visit: impl FnMut(u32, f32)) {
        let r2 = r * r;
        let (x0, x1) = (self.cell_coord(p[0] - r, 0), self.cell_coord(p[0] + r, 0));
        let (y0, y1) = (self.cell_coord(p[1] - r, 1), self.cell_coord(p[1] + r, 1));
        for cy in y0..=y1 {
            for cx in x0..=x1 {
                for &j in self.cell_points(cx, cy) {
                    let q = xyz[j as usize];
                    let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2);
                    if d2 <= r2 {
                        visit(j, d2);
                    }
                }
            }
        }
    }

    /// Exact k nearest neighbours (3-D) of point `i`, excluding itself, into `out` as
    /// `(squared distance, index)` sorted ascending. Searches rings of cells outward until the
    /// k-th distance is below the ring's lower bound (or `max_r` is reached).
    pub fn knn(&self, xyz: &[[f32; 3]], i: usize, k: usize, max_r: f32, out: &mut Vec<(f32, u32)>) {
        out.clear();
        let p = xyz[i];
        let (cx, cy) = (self.cell_coord(p[0], 0), self.cell_coord(p[1], 1));
        let max_ring = ((max_r / self.cell).ceil() as i64).max(1);
        let consider = |j: u32, out: &mut Vec<(f32, u32)>| {
            if j as usize == i {
                return;
            }
            let q = xyz[j as usize];
            let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2);
            if out.len() < k {
                let pos = out.partition_point(|e| (e.0, e.1) < (d2, j));
                out.insert(pos, (d2, j));
            } else if (d2, j) < (out[k - 1].0, out[k - 1].1) {
                out.pop();
                let pos = out.partition_point(|e| (e.0, e.1) < (d2, j));
                out.insert(pos, (d2, j));
            }
        };
        for ring in 0..=max_ring {
            if ring == 0 {
                for &j in self.cell_points(cx, cy) {
                    consider(j, out);
                }
            } else {
                for dx in -ring..=ring {
                    for &j in self.cell_points(cx + dx, cy - ring) {
                        consider(j, out);
                    }
                    for &j in self.cell_points(cx + dx, cy + ring) {
                        consider(j, out);
                    }
                }
                for dy in (-ring + 1)..ring {
                    for &j in self.cell_points(cx - ring, cy + dy) {
                        consider(j, out);
                    }
                    for &j in self.cell_points(cx + ring, cy + dy) {
                        consider(j, out);
                    }
                }
            }
            // Every unvisited point is at least `ring * cell` away in plan (minus the offset
            // of p inside its cell), hence at least that far in 3-D.
            if out.len() == k {
                let inner = [
                    p[0] - (self.min[0] + cx as f32 * self.cell),
                    (self.min[0] + (cx + 1) as f32 * self.cell) - p[0],
                    p[1] - (self.min[1] + cy as f32 * self.cell),
                    (self.min[1] + (cy + 1) as f32 * self.cell) - p[1],
                ];
                let margin = inner.iter().fold(f32::MAX, |a, b| a.min(*b)).max(0.0);
                let bound = ring as f32 * self.cell + margin;
                if out[k - 1].0 <= bound * bound {
                    return;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f32 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 40) as f32) / (1u64 << 24) as f32
    }

    #[test]
    fn knn_matches_brute_force() {
        let mut s = 7u64;
        let pts: Vec<[f32; 3]> =
            (0..2000).map(|_| [lcg(&mut s) * 20.0, lcg(&mut s) * 5.0, lcg(&mut s) * 0.2]).collect();
        let g = Grid2::new(&pts, 0.3);
        let mut out = Vec::new();
        for i in (0..pts.len()).step_by(97) {
            g.knn(&pts, i, 8, 100.0, &mut out);
            let mut brute: Vec<(f32, u32)> = (0..pts.len())
                .filter(|j| *j != i)
                .map(|j| {
                    let (p, q) = (pts[i], pts[j]);
                    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2), j as u32)
                })
                .collect();
            brute.sort_by(|a, b| a.partial_cmp(b).unwrap());
            assert_eq!(out, brute[..8].to_vec(), "point {i}");
        }
        let mut n = 0;
        g.for_each_within(&pts, pts[0], 0.5, |_, _| n += 1);
        let brute = pts
            .iter()
            .filter(|q| (q[0] - pts[0][0]).powi(2) + (q[1] - pts[0][1]).powi(2) + (q[2] - pts[0][2]).powi(2) <= 0.25)
            .count();
        assert_eq!(n, brute);
    }
}
