//! The vehicle's INS/GNSS trajectory and a fast index that projects any point onto it, giving
//! the along-track station, the lateral offset and the local heading.
use crate::error::{Error, Result};
use std::path::Path;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectorySample {
    pub time: f64,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    /// Degrees clockwise from grid north.
    pub heading: f64,
    pub roll: f64,
    pub pitch: f64,
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trajectory {
    pub samples: Vec<TrajectorySample>,
}

impl Trajectory {
    /// Reads a CSV whose header names its columns; at least `time,x,y,z,heading`, optionally
    /// `roll,pitch`; other columns are ignored. Times must be finite and strictly increasing.
    pub fn load_csv(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::parse_csv(&text, path)
    }

    pub fn parse_csv(text: &str, path: &Path) -> Result<Self> {
        let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
        let (_, header) = lines.next().ok_or_else(|| Error::input(path, "line 1", "empty trajectory file"))?;
        let cols: Vec<String> = header.split(',').map(|c| c.trim().to_ascii_lowercase()).collect();
        let find = |name: &str| cols.iter().position(|c| c == name);
        let mut required = [0usize; 5];
        for (slot, name) in required.iter_mut().zip(["time", "x", "y", "z", "heading"]) {
            *slot = find(name).ok_or_else(|| {
                Error::input(path, "line 1", format!("header lacks column `{name}` (need time,x,y,z,heading)"))
            })?;
        }
        let (roll_col, pitch_col) = (find("roll"), find("pitch"));
        let mut samples = Vec::new();
        for (ln, line) in lines {
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            let get = |col: usize, name: &str| -> Result<f64> {
                let raw = fields
                    .get(col)
                    .ok_or_else(|| Error::input(path, format!("line {}", ln + 1), format!("missing field `{name}`")))?;
                let v: f64 = raw.parse().map_err(|_| {
                    Error::input(path, format!("line {}", ln + 1), format!("field `{name}`: `{raw}` is not a number"))
                })?;
                if !v.is_finite() {
                    return Err(Error::input(path, format!("line {}", ln + 1), format!("field `{name}` is {v}")));
                }
                Ok(v)
            };
            let s = TrajectorySample {
                time: get(required[0], "time")?,
                x: get(required[1], "x")?,
                y: get(required[2], "y")?,
                z: get(required[3], "z")?,
                heading: get(required[4], "heading")?,
                roll: roll_col.map(|c| get(c, "roll")).transpose()?.unwrap_or(0.0),
                pitch: pitch_col.map(|c| get(c, "pitch")).transpose()?.unwrap_or(0.0),
            };
            if let Some(prev) = samples.last() {
                let prev: &TrajectorySample = prev;
                if s.time <= prev.time {
                    return Err(Error::input(
                        path,
                        format!("line {}", ln + 1),
                        format!("field `time`: {} does not increase (previous {})", s.time, prev.time),
                    ));
                }
            }
            samples.push(s);
        }
        if samples.len() < 2 {
            return Err(Error::input(path, "rows", "a trajectory needs at least 2 samples"));
        }
        Ok(Trajectory { samples })
    }

    pub fn to_csv(&self) -> String {
        let mut s = String::from("time,x,y,z,roll,pitch,heading\n");
        for p in &self.samples {
            s.push_str(&format!(
                "{:.6},{:.4},{:.4},{:.4},{:.5},{:.5},{:.5}\n",
                p.time, p.x, p.y, p.z, p.roll, p.pitch, p.heading
            ));
        }
        s
    }

    /// Total path length in metres.
    pub fn length(&self) -> f64 {
        self.samples.windows(2).map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y)).sum()
    }
}

/// Along/across coordinates of a point relative to the trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackCoord {
    /// Along-track distance from the first sample (m).
    pub station: f64,
    /// Signed lateral offset (m), positive to the left of the direction of travel.
    pub offset: f64,
    /// Direction of travel at the foot point, radians counter-clockwise from +x (math angle).
    pub direction: f64,
}

