//! The three street layouts. Dimensions follow the Taiwan MOTC marking rules (articles cited at
//! each constant; see `/work/shared/docs/standards-facts.md` §1); furniture (cars, trees, poles,
//! buildings) is placed with the seed so every seed is a different street of the same design.
use super::defects::{Defects, truth};
use super::geom::{Alignment, Profile, SplitMix64};
use super::markings::{ArrowKind, Color, CrossingStyle, MarkingPlan};
use super::scanner::{Drive, ScanConfig};
use super::world::{Fillet, GroundParams, Object, RoadSurface, Shape, World};
use crate::model::MarkingClass;

/// Lane width (m).
const LANE: f64 = 3.5;
/// Lane line: white dashed, 10 cm, 4 m dash / 6 m gap (Art. 182).
const LANE_LINE_WIDTH: f64 = 0.10;
const DASH: f64 = 4.0;
const GAP: f64 = 6.0;
/// Centre line: yellow dashed 10 cm 4/6 (Art. 181) or double yellow solid, 10 cm each, 10 cm apart (Art. 165).
const CENTRE_WIDTH: f64 = 0.10;
const DOUBLE_GAP: f64 = 0.10;
/// Edge line: white solid 15 cm (Art. 183).
const EDGE_WIDTH: f64 = 0.15;
/// Stop line: white 30–40 cm across the approach lanes (Art. 170); 1–3 m before the crosswalk.
const STOP_WIDTH: f64 = 0.40;
const STOP_TO_CROSSWALK: f64 = 2.0;
/// Ladder crosswalk: bars parallel to traffic, 40 cm wide, 2–8 m long, uniform gap 40–80 cm,
/// 3–5 m from the crossing road's edge (Art. 185).
const BAR_WIDTH: f64 = 0.40;
const CROSSWALK_FROM_EDGE: f64 = 3.0;
/// Merge/diverge dashed line: 30 cm, 1 m dash / 2 m gap (Art. 189-1) — our "guiding_line".
const GUIDE_WIDTH: f64 = 0.30;
const GUIDE_DASH: f64 = 1.0;
const GUIDE_GAP: f64 = 2.0;
/// Speed numerals are yellow (Art. 179); 慢 / 停 white (Art. 163, 177). Glyph sizes are only
/// in the regulation's figures (UNCONFIRMED): cells chosen for 2.1–2.4 m tall glyphs.
const DIGIT_CELL: (f64, f64) = (0.25, 0.30);
const NARROW_DIGIT_CELL: (f64, f64) = (0.18, 0.32);
const HANZI_CELL: (f64, f64) = (0.20, 0.22);

/// Everything a preset defines.
pub struct Layout {
    pub world: World,
    pub drive: Drive,
    pub scan: ScanConfig,
    pub plan: MarkingPlan,
    /// Absolute EPSG:3826 coordinates of the local frame's origin.
    pub origin: [f64; 3],
}

/// Collects objects while a preset is laid out.
struct Furniture {
    objects: Vec<Object>,
    rng: SplitMix64,
}

impl Furniture {
    fn new(seed: u64) -> Self {
        Furniture { objects: Vec::new(), rng: SplitMix64::stream(seed, 0xF00D) }
    }

    fn boxed(&mut self, centre: [f64; 2], z0: f64, half: [f64; 3], yaw: f64, reflectance: f64, code: u8) {
        let shape = Shape::Box { centre: [centre[0], centre[1], z0 + half[2]], half, yaw };
        self.objects.push(Object::new(shape, reflectance, 0.0).tagged(code));
    }

    /// A parked car: body and cabin boxes; paint colour drawn from dark to white.
    fn car(&mut self, world_z: &dyn Fn([f64; 2]) -> f64, centre: [f64; 2], yaw: f64) {
        let z = world_z(centre);
        let body = self.rng.range(0.05, 0.6);
        let len = self.rng.range(4.2, 4.9);
        self.boxed(centre, z + 0.2, [0.5 * len, 0.88, 0.45], yaw, body, truth::CAR);
        self.boxed(centre, z + 1.1, [0.3 * len, 0.78, 0.3], yaw, 0.5 * body + 0.03, truth::CAR);
    }

    fn tree(&mut self, world_z: &dyn Fn([f64; 2]) -> f64, at: [f64; 2]) {
        let z = world_z(at);
        let trunk = self.rng.range(2.2, 3.2);
        let r = self.rng.range(0.12, 0.22);
        self.objects.push(
            Object::new(Shape::Cylinder { centre: at, radius: r, z0: z - 0.1, z1: z + trunk + 0.5 }, 0.18, 0.0)
                .tagged(truth::VEGETATION),
        );
        let cr = self.rng.range(1.6, 2.8);
        let cz = self.rng.range(1.0, 1.8);
        self.objects.push(
            Object::new(
                Shape::Ellipsoid { centre: [at[0], at[1], z + trunk + cz], radii: [cr, cr, cz] },
                self.rng.range(0.25, 0.45),
                0.35,
            )
            .tagged(truth::VEGETATION),
        );
    }

    /// A street-light pole with its arm reaching over the road towards `towards` (unit vector).
    fn pole(&mut self, world_z: &dyn Fn([f64; 2]) -> f64, at: [f64; 2], height: f64, towards: [f64; 2]) {
        let z = world_z(at);
        self.objects.push(
            Object::new(Shape::Cylinder { centre: at, radius: 0.1, z0: z - 0.1, z1: z + height }, 0.35, 0.0)
                .tagged(truth::POLE),
        );
        let arm = [at[0] + towards[0] * 1.2, at[1] + towards[1] * 1.2];
        self.boxed(arm, z + height - 0.15, [1.2, 0.08, 0.08], towards[1].atan2(towards[0]), 0.35, truth::POLE);
    }

