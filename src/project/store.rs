//! `GpkgStore`: the review engine's `Store` over a project file. `open` checks that the file is
//! a roadcode project, that it is writable, and takes the review lock; `open_read_only` (export,
//! inspection) takes no lock and refuses to commit. Every commit is one `BEGIN IMMEDIATE`
//! transaction in WAL mode with `synchronous=FULL`: durable when it returns.
use super::lock::ReviewLock;
use super::schema::{self, ClassRow, RunInfo};
use crate::error::{Error, Result};
use crate::model::Crs;
use crate::review::{Change, LogEntry, ReviewFeature, Store, StoredTrajectory};
use rusqlite::{Connection, OpenFlags, OptionalExtension, TransactionBehavior, params};
use std::path::{Path, PathBuf};

/// A project opened for review (locked, writable) or for reading.
pub struct GpkgStore {
    path: PathBuf,
    conn: Connection,
    operator: String,
    /// `None` when opened read-only or unlocked.
    lock: Option<ReviewLock>,
    writable: bool,
}

impl std::fmt::Debug for GpkgStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpkgStore").field("path", &self.path).field("writable", &self.writable).finish()
    }
}

fn not_project(path: &Path, why: impl std::fmt::Display) -> Error {
    Error::input(path, "project", format!("not a roadcode project: {why}"))
}

impl GpkgStore {
    /// Opens `path` for review by `operator`: a roadcode project, writable, and not being
    /// reviewed by anyone else (takes `<path>.lock`; a stale lock is taken over, see `lock_warning`).
    pub fn open(path: &Path, operator: &str) -> Result<GpkgStore> {
        check_file(path)?;
        if is_read_only(path) {
            return Err(Error::input(
                path,
                "project",
                "read-only: the project file cannot be written, so edits could not be saved (use `roadcode export` to read it, or make it writable)",
            ));
        }
        // Validate before locking, so a wrong file never leaves a lock file behind.
        drop(Self::connect(path, false)?);
        let lock = ReviewLock::acquire(path, operator)?;
        let mut store = Self::connect(path, true)?;
        store.operator = operator.to_string();
        store.lock = Some(lock);
        Ok(store)
    }

    /// Opens writable without the review lock (tools that hold their own exclusion, tests).
    pub fn open_unlocked(path: &Path, operator: &str) -> Result<GpkgStore> {
        check_file(path)?;
        if is_read_only(path) {
            return Err(Error::input(path, "project", "read-only: the project file cannot be written"));
        }
        let mut store = Self::connect(path, true)?;
        store.operator = operator.to_string();
        Ok(store)
    }

    /// Opens for reading only: no lock (a review may be running), `commit` and `set_state` fail.
    pub fn open_read_only(path: &Path) -> Result<GpkgStore> {
        check_file(path)?;
        Self::connect(path, false)
    }

