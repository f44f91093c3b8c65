//! The plan-view raster of a survey as a sparse tile pyramid, for the review TUI.
//!
//! Level 0 rasterises the ground (and marking) points at a base pixel size with, per pixel, mean
//! intensity, mean and max height, point count and the fraction of marking points; each coarser
//! level halves the resolution until one 256 × 256 tile holds the whole survey. Only tiles with
//! points are stored, and inside a tile only occupied pixels (an occupancy bitmap with row prefix
//! counts locates them), so a long diagonal corridor costs what its points cost, not its bounding
//! box. The pyramid is computed once and cached beside the project (`open_or_build`); a viewport
//! query (`Pyramid::render`) is nearest-neighbour sampling of one level, well under a millisecond
//! for a terminal frame, with no allocation when the output buffer is reused.
//!
//! The pyramid in memory is the file's bytes (see `format`), so `save` writes exactly what was
//! rendered and `open` only validates and indexes.
mod bench;
mod build;
mod format;
mod shade;

use crate::error::{Error, Result};
use crate::model::PointCloud;
use format::{Header, IndexEntry, TILE};
use std::ops::Range;
use std::path::{Path, PathBuf};

pub use bench::{BenchReport, RenderTiming, bench};
pub use shade::Shading;

/// File name of the cache beside a run folder.
pub const CACHE_NAME: &str = "project.raster";
/// Default level-0 pixel size: 5 cm, the width scale of a thin painted line.
pub const DEFAULT_PIXEL_SIZE: f64 = 0.05;
/// Coarser levels `render` looks up for an empty pixel: 2 fills gaps up to 4 pixels wide.
pub const DEFAULT_FILL_LEVELS: usize = 2;
/// Upper bound of the fill depth (the per-depth tile cache is an array of this size + 1).
pub const MAX_FILL_LEVELS: usize = 4;

/// How `Pyramid::build` rasterises.
#[derive(Debug, Clone, PartialEq)]
pub struct BuildOptions {
    /// Level-0 pixel size, metres.
    pub pixel_size: f64,
    /// Indices of the sources whose points are all marking points (e.g. the run's `markings.pcd`).
    /// Points of other sources are markings when their class is a marking class (≥ 64).
    pub marking_sources: Vec<usize>,
    /// The marking sources' points are copies of points of the other sources (as `markings.pcd` is
    /// a subset of `ground.pcd`): they then only flag their pixels as marking and do not count twice
    /// in the intensity, height and count — except in pixels where they are the only points.
    pub markings_duplicate_ground: bool,
    /// Hash of the inputs recorded in the header to detect a stale cache; `None` hashes the clouds.
    pub source_hash: Option<[u8; 32]>,
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions {
            pixel_size: DEFAULT_PIXEL_SIZE,
            marking_sources: Vec::new(),
            markings_duplicate_ground: true,
            source_hash: None,
        }
    }
}

/// What the TUI shows: the map centre (absolute projected x, y) and the zoom. North up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Viewport {
    pub centre: [f64; 2],
    pub metres_per_pixel: f64,
}

/// One raster pixel, decoded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pixel {
    /// Mean intensity of the pixel's points.
    pub intensity: u16,
    /// Mean and maximum height, absolute (quantised per tile: ≥ 1 mm steps).
    pub z_mean: f64,
    pub z_max: f64,
    pub count: u32,
    /// Fraction of the pixel's points that are marking points, 0..=1 (in 1/255 steps).
    pub marking: f32,
}

/// A plan-view tile pyramid (built, or opened from its cache file).
pub struct Pyramid {
    bytes: Vec<u8>,
    header: Header,
    index: Vec<IndexEntry>,
    payload_start: usize,
    /// Range of `index` holding each level's tiles (sorted by (ty, tx) within it).
    levels: Vec<Range<usize>>,
    colours: shade::Tables,
}

impl std::fmt::Debug for Pyramid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pyramid").field("header", &self.header).field("tiles", &self.index.len()).finish()
    }
}

