//! PCD v0.7 (Point Cloud Library) reading and writing.
//!
//! Writing: `FIELDS x y z intensity` (plus `rgb` for a coloured cloud), all `F 4`, `DATA binary`. `f32` cannot hold projected
//! coordinates (UTM northings ~10⁶–10⁷ m) at millimetres, so x y z are written relative to the
//! cloud's origin, and the origin (with the EPSG code when known) goes into a header comment
//! `# roadcode origin X Y Z EPSG:NNNN`, which PCL ignores and `read` applies: our own files keep
//! their georeference, and PCL tools see a well-conditioned local frame.
//!
//! Reading: `DATA ascii` and `binary` (not `binary_compressed`), FIELDS in any order with x y z
//! required and intensity optional (F, U or I types); other fields are skipped. Points whose x, y
//! or z is NaN/inf are PCL's "invalid point" marker in organised clouds and are dropped. Float
//! intensities all within [0, 1] (and not all integral) are normalised values and are scaled to
//! the 16-bit range LAS uses. Every error names the file and the header line or the point.
//!
//! Colour follows PCL's convention: one `rgb` (or `rgba`) field of 4 bytes holding
//! `0x00RRGGBB` (alpha in the top byte for `rgba`), declared `F 4` (the bits of a float, as
//! `pcl::PointXYZRGB` writes it) or `U 4`. The 8-bit channels are scaled by 257 to the 16-bit
//! range LAS uses on reading, and rounded back to 8 bits on writing. A binary record is read by
//! its bits, never through a float conversion, since an `rgba` word can be a NaN pattern.
use super::header_err;
use crate::error::{Error, Result};
use crate::model::cloud::class;
use crate::model::{Crs, PointCloud};
use rayon::prelude::*;
use std::io::{BufRead, BufReader, Read, Seek, Write};
use std::path::{Path, PathBuf};

/// Points encoded or decoded per parallel batch: large enough to amortise the rayon fork,
/// small enough that the batch buffer stays a few tens of MB.
const CHUNK: usize = 1 << 20;
/// Marker of the origin comment line.
const ORIGIN_TAG: &str = "roadcode origin";
/// Longest header line accepted.
/// Bytes per written point: four `f32`, plus the packed colour word for a coloured cloud.
const WRITTEN_POINT_BYTES: usize = 16;
const WRITTEN_RGB_BYTES: usize = 4;

/// PCL's packed colour word of a 16-bit colour (8 bits per channel, rounded).
fn pack_rgb(c: [u16; 3]) -> u32 {
    let eight = |v: u16| (v as u32 * 255 + 32_767) / 65_535;
    (eight(c[0]) << 16) | (eight(c[1]) << 8) | eight(c[2])
}

/// The 16-bit colour of a packed PCL word (alpha ignored).
fn unpack_rgb(w: u32) -> [u16; 3] {
    [((w >> 16) & 0xFF) as u16 * 257, ((w >> 8) & 0xFF) as u16 * 257, (w & 0xFF) as u16 * 257]
}

/// Writes `cloud` as binary PCD v0.7, atomically.
pub fn write(path: &Path, cloud: &PointCloud) -> Result<()> {
    check_columns(path, cloud)?;
    let header = header_text(cloud);
    let rgb = cloud.rgb.as_deref().filter(|_| cloud.has_rgb());
    crate::util::with_atomic(path, |tmp| {
        let file = std::fs::File::create(tmp).map_err(|e| Error::io(tmp, e))?;
        let mut out = std::io::BufWriter::with_capacity(1 << 20, file);
        out.write_all(header.as_bytes()).map_err(|e| Error::io(tmp, e))?;
        encode_records(tmp, &mut out, cloud, rgb, None, &mut Vec::new())?;
        let file = out.into_inner().map_err(|e| Error::io(tmp, e.into_error()))?;
        file.sync_all().map_err(|e| Error::io(tmp, e))
    })
}

fn check_columns(path: &Path, cloud: &PointCloud) -> Result<()> {
    if cloud.intensity.len() != cloud.len() {
        return Err(Error::usage(format!(
            "{}: the cloud has {} points but {} intensities",
            path.display(),
            cloud.len(),
            cloud.intensity.len()
        )));
    }
    Ok(())
}