/// Projects points onto the trajectory polyline. The polyline is kept in a local frame
/// (relative to `origin`) and densified so no segment exceeds `MAX_SEGMENT`. A projection finds
/// the nearest vertex among its grid cell's candidates and then looks only at the segments
/// around it: O(1) per point whatever the trajectory length.
#[derive(Debug, Clone)]
pub struct TrackIndex {
    origin: [f64; 2],
    /// Vertices (local), stations.
    verts: Vec<[f64; 2]>,
    /// The vertices' x and y apart, for the nearest-vertex scan.
    xs: Vec<f64>,
    ys: Vec<f64>,
    stations: Vec<f64>,
    /// Per segment `s` (from vertex `s` to `s + 1`): the constants every projection needs,
    /// computed once (the direction's `atan2` was the costliest part of a projection).
    segments: Vec<Segment>,
    /// Nearest-vertex candidates per cell of a plan grid around the path (see `Candidates`).
    candidates: Candidates,
    /// Points farther than this from the path are "outside" for `project_within`.
    reach: f64,
}

/// One polyline segment's constants.
#[derive(Debug, Clone, Copy)]
struct Segment {
    a: [f64; 2],
    d: [f64; 2],
    len2: f64,
    len: f64,
    direction: f64,
}

/// Longest segment kept after densifying (m).
const MAX_SEGMENT: f64 = 1.0;
/// Candidate grid cell (m): a point 10 m off the path has ~16 candidates at 2 m.
const VERTEX_CELL: f64 = 2.0;
/// Largest candidate grid; a longer diagonal path gets a coarser cell.
const MAX_CELLS: f64 = 4.0e6;

/// For every cell `C` of a plan grid, the vertices that can be the nearest one to some point
/// of `C`: those whose distance to `C` is at most the smallest "farthest distance to `C`" of
/// any vertex (a point of `C` is never farther than that from its nearest vertex). Cells
/// farther than `limit` from every vertex have no list: their points have no vertex within
/// `limit`. A query scans one short list instead of searching rings of cells.
#[derive(Debug, Clone)]
struct Candidates {
    cell: f64,
    min: [f64; 2],
    dims: [usize; 2],
    /// `starts[c]..starts[c + 1]` indexes `runs` for cell `c`.
    starts: Vec<u32>,
    /// A cell's candidates as runs of consecutive vertex ids `[first, count]`, ascending: the
    /// path passes a cell once or a few times, so a list is one or two runs, and a run's
    /// vertices are contiguous in memory for the distance scan.
    runs: Vec<[u32; 2]>,
}

