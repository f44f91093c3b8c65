//! A uniform plan-view (x, y) grid over a cloud's points: counting-sorted, so building is O(n)
//! and a cell's points are one contiguous slice. Road surfaces are nearly planar, where a 2-D
//! bucket beats a 3-D kd-tree by a wide margin (dependency-notes §7); queries still use 3-D
//! distances, and 2-D ring distance is a valid lower bound for them, so k-NN stays exact.

/// The cell count of the bounding box is capped: past it the cell grows. (Storage no longer
/// follows the bounding box, see `rows`; the cap stays because it fixes the cell edge, and with
/// it which neighbours `knn`'s rings reach within `max_r`.)
const MAX_CELLS: f64 = 24.0e6;

pub struct Grid2 {
    cell: f32,
    min: [f32; 2],
    dims: [usize; 2],
    /// Per row `cy`: the occupied column range `first..=last` and where its cells start in
    /// `starts`. Only the span of each row between its first and last occupied cell is stored,
    /// so a sparse or diagonal cloud (a road across its bounding box) costs memory and build
    /// time in proportion to its points, not to its box.
    rows: Vec<Row>,
    /// `starts[c]..starts[c + 1]` indexes `order` for stored cell `c` (row by row).
    starts: Vec<u32>,
    /// Point indices, grouped by cell (rows in order, columns in order within a row), in
    /// ascending index within a cell.
    order: Vec<u32>,
}

/// One row's stored span: columns `first..first + len`, cells `base..base + len` of `starts`.
#[derive(Clone, Copy, Default)]
struct Row {
    first: u32,
    len: u32,
    base: u32,
}

impl Grid2 {
    /// Builds a grid with (at least) the requested cell edge over `xyz`.
    pub fn new(xyz: &[[f32; 3]], cell: f32) -> Self {
        use rayon::prelude::*;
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
        let cell_xy: Vec<(u32, u32)> = xyz
            .par_iter()
            .map(|p| {
                let cx = (((p[0] - lo[0]) / cell) as usize).min(dims[0] - 1);
                let cy = (((p[1] - lo[1]) / cell) as usize).min(dims[1] - 1);
                (cx as u32, cy as u32)
            })
            .collect();
        // Occupied column range per row, then the rows' spans laid end to end.
        let mut span = vec![(u32::MAX, 0u32); dims[1]];
        for &(cx, cy) in &cell_xy {
            let s = &mut span[cy as usize];
            *s = (s.0.min(cx), s.1.max(cx));
        }
        let mut rows = vec![Row::default(); dims[1]];
        let mut n_stored = 0u64;
        for (row, &(first, last)) in rows.iter_mut().zip(&span) {
            if first <= last {
                *row = Row { first, len: last - first + 1, base: n_stored as u32 };
                n_stored += (last - first + 1) as u64;
            }
        }
        let n_stored = n_stored as usize; // at most the capped box, so it fits u32
        let cell_of: Vec<u32> = cell_xy
            .par_iter()
            .map(|&(cx, cy)| {
                let r = rows[cy as usize];
                r.base + (cx - r.first)
            })
            .collect();
        drop(cell_xy);
        let mut starts = vec![0u32; n_stored + 1];
        for &c in &cell_of {
            starts[c as usize + 1] += 1;
        }
        for c in 0..n_stored {
            starts[c + 1] += starts[c];
        }
        let mut fill = starts.clone();
        let mut order = vec![0u32; xyz.len()];
        for (i, &c) in cell_of.iter().enumerate() {
            order[fill[c as usize] as usize] = i as u32;
            fill[c as usize] += 1;
        }
        Grid2 { cell, min: lo, dims, rows, starts, order }
    }

    pub fn cell_size(&self) -> f32 {
        self.cell
    }

    fn cell_coord(&self, v: f32, k: usize) -> i64 {
        ((v - self.min[k]) / self.cell).floor() as i64
    }

