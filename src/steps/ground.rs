//! The `ground` stage (to be implemented).
use super::{OptionSpec, Options, Step, StepInfo, StepInput, StepReport};
use crate::error::{Error, Result};
use crate::model::PointCloud;

pub struct Ground;

static INFO: StepInfo = StepInfo {
    name: "ground",
    summary: "not implemented yet",
    reference: "",
    options: &[] as &[OptionSpec],
};

impl Step for Ground {
    fn info(&self) -> &'static StepInfo {
        &INFO
    }
    fn run(&self, _input: StepInput<'_>, _options: &Options) -> Result<(PointCloud, StepReport)> {
        Err(Error::usage("stage `ground` is not implemented yet"))
    }
}
