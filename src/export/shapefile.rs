//! One ESRI shapefile per output layer (`<layer>.shp/.shx/.dbf/.prj/.cpg`): PolylineZ for lane
//! centre lines, PolygonZ for footprints (M = `NO_DATA`, so GDAL reports plain 3-D, not ZM), the
//! candidate attributes in the `.dbf` (names ≤ 10 characters), the CRS WKT in the `.prj` and
//! `UTF-8` in the `.cpg` (the crate writes neither).
//!
//! Every layer is built in memory first, so the `ShapeWriter` and dBase `TableWriter` can each be
//! finalised with their errors checked (the crate's combined `Writer` swallows them in `Drop`),
//! then all parts go to a temporary directory beside the target and are renamed into place, the
//! `.shp` of each layer last: a reader never sees a half-written layer.
use super::{DECIMALS, ReviewFields, candidate_place, validate};
use crate::error::{Error, Result};
use crate::model::{Candidate, Crs, Geometry};
use ::shapefile::dbase::{self, FieldName, FieldWriter, TableWriterBuilder, WritableRecord};
use ::shapefile::{NO_DATA, PointZ, PolygonRing, PolygonZ, PolylineZ, ShapeWriter};
use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};

/// The `.dbf` "last update" date. dBase writers stamp today's date, which would make two runs
/// on different days differ byte-wise; a fixed date (2000-01-01) keeps output reproducible.
const DBF_FIXED_DATE: [u8; 3] = [100, 1, 1];