/// Appends the binary records of `cloud` to `out`, batch by batch (`buffer` is reused across
/// calls). With `shift`, each coordinate gets the offset added in `f32` first — exactly what
/// [`PointCloud::extend`] does, so a streamed file matches one written from the merged cloud bit
/// for bit (even `-0.0 + 0.0`).
fn encode_records(
    path: &Path,
    out: &mut impl Write,
    cloud: &PointCloud,
    rgb: Option<&[[u16; 3]]>,
    shift: Option<[f32; 3]>,
    buffer: &mut Vec<u8>,
) -> Result<()> {
    let bytes = WRITTEN_POINT_BYTES + if rgb.is_some() { WRITTEN_RGB_BYTES } else { 0 };
    for start in (0..cloud.len()).step_by(CHUNK) {
        let end = (start + CHUNK).min(cloud.len());
        buffer.resize((end - start) * bytes, 0);
        buffer
            .par_chunks_exact_mut(bytes)
            .zip(&cloud.xyz[start..end])
            .zip(&cloud.intensity[start..end])
            .enumerate()
            .for_each(|(k, ((record, p), intensity))| {
                let p = match shift {
                    Some(d) => [p[0] + d[0], p[1] + d[1], p[2] + d[2]],
                    None => *p,
                };
                let values = [p[0], p[1], p[2], *intensity as f32];
                for (slot, v) in record.chunks_exact_mut(4).zip(values) {
                    slot.copy_from_slice(&v.to_le_bytes());
                }
                if let Some(c) = rgb {
                    record[16..20].copy_from_slice(&pack_rgb(c[start + k]).to_le_bytes());
                }
            });
        out.write_all(buffer).map_err(|e| Error::io(path, e))?;
    }
    Ok(())
}

/// A binary PCD v0.7 written piece by piece (tile by tile), so a survey-wide cloud never has to
/// sit in memory. The header states the point count, whose digits are only known at the end, so
/// the records go to a body file beside the target first; [`PcdStream::finish`] writes header
/// and body into the target atomically. The result is byte-identical to [`write`] of the cloud
/// that [`PointCloud::extend`] would have built from the same pieces.
pub struct PcdStream {
    path: PathBuf,
    body_path: PathBuf,
    body: std::io::BufWriter<std::fs::File>,
    origin: [f64; 3],
    crs: Option<Crs>,
    rgb: bool,
    points: usize,
    buffer: Vec<u8>,
    finished: bool,
}

impl PcdStream {
    /// Starts `path` for points relative to `origin`; with `rgb`, every piece written must be a
    /// coloured cloud.
    pub fn create(path: &Path, origin: [f64; 3], crs: Option<Crs>, rgb: bool) -> Result<Self> {
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let body_path = path.with_file_name(format!(".{name}.body{}", std::process::id()));
        let file = std::fs::File::create(&body_path).map_err(|e| Error::io(&body_path, e))?;
        Ok(PcdStream {
            path: path.to_path_buf(),
            body_path,
            body: std::io::BufWriter::with_capacity(1 << 20, file),
            origin,
            crs,
            rgb,
            points: 0,
            buffer: Vec::new(),
            finished: false,
        })
    }

    /// Appends the points of `cloud`, re-expressed in the stream's origin.
    pub fn write(&mut self, cloud: &PointCloud) -> Result<()> {
        check_columns(&self.path, cloud)?;
        if self.rgb && !cloud.has_rgb() {
            // `extend` would silently drop the colour of every earlier piece; a streamed file
            // cannot, so the mismatch is refused rather than written inconsistently.
            return Err(Error::usage(format!(
                "{}: a colourless cloud cannot be appended to a coloured PCD",
                self.path.display()
            )));
        }
        let shift = [
            (cloud.origin[0] - self.origin[0]) as f32,
            (cloud.origin[1] - self.origin[1]) as f32,
            (cloud.origin[2] - self.origin[2]) as f32,
        ];
        let rgb = cloud.rgb.as_deref().filter(|_| self.rgb);
        encode_records(&self.body_path, &mut self.body, cloud, rgb, Some(shift), &mut self.buffer)?;
        self.points += cloud.len();
        Ok(())
    }

    /// Points written so far.
    pub fn len(&self) -> usize {
        self.points
    }

    pub fn is_empty(&self) -> bool {
        self.points == 0
    }

    /// Writes header and body into the target (atomically) and removes the body file.
    pub fn finish(mut self) -> Result<()> {
        self.finished = true;
        let result = self.assemble();
        let _ = std::fs::remove_file(&self.body_path);
        result
    }

