//! `corridor`: trajectory-assisted boundary removal (seed 000 §2.2.1) — drops points whose
//! lateral distance from the driven path exceeds a limit, and points beyond the path's ends.
use super::{OptKind, OptValue, OptionSpec, Options, Step, StepInfo, StepInput, StepReport};
use crate::error::{Error, Result};
use crate::model::PointCloud;
use rayon::prelude::*;

pub struct Corridor;

static OPTIONS: &[OptionSpec] = &[
    OptionSpec {
        name: "max_offset",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(20.0),
        min: 0.1,
        max: 1000.0,
        doc: "Largest lateral distance from the trajectory kept (either side).",
    },
    OptionSpec {
        name: "end_margin",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(5.0),
        min: 0.0,
        max: 1000.0,
        doc: "How far beyond the first and last trajectory sample points are kept.",
    },
];

static INFO: StepInfo = StepInfo {
    name: "corridor",
    summary: "Keeps the points within a lateral distance of the driven path",
    reference: "seed 000 §2.2.1 (trajectory-assisted boundary removal)",
    options: OPTIONS,
};

impl Step for Corridor {
    fn info(&self) -> &'static StepInfo {
        &INFO
    }
    fn run(&self, input: StepInput<'_>, options: &Options) -> Result<(PointCloud, StepReport)> {
        let track = input.track.ok_or_else(|| Error::usage("stage `corridor` needs a trajectory (--trajectory)"))?;
        let (max_off, margin) = (options.f64("max_offset"), options.f64("end_margin"));
        let cloud = input.cloud;
        let o = cloud.origin;
        let to = track.origin();
        let len = track.length();
        let keep: Vec<bool> = cloud
            .xyz
            .par_iter()
            .map(|p| {
                let c = track.project_local([p[0] as f64 + o[0] - to[0], p[1] as f64 + o[1] - to[1]]);
                c.offset.abs() <= max_off && c.station >= -margin && c.station <= len + margin
            })
            .collect();
        let out = cloud.filtered(&keep);
        let report = StepReport { points_in: cloud.len(), points_out: out.len(), figures: vec![] };
        Ok((out, report))
    }
}
