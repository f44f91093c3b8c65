//! The `cluster` stage (to be implemented).
use super::{OptionSpec, Options, Step, StepInfo, StepInput, StepReport};
use crate::error::{Error, Result};
use crate::model::PointCloud;

pub struct Cluster;

static INFO: StepInfo = StepInfo { name: "cluster", summary: "not implemented yet", reference: "", options: &[] as &[OptionSpec] };

impl Step for Cluster {
    fn info(&self) -> &'static StepInfo {
        &INFO
    }
    fn run(&self, _input: StepInput<'_>, _options: &Options) -> Result<(PointCloud, StepReport)> {
        Err(Error::usage("stage `cluster` is not implemented yet"))
    }
}
