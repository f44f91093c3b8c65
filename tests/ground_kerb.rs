//! The `kerb` stage on a synthetic street: a straight-curve-straight trajectory, a crowned
//! carriageway with kerbs at known offsets (+8.75 m left, −5.25 m right), sidewalks, a lowered
//! kerb at a driveway, a parked car hiding the kerb, and painted markings on the carriageway.
use roadcode::model::cloud::class;
use roadcode::model::{PointCloud, TrackIndex, Trajectory, TrajectorySample};
use roadcode::steps::kerb::{Kerb, KerbParams, find_edges, project_ground};
use roadcode::steps::{Options, Step, StepInput};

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

const ORIGIN: [f64; 3] = [302_000.0, 2_771_000.0, 20.0];
const STRAIGHT1: f64 = 60.0;
const RADIUS: f64 = 60.0;
const ARC: f64 = 60.0; // arc length, turning left
const STRAIGHT2: f64 = 40.0;
const LENGTH: f64 = STRAIGHT1 + ARC + STRAIGHT2;
const LEFT_KERB: f64 = 8.75;
const RIGHT_KERB: f64 = 5.25;
const SIDEWALK: f64 = 3.0;

/// Centre-line position (local) and direction (math angle) at station `s`.
fn centre(s: f64) -> ([f64; 2], f64) {
    if s <= STRAIGHT1 {
        return ([s, 0.0], 0.0);
    }
    let a = ((s - STRAIGHT1).min(ARC)) / RADIUS;
    let p = [STRAIGHT1 + RADIUS * a.sin(), RADIUS * (1.0 - a.cos())];
    if s <= STRAIGHT1 + ARC {
        return (p, a);
    }
    let d = s - STRAIGHT1 - ARC;
    ([p[0] + d * a.cos(), p[1] + d * a.sin()], a)
}

fn trajectory() -> Trajectory {
    let samples = (0..=(LENGTH as usize))
        .map(|i| {
            let (p, a) = centre(i as f64);
            TrajectorySample {
                time: i as f64 * 0.1,
                x: ORIGIN[0] + p[0],
                y: ORIGIN[1] + p[1],
                z: ORIGIN[2] + 2.0,
                heading: 90.0 - a.to_degrees(),
                roll: 0.0,
                pitch: 0.0,
            }
        })
        .collect();
    Trajectory { samples }
}

/// Street options: kerbs on or off; returns the cloud (all ground, class 2) and the number of
/// marking points painted on the carriageway (intensity 2000).
fn street(seed: u64, kerbs: bool, density: f64) -> (PointCloud, usize) {
    let mut rng = Rng(seed);
    let mut cloud = PointCloud::with_origin(ORIGIN);
    let (o_min, o_max) = if kerbs { (-(RIGHT_KERB + SIDEWALK), LEFT_KERB + SIDEWALK) } else { (-20.0, 20.0) };
    let n = (LENGTH * (o_max - o_min) * density) as usize;
    let mut markings = 0;
    for _ in 0..n {
        let s = rng.uniform(0.0, LENGTH);
        let o = rng.uniform(o_min, o_max);
        // Parked car against the left kerb at stations 30-34.5: no ground under or behind it
        // up to the kerb.
        if kerbs && (30.0..34.5).contains(&s) && (6.8..LEFT_KERB + 0.4).contains(&o) {
            continue;
        }
        let kerb = if o >= 0.0 { LEFT_KERB } else { RIGHT_KERB };
        // Driveway: the right kerb is dropped to the road level for 4 m.
        let driveway = o < 0.0 && (90.0..94.0).contains(&s);
        let crown = 0.3 + 0.01 * s;
        let mut z = crown - 0.02 * o.abs();
        if kerbs && o.abs() >= kerb && !driveway {
            z = crown - 0.02 * kerb + 0.15 + 0.02 * (o.abs() - kerb);
        }
        let lane_line = (3.4..3.55).contains(&o) || (-1.95..-1.8).contains(&o);
        let intensity = if lane_line { 2000 } else { 300 };
        markings += usize::from(lane_line);
        let (c, a) = centre(s);
        let (x, y) = (c[0] - o * a.sin(), c[1] + o * a.cos());
        cloud.xyz.push([x as f32, y as f32, (z + rng.normal(0.01)) as f32]);
        cloud.intensity.push(intensity);
        cloud.classification.push(class::GROUND);
    }
    (cloud, markings)
}

