//! Planar geometry for scoring: footprints as signed triangle sets (exact intersection areas of
//! any simple polygons, holes included), corridors around centre lines, minimum-area rectangles,
//! point-to-segment distances and a uniform grid index over segments.
//!
//! Why signed triangles: the indicator function of a polygon ring equals the sum of the signed
//! indicators of its fan triangles (winding number), so the intersection area of two polygons is
//! `Σ_i Σ_j s_i s_j |T_i ∩ T_j|`, and each `T_i ∩ T_j` is a convex clip. This is exact for
//! non-convex shapes (arrows, glyphs) without a general polygon-clipping algorithm or a raster.

pub type P2 = [f64; 2];

/// Axis-aligned box `[xmin, ymin, xmax, ymax]`.
pub type Bbox = [f64; 4];

pub fn bbox_of(points: impl IntoIterator<Item = P2>) -> Bbox {
    let mut b = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
    for p in points {
        b[0] = b[0].min(p[0]);
        b[1] = b[1].min(p[1]);
        b[2] = b[2].max(p[0]);
        b[3] = b[3].max(p[1]);
    }
    b
}

pub fn bbox_overlaps(a: &Bbox, b: &Bbox) -> bool {
    a[0] <= b[2] && b[0] <= a[2] && a[1] <= b[3] && b[1] <= a[3]
}

fn cross(o: P2, a: P2, b: P2) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Signed area of a ring (counter-clockwise positive); the ring may or may not repeat its first point.
pub fn ring_signed_area(ring: &[P2]) -> f64 {
    let n = ring.len();
    let mut s = 0.0;
    for i in 0..n {
        let a = ring[i];
        let b = ring[(i + 1) % n];
        s += a[0] * b[1] - b[0] * a[1];
    }
    0.5 * s
}

/// A counter-clockwise triangle with the sign it carries in its footprint.
#[derive(Debug, Clone, Copy)]
struct SignedTriangle {
    v: [P2; 3],
    sign: f64,
    bbox: Bbox,
}

impl SignedTriangle {
    /// `None` for degenerate triangles (they carry no area).
    fn new(a: P2, b: P2, c: P2) -> Option<Self> {
        let area2 = cross(a, b, c);
        if area2.abs() < 1e-14 {
            return None;
        }
        let (v, sign) = if area2 > 0.0 { ([a, b, c], 1.0) } else { ([a, c, b], -1.0) };
        Some(SignedTriangle { v, sign, bbox: bbox_of(v) })
    }
    fn area(&self) -> f64 {
        0.5 * cross(self.v[0], self.v[1], self.v[2])
    }
}

/// A planar region: a set of signed triangles whose signed indicators sum to the region's
/// indicator (1 inside, 0 outside), with its area, centroid and bounding box precomputed.
#[derive(Debug, Clone)]
pub struct Footprint {
    triangles: Vec<SignedTriangle>,
    pub bbox: Bbox,
    pub area: f64,
    pub centroid: P2,
}

impl Footprint {
    fn from_triangles(triangles: Vec<SignedTriangle>) -> Self {
        let mut area = 0.0;
        let mut cx = 0.0;
        let mut cy = 0.0;
        let mut bbox = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
        for t in &triangles {
            let a = t.sign * t.area();
            area += a;
            cx += a * (t.v[0][0] + t.v[1][0] + t.v[2][0]) / 3.0;
            cy += a * (t.v[0][1] + t.v[1][1] + t.v[2][1]) / 3.0;
            bbox[0] = bbox[0].min(t.bbox[0]);
            bbox[1] = bbox[1].min(t.bbox[1]);
            bbox[2] = bbox[2].max(t.bbox[2]);
            bbox[3] = bbox[3].max(t.bbox[3]);
        }
        let centroid = if area.abs() > 0.0 { [cx / area, cy / area] } else { [bbox[0], bbox[1]] };
        Footprint { triangles, bbox, area, centroid }
    }

