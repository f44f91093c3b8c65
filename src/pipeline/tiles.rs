//! Tiling along the trajectory: the survey is streamed once and its points are spilled into
//! per-tile buffers (in memory for small surveys, temporary files otherwise), each tile holding
//! its core station range plus an overlap on both sides. Processing then loads one tile at a
//! time, so memory follows the tile length, not the survey size.
use crate::error::{Error, Result};
use crate::io::las::{DEFAULT_PULSE, PulseFields};
use crate::model::{PointCloud, TrackIndex};
use rayon::prelude::*;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Surveys with fewer points than this are spilled to memory instead of files.
const IN_MEMORY_POINTS: u64 = 4_000_000;
/// Bytes per spilled point: x, y, z as i32 in 0.1 mm from the origin, intensity u16, time f64,
/// a core flag, the tiling's `[station, offset]` as two f32 (see [`Spill::load`]), then the
/// record's pulse fields (returns, flags, scan angle, ...: [`PulseFields`], at [`PULSE_AT`]).
const RECORD: usize = PULSE_AT + 8;
const PULSE_AT: usize = 4 * 3 + 2 + 8 + 1 + 4 * 2;
/// Extra bytes per point when the survey has colour (three u16 after the pulse fields); colourless
/// surveys spill the short record, so colour support costs them nothing.
const RGB_BYTES: usize = 6;
const SPILL_SCALE: f64 = 1.0e4;
/// Points per parallel encoding task of the spill.
const SPILL_PART: usize = 1 << 14;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Tile {
    pub index: usize,
    /// Station range whose features this tile publishes.
    pub core: (f64, f64),
    /// Station range of the points it loads.
    pub ext: (f64, f64),
}

/// Tiles of `tile_length` covering stations 0..length (the first and last reach past the ends).
pub fn plan(length: f64, tile_length: f64, overlap: f64) -> Vec<Tile> {
    let n = ((length / tile_length).round() as usize).max(1);
    let step = length / n as f64;
    (0..n)
        .map(|i| {
            let lo = if i == 0 { f64::NEG_INFINITY } else { i as f64 * step };
            let hi = if i + 1 == n { f64::INFINITY } else { (i + 1) as f64 * step };
            Tile { index: i, core: (lo, hi), ext: (lo - overlap, hi + overlap) }
        })
        .collect()
}

enum Sink {
    Memory(Vec<u8>),
    File(PathBuf, BufWriter<std::fs::File>),
}

impl Sink {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        match self {
            Sink::Memory(v) => {
                v.extend_from_slice(bytes);
                Ok(())
            }
            Sink::File(_, w) => w.write_all(bytes),
        }
    }
}

/// The spilled survey.
pub struct Spill {
    pub origin: [f64; 3],
    pub has_time: bool,
    /// The survey's point format carries colour (spilled with every point).
    pub has_rgb: bool,
    pub crs: Option<crate::model::Crs>,
    pub tiles: Vec<Tile>,
    sinks: Vec<Sink>,
    /// Points per tile buffer (core + overlap).
    pub counts: Vec<u64>,
    /// Points farther from the trajectory than the index's reach (kept only for the
    /// classified cloud, as unclassified).
    pub far: u64,
    pub total: u64,
    dir: Option<PathBuf>,
}

