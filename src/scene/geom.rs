//! Plan geometry and randomness for the synthetic survey: road alignments built from lines and
//! circular arcs (evaluate, offset, project), piecewise-linear cross-section profiles, a
//! counter-based seeded RNG and hash value noise. Everything is deterministic in its inputs.
use std::f64::consts::PI;

/// One alignment element, with its trigonometry precomputed (projection is the hot path).
#[derive(Clone, Copy, Debug)]
enum Element {
    Line {
        start: [f64; 2],
        heading: f64,
        cos: f64,
        sin: f64,
        length: f64,
    },
    /// `radius > 0` turns left, `< 0` turns right.
    Arc {
        start: [f64; 2],
        heading: f64,
        radius: f64,
        length: f64,
        centre: [f64; 2],
    },
}

/// √(x² + y²) without `hypot`'s overflow care (inputs are metres).
#[inline]
pub fn norm2(x: f64, y: f64) -> f64 {
    (x * x + y * y).sqrt()
}

impl Element {
    fn line(start: [f64; 2], heading: f64, length: f64) -> Self {
        Element::Line { start, heading, cos: heading.cos(), sin: heading.sin(), length }
    }
    fn arc(start: [f64; 2], heading: f64, radius: f64, length: f64) -> Self {
        let centre = [start[0] - radius * heading.sin(), start[1] + radius * heading.cos()];
        Element::Arc { start, heading, radius, length, centre }
    }
    fn length(&self) -> f64 {
        match *self {
            Element::Line { length, .. } | Element::Arc { length, .. } => length,
        }
    }
    fn start(&self) -> ([f64; 2], f64) {
        match *self {
            Element::Line { start, heading, .. } | Element::Arc { start, heading, .. } => (start, heading),
        }
    }
    fn eval(&self, s: f64) -> ([f64; 2], f64) {
        match *self {
            Element::Line { start, heading, cos, sin, .. } => ([start[0] + s * cos, start[1] + s * sin], heading),
            Element::Arc { heading, radius, centre: c, .. } => {
                let th = heading + s / radius;
                ([c[0] + radius * th.sin(), c[1] - radius * th.cos()], th)
            }
        }
    }
    /// Local station and signed left offset of `p` (station unclamped).
    fn project(&self, p: [f64; 2]) -> (f64, f64) {
        match *self {
            Element::Line { start, cos, sin, .. } => {
                let v = [p[0] - start[0], p[1] - start[1]];
                (v[0] * cos + v[1] * sin, cos * v[1] - sin * v[0])
            }
            Element::Arc { heading, radius, length, centre: c, .. } => {
                let v = [p[0] - c[0], p[1] - c[1]];
                let r = norm2(v[0], v[1]).max(1e-12);
                let sg = radius.signum();
                let u = [sg * v[0] / r, sg * v[1] / r];
                let th = u[0].atan2(-u[1]);
                // Wrap around the arc's middle so stations on either side of it stay continuous.
                let mid = length / (2.0 * radius);
                let delta = wrap_angle(th - heading - mid) + mid;
                (delta * radius, radius - sg * r)
            }
        }
    }
}

fn line_project(start: [f64; 2], heading: f64, p: [f64; 2]) -> (f64, f64) {
    let (c, s) = (heading.cos(), heading.sin());
    let v = [p[0] - start[0], p[1] - start[1]];
    (v[0] * c + v[1] * s, c * v[1] - s * v[0])
}

/// Wraps an angle into (-π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let mut a = a % (2.0 * PI);
    if a <= -PI {
        a += 2.0 * PI;
    } else if a > PI {
        a -= 2.0 * PI;
    }
    a
}

/// A road centre line: consecutive lines and arcs, tangent-continuous. Stations run from 0 to
/// `length()`; evaluation and projection extrapolate along the end tangents beyond both ends.
#[derive(Clone, Debug)]
pub struct Alignment {
    elements: Vec<Element>,
    starts: Vec<f64>,
    total: f64,
    /// Start and end point of each element, and a bounding circle (centre, radius) of each.
    ends: Vec<([f64; 2], [f64; 2])>,
    bounds: Vec<([f64; 2], f64)>,
}