impl Candidates {
    fn new(verts: &[[f64; 2]], limit: f64) -> Self {
        use rayon::prelude::*;
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        for v in verts {
            for k in 0..2 {
                lo[k] = lo[k].min(v[k] - limit);
                hi[k] = hi[k].max(v[k] + limit);
            }
        }
        let area = (hi[0] - lo[0] + VERTEX_CELL) * (hi[1] - lo[1] + VERTEX_CELL);
        let cell = (area / MAX_CELLS).sqrt().max(VERTEX_CELL);
        let dims = [((hi[0] - lo[0]) / cell) as usize + 1, ((hi[1] - lo[1]) / cell) as usize + 1];
        // A vertex is visited in every cell within `reach` of it: enough for the cells within
        // `limit` of some vertex, whose best "farthest distance" is at most limit + diagonal.
        let reach = limit + cell * std::f64::consts::SQRT_2;
        let range = |v: [f64; 2], k: usize| {
            let a = (((v[k] - reach - lo[k]) / cell).floor().max(0.0)) as usize;
            let b = (((v[k] + reach - lo[k]) / cell).floor() as usize).min(dims[k] - 1);
            a..=b
        };
        // Visits the cells of row `cy` within `reach` of vertex `v` (if the row is in its range)
        // with the squared nearest and farthest distances from `v` to the cell.
        let for_cells_near_row = |v: [f64; 2], cy: usize, visit: &mut dyn FnMut(usize, f64, f64)| {
            if !range(v, 1).contains(&cy) {
                return;
            }
            let (y0, y1) = (lo[1] + cy as f64 * cell, lo[1] + (cy + 1) as f64 * cell);
            let near_y = (y0 - v[1]).max(v[1] - y1).max(0.0);
            let far_y = (v[1] - y0).abs().max((v[1] - y1).abs());
            for cx in range(v, 0) {
                let (x0, x1) = (lo[0] + cx as f64 * cell, lo[0] + (cx + 1) as f64 * cell);
                let near_x = (x0 - v[0]).max(v[0] - x1).max(0.0);
                let far_x = (v[0] - x0).abs().max((v[0] - x1).abs());
                // Squared distances: the build visits thousands of cells per vertex.
                let near2 = near_x * near_x + near_y * near_y;
                if near2 <= reach * reach {
                    visit(cx, near2, far_x * far_x + far_y * far_y);
                }
            }
        };
        // Row by row, in parallel (the build visits thousands of cells per vertex: serial, it
        // was a measurable part of a run's start). A row sees only the vertices whose `range(1)`
        // holds it, found through the vertices sorted by y, and visits them in index order, so
        // every cell's list is what one pass over the vertices would build.
        let mut by_y: Vec<u32> = (0..verts.len() as u32).collect();
        by_y.sort_by(|a, b| verts[*a as usize][1].total_cmp(&verts[*b as usize][1]));
        // A margin far above rounding: an extra candidate costs one distance, a missing one
        // would be wrong.
        let slack = 1e-6 * (1.0 + limit * limit);
        let per_row: Vec<Vec<(u32, u32)>> = (0..dims[1])
            .into_par_iter()
            .map(|cy| {
                let (y0, y1) = (lo[1] + cy as f64 * cell, lo[1] + (cy + 1) as f64 * cell);
                let first = by_y.partition_point(|v| verts[*v as usize][1] < y0 - reach - cell);
                let last = by_y.partition_point(|v| verts[*v as usize][1] <= y1 + reach + cell);
                let mut near: Vec<u32> = by_y[first..last].to_vec();
                near.sort_unstable();
                // Per cell of the row: the smallest squared farthest distance of a vertex, and
                // whether any vertex is within `limit`.
                let mut bound = vec![f64::INFINITY; dims[0]];
                let mut in_limit = vec![false; dims[0]];
                for &v in &near {
                    for_cells_near_row(verts[v as usize], cy, &mut |cx, near2, far2| {
                        bound[cx] = bound[cx].min(far2);
                        in_limit[cx] |= near2 <= limit * limit;
                    });
                }
                let mut found: Vec<(u32, u32)> = Vec::new();
                for &v in &near {
                    for_cells_near_row(verts[v as usize], cy, &mut |cx, near2, _| {
                        if in_limit[cx] && near2 <= bound[cx] + slack {
                            found.push((cx as u32, v));
                        }
                    });
                }
                // By column, vertices ascending within one (a stable sort keeps their order).
                found.sort_by_key(|f| f.0);
                found
            })
            .collect();
        // Each cell's ascending ids folded into runs of consecutive ids.
        let n_cells = dims[0] * dims[1];
        let mut starts = vec![0u32; n_cells + 1];
        let mut runs: Vec<[u32; 2]> = Vec::new();
        for (cy, row) in per_row.iter().enumerate() {
            for (i, &(cx, v)) in row.iter().enumerate() {
                let same_cell = i > 0 && row[i - 1].0 == cx;
                match runs.last_mut() {
                    Some(run) if same_cell && run[0] + run[1] == v => run[1] += 1,
                    _ => {
                        runs.push([v, 1]);
                        starts[cy * dims[0] + cx as usize + 1] += 1;
                    }
                }
            }
        }
        for c in 0..n_cells {
            starts[c + 1] += starts[c];
        }
        Candidates { cell, min: lo, dims, starts, runs }
    }

    /// The candidate vertex runs of the cell holding `p` (empty outside the grid).
    #[inline]
    fn of(&self, p: [f64; 2]) -> &[[u32; 2]] {
        let cx = ((p[0] - self.min[0]) / self.cell).floor();
        let cy = ((p[1] - self.min[1]) / self.cell).floor();
        if !(cx >= 0.0 && cy >= 0.0 && (cx as usize) < self.dims[0] && (cy as usize) < self.dims[1]) {
            return &[];
        }
        let c = cy as usize * self.dims[0] + cx as usize;
        &self.runs[self.starts[c] as usize..self.starts[c + 1] as usize]
    }
}