    #[inline]
    fn cell_points(&self, cx: i64, cy: i64) -> &[u32] {
        if cy < 0 || cy as usize >= self.dims[1] {
            return &[];
        }
        let r = self.rows[cy as usize];
        let col = cx - r.first as i64;
        if col < 0 || col >= r.len as i64 {
            return &[];
        }
        let c = (r.base + col as u32) as usize;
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

    /// `f(i, neighbours)` for every point `i`, with its exact k nearest neighbours as `knn`
    /// gives them (same set, same order), returned in point order; in parallel.
    ///
    /// Why not `knn` per point: points of one cell share their 3 x 3 block of cells, so the
    /// block is gathered once into contiguous columns and every query of the cell scans it
    /// linearly instead of walking rings through the index. The rings' stopping rule is
    /// replayed on the block (own cell first, then the 3 x 3), so the neighbours are exactly
    /// `knn`'s; the rare query the block does not settle falls back to `knn`.
    pub fn map_knn<T: Send + Copy + Default>(
        &self,
        xyz: &[[f32; 3]],
        k: usize,
        max_r: f32,
        f: impl Fn(usize, &[(f32, u32)]) -> T + Sync,
    ) -> Vec<T> {
        use rayon::prelude::*;
        #[derive(Default)]
        struct Scratch {
            xs: Vec<f32>,
            ys: Vec<f32>,
            zs: Vec<f32>,
            ids: Vec<u32>,
            d2: Vec<f32>,
            keys: Vec<u64>,
            best: Vec<(f32, u32)>,
        }
        // One row of cells per task: rows are long along a road, and enough for both cores.
        let per_row: Vec<Vec<(u32, T)>> = (0..self.dims[1])
            .into_par_iter()
            .map_init(Scratch::default, |s, cy| {
                let mut out = Vec::new();
                let row = self.rows[cy];
                for cx in row.first as usize..(row.first + row.len) as usize {
                    let own = self.cell_points(cx as i64, cy as i64);
                    if own.is_empty() {
                        continue;
                    }
                    s.xs.clear();
                    s.ys.clear();
                    s.zs.clear();
                    s.ids.clear();
                    // Own cell first: its prefix answers the ring-0 test.
                    let mut push = |cell: &[u32]| {
                        for &j in cell {
                            let q = xyz[j as usize];
                            s.xs.push(q[0]);
                            s.ys.push(q[1]);
                            s.zs.push(q[2]);
                            s.ids.push(j);
                        }
                    };
                    push(own);
                    let n_own = own.len();
                    for dy in -1..=1 {
                        for dx in -1..=1 {
                            if dx != 0 || dy != 0 {
                                push(self.cell_points(cx as i64 + dx, cy as i64 + dy));
                            }
                        }
                    }
                    s.keys.clear();
                    s.keys.resize(k, NO_KEY);
                    // The last answered query of the cell and its k-th distance: by the triangle
                    // inequality the next query has k points within that distance plus the
                    // distance between the two (the last one's neighbours and itself, minus the
                    // new query), a bound that keeps most far candidates out of the k-best
                    // lists. Only a speed-up: a list it leaves short is searched again.
                    let mut last: Option<([f32; 3], f32)> = None;
                    for &i in own {
                        let p = xyz[i as usize];
                        let limit = last.map_or(f32::INFINITY, |(q, kth)| {
                            let apart = ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2)).sqrt();
                            ((kth.sqrt() + apart) * (1.0 + 1e-5)).powi(2)
                        });
                        let mut answer = |best: &Vec<(f32, u32)>| {
                            last = (best.len() == k).then(|| (p, best[k - 1].0));
                            out.push((i, f(i as usize, best)));
                        };
                        // A point stored in a clamped edge cell is not where `knn` would look.
                        if (self.cell_coord(p[0], 0), self.cell_coord(p[1], 1)) != (cx as i64, cy as i64) {
                            self.knn(xyz, i as usize, k, max_r, &mut s.best);
                            answer(&s.best);
                            continue;
                        }
                        s.d2.clear();
                        s.d2.extend(
                            s.xs.iter()
                                .zip(&s.ys)
                                .zip(&s.zs)
                                .map(|((x, y), z)| (x - p[0]).powi(2) + (y - p[1]).powi(2) + (z - p[2]).powi(2)),
                        );
                        let margin = self.margin(p, cx as i64, cy as i64);
                        // (An unfilled slot's key reads as an infinite distance: never settled.)
                        let settled = |keys: &[u64], ring: f32| {
                            let bound = ring * self.cell + margin;
                            f32::from_bits((keys[k - 1] >> 32) as u32) <= bound * bound
                        };
                        // Ring 0 (the own cell), then the rest of the 3 x 3 block (ring 1); once
                        // more without the limit if it left the list short.
                        let mut limit = limit;
                        let settled_here = loop {
                            s.keys.fill(NO_KEY);
                            k_best(&s.d2[..n_own], &s.ids[..n_own], i, limit, &mut s.keys);
                            if settled(&s.keys, 0.0) {
                                break true;
                            }
                            k_best(&s.d2[n_own..], &s.ids[n_own..], i, limit, &mut s.keys);
                            if s.keys[k - 1] != NO_KEY || limit == f32::INFINITY {
                                break settled(&s.keys, 1.0);
                            }
                            limit = f32::INFINITY;
                        };
                        if settled_here {
                            s.best.clear();
                            s.best.extend(s.keys.iter().map(|c| (f32::from_bits((c >> 32) as u32), *c as u32)));
                        } else {
                            self.knn(xyz, i as usize, k, max_r, &mut s.best);
                        }
                        answer(&s.best);
                    }
                }
                out
            })
            .collect();
        let mut result = vec![T::default(); xyz.len()];
        for (i, v) in per_row.into_iter().flatten() {
            result[i as usize] = v;
        }
        result
    }

    /// Plan distance from `p` to the nearest edge of its cell `(cx, cy)` (0 when outside):
    /// what a ring's lower bound adds to `ring * cell`.
    #[inline]
    fn margin(&self, p: [f32; 3], cx: i64, cy: i64) -> f32 {
        let inner = [
            p[0] - (self.min[0] + cx as f32 * self.cell),
            (self.min[0] + (cx + 1) as f32 * self.cell) - p[0],
            p[1] - (self.min[1] + cy as f32 * self.cell),
            (self.min[1] + (cy + 1) as f32 * self.cell) - p[1],
        ];
        // Points are binned by division, edges here come from multiplication: the two round
        // differently by a few ulps of the coordinates, so the margin is taken that much short
        // (a neighbour just across the edge would otherwise count as farther than it is).
        let slack = 8.0 * f32::EPSILON * (1.0 + p[0].abs().max(p[1].abs()) + self.min[0].abs().max(self.min[1].abs()));
        (inner.iter().fold(f32::MAX, |a, b| a.min(*b)) - slack).max(0.0)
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
                let margin = self.margin(p, cx, cy);
                let bound = ring as f32 * self.cell + margin;
                if out[k - 1].0 <= bound * bound {
                    return;
                }
            }
        }
    }
}

