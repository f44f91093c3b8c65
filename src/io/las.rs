//! LAS/LAZ reading and writing over the `las` crate's batch API (so LAZ decoding runs in
//! parallel). Reading streams the file in chunks into the structure-of-arrays model; an
//! optional plan-view filter keeps only a tile's points, so memory follows the tile, not the file.
//!
//! Colour: point formats 2, 3, 5, 7, 8 and 10 carry 16-bit RGB; it is read into
//! `PointCloud::rgb` when the file's format has it (and not allocated otherwise). Writing uses
//! format 6 (time, 256 classes) or, for a coloured cloud, format 7 (the same plus RGB).
use crate::error::{Error, Result};
use crate::model::{Crs, PointCloud};
use std::path::Path;

/// Points decoded per batch while reading a whole file.
const CHUNK: u64 = 1 << 20;
/// Points per batch of [`for_each_batch`]: three batches are alive at once (one visited, one
/// queued, one decoding), each ~60 MB per M points; ten LAZ chunks still decode in parallel.
const STREAM_BATCH: u64 = 1 << 19;
/// Bytes of a point format 6 record (format 7 adds three u16 colour channels).
const RECORD_6: usize = 30;

/// What a LAS/LAZ header says, without reading points.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LasInfo {
    pub version: String,
    pub point_format: u8,
    pub points: u64,
    pub min: [f64; 3],
    pub max: [f64; 3],
    pub crs: Option<Crs>,
    pub compressed: bool,
    pub has_time: bool,
    /// The point format carries RGB (formats 2, 3, 5, 7, 8, 10).
    pub has_rgb: bool,
}

fn open(path: &Path) -> Result<las::Reader> {
    use std::io::BufRead;
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut reader = std::io::BufReader::new(file);
    // `run` and the raster stream LAS/LAZ only; a PLY (by name or by magic) gets the conversion
    // to use instead of the las crate's "invalid file signature".
    let magic = reader.fill_buf().map_err(|e| Error::io(path, e))?;
    if crate::io::ext(path) == "ply" || magic.starts_with(b"ply\n") || magic.starts_with(b"ply\r\n") {
        return Err(Error::input(
            path,
            "file format",
            format!(
                "this is a PLY file; `roadcode run` streams LAS/LAZ only: convert it first (every point \
                 is kept) with `roadcode step ground -i {} -o cloud.laz`",
                path.display()
            ),
        ));
    }
    las::Reader::new(reader).map_err(|e| las_error(path, "header", e))
}

fn las_error(path: &Path, place: &str, e: las::Error) -> Error {
    let text = e.to_string();
    // A LAZ file cut short loses its chunk table first, which surfaces as a short read.
    let hint = if text.contains("fill whole buffer") || text.contains("UnexpectedEof") {
        " (the file is truncated)"
    } else {
        ""
    };
    Error::input(path, place, format!("{text}{hint}"))
}

/// CRS declared by the header: the WKT record wins, else the GeoTIFF projected-CRS key.
fn header_crs(header: &las::Header) -> Option<Crs> {
    if let Some(bytes) = header.get_wkt_crs_bytes() {
        let text = String::from_utf8_lossy(bytes).trim_end_matches('\0').trim().to_string();
        if !text.is_empty() {
            return Some(Crs::from_wkt(&text));
        }
    }
    if let Ok(Some(gt)) = header.get_geotiff_crs()
        && let Some(code) = gt.get_projected_crs_geo_key_value()
        && (1024..=32766).contains(&code)
    {
        return Some(Crs::from_epsg(code as u32));
    }
    None
}

pub fn info(path: &Path) -> Result<LasInfo> {
    let reader = open(path)?;
    let h = reader.header();
    let b = h.bounds();
    Ok(LasInfo {
        version: format!("{}.{}", h.version().major, h.version().minor),
        point_format: h.point_format().to_u8().unwrap_or(0),
        points: h.number_of_points(),
        min: [b.min.x, b.min.y, b.min.z],
        max: [b.max.x, b.max.y, b.max.z],
        crs: header_crs(h),
        compressed: h.point_format().is_compressed,
        has_time: h.point_format().has_gps_time,
        has_rgb: h.point_format().has_color,
    })
}

/// Reads every point.
pub fn read(path: &Path) -> Result<PointCloud> {
    read_filtered(path, None::<fn(f64, f64) -> bool>)
}