#[test]
fn kerbs_are_found_at_known_offsets_on_a_curved_street() {
    let (cloud, _) = street(5, true, 60.0);
    let track = TrackIndex::new(&trajectory(), ORIGIN, 30.0);
    let coords = project_ground(&cloud, &track);
    let edges = find_edges(&cloud, &coords, &KerbParams::default()).unwrap().unwrap();
    let (mut good_left, mut good_right, mut total) = (0, 0, 0);
    for b in 0..edges.left.len() {
        let station = edges.station0 + (b as f64 + 0.5) * edges.bin;
        let (l, r) = edges.at(station);
        total += 1;
        good_left += usize::from((l - LEFT_KERB).abs() <= 0.15);
        good_right += usize::from((r - RIGHT_KERB).abs() <= 0.15);
    }
    let (fl, fr) = (good_left as f64 / total as f64, good_right as f64 / total as f64);
    eprintln!("within 0.15 m: left {fl:.3} right {fr:.3} of {total} stations");
    assert!(total as f64 >= LENGTH - 2.0, "{total} stations");
    assert!(fl >= 0.9 && fr >= 0.9, "left {fl:.3} right {fr:.3}");
    // The parked car and the driveway were bridged, not replaced by the fallback.
    for s in [32.0, 92.0] {
        let (l, r) = edges.at(s);
        assert!((l - LEFT_KERB).abs() < 0.3 && (r - RIGHT_KERB).abs() < 0.3, "station {s}: {l} {r}");
    }
}

#[test]
fn markings_on_the_carriageway_survive_and_the_sidewalk_is_dropped() {
    let (cloud, markings) = street(9, true, 40.0);
    let track = TrackIndex::new(&trajectory(), ORIGIN, 30.0);
    let opts = Options::defaults("kerb", Kerb.info().options);
    let (out, report) = Kerb.run(StepInput { cloud: cloud.clone(), track: Some(&track) }, &opts).unwrap();
    assert!(out.classification.iter().all(|c| *c == class::ROAD_SURFACE));
    let kept_markings = out.intensity.iter().filter(|i| **i == 2000).count();
    assert_eq!(kept_markings, markings, "every marking point is on the carriageway");
    // Points beyond the kerbs (sidewalks, 3 m each side) are gone; the carriageway is 14 m of
    // the 20 m cross-section.
    let kept = out.len() as f64 / cloud.len() as f64;
    assert!((kept - 14.0 / 20.0).abs() < 0.02, "kept fraction {kept:.3}");
    let fig = |name: &str| report.figures.iter().find(|f| f.0 == name).map(|f| f.1).unwrap();
    assert!(fig("kerb_found_left") > 0.85 && fig("kerb_found_right") > 0.85, "{:?}", report.figures);
    assert!((fig("mean_width") - (LEFT_KERB + RIGHT_KERB)).abs() < 0.2, "{:?}", report.figures);
    assert_eq!(report.points_out, out.len());

    // Without dropping, every point is kept and only ground classes change.
    let mut keep_all = opts.clone();
    keep_all.set(Kerb.info().options, "drop_outside", roadcode::steps::options::RawValue::Bool(false), "test").unwrap();
    let (all, _) = Kerb.run(StepInput { cloud: cloud.clone(), track: Some(&track) }, &keep_all).unwrap();
    assert_eq!(all.len(), cloud.len());
    let road = all.classification.iter().filter(|c| **c == class::ROAD_SURFACE).count();
    assert_eq!(road, out.len());
    assert!(all.classification.iter().all(|c| *c == class::ROAD_SURFACE || *c == class::GROUND));
}