    fn connect(path: &Path, writable: bool) -> Result<GpkgStore> {
        let flags = if writable {
            OpenFlags::SQLITE_OPEN_READ_WRITE | OpenFlags::SQLITE_OPEN_NO_MUTEX | OpenFlags::SQLITE_OPEN_URI
        } else {
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX | OpenFlags::SQLITE_OPEN_URI
        };
        let conn = Connection::open_with_flags(path, flags).map_err(|e| not_project(path, e))?;
        // Another process may hold a write transaction for a moment; wait rather than fail.
        let _ = conn.busy_timeout(std::time::Duration::from_secs(5));
        let app: i32 = conn
            .pragma_query_value(None, "application_id", |r| r.get(0))
            .map_err(|e| not_project(path, format!("not an SQLite database ({e})")))?;
        if app != schema::APPLICATION_ID {
            return Err(not_project(
                path,
                format!("not a GeoPackage (application_id {app:#x}, expected 0x47504b47 `GPKG`)"),
            ));
        }
        let has = |table: &str| -> bool {
            conn.query_row("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?1", [table], |_| Ok(()))
                .optional()
                .ok()
                .flatten()
                .is_some()
        };
        let missing: Vec<&str> =
            ["gpkg_contents", "gpkg_geometry_columns", "runs", "edit_log", "review_state", "classes"]
                .into_iter()
                .filter(|t| !has(t))
                .collect();
        if !missing.is_empty() {
            return Err(not_project(
                path,
                format!("a GeoPackage without the roadcode tables ({})", missing.join(", ")),
            ));
        }
        let marker: Option<String> = conn
            .query_row("SELECT value FROM review_state WHERE key = ?1", [schema::MARKER_KEY], |r| r.get(0))
            .optional()
            .map_err(|e| not_project(path, e))?;
        match marker.as_deref() {
            Some(schema::MARKER_VALUE) => {}
            Some(v) => {
                return Err(Error::input(
                    path,
                    "project",
                    format!(
                        "project format `{v}` is not supported by roadcode {} (format {})",
                        env!("CARGO_PKG_VERSION"),
                        schema::MARKER_VALUE
                    ),
                ));
            }
            None => return Err(not_project(path, format!("review_state has no `{}` marker", schema::MARKER_KEY))),
        }
        let sql = |e: rusqlite::Error| Error::input(path, "opening", e.to_string());
        if writable {
            let mode: String = conn.query_row("PRAGMA journal_mode=WAL", [], |r| r.get(0)).map_err(sql)?;
            if !mode.eq_ignore_ascii_case("wal") {
                return Err(Error::input(path, "opening", format!("cannot switch to WAL journal mode (got {mode})")));
            }
            conn.pragma_update(None, "synchronous", "FULL").map_err(sql)?;
        }
        conn.pragma_update(None, "foreign_keys", "ON").map_err(sql)?;
        Ok(GpkgStore { path: path.to_path_buf(), conn, operator: String::new(), lock: None, writable })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn operator(&self) -> &str {
        &self.operator
    }

    /// The message when `open` took over a stale lock (show it to the operator).
    pub fn lock_warning(&self) -> Option<&str> {
        self.lock.as_ref().and_then(|l| l.warning.as_deref())
    }

    fn sql(&self, place: &str) -> impl Fn(rusqlite::Error) -> Error + '_ {
        let place = place.to_string();
        move |e| Error::input(&self.path, place.clone(), e.to_string())
    }

