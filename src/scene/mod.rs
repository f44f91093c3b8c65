//! Deterministic synthetic mobile-mapping surveys: a street laid out by the Taiwan MOTC marking
//! rules, scanned by a simulated rotating profiler on a moving vehicle (first-return ray
//! casting, range noise, incidence- and range-dependent intensity, occlusion by cars, trees and
//! buildings), written as a real survey would be (`cloud.laz`, `trajectory.csv`) plus the truth
//! only `eval` and benchmarks read (`truth.geojson`, `truth_classes.bin`).
//!
//! Same preset + seed + options → byte-identical files, whatever the number of threads.
//!
//! A preset name may carry modifiers, `NAME+MOD+MOD` (so the CLI needs no extra flags):
//! `rgb` colours every point as a camera-coloured survey does (RGB written in LAS point format
//! 7), and `equal-paint` gives yellow paint the laser reflectance of white paint, so intensity
//! cannot tell them apart and only colour can (the test of colour from RGB).
//!
//! World defects (`defects.rs`: noise below and above the surface, kerbs, driveways, islands,
//! verges, concrete, worn paint, intensity fields, parked cars, crossing styles, paint sizes) are
//! modifiers too: `+defects`, `+no-defects`, `+NAME`, `+no-NAME`. They are off in `junction`,
//! `highway` and `curve` (whose files stay as they were) and on in `mixed`. A scene with any
//! defect on writes the truth class of every point into the LAS `classification` (the codes of
//! [`defects::truth`]) and the paint instance of every point into `truth_instance.bin`.
pub mod defects;
pub mod geom;
pub mod markings;
pub mod presets;
pub mod scanner;
pub mod world;

use crate::error::{Error, Result};
use crate::model::{Crs, Geometry, MarkingClass, PointCloud, Trajectory};
use markings::PlanGeometry;
use std::fmt::Write as _;
use std::path::Path;

/// A named scene design.
pub struct PresetInfo {
    pub name: &'static str,
    pub summary: &'static str,
}

static PRESETS: [PresetInfo; 4] = [
    PresetInfo {
        name: "junction",
        summary: "urban signalised 4-way junction, ~190 m drive: stop lines, ladder crosswalks on all arms, arrows, text, parked cars (~1.5 M points)",
    },
    PresetInfo {
        name: "highway",
        summary: "divided highway, 3 lanes each way, median barrier, on-ramp with merge (guiding) lines, arrows, speed text; 1 km by default (~5 M points)",
    },
    PresetInfo {
        name: "curve",
        summary: "two-way street on a 150 m radius bend, ~360 m: dashed, solid and double lines, stop line and crosswalk at the far end (~2 M points)",
    },
    PresetInfo {
        name: "mixed",
        summary: "every defect on: straight road with Italian paint (zebra with refuge island, 3/4.5 and 4.5/7.5 dashes) into a junction, Taiwan paint beyond (ladder, diagonal zebra), kerbs, driveways, verges, concrete, parked cars, noise (~4 M points)",
    },
];

/// The available presets.
pub fn presets() -> &'static [PresetInfo] {
    &PRESETS
}

static MODIFIERS: [PresetInfo; 2] = [
    PresetInfo {
        name: "rgb",
        summary: "colour every point (camera RGB with exposure and sensor noise; LAS point format 7)",
    },
    PresetInfo {
        name: "equal-paint",
        summary: "yellow paint with the laser reflectance of white paint: intensity cannot tell them apart",
    },
];

/// Modifiers a preset name may carry after `+` (e.g. `curve+rgb+equal-paint`).
pub fn modifiers() -> &'static [PresetInfo] {
    &MODIFIERS
}

/// A preset name split into the design and its modifiers.
struct PresetName<'a> {
    name: &'a str,
    rgb: bool,
    equal_paint: bool,
    /// Defect modifiers, in order.
    defects: Vec<&'a str>,
}