    fn assemble(&mut self) -> Result<()> {
        self.body.flush().map_err(|e| Error::io(&self.body_path, e))?;
        let header = header_for(self.points, self.origin, self.crs.as_ref(), self.rgb);
        let body_path = &self.body_path;
        crate::util::with_atomic(&self.path, |tmp| {
            let mut file = std::fs::File::create(tmp).map_err(|e| Error::io(tmp, e))?;
            file.write_all(header.as_bytes()).map_err(|e| Error::io(tmp, e))?;
            let mut body = std::fs::File::open(body_path).map_err(|e| Error::io(body_path, e))?;
            // A kernel-side copy on Linux (copy_file_range): the body is not read into memory.
            std::io::copy(&mut body, &mut file).map_err(|e| Error::io(tmp, e))?;
            file.sync_all().map_err(|e| Error::io(tmp, e))
        })
    }
}

impl Drop for PcdStream {
    fn drop(&mut self) {
        // An abandoned stream (an error elsewhere in the run) leaves no body file behind.
        if !self.finished {
            let _ = std::fs::remove_file(&self.body_path);
        }
    }
}

fn header_text(cloud: &PointCloud) -> String {
    header_for(cloud.len(), cloud.origin, cloud.crs.as_ref(), cloud.has_rgb())
}

/// The header of `n` points relative to `origin`, with an `rgb` field when `coloured`.
fn header_for(n: usize, origin: [f64; 3], crs: Option<&Crs>, coloured: bool) -> String {
    let [x, y, z] = origin;
    let epsg = crs.and_then(|c| c.epsg).map(|c| format!(" EPSG:{c}")).unwrap_or_default();
    let (field, one) = if coloured { (" rgb", " 4") } else { ("", "") };
    let (ty, count) = if coloured { (" F", " 1") } else { ("", "") };
    format!(
        "# .PCD v0.7 - Point Cloud Data file format\n\
         # {ORIGIN_TAG} {x} {y} {z}{epsg}\n\
         VERSION 0.7\n\
         FIELDS x y z intensity{field}\n\
         SIZE 4 4 4 4{one}\n\
         TYPE F F F F{ty}\n\
         COUNT 1 1 1 1{count}\n\
         WIDTH {n}\n\
         HEIGHT 1\n\
         VIEWPOINT 0 0 0 1 0 0 0\n\
         POINTS {n}\n\
         DATA binary\n"
    )
}

/// A scalar type of the PCD `TYPE`/`SIZE` pair.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Scalar {
    F32,
    F64,
    U8,
    U16,
    U32,
    U64,
    I8,
    I16,
    I32,
    I64,
}

impl Scalar {
    fn new(kind: &str, size: usize) -> Option<Scalar> {
        Some(match (kind, size) {
            ("F", 4) => Scalar::F32,
            ("F", 8) => Scalar::F64,
            ("U", 1) => Scalar::U8,
            ("U", 2) => Scalar::U16,
            ("U", 4) => Scalar::U32,
            ("U", 8) => Scalar::U64,
            ("I", 1) => Scalar::I8,
            ("I", 2) => Scalar::I16,
            ("I", 4) => Scalar::I32,
            ("I", 8) => Scalar::I64,
            _ => return None,
        })
    }
    fn is_float(self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }
    /// Decodes one little-endian value (PCL writes host order, little-endian on every platform it
    /// ships binaries for).
    fn decode(self, b: &[u8]) -> f64 {
        let a = |n: usize| -> [u8; 8] {
            let mut out = [0u8; 8];
            out[..n].copy_from_slice(&b[..n]);
            out
        };
        match self {
            Scalar::F32 => f32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            Scalar::F64 => f64::from_le_bytes(a(8)),
            Scalar::U8 => b[0] as f64,
            Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::U32 => u32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            Scalar::U64 => u64::from_le_bytes(a(8)) as f64,
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            Scalar::I64 => i64::from_le_bytes(a(8)) as f64,
        }
    }
}

/// Where a field we use sits in a point record.
#[derive(Debug, Clone, Copy)]
struct Slot {
    scalar: Scalar,
    /// Byte offset in a binary record.
    offset: usize,
    /// Token index in an ascii line.
    token: usize,
}

#[derive(Debug, PartialEq)]
enum Encoding {
    Ascii,
    Binary,
}

#[derive(Debug)]
struct Header {
    xyz: [Slot; 3],
    intensity: Option<Slot>,
    /// The packed colour word (`rgb` or `rgba`, 4 bytes).
    rgb: Option<Slot>,
    record_bytes: usize,
    tokens: usize,
    points: usize,
    encoding: Encoding,
    origin: Option<[f64; 3]>,
    crs: Option<Crs>,
    /// Line number of the DATA line (the first data line is the next).
    data_line: usize,
}