    /// The CRS features are stored in (the srs of the feature layers), `None` when undefined.
    pub fn crs(&self) -> Result<Option<Crs>> {
        let row: Option<(i32, String, i64, String)> = self
            .conn
            .query_row(
                "SELECT s.srs_id, s.organization, s.organization_coordsys_id, s.definition FROM gpkg_geometry_columns g JOIN gpkg_spatial_ref_sys s ON s.srs_id = g.srs_id ORDER BY g.table_name LIMIT 1",
                [],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)),
            )
            .optional()
            .map_err(self.sql("gpkg_spatial_ref_sys"))?;
        Ok(row.and_then(|(id, org, code, def)| {
            if id <= 0 {
                None
            } else if org.eq_ignore_ascii_case("EPSG") {
                let mut c = Crs::from_epsg(code as u32);
                if def != "undefined" {
                    c.wkt = Some(def);
                }
                Some(c)
            } else {
                (def != "undefined").then(|| Crs::from_wkt(&def))
            }
        }))
    }

    /// The `runs` rows.
    pub fn runs(&self) -> Result<Vec<RunInfo>> {
        schema::read_runs(&self.conn).map_err(self.sql("runs"))
    }

    /// The `classes` rows (every rule class, in rule order).
    pub fn class_rows(&self) -> Result<Vec<ClassRow>> {
        schema::read_classes(&self.conn).map_err(self.sql("classes"))
    }

    /// Layers with their geometry kind (true = line), by name.
    pub fn layers(&self) -> Result<Vec<(String, bool)>> {
        Ok(schema::layers(&self.conn).map_err(self.sql("gpkg_contents"))?.into_iter().map(|(n, l, _)| (n, l)).collect())
    }

    /// All features with their cluster ids, ordered by id.
    pub fn features_with_clusters(&self) -> Result<Vec<(ReviewFeature, Vec<String>)>> {
        let mut all = Vec::new();
        for (layer, _, _) in schema::layers(&self.conn).map_err(self.sql("gpkg_contents"))? {
            match schema::read_layer(&self.conn, &layer).map_err(self.sql(&format!("layer `{layer}`")))? {
                Ok(rows) => all.extend(rows),
                Err((layer, fid, m)) => return Err(Error::input(&self.path, format!("layer `{layer}`, fid {fid}"), m)),
            }
        }
        all.sort_by_key(|(f, _)| f.id);
        Ok(all)
    }

    /// The trajectory as stored: (time, x, y, z, heading) per sample, empty without one.
    pub(crate) fn trajectory_samples(&self) -> Result<Vec<[f64; 5]>> {
        let sql = self.sql("trajectory");
        let exists = self
            .conn
            .query_row("SELECT 1 FROM gpkg_contents WHERE table_name = ?1", [schema::TRAJECTORY], |_| Ok(()))
            .optional()
            .map_err(&sql)?
            .is_some();
        if !exists {
            return Ok(Vec::new());
        }
        let mut q = self
            .conn
            .prepare(&format!("SELECT fid, geom, time, heading FROM \"{}\" ORDER BY fid", schema::TRAJECTORY))
            .map_err(&sql)?;
        let mut rows = q.query([]).map_err(&sql)?;
        let mut out = Vec::new();
        while let Some(r) = rows.next().map_err(&sql)? {
            let (fid, blob, time, heading): (i64, Vec<u8>, f64, f64) =
                (r.get(0).map_err(&sql)?, r.get(1).map_err(&sql)?, r.get(2).map_err(&sql)?, r.get(3).map_err(&sql)?);
            match super::geom::decode(&blob) {
                Ok(super::geom::Decoded::Point(p)) => out.push([time, p[0], p[1], p[2], heading]),
                Ok(_) => return Err(Error::input(&self.path, format!("trajectory fid {fid}"), "expected a point")),
                Err(m) => return Err(Error::input(&self.path, format!("trajectory fid {fid}"), m)),
            }
        }
        Ok(out)
    }

    /// `PRAGMA integrity_check`: `ok`, or SQLite's list of problems.
    pub fn integrity_check(&self) -> Result<String> {
        let mut q = self.conn.prepare("PRAGMA integrity_check").map_err(self.sql("integrity_check"))?;
        let rows: Vec<String> = q
            .query_map([], |r| r.get(0))
            .map_err(self.sql("integrity_check"))?
            .collect::<rusqlite::Result<_>>()
            .map_err(self.sql("integrity_check"))?;
        Ok(rows.join("\n"))
    }

    fn require_writable(&self) -> Result<()> {
        if self.writable {
            Ok(())
        } else {
            Err(Error::input(&self.path, "project", "opened read-only: edits cannot be saved"))
        }
    }

    /// Checks a feature before it is written: a usable layer name, a geometry that fits the
    /// layer, finite numbers.
    fn check_feature(&self, f: &ReviewFeature, layers: &[(String, bool, i32)]) -> Result<()> {
        let place = || format!("feature {} (`{}`)", f.id, f.key);
        schema::check_layer_name(&f.layer).map_err(|m| Error::input(&self.path, place(), m))?;
        let pts = f.geometry.points();
        let shape_ok = match &f.geometry {
            crate::model::Geometry::LineString(p) => p.len() >= 2,
            crate::model::Geometry::Polygon(p) => p.len() >= 4 && p.first() == p.last(),
        };
        if !shape_ok || !pts.iter().flatten().all(|v| v.is_finite()) {
            return Err(Error::input(
                &self.path,
                place(),
                "geometry: needs ≥ 2 finite vertices (line) or a closed ring of ≥ 4 (polygon)",
            ));
        }
        if !(f.confidence.is_finite() && f.station.is_finite() && f.offset.is_finite()) {
            return Err(Error::input(&self.path, place(), "confidence, station and offset must be finite"));
        }
        if let Some((_, linear, _)) = layers.iter().find(|(n, _, _)| *n == f.layer)
            && !schema::fits(&f.geometry, *linear)
        {
            return Err(Error::input(
                &self.path,
                place(),
                format!(
                    "layer `{}` holds {}s; this feature's geometry is a {}",
                    f.layer,
                    if *linear { "line" } else { "polygon" },
                    if *linear { "polygon" } else { "line" }
                ),
            ));
        }
        Ok(())
    }
}

