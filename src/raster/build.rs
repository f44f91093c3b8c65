//! Rasterising clouds into the tile pyramid. Points become 16-byte records keyed by level-0
//! pixel (tile major, row-major inside the tile) and are sorted in parallel, so each tile is a
//! contiguous run and each pixel a contiguous group: memory follows the points, never the bounding
//! box, which for a diagonal 10 km corridor would be mostly empty. Coarser levels are reduced from
//! the finer level's tiles (count-weighted), four children per parent.
//!
//! All sums are integers (intensity, millimetre heights), so the result does not depend on the
//! order the parallel sort leaves equal keys in: same input, byte-identical file.
use super::format::{self, Header, IndexEntry, TILE, TILE_PIXELS};
use super::{BuildOptions, Pyramid};
use crate::error::{Error, Result};
use crate::model::PointCloud;
use crate::model::cloud::class;
use rayon::prelude::*;
use std::collections::BTreeMap;

/// Bits of the tile coordinates in a pixel key: 2²⁴ tiles a side (214 000 km at 5 cm).
const TILE_BITS: u32 = 24;
const MAX_TILES: u64 = 1 << TILE_BITS;

/// One point, reduced to what the raster keeps.
#[derive(Clone, Copy)]
struct Record {
    /// `ty << 40 | tx << 16 | local pixel index`.
    key: u64,
    /// Millimetres relative to `z_ref`.
    z: i32,
    intensity: u16,
    flags: u8,
}
const MARKING: u8 = 1;
/// The point only flags its pixel as marking: it duplicates a point of another source.
const OVERLAY: u8 = 2;

/// Accumulated statistics of one pixel.
#[derive(Clone, Copy, Default)]
struct Stats {
    count: u64,
    intensity_sum: u64,
    z_sum: i64,
    z_max: i32,
    /// Marking weight: marking points at level 0, Σ fraction·count (in 1/255) above.
    marking: u64,
}

/// One encoded tile in the making.
struct Tile {
    level: u32,
    tx: u32,
    ty: u32,
    occupied: u32,
    z_base: i32,
    z_step: u32,
    bytes: Vec<u8>,
}

