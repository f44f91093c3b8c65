//! Plane geometry of review edits: translating, extending, splitting and joining features, and
//! converting between a centre line and a footprint when a re-label crosses the linear/areal
//! divide. Pure functions on absolute projected coordinates; z is carried along unchanged.
use crate::model::Geometry;

pub fn centroid(g: &Geometry) -> [f64; 2] {
    let pts = ring_or_line(g);
    let n = pts.len().max(1) as f64;
    let (sx, sy) = pts.iter().fold((0.0, 0.0), |a, p| (a.0 + p[0], a.1 + p[1]));
    [sx / n, sy / n]
}

/// The distinct vertices (a polygon's closing vertex left out).
pub fn ring_or_line(g: &Geometry) -> &[[f64; 3]] {
    match g {
        Geometry::LineString(p) => p,
        Geometry::Polygon(p) => {
            if p.len() > 1 && p[0] == p[p.len() - 1] {
                &p[..p.len() - 1]
            } else {
                p
            }
        }
    }
}

pub fn bbox(g: &Geometry) -> [f64; 4] {
    let mut b = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
    for p in g.points() {
        b[0] = b[0].min(p[0]);
        b[1] = b[1].min(p[1]);
        b[2] = b[2].max(p[0]);
        b[3] = b[3].max(p[1]);
    }
    b
}

pub fn translate(g: &Geometry, dx: f64, dy: f64) -> Geometry {
    map(g, |p| [p[0] + dx, p[1] + dy, p[2]])
}

pub fn map(g: &Geometry, f: impl Fn([f64; 3]) -> [f64; 3]) -> Geometry {
    match g {
        Geometry::LineString(p) => Geometry::LineString(p.iter().map(|q| f(*q)).collect()),
        Geometry::Polygon(p) => Geometry::Polygon(p.iter().map(|q| f(*q)).collect()),
    }
}

/// Number of editable vertices (a polygon's closing vertex is the first one).
pub fn vertex_count(g: &Geometry) -> usize {
    ring_or_line(g).len()
}

pub fn vertex(g: &Geometry, i: usize) -> Option<[f64; 3]> {
    ring_or_line(g).get(i).copied()
}

/// Moves vertex `i` to `to` (x, y); a polygon's closing vertex follows its first.
pub fn set_vertex(g: &Geometry, i: usize, to: [f64; 2]) -> Geometry {
    let mut out = g.clone();
    match &mut out {
        Geometry::LineString(p) => {
            if let Some(v) = p.get_mut(i) {
                v[0] = to[0];
                v[1] = to[1];
            }
        }
        Geometry::Polygon(p) => {
            let closed = p.len() > 1 && p[0] == p[p.len() - 1];
            let n = p.len();
            if let Some(v) = p.get_mut(i) {
                v[0] = to[0];
                v[1] = to[1];
            }
            if closed && i == 0 {
                p[n - 1][0] = to[0];
                p[n - 1][1] = to[1];
            }
        }
    }
    out
}

pub fn length(line: &[[f64; 3]]) -> f64 {
    line.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum()
}

/// Unit direction of the line's end segment, pointing outwards at `end` (start or end).
fn end_direction(line: &[[f64; 3]], at_end: bool) -> Option<[f64; 2]> {
    if line.len() < 2 {
        return None;
    }
    let (a, b) = if at_end { (line[line.len() - 2], line[line.len() - 1]) } else { (line[1], line[0]) };
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let n = dx.hypot(dy);
    (n > 1e-9).then(|| [dx / n, dy / n])
}

/// Extends a centre line by `distance` metres beyond its end (`at_end`) or start, along the
/// direction of its last segment. Returns None for a polygon or a degenerate line.
pub fn extend(g: &Geometry, at_end: bool, distance: f64) -> Option<Geometry> {
    let Geometry::LineString(line) = g else { return None };
    let d = end_direction(line, at_end)?;
    let tip = if at_end { line[line.len() - 1] } else { line[0] };
    let new = [tip[0] + d[0] * distance, tip[1] + d[1] * distance, tip[2]];
    let mut out = line.clone();
    if at_end {
        out.push(new);
    } else {
        out.insert(0, new);
    }
    Some(Geometry::LineString(out))
}

/// Splits a centre line at vertex `i` (kept in both halves); None unless 0 < i < last.
pub fn split_line(g: &Geometry, i: usize) -> Option<(Geometry, Geometry)> {
    let Geometry::LineString(line) = g else { return None };
    if i == 0 || i + 1 >= line.len() {
        return None;
    }
    Some((Geometry::LineString(line[..=i].to_vec()), Geometry::LineString(line[i..].to_vec())))
}