/// Reads header lines up to and including `DATA`.
fn read_header(path: &Path, reader: &mut impl BufRead) -> Result<Header> {
    let mut fields: Option<(usize, Vec<String>)> = None;
    let mut sizes: Option<(usize, Vec<usize>)> = None;
    let mut types: Option<(usize, Vec<String>)> = None;
    let mut counts: Option<(usize, Vec<usize>)> = None;
    let (mut width, mut height, mut points): (Option<usize>, Option<usize>, Option<(usize, usize)>) =
        (None, None, None);
    let (mut origin, mut crs) = (None, None);
    let mut line_no = 0;
    let mut raw = Vec::new();
    loop {
        let (n, overlong) = super::read_header_line(path, reader, &mut raw)?;
        line_no += 1;
        if n == 0 {
            return Err(header_err(path, line_no, "file ends before the `DATA` line (not a PCD file, or truncated)"));
        }
        if overlong {
            return Err(header_err(
                path,
                line_no,
                format!("header line longer than {} bytes (not a PCD file?)", super::MAX_HEADER_LINE),
            ));
        }
        let line = std::str::from_utf8(&raw)
            .map_err(|_| header_err(path, line_no, "header text is not UTF-8 (not a PCD file?)"))?
            .trim();
        if line.is_empty() {
            continue;
        }
        if let Some(comment) = line.strip_prefix('#') {
            if let Some(rest) = comment.trim().strip_prefix(ORIGIN_TAG) {
                let (o, c) = parse_origin(rest).map_err(|m| header_err(path, line_no, m))?;
                origin = Some(o);
                crs = c;
            }
            continue;
        }
        let mut words = line.split_whitespace();
        let key = words.next().unwrap_or_default().to_ascii_uppercase();
        let values: Vec<&str> = words.collect();
        let numbers = |what: &str| -> Result<Vec<usize>> {
            values
                .iter()
                .map(|v| {
                    v.parse::<usize>()
                        .map_err(|_| header_err(path, line_no, format!("{what}: `{v}` is not a non-negative integer")))
                })
                .collect()
        };
        let single = |what: &str| -> Result<usize> {
            match numbers(what)?.as_slice() {
                [v] => Ok(*v),
                _ => Err(header_err(path, line_no, format!("{what} takes one value"))),
            }
        };
        match key.as_str() {
            "VERSION" => {
                let v = values.first().copied().unwrap_or("");
                if !matches!(v, "0.7" | ".7" | "0.6" | ".6" | "0.5" | ".5") {
                    return Err(header_err(path, line_no, format!("unsupported PCD VERSION `{v}` (expected 0.7)")));
                }
            }
            "FIELDS" | "COLUMNS" => fields = Some((line_no, values.iter().map(|s| s.to_string()).collect())),
            "SIZE" => sizes = Some((line_no, numbers("SIZE")?)),
            "TYPE" => types = Some((line_no, values.iter().map(|s| s.to_ascii_uppercase()).collect())),
            "COUNT" => counts = Some((line_no, numbers("COUNT")?)),
            "WIDTH" => width = Some(single("WIDTH")?),
            "HEIGHT" => height = Some(single("HEIGHT")?),
            "POINTS" => points = Some((line_no, single("POINTS")?)),
            "VIEWPOINT" => {
                // A sensor pose for PCL's visualisers; it does not transform the points.
                if values.len() != 7 || values.iter().any(|v| v.parse::<f64>().is_err()) {
                    return Err(header_err(path, line_no, "VIEWPOINT takes 7 numbers (tx ty tz qw qx qy qz)"));
                }
            }
            "DATA" => {
                let encoding = match values.first().map(|v| v.to_ascii_lowercase()).as_deref() {
                    Some("ascii") => Encoding::Ascii,
                    Some("binary") => Encoding::Binary,
                    Some("binary_compressed") => {
                        return Err(header_err(
                            path,
                            line_no,
                            "DATA binary_compressed is not supported; convert with PCL \
                             (`pcl_convert_pcd_ascii_binary IN OUT 1`) to binary first",
                        ));
                    }
                    other => {
                        return Err(header_err(
                            path,
                            line_no,
                            format!("DATA must be ascii or binary, found `{}`", other.unwrap_or("")),
                        ));
                    }
                };
                return layout(
                    path, line_no, fields, sizes, types, counts, width, height, points, encoding, origin, crs,
                );
            }
            other => {
                return Err(header_err(path, line_no, format!("unknown header keyword `{other}` (not a PCD file?)")));
            }
        }
    }
}

