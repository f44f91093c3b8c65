//! `cluster`: Euclidean clustering (Rusu 2010, as PCL's EuclideanClusterExtraction): points
//! closer than `tolerance` belong to one cluster; clusters outside [min_points, max_points] are
//! dropped. Flood fill over a grid whose cell is the tolerance, so each query looks at 3 x 3
//! cells. Cluster ids follow the smallest point index in each cluster: deterministic.
use super::grid::Grid2;
use super::{OptKind, OptValue, OptionSpec, Options, Step, StepInfo, StepInput, StepReport};
use crate::error::Result;
use crate::model::PointCloud;

pub struct Cluster;

static OPTIONS: &[OptionSpec] = &[
    OptionSpec {
        name: "tolerance",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.10),
        min: 0.001,
        max: 100.0,
        doc: "Largest distance between neighbouring points of one cluster.",
    },
    OptionSpec {
        name: "min_points",
        kind: OptKind::Int,
        unit: "",
        default: OptValue::Int(10),
        min: 1.0,
        max: 1.0e9,
        doc: "Smallest cluster kept.",
    },
    OptionSpec {
        name: "max_points",
        kind: OptKind::Int,
        unit: "",
        default: OptValue::Int(2_000_000),
        min: 1.0,
        max: 1.0e10,
        doc: "Largest cluster kept.",
    },
    OptionSpec {
        name: "planar",
        kind: OptKind::Bool,
        unit: "",
        default: OptValue::Bool(false),
        min: 0.0,
        max: 1.0,
        doc: "Measure distances in plan (x, y) only, as for paint on a surface with z noise.",
    },
    OptionSpec {
        name: "along_tolerance",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.0),
        min: 0.0,
        max: 100.0,
        doc: "Tolerance along the trajectory when a trajectory is known; 0 = auto: 2.5 x the measured scan-line spacing, at least `tolerance`, at most `max_along`. Profilers leave gaps between scan lines along the track, not across it.",
    },
    OptionSpec {
        name: "max_along",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.35),
        min: 0.001,
        max: 100.0,
        doc: "Upper bound of the automatic along-track tolerance (below the 0.4 m gaps of ladder crosswalks, Art. 185).",
    },
    OptionSpec {
        name: "line_spacing",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.0),
        min: 0.0,
        max: 10.0,
        doc: "Scan-line spacing on the road handed to the features (fill cell, rules' `line_spacing`); 0 = measured from the paint points. Set it for spinning lidars, whose rings run along the track beside the vehicle and fool the measurement.",
    },
];

static INFO: StepInfo = StepInfo {
    name: "cluster",
    summary: "Euclidean clustering with a distance tolerance and min/max cluster sizes",
    reference: "Rusu 2010; seed 000 §2.2.1",
    options: OPTIONS,
};

/// Label for points in no kept cluster.
pub const NOISE: u32 = u32::MAX;

/// Cluster label per point (`NOISE` for dropped points) and the number of clusters.
pub fn euclidean(
    xyz: &[[f32; 3]],
    tolerance: f32,
    min_points: usize,
    max_points: usize,
    planar: bool,
) -> (Vec<u32>, usize) {
    let flat: Vec<[f32; 3]>;
    let pts: &[[f32; 3]] = if planar {
        flat = xyz.iter().map(|p| [p[0], p[1], 0.0]).collect();
        &flat
    } else {
        xyz
    };
    let grid = Grid2::new(pts, tolerance);
    let mut label = vec![NOISE; pts.len()];
    let mut visited = vec![false; pts.len()];
    let mut queue: Vec<u32> = Vec::new();
    let mut members: Vec<u32> = Vec::new();
    let mut next = 0u32;
    for seed in 0..pts.len() {
        if visited[seed] {
            continue;
        }
        visited[seed] = true;
        queue.clear();
        members.clear();
        queue.push(seed as u32);
        while let Some(i) = queue.pop() {
            members.push(i);
            grid.for_each_within(pts, pts[i as usize], tolerance, |j, _| {
                if !visited[j as usize] {
                    visited[j as usize] = true;
                    queue.push(j);
                }
            });
        }
        if members.len() >= min_points && members.len() <= max_points {
            for &m in &members {
                label[m as usize] = next;
            }
            next += 1;
        }
    }
    (label, next as usize)
}

