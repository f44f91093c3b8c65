//! `--trajectory auto`: an estimate of the drive line from the cloud itself, for surveys
//! delivered without their trajectory. Every stage measures offsets and stations from the
//! trajectory, so an estimate lets them run; it is never as good as the INS record and the run
//! says so (stderr and `report.json` warnings), and writes it beside the outputs for review.
//!
//! * With GPS time: the points are cut into consecutive time windows (one or a few scan lines
//!   each). In a window the vehicle sits where the ground returns are densest (a profiler or a
//!   spinning lidar samples the ground most finely right under it), so the window's sample is
//!   the centre of the low points around their plan density peak. Samples are smoothed by a
//!   running median. When the windows barely move (a slice of a fraction of a second), the
//!   direction of travel is taken across the scan lines instead (a profiler's lines run across
//!   the road).
//! * One sweep of a spinning lidar (GPS time, captured from one place): time windows are sectors
//!   of one turn, so the density peaks ring the sensor. Recognised by its firing rays (runs of
//!   consecutive points) pointing every way and meeting in one point, where the sample goes; the
//!   heading is the principal axis of the flat ground, its sign the sensor's drift within the
//!   sweep when there is enough (see `single_sweep`).
//! * Without time: the low points' principal axis gives the direction of the street; slices
//!   across it give one sample each, again at the density peak of the low points; times are
//!   made up at 10 m/s (only their order matters to the pipeline).
//!
//! In both cases the line is extended straight to the cloud's extent at both ends, so every
//! point projects onto it.
use crate::error::{Error, Result};
use crate::model::{Trajectory, TrajectorySample};
use std::path::Path;

/// File name of the estimate in the output folder.
pub const FILE_NAME: &str = "trajectory.estimated.csv";
/// The `--trajectory` value that asks for an estimate.
pub const AUTO: &str = "auto";

/// Points kept for the estimate (every k-th point of larger surveys).
const MAX_POINTS: u64 = 2_000_000;
/// Points per time window.
const WINDOW_POINTS: usize = 1500;
/// Plan cell of the ground-density peak search (m).
const PEAK_CELL: f64 = 0.5;
/// Radius around the density peak whose low points give the sample (m).
const PEAK_RADIUS: f64 = 1.5;
/// Height above a window's (or cell's) lowest points still counted as ground (m).
const LOW_BAND: f64 = 0.3;
/// Slice length along the street without time (m).
const SLICE: f64 = 2.0;
/// Made-up speed for time-less estimates (m/s).
const ASSUMED_SPEED: f64 = 10.0;
/// Half-width of the band around the previous estimate that re-slicing looks at (m).
const RESLICE_HALF_WIDTH: f64 = 10.0;
/// Low points a re-sliced slice needs to give a sample.
const MIN_SLICE_POINTS: usize = 20;
/// Re-slicing passes along the previous estimate (time-less surveys).
const REFINE_PASSES: usize = 2;
/// Below this travel (m) the windows' own motion is not trusted for the heading.
const MIN_TRAVEL: f64 = 2.0;
/// Fastest plausible platform (m/s): a cloud captured in less time than it takes to cross a
/// tenth of its extent at this speed may be a single sweep from one place.
const MAX_PLATFORM_SPEED: f64 = 40.0;
/// Consecutive points (in time) fitted as one firing ray of a spinning lidar.
const RAY_POINTS: usize = 64;
/// A ray's plan extent (variance along it, m²) and elongation (along/across variance) for it
/// to count as a ray through the sensor rather than a blob on a wall or a car.
const RAY_MIN_VARIANCE: f64 = 4.0;
const RAY_MIN_ELONGATION: f64 = 50.0;
/// Fewest rays for a single-sweep estimate.
const MIN_RAYS: usize = 20;
/// Least spread of the rays' directions: the mean squared sine of their angle to the
/// direction they agree on most (0.5 for rays every way, 0 for a profiler's parallel scan lines;
/// 0.05 is about ±20° around the street in a narrow canyon, where only rays along it are long).
const MIN_RAY_SPREAD: f64 = 0.03;
/// Median distance of the rays from their common point (m) for one centre to be believed.
const MAX_RAY_MISS: f64 = 1.0;
/// Plan cell of the flat-ground map (m) and the radius its height near the sensor is read in.
const FLAT_CELL: f64 = 1.0;
const SENSOR_GROUND_RADIUS: f64 = 10.0;
/// Drift of the sensor between the sweep's halves (m) that gives the direction of travel.
const MIN_SWEEP_DRIFT: f64 = 0.2;

