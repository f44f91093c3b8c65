//! The `kerb` stage (to be implemented).
use super::{OptionSpec, Options, Step, StepInfo, StepInput, StepReport};
use crate::error::{Error, Result};
use crate::model::PointCloud;

pub struct Kerb;

static INFO: StepInfo = StepInfo {
    name: "kerb",
    summary: "not implemented yet",
    reference: "",
    options: &[] as &[OptionSpec],
};

impl Step for Kerb {
    fn info(&self) -> &'static StepInfo {
        &INFO
    }
    fn run(&self, _input: StepInput<'_>, _options: &Options) -> Result<(PointCloud, StepReport)> {
        Err(Error::usage("stage `kerb` is not implemented yet"))
    }
}