    /// Buildings along one side of `al` between stations, front face at `front` (signed offset, metres).
    fn buildings(&mut self, world_z: &dyn Fn([f64; 2]) -> f64, al: &Alignment, s0: f64, s1: f64, front: f64) {
        let side = front.signum();
        let mut s = s0 + self.rng.range(0.0, 4.0);
        while s < s1 {
            let w = self.rng.range(10.0, 24.0).min(s1 - s);
            if w < 4.0 {
                break;
            }
            let depth = self.rng.range(8.0, 15.0);
            let h = self.rng.range(7.0, 28.0);
            let setback = self.rng.range(0.0, 1.5);
            let c = al.offset_point(s + 0.5 * w, front + side * (setback + 0.5 * depth));
            let (_, yaw) = al.eval(s + 0.5 * w);
            let refl = self.rng.range(0.15, 0.55);
            self.boxed(c, world_z(c) - 0.3, [0.5 * w, 0.5 * depth, 0.5 * h + 0.15], yaw, refl, truth::FACADE);
            s += w + self.rng.range(0.0, 4.0);
        }
    }

    /// Cars parked along a kerb between stations (gaps random, some bays empty).
    fn parked_row(&mut self, world_z: &dyn Fn([f64; 2]) -> f64, al: &Alignment, s0: f64, s1: f64, d: f64) {
        let mut s = s0 + self.rng.range(0.0, 3.0);
        while s + 4.9 < s1 {
            if self.rng.chance(0.7) {
                let (_, h) = al.eval(s + 2.4);
                let c = al.offset_point(s + 2.4, d + self.rng.range(-0.1, 0.1));
                let yaw = h + self.rng.range(-0.02, 0.02);
                self.car(world_z, c, yaw);
            }
            s += 4.9 + self.rng.range(1.0, 6.0);
        }
    }

    /// Trees and poles along one side, skipping `[skip.0, skip.1]`.
    fn street_side(
        &mut self,
        world_z: &dyn Fn([f64; 2]) -> f64,
        al: &Alignment,
        s0: f64,
        s1: f64,
        kerb: f64,
        skip: &[(f64, f64)],
    ) {
        let side = kerb.signum();
        let free = |s: f64| skip.iter().all(|&(a, b)| s < a || s > b);
        let mut s = s0 + self.rng.range(0.0, 6.0);
        while s < s1 {
            if free(s) {
                let at = al.offset_point(s, kerb + side * 2.0);
                self.tree(world_z, at);
            }
            s += self.rng.range(9.0, 15.0);
        }
        let mut s = s0 + self.rng.range(5.0, 15.0);
        while s < s1 {
            if free(s) {
                let at = al.offset_point(s, kerb + side * 0.5);
                let (_, h) = al.eval(s);
                self.pole(world_z, at, 8.0, [side * h.sin(), -side * h.cos()]);
            }
            s += 30.0;
        }
    }
}

fn ground(base_z: f64, heading: f64, kerb_height: f64, sidewalk_width: f64, sidewalk_slope: f64) -> GroundParams {
    let e = [heading.cos(), heading.sin()];
    GroundParams {
        base_z,
        // A gentle grade along the road and a slight cross grade.
        grade: [0.011 * e[0] - 0.003 * e[1], 0.011 * e[1] + 0.003 * e[0]],
        undulation: (0.25, 260.0),
        undulation_dir: e,
        camber: 0.02,
        kerb_height,
        sidewalk_width,
        sidewalk_slope,
    }
}

fn ground_only(g: &GroundParams, roads: &[RoadSurface], fillets: &[Fillet]) -> World {
    World::new(roads.to_vec(), fillets.to_vec(), g.clone(), Vec::new(), Vec::new(), 0)
}