/// Reads the points for which `keep(x, y)` holds (all when `None`). The local origin is the
/// header's minimum corner rounded down to a metre, so `f32` offsets stay small.
pub fn read_filtered(path: &Path, keep: Option<impl Fn(f64, f64) -> bool + Sync>) -> Result<PointCloud> {
    let mut reader = open(path)?;
    let header = reader.header().clone();
    let total = header.number_of_points();
    let b = header.bounds();
    let origin = [b.min.x.floor(), b.min.y.floor(), b.min.z.floor()];
    for (v, name) in origin.iter().zip(["x", "y", "z"]) {
        if !v.is_finite() {
            return Err(Error::input(path, "header bounds", format!("minimum {name} is not finite")));
        }
    }
    let mut cloud = PointCloud::with_origin(origin);
    cloud.crs = header_crs(&header);
    let has_time = header.point_format().has_gps_time;
    if header.point_format().has_color {
        cloud.rgb = Some(Vec::with_capacity(if keep.is_none() { total as usize } else { 0 }));
    }
    if keep.is_none() {
        cloud.xyz.reserve_exact(total as usize);
        cloud.intensity.reserve_exact(total as usize);
        cloud.classification.reserve_exact(total as usize);
        if has_time {
            cloud.gps_time.reserve_exact(total as usize);
        }
    }
    let mut pd = las::PointDataBuilder::new().for_header(&header).build();
    let mut read_so_far = 0u64;
    while read_so_far < total {
        let n = reader
            .fill_points(CHUNK.min(total - read_so_far), &mut pd)
            .map_err(|e| las_error(path, &format!("point {}", read_so_far + 1), e))?;
        if n == 0 {
            return Err(Error::input(
                path,
                format!("point {}", read_so_far + 1),
                format!("file ends after {read_so_far} of the {total} points its header declares (truncated?)"),
            ));
        }
        let (xs, ys, zs): (Vec<f64>, Vec<f64>, Vec<f64>) = (pd.x().collect(), pd.y().collect(), pd.z().collect());
        for (i, ((x, y), z)) in xs.iter().zip(&ys).zip(&zs).enumerate() {
            if !(x.is_finite() && y.is_finite() && z.is_finite()) {
                return Err(Error::input(
                    path,
                    format!("point {}", read_so_far + i as u64 + 1),
                    "coordinate is not finite",
                ));
            }
        }
        let mask: Option<Vec<bool>> = keep.as_ref().map(|k| xs.iter().zip(&ys).map(|(x, y)| k(*x, *y)).collect());
        let kept = |i: usize| mask.as_ref().is_none_or(|m| m[i]);
        for i in 0..xs.len() {
            if kept(i) {
                cloud.xyz.push([(xs[i] - origin[0]) as f32, (ys[i] - origin[1]) as f32, (zs[i] - origin[2]) as f32]);
            }
        }
        for (i, v) in pd.intensity().enumerate() {
            if kept(i) {
                cloud.intensity.push(v);
            }
        }
        for (i, v) in pd.classification().enumerate() {
            if kept(i) {
                cloud.classification.push(v);
            }
        }
        if let Some(times) = pd.gps_time() {
            for (i, v) in times.enumerate() {
                if kept(i) {
                    cloud.gps_time.push(v);
                }
            }
        }
        if let (Some(colours), Some(out)) = (pd.rgb(), cloud.rgb.as_mut()) {
            for (i, (r, g, b)) in colours.enumerate() {
                if kept(i) {
                    out.push([r, g, b]);
                }
            }
        }
        read_so_far += n;
    }
    Ok(cloud)
}

/// One decoded batch of points (columns); `time` and `rgb` are empty when the format has none.
pub struct Batch<'a> {
    pub start: u64,
    pub x: &'a [f64],
    pub y: &'a [f64],
    pub z: &'a [f64],
    pub intensity: &'a [u16],
    pub time: &'a [f64],
    pub rgb: &'a [[u16; 3]],
    /// The records' pulse fields (see [`PulseFields`]); empty when the source has none (PLY).
    pub pulse: &'a [PulseFields],
}

/// The per-pulse fields of a point record other than position, intensity, class, time and
/// colour, laid out as bytes 14..22 of a LAS 1.4 extended record (formats 6-10; LAS 1.4 R15
/// Table 16): byte 0 return number (bits 0-3) and number of returns (bits 4-7); byte 1 the
/// classification flags (bits 0-3: synthetic, key-point, withheld, overlap), scanner channel
/// (4-5), scan direction (6) and edge of flight line (7); byte 2 the class, unused here (0);
/// byte 3 user data; bytes 4-5 the scan angle (i16, 0.006° steps); bytes 6-7 the point source
/// id. Records of the legacy formats 0-5 are converted on reading ([`pulse_from_legacy`]), so
/// the classified cloud keeps what the survey recorded, whatever its format.
pub type PulseFields = [u8; 8];

/// The pulse fields written for a point whose source had none: return 1 of 1, all else 0.
pub const DEFAULT_PULSE: PulseFields = [0x11, 0, 0, 0, 0, 0, 0, 0];

/// Pulse fields of an extended record (formats 6-10): its bytes 14..22, class cleared.
#[inline]
fn pulse_from_extended(record: &[u8]) -> PulseFields {
    let mut p: PulseFields = record[14..22].try_into().expect("an extended record has 30 bytes or more");
    p[2] = 0;
    p
}

/// A scan angle in degrees as the extended formats store it: 0.006° steps, an i16.
fn scan_angle_steps(degrees: f64) -> i16 {
    (degrees / 0.006).round().clamp(i16::MIN as f64, i16::MAX as f64) as i16
}