/// Median spacing between scan lines along the track, from the points' stations: within
/// across-track columns of 6 cm (wide enough that every line leaves a point in them at the
/// usual angular steps), consecutive stations of different lines differ by one line step;
/// pairs closer than 1 cm come from the same line.
pub fn line_spacing(stations: &[f64], offsets: &[f64]) -> Option<f64> {
    let mut keyed: Vec<(i64, f64)> =
        offsets.iter().zip(stations).map(|(d, s)| ((d / 0.06).floor() as i64, *s)).collect();
    keyed.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let mut gaps: Vec<f64> = keyed
        .windows(2)
        .filter(|w| w[0].0 == w[1].0)
        .map(|w| w[1].1 - w[0].1)
        .filter(|g| *g > 0.01 && *g < 1.0)
        .collect();
    if gaps.len() < 20 {
        return None;
    }
    let mid = gaps.len() / 2;
    Some(*gaps.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1)
}

/// Clusters in the track frame: coordinates (station, offset) with the station scaled so one
/// isotropic tolerance gives `tolerance` across and `along` along the track. Returns the labels,
/// the cluster count, the along-track tolerance used and the measured scan-line spacing (0 when
/// too few points to tell).
pub fn track_clusters(
    xyz: &[[f32; 3]],
    origin: [f64; 3],
    track: &crate::model::TrackIndex,
    tolerance: f32,
    along: f32,
    max_along: f32,
    min_points: usize,
    max_points: usize,
) -> (Vec<u32>, usize, f32, f32) {
    use rayon::prelude::*;
    let to = track.origin();
    let coords: Vec<(f64, f64)> = xyz
        .par_iter()
        .map(|p| {
            let c = track.project_local([p[0] as f64 + origin[0] - to[0], p[1] as f64 + origin[1] - to[1]]);
            (c.station, c.offset)
        })
        .collect();
    let (s, d): (Vec<f64>, Vec<f64>) = coords.iter().copied().unzip();
    let spacing = line_spacing(&s, &d).unwrap_or(0.0) as f32;
    let along = if along > 0.0 {
        along
    } else if spacing > 0.0 {
        (2.5 * spacing).clamp(tolerance, max_along.max(tolerance))
    } else {
        tolerance
    };
    let scale = (tolerance / along) as f64;
    let pts: Vec<[f32; 3]> = coords.iter().map(|(s, d)| [(s * scale) as f32, *d as f32, 0.0]).collect();
    let (labels, n) = euclidean(&pts, tolerance, min_points, max_points, true);
    (labels, n, along, spacing)
}

impl Step for Cluster {
    fn info(&self) -> &'static StepInfo {
        &INFO
    }
    fn run(&self, input: StepInput<'_>, options: &Options) -> Result<(PointCloud, StepReport)> {
        let mut cloud = input.cloud;
        let tol = options.f64("tolerance") as f32;
        let (label, n) = match input.track {
            Some(t) => {
                let (l, n, _, _) = track_clusters(
                    &cloud.xyz,
                    cloud.origin,
                    t,
                    tol,
                    options.f64("along_tolerance") as f32,
                    options.f64("max_along") as f32,
                    options.usize("min_points"),
                    options.usize("max_points"),
                );
                (l, n)
            }
            None => euclidean(
                &cloud.xyz,
                tol,
                options.usize("min_points"),
                options.usize("max_points"),
                options.bool("planar"),
            ),
        };
        let keep: Vec<bool> = label.iter().map(|l| *l != NOISE).collect();
        cloud.label = label;
        let out = cloud.filtered(&keep);
        let report =
            StepReport { points_in: cloud.len(), points_out: out.len(), figures: vec![("clusters".into(), n as f64)] };
        Ok((out, report))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn separates_known_blobs() {
        let mut pts = Vec::new();
        for blob in 0..3 {
            for i in 0..10 {
                for j in 0..10 {
                    pts.push([blob as f32 * 2.0 + i as f32 * 0.05, j as f32 * 0.05, 0.0]);
                }
            }
        }
        pts.push([10.0, 10.0, 0.0]); // a lone point, below min_points
        let (label, n) = euclidean(&pts, 0.08, 5, 1000, false);
        assert_eq!(n, 3);
        assert_eq!(label[0], 0);
        assert_eq!(label[100], 1);
        assert_eq!(label[299], 2);
        assert_eq!(label[300], NOISE);
        assert!(label[..100].iter().all(|l| *l == 0));
        // Too-small max_points drops everything.
        assert_eq!(euclidean(&pts, 0.08, 5, 50, false).1, 0);
    }
}
