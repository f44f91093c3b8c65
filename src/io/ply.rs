//! PLY (Stanford polygon format) reading and writing, for point clouds handed out as PLY
//! (CloudCompare exports, the NPM3D / Paris-Lille-3D MLS data).
//!
//! Reading: `format ascii`, `binary_little_endian` and `binary_big_endian` 1.0; every scalar
//! type and its sized alias (`uchar`/`uint8` … `double`/`float64`); `comment` and `obj_info`
//! lines. Only the `vertex` element is kept: elements before it are skipped (lists included),
//! reading stops after it (faces, edges). Its `x`, `y`, `z` are required (float or double, kept
//! in `f64` until they are made relative to the local origin); `intensity` (or `reflectance`,
//! `scalar_intensity`, `scalar_reflectance`, any case) fills the intensity: floats all within
//! [0, 1] are normalised values and are scaled to 16 bits, anything else is rounded and clamped
//! to `u16`. `red`/`green`/`blue` fill the colour (8-bit types scaled by 257 to the LAS 16-bit
//! range). `classification` is taken as ASPRS codes; `class` and `label` are a dataset's own
//! labelling (Paris-Lille-3D's classes are not ASPRS codes), so they go to `label`, not to
//! `classification`. PLY has no CRS: the cloud's CRS is `None`.
//!
//! The local origin is the first point floored to a metre (PLY has no header bounds), unless
//! the file carries our own `comment roadcode origin X Y Z`, which other tools ignore and which
//! makes our round trips bit-exact. Non-finite coordinates are an error naming the vertex
//! (unlike PCD, PLY has no "invalid point" convention).
//!
//! Writing: binary little endian, `x y z` double (absolute coordinates, so any viewer shows
//! the survey where it is), `intensity` ushort, `classification` uchar (so `step ground -o
//! x.ply` keeps its result) and `red green blue` uchar for a coloured cloud.
use super::header_err;
use crate::error::{Error, Result};
use crate::model::PointCloud;
use crate::model::cloud::class;
use std::io::{BufRead, BufReader, Read, Seek, Write};
use std::path::Path;

/// Vertices decoded per batch in the fixed-record binary path.
const CHUNK: usize = 1 << 16;
/// Longest header line, and the largest header, accepted: a binary file that is not a PLY must
/// not be slurped looking for `end_header`.
const MAX_HEADER: usize = 1 << 20;
/// Marker of our origin comment.
const ORIGIN_TAG: &str = "roadcode origin";
/// Property names read as intensity, in order of preference (compared ignoring case).
const INTENSITY_NAMES: [&str; 4] = ["intensity", "reflectance", "scalar_intensity", "scalar_reflectance"];

/// A PLY scalar type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Scalar> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
    fn is_float(self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }
    /// Decodes one value from the start of `b` (at least `size()` bytes).
    fn decode(self, b: &[u8], big: bool) -> f64 {
        macro_rules! num {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                (if big { <$t>::from_be_bytes(a) } else { <$t>::from_le_bytes(a) }) as f64
            }};
        }
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => num!(i16, 2),
            Scalar::U16 => num!(u16, 2),
            Scalar::I32 => num!(i32, 4),
            Scalar::U32 => num!(u32, 4),
            Scalar::F32 => num!(f32, 4),
            Scalar::F64 => num!(f64, 8),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Kind {
    Scalar(Scalar),
    /// `property list COUNT_TYPE ITEM_TYPE name`.
    List(Scalar, Scalar),
}

#[derive(Debug, Clone)]
struct Property {
    name: String,
    kind: Kind,
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: u64,
    /// Header line of the `element` statement (for errors about the count).
    line: usize,
    properties: Vec<Property>,
}

impl Element {
    /// Bytes per instance in a binary body, or `None` when a list makes it variable.
    fn record_bytes(&self) -> Option<usize> {
        self.properties.iter().map(|p| if let Kind::Scalar(s) = p.kind { Some(s.size()) } else { None }).sum()
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Ascii,
    BinaryLe,
    BinaryBe,
}

impl Format {
    fn name(self) -> &'static str {
        match self {
            Format::Ascii => "ascii",
            Format::BinaryLe => "binary_little_endian",
            Format::BinaryBe => "binary_big_endian",
        }
    }
}

