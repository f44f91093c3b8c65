//! The `intensity` stage (to be implemented).
use super::{OptionSpec, Options, Step, StepInfo, StepInput, StepReport};
use crate::error::{Error, Result};
use crate::model::PointCloud;

pub struct Intensity;

static INFO: StepInfo = StepInfo { name: "intensity", summary: "not implemented yet", reference: "", options: &[] as &[OptionSpec] };

impl Step for Intensity {
    fn info(&self) -> &'static StepInfo {
        &INFO
    }
    fn run(&self, _input: StepInput<'_>, _options: &Options) -> Result<(PointCloud, StepReport)> {
        Err(Error::usage("stage `intensity` is not implemented yet"))
    }
}