/// Urban signalised 4-way junction; the vehicle drives through it in the inner lane.
pub fn junction(seed: u64, fx: &Defects) -> Layout {
    let mut rng = SplitMix64::stream(seed, 1);
    let heading: f64 = 0.35;
    let (e, n) = ([heading.cos(), heading.sin()], [-heading.sin(), heading.cos()]);
    let main = Alignment::new([-130.0 * e[0], -130.0 * e[1]], heading, &[(260.0, 0.0)]);
    let cross = Alignment::new([-110.0 * n[0], -110.0 * n[1]], heading + std::f64::consts::FRAC_PI_2, &[(220.0, 0.0)]);
    let (sj, sjc) = (130.0, 110.0);
    // Main road: 2 lanes each way inside a double yellow centre, 1.2 m kerb-side margin.
    let centre_half = 0.5 * (2.0 * CENTRE_WIDTH + DOUBLE_GAP);
    let lane_line = centre_half + LANE;
    let edge = centre_half + 2.0 * LANE + 0.5 * EDGE_WIDTH;
    let hw_main = 8.5;
    // Cross road: one lane each way, yellow dashed centre line.
    let cross_edge = 0.5 * CENTRE_WIDTH + LANE + 0.5 * EDGE_WIDTH;
    let hw_cross = 5.5;
    let roads = vec![
        RoadSurface {
            align: main.clone(),
            left: Profile::constant(hw_main),
            right: Profile::constant(hw_main),
            s_range: (-50.0, 310.0),
            crown: true,
            crown_cap: hw_main,
        },
        RoadSurface {
            align: cross.clone(),
            left: Profile::constant(hw_cross),
            right: Profile::constant(hw_cross),
            s_range: (-50.0, 270.0),
            crown: true,
            crown_cap: hw_cross,
        },
    ];
    let radius = 8.0;
    let mut fillets = Vec::new();
    for sa in [-1.0, 1.0] {
        for sb in [-1.0, 1.0] {
            fillets.push(Fillet {
                origin: [sa * hw_cross * e[0] + sb * hw_main * n[0], sa * hw_cross * e[1] + sb * hw_main * n[1]],
                e1: [sa * e[0], sa * e[1]],
                e2: [sb * n[0], sb * n[1]],
                radius,
            });
        }
    }
    let kerb = rng.range(0.12, 0.18);
    let sidewalk = 3.0;
    let g = ground(20.3, heading, kerb, sidewalk, 0.02);
    let gw = ground_only(&g, &roads, &fillets);
    let zf = |p: [f64; 2]| gw.ground_at(p).z;

    let mut plan = MarkingPlan::new(seed).with_defects(seed, fx);
    let (paint0, paint1) = (40.0, 220.0);
    let cw_near = hw_cross + CROSSWALK_FROM_EDGE;
    let bar_len = 3.0;
    let bar_gap = rng.range(0.5, 0.7);
    let stop_off = cw_near + bar_len + STOP_TO_CROSSWALK + 0.5 * STOP_WIDTH;
    let line_end = stop_off + 0.5 * STOP_WIDTH;
    // Main road, west arm then east arm.
    for (a, b) in [(paint0, sj - line_end), (sj + line_end, paint1)] {
        plan.double(&main, 0.0, a, b, CENTRE_WIDTH, DOUBLE_GAP, Color::Yellow);
        for d in [-lane_line, lane_line] {
            plan.dashed(
                &main,
                &Profile::constant(d),
                a,
                b,
                DASH,
                GAP,
                LANE_LINE_WIDTH,
                Color::White,
                MarkingClass::LaneLine,
            );
        }
        for d in [-edge, edge] {
            plan.solid(&main, &Profile::constant(d), a, b, EDGE_WIDTH, Color::White, "solid");
        }
    }
    // Stop lines of the two main approaches; crosswalks across both main arms.
    plan.transverse(
        &main,
        sj - stop_off,
        -centre_half - 0.1,
        -(edge + 0.5 * EDGE_WIDTH),
        STOP_WIDTH,
        MarkingClass::StopLine,
    );
    plan.transverse(
        &main,
        sj + stop_off,
        centre_half + 0.1,
        edge + 0.5 * EDGE_WIDTH,
        STOP_WIDTH,
        MarkingClass::StopLine,
    );
    plan.crosswalk(&main, sj - cw_near - bar_len, bar_len, BAR_WIDTH, bar_gap, 0.0, 2.0 * hw_main - 1.0);
    plan.crosswalk(&main, sj + cw_near, bar_len, BAR_WIDTH, bar_gap, 0.0, 2.0 * hw_main - 1.0);
    // Cross road arms (painted as far as the scanner reaches from the junction).
    let c_near = hw_main + CROSSWALK_FROM_EDGE;
    let c_stop = c_near + bar_len + STOP_TO_CROSSWALK + 0.5 * STOP_WIDTH;
    let c_end = c_stop + 0.5 * STOP_WIDTH;
    for (a, b) in [(sjc - 40.0, sjc - c_end), (sjc + c_end, sjc + 40.0)] {
        plan.dashed(
            &cross,
            &Profile::constant(0.0),
            a,
            b,
            DASH,
            GAP,
            CENTRE_WIDTH,
            Color::Yellow,
            MarkingClass::LaneLine,
        );
        for d in [-cross_edge, cross_edge] {
            plan.solid(&cross, &Profile::constant(d), a, b, EDGE_WIDTH, Color::White, "solid");
        }
    }
    plan.transverse(&cross, sjc - c_stop, -0.1, -(cross_edge + 0.5 * EDGE_WIDTH), STOP_WIDTH, MarkingClass::StopLine);
    plan.transverse(&cross, sjc + c_stop, 0.1, cross_edge + 0.5 * EDGE_WIDTH, STOP_WIDTH, MarkingClass::StopLine);
    plan.crosswalk(&cross, sjc - c_near - bar_len, bar_len, BAR_WIDTH, bar_gap, 0.0, 2.0 * hw_cross - 1.0);
    plan.crosswalk(&cross, sjc + c_near, bar_len, BAR_WIDTH, bar_gap, 0.0, 2.0 * hw_cross - 1.0);
    // Arrows: tails 6 m + one arrow length before the stop line, and again 30 m further back.
    let (lane1, lane2) = (centre_half + 0.5 * LANE, centre_half + 1.5 * LANE);
    for back in [11.0, 41.0] {
        plan.arrow(&main, sj - line_end - back, -lane1, ArrowKind::StraightLeft, false);
        plan.arrow(&main, sj - line_end - back, -lane2, ArrowKind::StraightRight, false);
        plan.arrow(&main, sj + line_end + back, lane1, ArrowKind::StraightLeft, true);
        plan.arrow(&main, sj + line_end + back, lane2, ArrowKind::StraightRight, true);
    }
    let cross_lane = 0.5 * CENTRE_WIDTH + 0.5 * LANE;
    plan.arrow(&cross, sjc - c_end - 11.0, -cross_lane, ArrowKind::Straight, false);
    plan.arrow(&cross, sjc + c_end + 11.0, cross_lane, ArrowKind::Left, true);
    // Text: speed numerals (yellow, Art. 179), 慢 (Art. 163), 停 near a stop line (Art. 177).
    plan.text(&main, sj - line_end - 62.0, -lane2, "50", DIGIT_CELL, 0.3, Color::Yellow, false);
    plan.text(&main, sj + line_end + 60.0, lane2, "慢", HANZI_CELL, 0.0, Color::White, true);
    plan.text(&cross, sjc - c_end - 3.0 - 11.0 * HANZI_CELL.1, -cross_lane, "停", HANZI_CELL, 0.0, Color::White, false);

    // Furniture.
    let mut fur = Furniture::new(seed);
    let park = hw_main - 0.25 - 0.9;
    fur.parked_row(&zf, &main, 45.0, sj - line_end - 20.0, -park);
    fur.parked_row(&zf, &main, sj + line_end + 20.0, 222.0, park);
    fur.parked_row(&zf, &main, sj + line_end + 25.0, 215.0, -park);
    let junction_zone = [(sj - 24.0, sj + 24.0)];
    for side in [-1.0, 1.0] {
        fur.street_side(&zf, &main, 0.0, 260.0, side * hw_main, &junction_zone);
        fur.street_side(&zf, &cross, 20.0, 200.0, side * hw_cross, &[(sjc - 22.0, sjc + 22.0)]);
        let front = side * (hw_main + sidewalk + 0.3);
        fur.buildings(&zf, &main, 0.0, sj - hw_cross - sidewalk - 2.0, front);
        fur.buildings(&zf, &main, sj + hw_cross + sidewalk + 2.0, 260.0, front);
        let cfront = side * (hw_cross + sidewalk + 0.3);
        fur.buildings(&zf, &cross, 0.0, sjc - hw_main - sidewalk - 2.0, cfront);
        fur.buildings(&zf, &cross, sjc + hw_main + sidewalk + 2.0, 220.0, cfront);
    }
    // Signal poles at the four corners with mast arms over the approaches.
    for sa in [-1.0f64, 1.0] {
        for sb in [-1.0f64, 1.0] {
            let at = [
                sa * (hw_cross + radius + 1.0) * e[0] + sb * (hw_main + 1.0) * n[0],
                sa * (hw_cross + radius + 1.0) * e[1] + sb * (hw_main + 1.0) * n[1],
            ];
            let z = zf(at);
            fur.objects.push(
                Object::new(Shape::Cylinder { centre: at, radius: 0.14, z0: z - 0.1, z1: z + 6.5 }, 0.4, 0.0)
                    .tagged(truth::POLE),
            );
            let arm = [at[0] - sb * 3.5 * n[0], at[1] - sb * 3.5 * n[1]];
            fur.boxed(arm, z + 5.8, [0.1, 3.5, 0.1], heading, 0.4, truth::POLE);
        }
    }
    let world = World::new(roads, fillets, g, fur.objects, plan.paints.clone(), seed);
    let drive = Drive {
        path: main,
        s_start: 35.0,
        s_end: 225.0,
        lane_offset: Profile::constant(-lane1),
        speed: (11.0, 1.2, 17.0),
        wander: 0.12,
        t0: 413_520.0 + (seed % 1000) as f64,
        imu_height: 1.85,
    };
    // An urban canyon returns from both facades: a coarser angular step keeps ~1.5–2 M points.
    let scan = ScanConfig { angle_step_deg: 0.25, ..ScanConfig::default() };
    Layout { world, drive, scan, plan, origin: [302_150.0, 2_770_420.0, 0.0] }
}