fn parse_preset(preset: &str) -> Result<PresetName<'_>> {
    let mut parts = preset.split('+');
    let mut out =
        PresetName { name: parts.next().unwrap_or_default(), rgb: false, equal_paint: false, defects: vec![] };
    for m in parts {
        match m {
            "rgb" => out.rgb = true,
            "equal-paint" => out.equal_paint = true,
            d if defects::Defects::none().apply(d) => out.defects.push(d),
            other => {
                let mut names: Vec<&str> = MODIFIERS.iter().map(|p| p.name).collect();
                names.extend(["defects", "no-defects"]);
                names.extend(defects::DEFECTS.iter().map(|d| d.name));
                let hint = crate::util::did_you_mean(other, &names)
                    .map(|n| format!(" (did you mean `{n}`?)"))
                    .unwrap_or_default();
                return Err(Error::usage(format!(
                    "unknown scene modifier `+{other}`{hint}; modifiers: {}",
                    names.iter().map(|n| format!("+{n}")).collect::<Vec<_>>().join(", ")
                )));
            }
        }
    }
    Ok(out)
}

#[derive(Clone, Debug)]
pub struct SceneOptions {
    /// Multiplies the scanner's line rate (and so the point count).
    pub density_scale: f64,
    /// Highway length in metres (other presets ignore it).
    pub length_m: Option<f64>,
}

impl Default for SceneOptions {
    fn default() -> Self {
        SceneOptions { density_scale: 1.0, length_m: None }
    }
}

/// One marking of the truth.
#[derive(Clone, Debug)]
pub struct TruthFeature {
    pub id: String,
    pub class: MarkingClass,
    pub style: Option<String>,
    pub color: Option<String>,
    pub width: f64,
    pub geometry: Geometry,
    /// Painted points of this class the scanner returned on the feature (0: never scanned,
    /// e.g. behind a median barrier). Lets `eval --set min_truth_points=N` score what the
    /// survey can show.
    pub scanned_points: usize,
    /// Share of the feature the scan observed: for lines, the 0.5 m steps along it holding at
    /// least one painted point; for footprints, min(1, points / 20).
    pub scanned_fraction: f64,
    /// Kind of crossing stripe (`zebra`, `ladder`, `border`, `diagonal`), for crossings drawn by
    /// the `crossings` defect.
    pub subtype: Option<String>,
    /// Paint age (0 fresh .. 1 old), when paint wears.
    pub paint_age: Option<f64>,
}