/// Parses `X Y Z [EPSG:N]` after the origin tag.
fn parse_origin(rest: &str) -> std::result::Result<([f64; 3], Option<Crs>), String> {
    let words: Vec<&str> = rest.split_whitespace().collect();
    if !(3..=4).contains(&words.len()) {
        return Err(format!("`# {ORIGIN_TAG}` takes X Y Z and optionally EPSG:NNNN"));
    }
    let origin = super::parse_origin_xyz(&words)?;
    let crs = words.get(3).map(|w| Crs::parse_flag(w)).transpose()?;
    Ok((origin, crs))
}

#[allow(clippy::too_many_arguments)]
fn layout(
    path: &Path,
    data_line: usize,
    fields: Option<(usize, Vec<String>)>,
    sizes: Option<(usize, Vec<usize>)>,
    types: Option<(usize, Vec<String>)>,
    counts: Option<(usize, Vec<usize>)>,
    width: Option<usize>,
    height: Option<usize>,
    points: Option<(usize, usize)>,
    encoding: Encoding,
    origin: Option<[f64; 3]>,
    crs: Option<Crs>,
) -> Result<Header> {
    let missing = |key: &str| header_err(path, data_line, format!("the header has no {key} line before DATA"));
    let (fields_line, fields) = fields.ok_or_else(|| missing("FIELDS"))?;
    let (sizes_line, sizes) = sizes.ok_or_else(|| missing("SIZE"))?;
    let (types_line, types) = types.ok_or_else(|| missing("TYPE"))?;
    let (counts_line, counts) = counts.unwrap_or((fields_line, vec![1; fields.len()]));
    for (line, what, len) in
        [(sizes_line, "SIZE", sizes.len()), (types_line, "TYPE", types.len()), (counts_line, "COUNT", counts.len())]
    {
        if len != fields.len() {
            return Err(header_err(path, line, format!("{what} has {len} entries but FIELDS has {}", fields.len())));
        }
    }
    let mut slots = Vec::with_capacity(fields.len());
    let (mut offset, mut token) = (0usize, 0usize);
    for (k, name) in fields.iter().enumerate() {
        let scalar = Scalar::new(&types[k], sizes[k]).ok_or_else(|| {
            header_err(
                path,
                types_line,
                format!("field `{name}`: TYPE {} with SIZE {} is not a PCD scalar type", types[k], sizes[k]),
            )
        })?;
        slots.push((name.as_str(), Slot { scalar, offset, token }, counts[k]));
        offset += sizes[k] * counts[k];
        token += counts[k];
    }
    let find = |name: &str| -> Result<Option<Slot>> {
        match slots.iter().find(|(n, _, _)| n.eq_ignore_ascii_case(name)) {
            None => Ok(None),
            Some((_, slot, 1)) => Ok(Some(*slot)),
            Some((_, _, count)) => {
                Err(header_err(path, counts_line, format!("field `{name}` must have COUNT 1, found {count}")))
            }
        }
    };
    let mut xyz = Vec::with_capacity(3);
    for axis in ["x", "y", "z"] {
        xyz.push(find(axis)?.ok_or_else(|| {
            header_err(path, fields_line, format!("FIELDS has no `{axis}` (x, y and z are required)"))
        })?);
    }
    let declared = width.zip(height).map(|(w, h)| w * h);
    let points = match (points, declared) {
        (Some((line, p)), Some(d)) if p != d => {
            return Err(header_err(path, line, format!("POINTS {p} differs from WIDTH × HEIGHT = {d}")));
        }
        (Some((_, p)), _) => p,
        (None, Some(d)) => d,
        (None, None) => return Err(missing("POINTS (or WIDTH and HEIGHT)")),
    };
    let rgb = match find("rgb")? {
        Some(slot) => Some(slot),
        None => find("rgba")?,
    };
    if let Some(slot) = rgb
        && !matches!(slot.scalar, Scalar::F32 | Scalar::U32 | Scalar::I32)
    {
        return Err(header_err(path, types_line, "field `rgb` must be 4 bytes (TYPE F, U or I with SIZE 4)"));
    }
    Ok(Header {
        xyz: [xyz[0], xyz[1], xyz[2]],
        intensity: find("intensity")?,
        rgb,
        record_bytes: offset,
        tokens: token,
        points,
        encoding,
        origin,
        crs,
        data_line,
    })
}

/// One decoded point: coordinates as stored (relative to the header's origin when it has one),
/// the raw intensity and the packed colour word (0 without colour).
type RawPoint = ([f64; 3], f64, u32);