/// How the estimate was made.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    pub trajectory: Trajectory,
    /// `gps-time windows` or `principal axis`, plus what decided the heading.
    pub method: String,
    /// Windows or slices that gave a sample.
    pub samples_from: usize,
}

impl Estimate {
    /// One line for stderr and the report's warnings.
    pub fn note(&self, cloud: &Path, written: &Path) -> String {
        format!(
            "trajectory estimated from {} ({}, {} samples over {:.1} m), not measured: stations and offsets are \
             approximate; written to {}",
            cloud.display(),
            self.method,
            self.trajectory.samples.len(),
            self.trajectory.length(),
            written.display()
        )
    }
}

struct Low {
    x: f64,
    y: f64,
    z: f64,
    t: f64,
}

/// Estimates the drive line of `cloud` (LAS, LAZ or PLY).
pub fn estimate(cloud: &Path) -> Result<Estimate> {
    let info = super::source::info(cloud)?;
    if info.points < 10 {
        return Err(Error::input(cloud, "points", "too few points to estimate a trajectory from"));
    }
    let stride = info.points.div_ceil(MAX_POINTS).max(1);
    let mut pts: Vec<Low> = Vec::with_capacity((info.points / stride) as usize + 1);
    super::source::for_each_batch(cloud, |b| {
        for i in 0..b.x.len() {
            if (b.start + i as u64).is_multiple_of(stride) {
                pts.push(Low { x: b.x[i], y: b.y[i], z: b.z[i], t: b.time.get(i).copied().unwrap_or(f64::NAN) });
            }
        }
        Ok(())
    })?;
    let timed = pts.iter().all(|p| p.t.is_finite()) && {
        let (lo, hi) = pts.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| (lo.min(p.t), hi.max(p.t)));
        hi > lo
    };
    let bounds = (info.min, info.max);
    let est = if timed { from_time(&mut pts, bounds) } else { from_geometry(&pts, bounds) };
    est.ok_or_else(|| {
        Error::input(cloud, "points", "no drive line found (no ground-like low points); pass --trajectory FILE")
    })
}

/// Writes the estimate as the trajectory CSV `run` reads.
pub fn write(est: &Estimate, path: &Path) -> Result<()> {
    crate::util::write_atomic(path, est.trajectory.to_csv().as_bytes())
}

/// The low points of a group: within `LOW_BAND` of its 5th-percentile height.
fn low_points<'a>(group: &[&'a Low]) -> Vec<&'a Low> {
    let mut z: Vec<f64> = group.iter().map(|p| p.z).collect();
    let k = z.len() / 20;
    let floor = *z.select_nth_unstable_by(k, f64::total_cmp).1;
    group.iter().copied().filter(|p| p.z <= floor + LOW_BAND).collect()
}

/// Centre of the points around the plan density peak of `low` (x, y, median z, median t).
fn density_peak(low: &[&Low]) -> Option<[f64; 4]> {
    if low.len() < 5 {
        return None;
    }
    let mut cells: std::collections::BTreeMap<(i64, i64), usize> = std::collections::BTreeMap::new();
    for p in low {
        *cells.entry(((p.x / PEAK_CELL).floor() as i64, (p.y / PEAK_CELL).floor() as i64)).or_default() += 1;
    }
    // Peak of the 3 x 3 cell sums, so one dense cell on a scan-line crossing does not win alone;
    // ties go to the smallest cell key (BTreeMap order): deterministic.
    let score = |(cx, cy): (i64, i64)| -> usize {
        (-1..=1).flat_map(|dx| (-1..=1).map(move |dy| (cx + dx, cy + dy))).filter_map(|k| cells.get(&k)).sum()
    };
    let (&best, _) = cells.iter().max_by(|a, b| score(*a.0).cmp(&score(*b.0)).then(b.0.cmp(a.0)))?;
    let (px, py) = ((best.0 as f64 + 0.5) * PEAK_CELL, (best.1 as f64 + 0.5) * PEAK_CELL);
    let near: Vec<&&Low> = low.iter().filter(|p| (p.x - px).hypot(p.y - py) <= PEAK_RADIUS).collect();
    if near.is_empty() {
        return None;
    }
    let n = near.len() as f64;
    let median = |mut v: Vec<f64>| -> f64 {
        let k = v.len() / 2;
        *v.select_nth_unstable_by(k, f64::total_cmp).1
    };
    Some([
        near.iter().map(|p| p.x).sum::<f64>() / n,
        near.iter().map(|p| p.y).sum::<f64>() / n,
        median(near.iter().map(|p| p.z).collect()),
        median(near.iter().map(|p| p.t).collect()),
    ])
}

