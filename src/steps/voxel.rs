//! The `voxel` stage (to be implemented).
use super::{OptionSpec, Options, Step, StepInfo, StepInput, StepReport};
use crate::error::{Error, Result};
use crate::model::PointCloud;

pub struct Voxel;

static INFO: StepInfo = StepInfo { name: "voxel", summary: "not implemented yet", reference: "", options: &[] as &[OptionSpec] };

impl Step for Voxel {
    fn info(&self) -> &'static StepInfo {
        &INFO
    }
    fn run(&self, _input: StepInput<'_>, _options: &Options) -> Result<(PointCloud, StepReport)> {
        Err(Error::usage("stage `voxel` is not implemented yet"))
    }
}