    /// A polygon with holes: `rings[0]` the outer ring, the rest holes. Orientation of the input
    /// does not matter; the outer ring is counted positive and holes negative.
    pub fn polygon(rings: &[Vec<P2>]) -> Self {
        let mut triangles = Vec::new();
        for (k, ring) in rings.iter().enumerate() {
            let ring = open_ring(ring);
            if ring.len() < 3 {
                continue;
            }
            let orientation = ring_signed_area(ring).signum();
            // Outer ring must wind +1, holes −1: flip the sign of the fan when needed.
            let want = if k == 0 { 1.0 } else { -1.0 };
            let flip = if orientation == want { 1.0 } else { -1.0 };
            for i in 1..ring.len() - 1 {
                if let Some(mut t) = SignedTriangle::new(ring[0], ring[i], ring[i + 1]) {
                    t.sign *= flip;
                    triangles.push(t);
                }
            }
        }
        Footprint::from_triangles(triangles)
    }

    /// Several polygons (a MultiPolygon); each entry is `[outer, holes...]`. Parts must not overlap.
    pub fn multi_polygon(parts: &[Vec<Vec<P2>>]) -> Self {
        let mut triangles = Vec::new();
        for part in parts {
            triangles.extend(Footprint::polygon(part).triangles);
        }
        Footprint::from_triangles(triangles)
    }

    /// Several disjoint footprints as one (overlaps would be counted twice).
    pub fn concat(parts: Vec<Footprint>) -> Self {
        Footprint::from_triangles(parts.into_iter().flat_map(|p| p.triangles).collect())
    }

    /// The corridor of half-width `radius` around a polyline (flat ends, mitred joints), built
    /// as one quadrilateral per segment so long lines stay cheap to intersect.
    pub fn corridor(line: &[P2], radius: f64) -> Self {
        let pts = dedup_points(line);
        let mut triangles = Vec::new();
        if pts.len() >= 2 {
            let offsets = miter_offsets(&pts, radius);
            for i in 0..pts.len() - 1 {
                let l0 = add(pts[i], offsets[i]);
                let r0 = sub(pts[i], offsets[i]);
                let l1 = add(pts[i + 1], offsets[i + 1]);
                let r1 = sub(pts[i + 1], offsets[i + 1]);
                // The quad r0 → r1 → l1 → l0 is counter-clockwise for a left-pointing normal.
                for t in [SignedTriangle::new(r0, r1, l1), SignedTriangle::new(r0, l1, l0)].into_iter().flatten() {
                    triangles.push(t);
                }
            }
        }
        Footprint::from_triangles(triangles)
    }

    /// Exact area of the intersection of two footprints.
    pub fn intersection_area(&self, other: &Footprint) -> f64 {
        if !bbox_overlaps(&self.bbox, &other.bbox) {
            return 0.0;
        }
        let mut total = 0.0;
        for a in &self.triangles {
            if !bbox_overlaps(&a.bbox, &other.bbox) {
                continue;
            }
            for b in &other.triangles {
                if bbox_overlaps(&a.bbox, &b.bbox) {
                    total += a.sign * b.sign * triangle_intersection_area(a, b);
                }
            }
        }
        total.max(0.0)
    }

    /// Intersection over union; 0 when both are empty.
    pub fn iou(&self, other: &Footprint) -> f64 {
        let inter = self.intersection_area(other);
        let union = self.area + other.area - inter;
        if union > 0.0 { (inter / union).clamp(0.0, 1.0) } else { 0.0 }
    }

    /// All vertices (for hulls).
    pub fn vertices(&self) -> Vec<P2> {
        self.triangles.iter().flat_map(|t| t.v).collect()
    }
}

fn add(a: P2, b: P2) -> P2 {
    [a[0] + b[0], a[1] + b[1]]
}
fn sub(a: P2, b: P2) -> P2 {
    [a[0] - b[0], a[1] - b[1]]
}

/// Drops a repeated closing point.
pub fn open_ring(ring: &[P2]) -> &[P2] {
    if ring.len() >= 2 && ring[0] == ring[ring.len() - 1] { &ring[..ring.len() - 1] } else { ring }
}

/// Removes consecutive duplicates (zero-length segments carry no direction).
pub fn dedup_points(line: &[P2]) -> Vec<P2> {
    let mut out: Vec<P2> = Vec::with_capacity(line.len());
    for &p in line {
        if out.last().is_none_or(|q| (q[0] - p[0]).hypot(q[1] - p[1]) > 1e-9) {
            out.push(p);
        }
    }
    out
}