/// Splits a line at its middle, inserting a vertex there when no vertex is close to it.
pub fn split_line_middle(g: &Geometry) -> Option<(Geometry, Geometry)> {
    let Geometry::LineString(line) = g else { return None };
    if line.len() < 2 {
        return None;
    }
    let half = length(line) / 2.0;
    let mut acc = 0.0;
    let mut out = Vec::with_capacity(line.len() + 1);
    let mut split_at = None;
    for w in line.windows(2) {
        out.push(w[0]);
        let seg = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
        if split_at.is_none() && acc + seg >= half && seg > 0.0 {
            let t = (half - acc) / seg;
            let m = [
                w[0][0] + t * (w[1][0] - w[0][0]),
                w[0][1] + t * (w[1][1] - w[0][1]),
                w[0][2] + t * (w[1][2] - w[0][2]),
            ];
            if t > 1e-6 && t < 1.0 - 1e-6 {
                out.push(m);
                split_at = Some(out.len() - 1);
            } else {
                split_at = Some(if t <= 1e-6 { out.len() - 1 } else { out.len() });
            }
        }
        acc += seg;
    }
    out.push(line[line.len() - 1]);
    split_line(&Geometry::LineString(out), split_at?)
}

/// Joins two centre lines into one, choosing the end pairing with the shortest bridge; the gap
/// between them becomes one straight segment (the "extend across a scan gap" of a merge).
pub fn join_lines(a: &Geometry, b: &Geometry) -> Option<Geometry> {
    let (Geometry::LineString(a), Geometry::LineString(b)) = (a, b) else { return None };
    if a.is_empty() || b.is_empty() {
        return None;
    }
    let d = |p: [f64; 3], q: [f64; 3]| (p[0] - q[0]).hypot(p[1] - q[1]);
    let (a0, a1, b0, b1) = (a[0], a[a.len() - 1], b[0], b[b.len() - 1]);
    let options =
        [(d(a1, b0), false, false), (d(a1, b1), false, true), (d(a0, b0), true, false), (d(a0, b1), true, true)];
    let best = options.iter().min_by(|x, y| x.0.total_cmp(&y.0))?;
    let mut first: Vec<[f64; 3]> = a.clone();
    if best.1 {
        first.reverse();
    }
    let mut second: Vec<[f64; 3]> = b.clone();
    if best.2 {
        second.reverse();
    }
    if first.last() == second.first() {
        second.remove(0);
    }
    first.extend(second);
    Some(Geometry::LineString(first))
}

/// Oriented rectangle (closed ring) around a centre line, `width` wide: a line re-labelled as an
/// areal class.
pub fn buffer_line(line: &[[f64; 3]], width: f64) -> Geometry {
    let (a, b) = (line[0], line[line.len() - 1]);
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let n = dx.hypot(dy);
    let (ux, uy) = if n > 1e-9 { (dx / n, dy / n) } else { (1.0, 0.0) };
    let (px, py) = (-uy * width / 2.0, ux * width / 2.0);
    let z = a[2];
    let ring = vec![
        [a[0] + px, a[1] + py, z],
        [b[0] + px, b[1] + py, z],
        [b[0] - px, b[1] - py, z],
        [a[0] - px, a[1] - py, z],
        [a[0] + px, a[1] + py, z],
    ];
    Geometry::Polygon(ring)
}