/// The `.dbf` columns in file order: name, kind. Character widths grow to the longest value
/// (up to dBase's 254); numeric widths are fixed so the schema is the same run to run, and a
/// value that does not fit is an error rather than the silent truncation dBase writers do.
/// `T` is what the value is read from: the candidate, or the review fields of an export.
enum Column<T> {
    Text { name: &'static str, min_width: u8, value: fn(&T) -> &str },
    Number { name: &'static str, width: u8, decimals: u8, value: fn(&T) -> f64 },
}

impl<T> Clone for Column<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Column<T> {}

const D: u8 = DECIMALS as u8;

const COLUMNS: [Column<Candidate>; 16] = [
    Column::Text { name: "id", min_width: 32, value: |c| &c.id },
    Column::Text { name: "class", min_width: 16, value: |c| c.class.as_str() },
    Column::Text { name: "layer", min_width: 32, value: |c| &c.layer },
    Column::Number { name: "confidence", width: 6, decimals: D, value: |c| c.confidence },
    Column::Text { name: "rule", min_width: 48, value: |c| &c.rule },
    Column::Text { name: "standard", min_width: 16, value: |c| &c.standard },
    Column::Number { name: "length", width: 12, decimals: D, value: |c| c.length },
    Column::Number { name: "width", width: 12, decimals: D, value: |c| c.width },
    Column::Number { name: "aspect", width: 12, decimals: D, value: |c| c.aspect },
    Column::Number { name: "heading", width: 8, decimals: D, value: |c| c.heading_deg },
    Column::Number { name: "points", width: 12, decimals: 0, value: |c| c.points as f64 },
    Column::Number { name: "mean_int", width: 12, decimals: D, value: |c| c.mean_intensity },
    Column::Text { name: "style", min_width: 8, value: |c| c.style.as_deref().unwrap_or("") },
    Column::Text { name: "color", min_width: 8, value: |c| c.color.as_deref().unwrap_or("") },
    Column::Number { name: "station", width: 14, decimals: D, value: |c| c.station },
    Column::Number { name: "offset", width: 12, decimals: D, value: |c| c.offset },
];

/// Written before `COLUMNS` by `write_reviewed_layers`: the project's feature id and review status.
const REVIEW_COLUMNS: [Column<ReviewFields>; 4] = [
    Column::Number { name: "fid", width: 12, decimals: 0, value: |r| r.fid as f64 },
    Column::Text { name: "status", min_width: 10, value: |r| &r.status },
    Column::Text { name: "subtype", min_width: 8, value: |r| &r.subtype },
    Column::Text { name: "lane", min_width: 4, value: |r| &r.lane },
];

/// One `.dbf` record: the review columns (exports of a project) then `COLUMNS`.
struct Row<'a>(&'a Candidate, Option<&'a ReviewFields>);

impl WritableRecord for Row<'_> {
    fn write_using<W: std::io::Write>(&self, w: &mut FieldWriter<'_, W>) -> std::result::Result<(), dbase::FieldError> {
        if let Some(r) = self.1 {
            for column in REVIEW_COLUMNS {
                match column {
                    Column::Text { value, .. } => w.write_next_field_value(&value(r))?,
                    Column::Number { value, .. } => w.write_next_field_value(&value(r))?,
                }
            }
        }
        for column in COLUMNS {
            match column {
                Column::Text { value, .. } => w.write_next_field_value(&value(self.0))?,
                Column::Number { value, .. } => w.write_next_field_value(&value(self.0))?,
            }
        }
        Ok(())
    }
}

/// The bytes of one layer's parts.
struct LayerFiles {
    shp: Vec<u8>,
    shx: Vec<u8>,
    dbf: Vec<u8>,
}

/// Writes one shapefile per `Candidate.layer` into `dir` (created if missing) and returns the
/// `.shp` paths in layer-name order. A layer must hold one geometry kind. Without a CRS (or with
/// one that has no WKT) no `.prj` is written, and a stale one from an earlier run is removed.
pub fn write_layers(dir: &Path, candidates: &[Candidate], crs: Option<&Crs>) -> Result<Vec<PathBuf>> {
    let members: Vec<Member> = candidates.iter().enumerate().map(|(i, c)| (i, c, None)).collect();
    write_members(dir, &members, &[], crs)
}

/// `write_layers` for a reviewed map: each feature's `fid` and `status` lead its record, and
/// every layer of `empty_layers` (name, linear) without features is written empty too.
pub fn write_reviewed_layers(
    dir: &Path,
    features: &[(Candidate, ReviewFields)],
    empty_layers: &[(String, bool)],
    crs: Option<&Crs>,
) -> Result<Vec<PathBuf>> {
    let members: Vec<Member> = features.iter().enumerate().map(|(i, (c, r))| (i, c, Some(r))).collect();
    write_members(dir, &members, empty_layers, crs)
}

/// A candidate to write: its index (for errors), itself, and its review fields if any.
type Member<'a> = (usize, &'a Candidate, Option<&'a ReviewFields>);

fn write_members(
    dir: &Path,
    members: &[Member],
    empty_layers: &[(String, bool)],
    crs: Option<&Crs>,
) -> Result<Vec<PathBuf>> {
    let review = members.iter().any(|m| m.2.is_some());
    let mut layers: BTreeMap<&str, Vec<Member>> = BTreeMap::new();
    for &(i, c, r) in members {
        let place = || candidate_place(i, c);
        validate(c).map_err(|m| Error::input(dir, place(), m))?;
        check_layer_name(&c.layer).map_err(|m| Error::input(dir, place(), m))?;
        layers.entry(c.layer.as_str()).or_default().push((i, c, r));
    }
    let mut kinds: BTreeMap<&str, bool> = BTreeMap::new();
    for (name, linear) in empty_layers {
        check_layer_name(name).map_err(|m| Error::input(dir, format!("layer `{name}`"), m))?;
        layers.entry(name.as_str()).or_default();
        kinds.insert(name.as_str(), *linear);
    }
    let built = layers
        .iter()
        .map(|(name, members)| Ok((*name, build_layer(dir, name, members, kinds.get(name).copied(), review)?)))
        .collect::<Result<Vec<_>>>()?;
    let prj = crs.and_then(Crs::wkt_text);

    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    // Unique per process and call, so concurrent exports (threads, tests) never share a staging dir.
    static CALLS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let staging = dir.join(format!(".roadcode-shapefiles.tmp{}-{call}", std::process::id()));
    let _ = std::fs::remove_dir_all(&staging);
    std::fs::create_dir(&staging).map_err(|e| Error::io(&staging, e))?;
    let result = stage_and_publish(dir, &staging, &built, prj.as_deref());
    let _ = std::fs::remove_dir_all(&staging);
    result
}

fn stage_and_publish(
    dir: &Path,
    staging: &Path,
    built: &[(&str, LayerFiles)],
    prj: Option<&str>,
) -> Result<Vec<PathBuf>> {
    let write = |name: String, bytes: &[u8]| -> Result<()> {
        let path = staging.join(name);
        let mut f = std::fs::File::create(&path).map_err(|e| Error::io(&path, e))?;
        std::io::Write::write_all(&mut f, bytes).map_err(|e| Error::io(&path, e))?;
        f.sync_all().map_err(|e| Error::io(&path, e))
    };
    // Stage every part of every layer before touching `dir`.
    for (layer, files) in built {
        write(format!("{layer}.shp"), &files.shp)?;
        write(format!("{layer}.shx"), &files.shx)?;
        write(format!("{layer}.dbf"), &files.dbf)?;
        write(format!("{layer}.cpg"), b"UTF-8")?;
        if let Some(wkt) = prj {
            write(format!("{layer}.prj"), wkt.as_bytes())?;
        }
    }
    let mut out = Vec::with_capacity(built.len());
    for (layer, _) in built {
        let mut parts = vec!["cpg", "dbf", "shx", "shp"];
        if prj.is_some() {
            parts.insert(0, "prj");
        } else {
            let stale = dir.join(format!("{layer}.prj"));
            if stale.exists() {
                std::fs::remove_file(&stale).map_err(|e| Error::io(&stale, e))?;
            }
        }
        for ext in parts {
            let (from, to) = (staging.join(format!("{layer}.{ext}")), dir.join(format!("{layer}.{ext}")));
            std::fs::rename(&from, &to).map_err(|e| Error::io(&to, e))?;
        }
        out.push(dir.join(format!("{layer}.shp")));
    }
    Ok(out)
}

/// Layer names become file stems, so they must be plain, portable names.
fn check_layer_name(name: &str) -> std::result::Result<(), String> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && !name.starts_with(['.', '-'])
        && name.chars().all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-');
    if ok {
        Ok(())
    } else {
        Err(format!("field `layer`: `{name}` is not a usable layer name (1–64 of A–Z, a–z, 0–9, `_`, `-`)"))
    }
}

