//! The project database: one OGC GeoPackage 1.3 file (`project.gpkg`) per survey that GIS tools
//! open as is — one feature table per output layer, the trajectory, and the roadcode tables
//! (`runs`, the append-only `edit_log`, `review_state`, `classes`). `create` writes it from a run;
//! `GpkgStore` is the review engine's `Store` over it (with an exclusive review lock); `export`
//! writes the reviewed map as shapefiles, GeoJSON or a clean GeoPackage, and the edit log.
mod evidence;
pub mod export;
pub mod geom;
mod lock;
pub mod schema;
mod store;

pub use export::{ExportFormat, ExportOptions, ExportSummary, LogFormat, default_statuses, export, parse_statuses};
pub use lock::{LockInfo, ReviewLock};
pub use schema::RunInfo;
pub use store::GpkgStore;

use crate::error::{Error, Result};
use crate::model::{Candidate, Crs, MarkingClass, Trajectory};
use crate::pipeline::run::ClusterRecord;
use crate::review::{ReviewFeature, Status};
use rusqlite::Connection;
use std::collections::BTreeMap;
use std::path::Path;

/// One class of the rule file as the project records it (the re-label menu).
#[derive(Debug, Clone, PartialEq)]
pub struct ProjectClass {
    /// Rule-file class name (`edge_line`).
    pub name: String,
    /// Output class it publishes as.
    pub output: MarkingClass,
    /// Output layer (`lane_lines`).
    pub layer: String,
}

impl From<&crate::rules::ClassInfo> for ProjectClass {
    fn from(c: &crate::rules::ClassInfo) -> Self {
        ProjectClass { name: c.name.clone(), output: c.output, layer: c.layer.clone() }
    }
}

impl From<&crate::classify::ClassMeta> for ProjectClass {
    fn from(c: &crate::classify::ClassMeta) -> Self {
        ProjectClass { name: c.name.clone(), output: c.output, layer: c.layer.clone() }
    }
}

/// What `create` writes a project from: one run's products.
#[derive(Debug, Clone)]
pub struct ProjectInput<'a> {
    pub candidates: &'a [Candidate],
    /// The run's cluster records (`clusters.json`), for each feature's evidence and cluster ids.
    pub clusters: &'a [ClusterRecord],
    pub trajectory: Option<&'a Trajectory>,
    pub crs: Option<&'a Crs>,
    /// Classes of the rule file, in rule order: every layer is created, even when empty.
    pub classes: &'a [ProjectClass],
    /// The `runs` row (its `id` becomes every feature's `run_id`; `time` empty: now / `ROADCODE_TIME`).
    pub run: RunInfo,
}

/// Everything a project file holds, as `write_file` writes it (also used by the GeoPackage export).
pub(crate) struct ProjectData {
    pub crs: Option<Crs>,
    pub classes: Vec<schema::ClassRow>,
    /// Layers in creation order: (name, linear).
    pub layers: Vec<(String, bool)>,
    pub features: Vec<(ReviewFeature, Vec<String>)>,
    /// (time, x, y, z, heading) per sample.
    pub trajectory: Vec<[f64; 5]>,
    pub runs: Vec<RunInfo>,
    pub time: String,
}

/// Writes a new project for one run at `path` (replacing any file there), through a temporary
/// file and a rename: a reader never sees a half-written project. Features get ids 1, 2, ... in
/// candidate order, status `candidate`, `key` = candidate id. The same run gives the same rows.
pub fn create(path: &Path, input: &ProjectInput) -> Result<()> {
    let data = project_data(path, input)?;
    write_file(path, &data)
}

