//! World defects: what real streets and real scanners do that a tidy synthetic street does not
//! (noise below and above the surface, kerbs, driveways, islands, verges, concrete, worn paint,
//! intensity fields, parked cars, other crossing styles and paint sizes). Each is a switch with a
//! realistic range; the value a scene uses is drawn from the range with the scene's seed, from a
//! stream of its own per defect, so switching one defect leaves every other one as it was.
//!
//! The 3 original presets default to all off (their files stay byte-identical to what they were);
//! `mixed` defaults to all on. A preset name switches them with modifiers: `+defects` (all on),
//! `+no-defects` (all off), `+NAME` / `+no-NAME` (one), applied left to right.
use super::geom::SplitMix64;

/// One defect's name, summary and accessor.
pub struct DefectInfo {
    pub name: &'static str,
    pub summary: &'static str,
}

pub static DEFECTS: [DefectInfo; 11] = [
    DefectInfo {
        name: "below-noise",
        summary: "multipath echoes 0.3-3 m below the surface, 0.1-0.5 % of the points (truth class 7)",
    },
    DefectInfo {
        name: "air-noise",
        summary: "isolated echoes in the air (birds, dust, rain), 0.05-0.3 % of the points (truth class 18)",
    },
    DefectInfo {
        name: "kerbs",
        summary: "kerbs 6-15 cm high with kerb-face returns, dropped-kerb driveways every 20-70 m",
    },
    DefectInfo {
        name: "verges",
        summary: "rough grass verge strips 0.8-2.5 m wide between kerb and sidewalk on some stretches",
    },
    DefectInfo {
        name: "islands",
        summary: "raised traffic islands in the carriageway (where the preset has one: mixed)",
    },
    DefectInfo {
        name: "concrete",
        summary: "concrete sidewalks (slabs, joints) and concrete bus bays in the carriageway: brighter than asphalt, nearer paint",
    },
    DefectInfo {
        name: "worn-paint",
        summary: "a paint age per marking: bare patches (up to 45 % missing) and dimmer paint (up to -50 %)",
    },
    DefectInfo {
        name: "intensity",
        summary: "asphalt batches along the road (±25 %), per-scan-line gain noise, stronger range and incidence fall-off",
    },
    DefectInfo {
        name: "parked-cars",
        summary: "rows of parked cars along the kerbs (body and cabin returns, shadows on the road behind them)",
    },
    DefectInfo {
        name: "crossings",
        summary: "other crossing styles: Italian zebra (0.5 m stripes parallel to traffic), ladder with border bars, TW diagonal zebra",
    },
    DefectInfo {
        name: "paint-sizes",
        summary: "other paint sizes: lane lines 10-15 cm, dash standards 3/4.5, 4/6, 4.5/7.5 m, arrows and glyphs scaled 0.7-1.3",
    },
];

/// Which defects are on, and the ranges their values are drawn from.
#[derive(Clone, Debug, PartialEq)]
pub struct Defects {
    pub on: [bool; 11],
    pub ranges: DefectRanges,
}

/// The realistic range of each defect's parameters (value drawn per scene with the seed).
#[derive(Clone, Debug, PartialEq)]
pub struct DefectRanges {
    /// Share of echoes replaced by a multipath echo below the surface.
    pub below_noise_rate: (f64, f64),
    /// Depth of those echoes below the surface (m).
    pub below_noise_depth: (f64, f64),
    /// Share of pulses that return an isolated echo from the air.
    pub air_noise_rate: (f64, f64),
    /// Kerb height (m).
    pub kerb_height: (f64, f64),
    /// Distance between driveways along a kerb (m) and driveway width (m).
    pub driveway_spacing: (f64, f64),
    pub driveway_width: (f64, f64),
    /// Grass verge strip width (m).
    pub verge_width: (f64, f64),
    /// Concrete laser reflectance (asphalt ≈ 0.115, white paint 0.6-0.8).
    pub concrete_reflectance: (f64, f64),
    /// Paint age of one marking (0 fresh .. 1 old).
    pub paint_age: (f64, f64),
    /// Share of paint missing at age 1, and reflectance loss at age 1.
    pub worn_bare_max: f64,
    pub worn_dim_max: f64,
    /// Asphalt batch gain and batch length (m).
    pub batch_gain: (f64, f64),
    pub batch_length: (f64, f64),
    /// σ of the per-scan-line gain.
    pub line_gain_sigma: (f64, f64),
    /// Range (m) at which the intensity has fallen to half.
    pub range_half: (f64, f64),
    /// Exponent of cos(incidence) for diffuse surfaces.
    pub incidence_exponent: (f64, f64),
    /// Share of parking places taken.
    pub park_share: (f64, f64),
    /// Lane-line width (m) and arrow/glyph scale.
    pub line_width: (f64, f64),
    pub symbol_scale: (f64, f64),
    /// Crossing stripe length (m).
    pub stripe_length: (f64, f64),
}