#[derive(Debug)]
struct Header {
    format: Format,
    elements: Vec<Element>,
    origin: Option<[f64; 3]>,
    comments: Vec<String>,
    /// Line number of `end_header`.
    end_line: usize,
}

/// Reads the header through `end_header`, leaving `reader` at the first body byte.
fn read_header(path: &Path, reader: &mut impl BufRead) -> Result<Header> {
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    let (mut origin, mut comments) = (None, Vec::new());
    let (mut line_no, mut total) = (0usize, 0usize);
    let mut raw = Vec::new();
    loop {
        let (n, overlong) = super::read_header_line(path, reader, &mut raw)?;
        line_no += 1;
        total += n;
        if n == 0 {
            let what =
                if line_no == 1 { "the file is empty (not a PLY file)" } else { "file ends before `end_header`" };
            return Err(header_err(path, line_no, what));
        }
        if overlong || total > MAX_HEADER {
            return Err(header_err(path, line_no, "no `end_header` within the first 1 MiB (not a PLY file?)"));
        }
        let Ok(text) = std::str::from_utf8(&raw) else {
            let what = if line_no == 1 { "not a PLY file (no `ply` magic line)" } else { "header text is not UTF-8" };
            return Err(header_err(path, line_no, what));
        };
        let line = text.trim();
        if line_no == 1 {
            if line != "ply" {
                return Err(header_err(path, 1, "not a PLY file (the first line must be `ply`)"));
            }
            continue;
        }
        let mut words = line.split_whitespace();
        let keyword = words.next().unwrap_or_default();
        let args: Vec<&str> = words.collect();
        match keyword {
            "" => {}
            "comment" | "obj_info" => {
                let rest = line[keyword.len()..].trim();
                if keyword == "comment"
                    && let Some(o) = rest.strip_prefix(ORIGIN_TAG)
                {
                    origin = Some(parse_origin(o).map_err(|m| header_err(path, line_no, m))?);
                } else {
                    comments.push(rest.to_string());
                }
            }
            "format" => {
                let f = match args.as_slice() {
                    ["ascii", v] if *v == "1.0" => Format::Ascii,
                    ["binary_little_endian", v] if *v == "1.0" => Format::BinaryLe,
                    ["binary_big_endian", v] if *v == "1.0" => Format::BinaryBe,
                    _ => {
                        return Err(header_err(
                            path,
                            line_no,
                            format!(
                                "unknown format `{}` (expected ascii, binary_little_endian or binary_big_endian 1.0)",
                                args.join(" ")
                            ),
                        ));
                    }
                };
                format = Some(f);
            }
            "element" => {
                let [name, count] = args.as_slice() else {
                    return Err(header_err(path, line_no, "expected `element NAME COUNT`"));
                };
                let count = count.parse::<u64>().map_err(|_| {
                    header_err(path, line_no, format!("element `{name}`: count `{count}` is not a whole number"))
                })?;
                elements.push(Element { name: name.to_string(), count, line: line_no, properties: Vec::new() });
            }
            "property" => {
                let Some(element) = elements.last_mut() else {
                    return Err(header_err(path, line_no, "`property` before any `element`"));
                };
                let ty = |t: &str| {
                    Scalar::parse(t).ok_or_else(|| header_err(path, line_no, format!("unknown property type `{t}`")))
                };
                let property = match args.as_slice() {
                    ["list", count, item, name] => {
                        let count = ty(count)?;
                        if count.is_float() {
                            return Err(header_err(path, line_no, "a list count must be an integer type"));
                        }
                        Property { name: name.to_string(), kind: Kind::List(count, ty(item)?) }
                    }
                    [t, name] if *t != "list" => Property { name: name.to_string(), kind: Kind::Scalar(ty(t)?) },
                    _ => {
                        return Err(header_err(
                            path,
                            line_no,
                            "expected `property TYPE NAME` or `property list COUNT_TYPE ITEM_TYPE NAME`",
                        ));
                    }
                };
                element.properties.push(property);
            }
            "end_header" => {
                let format = format.ok_or_else(|| header_err(path, line_no, "the header has no `format` line"))?;
                return Ok(Header { format, elements, origin, comments, end_line: line_no });
            }
            other => return Err(header_err(path, line_no, format!("unknown header keyword `{other}`"))),
        }
    }
}