impl Drop for Spill {
    fn drop(&mut self) {
        if let Some(d) = &self.dir {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}

/// Streams `path` once and distributes its points over `tiles` (index `tiles.len()` holds the
/// far points). `spill_dir` receives temporary files for large surveys.
pub fn distribute(path: &Path, track: &TrackIndex, tiles: Vec<Tile>, spill_dir: &Path) -> Result<Spill> {
    let info = super::source::info(path)?;
    let origin = [info.min[0].floor(), info.min[1].floor(), info.min[2].floor()];
    let to = track.origin();
    let n_sinks = tiles.len() + 1;
    let dir = if info.points > IN_MEMORY_POINTS {
        let d = spill_dir.join(format!("spill-{}", std::process::id()));
        std::fs::create_dir_all(&d).map_err(|e| Error::io(&d, e))?;
        Some(d)
    } else {
        None
    };
    let mut sinks: Vec<Sink> = (0..n_sinks)
        .map(|i| match &dir {
            None => Ok(Sink::Memory(Vec::new())),
            Some(d) => {
                let p = d.join(format!("tile-{i}.bin"));
                let f = std::fs::File::create(&p).map_err(|e| Error::io(&p, e))?;
                Ok(Sink::File(p, BufWriter::with_capacity(1 << 20, f)))
            }
        })
        .collect::<Result<_>>()?;
    let mut counts = vec![0u64; n_sinks];
    let mut has_time = true;
    let has_rgb = info.has_rgb;
    let record = RECORD + if has_rgb { RGB_BYTES } else { 0 };
    let mut total = 0u64;
    super::source::for_each_batch(path, |b| {
        has_time &= !b.time.is_empty();
        total += b.x.len() as u64;
        // `[station, offset]` per point (parallel), then append records per destination.
        let stations: Vec<Option<(f64, f64)>> = (0..b.x.len())
            .into_par_iter()
            .map(|i| track.project_within([b.x[i] - to[0], b.y[i] - to[1]]).map(|c| (c.station, c.offset)))
            .collect();
        if has_rgb && b.rgb.len() != b.x.len() {
            return Err(Error::input(
                path,
                format!("point {}", b.start + 1),
                "the point format has colour but a batch has none",
            ));
        }
        // Records are encoded in parallel, a part of the batch per task, into one buffer per
        // destination the part touches (a part spans metres, so one or two tiles); appending
        // the parts in order keeps every tile's points in file order.
        let far_sink = tiles.len();
        let parts: Vec<Vec<(usize, Vec<u8>)>> = (0..b.x.len().div_ceil(SPILL_PART))
            .into_par_iter()
            .map(|part| {
                let mut out: Vec<(usize, Vec<u8>)> = Vec::new();
                let mut buf = [0u8; RECORD + RGB_BYTES];
                let rec = &mut buf[..record];
                // A part's first destination usually takes all of it: sized once, no regrowth.
                let mut put = |sink: usize, rec: &[u8]| match out.iter_mut().find(|(s, _)| *s == sink) {
                    Some((_, v)) => v.extend_from_slice(rec),
                    None => {
                        let mut v = Vec::with_capacity(if out.is_empty() { SPILL_PART * record } else { 0 });
                        v.extend_from_slice(rec);
                        out.push((sink, v))
                    }
                };
                for i in part * SPILL_PART..((part + 1) * SPILL_PART).min(b.x.len()) {
                    let enc = |v: f64, o: f64| {
                        (((v - o) * SPILL_SCALE).round() as i64).clamp(i32::MIN as i64, i32::MAX as i64) as i32
                    };
                    rec[0..4].copy_from_slice(&enc(b.x[i], origin[0]).to_le_bytes());
                    rec[4..8].copy_from_slice(&enc(b.y[i], origin[1]).to_le_bytes());
                    rec[8..12].copy_from_slice(&enc(b.z[i], origin[2]).to_le_bytes());
                    rec[12..14].copy_from_slice(&b.intensity[i].to_le_bytes());
                    rec[14..22].copy_from_slice(&b.time.get(i).copied().unwrap_or(0.0).to_le_bytes());
                    rec[PULSE_AT..RECORD].copy_from_slice(b.pulse.get(i).unwrap_or(&DEFAULT_PULSE));
                    if has_rgb {
                        for (k, v) in b.rgb[i].iter().enumerate() {
                            rec[RECORD + 2 * k..RECORD + 2 * k + 2].copy_from_slice(&v.to_le_bytes());
                        }
                    }
                    match stations[i] {
                        None => {
                            rec[22] = 1;
                            rec[23..31].fill(0);
                            put(far_sink, rec);
                        }
                        Some((s, offset)) => {
                            rec[23..27].copy_from_slice(&(s as f32).to_le_bytes());
                            rec[27..31].copy_from_slice(&(offset as f32).to_le_bytes());
                            for t in &tiles {
                                if s >= t.ext.0 && s < t.ext.1 {
                                    rec[22] = u8::from(s >= t.core.0 && s < t.core.1);
                                    put(t.index, rec);
                                }
                            }
                        }
                    }
                }
                out
            })
            .collect();
        for (sink, bytes) in parts.iter().flatten() {
            sinks[*sink].write(bytes).map_err(|e| Error::io(spill_dir, e))?;
            counts[*sink] += (bytes.len() / record) as u64;
        }
        Ok(())
    })?;
    for s in &mut sinks {
        if let Sink::File(p, w) = s {
            w.flush().map_err(|e| Error::io(&*p, e))?;
        }
    }
    let far = counts[n_sinks - 1];
    Ok(Spill { origin, has_time, has_rgb, crs: info.crs, tiles, sinks, counts, far, total, dir })
}

/// One spilled buffer read back (see [`Spill::load`]); every column has one entry per point.
pub struct TileLoad {
    pub cloud: PointCloud,
    /// Whether the point lies in the tile's core (not only in its overlap).
    pub core: Vec<bool>,
    /// The tiling's `[station, offset]`.
    pub near: Vec<[f32; 2]>,
    /// The survey's pulse fields, for the classified cloud.
    pub pulse: Vec<PulseFields>,
}

impl Spill {
    /// Loads buffer `i` (a tile, or `tiles.len()` for the far points): the cloud (all points
    /// unclassified), which of its points are the tile's core, and every point's `[station,
    /// offset]` as the tiling projected it (from the file's f64 coordinates, stored as f32;
    /// zeros for the far points). That projection is *near* what
    /// [`TrackIndex::project_cloud_point`] gives for the cloud's f32 coordinates (within a
    /// few mm), not equal: a stage may decide with it only where a few mm cannot matter; and the
    /// points' pulse fields.
    pub fn load(&self, i: usize) -> Result<TileLoad> {
        let bytes: std::borrow::Cow<'_, [u8]> = match &self.sinks[i] {
            Sink::Memory(v) => std::borrow::Cow::Borrowed(v),
            // `fs::read` sizes the buffer from the file's length: no regrowth of a tile's bytes.
            Sink::File(p, _) => std::borrow::Cow::Owned(std::fs::read(p).map_err(|e| Error::io(p, e))?),
        };
        let record = RECORD + if self.has_rgb { RGB_BYTES } else { 0 };
        let n = bytes.len() / record;
        let mut cloud = PointCloud::with_origin(self.origin);
        cloud.crs = self.crs.clone();
        let dec = |b: &[u8]| i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64 / SPILL_SCALE;
        cloud.xyz = bytes
            .par_chunks_exact(record)
            .map(|r| [dec(&r[0..4]) as f32, dec(&r[4..8]) as f32, dec(&r[8..12]) as f32])
            .collect();
        cloud.intensity = bytes.par_chunks_exact(record).map(|r| u16::from_le_bytes([r[12], r[13]])).collect();
        if self.has_time {
            cloud.gps_time =
                bytes.par_chunks_exact(record).map(|r| f64::from_le_bytes(r[14..22].try_into().unwrap())).collect();
        }
        if self.has_rgb {
            let channel = |r: &[u8], k: usize| u16::from_le_bytes([r[RECORD + 2 * k], r[RECORD + 2 * k + 1]]);
            cloud.rgb =
                Some(bytes.par_chunks_exact(record).map(|r| [channel(r, 0), channel(r, 1), channel(r, 2)]).collect());
        }
        cloud.classification = vec![crate::model::cloud::class::UNCLASSIFIED; n];
        let core = bytes.par_chunks_exact(record).map(|r| r[22] == 1).collect();
        let f32_at = |r: &[u8], o: usize| f32::from_le_bytes([r[o], r[o + 1], r[o + 2], r[o + 3]]);
        let near = bytes.par_chunks_exact(record).map(|r| [f32_at(r, 23), f32_at(r, 27)]).collect();
        let pulse = bytes.par_chunks_exact(record).map(|r| r[PULSE_AT..RECORD].try_into().unwrap()).collect();
        Ok(TileLoad { cloud, core, near, pulse })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn tiles_cover_the_track() {
        let t = plan(1000.0, 250.0, 25.0);
        assert_eq!(t.len(), 4);
        assert_eq!(t[1].core, (250.0, 500.0));
        assert_eq!(t[1].ext, (225.0, 525.0));
        assert!(t[0].core.0.is_infinite() && t[3].core.1.is_infinite());
        assert_eq!(plan(30.0, 250.0, 25.0).len(), 1);
    }
}