pub fn build(sources: &[&PointCloud], opts: &BuildOptions) -> Result<Pyramid> {
    let ps = opts.pixel_size;
    if !(ps.is_finite() && ps > 0.0) {
        return Err(Error::option("raster", "pixel_size", format!("must be a positive number of metres, got {ps}")));
    }
    if let Some(i) = opts.marking_sources.iter().find(|i| **i >= sources.len()) {
        return Err(Error::option(
            "raster",
            "marking_sources",
            format!("source {i} does not exist ({} given)", sources.len()),
        ));
    }
    // Extent of the finite points, absolute.
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for s in sources {
        let (l, h) = s
            .xyz
            .par_iter()
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .fold(
                || ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]),
                |(mut l, mut h), p| {
                    for k in 0..3 {
                        l[k] = l[k].min(p[k]);
                        h[k] = h[k].max(p[k]);
                    }
                    (l, h)
                },
            )
            .reduce(
                || ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]),
                |a, b| ([0, 1, 2].map(|k| a.0[k].min(b.0[k])), [0, 1, 2].map(|k| a.1[k].max(b.1[k]))),
            );
        for k in 0..3 {
            if l[k] <= h[k] {
                lo[k] = lo[k].min(s.origin[k] + l[k] as f64);
                hi[k] = hi[k].max(s.origin[k] + h[k] as f64);
            }
        }
    }
    if !(lo[0] <= hi[0]) {
        return Err(Error::usage("raster: the sources hold no points to rasterise"));
    }
    let grid = [(lo[0] / ps).floor() * ps, (lo[1] / ps).floor() * ps];
    let size = [((hi[0] - grid[0]) / ps).floor() as u64 + 1, ((hi[1] - grid[1]) / ps).floor() as u64 + 1];
    let tiles_across = [size[0].div_ceil(TILE as u64), size[1].div_ceil(TILE as u64)];
    if tiles_across[0] >= MAX_TILES
        || tiles_across[1] >= MAX_TILES
        || size[0] > u32::MAX as u64
        || size[1] > u32::MAX as u64
    {
        return Err(Error::option(
            "raster",
            "pixel_size",
            format!("{ps} m over a {:.0} × {:.0} m extent is too many pixels", hi[0] - lo[0], hi[1] - lo[1]),
        ));
    }
    let z_ref = ((lo[2] + hi[2]) * 0.5).round();
    if (hi[2] - z_ref).abs() * 1000.0 > i32::MAX as f64 / 2.0 || (lo[2] - z_ref).abs() * 1000.0 > i32::MAX as f64 / 2.0
    {
        return Err(Error::usage(format!("raster: height range {:.0}..{:.0} m is too large", lo[2], hi[2])));
    }

    // Records of every source, sorted by pixel key.
    let total: usize = sources.iter().map(|s| s.len()).sum();
    let mut records: Vec<Record> = Vec::with_capacity(total);
    for (si, s) in sources.iter().enumerate() {
        let from_marking_source = opts.marking_sources.contains(&si);
        let base_flags =
            if from_marking_source { MARKING | if opts.markings_duplicate_ground { OVERLAY } else { 0 } } else { 0 };
        // Offsets of the source origin in the grid frame, in f64 so far-away origins stay exact.
        let off = [s.origin[0] - grid[0], s.origin[1] - grid[1], (s.origin[2] - z_ref) * 1000.0];
        let has_class = s.classification.len() == s.len();
        let has_intensity = s.intensity.len() == s.len();
        let chunk: Vec<Record> = s
            .xyz
            .par_iter()
            .enumerate()
            .filter(|(_, p)| p.iter().all(|v| v.is_finite()))
            .map(|(i, p)| {
                let ix = ((off[0] + p[0] as f64) / ps).floor().clamp(0.0, (size[0] - 1) as f64) as u64;
                let iy = ((off[1] + p[1] as f64) / ps).floor().clamp(0.0, (size[1] - 1) as f64) as u64;
                let local = (iy % TILE as u64) * TILE as u64 + ix % TILE as u64;
                let key = (iy / TILE as u64) << (TILE_BITS + 16) | (ix / TILE as u64) << 16 | local;
                let marking_class = has_class && s.classification[i] >= class::MARKING_BASE;
                Record {
                    key,
                    z: (off[2] + p[2] as f64 * 1000.0).round() as i32,
                    intensity: if has_intensity { s.intensity[i] } else { 0 },
                    flags: base_flags | if marking_class { MARKING } else { 0 },
                }
            })
            .collect();
        records.extend_from_slice(&chunk);
    }
    records.par_sort_unstable_by_key(|r| r.key);

    let intensity_range = intensity_percentiles(&records);

    // Level 0: one tile per run of equal tile keys.
    let mut runs: Vec<(usize, usize)> = Vec::new();
    let mut start = 0;
    for i in 1..=records.len() {
        if i == records.len() || records[i].key >> 16 != records[start].key >> 16 {
            runs.push((start, i));
            start = i;
        }
    }
    let mut levels: Vec<Vec<Tile>> = vec![
        runs.par_iter()
            .map(|&(a, b)| {
                let run = &records[a..b];
                let key = run[0].key >> 16;
                let (tx, ty) = ((key & (MAX_TILES - 1)) as u32, (key >> TILE_BITS) as u32);
                let mut pixels: Vec<(u16, Stats)> = Vec::new();
                let mut i = 0;
                while i < run.len() {
                    let local = run[i].key & 0xffff;
                    let mut j = i;
                    while j < run.len() && run[j].key & 0xffff == local {
                        j += 1;
                    }
                    pixels.push((local as u16, pixel_stats(&run[i..j])));
                    i = j;
                }
                encode(0, tx, ty, &pixels)
            })
            .collect(),
    ];
    drop(records);
    // Height percentiles over level-0 pixels: area-weighted, so dense scan lines near the
    // scanner do not dominate the colour ramp.
    let height_range = height_percentiles(&levels[0], z_ref);

    // Coarser levels until one tile holds the whole extent, and at least as many as the render's
    // hole fill may look up (they are tiny once the extent fits in a tile).
    let mut level = 0u32;
    while (level as usize) < super::MAX_FILL_LEVELS
        || (size[0] - 1) >> level >= TILE as u64
        || (size[1] - 1) >> level >= TILE as u64
    {
        level += 1;
        let finer = levels.last().map(|l| l.as_slice()).unwrap_or_default();
        let mut parents: BTreeMap<(u32, u32), Vec<&Tile>> = BTreeMap::new();
        for t in finer {
            parents.entry((t.ty / 2, t.tx / 2)).or_default().push(t);
        }
        let parents: Vec<_> = parents.into_iter().collect();
        let next: Vec<Tile> = parents
            .par_iter()
            .map_init(
                || vec![Stats::default(); TILE_PIXELS],
                |acc, ((ty, tx), children)| {
                    acc.fill(Stats::default());
                    for c in children {
                        reduce_into(c, acc);
                    }
                    let pixels: Vec<(u16, Stats)> =
                        acc.iter().enumerate().filter(|(_, s)| s.count > 0).map(|(i, s)| (i as u16, *s)).collect();
                    encode(level, *tx, *ty, &pixels)
                },
            )
            .collect();
        levels.push(next);
    }

    // Index and payload, in (level, ty, tx) order.
    let tiles: Vec<Tile> = levels
        .into_iter()
        .flat_map(|mut l| {
            l.sort_by_key(|t| (t.ty, t.tx));
            l
        })
        .collect();
    let mut index = Vec::with_capacity(tiles.len());
    let mut offset = 0u64;
    for t in &tiles {
        index.push(IndexEntry {
            level: t.level,
            tx: t.tx,
            ty: t.ty,
            occupied: t.occupied,
            offset,
            z_base: t.z_base,
            z_step: t.z_step,
        });
        offset += t.bytes.len() as u64;
    }
    let mut payload_hasher = blake3::Hasher::new();
    for t in &tiles {
        payload_hasher.update(&t.bytes);
    }
    let header = Header {
        grid_origin: grid,
        z_ref,
        pixel_size: ps,
        size: [size[0] as u32, size[1] as u32],
        levels: level + 1,
        extent: [lo[0], lo[1], hi[0], hi[1]],
        intensity_range,
        height_range,
        source_hash: opts.source_hash.unwrap_or_else(|| content_hash(sources, opts)),
        payload_hash: *payload_hasher.finalize().as_bytes(),
    };
    let head_len = format::HEADER_LEN + tiles.len() * format::INDEX_ENTRY_LEN + format::CHECK_LEN;
    let mut bytes = Vec::with_capacity(head_len + offset as usize);
    format::write_head(&header, &index, &mut bytes);
    // Each tile is freed as it is copied, so the peak holds the payload about once, not twice.
    for t in tiles {
        bytes.extend_from_slice(&t.bytes);
    }
    Pyramid::from_parts(bytes, header, index, head_len)
}

