//! The `kerb` stage on a generated street whose sidewalks stand out by their texture more than
//! by their height, as in the independent simulator's surveys (`foreign-mls-karlsruhe`): kerbs
//! lower than `min_step` (2-4.5 cm), dropped kerbs at driveways, rough grass verges, parked cars
//! shadowing the kerb, and sidewalk paving rougher than asphalt (±2 cm against the road's
//! range noise). The scene library draws smooth sidewalks, so their paving roughness is added
//! here to the points its per-point truth calls sidewalk.
//!
//! The ground filter is taken as perfect (the truth's ground, road and paint points, nothing
//! else), so the figures are the kerb stage's own.
use roadcode::model::TrackIndex;
use roadcode::model::cloud::class;
use roadcode::scene::defects::{Defects, truth as tc};
use roadcode::scene::geom::SplitMix64;
use roadcode::scene::{self, Scene, SceneOptions};
use roadcode::steps::kerb::Kerb;
use roadcode::steps::options::RawValue;
use roadcode::steps::{Options, Step, StepInput};

/// Height spread of the sidewalk paving added to the scene (m).
const PAVING_SIGMA: f64 = 0.02;

/// A junction street with low kerbs, driveways, verges and parked cars; its ground as the
/// kerb stage sees it (class 2) and each point's truth class.
pub fn street(seed: u64) -> (Scene, Vec<u8>) {
    let mut d = Defects::none();
    for name in ["kerbs", "verges", "parked-cars"] {
        assert!(d.set(name, true), "{name}");
    }
    d.ranges.kerb_height = (0.02, 0.045);
    let opts = SceneOptions { density_scale: 1.0, length_m: None };
    let mut s = scene::build_with_defects("junction", seed, &opts, Some(&d)).unwrap();
    let mut rng = SplitMix64::new(seed ^ 0x51DE_3A1C);
    let keep: Vec<bool> =
        s.cloud.classification.iter().map(|c| matches!(*c, tc::GROUND | tc::ROAD | tc::PAINT)).collect();
    let mut truth = Vec::new();
    let mut cloud = s.cloud.filtered(&keep);
    for (p, c) in cloud.xyz.iter_mut().zip(cloud.classification.iter_mut()) {
        if *c == tc::GROUND {
            p[2] += (PAVING_SIGMA * rng.normal()) as f32;
        }
        truth.push(*c);
        *c = class::GROUND;
    }
    s.cloud = cloud;
    (s, truth)
}

/// Runs the kerb stage (defaults, every point kept) with `set` overrides; returns per truth
/// class (sidewalk 2, road 11, paint 67) the share of its points called road surface.
fn road_share(s: &Scene, truth: &[u8], set: &[(&str, RawValue)]) -> [f64; 3] {
    let track = TrackIndex::new(&s.trajectory, s.cloud.origin, 60.0);
    let mut opts = Options::defaults("kerb", Kerb.info().options);
    let specs = Kerb.info().options;
    opts.set(specs, "drop_outside", RawValue::Bool(false), "test").unwrap();
    for (k, v) in set {
        opts.set(specs, k, v.clone(), "test").unwrap();
    }
    let (out, _) = Kerb.run(StepInput { cloud: s.cloud.clone(), track: Some(&track) }, &opts).unwrap();
    assert_eq!(out.len(), truth.len());
    [tc::GROUND, tc::ROAD, tc::PAINT].map(|want| {
        let (mut all, mut road) = (0usize, 0usize);
        for (c, t) in out.classification.iter().zip(truth) {
            if *t == want {
                all += 1;
                road += usize::from(*c == class::ROAD_SURFACE);
            }
        }
        road as f64 / all.max(1) as f64
    })
}

#[test]
fn rough_sidewalks_behind_low_kerbs_are_not_road_surface() {
    for seed in [1, 2] {
        let (s, truth) = street(seed);
        let [sidewalk, road, paint] = road_share(&s, &truth, &[]);
        eprintln!("seed {seed}: road surface: sidewalk {sidewalk:.4} road {road:.4} paint {paint:.4}");
        // Without the roughness test (the rise alone) most of the sidewalk is road surface.
        let off = road_share(&s, &truth, &[("rough_ratio", RawValue::Float(0.0))]);
        eprintln!("seed {seed}: rough_ratio 0: sidewalk {:.4} road {:.4} paint {:.4}", off[0], off[1], off[2]);
        assert!(sidewalk <= 0.1, "seed {seed}: {sidewalk:.4} of the sidewalk points are road surface");
        assert!(road >= 0.99, "seed {seed}: only {road:.4} of the carriageway points are road surface");
        assert!(paint >= 0.99, "seed {seed}: only {paint:.4} of the paint points are road surface");
    }
}

/// Half width of the junction preset's main road (its kerb lines, m) and the first offset of
/// the cross road's crossings (3 m past the main road's edge).
const MAIN_KERB: f64 = 8.5;
const SIDE_CROSSING: f64 = 11.5;
/// Height of the refuge islands added in the side road's mouths (m).
const REFUGE_HEIGHT: f64 = 0.15;

