//! The `.raster` file layout: a fixed header, a tile index, then the tile payload, all
//! little-endian. A pyramid in memory *is* these bytes (built or read), so what is saved is exactly
//! what was rendered, and `open` only has to validate and index, not decode.
//!
//! ```text
//! header   192 bytes   magic, version, grid, levels, percentiles, source hash, payload hash
//! index    32 × tiles  level, tx, ty, occupied, payload offset, z base/step (mm)
//! check    32 bytes    blake3 of header + index
//! payload              tiles, each: occupancy bitmap (8192 B), row starts (256 × u16),
//!                      then per occupied pixel in row-major order the planes
//!                      intensity u16 · z mean u16 · z max u16 · count u32 · marking fraction u8
//! ```
//!
//! Heights are integers (millimetres relative to the header's `z_ref`) quantised per tile as
//! `z = base + q · step`: 2 bytes a value with at least millimetre steps for any tile whose height
//! range is under 65 m, and integer arithmetic keeps builds byte-identical across thread counts.
use crate::error::{Error, Result};
use std::path::Path;

pub const MAGIC: &[u8; 8] = b"RCRASTER";
pub const VERSION: u32 = 1;
/// Pixels along a tile side.
pub const TILE: usize = 256;
pub const TILE_PIXELS: usize = TILE * TILE;
pub const HEADER_LEN: usize = 192;
pub const INDEX_ENTRY_LEN: usize = 32;
pub const CHECK_LEN: usize = 32;
pub const BITMAP_LEN: usize = TILE_PIXELS / 8;
pub const ROW_STARTS_LEN: usize = TILE * 2;
/// Bytes per occupied pixel over all planes.
pub const PIXEL_BYTES: usize = 2 + 2 + 2 + 4 + 1;
/// More levels than this would mean a pixel size range of 2⁴⁰: a corrupt header, not a survey.
pub const MAX_LEVELS: u32 = 40;

/// The survey-wide facts of a pyramid.
#[derive(Debug, Clone, PartialEq)]
pub struct Header {
    /// Absolute projected x, y of the south-west corner of level-0 pixel (0, 0).
    pub grid_origin: [f64; 2],
    /// Absolute z that the millimetre heights are relative to.
    pub z_ref: f64,
    /// Level-0 pixel size, metres.
    pub pixel_size: f64,
    /// Level-0 raster size in pixels (x, y).
    pub size: [u32; 2],
    pub levels: u32,
    /// Bounds of the rasterised points: minx, miny, maxx, maxy (absolute).
    pub extent: [f64; 4],
    /// 2nd and 98th percentiles of point intensity.
    pub intensity_range: [f64; 2],
    /// 2nd and 98th percentiles of pixel mean height (absolute z).
    pub height_range: [f64; 2],
    pub source_hash: [u8; 32],
    pub payload_hash: [u8; 32],
}

/// One stored tile: where it is in the pyramid and in the payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IndexEntry {
    pub level: u32,
    pub tx: u32,
    pub ty: u32,
    /// Occupied pixels (pixels with at least one point).
    pub occupied: u32,
    /// Byte offset of the tile in the payload.
    pub offset: u64,
    /// Height of quantum 0, millimetres relative to `z_ref`.
    pub z_base: i32,
    /// Millimetres per height quantum (≥ 1).
    pub z_step: u32,
}

pub fn tile_len(occupied: usize) -> usize {
    BITMAP_LEN + ROW_STARTS_LEN + occupied * PIXEL_BYTES
}

/// Serialises header, index and checksum (the payload follows).
pub fn write_head(h: &Header, index: &[IndexEntry], out: &mut Vec<u8>) {
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes()); // flags, reserved
    for v in [h.grid_origin[0], h.grid_origin[1], h.z_ref, h.pixel_size] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in [h.size[0], h.size[1], h.levels, index.len() as u32] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in h.extent.iter().chain(&h.intensity_range).chain(&h.height_range) {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&h.source_hash);
    out.extend_from_slice(&h.payload_hash);
    debug_assert_eq!(out.len(), HEADER_LEN);
    for e in index {
        for v in [e.level, e.tx, e.ty, e.occupied] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&e.offset.to_le_bytes());
        out.extend_from_slice(&e.z_base.to_le_bytes());
        out.extend_from_slice(&e.z_step.to_le_bytes());
    }
    let check = blake3::hash(out);
    out.extend_from_slice(check.as_bytes());
}

/// Reads little-endian scalars from a byte slice that has been length-checked by the caller.
struct Cursor<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Cursor<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut a = [0u8; N];
        a.copy_from_slice(&self.bytes[self.at..self.at + N]);
        self.at += N;
        a
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn i32(&mut self) -> i32 {
        i32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
}