impl TrackIndex {
    /// `reach`: the lateral distance within which `project_within` answers (e.g. the corridor).
    pub fn new(traj: &Trajectory, origin: [f64; 3], reach: f64) -> Self {
        let origin2 = [origin[0], origin[1]];
        // Drop repeated positions (a stationary vehicle) so every segment has a direction.
        let mut raw: Vec<[f64; 2]> = Vec::with_capacity(traj.samples.len());
        for s in &traj.samples {
            let p = [s.x - origin2[0], s.y - origin2[1]];
            if raw.last().is_none_or(|q: &[f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]) > 1e-3) {
                raw.push(p);
            }
        }
        if raw.len() == 1 {
            // Degenerate: a single position; give it a unit segment along the recorded heading.
            let h = (90.0 - traj.samples[0].heading).to_radians();
            let p = raw[0];
            raw.push([p[0] + h.cos(), p[1] + h.sin()]);
        }
        let mut verts = vec![raw[0]];
        for w in raw.windows(2) {
            let len = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
            let n = (len / MAX_SEGMENT).ceil().max(1.0) as usize;
            for k in 1..=n {
                let t = k as f64 / n as f64;
                verts.push([w[0][0] + t * (w[1][0] - w[0][0]), w[0][1] + t * (w[1][1] - w[0][1])]);
            }
        }
        let mut stations = vec![0.0; verts.len()];
        for i in 1..verts.len() {
            stations[i] = stations[i - 1] + (verts[i][0] - verts[i - 1][0]).hypot(verts[i][1] - verts[i - 1][1]);
        }
        let reach = reach.max(1.0);
        let candidates = Candidates::new(&verts, reach + MAX_SEGMENT);
        let segments = verts
            .windows(2)
            .map(|w| {
                let (a, b) = (w[0], w[1]);
                let d = [b[0] - a[0], b[1] - a[1]];
                let len2 = d[0] * d[0] + d[1] * d[1];
                Segment { a, d, len2, len: len2.sqrt(), direction: d[1].atan2(d[0]) }
            })
            .collect();
        let (xs, ys) = (verts.iter().map(|v| v[0]).collect(), verts.iter().map(|v| v[1]).collect());
        TrackIndex { origin: origin2, verts, xs, ys, stations, segments, candidates, reach }
    }

    pub fn length(&self) -> f64 {
        *self.stations.last().unwrap()
    }

    /// The frame origin this index was built in.
    pub fn origin(&self) -> [f64; 2] {
        self.origin
    }

    /// Squared plan distance from `p` to segment `s`: all a projection compares, so the
    /// full coordinate is computed only for the winning segment.
    #[inline]
    fn segment_dist2(&self, s: usize, p: [f64; 2]) -> f64 {
        let Segment { a, d, len2, .. } = self.segments[s];
        let t = (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0);
        let foot = [a[0] + t * d[0], a[1] + t * d[1]];
        let v = [p[0] - foot[0], p[1] - foot[1]];
        v[0] * v[0] + v[1] * v[1]
    }

    /// Station, offset and direction of `p` on segment `s`.
    fn segment_coord(&self, s: usize, p: [f64; 2]) -> TrackCoord {
        let Segment { a, d, len2, len, direction } = self.segments[s];
        let t = (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0);
        let cross = (d[0] * (p[1] - a[1]) - d[1] * (p[0] - a[0])) / len;
        let along = ((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len;
        // Beyond the ends of the whole path, extrapolate the station linearly.
        let station = if (s == 0 && along < 0.0) || (s + 2 == self.verts.len() && along > len) {
            self.stations[s] + along
        } else {
            self.stations[s] + t * len
        };
        TrackCoord { station, offset: cross, direction }
    }

    /// The segment of `range` nearest to `p` (the first of equals) and its squared distance.
    #[inline]
    fn nearest_segment(&self, range: std::ops::RangeInclusive<usize>, p: [f64; 2]) -> Option<(usize, f64)> {
        let mut best: Option<(usize, f64)> = None;
        for s in range {
            let d2 = self.segment_dist2(s, p);
            if best.is_none_or(|b| d2.total_cmp(&b.1).is_lt()) {
                best = Some((s, d2));
            }
        }
        best
    }

    /// Nearest vertex to `p` (the first of equals) if it is within `reach + MAX_SEGMENT`.
    fn nearest_vertex(&self, p: [f64; 2]) -> Option<(usize, f64)> {
        let limit = self.reach + MAX_SEGMENT;
        let d2 = |x: f64, y: f64| (x - p[0]).powi(2) + (y - p[1]).powi(2);
        let (mut best_v, mut best_d2) = (u32::MAX, f64::INFINITY);
        for &[first, count] in self.candidates.of(p) {
            let (a, b) = (first as usize, (first + count) as usize);
            let (xs, ys) = (&self.xs[a..b], &self.ys[a..b]);
            // The run's smallest distance, four lanes at a time (vector code: a run is tens of
            // vertices for a point 10-30 m off the path), then the first vertex at it.
            let mut lanes = [f64::INFINITY; 4];
            let (x4, y4) = (xs.chunks_exact(4), ys.chunks_exact(4));
            let mut least = x4.remainder().iter().zip(y4.remainder()).fold(f64::INFINITY, |m, (x, y)| {
                let d = d2(*x, *y);
                if d < m { d } else { m }
            });
            for (x4, y4) in x4.zip(y4) {
                for l in 0..4 {
                    let d = d2(x4[l], y4[l]);
                    lanes[l] = if d < lanes[l] { d } else { lanes[l] };
                }
            }
            for l in lanes {
                least = if l < least { l } else { least };
            }
            // Strict `<`: runs ascend, so an equal distance in a later run loses (first of equals).
            if least < best_d2 {
                let at = xs.iter().zip(ys).position(|(x, y)| d2(*x, *y) == least).expect("the least is in its run");
                best_d2 = least;
                best_v = first + at as u32;
            }
        }
        (best_v != u32::MAX && best_d2 <= limit * limit).then_some((best_v as usize, best_d2))
    }

    /// Projects a point given in the index's local frame (projected minus `origin`).
    pub fn project_local(&self, p: [f64; 2]) -> TrackCoord {
        self.project_within(p).unwrap_or_else(|| {
            let (s, _) = self.nearest_segment(0..=self.verts.len() - 2, p).expect("a path has a segment");
            self.segment_coord(s, p)
        })
    }

    /// Like `project_local`, but `None` (cheaply) for points farther than the index's reach
    /// from the path.
    pub fn project_within(&self, p: [f64; 2]) -> Option<TrackCoord> {
        let (v, _) = self.nearest_vertex(p)?;
        // The foot point lies on a segment next to the nearest vertex (segments are short).
        let lo = v.saturating_sub(2);
        let hi = (v + 1).min(self.verts.len() - 2);
        let (s, d2) = self.nearest_segment(lo..=hi, p)?;
        (d2 <= self.reach * self.reach).then(|| self.segment_coord(s, p))
    }

    /// The reach this index was built for (m).
    pub fn reach(&self) -> f64 {
        self.reach
    }

    /// Projects a point of a cloud stored relative to `origin` (f32 local coordinates). Every
    /// stage that projects a cloud's points goes through this one formula, so a projection
    /// computed once for a cloud gives each stage exactly the coordinates it would compute.
    #[inline]
    pub fn project_cloud_point(&self, p: &[f32; 3], origin: [f64; 3]) -> TrackCoord {
        self.project_local([p[0] as f64 + origin[0] - self.origin[0], p[1] as f64 + origin[1] - self.origin[1]])
    }

    /// `[station, offset]` of every point of a cloud stored relative to `origin` (see
    /// [`Self::project_cloud_point`]), in parallel: computed once per cloud and shared by the
    /// stages of a chain instead of each projecting every point again.
    pub fn project_cloud(&self, xyz: &[[f32; 3]], origin: [f64; 3]) -> Vec<[f64; 2]> {
        use rayon::prelude::*;
        xyz.par_iter()
            .map(|p| {
                let c = self.project_cloud_point(p, origin);
                [c.station, c.offset]
            })
            .collect()
    }

    /// Projects an absolute projected point.
    pub fn project(&self, x: f64, y: f64) -> TrackCoord {
        self.project_local([x - self.origin[0], y - self.origin[1]])
    }

    /// Local-frame position and direction (radians, math angle) at `station`; beyond the
    /// ends the first or last segment is extended, matching `project`'s extrapolated stations.
    pub fn point_at(&self, station: f64) -> ([f64; 2], f64) {
        let last = self.verts.len() - 2;
        let i = if station <= 0.0 {
            0
        } else if station >= self.length() {
            last
        } else {
            match self.stations.binary_search_by(|v| v.total_cmp(&station)) {
                Ok(i) => i.min(last),
                Err(i) => i.saturating_sub(1).min(last),
            }
        };
        let (a, b) = (self.verts[i], self.verts[i + 1]);
        let seg = self.stations[i + 1] - self.stations[i];
        let t = if seg > 0.0 { (station - self.stations[i]) / seg } else { 0.0 };
        ([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])], (b[1] - a[1]).atan2(b[0] - a[0]))
    }
}

