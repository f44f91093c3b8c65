//! `roadcode run`: the whole Path A job over one survey. Streams the cloud into tiles along the
//! trajectory, runs the profile's stage chain per tile (ground and cluster results cached),
//! keeps each tile's features by centroid (stitching across borders), assembles lane-line
//! chains over the whole survey, and writes every output into a staging folder that is renamed
//! into place only when everything succeeded.
use super::cache::{Cache, Dec, Enc};
use super::profile::Profile;
use super::report::{InputReport, RulesReport, RunReport, StageReport};
use super::tiles::{self, Tile};
use crate::classify::{self, Piece, RuleEngine};
use crate::error::{Error, Result};
use crate::io::las::PulseFields;
use crate::model::cloud::class;
use crate::model::{Candidate, Crs, PointCloud, TrackIndex, Trajectory};
use crate::steps::intensity::IntensityModel;
use crate::steps::{self, StepInput, voxel};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Everything `run` needs besides the rules.
#[derive(Debug, Clone)]
pub struct RunRequest {
    pub cloud: PathBuf,
    pub trajectory: PathBuf,
    pub out: PathBuf,
    pub profile: Profile,
    /// `--crs`: asserted CRS; an error when the file declares another, unless `assign_crs`.
    pub crs_flag: Option<Crs>,
    pub assign_crs: bool,
    /// Cache folder (`None`: no cache).
    pub cache_dir: Option<PathBuf>,
    pub show_progress: bool,
    /// Set when `trajectory` is an estimate (`--trajectory auto`): the run warns with it.
    pub trajectory_note: Option<String>,
}

impl RunRequest {
    /// The plain request: CRS from the file, no stage cache, no progress bars.
    pub fn new(cloud: &Path, trajectory: &Path, out: &Path, profile: Profile) -> Self {
        RunRequest {
            cloud: cloud.to_path_buf(),
            trajectory: trajectory.to_path_buf(),
            out: out.to_path_buf(),
            profile,
            crs_flag: None,
            assign_crs: false,
            cache_dir: None,
            show_progress: false,
            trajectory_note: None,
        }
    }
}

/// Rule-file identity for the report.
#[derive(Debug, Clone)]
pub struct RulesIdentity {
    pub path: PathBuf,
    pub id: String,
    pub version: String,
    pub hash: String,
}

impl RulesIdentity {
    /// The identity of a loaded rule file (standard id, version, source hash).
    pub fn of(path: &Path, rules: &crate::rules::RuleSet) -> Self {
        let st = rules.standard();
        RulesIdentity {
            path: path.to_path_buf(),
            id: st.id.clone(),
            version: st.version.clone(),
            hash: rules.source_hash().to_string(),
        }
    }
}

pub struct RunOutcome {
    pub report: RunReport,
    pub candidates: Vec<Candidate>,
}

/// What `--dry-run` resolves without touching the points.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Plan {
    pub cloud: crate::io::las::LasInfo,
    pub crs: Option<String>,
    pub trajectory_samples: usize,
    pub trajectory_length_m: f64,
    pub tiles: Vec<Tile>,
    pub chain: Vec<String>,
    pub stages: BTreeMap<String, crate::steps::Options>,
    pub outputs: Vec<String>,
    pub warnings: Vec<String>,
}

/// Resolves the CRS from the file and the flag; `warnings` collects the missing-CRS case.
fn resolve_crs(req: &RunRequest, file_crs: Option<Crs>, warnings: &mut Vec<String>) -> Result<Option<Crs>> {
    match (file_crs, &req.crs_flag) {
        (Some(f), Some(flag)) if f.epsg.is_some() && f.epsg != flag.epsg && !req.assign_crs => Err(Error::input(
            &req.cloud,
            "CRS record",
            format!(
                "the file declares {} but --crs says {} (use --assign-crs to override the file)",
                f.name(),
                flag.name()
            ),
        )),
        (_, Some(flag)) => Ok(Some(flag.clone())),
        (Some(f), None) => Ok(Some(f)),
        (None, None) => {
            warnings.push(format!("{}: no CRS record and no --crs; outputs will carry no CRS", req.cloud.display()));
            Ok(None)
        }
    }
}

fn output_names(p: &Profile) -> Vec<String> {
    let mut v = vec!["features.geojson".to_string(), "project.gpkg".to_string(), "report.json".to_string()];
    if p.outputs.classified_cloud != "none" {
        v.push(format!("cloud.{}", p.outputs.classified_cloud));
        v.push("cloud.stage".into()); // last stage survived per point (export::las::stage)
    }
    if p.outputs.pcd {
        v.push("ground.pcd".into());
        v.push("markings.pcd".into());
    }
    if p.outputs.shapefile {
        v.push("shp/<layer>.shp".into());
    }
    v
}

fn check_overlap(req: &RunRequest, info: &crate::io::las::LasInfo, traj: &Trajectory) -> Result<()> {
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for s in &traj.samples {
        lo = [lo[0].min(s.x), lo[1].min(s.y)];
        hi = [hi[0].max(s.x), hi[1].max(s.y)];
    }
    let reach = req.profile.stage("corridor").f64("max_offset");
    let disjoint = info.max[0] < lo[0] - reach
        || info.min[0] > hi[0] + reach
        || info.max[1] < lo[1] - reach
        || info.min[1] > hi[1] + reach;
    if disjoint {
        return Err(Error::input(
            &req.trajectory,
            "x,y",
            format!(
                "the trajectory ({:.1}..{:.1}, {:.1}..{:.1}) does not overlap the cloud {} ({:.1}..{:.1}, {:.1}..{:.1}); same CRS?",
                lo[0],
                hi[0],
                lo[1],
                hi[1],
                req.cloud.display(),
                info.min[0],
                info.max[0],
                info.min[1],
                info.max[1]
            ),
        ));
    }
    Ok(())
}

/// Validates inputs, profile and CRS and returns the plan, reading only headers.
pub fn plan(req: &RunRequest) -> Result<Plan> {
    let info = super::source::info(&req.cloud)?;
    if info.points == 0 {
        return Err(Error::input(&req.cloud, "header", "the cloud has no points"));
    }
    let traj = Trajectory::load_csv(&req.trajectory)?;
    let mut warnings: Vec<String> = req.trajectory_note.iter().cloned().collect();
    let crs = resolve_crs(req, info.crs.clone(), &mut warnings)?;
    check_overlap(req, &info, &traj)?;
    let tiling = &req.profile.tiling;
    let tiles = tiles::plan(traj.length(), tiling.f64("tile_length"), tiling.f64("overlap"));
    Ok(Plan {
        cloud: info,
        crs: crs.map(|c| c.name()),
        trajectory_samples: traj.samples.len(),
        trajectory_length_m: traj.length(),
        tiles,
        chain: req.profile.chain.clone(),
        stages: req.profile.chain.iter().map(|s| (s.clone(), req.profile.stage(s).clone())).collect(),
        outputs: output_names(&req.profile),
        warnings,
    })
}

/// Per-stage accumulated statistics.
#[derive(Default)]
struct StageStats {
    stats: BTreeMap<String, StageReport>,
}

impl StageStats {
    /// The stage's entry, created empty on first use.
    fn entry(&mut self, name: &str) -> &mut StageReport {
        self.stats
            .entry(name.to_string())
            .or_insert_with(|| StageReport { name: name.to_string(), ..Default::default() })
    }

    /// Adds another tile's statistics.
    fn merge(&mut self, other: StageStats) {
        for (name, r) in other.stats {
            let e = self.entry(&name);
            e.seconds += r.seconds;
            e.points_in += r.points_in;
            e.points_out += r.points_out;
            e.cache_hits += r.cache_hits;
            e.cache_misses += r.cache_misses;
        }
    }