fn point_z(p: &[f64; 3]) -> PointZ {
    PointZ::new(p[0], p[1], p[2], NO_DATA)
}

/// Builds one layer's files; `linear` gives the shape type of a layer that may be empty, and
/// `review` adds the review columns.
fn build_layer(dir: &Path, layer: &str, members: &[Member], linear: Option<bool>, review: bool) -> Result<LayerFiles> {
    let shp_path = dir.join(format!("{layer}.shp"));
    let dbf_path = dir.join(format!("{layer}.dbf"));
    let (first_index, linear) = match members.first() {
        Some(&(i, c, _)) => (i, matches!(c.geometry, Geometry::LineString(_))),
        None => (0, linear.unwrap_or(false)),
    };
    for &(i, c, _) in members {
        if matches!(c.geometry, Geometry::LineString(_)) != linear {
            return Err(Error::input(
                &shp_path,
                candidate_place(i, c),
                format!(
                    "layer `{layer}` mixes LineString and Polygon geometries (candidate {first_index} is a {}); a shapefile holds one kind",
                    if linear { "LineString" } else { "Polygon" }
                ),
            ));
        }
    }

    let (mut shp, mut shx) = (Cursor::new(Vec::new()), Cursor::new(Vec::new()));
    {
        let mut writer = ShapeWriter::with_shx(&mut shp, &mut shx);
        for &(i, c, _) in members {
            let points: Vec<PointZ> = c.geometry.points().iter().map(point_z).collect();
            let written = if linear {
                writer.write_shape(&PolylineZ::new(points))
            } else {
                writer.write_shape(&PolygonZ::new(PolygonRing::Outer(points)))
            };
            written.map_err(|e| Error::input(&shp_path, candidate_place(i, c), e.to_string()))?;
        }
        writer.finalize().map_err(|e| Error::input(&shp_path, "finalising", e.to_string()))?;
    }
    let (mut shp, mut shx) = (shp.into_inner(), shx.into_inner());
    if members.is_empty() {
        // The crate takes the header's shape type from the first shape, so an empty layer would
        // say "null shape": set PolylineZ (13) / PolygonZ (15) at header offset 32 of both files.
        let kind: i32 = if linear { 13 } else { 15 };
        for bytes in [&mut shp, &mut shx] {
            if bytes.len() >= 36 {
                bytes[32..36].copy_from_slice(&kind.to_le_bytes());
            }
        }
    }

    let mut builder = TableWriterBuilder::new();
    if review {
        let rows: Vec<(usize, &Candidate, &ReviewFields)> =
            members.iter().filter_map(|&(i, c, r)| r.map(|r| (i, c, r))).collect();
        for column in REVIEW_COLUMNS {
            builder = add_column(builder, column, &rows, &dbf_path)?;
        }
    }
    let rows: Vec<(usize, &Candidate, &Candidate)> = members.iter().map(|&(i, c, _)| (i, c, c)).collect();
    for column in COLUMNS {
        builder = add_column(builder, column, &rows, &dbf_path)?;
    }
    let mut dbf = Cursor::new(Vec::new());
    {
        let mut table = builder.build_with_dest(&mut dbf);
        for &(i, c, r) in members {
            table
                .write_record(&Row(c, r))
                .map_err(|e| Error::input(&dbf_path, candidate_place(i, c), e.to_string()))?;
        }
        table.finalize().map_err(|e| Error::input(&dbf_path, "finalising", e.to_string()))?;
    }
    let mut dbf = dbf.into_inner();
    dbf[1..4].copy_from_slice(&DBF_FIXED_DATE);
    Ok(LayerFiles { shp, shx, dbf })
}