fn project_data(path: &Path, input: &ProjectInput) -> Result<ProjectData> {
    let time = if input.run.time.is_empty() { schema::now() } else { input.run.time.clone() };
    let mut run = input.run.clone();
    run.time = time.clone();
    if run.id == 0 {
        run.id = 1;
    }
    let classes: Vec<schema::ClassRow> = input
        .classes
        .iter()
        .map(|c| schema::ClassRow {
            class: c.name.clone(),
            output: c.output.as_str().to_string(),
            layer: c.layer.clone(),
            linear: c.output.is_linear(),
        })
        .collect();
    let mut layers: Vec<(String, bool)> = Vec::new();
    let mut add_layer = |name: &str, linear: bool, place: &dyn Fn() -> String| -> Result<()> {
        schema::check_layer_name(name).map_err(|m| Error::input(path, place(), m))?;
        match layers.iter().find(|(n, _)| n == name) {
            Some((_, l)) if *l != linear => Err(Error::input(
                path,
                place(),
                format!(
                    "layer `{name}` would mix LineString and Polygon geometries; a GeoPackage layer holds one kind"
                ),
            )),
            Some(_) => Ok(()),
            None => {
                layers.push((name.to_string(), linear));
                Ok(())
            }
        }
    };
    for c in &classes {
        add_layer(&c.layer, c.linear, &|| format!("rule class `{}`", c.class))?;
    }
    let output_of: BTreeMap<&str, &str> = input.classes.iter().map(|c| (c.name.as_str(), c.output.as_str())).collect();
    let clusters: Vec<(&ClusterRecord, [f64; 2])> =
        input.clusters.iter().filter(|c| c.class.is_some()).map(|c| (c, evidence::centroid(&c.footprint))).collect();
    // Each candidate's evidence is measured against the survey's clusters (all of them when
    // none lies near it), the one part of the project that grows with candidates x clusters:
    // in parallel, in candidate order.
    let links: Vec<(Vec<String>, BTreeMap<String, f64>)> = {
        use rayon::prelude::*;
        input.candidates.par_iter().map(|c| evidence::link(c, &clusters, &output_of)).collect()
    };
    let mut features = Vec::with_capacity(input.candidates.len());
    for ((i, c), (cluster_ids, evidence)) in input.candidates.iter().enumerate().zip(links) {
        let place = || format!("candidate {i} (`{}`)", c.id);
        crate::export::validate(c).map_err(|m| Error::input(path, place(), m))?;
        add_layer(&c.layer, matches!(c.geometry, crate::model::Geometry::LineString(_)), &place)?;
        let mut attributes = BTreeMap::new();
        if let Some(s) = &c.style {
            attributes.insert("style".to_string(), s.clone());
        }
        if let Some(s) = &c.color {
            attributes.insert("color".to_string(), s.clone());
        }
        let feature = ReviewFeature {
            id: i as i64 + 1,
            key: c.id.clone(),
            class: c.class.as_str().to_string(),
            layer: c.layer.clone(),
            attributes,
            confidence: c.confidence,
            rule: c.rule.clone(),
            status: Status::Candidate,
            run_id: run.id,
            geometry: c.geometry.clone(),
            station: c.station,
            offset: c.offset,
            evidence,
        };
        features.push((feature, cluster_ids));
    }
    let trajectory = input
        .trajectory
        .map(|t| t.samples.iter().map(|s| [s.time, s.x, s.y, s.z, s.heading]).collect())
        .unwrap_or_default();
    Ok(ProjectData { crs: input.crs.cloned(), classes, layers, features, trajectory, runs: vec![run], time })
}

/// Writes `data` as a new GeoPackage at `path`, atomically.
pub(crate) fn write_file(path: &Path, data: &ProjectData) -> Result<()> {
    crate::util::with_atomic(path, |tmp| {
        remove_with_sidecars(tmp);
        let result = write_into(tmp, data);
        if result.is_err() {
            remove_with_sidecars(tmp);
        }
        result
    })
}

fn remove_with_sidecars(path: &Path) {
    for suffix in ["", "-journal", "-wal", "-shm"] {
        let mut p = path.as_os_str().to_owned();
        p.push(suffix);
        let _ = std::fs::remove_file(p);
    }
}

fn write_into(tmp: &Path, data: &ProjectData) -> Result<()> {
    let sql = |e: rusqlite::Error| Error::input(tmp, "writing the project", e.to_string());
    let mut conn = Connection::open(tmp).map_err(sql)?;
    // One rollback-journal transaction for the bulk write; the file switches to WAL at the end.
    conn.pragma_update(None, "synchronous", "FULL").map_err(sql)?;
    {
        let tx = conn.transaction().map_err(sql)?;
        let srs = schema::init(&tx, data.crs.as_ref(), &data.time).map_err(sql)?;
        schema::insert_classes(&tx, &data.classes).map_err(sql)?;
        for run in &data.runs {
            schema::insert_run(&tx, run).map_err(sql)?;
        }
        for (name, linear) in &data.layers {
            schema::create_layer(&tx, name, *linear, srs, &data.time).map_err(sql)?;
        }
        let mut points: BTreeMap<&str, Vec<[f64; 3]>> = BTreeMap::new();
        for (f, ids) in &data.features {
            schema::upsert_feature(&tx, f, Some(ids), srs).map_err(sql)?;
            points.entry(f.layer.as_str()).or_default().extend_from_slice(f.geometry.points());
        }
        for (layer, pts) in &points {
            schema::expand_extent(&tx, layer, pts).map_err(sql)?;
        }
        schema::create_trajectory(&tx, &data.trajectory, srs, &data.time).map_err(sql)?;
        tx.commit().map_err(sql)?;
    }
    conn.pragma_update(None, "journal_mode", "WAL").map_err(sql)?;
    conn.close().map_err(|(_, e)| sql(e))?;
    // The file's bytes must be on disk before the rename publishes it.
    std::fs::File::open(tmp).and_then(|f| f.sync_all()).map_err(|e| Error::io(tmp, e))
}