/// Statistics of one pixel's records. Overlay points count only as marking evidence, unless the
/// pixel has nothing else (then they are its only measurement).
fn pixel_stats(group: &[Record]) -> Stats {
    let own = group.iter().any(|r| r.flags & OVERLAY == 0);
    let mut s = Stats { z_max: i32::MIN, ..Default::default() };
    for r in group {
        if r.flags & MARKING != 0 {
            s.marking += 1;
        }
        if own && r.flags & OVERLAY != 0 {
            continue;
        }
        s.count += 1;
        s.intensity_sum += r.intensity as u64;
        s.z_sum += r.z as i64;
        s.z_max = s.z_max.max(r.z);
    }
    s.marking = s.marking.min(s.count) * 255;
    s
}

/// Mean of a sum over a count, rounded half away from zero, in integers.
fn mean(sum: i64, count: u64) -> i64 {
    let c = count as i64;
    if sum >= 0 { (2 * sum + c) / (2 * c) } else { -((-2 * sum + c) / (2 * c)) }
}

/// Encodes occupied pixels (local index ascending) as a tile blob.
fn encode(level: u32, tx: u32, ty: u32, pixels: &[(u16, Stats)]) -> Tile {
    let n = pixels.len();
    let means: Vec<i64> = pixels.iter().map(|(_, s)| mean(s.z_sum, s.count)).collect();
    let z_min = means.iter().copied().chain(pixels.iter().map(|(_, s)| s.z_max as i64)).min().unwrap_or(0);
    let z_top = means.iter().copied().chain(pixels.iter().map(|(_, s)| s.z_max as i64)).max().unwrap_or(0);
    let z_step = ((z_top - z_min) as u64).div_ceil(u16::MAX as u64).max(1);
    let q = |z: i64| (((z - z_min) as u64 + z_step / 2) / z_step).min(u16::MAX as u64) as u16;

    let mut bytes = vec![0u8; format::tile_len(n)];
    let (bitmap, rest) = bytes.split_at_mut(format::BITMAP_LEN);
    let (rows, planes) = rest.split_at_mut(format::ROW_STARTS_LEN);
    let (p_int, planes) = planes.split_at_mut(2 * n);
    let (p_zmean, planes) = planes.split_at_mut(2 * n);
    let (p_zmax, planes) = planes.split_at_mut(2 * n);
    let (p_count, p_mark) = planes.split_at_mut(4 * n);
    let mut row_start = vec![u16::MAX; TILE];
    for (k, ((local, s), zm)) in pixels.iter().zip(&means).enumerate() {
        let local = *local as usize;
        bitmap[local / 8] |= 1 << (local % 8);
        let row = local / TILE;
        if row_start[row] == u16::MAX {
            row_start[row] = k as u16;
        }
        let intensity = mean(s.intensity_sum as i64, s.count).clamp(0, u16::MAX as i64) as u16;
        p_int[2 * k..2 * k + 2].copy_from_slice(&intensity.to_le_bytes());
        p_zmean[2 * k..2 * k + 2].copy_from_slice(&q(*zm).to_le_bytes());
        p_zmax[2 * k..2 * k + 2].copy_from_slice(&q(s.z_max as i64).to_le_bytes());
        let count = s.count.min(u32::MAX as u64) as u32;
        p_count[4 * k..4 * k + 4].copy_from_slice(&count.to_le_bytes());
        p_mark[k] = mean(s.marking as i64, s.count).clamp(0, 255) as u8;
    }
    // Rows without pixels start where the next occupied row does (prefix counts).
    let mut next = n as u16;
    for r in (0..TILE).rev() {
        if row_start[r] == u16::MAX {
            row_start[r] = next;
        }
        next = row_start[r];
    }
    for (r, v) in row_start.iter().enumerate() {
        rows[2 * r..2 * r + 2].copy_from_slice(&v.to_le_bytes());
    }
    Tile { level, tx, ty, occupied: n as u32, z_base: z_min as i32, z_step: z_step.min(u32::MAX as u64) as u32, bytes }
}