/// Assembles decoded points into the cloud, choosing the local origin and dropping invalid points.
struct Assembler {
    cloud: PointCloud,
    /// The origin the file's coordinates are relative to (zero without an origin comment).
    file_origin: Option<[f64; 3]>,
    origin_set: bool,
    /// Raw intensities (f32 halves the temporary memory; they end as u16 anyway).
    intensity: Vec<f32>,
    /// Colours, when the file has an `rgb` field.
    rgb: Option<Vec<[u16; 3]>>,
}

impl Assembler {
    fn new(header: &Header) -> Self {
        let mut cloud = PointCloud::with_origin(header.origin.unwrap_or([0.0; 3]));
        cloud.crs = header.crs.clone();
        let reserve = header.points.min(1 << 26);
        cloud.xyz.reserve_exact(reserve);
        Assembler {
            cloud,
            file_origin: header.origin,
            origin_set: header.origin.is_some(),
            intensity: Vec::with_capacity(reserve),
            rgb: header.rgb.map(|_| Vec::with_capacity(reserve)),
        }
    }

    fn push(&mut self, (p, intensity, colour): RawPoint) {
        if !p.iter().all(|v| v.is_finite()) {
            return;
        }
        if self.file_origin.is_some() {
            // Already relative to the recorded origin: keep the stored values bit for bit.
            self.cloud.xyz.push([p[0] as f32, p[1] as f32, p[2] as f32]);
        } else {
            if !self.origin_set {
                // Absolute coordinates: a metre-rounded local origin keeps the f32 offsets small.
                self.cloud.origin = p.map(f64::floor);
                self.origin_set = true;
            }
            let o = self.cloud.origin;
            self.cloud.xyz.push([(p[0] - o[0]) as f32, (p[1] - o[1]) as f32, (p[2] - o[2]) as f32]);
        }
        self.intensity.push(intensity as f32);
        if let Some(c) = self.rgb.as_mut() {
            c.push(unpack_rgb(colour));
        }
    }

    fn finish(mut self, intensity_is_float: bool) -> PointCloud {
        let normalised = intensity_is_float
            && self.intensity.iter().all(|v| (0.0..=1.0).contains(v))
            && self.intensity.iter().any(|v| v.fract() != 0.0);
        let scale = if normalised { u16::MAX as f32 } else { 1.0 };
        self.cloud.intensity = self
            .intensity
            .par_iter()
            .map(|v| if v.is_finite() { (v * scale).round().clamp(0.0, u16::MAX as f32) as u16 } else { 0 })
            .collect();
        self.cloud.classification = vec![class::UNCLASSIFIED; self.cloud.xyz.len()];
        self.cloud.rgb = self.rgb;
        self.cloud
    }
}

/// Reads an ascii or binary PCD file.
pub fn read(path: &Path) -> Result<PointCloud> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let file_len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let mut reader = BufReader::with_capacity(1 << 20, file);
    let header = read_header(path, &mut reader)?;
    let intensity_is_float = header.intensity.is_some_and(|s| s.scalar.is_float());
    let mut assembler = Assembler::new(&header);
    match header.encoding {
        Encoding::Binary => read_binary(path, &mut reader, file_len, &header, &mut assembler)?,
        Encoding::Ascii => read_ascii(path, &mut reader, &header, &mut assembler)?,
    }
    Ok(assembler.finish(intensity_is_float))
}

fn decode_record(header: &Header, record: &[u8]) -> RawPoint {
    let v = |s: Slot| s.scalar.decode(&record[s.offset..]);
    // The colour word by its bits (see the module doc); the layout checked it is 4 bytes.
    let colour = header.rgb.map_or(0, |s| u32::from_le_bytes(record[s.offset..s.offset + 4].try_into().unwrap()));
    ([v(header.xyz[0]), v(header.xyz[1]), v(header.xyz[2])], header.intensity.map_or(0.0, v), colour)
}

fn truncated(path: &Path, complete: usize, total: usize) -> Error {
    Error::input(
        path,
        format!("point {}", complete + 1),
        format!("data ends after {complete} of the {total} points the header declares (truncated?)"),
    )
}