impl Default for DefectRanges {
    fn default() -> Self {
        DefectRanges {
            below_noise_rate: (0.001, 0.005),
            below_noise_depth: (0.3, 3.0),
            air_noise_rate: (0.0005, 0.003),
            kerb_height: (0.06, 0.15),
            driveway_spacing: (20.0, 70.0),
            driveway_width: (3.0, 6.0),
            verge_width: (0.8, 2.5),
            concrete_reflectance: (0.22, 0.38),
            paint_age: (0.0, 1.0),
            worn_bare_max: 0.45,
            worn_dim_max: 0.5,
            batch_gain: (0.75, 1.3),
            batch_length: (30.0, 120.0),
            line_gain_sigma: (0.02, 0.08),
            range_half: (12.0, 25.0),
            incidence_exponent: (1.0, 1.6),
            park_share: (0.5, 0.9),
            line_width: (0.10, 0.15),
            symbol_scale: (0.7, 1.3),
            stripe_length: (2.5, 4.0),
        }
    }
}

/// Index of each defect in [`Defects::on`].
pub mod id {
    pub const BELOW_NOISE: usize = 0;
    pub const AIR_NOISE: usize = 1;
    pub const KERBS: usize = 2;
    pub const VERGES: usize = 3;
    pub const ISLANDS: usize = 4;
    pub const CONCRETE: usize = 5;
    pub const WORN_PAINT: usize = 6;
    pub const INTENSITY: usize = 7;
    pub const PARKED_CARS: usize = 8;
    pub const CROSSINGS: usize = 9;
    pub const PAINT_SIZES: usize = 10;
}

impl Defects {
    pub fn none() -> Self {
        Defects { on: [false; 11], ranges: DefectRanges::default() }
    }
    pub fn all() -> Self {
        Defects { on: [true; 11], ranges: DefectRanges::default() }
    }
    pub fn any(&self) -> bool {
        self.on.iter().any(|b| *b)
    }
    pub fn is_on(&self, defect: usize) -> bool {
        self.on[defect]
    }
    /// Switches one defect by name; false when the name is unknown.
    pub fn set(&mut self, name: &str, on: bool) -> bool {
        match DEFECTS.iter().position(|d| d.name == name) {
            Some(i) => {
                self.on[i] = on;
                true
            }
            None => false,
        }
    }
    /// Applies one modifier (`defects`, `no-defects`, `NAME`, `no-NAME`); false when unknown.
    pub fn apply(&mut self, modifier: &str) -> bool {
        match modifier {
            "defects" | "all-defects" => {
                self.on = [true; 11];
                true
            }
            "no-defects" => {
                self.on = [false; 11];
                true
            }
            m => match m.strip_prefix("no-") {
                Some(name) => self.set(name, false),
                None => self.set(m, true),
            },
        }
    }
    /// The names of the defects that are on.
    pub fn names(&self) -> Vec<&'static str> {
        DEFECTS.iter().zip(self.on).filter(|(_, on)| *on).map(|(d, _)| d.name).collect()
    }
    /// A generator for defect `defect`'s draws in scene `seed`.
    pub fn rng(seed: u64, defect: usize) -> SplitMix64 {
        SplitMix64::stream(seed, 0xDEF0_0000 + defect as u64)
    }
    /// Draws one value from `range` with `rng`.
    pub fn draw(rng: &mut SplitMix64, range: (f64, f64)) -> f64 {
        rng.range(range.0, range.1)
    }
}