/// A located tile: its bytes and height quantisation.
#[derive(Clone, Copy)]
struct TileRef<'a> {
    bytes: &'a [u8],
    occupied: usize,
    z_base: i32,
    z_step: u32,
}

impl<'a> TileRef<'a> {
    /// Position of pixel `local` in the planes, or `None` when it holds no points.
    #[inline]
    fn slot(&self, local: usize) -> Option<usize> {
        let word = |w: usize| {
            let o = w * 8;
            u64::from_le_bytes(self.bytes[o..o + 8].try_into().unwrap_or([0; 8]))
        };
        let bits = word(local / 64);
        let bit = local % 64;
        if bits >> bit & 1 == 0 {
            return None;
        }
        let row = local / TILE;
        let o = format::BITMAP_LEN + 2 * row;
        let mut k = u16::from_le_bytes([self.bytes[o], self.bytes[o + 1]]) as usize;
        for w in row * (TILE / 64)..local / 64 {
            k += word(w).count_ones() as usize;
        }
        k += (bits & ((1u64 << bit) - 1)).count_ones() as usize;
        // A corrupt bitmap could point past the planes: no data rather than a panic.
        (k < self.occupied).then_some(k)
    }
    #[inline]
    fn u16_plane(&self, plane: usize, k: usize) -> u16 {
        let o = format::BITMAP_LEN + format::ROW_STARTS_LEN + plane * 2 * self.occupied + 2 * k;
        u16::from_le_bytes([self.bytes[o], self.bytes[o + 1]])
    }
    #[inline]
    fn intensity(&self, k: usize) -> u16 {
        self.u16_plane(0, k)
    }
    /// Mean height in millimetres relative to `z_ref`.
    #[inline]
    fn z_mean_mm(&self, k: usize) -> i64 {
        self.z_base as i64 + self.u16_plane(1, k) as i64 * self.z_step as i64
    }
    #[inline]
    fn z_max_mm(&self, k: usize) -> i64 {
        self.z_base as i64 + self.u16_plane(2, k) as i64 * self.z_step as i64
    }
    #[inline]
    fn count(&self, k: usize) -> u32 {
        let o = format::BITMAP_LEN + format::ROW_STARTS_LEN + 6 * self.occupied + 4 * k;
        u32::from_le_bytes([self.bytes[o], self.bytes[o + 1], self.bytes[o + 2], self.bytes[o + 3]])
    }
    #[inline]
    fn marking(&self, k: usize) -> u8 {
        self.bytes[format::BITMAP_LEN + format::ROW_STARTS_LEN + 10 * self.occupied + k]
    }
}

impl Pyramid {
    /// Rasterises `sources` (e.g. the run's ground and marking clouds) into a pyramid.
    pub fn build(sources: &[&PointCloud], opts: &BuildOptions) -> Result<Pyramid> {
        build::build(sources, opts)
    }