fn parse_origin(rest: &str) -> std::result::Result<[f64; 3], String> {
    let words: Vec<&str> = rest.split_whitespace().collect();
    if words.len() != 3 {
        return Err(format!("`comment {ORIGIN_TAG}` takes X Y Z"));
    }
    let origin = super::parse_origin_xyz(&words)?;
    Ok(origin)
}

/// Where the vertex properties we use sit.
#[derive(Debug, Clone, Copy)]
struct Slot {
    scalar: Scalar,
    /// Index among the element's properties (the ascii token for list-free elements).
    index: usize,
    /// Byte offset in a fixed binary record.
    offset: usize,
}

#[derive(Debug)]
struct Layout {
    xyz: [Slot; 3],
    intensity: Option<Slot>,
    rgb: Option<[Slot; 3]>,
    classification: Option<Slot>,
    label: Option<Slot>,
}

fn layout(path: &Path, vertex: &Element) -> Result<Layout> {
    let mut offset = 0;
    let mut slots = Vec::with_capacity(vertex.properties.len());
    for (index, p) in vertex.properties.iter().enumerate() {
        match p.kind {
            Kind::Scalar(scalar) => {
                slots.push((p.name.as_str(), Some(Slot { scalar, index, offset })));
                offset += scalar.size();
            }
            // Offsets after a list are meaningless; the variable-record path walks properties.
            Kind::List(..) => slots.push((p.name.as_str(), None)),
        }
    }
    let find = |name: &str| slots.iter().find(|(n, _)| n.eq_ignore_ascii_case(name)).and_then(|(_, s)| *s);
    let axis = |axis: &str| {
        find(axis).ok_or_else(|| {
            header_err(
                path,
                vertex.line,
                format!("element `vertex` has no scalar property `{axis}` (x, y and z are required)"),
            )
        })
    };
    let (x, y, z) = (axis("x")?, axis("y")?, axis("z")?);
    let rgb = match (find("red"), find("green"), find("blue")) {
        (Some(r), Some(g), Some(b)) => Some([r, g, b]),
        _ => None,
    };
    Ok(Layout {
        xyz: [x, y, z],
        intensity: INTENSITY_NAMES.iter().find_map(|n| find(n)),
        rgb,
        classification: find("classification"),
        label: find("class").or_else(|| find("label")),
    })
}

/// What a PLY header says, plus the bounds of its vertices (PLY has no header bounds, so
/// `info` reads the points).
#[derive(Debug, Clone, serde::Serialize)]
pub struct PlyInfo {
    pub format: String,
    pub points: u64,
    /// The vertex properties, as `TYPE NAME` (lists as `list COUNT ITEM NAME`).
    pub fields: Vec<String>,
    /// The other elements and their counts (faces, edges…), which are not read.
    pub other_elements: Vec<(String, u64)>,
    pub comments: Vec<String>,
    pub min: [f64; 3],
    pub max: [f64; 3],
}

fn type_name(s: Scalar) -> &'static str {
    match s {
        Scalar::I8 => "char",
        Scalar::U8 => "uchar",
        Scalar::I16 => "short",
        Scalar::U16 => "ushort",
        Scalar::I32 => "int",
        Scalar::U32 => "uint",
        Scalar::F32 => "float",
        Scalar::F64 => "double",
    }
}

/// Header summary and vertex bounds of a PLY file.
pub fn info(path: &Path) -> Result<PlyInfo> {
    let (header, cloud) = read_with_header(path)?;
    let vertex = header.elements.iter().find(|e| e.name == "vertex");
    let fields = vertex
        .map(|v| {
            v.properties
                .iter()
                .map(|p| match p.kind {
                    Kind::Scalar(s) => format!("{} {}", type_name(s), p.name),
                    Kind::List(c, i) => format!("list {} {} {}", type_name(c), type_name(i), p.name),
                })
                .collect()
        })
        .unwrap_or_default();
    let (lo, hi) = cloud.bounds().unwrap_or(([0.0; 3], [0.0; 3]));
    let world = |p: [f32; 3]| [0, 1, 2].map(|k| cloud.origin[k] + p[k] as f64);
    Ok(PlyInfo {
        format: format!("{} 1.0", header.format.name()),
        points: cloud.len() as u64,
        fields,
        other_elements: header
            .elements
            .iter()
            .filter(|e| e.name != "vertex")
            .map(|e| (e.name.clone(), e.count))
            .collect(),
        comments: header.comments.clone(),
        min: world(lo),
        max: world(hi),
    })
}

