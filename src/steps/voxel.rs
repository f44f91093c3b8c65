//! `voxel`: replaces the points of each cubic voxel by their centroid (seed 000 eq. 2), keeping
//! the mean intensity, time and colour (when the cloud has colour) and the first point's class. Voxels are found by sorting packed
//! integer keys in parallel, so the output order (by voxel key) is deterministic.
use super::{OptKind, OptValue, OptionSpec, Options, Step, StepInfo, StepInput, StepReport};
use crate::error::{Error, Result};
use crate::model::PointCloud;
use rayon::prelude::*;

pub struct Voxel;

static OPTIONS: &[OptionSpec] = &[OptionSpec {
    name: "edge",
    kind: OptKind::Float,
    unit: "m",
    default: OptValue::Float(0.05),
    min: 0.001,
    max: 100.0,
    doc: "Voxel edge length v (seed 000 uses 0.05 m).",
}];

static INFO: StepInfo = StepInfo {
    name: "voxel",
    summary: "Voxel down-sampling: one centroid per occupied cubic voxel, with mean intensity",
    reference: "seed 000 §2.2.1 eq. 2",
    options: OPTIONS,
};

/// Bits per axis in the packed key: 2^21 voxels per axis (105 km at 5 cm).
const BITS: u32 = 21;

impl Step for Voxel {
    fn info(&self) -> &'static StepInfo {
        &INFO
    }
    fn run(&self, input: StepInput<'_>, options: &Options) -> Result<(PointCloud, StepReport)> {
        let n = input.cloud.len();
        let out = downsample(&input.cloud, options.f64("edge") as f32)?;
        let report = StepReport { points_in: n, points_out: out.len(), figures: vec![] };
        Ok((out, report))
    }
}

/// Packed voxel key of every point, on a grid anchored at `lo` (the cloud's minimum corner
/// when `None`). Anchoring lets a later pass find the voxel of any full-resolution point.
pub fn voxel_keys(cloud: &PointCloud, edge: f32, lo: Option<[f32; 3]>) -> Result<Vec<u64>> {
    let Some((min, hi)) = cloud.bounds() else {
        return Ok(Vec::new());
    };
    let lo = lo.unwrap_or(min);
    for k in 0..3 {
        if min[k] < lo[k] {
            return Err(Error::usage(format!("voxel grid anchor {lo:?} is not below the cloud's minimum {min:?}")));
        }
        if ((hi[k] - lo[k]) / edge) as u64 >= (1 << BITS) {
            return Err(Error::option(
                "voxel",
                "edge",
                format!(
                    "{edge} m voxels over a {:.0} m extent exceed 2^{BITS} per axis; tile the cloud or use a larger edge",
                    hi[k] - lo[k]
                ),
            ));
        }
    }
    Ok(cloud.xyz.par_iter().map(|p| key_of(p, lo, edge)).collect())
}

#[inline]
pub fn key_of(p: &[f32; 3], lo: [f32; 3], edge: f32) -> u64 {
    let ix = ((p[0] - lo[0]) / edge) as u64;
    let iy = ((p[1] - lo[1]) / edge) as u64;
    let iz = ((p[2] - lo[2]) / edge) as u64;
    (iy << (2 * BITS)) | (ix << BITS) | iz
}

/// `(key, index)` of every point, ascending: the points are first counted into rows of voxels
/// (the key's top part, `iy`), then each row is sorted on its own, in parallel. The same order
/// as one sort of all the pairs, at a fraction of its cost: a row is a few hundred entries that
/// stay in cache, and the one pass that places them is linear.
fn sorted_by_key(keys: &[u64]) -> Vec<(u64, u32)> {
    let row = |k: u64| (k >> (2 * BITS)) as usize;
    let (lo, hi) = keys.iter().fold((usize::MAX, 0), |(lo, hi), k| (lo.min(row(*k)), hi.max(row(*k))));
    if keys.is_empty() {
        return Vec::new();
    }
    let mut starts = vec![0usize; hi - lo + 2];
    for k in keys {
        starts[row(*k) - lo + 1] += 1;
    }
    for r in 0..=hi - lo {
        starts[r + 1] += starts[r];
    }
    let mut fill = starts.clone();
    let mut order = vec![(0u64, 0u32); keys.len()];
    for (i, k) in keys.iter().enumerate() {
        let r = row(*k) - lo;
        order[fill[r]] = (*k, i as u32);
        fill[r] += 1;
    }
    // Rows to sort, split off the buffer in order.
    let mut rows: Vec<&mut [(u64, u32)]> = Vec::with_capacity(hi - lo + 1);
    let mut rest = order.as_mut_slice();
    for r in 0..=hi - lo {
        let (this, tail) = rest.split_at_mut(starts[r + 1] - starts[r]);
        rows.push(this);
        rest = tail;
    }
    rows.into_par_iter().with_min_len(64).for_each(|r| r.sort_unstable());
    order
}

