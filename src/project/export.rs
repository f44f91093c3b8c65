//! `roadcode export`: the reviewed map out of a project — one shapefile per layer, a GeoJSON
//! FeatureCollection, or a clean GeoPackage holding only the selected features (a roadcode
//! project itself, with an empty edit log) — and the edit log as CSV or JSON. The project is
//! opened read-only and unlocked, so exporting works during a review. Every output is written
//! through a temporary file (or folder) and renamed into place.
use super::store::GpkgStore;
use super::{ProjectData, schema};
use crate::error::{Error, Result};
use crate::export::ReviewFields;
use crate::model::{Candidate, MarkingClass};
use crate::review::{ReviewFeature, Status, Store};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What the map is written as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExportFormat {
    Shp,
    Geojson,
    Gpkg,
}

/// What the edit log is written as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogFormat {
    Csv,
    Json,
}

#[derive(Debug, Clone, Default)]
pub struct ExportOptions {
    /// `None`: only the log (then `log` must be set).
    pub format: Option<ExportFormat>,
    /// Statuses to export; `None`: `default_statuses()`.
    pub statuses: Option<Vec<Status>>,
    /// Output folder (shp) or file (geojson, gpkg); `None`: beside the project under `export/`.
    pub out: Option<PathBuf>,
    pub log: Option<LogFormat>,
}

/// What an export wrote.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ExportSummary {
    pub project: PathBuf,
    pub statuses: Vec<String>,
    /// Features exported per layer (every layer, zeros included).
    pub layers: BTreeMap<String, usize>,
    pub features: usize,
    /// Files (or the shapefile folder's `.shp` files) written.
    pub written: Vec<PathBuf>,
    pub log_rows: usize,
}

/// Every status except `rejected` and `deleted`: what a reviewed map publishes by default.
pub fn default_statuses() -> Vec<Status> {
    Status::ALL.into_iter().filter(|s| !matches!(s, Status::Rejected | Status::Deleted)).collect()
}

/// Parses `confirmed,corrected` (case-insensitive, spaces allowed); unknown names are errors
/// with a suggestion.
pub fn parse_statuses(text: &str) -> Result<Vec<Status>> {
    let names: Vec<&str> = Status::ALL.iter().map(|s| s.as_str()).collect();
    let mut out = Vec::new();
    for word in text.split(',').map(str::trim) {
        if word.is_empty() {
            continue;
        }
        let lower = word.to_ascii_lowercase();
        let status = Status::parse(&lower).ok_or_else(|| {
            let hint = crate::util::did_you_mean(&lower, &names)
                .map(|s| format!(" (did you mean `{s}`?)"))
                .unwrap_or_default();
            Error::option("--status", "status", format!("unknown status `{word}`{hint}; known: {}", names.join(", ")))
        })?;
        if !out.contains(&status) {
            out.push(status);
        }
    }
    if out.is_empty() {
        return Err(Error::option("--status", "status", format!("name at least one status of {}", names.join(", "))));
    }
    Ok(out)
}

/// A run folder means its `project.gpkg`.
pub fn resolve_project(path: &Path) -> PathBuf {
    if path.is_dir() { path.join("project.gpkg") } else { path.to_path_buf() }
}

/// The output folder used when `--out` is not given: `export/` beside the project.
fn default_dir(project: &Path) -> PathBuf {
    project.parent().map(|p| p.join("export")).unwrap_or_else(|| PathBuf::from("export"))
}

/// Exports the selected features of `project` (a file, or a run folder holding `project.gpkg`).
pub fn export(project: &Path, opts: &ExportOptions) -> Result<ExportSummary> {
    let project = resolve_project(project);
    if opts.format.is_none() && opts.log.is_none() {
        return Err(Error::usage("export: give --format shp|geojson|gpkg, --log csv|json, or both"));
    }
    let store = GpkgStore::open_read_only(&project)?;
    let statuses = opts.statuses.clone().unwrap_or_else(default_statuses);
    let all = store.features_with_clusters()?;
    let layers = store.layers()?;
    let selected: Vec<&(ReviewFeature, Vec<String>)> =
        all.iter().filter(|(f, _)| statuses.contains(&f.status)).collect();
    let mut counts: BTreeMap<String, usize> = layers.iter().map(|(l, _)| (l.clone(), 0)).collect();
    for (f, _) in &selected {
        *counts.entry(f.layer.clone()).or_default() += 1;
    }
    let crs = store.crs()?;
    let mut written = Vec::new();
    let mut log_dir = opts.out.clone().map(|o| {
        if opts.format == Some(ExportFormat::Shp) { o } else { o.parent().map(Path::to_path_buf).unwrap_or_default() }
    });
    match opts.format {
        None => {}
        Some(ExportFormat::Shp) => {
            let dir = opts.out.clone().unwrap_or_else(|| default_dir(&project).join("shp"));
            let items = to_candidates(&store, &selected)?;
            written = crate::export::shapefile::write_reviewed_layers(&dir, &items, &layers, crs.as_ref())?;
            log_dir = Some(dir);
        }
        Some(ExportFormat::Geojson) => {
            let path = opts.out.clone().unwrap_or_else(|| default_dir(&project).join("features.geojson"));
            create_parent(&path)?;
            let items = to_candidates(&store, &selected)?;
            crate::export::geojson::write_reviewed(&path, &items, crs.as_ref())?;
            log_dir = path.parent().map(Path::to_path_buf);
            written.push(path);
        }
        Some(ExportFormat::Gpkg) => {
            let path = opts.out.clone().unwrap_or_else(|| default_dir(&project).join("map.gpkg"));
            if same_file(&path, &project) {
                return Err(Error::option(
                    "--out",
                    "out",
                    format!("{} is the project itself; choose another file", path.display()),
                ));
            }
            create_parent(&path)?;
            let data = ProjectData {
                crs: crs.clone(),
                classes: store.class_rows()?,
                layers: layers.clone(),
                features: selected.iter().map(|(f, ids)| (f.clone(), ids.clone())).collect(),
                trajectory: store.trajectory_samples()?,
                runs: store.runs()?,
                time: schema::now(),
            };
            super::write_file(&path, &data)?;
            log_dir = path.parent().map(Path::to_path_buf);
            written.push(path);
        }
    }
    let mut log_rows = 0;
    if let Some(format) = opts.log {
        let dir = log_dir.filter(|d| !d.as_os_str().is_empty()).unwrap_or_else(|| default_dir(&project));
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        let log = store.log()?;
        log_rows = log.len();
        let (path, bytes) = match format {
            LogFormat::Csv => (dir.join("edit_log.csv"), log_csv(&log).into_bytes()),
            LogFormat::Json => {
                let mut text =
                    serde_json::to_vec_pretty(&log).map_err(|e| Error::input(&project, "edit_log", e.to_string()))?;
                text.push(b'\n');
                (dir.join("edit_log.json"), text)
            }
        };
        crate::util::write_atomic(&path, &bytes)?;
        written.push(path);
    }
    Ok(ExportSummary {
        project,
        statuses: statuses.iter().map(|s| s.as_str().to_string()).collect(),
        features: selected.len(),
        layers: counts,
        written,
        log_rows,
    })
}

