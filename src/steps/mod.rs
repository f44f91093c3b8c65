//! Point-cloud processing stages. Each stage describes itself (name, summary, typed options with
//! units and defaults), rejects unknown options, and runs either alone (`roadcode step NAME`) or
//! chained from a processing profile.
pub mod cluster;
pub mod corridor;
pub mod grid;
pub mod ground;
pub mod intensity;
pub mod kerb;
pub mod options;
pub mod outliers;
pub mod voxel;

pub use options::{OptKind, OptValue, OptionSpec, Options};

use crate::error::Result;
use crate::model::{PointCloud, TrackIndex};
use serde::Serialize;

/// Self-description of a stage.
#[derive(Debug, Clone, Serialize)]
pub struct StepInfo {
    pub name: &'static str,
    pub summary: &'static str,
    /// Where the method comes from (paper, equation).
    pub reference: &'static str,
    pub options: &'static [OptionSpec],
}

/// What a stage works on: the cloud, and the trajectory index when the run has one.
pub struct StepInput<'a> {
    pub cloud: PointCloud,
    pub track: Option<&'a TrackIndex>,
}

/// What a stage reports about its run (goes into `report.json`).
#[derive(Debug, Clone, Default, Serialize)]
pub struct StepReport {
    pub points_in: usize,
    pub points_out: usize,
    /// Stage-specific figures (e.g. the Otsu threshold), as name → value.
    pub figures: Vec<(String, f64)>,
}

/// A processing stage.
pub trait Step: Send + Sync {
    fn info(&self) -> &'static StepInfo;
    /// Runs the stage. Classification codes carry results between stages (e.g. `ground` marks
    /// class 2; `intensity` keeps the marking points); stages that drop points return a smaller cloud.
    fn run(&self, input: StepInput<'_>, options: &Options) -> Result<(PointCloud, StepReport)>;
}

/// All stages, in their usual pipeline order.
pub fn registry() -> Vec<Box<dyn Step>> {
    vec![
        Box::new(ground::Ground),
        Box::new(corridor::Corridor),
        Box::new(voxel::Voxel),
        Box::new(outliers::Outliers),
        Box::new(kerb::Kerb),
        Box::new(intensity::Intensity),
        Box::new(cluster::Cluster),
    ]
}

/// Finds a stage by name, with a "did you mean" on a miss.
pub fn find(name: &str) -> Result<Box<dyn Step>> {
    let all = registry();
    let names: Vec<&str> = all.iter().map(|s| s.info().name).collect();
    match all.into_iter().find(|s| s.info().name == name) {
        Some(s) => Ok(s),
        None => Err(crate::error::Error::usage(format!(
            "unknown stage `{name}`{}; stages are: {}",
            crate::util::did_you_mean(name, &names).map(|s| format!(" (did you mean `{s}`?)")).unwrap_or_default(),
            names.join(", ")
        ))),
    }
}