/// A candidate as one integer that orders like `(d2, index)`: for the non-negative, non-NaN
/// squared distances met here an `f32`'s bits order like its value, so one `u64` compare
/// replaces a tuple compare of a float and an integer.
#[inline]
fn key(d2: f32, j: u32) -> u64 {
    ((d2.to_bits() as u64) << 32) | j as u64
}

/// The key of an unfilled slot of a k-best list: an infinite distance (so it is never
/// "settled" and every real candidate enters before it) and the largest index.
const NO_KEY: u64 = ((f32::INFINITY.to_bits() as u64) << 32) | u32::MAX as u64;

/// Merges candidates `(d2[m], ids[m])` (`self_id` excluded) into `best`, the `k` (its length)
/// smallest keys so far in ascending order, unfilled slots [`NO_KEY`]. Most candidates are
/// rejected by one compare with the k-th. Candidates farther than `limit` (squared) are left
/// out: once `best` is full, it holds the k smallest all the same if `limit` was at least
/// their k-th distance; a list left unfilled means it was not (the caller searches again).
#[inline]
fn k_best(d2: &[f32], ids: &[u32], self_id: u32, limit: f32, best: &mut [u64]) {
    // Per block of 8 candidates, one vector compare with the k-th distance gives the mask of
    // those that may enter (usually none, or one or two); only they go through the keys, so
    // the branches taken follow the few entries, not every candidate.
    const BLOCK: usize = 8;
    let k = best.len();
    let tail = d2.len() / BLOCK * BLOCK;
    for (b, d) in d2.chunks_exact(BLOCK).enumerate() {
        let worst = f32::from_bits((best[k - 1] >> 32) as u32).min(limit);
        // The common case, no entry, is one vector compare and one branch.
        if d.iter().fold(true, |far, d| far & (*d > worst)) {
            continue;
        }
        let mask = d.iter().enumerate().fold(0u32, |m, (l, d)| m | (u32::from(*d <= worst) << l));
        enter(mask, &d2[b * BLOCK..], &ids[b * BLOCK..], self_id, best);
    }
    if tail < d2.len() {
        let worst = f32::from_bits((best[k - 1] >> 32) as u32).min(limit);
        let mask = d2[tail..].iter().enumerate().fold(0u32, |m, (l, d)| m | (u32::from(*d <= worst) << l));
        enter(mask, &d2[tail..], &ids[tail..], self_id, best);
    }
}