    /// Opens a cache file, validating header, index and payload checksums.
    pub fn open(path: &Path) -> Result<Pyramid> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::from_bytes(path, bytes)
    }

    /// Validates `bytes` as a raster file; `path` only names it in errors.
    pub fn from_bytes(path: &Path, bytes: Vec<u8>) -> Result<Pyramid> {
        let (header, index, payload_start) = format::parse_head(path, &bytes)?;
        let mut h = blake3::Hasher::new();
        if bytes.len() - payload_start > 1 << 20 {
            h.update_rayon(&bytes[payload_start..]);
        } else {
            h.update(&bytes[payload_start..]);
        }
        if h.finalize().as_bytes() != &header.payload_hash {
            return Err(Error::input(path, "payload", "tile data checksum mismatch (corrupt file)"));
        }
        Self::from_parts(bytes, header, index, payload_start)
    }

    fn from_parts(bytes: Vec<u8>, header: Header, index: Vec<IndexEntry>, payload_start: usize) -> Result<Pyramid> {
        let mut levels = vec![0..0; header.levels as usize];
        let mut start = 0;
        for (level, range) in levels.iter_mut().enumerate() {
            let end = start + index[start..].iter().take_while(|e| e.level as usize == level).count();
            *range = start..end;
            start = end;
        }
        let colours = shade::Tables::new(header.intensity_range, header.height_range, header.z_ref);
        Ok(Pyramid { bytes, header, index, payload_start, levels, colours })
    }

    /// Writes the pyramid to `path` atomically (temporary file, then rename).
    pub fn save(&self, path: &Path) -> Result<()> {
        crate::util::write_atomic(path, &self.bytes)
    }

    /// The file content `save` writes.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// Bounds of the rasterised points: `[minx, miny, maxx, maxy]`, absolute.
    pub fn extent(&self) -> [f64; 4] {
        self.header.extent
    }
    /// Level-0 pixel size, metres.
    pub fn base_pixel_size(&self) -> f64 {
        self.header.pixel_size
    }
    pub fn levels(&self) -> usize {
        self.header.levels as usize
    }
    /// Pixel size of `level`, metres.
    pub fn pixel_size(&self, level: usize) -> f64 {
        self.header.pixel_size * (1u64 << level.min(63)) as f64
    }
    /// Stored (non-empty) tiles over all levels.
    pub fn tile_count(&self) -> usize {
        self.index.len()
    }
    /// Stored tiles of one level.
    pub fn tile_count_at(&self, level: usize) -> usize {
        self.levels.get(level).map_or(0, |r| r.len())
    }
    /// Tiles a dense grid of the bounding box would need at `level`.
    pub fn bbox_tile_count(&self, level: usize) -> usize {
        let across = |n: u32| (((n as u64 - 1) >> level.min(63)) / TILE as u64 + 1) as usize;
        across(self.header.size[0]) * across(self.header.size[1])
    }
    /// 2nd/98th percentiles of point intensity that the grey stretch maps to black/white.
    pub fn intensity_range(&self) -> [f64; 2] {
        self.header.intensity_range
    }
    /// 2nd/98th percentiles of pixel height (absolute) that the colour ramp spans.
    pub fn height_range(&self) -> [f64; 2] {
        self.header.height_range
    }
    /// Hash of the inputs the pyramid was built from.
    pub fn source_hash(&self) -> [u8; 32] {
        self.header.source_hash
    }

    /// The level `render` samples for a zoom: the coarsest whose pixels are no larger than
    /// `metres_per_pixel` (level 0 when zoomed in beyond it).
    pub fn level_for(&self, metres_per_pixel: f64) -> usize {
        let mut level = 0;
        // The tolerance keeps an exact power-of-two zoom on its own level despite rounding.
        while level + 1 < self.levels() && self.pixel_size(level + 1) <= metres_per_pixel * (1.0 + 1e-9) {
            level += 1;
        }
        level
    }

    fn tile(&self, level: usize, tx: u64, ty: u64) -> Option<TileRef<'_>> {
        let range = self.levels.get(level)?.clone();
        let tiles = &self.index[range.clone()];
        let i = tiles.binary_search_by(|e| (e.ty as u64, e.tx as u64).cmp(&(ty, tx))).ok()?;
        let e = &tiles[i];
        let start = self.payload_start + e.offset as usize;
        let bytes = self.bytes.get(start..start + format::tile_len(e.occupied as usize))?;
        Some(TileRef { bytes, occupied: e.occupied as usize, z_base: e.z_base, z_step: e.z_step })
    }

    /// Pixel indices of `level` holding the absolute point (x, y), if inside the grid.
    fn grid_cell(&self, level: usize, x: f64, y: f64) -> Option<(u64, u64)> {
        let ps = self.pixel_size(level);
        let fx = (x - self.header.grid_origin[0]) / ps;
        let fy = (y - self.header.grid_origin[1]) / ps;
        let nx = ((self.header.size[0] as u64 - 1) >> level) + 1;
        let ny = ((self.header.size[1] as u64 - 1) >> level) + 1;
        (fx >= 0.0 && fy >= 0.0 && fx < nx as f64 && fy < ny as f64).then(|| (fx as u64, fy as u64))
    }

    /// The pixel of `level` under the absolute point (x, y) (e.g. for a cursor read-out).
    pub fn pixel_at(&self, level: usize, x: f64, y: f64) -> Option<Pixel> {
        let (ix, iy) = self.grid_cell(level, x, y)?;
        let t = self.tile(level, ix / TILE as u64, iy / TILE as u64)?;
        let k = t.slot((iy % TILE as u64) as usize * TILE + (ix % TILE as u64) as usize)?;
        let z = |mm: i64| self.header.z_ref + mm as f64 / 1000.0;
        Some(Pixel {
            intensity: t.intensity(k),
            z_mean: z(t.z_mean_mm(k)),
            z_max: z(t.z_max_mm(k)),
            count: t.count(k),
            marking: t.marking(k) as f32 / 255.0,
        })
    }

    /// Renders a `width_px` × `height_px` view, row-major with row 0 the north edge, into `out`
    /// (resized; no allocation when it already has the capacity). Pixels without points are `None`.
    /// Holes between scan lines take the value of the enclosing coarser pixel, up to
    /// `DEFAULT_FILL_LEVELS` levels up (see `render_with`).
    pub fn render(
        &self,
        view: &Viewport,
        width_px: usize,
        height_px: usize,
        shading: Shading,
        out: &mut Vec<Option<[u8; 3]>>,
    ) {
        self.render_with(view, width_px, height_px, shading, DEFAULT_FILL_LEVELS, out)
    }

    /// `render` with an explicit hole fill: an empty pixel of the sampled level takes the value of
    /// its parent, then grandparent, … up to `fill_levels` levels coarser (0 = exact no data).
    /// Survey points are often sparser than 5 cm pixels (≈ 80 points/m² after voxelling fill one
    /// pixel in five), so without the fill a close zoom shows speckle instead of asphalt; areas with
    /// no points within 2^fill_levels pixels stay no data.
    pub fn render_with(
        &self,
        view: &Viewport,
        width_px: usize,
        height_px: usize,
        shading: Shading,
        fill_levels: usize,
        out: &mut Vec<Option<[u8; 3]>>,
    ) {
        out.clear();
        out.resize(width_px * height_px, None);
        let mpp = view.metres_per_pixel;
        if !(mpp.is_finite() && mpp > 0.0 && view.centre.iter().all(|v| v.is_finite())) {
            return;
        }
        let level = self.level_for(mpp);
        let depth = fill_levels.min(MAX_FILL_LEVELS).min(self.levels() - 1 - level);
        let ps = self.pixel_size(level);
        let nx = ((self.header.size[0] as u64 - 1) >> level) + 1;
        let ny = ((self.header.size[1] as u64 - 1) >> level) + 1;
        // Level-pixel coordinates of the centre of output pixel (0, 0) and the step per output pixel.
        let step = mpp / ps;
        let fx0 = (view.centre[0] - self.header.grid_origin[0]) / ps - (width_px as f64 * 0.5 - 0.5) * step;
        let fy0 = (view.centre[1] - self.header.grid_origin[1]) / ps + (height_px as f64 * 0.5 - 0.5) * step;
        // Output columns inside the grid: fx0 + c·step in [0, nx).
        let first_col = if fx0 >= 0.0 { 0 } else { ((-fx0) / step).ceil() as usize };
        let last_col = (((nx as f64 - fx0) / step).ceil().max(0.0) as usize).min(width_px);
        // The last tile looked up per fill depth: consecutive pixels almost always share it.
        let mut cache: [(u64, u64, Option<TileRef<'_>>); MAX_FILL_LEVELS + 1] =
            [(u64::MAX, u64::MAX, None); MAX_FILL_LEVELS + 1];
        for (r, row_out) in out.chunks_exact_mut(width_px.max(1)).enumerate().take(height_px) {
            let fy = fy0 - r as f64 * step;
            if !(fy >= 0.0 && fy < ny as f64) {
                continue;
            }
            let iy0 = fy as u64;
            for (c, px) in row_out.iter_mut().enumerate().take(last_col).skip(first_col) {
                let fx = fx0 + c as f64 * step;
                if !(fx >= 0.0 && fx < nx as f64) {
                    continue;
                }
                let ix0 = fx as u64;
                for (d, slot) in cache.iter_mut().enumerate().take(depth + 1) {
                    let (ix, iy) = (ix0 >> d, iy0 >> d);
                    let (tx, ty) = (ix / TILE as u64, iy / TILE as u64);
                    if slot.0 != tx || slot.1 != ty {
                        *slot = (tx, ty, self.tile(level + d, tx, ty));
                    }
                    let Some(t) = slot.2 else { continue };
                    let local = (iy % TILE as u64) as usize * TILE + (ix % TILE as u64) as usize;
                    let Some(k) = t.slot(local) else { continue };
                    *px = Some(match shading {
                        Shading::Intensity => self.colours.grey(t.intensity(k)),
                        Shading::Height => self.colours.height(t.z_mean_mm(k)),
                        Shading::IntensityMarkings => self.colours.marked(t.intensity(k), t.marking(k)),
                    });
                    break;
                }
            }
        }
    }
}

/// Where a project's raster cache and its sources live.
#[derive(Debug, Clone, PartialEq)]
pub struct Location {
    pub cache: PathBuf,
    /// The run folder holding `ground.pcd` / `markings.pcd` / `cloud.laz`, if one was found.
    pub run_dir: Option<PathBuf>,
}

const RUN_SOURCES: [&str; 4] = ["ground.pcd", "cloud.laz", "cloud.las", "markings.pcd"];

impl Location {
    /// A run folder: the cache is `project.raster` inside it. A project file (e.g. `x.gpkg`): the
    /// cache is beside it with the extension `.raster`, and the run is its folder or a `run/`
    /// folder beside it, whichever holds a source.
    pub fn of(project_or_run: &Path) -> Location {
        if project_or_run.is_dir() {
            return Location { cache: project_or_run.join(CACHE_NAME), run_dir: Some(project_or_run.to_path_buf()) };
        }
        let parent = project_or_run.parent().map(Path::to_path_buf).unwrap_or_default();
        let parent = if parent.as_os_str().is_empty() { PathBuf::from(".") } else { parent };
        let run_dir = [parent.clone(), parent.join("run")]
            .into_iter()
            .find(|d| RUN_SOURCES[..3].iter().any(|name| d.join(name).is_file()));
        Location { cache: project_or_run.with_extension("raster"), run_dir }
    }
}

/// The source files of a run folder that a raster is built from.
#[derive(Debug, Clone, PartialEq)]
pub enum RunSources {
    /// Ground points with intensity, and the marking points when present.
    Pcd { ground: PathBuf, markings: Option<PathBuf> },
    /// The classified cloud (when the PCD outputs were not written).
    Cloud(PathBuf),
}

impl RunSources {
    /// Finds the sources in `run_dir`, or a clear error naming what is missing.
    pub fn find(run_dir: &Path) -> Result<RunSources> {
        let ground = run_dir.join("ground.pcd");
        if ground.is_file() {
            let markings = Some(run_dir.join("markings.pcd")).filter(|p| p.is_file());
            return Ok(RunSources::Pcd { ground, markings });
        }
        for name in ["cloud.laz", "cloud.las"] {
            let p = run_dir.join(name);
            if p.is_file() {
                return Ok(RunSources::Cloud(p));
            }
        }
        Err(Error::input(
            run_dir,
            "raster sources",
            "no ground.pcd or cloud.laz to build the plan-view raster from (run with PCD or classified-cloud outputs)",
        ))
    }

    fn files(&self) -> Vec<&Path> {
        match self {
            RunSources::Pcd { ground, markings } => {
                std::iter::once(ground.as_path()).chain(markings.as_deref()).collect()
            }
            RunSources::Cloud(p) => vec![p.as_path()],
        }
    }

    /// Hash of the source files' names and content and of the pixel size: a cache whose header
    /// holds another value is stale.
    pub fn hash(&self, pixel_size: f64) -> Result<[u8; 32]> {
        let mut h = blake3::Hasher::new();
        h.update(b"roadcode raster v1");
        h.update(&pixel_size.to_le_bytes());
        for f in self.files() {
            let name = f.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            h.update(name.as_bytes());
            h.update(crate::util::hash_file(f)?.as_bytes());
        }
        Ok(*h.finalize().as_bytes())
    }

    /// Reads the sources and builds their pyramid (recording `hash`).
    pub fn build(&self, pixel_size: f64, hash: [u8; 32]) -> Result<Pyramid> {
        match self {
            RunSources::Pcd { ground, markings } => {
                let g = crate::io::pcd::read(ground)?;
                let m = markings.as_deref().map(crate::io::pcd::read).transpose()?;
                let mut sources = vec![&g];
                sources.extend(m.as_ref());
                let opts = BuildOptions {
                    pixel_size,
                    marking_sources: if m.is_some() { vec![1] } else { Vec::new() },
                    markings_duplicate_ground: true,
                    source_hash: Some(hash),
                };
                Pyramid::build(&sources, &opts)
            }
            RunSources::Cloud(path) => {
                let mut cloud = crate::io::las::read(path)?;
                // The plan view shows the road: ground, road surface and paint, not trees and cars
                // above them — unless the cloud is unclassified.
                let surface = |c: &u8| {
                    use crate::model::cloud::class;
                    *c == class::GROUND || *c == class::ROAD_SURFACE || *c >= class::MARKING_BASE
                };
                if cloud.classification.iter().any(surface) {
                    let keep: Vec<bool> = cloud.classification.iter().map(surface).collect();
                    cloud = cloud.filtered(&keep);
                }
                let opts = BuildOptions { pixel_size, source_hash: Some(hash), ..Default::default() };
                Pyramid::build(&[&cloud], &opts)
            }
        }
    }
}

/// Opens the raster cache of a project file or run folder (see `Location::of`) when it is valid and
/// matches the current sources and pixel size; otherwise builds it from the run's `ground.pcd` +
/// `markings.pcd` (or `cloud.laz`) and saves it. Only `opts.pixel_size` is used: the source roles
/// follow from the file names. Errors when no source exists (the TUI then shows no raster).
pub fn open_or_build(project_or_run: &Path, opts: &BuildOptions) -> Result<Pyramid> {
    let loc = Location::of(project_or_run);
    let Some(run_dir) = loc.run_dir else {
        return Err(Error::input(
            project_or_run,
            "raster sources",
            "no run folder with ground.pcd or cloud.laz beside the project to build the plan-view raster from",
        ));
    };
    open_or_build_at(&loc.cache, &run_dir, opts.pixel_size)
}

/// `open_or_build` with explicit cache file and run folder.
pub fn open_or_build_at(cache: &Path, run_dir: &Path, pixel_size: f64) -> Result<Pyramid> {
    let sources = RunSources::find(run_dir)?;
    let hash = sources.hash(pixel_size)?;
    if cache.is_file()
        && let Ok(p) = Pyramid::open(cache)
        && p.source_hash() == hash
        && p.base_pixel_size() == pixel_size
    {
        return Ok(p);
    }
    // Missing, corrupt, foreign or stale: rebuild (the atomic save replaces the old file).
    let p = sources.build(pixel_size, hash)?;
    p.save(cache)?;
    Ok(p)
}

#[cfg(test)]
mod tests;