fn read_binary(
    path: &Path,
    reader: &mut BufReader<std::fs::File>,
    file_len: u64,
    header: &Header,
    out: &mut Assembler,
) -> Result<()> {
    let record = header.record_bytes;
    if record == 0 {
        return Err(header_err(path, header.data_line, "the point record has zero bytes"));
    }
    // The header is buffered; its length is what the file position says minus what is buffered.
    let position = reader.stream_position().map_err(|e| Error::io(path, e))?;
    let available = file_len.saturating_sub(position) as usize;
    if available / record < header.points {
        return Err(truncated(path, available / record, header.points));
    }
    let mut buffer = Vec::new();
    let mut done = 0;
    while done < header.points {
        let n = CHUNK.min(header.points - done);
        buffer.resize(n * record, 0);
        let mut filled = 0;
        while filled < buffer.len() {
            match reader.read(&mut buffer[filled..]) {
                Ok(0) => return Err(truncated(path, done + filled / record, header.points)),
                Ok(k) => filled += k,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(Error::io(path, e)),
            }
        }
        let decoded: Vec<RawPoint> = buffer.par_chunks_exact(record).map(|r| decode_record(header, r)).collect();
        decoded.into_iter().for_each(|p| out.push(p));
        done += n;
    }
    Ok(())
}