/// Adds one `.dbf` column sized for `rows` (index and candidate for errors, the value source).
fn add_column<T>(
    builder: TableWriterBuilder,
    column: Column<T>,
    rows: &[(usize, &Candidate, &T)],
    dbf_path: &Path,
) -> Result<TableWriterBuilder> {
    Ok(match column {
        Column::Text { name, min_width, value } => {
            if let Some(&(i, c, v)) = rows.iter().find(|(_, _, v)| value(v).len() > 254) {
                return Err(Error::input(
                    dbf_path,
                    candidate_place(i, c),
                    format!("field `{name}` is {} bytes; dBase text fields hold at most 254", value(v).len()),
                ));
            }
            let longest = rows.iter().map(|(_, _, v)| value(v).len()).max().unwrap_or(0);
            builder.add_character_field(field_name(name), (longest as u8).max(min_width))
        }
        Column::Number { name, width, decimals, value } => {
            for &(i, c, v) in rows {
                let text = format!("{:.*}", decimals as usize, value(v));
                if text.len() > width as usize {
                    return Err(Error::input(
                        dbf_path,
                        candidate_place(i, c),
                        format!("field `{name}` value {text} does not fit the column width {width}"),
                    ));
                }
            }
            builder.add_numeric_field(field_name(name), width, decimals)
        }
    })
}

fn field_name(name: &'static str) -> FieldName {
    // The names are constants of at most 10 ASCII characters, which dBase always accepts.
    FieldName::try_from(name).expect("dBase field names in COLUMNS are valid")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn column_names_fit_dbase() {
        let names = COLUMNS.iter().map(|c| match c {
            Column::Text { name, .. } | Column::Number { name, .. } => *name,
        });
        let review = REVIEW_COLUMNS.iter().map(|c| match c {
            Column::Text { name, .. } | Column::Number { name, .. } => *name,
        });
        for name in names.chain(review) {
            assert!(name.len() <= 10, "{name}");
            let _ = field_name(name);
        }
    }

    #[test]
    fn layer_names_must_be_plain() {
        assert!(check_layer_name("lane_lines").is_ok());
        for bad in ["", "../x", "a/b", ".hidden", "a b"] {
            assert!(check_layer_name(bad).is_err(), "{bad}");
        }
    }
}