/// Pulse fields of a legacy record (formats 0-5; LAS 1.4 R15 Table 7): byte 14 holds return
/// number (bits 0-2), number of returns (3-5), scan direction (6) and edge (7); byte 15 the
/// class (bits 0-4) and the synthetic, key-point and withheld flags (5-7); byte 16 the scan
/// angle rank in whole degrees (i8); byte 17 user data; bytes 18-19 the point source id.
#[inline]
pub fn pulse_from_legacy(record: &[u8]) -> PulseFields {
    let (returns, class_byte) = (record[14], record[15]);
    let number = returns & 0x07;
    let of = (returns >> 3) & 0x07;
    let flags = (class_byte >> 5) | (returns & 0xC0); // synthetic/key-point/withheld; direction, edge
    let a = scan_angle_steps((record[16] as i8) as f64).to_le_bytes();
    [number | (of << 4), flags, 0, record[17], a[0], a[1], record[18], record[19]]
}

/// Byte offsets of the optional fields in a point record (LAS 1.4 R15 Tables 7–19: X, Y, Z
/// and intensity lead every format; GPS time follows the 20-byte legacy or 22-byte extended
/// core, colour follows the time).
#[derive(Clone, Copy)]
struct RecordLayout {
    len: usize,
    time: Option<usize>,
    rgb: Option<usize>,
    /// Formats 6-10 (pulse fields in the extended layout).
    extended: bool,
}

impl RecordLayout {
    fn of(format: &las::point::Format) -> Self {
        let core = if format.is_extended { 22 } else { 20 };
        let time = format.has_gps_time.then_some(core);
        let rgb = format.has_color.then_some(core + if format.has_gps_time { 8 } else { 0 });
        RecordLayout { len: format.len() as usize, time, rgb, extended: format.is_extended }
    }

    /// Whether these offsets read the first record of `pd` as the las crate does (a guard for
    /// formats whose layout this table might get wrong: those take the crate's iterators).
    fn agrees_with(&self, pd: &las::PointData) -> bool {
        let Some(rec) = pd.raw_bytes().get(..self.len) else {
            return true;
        };
        let time_ok = match (self.time, pd.gps_time().and_then(|mut t| t.next())) {
            (Some(o), Some(t)) => f64::from_le_bytes(rec[o..o + 8].try_into().unwrap()).to_bits() == t.to_bits(),
            (None, None) => true,
            _ => false,
        };
        let rgb_ok = match (self.rgb, pd.rgb().and_then(|mut c| c.next())) {
            (Some(o), Some(c)) => {
                let ch = |k: usize| u16::from_le_bytes([rec[o + 2 * k], rec[o + 2 * k + 1]]);
                (ch(0), ch(1), ch(2)) == c
            }
            (None, None) => true,
            _ => false,
        };
        let xyz_ok = pd.x_raw().next() == Some(i32::from_le_bytes(rec[0..4].try_into().unwrap()))
            && pd.intensity().next() == Some(u16::from_le_bytes([rec[12], rec[13]]));
        time_ok && rgb_ok && xyz_ok
    }
}

/// Columns of one decoded batch, reused from batch to batch.
#[derive(Default)]
struct Columns {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    intensity: Vec<u16>,
    time: Vec<f64>,
    rgb: Vec<[u16; 3]>,
    pulse: Vec<PulseFields>,
}

impl Columns {
    /// Splits the records of `pd` into columns, in parallel over the records.
    fn fill(&mut self, pd: &las::PointData, layout: RecordLayout, transforms: &las::Vector<las::Transform>) {
        use rayon::prelude::*;
        let records = || pd.raw_bytes().par_chunks_exact(layout.len);
        let coord = |o: usize, t: las::Transform| {
            move |r: &[u8]| t.direct(i32::from_le_bytes([r[o], r[o + 1], r[o + 2], r[o + 3]]))
        };
        records().map(coord(0, transforms.x)).collect_into_vec(&mut self.x);
        records().map(coord(4, transforms.y)).collect_into_vec(&mut self.y);
        records().map(coord(8, transforms.z)).collect_into_vec(&mut self.z);
        records().map(|r| u16::from_le_bytes([r[12], r[13]])).collect_into_vec(&mut self.intensity);
        match layout.time {
            Some(o) => {
                records().map(|r| f64::from_le_bytes(r[o..o + 8].try_into().unwrap())).collect_into_vec(&mut self.time)
            }
            None => self.time.clear(),
        }
        match layout.rgb {
            Some(o) => records()
                .map(|r| {
                    let ch = |k: usize| u16::from_le_bytes([r[o + 2 * k], r[o + 2 * k + 1]]);
                    [ch(0), ch(1), ch(2)]
                })
                .collect_into_vec(&mut self.rgb),
            None => self.rgb.clear(),
        }
        if layout.extended {
            records().map(pulse_from_extended).collect_into_vec(&mut self.pulse);
        } else {
            records().map(pulse_from_legacy).collect_into_vec(&mut self.pulse);
        }
    }