/// Validates everything but the payload checksum and returns the header, the index and where
/// the payload starts. Every failure is an `Error::Input` at place `header` (or `index`/`tile N`).
pub fn parse_head(path: &Path, bytes: &[u8]) -> Result<(Header, Vec<IndexEntry>, usize)> {
    let bad = |place: &str, msg: String| Error::input(path, place, msg);
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        return Err(bad("header", "not a roadcode raster file (bad magic; expected `RCRASTER`)".into()));
    }
    if bytes.len() < HEADER_LEN {
        return Err(bad(
            "header",
            format!("file is {} bytes, shorter than the {HEADER_LEN}-byte header (truncated?)", bytes.len()),
        ));
    }
    let mut c = Cursor { bytes, at: MAGIC.len() };
    let version = c.u32();
    if version != VERSION {
        return Err(bad(
            "header",
            format!("unsupported raster version {version} (this build reads {VERSION}); rebuild it"),
        ));
    }
    let _flags = c.u32();
    let (gx, gy, z_ref, pixel_size) = (c.f64(), c.f64(), c.f64(), c.f64());
    let (sx, sy, levels, tiles) = (c.u32(), c.u32(), c.u32(), c.u32());
    let mut f = [0f64; 8];
    for v in &mut f {
        *v = c.f64();
    }
    let source_hash = c.take::<32>();
    let payload_hash = c.take::<32>();
    let head_end = HEADER_LEN + tiles as usize * INDEX_ENTRY_LEN + CHECK_LEN;
    if bytes.len() < head_end {
        return Err(bad(
            "header",
            format!("file is {} bytes but its index of {tiles} tiles needs {head_end} (truncated?)", bytes.len()),
        ));
    }
    let check = blake3::hash(&bytes[..head_end - CHECK_LEN]);
    if check.as_bytes() != &bytes[head_end - CHECK_LEN..head_end] {
        return Err(bad("header", "header checksum mismatch (corrupt file)".into()));
    }
    let finite = [gx, gy, z_ref, pixel_size].iter().chain(&f).all(|v| v.is_finite());
    if !finite || pixel_size <= 0.0 || levels == 0 || levels > MAX_LEVELS || sx == 0 || sy == 0 {
        return Err(bad("header", "invalid grid values (corrupt file)".into()));
    }
    let header = Header {
        grid_origin: [gx, gy],
        z_ref,
        pixel_size,
        size: [sx, sy],
        levels,
        extent: [f[0], f[1], f[2], f[3]],
        intensity_range: [f[4], f[5]],
        height_range: [f[6], f[7]],
        source_hash,
        payload_hash,
    };
    let payload_len = (bytes.len() - head_end) as u64;
    let mut index = Vec::with_capacity(tiles as usize);
    let mut expected_offset = 0u64;
    for t in 0..tiles as usize {
        let e = IndexEntry {
            level: c.u32(),
            tx: c.u32(),
            ty: c.u32(),
            occupied: c.u32(),
            offset: c.u64(),
            z_base: c.i32(),
            z_step: c.u32(),
        };
        let place = format!("index entry {t}");
        let tiles_across = |n: u32| ((n as u64 - 1) >> e.level) / TILE as u64 + 1;
        if e.level >= levels || e.tx as u64 >= tiles_across(sx) || e.ty as u64 >= tiles_across(sy) {
            return Err(bad(&place, format!("tile ({}, {}) at level {} lies outside the grid", e.tx, e.ty, e.level)));
        }
        if e.occupied == 0 || e.occupied as usize > TILE_PIXELS || e.z_step == 0 {
            return Err(bad(&place, "invalid tile values (corrupt file)".into()));
        }
        if let Some(prev) = index.last().map(|p: &IndexEntry| (p.level, p.ty, p.tx))
            && prev >= (e.level, e.ty, e.tx)
        {
            return Err(bad(&place, "tiles out of order (corrupt file)".into()));
        }
        // Tiles are contiguous in index order: this also bounds every tile inside the file.
        if e.offset != expected_offset {
            return Err(bad(&place, "tile offset does not follow the previous tile (corrupt file)".into()));
        }
        expected_offset += tile_len(e.occupied as usize) as u64;
        if expected_offset > payload_len {
            return Err(bad(
                &place,
                format!("tile data runs past the end of the file at {payload_len} payload bytes (truncated?)"),
            ));
        }
        index.push(e);
    }
    if expected_offset != payload_len {
        return Err(bad(
            "payload",
            format!("{} bytes after the last tile (corrupt file)", payload_len - expected_offset),
        ));
    }
    Ok((header, index, head_end))
}