/// [`street`] with a raised refuge island in each mouth of the cross road, between the main
/// road's kerb line and the crossing, 2 m along the main road on the cross road's centre line:
/// the profiles through it find an edge there, and the mouth on either side of it (4.5 m) is a
/// gap they bridge. Its points are sidewalk-like ground (truth class 2).
pub fn street_with_refuges(seed: u64) -> (Scene, Vec<u8>) {
    let (mut s, mut truth) = street(seed);
    let track = TrackIndex::new(&s.trajectory, s.cloud.origin, 60.0);
    // The two roads cross at the local origin.
    let centre = track.project_local([0.0, 0.0]).station;
    for (p, t) in s.cloud.xyz.iter_mut().zip(truth.iter_mut()) {
        let c = track.project_cloud_point(p, s.cloud.origin);
        if (c.station - centre).abs() <= 1.0 && (MAIN_KERB + 0.6..SIDE_CROSSING - 0.3).contains(&c.offset.abs()) {
            p[2] += REFUGE_HEIGHT as f32;
            *t = tc::GROUND;
        }
    }
    (s, truth)
}

/// Half width of the cross road (its kerb lines, m), and how far past the main road's kerb line
/// its paint is counted: its crossings and stop lines (farther out, the side road is sampled by
/// a point or two per plan cell, too few to tell its texture).
const SIDE_HALF: f64 = 5.5;
const SIDE_REACH: f64 = 8.5;

/// Runs the kerb stage as [`road_share`] does; per truth class (sidewalk, main-road carriageway,
/// paint on the main road, paint on the cross road from the main road's kerb line to
/// [`SIDE_REACH`] past it: its crossings and stop lines) the share of its points called road
/// surface.
fn side_road_share(s: &Scene, truth: &[u8], set: &[(&str, RawValue)]) -> [f64; 4] {
    let track = TrackIndex::new(&s.trajectory, s.cloud.origin, 60.0);
    let specs = Kerb.info().options;
    let mut opts = Options::defaults("kerb", specs);
    opts.set(specs, "drop_outside", RawValue::Bool(false), "test").unwrap();
    for (k, v) in set {
        opts.set(specs, k, v.clone(), "test").unwrap();
    }
    let (out, _) = Kerb.run(StepInput { cloud: s.cloud.clone(), track: Some(&track) }, &opts).unwrap();
    let centre = track.project_local([0.0, 0.0]).station;
    let (mut all, mut road) = ([0usize; 4], [0usize; 4]);
    for ((c, t), p) in out.classification.iter().zip(truth).zip(&s.cloud.xyz) {
        let at = track.project_cloud_point(p, s.cloud.origin);
        let (offset, along) = (at.offset.abs(), (at.station - centre).abs());
        let k = match *t {
            tc::GROUND => 0,
            tc::ROAD if offset < MAIN_KERB => 1,
            tc::PAINT if offset < MAIN_KERB => 2,
            tc::PAINT if along < SIDE_HALF && offset < MAIN_KERB + SIDE_REACH => 3,
            _ => continue,
        };
        all[k] += 1;
        road[k] += usize::from(*c == class::ROAD_SURFACE);
    }
    [0, 1, 2, 3].map(|k| road[k] as f64 / all[k].max(1) as f64)
}

/// A side road leaves through a junction mouth with no kerb across it; its crossing lies a few
/// metres into it, between its own kerbs, here behind a refuge island in the mouth (as at the
/// foreign survey's side roads). The profiles from the trajectory meet the island first and
/// bridge its edge across the mouth, cutting the side road off; followed in plan from the
/// carriageway, the side road is road surface again, and the sidewalks (low kerbs, rough
/// paving) and the island stay out.
#[test]
fn side_road_crossings_behind_a_refuge_island_stay_road_surface() {
    for seed in [1, 2] {
        let (s, truth) = street_with_refuges(seed);
        // The profile's half width (tw-default), and mouths on either side of the island
        // narrower than max_gap.
        let wide = [("max_half_width", RawValue::Float(30.0)), ("max_gap", RawValue::Float(8.0))];
        let on = side_road_share(&s, &truth, &wide);
        let mut off_set = wide.to_vec();
        off_set.push(("follow_road", RawValue::Bool(false)));
        let off = side_road_share(&s, &truth, &off_set);
        for (name, f) in [("follow_road", on), ("off", off)] {
            eprintln!(
                "seed {seed}: {name:11}: sidewalk {:.4} road {:.4} paint {:.4} side-road paint {:.4}",
                f[0], f[1], f[2], f[3]
            );
        }
        assert!(off[3] < 0.1, "seed {seed}: the island's edge should cut the side road off ({:.4})", off[3]);
        // measured 0.76 / 0.79 (seeds 1 / 2): the cells at the crossings' far ends hold too few
        // points to tell their texture, and the follower stops there
        assert!(on[3] >= 0.7, "seed {seed}: only {:.4} of the side road's paint is road surface", on[3]);
        assert!(
            on[0] <= 0.05 && on[0] <= off[0] + 0.015,
            "seed {seed}: sidewalk {:.4} as road (off: {:.4})",
            on[0],
            off[0]
        );
        assert!(on[1] >= 0.99 && on[2] >= 0.99, "seed {seed}: road {:.4} paint {:.4}", on[1], on[2]);
    }
}