/// The down-sampled cloud (grid anchored at the cloud's minimum corner).
pub fn downsample(cloud: &PointCloud, edge: f32) -> Result<PointCloud> {
    downsample_from(cloud, edge, None)
}

/// The down-sampled cloud on a grid anchored at `lo`.
pub fn downsample_from(cloud: &PointCloud, edge: f32, lo: Option<[f32; 3]>) -> Result<PointCloud> {
    let keys = voxel_keys(cloud, edge, lo)?;
    let order = sorted_by_key(&keys);
    // Run boundaries of equal keys.
    let mut runs: Vec<(u32, u32)> = Vec::new();
    let mut start = 0usize;
    for i in 1..=order.len() {
        if i == order.len() || order[i].0 != order[start].0 {
            runs.push((start as u32, i as u32));
            start = i;
        }
    }
    let has_time = cloud.has_time();
    let has_label = !cloud.label.is_empty();
    // Colour is averaged per channel like intensity; `None` keeps colourless clouds colourless.
    let rgb = cloud.rgb.as_deref().filter(|_| cloud.has_rgb());
    let reduced: Vec<([f32; 3], u16, f64, u8, u32, [u16; 3])> = runs
        .par_iter()
        .map(|&(a, b)| {
            let members = &order[a as usize..b as usize];
            let (mut sx, mut sy, mut sz, mut si, mut st) = (0f64, 0f64, 0f64, 0f64, 0f64);
            let mut sc = [0f64; 3];
            for &(_, i) in members {
                let p = cloud.xyz[i as usize];
                sx += p[0] as f64;
                sy += p[1] as f64;
                sz += p[2] as f64;
                si += cloud.intensity[i as usize] as f64;
                if has_time {
                    st += cloud.gps_time[i as usize];
                }
                if let Some(c) = rgb {
                    for (acc, v) in sc.iter_mut().zip(c[i as usize]) {
                        *acc += v as f64;
                    }
                }
            }
            let m = members.len() as f64;
            let first = members[0].1 as usize;
            (
                [(sx / m) as f32, (sy / m) as f32, (sz / m) as f32],
                (si / m).round() as u16,
                st / m,
                cloud.classification[first],
                if has_label { cloud.label[first] } else { 0 },
                sc.map(|v| (v / m).round() as u16),
            )
        })
        .collect();
    let mut out = PointCloud { origin: cloud.origin, crs: cloud.crs.clone(), ..Default::default() };
    out.xyz = reduced.iter().map(|r| r.0).collect();
    out.intensity = reduced.iter().map(|r| r.1).collect();
    if has_time {
        out.gps_time = reduced.iter().map(|r| r.2).collect();
    }
    out.classification = reduced.iter().map(|r| r.3).collect();
    if has_label {
        out.label = reduced.iter().map(|r| r.4).collect();
    }
    if rgb.is_some() {
        out.rgb = Some(reduced.iter().map(|r| r.5).collect());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn centroid_per_voxel() {
        let mut c = PointCloud::with_origin([0.0; 3]);
        // Two points in voxel (0,0,0), one in voxel (2,0,0) with 0.05 m edge.
        c.push_world([0.01, 0.01, 0.01], 100, None, 2);
        c.push_world([0.03, 0.02, 0.01], 200, None, 2);
        c.push_world([0.11, 0.01, 0.01], 50, None, 2);
        let out = downsample(&c, 0.05).unwrap();
        assert_eq!(out.len(), 2);
        assert!((out.xyz[0][0] - 0.02).abs() < 1e-6 && (out.xyz[0][1] - 0.015).abs() < 1e-6);
        assert_eq!(out.intensity, vec![150, 50]);
        assert!(out.rgb.is_none(), "no colour in, no colour out");
        assert!(downsample(&PointCloud::default(), 0.05).unwrap().is_empty());
        // Colour is averaged per voxel like intensity.
        c.rgb = Some(vec![[100, 200, 0], [300, 0, 1], [7, 8, 9]]);
        let out = downsample(&c, 0.05).unwrap();
        assert_eq!(out.rgb, Some(vec![[200, 100, 1], [7, 8, 9]]));
    }

    #[test]
    fn rows_then_columns_give_the_order_of_one_sort() {
        let mut seed = 11u64;
        let mut rnd = |m: u64| {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 33) % m
        };
        // Keys with few rows, many columns, repeated keys (points sharing a voxel).
        let keys: Vec<u64> = (0..20_000).map(|_| (rnd(40) << (2 * BITS)) | (rnd(300) << BITS) | rnd(3)).collect();
        let mut expected: Vec<(u64, u32)> = keys.iter().enumerate().map(|(i, k)| (*k, i as u32)).collect();
        expected.sort_unstable();
        assert_eq!(sorted_by_key(&keys), expected);
        assert!(sorted_by_key(&[]).is_empty());
    }
}