    fn add(&mut self, name: &str, seconds: f64, points_in: usize, points_out: usize, cache: Option<bool>) {
        let e = self.entry(name);
        e.seconds += seconds;
        e.points_in += points_in as u64;
        e.points_out += points_out as u64;
        match cache {
            Some(true) => e.cache_hits += 1,
            Some(false) => e.cache_misses += 1,
            None => {}
        }
    }
}

/// The per-tile product of the point stages (what the cluster cache holds).
struct TileWork {
    /// Voxel grid anchor of the tile (local frame).
    anchor: [f32; 3],
    edge: f32,
    /// Ground work cloud after the chain's point stages (voxels, class 2 or 11).
    work: PointCloud,
    /// Indices into `work` of the paint points, and their cluster labels.
    marking: Vec<u32>,
    labels: Vec<u32>,
    clusters: usize,
    /// Median scan-line spacing along the track of the paint points (m; 0 when unknown).
    line_spacing: f64,
    model: IntensityModel,
    /// `[station, offset]` of `work`'s points when the chain computed them (not cached).
    projected: Option<Vec<[f64; 2]>>,
    /// Voxel keys of the points the outlier and kerb stages removed, with the last stage they
    /// survived (`export::las::stage`), sorted: for the classified cloud's stage sidecar.
    dropped: Vec<(u64, u8)>,
    /// The plan cells the kerb stage left off the carriageway (`road_edge::off_road_cells`,
    /// anchored at `anchor`), taken before its `drop_outside`; `None` without a kerb stage.
    off_road: Option<Vec<u64>>,
}

impl TileWork {
    fn encode(&self) -> Vec<u8> {
        let mut e = Enc::default();
        e.f64(self.anchor[0] as f64).f64(self.anchor[1] as f64).f64(self.anchor[2] as f64).f64(self.edge as f64);
        e.xyz(&self.work.xyz).u16s(&self.work.intensity).bytes(&self.work.classification);
        // Colour: a presence flag, then the channels flattened (empty for colourless surveys).
        let rgb: Vec<u16> = self.work.rgb.iter().flatten().flatten().copied().collect();
        e.u64(u64::from(self.work.rgb.is_some())).u16s(&rgb);
        e.u32s(&self.marking).u32s(&self.labels).u64(self.clusters as u64).f64(self.line_spacing);
        e.bytes(&serde_json::to_vec(&self.model).expect("model serialises"));
        let (keys, codes): (Vec<u64>, Vec<u8>) = self.dropped.iter().copied().unzip();
        e.u64(keys.len() as u64);
        for k in keys {
            e.u64(k);
        }
        e.bytes(&codes);
        e.u64(u64::from(self.off_road.is_some()));
        let off_road = self.off_road.as_deref().unwrap_or_default();
        e.u64(off_road.len() as u64);
        for k in off_road {
            e.u64(*k);
        }
        e.0
    }
    fn decode(bytes: &[u8], origin: [f64; 3], crs: Option<Crs>) -> Option<Self> {
        let mut d = Dec::new(bytes);
        let anchor = [d.f64()? as f32, d.f64()? as f32, d.f64()? as f32];
        let edge = d.f64()? as f32;
        let mut work = PointCloud::with_origin(origin);
        work.crs = crs;
        work.xyz = d.xyz()?;
        work.intensity = d.u16s()?;
        work.classification = d.bytes()?;
        let has_rgb = d.u64()? == 1;
        let rgb = d.u16s()?;
        if has_rgb {
            work.rgb = Some(rgb.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect());
        }
        let marking = d.u32s()?;
        let labels = d.u32s()?;
        let clusters = d.u64()? as usize;
        let line_spacing = d.f64()?;
        let model: IntensityModel = serde_json::from_slice(&d.bytes()?).ok()?;
        let n_dropped = d.u64()? as usize;
        let keys = (0..n_dropped).map(|_| d.u64()).collect::<Option<Vec<u64>>>()?;
        let codes = d.bytes()?;
        if codes.len() != n_dropped {
            return None;
        }
        let dropped = keys.into_iter().zip(codes).collect();
        let has_off_road = d.u64()? == 1;
        let n_off_road = d.u64()? as usize;
        let off_road = (0..n_off_road).map(|_| d.u64()).collect::<Option<Vec<u64>>>()?;
        let off_road = has_off_road.then_some(off_road);
        let n = work.xyz.len();
        (work.intensity.len() == n
            && work.classification.len() == n
            && (!has_rgb || work.has_rgb())
            && marking.len() == labels.len()
            && marking.iter().all(|m| (*m as usize) < n))
        .then_some(TileWork {
            anchor,
            edge,
            work,
            marking,
            labels,
            clusters,
            line_spacing,
            model,
            projected: None,
            dropped,
            off_road,
        })
    }
}