fn read_ascii(path: &Path, reader: &mut impl BufRead, header: &Header, out: &mut Assembler) -> Result<()> {
    let mut line_no = header.data_line;
    let mut done = 0;
    let mut line = String::new();
    loop {
        line.clear();
        let n = reader.read_line(&mut line).map_err(|e| match e.kind() {
            std::io::ErrorKind::InvalidData => Error::input(path, format!("line {}", line_no + 1), "not UTF-8 text"),
            _ => Error::io(path, e),
        })?;
        if n == 0 {
            break;
        }
        line_no += 1;
        let text = line.trim();
        if text.is_empty() {
            continue;
        }
        if done == header.points {
            return Err(Error::input(
                path,
                format!("line {line_no}"),
                format!("more data lines than the {} points the header declares", header.points),
            ));
        }
        let tokens: Vec<&str> = text.split_whitespace().collect();
        let place = || format!("line {line_no} (point {})", done + 1);
        if tokens.len() != header.tokens {
            return Err(Error::input(
                path,
                place(),
                format!("expected {} values, found {}", header.tokens, tokens.len()),
            ));
        }
        let value = |s: Slot| -> Result<f64> {
            let t = tokens[s.token];
            t.parse::<f64>().map_err(|_| Error::input(path, place(), format!("`{t}` is not a number")))
        };
        let p = [value(header.xyz[0])?, value(header.xyz[1])?, value(header.xyz[2])?];
        let intensity = header.intensity.map(value).transpose()?.unwrap_or(0.0);
        // Ascii PCL prints the packed word as a float (TYPE F) or an integer (U/I).
        let colour = match header.rgb {
            None => 0,
            Some(s) => {
                let v = value(s)?;
                if s.scalar.is_float() { (v as f32).to_bits() } else { v as i64 as u32 }
            }
        };
        out.push((p, intensity, colour));
        done += 1;
    }
    if done < header.points {
        return Err(truncated(path, done, header.points));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> PointCloud {
        let mut c = PointCloud::with_origin([302_000.0, 2_770_000.0, 10.0]);
        c.crs = Some(Crs::from_epsg(3826));
        for i in 0..2500 {
            let f = i as f64 * 0.013;
            c.push_world([302_000.0 + f, 2_770_000.0 - f, 10.0 + 0.001 * i as f64], (i * 37 % 65_536) as u16, None, 2);
        }
        c
    }

    #[test]
    fn binary_round_trip_keeps_origin_crs_and_exact_offsets() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.pcd");
        let c = sample();
        write(&p, &c).unwrap();
        let back = read(&p).unwrap();
        assert_eq!(back.origin, c.origin);
        assert_eq!(back.xyz, c.xyz);
        assert_eq!(back.intensity, c.intensity);
        assert_eq!(back.crs.and_then(|c| c.epsg), Some(3826));
        assert_eq!(back.classification.len(), c.len());
    }

    #[test]
    fn rgb_round_trips_as_pcl_packed_float() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.pcd");
        let mut c = sample();
        // 8-bit colours scaled to 16 bits (what a PCD can hold exactly).
        c.rgb = Some((0..c.len()).map(|i| [(i % 256) as u16 * 257, 255 * 257, ((i * 7) % 256) as u16 * 257]).collect());
        write(&p, &c).unwrap();
        assert!(header_text(&c).contains("FIELDS x y z intensity rgb\nSIZE 4 4 4 4 4\nTYPE F F F F F\n"));
        let back = read(&p).unwrap();
        assert_eq!(back.rgb, c.rgb);
        assert_eq!(back.xyz, c.xyz);
        // Ascii, as PCL writes a PointXYZRGB: the packed word printed as a float, and rgba as U 4.
        let yellow = f32::from_bits(0x00F0_C010);
        let text = format!(
            "VERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 1\nHEIGHT 1\n\
             VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\nDATA ascii\n1 2 3 {yellow:e}\n"
        );
        std::fs::write(&p, text).unwrap();
        assert_eq!(read(&p).unwrap().rgb, Some(vec![[0xF0 * 257, 0xC0 * 257, 0x10 * 257]]));
        let text = "VERSION 0.7\nFIELDS x y z rgba\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH 1\nHEIGHT 1\n\
             POINTS 1\nDATA ascii\n1 2 3 4294967295\n";
        std::fs::write(&p, text).unwrap();
        assert_eq!(read(&p).unwrap().rgb, Some(vec![[65_535; 3]]));
        // No colour field, no colour column.
        write(&p, &sample()).unwrap();
        assert!(read(&p).unwrap().rgb.is_none());
    }

    /// `sample` cut into pieces (one with a shifted origin, one empty), as run writes tiles.
    fn pieces(rgb: bool) -> Vec<PointCloud> {
        let mut whole = sample();
        if rgb {
            whole.rgb = Some(
                (0..whole.len()).map(|i| [(i % 256) as u16 * 257, 3 * 257, ((i * 5) % 256) as u16 * 257]).collect(),
            );
        }
        // A negative zero: `extend` adds 0.0 and writes +0.0; the stream must do the same.
        whole.xyz[3] = [-0.0, 1.5, -0.0];
        let cut = |a: usize, b: usize| whole.select(&(a as u32..b as u32).collect::<Vec<_>>());
        let mut shifted = cut(1000, 2100);
        shifted.rebase([302_010.0, 2_769_990.0, 11.0]);
        vec![cut(0, 1000), cut(1000, 1000), shifted, cut(2100, 2500)]
    }

    #[test]
    fn stream_matches_the_in_memory_writer_byte_for_byte() {
        let dir = tempfile::tempdir().unwrap();
        for rgb in [false, true] {
            let parts = pieces(rgb);
            let mut merged = PointCloud::with_origin(parts[0].origin);
            merged.crs = parts[0].crs.clone();
            let mut stream =
                PcdStream::create(&dir.path().join("s.pcd"), merged.origin, merged.crs.clone(), rgb).unwrap();
            for p in &parts {
                merged.extend(p);
                stream.write(p).unwrap();
            }
            assert_eq!(stream.len(), 2500);
            stream.finish().unwrap();
            write(&dir.path().join("m.pcd"), &merged).unwrap();
            let (s, m) =
                (std::fs::read(dir.path().join("s.pcd")).unwrap(), std::fs::read(dir.path().join("m.pcd")).unwrap());
            assert!(s == m, "streamed and in-memory PCD differ (rgb {rgb})");
            assert_eq!(s.len(), header_text(&merged).len() + 2500 * if rgb { 20 } else { 16 });
            let back = read(&dir.path().join("s.pcd")).unwrap();
            assert_eq!(back.xyz, merged.xyz);
            assert_eq!(back.intensity, merged.intensity);
            assert_eq!(back.origin, merged.origin);
            assert_eq!(back.rgb.is_some(), rgb);
            assert_eq!(back.rgb, merged.rgb);
            // Only the two outputs remain: no body or temporary file.
            let names: Vec<String> = std::fs::read_dir(dir.path())
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            assert_eq!(names.len(), 2, "{names:?}");
        }
    }

    #[test]
    fn stream_empty_refuses_colourless_pieces_and_cleans_up() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("e.pcd");
        PcdStream::create(&p, [1.0, 2.0, 3.0], None, false).unwrap().finish().unwrap();
        let empty = read(&p).unwrap();
        assert!(empty.is_empty() && empty.origin == [1.0, 2.0, 3.0]);
        std::fs::remove_file(&p).unwrap();
        let mut s = PcdStream::create(&p, [0.0; 3], None, true).unwrap();
        assert!(s.write(&sample()).is_err(), "a colourless piece in a coloured stream");
        drop(s);
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0, "an abandoned stream leaves nothing");
    }

    #[test]
    fn header_is_pcl_v07() {
        let text = header_text(&sample());
        let lines: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
        assert_eq!(
            lines,
            [
                "VERSION 0.7",
                "FIELDS x y z intensity",
                "SIZE 4 4 4 4",
                "TYPE F F F F",
                "COUNT 1 1 1 1",
                "WIDTH 2500",
                "HEIGHT 1",
                "VIEWPOINT 0 0 0 1 0 0 0",
                "POINTS 2500",
                "DATA binary"
            ]
        );
        assert!(text.contains("# roadcode origin 302000 2770000 10 EPSG:3826\n"), "{text}");
    }
}
