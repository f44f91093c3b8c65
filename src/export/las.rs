//! The full-resolution classified cloud as LAS/LAZ (LAS 1.4, point format 6) with a
//! Classification Lookup VLR (LAS 1.4 R15 §2.6.3: user `LASF_Spec`, record 0, 256 entries of
//! `{u8 class, char[15] description}`), so viewers show what the user classes ≥ 64 mean.
use crate::error::{Error, Result};
use crate::model::cloud::class;
use crate::model::{MarkingClass, PointCloud};
use std::path::Path;

/// Registered user id and record id of the Classification Lookup VLR.
pub const LOOKUP_USER_ID: &str = "LASF_Spec";
pub const LOOKUP_RECORD_ID: u16 = 0;
/// Bytes of one lookup entry and of its description.
const ENTRY_BYTES: usize = 16;
const DESCRIPTION_BYTES: usize = ENTRY_BYTES - 1;

/// The classification codes roadcode writes, with the description put in the lookup VLR.
/// Marking classes use their public ids (`lane_line`, …) so LAS classes and GeoJSON `class`
/// values read the same.
pub fn class_table() -> Vec<(u8, &'static str)> {
    let mut table =
        vec![(class::UNCLASSIFIED, "unclassified"), (class::GROUND, "ground"), (class::ROAD_SURFACE, "road surface")];
    table.extend(MarkingClass::ALL.iter().map(|c| (c.las_class(), c.as_str())));
    table
}

/// The lookup VLR payload: 256 entries, entry `k` for class `k`, the description NUL-padded
/// (empty for codes not in `classes`).
pub fn lookup_vlr(classes: &[(u8, &str)]) -> std::result::Result<::las::Vlr, String> {
    let mut data = vec![0u8; 256 * ENTRY_BYTES];
    for (k, entry) in data.chunks_exact_mut(ENTRY_BYTES).enumerate() {
        entry[0] = k as u8;
    }
    let mut seen = [false; 256];
    for &(code, description) in classes {
        if std::mem::replace(&mut seen[code as usize], true) {
            return Err(format!("class {code} is listed twice in the lookup"));
        }
        if description.len() > DESCRIPTION_BYTES || !description.is_ascii() {
            return Err(format!(
                "class {code}: description `{description}` must be ASCII of at most {DESCRIPTION_BYTES} bytes"
            ));
        }
        let entry = &mut data[code as usize * ENTRY_BYTES..][..ENTRY_BYTES];
        entry[1..1 + description.len()].copy_from_slice(description.as_bytes());
    }
    Ok(::las::Vlr {
        user_id: LOOKUP_USER_ID.to_string(),
        record_id: LOOKUP_RECORD_ID,
        description: "Classification lookup".to_string(),
        data,
    })
}

/// Writes `cloud` (every point, with its classification) as LAS or LAZ by extension, atomically,
/// with a lookup VLR describing `vlr_classes` (usually `class_table()`).
pub fn write_classified(path: &Path, cloud: &PointCloud, vlr_classes: &[(u8, &str)]) -> Result<()> {
    if cloud.classification.len() != cloud.len() {
        return Err(Error::usage(format!(
            "{}: the cloud has {} points but {} classifications",
            path.display(),
            cloud.len(),
            cloud.classification.len()
        )));
    }
    let vlr = lookup_vlr(vlr_classes).map_err(|m| Error::input(path, "classification lookup", m))?;
    crate::io::las::write_with_vlrs(path, cloud, vec![vlr])
}

/// Reads the Classification Lookup VLR back: `(class, description)` for every entry with a
/// description, in class order; empty when the file has no lookup.
pub fn read_class_lookup(path: &Path) -> Result<Vec<(u8, String)>> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let reader =
        ::las::Reader::new(std::io::BufReader::new(file)).map_err(|e| Error::input(path, "header", e.to_string()))?;
    let header = reader.header();
    let Some(vlr) = header
        .vlrs()
        .iter()
        .chain(header.evlrs())
        .find(|v| v.user_id.trim_end_matches('\0') == LOOKUP_USER_ID && v.record_id == LOOKUP_RECORD_ID)
    else {
        return Ok(Vec::new());
    };
    if vlr.data.len() % ENTRY_BYTES != 0 {
        return Err(Error::input(
            path,
            "classification lookup VLR",
            format!("{} bytes is not a whole number of {ENTRY_BYTES}-byte entries", vlr.data.len()),
        ));
    }
    let mut out: Vec<(u8, String)> = vlr
        .data
        .chunks_exact(ENTRY_BYTES)
        .filter_map(|e| {
            let text = String::from_utf8_lossy(&e[1..]).trim_end_matches('\0').trim().to_string();
            (!text.is_empty()).then_some((e[0], text))
        })
        .collect();
    out.sort();
    Ok(out)
}

