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
        let projected = track.project_cloud(&cloud.xyz, cloud.origin);
        let keep = inside(&projected, track.length(), max_off, margin);
        let out = cloud.filtered(&keep);
        let report = StepReport { points_in: cloud.len(), points_out: out.len(), figures: vec![] };
        Ok((out, report))
    }
}

/// Which points the corridor keeps, from their `[station, offset]` on a path of length
/// `length` (e.g. [`crate::model::TrackIndex::project_cloud`]'s output, shared with later stages).
pub fn inside(projected: &[[f64; 2]], length: f64, max_offset: f64, end_margin: f64) -> Vec<bool> {
    projected
        .par_iter()
        .map(|&[station, offset]| {
            offset.abs() <= max_offset && station >= -end_margin && station <= length + end_margin
        })
        .collect()
}