/// The candidates of `mask` (bit `l`: `d2[l]`, `ids[l]`) that beat the k-th key enter `best`.
#[inline]
fn enter(mut mask: u32, d2: &[f32], ids: &[u32], self_id: u32, best: &mut [u64]) {
    while mask != 0 {
        let l = mask.trailing_zeros() as usize;
        mask &= mask - 1;
        let c = key(d2[l], ids[l]);
        if c < best[best.len() - 1] && ids[l] != self_id {
            // The default k gets a fixed-length list the compiler unrolls.
            match <&mut [u64; 8]>::try_from(&mut *best) {
                Ok(eight) => insert_sorted(eight, c),
                Err(_) => insert_sorted(best, c),
            }
        }
    }
}

/// Inserts `c` (below the last entry) into the ascending `best`, dropping the last entry:
/// slot `m` becomes `max(best[m - 1], min(best[m], c))` (the entry before it if that one moves
/// up, else the smaller of its own and `c`), computed from the top down without branches.
#[inline]
fn insert_sorted(best: &mut [u64], c: u64) {
    // Conditional moves: the compiler turns plain `min`/`max` here into branches (its cmov
    // conversion), which mispredict, as where `c` lands is data.
    #[inline(always)]
    fn min(a: u64, b: u64) -> u64 {
        #[cfg(target_arch = "x86_64")]
        {
            let mut out = a;
            // SAFETY: register-only compare and move, no memory or stack use.
            unsafe {
                std::arch::asm!("cmp {a}, {b}", "cmova {a}, {b}", a = inout(reg) out, b = in(reg) b,
                    options(pure, nomem, nostack));
            }
            out
        }
        #[cfg(not(target_arch = "x86_64"))]
        a.min(b)
    }
    #[inline(always)]
    fn max(a: u64, b: u64) -> u64 {
        #[cfg(target_arch = "x86_64")]
        {
            let mut out = a;
            // SAFETY: as in `min`.
            unsafe {
                std::arch::asm!("cmp {a}, {b}", "cmovb {a}, {b}", a = inout(reg) out, b = in(reg) b,
                    options(pure, nomem, nostack));
            }
            out
        }
        #[cfg(not(target_arch = "x86_64"))]
        a.max(b)
    }
    for m in (1..best.len()).rev() {
        best[m] = max(best[m - 1], min(best[m], c));
    }
    best[0] = min(best[0], c);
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

    #[test]
    fn diagonal_strip_stores_its_rows_spans_only() {
        // A 2 m wide strip along the diagonal of a 400 m box: the box has 16 M cells of 0.1 m,
        // the strip touches a few hundred thousand; every point is still found where it lies.
        let mut s = 3u64;
        let pts: Vec<[f32; 3]> = (0..50_000)
            .map(|_| {
                let (t, w) = (lcg(&mut s) * 400.0, lcg(&mut s) * 2.0);
                [t + w, t - w, lcg(&mut s) * 0.1]
            })
            .collect();
        let g = Grid2::new(&pts, 0.1);
        assert!(g.dims[0] * g.dims[1] > 15_000_000, "{:?}", g.dims);
        assert!(g.starts.len() < 500_000, "{} cells stored", g.starts.len());
        for (i, p) in pts.iter().enumerate().step_by(101) {
            let (cx, cy) = (g.cell_coord(p[0], 0), g.cell_coord(p[1], 1));
            let (cx, cy) = (cx.min(g.dims[0] as i64 - 1), cy.min(g.dims[1] as i64 - 1));
            assert!(g.cell_points(cx, cy).contains(&(i as u32)), "point {i}");
        }
        let mut n = 0;
        g.for_each_within(&pts, pts[7], 0.3, |_, _| n += 1);
        let brute = pts
            .iter()
            .filter(|q| (q[0] - pts[7][0]).powi(2) + (q[1] - pts[7][1]).powi(2) + (q[2] - pts[7][2]).powi(2) <= 0.09)
            .count();
        assert_eq!(n, brute);
        assert_eq!(g.order.len(), pts.len());
    }

    #[test]
    fn map_knn_gives_knn_for_every_point() {
        // Uneven density (a dense strip and a sparse field), a few exact duplicates, and cells
        // both larger and smaller than the k-NN radius, so every path (own cell, 3 x 3 block,
        // fallback) is taken.
        let mut s = 11u64;
        let mut pts: Vec<[f32; 3]> =
            (0..3000).map(|_| [lcg(&mut s) * 30.0, lcg(&mut s) * 3.0, lcg(&mut s) * 0.1]).collect();
        pts.extend((0..300).map(|_| [lcg(&mut s) * 30.0, 3.0 + lcg(&mut s) * 20.0, lcg(&mut s)]));
        pts.extend_from_within(0..20);
        for (cell, k) in [(0.05, 8), (0.3, 8), (1.0, 3), (4.0, 16)] {
            let g = Grid2::new(&pts, cell);
            // A digest of the whole list (order, indices, distance bits) stands for it (T: Copy).
            let digest = |nb: &[(f32, u32)]| {
                nb.iter().fold(nb.len() as u64, |h, e| {
                    (h ^ ((e.0.to_bits() as u64) << 32 | e.1 as u64)).wrapping_mul(0x100000001b3)
                })
            };
            let got = g.map_knn(&pts, k, 2.0, |i, nb| (i, digest(nb)));
            let mut out = Vec::new();
            for (i, got) in got.iter().enumerate() {
                g.knn(&pts, i, k, 2.0, &mut out);
                assert_eq!(*got, (i, digest(&out)), "cell {cell} point {i}");
            }
        }
    }

    #[test]
    fn k_best_keeps_the_k_smallest_keys_with_and_without_a_limit() {
        // Distances drawn from a few values (many ties, broken by the index), the query's own
        // index among the candidates, lists of every k the fixed-size path does and does not take.
        let mut s = 5u64;
        for k in [1usize, 3, 8, 16] {
            for n in [0usize, 5, 8, 13, 40, 200] {
                let d2: Vec<f32> = (0..n).map(|_| (lcg(&mut s) * 6.0).floor() * 0.25).collect();
                let ids: Vec<u32> = (0..n as u32).map(|j| (j * 7919) % 1000).collect();
                let self_id = ids.get(n / 2).copied().unwrap_or(0);
                let mut want: Vec<u64> =
                    d2.iter().zip(&ids).filter(|(_, j)| **j != self_id).map(|(d, j)| key(*d, *j)).collect();
                want.sort_unstable();
                want.truncate(k);
                want.resize(k, NO_KEY);
                // In two pieces, as `map_knn` feeds the own cell and then the rest of the block.
                let mut best = vec![NO_KEY; k];
                k_best(&d2[..n / 3], &ids[..n / 3], self_id, f32::INFINITY, &mut best);
                k_best(&d2[n / 3..], &ids[n / 3..], self_id, f32::INFINITY, &mut best);
                assert_eq!(best, want, "k {k} n {n}");
                // A limit at the k-th distance changes nothing; one below it leaves the list short.
                let kth = f32::from_bits((want[k - 1] >> 32) as u32);
                let mut limited = vec![NO_KEY; k];
                k_best(&d2, &ids, self_id, kth, &mut limited);
                assert_eq!(limited, want, "k {k} n {n} limit {kth}");
                if want[k - 1] != NO_KEY && kth > 0.0 {
                    let mut short = vec![NO_KEY; k];
                    k_best(&d2, &ids, self_id, kth * 0.99, &mut short);
                    assert_eq!(short[k - 1], NO_KEY, "k {k} n {n}");
                }
            }
        }
    }
}