#[cfg(test)]
impl Trajectory {
    /// A level drive due east from `start`: `samples` samples `step` m (and 1 s) apart.
    pub(crate) fn straight_east(start: [f64; 2], samples: usize, step: f64) -> Trajectory {
        Trajectory {
            samples: (0..samples)
                .map(|i| TrajectorySample {
                    time: i as f64,
                    x: start[0] + i as f64 * step,
                    y: start[1],
                    z: 0.0,
                    heading: 90.0,
                    roll: 0.0,
                    pitch: 0.0,
                })
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight() -> Trajectory {
        Trajectory::straight_east([1000.0, 5000.0], 11, 10.0)
    }

    #[test]
    fn projects_left_positive() {
        let idx = TrackIndex::new(&straight(), [1000.0, 5000.0, 0.0], 20.0);
        let c = idx.project(1035.0, 5002.0);
        assert!((c.station - 35.0).abs() < 1e-9);
        assert!((c.offset - 2.0).abs() < 1e-9);
        let c = idx.project(1035.0, 4997.0);
        assert!((c.offset + 3.0).abs() < 1e-9);
        // Far away: falls back to the full scan, still right.
        let c = idx.project(1050.0, 5500.0);
        assert!((c.offset - 500.0).abs() < 1e-9);
    }

    #[test]
    fn csv_rejects_bad_times() {
        let p = Path::new("t.csv");
        let ok = "time,x,y,z,heading\n0,0,0,0,90\n1,1,0,0,90\n";
        assert_eq!(Trajectory::parse_csv(ok, p).unwrap().samples.len(), 2);
        let e = Trajectory::parse_csv("time,x,y,z,heading\n1,0,0,0,90\n1,1,0,0,90\n", p).unwrap_err();
        assert!(e.to_string().contains("line 3") && e.to_string().contains("time"), "{e}");
        let e = Trajectory::parse_csv("time,x,y,z,heading\nNaN,0,0,0,90\n1,1,0,0,90\n", p).unwrap_err();
        assert!(e.to_string().contains("time"), "{e}");
        let e = Trajectory::parse_csv("time,x,y,heading\n0,0,0,90\n", p).unwrap_err();
        assert!(e.to_string().contains("`z`"), "{e}");
    }

    #[test]
    fn candidate_search_finds_the_nearest_vertex() {
        // A winding path (curves, a hairpin) and points scattered around it, inside and
        // beyond the reach: the candidate lists give the brute-force nearest vertex.
        let samples = (0..400)
            .map(|i| {
                let t = i as f64 * 0.05;
                TrajectorySample {
                    time: i as f64,
                    x: 500.0 + 60.0 * t.cos() + 3.0 * t,
                    y: 800.0 + 35.0 * (1.7 * t).sin(),
                    z: 0.0,
                    heading: 0.0,
                    roll: 0.0,
                    pitch: 0.0,
                }
            })
            .collect();
        let idx = TrackIndex::new(&Trajectory { samples }, [400.0, 700.0, 0.0], 20.0);
        let limit = idx.reach + MAX_SEGMENT;
        let mut seed = 5u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut inside, mut outside) = (0, 0);
        for _ in 0..20_000 {
            let p = [-20.0 + 220.0 * rnd(), 30.0 + 140.0 * rnd()];
            let brute = idx
                .verts
                .iter()
                .enumerate()
                .map(|(i, q)| (i, (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)))
                .fold(None, |b: Option<(usize, f64)>, c| if b.is_none_or(|b| c.1 < b.1) { Some(c) } else { b })
                .filter(|b| b.1 <= limit * limit);
            assert_eq!(idx.nearest_vertex(p), brute, "{p:?}");
            if brute.is_some() { inside += 1 } else { outside += 1 }
        }
        assert!(inside > 1000 && outside > 1000, "{inside} {outside}");
    }
}
