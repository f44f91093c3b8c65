//! `outliers`: statistical outlier removal (Rusu et al. 2008, as in PCL's
//! StatisticalOutlierRemoval): a point is dropped when its mean distance to its k nearest
//! neighbours exceeds the cloud-wide mean of that statistic by more than `std_mult` standard
//! deviations. Neighbours come from an exact grid k-NN (see `grid`), in parallel.
use super::grid::Grid2;
use super::{OptKind, OptValue, OptionSpec, Options, Step, StepInfo, StepInput, StepReport};
use crate::error::Result;
use crate::model::PointCloud;
use rayon::prelude::*;

pub struct Outliers;

static OPTIONS: &[OptionSpec] = &[
    OptionSpec {
        name: "k",
        kind: OptKind::Int,
        unit: "",
        default: OptValue::Int(8),
        min: 1.0,
        max: 256.0,
        doc: "Neighbours per point (PCL meanK).",
    },
    OptionSpec {
        name: "std_mult",
        kind: OptKind::Float,
        unit: "",
        default: OptValue::Float(2.0),
        min: 0.0,
        max: 100.0,
        doc: "Standard-deviation multiplier (PCL stddevMulThresh).",
    },
    OptionSpec {
        name: "max_search",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(5.0),
        min: 0.01,
        max: 1000.0,
        doc: "Neighbours farther than this are not searched: a point with fewer than k within it is an outlier.",
    },
];

static INFO: StepInfo = StepInfo {
    name: "outliers",
    summary: "Statistical outlier removal: mean k-NN distance above mean + std_mult x std is dropped",
    reference: "Rusu et al. 2008; PCL StatisticalOutlierRemoval; seed 000 §2.2.1",
    options: OPTIONS,
};

impl Step for Outliers {
    fn info(&self) -> &'static StepInfo {
        &INFO
    }
    fn run(&self, input: StepInput<'_>, options: &Options) -> Result<(PointCloud, StepReport)> {
        let cloud = input.cloud;
        // With a trajectory, statistics per 2 m band of lateral distance (density falls with range).
        let bands: Option<Vec<u32>> = input.track.map(|t| offset_bands(&t.project_cloud(&cloud.xyz, cloud.origin)));
        let keep = inliers_banded(
            &cloud.xyz,
            bands.as_deref(),
            options.usize("k"),
            options.f64("std_mult") as f32,
            options.f64("max_search") as f32,
        );
        let out = cloud.filtered(&keep);
        let removed = cloud.len() - out.len();
        let report = StepReport {
            points_in: cloud.len(),
            points_out: out.len(),
            figures: vec![("removed".into(), removed as f64)],
        };
        Ok((out, report))
    }
}

/// The statistics band of every point from its `[station, offset]` on the trajectory: 2 m of
/// lateral distance per band.
pub fn offset_bands(projected: &[[f64; 2]]) -> Vec<u32> {
    projected.par_iter().map(|p| (p[1].abs() / 2.0) as u32).collect()
}

/// Inlier mask by statistical outlier removal.
pub fn inliers(xyz: &[[f32; 3]], k: usize, std_mult: f32, max_search: f32) -> Vec<bool> {
    inliers_banded(xyz, None, k, std_mult, max_search)
}

/// Statistical outlier removal whose mean and deviation are taken per band (`band[i]`): a
/// mobile scan's density falls with range, so one survey-wide statistic would strip the far,
/// sparse but valid part of the swath. `None`: one band.
pub fn inliers_banded(xyz: &[[f32; 3]], band: Option<&[u32]>, k: usize, std_mult: f32, max_search: f32) -> Vec<bool> {
    if xyz.len() <= k {
        return vec![true; xyz.len()];
    }
    // A cell of about the expected k-NN radius keeps rings small. Estimate the density from the
    // occupied area (1 m cells actually holding points), not the bounding box: a diagonal road
    // fills a small part of its box.
    let area = occupied_cells(xyz).max(1) as f64;
    let cell = ((area / xyz.len() as f64 * k as f64).sqrt() as f32).clamp(0.01, max_search);
    let grid = Grid2::new(xyz, cell);
    let mean_dist: Vec<f32> = grid.map_knn(xyz, k, max_search, |_, neighbours| {
        // Fewer than k within `max_search`: the ring search reaches a square around it and the
        // cell blocks reach farther, so the farther ones found are not counted (the statistic
        // must not depend on the cell size; it did for 8 of 11 M points of the 20 M survey).
        if neighbours.len() < k || neighbours[k - 1].0 > max_search * max_search {
            return f32::INFINITY;
        }
        neighbours.iter().map(|(d2, _)| d2.sqrt()).sum::<f32>() / k as f32
    });
    let band_of = |i: usize| band.map(|b| b[i] as usize).unwrap_or(0);
    let n_bands = (0..xyz.len()).map(band_of).max().unwrap_or(0) + 1;
    // Per band: mean + std_mult x deviation of the statistic, but never below 3 x the band's
    // median: in a dense, clean band the plain rule would still cut its normal tail.
    let mut per_band: Vec<Vec<f32>> = vec![Vec::new(); n_bands];
    for (i, d) in mean_dist.iter().enumerate() {
        if d.is_finite() {
            per_band[band_of(i)].push(*d);
        }
    }
    let limits: Vec<f32> = per_band
        .iter_mut()
        .map(|v| {
            if v.len() < 2 {
                return f32::INFINITY; // too few points to judge: keep what has neighbours
            }
            let n = v.len() as f64;
            let mean = v.iter().map(|d| *d as f64).sum::<f64>() / n;
            let var = v.iter().map(|d| (*d as f64 - mean).powi(2)).sum::<f64>() / (n - 1.0);
            let mid = v.len() / 2;
            let median = *v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1 as f64;
            (mean + std_mult as f64 * var.sqrt()).max(3.0 * median) as f32
        })
        .collect();
    mean_dist.iter().enumerate().map(|(i, d)| d.is_finite() && *d <= limits[band_of(i)]).collect()
}