/// Truth classes written to the LAS `classification` of a defect scene (the codes of the
/// independent simulator's surveys).
pub mod truth {
    pub const GROUND: u8 = 2;
    pub const VEGETATION: u8 = 5;
    pub const FACADE: u8 = 6;
    pub const LOW_NOISE: u8 = 7;
    pub const ROAD: u8 = 11;
    pub const HIGH_NOISE: u8 = 18;
    pub const POLE: u8 = 64;
    pub const SIGN: u8 = 65;
    pub const CAR: u8 = 66;
    pub const PAINT: u8 = 67;
    pub const TRAFFIC_LIGHT: u8 = 68;
    pub const FENCE: u8 = 69;
    /// An object of no particular class.
    pub const OTHER: u8 = 1;
}

/// Switches the world and scanner defects of `d` on in a laid-out preset: noise, intensity
/// fields, kerbs and driveways, verges, concrete sidewalks and a bus bay, worn paint and rows of
/// parked cars. (Crossing styles and paint sizes are laid out by the preset itself; islands
/// where the preset places them.) Nothing changes when no defect is on.
pub fn apply(layout: &mut super::presets::Layout, d: &Defects, seed: u64) {
    use super::world::{Island, Surface};
    if !d.any() {
        return;
    }
    let r = &d.ranges;
    let draw = |defect: usize, k: u64, range: (f64, f64)| {
        let mut g = SplitMix64::stream(seed, 0xDEF0_0000 + defect as u64 + (k << 8));
        g.range(range.0, range.1)
    };
    layout.scan.fx.truth = true;
    if d.is_on(id::BELOW_NOISE) {
        layout.scan.fx.below = Some((draw(id::BELOW_NOISE, 0, r.below_noise_rate), r.below_noise_depth));
    }
    if d.is_on(id::AIR_NOISE) {
        layout.scan.fx.air = Some(draw(id::AIR_NOISE, 0, r.air_noise_rate));
    }
    if d.is_on(id::INTENSITY) {
        layout.scan.fx.line_gain_sigma = Some(draw(id::INTENSITY, 0, r.line_gain_sigma));
        layout.scan.fx.falloff =
            Some((draw(id::INTENSITY, 1, r.range_half), draw(id::INTENSITY, 2, r.incidence_exponent)));
        layout.world.fx.batches = Some((r.batch_gain, draw(id::INTENSITY, 3, r.batch_length)));
    }
    let world = &mut layout.world;
    if d.is_on(id::KERBS) {
        world.fx.kerb = Some(draw(id::KERBS, 0, r.kerb_height));
        let mut g = Defects::rng(seed, id::KERBS);
        world.fx.driveways = Vec::new();
        for road in &world.roads {
            for _left in [false, true] {
                let mut ways = Vec::new();
                let mut s = road.s_range.0 + g.range(0.0, r.driveway_spacing.1);
                while s < road.s_range.1 {
                    ways.push((s, 0.5 * g.range(r.driveway_width.0, r.driveway_width.1)));
                    s += g.range(r.driveway_spacing.0, r.driveway_spacing.1);
                }
                world.fx.driveways.push(ways);
            }
        }
    }
    if d.is_on(id::VERGES) {
        world.fx.verge_strip = Some(draw(id::VERGES, 0, r.verge_width));
        world.fx.rough_verge = true;
    }
    if d.is_on(id::WORN_PAINT) {
        world.fx.worn = Some((r.paint_age, r.worn_bare_max, r.worn_dim_max));
    }
    if !d.is_on(id::ISLANDS) {
        world.fx.islands.clear();
    }
    // Paint a car or a bus bay must keep clear of (crossings, stop lines), as plan boxes.
    let keep_clear: Vec<([f64; 2], [f64; 2])> = world
        .paints
        .iter()
        .filter(|p| matches!(p.class, crate::model::MarkingClass::CrosswalkLine | crate::model::MarkingClass::StopLine))
        .map(|p| p.shape.bounds())
        .collect();
    let clear_of = |c: [f64; 2], margin: f64| {
        keep_clear.iter().all(|(lo, hi)| {
            c[0] < lo[0] - margin || c[0] > hi[0] + margin || c[1] < lo[1] - margin || c[1] > hi[1] + margin
        })
    };
    let drive = &layout.drive;
    let off_track = |c: [f64; 2], margin: f64| {
        let (s, dd) = drive.path.project(c);
        (dd - drive.lane_offset.at(s)).abs() > margin
    };
    if d.is_on(id::CONCRETE) {
        world.fx.concrete = Some(draw(id::CONCRETE, 0, r.concrete_reflectance));
        // One concrete bus bay, 3 m wide and 18 m long, against the kerb right of the drive.
        let mut g = Defects::rng(seed, id::CONCRETE);
        let road = world.roads[0].clone();
        for _ in 0..40 {
            let s0 = g.range(drive.s_start + 20.0, (drive.s_end - 40.0).max(drive.s_start + 21.0));
            let hw = road.right.at(s0);
            let mid = road.align.offset_point(s0 + 9.0, -(hw - 1.5));
            if hw < 6.0 || !clear_of(mid, 12.0) || !off_track(mid, 2.0) {
                continue;
            }
            let ring = vec![
                road.align.offset_point(s0, -hw - 0.01),
                road.align.offset_point(s0 + 18.0, -hw - 0.01),
                road.align.offset_point(s0 + 18.0, -(hw - 3.0)),
                road.align.offset_point(s0, -(hw - 3.0)),
            ];
            world.fx.bus_bays.push(Island::new(ring, 0.0, false));
            break;
        }
    }
    if d.is_on(id::PARKED_CARS) {
        let mut g = Defects::rng(seed, id::PARKED_CARS);
        let share = g.range(r.park_share.0, r.park_share.1);
        let mut cars: Vec<[f64; 2]> = world
            .objects
            .iter()
            .filter(|o| o.truth == truth::CAR)
            .map(|o| [o.bound_centre[0], o.bound_centre[1]])
            .collect();
        let mut new = Vec::new();
        for (i, road) in world.roads.iter().enumerate() {
            for side in [-1.0f64, 1.0] {
                let mut s = road.s_range.0 + g.range(0.0, 5.0);
                while s < road.s_range.1 - 5.0 {
                    let len = g.range(4.2, 4.9);
                    let take = g.chance(share);
                    let (body, jitter, gap) = (g.range(0.05, 0.6), g.range(-0.1, 0.1), g.range(0.8, 5.0));
                    let sc = s + 0.5 * len;
                    s += len + gap;
                    if !take {
                        continue;
                    }
                    let hw = if side > 0.0 { road.left.at(sc) } else { road.right.at(sc) };
                    if hw < 5.0 {
                        continue;
                    }
                    let dd = side * (hw - 1.15 + jitter);
                    let c = road.align.offset_point(sc, dd);
                    let (_, h) = road.align.eval(sc);
                    let corners = [-0.5 * len - 0.5, 0.5 * len + 0.5].map(|a| {
                        [-1.0, 1.0].map(|b| [c[0] + a * h.cos() - b * h.sin(), c[1] + a * h.sin() + b * h.cos()])
                    });
                    let on_road = corners.iter().flatten().all(|p| world.ground_at(*p).surface == Surface::Carriageway);
                    let other_road = world.roads.iter().enumerate().any(|(j, o)| {
                        if j == i {
                            return false;
                        }
                        let (s2, d2) = o.align.project(c);
                        s2 >= o.s_range.0 && s2 <= o.s_range.1 && d2.abs() < o.left.at(s2).max(o.right.at(s2)) + 4.0
                    });
                    let driveway = world
                        .fx
                        .driveways
                        .get(2 * i + (side > 0.0) as usize)
                        .is_some_and(|w| w.iter().any(|&(wc, whw)| (sc - wc).abs() < whw + 0.5 * len + 1.0));
                    let free = cars.iter().all(|q| (q[0] - c[0]).hypot(q[1] - c[1]) > 5.2);
                    if !on_road || other_road || driveway || !free || !clear_of(c, 5.0) || !off_track(c, 2.8) {
                        continue;
                    }
                    cars.push(c);
                    new.push((c, h + jitter * 0.2, len, body));
                }
            }
        }
        for (c, yaw, len, body) in new {
            let z = world.ground_at(c).z;
            for (z0, half, refl) in
                [(0.2, [0.5 * len, 0.88, 0.45], body), (1.1, [0.3 * len, 0.78, 0.3], 0.5 * body + 0.03)]
            {
                let shape = super::world::Shape::Box { centre: [c[0], c[1], z + z0 + half[2]], half, yaw };
                world.objects.push(super::world::Object::new(shape, refl, 0.0).tagged(truth::CAR));
            }
        }
    }
}