fn create_parent(path: &Path) -> Result<()> {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => std::fs::create_dir_all(p).map_err(|e| Error::io(p, e)),
        _ => Ok(()),
    }
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// The features as `Candidate`s (what the writers take) with their review fields. The class
/// may be a rule-class name (`edge_line`): its output class comes from the `classes` table.
fn to_candidates(
    store: &GpkgStore,
    features: &[&(ReviewFeature, Vec<String>)],
) -> Result<Vec<(Candidate, ReviewFields)>> {
    let classes = store.class_rows()?;
    let standard = store.runs()?.first().map(|r| r.rules_standard.clone()).unwrap_or_default();
    features
        .iter()
        .map(|(f, _)| {
            let class = MarkingClass::parse(&f.class)
                .or_else(|| classes.iter().find(|c| c.class == f.class).and_then(|c| MarkingClass::parse(&c.output)))
                .ok_or_else(|| {
                    Error::input(
                        store.path(),
                        format!("feature {} (`{}`)", f.id, f.key),
                        format!("class `{}` is neither an output class nor a class of the rule file", f.class),
                    )
                })?;
            let measure = |k: &str| f.evidence.get(k).copied().unwrap_or(0.0);
            let candidate = Candidate {
                id: f.key.clone(),
                class,
                layer: f.layer.clone(),
                confidence: f.confidence,
                rule: f.rule.clone(),
                standard: f.rule.split_once('/').map(|(s, _)| s.to_string()).unwrap_or_else(|| standard.clone()),
                length: measure("length"),
                width: measure("width"),
                aspect: measure("aspect"),
                heading_deg: measure("heading_deg"),
                points: measure("points").max(0.0).round() as u64,
                mean_intensity: measure("mean_intensity"),
                style: f.attributes.get("style").cloned(),
                color: f.attributes.get("color").cloned(),
                geometry: f.geometry.clone(),
                station: f.station,
                offset: f.offset,
            };
            Ok((
                candidate,
                ReviewFields {
                    fid: f.id,
                    status: f.status.as_str().to_string(),
                    subtype: f.attributes.get("subtype").cloned().unwrap_or_default(),
                    lane: f.attributes.get("lane").cloned().unwrap_or_default(),
                },
            ))
        })
        .collect()
}

/// RFC 4180 CSV of every log column; `before`/`after` as JSON text.
fn log_csv(log: &[crate::review::LogEntry]) -> String {
    fn field(s: &str) -> String {
        if s.contains([',', '"', '\n', '\r']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.to_string() }
    }
    let json = |f: &ReviewFeature| serde_json::to_string(f).unwrap_or_default();
    let mut out = String::from("seq,action_id,time,operator,feature_id,action,reverts,before,after,comment\r\n");
    for e in log {
        let row = [
            e.seq.to_string(),
            e.action_id.to_string(),
            e.time.clone(),
            e.operator.clone(),
            e.feature_id.to_string(),
            e.action.clone(),
            e.reverts.map(|r| r.to_string()).unwrap_or_default(),
            e.before.as_ref().map(json).unwrap_or_default(),
            json(&e.after),
            e.comment.clone().unwrap_or_default(),
        ];
        out.push_str(&row.iter().map(|s| field(s)).collect::<Vec<_>>().join(","));
        out.push_str("\r\n");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statuses_parse_with_suggestions() {
        assert_eq!(
            parse_statuses("confirmed, Corrected,confirmed").unwrap(),
            vec![Status::Confirmed, Status::Corrected]
        );
        let e = parse_statuses("confirmd").unwrap_err().to_string();
        assert!(e.contains("did you mean `confirmed`?"), "{e}");
        assert!(parse_statuses(" , ").is_err());
        assert!(!default_statuses().contains(&Status::Rejected));
        assert!(default_statuses().contains(&Status::Candidate));
    }
}
