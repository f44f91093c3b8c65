//! The simulated street: an analytic ground (carriageways with camber and kerbs, sidewalks,
//! verges on a graded base surface), solid objects (boxes, vertical cylinders, porous
//! ellipsoids for canopies) and flat paint on the ground. Answers one question fast: where does
//! a laser ray first hit, and what does it hit.
use super::geom::{Alignment, Profile, SplitMix64, value_noise};
use crate::model::MarkingClass;

/// What a ground point is made of.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Surface {
    Carriageway,
    Sidewalk,
    Verge,
    /// A raised traffic island inside the carriageway (defect `islands`).
    Island,
    /// A concrete patch of the carriageway, e.g. a bus bay (defect `concrete`).
    BusBay,
}

/// A raised area inside the carriageway: a plan ring and its height above the road.
#[derive(Clone, Debug)]
pub struct Island {
    pub ring: Vec<[f64; 2]>,
    pub height: f64,
    /// Grass on top (else concrete).
    pub grass: bool,
    lo: [f64; 2],
    hi: [f64; 2],
}

impl Island {
    pub fn new(ring: Vec<[f64; 2]>, height: f64, grass: bool) -> Self {
        let (lo, hi) = ring_bounds(&ring);
        Island { ring, height, grass, lo, hi }
    }
    fn contains(&self, p: [f64; 2]) -> bool {
        p[0] >= self.lo[0]
            && p[0] <= self.hi[0]
            && p[1] >= self.lo[1]
            && p[1] <= self.hi[1]
            && point_in_ring(p, &self.ring)
    }
}

