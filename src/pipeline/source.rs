//! The survey as `run` reads it: LAS/LAZ are streamed batch by batch from the file; a PLY (no
//! header bounds, no streaming reader) is read whole once and handed out in the same batches, so
//! tiling, the trajectory estimate and the plan see one interface whatever the format. The
//! last PLY read is kept until [`forget`] so the plan, the estimate and the tiling parse it once.
use crate::error::{Error, Result};
use crate::io::las::{Batch, LasInfo};
use crate::model::PointCloud;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The last PLY read: path, size and modification time (a changed file is read again), cloud.
type Memo = Option<(PathBuf, u64, std::time::SystemTime, Arc<PointCloud>)>;
static LAST_READ: Mutex<Memo> = Mutex::new(None);

/// Reads a PLY, or hands out the copy read last if the file has not changed since.
fn read_whole(path: &Path) -> Result<Arc<PointCloud>> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    let stamp = (meta.len(), meta.modified().map_err(|e| Error::io(path, e))?);
    let mut memo = LAST_READ.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((p, len, time, cloud)) = memo.as_ref()
        && p == path
        && (*len, *time) == stamp
    {
        return Ok(cloud.clone());
    }
    *memo = None;
    let cloud = Arc::new(crate::io::ply::read(path)?);
    *memo = Some((path.to_path_buf(), stamp.0, stamp.1, cloud.clone()));
    Ok(cloud)
}

/// Drops the kept PLY (once the survey is tiled, the tiles hold the points).
pub fn forget() {
    *LAST_READ.lock().unwrap_or_else(|e| e.into_inner()) = None;
}

/// Points per batch handed out for a cloud read whole (the LAS reader's order of magnitude).
const BATCH_POINTS: usize = 1 << 16;

/// Whether `run` reads this file whole rather than streaming it.
pub fn is_whole_file(path: &Path) -> bool {
    crate::io::ext(path) == "ply"
}

/// Header-like summary (points, bounds, CRS, fields) of a run input.
pub fn info(path: &Path) -> Result<LasInfo> {
    if !is_whole_file(path) {
        return crate::io::las::info(path);
    }
    Ok(info_of(read_whole(path)?.as_ref()))
}

/// The summary of a cloud in memory, as a LAS header would give it.
fn info_of(cloud: &PointCloud) -> LasInfo {
    let (lo, hi) = cloud.bounds().unwrap_or(([0.0; 3], [0.0; 3]));
    let world = |p: [f32; 3]| [0, 1, 2].map(|k| cloud.origin[k] + p[k] as f64);
    LasInfo {
        version: "PLY".into(),
        point_format: 0,
        points: cloud.len() as u64,
        min: world(lo),
        max: world(hi),
        crs: cloud.crs.clone(),
        compressed: false,
        has_time: !cloud.gps_time.is_empty(),
        has_rgb: cloud.has_rgb(),
    }
}

/// Visits every point of the input in batches (world coordinates), like
/// [`crate::io::las::for_each_batch`].
pub fn for_each_batch(path: &Path, mut visit: impl FnMut(&Batch<'_>) -> Result<()>) -> Result<()> {
    if !is_whole_file(path) {
        return crate::io::las::for_each_batch(path, visit);
    }
    let cloud = read_whole(path)?;
    let (mut x, mut y, mut z) = (Vec::new(), Vec::new(), Vec::new());
    for start in (0..cloud.len()).step_by(BATCH_POINTS) {
        let end = (start + BATCH_POINTS).min(cloud.len());
        x.clear();
        y.clear();
        z.clear();
        for p in &cloud.xyz[start..end] {
            x.push(cloud.origin[0] + p[0] as f64);
            y.push(cloud.origin[1] + p[1] as f64);
            z.push(cloud.origin[2] + p[2] as f64);
        }
        let time = if cloud.gps_time.is_empty() { &[][..] } else { &cloud.gps_time[start..end] };
        let rgb = cloud.rgb.as_ref().map(|c| &c[start..end]).unwrap_or(&[]);
        visit(&Batch {
            start: start as u64,
            x: &x,
            y: &y,
            z: &z,
            intensity: &cloud.intensity[start..end],
            time,
            rgb,
            pulse: &[],
        })?;
    }
    Ok(())
}