/// Per point of the classified cloud, the last pipeline stage it survived (`cloud.stage`, a
/// sidecar beside `cloud.las|laz`, one byte per point in the cloud's point order). A sidecar and
/// not an extra-bytes dimension: the classified cloud stays the same LAS 1.4 file, byte for byte,
/// for every reader and for the tuned writer. Codes follow the chain; a stage the profile skips
/// is passed by every point that reaches it.
pub mod stage {
    /// Not ground (the ground filter removed it) or outside every tile (beyond the corridor reach).
    pub const NONE: u8 = 0;
    /// Ground; outside the corridor.
    pub const GROUND: u8 = 1;
    /// In the corridor (only without a voxel stage: the voxel stage drops no point).
    pub const CORRIDOR: u8 = 2;
    /// In a voxel; removed as an outlier.
    pub const VOXEL: u8 = 3;
    /// Kept by the outlier filter; not road surface for the kerb stage.
    pub const OUTLIERS: u8 = 4;
    /// Road surface (after the kerb stage); not paint by intensity.
    pub const KERB: u8 = 5;
    /// Paint by intensity; in no piece.
    pub const INTENSITY: u8 = 6;
    /// In a piece (a cluster or a sparse line group); the rules gave it no class.
    pub const CLUSTER: u8 = 7;
    /// In a classified piece.
    pub const CLASSIFY: u8 = 8;
    /// Stage names by code.
    pub const NAMES: [&str; 9] =
        ["none", "ground", "corridor", "voxel", "outliers", "kerb", "intensity", "cluster", "classify"];
    /// The sidecar's first bytes (then the point count, u64 little-endian, then one byte a point).
    pub const MAGIC: &[u8; 8] = b"RCSTAGE1";
}

/// The stage sidecar's path for a classified cloud (`cloud.laz` → `cloud.stage`).
pub fn stage_path(cloud: &Path) -> std::path::PathBuf {
    cloud.with_extension("stage")
}

/// Writes the stage sidecar in pieces (tile by tile, in the classified cloud's order); the
/// point count in the header is filled in by [`StageStream::finish`].
pub struct StageStream {
    path: std::path::PathBuf,
    out: std::io::BufWriter<std::fs::File>,
    count: u64,
}

impl StageStream {
    pub fn create(path: &Path) -> Result<Self> {
        use std::io::Write as _;
        let file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
        let mut out = std::io::BufWriter::new(file);
        out.write_all(stage::MAGIC).and_then(|_| out.write_all(&0u64.to_le_bytes())).map_err(|e| Error::io(path, e))?;
        Ok(StageStream { path: path.to_path_buf(), out, count: 0 })
    }

    pub fn write(&mut self, stages: &[u8]) -> Result<()> {
        use std::io::Write as _;
        self.out.write_all(stages).map_err(|e| Error::io(&self.path, e))?;
        self.count += stages.len() as u64;
        Ok(())
    }

    pub fn finish(self) -> Result<()> {
        use std::io::{Seek as _, SeekFrom, Write as _};
        let path = self.path;
        let mut file = self.out.into_inner().map_err(|e| Error::io(&path, e.into_error()))?;
        file.seek(SeekFrom::Start(stage::MAGIC.len() as u64))
            .and_then(|_| file.write_all(&self.count.to_le_bytes()))
            .map_err(|e| Error::io(&path, e))
    }
}

/// Reads a stage sidecar: one code per point of its classified cloud.
pub fn read_stages(path: &Path) -> Result<Vec<u8>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let head = stage::MAGIC.len() + 8;
    if bytes.len() < head || &bytes[..stage::MAGIC.len()] != stage::MAGIC {
        return Err(Error::input(path, "header", "not a roadcode stage file"));
    }
    let n = u64::from_le_bytes(bytes[stage::MAGIC.len()..head].try_into().expect("8 bytes"));
    if bytes.len() - head != n as usize {
        return Err(Error::input(
            path,
            "points",
            format!("header declares {n} points, the file holds {}", bytes.len() - head),
        ));
    }
    Ok(bytes[head..].to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_codes_are_unique_and_fit_the_vlr() {
        let table = class_table();
        let vlr = lookup_vlr(&table).unwrap();
        assert_eq!(vlr.data.len(), 4096);
        assert_eq!(vlr.data[64 * 16], 64);
        assert_eq!(&vlr.data[64 * 16 + 1..64 * 16 + 10], b"lane_line");
        assert!(table.iter().all(|(c, _)| *c == 1 || *c == 2 || *c == 11 || *c >= 64));
    }

    #[test]
    fn bad_lookup_entries_are_errors() {
        assert!(lookup_vlr(&[(70, "a description far too long")]).unwrap_err().contains("70"));
        assert!(lookup_vlr(&[(2, "ground"), (2, "again")]).unwrap_err().contains("twice"));
    }
}