/// Principal axis (unit vector) of plan points.
fn principal_axis(xy: impl Iterator<Item = (f64, f64)> + Clone) -> [f64; 2] {
    let n = xy.clone().count().max(1) as f64;
    let (mx, my) = xy.clone().fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for (x, y) in xy {
        let (dx, dy) = (x - mx, y - my);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    [angle.cos(), angle.sin()]
}

/// Running median of each plan coordinate over `2 * half + 1` samples (shorter at the ends),
/// which drops a stray sample, then a running mean over the same span, which removes the
/// staircase a median leaves on a slanted line.
fn smooth(samples: &[[f64; 4]], half: usize, coords: std::ops::Range<usize>) -> Vec<[f64; 4]> {
    let span = |i: usize| (i.saturating_sub(half), (i + half + 1).min(samples.len()));
    let mut median = samples.to_vec();
    for (i, out) in median.iter_mut().enumerate() {
        let (lo, hi) = span(i);
        for k in coords.clone() {
            let mut v: Vec<f64> = samples[lo..hi].iter().map(|s| s[k]).collect();
            let m = v.len() / 2;
            out[k] = *v.select_nth_unstable_by(m, f64::total_cmp).1;
        }
    }
    (0..median.len())
        .map(|i| {
            let (lo, hi) = span(i);
            let mut out = median[i];
            for k in coords.clone() {
                out[k] = median[lo..hi].iter().map(|s| s[k]).sum::<f64>() / (hi - lo) as f64;
            }
            out
        })
        .collect()
}

fn from_time(pts: &mut [Low], bounds: ([f64; 3], [f64; 3])) -> Option<Estimate> {
    pts.sort_by(|a, b| a.t.total_cmp(&b.t));
    if let Some(est) = single_sweep(pts, bounds) {
        return Some(est);
    }
    let windows: Vec<&[Low]> =
        pts.chunks(WINDOW_POINTS).filter(|w| w.len() * 2 >= WINDOW_POINTS.min(pts.len())).collect();
    let mut samples = Vec::new();
    let mut across = Vec::new();
    for w in &windows {
        let group: Vec<&Low> = w.iter().collect();
        let low = low_points(&group);
        if let Some(s) = density_peak(&low) {
            samples.push(s);
            across.push(principal_axis(low.iter().map(|p| (p.x, p.y))));
        }
    }
    if samples.is_empty() {
        return None;
    }
    let samples = smooth(&samples, 3, 0..3);
    let (first, last) = (samples[0], samples[samples.len() - 1]);
    let travel = (last[0] - first[0]).hypot(last[1] - first[1]);
    if travel >= MIN_TRAVEL && samples.len() >= 2 {
        let traj = polyline(&thin(&samples, 0.5), bounds);
        return Some(Estimate { trajectory: traj, method: "gps-time windows".into(), samples_from: samples.len() });
    }
    // Too little motion to read a direction from: travel runs across the scan lines. Fold the
    // windows' axes to one half-plane before averaging (an axis has no sign).
    let (ax, ay) = across.iter().fold((0.0, 0.0), |(sx, sy), a| {
        let a = if a[0] * across[0][0] + a[1] * across[0][1] < 0.0 { [-a[0], -a[1]] } else { *a };
        (sx + a[0], sy + a[1])
    });
    let norm = ax.hypot(ay).max(1e-12);
    let mut dir = [-ay / norm, ax / norm];
    // Sign from the windows' drift, when there is any.
    if (last[0] - first[0]) * dir[0] + (last[1] - first[1]) * dir[1] < 0.0 {
        dir = [-dir[0], -dir[1]];
    }
    let n = samples.len() as f64;
    let centre = [
        samples.iter().map(|s| s[0]).sum::<f64>() / n,
        samples.iter().map(|s| s[1]).sum::<f64>() / n,
        samples.iter().map(|s| s[2]).sum::<f64>() / n,
        samples.iter().map(|s| s[3]).sum::<f64>() / n,
    ];
    let line = [centre, [centre[0] + dir[0], centre[1] + dir[1], centre[2], centre[3] + 1.0 / ASSUMED_SPEED]];
    Some(Estimate {
        trajectory: polyline(&line, bounds),
        method: format!("gps-time windows, {travel:.2} m of travel: heading across the scan lines"),
        samples_from: samples.len(),
    })
}

/// A line fitted to one firing ray: its centre (relative to the fit origin) and unit normal.
struct Ray {
    centre: [f64; 2],
    normal: [f64; 2],
}

/// Rays of consecutive points (sorted by time), relative to `origin`.
fn firing_rays(pts: &[Low], origin: [f64; 2]) -> Vec<Ray> {
    pts.chunks_exact(RAY_POINTS)
        .filter_map(|c| {
            let n = c.len() as f64;
            let (mx, my) =
                c.iter().fold((0.0, 0.0), |(a, b), p| (a + (p.x - origin[0]) / n, b + (p.y - origin[1]) / n));
            let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
            for p in c {
                let (dx, dy) = (p.x - origin[0] - mx, p.y - origin[1] - my);
                sxx += dx * dx / n;
                sxy += dx * dy / n;
                syy += dy * dy / n;
            }
            let mean = 0.5 * (sxx + syy);
            let spread = (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt();
            let (major, minor) = (mean + spread, (mean - spread).max(1e-9));
            if major < RAY_MIN_VARIANCE || major / minor < RAY_MIN_ELONGATION {
                return None;
            }
            let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
            Some(Ray { centre: [mx, my], normal: [-angle.sin(), angle.cos()] })
        })
        .collect()
}

/// The point nearest to every ray in the least-squares sense, the median miss distance, and the
/// spread of the rays' directions (smaller eigenvalue of the normal matrix per ray).
fn ray_meeting_point(rays: &[Ray]) -> Option<([f64; 2], f64, f64)> {
    let (mut a, mut b) = ([0.0; 3], [0.0; 2]);
    for r in rays {
        let [nx, ny] = r.normal;
        let d = nx * r.centre[0] + ny * r.centre[1];
        a[0] += nx * nx;
        a[1] += nx * ny;
        a[2] += ny * ny;
        b[0] += nx * d;
        b[1] += ny * d;
    }
    let det = a[0] * a[2] - a[1] * a[1];
    if rays.is_empty() || det.abs() < 1e-9 * (a[0] + a[2]).powi(2).max(1e-300) {
        return None;
    }
    let (mean, half_gap) = (0.5 * (a[0] + a[2]), (0.25 * (a[0] - a[2]).powi(2) + a[1] * a[1]).sqrt());
    let spread = (mean - half_gap) / rays.len() as f64;
    let c = [(a[2] * b[0] - a[1] * b[1]) / det, (a[0] * b[1] - a[1] * b[0]) / det];
    let mut miss: Vec<f64> =
        rays.iter().map(|r| (r.normal[0] * (c[0] - r.centre[0]) + r.normal[1] * (c[1] - r.centre[1])).abs()).collect();
    let k = miss.len() / 2;
    let median = *miss.select_nth_unstable_by(k, f64::total_cmp).1;
    Some((c, median, spread))
}

/// One sweep of a spinning lidar (e.g. an automotive 0.1 s sweep): the cloud is round around
/// the sensor, so time windows are sectors of one turn and the density peak lies on the nearest
/// ring, not under the vehicle. Recognised by a capture too short to travel across the cloud
/// and by its firing rays (consecutive points in time lie on a line through the sensor) pointing
/// every way and meeting in one point, the sensor. The heading is the principal axis of the
/// flat ground (1 m cells whose points lie within `LOW_BAND` in height, so every cell counts once
/// whatever its ring density): the road runs farther than walls and parked cars let the sweep
/// see across it. The sign comes from the sensor's drift between the sweep's halves when it
/// moved enough; otherwise it is unknown (the axis is what stations and offsets need).
/// Points must be sorted by time.
fn single_sweep(pts: &[Low], (min, max): ([f64; 3], [f64; 3])) -> Option<Estimate> {
    let (t0, t1) = (pts.first()?.t, pts.last()?.t);
    let extent = (max[0] - min[0]).hypot(max[1] - min[1]);
    if (t1 - t0) * MAX_PLATFORM_SPEED > 0.1 * extent {
        return None;
    }
    let origin = [pts[0].x, pts[0].y];
    let rays = firing_rays(pts, origin);
    if rays.len() < MIN_RAYS {
        return None;
    }
    let (centre, miss, spread) = ray_meeting_point(&rays)?;
    if spread < MIN_RAY_SPREAD || miss > MAX_RAY_MISS {
        return None;
    }
    // Flat ground cells: (lowest, highest) height per cell.
    let mut cells: std::collections::BTreeMap<(i64, i64), (f64, f64)> = std::collections::BTreeMap::new();
    for p in pts {
        let e = cells
            .entry(((p.x / FLAT_CELL).floor() as i64, (p.y / FLAT_CELL).floor() as i64))
            .or_insert((f64::MAX, f64::MIN));
        *e = (e.0.min(p.z), e.1.max(p.z));
    }
    let flat: Vec<(f64, f64, f64)> = cells
        .iter()
        .filter(|(_, (lo, hi))| hi - lo < LOW_BAND)
        .map(|(&(cx, cy), &(lo, _))| ((cx as f64 + 0.5) * FLAT_CELL, (cy as f64 + 0.5) * FLAT_CELL, lo))
        .collect();
    if flat.len() < 10 {
        return None;
    }
    let axis = principal_axis(flat.iter().map(|c| (c.0, c.1)));
    let sensor = [centre[0] + origin[0], centre[1] + origin[1]];
    let median = |mut v: Vec<f64>| -> Option<f64> {
        let k = v.len() / 2;
        (!v.is_empty()).then(|| *v.select_nth_unstable_by(k, f64::total_cmp).1)
    };
    let near: Vec<f64> =
        flat.iter().filter(|c| (c.0 - sensor[0]).hypot(c.1 - sensor[1]) <= SENSOR_GROUND_RADIUS).map(|c| c.2).collect();
    let z = median(near).or_else(|| median(flat.iter().map(|c| c.2).collect()))?;
    // Direction of travel: where the sensor went between the first and the second half.
    let half = pts.len() / 2;
    let drift = match (
        ray_meeting_point(&firing_rays(&pts[..half], origin)),
        ray_meeting_point(&firing_rays(&pts[half..], origin)),
    ) {
        (Some((a, ..)), Some((b, ..))) => [b[0] - a[0], b[1] - a[1]],
        _ => [0.0, 0.0],
    };
    let along = drift[0] * axis[0] + drift[1] * axis[1];
    let (dir, sign) = if along.abs() >= MIN_SWEEP_DRIFT {
        (if along < 0.0 { [-axis[0], -axis[1]] } else { axis }, format!("sign from {along:.2} m of drift"))
    } else {
        // No usable drift: report the axis pointing into the northern half-plane (or east).
        let north = axis[1] > 0.0 || (axis[1] == 0.0 && axis[0] > 0.0);
        (if north { axis } else { [-axis[0], -axis[1]] }, "direction of travel unknown".to_string())
    };
    let tm = 0.5 * (t0 + t1);
    let line = [[sensor[0], sensor[1], z, tm], [sensor[0] + dir[0], sensor[1] + dir[1], z, tm + 1.0 / ASSUMED_SPEED]];
    Some(Estimate {
        trajectory: polyline(&line, (min, max)),
        method: format!(
            "single spinning sweep: sensor where {} firing rays meet (median miss {miss:.2} m), heading along the \
             flat ground's principal axis ({} cells), {sign}",
            rays.len(),
            flat.len()
        ),
        samples_from: rays.len(),
    })
}

fn from_geometry(pts: &[Low], bounds: ([f64; 3], [f64; 3])) -> Option<Estimate> {
    // Low points per 1 m cell: the ground under façades, trees and cars.
    let mut cells: std::collections::BTreeMap<(i64, i64), Vec<&Low>> = std::collections::BTreeMap::new();
    for p in pts {
        cells.entry((p.x.floor() as i64, p.y.floor() as i64)).or_default().push(p);
    }
    let low: Vec<&Low> = cells
        .values()
        .flat_map(|c| {
            let floor = c.iter().map(|p| p.z).fold(f64::MAX, f64::min);
            c.iter().copied().filter(move |p| p.z <= floor + LOW_BAND)
        })
        .collect();
    if low.len() < 5 {
        return None;
    }
    let axis = principal_axis(low.iter().map(|p| (p.x, p.y)));
    let along = |p: &Low| p.x * axis[0] + p.y * axis[1];
    let (lo, hi) = low.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| (lo.min(along(p)), hi.max(along(p))));
    let n_slices = (((hi - lo) / SLICE).ceil() as usize).max(1);
    let mut slices: Vec<Vec<&Low>> = vec![Vec::new(); n_slices];
    for p in &low {
        slices[(((along(p) - lo) / SLICE) as usize).min(n_slices - 1)].push(p);
    }
    // Samples in the street frame (along, across): each slice's along position is fixed, so
    // smoothing moves the line only across the street.
    let normal = [-axis[1], axis[0]];
    let mut samples: Vec<[f64; 4]> = slices
        .iter()
        .filter_map(|s| density_peak(s))
        .map(|p| [p[0] * axis[0] + p[1] * axis[1], p[0] * normal[0] + p[1] * normal[1], p[2], f64::NAN])
        .collect();
    if samples.is_empty() {
        return None;
    }
    samples = smooth(&samples, 2, 1..3);
    let samples_from = samples.len();
    // A street crop shorter than a slice or two still gets a direction: the axis itself.
    if samples.len() < 2 {
        let c = samples[0];
        samples.push([c[0] + 1.0, c[1], c[2], f64::NAN]);
    }
    let samples: Vec<[f64; 4]> = samples
        .iter()
        .map(|s| [s[0] * axis[0] + s[1] * normal[0], s[0] * axis[1] + s[1] * normal[1], s[2], s[3]])
        .collect();
    let mut traj = polyline(&thin(&samples, 0.5), bounds);
    // One axis cannot follow a bend: slices square to it cut a curved street at a slant. Re-slice
    // by station along the first estimate, twice, so the slices turn with the street.
    for _ in 0..REFINE_PASSES {
        match reslice(&low, &traj, bounds) {
            Some(t) => traj = t,
            None => break,
        }
    }
    Some(Estimate { trajectory: traj, method: "principal axis of the low points (no GPS time)".into(), samples_from })
}

/// Re-estimates a time-less line from slices along `traj` (by station), each sample at the
/// density peak of its slice's low points.
fn reslice(low: &[&Low], traj: &Trajectory, bounds: ([f64; 3], [f64; 3])) -> Option<Trajectory> {
    let origin = [traj.samples[0].x, traj.samples[0].y, 0.0];
    let index = crate::model::TrackIndex::new(traj, origin, 1.0e3);
    // Only the low points near the current line: beyond the street's ends, the extension
    // crosses open ground whose density peak could pull the line anywhere.
    let near: Vec<(&Low, f64)> = low
        .iter()
        .filter_map(|p| {
            let c = index.project(p.x, p.y);
            (c.offset.abs() <= RESLICE_HALF_WIDTH).then_some((*p, c.station))
        })
        .collect();
    let (low, stations): (Vec<&Low>, Vec<f64>) = near.into_iter().unzip();
    if low.is_empty() {
        return None;
    }
    let (lo, hi) = stations.iter().fold((f64::MAX, f64::MIN), |(lo, hi), s| (lo.min(*s), hi.max(*s)));
    let n_slices = (((hi - lo) / SLICE).ceil() as usize).max(1);
    let mut slices: Vec<Vec<&Low>> = vec![Vec::new(); n_slices];
    for (p, s) in low.iter().zip(&stations) {
        slices[(((s - lo) / SLICE) as usize).min(n_slices - 1)].push(p);
    }
    // Samples as (station of the slice centre, offset of the peak): smoothing then acts across.
    let mut samples: Vec<[f64; 4]> = slices
        .iter()
        .enumerate()
        .filter_map(|(k, s)| {
            if s.len() < MIN_SLICE_POINTS {
                return None;
            }
            let peak = density_peak(s)?;
            let c = index.project(peak[0], peak[1]);
            Some([lo + (k as f64 + 0.5) * SLICE, c.offset, peak[2], f64::NAN])
        })
        .collect();
    if samples.len() < 2 {
        return None;
    }
    samples = smooth(&samples, 2, 1..3);
    let to = index.origin();
    let plan: Vec<[f64; 4]> = samples
        .iter()
        .map(|s| {
            let (p, dir) = index.point_at(s[0]);
            let normal = [-dir.sin(), dir.cos()];
            [p[0] + to[0] + s[1] * normal[0], p[1] + to[1] + s[1] * normal[1], s[2], f64::NAN]
        })
        .collect();
    Some(polyline(&thin(&plan, 0.5), bounds))
}

/// Drops samples closer than `min_step` to the previous kept one (keeps the last).
fn thin(samples: &[[f64; 4]], min_step: f64) -> Vec<[f64; 4]> {
    let mut out: Vec<[f64; 4]> = Vec::new();
    for (i, s) in samples.iter().enumerate() {
        let far = out.last().is_none_or(|p| (s[0] - p[0]).hypot(s[1] - p[1]) >= min_step);
        if far || (i + 1 == samples.len() && out.len() < 2) {
            out.push(*s);
        }
    }
    out
}

/// The trajectory through `samples` (x, y, z, t), extended straight at both ends to the
/// cloud's plan extent, with headings from the polyline and times made strictly increasing
/// (measured times where they are, else from the station at `ASSUMED_SPEED`).
fn polyline(samples: &[[f64; 4]], (min, max): ([f64; 3], [f64; 3])) -> Trajectory {
    let corners = [[min[0], min[1]], [max[0], min[1]], [max[0], max[1]], [min[0], max[1]]];
    let mut pts: Vec<[f64; 3]> = samples.iter().map(|s| [s[0], s[1], s[2]]).collect();
    let unit = |a: [f64; 3], b: [f64; 3]| {
        let l = (b[0] - a[0]).hypot(b[1] - a[1]).max(1e-12);
        [(b[0] - a[0]) / l, (b[1] - a[1]) / l]
    };
    let n = pts.len();
    // End directions over a few samples, so one noisy end sample does not swing the extension.
    let k = 5.min(n - 1);
    let (d0, d1) = (unit(pts[0], pts[k]), unit(pts[n - 1 - k], pts[n - 1]));
    // Just past the farthest corner of the cloud's box beyond each end.
    let reach = |from: [f64; 3], d: [f64; 2]| {
        corners.iter().map(|c| (c[0] - from[0]) * d[0] + (c[1] - from[1]) * d[1]).fold(0.0, f64::max) + 1.0
    };
    let (r0, r1) = (reach(pts[0], [-d0[0], -d0[1]]), reach(pts[n - 1], d1));
    let head = [pts[0][0] - d0[0] * r0, pts[0][1] - d0[1] * r0, pts[0][2]];
    let tail = [pts[n - 1][0] + d1[0] * r1, pts[n - 1][1] + d1[1] * r1, pts[n - 1][2]];
    pts.insert(0, head);
    pts.push(tail);
    let mut station = 0.0;
    let mut out = Vec::with_capacity(pts.len());
    let t0 = samples.iter().map(|s| s[3]).find(|t| t.is_finite()).unwrap_or(0.0) - r0 / ASSUMED_SPEED;
    let mut last_t = f64::NEG_INFINITY;
    for i in 0..pts.len() {
        if i > 0 {
            station += (pts[i][0] - pts[i - 1][0]).hypot(pts[i][1] - pts[i - 1][1]);
        }
        let (a, b) = if i + 1 < pts.len() { (pts[i], pts[i + 1]) } else { (pts[i - 1], pts[i]) };
        let d = unit(a, b);
        let heading = d[0].atan2(d[1]).to_degrees().rem_euclid(360.0);
        let measured = if (1..pts.len() - 1).contains(&i) { samples[i - 1][3] } else { f64::NAN };
        let mut t = if measured.is_finite() { measured } else { t0 + station / ASSUMED_SPEED };
        if t <= last_t {
            t = last_t + 1e-3;
        }
        last_t = t;
        out.push(TrajectorySample {
            time: t,
            x: pts[i][0],
            y: pts[i][1],
            z: pts[i][2],
            heading,
            roll: 0.0,
            pitch: 0.0,
        });
    }
    Trajectory { samples: out }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn density_peak_sits_where_the_ground_is_densest() {
        // A profile across a road: points every 0.05 m under the scanner at y = 3, thinning out.
        let pts: Vec<Low> = (-200..200)
            .map(|i| {
                let v = i as f64 / 200.0;
                Low { x: 10.0, y: 3.0 + 12.0 * v * v.abs(), z: 0.0, t: 0.0 }
            })
            .collect();
        let refs: Vec<&Low> = pts.iter().collect();
        let s = density_peak(&refs).unwrap();
        assert!((s[1] - 3.0).abs() < 0.3, "{s:?}");
    }

    /// One 0.1 s turn of a 16-beam spinning lidar at `sensor`, 1.8 m above a straight road
    /// 20 m wide whose axis heads `heading_deg` (clockwise from north), walls on both sides; the
    /// sensor drives `speed` m/s along the axis during the turn.
    fn round_sweep(sensor: [f64; 2], heading_deg: f64, speed: f64) -> Vec<Low> {
        let h = heading_deg.to_radians();
        let (along, across) = ([h.sin(), h.cos()], [h.cos(), -h.sin()]);
        let mut pts = Vec::new();
        let firings = 1800;
        for f in 0..firings {
            let t = 0.1 * f as f64 / firings as f64;
            let az = std::f64::consts::TAU * f as f64 / firings as f64;
            let ray = [az.sin(), az.cos()];
            let at = [sensor[0] + along[0] * speed * t, sensor[1] + along[1] * speed * t];
            for beam in 0..16 {
                // Ground ranges of the beams: 3 m to 45 m, farther apart with range.
                let range = 3.0 * (15.0f64).powf(beam as f64 / 15.0);
                let offset = range * (ray[0] * across[0] + ray[1] * across[1]);
                let (r, z) = if offset.abs() <= 10.0 {
                    (range, 0.0)
                } else {
                    // The beam meets the wall 10 m out, higher up the farther its ground range.
                    let r = range * 10.0 / offset.abs();
                    (r, 1.8 * (1.0 - r / range))
                };
                pts.push(Low { x: at[0] + r * ray[0], y: at[1] + r * ray[1], z, t });
            }
        }
        pts
    }

    fn bounds_of(pts: &[Low]) -> ([f64; 3], [f64; 3]) {
        pts.iter().fold(([f64::MAX; 3], [f64::MIN; 3]), |(lo, hi), p| {
            ([lo[0].min(p.x), lo[1].min(p.y), lo[2].min(p.z)], [hi[0].max(p.x), hi[1].max(p.y), hi[2].max(p.z)])
        })
    }

    #[test]
    fn a_round_sweep_of_a_straight_road_heads_along_the_road() {
        let sensor = [1000.0, 2000.0];
        for (heading, speed) in [(122.0, 0.0), (35.0, 10.0), (300.0, 10.0)] {
            let mut pts = round_sweep(sensor, heading, speed);
            let bounds = bounds_of(&pts);
            let est = from_time(&mut pts, bounds).unwrap();
            assert!(est.method.starts_with("single spinning sweep"), "{}", est.method);
            let index = crate::model::TrackIndex::new(&est.trajectory, [sensor[0], sensor[1], 0.0], 1.0e3);
            let c = index.project(sensor[0], sensor[1]);
            assert!(c.offset.abs() < 0.3, "heading {heading}: sensor {:.2} m off the line", c.offset);
            let h = est.trajectory.samples[1].heading;
            let axis_error = ((h - heading).rem_euclid(180.0) + 90.0).rem_euclid(180.0) - 90.0;
            assert!(axis_error.abs() < 2.0, "heading {heading}: estimated {h:.1}");
            if speed > 0.0 {
                // 1 m of travel in the turn: the drift gives the direction too.
                let error = ((h - heading).rem_euclid(360.0) + 180.0).rem_euclid(360.0) - 180.0;
                assert!(error.abs() < 2.0, "heading {heading}: estimated {h:.1} ({})", est.method);
            }
        }
    }

    #[test]
    fn a_profiler_slice_is_not_a_round_sweep() {
        // Five scan lines across a road heading north, 0.02 s: every ray runs east-west.
        let pts: Vec<Low> = (0..5)
            .flat_map(|line| {
                (0..2000).map(move |i| {
                    let x = -40.0 + 80.0 * i as f64 / 2000.0;
                    Low { x, y: 0.05 * line as f64, z: 0.0, t: 0.004 * line as f64 + 1e-6 * i as f64 }
                })
            })
            .collect();
        assert!(single_sweep(&pts, bounds_of(&pts)).is_none());
    }

    #[test]
    fn the_line_reaches_the_cloud_extent() {
        let t = polyline(&[[0.0, 0.0, 1.0, 5.0], [10.0, 0.0, 1.0, 6.0]], ([-50.0, -5.0, 0.0], [60.0, 5.0, 2.0]));
        let (first, last) = (t.samples.first().unwrap().x, t.samples.last().unwrap().x);
        assert!((-52.0..-50.0).contains(&first) && (60.0..62.0).contains(&last), "{first} {last}");
        assert!(t.samples.windows(2).all(|w| w[1].time > w[0].time));
        assert!(t.samples.iter().all(|s| (s.heading - 90.0).abs() < 1e-9));
    }
}