/// Reads the vertices of an ascii or binary PLY file.
pub fn read(path: &Path) -> Result<PointCloud> {
    read_with_header(path).map(|(_, cloud)| cloud)
}

/// Decoded vertex columns before they become the cloud.
struct Assembler {
    cloud: PointCloud,
    origin_set: bool,
    intensity: Vec<f64>,
    rgb: Option<Vec<[u16; 3]>>,
    rgb_scale: [f64; 3],
}

impl Assembler {
    fn new(header: &Header, layout: &Layout, reserve: usize) -> Self {
        let mut cloud = PointCloud::with_origin(header.origin.unwrap_or([0.0; 3]));
        cloud.xyz.reserve_exact(reserve);
        cloud.classification.reserve_exact(reserve);
        let eight_bit = |s: Slot| if s.scalar.size() == 1 { 257.0 } else { 1.0 };
        Assembler {
            cloud,
            origin_set: header.origin.is_some(),
            intensity: Vec::with_capacity(if layout.intensity.is_some() { reserve } else { 0 }),
            rgb: layout.rgb.map(|_| Vec::with_capacity(reserve)),
            rgb_scale: layout.rgb.map_or([1.0; 3], |c| c.map(eight_bit)),
        }
    }

    /// Adds vertex `k` (0-based) from its property values (`value(slot)`).
    fn push(&mut self, path: &Path, k: u64, layout: &Layout, value: impl Fn(Slot) -> f64) -> Result<()> {
        let p = layout.xyz.map(&value);
        if !p.iter().all(|v| v.is_finite()) {
            return Err(Error::input(path, format!("vertex {}", k + 1), "coordinate is not finite"));
        }
        if !self.origin_set {
            // No header bounds in PLY: the first point, floored to a metre, keeps f32 offsets small.
            self.cloud.origin = p.map(f64::floor);
            self.origin_set = true;
        }
        let o = self.cloud.origin;
        self.cloud.xyz.push([(p[0] - o[0]) as f32, (p[1] - o[1]) as f32, (p[2] - o[2]) as f32]);
        if let Some(s) = layout.intensity {
            self.intensity.push(value(s));
        }
        if let (Some(c), Some(out)) = (layout.rgb, self.rgb.as_mut()) {
            let scale = self.rgb_scale;
            out.push([0, 1, 2].map(|i| to_u16(value(c[i]) * scale[i])));
        }
        let class = layout.classification.map_or(class::UNCLASSIFIED, |s| value(s).round().clamp(0.0, 255.0) as u8);
        self.cloud.classification.push(class);
        if let Some(s) = layout.label {
            let v = value(s);
            self.cloud.label.push(if v.is_finite() { v.round().clamp(0.0, u32::MAX as f64) as u32 } else { 0 });
        }
        Ok(())
    }

    fn finish(mut self, layout: &Layout) -> PointCloud {
        let n = self.cloud.xyz.len();
        self.cloud.intensity = match layout.intensity {
            None => vec![0; n],
            Some(s) => {
                let normalised = s.scalar.is_float() && self.intensity.iter().all(|v| (0.0..=1.0).contains(v));
                let scale = if normalised { u16::MAX as f64 } else { 1.0 };
                self.intensity.iter().map(|v| to_u16(v * scale)).collect()
            }
        };
        self.cloud.rgb = self.rgb;
        self.cloud
    }
}

fn to_u16(v: f64) -> u16 {
    if v.is_finite() { v.round().clamp(0.0, u16::MAX as f64) as u16 } else { 0 }
}