/// Adds a child tile's pixels, 2 × 2 at a time, into its parent's quadrant of `acc`.
fn reduce_into(child: &Tile, acc: &mut [Stats]) {
    let n = child.occupied as usize;
    let b = &child.bytes;
    let planes = format::BITMAP_LEN + format::ROW_STARTS_LEN;
    // Each u16 plane is 2n bytes long.
    let u16_at = |plane: usize, k: usize| {
        let o = planes + plane * 2 * n + 2 * k;
        u16::from_le_bytes([b[o], b[o + 1]])
    };
    let count_at = |k: usize| {
        let o = planes + 6 * n + 4 * k;
        u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
    };
    let (qx, qy) = ((child.tx % 2) as usize * TILE / 2, (child.ty % 2) as usize * TILE / 2);
    let mut k = 0;
    for local in 0..TILE_PIXELS {
        if b[local / 8] & (1 << (local % 8)) == 0 {
            continue;
        }
        let (row, col) = (local / TILE, local % TILE);
        let parent = (qy + row / 2) * TILE + qx + col / 2;
        let count = count_at(k) as u64;
        let z = |q: u16| child.z_base as i64 + q as i64 * child.z_step as i64;
        let s = &mut acc[parent];
        if s.count == 0 {
            s.z_max = i32::MIN;
        }
        s.count += count;
        s.intensity_sum += u16_at(0, k) as u64 * count;
        s.z_sum += z(u16_at(1, k)) * count as i64;
        s.z_max = s.z_max.max(z(u16_at(2, k)).clamp(i32::MIN as i64, i32::MAX as i64) as i32);
        s.marking += b[planes + 10 * n + k] as u64 * count;
        k += 1;
    }
}