/// A generated survey in memory.
pub struct Scene {
    pub cloud: PointCloud,
    pub trajectory: Trajectory,
    pub truth: Vec<TruthFeature>,
    /// Per point, in cloud order: 2 ground, 64 + class index paint, 1 object or kerb face, 7 stray.
    pub truth_classes: Vec<u8>,
    /// Per point, in a defect scene: the truth feature index + 1 of the paint it is on (0: none);
    /// empty in a tidy scene.
    pub truth_instances: Vec<u32>,
    /// The defects the scene was built with.
    pub defects: defects::Defects,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct SceneSummary {
    pub points: usize,
    pub truth_features: usize,
    pub length_m: f64,
}

/// Trajectory sampling rate (Hz).
const TRAJECTORY_RATE: f64 = 20.0;

fn check_options(opts: &SceneOptions) -> Result<()> {
    if !(opts.density_scale.is_finite() && opts.density_scale > 0.0 && opts.density_scale <= 50.0) {
        return Err(Error::option("scene", "density_scale", format!("{} is not in (0, 50]", opts.density_scale)));
    }
    if let Some(l) = opts.length_m
        && !(l.is_finite() && (200.0..=200_000.0).contains(&l))
    {
        return Err(Error::option("scene", "length_m", format!("{l} m is not in [200, 200000]")));
    }
    Ok(())
}

/// Builds a scene in memory.
pub fn build(preset: &str, seed: u64, opts: &SceneOptions) -> Result<Scene> {
    build_with_defects(preset, seed, opts, None)
}

/// The defects a preset name switches on: the preset's default (`base` if given), then its
/// defect modifiers in order.
pub fn preset_defects(preset: &str, base: Option<&defects::Defects>) -> Result<defects::Defects> {
    let parsed = parse_preset(preset)?;
    let mut d = match base {
        Some(b) => b.clone(),
        None if parsed.name == "mixed" => defects::Defects::all(),
        None => defects::Defects::none(),
    };
    for m in &parsed.defects {
        d.apply(m);
    }
    Ok(d)
}

/// Builds a scene in memory with `defects` (None: the preset's default) and then the preset
/// name's defect modifiers.
pub fn build_with_defects(
    preset: &str,
    seed: u64,
    opts: &SceneOptions,
    defects: Option<&defects::Defects>,
) -> Result<Scene> {
    check_options(opts)?;
    let parsed = parse_preset(preset)?;
    let fx = preset_defects(preset, defects)?;
    let mut layout = match parsed.name {
        "junction" => presets::junction(seed, &fx),
        "curve" => presets::curve(seed, &fx),
        "highway" => presets::highway(seed, opts.length_m.unwrap_or(1000.0), &fx),
        "mixed" => presets::mixed(seed, &fx),
        other => {
            let names: Vec<&str> = PRESETS.iter().map(|p| p.name).collect();
            let hint =
                crate::util::did_you_mean(other, &names).map(|n| format!(" (did you mean `{n}`?)")).unwrap_or_default();
            return Err(Error::usage(format!("unknown scene preset `{other}`{hint}; presets: {}", names.join(", "))));
        }
    };
    layout.scan.line_rate *= opts.density_scale;
    layout.scan.rgb = parsed.rgb;
    if parsed.equal_paint {
        // Map the yellow reflectance range (0.35-0.5) onto the white one (0.6-0.8) in order, so
        // the draws (and every other part of the scene) stay as they were.
        for p in &mut layout.world.paints {
            if layout.plan.truth.get(p.feature as usize).is_some_and(|t| t.color == markings::Color::Yellow) {
                p.reflectance = 0.6 + (p.reflectance - 0.35) / 0.15 * 0.2;
            }
        }
    }
    defects::apply(&mut layout, &fx, seed);
    let lines = scanner::scan(&layout.world, &layout.drive, &layout.scan, seed);
    let total: usize = lines.iter().map(|l| l.xyz.len()).sum();
    let mut cloud = PointCloud::with_origin(layout.origin);
    cloud.crs = Some(Crs::from_epsg(3826));
    cloud.xyz.reserve_exact(total);
    cloud.intensity.reserve_exact(total);
    cloud.gps_time.reserve_exact(total);
    if parsed.rgb {
        cloud.rgb = Some(Vec::with_capacity(total));
    }
    let mut truth_classes = Vec::with_capacity(total);
    let (mut las_truth, mut instances) = (Vec::new(), Vec::new());
    if fx.any() {
        las_truth.reserve_exact(total);
        instances.reserve_exact(total);
    }
    for l in lines {
        las_truth.extend_from_slice(&l.truth);
        instances.extend_from_slice(&l.instance);
        cloud.xyz.extend_from_slice(&l.xyz);
        cloud.intensity.extend_from_slice(&l.intensity);
        cloud.gps_time.extend_from_slice(&l.time);
        truth_classes.extend_from_slice(&l.class);
        if let Some(c) = cloud.rgb.as_mut() {
            c.extend_from_slice(&l.rgb);
        }
    }
    // Tidy scenes: every point is written unclassified (0). Defect scenes carry the truth class
    // in `classification`, as the independent simulator's surveys do (the pipeline never reads
    // an input classification).
    cloud.classification = if fx.any() { las_truth } else { vec![0; total] };
    let trajectory = Trajectory { samples: layout.drive.trajectory(&layout.world, TRAJECTORY_RATE, layout.origin) };
    let mut truth = truth_features(&layout);
    count_scanned(&mut truth, &cloud, &truth_classes);
    Ok(Scene { cloud, trajectory, truth, truth_classes, truth_instances: instances, defects: fx })
}

fn truth_features(layout: &presets::Layout) -> Vec<TruthFeature> {
    let o = layout.origin;
    let lift = |p: &[f64; 2]| [o[0] + p[0], o[1] + p[1], o[2] + layout.world.ground_at(*p).z];
    let mut per_class = [0usize; 6];
    layout
        .plan
        .truth
        .iter()
        .enumerate()
        .map(|(i, t)| {
            let k = t.class.index() as usize;
            per_class[k] += 1;
            let geometry = match &t.geometry {
                PlanGeometry::LineString(pts) => Geometry::LineString(pts.iter().map(lift).collect()),
                PlanGeometry::Polygon(pts) => Geometry::Polygon(pts.iter().map(lift).collect()),
            };
            TruthFeature {
                id: format!("{}-{:04}", t.class.as_str(), per_class[k]),
                class: t.class,
                style: t.style.map(str::to_string),
                color: Some(t.color.as_str().to_string()),
                width: t.width,
                geometry,
                scanned_points: 0,
                scanned_fraction: 0.0,
                subtype: t.subtype.map(str::to_string),
                paint_age: layout.world.paint_age(i as u32),
            }
        })
        .collect()
}

/// Counts, per truth feature, the painted points of its class that lie on it (inside the
/// footprint, or within half the width plus 3 cm of a centre line).
fn count_scanned(truth: &mut [TruthFeature], cloud: &PointCloud, classes: &[u8]) {
    use rayon::prelude::*;
    let cell = 1.0f64;
    let mut grid: std::collections::HashMap<(i64, i64), Vec<(f64, f64, u8)>> = Default::default();
    for (i, c) in classes.iter().enumerate() {
        if *c >= crate::model::cloud::class::MARKING_BASE {
            let p = cloud.world(i);
            grid.entry(((p[0] / cell).floor() as i64, (p[1] / cell).floor() as i64))
                .or_default()
                .push((p[0], p[1], *c));
        }
    }
    truth.par_iter_mut().for_each(|t| {
        let code = t.class.las_class();
        let pts = t.geometry.points();
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        for p in pts {
            lo = [lo[0].min(p[0]), lo[1].min(p[1])];
            hi = [hi[0].max(p[0]), hi[1].max(p[1])];
        }
        let pad = t.width / 2.0 + 0.05;
        let mut n = 0;
        let mut along: Vec<f64> = Vec::new();
        for gx in ((lo[0] - pad) / cell).floor() as i64..=((hi[0] + pad) / cell).floor() as i64 {
            for gy in ((lo[1] - pad) / cell).floor() as i64..=((hi[1] + pad) / cell).floor() as i64 {
                for &(x, y, c) in grid.get(&(gx, gy)).map(|v| v.as_slice()).unwrap_or(&[]) {
                    if c == code && on_feature(&t.geometry, t.width, x, y) {
                        n += 1;
                        if let Geometry::LineString(line) = &t.geometry {
                            along.push(distance_along(line, x, y));
                        }
                    }
                }
            }
        }
        t.scanned_points = n;
        t.scanned_fraction = match &t.geometry {
            Geometry::LineString(line) => {
                let len: f64 = line.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum();
                let bins = ((len / 0.5).ceil() as usize).max(1);
                let mut seen = vec![false; bins];
                for a in along {
                    seen[((a / 0.5) as usize).min(bins - 1)] = true;
                }
                seen.iter().filter(|s| **s).count() as f64 / bins as f64
            }
            Geometry::Polygon(_) => (n as f64 / 20.0).min(1.0),
        };
    });
}

/// Distance along `line` of the foot point of (x, y).
fn distance_along(line: &[[f64; 3]], x: f64, y: f64) -> f64 {
    let mut best = (f64::MAX, 0.0);
    let mut start = 0.0;
    for w in line.windows(2) {
        let (a, b) = (w[0], w[1]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let l2 = dx * dx + dy * dy;
        let t = if l2 > 0.0 { (((x - a[0]) * dx + (y - a[1]) * dy) / l2).clamp(0.0, 1.0) } else { 0.0 };
        let d = (x - a[0] - t * dx).hypot(y - a[1] - t * dy);
        if d < best.0 {
            best = (d, start + t * l2.sqrt());
        }
        start += l2.sqrt();
    }
    best.1
}

fn on_feature(g: &Geometry, width: f64, x: f64, y: f64) -> bool {
    match g {
        Geometry::Polygon(ring) => {
            let mut inside = false;
            for w in ring.windows(2) {
                let (a, b) = (w[0], w[1]);
                if (a[1] > y) != (b[1] > y) && x < a[0] + (y - a[1]) / (b[1] - a[1]) * (b[0] - a[0]) {
                    inside = !inside;
                }
            }
            inside
        }
        Geometry::LineString(line) => line.windows(2).any(|w| {
            let (a, b) = (w[0], w[1]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let l2 = dx * dx + dy * dy;
            let t = if l2 > 0.0 { (((x - a[0]) * dx + (y - a[1]) * dy) / l2).clamp(0.0, 1.0) } else { 0.0 };
            (x - a[0] - t * dx).hypot(y - a[1] - t * dy) <= width / 2.0 + 0.03
        }),
    }
}

/// The truth as GeoJSON text (RFC 7946 layout plus the legacy named-CRS member for EPSG:3826),
/// coordinates with fixed millimetre decimals so the bytes are stable.
pub fn truth_geojson(truth: &[TruthFeature]) -> String {
    let mut s = String::with_capacity(256 + truth.len() * 400);
    s.push_str("{\"type\":\"FeatureCollection\",\"crs\":{\"type\":\"name\",\"properties\":{\"name\":\"urn:ogc:def:crs:EPSG::3826\"}},\"features\":[\n");
    let json = |v: &str| serde_json::to_string(v).expect("strings always serialise");
    for (i, f) in truth.iter().enumerate() {
        let coords = |pts: &[[f64; 3]]| {
            pts.iter().map(|p| format!("[{:.3},{:.3},{:.3}]", p[0], p[1], p[2])).collect::<Vec<_>>().join(",")
        };
        let geometry = match &f.geometry {
            Geometry::LineString(p) => format!("{{\"type\":\"LineString\",\"coordinates\":[{}]}}", coords(p)),
            Geometry::Polygon(p) => {
                format!("{{\"type\":\"Polygon\",\"coordinates\":[[{}]]}}", coords(p))
            }
        };
        let _ = write!(
            s,
            "{{\"type\":\"Feature\",\"properties\":{{\"id\":{},\"class\":{}",
            json(&f.id),
            json(f.class.as_str())
        );
        if let Some(style) = &f.style {
            let _ = write!(s, ",\"style\":{}", json(style));
        }
        if let Some(color) = &f.color {
            let _ = write!(s, ",\"color\":{}", json(color));
        }
        if let Some(sub) = &f.subtype {
            let _ = write!(s, ",\"subtype\":{}", json(sub));
        }
        if let Some(age) = f.paint_age {
            let _ = write!(s, ",\"paint_age\":{age:.3}");
        }
        let _ = write!(
            s,
            ",\"width\":{:.3},\"scanned_points\":{},\"scanned_fraction\":{:.3}}},\"geometry\":{}}}",
            f.width, f.scanned_points, f.scanned_fraction, geometry
        );
        s.push_str(if i + 1 < truth.len() { ",\n" } else { "\n" });
    }
    s.push_str("]}\n");
    s
}

/// Builds the scene and writes `cloud.laz`, `trajectory.csv`, `truth.geojson` and
/// `truth_classes.bin` into `out_dir` (created if missing), each atomically.
pub fn generate(preset: &str, seed: u64, opts: &SceneOptions, out_dir: &Path) -> Result<SceneSummary> {
    generate_with_defects(preset, seed, opts, None, out_dir)
}

/// [`generate`] with `defects` (see [`build_with_defects`]); a defect scene also writes
/// `truth_instance.bin` (u32 little-endian per point).
pub fn generate_with_defects(
    preset: &str,
    seed: u64,
    opts: &SceneOptions,
    defects: Option<&defects::Defects>,
    out_dir: &Path,
) -> Result<SceneSummary> {
    let scene = build_with_defects(preset, seed, opts, defects)?;
    std::fs::create_dir_all(out_dir).map_err(|e| Error::io(out_dir, e))?;
    crate::io::las::write(&out_dir.join("cloud.laz"), &scene.cloud)?;
    crate::util::write_atomic(&out_dir.join("trajectory.csv"), scene.trajectory.to_csv().as_bytes())?;
    crate::util::write_atomic(&out_dir.join("truth.geojson"), truth_geojson(&scene.truth).as_bytes())?;
    crate::util::write_atomic(&out_dir.join("truth_classes.bin"), &scene.truth_classes)?;
    if scene.defects.any() {
        let bytes: Vec<u8> = scene.truth_instances.iter().flat_map(|i| i.to_le_bytes()).collect();
        crate::util::write_atomic(&out_dir.join("truth_instance.bin"), &bytes)?;
    }
    Ok(SceneSummary {
        points: scene.cloud.len(),
        truth_features: scene.truth.len(),
        length_m: scene.trajectory.length(),
    })
}