fn ring_bounds(ring: &[[f64; 2]]) -> ([f64; 2], [f64; 2]) {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in ring {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

/// The world defects (all off by default: the world is then exactly the tidy one).
#[derive(Clone, Debug, Default)]
pub struct WorldFx {
    /// Kerb height overriding the ground's, and the driveways (dropped kerbs) per road side:
    /// `driveways[2 * road + (left as usize)]` = (centre station, half width).
    pub kerb: Option<f64>,
    pub driveways: Vec<Vec<(f64, f64)>>,
    /// Grass verge strip between kerb and sidewalk: width (m), present where the stretch noise
    /// along the station exceeds one half.
    pub verge_strip: Option<f64>,
    /// Rough verges (extra range noise and grass-blade returns).
    pub rough_verge: bool,
    pub islands: Vec<Island>,
    /// Concrete reflectance for sidewalks and bus bays (None: the tidy sidewalk).
    pub concrete: Option<f64>,
    pub bus_bays: Vec<Island>,
    /// Worn paint: (age range, bare share at age 1, reflectance loss at age 1).
    pub worn: Option<((f64, f64), f64, f64)>,
    /// Asphalt batches: (gain range, batch length).
    pub batches: Option<((f64, f64), f64)>,
}

/// A paved carriageway along an alignment, between `-right(s)` and `left(s)` (kerb lines).
#[derive(Clone, Debug)]
pub struct RoadSurface {
    pub align: Alignment,
    pub left: Profile,
    pub right: Profile,
    pub s_range: (f64, f64),
    /// Whether this road's centre line is a crown the camber falls away from.
    pub crown: bool,
    /// Lateral distance beyond which the cross fall stops (the outer carriageway edge).
    pub crown_cap: f64,
}

/// A rounded kerb corner between two perpendicular roads: the carriageway gains the square
/// `[0,R]²` (in the corner frame `origin + a·e1 + b·e2`) minus the disc of radius R centred at (R, R).
#[derive(Clone, Debug)]
pub struct Fillet {
    pub origin: [f64; 2],
    pub e1: [f64; 2],
    pub e2: [f64; 2],
    pub radius: f64,
}

impl Fillet {
    /// `Some(distance to the kerb arc)` when `p` is inside the corner square; negative = carriageway.
    fn kerb_distance(&self, p: [f64; 2]) -> Option<f64> {
        let q = [p[0] - self.origin[0], p[1] - self.origin[1]];
        let a = q[0] * self.e1[0] + q[1] * self.e1[1];
        let b = q[0] * self.e2[0] + q[1] * self.e2[1];
        let r = self.radius;
        if (0.0..=r).contains(&a) && (0.0..=r).contains(&b) { Some(r - super::geom::norm2(a - r, b - r)) } else { None }
    }
}

/// The base surface and cross-section constants.
#[derive(Clone, Debug)]
pub struct GroundParams {
    pub base_z: f64,
    /// Plane gradient (dz/dx, dz/dy).
    pub grade: [f64; 2],
    /// Vertical undulation along `undulation_dir` (unit vector): amplitude (m) and wavelength (m).
    pub undulation: (f64, f64),
    pub undulation_dir: [f64; 2],
    /// Carriageway cross fall, e.g. 0.02 (2 %).
    pub camber: f64,
    pub kerb_height: f64,
    pub sidewalk_width: f64,
    /// Sidewalk cross slope rising away from the kerb.
    pub sidewalk_slope: f64,
}

impl GroundParams {
    /// An upper bound of |∇z| on smooth parts, for safe ray-marching steps.
    fn lipschitz(&self) -> f64 {
        let und = 8.0 * self.undulation.0 / self.undulation.1.max(1.0);
        self.grade[0].hypot(self.grade[1]) + und + self.camber.max(self.sidewalk_slope) + 0.01
    }
}

/// A solid shape. Boxes are upright and rotated about z.
#[derive(Clone, Debug)]
pub enum Shape {
    Box {
        centre: [f64; 3],
        half: [f64; 3],
        yaw: f64,
    },
    /// A box with its yaw as (cos, sin); [`Object::new`] turns every `Box` into one.
    OrientedBox {
        centre: [f64; 3],
        half: [f64; 3],
        cos: f64,
        sin: f64,
    },
    Cylinder {
        centre: [f64; 2],
        radius: f64,
        z0: f64,
        z1: f64,
    },
    Ellipsoid {
        centre: [f64; 3],
        radii: [f64; 3],
    },
}

#[derive(Clone, Debug)]
pub struct Object {
    pub shape: Shape,
    pub reflectance: f64,
    /// Probability that a ray passes through without a return (foliage), 0 for solids.
    pub porosity: f64,
    /// Bounding sphere.
    pub bound_centre: [f64; 3],
    pub bound_radius: f64,
    /// Truth class of its returns in a defect scene (see [`super::defects::truth`]).
    pub truth: u8,
}

impl Object {
    pub fn new(shape: Shape, reflectance: f64, porosity: f64) -> Self {
        let shape = match shape {
            Shape::Box { centre, half, yaw } => Shape::OrientedBox { centre, half, cos: yaw.cos(), sin: yaw.sin() },
            other => other,
        };
        let (bound_centre, bound_radius) = match shape {
            Shape::Box { centre, half, .. } | Shape::OrientedBox { centre, half, .. } => {
                (centre, (half[0] * half[0] + half[1] * half[1] + half[2] * half[2]).sqrt())
            }
            Shape::Cylinder { centre, radius, z0, z1 } => {
                let h = 0.5 * (z1 - z0);
                ([centre[0], centre[1], z0 + h], radius.hypot(h))
            }
            Shape::Ellipsoid { centre, radii } => (centre, radii[0].max(radii[1]).max(radii[2])),
        };
        Object { shape, reflectance, porosity, bound_centre, bound_radius, truth: super::defects::truth::OTHER }
    }

    /// The object with truth class `code`.
    pub fn tagged(mut self, code: u8) -> Self {
        self.truth = code;
        self
    }

    /// Entry distance along the ray and the unit surface normal there.
    pub fn intersect(&self, o: [f64; 3], d: [f64; 3]) -> Option<(f64, [f64; 3])> {
        match self.shape {
            Shape::Box { centre, half, yaw } => {
                Object::new(Shape::Box { centre, half, yaw }, self.reflectance, 0.0).intersect(o, d)
            }
            Shape::OrientedBox { centre, half, cos: c, sin: s } => {
                let q = [o[0] - centre[0], o[1] - centre[1], o[2] - centre[2]];
                let lo = [c * q[0] + s * q[1], -s * q[0] + c * q[1], q[2]];
                let ld = [c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]];
                let (mut t0, mut t1, mut axis) = (f64::NEG_INFINITY, f64::INFINITY, 0usize);
                let mut sign = 1.0;
                for k in 0..3 {
                    if ld[k].abs() < 1e-12 {
                        if lo[k].abs() > half[k] {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / ld[k];
                    let (mut a, mut b) = ((-half[k] - lo[k]) * inv, (half[k] - lo[k]) * inv);
                    if a > b {
                        std::mem::swap(&mut a, &mut b);
                    }
                    if a > t0 {
                        t0 = a;
                        axis = k;
                        sign = -ld[k].signum();
                    }
                    t1 = t1.min(b);
                }
                if t0 > t1 || t0 <= 0.0 {
                    return None;
                }
                let mut ln = [0.0; 3];
                ln[axis] = sign;
                Some((t0, [c * ln[0] - s * ln[1], s * ln[0] + c * ln[1], ln[2]]))
            }
            Shape::Cylinder { centre, radius, z0, z1 } => {
                let q = [o[0] - centre[0], o[1] - centre[1]];
                let a = d[0] * d[0] + d[1] * d[1];
                if a < 1e-12 {
                    return None;
                }
                let b = q[0] * d[0] + q[1] * d[1];
                let cc = q[0] * q[0] + q[1] * q[1] - radius * radius;
                let disc = b * b - a * cc;
                if disc < 0.0 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / a;
                let z = o[2] + t * d[2];
                if t <= 0.0 || z < z0 || z > z1 {
                    return None;
                }
                let n = [(q[0] + t * d[0]) / radius, (q[1] + t * d[1]) / radius, 0.0];
                Some((t, n))
            }
            Shape::Ellipsoid { centre, radii } => {
                let q = [(o[0] - centre[0]) / radii[0], (o[1] - centre[1]) / radii[1], (o[2] - centre[2]) / radii[2]];
                let e = [d[0] / radii[0], d[1] / radii[1], d[2] / radii[2]];
                let a = e[0] * e[0] + e[1] * e[1] + e[2] * e[2];
                let b = q[0] * e[0] + q[1] * e[1] + q[2] * e[2];
                let cc = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] - 1.0;
                let disc = b * b - a * cc;
                if disc < 0.0 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / a;
                if t <= 0.0 {
                    return None;
                }
                let p = [q[0] + t * e[0], q[1] + t * e[1], q[2] + t * e[2]];
                let n = [p[0] / radii[0], p[1] / radii[1], p[2] / radii[2]];
                let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                Some((t, [n[0] / l, n[1] / l, n[2] / l]))
            }
        }
    }
}

/// Painted footprint shapes, in plan.
#[derive(Clone, Debug)]
pub enum PaintShape {
    /// A rectangle from `a` to `b` (centre line) with half width `half_width`.
    Stripe { a: [f64; 2], b: [f64; 2], half_width: f64 },
    /// A simple polygon (open ring).
    Polygon { ring: Vec<[f64; 2]> },
    /// A pixel glyph: `origin` is the bottom (near) edge centre; `along`/`across` unit vectors
    /// (across points to the reader's left); cells `cell` = (across, along) metres; `rows[0]` is the far row.
    Glyph { origin: [f64; 2], along: [f64; 2], across: [f64; 2], cell: (f64, f64), rows: Vec<Vec<bool>> },
}

impl PaintShape {
    fn contains(&self, p: [f64; 2]) -> bool {
        match self {
            PaintShape::Stripe { a, b, half_width } => {
                let d = [b[0] - a[0], b[1] - a[1]];
                let len = super::geom::norm2(d[0], d[1]);
                let v = [p[0] - a[0], p[1] - a[1]];
                let along = (v[0] * d[0] + v[1] * d[1]) / len;
                let across = (d[0] * v[1] - d[1] * v[0]) / len;
                (0.0..=len).contains(&along) && across.abs() <= *half_width
            }
            PaintShape::Polygon { ring } => point_in_ring(p, ring),
            PaintShape::Glyph { origin, along, across, cell, rows } => {
                let v = [p[0] - origin[0], p[1] - origin[1]];
                let a = v[0] * along[0] + v[1] * along[1];
                let c = v[0] * across[0] + v[1] * across[1];
                let (nr, nc) = (rows.len() as f64, rows[0].len() as f64);
                let col = ((nc * cell.0 * 0.5 - c) / cell.0).floor();
                let row = ((nr * cell.1 - a) / cell.1).floor();
                col >= 0.0 && row >= 0.0 && col < nc && row < nr && rows[row as usize][col as usize]
            }
        }
    }

    /// Plan bounding box (min, max).
    pub fn bounds(&self) -> ([f64; 2], [f64; 2]) {
        let pts: Vec<[f64; 2]> = match self {
            PaintShape::Stripe { a, b, half_width } => {
                let h = *half_width;
                vec![[a[0] - h, a[1] - h], [a[0] + h, a[1] + h], [b[0] - h, b[1] - h], [b[0] + h, b[1] + h]]
            }
            PaintShape::Polygon { ring } => ring.clone(),
            PaintShape::Glyph { origin, along, across, cell, rows } => {
                let h = rows.len() as f64 * cell.1;
                let w = rows[0].len() as f64 * cell.0 * 0.5;
                [(0.0, -w), (0.0, w), (h, -w), (h, w)]
                    .iter()
                    .map(|(a, c)| [origin[0] + a * along[0] + c * across[0], origin[1] + a * along[1] + c * across[1]])
                    .collect()
            }
        };
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for p in pts {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        (lo, hi)
    }
}

/// Even-odd point-in-polygon test.
pub fn point_in_ring(p: [f64; 2], ring: &[[f64; 2]]) -> bool {
    let mut inside = false;
    let mut j = ring.len() - 1;
    for i in 0..ring.len() {
        let (a, b) = (ring[i], ring[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0] {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// One painted element of a truth feature.
#[derive(Clone, Debug)]
pub struct Paint {
    pub shape: PaintShape,
    pub class: MarkingClass,
    /// Index of the truth feature it belongs to (also its wear-noise seed).
    pub feature: u32,
    /// Fresh paint reflectance (white ≈ 0.6–0.8, yellow ≈ 0.35–0.5).
    pub reflectance: f64,
    /// Visible-light albedo (R, G, B) for the simulated camera colour.
    pub rgb: [f64; 3],
}

/// Uniform grid over the paint bounding boxes (compressed rows), so a ground hit tests a handful of shapes.
#[derive(Clone, Debug, Default)]
struct PaintGrid {
    min: [f64; 2],
    cell: f64,
    dims: [usize; 2],
    starts: Vec<u32>,
    items: Vec<u32>,
}

impl PaintGrid {
    fn build(paints: &[Paint]) -> Self {
        if paints.is_empty() {
            return PaintGrid { cell: 1.0, dims: [1, 1], starts: vec![0, 0], ..Default::default() };
        }
        let cell = 2.0;
        let bounds: Vec<_> = paints.iter().map(|p| p.shape.bounds()).collect();
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for (a, b) in &bounds {
            for k in 0..2 {
                lo[k] = lo[k].min(a[k]);
                hi[k] = hi[k].max(b[k]);
            }
        }
        let dims = [((hi[0] - lo[0]) / cell) as usize + 1, ((hi[1] - lo[1]) / cell) as usize + 1];
        let range = |(a, b): &([f64; 2], [f64; 2])| {
            let x0 = ((a[0] - lo[0]) / cell) as usize;
            let y0 = ((a[1] - lo[1]) / cell) as usize;
            let x1 = (((b[0] - lo[0]) / cell) as usize).min(dims[0] - 1);
            let y1 = (((b[1] - lo[1]) / cell) as usize).min(dims[1] - 1);
            (x0, x1, y0, y1)
        };
        let mut counts = vec![0u32; dims[0] * dims[1] + 1];
        for bb in &bounds {
            let (x0, x1, y0, y1) = range(bb);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    counts[y * dims[0] + x + 1] += 1;
                }
            }
        }
        for i in 1..counts.len() {
            counts[i] += counts[i - 1];
        }
        let mut fill = counts.clone();
        let mut items = vec![0u32; *counts.last().unwrap() as usize];
        for (i, bb) in bounds.iter().enumerate() {
            let (x0, x1, y0, y1) = range(bb);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let c = y * dims[0] + x;
                    items[fill[c] as usize] = i as u32;
                    fill[c] += 1;
                }
            }
        }
        PaintGrid { min: lo, cell, dims, starts: counts, items }
    }

    fn candidates(&self, p: [f64; 2]) -> &[u32] {
        let fx = (p[0] - self.min[0]) / self.cell;
        let fy = (p[1] - self.min[1]) / self.cell;
        if fx < 0.0 || fy < 0.0 || fx >= self.dims[0] as f64 || fy >= self.dims[1] as f64 {
            return &[];
        }
        let c = fy as usize * self.dims[0] + fx as usize;
        &self.items[self.starts[c] as usize..self.starts[c + 1] as usize]
    }
}

/// What a ray hit.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f64,
    /// Truth class code (2 ground, 1 object/kerb face, 64+ paint).
    pub class: u8,
    pub reflectance: f64,
    /// |cos| of the incidence angle.
    pub cos_incidence: f64,
    /// Retro-reflective surface (road paint with glass beads): weak angle dependence.
    pub retro: bool,
    /// Visible-light albedo (R, G, B) of the surface, for the simulated camera colour.
    pub rgb: [f64; 3],
    /// Truth class of a defect scene (see [`super::defects::truth`]) and the paint's truth
    /// feature index + 1 (0: not paint).
    pub truth: u8,
    pub instance: u32,
    /// Extra range noise σ (m) of a rough surface (0 on smooth ones).
    pub rough: f64,
}

/// Camera albedo of a grey surface of laser reflectance `r`: asphalt and concrete look lighter in
/// daylight than their near-infrared return suggests, and slightly blue-grey.
fn grey(r: f64) -> [f64; 3] {
    let v = (2.4 * r).clamp(0.0, 0.9);
    [v, v, (1.04 * v).min(0.92)]
}

pub struct World {
    pub roads: Vec<RoadSurface>,
    pub fillets: Vec<Fillet>,
    pub ground: GroundParams,
    pub objects: Vec<Object>,
    pub paints: Vec<Paint>,
    pub seed: u64,
    pub fx: WorldFx,
    grid: PaintGrid,
    lipschitz: f64,
}

/// Ground height, surface type and whether the point is just behind a kerb line (for faces).
#[derive(Clone, Copy, Debug)]
pub struct GroundSample {
    pub z: f64,
    pub surface: Surface,
}

impl World {
    pub fn new(
        roads: Vec<RoadSurface>,
        fillets: Vec<Fillet>,
        ground: GroundParams,
        objects: Vec<Object>,
        paints: Vec<Paint>,
        seed: u64,
    ) -> Self {
        let grid = PaintGrid::build(&paints);
        let lipschitz = ground.lipschitz();
        World { roads, fillets, ground, objects, paints, seed, fx: WorldFx::default(), grid, lipschitz }
    }

    /// The graded base surface (no camber, no kerbs).
    pub fn base_z(&self, p: [f64; 2]) -> f64 {
        let g = &self.ground;
        let along = p[0] * g.undulation_dir[0] + p[1] * g.undulation_dir[1];
        // A C¹ parabolic wave (sine-like, no libm call: this runs for every march step).
        let u = 2.0 * (along / g.undulation.1.max(1.0)).rem_euclid(1.0) - 1.0;
        g.base_z + g.grade[0] * p[0] + g.grade[1] * p[1] + g.undulation.0 * 4.0 * u * (1.0 - u.abs())
    }

    pub fn ground_at(&self, p: [f64; 2]) -> GroundSample {
        let mut crown = f64::INFINITY;
        let mut crown_raw = f64::INFINITY;
        let mut crown_cap = f64::INFINITY;
        let mut inside = false;
        let mut edge = f64::INFINITY;
        // The road, station and side of the nearest kerb line (defects only).
        let mut edge_at = (usize::MAX, 0.0, false);
        for (ri, r) in self.roads.iter().enumerate() {
            let (s, d) = r.align.project(p);
            if r.crown {
                crown = crown.min(d.abs().min(r.crown_cap));
                if d.abs() < crown_raw {
                    crown_raw = d.abs();
                    crown_cap = r.crown_cap;
                }
            }
            if s >= r.s_range.0 && s <= r.s_range.1 {
                let (l, rt) = (r.left.at(s), r.right.at(s));
                let out = if d > l {
                    d - l
                } else if d < -rt {
                    -rt - d
                } else {
                    0.0
                };
                if out == 0.0 {
                    inside = true;
                }
                if out < edge {
                    edge_at = (ri, s, d > 0.0);
                }
                edge = edge.min(out);
            }
        }
        for f in &self.fillets {
            if let Some(k) = f.kerb_distance(p) {
                if k < 0.0 {
                    inside = true;
                } else {
                    edge = k;
                    edge_at.0 = usize::MAX;
                }
            }
        }
        if !crown.is_finite() {
            crown = 0.0;
        }
        let g = &self.ground;
        let base = self.base_z(p);
        if inside {
            let z = base - g.camber * crown;
            for isl in &self.fx.islands {
                if isl.contains(p) {
                    return GroundSample { z: z + isl.height, surface: Surface::Island };
                }
            }
            if self.fx.bus_bays.iter().any(|b| b.contains(p)) {
                return GroundSample { z, surface: Surface::BusBay };
            }
            return GroundSample { z, surface: Surface::Carriageway };
        }
        // Behind the kerb line: the kerb step, then a sidewalk rising gently away from the road.
        let edge = if edge.is_finite() { edge } else { g.sidewalk_width };
        let edge_crown = if crown_raw.is_finite() { (crown_raw - edge).max(0.0).min(crown_cap) } else { 0.0 };
        let road_edge = base - g.camber * edge_crown;
        if self.fx.kerb.is_none() && self.fx.verge_strip.is_none() {
            let z = road_edge + g.kerb_height + g.sidewalk_slope * edge.min(g.sidewalk_width);
            let surface = if edge < g.sidewalk_width { Surface::Sidewalk } else { Surface::Verge };
            return GroundSample { z, surface };
        }
        let mut kerb = self.fx.kerb.unwrap_or(g.kerb_height);
        let (ri, s, left) = edge_at;
        if ri != usize::MAX
            && let Some(ways) = self.fx.driveways.get(2 * ri + left as usize)
        {
            // A dropped kerb (2 cm) across the driveway, ramped over 1 m at both ends, and the
            // sidewalk falling to it over its first 1.5 m.
            for &(c, hw) in ways {
                let u = (s - c).abs();
                if u < hw + 1.0 {
                    let drop = ((u - hw).max(0.0)).min(1.0);
                    let low = 0.02 + (kerb - 0.02) * drop;
                    let blend = (edge / 1.5).min(1.0);
                    kerb = low + (kerb - low) * blend;
                    break;
                }
            }
        }
        let mut sidewalk = g.sidewalk_width;
        let mut strip = 0.0;
        if let Some(w) = self.fx.verge_strip
            && ri != usize::MAX
            && value_noise(s, ri as f64 * 37.0 + left as u8 as f64 * 11.0, 40.0, self.seed ^ 0x7E26E) > 0.5
        {
            strip = w;
            sidewalk += w;
        }
        let z = road_edge + kerb + g.sidewalk_slope * edge.min(sidewalk);
        let surface = if edge < strip {
            Surface::Verge
        } else if edge < sidewalk {
            Surface::Sidewalk
        } else {
            Surface::Verge
        };
        GroundSample { z, surface }
    }

    /// First ground hit along the ray within `t_max`: (distance, sample, hit a kerb face).
    /// `t_start`: a distance up to which the ray is known to stay above the ground (0 when unknown);
    /// if that turns out wrong the march restarts from the origin.
    pub fn ground_ray(&self, o: [f64; 3], d: [f64; 3], t_max: f64, t_start: f64) -> Option<(f64, GroundSample, bool)> {
        if d[2] > -1e-4 {
            return None;
        }
        if t_start > 0.0 {
            let p = [o[0] + t_start * d[0], o[1] + t_start * d[1]];
            if o[2] + t_start * d[2] - self.ground_at(p).z > 0.0 {
                return self.march(o, d, t_max, t_start);
            }
        }
        self.march(o, d, t_max, 0.0)
    }

    fn march(&self, o: [f64; 3], d: [f64; 3], t_max: f64, t0: f64) -> Option<(f64, GroundSample, bool)> {
        let dxy = super::geom::norm2(d[0], d[1]);
        let rate = -d[2] + self.lipschitz * dxy;
        let f_at = |t: f64| {
            let g = self.ground_at([o[0] + t * d[0], o[1] + t * d[1]]);
            (o[2] + t * d[2] - g.z, g)
        };
        let (mut t_prev, mut t) = (t0, t0);
        for _ in 0..200 {
            let (f, g) = f_at(t);
            if f < 0.0 {
                return Some(self.refine(&f_at, t_prev, t));
            }
            if f < 5e-4 {
                return Some((t, g, false));
            }
            t_prev = t;
            t += f / rate;
            if t > t_max {
                return None;
            }
        }
        None
    }

    /// Finds the surface crossing in [a, b] (f(a) > 0 > f(b)): secant first (smooth ground), then
    /// bisection; an interval that shrinks without f reaching 0 is a kerb face.
    fn refine(&self, f_at: &impl Fn(f64) -> (f64, GroundSample), mut a: f64, mut b: f64) -> (f64, GroundSample, bool) {
        let (mut fa, _) = f_at(a);
        let (mut fb, _) = f_at(b);
        for _ in 0..3 {
            let t = a + (b - a) * fa / (fa - fb);
            let (f, g) = f_at(t);
            if f.abs() < 5e-4 {
                return (t, g, false);
            }
            if f > 0.0 {
                a = t;
                fa = f;
            } else {
                b = t;
                fb = f;
            }
        }
        while b - a > 5e-4 {
            let m = 0.5 * (a + b);
            let (f, _) = f_at(m);
            if f >= 0.0 {
                a = m;
                fa = f;
            } else {
                b = m;
            }
        }
        let (_, g) = f_at(a);
        (a, g, fa > 2e-3)
    }

    /// The paint at plan point `p`, if any.
    pub fn paint_at(&self, p: [f64; 2]) -> Option<&Paint> {
        self.grid.candidates(p).iter().map(|&i| &self.paints[i as usize]).find(|pt| pt.shape.contains(p))
    }

    /// Paint age (0 fresh .. 1 old) of truth feature `feature`, when paint wears (defect `worn-paint`).
    pub fn paint_age(&self, feature: u32) -> Option<f64> {
        self.fx.worn.map(|((lo, hi), _, _)| lo + (hi - lo) * super::geom::hash01(feature as i64, 0, self.seed ^ 0xA6E))
    }

    /// Asphalt batch gain at `p` (defect `intensity`): patches of one batch, `length` across,
    /// with sharp joints between them.
    fn batch(&self, p: [f64; 2]) -> f64 {
        match self.fx.batches {
            None => 1.0,
            Some(((lo, hi), length)) => {
                let h = super::geom::hash01(
                    (p[0] / length).floor() as i64,
                    (p[1] / length).floor() as i64,
                    self.seed ^ 0xBA7C,
                );
                lo + (hi - lo) * h
            }
        }
    }

    /// Concrete at `p` of base reflectance `r`: slabs (1.5-2 m, each its own shade), dark joints,
    /// a fine texture.
    fn concrete(&self, p: [f64; 2], r: f64, rng: &mut SplitMix64) -> f64 {
        let slab = 1.75;
        let (fx, fy) = (p[0] / slab, p[1] / slab);
        let shade = 0.88 + 0.24 * super::geom::hash01(fx.floor() as i64, fy.floor() as i64, self.seed ^ 0xC0C);
        let joint = (fx - fx.round()).abs() < 0.012 || (fy - fy.round()).abs() < 0.012;
        let tex = 1.0 + 0.15 * (value_noise(p[0], p[1], 0.06, self.seed ^ 0xC0D) - 0.5);
        r * shade * tex * if joint { 0.55 } else { 1.0 } * (1.0 + 0.06 * rng.normal())
    }

    /// Ground-surface reflectance at `p` (asphalt texture, concrete, grass) and paint (with wear):
    /// (class, reflectance, retro, rgb, truth class, paint instance).
    fn ground_material(
        &self,
        p: [f64; 2],
        surface: Surface,
        rng: &mut SplitMix64,
    ) -> (u8, f64, bool, [f64; 3], u8, u32) {
        use super::defects::truth as t;
        let asphalt = || {
            // Aggregate texture (~0.3 m), patch repairs and tyre polish (~4 m).
            let a = 0.115
                + 0.05 * (value_noise(p[0], p[1], 0.3, self.seed ^ 11) - 0.5)
                + 0.04 * (value_noise(p[0], p[1], 4.0, self.seed ^ 12) - 0.5);
            if self.fx.batches.is_some() { a * self.batch(p) } else { a }
        };
        match surface {
            Surface::Carriageway | Surface::BusBay => {
                let road = |rng: &mut SplitMix64| {
                    if surface == Surface::BusBay {
                        let r = self.concrete(p, self.fx.concrete.unwrap_or(0.3), rng);
                        (2, r, false, grey(r), t::ROAD, 0)
                    } else {
                        let a = asphalt() * (1.0 + 0.1 * rng.normal());
                        (2, a, false, grey(a), t::ROAD, 0)
                    }
                };
                if let Some(paint) = self.paint_at(p) {
                    let fseed = self.seed ^ ((paint.feature as u64) << 20);
                    // Worn patches (a few % of the area) and small flaked-off bits.
                    let wear = value_noise(p[0], p[1], 0.5, fseed);
                    let flake = value_noise(p[0], p[1], 0.04, fseed ^ 7);
                    if flake < 0.06 {
                        let a = asphalt();
                        return (2, a, false, grey(a), t::ROAD, 0);
                    }
                    let mut factor = if wear < 0.15 { 0.45 + 2.0 * wear } else { 1.0 };
                    if let Some(((lo, hi), bare_max, dim_max)) = self.fx.worn {
                        // This marking's age: bare patches grow and the paint dims with it.
                        let _ = (lo, hi);
                        let age = self.paint_age(paint.feature).unwrap_or(0.0);
                        let bare = value_noise(p[0], p[1], 0.22, fseed ^ 0xBA2E);
                        if bare < bare_max * age {
                            return road(rng);
                        }
                        factor *= 1.0 - dim_max * age;
                    }
                    // Worn paint shows the asphalt through it, in colour as in reflectance.
                    let under = grey(asphalt());
                    let rgb = std::array::from_fn(|k| factor * paint.rgb[k] + (1.0 - factor) * under[k]);
                    return (
                        crate::model::cloud::class::MARKING_BASE + paint.class.index(),
                        paint.reflectance * factor,
                        true,
                        rgb,
                        t::PAINT,
                        paint.feature + 1,
                    );
                }
                road(rng)
            }
            Surface::Sidewalk => {
                let r = 0.25 + 0.04 * (value_noise(p[0], p[1], 0.5, self.seed ^ 13) - 0.5);
                let r = match self.fx.concrete {
                    Some(c) => self.concrete(p, c * r / 0.25, rng),
                    None => r,
                };
                (2, r, false, grey(r), t::GROUND, 0)
            }
            Surface::Island => {
                let r = self.concrete(p, self.fx.concrete.unwrap_or(0.3), rng);
                (2, r, false, grey(r), t::GROUND, 0)
            }
            Surface::Verge => {
                let r = 0.3 + 0.15 * (value_noise(p[0], p[1], 0.8, self.seed ^ 14) - 0.5);
                // Grass: green in the camera, whatever its near-infrared return.
                (2, r, false, [0.6 * r, r, 0.4 * r], t::GROUND, 0)
            }
        }
    }

    /// Casts one ray against the objects in `candidates` and the ground.
    /// `ground_from`: see [`World::ground_ray`].
    pub fn cast(
        &self,
        o: [f64; 3],
        d: [f64; 3],
        t_max: f64,
        ground_from: f64,
        candidates: &[u32],
        rng: &mut SplitMix64,
    ) -> Option<Hit> {
        let mut best: Option<(f64, [f64; 3], &Object)> = None;
        for &i in candidates {
            let obj = &self.objects[i as usize];
            if let Some((t, n)) = obj.intersect(o, d)
                && t < t_max
                && best.as_ref().is_none_or(|b| t < b.0)
            {
                if obj.porosity > 0.0 {
                    // Foliage: either pass through, or return from a leaf somewhat inside.
                    if rng.chance(obj.porosity) {
                        continue;
                    }
                    let depth = -0.4 * rng.uniform().max(1e-9).ln();
                    best = Some((t + depth.min(1.5), n, obj));
                } else {
                    best = Some((t, n, obj));
                }
            }
        }
        let limit = best.as_ref().map_or(t_max, |b| b.0);
        if let Some((t, g, face)) = self.ground_ray(o, d, limit, ground_from.min(limit)) {
            let p = [o[0] + t * d[0], o[1] + t * d[1]];
            if face {
                // Kerb face: vertical, facing the road; concrete.
                let cos = (1.0 - d[2] * d[2]).sqrt() * 0.8;
                return Some(Hit {
                    t,
                    class: 1,
                    reflectance: 0.3,
                    cos_incidence: cos,
                    retro: false,
                    rgb: grey(0.3),
                    truth: super::defects::truth::GROUND,
                    instance: 0,
                    rough: 0.0,
                });
            }
            let (class, reflectance, retro, rgb, truth, instance) = self.ground_material(p, g.surface, rng);
            let rough = if self.fx.rough_verge && g.surface == Surface::Verge { 0.025 } else { 0.0 };
            return Some(Hit { t, class, reflectance, cos_incidence: -d[2], retro, rgb, truth, instance, rough });
        }
        best.map(|(t, n, obj)| {
            let cos = (n[0] * d[0] + n[1] * d[1] + n[2] * d[2]).abs();
            let tex = 1.0 + 0.15 * (hash_noise(o, d, t) - 0.5);
            let reflectance = obj.reflectance * tex;
            Hit {
                t,
                class: 1,
                reflectance,
                cos_incidence: cos.max(0.05),
                retro: false,
                rgb: grey(reflectance),
                truth: obj.truth,
                instance: 0,
                rough: 0.0,
            }
        })
    }
}

/// Cheap position hash in [0,1) for object surface texture.
fn hash_noise(o: [f64; 3], d: [f64; 3], t: f64) -> f64 {
    let p = [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]];
    super::geom::hash01((p[0] * 10.0) as i64 ^ ((p[2] * 10.0) as i64) << 20, (p[1] * 10.0) as i64, 99)
}
