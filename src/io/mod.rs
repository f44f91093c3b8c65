//! File formats in and out: LAS/LAZ, PCD, PLY. Each reader returns the typed model and each error
//! names the file and the place in it.
pub mod las;
pub mod pcd;
pub mod ply;

use crate::error::{Error, Result};
use crate::model::PointCloud;
use std::path::Path;

/// Reads a cloud by extension: `.las`, `.laz`, `.pcd` or `.ply`.
pub fn read_cloud(path: &Path) -> Result<PointCloud> {
    match ext(path).as_str() {
        "las" | "laz" => las::read(path),
        "pcd" => pcd::read(path),
        "ply" => ply::read(path),
        other => Err(Error::input(
            path,
            "file name",
            format!("unsupported cloud format `.{other}` (expected .las, .laz, .pcd or .ply)"),
        )),
    }
}

/// Writes a cloud by extension, atomically.
pub fn write_cloud(path: &Path, cloud: &PointCloud) -> Result<()> {
    match ext(path).as_str() {
        "las" | "laz" => las::write(path, cloud),
        "pcd" => pcd::write(path, cloud),
        "ply" => ply::write(path, cloud),
        other => Err(Error::input(
            path,
            "file name",
            format!("unsupported cloud format `.{other}` (expected .las, .laz, .pcd or .ply)"),
        )),
    }
}

/// Longest header line the PCD and PLY readers accept.
pub(crate) const MAX_HEADER_LINE: usize = 64 * 1024;

/// Reads one header line of a text-headed format into `raw` (cleared first), bounded by
/// `MAX_HEADER_LINE` so a binary file is not slurped whole looking for a newline. Returns the
/// bytes read (0 at the end of the file) and whether the line was cut at the bound.
pub(crate) fn read_header_line(
    path: &Path,
    reader: &mut impl std::io::BufRead,
    raw: &mut Vec<u8>,
) -> crate::error::Result<(usize, bool)> {
    use std::io::{BufRead, Read};
    raw.clear();
    let n = reader
        .by_ref()
        .take(MAX_HEADER_LINE as u64)
        .read_until(b'\n', raw)
        .map_err(|e| crate::error::Error::io(path, e))?;
    Ok((n, n == MAX_HEADER_LINE && raw.last() != Some(&b'\n')))
}

/// A header error of a text-headed format (PCD, PLY): `file: header line N: message`.
pub(crate) fn header_err(path: &Path, line: usize, message: impl Into<String>) -> crate::error::Error {
    crate::error::Error::input(path, format!("header line {line}"), message)
}

/// The first three words as a finite X Y Z (the origin comment PCD and PLY files carry).
pub(crate) fn parse_origin_xyz(words: &[&str]) -> std::result::Result<[f64; 3], String> {
    let mut origin = [0.0; 3];
    for (slot, w) in origin.iter_mut().zip(words) {
        *slot = w
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("origin value `{w}` is not a finite number"))?;
    }
    Ok(origin)
}

pub fn ext(path: &Path) -> String {
    path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default()
}