/// Missing files and directories are not projects; SQLite would create an empty database.
fn check_file(path: &Path) -> Result<()> {
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => Ok(()),
        Ok(_) => Err(not_project(path, "not a file")),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(not_project(path, "no such file")),
        Err(e) => Err(Error::io(path, e)),
    }
}

/// Read-only by permission bits (even for root, who could write anyway: the owner meant it) or
/// by the filesystem refusing a write open.
fn is_read_only(path: &Path) -> bool {
    let by_mode = std::fs::metadata(path).map(|m| m.permissions().readonly()).unwrap_or(false);
    by_mode || std::fs::OpenOptions::new().write(true).open(path).is_err()
}

impl Store for GpkgStore {
    fn features(&self) -> Result<Vec<ReviewFeature>> {
        Ok(self.features_with_clusters()?.into_iter().map(|(f, _)| f).collect())
    }

    fn commit(&mut self, change: &Change) -> Result<i64> {
        self.require_writable()?;
        let path = self.path.clone();
        let sql = |e: rusqlite::Error| Error::input(&path, "commit", e.to_string());
        let mut layers = schema::layers(&self.conn).map_err(sql)?;
        for (_, after) in &change.features {
            self.check_feature(after, &layers)?;
        }
        let srs = layers.first().map(|l| l.2).unwrap_or(-1);
        let time = schema::now();
        let tx = self.conn.transaction_with_behavior(TransactionBehavior::Immediate).map_err(sql)?;
        let action_id: i64 =
            tx.query_row("SELECT COALESCE(MAX(action_id), 0) + 1 FROM edit_log", [], |r| r.get(0)).map_err(sql)?;
        for (before, after) in &change.features {
            // A layer the project does not have yet (a class added to the rule file later).
            if !layers.iter().any(|(n, _, _)| *n == after.layer) {
                let linear = matches!(after.geometry, crate::model::Geometry::LineString(_));
                schema::create_layer(&tx, &after.layer, linear, srs, &time).map_err(sql)?;
                layers.push((after.layer.clone(), linear, srs));
            }
            let mut cluster_ids: Option<Vec<String>> = None;
            if let Some(old) = schema::layer_of(&tx, &layers, after.id).map_err(sql)?
                && old != after.layer
            {
                // A re-label across layers: the row moves tables and keeps its fid.
                let ids: String = tx
                    .query_row(&format!("SELECT \"cluster_ids\" FROM \"{old}\" WHERE \"fid\" = ?1"), [after.id], |r| {
                        r.get(0)
                    })
                    .map_err(sql)?;
                cluster_ids = Some(serde_json::from_str(&ids).unwrap_or_default());
                tx.execute(&format!("DELETE FROM \"{old}\" WHERE \"fid\" = ?1"), [after.id]).map_err(sql)?;
                schema::touch(&tx, &old, &time).map_err(sql)?;
            }
            let layer_srs = layers.iter().find(|(n, _, _)| *n == after.layer).map(|l| l.2).unwrap_or(srs);
            schema::upsert_feature(&tx, after, cluster_ids.as_deref(), layer_srs).map_err(sql)?;
            schema::expand_extent(&tx, &after.layer, after.geometry.points()).map_err(sql)?;
            schema::touch(&tx, &after.layer, &time).map_err(sql)?;
            let json =
                |f: &ReviewFeature| serde_json::to_string(f).map_err(|e| Error::input(&path, "commit", e.to_string()));
            let before_json = before.as_ref().map(json).transpose()?;
            tx.execute(
                "INSERT INTO edit_log (action_id, time, operator, feature_id, action, reverts, before, after, comment) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
                params![
                    action_id,
                    change.time,
                    change.operator,
                    after.id,
                    change.action,
                    change.reverts,
                    before_json,
                    json(after)?,
                    change.comment
                ],
            )
            .map_err(sql)?;
        }
        tx.commit().map_err(sql)?;
        Ok(action_id)
    }