/// Centre line along the long axis of a footprint: a footprint re-labelled as a linear class.
/// Uses the principal axis of the ring's vertices, spanning their extent along it.
pub fn centre_line(ring: &[[f64; 3]]) -> Geometry {
    let pts: Vec<[f64; 3]> =
        if ring.len() > 1 && ring[0] == ring[ring.len() - 1] { ring[..ring.len() - 1].to_vec() } else { ring.to_vec() };
    let n = pts.len().max(1) as f64;
    let (cx, cy) = pts.iter().fold((0.0, 0.0), |s, p| (s.0 + p[0] / n, s.1 + p[1] / n));
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in &pts {
        let (x, y) = (p[0] - cx, p[1] - cy);
        sxx += x * x;
        syy += y * y;
        sxy += x * y;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let (ux, uy) = (angle.cos(), angle.sin());
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in &pts {
        let t = (p[0] - cx) * ux + (p[1] - cy) * uy;
        lo = lo.min(t);
        hi = hi.max(t);
    }
    let z = pts.first().map_or(0.0, |p| p[2]);
    Geometry::LineString(vec![[cx + lo * ux, cy + lo * uy, z], [cx + hi * ux, cy + hi * uy, z]])
}

/// Axis-aligned closed ring from two corners: a feature drawn by the operator.
pub fn rectangle(a: [f64; 2], b: [f64; 2], z: f64) -> Geometry {
    let (x0, x1) = (a[0].min(b[0]), a[0].max(b[0]));
    let (y0, y1) = (a[1].min(b[1]), a[1].max(b[1]));
    Geometry::Polygon(vec![[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z], [x0, y0, z]])
}

/// Closed ring from two opposite corners with sides along and across the unit direction `u`
/// (the trajectory there): a drawn stop line or crosswalk bar comes out square to the road.
pub fn oriented_rectangle(a: [f64; 2], b: [f64; 2], u: [f64; 2], z: f64) -> Geometry {
    let n = [-u[1], u[0]];
    let d = [b[0] - a[0], b[1] - a[1]];
    let (along, across) = (d[0] * u[0] + d[1] * u[1], d[0] * n[0] + d[1] * n[1]);
    let p1 = [a[0] + along * u[0], a[1] + along * u[1]];
    let p3 = [a[0] + across * n[0], a[1] + across * n[1]];
    let p2 = [p1[0] + across * n[0], p1[1] + across * n[1]];
    Geometry::Polygon(vec![[a[0], a[1], z], [p1[0], p1[1], z], [p2[0], p2[1], z], [p3[0], p3[1], z], [a[0], a[1], z]])
}

/// Even-odd point-in-polygon test on a ring.
pub fn contains(ring: &[[f64; 3]], x: f64, y: f64) -> bool {
    let mut inside = false;
    let n = ring.len();
    let mut j = n.wrapping_sub(1);
    for i in 0..n {
        let (a, b) = (ring[i], ring[j]);
        if (a[1] > y) != (b[1] > y) && x < (b[0] - a[0]) * (y - a[1]) / (b[1] - a[1]) + a[0] {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Distance from (x, y) to the geometry (0 inside a polygon).
pub fn distance(g: &Geometry, x: f64, y: f64) -> f64 {
    let pts = g.points();
    if let Geometry::Polygon(r) = g
        && contains(r, x, y)
    {
        return 0.0;
    }
    if pts.len() == 1 {
        return (pts[0][0] - x).hypot(pts[0][1] - y);
    }
    pts.windows(2).map(|w| segment_distance(w[0], w[1], x, y)).fold(f64::INFINITY, f64::min)
}

fn segment_distance(a: [f64; 3], b: [f64; 3], x: f64, y: f64) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 { (((x - a[0]) * dx + (y - a[1]) * dy) / l2).clamp(0.0, 1.0) } else { 0.0 };
    (a[0] + t * dx - x).hypot(a[1] + t * dy - y)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(p: &[[f64; 2]]) -> Geometry {
        Geometry::LineString(p.iter().map(|q| [q[0], q[1], 1.0]).collect())
    }

    #[test]
    fn join_picks_the_shortest_bridge_and_orders_the_result() {
        let a = line(&[[0.0, 0.0], [4.0, 0.0]]);
        let b = line(&[[14.0, 0.0], [10.0, 0.0]]);
        let j = join_lines(&a, &b).unwrap();
        let xs: Vec<f64> = j.points().iter().map(|p| p[0]).collect();
        assert_eq!(xs, vec![0.0, 4.0, 10.0, 14.0]);
    }

    #[test]
    fn extend_follows_the_end_segment() {
        let g = extend(&line(&[[0.0, 0.0], [3.0, 4.0]]), true, 5.0).unwrap();
        let p = g.points()[2];
        assert!((p[0] - 6.0).abs() < 1e-9 && (p[1] - 8.0).abs() < 1e-9);
        let g = extend(&line(&[[0.0, 0.0], [3.0, 4.0]]), false, 5.0).unwrap();
        assert!((g.points()[0][0] + 3.0).abs() < 1e-9);
    }

    #[test]
    fn split_middle_gives_two_halves_of_equal_length() {
        let (a, b) = split_line_middle(&line(&[[0.0, 0.0], [10.0, 0.0]])).unwrap();
        assert!((length(a.points()) - 5.0).abs() < 1e-9);
        assert!((length(b.points()) - 5.0).abs() < 1e-9);
        assert_eq!(a.points().last(), b.points().first());
    }

    #[test]
    fn centre_line_of_a_box_spans_its_long_axis() {
        let r = rectangle([0.0, 0.0], [4.0, 0.5], 0.0);
        let Geometry::Polygon(ring) = &r else { panic!() };
        let c = centre_line(ring);
        assert!((length(c.points()) - 4.0).abs() < 1e-9);
        assert!(c.points().iter().all(|p| (p[1] - 0.25).abs() < 1e-9));
        let back = buffer_line(c.points(), 0.5);
        assert!((bbox(&back)[3] - 0.5).abs() < 1e-9);
    }

    #[test]
    fn an_oriented_rectangle_is_square_to_the_direction() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let g = oriented_rectangle([0.0, 0.0], [2.0, 0.0], [h, h], 0.0);
        let p = g.points();
        // Along the diagonal by √2, across it by -√2: corner 1 at (1, 1), corner 3 at (1, -1).
        assert!((p[1][0] - 1.0).abs() < 1e-9 && (p[1][1] - 1.0).abs() < 1e-9, "{p:?}");
        assert!((p[2][0] - 2.0).abs() < 1e-9 && p[2][1].abs() < 1e-9, "{p:?}");
        assert!((p[3][0] - 1.0).abs() < 1e-9 && (p[3][1] + 1.0).abs() < 1e-9, "{p:?}");
    }

    #[test]
    fn moving_a_polygon_first_vertex_keeps_the_ring_closed() {
        let r = rectangle([0.0, 0.0], [1.0, 1.0], 0.0);
        let m = set_vertex(&r, 0, [-1.0, -1.0]);
        let p = m.points();
        assert_eq!(p[0], p[p.len() - 1]);
        assert_eq!(vertex_count(&m), 4);
    }
}