/// Runs the job. `rules` classifies; `identity` goes into the report.
pub fn run(req: &RunRequest, rules: &dyn RuleEngine, identity: &RulesIdentity) -> Result<RunOutcome> {
    let started = Instant::now();
    let plan = plan(req)?;
    let mut warnings = plan.warnings.clone();
    let traj = Trajectory::load_csv(&req.trajectory)?;
    let profile = &req.profile;
    let corridor = profile.stage("corridor").f64("max_offset");
    let info = plan.cloud.clone();
    let crs = resolve_crs(req, info.crs.clone(), &mut Vec::new())?;

    let t0 = Instant::now();
    let cloud_hash = crate::util::hash_file(&req.cloud)?;
    let traj_hash = crate::util::hash_file(&req.trajectory)?;
    let hash_seconds = t0.elapsed().as_secs_f64();

    std::fs::create_dir_all(&req.out).map_err(|e| Error::io(&req.out, e))?;
    let staging = req.out.join(format!(".staging-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&staging);
    std::fs::create_dir_all(&staging).map_err(|e| Error::io(&staging, e))?;
    let result = run_staged(
        req,
        rules,
        identity,
        &plan,
        &traj,
        corridor,
        crs,
        &cloud_hash,
        &traj_hash,
        &staging,
        &mut warnings,
        started,
        hash_seconds,
    );
    match result {
        Ok(outcome) => {
            publish(&staging, &req.out)?;
            Ok(outcome)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&staging);
            Err(e)
        }
    }
}

/// Moves every staged file into `out` (each rename atomic), then removes the staging folder.
fn publish(staging: &Path, out: &Path) -> Result<()> {
    fn walk(dir: &Path, rel: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
        for e in std::fs::read_dir(dir)? {
            let e = e?;
            let r = rel.join(e.file_name());
            if e.file_type()?.is_dir() {
                walk(&e.path(), &r, out)?;
            } else {
                out.push(r);
            }
        }
        Ok(())
    }
    let mut files = Vec::new();
    walk(staging, Path::new(""), &mut files).map_err(|e| Error::io(staging, e))?;
    files.sort();
    // report.json last: its presence means the run's outputs are complete.
    files.sort_by_key(|f| f.as_os_str() == "report.json");
    for f in files {
        let (from, to) = (staging.join(&f), out.join(&f));
        if let Some(parent) = to.parent() {
            std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
        }
        std::fs::rename(&from, &to).map_err(|e| Error::io(&to, e))?;
    }
    std::fs::remove_dir_all(staging).map_err(|e| Error::io(staging, e))
}

#[allow(clippy::too_many_arguments)]
fn run_staged(
    req: &RunRequest,
    rules: &dyn RuleEngine,
    identity: &RulesIdentity,
    plan: &Plan,
    traj: &Trajectory,
    corridor: f64,
    crs: Option<Crs>,
    cloud_hash: &str,
    traj_hash: &str,
    staging: &Path,
    warnings: &mut Vec<String>,
    started: Instant,
    hash_seconds: f64,
) -> Result<RunOutcome> {
    let profile = &req.profile;
    let cache = Cache::new(req.cache_dir.clone());
    let mut stats = StageStats::default();
    stats.add("hash_inputs", hash_seconds, 0, 0, None);

    // Tiling: one streaming pass.
    let t = Instant::now();
    let origin_guess = [plan.cloud.min[0].floor(), plan.cloud.min[1].floor(), plan.cloud.min[2].floor()];
    let track = TrackIndex::new(traj, origin_guess, corridor + profile.tiling.f64("overlap"));
    let spill_dir = req.cache_dir.clone().unwrap_or_else(|| staging.to_path_buf());
    let spill = tiles::distribute(&req.cloud, &track, plan.tiles.clone(), &spill_dir)?;
    super::source::forget();
    stats.add("tiling", t.elapsed().as_secs_f64(), spill.total as usize, spill.total as usize, None);
    if spill.far == spill.total {
        return Err(Error::input(
            &req.trajectory,
            "x,y",
            format!("no point of {} lies within {corridor} m of the trajectory", req.cloud.display()),
        ));
    }

    let tiling_key = format!("{};{}", profile.tiling.cache_key(), plan.tiles.len());
    let mut las_out = match profile.outputs.classified_cloud.as_str() {
        "none" => None,
        ext => {
            let vlr = crate::export::las::lookup_vlr(&crate::export::las::class_table()).map_err(Error::usage)?;
            Some(crate::io::las::LasStream::create(
                &staging.join(format!("cloud.{ext}")),
                spill.origin,
                crs.clone(),
                vec![vlr],
                spill.has_rgb,
            )?)
        }
    };
    // Per point of the classified cloud, the last stage it survived (`cloud.stage`).
    let mut stage_out =
        las_out.as_ref().map(|_| crate::export::las::StageStream::create(&staging.join("cloud.stage"))).transpose()?;
    let metas: Vec<_> = (0..rules.class_count()).map(|c| rules.class_meta(c)).collect();
    let mut all_pieces: Vec<Piece> = Vec::new();
    let mut markings = PointCloud::with_origin(spill.origin);
    markings.crs = crs.clone();
    // Ground voxels go to disk tile by tile: kept in memory they grew with the survey
    // (~10 bytes per input point), the largest survey-wide allocation of the run.
    let mut ground_pcd = profile
        .outputs
        .pcd
        .then(|| {
            crate::io::pcd::PcdStream::create(&staging.join("ground.pcd"), spill.origin, crs.clone(), spill.has_rgb)
        })
        .transpose()?;
    let mut otsu: Vec<IntensityModel> = Vec::new();
    let mut spacings: Vec<f64> = Vec::new();
    let opts = profile.assemble_options();
    let bar = progress(req.show_progress, plan.tiles.len() as u64);

    let env = TileEnv {
        profile,
        cache: &cache,
        track: &track,
        spill: &spill,
        crs: &crs,
        rules,
        metas: &metas,
        opts: &opts,
        tile_key_base: format!("{cloud_hash};{traj_hash};{tiling_key}"),
        classified_cloud: las_out.is_some(),
        ground_pcd: ground_pcd.is_some(),
    };
    // Tiles are worked on `TILES_IN_FLIGHT` at a time: each tile has stretches of serial work
    // (loading, filtering, statistics) during which the other one's parallel work keeps the
    // cores busy. The tiles are independent, and their products go to the outputs in tile
    // order below, so the outputs do not depend on which finishes first.
    for window in plan.tiles.chunks(TILES_IN_FLIGHT) {
        let done: Vec<Result<Option<TileProduct>>> = window.par_iter().map(|tile| work_tile(&env, tile)).collect();
        for product in done {
            let Some(product) = product? else {
                bar.inc(1);
                continue;
            };
            stats.merge(product.stats);
            otsu.push(product.model);
            spacings.push(product.line_spacing);
            let t = Instant::now();
            if let (Some(w), Some((cloud, core_idx, classes, pulse, stages))) = (las_out.as_mut(), &product.classified)
            {
                w.write(cloud, core_idx, classes, Some(pulse))?;
                if let Some(s) = stage_out.as_mut() {
                    s.write(stages)?;
                }
            }
            stats.add("classified_cloud", t.elapsed().as_secs_f64(), 0, 0, None);
            if let (Some(ground_pcd), Some(core)) = (ground_pcd.as_mut(), &product.ground_core) {
                ground_pcd.write(core)?;
            }
            // Move the kept pieces (classified or not: a changed rule may classify them) into the survey-wide marking cloud.
            for mut p in product.pieces.into_iter() {
                let base = markings.len() as u32;
                markings.extend(&product.mcloud.select(&p.members));
                p.members = (base..base + p.members.len() as u32).collect();
                all_pieces.push(p);
            }
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    // Far points go to the classified cloud as unclassified.
    if let Some(mut w) = las_out.take() {
        if spill.far > 0 {
            let tiles::TileLoad { cloud: far, pulse, .. } = spill.load(plan.tiles.len())?;
            let idx: Vec<u32> = (0..far.len() as u32).collect();
            w.write(&far, &idx, &vec![class::UNCLASSIFIED; far.len()], Some(&pulse))?;
            if let Some(s) = stage_out.as_mut() {
                s.write(&vec![crate::export::las::stage::NONE; far.len()])?;
            }
        }
        w.finish()?;
        if let Some(s) = stage_out.take() {
            s.finish()?;
        }
    }

    // Survey-wide assembly: chains across tile borders.
    let t = Instant::now();
    markings.label.clear();
    let candidates = classify::assemble(&mut all_pieces, &markings, Some(&track), rules, &opts);
    let clusters = cluster_records(&all_pieces, &markings, &metas);
    stats.add("classify", t.elapsed().as_secs_f64(), all_pieces.len(), candidates.len(), None);

    // Outputs.
    let t = Instant::now();
    crate::export::geojson::write(&staging.join("features.geojson"), &candidates, crs.as_ref())?;
    crate::util::write_atomic(
        &staging.join("clusters.json"),
        &serde_json::to_vec(&clusters).expect("clusters serialise"),
    )?;
    // The review project: candidates with their cluster evidence, trajectory, classes, run identity.
    let classes: Vec<crate::project::ProjectClass> = metas.iter().map(Into::into).collect();
    let project = crate::project::ProjectInput {
        candidates: &candidates,
        clusters: &clusters,
        trajectory: Some(traj),
        crs: crs.as_ref(),
        classes: &classes,
        run: crate::project::RunInfo {
            id: 1,
            time: String::new(),
            cloud: absolute(&req.cloud),
            cloud_hash: Some(cloud_hash.to_string()),
            trajectory: absolute(&req.trajectory),
            trajectory_hash: Some(traj_hash.to_string()),
            rules: absolute(&identity.path),
            rules_standard: identity.id.clone(),
            rules_version: identity.version.clone(),
            rules_hash: identity.hash.clone(),
            profile: serde_json::to_string(profile).expect("profile serialises"),
            roadcode_version: env!("CARGO_PKG_VERSION").to_string(),
        },
    };
    crate::project::create(&staging.join("project.gpkg"), &project)?;
    if profile.outputs.shapefile {
        let dir = staging.join("shp");
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        crate::export::shapefile::write_layers(&dir, &candidates, crs.as_ref())?;
    }
    if let Some(ground_pcd) = ground_pcd.take() {
        ground_pcd.finish()?;
    }
    if profile.outputs.pcd {
        crate::io::pcd::write(&staging.join("markings.pcd"), &markings)?;
    }
    stats.add("write_outputs", t.elapsed().as_secs_f64(), candidates.len(), candidates.len(), None);

    let mut counts: BTreeMap<String, u64> =
        crate::model::MarkingClass::ALL.iter().map(|c| (c.as_str().to_string(), 0)).collect();
    for c in &candidates {
        *counts.get_mut(c.class.as_str()).unwrap() += 1;
    }
    let report = RunReport {
        tool: format!("roadcode {}", env!("CARGO_PKG_VERSION")),
        cloud: InputReport {
            path: req.cloud.display().to_string(),
            hash: cloud_hash.to_string(),
            points: spill.total,
            crs: crs.as_ref().map(|c| c.name()),
        },
        trajectory: InputReport {
            path: req.trajectory.display().to_string(),
            hash: traj_hash.to_string(),
            points: traj.samples.len() as u64,
            crs: None,
        },
        rules: RulesReport {
            path: identity.path.display().to_string(),
            id: identity.id.clone(),
            version: identity.version.clone(),
            hash: identity.hash.clone(),
        },
        profile: profile.clone(),
        tiles: plan.tiles.len(),
        far_points: spill.far,
        stages: stats.stats.into_values().collect(),
        intensity: otsu,
        scan_line_spacing: spacings,
        counts,
        features: candidates.len(),
        seconds: started.elapsed().as_secs_f64(),
        points_per_second: spill.total as f64 / started.elapsed().as_secs_f64(),
        warnings: warnings.clone(),
        cache_dir: req.cache_dir.as_ref().map(|d| d.display().to_string()),
    };
    let json = serde_json::to_vec_pretty(&report).expect("report serialises");
    crate::util::write_atomic(&staging.join("report.json"), &json)?;
    Ok(RunOutcome { report, candidates })
}

/// Tiles worked on at once (see the tile loop of `run_staged`): two keep both cores of a
/// small machine busy through each tile's serial stretches; memory holds two tiles.
const TILES_IN_FLIGHT: usize = 2;

/// What every tile's work reads (shared by the tiles in flight).
struct TileEnv<'a> {
    profile: &'a Profile,
    cache: &'a Cache,
    track: &'a TrackIndex,
    spill: &'a tiles::Spill,
    crs: &'a Option<Crs>,
    rules: &'a dyn RuleEngine,
    metas: &'a [classify::ClassMeta],
    opts: &'a classify::AssembleOptions,
    /// Cache key prefix: input hashes and tiling.
    tile_key_base: String,
    /// Whether the classified cloud and the ground PCD are written.
    classified_cloud: bool,
    ground_pcd: bool,
}

/// One tile's contribution to the outputs, handed to them in tile order.
struct TileProduct {
    stats: StageStats,
    model: IntensityModel,
    line_spacing: f64,
    /// The tile's points, its core points' indices, their classes and the tile's pulse fields
    /// (classified cloud).
    /// The last element: each core point's last stage survived (stage sidecar).
    classified: Option<(PointCloud, Vec<u32>, Vec<u8>, Vec<PulseFields>, Vec<u8>)>,
    /// The core's ground voxels (ground PCD).
    ground_core: Option<PointCloud>,
    /// Pieces kept by centroid station in the core; members index `mcloud`.
    pieces: Vec<Piece>,
    mcloud: PointCloud,
}

/// Ground, point stages, pieces and full-resolution classes of one tile (`None`: no points).
fn work_tile(env: &TileEnv<'_>, tile: &Tile) -> Result<Option<TileProduct>> {
    let (profile, cache, track, rules, opts) = (env.profile, env.cache, env.track, env.rules, env.opts);
    let mut stats = StageStats::default();
    let tiles::TileLoad { mut cloud, core, near, pulse } = env.spill.load(tile.index)?;
    if cloud.is_empty() {
        return Ok(None);
    }
    cloud.crs = env.crs.clone();
    let tile_key = format!("{};tile{}", env.tile_key_base, tile.index);
    // Ground (cached).
    let ground_key = Cache::key(&[&tile_key, "ground", &stage_key(profile, "ground")]);
    let t = Instant::now();
    let classes = match profile
        .has("ground")
        .then(|| cache.get("ground", &ground_key))
        .flatten()
        .filter(|c| c.len() == cloud.len())
    {
        Some(c) => {
            stats.add(
                "ground",
                t.elapsed().as_secs_f64(),
                cloud.len(),
                c.iter().filter(|v| **v == class::GROUND).count(),
                Some(true),
            );
            c
        }
        None if profile.has("ground") => {
            // The filter only reads coordinates: classify in place, no copy of the tile.
            let params = crate::steps::ground::CsfParams::from_options(profile.stage("ground"));
            let mut classes = vec![class::UNCLASSIFIED; cloud.len()];
            crate::steps::ground::classify_ground(&cloud.xyz, &params, &mut classes)?;
            cache.put("ground", &ground_key, &classes)?;
            let ground = classes.iter().filter(|v| **v == class::GROUND).count();
            stats.add("ground", t.elapsed().as_secs_f64(), cloud.len(), ground, Some(false));
            classes
        }
        None => vec![class::GROUND; cloud.len()],
    };
    cloud.classification = classes;
    let anchor = cloud.bounds().map(|b| b.0).unwrap_or([0.0; 3]);

    // Point stages up to clustering (cached as one unit).
    let work_key = Cache::key(&[
        &ground_key,
        &profile.chain.join(","),
        &["corridor", "voxel", "outliers", "kerb", "intensity", "cluster"].map(|s| stage_key(profile, s)).join("|"),
    ]);
    let t = Instant::now();
    let work = match cache.get("cluster", &work_key).and_then(|b| TileWork::decode(&b, cloud.origin, env.crs.clone())) {
        Some(w) => {
            let clustered = w.labels.iter().filter(|l| **l != crate::steps::cluster::NOISE).count();
            stats.add("cluster", t.elapsed().as_secs_f64(), w.work.len(), clustered, Some(true));
            w
        }
        None => {
            let w = point_stages(&cloud, &near, anchor, track, profile, &mut stats)?;
            cache.put("cluster", &work_key, &w.encode())?;
            w
        }
    };
    drop(near);

    // The road surface around the pieces (its cost follows the tile's returns, not its pieces):
    // each plan cell's distance to the ground the kerb left off the road (`edge_distance`), its
    // level (`lift`), and its returns (paint included) in track coordinates, projected once for
    // the sparse lines' share of their band and the worn-dash search.
    let t = Instant::now();
    let edge = work
        .off_road
        .as_deref()
        .and_then(|cells| classify::road_edge::EdgeDistance::new(cells, &work.work, [work.anchor[0], work.anchor[1]]));
    let level = classify::road_edge::RoadLevel::new(&work.work, [work.anchor[0], work.anchor[1]]);
    let brightness = classify::footprint::SurfaceBrightness::new(&work.work, [work.anchor[0], work.anchor[1]]);
    let surface: Vec<u32> = (0..work.work.len() as u32)
        .into_par_iter()
        .filter(|&i| matches!(work.work.classification[i as usize], class::ROAD_SURFACE | class::GROUND))
        .collect();
    let surface = classify::sparse_lines::track_coords(&surface, &work.work, track);
    stats.add("road_surface", t.elapsed().as_secs_f64(), work.work.len(), surface.len(), None);

    // Pieces of this tile, kept by centroid station in the core range.
    let t = Instant::now();
    // Marking indices ascend (they are filtered in order), so the labels line up with them.
    debug_assert!(work.marking.windows(2).all(|w| w[0] < w[1]));
    let mut mcloud = work.work.select(&work.marking);
    // Lines too sparse to cluster, grouped from the loose paint points.
    let mut labels = work.labels.clone();
    let n_groups =
        classify::sparse_lines::group(&mcloud, &mut labels, work.clusters, track, &opts.sparse, Some(&surface));
    mcloud.label = labels;
    let ctx =
        tile_context(&work, &mcloud, track, work.clusters as u32, edge.as_ref(), level.as_ref(), brightness.as_ref());
    let mut pieces = classify::make_pieces(&ctx, &mcloud.label, n_groups, opts);
    pieces.retain(|p| {
        let s = p.features.get(crate::features::registry::idx::STATION);
        s >= tile.core.0 && s < tile.core.1
    });
    classify::classify_pieces(&mut pieces, rules);
    classify::rejoin::rejoin_broken_arrows(&ctx, &mut pieces, rules);
    classify::rejoin::peel_touching_lines(&ctx, &mut pieces, rules);
    classify::group::group_parts(&ctx, &mut pieces, rules);
    stats.add("features", t.elapsed().as_secs_f64(), mcloud.len(), pieces.len(), None);
    let t = Instant::now();
    let n_worn = worn_dashes(
        &work,
        &surface,
        &mut mcloud,
        &mut pieces,
        n_groups,
        track,
        rules,
        env.metas,
        &opts,
        tile,
        edge.as_ref(),
        level.as_ref(),
        brightness.as_ref(),
    );
    drop(surface);
    stats.add("worn_dashes", t.elapsed().as_secs_f64(), mcloud.len(), n_worn, None);
    let t = Instant::now();
    let n_stripes = worn_stripes(
        &work,
        &mut mcloud,
        &mut pieces,
        track,
        rules,
        env.metas,
        tile,
        edge.as_ref(),
        level.as_ref(),
        brightness.as_ref(),
    );
    stats.add("worn_stripes", t.elapsed().as_secs_f64(), mcloud.len(), n_stripes, None);

    // Full-resolution classes of the tile's core points.
    let t = Instant::now();
    let core_idx: Vec<u32> = (0..cloud.len() as u32).filter(|i| core[*i as usize]).collect();
    drop(core);
    let n_core = core_idx.len();
    let classified = if env.classified_cloud {
        let classes = full_resolution_classes(&cloud, &core_idx, &work, &mcloud, &pieces, env.metas)?;
        let stages = full_resolution_stages(&cloud, &core_idx, &work, &mcloud, &pieces, profile.has("kerb"));
        Some((cloud, core_idx, classes, pulse, stages))
    } else {
        None
    };
    stats.add("classified_cloud", t.elapsed().as_secs_f64(), n_core, n_core, None);

    // Ground voxels of the core for the PCD.
    let ground_core = env.ground_pcd.then(|| {
        let in_core = |s: f64| s >= tile.core.0 && s < tile.core.1;
        let keep: Vec<bool> = match &work.projected {
            Some(p) => p.par_iter().map(|p| in_core(p[0])).collect(),
            None => {
                let o = work.work.origin;
                work.work.xyz.par_iter().map(|p| in_core(track.project_cloud_point(p, o).station)).collect()
            }
        };
        work.work.filtered(&keep)
    });
    Ok(Some(TileProduct {
        stats,
        model: work.model,
        line_spacing: work.line_spacing,
        classified,
        ground_core,
        pieces,
        mcloud,
    }))
}

/// Worn dashes beyond the ends of the tile's lane-line pieces ([`classify::worn_dashes`]): their
/// road-surface returns join the marking cloud as new pieces, which the rules classify; those
/// they read as a lane line are kept and the set is classified again (its neighbourhood
/// changed). Returns the number of pieces added.
#[allow(clippy::too_many_arguments)]
fn worn_dashes(
    work: &TileWork,
    surface: &[(u32, f64, f64)],
    mcloud: &mut PointCloud,
    pieces: &mut Vec<Piece>,
    n_clusters: usize,
    track: &TrackIndex,
    rules: &dyn RuleEngine,
    metas: &[classify::ClassMeta],
    opts: &classify::AssembleOptions,
    tile: &Tile,
    edge: Option<&classify::road_edge::EdgeDistance>,
    level: Option<&classify::road_edge::RoadLevel>,
    brightness: Option<&classify::footprint::SurfaceBrightness>,
) -> usize {
    use crate::features::registry::idx;
    let p = &opts.worn_dash;
    if p.reach <= 0.0 {
        return 0;
    }
    let is_line =
        |pc: &Piece| pc.decision.is_some_and(|(c, _)| metas[c].output == crate::model::MarkingClass::LaneLine);
    let (mo, to) = (mcloud.origin, track.origin());
    let seeds: Vec<classify::worn_dashes::LineSeed> = pieces
        .iter()
        .filter(|pc| {
            is_line(pc) && pc.features.get(idx::SPARSE_LINE) != 1.0 && pc.features.get(idx::LENGTH) >= p.min_length
        })
        .filter_map(|pc| {
            // The line's offset and slope along the track, from its points (least squares).
            let st: Vec<(f64, f64)> = pc
                .members
                .iter()
                .map(|&m| {
                    let q = mcloud.xyz[m as usize];
                    let t = track.project_local([q[0] as f64 + mo[0] - to[0], q[1] as f64 + mo[1] - to[1]]);
                    (t.station, t.offset)
                })
                .filter(|c| c.0.is_finite() && c.1.is_finite())
                .collect();
            if st.len() < 3 {
                return None;
            }
            let w = pc.features.get(idx::BAR_WIDTH);
            let w = if w.is_finite() { w } else { pc.features.get(idx::WIDTH) };
            let half_width = (0.5 * w).clamp(0.04, 0.15);
            if pc.features.get(idx::ANGLE_TO_TRACK) >= 30.0 {
                // A side road's line at an angle to the track: searched in its own frame.
                return classify::worn_dashes::LineSeed::in_own_frame(&st, half_width);
            }
            let n = st.len() as f64;
            let (ms, mo) = (st.iter().map(|c| c.0).sum::<f64>() / n, st.iter().map(|c| c.1).sum::<f64>() / n);
            let (sss, sso) =
                st.iter().fold((0.0, 0.0), |(a, b), c| (a + (c.0 - ms).powi(2), b + (c.0 - ms) * (c.1 - mo)));
            let slope = if sss > 0.0 { (sso / sss).clamp(-0.1, 0.1) } else { 0.0 };
            let (s_lo, s_hi) = st.iter().fold((f64::MAX, f64::MIN), |(a, b), c| (a.min(c.0), b.max(c.0)));
            Some(classify::worn_dashes::LineSeed { s_lo, s_hi, s0: ms, offset0: mo, slope, half_width, frame: None })
        })
        .collect();
    if seeds.is_empty() {
        return 0;
    }
    use classify::worn_dashes::Seen;
    // What each work point is: the marking cloud's first points are the work cloud's marking
    // points, in order (`mcloud = work.select(marking)`).
    let mut seen = vec![Seen::Surface; work.work.len()];
    let mut in_mcloud = vec![u32::MAX; work.work.len()];
    for (k, &m) in work.marking.iter().enumerate() {
        seen[m as usize] = Seen::Loose;
        in_mcloud[m as usize] = k as u32;
    }
    let n_marking = work.marking.len() as u32;
    for pc in pieces.iter().filter(|pc| pc.decision.is_some()) {
        for &m in pc.members.iter().filter(|&&m| m < n_marking) {
            seen[work.marking[m as usize] as usize] = Seen::Marked;
        }
    }
    let pts = classify::worn_dashes::surface_points(&work.work, surface, &seen);
    let mut taken = vec![false; pts.len()];
    let dashes = classify::worn_dashes::find(&pts, &seeds, p, &mut taken);
    if dashes.is_empty() {
        return 0;
    }
    // The dashes' returns join the marking cloud (loose paint is there already); each dash is a
    // piece of its own cluster, and unclassified pieces give up the points it took.
    let mut added = Vec::new();
    let mut moved = vec![u32::MAX; mcloud.len()]; // the dash (index into `added`) that took a point
    for (k, dash) in dashes.iter().enumerate() {
        let (there, new): (Vec<u32>, Vec<u32>) = dash.iter().partition(|&&i| in_mcloud[i as usize] != u32::MAX);
        let mut members: Vec<u32> = there.iter().map(|&i| in_mcloud[i as usize]).collect();
        for &m in &members {
            moved[m as usize] = k as u32;
        }
        let mut sel = work.work.select(&new);
        sel.label = vec![u32::MAX; sel.len()];
        let base = mcloud.len() as u32;
        mcloud.extend(&sel);
        members.extend(base..base + new.len() as u32);
        members.sort_unstable();
        added.push(((n_clusters + k) as u32, members));
    }
    // The tile's own context over the grown marking cloud.
    let ctx = tile_context(work, mcloud, track, work.clusters as u32, edge, level, brightness);
    // Unclassified pieces that gave up points to a dash step aside while the dashes are read:
    // they were fragments of it (what is left of one, re-read alone, would be some other
    // marking's shape by chance). Those whose dash the rules then reject come back whole.
    // The dashes a piece gave points to (indices into `added`).
    fn gave<'a>(pc: &'a Piece, moved: &'a [u32]) -> impl Iterator<Item = u32> + 'a {
        pc.members.iter().filter_map(|&m| moved.get(m as usize).copied()).filter(|&k| k != u32::MAX)
    }
    let (aside, kept): (Vec<Piece>, Vec<Piece>) =
        std::mem::take(pieces).into_iter().partition(|pc| pc.decision.is_none() && gave(pc, &moved).next().is_some());
    *pieces = kept;
    let mut kept_dash = vec![false; added.len()];
    let mut read = Vec::new();
    for (k, (cluster, members)) in added.into_iter().enumerate() {
        let Some(pc) = read_found_piece(&ctx, pieces, cluster, members, tile, metas, rules, |f| {
            // Its id follows the sparse lines', but the band search, not the sparse one, found it.
            f.set(idx::SPARSE_LINE, 0.0);
            f.set(idx::WORN_DASH, 1.0);
        }) else {
            continue;
        };
        if is_line(&pc) {
            kept_dash[k] = true;
            read.push(pc);
        }
    }
    pieces.extend(aside.into_iter().filter(|pc| !gave(pc, &moved).any(|k| kept_dash[k as usize])));
    let n = read.len();
    pieces.extend(read);
    if n > 0 {
        classify::reclassify(pieces, rules);
    }
    n
}

/// The tile's piece context over `mcloud` (the marking cloud, grown by the searches after
/// classification); clusters from `sparse_from` on were grouped by the sparse-line search.
fn tile_context<'a>(
    work: &'a TileWork,
    mcloud: &'a PointCloud,
    track: &'a TrackIndex,
    sparse_from: u32,
    edge: Option<&'a classify::road_edge::EdgeDistance>,
    level: Option<&'a classify::road_edge::RoadLevel>,
    brightness: Option<&'a classify::footprint::SurfaceBrightness>,
) -> classify::PieceContext<'a> {
    classify::PieceContext {
        cloud: mcloud,
        track: Some(track),
        model: Some(&work.model),
        fill_cell: (1.25 * work.line_spacing).max(crate::features::compute::FILL_CELL),
        line_spacing: if work.line_spacing > 0.0 { work.line_spacing } else { f64::NAN },
        sparse_from,
        edge,
        level,
        brightness,
    }
}