/// Left-pointing offset vectors of length `radius` at each vertex, mitred at joints (the miter is
/// capped at 4× the radius so a hairpin cannot throw a vertex far away).
fn miter_offsets(pts: &[P2], radius: f64) -> Vec<P2> {
    let n = pts.len();
    let normals: Vec<P2> = (0..n - 1)
        .map(|i| {
            let d = sub(pts[i + 1], pts[i]);
            let len = d[0].hypot(d[1]);
            [-d[1] / len, d[0] / len]
        })
        .collect();
    (0..n)
        .map(|i| {
            let nrm = if i == 0 {
                normals[0]
            } else if i == n - 1 {
                normals[n - 2]
            } else {
                let s = add(normals[i - 1], normals[i]);
                let len = s[0].hypot(s[1]);
                if len < 1e-9 { normals[i] } else { [s[0] / len, s[1] / len] }
            };
            let seg_normal = if i == 0 { normals[0] } else { normals[i - 1] };
            let cos_half = (nrm[0] * seg_normal[0] + nrm[1] * seg_normal[1]).max(0.25);
            let scale = radius / cos_half;
            [nrm[0] * scale, nrm[1] * scale]
        })
        .collect()
}

/// Area of the intersection of two counter-clockwise triangles (Sutherland–Hodgman clip).
fn triangle_intersection_area(a: &SignedTriangle, b: &SignedTriangle) -> f64 {
    let mut poly: Vec<P2> = a.v.to_vec();
    let mut next: Vec<P2> = Vec::with_capacity(9);
    for k in 0..3 {
        let e0 = b.v[k];
        let e1 = b.v[(k + 1) % 3];
        next.clear();
        let n = poly.len();
        for i in 0..n {
            let cur = poly[i];
            let prev = poly[(i + n - 1) % n];
            let dc = cross(e0, e1, cur);
            let dp = cross(e0, e1, prev);
            if dc >= 0.0 {
                if dp < 0.0 {
                    next.push(lerp(prev, cur, dp / (dp - dc)));
                }
                next.push(cur);
            } else if dp >= 0.0 {
                next.push(lerp(prev, cur, dp / (dp - dc)));
            }
        }
        std::mem::swap(&mut poly, &mut next);
        if poly.len() < 3 {
            return 0.0;
        }
    }
    ring_signed_area(&poly).max(0.0)
}

fn lerp(a: P2, b: P2, t: f64) -> P2 {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]
}