    /// The same through the las crate's (serial) column iterators.
    fn fill_by_iterators(&mut self, pd: &las::PointData) {
        self.x = pd.x().collect();
        self.y = pd.y().collect();
        self.z = pd.z().collect();
        self.intensity = pd.intensity().collect();
        self.time = pd.gps_time().map(|t| t.collect()).unwrap_or_default();
        self.rgb = pd.rgb().map(|c| c.map(|(r, g, b)| [r, g, b]).collect()).unwrap_or_default();
        // The crate's columns lack the flags byte: those stay 0 on this (guard) path.
        self.pulse = pd
            .return_number()
            .zip(pd.number_of_returns())
            .zip(pd.scan_angle_degrees())
            .zip(pd.user_data().zip(pd.point_source_id()))
            .map(|(((number, of), degrees), (user, source))| {
                let (a, s) = (scan_angle_steps(degrees as f64).to_le_bytes(), source.to_le_bytes());
                [(number & 0x0F) | ((of & 0x0F) << 4), 0, 0, user, a[0], a[1], s[0], s[1]]
            })
            .collect();
    }
}

/// Streams the file's points in batches to `visit`, without keeping them; used by passes that
/// only need one look (tiling, raster). Non-finite coordinates are an error naming the point.
/// Decoding (the LAZ chunks) and splitting into columns both run in parallel, on a reader
/// thread one batch ahead of `visit`: the decoder's serial parts (reading the compressed
/// bytes, the chunk that straddles two batches) overlap the caller's work on the batch before.
pub fn for_each_batch(path: &Path, mut visit: impl FnMut(&Batch<'_>) -> Result<()>) -> Result<()> {
    use std::sync::mpsc;
    // Decoded batches (first point, columns) one ahead; emptied columns come back for reuse.
    let (batches, decoded) = mpsc::sync_channel::<Result<(u64, Columns)>>(1);
    let (recycle, recycled) = mpsc::channel::<Columns>();
    std::thread::scope(|scope| {
        scope.spawn(move || {
            if let Err(e) = decode_batches(path, &batches, &recycled) {
                let _ = batches.send(Err(e));
            }
        });
        for batch in decoded {
            let (start, cols) = batch?;
            visit(&Batch {
                start,
                x: &cols.x,
                y: &cols.y,
                z: &cols.z,
                intensity: &cols.intensity,
                time: &cols.time,
                rgb: &cols.rgb,
                pulse: &cols.pulse,
            })?;
            let _ = recycle.send(cols);
        }
        Ok(())
    })
}

/// The reader thread of [`for_each_batch`]: decodes every batch of `path` into columns and
/// sends them on, until the file ends, an error (returned), or the receiver hangs up.
fn decode_batches(
    path: &Path,
    batches: &std::sync::mpsc::SyncSender<Result<(u64, Columns)>>,
    recycled: &std::sync::mpsc::Receiver<Columns>,
) -> Result<()> {
    use rayon::prelude::*;
    let mut reader = open(path)?;
    let header = reader.header().clone();
    let total = header.number_of_points();
    let layout = RecordLayout::of(header.point_format());
    let transforms = *header.transforms();
    let mut pd = las::PointDataBuilder::new().for_header(&header).build();
    let mut done = 0u64;
    while done < total {
        let n = reader
            .fill_points(STREAM_BATCH.min(total - done), &mut pd)
            .map_err(|e| las_error(path, &format!("point {}", done + 1), e))?;
        if n == 0 {
            return Err(Error::input(
                path,
                format!("point {}", done + 1),
                format!("file ends after {done} of {total} points (truncated?)"),
            ));
        }
        let mut cols = recycled.try_recv().unwrap_or_default();
        let from_records = pd.record_len() == layout.len && layout.agrees_with(&pd);
        if from_records {
            cols.fill(&pd, layout, &transforms);
        } else {
            cols.fill_by_iterators(&pd);
        }
        // Records hold i32 coordinates: with transforms that keep every i32 finite, no point
        // can fail the check, and the pass over the batch is skipped.
        if !(from_records && always_finite(&transforms)) {
            let finite = |i: &usize| cols.x[*i].is_finite() && cols.y[*i].is_finite() && cols.z[*i].is_finite();
            if let Some(i) = (0..cols.x.len()).into_par_iter().find_first(|i| !finite(i)) {
                return Err(Error::input(path, format!("point {}", done + i as u64 + 1), "coordinate is not finite"));
            }
        }
        if batches.send(Ok((done, cols))).is_err() {
            return Ok(()); // the caller stopped (its own error)
        }
        done += n;
    }
    Ok(())
}

/// Whether `raw * scale + offset` is finite for every i32 `raw` on all three axes (finite
/// scale and offset, and no overflow at the ends of the i32 range).
fn always_finite(transforms: &las::Vector<las::Transform>) -> bool {
    [transforms.x, transforms.y, transforms.z].iter().all(|t| {
        let ends = [t.direct(i32::MIN), t.direct(i32::MAX)];
        t.scale.is_finite() && t.offset.is_finite() && ends.iter().all(|v| v.is_finite())
    })
}

/// Header for writing `cloud`: LAS 1.4, point format 6 (GPS time, classes up to 255), or 7
/// (format 6 plus RGB) when the cloud has colour; 1 mm scale with the cloud's origin as offset,
/// WKT CRS when known.
pub fn header_for(cloud: &PointCloud, extra_vlrs: Vec<las::Vlr>, compressed: bool) -> Result<las::Header> {
    let mut b = las::Builder::from((1, 4));
    let format = if cloud.has_rgb() { 7 } else { 6 };
    b.point_format = las::point::Format::new(format).expect("formats 6 and 7 exist");
    b.point_format.is_compressed = compressed;
    b.generating_software = format!("roadcode {}", env!("CARGO_PKG_VERSION"));
    b.system_identifier = "roadcode".to_string();
    // No creation date: the same input must give byte-identical output on any day.
    b.date = None;
    let t = |offset: f64| las::Transform { scale: 0.001, offset };
    b.transforms = las::Vector { x: t(cloud.origin[0]), y: t(cloud.origin[1]), z: t(cloud.origin[2]) };
    b.vlrs.extend(extra_vlrs);
    let mut h = b.into_header().map_err(|e| Error::usage(format!("LAS header: {e}")))?;
    if let Some(wkt) = cloud.crs.as_ref().and_then(|c| c.wkt_text()) {
        h.set_wkt_crs(wkt.into_bytes()).map_err(|e| Error::usage(format!("LAS WKT record: {e}")))?;
    }
    Ok(h)
}

/// Writes `cloud` as LAS or LAZ (by extension), atomically.
pub fn write(path: &Path, cloud: &PointCloud) -> Result<()> {
    write_with_vlrs(path, cloud, Vec::new())
}

/// Writes `cloud` with extra VLRs (e.g. a classification lookup), atomically.
pub fn write_with_vlrs(path: &Path, cloud: &PointCloud, vlrs: Vec<las::Vlr>) -> Result<()> {
    let compressed = crate::io::ext(path) == "laz";
    crate::util::with_atomic(path, |tmp| {
        // The temporary name hides the extension, so compression is decided from `path`.
        let mut stream =
            LasStream::create_with(tmp, cloud.origin, cloud.crs.clone(), vlrs, compressed, cloud.has_rgb())?;
        let all: Vec<u32> = (0..cloud.len() as u32).collect();
        stream.write(cloud, &all, &cloud.classification, None)?;
        stream.finish()
    })
}

/// A LAS/LAZ file written in pieces (tile by tile): the caller writes into a staging path and
/// renames it when the whole run succeeded.
///
/// Writing overlaps the caller's work: encoded records collect into slabs of whole LAZ chunks
/// that a writer thread hands to the las crate (header statistics, parallel compression, file
/// writes) while the caller goes on (the next tile's stages). The compressor cuts its chunks at
/// fixed point counts whatever the slabs, so the file is the same bytes as one written in
/// the caller's pieces; whole-chunk slabs also spare it the serial chunk a piece ending
/// mid-chunk leaves for the next call.
pub struct LasStream {
    path: std::path::PathBuf,
    header: las::Header,
    /// Encoded records not yet handed to the writer thread (`filled` of them).
    pending: las::PointData,
    filled: usize,
    /// Points per slab handed over (whole LAZ chunks).
    slab: usize,
    to_writer: Option<std::sync::mpsc::SyncSender<las::PointData>>,
    /// Slabs the writer is done with, for reuse (no fresh, page-faulting buffer per slab).
    recycled: std::sync::mpsc::Receiver<las::PointData>,
    writer: Option<std::thread::JoinHandle<Result<()>>>,
}

/// Points per slab handed to the writer thread (rounded up to whole LAZ chunks): ten chunks or
/// more for the cores to share, few enough that the three slabs alive (filling, queued,
/// compressing) stay small (~16 MB each).
const SLAB_POINTS: usize = 1 << 19;

impl LasStream {
    /// Creates `path` (LAZ when it ends in `.laz`) for points around `origin`, with an RGB point
    /// format when `rgb` (the points written must then be coloured clouds).
    pub fn create(path: &Path, origin: [f64; 3], crs: Option<Crs>, vlrs: Vec<las::Vlr>, rgb: bool) -> Result<Self> {
        Self::create_with(path, origin, crs, vlrs, crate::io::ext(path) == "laz", rgb)
    }

    /// Like `create`, with compression chosen by the caller.
    pub fn create_with(
        path: &Path,
        origin: [f64; 3],
        crs: Option<Crs>,
        vlrs: Vec<las::Vlr>,
        compressed: bool,
        rgb: bool,
    ) -> Result<Self> {
        // An empty colour column is enough for `header_for` to choose the RGB format.
        let template = PointCloud { origin, crs, rgb: rgb.then(Vec::new), ..Default::default() };
        let header = header_for(&template, vlrs, compressed)?;
        let file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
        let mut writer =
            las::Writer::new(std::io::BufWriter::new(file), header).map_err(|e| las_error(path, "header", e))?;
        let header = writer.header().clone();
        let chunk_points = if compressed { header.laz_vlr().map_or(1, |v| v.chunk_size().max(1) as usize) } else { 1 };
        let slab = SLAB_POINTS.div_ceil(chunk_points) * chunk_points;
        // One slab queued while one is written: the caller runs at most one slab ahead.
        let (to_writer, slabs) = std::sync::mpsc::sync_channel::<las::PointData>(1);
        let (recycle, recycled) = std::sync::mpsc::channel::<las::PointData>();
        let thread_path = path.to_path_buf();
        let worker = std::thread::Builder::new()
            .name("las-writer".into())
            .spawn(move || -> Result<()> {
                for pd in slabs {
                    writer.write_points(&pd).map_err(|e| las_error(&thread_path, "points", e))?;
                    let _ = recycle.send(pd);
                }
                writer.close().map_err(|e| las_error(&thread_path, "closing", e))
            })
            .map_err(|e| Error::io(path, e))?;
        let pending = las::PointDataBuilder::new().for_header(&header).build();
        Ok(LasStream {
            path: path.to_path_buf(),
            header,
            pending,
            filled: 0,
            slab,
            to_writer: Some(to_writer),
            recycled,
            writer: Some(worker),
        })
    }

    /// Appends the points `select` of `cloud` with the classes `classes` (one per selected point)
    /// and, when given, the pulse fields `pulse` (one per point of `cloud`, indexed like it);
    /// without them every point is return 1 of 1 with the other fields 0 ([`DEFAULT_PULSE`]).
    /// In an RGB format, points of a colourless cloud are written black (LAS has no "no colour").
    ///
    /// The point records are encoded in parallel straight into the format's bytes (what
    /// `las::Point::into_raw` + `write_to` give for these fields, byte for byte) and handed to
    /// the writer thread a slab at a time, so the LAZ compressor also works on many chunks at once.
    pub fn write(
        &mut self,
        cloud: &PointCloud,
        select: &[u32],
        classes: &[u8],
        pulse: Option<&[PulseFields]>,
    ) -> Result<()> {
        use rayon::prelude::*;
        let has_time = cloud.has_time();
        let format = *self.header.point_format();
        let with_colour = format.has_color;
        let record = format.len() as usize;
        // Formats 6 and 7 without extra bytes: the only layouts `header_for` creates.
        debug_assert_eq!(record, if with_colour { RECORD_6 + 6 } else { RECORD_6 });
        let rgb = cloud.rgb.as_deref().filter(|_| cloud.has_rgb());
        debug_assert!(pulse.is_none_or(|p| p.len() == cloud.len()), "one pulse entry per point");
        let transforms = *self.header.transforms();
        let to_raw = |v: f64, t: &las::Transform| -> Option<i32> {
            // `las::Transform::inverse`: round((v - offset) / scale), an error outside i32.
            let n = ((v - t.offset) / t.scale).round();
            (n <= f64::from(i32::MAX) && n >= f64::from(i32::MIN)).then_some(n as i32)
        };
        let mut done = 0;
        while done < select.len() {
            // Fill the pending slab up to its size, encode, hand it over when full.
            let n = (self.slab - self.filled).min(select.len() - done);
            let (chunk, cls) = (&select[done..done + n], &classes[done..done + n]);
            let at = self.filled * record;
            let overflow = self.pending.resize_for(self.filled + n)[at..]
                .par_chunks_exact_mut(record)
                .zip(chunk.par_iter().zip(cls))
                .map(|(rec, (&i, &c))| {
                    let i = i as usize;
                    let p = cloud.world(i);
                    let (Some(x), Some(y), Some(z)) =
                        (to_raw(p[0], &transforms.x), to_raw(p[1], &transforms.y), to_raw(p[2], &transforms.z))
                    else {
                        return Some(i);
                    };
                    rec[0..4].copy_from_slice(&x.to_le_bytes());
                    rec[4..8].copy_from_slice(&y.to_le_bytes());
                    rec[8..12].copy_from_slice(&z.to_le_bytes());
                    rec[12..14].copy_from_slice(&cloud.intensity[i].to_le_bytes());
                    // Returns, flags, user data, scan angle, point source id: the survey's.
                    rec[14..22].copy_from_slice(pulse.map_or(&DEFAULT_PULSE, |p| &p[i]));
                    rec[16] = u8::from(classification(c));
                    let time = if has_time { cloud.gps_time[i] } else { 0.0 };
                    rec[22..30].copy_from_slice(&time.to_le_bytes());
                    if with_colour {
                        let c = rgb.map_or([0; 3], |c| c[i]);
                        for (k, v) in c.iter().enumerate() {
                            rec[30 + 2 * k..32 + 2 * k].copy_from_slice(&v.to_le_bytes());
                        }
                    }
                    None
                })
                .find_first(|o| o.is_some())
                .flatten();
            if let Some(i) = overflow {
                self.pending.resize_for(self.filled);
                return Err(Error::input(
                    &self.path,
                    "points",
                    format!("point {:?} does not fit the file's 1 mm coordinate grid", cloud.world(i)),
                ));
            }
            done += n;
            self.filled += n;
            if self.filled >= self.slab {
                self.hand_over()?;
            }
        }
        Ok(())
    }

    /// Sends the pending records to the writer thread; a failed writer reports its error.
    fn hand_over(&mut self) -> Result<()> {
        if self.filled == 0 {
            return Ok(());
        }
        let mut next =
            self.recycled.try_recv().unwrap_or_else(|_| las::PointDataBuilder::new().for_header(&self.header).build());
        next.resize_for(0);
        let full = std::mem::replace(&mut self.pending, next);
        self.filled = 0;
        let sent = self.to_writer.as_ref().is_some_and(|tx| tx.send(full).is_ok());
        if sent {
            return Ok(());
        }
        // The thread stopped early: its result names the failure.
        self.to_writer = None;
        match self.writer.take().map(|w| w.join()) {
            Some(Ok(Err(e))) => Err(e),
            _ => Err(Error::input(&self.path, "points", "the LAS writer thread stopped")),
        }
    }

    pub fn finish(mut self) -> Result<()> {
        self.hand_over()?;
        self.to_writer = None;
        match self.writer.take().map(|w| w.join()) {
            Some(Ok(result)) => result,
            _ => Err(Error::input(&self.path, "closing", "the LAS writer thread panicked")),
        }
    }
}

impl Drop for LasStream {
    /// An unfinished stream (an error elsewhere) still ends its thread before the staging
    /// folder goes.
    fn drop(&mut self) {
        self.to_writer = None;
        if let Some(w) = self.writer.take() {
            let _ = w.join();
        }
    }
}

fn classification(code: u8) -> las::point::Classification {
    // Code 12 is the legacy overlap flag in LAS 1.4 and cannot be set as a class; write 1.
    las::point::Classification::new(code).unwrap_or(las::point::Classification::Unclassified)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> PointCloud {
        let mut c = PointCloud::with_origin([300_000.0, 2_770_000.0, 10.0]);
        c.crs = Some(Crs::from_epsg(3826));
        for i in 0..1000 {
            let f = i as f64 * 0.01;
            c.push_world(
                [300_000.0 + f, 2_770_000.0 + 2.0 * f, 10.0 + 0.001 * i as f64],
                (i % 700) as u16,
                Some(f),
                if i % 3 == 0 { 2 } else { 64 },
            );
        }
        c
    }

    #[test]
    fn las_and_laz_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["a.las", "a.laz"] {
            let p = dir.path().join(name);
            let c = sample();
            write(&p, &c).unwrap();
            let back = read(&p).unwrap();
            assert_eq!(back.len(), c.len());
            assert_eq!(back.intensity, c.intensity);
            assert_eq!(back.classification, c.classification);
            assert_eq!(back.crs.as_ref().and_then(|c| c.epsg), Some(3826));
            for i in [0, 500, 999] {
                let (a, b) = (c.world(i), back.world(i));
                for k in 0..3 {
                    assert!((a[k] - b[k]).abs() < 0.0015, "{name} point {i}: {a:?} vs {b:?}");
                }
            }
            let inf = info(&p).unwrap();
            assert_eq!(inf.points, 1000);
            assert_eq!(inf.point_format, 6);
        }
    }

    #[test]
    fn rgb_round_trips_in_format_7_and_is_absent_without_colour() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = sample();
        c.rgb = Some((0..c.len()).map(|i| [(i * 61) as u16, 65_535 - i as u16, (i * 7) as u16]).collect());
        for name in ["c.las", "c.laz"] {
            let p = dir.path().join(name);
            write(&p, &c).unwrap();
            assert_eq!(info(&p).unwrap().point_format, 7);
            assert!(info(&p).unwrap().has_rgb);
            let back = read(&p).unwrap();
            assert_eq!(back.rgb, c.rgb, "{name}");
            let part = read_filtered(&p, Some(|x: f64, _y: f64| x < 300_005.0)).unwrap();
            assert_eq!(part.rgb.as_deref(), c.rgb.as_deref().map(|v| &v[..500]));
            let mut seen = Vec::new();
            for_each_batch(&p, |b| {
                seen.extend_from_slice(b.rgb);
                Ok(())
            })
            .unwrap();
            assert_eq!(Some(seen), c.rgb);
        }
        // A colourless cloud stays format 6 and reads back without a colour column.
        let p = dir.path().join("plain.las");
        write(&p, &sample()).unwrap();
        assert!(read(&p).unwrap().rgb.is_none());
        assert!(!info(&p).unwrap().has_rgb);
    }

    #[test]
    fn stream_in_uneven_pieces_writes_the_same_file_as_one_piece() {
        // More points than a slab, written in pieces that end mid-chunk and mid-slab: the
        // writer thread's slabs must give the bytes of a single write, LAZ and LAS alike.
        let mut c = PointCloud::with_origin([300_000.0, 2_770_000.0, 10.0]);
        let n = SLAB_POINTS + 80_001;
        for i in 0..n {
            let f = (i % 100_000) as f64 * 0.003;
            c.push_world([300_000.0 + f, 2_770_000.0 + (i / 100_000) as f64, 10.0 + f * 0.01], i as u16, Some(f), 2);
        }
        let dir = tempfile::tempdir().unwrap();
        for ext in ["laz", "las"] {
            let whole = dir.path().join(format!("whole.{ext}"));
            write(&whole, &c).unwrap();
            let pieces = dir.path().join(format!("pieces.{ext}"));
            let mut stream = LasStream::create(&pieces, c.origin, None, Vec::new(), false).unwrap();
            let all: Vec<u32> = (0..n as u32).collect();
            let mut at = 0;
            for len in [1, 70_001, SLAB_POINTS - 3, n] {
                let end = (at + len).min(n);
                stream.write(&c, &all[at..end], &c.classification[at..end], None).unwrap();
                at = end;
            }
            stream.finish().unwrap();
            assert!(std::fs::read(&whole).unwrap() == std::fs::read(&pieces).unwrap(), "{ext}");
            // And both are the file the las crate writes from its own encoding of the points
            // handed over in one call (no slabs).
            let reference = dir.path().join(format!("reference.{ext}"));
            let header = header_for(&c, Vec::new(), ext == "laz").unwrap();
            let mut w =
                las::Writer::new(std::io::BufWriter::new(std::fs::File::create(&reference).unwrap()), header).unwrap();
            let points = (0..n).map(|i| {
                let p = c.world(i);
                las::Point {
                    x: p[0],
                    y: p[1],
                    z: p[2],
                    intensity: c.intensity[i],
                    return_number: 1,
                    number_of_returns: 1,
                    classification: classification(c.classification[i]),
                    gps_time: Some(c.gps_time[i]),
                    ..Default::default()
                }
            });
            let pd = las::PointDataBuilder::new().for_header(w.header()).build_from_points(points).unwrap();
            w.write_points(&pd).unwrap();
            w.close().unwrap();
            drop(w);
            assert!(std::fs::read(&reference).unwrap() == std::fs::read(&pieces).unwrap(), "{ext} vs las::Writer");
            assert_eq!(info(&pieces).unwrap().points, n as u64);
        }
    }

    #[test]
    fn only_transforms_that_keep_every_i32_finite_skip_the_point_check() {
        let t = |scale: f64, offset: f64| las::Transform { scale, offset };
        let usual = las::Vector { x: t(0.001, 300000.0), y: t(0.001, 2.7e6), z: t(0.001, 0.0) };
        assert!(always_finite(&usual));
        let huge = las::Vector { z: t(1e308, 0.0), ..usual };
        assert!(!always_finite(&huge), "i32::MAX x 1e308 overflows");
        let nan = las::Vector { y: t(0.001, f64::NAN), ..usual };
        assert!(!always_finite(&nan));
    }

    #[test]
    fn legacy_pulse_fields_map_to_the_extended_layout() {
        let mut record = [0u8; 20];
        record[14] = 2 | (3 << 3) | (1 << 6) | (1 << 7); // return 2 of 3, scan direction, edge
        record[15] = 5 | (1 << 5) | (1 << 7); // class 5, synthetic, withheld
        record[16] = (-15i8) as u8; // scan angle rank -15 degrees
        record[17] = 77;
        record[18..20].copy_from_slice(&1234u16.to_le_bytes());
        let a = (-2500i16).to_le_bytes(); // -15 degrees in 0.006 degree steps
        let s = 1234u16.to_le_bytes();
        assert_eq!(pulse_from_legacy(&record), [2 | (3 << 4), 1 | 4 | 64 | 128, 0, 77, a[0], a[1], s[0], s[1]]);
        let mut extended = [0u8; 30];
        extended[14..22].copy_from_slice(&[0x32, 0x1F, 9, 8, 7, 6, 5, 4]);
        assert_eq!(pulse_from_extended(&extended), [0x32, 0x1F, 0, 8, 7, 6, 5, 4], "the class byte is not carried");
    }

    #[test]
    fn truncated_laz_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.laz");
        write(&p, &sample()).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() * 2 / 3]).unwrap();
        let e = read(&p).unwrap_err().to_string();
        assert!(e.contains("t.laz"), "{e}");
    }

    #[test]
    fn filtered_read_keeps_tile() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.las");
        write(&p, &sample()).unwrap();
        let c = read_filtered(&p, Some(|x: f64, _y: f64| x < 300_005.0)).unwrap();
        assert_eq!(c.len(), 500);
    }
}