fn read_with_header(path: &Path) -> Result<(Header, PointCloud)> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let file_len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let mut reader = BufReader::with_capacity(1 << 20, file);
    let header = read_header(path, &mut reader)?;
    let Some(vertex_index) = header.elements.iter().position(|e| e.name == "vertex") else {
        return Err(header_err(path, header.end_line, "the header has no `element vertex`"));
    };
    let vertex = &header.elements[vertex_index];
    let layout = layout(path, vertex)?;
    // The header is buffered; the body starts at the file position minus what is buffered.
    let body_start = reader.stream_position().map_err(|e| Error::io(path, e))?;
    let body = file_len.saturating_sub(body_start);
    check_count(path, &header, vertex_index, body)?;
    // `check_count` bounds the count by the body size, so this reservation is honest.
    let mut out = Assembler::new(&header, &layout, vertex.count as usize);
    let big = header.format == Format::BinaryBe;
    for element in &header.elements[..vertex_index] {
        skip_element(path, &mut reader, header.format, element)?;
    }
    match (header.format, vertex.record_bytes()) {
        (Format::Ascii, _) => read_ascii(path, &mut reader, &header, vertex, &layout, &mut out)?,
        (_, Some(record)) => read_fixed(path, &mut reader, big, vertex, record, &layout, &mut out)?,
        (_, None) => read_variable(path, &mut reader, big, vertex, &layout, &mut out)?,
    }
    // Elements after the vertices (faces…) are not needed: reading stops here.
    let cloud = out.finish(&layout);
    Ok((header, cloud))
}

/// Rejects a vertex count the file cannot hold before anything is allocated for it.
fn check_count(path: &Path, header: &Header, vertex_index: usize, body: u64) -> Result<()> {
    let vertex = &header.elements[vertex_index];
    let needed = match header.format {
        // The shortest ascii vertex is one digit and one separator per property.
        Format::Ascii => vertex.count.saturating_mul(2 * vertex.properties.len() as u64),
        _ => {
            let before: Option<u64> = header.elements[..vertex_index]
                .iter()
                .map(|e| e.record_bytes().map(|r| e.count.saturating_mul(r as u64)))
                .sum();
            // A list needs at least its count; the lower bound still catches absurd counts.
            let min_record = |e: &Element| -> u64 {
                e.properties
                    .iter()
                    .map(|p| match p.kind {
                        Kind::Scalar(s) | Kind::List(s, _) => s.size() as u64,
                    })
                    .sum()
            };
            before.unwrap_or(0).saturating_add(vertex.count.saturating_mul(min_record(vertex)))
        }
    };
    if needed > body {
        return Err(header_err(
            path,
            vertex.line,
            format!(
                "element vertex declares {} vertices, which need at least {needed} bytes, but only {body} follow the header (truncated, or a wrong count)",
                vertex.count
            ),
        ));
    }
    Ok(())
}

fn truncated(path: &Path, done: u64, total: u64) -> Error {
    Error::input(
        path,
        format!("vertex {}", done + 1),
        format!("data ends after {done} of the {total} vertices the header declares (truncated?)"),
    )
}

/// Fills `buf` as far as the file allows; returns the bytes read (short only at the end of file).
fn fill(path: &Path, reader: &mut impl Read, buf: &mut [u8]) -> Result<usize> {
    let mut filled = 0;
    while filled < buf.len() {
        match reader.read(&mut buf[filled..]) {
            Ok(0) => break,
            Ok(k) => filled += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(Error::io(path, e)),
        }
    }
    Ok(filled)
}

fn read_fixed(
    path: &Path,
    reader: &mut impl Read,
    big: bool,
    vertex: &Element,
    record: usize,
    layout: &Layout,
    out: &mut Assembler,
) -> Result<()> {
    if record == 0 {
        return Err(header_err(path, vertex.line, "the vertex record has zero bytes"));
    }
    let mut buffer = Vec::new();
    let mut done = 0u64;
    while done < vertex.count {
        let n = (CHUNK as u64).min(vertex.count - done) as usize;
        buffer.resize(n * record, 0);
        let got = fill(path, reader, &mut buffer)?;
        if got < buffer.len() {
            // Only a file that shrank since `check_count` gets here; name the first missing vertex.
            return Err(truncated(path, done + (got / record) as u64, vertex.count));
        }
        for (i, r) in buffer.chunks_exact(record).enumerate() {
            out.push(path, done + i as u64, layout, |s| s.scalar.decode(&r[s.offset..], big))?;
        }
        done += n as u64;
    }
    Ok(())
}

