//! The `ground` stage (Cloth Simulation Filter) on synthetic terrain with known ground:
//! a sloped, curved surface with range noise and stray points below it, plus buildings and
//! parked cars (boxes) and poles and trees (cylinders) as non-ground.
use roadcode::model::PointCloud;
use roadcode::model::cloud::class;
use roadcode::steps::ground::{CsfParams, Ground, classify_ground};
use roadcode::steps::{Options, Step, StepInput};

/// Deterministic SplitMix64.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self, sigma: f64) -> f64 {
        let u = self.uniform(1e-12, 1.0);
        let v = self.uniform(0.0, 1.0);
        sigma * (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// Terrain height: a 3 % slope along x, a gentle wave across, and a 0.15 m kerb step at y > 12.
fn terrain(x: f64, y: f64) -> f64 {
    0.03 * x + 0.4 * (y / 9.0).sin() + if y > 12.0 { 0.15 } else { 0.0 }
}

struct Scene {
    cloud: PointCloud,
    is_ground: Vec<bool>,
    /// What each point is: 0 ground, 1 stray below, 2 box, 3 cylinder, 4 tree crown.
    kind: Vec<u8>,
}

/// Axis-aligned boxes (x0, y0, x1, y1, clearance above ground, height) and cylinders
/// (cx, cy, radius, height).
fn scene(seed: u64, density: f64) -> Scene {
    let mut rng = Rng(seed);
    let (w, h) = (80.0, 30.0);
    let boxes = [
        (10.0, 3.0, 14.5, 4.8, 0.3, 1.5), // parked car
        (30.0, 2.0, 34.5, 3.8, 0.3, 1.6), // parked car
        // Buildings: walls are sampled from 0.3 m up, since the foot of a wall is ground by
        // any definition (and any filter's).
        (50.0, 16.0, 62.0, 26.0, 0.3, 8.0),
        (20.0, 18.0, 26.0, 24.0, 0.3, 4.0),
    ];
    let cylinders = [(5.0, 13.5, 0.15, 6.0), (40.0, 13.5, 0.15, 6.0), (70.0, 8.0, 0.2, 5.0)];
    let tree_crowns = [(40.0, 20.0, 3.0, 5.0)]; // (cx, cy, radius, centre height)
    let inside = |x: f64, y: f64| boxes.iter().any(|b| x >= b.0 && x <= b.2 && y >= b.1 && y <= b.3);
    let mut cloud = PointCloud::with_origin([250_000.0, 2_650_000.0, 30.0]);
    let mut kind = Vec::new();
    let mut push = |c: &mut PointCloud, x: f64, y: f64, z: f64, k: u8| {
        c.xyz.push([x as f32, y as f32, z as f32]);
        c.intensity.push(100);
        c.classification.push(0);
        kind.push(k);
    };
    let n_ground = (w * h * density) as usize;
    for _ in 0..n_ground {
        let (x, y) = (rng.uniform(0.0, w), rng.uniform(0.0, h));
        if inside(x, y) {
            continue; // occluded by the object standing there
        }
        let z = terrain(x, y) + rng.normal(0.01);
        push(&mut cloud, x, y, z, 0);
    }
    // Stray points well below the surface (multipath), one per ~10 m².
    for _ in 0..(w * h / 10.0) as usize {
        let (x, y) = (rng.uniform(0.0, w), rng.uniform(0.0, h));
        let z = terrain(x, y) - rng.uniform(0.8, 3.0);
        push(&mut cloud, x, y, z, 1);
    }
    for &(x0, y0, x1, y1, clear, height) in &boxes {
        let base = terrain((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let area_top = (x1 - x0) * (y1 - y0);
        let area_sides = 2.0 * ((x1 - x0) + (y1 - y0)) * (height - clear);
        for _ in 0..((area_top + area_sides) * density * 0.5) as usize {
            let pick = rng.uniform(0.0, area_top + area_sides);
            let (x, y, z) = if pick < area_top {
                (rng.uniform(x0, x1), rng.uniform(y0, y1), base + height)
            } else {
                let t = rng.uniform(0.0, 2.0 * ((x1 - x0) + (y1 - y0)));
                let (x, y) = if t < x1 - x0 {
                    (x0 + t, y0)
                } else if t < 2.0 * (x1 - x0) {
                    (x0 + t - (x1 - x0), y1)
                } else if t < 2.0 * (x1 - x0) + (y1 - y0) {
                    (x0, y0 + t - 2.0 * (x1 - x0))
                } else {
                    (x1, y0 + t - 2.0 * (x1 - x0) - (y1 - y0))
                };
                (x, y, terrain(x, y) + rng.uniform(clear, height))
            };
            push(&mut cloud, x, y, z + rng.normal(0.01), 2);
        }
    }
    for &(cx, cy, r, height) in &cylinders {
        for _ in 0..(std::f64::consts::TAU * r * height * density) as usize {
            let a = rng.uniform(0.0, std::f64::consts::TAU);
            let (x, y) = (cx + r * a.cos(), cy + r * a.sin());
            // Poles are measured from 0.3 m up: the bottom is hidden by the kerb and litter,
            // and a point at its very foot is ground by any definition.
            push(&mut cloud, x, y, terrain(x, y) + rng.uniform(0.3, height), 3);
        }
    }
    for &(cx, cy, r, zc) in &tree_crowns {
        for _ in 0..(4.0 * std::f64::consts::PI * r * r * density * 0.3) as usize {
            let (u, v) = (rng.uniform(-1.0, 1.0), rng.uniform(0.0, std::f64::consts::TAU));
            let s = (1.0 - u * u).sqrt();
            let (x, y, z) = (cx + r * s * v.cos(), cy + r * s * v.sin(), zc + r * u);
            push(&mut cloud, x, y, terrain(cx, cy) + z.max(1.5), 4);
        }
    }
    let is_ground = kind.iter().map(|k| *k == 0).collect();
    Scene { cloud, is_ground, kind }
}

/// (type I: ground called non-ground, type II: non-ground called ground), as fractions.
fn errors(classes: &[u8], truth: &[bool]) -> (f64, f64) {
    let (mut g, mut ng, mut e1, mut e2) = (0usize, 0usize, 0usize, 0usize);
    for (c, t) in classes.iter().zip(truth) {
        let called = *c == class::GROUND;
        if *t {
            g += 1;
            e1 += usize::from(!called);
        } else {
            ng += 1;
            e2 += usize::from(called);
        }
    }
    (e1 as f64 / g as f64, e2 as f64 / ng as f64)
}

#[test]
fn csf_separates_known_ground_with_small_errors() {
    let s = scene(7, 40.0);
    let mut classes = vec![0u8; s.cloud.len()];
    let stats = classify_ground(&s.cloud.xyz, &CsfParams::default(), &mut classes).unwrap();
    let (e1, e2) = errors(&classes, &s.is_ground);
    eprintln!("type I {:.4} type II {:.4} stats {stats:?}", e1, e2);
    // Every stray point below the surface and every object point is non-ground here.
    for k in 1..5u8 {
        let called = (0..classes.len()).filter(|i| s.kind[*i] == k && classes[*i] == class::GROUND).count();
        assert!(called <= 2, "{called} points of kind {k} called ground");
    }
    assert!(e1 < 0.01, "type I error {e1:.4} (ground called non-ground)");
    assert!(e2 < 0.03, "type II error {e2:.4} (non-ground called ground)");
    assert_eq!(stats.ground_points, classes.iter().filter(|c| **c == class::GROUND).count());
    assert!(stats.iterations > 0 && stats.iterations <= 500);
    assert!(classes.iter().all(|c| *c == class::GROUND || *c == class::UNCLASSIFIED));
}

#[test]
fn csf_with_slope_smoothing_and_nearest_ihv_stays_accurate() {
    let s = scene(11, 30.0);
    for (slope_smooth, ihv_nearest) in [(true, false), (false, true)] {
        let params = CsfParams { slope_smooth, ihv_nearest, ..CsfParams::default() };
        let mut classes = vec![0u8; s.cloud.len()];
        classify_ground(&s.cloud.xyz, &params, &mut classes).unwrap();
        let (e1, e2) = errors(&classes, &s.is_ground);
        eprintln!("slope_smooth {slope_smooth} ihv_nearest {ihv_nearest}: type I {e1:.4} type II {e2:.4}");
        assert!(e1 < 0.03, "type I error {e1:.4}");
        assert!(e2 < 0.05, "type II error {e2:.4}");
    }
}

#[test]
fn ground_stage_keeps_every_point_and_is_deterministic() {
    let s = scene(3, 20.0);
    let opts = Options::defaults("ground", Ground.info().options);
    let run = || Ground.run(StepInput { cloud: s.cloud.clone(), track: None }, &opts).unwrap();
    let (a, report) = run();
    let (b, _) = run();
    assert_eq!(a.len(), s.cloud.len());
    assert_eq!(a.xyz, s.cloud.xyz, "only the classification may change");
    assert_eq!(a.classification, b.classification);
    let fig = |name: &str| report.figures.iter().find(|f| f.0 == name).map(|f| f.1).unwrap();
    assert_eq!(fig("ground_points") as usize, a.classification.iter().filter(|c| **c == class::GROUND).count());
    assert!(fig("cloth_cells") > 0.0 && fig("iterations") >= 1.0);
    assert!(report.figures.iter().all(|f| f.1.is_finite()));
}

/// A dense road (300 returns/m², as a mobile profiler gives) with `share` of its points as
/// multipath echoes 0.3-3 m below the surface: the ground recall on the road and how many of
/// the echoes were called ground, with the given params.
fn road_with_echoes_below(share: f64, params: &CsfParams) -> (f64, usize) {
    let mut rng = Rng(99);
    let (w, h, density) = (30.0, 12.0, 300.0);
    let mut cloud = PointCloud::with_origin([250_000.0, 2_650_000.0, 30.0]);
    let mut below = Vec::new();
    let n = (w * h * density) as usize;
    for i in 0..n {
        let (x, y) = (rng.uniform(0.0, w), rng.uniform(0.0, h));
        // 2 % crossfall and a 1 % grade.
        let mut z = 0.01 * x + 0.02 * (y - h / 2.0).abs() + rng.normal(0.01);
        let echo = (i as f64 * share).floor() != ((i + 1) as f64 * share).floor();
        if echo {
            z -= rng.uniform(0.3, 3.0);
        }
        below.push(echo);
        cloud.xyz.push([x as f32, y as f32, z as f32]);
        cloud.intensity.push(100);
        cloud.classification.push(0);
    }
    let mut classes = vec![0u8; cloud.len()];
    classify_ground(&cloud.xyz, params, &mut classes).unwrap();
    let road = below.iter().filter(|b| !**b).count();
    let found = (0..classes.len()).filter(|i| !below[*i] && classes[*i] == class::GROUND).count();
    let echoes_ground = (0..classes.len()).filter(|i| below[*i] && classes[*i] == class::GROUND).count();
    (found as f64 / road as f64, echoes_ground)
}

#[test]
fn echoes_below_the_road_do_not_pull_the_cloth_down() {
    // 0.3 % of the points below the surface: about one echo per cloth cell in three, so
    // neighbouring cells often both hold one and the despike alone cannot lift them.
    let (recall, echoes) = road_with_echoes_below(0.003, &CsfParams::default());
    eprintln!("supported floor: road recall {recall:.4}, echoes called ground {echoes}");
    assert!(recall >= 0.99, "road recall {recall:.4} with 0.3 % echoes below");
    assert_eq!(echoes, 0);
    // The plain lowest point per cell (the paper's IHV) is pinned by them.
    let plain = CsfParams { floor_support: 0, ..CsfParams::default() };
    let (recall_plain, _) = road_with_echoes_below(0.003, &plain);
    eprintln!("lowest point: road recall {recall_plain:.4}");
    assert!(recall_plain < 0.97, "without supported floors the echoes pull the cloth down ({recall_plain:.4})");
}