/// Curved two-way street (radius 150 m) with a signalised crosswalk at its far end.
pub fn curve(seed: u64, fx: &Defects) -> Layout {
    let mut rng = SplitMix64::stream(seed, 2);
    let heading: f64 = -0.5;
    let radius = 150.0;
    let al = Alignment::new([0.0, 0.0], heading, &[(70.0, 0.0), (220.0, radius), (80.0, 0.0)]);
    let centre_half = 0.5 * (2.0 * CENTRE_WIDTH + DOUBLE_GAP);
    let lane_line = centre_half + LANE;
    let edge = centre_half + 2.0 * LANE + 0.5 * EDGE_WIDTH;
    let hw = 8.0;
    let roads = vec![RoadSurface {
        align: al.clone(),
        left: Profile::constant(hw),
        right: Profile::constant(hw),
        s_range: (-60.0, 430.0),
        crown: true,
        crown_cap: hw,
    }];
    let kerb = rng.range(0.12, 0.18);
    let sidewalk = 2.5;
    let g = ground(35.8, heading, kerb, sidewalk, 0.02);
    let gw = ground_only(&g, &roads, &[]);
    let zf = |p: [f64; 2]| gw.ground_at(p).z;
    let mut plan = MarkingPlan::new(seed).with_defects(seed, fx);
    let cw_near = 335.0;
    let bar_len = 3.0;
    let bar_gap = rng.range(0.4, 0.8);
    let stop_s = cw_near - STOP_TO_CROSSWALK - 0.5 * STOP_WIDTH;
    let line_end = stop_s - 0.5 * STOP_WIDTH;
    let resume = cw_near + bar_len + STOP_TO_CROSSWALK + STOP_WIDTH;
    let (paint0, paint1) = (10.0, 362.0);
    // Centre: yellow dashed on the straight (Art. 181), double yellow through the curve (Art. 165).
    plan.dashed(
        &al,
        &Profile::constant(0.0),
        paint0,
        68.0,
        DASH,
        GAP,
        CENTRE_WIDTH,
        Color::Yellow,
        MarkingClass::LaneLine,
    );
    plan.double(&al, 0.0, 70.0, line_end, CENTRE_WIDTH, DOUBLE_GAP, Color::Yellow);
    plan.double(&al, 0.0, resume, paint1, CENTRE_WIDTH, DOUBLE_GAP, Color::Yellow);
    for (a, b) in [(paint0, line_end), (resume, paint1)] {
        for d in [-lane_line, lane_line] {
            plan.dashed(
                &al,
                &Profile::constant(d),
                a,
                b,
                DASH,
                GAP,
                LANE_LINE_WIDTH,
                Color::White,
                MarkingClass::LaneLine,
            );
        }
        for d in [-edge, edge] {
            plan.solid(&al, &Profile::constant(d), a, b, EDGE_WIDTH, Color::White, "solid");
        }
    }
    plan.transverse(&al, stop_s, -centre_half - 0.1, -(edge + 0.5 * EDGE_WIDTH), STOP_WIDTH, MarkingClass::StopLine);
    plan.transverse(
        &al,
        resume - 0.5 * STOP_WIDTH,
        centre_half + 0.1,
        edge + 0.5 * EDGE_WIDTH,
        STOP_WIDTH,
        MarkingClass::StopLine,
    );
    plan.crosswalk(&al, cw_near, bar_len, BAR_WIDTH, bar_gap, 0.0, 2.0 * hw - 1.0);
    let (lane1, lane2) = (centre_half + 0.5 * LANE, centre_half + 1.5 * LANE);
    plan.arrow(&al, line_end - 11.0, -lane1, ArrowKind::Straight, false);
    plan.arrow(&al, line_end - 11.0, -lane2, ArrowKind::StraightRight, false);
    plan.arrow(&al, resume + 11.0, lane1, ArrowKind::Straight, true);
    plan.text(&al, 45.0, -lane2, "慢", HANZI_CELL, 0.0, Color::White, false);
    plan.text(&al, 130.0, -lane1, "50", DIGIT_CELL, 0.3, Color::Yellow, false);
    plan.text(&al, 200.0, lane1, "60", DIGIT_CELL, 0.3, Color::Yellow, true);

    let mut fur = Furniture::new(seed);
    let park = hw - 0.25 - 0.9;
    fur.parked_row(&zf, &al, 15.0, 62.0, -park);
    fur.parked_row(&zf, &al, 285.0, line_end - 20.0, park);
    for side in [-1.0, 1.0] {
        fur.street_side(&zf, &al, -20.0, 390.0, side * hw, &[(cw_near - 8.0, cw_near + 12.0)]);
    }
    // Buildings on the inside of the bend, a garden wall on the outside.
    fur.buildings(&zf, &al, -20.0, 390.0, hw + sidewalk + 0.3);
    let mut s = -20.0;
    while s < 390.0 {
        let c = al.offset_point(s + 1.5, -(hw + sidewalk + 0.4));
        let (_, yaw) = al.eval(s + 1.5);
        fur.boxed(c, zf(c) - 0.2, [1.5, 0.15, 0.8], yaw, 0.3, truth::FACADE);
        s += 3.0;
    }
    let world = World::new(roads, fillets_none(), g, fur.objects, plan.paints.clone(), seed);
    let drive = Drive {
        path: al,
        s_start: 5.0,
        s_end: 365.0,
        lane_offset: Profile::constant(-lane1),
        speed: (13.0, 1.0, 23.0),
        wander: 0.15,
        t0: 271_340.0 + (seed % 1000) as f64,
        imu_height: 1.85,
    };
    // Long facades on the inside of the bend: a coarser angular step keeps ~2–2.5 M points.
    let scan = ScanConfig { angle_step_deg: 0.25, ..ScanConfig::default() };
    Layout { world, drive, scan, plan, origin: [303_420.0, 2_768_910.0, 0.0] }
}

