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

impl Step for Cluster {
    fn info(&self) -> &'static StepInfo {
        &INFO
    }
    fn run(&self, input: StepInput<'_>, options: &Options) -> Result<(PointCloud, StepReport)> {
        let mut cloud = input.cloud;
        let (label, n) = euclidean(
            &cloud.xyz,
            options.f64("tolerance") as f32,
            options.usize("min_points"),
            options.usize("max_points"),
            options.bool("planar"),
        );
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