/// A piece a search found after classification (a worn dash, a worn stripe), read as the rules
/// read any: features (`mark` sets the search's own flags), the neighbourhood's, a decision.
/// `None` when its centroid lies outside the tile's core (the neighbouring tile reads it).
#[allow(clippy::too_many_arguments)]
fn read_found_piece(
    ctx: &classify::PieceContext<'_>,
    pieces: &[Piece],
    cluster: u32,
    members: Vec<u32>,
    tile: &Tile,
    metas: &[classify::ClassMeta],
    rules: &dyn RuleEngine,
    mark: impl FnOnce(&mut crate::features::FeatureVector),
) -> Option<Piece> {
    let mut pc = classify::piece(ctx, cluster, members);
    mark(&mut pc.features);
    let s = pc.features.get(crate::features::registry::idx::STATION);
    if !(s >= tile.core.0 && s < tile.core.1) {
        return None;
    }
    classify::context::fill_replacement_features(pieces, &[], &mut pc, &classify::is_crossing(metas));
    pc.decision = rules.decide(&pc.features);
    Some(pc)
}

/// Worn stripes in the empty slots of the tile's crossings ([`classify::worn_stripes`]): each
/// slot's road-surface returns (none of them paint the split kept) join the marking cloud as a
/// new piece, kept when the rules read it as a crossing stripe. Returns the number kept.
#[allow(clippy::too_many_arguments)]
fn worn_stripes(
    work: &TileWork,
    mcloud: &mut PointCloud,
    pieces: &mut Vec<Piece>,
    track: &TrackIndex,
    rules: &dyn RuleEngine,
    metas: &[classify::ClassMeta],
    tile: &Tile,
    edge: Option<&classify::road_edge::EdgeDistance>,
    level: Option<&classify::road_edge::RoadLevel>,
    brightness: Option<&classify::footprint::SurfaceBrightness>,
) -> usize {
    use classify::worn_stripes::{Bar, empty_slots, in_box, is_worn_stripe};
    let is_stripe = classify::is_crossing(metas);
    let bars: Vec<Bar> = pieces
        .iter()
        .filter(|p| is_stripe(p))
        .map(|p| {
            let c = &p.shape.corners;
            let centre = [(c[0][0] + c[1][0] + c[2][0] + c[3][0]) / 4.0, (c[0][1] + c[1][1] + c[2][1] + c[3][1]) / 4.0];
            let e1 = [c[1][0] - c[0][0], c[1][1] - c[0][1]];
            let e2 = [c[2][0] - c[1][0], c[2][1] - c[1][1]];
            let (l1, l2) = (e1[0].hypot(e1[1]), e2[0].hypot(e2[1]));
            let (long, l, w) = if l1 >= l2 { (e1, l1, l2) } else { (e2, l2, l1) };
            let l_safe = l.max(1e-9);
            Bar { centre, axis: [long[0] / l_safe, long[1] / l_safe], half_length: l / 2.0, half_width: w / 2.0 }
        })
        .collect();
    let mut slots = empty_slots(&bars);
    if slots.is_empty() {
        return 0;
    }
    // A slot another marking reaches into (a line through the crossing) is not tested.
    for p in pieces.iter().filter(|p| p.decision.is_some()) {
        let inside = |b: &Bar| {
            p.members.iter().any(|&m| {
                let q = mcloud.xyz[m as usize];
                in_box(b, [q[0] as f64, q[1] as f64])
            })
        };
        slots.retain(|(slot, _)| !inside(slot));
    }
    let mut in_marking = vec![false; work.work.len()];
    for &m in &work.marking {
        in_marking[m as usize] = true;
    }
    // The road-surface returns of each slot and of its gaps.
    let mut slot_pts: Vec<Vec<u32>> = vec![Vec::new(); slots.len()];
    let mut slot_log: Vec<Vec<f64>> = vec![Vec::new(); slots.len()];
    let mut gap_log: Vec<Vec<f64>> = vec![Vec::new(); slots.len()];
    let reach: Vec<f64> = slots.iter().map(|(s, _)| s.half_length + 2.0 * s.half_width + 1.0).collect();
    for i in 0..work.work.len() {
        if work.work.classification[i] != class::ROAD_SURFACE || work.work.intensity[i] == 0 {
            continue;
        }
        let q = work.work.xyz[i];
        let q = [q[0] as f64, q[1] as f64];
        for (k, (slot, gaps)) in slots.iter().enumerate() {
            if (q[0] - slot.centre[0]).abs() > reach[k] || (q[1] - slot.centre[1]).abs() > reach[k] {
                continue;
            }
            let v = (work.work.intensity[i] as f64).ln();
            if in_box(slot, q) {
                slot_log[k].push(v);
                if !in_marking[i] {
                    slot_pts[k].push(i as u32);
                }
            } else if gaps.iter().any(|g| in_box(g, q)) {
                gap_log[k].push(v);
            }
        }
    }
    let mut next_cluster = pieces.iter().map(|p| p.cluster).max().map_or(0, |c| c + 1);
    let mut found: Vec<(Vec<u32>, u32)> = Vec::new();
    for k in 0..slots.len() {
        if slot_pts[k].is_empty() || !is_worn_stripe(&slot_log[k], &gap_log[k]) {
            continue;
        }
        found.push((std::mem::take(&mut slot_pts[k]), next_cluster));
        next_cluster += 1;
    }
    if found.is_empty() {
        return 0;
    }
    // Each slot's returns join the marking cloud; the piece's members are their new indices.
    let mut read = Vec::new();
    for (idx_pts, cluster) in found {
        let base = mcloud.len() as u32;
        let mut sel = work.work.select(&idx_pts);
        sel.label = vec![u32::MAX; sel.len()];
        mcloud.extend(&sel);
        read.push((cluster, (base..base + idx_pts.len() as u32).collect::<Vec<u32>>()));
    }
    let ctx = tile_context(work, mcloud, track, u32::MAX, edge, level, brightness);
    let mut kept = Vec::new();
    for (cluster, members) in read {
        let Some(pc) = read_found_piece(&ctx, pieces, cluster, members, tile, metas, rules, |_| {}) else {
            continue;
        };
        if is_stripe(&pc) {
            kept.push(pc);
        }
    }
    let n = kept.len();
    pieces.extend(kept);
    if n > 0 {
        classify::reclassify(pieces, rules);
    }
    n
}