/// One instance of an element with lists, read property by property; returns the scalar
/// values (lists' entries are skipped, their slot holds NaN).
fn read_instance(
    path: &Path,
    reader: &mut impl Read,
    big: bool,
    element: &Element,
    values: &mut Vec<f64>,
) -> Result<bool> {
    values.clear();
    let mut b = [0u8; 8];
    for p in &element.properties {
        match p.kind {
            Kind::Scalar(s) => {
                if fill(path, reader, &mut b[..s.size()])? < s.size() {
                    return Ok(false);
                }
                values.push(s.decode(&b, big));
            }
            Kind::List(c, item) => {
                if fill(path, reader, &mut b[..c.size()])? < c.size() {
                    return Ok(false);
                }
                let n = c.decode(&b, big);
                if n < 0.0 {
                    return Err(Error::input(
                        path,
                        element.name.clone(),
                        format!("list `{}` has a negative count", p.name),
                    ));
                }
                let skip = n as u64 * item.size() as u64;
                let copied = std::io::copy(&mut reader.by_ref().take(skip), &mut std::io::sink())
                    .map_err(|e| Error::io(path, e))?;
                if copied < skip {
                    return Ok(false);
                }
                values.push(f64::NAN);
            }
        }
    }
    Ok(true)
}

fn read_variable(
    path: &Path,
    reader: &mut impl Read,
    big: bool,
    vertex: &Element,
    layout: &Layout,
    out: &mut Assembler,
) -> Result<()> {
    let mut values = Vec::new();
    for k in 0..vertex.count {
        if !read_instance(path, reader, big, vertex, &mut values)? {
            return Err(truncated(path, k, vertex.count));
        }
        out.push(path, k, layout, |s| values[s.index])?;
    }
    Ok(())
}

/// Skips an element that precedes the vertices.
fn skip_element(path: &Path, reader: &mut impl BufRead, format: Format, element: &Element) -> Result<()> {
    let short = || {
        Error::input(
            path,
            format!("element {}", element.name),
            format!(
                "data ends inside the {} `{}` elements before the vertices (truncated?)",
                element.count, element.name
            ),
        )
    };
    match (format, element.record_bytes()) {
        (Format::Ascii, _) => {
            let mut line = Vec::new();
            let mut k = 0;
            while k < element.count {
                line.clear();
                if reader.read_until(b'\n', &mut line).map_err(|e| Error::io(path, e))? == 0 {
                    return Err(short());
                }
                if !line.iter().all(u8::is_ascii_whitespace) {
                    k += 1;
                }
            }
        }
        (_, Some(record)) => {
            let skip = element.count.saturating_mul(record as u64);
            let copied =
                std::io::copy(&mut reader.by_ref().take(skip), &mut std::io::sink()).map_err(|e| Error::io(path, e))?;
            if copied < skip {
                return Err(short());
            }
        }
        (_, None) => {
            let mut values = Vec::new();
            for _ in 0..element.count {
                if !read_instance(path, reader, format == Format::BinaryBe, element, &mut values)? {
                    return Err(short());
                }
            }
        }
    }
    Ok(())
}