fn fillets_none() -> Vec<Fillet> {
    Vec::new()
}

/// Divided highway, 3 lanes each way behind a median barrier, with on-ramps joining through an
/// auxiliary lane; `length` metres long.
pub fn highway(seed: u64, length: f64, fx: &Defects) -> Layout {
    let heading: f64 = 1.1;
    let parts: Vec<(f64, f64)> = if length >= 700.0 {
        let straight = 0.5 * (length - 300.0);
        vec![(straight, 0.0), (300.0, 2500.0), (straight, 0.0)]
    } else {
        vec![(length, 0.0)]
    };
    let al = Alignment::new([0.0, 0.0], heading, &parts);
    // Cross-section (scanned carriageway to the right, d < 0): median barrier at 0, 1.3 m inner
    // shoulder, 3 lanes, 3 m outer shoulder.
    let inner = 1.3 + 0.5 * EDGE_WIDTH;
    let lane_lines = [1.3 + EDGE_WIDTH + LANE, 1.3 + EDGE_WIDTH + 2.0 * LANE];
    let outer = 1.3 + EDGE_WIDTH + 3.0 * LANE + 0.5 * EDGE_WIDTH;
    let hw = 15.0;
    // On-ramps: auxiliary lane from `ra` to `rb`, tapering out over 80 m; one every 2 km.
    let mut ramps = Vec::new();
    let mut ra = 420.0;
    while ra + 300.0 < length - 20.0 {
        ramps.push(ra);
        ra += 2000.0;
    }
    let aux_end = |ra: f64| ra + 200.0;
    let mut right_knots = vec![(0.0, hw)];
    for &ra in &ramps {
        right_knots.extend([(ra - 20.0, hw), (ra, hw + LANE), (aux_end(ra), hw + LANE), (aux_end(ra) + 80.0, hw)]);
    }
    let mut roads = vec![RoadSurface {
        align: al.clone(),
        left: Profile::constant(hw),
        right: Profile::knots(&right_knots),
        s_range: (-60.0, length + 60.0),
        crown: true,
        crown_cap: hw,
    }];
    let mut ramp_aligns = Vec::new();
    for &ra in &ramps {
        let a = al.offset_point(ra - 170.0, -45.0);
        let b = al.offset_point(ra, -(hw + 0.5 * LANE + 0.25));
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let ramp = Alignment::new(a, (b[1] - a[1]).atan2(b[0] - a[0]), &[(len, 0.0)]);
        roads.push(RoadSurface {
            align: ramp.clone(),
            left: Profile::constant(3.0),
            right: Profile::constant(3.0),
            s_range: (-5.0, len + 5.0),
            crown: false,
            crown_cap: 0.0,
        });
        ramp_aligns.push((ramp, len));
    }
    // Grass verge at carriageway level: no kerb, no sidewalk.
    let g = ground(48.0, heading, 0.0, 0.0, 0.0);
    let gw = ground_only(&g, &roads, &[]);
    let zf = |p: [f64; 2]| gw.ground_at(p).z;
    let mut plan = MarkingPlan::new(seed).with_defects(seed, fx);
    let (p0, p1) = (10.0, length - 10.0);
    // Opposite carriageway first (mirror), then the scanned one.
    for side in [1.0, -1.0] {
        plan.solid(&al, &Profile::constant(side * inner), p0, p1, EDGE_WIDTH, Color::White, "solid");
        for d in lane_lines {
            plan.dashed(
                &al,
                &Profile::constant(side * d),
                p0,
                p1,
                DASH,
                GAP,
                LANE_LINE_WIDTH,
                Color::White,
                MarkingClass::LaneLine,
            );
        }
        if side > 0.0 {
            plan.solid(&al, &Profile::constant(outer), p0, p1, EDGE_WIDTH, Color::White, "solid");
        }
    }
    // Scanned outer edge: broken at each ramp's gore, then along the auxiliary lane and its taper.
    let mut from = p0;
    for &ra in &ramps {
        plan.solid(&al, &Profile::constant(-outer), from, ra - 60.0, EDGE_WIDTH, Color::White, "solid");
        let aux_edge = outer + LANE + 0.5 * EDGE_WIDTH;
        let prof = Profile::knots(&[(ra, -aux_edge), (aux_end(ra), -aux_edge), (aux_end(ra) + 80.0, -outer)]);
        let next = (aux_end(ra) + 300.0).min(p1);
        plan.solid(&al, &prof, ra, next, EDGE_WIDTH, Color::White, "solid");
        // Merge line between lane 3 and the auxiliary lane (Art. 189-1), 30 cm, 1 m / 2 m.
        let guide = outer + 0.5 * (GUIDE_WIDTH - EDGE_WIDTH);
        plan.dashed(
            &al,
            &Profile::constant(-guide),
            ra - 60.0,
            aux_end(ra),
            GUIDE_DASH,
            GUIDE_GAP,
            GUIDE_WIDTH,
            Color::White,
            MarkingClass::GuidingLine,
        );
        from = next;
    }
    if from < p1 {
        plan.solid(&al, &Profile::constant(-outer), from, p1, EDGE_WIDTH, Color::White, "solid");
    }
    for (ramp, len) in &ramp_aligns {
        for d in [-2.7, 2.7] {
            plan.solid(ramp, &Profile::constant(d), 5.0, len - 60.0, EDGE_WIDTH, Color::White, "solid");
        }
    }
    let lane_centres = [1.3 + EDGE_WIDTH + 0.5 * LANE, 1.3 + EDGE_WIDTH + 1.5 * LANE, 1.3 + EDGE_WIDTH + 2.5 * LANE];
    let mut s = 150.0;
    while s + 10.0 < p1 {
        for d in lane_centres {
            plan.arrow(&al, s, -d, ArrowKind::Straight, false);
        }
        if s + 120.0 < p1 {
            for d in &lane_centres[1..] {
                plan.text(&al, s + 110.0, -d, "100", NARROW_DIGIT_CELL, 0.15, Color::Yellow, false);
            }
        }
        s += 500.0;
    }
    for &ra in &ramps {
        // Lane-reduction arrow in the auxiliary lane before it ends (Art. 188-1).
        plan.arrow(&al, aux_end(ra) - 40.0, -(outer + 0.5 * LANE), ArrowKind::Left, false);
    }

    let mut fur = Furniture::new(seed);
    // Median barrier, 0.6 m wide and 0.85 m high, in 4 m elements.
    let mut s = -20.0;
    while s < length + 20.0 {
        let c = al.offset_point(s + 2.0, 0.0);
        let (_, yaw) = al.eval(s + 2.0);
        fur.boxed(c, zf(c) - 0.05, [2.0, 0.3, 0.45], yaw, 0.28, truth::FENCE);
        for side in [-1.0, 1.0] {
            let edge_d = if side < 0.0 { roads[0].right.at(s + 2.0) } else { hw };
            let at_ramp = side < 0.0 && ramps.iter().any(|&ra| s > ra - 190.0 && s < ra + 5.0);
            if !at_ramp {
                let c = al.offset_point(s + 2.0, side * (edge_d + 0.6));
                fur.boxed(c, zf(c) - 0.05, [2.0, 0.25, 0.45], yaw, 0.28, truth::FENCE);
            }
        }
        s += 4.0;
    }
    // Median lighting every 50 m, trees and bushes on the verges.
    let mut s = 25.0;
    while s < length {
        let at = al.offset_point(s, 0.0);
        let (_, h) = al.eval(s);
        fur.pole(&zf, at, 11.0, [h.sin(), -h.cos()]);
        s += 50.0;
    }
    for side in [-1.0, 1.0] {
        let mut s = fur.rng.range(0.0, 10.0);
        while s < length {
            let d = side * fur.rng.range(22.0, 32.0);
            let at = al.offset_point(s, d);
            fur.tree(&zf, at);
            s += fur.rng.range(10.0, 25.0);
        }
    }
    let world = World::new(roads, Vec::new(), g, fur.objects, plan.paints.clone(), seed);
    let drive = Drive {
        path: al,
        s_start: 5.0,
        s_end: length - 5.0,
        lane_offset: Profile::constant(-lane_centres[1]),
        speed: (15.0, 0.8, 31.0),
        wander: 0.15,
        t0: 356_870.0 + (seed % 1000) as f64,
        imu_height: 1.85,
    };
    Layout { world, drive, scan: ScanConfig::default(), plan, origin: [298_760.0, 2_773_150.0, 0.0] }
}