/// The path as recorded in the project: absolute, so `review` finds the rule file from any
/// working directory (falls back to the path as given when it can't be resolved).
fn absolute(p: &Path) -> String {
    std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf()).display().to_string()
}

fn stage_key(profile: &Profile, stage: &str) -> String {
    if profile.has(stage) { profile.stage(stage).cache_key() } else { format!("{stage}:off") }
}

fn progress(show: bool, n: u64) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::with_draw_target(Some(n), indicatif::ProgressDrawTarget::stderr());
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} tiles {elapsed}")
            .unwrap()
            .progress_chars("=> "),
    );
    bar.set_prefix("roadcode run");
    bar
}

/// Runs corridor → voxel → outliers → kerb → intensity → cluster on the tile's ground points.
/// `near`: the tiling's approximate `[station, offset]` of every point of `cloud` (see
/// `Spill::load`), which spares the corridor most of its projections.
fn point_stages(
    cloud: &PointCloud,
    near: &[[f32; 2]],
    anchor: [f32; 3],
    track: &TrackIndex,
    profile: &Profile,
    stats: &mut StageStats,
) -> Result<TileWork> {
    let ground: Vec<bool> = cloud.classification.iter().map(|c| *c == class::GROUND).collect();
    let mut work = cloud.filtered(&ground);
    // The tiling's projection of `work`'s points, while `work` still is the tile's ground.
    let mut near = (near.len() == cloud.len()).then(|| filter_by(near, &ground));
    let edge = if profile.has("voxel") { profile.stage("voxel").f64("edge") as f32 } else { 0.05 };
    // `[station, offset]` of `work`'s points, projected once and carried along while the stages
    // only drop or reclassify points (corridor, outliers, kerb, intensity all read it); `None`
    // after a stage that makes new points (voxel). Each stage projected every point itself
    // before: the same formula (`TrackIndex::project_cloud_point`), so the same values.
    let mut projected: Option<Vec<[f64; 2]>> = None;
    // Voxel keys of removed points with the last stage they survived (stage sidecar).
    use crate::export::las::stage;
    let mut dropped: Vec<(u64, u8)> = Vec::new();
    let mut last_stage = stage::GROUND;
    let mut off_road: Option<Vec<u64>> = None;
    let mut drop_keys = |work: &PointCloud, keep: &[bool], code: u8| {
        dropped.extend(keep.iter().zip(&work.xyz).filter(|(k, _)| !**k).filter_map(|(_, p)| {
            (p[0] >= anchor[0] && p[1] >= anchor[1] && p[2] >= anchor[2])
                .then(|| (voxel::key_of(p, anchor, edge), code))
        }));
    };
    let project = |work: &PointCloud, projected: &mut Option<Vec<[f64; 2]>>| {
        if projected.is_none() {
            *projected = Some(track.project_cloud(&work.xyz, work.origin));
        }
    };
    for name in ["corridor", "voxel", "outliers", "kerb"] {
        if !profile.has(name) {
            continue;
        }
        let t = Instant::now();
        let n = work.len();
        let options = profile.stage(name);
        match name {
            // Anchored on the tile so full-resolution points find their voxel later.
            "voxel" => {
                work = voxel::downsample_from(&work, edge, Some(anchor))?;
                projected = None;
                near = None;
            }
            // With voxel next, only the corridor's keep mask is needed from the full-resolution
            // projection: the tiling's approximate one decides it, exact projections only near
            // the limits (same mask; `corridor::inside_near`).
            "corridor" if profile.has("voxel") && projected.is_none() && near.is_some() => {
                let near = near.take().expect("near");
                let (xyz, origin) = (&work.xyz, work.origin);
                let keep = steps::corridor::inside_near(
                    &near,
                    |i| {
                        let c = track.project_cloud_point(&xyz[i], origin);
                        [c.station, c.offset]
                    },
                    track.length(),
                    options.f64("max_offset"),
                    options.f64("end_margin"),
                );
                work = work.filtered(&keep);
            }
            "corridor" => {
                project(&work, &mut projected);
                let p = projected.as_deref().expect("projected");
                let keep =
                    steps::corridor::inside(p, track.length(), options.f64("max_offset"), options.f64("end_margin"));
                work = work.filtered(&keep);
                // Voxel next makes new points: the full-resolution projection is of no more use.
                projected = (!profile.has("voxel")).then(|| filter_by(p, &keep));
            }
            "outliers" => {
                project(&work, &mut projected);
                let p = projected.as_deref().expect("projected");
                let bands = steps::outliers::offset_bands(p);
                let keep = steps::outliers::inliers_banded(
                    &work.xyz,
                    Some(&bands),
                    options.usize("k"),
                    options.f64("std_mult") as f32,
                    options.f64("max_search") as f32,
                );
                drop_keys(&work, &keep, last_stage);
                work = work.filtered(&keep);
                projected = Some(filter_by(p, &keep));
            }
            _ => {
                // kerb: reclassifies ground as road surface. Its `drop_outside` (keep only the
                // road surface) is applied here, so the projection is filtered alongside.
                project(&work, &mut projected);
                let p = projected.as_deref().expect("projected");
                let coords = steps::kerb::ground_coords(&work, |i| p[i]);
                let mut keep_all = options.clone();
                keep_all.values.insert("drop_outside".into(), steps::OptValue::Bool(false));
                work = steps::kerb::Kerb
                    .run_projected(StepInput { cloud: work, track: Some(track) }, Some(coords), &keep_all)?
                    .0;
                off_road = Some(classify::road_edge::off_road_cells(&work, [anchor[0], anchor[1]]));
                if options.bool("drop_outside") {
                    let keep: Vec<bool> = work.classification.par_iter().map(|c| *c == class::ROAD_SURFACE).collect();
                    drop_keys(&work, &keep, last_stage);
                    work = work.filtered(&keep);
                    projected = Some(filter_by(p, &keep));
                }
            }
        }
        stats.add(name, t.elapsed().as_secs_f64(), n, work.len(), None);
        last_stage = match name {
            "corridor" => stage::CORRIDOR,
            "voxel" => stage::VOXEL,
            "outliers" => stage::OUTLIERS,
            _ => stage::KERB,
        };
    }
    dropped.par_sort_unstable();
    let t = Instant::now();
    project(&work, &mut projected);
    let signed: Vec<f64> = projected.as_deref().expect("projected").iter().map(|p| p[1]).collect();
    let (model, mask) = crate::steps::intensity::analyse_with_offsets(&work, Some(signed), profile.stage("intensity"));
    let marking: Vec<u32> = (0..work.len() as u32).filter(|i| mask[*i as usize]).collect();
    stats.add("intensity", t.elapsed().as_secs_f64(), work.len(), marking.len(), None);
    let t = Instant::now();
    let c = profile.stage("cluster");
    let pts: Vec<[f32; 3]> = marking.iter().map(|i| work.xyz[*i as usize]).collect();
    let params = crate::steps::cluster::TrackClusterParams::from_options(c);
    let (labels, clusters, _along, measured_spacing) =
        crate::steps::cluster::track_clusters(&pts, work.origin, track, &params);
    // A declared scan-line spacing (spinning lidars) overrides the measured one.
    let declared_spacing = c.f64("line_spacing") as f32;
    let spacing = if declared_spacing > 0.0 { declared_spacing } else { measured_spacing };
    // Every paint point is kept: the loose ones (label NOISE) may still be a sparse line.
    let clustered = labels.iter().filter(|l| **l != crate::steps::cluster::NOISE).count();
    stats.add("cluster", t.elapsed().as_secs_f64(), pts.len(), clustered, Some(false));
    Ok(TileWork {
        anchor,
        edge,
        work,
        marking,
        labels,
        clusters,
        line_spacing: spacing as f64,
        model,
        projected,
        dropped,
        off_road,
    })
}