/// 2nd and 98th percentiles of the intensity of the measured (non-overlay) points, exact from a
/// 16-bit histogram.
fn intensity_percentiles(records: &[Record]) -> [f64; 2] {
    let hist = records
        .par_chunks(1 << 16)
        .fold(
            || vec![0u64; 1 << 16],
            |mut h, chunk| {
                for r in chunk.iter().filter(|r| r.flags & OVERLAY == 0) {
                    h[r.intensity as usize] += 1;
                }
                h
            },
        )
        .reduce(
            || vec![0u64; 1 << 16],
            |mut a, b| {
                a.iter_mut().zip(&b).for_each(|(x, y)| *x += y);
                a
            },
        );
    let total: u64 = hist.iter().sum();
    let at = |q: f64| {
        let target = ((total as f64 * q).ceil() as u64).max(1);
        let mut seen = 0;
        for (v, c) in hist.iter().enumerate() {
            seen += c;
            if seen >= target {
                return v as f64;
            }
        }
        0.0
    };
    [at(0.02), at(0.98)]
}

/// 2nd and 98th percentiles of level-0 pixel mean heights (absolute).
fn height_percentiles(tiles: &[Tile], z_ref: f64) -> [f64; 2] {
    let mut z: Vec<i64> = tiles
        .par_iter()
        .flat_map_iter(|t| {
            let n = t.occupied as usize;
            let o = format::BITMAP_LEN + format::ROW_STARTS_LEN + 2 * n;
            (0..n).map(move |k| {
                t.z_base as i64
                    + u16::from_le_bytes([t.bytes[o + 2 * k], t.bytes[o + 2 * k + 1]]) as i64 * t.z_step as i64
            })
        })
        .collect();
    if z.is_empty() {
        return [z_ref, z_ref];
    }
    let mut at = |q: f64| {
        let k = (((z.len() - 1) as f64) * q).round() as usize;
        z_ref + *z.select_nth_unstable(k).1 as f64 / 1000.0
    };
    [at(0.02), at(0.98)]
}

/// A hash of the clouds' content and the options, for pyramids built without a file hash.
fn content_hash(sources: &[&PointCloud], opts: &BuildOptions) -> [u8; 32] {
    let mut h = blake3::Hasher::new();
    h.update(b"roadcode raster sources");
    h.update(&opts.pixel_size.to_le_bytes());
    h.update(&[opts.markings_duplicate_ground as u8]);
    for (i, s) in sources.iter().enumerate() {
        h.update(&(i as u64).to_le_bytes());
        h.update(&[opts.marking_sources.contains(&i) as u8]);
        for v in s.origin {
            h.update(&v.to_le_bytes());
        }
        let mut buf = Vec::with_capacity(1 << 16);
        for chunk in s.xyz.chunks(4096) {
            buf.clear();
            for p in chunk {
                for v in p {
                    buf.extend_from_slice(&v.to_le_bytes());
                }
            }
            h.update(&buf);
        }
        for chunk in s.intensity.chunks(8192) {
            buf.clear();
            chunk.iter().for_each(|v| buf.extend_from_slice(&v.to_le_bytes()));
            h.update(&buf);
        }
        h.update(&s.classification);
    }
    *h.finalize().as_bytes()
}