    fn log(&self) -> Result<Vec<LogEntry>> {
        let sql = self.sql("edit_log");
        let mut q = self
            .conn
            .prepare("SELECT seq, action_id, time, operator, feature_id, action, reverts, before, after, comment FROM edit_log ORDER BY seq")
            .map_err(&sql)?;
        let rows = q
            .query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, i64>(1)?,
                    r.get::<_, String>(2)?,
                    r.get::<_, String>(3)?,
                    r.get::<_, i64>(4)?,
                    r.get::<_, String>(5)?,
                    r.get::<_, Option<i64>>(6)?,
                    r.get::<_, Option<String>>(7)?,
                    r.get::<_, String>(8)?,
                    r.get::<_, Option<String>>(9)?,
                ))
            })
            .map_err(&sql)?;
        let mut out = Vec::new();
        for row in rows {
            let (seq, action_id, time, operator, feature_id, action, reverts, before, after, comment) =
                row.map_err(&sql)?;
            let parse = |text: &str, col: &str| -> Result<ReviewFeature> {
                serde_json::from_str(text)
                    .map_err(|e| Error::input(&self.path, format!("edit_log seq {seq}, {col}"), e.to_string()))
            };
            out.push(LogEntry {
                seq,
                action_id,
                time,
                operator,
                feature_id,
                action,
                reverts,
                before: before.as_deref().map(|b| parse(b, "before")).transpose()?,
                after: parse(&after, "after")?,
                comment,
            });
        }
        Ok(out)
    }

    fn next_feature_id(&self) -> Result<i64> {
        let sql = self.sql("next feature id");
        let mut max: i64 =
            self.conn.query_row("SELECT COALESCE(MAX(feature_id), 0) FROM edit_log", [], |r| r.get(0)).map_err(&sql)?;
        for (layer, _, _) in schema::layers(&self.conn).map_err(&sql)? {
            let m: i64 = self
                .conn
                .query_row(&format!("SELECT COALESCE(MAX(\"fid\"), 0) FROM \"{layer}\""), [], |r| r.get(0))
                .map_err(&sql)?;
            max = max.max(m);
        }
        Ok(max + 1)
    }

    fn state(&self, key: &str) -> Result<Option<String>> {
        self.conn
            .query_row("SELECT value FROM review_state WHERE key = ?1", [key], |r| r.get(0))
            .optional()
            .map_err(self.sql("review_state"))
    }

    fn set_state(&mut self, key: &str, value: &str) -> Result<()> {
        self.require_writable()?;
        if key == schema::MARKER_KEY {
            return Err(Error::usage(format!("review state key `{key}` is reserved")));
        }
        self.conn
            .execute(
                "INSERT INTO review_state (key, value) VALUES (?1, ?2) ON CONFLICT(key) DO UPDATE SET value = excluded.value",
                params![key, value],
            )
            .map_err(self.sql("review_state"))?;
        Ok(())
    }

    fn trajectory(&self) -> Result<Option<StoredTrajectory>> {
        let samples: Vec<[f64; 3]> = self.trajectory_samples()?.into_iter().map(|s| [s[1], s[2], s[4]]).collect();
        Ok((!samples.is_empty()).then_some(StoredTrajectory { samples }))
    }

    fn classes(&self) -> Result<Vec<(String, String, bool)>> {
        // The menu offers output classes (what features carry), each once, in first rule order.
        let mut out: Vec<(String, String, bool)> = Vec::new();
        for c in self.class_rows()? {
            if !out.iter().any(|(name, _, _)| *name == c.output) {
                out.push((c.output, c.layer, c.linear));
            }
        }
        Ok(out)
    }
}