/// The entries of `values` whose `keep` is set, in order (a column filtered like the cloud).
fn filter_by<T: Copy + Send + Sync>(values: &[T], keep: &[bool]) -> Vec<T> {
    values.iter().zip(keep).filter(|(_, k)| **k).map(|(v, _)| *v).collect()
}

/// Classes of the core points: marking class where the point's voxel belongs to a classified
/// piece, road surface (11) where its voxel is carriageway, ground (2), else unclassified.
fn full_resolution_classes(
    cloud: &PointCloud,
    core: &[u32],
    work: &TileWork,
    mcloud: &PointCloud,
    pieces: &[Piece],
    metas: &[classify::ClassMeta],
) -> Result<Vec<u8>> {
    let key = |p: &[f32; 3]| -> Option<u64> {
        (p[0] >= work.anchor[0] && p[1] >= work.anchor[1] && p[2] >= work.anchor[2])
            .then(|| voxel::key_of(p, work.anchor, work.edge))
    };
    let mut road: Vec<u64> = work
        .work
        .xyz
        .iter()
        .zip(&work.work.classification)
        .filter(|(_, c)| **c == class::ROAD_SURFACE)
        .filter_map(|(p, _)| key(p))
        .collect();
    road.par_sort_unstable();
    let mut paint: Vec<(u64, u8)> = pieces
        .iter()
        .filter_map(|p| p.decision.map(|(c, _)| (p, metas[c].output.las_class())))
        .flat_map(|(p, code)| p.members.iter().filter_map(move |m| key(&mcloud.xyz[*m as usize]).map(|k| (k, code))))
        .collect();
    paint.par_sort_unstable();
    let class_of_voxel = |k: u64| -> u8 {
        if let Ok(pos) = paint.binary_search_by(|e| e.0.cmp(&k)) {
            return paint[pos].1;
        }
        if road.binary_search(&k).is_ok() { class::ROAD_SURFACE } else { class::GROUND }
    };
    // Points come in scan order, so consecutive ground points often share a voxel: the last
    // voxel's class is kept per stretch and the two searches run once per voxel change.
    const STRETCH: usize = 4096;
    let mut out = vec![class::UNCLASSIFIED; core.len()];
    out.par_chunks_mut(STRETCH).zip(core.par_chunks(STRETCH)).for_each(|(out, core)| {
        let mut last: Option<(u64, u8)> = None;
        for (o, &i) in out.iter_mut().zip(core) {
            let i = i as usize;
            if cloud.classification[i] != class::GROUND {
                continue; // unclassified
            }
            *o = match key(&cloud.xyz[i]) {
                None => class::GROUND,
                Some(k) => match last {
                    Some((lk, c)) if lk == k => c,
                    _ => {
                        let c = class_of_voxel(k);
                        last = Some((k, c));
                        c
                    }
                },
            };
        }
    });
    Ok(out)
}