/// Every defect on (by default): a straight street with Italian paint (single white centre
/// line 4.5/7.5 m, lane lines 3/4.5 m, 12 cm, a zebra with a refuge island, 50 cm stop line,
/// smaller arrows and `STOP` text) into a signalised junction, Taiwan paint beyond it (double
/// yellow, 4/6 m dashes, ladder crosswalk, diagonal mid-block zebra, 慢), a cross road with a
/// bordered ladder and a zebra, kerbs, driveways, verges, concrete, parked cars and noise.
/// With `paint-sizes` off the Italian stretch takes the Taiwan sizes; with `crossings` off every
/// crossing is the Taiwan ladder.
pub fn mixed(seed: u64, fx: &Defects) -> Layout {
    use super::defects::id;
    use super::world::Island;
    let mut rng = SplitMix64::stream(seed, 4);
    let heading: f64 = 0.2;
    let (e, n) = ([heading.cos(), heading.sin()], [-heading.sin(), heading.cos()]);
    let (sj, sjc) = (260.0, 110.0);
    let main = Alignment::new([-sj * e[0], -sj * e[1]], heading, &[(400.0, 0.0)]);
    let cross = Alignment::new([-sjc * n[0], -sjc * n[1]], heading + std::f64::consts::FRAC_PI_2, &[(220.0, 0.0)]);
    let sizes = fx.is_on(id::PAINT_SIZES);
    let crossings = fx.is_on(id::CROSSINGS);
    let centre_half = 0.5 * (2.0 * CENTRE_WIDTH + DOUBLE_GAP);
    let lane_line = centre_half + LANE;
    let edge = centre_half + 2.0 * LANE + 0.5 * EDGE_WIDTH;
    let (hw_main, hw_cross) = (8.5, 5.5);
    let cross_edge = 0.5 * CENTRE_WIDTH + LANE + 0.5 * EDGE_WIDTH;
    let roads = vec![
        RoadSurface {
            align: main.clone(),
            left: Profile::constant(hw_main),
            right: Profile::constant(hw_main),
            s_range: (-40.0, 440.0),
            crown: true,
            crown_cap: hw_main,
        },
        RoadSurface {
            align: cross.clone(),
            left: Profile::constant(hw_cross),
            right: Profile::constant(hw_cross),
            s_range: (-40.0, 260.0),
            crown: true,
            crown_cap: hw_cross,
        },
    ];
    let radius = 8.0;
    let mut fillets = Vec::new();
    for sa in [-1.0, 1.0] {
        for sb in [-1.0, 1.0] {
            fillets.push(Fillet {
                origin: [sa * hw_cross * e[0] + sb * hw_main * n[0], sa * hw_cross * e[1] + sb * hw_main * n[1]],
                e1: [sa * e[0], sa * e[1]],
                e2: [sb * n[0], sb * n[1]],
                radius,
            });
        }
    }
    let sidewalk = rng.range(2.0, 4.0);
    let g = ground(27.4, heading, rng.range(0.12, 0.16), sidewalk, 0.02);
    let gw = ground_only(&g, &roads, &fillets);
    let zf = |p: [f64; 2]| gw.ground_at(p).z;

    let mut plan = MarkingPlan::new(seed).with_defects(seed, fx);
    if let Some(st) = plan.style.as_mut() {
        st.vary = false;
    }
    let mut srng = Defects::rng(seed, id::CROSSINGS);
    let stripe_len = srng.range(fx.ranges.stripe_length.0, fx.ranges.stripe_length.1);
    // Italian sizes (DPR 495 Art. 138-145) on the west stretch when paint sizes vary.
    let (it_lane, it_centre, it_width, it_stop, it_scale) = if sizes {
        ((3.0, 4.5), (4.5, 7.5), 0.12, 0.5, 0.9)
    } else {
        ((DASH, GAP), (DASH, GAP), LANE_LINE_WIDTH, STOP_WIDTH, 1.0)
    };
    let cw_near = hw_cross + CROSSWALK_FROM_EDGE;
    let bar_len: f64 = 3.0;
    let stop_off = cw_near + bar_len.max(stripe_len) + STOP_TO_CROSSWALK + 0.5 * STOP_WIDTH;
    let line_end = stop_off + 0.5 * STOP_WIDTH;
    let it_style = if crossings { CrossingStyle::Zebra } else { CrossingStyle::TwLadder { gap: 0.6 } };
    let it_len = if crossings { stripe_len } else { bar_len };
    // West (Italian) stretch with a mid-block zebra and refuge island at s_z.
    let s_z = 120.0;
    let island = (-0.8, 0.8);
    let west = (20.0, sj - line_end);
    let breaks = |pad: f64| [(west.0, s_z - pad), (s_z + it_len + pad, west.1)];
    for (a, b) in breaks(12.0) {
        plan.dashed(
            &main,
            &Profile::constant(0.0),
            a,
            b,
            it_centre.0,
            it_centre.1,
            it_width.max(0.12),
            Color::White,
            MarkingClass::LaneLine,
        );
    }
    for (a, b) in breaks(3.0) {
        for d in [-lane_line, lane_line] {
            plan.dashed(
                &main,
                &Profile::constant(d),
                a,
                b,
                it_lane.0,
                it_lane.1,
                it_width,
                Color::White,
                MarkingClass::LaneLine,
            );
        }
    }
    for (a, b) in breaks(1.0) {
        for d in [-edge, edge] {
            plan.solid(&main, &Profile::constant(d), a, b, it_width, Color::White, "solid");
        }
    }
    plan.crossing(&main, s_z, it_len, it_style, 0.0, 2.0 * hw_main - 1.0, Some((island.0 - 0.3, island.1 + 0.3)));
    let mut islands = vec![Island::new(
        vec![
            main.offset_point(s_z - 8.0, island.0),
            main.offset_point(s_z + it_len + 8.0, island.0),
            main.offset_point(s_z + it_len + 8.0, island.1),
            main.offset_point(s_z - 8.0, island.1),
        ],
        0.12,
        false,
    )];
    // East (Taiwan) stretch: double yellow, 4/6 dashes, diagonal zebra mid-block at s_d.
    let s_d = sj + 75.0;
    let d_len = 5.0;
    let east_style = if crossings { CrossingStyle::TwDiagonal } else { CrossingStyle::TwLadder { gap: 0.6 } };
    let east_len = if crossings { d_len } else { bar_len };
    for (a, b) in [(sj + line_end, s_d - 3.0), (s_d + east_len + 3.0, 385.0)] {
        plan.double(&main, 0.0, a, b, CENTRE_WIDTH, DOUBLE_GAP, Color::Yellow);
        for d in [-lane_line, lane_line] {
            plan.dashed(
                &main,
                &Profile::constant(d),
                a,
                b,
                DASH,
                GAP,
                LANE_LINE_WIDTH,
                Color::White,
                MarkingClass::LaneLine,
            );
        }
        for d in [-edge, edge] {
            plan.solid(&main, &Profile::constant(d), a, b, EDGE_WIDTH, Color::White, "solid");
        }
    }
    plan.crossing(&main, s_d, east_len, east_style, 0.0, 2.0 * hw_main - 1.0, None);
    // Junction approaches: Italian stop line and zebra west, Taiwan stop line and ladder east.
    plan.transverse(
        &main,
        sj - stop_off,
        -centre_half - 0.1,
        -(edge + 0.5 * EDGE_WIDTH),
        it_stop,
        MarkingClass::StopLine,
    );
    plan.transverse(
        &main,
        sj + stop_off,
        centre_half + 0.1,
        edge + 0.5 * EDGE_WIDTH,
        STOP_WIDTH,
        MarkingClass::StopLine,
    );
    plan.crossing(&main, sj - cw_near - it_len, it_len, it_style, 0.0, 2.0 * hw_main - 1.0, None);
    plan.crossing(
        &main,
        sj + cw_near,
        bar_len,
        CrossingStyle::TwLadder { gap: rng.range(0.4, 0.8) },
        0.0,
        2.0 * hw_main - 1.0,
        None,
    );
    // Cross road: yellow dashed centre, a bordered ladder on one arm and a zebra on the other.
    let c_near = hw_main + CROSSWALK_FROM_EDGE;
    let c_stop = c_near + 4.0 + STOP_TO_CROSSWALK + 0.5 * STOP_WIDTH;
    let c_end = c_stop + 0.5 * STOP_WIDTH;
    for (a, b) in [(sjc - 45.0, sjc - c_end), (sjc + c_end, sjc + 45.0)] {
        plan.dashed(
            &cross,
            &Profile::constant(0.0),
            a,
            b,
            DASH,
            GAP,
            CENTRE_WIDTH,
            Color::Yellow,
            MarkingClass::LaneLine,
        );
        for d in [-cross_edge, cross_edge] {
            plan.solid(&cross, &Profile::constant(d), a, b, EDGE_WIDTH, Color::White, "solid");
        }
    }
    plan.transverse(&cross, sjc - c_stop, -0.1, -(cross_edge + 0.5 * EDGE_WIDTH), STOP_WIDTH, MarkingClass::StopLine);
    plan.transverse(&cross, sjc + c_stop, 0.1, cross_edge + 0.5 * EDGE_WIDTH, STOP_WIDTH, MarkingClass::StopLine);
    let (south, north) = if crossings {
        (CrossingStyle::LadderBorder, CrossingStyle::Zebra)
    } else {
        (CrossingStyle::TwLadder { gap: 0.6 }, CrossingStyle::TwLadder { gap: 0.6 })
    };
    plan.crossing(&cross, sjc - c_near - 4.0, 4.0, south, 0.0, 2.0 * hw_cross - 1.0, None);
    plan.crossing(&cross, sjc + c_near, 4.0, north, 0.0, 2.0 * hw_cross - 1.0, None);
    // Arrows: Italian (scaled) west, Taiwan east; text of both sizes.
    let (lane1, lane2) = (centre_half + 0.5 * LANE, centre_half + 1.5 * LANE);
    for back in [9.0, 36.0] {
        plan.arrow_scaled(
            &main,
            sj - line_end - back - 5.0 * it_scale,
            -lane1,
            ArrowKind::StraightLeft,
            false,
            it_scale,
        );
        plan.arrow_scaled(
            &main,
            sj - line_end - back - 5.0 * it_scale,
            -lane2,
            ArrowKind::StraightRight,
            false,
            it_scale,
        );
        plan.arrow(&main, sj + line_end + back, lane1, ArrowKind::StraightLeft, true);
        plan.arrow(&main, sj + line_end + back, lane2, ArrowKind::Right, true);
    }
    let it_cell = if sizes { (0.1, 0.23) } else { DIGIT_CELL };
    plan.text(&main, sj - line_end - 3.0 - 7.0 * it_cell.1, -lane1, "STOP", it_cell, 0.12, Color::White, false);
    plan.text(&main, 60.0, -lane2, "50", it_cell, 0.15, Color::White, false);
    let big = if sizes { (0.25, 0.28) } else { HANZI_CELL };
    plan.text(&main, s_d - 40.0, lane2, "慢", big, 0.0, Color::White, true);
    plan.text(&main, 360.0, lane1, "40", DIGIT_CELL, 0.3, Color::Yellow, true);
    plan.text(
        &cross,
        sjc - c_end - 3.0 - 11.0 * HANZI_CELL.1,
        -(0.5 * CENTRE_WIDTH + 0.5 * LANE),
        "停",
        HANZI_CELL,
        0.0,
        Color::White,
        false,
    );

    // Furniture: trees, poles with sign panels, buildings, a guard rail, signals with housings.
    let mut fur = Furniture::new(seed);
    let junction_zone = [(sj - 24.0, sj + 24.0)];
    for side in [-1.0, 1.0] {
        fur.street_side(&zf, &main, 0.0, 400.0, side * (hw_main + 0.3), &junction_zone);
        fur.street_side(&zf, &cross, 20.0, 200.0, side * (hw_cross + 0.3), &[(sjc - 22.0, sjc + 22.0)]);
        let front = side * (hw_main + sidewalk + 2.8);
        fur.buildings(&zf, &main, 0.0, sj - hw_cross - sidewalk - 4.0, front);
        fur.buildings(&zf, &main, sj + hw_cross + sidewalk + 4.0, 400.0, front);
        let cfront = side * (hw_cross + sidewalk + 2.8);
        fur.buildings(&zf, &cross, 0.0, sjc - hw_main - sidewalk - 4.0, cfront);
        fur.buildings(&zf, &cross, sjc + hw_main + sidewalk + 4.0, 220.0, cfront);
    }
    let mut s = 30.0;
    while s < 200.0 {
        // Sign panels on their own posts at the kerb, facing the traffic.
        let at = main.offset_point(s, -(hw_main + 0.6));
        let z = zf(at);
        fur.objects.push(
            Object::new(Shape::Cylinder { centre: at, radius: 0.04, z0: z - 0.1, z1: z + 2.6 }, 0.35, 0.0)
                .tagged(truth::POLE),
        );
        fur.boxed(at, z + 2.0, [0.03, 0.35, 0.35], heading, 0.95, truth::SIGN);
        s += fur.rng.range(35.0, 60.0);
    }
    // A guard rail along the west stretch's left sidewalk edge.
    let mut s = 140.0;
    while s < 200.0 {
        let c = main.offset_point(s + 2.0, hw_main + sidewalk + 0.5);
        fur.boxed(c, zf(c) + 0.5, [2.0, 0.05, 0.2], heading, 0.5, truth::FENCE);
        s += 4.0;
    }
    for sa in [-1.0f64, 1.0] {
        for sb in [-1.0f64, 1.0] {
            let at = [
                sa * (hw_cross + radius + 1.0) * e[0] + sb * (hw_main + 1.0) * n[0],
                sa * (hw_cross + radius + 1.0) * e[1] + sb * (hw_main + 1.0) * n[1],
            ];
            let z = zf(at);
            fur.objects.push(
                Object::new(Shape::Cylinder { centre: at, radius: 0.14, z0: z - 0.1, z1: z + 6.5 }, 0.4, 0.0)
                    .tagged(truth::POLE),
            );
            let arm = [at[0] - sb * 3.5 * n[0], at[1] - sb * 3.5 * n[1]];
            fur.boxed(arm, z + 5.8, [0.1, 3.5, 0.1], heading, 0.4, truth::POLE);
            for k in [2.0, 5.0] {
                let h = [at[0] - sb * k * n[0], at[1] - sb * k * n[1]];
                fur.boxed(h, z + 4.9, [0.2, 0.18, 0.5], heading, 0.12, truth::TRAFFIC_LIGHT);
            }
        }
    }
    let mut world = World::new(roads, fillets, g, fur.objects, plan.paints.clone(), seed);
    world.fx.islands.append(&mut islands);
    let drive = Drive {
        path: main,
        s_start: 15.0,
        s_end: 385.0,
        lane_offset: Profile::constant(-lane1),
        speed: (10.0, 1.0, 19.0),
        wander: 0.12,
        t0: 398_110.0 + (seed % 1000) as f64,
        imu_height: 1.85,
    };
    let scan = ScanConfig { angle_step_deg: 0.25, ..ScanConfig::default() };
    Layout { world, drive, scan, plan, origin: [302_900.0, 2_771_200.0, 0.0] }
}