fn read_ascii(
    path: &Path,
    reader: &mut impl BufRead,
    header: &Header,
    vertex: &Element,
    layout: &Layout,
    out: &mut Assembler,
) -> Result<()> {
    let mut line = String::new();
    let mut values = Vec::with_capacity(vertex.properties.len());
    let mut line_no = header.end_line;
    let mut k = 0u64;
    while k < vertex.count {
        line.clear();
        let n = reader.read_line(&mut line).map_err(|e| match e.kind() {
            std::io::ErrorKind::InvalidData => {
                Error::input(path, format!("vertex {}", k + 1), format!("line {} is not UTF-8 text", line_no + 1))
            }
            _ => Error::io(path, e),
        })?;
        if n == 0 {
            return Err(truncated(path, k, vertex.count));
        }
        line_no += 1;
        let mut tokens = line.split_whitespace().peekable();
        if tokens.peek().is_none() {
            continue;
        }
        let place = || format!("vertex {} (line {line_no})", k + 1);
        let mut next = |what: &str| -> Result<f64> {
            let t = tokens
                .next()
                .ok_or_else(|| Error::input(path, place(), format!("the line ends before property `{what}`")))?;
            t.parse::<f64>()
                .map_err(|_| Error::input(path, place(), format!("property `{what}`: `{t}` is not a number")))
        };
        values.clear();
        for p in &vertex.properties {
            match p.kind {
                Kind::Scalar(_) => values.push(next(&p.name)?),
                Kind::List(..) => {
                    let n = next(&p.name)?;
                    for _ in 0..(n.max(0.0) as u64) {
                        next(&p.name)?;
                    }
                    values.push(f64::NAN);
                }
            }
        }
        if tokens.next().is_some() {
            return Err(Error::input(
                path,
                place(),
                format!("more values than the {} vertex properties", vertex.properties.len()),
            ));
        }
        out.push(path, k, layout, |s| values[s.index])?;
        k += 1;
    }
    Ok(())
}