#[test]
fn without_kerbs_the_fallback_half_width_is_used() {
    let (cloud, markings) = street(13, false, 15.0);
    let track = TrackIndex::new(&trajectory(), ORIGIN, 30.0);
    let p = KerbParams::default();
    let coords = project_ground(&cloud, &track);
    let edges = find_edges(&cloud, &coords, &p).unwrap().unwrap();
    assert!(edges.left.iter().chain(&edges.right).all(|w| *w == p.max_half_width));
    assert_eq!(edges.kerbs_left + edges.kerbs_right, 0);
    let opts = Options::defaults("kerb", Kerb.info().options);
    let (out, report) = Kerb.run(StepInput { cloud: cloud.clone(), track: Some(&track) }, &opts).unwrap();
    let fig = |name: &str| report.figures.iter().find(|f| f.0 == name).map(|f| f.1).unwrap();
    assert_eq!(fig("kerb_found_left"), 0.0);
    assert!((fig("mean_width") - 2.0 * p.max_half_width).abs() < 1e-9);
    // 30 m of the 40 m cross-section is within the fallback half width.
    let kept = out.len() as f64 / cloud.len() as f64;
    assert!((kept - 0.75).abs() < 0.03, "kept fraction {kept:.3}");
    assert_eq!(out.intensity.iter().filter(|i| **i == 2000).count(), markings);
}

#[test]
fn kerb_needs_the_trajectory_and_tolerates_degenerate_clouds() {
    let opts = Options::defaults("kerb", Kerb.info().options);
    let e = Kerb.run(StepInput { cloud: PointCloud::default(), track: None }, &opts).unwrap_err().to_string();
    assert!(e.contains("trajectory"), "{e}");
    let track = TrackIndex::new(&trajectory(), ORIGIN, 30.0);
    // Empty in, empty out.
    let (out, _) = Kerb.run(StepInput { cloud: PointCloud::with_origin(ORIGIN), track: Some(&track) }, &opts).unwrap();
    assert!(out.is_empty());
    // One point; identical points; a NaN point; points far from the track; non-ground only.
    let mut odd = PointCloud::with_origin(ORIGIN);
    for (p, c) in [
        ([1.0f32, 0.5, 0.2], class::GROUND),
        ([1.0, 0.5, 0.2], class::GROUND),
        ([f32::NAN, 0.0, 0.0], class::GROUND),
        ([1.0e6, -1.0e6, 5.0], class::GROUND),
        ([2.0, 1.0, 3.0], class::UNCLASSIFIED),
    ] {
        odd.xyz.push(p);
        odd.intensity.push(0);
        odd.classification.push(c);
    }
    let (out, report) = Kerb.run(StepInput { cloud: odd.clone(), track: Some(&track) }, &opts).unwrap();
    assert_eq!(out.len(), 2, "the two identical road points remain");
    assert!(report.figures.iter().all(|f| f.1.is_finite()));
    let mut only_non_ground = odd.clone();
    only_non_ground.classification.fill(class::UNCLASSIFIED);
    let (out, _) = Kerb.run(StepInput { cloud: only_non_ground, track: Some(&track) }, &opts).unwrap();
    assert!(out.is_empty());
}

#[test]
fn kerb_output_is_deterministic() {
    let (cloud, _) = street(21, true, 20.0);
    let track = TrackIndex::new(&trajectory(), ORIGIN, 30.0);
    let opts = Options::defaults("kerb", Kerb.info().options);
    let a = Kerb.run(StepInput { cloud: cloud.clone(), track: Some(&track) }, &opts).unwrap();
    let b = Kerb.run(StepInput { cloud, track: Some(&track) }, &opts).unwrap();
    assert_eq!(a.0, b.0);
    assert_eq!(format!("{:?}", a.1.figures), format!("{:?}", b.1.figures));
}