/// The number of distinct 1 m plan cells holding a point of `xyz`: a bitmap over the cells of
/// the bounding box (a tile's box is a few hundred thousand cells), or, for a box too large
/// for one, sorting the cell keys (the same count, slower: it was the only way before).
fn occupied_cells(xyz: &[[f32; 3]]) -> usize {
    const MAX_BITMAP_CELLS: i64 = 1 << 28; // 32 MiB of bits
    let cell = |p: &[f32; 3]| [p[0].floor() as i64, p[1].floor() as i64];
    let (mut lo, mut hi) = ([i64::MAX; 2], [i64::MIN; 2]);
    for p in xyz {
        let c = cell(p);
        for k in 0..2 {
            lo[k] = lo[k].min(c[k]);
            hi[k] = hi[k].max(c[k]);
        }
    }
    if xyz.is_empty() {
        return 0;
    }
    let (w, h) = (hi[0] - lo[0] + 1, hi[1] - lo[1] + 1);
    if w.saturating_mul(h) > MAX_BITMAP_CELLS {
        let mut keys: Vec<u64> = xyz
            .par_iter()
            .map(|p| {
                let c = cell(p);
                ((c[0] as u64) << 32) ^ (c[1] as u32 as u64)
            })
            .collect();
        keys.par_sort_unstable();
        keys.dedup();
        return keys.len();
    }
    let mut bits = vec![0u64; (w * h) as usize / 64 + 1];
    for p in xyz {
        let c = cell(p);
        let at = ((c[1] - lo[1]) * w + (c[0] - lo[0])) as usize;
        bits[at / 64] |= 1 << (at % 64);
    }
    bits.iter().map(|b| b.count_ones() as usize).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn removes_isolated_points() {
        let mut pts: Vec<[f32; 3]> = Vec::new();
        for i in 0..50 {
            for j in 0..50 {
                pts.push([i as f32 * 0.05, j as f32 * 0.05, 0.0]);
            }
        }
        pts.push([1.2, 1.2, 1.5]); // in the air above the patch
        pts.push([10.0, 10.0, 0.0]); // far away
        let keep = inliers(&pts, 8, 2.0, 5.0);
        assert!(!keep[pts.len() - 1] && !keep[pts.len() - 2]);
        assert_eq!(keep.iter().filter(|k| **k).count(), 2500);
    }

    #[test]
    fn occupied_cells_counts_distinct_metre_cells() {
        // Three points in cell (0, 0), one in (-1, 0), one in (5, -3), one 1 mm inside (1, 0).
        let pts =
            [[0.1, 0.2, 0.0], [0.9, 0.9, 5.0], [0.0, 0.0, 0.0], [-0.5, 0.5, 0.0], [5.5, -2.5, 1.0], [1.001, 0.5, 0.0]];
        assert_eq!(occupied_cells(&pts), 4);
        assert_eq!(occupied_cells(&[]), 0);
        // A box too large for the bitmap (20 km x 20 km) takes the sorting path: same count.
        let far = [[0.5, 0.5, 0.0], [20_000.5, 20_000.5, 0.0], [0.7, 0.2, 0.0]];
        assert_eq!(occupied_cells(&far), 2);
    }

    #[test]
    fn a_point_without_k_neighbours_within_max_search_is_an_outlier() {
        // A dense patch and a pair of points off its corner, 2.3 m from the nearest patch
        // point: with max_search 2 m the pair has one neighbour within reach, so both go,
        // though the ring search's square of cells takes in the corner of the patch.
        let mut pts: Vec<[f32; 3]> = Vec::new();
        for i in 0..40 {
            for j in 0..40 {
                pts.push([i as f32 * 0.05, j as f32 * 0.05, 0.0]);
            }
        }
        pts.push([3.55, 3.55, 0.0]);
        pts.push([3.6, 3.55, 0.0]);
        // A multiplier so generous that only the missing neighbours can make an outlier.
        let keep = inliers(&pts, 8, 100.0, 2.0);
        assert!(!keep[pts.len() - 1] && !keep[pts.len() - 2]);
        assert_eq!(keep.iter().filter(|k| **k).count(), 1600);
        // Within a reach that takes in the patch the pair has its 8 neighbours and stays.
        let keep = inliers(&pts, 8, 100.0, 5.0);
        assert!(keep[pts.len() - 1] && keep[pts.len() - 2]);
    }
}