/// Writes `cloud` as binary little-endian PLY, atomically.
pub fn write(path: &Path, cloud: &PointCloud) -> Result<()> {
    let n = cloud.len();
    if cloud.intensity.len() != n || cloud.classification.len() != n {
        return Err(Error::usage(format!(
            "{}: the cloud has {n} points but {} intensities and {} classes",
            path.display(),
            cloud.intensity.len(),
            cloud.classification.len()
        )));
    }
    let rgb = cloud.rgb.as_deref().filter(|_| cloud.has_rgb());
    let [ox, oy, oz] = cloud.origin;
    let colour = if rgb.is_some() { "property uchar red\nproperty uchar green\nproperty uchar blue\n" } else { "" };
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by roadcode\ncomment {ORIGIN_TAG} {ox} {oy} {oz}\n\
         element vertex {n}\nproperty double x\nproperty double y\nproperty double z\n\
         property ushort intensity\nproperty uchar classification\n{colour}end_header\n"
    );
    let eight = |v: u16| ((v as u32 * 255 + 32_767) / 65_535) as u8;
    crate::util::with_atomic(path, |tmp| {
        let file = std::fs::File::create(tmp).map_err(|e| Error::io(tmp, e))?;
        let mut w = std::io::BufWriter::with_capacity(1 << 20, file);
        w.write_all(header.as_bytes()).map_err(|e| Error::io(tmp, e))?;
        let mut record = Vec::with_capacity(30);
        for i in 0..n {
            record.clear();
            for v in cloud.world(i) {
                record.extend_from_slice(&v.to_le_bytes());
            }
            record.extend_from_slice(&cloud.intensity[i].to_le_bytes());
            record.push(cloud.classification[i]);
            if let Some(c) = rgb {
                record.extend(c[i].map(eight));
            }
            w.write_all(&record).map_err(|e| Error::io(tmp, e))?;
        }
        let file = w.into_inner().map_err(|e| Error::io(tmp, e.into_error()))?;
        file.sync_all().map_err(|e| Error::io(tmp, e))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_bytes(dir: &Path, name: &str, bytes: &[u8]) -> std::path::PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    }

    fn place(e: Error) -> String {
        match e {
            Error::Input { place, .. } => place,
            other => panic!("expected an input error, got {other}"),
        }
    }

    #[test]
    fn ascii_with_faces_aliases_and_fields() {
        let dir = tempfile::tempdir().unwrap();
        let text = "ply\r\nformat ascii 1.0\ncomment made by hand\nobj_info test\nelement vertex 3\n\
            property float64 x\nproperty float64 y\nproperty float64 z\nproperty float scalar_Intensity\n\
            property uint8 red\nproperty uchar green\nproperty uchar blue\nproperty int class\n\
            element face 1\nproperty list uchar int vertex_indices\nend_header\n\
            651000.125 6862000.5 40.25 0.5 255 0 10 7\n\n651001 6862001 41 1 0 128 0 -3\n651002 6862002 42 0 1 2 3 9\n3 0 1 2\n";
        let p = write_bytes(dir.path(), "a.ply", text.as_bytes());
        let c = read(&p).unwrap();
        assert_eq!(c.len(), 3);
        assert_eq!(c.origin, [651000.0, 6862000.0, 40.0]);
        assert_eq!(c.world(0), [651000.125, 6862000.5, 40.25]);
        assert_eq!(c.intensity, vec![32768, 65535, 0]);
        assert_eq!(c.rgb.as_ref().unwrap()[0], [65535, 0, 2570]);
        assert_eq!(c.label, vec![7, 0, 9]);
        assert_eq!(c.classification, vec![class::UNCLASSIFIED; 3]);
        assert!(c.crs.is_none());
        let i = info(&p).unwrap();
        assert_eq!(i.points, 3);
        assert_eq!(i.other_elements, vec![("face".to_string(), 1)]);
        assert_eq!(i.max, [651002.0, 6862002.0, 42.0]);
    }

    #[test]
    fn big_endian_with_a_list_before_and_in_the_vertices() {
        let dir = tempfile::tempdir().unwrap();
        let mut b = b"ply\nformat binary_big_endian 1.0\nelement camera 1\nproperty list uchar float k\n\
            element vertex 2\nproperty short intensity\nproperty list uchar uint extra\nproperty double x\n\
            property double y\nproperty double z\nend_header\n"
            .to_vec();
        b.push(2);
        b.extend_from_slice(&1.0f32.to_be_bytes());
        b.extend_from_slice(&2.0f32.to_be_bytes());
        for (k, v) in [(-5i16, 1.5f64), (300, 2.5)] {
            b.extend_from_slice(&k.to_be_bytes());
            b.push(1);
            b.extend_from_slice(&9u32.to_be_bytes());
            for d in [v, -v, 10.0 * v] {
                b.extend_from_slice(&d.to_be_bytes());
            }
        }
        let p = write_bytes(dir.path(), "b.ply", &b);
        let c = read(&p).unwrap();
        assert_eq!(c.intensity, vec![0, 300]);
        assert_eq!(c.world(1), [2.5, -2.5, 25.0]);
        // Cut inside the second vertex.
        let p = write_bytes(dir.path(), "cut.ply", &b[..b.len() - 4]);
        assert_eq!(place(read(&p).unwrap_err()), "vertex 2");
    }

    #[test]
    fn writer_round_trips_bit_exact() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = PointCloud::with_origin([302_000.0, 2_770_000.0, 10.0]);
        for i in 0..1000 {
            let f = i as f64 * 0.013;
            c.push_world_rgb(
                [302_000.3 + f, 2_770_000.0 - f, 10.0 + 0.001 * i as f64],
                i as u16 * 7,
                None,
                2,
                [(i % 256) as u16 * 257, 0, 65535],
            );
        }
        let p = dir.path().join("w.ply");
        write(&p, &c).unwrap();
        let back = read(&p).unwrap();
        assert_eq!(back.origin, c.origin);
        assert_eq!(back.xyz, c.xyz);
        assert_eq!(back.intensity, c.intensity);
        assert_eq!(back.classification, c.classification);
        assert_eq!(back.rgb, c.rgb);
    }

    #[test]
    fn bad_headers_name_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let cases: [(&str, &str); 7] = [
            ("PLY\nformat ascii 1.0\nend_header\n", "header line 1"),
            ("ply\nformat binary_middle_endian 1.0\nend_header\n", "header line 2"),
            (
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n0 0\n",
                "header line 3",
            ),
            ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nend_header\n", "header line 4"),
            (
                "ply\nformat ascii 1.0\nelement vertex 99\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n",
                "header line 3",
            ),
            (
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\nnan 2 3\n",
                "vertex 1",
            ),
            (
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n",
                "header line 7",
            ),
        ];
        for (text, want) in cases {
            let p = write_bytes(dir.path(), "bad.ply", text.as_bytes());
            assert_eq!(place(read(&p).unwrap_err()), want, "{text}");
        }
        // A binary count far beyond the file.
        let p = write_bytes(
            dir.path(),
            "huge.ply",
            b"ply\nformat binary_little_endian 1.0\nelement vertex 18446744073709551615\nproperty double x\nproperty double y\nproperty double z\nend_header\n",
        );
        assert_eq!(place(read(&p).unwrap_err()), "header line 3");
    }
}
