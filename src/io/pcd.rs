//! PCD v0.7 (Point Cloud Library) reading and writing. Implemented by the export work.
use crate::error::{Error, Result};
use crate::model::PointCloud;
use std::path::Path;

pub fn read(path: &Path) -> Result<PointCloud> {
    Err(Error::input(
        path,
        "format",
        "PCD reading is not implemented yet",
    ))
}

pub fn write(path: &Path, _cloud: &PointCloud) -> Result<()> {
    Err(Error::input(
        path,
        "format",
        "PCD writing is not implemented yet",
    ))
}
