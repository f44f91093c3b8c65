//! Measurement of the raster on a real run folder: source read, build, save, file size, open and
//! viewport render times, for docs/performance.md. A library function rather than a benchmark
//! harness so the figures come from the same code path the TUI uses, on any run.
use super::{Pyramid, RunSources, Shading, Viewport};
use crate::error::Result;
use std::path::Path;
use std::time::Instant;

/// Render timing at one zoom, over several viewport positions.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderTiming {
    pub metres_per_pixel: f64,
    pub level: usize,
    pub mean_ms: f64,
    pub max_ms: f64,
    /// Mean fraction of output pixels with data.
    pub filled: f64,
}

/// What `bench` measured.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchReport {
    pub hash_s: f64,
    /// Reading the sources and building the pyramid.
    pub build_s: f64,
    pub save_s: f64,
    pub open_s: f64,
    pub file_bytes: u64,
    pub tiles: usize,
    pub bbox_tiles_level0: usize,
    pub tiles_level0: usize,
    pub levels: usize,
    pub width_px: usize,
    pub height_px: usize,
    pub renders: Vec<RenderTiming>,
}

impl std::fmt::Display for BenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "hash {:.3} s, read+build {:.3} s, save {:.3} s, open {:.3} s, file {:.1} MB",
            self.hash_s,
            self.build_s,
            self.save_s,
            self.open_s,
            self.file_bytes as f64 / 1e6
        )?;
        writeln!(
            f,
            "{} levels, {} tiles ({} at level 0 of {} in the bbox)",
            self.levels, self.tiles, self.tiles_level0, self.bbox_tiles_level0
        )?;
        for r in &self.renders {
            writeln!(
                f,
                "render {}×{} at {:>7.3} m/px (level {}): mean {:.3} ms, max {:.3} ms, {:.0} % filled",
                self.width_px,
                self.height_px,
                r.metres_per_pixel,
                r.level,
                r.mean_ms,
                r.max_ms,
                100.0 * r.filled
            )?;
        }
        Ok(())
    }
}

/// Builds the raster of `run_dir` into `cache` (overwriting it), reopens it, and times
/// `width_px` × `height_px` renders at each of `zooms` (metres per pixel) over `positions`
/// viewports centred on stored level-0 tiles.
pub fn bench(
    run_dir: &Path,
    cache: &Path,
    pixel_size: f64,
    width_px: usize,
    height_px: usize,
    zooms: &[f64],
    positions: usize,
) -> Result<BenchReport> {
    let sources = RunSources::find(run_dir)?;
    let t = Instant::now();
    let hash = sources.hash(pixel_size)?;
    let hash_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let built = sources.build(pixel_size, hash)?;
    let build_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    built.save(cache)?;
    let save_s = t.elapsed().as_secs_f64();
    drop(built);
    let t = Instant::now();
    let py = Pyramid::open(cache)?;
    let open_s = t.elapsed().as_secs_f64();
    let file_bytes = py.as_bytes().len() as u64;
    // Viewports centred on stored level-0 tiles, evenly picked: where the operator looks.
    let positions = positions.max(1);
    let level0 = &py.index[py.levels[0].clone()];
    let tile_m = super::format::TILE as f64 * pixel_size;
    let centres: Vec<[f64; 2]> = (0..positions)
        .filter_map(|i| level0.get(i * level0.len() / positions))
        .map(|t| {
            let o = py.header.grid_origin;
            [o[0] + (t.tx as f64 + 0.5) * tile_m, o[1] + (t.ty as f64 + 0.5) * tile_m]
        })
        .collect();
    let mut out = Vec::with_capacity(width_px * height_px);
    let renders = zooms
        .iter()
        .map(|&mpp| {
            let (mut total, mut max, mut filled) = (0.0f64, 0.0f64, 0.0);
            for centre in &centres {
                let view = Viewport { centre: *centre, metres_per_pixel: mpp };
                let t = Instant::now();
                py.render(&view, width_px, height_px, Shading::IntensityMarkings, &mut out);
                let ms = t.elapsed().as_secs_f64() * 1000.0;
                total += ms;
                max = max.max(ms);
                filled += out.iter().filter(|p| p.is_some()).count() as f64 / out.len().max(1) as f64;
            }
            RenderTiming {
                metres_per_pixel: mpp,
                level: py.level_for(mpp),
                mean_ms: total / centres.len().max(1) as f64,
                max_ms: max,
                filled: filled / centres.len().max(1) as f64,
            }
        })
        .collect();
    Ok(BenchReport {
        hash_s,
        build_s,
        save_s,
        open_s,
        file_bytes,
        tiles: py.tile_count(),
        bbox_tiles_level0: py.bbox_tile_count(0),
        tiles_level0: py.tile_count_at(0),
        levels: py.levels(),
        width_px,
        height_px,
        renders,
    })
}
