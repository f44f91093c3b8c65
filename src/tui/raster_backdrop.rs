//! The plan-view tile pyramid (`raster`) as the map's backdrop: intensity shading with the
//! marking pixels tinted, or height shading.
use super::map::Backdrop;
use crate::error::Result;
use crate::raster::{self, BuildOptions, Pyramid, Shading, Viewport};
use std::path::Path;

impl Backdrop for Pyramid {
    fn render(&self, centre: [f64; 2], mpp: f64, w: usize, h: usize, height: bool, out: &mut Vec<Option<[u8; 3]>>) {
        let shading = if height { Shading::Height } else { Shading::IntensityMarkings };
        Pyramid::render(self, &Viewport { centre, metres_per_pixel: mpp }, w, h, shading, out);
    }
    fn extent(&self) -> Option<[f64; 4]> {
        Some(Pyramid::extent(self))
    }
}

/// Opens the raster cache beside `project` (building it from the run's clouds when it is
/// missing, stale or corrupt; that can take a few seconds, so it says so on stderr).
pub fn open(project: &Path) -> Result<Pyramid> {
    let loc = raster::Location::of(project);
    if !loc.cache.is_file() {
        eprintln!("roadcode review: building the plan-view raster {} (once)", loc.cache.display());
    }
    raster::open_or_build(project, &BuildOptions::default())
}