impl Alignment {
    /// `parts`: (length, signed radius; 0 = straight).
    pub fn new(start: [f64; 2], heading: f64, parts: &[(f64, f64)]) -> Self {
        let mut elements = Vec::with_capacity(parts.len());
        let mut starts = Vec::with_capacity(parts.len());
        let (mut p, mut h, mut s) = (start, heading, 0.0);
        for &(length, radius) in parts {
            let e = if radius == 0.0 { Element::line(p, h, length) } else { Element::arc(p, h, radius, length) };
            starts.push(s);
            (p, h) = e.eval(length);
            s += length;
            elements.push(e);
        }
        let n = elements.len();
        let ends = elements.iter().map(|e| (e.eval(0.0).0, e.eval(e.length()).0)).collect();
        // Every point of an element lies within half its length of its middle; the first and
        // last elements also extrapolate, so they are never skipped.
        let bounds = elements
            .iter()
            .enumerate()
            .map(|(i, e)| {
                (e.eval(0.5 * e.length()).0, if i == 0 || i + 1 == n { f64::INFINITY } else { 0.5 * e.length() + 1e-6 })
            })
            .collect();
        Alignment { elements, starts, total: s, ends, bounds }
    }

    pub fn length(&self) -> f64 {
        self.total
    }

    /// Position and heading (math angle) at station `s`.
    pub fn eval(&self, s: f64) -> ([f64; 2], f64) {
        if s < 0.0 {
            let (p, h) = self.elements[0].start();
            return ([p[0] + s * h.cos(), p[1] + s * h.sin()], h);
        }
        let i = self.starts.partition_point(|&v| v <= s).saturating_sub(1);
        let e = &self.elements[i];
        let local = s - self.starts[i];
        if local > e.length() && i + 1 == self.elements.len() {
            let (p, h) = e.eval(e.length());
            let over = local - e.length();
            return ([p[0] + over * h.cos(), p[1] + over * h.sin()], h);
        }
        e.eval(local)
    }

    /// The point at station `s`, offset `d` to the left.
    pub fn offset_point(&self, s: f64, d: f64) -> [f64; 2] {
        let (p, h) = self.eval(s);
        [p[0] - d * h.sin(), p[1] + d * h.cos()]
    }

    /// Station and signed left offset of plan point `p`.
    pub fn project(&self, p: [f64; 2]) -> (f64, f64) {
        let last = self.elements.len() - 1;
        let mut best = (f64::INFINITY, 0.0, 0.0);
        for (i, e) in self.elements.iter().enumerate() {
            // Skip elements that cannot be nearer than the best so far (saves the arcs' atan2).
            let (bc, br) = self.bounds[i];
            if norm2(p[0] - bc[0], p[1] - bc[1]) - br > best.0 {
                continue;
            }
            let (sl, d) = e.project(p);
            let len = e.length();
            let (dist, s, d) = if sl < 0.0 && i > 0 || sl > len && i < last {
                // Outside an inner element: distance to its nearer end point.
                let q = if sl < 0.0 { self.ends[i].0 } else { self.ends[i].1 };
                (norm2(p[0] - q[0], p[1] - q[1]), self.starts[i] + sl.clamp(0.0, len), d)
            } else if sl < 0.0 || sl > len {
                // Beyond the ends of the whole alignment: along the end tangent.
                let at = if sl < 0.0 { 0.0 } else { len };
                let (ts, td) = match e {
                    Element::Line { .. } => (sl - at, d),
                    Element::Arc { .. } => {
                        let (q, h) = e.eval(at);
                        line_project(q, h, p)
                    }
                };
                (td.abs() + (ts.abs() * 1e-9), self.starts[i] + at + ts, td)
            } else {
                (d.abs(), self.starts[i] + sl, d)
            };
            if dist < best.0 {
                best = (dist, s, d);
            }
        }
        (best.1, best.2)
    }
}

/// A value along the road given at stations, linear in between and constant beyond the ends.
#[derive(Clone, Debug)]
pub struct Profile(Vec<(f64, f64)>);

