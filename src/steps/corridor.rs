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
    projected.par_iter().map(|&[station, offset]| keeps(station, offset, length, max_offset, end_margin)).collect()
}

/// Whether the corridor keeps a point at `station`, `offset`.
#[inline]
pub fn keeps(station: f64, offset: f64, length: f64, max_offset: f64, end_margin: f64) -> bool {
    offset.abs() <= max_offset && station >= -end_margin && station <= length + end_margin
}

/// How close (m) to a corridor limit an approximate projection must come before
/// [`inside_near`] asks for the exact one. Approximations it is meant for (the tiling's
/// projection of the file's f64 coordinates, for the f32 cloud offsets of the same points)
/// differ by the coordinates' rounding, a few mm at most even 100 km from the origin; the
/// projection moves no more than the point does, so beyond this slack both give the same answer.
pub const NEAR_LIMIT: f64 = 0.25;

/// The same mask as [`inside`] over the exact projections, from approximate ones `near`
/// (within a few mm of the exact ones): decided by `near[i]` where it lies farther than
/// [`NEAR_LIMIT`] from every limit, by `exact(i)` (`[station, offset]`) elsewhere. Saves
/// projecting every point when an earlier pass already did it approximately.
pub fn inside_near(
    near: &[[f32; 2]],
    exact: impl Fn(usize) -> [f64; 2] + Sync,
    length: f64,
    max_offset: f64,
    end_margin: f64,
) -> Vec<bool> {
    let clear = |v: f64, limit: f64| (v - limit).abs() > NEAR_LIMIT;
    near.par_iter()
        .enumerate()
        .map(|(i, &[station, offset])| {
            let (station, offset) = (station as f64, offset as f64);
            if clear(offset.abs(), max_offset) && clear(station, -end_margin) && clear(station, length + end_margin) {
                keeps(station, offset, length, max_offset, end_margin)
            } else {
                let [station, offset] = exact(i);
                keeps(station, offset, length, max_offset, end_margin)
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn near_projections_give_the_exact_mask() {
        // Stations and offsets on a grid across every limit, each perturbed by up to 5 mm:
        // the mask from the perturbed values (exact ones asked near the limits) is the exact mask.
        let (length, max_offset, margin) = (100.0, 20.0, 5.0);
        let mut exact: Vec<[f64; 2]> = Vec::new();
        for s in -400..=4400 {
            for o in -900..=900 {
                if (s + o) % 7 == 0 {
                    exact.push([s as f64 * 0.025 + 0.0003, o as f64 * 0.025 - 0.0007]);
                }
            }
        }
        let near: Vec<[f32; 2]> = exact
            .iter()
            .enumerate()
            .map(|(i, e)| {
                let d = ((i % 11) as f64 - 5.0) * 0.001;
                [(e[0] + d) as f32, (e[1] - d) as f32]
            })
            .collect();
        let asked = std::sync::atomic::AtomicUsize::new(0);
        let got = inside_near(
            &near,
            |i| {
                asked.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                exact[i]
            },
            length,
            max_offset,
            margin,
        );
        assert_eq!(got, inside(&exact, length, max_offset, margin));
        let asked = asked.into_inner();
        assert!(asked > 0 && asked < exact.len() / 10, "asked {asked} of {}", exact.len());
        // Near perturbations do change the answer right at the limits (the test would catch a
        // mask taken from them alone).
        let naive: Vec<[f64; 2]> = near.iter().map(|n| [n[0] as f64, n[1] as f64]).collect();
        assert_ne!(inside(&naive, length, max_offset, margin), got);
    }
}
