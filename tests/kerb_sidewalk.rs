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
fn street(seed: u64) -> (Scene, Vec<u8>) {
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