impl Profile {
    pub fn constant(v: f64) -> Self {
        Profile(vec![(0.0, v)])
    }
    /// `knots` sorted by station.
    pub fn knots(knots: &[(f64, f64)]) -> Self {
        debug_assert!(knots.windows(2).all(|w| w[0].0 <= w[1].0));
        Profile(knots.to_vec())
    }
    pub fn at(&self, s: f64) -> f64 {
        let k = &self.0;
        if k.len() == 1 || s <= k[0].0 {
            return k[0].1;
        }
        let i = k.partition_point(|&(ks, _)| ks <= s);
        if i >= k.len() {
            return k[k.len() - 1].1;
        }
        let (a, b) = (k[i - 1], k[i]);
        if b.0 - a.0 <= 0.0 { b.1 } else { a.1 + (b.1 - a.1) * (s - a.0) / (b.0 - a.0) }
    }
}

/// SplitMix64 (Steele, Lea & Flood 2014): tiny, fast, and good enough for simulation noise.
/// Seeded per scan line, so results do not depend on the number of threads.
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }
    /// A generator for stream `stream` of `seed` (e.g. one per scan line).
    pub fn stream(seed: u64, stream: u64) -> Self {
        SplitMix64(mix64(seed ^ mix64(stream.wrapping_add(0x9E37_79B9_7F4A_7C15))))
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix64(self.0)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
    }
    pub fn chance(&mut self, p: f64) -> bool {
        self.uniform() < p
    }
}

/// The SplitMix64 finaliser: a bijective 64-bit mixer.
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Hash of a lattice cell, uniform in [0, 1).
pub fn hash01(ix: i64, iy: i64, seed: u64) -> f64 {
    let h = mix64(seed ^ mix64((ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (iy as u64).rotate_left(29)));
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Bilinear value noise with lattice spacing `cell` (m), in [0, 1).
pub fn value_noise(x: f64, y: f64, cell: f64, seed: u64) -> f64 {
    let (fx, fy) = (x / cell, y / cell);
    let (ix, iy) = (fx.floor(), fy.floor());
    let (tx, ty) = (fx - ix, fy - iy);
    let (tx, ty) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let (ix, iy) = (ix as i64, iy as i64);
    let a = hash01(ix, iy, seed);
    let b = hash01(ix + 1, iy, seed);
    let c = hash01(ix, iy + 1, seed);
    let d = hash01(ix + 1, iy + 1, seed);
    let top = a + (b - a) * tx;
    let bottom = c + (d - c) * tx;
    top + (bottom - top) * ty
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arc_eval_and_project_agree() {
        for radius in [150.0, -150.0] {
            let al = Alignment::new([10.0, 20.0], 0.3, &[(50.0, 0.0), (200.0, radius), (60.0, 0.0)]);
            for &s in &[-10.0, 0.0, 25.0, 60.0, 130.0, 249.0, 300.0, 320.0] {
                for &d in &[-8.0, 0.0, 5.5] {
                    let p = al.offset_point(s, d);
                    let (ps, pd) = al.project(p);
                    assert!((ps - s).abs() < 1e-6 && (pd - d).abs() < 1e-6, "r {radius} s {s} d {d}: {ps} {pd}");
                }
            }
            // Tangent continuity: heading at the arc end equals start + length / radius.
            let (_, h) = al.eval(250.0);
            assert!((h - (0.3 + 200.0 / radius)).abs() < 1e-9);
        }
    }

    #[test]
    fn profile_interpolates() {
        let p = Profile::knots(&[(0.0, 1.0), (10.0, 3.0)]);
        assert_eq!(p.at(-5.0), 1.0);
        assert!((p.at(5.0) - 2.0).abs() < 1e-12);
        assert_eq!(p.at(50.0), 3.0);
    }

    #[test]
    fn rng_streams_differ_and_repeat() {
        let a: Vec<u64> = (0..4).map(|_| 0).scan(SplitMix64::stream(7, 1), |r, _| Some(r.next_u64())).collect();
        let b: Vec<u64> = (0..4).map(|_| 0).scan(SplitMix64::stream(7, 1), |r, _| Some(r.next_u64())).collect();
        let c: Vec<u64> = (0..4).map(|_| 0).scan(SplitMix64::stream(7, 2), |r, _| Some(r.next_u64())).collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
        let mut r = SplitMix64::new(3);
        let mean: f64 = (0..10000).map(|_| r.normal()).sum::<f64>() / 10000.0;
        assert!(mean.abs() < 0.05);
    }
}