/// Convex hull (Andrew's monotone chain), counter-clockwise, no repeated point.
pub fn convex_hull(points: &[P2]) -> Vec<P2> {
    let mut pts: Vec<P2> = points.to_vec();
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let mut hull: Vec<P2> = Vec::with_capacity(pts.len() * 2);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &P2>> =
            if pass == 0 { Box::new(pts.iter()) } else { Box::new(pts.iter().rev()) };
        for &p in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// The minimum-area enclosing rectangle of a point set (rotating an edge of the convex hull),
/// counter-clockwise; empty for fewer than 3 non-collinear points.
pub fn min_area_rectangle(points: &[P2]) -> Vec<P2> {
    let hull = convex_hull(points);
    if hull.len() < 3 {
        return Vec::new();
    }
    let mut best: Option<(f64, Vec<P2>)> = None;
    for i in 0..hull.len() {
        let a = hull[i];
        let b = hull[(i + 1) % hull.len()];
        let d = sub(b, a);
        let len = d[0].hypot(d[1]);
        if len < 1e-12 {
            continue;
        }
        let u = [d[0] / len, d[1] / len];
        let v = [-u[1], u[0]];
        let (mut umin, mut umax, mut vmin, mut vmax) =
            (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for p in &hull {
            let q = sub(*p, a);
            let pu = q[0] * u[0] + q[1] * u[1];
            let pv = q[0] * v[0] + q[1] * v[1];
            umin = umin.min(pu);
            umax = umax.max(pu);
            vmin = vmin.min(pv);
            vmax = vmax.max(pv);
        }
        let area = (umax - umin) * (vmax - vmin);
        if best.as_ref().is_none_or(|(ba, _)| area < *ba - 1e-12) {
            let corner = |s: f64, t: f64| [a[0] + u[0] * s + v[0] * t, a[1] + u[1] * s + v[1] * t];
            best = Some((area, vec![corner(umin, vmin), corner(umax, vmin), corner(umax, vmax), corner(umin, vmax)]));
        }
    }
    best.map(|(_, r)| r).unwrap_or_default()
}

/// Distance from `p` to the segment `a`–`b`.
pub fn point_segment_distance(p: P2, a: P2, b: P2) -> f64 {
    let d = sub(b, a);
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 { (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0) } else { 0.0 };
    let q = [a[0] + d[0] * t, a[1] + d[1] * t];
    (p[0] - q[0]).hypot(p[1] - q[1])
}

/// Samples along a polyline every `step` (at most) metres: the midpoints of equal pieces of each
/// segment, each with the length it stands for, so the weights sum to the exact line length.
pub fn sample_line(line: &[P2], step: f64, out: &mut Vec<(P2, f64)>) {
    for w in line.windows(2) {
        let d = sub(w[1], w[0]);
        let len = d[0].hypot(d[1]);
        if len <= 0.0 {
            continue;
        }
        let n = (len / step).ceil().max(1.0) as usize;
        let piece = len / n as f64;
        for k in 0..n {
            let t = (k as f64 + 0.5) / n as f64;
            out.push(([w[0][0] + d[0] * t, w[0][1] + d[1] * t], piece));
        }
    }
}

pub fn line_length(line: &[P2]) -> f64 {
    line.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum()
}

/// A uniform grid over line segments for "nearest segment within r" queries. Long segments are
/// cut into pieces no longer than a cell, so each piece sits in at most 2×2 cells; the cell → piece
/// table is a sorted vector (compact for long diagonal surveys, deterministic to query).
pub struct SegmentGrid {
    cell: f64,
    pieces: Vec<(P2, P2, u32)>,
    /// (cell key, piece index), sorted.
    table: Vec<(u64, u32)>,
}

impl SegmentGrid {
    /// `lines[i]` is indexed with owner id `i`; `cell` must be at least the query radius.
    pub fn new(lines: &[&[P2]], cell: f64) -> Self {
        let mut pieces = Vec::new();
        for (owner, line) in lines.iter().enumerate() {
            for w in line.windows(2) {
                let d = sub(w[1], w[0]);
                let len = d[0].hypot(d[1]);
                if len <= 0.0 {
                    continue;
                }
                let n = (len / cell).ceil().max(1.0) as usize;
                for k in 0..n {
                    let t0 = k as f64 / n as f64;
                    let t1 = (k + 1) as f64 / n as f64;
                    pieces.push((lerp(w[0], w[1], t0), lerp(w[0], w[1], t1), owner as u32));
                }
            }
        }
        let mut table = Vec::with_capacity(pieces.len() * 2);
        for (i, (a, b, _)) in pieces.iter().enumerate() {
            let (x0, x1) = (cell_of(a[0].min(b[0]), cell), cell_of(a[0].max(b[0]), cell));
            let (y0, y1) = (cell_of(a[1].min(b[1]), cell), cell_of(a[1].max(b[1]), cell));
            for cx in x0..=x1 {
                for cy in y0..=y1 {
                    table.push((key(cx, cy), i as u32));
                }
            }
        }
        table.sort_unstable();
        SegmentGrid { cell, pieces, table }
    }

    /// The nearest piece within `radius` of `p`: (distance, owner line), ties to the lower piece.
    pub fn nearest(&self, p: P2, radius: f64) -> Option<(f64, u32)> {
        let mut best: Option<(f64, u32, u32)> = None;
        let (x0, x1) = (cell_of(p[0] - radius, self.cell), cell_of(p[0] + radius, self.cell));
        let (y0, y1) = (cell_of(p[1] - radius, self.cell), cell_of(p[1] + radius, self.cell));
        for cx in x0..=x1 {
            for cy in y0..=y1 {
                let k = key(cx, cy);
                let start = self.table.partition_point(|e| e.0 < k);
                for &(kk, piece) in &self.table[start..] {
                    if kk != k {
                        break;
                    }
                    let (a, b, owner) = self.pieces[piece as usize];
                    let d = point_segment_distance(p, a, b);
                    if d <= radius && best.is_none_or(|(bd, _, bp)| d < bd || (d == bd && piece < bp)) {
                        best = Some((d, owner, piece));
                    }
                }
            }
        }
        best.map(|(d, owner, _)| (d, owner))
    }
}

fn cell_of(v: f64, cell: f64) -> i64 {
    (v / cell).floor() as i64
}

fn key(cx: i64, cy: i64) -> u64 {
    // Cells are offset into u32 range; surveys span far less than 2^31 cells.
    (((cx + (1 << 31)) as u64) << 32) | ((cy + (1 << 31)) as u64 & 0xffff_ffff)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Vec<P2> {
        vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
    }

    #[test]
    fn rectangle_iou_is_exact() {
        let a = Footprint::polygon(&[rect(0.0, 0.0, 2.0, 1.0)]);
        let b = Footprint::polygon(&[rect(1.0, 0.0, 3.0, 1.0)]);
        assert!((a.intersection_area(&b) - 1.0).abs() < 1e-12);
        assert!((a.iou(&b) - 1.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn l_shape_with_clockwise_ring_and_hole() {
        // L: 2×2 square minus the top-right 1×1, given clockwise.
        let mut l = vec![[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0.0, 2.0]];
        l.reverse();
        let lf = Footprint::polygon(&[l]);
        assert!((lf.area - 3.0).abs() < 1e-12);
        let sq = Footprint::polygon(&[rect(0.5, 0.5, 1.5, 1.5)]);
        assert!((lf.intersection_area(&sq) - 0.75).abs() < 1e-12);
        let holed = Footprint::polygon(&[rect(0.0, 0.0, 4.0, 4.0), rect(1.0, 1.0, 3.0, 3.0)]);
        assert!((holed.area - 12.0).abs() < 1e-12);
        assert!((holed.intersection_area(&Footprint::polygon(&[rect(0.0, 0.0, 2.0, 2.0)])) - 3.0).abs() < 1e-12);
        assert!((holed.centroid[0] - 2.0).abs() < 1e-12);
    }

    #[test]
    fn corridor_area_and_min_rect() {
        let c = Footprint::corridor(&[[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]], 0.5);
        // Two 10×1 strips with a mitred corner: 10.5·1 + 10.5·1 − overlap... exactly 10·1 + 10·1 + 0 (miter square split).
        assert!((c.area - 20.0).abs() < 1e-9, "{}", c.area);
        let r = min_area_rectangle(&[[0.0, 0.0], [1.0, 1.0], [0.0, 2.0], [-1.0, 1.0], [0.0, 1.0]]);
        assert!((ring_signed_area(&r) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn grid_nearest() {
        let a = [[0.0, 0.0], [100.0, 0.0]];
        let b = [[0.0, 1.0], [100.0, 1.0]];
        let g = SegmentGrid::new(&[&a, &b], 1.0);
        let (d, o) = g.nearest([50.3, 0.3], 0.5).unwrap();
        assert!((d - 0.3).abs() < 1e-12 && o == 0);
        assert_eq!(g.nearest([50.0, 0.8], 0.5).unwrap().1, 1);
        assert!(g.nearest([50.0, 3.0], 0.5).is_none());
    }
}

/// Whether `p` lies inside a polygon `[outer, holes...]` (even-odd over all rings; on an edge
/// counts as inside only by the crossing rule's chance — callers add a distance test).
pub fn point_in_polygon(p: P2, rings: &[Vec<P2>]) -> bool {
    let mut inside = false;
    for ring in rings {
        let ring = open_ring(ring);
        let n = ring.len();
        if n < 3 {
            continue;
        }
        let mut j = n - 1;
        for i in 0..n {
            let (a, b) = (ring[i], ring[j]);
            if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0] {
                inside = !inside;
            }
            j = i;
        }
    }
    inside
}

/// Distance from `p` to a polygon `[outer, holes...]`: 0 inside, else to the nearest edge.
pub fn distance_to_polygon(p: P2, rings: &[Vec<P2>]) -> f64 {
    if point_in_polygon(p, rings) {
        return 0.0;
    }
    let mut best = f64::INFINITY;
    for ring in rings {
        let ring = open_ring(ring);
        for i in 0..ring.len() {
            best = best.min(point_segment_distance(p, ring[i], ring[(i + 1) % ring.len()]));
        }
    }
    best
}

/// Distance from `p` to a polyline.
pub fn distance_to_line(p: P2, line: &[P2]) -> f64 {
    match line.len() {
        0 => f64::INFINITY,
        1 => (p[0] - line[0][0]).hypot(p[1] - line[0][1]),
        _ => line.windows(2).map(|w| point_segment_distance(p, w[0], w[1])).fold(f64::INFINITY, f64::min),
    }
}

/// Share of its minimum-area rectangle a piece must fill to be taken as straight: its centre
/// line is then the rectangle's long axis; below it (a curved run) the medial line is used.
const STRAIGHT_FILL: f64 = 0.85;

/// The centre line of a painted piece given only as its outline (the outer ring): the long axis
/// of the minimum-area rectangle for straight pieces (dashes, bars), else a medial line — the
/// ring is split at its two mutually farthest vertices into two sides, both resampled by arc
/// length, and the midpoints of corresponding samples joined.
pub fn polygon_centerline(outer: &[P2]) -> Vec<P2> {
    let ring = dedup_points(open_ring(outer));
    if ring.len() < 3 {
        return ring;
    }
    let rect = min_area_rectangle(&ring);
    if rect.len() == 4 {
        let rect_area = ring_signed_area(&rect).abs();
        let area = ring_signed_area(&ring).abs();
        if rect_area > 0.0 && area >= STRAIGHT_FILL * rect_area {
            let mid = |a: P2, b: P2| [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
            let len = |a: P2, b: P2| (a[0] - b[0]).hypot(a[1] - b[1]);
            return if len(rect[0], rect[1]) >= len(rect[1], rect[2]) {
                vec![mid(rect[3], rect[0]), mid(rect[1], rect[2])]
            } else {
                vec![mid(rect[0], rect[1]), mid(rect[2], rect[3])]
            };
        }
    }
    medial_line(&ring)
}

fn medial_line(ring: &[P2]) -> Vec<P2> {
    let n = ring.len();
    let d2 = |a: P2, b: P2| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
    let far = |from: P2| (0..n).fold(0, |best, i| if d2(ring[i], from) > d2(ring[best], from) { i } else { best });
    let a = far(ring[0]);
    let b = far(ring[a]);
    if a == b {
        return vec![ring[a]];
    }
    let chain = |from: usize, to: usize| -> Vec<P2> {
        let mut out = vec![ring[from]];
        let mut i = from;
        while i != to {
            i = (i + 1) % n;
            out.push(ring[i]);
        }
        out
    };
    let side1 = chain(a, b);
    let mut side2 = chain(b, a);
    side2.reverse();
    let steps = ((line_length(&side1).max(line_length(&side2)) / 0.1).ceil() as usize).clamp(2, 10_000);
    let r1 = resample(&side1, steps);
    let r2 = resample(&side2, steps);
    let mid: Vec<P2> = r1.iter().zip(&r2).map(|(p, q)| [(p[0] + q[0]) / 2.0, (p[1] + q[1]) / 2.0]).collect();
    dedup_points(&mid)
}

/// `count + 1` points at equal arc-length fractions along a polyline (ends included).
fn resample(line: &[P2], count: usize) -> Vec<P2> {
    let total = line_length(line);
    let mut out = Vec::with_capacity(count + 1);
    let mut seg = 0;
    let mut acc = 0.0;
    for k in 0..=count {
        let target = total * k as f64 / count as f64;
        while seg + 1 < line.len() - 1 {
            let l = (line[seg + 1][0] - line[seg][0]).hypot(line[seg + 1][1] - line[seg][1]);
            if acc + l >= target {
                break;
            }
            acc += l;
            seg += 1;
        }
        let (p, q) = (line[seg], line[(seg + 1).min(line.len() - 1)]);
        let l = (q[0] - p[0]).hypot(q[1] - p[1]);
        let t = if l > 0.0 { ((target - acc) / l).clamp(0.0, 1.0) } else { 0.0 };
        out.push(lerp(p, q, t));
    }
    out
}