/// The last stage each core point survived (`export::las::stage` codes), found like its class
/// through its voxel: removed by the outlier or kerb stage (`work.dropped`), kept to the end
/// (road surface, else kept by the outliers), paint by intensity, member of a piece, of a
/// classified piece; a ground point in no voxel was outside the corridor.
fn full_resolution_stages(
    cloud: &PointCloud,
    core: &[u32],
    work: &TileWork,
    mcloud: &PointCloud,
    pieces: &[Piece],
    has_kerb: bool,
) -> Vec<u8> {
    use crate::export::las::stage;
    let key = |p: &[f32; 3]| -> Option<u64> {
        (p[0] >= work.anchor[0] && p[1] >= work.anchor[1] && p[2] >= work.anchor[2])
            .then(|| voxel::key_of(p, work.anchor, work.edge))
    };
    let mut codes: Vec<(u64, u8)> = work.dropped.clone();
    codes.extend(work.work.xyz.iter().zip(&work.work.classification).filter_map(|(p, c)| {
        let code = if !has_kerb || *c == class::ROAD_SURFACE { stage::KERB } else { stage::OUTLIERS };
        key(p).map(|k| (k, code))
    }));
    codes.extend(work.marking.iter().filter_map(|m| key(&work.work.xyz[*m as usize]).map(|k| (k, stage::INTENSITY))));
    for p in pieces {
        let code = if p.decision.is_some() { stage::CLASSIFY } else { stage::CLUSTER };
        codes.extend(p.members.iter().filter_map(|m| key(&mcloud.xyz[*m as usize]).map(|k| (k, code))));
    }
    // The furthest stage per voxel: sorted by key, the highest code last.
    codes.par_sort_unstable();
    let mut best: Vec<(u64, u8)> = Vec::with_capacity(codes.len());
    for (k, c) in codes {
        match best.last_mut() {
            Some(last) if last.0 == k => last.1 = last.1.max(c),
            _ => best.push((k, c)),
        }
    }
    let mut out = vec![stage::NONE; core.len()];
    out.par_chunks_mut(4096).zip(core.par_chunks(4096)).for_each(|(out, core)| {
        for (o, &i) in out.iter_mut().zip(core) {
            let i = i as usize;
            if cloud.classification[i] != class::GROUND {
                continue; // removed by the ground filter
            }
            *o = match key(&cloud.xyz[i]).and_then(|k| best.binary_search_by(|e| e.0.cmp(&k)).ok()) {
                Some(pos) => best[pos].1,
                None => stage::GROUND,
            };
        }
    });
    out
}

