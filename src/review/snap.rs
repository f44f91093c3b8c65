//! Snapping (seed 000 §2.5): edited vertices and moved features are attracted to the nearest
//! marking points of the cloud, so a correction lands on the paint instead of drifting off it.
//! A uniform hash grid over the marking points answers radius queries in O(points nearby).
use crate::model::Geometry;
use std::collections::HashMap;

/// Marking points (absolute x, y) bucketed on a square grid.
pub struct SnapIndex {
    cell: f64,
    cells: HashMap<(i64, i64), Vec<[f64; 2]>>,
    len: usize,
}

/// How far snapping looks (m). A vertex snaps to the centroid of the marking points within
/// `radius` of where it was put; a moved feature to the points within `margin` of its footprint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SnapOptions {
    pub radius: f64,
    pub margin: f64,
}

impl Default for SnapOptions {
    fn default() -> Self {
        // 0.25 m: about a marking width plus the scan's point spacing, so a snap can't jump to the
        // neighbouring line of a double line (0.10-0.15 m lines 0.10-0.20 m apart would need less;
        // the operator moves in steps of 0.05 m there and snapping keeps to the nearest points).
        SnapOptions { radius: 0.25, margin: 0.25 }
    }
}

impl SnapIndex {
    pub fn new(points: impl IntoIterator<Item = [f64; 2]>, cell: f64) -> Self {
        let mut cells: HashMap<(i64, i64), Vec<[f64; 2]>> = HashMap::new();
        let mut len = 0;
        for p in points {
            if p[0].is_finite() && p[1].is_finite() {
                cells.entry(((p[0] / cell).floor() as i64, (p[1] / cell).floor() as i64)).or_default().push(p);
                len += 1;
            }
        }
        SnapIndex { cell, cells, len }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Calls `f` for every point in the box [x0, x1] × [y0, y1].
    fn for_each_in(&self, x0: f64, y0: f64, x1: f64, y1: f64, mut f: impl FnMut([f64; 2])) {
        let (cx0, cy0) = ((x0 / self.cell).floor() as i64, (y0 / self.cell).floor() as i64);
        let (cx1, cy1) = ((x1 / self.cell).floor() as i64, (y1 / self.cell).floor() as i64);
        if (cx1 - cx0 + 1).saturating_mul(cy1 - cy0 + 1) > 1_000_000 {
            return; // a query over a huge area is a misuse (a zoomed-out feature); snap nothing
        }
        for cx in cx0..=cx1 {
            for cy in cy0..=cy1 {
                if let Some(v) = self.cells.get(&(cx, cy)) {
                    for p in v {
                        if p[0] >= x0 && p[0] <= x1 && p[1] >= y0 && p[1] <= y1 {
                            f(*p);
                        }
                    }
                }
            }
        }
    }

    /// Centroid of the points within `radius` of (x, y), if any.
    pub fn centroid_near(&self, x: f64, y: f64, radius: f64) -> Option<[f64; 2]> {
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
        let r2 = radius * radius;
        self.for_each_in(x - radius, y - radius, x + radius, y + radius, |p| {
            if (p[0] - x).powi(2) + (p[1] - y).powi(2) <= r2 {
                sx += p[0];
                sy += p[1];
                n += 1;
            }
        });
        (n > 0).then(|| [sx / n as f64, sy / n as f64])
    }

    /// Where a vertex put at `to` snaps: the centroid of the nearby marking points. For a vertex
    /// of a centre line (`line_dir` = unit direction of the line there) only the across-line
    /// component is taken, so snapping centres the line on its paint without sliding it along.
    pub fn snap_vertex(&self, to: [f64; 2], line_dir: Option<[f64; 2]>, opts: &SnapOptions) -> [f64; 2] {
        let Some(c) = self.centroid_near(to[0], to[1], opts.radius) else { return to };
        match line_dir {
            None => c,
            Some(u) => {
                let (nx, ny) = (-u[1], u[0]);
                let across = (c[0] - to[0]) * nx + (c[1] - to[1]) * ny;
                [to[0] + across * nx, to[1] + across * ny]
            }
        }
    }

    /// The residual shift that centres a moved feature on the marking points under it:
    /// a footprint moves to the centroid of the points inside it (grown by `margin`); a centre line
    /// moves across itself by the mean across-line offset of the points within `margin` of it.
    /// Two mean-shift rounds, so a feature dropped partly on its paint settles onto it. Returns
    /// (dx, dy), zero when there are no points nearby.
    pub fn snap_shift(&self, g: &Geometry, opts: &SnapOptions) -> [f64; 2] {
        let mut total = [0.0, 0.0];
        let mut current = g.clone();
        for _ in 0..2 {
            let s = match &current {
                Geometry::Polygon(ring) => self.polygon_shift(ring, opts.margin),
                Geometry::LineString(line) => self.line_shift(line, opts.margin),
            };
            let Some(s) = s else { break };
            total[0] += s[0];
            total[1] += s[1];
            current = super::geom::translate(&current, s[0], s[1]);
            if s[0].hypot(s[1]) < 1e-4 {
                break;
            }
        }
        total
    }

    fn polygon_shift(&self, ring: &[[f64; 3]], margin: f64) -> Option<[f64; 2]> {
        let g = Geometry::Polygon(ring.to_vec());
        let b = super::geom::bbox(&g);
        let c = super::geom::centroid(&g);
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
        self.for_each_in(b[0] - margin, b[1] - margin, b[2] + margin, b[3] + margin, |p| {
            if super::geom::distance(&g, p[0], p[1]) <= margin {
                sx += p[0];
                sy += p[1];
                n += 1;
            }
        });
        (n > 0).then(|| [sx / n as f64 - c[0], sy / n as f64 - c[1]])
    }

    fn line_shift(&self, line: &[[f64; 3]], margin: f64) -> Option<[f64; 2]> {
        if line.len() < 2 {
            return None;
        }
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
        for w in line.windows(2) {
            let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
            let l = dx.hypot(dy);
            if l < 1e-9 {
                continue;
            }
            let (ux, uy) = (dx / l, dy / l);
            let (nx, ny) = (-uy, ux);
            let (x0, x1) = (w[0][0].min(w[1][0]) - margin, w[0][0].max(w[1][0]) + margin);
            let (y0, y1) = (w[0][1].min(w[1][1]) - margin, w[0][1].max(w[1][1]) + margin);
            self.for_each_in(x0, y0, x1, y1, |p| {
                let (rx, ry) = (p[0] - w[0][0], p[1] - w[0][1]);
                let t = rx * ux + ry * uy;
                let a = rx * nx + ry * ny;
                if (0.0..l).contains(&t) && a.abs() <= margin {
                    sx += a * nx;
                    sy += a * ny;
                    n += 1;
                }
            });
        }
        (n > 0).then(|| [sx / n as f64, sy / n as f64])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A painted stripe 0.15 m wide along x at y = 10.0, points every 0.02 m.
    fn stripe() -> SnapIndex {
        let mut pts = Vec::new();
        for i in 0..500 {
            for j in 0..8 {
                pts.push([i as f64 * 0.02, 10.0 - 0.075 + j as f64 * 0.02]);
            }
        }
        SnapIndex::new(pts, 0.25)
    }

    #[test]
    fn a_vertex_near_the_paint_snaps_onto_its_middle_across_the_line() {
        let idx = stripe();
        let s = idx.snap_vertex([5.0, 10.12], Some([1.0, 0.0]), &SnapOptions::default());
        assert!((s[0] - 5.0).abs() < 1e-9, "no slide along the line: {s:?}");
        assert!((s[1] - 10.0).abs() < 0.03, "centred on the stripe: {s:?}");
        // Far from paint nothing happens.
        assert_eq!(idx.snap_vertex([5.0, 12.0], None, &SnapOptions::default()), [5.0, 12.0]);
    }

    #[test]
    fn a_line_moved_beside_its_paint_is_pulled_back_onto_it() {
        let idx = stripe();
        let g = Geometry::LineString(vec![[1.0, 10.15, 0.0], [8.0, 10.15, 0.0]]);
        let s = idx.snap_shift(&g, &SnapOptions::default());
        assert!(s[0].abs() < 1e-9);
        assert!((10.15 + s[1] - 10.0).abs() < 0.02, "{s:?}");
    }
}