/// One classified piece as `clusters.json` stores it: what `rules explain --run` and
/// `rules diff --run` re-classify without touching the points.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct ClusterRecord {
    pub id: String,
    pub class: Option<String>,
    pub confidence: Option<f64>,
    pub features: BTreeMap<String, Option<f64>>,
    /// Oriented-box footprint, projected coordinates (closed ring).
    pub footprint: Vec<[f64; 2]>,
}

fn cluster_records(pieces: &[Piece], cloud: &PointCloud, metas: &[classify::ClassMeta]) -> Vec<ClusterRecord> {
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    pieces
        .iter()
        .map(|p| {
            let c = p.shape.centroid;
            let key = format!(
                "{:.0},{:.0},{:.0}",
                (cloud.origin[0] + c[0]) * 20.0,
                (cloud.origin[1] + c[1]) * 20.0,
                p.members.len()
            );
            let base = format!("c-{}", &crate::util::hash_bytes(key.as_bytes())[..10]);
            let n = seen.entry(base.clone()).or_default();
            let id = if *n == 0 { base.clone() } else { format!("{base}-{n}") };
            *n += 1;
            let mut footprint: Vec<[f64; 2]> =
                p.shape.corners.iter().map(|q| [cloud.origin[0] + q[0], cloud.origin[1] + q[1]]).collect();
            footprint.push(footprint[0]);
            ClusterRecord {
                id,
                class: p.decision.map(|(k, _)| metas[k].name.clone()),
                confidence: p.decision.map(|(_, c)| c),
                features: crate::features::FEATURES
                    .iter()
                    .zip(p.features.values.iter())
                    .map(|(d, v)| (d.name.to_string(), v.is_finite().then_some(*v)))
                    .collect(),
                footprint,
            }
        })
        .collect()
}
